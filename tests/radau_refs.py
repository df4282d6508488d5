"""The stiff Radau references of the friction tests, kept as data.

Two tests compare the simulator with scipy's Radau (rtol 1e-10, atol 1e-12) on the paper's stiff
friction: ``test_friction.py``'s closed-loop convergence (positions at the whole seconds of a 5 s
continuous closed loop, two cases) and ``test_simulate.py``'s open-loop plant (the state after 1 s
of a sinusoidal input).  Solving them takes most of a minute, so the results are committed in
``tests/data/radau_refs.npz`` and read by ``load``; ``test_radau_refs.py`` (slow) solves them
again and checks the file.  Regenerate it with::

    python tests/radau_refs.py
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "radau_refs.npz")
#: The closed-loop convergence cases: name -> (gains as a dict for ``Gains.from_dict``, cargo kg,
#: kick: None or (time s, Δq̇ (5,)), a knock on the cargo as ``cranejax.scenario(kick_time=, kick_dq=)``).
CLOSED_LOOP = {"damped-0.8kg": ({"phi": [30, 40, 30], "kv1": [300, 400, 300]}, 0.8, None),
               "paper-1kg": ({}, 1.0, None),
               "damped-0.8kg-kicked": ({"phi": [30, 40, 30], "kv1": [300, 400, 300]}, 0.8,
                                       (2.0, (0.0, 0.0, 0.0, 0.4, -0.4)))}
START = (0.0, 0.0, 0.3, 0.0, 0.0)
TARGET = (math.pi / 4, 0.5, 0.5)
SECONDS = np.arange(6.0)
#: The open-loop case: u(t) = bias + amp·sin(freq·t) per actuated axis, from q0 at rest, 1 s.
OPEN_LOOP = {"amp": np.array([40.0, 45.0, 45.0]), "freq": np.array([3.0, 2.0, 4.0]),
             "bias": np.array([0.0, 0.0, -9.8]), "q0": np.array([0.0, 0.2, 0.4, 0.05, -0.05])}


def closed_loop(case: str) -> np.ndarray:
    """Positions (6, 5) at t = 0..5 s of the continuous closed loop of ``case`` (Radau; a kick
    restarts the solve at its time with the jumped velocities)."""
    import cranejax as cj
    from benchmarks import friction_convergence

    gains, mass, kick = CLOSED_LOOP[case]
    ctrl = cj.AdaptiveController(gains=cj.Gains.from_dict(gains))
    plant = cj.CraneParams(m_c=mass, friction=cj.PAPER_FRICTION)
    return friction_convergence.radau(ctrl, plant, START, TARGET, SECONDS, kick=kick)


def open_loop() -> np.ndarray:
    """State (10,) = (q, q̇) after 1 s of the open-loop plant with the paper's friction (Radau)."""
    import jax
    import jax.numpy as jnp
    from scipy.integrate import solve_ivp

    import cranejax as cj

    pj = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), cj.CraneParams(friction=cj.PAPER_FRICTION))
    fr, c = cj.PAPER_FRICTION, OPEN_LOOP
    f_jit = jax.jit(lambda q, dq, u: cj.forward_dynamics(pj, q, dq, u))

    def rhs(t, z):
        va = z[5:8]
        f = np.asarray(fr.f1) * np.tanh(np.asarray(fr.f2) * va) + np.asarray(fr.f3) * np.abs(va) * va
        u = c["bias"] + c["amp"] * np.sin(c["freq"] * t)
        return np.concatenate([z[5:], np.asarray(f_jit(jnp.asarray(z[:5]), jnp.asarray(z[5:]), jnp.asarray(u - f)))])

    sol = solve_ivp(rhs, (0, 1.0), np.concatenate([c["q0"], np.zeros(5)]), method="Radau", rtol=1e-10, atol=1e-12)
    assert sol.success, sol.message
    return sol.y[:, -1]


def compute() -> dict:
    """Every reference, solved now (float64): name -> array."""
    import jax

    jax.config.update("jax_enable_x64", True)
    return {**{f"closed_loop/{case}": closed_loop(case) for case in CLOSED_LOOP}, "open_loop": open_loop()}


def load() -> dict:
    """The committed references: name -> array."""
    with np.load(PATH) as z:
        return {k: z[k] for k in z.files}


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    refs = compute()
    np.savez(PATH, **refs)
    print(f"wrote {PATH}: " + ", ".join(f"{k} {v.shape}" for k, v in refs.items()))
