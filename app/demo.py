"""Demo settings of the workbench: per preset, the overrides of its default run there.

A preset's own defaults are those of its benchmark (``solidsph run``); in the workbench a
default run should last long enough for a live edit to matter and short enough to watch:
20 s to 2 minutes on 2 cores. `DEMO` says how the values were chosen (process CPU time of
a one-thread run, the run's length on a quiet core); `estimate` measures the solver alone
(``--full``: the whole run), `workbench_run` the run through the controller as the page
makes it. Presets not listed run at their own defaults, which already take that long. A
run can always go on with *continue to*.
"""

from __future__ import annotations

#: preset -> overrides of its default run in the workbench. Chosen 2026-12-15 from the
#: process CPU time of the whole run with one thread (``NUMBA_NUM_THREADS=1 python -m
#: app.demo --full``: the solver alone; ``--workbench``: through the run controller), which
#: is what the run takes of wall-clock time on a quiet core: the six engineers' load on the
#: shared 2-core machine stretched the wall time 1-7x and had made the earlier choices (by
#: wall time) two to twenty times too short. Aimed at 40-70 s of CPU, so that a 2-thread
#: run (up to about 1.7x faster on the large sets) stays above 20 s and a loaded one below
#: 2 minutes. The workbench costs more than the solver alone: each of its 200 timeline
#: frames costs about 4 steps and the fracture presets' history samples find the crack tip
#: (measured: prescribed crack at 440, 550 steps, 96 s against about 40 s; Kalthoff-Winkler
#: at 190, 102 s against 59 s), so the values were chosen with ``CPU(solver) x (1 + 800 /
#: steps)`` near 50-60 s. The comments give the solver alone's CPU seconds at the former
#: value; docs/benchmarks.md section 8 has the table, measured and estimated.
#: Where the physics fixes t_end (the fracture cases) the resolution rises.
DEMO: dict[str, dict] = {
    "beam_impact_mixed_mode": {"resolution": 48},  # default 38: 21.8 s
    "bending_column": {"resolution": 8},  # 6: 12.3 s; 8: 39.9 s (see below)
    "coining": {"resolution": 120},  # 110: 19.8 s
    "crack_branching": {"resolution": 240},  # default 200: 17.6 s; 280: 99 s workbench
    "kalthoff_winkler": {"resolution": 160},  # default 100: 8.6 s; 190: 102 s workbench
    "low_dispersion_cube": {"resolution": 22, "t_end": 0.0632},  # one period: 17.8 s
    "notched_plate_hole": {"resolution": 85},  # 45: 5.9 s
    "patch_test": {"resolution": 10, "t_end": 1.2},  # t_end 0.2: 7.5 s
    "plate_hole_notch_position": {"resolution": 140},  # default 80: 6.4 s
    "prescribed_speed_crack": {"resolution": 360},  # 200: 3.8 s; 440: 96 s workbench
    "spinning_cube": {"resolution": 14},  # 10: 7.8 s; 14: 32.5 s (see below)
    "swinging_cube": {"resolution": 12},  # default 8: 4.5 s; 12: 24.5 s
    "mesh_body": {"t_end": 0.04},  # 0.02 s: 13.0 s; 0.04 s: ~26 s
    "twisting_column": {"t_end": 1.2},  # 0.3 s: 9.7 s; 1.2 s: 34.6 s
}
#: The 3-D bodies: with the closure's faster set-up solve (pair rows eliminated first,
#: solver/boundary/faces.py::least_norm) spinning_cube 14, swinging_cube 12 and
#: bending_column 8 build in 0.1-17 s CPU without the closure cache (once; cached after);
#: mesh_body at 10 took 96 s to build, so it keeps resolution 8 and runs twice as long (the
#: torus spins freely: its energy certificate passes at 0.04 s, margin 1.6e-4). Each of the
#: four passes its energy certificate at these values (`solidsph run P --set ...`, margins
#: 0.0067, 0.0094, 0.0041, 1.6e-4). The twisting column at 9 across did not finish building
#: in 10 minutes on the loaded machine before that solve (not re-measured): it keeps its
#: default 6 across and runs 1.2 s (4 and 5 across run 5 s with the ballistic energy never rising,
#: presets/twisting_column.py). Figures: the solver alone, one thread, process CPU time
#: (`estimate`, 8 s of stepping extrapolated), measured 2026-12-15 while a CI replica ran.
#: At their own defaults (not listed): oscillating_plate (resolution 10, 1 s; the former
#: demo 4 / 0.12 s took 0.5 s), taylor_bar 27.0 s, taylor_bar_slides 31.7 s


def demo_overrides(preset: str, overrides=None) -> dict:
    """The workbench's overrides for ``preset``: its demo values, then ``overrides`` (the
    user's: they win)."""
    return {**DEMO.get(preset, {}), **dict(overrides or {})}


def estimate(name: str, overrides=None, budget: float = 5.0, full: bool = False) -> dict:
    """The wall time of ``name``'s whole run at ``overrides`` (default: its demo values),
    estimated as above: built, two steps to compile, stepped for ``budget`` wall-clock
    seconds, then ``t_end / mean Δt`` steps at the measured seconds per step.

    ``full``: step the whole run to ``t_end`` instead (``budget`` ignored). Either way the
    process CPU time of the stepping is measured as well (``cpu_s``, and ``cpu_estimate_s``
    for the whole run): with ``NUMBA_NUM_THREADS=1`` a run's CPU time is what it would take
    of wall-clock time alone on a quiet core, which a machine shared with other users (whose
    load stretches the wall time) does not give.
    """
    import time

    from solver import presets, session

    pr = presets.load(name)
    over = demo_overrides(name) if overrides is None else dict(overrides)
    P = pr.resolve(over)
    sim = session.build_simulation(pr, P, over)
    sim.step()
    sim.step()
    t0, c0, n, ts = time.perf_counter(), time.process_time(), 0, sim.t
    while (full or time.perf_counter() - t0 < budget) and sim.t < P["t_end"]:
        sim.step()
        n += 1
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = (P["t_end"] - ts) * n / (sim.t - ts) + 2  # the two compiling steps counted too
    return {"preset": name, "overrides": over, "particles": sim.n, "stepped": n + 2,
            "s_per_step": wall / n, "steps": round(steps), "estimate_s": steps * wall / n,
            "cpu_s": cpu, "cpu_estimate_s": steps * cpu / n}


def workbench_run(name: str, overrides=None, timeout: float = 1800.0) -> dict:
    """``name``'s whole demo run as the workbench makes it: a `app.controller.RunController`
    (no page, no 3-D view) built at ``overrides`` (default: the demo values), two steps to
    compile, then Run to ``t_end``. Measured: wall and process CPU time of the run (the
    worker's stepping with its history samples and timeline frames; with
    ``NUMBA_NUM_THREADS=1`` the CPU time is the run's length on a quiet core)."""
    import tempfile
    import time

    from app.controller import RunController

    over = demo_overrides(name) if overrides is None else dict(overrides)
    with tempfile.TemporaryDirectory() as tmp:
        c = RunController(name, over, export_dir=tmp).ready(600)
        try:
            c.step(2).result(600)  # compiled (or loaded from numba's cache) before timing
            w0, c0 = time.perf_counter(), time.process_time()
            c.run().result(60)
            s = c.wait_for(lambda s: s["state"] in ("finished", "failed"), timeout, poll=0.2)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        finally:
            c.close()
    return {"preset": name, "overrides": over, "state": s["state"], "t": s.get("t"),
            "steps": s.get("step"), "wall_s": wall, "cpu_s": cpu}


if __name__ == "__main__":  # NUMBA_NUM_THREADS=1 python -m app.demo [--full|--workbench] [PRESET ...]
    import json
    import sys

    from solver import presets

    args = sys.argv[1:]
    full, wb = "--full" in args, "--workbench" in args
    names = [a for a in args if a not in ("--full", "--workbench")]
    for name in names or sorted(presets.available()):
        r = workbench_run(name) if wb else estimate(name, full=full)
        print(json.dumps(r), flush=True)
