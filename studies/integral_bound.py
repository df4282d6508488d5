"""Linear evidence for the integral law (``"swing_integral"``): decay rates with the integrators.

Integral action adds two slow poles (one per integrator) to the slew and
trolley loops; too much of it makes the positioning ring (a PI loop whose
integrator zero k_i/k_s lies above the axis's natural frequency).  As
``studies.swing_bound.full_check`` does for the other laws, this module builds
the closed loop of the *actual controller class* about its rest point at the
target, frictionless (friction is not smooth at v = 0: this is the linear part
of the evidence; the friction runs are in ``docs/friction_laws.md``):

- ``loop_matrix``: the continuous-time loop, plant (q, q̇) from
  ``cranejax.linearise`` and every controller state (filter q_v, ξ; ∫e_l; I_θs,
  I_x) differentiated with ``jax.jacfwd`` through the law's own ``force`` and
  ``rates`` (positions only); 10 + 9 states.
- ``sampled_map``: the one-period map of the sampled loop: the plant advanced
  exactly over the period T with the input held (matrix exponential), the
  controller by its own ``advance`` (the exact ZOH step the simulator runs).

``decay_rates`` gives σ = −max Re λ (continuous) and −ln ρ / T (sampled) per
cargo mass and cable length; the law's integrators are inside their clamp at
the rest point (I_a = 0), so the clamp does not enter the linear loop.

    python -m studies.integral_bound --controller docs/tuning/robust/swing_integral.json \
        --out docs/tuning/robust/integral_bound.json
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

import cranejax
from cranejax.common import cache, jsonio


def _movable(st):
    """The state without its constants: l(0), and the dither's phase counter and swing peak of
    ``friction_swing`` (held at their values at rest, 0: the linear loop is the one without the dither)."""
    st = st.replace(l0=None)
    return st.replace(dk=None, env=None) if hasattr(st, "dk") else st


def _rest(controller, m_c, target):
    """(q*, controller state at rest, flatten, unflatten) about ``target``."""
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree

    tgt = jnp.asarray(target, jnp.float64)
    q_star = jnp.concatenate([tgt, jnp.zeros(2)])
    k = controller.gains
    st = controller.init(q_star, tgt)
    if controller.estimator == "integral":
        I, l0 = (m_c - controller.mcp0) / k.km2, tgt[2]
    else:
        I, l0 = 0.0, tgt[2] - k.km1 * (m_c - controller.mcp0) / controller.g
    st = st.replace(qv=tgt, xi=k.phi * tgt, I=jnp.asarray(I, jnp.float64), l0=jnp.asarray(l0, jnp.float64))
    c_star, unravel = ravel_pytree(_movable(st))  # l0 is a constant of the run, not a state

    def unflat(c):
        full = unravel(c).replace(l0=st.l0)
        return full.replace(dk=st.dk, env=st.env) if hasattr(st, "dk") else full

    return tgt, q_star, st, c_star, unflat


def loop_matrix(controller, m_c, target=(math.pi / 4, 0.5, 0.5)):
    """(10 + n_c) × (10 + n_c) continuous closed loop about the rest point
    (plant state (q, q̇), then the controller state without l(0))."""
    import jax
    from jax.flatten_util import ravel_pytree

    tgt, q_star, _, c_star, unflat = _rest(controller, m_c, target)
    A, B = cranejax.linearise(cranejax.CraneParams(m_c=m_c), target)

    def loop(q, c):
        st = unflat(c)
        meas = cranejax.Measurement(q)
        r = controller.rates(st, meas, tgt)
        return controller.force(st, meas, tgt), ravel_pytree(_movable(r))[0]

    u_star, r_star = loop(q_star, c_star)
    assert np.allclose(u_star, [0.0, 0.0, -m_c * 9.8], atol=1e-9) and np.allclose(r_star, 0.0, atol=1e-9)
    (uq, uc), (rq, rc) = jax.jacfwd(loop, argnums=(0, 1))(q_star, c_star)
    n = c_star.shape[0]
    M = np.zeros((10 + n, 10 + n))
    M[:10, :5] = A[:, :5] + B @ np.asarray(uq)
    M[:10, 5:10] = A[:, 5:]
    M[:10, 10:] = B @ np.asarray(uc)
    M[10:, :5] = np.asarray(rq)
    M[10:, 10:] = np.asarray(rc)
    return M


def sampled_map(controller, m_c, period=0.005, target=(math.pi / 4, 0.5, 0.5)):
    """The one-period map of the sampled loop about the rest point, (10 + n_c)²."""
    import jax
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree
    from scipy.linalg import expm

    tgt, q_star, _, c_star, unflat = _rest(controller, m_c, target)
    A, B = cranejax.linearise(cranejax.CraneParams(m_c=m_c), target)
    E = expm(np.block([[A, B], [np.zeros((3, 13))]]) * period)
    Ad, Bd = jnp.asarray(E[:10, :10]), jnp.asarray(E[:10, 10:])
    z_star = jnp.concatenate([q_star, jnp.zeros(5)])
    u0 = jnp.array([0.0, 0.0, -m_c * 9.8])

    def step(z, c):
        st = unflat(c)
        meas = cranejax.Measurement(z[:5])
        u = controller.force(st, meas, tgt) - u0
        nxt = controller.advance(st, meas, tgt, period)
        return jnp.concatenate([Ad @ (z - z_star) + Bd @ u]), ravel_pytree(_movable(nxt))[0]

    (zz, zc), (cz, cc) = jax.jacfwd(step, argnums=(0, 1))(z_star, c_star)
    return np.block([[np.asarray(zz), np.asarray(zc)], [np.asarray(cz), np.asarray(cc)]])


def decay_rates(controller, masses, lengths, period=0.005, target=(math.pi / 4, 0.5)):
    """Rows {m_c, l, rate_continuous, rate_sampled, neutral_modes} (s⁻¹); modes with
    |λ| < 1e-9 (the paper's estimator's family of rest points) are left out and counted."""
    out = []
    for m in masses:
        for l in lengths:
            tgt = (target[0], target[1], l)
            ev = np.linalg.eigvals(loop_matrix(controller, m, tgt))
            neutral = np.abs(ev) < 1e-9
            mu = np.abs(np.linalg.eigvals(sampled_map(controller, m, period, tgt)))
            mu = mu[np.abs(mu - 1.0) > 1e-12] if neutral.any() else mu
            out.append({"m_c": m, "l": l, "rate_continuous": -float(np.max(ev[~neutral].real)),
                        "rate_sampled": -math.log(float(np.max(mu))) / period, "neutral_modes": int(neutral.sum())})
    return out


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    p = argparse.ArgumentParser(prog="python -m studies.integral_bound", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", action="append", required=True, metavar="[LABEL=]FILE")
    p.add_argument("--masses", nargs="+", type=float, default=[0.3, 0.5, 1.0, 2.0, 3.0, 4.0])
    p.add_argument("--lengths", nargs="+", type=float, default=[0.35, 0.5, 0.7])
    p.add_argument("--period", type=float, default=0.005)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    cache.start(p.prog, p.error)  # the persistent compilation cache, as every command line
    out = {"masses": a.masses, "lengths": a.lengths, "period_s": a.period, "controllers": {}}
    for item in a.controller:
        label, sep, path = item.partition("=")
        label, path = (label, path) if sep else (item, item)
        rows = decay_rates(cranejax.load_controller(path), a.masses, a.lengths, a.period)
        out["controllers"][label] = {"file": path, "rows": rows,
                                     "worst_continuous": min(r["rate_continuous"] for r in rows),
                                     "worst_sampled": min(r["rate_sampled"] for r in rows)}
        print(f"{label}: worst σ continuous {out['controllers'][label]['worst_continuous']:.3f} s⁻¹, "
              f"sampled {out['controllers'][label]['worst_sampled']:.3f} s⁻¹")
    jsonio.write(a.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
