"""The strict JSON writer every output goes through: NaN → null, ±inf →
"inf"/"-inf", never NaN/Infinity/-null; read back by ``jsonio.loads``."""

import json
import math

import numpy as np
import pytest

from cranejax.common import jsonio


def test_non_finite_floats_are_encoded_as_documented(tmp_path, strict_json):
    obj = {"nan": math.nan, "inf": math.inf, "neg": -math.inf, "f32": np.float32(-np.inf),
           "arr": np.array([1.5, np.nan, -np.inf]), "tup": (1, np.int64(2), np.bool_(True)), "s": "x", "none": None}
    path = tmp_path / "a.json"
    jsonio.write(path, obj)
    raw = strict_json(path)
    assert raw == {"nan": None, "inf": "inf", "neg": "-inf", "f32": "-inf", "arr": [1.5, None, "-inf"],
                   "tup": [1, 2, True], "s": "x", "none": None}
    assert "-null" not in path.read_text() and "Infinity" not in path.read_text() and "NaN" not in path.read_text()
    back = jsonio.load(path)
    assert back["inf"] == math.inf and back["neg"] == -math.inf and back["arr"][2] == -math.inf
    assert back["nan"] is None and back["arr"][1] is None


def test_reader_rejects_the_invalid_constants():
    for text in ('{"a": NaN}', '{"a": Infinity}', '[-Infinity]'):
        with pytest.raises(ValueError):
            jsonio.loads(text)
    assert jsonio.loads(json.dumps({"a": [1, "inf"]})) == {"a": [1, math.inf]}


def test_default_converts_other_objects_and_unknown_ones_raise():
    assert json.loads(jsonio.dumps({"d": np.dtype("float32")}, default=str)) == {"d": "float32"}
    with pytest.raises(TypeError):
        jsonio.dumps({"o": object()})
