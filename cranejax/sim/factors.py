"""The scenario vocabulary of cranejax: what a factor is, its name, unit,
default and allowed range.

Every scenario of a robustness study, and every scenario of tuning's training
and held-out distributions, is one row of a table of *factors*, one column per
factor of ``FACTORS``.  Units are part of the names: angles in degrees
(``*_deg``), angular rates in deg/s (``*_deg_s``), lengths in m, masses in kg,
times in s, forces in N, torques in N·m.  ``cranejax.robustness.ScenarioSet``
turns rows into ``cranejax.Scenario`` batches (radians inside).

How a factor's values are declared and drawn: ``cranejax.sim.distributions``.
Robustness studies (``[factors]``) and tuning's distributions (``[scenarios]``,
``tuning.ScenarioDistribution``) import both modules, so the same spec and
seed draw the same scenarios in both.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..common.units import RAD_PER_DEG


@dataclass(frozen=True)
class Factor:
    name: str
    unit: str
    default: object
    doc: str
    kind: str = "float"  # "float" or "bool"
    discrete: bool = False  # only fixed / grid / linspace / choice allowed
    low: float = -math.inf  # allowed range: low < v (or <= with low_closed) ...
    high: float = math.inf  # ... and v < high (or <= with high_closed)
    low_closed: bool = False
    high_closed: bool = False
    allow_inf: bool = False  # +inf allowed (no kick, no saturation)
    where: str = "in"  # how errors name the range: "must lie <where> (low, high) unit"
    integer: bool = False  # whole numbers only (a delay in control periods)

    def range_text(self) -> str:
        lo = "[" if self.low_closed else "("
        hi = "]" if self.high_closed or self.allow_inf else ")"
        whole = " (a whole number)" if self.integer else ""
        return f"{lo}{self.low:g}, {self.high:g}{hi} {self.unit}".rstrip() + whole

    def contains(self, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        above = v >= self.low if self.low_closed else v > self.low
        below = v <= self.high if self.high_closed else v < self.high
        ok = above & below & ~np.isnan(v)
        if self.integer:
            ok &= v == np.round(v)
        if self.allow_inf:
            ok |= v == math.inf
        return ok


#: The longest measurement delay a scenario may have, control periods (the delay buffer's length is the batch's largest).
MAX_DELAY_PERIODS = 100

#: Paper, Table II: encoder resolutions (θs 0.036°, x 0.013 mm, l 0.006 mm, θ1 = θ2 0.045°).
TABLE_II_RESOLUTION = {"theta_s_deg": 0.036, "x_mm": 0.013, "l_mm": 0.006, "swing_deg": 0.045}

#: The actuated axes, in the order of ``cranejax.Friction``'s fields (plain Python, no JAX import here).
FRICTION_AXES = ("slew", "trolley", "hoist")
#: The per-axis friction factors ``AXIS_fK_scale``: (axis index, coefficient name) of each.
FRICTION_COEFFICIENTS = {f"{a}_f{k}_scale": (i, f"f{k}") for i, a in enumerate(FRICTION_AXES) for k in (1, 2, 3)}
_COEFFICIENT_MEANING = {"f1": "Coulomb level", "f2": "tanh slope", "f3": "viscous"}

_F = [
    Factor("m_c", "kg", 1.0, "true cargo mass (the LQR still compensates its nominal mass)", low=0.0),
    Factor("m_t", "kg", 8.0, "true trolley mass (controllers keep the nominal 8 kg: parameter mismatch)", low=0.0),
    Factor("J", "kg·m²", 6.8, "true jib inertia (controllers keep the nominal 6.8 kg·m²: parameter mismatch)", low=0.0),
    Factor("start_theta_s_deg", "deg", 0.0, "initial slew angle θs(0)"),
    Factor("start_x", "m", 0.0, "initial trolley position x(0)"),
    Factor(
        "start_l",
        "m",
        0.3,
        "initial cable length l(0), in (l_min, l_max) = (0.01, 1)",
        low=0.01,
        high=1.0,
        where="inside the cable bounds",
    ),
    Factor("start_theta1_deg", "deg", 0.0, "initial radial swing θ1(0), in (-90, 90)", low=-90.0, high=90.0),
    Factor("start_theta2_deg", "deg", 0.0, "initial tangential swing θ2(0), in (-90, 90)", low=-90.0, high=90.0),
    Factor("target_theta_s_deg", "deg", 45.0, "target slew angle θsd"),
    Factor("target_x", "m", 0.5, "target trolley position x_d"),
    Factor(
        "target_l", "m", 0.5, "target cable length l_d, in (l_min, l_max)", low=0.01, high=1.0, where="inside the cable bounds"
    ),
    Factor("kick_time", "s", math.inf, "time of a knock on the cargo (inf: none)", allow_inf=True),
    Factor(
        "kick_speed_deg_s", "deg/s", 0.0, "size of the knock: jump of the swing-rate vector (θ̇1, θ̇2)", low=0.0, low_closed=True
    ),
    Factor(
        "kick_direction_deg",
        "deg",
        45.0,
        "direction of the knock in the (θ̇1, θ̇2) plane: 0 = radial (θ1 only), 90 = tangential (θ2 only)",
    ),
    Factor(
        "quantization",
        "× Table II",
        0.0,
        "encoder quantisation step as a multiple of the paper's Table II resolutions (0: exact sensors)",
        low=0.0,
        low_closed=True,
    ),
    Factor(
        "noise",
        "× Table II",
        0.0,
        "standard deviation of additive Gaussian sensor noise, as a multiple of the Table II resolutions",
        low=0.0,
        low_closed=True,
    ),
    Factor("u_max_tau_s", "N·m", math.inf, "slew torque saturation |τs| ≤ u_max_tau_s (inf: none)", low=0.0, allow_inf=True),
    Factor("u_max_F_x", "N", math.inf, "trolley force saturation |Fx| ≤ u_max_F_x (inf: none)", low=0.0, allow_inf=True),
    Factor(
        "u_max_F_l",
        "N",
        math.inf,
        "hoist force saturation |Fl| ≤ u_max_F_l (inf: none; holding needs m_c·g)",
        low=0.0,
        allow_inf=True,
    ),
    Factor(
        "control_period",
        "s",
        0.005,
        "zero-order-hold control period Ts, a whole multiple of dt; 0 = continuous control",
        discrete=True,
        low=0.0,
        low_closed=True,
    ),
    Factor("friction", "bool", False, "the paper's identified friction in the plant", kind="bool", discrete=True),
    Factor(
        "friction_scale",
        "× paper",
        1.0,
        "scale of the plant's friction levels f1 and f3 (all three axes) where friction is on; f2 kept",
        low=0.0,
        low_closed=True,
    ),
    *(Factor(
        name,
        "× plant",
        1.0,
        f"{FRICTION_AXES[axis]} friction {k} ({_COEFFICIENT_MEANING[k]}) × the nominal crane's"
        f"{'' if k == 'f2' else ', times friction_scale'}, where friction is on (plant_from_fit draws them)",
        low=0.0,
        low_closed=True,
    ) for name, (axis, k) in FRICTION_COEFFICIENTS.items()),
    Factor(
        "delay_periods",
        "periods",
        0.0,
        "measurement delay in whole control periods: the controller at instant k reads the sample of instant k − d "
        "(sampled control only)",
        discrete=True,
        low=0.0,
        low_closed=True,
        high=MAX_DELAY_PERIODS,
        high_closed=True,
        integer=True,
    ),
    Factor(
        "actuator_lag_s",
        "s",
        0.0,
        "first-order lag τ of all three actuators, u̇_a = (u_cmd − u_a)/τ (0: ideal; else ≥ simulation.dt; sampled "
        "control only)",
        low=0.0,
        low_closed=True,
    ),
]

#: Factors added after scenario sets were first saved, with the value an older set stands for.
ADDED_LATER = {"friction_scale": 1.0, "delay_periods": 0.0, "actuator_lag_s": 0.0,
               **{name: 1.0 for name in FRICTION_COEFFICIENTS}}

#: All factors by name, in the order of the per-scenario CSV columns.
FACTORS = {f.name: f for f in _F}

#: Keys of the old tuning vocabulary and what replaced them (tuning ``[scenarios]``).
OLD_NAMES = {
    "mass": "m_c (kg), e.g. m_c = { uniform = [0.5, 3.0] }",
    "mass_sampling": "m_c = { loguniform = [lo, hi] } for log-uniform masses",
    "swing_deg": "start_theta1_deg and start_theta2_deg (deg); swing_deg = s was each = { uniform = [-s, s] }",
    "start_slew_deg": "start_theta_s_deg (deg)",
    "target_slew_deg": "target_theta_s_deg (deg)",
    "kick_rate": "kick_speed_deg_s and kick_direction_deg; kick_rate = r rad/s (±r on θ̇1 and θ̇2) was "
                 "kick_speed_deg_s = r·√2·180/π and kick_direction_deg = { choice = [45, 135, 225, 315] }",
    "kick_probability": "kick_time = { choice = [t, inf], weights = [p, 1 - p] } (inf: no knock)",
    "u_max": "u_max_tau_s, u_max_F_x and u_max_F_l (N·m, N, N)",
    "sensor_resolution": "quantization (a multiple of the paper's Table II resolutions)",
    "sensor_noise_std": "noise (a multiple of the paper's Table II resolutions)",
}


def factors_within(l_min: float, l_max: float) -> dict:
    """``FACTORS`` with the cable lengths (``start_l``, ``target_l``) bounded
    by a plant's (l_min, l_max), m, instead of the paper rig's."""
    return {**FACTORS, **{n: dataclasses.replace(FACTORS[n], low=float(l_min), high=float(l_max))
                          for n in ("start_l", "target_l")}}


def plant_defaults(plant, named=()) -> tuple:
    """(plant, factor specs, sensor base) that a plant file sets where ``[scenarios]``
    (or a study's ``[factors]``) names nothing: its nominal cargo, m_t and J, whether it has friction
    (``friction_scale`` then scales its own), its saturation, its delay
    and its sensors (``quantization = 1``: the file's resolutions, θ1's
    standing for both swing angles; ``noise = 1``: the file's noise σ when
    it has one, else ``noise`` multiplies the resolutions as without a
    plant).  Its per-axis actuator lags apply unless ``named`` (the factors
    the config names) holds ``actuator_lag_s``, one τ for all three axes:
    the plant returned then has no lags of its own.
    The starts and targets keep the vocabulary's defaults, which a crane of
    another size must name."""
    if "actuator_lag_s" in named:
        plant = dataclasses.replace(plant, actuator_lag=(0.0, 0.0, 0.0))
    p = plant.params
    res = plant.sensor_resolution
    specs = {"m_c": float(p.m_c), "m_t": float(p.m_t), "J": float(p.J), "friction": p.friction is not None,
             "u_max_tau_s": float(plant.u_max[0]), "u_max_F_x": float(plant.u_max[1]), "u_max_F_l": float(plant.u_max[2]),
             "delay_periods": int(plant.delay),
             "quantization": 1.0 if any(r > 0 for r in res) else 0.0}
    if plant.sensor_noise_std is not None:  # noise = 1: the file's σ (``ScenarioSet`` multiplies it)
        specs["noise"] = 1.0
    base = {"theta_s_deg": res[0] / RAD_PER_DEG, "x_mm": res[1] * 1e3, "l_mm": res[2] * 1e3, "swing_deg": res[3] / RAD_PER_DEG}
    return plant, specs, base


def scaled_friction(scale, base=None, coefficients=None):
    """The friction that the factors ``friction_scale`` and ``AXIS_fK_scale``
    give: ``base`` (a ``cranejax.Friction``; None: the paper's,
    ``cranejax.PAPER_FRICTION``) with f1 and f3 × ``scale`` (scalar, or (N,):
    then (N, 3) leaves), f2 kept, and each coefficient of each axis ×
    ``coefficients[name]`` (``FRICTION_COEFFICIENTS`` names → scalar or (N,);
    None or a missing name: 1).  The one home of "the paper's friction where
    the plant has none" for robustness studies and for tuning's ``tuned_for``
    records."""
    from ..plant.params import PAPER_FRICTION, Friction

    s = np.asarray(scale, dtype=float)[..., None]
    f = PAPER_FRICTION if base is None else base
    out = {"f1": np.asarray(f.f1) * s, "f2": np.broadcast_to(np.asarray(f.f2), s.shape[:-1] + (3,)).copy(),
           "f3": np.asarray(f.f3) * s}
    for name, (axis, k) in FRICTION_COEFFICIENTS.items():
        if coefficients is not None and name in coefficients:
            c = np.asarray(coefficients[name], dtype=float)
            out[k] = np.broadcast_to(out[k], np.broadcast_shapes(out[k].shape, c.shape + (3,))).copy()
            out[k][..., axis] *= c
    return Friction(**out)
