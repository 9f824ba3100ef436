"""Twisting column: a rubber column fixed at its base, set twisting about its axis.

Purpose: strongly nonlinear large rotations with a fixed base; stability, smooth pressure,
energy and angular momentum over long runs. Column 1 x 1 x 6 m (Z up), base Z = 0 fixed,
other faces free, neo-Hookean rubber (try nu = 0.499 and saint_venant_kirchhoff too).
Initial velocity v0 = w(Z) x (X - X_axis), w = Omega sin(pi Z / (2 H)) e_Z, H = 6 m.
Expected: first torsional period about 0.36 s, peak top twist of several radians near
t = 0.1 s; no blow-up to t = 0.3 s and beyond; ballistic energy non-increasing (the fixed
base does no work). With Saint Venant-Kirchhoff the slides show localised deformation.
Reference: ../shared/reference/benchmarks.md section 3; Lee et al., CMAME 343 (2019)
(Omega = 100 rad/s in the slides; the public finite-volume tutorials use 105).
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, Velocity

# Lower bound 4, not 3: with 3 particles across, the cross-section's breathing mode (a field
# linear across the section, so the linear reconstruction leaves no upwind jump to damp it) sits
# at the top of the spectrum (omega = 1224 rad/s, omega dt = 0.66 at cfl 0.3, damping ratio
# 0.017 against 0.13 at 4 across), where TVD RK2 amplifies (|R(i y)|^2 = 1 + y^4 / 4): the
# linearised step has |R| - 1 = 9.8e-3 at cfl 0.3 (stable only below cfl ~ 0.25; at 4 across
# below ~ 0.51). Measured at 3 across, defaults, every step: the ballistic energy B fell to
# 0.175 B(0) at t = 1.29 s, then grew (the first step-to-step rises near t = 0.9 s): above B(0)
# at t = 1.58 s, 4.4 B(0) at 1.75 s, 262 B(0) before p went non-finite at t = 2.125 s (issue 17,
# CLI to t_end = 2.5: 2.44e6 -> 1.07e7 J, exit 3 at t = 2.13 s). At cfl 0.15 or without the
# reconstruction 3 across runs 3 s with B never above B(0); a free base or twist_rate 20 does
# not help (the fixed base and the large rotations are not the cause). 4 and 5 across run 5 s
# at the defaults with B never rising (not once from one step to the next).
# tests/test_column_stability.py runs the minimum for 3 s.
PARAMETERS = standard_parameters(
    resolution=6, resolution_help=(
        "particles across the 1 m width of the column (1 m / dx); at least 4: at 3 across the "
        "cross-section's breathing mode is too weakly damped for RK2 at cfl 0.3 (the ballistic "
        "energy rose above its start at t = 1.58 s and the run failed at t = 2.13 s)"),
    t_end=0.3, frames=31, resolution_lo=4, resolution_hi=64, angular_projection=False,
) + material_parameters(model="neo_hookean", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45) + [
    Param("twist_rate", 100.0, "float", "rad s-1", "peak initial angular velocity Omega (top)",
          lo=0.0, hi=500.0),
]

HEIGHT = 6.0


def build(P):
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([-0.5, -0.5, 0.0], [0.5, 0.5, HEIGHT], dx, 3)

    def v0(X):
        w = P["twist_rate"] * np.sin(np.pi * X[:, 2] / (2 * HEIGHT))
        return np.stack([-w * X[:, 1], w * X[:, 0], np.zeros(len(X))], axis=1)

    base = Velocity(region=lambda X: X[:, 2] < dx, value=(0.0, 0.0, 0.0), name="base")
    return Scene(X, vol, dx, 3, material_from(P), [base], initial_velocity=v0,
                 **scene_options(P))


def top_rotation(sim):
    """Mean rotation angle (rad) of the top layer about the column axis, in (−π, π].

    The circular mean ``arg Σ exp(i Δθ_a)``: an arithmetic mean of the wrapped angles fell
    to about 0 whenever the layer straddled ±π (half its particles at +π, half at −π)."""
    top = sim.X[:, 2] > HEIGHT - sim.ref.dx
    X, x = sim.X[top], sim.x[top]
    a0 = np.arctan2(X[:, 1], X[:, 0])
    a1 = np.arctan2(x[:, 1], x[:, 0])
    return float(np.angle(np.mean(np.exp(1j * (a1 - a0)))))


PROBES = {"top_rotation": top_rotation}

if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
