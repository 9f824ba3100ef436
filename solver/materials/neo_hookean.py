"""Nearly incompressible polyconvex neo-Hookean solid with the carried Jacobian.

    W = ½μ (J^(−2/3) F:F − 3) + ½κ (J − 1)²
    P = μ J^(−2/3) F + [κ (J − 1) − (μ/3) J^(−5/3) F:F] H,   Σ_J = κ (J − 1) − (μ/3) J^(−5/3) F:F

``μ``, ``κ`` in Pa; ``J`` is the carried Jacobian, ``H = cof F`` is formed from ``F``
point-wise (not carried). Reference: Bonet, Gil et al. (2015); method.md §2.
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit
from numba.extending import overload

from solver.materials.pointwise import (
    PLANE_MODELS,
    first_piola,
    plane_piola,
    strain_energy,
    volumetric_stress,
)
from solver.materials.registry import Model, register
from solver.tensor import cofactor3, ddot


class NeoHookean(NamedTuple):
    """Nearly incompressible polyconvex neo-Hookean (reads the carried ``J``)."""

    mu: float
    kappa: float
    rho: float


@njit(inline="always", nogil=True, cache=True)
def _p_neo_hookean(mu, kappa, F, J, out):
    FF = ddot(F, F)
    c = kappa * (J - 1.0) - (mu / 3.0) * J ** (-5.0 / 3.0) * FF
    m = mu * J ** (-2.0 / 3.0)
    cofactor3(F, out)
    for i in range(3):
        for j in range(3):
            out[i, j] = c * out[i, j] + m * F[i, j]


@njit(inline="always", nogil=True, cache=True)
def _p_neo_hookean_plane(mu, kappa, F, J, out):
    # `_p_neo_hookean` for a plane-strain F (F_i3 = F_3i = 0, F_33 = 1): F:F in `ddot`'s
    # order without its zero terms, cof F = [[F11, −F10, 0], [−F01, F00, 0], [0, 0, det]]
    FF = F[0, 0] * F[0, 0] + F[0, 1] * F[0, 1] + F[1, 0] * F[1, 0] + F[1, 1] * F[1, 1] + 1.0
    c = kappa * (J - 1.0) - (mu / 3.0) * J ** (-5.0 / 3.0) * FF
    m = mu * J ** (-2.0 / 3.0)
    out[0, 0] = c * F[1, 1] + m * F[0, 0]
    out[0, 1] = c * (0.0 - F[1, 0]) + m * F[0, 1]
    out[0, 2] = 0.0
    out[1, 0] = c * (0.0 - F[0, 1]) + m * F[1, 0]
    out[1, 1] = c * F[0, 0] + m * F[1, 1]
    out[1, 2] = 0.0
    out[2, 0] = 0.0
    out[2, 1] = 0.0
    out[2, 2] = c * (F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]) + m


@njit(inline="always", nogil=True, cache=True)
def _w_neo_hookean(mu, kappa, F, J):
    return 0.5 * mu * (J ** (-2.0 / 3.0) * ddot(F, F) - 3.0) + 0.5 * kappa * (J - 1.0) ** 2


@njit(inline="always", nogil=True, cache=True)
def _sJ_neo_hookean(mu, kappa, F, J):
    return kappa * (J - 1.0) - (mu / 3.0) * J ** (-5.0 / 3.0) * ddot(F, F)


def _mine(mat):
    return getattr(mat, "instance_class", None) is NeoHookean


@overload(first_piola, inline="always")
def _ov_first_piola(mat, F, H, J, out):
    if _mine(mat):
        return lambda mat, F, H, J, out: _p_neo_hookean(mat.mu, mat.kappa, F, J, out)
    return None


@overload(plane_piola, inline="always")
def _ov_plane_piola(mat, F, H, J, out):
    if _mine(mat):
        return lambda mat, F, H, J, out: _p_neo_hookean_plane(mat.mu, mat.kappa, F, J, out)
    return None


@overload(strain_energy, inline="always")
def _ov_strain_energy(mat, F, H, J):
    if _mine(mat):
        return lambda mat, F, H, J: _w_neo_hookean(mat.mu, mat.kappa, F, J)
    return None


@overload(volumetric_stress, inline="always")
def _ov_volumetric_stress(mat, F, H, J):
    if _mine(mat):
        return lambda mat, F, H, J: _sJ_neo_hookean(mat.mu, mat.kappa, F, J)
    return None


PLANE_MODELS.add(NeoHookean)
MODEL = register(Model(
    name="neo_hookean",
    record=NeoHookean,
    build=lambda lam, mu, kappa, rho, p: NeoHookean(mu, kappa, rho),
    shear_modulus=lambda m: m.mu,
    bulk_modulus=lambda m: m.kappa,
    carries_J=True,
    summary="W = mu/2 (J^(-2/3) F:F - 3) + kappa/2 (J - 1)^2",
))
