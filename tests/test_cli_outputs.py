"""What a run leaves behind and tells: the explanation of a failed run,
``--check``, ``--version``, negative numbers in any notation, file modes
under the umask, every setting in ``metrics.json``, the ``failed`` column,
and ``--replay`` giving a byte-identical ``trajectory.csv``."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import stat
from importlib.metadata import version

import numpy as np
import pytest

from cranejax import DAMPED_GAINS
from cranejax.cli import build_parser, main
from cranejax.cli.explain import CHECK_FAILED, TUNED_FILE
from cranejax.common.io import atomic_write_bytes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("argv, dest, value", [
    (["simulate", "--start", "-1e-2", "0", "0.3", "-.5", "-6E-6"], "start", [-0.01, 0.0, 0.3, -0.5, -6e-6]),
    (["simulate", "--sensor-resolution", "0", "-6e-6", "0", "0", "0"], "sensor_resolution", [0, -6e-6, 0, 0, 0]),
    (["simulate", "--target", "-30", "0.4", "0.6"], "target", [-30.0, 0.4, 0.6]),
    (["simulate", "--mcp0", "-1.5e+0"], "mcp0", -1.5),
    (["simulate", "--kick", "8", "-22.9", "-.1e1"], "kick", [8.0, -22.9, -1.0]),
    (["simulate", "--mass", "-inf"], "mass", -float("inf")),  # parsed, then refused by the range check
])
def test_negative_numbers_in_any_notation(argv, dest, value):
    assert getattr(build_parser().parse_args(argv), dest) == value


def test_a_negative_number_is_refused_by_its_range_not_as_an_unknown_option():
    rc, _, err = _run(["simulate", "--sensor-resolution", "0", "-6e-6", "0", "0", "0", "--no-plots"])
    assert rc == 2 and "--sensor-resolution values must be finite and >= 0" in err
    rc, _, err = _run(["simulate", "--mass", "-1e-3"])
    assert rc == 2 and "--mass must be a finite number > 0" in err


def test_version():
    rc, out, _ = _run(["--version"])
    assert rc == 0 and out.strip() == f"cranejax {version('cranejax')}"


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_take_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        atomic_write_bytes(tmp_path / "f.json", b"{}\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "f.json").st_mode) == mode


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory):
    """Exp. 1 with the paper's gains, 3 s, a negative start angle, --check:
    the swing reaches 90° (at 2.55 s in Exp. 1)."""
    out = tmp_path_factory.mktemp("outputs") / "run"
    old = os.umask(0o022)
    try:
        rc, stdout, err = _run(["simulate", "--duration", "3", "--start", "-1e-2", "0", "0.3", "0", "0",
                                "--u-max", "100", "100", "400", "--sensor-resolution", "0.036", "1.3e-5", "6e-6",
                                "0", "0", "--kick", "1", "0.5", "-0.5", "--check", "--out", str(out)])
    finally:
        os.umask(old)
    return out, rc, stdout, err


def test_a_failed_run_says_why_and_what_to_try(failed_run):
    out, rc, stdout, err = failed_run
    assert rc == CHECK_FAILED == 1, err
    line = next(ln for ln in stdout.splitlines() if "FAILED" in ln)
    assert "swing angle θ1 reached the ±90° limit" in line and "last good value" in line
    assert "paper's printed gains destabilise" in stdout
    assert f"--gains {TUNED_FILE}" in stdout and "--controller lqr" in stdout
    assert os.path.exists(os.path.join(ROOT, TUNED_FILE))  # the file suggested is shipped
    assert "compiling" in stdout


def test_outputs_mode_settings_and_failed_column(failed_run):
    out, *_ = failed_run
    for name in ("trajectory.csv", "metrics.json", "time_series.png", "cargo_path_3d.png"):
        assert stat.S_IMODE(os.stat(out / name).st_mode) == 0o644, name
    m = json.loads((out / "metrics.json").read_text())
    s, sc = m["settings"], m["scenario"]
    assert s["command_line"].startswith("cranejax simulate --duration 3 --start -1e-2 0 0.3 0 0")
    assert s["flags"]["start"] == [-0.01, 0.0, 0.3, 0.0, 0.0] and s["time"]["duration"] == 3.0
    assert s["controller"] == "proposed" and s["estimator"] == "paper" and "controller_file" not in s
    assert sc["start"]["theta_s_deg"] == pytest.approx(-0.01) and sc["target"]["x_m"] == 0.5
    assert sc["m_t_kg"] == 8.0 and sc["J_kg_m2"] == 6.8 and sc["m_c_kg"] == 1.0 and sc["friction"] is None
    assert sc["u_max"] == {"tau_s_Nm": 100.0, "F_x_N": 100.0, "F_l_N": 400.0}
    assert sc["sensor_resolution"]["x_m"] == pytest.approx(1.3e-5)
    assert sc["kick"] == pytest.approx({"time_s": 1.0, "dtheta1_deg_s": 0.5, "dtheta2_deg_s": -0.5})
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][-1] == "failed"
    data = np.array(rows[1:], dtype=float)
    tf = m["flags"]["fail_time_s"]
    assert np.array_equal(data[:, -1], (data[:, 0] >= tf).astype(float)) and data[-1, -1] == 1.0


def test_replay_is_byte_identical(failed_run, tmp_path):
    out, *_ = failed_run
    rc, stdout, err = _run(["simulate", "--replay", str(out / "metrics.json"), "--no-plots", "--out",
                            str(tmp_path / "again")])
    assert rc == 0, err  # no --check this time: flags of the replay itself are its own
    assert (tmp_path / "again" / "trajectory.csv").read_bytes() == (out / "trajectory.csv").read_bytes()
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    assert again["settings"]["flags"] == json.loads((out / "metrics.json").read_text())["settings"]["flags"]
    # the replayed run's folder is refused as --out (it would be replaced), and so are run flags
    rc, _, err = _run(["simulate", "--replay", str(out / "metrics.json"), "--out", str(out)])
    assert rc == 2 and "--out" in err and "replayed run" in err
    rc, _, err = _run(["simulate", "--replay", str(out / "metrics.json"), "--mass", "2", "--out", str(tmp_path / "x")])
    assert rc == 2 and "--mass: not allowed with --replay" in err


@pytest.mark.slow
def test_replay_of_a_controller_file_uses_the_recorded_content(tmp_path):
    gains = tmp_path / "g.json"
    DAMPED_GAINS.save(gains)
    a, b = tmp_path / "a", tmp_path / "b"
    assert _run(["simulate", "--gains", str(gains), "--duration", "0.5", "--no-plots", "--out", str(a)])[0] == 0
    gains.write_text(json.dumps({"phi": [1, 1, 1]}))  # edited afterwards: the replay keeps what was run
    assert _run(["simulate", "--replay", str(a / "metrics.json"), "--no-plots", "--out", str(b)])[0] == 0
    assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes()
