"""One way to build a controller from options: ``build_controller``.

A *law* is a name in the registry ``LAWS`` with a builder and the options it
takes.  Built in:

- ``"proposed"``: the paper's adaptive law, ``AdaptiveController`` (eqs. 5–15).
  Options: gains (a ``Gains``, ``"paper"``/None = ``PAPER_GAINS``, a mapping of
  Gains fields, missing ones from the paper, or the path of a gains JSON file),
  estimator ("paper" | "integral"), filter_init ("paper" | "plant"), mcp0 (kg),
  friction_feedforward (False/None: off, True: the paper's identified
  friction ``PAPER_FRICTION``, or a ``Friction``), and the remaining
  ``AdaptiveController`` fields g (m/s²), l_min, l_max (m).  Unset options take
  ``AdaptiveController``'s defaults.
- ``"lqr"``: the LQR baseline, ``LQRController.design`` (Section IV).
  Options: design_target (θsd rad, x_d m, l_d m; default the Exp. 1 target
  (π/4, 0.5, 0.5)), params (the nominal plant the design linearises; default
  ``CraneParams(m_c=NOMINAL_MASS)``), nominal_m_c (kg; replaces params.m_c).

A new law is one ``register_law`` call (or ``LAWS`` entry); every front end
(``cranejax simulate``, the robustness and tuning configs, ``experiments``)
builds through ``build_controller`` and so gets it.

Bad options raise ``ConfigError`` (a ``ValueError``) starting with the option
name, e.g. ``law: unknown controller law 'pid'; choose one of ['enhanced_coupling', 'lqr', ...]``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Callable, NamedTuple

import numpy as np

from ..common.config import ConfigError
from ..plant.params import PAPER_FRICTION, CraneParams, Friction
from . import fileformat
from .adaptive import AdaptiveController
from .friction_law import FrictionSwingController
from .gains import PAPER_GAINS, Gains
from .lqr import LQRController
from .scheduled import ScheduledController
from .swing import EnhancedCouplingController, SwingFeedbackController

#: Cargo mass the LQR's design and gravity compensation assume by default, kg.
NOMINAL_MASS = 1.0


class Law(NamedTuple):
    """A registry entry: ``build(**options)`` returns the controller;
    ``options`` are the keyword names it accepts; ``template()`` returns a
    default instance of the law's class, whose dataclass fields, ``PARAMS``
    and array shapes are what a controller file holds
    (``cranejax.control.files``; None: the law cannot be saved to a file)."""

    build: Callable
    options: tuple
    description: str = ""
    template: Callable | None = None


LAWS: dict[str, Law] = {}


def register_law(name: str, build: Callable, options, description: str = "", template: Callable | None = None) -> None:
    """Add (or replace) the law ``name``: ``build(**options) -> controller``;
    ``template() -> controller`` makes it saveable (see ``Law``)."""
    LAWS[name] = Law(build, tuple(options), description, template)


def build_controller(law: str = "proposed", **options):
    """The controller of ``law`` ("proposed", "lqr", or any registered law)
    built from keyword ``options`` (see the module docstring).  Raises
    ``ConfigError`` for an unknown law or an option the law does not take."""
    entry = LAWS.get(law)
    if entry is None:
        raise ConfigError(f"law: unknown controller law {law!r}; choose one of {sorted(LAWS)}")
    unknown = [k for k in options if k not in entry.options]
    if unknown:
        raise ConfigError(f"{unknown[0]}: not an option of the {law!r} law; allowed: {', '.join(entry.options)}")
    return entry.build(**options)


def resolve_gains(gains) -> Gains:
    """A ``Gains`` from: a ``Gains``; None or "paper" (``PAPER_GAINS``); a
    mapping of Gains fields (missing ones from the paper); an old gains JSON
    path (a controller file is refused: it fixes more than the gains)."""
    if gains is None or (isinstance(gains, str) and gains == "paper"):
        return PAPER_GAINS
    if isinstance(gains, Gains):
        return gains
    if isinstance(gains, Mapping):
        return Gains.from_dict(dict(gains))
    if isinstance(gains, (str, os.PathLike)):
        data = fileformat.read(gains)
        if fileformat.is_self_describing(data):  # its options too: never only its gains, silently
            raise ConfigError(f"gains: {os.fspath(gains)} is a controller file (law {data.get('law')!r}, its options "
                              "and parameters); load it whole with cranejax.load_controller")
        return Gains.from_dict(data, source=os.fspath(gains))
    raise ConfigError(f"gains: expected a Gains, \"paper\", a mapping of gain fields or a gains JSON path, got {gains!r}")


def resolve_friction_feedforward(value) -> Friction | None:
    """None for False/None, ``PAPER_FRICTION`` for True, a ``Friction`` as is."""
    if value is None or value is False:
        return None
    if value is True:
        return PAPER_FRICTION
    if isinstance(value, Friction):
        return value
    raise ConfigError(f"friction_feedforward: expected true, false or a Friction, got {value!r}")


def _adaptive(cls):
    """The builder of an adaptive-family law ``cls`` (the paper's or a swing-aware one)."""

    def build(gains=None, friction_feedforward=False, **options):
        try:
            return cls(gains=resolve_gains(gains),
                       friction_feedforward=resolve_friction_feedforward(friction_feedforward), **options)
        except (ValueError, TypeError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(str(exc)) from None

    return build


def _fields(cls):
    return [f.name for f in dataclasses.fields(cls)]


def _lqr(design_target=None, params: CraneParams | None = None, nominal_m_c=None) -> LQRController:
    params = CraneParams(m_c=NOMINAL_MASS) if params is None else params
    if nominal_m_c is not None:
        params = params.replace(m_c=nominal_m_c)
    if design_target is None:
        return LQRController.design(params)
    target = np.asarray(design_target, dtype=float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise ConfigError(f"design_target: expected 3 finite numbers (θsd rad, x_d m, l_d m), got {design_target!r}")
    return LQRController.design(params, target)


for _name, _cls, _what in (
        ("proposed", AdaptiveController, "the paper's adaptive output-feedback law (eqs. 5–15)"),
        ("swing_feedback", SwingFeedbackController,
         "the paper's law plus swing-angle feedback on slew and trolley (k_swing)"),
        ("enhanced_coupling", EnhancedCouplingController,
         "the paper's law on composite signals θs + λ·θ2, x + λ·θ1 (lam)"),
        ("scheduled", ScheduledController,
         "swing feedback with gains scheduled on cable length and mass estimate (schedule)"),
        ("friction_swing", FrictionSwingController,
         "swing feedback plus clamped integral action on slew and trolley (k_i, i_limit): reaches the target "
         "under Coulomb friction")):
    register_law(_name, _adaptive(_cls), _fields(_cls), _what, template=_cls)
register_law("lqr", _lqr, ("design_target", "params", "nominal_m_c"),
             "the LQR baseline of Section IV, designed on a nominal plant",
             template=lambda: LQRController(k=np.zeros(10)))
del _name, _cls, _what
