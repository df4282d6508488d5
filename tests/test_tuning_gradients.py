"""Gradient of the tuning objective through cranejax.simulate, checked in
float64 against central finite differences for every one of the 18 gains
(short horizon, 5 ms sampled control, every cost term switched on).

float64 needs jax_enable_x64 (process-global; the suite's conftest turns it on
already); every simulation here passes dtype=float64 explicitly.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import cranejax  # noqa: E402
from tuning.constraints import FIELDS, entry_names  # noqa: E402
from tuning.costs import TERMS, CostSettings, Objective  # noqa: E402
from tuning.scenarios import ScenarioDistribution  # noqa: E402

SANE = cranejax.Gains.from_dict(dict(kp=[35, 86, 400], kv1=[200, 300, 1000], kv2=[5, 5, 5], phi=[25, 40, 30],
                                     mv=[0.1, 0.1, 0.1], km1=1.12, km2=0.15, kl=0.01))
WEIGHTS = {n: 1.0 for n in TERMS}
WEIGHTS.update(swing_ise=10.0, swing_residual=100.0, position_ise=1.0, final_error=10.0, effort=1e-4,
               effort_peak=1e-2, saturation=1e-3, mass_error=1.0, cable_margin=1e3)


def flat(g):
    return np.concatenate([np.ravel(np.asarray(getattr(g, f), dtype=float)) for f in FIELDS])


def unflat(v):
    d, k = {}, 0
    for f in FIELDS:
        if f in ("km1", "km2", "kl"):
            d[f] = float(v[k])
            k += 1
        else:
            d[f] = [float(x) for x in v[k:k + 3]]
            k += 3
    return cranejax.Gains.from_dict(d)


@pytest.fixture(scope="module")
def problem():
    batch = ScenarioDistribution(m_c={"uniform": [0.7, 2.5]}, start_theta1_deg={"uniform": [-10.0, 10.0]},
                                 start_theta2_deg={"uniform": [-10.0, 10.0]}).sample(2, 3)
    obj = Objective(weights=WEIGHTS, settings=CostSettings(settle_time=0.5, u_limit=(20.0, 20.0, 30.0)),
                    duration=1.0, record_every=0.01, dtype="float64", failure_penalty=0.0)
    ctrl = cranejax.AdaptiveController(gains=SANE)
    J = lambda g: obj.evaluate(ctrl.replace(gains=g), batch)[0]
    return jax.jit(J), jax.jit(jax.grad(J))


@pytest.mark.slow
def test_gradient_matches_central_differences_for_every_gain(problem):
    J, dJ = problem
    v0 = flat(SANE)
    grad = flat(dJ(SANE))
    assert np.all(np.isfinite(grad))
    j0 = float(J(SANE))
    assert np.isfinite(j0)
    errors = {}
    for i, name in enumerate(entry_names()):
        # step 1e-3 of the gain, larger where the gradient is tiny, so that J moves by at least
        # 1e-8·|J| (round-off ~1e-16·|J|/h would swamp it: km2's gradient is ~1e-6·|J|/km2 and at
        # 1e-3·km2 its difference was off by 1.3e-5, at 0.1·km2 by 4e-8); at most 0.1 of the gain
        h = min(max(1e-3 * v0[i], 1e-8 * abs(j0) / abs(grad[i])), 0.1 * v0[i])

        def f(step):
            v = v0.copy()
            v[i] += step
            return float(J(unflat(v)))

        # 4th-order central difference: truncation ~h^4, round-off ~1e-16·|J|/h
        fd = (8 * (f(h) - f(-h)) - (f(2 * h) - f(-2 * h))) / (12 * h)
        errors[name] = abs(fd - grad[i]) / max(abs(fd), abs(grad[i]))
        assert abs(grad[i]) > 0, f"{name}: zero gradient"
    worst = max(errors, key=errors.get)
    print("relative errors:", {k: f"{v:.1e}" for k, v in errors.items()})
    assert errors[worst] <= 1e-5, f"{worst}: relative error {errors[worst]:.2e} (all: {errors})"
