"""Free-surface closure of the pair vectors: summation by parts with face values (issue 13).

Why. With ``Q`` the gradient matrix (``(Q v)_a = Σ_b X_ab (v_b − v_a)``, ``Ω_a`` the norm)
the momentum flux of the scheme is ``−Qᵀ P`` (the discrete energy identity
``Σ_a v_a·(−Qᵀ P)_a = −Σ_a Ω_a P_a : (Q v)_a / Ω_a`` holds for any pair vectors). Writing
``E = Q + Qᵀ``, the momentum operator is ``Ω⁻¹(Q P − E P)``: the strong (linearly exact)
divergence minus a boundary operator. With the kernel's pair vectors ``E`` spreads the
surface over the outer layers with alternating signs (``A_a = E 1``: −1.43, +0.35, +0.07 Δx
per layer at a lattice face), so ``Ω⁻¹ E P`` is not the face flux of ``P``: the momentum
operator's truncation error is O(1) in the outer layers, and the stress there converges at
first order (free strip, docs/method-decisions.md). Particles sit at cell centres: there is
no particle on the face to carry the face value.

What. Following generalized summation-by-parts operators with nodes off the boundary
(Fernández, Boom & Zingg, J. Comput. Phys. 266, 2014; Del Rey Fernández, Hicken & Zingg,
Comput. Fluids 95, 2014), the pair vectors and volumes of the particles within `BAND`
``h`` of a free face are replaced by the least-norm change that makes

    (c1)  X_ab + X_ba = E_ab            for every pair (a ≠ b),
    (c2)  Σ_b X_ab ⊗ (X_b − X_a) = Ω_a I (the gradient stays exact for linear fields),
    (c3)  Σ_b X_ab = −½ E_aa,
    E     = Rᵀ B R,   E_ab = Σ_f r_fa r_fb |A_f| N_f,

with ``f`` the faces of the lattice cells that have no neighbour cell (real or mirror
ghost), ``|A_f| N_f`` their area vectors and ``r_f`` the linear extrapolation of a
particle's value to its face along the normal (``(3/2, −1/2)`` on the particle and the one
behind it). The volumes ``Ω_a`` of the band particles are unknowns of the solve too (the
norm of a summation-by-parts operator is not uniform at a boundary); their sum is kept
(``Σ_a Ω_a`` is the exact integral of 1, and the solve keeps it to round-off: the
integration identity ``1ᵀ Q x = 1ᵀ Ω 1`` holds for the face quadrature). Then
``A_a = (E 1)_a = Σ_f r_fa |A_f| N_f`` (a traction ``t̄`` enters particle ``a`` as
``t̄ (N̄·A_a)``, i.e. ``Rᵀ B t̄``, unchanged code) and the momentum operator is
``Ω⁻¹[Q P + Rᵀ B (t̄ − (R P) N)]``: the linearly exact divergence plus a face penalty on
the mismatch between the extrapolated face traction and the prescribed one, whose
truncation error is O(Δx) in every layer.

Energy. The kernels are unchanged, so the semi-discrete energy identity holds as before:
``d/dt (K + Π) = Σ_f t̄_f·(R v)_f |A_f| − D`` (the traction's work at the extrapolated face
velocity) with ``D ≥ 0`` the upwind dissipation; for a free surface ``t̄ = 0`` and the
ballistic energy can only decay.

Where. Only particle sets on a lattice (cell-centred, spacing ``Δx``) are closed this way,
where faces follow from the lattice; other particle sets keep the kernel's pair vectors.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from functools import partial
from pathlib import Path

import numpy as np
from numba import njit, prange

#: the particles whose pair vectors and volumes may change: within BAND h of a face particle
BAND = 4.0
#: an accepted closure's normwise backward error (`backward_error`) may exceed the round-off
#: floor ``n eps`` of its rows (``n`` the most terms in a row, eps the double precision unit
#: roundoff; Higham, Thm. 7.1 and §3.1) by at most this factor, else nothing changes
#: (`solve_tolerance`). Measured: every converged closure is at 3e-20–1.3e-16 (below
#: ``n eps`` ≈ 1e-14: the rows' cancellation is mild), Craig's method where it stalls at
#: 1e-7 (the plate at H/20) and 5e-5 (H/40), an inconsistent system at 0.34 (taylor_bar at
#: R0/dx 2): the factor leaves room for the rounding a long iteration accumulates and
#: refuses the stalled and the inconsistent by 1e4 or more.
ROUNDOFF_MARGIN = 1e3
#: CG iterations without the residual halving after which the solve stops (round-off floor)
PATIENCE = 20000
#: a CG residual this many times its start means the system has no solution: stop there
DIVERGED = 1e4


def on_lattice(X, dx, dim, tol=1e-6):
    """Whether every point of ``X`` is a cell centre of one lattice of spacing ``dx`` (to
    ``tol Δx``): the closure here applies to those, `solver.reference`'s consistent pair
    vectors to the others."""
    q = (np.asarray(X)[:, :dim] - np.asarray(X)[0, :dim]) / dx
    return bool(np.all(np.abs(q - np.rint(q)) < tol))


def lattice_faces(X, Xall, n_real, dx, dim):
    """The free faces of a cell-centred lattice body.

    A face is a side of a particle's cell with no point of ``Xall`` (particles and mirror
    ghosts) across it. Returns ``(owner, inner, vec)``: the particle, the particle one
    spacing behind it along the inward normal (−1 if there is none among the real ones),
    and the face's area vector ``Δx^(d−1) N`` (outward), arrays of length F.
    """
    base = Xall[0, :dim]
    keys = np.rint((Xall[:, :dim] - base) / dx).astype(np.int64)
    index = {tuple(k): i for i, k in enumerate(keys)}
    owner, inner, vec = [], [], []
    for a in range(n_real):
        ka = keys[a]
        for ax in range(dim):
            for sgn in (-1, 1):
                kb = ka.copy()
                kb[ax] += sgn
                if tuple(kb) in index:
                    continue
                kb[ax] -= 2 * sgn
                b = index.get(tuple(kb), -1)
                owner.append(a)
                inner.append(b if 0 <= b < n_real else -1)
                v = np.zeros(3)
                v[ax] = sgn * dx ** (dim - 1)
                vec.append(v)
    return (np.asarray(owner, np.int64), np.asarray(inner, np.int64),
            np.asarray(vec, float).reshape(-1, 3))


@njit(parallel=True, nogil=True, cache=True)
def mate_slots(Xall, indptr, nbr, n_real, ghost_src, ghost_T, tol, mate, Tm):
    """Where each slot's ``X_ba`` lives: ``mate[k]`` the slot of ``b`` (real) or of the
    ghost's source ``s`` (the slot of the neighbour at ``X_s + Tᵀ(X_a − X_g)``), and
    ``Tm[k]`` the map (identity, or the ghost's ``T``): ``X_ba = Tm[k] X_ab[mate[k]]``.
    ``mate[k] = −1`` if none is found (a ghost whose source misses the image)."""
    n = indptr.shape[0] - 1
    for a in prange(n):
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            mate[k] = -1
            if b < n_real:
                for i in range(3):
                    for j in range(3):
                        Tm[k, i, j] = 1.0 if i == j else 0.0
                for m in range(indptr[b], indptr[b + 1]):
                    if nbr[m] == a:
                        mate[k] = m
                        break
                continue
            g = b - n_real
            s = ghost_src[g]
            for i in range(3):
                for j in range(3):
                    Tm[k, i, j] = ghost_T[g, i, j]
            e0 = Xall[a, 0] - Xall[b, 0]
            e1 = Xall[a, 1] - Xall[b, 1]
            e2 = Xall[a, 2] - Xall[b, 2]
            q0 = Tm[k, 0, 0] * e0 + Tm[k, 1, 0] * e1 + Tm[k, 2, 0] * e2
            q1 = Tm[k, 0, 1] * e0 + Tm[k, 1, 1] * e1 + Tm[k, 2, 1] * e2
            q2 = Tm[k, 0, 2] * e0 + Tm[k, 1, 2] * e1 + Tm[k, 2, 2] * e2
            for m in range(indptr[s], indptr[s + 1]):
                c = nbr[m]
                if (abs(Xall[c, 0] - Xall[s, 0] - q0) < tol and abs(Xall[c, 1] - Xall[s, 1] - q1) < tol
                        and abs(Xall[c, 2] - Xall[s, 2] - q2) < tol):
                    mate[k] = m
                    break


def _face_operator(owner, inner, vec, n_real):
    """``E = Rᵀ B R``: diagonal ``Ed`` (N,3) and off-diagonal entries as a dict
    ``(a, b) -> (3,)``; and the extrapolation weights ``(r_owner, r_inner)``."""
    Ed = np.zeros((n_real, 3))
    Eo = {}
    for a, b, v in zip(owner, inner, vec, strict=True):
        if b < 0:
            Ed[a] += v
            continue
        ra, rb = 1.5, -0.5
        Ed[a] += ra * ra * v
        Ed[b] += rb * rb * v
        Eo[(a, b)] = Eo.get((a, b), 0.0) + ra * rb * v
        Eo[(b, a)] = Eo.get((b, a), 0.0) + ra * rb * v
    return Ed, Eo


def upwind_stiffness(indptr, Xab, Xba, volume):
    """``max_a Σ_b |C_ab| / Ω_a`` (m-1): the upwind term's rate at particle ``a`` is
    ``c_p`` times this over 2, so the stable explicit step scales with its inverse. The
    closure raises it at edges and corners (3-D cube 1/Δx = 8: ×1.73; 2-D strip: ×1.10; a
    1 × 1 × 6 column 3 particles across: ×1.51, unstable at cfl 0.3 without the rescaling,
    tests/test_physics.py::test_twisting_column_stable)."""
    C = np.sqrt(np.sum((Xab - Xba) ** 2, axis=1))
    s = np.add.reduceat(C, indptr[:-1]) if C.size else np.zeros(volume.shape[0])
    s[np.diff(indptr) == 0] = 0.0
    return float(np.max(s / volume))


@njit(nogil=True, cache=True)
def _dot(u, w):
    """``u·w`` without BLAS (whose threads oversubscribe a loaded machine: 6 ms per dot of
    2e5 entries on 2 shared cores against 0.1 ms serial)."""
    s = 0.0
    for i in range(u.shape[0]):
        s += u[i] * w[i]
    return s


def _craig(C, b, tol, scale=None, maxiter=200000):
    """The least-norm solution of the consistent ``C x = b`` by CG on ``C Cᵀ y = b``,
    ``x = Cᵀ y`` (Craig's method), to ``|(C x − b) / scale|_∞ <= tol`` (``scale`` the rows'
    weights, default 1) or until that residual has not halved in `PATIENCE` iterations (the
    round-off floor)."""
    Ct = C.T.tocsr()
    inv = np.ones(C.shape[0]) if scale is None else 1.0 / scale
    x = np.zeros(C.shape[1])
    r = b.copy()
    p = Ct @ r
    rr = _dot(r, r)
    best, since = np.inf, 0
    first = np.abs(r * inv).max() if r.size else 0.0
    for _ in range(maxiter):
        res = np.abs(r * inv).max() if r.size else 0.0
        if res <= tol:
            break
        # at the round-off floor the residual stops falling: stop there (the caller checks it);
        # a residual grown by DIVERGED means an inconsistent system (no closure exists)
        best, since = (res, 0) if res < 0.5 * best else (best, since + 1)
        if since > PATIENCE or not res <= DIVERGED * first:  # (a NaN stops it too)
            break
        alpha = rr / _dot(p, p)
        x += alpha * p
        r -= alpha * (C @ p)
        rr_new = _dot(r, r)
        p = Ct @ r + (rr_new / rr) * p
        rr = rr_new
    return x


def _local_solutions(C1, b1, ncol):
    """Every solution of the rows ``C1 x = b1`` that couple small disjoint groups of columns,
    as ``x = p + N z``: ``p`` the least-norm solution (orthogonal to the null space, so
    ``|x|² = |p|² + |z|²``) and ``N`` (ncol, nz) sparse with orthonormal columns spanning
    the null space (the columns no row touches included, as unit vectors).

    The groups are the connected components of the columns through the rows; each is solved
    densely by an SVD (rank to 1e-10 of its largest singular value), groups of one shape
    together. Rows without entries are left out (their right-hand side is the caller's to
    check)."""
    import scipy.sparse as sp  # a cached closure (the common set-up) needs no scipy.sparse
    from scipy.sparse.csgraph import connected_components

    C1 = sp.csr_matrix(C1)
    C1.eliminate_zeros()
    pattern = (abs(C1).T @ abs(C1)).tocsr()
    pattern = pattern + sp.identity(ncol, format="csr")
    ngroup, label = connected_components(pattern, directed=False)
    rows = np.nonzero(np.diff(C1.indptr) > 0)[0]
    row_label = label[C1.indices[C1.indptr[rows]]]
    col_order = np.argsort(label, kind="stable")
    col_count = np.bincount(label, minlength=ngroup)
    col_start = np.concatenate([[0], np.cumsum(col_count)])
    col_pos = np.empty(ncol, np.int64)
    col_pos[col_order] = np.arange(ncol) - col_start[label[col_order]]
    row_order = rows[np.argsort(row_label, kind="stable")]
    row_count = np.bincount(row_label, minlength=ngroup)
    row_start = np.concatenate([[0], np.cumsum(row_count)])
    row_pos = np.empty(C1.shape[0], np.int64)
    lab_sorted = label[C1.indices[C1.indptr[row_order]]]
    row_pos[row_order] = np.arange(row_order.size) - row_start[lab_sorted]
    coo = C1.tocoo()
    p = np.zeros(ncol)
    n_rows, n_cols, n_vals = [], [], []
    nz = 0
    shapes = np.stack([row_count, col_count], axis=1)
    for m, n in np.unique(shapes, axis=0):
        groups = np.nonzero((row_count == m) & (col_count == n))[0]
        slot = np.full(ngroup, -1, np.int64)
        slot[groups] = np.arange(groups.size)
        cols = col_order[(col_start[groups][:, None] + np.arange(n)[None, :])]  # (G, n)
        if m == 0:  # untouched columns: all free
            V = np.broadcast_to(np.eye(n), (groups.size, n, n))
            rank = np.zeros(groups.size, np.int64)
        else:
            A = np.zeros((groups.size, m, n))
            bb = np.zeros((groups.size, m))
            sel = slot[label[coo.col]] >= 0
            g = slot[label[coo.col[sel]]]
            A[g, row_pos[coo.row[sel]], col_pos[coo.col[sel]]] = coo.data[sel]
            rr = row_order[(row_start[groups][:, None] + np.arange(m)[None, :])]
            bb[np.arange(groups.size)[:, None], row_pos[rr]] = b1[rr]
            U, S, Vt = np.linalg.svd(A, full_matrices=True)
            k = min(m, n)
            keep = S[:, :k] > 1e-10 * S[:, :1]
            rank = keep.sum(axis=1)
            coef = np.where(keep, np.einsum("gmk,gm->gk", U[:, :, :k], bb)
                            / np.where(keep, S[:, :k], 1.0), 0.0)
            p[cols] = np.einsum("gkn,gk->gn", Vt[:, :k, :], coef)
            V = np.transpose(Vt, (0, 2, 1))  # columns: right singular vectors
        free = np.arange(n)[None, :] >= rank[:, None]  # (G, n): null-space vectors
        gi, j = np.nonzero(free)
        zc = nz + np.arange(gi.size)
        nz += gi.size
        n_rows.append(cols[gi].ravel())
        n_cols.append(np.repeat(zc, n))
        n_vals.append(V[gi, :, j].ravel())
    N = sp.csr_matrix((np.concatenate(n_vals), (np.concatenate(n_rows), np.concatenate(n_cols))),
                      shape=(ncol, nz))
    return p, N


def _normal_direct(A, b, tol, scale=None, steps=8):
    """The least-norm solution of the consistent ``A z = b`` as ``z = Aᵀ y`` with
    ``(A Aᵀ) y = b`` factorised once (SuperLU, COLAMD ordering), then iterative refinement
    ``z ← z + Aᵀ (A Aᵀ)⁻¹ (b − A z)`` while ``|(b − A z) / scale|_∞`` falls (``scale`` the
    rows' weights as in `_craig`, default 1), up to ``steps`` times or to ``tol``. Every iterate lies in the range of ``Aᵀ``, so the limit is the least-norm
    solution (the one Craig's method converges to).

    Why: ``A Aᵀ`` is singular where rows are dependent (the closure's rows are: the sums of
    every band particle's (c3) rows and the antisymmetric part of its (c2) rows are fixed by
    the pair rows, d + d(d−1)/2 dependencies; the plate at H/20 has 3 pivots below 1e-12 of
    the largest and a spread of small ones), and CG on it then stalls far above round-off
    (the plate at H/20: the residual wanders between 1e-8 and 1e-6 of ``b`` for 3e4
    iterations); the factorisation does not iterate, and the refinement removes the
    error its tiny pivots leave (H/20: 1e-10 of ``b`` after the solve, 1e-15 after one
    step). Its fill is modest in 2-D (7.4e6 entries for the 21 504 rows of H/20) and large
    in 3-D, which keeps Craig's method. An exactly singular factor gets a shift of 1e-12
    (the rows are unit rows, so ``diag(A Aᵀ) = 1``), which the refinement removes from every
    component above it."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    A = sp.csr_matrix(A)
    G = (A @ A.T).tocsc()
    try:
        lu = sla.splu(G, permc_spec="COLAMD")
    except RuntimeError:  # an exactly zero pivot (dependent rows to the last bit)
        lu = sla.splu((G + 1e-12 * sp.identity(G.shape[0], format="csc")).tocsc(),
                      permc_spec="COLAMD")
    inv = np.ones(A.shape[0]) if scale is None else 1.0 / scale
    z = np.zeros(A.shape[1])
    r = np.asarray(b, float).copy()
    best = np.abs(r * inv).max() if r.size else 0.0
    for _ in range(steps):
        if best <= tol:
            break
        z_new = z + A.T @ lu.solve(r)
        r_new = b - A @ z_new
        res = np.abs(r_new * inv).max()
        if not res < best:  # refinement stopped gaining (or a NaN): keep the best iterate
            break
        z, r, best = z_new, r_new, res
    return z


def backward_error(C, x, b):
    """The normwise backward error of ``x`` for ``C x = b`` with the rows scaled to unit
    2-norm (``W``; an empty row keeps weight 1, so a nonzero right-hand side there counts):

        η = ‖W (C x − b)‖_∞ / (‖W C‖_∞ ‖x‖_∞ + ‖W b‖_∞)

    (Rigal & Gaches, J. ACM 14, 1967; Higham, *Accuracy and Stability of Numerical
    Algorithms*, 2nd ed., Thm. 7.1): ``x`` solves exactly a system whose matrix and
    right-hand side differ from ``W C`` and ``W b`` by at most the fraction ``η`` of their
    norms. A backward-stable solve leaves about (terms per row) × eps; the scaling makes it
    independent of the rows' units (the closure's (c2) rows are O(Δx^d), its (c1) and (c3)
    rows O(Δx^(d−1))). Why not the componentwise (Oettli–Prager) error: unknowns that are
    zero exactly come out as round-off (1e-20 against 1e-3), and a row ``x_a + x_b = 0``
    with ``x_a = 0`` then has componentwise error 1 although it is met to round-off.

    Parameters
    ----------
    C : scipy.sparse matrix, shape (m, n)
    x : ndarray, shape (n,)
    b : ndarray, shape (m,)

    Returns
    -------
    float
        η (dimensionless); NaN in ``x`` gives NaN, an empty system 0.
    """
    import scipy.sparse as sp

    C = sp.csr_matrix(C)
    if not C.shape[0]:
        return 0.0
    norm = np.sqrt(np.asarray(C.multiply(C).sum(axis=1)).ravel())
    w = np.divide(1.0, norm, out=np.ones_like(norm), where=norm > 0)
    r = np.abs(w * (C @ x - b)).max()
    rows = np.asarray(abs(sp.diags(w) @ C).sum(axis=1)).ravel().max()
    den = rows * np.abs(x).max(initial=0.0) + np.abs(w * b).max()
    if np.isnan(r) or np.isnan(den):
        return float("nan")
    return float(r / den) if den > 0 else (0.0 if r == 0 else float("inf"))


def solve_tolerance(C):
    """The largest backward error (`backward_error`) accepted for ``C x = b``:
    `ROUNDOFF_MARGIN` × ``n`` × eps with ``n`` the most nonzero entries in a row of ``C``
    (the round-off floor of one row's inner product, ``γ_n ≈ n eps``). Dimensionless; for
    the closure's systems 4.0e-12–4.7e-12 in 2-D (18–21 terms a row at h = 1.3 Δx) and
    1.2e-11–1.8e-11 in 3-D (54–81 terms)."""
    import scipy.sparse as sp

    C = sp.csr_matrix(C)
    n = int(np.diff(C.indptr).max(initial=1))
    return ROUNDOFF_MARGIN * max(n, 1) * np.finfo(float).eps


def least_norm(C, b, tol, local_rows=0, maxiter=200000, method="craig"):
    """The least-norm solution of the consistent system ``C x = b`` to
    ``|C x − b|_∞ <= tol`` (or the round-off floor; the caller checks the residual).

    The first ``local_rows`` rows couple only small disjoint groups of columns (the
    closure's pair rows (c1): a slot and its partner): they are solved exactly first,
    ``x = p + N z`` (`_local_solutions`, ``N`` orthonormal, ``p ⊥ N``), so the least-norm
    ``x`` is ``p + N z`` with ``z`` the least-norm solution of the other rows
    ``(C₂ N) z = b₂ − C₂ p``, solved by Craig's method (`_craig`) with unit rows. The
    same solution as Craig on the whole system, on a system with 8–15× fewer rows and far
    better conditioned (the pair rows were most of the rows and of the iterations).
    ``method="direct"`` solves those rows by a factorisation of their normal matrix
    instead (`_normal_direct`; for 2-D systems where Craig's method stalls)."""
    import scipy.sparse as sp

    if method not in ("craig", "direct"):
        raise ValueError(f"method={method!r}; allowed: 'craig', 'direct'")
    if local_rows == 0:
        if method == "direct":
            return _normal_direct(C, b, tol)
        return _craig(C, b, tol, maxiter=maxiter)
    C = sp.csr_matrix(C)
    p, N = _local_solutions(C[:local_rows], b[:local_rows], C.shape[1])
    C2 = (C[local_rows:] @ N).tocsr()
    r2 = b[local_rows:] - C[local_rows:] @ p
    norm = np.sqrt(np.asarray(C2.multiply(C2).sum(axis=1)).ravel())
    w = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 1e-12)
    # the residual is measured in the original rows' units (w the rescaling)
    solve = _normal_direct if method == "direct" else partial(_craig, maxiter=maxiter)
    z = solve(sp.diags(w) @ C2, w * r2, tol, scale=np.where(w > 0, w, 1.0))
    return p + N @ z


def cache_dir():
    """Where solved closures are kept: ``$SOLIDSPH_CACHE_DIR`` (an empty value: nowhere),
    else ``$XDG_CACHE_HOME/solidsph/closure`` (default ``~/.cache``).

    Why a cache: the least-norm solve costs seconds (CG, 2e3–2e4 iterations; a sparse
    direct factorisation fills in badly in 3-D), while its result depends only on its
    inputs, so a second build of the same body (every workbench reset, every test of the
    same preset) reads it back bit-identically."""
    d = os.environ.get("SOLIDSPH_CACHE_DIR")
    if d is not None:
        return Path(d) if d else None
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "solidsph" / "closure"


def _cache_key(arrays, scalars):
    """SHA-256 of this module's source, numpy's and scipy's versions and every input."""
    import scipy

    k = hashlib.sha256(Path(__file__).read_bytes())
    k.update(f"{np.__version__} {scipy.__version__} {scalars!r}".encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        k.update(f"{a.dtype.str}{a.shape}".encode())
        k.update(a.tobytes())
    return k.hexdigest()


def _cache_load(path, Xab, Xba, vol_all, n_real):
    """The cached ``changed`` mask, the arrays updated in place; None if absent/unreadable."""
    try:
        with np.load(path) as z:
            ok = (z["Xab"].shape == Xab.shape and z["Xba"].shape == Xba.shape
                  and z["vol_all"].shape == vol_all.shape and z["changed"].shape == (n_real,))
            if not ok:
                return None
            Xab[:], Xba[:], vol_all[:] = z["Xab"], z["Xba"], z["vol_all"]
            if str(z["warning"]):
                warnings.warn(str(z["warning"]), RuntimeWarning, stacklevel=4)
            return z["changed"].copy()
    except Exception:  # absent, partial or foreign file: solve again
        return None


def _cache_store(path, Xab, Xba, vol_all, changed, warning):
    """Write atomically (a partial file is never read); a failure only costs the next solve."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, Xab=Xab, Xba=Xba, vol_all=vol_all, changed=changed,
                     warning=np.array(warning))
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except (OSError, UnboundLocalError):
            pass


def close_free_faces(Xall, vol_all, indptr, nbr, n_real, src, T, Xab, Xba, h, dx, dim):
    """Apply the closure (module docstring) in place to ``Xab``, ``Xba`` (M,3) and the
    volumes ``vol_all`` (N+G,). Returns the (N,) mask of the particles whose volumes or pair
    vectors may have changed (all False when the body has no free face or is not on a
    lattice). Solved closures are read back from `cache_dir` when the inputs are the same."""
    where = cache_dir()
    if where is None or n_real == 0:
        return _close_free_faces(Xall, vol_all, indptr, nbr, n_real, src, T, Xab, Xba, h, dx,
                                 dim)
    key = _cache_key((Xall, vol_all, indptr, nbr, src, T, Xab, Xba),
                     (int(n_real), float(h), float(dx), int(dim)))
    path = where / f"{key}.npz"
    changed = _cache_load(path, Xab, Xba, vol_all, n_real)
    if changed is not None:
        return changed
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        changed = _close_free_faces(Xall, vol_all, indptr, nbr, n_real, src, T, Xab, Xba, h,
                                    dx, dim)
    message = ""
    for w in caught:  # re-issued as they came; the closure's own one is stored with the result
        if issubclass(w.category, RuntimeWarning) and "free-face closure" in str(w.message):
            message = str(w.message)
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    _cache_store(path, Xab, Xba, vol_all, changed, message)
    return changed


def _close_free_faces(Xall, vol_all, indptr, nbr, n_real, src, T, Xab, Xba, h, dx, dim):
    """The closure's solve (`close_free_faces` without the cache)."""
    import scipy.sparse as sp

    changed = np.zeros(n_real, bool)
    X = Xall[:n_real]
    if n_real == 0 or not on_lattice(Xall, dx, dim):
        return changed
    owner, inner, vec = lattice_faces(X, Xall, n_real, dx, dim)
    if owner.size == 0:
        return changed
    M = nbr.shape[0]
    mate = np.empty(M, np.int64)
    Tm = np.empty((M, 3, 3))
    mate_slots(Xall, indptr, nbr, n_real, src, T, 1e-6 * dx, mate, Tm)
    if np.any(mate < 0):
        return changed
    face_p = np.unique(np.concatenate([owner, inner[inner >= 0]]))
    # band: within BAND h of a face particle (a lattice distance test on the face keys)
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(X[face_p, :dim]).query(X[:, :dim])
    band = dist < BAND * h
    slot_owner = np.repeat(np.arange(n_real), np.diff(indptr))
    Ed, Eo = _face_operator(owner, inner, vec, n_real)
    # unknowns: d components of every slot owned by a band particle, then the band volumes
    slot_free = band[slot_owner]
    slot_col = np.full(M, -1, np.int64)
    slot_col[slot_free] = np.arange(int(slot_free.sum()))
    nsl = int(slot_free.sum())
    vol_col = np.full(n_real, -1, np.int64)
    vol_col[band] = d_cols = nsl * dim + np.arange(int(band.sum()))
    ncol = nsl * dim + d_cols.size
    rows, cols, vals, rhs = [], [], [], []
    r = 0
    y0 = Xab[:, :dim]
    # (c1): slots touching the band (own or mate's slot free)
    touch = np.nonzero(slot_free | slot_free[mate])[0]
    for k in touch:
        a, b = slot_owner[k], nbr[k]
        Eab = Eo.get((a, b)) if b < n_real else None
        m = mate[k]
        for i in range(dim):
            target = 0.0 if Eab is None else Eab[i]
            if slot_col[k] >= 0:
                rows.append(r), cols.append(slot_col[k] * dim + i), vals.append(1.0)
            else:
                target -= y0[k, i]
            for j in range(dim):
                t = Tm[k, i, j]
                if t == 0.0:
                    continue
                if slot_col[m] >= 0:
                    rows.append(r), cols.append(slot_col[m] * dim + j), vals.append(t)
                else:
                    target -= t * y0[m, j]
            rhs.append(target)
            r += 1
    r1 = r  # the pair rows: each couples a slot with its partner only (least_norm's local rows)
    # (c2), (c3) of the band particles (their slots are all unknowns)
    scale = dx ** (dim - 1)
    for a in np.nonzero(band)[0]:
        ks = np.arange(indptr[a], indptr[a + 1])
        D = Xall[nbr[ks]] - Xall[a]
        for i in range(dim):
            for l in range(dim):
                for k, dl in zip(ks, D[:, l], strict=True):
                    rows.append(r), cols.append(slot_col[k] * dim + i), vals.append(dl)
                if i == l:  # unknown Ω_a / Δx^(d−1): its column is O(Δx^(d−1)) like the others
                    rows.append(r), cols.append(vol_col[a]), vals.append(-scale)
                rhs.append(0.0)
                r += 1
        for i in range(dim):
            for k in ks:
                rows.append(r), cols.append(slot_col[k] * dim + i), vals.append(1.0)
            rhs.append(-0.5 * Ed[a, i])
            r += 1
    C = sp.csr_matrix((vals, (rows, cols)), shape=(r, ncol))
    x0 = np.concatenate([y0[slot_free].ravel(), vol_all[:n_real][band] / scale])
    rhs = np.asarray(rhs)
    res = rhs - C @ x0
    # unit rows: the same solution set and least-norm solution, a better-conditioned C Cᵀ
    # (a row is empty where a particle's slot to its own mirror ghost maps onto itself: the
    # component along the plane's normal is then 0 = 0)
    norm = np.sqrt(np.asarray(C.multiply(C).sum(axis=1)).ravel())
    w = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
    Cw, bw, tol = sp.diags(w) @ C, w * res, 1e-15 * np.abs(w * rhs).max()
    x = x0 + least_norm(Cw, bw, tol, local_rows=r1)
    eta, accept = backward_error(C, x, rhs), solve_tolerance(C)
    if not eta <= accept and dim == 2:
        # Craig's method stalled (the plate at H/20 and H/40: backward error 1e-7, 5e-5); in
        # 2-D the normal matrix factorises cheaply (`_normal_direct`). Only then: a system
        # Craig's method solves keeps its solution bit for bit
        x = x0 + least_norm(Cw, bw, tol, local_rows=r1, method="direct")
        eta = backward_error(C, x, rhs)
    if not eta <= accept:
        err = np.abs(C @ x - rhs).max()
        warnings.warn(f"free-face closure: constraints not met (backward error {eta:.3g}, "
                      f"accepted up to {accept:.3g}; residual {err:.3g}); the kernel's pair "
                      "vectors are kept", RuntimeWarning, stacklevel=3)
        return changed
    Xab[slot_free, :dim] = x[: nsl * dim].reshape(nsl, dim)
    Xba[:] = np.einsum("kij,kj->ki", Tm, Xab[mate])
    vol_all[:n_real][band] = x[nsl * dim:] * scale
    vol_all[n_real:] = vol_all[:n_real][src]
    changed[band] = True
    return changed
