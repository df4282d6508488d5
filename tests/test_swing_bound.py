"""The linear evidence for the swing-aware laws (studies.linear_bound, studies.swing_bound).

The per-axis loops (``closed_loop``: the slew–θ2 or trolley–θ1 pair of the
plant linearisation closed by the axis law with its swing term) must be the
real controllers' loops: their eigenvalues must appear in the spectrum of the
17-state loop that ``full_loop_matrix`` builds by differentiating the
controller classes themselves (``jax.jacfwd`` of ``force`` and ``rates``)."""

import math

import numpy as np
import pytest

import cranejax
from studies import linear_bound, swing_bound
from tuning.config import SANE_GAINS

SLEW = (120.0, 60.0, 20.0, 15.0, 2.0)  # kp, kv1, kv2, phi, mv of the slew axis
TROLLEY = (110.0, 75.0, 4.0, 15.0, 2.0)
CASES = [("proposed", {}, (0.0, 0.0)), ("swing_feedback", {"k_swing": (10.0, 20.0)}, (10.0, 20.0)),
         ("enhanced_coupling", {"lam": (-0.3, -0.1)}, (-0.3, -0.1))]


def _controller(law, opts, estimator):
    g = {n: [SLEW[i], TROLLEY[i], SANE_GAINS[n][2]] for i, n in enumerate(swing_bound.GAIN_NAMES)}
    g.update(km1=1.12, km2=20.0 if estimator == "integral" else 0.15, kl=0.01)
    return cranejax.build_controller(law, gains=g, estimator=estimator, filter_init="plant",
                                     mcp0=1.75 if estimator == "integral" else 0.0, **opts)


@pytest.mark.parametrize("law,opts,terms", CASES)
@pytest.mark.parametrize("estimator", ["paper", "integral"])
@pytest.mark.parametrize("m_c,l", [(0.5, 0.45), (3.0, 0.55)])
def test_axis_loops_are_the_controllers_loops(law, opts, terms, estimator, m_c, l):
    full = np.linalg.eigvals(swing_bound.full_loop_matrix(_controller(law, opts, estimator), m_c, (math.pi / 4, 0.5, l)))
    name = linear_bound.TERMS[law]
    for (axis, g5), term in zip((("slew/theta2", SLEW), ("trolley/theta1", TROLLEY)), terms):
        K, b = linear_bound.subsystem(m_c, l, axis=axis)
        kw = {name: term} if name else {}
        for ev in np.linalg.eigvals(linear_bound.closed_loop(K, b, *g5, **kw)):
            assert np.min(np.abs(full - ev)) <= 1e-7 * max(1.0, abs(ev)), (axis, ev)
    # the paper's estimator has exactly one neutral mode (its family of rest points), the integral one none
    assert np.sum(np.abs(full) < 1e-9) == (1 if estimator == "paper" else 0)


@pytest.mark.parametrize("kw", [{}, {"k_swing": 20.0}, {"lam": -0.3}])
def test_sampled_rate_tends_to_the_continuous_rate(kw):
    K, b = linear_bound.subsystem(1.0, 0.5)
    cont = linear_bound.decay_rate(SLEW, [(K, b)], **kw)
    assert swing_bound.sampled_rate(K, b, SLEW, 1e-5, **kw) == pytest.approx(cont, rel=1e-3, abs=1e-4)
    # for gains this moderate a 5 ms hold moves the slowest pole only a little (either way)
    assert swing_bound.sampled_rate(K, b, SLEW, 0.005, **kw) == pytest.approx(cont, rel=0.15)


def test_swing_feedback_sign():
    """τs += k·θ2 with k > 0 damps the light cargo's tangential swing, k < 0 undamps it (fixed gains)."""
    K, b = linear_bound.subsystem(0.5, 0.5)
    rates = [linear_bound.decay_rate(SLEW, [(K, b)], k_swing=k) for k in (-2.0, 0.0, 2.0)]
    assert rates[0] < rates[1] < rates[2]
