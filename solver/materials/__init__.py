"""Hyperelastic materials as small parameter records with point-wise functions.

Each material is a ``NamedTuple`` record (so numba specialises every kernel on its type)
plus point-wise functions dispatched on the record type with ``@overload``:

``first_piola(mat, F, H, J, out)``
    first Piola–Kirchhoff stress ``P = Σ_F + Σ_H ⨯ F + Σ_J H`` (Pa), 3x3 written to ``out``;
``strain_energy(mat, F, H, J)``
    stored energy per unit reference volume ``W`` (J m-3).

``H`` and ``J`` are the *carried* cofactor and Jacobian of the mixed formulation
(Bonet, Gil et al. 2015). A material declares which it reads (``NEEDS_H``, ``NEEDS_J``); the
scene then evolves only those, and where a model needs the cofactor but does not carry it
(neo-Hookean) it is formed from ``F`` point-wise. Kernels receive a one-row dummy for arrays
a material does not read, so no per-pair work is spent on them.

Constitutive models (``../shared/reference/method.md`` §2):

* `LinearElastic`: ``P = σ = λ tr(ε) I + 2μ ε``, ``ε = sym(F) − I`` (small strain);
* `NeoHookean`: ``W = ½μ(J^(−2/3) F:F − 3) + ½κ(J−1)²``;
* `MooneyRivlin`: ``W = α J^(−2/3) F:F + β J^(−2)(H:H)^(3/2) − 3α − 3√3β + ½κ(J−1)²``;
* `SaintVenantKirchhoff`: ``S = λ tr(E) I + 2μE``, ``P = F S`` (not polyconvex);
* `HenckyVonMises` (`solver.materials.plasticity`): Hencky elasticity with von Mises
  plasticity and linear hardening; its internal variables ``C_p^-1``, ``ε̄_p`` are passed
  to `stress_with_state` / `energy_with_state` (one-row dummies for elastic models).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.extending import overload

from solver.materials.plasticity import (
    HenckyVonMises,
    hencky_elastic_P,
    hencky_elastic_W,
    hencky_return,
)
from solver.tensor import cofactor3, cross_tensor, ddot

MODELS = ("linear_elastic", "neo_hookean", "mooney_rivlin", "saint_venant_kirchhoff",
          "hencky_von_mises")


class LinearElastic(NamedTuple):
    """Small-strain isotropic elasticity. ``lam``, ``mu`` in Pa, ``rho`` in kg m-3."""

    lam: float
    mu: float
    rho: float


class NeoHookean(NamedTuple):
    """Nearly incompressible polyconvex neo-Hookean (reads the carried ``J``)."""

    mu: float
    kappa: float
    rho: float


class MooneyRivlin(NamedTuple):
    """Polyconvex Mooney–Rivlin (reads the carried ``H`` and ``J``); ``μ = 2α + 3√3 β``."""

    alpha: float
    beta: float
    kappa: float
    rho: float


class SaintVenantKirchhoff(NamedTuple):
    """Saint Venant–Kirchhoff (reads ``F`` only; loses stability in compression)."""

    lam: float
    mu: float
    rho: float


NEEDS_H = {LinearElastic: False, NeoHookean: False, MooneyRivlin: True, SaintVenantKirchhoff: False,
           HenckyVonMises: False}
NEEDS_J = {LinearElastic: False, NeoHookean: True, MooneyRivlin: True, SaintVenantKirchhoff: False,
           HenckyVonMises: False}
MODEL_NAME = {
    LinearElastic: "linear_elastic",
    NeoHookean: "neo_hookean",
    MooneyRivlin: "mooney_rivlin",
    SaintVenantKirchhoff: "saint_venant_kirchhoff",
    HenckyVonMises: "hencky_von_mises",
}


def is_plastic(mat) -> bool:
    """Whether the material has internal variables (``C_p^-1``, ``ε̄_p``)."""
    return isinstance(mat, HenckyVonMises)


def needs_H(mat) -> bool:
    """Whether the scene must evolve the cofactor ``H`` for this material."""
    return NEEDS_H[type(mat)]


def needs_J(mat) -> bool:
    """Whether the scene must evolve the Jacobian ``J`` for this material."""
    return NEEDS_J[type(mat)]


def lame(E: float, nu: float) -> tuple[float, float]:
    """Lamé constants ``(λ, μ)`` from Young's modulus and Poisson's ratio."""
    mu = E / (2.0 * (1.0 + nu))
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return lam, mu


class MaterialError(ValueError):
    """Invalid material parameter; the message names parameter, value and allowed range."""


def _check(name, value, ok, allowed):
    if not (isinstance(value, (int, float)) and math.isfinite(value) and ok(value)):
        raise MaterialError(f"parameter '{name}': value {value!r} is not allowed; allowed: {allowed}")


def make_material(
    model: str,
    density: float,
    youngs_modulus: float,
    poisson_ratio: float,
    mooney_beta_fraction: float = 0.3,
    prefix: str = "material",
    yield_stress: float = 1e300,
    hardening_modulus: float = 0.0,
):
    """Build a material record from engineering constants, validating them.

    Parameters
    ----------
    model : {'linear_elastic', 'neo_hookean', 'mooney_rivlin', 'saint_venant_kirchhoff'}
    density : float
        ``ρ0 > 0`` (kg m-3).
    youngs_modulus : float
        ``E > 0`` (Pa).
    poisson_ratio : float
        ``−1 < ν < 0.5``.
    mooney_beta_fraction : float
        Mooney–Rivlin only: share ``f ∈ [0, 1]`` of the shear modulus carried by the ``H``
        term, ``α = (1 − f) μ / 2``, ``β = f μ / (3√3)``.
    yield_stress, hardening_modulus : float
        Hencky–von Mises only: initial yield stress ``σ_y0 > 0`` and linear isotropic
        hardening modulus ``H >= 0`` (Pa).
    prefix : str
        Parameter-name prefix used in error messages (``bar.material`` in multi-body scenes).
    """
    if model not in MODELS:
        raise MaterialError(
            f"parameter '{prefix}.model': value {model!r} is not allowed; allowed: {', '.join(MODELS)}"
        )
    _check(f"{prefix}.density", density, lambda x: x > 0, "value > 0 (kg m-3)")
    _check(f"{prefix}.youngs_modulus", youngs_modulus, lambda x: x > 0, "value > 0 (Pa)")
    _check(f"{prefix}.poisson_ratio", poisson_ratio, lambda x: -1.0 < x < 0.5, "-1 < value < 0.5")
    lam, mu = lame(youngs_modulus, poisson_ratio)
    kappa = lam + 2.0 * mu / 3.0
    if model == "linear_elastic":
        return LinearElastic(lam, mu, float(density))
    if model == "neo_hookean":
        return NeoHookean(mu, kappa, float(density))
    if model == "saint_venant_kirchhoff":
        return SaintVenantKirchhoff(lam, mu, float(density))
    if model == "hencky_von_mises":
        _check(f"{prefix}.yield_stress", yield_stress, lambda x: x > 0, "value > 0 (Pa)")
        _check(f"{prefix}.hardening_modulus", hardening_modulus, lambda x: x >= 0, "value >= 0 (Pa)")
        return HenckyVonMises(lam, mu, kappa, float(density), float(yield_stress), float(hardening_modulus))
    _check(f"{prefix}.mooney_beta_fraction", mooney_beta_fraction, lambda x: 0 <= x <= 1, "0 <= value <= 1")
    alpha = (1.0 - mooney_beta_fraction) * mu / 2.0
    beta = mooney_beta_fraction * mu / (3.0 * math.sqrt(3.0))
    return MooneyRivlin(alpha, beta, kappa, float(density))


def shear_modulus(mat) -> float:
    """Small-strain shear modulus ``μ`` (Pa)."""
    if isinstance(mat, MooneyRivlin):
        return 2.0 * mat.alpha + 3.0 * math.sqrt(3.0) * mat.beta
    return mat.mu


def bulk_modulus(mat) -> float:
    """Small-strain bulk modulus ``κ`` (Pa)."""
    if isinstance(mat, (LinearElastic, SaintVenantKirchhoff)):
        return mat.lam + 2.0 * mat.mu / 3.0
    return mat.kappa


def wave_speeds(mat) -> tuple[float, float]:
    """Referential pressure and shear wave speeds ``(c_p, c_s)`` (m s-1) at ``F = I``."""
    mu = shear_modulus(mat)
    kappa = bulk_modulus(mat)
    return math.sqrt((kappa + 4.0 * mu / 3.0) / mat.rho), math.sqrt(mu / mat.rho)


# --------------------------------------------------------------------------------------
# point-wise constitutive functions (numba)
# --------------------------------------------------------------------------------------


@njit(inline="always", nogil=True, cache=True)
def _p_linear(lam, mu, F, out):
    tr = F[0, 0] + F[1, 1] + F[2, 2] - 3.0
    for i in range(3):
        for j in range(3):
            out[i, j] = mu * (F[i, j] + F[j, i])
        out[i, i] += lam * tr - 2.0 * mu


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
def _w_neo_hookean(mu, kappa, F, J):
    return 0.5 * mu * (J ** (-2.0 / 3.0) * ddot(F, F) - 3.0) + 0.5 * kappa * (J - 1.0) ** 2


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


def first_piola(mat, F, H, J, out):
    """First Piola–Kirchhoff stress of ``mat`` at ``(F, H, J)`` into ``out`` (3x3, Pa).

    Dispatched on the record type at compile time (numba ``@overload``); callable from
    Python through `first_piola_py`.
    """
    raise NotImplementedError


def strain_energy(mat, F, H, J):
    """Stored energy per unit reference volume ``W(F, H, J)`` (J m-3)."""
    raise NotImplementedError


def _cls(t):
    return getattr(t, "instance_class", None)


@overload(first_piola, inline="always")
def _ov_first_piola(mat, F, H, J, out):
    cls = _cls(mat)
    if cls is LinearElastic:

        def impl(mat, F, H, J, out):
            _p_linear(mat.lam, mat.mu, F, out)

        return impl
    if cls is NeoHookean:

        def impl(mat, F, H, J, out):
            _p_neo_hookean(mat.mu, mat.kappa, F, J, out)

        return impl
    if cls is MooneyRivlin:

        def impl(mat, F, H, J, out):
            _p_mooney_rivlin(mat.alpha, mat.beta, mat.kappa, F, H, J, out)

        return impl
    if cls is SaintVenantKirchhoff:

        def impl(mat, F, H, J, out):
            _p_svk(mat.lam, mat.mu, F, out)

        return impl
    if cls is HenckyVonMises:

        def impl(mat, F, H, J, out):
            hencky_elastic_P(mat, F, out)

        return impl
    return None


@overload(strain_energy, inline="always")
def _ov_strain_energy(mat, F, H, J):
    cls = _cls(mat)
    if cls is LinearElastic:
        return lambda mat, F, H, J: _w_linear(mat.lam, mat.mu, F)
    if cls is NeoHookean:
        return lambda mat, F, H, J: _w_neo_hookean(mat.mu, mat.kappa, F, J)
    if cls is MooneyRivlin:
        return lambda mat, F, H, J: _w_mooney_rivlin(mat.alpha, mat.beta, mat.kappa, F, H, J)
    if cls is SaintVenantKirchhoff:
        return lambda mat, F, H, J: _w_svk(mat.lam, mat.mu, F)
    if cls is HenckyVonMises:
        return lambda mat, F, H, J: hencky_elastic_W(mat, F)
    return None


def stress_with_state(mat, F, H, J, Cp_inv, eps_p, out):
    """``P`` including internal variables (plasticity: return map with frozen state)."""
    raise NotImplementedError


def energy_with_state(mat, F, H, J, Cp_inv, eps_p):
    """Stored energy including internal variables (plasticity: elastic part)."""
    raise NotImplementedError


@overload(stress_with_state, inline="always")
def _ov_stress_with_state(mat, F, H, J, Cp_inv, eps_p, out):
    if _cls(mat) is HenckyVonMises:

        def impl(mat, F, H, J, Cp_inv, eps_p, out):
            Cn = np.empty((3, 3))
            hencky_return(mat, F, Cp_inv, eps_p, out, Cn)

        return impl

    def impl(mat, F, H, J, Cp_inv, eps_p, out):
        first_piola(mat, F, H, J, out)

    return impl


@overload(energy_with_state, inline="always")
def _ov_energy_with_state(mat, F, H, J, Cp_inv, eps_p):
    if _cls(mat) is HenckyVonMises:

        def impl(mat, F, H, J, Cp_inv, eps_p):
            Cn = np.empty((3, 3))
            P = np.empty((3, 3))
            return hencky_return(mat, F, Cp_inv, eps_p, P, Cn)[2]

        return impl
    return lambda mat, F, H, J, Cp_inv, eps_p: strain_energy(mat, F, H, J)


@njit(nogil=True, cache=True)
def _first_piola_one(mat, F, H, J, out):
    first_piola(mat, F, H, J, out)


@njit(nogil=True, cache=True)
def _strain_energy_one(mat, F, H, J):
    return strain_energy(mat, F, H, J)


def first_piola_py(mat, F, H=None, J=None):
    """Python entry point: ``P(F, H, J)`` for one 3x3 ``F`` (``H``, ``J`` default to ``cof F``, ``det F``)."""
    F = np.ascontiguousarray(F, dtype=np.float64)
    H = np.ascontiguousarray(_cof(F) if H is None else H, dtype=np.float64)
    J = float(np.linalg.det(F)) if J is None else float(J)
    out = np.empty((3, 3))
    _first_piola_one(mat, F, H, J, out)
    return out


def strain_energy_py(mat, F, H=None, J=None):
    """Python entry point: ``W(F, H, J)`` for one 3x3 ``F``."""
    F = np.ascontiguousarray(F, dtype=np.float64)
    H = np.ascontiguousarray(_cof(F) if H is None else H, dtype=np.float64)
    J = float(np.linalg.det(F)) if J is None else float(J)
    return _strain_energy_one(mat, F, H, J)


def _cof(F):
    return np.linalg.det(F) * np.linalg.inv(F).T
