"""Demo settings of the workbench: per preset, the overrides of its default run there.

A preset's own defaults are those of its benchmark (``solidsph run``); in the workbench a
default run should last long enough for a live edit to matter and short enough to watch:
20 s to 2 minutes on 2 cores. The values below were chosen from measured rates
(``NUMBA_NUM_THREADS=2``, a shared 2-core machine, compiled kernels; the wall time of a run
is ``t_end / Δt`` steps at the measured seconds per step, docs/benchmarks.md). Where the
resolution alone cannot bring a run into that range (the oscillating plate's 1 s is about
80 000 steps at any resolution the plate can take) the demo also shortens ``t_end``; a run
can always go on with *continue to*. Presets not listed run at their own defaults, which
already take 20 s to 2 minutes there.
"""

from __future__ import annotations

#: preset -> overrides of its default run in the workbench
DEMO: dict[str, dict] = {
    "bending_column": {"resolution": 6},  # 4: 11 s
    "coining": {"resolution": 110},  # 40: 3 s; 80: 12 s
    "low_dispersion_cube": {"resolution": 22},  # 8: 3 s; 14: 4 s
    "notched_plate_hole": {"resolution": 45},  # 65: 127 s; 50: 108 s
    "oscillating_plate": {"resolution": 4, "t_end": 0.12},  # 10, 1 s: 1400 s; 0.4 period
    "patch_test": {"resolution": 12, "t_end": 0.2},  # 6, 1 ms: 4 steps (an equilibrium)
    "prescribed_speed_crack": {"resolution": 200},  # 100: 4 s
    "spinning_cube": {"resolution": 10},  # 8: 19 s
    "twisting_column": {"resolution": 7},  # 6: 22 s
}


def demo_overrides(preset: str, overrides=None) -> dict:
    """The workbench's overrides for ``preset``: its demo values, then ``overrides`` (the
    user's: they win)."""
    return {**DEMO.get(preset, {}), **dict(overrides or {})}
