"""The options of the adaptive-family laws that every front end offers, in one place:
``cranejax simulate``'s flags, the robustness config's ``[controllers.NAME]`` keys and the
tuning config's ``[controller]`` keys take their names, allowed values and defaults from here
(and ``AdaptiveController`` checks its fields against the same values).

Plain Python (no JAX), so that building a command-line parser stays light."""

from __future__ import annotations

#: The virtual filter's start: "paper" (θsv = 0, xv = 0, lv = l(0), as printed) or "plant" (q_v = q(0)).
FILTER_INITS = ("paper", "plant")
#: The mass estimator: "paper" (eq. 14) or "integral" (m̂ = m̂cp0 + km2∫e_l dt).
ESTIMATORS = ("paper", "integral")
#: Each option's default (``AdaptiveController``'s).
DEFAULTS = {"estimator": "paper", "filter_init": "paper", "mcp0": 0.0, "friction_feedforward": False}


def config_schema(friction_feedforward) -> dict:
    """The options as a ``cranejax.common.config.section`` schema; ``friction_feedforward``:
    its validator (a front end's own: a boolean, or with "auto")."""
    from ..common.config import choice, number

    return {"estimator": (choice(*ESTIMATORS), DEFAULTS["estimator"]),
            "filter_init": (choice(*FILTER_INITS), DEFAULTS["filter_init"]),
            "mcp0": (number(), DEFAULTS["mcp0"]),
            "friction_feedforward": (friction_feedforward, DEFAULTS["friction_feedforward"])}
