"""Plate with a hole, notch position study: where the notch sits decides the crack path.

Purpose: the slides' comparison with element deletion, pseudo-spring SPH and DEM.
Geometry not recovered (benchmarks.md [check]); this is a stand-in: plate 40 x 60 mm (plane
strain), central hole of radius 5 mm at (20, 30) mm, a 10 mm edge notch from the left edge at
`notch_position` = 5, 10 or 15 mm below the hole's centre line; normal traction on the top and
bottom edges, a step of 22, 26 or 28 MPa for the three positions (the slides' values) times
`traction_scale`. rho = 2700 kg m-3, E = 71.4 GPa, nu = 0.25, S_max = 344.862 MPa (the
slides); no fracture energy is given, so G_f defaults to 0. Cracks are not inserted within
3 spacings of the loaded edges. 40 us.
Expected: (slides, qualitative) the crack leaves the notch tip and is drawn towards the hole;
the farther the notch from the hole, the less it deviates.
Reference: ../shared/reference/benchmarks.md section 9; the talk's last fracture slide.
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
from solver.scene import Scene, Traction

W, H = 0.04, 0.06
HOLE, R_HOLE, NOTCH_LEN = (0.02, 0.03), 0.005, 0.010
TRACTION = {"5": 22e6, "10": 26e6, "15": 28e6}

PARAMETERS = standard_parameters(
    resolution=80, resolution_help="particles across the 40 mm width (0.04 m / dx)",
    t_end=40e-6, frames=41, resolution_lo=20, resolution_hi=1000, angular_projection=False,
) + material_parameters(model="linear_elastic", density=2700.0, youngs_modulus=71.4e9,
                        poisson_ratio=0.25) + fracture_parameters(
    sigma_max=344.862e6, fracture_energy=0.0) + [
    Param("notch_position", "10", "choice", "mm", "notch distance below the hole's centre line",
          choices=tuple(TRACTION)),
    Param("traction_scale", 1.0, "float", "", "multiplier of the slides' traction for the position",
          lo=0.0, hi=100.0, live=True, rebuild=False),
]


def build(P):
    dx = W / P["resolution"]
    X, vol = box_particles([0.0, 0.0], [W, round(H / dx) * dx], dx, 2)
    Ht = X[:, 1].max() + 0.5 * dx
    keep = np.hypot(X[:, 0] - HOLE[0], X[:, 1] - HOLE[1]) > R_HOLE
    X, vol = X[keep], vol[keep]
    s = TRACTION[P["notch_position"]] * P["traction_scale"]
    bcs = [Traction(point=(0, Ht, 0), normal=(0, 1, 0), value=(0, s, 0), name="top"),
           Traction(point=(0, 0, 0), normal=(0, -1, 0), value=(0, -s, 0), name="bottom")]
    y = round((HOLE[1] - float(P["notch_position"]) * 1e-3) / dx) * dx
    fr = fracture_from(P, precracks=[((-dx, y), (NOTCH_LEN, y))], origin=(NOTCH_LEN, y),
                       region=lambda X: (X[:, 1] > 3 * dx) & (X[:, 1] < Ht - 3 * dx))
    return Scene(X, vol, dx, 2, material_from(P), bcs, fracture=fr, **scene_options(P))


def crack_end_distance_to_hole(sim):
    """Distance (m) from the crack tip to the hole's edge (negative inside: never)."""
    from solver.observers import crack_tip

    tip, d = crack_tip(sim)
    if d == 0.0:
        return float("nan")
    return float(np.hypot(tip[0] - HOLE[0], tip[1] - HOLE[1]) - R_HOLE)


PROBES = {"tip_to_hole": crack_end_distance_to_hole}

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
