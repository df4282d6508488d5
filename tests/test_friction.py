"""Friction integration (issue 10): the IMEX scheme of ``cranejax.sim.friction``
converges in closed loop against a stiff reference, its friction solve solves
the implicit equation, gradients through friction runs match finite
differences, and a robustness row with friction equals its `cranejax simulate`
reproduction."""

from __future__ import annotations

import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import radau_refs

import cranejax as cj
from cranejax import robustness as rb
from cranejax.cli import main as cli_main
from cranejax.sim import friction as fr_mod

F64 = jnp.float64
DAMPED = cj.DAMPED_GAINS
TARGET = (math.pi / 4, 0.5, 0.5)


#: The continuous closed loop (plant with friction + controller states) as one
#: ODE, built from the public API and integrated by scipy's Radau at rtol 1e-10,
#: atol 1e-12 with its exact Jacobian (``benchmarks.friction_convergence.radau``):
#: positions at the whole seconds of each convergence case, committed
#: (``radau_refs``; ``test_radau_refs.py`` solves them again).
RADAU = radau_refs.load()


#: (gains, true cargo mass kg, kick or None) of the closed-loop convergence cases.  The kicked case
#: knocks the cargo at 2 s (Δθ̇1 = 0.4, Δθ̇2 = −0.4 rad/s) against a Radau solve that restarts there with
#: the jumped velocities: measured 2.3e-6, 1.3e-7, 4.6e-9 at 1, 0.5, 0.25 ms (order 4.48, as unkicked);
#: with the kick 1 ms late the 1 ms error is 3.9e-4, so the test sees a kick applied at the wrong step.
#: (The knee redo does not matter more here than without the kick: 2.9e-5 at 1 ms without it either way.)
CONVERGENCE_CASES = {case: (cj.Gains.from_dict(g), m, k) for case, (g, m, k) in radau_refs.CLOSED_LOOP.items()}
#: The observed order each case is held to: the issue's target.
ORDER_FLOOR = {case: 1.8 for case in CONVERGENCE_CASES}


@pytest.fixture(scope="module")
def convergence():
    """case -> (max error at whole seconds at dt = 1, 0.5, 0.25 ms, observed order 1 -> 0.25 ms),
    each case computed once per module."""
    cache = {}

    def run(case):
        if case not in cache:
            gains, mass, kick = CONVERGENCE_CASES[case]
            # the unkicked cases knocked after the end: the kick stage is compiled into every case's program and
            # inert in the unkicked ones (dq + 0), so the three cases share one program per dt (3 compilations,
            # not 6).  Mutation that fails: passage_substeps returning 1 (no knee redo: order 1.75 < 1.8).
            knock = {"kick_time": 1e9, "kick_dq": (0.0,) * 5} if kick is None else {"kick_time": kick[0],
                                                                                    "kick_dq": kick[1]}
            ctrl = cj.AdaptiveController(gains=gains)
            plant = cj.CraneParams(m_c=mass, friction=cj.PAPER_FRICTION)
            start, seconds = radau_refs.START, radau_refs.SECONDS
            assert radau_refs.TARGET == TARGET
            ref = RADAU[f"closed_loop/{case}"]
            sc = cj.scenario(plant=plant, start=start, target=TARGET, **knock)
            errs = []
            for dt in (1e-3, 5e-4, 2.5e-4):
                tr = cj.simulate(ctrl, sc, duration=5.0, dt=dt, continuous=True, dtype=F64, record_every=1.0)
                np.testing.assert_array_equal(tr.t, seconds)
                errs.append(float(np.abs(np.asarray(tr.q) - ref).max()))
            order = math.log2(errs[0] / errs[2]) / 2
            print(f"{case}: max error at whole seconds: {errs[0]:.2e} (1 ms), {errs[1]:.2e} (0.5 ms), "
                  f"{errs[2]:.2e} (0.25 ms); observed order {order:.2f}")
            cache[case] = errs, order
        return cache[case]

    return run


@pytest.mark.slow
@pytest.mark.parametrize("case", CONVERGENCE_CASES)
def test_closed_loop_friction_converges_to_stiff_reference(case, convergence):
    """Continuous closed loop with the paper's friction over 5 s (estimator and
    filter running; both cases creep and stick on the trolley and hoist),
    against Radau: max error over the whole seconds at dt = 1, 0.5, 0.25 ms.
    Measured (2026-12-15, knee passages redone in 8·(1 ms/dt) substeps):
    damped 0.8 kg 2.3e-6, 1.3e-7, 4.6e-9 (order 4.49); paper gains 1 kg
    4.8e-6, 3.6e-7, 8.6e-9 (4.56).  Without the substeps (one ARS(3,4,3)
    step everywhere): 2.9e-5, 7.7e-6, 2.6e-6 (1.75) and 6.8e-5, 1.9e-5,
    4.9e-6 (1.89): the unresolved breakaways (docs/model.md §6).  The split
    scheme this replaced had 3.5e-2 at 1 ms."""
    errs, order = convergence(case)
    assert errs[0] <= 1e-4
    assert order >= ORDER_FLOOR[case]


def test_knee_passage_flags_breakaways_and_stops_only():
    """``knee_passage`` flags a step whose actuated velocity moves through
    tanh's knee (a breakaway from rest, a stop, a reversal, a slow breakaway
    through the knee's curved part) and no step that stays outside it
    (sliding) or drifts slowly inside it (creeping with the force changing
    slowly)."""
    fr = cj.PAPER_FRICTION
    f2 = np.asarray(fr.f2)
    rest, sliding = np.zeros(5), np.array([0.0, 0.05, -0.02, 0.0, 0.0])
    creep = np.array([0.0, 0.3 / f2[1], 0.0, 0.0, 0.0])  # f₂v = 0.3
    hoist = lambda x: np.array([0.0, 0.0, x / f2[2], 0.0, 0.0])  # hoist at f₂v = x
    cases = {"breakaway": (rest, sliding, True), "stop": (sliding, creep, True), "reversal": (sliding, -sliding, True),
             "hoist breakaway": (rest, np.array([0.0, 0.0, 2e-3, 0.0, 0.0]), True),
             # a slow hoist breakaway (Δ tanh only 0.036; the old tanh test missed it)
             "slow breakaway, curved part": (hoist(-1.88), hoist(-2.67), True),
             "sliding": (sliding, 1.1 * sliding, False), "creeping": (creep, 1.05 * creep, False),
             "creep drift": (hoist(0.70), hoist(0.80), False), "beyond the clip": (hoist(6.0), hoist(40.0), False),
             "slew (not stiff)": (rest, np.array([0.05, 0.0, 0.0, 0.0, 0.0]), False)}
    for name, (a, b, want) in cases.items():
        assert bool(fr_mod.knee_passage(fr, jnp.asarray(a), jnp.asarray(b))) is want, name
    # a rate: a change of 0.1 in f₂v is a passage in a 0.25 ms step, not in a 1 ms one
    a, b = jnp.asarray(hoist(-1.9)), jnp.asarray(hoist(-2.0))
    assert bool(fr_mod.knee_passage(fr, a, b, 2.5e-4)) and not bool(fr_mod.knee_passage(fr, a, b, 1e-3))


def test_passage_substeps_grow_as_one_over_dt():
    """8 substeps at 1 ms, twice as many per halving: the substep h²/(8 ms)."""
    assert [fr_mod.passage_substeps(h) for h in (2e-3, 1e-3, 5e-4, 2.5e-4, 1e-4)] == [4, 8, 16, 32, 80]
    assert fr_mod.passage_substeps(0.1) == 1


@pytest.mark.slow
def test_redo_of_a_few_rows_equals_single_runs_and_differentiates():
    """In a continuous friction batch the rows to redo in substeps are
    gathered into the smallest sub-batch of ``rollout.redo_ladder(B)`` that
    holds them (``rollout.redo_rows``).  A batch of two moves has the ladder
    (1, 2): in its first 0.1 s five steps redo one row in a one-row
    sub-batch and two steps both rows in a two-row one.  Each row equals its
    single run (where the batch is the one row) to 1e-12, and the gradient of
    both rows' cost through the gathers and scatters equals central
    differences.  This is the suite's gradient through continuous friction
    (the trolley and hoist break away from rest, a ``lax.switch`` in the
    loop): a test of its own on the single move (the ladder (1,)) compiled
    a second gradient program of 35-45 s for a subset of this one's paths."""
    from cranejax.sim import rollout

    assert rollout.redo_ladder(2) == (1, 2) and rollout.redo_ladder(1) == (1,)
    assert rollout.redo_ladder(1024) == (16, 64, 256, 1024)
    plants = [cj.CraneParams(m_c=m, friction=cj.PAPER_FRICTION) for m in (0.8, 2.0)]
    targets = [TARGET, (-0.5, 0.3, 0.4)]
    scs = [cj.scenario(plant=p, target=t) for p, t in zip(plants, targets)]
    batch = cj.stack_scenarios(scs)
    run = lambda ctrl, sc: cj.simulate(ctrl, sc, duration=0.1, dt=1e-3, continuous=True, dtype=F64, record_every=0.01)
    ctrl = cj.AdaptiveController(gains=DAMPED)
    both = run(ctrl, batch)
    for i, sc in enumerate(scs):
        np.testing.assert_allclose(np.asarray(both.q[i]), np.asarray(run(ctrl, sc).q), rtol=0, atol=1e-12)

    def cost(k):
        gains = DAMPED.replace(kp=jnp.asarray([35.0, k[0], k[1]], F64))
        tr = run(cj.AdaptiveController(gains=gains), batch)
        return jnp.mean(tr.q[..., 1] ** 2 + tr.q[..., 2] ** 2 + tr.q[..., 3] ** 2)

    assert_gradient_matches_central_differences(cost, jnp.asarray([86.0, 220.0]))


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_friction_solve_solves_the_implicit_equation():
    """``solve_friction`` returns v with v = z − c M(q)⁻¹ P f(Pᵀv) (dense solve
    of the residual) at random states, sticking and sliding velocities and the
    step lengths the integrator uses; Φ = (v − z)/c; N is M⁻¹'s actuated block."""
    rng = np.random.default_rng(0)
    p = jax.tree.map(lambda x: jnp.asarray(x, F64), cj.CraneParams(m_c=0.8, friction=cj.PAPER_FRICTION))
    f1, f2, f3 = (np.asarray(getattr(p.friction, k)) for k in ("f1", "f2", "f3"))
    qs, zs, cs = [], [], []
    for case in range(40):  # the random states drawn in the order of the former loop of one case at a time
        qs.append(rng.uniform([-1, -0.5, 0.1, -0.6, -0.6], [1, 1, 1, 0.6, 0.6]))
        zs.append(rng.normal(size=5) * (1e-3 if case % 2 else 0.3))
        cs.append(fr_mod.GAMMA * rng.choice([1e-3, 5e-3]))
    qs, zs, cs = np.array(qs), np.array(zs), np.array(cs)
    trigs = np.stack([np.sin(qs[:, 3]), np.cos(qs[:, 3]), np.sin(qs[:, 4]), np.cos(qs[:, 4])], axis=1)

    def solve(q, trig, z, c):  # one case; the 40 cases in one jitted, vmapped call (not 40 × op by op)
        qr, tr, zr = tuple(q[i] for i in range(5)), tuple(trig[i] for i in range(4)), tuple(z[i] for i in range(5))
        v, phi, _ = fr_mod.solve_friction(p, qr, tr, zr, c, zr[:3], iterations=30)
        n = fr_mod.actuated_inverse_mass(p, qr, tr)
        return jnp.stack(v), jnp.stack(phi), jnp.stack([jnp.stack([jnp.asarray(x, F64) for x in row]) for row in n])

    vs, phis, ns = (np.asarray(x) for x in jax.jit(jax.vmap(solve))(qs, trigs, zs, cs))
    minvs = np.linalg.inv(np.asarray(cj.mass_matrix(p, jnp.asarray(qs))))
    worst = 0.0
    for v, phi, n, minv, z, c in zip(vs, phis, ns, minvs, zs, cs):
        fv = f1 * np.tanh(f2 * v[:3]) + f3 * np.abs(v[:3]) * v[:3]
        worst = max(worst, np.abs(v - (z - c * minv[:, :3] @ fv)).max() / c)
        np.testing.assert_allclose(phi, (v - z) / c, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(n, minv[:3, :3], rtol=1e-12, atol=1e-14)
    assert worst < 1e-8  # acceleration residual, m/s²


def test_friction_solve_does_not_cycle_from_the_saturated_branch():
    """A trolley stage that sticks (right-hand side β = 0.9 c f₁/m_t, root in
    tanh's linear zone) started from the previous stage's velocity on the
    saturated branch, g = 0.3 c f₁/m_t (kept as the guess: residual 0.4 c f₁/m_t
    ≤ half the Coulomb level).  An unbracketed Newton step lands at −0.1 c f₁/m_t,
    the next one at 1.9 c f₁/m_t, and so on for ever; bracketed, the iterates
    stay in [0, β] and reach the root.  Swing angles zero: the rows decouple."""
    p = jax.tree.map(lambda x: jnp.asarray(x, F64), cj.CraneParams(m_c=0.8, friction=cj.PAPER_FRICTION))
    c = fr_mod.GAMMA * 1e-3
    unit = c * float(p.friction.f1[1]) / float(p.m_t)  # c f₁ / m_t, m/s
    qr = tuple(jnp.asarray(x, F64) for x in (0.3, 0.4, 0.5, 0.0, 0.0))
    trig = tuple(jnp.asarray(x, F64) for x in (0.0, 1.0, 0.0, 1.0))
    z = tuple(jnp.asarray(x, F64) for x in (0.0, 0.9 * unit, 0.0, 0.0, 0.0))
    v, _, _ = fr_mod.solve_friction(p, qr, trig, z, c, (z[0], jnp.asarray(0.3 * unit, F64), z[2]), iterations=10)
    v1 = float(v[1])
    f = float(p.friction.f1[1]) * math.tanh(float(p.friction.f2[1]) * v1) + float(p.friction.f3[1]) * abs(v1) * v1
    assert 0.0 <= v1 < 0.9 * unit
    assert abs(v1 - 0.9 * unit + c * f / float(p.m_t)) / c < 1e-8  # acceleration residual, m/s²


def assert_gradient_matches_central_differences(cost, space, step=1e-6, rtol=1e-5, shared_forward=True):
    """jax.grad of ``cost`` at ``space`` (kp of trolley and hoist) is finite and
    each entry equals the central difference with a relative step ``step``.
    ``shared_forward``: the differences from ``cost`` itself, not jitted around
    the rollout (each call runs simulate's own compiled program, the one a test's
    forward runs of the same structure build too); False: from the values of
    the gradient's own compiled program (``jax.value_and_grad``), where no other
    run builds that forward program (one compilation of the rollout fewer)."""
    value_and_grad = jax.jit(jax.value_and_grad(cost))
    g = value_and_grad(space)[1]
    assert np.all(np.isfinite(np.asarray(g)))
    f = cost if shared_forward else (lambda k: value_and_grad(k)[0])
    for i in range(len(space)):
        e = jnp.zeros(len(space)).at[i].set(step * space[i])
        fd = (f(space + e) - f(space - e)) / (2 * e[i])
        rel = abs(float(g[i]) - float(fd)) / abs(float(fd))
        print(f"d cost / d kp[{i + 1}]: autodiff {float(g[i]):.9e}, central difference {float(fd):.9e}, rel {rel:.1e}")
        assert rel < rtol


@pytest.mark.slow
def test_gradient_through_friction_matches_finite_differences():
    """d(cost)/d(gains) through a sampled friction rollout (float64, 0.6 s,
    trolley and hoist creeping) is finite and equals central differences.
    The step is 1e-6 of the gain: stick–slip makes the cost wiggle on the
    scale of 1e-3 of a gain (central differences at 1e-2, 1e-3, 1e-4 of kp₃
    gave −7.9e-5, −5.5e-5, −6.79e-5; from 1e-5 down they agree to 1e-5).
    Since the friction stages are differentiated as their exact root (the
    implicit function theorem, not the 3 Newton sweeps), d/d kp₃ differs
    from central differences of the 3-sweep simulator by the Newton
    residual's derivative: 5.3e-5 relative (−7.1642e-5 against −7.1638e-5;
    kp₂ 1.3e-9), measured 2026-12-21; hence rtol 1e-4 here."""
    sc = cj.scenario(plant=cj.CraneParams(friction=cj.PAPER_FRICTION))
    space = jnp.asarray([86.0, 220.0])  # kp of trolley and hoist

    def cost(k):
        gains = DAMPED.replace(kp=jnp.asarray([35.0, k[0], k[1]], F64))
        tr = cj.simulate(cj.AdaptiveController(gains=gains), sc, duration=0.6, dtype=F64, record_every=0.05)
        return jnp.mean((tr.q[:, 1] - 0.5) ** 2 + (tr.q[:, 2] - 0.5) ** 2 + tr.q[:, 3] ** 2)

    assert_gradient_matches_central_differences(cost, space, rtol=1e-4, shared_forward=False)


@pytest.fixture(scope="module")
def friction_study(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("fric") / "study")
    cfg = rb.load_config({
        "study": {"name": "fric", "seed": 1, "samples_per_cell": 1},
        "simulation": {"duration": 3.0, "dtype": "float64"},
        "run": {"batch_size": 4},
        "controllers": {"paper": {"type": "proposed"}},
        "factors": {"m_c": {"grid": [0.6, 1.0, 1.7]}, "start_theta1_deg": 3.0, "friction": True,
                    "control_period": {"grid": [0.005, 0.0]}},
        "metrics": {"residual_after": 1.0},
    })
    rb.run_study(cfg, out, progress=False, figures=False)
    return cfg, out


@pytest.mark.slow
def test_friction_study_row_equals_its_simulate_reproduction(friction_study, tmp_path):
    """A robustness row with friction (float64, batched and padded, sampled and
    continuous) and the `cranejax simulate --friction --x64` command that
    `--show` prints agree to 1e-9 in every metric."""
    import csv

    from cranejax.robustness.cli import simulate_command

    cfg, out = friction_study
    sset = rb.ScenarioSet.load(os.path.join(out, "scenarios.npz"))
    with open(os.path.join(out, "metrics.csv")) as fh:
        rows = list(csv.DictReader(fh))
    worst = 0.0
    for row in rows:
        i = int(row["scenario"])
        argv, why = simulate_command(cfg, sset, i, "paper")
        assert not why and "--friction" in argv and "--x64" in argv
        assert cli_main(argv[1:] + ["--no-plots", "--out", str(tmp_path / str(i))]) == 0
        with open(tmp_path / str(i) / "metrics.json") as fh:
            m = json.load(fh)
        pairs = [(m["final_error"]["x_m"], row["final_error_x_m"]), (m["final_error"]["l_m"], row["final_error_l_m"]),
                 (m["final_m_hat_kg"], row["final_m_hat_kg"]), (m["peak_swing_deg"], row["peak_swing_deg"])]
        for a, b in pairs:
            worst = max(worst, abs(float(a) - float(b)))
    print(f"largest |simulate − robustness row| over {len(rows)} friction rows: {worst:.1e}")
    assert worst <= 1e-9
