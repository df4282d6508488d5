"""Scenario distributions for tuning and held-out evaluation: a thin layer
over the one scenario vocabulary of the core (``cranejax.sim.factors``,
``cranejax.sim.distributions``).

``ScenarioDistribution(**specs)`` takes factor specs named and written as in
a robustness study's ``[factors]`` (``m_c = 1.2``, ``m_c = { uniform = [0.5,
3.0] }``, ``kick_time = { choice = [8.0, inf], weights = [0.3, 0.7] }`` …;
units in the names, angles in degrees) and draws a batch with the sampler a
study uses: ``sample(n, seed)`` is exactly the scenario set of a study with the
same ``[factors]``, ``study.seed = seed`` and ``samples_per_cell = n``.

Differences from a study: tuning's defaults are the robust Exp. 1 family
(``TUNING_DEFAULTS``: true mass uniform on 0.5–3 kg, θ1(0) and θ2(0) each
uniform on ±15°; every other factor the vocabulary's default, the paper's
Exp. 1); a batch is drawn, not swept (no grid / linspace); ``friction`` and
``control_period`` (from ``[simulation]``) take one fixed value, since a batch
is one compiled rollout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from cranejax.common.config import ConfigError, number
from cranejax.common.units import RAD_PER_DEG
from cranejax.robustness import ScenarioSet
from cranejax.sim.distributions import MAX_SCENARIOS, generate_columns, parse_factors
from cranejax.sim.factors import FACTORS, OLD_NAMES, TABLE_II_RESOLUTION, factors_within, plant_defaults
from cranejax.sim.fit_draws import from_config

#: Factors a tuning distribution may name; the kinds of distribution it may use.
SCENARIO_FACTORS = tuple(n for n in FACTORS if n != "control_period")
KINDS = ("value", "uniform", "loguniform", "normal", "choice")
#: Where tuning's defaults differ from the vocabulary's.
TUNING_DEFAULTS = {"m_c": {"uniform": [0.5, 3.0]}, "start_theta1_deg": {"uniform": [-15.0, 15.0]},
                   "start_theta2_deg": {"uniform": [-15.0, 15.0]}}


class ScenarioDistribution:
    """A family of Exp.-1-like scenarios in the scenario vocabulary.

    specs: factor name → spec (a value, or a table {uniform | loguniform |
    normal (+ clip) | choice (+ weights) = ...}); ``key``: the dotted config
    key that errors name (default "scenarios").  ``factors``: the parsed
    ``Distribution`` of every named or defaulted factor.
    ``plant_from_fit``: a fit.json path (relative to the working folder) or
    the resolved dict of ``cranejax.sim.fit_draws.resolve``; its draws fill
    m_t, J and the per-axis friction factors (``fit``).  Raises
    ``ConfigError`` (a ValueError) naming the key of a bad spec, and for an
    old tuning key the name of its replacement.
    """

    def __init__(self, key: str = "scenarios", sensor_base: dict | None = None, plant=None, plant_from_fit=None,
                 **specs):
        #: the nominal crane (``cranejax.plant.PlantDescription``; None: the paper's rig)
        self.plant = plant
        named = set(specs)
        #: the resolutions ``quantization`` and ``noise`` multiply (a study's [sensors]; default Table II)
        self.sensor_base = dict(TABLE_II_RESOLUTION if sensor_base is None else sensor_base)
        defaults = dict(TUNING_DEFAULTS)
        table = None
        if plant is not None:
            plant, specs_of_plant, base = plant_defaults(plant, specs)
            self.plant = plant
            defaults = {n: TUNING_DEFAULTS[n] for n in ("start_theta1_deg", "start_theta2_deg")} | specs_of_plant
            self.sensor_base = base if sensor_base is None else self.sensor_base
            table = factors_within(plant.params.l_min, plant.params.l_max)
        specs = {**defaults, **specs}
        period = specs.pop("control_period", 0.005)
        self.factors = parse_factors(key, specs, SCENARIO_FACTORS, KINDS, renamed=OLD_NAMES, table=table)
        if "friction" in self.factors and self.factors["friction"].kind != "value":
            raise ConfigError(f"{key}.friction: must be a fixed true or false (one batch is one compiled rollout)")
        self.factors["control_period"] = parse_factors(key, {"control_period": period}, kinds=("value",))["control_period"]
        #: plants drawn from a fit's mean and covariance (``cranejax.sim.fit_draws``), or None
        self.fit = None
        if plant_from_fit is not None:
            k = f"{key}.plant_from_fit"
            self.fit = from_config(k, plant_from_fit, None if self.plant is None else self.plant.params.friction, named)
            if self.fit.has_friction and not self.friction:
                raise ConfigError(f"{k}: the fit has friction coefficients, but {key}.friction is false")

    @property
    def friction(self) -> bool:
        """Whether the plant has the paper's friction (one value for the whole batch)."""
        d = self.factors.get("friction")
        return bool(d.args[0]) if d is not None else FACTORS["friction"].default

    @property
    def max_delay(self) -> int:
        """The longest measurement delay a draw can have, control periods (0: none)."""
        d = self.factors.get("delay_periods")
        return 0 if d is None else int(max(d.args))

    def to_dict(self) -> dict:
        out = {n: d.to_dict() for n, d in self.factors.items()}
        if self.fit is not None:
            out["plant_from_fit"] = self.fit.to_dict()
        return out

    def nominal_target(self):
        """(θsd rad, x_d m, l_d m) at the middle of the target distributions."""
        mid = {n: self.factors[n].middle if n in self.factors else FACTORS[n].default
               for n in ("target_theta_s_deg", "target_x", "target_l")}
        return (mid["target_theta_s_deg"] * RAD_PER_DEG, mid["target_x"], mid["target_l"])

    def scenario_set(self, n: int, seed) -> ScenarioSet:
        """The factor table of ``n`` scenarios drawn from ``seed`` (an int or a
        sequence of ints, e.g. [run seed, iteration])."""
        n = number(1, MAX_SCENARIOS, integer=True)("batch size", n)
        return ScenarioSet(*generate_columns(self.factors, seed, n, joint=self.fit), sensor_base=self.sensor_base,
                           plant=self.plant)

    def sample(self, n: int, seed) -> "cranejax.Scenario":  # noqa: F821
        """A batch of ``n`` scenarios (jax arrays, leading axis n) drawn from ``seed``."""
        return jax.tree.map(jnp.asarray, self.scenario_set(n, seed).to_scenarios(np.arange(n)))
