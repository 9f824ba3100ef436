"""Tests for solver.kernels and solver.reference: the kernel, neighbour search, corrected
gradients, mirror ghosts and boundary area vectors (method.md §3).

Small point sets only (2-D 8x8..16x16, 3-D up to 12³), each reference built once per module.
"""

import math

import numpy as np
import pytest
from numba import njit

from solver.kernels import SUPPORT, wendland_c2, wendland_c2_dr
from solver.reference import MirrorPlane, box_particles, build_reference, neighbour_search

H_FACTOR = 1.3


# ----------------------------------------------------------------------------- kernel


@njit(cache=True)
def _lattice_sum(h, dim, m):
    """Midpoint-rule integral of W over the cube [-2h, 2h]^dim with m cells per side."""
    s = 2.0 * h
    d = 2.0 * s / m
    acc = 0.0
    if dim == 2:
        for i in range(m):
            x = -s + (i + 0.5) * d
            for j in range(m):
                y = -s + (j + 0.5) * d
                acc += wendland_c2(math.sqrt(x * x + y * y), h, 2)
        return acc * d * d
    for i in range(m):
        x = -s + (i + 0.5) * d
        for j in range(m):
            y = -s + (j + 0.5) * d
            for k in range(m):
                z = -s + (k + 0.5) * d
                acc += wendland_c2(math.sqrt(x * x + y * y + z * z), h, 3)
    return acc * d * d * d


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("h", [1.0, 0.037])
def test_wendland_normalisation_radial(dim, h):
    # radial integral ∫_0^{2h} W(r) S_d(r) dr, S_2 = 2πr, S_3 = 4πr²; the integrand is a
    # polynomial of degree <= 7 in r, so 16-point Gauss–Legendre is exact to round-off
    xg, wg = np.polynomial.legendre.leggauss(16)
    r = h * (xg + 1.0)  # maps [-1, 1] to [0, 2h]
    w = h * wg
    surf = 2 * np.pi * r if dim == 2 else 4 * np.pi * r**2
    total = sum(wi * si * wendland_c2(ri, h, dim) for ri, wi, si in zip(r, w, surf, strict=True))
    assert total == pytest.approx(1.0, abs=1e-13)


@pytest.mark.parametrize("dim, m", [(2, 400), (3, 120)])
def test_wendland_normalisation_cartesian(dim, m):
    # independent of the radial formula: a fine Cartesian midpoint sum (Δ = h/100 in 2-D,
    # h/30 in 3-D). For a smooth compactly supported integrand the lattice sum converges
    # very fast: measured errors -2.6e-12 (2-D) and -2.4e-11 (3-D). 1e-9 leaves a 40x
    # margin; a wrong α_d (e.g. 5/(4π) for 7/(4π), or the 2-D constant in 3-D) is O(1).
    assert _lattice_sum(1.0, dim, m) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("dim", [2, 3])
def test_wendland_derivative(dim):
    h = 0.8
    step = 1e-6 * h
    for r in np.linspace(0.01 * h, 1.99 * h, 57):
        fd = (wendland_c2(r + step, h, dim) - wendland_c2(r - step, h, dim)) / (2 * step)
        # central difference: O(step² W''') ~ 1e-12 relative; round-off eps W/step ~ 1e-10
        assert wendland_c2_dr(r, h, dim) == pytest.approx(fd, rel=1e-6, abs=1e-8)
    assert wendland_c2_dr(0.0, h, dim) == 0.0
    # compact support: zero at and beyond 2h, and the value tends to zero at 2h
    assert wendland_c2(2.0 * h, h, dim) == 0.0 and wendland_c2_dr(2.0 * h, h, dim) == 0.0
    assert wendland_c2(3.0 * h, h, dim) == 0.0
    assert wendland_c2(2.0 * h * (1 - 1e-6), h, dim) < 1e-20
    assert SUPPORT == 2.0


# ----------------------------------------------------------------------------- neighbours


def _brute_force(Xall, n_real, radius):
    d2 = ((Xall[:n_real, None, :] - Xall[None, :, :]) ** 2).sum(-1)
    out = []
    for a in range(n_real):
        nb = np.nonzero(d2[a] < radius * radius)[0]
        out.append(nb[nb != a])
    return out


def _check_csr(Xall, n_real, radius):
    indptr, nbr = neighbour_search(Xall, n_real, radius)
    assert indptr.shape == (n_real + 1,)
    assert indptr[0] == 0 and indptr[-1] == nbr.shape[0]
    expected = _brute_force(Xall, n_real, radius)
    for a in range(n_real):
        got = nbr[indptr[a] : indptr[a + 1]]
        np.testing.assert_array_equal(got, expected[a])  # same set, ascending, no self
    return indptr, nbr


def test_neighbours_random_points_with_extra_points():
    rng = np.random.default_rng(1)
    Xall = rng.uniform(-0.3, 1.7, size=(400, 3))
    # the first 250 are "real"; the rest only appear as neighbours (like ghosts)
    indptr, _ = _check_csr(Xall, 250, 0.31)
    assert np.diff(indptr).mean() > 5  # the test is not vacuous


def test_neighbours_random_points_2d():
    rng = np.random.default_rng(2)
    Xall = np.zeros((300, 3))
    Xall[:, :2] = rng.uniform(0.0, 1.0, size=(300, 2))
    indptr, _ = _check_csr(Xall, 300, 0.13)
    assert np.diff(indptr).mean() > 5


def test_neighbours_jittered_lattice():
    rng = np.random.default_rng(3)
    dx = 0.1
    X, _ = box_particles([0, 0, 0], [1.0, 0.8, 0.6], dx, 3)
    X = X + rng.uniform(-0.2, 0.2, size=X.shape) * dx
    indptr, _ = _check_csr(X, X.shape[0], SUPPORT * H_FACTOR * dx)
    # interior count of a lattice with radius 2.6 dx is 4/3 π 2.6³ ≈ 74
    assert np.diff(indptr).max() > 50


# ----------------------------------------------------------------------------- references


def _faces(dim, lo=0.0, hi=1.0):
    out = []
    for i in range(dim):
        for s, v in ((-1.0, lo), (1.0, hi)):
            n = np.zeros(3)
            n[i] = s
            p = np.zeros(3)
            p[i] = v
            out.append((p, n))
    return out


def _box_ref(dim, n, planes=(), lo=0.0, hi=1.0, close_faces=True):
    dx = (hi - lo) / n
    X, V = box_particles([lo] * dim, [hi] * dim, dx, dim)
    return build_reference(X, V, dx, dim, H_FACTOR, planes, close_faces=close_faces)


@pytest.fixture(scope="module")
def ref2():
    return _box_ref(2, 16)


@pytest.fixture(scope="module")
def ref3():
    return _box_ref(3, 12)


def _gradient(ref, f_all):
    """(1/Ω_a) Σ_b (f_b − f_a) Xab[k] for a scalar (N+G,) or vector (N+G, 3) field."""
    N = ref.n
    rows = np.repeat(np.arange(N), np.diff(ref.indptr))
    df = f_all[ref.nbr] - f_all[rows]
    if df.ndim == 1:
        G = np.add.reduceat(df[:, None] * ref.Xab, ref.indptr[:-1], axis=0)
    else:
        G = np.add.reduceat(np.einsum("ki,kj->kij", df, ref.Xab), ref.indptr[:-1], axis=0)
    return G / (ref.volume[:, None] if G.ndim == 2 else ref.volume[:, None, None])


@pytest.mark.parametrize("dim", [2, 3])
def test_corrected_gradient_exact_for_linear_field(dim, ref2, ref3):
    ref = ref2 if dim == 2 else ref3
    g = np.array([0.7, -1.3, 0.4]) if dim == 3 else np.array([0.7, -1.3, 0.0])
    f = ref.Xall @ g + 2.5
    G = _gradient(ref, f)
    # exact for every particle, boundary ones included: round-off only (|g| ~ 1, values
    # ~ 1, sums of ~70 terms of size |∇W| Ω ~ 1/dx): 1e-11 absolute
    np.testing.assert_allclose(G, np.broadcast_to(g, G.shape), atol=1e-11)


def test_corrected_gradient_exact_on_jittered_points():
    # the correction makes the gradient exact for linear fields on any point set
    rng = np.random.default_rng(5)
    dx = 1.0 / 8
    X, V = box_particles([0, 0, 0], [1, 1, 1], dx, 3)
    X = X + rng.uniform(-0.25, 0.25, size=X.shape) * dx
    ref = build_reference(X, V, dx, 3, H_FACTOR)
    Gt = rng.standard_normal((3, 3))
    u = ref.Xall @ Gt.T
    np.testing.assert_allclose(_gradient(ref, u), np.broadcast_to(Gt, (ref.n, 3, 3)), atol=1e-10)


def _ghost_values(ref, f_real, vector):
    if vector:
        return np.vstack([f_real, np.einsum("gij,gj->gi", ref.ghost_S, f_real[ref.ghost_src])])
    return np.concatenate([f_real, f_real[ref.ghost_src]])


@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_exact_next_to_symmetry_plane(dim):
    # symmetry plane at x = 0: a scalar field even in x and linear (f = c + g_y y + g_z z) and
    # a vector field v = G X with G commuting with the reflection (G_xy = G_yx = G_xz = G_zx = 0)
    # are linear on the completed (real + mirror) stencil, so the gradient must be exact
    # for the particles next to the plane too. Round-off bound as above.
    plane = MirrorPlane(np.zeros(3), np.array([1.0, 0.0, 0.0]), "symmetry")
    ref = _box_ref(dim, 10 if dim == 2 else 8, planes=[plane])
    assert ref.ghost_src.size > 0
    X = ref.X
    gs = np.array([0.0, -0.8, 0.5 if dim == 3 else 0.0])
    f = _ghost_values(ref, X @ gs + 1.0, vector=False)
    # the mirrored values are the field evaluated at the ghost positions (parity is even)
    np.testing.assert_allclose(f, ref.Xall @ gs + 1.0, atol=1e-14)
    np.testing.assert_allclose(_gradient(ref, f), np.broadcast_to(gs, (ref.n, 3)), atol=1e-11)
    G = np.array([[0.3, 0.0, 0.0], [0.0, -0.5, 0.2], [0.0, 0.7, 0.1]])
    if dim == 2:
        G[2, :] = G[:, 2] = 0.0
    v = _ghost_values(ref, X @ G.T, vector=True)
    np.testing.assert_allclose(v, ref.Xall @ G.T, atol=1e-14)
    np.testing.assert_allclose(_gradient(ref, v), np.broadcast_to(G, (ref.n, 3, 3)), atol=1e-11)


def test_gradient_exact_next_to_skew_symmetry_plane():
    # skew plane at x = 1 (S = −R): the linear field consistent with it is
    # v = (c + a y + b z, p (x − 1), q (x − 1)) (zero tangential velocity on the plane)
    plane = MirrorPlane(np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), "skew")
    ref = _box_ref(3, 8, planes=[plane])
    a, b, c, p, q = 0.4, -0.6, 0.9, 1.1, -0.3

    def field(X):
        return np.stack([c + a * X[:, 1] + b * X[:, 2], p * (X[:, 0] - 1), q * (X[:, 0] - 1)], axis=1)

    v = _ghost_values(ref, field(ref.X), vector=True)
    np.testing.assert_allclose(v, field(ref.Xall), atol=1e-14)
    G = np.array([[0.0, a, b], [p, 0.0, 0.0], [q, 0.0, 0.0]])
    np.testing.assert_allclose(_gradient(ref, v), np.broadcast_to(G, (ref.n, 3, 3)), atol=1e-11)


@pytest.mark.parametrize("dim, expected", [(2, 1.02678), (3, 1.02156)])
def test_lattice_correction_interior(dim, expected, ref2, ref3):
    # On the uniform lattice the kernel-gradient moment falls short of the identity by the
    # kernel sum deficit, so L = l I with l ≈ 1.027 (2-D, as in method.md's prototype) and
    # 1.0216 (3-D) at h = 1.3 dx. Exactly isotropic by lattice symmetry (round-off 1e-15).
    ref = ref2 if dim == 2 else ref3
    d = np.min(np.minimum(ref.X[:, :dim], 1 - ref.X[:, :dim]), axis=1) / ref.dx
    interior = d > SUPPORT * H_FACTOR  # complete stencil
    assert interior.sum() > 0
    Lin = ref.L[: ref.n][interior]
    eye = np.eye(3)
    if dim == 2:
        eye[2, 2] = 1.0 / expected  # the 2-D L keeps L33 = 1
    np.testing.assert_allclose(Lin, np.broadcast_to(expected * eye, Lin.shape), atol=1e-5)
    # isotropic to round-off
    l = Lin[:, 0, 0]
    assert np.ptp(l) < 1e-13
    off = Lin.copy()
    for i in range(dim):
        off[:, i, i] = 0.0
    assert np.abs(off[:, :dim, :dim]).max() < 1e-13
    # boundary particles have a different (anisotropic) correction
    assert np.abs(ref.L[: ref.n][~interior][:, 0, 0] - expected).max() > 1e-2


@pytest.mark.parametrize("dim", [2, 3])
def test_area_vectors_sum_to_faces(dim, ref2, ref3):
    ref = ref2 if dim == 2 else ref3
    A = ref.A
    X = ref.X
    area = 1.0  # unit box: each face has unit area (unit length per unit thickness in 2-D)
    scale = np.abs(A).max()
    # closed body: Σ_a A_a = 0 (antisymmetry of C_ab), to round-off
    assert np.abs(A.sum(axis=0)).max() < 1e-13 * scale * ref.n
    reach = 2 * SUPPORT * ref.h  # A_a is non-zero up to two support radii from the surface
    for p, nrm in _faces(dim):
        depth = (p - X) @ nrm  # >= 0 inside
        # half of the box on that face's side
        half = depth < 0.5
        s = A[half].sum(axis=0)
        np.testing.assert_allclose(s, area * nrm, rtol=0, atol=1e-10 * area)
        # normal component of the band within reach of that face
        band = depth <= reach
        assert (A[band] @ nrm).sum() == pytest.approx(area, rel=1e-10)
        # the surface layer alone (tributary areas) is NOT the face area (method.md §3)
        surface = depth < ref.dx
        assert abs((A[surface] @ nrm).sum() - area) > 0.1 * area


@pytest.mark.parametrize("dim", [2, 3])
def test_area_vectors_reach_two_support_radii(dim):
    """Where the kernel's A_a lives (without the free-face closure, as on a particle set
    that is not a lattice): zero in the interior, non-zero in FOUR layers at h = 1.3 dx.

    ``A_a = −Σ_b (X_ab − X_ba)`` and ``X_ba`` carries the neighbour's correction ``L_b``,
    which differs from the lattice value for ``b`` within one support radius (2h = 2.6 dx) of
    the surface; so ``A_a`` is non-zero up to two support radii (5.2 dx), i.e. in the layers
    at 0.5, 1.5, 2.5 and 3.5 dx. (So a traction band must be 4h deep, not 2h; see
    tests/test_physics.py::test_patch_test_with_tractions.) With the closure it lives in two
    layers (tests/test_boundary_accuracy.py).
    """
    ref = _box_ref(dim, 16 if dim == 2 else 12, close_faces=False)
    A = ref.A
    X = ref.X
    scale = np.abs(A).max()
    depth = np.min(np.minimum(X[:, :dim], 1 - X[:, :dim]), axis=1)
    beyond = depth > 2 * SUPPORT * ref.h
    assert beyond.sum() > 0
    assert np.abs(A[beyond]).max() < 1e-12 * scale
    fourth = np.isclose(depth, 3.5 * ref.dx)
    # measured: the fourth layer carries ~1e-3 of the largest |A_a| (0.9e-3 in 3-D, where the
    # largest is a corner's); 1e-4 is far above the 1e-12 round-off level of the interior
    assert np.abs(A[fourth]).max() > 1e-4 * scale


def test_discrete_divergence_theorem_on_jittered_points():
    # Σ_a f_a A_a = Σ_a Ω_a (∇f)_a = V g for linear f on any point set (relabel the pair sum):
    # with f = X_j, Σ_a X_a ⊗ A_a = V I, and Σ_a A_a = 0
    rng = np.random.default_rng(9)
    dx = 1.0 / 7
    X, V = box_particles([0, 0, 0], [1, 1, 1], dx, 3)
    X = X + rng.uniform(-0.2, 0.2, size=X.shape) * dx
    ref = build_reference(X, V, dx, 3, H_FACTOR)
    M = np.einsum("aj,ai->ij", ref.X, ref.A)
    np.testing.assert_allclose(M, V.sum() * np.eye(3), atol=1e-11)
    assert np.abs(ref.A.sum(axis=0)).max() < 1e-12


def test_symmetry_plane_is_not_a_surface():
    # a mirror plane completes the stencil: no area vector builds up next to it, while the
    # opposite free face still gets its unit area
    plane = MirrorPlane(np.zeros(3), np.array([-1.0, 0.0, 0.0]), "symmetry")
    ref = _box_ref(2, 16, planes=[plane])
    A = ref.A
    X = ref.X
    near_plane = X[:, 0] < 0.5
    # x-component next to the plane: only round-off (the ghost L equals the lattice L)
    assert abs(A[near_plane, 0].sum()) < 1e-12
    assert A[~near_plane, 0].sum() == pytest.approx(1.0, rel=1e-10)
    # interior rows (away from the y faces) next to the plane carry no area at all
    rows = near_plane & (X[:, 1] > 0.4) & (X[:, 1] < 0.6)
    assert np.abs(A[rows]).max() < 1e-12


def test_ghost_geometry():
    # mirror ghosts: positions are reflections of their sources, volumes copied, corners
    # composed (symmetry at x = 0, skew-symmetry at y = 1)
    planes = [MirrorPlane(np.zeros(3), np.array([1.0, 0, 0]), "symmetry"),
              MirrorPlane(np.array([0, 1.0, 0]), np.array([0, 1.0, 0]), "skew")]
    ref = _box_ref(2, 8, planes=planes)
    N = ref.n
    Xg = ref.Xall[N:]
    Xs = ref.X[ref.ghost_src]
    mx = Xg[:, 0] < 0
    my = Xg[:, 1] > 1
    expected = Xs.copy()
    expected[mx, 0] = -Xs[mx, 0]
    expected[my, 1] = 2.0 - Xs[my, 1]
    np.testing.assert_allclose(Xg, expected, atol=1e-14)
    assert (mx | my).all()
    np.testing.assert_allclose(ref.vol_all[N:], ref.volume[ref.ghost_src])
    # ghosts lie within one support radius of their plane(s)
    assert np.all(np.maximum(-Xg[:, 0], Xg[:, 1] - 1) < SUPPORT * ref.h)
    # no ghost coincides with a real particle (cell-centred layout)
    d = np.sqrt(((Xg[:, None, :] - ref.X[None, :, :]) ** 2).sum(-1))
    assert d.min() > 0.5 * ref.dx
    Rx = np.diag([-1.0, 1.0, 1.0])
    Ry = np.diag([1.0, -1.0, 1.0])
    for sel, T, S in ((mx & ~my, Rx, Rx), (my & ~mx, Ry, -Ry), (mx & my, Ry @ Rx, -Ry @ Rx)):
        assert sel.any()
        np.testing.assert_array_equal(ref.ghost_T[sel], np.broadcast_to(T, (sel.sum(), 3, 3)))
        np.testing.assert_array_equal(ref.ghost_S[sel], np.broadcast_to(S, (sel.sum(), 3, 3)))
