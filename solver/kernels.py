"""Smoothing kernels.

Wendland C2 (Wendland 1995; Dehnen & Aly 2012) with support radius ``2h``:

    W(r, h) = α_d (1 − q/2)^4 (2q + 1),   q = r/h ≤ 2,
    α_2 = 7 / (4π h²),   α_3 = 21 / (16π h³),
    dW/dr = −5 α_d q (1 − q/2)^3 / h.

``h/Δx`` is a scene parameter (default 1.3, decided by the convergence tests in
``tests/test_convergence.py``: the observed orders are the same for 1.3 and 1.6, the error
constant grows with ``h``).
"""

import math

from numba import njit

SUPPORT = 2.0  # support radius in units of h


@njit(inline="always", nogil=True, cache=True)
def wendland_c2_alpha(h, dim):
    """Normalisation ``α_d`` of Wendland C2 in ``dim`` = 2 or 3 dimensions."""
    if dim == 2:
        return 7.0 / (4.0 * math.pi * h * h)
    return 21.0 / (16.0 * math.pi * h * h * h)


@njit(inline="always", nogil=True, cache=True)
def wendland_c2(r, h, dim):
    """Kernel value ``W(r, h)`` (m^-dim)."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return wendland_c2_alpha(h, dim) * t * t * t * t * (2.0 * q + 1.0)


@njit(inline="always", nogil=True, cache=True)
def wendland_c2_dr(r, h, dim):
    """Radial derivative ``dW/dr`` (m^-(dim+1)); zero at ``r = 0`` and beyond ``2h``."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return -5.0 * wendland_c2_alpha(h, dim) * q * t * t * t / h
