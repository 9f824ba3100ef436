"""Faults (issue 15, "Nothing lost, nobody in"): a refused run touches nothing, a signal
ends a run with its frames kept and a ``failed: ...`` status, a non-finite value is never
called ``complete``, a paused workbench export is ``partial``.

Fast: in-process `run_cli` where the refusal comes before any run, a subprocess only for
the signals (a second or two of start-up each)."""

from __future__ import annotations

import os
import re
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


REFUSED_AT_BUILD = {
    # density = youngs_modulus = 1e306: a finite wave speed but an infinite kinetic energy,
    # which once made a 'complete' file with inf energies
    "energy_overflow": (["material.density=1e306", "material.youngs_modulus=1e306"],
                        "parameter 'material.density': value 1e+306 gives an energy scale"),
    # a wave speed of 1e150 m/s: a run that would never end
    "too_many_steps": (["material.density=1e-300"],
                       "parameter 'material.density': value 1e-300 gives "),  # ~4e154 steps
    # once 'complete' with 1 of 3 frames, no step taken
    "t_end_below_time_resolution": (["t_end=1e-40", "frames=3"], "parameter 't_end': value "
                                    "1e-40 puts its 3 frames closer than the integrator"),
}


@pytest.mark.parametrize("case", sorted(REFUSED_AT_BUILD))
def test_implausible_values_refused_before_anything_is_written(case, tmp_path, capsys):
    sets, words = REFUSED_AT_BUILD[case]
    capsys.readouterr()
    assert run_cli(["run", *COLUMN, *(a for v in sets for a in ("--set", v)), "--quiet",
                    "--out", str(tmp_path / "o.nc")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {words}") and "allowed:" in err, err
    assert list(tmp_path.iterdir()) == []


def test_t_end_below_one_step_is_reported(tmp_path, capsys):
    """t_end shorter than one CFL step: one shortened step, every frame, and a note."""
    import xarray as xr

    out = tmp_path / "o.nc"
    capsys.readouterr()
    assert run_cli(["run", *COLUMN, "--set", "t_end=1e-6", "--set", "frames=3",
                    "--out", str(out)]) == 0
    err = capsys.readouterr().err
    # (dt itself is the CFL step, which the free-face closure's dt_scale sets: not asked)
    assert re.search(r"note: t_end = 1e-06 s is shorter than one time step \(dt = [0-9.e-]+ s\)",
                     err), err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "complete"
        np.testing.assert_allclose(ds.time.values, [0.0, 5e-7, 1e-6], rtol=1e-12)


def test_memory_refused_before_the_build(tmp_path, capsys):
    """resolution 512 of a 3-D preset (134 M particles) once died in a MemoryError
    traceback after minutes; now refused in a fraction of a second, nothing written."""
    t0 = time.perf_counter()
    capsys.readouterr()
    assert run_cli(["run", "spinning_cube", "--set", "resolution=512", "--quiet",
                    "--out", str(tmp_path / "o.nc")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: parameter 'resolution': value 512 needs about 1.3 TB of "
                          "memory (1.342e+08 particles x 9.7 kB, neighbours included)"), err
    assert "is free (" in err and "resolution at most about" in err
    assert time.perf_counter() - t0 < 10
    assert list(tmp_path.iterdir()) == []


def test_memory_refused_for_the_workbench_too(monkeypatch):
    """The guard sits in `session.build_simulation`, the workbench's build path as well:
    with 1 MB "free", the column at resolution 4 (384 particles, 3.7 MB) is refused."""
    import solver.session as S

    monkeypatch.setattr(S, "memory_available", lambda: (1e6, "test"))
    preset, P, o = S.resolve("twisting_column", ["resolution=4"])
    assert round(S.memory_estimate(384, 3) / 1e4) == 372  # 9.7 kB per particle
    with pytest.raises(S.InputError, match=r"parameter 'resolution': value 4 needs about "
                       r"3.72 MB of memory \(384 particles x 9.7 kB, neighbours included\); 1 MB "
                       r"is free \(test\); allowed: .* \(even the smallest resolution, 4,"):
        S.build_simulation(preset, P, o)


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


# ----------------------------------------------------------------------------- E
def _long_run(out, tmp_path, preexec=None, extra=()):
    """``solidsph run`` of the column for ever (frames every step or so) into ``out``."""
    def pre():
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # not ignored
        if preexec is not None:
            preexec()
    return subprocess.Popen(
        [sys.executable, "-m", "solver", "run", *COLUMN, "--set", "t_end=1000",
         "--set", "frames=100000", "--quiet", "--out", str(out), *extra], cwd=tmp_path,
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=pre)


def test_file_size_limit_keeps_every_frame_before_the_fault(tmp_path):
    """``ulimit -f`` (about 1 MB): exit 4, a message naming the file and the cause, and a
    file that opens with every frame completed before the fault, ``failed: cannot write``.
    (Before: ``RuntimeError: NetCDF: HDF error``, exit 1, a file that did not open.)"""
    import resource

    import xarray as xr

    out = tmp_path / "capped.nc"
    limit = 1_000_000
    p = _long_run(out, tmp_path, lambda: resource.setrlimit(
        resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1])))
    try:
        _, err = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 4, err
    assert "Traceback" not in err, err
    assert f"output error: cannot write '{out}': file size limit exceeded" in err, err
    assert "frames completed before it are kept" in err
    assert out.stat().st_size <= limit
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"].startswith(f"failed: cannot write '{out}': file size limit")
        n = ds.sizes["time"]
        assert n >= 5
        assert np.isfinite(ds.x.values).all() and np.isfinite(ds.time.values).all()
        assert (np.diff(ds.step.values) > 0).all()  # every frame whole and in order


def test_disk_full_before_a_frame_writes_none_of_it(tmp_path, monkeypatch):
    """The file system fills up after two frames (statvfs reports 100 kB free): the third
    frame raises `OutputError` with nothing of it written, and the file closes as failed."""
    import xarray as xr

    import solver.export.netcdf as N
    from solver.errors import OutputError

    n = 50
    w = N.ResultWriter(tmp_path / "full.nc", preset="p", parameters={}, dim=3,
                       static={"X": np.zeros((n, 3)), "volume": np.ones(n), "mass": np.ones(n)})
    frame = {"x": np.ones((n, 3)), "v": np.zeros((n, 3)), "kinetic_energy": 1.0}
    w.append({"time": 0.0, **frame})
    w.append({"time": 1.0, **frame})

    class Full:
        f_frsize, f_bavail = 4096, 25

    monkeypatch.setattr(N.os, "statvfs", lambda p: Full())
    with pytest.raises(OutputError, match="no space left on device") as e:
        w.append({"time": 2.0, **frame})
    assert e.value.path == str(tmp_path / "full.nc")
    w.fail(str(e.value))
    with xr.open_dataset(tmp_path / "full.nc") as ds:
        assert ds.sizes["time"] == 2 and ds.attrs["status"].startswith("failed: cannot write")
        assert np.isfinite(ds.x.values).all()


def test_result_set_opens_while_written_and_after_sigkill(tmp_path):
    """A reader in another process (default HDF5 locking) opens the file while the run
    writes it (status ``running``, the frames synced so far); after SIGKILL it still opens."""
    import xarray as xr

    out = tmp_path / "live.nc"
    p = _long_run(out, tmp_path)
    reader = ("import sys, xarray as xr\n"
              "with xr.open_dataset(sys.argv[1]) as ds:\n"
              "    print(ds.attrs['status'], ds.sizes['time'], ds.x.shape[0])\n")
    env = {k: v for k, v in ENV.items() if k != "HDF5_USE_FILE_LOCKING"}
    try:
        deadline = time.monotonic() + 240
        while not (out.exists() and out.stat().st_size > 200_000) and p.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.poll() is None, p.communicate(timeout=10)
        for _ in range(5):  # a read racing a frame being written may fail: retry
            r = subprocess.run([sys.executable, "-c", reader, str(out)], env=env,
                               capture_output=True, text=True, timeout=60)
            if r.returncode == 0:
                break
        assert r.returncode == 0, r.stderr
        status, frames, x_frames = r.stdout.split()
        assert status == "running" and int(frames) >= 1 and int(x_frames) >= int(frames) - 1
        p.kill()
        p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == -signal.SIGKILL
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "running"  # killed: nobody could set it
        assert ds.sizes["time"] >= int(frames)
        assert np.isfinite(ds.x.values).all()


# ----------------------------------------------------------------------------- F
def _free_port_pair(host="127.0.0.1"):
    import socket

    for _ in range(50):
        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
        with socket.socket() as s2:  # the 3-D view goes on the next port
            try:
                s2.bind((host, port + 1))
                return port
            except OSError:
                continue
    raise RuntimeError("no free pair of ports")


def _get(port, path="/", headers=None, method="GET"):
    import http.client

    c = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        c.request(method, path, headers=headers or {})
        r = c.getresponse()
        return r.status, r.getheader("Set-Cookie") or "", r.read()
    finally:
        c.close()


@pytest.fixture(scope="module")
def open_workbench(tmp_path_factory):
    """A workbench bound to every interface (0.0.0.0): a token is generated."""
    from app.server import start

    d = tmp_path_factory.mktemp("wb")
    port = _free_port_pair("0.0.0.0")
    wb = start("twisting_column", "0.0.0.0", port, export_dir=d / "exports",
               overrides={"resolution": 4, "twist_rate": 20.0, "t_end": 5000.0})
    (d / "exports" / "secret.nc").write_bytes(b"exported data")
    yield wb
    wb.stop()


WS_UPGRADE = {"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
              "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="}


def test_non_loopback_bind_requires_the_token(open_workbench):
    """0.0.0.0: page, websocket, /exports/ (page port) and the 3-D view's page and websocket
    are refused without the token, served with it (cookie set from ?token=, or a header)."""
    wb = open_workbench
    tok = wb.access.token
    assert tok and f"?token={tok}" in wb.url
    page, view = wb.port, wb.viewer.port
    cookie = {"Cookie": f"solidsph_token={tok}"}
    for port, path in [(page, "/"), (page, "/exports/secret.nc"), (page, "/ws"),
                       (view, "/"), (view, "/?token=wrong")]:
        status, _, body = _get(port, path)
        assert status == 403 and b"needs its token" in body, (port, path, status, body[:80])
    status, _, body = _get(page, "/ws", WS_UPGRADE)
    assert status == 403 and b"needs its token" in body
    status, _, body = _get(view, "/", WS_UPGRADE)
    assert status == 403 and b"needs its token" in body
    status, set_cookie, _ = _get(page, f"/?token={tok}")  # kept as a cookie, dropped from the URL
    assert status == 302 and f"solidsph_token={tok}" in set_cookie and "HttpOnly" in set_cookie
    assert _get(page, "/", cookie)[0] == 200
    assert _get(page, "/exports/secret.nc", cookie)[2] == b"exported data"
    assert _get(page, "/exports/secret.nc", {"Authorization": f"Bearer {tok}"})[0] == 200
    assert _get(view, "/", cookie)[0] == 200


def test_host_and_origin_checked_on_both_ports(open_workbench):
    """A DNS-rebinding page (its own name in Host) and another site's Origin are refused on
    both ports, even with the token; an IP literal and this machine's names are served."""
    wb = open_workbench
    cookie = f"solidsph_token={wb.access.token}"
    for port in (wb.port, wb.viewer.port):
        for headers, words in [({"Host": f"rebind.example:{port}"}, b"Host 'rebind.example"),
                               ({"Origin": "http://evil.example"}, b"Origin 'http://evil"),
                               ({"Origin": "null"}, b"Origin 'null'"),
                               ({"Host": "localhost:1"}, b"Host 'localhost:1'")]:
            status, _, body = _get(port, "/exports/secret.nc" if port == wb.port else "/",
                                   {"Cookie": cookie, **headers})
            assert status == 403 and words in body, (port, headers, status, body[:80])
        path = "/exports/secret.nc" if port == wb.port else "/"  # no page render: fast
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"10.1.2.3:{port}"):
            assert _get(port, path, {"Cookie": cookie, "Host": host})[0] == 200, host
        ok_origin = f"http://localhost:{wb.port}"
        assert _get(port, path, {"Cookie": cookie, "Origin": ok_origin})[0] == 200


@pytest.mark.parametrize("host, port, words", [
    ("127.0.0.1", 70000, "parameter '--port': value 70000 is out of range; allowed: 1 to 65534"),
    ("no-such-host.invalid", 8080, "parameter '--host': value 'no-such-host.invalid' is not "
                                   "a known host name or address"),
    ("192.0.2.1", 8080, "parameter '--host': value '192.0.2.1' cannot be bound"),
])
def test_serve_host_and_port_validated(host, port, words, capsys):
    """Clear errors, exit 2, no traceback (a bad host was once reported as 'port in use')."""
    capsys.readouterr()
    assert run_cli(["serve", "twisting_column", "--host", host, "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {words}") and "Traceback" not in err, err


def test_serve_refuses_a_bad_token(capsys):
    capsys.readouterr()
    assert run_cli(["serve", "twisting_column", "--token", "a b"]) == 2
    assert "parameter '--token': value 'a b' is not a token" in capsys.readouterr().err


def test_serve_prints_the_url_last_and_alone(tmp_path):
    """`solidsph serve --host 0.0.0.0` as a user starts it: the token note comes first, the
    URL (with its token) is the last line and alone on it (what one copies), no bokeh
    wildcard warning (app.access checks Host and Origin itself); Ctrl-C ends it, exit 0."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = subprocess.Popen([sys.executable, "-m", "solver", "serve", "twisting_column", "--host",
                          "0.0.0.0", "--port", str(port)], cwd=tmp_path, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    import threading

    watchdog = threading.Timer(120, p.kill)  # readline blocks: a server that never prints
    watchdog.start()
    try:
        lines = []
        while not (lines and lines[-1].startswith("http")):
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        watchdog.cancel()
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert lines and lines[-1].startswith(f"http://127.0.0.1:{port}/?token="), lines
    assert " " not in lines[-1] and out.strip() == "", (lines, out)
    assert "token required" in lines[-2] and "URL below" in lines[-2], lines
    assert p.returncode == 0 and "Traceback" not in err and "Host wildcard" not in err, err


# ----------------------------------------------------------------------------- G
def test_energy_certificate_passes_a_stable_run_and_records_the_margin(tmp_path, capsys):
    """The column at its minimum resolution (stable: tests/test_column_stability.py):
    ``complete``, ``energy_check = passed`` and a positive margin in the result set."""
    import xarray as xr

    out = tmp_path / "o.nc"
    capsys.readouterr()
    assert run_cli(["run", *COLUMN, "--set", "t_end=0.05", "--out", str(out)]) == 0
    err = capsys.readouterr()
    assert "energy check passed, margin" in err.out and "warning" not in err.err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "complete" and ds.attrs["energy_check"] == "passed"
        tol = ds.attrs["energy_tolerance"]
        # (c_p dt / h)^4 / 4 at cfl 0.3 (2.0e-3), times dt_scale^4 of the free-face closure
        # (the column's 0.61: 2.4e-4)
        assert 1e-4 < tol < 2.1e-3
        assert 0 < ds.attrs["energy_margin"]


def test_energy_certificate_fails_an_undamped_run(tmp_path, capsys):
    """Without the upwind stabilisation RK2 feeds the column's fast modes: the balance rises
    above its start by 0.031 % of its scale by t = 0.01 s (allowed: 0.024 % at the closed
column's time step; before the free-face closure 0.28 % by 0.013 s against 0.20 %).
    The run ends ``complete: energy check failed at t = ...``, exit 0, the CLI says so even
    with --quiet."""
    import xarray as xr

    out = tmp_path / "o.nc"
    capsys.readouterr()
    assert run_cli(["run", *COLUMN, "--set", "stabilisation.kind=none", "--set", "t_end=0.1",
                    "--quiet", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: complete: energy check failed at t = " in err, err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"].startswith("complete: energy check failed at t = ")
        assert ds.attrs["energy_check"] == "failed" and ds.attrs["energy_margin"] < 0


def test_energy_certificate_rule():
    """Unit check of the rule on synthetic frames: within the one-step allowance passes, a
    larger rise is recorded (first time, smallest margin), a rise above the scale fails."""
    from types import SimpleNamespace

    from solver.session import EnergyCertificate
    from solver.simulation import NumericalFailure

    sim = SimpleNamespace(cp=1.0, ref=SimpleNamespace(h=1.0), t=0.0, step_count=0,
                          stable_dt=lambda: 0.3)
    c = EnergyCertificate(sim)
    tol = 0.25 * 0.3**4 + 1e-9
    for t, B, W in [(0.0, 1.0, 0.0), (1.0, 1.0 + 0.5 * tol, 0.0), (2.0, 2.0, 1.0)]:
        sim.t = t
        c.check({"ballistic_energy": B, "external_work": W, "dt": 0.3}, sim)
    assert c.status() == "complete" and c.margin == pytest.approx(0.5 * tol, rel=2e-3)
    sim.t = 3.0
    c.check({"ballistic_energy": 1.0 + 10 * tol * 2.0, "dt": 0.3}, sim)  # scale 2: rise 10 tol
    assert c.status().startswith("complete: energy check failed at t = 3 s")
    assert c.attributes()["energy_margin"] == pytest.approx(-9 * tol)
    sim.t = 4.0
    with pytest.raises(NumericalFailure, match="energy balance .* rose by 1.5 of its scale"):
        c.check({"ballistic_energy": 4.0, "dt": 0.3}, sim)


# ----------------------------------------------------------------------------- H
@pytest.mark.parametrize("value", ["１０", "1_0", "٨"])
def test_integers_are_plain_ascii(value, capsys):
    """Python's int() takes fullwidth or Arabic-Indic digits and '_' separators; a typed
    resolution may not."""
    capsys.readouterr()
    assert run_cli(["check", "twisting_column", "--set", f"resolution={value}"]) == 2
    assert (f"parameter 'resolution': value {value!r} is not an integer"
            in capsys.readouterr().err)


def test_numbers_are_plain_ascii(capsys):
    capsys.readouterr()
    assert run_cli(["check", *COLUMN, "--set", "material.density=1_000"]) == 2
    assert "value '1_000' is not a number" in capsys.readouterr().err


BROKEN_PRESET = '''"""A test preset whose build has a bug (a TypeError)."""
from solver.presets import material_parameters, standard_parameters

PARAMETERS = standard_parameters(resolution=4, resolution_help="across", t_end=0.01) + \\
    material_parameters(model="neo_hookean", density=1000.0, youngs_modulus=1e6,
                        poisson_ratio=0.3)


def build(P):
    return None + P["resolution"]
'''


def test_preset_build_raising_anything_is_exit_2(tmp_path, capsys):
    preset = tmp_path / "broken.py"
    preset.write_text(BROKEN_PRESET)
    capsys.readouterr()
    assert run_cli(["run", str(preset), "--quiet", "--out", str(tmp_path / "o.nc")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: parameter 'PRESET': value 'broken' failed to build its scene "
                          "with the defaults (TypeError: unsupported operand"), err
    assert "broken.py:10" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.py"]


def test_default_output_names_have_sub_second_resolution(tmp_path, monkeypatch):
    """Three runs started within a second once got one name (the second exited 2): the name
    carries microseconds, and a name taken anyway gets the process id."""
    import datetime

    import solver.session as S

    monkeypatch.chdir(tmp_path)
    frozen = datetime.datetime(2026, 1, 2, 3, 4, 5, 678901)

    class Frozen(datetime.datetime):
        @classmethod
        def now(cls, tz=None):
            return frozen

    monkeypatch.setattr(S._dt, "datetime", Frozen)
    first = S.default_out("p")
    assert first == Path("results") / "p-20260102-030405-678901.nc"
    first.parent.mkdir()
    first.write_text("")
    assert S.default_out("p") == Path("results") / f"p-20260102-030405-678901-{os.getpid()}.nc"


def test_ctrl_c_during_start_up_is_exit_130_without_traceback(tmp_path):
    """SIGINT while `solidsph check` imports, builds and compiles: "interrupted", 130."""
    p = subprocess.Popen([sys.executable, "-m", "solver", "check", "spinning_cube", "--set",
                          "resolution=60"], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # a condition, not a time: Python has installed its SIGINT handler (the bit for signal 2
    # in /proc's SigCgt mask; before that SIGINT kills the interpreter, exit -2, which a
    # loaded machine once showed after a fixed 1 s), then half a second more to pass the
    # interpreter's own start-up and reach `solver.__main__`'s guard
    deadline = time.monotonic() + 60.0
    while not _catches_sigint(p.pid) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "Traceback" not in err and "interrupted" in err, err


def _catches_sigint(pid) -> bool:
    """Whether process ``pid`` has a handler for SIGINT (Linux: /proc/PID/status SigCgt)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGINT - 1) & 1)
    except OSError:
        pass
    return False


# ----------------------------------------------------------------------------- I
#: most CPU time one callback of the page server's IO loop may take while pages load: a
#: page built on the loop took 1.0-1.2 s CPU on the loaded machine (measured with the builds
#: on the worker: 0.03-0.05 s, up to 0.15-0.18 s for a discarded session or panel's gc.collect)
LOOP_CALLBACK_CPU_S = 0.3


def _loads_report(res) -> str:
    loads = ", ".join(f"{d.get('t_ready', float('nan')):.2f}" for d in res["loads"])
    slow = "; ".join(f"{c:.3f} s CPU ({w:.3f} s wall) {what}" for _, c, w, what in res["slowest"])
    return (f"loads complete after {loads} s; IO loop's longest block {res['max_block_s']:.3f} s,"
            f" longest callback {res['max_cpu_s']:.3f} s CPU (panel's gc.collect after discarded"
            f" sessions {res['gc_cpu_s']:.3f} s); slowest: {slow}")


def test_concurrent_page_loads_are_built_off_the_io_loop(open_workbench):
    """Three tabs open at once (HTML, websocket, document, as panel's client does; the
    clients in another process): every page arrives whole, and no callback of the page
    server's IO loop takes more than `LOOP_CALLBACK_CPU_S` of CPU (the pages are built on
    worker threads; the loop's wall-clock waits, which a loaded machine stretches, are in
    the slow test below)."""
    from tests.page_load_probe import concurrent_loads

    open_workbench.controller.ready(120)
    res = concurrent_loads(open_workbench, 3)
    assert [d["status"] for d in res["loads"]] == [200] * 3, res["loads"]
    assert all("t_ready" in d and d["doc_bytes"] > 50_000 for d in res["loads"]), res["loads"]
    assert max(res["max_cpu_s"], res["gc_cpu_s"]) < LOOP_CALLBACK_CPU_S, _loads_report(res)


@pytest.mark.slow
def test_concurrent_page_loads_do_not_stall_open_tabs(tmp_path):
    """Five concurrent page loads while a probe on the page server's IO loop (a coroutine
    sleeping 10 ms again and again, standing for an open tab's updates and clicks) measures
    how long the loop is blocked: never 2 s (before: 3.6-20 s, the pages built one after
    another on the loop), and no callback takes more than `LOOP_CALLBACK_CPU_S` of CPU.

    The wall-clock bound is loose because the shared 2-core machine is: with a load of 10-17
    a 0.03 s-CPU callback waited up to 1.2 s for the GIL (held by the page worker) and a
    core; on a quiet machine the longest block is measured in docs/benchmarks.md."""
    from app.server import start
    from tests.page_load_probe import concurrent_loads, open_session

    port = _free_port_pair()
    wb = start("twisting_column", "127.0.0.1", port, export_dir=tmp_path / "exports",
               overrides={"resolution": 4, "twist_rate": 20.0, "t_end": 5000.0})
    try:
        wb.controller.ready(120)
        assert open_session(port)["status"] == 200  # warm
        res = concurrent_loads(wb, 5)
        assert [d["status"] for d in res["loads"]] == [200] * 5, res["loads"]
        assert all("t_ready" in d for d in res["loads"]), res["loads"]
        assert max(res["max_cpu_s"], res["gc_cpu_s"]) < LOOP_CALLBACK_CPU_S, _loads_report(res)
        assert res["max_block_s"] < 2.0, _loads_report(res)
    finally:
        wb.stop()


def test_workbench_export_while_running_is_partial(tmp_path):
    """An export of a run still marching towards ``t_end`` (neither paused nor finished)
    says ``partial`` (paused: test_workbench_export_status_follows_the_run)."""
    import xarray as xr

    from app.controller import RunController

    c = RunController("twisting_column", {"resolution": 4, "t_end": 5000.0},
                      export_dir=tmp_path / "exports").ready(120)
    try:
        c.run().result(60)
        c.wait_for(lambda s: s["state"] == "running" and s["step"] > 0, 60)
        r = c.export(vtk=False)
        assert c.status()["state"] == "running"
        with xr.open_dataset(r["netcdf"]) as ds:
            assert ds.attrs["status"] == "partial"
            assert ds.sizes["time"] >= 1
    finally:
        c.close()


def test_paraview_output_failing_is_exit_4_with_the_result_set_closed(tmp_path, capsys,
                                                                      monkeypatch):
    """A disk-full error writing a .vtp (the third frame): exit 4 naming the directory and
    the cause; the result set keeps its frames and says why it stopped."""
    import errno

    import xarray as xr

    from solver.export.vtk import VTKWriter

    real, calls = VTKWriter.append_frame, []

    def full(self, frame):
        calls.append(1)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, frame)

    monkeypatch.setattr(VTKWriter, "append_frame", full)
    out, vtk = tmp_path / "o.nc", tmp_path / "vtk"
    capsys.readouterr()
    assert run_cli(["run", *COLUMN, "--set", "t_end=0.01", "--quiet", "--out", str(out),
                    "--vtk", str(vtk)]) == 4
    err = capsys.readouterr().err
    assert f"output error: cannot write '{vtk}': No space left on device" in err, err
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == f"failed: cannot write '{vtk}': No space left on device"
        assert ds.sizes["time"] == 3  # the netCDF frame went first; nothing after
    assert (vtk / "twisting_column.pvd").exists()


def test_generated_tokens_never_look_like_an_option():
    """A generated token is pasted after ``--token`` (and given to the page-load probe's
    command line): one starting with "-" was taken for an option there (a CI replica failed
    on a token_urlsafe token beginning with "-", about 1 in 64)."""
    from app.access import new_token

    tokens = {new_token() for _ in range(2000)}
    assert len(tokens) == 2000 and not any(t.startswith("-") for t in tokens)
    assert all(len(t) == 32 and int(t, 16) >= 0 for t in tokens)
