"""The paper's experiments (Section IV) as presets.

Each preset gives the scenario for the proposed law and for the LQR run (the
paper's Exp. 3 case 1 started the LQR run from different swings), the
duration, and a description.  ``get(name, controller)`` returns a ready
(controller, scenario) pair with the paper's gains or the LQR designed on the
nominal 1 kg plant.

Exp. 3 case 2 (a knock with a stick at "about 8 s") is modelled as an
instantaneous change of the swing rates at t = 8 s: Δθ̇1 = Δθ̇2 = 0.4 rad/s,
which at l = 0.5 m is a swing of about 5° amplitude (0.4/√(g/l) rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .common.units import RAD_PER_DEG
from .control.build import build_controller  # NOMINAL_MASS (kg) kept importable from here
from .plant.params import CraneParams
from .sim.scenario import Scenario, scenario

KICK_DQ = (0.0, 0.0, 0.0, 0.4, 0.4)  # rad/s on (θ̇1, θ̇2) for Exp. 3b
KICK_TIME = 8.0  # s


@dataclass(frozen=True)
class Experiment:
    name: str
    description: str
    m_c: float  # true cargo mass, kg
    start: tuple  # (θs rad, x m, l m, θ1 rad, θ2 rad) for the proposed law
    start_lqr: tuple  # the same for the LQR run
    target: tuple = (45 * RAD_PER_DEG, 0.5, 0.5)
    kick_time: float = math.inf
    kick_dq: tuple = (0.0,) * 5
    duration: float = 30.0


_REST = (0.0, 0.0, 0.3, 0.0, 0.0)

EXPERIMENTS = {
    "1": Experiment("1", "Exp. 1: θs 0→45°, x 0→0.5 m, l 0.3→0.5 m, m_c = 1 kg", 1.0, _REST, _REST),
    "2": Experiment("2", "Exp. 2: as Exp. 1 with true m_c = 1.5 kg (nominal 1 kg)", 1.5, _REST, _REST),
    "3a": Experiment(
        "3a", "Exp. 3 case 1: initial swings θ1 = 13.78°, θ2 = −16.99° (LQR: 11.16°, −10.22°)", 1.0,
        (0.0, 0.0, 0.3, 13.78 * RAD_PER_DEG, -16.99 * RAD_PER_DEG), (0.0, 0.0, 0.3, 11.16 * RAD_PER_DEG, -10.22 * RAD_PER_DEG),
    ),
    "3b": Experiment(
        "3b", "Exp. 3 case 2: a knock on the cargo at 8 s (Δθ̇1 = Δθ̇2 = 0.4 rad/s)", 1.0, _REST, _REST,
        kick_time=KICK_TIME, kick_dq=KICK_DQ,
    ),
}

CONTROLLERS = ("proposed", "lqr")


def get_experiment(name: str) -> Experiment:
    """The preset called ``name`` ('1', '2', '3a', '3b')."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose one of {sorted(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def make_scenario(exp: Experiment, controller: str = "proposed", plant: CraneParams | None = None, **overrides) -> Scenario:
    """The preset's scenario for ``controller`` ('proposed' or 'lqr');
    keyword ``overrides`` go to ``cranejax.scenario``."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose one of {CONTROLLERS}")
    kw = dict(
        plant=plant, m_c=exp.m_c, start=exp.start if controller == "proposed" else exp.start_lqr,
        target=exp.target, kick_time=exp.kick_time, kick_dq=exp.kick_dq,
    )
    kw.update(overrides)
    return scenario(**kw)


def make_controller(
    controller: str = "proposed", target=(45 * RAD_PER_DEG, 0.5, 0.5), nominal: CraneParams | None = None, **options
):
    """The paper's controller: 'proposed' (``build_controller('proposed', **options)``)
    or 'lqr' (designed about ``target`` on the nominal plant, m_c = 1 kg)."""
    if controller == "proposed":
        return build_controller("proposed", **options)
    if controller == "lqr":
        return build_controller("lqr", design_target=target, params=nominal)
    raise ValueError(f"unknown controller {controller!r}; choose one of {CONTROLLERS}")


def get(name: str, controller: str = "proposed", plant: CraneParams | None = None):
    """(controller, scenario, duration_s) for experiment ``name``."""
    exp = get_experiment(name)
    return make_controller(controller, exp.target), make_scenario(exp, controller, plant), exp.duration
