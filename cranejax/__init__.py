"""cranejax: a differentiable JAX simulator of a 5-DOF varying-cable-length
tower crane under the adaptive output-feedback controller of Wu, Sun, Chen and
Fang, with the LQR baseline and the paper's experiments.

Public API (see docs/api/cranejax.md)::

    CraneParams, Friction, PAPER_FRICTION          plant parameters
    mass_matrix, bias_forces, forward_dynamics     closed-form equations of motion
    Controller, Measurement, rk4_advance           the controller interface (a Protocol)
    Gains, PAPER_GAINS, AdaptiveController         the paper's law (eqs. 5–15)
    SwingFeedbackController, EnhancedCouplingController, ScheduledController
                                                   swing-aware laws (measured θ1, θ2)
    FrictionSwingController, IntegralState         swing feedback + Coulomb compensation + integral
    LQRController, lqr_gains, PAPER_LQR_GAINS      the LQR baseline
    build_controller, LAWS                         a controller from options
    save_controller, load_controller,              self-describing controller files (law, options,
    controller_to_dict, controller_from_dict       parameters; old gains files load as the paper's law)
    Scenario, scenario, stack_scenarios            what to simulate
    scenarios_from_arrays                          a validated batch straight from arrays
    simulate, Trajectory, FAIL_REASONS             closed-loop rollouts
    TimeSettings                                   validated time settings
    use_all_cores                                  every usable core as a JAX CPU device (call first)
    enable_cache                                   the persistent compilation cache (docs/startup.md)
    experiments                                    the paper's presets
    metrics, rest_point, lyapunov                  analysis
    RAD_PER_DEG, DEG_PER_RAD                       degree/radian factors (cranejax.common.units)

Every name is imported on first use (``import cranejax`` alone does not start
JAX); ``from cranejax import simulate`` and ``dir(cranejax)`` work as usual.
"""

from typing import TYPE_CHECKING

from .common import lazy

if TYPE_CHECKING:  # the public names, imported on first use (cranejax.common.lazy)
    from .common.units import RAD_PER_DEG, DEG_PER_RAD
    from .plant.params import CraneParams, Friction, PAPER_FRICTION
    from .plant.batching import mass_matrix, bias_forces, forward_dynamics
    from .plant.lagrangian import (
        kinetic_energy,
        potential_energy,
        total_energy,
        cargo_position,
        lagrangian_mass_matrix,
        lagrangian_bias_forces,
        lagrangian_forward_dynamics,
    )
    from .control.gains import Gains, PAPER_GAINS
    from .control.base import Controller, Measurement, rk4_advance
    from .control.adaptive import AdaptiveController, AdaptiveState
    from .control.swing import SwingFeedbackController, EnhancedCouplingController
    from .control.scheduled import ScheduledController
    from .control.friction_law import FrictionSwingController, IntegralState
    from .control.lqr import LQRController, lqr_gains, linearise, PAPER_LQR_GAINS
    from .control.build import LAWS, build_controller
    from .control.files import controller_from_dict, controller_to_dict, load_controller, save_controller
    from .sim.scenario import Scenario, scenario, scenarios_from_arrays, stack_scenarios, index_scenarios
    from .sim.rollout import FAIL_REASONS, Trajectory, simulate
    from .sim.timing import TimeSettings
    from .common.devices import use_all_cores
    from .analysis.equilibrium import rest_point, lyapunov
    from .analysis import metrics
    from . import experiments
    from .common.cache import enable_cache

__all__ = [
    "CraneParams", "Friction", "PAPER_FRICTION",
    "mass_matrix", "bias_forces", "forward_dynamics",
    "kinetic_energy", "potential_energy", "total_energy", "cargo_position",
    "lagrangian_mass_matrix", "lagrangian_bias_forces", "lagrangian_forward_dynamics",
    "Gains", "PAPER_GAINS", "Controller", "Measurement", "rk4_advance", "AdaptiveController", "AdaptiveState",
    "SwingFeedbackController", "EnhancedCouplingController", "ScheduledController",
    "FrictionSwingController", "IntegralState",
    "LQRController", "lqr_gains", "linearise", "PAPER_LQR_GAINS", "build_controller", "LAWS",
    "controller_to_dict", "controller_from_dict", "save_controller", "load_controller",
    "Scenario", "scenario", "scenarios_from_arrays", "stack_scenarios", "index_scenarios",
    "Trajectory", "simulate", "TimeSettings", "FAIL_REASONS", "rest_point", "lyapunov", "metrics", "experiments",
    "RAD_PER_DEG", "DEG_PER_RAD", "use_all_cores", "enable_cache",
]

__getattr__, __dir__ = lazy.facade(__name__, __file__)
del TYPE_CHECKING, lazy
