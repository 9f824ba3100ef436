"""The geometry cases of ``solidsph bench convergence`` (`solver.benchmarks.geometry_cases`):
the free disc's exact radial mode is an exact solution, and the cases run at small sizes."""

from __future__ import annotations

import numpy as np
import pytest

from solver.benchmarks import geometry_cases as G


def test_disc_root_solves_the_frequency_equation():
    from scipy.special import j0, j1

    for nu in (0.0, 0.3, 0.45):
        c = (1 - 2 * nu) / (1 - nu)
        x = G.disc_root(nu)
        assert abs(x * j0(x) - c * j1(x)) < 1e-12
        # the fundamental mode: no root below it (fine scan, independent of the bracket)
        xs = np.linspace(1e-6, x - 1e-6, 200001)
        f = xs * j0(xs) - c * j1(xs)
        assert np.all(f > 0), nu


def test_disc_mode_is_traction_free_and_solves_navier():
    p = G.DISC
    R = p["radius"]
    th = np.linspace(0, 2 * np.pi, 7)
    Xs = np.stack([R * np.cos(th), R * np.sin(th), 0 * th], axis=1)
    _, _, s = G.disc_exact(Xs, 0.0)
    n = Xs / R
    t = np.einsum("aij,aj->ai", s, n)
    assert np.abs(t).max() < 1e-9 * np.abs(s).max()
    # DIV sigma = rho u'' = -rho w^2 u at interior points (central differences)
    lam, mu, cp, k, w = G.disc_constants()
    X = np.array([[0.13, 0.07, 0.0], [-0.2, 0.25, 0.0], [0.05, -0.33, 0.0]])
    eps = 1e-5
    div = np.zeros((len(X), 3))
    for j in range(2):
        e = np.zeros(3)
        e[j] = eps
        div += (G.disc_exact(X + e, 0.0)[2][:, :, j] - G.disc_exact(X - e, 0.0)[2][:, :, j]) / (2 * eps)
    u = G.disc_exact(X, 0.0)[0]
    np.testing.assert_allclose(div, -p["density"] * w**2 * u, rtol=1e-6, atol=1e-9 * np.abs(div).max())


def test_disc_particles_fill_the_disc():
    X, vol, ring = G.disc_particles(0.5, 8)
    assert vol.sum() == pytest.approx(np.pi * 0.25, rel=1e-12)
    assert np.hypot(X[:, 0], X[:, 1]).max() == pytest.approx(0.5 - 0.5 / 16)
    assert ring.max() == 7 and vol.min() > 0.8 * (0.5 / 8) ** 2


def test_free_disc_errors_fall_with_refinement():
    # measured (rings across the radius 4 -> 8): velocity 0.24 -> 0.098, stress 0.24 -> 0.096
    # (8 -> 16 -> 32 is first order: docs/benchmarks.md; the free surface's, issue 13 items 1-3)
    a, b = G.free_disc(4), G.free_disc(8)
    assert b["velocity"] < 0.7 * a["velocity"] and b["stress"] < 0.7 * a["stress"], (a, b)
    assert b["velocity"] < 0.15 and b["stress"] < 0.15


@pytest.mark.parametrize("layout", ["surface", "lattice_surface"])
def test_surface_layouts_put_particles_on_the_circle(layout):
    R = 0.5
    X, vol, ring, area = G.disc_particles(R, 8, layout)
    r = np.hypot(X[:, 0], X[:, 1])
    on = ring == ring.max()
    assert np.abs(r[on] - R).max() < 1e-12 and r[~on].max() < R - 0.29 * R / 8
    assert vol.sum() == pytest.approx(np.pi * R**2, rel=1e-12) and vol.min() > 0
    # the discrete divergence theorem the closure needs: Σ A = 0, Σ X ⊗ A = π R² I
    assert np.abs(area[~on]).max() == 0.0
    assert np.abs(area.sum(axis=0)).max() < 1e-12
    np.testing.assert_allclose(np.einsum("ai,aj->ij", X, area)[:2, :2], np.pi * R**2 * np.eye(2),
                               atol=1e-12)


def test_disc_exact_centre_stress_is_isotropic():
    _, _, s0 = G.disc_exact(np.zeros((1, 3)), 0.0)
    _, _, s1 = G.disc_exact(np.array([[1e-7, 0.0, 0.0]]), 0.0)
    np.testing.assert_allclose(s0, s1, rtol=1e-9, atol=1e-9 * np.abs(s1).max())
    assert s0[0, 0, 0] == pytest.approx(s0[0, 1, 1]) and s0[0, 0, 0] != 0.0
