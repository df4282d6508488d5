"""Self-describing controller files: a controller as strict JSON, and back.

A controller file names the law, its options and its tuned parameters, so
``cranejax simulate --gains FILE`` and a robustness study's ``gains = FILE``
replay exactly that controller with no further flags::

    {"format": "cranejax.controller/1",
     "law": "swing_feedback",                        # a name in cranejax.LAWS
     "options": {"g": 9.8, "l_min": 0.01, "l_max": 1.0, "mcp0": 0.0,
                 "friction_feedforward": false,      # or {"f1": [3], "f2": [3], "f3": [3]}
                 "filter_init": "plant", "estimator": "integral"},
     "params": {"gains": {"kp": [3], "kv1": [3], "kv2": [3], "phi": [3], "mv": [3],
                          "km1": x, "km2": x, "kl": x},
                "k_swing": [2]}}

``params`` holds the law's class's ``PARAMS`` leaves (``gains`` as
``Gains.to_dict``, ``k_swing`` (2,), ``lam`` (2,), ``schedule`` (17, 8) as
nested lists); ``options`` every other dataclass field of the class (for the
scheduled law also ``l_center``, ``l_scale``, ``m_center``, ``m_scale``).  The
LQR is a law too: params ``{"k": [10]}``, options ``m_nominal`` (kg), ``g``.

An optional ``tuned_for`` object records what the controller was tuned on
(``cranejax tune`` writes it; files without it load as before)::

    "tuned_for": {"plant": {"m_t": 8.0, "J": 6.8, "friction": false, ...},
                  "envelope": {"m_c": [0.5, 3.0], "start_l": [0.3, 0.4], "target_l": [0.45, 0.55],
                               "friction": false, "quantization": 1.0, "noise": 0.0,
                               "control_period": 0.005, ...},
                  "source": "configs/tune_exp1_swing.toml"}

``plant`` holds numbers and booleans; ``envelope`` a [low, high] pair of
numbers (the range the training scenarios were drawn from), a number or a
boolean per scenario factor, in the units of the factor names of
``cranejax robustness``.  ``tuned_for(data)`` reads it; ``cranejax simulate``
warns when a run leaves it (``cranejax.control.envelope``).
Nothing is per law: the fields, their shapes and ``PARAMS`` are read from the
registry entry's ``template`` (``cranejax.control.build.Law``).  Floats are
written with ``repr`` precision, so a float64 controller round-trips exactly.

Reading is strict: ``format`` and ``law`` are required; a missing option or
parameter takes the law's default (missing gain fields the paper's); unknown
keys, wrong shapes, strings or booleans for numbers, NaN and ±inf raise
``ConfigError`` with one line naming the file and the key, e.g.
``best.json: params.k_swing must be a list of 2 numbers, got "a"``.

An old gains file (a flat object of ``Gains`` fields, as ``Gains.save`` and
earlier tuners wrote) still loads: the paper's law ("proposed", default
options) with those gains, missing fields the paper's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os

import numpy as np

from ..common import jsonio
from ..common.config import ConfigError
from ..plant.params import Friction
from .fileformat import FORMAT, TOP_KEYS, is_self_describing, read  # noqa: F401 (re-exported)
from .gains import Gains

#: The fields of a ``Friction`` model, each (3,) (slew, trolley, hoist).
FRICTION_FIELDS = tuple(f.name for f in dataclasses.fields(Friction))


def _laws():
    from .build import LAWS  # build imports every law; files is imported by the facade after it

    return LAWS


def law_of(controller) -> str:
    """The ``LAWS`` name whose class is exactly ``type(controller)``; raises
    ``ConfigError`` for a controller of no registered, saveable law."""
    for name, entry in _laws().items():
        if entry.template is not None and type(entry.template()) is type(controller):
            return name
    raise ConfigError(f"controller: {type(controller).__name__} is not the class of a registered law with a "
                      "template (cranejax.control.build.register_law); it cannot be saved")


def _split(template):
    """(params, options): the field names of the template's class, PARAMS first."""
    names = [f.name for f in dataclasses.fields(template)]
    params = [n for n in getattr(type(template), "PARAMS", {}) if n in names]
    return params, [n for n in names if n not in params]


def _encode(name, value):
    if name == "friction_feedforward":
        return False if value is None else {f: np.asarray(getattr(value, f), float).tolist() for f in FRICTION_FIELDS}
    if isinstance(value, Gains):
        return value.to_dict()
    if isinstance(value, str):
        return value
    arr = np.asarray(value, dtype=float)
    return arr.tolist() if arr.ndim else float(arr)


def controller_to_dict(controller) -> dict:
    """The file form of ``controller`` (see the module docstring), JSON-ready."""
    law = law_of(controller)
    params, options = _split(controller)
    return {"format": FORMAT, "law": law,
            "options": {n: _encode(n, getattr(controller, n)) for n in options},
            "params": {n: _encode(n, getattr(controller, n)) for n in params}}


# ------------------------------------------------------------------ reading
def _show(value, limit: int = 80) -> str:
    """A value as written in JSON (NaN as NaN), cut to ``limit`` characters."""
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)


def _array(key, value, shape):
    """A float64 array of ``shape`` from nested lists of finite numbers."""
    if not shape:
        if not _is_number(value):
            raise ConfigError(f"{key} must be a finite number, got {_show(value)}")
        return float(value)
    what = f"a list of {shape[0]} numbers" if len(shape) == 1 else \
        f"a list of {shape[0]} lists of {' x '.join(map(str, shape[1:]))} numbers"
    if not isinstance(value, list) or len(value) != shape[0]:
        raise ConfigError(f"{key} must be {what}, got {_show(value)}")
    return np.asarray([_array(f"{key}[{i}]", v, shape[1:]) for i, v in enumerate(value)], dtype=float)


def decode_field(key, name, value, default):
    """The constructor argument of field ``name`` from its JSON ``value``;
    ``default`` is the template's value (its type and shape)."""
    if name == "friction_feedforward":
        if value is False:
            return None
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be false or an object of Friction fields "
                              f"{', '.join(FRICTION_FIELDS)}, got {_show(value)}")
        _check_keys(key, value, FRICTION_FIELDS)
        missing = [f for f in FRICTION_FIELDS if f not in value]
        if missing:
            raise ConfigError(f"{key}.{missing[0]}: missing (a Friction needs {', '.join(FRICTION_FIELDS)})")
        arrays = {f: _array(f"{key}.{f}", value[f], (3,)) for f in FRICTION_FIELDS}
        try:
            return Friction(**arrays)
        except ValueError as exc:
            raise ConfigError(f"{key}: {exc}") from None
    if isinstance(default, Gains):
        return Gains.from_dict(value, source=key) if isinstance(value, dict) else _not_object(key, value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {_show(value)}")
        return value
    return _array(key, value, np.shape(default))


def _not_object(key, value):
    raise ConfigError(f"{key} must be an object of Gains fields, got {_show(value)}")


def _check_keys(key, got: dict, allowed) -> None:
    for k in got:
        if k not in allowed:
            raise ConfigError(f"{key}.{k}: unknown key; allowed: {', '.join(allowed)}")


def controller_or_gains(data, source: str | None = None):
    """What a file's object holds, told apart here for every reader: the controller of a
    controller file, or the ``Gains`` of an old flat gains file (missing fields the
    paper's).  ``source`` (e.g. the file name) starts every error message.  Raises
    ``ConfigError``."""
    if not is_self_describing(data):
        return Gains.from_dict(data, source=source)
    at = f"{source}: " if source else ""
    for k in data:
        if k not in TOP_KEYS:
            raise ConfigError(f"{at}{k}: unknown key; allowed: {', '.join(TOP_KEYS)}")
    if data.get("format") != FORMAT:
        what = "missing" if "format" not in data else f"unsupported {_show(data['format'])}"
        raise ConfigError(f"{at}format: {what}; expected {_show(FORMAT)}")
    laws = _laws()
    law = data.get("law")
    entry = laws.get(law) if isinstance(law, str) else None
    if entry is None or entry.template is None:
        saveable = sorted(n for n, e in laws.items() if e.template is not None)
        raise ConfigError(f"{at}law: must be one of {saveable}, got {_show(law) if 'law' in data else 'nothing'}")
    if "tuned_for" in data:
        tuned_for(data, source)  # checked here, so a bad record fails at load time
    template = entry.template()
    params, options = _split(template)
    kwargs = {}
    for section, names in (("options", options), ("params", params)):
        given = data.get(section, {})
        if not isinstance(given, dict):
            raise ConfigError(f"{at}{section} must be an object, got {_show(given)}")
        _check_keys(f"{at}{section}", given, names)
        for n in names:
            if n in given:
                kwargs[n] = decode_field(f"{at}{section}.{n}", n, given[n], getattr(template, n))
    try:
        return type(template)(**{**{n: getattr(template, n) for n in params + options}, **kwargs})
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{at}{exc}") from None


def controller_from_dict(data, source: str | None = None):
    """The controller a file's object describes (a self-describing one, or an
    old flat gains object: the paper's law with those gains; ``controller_or_gains``)."""
    got = controller_or_gains(data, source)
    if isinstance(got, Gains):
        from .build import build_controller

        return build_controller("proposed", gains=got)
    return got


def save_controller(controller, path, tuned_for: dict | None = None) -> None:
    """Write ``controller`` to ``path`` as a strict-JSON controller file
    (atomic, ``cranejax.common.jsonio.write``), with the ``tuned_for``
    record when given (see the module docstring)."""
    data = controller_to_dict(controller)
    if tuned_for is not None:
        data["tuned_for"] = check_tuned_for(tuned_for, "tuned_for")
    jsonio.write(path, data)


def _record_value(key, v):
    if isinstance(v, bool) or _is_number(v) or v is None or isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_number(x) for x in v):
        return [float(v[0]), float(v[1])]
    if isinstance(v, dict):
        return {str(k): _record_value(f"{key}.{k}", x) for k, x in v.items()}
    raise ConfigError(f"{key} must be a number, a boolean, a string, a [low, high] pair or an object, got {_show(v)}")


def check_tuned_for(record, key: str = "tuned_for") -> dict:
    """A ``tuned_for`` record checked and normalised (see the module docstring); ConfigError naming the key."""
    if not isinstance(record, dict):
        raise ConfigError(f"{key} must be an object with plant, envelope (and source), got {_show(record)}")
    _check_keys(key, record, ("plant", "envelope", "source"))
    out = {}
    for section in ("plant", "envelope"):
        part = record.get(section, {})
        if not isinstance(part, dict):
            raise ConfigError(f"{key}.{section} must be an object, got {_show(part)}")
        out[section] = {str(k): _record_value(f"{key}.{section}.{k}", v) for k, v in part.items()}
    if "source" in record:
        if not isinstance(record["source"], str):
            raise ConfigError(f"{key}.source must be a string, got {_show(record['source'])}")
        out["source"] = record["source"]
    return out


def tuned_for(data, source: str | None = None) -> dict | None:
    """The checked ``tuned_for`` record of a controller file's object, or
    None when the file has none (old files, hand-built controllers)."""
    if not isinstance(data, dict) or "tuned_for" not in data:  # "tuned_for" makes a file self-describing
        return None
    return check_tuned_for(data["tuned_for"], f"{source}: tuned_for" if source else "tuned_for")


def load_controller(path):
    """The controller of the file at ``path`` (self-describing or an old gains
    file); errors name the file as given and the key."""
    return controller_from_dict(read(path), source=os.fspath(path))
