"""The classical fourth-order Runge–Kutta step on pytrees (no physics): the
controllers' continuous-time filter states and the frictionless plant both use
it, so it lives on the ground floor."""

from __future__ import annotations

import jax


def axpy(a, x, y):
    """y + a·x on pytrees."""
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def rk4(f, y, h):
    """One classical RK4 step of dy/dt = f(y) (autonomous) on a pytree ``y``."""
    k1 = f(y)
    k2 = f(axpy(h / 2, k1, y))
    k3 = f(axpy(h / 2, k2, y))
    k4 = f(axpy(h, k3, y))
    return jax.tree.map(lambda yi, a, b, c, d: yi + (h / 6) * (a + 2 * b + 2 * c + d), y, k1, k2, k3, k4)
