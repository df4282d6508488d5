"""The sanctioned inner surface of the core, for benchmarks and tests.

Nothing outside ``cranejax/`` imports a private name (``_x``) of a cranejax
module (``tests/test_layout.py`` checks it); what benchmarks and tests need
below the public API is re-exported here under a public name.  Unlike the
facade, these names may change with the core: they are for this repository's
benchmarks and tests, not for users.

Loop (``cranejax.sim.rollout``; shapes for one scenario, batch-minor inside
the loop):

    SimState, STATE_AXES          the carry (q, dq, controller state, held u,
                                  period index k, failure reason and time;
                                  delay buffer and applied input when on)
    Loop, loop_axes               what every stage reads besides the state
    init_state, period, record    t = 0, one control period, one sample
    guard_gradients, apply_kick, control, plant_steps, continuous_step,
    check_failure_and_freeze      the stages of ``period``, in that order
    measurement, failure_code     sensors; the FAIL_REASONS code of a state
    batch_minor, over_batch       the loop's layout; a stage mapped over it
    SimConfig, make_config, Features, features_of
                                  static time and compile settings
    cast, rollout_jit             dtype cast; the jitted rollout
                                  (controller, scenarios, cfg, batched, feats, n_shards)

Plant (``cranejax.plant.dynamics``, ``cranejax.sim.integrate``; "rows" are
tuples of one array per coordinate):

    rows, trig                    (..., n) array -> n rows; (sin θ1, cos θ1, sin θ2, cos θ2)
    accelerations, accelerations_vjp
    rk4, rotate, plant_step, plant_step_rows, plant_steps_rows
    friction                      the IMEX friction step (``cranejax.sim.friction``)
    smooth_step                   the frictionless RK4 step with its hand-written adjoint
    swapped_adjoint(bwd)          context manager: trace that step with another backward rule
    sum_to                        reduce a cotangent to its primal's shape

Modules whose constants tests set with ``monkeypatch``: ``fusion``
(``MIN_BATCH``, ``runtime_token``), ``sharding`` (``TILE_MAX``, ``tile_size``).
"""

from __future__ import annotations

from .plant.dynamics import _rows as rows
from .plant.dynamics import _trig as trig
from .plant.dynamics import accelerations, accelerations_vjp
from .plant.trig import rotate
from .sim import friction, fusion, sharding
from .sim.integrate import _smooth_step as smooth_step
from .sim.integrate import _sum_to as sum_to
from .sim.integrate import (
    plant_step,
    plant_step_rows,
    plant_steps_rows,
    rk4,
    swapped_adjoint,
)
from .sim.rollout import (
    STATE_AXES,
    Features,
    Loop,
    SimConfig,
    SimState,
    apply_kick,
    batch_minor,
    check_failure_and_freeze,
    continuous_step,
    control,
    failure_code,
    features_of,
    guard_gradients,
    init_state,
    loop_axes,
    make_config,
    measurement,
    over_batch,
    period,
    plant_steps,
    record,
)
from .sim.rollout import _cast as cast
from .sim.rollout import _rollout_jit as rollout_jit

__all__ = [
    "SimState", "STATE_AXES", "Loop", "loop_axes", "init_state", "period", "record",
    "guard_gradients", "apply_kick", "control", "plant_steps", "continuous_step", "check_failure_and_freeze",
    "measurement", "failure_code", "batch_minor", "over_batch", "SimConfig", "make_config", "Features",
    "features_of", "cast", "rollout_jit",
    "rows", "trig", "accelerations", "accelerations_vjp", "rk4", "rotate", "friction",
    "plant_step", "plant_step_rows", "plant_steps_rows", "smooth_step", "swapped_adjoint", "sum_to",
    "fusion", "sharding",
]
