"""Dynamic fracture, the pair graph's kernels: which pair slots a crack plane or segment
cuts (`cut_by_plane`, `cut_by_segment`, `cut_by_segment_local`), and the local rebuild of the
corrections, pair vectors, upwind normals and boundary area vectors of the particles that
lost pairs (`rebuild_local`, `rebuild_all_pairs`; splinters and fragments get ``L = 0``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from solver.kernels import wendland_c2_dr
from solver.materials.plasticity import jacobi_eig3
from solver.reference import pair_normal_one, pair_vector_one
from solver.tensor import cofactor3, det3


# ----------------------------------------------------------------------------- bundles
class PairGraph(NamedTuple):
    """The pair graph the cutting and insertion kernels walk: positions ``Xall`` (reference,
    ghosts after the real particles) and volumes ``vol`` of every particle, CSR neighbours
    ``indptr``/``nbr``, each slot's ``mate`` (the reverse pair, −1 for ghosts) and
    ``owner`` (the particle whose row the slot is in)."""

    Xall: np.ndarray
    vol: np.ndarray
    indptr: np.ndarray
    nbr: np.ndarray
    mate: np.ndarray
    owner: np.ndarray


class Corrections(NamedTuple):
    """The reference's corrected-gradient arrays a rebuild rewrites in place: ``L``
    (N+G,3,3) the correction matrices, ``Xab``, ``Xba`` (M,3) the pair vectors, ``A`` (N,3)
    the boundary area vectors, ``Cn`` (M,4) the upwind normals and ``|C_ab|``."""

    L: np.ndarray
    Xab: np.ndarray
    Xba: np.ndarray
    A: np.ndarray
    Cn: np.ndarray


#: Smallest eigenvalue of a particle's moment matrix below which its stencil counts as
#: degenerate after cracking (see `_masked_L`).
SPLINTER = 0.1
#: Floor on the moment matrix's eigenvalues after cracking (see `_masked_L`): 1/FLOOR bounds
#: the amplification |L| of a rebuilt stencil at what a corner of the uncut body has.
FLOOR = 0.3


# ----------------------------------------------------------------------------- pair bookkeeping
@njit(nogil=True, cache=True)
def mate_slots(indptr, nbr, n_real):
    """``mate[k]``: the slot of pair ``(b, a)`` for slot ``k`` = ``(a, b)``; −1 for ghosts."""
    M = nbr.shape[0]
    mate = np.full(M, -1, np.int64)
    for a in range(n_real):
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            if b >= n_real:
                continue
            lo = indptr[b]
            hi = indptr[b + 1]
            while lo < hi:  # b's neighbours are sorted
                mid = (lo + hi) // 2
                if nbr[mid] < a:
                    lo = mid + 1
                else:
                    hi = mid
            if lo < indptr[b + 1] and nbr[lo] == a:
                mate[k] = lo
    return mate


@njit(nogil=True, cache=True)
def _cut_slot(k, mate, cut, n_real, owner_of, nbr, affected, n_aff):
    if cut[k]:
        return n_aff
    cut[k] = 1
    m = mate[k]
    if m >= 0:
        cut[m] = 1
    a = owner_of[k]
    b = nbr[k]
    if not affected[a]:
        affected[a] = True
        n_aff += 1
    if b < n_real and not affected[b]:
        affected[b] = True
        n_aff += 1
    return n_aff


@njit(nogil=True, cache=True)
def slot_owners(indptr):
    """Owner particle of every slot (M,) int64."""
    n = indptr.shape[0] - 1
    own = np.empty(indptr[n], np.int64)
    for a in range(n):
        for k in range(indptr[a], indptr[a + 1]):
            own[k] = a
    return own


@njit(nogil=True, cache=True)
def cut_by_plane(a, N, side, g, n_real, cut, half, dim, affected):
    """Cut the pairs the crack plane of particle ``a`` crosses (module docstring, step 4):
    `cut_by_plane_at` with the plane through ``X_a``. ``g``: `PairGraph`. Returns the
    number of particles newly marked in ``affected``."""
    return cut_by_plane_at(a, g.Xall[a], N, side, g, n_real, cut, half, dim, affected)


@njit(nogil=True, cache=True)
def cut_by_plane_at(a, P, N, side, g, n_real, cut, half, dim, affected):
    """Cut the pairs that cross the plane through ``P`` with normal ``N`` inside the square
    (cube) of half-size ``half`` round ``P``; a particle on the plane counts with the side
    ``side · N``. ``P`` lies within a spacing of ``X_a`` (the plane through ``X_a``, or
    midway between ``a`` and its mate across the crack, `solver.fracture.crack.insert_at`).

    Scans the slots of ``a`` and of its real neighbours: a crossing pair has an endpoint
    within ``h + half·sqrt(d) + |P − X_a| < 2h`` of ``X_a`` (``h = 1.3 Δx``, ``half ≤ Δx``,
    ``|P − X_a| ≤ 0.75 Δx`` in 2-D), which these lists hold. ``g``: `PairGraph`. Returns the
    number of particles newly marked in ``affected``.
    """
    Xall, indptr, nbr, mate, owner_of = g.Xall, g.indptr, g.nbr, g.mate, g.owner
    tol = 1e-9 * half
    n_aff = 0
    p0 = P[0]
    p1 = P[1]
    p2 = P[2]
    for q in range(indptr[a] - 1, indptr[a + 1]):
        b = a if q < indptr[a] else nbr[q]
        if b >= n_real:
            continue
        sb = side * (N[0] * (Xall[b, 0] - p0) + N[1] * (Xall[b, 1] - p1) + N[2] * (Xall[b, 2] - p2))
        for k in range(indptr[b], indptr[b + 1]):
            if cut[k]:
                continue
            c = nbr[k]
            sc = side * (N[0] * (Xall[c, 0] - p0) + N[1] * (Xall[c, 1] - p1) + N[2] * (Xall[c, 2] - p2))
            if (sb >= -tol) == (sc >= -tol):
                continue  # same side (the plane itself counts with the side ``side · N``)
            den = sb - sc
            t = sb / den if den != 0.0 else 0.0
            if sb >= -tol and sb <= tol:
                t = 0.0
            if sc >= -tol and sc <= tol:
                t = 1.0
            inside = True
            for i in range(dim):
                y = Xall[b, i] + t * (Xall[c, i] - Xall[b, i])
                if abs(y - P[i]) > half + tol:
                    inside = False
            if inside:
                n_aff = _cut_slot(k, mate, cut, n_real, owner_of, nbr, affected, n_aff)
    return n_aff


@njit(inline="always", nogil=True, cache=True)
def _crosses_segment(p0, ex, ey, L2, Xall, a, b):
    """2-D: does the pair segment ``X_a–X_b`` cross the segment from ``p0`` along ``(ex, ey)``?
    An endpoint exactly on the line counts with the side ``e×(X−p0) ≥ 0``."""
    sa = ex * (Xall[a, 1] - p0[1]) - ey * (Xall[a, 0] - p0[0])
    sb = ex * (Xall[b, 1] - p0[1]) - ey * (Xall[b, 0] - p0[0])
    if (sa >= 0.0) == (sb >= 0.0):
        return False
    t = sa / (sa - sb)
    y0 = Xall[a, 0] + t * (Xall[b, 0] - Xall[a, 0])
    y1 = Xall[a, 1] + t * (Xall[b, 1] - Xall[a, 1])
    s = ((y0 - p0[0]) * ex + (y1 - p0[1]) * ey) / L2
    return s >= 0.0 and s <= 1.0


@njit(nogil=True, cache=True)
def cut_by_segment(p0, p1, g, n_real, cut, affected):
    """2-D: cut every pair whose segment properly crosses the segment ``p0–p1`` (a notch or a
    pre-crack). An endpoint exactly on the line counts with the side ``(p1−p0)×(X−p0) ≥ 0``.
    ``g``: `PairGraph`."""
    Xall, indptr, nbr, mate, owner_of = g.Xall, g.indptr, g.nbr, g.mate, g.owner
    n_aff = 0
    ex = p1[0] - p0[0]
    ey = p1[1] - p0[1]
    L2 = ex * ex + ey * ey
    for a in range(n_real):
        for k in range(indptr[a], indptr[a + 1]):
            if not cut[k] and _crosses_segment(p0, ex, ey, L2, Xall, a, nbr[k]):
                n_aff = _cut_slot(k, mate, cut, n_real, owner_of, nbr, affected, n_aff)
    return n_aff


@njit(nogil=True, cache=True)
def cut_by_segment_local(p0, p1, a, g, n_real, cut, affected, visited):
    """2-D: `cut_by_segment` restricted to the pairs of ``a``, its neighbours and theirs (two
    rings, radius 4h): a crack-tip extension of at most ``1.5 Δx`` starting within
    ``1.5 Δx`` of ``X_a`` is crossed only by pairs with an endpoint there."""
    Xall, indptr, nbr, mate, owner_of = g.Xall, g.indptr, g.nbr, g.mate, g.owner
    n_aff = 0
    ex = p1[0] - p0[0]
    ey = p1[1] - p0[1]
    L2 = ex * ex + ey * ey
    ring = np.empty(1 + (indptr[a + 1] - indptr[a]) * 40, np.int64)
    m = 0
    ring[m] = a
    m += 1
    visited[a] = True
    for k in range(indptr[a], indptr[a + 1]):
        b = nbr[k]
        if b < n_real and not visited[b]:
            visited[b] = True
            ring[m] = b
            m += 1
    m1 = m
    for q in range(1, m1):
        b = ring[q]
        for k in range(indptr[b], indptr[b + 1]):
            c = nbr[k]
            if c < n_real and not visited[c] and m < ring.shape[0]:
                visited[c] = True
                ring[m] = c
                m += 1
    for q in range(m):
        b = ring[q]
        visited[b] = False
        for k in range(indptr[b], indptr[b + 1]):
            if not cut[k] and _crosses_segment(p0, ex, ey, L2, Xall, b, nbr[k]):
                n_aff = _cut_slot(k, mate, cut, n_real, owner_of, nbr, affected, n_aff)
    return n_aff


# ----------------------------------------------------------------------------- rebuild
@njit(inline="always", nogil=True, cache=True)
def _masked_L(a, Xall, vol, indptr, nbr, cut, keep, h, dim, L):
    m = np.zeros((3, 3))
    for k in range(indptr[a], indptr[a + 1]):
        if cut[k]:
            continue
        b = nbr[k]
        d0 = Xall[b, 0] - Xall[a, 0]
        d1 = Xall[b, 1] - Xall[a, 1]
        d2 = Xall[b, 2] - Xall[a, 2]
        r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        # keep[k] < 1: a pair being released (the crack's cohesive zone, `release_step`)
        w = -vol[b] * wendland_c2_dr(r, h, dim) / r * keep[k]
        g = (w * d0, w * d1, w * d2)
        dd = (d0, d1, d2)
        for i in range(3):
            for j in range(3):
                m[i, j] += g[i] * dd[j]
    w = np.empty(3)
    V = np.empty((3, 3))
    if dim == 2:
        m[0, 2] = m[1, 2] = m[2, 0] = m[2, 1] = 0.0
        m[2, 2] = 1.0
    jacobi_eig3(m, w, V)
    lmin = min(w[0], min(w[1], w[2]))
    # a thin stencil (SPLINTER < λ < FLOOR) keeps its inverse but not the full amplification:
    # eigenvalues of m below FLOOR are raised to it, so |L| stays at most 1/FLOOR, what a
    # corner of the uncut body has (an unbounded |L| on a crack's damaged rim outran the
    # CFL step: energy grew e-fold per microsecond on Kalthoff-Winkler at dx = 1 mm)
    if SPLINTER < lmin < FLOOR:
        for e in range(3):
            if w[e] < FLOOR:
                for i in range(3):
                    for j in range(3):
                        m[i, j] += (FLOOR - w[e]) * V[i, e] * V[j, e]
    # m = Σ Ω_b |W'|/r d⊗d is symmetric and ≈ I for a full stencil (smallest eigenvalue ≈ 0.5
    # at a free face, ≈ 0.3 in a corner). A particle left with a degenerate stencil (a
    # splinter: two or three neighbours in a line) gets L = 0: its F is frozen and it is moved
    # only by its neighbours' stresses (measured: inverting such an m, det L ~ 50–400, made
    # F collapse and J < 0 within a few steps on the 3 MPa branching plate).
    if lmin > SPLINTER:
        c = np.empty((3, 3))
        cofactor3(m, c)
        det = det3(m)
        for i in range(3):
            for j in range(3):
                L[a, i, j] = c[j, i] / det
    else:
        for i in range(3):
            for j in range(3):
                L[a, i, j] = 0.0


@njit(inline="always", nogil=True, cache=True)
def _pair(a, k, Xall, vol, L, nbr, cut, keep, h, dim, Xab, Xba, Cn):
    if cut[k]:
        for i in range(3):
            Xab[k, i] = 0.0
            Xba[k, i] = 0.0
        for i in range(4):
            Cn[k, i] = 0.0
        return
    pair_vector_one(a, nbr[k], k, Xall, vol, L, h, dim, Xab, Xba)
    if keep[k] != 1.0:  # a pair being released: its share scaled, as in the moments
        for i in range(3):
            Xab[k, i] *= keep[k]
            Xba[k, i] *= keep[k]
    pair_normal_one(Xab, Xba, Cn, k)


@njit(inline="always", nogil=True, cache=True)
def _area(a, indptr, Xab, Xba, A):
    s0 = s1 = s2 = 0.0
    for k in range(indptr[a], indptr[a + 1]):
        s0 += Xab[k, 0] - Xba[k, 0]
        s1 += Xab[k, 1] - Xba[k, 1]
        s2 += Xab[k, 2] - Xba[k, 2]
    A[a, 0] = -s0
    A[a, 1] = -s1
    A[a, 2] = -s2


@njit(nogil=True, cache=True)
def _fragment(a, indptr, nbr, cut, n_real, members):
    """Breadth-first search from ``a`` over intact pairs, stopped once ``members`` (its
    capacity) is full. Returns how many particles were reached: below the capacity, that is
    the whole fragment ``a`` belongs to, listed in ``members``."""
    cap = members.shape[0]
    members[0] = a
    m = 1
    head = 0
    while head < m:
        c = members[head]
        head += 1
        for k in range(indptr[c], indptr[c + 1]):
            if cut[k]:
                continue
            b = nbr[k]
            if b >= n_real:
                continue
            new = True
            for j in range(m):
                if members[j] == b:
                    new = False
                    break
            if new:
                if m == cap:
                    return cap
                members[m] = b
                m += 1
    return m


@njit(nogil=True, cache=True)
def rebuild_local(affected, g, cut, keep, h, dim, n_real, c):
    """Rebuild ``L`` of the ``affected`` particles, every pair vector that reads one of them,
    and the area vectors of their neighbourhoods. Returns the number of slots rewritten.
    ``keep`` (M,): each intact pair's weight in the moments and pair vectors (1; below 1
    while a cut pair is released gradually, `solver.fracture.crack.release_step`).
    ``g``: `PairGraph` (with the volumes of particles and ghosts); ``c``: `Corrections`."""
    Xall, vol, indptr, nbr, mate = g.Xall, g.vol, g.indptr, g.nbr, g.mate
    L, Xab, Xba, A, Cn = c.L, c.Xab, c.Xba, c.A, c.Cn
    n_slots = 0
    # fragments smaller than half a full stencil cannot carry a gradient: their members get
    # L = 0 (frozen F, moved by nothing but their momentum: rigid lumps) and are rebuilt too
    nfull = 0
    for a in range(n_real):
        nfull = max(nfull, indptr[a + 1] - indptr[a])
    small = max(nfull // 2, 2)
    members = np.empty(small, np.int64)
    frozen = np.zeros(n_real, np.bool_)
    for a in range(n_real):
        if affected[a] and not frozen[a]:
            m = _fragment(a, indptr, nbr, cut, n_real, members)
            if m < small:
                for j in range(m):
                    frozen[members[j]] = True
    for a in range(n_real):
        if frozen[a]:
            affected[a] = True
    for a in range(n_real):
        if affected[a]:
            if frozen[a]:
                for i in range(3):
                    for j in range(3):
                        L[a, i, j] = 0.0
            else:
                _masked_L(a, Xall, vol, indptr, nbr, cut, keep, h, dim, L)
    for a in range(n_real):
        if affected[a]:
            for k in range(indptr[a], indptr[a + 1]):
                _pair(a, k, Xall, vol, L, nbr, cut, keep, h, dim, Xab, Xba, Cn)
                n_slots += 1
                m = mate[k]
                if m >= 0:
                    _pair(nbr[k], m, Xall, vol, L, nbr, cut, keep, h, dim, Xab, Xba, Cn)
                    n_slots += 1
    for a in range(n_real):
        if affected[a]:
            _area(a, indptr, Xab, Xba, A)
            for k in range(indptr[a], indptr[a + 1]):
                b = nbr[k]
                if b < n_real:
                    _area(b, indptr, Xab, Xba, A)
    return n_slots


@njit(parallel=True, nogil=True, cache=True)
def rebuild_all_pairs(g, cut, keep, h, dim, c):
    """Every pair vector and area vector from ``L`` and the cut mask (ghost ``L`` changed).
    ``g``: `PairGraph` (volumes of particles and ghosts); ``c``: `Corrections`."""
    Xall, vol, indptr, nbr = g.Xall, g.vol, g.indptr, g.nbr
    L, Xab, Xba, A, Cn = c.L, c.Xab, c.Xba, c.A, c.Cn
    n = indptr.shape[0] - 1
    for a in prange(n):
        for k in range(indptr[a], indptr[a + 1]):
            _pair(a, k, Xall, vol, L, nbr, cut, keep, h, dim, Xab, Xba, Cn)
    for a in prange(n):
        _area(a, indptr, Xab, Xba, A)


