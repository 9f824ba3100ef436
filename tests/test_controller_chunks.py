"""The workbench steps a compiled scene several steps per call (`RunController._steps`) with
the states, records and step counts of single steps (issue 16: the worker steps as fast as
`solidsph run`)."""

import numpy as np

from app.controller import RunController

PLATE = {"resolution": 4, "clamp": "sphinxsys", "t_end": 0.02, "frames": 5}


def _finished(monkeypatch, path):
    monkeypatch.setenv("SOLIDSPH_STEP_PATH", path)
    c = RunController("oscillating_plate", PLATE).ready(120)
    try:
        c.run().result(60)
        s = c.wait_for(lambda s: s["state"] in ("finished", "failed"), 300)
        sim = c._sim
        frames = [dict(f) for f in c._recorded]
        return s, sim, frames, c._step_wall
    finally:
        c.close()


def test_chunked_workbench_steps_are_the_single_steps(monkeypatch):
    s1, fast, f1, wall = _finished(monkeypatch, "compiled")
    s0, slow, f0, _ = _finished(monkeypatch, "python")
    assert s1["state"] == s0["state"] == "finished"
    assert fast.step_path == "compiled" and slow.step_path == "python"
    assert wall < 1.0  # the compiled calls ran and timed their steps (1.0 before any)
    assert fast.step_count == slow.step_count and fast.t == slow.t
    assert np.array_equal(fast.U, slow.U)
    assert len(f1) == len(f0) >= 5
    for a, b in zip(f1, f0, strict=True):
        assert a["time"] == b["time"] and a["step"] == b["step"]
        assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["sigma"], b["sigma"])
