"""Notched plate with a hole: a pin-loaded plate whose crack runs from a notch into a hole.

Purpose: crack path through a structure: notch -> hole -> free edge.
Ambati et al. (2015) geometry: plate 65 x 120 mm (plane strain), 10 mm notch from the left
edge at y = 65 mm, hole of radius 10 mm at (36.5, 51) mm, pins of radius 5 mm at (20, 20)
and (20, 100) mm. Stand-in for the pins: the particles inside each pin circle are a rigid
pin bonded to the plate (prescribed velocity): the lower pin held, the upper pulled up at
`pin_velocity` = 0.5 m/s from t = 0. Material of the slides: rho = 2000 kg m-3,
E = 59.83 GPa (benchmarks.md [check]: 5.98 GPa in the quasi-static original), nu = 0.22,
sigma_max = 80 MPa; no fracture energy is given there, so G_f defaults to 0 (strength
criterion only). Cracks are not inserted within 3 spacings of the pins.
Expected: the path runs from the notch tip into the hole, then from the hole to the right edge.
Reference: ../shared/reference/benchmarks.md section 9; the talk's notched-plate slide.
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
from solver.scene import Scene, TimeFunction, Velocity

W, H = 0.065, 0.12
HOLE, R_HOLE = (0.0365, 0.051), 0.010
PINS, R_PIN = ((0.020, 0.020), (0.020, 0.100)), 0.005
NOTCH_Y, NOTCH_LEN = 0.065, 0.010

PARAMETERS = standard_parameters(
    resolution=65, resolution_help="particles across the 65 mm width (0.065 m / dx)",
    t_end=3e-4, frames=31, resolution_lo=20, resolution_hi=1000, angular_projection=False,
) + material_parameters(model="linear_elastic", density=2000.0, youngs_modulus=59.83e9,
                        poisson_ratio=0.22) + fracture_parameters(
    sigma_max=80e6, fracture_energy=0.0) + [
    Param("pin_velocity", 0.5, "float", "m s-1", "upward speed of the upper pin", lo=0.0,
          hi=100.0, live=True, rebuild=False),
]


def build(P):
    dx = W / P["resolution"]
    X, vol = box_particles([0.0, 0.0], [W, round(H / dx) * dx], dx, 2)
    keep = np.hypot(X[:, 0] - HOLE[0], X[:, 1] - HOLE[1]) > R_HOLE
    X, vol = X[keep], vol[keep]

    def pin(i):
        return lambda X: np.hypot(X[:, 0] - PINS[i][0], X[:, 1] - PINS[i][1]) < R_PIN

    def allowed(X):
        return np.all([np.hypot(X[:, 0] - px, X[:, 1] - py) > R_PIN + 3 * dx for px, py in PINS],
                      axis=0)

    bcs = [Velocity(region=pin(0), components=(0, 1), name="lower_pin"),
           Velocity(region=pin(1), value=(0, P["pin_velocity"], 0), time=TimeFunction(),
                    components=(0, 1), name="upper_pin")]
    y = round(NOTCH_Y / dx) * dx  # between two particle rows
    fr = fracture_from(P, precracks=[((-dx, y), (NOTCH_LEN, y))], origin=(NOTCH_LEN, y),
                       region=allowed)
    return Scene(X, vol, dx, 2, material_from(P), bcs, fracture=fr, **scene_options(P))


def cracked_into_hole(sim):
    """1 once a cracked particle lies within two spacings of the hole's edge, else 0."""
    c = np.nonzero(sim.crack)[0]
    r = np.hypot(sim.X[c, 0] - HOLE[0], sim.X[c, 1] - HOLE[1])
    return float(np.any(r < R_HOLE + 2 * sim.ref.dx))


def cracked_to_edge(sim):
    """1 once a cracked particle lies within two spacings of the right edge, else 0."""
    c = np.nonzero(sim.crack)[0]
    return float(np.any(sim.X[c, 0] > W - 2 * sim.ref.dx))


PROBES = {"cracked_into_hole": cracked_into_hole, "cracked_to_edge": cracked_to_edge}

#: expected at the end (`solver.presets.ExpectedRange`): the path reaches the hole and then
#: the right edge (both flags 1)
EXPECTED = {
    "cracked_into_hole": {"range": (1.0, 1.0), "unit": "1",
                          "source": "../shared/reference/benchmarks.md section 9 (Ambati et al. "
                                    "2015: from the notch into the hole, then to the edge)"},
    "cracked_to_edge": {"range": (1.0, 1.0), "unit": "1",
                        "source": "../shared/reference/benchmarks.md section 9 (Ambati et al. "
                                  "2015: from the notch into the hole, then to the edge)"},
}


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
