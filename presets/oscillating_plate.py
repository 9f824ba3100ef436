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
Expected: measured at dx = H/10, sphinxsys clamp, 1 s, Saint Venant-Kirchhoff: period 0.269 s
(+5.9 % on the thin-plate small-amplitude 0.254 s; SPHinXsys 0.278 s, whose clamp holds only a
frame around its insert), first tip peak 0.1106 m (SPHinXsys 0.1130 m), amplitude kept 0.993
over 3 periods (0.7 % lost; the linear model kept 0.996); the same to four digits at CFL 0.3,
0.5, 0.6 and 0.7 (`solidsph bench work-precision --plate-cfls 0.3,0.5,0.6,0.7,0.8`).
CFL: default 0.5, from the largest energy-stable CFL of this preset (the ballistic energy
rising above its start within 0.03-0.1 s marks the unstable ones): between 0.6 and 0.7 at
H/4, 0.7 and 0.8 at H/6 and H/20, 0.8 and 0.9 at H/10 (0.9 fails at step 52); 0.5 keeps a
margin of at least 17 % over the whole resolution range and takes 0.6 of the steps of 0.3.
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
    t_end=1.0, frames=201, cfl=0.5, resolution_lo=4, resolution_hi=80, angular_projection=False,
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
