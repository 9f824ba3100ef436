"""Swinging cube: large-strain standing mode of a neo-Hookean rubber cube (no exact solution).

Purpose: show a stable large-strain run with smooth pressure and no checkerboard or
hourglass pattern. Same cube and face conditions as the low-dispersion cube (symmetry planes
at X_i = 0, skew-symmetry at X_i = 1); zero initial deformation and an initial velocity of
the same modal shape, v0 = V0 Phi(X), with V0 chosen for 10-30 % strain (the papers'
amplitude is not recorded: V0 = 10 m/s gives about 15 % peak strain for rubber).
Expected: ballistic energy non-increasing; pressure smooth; large deformed shapes.
Reference: ../shared/reference/benchmarks.md section 2; Lee et al., CMAME 343 (2019).
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, SkewSymmetry, Symmetry

K = np.pi / 2.0

PARAMETERS = standard_parameters(
    resolution=8, resolution_help="particles across the unit cube (1/dx)", t_end=0.3,
    frames=31, angular_projection=False,
) + material_parameters(model="neo_hookean", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45) + [
    Param("velocity_amplitude", 10.0, "float", "m s-1", "initial velocity amplitude V0",
          lo=0.0, hi=200.0, live=False),
    Param("mode_a", 1.0, "float", "", "mode coefficient A", lo=-10.0, hi=10.0),
    Param("mode_b", 1.0, "float", "", "mode coefficient B", lo=-10.0, hi=10.0),
    Param("mode_c", -2.0, "float", "", "mode coefficient C", lo=-10.0, hi=10.0),
]


def build(P):
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([0.0] * 3, [1.0] * 3, dx, 3)
    bcs = []
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        bcs += [Symmetry(point=np.zeros(3), normal=e), SkewSymmetry(point=e, normal=e)]
    coef = np.array([P["mode_a"], P["mode_b"], P["mode_c"]])

    def v0(X):
        s, c = np.sin(K * X), np.cos(K * X)
        phi = np.stack([s[:, 0] * c[:, 1] * c[:, 2], c[:, 0] * s[:, 1] * c[:, 2],
                        c[:, 0] * c[:, 1] * s[:, 2]], axis=1)
        return P["velocity_amplitude"] * coef * phi

    return Scene(X, vol, dx, 3, material_from(P), bcs, initial_velocity=v0, **scene_options(P))


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
