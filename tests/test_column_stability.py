"""The twisting column at its minimum resolution for seconds, not the 0.3 s of its header.

Issue 17: at 3 particles across (then allowed) ``solidsph run twisting_column --set
resolution=3 --set t_end=2.5`` failed at t = 2.13 s after the ballistic energy rose 4.4x
above its start. Linearised about rest, the 3-across step has a growing mode: the
cross-section's breathing mode (the eight outer columns moving radially, the axis still,
smooth along Z), omega = 1224 rad/s, omega dt = 0.66 at cfl 0.3, which the upwind flux with
linear reconstruction hardly damps (damping ratio 0.017; 0.30 without the reconstruction),
so RK2's amplification of an undamped mode wins (|R| - 1 = 9.8e-3 per step; stable below
cfl ~ 0.25). At 4 across the least-damped fast mode has damping ratio 0.13 and the step is
stable up to cfl ~ 0.51. The preset's minimum resolution is now 4 (its help says why).
"""

from __future__ import annotations

import numpy as np
import pytest
from energy_bounds import rk2_step_growth

from solver import observers as O
from solver import presets
from solver.params import ParameterError
from solver.simulation import Callback, NumericalFailure, Simulation

T_END = 3.0  # s; at 3 across the energy passed B(0) at t = 1.58 s and p went non-finite at 2.13 s
ROUND_OFF = 1e-13


def _run_column(P):
    """Run the twisting column for resolved parameters ``P`` as `solidsph run` does (landing
    on the ``frames`` output times) and record the ballistic energy after every step."""
    pr = presets.load("twisting_column")
    sim = Simulation(pr.build(P))
    B, t, dts, rot = [O.ballistic_energy(sim)], [0.0], [], [0.0]

    def record(s):
        B.append(O.ballistic_energy(s))
        t.append(s.t)
        dts.append(s.dt)
        rot.append(pr.module.top_rotation(s))

    frames = Callback(lambda s: None, times=np.linspace(0.0, P["t_end"], P["frames"]))
    failure = None
    try:
        sim.run(P["t_end"], [frames, Callback(record, every_steps=1)])
    except NumericalFailure as e:
        failure = e
    return dict(sim=sim, B=np.asarray(B), t=np.asarray(t), dts=np.asarray(dts),
                rot=np.asarray(rot), failure=failure, W=O.external_work(sim))


def _allowed_rise(run):
    """The energy rise allowed above the start (relative): one RK2 step's worst case.

    TVD RK2 maps an undamped mode ``u' = i omega u`` to ``R(i theta) u``, ``theta = omega dt``,
    with ``|R|^2 = 1 + theta^4 / 4`` (tests/energy_bounds.py): its O(dt^3) local truncation
    error reaches the energy at fourth order. The fastest motion the CFL step is built on has
    ``omega = c_p / h`` (``dt = cfl h lambda_min / c_p``, so ``theta <= cfl``): one step may add
    at most ``(c_p dt / h)^4 / 4`` (2.0e-3 at cfl 0.3) to the energy of the modes it carries.
    A stable step (upwind damping beating that amplification on every mode) leaves the
    ballistic energy non-increasing, so an excess can be at most one such step; an excess
    beyond it has compounded over steps, which is the instability itself. The fixed base does
    no work (v = 0 there), so the bound is relative to B(0); plus round-off.
    """
    sim = run["sim"]
    return rk2_step_growth(sim.cp / sim.ref.h, run["dts"].max()) + ROUND_OFF


def _assert_never_rises(run, t_end):
    """No failure, the end reached, and B(t) <= B(0) (1 + tol) and <= min_{s<t} B(s) (1 + tol)
    at every step, tol = `_allowed_rise`."""
    sim, B = run["sim"], run["B"]
    assert run["failure"] is None, f"numerical failure: {run['failure']}"
    assert sim.t == pytest.approx(t_end, rel=1e-9)
    assert np.all(np.isfinite(B))
    assert run["W"] == 0.0
    tol = _allowed_rise(run)
    assert tol < 2.1e-3  # tight: far below the 4.4x rise of issue 17
    rise = B / B[0] - 1.0
    k = int(np.argmax(rise))
    assert rise[k] <= tol, (
        f"ballistic energy rose to {B[k] / B[0]:.6g} B(0) at t = {run['t'][k]:.4g} s "
        f"(allowed 1 + {tol:.3g})")
    # "never rises": not above any earlier value either (the energy falls to a few per cent
    # of B(0) over seconds, where a rise above B(0) would come late)
    running_min = np.minimum.accumulate(B)
    excess = B / running_min - 1.0
    k = int(np.argmax(excess))
    assert excess[k] <= tol, (
        f"ballistic energy rose to {B[k] / running_min[k]:.6g} times its earlier minimum "
        f"at t = {run['t'][k]:.4g} s (allowed 1 + {tol:.3g})")


def test_twisting_column_minimum_resolution_stable_for_seconds():
    """Twisting column at its minimum resolution (4 across, 384 particles), preset defaults
    otherwise (cfl 0.3, frames 31, neo-Hookean, Omega = 100 rad/s), to t = 3 s (8377 steps,
    some 8 torsional periods; about 9 s here with numba's cache warm, 45 s cold). Measured:
    B never above B(0) nor above an earlier value (not one step-to-step rise; none either in
    13568 steps to t = 5 s), B(3 s) = 0.086 B(0) (B(5 s) = 0.032 B(0)); allowed rise 2.0e-3.
    The same check at 3 across fails: B = 9.96 B(0) at t = 2.137 s, then non-finite p at
    2.138 s; to t_end = 1.5 s B stays below B(0) but has risen 1.52x above its minimum."""
    pr = presets.load("twisting_column")
    lo = pr.params["resolution"].lo
    assert lo == 4
    P = pr.resolve({"resolution": lo, "t_end": T_END})
    assert P["cfl"] == 0.3 and P["frames"] == 31  # the preset's defaults
    run = _run_column(P)
    _assert_never_rises(run, T_END)
    assert run["B"][-1] < 0.5 * run["B"][0]  # the upwind dissipation acts
    assert np.abs(run["rot"]).max() > 1.0  # the top really twists (radians)
    assert O.min_J(run["sim"]) > 0.0


def test_twisting_column_below_minimum_resolution_refused():
    pr = presets.load("twisting_column")
    assert "at least 4" in pr.params["resolution"].help
    for res in (3, 2):
        with pytest.raises(ParameterError) as ei:
            pr.resolve({"resolution": res})
        assert ei.value.name == "resolution"
        assert "'resolution'" in str(ei.value)
    assert pr.resolve({"resolution": 4})["resolution"] == 4
