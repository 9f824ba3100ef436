"""The crack tip between particles: `solver.observers.crack_front` / `crack_tip_motion`.

The particle tip (`crack_tip`) moves in whole spacings, so its rate is a train of spikes;
the workbench's former secant over 8 history samples still swung by 19 % of the speed on the
prescribed-speed crack. `crack_tip_motion` fits a line through the last `TIP_WINDOW` front
events (insertion time, distance). The prescribed crack's speed is known exactly (6000 m/s
by default), so the measured speed must approach it. Figures measured 2026-12-15 at the
default resolution 100 (dx = 1 mm), sampled every step from 2 µs (the window filled) until
2 mm before the crack stops: new rms error 0.74 %, worst 1.96 %, rms change between
successive samples 0.58 % of V; the 8-sample secant of the stepping tip: 5.7 %, 18.6 %,
8.5 %.
"""

from __future__ import annotations

import collections
import math
from types import SimpleNamespace

import numpy as np
import pytest

from solver import observers as O


def _row_sim(V=6000.0, dx=1e-3, dt=1.0234e-7, n=80, stop=None):
    """A stand-in with one row of particles cracked when a front at V passes them (at the
    first whole step after, as `solver.fracture` inserts)."""
    X = np.zeros((n, 3))
    X[:, 0] = (np.arange(n) + 0.5) * dx
    t_cross = X[:, 0] / V
    crack_time = np.ceil(t_cross / dt) * dt
    if stop is not None:
        crack_time[X[:, 0] > stop] = np.inf  # never reached
    sim = SimpleNamespace(X=X, ref=SimpleNamespace(dx=dx), dim=2, t=0.0,
                          fracture=SimpleNamespace(origin=(0.0, 0.0), precracks=[]),
                          crack=np.zeros(n, np.int8), crack_time=np.full(n, np.nan))

    def at(t):
        sim.t = t
        done = crack_time <= t + 1e-15
        sim.crack[:] = done
        sim.crack_time[:] = np.where(done, crack_time, np.nan)
        return sim

    return at


def test_front_events_are_the_staircase_corners():
    at = _row_sim()
    t, d = O.crack_front(at(3e-6))
    assert len(t) == int(np.count_nonzero(at(3e-6).crack)) == 18
    assert np.all(np.diff(t) > 0) and np.all(np.diff(d) > 0)


def test_speed_of_a_steady_front_and_its_distance_between_particles():
    V, dx, dt = 6000.0, 1e-3, 1.0234e-7
    at = _row_sim(V, dx, dt)
    for t in np.arange(3e-6, 12e-6, dt / 3):
        sim = at(t)
        d, v = O.crack_tip_motion(sim)
        assert v == pytest.approx(V, rel=0.03)
        D_last = O.crack_tip(sim)[1]
        assert D_last <= d <= D_last + dx + 1e-12  # sub-spacing, never past the next particle
        assert abs(d - V * t) < 0.5 * dx + V * dt  # the front, up to the step's lag


def test_an_arrested_crack_slows_down():
    V, dx = 6000.0, 1e-3
    at = _row_sim(V, dx, stop=0.04)
    t_stop = 0.04 / V
    speeds = [O.crack_tip_motion(at(t_stop + k * 1e-6))[1] for k in range(1, 8)]
    assert np.all(np.diff(speeds) < 0), speeds
    assert speeds[-1] < 0.25 * V
    d = O.crack_tip_motion(at(t_stop + 1e-5))[0]
    assert d <= 0.04 + dx  # held at the last particle plus a spacing


def test_no_crack_and_one_event():
    at = _row_sim()
    assert O.crack_tip_motion(at(0.0)) == (0.0, 0.0)
    assert O.crack_tip_motion(at(1.5e-7)) == (pytest.approx(0.5e-3), 0.0)


def test_prescribed_speed_crack_speed_approaches_the_prescribed_one():
    from solver import presets, session

    pr = presets.load("prescribed_speed_crack")
    P = pr.resolve({})
    sim = session.build_simulation(pr, P, {})
    V, stop = P["crack_speed"], 0.8 * 0.1
    secant = collections.deque([(0.0, 0.0)], maxlen=8)  # the former workbench estimate
    rows = []
    while sim.t < P["t_end"] * (1 - 1e-9):
        sim.step()
        d_old = O.crack_tip(sim)[1]
        tp, dp = secant[0]
        secant.append((sim.t, d_old))
        if 2e-6 < sim.t and V * sim.t < stop - 2e-3:
            rows.append(((d_old - dp) / (sim.t - tp), O.crack_tip_motion(sim)[1]))
    old, new = (np.array(c) / V - 1.0 for c in zip(*rows, strict=True))
    rms = lambda e: math.sqrt(float(np.mean(e ** 2)))  # noqa: E731
    assert len(rows) > 80
    assert rms(new) < 0.015 and np.max(np.abs(new)) < 0.03, (rms(new), np.max(np.abs(new)))
    assert rms(np.diff(new)) < 0.2 * rms(np.diff(old)), (rms(np.diff(new)), rms(np.diff(old)))
