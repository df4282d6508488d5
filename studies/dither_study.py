"""The study behind ``docs/tuning/robust/friction_swing_dither.json`` (docs/friction_laws.md,
"A stiffer swing term does not lower that floor" and "A stiction-breaking dither").

Forward-only, on moves of the harder envelope (``tuning.evaluate.HARD_ENVELOPE``, its one-period
delay included) with the time settings of a tune config; every table prints one row per variant:
failures, share below 0.5° after 10 s (and per swing angle), median residual, share within
10 mm on x and within all three tolerances, worst final |e_x|, peak |Fx|.

    python -m studies.dither_study sign     [--seed 7] [--n 64]   # Coulomb compensation on the sign of u
    python -m studies.dither_study amplitude [--seed 7] [--n 64]  # the shipped file + a trolley dither
    python -m studies.dither_study search   [--seed 7] [--n 64] [--draws 120]   # the random search
    python -m studies.dither_study periods  [--seed 7] [--n 64]   # dither_periods N and amplitude against a drive lag
    python -m studies.dither_study check    [--seed S] [--n N]    # the dither file: amplitude, friction, lag
    python -m studies.dither_study vibration                      # the trolley's dither motion at rest, Exp. 1
    python -m studies.dither_study gate     [--seed S] [--n N]    # the dither faded below a swing peak (dither_gate)
    python -m studies.dither_study nominal  [--seed 7] [--n 64] [--file F]  # F's dither × 0 … 1.5, nominal envelope
    python -m studies.dither_study margins  [--seed 7] [--n 64]   # joint_search.json's 6 best: dither × 0.5 … 1.5
    python -m studies.dither_study joint --n 32 [--seed 7] [--draws D] [--stage 2]  # both envelopes

``sign`` uses ``SignCompensated``, a study-only law (not registered, not exported): the
friction_swing law with u ← u + f̂·w(e)·tanh(u/δ), u the law's own commanded force on that axis
before this term, w = exp(−(e/gate)²) (or 1 without a gate).  The seed used for every choice is 7
(the harder envelope's held-out seed 20261221 is used by ``check`` and ``tuning.evaluate`` only).
"""

from __future__ import annotations

import argparse
import json

import jax.numpy as jnp
import numpy as np

import cranejax
from cranejax.common import cache
from cranejax.common.pytree import pytree_dataclass
from cranejax.control.friction_law import FrictionSwingController
from tuning import config as cfgmod
from tuning import evaluate

SHIPPED = "docs/tuning/robust/friction_swing.json"
DITHER = "docs/tuning/robust/friction_swing_dither.json"
CONFIG = "configs/tune_exp1_robust.toml"


@pytree_dataclass
class SignCompensated(FrictionSwingController):
    """friction_swing + f̂·w(e)·tanh(u/δ) per axis (study only).

    f_hat (3,) N·m, N, N; delta (3,) N·m, N, N; gate (3,) rad, m, m (0: no gate, w = 1)."""

    f_hat: jnp.ndarray = (0.0, 0.0, 0.0)
    delta: jnp.ndarray = (1.0, 1.0, 1.0)
    gate: jnp.ndarray = (0.0, 0.0, 0.0)

    def force(self, state, meas, target):
        u = super().force(state, meas, target)
        fh, d, g = (jnp.asarray(x, u.dtype) for x in (self.f_hat, self.delta, self.gate))
        e = meas.q[:3] - target
        w = jnp.where(g > 0, jnp.exp(-(e / jnp.where(g > 0, g, 1.0)) ** 2), 1.0)
        return u + w * fh * jnp.tanh(u / d)


def _with(base, cls=None, **fields):
    """``base``'s fields as ``cls`` (default its own class), ``fields`` replaced (lists → arrays)."""
    f = {k: getattr(base, k) for k in base.__dataclass_fields__}
    f.update({k: np.asarray(v, float) if isinstance(v, (list, tuple)) else v for k, v in fields.items()})
    return (cls or type(base))(**f)


def score(cfg, controller, scenarios, duration=30.0) -> dict:
    """The figures of one variant on ``scenarios`` (plain floats)."""
    obj = evaluate.evaluation_objective(cfg).replace(duration=duration)
    tr = obj.simulate(controller, scenarios)
    t, q, failed = np.asarray(tr.t), np.asarray(tr.q), np.asarray(tr.failed)
    after = t >= 10.0
    r1, r2 = (np.degrees(np.abs(q[:, after, i]).max(1)) for i in (3, 4))
    res = np.maximum(r1, r2)
    fe = np.abs(q[:, -1, :3] - np.asarray(tr.target))
    ok = ~failed
    ex = (fe[:, 1] <= 0.01) & ok
    return {"failed": int(failed.sum()), "n": int(failed.size), "below": float(np.mean((res < 0.5) & ok)),
            "below_theta1": float(np.mean((r1 < 0.5) & ok)), "below_theta2": float(np.mean((r2 < 0.5) & ok)),
            "median_residual_deg": float(np.median(res[ok])) if ok.any() else None,
            "x_within": float(ex.mean()),
            "all_within": float(np.mean(ex & (fe[:, 0] <= np.radians(0.5)) & (fe[:, 2] <= 0.01))),
            "worst_ex_mm": float(1000 * fe[ok, 1].max()) if ok.any() else None,
            "peak_Fx_N": float(np.abs(np.asarray(tr.u)[ok, :, 1]).max()) if ok.any() else None}


def row(label, s) -> str:
    med = "—" if s["median_residual_deg"] is None else f"{s['median_residual_deg']:.2f}"
    wex = "—" if s["worst_ex_mm"] is None else f"{s['worst_ex_mm']:.1f}"
    fx = "—" if s["peak_Fx_N"] is None else f"{s['peak_Fx_N']:.0f}"
    return (f"| {label} | {s['failed']} of {s['n']} | {100 * s['below']:.1f} % | {100 * s['below_theta1']:.1f} % / "
            f"{100 * s['below_theta2']:.1f} % | {med} | {100 * s['x_within']:.1f} % | {100 * s['all_within']:.1f} % | "
            f"{wex} | {fx} |")


HEADER = ("| variant | failed | < 0.5° after 10 s | θ1 / θ2 < 0.5° | median residual (°) | abs(e_x) ≤ 10 mm | "
          "all three | worst abs(e_x) (mm) | peak abs(Fx) (N) |\n|---|---|---|---|---|---|---|---|---|")


def moves(cfg, n, seed, **extra):
    """``n`` moves of the harder envelope (plus ``extra`` factors, e.g. actuator_lag_s) from ``seed``."""
    import jax

    from tuning.scenarios import ScenarioDistribution

    spec = {**evaluate.HARD_ENVELOPE, **extra}
    dist = ScenarioDistribution(control_period=cfg["simulation"]["control_period"], **spec)
    sc = dist.scenario_set(n, seed).to_scenarios(np.arange(n))
    return jax.tree.map(jnp.asarray, sc)


def variants_sign(base):
    yield "shipped file (f̂ = 0)", base
    for fh in (10.0, 17.0, 25.0, 35.0):
        for d in (1.0, 5.0):
            yield f"f̂ = {fh:g} N, δ = {d:g} N", _with(base, SignCompensated, f_hat=[0.0, fh, 0.0], delta=[1.0, d, 1.0])
    for fh, g in ((20.0, 0.005), (35.0, 0.005), (20.0, 0.02)):
        yield (f"f̂ = {fh:g} N, δ = 0.5 N, gate {1000 * g:g} mm",
               _with(base, SignCompensated, f_hat=[0.0, fh, 0.0], delta=[1.0, 0.5, 1.0], gate=[0.0, g, 0.0]))


def variants_amplitude(base):
    yield "shipped file (no dither)", base
    ks = np.asarray(base.k_swing, float)
    for a in (20.0, 40.0, 60.0, 80.0, 120.0):
        yield f"+ trolley dither {a:g} N", _with(base, dither=[0.0, a, 0.0])
    for a in (40.0, 60.0, 90.0):
        for s in (0.5, 0.75, 1.25):
            yield f"+ dither {a:g} N, k_swing[1] × {s:g}", _with(base, dither=[0.0, a, 0.0], k_swing=ks * np.array([1, s]))


def search_draw(base, p):
    """The shipped file with the trolley's kp, φ, k_swing[1], f_c[1], eps[1] and dither from ``p``."""
    g = base.gains
    kp, phi = np.array(g.kp, float), np.array(g.phi, float)
    kp[1], phi[1] = p["kp1"], p["phi1"]
    put = lambda name, i, v: [v if j == i else float(x) for j, x in enumerate(np.asarray(getattr(base, name)))]
    return _with(base, gains=g.replace(kp=kp, phi=phi), k_swing=put("k_swing", 1, p["ks1"]),
                 f_c=put("f_c", 1, p["fc1"]), eps=put("eps", 1, p["eps1"]), dither=[0.0, p["A"], 0.0])


#: The search box (log-uniform): trolley dither (N), k_swing[1] (N/rad), f_c[1] (N), eps[1] (m), kp[1] (N/m), φ[1].
BOX = {"A": (20, 150), "ks1": (1000, 6000), "fc1": (30, 100), "eps1": (0.003, 0.03), "kp1": (50, 250), "phi1": (30, 150)}


def search(cfg, base, scen, draws, rng_seed=11):
    """Draw ``draws`` points of ``BOX`` (the first: dither 60 N, k_swing[1] × 0.5, rest as shipped);
    the rows sorted best first (no failure, then min(share below 0.5°, share within all three))."""
    rng = np.random.default_rng(rng_seed)
    g = base.gains
    rows = []
    for i in range(draws):
        p = {k: float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for k, (lo, hi) in BOX.items()}
        if i == 0:
            p = {"A": 60.0, "ks1": 0.5 * float(base.k_swing[1]), "fc1": float(base.f_c[1]), "eps1": float(base.eps[1]),
                 "kp1": float(g.kp[1]), "phi1": float(g.phi[1])}
        s = score(cfg, search_draw(base, p), scen)
        rows.append({"draw": i, "params": p, "score": s})
        print(i, json.dumps({k: round(v, 4) for k, v in p.items()}), row("", s), flush=True)
    rows.sort(key=lambda r: (r["score"]["failed"] == 0, min(r["score"]["below"], r["score"]["all_within"]),
                             r["score"]["below"], -(r["score"]["median_residual_deg"] or 1e9)), reverse=True)
    return rows


#: The joint search's box (log-uniform), about the dither file: trolley dither (N), k_swing[1] (N/rad),
#: f_c[1] (N), eps[1] (m), kp[1] (N/m), φ[1], k_i[1] (N/(m·s)); k_swing[1] and f_c/eps near or below the
#: ≈ 1000 N/rad, 1000 N/m the frictionless sampled loop tolerates.
#: Stage 1 (``--stage 1``, stopped after 72 draws): its best draws sat at the box's largest eps and lowest
#: f_c/eps, so stage 2 (the default) widens it towards the swing-feedback file (k_swing[1] 135, kp[1] 41).
JOINT_BOXES = {1: {"A": (40, 150), "ks1": (200, 1600), "fc1": (20, 80), "eps1": (0.01, 0.08), "kp1": (40, 250),
                   "phi1": (30, 120), "ki1": (3, 40)},
               2: {"A": (40, 250), "ks1": (80, 1000), "fc1": (8, 60), "eps1": (0.03, 0.2), "kp1": (30, 200),
                   "phi1": (30, 120), "ki1": (2, 40)}}
NOMINAL_CONFIG = "configs/tune_exp1_swing.toml"


def joint_draw(base, p):
    """``search_draw`` on ``base`` with k_i[1] from ``p`` (if given)."""
    c = search_draw(base, p)
    if "ki1" in p:
        c = _with(c, k_i=[float(np.asarray(base.k_i)[0]), p["ki1"]])
    return c


def joint(cfg, cfg_nom, base, hard, nom, draws, stage=2, rng_seed=13, duration=20.0):
    """Draw ``draws`` points of ``JOINT_BOXES[stage]`` (the first: the dither file itself) and score each on the harder
    envelope's moves ``hard`` (config ``cfg``) and the nominal envelope's ``nom`` (``cfg_nom``), ``duration`` s;
    rows sorted best first by the worse of the two envelopes (no failure, then min over both of share below
    0.5° and share within all three)."""
    import time

    rng = np.random.default_rng(rng_seed)
    g = base.gains
    rows = []
    for i in range(draws):
        p = {k: float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for k, (lo, hi) in JOINT_BOXES[stage].items()}
        if i == 0:
            p = {"A": float(base.dither[1]), "ks1": float(base.k_swing[1]), "fc1": float(base.f_c[1]),
                 "eps1": float(base.eps[1]), "kp1": float(g.kp[1]), "phi1": float(g.phi[1]), "ki1": float(base.k_i[1])}
        c = joint_draw(base, p)
        t0 = time.time()
        sh, sn = score(cfg, c, hard, duration), score(cfg_nom, c, nom, duration)
        worst = min(sh["below"], sh["all_within"], sn["below"], sn["all_within"])
        rows.append({"draw": i, "params": p, "hard": sh, "nominal": sn, "worst": worst})
        print(i, f"{time.time() - t0:.0f} s", json.dumps({k: round(v, 4) for k, v in p.items()}),
              f"worst {worst:.3f}", "hard", row("", sh), "nominal", row("", sn), flush=True)
    rows.sort(key=joint_key, reverse=True)
    return rows


def joint_key(r):
    """The joint search's rank (larger is better): no failure, the worse envelope's min(share below 0.5°, share
    within all three), the worse share below 0.5°, then the smaller worse median residual swing."""
    med = max(r["hard"]["median_residual_deg"] or 1e9, r["nominal"]["median_residual_deg"] or 1e9)
    return (r["hard"]["failed"] + r["nominal"]["failed"] == 0, r["worst"],
            min(r["hard"]["below"], r["nominal"]["below"]), -med)


NOMINAL_SAFE = "docs/tuning/robust/friction_swing_dither_nominal.json"


#: The draw of the stored joint search written to NOMINAL_SAFE: of the 6 that meet both envelopes on seed 7,
#: the one whose shares hold best with its dither × 0.5 … 1.5 (``margins``); the first-ranked, 18, does not.
NOMINAL_SAFE_DRAW = 117


def save_joint(rows_json, path=NOMINAL_SAFE, draw=NOMINAL_SAFE_DRAW):
    """Write draw ``draw`` of a ``joint --out`` file as a controller file: the dither file with that draw's
    trolley parameters, its ``tuned_for`` record kept but for the source."""
    with open(rows_json) as fh:
        r = next(x for x in json.load(fh) if x["draw"] == draw)
    with open(DITHER) as fh:
        data = json.load(fh)
    tuned = data["tuned_for"]
    tuned["source"] = ("docs/friction_laws.md, 'The dither on both envelopes': friction_swing_dither.json with the trolley's "
                       "kp, phi, k_swing[1], f_c[1], eps[1], k_i[1] and dither drawn by a forward-only random search "
                       f"(draw {r['draw']} of python -m studies.dither_study joint --n 32 --draws 420, log-uniform, "
                       "32 moves of the harder envelope and 32 of the nominal one (configs/tune_exp1_swing.toml), "
                       "seed 7, 20 s runs, ranked by the worse envelope; "
                       + ("of the 6 draws that met both, the one that held best with its dither x 0.5 to 1.5: "
                          "python -m studies.dither_study margins" if draw == NOMINAL_SAFE_DRAW else
                          "the first-ranked draw, superseded by friction_swing_dither_nominal.json")
                       + "); the envelope above is the harder one's")
    cranejax.save_controller(joint_draw(cranejax.load_controller(DITHER), r["params"]), path, tuned_for=tuned)
    return r


def variants_check(dither):
    d = np.asarray(dither.dither, float)
    yield "dither file", dither
    for s in (0.0, 0.5, 0.75, 1.25, 1.5):
        yield f"dither × {s:g}", _with(dither, dither=d * s)


def gate_table(cfg, scen) -> int:
    """The dither file with its dither faded below a swing peak of 0.1–0.8° (``dither_gate``, τ 2 s) and
    never: the figures of ``score`` plus the trolley's median and worst peak-to-peak x over the last 5 s
    of the 30 s (recorded every 5 ms)."""
    d = cranejax.load_controller(DITHER)
    obj = evaluate.evaluation_objective(cfg).replace(duration=30.0, record_every=cfg["simulation"]["control_period"])
    print(HEADER.replace(" |\n", " | x peak-to-peak at rest, median / max (mm) |\n", 1) + "---|")
    variants = [("dither file", d), ("never faded (dither_gate 0)", _with(d, dither_gate=0.0)),
                ("dither × 0", _with(d, dither=np.zeros(3)))]
    for g in (0.1, 0.2, 0.4, 0.8):
        variants.append((f"faded below {g:g}° (τ 2 s)", _with(d, dither_gate=float(np.radians(g)), dither_tau=2.0)))
    for label, c in variants:
        sc = score(cfg, c, scen)
        tr = obj.simulate(c, scen)
        t, q, failed = np.asarray(tr.t), np.asarray(tr.q), np.asarray(tr.failed)
        ptp = 1000 * np.ptp(q[~failed][:, t >= 25.0, 1], axis=1)
        print(row(label, sc) + f" {np.median(ptp):.3f} / {ptp.max():.3f} |", flush=True)
    return 0


def vibration(path=DITHER) -> int:
    """Exp. 1 with the paper's friction × 0.5, 1, 1.5, 30 s sampled, recorded every 5 ms: the trolley's
    peak-to-peak motion x and speed ẋ over the last 5 s, for the dither file (N = 4, faded below 0.8°) and
    with N = 1, each also never faded (dither_gate 0)."""
    d = cranejax.load_controller(path)
    fr = cranejax.PAPER_FRICTION
    batch = cranejax.stack_scenarios([cranejax.scenario(plant=cranejax.CraneParams(
        m_c=1.0, friction=fr.replace(f1=np.asarray(fr.f1) * k, f3=np.asarray(fr.f3) * k))) for k in (0.5, 1.0, 1.5)])
    print("| dither_periods | faded | friction × | x peak-to-peak, last 5 s (mm) | ẋ peak-to-peak (mm/s) | "
          "final e_x (mm) |\n|---|---|---|---|---|---|")
    for n_hold, gate in ((4, d.dither_gate), (4, 0.0), (1, d.dither_gate), (1, 0.0)):
        tr = cranejax.simulate(_with(d, dither_periods=n_hold, dither_gate=gate), batch, duration=30.0,
                               record_every=0.005)
        t, q, dq = np.asarray(tr.t), np.asarray(tr.q), np.asarray(tr.dq)
        last = t >= 25.0
        for i, k in enumerate((0.5, 1.0, 1.5)):
            x, v = q[i, last, 1], dq[i, last, 1]
            print(f"| {n_hold} | {'below %.2g°' % np.degrees(gate) if gate else 'never'} | {k:g} | "
                  f"{1000 * np.ptp(x):.3f} | {1000 * np.ptp(v):.1f} | {1000 * (q[i, -1, 1] - 0.5):.2f} |")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.dither_study", description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("sign", "amplitude", "search", "periods", "check", "vibration", "gate",
                                        "joint", "nominal", "margins"))
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--n", type=int, default=64)
    p.add_argument("--draws", type=int, default=120)
    p.add_argument("--stage", type=int, default=2, choices=(1, 2), help="joint: the search box (JOINT_BOXES)")
    p.add_argument("--file", default=DITHER, help="check, vibration: the controller file (default the dither file)")
    p.add_argument("--config", default=CONFIG)
    p.add_argument("--out", help="search: write the 15 best draws here (JSON)")
    a = p.parse_args(argv)
    cache.start(p.prog, p.error)  # the persistent compilation cache, as every command line
    if a.what == "vibration":
        return vibration(a.file)
    cfg, _ = cfgmod.load(a.config)
    if a.what == "nominal":  # the file's dither scaled, on the nominal (frictionless) envelope's moves
        cfg_nom, _ = cfgmod.load(NOMINAL_CONFIG)
        nom = evaluate.heldout_batch(cfg_nom, a.n, a.seed)
        print(f"{a.n} moves of the nominal envelope ({NOMINAL_CONFIG}), seed {a.seed}, 30 s, {a.file}\n\n{HEADER}")
        for label, c in variants_check(cranejax.load_controller(a.file)):
            print(row(label, score(cfg_nom, c, nom)), flush=True)
        return 0
    if a.what == "margins":  # the joint search's 6 best draws with their dither scaled, harder envelope
        with open("docs/tuning/robust/joint_search.json") as fh:
            best = sorted(json.load(fh), key=joint_key, reverse=True)[:6]
        print(f"{a.n} moves of the harder envelope, seed {a.seed}, {a.config}, 30 s\n\n{HEADER}")
        d, scen = cranejax.load_controller(DITHER), moves(cfg, a.n, a.seed)
        for r in best:
            c = joint_draw(d, r["params"])
            for k in (0.5, 0.75, 1.0, 1.25, 1.5):
                print(row(f"draw {r['draw']} (A {r['params']['A']:.0f} N), dither × {k:g}",
                          score(cfg, _with(c, dither=np.asarray(c.dither, float) * k), scen)), flush=True)
        return 0
    if a.what == "joint":
        cfg_nom, _ = cfgmod.load(NOMINAL_CONFIG)
        hard = moves(cfg, a.n, a.seed)
        nom = evaluate.heldout_batch(cfg_nom, a.n, a.seed)
        print(f"{a.n} moves of the harder envelope ({a.config}) and of the nominal one ({NOMINAL_CONFIG}), "
              f"seed {a.seed}, 20 s\n")
        rows = joint(cfg, cfg_nom, cranejax.load_controller(DITHER), hard, nom, a.draws, a.stage)
        if a.out:
            with open(a.out, "w") as fh:
                json.dump(rows[:15], fh, indent=1)
        print(HEADER.replace("| variant |", "| draw, envelope |", 1))
        for r in rows[:10]:
            lab = f"draw {r['draw']}: " + ", ".join(f"{k} {v:.4g}" for k, v in r["params"].items())
            print(row(lab + ", hard", r["hard"]))
            print(row(lab + ", nominal", r["nominal"]))
        return 0
    base = cranejax.load_controller(SHIPPED)
    scen = moves(cfg, a.n, a.seed)
    print(f"{a.n} moves of the harder envelope, seed {a.seed}, {a.config}, 30 s\n")
    if a.what == "search":
        rows = search(cfg, base, scen, a.draws)
        if a.out:
            with open(a.out, "w") as fh:
                json.dump(rows[:15], fh, indent=1)
        print(HEADER)
        for r in rows[:15]:
            print(row(f"draw {r['draw']}: " + ", ".join(f"{k} {v:.4g}" for k, v in r["params"].items()), r["score"]))
        return 0
    if a.what == "gate":
        return gate_table(cfg, scen)
    print(HEADER)
    if a.what == "periods":  # the search's point (the file, never faded) with N = 1, 2, 4, 8, dither × 0.5 … 1.5
        d = cranejax.load_controller(DITHER)
        amp = np.asarray(d.dither, float)
        for lag in (0.0, 0.005, 0.01, 0.02):
            s = moves(cfg, a.n, a.seed, **({"actuator_lag_s": lag} if lag else {}))
            for n_hold in (1, 2, 4, 8):
                for k in (0.5, 0.75, 1.0, 1.5):
                    c = _with(d, dither=amp * k, dither_periods=n_hold, dither_gate=0.0)  # chosen never faded
                    print(row(f"lag {1000 * lag:g} ms, N = {n_hold} ({1 / (2 * n_hold * 0.005):g} Hz), dither × {k:g}",
                              score(cfg, c, s)), flush=True)
        return 0
    if a.what == "check":
        dither = cranejax.load_controller(a.file)
        for label, c in variants_check(dither):
            print(row(label, score(cfg, c, scen)), flush=True)
        for k in (1.75, 2.0, 2.5):  # friction above the envelope: the scale drawn from [k, k]
            s = moves(cfg, a.n, a.seed, friction_scale={"uniform": [k, k]})
            print(row(f"dither file, friction × {k:g}", score(cfg, dither, s)), flush=True)
        print(row("dither file with N = 1", score(cfg, _with(dither, dither_periods=1), scen)), flush=True)
        for lag in (0.002, 0.005, 0.01, 0.02):  # a first-order drive lag on every axis
            s = moves(cfg, a.n, a.seed, actuator_lag_s=lag)
            print(row(f"dither file, actuator lag {1000 * lag:g} ms", score(cfg, dither, s)), flush=True)
            print(row(f"dither file with N = 1, actuator lag {1000 * lag:g} ms",
                      score(cfg, _with(dither, dither_periods=1), s)), flush=True)
            print(row(f"shipped file, actuator lag {1000 * lag:g} ms", score(cfg, base, s)), flush=True)
        return 0
    for label, c in (variants_sign(base) if a.what == "sign" else variants_amplitude(base)):
        print(row(label, score(cfg, c, scen)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
