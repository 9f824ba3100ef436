"""Faults (issue 15, "Nothing lost, nobody in"): a refused run touches nothing, a signal
ends a run with its frames kept and a ``failed: ...`` status, a non-finite value is never
called ``complete``, a paused workbench export is ``partial``.

Fast: in-process `run_cli` where the refusal comes before any run, a subprocess only for
the signals (a second or two of start-up each)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from solver.cli import run_cli

ROOT = str(Path(__file__).resolve().parent.parent)
ENV = {**os.environ, "PYTHONPATH": ROOT, "NUMBA_NUM_THREADS": "1"}
COLUMN = ["twisting_column", "--set", "resolution=4"]

# A tiny cube whose probe turns infinite after t = 4 ms (frames every 2.5 ms): two frames
# are written, the third is refused.
INF_PROBE_PRESET = '''"""A test preset: a cube whose probe returns inf after t = 4 ms."""
import math

from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, Velocity

PARAMETERS = standard_parameters(resolution=4, resolution_help="particles across 1 m",
                                 resolution_lo=4, t_end=0.01, frames=5) + material_parameters(
    model="neo_hookean", density=1000.0, youngs_modulus=1e6, poisson_ratio=0.3)


def build(P):
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([0, 0, 0], [1, 1, 1], dx, 3)
    return Scene(X, vol, dx, 3, material_from(P), [
        Velocity(region=lambda X: X[:, 2] < dx, name="base")], **scene_options(P))


def blows_up(sim):
    return math.inf if sim.t > 0.004 else 1.0


PROBES = {"blows_up": blows_up}
'''


def tree(d):
    """Every path under ``d`` with its kind, size, mtime and content (files)."""
    out = {}
    for p in sorted(Path(d).rglob("*")):
        st = p.stat()
        out[str(p.relative_to(d))] = ("dir",) if p.is_dir() else (
            "file", st.st_size, st.st_mtime_ns, p.read_bytes())
    return out


# ----------------------------------------------------------------------------- A
OUT_REFUSED = {
    "missing_directory": ("missing/out.nc", "does not exist"),
    "under_a_file": ("a_file/out.nc", "not a directory"),
    "unwritable_directory": ("locked/out.nc", "cannot be written"),
}


@pytest.mark.parametrize("case", sorted(OUT_REFUSED))
def test_refused_out_leaves_the_vtk_directory_untouched(case, tmp_path, capsys, monkeypatch):
    """``--vtk DIR --overwrite`` with an ``--out`` that cannot be written: exit 2, DIR keeps
    its series, nothing is created anywhere (neither the --out directory nor a new --vtk)."""
    if os.geteuid() == 0:  # root may write into a mode-555 directory: deny it by hand
        import solver.session

        real = os.access
        locked = str(tmp_path / "locked")
        monkeypatch.setattr(solver.session.os, "access",
                            lambda p, mode: False if os.fspath(p) == locked else real(p, mode))
    out, words = OUT_REFUSED[case]
    (tmp_path / "a_file").write_text("not a directory\n")
    (tmp_path / "locked").mkdir()
    vtk = tmp_path / "vtk"
    vtk.mkdir()
    (vtk / "twisting_column.pvd").write_text("<old series/>")
    (vtk / "twisting_column_00000.vtp").write_text("<old frame/>")
    (vtk / "notes.txt").write_text("mine\n")
    os.chmod(tmp_path / "locked", 0o555)
    try:
        before = tree(tmp_path)
        capsys.readouterr()
        for v in (vtk, tmp_path / "new_vtk"):
            assert run_cli(["run", *COLUMN, "--quiet", "--vtk", str(v), "--overwrite",
                            "--out", str(tmp_path / out)]) == 2
            err = capsys.readouterr().err
            assert "parameter '--out'" in err and words in err, err
            assert tree(tmp_path) == before  # DIR untouched, new_vtk not created
    finally:
        os.chmod(tmp_path / "locked", 0o755)


def test_vtk_under_a_file_is_refused_before_out_is_created(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    capsys.readouterr()
    assert run_cli(["run", *COLUMN, "--quiet", "--vtk", str(tmp_path / "f" / "vtk"),
                    "--out", str(tmp_path / "out.nc")]) == 2
    assert "parameter '--vtk'" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


# ----------------------------------------------------------------------------- B
@pytest.mark.parametrize("sig, status, code", [
    (signal.SIGTERM, "failed: terminated", 143),
    (signal.SIGINT, "failed: interrupted by the user", 130),
])
def test_signal_mid_run_keeps_the_frames(sig, status, code, tmp_path):
    """A long ``solidsph run`` signalled once frames are on disk: the shell's exit status,
    a readable file with the frames so far and a ``failed: ...`` status."""
    import xarray as xr

    out = tmp_path / "long.nc"
    p = subprocess.Popen(
        [sys.executable, "-m", "solver", "run", *COLUMN, "--set", "t_end=1000",
         "--set", "frames=100000", "--quiet", "--out", str(out)], cwd=tmp_path, env=ENV,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # not ignored
    try:
        deadline = time.monotonic() + 240  # a cold numba cache compiles first
        while not out.exists() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert out.exists(), p.communicate(timeout=10)
        size0 = out.stat().st_size  # frames are synced to disk one by one: the file grows
        while out.stat().st_size < size0 + 400_000 and p.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.poll() is None, p.communicate(timeout=10)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == code, err
    assert "frames so far kept" in err and "Traceback" not in err, err
    with xr.open_dataset(out) as ds:  # after the process ended: the HDF5 lock is gone
        assert ds.attrs["status"] == status
        n = ds.sizes["time"]
        assert n > 0
        assert ds.step.shape == (n,) and ds.x.shape[0] == n  # every frame whole
        assert np.isfinite(ds.x.values).all()


# ----------------------------------------------------------------------------- C
@pytest.mark.parametrize("command", ["check", "run"])
def test_overflowing_material_refused_at_build(command, tmp_path, capsys):
    """A modulus whose wave speed overflows (dt 0): exit 2 naming the parameter, no traceback,
    nothing written."""
    extra = ["--quiet", "--out", str(tmp_path / "o.nc")] if command == "run" else []
    capsys.readouterr()
    assert run_cli([command, *COLUMN, "--set", "material.youngs_modulus=1e308", *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: parameter 'material.youngs_modulus': value 1e+308"), err
    assert "wave speed" in err and "allowed:" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_non_finite_energies_fail_the_run(tmp_path, capsys):
    """density = youngs_modulus = 1e306: a finite wave speed but infinite energies, which
    once made a ``complete`` file; now exit 3 naming the field."""
    import xarray as xr

    out = tmp_path / "o.nc"
    capsys.readouterr()
    assert run_cli(["run", *COLUMN, "--set", "t_end=0.01", "--set", "material.density=1e306",
                    "--set", "material.youngs_modulus=1e306", "--quiet", "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "numerical failure: non-finite" in err and "energy" in err, err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"].startswith("failed: non-finite")


def test_non_finite_probe_fails_the_run_with_the_frames_kept(tmp_path, capsys):
    import xarray as xr

    preset = tmp_path / "inf_probe.py"
    preset.write_text(INF_PROBE_PRESET)
    out = tmp_path / "o.nc"
    vtk = tmp_path / "vtk"
    capsys.readouterr()
    assert run_cli(["run", str(preset), "--quiet", "--out", str(out), "--vtk", str(vtk)]) == 3
    err = capsys.readouterr().err
    assert "numerical failure: non-finite probe 'blows_up' (inf)" in err, err
    assert "t = 0.005 s" in err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"].startswith("failed: non-finite probe 'blows_up'")
        assert ds.sizes["time"] == 2  # t = 0 and 2.5 ms, nothing of the refused frame
        assert np.isfinite(ds.probe_blows_up.values).all()
    assert len(list(vtk.glob("inf_probe_*.vtp"))) == 2


# ----------------------------------------------------------------------------- D
def test_workbench_export_status_follows_the_run(tmp_path):
    """Paused: ``partial``; after a failure: ``failed: ...`` (finished: ``complete``, in
    tests/test_app_controller.py::test_run_to_end_matches_the_cli)."""
    import xarray as xr

    from app.controller import RunController

    preset = tmp_path / "inf_probe.py"
    preset.write_text(INF_PROBE_PRESET)
    c = RunController(str(preset), export_dir=tmp_path / "exports").ready(120)
    try:
        c.step(1).result(60)
        s = c.status()
        assert s["state"] == "paused" and 0 < s["t"] < 0.004
        with xr.open_dataset(c.export(vtk=False)["netcdf"]) as ds:
            assert ds.attrs["status"] == "partial"
        c.run().result(10)
        s = c.wait_for(lambda s: s["state"] in ("failed", "finished"), 60)
        assert s["state"] == "failed" and "non-finite probe 'blows_up'" in s["message"]
        with xr.open_dataset(c.export(vtk=False)["netcdf"]) as ds:
            assert ds.attrs["status"].startswith("failed: numerical failure: non-finite probe")
            assert np.isfinite(ds.probe_blows_up.values).all()
    finally:
        c.close()


def test_check_frame_allows_a_nan_probe_but_no_inf_or_nan_field():
    """A probe may be NaN ("not defined yet", e.g. a crack measure before any crack), never
    inf; a field or energy may be neither."""
    from types import SimpleNamespace

    from solver.session import check_frame
    from solver.simulation import NumericalFailure

    sim = SimpleNamespace(n=2, X=np.zeros((2, 3)), t=0.5, step_count=7)
    ok = {"time": 0.5, "kinetic_energy": 1.0, "probe_crack_angle": np.nan,
          "von_mises": np.ones(2), "crack": np.zeros(2, np.int8)}
    check_frame(ok, sim)
    for key, value, words in [("probe_crack_angle", np.inf, "probe 'crack_angle' (inf)"),
                              ("kinetic_energy", np.nan, "kinetic_energy (nan)"),
                              ("von_mises", np.array([1.0, np.inf]), "at particle 1")]:
        with pytest.raises(NumericalFailure) as e:
            check_frame({**ok, key: value}, sim)
        assert words in str(e.value) and "t = 0.5 s, step 7" in str(e.value)
        assert e.value.field == key
