"""Irregular particle sets: consistent pair vectors and volumes (`solver.reference`).

* a lattice is left bit-identical (no correction runs);
* on a jittered set with mirror planes the corrected operators are exact where they should be
  (gradient for quadratic fields everywhere inside, momentum divergence for linear stress),
  the pair structure that conserves momentum and energy holds, volumes stay positive and
  their total is kept;
* a jittered free body stays stable (ballistic energy non-increasing);
* the jittered low-dispersion cube converges at second order in velocity and stress
  (1/dx = 8 -> 16 here, 8 -> 16 -> 32 in the slow suite; docs/benchmarks.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import observers as O
from solver.boundary.faces import on_lattice
from solver.reference import (
    MirrorPlane,
    box_particles,
    build_reference,
    consistency_residuals,
    interior_particles,
    pair_partners,
)
from solver.simulation import Simulation


def _jittered(n, j, dim=2, seed=0):
    X, vol = box_particles([0.0] * dim, [1.0] * dim, 1.0 / n, dim)
    d = np.random.default_rng(seed).uniform(-j, j, X.shape) / n
    d[:, dim:] = 0.0
    return X + d, vol


PLANES2 = [MirrorPlane(np.zeros(3), np.array([1.0, 0, 0])),
           MirrorPlane(np.zeros(3), np.array([0, 1.0, 0])),
           MirrorPlane(np.array([1.0, 0, 0]), np.array([1.0, 0, 0]), "skew"),
           MirrorPlane(np.array([0, 1.0, 0]), np.array([0, 1.0, 0]), "skew")]


def test_lattice_is_left_bit_identical():
    X, vol = box_particles([0, 0, 0], [1, 1, 1], 0.25, 3)
    assert on_lattice(X, 0.25, 3)
    # (the lattice's free faces get the closure of solver.boundary.faces instead: off here)
    a = build_reference(X, vol, 0.25, 3, close_faces=False)
    b = build_reference(X, vol, 0.25, 3, consistent=False, close_faces=False)
    assert np.array_equal(a.Xab, b.Xab) and np.array_equal(a.Xba, b.Xba)
    assert np.array_equal(a.volume, vol)


@pytest.fixture(scope="module")
def jittered_ref():
    X, vol = _jittered(12, 0.2, seed=3)
    assert not on_lattice(X, 1 / 12, 2)
    return build_reference(X, vol, 1 / 12, 2, planes=PLANES2), build_reference(
        X, vol, 1 / 12, 2, planes=PLANES2, consistent=False)


def test_jittered_divergence_and_gradient_are_exact(jittered_ref):
    ref, raw = jittered_ref
    N = ref.n
    z, D = consistency_residuals(ref.Xall, ref.vol_all, ref.indptr, ref.nbr, ref.Xab, ref.Xba,
                                 N, 2)
    z0, D0 = consistency_residuals(raw.Xall, raw.vol_all, raw.indptr, raw.nbr, raw.Xab,
                                   raw.Xba, N, 2)
    area = ref.dx
    # before: the zeroth-order defect |Σ_b C_ab| is a sizeable fraction of dx (measured ~0.9)
    assert np.abs(z0).max() / area > 0.3
    assert np.abs(z).max() / area < 1e-9 and np.abs(D).max() / ref.dx**2 < 1e-9
    # gradient of a quadratic field, Ω_a⁻¹ Σ_b (u_b − u_a) ⊗ X_ab, exact at every particle
    # (all are interior here: mirror planes only)
    assert interior_particles(ref.Xall, ref.indptr, ref.nbr, ref.h, 2).all()
    owner = np.repeat(np.arange(N), np.diff(ref.indptr))

    def u(X):
        return np.stack([X[:, 0] ** 2 + 0.5 * X[:, 0] * X[:, 1], 2.0 * X[:, 1] ** 2 - X[:, 0],
                         np.zeros(len(X))], axis=1)

    def grad(X):
        g = np.zeros((len(X), 3, 3))
        g[:, 0, 0] = 2 * X[:, 0] + 0.5 * X[:, 1]
        g[:, 0, 1] = 0.5 * X[:, 0]
        g[:, 1, 0] = -1.0
        g[:, 1, 1] = 4 * X[:, 1]
        return g

    # the field's ghost values follow the mirror maps; use a field and points away from the
    # planes' influence by taking only particles whose neighbours are all real
    inner = np.array([np.all(ref.nbr[ref.indptr[a]:ref.indptr[a + 1]] < N) for a in range(N)])
    assert inner.sum() > 10
    uu = u(ref.Xall)
    for r, tol in ((ref, 1e-9), (raw, None)):
        G = np.zeros((N, 3, 3))
        np.add.at(G, owner, np.einsum("ki,kj->kij", uu[r.nbr] - uu[owner], r.Xab))
        G /= r.volume[:, None, None]
        err = np.abs(G - grad(r.X))[inner].max()
        if tol is None:
            assert err > 1e-3  # the uncorrected gradient is exact for linear fields only
        else:
            assert err < tol, err


def test_pair_structure_volumes_and_partners(jittered_ref):
    ref, raw = jittered_ref
    N = ref.n
    p, Q = pair_partners(ref.Xall, ref.indptr, ref.nbr, N, ref.ghost_src, ref.ghost_T,
                         1e-9 * ref.dx)
    assert np.all(p >= 0)
    # X_ba of slot k is Q_k X_ab of its partner: C_ab antisymmetric, ghosts the mirror image
    np.testing.assert_allclose(ref.Xba, np.einsum("kij,kj->ki", Q, ref.Xab[p]),
                               atol=1e-13 * np.abs(ref.Xab).max())
    assert ref.volume.min() > 0.4 * ref.dx**2 and ref.volume.max() < 1.6 * ref.dx**2
    assert ref.volume.sum() == pytest.approx(raw.volume.sum(), rel=1e-12)
    np.testing.assert_array_equal(ref.vol_all[N:], ref.volume[ref.ghost_src])


def test_jittered_free_body_is_stable():
    """A free jittered square given a velocity field (free surfaces: the first layer is not
    interior), 60 steps: energy non-increasing, momentum exact."""
    from solver.materials import make_material
    from solver.scene import Scene

    X, vol = _jittered(10, 0.2, seed=5)
    Xc = X.mean(axis=0)

    def v0(X):
        r = X - Xc
        return np.stack([1.0 - 3.0 * r[:, 1], 3.0 * r[:, 0] + np.sin(3 * r[:, 0]), 0 * r[:, 0]], 1)

    sim = Simulation(Scene(X, vol, 0.1, 2, make_material("linear_elastic", 1100.0, 17e6, 0.45), [],
                           initial_velocity=v0))
    interior = interior_particles(sim.ref.Xall, sim.ref.indptr, sim.ref.nbr, sim.ref.h, 2)
    assert not interior.all() and interior.sum() > 0.4 * sim.n
    assert_energy_decays(sim, 60)


def assert_energy_decays(sim, steps):
    """``steps`` steps of ``sim``: the ballistic energy never grows (to 1e-12 relative) and
    ends lower, the linear momentum is kept to 1e-12 of its largest component."""
    B0, p0 = O.ballistic_energy(sim), O.linear_momentum(sim)
    last = B0
    for _ in range(steps):
        sim.step()
        B = O.ballistic_energy(sim)
        assert B <= last * (1 + 1e-12)
        last = B
    assert last < B0
    np.testing.assert_allclose(O.linear_momentum(sim), p0, atol=1e-12 * np.abs(p0).max())


def _jitter_orders(resolutions, jitter):
    from solver.analysis import observed_orders
    from solver.benchmarks.geometry_cases import jittered_cube

    rows = [jittered_cube(n, jitter) for n in resolutions]
    return (observed_orders(resolutions, [r["velocity"] for r in rows]),
            observed_orders(resolutions, [r["stress"] for r in rows]))


@pytest.mark.parametrize("jitter", [0.2])
def test_jittered_cube_converges_at_second_order(jitter):
    # measured (±20 %, 1/dx 8 -> 16): velocity 1.99, stress 2.06 (before: -0.19, -0.83)
    ov, os_ = _jitter_orders([8, 16], jitter)
    assert ov[0] >= 1.8 and os_[0] >= 1.8, (ov, os_)


@pytest.mark.slow
@pytest.mark.parametrize("jitter", [0.1, 0.2])
def test_jittered_cube_converges_at_second_order_to_32(jitter):
    # measured: ±10 % velocity 1.98, 2.00, stress 2.11, 2.06; ±20 % 1.99, 1.99 / 2.06, 2.02
    ov, os_ = _jitter_orders([8, 16, 32], jitter)
    assert min(ov) >= 1.8 and min(os_) >= 1.8, (ov, os_)
