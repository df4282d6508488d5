"""``cranejax simulate``: outputs, whole-second samples, argument errors."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import run_main

from cranejax import DAMPED_GAINS
from cranejax.cli import main

REQUIRED = ["t", "theta_s", "x", "l", "theta_1", "theta_2", "dtheta_s", "dx", "dl", "dtheta_1", "dtheta_2",
            "tau_s", "F_x", "F_l", "m_hat"]
FILTER = ["theta_sv", "x_v", "l_v", "xi_theta_s", "xi_x", "xi_l", "int_e_l"]


@pytest.fixture(scope="module")
def both_run(tmp_path_factory):
    """Exp. 1, 3 s: the proposed law with the paper's gains fails at 2.55 s
    (swing to 90°; README), the LQR does not."""
    out = tmp_path_factory.mktemp("sim")
    rc = main(["simulate", "--controller", "both", "--duration", "3", "--out", str(out)])
    assert rc == 0
    return out


def _read(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_outputs_written(both_run):
    for name in ("trajectory.csv", "trajectory_lqr.csv", "metrics.json", "time_series.png", "cargo_path_3d.png"):
        assert (both_run / name).stat().st_size > 0
    header, data = _read(both_run / "trajectory.csv")
    assert header[: len(REQUIRED)] == REQUIRED
    t = data[:, 0]
    for s in (0.0, 1.0, 2.0):
        assert s in t
    m = json.loads((both_run / "metrics.json").read_text())
    for ctrl in ("proposed", "lqr"):
        for key in ("final_error", "peak_swing_deg", "residual_swing_after_5s_deg", "settling_time_s",
                    "final_m_hat_kg", "flags"):
            assert key in m[ctrl]
    assert m["lqr"]["final_m_hat_kg"] == pytest.approx(1.0)
    assert m["lqr"]["flags"]["failed"] is False and m["lqr"]["flags"]["fail_reason"] == ""
    assert len(m["lqr"]["lqr_gains"]["ours"]) == 10


def test_one_trajectory_schema_for_both_laws(both_run):
    """trajectory_lqr.csv has the same columns as the proposed law's up to
    m_hat, which holds the LQR's nominal mass; only the filter states are extra."""
    header_p, _ = _read(both_run / "trajectory.csv")
    header_l, data_l = _read(both_run / "trajectory_lqr.csv")
    assert header_p == REQUIRED + FILTER + ["failed"]
    assert header_l == REQUIRED + ["failed"]
    assert np.all(data_l[:, REQUIRED.index("m_hat")] == 1.0)


def test_metrics_json_is_strict_and_a_failed_run_has_no_final_values(both_run, strict_json):
    m = strict_json(both_run / "metrics.json")
    p, lqr = m["proposed"], m["lqr"]
    assert p["flags"]["failed"] is True and 2.0 < p["flags"]["fail_time_s"] < 3.0
    assert p["flags"]["fail_reason"].startswith("swing")
    # frozen after the failure: nothing read from the end of the run or its settling is reported
    assert set(p["final_error"].values()) == {None}
    assert set(p["settling_time_s"].values()) == {None}
    assert p["final_m_hat_kg"] is None and p["residual_swing_after_5s_deg"] is None
    assert p["flags"]["final_swing_above_1deg"] is None
    assert 50.0 < p["peak_swing_deg"] < 90.0  # the peak up to the failure stays
    # the LQR did not fail: fail time inf, written as the string "inf"
    assert lqr["flags"]["fail_time_s"] == "inf"
    assert all(isinstance(v, float) for v in lqr["final_error"].values())


def test_x64_continuous_with_options(tmp_path):
    gains = tmp_path / "g.json"
    DAMPED_GAINS.save(gains)
    out = tmp_path / "o"
    rc = main(["simulate", "--continuous", "--x64", "--gains", str(gains), "--mass", "1.2", "--start", "0", "0", "0.3",
               "2", "-2", "--target", "30", "0.4", "0.6", "--duration", "1", "--no-plots", "--out", str(out)])
    assert rc == 0
    header, data = _read(out / "trajectory.csv")
    assert data[0, 1:6].tolist() == pytest.approx([0, 0, 0.3, np.radians(2), np.radians(-2)], abs=1e-15)
    m = json.loads((out / "metrics.json").read_text())
    assert m["true_m_c_kg"] == 1.2 and m["settings"]["x64"] is True and m["settings"]["continuous"] is True


@pytest.mark.parametrize("args,needle", [
    (["--mass", "-1"], "--mass"),
    (["--target", "45", "0.5", "1.5"], "--target"),
    (["--start", "0", "0", "0.3", "95", "0"], "--start"),
    (["--experiment", "4"], "--experiment"),
    (["--gains", "/no/such/file.json"], "--gains"),
    (["--control-period", "0.0045"], "--control-period"),
    (["--duration", "nan"], "--duration"),
    (["--target", "45", "0.5"], "--target"),
])
def test_bad_arguments_exit_2_with_one_line(args, needle):
    argv = ["simulate", "--no-plots", "--duration", "0.1", "--out", "/tmp/cranejax_bad_args"] + args
    if args[0] == "--experiment":  # one through a real `python -m cranejax` process, the rest in process (no start-up)
        proc = subprocess.run([sys.executable, "-m", "cranejax", *argv], capture_output=True, text=True)
        rc, stderr = proc.returncode, proc.stderr
    else:
        rc, stderr = run_main(argv)
    assert rc == 2, stderr
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert needle in lines[-1]
    assert "Traceback" not in stderr


def test_kick_flag_reproduces_exp3b_and_plant_flags(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["simulate", "--experiment", "3b", "--controller", "lqr", "--duration", "10", "--no-plots",
                 "--out", str(a)]) == 0
    rate = np.degrees(0.4)
    assert main(["simulate", "--controller", "lqr", "--duration", "10", "--no-plots", "--kick", "8", str(rate), str(rate),
                 "--out", str(b)]) == 0
    _, da = _read(a / "trajectory.csv")
    _, db = _read(b / "trajectory.csv")
    np.testing.assert_allclose(da, db, rtol=1e-6, atol=1e-9)
    c = tmp_path / "c"
    assert main(["simulate", "--controller", "lqr", "--duration", "1", "--no-plots", "--m-t", "12", "--J", "9",
                 "--u-max", "5", "5", "50", "--out", str(c)]) == 0
    _, dc = _read(c / "trajectory.csv")
    assert np.abs(dc[:, 11]).max() <= 5.0 + 1e-6 and np.abs(dc[:, 12]).max() <= 5.0 + 1e-6
