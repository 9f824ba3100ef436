"""Coining: a soft plastic billet pressed by a rigid die with an embossed profile (2-D).

Purpose: large plastic flow under a moving rigid die. Material of the slides: Hencky von
Mises, rho0 = 8930, E = 1 MPa, nu = 0.3, yield 250 Pa, hardening 1000 Pa; die velocity ramped
linearly to V0 = 10 m/s over t0 = 6e-4 s, then held.
Stand-in geometry (the slides' is not recoverable, benchmarks.md section 8): a plane-strain
rectangular billet 0.2 m wide and 0.1 m high on a fixed rigid frictionless base (y = 0),
half model with a symmetry plane at x = 0; a flat rigid frictionless die over the top
carrying an embossed block (`emboss_width` wide, `emboss_height` deep, centred) that
touches the billet at t = 0; the flat part meets the billet once the block has sunk
`emboss_height`. Contact is frictionless and separating (particles may leave the die).
Expected: the block indents the billet, material flows sideways and up around it, plastic
strain concentrates under the block's edges; the die's reaction force grows with
indentation.
Reference: ../shared/reference/benchmarks.md section 8; the SPHERIC talk
(../shared/reference/000_53fdd37506ca5907.txt).
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import RigidWall, Scene, Symmetry, TimeFunction

WIDTH = 0.2
HEIGHT = 0.1

PARAMETERS = standard_parameters(
    resolution=40, resolution_help="particles across the billet height 0.1 m (0.1 m / dx)",
    t_end=3e-3, frames=31, resolution_lo=4, resolution_hi=400, angular_projection=False,
    limiter=True,
) + material_parameters(model="hencky_von_mises", density=8930.0, youngs_modulus=1e6,
                        poisson_ratio=0.3, yield_stress=250.0, hardening_modulus=1000.0) + [
    Param("die_velocity", 10.0, "float", "m s-1", "die speed V0 after the ramp", lo=0.0,
          hi=100.0, live=True, rebuild=False),
    Param("ramp_time", 6e-4, "float", "s", "die velocity ramp time t0", lo=0.0),
    Param("emboss_width", 0.05, "float", "m", "width of the embossed block", lo=0.0, hi=WIDTH),
    Param("emboss_height", 0.01, "float", "m", "depth of the embossed block", lo=0.0, hi=HEIGHT / 2),
]


def build(P):
    dx = HEIGHT / P["resolution"]
    X, vol = box_particles([0.0, 0.0], [WIDTH / 2, HEIGHT], dx, 2)
    down = (0.0, -P["die_velocity"], 0.0)
    ramp = TimeFunction.ramp_hold(P["ramp_time"])
    half = P["emboss_width"] / 2
    bcs = [
        Symmetry(point=(0, 0, 0), normal=(1, 0, 0)),
        RigidWall(point=(0, 0, 0), normal=(0, 1, 0), name="base"),
        RigidWall(point=(0, HEIGHT, 0), normal=(0, -1, 0), velocity=down, time=ramp,
                  extent=lambda x: np.abs(x[:, 0]) <= half, name="emboss"),
        RigidWall(point=(0, HEIGHT + P["emboss_height"], 0), normal=(0, -1, 0), velocity=down,
                  time=ramp, name="die"),
    ]
    return Scene(X, vol, dx, 2, material_from(P), bcs, **scene_options(P))


def die_force(sim):
    """Downward force of the die (block + flat part) on the half billet (N per m)."""
    return float(-(sim.wall_reaction(1)[1] + sim.wall_reaction(2)[1]))


def peak_plastic_strain(sim):
    """Largest equivalent plastic strain."""
    return float(sim.eps_p.max())


def indentation(sim):
    """Lowest point of the billet's top surface under the block (m below the initial top)."""
    top = sim.X[:, 1] > HEIGHT - sim.ref.dx
    return float(HEIGHT - 0.5 * sim.ref.dx - sim.x[top, 1].min())


PROBES = {"die_force": die_force, "peak_plastic_strain": peak_plastic_strain,
          "indentation": indentation}

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
