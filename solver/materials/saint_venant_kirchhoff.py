"""Saint Venant–Kirchhoff solid: linear elasticity in the Green–Lagrange strain.

    E = ½(FᵀF − I),   S = λ tr(E) I + 2μ E,   P = F S,   W = ½λ (tr E)² + μ E:E

``λ``, ``μ`` in Pa. Objective but not polyconvex: it loses stability in strong
compression. Reads ``F`` only. Reference: Holzapfel (2000) §6.5; method.md §2.
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit
from numba.extending import overload

from solver.materials.pointwise import PLANE_MODELS, first_piola, plane_piola, strain_energy
from solver.materials.registry import Model, register


class SaintVenantKirchhoff(NamedTuple):
    """Saint Venant–Kirchhoff (reads ``F`` only; loses stability in compression)."""

    lam: float
    mu: float
    rho: float


@njit(inline="always", nogil=True, cache=True)
def _p_svk(lam, mu, F, out):
    # E = ½(FᵀF − I); S = λ tr(E) I + 2μE; P = F S
    C00 = F[0, 0] ** 2 + F[1, 0] ** 2 + F[2, 0] ** 2
    C11 = F[0, 1] ** 2 + F[1, 1] ** 2 + F[2, 1] ** 2
    C22 = F[0, 2] ** 2 + F[1, 2] ** 2 + F[2, 2] ** 2
    C01 = F[0, 0] * F[0, 1] + F[1, 0] * F[1, 1] + F[2, 0] * F[2, 1]
    C02 = F[0, 0] * F[0, 2] + F[1, 0] * F[1, 2] + F[2, 0] * F[2, 2]
    C12 = F[0, 1] * F[0, 2] + F[1, 1] * F[1, 2] + F[2, 1] * F[2, 2]
    trE = 0.5 * (C00 + C11 + C22 - 3.0)
    S00 = lam * trE + mu * (C00 - 1.0)
    S11 = lam * trE + mu * (C11 - 1.0)
    S22 = lam * trE + mu * (C22 - 1.0)
    S01 = mu * C01
    S02 = mu * C02
    S12 = mu * C12
    for i in range(3):
        out[i, 0] = F[i, 0] * S00 + F[i, 1] * S01 + F[i, 2] * S02
        out[i, 1] = F[i, 0] * S01 + F[i, 1] * S11 + F[i, 2] * S12
        out[i, 2] = F[i, 0] * S02 + F[i, 1] * S12 + F[i, 2] * S22


@njit(inline="always", nogil=True, cache=True)
def _p_svk_plane(lam, mu, F, out):
    # `_p_svk` for a plane-strain F (F_i3 = F_3i = 0, F_33 = 1): C_22 = 1, C_02 = C_12 = 0, so
    # S_02 = S_12 = 0, and P is block-diagonal with P_22 = S_22; the zero terms dropped
    # (x + 0 = x), the rest in `_p_svk`'s order: the same numbers (zeros' signs aside)
    C00 = F[0, 0] ** 2 + F[1, 0] ** 2
    C11 = F[0, 1] ** 2 + F[1, 1] ** 2
    C01 = F[0, 0] * F[0, 1] + F[1, 0] * F[1, 1]
    trE = 0.5 * (C00 + C11 + 1.0 - 3.0)
    S00 = lam * trE + mu * (C00 - 1.0)
    S11 = lam * trE + mu * (C11 - 1.0)
    S01 = mu * C01
    out[0, 0] = F[0, 0] * S00 + F[0, 1] * S01
    out[0, 1] = F[0, 0] * S01 + F[0, 1] * S11
    out[0, 2] = 0.0
    out[1, 0] = F[1, 0] * S00 + F[1, 1] * S01
    out[1, 1] = F[1, 0] * S01 + F[1, 1] * S11
    out[1, 2] = 0.0
    out[2, 0] = 0.0
    out[2, 1] = 0.0
    out[2, 2] = lam * trE + mu * (1.0 - 1.0)


@njit(inline="always", nogil=True, cache=True)
def _w_svk(lam, mu, F):
    EE = 0.0
    trE = 0.0
    for I in range(3):
        for Jc in range(3):
            c = F[0, I] * F[0, Jc] + F[1, I] * F[1, Jc] + F[2, I] * F[2, Jc]
            e = 0.5 * (c - (1.0 if I == Jc else 0.0))
            EE += e * e
            if I == Jc:
                trE += e
    return 0.5 * lam * trE * trE + mu * EE


@overload(first_piola, inline="always")
def _ov_first_piola(mat, F, H, J, out):
    if getattr(mat, "instance_class", None) is SaintVenantKirchhoff:
        return lambda mat, F, H, J, out: _p_svk(mat.lam, mat.mu, F, out)
    return None


@overload(plane_piola, inline="always")
def _ov_plane_piola(mat, F, H, J, out):
    if getattr(mat, "instance_class", None) is SaintVenantKirchhoff:
        return lambda mat, F, H, J, out: _p_svk_plane(mat.lam, mat.mu, F, out)
    return None


@overload(strain_energy, inline="always")
def _ov_strain_energy(mat, F, H, J):
    if getattr(mat, "instance_class", None) is SaintVenantKirchhoff:
        return lambda mat, F, H, J: _w_svk(mat.lam, mat.mu, F)
    return None


PLANE_MODELS.add(SaintVenantKirchhoff)
MODEL = register(Model(
    name="saint_venant_kirchhoff",
    record=SaintVenantKirchhoff,
    build=lambda lam, mu, kappa, rho, p: SaintVenantKirchhoff(lam, mu, rho),
    shear_modulus=lambda m: m.mu,
    bulk_modulus=lambda m: m.lam + 2.0 * m.mu / 3.0,
    summary="S = lam tr(E) I + 2 mu E, P = F S (not polyconvex)",
))
