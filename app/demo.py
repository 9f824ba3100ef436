"""Demo settings of the workbench: per preset, the overrides of its default run there.

A preset's own defaults are those of its benchmark (``solidsph run``); in the workbench a
default run should last long enough for a live edit to matter and short enough to watch:
20 s to 2 minutes on 2 cores. The values below were chosen from measured rates
(``NUMBA_NUM_THREADS=2``, a shared 2-core machine, compiled kernels: each preset built,
stepped for 4-5 s of wall-clock time, and its run estimated as ``t_end / mean Δt`` steps at
the measured seconds per step). Where the
resolution alone cannot bring a run into that range (the oscillating plate's 1 s is about
80 000 steps at any resolution the plate can take) the demo also shortens ``t_end``; a run
can always go on with *continue to*. Presets not listed run at their own defaults, which
already take 20 s to 2 minutes there.
"""

from __future__ import annotations

#: preset -> overrides of its default run in the workbench. The comments give the estimated
#: wall time of the whole run (t_end / Δt steps at the measured s per step, compiled
#: kernels) on the shared 2-core machine of 2026-12-15, a lighter and a heavier loaded pass
#: (the load of other users changed the step cost up to 5x between the passes);
#: ``NUMBA_NUM_THREADS=2 python -m app.demo [PRESET ...]`` measures them again
DEMO: dict[str, dict] = {
    "bending_column": {"resolution": 6},  # default 4: 11 s; 6: 11 s (1882 steps)
    "coining": {"resolution": 110},  # default 40: 3 s; 80: 12 s; 110: 19 s
    "low_dispersion_cube": {"resolution": 22},  # default 8: 3 s; 14: 4 s; 22: 48 s
    "notched_plate_hole": {"resolution": 45},  # default 65: 127 s; 50: 108 s; 45: 63 s
    "oscillating_plate": {"resolution": 4, "t_end": 0.12},  # 10, 1 s: 1400 s; 4, 0.15 s: 120 s
    "patch_test": {"resolution": 10, "t_end": 0.2},  # 6, 1 ms: 4 steps; 12, 0.2 s: 25-130 s
    "prescribed_speed_crack": {"resolution": 200},  # default 100: 4 s; 200: 25-35 s
    "spinning_cube": {"resolution": 10},  # default 8: 19 s; 10: 31-52 s
}
#: at their own defaults (not listed): beam_impact_mixed_mode 41-50 s, crack_branching
#: 54-58 s, kalthoff_winkler 30 s, plate_hole_notch_position 31-158 s, swinging_cube 40-58 s,
#: taylor_bar 62-67 s, taylor_bar_slides 65-72 s, twisting_column 22 s (resolution 7: 124 s
#: in the heavier pass, so its default 6 stays)


def demo_overrides(preset: str, overrides=None) -> dict:
    """The workbench's overrides for ``preset``: its demo values, then ``overrides`` (the
    user's: they win)."""
    return {**DEMO.get(preset, {}), **dict(overrides or {})}


def estimate(name: str, overrides=None, budget: float = 5.0) -> dict:
    """The wall time of ``name``'s whole run at ``overrides`` (default: its demo values),
    estimated as above: built, two steps to compile, stepped for ``budget`` wall-clock
    seconds, then ``t_end / mean Δt`` steps at the measured seconds per step."""
    import time

    from solver import presets, session

    pr = presets.load(name)
    over = demo_overrides(name) if overrides is None else dict(overrides)
    P = pr.resolve(over)
    sim = session.build_simulation(pr, P, over)
    sim.step()
    sim.step()
    t0, n, ts = time.perf_counter(), 0, sim.t
    while time.perf_counter() - t0 < budget and sim.t < P["t_end"]:
        sim.step()
        n += 1
    wall = time.perf_counter() - t0
    steps = P["t_end"] * n / (sim.t - ts)
    return {"preset": name, "overrides": over, "particles": sim.n,
            "s_per_step": wall / n, "steps": round(steps), "estimate_s": steps * wall / n}


if __name__ == "__main__":  # NUMBA_NUM_THREADS=2 python -m app.demo [PRESET ...]
    import json
    import sys

    from solver import presets

    for name in sys.argv[1:] or sorted(presets.available()):
        print(json.dumps(estimate(name)), flush=True)
