"""cranejax: a differentiable JAX simulator of a 5-DOF varying-cable-length
tower crane under the adaptive output-feedback controller of Wu, Sun, Chen and
Fang, with the LQR baseline and the paper's experiments.

Public API (see docs/api/cranejax.md)::

    CraneParams, Friction, PAPER_FRICTION          plant parameters
    mass_matrix, bias_forces, forward_dynamics     closed-form equations of motion
    Controller, Measurement, rk4_advance           the controller interface (a Protocol)
    Gains, PAPER_GAINS, AdaptiveController         the paper's law (eqs. 5–15)
    DAMPED_GAINS                                   its hand-damped gains (docs/damped_gains.json)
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
    from . import experiments
    from .analysis import metrics
    from .analysis.equilibrium import lyapunov, rest_point
    from .common.cache import enable_cache
    from .common.devices import use_all_cores
    from .common.units import DEG_PER_RAD, RAD_PER_DEG
    from .control.adaptive import AdaptiveController, AdaptiveState
    from .control.base import Controller, Measurement, rk4_advance
    from .control.build import LAWS, build_controller
    from .control.files import controller_from_dict, controller_to_dict, load_controller, save_controller
    from .control.friction_law import FrictionSwingController, IntegralState
    from .control.gains import DAMPED_GAINS, PAPER_GAINS, Gains
    from .control.lqr import PAPER_LQR_GAINS, LQRController, linearise, lqr_gains
    from .control.scheduled import ScheduledController
    from .control.swing import EnhancedCouplingController, SwingFeedbackController
    from .plant.batching import bias_forces, forward_dynamics, mass_matrix
    from .plant.lagrangian import (
        cargo_position,
        kinetic_energy,
        lagrangian_bias_forces,
        lagrangian_forward_dynamics,
        lagrangian_mass_matrix,
        potential_energy,
        total_energy,
    )
    from .plant.params import PAPER_FRICTION, CraneParams, Friction
    from .sim.rollout import FAIL_REASONS, Trajectory, simulate
    from .sim.scenario import Scenario, index_scenarios, scenario, scenarios_from_arrays, stack_scenarios
    from .sim.timing import TimeSettings

__all__ = [
    "CraneParams", "Friction", "PAPER_FRICTION",
    "mass_matrix", "bias_forces", "forward_dynamics",
    "kinetic_energy", "potential_energy", "total_energy", "cargo_position",
    "lagrangian_mass_matrix", "lagrangian_bias_forces", "lagrangian_forward_dynamics",
    "Gains", "PAPER_GAINS", "DAMPED_GAINS", "Controller", "Measurement", "rk4_advance", "AdaptiveController", "AdaptiveState",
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
