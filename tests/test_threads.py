"""The small-scene thread rule (`solver.simulation.step_threads`): one thread below
SMALL_SCENE_PAIRS pair slots, numba's count restored after each step, the user's
NUMBA_NUM_THREADS kept."""

import numba

from solver import presets
from solver import simulation as S


def test_rule_picks_one_thread_for_small_scenes_only():
    if numba.config.NUMBA_NUM_THREADS < 2:
        assert S.step_threads(10, env={}) is None  # nothing to choose on one core
        return
    assert S.step_threads(S.SMALL_SCENE_PAIRS - 1, env={}) == 1
    assert S.step_threads(S.SMALL_SCENE_PAIRS, env={}) is None
    assert S.step_threads(10, env={"NUMBA_NUM_THREADS": "2"}) is None  # the user's choice


def test_a_step_gives_the_callers_thread_count_back():
    pr = presets.load("oscillating_plate")
    sim = S.Simulation(pr.build(pr.resolve({"resolution": 4})))
    sim.threads = 1
    seen = []
    orig = sim._step

    def spy(dt):
        seen.append(numba.get_num_threads())
        return orig(dt)

    sim._step = spy
    before = numba.get_num_threads()
    sim.step()
    assert seen == [1] and numba.get_num_threads() == before
    sim.threads = None
    sim.step()
    assert seen == [1, before]
