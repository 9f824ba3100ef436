"""The oscillating plate side by side with a SPHinXsys build (``bench work-precision --sphinxsys PATH``).

SPHinXsys is never built, downloaded or installed by solidsph: ``PATH`` is the user's own
``test_2d_oscillating_beam`` executable (SPHinXsys's ``tests/2d_examples``, built with its
CMake). Each round runs, one after the other on the same processor (``os.sched_setaffinity``
to one core when the machine allows it, one thread each: ``NUMBA_NUM_THREADS=1``,
``TBB_NUM_THREADS``/``OMP_NUM_THREADS=1``):

* ours, as a user runs it: ``python -m solver run oscillating_plate --set clamp=sphinxsys``
  (the preset's other defaults, Saint Venant–Kirchhoff like SPHinXsys), a fresh process;
* SPHinXsys with its defaults (1 s, Saint Venant–Kirchhoff, its output files), a fresh
  process in its own work folder (its ``input/`` regression data linked in when found beside
  the executable).

Both are timed from the outside (``time.perf_counter`` around the whole process: start-up,
set-up, output and, for ours, loading the compiled kernels from numba's cache, all
included). The order alternates (ours first in odd rounds) so that a drift of the machine's
speed does not favour one side; the ratio is taken round by round. The tip series (ours: the
``tip_y`` probe of the result set; SPHinXsys: its ``BeamObserver_Position.dat``) give the
period and amplitude of each side (`solver.benchmarks.work_precision.plate_metrics`, applied
by the caller).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from solver.benchmarks.common import ROOT

SPHINXSYS_MATERIAL = "saint_venant_kirchhoff"  # oscillating_beam.cpp: SaintVenantKirchhoffSolid
TIP_FILE = "BeamObserver_Position.dat"


def one_thread_env():
    """The environment of both sides: one thread, this checkout first on ``PYTHONPATH``."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", TBB_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _pin(cpu):
    """``preexec_fn`` pinning the child to processor ``cpu`` (None, or not allowed: unpinned)."""
    if cpu is None or not hasattr(os, "sched_setaffinity"):
        return None

    def pin():
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError:
            pass

    return pin


def timed_process(cmd, cwd, log_path, cpu=None, timeout=3600):
    """Run ``cmd`` in ``cwd`` as a whole process; returns ``(exit status, wall s, CPU s)``.

    CPU = user + system time of the process and the children it waited for (``wait4``'s
    resource usage; NaN where the platform has no ``wait4``): on a shared machine the CPU
    time is the figure the other users' load disturbs least. Its output goes to
    ``log_path`` (the runs print progress; a pipe read here would cost)."""
    with open(log_path, "w") as f:
        t0 = time.perf_counter()
        proc = subprocess.Popen([str(c) for c in cmd], cwd=cwd, stdout=f, stderr=subprocess.STDOUT,
                                env=one_thread_env(), preexec_fn=_pin(cpu))
        if not hasattr(os, "wait4"):
            status = proc.wait(timeout=timeout)
            return status, time.perf_counter() - t0, float("nan")
        killer = threading.Timer(timeout, proc.kill)  # wait4 has no timeout of its own
        killer.start()
        try:
            _, code, ru = os.wait4(proc.pid, 0)
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        finally:
            killer.cancel()
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(code)
        return proc.returncode, wall, ru.ru_utime + ru.ru_stime


def read_sphinxsys_tip(path):
    """``(t, y - y0)`` from SPHinXsys's observer file (header line, then ``t x y`` columns)."""
    rows = []
    for line in Path(path).read_text().splitlines():
        try:
            vals = [float(v) for v in line.split()]
        except ValueError:
            continue  # the header
        if len(vals) >= 3:
            rows.append((vals[0], vals[2]))
    if len(rows) < 2:
        raise ValueError(f"{path}: fewer than two data rows of 't x y'")
    t, y = np.array(rows).T
    return t, y - y[0]


def run_sphinxsys(exe, workdir, cpu=None):
    """One SPHinXsys run with its defaults; dict of wall time, its own loop time, tip series."""
    exe = Path(exe).resolve()
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    inp = exe.parent / "input"
    if inp.is_dir() and not (work / "input").exists():
        (work / "input").symlink_to(inp)  # its regression data, read at the end of a run
    status, wall, cpu_s = timed_process([exe], work, work / "run.log", cpu)
    out = {"code": "SPHinXsys", "material": SPHINXSYS_MATERIAL, "wall_s": wall, "cpu_s": cpu_s,
           "exit": status,
           "t": [], "tip_y": []}
    text = (work / "run.log").read_text(errors="replace")
    m = re.search(r"Total wall time for computation:\s*([0-9.eE+-]+)", text)
    out["solver_s"] = float(m.group(1)) if m else None
    steps = re.findall(r"N=(\d+)\s", text)
    out["steps"] = int(steps[-1]) if steps else None
    tip = work / "output" / TIP_FILE
    if tip.is_file():
        t, y = read_sphinxsys_tip(tip)
        out["t"], out["tip_y"] = t.tolist(), y.tolist()
    return out


def run_ours_process(workdir, sets=(), cpu=None):
    """One ``solidsph run oscillating_plate --set clamp=sphinxsys`` as a fresh process."""
    from solver.export.netcdf import open_result

    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    nc = work / "plate.nc"
    cmd = [sys.executable, "-m", "solver", "run", "oscillating_plate", "--quiet", "--overwrite",
           "--out", nc, "--set", "clamp=sphinxsys"]
    for s in sets:
        cmd += ["--set", s]
    status, wall, cpu_s = timed_process(cmd, work, work / "run.log", cpu)
    out = {"code": "solidsph", "wall_s": wall, "cpu_s": cpu_s, "exit": status, "t": [], "tip_y": [],
           "sets": list(sets)}
    if status == 0 and nc.is_file():
        with open_result(nc) as ds:
            out["t"] = [float(v) for v in ds["time"][:]]
            out["tip_y"] = [float(v) for v in ds["probe_tip_y"][:]]
            out["particles"] = int(ds.sizes.get("particle", 0)) or None
    return out


def side_by_side(exe, rounds, workdir, log, sets=(), cpu=0):
    """``rounds`` alternating rounds of ours and SPHinXsys; returns the list of round records
    (each side's tip series in ``t``, ``tip_y``: the caller measures period and amplitude)."""
    exe = Path(exe)
    if not (exe.is_file() and os.access(exe, os.X_OK)):
        from solver.session import InputError

        raise InputError(f"parameter '--sphinxsys': {str(exe)!r} is not an executable file; "
                         "allowed: the path of a built SPHinXsys test_2d_oscillating_beam")
    if cpu is not None and hasattr(os, "sched_getaffinity") and cpu not in os.sched_getaffinity(0):
        cpu = None
    out = []
    for rnd in range(1, rounds + 1):
        rec = {"round": rnd, "cpu": cpu}
        order = ("ours", "sphinxsys") if rnd % 2 else ("sphinxsys", "ours")
        for side in order:
            log(f"work-precision sphinxsys: round {rnd}/{rounds}: {side}")
            if side == "ours":
                r = run_ours_process(Path(workdir) / f"ours-round{rnd}", sets, cpu)
            else:
                r = run_sphinxsys(exe, Path(workdir) / f"sphinxsys-round{rnd}", cpu)
            rec[side] = r
        rec["order"] = list(order)
        rec["ratio"] = rec["ours"]["wall_s"] / rec["sphinxsys"]["wall_s"]
        sx_cpu = rec["sphinxsys"]["cpu_s"]
        rec["cpu_ratio"] = rec["ours"]["cpu_s"] / sx_cpu if sx_cpu > 0 else float("nan")
        out.append(rec)
    return out
