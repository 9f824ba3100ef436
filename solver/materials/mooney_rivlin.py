"""Polyconvex Mooney–Rivlin solid with the carried cofactor and Jacobian.

    W = α J^(−2/3) F:F + β J^(−2) (H:H)^(3/2) − 3α − 3√3 β + ½κ (J − 1)²
    P = Σ_F + Σ_H ⨯ F + Σ_J H,   Σ_F = 2α J^(−2/3) F,   Σ_H = 3β J^(−2) |H| H,
    Σ_J = −⅔ α J^(−5/3) F:F − 2β J^(−3) (H:H)^(3/2) + κ (J − 1)

Small-strain shear modulus ``μ = 2α + 3√3 β``; the share ``f`` of it carried by the ``H``
term is the parameter ``mooney_beta_fraction``: ``α = (1 − f) μ/2``, ``β = f μ/(3√3)``.
Pa throughout. Reference: Bonet, Gil & Ortigosa (2015); method.md §2.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from solver.materials.pointwise import first_piola, strain_energy, volumetric_stress
from solver.materials.registry import Model, register
from solver.params import Param
from solver.tensor import cross_tensor, ddot


class MooneyRivlin(NamedTuple):
    """Polyconvex Mooney–Rivlin (reads the carried ``H`` and ``J``); ``μ = 2α + 3√3 β``."""

    alpha: float
    beta: float
    kappa: float
    rho: float


@njit(inline="always", nogil=True, cache=True)
def _p_mooney_rivlin(alpha, beta, kappa, F, H, J, out):
    FF = ddot(F, F)
    HH = ddot(H, H)
    nh = np.sqrt(HH)
    sF = 2.0 * alpha * J ** (-2.0 / 3.0)
    sH = 3.0 * beta * J ** (-2.0) * nh
    sJ = (-2.0 / 3.0) * alpha * J ** (-5.0 / 3.0) * FF - 2.0 * beta * J ** (-3.0) * HH * nh
    sJ += kappa * (J - 1.0)
    cross_tensor(H, F, out)  # Σ_H ⨯ F = sH (H ⨯ F)
    for i in range(3):
        for j in range(3):
            out[i, j] = sH * out[i, j] + sF * F[i, j] + sJ * H[i, j]


@njit(inline="always", nogil=True, cache=True)
def _w_mooney_rivlin(alpha, beta, kappa, F, H, J):
    HH = ddot(H, H)
    return (
        alpha * J ** (-2.0 / 3.0) * ddot(F, F)
        + beta * J ** (-2.0) * HH * np.sqrt(HH)
        - 3.0 * alpha
        - 3.0 * np.sqrt(3.0) * beta
        + 0.5 * kappa * (J - 1.0) ** 2
    )


@njit(inline="always", nogil=True, cache=True)
def _sJ_mooney_rivlin(alpha, beta, kappa, F, H, J):
    HH = ddot(H, H)
    sJ = (-2.0 / 3.0) * alpha * J ** (-5.0 / 3.0) * ddot(F, F) - 2.0 * beta * J ** (-3.0) * HH * np.sqrt(HH)
    return sJ + kappa * (J - 1.0)


def _mine(mat):
    return getattr(mat, "instance_class", None) is MooneyRivlin


@overload(first_piola, inline="always")
def _ov_first_piola(mat, F, H, J, out):
    if _mine(mat):
        return lambda mat, F, H, J, out: _p_mooney_rivlin(mat.alpha, mat.beta, mat.kappa, F, H, J, out)
    return None


@overload(strain_energy, inline="always")
def _ov_strain_energy(mat, F, H, J):
    if _mine(mat):
        return lambda mat, F, H, J: _w_mooney_rivlin(mat.alpha, mat.beta, mat.kappa, F, H, J)
    return None


@overload(volumetric_stress, inline="always")
def _ov_volumetric_stress(mat, F, H, J):
    if _mine(mat):
        return lambda mat, F, H, J: _sJ_mooney_rivlin(mat.alpha, mat.beta, mat.kappa, F, H, J)
    return None


def _build(lam, mu, kappa, rho, p):
    f = p["mooney_beta_fraction"]
    alpha = (1.0 - f) * mu / 2.0
    beta = f * mu / (3.0 * math.sqrt(3.0))
    return MooneyRivlin(alpha, beta, kappa, rho)


MODEL = register(Model(
    name="mooney_rivlin",
    record=MooneyRivlin,
    build=_build,
    shear_modulus=lambda m: 2.0 * m.alpha + 3.0 * math.sqrt(3.0) * m.beta,
    bulk_modulus=lambda m: m.kappa,
    params=(Param("mooney_beta_fraction", 0.3, "float", "",
                  "Mooney-Rivlin: share of the shear modulus carried by the H term", lo=0.0, hi=1.0),),
    carries_H=True,
    carries_J=True,
    summary="W = alpha J^(-2/3) F:F + beta J^(-2) (H:H)^(3/2) - 3 alpha - 3 sqrt(3) beta + kappa/2 (J - 1)^2",
))
