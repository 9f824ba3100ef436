"""Mixed-mode beam impact: an offset-notched concrete beam in three-point bending.

Purpose: mixed-mode dynamic crack growth; where the crack starts depends on the notch offset.
John & Shah offset-notch three-point bend (stand-in geometry, benchmarks.md marks it
[check]): beam 228.6 x 76.2 mm (plane strain), span 203.2 mm on two rollers (zero vertical
velocity on the bottom particles within a spacing of x = +-101.6 mm from mid-span), notch
19 mm deep from the bottom edge at `offset` (gamma) times the half span from mid-span; the
impactor is a vertical velocity on the top particles within 1.5 spacings of mid-span,
ramped to V0 = 0.06 m/s over t0 = 1.96e-4 s (the slides' V(t)). rho = 2400 kg m-3,
E = 31.37 GPa, nu = 0.2, sigma_max = 10.45 MPa, G_f = 19.58 N/m (the slides). Cracks are
not inserted within 5 spacings of the rollers and the impactor.
Expected: for a small offset the crack grows from the notch tip and curves towards the load
point; for a large offset it nucleates at mid-span instead.
Reference: ../shared/reference/benchmarks.md section 9; the talk's "Dynamic Fracture"
mixed-mode slide.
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

DEPTH, LENGTH, HALF_SPAN, NOTCH = 0.0762, 0.2286, 0.1016, 0.019

PARAMETERS = standard_parameters(
    resolution=38, resolution_help="particles across the 76.2 mm depth (0.0762 m / dx)",
    t_end=1.2e-3, frames=31, resolution_lo=10, resolution_hi=400, angular_projection=False,
) + material_parameters(model="linear_elastic", density=2400.0, youngs_modulus=31.37e9,
                        poisson_ratio=0.2) + fracture_parameters(
    sigma_max=10.45e6, fracture_energy=19.58) + [
    Param("offset", 0.5, "float", "", "notch offset gamma: distance from mid-span over the half span",
          lo=0.0, hi=0.9),
    Param("impact_velocity", 0.06, "float", "m s-1", "impactor speed V0 (downward)", lo=0.0,
          hi=100.0, live=True, rebuild=False),
    Param("ramp_time", 1.96e-4, "float", "s", "impactor ramp time t0", lo=0.0, live=True,
          rebuild=False),
]


def build(P):
    dx = DEPTH / P["resolution"]
    nx = round(LENGTH / dx)
    L = nx * dx
    X, vol = box_particles([0.0, 0.0], [L, P["resolution"] * dx], dx, 2)
    D = P["resolution"] * dx
    xc = 0.5 * L
    sup = [xc - HALF_SPAN, xc + HALF_SPAN]
    xn = xc + round(P["offset"] * HALF_SPAN / dx) * dx  # between two particle columns

    def rollers(X):
        return (X[:, 1] < dx) & ((np.abs(X[:, 0] - sup[0]) < dx) | (np.abs(X[:, 0] - sup[1]) < dx))

    def impactor(X):
        return (X[:, 1] > D - dx) & (np.abs(X[:, 0] - xc) < 1.5 * dx)

    def allowed(X):
        far = np.ones(len(X), bool)
        for x0, y0 in ((sup[0], 0.0), (sup[1], 0.0), (xc, D)):
            far &= np.hypot(X[:, 0] - x0, X[:, 1] - y0) > 5 * dx
        return far

    bcs = [Velocity(region=rollers, components=(1,), name="rollers"),
           Velocity(region=impactor, value=(0, -P["impact_velocity"], 0),
                    time=TimeFunction.ramp_hold(P["ramp_time"]), components=(1,), name="impactor")]
    fr = fracture_from(P, precracks=[((xn, -dx), (xn, NOTCH))], origin=(xn, NOTCH),
                       reference_direction=(0.0, 1.0, 0.0), region=allowed)
    return Scene(X, vol, dx, 2, material_from(P), bcs, fracture=fr, **scene_options(P))


def crack_start_x(sim):
    """x (m, from mid-span) of the first cracked particle; nan before any crack."""
    c = np.nonzero(sim.crack)[0]
    if c.size == 0:
        return float("nan")
    first = c[np.nanargmin(sim.crack_time[c])]
    return float(sim.X[first, 0] - 0.5 * (sim.X[:, 0].min() + sim.X[:, 0].max()))


PROBES = {"crack_start_x": crack_start_x}

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
