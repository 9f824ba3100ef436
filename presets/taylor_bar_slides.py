"""Taylor bar, the slides' parameter set: softer yield and stronger hardening.

Purpose: the same impact as `taylor_bar` (copper cylinder L0 = 32.4 mm, R0 = 3.2 mm at
227 m/s onto a rigid frictionless wall, quarter model with two symmetry planes, 80 us) with
the parameters of the SPHERIC talk: rho0 = 8930, E = 124 GPa, nu = 0.34, yield 90 MPa,
hardening 292 MPa.
Expected: more mushrooming than `taylor_bar` at the same time (lower yield); energy balance
kinetic + elastic + plastic work <= initial kinetic energy. No reference numbers were
recovered for this set (benchmarks.md section 7 gives only the parameters).
Reference: ../shared/reference/benchmarks.md section 7 (the slides' variant);
../shared/reference/000_53fdd37506ca5907.txt.
"""

from presets.taylor_bar import PROBES, build  # noqa: F401  (the same scene and observers)
from solver.params import Param
from solver.presets import material_parameters, standard_parameters

PARAMETERS = standard_parameters(
    resolution=4, resolution_help="particles across the bar radius R0 (R0 / dx)", t_end=80e-6,
    frames=21, resolution_lo=2, resolution_hi=40, angular_projection=False, limiter=False,
) + material_parameters(model="hencky_von_mises", density=8930.0, youngs_modulus=124e9,
                        poisson_ratio=0.34, yield_stress=90e6, hardening_modulus=292e6) + [
    Param("impact_velocity", 227.0, "float", "m s-1", "initial speed towards the wall",
          lo=0.0, hi=2000.0),
    Param("length", 32.4e-3, "float", "m", "bar length L0", lo=1e-3, hi=1.0),
    Param("radius", 3.2e-3, "float", "m", "bar radius R0", lo=1e-4, hi=0.1),
]

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
