"""Compile-time specialisation: features select kernel signatures, re-runs compile nothing."""

import numpy as np

from solver import rhs
from solver.materials import make_material
from solver.reference import box_particles
from solver.scene import Scene, Stabilisation
from solver.simulation import Simulation


def _sim(model, **kw):
    X, vol = box_particles([0, 0, 0], [1, 1, 1], 0.25, 3)
    mat = make_material(model, 1100.0, 17e6, 0.45)
    v0 = 0.1 * np.sin(np.pi * X[:, [1, 2, 0]])
    return Simulation(Scene(X, vol, 0.25, 3, mat, [], initial_velocity=v0, **kw))


def test_second_run_compiles_no_new_signatures():
    _sim("neo_hookean").step()
    before = {k: len(getattr(rhs, k).signatures) for k in ("momentum_pass", "gradient_pass", "particle_pass")}
    _sim("neo_hookean").step()
    after = {k: len(getattr(rhs, k).signatures) for k in before}
    assert before == after


def test_features_are_distinct_specialisations():
    # a scene without H/J, without spatial normals and without the limiter runs a different
    # (smaller) compiled kernel than one with them: the feature is absent from its code
    _sim("linear_elastic").step()
    _sim("neo_hookean", stabilisation=Stabilisation(limiter=True)).step()
    sigs = [str(s) for s in rhs.momentum_pass.signatures]
    assert any("ReferenceNormal" in s and "Reconstruct(" in s for s in sigs), sigs
    assert any("SpatialNormal" in s and "ReconstructLimited" in s for s in sigs), sigs
    s = _sim("linear_elastic")
    assert [n for n, _ in s.layout] == ["x", "p", "F"]
    assert [n for n, _ in _sim("mooney_rivlin").layout] == ["x", "p", "F", "H", "J"]
    assert [n for n, _ in _sim("neo_hookean").layout] == ["x", "p", "F", "J"]
