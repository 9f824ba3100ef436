"""Oscillating plate: 2-D cantilever released with the velocity of its first bending mode.

Purpose: the common SPH solid benchmark (Gray, Monaghan & Swift 2001), to compare period,
amplitude and run time with displacement-based SPH codes. Geometry and material of PySPH's
`solid_mech.oscillating_plate`: plate L = 0.2 m, H = 0.02 m, E = 2 MPa, nu = 0.3975,
rho = 1000, initial transverse velocity Vf c0 f(x) of the first mode (kL = 1.875), Vf = 0.05,
c0 = sqrt(E / (3 (1 - 2 nu) rho)), default dx = H/10, 1 s simulated. Plane strain.
Clamp variants: `pysph` holds a further L/4 = 0.05 m of plate behind x = 0 (PySPH uses wall
particles there; here that part belongs to the body and is held at zero velocity;
rounded to whole spacings at odd resolutions);
`sphinxsys` holds a 0.06 m base region that belongs to the body (SPHinXsys
`test_2d_oscillating_beam`). Particles are cell-centred, so the tip probe averages the last
column (x = L - dx/2) rather than a particle at mid-thickness.
Material: Saint Venant-Kirchhoff by default, geometrically nonlinear like SPHinXsys's
`test_2d_oscillating_beam` (the linear model is exactly linear in the p-F form: no geometric
nonlinearity at any amplitude).
Expected: measured at dx = H/10, sphinxsys clamp, 1 s, Saint Venant-Kirchhoff, Verlet
(`auto`), CFL 0.69 (2026-12-24): period 0.2637 s from the zero crossings (+3.8 % on the
thin-plate small-amplitude 0.254 s; SPHinXsys 0.278 s, whose clamp holds only a frame around
its insert), first tip peak 0.1088 m (SPHinXsys 0.1130 m), amplitude kept 0.9962 over 3.5
periods, 45 937 steps; CFL 0.6 gave the same period to 8 digits (0.26372493 s) and amplitude
kept to 5 (0.996191 against 0.996193) in 52 805 steps (0.87 of the steps, 0.86 of the CPU).
CFL: default 0.69, 8.0 % below the lowest energy-stability edge measured with Verlet and the
closure closing every resolution (bisection, the ballistic energy B - W checked after every
step; unstable = B above B(0) by more than 1e-5 within 0.1 s at H/4-H/10, 0.05 s at H/20,
0.03 s at H/40; docs/benchmarks.md, "Plate CFL under Verlet"): as the CFL number the edge
lies between 0.75 and 0.7625 at H/4 (dt_scale 0.745), 0.77 and 0.785 at H/6, 0.79 and 0.80 at
H/10 (dt_scale 0.835), 0.78 and 0.80 at H/20 (0.8355), 0.77 and 0.78 at H/40 (0.8345); 0.69
keeps 8.0-9.5 % at H/4, 10-12 % at H/6 and H/40, 11-14 % at H/20, 13-14 % at H/10. H/4 and
H/6 stay stable over 1 s at 0.75. H/80 (dt_scale 0.79): 0.69 stable over 0.01 s (3705
steps), its edge not measured. RK2 (`--set integrator=rk2`, and the fallback below) has its
own edges (0.74-0.79 at H/4, 0.79-0.84 at H/6 and H/10; those at H/20 and H/40 were measured before
the closure closed them): 0.69 keeps 7 % at H/4 and 13 % at H/6-H/10 below the brackets'
lower ends, and is energy-stable with RK2 at H/20 over 0.05 s (max excess 1.1e-7) and H/40
over 0.03 s (1.4e-8) (docs/benchmarks.md, "Plate time step" and "Plate CFL under Verlet").
Integrator: `auto`, i.e. Stormer-Verlet with this elastic material (one gradient and one
momentum pass per step against RK2's two of each: 0.52-0.56 of RK2's CPU time at H/10, the
same period to 8 digits and amplitude kept to 5; second order in time in the conservative
part, first order in the upwind term, which at a fixed CFL still converges at second order
in dx: docs/method-decisions.md, docs/benchmarks.md 7.11). A model that carries H or J, or a
plastic one, falls back to RK2 (at this CFL: see the RK2 edges above).
Reference: ../shared/reference/benchmarks.md section 6; tip series of the peers in
../shared/reference/data/oscillating_plate_tip_*.csv.
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, Velocity

LENGTH = 0.2
THICKNESS = 0.02
KL = 1.875

PARAMETERS = standard_parameters(
    resolution=10, resolution_help="particles across the plate thickness H = 0.02 m (H / dx)",
    t_end=1.0, frames=201, cfl=0.69, resolution_lo=4, resolution_hi=80, angular_projection=False,
    integrator="auto",
) + material_parameters(model="saint_venant_kirchhoff", density=1000.0, youngs_modulus=2e6,
                        poisson_ratio=0.3975) + [
    Param("clamp", "pysph", "choice", "", "held region: L/4 behind x = 0 (pysph) or 0.06 m (sphinxsys)",
          choices=("pysph", "sphinxsys")),
    Param("vf", 0.05, "float", "", "initial tip speed over c0 (Vf)", lo=0.0, hi=1.0),
]


def mode_velocity(x, P):
    """Transverse initial velocity of the first cantilever mode (m/s), zero for x <= 0."""
    E, nu, rho = P["material.youngs_modulus"], P["material.poisson_ratio"], P["material.density"]
    c0 = np.sqrt(E / (3.0 * (1.0 - 2.0 * nu) * rho))
    k = KL / LENGTH
    M = np.sin(KL) + np.sinh(KL)
    N = np.cos(KL) + np.cosh(KL)
    Q = 2.0 * (np.cos(KL) * np.sinh(KL) - np.sin(KL) * np.cosh(KL))
    f = (M * (np.cos(k * x) - np.cosh(k * x)) - N * (np.sin(k * x) - np.sinh(k * x))) / Q
    return np.where(x > 0, P["vf"] * c0 * f, 0.0)


def build(P):
    dx = THICKNESS / P["resolution"]
    clamp = LENGTH / 4.0 if P["clamp"] == "pysph" else 0.06
    clamp = max(1, round(clamp / dx)) * dx  # whole spacings (odd resolutions round it)
    X, vol = box_particles([-clamp, -THICKNESS / 2], [LENGTH, THICKNESS / 2], dx, 2)

    def v0(X):
        v = np.zeros((len(X), 3))
        v[:, 1] = mode_velocity(X[:, 0], P)
        return v

    held = Velocity(region=lambda X: X[:, 0] < 0.0, name="clamp")
    return Scene(X, vol, dx, 2, material_from(P), [held], initial_velocity=v0, **scene_options(P))


def tip_y(sim):
    """Mean y displacement (m) of the last column of particles (x = L - dx/2)."""
    tip = sim.X[:, 0] > LENGTH - sim.ref.dx
    return float(np.mean(sim.x[tip, 1] - sim.X[tip, 1]))


PROBES = {"tip_y": tip_y}

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
