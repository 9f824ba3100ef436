"""Hencky (logarithmic) elasticity with von Mises plasticity and linear isotropic hardening.

    W = μ Σ_i (ε_i − ⅓ ln J)² + ½κ (ln J)²,   ε_i = ln λ_i^e,   f = τ_eq − (σ_y0 + H ε̄_p)

The return map, the record `HenckyVonMises` and the end-of-step commit live in
`solver.materials.plasticity` (Simo 1992; de Souza Neto, Perić & Owen 2008, §14); this file
registers them. Internal variables ``C_p^-1``, ``ε̄_p``: frozen in the Runge–Kutta stages
(`stress_with_state`), committed once per step. `first_piola` / `strain_energy` are the
elastic Hencky law (the return map from ``C_p^-1 = I`` with no yield). Reads ``F`` only.
The yield stress and hardening modulus are opt-in parameters: a preset that allows this
model gives them defaults for its metal.
"""

from __future__ import annotations

import numpy as np
from numba.extending import overload

from solver.materials.plasticity import (
    HenckyVonMises,
    hencky_elastic_P,
    hencky_elastic_W,
    hencky_return,
)
from solver.materials.pointwise import (
    energy_with_state,
    first_piola,
    strain_energy,
    stress_with_state,
)
from solver.materials.registry import Model, register
from solver.params import Param


def _mine(mat):
    return getattr(mat, "instance_class", None) is HenckyVonMises


@overload(first_piola, inline="always")
def _ov_first_piola(mat, F, H, J, out):
    if _mine(mat):
        return lambda mat, F, H, J, out: hencky_elastic_P(mat, F, out)
    return None


@overload(strain_energy, inline="always")
def _ov_strain_energy(mat, F, H, J):
    if _mine(mat):
        return lambda mat, F, H, J: hencky_elastic_W(mat, F)
    return None


@overload(stress_with_state, inline="always")
def _ov_stress_with_state(mat, F, H, J, Cp_inv, eps_p, out):
    if not _mine(mat):
        return None

    def impl(mat, F, H, J, Cp_inv, eps_p, out):
        Cn = np.empty((3, 3))
        hencky_return(mat, F, Cp_inv, eps_p, out, Cn)

    return impl


@overload(energy_with_state, inline="always")
def _ov_energy_with_state(mat, F, H, J, Cp_inv, eps_p):
    if not _mine(mat):
        return None

    def impl(mat, F, H, J, Cp_inv, eps_p):
        Cn = np.empty((3, 3))
        P = np.empty((3, 3))
        return hencky_return(mat, F, Cp_inv, eps_p, P, Cn)[2]

    return impl


MODEL = register(Model(
    name="hencky_von_mises",
    record=HenckyVonMises,
    build=lambda lam, mu, kappa, rho, p: HenckyVonMises(lam, mu, kappa, rho, p["yield_stress"],
                                                         p["hardening_modulus"]),
    shear_modulus=lambda m: m.mu,
    bulk_modulus=lambda m: m.kappa,
    opt_in=(
        Param("yield_stress", 1e300, "float", "Pa",
              "initial yield stress sigma_y0 (hencky_von_mises)", lo=0.0, lo_open=True),
        Param("hardening_modulus", 0.0, "float", "Pa",
              "linear isotropic hardening modulus H (hencky_von_mises)", lo=0.0),
    ),
    plastic=True,
    summary="Hencky elasticity, von Mises yield, linear isotropic hardening",
))
