"""Small-strain isotropic linear elasticity.

    ε = sym(F) − I,   P = σ = λ tr(ε) I + 2μ ε,   W = ½λ (tr ε)² + μ ε:ε

``λ``, ``μ`` in Pa. Not objective (a rigid rotation produces stress): for small
deformations only; the scheme uses the reference upwind normal for it and ``σ = sym P``.
Reads ``F`` only. Reference: method.md §2.
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit
from numba.extending import overload

from solver.materials.pointwise import PLANE_MODELS, first_piola, plane_piola, strain_energy
from solver.materials.registry import Model, register


class LinearElastic(NamedTuple):
    """Small-strain isotropic elasticity. ``lam``, ``mu`` in Pa, ``rho`` in kg m-3."""

    lam: float
    mu: float
    rho: float


@njit(inline="always", nogil=True, cache=True)
def _p_linear(lam, mu, F, out):
    tr = F[0, 0] + F[1, 1] + F[2, 2] - 3.0
    for i in range(3):
        for j in range(3):
            out[i, j] = mu * (F[i, j] + F[j, i])
        out[i, i] += lam * tr - 2.0 * mu


@njit(inline="always", nogil=True, cache=True)
def _p_linear_plane(lam, mu, F, out):
    # `_p_linear` for a plane-strain F (F_i3 = F_3i = 0, F_33 = 1), the same operations on
    # the entries that are not 0
    tr = F[0, 0] + F[1, 1] + 1.0 - 3.0
    d = lam * tr - 2.0 * mu
    s = mu * (F[0, 1] + F[1, 0])
    out[0, 0] = mu * (F[0, 0] + F[0, 0]) + d
    out[0, 1] = s
    out[0, 2] = 0.0
    out[1, 0] = s
    out[1, 1] = mu * (F[1, 1] + F[1, 1]) + d
    out[1, 2] = 0.0
    out[2, 0] = 0.0
    out[2, 1] = 0.0
    out[2, 2] = mu * (1.0 + 1.0) + d


@njit(inline="always", nogil=True, cache=True)
def _w_linear(lam, mu, F):
    tr = F[0, 0] + F[1, 1] + F[2, 2] - 3.0
    ee = 0.0
    for i in range(3):
        for j in range(3):
            e = 0.5 * (F[i, j] + F[j, i])
            if i == j:
                e -= 1.0
            ee += e * e
    return 0.5 * lam * tr * tr + mu * ee


@overload(first_piola, inline="always")
def _ov_first_piola(mat, F, H, J, out):
    if getattr(mat, "instance_class", None) is LinearElastic:
        return lambda mat, F, H, J, out: _p_linear(mat.lam, mat.mu, F, out)
    return None


@overload(plane_piola, inline="always")
def _ov_plane_piola(mat, F, H, J, out):
    if getattr(mat, "instance_class", None) is LinearElastic:
        return lambda mat, F, H, J, out: _p_linear_plane(mat.lam, mat.mu, F, out)
    return None


@overload(strain_energy, inline="always")
def _ov_strain_energy(mat, F, H, J):
    if getattr(mat, "instance_class", None) is LinearElastic:
        return lambda mat, F, H, J: _w_linear(mat.lam, mat.mu, F)
    return None


PLANE_MODELS.add(LinearElastic)
MODEL = register(Model(
    name="linear_elastic",
    record=LinearElastic,
    build=lambda lam, mu, kappa, rho, p: LinearElastic(lam, mu, rho),
    shear_modulus=lambda m: m.mu,
    bulk_modulus=lambda m: m.lam + 2.0 * m.mu / 3.0,
    small_strain=True,
    summary="P = sigma = lam tr(eps) I + 2 mu eps, eps = sym(F) - I (small strain)",
))
