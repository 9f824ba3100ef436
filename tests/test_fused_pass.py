"""The fused gradient + momentum pair loop (scenes without reconstruction) is bit for bit the
two separate passes: the same sums in the same order (solver/rhs.py, `momentum_pass` with
`Rates`)."""

import numpy as np
import pytest

from solver.materials import make_material
from solver.reference import box_particles
from solver.scene import Scene, Stabilisation, Velocity
from solver.simulation import Simulation


def _pair(dim, model, held):
    lo, hi = ([0, 0, 0], [1, 1, 1]) if dim == 3 else ([0, 0], [1, 0.5])
    X, vol = box_particles(lo, hi, 0.25 if dim == 3 else 0.1, dim)
    mat = make_material(model, 1100.0, 17e6, 0.45)
    v0 = 0.5 * np.sin(np.pi * X[:, [1, 2, 0]]) if dim == 3 else np.c_[np.sin(np.pi * X[:, 1]),
                                                                       np.cos(np.pi * X[:, 0]), 0 * X[:, 0]]
    bcs = [Velocity(region=lambda X: X[:, 0] < 0.1, name="clamp")] if held else []
    sims = [Simulation(Scene(X, vol, 0.25 if dim == 3 else 0.1, dim, mat, bcs, initial_velocity=v0,
                             stabilisation=Stabilisation(reconstruction=False))) for _ in range(2)]
    sims[1].disc.fused = False  # the two separate passes
    return sims


@pytest.mark.parametrize("dim,model,held", [(2, "saint_venant_kirchhoff", True), (2, "linear_elastic", False),
                                            (3, "neo_hookean", False), (3, "mooney_rivlin", True)])
def test_fused_pass_is_the_two_passes_bit_for_bit(dim, model, held):
    fused, separate = _pair(dim, model, held)
    assert fused.disc.fused and not separate.disc.fused
    for _ in range(5):
        fused.step()
        separate.step()
    assert np.array_equal(fused.U, separate.U)  # every field carried: x, p, F (H, J)
    assert np.abs(fused.U - fused._U0).max() > 0  # it moved
    G1, G2 = fused.velocity_gradient(), separate.velocity_gradient()
    assert np.array_equal(G1, G2) and np.abs(G1).max() > 0


def test_fused_only_without_reconstruction():
    X, vol = box_particles([0, 0], [1, 0.5], 0.1, 2)
    mat = make_material("neo_hookean", 1100.0, 17e6, 0.45)
    assert not Simulation(Scene(X, vol, 0.1, 2, mat, [])).disc.fused  # the jump reads G_b


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("fused", [True, False])
def test_both_paths_give_the_exact_gradient_of_a_linear_velocity(dim, fused):
    """``v = A X`` at ``F = H = I``, ``J = 1``: the corrected gradient is exact on every
    particle, so ``G = dF/dt = A``, ``dH/dt = I ⨯ A = tr(A) I − Aᵀ`` and ``dJ/dt = tr A``
    (Mooney-Rivlin carries ``H`` and ``J``). Guards the one gradient helper both paths share
    (`solver.rhs._gradient_sums`): one that summed into copies of the accumulators, not into
    its result, gives ``G = 0`` and with it ``dJ = 0`` on both paths alike, which the bit-for-bit
    comparison above cannot see."""
    lo, hi = ([0, 0, 0], [1, 1, 1]) if dim == 3 else ([0, 0], [1, 0.5])
    dx = 0.25 if dim == 3 else 0.1
    X, vol = box_particles(lo, hi, dx, dim)
    A = np.array([[0.3, -1.2, 0.7], [0.9, 0.4, -0.5], [-0.6, 1.1, -0.2]])
    if dim == 2:
        A[2, :] = A[:, 2] = 0.0
    mat = make_material("mooney_rivlin", 1100.0, 17e6, 0.45)
    sim = Simulation(Scene(X, vol, dx, dim, mat, [], initial_velocity=X @ A.T,
                           stabilisation=Stabilisation(reconstruction=not fused)))
    assert sim.disc.fused == fused
    R = sim.rates()
    want = np.broadcast_to(A, (sim.n, 3, 3))
    np.testing.assert_allclose(R["F"], want, atol=1e-10)
    np.testing.assert_allclose(sim.disc.G_ext[: sim.n], want, atol=1e-10)
    dH = np.trace(A) * np.eye(3) - A.T
    np.testing.assert_allclose(R["H"], np.broadcast_to(dH, (sim.n, 3, 3)), atol=1e-10)
    np.testing.assert_allclose(R["J"], np.trace(A), atol=1e-10)
    assert abs(np.trace(A)) > 0.4  # dJ is far from 0
