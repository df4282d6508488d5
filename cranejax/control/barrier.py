"""The cable-length barrier of eq. (15) and its potential (eq. 17's term)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def _xp(*xs):
    """numpy when every argument is a plain number or numpy array, else jax.numpy.  ``cranejax.rest_point``
    evaluates the barrier at Python floats ~60 times (bisection): op by op in JAX, each call dispatched its
    operations and compiled them on first use, 0.23 s of CPU in a warm ``cranejax simulate --experiment 1``."""
    return np if all(isinstance(x, (int, float, np.ndarray, np.generic)) for x in xs) else jnp


def barrier_potential(kl, l, l_d, l_min, l_max):
    """P(l) = k_l e_l² / (arctan(l − l_m)·arctan(l_M − l)), the barrier term of V (eq. 17)."""
    xp = _xp(kl, l, l_d, l_min, l_max)
    e = l - l_d
    return kl * e * e / (xp.arctan(l - l_min) * xp.arctan(l_max - l))


def barrier_force(kl, l, l_d, l_min, l_max):
    """y(l) = ∂P/∂l of eq. (15), N, written out as the paper prints it.

    y = −k_l [atan(l_M − l)/(1 + (l − l_m)²) − atan(l − l_m)/(1 + (l_M − l)²)]
          / (atan²(l − l_m) atan²(l_M − l)) · e_l²  +  2 k_l e_l / (atan(l − l_m) atan(l_M − l)).
    """
    xp = _xp(kl, l, l_d, l_min, l_max)
    e = l - l_d
    a, b = xp.arctan(l - l_min), xp.arctan(l_max - l)
    num = b / (1.0 + (l - l_min) ** 2) - a / (1.0 + (l_max - l) ** 2)
    return -kl * num / (a * a * b * b) * e * e + 2.0 * kl * e / (a * b)
