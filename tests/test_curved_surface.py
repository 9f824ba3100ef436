"""A curved free surface closed at second order (issue 13, items 1 and 8): the free disc on
rings whose outer ring lies on the circle, with the surface's area vectors given to
`solver.reference.build_reference` (``surface_area``).

* the constraints hold at every particle, the surface included: ``Σ_b C_ab = −A_a``, the
  momentum divergence exact for linear stress, the gradient exact for quadratic fields;
  the pair structure (antisymmetric ``C_ab``) holds, volumes stay positive, their total is
  the disc's area;
* inconsistent area vectors give a clear error;
* the ballistic energy does not grow (first-order upwind: every step) and momentum is kept;
* the radial mode converges at second order in velocity and stress (1/dx 8 -> 16 here,
  8 -> 16 -> 32 in the slow suite; before, on the open rings: first order).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import observers as O
from solver.benchmarks.geometry_cases import DISC, disc_particles, free_disc
from solver.reference import build_reference, consistency_residuals, pair_partners
from tests.test_irregular import assert_energy_decays


@pytest.fixture(scope="module")
def disc():
    n = 8
    X, vol, ring, area = disc_particles(DISC["radius"], n, "surface")
    ref = build_reference(X, vol, DISC["radius"] / n, 2, surface_area=area)
    return ref, vol, ring, area


def test_surface_constraints_hold_everywhere(disc):
    ref, vol, ring, area = disc
    N, dx = ref.n, ref.dx
    assert np.abs(ref.A - area).max() < 1e-10 * dx  # Σ_b C_ab = −A_a, outer ring included
    assert np.abs(area[ring < ring.max()]).max() == 0.0
    z, D = consistency_residuals(ref.Xall, ref.vol_all, ref.indptr, ref.nbr, ref.Xab, ref.Xba,
                                 N, 2)
    assert np.abs(D).max() < 1e-10 * dx**2
    owner = np.repeat(np.arange(N), np.diff(ref.indptr))
    X = ref.Xall
    # linear stress P = P0 + G x: Σ_b (P_a X_ab − P_b X_ba) = Ω_a DIV P − P_a A_a
    P0 = np.array([[1.0, 0.3, 0], [-0.2, 2.0, 0], [0, 0, 0]])
    G = np.array([[[0.5, -1.0], [0.7, 0.2]], [[1.5, 0.4], [-0.3, 0.9]]])  # dP_ij / dx_k

    def P(x):
        out = np.broadcast_to(P0, (len(x), 3, 3)).copy()
        out[:, :2, :2] += np.einsum("ijk,ak->aij", G, x[:, :2])
        return out

    PP = P(X)
    f = np.zeros((N, 3))
    np.add.at(f, owner, np.einsum("kij,kj->ki", PP[owner], ref.Xab)
              - np.einsum("kij,kj->ki", PP[ref.nbr], ref.Xba))
    div = np.zeros((N, 3))
    div[:, :2] = np.einsum("ijj->i", G)[None, :]
    want = ref.volume[:, None] * div - np.einsum("aij,aj->ai", PP[:N], ref.A)
    assert np.abs(f - want).max() < 1e-9 * np.abs(want).max()
    # the gradient of a quadratic field is exact at every particle, the surface included
    u = np.stack([X[:, 0] ** 2 + 0.5 * X[:, 0] * X[:, 1], 2 * X[:, 1] ** 2 - X[:, 0],
                  0 * X[:, 0]], 1)
    g = np.zeros((N, 3, 3))
    np.add.at(g, owner, np.einsum("ki,kj->kij", u[ref.nbr] - u[owner], ref.Xab))
    g /= ref.volume[:, None, None]
    x = ref.X
    exact = np.zeros((N, 3, 3))
    exact[:, 0, 0] = 2 * x[:, 0] + 0.5 * x[:, 1]
    exact[:, 0, 1] = 0.5 * x[:, 0]
    exact[:, 1, 0] = -1.0
    exact[:, 1, 1] = 4 * x[:, 1]
    assert np.abs(g - exact).max() < 1e-9


def test_pair_structure_and_volumes(disc):
    ref, vol, ring, area = disc
    p, Q = pair_partners(ref.Xall, ref.indptr, ref.nbr, ref.n, ref.ghost_src, ref.ghost_T,
                         1e-9 * ref.dx)
    assert np.all(p >= 0)
    np.testing.assert_allclose(ref.Xba, ref.Xab[p], atol=1e-13 * np.abs(ref.Xab).max())
    assert ref.volume.min() > 0.5 * vol.min()
    assert ref.volume.sum() == pytest.approx(math.pi * DISC["radius"] ** 2, rel=1e-10)
    # the closed surface is stiffer: the CFL step follows it (measured 0.38 at 1/dx = 16)
    assert 0.2 < ref.dt_scale < 1.0


def test_inconsistent_area_vectors_are_refused(disc):
    _, vol, _, area = disc
    X = disc[0].X
    with pytest.raises(ValueError, match="surface_area: the area vectors enclose"):
        build_reference(X, vol, DISC["radius"] / 8, 2, surface_area=2.0 * area)
    with pytest.raises(ValueError, match="surface_area: the area vectors do not sum"):
        build_reference(X, vol, DISC["radius"] / 8, 2, surface_area=np.abs(area))
    # anisotropic: Σ_a X_a ⊗ A_a is not a multiple of I, the constraints have no solution
    with pytest.raises(ValueError, match="surface_area: the consistent pair vectors"):
        build_reference(X, vol, DISC["radius"] / 8, 2,
                        surface_area=area * np.array([1.05, 0.95, 0.0]))
    with pytest.raises(ValueError, match="surface_area has shape"):
        build_reference(X, vol, DISC["radius"] / 8, 2, surface_area=area[:, :2])


def test_scene_surface_area_bad_input_is_scene_error():
    """A `Scene`'s ``surface_area`` reaches the reference: a wrong one is a SceneError that
    names it (exit 2 at the CLI), not a traceback."""
    from solver.errors import SceneError
    from solver.materials import make_material
    from solver.scene import Scene
    from solver.simulation import Simulation

    X, vol, _, area = disc_particles(DISC["radius"], 8, "surface")
    mat = make_material("linear_elastic", DISC["density"], DISC["youngs_modulus"],
                        DISC["poisson_ratio"])
    with pytest.raises(SceneError, match="surface_area"):
        Simulation(Scene(X, vol, DISC["radius"] / 8, 2, mat, [], surface_area=2.0 * area))


def test_closed_disc_energy_and_momentum():
    """A free disc given a non-modal velocity, 150 steps of the first-order upwind scheme:
    ballistic energy non-increasing at every step, momentum kept."""
    from solver.materials import make_material
    from solver.scene import Scene, Stabilisation
    from solver.simulation import Simulation

    n = 8
    X, vol, _, area = disc_particles(DISC["radius"], n, "surface")

    def v0(X):
        return np.stack([0.3 - 2.0 * X[:, 1] + np.sin(4 * X[:, 0]),
                         1.5 * X[:, 0] + 0.5 * np.cos(3 * X[:, 1] * X[:, 0]), 0 * X[:, 0]], 1)

    mat = make_material("linear_elastic", DISC["density"], DISC["youngs_modulus"],
                        DISC["poisson_ratio"])
    sim = Simulation(Scene(X, vol, DISC["radius"] / n, 2, mat, [], initial_velocity=v0,
                           stabilisation=Stabilisation(reconstruction=False), surface_area=area))
    L0 = O.angular_momentum(sim)
    assert_energy_decays(sim, 150)
    np.testing.assert_allclose(O.angular_momentum(sim), L0, atol=1e-12 * np.abs(L0).max() + 1e-12)


def _orders(res):
    from solver.analysis import observed_orders

    rows = [free_disc(n, layout="surface") for n in res]
    return {k: observed_orders(res, [r[k] for r in rows]) for k in
            ("velocity", "stress", "surface_stress")}


def test_closed_disc_converges_at_second_order():
    # measured (1/dx 8 -> 16): velocity 2.20, stress 2.30 (open rings: 0.98, 1.00)
    o = _orders([8, 16])
    assert o["velocity"][0] >= 1.8 and o["stress"][0] >= 1.8, o


@pytest.mark.slow
def test_closed_disc_converges_at_second_order_to_32():
    o = _orders([8, 16, 32])
    assert min(o["velocity"]) >= 1.8 and min(o["stress"]) >= 1.8, o
