"""A curved free surface closed at second order in 3-D (issue 13, items 1, 7 and 8): the free
sphere's breathing mode on a lattice inside plus particles ON the sphere with area vectors,
and mesh bodies whose surface particles carry the triangles' area vectors.

* the exact solution: the frequency equation's root, traction-free surface, Navier's
  equation (finite differences of the closed form);
* the cube-sphere surface: its area sums, its mirrored ``Σ X ⊗ A = V I``, and why it needs
  the quartic weights (without them the constraints have no solution, and the test that
  `build_reference` uses says so);
* the octant converges at order ≥ 1.8 in velocity and stress (R/dx 4 -> 6 here, 4 -> 6 ->
  8 in the slow suite; the staircase lattice: first order or less);
* the ballistic energy of the closed sphere does not grow (first-order upwind, every step);
* mesh bodies: the vertex area vectors close the surface (``Σ A = 0``, ``Σ X ⊗ A = V I``),
  their cubic correction is small, ``relax`` with a surface layer is refused, and the
  ``mesh_body`` preset with ``surface=mesh`` keeps its momenta and energy certificate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import observers as O
from solver.benchmarks import geometry_cases as G
from solver.reference import MirrorPlane, build_reference, surface_quadrature_is_cubic

R = G.SPHERE["radius"]
PLANES = [MirrorPlane(np.zeros(3), e) for e in np.eye(3)]


def test_sphere_root_and_exact_solution():
    x = G.sphere_root(0.3)
    assert x == pytest.approx(2.670215, abs=1e-6)
    lam, mu, cp, k, w = G.sphere_constants()
    rng = np.random.default_rng(1)
    n = rng.normal(size=(20, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    _, _, sig = G.sphere_exact(R * n, 0.0)
    traction = np.einsum("aij,aj->ai", sig, n)
    assert np.abs(traction).max() < 1e-9 * np.abs(sig).max()  # free surface
    # Navier: DIV σ = ρ ü = −ρ ω² u, by central differences of σ at interior points
    X = 0.7 * R * rng.uniform(-1, 1, size=(10, 3))
    hh = 1e-5
    div = np.zeros((10, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = hh
        div += (G.sphere_exact(X + e, 0.0)[2][:, :, j] - G.sphere_exact(X - e, 0.0)[2][:, :, j]) / (2 * hh)
    u = G.sphere_exact(X, 0.0)[0]
    np.testing.assert_allclose(div, -G.SPHERE["density"] * w**2 * u,
                               atol=1e-6 * np.abs(div).max())


def test_cube_sphere_area_vectors():
    S, A = G.cube_sphere_octant(R, 5)
    assert np.linalg.norm(A, axis=1).sum() == pytest.approx(math.pi * R**2 / 2, rel=1e-12)
    np.testing.assert_allclose(np.linalg.norm(S, axis=1), R, rtol=1e-14)
    assert np.abs(S).min() > 0.1 * R / 5  # none on a mirror plane
    full_X = np.concatenate([S * s for s in np.array(np.meshgrid(*[[1, -1]] * 3)).T.reshape(-1, 3)])
    full_A = np.concatenate([A * s for s in np.array(np.meshgrid(*[[1, -1]] * 3)).T.reshape(-1, 3)])
    np.testing.assert_allclose(np.einsum("ai,aj->ij", full_X, full_A),
                               4 / 3 * math.pi * R**3 * np.eye(3), atol=1e-14)
    assert surface_quadrature_is_cubic(S, A, PLANES, 3)
    S0, A0 = G.cube_sphere_octant(R, 5, quartic=False)
    assert not surface_quadrature_is_cubic(S0, A0, PLANES, 3)


def test_quartic_weights_are_what_makes_the_constraints_solvable():
    """Without the quartic weight correction (G2) on the surface particles has no solution
    (measured defect 0.69 % at R/dx = 4): `build_reference` then leaves (G2) to the
    interior, and the constraints hold; with it, they hold with (G2) on the surface too."""
    n = 4
    X, vol, layer, area = G.sphere_particles(R, n)
    ref = build_reference(X, vol, R / n, 3, planes=PLANES, surface_area=area)
    np.testing.assert_allclose(ref.A, area, atol=1e-10 * (R / n) ** 2)
    assert ref.volume.min() > 0 and 0.1 < ref.dt_scale < 1.0
    S0, A0 = G.cube_sphere_octant(R, 3, quartic=False)
    area0 = area.copy()
    area0[layer == 1] = A0
    assert not surface_quadrature_is_cubic(X, area0, PLANES, 3)
    build_reference(X, vol, R / n, 3, planes=PLANES, surface_area=area0)  # no (G2) there
    from solver.reference import consistent_pair_vectors, interior_particles

    # forcing (G2) on those surface particles: no solution
    ref0 = build_reference(X, vol, R / n, 3, planes=PLANES, consistent=False, close_faces=False)
    interior = interior_particles(ref0.Xall, ref0.indptr, ref0.nbr, ref0.h, 3)
    _, _, info = consistent_pair_vectors(ref0.Xall, ref0.vol_all, ref0.indptr, ref0.nbr,
                                         ref0.Xab, ref0.Xba, ref0.n, 3, interior,
                                         ref0.ghost_src, ref0.ghost_T, area=area0)
    assert info["residual_after"] > 1e-3


def test_closed_sphere_energy_decays():
    """The octant given a non-modal velocity (symmetric about the planes), 60 steps of the
    first-order upwind scheme: the ballistic energy never grows."""
    from solver.boundary import Symmetry
    from solver.materials import make_material
    from solver.scene import Scene, Stabilisation
    from solver.simulation import Simulation

    n = 4
    X, vol, _, area = G.sphere_particles(R, n)

    def v0(X):
        return X * (1.0 + 3.0 * np.roll(X, 1, axis=1) ** 2)  # odd in each coordinate

    p = G.SPHERE
    mat = make_material("linear_elastic", p["density"], p["youngs_modulus"], p["poisson_ratio"])
    sim = Simulation(Scene(X, vol, R / n, 3, mat,
                           [Symmetry(point=(0, 0, 0), normal=tuple(e)) for e in np.eye(3)],
                           initial_velocity=v0, stabilisation=Stabilisation(reconstruction=False),
                           surface_area=area))
    B0 = O.ballistic_energy(sim)
    last = B0
    for _ in range(60):
        sim.step()
        B = O.ballistic_energy(sim)
        assert B <= last * (1 + 1e-12)
        last = B
    assert last < B0


def _orders(res, layout="surface"):
    from solver.analysis import observed_orders

    rows = [G.free_sphere(n, layout=layout) for n in res]
    return {k: observed_orders(res, [r[k] for r in rows]) for k in ("velocity", "stress")}


def test_closed_sphere_converges_at_second_order():
    # measured (R/dx 4 -> 6): velocity 2.75, stress 2.68 (staircase lattice: 1.28, 0.78)
    o = _orders([4, 6])
    assert o["velocity"][0] >= 1.8 and o["stress"][0] >= 1.8, o


@pytest.mark.slow
def test_closed_sphere_converges_at_second_order_to_8():
    # measured 4 -> 6 -> 8: velocity 2.75, 2.71; stress 2.68, 3.27
    o = _orders([4, 6, 8])
    assert min(o["velocity"]) >= 1.8 and min(o["stress"]) >= 1.8, o


@pytest.mark.slow
def test_staircase_sphere_does_not_reach_second_order():
    """The 'before' row: the lattice cell centres inside the sphere, the lattice closure on
    the staircase (measured 4 -> 6 -> 8: velocity 1.28, 1.18; stress 0.78, 0.71)."""
    o = _orders([4, 6, 8], "lattice")
    assert max(o["stress"]) < 1.5, o


# --------------------------------------------------------------------------- mesh bodies
@pytest.fixture(scope="module")
def torus():
    from solver.geometry import read_surface
    from solver.presets import PRESET_DIR

    return read_surface(PRESET_DIR / "data" / "torus.stl")


def test_mesh_surface_layer_closes_the_surface(torus):
    from solver.geometry import mesh_particles, surface_layer

    dx = 0.05
    X, A, tri = surface_layer(torus, dx, cubic=False)
    X3, A3, _ = surface_layer(torus, dx)
    np.testing.assert_array_equal(X, X3)
    mag = np.linalg.norm(A, axis=1).sum()
    assert mag == pytest.approx(tri.area, rel=0.05)
    for a in (A, A3):
        assert np.abs(a.sum(axis=0)).max() < 1e-12 * mag
    np.testing.assert_allclose(np.einsum("ai,aj->ij", X, A), tri.volume * np.eye(3),
                               atol=1e-12 * tri.volume)
    # the cubic correction: small (measured 1.1 % of the mean |A_a| at dx = 0.05), and what
    # lets (G2) hold on the surface particles
    change = np.linalg.norm(A3 - A, axis=1).max() / np.linalg.norm(A, axis=1).mean()
    assert change < 0.05, change
    assert surface_quadrature_is_cubic(X3, A3) and not surface_quadrature_is_cubic(X, A)
    # edges split to at most 1.5 dx: no two surface particles closer than 0.3 dx
    from scipy.spatial import cKDTree

    d, _ = cKDTree(X).query(X, 2)
    assert 0.3 * dx < d[:, 1].min() and d[:, 1].max() < 1.5 * dx
    body = mesh_particles(torus, dx, layer=True)
    on = np.linalg.norm(body.area, axis=1) > 0
    assert on.sum() == len(X) and body.volume.sum() == pytest.approx(body.mesh_volume, rel=1e-12)
    assert np.all(body.distance[~on] > 0.3 * dx)


def test_mesh_layer_with_relax_is_refused(torus):
    from solver.geometry import MeshError, mesh_particles

    with pytest.raises(MeshError, match="parameter 'relax'.*surface layer"):
        mesh_particles(torus, 0.05, relax=3, layer=True)


def test_fine_mesh_is_decimated(tmp_path):
    """A UV sphere far finer than dx (64 x 64, poles of tiny triangles) is decimated, stays
    closed, and its surface particles are about dx apart."""
    import pyvista as pv
    from scipy.spatial import cKDTree

    from solver.geometry import read_surface, surface_layer

    path = tmp_path / "fine.stl"
    pv.Sphere(radius=R, theta_resolution=64, phi_resolution=64).save(path)
    dx = R / 4
    X, A, tri = surface_layer(read_surface(path), dx)
    assert tri.n_points < 500
    d, _ = cKDTree(X).query(X, 2)
    assert np.median(d[:, 1]) > 0.4 * dx
    assert np.abs(A.sum(axis=0)).max() < 1e-12 * np.linalg.norm(A, axis=1).sum()


def test_mesh_body_preset_with_surface_layer(tmp_path):
    """``surface=mesh`` on a cube-sphere mesh at resolution 6 (R/dx = 3): momenta kept, the
    preset's energy certificate passes (`solver.session.EnergyCertificate`: no rise beyond
    RK2's allowance; it spins and drifts, no external work), the default
    (``surface=lattice``) unchanged."""
    from solver import presets
    from solver.simulation import Simulation

    path = tmp_path / "sphere.stl"
    G.cube_sphere_mesh(R, 5).save(path)
    pr = presets.load("mesh_body")
    assert pr.resolve({})["surface"] == "lattice"
    P = pr.resolve({"resolution": 6, "surface": "mesh", "mesh": str(path)})
    sim = Simulation(pr.build(P))
    assert np.abs(sim.ref.A).max() > 0
    from solver.session import EnergyCertificate

    cert = EnergyCertificate(sim)
    p0, L0 = O.linear_momentum(sim), O.angular_momentum(sim)
    for _ in range(20):
        cert.check({"ballistic_energy": O.ballistic_energy(sim), "dt": sim.stable_dt()}, sim)
        sim.step()
    cert.check({"ballistic_energy": O.ballistic_energy(sim), "dt": sim.stable_dt()}, sim)
    # measured: the energy rises by 2.4e-8 of B(0) over 20 steps (RK2 on the spinning body,
    # as on the lattice, presets/mesh_body.py's header), allowed 0.25 (c_p dt / h)^4
    assert cert.failed_at is None and cert.margin > 0, (cert.failed_at, cert.margin)
    np.testing.assert_allclose(O.linear_momentum(sim), p0, atol=1e-11 * np.abs(p0).max())
    np.testing.assert_allclose(O.angular_momentum(sim), L0, atol=1e-10 * np.abs(L0).max())
