"""``Gains``: numeric sequences converted; gains files strict, with one-line
errors naming the file and the field; old files still load; the CLI refuses
bad gains (and ``--gains ""``) with exit code 2."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_main

import cranejax as cj
from cranejax.common.config import ConfigError

ONES = dict(kv1=[1, 1, 1], kv2=(1, 1, 1), phi=(1, 1, 1), mv=(1, 1, 1), km1=1, km2=1, kl=1)


def test_sequences_are_accepted_and_converted():
    g = cj.Gains(kp=(1, 2, 3), **ONES)
    assert isinstance(g.kp, np.ndarray) and g.kp.dtype == np.float64
    np.testing.assert_array_equal(-g.kp, [-1.0, -2.0, -3.0])  # used to fail: bad operand type for unary -: 'tuple'
    np.testing.assert_array_equal(g.kv1, [1.0, 1.0, 1.0])
    traj = cj.simulate(cj.AdaptiveController(gains=cj.Gains(**{**cj.PAPER_GAINS.to_dict(), "kp": (35, 86, 220)})),
                       cj.scenario(), duration=0.02)
    assert np.all(np.isfinite(np.asarray(traj.q)))


def test_sequences_of_tracers_stay_traceable():
    kp = jax.jit(lambda x: cj.Gains(kp=(x, 2 * x, 3 * x), **ONES).kp)(2.0)
    np.testing.assert_allclose(np.asarray(kp), [2.0, 4.0, 6.0])


@pytest.mark.parametrize("kw,message", [
    (dict(kp=("1", 2, 3)), "Gains.kp[0] must be a number, got '1'"),
    (dict(kp=(1, True, 3)), "Gains.kp[1] must be a number, got True"),
    (dict(kp=(1, 2)), "Gains.kp must have trailing shape (3,)"),
    (dict(kp=(1, -2, 3)), "Gains.kp must be > 0"),
    (dict(kp=(1, 2, 3), km1=True), "Gains.km1 must be a positive number or array, got True"),
    (dict(kp=(1, 2, 3), km1="0.4"), "Gains.km1 must be a positive number or array, got '0.4'"),
])
def test_bad_constructor_values(kw, message):
    with pytest.raises(ValueError) as info:
        cj.Gains(**{**ONES, **kw})
    assert message in str(info.value)


@pytest.mark.parametrize("text,message", [
    ('{"kp": ["1", "2", "3"]}', 'kp[0] must be a positive number, got "1"'),
    ('{"km1": true}', "km1 must be a positive number, got true"),
    ('{"kp": [1, false, 3]}', "kp[1] must be a positive number, got false"),
    ('{"km2": NaN}', "km2 must be a positive number, got NaN"),
    ('{"kl": Infinity}', "kl must be a positive number, got Infinity"),
    ('{"phi": [1, 2, NaN]}', "phi[2] must be a positive number, got NaN"),
    ('{"kp": [1, 2]}', "kp must be a list of 3 positive numbers (θs, x, l), got [1, 2]"),
    ('{"kp": 5}', "kp must be a list of 3 positive numbers (θs, x, l), got 5"),
    ('{"km1": [0.4]}', "km1 must be a positive number, got [0.4]"),
    ('{"kv1": [1, 0, 1]}', "kv1[1] must be a positive number, got 0"),
    ('{"mv": [1, 1, -1]}', "mv[2] must be a positive number, got -1"),
    ('{"kq": [1, 2, 3]}', 'unknown gain field "kq"; allowed: kp, kv1, kv2, phi, mv, km1, km2, kl'),
    ('[35, 86, 220]', "expected a JSON object of gain fields, got [35, 86, 220]"),
    ('{"kp": [1, 2, 3]', "not valid JSON ("),
])
def test_strict_gains_files_name_file_and_field(tmp_path, text, message):
    path = tmp_path / "gains.json"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        cj.Gains.load(path)
    assert str(info.value).startswith(f"{path}: {message}")
    assert "\n" not in str(info.value)


def test_from_dict_is_strict_with_a_source_prefix():
    with pytest.raises(ConfigError, match=r'^g\.json: kp\[0\] must be a positive number, got "1"$'):
        cj.Gains.from_dict({"kp": ["1", 2, 3]}, source="g.json")
    with pytest.raises(ConfigError, match="^km1 must be a positive number, got true$"):
        cj.Gains.from_dict({"km1": True})
    g = cj.Gains.from_dict({"kp": jnp.array([1.0, 2.0, 3.0]), "phi": np.array([4, 5, 6]), "km1": np.float64(0.3)})
    np.testing.assert_array_equal(g.kp, [1.0, 2.0, 3.0])  # arrays count as the lists they hold
    np.testing.assert_array_equal(g.phi, [4.0, 5.0, 6.0])
    assert float(g.km1) == 0.3
    with pytest.raises(ConfigError, match=r"^kp\[0\] must be a positive number, got true$"):
        cj.Gains.from_dict({"kp": np.array([True, True, True])})
    with pytest.raises(ConfigError, match="empty string"):
        cj.Gains.load("")


def test_old_gains_files_still_load(tmp_path):
    for name in ("docs/damped_gains.json", "docs/tuning/tuned_gains_paper_estimator.json"):
        with open(name) as fh:
            raw = json.load(fh)
        g = cj.Gains.load(name)
        for k, v in raw.items():
            np.testing.assert_array_equal(np.asarray(getattr(g, k)), v)
    partial = tmp_path / "p.json"
    partial.write_text('{"phi": [30, 40, 30], "km1": 1}')  # integers, missing fields: the paper's
    g = cj.Gains.load(partial)
    np.testing.assert_array_equal(g.phi, [30.0, 40.0, 30.0])
    assert float(g.km1) == 1.0
    np.testing.assert_array_equal(g.kp, cj.PAPER_GAINS.kp)


def test_the_damped_gains_files_hold_damped_gains():
    _same = lambda a, b: all(np.array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k))) for k in vars(a))
    assert _same(cj.Gains.load("docs/damped_gains.json"), cj.DAMPED_GAINS)
    assert _same(cj.Gains.load("docs/damped_gains_integral.json"), cj.DAMPED_GAINS.replace(km2=np.asarray(3.0)))
    assert not _same(cj.DAMPED_GAINS, cj.PAPER_GAINS)


def _cli(args, tmp_path, process=False):
    """stderr of ``cranejax simulate ARGS``, refused: in process, or with
    ``process`` through a real ``python -m cranejax`` process."""
    out = tmp_path / "out"
    argv = ["simulate", "--no-plots", "--duration", "0.1", "--out", str(out)] + args
    if process:
        proc = subprocess.run([sys.executable, "-m", "cranejax", *argv], capture_output=True, text=True, timeout=300)
        rc, stderr = proc.returncode, proc.stderr
    else:
        rc, stderr = run_main(argv)
    assert rc == 2, stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert not out.exists()
    return stderr.strip()


@pytest.mark.parametrize("text,message", [
    ('{"kp": ["1", "2", "3"]}', 'kp[0] must be a positive number, got "1"'),
    ('{"km1": true}', "km1 must be a positive number, got true"),
])
def test_cli_refuses_bad_gains_files(tmp_path, text, message):
    path = tmp_path / "gains.json"
    path.write_text(text)
    assert _cli(["--gains", str(path)], tmp_path) == f"cranejax simulate: error: --gains: {path}: {message}"


def test_cli_refuses_empty_gains(tmp_path):
    assert _cli(["--gains", ""], tmp_path, process=True) == ("cranejax simulate: error: --gains: expected the path of a gains "
                                               "JSON file, got an empty string")
