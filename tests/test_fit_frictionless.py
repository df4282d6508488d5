"""``cranejax fit`` on a frictionless plant: forward-mode Jacobians through the RK4 step.

The frictionless plant step carries a hand-written adjoint (a ``jax.custom_vjp``),
which forward mode cannot differentiate; the fit's Jacobians are forward mode, so
a fit of a plant file without ``[friction]`` stopped with a JAX traceback
("can't apply forward-mode autodiff (jvp) to a custom_vjp function") before
``plant_steps_rows(..., adjoint=False)``.  Mutations that fail: the fit's call back
to the default ``adjoint=True`` (the fit test, with that traceback); ``adjoint=False``
routed through the custom_vjp step (both).
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "configs", "fit_example")


def test_forward_mode_through_the_frictionless_step_matches_its_adjoint():
    """jacfwd of ``adjoint=False`` against jacrev through the hand-written adjoint
    (two differentiation routes, float64) over one plant step, each one jitted
    program; and forward mode goes through a 5-step period (the ``lax.scan``
    of ``plant_steps_rows``, which must hand ``adjoint=False`` to every step),
    traced only: a custom_vjp step there stops the trace with JAX's "can't
    apply forward-mode autodiff (jvp) to a custom_vjp function".  (The
    5-step Jacobians compared in full compiled for 18-21 s; one step and the
    trace, 12-14 s.)  Mutations that fail: the scan's body calling
    ``plant_step_rows`` without ``adjoint`` (the trace), any change of the
    step's arithmetic or of its adjoint (the comparison)."""
    import jax
    import jax.numpy as jnp

    import cranejax as cj
    from cranejax.internal import plant_steps_rows

    with jax.enable_x64(True):
        p = cj.CraneParams()
        x0 = jnp.asarray([0.2, 0.4, 0.5, 0.08, -0.05, 0.1, 0.2, -0.1, 0.3, -0.2, 5.0, -60.0, -8.0], jnp.float64)

        def period(x, adjoint, n):
            q, dq = plant_steps_rows(p.replace(m_t=jnp.asarray(9.0)), tuple(x[:5]), tuple(x[5:10]), tuple(x[10:]),
                                     1e-3, n, adjoint=adjoint)
            return jnp.stack(q + dq)

        jax.make_jaxpr(jax.jacfwd(lambda x: period(x, False, 5)))(x0)
        fwd = jax.jit(jax.jacfwd(lambda x: period(x, False, 1)))(x0)
        rev = jax.jit(jax.jacrev(lambda x: period(x, True, 1)))(x0)
        np.testing.assert_allclose(np.asarray(fwd), np.asarray(rev), rtol=1e-12, atol=1e-14)


@pytest.mark.slow  # a whole fit: 77 s under -n 2 at load 3-8 (2026-12-24), out of the quick subset like test_fit.py's
def test_fit_of_a_frictionless_plant_recovers_the_trolley_mass(tmp_path):
    from cranejax.cli import main
    from cranejax.fit import synth
    from cranejax.plant.description import load_plant

    base = load_plant(os.path.join(EXAMPLE, "base_plant.toml"))
    base = dataclasses.replace(base, params=base.params.replace(friction=None), name="frictionless")
    plant_file = tmp_path / "plant.toml"
    plant_file.write_text(base.dumps())
    true_m_t = 9.0
    for k, (name, m_c) in enumerate((("run_0", 0.7), ("validate_0", 1.1))):
        targets = [(0.4 * (-1) ** k, 0.55, 0.45)]
        log = synth.make_log(base.params.replace(m_t=true_m_t, m_c=m_c), targets, 2.0,
                             resolution=base.sensor_resolution, noise_std=base.sensor_noise_std, seed=7 + k,
                             control_period=base.control_period, dt=base.dt)
        synth.write_log(str(tmp_path / f"{name}.csv"), log)
    (tmp_path / "fit.toml").write_text(f"""plant = "{plant_file}"
[logs]
fit = ["{tmp_path / 'run_0.csv'}"]
validate = ["{tmp_path / 'validate_0.csv'}"]
[windows]
length = 0.5
[params]
m_c = {{start = "hoist", per_log = true, lo = 0.05, hi = 20.0}}
m_t = {{lo = 1.0, hi = 20.0}}
[solver]
max_steps = 40
""")
    assert main(["fit", "--config", str(tmp_path / "fit.toml"), "--out", str(tmp_path / "out")]) == 0
    fit = json.loads((tmp_path / "out" / "fit.json").read_text())
    values = {p["name"]: p["value"] for p in fit["parameters"]}
    assert abs(values["m_t"] - true_m_t) < 0.03 * true_m_t, values
    assert abs(values["m_c[0]"] - 0.7) < 0.03 * 0.7, values
