"""Yeoh rubber: a cubic in the first isochoric invariant, with the carried Jacobian.

    W = C1 (Ī1 − 3) + C2 (Ī1 − 3)² + C3 (Ī1 − 3)³ + ½κ (J − 1)²,   Ī1 = J^(−2/3) F:F
    W' = ∂W/∂Ī1 = C1 + 2 C2 (Ī1 − 3) + 3 C3 (Ī1 − 3)²
    P = 2 W' J^(−2/3) F + Σ_J H,   Σ_J = ∂W/∂J = −⅔ W' J^(−5/3) F:F + κ (J − 1)

``J`` is the carried Jacobian and ``H = cof F`` is formed from ``F`` point-wise (as for
neo-Hookean, which is the case ``C2 = C3 = 0``). ``C1 = μ/2`` from ``E`` and ``ν``, so the
small-strain shear and bulk moduli (and the wave speeds) are those of ``E``, ``ν``:
``W'(3) = C1`` whatever ``C2``, ``C3``. Pa throughout. ``C2 < 0`` with ``C3 > 0`` gives the
S-shaped stress-stretch curve of filled rubbers (stiffening at large strain, softening at
moderate strain; Yeoh 1993 fits carbon-black-filled rubber with C1 = 0.298, C2 = −0.014,
C3 = 0.00086 MPa). Refused: ``W' <= 0`` anywhere on ``Ī1 >= 3`` (the material would lose
its shear stiffness: ``C3 >= 0`` and ``C2 > −sqrt(3 C1 C3)``). ``C2, C3 >= 0`` keeps ``W``
polyconvex (a convex non-decreasing function of the polyconvex ``Ī1``).

References: O. H. Yeoh, Some forms of the strain energy function for rubber, Rubber Chem.
Technol. 66 (1993) 754-771; Bonet, Gil et al. (2015) for the carried ``J``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit
from numba.extending import overload

from solver.materials.pointwise import first_piola, strain_energy, volumetric_stress
from solver.materials.registry import Model, Refused, register
from solver.params import Param
from solver.tensor import cofactor3, ddot


class Yeoh(NamedTuple):
    """Yeoh rubber (reads the carried ``J``): ``c1 = μ/2``, ``c2``, ``c3``, ``kappa`` (Pa)."""

    c1: float
    c2: float
    c3: float
    kappa: float
    rho: float


@njit(inline="always", nogil=True, cache=True)
def _dW_dI1(c1, c2, c3, x):
    # W'(Ī1) with x = Ī1 − 3 (Horner)
    return c1 + x * (2.0 * c2 + 3.0 * c3 * x)


@njit(inline="always", nogil=True, cache=True)
def _p_yeoh(c1, c2, c3, kappa, F, J, out):
    FF = ddot(F, F)
    Jm23 = J ** (-2.0 / 3.0)
    dW = _dW_dI1(c1, c2, c3, Jm23 * FF - 3.0)
    m = 2.0 * dW * Jm23
    c = kappa * (J - 1.0) - (2.0 / 3.0) * dW * J ** (-5.0 / 3.0) * FF
    cofactor3(F, out)
    for i in range(3):
        for j in range(3):
            out[i, j] = c * out[i, j] + m * F[i, j]


@njit(inline="always", nogil=True, cache=True)
def _w_yeoh(c1, c2, c3, kappa, F, J):
    x = J ** (-2.0 / 3.0) * ddot(F, F) - 3.0
    return x * (c1 + x * (c2 + c3 * x)) + 0.5 * kappa * (J - 1.0) ** 2


@njit(inline="always", nogil=True, cache=True)
def _sJ_yeoh(c1, c2, c3, kappa, F, J):
    FF = ddot(F, F)
    dW = _dW_dI1(c1, c2, c3, J ** (-2.0 / 3.0) * FF - 3.0)
    return kappa * (J - 1.0) - (2.0 / 3.0) * dW * J ** (-5.0 / 3.0) * FF


def _mine(mat):
    return getattr(mat, "instance_class", None) is Yeoh


@overload(first_piola, inline="always")
def _ov_first_piola(mat, F, H, J, out):
    if _mine(mat):
        return lambda mat, F, H, J, out: _p_yeoh(mat.c1, mat.c2, mat.c3, mat.kappa, F, J, out)
    return None


@overload(strain_energy, inline="always")
def _ov_strain_energy(mat, F, H, J):
    if _mine(mat):
        return lambda mat, F, H, J: _w_yeoh(mat.c1, mat.c2, mat.c3, mat.kappa, F, J)
    return None


@overload(volumetric_stress, inline="always")
def _ov_volumetric_stress(mat, F, H, J):
    if _mine(mat):
        return lambda mat, F, H, J: _sJ_yeoh(mat.c1, mat.c2, mat.c3, mat.kappa, F, J)
    return None


def _build(lam, mu, kappa, rho, p):
    c1 = 0.5 * mu
    c2 = p["yeoh_c2"]
    c3 = p["yeoh_c3"]
    # W'(x) = c1 + 2 c2 x + 3 c3 x² > 0 for all x >= 0: c3 >= 0 (range) and, for c2 < 0,
    # a minimum above zero: c2² < 3 c1 c3
    if c2 < 0.0 and not c2 * c2 < 3.0 * c1 * c3:
        raise Refused("yeoh_c2", c2, f"value > -sqrt(3 C1 yeoh_c3) = {-math.sqrt(3.0 * c1 * c3):.6g} "
                      "(Pa; C1 = mu/2): the shear stiffness dW/dI1 must stay positive")
    return Yeoh(c1, c2, c3, kappa, rho)


MODEL = register(Model(
    name="yeoh",
    record=Yeoh,
    build=_build,
    shear_modulus=lambda m: 2.0 * m.c1,
    bulk_modulus=lambda m: m.kappa,
    params=(
        Param("yeoh_c2", 0.0, "float", "Pa",
              "Yeoh: coefficient C2 of (I1bar - 3)^2 (C1 = mu/2 from E, nu; filled rubber, "
              "Yeoh 1993: C2/C1 = -0.047); 0 with C3 = 0: neo-Hookean",
              lo=-1e12, hi=1e12),
        Param("yeoh_c3", 0.0, "float", "Pa",
              "Yeoh: coefficient C3 of (I1bar - 3)^3, stiffening at large strain (Yeoh 1993: "
              "C3/C1 = 0.0029)", lo=0.0, hi=1e12),
    ),
    carries_J=True,
    summary="W = C1 (I1bar-3) + C2 (I1bar-3)^2 + C3 (I1bar-3)^3 + kappa/2 (J-1)^2, C1 = mu/2",
))
