"""The one config kit (cranejax.common.config): each field kind, tables,
unknown keys, files; the refusals it enables through the real command lines
(``python -m cranejax tune|robustness``: exit 2, one line, nothing written)."""

import math
import os
import subprocess
import sys

import pytest

from cranejax import robustness as rb
from cranejax.cli import main
from cranejax.common import config as kit
from tuning import config as tune_cfg

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def err(spec, value, key="a.b"):
    with pytest.raises(kit.ConfigError) as e:
        spec(key, value)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_one_error_type():
    assert tune_cfg.ConfigError is rb.ConfigError is kit.ConfigError and issubclass(kit.ConfigError, ValueError)


def test_number():
    n = kit.number(0.0, 10.0, lo_open=True)
    assert n("k", 3) == 3.0 and isinstance(n("k", 3), float) and n("k", 10) == 10.0
    assert err(n, 0) == "a.b: must be > 0.0, got 0"
    assert err(n, 10.5) == "a.b: must be <= 10.0, got 10.5"
    assert err(kit.number(hi=1, hi_open=True), 1) == "a.b: must be < 1, got 1"
    assert err(n, True) == "a.b: must be a number, got True"
    assert err(n, "3") == "a.b: must be a number, got '3'"
    assert err(n, math.nan) == "a.b: must be finite, got nan"
    assert err(n, math.inf) == "a.b: must be finite, got inf"
    assert kit.number(0, allow_inf=True)("k", math.inf) == math.inf
    assert err(kit.number(0, allow_inf=True), -math.inf).startswith("a.b: must be >= 0")
    i = kit.number(1, integer=True)
    assert i("k", 4) == 4 and isinstance(i("k", 4), int)
    assert err(i, 2.0) == "a.b: must be an integer, got 2.0"


def test_bool_string_choice():
    assert kit.boolean("k", False) is False
    assert err(kit.boolean, 0) == "a.b: must be true or false, got 0"
    assert kit.string("k", "x") == "x" and err(kit.string, 1) == "a.b: must be a string, got 1"
    c = kit.choice("auto", True, False)
    assert c("k", "auto") == "auto" and c("k", True) is True
    assert err(c, 1) == "a.b: must be one of ['auto', True, False], got 1"  # 1 == True, but a number is no bool


def test_vector_pair_either():
    v = kit.vector(3, kit.number(0))
    assert v("k", [1, 2, 3]) == [1.0, 2.0, 3.0]
    assert err(v, [1, 2]) == "a.b: must be a list of 3 numbers, got [1, 2]"
    assert err(v, [1, -2, 3]) == "a.b[1]: must be >= 0, got -2"
    assert err(kit.vector(), []) == "a.b: must be a non-empty list, got []"
    assert kit.vector(None, kit.string)("k", ["a", "b"]) == ["a", "b"]
    p = kit.pair()
    assert p("k", [1, 2]) == [1.0, 2.0]
    assert err(p, [3.0, 0.5]) == "a.b: lower end 3.0 exceeds upper end 0.5"
    e = kit.either(kit.choice("auto"), kit.number(1, integer=True), what='"auto" or a whole number >= 1')
    assert e("k", "auto") == "auto" and e("k", 5) == 5
    assert err(e, 0) == 'a.b: must be "auto" or a whole number >= 1, got 0'


SCHEMA = {"rate": (kit.number(0.0, lo_open=True), 0.1), "name": (kit.string, kit.REQUIRED),
          "inner": (kit.table({"n": (kit.number(0, integer=True), 2)}), {"n": 2})}


def test_section_defaults_required_unknown_and_renamed():
    got = kit.section("sec", {"name": "x"}, SCHEMA)
    assert got == {"rate": 0.1, "name": "x", "inner": {"n": 2}}
    assert kit.section("sec", {"name": "x", "inner": {}}, SCHEMA)["inner"] == {"n": 2}
    assert err(lambda k, v: kit.section(k, v, SCHEMA), {"rate": 1}, "sec") == "sec.name: missing (required)"
    msg = err(lambda k, v: kit.section(k, v, SCHEMA), {"name": "x", "rat": 1}, "sec")
    assert msg == "sec.rat: unknown key (did you mean 'rate'?); allowed: rate, name, inner"
    assert err(lambda k, v: kit.section(k, v, SCHEMA), {"name": "x", "inner": {"m": 1}}, "sec").startswith(
        "sec.inner.m: unknown key")
    assert err(lambda k, v: kit.section(k, v, SCHEMA), [1], "sec") == "sec: must be a table [sec], got [1]"
    msg = err(lambda k, v: kit.section(k, v, SCHEMA, renamed={"speed": "rate (1/s)"}), {"speed": 1}, "sec")
    assert msg == "sec.speed: renamed; use rate (1/s)"
    top = kit.sections({"sec": {"name": "y"}, "free": 1}, {"sec": SCHEMA}, extra=("free",))
    assert top == {"sec": {"rate": 0.1, "name": "y", "inner": {"n": 2}}}
    with pytest.raises(kit.ConfigError, match=r"^sek: unknown section \(did you mean 'sec'\?\)"):
        kit.sections({"sek": {}}, {"sec": SCHEMA})


def test_named():
    def boom():
        raise ValueError("bad thing")

    with pytest.raises(kit.ConfigError, match="^x.y: bad thing$"):
        kit.named("x.y: ", boom)


def test_load_toml(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text("[a]\nb = 1\n# é\n", encoding="utf-8")
    assert kit.load_toml(good) == ({"a": {"b": 1}}, "[a]\nb = 1\n# é\n")
    cases = {
        str(tmp_path / "missing.toml"): "No such file or directory",
        str(tmp_path): "is a directory, not a file",
        "/dev/zero": "not a regular file",
    }
    huge = tmp_path / "huge.toml"
    with open(huge, "wb") as fh:
        fh.truncate(kit.MAX_FILE_BYTES + 1)
    cases[str(huge)] = "larger than 16 MiB"
    latin = tmp_path / "latin1.toml"
    latin.write_bytes("[a]\nb = 'café'\n".encode("latin-1"))
    cases[str(latin)] = "not UTF-8 text (byte 12 is 0xe9)"
    broken = tmp_path / "broken.toml"
    broken.write_text("[a\n")
    cases[str(broken)] = "not valid TOML"
    for path, why in cases.items():
        with pytest.raises(kit.ConfigError) as e:
            kit.load_toml(path)
        assert str(e.value).startswith(f"--config {path}: ") and why in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(kit.ConfigError, match="^--gains-file "):
        kit.load_toml(broken, flag="--gains-file")


def test_grid_limit_is_refused_before_allocating():
    big = {"factors": {"m_c": {"linspace": [0.5, 3.0, 100000]}, "start_x": {"linspace": [0.0, 0.5, 100000]}}}
    with pytest.raises(rb.ConfigError) as e:
        rb.load_config(big)
    assert str(e.value) == ("factors: m_c (100000) × start_x (100000) × samples_per_cell (1) = 1e+10 scenarios "
                            "exceeds the limit of 1,000,000 (cranejax.robustness.MAX_SCENARIOS)")
    # samples alone, and a control-period sweep whose values alone would not fit in memory
    with pytest.raises(rb.ConfigError, match=r"^factors: 1 cell × samples_per_cell \(2000000\)"):
        rb.load_config({"study": {"samples_per_cell": 2_000_000}})
    with pytest.raises(rb.ConfigError, match=r"^factors: control_period \(1000000000\)"):
        rb.load_config({"factors": {"control_period": {"linspace": [0.001, 0.01, 10**9]}}})
    assert rb.table_size(rb.load_config({"factors": {"m_c": {"grid": [1, 2]}}, "study": {"samples_per_cell": 3}}
                                        ).factors, 3) == 6


def test_all_gains_frozen_is_refused_naming_the_key():
    every = ["kp", "kv1", "kv2", "phi", "mv", "km1", "km2", "kl"]
    with pytest.raises(tune_cfg.ConfigError, match=r"^gains\.frozen: leaves no gain entry to tune"):
        tune_cfg.validate({"gains": {"frozen": every}})
    with pytest.raises(tune_cfg.ConfigError, match=r"^gains\.free: leaves no gain entry to tune"):
        tune_cfg.validate({"gains": {"free": []}})
    with pytest.raises(tune_cfg.ConfigError, match=r"^gains\.frozen: "):
        tune_cfg.validate({"gains": {"free": ["kp[0]"], "frozen": ["kp"]}})
    assert tune_cfg.validate({"gains": {"free": ["kp[0]"], "frozen": ["kv1"]}})  # one entry left: fine


# ------------------------------------------------------------ through the command lines
def run_cli(*argv, cwd):
    env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "cranejax", *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_refusals_via_the_command_lines(tmp_path, monkeypatch, capsys):
    (tmp_path / "latin1.toml").write_bytes("# café\n[run]\niterations = 2\n".encode("latin-1"))
    (tmp_path / "frozen.toml").write_text('[gains]\nfrozen = ["kp", "kv1", "kv2", "phi", "mv", "km1", "km2", "kl"]\n')
    (tmp_path / "swing.toml").write_text("[scenarios]\nswing_deg = -15.0\n")
    (tmp_path / "grid.toml").write_text("[factors]\nm_c = { linspace = [0.5, 3.0, 100000] }\n"
                                        "start_x = { linspace = [0.0, 0.5, 100000] }\n")
    (tmp_path / "rb_latin1.toml").write_bytes("[study]\nname = 'caf\xe9'\n".encode("latin-1"))
    cases = [
        (["tune", "--config", "latin1.toml", "--out", "o1"], "--config latin1.toml: not UTF-8 text (byte 5 is 0xe9)", "o1"),
        (["tune", "--config", "frozen.toml", "--out", "o2"], "gains.frozen: leaves no gain entry to tune", "o2"),
        (["tune", "--config", "swing.toml", "--out", "o3"],
         "scenarios.swing_deg: renamed; use start_theta1_deg and start_theta2_deg", "o3"),
        (["tune", "--config", ".", "--out", "o4"], "--config .: is a directory, not a file", "o4"),
        (["robustness", "--config", "grid.toml", "--dry-run"],
         "factors: m_c (100000) × start_x (100000) × samples_per_cell (1) = 1e+10 scenarios exceeds the limit of "
         "1,000,000", None),
        (["robustness", "--config", "grid.toml", "--out", "o5"], "exceeds the limit of 1,000,000", "o5"),
        (["robustness", "--config", "rb_latin1.toml", "--dry-run"],
         "--config rb_latin1.toml: not UTF-8 text (byte 19 is 0xe9)", None),
    ]
    for i, (argv, message, out) in enumerate(cases):
        if i in (1, 4, 6):  # the real `python -m cranejax` process for three, in-process main() for the rest
            r = run_cli(*argv, cwd=tmp_path)
            rc, stderr = r.returncode, r.stderr
        else:
            monkeypatch.chdir(tmp_path)
            rc, stderr = main(argv), capsys.readouterr().err
        assert rc == 2, (argv, stderr)
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (argv, stderr)
        assert "Traceback" not in stderr
        if out:
            assert not (tmp_path / out / "history.jsonl").exists() and not (tmp_path / out / "plan.json").exists()


def test_a_loaded_scenario_set_is_checked_against_the_vocabulary_ranges():
    sset = rb.make_scenario_set(rb.load_config({"study": {"samples_per_cell": 3}, "factors": {"kick_time": 1.0}}))
    sset.columns["u_max_F_l"][:] = math.inf  # inf where the vocabulary allows it
    sset.validate()
    for name, value, message in [
        ("m_c", -1.0, "factors.m_c: must lie in (0, inf) kg; got -1.0 (scenario 1)"),
        ("start_l", 1.0, "factors.start_l: must lie inside the cable bounds (0.01, 1) m; got 1.0 (scenario 1)"),
        ("start_x", math.inf, "factors.start_x: must lie in (-inf, inf) m; got inf (scenario 1)"),
        ("noise", -0.5, "factors.noise: must lie in [0, inf) × Table II; got -0.5 (scenario 1)"),
    ]:
        bad = rb.ScenarioSet({k: v.copy() for k, v in sset.columns.items()}, sset.cell, sset.noise_seed)
        bad.columns[name][1] = value
        with pytest.raises(rb.ConfigError) as e:
            bad.validate()
        assert str(e.value) == message


def test_read_json_refuses_devices_huge_files_and_bad_json(tmp_path):
    """A controller or gains file path that is a device (``/dev/zero`` read
    forever before), a file over the cap, or not JSON fails in one line."""
    huge = tmp_path / "huge.json"
    with open(huge, "wb") as fh:
        fh.truncate(kit.MAX_FILE_BYTES + 1)
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    for path, why in (("/dev/zero", "not a regular file"), (str(huge), "larger than 16 MiB"),
                      (str(bad), "not valid JSON"), ("", "got an empty string")):
        with pytest.raises(kit.ConfigError) as e:
            kit.read_json(path)
        assert why in str(e.value) and "\n" not in str(e.value)
    ok = tmp_path / "ok.json"
    ok.write_text('{"a": NaN}')
    assert math.isnan(kit.read_json(ok)["a"])
