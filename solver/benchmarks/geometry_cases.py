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
    from scipy.optimize import brentq
    from scipy.special import j0, j1

    c = (1.0 - 2.0 * nu) / (1.0 - nu)

    def f(x):
        return x * j0(x) - c * j1(x)

    xs = np.linspace(1e-3, 10.0, 2000)
    fs = f(xs)
    i = int(np.flatnonzero(np.sign(fs[:-1]) != np.sign(fs[1:]))[0])
    return brentq(f, xs[i], xs[i + 1], xtol=1e-15)


def disc_constants(p=DISC):
    """``(λ, μ, c_p, k, ω)`` of the fundamental radial mode of the disc ``p``."""
    from solver.materials import lame

    lam, mu = lame(p["youngs_modulus"], p["poisson_ratio"])
    cp = math.sqrt((lam + 2 * mu) / p["density"])
    k = disc_root(p["poisson_ratio"]) / p["radius"]
    return lam, mu, cp, k, k * cp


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


def run(tiny=False, resolutions=None):
    """The geometry cases: ``(markdown, data)``; ``resolutions`` (the 2-D ones given to the
    command) replace the defaults, 8, 16, 32 for both (``tiny``: 8, 16 and 4, 8)."""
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
          "staircase surface)). "
          "Errors as above; 'outer-layer stress' is the RMS error of sigma on the outermost "
          "layer (the free-surface layer) relative to the whole disc's stress amplitude.\n\n"
          + md_table(["case", "1/dx", "velocity error", "velocity orders", "stress error",
                      "stress orders", "outer-layer stress error", "wall s"], rows) + "\n")
    return md, {"cases": cases, "disc": dict(DISC, root=x)}


def extend(report, tiny=False, resolutions=None):
    """Append the geometry cases to the convergence `Report` (markdown and ``data``)."""
    md, data = run(tiny, resolutions)
    report.markdown += md
    report.data["geometry"] = data
    return report
