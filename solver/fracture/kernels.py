"""Dynamic fracture: the insertion kernels (the principal-stress pass, the local-maximum
rule, the jump state and crack insertion, the cohesive payments); the pair cutting and the
local rebuild are in `solver.fracture.cutting`.

What they do together is described in `solver.fracture` (the package docstring); the
orchestration that calls them once per step is `solver.fracture.crack`.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
from numba import njit, prange
from numba.core.errors import NumbaIRAssumptionWarning

from solver.fracture.cutting import cut_by_plane, cut_by_segment_local
from solver.materials import cauchy_stress, first_piola, strain_energy
from solver.materials.plasticity import jacobi_eig3
from solver.tensor import cofactor3, det3

# numba's pedantic SSA check warns (harmlessly) about the inlined linear-elastic energy
# overload when it is compiled into these kernels; keep the run output clean.
warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)


# ----------------------------------------------------------------------------- bundles
class CrackArrays(NamedTuple):
    """The crack state the kernels write (`solver.fracture.crack.CrackState`): ``cut`` (M,)
    pair slots, ``crack`` (N,) flags, ``crack_normal`` (N,3), ``visited`` (N,),
    ``debt`` (N or 1,) cohesive debts (J), ``energies`` (3,) released/dissipated/kinetic."""

    cut: np.ndarray
    crack: np.ndarray
    crack_normal: np.ndarray
    visited: np.ndarray
    debt: np.ndarray
    energies: np.ndarray


class Kinematics(NamedTuple):
    """The state a crack insertion reads and changes: ``F`` (N,3,3), ``H``, ``J`` (carried or
    one-row dummies), ``p`` (N,3) momentum per reference volume."""

    F: np.ndarray
    H: np.ndarray
    J: np.ndarray
    p: np.ndarray
    carry_H: bool
    carry_J: bool


class InsertionRule(NamedTuple):
    """The scalars of the insertion rule: dimension, spacing ``dx`` (m), the crack face's
    half-size ``half`` (m), ``G_f`` (J m-2), density ``rho`` (kg m-3), the cohesive rule."""

    dim: int
    dx: float
    half: float
    G_f: float
    rho: float
    cohesive: bool


# ----------------------------------------------------------------------------- criterion
@njit(inline="always", nogil=True, cache=True)
def _carried_HJ(a, Fa, H, J, carry_H, carry_J, Hc):
    """``(H_a, J_a)``: the carried values, or ``cof F_a`` (into ``Hc``) and ``det F_a``."""
    if carry_H:
        Ha = H[a]
    else:
        cofactor3(Fa, Hc)
        Ha = Hc
    Ja = J[a] if carry_J else det3(Fa)
    return Ha, Ja


@njit(parallel=True, nogil=True, cache=True)
def principal_pass(mat, dim, F, H, J, carry_H, carry_J, eligible, thr, sig1, nrm):
    """Largest principal Cauchy stress ``sig1 (N,)`` and its direction ``nrm (N,3)`` of the
    eligible particles (others get ``−inf``); 2-D: the in-plane pair only. The eigen-solve is
    skipped (``sig1 = −inf``) where the Frobenius norm ``|σ| ≥ σ1`` is below ``thr``."""
    n = F.shape[0]
    for a in prange(n):
        if not eligible[a]:
            sig1[a] = -np.inf
            continue
        P = np.empty((3, 3))
        s = np.empty((3, 3))
        Hc = np.empty((3, 3))
        Fa = F[a]
        Ha, Ja = _carried_HJ(a, Fa, H, J, carry_H, carry_J, Hc)
        first_piola(mat, Fa, Ha, Ja, P)
        # σ with det F (not the carried J): the criterion reads the stress of F itself
        cauchy_stress(mat, Fa, P, det3(Fa), s)
        fro = 0.0
        for i in range(3):
            for j in range(3):
                fro += s[i, j] * s[i, j]
        if fro < thr * thr:
            sig1[a] = -np.inf
            continue
        if dim == 2:
            m = 0.5 * (s[0, 0] + s[1, 1])
            d = 0.5 * (s[0, 0] - s[1, 1])
            r = np.sqrt(d * d + s[0, 1] * s[0, 1])
            sig1[a] = m + r
            # eigenvector of the larger eigenvalue
            if r <= 1e-300:
                nrm[a, 0] = 0.0
                nrm[a, 1] = 1.0
            else:
                th = 0.5 * np.arctan2(s[0, 1], d)
                nrm[a, 0] = np.cos(th)
                nrm[a, 1] = np.sin(th)
            nrm[a, 2] = 0.0
        else:
            w = np.empty(3)
            V = np.empty((3, 3))
            jacobi_eig3(s, w, V)
            i1 = 0
            for i in range(1, 3):
                if w[i] > w[i1]:
                    i1 = i
            sig1[a] = w[i1]
            for i in range(3):
                nrm[a, i] = V[i, i1]


@njit(nogil=True, cache=True)
def select_local_maxima(order, indptr, nbr, n_real, top, sig1, rtol):
    """Greedy local maxima: walk ``order`` (most stressed first), accept a particle unless a
    neighbour accepted before it this step is more stressed by more than ``rtol`` (relative):
    ``sig1[b] > sig1[a] + rtol |sig1[a]|``. Ties within ``rtol`` are all accepted, so two
    mirror images (equal to round-off in a symmetric problem) crack together and the choice
    does not hang on the round-off. ``top`` (N,): work array, ``−inf`` on entry (the largest
    accepted neighbour's stress). Returns the accepted indices."""
    out = np.empty(order.shape[0], np.int64)
    m = 0
    for a in order:
        if top[a] > sig1[a] + rtol * abs(sig1[a]):
            continue
        out[m] = a
        m += 1
        top[a] = max(top[a], sig1[a])
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            if b < n_real:
                top[b] = max(top[b], sig1[a])
    return out[:m]


@njit(nogil=True, cache=True)
def pay_cohesive_debts(active, g, c, F, p, rho, free, n_real, cap, dt):
    """Pay the fracture-energy debts from the opening of the crack faces (cohesive rule).

    A particle ``a`` in ``active`` owes ``debt[a]`` (J, J m-1 in 2-D): its share of ``G_f
    Δx^(d−1)`` less what its insertion dissipated. A cohesive traction of at most ``σ_c``
    holds its face to the particles ``b`` across it: over the cut pairs ``(a, b)`` that open
    along the spatial face normal (``e_b = ±n``, ``n ∝ cof(F_a) N_a``, ``w_b = (v_b − v_a)·e_b
    > 0``) one impulse ``J_a`` per step pulls them together, ``+J_a Σ_b (m_b/M) e_b`` on ``a``
    and ``−J_a (m_b/M) e_b`` on each ``b`` (``M = Σ_b m_b``: the far face moves as one), with
    ``J_a ≤ cap Δt`` (``cap = σ_c Δx^(d−1)``, the face's share of crack area), ``J_a ≤ μ min_b
    w_b`` (``μ = m_a M/(m_a + M)``: no pair's opening is reversed) and ``J_a`` no more than
    pays ``debt[a]`` (``dE_a(J) = J α_a − J² β_a``, exact for the impulse pattern ``u_a`` alone).

    Every ``J_a`` is computed from the velocities at the start of the call and the impulses
    are applied together, so the result does not depend on the order of ``active`` (the two
    faces of a crack, each owing half, pay alike: a mirror-symmetric state stays so). Their
    combined impulse ``δp`` lowers the kinetic energy by ``ΔK(λ) = λ A − λ² B`` (``A = −Σ Ω
    p·δp/ρ``, ``B = Σ Ω |δp|²/2ρ``, exact) when scaled by ``λ``: ``λ = min(1, A/2B)`` (no
    overshoot past the largest drop), lowered to the smaller root of ``ΔK = Σ debt`` when that
    would pay more than is owed in all; nothing is paid when ``A ≤ 0``. One debtor alone never
    reverses an opening; several that share particles may, together, close one past zero
    within a step (at most by their number), and the next step pays nothing across it
    (``w ≤ 0``). Capping each by the overlap (``J_a ≤ μ min w / c_a``) was measured: it
    paid 72 % of ``G_f`` × length on the test strip against 88 % without
    (tests/test_fracture.py), so it is not used. ``ΔK`` is what is
    dissipated (``energies[1]``) and taken from the debts in proportion to the ``dE_a`` (each
    capped at its debt, the excess passed on to the others). Momentum is kept (each pattern
    keeps it). A rigid-plastic cohesive law in energy form: the faces part held by at most
    ``σ_c`` until ``G_f`` per unit crack area is spent, so the dissipated energy is tied to
    ``G_f`` times the crack area rather than to the share one particle releases (16–27 % at
    the tip, docs/benchmarks.md §6). Pairs to particles with a prescribed velocity (``free[b]``
    False) and to ghosts are left alone. ``g``: `PairGraph`, ``c``: `CrackArrays` (``debt``,
    ``cut``, ``crack_normal`` read, ``debt``, ``energies`` written).
    """
    Xall, vol, indptr, nbr = g.Xall, g.vol, g.indptr, g.nbr
    debt, cut, crack_normal, energies = c.debt, c.cut, c.crack_normal, c.energies
    Hc = np.empty((3, 3))
    nsp = np.empty(3)
    ua = np.empty(3)
    nq = active.shape[0]
    dE = np.zeros(nq)
    # the touched particles and their summed impulse (momentum density change) δp
    dp = np.zeros((n_real, 3))
    touched = np.zeros(n_real, np.bool_)
    for q in range(nq):
        a = active[q]
        if debt[a] <= 0.0:
            continue
        cofactor3(F[a], Hc)
        ln = 0.0
        for i in range(3):
            nsp[i] = (Hc[i, 0] * crack_normal[a, 0] + Hc[i, 1] * crack_normal[a, 1]
                      + Hc[i, 2] * crack_normal[a, 2])
            ln += nsp[i] * nsp[i]
        ln = np.sqrt(ln)
        if ln == 0.0:
            continue
        for i in range(3):
            nsp[i] /= ln
        ma = rho * vol[a]
        # the opening pairs (b, side): their far-side mass, the slowest opening
        sel = np.empty(indptr[a + 1] - indptr[a], np.int64)
        sgn = np.empty(indptr[a + 1] - indptr[a])
        n_sel = 0
        M = 0.0
        wmin = np.inf
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            if cut[k] == 0 or b >= n_real or not free[b]:
                continue
            s = 0.0
            w = 0.0
            for i in range(3):
                s += crack_normal[a, i] * (Xall[b, i] - Xall[a, i])
                w += (p[b, i] - p[a, i]) / rho * nsp[i]
            sg = 1.0 if s > 0.0 else -1.0
            if s == 0.0 or sg * w <= 0.0:
                continue
            sel[n_sel] = b
            sgn[n_sel] = sg
            n_sel += 1
            M += rho * vol[b]
            wmin = min(wmin, sg * w)
        if M == 0.0:
            continue
        # impulse pattern u (per unit J), pulling the faces together: u_b = −e_b / M,
        # u_a = Σ (m_b/M) e_b / m_a; dE(J) = J α − J² β, α = −Σ m v·u, β = ½ Σ m |u|²
        for i in range(3):
            ua[i] = 0.0
        alpha = 0.0
        beta = 0.0
        for j in range(n_sel):
            b = sel[j]
            sg = sgn[j]
            mb = rho * vol[b]
            vbn = 0.0
            for i in range(3):
                vbn += p[b, i] / rho * nsp[i]
            alpha += mb * vbn * sg / M
            beta += 0.5 * mb / (M * M)
            for i in range(3):
                ua[i] += (mb / M) * sg * nsp[i] / ma
        van = 0.0
        uu = 0.0
        for i in range(3):
            van += p[a, i] / rho * ua[i]
            uu += ua[i] * ua[i]
        alpha -= ma * van
        beta += 0.5 * ma * uu
        if alpha <= 0.0 or beta <= 0.0:
            continue
        mu = ma * M / (ma + M)
        J = min(cap * dt, mu * wmin, alpha / (2.0 * beta))
        e = J * alpha - J * J * beta
        if e > debt[a]:  # the impulse that pays exactly what is owed (the smaller root)
            J = (alpha - np.sqrt(max(alpha * alpha - 4.0 * beta * debt[a], 0.0))) / (2.0 * beta)
            e = debt[a]
        if J <= 0.0:
            continue
        dE[q] = e
        touched[a] = True
        for i in range(3):
            dp[a, i] += rho * J * ua[i]
        for j in range(n_sel):
            b = sel[j]
            touched[b] = True
            for i in range(3):
                dp[b, i] -= rho * J / M * sgn[j] * nsp[i]
    # the combined impulse: its exact kinetic-energy drop, scaled to pay no more than owed
    A = 0.0
    B = 0.0
    owed = 0.0
    for a in range(n_real):
        if touched[a]:
            for i in range(3):
                A -= vol[a] * p[a, i] * dp[a, i] / rho
                B += 0.5 * vol[a] * dp[a, i] * dp[a, i] / rho
    if A <= 0.0 or B <= 0.0:
        return
    for q in range(nq):
        if dE[q] > 0.0:
            owed += debt[active[q]]
    lam = min(1.0, A / (2.0 * B))
    drop = lam * A - lam * lam * B
    if drop > owed:
        lam = (A - np.sqrt(max(A * A - 4.0 * B * owed, 0.0))) / (2.0 * B)
        drop = owed
    if lam <= 0.0 or drop <= 0.0:
        return
    for a in range(n_real):
        if touched[a]:
            for i in range(3):
                p[a, i] += lam * dp[a, i]
    energies[1] += drop
    # the drop taken from the debts in proportion to dE, each at most its debt
    left = drop
    for _sweep in range(nq + 1):
        tot = 0.0
        for q in range(nq):
            if dE[q] > 0.0 and debt[active[q]] > 0.0:
                tot += dE[q]
        if left <= 0.0 or tot <= 0.0:
            break
        paid = 0.0
        for q in range(nq):
            a = active[q]
            if dE[q] > 0.0 and debt[a] > 0.0:
                take = min(debt[a], left * dE[q] / tot)
                debt[a] -= take
                paid += take
                if debt[a] <= 1e-15 * take:
                    debt[a] = 0.0
        left -= paid
        if paid <= 1e-14 * drop:
            break


# ----------------------------------------------------------------------------- jump state
@njit(inline="always", nogil=True, cache=True)
def _face_traction(mat, F, beta, N, Fp, Hp, P, t):
    for i in range(3):
        for j in range(3):
            Fp[i, j] = F[i, j] - beta[i] * N[j]
    cofactor3(Fp, Hp)
    first_piola(mat, Fp, Hp, det3(Fp), P)
    for i in range(3):
        t[i] = P[i, 0] * N[0] + P[i, 1] * N[1] + P[i, 2] * N[2]


@njit(nogil=True, cache=True)
def jump_state(mat, F, N, dim, Fp):
    """Solve ``P(F − β⊗N) N = 0`` for ``β``; writes ``F⁺`` into ``Fp``; returns ``|P(F⁺)N|``
    relative to ``|P(F)N|`` (Newton with a finite-difference Jacobian; 2-D: β_z = 0)."""
    beta = np.zeros(3)
    Hp = np.empty((3, 3))
    P = np.empty((3, 3))
    t0 = np.empty(3)
    t1 = np.empty(3)
    Jm = np.zeros((3, 3))
    _face_traction(mat, F, beta, N, Fp, Hp, P, t0)
    ref = np.sqrt(t0[0] ** 2 + t0[1] ** 2 + t0[2] ** 2) + 1e-300
    nd = 2 if dim == 2 else 3
    res = 1.0
    for _it in range(40):
        for j in range(nd):
            eps = 1e-7 * (1.0 + abs(beta[j]))
            beta[j] += eps
            _face_traction(mat, F, beta, N, Fp, Hp, P, t1)
            beta[j] -= eps
            for i in range(nd):
                Jm[i, j] = (t1[i] - t0[i]) / eps
        # solve Jm d = -t0 (Cramer)
        d = np.zeros(3)
        if nd == 2:
            det = Jm[0, 0] * Jm[1, 1] - Jm[0, 1] * Jm[1, 0]
            d[0] = (-t0[0] * Jm[1, 1] + t0[1] * Jm[0, 1]) / det
            d[1] = (-t0[1] * Jm[0, 0] + t0[0] * Jm[1, 0]) / det
        else:
            c = np.empty((3, 3))
            cofactor3(Jm, c)
            det = det3(Jm)
            for i in range(3):
                d[i] = -(c[0, i] * t0[0] + c[1, i] * t0[1] + c[2, i] * t0[2]) / det
        for i in range(nd):
            beta[i] += d[i]
        _face_traction(mat, F, beta, N, Fp, Hp, P, t0)
        res = np.sqrt(t0[0] ** 2 + t0[1] ** 2 + t0[2] ** 2) / ref
        if res < 1e-13:
            break
    return res


@njit(nogil=True, cache=True)
def insert_cracks(mat, accepted, normals, forced, st, g, c, rule, affected, segs, use_seg):
    """Insert a crack at each ``accepted`` particle (module docstring, steps 2–4).

    ``normals (N,3)``: spatial principal directions (or, where ``forced``, the reference
    crack normal to use as is). ``energies`` (3,) accumulates: released strain energy,
    dissipated energy, kinetic energy given to the faces (J, or J m-1 in 2-D).
    ``use_seg[q]``: the crack of ``accepted[q]`` is the tip extension ``segs[q, 0] → segs[q, 1]``
    (2-D crack-tip tracking) instead of the plane through ``X_a`` within the square of
    half-size ``half``. With ``cohesive``, the part of ``G_f Δx^(d−1)`` the release does not
    cover is added to ``debt[a]`` (`pay_cohesive_debts` pays it). Returns the number of pairs
    cut. ``st``: `Kinematics`, ``g``: `PairGraph`, ``c``: `CrackArrays`, ``rule``:
    `InsertionRule`.
    """
    F, H, J, p, carry_H, carry_J = st.F, st.H, st.J, st.p, st.carry_H, st.carry_J
    Xall, vol, indptr, nbr = g.Xall, g.vol, g.indptr, g.nbr
    cut, crack, crack_normal, visited, debt, energies = (c.cut, c.crack, c.crack_normal,
                                                         c.visited, c.debt, c.energies)
    dim, dx, half, G_f, rho, cohesive = rule.dim, rule.dx, rule.half, rule.G_f, rule.rho, rule.cohesive
    n_real = F.shape[0]
    Fp = np.empty((3, 3))
    Hc = np.empty((3, 3))
    Hp = np.empty((3, 3))
    N = np.empty(3)
    ncut0 = 0
    for k in range(cut.shape[0]):
        ncut0 += cut[k]
    for q in range(accepted.shape[0]):
        a = accepted[q]
        Fa = F[a]
        if forced:
            for i in range(3):
                N[i] = normals[a, i]
        else:
            for i in range(3):  # N ∝ Fᵀ n
                N[i] = Fa[0, i] * normals[a, 0] + Fa[1, i] * normals[a, 1] + Fa[2, i] * normals[a, 2]
        if dim == 2:
            N[2] = 0.0
        nn = np.sqrt(N[0] ** 2 + N[1] ** 2 + N[2] ** 2)
        for i in range(3):
            N[i] /= nn
        # energy before (with the carried H, J) and the traction-free jump state
        Ha, Ja = _carried_HJ(a, Fa, H, J, carry_H, carry_J, Hc)
        W0 = strain_energy(mat, Fa, Ha, Ja)
        jump_state(mat, Fa, N, dim, Fp)
        cofactor3(Fp, Hp)
        Jp = det3(Fp)
        W1 = strain_energy(mat, Fp, Hp, Jp)
        released = vol[a] * (W0 - W1)
        if released < 0.0:
            released = 0.0  # cannot happen for a convex W at a stress-free face; guard only
        share = G_f * dx ** (dim - 1)
        diss = share if share < released else released
        e_kin = released - diss
        if cohesive and diss < share:
            debt[a] += share - diss
        # side: a stays where it keeps more intact neighbours (a tip extension: where it is)
        plus = 0
        minus = 0
        if use_seg[q]:
            sg = N[0] * (Xall[a, 0] - segs[q, 0, 0]) + N[1] * (Xall[a, 1] - segs[q, 0, 1])
            if sg > 1e-9 * dx:
                plus = 1
            elif sg < -1e-9 * dx:
                minus = 1
        for k in range(indptr[a], indptr[a + 1]):
            if plus + minus > 0 and use_seg[q]:
                break
            if cut[k]:
                continue
            b = nbr[k]
            s = N[0] * (Xall[b, 0] - Xall[a, 0]) + N[1] * (Xall[b, 1] - Xall[a, 1]) + N[2] * (Xall[b, 2] - Xall[a, 2])
            if s > 1e-9 * dx:
                plus += 1
            elif s < -1e-9 * dx:
                minus += 1
        side = 1.0 if plus >= minus else -1.0
        # the new state
        for i in range(3):
            for j in range(3):
                F[a, i, j] = Fp[i, j]
        if carry_H:
            for i in range(3):
                for j in range(3):
                    H[a, i, j] = Hp[i, j]
        if carry_J:
            J[a] = Jp
        if e_kin > 0.0:
            # spatial face normal n ∝ cof(F⁺) N, pointing from the opening into a's side
            nsp = np.empty(3)
            for i in range(3):
                nsp[i] = side * (Hp[i, 0] * N[0] + Hp[i, 1] * N[1] + Hp[i, 2] * N[2])
            if dim == 2:
                nsp[2] = 0.0
            ln = np.sqrt(nsp[0] ** 2 + nsp[1] ** 2 + nsp[2] ** 2)
            vn = 0.0
            for i in range(3):
                nsp[i] /= ln
                vn += p[a, i] / rho * nsp[i]
            # ½ ρ Ω (s² + 2 s v·n) = e_kin, s ≥ 0
            s = -vn + np.sqrt(vn * vn + 2.0 * e_kin / (rho * vol[a]))
            for i in range(3):
                p[a, i] += rho * s * nsp[i]
        energies[0] += released
        energies[1] += diss
        energies[2] += e_kin
        crack[a] = 1
        for i in range(3):
            crack_normal[a, i] = N[i]
        if use_seg[q]:
            cut_by_segment_local(segs[q, 0], segs[q, 1], a, g, n_real, cut, affected, visited)
        else:
            cut_by_plane(a, N, side, g, n_real, cut, half, dim, affected)
    ncut1 = 0
    for k in range(cut.shape[0]):
        ncut1 += cut[k]
    return ncut1 - ncut0
