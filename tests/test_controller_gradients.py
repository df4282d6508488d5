"""Gradients with respect to the swing-aware laws' own parameters (lam of the
enhanced-coupling law; k_swing and the 136 schedule weights of the scheduled
law) through a short closed-loop ``simulate`` in float64, against central
differences: ≤ 1e-5 relative (the issue's target).

The loss is smooth: the mean of θ1² + θ2² over a 1.5 s rollout (5 ms sampled
control, recorded every 10 ms) of a light and a heavy cargo that start
swinging; neither run fails.  h = 1e-4 in each parameter: the central
difference's truncation error is then O(h²) ≈ 1e-8 relative, its rounding
error ≈ 1e-16·|J|/h, far below both.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax as cj
from tuning.config import SANE_GAINS

GAINS = cj.Gains.from_dict(SANE_GAINS)
W0 = np.random.default_rng(5).normal(size=(17, 8)) * 0.03
H = 1e-4
RTOL = 1e-5


@pytest.fixture(scope="module")
def batch():
    return cj.stack_scenarios([cj.scenario(m_c=m, start=(0.0, 0.0, 0.3, 0.15, -0.2), target=(0.6, 0.5, 0.5))
                               for m in (0.7, 2.5)])


def _problem(batch, make):
    """(J, dJ): the loss of the controller ``make(leaf)`` and its gradient, both from one jitted
    ``jax.value_and_grad`` program (one compilation, not a forward program beside the gradient's)."""

    def J(leaf):
        tr = cj.simulate(make(leaf), batch, duration=1.5, record_every=0.01, dtype=jnp.float64)
        return jnp.mean(tr.q[..., 3] ** 2 + tr.q[..., 4] ** 2) + 1e3 * jnp.sum(tr.failed)

    value_and_grad = jax.jit(jax.value_and_grad(J))
    return (lambda leaf: value_and_grad(leaf)[0]), (lambda leaf: value_and_grad(leaf)[1])


@pytest.fixture(scope="module")
def enhanced(batch):
    return _problem(batch, lambda lam: cj.EnhancedCouplingController(gains=GAINS, lam=lam, estimator="integral",
                                                                     filter_init="plant"))


@pytest.fixture(scope="module")
def scheduled(batch):
    """The loss as a function of (k_swing (2,), schedule (17, 8)) in one vector of 138."""

    def make(v):
        return cj.ScheduledController(gains=GAINS, k_swing=v[:2], schedule=v[2:].reshape(17, 8),
                                      estimator="integral", filter_init="plant")

    return _problem(batch, make)


def _check(J, dJ, x0, directions):
    """Central differences of J at x0 along each direction against dJ·direction."""
    x0 = jnp.asarray(x0, jnp.float64)
    assert float(J(x0)) < 1.0  # no failure penalty: both runs finished
    g = np.asarray(dJ(x0))
    assert np.isfinite(g).all()
    errs = []
    for d in directions:
        d = jnp.asarray(d, jnp.float64)
        fd = (float(J(x0 + H * d)) - float(J(x0 - H * d))) / (2 * H)
        ad = float(g @ np.asarray(d))
        assert abs(ad) > 1e-8, (d, ad)  # the parameter does act on the swing
        errs.append(abs(fd - ad) / abs(ad))
    print("relative errors:", ", ".join(f"{e:.1e}" for e in errs))
    assert max(errs) < RTOL, errs


@pytest.mark.slow  # 45-94 s under -n 2 on the loaded 2-core machine (2026-12-21): out of the quick subset
def test_lam_gradient_matches_central_differences(enhanced):
    _check(*enhanced, [-0.3, -0.1], np.eye(2))


@pytest.mark.slow
def test_schedule_and_k_swing_gradient_matches_central_differences(scheduled):
    """Both swing gains, single weights of the kp, kv1, φ, m_v and swing rows
    across the basis, and two random directions through all 138 parameters."""
    x0 = np.concatenate([[1.5, 0.8], W0.ravel()])
    rows = {"kp[0]": 0, "kv1[1]": 4, "phi[2]": 11, "mv[0]": 12, "k_swing[0]": 15, "k_swing[1]": 16}
    picks = [(r, c) for r, c in zip(rows.values(), (0, 1, 2, 3, 4, 7))]
    eye = np.eye(138)
    dirs = [eye[0], eye[1]] + [eye[2 + 8 * r + c] for r, c in picks]
    rng = np.random.default_rng(0)
    dirs += [rng.normal(size=138) / np.sqrt(138) for _ in range(2)]
    _check(*scheduled, x0, dirs)
