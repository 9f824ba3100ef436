"""Compile-time dispatch of `solver.rhs.particle_pass` (issue 16, compile time).

`particle_pass` takes the 2x2 plane-strain stress (`plane_piola`) by the *type* of its
``space`` record: every ``F`` of a `Plane2` scene is taken to be a plane-strain gradient
(``F_i3 = F_3i = 0``, ``F_33 = 1`` exactly). These tests check that assumption on the 2-D
paths that write ``F`` (the rates of the Python and the compiled Verlet steps, RK2, mirror
ghosts, Dirichlet faces, crack insertion with its jump state and compatible reset), that the
plane path's stress is the 3x3 stress bit for bit there, and that a 3-D kernel does not
compile `plane_piola` at all (the compile-time saving this dispatch is for).
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from solver import materials as M
from solver.materials.pointwise import PLANE_MODELS
from solver.reference import box_particles
from solver.scene import Fracture, Scene, Symmetry, Traction, Velocity
from solver.simulation import SceneError, Simulation

ROOT = Path(__file__).resolve().parents[1]
PLANE = sorted(M.MODEL_NAME[r] for r in PLANE_MODELS)


def _assert_plane(F):
    """Every row of ``F`` (N,3,3) is a plane-strain gradient, exactly."""
    assert np.all(F[:, :2, 2] == 0.0) and np.all(F[:, 2, :2] == 0.0), "out-of-plane F_i3/F_3i"
    assert np.all(F[:, 2, 2] == 1.0), "F_33 != 1"


def _assert_plane_stress_is_the_3x3(sim):
    """The stage stress of the plane path is `first_piola` of the 3x3 ``F`` row by row."""
    P = sim.first_piola()
    H = sim._views.get("H")
    J = sim._views.get("J")
    for a in range(sim.n):
        want = M.first_piola_py(sim.material, sim.F[a], H=None if H is None else H[a],
                                J=None if J is None else J[a])
        assert np.array_equal(P[a], want), (a, P[a] - want)


def test_the_2d_models_with_a_plane_stress():
    # the elastic models the 2-D presets use; the others keep the 3x3 stress in 2-D
    assert PLANE == ["linear_elastic", "neo_hookean", "saint_venant_kirchhoff"]


@pytest.mark.parametrize("model, integrator", [(m, "rk2") for m in PLANE] + [
    (m, "verlet") for m in PLANE if not (M.model(m).carries_H or M.model(m).carries_J)])
def test_2d_F_stays_plane_with_ghosts_faces_and_both_integrators(model, integrator):
    """A sheared, stretched 2-D block with mirror ghosts (`Symmetry`) and a held edge
    (`Velocity`, a Dirichlet face): after steps of RK2, or of Verlet where the model allows it
    (no carried ``H``, ``J``), ``F`` is still exactly plane strain, and the plane stress is
    the 3x3 one bit for bit."""
    dx = 0.1
    X, vol = box_particles([0, 0], [1.0, 0.5], dx, 2)
    mat = M.make_material(model, 1100.0, 17e6, 0.45)
    bcs = [Symmetry(point=(0, 0, 0), normal=(0, -1, 0)),
           Velocity(region=lambda X: X[:, 0] < dx, name="clamp")]
    v0 = lambda X: np.stack([0.3 * X[:, 1], 2.0 * X[:, 0] ** 2, 0.0 * X[:, 0]], axis=1)  # noqa: E731
    sim = Simulation(Scene(X, vol, dx, 2, mat, bcs, initial_velocity=v0,
                           integrator=integrator, angular_projection=False))
    sim.run(20 * sim.stable_dt())
    assert sim.step_count >= 15 and np.any(sim.F[:, 0, 1] != 0.0)
    _assert_plane(sim.F)
    _assert_plane_stress_is_the_3x3(sim)


def test_2d_F_stays_plane_on_the_compiled_verlet_path():
    """The oscillating plate (Saint Venant-Kirchhoff) through `solver.verlet_loop`."""
    from solver import presets

    pr = presets.load("oscillating_plate")
    sim = Simulation(pr.build(pr.resolve({"resolution": 4})))
    sim.run(30 * sim.stable_dt())
    assert sim.step_path == "compiled" and np.any(sim.F[:, 1, 0] != 0.0)
    _assert_plane(sim.F)
    _assert_plane_stress_is_the_3x3(sim)


def test_2d_F_stays_plane_through_crack_insertion():
    """A 2-D strip pulled apart: cracks insert (strength criterion, jump rule with a fracture
    energy, the compatible reset of ``F``) and ``F`` stays plane strain."""
    dx = 1e-3
    X, vol = box_particles([0, 0], [0.006, 0.012], dx, 2)
    mat = M.make_material("linear_elastic", density=2450.0, youngs_modulus=32e9,
                          poisson_ratio=0.2)
    bcs = [Traction(point=(0, 0.012, 0), normal=(0, 1, 0), value=(0, 4e6, 0), name="top"),
           Traction(point=(0, 0, 0), normal=(0, -1, 0), value=(0, -4e6, 0), name="bottom")]
    fr = Fracture(sigma_max=5e6, region=lambda X: np.abs(X[:, 1] - 0.006) < 0.003,
                  fracture_energy=3.0)
    sim = Simulation(Scene(X, vol, dx, 2, mat, bcs, fracture=fr))
    sim.run(6e-6)
    assert np.count_nonzero(sim.crack) > 0 and sim.fracture_energies[0] > 0.0
    _assert_plane(sim.F)
    _assert_plane_stress_is_the_3x3(sim)


def test_a_2d_initial_F_out_of_plane_is_refused():
    X, vol = box_particles([0, 0], [0.4, 0.2], 0.1, 2)
    mat = M.make_material("neo_hookean", 1100.0, 17e6, 0.45)
    F0 = np.tile(np.eye(3), (len(X), 1, 1))
    F0[:, 2, 2] = 1.01
    with pytest.raises(SceneError, match=r"initial_F.*plane strain.*F_33"):
        Simulation(Scene(X, vol, 0.1, 2, mat, [], initial_F=F0))
    F0[:, 2, 2] = 1.0
    F0[3, 0, 2] = 1e-3
    with pytest.raises(SceneError, match=r"initial_F.*particle 3"):
        Simulation(Scene(X, vol, 0.1, 2, mat, [], initial_F=F0))
    F0[3, 0, 2] = 0.0
    F0[:, 0, 1] = 0.05  # in-plane shear: allowed
    Simulation(Scene(X, vol, 0.1, 2, mat, [], initial_F=F0))


_PROBE = r"""
import json, sys
import numpy as np
from numba.core import event as ev
from solver import rhs as R
from solver import materials as M

compiled = []


class Rec(ev.Listener):
    def on_start(self, e):
        d = e.data["dispatcher"]
        f = getattr(d, "py_func", None)
        compiled.append(f.__qualname__ if f is not None else str(d))

    def on_end(self, e):
        pass


ev.register("numba:compile", Rec())
space = R.Space3(0.0) if sys.argv[1] == "3" else R.Plane2(0.0)
mat = M.make_material("saint_venant_kirchhoff", 1100.0, 17e6, 0.45)
n = 4
F = np.tile(np.eye(3), (n, 1, 1))
one3, one1 = np.zeros((1, 3, 3)), np.zeros(1)
P = np.zeros((n, 3, 3))
R.particle_pass(mat, R.SpatialNormal(0.0), space, np.zeros((n, 3)), F, one3, one1, one3, one1,
                np.zeros((n, 3)), P, np.zeros((n, 3, 3)))
print(json.dumps(compiled))
"""


def _compiled_by_particle_pass(dim):
    """The functions numba compiles for a first `particle_pass` call (Saint Venant-Kirchhoff,
    spatial normal) in a fresh process with an empty cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="1")
        r = subprocess.run([sys.executable, "-c", _PROBE, str(dim)], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_the_3d_pass_never_compiles_the_plane_stress_and_the_2d_pass_only_it():
    """numba's compile events of a fresh process: the 3-D `particle_pass` compiles the 3x3
    stress (the model's `first_piola`) and no `plane_piola`; the 2-D one the reverse (so the
    check sees a plane stress when there is one)."""
    plane = lambda names: [q for q in names if q.startswith("_ov_plane_piola")]  # noqa: E731
    full = lambda names: [q for q in names if q.startswith("_ov_first_piola")]  # noqa: E731
    c3 = _compiled_by_particle_pass(3)
    assert "particle_pass" in c3 and full(c3) and not plane(c3), c3
    c2 = _compiled_by_particle_pass(2)
    assert "particle_pass" in c2 and plane(c2) and not full(c2), c2
