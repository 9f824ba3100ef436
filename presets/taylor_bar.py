"""Taylor bar: a copper cylinder hitting a rigid frictionless wall at 227 m/s (plasticity).

Purpose: large plastic flow at impact, von Mises plasticity with Hencky elasticity and
linear hardening. Copper, L0 = 32.4 mm, R0 = 3.2 mm, v0 = 227 m/s onto a rigid frictionless
wall, rho0 = 8930, E = 117 GPa, nu = 0.35, yield 0.4 GPa, hardening 0.1 GPa; quarter model
with symmetry planes x = 0 and y = 0; end time 80 us. The wall is a separating contact
(particles press against it and may leave), not a symmetry plane. The bar's length is a
whole number of spacings (exactly L0 when 81 / 8 * resolution is an integer).
The Barth-Jespersen limiter is off by default: measured at R0/dx = 4 it doubled the
numerical dissipation (21 % against 9 % of the initial kinetic energy) and shrank the
impact-face radius from 5.99 to 4.78 mm; `--set stabilisation.limiter=true` turns it on.
Expected: at 80 us final length about 21.4-21.5 mm, impact-face radius about 7.0-7.1 mm,
peak equivalent plastic strain about 2.9-3.2; initial kinetic energy 239.8 J (59.95 J in
the quarter model) = kinetic + elastic + plastic work + numerical dissipation.
Reference: ../shared/reference/benchmarks.md section 7 (finite-volume tutorial; literature
bands quoted second-hand); Lee et al., CMAME 343 (2019).
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import RigidWall, Scene, Symmetry


def bar_parameters(**material):
    """The Taylor-bar parameters with the given material defaults (shared by the variants)."""
    return standard_parameters(
        resolution=4, resolution_help="particles across the bar radius R0 (R0 / dx)",
        t_end=80e-6, frames=21, resolution_lo=2, resolution_hi=40, angular_projection=False,
        limiter=False,
    ) + material_parameters(model="hencky_von_mises", **material) + [
        Param("impact_velocity", 227.0, "float", "m s-1", "initial speed towards the wall",
              lo=0.0, hi=2000.0),
        Param("length", 32.4e-3, "float", "m", "bar length L0", lo=1e-3, hi=1.0),
        Param("radius", 3.2e-3, "float", "m", "bar radius R0", lo=1e-4, hi=0.1),
    ]


PARAMETERS = bar_parameters(density=8930.0, youngs_modulus=117e9, poisson_ratio=0.35,
                            yield_stress=0.4e9, hardening_modulus=0.1e9)


def build(P):
    R0, L0 = P["radius"], P["length"]
    dx = R0 / P["resolution"]
    nz = max(2, round(L0 / dx))
    X, vol = box_particles([0.0, 0.0, 0.0], [R0, R0, nz * dx], dx, 3)
    keep = X[:, 0] ** 2 + X[:, 1] ** 2 <= R0**2
    X, vol = X[keep], vol[keep]
    bcs = [Symmetry(point=(0, 0, 0), normal=(1, 0, 0)), Symmetry(point=(0, 0, 0), normal=(0, 1, 0)),
           RigidWall(point=(0, 0, 0), normal=(0, 0, 1), name="wall")]

    def v0(X):
        v = np.zeros((len(X), 3))
        v[:, 2] = -P["impact_velocity"]
        return v

    return Scene(X, vol, dx, 3, material_from(P), bcs, initial_velocity=v0, **scene_options(P))


def final_length(sim):
    """Current bar length (m): highest particle centre plus half a spacing."""
    return float(sim.x[:, 2].max() + 0.5 * sim.ref.dx)


def impact_radius(sim):
    """Impact-face radius (m): outermost particle of the first layer plus half a spacing."""
    first = sim.X[:, 2] < sim.ref.dx
    return float(np.hypot(sim.x[first, 0], sim.x[first, 1]).max() + 0.5 * sim.ref.dx)


def peak_plastic_strain(sim):
    """Largest equivalent plastic strain."""
    return float(sim.eps_p.max())


def wall_force(sim):
    """Normal reaction of the wall on the quarter bar (N)."""
    return float(sim.wall_reaction(0)[2])


PROBES = {"final_length": final_length, "impact_radius": impact_radius,
          "peak_plastic_strain": peak_plastic_strain, "wall_force": wall_force}

#: expected final values at t_end = 80 us (`solver.presets.ExpectedRange`): the converged
#: references' bands, quoted second-hand; at R0/dx = 4 / 6 this solver gives 21.67 / 21.91
#: mm, 5.65 / 6.13 mm and 1.39 / 2.01 (tests' strict xfails), so the summary says "OUT"
EXPECTED = {
    "final_length": {"range": (21.4e-3, 21.5e-3), "unit": "m",
                     "source": "../shared/reference/benchmarks.md section 7 [2nd]"},
    "impact_radius": {"range": (7.0e-3, 7.1e-3), "unit": "m",
                      "source": "../shared/reference/benchmarks.md section 7 [2nd]"},
    "peak_plastic_strain": {"range": (2.9, 3.2), "unit": "1",
                            "source": "../shared/reference/benchmarks.md section 7 [2nd]"},
}


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
