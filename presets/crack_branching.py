"""Crack branching plate: a pre-cracked glass plate pulled apart on its long edges.

Purpose: dynamic crack growth, tip speed against the Rayleigh speed, crack branching.
Plate 100 x 40 mm (plane strain), pre-crack along mid-height from the left edge to the
centre; E = 32 GPa, nu = 0.2, rho = 2450 kg m-3, G_c = 3 J m-2 (Song 2008, Borden 2012);
the slides' strength S_max = 7.3485 MPa; traction 1 MPa normal to the top and bottom
edges, either a step (`loading=step`) or the slides' ramp t_y = 1 MPa t / t0 with
t0 = 0.515 us (`loading=ramp`); 80 us. A particle cracks at max(S_max, sqrt(E' G_c / (pi dx))):
the G_c rule governs for dx below 0.59 mm (resolution above 170, the default 200);
`--set fracture.sigma_max=1e6` lets it govern at every resolution. The cohesive rule
(`fracture.cohesive`, default on) pays what an insertion's release leaves of G_c dx from
the opening of the faces. Both crack faces are alike (the crack runs between the failed
particle and its mate, no jump state), so the plate stays mirror-symmetric about the
pre-crack's line. Measured (docs/benchmarks.md section 6.4, resolution 200, the normal
column of F reset at insertion), step: two mirror-image arms from 32 us at 28 deg to the
line, tip speed at most 0.48 c_R (median 0.32), 93 % of G_c x crack length dissipated, the
arms at x = 93.75 mm at 80 us (no arm at the right edge); ramp: arms from 32 us at 32 deg,
at x = 92.75 mm at 80 us. Without the cohesive rule (the jump state) the crack runs straight
to the edge by 54 us.
Cracks may start anywhere except within three
spacings of the loaded edges (traction edge effects). Plane-strain c_R = 2119 m s-1 (exact
Rayleigh equation; benchmarks.md quotes 2125).
Expected: (references, second hand) initiation about 10 us, branching about 30-35 us, tip
speed below c_R (phase-field plateaus near 0.5-0.6 c_R), branch angle about 30 deg, two arms
reaching the right edge by about 75-80 us; higher load (2, 3 MPa) branches earlier.
Reference: ../shared/reference/benchmarks.md section 9; method.md section 7.
"""

import numpy as np

from solver.params import Param
from solver.presets import (
    fracture_from,
    fracture_parameters,
    material_from,
    material_parameters,
    scene_options,
    standard_parameters,
)
from solver.reference import box_particles
from solver.scene import Scene, TimeFunction, Traction

WIDTH, HEIGHT = 0.1, 0.04

PARAMETERS = standard_parameters(
    resolution=200, resolution_help="particles across the 100 mm width (0.1 m / dx)",
    t_end=80e-6, frames=41, resolution_lo=20, resolution_hi=2000, angular_projection=False,
) + material_parameters(model="linear_elastic", density=2450.0, youngs_modulus=32e9,
                        poisson_ratio=0.2) + fracture_parameters(
    sigma_max=7.3485e6, fracture_energy=3.0) + [
    Param("traction", 1e6, "float", "Pa", "normal traction on the top and bottom edges",
          lo=0.0, hi=1e9, live=True, rebuild=False),
    Param("loading", "step", "choice", "", "step traction, or the slides' linear ramp over t0",
          choices=("step", "ramp")),
    Param("ramp_time", 0.515e-6, "float", "s", "t0 of the ramp loading", lo=0.0, lo_open=True),
]


def build(P):
    dx = WIDTH / P["resolution"]
    ny = 2 * max(2, round(HEIGHT / dx / 2))  # even: the pre-crack runs between two rows
    H = ny * dx
    X, vol = box_particles([0.0, 0.0], [WIDTH, H], dx, 2)
    t = TimeFunction.ramp_hold(P["ramp_time"] if P["loading"] == "ramp" else 0.0)
    s = P["traction"]
    bcs = [Traction(point=(0, H, 0), normal=(0, 1, 0), value=(0, s, 0), time=t, name="top"),
           Traction(point=(0, 0, 0), normal=(0, -1, 0), value=(0, -s, 0), time=t, name="bottom")]
    fr = fracture_from(P, precracks=[((-dx, H / 2), (WIDTH / 2, H / 2))],
                       origin=(WIDTH / 2, H / 2),
                       region=lambda X: np.abs(X[:, 1] - H / 2) < H / 2 - 3 * dx)
    return Scene(X, vol, dx, 2, material_from(P), bcs, fracture=fr, **scene_options(P))


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
