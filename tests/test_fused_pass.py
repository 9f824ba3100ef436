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
