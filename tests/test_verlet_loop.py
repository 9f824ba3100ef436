"""The compiled Störmer–Verlet step (`solver.verlet_loop`) against the Python path.

Bit for bit: the same state, clock, step count and external work after hundreds of steps,
whether the steps are taken one per `Simulation.step`, one per `step_towards` (the
workbench) or many per call (`Simulation.run`), on the plate (both clamps, the default
H/10), on a plate whose clamp moves at a constant velocity (non-zero external work) and on
a free 3-D body (no constraints, no pair terms formed once). The callbacks see the same
states at the same steps; a failure is diagnosed at the same step and particle; a scene the
compiled step does not cover runs the Python path, and says so (`step_path`).
"""

import numpy as np
import pytest

from solver import integrator as I
from solver.errors import NumericalFailure, SceneError
from solver.materials import make_material
from solver.presets import load
from solver.reference import box_particles
from solver.scene import Scene, Velocity
from solver.simulation import Callback, Simulation, requested_step_path

PLATE = load("oscillating_plate")


def plate(res=10, clamp="sphinxsys", **more):
    return PLATE.build(PLATE.resolve({"resolution": res, "clamp": clamp, **more}))


def moving_clamp(res=6):
    """The plate with its clamp moving at a constant 0.01 m/s in y: reactions do work."""
    scene = plate(res)
    scene.boundaries = [Velocity(region=lambda X: X[:, 0] < 0.0, value=(0.0, 0.01, 0.0),
                                 name="clamp")]
    return scene


def free_cube():
    """A free 3-D elastic cube (5³ particles) spinning and shearing: no boundary at all."""
    X, vol = box_particles([0, 0, 0], [0.05, 0.05, 0.05], 0.01, 3)

    def v0(X):
        c = X - X.mean(axis=0)
        return np.stack([-3.0 * c[:, 1], 3.0 * c[:, 0], 2.0 * c[:, 0]], axis=1)

    mat = make_material("saint_venant_kirchhoff", 1000.0, 2e6, 0.3)
    return Scene(X, vol, 0.01, 3, mat, [], initial_velocity=v0, cfl=0.5, integrator="verlet",
                 angular_projection=False)


def pair(make):
    a, b = Simulation(make()), Simulation(make())
    b.compiled_path = False
    assert a.compiled_ok(), a._serial
    assert not b.compiled_ok()
    return a, b


def assert_same(a, b):
    assert a.step_path == "compiled" and b.step_path == "python"
    assert np.array_equal(a.U, b.U)
    assert a.t == b.t and a.step_count == b.step_count and a.dt == b.dt
    assert a.external_work == b.external_work
    assert a._fsal == b._fsal and a._scan_cache == b._scan_cache


SCENES = {"plate": plate, "plate_pysph": lambda: plate(6, "pysph"),
          "moving_clamp": moving_clamp, "free_cube": free_cube}


@pytest.mark.parametrize("name", list(SCENES))
def test_bit_for_bit_with_the_python_path(name):
    a, b = pair(SCENES[name])
    seen = {"a": [], "b": []}

    def cbs(key):
        def frame(s):
            seen[key].append(("frame", s.step_count, s.t, s.U.copy()))

        def every(s):
            seen[key].append(("every", s.step_count, s.t))

        # frames at awkward times (landing steps), a callback every 7 steps
        return [Callback(frame, times=[3e-4, 1.1e-3, 2.05e-3, 3e-3]), Callback(every, every_steps=7)]

    a.run(3e-3, cbs("a"))
    b.run(3e-3, cbs("b"))
    assert a.step_count >= 50
    assert_same(a, b)
    assert len(seen["a"]) == len(seen["b"]) and len(seen["a"]) > 10
    for ea, eb in zip(seen["a"], seen["b"], strict=True):
        assert ea[:3] == eb[:3]
        if ea[0] == "frame":
            assert np.array_equal(ea[3], eb[3])
    for _ in range(60):  # Simulation.step: the CFL step, then given steps
        a.step()
        b.step()
    for _ in range(40):
        a.step(1e-6)
        b.step(1e-6)
    assert_same(a, b)
    for _ in range(120):  # the workbench's step_towards, landing on its target
        a.step_towards(a.t + 5e-4)
        b.step_towards(b.t + 5e-4)
    assert_same(a, b)
    assert a.step_count > 250
    if name == "moving_clamp":
        assert a.external_work != 0.0


def test_run_takes_steps_in_few_calls():
    """`run` calls the compiled step once per stretch between callbacks (at most
    `CHUNK_STEPS` steps), and a coalesced every-step callback once per call."""
    sim = Simulation(plate(4))
    calls, coalesced = [], []
    inner = sim.steps_towards

    def counting(*args):
        taken = inner(*args)
        calls.append(taken)
        return taken

    sim.steps_towards = counting
    sim.run(0.02, [Callback(lambda s: coalesced.append(s.step_count), every_steps=1, coalesce=True),
                   Callback(lambda s: None, times=[0.01, 0.02])])
    assert sim.step_path == "compiled"
    assert sum(calls) == sim.step_count
    assert max(calls) <= I.CHUNK_STEPS
    assert len(calls) < sim.step_count / 50
    assert coalesced[0] == 0 and coalesced[-1] == sim.step_count and len(coalesced) == len(calls) + 1


def test_stop_from_a_callback_and_the_same_failure():
    a, b = pair(lambda: plate(4))
    stop = lambda s: s.step_count < 37  # noqa: E731 - False stops the run
    a.run(0.01, [Callback(stop, every_steps=1)])
    b.run(0.01, [Callback(stop, every_steps=1)])
    assert a.step_count == b.step_count == 37
    assert_same(a, b)
    for s in (a, b):  # a particle made to collapse: J <= 0 after the next step
        s.F[11] = np.diag([1.0, -1e-3, 1.0])
        s._fsal = None
    errs = []
    for s in (a, b):
        with pytest.raises(NumericalFailure) as e:
            s.run(0.02, [])
        errs.append(e.value)
    assert str(errs[0]) == str(errs[1]) and errs[0].args == errs[1].args
    assert_same(a, b)


def test_nan_is_named_at_its_step_and_particle():
    a, b = pair(lambda: plate(4))
    for s in (a, b):
        s.run(1e-3, [])
        s.p[5, 1] = np.nan
    msgs = []
    for s in (a, b):
        with pytest.raises(NumericalFailure, match="non-finite") as e:
            s.step_towards(s.t + 1e-3)
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1]
    assert a.step_count == b.step_count


def test_uncovered_scenes_take_the_python_path(monkeypatch):
    sim = Simulation(plate(4, integrator="rk2"))
    sim.step()
    assert sim.step_path == "python" and sim.integrator == "rk2"
    # a replaced instance method (instrumentation) keeps the Python path
    sim = Simulation(plate(4))
    sim.gradient_rates = sim.gradient_rates
    sim.step()
    assert sim.step_path == "python"
    # a clamp whose velocity varies in time
    scene = plate(4)
    from solver.scene import TimeFunction

    scene.boundaries = [Velocity(region=lambda X: X[:, 0] < 0.0, value=(0.0, 0.01, 0.0),
                                 time=TimeFunction.ramp_hold(1e-3), name="clamp")]
    sim = Simulation(scene)
    sim.step()
    assert sim.step_path == "python" and not sim.compiled_ok()
    assert "prescribed velocities varying in time" in sim._serial
    # the switch
    monkeypatch.setenv("SOLIDSPH_STEP_PATH", "python")
    sim = Simulation(plate(4))
    sim.step()
    assert sim.step_path == "python"
    monkeypatch.setenv("SOLIDSPH_STEP_PATH", "fast")
    with pytest.raises(SceneError, match="SOLIDSPH_STEP_PATH.*'fast'.*'compiled', 'python'"):
        Simulation(plate(4))
    assert requested_step_path({}) == "compiled"


def test_threads_above_one_take_the_python_path():
    sim = Simulation(plate(4))
    sim.threads = 2  # as a large scene (or a user's thread count) would
    sim._serial = None
    assert not sim.compiled_ok() and "more than one thread" in sim._serial


def test_a_changed_kernel_source_empties_the_compiled_steps_cache(tmp_path, monkeypatch):
    """numba checks only verlet_loop.py's stamp: a change in a kernel it compiles in (rhs,
    materials) must empty its cache, else the compiled step runs the old kernels."""
    from solver import verlet_loop as VL

    flushed = []

    class Cache:
        _cache_path = str(tmp_path)

        def flush(self):
            flushed.append(1)

    class Fn:
        _cache = Cache()

    assert VL.drop_stale_cache((Fn,)) and flushed == [1]  # no stamp yet
    assert not VL.drop_stale_cache((Fn,)) and flushed == [1]  # same sources
    monkeypatch.setattr(VL, "_sources_digest", lambda: "a kernel changed")
    assert VL.drop_stale_cache((Fn,)) and flushed == [1, 1]
    assert (tmp_path / "verlet_loop.deps").read_text() == "a kernel changed"
    assert "rhs.py" in VL._DEPENDS and "materials" in VL._DEPENDS
