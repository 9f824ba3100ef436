"""Patch test: a box under a uniform stress held by matching tractions on every face.

Purpose: the discrete divergence theorem. With the boundary area vectors A_a = -sum_b C_ab
and tractions t = P(F0) N on every face, a uniform deformation F0 is an exact equilibrium:
the acceleration vanishes to round-off and the state stays uniform.
Expected: velocities stay at round-off (|v| / (|P| dt / (rho dx)) below 1e-9), stress
uniform for the whole run.
Reference: ../shared/reference/method.md section 3 (boundary area vectors); Lee et al.,
CMAME 343 (2019).
"""

import numpy as np

from solver.materials import first_piola_py
from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, Traction

PARAMETERS = standard_parameters(
    resolution=6, resolution_help="particles across the unit box (1/dx)", t_end=1e-3, frames=5,
    angular_projection=False,
) + material_parameters(model="neo_hookean", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45) + [
    Param("dim", 3, "choice", "", "3-D box or 2-D plane-strain square", choices=(2, 3)),
    Param("strain_xx", 0.01, "float", "", "uniform stretch F0_xx - 1", lo=-0.5, hi=0.5),
    Param("strain_yy", -0.005, "float", "", "uniform stretch F0_yy - 1", lo=-0.5, hi=0.5),
    Param("shear_xy", 0.004, "float", "", "uniform shear F0_xy", lo=-0.5, hi=0.5),
]


def build(P):
    dim = P["dim"]
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([0.0] * dim, [1.0] * dim, dx, dim)
    F0 = np.eye(3)
    F0[0, 0] += P["strain_xx"]
    F0[1, 1] += P["strain_yy"]
    F0[0, 1] += P["shear_xy"]
    mat = material_from(P)
    P0 = first_piola_py(mat, F0)
    bcs = []
    for i in range(dim):
        for side in (0.0, 1.0):
            n = np.zeros(3)
            n[i] = 1.0 if side else -1.0
            point = np.zeros(3)
            point[i] = side
            bcs.append(Traction(point=point, normal=n, value=P0 @ n, name=f"face{i}{int(side)}"))
    return Scene(X, vol, dx, dim, mat, bcs, initial_displacement=lambda X: X @ (F0 - np.eye(3)).T,
                 **scene_options(P))


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
