"""The point-wise functions every material provides, dispatched on the record type.

Each model file registers its own ``@overload`` of `first_piola` and `strain_energy`
(returning an implementation for its record type only, ``None`` for every other, so numba
picks the one that fits), and of `volumetric_stress` if it carries ``J``, and of
`stress_with_state` / `energy_with_state` if it has internal variables. What follows from
the registry's build-time facts (`Model.small_strain`, `Model.carries_H`, `Model.plastic`)
is implemented once here: `cauchy_stress`, the flag `carries_H`, and the elastic defaults
of `stress_with_state` / `energy_with_state`. All of them are compile-time: a kernel
specialised on a record type contains only that model's code.

``H`` and ``J`` are the *carried* cofactor and Jacobian of the mixed formulation (Bonet,
Gil et al. 2015); a model that does not carry them receives ``cof F``, ``det F`` (or a
one-row dummy in the kernels, when it does not read them at all).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.extending import overload

from solver.materials import registry


def first_piola(mat, F, H, J, out):
    """First Piola–Kirchhoff stress ``P = ∂W/∂F`` (through ``F``, ``H``, ``J``:
    ``P = Σ_F + Σ_H ⨯ F + Σ_J H``) of ``mat`` at ``(F, H, J)`` into ``out`` (3x3, Pa).

    Registered per model (numba ``@overload``); from Python: `first_piola_py`.
    """
    raise NotImplementedError


def strain_energy(mat, F, H, J):
    """Stored energy per unit reference volume ``W(F, H, J)`` (J m-3), per model."""
    raise NotImplementedError


def volumetric_stress(mat, F, H, J):
    """``Σ_J = ∂W/∂J`` at ``(F, H, J)`` (Pa): the pressure-like conjugate of the carried
    ``J`` that the J dissipation of Lee et al. (2019) diffuses. Registered by the models
    that carry ``J``."""
    raise NotImplementedError


def stress_with_state(mat, F, H, J, Cp_inv, eps_p, out):
    """``P`` including internal variables (plasticity: the return map with frozen state);
    `first_piola` for models without internal variables."""
    raise NotImplementedError


def energy_with_state(mat, F, H, J, Cp_inv, eps_p):
    """Stored energy including internal variables (plasticity: the elastic part);
    `strain_energy` for models without internal variables."""
    raise NotImplementedError


def cauchy_stress(mat, F, P, J, out):
    """Cauchy stress from the first Piola stress ``P`` at ``F`` into ``out`` (3x3, Pa).

    ``σ = sym(J⁻¹ P Fᵀ)`` for finite-strain models (symmetric up to round-off; the
    symmetrisation removes that), ``σ = sym P`` for small-strain models
    (`Model.small_strain`), where ``P`` is already the small-strain stress. ``J`` is the
    caller's Jacobian: the carried one (observers) or ``det F`` (fracture). In plane strain
    ``σ33`` is in general non-zero and is kept. The one definition used by the observers
    (`solver.observers.cauchy_stress`, `von_mises_and_pressure`, the live colour fields) and
    the fracture criterion.
    """
    raise NotImplementedError


def plane_piola(mat, F, H, J, out):
    """``P(F, H, J)`` (Pa) for a plane-strain ``F`` (``F_13 = F_23 = F_31 = F_32 = 0``,
    ``F_33 = 1``) from its in-plane 2x2 block: the terms that are products with those zeros
    dropped, the same operations otherwise in the same order, so the same numbers as
    `first_piola` (up to the sign of zero entries). Registered by the models of
    `PLANE_MODELS` (the elastic ones the 2-D presets use); `solver.rhs.particle_pass` calls it
    in 2-D scenes (whose ``F`` stays plane strain), chosen by type (`solver.rhs.particle_stress`),
    so no other model or 3-D kernel types it."""
    raise NotImplementedError


#: record types with a `plane_piola` (each model file adds its own)
PLANE_MODELS = set()


def carries_H(mat):
    """Compile-time: whether the scene evolves ``H`` for ``mat`` (`Model.carries_H`)."""
    return registry.model_of(mat).carries_H


@overload(carries_H, inline="always")
def _ov_carries_H(mat):
    m = registry.model_of_type(mat)
    if m is None:
        return None
    if m.carries_H:
        return lambda mat: True
    return lambda mat: False


@njit(inline="always", nogil=True, cache=True)
def _sym_piola(P, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = 0.5 * (P[i, j] + P[j, i])


@njit(inline="always", nogil=True, cache=True)
def _sym_push_forward(F, P, J, out):
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += P[i, k] * F[j, k]
            out[i, j] = acc / J
    for i in range(3):
        for j in range(i + 1, 3):
            m = 0.5 * (out[i, j] + out[j, i])
            out[i, j] = m
            out[j, i] = m


@overload(cauchy_stress, inline="always")
def _ov_cauchy_stress(mat, F, P, J, out):
    m = registry.model_of_type(mat)
    if m is None:
        return None
    if m.small_strain:
        return lambda mat, F, P, J, out: _sym_piola(P, out)
    return lambda mat, F, P, J, out: _sym_push_forward(F, P, J, out)


@overload(stress_with_state, inline="always")
def _ov_stress_with_state_elastic(mat, F, H, J, Cp_inv, eps_p, out):
    m = registry.model_of_type(mat)
    if m is None or m.plastic:
        return None  # plastic models register their own

    def impl(mat, F, H, J, Cp_inv, eps_p, out):
        first_piola(mat, F, H, J, out)

    return impl


@overload(energy_with_state, inline="always")
def _ov_energy_with_state_elastic(mat, F, H, J, Cp_inv, eps_p):
    m = registry.model_of_type(mat)
    if m is None or m.plastic:
        return None
    return lambda mat, F, H, J, Cp_inv, eps_p: strain_energy(mat, F, H, J)


# ----------------------------------------------------------------------------- Python entries


@njit(nogil=True, cache=True)
def _first_piola_one(mat, F, H, J, out):
    first_piola(mat, F, H, J, out)


@njit(nogil=True, cache=True)
def _strain_energy_one(mat, F, H, J):
    return strain_energy(mat, F, H, J)


@njit(nogil=True, cache=True)
def _volumetric_stress_one(mat, F, H, J):
    return volumetric_stress(mat, F, H, J)


def _cof(F):
    return np.linalg.det(F) * np.linalg.inv(F).T


def _args(F, H, J):
    F = np.ascontiguousarray(F, dtype=np.float64)
    H = np.ascontiguousarray(_cof(F) if H is None else H, dtype=np.float64)
    J = float(np.linalg.det(F)) if J is None else float(J)
    return F, H, J


def first_piola_py(mat, F, H=None, J=None):
    """Python entry point: ``P(F, H, J)`` for one 3x3 ``F`` (``H``, ``J`` default to ``cof F``, ``det F``)."""
    F, H, J = _args(F, H, J)
    out = np.empty((3, 3))
    _first_piola_one(mat, F, H, J, out)
    return out


def strain_energy_py(mat, F, H=None, J=None):
    """Python entry point: ``W(F, H, J)`` for one 3x3 ``F``."""
    return _strain_energy_one(mat, *_args(F, H, J))


def volumetric_stress_py(mat, F, H=None, J=None):
    """Python entry point: ``Σ_J = ∂W/∂J`` for one 3x3 ``F`` (models that carry ``J``)."""
    return _volumetric_stress_one(mat, *_args(F, H, J))
