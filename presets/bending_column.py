"""Bending column: a rubber column fixed at its base, bent by a top traction or a velocity.

Purpose: large bending with a fixed base; tip displacement history against resolution.
Column 1 x 1 x 6 m (Z up), base fixed, neo-Hookean rubber. Loading `traction`: a uniform
nominal traction (30 kPa, 0, 0) on the top face, ramped over `ramp_time` and held
(vertex-centred finite-volume tutorial); loading `velocity`: an initial transverse velocity
growing linearly with height to `tip_velocity` at the top.
Expected: the column bends and sways; tip displacement of order 1 m; energy balance
ballistic <= initial + external work.
Reference: ../shared/reference/benchmarks.md section 5 (the velocity variant's amplitude is
marked [check] there).
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, TimeFunction, Traction, Velocity

HEIGHT = 6.0

PARAMETERS = standard_parameters(
    resolution=4, resolution_help="particles across the 1 m width of the column (1 m / dx)",
    t_end=0.5, frames=26, resolution_hi=64, angular_projection=False,
) + material_parameters(model="neo_hookean", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45) + [
    Param("loading", "traction", "choice", "", "top traction or initial velocity",
          choices=("traction", "velocity")),
    Param("traction", 30e3, "float", "Pa", "top traction amplitude (x direction)",
          lo=-1e7, hi=1e7, live=True, rebuild=False),
    Param("ramp_time", 0.0, "float", "s", "traction ramp time (0 = step load)", lo=0.0,
          live=True, rebuild=False),
    Param("tip_velocity", 10.0, "float", "m s-1", "velocity loading: initial tip speed",
          lo=0.0, hi=100.0),
]


def build(P):
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([-0.5, -0.5, 0.0], [0.5, 0.5, HEIGHT], dx, 3)
    bcs = [Velocity(region=lambda X: X[:, 2] < dx, name="base")]
    v0 = None
    if P["loading"] == "traction":
        bcs.append(Traction(point=(0, 0, HEIGHT), normal=(0, 0, 1), value=(P["traction"], 0, 0),
                            time=TimeFunction.ramp_hold(P["ramp_time"]), name="top"))
    else:
        def v0(X):
            v = np.zeros((len(X), 3))
            v[:, 0] = P["tip_velocity"] * X[:, 2] / HEIGHT
            return v
    return Scene(X, vol, dx, 3, material_from(P), bcs, initial_velocity=v0, **scene_options(P))


def tip_displacement_x(sim):
    """Mean x displacement (m) of the top layer."""
    top = sim.X[:, 2] > HEIGHT - sim.ref.dx
    return float(np.mean(sim.x[top, 0] - sim.X[top, 0]))


PROBES = {"tip_displacement_x": tip_displacement_x}

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
