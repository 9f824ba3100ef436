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
def _kernel_sums(Xall, indptr, nbr, h, dim, wsum, msum):
    """``Σ_b W_ab`` (self included) and ``Σ_b W_ab (X_b − X_a)`` per real particle."""
    n = indptr.shape[0] - 1
    for a in prange(n):
        w = wendland_c2(0.0, h, dim)
        m0 = m1 = m2 = 0.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            d0 = Xall[b, 0] - Xall[a, 0]
            d1 = Xall[b, 1] - Xall[a, 1]
            d2 = Xall[b, 2] - Xall[a, 2]
            wb = wendland_c2(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2), h, dim)
            w += wb
            m0 += wb * d0
            m1 += wb * d1
            m2 += wb * d2
        wsum[a] = w
        msum[a, 0] = m0
        msum[a, 1] = m1
        msum[a, 2] = m2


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
    #: factor (<= 1) on the CFL step: the free-face closure raises the upwind stiffness
    #: ``max_a Σ_b |C_ab| / Ω_a`` (`solver.boundary.faces.upwind_stiffness`) by this inverse
    dt_scale: float = 1.0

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


def build_reference(X, volume, dx, dim, h_factor=1.3, planes=(), close_faces=True,
                    consistent=None, interior=None, surface_area=None):
    """Build the frozen `Reference` for real particles ``X`` (N,3) with volumes ``volume``.

    ``close_faces``: on a lattice body, the pair vectors and volumes within a few ``h`` of
    its free faces get the summation-by-parts closure of `solver.boundary.faces` (second
    order at free surfaces, issue 13); ``volume`` itself is not changed. False keeps the
    kernel's pair vectors and the given volumes everywhere.

    ``consistent``: correct the pair vectors of an irregular set
    (`consistent_pair_vectors`) — ``None`` (default) does it when the particles are not on
    one lattice of spacing ``dx`` (`solver.boundary.faces.on_lattice`), so lattice scenes
    are left to the closure; ``True``/``False`` force it. ``interior`` (N,) bool overrides
    `interior_particles` (the particles where the divergence is made exact).

    ``surface_area`` (N, 3): the outward area vectors ``A_a = N_a dS_a`` of the particles
    that lie on the body's free surface (zero elsewhere), for an irregular set whose
    surface is known (the free disc's outer ring on its circle; `consistent_pair_vectors`
    then closes the divergence at the surface too: ``Σ_b C_ab = −A_a``). It implies
    ``consistent`` and needs ``Σ_a X_a ⊗ A_a = (Σ_a Ω_a) I`` (the discrete divergence
    theorem; else the constraints have no solution and a ValueError says so); (G2) holds on
    the surface particles too when the area vectors pass `surface_quadrature_is_cubic`.
    With mirror ``planes`` the area vectors of one part are given (the planes' images
    close the rest: the free sphere's octant, `solver.benchmarks.geometry_cases`)."""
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
    from solver.boundary.faces import close_free_faces, on_lattice, upwind_stiffness

    dt_scale = 1.0
    if surface_area is not None:
        surface_area = np.asarray(surface_area, float)
        if surface_area.shape != X.shape:
            raise ValueError(f"surface_area has shape {surface_area.shape}; expected {X.shape}")
        consistent = True
        # the rows fix the total volume at Σ_a X_a·A_a / d and need Σ_a A_a = 0: a surface
        # that is not closed, or encloses another volume than the particles', is refused
        mag = np.linalg.norm(surface_area, axis=1).sum()
        implied = float(np.einsum("ai,ai->", X, surface_area)) / dim
        total = surface_area.sum(axis=0)
        for pl in planes:
            # a mirror plane closes the surface along its normal (the image's area vectors
            # cancel that component), and a plane through the origin adds nothing to
            # Σ X·A; one elsewhere does, so the volume check is left to the residual check
            nrm = np.asarray(pl.normal, float) / np.linalg.norm(pl.normal)
            total = total - (total @ nrm) * nrm
        through_origin = all(abs(np.dot(pl.point, pl.normal)) <= 1e-12 * dx for pl in planes)
        if not mag > 0 or np.linalg.norm(total) > 1e-8 * mag:
            raise ValueError("surface_area: the area vectors do not sum to zero (|Σ A_a| = "
                             f"{np.linalg.norm(total):.3g}, Σ |A_a| = "
                             f"{mag:.3g}); they must close the surface")
        if through_origin and abs(implied - volume.sum()) > 0.05 * volume.sum():
            raise ValueError(f"surface_area: the area vectors enclose {implied:.6g} "
                             f"(Σ_a X_a·A_a / d), the particles' volumes sum to "
                             f"{volume.sum():.6g}; they must agree to 5 %")
    if consistent is None:
        consistent = not on_lattice(X, dx, dim)
    if consistent and nbr.size:
        # an irregular set: consistent pair vectors and volumes (its faces are not closed)
        if interior is None:
            interior = interior_particles(Xall, indptr, nbr, float(h), int(dim))
        stiff = upwind_stiffness(indptr, Xab, Xba, volume) if surface_area is not None else 0.0
        options = dict(CONSISTENT_OPTIONS)
        if surface_area is not None:
            options["surface_quadratic"] = surface_quadrature_is_cubic(X, surface_area, planes,
                                                                       dim)
        Xab, Xba, info = consistent_pair_vectors(Xall, vol_all, indptr, nbr, Xab, Xba, N,
                                                 int(dim), np.asarray(interior, bool), src, T,
                                                 area=surface_area, **options)
        if surface_area is not None and not info["residual_after"] <= 1e-8:
            raise ValueError("surface_area: the consistent pair vectors' constraints are not "
                             f"met (defect {info['residual_after']:.3g}); the area vectors "
                             "must satisfy Σ_a X_a ⊗ A_a = (Σ_a Ω_a) I")
        vol_all = info["volume"]
        volume = vol_all[:N].copy()
        if surface_area is not None:
            # the closed surface's pair vectors are larger (measured ×2.6 on the free disc's
            # outer ring): the CFL step follows the upwind stiffness, as for lattice faces
            dt_scale = min(1.0, stiff / upwind_stiffness(indptr, Xab, Xba, volume))
    elif close_faces:
        before = upwind_stiffness(indptr, Xab, Xba, volume)
        if close_free_faces(Xall, vol_all, indptr, nbr, N, src.astype(np.int64), T, Xab, Xba,
                            h, dx, dim).any():
            volume = vol_all[:N].copy()
            dt_scale = min(1.0, before / upwind_stiffness(indptr, Xab, Xba, volume))
    C = Xab - Xba
    A = -np.add.reduceat(C, indptr[:-1], axis=0) if nbr.size else np.zeros((N, 3))
    empty = np.diff(indptr) == 0
    A[empty] = 0.0
    return Reference(X, volume, Xall, vol_all, src.astype(np.int64), T, S, indptr, nbr, L,
                     Xab, Xba, A, float(h), float(dx), int(dim), dt_scale=float(dt_scale))


# --------------------------------------------------------------------------- irregular sets
#: A particle is "interior" (the divergence is made exact there, `consistent_pair_vectors`)
#: unless the kernel-weighted centroid of its neighbourhood is off by more than this many
#: ``h``: 0.215 on the first layer of a free surface of a lattice (0.16–0.27 with ±20 %
#: jitter), 0.008 on the second, at most 0.145 inside a ±20 % jittered set (h = 1.3 Δx,
#: measured). Only the first layer is told apart: deeper layers, whose supports are cut by
#: a thin cap, count as interior.
SURFACE_MOMENT = 0.155


CONSISTENT_OPTIONS = dict(quadratic=(True, False), volumes=True)



def surface_quadrature_is_cubic(X, area, planes=(), dim=3, tol=1e-8):
    """Whether the surface quadrature ``Σ_a A_a f(X_a)`` is a divergence theorem for cubics:
    there are volume moments ``m_g = Σ_a Ω_a X_a^g`` (``|g| ≤ 2``) with

        Σ_a A_a,i f(X_a) = Σ_a Ω_a ∂_i f(X_a)      for every monomial f of degree ≤ 3, every i.

    Why: (G2) on the surface particles makes the gradient exact for quadratic ``v`` there,
    (Z'), (D) make the divergence exact for linear ``P``; the pair structure's summation by
    parts ``Σ_a Ω_a P_a : Ḟ_a = −Σ_a v_a · f_a`` then demands the identity above for
    ``f = v · P e_i`` (cubic), which the area vectors alone must allow: else the constraints
    of `consistent_pair_vectors` have no solution (measured: the cube-sphere octant without
    its quartic weight correction, defect 0.7 % at R/Δx = 4). Points evenly spaced on a
    circle pass (their quadrature is exact for trigonometric polynomials of degree < m);
    a triangulated surface's vertex area vectors (the one-point rule per facet) pass only
    for linear ``f`` until corrected (`solver.geometry.surface_layer` does); where the test
    fails, (G2) is left to the interior particles (larger errors, order unmeasured in 3-D:
    the mesh sphere at R/Δx = 3, σ error 0.28 against 0.077, docs/benchmarks.md).

    With mirror ``planes`` the test runs on the set completed by their images (each subset
    of the planes composed once: exact for mutually orthogonal planes).

    Parameters
    ----------
    X : (N, 3) positions (m); area : (N, 3) area vectors (m², m in 2-D); planes : mirror
    planes; dim : 2 or 3; tol : relative residual of the least-squares fit counted as exact

    Returns
    -------
    bool
    """
    on = np.linalg.norm(area, axis=1) > 0
    Y, B = [np.asarray(X, float)[on]], [np.asarray(area, float)[on]]
    for pl in planes:
        n = np.asarray(pl.normal, float) / np.linalg.norm(pl.normal)
        p0 = np.asarray(pl.point, float)
        Y += [y - 2.0 * ((y - p0) @ n)[:, None] * n for y in Y]
        B += [b - 2.0 * (b @ n)[:, None] * n for b in B]
    Y, B = np.concatenate(Y), np.concatenate(B)
    w = np.linalg.norm(B, axis=1)
    c = (w[:, None] * Y).sum(axis=0) / w.sum()
    L = np.abs(Y - c).max()
    Y, B = (Y - c) / L, B / w.max()
    exps = [e for e in np.ndindex(*(4,) * dim) if sum(e) <= 3]
    moments = {e: k for k, e in enumerate(x for x in exps if sum(x) <= 2)}
    rows, rhs = [], []
    for e in exps:
        f = np.prod([Y[:, j] ** e[j] for j in range(dim)], axis=0)
        for i in range(dim):
            row = np.zeros(len(moments))
            if e[i] > 0:
                g = tuple(e[j] - (j == i) for j in range(dim))
                row[moments[g]] = e[i]
            rows.append(row)
            rhs.append(float(B[:, i] @ f))
    M, r = np.array(rows), np.array(rhs)
    sol = np.linalg.lstsq(M, r, rcond=None)[0]
    return bool(np.abs(M @ sol - r).max() <= tol * np.abs(r).max())


def interior_particles(Xall, indptr, nbr, h, dim):
    """``|Σ_b W_ab (X_b − X_a)| / (h Σ_b W_ab) ≤ SURFACE_MOMENT`` (self in the sum of W)."""
    N = indptr.shape[0] - 1
    wsum = np.empty(N)
    msum = np.empty((N, 3))
    _kernel_sums(Xall, indptr, nbr, float(h), int(dim), wsum, msum)
    return np.linalg.norm(msum, axis=1) / (h * wsum) <= SURFACE_MOMENT


def consistency_residuals(Xall, vol_all, indptr, nbr, Xab, Xba, N, dim):
    """Per real particle: ``Σ_b C_ab`` (N,3) and ``Σ_b (X_b − X_a) ⊗ X_ba + Ω_a I`` (N,3,3),
    the zeroth- and first-order defects of the momentum divergence (both vanish on the
    interior of a regular lattice)."""
    owner = np.repeat(np.arange(N), np.diff(indptr))
    C = Xab - Xba
    z = np.zeros((N, 3))
    np.add.at(z, owner, C)
    dX = Xall[nbr] - Xall[owner]
    D = np.zeros((N, 3, 3))
    np.add.at(D, owner, np.einsum("kj,ki->kij", dX, Xba))
    D[:, np.arange(dim), np.arange(dim)] += vol_all[:N, None]
    return z, D


def pair_partners(Xall, indptr, nbr, N, src, T, tol):
    """For each slot ``k`` (``a → b``), the slot ``p(k)`` whose ``X_ab`` is ``X_ba`` of ``k``, and
    the map ``Q_k`` between them: ``X_ba[k] = Q_k X_ab[p(k)]``.

    A real pair's partner is the reverse slot ``b → a`` (``Q = I``). A ghost ``g`` of source
    ``s`` (``X_g = T X_s + c``) is the image of a real pair: slot ``a → g`` has the partner
    ``s → h`` with ``X_h = Tᵀ (X_a − c)`` (the ghost of ``a`` that the same map sends to
    ``a``'s side) and ``Q = T``, because ``L_g = T L_s Tᵀ``. ``p = −1`` where no partner is
    found (a pair at the cut-off radius seen from one side only).

    Returns
    -------
    p : (M,) int64; Q : (M, 3, 3) float64
    """
    M = nbr.shape[0]
    NG = Xall.shape[0]
    owner = np.repeat(np.arange(N), np.diff(indptr))
    key = owner * NG + nbr  # ascending: owners in order, neighbours sorted per owner
    p = np.full(M, -1, np.int64)
    Q = np.broadcast_to(np.eye(3), (M, 3, 3)).copy()
    real = np.flatnonzero(nbr < N)
    want = nbr[real] * NG + owner[real]
    j = np.minimum(np.searchsorted(key, want), M - 1)
    ok = key[j] == want
    p[real[ok]] = j[ok]
    ghost = np.flatnonzero(nbr >= N)
    for k in ghost:
        g = nbr[k] - N
        s, Tg, a = src[g], T[g], owner[k]
        c = Xall[nbr[k]] - Tg @ Xall[s]
        Y = Tg.T @ (Xall[a] - c)
        lo, hi = indptr[s], indptr[s + 1]
        cand = np.flatnonzero((nbr[lo:hi] >= N)
                              & (np.abs(Xall[nbr[lo:hi]] - Y).max(axis=1) < tol))
        if cand.size == 1:
            p[k] = lo + cand[0]
            Q[k] = Tg
    return p, Q


def _solve_spd(A, r):
    """``A y = r`` for the sparse symmetric positive semi-definite ``A`` (consistent ``r``):
    sparse LU with a symmetric minimum-degree ordering, which fills in least among those
    tried (2-D, 256 particles: 0.28 s against 0.93 s for the default ordering, and 3.3 s for
    Jacobi-preconditioned conjugate gradients, which need thousands of iterations; 3-D, 512
    particles: 44 s against 177 s). Any null-space part of ``y`` is in the null space of
    ``Bᵀ`` and does not reach the corrections."""
    from scipy.sparse.linalg import splu

    return splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(r)


def _least_norm_redundant(A, B, w, r, steps=8):
    """``ε = W Bᵀ y`` with ``(B W Bᵀ) y = r`` when the rows of ``B`` are dependent (with a
    surface, the sums of (G), (D), (Z) over the body are tied by the divergence theorem, so
    ``A = B W Bᵀ`` is singular): the regularised ``(A + δ I) y = r`` refined on the residual
    (proximal-point iterations; each converges to the least-norm solution of the consistent
    system, the residual falling by about ``δ / λ_min`` per step), ``δ`` 1e-10 of ``A``'s
    largest diagonal entry."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    delta = 1e-10 * float(A.diagonal().max())
    lu = splu((A + delta * sp.identity(A.shape[0], format="csc")).tocsc(),
              permc_spec="MMD_AT_PLUS_A")
    sol = np.zeros(B.shape[1])
    scale = max(float(np.abs(r).max()), 1e-300)
    for _ in range(steps):
        res = r - B @ sol
        if np.abs(res).max() <= 1e-13 * scale:
            break
        sol += w * (B.T @ lu.solve(res))
    return sol


def consistent_pair_vectors(Xall, vol_all, indptr, nbr, Xab, Xba, N, dim, interior, src, T,
                            quadratic=(True, False), volumes=True, volume_weight=1.0,
                            area=None, surface_quadratic=True):
    """Consistent pair vectors and volumes for an irregular particle set: the gradient exact
    for quadratic fields and the momentum divergence exact for linear ones on the interior,
    with the pair structure that conserves momentum and energy.

    The corrected vectors are ``X'_ab = X_ab + ε_k`` per slot ``k`` (``a → b``) and
    ``X'_ba = X_ba + Q_k ε_p(k)`` with the partner slot of `pair_partners` (the reverse pair,
    or the mirror image of a ghost pair), so ``X'_ba`` of ``a → b`` is still ``X'_ab`` of
    ``b → a`` and ``C'_ab = X'_ab − X'_ba`` stays antisymmetric: momentum conservation, the
    energy identity ``Σ_a Ω_a P_a : Ḟ_a + Σ_a v_a · f_a = 0`` (summation by parts over the
    pairs) and with it the upwind entropy argument are unchanged, and mirror planes still
    see the mirror image of the body. With ``volumes`` the volumes are unknowns too,
    ``Ω'_a = Ω_a + δΩ_a`` with ``Σ_a δΩ_a = 0``. The corrections are the smallest
    (``Σ_k |ε_k|² / |C_k| + Σ_a δΩ_a² / (w Δx^(d+1))``) that satisfy, per particle ``a``,
    with ``ΔX = X_b − X_a``,

        (G)   Σ_b ΔX_j X'_ab,i = Ω'_a δ_ij               (every particle)
        (G2)  Σ_b ΔX_j ΔX_l X'_ab,i = 0                  (interior; ``quadratic[0]``)
        (Z)   Σ_b C'_ab = 0                              (interior)
        (D)   Σ_b ΔX_j X'_ba,i = −Ω'_a δ_ij              (interior)
        (D2)  Σ_b ΔX_j ΔX_l X'_ba,i = 0                  (interior; ``quadratic[1]``)

    (G), (G2) make ``Ḟ_a = Ω'_a⁻¹ Σ_b (v_b − v_a) ⊗ X'_ab`` exact for quadratic ``v`` (the
    strain, hence the stress, then converges at second order); (Z), (D) make
    ``Ω'_a⁻¹ Σ_b (P_a X'_ab − P_b X'_ba) = DIV P`` exact for linear ``P``. Why the volumes
    must move: with energy-conserving pairs, exact operators imply a quadrature
    ``Σ_a Ω_a f(X_a)`` exact for the products ``P : ∇v`` (summation by parts), which
    ``Ω = Δx^d`` on a jittered set is not; with fixed volumes the constraints conflict and
    the least-norm corrections grow to several times the pair vectors (measured: 9× with
    (G2), ±20 % jitter), with free volumes they stay below half of them and the volumes
    come out at 0.6–1.3 Δx^d. (D2) is off by default: with it the corrections are again
    large and the total volume drifts, and the measured orders do not need it
    (docs/benchmarks.md). On the interior of a regular lattice every row holds already
    (odd moments vanish by symmetry): ``ε = 0``, ``δΩ = 0``.

    A free surface with known area vectors (``area``, (N, 3): ``A_a = N_a dS_a``, outward
    normal times the particle's share of the surface, zero off it; the particles carrying
    them must lie ON the surface): (Z) and (D) then hold at every particle, (Z) as

        (Z')  Σ_b C'_ab = −A_a,

    and (G2) also on the surface particles (``surface_quadratic``). With ``P`` linear the
    momentum term is then ``Σ_b (P_a X'_ab − P_b X'_ba) = Ω'_a DIV P − P_a A_a``: the exact
    divergence minus the face penalty ``(P_a N_a) dS_a``, zero where the traction is, so the
    operator's truncation error is O(Δx) in every layer (the lattice closure of
    `solver.boundary.faces` does the same with face values extrapolated from cell centres).
    The total volume is then fixed by the rows (summing (G) − (D) over the body,
    ``d Σ_a Ω'_a = Σ_a X_a · A_a``, the discrete divergence theorem), which also makes
    rows dependent: `_least_norm_redundant` solves it. Energy: the pair structure above is
    kept, so the identity ``Σ_a Ω_a P_a : Ḟ_a + Σ_a v_a · f_a = 0`` holds as before — the
    face term is the self part ``−P_a A_a`` of ``Σ_b P_a X'_ab`` and does no work of its
    own; with no traction the ballistic energy changes only by the upwind term, whose
    first-order dissipation (a sum over pairs of ``|C'_ab|`` times a square) needs only
    ``C'_ab`` antisymmetric, so it is ``≥ 0`` as before (measured: the closed disc, 300
    steps, not one step rises). With the linear reconstruction of the jumps the sign is not
    guaranteed on irregular sets, with or without the surface rows (docs/benchmarks.md).

    Neighbours share unknowns, so ``B ε = r`` is solved at once: ``ε = W Bᵀ y`` with
    ``(B W Bᵀ) y = r`` (a sparse direct solve; ``ΔX`` scaled by the spacing).

    Parameters
    ----------
    Xall : (N+G, 3); vol_all : (N+G,); indptr (N+1,), nbr (M,) CSR; Xab, Xba : (M, 3)
    N, dim : real particles, dimension; interior : (N,) bool; src (G,), T (G,3,3) the ghosts
    quadratic : (bool, bool), impose (G2), (D2); volumes : correct the volumes too;
    volume_weight : ``w``, the price of a volume change against a pair-vector change
    area : (N, 3) or None, the surface area vectors (m in 2-D, m² in 3-D), see (Z')
    surface_quadratic : impose (G2) on the surface particles too (with ``area``)

    Returns
    -------
    Xab, Xba : (M, 3) corrected copies; info : dict: ``volume`` (N+G,) the volumes,
    ``residual_before``, ``residual_after`` (the largest defect of (Z), (D) on the interior
    relative to ``Ω^((d-1)/d)``, ``Ω``), ``unknowns``, ``rows``, ``unmatched`` (slots left
    as they were: no partner found)

    Reference: consistent integration weights by a least-norm correction, in the spirit of
    Chiu, Wang, Hu & Chen, IJNME 91 (2012) (variationally consistent integration) and of
    the finite-volume particle method (Teleaga & Struckmeier, 2008).
    """
    import scipy.sparse as sp

    d = dim
    M = nbr.shape[0]
    owner = np.repeat(np.arange(N), np.diff(indptr))
    ell = np.max(vol_all[:N]) ** (1.0 / dim)  # the spacing, for scaling rows
    part, Q = pair_partners(Xall, indptr, nbr, N, src, T, 1e-9 * ell)
    has = part >= 0
    has &= has[np.maximum(part, 0)]  # both sides of a pair, or neither
    slots = np.flatnonzero(has)
    col = np.full(M, -1, np.int64)
    col[slots] = np.arange(slots.size)
    dX = (Xall[nbr] - Xall[owner])[:, :d] / ell
    Qd = Q[:, :d, :d]
    pidx = np.maximum(part, 0)
    ia = np.flatnonzero(interior)
    if area is not None:
        # a free surface with known area vectors: (Z), (D) hold at every particle, (Z) with
        # the face term; (G2) also on the surface particles with ``surface_quadratic``
        area = np.asarray(area, float)
        ig = np.arange(N) if surface_quadratic else ia
        ia = np.arange(N)
    else:
        ig = ia
    first = [dX[:, j] for j in range(d)]
    second = [dX[:, j] * dX[:, l] for j in range(d) for l in range(j, d)]
    q_grad, q_div = (quadratic, quadratic) if isinstance(quadratic, bool) else quadratic
    eye = np.eye(d)
    vol = vol_all[:N] / ell**dim
    # families: (particles, features, direct coefficient, partner coefficient, target(a, f, i))
    # (the volume unknowns u_a = δΩ_a / Δx enter the diagonal rows of (G) and (D))
    fams = [(np.arange(N), first, 1.0, 0.0, lambda a, f, i: vol[a] * eye[f, i] * ell**(d - 1), -1.0),
            (ig, second if q_grad else [], 1.0, 0.0, None, 0.0),
            (ia, [np.ones(M)], 1.0, -1.0,
             None if area is None else (lambda a, f, i: -area[a, i]), 0.0),
            (ia, first, 0.0, 1.0, lambda a, f, i: -vol[a] * eye[f, i] * ell**(d - 1), 1.0),
            (ia, second if q_div else [], 0.0, 1.0, None, 0.0)]
    n_eps = slots.size * d
    n_vol = N if volumes else 0
    rows, cols, vals, rblocks = [], [], [], []
    nrow = 0
    for parts, feats, cd, cp, target, cv in fams:
        if not feats or not parts.size:
            continue
        rowof = np.full(N, -1, np.int64)
        rowof[parts] = np.arange(parts.size)
        ks = slots[rowof[owner[slots]] >= 0]
        base = rowof[owner[ks]] * (len(feats) * d)
        block = np.zeros((parts.size, len(feats), d))  # right-hand side: target − current
        for f, F in enumerate(feats):
            cur = np.zeros((N, d))
            np.add.at(cur, owner, F[:, None] * (cd * Xab[:, :d] + cp * Xba[:, :d]))
            block[:, f] = -cur[parts]
            for i in range(d):
                if target is not None:
                    block[:, f, i] += target(parts, f, i)
                r = nrow + base + f * d + i
                if cd:
                    rows.append(r)
                    cols.append(col[ks] * d + i)
                    vals.append(cd * F[ks])
                for m in range(d if cp else 0):
                    rows.append(r)
                    cols.append(col[pidx[ks]] * d + m)
                    vals.append(cp * F[ks] * Qd[ks, i, m])
                if cv and n_vol and f == i:
                    rows.append(nrow + np.arange(parts.size) * (len(feats) * d) + f * d + i)
                    cols.append(n_eps + parts)
                    vals.append(np.full(parts.size, cv))
        rblocks.append(block.reshape(-1))
        nrow += block.size
    if n_vol and area is None:  # the total volume is kept: Σ_a δΩ_a = 0
        # (with a surface it is implied: summing (G) − (D) over the body, Σ_a Ω'_a d =
        # Σ_a X_a · A_a, the discrete divergence theorem)
        rows.append(np.full(N, nrow))
        cols.append(n_eps + np.arange(N))
        vals.append(np.ones(N))
        rblocks.append(np.zeros(1))
        nrow += 1
    r = np.concatenate(rblocks)
    B = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(nrow, n_eps + n_vol))
    w = np.repeat(np.linalg.norm((Xab - Xba)[slots], axis=1), d)
    w = np.concatenate([w, np.full(n_vol, volume_weight * ell**(d - 1))])
    A = (B.multiply(w[None, :]).tocsr() @ B.T).tocsc()
    if area is None:
        y = _solve_spd(A, r)
        sol = w * (B.T @ y)
    else:
        sol = _least_norm_redundant(A, B, w, r)
    eps = np.zeros((M, 3))
    eps[slots, :d] = sol[:n_eps].reshape(-1, d)
    vol_new = vol_all.copy()
    if n_vol:
        vol_new[:N] += sol[n_eps:] * ell
        vol_new[N:] = vol_new[src]
    Xab2 = Xab + eps
    Xba2 = Xba + np.einsum("kij,kj->ki", Q, eps[pidx]) * has[:, None]
    z, D = consistency_residuals(Xall, vol_all, indptr, nbr, Xab, Xba, N, dim)
    z2, D2 = consistency_residuals(Xall, vol_new, indptr, nbr, Xab2, Xba2, N, dim)
    if area is not None:  # the defect of (Z) is against −A_a
        z, z2 = z + area, z2 + area
    area = vol_all[:N] ** ((dim - 1) / dim)

    def defect(z, D):
        if not ia.size:
            return 0.0
        return float(max(np.max(np.linalg.norm(z[ia], axis=1) / area[ia]),
                         np.max(np.abs(D[ia]).max(axis=(1, 2)) / vol_all[ia])))

    info = dict(residual_before=defect(z, D), residual_after=defect(z2, D2),
                unknowns=n_eps + n_vol, rows=nrow, unmatched=int(M - slots.size),
                volume=vol_new)
    return Xab2, Xba2, info
