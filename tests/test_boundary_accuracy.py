"""Boundary accuracy (issue 13, items 1 and 2): the free strip and the driven wave
(`solver.benchmarks.boundary_cases`), and the free-face closure (`solver.boundary.faces`).

Measured (2-D, 4 particles across, h/dx = 1.3, cfl 0.3; orders between consecutive
resolutions 1/dx = 16, 32, 64), before → with the closure:

==========================  =========================  ==========================
free strip                  orders before              orders with the closure
==========================  =========================  ==========================
velocity, whole body        2.16, 2.10                 2.06, 2.05
σ_xx, whole body            1.69, 1.61                 1.95, 1.90
σ_xx, outer two layers      1.17, 1.07                 1.68, 1.59
σ_xx, first layer           1.10, 1.00                 1.73, 1.70
==========================  =========================  ==========================

(errors at 1/dx = 64: σ_xx 2.25e-3 → 9.70e-4, outer layers 5.93e-3 → 1.04e-3.)

Driven wave (`Velocity` face, 1/dx = 25, 50, 100), with the face a Dirichlet face of the
closure (`solver.boundary.velocity`; before: the layer imposed strongly): the prescribed
layer 0.9998, 1.0000, 1.0000 of the exact stress (before 0.574, 0.573, 0.571: it did not
converge), the next layer 0.998, 1.000, 1.000 (0.945, 0.953, 0.959); plateau 0.9895,
1.0016, 0.9997 (0.9969, 0.9993, 0.9999: the body's momentum is now exact, 1.0001 of
``ρ0 V c_p t`` at 1/dx 25 against 1.054 with the rigid slab, so the dispersive ripple behind
the front sits half a spacing further back, where the plateau window averages it at 25);
overshoot 0.151, 0.179, 0.198 (0.153, 0.179, 0.198); transverse velocity at round-off.
"""

import pytest

from solver.analysis import observed_orders
from solver.benchmarks.boundary_cases import driven_wave, free_strip
from tests.test_limiter import _one_thread  # noqa: F401 (autouse: a few hundred particles)


@pytest.fixture(scope="module")
def strip_16_32():
    return [free_strip(n) for n in (16, 32)]


@pytest.fixture(scope="module")
def wave_25_50():
    return [driven_wave(n) for n in (25, 50)]


def test_free_strip_velocity_is_second_order_and_energy_decays(strip_16_32):
    ov = observed_orders([16, 32], [r["velocity"] for r in strip_16_32])
    assert ov[-1] >= 1.9, (ov, strip_16_32)
    for r in strip_16_32:
        # the upwind scheme only dissipates: the ballistic energy of the free body decays
        assert 0.9 < r["energy_ratio"] <= 1.0, r


def test_free_strip_stress_converges_at_second_order_from_16_to_32(strip_16_32):
    """Measured 1.95 over the body, 1.68 in the outer two layers (1.69, 1.17 without the
    closure, `test_without_the_closure_the_outer_layers_are_first_order`)."""
    os_ = observed_orders([16, 32], [r["stress"] for r in strip_16_32])
    ol = observed_orders([16, 32], [r["stress_layers"] for r in strip_16_32])
    assert os_[-1] >= 1.8 and ol[-1] >= 1.5, (os_, ol)


def test_free_strip_stress_is_second_order_at_the_free_ends():
    """The issue's target: σ_xx order >= 1.8 from 1/dx 32 to 64, outer layers >= 1.5
    (measured 1.90 and 1.59)."""
    rows = [free_strip(n) for n in (32, 64)]
    os_ = observed_orders([32, 64], [r["stress"] for r in rows])
    ol = observed_orders([32, 64], [r["stress_layers"] for r in rows])
    assert os_[-1] >= 1.8 and ol[-1] >= 1.5, (os_, ol)


def test_without_the_closure_the_outer_layers_are_first_order(monkeypatch):
    """The comparison: the kernel's pair vectors (``close_faces=False``) give 1.17 in the
    outer layers from 1/dx 16 to 32."""
    import solver.simulation as S

    build = S.build_reference
    monkeypatch.setattr(S, "build_reference", lambda *a, **k: build(*a, **dict(k, close_faces=False)))
    rows = [free_strip(n) for n in (16, 32)]
    ol = observed_orders([16, 32], [r["stress_layers"] for r in rows])
    assert 0.9 < ol[-1] < 1.4, ol


@pytest.mark.slow
def test_free_strip_3d():
    """3-D (4 x 4 particles across): measured σ_xx orders 1.60, 1.80 (1/dx 8, 16, 32),
    outer layers 1.56, 1.55 (1.79, 1.68 and 1.34, 1.16 without the closure)."""
    rows = [free_strip(n, dim=3) for n in (16, 32)]
    os_ = observed_orders([16, 32], [r["stress"] for r in rows])
    ol = observed_orders([16, 32], [r["stress_layers"] for r in rows])
    assert os_[-1] >= 1.75 and ol[-1] >= 1.5, (os_, ol)
    assert all(r["energy_ratio"] <= 1.0 for r in rows)


def test_driven_wave_plateau_and_symmetry(wave_25_50):
    # plateau 0.9895, 1.0016 at 1/dx 25, 50 (the window holds the ripple behind the front
    # at 25, module docstring); it converges (0.9997 at 100)
    for r, tol in zip(wave_25_50, (0.015, 0.005), strict=True):
        assert abs(r["plateau"] - 1.0) < tol, r
        assert r["transverse"] < 1e-12, r
        # the unlimited scheme overshoots behind the front (17-20 %), it does not blow up
        assert 0.05 < r["overshoot"] < 0.3, r


def test_prescribed_layer_stress_converges(wave_25_50):
    """Issue 13 item 2: the prescribed layer and the next one carry the exact stress to
    2e-3 and their error falls with Δx (strong imposition: 0.574, 0.573 of it, flat)."""
    e = [abs(r["layer"] - 1.0) for r in wave_25_50]
    e2 = [abs(r["next_layer"] - 1.0) for r in wave_25_50]
    assert max(e + e2) < 2e-3, wave_25_50
    assert e[1] < 0.7 * e[0] and e2[1] < 0.7 * e2[0], wave_25_50


# ------------------------------------------------------------------ the closure itself


def _closed_box(dim, n):
    from solver.reference import box_particles, build_reference

    dx = 1.0 / n
    X, V = box_particles([0.0] * dim, [1.0] * dim, dx, dim)
    return build_reference(X, V, dx, dim), V


@pytest.mark.parametrize("dim", [2, 3])
def test_closure_is_summation_by_parts_with_face_values(dim):
    """``X_ab + X_ba = E_ab`` (zero between particles not on one face's extrapolation
    line), the gradient exact for linear fields, the area vectors ``(3/2, −1/2) Δx^(d−1) N``
    on the first two layers and zero beyond, the total volume kept."""
    import numpy as np

    ref, V = _closed_box(dim, 10 if dim == 2 else 6)
    dx, N = ref.dx, ref.n
    X = ref.X
    depth = np.min(np.minimum(X[:, :dim], 1 - X[:, :dim]), axis=1)
    assert abs(ref.volume.sum() - V.sum()) < 1e-12 * V.sum()
    assert not np.allclose(ref.volume, V)  # the band's volumes are unknowns of the closure
    # gradient of a linear field, exact
    Gl = np.array([[1.0, 2.0, -0.5], [0.3, -1.0, 0.7], [0.2, 0.1, 0.4]])[:dim, :dim]
    f = np.zeros((N, 3))
    f[:, :dim] = X[:, :dim] @ Gl.T
    rows = np.repeat(np.arange(N), np.diff(ref.indptr))
    G = np.zeros((N, 3, 3))
    np.add.at(G, rows, np.einsum("ki,kj->kij", f[ref.nbr] - f[rows], ref.Xab))
    G /= ref.volume[:, None, None]
    np.testing.assert_allclose(G[:, :dim, :dim], np.broadcast_to(Gl, (N, dim, dim)), atol=1e-9)
    # area vectors: two layers only, face by face
    face = dx ** (dim - 1)
    nfaces = np.zeros((N, 3))
    for ax in range(dim):
        nfaces[:, ax] = np.where(X[:, ax] < dx, -1.0, 0.0) + np.where(X[:, ax] > 1 - dx, 1.0, 0.0)
        nfaces[:, ax] -= (np.where((X[:, ax] > dx) & (X[:, ax] < 2 * dx), -1.0, 0.0)
                          + np.where((X[:, ax] < 1 - dx) & (X[:, ax] > 1 - 2 * dx), 1.0, 0.0)) / 3.0
    np.testing.assert_allclose(ref.A, 1.5 * face * nfaces, atol=1e-9 * face)
    assert np.abs(ref.A[depth > 2 * dx]).max() < 1e-9 * face
    # symmetric parts of the pair vectors vanish between two particles deep inside
    deep = (depth[rows] > 2 * dx) & (ref.nbr < N)
    deep &= depth[np.minimum(ref.nbr, N - 1)] > 2 * dx
    assert np.abs(ref.Xab[deep] + ref.Xba[deep]).max() < 1e-9 * face
    assert ref.dt_scale < 1.0


def test_closure_leaves_mirror_only_bodies_and_non_lattices_alone():
    import numpy as np

    from solver.reference import MirrorPlane, box_particles, build_reference

    dx = 0.125
    X, V = box_particles([0.0, 0.0], [1.0, 1.0], dx, 2)
    planes = [MirrorPlane(np.array([0.0, 0, 0]), np.array([-1.0, 0, 0])),
              MirrorPlane(np.array([1.0, 0, 0]), np.array([1.0, 0, 0])),
              MirrorPlane(np.array([0.0, 0, 0]), np.array([0, -1.0, 0])),
              MirrorPlane(np.array([0, 1.0, 0]), np.array([0, 1.0, 0]))]
    a = build_reference(X, V, dx, 2, planes=planes)
    b = build_reference(X, V, dx, 2, planes=planes, close_faces=False)
    assert np.array_equal(a.Xab, b.Xab) and np.array_equal(a.volume, b.volume) and a.dt_scale == 1.0
    Xj = X + 0.1 * dx * np.random.default_rng(1).uniform(-1, 1, X.shape) * [1, 1, 0]
    a = build_reference(Xj, V, dx, 2)
    b = build_reference(Xj, V, dx, 2, close_faces=False)
    assert np.array_equal(a.Xab, b.Xab) and np.array_equal(a.volume, b.volume)
