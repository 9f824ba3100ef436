"""The reference configuration, built once: particles, mirror ghosts, neighbours, corrected
gradients, pair vectors and boundary area vectors.

Layout decision (method.md §3 **[check]**): particles sit at **cell centres** of a lattice
of spacing ``Δx`` with ``Ω = Δx^d``. Symmetry and skew-symmetry planes are then served
exactly by mirror ghosts (a ghost never coincides with a real particle), which is what the
low-dispersion cube needs; ``tests/test_convergence.py`` shows second order in velocity and
stress with this layout.

Pair quantities (method.md §3), for a real particle ``a`` and a neighbour ``b`` (real or
ghost) in slot ``k``:

    ∇W_b(X_a)  = W'(r) (X_a − X_b)/r
    L_a        = [Σ_b Ω_b ∇W_b(X_a) ⊗ (X_b − X_a)]^-1
    X_ab       = Ω_a Ω_b L_a ∇W_b(X_a)          (``Xab[k]``, m²; m per unit thickness in 2-D)
    X_ba       = Ω_a Ω_b L_b ∇W_a(X_b)          (``Xba[k]``)
    C_ab       = X_ab − X_ba   (antisymmetric),  N_ab = C_ab / |C_ab|
    A_a        = −Σ_b C_ab     (boundary area vector)

Factor decision (method.md §3 **[check]**): we keep ``C_ab = X_ab − X_ba ≈ 2 Ω_a Ω_b ∇̃W``,
which is the slides' ``C_ab``; the momentum flux is ``P_a X_ab − P_b X_ba`` (= the slides'
``½(P_a C_ab − P_b C_ba)`` on a uniform lattice) and the upwind term uses ``|C_ab|``. The sign
was fixed by ``tests/test_operators.py::test_divergence_sign`` (it reproduces ``+DIV P``).

Ghosts: a ghost ``g`` copies a real source ``s`` through an orthogonal map ``T`` of the
reference position and a map ``S`` of vectors: ``X_g = T X_s + c``, ``v_g = S v_s``,
tensors ``A_g = S A_s Tᵀ``. A symmetry plane has ``S = T = R`` (the reflection), a
skew-symmetry plane ``S = −R``, and corners compose both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from solver.geometry import MeshBody, MeshError, mesh_particles, read_surface  # noqa: F401 (re-export)
from solver.kernels import SUPPORT, wendland_c2, wendland_c2_dr


def box_particles(lo, hi, dx, dim=3):
    """Cell-centred lattice filling the box ``[lo, hi]``.

    Parameters
    ----------
    lo, hi : sequence of float, length ``dim``
        Box corners (m). Each side must be a whole number of ``dx`` (to 1e-9 relative).
    dx : float
        Particle spacing (m).
    dim : {2, 3}

    Returns
    -------
    X : (N, 3) float64
        Reference positions (z = 0 in 2-D).
    volume : (N,) float64
        ``Δx^dim`` each.
    """
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    n = np.rint((hi - lo) / dx).astype(int)
    if np.any(n < 1) or np.any(np.abs(n * dx - (hi - lo)) > 1e-9 * np.maximum(1.0, hi - lo)):
        raise ValueError(f"box {lo}..{hi} is not a whole number of spacings dx={dx}")
    axes = [lo[i] + (np.arange(n[i]) + 0.5) * dx for i in range(dim)]
    grid = np.meshgrid(*axes, indexing="ij")
    X = np.zeros((int(np.prod(n)), 3))
    for i in range(dim):
        X[:, i] = grid[i].ravel()
    return X, np.full(X.shape[0], dx**dim)


@dataclass
class MirrorPlane:
    """A plane served by mirror ghosts: ``kind`` is ``'symmetry'`` or ``'skew'``."""

    point: np.ndarray
    normal: np.ndarray
    kind: str = "symmetry"


def make_ghosts(X, planes, radius):
    """Mirror ghosts of ``X`` across ``planes`` within ``radius`` of each (corners compose).

    Returns
    -------
    Xg : (G, 3) ghost reference positions
    src : (G,) int64 index of each ghost's real source
    T, S : (G, 3, 3) maps of positions and of vectors (see module docstring)
    """
    N = X.shape[0]
    allX = X.copy()
    src = np.arange(N)
    T = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
    S = T.copy()
    for pl in planes:
        n = np.asarray(pl.normal, float)
        n = n / np.linalg.norm(n)
        p0 = np.asarray(pl.point, float)
        R = np.eye(3) - 2.0 * np.outer(n, n)
        sign = 1.0 if pl.kind == "symmetry" else -1.0
        d = (allX - p0) @ n
        sel = np.abs(d) < radius
        newX = allX[sel] - 2.0 * d[sel, None] * n[None, :]
        allX = np.vstack([allX, newX])
        src = np.concatenate([src, src[sel]])
        T = np.concatenate([T, np.einsum("ij,gjk->gik", R, T[sel])])
        S = np.concatenate([S, sign * np.einsum("ij,gjk->gik", R, S[sel])])
    return allX[N:], src[N:], T[N:], S[N:]


@njit(nogil=True, cache=True)
def _cell_keys(Xall, lo, cell, ncell):
    n = Xall.shape[0]
    key = np.empty(n, np.int64)
    for i in range(n):
        c0 = min(max(int((Xall[i, 0] - lo[0]) / cell), 0), ncell[0] - 1)
        c1 = min(max(int((Xall[i, 1] - lo[1]) / cell), 0), ncell[1] - 1)
        c2 = min(max(int((Xall[i, 2] - lo[2]) / cell), 0), ncell[2] - 1)
        key[i] = (c0 * ncell[1] + c1) * ncell[2] + c2
    return key


@njit(parallel=True, nogil=True, cache=True)
def _neighbour_pass(Xall, n_real, order, start, lo, cell, ncell, radius, fill, counts, indptr, nbr):
    """One cell-list sweep: count neighbours into ``counts`` or (``fill``) write them to ``nbr``.

    Run twice (count, then fill into the CSR slots); a run-time flag is fine here, this is
    built once per scene, not a stage kernel.
    """
    r2 = radius * radius
    for a in prange(n_real):
        c0 = min(max(int((Xall[a, 0] - lo[0]) / cell), 0), ncell[0] - 1)
        c1 = min(max(int((Xall[a, 1] - lo[1]) / cell), 0), ncell[1] - 1)
        c2 = min(max(int((Xall[a, 2] - lo[2]) / cell), 0), ncell[2] - 1)
        k = indptr[a] if fill else 0
        for i0 in range(max(c0 - 1, 0), min(c0 + 2, ncell[0])):
            for i1 in range(max(c1 - 1, 0), min(c1 + 2, ncell[1])):
                for i2 in range(max(c2 - 1, 0), min(c2 + 2, ncell[2])):
                    key = (i0 * ncell[1] + i1) * ncell[2] + i2
                    for s in range(start[key], start[key + 1]):
                        b = order[s]
                        if b == a:
                            continue
                        d0 = Xall[b, 0] - Xall[a, 0]
                        d1 = Xall[b, 1] - Xall[a, 1]
                        d2 = Xall[b, 2] - Xall[a, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < r2:
                            if fill:
                                nbr[k] = b
                            k += 1
        if fill:
            # sorted neighbour order makes sums deterministic and memory access monotone
            nbr[indptr[a] : indptr[a + 1]].sort()
        else:
            counts[a] = k


def neighbour_search(Xall, n_real, radius):
    """Neighbours of the first ``n_real`` points among all of ``Xall`` within ``radius``.

    A cell list of cell size ``radius``; returns CSR arrays ``indptr (n_real+1,)`` and
    ``nbr (M,)`` (indices into ``Xall``, self excluded, ascending per particle).
    """
    Xall = np.ascontiguousarray(Xall, dtype=np.float64)
    lo = Xall.min(axis=0) - 1e-12
    span = Xall.max(axis=0) - lo
    ncell = np.maximum(1, np.ceil(span / radius).astype(np.int64))
    ncell = np.minimum(ncell, 1 << 20)
    key = _cell_keys(Xall, lo, float(radius), ncell)
    order = np.argsort(key, kind="stable").astype(np.int64)
    ncells_total = int(np.prod(ncell))
    start = np.searchsorted(key[order], np.arange(ncells_total + 1)).astype(np.int64)
    counts = np.zeros(n_real, np.int64)
    indptr = np.zeros(n_real + 1, np.int64)
    args = (Xall, n_real, order, start, lo, float(radius), ncell, float(radius))
    _neighbour_pass(*args, False, counts, indptr, np.empty(0, np.int64))
    np.cumsum(counts, out=indptr[1:])
    nbr = np.empty(indptr[-1], np.int64)
    _neighbour_pass(*args, True, counts, indptr, nbr)
    return indptr, nbr


@njit(parallel=True, nogil=True, cache=True)
def _kernel_sums(Xall, indptr, nbr, h, dim, wsum, gsum):
    n = indptr.shape[0] - 1
    for a in prange(n):
        w = wendland_c2(0.0, h, dim)
        g0 = g1 = g2 = 0.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            d0 = Xall[a, 0] - Xall[b, 0]
            d1 = Xall[a, 1] - Xall[b, 1]
            d2 = Xall[a, 2] - Xall[b, 2]
            r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            w += wendland_c2(r, h, dim)
            f = wendland_c2_dr(r, h, dim) / r
            g0 += f * d0
            g1 += f * d1
            g2 += f * d2
        wsum[a] = w
        gsum[a, 0] = g0
        gsum[a, 1] = g1
        gsum[a, 2] = g2


def kernel_sums(X, dx, dim, h_factor=1.3, planes=()):
    """Kernel sums ``Σ_b W_ab`` (self included) and ``Σ_b ∇W_b(X_a)`` over real particles and
    their mirror ghosts.

    Parameters
    ----------
    X : (N, 3) reference positions (m); dx (m); dim; h_factor ``h/Δx``; planes (`MirrorPlane`)

    Returns
    -------
    wsum : (N,) float64 (m^-dim)
    gsum : (N, 3) float64 (m^-dim-1), ``Σ_b W'(r_ab) (X_a − X_b)/r_ab``
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    h = h_factor * dx
    Xg, _, _, _ = make_ghosts(X, planes, SUPPORT * h)
    Xall = np.vstack([X, Xg]) if len(Xg) else X
    indptr, nbr = neighbour_search(Xall, X.shape[0], SUPPORT * h)
    wsum = np.empty(X.shape[0])
    gsum = np.empty((X.shape[0], 3))
    _kernel_sums(Xall, indptr, nbr, float(h), int(dim), wsum, gsum)
    return wsum, gsum


def shepard_volumes(X, dx, dim, h_factor=1.3, planes=()):
    """Shepard (kernel-sum) volumes, normalised on the lattice:

        Ω_a = S₀ / Σ_b W_ab,   S₀ = Δx^d Σ_b W(|X_a − X_b|) on the infinite lattice of
        spacing Δx (a number: the sum on the unit lattice with h = h_factor)

    so that interior particles of a regular lattice get ``Δx^d`` (to round-off) and denser
    or sparser neighbourhoods proportionally less or more. Near a free surface the kernel
    sum is truncated and the volumes come out too large (up to about 2× in a corner): scale
    them (e.g. to an enclosed volume) where that matters.

    Returns
    -------
    (N,) float64 volumes (m^dim).
    """
    wsum, _ = kernel_sums(X, dx, dim, h_factor, planes)
    return _lattice_kernel_sum(dim, h_factor) / wsum


def _lattice_kernel_sum(dim, h_factor):
    """``S₀``: ``Σ_b W(r_b, h_factor)`` (self included) at a node of the infinite unit lattice."""
    m = int(np.ceil(SUPPORT * h_factor)) + 1
    ax = np.arange(-m, m + 1, dtype=float)
    grid = np.stack(np.meshgrid(*([ax] * dim), indexing="ij"), axis=-1).reshape(-1, dim)
    r = np.linalg.norm(grid, axis=1)
    return float(sum(wendland_c2(float(ri), float(h_factor), dim) for ri in r))


@njit(parallel=True, nogil=True, cache=True)
def _correction(Xall, vol, indptr, nbr, h, dim, L):
    n = indptr.shape[0] - 1
    for a in prange(n):
        m00 = m01 = m02 = m10 = m11 = m12 = m20 = m21 = m22 = 0.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            d0 = Xall[b, 0] - Xall[a, 0]
            d1 = Xall[b, 1] - Xall[a, 1]
            d2 = Xall[b, 2] - Xall[a, 2]
            r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            w = vol[b] * wendland_c2_dr(r, h, dim) / r
            # ∇W_b(X_a) = W' (X_a − X_b)/r = −W' d / r
            g0 = -w * d0
            g1 = -w * d1
            g2 = -w * d2
            m00 += g0 * d0
            m01 += g0 * d1
            m02 += g0 * d2
            m10 += g1 * d0
            m11 += g1 * d1
            m12 += g1 * d2
            m20 += g2 * d0
            m21 += g2 * d1
            m22 += g2 * d2
        if dim == 2:
            det = m00 * m11 - m01 * m10
            L[a, 0, 0] = m11 / det
            L[a, 0, 1] = -m01 / det
            L[a, 1, 0] = -m10 / det
            L[a, 1, 1] = m00 / det
            L[a, 0, 2] = L[a, 1, 2] = L[a, 2, 0] = L[a, 2, 1] = 0.0
            L[a, 2, 2] = 1.0
        else:
            c00 = m11 * m22 - m12 * m21
            c01 = m12 * m20 - m10 * m22
            c02 = m10 * m21 - m11 * m20
            det = m00 * c00 + m01 * c01 + m02 * c02
            L[a, 0, 0] = c00 / det
            L[a, 1, 0] = c01 / det
            L[a, 2, 0] = c02 / det
            L[a, 0, 1] = (m02 * m21 - m01 * m22) / det
            L[a, 1, 1] = (m00 * m22 - m02 * m20) / det
            L[a, 2, 1] = (m01 * m20 - m00 * m21) / det
            L[a, 0, 2] = (m01 * m12 - m02 * m11) / det
            L[a, 1, 2] = (m02 * m10 - m00 * m12) / det
            L[a, 2, 2] = (m00 * m11 - m01 * m10) / det


@njit(inline="always", nogil=True, cache=True)
def pair_vector_one(a, b, k, Xall, vol, L, h, dim, Xab, Xba):
    """``X_ab = Ω_aΩ_b L_a ∇W_b(X_a)`` and ``X_ba = Ω_aΩ_b L_b ∇W_a(X_b)`` of slot ``k``."""
    d0 = Xall[b, 0] - Xall[a, 0]
    d1 = Xall[b, 1] - Xall[a, 1]
    d2 = Xall[b, 2] - Xall[a, 2]
    r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    w = vol[a] * vol[b] * wendland_c2_dr(r, h, dim) / r
    g0 = -w * d0  # Ω_a Ω_b ∇W_b(X_a)
    g1 = -w * d1
    g2 = -w * d2
    for i in range(3):
        Xab[k, i] = L[a, i, 0] * g0 + L[a, i, 1] * g1 + L[a, i, 2] * g2
        # ∇W_a(X_b) = −∇W_b(X_a)
        Xba[k, i] = -(L[b, i, 0] * g0 + L[b, i, 1] * g1 + L[b, i, 2] * g2)


@njit(parallel=True, nogil=True, cache=True)
def _pair_vectors(Xall, vol, L, indptr, nbr, h, dim, Xab, Xba):
    n = indptr.shape[0] - 1
    for a in prange(n):
        for k in range(indptr[a], indptr[a + 1]):
            pair_vector_one(a, nbr[k], k, Xall, vol, L, h, dim, Xab, Xba)


@njit(inline="always", nogil=True, cache=True)
def pair_normal_one(Xab, Xba, Cn, k):
    """``Cn[k] = (N_ab, |C_ab|)`` for slot ``k`` (zero for a zero pair)."""
    c0 = Xab[k, 0] - Xba[k, 0]
    c1 = Xab[k, 1] - Xba[k, 1]
    c2 = Xab[k, 2] - Xba[k, 2]
    cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    inv = 1.0 / cn if cn > 0.0 else 0.0
    Cn[k, 0] = c0 * inv
    Cn[k, 1] = c1 * inv
    Cn[k, 2] = c2 * inv
    Cn[k, 3] = cn


@njit(parallel=True, nogil=True, cache=True)
def pair_normals(Xab, Xba, Cn):
    """``Cn[k] = (N_ab, |C_ab|)`` with ``C_ab = X_ab − X_ba``: the upwind term's reference
    normal and weight, constant in time, made once with the pair vectors (the momentum pass
    reads them instead of a square root and three divisions per pair and stage)."""
    for k in prange(Xab.shape[0]):
        pair_normal_one(Xab, Xba, Cn, k)


@dataclass
class Reference:
    """Frozen reference configuration of a scene (all arrays float64 unless noted).

    Attributes
    ----------
    X : (N, 3) real particles' reference positions; ``volume (N,)``
    Xall : (N+G, 3) real then ghost positions; ``vol_all (N+G,)``
    ghost_src : (G,) int64; ``ghost_T``, ``ghost_S`` : (G, 3, 3)
    indptr, nbr : CSR neighbours of real particles (indices into ``Xall``)
    L : (N+G, 3, 3) correction matrices
    Xab, Xba : (M, 3) pair vectors per slot
    Cn : (M, 4) ``(N_ab, |C_ab|)`` per slot (`pair_normals`)
    A : (N, 3) boundary area vectors ``−Σ_b C_ab``
    h, dx, dim
    """

    X: np.ndarray
    volume: np.ndarray
    Xall: np.ndarray
    vol_all: np.ndarray
    ghost_src: np.ndarray
    ghost_T: np.ndarray
    ghost_S: np.ndarray
    indptr: np.ndarray
    nbr: np.ndarray
    L: np.ndarray
    Xab: np.ndarray
    Xba: np.ndarray
    A: np.ndarray
    h: float
    dx: float
    dim: int
    Cn: np.ndarray | None = None

    def __post_init__(self):
        if self.Cn is None:
            self.Cn = np.empty((self.Xab.shape[0], 4))
            pair_normals(self.Xab, self.Xba, self.Cn)

    @property
    def n(self) -> int:
        return self.X.shape[0]

    @property
    def n_pairs(self) -> int:
        return self.nbr.shape[0]


def build_reference(X, volume, dx, dim, h_factor=1.3, planes=()):
    """Build the frozen `Reference` for real particles ``X`` (N,3) with volumes ``volume``."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    volume = np.ascontiguousarray(volume, dtype=np.float64)
    h = h_factor * dx
    radius = SUPPORT * h
    Xg, src, T, S = make_ghosts(X, planes, radius)
    Xall = np.vstack([X, Xg]) if len(Xg) else X.copy()
    vol_all = np.concatenate([volume, volume[src]])
    N = X.shape[0]
    indptr, nbr = neighbour_search(Xall, N, radius)
    if np.any(np.diff(indptr) < dim):
        a = int(np.argmin(np.diff(indptr)))
        raise ValueError(f"particle {a} has too few neighbours for a corrected gradient")
    L = np.empty((Xall.shape[0], 3, 3))
    _correction(Xall, vol_all, indptr, nbr, float(h), int(dim), L)
    if len(src):
        # L_g = T L_s Tᵀ: the ghost's stencil is the mirror image of its source's
        L[N:] = np.einsum("gij,gjk,glk->gil", T, L[src], T)
    Xab = np.empty((nbr.shape[0], 3))
    Xba = np.empty((nbr.shape[0], 3))
    _pair_vectors(Xall, vol_all, L, indptr, nbr, float(h), int(dim), Xab, Xba)
    C = Xab - Xba
    A = -np.add.reduceat(C, indptr[:-1], axis=0) if nbr.size else np.zeros((N, 3))
    empty = np.diff(indptr) == 0
    A[empty] = 0.0
    return Reference(X, volume, Xall, vol_all, src.astype(np.int64), T, S, indptr, nbr, L,
                     Xab, Xba, A, float(h), float(dx), int(dim))
