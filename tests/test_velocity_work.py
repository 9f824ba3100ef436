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
    RK2's allowance ``(c_p Δt / h)⁴ / 4`` of the work (before the exact accounting: +22 % at that step).

    The face is a Dirichlet face of the closure (`solver.boundary.velocity`): its work is
    the power ``t*·v̄`` of the Riemann face traction, and ``Z |v̄ − R v|²`` dissipates while
    the particles catch up with the face: measured ``(B − W)/W`` −0.41, −0.19, −0.11 over
    the ramp's three steps, −0.095 at step 8, −0.033 at step 40 (the strong imposition:
    −0.027, −0.047, −0.057, −0.028)."""
    scene = driven_wave_scene(20, across=2)
    sim = Simulation(scene)
    dt = sim.stable_dt()
    scene.boundaries[-1].time = TimeFunction.ramp_hold(2.95 * dt)
    sim = Simulation(scene)
    B, W = _steps(sim, 8)
    tol = 0.25 * (sim.cp * dt / sim.ref.h) ** 4
    rise = (B - W) / W
    assert rise.max() <= tol, (rise.max(), tol)
    # the work does not run away either: after the ramp B − W_ext stays a small (dissipated)
    # part of W, and that part shrinks
    assert rise[3:].min() > -0.15 and rise[-1] > rise[3], rise


def test_dirichlet_face_jump_and_release_create_no_energy():
    """The driven strip's face jumps to ``v̄ = V`` at t = 0 and back to 0 after 6.4 steps:
    ``B − W_ext`` never rises (measured at most −0.15 of the work: the Riemann term
    dissipates the jumps), the face is weak (no strong entry left)."""
    scene = driven_wave_scene(20, across=2)
    dt = Simulation(scene).stable_dt()
    scene.boundaries[-1].time = TimeFunction.ramp_hold(0.0, 6.4 * dt)
    sim = Simulation(scene)
    vel = sim.boundaries[-1]
    assert vel.faces is not None and vel.pidx.size == 0
    B, W = _steps(sim, 30)
    tol = 0.25 * (sim.cp * dt / sim.ref.h) ** 4
    rise = (B - W) / np.maximum.accumulate(np.abs(W))
    assert rise.max() <= tol, (rise.max(), tol)


def test_multi_layer_regions_keep_the_strong_imposition():
    """Only a region one layer deep at a closed face gets Dirichlet faces: a clamp three
    layers deep (the face's inner particle is in the region) is imposed as before."""
    scene = driven_wave_scene(20, across=2)
    scene.boundaries[-1].region = lambda X: X[:, 0] < 3 * 0.05
    vel = Simulation(scene).boundaries[-1]
    assert vel.faces is None and vel.pidx.size == 3 * 2


def test_gradient_penalty_enters_the_geometric_rates_like_the_gradient():
    """`add_gradient`: ``dH += F ⨯ dG`` (the rate `gradient_pass` forms from ``G``, written
    out here component by component), ``dJ += H : dG``, or ``cof F : dG`` without ``H``."""
    from solver.boundary.velocity import add_gradient
    from solver.tensor import cofactor3

    rng = np.random.default_rng(3)
    F = np.eye(3) + 0.3 * rng.standard_normal((2, 3, 3))
    H = np.empty_like(F)
    for a in range(2):
        cofactor3(F[a], H[a])
    dG = 0.1 * rng.standard_normal((1, 3, 3))
    rows = np.array([1])
    expect = np.zeros((3, 3))
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        for I in range(3):
            J_, K = (I + 1) % 3, (I + 2) % 3
            expect[i, I] = (F[1, j, J_] * dG[0, k, K] - F[1, j, K] * dG[0, k, J_]
                            - F[1, k, J_] * dG[0, j, K] + F[1, k, K] * dG[0, j, J_])
    for carry_H in (True, False):
        G, dF, dH, dJ = (np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), np.zeros(2))
        add_gradient(rows, dG, F, H, carry_H, True, G, dF, dH, dJ)
        np.testing.assert_array_equal(G[1], dG[0])
        np.testing.assert_array_equal(dF[1], dG[0])
        assert not G[0].any() and not dJ[0]
        np.testing.assert_allclose(dH[1], expect if carry_H else 0.0, atol=1e-14)
        np.testing.assert_allclose(dJ[1], np.sum(H[1] * dG[0]), rtol=1e-13)
