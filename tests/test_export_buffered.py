"""The result set written in slabs (`ResultWriter` ``flush_frames`` > 1, what ``solidsph
run`` uses): the same file values as frame by frame, bit for bit, and every frame accepted
kept on each exit path the writer sees (close, fail, an exception in the ``with`` block,
a refused frame)."""

import numpy as np
import pytest

import solver.export.netcdf as N
from solver.errors import OutputError

n = 40


def _writer(path, **kw):
    rng = np.random.default_rng(0)
    return N.ResultWriter(path, preset="p", parameters={"a": 1}, dim=2,
                          static={"X": rng.random((n, 3)), "volume": np.ones(n),
                                  "mass": np.ones(n)}, **kw)


def _frames(count):
    rng = np.random.default_rng(1)
    out = []
    for i in range(count):
        fr = {"time": 0.1 * i, "step": 10 * i, "dt": 1e-3, "x": rng.standard_normal((n, 3)),
              "F": rng.standard_normal((n, 3, 3)), "J": rng.random(n),
              "kinetic_energy": float(rng.random()), "probe_tip": float(rng.random()),
              "linear_momentum": rng.standard_normal(3)}
        if i % 5 == 3:
            del fr["J"]  # a frame lacking a field: NaN there
        if i >= 7:
            fr["v"] = rng.standard_normal((n, 3))  # a field that appears mid-run
        out.append(fr)
    return out


def _read(path):
    import netCDF4

    with netCDF4.Dataset(path) as ds:
        return ds.getncattr("status"), {k: np.asarray(v[:]) for k, v in ds.variables.items()}


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), k


@pytest.mark.parametrize("flush_frames", [2, 4, 16, 64])
def test_slabs_write_the_frames_bit_for_bit(tmp_path, flush_frames):
    frames = _frames(23)
    with _writer(tmp_path / "one.nc") as w:
        for fr in frames:
            w.append(fr)
    with _writer(tmp_path / "slab.nc", flush_frames=flush_frames) as w:
        for i, fr in enumerate(frames):
            assert w.append(fr) == i
            assert w.frames == i + 1
            assert w.pending == (i + 1) % flush_frames
    s1, a = _read(tmp_path / "one.nc")
    s2, b = _read(tmp_path / "slab.nc")
    assert s1 == s2 == "complete"
    assert a["x"].shape[0] == 23 and np.isnan(a["J"][3]).all() and np.isnan(a["v"][:7]).all()
    _same(a, b)


def test_flush_seconds_and_bad_settings(tmp_path):
    w = _writer(tmp_path / "t.nc", flush_frames=1000, flush_seconds=1e-9)
    for fr in _frames(3):
        w.append(fr)
        assert w.pending == 0  # written at once: the time since the last flush has passed
    w.close()
    for bad in ({"flush_frames": 0}, {"flush_seconds": 0.0}, {"flush_seconds": float("nan")}):
        with pytest.raises(ValueError, match="flush_frames must be >= 1"):
            _writer(tmp_path / "b.nc", overwrite=True, **bad)


def test_every_exit_path_keeps_the_buffered_frames(tmp_path):
    frames = _frames(6)
    w = _writer(tmp_path / "fail.nc", flush_frames=100)
    for fr in frames:
        w.append(fr)
    assert w.pending == 6
    w.fail("numerical failure: non-finite x")
    status, a = _read(tmp_path / "fail.nc")
    assert status == "failed: numerical failure: non-finite x" and a["time"].shape == (6,)
    assert a["x"].tobytes() == np.stack([fr["x"][:, :2] for fr in frames]).tobytes()
    with pytest.raises(KeyboardInterrupt):
        with _writer(tmp_path / "ctx.nc", flush_frames=100) as w:
            for fr in frames[:4]:
                w.append(fr)
            raise KeyboardInterrupt
    status, a = _read(tmp_path / "ctx.nc")
    assert status == "failed: KeyboardInterrupt" and a["time"].shape == (4,)


def test_a_refused_frame_keeps_the_ones_buffered(tmp_path, monkeypatch):
    """The room check counts the buffered frames: the frame that does not fit raises with
    nothing of it written, and `fail` still writes the frames before it."""
    frames = _frames(5)
    w = _writer(tmp_path / "full.nc", flush_frames=100)
    w.append(frames[0])
    w.append(frames[1])
    need = w._pending_bytes

    class Full:  # room for the two buffered frames and the reserve, not for a third
        f_frsize, f_bavail = 1, need + N.CLOSE_RESERVE + 100

    monkeypatch.setattr(N.os, "statvfs", lambda p: Full())
    with pytest.raises(OutputError, match="no space left on device"):
        w.append(frames[2])
    assert w.frames == 2 and w.pending == 2
    w.fail("cannot write")
    status, a = _read(tmp_path / "full.nc")
    assert status == "failed: cannot write" and a["time"].tolist() == [0.0, 0.1]


def test_the_buffer_keeps_the_values_of_the_call(tmp_path):
    """A frame's arrays are copied when buffered: a caller that reuses them in place (a
    live view's scratch arrays) does not change what is written."""
    frames = _frames(3)
    x = frames[0]["x"].copy()
    w = _writer(tmp_path / "reuse.nc", flush_frames=10)
    for fr in frames:
        w.append(fr)
        fr["x"][:] = -1.0
        fr["F"] *= 2.0
    w.close()
    _, a = _read(tmp_path / "reuse.nc")
    assert a["x"][0].tobytes() == np.ascontiguousarray(x[:, :2]).tobytes()
    assert not (a["x"] == -1.0).any()
