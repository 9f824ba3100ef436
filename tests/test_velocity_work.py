"""The work of prescribed velocities (`solver.boundary.velocity`): exact per step.

The prescribed components change only by imposition, so the work of the imposed velocity
change over a step is their kinetic-energy change, also where ``v̄(t)`` has a kink or a
jump inside a step. The former trapezoidal ``v̄ m dv̄/dt`` missed a ramp's end inside a step
by O(m V²): kalthoff_winkler (1 us ramp) failed its energy certificate at 2 us by +4.4 %.
"""

import numpy as np

from solver import observers as O
from solver.benchmarks.boundary_cases import driven_wave_scene
from solver.materials import make_material
from solver.reference import box_particles
from solver.scene import Scene, TimeFunction, Velocity
from solver.simulation import Simulation


def _steps(sim, n):
    B, W = [], []
    for _ in range(n):
        sim.step()
        B.append(O.ballistic_energy(sim))
        W.append(sim.external_work)
    return np.array(B), np.array(W)


def test_rigid_translation_work_is_its_kinetic_energy():
    """Every particle prescribed ``v_x = V f(t)``, ``f`` a ramp ending 0.9 into a step, then
    a jump to 0.5 inside another: no strain, so ``W_ext = K`` at every step (round-off)."""
    dx = 0.25
    X, vol = box_particles([0.0, 0.0], [1.0, 1.0], dx, 2)
    mat = make_material("linear_elastic", density=1000.0, youngs_modulus=1e6, poisson_ratio=0.3)
    scene = Scene(X, vol, dx, 2, mat, [Velocity(region=lambda X: np.ones(len(X), bool),
                                                value=(2.0, 0.0, 0.0), components=(0,))])
    dt = Simulation(scene).stable_dt()
    scene.boundaries[0].time = TimeFunction((0.0, 2.9 * dt, 4.3 * dt, 4.3 * dt * (1 + 1e-9)),
                                            (0.0, 1.0, 1.0, 0.5))
    sim = Simulation(scene)
    B, W = _steps(sim, 7)
    K_end = 0.5 * 1000.0 * vol.sum() * 1.0 ** 2
    assert abs(B[-1] - K_end) < 1e-9 * K_end  # no strain: the translation's energy only
    assert np.abs(W - B).max() < 1e-12 * K_end, np.abs(W - B).max() / K_end


def test_driven_strip_ramp_end_inside_a_step_keeps_the_balance():
    """A strip driven by a `Velocity` face whose 3-step ramp ends 0.95 into a step: the
    balance ``B − W_ext`` (the upwind terms only dissipate) rises at no step by more than
    RK2's allowance ``(c_p Δt / h)⁴ / 4`` of the work (before the exact accounting: +22 % at that step)."""
    scene = driven_wave_scene(20, across=2)
    sim = Simulation(scene)
    dt = sim.stable_dt()
    scene.boundaries[-1].time = TimeFunction.ramp_hold(2.95 * dt)
    sim = Simulation(scene)
    B, W = _steps(sim, 8)
    tol = 0.25 * (sim.cp * dt / sim.ref.h) ** 4
    rise = (B - W) / W
    assert rise.max() <= tol, (rise.max(), tol)
    # the work does not run away either: B − W_ext stays a small (dissipated) part of W
    assert rise.min() > -0.2, rise.min()
