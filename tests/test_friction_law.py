"""The friction law ("friction_swing"): its terms, its anti-windup clamp, its stall band,
and that it reaches the paper's targets under the paper's friction."""

import json
import math
import os

import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from cranejax.control.friction_law import stall_band, static_stiffness

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ROBUST = os.path.join(ROOT, "docs", "tuning", "robust", "friction_swing.json")
DITHER = os.path.join(ROOT, "docs", "tuning", "robust", "friction_swing_dither.json")
TARGET = jnp.array([math.pi / 4, 0.5, 0.5])
OPTS = dict(k_swing=(2.0, 3.0), f_c=(4.0, 40.0, 30.0), eps=(0.01, 0.005, 0.008), k_i=(3.0, 50.0),
            i_limit=(6.0, 20.0), estimator="integral", filter_init="plant", mcp0=1.5)


def _pair(**o):
    law = cj.build_controller("friction_swing", **{**OPTS, **o})
    sw = cj.build_controller("swing_feedback", k_swing=OPTS["k_swing"], estimator="integral", filter_init="plant",
                             mcp0=1.5)
    return law, sw


def test_force_is_swing_feedback_plus_compensation_minus_integral():
    law, sw = _pair()
    q = jnp.array([0.7, 0.497, 0.52, 0.03, -0.04])
    st = law.init(q, TARGET).replace(Ia=jnp.array([0.3, -0.2]), I=jnp.asarray(0.1))
    base = sw.force(sw.init(q, TARGET).replace(I=jnp.asarray(0.1)), cj.Measurement(q), TARGET)
    e = np.asarray(q[:3] - TARGET)
    expected = np.asarray(base) - np.array(OPTS["f_c"]) * np.tanh(e / np.array(OPTS["eps"])) \
        - np.array([3.0 * 0.3, 50.0 * -0.2, 0.0])
    np.testing.assert_allclose(np.asarray(law.force(st, cj.Measurement(q), TARGET)), expected, rtol=1e-13, atol=1e-12)


def test_sampled_integral_step_is_clamped():
    law, _ = _pair()
    lim = np.array(OPTS["i_limit"]) / np.array(OPTS["k_i"])  # (2, 0.4)
    q = jnp.array([0.9, 0.1, 0.5, 0.0, 0.0])  # e = (0.115, −0.4)
    st = law.init(q, TARGET).replace(Ia=jnp.array([1.9999, -0.1]))
    new = law.advance(st, cj.Measurement(q), TARGET, 0.005)
    e = np.asarray(q[:2] - TARGET[:2])
    np.testing.assert_allclose(np.asarray(new.Ia), np.clip(np.array([1.9999, -0.1]) + 0.005 * e, -lim, lim))
    assert float(new.Ia[0]) == pytest.approx(lim[0])  # reached the clamp and stays there
    again = law.advance(new, cj.Measurement(q), TARGET, 0.005)
    assert float(again.Ia[0]) == pytest.approx(lim[0])
    # the rest of the state advances exactly as the swing-feedback law's
    sw = _pair()[1]
    ref = sw.advance(sw.init(q, TARGET), cj.Measurement(q), TARGET, 0.005)
    np.testing.assert_allclose(np.asarray(new.qv), np.asarray(ref.qv), rtol=1e-14)


def test_continuous_integration_stops_at_the_clamp_only_outward():
    law, _ = _pair()
    lim = np.array(OPTS["i_limit"]) / np.array(OPTS["k_i"])
    q = jnp.array([0.9, 0.1, 0.5, 0.0, 0.0])  # e_θs > 0, e_x < 0
    st = law.init(q, TARGET)
    at = lambda ia: law.rates(st.replace(Ia=jnp.asarray(ia)), cj.Measurement(q), TARGET).Ia
    e = np.asarray(q[:2] - TARGET[:2])
    np.testing.assert_allclose(np.asarray(at([0.0, 0.0])), e)
    np.testing.assert_allclose(np.asarray(at([lim[0], -lim[1]])), [0.0, 0.0])  # both push outward: stopped
    np.testing.assert_allclose(np.asarray(at([-lim[0], lim[1]])), e)  # inward: integrates


@pytest.mark.parametrize("n_hold,signs", [(1, [0, 1, -1, 1, -1, 1, -1]), (3, [0, 1, 1, 1, -1, -1, -1, 1, 1])])
def test_dither_is_a_square_wave_holding_each_sign_n_samples_and_absent_in_continuous_mode(n_hold, signs):
    """u(dither d) − u(dither 0) = d·s_k over consecutive samples, s = (0, then +1 for N samples, −1 for N, …),
    whatever the measurements; no state but the dither's counter differs; ``rates`` keeps the counter at 0.
    Mutation that fails it: ``dk = jnp.mod(state.dk, 1.0 * self.dither_periods) + 1.0`` in ``advance``
    (half the period: every sample +1 for N = 1)."""
    d = np.array([1.5, 60.0, -20.0])
    law, _ = _pair(dither=tuple(d), dither_periods=n_hold)
    off, _ = _pair()
    rng = np.random.default_rng(5)
    q0 = jnp.array([0.0, 0.0, 0.3, 0.05, -0.05])
    st, st0 = law.init(q0, TARGET), off.init(q0, TARGET)
    diffs = []
    for _ in signs:
        meas = cj.Measurement(q0 + jnp.asarray(rng.normal(0, 0.01, 5)))
        diffs.append(np.asarray(law.force(st, meas, TARGET)) - np.asarray(off.force(st0, meas, TARGET)))
        st, st0 = law.advance(st, meas, TARGET, 0.005), off.advance(st0, meas, TARGET, 0.005)
    np.testing.assert_allclose(np.array(diffs), np.array(signs)[:, None] * d[None, :], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(st.Ia), np.asarray(st0.Ia))
    np.testing.assert_array_equal(np.asarray(st.qv), np.asarray(st0.qv))
    r = law.rates(law.init(q0, TARGET), cj.Measurement(q0), TARGET)
    assert float(r.dk) == 0.0  # continuous mode: the counter never leaves 0, the term is absent


def test_dither_fades_with_the_decaying_peak_of_the_measured_swing():
    """With a gate g the dither is min(1, E_k/g)·d·s_k, E_0 = max|θ(0)|, E_{k+1} = max(|θ1_k|, |θ2_k|,
    E_k·exp(−T/τ)) (the recurrence rebuilt here from the measurements); no gate: the full dither.
    Mutation that fails it: ``env = jnp.maximum(jnp.max(jnp.abs(meas.q[3:])), state.env)`` (no decay)."""
    d, g, tau, T = np.array([0.0, 60.0, 0.0]), math.radians(0.8), 0.05, 0.005
    law, _ = _pair(dither=tuple(d), dither_periods=2, dither_gate=g, dither_tau=tau)
    off, _ = _pair()
    swing = [0.0, 2 * g, 0.3 * g, -0.2 * g] + [0.0] * 60  # θ1 per sample (rad); θ2 = θ1 / 2
    q0 = jnp.array([0.0, 0.0, 0.3, 0.5 * g, 0.0])
    st, st0 = law.init(q0, TARGET), off.init(q0, TARGET)
    got, want, E = [], [], 0.5 * g
    for k, th in enumerate(swing):
        meas = cj.Measurement(jnp.array([0.1, 0.2, 0.4, th, th / 2]))
        got.append(float(law.force(st, meas, TARGET)[1] - off.force(st0, meas, TARGET)[1]))
        sign = 0.0 if k == 0 else (1.0 if ((k - 1) // 2) % 2 == 0 else -1.0)
        want.append(min(1.0, E / g) * sign * d[1])
        E = max(abs(th), abs(th / 2), E * math.exp(-T / tau))
        st, st0 = law.advance(st, meas, TARGET, T), off.advance(st0, meas, TARGET, T)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert abs(got[2]) == pytest.approx(60.0) and 0 < abs(got[-1]) < 1.0  # full after the 2g sample, then fades
    assert float(law.rates(st, cj.Measurement(q0), TARGET).env) == 0.0


def test_bad_dither_names_the_field():
    with pytest.raises(ValueError, match="dither"):
        cj.build_controller("friction_swing", dither=(1.0, 2.0))
    for bad in (0, 1.5, -2, True):
        with pytest.raises(ValueError, match="dither_periods"):
            cj.build_controller("friction_swing", dither_periods=bad)
    for name, bad in (("dither_gate", -0.1), ("dither_tau", 0.0), ("dither_gate", float("nan"))):
        with pytest.raises(ValueError, match=name):
            cj.build_controller("friction_swing", **{name: bad})


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match="f_c"):
        cj.build_controller("friction_swing", f_c=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="i_limit"):
        cj.build_controller("friction_swing", i_limit=(1.0,))


def test_stall_band_formula_and_the_measured_stall_of_the_papers_law():
    k = cj.PAPER_GAINS
    np.testing.assert_allclose(static_stiffness(k), [35 + 60 / 17, 86 + 0.8 / 2.1, 220 + 1 / 2.5])
    band = stall_band(k, cj.PAPER_FRICTION.f1)
    assert band[1] == pytest.approx(35.77 / (86 + 0.8 / 2.1))  # 0.414 m
    # with compensation: f_c tanh(e/ε) + k_s e = f1 at the band's edge
    b = stall_band(k, [30.0, 30.0, 30.0], f_c=[45.0] * 3, eps=[0.01] * 3)
    np.testing.assert_allclose(45.0 * np.tanh(b / 0.01) + static_stiffness(k) * b, 30.0, rtol=1e-9)
    assert np.all(b < 0.01 * math.atanh(30 / 45) + 1e-12)
    # the findings' run of the paper's law with the paper's friction stopped inside the predicted band
    with open(os.path.join(ROOT, "docs", "findings", "exp1_sampled_fric", "metrics.json")) as fh:
        m = json.load(fh)
    ex = m["proposed"]["final_error"]["x_m"] if "proposed" in m else m["final_error"]["x_m"]
    assert 0.3 < abs(ex) <= band[1]


def test_dither_damps_the_swing_below_the_stall_floor_of_the_trolley():
    """The dither file with the paper's friction × 1 and × 1.5, θ1(0) = 12°, 20 s sampled: with its
    dither the swing after 10 s stays below 0.25°; the same file with the dither set to 0 is left
    near the stall floor f1/k_swing[1] (1.25° and 1.88° here; docs/friction_laws.md), above the 0.5°
    target.  Mutation that fails it: dropping ``+ dither·dither_sign(state)`` from ``FrictionSwingController.force``."""
    ctrl = cj.load_controller(DITHER)
    assert float(np.asarray(ctrl.dither)[1]) > 1.5 * cj.PAPER_FRICTION.f1[1]  # above the trolley's f1 at 1.5×
    fr = cj.PAPER_FRICTION
    batch = cj.stack_scenarios([
        cj.scenario(plant=cj.CraneParams(m_c=1.0, friction=fr.replace(f1=np.asarray(fr.f1) * k, f3=np.asarray(fr.f3) * k)),
                    start=(0.0, 0.0, 0.3, math.radians(12.0), 0.0)) for k in (1.0, 1.5)])
    res = {}
    for name, c in (("on", ctrl), ("off", ctrl.replace(dither=np.zeros(3)))):
        tr = cj.simulate(c, batch, duration=20.0, record_every=0.05)
        assert not np.asarray(tr.failed).any()
        q, t = np.asarray(tr.q), np.asarray(tr.t)
        res[name] = np.degrees(np.abs(q[:, t >= 10.0, 3:]).max(axis=(1, 2)))
        assert np.all(np.abs(q[:, -1, 1] - 0.5) <= 0.01), name  # both reach the trolley's target
    assert np.all(res["on"] < 0.25), res
    assert np.all(res["off"] > 0.5), res


@pytest.mark.slow
@pytest.mark.parametrize("path", [ROBUST, DITHER], ids=["robust", "dither"])
def test_robust_file_reaches_every_target_of_exp1_to_3_with_the_papers_friction(path):
    """Exp. 1, 2 (m_c 1.5 kg), 3a (initial swings) with the paper's friction, 30 s, sampled:
    the shipped robust controller (and the one with the dither) ends within 10 mm (x, l) and 0.5° (θs)
    with the swing below 0.5°."""
    ctrl = cj.load_controller(path)
    fr = cj.PAPER_FRICTION
    batch = cj.stack_scenarios([
        cj.scenario(plant=cj.CraneParams(m_c=1.0, friction=fr)),
        cj.scenario(plant=cj.CraneParams(m_c=1.5, friction=fr)),
        cj.scenario(plant=cj.CraneParams(m_c=1.0, friction=fr),
                    start=(0.0, 0.0, 0.3, math.radians(13.78), math.radians(-16.99)))])
    tr = cj.simulate(ctrl, batch, duration=30.0, record_every=0.05)
    q = np.asarray(tr.q)
    assert not np.asarray(tr.failed).any()
    e = np.abs(q[:, -1, :3] - np.array([math.pi / 4, 0.5, 0.5]))
    assert np.all(e[:, 0] <= math.radians(0.5)) and np.all(e[:, 1:] <= 0.01), e
    assert np.degrees(np.abs(q[:, -1, 3:])).max() < 0.5


def test_hard_envelope_draws_what_it_says():
    """The harder held-out envelope: friction 0.5–1.5× (f1 and f3, f2 kept), Table II sensors with
    noise, a one-period delay, m_t and J ±20 %, cargo 0.3–4 kg, targets 20–70° / 0.3–0.7 m / 0.35–0.7 m,
    swings ±15°.
    Mutation that fails it: ``"noise": 0.5`` in ``tuning.evaluate.HARD_ENVELOPE`` (the sensors were only checked > 0)."""
    from tuning.evaluate import HARD_SEED, hard_distribution

    n = 64
    sc = hard_distribution().sample(n, HARD_SEED)
    f1 = np.asarray(sc.plant.friction.f1)
    scale = f1 / np.asarray(cj.PAPER_FRICTION.f1)[None, :]
    assert f1.shape == (n, 3) and np.allclose(scale, scale[:, :1])  # one scale per move, all axes
    assert 0.5 <= scale.min() and scale.max() <= 1.5 and scale.max() - scale.min() > 0.5
    np.testing.assert_allclose(np.asarray(sc.plant.friction.f3) / np.asarray(cj.PAPER_FRICTION.f3), scale)
    np.testing.assert_array_equal(np.asarray(sc.plant.friction.f2), np.broadcast_to(cj.PAPER_FRICTION.f2, (n, 3)))
    for leaf, lo, hi in ((sc.plant.m_t, 6.4, 9.6), (sc.plant.J, 5.44, 8.16), (sc.plant.m_c, 0.3, 4.0)):
        v = np.asarray(leaf)
        assert lo <= v.min() and v.max() <= hi and v.max() - v.min() > 0.5 * (hi - lo)
    tgt = np.asarray(sc.target)
    assert np.degrees(tgt[:, 0]).min() >= 20 and np.degrees(tgt[:, 0]).max() <= 70
    assert tgt[:, 1].min() >= 0.3 and tgt[:, 1].max() <= 0.7 and tgt[:, 2].min() >= 0.35 and tgt[:, 2].max() <= 0.7
    assert np.degrees(np.abs(np.asarray(sc.q0)[:, 3:])).max() <= 15
    # Table II (θs 0.036°, x 0.013 mm, l 0.006 mm, θ1 = θ2 0.045°) in SI, and noise σ of one resolution each
    table_ii = np.array([math.radians(0.036), 0.013e-3, 0.006e-3, math.radians(0.045), math.radians(0.045)])
    np.testing.assert_allclose(np.asarray(sc.sensor_resolution), np.broadcast_to(table_ii, (n, 5)), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(sc.sensor_noise_std), np.broadcast_to(table_ii, (n, 5)), rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(sc.delay), np.ones(n, np.int32))  # one control period, every move
    assert sc.actuator_lag is None


def test_a_scenario_set_saved_before_friction_scale_loads_with_the_papers_friction():
    import cranejax.robustness as rb

    cols = {n: np.full(3, f.default, dtype=bool if f.kind == "bool" else float) for n, f in rb.FACTORS.items()
            if n != "friction_scale"}
    cols["friction"] = np.array([True, True, True])
    s = rb.ScenarioSet(cols, np.zeros(3, int), np.arange(3))
    np.testing.assert_array_equal(s.columns["friction_scale"], 1.0)
    sc = s.to_scenarios(np.arange(3))
    np.testing.assert_allclose(np.asarray(sc.plant.friction.f1), np.broadcast_to(cj.PAPER_FRICTION.f1, (3, 3)))


def test_robust_tune_config_is_valid_and_starts_from_the_robust_file():
    from tuning import config as cfgmod

    cfg, _ = cfgmod.load(os.path.join(ROOT, "configs", "tune_exp1_robust.toml"))
    s = cfg["scenarios"]
    assert s["friction"] is True and s["friction_scale"] == {"uniform": [0.5, 1.5]}
    assert s["noise"] == 1.0 and s["quantization"] == 1.0
    assert s["m_t"] == {"uniform": [6.4, 9.6]} and s["J"] == {"uniform": [5.44, 8.16]}
    assert cfg["evaluation"]["seed"] != cfg["run"]["seed"]
    c = cfgmod.controller(cfg)
    start = cj.load_controller(ROBUST)
    assert type(c) is cj.FrictionSwingController and c.gains.to_dict() == start.gains.to_dict()
    for name in ("k_swing", "f_c", "eps", "k_i", "i_limit"):
        np.testing.assert_array_equal(np.asarray(getattr(c, name)), np.asarray(getattr(start, name)))
    # 18 gains less the frozen kl and km1, + k_swing (2), f_c (3), eps (3), k_i (2), i_limit (2)
    assert cfgmod.param_space(cfg).size == 16 + 2 + 3 + 3 + 2 + 2


def test_smoothed_surrogate_config_smooths_only_the_tanh_slopes_and_frees_the_trolley():
    """configs/tune_exp1_robust_smooth.toml: the moves of tune_exp1_robust.toml with the trolley's and the
    hoist's tanh slope f2 × 0.01 (f1, f3 and the slew as the paper's × friction_scale), the nominal-safe
    dither file as its start, the trolley's 11 parameters free."""
    from tuning import config as cfgmod

    cfg, _ = cfgmod.load(os.path.join(ROOT, "configs", "tune_exp1_robust_smooth.toml"))
    robust, _ = cfgmod.load(os.path.join(ROOT, "configs", "tune_exp1_robust.toml"))
    a = cfgmod.scenario_distribution(cfg).scenario_set(8, 0)
    b = cfgmod.scenario_distribution(robust).scenario_set(8, 0)
    fa = a.to_scenarios(np.arange(8)).plant.friction
    fb = b.to_scenarios(np.arange(8)).plant.friction
    np.testing.assert_allclose(np.asarray(fa.f2), np.asarray(fb.f2) * np.array([1.0, 0.01, 0.01]))
    np.testing.assert_array_equal(np.asarray(fa.f1), np.asarray(fb.f1))
    np.testing.assert_array_equal(np.asarray(fa.f3), np.asarray(fb.f3))
    np.testing.assert_array_equal(a.columns["m_t"], b.columns["m_t"])  # the same moves otherwise
    c = cfgmod.controller(cfg)
    assert c.dither_periods == 4 and float(c.dither[1]) > 100.0
    assert cfgmod.param_space(cfg).size == 11


def test_a_tune_config_starting_from_a_dither_file_keeps_its_dither_options(tmp_path):
    """init_gains = a friction_swing file: its dither_periods (static), dither_gate and dither_tau (options, not
    tuned parameters) are the start controller's, not the law's defaults (N = 1: a 100 Hz wave instead of 25 Hz).
    Mutation that fails: dropping the carry of the start file's options in ``tuning.config.controller``."""
    from tuning import config as cfgmod

    path = os.path.join(ROOT, "docs", "tuning", "robust", "friction_swing_dither_nominal.json")
    toml = tmp_path / "t.toml"
    toml.write_text(f'[controller]\nlaw = "friction_swing"\nestimator = "integral"\ninit_gains = "{path}"\n'
                    '[gains]\nfrozen = ["kl", "km1"]\n')
    c = cfgmod.controller(cfgmod.load(str(toml))[0])
    start = cj.load_controller(path)
    assert start.dither_periods == 4 and start.dither_gate > 0
    assert (c.dither_periods, c.dither_gate, c.dither_tau) == (start.dither_periods, start.dither_gate, start.dither_tau)
    np.testing.assert_array_equal(np.asarray(c.dither), np.asarray(start.dither))
    assert c.estimator == "integral"  # [controller]'s own keys still win


def test_nominal_safe_dither_file_is_the_joint_search_first_draw(tmp_path):
    """docs/tuning/robust/friction_swing_dither_nominal.json is save_joint of the stored joint search
    (docs/friction_laws.md, 'The dither on both envelopes'), with its soft trolley terms."""
    from studies.dither_study import NOMINAL_SAFE, save_joint

    out = tmp_path / "c.json"
    save_joint("docs/tuning/robust/joint_search.json", str(out))
    with open(out) as fh, open(NOMINAL_SAFE) as fs:
        assert json.load(fh) == json.load(fs)
    c = cj.load_controller(NOMINAL_SAFE)
    assert float(c.k_swing[1]) < 1000.0 and float(c.f_c[1] / c.eps[1]) < 1000.0
