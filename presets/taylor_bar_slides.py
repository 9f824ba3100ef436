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

from presets.taylor_bar import PROBES, bar_parameters, build  # noqa: F401  (same scene)

PARAMETERS = bar_parameters(density=8930.0, youngs_modulus=124e9, poisson_ratio=0.34,
                            yield_stress=90e6, hardening_modulus=292e6)

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
