"""Tests for solver.export: the netCDF-4 result set and the ParaView series."""

import hashlib
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from solver.export.netcdf import ResultWriter, check_schema, open_result, read_parameters
from solver.export.vtk import VTKWriter

ROOT = Path(__file__).resolve().parents[1]
N = 50
PARAMS = {"resolution": 10, "t_end": 1e-3, "material.model": "neo_hookean",
          "material.poisson_ratio": 0.3, "gravity": False}


def make_static(n=N, rng=None):
    rng = rng or np.random.default_rng(0)
    return {"X": rng.random((n, 3)), "volume": np.full(n, 1e-3), "mass": np.full(n, 1.0),
            "body": (np.arange(n) % 2).astype(np.int64)}


def make_frame(k, n=N, full=True):
    rng = np.random.default_rng(k)
    f = {"time": 0.1 * k, "step": 10 * k, "dt": 1e-4,
         "x": rng.random((n, 3)), "v": rng.random((n, 3)),
         "sigma": rng.random((n, 3, 3)), "F": np.tile(np.eye(3), (n, 1, 1)),
         "J": np.ones(n), "pressure": rng.random(n), "von_mises": rng.random(n),
         "kinetic_energy": 1.0 + k, "strain_energy": 2.0, "ballistic_energy": 0.0,
         "external_work": 3.0, "linear_momentum": np.array([1.0, 2.0, 3.0]),
         "angular_momentum": np.array([4.0, 5.0, 6.0])}
    if not full:
        for key in ("v", "sigma", "F", "J", "pressure", "von_mises", "strain_energy"):
            del f[key]
    return f


def write(path, dim, frames=3, **kw):
    with ResultWriter(path, preset="cube", parameters=PARAMS, static=make_static(),
                      dim=dim, **kw) as w:
        for k in range(frames):
            w.append(make_frame(k))
    return w


@pytest.mark.parametrize("dim", [2, 3])
def test_round_trip(tmp_path, dim):
    path = tmp_path / "r.nc"
    write(path, dim)
    with open_result(path) as ds:
        assert check_schema(ds, required_fields=("x", "v")) == []
        assert ds.sizes["time"] == 3
        assert ds.sizes["particle"] == N
        assert ds.sizes["component"] == dim
        assert ds.sizes["i"] == ds.sizes["j"] == ds.sizes["axis"] == 3
        assert ds["x"].dims == ("time", "particle", "component")
        assert ds["sigma"].dims == ("time", "particle", "i", "j")
        assert ds["linear_momentum"].dims == ("time", "component")
        assert ds["angular_momentum"].dims == ("time", "axis")
        np.testing.assert_array_equal(ds["time"].values, [0.0, 0.1, 0.2])
        np.testing.assert_array_equal(ds["step"].values, [0, 10, 20])
        assert ds["step"].dtype == np.int64
        for k in range(3):
            f = make_frame(k)
            np.testing.assert_array_equal(ds["x"].values[k], f["x"][:, :dim])
            np.testing.assert_array_equal(ds["sigma"].values[k], f["sigma"])
            np.testing.assert_array_equal(ds["linear_momentum"].values[k],
                                          f["linear_momentum"][:dim])
        np.testing.assert_array_equal(ds["X"].values, make_static()["X"][:, :dim])
        np.testing.assert_array_equal(ds["body"].values, np.arange(N) % 2)
        for name in ("x", "X", "v", "time", "sigma", "kinetic_energy", "J"):
            assert ds[name].dtype == np.float64, name
        units = {n: ds[n].attrs["units"] for n in ds.variables}
        assert units["time"] == "s" and units["dt"] == "s" and units["x"] == "m"
        assert units["v"] == "m s-1" and units["sigma"] == "Pa" and units["F"] == "1"
        assert units["pressure"] == "Pa" and units["von_mises"] == "Pa"
        assert units["linear_momentum"] == "kg m s-1"
        assert units["angular_momentum"] == "kg m2 s-1"
        assert units["step"] == "1" and units["body"] == "1"
        if dim == 3:
            assert units["volume"] == "m3" and units["mass"] == "kg"
            assert units["kinetic_energy"] == "J"
        else:
            assert units["volume"] == "m2" and units["mass"] == "kg m-1"
            assert units["kinetic_energy"] == "J m-1"
        a = ds.attrs
        assert a["Conventions"] == "CF-1.10"
        assert a["preset"] == "cube" and a["title"]
        assert a["solver_version"] == "0.1.0"
        assert a["created"].endswith("Z")
        assert a["status"] == "complete"
        assert json.loads(a["parameters"]) == PARAMS
        assert read_parameters(ds) == PARAMS


def test_absent_fields_are_absent(tmp_path):
    path = tmp_path / "r.nc"
    with ResultWriter(path, preset="cube", parameters=PARAMS, static=make_static(),
                      dim=3) as w:
        for k in range(2):
            w.append(make_frame(k, full=False))
    with open_result(path) as ds:
        assert check_schema(ds) == []
        for name in ("v", "sigma", "F", "J", "pressure", "von_mises", "strain_energy",
                     "crack", "plastic_strain", "temperature"):
            assert name not in ds.variables, name
        assert "x" in ds.variables and "kinetic_energy" in ds.variables
        # only used dimensions show up in xarray
        assert "i" not in ds.sizes
        assert check_schema(ds, required_fields=("v",)) == ["missing variable 'v'"]


def test_optional_fields_and_fields_filter(tmp_path):
    path = tmp_path / "r.nc"
    with ResultWriter(path, preset="cube", parameters={}, static=make_static(), dim=3,
                      fields={"x", "crack"}, complevel=0) as w:
        f = make_frame(0)
        f["crack"] = np.arange(N) % 2 == 0
        f["plastic_strain"] = np.zeros(N)
        f["temperature"] = np.full(N, 293.0)
        w.append(f)
    with open_result(path) as ds:
        assert set(ds.data_vars) == {"X", "volume", "mass", "body", "x", "crack"}
        assert ds["crack"].dtype == np.int8
        np.testing.assert_array_equal(ds["crack"].values[0], (np.arange(N) % 2 == 0))


def test_bad_frames_rejected(tmp_path):
    path = tmp_path / "r.nc"
    with ResultWriter(path, preset="c", parameters={}, static=make_static(), dim=3) as w:
        with pytest.raises(ValueError, match="time"):
            w.append({"x": np.zeros((N, 3))})
        with pytest.raises(ValueError, match="unknown frame fields"):
            w.append({"time": 0.0, "xx": 1.0})
        with pytest.raises(ValueError, match="'sigma'"):
            w.append({"time": 0.0, "sigma": np.zeros((N, 2, 2))})
        assert w.frames == 0
        w.append({"time": 0.0, "x": np.zeros((N, 3))})
    with pytest.raises(ValueError, match="static 'volume'"):
        ResultWriter(tmp_path / "s.nc", preset="c", parameters={}, dim=3,
                     static={**make_static(), "volume": np.ones(N + 1)})
    assert not (tmp_path / "s.nc").exists()
    with pytest.raises(ValueError, match="unknown result fields"):
        ResultWriter(tmp_path / "s.nc", preset="c", parameters={}, dim=3,
                     static=make_static(), fields={"velocity"})
    assert not (tmp_path / "s.nc").exists()


def test_overwrite_refused_leaves_file_identical(tmp_path):
    path = tmp_path / "r.nc"
    write(path, 3, frames=1)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    mtime = path.stat().st_mtime_ns
    with pytest.raises(FileExistsError, match="--overwrite"):
        ResultWriter(path, preset="other", parameters={}, static=make_static(), dim=2)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before
    assert path.stat().st_mtime_ns == mtime
    write(path, 2, frames=2, overwrite=True)
    with open_result(path) as ds:
        assert ds.sizes["time"] == 2 and ds.sizes["component"] == 2


def test_fail_status(tmp_path):
    path = tmp_path / "r.nc"
    w = ResultWriter(path, preset="c", parameters={}, static=make_static(), dim=3)
    w.append(make_frame(0))
    w.append(make_frame(1))
    w.fail("non-finite stress at step 12\n(t = 1e-4 s)")
    assert w.closed
    w.close()  # no-op once closed
    with open_result(path) as ds:
        assert ds.attrs["status"] == "failed: non-finite stress at step 12 (t = 1e-4 s)"
        assert ds.sizes["time"] == 2
        assert check_schema(ds) == []
    with pytest.raises(RuntimeError):
        w.append(make_frame(2))


def test_exception_in_with_block_fails(tmp_path):
    path = tmp_path / "r.nc"
    with pytest.raises(FloatingPointError):
        with ResultWriter(path, preset="c", parameters={}, static=make_static(), dim=3) as w:
            w.append(make_frame(0))
            raise FloatingPointError("velocity blew up")
    with open_result(path) as ds:
        assert ds.attrs["status"] == "failed: velocity blew up"
        assert ds.sizes["time"] == 1


def test_running_status_when_never_closed(tmp_path):
    path = tmp_path / "r.nc"
    w = ResultWriter(path, preset="c", parameters={}, static=make_static(), dim=3)
    w.append(make_frame(0))
    del w
    with open_result(path) as ds:
        assert ds.attrs["status"] == "running"
        assert ds.sizes["time"] == 1


CRASH = """
import os, sys
import numpy as np
sys.path.insert(0, {root!r})
sys.path.insert(0, {tests!r})
from test_export import make_frame, make_static
from solver.export.netcdf import ResultWriter
w = ResultWriter({path!r}, preset="c", parameters={{"a": 1}}, static=make_static(), dim=3)
for k in range(3):
    w.append(make_frame(k))
os._exit(7)  # die without closing anything
"""


def test_crash_leaves_readable_file(tmp_path):
    path = tmp_path / "crash.nc"
    code = CRASH.format(root=str(ROOT), tests=str(ROOT / "tests"), path=str(path))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 7, r.stderr
    with open_result(path) as ds:
        assert ds.attrs["status"] == "running"
        assert ds.sizes["time"] == 3
        np.testing.assert_array_equal(ds["x"].values[2], make_frame(2)["x"])
        assert check_schema(ds) == []


def test_check_schema_reports_problems(tmp_path):
    path = tmp_path / "r.nc"
    write(path, 3, frames=1)
    with open_result(path) as ds:
        bad = ds.drop_vars("mass")
        bad.attrs = {k: v for k, v in ds.attrs.items() if k != "preset"}
        bad.attrs["status"] = "done"
        bad["x"].attrs["units"] = "cm"
        problems = check_schema(bad)
    text = "\n".join(problems)
    assert "missing variable 'mass'" in text
    assert "missing global attribute 'preset'" in text
    assert "status 'done'" in text
    assert "'x' has units 'cm'" in text


# --------------------------------------------------------------------------- VTK
def read_pvd(path):
    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


@pytest.mark.parametrize("dim", [2, 3])
def test_vtk_series(tmp_path, dim):
    import pyvista as pv
    out = tmp_path / "vtk"
    with VTKWriter(out, static={"body": np.arange(N) % 2}) as w:
        for k in range(3):
            f = make_frame(k)
            f["x"] = f["x"][:, :dim]
            f["v"] = f["v"][:, :dim]
            f["crack"] = np.zeros(N, dtype=bool)
            w.append_frame(f)
            # the .pvd is valid after every frame
            assert len(read_pvd(out / "frame.pvd")) == k + 1
    entries = read_pvd(out / "frame.pvd")
    assert entries == [(0.0, "frame_00000.vtp"), (0.1, "frame_00001.vtp"),
                       (0.2, "frame_00002.vtp")]
    mesh = pv.read(out / "frame_00002.vtp")
    assert mesh.n_points == N and mesh.n_verts == N
    f = make_frame(2)
    expect_x = f["x"].copy()
    if dim == 2:
        expect_x[:, 2] = 0.0
    np.testing.assert_allclose(mesh.points, expect_x)
    np.testing.assert_allclose(mesh.point_data["pressure"], f["pressure"])
    assert mesh.point_data["sigma"].shape == (N, 9)
    np.testing.assert_allclose(mesh.point_data["sigma"], f["sigma"].reshape(N, 9))
    assert mesh.point_data["v"].shape == (N, 3)
    np.testing.assert_array_equal(mesh.point_data["body"], np.arange(N) % 2)
    assert float(mesh.field_data["kinetic_energy"][0]) == 3.0
    reader = pv.get_reader(out / "frame.pvd")
    assert list(reader.time_values) == [0.0, 0.1, 0.2]


def test_vtk_append_plain(tmp_path):
    import pyvista as pv
    w = VTKWriter(tmp_path, prefix="run")
    w.append(0.5, np.zeros((4, 2)), {"T": np.arange(4.0)})
    w.close()
    assert read_pvd(tmp_path / "run.pvd") == [(0.5, "run_00000.vtp")]
    mesh = pv.read(tmp_path / "run_00000.vtp")
    np.testing.assert_array_equal(mesh.point_data["T"], np.arange(4.0))
    with pytest.raises(ValueError, match="4 rows"):
        VTKWriter(tmp_path, prefix="other").append(0.0, np.zeros((4, 3)),
                                                   {"T": np.zeros(5)})


def test_vtk_overwrite_refused(tmp_path):
    w = VTKWriter(tmp_path)
    for k in range(3):
        w.append(float(k), np.zeros((3, 3)))
    w.close()
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    with pytest.raises(FileExistsError, match="--overwrite"):
        VTKWriter(tmp_path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    VTKWriter(tmp_path, prefix="other").close()  # another prefix is fine
    w = VTKWriter(tmp_path, overwrite=True)
    w.append(0.0, np.zeros((3, 3)))
    w.close()
    assert read_pvd(tmp_path / "frame.pvd") == [(0.0, "frame_00000.vtp")]
    assert not (tmp_path / "frame_00001.vtp").exists()  # stale frames removed


def test_vtk_refuses_stray_frames(tmp_path):
    (tmp_path / "frame_00000.vtp").write_text("x")
    with pytest.raises(FileExistsError):
        VTKWriter(tmp_path)
    assert os.listdir(tmp_path) == ["frame_00000.vtp"]


@pytest.mark.parametrize("dim", [2, 3])
def test_compressed_tensors_chunked_per_component_read_back_bit_for_bit(tmp_path, dim):
    """Compressed, a tensor is stored one frame and one component per chunk (cheaper to
    compress); uncompressed one frame per chunk. Either way every value reads back as
    written, the same as the uncompressed file, NaN fill of a missing frame included."""
    import netCDF4

    frames = [make_frame(k) for k in range(3)]
    frames[1].pop("sigma")  # a frame without the field reads as the NaN fill
    paths = {}
    for cl in (0, 1):
        paths[cl] = tmp_path / f"c{cl}.nc"
        with ResultWriter(paths[cl], preset="cube", parameters=PARAMS, static=make_static(),
                          dim=dim, complevel=cl) as w:
            for fr in frames:
                w.append(fr)
    with netCDF4.Dataset(paths[1]) as c1, netCDF4.Dataset(paths[0]) as c0:
        for name in ("sigma", "F"):
            assert c1[name].chunking() == [1, N, 1, 1]
            assert c1[name].filters()["zlib"] and c1[name].filters()["shuffle"]
            assert c0[name].chunking() == [1, N, 3, 3]
            assert not c0[name].filters()["zlib"]
        assert c1["x"].chunking() == [1, N, dim]
        for name in c0.variables:
            a, b = c0[name][:], c1[name][:]
            assert np.ma.getdata(a).tobytes() == np.ma.getdata(b).tobytes(), name
        assert np.isnan(np.ma.getdata(c1["sigma"][1])).all()
        got = np.ma.getdata(c1["sigma"][2])
        assert got.tobytes() == frames[2]["sigma"].astype(np.float64).tobytes()
