"""``solidsph bench work-precision``: error against wall time, and the plate against peers.

(a) Low-dispersion cube: the RMS relative errors of v and sigma
(`solver.analysis.cube_convergence`) against the wall time of the run, over resolutions, for
each stabilisation variant: upwind + reconstruction, + Barth–Jespersen limiter, and upwind
without reconstruction (piecewise constant).

(b) Oscillating plate (benchmarks.md §6): period (zero crossings and peak times of the
``tip_y`` probe) and amplitude kept between the first and the last extremum, against wall
time, for ours at a few resolutions and both clamps; side by side with PySPH 1.0b2
(``pysph run solid_mech.oscillating_plate``) and LAMMPS MACHDYN run on this machine in the
same command (each in its own virtual environment, see `solver.benchmarks.peers`), ours and
the peers alternating over ``rounds``, one thread each; and with the peers' stored tip series
(``shared/reference/data/oscillating_plate_tip_*.csv``). A peer run can be shortened to
``peer_t_end`` simulated seconds (PySPH's whole 1 s takes about 19 minutes): the comparison
is then per particle-step, and the table says so.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from solver.analysis import cube_convergence
from solver.benchmarks.common import (
    ROOT,
    Report,
    figure,
    float_list,
    fmt,
    int_list_option,
    log,
    md_table,
    name_list,
    set_threads,
)

THIN_PLATE_PERIOD = 0.254  # s, small-amplitude thin-plate value (benchmarks.md §6)
VARIANTS = {
    "upwind + reconstruction": {"stabilisation.reconstruction": True, "stabilisation.limiter": False},
    "upwind + reconstruction + limiter": {"stabilisation.reconstruction": True, "stabilisation.limiter": True},
    "upwind, no reconstruction": {"stabilisation.reconstruction": False, "stabilisation.limiter": False},
}
REFERENCE_DATA = ROOT.parent / "shared" / "reference" / "data"


# ----------------------------------------------------------------------------- plate measures


def plate_metrics(t, y):
    """Period and amplitude of a tip series that starts at ``y = 0`` moving away from it.

    Returns dict: ``period_zero`` (2 x mean spacing of zero crossings, ``t = 0`` included),
    ``period_peak`` (2 x mean spacing of extrema, refined by a parabola through 3 samples),
    ``first_amp``, ``last_amp`` (|y| at the first and last extremum), ``amp_kept``
    (their ratio), ``periods_between`` (time between them over the period), ``extrema``.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(t) & np.isfinite(y)
    t, y = t[ok], y[ok]
    out = dict(period_zero=None, period_peak=None, first_amp=None, last_amp=None, amp_kept=None,
               periods_between=None, extrema=[], crossings=[])
    if len(t) < 5:
        return out
    cross = [0.0] if abs(y[0]) <= 1e-12 * max(np.abs(y).max(), 1e-300) else []
    for i in range(1, len(y) - 1):
        if y[i] == 0.0 and i > 0:
            continue
        if y[i] * y[i + 1] < 0:
            cross.append(t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i]))
    ext = []
    for i in range(1, len(y) - 1):
        if (y[i] - y[i - 1]) * (y[i + 1] - y[i]) < 0 and abs(y[i]) > 0.05 * np.abs(y).max():
            # parabola through 3 points (uniform spacing not assumed)
            t0, t1, t2 = t[i - 1], t[i], t[i + 1]
            A = np.array([[t0 * t0, t0, 1], [t1 * t1, t1, 1], [t2 * t2, t2, 1]])
            a, b, c = np.linalg.solve(A, y[i - 1:i + 2])
            tp = -b / (2 * a) if a != 0 else t1
            if not (t0 <= tp <= t2):
                tp = t1
            ext.append((float(tp), float(a * tp * tp + b * tp + c)))
    out["crossings"] = [float(c) for c in cross]
    out["extrema"] = ext
    if len(cross) >= 2:
        out["period_zero"] = float(2 * np.mean(np.diff(cross)))
    if len(ext) >= 2:
        out["period_peak"] = float(2 * np.mean(np.diff([e[0] for e in ext])))
    if ext:
        out["first_amp"] = abs(ext[0][1])
        out["last_amp"] = abs(ext[-1][1])
        out["amp_kept"] = abs(ext[-1][1]) / abs(ext[0][1])
        T = out["period_zero"] or out["period_peak"]
        if T:
            out["periods_between"] = (ext[-1][0] - ext[0][0]) / T
    return out


def stored_series():
    """The peers' stored tip series: name -> (t, y, header lines)."""
    out = {}
    for p in sorted(REFERENCE_DATA.glob("oscillating_plate_tip_*.csv")):
        lines = p.read_text().splitlines()
        head = [ln[2:] for ln in lines if ln.startswith("#")]
        data = np.loadtxt(p, delimiter=",", comments="#", skiprows=sum(1 for ln in lines if ln.startswith("#")) + 1)
        out[p.stem.replace("oscillating_plate_tip_", "")] = (data[:, 0], data[:, 1], head)
    return out


def run_ours_plate(resolution, clamp, t_end, frames_per_s=400, cfl=None):
    """One plate run (``cfl`` None: the preset's default); returns wall, steps, particles and
    the tip series."""
    from solver import presets
    from solver.simulation import Callback, Simulation

    pr = presets.load("oscillating_plate")
    ov = {"resolution": resolution, "clamp": clamp, "t_end": t_end}
    if cfl is not None:
        ov["cfl"] = cfl
    P = pr.resolve(ov)
    cfl = P["cfl"]
    sim = Simulation(pr.build(P))
    probe = pr.module.tip_y
    ts, ys = [], []

    def rec(s):
        ts.append(s.t)
        ys.append(probe(s))

    from solver.simulation import NumericalFailure

    times = np.linspace(0.0, t_end, max(3, int(round(t_end * frames_per_s)) + 1))
    failure = None
    t0 = time.perf_counter()
    try:
        sim.run(t_end, [Callback(rec, times=times)])
    except NumericalFailure as e:
        failure = str(e)
    wall = time.perf_counter() - t0
    return {"code": "solidsph", "resolution": resolution, "clamp": clamp, "t_end": t_end, "cfl": cfl,
            "wall_s": wall, "particles": sim.n, "steps": sim.step_count, "t": ts, "tip_y": ys,
            "failure": failure}


def _warm_plate():
    run_ours_plate(4, "pysph", 2e-3)  # compile / load the cache outside the timings


def _loop_s(r):
    """The time-stepping loop's time: a peer's own figure when it reports one (PySPH's "Run
    took", LAMMPS's run inside the library), else the wall time around ``run``."""
    return r.get("solver_s") or r["wall_s"]


def _per_ps(r):
    return _loop_s(r) / (r["particles"] * r["steps"]) * 1e6


# ----------------------------------------------------------------------------- the benchmark


HELP = "error against run time: the cube, the oscillating plate and the peers beside ours"
OPTIONS = (
    int_list_option("--resolutions", "2-D cube resolutions 1/dx (default 8,16,32,64)"),
    int_list_option("--resolutions-3d", "3-D cube resolutions (default 4,8,16)"),
    int_list_option("--plate-resolutions", "plate resolutions H/dx (default 4,6,10; empty: no plate)"),
    (("--plate-t-end",), dict(type=float, default=1.0, help="our plate runs' end time (s)")),
    (("--plate-clamps",), dict(type=name_list, default=None, metavar="pysph,sphinxsys",
                               help="clamp variants of our plate runs")),
    (("--plate-cfls",), dict(type=float_list, default=None, metavar="X,X",
                             help="CFL numbers of our plate runs (default: the preset's, 0.5)")),
    (("--rounds",), dict(type=int, default=None,
                        help="alternating rounds ours/peers (default 2; --tiny: 1)")),
    (("--peer-t-end",), dict(type=float, default=None,
                             help="simulated time of each alternating run (default the plate "
                                  "t_end; PySPH's whole 1 s takes ~19 min), compared per "
                                  "particle-step")),
    (("--no-peers",), dict(action="store_true", help="do not install or run peers")),
    (("--peers",), dict(type=name_list, default=["pysph", "lammps"], metavar="pysph,lammps",
                        help="which peers (default pysph,lammps)")),
    (("--sphinxsys",), dict(default=None, metavar="PATH",
                            help="a SPHinXsys test_2d_oscillating_beam executable (never built or "
                                 "downloaded here): run it beside `solidsph run oscillating_plate "
                                 "--set clamp=sphinxsys`, alternating --rounds rounds, whole "
                                 "processes on one core, and print the time ratio")),
    (("--sphinxsys-set",), dict(action="append", default=None, metavar="KEY=VALUE",
                                help="a --set for our side of the --sphinxsys runs (repeatable; "
                                     "e.g. integrator=verlet); default: the preset's defaults")),
)


def from_args(args):
    tiny = args.tiny
    plate = args.plate_resolutions if args.plate_resolutions is not None else ([4] if tiny else [4, 6, 10])
    return run(
        cube_resolutions_2d=args.resolutions if args.resolutions is not None else ([4, 8] if tiny else [8, 16, 32, 64]),
        cube_resolutions_3d=args.resolutions_3d if args.resolutions_3d is not None else ([4] if tiny else [4, 8, 16]),
        plate_resolutions=plate,
        plate_clamps=["pysph"] if tiny else (args.plate_clamps or ["pysph", "sphinxsys"]),
        plate_t_end=0.1 if tiny else args.plate_t_end, peers=not args.no_peers,
        peer_t_end=0.01 if tiny else args.peer_t_end, rounds=args.rounds or (1 if tiny else 2),
        threads=args.threads or 1, peer_names=args.peers, plate_cfls=args.plate_cfls,
        sphinxsys=args.sphinxsys,
        sphinxsys_sets=(["t_end=0.01", "resolution=4"] if tiny else []) + list(args.sphinxsys_set or []))


def run(cube_resolutions_2d=(8, 16, 32, 64), cube_resolutions_3d=(4, 8, 16),
        plate_resolutions=(4, 6, 10), plate_clamps=("pysph", "sphinxsys"), plate_t_end=1.0,
        peers=True, peer_t_end=None, rounds=2, threads=1, peer_names=("pysph", "lammps"),
        workdir=None, plate_cfls=None, sphinxsys=None, sphinxsys_sets=()):
    nthreads = set_threads(threads)
    data = {"threads": nthreads}
    figs = {}
    md = []
    if sphinxsys:  # first: a bad path is an input error before an hour of other runs
        md.append(_sphinxsys(data, sphinxsys, rounds, workdir, sphinxsys_sets))
    # ------------------------------------------------------------------ (a) cube
    cube = []
    for dim, res in ((2, cube_resolutions_2d), (3, cube_resolutions_3d)):
        if not res:
            continue
        for name, ov in VARIANTS.items():
            log(f"work-precision cube: {dim}-D {name} 1/dx {list(res)}")
            cube_convergence([min(res)], dim=dim, overrides=dict(ov, t_end=1e-3))  # warm-up
            rows = cube_convergence(list(res), dim=dim, overrides=ov)
            for r in rows:
                cube.append(dict(dim=dim, variant=name, resolution=r["resolution"],
                                 particles=r["particles"], steps=r["steps"], wall_s=r["wall"],
                                 velocity_error=r["velocity"], stress_error=r["stress"]))
    data["cube"] = cube
    if cube:
        rows = [[str(c["dim"]), c["variant"], str(c["resolution"]), c["particles"], c["steps"],
                 c["wall_s"], c["velocity_error"], c["stress_error"],
                 c["wall_s"] / (c["particles"] * c["steps"]) * 1e6] for c in cube]
        md.append("## (a) Low-dispersion cube: error against wall time\n\n"
                  "RMS relative L2 errors over half a shear period (as `bench convergence`); wall "
                  f"time of the whole run including the 21 error samples; {nthreads} thread(s).\n\n"
                  + md_table(["dim", "variant", "1/dx", "particles", "steps", "wall s",
                              "velocity error", "stress error", "us per particle-step"], rows))
        fig, ax = figure(1, 2, w=5.0, h=3.8)
        for j, dim in enumerate(sorted({c["dim"] for c in cube})):
            for name in VARIANTS:
                cc = [c for c in cube if c["dim"] == dim and c["variant"] == name]
                if cc:
                    ax[0, j].loglog([c["wall_s"] for c in cc], [c["stress_error"] for c in cc],
                                    marker="o", label=f"{name} (stress)")
                    ax[0, j].loglog([c["wall_s"] for c in cc], [c["velocity_error"] for c in cc],
                                    marker="x", ls="--", label=f"{name} (velocity)")
            ax[0, j].set_title(f"{dim}-D low-dispersion cube")
            ax[0, j].set_xlabel("wall time (s)")
            ax[0, j].set_ylabel("relative L2 error (RMS)")
            ax[0, j].grid(True, which="both", alpha=0.3)
            ax[0, j].legend(fontsize=6)
        fig.tight_layout()
        figs["work_precision_cube.png"] = fig
    # ------------------------------------------------------------------ (b) plate
    if plate_resolutions:
        md.append(_plate(data, figs, plate_resolutions, plate_clamps, plate_t_end, peers,
                         peer_t_end, rounds, peer_names, workdir, plate_cfls))
    return Report("work-precision", "\n\n".join(md) + "\n", data, figs)


def _plate(data, figs, resolutions, clamps, t_end, peers, peer_t_end, rounds, peer_names, workdir,
           cfls=None):
    from solver.benchmarks import peers as PE

    cfls = cfls or [None]  # None: the preset's default
    peer_t = peer_t_end or t_end
    _warm_plate()
    ours = []
    notes = []
    for cfl in cfls:
        for clamp in clamps:
            for n in resolutions:
                log(f"work-precision plate: ours 1/dx = {n}/H, clamp {clamp}, cfl {cfl}, t_end {t_end}")
                r = run_ours_plate(n, clamp, t_end, cfl=cfl)
                r.update(plate_metrics(r["t"], r["tip_y"]))
                if r["failure"]:
                    r.update(period_zero=None, period_peak=None, amp_kept=None, periods_between=None)
                    notes.append(f"ours H/{n} {clamp} CFL {r['cfl']}: numerical failure at t = "
                                 f"{r['t'][-1]:.3g} s: {r['failure'][:160]}")
                ours.append(r)
    data["plate_ours"] = ours
    # ---- peers, alternating with ours (same thread count: one), several rounds
    rounds_out = []
    avail = {}
    if peers:
        for name in peer_names:
            ens = PE.ensure_pysph if name == "pysph" else PE.ensure_lammps
            py, why = ens(log)
            avail[name] = py
            if py is None:
                notes.append(f"{name}: could not be set up here: {why}; our side still ran.")
        workdir = Path(workdir or (ROOT / "bench-out" / "work-precision" / "peer-runs"))
        if "pysph" in avail and avail["pysph"] is not None:  # compile PySPH's generated code once
            log("work-precision plate: PySPH warm-up (code generation, not timed)")
            PE.run_pysph(avail["pysph"], 2e-4, workdir / "pysph-warmup", log)
        for rnd in range(1, rounds + 1):
            log(f"work-precision plate: round {rnd}/{rounds}: ours 1/dx = 10/H, t_end {peer_t}")
            rec = {"round": rnd}
            r = run_ours_plate(10, "pysph", peer_t)
            r.update(plate_metrics(r["t"], r["tip_y"]))
            rec["ours"] = r
            for name, py in avail.items():
                if py is None:
                    continue
                log(f"work-precision plate: round {rnd}/{rounds}: {name}, t_end {peer_t}")
                fn = PE.run_pysph if name == "pysph" else PE.run_lammps
                res, why = fn(py, peer_t, workdir / f"{name}-round{rnd}", log)
                if res is None:
                    why = " ".join(str(why).split())
                    notes.append(f"{name} round {rnd}: {why[:160]} ... {why[-200:]}" if len(why) > 400
                                 else f"{name} round {rnd}: {why}")
                    continue
                res.update(plate_metrics(res["t"], res["tip_y"]))
                res["t_end"] = peer_t
                rec[name] = res
            rounds_out.append(rec)
    else:
        notes.append("peers not run (--no-peers).")
    data["plate_rounds"] = rounds_out
    data["notes"] = notes
    # ---- stored peer series
    stored = {}
    for name, (t, y, head) in stored_series().items():
        m = plate_metrics(t, y)
        m["header"] = head
        stored[name] = m
        stored[name]["t"] = list(t)
        stored[name]["tip_y"] = list(y)
    data["plate_stored"] = stored
    stored_time = {"sphinxsys": (24.0, 1612), "lammps_machdyn": (470.0, 1386), "pysph": (1140.0, 1593)}
    # the material each stored series was run with (its header and the peers' own inputs)
    stored_material = {"sphinxsys": "Saint Venant-Kirchhoff (SaintVenantKirchhoffSolid)",
                       "lammps_machdyn": "linear (STRENGTH_LINEAR, EOS_LINEAR)",
                       "pysph": "linear (Hooke, rate form)"}
    # ---- tables
    out = []
    out.append("## (b) Oscillating plate: ours\n\n"
               f"Plate L = 0.2 m, H = 0.02 m, Vf = 0.05, {_plate_model()} (the preset's default), "
               f"plane strain, t_end = {t_end} s, "
               "one thread. Period from the zero crossings and from the peak times of `tip_y` "
               "(the last particle column's mean y displacement); amplitude kept = |last extremum| / "
               f"|first extremum|; period error against the thin-plate {THIN_PLATE_PERIOD} s "
               "(a small-amplitude value: Vf = 0.05 is large and the clamp matters, so the peers "
               "differ from it by -6 to +14 %).\n\n")
    rows = []
    for r in ours:
        rows.append([r["clamp"] + (" (failed)" if r.get("failure") else ""), f"H/{r['resolution']}",
                     r["cfl"], r["particles"], r["steps"], r["wall_s"],
                     _per_ps(r), r["period_zero"], r["period_peak"],
                     _pct(r["period_zero"], THIN_PLATE_PERIOD), r["amp_kept"], r["periods_between"]])
    out[-1] += md_table(["clamp", "dx", "CFL", "particles", "steps", "wall s", "us per particle-step",
                         "period (zeros) s", "period (peaks) s", "vs thin plate", "amplitude kept",
                         "over periods"], rows)
    srows = []
    for name, m in stored.items():
        tt, npart = stored_time.get(name, (None, None))
        srows.append([name, stored_material.get(name, "-"), m["period_zero"], m["period_peak"],
                      _pct(m["period_zero"], THIN_PLATE_PERIOD),
                      m["amp_kept"], m["periods_between"], tt, npart])
    for r in ours:
        if r["resolution"] == 10:
            srows.append([f"solidsph (this run, clamp {r['clamp']}, CFL {r['cfl']})", _plate_model(),
                          r["period_zero"], r["period_peak"],
                          _pct(r["period_zero"], THIN_PLATE_PERIOD), r["amp_kept"],
                          r["periods_between"], r["wall_s"], r["particles"]])
    out.append("## (b) Oscillating plate: against the peers' stored series\n\n"
               "The same measures applied to `shared/reference/data/oscillating_plate_tip_*.csv` "
               "(dx = H/10, 1 s; the time to solution of the stored runs is the figure quoted in "
               "benchmarks.md, one core each on this machine).\n\n"
               + md_table(["series", "material", "period (zeros) s", "period (peaks) s", "vs thin plate",
                           "amplitude kept", "over periods", "time to solution s", "particles"], srows))
    if rounds_out:
        prow = []
        for rec in rounds_out:
            o = rec["ours"]
            for name in ("pysph", "lammps"):
                if name in rec:
                    p = rec[name]
                    prow.append([str(rec["round"]), p["code"], p["particles"], p["steps"], p["wall_s"],
                                 _loop_s(p), _per_ps(p), _loop_s(p) / p["t_end"],
                                 o["wall_s"], _per_ps(o), o["wall_s"] / o["t_end"],
                                 _per_ps(p) / _per_ps(o),
                                 (_loop_s(p) / p["t_end"]) / (o["wall_s"] / o["t_end"]),
                                 p["period_zero"], o["period_zero"]])
        short = (f" Every run here is to t_end = {peer_t} s, not the whole 1 s, so compare the "
                 "per particle-step costs (time to solution scales with t_end)."
                 if peer_t < t_end else "")
        out.append("## (b) Oscillating plate: peers run here, alternating with ours\n\n"
                   "One thread each, back to back in each round: ours (dx = H/10, PySPH's clamp, "
                   f"1250 particles, {_plate_model()}, the preset's CFL) then each peer (linear "
                   "materials: PySPH's Hooke rate form, LAMMPS's STRENGTH_LINEAR) (PySPH: 1386 plate + 207 wall "
                   "particles, dt 1e-5; LAMMPS: 1386 particles, dt 1e-5). 'process' is the wall "
                   "time around the whole peer process (start-up included; PySPH's code "
                   "generation was done in a warm-up run before round 1); 'loop' is the peer's own "
                   "time of its run (PySPH's 'Run took', LAMMPS's input file inside the library) "
                   "and ours is the wall time of `Simulation.run`; per particle-step costs use the "
                   "loop times. '1 s' columns extrapolate the loop time to the whole 1 s." + short
                   + "\n\n"
                   + md_table(["round", "peer", "peer particles", "peer steps", "peer process s",
                               "peer loop s", "peer us/particle-step", "peer 1 s (s)",
                               "ours loop s", "ours us/particle-step", "ours 1 s (s)",
                               "ratio peer/ours per particle-step", "ratio peer/ours time",
                               "peer period s",
                               "ours period s"], prow))
        for name in ("pysph", "lammps"):
            ratios = [_per_ps(rec[name]) / _per_ps(rec["ours"]) for rec in rounds_out if name in rec]
            if ratios:
                data[f"ratio_{name}"] = ratios
    if notes:
        out.append("Notes: " + " ".join(notes))
    # ---- figure
    fig, ax = figure(1, 2, w=6.0, h=3.8)
    for name, m in stored.items():
        ax[0, 0].plot(m["t"], m["tip_y"], lw=1, label=f"{name} (stored)")
    for r in ours:
        if r["resolution"] == max(resolutions):
            ax[0, 0].plot(r["t"], r["tip_y"], lw=1.2, ls="--", label=f"solidsph H/{r['resolution']} {r['clamp']} CFL {r['cfl']}")
    for rec in rounds_out[-1:]:
        for name in ("pysph", "lammps"):
            if name in rec:
                ax[0, 0].plot(rec[name]["t"], rec[name]["tip_y"], ":", lw=1.5, label=f"{name} (run here)")
    ax[0, 0].set_xlabel("t (s)")
    ax[0, 0].set_ylabel("tip y (m)")
    ax[0, 0].legend(fontsize=6)
    ax[0, 0].grid(alpha=0.3)
    for clamp in clamps:
        for cfl in sorted({r["cfl"] for r in ours}):
            rr = [r for r in ours if r["clamp"] == clamp and r["cfl"] == cfl and r["period_zero"]]
            if rr:
                ax[0, 1].semilogx([r["wall_s"] for r in rr],
                                  [abs(r["period_zero"] / THIN_PLATE_PERIOD - 1) * 100 for r in rr],
                                  marker="o", label=f"solidsph, {clamp} clamp, CFL {cfl}")
    for name, m in stored.items():
        tt = stored_time.get(name, (None,))[0]
        if tt and m["period_zero"]:
            ax[0, 1].semilogx([tt], [abs(m["period_zero"] / THIN_PLATE_PERIOD - 1) * 100], "s", label=f"{name} (stored, 1 s)")
    ax[0, 1].set_xlabel("wall time for 1 s simulated (s)")
    ax[0, 1].set_ylabel("|period / 0.254 s - 1| (%)")
    ax[0, 1].legend(fontsize=6)
    ax[0, 1].grid(alpha=0.3, which="both")
    fig.tight_layout()
    figs["work_precision_plate.png"] = fig
    return "\n\n".join(out)


def _plate_model():
    """The plate preset's default material model (stated beside every peer comparison)."""
    from solver import presets

    return presets.load("oscillating_plate").resolve({})["material.model"]


def _sphinxsys(data, exe, rounds, workdir, sets=()):
    """The side-by-side rounds with a SPHinXsys build (`solver.benchmarks.sphinxsys`)."""
    from solver.benchmarks import sphinxsys as SX

    workdir = Path(workdir or (ROOT / "bench-out" / "work-precision" / "peer-runs")) / "sphinxsys"
    recs = SX.side_by_side(exe, rounds, workdir, log, sets=sets)
    for rec in recs:
        for side in ("ours", "sphinxsys"):
            rec[side].update(plate_metrics(rec[side]["t"], rec[side]["tip_y"]))
    data["sphinxsys_rounds"] = recs
    ours_model = _plate_model()
    rows = []
    for rec in recs:
        o, s = rec["ours"], rec["sphinxsys"]
        rows.append([str(rec["round"]), " then ".join(rec["order"]), o["wall_s"], s["wall_s"],
                     s.get("solver_s"), rec["ratio"], o.get("cpu_s"), s.get("cpu_s"),
                     rec.get("cpu_ratio"), o["period_zero"], s["period_zero"],
                     o["amp_kept"], s["amp_kept"], f"{o['exit']} / {s['exit']}"])
    ratios = [rec["ratio"] for rec in recs]
    data["sphinxsys_ratio_median"] = float(np.median(ratios)) if ratios else None
    cpu_ratios = [rec["cpu_ratio"] for rec in recs if _isnum(rec.get("cpu_ratio"))]
    data["sphinxsys_cpu_ratio_median"] = float(np.median(cpu_ratios)) if cpu_ratios else None
    pinned = "processor %s" % recs[0]["cpu"] if recs and recs[0]["cpu"] is not None else "unpinned"
    return ("## (b) Oscillating plate: SPHinXsys run here, alternating with ours\n\n"
            f"Whole processes timed from the outside, one thread each, {pinned}, the order "
            "alternating by round. Ours: `solidsph run oscillating_plate --set clamp=sphinxsys` "
            + (f"(with {', '.join(sets)}) " if sets else "(the preset's defaults) ")
            + f"with material `{ours_model}`; SPHinXsys: `{exe}` with its defaults (Saint "
            "Venant-Kirchhoff, `SaintVenantKirchhoffSolid`; its output files included in its "
            "time). 'SPHinXsys loop s' is its own 'Total wall time for computation'. Ratio = "
            "ours / SPHinXsys wall time of the same round; CPU = user + system time of each "
            "whole process.\n\n"
            + md_table(["round", "order", "ours wall s", "SPHinXsys wall s", "SPHinXsys loop s",
                        "ratio ours/SPHinXsys", "ours CPU s", "SPHinXsys CPU s",
                        "CPU ratio", "ours period s", "SPHinXsys period s",
                        "ours amplitude kept", "SPHinXsys amplitude kept", "exit ours / SPHinXsys"],
                       rows)
            + (f"\n\nMedian ratio ours/SPHinXsys: {fmt(np.median(ratios))} (wall), "
               f"{fmt(np.median(cpu_ratios)) if cpu_ratios else '-'} (CPU) over {len(ratios)} round(s)."
               if ratios else ""))


def _pct(x, ref):
    if x is None:
        return None
    return f"{(x / ref - 1) * 100:+.1f} %"


def _isnum(x):
    return isinstance(x, (int, float)) and math.isfinite(x)


__all__ = ["run", "plate_metrics", "stored_series", "run_ours_plate", "fmt"]
