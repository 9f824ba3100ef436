"""The step's work outside the pair passes (issue 16 item 2): the serial scan, the strong
entries written by the stage sweeps, the reaction taken in `assemble_rates`, the mirror
ghosts' permuted tensor copy and the lean callback schedule give the results of the code
they replace bit for bit."""

import numba
import numpy as np
import pytest

from solver import integrator as I
from solver import presets
from solver.boundary import TimeFunction
from solver.discretisation import ghost_tensor_map, ghost_tensors_permuted, signed_permutation
from solver.materials import make_material
from solver.reference import box_particles
from solver.rhs import ghost_tensors
from solver.scene import RigidWall, Scene, Velocity
from solver.simulation import Callback, Simulation


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("carry_J", [False, True])
def test_serial_scan_is_the_parallel_scan(dim, carry_J):
    rng = np.random.default_rng(dim + 2 * carry_J)
    F = np.eye(3) + 0.3 * rng.standard_normal((500, 3, 3))
    if dim == 2:
        F[:, 2, :2] = F[:, :2, 2] = 0.0
        F[:, 2, 2] = 1.0
    J = rng.uniform(0.5, 1.5, 500) if carry_J else np.ones(1)
    J[::7] = J.min() if carry_J else J[::7]  # ties: the first minimising particle
    U = rng.standard_normal(4000)
    finite, jmin, k, smin = I.scan(U, F, J, carry_J, dim)
    assert finite
    assert _same(np.array([jmin, k, smin]), np.array(I.scan_parallel(F, J, carry_J, dim)))
    # NaN: the first NaN J wins (np.argmin), a NaN stretch is passed over (the parallel
    # min reduction), as in scan_parallel; and U's finiteness is seen
    F[37, 0, 0] = F[90, 1, 1] = np.nan
    if carry_J:
        J[37] = J[90] = np.nan
    a, b = I.scan(U, F, J, carry_J, dim)[1:], I.scan_parallel(F, J, carry_J, dim)
    assert a[1] == b[1] == 37 and np.isnan(a[0]) and np.isnan(b[0])
    assert _same(np.array(a), np.array(b))
    F[:] = np.nan
    assert _same(np.array(I.scan(U, F, J, carry_J, dim)[1:]), np.array(I.scan_parallel(F, J, carry_J, dim)))
    for bad in (np.nan, np.inf, -np.inf):
        V = U.copy()
        V[1234] = bad
        assert not I.scan(V, F, J, carry_J, dim)[0]


def test_permuted_ghost_copy_is_the_general_one():
    rng = np.random.default_rng(3)
    G, n = 200, 50
    perms = [np.eye(3)[list(p)] for p in ((0, 1, 2), (1, 0, 2), (2, 0, 1), (0, 2, 1))]
    S = np.array([perms[i % 4] * rng.choice([-1.0, 1.0], (3, 1)) for i in range(G)])
    T = np.array([perms[(i + 1) % 4] * rng.choice([-1.0, 1.0], (3, 1)) for i in range(G)])
    A = rng.standard_normal((n + G, 3, 3))
    A[:n][rng.random((n, 3, 3)) < 0.2] = 0.0
    A[:n][rng.random((n, 3, 3)) < 0.1] = -0.0  # signed zeros come out as the sum gives them
    src = rng.integers(0, n, G)
    pS, okS = signed_permutation(S)
    pT, okT = signed_permutation(T)
    assert okS and okT
    for SS, TT, pp in ((S, T, pS), (T, T, pT)):
        ref, got = A.copy(), A.copy()
        ghost_tensors(n, src, SS, TT, ref)
        ghost_tensors_permuted(n, *ghost_tensor_map(src, SS, TT, pp, pT), got)
        assert _same(ref, got)
        assert not _same(ref[n:], A[n:])  # the ghost rows were written
    # an oblique mirror is no signed permutation: the general copy stays in use
    m = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    assert not signed_permutation((np.eye(3) - 2 * np.outer(m, m))[None])[1]
    assert not signed_permutation((2.0 * np.eye(3))[None])[1]


def _old_rk2(sys, dt):
    """The RK2 step as it was before the stage sweeps wrote the strong entries."""
    U, U0, dU = sys.U, sys._U0, sys._dU
    t = sys.t
    U0[:] = U
    w1 = sys.rhs(U, t, dU)
    U += dt * dU
    work1 = sys.impose(U, t + dt)
    x_hat = sys.midpoint_positions(U0, U, dt)
    w2 = sys.rhs(U, t + dt, dU, x_hat)
    U[:] = 0.5 * (U0 + U + dt * dU)
    return 0.5 * dt * (w1 + w2) + 0.5 * work1 + sys.impose(U, t + dt)


def _walled_block():
    """A 2-D block pressed down on a wall by a ramped prescribed velocity on its top row
    (strong entries, a moving value) and drifting sideways: velocities and a wall together."""
    dx = 0.01
    X, vol = box_particles([0, 0], [0.1, 0.05], dx, 2)
    mat = make_material("neo_hookean", 1000.0, 1e6, 0.3)
    top = Velocity(region=lambda X: X[:, 1] > 0.05 - dx, value=(0.0, -2.0, 0.0),
                   time=TimeFunction.ramp_hold(2e-4), components=(1,), name="press")
    wall = RigidWall(point=(0, 0, 0), normal=(0, 1, 0), name="floor")

    def v0(X):
        v = np.zeros((len(X), 3))
        v[:, 0] = 0.3
        v[:, 1] = -1.0
        return v

    return Scene(X, vol, dx, 2, mat, [top, wall], initial_velocity=v0, close_faces=False)


def _plate():
    # RK2's stage hooks are under test: the plate's default (integrator=auto) is Verlet
    pr = presets.load("oscillating_plate")
    # (RK2 on the plate needs the full upwind and cfl <= 0.69: its former defaults)
    return pr.build(pr.resolve({"resolution": 4, "clamp": "sphinxsys", "integrator": "rk2",
                                "stabilisation.scale": 1.0, "cfl": 0.69}))


def _column():
    pr = presets.load("twisting_column")
    return pr.build(pr.resolve({"resolution": pr.params["resolution"].lo}))


@pytest.mark.parametrize("make", [_plate, _walled_block, _column])
def test_fused_stage_hooks_give_the_hooks_results(make):
    new, old = Simulation(make()), Simulation(make())
    old._stage_hooks(fuse=False)
    old._step_rule = _old_rk2
    if make is _walled_block:  # the case is what it says: both kinds, strong entries
        assert new.strong_entries(0.0)[0].size and new._imposers_rest and new._reaction_kind is None
    if make is _plate:
        assert new._reaction_kind is not None and new.strong_entries(0.0)[0].size
    for _ in range(25):
        new.step()
        old.step()
    assert _same(new.U, old.U)
    assert new.external_work == old.external_work and new.t == old.t
    if make is _walled_block:
        assert np.abs(new.wall_reaction(0)).max() > 0.0  # the wall took a load
        assert _same(new.wall_reaction(0), old.wall_reaction(0))


def test_run_schedule_lands_and_fires_as_asked():
    pr = presets.load("oscillating_plate")
    sim = Simulation(pr.build(pr.resolve({"resolution": 4, "clamp": "sphinxsys"})))
    times = np.array([0.0013, 0.004, 0.0041, 0.01])
    seen, every = [], []
    sim.run(0.01, [Callback(lambda s: seen.append(s.t), times=times),
                   Callback(lambda s: every.append(s.step_count), every_steps=5)])
    assert seen == [float(t) for t in times]  # landed on exactly, each once
    assert every == list(range(0, sim.step_count + 1, 5))
    assert all(type(t) is float for t in seen)


def test_run_holds_the_thread_count_and_gives_it_back():
    pr = presets.load("oscillating_plate")
    sim = Simulation(pr.build(pr.resolve({"resolution": 4})))
    sim.threads = 1
    seen = []
    before = numba.get_num_threads()
    sim.run(0.002, [Callback(lambda s: seen.append(numba.get_num_threads()), every_steps=1)])
    assert seen and set(seen) == {1}
    assert numba.get_num_threads() == before and not sim._threads_held
