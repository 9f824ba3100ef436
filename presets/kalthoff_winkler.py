"""Kalthoff-Winkler: a steel plate with two edge notches hit between them (mode II loading).

Purpose: crack initiation under shear loading and the crack angle (about 70 deg).
Plate 100 x 200 mm with two 50 mm notches 50 mm apart from the impacted edge; half model
(symmetry plane on the centre line y = 0, this model is y in [0, 100] mm), the notch is a
zero-width cut along y = 25 mm from x = 0 to x = 50 mm (the experiment's 0.3 mm slot is
below the spacing). The edge segment between the notches (x = 0, 0 <= y < 25 mm) moves at
16.5 m/s in x, ramped over 1 us (prescribed velocity on the first particle layer, the
projectile as a rigid velocity source). E = 190 GPa, nu = 0.3, rho = 8000 kg m-3,
G_c = 22.13 kJ m-2, plane strain, 80 us. The strength defaults to 1 GPa so that the energy
rule (sigma_c = sqrt(E' G_f / (pi dx)), 1.21 GPa at dx = 1 mm) decides.
Expected: a crack leaves the notch tip at about 70 deg to the notch line (measured here from
the +x direction, the notch line pointing away from the impact), running away from the
impacted segment. Probe `crack_angle` (5-25 mm from the tip): 65.3 / 71.5 deg measured at
resolution 100 / 200 with both crack faces alike and the normal column of F reset at
insertion (docs/benchmarks.md section 6.4; 65.6 / 69.6 deg with F kept, section 6.2; 71.5 deg
while the failed particle carried the jump state; 78-79 deg with
`--set fracture.cohesive=false`, which keeps the jump state).
Reference: ../shared/reference/benchmarks.md section 9 (Kalthoff & Winkler 1988; the
phase-field and peridynamics studies quoting about 70 deg).
"""

import math

from solver.observers import crack_angle as _crack_angle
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
from solver.scene import Scene, Symmetry, TimeFunction, Velocity

SIDE, NOTCH_Y, NOTCH_LEN = 0.1, 0.025, 0.05

PARAMETERS = standard_parameters(
    resolution=100, resolution_help="particles across the 100 mm plate width (0.1 m / dx)",
    t_end=80e-6, frames=41, resolution_lo=20, resolution_hi=1000, angular_projection=False,
) + material_parameters(model="linear_elastic", density=8000.0, youngs_modulus=190e9,
                        poisson_ratio=0.3) + fracture_parameters(
    sigma_max=1e9, fracture_energy=22.13e3) + [
    Param("impact_velocity", 16.5, "float", "m s-1", "speed of the impacted edge segment",
          lo=0.0, hi=1000.0, live=True, rebuild=False),
    Param("ramp_time", 1e-6, "float", "s", "rise time of the impact velocity", lo=0.0,
          live=True, rebuild=False),
]


def build(P):
    dx = SIDE / P["resolution"]
    X, vol = box_particles([0.0, 0.0], [SIDE, SIDE], dx, 2)
    bcs = [Symmetry(point=(0, 0, 0), normal=(0, -1, 0), name="centre_line"),
           Velocity(region=lambda X: (X[:, 0] < dx) & (X[:, 1] < NOTCH_Y),
                    value=(P["impact_velocity"], 0, 0),
                    time=TimeFunction.ramp_hold(P["ramp_time"]), components=(0,),
                    name="impact")]
    # the notch sits between two particle rows when NOTCH_Y / dx is whole: shift it by a
    # hair otherwise so no particle lies on it
    ny = NOTCH_Y / dx
    y = NOTCH_Y if abs(ny - round(ny)) < 1e-9 else (math.floor(ny) + 0.0) * dx
    fr = fracture_from(P, precracks=[((-dx, y), (NOTCH_LEN, y))], origin=(NOTCH_LEN, y),
                       region=lambda X: X[:, 1] > 3 * dx)
    return Scene(X, vol, dx, 2, material_from(P), bcs, fracture=fr, **scene_options(P))


def crack_angle(sim):
    """Angle (deg) of the crack leaving the notch tip, from +x, over 5-25 mm from the tip."""
    return _crack_angle(sim, 5e-3, 25e-3)


PROBES = {"crack_angle": crack_angle}

#: expected final crack angle (`solver.presets.ExpectedRange`): "about 70 deg" in the
#: reference, read here as 65-75 deg (this preset's tolerance for "about"); measured 65.3 /
#: 71.5 deg at resolution 100 / 200 (at 100 within about 1 deg of the bound: section 6.4),
#: 78.0-78.6 deg with fracture.cohesive=false (outside)
EXPECTED = {
    "crack_angle": {"range": (65.0, 75.0), "unit": "degree",
                    "source": "../shared/reference/benchmarks.md section 9 (about 70 deg); "
                              "docs/benchmarks.md section 6.4 (65.3 / 71.5 deg measured)"},
}


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
