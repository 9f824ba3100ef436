"""Observers: named plain functions of a `Simulation`, shared by tests, export and the UI.

Global series (2-D values are per unit thickness):

* `kinetic_energy` ``K = Σ_a Ω_a |p_a|² / (2ρ0)``
* `strain_energy` ``Π = Σ_a Ω_a W_a``
* `ballistic_energy` ``B = K + Π`` (must not grow beyond `external_work` for the upwind
  scheme: the stability certificate of method.md §4)
* `external_work`, `plastic_work`, `linear_momentum` ``Σ Ω p``, `angular_momentum` ``Σ Ω x × p`` (about
  the origin), `min_J`, `time_step`

Per particle: `cauchy_stress` (N,3,3), `pressure`, `von_mises` (both at once, fused:
`von_mises_and_pressure`), `jacobian`, `plastic_strain`,
`involution_error` ``|F − F̂|`` with ``F̂`` the discrete gradient of the current positions.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from solver import materials as M
from solver.rhs import ghost_vectors


def kinetic_energy(sim) -> float:
    """``Σ_a Ω_a |p_a|² / (2 ρ0)`` (J)."""
    return float(0.5 * np.einsum("a,ai,ai->", sim.volume, sim.p, sim.p) / sim.material.rho)


def strain_energy(sim) -> float:
    """``Σ_a Ω_a W(F_a, H_a, J_a)`` (J)."""
    return float(np.dot(sim.volume, sim.strain_energy_density()))


def ballistic_energy(sim) -> float:
    """Kinetic plus strain energy (J)."""
    return kinetic_energy(sim) + strain_energy(sim)


def external_work(sim) -> float:
    """Work done on the body by tractions, body forces and prescribed velocities (J)."""
    return float(sim.external_work)


def plastic_work(sim) -> float:
    """Plastic work (dissipation plus stored hardening energy) so far (J); 0 if elastic."""
    return float(getattr(sim, "plastic_work", 0.0))


def plastic_strain(sim) -> np.ndarray:
    """Equivalent plastic strain per particle (N,)."""
    return sim.eps_p.copy() if sim.plastic else np.zeros(sim.n)


def linear_momentum(sim) -> np.ndarray:
    """``Σ_a Ω_a p_a`` (kg m s-1), shape (3,)."""
    return np.einsum("a,ai->i", sim.volume, sim.p)


def angular_momentum(sim) -> np.ndarray:
    """``Σ_a Ω_a x_a × p_a`` about the origin (kg m2 s-1), shape (3,)."""
    return np.einsum("a,ai->i", sim.volume, np.cross(sim.x, sim.p))


def jacobian(sim) -> np.ndarray:
    """The Jacobian carried by the scheme, ``J`` (or ``det F`` when not evolved)."""
    return np.asarray(sim.J, float).copy()


def min_J(sim) -> float:
    """Smallest Jacobian over the particles."""
    return float(np.min(sim.J))


def time_step(sim) -> float:
    """The last time step (s)."""
    return float(sim.dt)


def cauchy_stress(sim) -> np.ndarray:
    """Cauchy stress ``σ = J⁻¹ P Fᵀ`` (Pa), (N,3,3); ``σ = sym P`` for linear elasticity.

    In plane strain ``σ33`` is in general non-zero and is kept.
    """
    P = sim.first_piola()
    if isinstance(sim.material, M.LinearElastic):
        return 0.5 * (P + P.transpose(0, 2, 1))
    J = np.asarray(sim.J, float)
    s = np.einsum("aik,ajk->aij", P, sim.F) / J[:, None, None]
    return 0.5 * (s + s.transpose(0, 2, 1))


def pressure(sim, sigma=None) -> np.ndarray:
    """``p = −tr σ / 3`` (Pa), (N,)."""
    s = cauchy_stress(sim) if sigma is None else sigma
    return -np.trace(s, axis1=1, axis2=2) / 3.0


def von_mises(sim, sigma=None) -> np.ndarray:
    """``sqrt(3/2 s:s)`` with ``s`` the deviator of ``σ`` (Pa), (N,)."""
    s = cauchy_stress(sim) if sigma is None else sigma
    dev = s - (np.trace(s, axis1=1, axis2=2) / 3.0)[:, None, None] * np.eye(3)
    return np.sqrt(1.5 * np.einsum("aij,aij->a", dev, dev))


@njit(parallel=True, nogil=True, cache=True)
def _vm_p(P, F, J, small_strain, vm, p):
    n = P.shape[0]
    for a in prange(n):
        s = np.empty((3, 3))
        if small_strain:
            for i in range(3):
                for j in range(3):
                    s[i, j] = P[a, i, j]
        else:
            inv = 1.0 / J[a]
            for i in range(3):
                for j in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += P[a, i, k] * F[a, j, k]
                    s[i, j] = acc * inv
        s01 = 0.5 * (s[0, 1] + s[1, 0])
        s02 = 0.5 * (s[0, 2] + s[2, 0])
        s12 = 0.5 * (s[1, 2] + s[2, 1])
        tr = (s[0, 0] + s[1, 1] + s[2, 2]) / 3.0
        d0 = s[0, 0] - tr
        d1 = s[1, 1] - tr
        d2 = s[2, 2] - tr
        vm[a] = np.sqrt(1.5 * (d0 * d0 + d1 * d1 + d2 * d2
                               + 2.0 * (s01 * s01 + s02 * s02 + s12 * s12)))
        p[a] = -tr


def von_mises_and_pressure(sim):
    """``(von_mises, pressure)`` per particle (Pa) in one fused pass over ``P`` and ``F``.

    The same definitions as `cauchy_stress`, `von_mises` and `pressure` (``σ = sym(J⁻¹ P
    Fᵀ)``, ``σ = sym P`` for linear elasticity) without the (N,3,3) temporaries: at 100k
    particles about 7 ms instead of 30 ms, which a live view pays at every frame.
    """
    Pk = np.ascontiguousarray(sim.first_piola())
    small = isinstance(sim.material, M.LinearElastic)
    F = np.ascontiguousarray(sim.F)
    J = np.ascontiguousarray(np.asarray(sim.J, float))
    vm = np.empty(sim.n)
    p = np.empty(sim.n)
    _vm_p(Pk, F, J, small, vm, p)
    return vm, p


def discrete_deformation_gradient(sim) -> np.ndarray:
    """``F̂_a = Ω_a⁻¹ Σ_b (x_b − x_a) ⊗ X_ab`` from the current positions (N,3,3)."""
    ref = sim.ref
    N = sim.n
    u = np.zeros((ref.Xall.shape[0], 3))
    u[:N] = sim.x - ref.X
    ghost_vectors(N, ref.ghost_src, ref.ghost_S, u)
    du = u[ref.nbr] - np.repeat(u[:N], np.diff(ref.indptr), axis=0)
    G = np.add.reduceat(np.einsum("ki,kj->kij", du, ref.Xab), ref.indptr[:-1], axis=0)
    return np.eye(3)[None] + G / ref.volume[:, None, None]


def involution_error(sim) -> np.ndarray:
    """``|F_a − F̂_a|`` (Frobenius) per particle: the involution (compatibility) check."""
    d = sim.F - discrete_deformation_gradient(sim)
    return np.sqrt(np.einsum("aij,aij->a", d, d))


GLOBAL = {
    "kinetic_energy": kinetic_energy,
    "strain_energy": strain_energy,
    "ballistic_energy": ballistic_energy,
    "external_work": external_work,
    "plastic_work": plastic_work,
    "linear_momentum": linear_momentum,
    "angular_momentum": angular_momentum,
    "min_J": min_J,
    "dt": time_step,
}


def frame(sim, fields=None) -> dict:
    """Everything the result set stores for one frame, as a dict of arrays/scalars."""
    sigma = cauchy_stress(sim)
    K = kinetic_energy(sim)
    W = strain_energy(sim)
    out = {
        "time": sim.t,
        "step": sim.step_count,
        "dt": sim.dt,
        "x": sim.x.copy(),
        "v": sim.v.copy(),
        "sigma": sigma,
        "F": sim.F.copy(),
        "J": jacobian(sim),
        "pressure": pressure(sim, sigma),
        "von_mises": von_mises(sim, sigma),
        "kinetic_energy": K,
        "strain_energy": W,
        "ballistic_energy": K + W,
        "external_work": external_work(sim),
        "linear_momentum": linear_momentum(sim),
        "angular_momentum": angular_momentum(sim),
    }
    if sim.plastic:
        out["plastic_strain"] = plastic_strain(sim)
        out["plastic_work"] = plastic_work(sim)
    if fields is not None:
        out = {k: v for k, v in out.items() if k in fields or k in ("time", "step", "dt")}
    return out
