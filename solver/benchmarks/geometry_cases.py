"""Geometry cases of ``solidsph bench convergence``: irregular particles and a curved free
surface, each against an exact solution.

* **Jittered cube.** The 2-D low-dispersion cube (plane strain, shear mode ``A = −B``,
  symmetry / skew-symmetry planes) with every particle moved by a uniform random offset of
  ±``j Δx`` per component (seeded by the resolution): RMS-over-half-a-period relative L2
  errors of ``v`` and ``σ`` (`solver.analysis.rms_errors_against`) and their orders. The set
  is irregular, so `solver.reference.build_reference` makes its pair vectors and volumes
  consistent (`solver.reference.consistent_pair_vectors`).
* **Free disc, radial mode.** A plane-strain disc of radius ``R`` free of traction, in its
  first radial (breathing) mode. With ``u = U J1(k r) cos(ω t) e_r``, ``k = ω / c_p``,
  ``c_p² = (λ + 2μ)/ρ``, Navier's equation holds for any ``k`` (``J1`` solves Bessel's
  equation of order one) and

      σ_rr = U [(λ + 2μ) k J0(k r) − 2μ J1(k r)/r]
      σ_θθ = U [λ k J0(k r) + 2μ J1(k r)/r],   σ_zz = λ U k J0(k r)   (plane strain)

  (from ``J1'(x) = J0(x) − J1(x)/x``). The free surface ``σ_rr(R) = 0`` gives the frequency
  equation, with ``x = ω R / c_p``,

      x J0(x) − (1 − 2ν)/(1 − ν) · J1(x) = 0      (``2μ/(λ + 2μ) = (1 − 2ν)/(1 − ν)``)

  whose first positive root gives the fundamental radial mode (`disc_root`; ``ν = 0.3``:
  ``x = 2.125749``). Particles on concentric rings (ring ``i`` at ``(i + ½) Δr``, about
  ``2π r_i / Δr`` particles each, volumes the ring's area shared out), so the outer ring
  sits ``Δr/2`` inside the exact surface, as a lattice's outer layer does; the set is
  irregular (consistent pair vectors again); and, for comparison, the cell centres of a
  lattice inside the disc (a staircase surface). Errors as for the cube, plus the error of
  ``σ`` on the outer layer alone (the free-surface layer; relative to the same amplitude).
  The free-surface stress depends on the boundary treatment (issue 13, items 1–3); on
  those two layouts the surface is open (the interior-only consistent pair vectors) and
  both fields converge at first order. The third layout, ``"surface"``, puts a centre
  particle and rings at ``i Δr`` so the outer ring lies ON the circle, and closes the
  divergence there with the surface's area vectors ``A_a = e_r dS_a``
  (`solver.reference.build_reference`'s ``surface_area``): second order in both fields
  (docs/benchmarks.md).

Reference: Love, *A treatise on the mathematical theory of elasticity* (1927) §§ 98–99 and
Graff, *Wave motion in elastic solids* (1975) §8.2 (radial vibrations of discs and
cylinders); ../shared/reference/benchmarks.md §1 for the cube.
"""

from __future__ import annotations

import math
import time

import numpy as np

from solver.analysis import observed_orders, rms_errors_against
from solver.benchmarks.common import fmt, log, md_table

JITTERS = (0.1, 0.2)
DISC = dict(radius=0.5, density=1100.0, youngs_modulus=17e6, poisson_ratio=0.3,
            amplitude=5e-5)


# --------------------------------------------------------------------------- jittered cube
def jittered_cube(n, jitter, reconstruction=True):
    """Errors of the 2-D low-dispersion cube at ``1/Δx = n`` with particles jittered by
    ``±jitter Δx`` (seed ``n``): ``rms_errors_against``'s dict plus ``particles``."""
    from solver import presets
    from solver.materials import lame
    from solver.simulation import Simulation

    pr = presets.load("low_dispersion_cube")
    P = pr.resolve({"resolution": n, "dim": 2, "mode_b": -1.0,
                    "stabilisation.reconstruction": reconstruction})
    scene = pr.build(P)
    offset = np.random.default_rng(n).uniform(-jitter, jitter, scene.X.shape) * scene.dx
    offset[:, 2] = 0.0
    scene.X = scene.X + offset
    _, mu = lame(P["material.youngs_modulus"], P["material.poisson_ratio"])
    omega = math.sqrt(2) * (math.pi / 2) * math.sqrt(mu / P["material.density"])
    sim = Simulation(scene)
    r = rms_errors_against(sim, lambda X, t: pr.module.exact_solution(X, t, P), math.pi / omega,
                           21)
    r.update(particles=sim.n)
    return r


# --------------------------------------------------------------------------- free disc
def disc_root(nu):
    """First positive root ``x = ω R / c_p`` of ``x J0(x) − (1−2ν)/(1−ν) J1(x) = 0``."""
    from scipy.special import j0, j1

    c = (1.0 - 2.0 * nu) / (1.0 - nu)

    def f(x):
        return x * j0(x) - c * j1(x)

    return _first_root(f, 1e-3)


def _first_root(f, start, stop=10.0):
    """The first sign change of ``f`` on a 2000-point scan of ``[start, stop]``, refined."""
    from scipy.optimize import brentq

    xs = np.linspace(start, stop, 2000)
    fs = np.array([f(x) for x in xs])
    i = int(np.flatnonzero(np.sign(fs[:-1]) != np.sign(fs[1:]))[0])
    return brentq(f, xs[i], xs[i + 1], xtol=1e-15)


def _mode_constants(p, root):
    """``(λ, μ, c_p, k, ω)`` of a radial mode with ``ω R / c_p = root``."""
    from solver.materials import lame

    lam, mu = lame(p["youngs_modulus"], p["poisson_ratio"])
    cp = math.sqrt((lam + 2 * mu) / p["density"])
    k = root / p["radius"]
    return lam, mu, cp, k, k * cp


def disc_constants(p=DISC):
    """``(λ, μ, c_p, k, ω)`` of the fundamental radial mode of the disc ``p``."""
    return _mode_constants(p, disc_root(p["poisson_ratio"]))


def disc_exact(X, t, p=DISC):
    """Exact ``(u, v, σ)`` (N,3), (N,3), (N,3,3) of the radial mode at reference points."""
    from scipy.special import j0, j1

    lam, mu, _, k, w = disc_constants(p)
    U = p["amplitude"]
    r = np.hypot(X[:, 0], X[:, 1])
    rs = np.where(r > 0, r, 1.0)
    er = np.zeros((len(X), 3))
    er[:, 0], er[:, 1] = X[:, 0] / rs, X[:, 1] / rs
    # at the centre σ_rr = σ_θθ (the stress is isotropic in the plane): any e_r will do
    er[r == 0, 0] = 1.0
    et = np.stack([-er[:, 1], er[:, 0], np.zeros(len(X))], axis=1)
    J0, J1 = j0(k * r), j1(k * r)
    J1_r = np.where(r > 0, J1 / rs, 0.5 * k)  # J1(kr)/r -> k/2 at the centre
    u = (U * J1 * math.cos(w * t))[:, None] * er
    v = (-U * w * J1 * math.sin(w * t))[:, None] * er
    c = math.cos(w * t)
    srr = U * c * ((lam + 2 * mu) * k * J0 - 2 * mu * J1_r)
    stt = U * c * (lam * k * J0 + 2 * mu * J1_r)
    szz = U * c * lam * k * J0
    sig = (srr[:, None, None] * np.einsum("ai,aj->aij", er, er)
           + stt[:, None, None] * np.einsum("ai,aj->aij", et, et))
    sig[:, 2, 2] = szz
    return u, v, sig


def disc_particles(radius, n, layout="rings"):
    """``n`` particles across the radius: positions (N,3), volumes (N,), layer index (0 at
    the centre, ``n − 1`` the outer layer). ``layout``: ``"rings"`` (concentric rings) or
    ``"lattice"`` (the cell centres of a lattice inside the disc: a staircase surface;
    layer = ``floor(r / Δx)``), ``"surface"`` (`_surface_rings`: the outer ring on the
    circle; layer ``n`` the outer one) or ``"lattice_surface"`` (`_lattice_and_surface`);
    those two return a fourth value, the surface's area vectors (N,3)."""
    dr = radius / n
    if layout == "lattice":
        from solver.reference import box_particles

        X, vol = box_particles([-radius, -radius], [radius, radius], dr, 2)
        r = np.hypot(X[:, 0], X[:, 1])
        keep = r < radius
        return X[keep], vol[keep], np.minimum((r[keep] / dr).astype(int), n - 1)
    if layout == "surface":
        return _surface_rings(radius, n)
    if layout == "lattice_surface":
        return _lattice_and_surface(radius, n)
    X, vol, ring = [], [], []
    for i in range(n):
        ri = (i + 0.5) * dr
        m = max(3, int(round(2 * math.pi * ri / dr)))
        th = 2 * math.pi * (np.arange(m) + 0.5 * (i % 2)) / m
        X.append(np.stack([ri * np.cos(th), ri * np.sin(th), np.zeros(m)], axis=1))
        vol.append(np.full(m, math.pi * ((i + 1) ** 2 - i**2) * dr * dr / m))
        ring.append(np.full(m, i))
    return np.concatenate(X), np.concatenate(vol), np.concatenate(ring)


def _surface_rings(radius, n):
    """A centre particle and rings at ``i Δr`` (``i = 1 … n``, about ``2π i`` particles
    each), so the outer ring lies ON the circle; volumes: the centre's disc of radius
    ``Δr/2``, the annuli between the mid-radii shared out, the outer ring the half annulus
    ``R − Δr/2 … R``, in all ``π R²``. Also returns the outer ring's area vectors
    ``A_a = e_r 2π R / m`` (``Σ_a X_a ⊗ A_a = π R² I`` exactly, the discrete divergence
    theorem the constraints need)."""
    dr = radius / n
    X, vol, ring = [np.zeros((1, 3))], [np.array([math.pi * (0.5 * dr) ** 2])], [np.zeros(1, int)]
    for i in range(1, n + 1):
        ri = i * dr
        m = max(3, int(round(2 * math.pi * i)))
        th = 2 * math.pi * (np.arange(m) + 0.5 * (i % 2)) / m
        X.append(np.stack([ri * np.cos(th), ri * np.sin(th), np.zeros(m)], axis=1))
        outer = min(ri + 0.5 * dr, radius)
        vol.append(np.full(m, math.pi * (outer**2 - (ri - 0.5 * dr) ** 2) / m))
        ring.append(np.full(m, i))
    X, vol, ring = np.concatenate(X), np.concatenate(vol), np.concatenate(ring)
    area = np.zeros_like(X)
    out = ring == n
    area[out] = X[out] / radius * (2 * math.pi * radius / out.sum())
    return X, vol, ring, area


def _lattice_and_surface(radius, n, gap=0.3):
    """Lattice cell centres farther than ``gap Δx`` inside the circle, plus ``round(2π n)``
    evenly spaced particles on it (the way a mesh body can be filled: a lattice inside and
    particles on the surface); volumes: ``Δx²`` inside, the rest of ``π R²`` shared out on
    the surface particles (the solve moves them anyway); layer 0 inside, 1 on the surface;
    and the surface's area vectors ``e_r 2π R / m``. ``gap``: 0.3 measured stable and
    second order (1/Δx 8, 16, 32); with 0.5 lattice nodes come within about half a spacing
    of the surface particles and the disc at 1/Δx = 8 failed (J < 0 after 10 steps)."""
    from solver.reference import box_particles

    dr = radius / n
    X, vol = box_particles([-radius, -radius], [radius, radius], dr, 2)
    keep = np.hypot(X[:, 0], X[:, 1]) < radius - gap * dr
    X, vol = X[keep], vol[keep]
    m = int(round(2 * math.pi * n))
    th = 2 * math.pi * (np.arange(m) + 0.5) / m
    S = np.stack([radius * np.cos(th), radius * np.sin(th), np.zeros(m)], axis=1)
    rest = math.pi * radius**2 - vol.sum()
    Xs = np.concatenate([X, S])
    vols = np.concatenate([vol, np.full(m, rest / m)])
    ring = np.concatenate([np.zeros(len(X), int), np.ones(m, int)])
    area = np.zeros_like(Xs)
    area[len(X):] = S / radius * (2 * math.pi * radius / m)
    return Xs, vols, ring, area


def free_disc(n, p=DISC, reconstruction=True, layout="rings"):
    """Errors of the free disc's radial mode at ``n`` particles across the radius
    (`disc_particles`), over half a period: ``velocity``, ``stress`` (whole disc) and
    ``surface_stress`` (outer layer)."""
    from solver.materials import make_material
    from solver.scene import Scene, Stabilisation
    from solver.simulation import Simulation

    parts = disc_particles(p["radius"], n, layout)
    X, vol, ring = parts[:3]
    mat = make_material("linear_elastic", p["density"], p["youngs_modulus"], p["poisson_ratio"])
    scene = Scene(X, vol, p["radius"] / n, 2, mat, [],
                  initial_displacement=lambda X: disc_exact(X, 0.0, p)[0],
                  stabilisation=Stabilisation(reconstruction=reconstruction),
                  angular_projection=False,
                  surface_area=parts[3] if len(parts) == 4 else None)
    sim = Simulation(scene)
    r = rms_errors_against(sim, lambda X, t: disc_exact(X, t, p), math.pi / disc_constants(p)[4],
                           21, regions={"surface": ring == ring.max()})
    r.update(particles=sim.n)
    return r


# --------------------------------------------------------------------------- free sphere
SPHERE = DISC


def sphere_root(nu):
    """First positive root ``x = ω R / c_p`` of the free sphere's radial-mode equation
    ``x cot x = 1 − (c_p² / 4 c_s²) x²`` (`free_sphere`), ``c_p²/c_s² = 2(1−ν)/(1−2ν)``
    (``ν = 0.3``: ``x = 2.670215``)."""
    r = 2.0 * (1.0 - nu) / (1.0 - 2.0 * nu)

    def f(x):  # x cos x − (1 − r x²/4) sin x: the root of x cot x = … without the poles
        return x * math.cos(x) - (1.0 - 0.25 * r * x * x) * math.sin(x)

    return _first_root(f, 1e-2)


def sphere_constants(p=SPHERE):
    """``(λ, μ, c_p, k, ω)`` of the fundamental radial (breathing) mode of the sphere ``p``."""
    return _mode_constants(p, sphere_root(p["poisson_ratio"]))


def sphere_exact(X, t, p=SPHERE):
    """Exact ``(u, v, σ)`` (N,3), (N,3), (N,3,3) of the free sphere's breathing mode.

    ``u = U j1(k r) cos(ω t) e_r`` (spherical Bessel ``j1``), ``k = ω / c_p``: with
    ``φ = −(U/k) j0(k r)``, ``u = ∇φ`` and ``∇²φ + k² φ = 0``, so Navier's equation
    ``(λ + 2μ) ∇(∇·u) − μ ∇×∇×u = ρ ü`` holds for any ``k`` (``∇×u = 0``). With
    ``j1'(x) = j0(x) − 2 j1(x)/x``: ``ε_rr = U k j1'(kr)``, ``ε_θθ = ε_φφ = U j1(kr)/r``,
    ``tr ε = U k j0(kr)`` and

        σ_rr = U [(λ + 2μ) k j0(kr) − 4μ j1(kr)/r],   σ_θθ = σ_φφ = U [λ k j0(kr) + 2μ j1(kr)/r].

    The free surface ``σ_rr(R) = 0`` with ``j0 = sin x/x``, ``j1 = sin x/x² − cos x/x``
    (``x = kR``) is ``(λ + 2μ) x² sin x = 4μ (sin x − x cos x)``, i.e.
    ``x cot x = 1 − (λ + 2μ) x² / (4μ)`` (`sphere_root`; Love 1927 §195). At the centre
    ``j1(kr)/r → k/3`` and the stress is isotropic. Units: SI; ``X`` (N,3) m, ``t`` s.
    """
    from scipy.special import spherical_jn

    lam, mu, _, k, w = sphere_constants(p)
    U = p["amplitude"]
    r = np.linalg.norm(X, axis=1)
    rs = np.where(r > 0, r, 1.0)
    er = X / rs[:, None]
    er[r == 0] = (1.0, 0.0, 0.0)
    j0, j1 = spherical_jn(0, k * r), spherical_jn(1, k * r)
    j1_r = np.where(r > 0, j1 / rs, k / 3.0)
    c, s = math.cos(w * t), math.sin(w * t)
    u = (U * j1 * c)[:, None] * er
    v = (-U * w * j1 * s)[:, None] * er
    stt = U * c * (lam * k * j0 + 2 * mu * j1_r)
    srr = U * c * ((lam + 2 * mu) * k * j0 - 4 * mu * j1_r)
    sig = (stt[:, None, None] * np.eye(3)[None]
           + (srr - stt)[:, None, None] * np.einsum("ai,aj->aij", er, er))
    return u, v, sig


def cube_sphere_octant(radius, m, quartic=True):
    """Points ON the sphere's positive octant with their outward area vectors: the three
    quarter faces ``x_i = 1`` of the unit cube, each split into ``m × m`` cells of equal
    angle (``y = tan(π u / 4)``), cell centres projected radially (so none lies on a
    coordinate plane: mirror ghosts never coincide with them). ``A_a = e_r R² Ω_a``, ``Ω_a``
    the exact solid angle of the projected cell (``F(a, b) = atan(ab / √(1 + a² + b²))``
    of the rectangle ``[0, a] × [0, b]`` at unit distance, by inclusion–exclusion), so
    ``Σ |A_a| = π R² / 2`` exactly; the set mirrored into all octants is invariant under the
    cube's symmetry group, so ``Σ X_a ⊗ A_a`` over it is isotropic, ``(4π R³/3) I``: the
    discrete divergence theorem `solver.reference.build_reference` needs. Returns
    ``X`` (M,3) and ``A`` (M,3), ``M = 3 m²``."""
    edges = np.tan(0.25 * math.pi * np.arange(m + 1) / m)
    mid = np.tan(0.25 * math.pi * (np.arange(m) + 0.5) / m)

    def F(a, b):
        return np.arctan(a * b / np.sqrt(1.0 + a * a + b * b))

    a0, b0 = np.meshgrid(edges[:-1], edges[:-1], indexing="ij")
    a1, b1 = np.meshgrid(edges[1:], edges[1:], indexing="ij")
    omega = (F(a1, b1) - F(a0, b1) - F(a1, b0) + F(a0, b0)).ravel()
    ya, yb = (g.ravel() for g in np.meshgrid(mid, mid, indexing="ij"))
    X = []
    for axis in range(3):
        p = np.empty((m * m, 3))
        p[:, axis] = 1.0
        p[:, (axis + 1) % 3], p[:, (axis + 2) % 3] = ya, yb
        X.append(p / np.linalg.norm(p, axis=1)[:, None])
    e = np.concatenate(X)
    dS = np.tile(omega, 3)
    if quartic:
        # make the quadrature exact for quartics on the sphere: by the cube's symmetry the
        # only degree-4 harmonic it can miss is the invariant one, q − 3/5 with
        # q = n_x⁴ + n_y⁴ + n_z⁴ (its mean over the sphere is 3/5); dS ← dS (α + β q) keeps
        # the total π/2 (octant, unit sphere) and gives Σ dS q = (3/5)(π/2)
        q = np.sum(e**4, axis=1)
        M = np.array([[dS.sum(), dS @ q], [dS @ q, dS @ q**2]])
        alpha, beta = np.linalg.solve(M, [0.5 * math.pi, 0.3 * math.pi])
        dS = dS * (alpha + beta * q)
    return radius * e, e * (radius**2 * dS)[:, None]


def sphere_particles(radius, n, gap=0.3):
    """The positive octant of a sphere of radius ``R = n Δx``: lattice cell centres farther
    than ``gap Δx`` inside, plus `cube_sphere_octant` points ON the sphere (``m =
    round(π n / 4)`` cells per quarter face: spacing about ``Δx``); volumes ``Δx³`` inside,
    the rest of ``π R³ / 6`` shared out on the surface particles (the consistent solve moves
    them); layer 0 inside, 1 on the surface; and the area vectors (N,3), zero inside.
    Mirror planes ``x = 0``, ``y = 0``, ``z = 0`` complete the sphere (`free_sphere`)."""
    from solver.reference import box_particles

    dx = radius / n
    X, vol = box_particles([0.0, 0.0, 0.0], [radius] * 3, dx, 3)
    keep = np.linalg.norm(X, axis=1) < radius - gap * dx
    X, vol = X[keep], vol[keep]
    S, A = cube_sphere_octant(radius, max(2, int(round(0.25 * math.pi * n))))
    rest = math.pi * radius**3 / 6.0 - vol.sum()
    Xs = np.concatenate([X, S])
    vols = np.concatenate([vol, np.full(len(S), rest / len(S))])
    layer = np.concatenate([np.zeros(len(X), int), np.ones(len(S), int)])
    area = np.concatenate([np.zeros_like(X), A])
    return Xs, vols, layer, area


def free_sphere(n, p=SPHERE, reconstruction=True, gap=0.3, periods=0.5, cfl=0.3,
                layout="surface"):
    """Errors of the free sphere's breathing mode (`sphere_exact`) at ``n = R/Δx``, one
    octant with three symmetry planes, over ``periods`` of the mode: ``velocity``,
    ``stress`` (whole body) and ``surface_stress`` (the outer layer), plus ``particles``
    and ``setup_cpu_s`` (building the reference). ``layout``: ``"surface"``
    (`sphere_particles`: lattice inside, particles ON the sphere with area vectors) or
    ``"lattice"`` (the cell centres inside the sphere: a staircase, with the lattice face
    closure of `solver.boundary.faces`; outer layer: ``r > R − Δx``)."""
    from solver.boundary import Symmetry
    from solver.materials import make_material
    from solver.scene import Scene, Stabilisation
    from solver.simulation import Simulation

    if layout == "lattice":
        from solver.reference import box_particles

        X, vol = box_particles([0.0, 0.0, 0.0], [p["radius"]] * 3, p["radius"] / n, 3)
        r = np.linalg.norm(X, axis=1)
        X, vol = X[r < p["radius"]], vol[r < p["radius"]]
        layer = (np.linalg.norm(X, axis=1) > p["radius"] * (1 - 1 / n)).astype(int)
        area = None
    elif layout == "surface":
        X, vol, layer, area = sphere_particles(p["radius"], n, gap)
    else:
        raise ValueError(f"layout {layout!r}: allowed 'surface', 'lattice'")
    mat = make_material("linear_elastic", p["density"], p["youngs_modulus"], p["poisson_ratio"])
    planes = [Symmetry(point=(0.0, 0.0, 0.0), normal=tuple(e)) for e in np.eye(3)]
    scene = Scene(X, vol, p["radius"] / n, 3, mat, planes,
                  initial_displacement=lambda X: sphere_exact(X, 0.0, p)[0],
                  stabilisation=Stabilisation(reconstruction=reconstruction),
                  angular_projection=False, surface_area=area, cfl=cfl)
    t0 = time.process_time()
    sim = Simulation(scene)
    setup = time.process_time() - t0
    w = sphere_constants(p)[4]
    r = rms_errors_against(sim, lambda X, t: sphere_exact(X, t, p), 2 * math.pi * periods / w,
                           21, regions={"surface": layer == 1})
    r.update(particles=sim.n, setup_cpu_s=setup)
    return r


def cube_sphere_mesh(radius, m):
    """A closed triangulated sphere (`pyvista.PolyData`): the six faces of a cube, each an
    ``m × m`` grid of equal angle (``tan(π u / 4)``, ``u ∈ [−1, 1]``), vertices projected
    onto the sphere of ``radius``, each cell cut into two triangles (outward); vertices
    about ``π R / (2 m)`` apart, any ``m`` (unlike an icosphere's doublings)."""
    import pyvista as pv

    t = np.tan(0.25 * math.pi * np.linspace(-1.0, 1.0, m + 1))
    t[0], t[-1] = -1.0, 1.0  # exactly, so the faces' edge vertices coincide and merge
    U, V = np.meshgrid(t, t, indexing="ij")
    pts, tris = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            p = np.empty(((m + 1) ** 2, 3))
            p[:, axis] = sign
            p[:, (axis + 1) % 3], p[:, (axis + 2) % 3] = U.ravel(), V.ravel()
            i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
            a = (i * (m + 1) + j).ravel() + len(pts) * (m + 1) ** 2
            b, c, d = a + (m + 1), a + (m + 2), a + 1
            t1, t2 = np.stack([a, b, c], 1), np.stack([a, c, d], 1)
            if sign < 0:
                t1, t2 = t1[:, ::-1], t2[:, ::-1]
            pts.append(p)
            tris += [t1, t2]
    P = np.concatenate(pts)
    P = radius * P / np.linalg.norm(P, axis=1)[:, None]
    T = np.concatenate(tris)
    mesh = pv.PolyData(P, np.hstack([np.full((len(T), 1), 3), T]).ravel()).clean()
    return mesh


def mesh_sphere(n, p=SPHERE, layer=True, reconstruction=True, periods=0.5, cfl=0.3):
    """The free sphere's breathing mode on a mesh body: `cube_sphere_mesh` (``m = round(π n
    / 2)``, vertices about ``Δx`` apart) written as an STL, read and filled by
    `solver.geometry.mesh_particles` at ``Δx = R / n`` (``layer``: lattice inside +
    particles on the mesh vertices with the triangles' area vectors; else the cell-centred
    lattice, a staircase closed by the lattice face closure), the whole sphere (no mirror
    planes); errors as `free_sphere` (outer layer: the surface particles, or the lattice
    particles within ``Δx`` of the surface)."""
    import os
    import tempfile

    from solver.geometry import mesh_particles, read_surface
    from solver.materials import make_material
    from solver.scene import Scene, Stabilisation
    from solver.simulation import Simulation

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "sphere.stl")
        cube_sphere_mesh(p["radius"], max(2, int(round(0.5 * math.pi * n)))).save(path)
        mb = mesh_particles(read_surface(path), p["radius"] / n, layer=layer)
    outer = (np.linalg.norm(mb.area, axis=1) > 0) if layer else mb.distance < mb.dx
    mat = make_material("linear_elastic", p["density"], p["youngs_modulus"], p["poisson_ratio"])
    scene = Scene(mb.X, mb.volume, mb.dx, 3, mat, [],
                  initial_displacement=lambda X: sphere_exact(X, 0.0, p)[0],
                  stabilisation=Stabilisation(reconstruction=reconstruction),
                  angular_projection=False, surface_area=mb.area, cfl=cfl)
    t0 = time.process_time()
    sim = Simulation(scene)
    setup = time.process_time() - t0
    w = sphere_constants(p)[4]
    r = rms_errors_against(sim, lambda X, t: sphere_exact(X, t, p), 2 * math.pi * periods / w,
                           21, regions={"surface": outer})
    r.update(particles=sim.n, setup_cpu_s=setup, mesh_volume=mb.mesh_volume)
    return r


# --------------------------------------------------------------------------- the report
def _case(label, res, fn):
    t0 = time.perf_counter()
    rows = [fn(n) for n in res]
    out = dict(case=label, resolutions=list(res), particles=[r["particles"] for r in rows],
               wall_s=time.perf_counter() - t0)
    for key in ("velocity", "stress", "surface_stress"):
        if key in rows[0]:
            e = [r[key] for r in rows]
            out[f"{key}_error"] = e
            out[f"{key}_order"] = list(observed_orders(res, e)) if len(res) > 1 else []
    log(f"convergence: {label}: velocity orders {out['velocity_order']}, stress "
        f"{out['stress_order']}")
    return out


def run(tiny=False, resolutions=None, with_3d=True):
    """The geometry cases: ``(markdown, data)``; ``resolutions`` (the 2-D ones given to the
    command) replace the defaults, 8, 16, 32 for both (``tiny``: 8, 16 and 4, 8). The 3-D
    sphere at R/dx 4, 6, 8 (``tiny``: 4, 6) and the mesh sphere at 3, 4, 5 (not ``tiny``);
    ``with_3d=False`` leaves them out."""
    cube_res = [8, 16] if tiny else [8, 16, 32]
    disc_res = [4, 8] if tiny else [8, 16, 32]
    if resolutions:
        cube_res = disc_res = list(resolutions)
    cases = [_case(f"jittered cube +-{j:.0%} dx", cube_res, lambda n, j=j: jittered_cube(n, j))
             for j in JITTERS]
    cases.append(_case("free disc, radial mode, rings", disc_res, free_disc))
    cases.append(_case("free disc, radial mode, rings on the surface (closed)", disc_res,
                       lambda n: free_disc(n, layout="surface")))
    cases.append(_case("free disc, radial mode, lattice inside + ring on the surface (closed)",
                       disc_res, lambda n: free_disc(n, layout="lattice_surface")))
    cases.append(_case("free disc, radial mode, lattice", disc_res,
                       lambda n: free_disc(n, layout="lattice")))
    # 3-D: 1/dx here is R/dx (the sphere's own sizes: the consistent solve is a sparse LU);
    # an empty 3-D list (``--resolutions-3d ""``) leaves them out
    sphere_res = [] if with_3d is False else [4, 6] if tiny else [4, 6, 8]
    if sphere_res:
        cases.append(_case("3-D free sphere, breathing mode, octant, lattice inside + "
                           "cube-sphere layer on the sphere (closed)", sphere_res, free_sphere))
        cases.append(_case("3-D free sphere, breathing mode, octant, lattice (staircase)",
                           sphere_res, lambda n: free_sphere(n, layout="lattice")))
    if sphere_res and not tiny:
        cases.append(_case("3-D free sphere, breathing mode, mesh body (cube-sphere STL), "
                           "surface=mesh (closed)", [3, 4, 5], mesh_sphere))
        cases.append(_case("3-D free sphere, breathing mode, mesh body (cube-sphere STL), "
                           "surface=lattice (staircase)", [3, 4, 5],
                           lambda n: mesh_sphere(n, layer=False)))
    rows = []
    for c in cases:
        surf = c.get("surface_stress_error")
        rows.append([c["case"], ", ".join(map(str, c["resolutions"])),
                     ", ".join(fmt(e) for e in c["velocity_error"]),
                     ", ".join(f"{o:.2f}" for o in c["velocity_order"]),
                     ", ".join(fmt(e) for e in c["stress_error"]),
                     ", ".join(f"{o:.2f}" for o in c["stress_order"]),
                     (", ".join(fmt(e) for e in surf) + " (orders "
                      + ", ".join(f"{o:.2f}" for o in c["surface_stress_order"]) + ")")
                     if surf else "", fmt(c["wall_s"])])
    x = disc_root(DISC["poisson_ratio"])
    md = ("\nGeometry cases (2-D plane strain, h/dx = 1.3, reconstruction on; irregular sets "
          "with consistent pair vectors and volumes): the jittered low-dispersion cube (shear "
          "mode, particles moved by up to the given fraction of dx) and the fundamental radial "
          f"mode of a free disc (R = {DISC['radius']} m, nu = {DISC['poisson_ratio']}, "
          f"omega R / c_p = {x:.6f}; 1/dx = particles across the radius, on concentric rings "
          "(irregular, consistent), on rings whose outer ring lies on the circle (the surface "
          "closed: sum_b C_ab = -N_a dS_a there) or on a lattice (cell centres inside: a "
          "staircase surface)); and in 3-D the breathing mode of a free sphere (omega R / c_p "
          f"= {sphere_root(SPHERE['poisson_ratio']):.6f}; 1/dx = R/dx), one octant with three "
          "symmetry planes or the whole sphere as a mesh body. "
          "Errors as above; 'outer-layer stress' is the RMS error of sigma on the outermost "
          "layer (the free-surface layer) relative to the whole disc's stress amplitude.\n\n"
          + md_table(["case", "1/dx", "velocity error", "velocity orders", "stress error",
                      "stress orders", "outer-layer stress error", "wall s"], rows) + "\n")
    return md, {"cases": cases, "disc": dict(DISC, root=x),
                "sphere": dict(SPHERE, root=sphere_root(SPHERE["poisson_ratio"]))}


def extend(report, tiny=False, resolutions=None, resolutions_3d=None):
    """Append the geometry cases to the convergence `Report` (markdown and ``data``); an
    empty ``resolutions_3d`` (the command's 3-D list) leaves the 3-D cases out."""
    md, data = run(tiny, resolutions, with_3d=resolutions_3d is None or bool(resolutions_3d))
    report.markdown += md
    report.data["geometry"] = data
    return report
