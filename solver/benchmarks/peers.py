"""Peer codes for the oscillating plate, each in its OWN virtual environment (never a
dependency of solidsph, never committed): PySPH 1.0b2 (``pysph run
solid_mech.oscillating_plate``) and LAMMPS's MACHDYN total-Lagrangian SPH (``pip install
lammps``, which needs an MPI runtime: the ``mpich`` wheel).

The environments live under ``~/.cache/solidsph-peers/`` (``$SOLIDSPH_PEERS_DIR``) and are
created on first use with ``python3 -m venv`` + ``pip`` (PySPH builds with Cython: about 3
minutes). Every run is one thread (``OMP_NUM_THREADS=1``, PySPH without ``--openmp``, LAMMPS
one MPI rank). Each function returns ``(result, None)`` or ``(None, reason)``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

PEERS_DIR = Path(os.environ.get("SOLIDSPH_PEERS_DIR", Path.home() / ".cache" / "solidsph-peers"))
PYSPH_VERSION = "1.0b2"
LAMMPS_VERSION = "2025.7.22.4.0"

# plate of benchmarks.md §6 (PySPH's example values)
L, H, DX = 0.2, 0.02, 0.002
E, NU, RHO, VF, KL = 2e6, 0.3975, 1000.0, 0.05, 1.875


def _env1():
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    return env


def _sh(cmd, log_path, timeout=1800, env=None, cwd=None):
    with open(log_path, "a") as f:
        f.write(f"$ {' '.join(map(str, cmd))}\n")
        f.flush()
        r = subprocess.run([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT,
                           timeout=timeout, env=env or _env1(), cwd=cwd)
    return r.returncode


def _make_venv(name, installs, check, log):
    """Create ``PEERS_DIR/name`` with ``installs`` (lists of pip arguments) unless ``check`` passes."""
    venv = PEERS_DIR / name
    py = venv / "bin" / "python"
    if py.exists() and subprocess.run([str(py), "-c", check], capture_output=True,
                                      env=_peer_env(venv)).returncode == 0:
        return py, None
    PEERS_DIR.mkdir(parents=True, exist_ok=True)
    logf = PEERS_DIR / f"{name}-build.log"
    log(f"peers: creating {venv} (log {logf}); this takes a few minutes the first time")
    try:
        if not py.exists() and _sh(["python3", "-m", "venv", venv], logf) != 0:
            return None, f"python3 -m venv failed (see {logf})"
        for args in installs:
            if _sh([py, "-m", "pip", "install", *args], logf) != 0:
                return None, f"pip install {' '.join(args)} failed (see {logf})"
    except (OSError, subprocess.SubprocessError) as e:
        return None, f"{type(e).__name__}: {e} (see {logf})"
    r = subprocess.run([str(py), "-c", check], capture_output=True, text=True, env=_peer_env(venv))
    if r.returncode != 0:
        return None, f"installed but does not work: {r.stderr.strip().splitlines()[-1:]} (see {logf})"
    return py, None


def _peer_env(venv):
    env = _env1()
    lib = str(Path(venv) / "lib")  # the mpich wheel puts libmpi.so.12 here
    env["LD_LIBRARY_PATH"] = lib + os.pathsep + env.get("LD_LIBRARY_PATH", "")
    return env


# ----------------------------------------------------------------------------- PySPH


def ensure_pysph(log):
    return _make_venv(
        "pysph-venv",
        [["--upgrade", "pip", "setuptools", "wheel"],
         ["numpy<2", "cython", "mako", "beaker", "compyle", "cyarray", "matplotlib"],
         ["--no-build-isolation", f"pysph=={PYSPH_VERSION}"]],
        "import matplotlib, pysph, pysph.solver.application; assert pysph.__version__ == '1.0b2'", log)


_PYSPH_READ = r"""
import sys, json, glob, numpy as np
from pysph.solver.utils import iter_output, get_files
files = get_files(sys.argv[1], 'oscillating_plate')
t, y, n = [], [], 0
for sd, arr in iter_output(files, 'plate'):
    t.append(float(sd['t'])); y.append(float(arr.y[arr.amplitude_idx[0]]))
from pysph.solver.utils import load
d = load(files[-1])
n = sum(pa.get_number_of_particles() for pa in d['arrays'].values())
print(json.dumps({"t": t, "y": y, "particles": n}))
"""


def run_pysph(py, t_end, workdir, log):
    """One single-thread PySPH run of the plate to ``t_end``; wall time measured around it."""
    out = Path(workdir)
    out.mkdir(parents=True, exist_ok=True)
    logf = out / "pysph.log"
    pysph = Path(py).parent / "pysph"
    env = _peer_env(Path(py).parent.parent)
    env["MPLBACKEND"] = "Agg"
    dt = 1e-5
    pfreq = max(1, int(round(0.005 / dt)))
    cmd = [pysph, "run", "solid_mech.oscillating_plate", "--tf", repr(t_end), "--pfreq",
           str(pfreq), "-d", out / "pysph_output"]
    t0 = time.perf_counter()
    try:
        rc = _sh(cmd, logf, timeout=7200, env=env, cwd=out)
    except subprocess.TimeoutExpired:
        return None, "PySPH run timed out"
    wall = time.perf_counter() - t0
    r = subprocess.run([str(py), "-c", _PYSPH_READ, str(out / "pysph_output")],
                       capture_output=True, text=True, env=env)
    if r.returncode != 0:
        return None, f"PySPH run exit {rc}, no output could be read: {r.stderr.strip()[-300:]}"
    import json

    d = json.loads(r.stdout.strip().splitlines()[-1])
    run_took = None
    for p in (out / "pysph_output").glob("*.log"):
        m = re.findall(r"Run took: ([0-9.]+) secs", p.read_text(errors="replace"))
        if m:
            run_took = float(m[-1])
    steps = int(round(t_end / dt))
    return {"code": "PySPH 1.0b2", "wall_s": wall, "solver_s": run_took, "particles": d["particles"],
            "steps": steps, "t": d["t"], "tip_y": d["y"], "exit": rc}, None


# ----------------------------------------------------------------------------- LAMMPS

_LAMMPS_DECK = """
# oscillating plate (benchmarks.md section 6), MACHDYN smd/tlsph, SI units, written by solidsph bench
dimension       2
units           si
boundary        sm sm p
atom_style      smd
atom_modify     map array
comm_modify     vel yes
neigh_modify    every 10 delay 0 check yes
newton          off
variable        dx equal {dx}
lattice         sq ${{dx}}
# z is periodic in 2-D; a long z box keeps pair_smd_tlsph's minimum_image() call on a not yet
# assigned reference distance (stale or uninitialised memory) from failing ("Atoms have
# moved too far apart"): with +-100 m it still failed at t = 0.13 s
region          box block {x0} {x1} {y0} {y1} -1.0e6 1.0e6 units box
create_box      1 box
region          plate block {x0e} {x1e} {y0e} {y1e} EDGE EDGE units box
create_atoms    1 region plate
group           tlsph type 1
variable        h equal 2.01*${{dx}}
neighbor        ${{h}} bin
set             group all volume {vol}
set             group all smd/mass/density {rho}
set             group all diameter ${{h}}
region          clamp block EDGE {clamp_x} EDGE EDGE EDGE EDGE units box
group           clamp region clamp
region          tip block {tip_x0} EDGE {tip_y0} {tip_y1} EDGE EDGE units box
group           tip region tip
variable        c0 equal {c0}
variable        kk equal {k}
variable        ch atom 0.5*(exp(v_kk*x)+exp(-v_kk*x))
variable        sh atom 0.5*(exp(v_kk*x)-exp(-v_kk*x))
variable        vy atom (x>0)*{vf}*v_c0*({M}*(cos(v_kk*x)-v_ch)-{N}*(sin(v_kk*x)-v_sh))/{Q}
velocity        all set 0 v_vy 0 units box
fix             clampfix clamp smd/setvel 0 0 0
pair_style      smd/tlsph
pair_coeff      1 1 *COMMON {rho} {E} {nu} 0.06 0.0 10.0 1.0 &
                *STRENGTH_LINEAR &
                *EOS_LINEAR &
                *END
timestep        {dt}
fix             integration_fix tlsph smd/integrate_tlsph
variable        tipy equal xcm(tip,y)
variable        tt equal time
fix             tipout all print {every} "${{tt}} ${{tipy}}" file tip.dat screen no
thermo          5000
run             {steps}
"""


def ensure_lammps(log):
    return _make_venv(
        "lammps-venv",
        [["--upgrade", "pip"], ["mpich", f"lammps=={LAMMPS_VERSION}"]],
        "from lammps import lammps; l = lammps(cmdargs=['-log','none','-screen','none']); "
        "assert l.has_package('MACHDYN')", log)


def lammps_deck(t_end, dt=1e-5):
    c0 = float(np.sqrt(E / (3.0 * (1.0 - 2.0 * NU) * RHO)))
    M = np.sin(KL) + np.sinh(KL)
    N = np.cos(KL) + np.cosh(KL)
    Q = 2.0 * (np.cos(KL) * np.sinh(KL) - np.sin(KL) * np.cosh(KL))
    clamp = L / 4.0
    e = 1e-6
    return _LAMMPS_DECK.format(
        dx=DX, x0=-clamp - DX, x1=L + DX, y0=-H / 2 - DX, y1=H / 2 + DX,
        x0e=-clamp - e, x1e=L + e, y0e=-H / 2 - e, y1e=H / 2 + e, vol=DX * DX, rho=RHO,
        clamp_x=e, tip_x0=L - e, tip_y0=-e, tip_y1=e, c0=c0, k=KL / L, vf=VF, M=M, N=N, Q=Q,
        E=E, nu=NU, dt=dt, every=max(1, int(round(0.005 / dt))), steps=int(round(t_end / dt)))


_LAMMPS_RUN = r"""
import sys, time, json
from lammps import lammps
l = lammps(cmdargs=['-log', 'lammps.log', '-screen', 'none'])
t0 = time.perf_counter()
l.file(sys.argv[1])
wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "natoms": l.get_natoms()}))
"""


def run_lammps(py, t_end, workdir, log):
    out = Path(workdir)
    out.mkdir(parents=True, exist_ok=True)
    deck = out / "in.oscillating_plate"
    dt = 1e-5
    deck.write_text(lammps_deck(t_end, dt))
    env = _peer_env(Path(py).parent.parent)
    t0 = time.perf_counter()
    try:
        r = subprocess.run([str(py), "-c", _LAMMPS_RUN, str(deck)], capture_output=True, text=True,
                           env=env, cwd=out, timeout=7200)
    except subprocess.TimeoutExpired:
        return None, "LAMMPS run timed out"
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        tail = (out / "lammps.log").read_text(errors="replace")[-400:] if (out / "lammps.log").exists() else ""
        return None, f"LAMMPS failed (exit {r.returncode}): {r.stderr.strip()[-300:]} {tail}"
    import json

    d = json.loads(r.stdout.strip().splitlines()[-1])
    data = np.loadtxt(out / "tip.dat", comments="#", ndmin=2)
    t = [float(v) for v in data[:, 0]]
    y = [float(v) for v in data[:, 1]]
    return {"code": "LAMMPS 22Jul2025 MACHDYN smd/tlsph", "wall_s": wall,
            "solver_s": d["wall"], "particles": int(d["natoms"]), "steps": int(round(t_end / dt)),
            "t": t, "tip_y": y, "exit": 0}, None


if __name__ == "__main__":  # manual check: python -m solver.benchmarks.peers lammps|pysph T
    def _log(m):
        print(m, file=sys.stderr)

    which, T = sys.argv[1], float(sys.argv[2])
    ens, runf = (ensure_pysph, run_pysph) if which == "pysph" else (ensure_lammps, run_lammps)
    py, why = ens(_log)
    print(why or runf(py, T, f"/tmp/peer-{which}", _log)[0:2])
