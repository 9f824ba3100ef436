"""The free-face closure's acceptance test and its 2-D direct solve (issues 13 and 16).

`solver.boundary.faces.backward_error` (normwise, rows at unit norm) against
`solve_tolerance` (`ROUNDOFF_MARGIN` × terms per row × eps) decides whether a closure is
applied; where Craig's method stalls in 2-D (the plate at H/20 and H/40) the normal matrix is
factorised (`_normal_direct`). The plate at H/20 gets its closure; an inconsistent system
(taylor_bar at R0/dx 2) is still refused."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import solver.boundary.faces as faces
from solver import presets
from solver.reference import box_particles, build_reference


def _plate_reference(resolution):
    """The plate preset's frozen reference at ``resolution`` (its closure solved anew)."""
    pr = presets.load("oscillating_plate")
    scene = pr.build(pr.resolve({"resolution": resolution}))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ref = build_reference(scene.X, scene.volume, scene.dx, scene.dim, scene.h_factor)
    closure = [str(w.message) for w in caught if "free-face closure" in str(w.message)]
    return scene, ref, closure


def _face_defect(ref):
    """``max_a |A_a − Σ_f r_fa |A_f| N_f| / Δx^(d−1)``: the built reference's boundary
    vectors ``A_a = −Σ_b (X_ab − X_ba)`` against the face extrapolation the closure is for
    (``r_f`` = 3/2 on the face's particle and −1/2 on the one behind it; the kernel's pair
    vectors spread it as −1.43, +0.35, +0.07 Δx over the layers instead)."""
    d = ref.dim
    owner, inner, vec = faces.lattice_faces(ref.X, ref.Xall, ref.n, ref.dx, d)
    want = np.zeros((ref.n, 3))
    has = inner >= 0
    np.add.at(want, owner, np.where(has, 1.5, 1.0)[:, None] * vec)
    np.add.at(want, inner[has], -0.5 * vec[has])
    return float(np.abs(ref.A - want).max() / ref.dx ** (d - 1))


def _linear_exactness(ref):
    """``max_a |Σ_b X_ab ⊗ (X_b − X_a) − Ω_a I| / Ω_a`` over the real particles ((c2) on
    the built reference)."""
    d = ref.dim
    owner = np.repeat(np.arange(ref.n), np.diff(ref.indptr))
    D = ref.Xall[ref.nbr, :d] - ref.X[owner, :d]
    M = np.zeros((ref.n, d, d))
    np.add.at(M, owner, ref.Xab[:, :d, None] * D[:, None, :])
    M -= ref.volume[:, None, None] * np.eye(d)
    return float(np.abs(M).max(axis=(1, 2)).max() / ref.volume.min())


def test_backward_error_is_the_normwise_error_of_the_unit_rows():
    C = sp.csr_matrix(np.array([[3.0, 4.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 0.0]]))
    x = np.array([1.0, 2.0, -1.0])
    b = C @ x
    assert faces.backward_error(C, x, b) == 0.0
    # a residual 1e-6 in the second row: unit rows give |W r| = 1e-6 / 1e-3, and
    # ‖W C‖_∞ = 7/5, ‖x‖_∞ = 2, ‖W b‖_∞ = 11/5: η = 1e-3 / (14/5 + 11/5)
    b2 = b.copy()
    b2[1] += 1e-6
    assert faces.backward_error(C, x, b2) == pytest.approx(1e-3 / 5.0, rel=1e-12)
    # the rows' units do not matter
    S = sp.diags([1e5, 1e-7, 1.0])
    assert faces.backward_error(S @ C, x, S @ b2) == pytest.approx(1e-3 / 5.0, rel=1e-12)
    # an empty row with a nonzero right-hand side counts (weight 1), a NaN is not hidden
    b3 = b.copy()
    b3[2] = 1.0
    assert faces.backward_error(C, x, b3) == pytest.approx(1.0 / 5.0, rel=1e-12)  # ‖W b‖ 11/5
    assert np.isnan(faces.backward_error(C, np.array([np.nan, 0.0, 0.0]), b))


def test_an_unknown_zero_to_round_off_is_met():
    """Why normwise: ``x_a + x_b = 0`` with ``x_a = 0`` and ``x_b = 1e-20`` (round-off next
    to unknowns of 1e-3) has componentwise backward error 1 but is met to round-off."""
    C = sp.csr_matrix(np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]]))
    x = np.array([0.0, 1.4e-20, 1e-3])
    b = np.array([0.0, 1e-3])
    assert faces.backward_error(C, x, b) <= 1e-16 < faces.solve_tolerance(C)


def test_solve_tolerance_is_the_round_off_floor_times_the_margin():
    C = sp.csr_matrix(np.array([[1.0, 2.0, 3.0, 0.0], [0.0, 0.0, 0.0, 1.0]]))
    assert faces.solve_tolerance(C) == faces.ROUNDOFF_MARGIN * 3 * np.finfo(float).eps


def test_direct_solve_gives_the_least_norm_solution_with_dependent_rows():
    """Rows with an exact dependency (the closure's have d + d(d−1)/2): the direct solve
    gives the pseudo-inverse's solution, like Craig's method."""
    rng = np.random.default_rng(3)
    A = rng.standard_normal((30, 80)) * (rng.random((30, 80)) < 0.2)
    A[29] = A[:29].sum(axis=0)  # dependent
    A = sp.csr_matrix(A)
    b = A @ rng.standard_normal(80)
    z = faces._normal_direct(A, b, 1e-15)
    ref = np.linalg.pinv(A.toarray()) @ b
    assert np.abs(A @ z - b).max() <= 1e-13 * np.abs(b).max()
    assert np.abs(z - ref).max() <= 1e-10 * np.abs(ref).max()
    assert np.abs(z - faces._craig(A, b, 1e-15)).max() <= 1e-9 * np.abs(ref).max()


def test_direct_solve_is_asked_for_by_name():
    with pytest.raises(ValueError, match="method='lu'; allowed: 'craig', 'direct'"):
        faces.least_norm(sp.identity(2, format="csr"), np.ones(2), 1e-12, method="lu")


def test_plate_at_h20_gets_its_closure_when_craig_stalls(monkeypatch):
    """The plate at H/20 (5000 particles): Craig's method stalls there (backward error 1e-7
    after 68 000 iterations, 35 s; `test_plate_at_h20_closes_with_the_shipped_solve`).
    Here it is made to fail at once (it returns 0), so the 2-D direct solve runs: the
    closure is applied (no warning, the volumes and dt_scale of a closed body), and the
    built pair vectors are linearly exact at every particle and carry the faces'
    extrapolation."""
    monkeypatch.setenv("SOLIDSPH_CACHE_DIR", "")
    calls = []
    direct = faces._normal_direct
    monkeypatch.setattr(faces, "_craig", lambda C, b, tol, **kw: np.zeros(C.shape[1]))
    monkeypatch.setattr(faces, "_normal_direct",
                        lambda *a, **k: calls.append(1) or direct(*a, **k))
    scene, ref, closure = _plate_reference(20)
    assert calls and not closure, closure
    assert 0.80 < ref.dt_scale < 0.87  # the closed plate's 0.835 (H/10: 0.8353)
    assert not np.array_equal(ref.volume, scene.volume)
    assert abs(ref.volume.sum() - scene.volume.sum()) <= 1e-12 * scene.volume.sum()
    assert _linear_exactness(ref) <= 1e-9 and _face_defect(ref) <= 1e-9
    # the kernel's pair vectors do not carry the face extrapolation: the check can fail
    kernel = build_reference(scene.X, scene.volume, scene.dx, scene.dim, scene.h_factor,
                             close_faces=False)
    assert _face_defect(kernel) > 0.1


def test_craig_result_is_kept_where_it_converges(monkeypatch):
    """Bit for bit where Craig's method meets the tolerance (every preset at its default
    resolution): the direct solve is not run for the plate at H/10."""
    monkeypatch.setenv("SOLIDSPH_CACHE_DIR", "")

    def refuse(*a, **k):
        raise AssertionError("the direct solve ran")

    monkeypatch.setattr(faces, "_normal_direct", refuse)
    _, ref, closure = _plate_reference(10)
    assert not closure and ref.dt_scale < 1.0


def test_inconsistent_closure_is_refused():
    """taylor_bar at R0/dx 2: a one-cell-wide layer next to the symmetry planes has faces
    whose inner particle is a mirror ghost, extrapolated as a constant, so the face
    quadrature is not exact for linear fields and the rows have no solution (backward error
    0.34): the kernel's pair vectors are kept, with the warning."""
    pr = presets.load("taylor_bar")
    P = pr.resolve({"resolution": 2})
    with pytest.warns(RuntimeWarning, match="free-face closure: constraints not met"):
        from solver.simulation import Simulation

        sim = Simulation(pr.build(P))
    assert sim.ref.dt_scale == 1.0


@pytest.mark.slow
def test_plate_at_h20_closes_with_the_shipped_solve(monkeypatch):
    """The whole path at H/20: Craig's method stalls (68 412 iterations), the direct solve
    closes it (35–40 s set-up on one thread)."""
    monkeypatch.setenv("SOLIDSPH_CACHE_DIR", "")
    _, ref, closure = _plate_reference(20)
    assert not closure and 0.80 < ref.dt_scale < 0.87
    assert _linear_exactness(ref) <= 1e-9 and _face_defect(ref) <= 1e-9


def test_three_dimensional_bodies_keep_craig(monkeypatch):
    """3-D: no factorisation (its fill is large); a stalled solve is refused."""
    monkeypatch.setenv("SOLIDSPH_CACHE_DIR", "")
    monkeypatch.setattr(faces, "_craig", lambda C, b, tol, **kw: np.zeros(C.shape[1]))
    monkeypatch.setattr(faces, "_normal_direct", lambda *a, **k: 1 / 0)
    X, V = box_particles([0.0] * 3, [1.0] * 3, 0.25, 3)
    with pytest.warns(RuntimeWarning, match="constraints not met"):
        ref = build_reference(X, V, 0.25, 3)
    assert ref.dt_scale == 1.0 and np.array_equal(ref.volume, V)
