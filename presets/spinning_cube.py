"""Spinning cube: a free rubber cube spinning about Z (angular-momentum conservation).

Purpose: check that the angular-momentum projection keeps the angular momentum of a free
body constant to round-off, and that without it the upwind dissipation makes it drift.
Free unit cube centred at the origin, v0 = w x X, w = 105 rad/s about Z, rubber (neo-Hookean).
Softer variant: youngs_modulus = 50.05e3, poisson_ratio = 0.3, spin_rate = 40, t_end = 0.1.
Expected: angular momentum constant to about 1e-10 relative with the projection; linear
momentum exact; drift without the projection, shrinking with refinement.
Reference: ../shared/reference/benchmarks.md section 4 (finite-volume tutorial); Lee et al.,
CMAME 343 (2019).
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene

PARAMETERS = standard_parameters(
    resolution=8, resolution_help="particles across the unit cube (1/dx)", t_end=0.2, frames=21,
    angular_projection=True,
) + material_parameters(model="neo_hookean", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45) + [
    Param("spin_rate", 105.0, "float", "rad s-1", "initial angular velocity about Z",
          lo=0.0, hi=1000.0),
]


def build(P):
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([-0.5] * 3, [0.5] * 3, dx, 3)
    w = P["spin_rate"]

    def v0(X):
        return np.stack([-w * X[:, 1], w * X[:, 0], np.zeros(len(X))], axis=1)

    return Scene(X, vol, dx, 3, material_from(P), [], initial_velocity=v0, **scene_options(P))


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
