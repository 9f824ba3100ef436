"""Von Mises plasticity with Hencky (logarithmic) elasticity and linear isotropic hardening.

Return mapping in principal logarithmic stretches (Simo 1992; de Souza Neto, Perić & Owen
2008, §14; method.md §2). Per particle the internal variables are ``C_p^-1`` (3x3,
symmetric) and the equivalent plastic strain ``ε̄_p``. With the trial elastic left
Cauchy–Green tensor ``b_e = F C_p^-1 Fᵀ = Σ λ_i² n_i⊗n_i``:

    ε_i = ln λ_i,   τ'_i = 2μ (ε_i − ⅓ Σ_k ε_k),   τ_eq = sqrt(3/2) |τ'|
    f = τ_eq − (σ_y0 + H ε̄_p)
    if f > 0:  Δγ = f / (3μ + H),  N_i = sqrt(3/2) τ'_i/|τ'|,
               ε_i −= Δγ N_i,  τ'_i ← τ'_i (1 − 3μΔγ/τ_eq),  ε̄_p += Δγ
    τ = Σ (τ'_i + κ ln J) n_i⊗n_i,   P = τ F^-T,   C_p^-1 ← F^-1 b_e^new F^-T

Stored (elastic) energy ``W = μ Σ (ε_i − ⅓ ln J)² + ½ κ (ln J)²``; the plastic work
increment per unit volume ``(σ_y0 + H(ε̄_p + ½Δγ)) Δγ`` (dissipation plus stored hardening
energy). The internal variables are frozen during the Runge–Kutta stages and committed once
per step (`plastic_commit`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange


class HenckyVonMises(NamedTuple):
    """Hencky elasticity + von Mises yield, linear isotropic hardening (Pa, kg m-3)."""

    lam: float
    mu: float
    kappa: float
    rho: float
    yield_stress: float
    hardening: float


@njit(inline="always", nogil=True, cache=True)
def jacobi_eig3(A, w, V):
    """Eigen-decomposition of a symmetric 3x3 ``A``: ``A = V diag(w) Vᵀ`` (cyclic Jacobi).

    ``w`` (3,) and ``V`` (3,3, columns = eigenvectors) are outputs; ``A`` is not modified.
    Robust for repeated eigenvalues (the initial ``b_e = I``).
    """
    a00 = A[0, 0]
    a11 = A[1, 1]
    a22 = A[2, 2]
    a01 = 0.5 * (A[0, 1] + A[1, 0])
    a02 = 0.5 * (A[0, 2] + A[2, 0])
    a12 = 0.5 * (A[1, 2] + A[2, 1])
    for i in range(3):
        for j in range(3):
            V[i, j] = 1.0 if i == j else 0.0
    scale = abs(a00) + abs(a11) + abs(a22) + 1e-300
    for _sweep in range(30):
        off = abs(a01) + abs(a02) + abs(a12)
        if off <= 1e-15 * scale:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if p == 0 and q == 1:
                apq, app, aqq = a01, a00, a11
            elif p == 0 and q == 2:
                apq, app, aqq = a02, a00, a22
            else:
                apq, app, aqq = a12, a11, a22
            if abs(apq) <= 1e-300:
                continue
            theta = 0.5 * (aqq - app) / apq
            t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
            c = 1.0 / np.sqrt(t * t + 1.0)
            s = t * c
            # rotate the symmetric matrix (explicit for the three index pairs)
            if p == 0 and q == 1:
                a00n = a00 - t * a01
                a11n = a11 + t * a01
                a02n = c * a02 - s * a12
                a12n = s * a02 + c * a12
                a00, a11, a01, a02, a12 = a00n, a11n, 0.0, a02n, a12n
            elif p == 0 and q == 2:
                a00n = a00 - t * a02
                a22n = a22 + t * a02
                a01n = c * a01 - s * a12
                a12n = s * a01 + c * a12
                a00, a22, a02, a01, a12 = a00n, a22n, 0.0, a01n, a12n
            else:
                a11n = a11 - t * a12
                a22n = a22 + t * a12
                a01n = c * a01 - s * a02
                a02n = s * a01 + c * a02
                a11, a22, a12, a01, a02 = a11n, a22n, 0.0, a01n, a02n
            for k in range(3):
                vkp = V[k, p]
                vkq = V[k, q]
                V[k, p] = c * vkp - s * vkq
                V[k, q] = s * vkp + c * vkq
    w[0] = a00
    w[1] = a11
    w[2] = a22


@njit(inline="always", nogil=True, cache=True)
def _inv3(F, out):
    c00 = F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1]
    c01 = F[1, 2] * F[2, 0] - F[1, 0] * F[2, 2]
    c02 = F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0]
    det = F[0, 0] * c00 + F[0, 1] * c01 + F[0, 2] * c02
    out[0, 0] = c00 / det
    out[1, 0] = c01 / det
    out[2, 0] = c02 / det
    out[0, 1] = (F[0, 2] * F[2, 1] - F[0, 1] * F[2, 2]) / det
    out[1, 1] = (F[0, 0] * F[2, 2] - F[0, 2] * F[2, 0]) / det
    out[2, 1] = (F[0, 1] * F[2, 0] - F[0, 0] * F[2, 1]) / det
    out[0, 2] = (F[0, 1] * F[1, 2] - F[0, 2] * F[1, 1]) / det
    out[1, 2] = (F[0, 2] * F[1, 0] - F[0, 0] * F[1, 2]) / det
    out[2, 2] = (F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]) / det
    return det


@njit(nogil=True, cache=True)
def hencky_return(mat, F, Cp_inv, eps_p, P, Cp_new):
    """Return map at ``F`` from the internal state ``(Cp_inv, eps_p)``.

    Writes ``P`` (3x3) and the updated ``Cp_new`` (3x3); returns
    ``(eps_p_new, delta_gamma, W_elastic)``.
    """
    # trial b_e = F Cp^-1 F^T
    be = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                for m in range(3):
                    s += F[i, k] * Cp_inv[k, m] * F[j, m]
            be[i, j] = s
    w = np.empty(3)
    V = np.empty((3, 3))
    jacobi_eig3(be, w, V)
    eps = np.empty(3)
    for i in range(3):
        eps[i] = 0.5 * np.log(max(w[i], 1e-300))
    lnJ = eps[0] + eps[1] + eps[2]
    dev = np.empty(3)
    nrm2 = 0.0
    for i in range(3):
        dev[i] = 2.0 * mat.mu * (eps[i] - lnJ / 3.0)
        nrm2 += dev[i] * dev[i]
    nrm = np.sqrt(nrm2)
    teq = np.sqrt(1.5) * nrm
    f = teq - (mat.yield_stress + mat.hardening * eps_p)
    dg = 0.0
    if f > 0.0 and nrm > 0.0:
        dg = f / (3.0 * mat.mu + mat.hardening)
        fac = 1.0 - 3.0 * mat.mu * dg / teq
        for i in range(3):
            eps[i] -= dg * np.sqrt(1.5) * dev[i] / nrm
            dev[i] *= fac
    # elastic stored energy (volumetric part uses the total ln J: plastic flow is isochoric)
    We = 0.0
    for i in range(3):
        We += mat.mu * (eps[i] - lnJ / 3.0) ** 2
    We += 0.5 * mat.kappa * lnJ * lnJ
    # tau and P = tau F^-T
    Finv = np.empty((3, 3))
    _inv3(F, Finv)
    tau = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += (dev[k] + mat.kappa * lnJ) * V[i, k] * V[j, k]
            tau[i, j] = s
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += tau[i, k] * Finv[j, k]
            P[i, j] = s
    # Cp^-1 = F^-1 b_e,new F^-T
    ben = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += np.exp(2.0 * eps[k]) * V[i, k] * V[j, k]
            ben[i, j] = s
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                for m in range(3):
                    s += Finv[i, k] * ben[k, m] * Finv[j, m]
            Cp_new[i, j] = s
    return eps_p + dg, dg, We


@njit(parallel=True, nogil=True, cache=True)
def plastic_commit(mat, F, Cp_inv, eps_p, vol):
    """Commit the return map at the end of a step; returns the plastic work increment (J)."""
    n = F.shape[0]
    dW = np.zeros(n)
    for a in prange(n):
        P = np.empty((3, 3))
        Cn = np.empty((3, 3))
        e_new, dg, _ = hencky_return(mat, F[a], Cp_inv[a], eps_p[a], P, Cn)
        if dg > 0.0:
            dW[a] = vol[a] * (mat.yield_stress + mat.hardening * (eps_p[a] + 0.5 * dg)) * dg
            for i in range(3):
                for j in range(3):
                    Cp_inv[a, i, j] = Cn[i, j]
            eps_p[a] = e_new
    return dW.sum()


@njit(nogil=True, cache=True)
def hencky_elastic_P(mat, F, out):
    """Elastic Hencky stress (no yield): the return map from ``C_p^-1 = I``, ``f`` ignored."""
    C = np.eye(3)
    Cn = np.empty((3, 3))
    big = HenckyVonMises(mat.lam, mat.mu, mat.kappa, mat.rho, 1e300, 0.0)
    hencky_return(big, F, C, 0.0, out, Cn)


@njit(nogil=True, cache=True)
def hencky_elastic_W(mat, F):
    """Elastic Hencky energy ``μ|dev ε|² + ½κ(ln J)²`` (no yield)."""
    C = np.eye(3)
    Cn = np.empty((3, 3))
    P = np.empty((3, 3))
    big = HenckyVonMises(mat.lam, mat.mu, mat.kappa, mat.rho, 1e300, 0.0)
    return hencky_return(big, F, C, 0.0, P, Cn)[2]
