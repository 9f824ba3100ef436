"""``solidsph bench fracture``: the dynamic-fracture benchmarks against their references.

* **Crack branching plate** (`presets/crack_branching.py`) at each resolution and load:
  initiation time, branching time (first frame with two arms), tip speed over ``c_R``
  (plane strain, exact Rayleigh equation: maximum and median while running), time the
  crack reaches the right edge, the two arms' angles to the crack line, the share of
  ``G_f`` × crack length paid at insertion, and the final energy balance. References
  (benchmarks.md §9, second hand): initiation about 10 µs, branching 30–35 µs, tip speed
  below ``c_R`` (phase field: 0.5–0.6 ``c_R``), branch angle about 30°, arms at the right edge
  by 75–80 µs.
* **Kalthoff–Winkler** (`presets/kalthoff_winkler.py`): the crack angle 5–25 mm from the
  notch tip against about 70°.
* **Crack paths at two resolutions**: the symmetric mean distance between the final sets of
  cracked particles (reference positions) of each pair of resolutions of one case, in mm and
  in spacings of the coarser run.
* **Prescribed-speed crack** (`presets/prescribed_speed_crack.py`; mode II intersonic
  3000 m/s, supersonic 4500 and 6000 m/s; mode I at 6000 m/s and at ``√2 c_s``): Mach angles
  measured from one snapshot (`mach_case`) against ``asin(c_s / V)`` and ``asin(c_p / V)``;
  the states in the wedges against the exact piecewise-constant solution of the jump
  conditions (`solver.fracture.mach_solution`); the crack tip against ``V t``.
* **Stress-driven crack faces** (`crack_branching`, 1 MPa step, ``G_f = 0``;
  `stress_crack_face_case`): mirror symmetry about the pre-crack's line and the faces'
  ``σ_yy`` and odd–even amplitude over the load (issue 13 item 3, both faces alike).
* **Crack faces** (mode I at 6000 m/s, 1 MPa; `crack_face_case`, `face_measure`): the
  faces' traction ``max |σ_yy|`` on their first two rows, the odd–even amplitude normal to
  them and the symmetry error about the crack line, all over the pre-stress, where the
  exact faces are traction-free (issue 13 item 3: within 3 % at ``Δx = 0.25 mm``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from solver.benchmarks.common import (
    Report,
    figure,
    int_list_option,
    log,
    md_table,
    set_threads,
)


def _run_preset(name, overrides, frames=None, every_step=None):
    from solver import observers as O
    from solver import presets
    from solver.simulation import Callback, NumericalFailure, Simulation

    pr = presets.load(name)
    P = pr.resolve(overrides)
    sim = Simulation(pr.build(P))
    rows = []
    times = np.linspace(0.0, P["t_end"], frames or P["frames"])

    def rec(s):
        f = O.frame(s, fields=("crack", "crack_tip_distance", "crack_branches", "crack_length",
                               "fracture_dissipation", "ballistic_energy", "external_work"))
        f["probes"] = {k: fn(s) for k, fn in (s.scene.probes or {}).items()}
        rows.append(f)

    cbs = [Callback(fn=rec, times=times)]
    if every_step is not None:
        cbs.append(Callback(fn=every_step, every_steps=1))
    t0 = time.perf_counter()
    status = "complete"
    try:
        sim.run(P["t_end"], cbs)
    except NumericalFailure as e:
        status = f"failed: {e}"
    return sim, P, rows, time.perf_counter() - t0, status


def path_distance(A, B):
    """Symmetric mean nearest-neighbour distance between point sets ``A``, ``B`` (n, 3) (m)."""
    if len(A) == 0 or len(B) == 0:
        return math.nan

    def one(P, Q):
        d = np.empty(len(P))
        for i in range(0, len(P), 512):
            blk = P[i:i + 512]
            d[i:i + 512] = np.sqrt(((blk[:, None, :] - Q[None, :, :]) ** 2).sum(-1)).min(axis=1)
        return d.mean()

    return 0.5 * (one(A, B) + one(B, A))


def _arm_angles(X, x_branch, y_line, dx):
    """Mean angle (deg) to the crack line, seen from the branch point, of the cracked
    particles beyond it that lie more than two spacings above / below the crack line
    (the straight continuation, if any, is left out); nan for an arm without such points."""
    out = []
    for sign in (1.0, -1.0):
        off = sign * (X[:, 1] - y_line)
        s = (off > 2 * dx) & (X[:, 0] > x_branch)
        if np.count_nonzero(s) < 2:
            out.append(math.nan)
            continue
        out.append(float(np.degrees(np.arctan2(off[s], X[s, 0] - x_branch)).mean()))
    return out


def _arms_at_edge(sim, X):
    """How many separate cracks reach the plate's right, upper or lower edge: single-link
    clusters (2.5 Δx) of the cracked particles within 4 Δx of those edges, right half only
    (the pre-crack starts at the left edge). The references' pattern gives 2."""
    from solver.observers import _clusters

    dx = sim.ref.dx
    lo, hi = sim.X[:, :2].min(axis=0), sim.X[:, :2].max(axis=0)
    near = ((X[:, 0] > hi[0] - 4 * dx) | (X[:, 1] > hi[1] - 4 * dx) | (X[:, 1] < lo[1] + 4 * dx))
    near &= X[:, 0] > 0.5 * (lo[0] + hi[0])
    if not near.any():
        return 0
    return int(_clusters(X[near], 2.5 * dx).max()) + 1


def branching_case(resolution, traction=1e6, sigma_max=None, t_end=80e-6, frames=41,
                   cohesive=True, loading="step"):
    from solver import observers as O
    from solver.fracture import plane_wave_speeds

    ov = {"resolution": resolution, "traction": traction, "t_end": t_end, "frames": frames,
          "fracture.cohesive": cohesive, "loading": loading}
    if sigma_max is not None:
        ov["fracture.sigma_max"] = sigma_max
    sim, P, rows, wall, status = _run_preset("crack_branching", ov)
    cR = plane_wave_speeds(P["material.youngs_modulus"], P["material.poisson_ratio"],
                           P["material.density"], "strain")[2]
    t = np.array([r["time"] for r in rows])
    d = np.array([r["crack_tip_distance"] for r in rows])
    br = np.array([r["crack_branches"] for r in rows])
    n = np.array([int(np.count_nonzero(r["crack"])) for r in rows])
    v = O.tip_speed(t, d)
    dx = sim.ref.dx
    started = n > 0
    i0 = int(np.argmax(started)) if started.any() else None
    ib = int(np.argmax(br >= 2)) if (br >= 2).any() else None
    edge = d >= 0.05 - 2 * dx
    ie = int(np.argmax(edge)) if edge.any() else None
    running = np.isfinite(v) & started & ~edge
    X = sim.X[np.nonzero(sim.crack)[0]]
    origin = O.crack_origin(sim)
    arms = [math.nan, math.nan]
    if ib is not None:
        off = np.abs(X[:, 1] - origin[1]) > 2 * dx
        if off.any():  # branch point: where the first particle off the line sits, 2 dx back
            xb = X[off, 0].min() - 2 * dx
            arms = _arm_angles(X, xb, origin[1], dx)
    Gf = P["fracture.fracture_energy"]
    last = rows[-1]
    return dict(case="crack_branching", resolution=resolution, dx_mm=dx * 1e3, traction=traction,
                cohesive=cohesive, loading=loading,
                sigma_max=P["fracture.sigma_max"], sigma_c=sim.crack_threshold, particles=sim.n,
                steps=sim.step_count, wall_s=wall, status=status, cR=cR,
                initiation_us=None if i0 is None else t[i0] * 1e6,
                branching_us=None if ib is None else t[ib] * 1e6,
                edge_us=None if ie is None else t[ie] * 1e6,
                v_max_over_cR=float(np.nanmax(v[running]) / cR) if running.any() else math.nan,
                v_median_over_cR=float(np.nanmedian(v[running]) / cR) if running.any() else math.nan,
                arm_angles_deg=arms, cracked=int(n[-1]), arms_at_edge=_arms_at_edge(sim, X),
                dissipation_share=(last["fracture_dissipation"] / (Gf * last["crack_length"])
                                   if Gf > 0 and last["crack_length"] > 0 else math.nan),
                energy_residual=(last["ballistic_energy"] + last["fracture_dissipation"]
                                 - last["external_work"]) / max(last["external_work"], 1e-300),
                t=t, tip=d, speed=v, branches=br, crackX=X)


def kalthoff_case(resolution, t_end=80e-6, frames=41, cohesive=True):
    from solver import observers as O

    sim, P, rows, wall, status = _run_preset("kalthoff_winkler",
                                             {"resolution": resolution, "t_end": t_end,
                                              "frames": frames, "fracture.cohesive": cohesive})
    ang = [r["probes"].get("crack_angle", math.nan) for r in rows]
    t = np.array([r["time"] for r in rows])
    n = np.array([int(np.count_nonzero(r["crack"])) for r in rows])
    i0 = int(np.argmax(n > 0)) if (n > 0).any() else None
    return dict(case="kalthoff_winkler", resolution=resolution, dx_mm=sim.ref.dx * 1e3,
                cohesive=cohesive,
                sigma_c=sim.crack_threshold, particles=sim.n, steps=sim.step_count, wall_s=wall,
                status=status, initiation_us=None if i0 is None else t[i0] * 1e6,
                angle_deg=float(ang[-1]), cracked=int(n[-1]), t=t, angle=np.array(ang),
                crackX=sim.X[np.nonzero(sim.crack)[0]], mainX=sim.X[O.main_crack(sim)])


def _front_angle(sim, field, rows):
    """Angle (deg) to the crack line of the front where ``field`` peaks on each row
    (``rows``: heights in spacings above the crack), searched within ``4y`` behind the tip;
    a line ``x = a − b y`` fitted through the peaks gives ``α = atan(1/b)``; ``y`` is each
    row's height above the crack line."""
    X = sim.X
    dx = sim.ref.dx
    pc = sim.fracture.prescribed
    y0 = pc.start[1]
    tip = min(pc.speed * sim.t, pc.length)
    # row k: the k-th particle row above the crack line (a line between two rows puts the
    # first half a spacing up, a line through a row the first a spacing up)
    first = X[X[:, 1] > y0 + 1e-9 * dx, 1].min() - y0
    xs, ys = [], []
    for k in rows:
        y = first + (k - 1) * dx
        sel = (np.abs(X[:, 1] - (y0 + y)) < 0.25 * dx) & (X[:, 0] < tip) & (X[:, 0] > tip - 4 * y)
        if np.count_nonzero(sel) < 5:
            continue
        j = int(np.argmax(field[sel]))
        xs.append(X[sel, 0][j])
        ys.append(y)
    if len(xs) < 4:
        return math.nan
    b = np.polyfit(ys, xs, 1)[0]
    return math.degrees(math.atan2(1.0, -b))


def mach_case(resolution, speed=3000.0, t_end=None, mode="II"):
    """Mach angles and wedge states of the prescribed crack (module docstring), from one
    snapshot. Angles on rows ``resolution/12 .. resolution/4`` spacings above the crack
    (8–25 mm), each front the line fitted through the per-row peaks behind the tip: the S
    front of an intersonic crack is the ridge of the normal velocity ``v_y`` (it lies on the
    front, while the rotation rate has lobes of both signs there), of a supersonic crack the
    ridge of the rotation rate on rows 4–8 mm up; the P front that of the compression rate
    ``−(∂v_x/∂x + ∂v_y/∂y)`` (reported in mode II only). States: `solver.observers.mach_states` against the exact
    piecewise-constant solution (`solver.fracture.mach_solution`) where one exists
    (supersonic ``V``; mode I at ``√2 c_s``): worst relative error of the region means
    (``v_error`` over the largest exact ``|v|``, ``sigma_error`` over the pre-stress) and
    the largest RMS spread ``v_spread`` round the exact state. Where none exists (mode II,
    intersonic) ``wedge_cv`` is the coefficient of variation of ``v_x`` behind the S front
    (3 spacings from the crack and from the front, 10 mm from the crack start, 3 mm behind
    the tip), for the record."""
    from solver import presets
    from solver.observers import mach_states
    from solver.simulation import Simulation

    pr = presets.load("prescribed_speed_crack")
    t_end = t_end if t_end is not None else min(18e-6, 0.07 / speed)
    P = pr.resolve({"resolution": resolution, "crack_speed": speed, "t_end": t_end, "mode": mode})
    sim = Simulation(pr.build(P))
    t0 = time.perf_counter()
    sim.run(t_end)
    wall = time.perf_counter() - t0
    G = sim.velocity_gradient()
    rows = range(max(2, resolution // 12), max(6, resolution // 4))
    cs = math.sqrt(sim.material.mu / sim.material.rho)
    cp = sim.cp
    if speed > cp:
        # supersonic: the S front is the ridge of the rotation rate |∂v_y/∂x − ∂v_x/∂y| (the P
        # front carries none), on rows 4–8 mm above the crack, where the fronts lie outside
        # the start's circle c_p t (further up the v_y ridge follows the start's waves:
        # 29.9 deg against 22.9 at 6000 m/s)
        near = range(max(2, resolution // 25), max(6, resolution // 12))
        s_angle = _front_angle(sim, np.abs(G[:, 1, 0] - G[:, 0, 1]), near)
    else:
        s_angle = _front_angle(sim, sim.v[:, 1], rows)
    p_angle = _front_angle(sim, -(G[:, 0, 0] + G[:, 1, 1]), rows)
    dx = sim.ref.dx
    pc = sim.fracture.prescribed
    tip = min(speed * t_end, pc.length)
    y = sim.X[:, 1] - pc.start[1]
    x = sim.X[:, 0]
    tau = P["prestress"]
    S0 = np.array([[0.0, tau], [tau, 0.0]]) if mode == "II" else np.array([[0.0, 0.0], [0.0, tau]])
    # intersonic: the start's P waves overtake the tip, so the wedge is measured outside the
    # start's shear circle only (a looser check, marked in the table)
    st = mach_states(sim, S0, start_speed=None if speed > cp else cs)
    wedge = math.nan
    if st is None and speed > cs:
        cot = 1.0 / math.tan(math.asin(cs / speed))
        inside = ((y > 3 * dx) & (x > 0.01) & (x < tip - 0.003)
                  & (x < tip - y * cot - 3 * dx / math.sin(math.asin(cs / speed))))
        if np.count_nonzero(inside) > 10:
            vx = sim.v[inside, 0]
            wedge = float(np.std(vx) / abs(np.mean(vx)))
    regions = [] if st is None else [
        dict(name=r["name"], n=r["n"], v=r["v"].tolist(), v_exact=r["v_exact"].tolist(),
             sigma=(r["sigma"] / tau).tolist(), sigma_exact=(r["sigma_exact"] / tau).tolist(),
             v_spread=r["v_spread"]) for r in st["regions"]]
    tips = sim.X[np.nonzero(sim.crack)[0], 0]
    return dict(case="prescribed_speed_crack", resolution=resolution, dx_mm=sim.ref.dx * 1e3,
                speed=speed, mode=mode, t_end=t_end, s_angle_deg=s_angle,
                s_exact_deg=math.degrees(math.asin(cs / speed)) if speed > cs else math.nan,
                p_angle_deg=p_angle if speed > cp and mode == "II" else math.nan,
                p_exact_deg=math.degrees(math.asin(cp / speed)) if speed > cp else math.nan,
                exact_states=st is not None,
                start_circle="-" if st is None else ("c_p t" if speed > cp else "c_s t"),
                v_error=math.nan if st is None else st["v_error"],
                sigma_error=math.nan if st is None else st["sigma_error"],
                v_spread=max((r["v_spread"] for r in regions if r["n"]), default=math.nan),
                n_min=min((r["n"] for r in regions), default=0), regions=regions,
                wedge_cv=wedge, field=(sim.X[:, :2].copy(), sim.v[:, 1].copy(), tip, pc.start[1]),
                wall_s=wall, tip_x_mm=float(tips.max() * 1e3) if tips.size else math.nan,
                tip_x_expected_mm=min(speed * t_end, 0.8 * 0.1) * 1e3)


def _fmt(x, nd=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{nd}g}"


#: Young's modulus, Poisson's ratio and density of `presets/prescribed_speed_crack.py`
_E, _NU, _RHO = 32e9, 0.2, 2450.0
#: mode I's intersonic speed with a piecewise-constant solution, sqrt(2) c_s (m s-1)
SQRT2_CS = math.sqrt(2.0 * _E / (2.0 * (1.0 + _NU)) / _RHO)
#: the prescribed-crack runs: intersonic mode II (fronts only), supersonic modes II and I,
#: and mode I at sqrt(2) c_s
MACH_SPEEDS = ((3000.0, "II"), (4500.0, "II"), (6000.0, "II"), (6000.0, "I"), ("sqrt2_cs", "I"))


HELP = "fracture benchmarks: branching plate, Kalthoff-Winkler, prescribed-speed Mach states"
OPTIONS = (
    int_list_option("--resolutions", "the plates' resolutions (default 100,200)"),
)


def from_args(args):
    kw = {}
    if args.resolutions is not None:
        kw["branching_resolutions"] = args.resolutions
        kw["kw_resolutions"] = args.resolutions
    return run(tiny=args.tiny, threads=args.threads, **kw)


def run(branching_resolutions=(100, 200), branching_loads=(1e6,), kw_resolutions=(100, 200),
        mach_resolutions=(100, 200, 400), mach_speeds=MACH_SPEEDS, sigma_max=(None, 1e6),
        cohesive=(True, False), tiny=False,
        threads=None):
    """``sigma_max``: strengths of the branching runs (None: the preset's, the slides'
    7.3485 MPa; 1e6: low enough that the G_f rule governs at every resolution).
    ``mach_speeds``: ``(V, mode)`` of the prescribed-crack runs, ``V`` in m s-1 or
    ``'sqrt2_cs'`` (mode I's intersonic piecewise-constant speed). ``cohesive``: the
    fracture-energy rules of the branching and Kalthoff-Winkler runs (True: the presets'
    default; False: the release alone, for comparison; the sigma_max = 1e6 rows run with
    the first only)."""
    nthreads = set_threads(threads)
    if tiny:
        branching_resolutions, kw_resolutions, mach_resolutions = (20, 40), (20,), (40,)
    t_b = 30e-6 if tiny else 80e-6
    cases = []
    rules = cohesive[:1] if tiny else cohesive
    for coh in rules:
        for sm in ((None,) if tiny else sigma_max):
            if sm is not None and coh != rules[0]:
                continue
            # the slides' ramp loading with the presets' rule and strength, the step otherwise
            for loading in (("step", "ramp") if coh == rules[0] and sm is None and not tiny
                            else ("step",)):
                for load in branching_loads:
                    for res in branching_resolutions:
                        log(f"fracture: crack_branching resolution {res}, {load / 1e6:g} MPa "
                            f"{loading}, sigma_max {sm}, cohesive {coh}")
                        cases.append(branching_case(res, load, sm, t_end=t_b,
                                                    frames=16 if tiny else 41, cohesive=coh,
                                                    loading=loading))
    for coh in rules:
        for res in kw_resolutions:
            log(f"fracture: kalthoff_winkler resolution {res}, cohesive {coh}")
            cases.append(kalthoff_case(res, t_end=20e-6 if tiny else 80e-6,
                                       frames=6 if tiny else 41, cohesive=coh))
    mach = []
    for res in mach_resolutions:
        for V, mode in mach_speeds:
            V = SQRT2_CS if V == "sqrt2_cs" else float(V)
            log(f"fracture: prescribed_speed_crack resolution {res}, V = {V:g} m/s, mode {mode}")
            mach.append(mach_case(res, V, t_end=6e-6 if tiny else None, mode=mode))
    faces = []
    for res in mach_resolutions:
        log(f"fracture: prescribed_speed_crack resolution {res}, mode I crack faces")
        faces.append(crack_face_case(res))
    stress_faces = []
    for res in mach_resolutions:
        log(f"fracture: crack_branching resolution {res}, G_f = 0, stress-driven crack faces")
        f = stress_crack_face_case(res, fracture_energy=0.0, t_end=36e-6, frames=6)
        f.pop("frames_out")
        stress_faces.append(f)
    # tables
    br = [c for c in cases if c["case"] == "crack_branching"]
    md = (f"{nthreads} numba threads. Plane strain; `c_R` from the exact Rayleigh equation. "
          "`sigma_c` = max(sigma_max, sqrt(E' G_f / (pi dx))) is the critical principal stress "
          "in use.\n\n### Crack branching plate (references: initiation ~10 us, branching 30-35 "
          "us, v < c_R with 0.5-0.6 c_R plateaus, branch angle ~30 deg, right edge by 75-80 us)\n\n")
    md += md_table(["cohesive", "loading", "load MPa", "dx mm", "particles", "sigma_max MPa", "sigma_c MPa",
                    "initiation us",
                    "branching us", "v_max/c_R", "v_median/c_R", "edge us", "arms at edges",
                    "arm angles deg",
                    "G_f share at insertion", "(B+D-W)/W", "wall s", "status"],
                   [[c["cohesive"], c["loading"], c["traction"] / 1e6, c["dx_mm"], c["particles"],
                     c["sigma_max"] / 1e6,
                     c["sigma_c"] / 1e6,
                     _fmt(c["initiation_us"]), _fmt(c["branching_us"]), _fmt(c["v_max_over_cR"]),
                     _fmt(c["v_median_over_cR"]), _fmt(c["edge_us"]), c["arms_at_edge"],
                     " / ".join(_fmt(a, 2) for a in c["arm_angles_deg"]),
                     _fmt(c["dissipation_share"]), _fmt(c["energy_residual"]), c["wall_s"],
                     c["status"][:40]] for c in br]) + "\n"
    kw = [c for c in cases if c["case"] == "kalthoff_winkler"]
    md += "\n### Kalthoff-Winkler (reference: about 70 deg)\n\n" + md_table(
        ["cohesive", "dx mm", "particles", "sigma_c GPa", "initiation us", "crack angle deg",
         "cracked", "wall s", "status"],
        [[c["cohesive"], c["dx_mm"], c["particles"], c["sigma_c"] / 1e9, _fmt(c["initiation_us"]),
          _fmt(c["angle_deg"]), c["cracked"], c["wall_s"], c["status"][:40]] for c in kw]) + "\n"
    paths = []
    for group in (br, kw):
        for i in range(len(group)):
            for j in range(i + 1, len(group)):
                a, b = group[i], group[j]
                if a["cohesive"] != b["cohesive"] or a["case"] == "crack_branching" and \
                        (a["traction"], a["sigma_max"], a["loading"]) != \
                        (b["traction"], b["sigma_max"], b["loading"]):
                    continue
                for what in ("crackX", "mainX"):
                    if what not in a:
                        continue
                    dist = path_distance(a[what], b[what])
                    paths.append(dict(case=a["case"] + (" (main crack)" if what == "mainX" else "")
                                      + (f", {a['loading']}" if "loading" in a else ""),
                                      cohesive=a["cohesive"],
                                      sigma_max=a.get("sigma_max", math.nan) / 1e6,
                                      dx_mm=(a["dx_mm"], b["dx_mm"]), distance_mm=dist * 1e3,
                                      in_coarse_dx=dist * 1e3 / max(a["dx_mm"], b["dx_mm"])))
    if paths:
        md += "\n### Crack paths at two resolutions (symmetric mean nearest distance)\n\n" + md_table(
            ["case", "cohesive", "sigma_max MPa", "dx mm", "distance mm", "in coarse dx"],
            [[p["case"], p["cohesive"], p["sigma_max"], " vs ".join(f"{x:g}" for x in p["dx_mm"]), p["distance_mm"],
              p["in_coarse_dx"]] for p in paths]) + "\n"
    md += ("\n### Prescribed-speed crack: Mach angles to the crack line (S: ridge of "
           "v_y when intersonic, of the rotation rate when supersonic; P: ridge of the "
           "compression rate, mode II; one snapshot) and the states in "
           "the wedges against the exact piecewise-constant solution (`v err`: worst region "
           "mean over the largest exact |v|; `sigma err`: over the pre-stress; `v spread`: "
           "RMS round the exact state; `n min`: particles in the smallest region; `outside`: "
           "the start's circle left out, c_s t for the intersonic crack, which lies inside its "
           "start's P circle). `v_x CV`: "
           "mode II intersonic, where no piecewise-constant solution exists\n\n" + md_table(
               ["dx mm", "mode", "V m/s", "outside", "S measured deg", "asin(c_s/V) deg", "P measured deg",
                "asin(c_p/V) deg", "v err", "sigma err", "v spread", "n min", "v_x CV",
                "tip x mm", "V t mm", "wall s"],
               [[m["dx_mm"], m["mode"], _fmt(m["speed"], 4), m["start_circle"], _fmt(m["s_angle_deg"]),
                 _fmt(m["s_exact_deg"]), _fmt(m["p_angle_deg"]), _fmt(m["p_exact_deg"]),
                 _fmt(m["v_error"], 2), _fmt(m["sigma_error"], 2), _fmt(m["v_spread"], 2),
                 m["n_min"], _fmt(m["wedge_cv"], 2), m["tip_x_mm"], m["tip_x_expected_mm"],
                 m["wall_s"]] for m in mach]) + "\n")
    md += ("\n### Prescribed-speed crack, mode I at 6000 m/s, 1 MPa: the crack faces (`face_measure`: "
           f"from the start's P circle to {TIP_WAKE} dx behind the tip; `max syy`: max abs syy on "
           "the face's first two rows over the pre-stress; `row 1`: their first row's mean; "
           "`odd-even`: normal to the face; `wake`: max |syy| on the first two rows in the "
           f"last {TIP_WAKE} dx; `symmetry`: max |sigma(y0+d) - sigma(y0-d)| over the pre-stress)"
           "\n\n" + md_table(
               ["dx mm", "max syy upper", "max syy lower", "row 1 upper", "row 1 lower",
                "odd-even upper", "odd-even lower", "wake upper", "wake lower", "symmetry",
                "sigma err", "v err", "wall s"],
               [[f["dx_mm"] if "dx_mm" in f else 100.0 / f["resolution"]]
                + [_fmt(f.get(k), 2) for k in ("traction_upper", "traction_lower",
                                                "traction_row1_upper", "traction_row1_lower",
                                                "odd_even_upper", "odd_even_lower", "wake_upper",
                                                "wake_lower", "symmetry", "sigma_error",
                                                "v_error")] + [f["wall_s"]] for f in faces]) + "\n")
    md += ("\n### Stress-driven crack faces (crack_branching, 1 MPa step, G_f = 0, to 36 us; "
           "`stress_crack_face_case`): `symmetry`: max |sigma - mirror| over the load; "
           "`cuts`: cut pairs whose mirror is intact; faces from the notch tip to "
           f"{TIP_WAKE} dx behind the tip, over the load; `face`: rows 1, 2 extrapolated to "
           "the face (issue 13: within 3 %)\n\n" + md_table(
               ["dx mm", "symmetry", "cuts", "max syy upper", "max syy lower", "max sxy upper",
                "row 1 upper", "face upper", "face lower", "odd-even upper", "odd-even lower",
                "tip mm", "CPU s"],
               [[f["dx_mm"], _fmt(f["sym_stress"], 2), f["sym_cuts"]]
                + [_fmt(f.get(k), 2) for k in ("traction_upper", "traction_lower", "shear_upper",
                                                "row1_upper", "face_upper", "face_lower",
                                                "odd_even_upper", "odd_even_lower",
                                                "tip_mm")] + [f["cpu_s"]] for f in stress_faces])
           + "\n")
    fig, ax = figure(1, 3, w=5.0, h=4.0)
    for c in br:
        lab = (f"{c['loading']}, dx {c['dx_mm']:.2g} mm, S {c['sigma_max'] / 1e6:.3g} MPa"
               + ("" if c["cohesive"] else ", no cohesive"))
        ax[0, 0].plot(c["t"] * 1e6, c["speed"] / c["cR"], label=lab)
    ax[0, 0].axhline(1.0, color="k", lw=0.8, ls="--")
    ax[0, 0].set_xlabel("t (us)")
    ax[0, 0].set_ylabel("tip speed / c_R")
    ax[0, 0].legend(fontsize=7)
    # the branching plates' paths, one panel each (the preset's right half)
    fb, axb = figure(len(br), 1, w=7.0, h=2.6) if br else (None, None)
    for i, c in enumerate(br):
        a = axb[i, 0]
        a.scatter(c["crackX"][:, 0] * 1e3, c["crackX"][:, 1] * 1e3, s=3)
        a.set_xlim(45, 100)
        a.set_ylim(0, 40)
        a.set_aspect("equal")
        a.set_title(f"crack_branching, {c['traction'] / 1e6:g} MPa {c['loading']}, dx {c['dx_mm']:.2g} mm, "
                    f"S {c['sigma_max'] / 1e6:.3g} MPa, cohesive {c['cohesive']}", fontsize=8)
    ax[0, 1].axis("off")
    for c in kw:
        ax[0, 2].scatter(c["crackX"][:, 0] * 1e3, c["crackX"][:, 1] * 1e3, s=4,
                         label=f"dx {c['dx_mm']:.2g} mm" + ("" if c["cohesive"] else ", no cohesive"))
    ax[0, 2].plot([0, 50], [25, 25], "k-", lw=1)
    ax[0, 2].plot([50, 50 + 40 * math.cos(math.radians(70))], [25, 25 + 40 * math.sin(math.radians(70))],
                  "k--", lw=0.8, label="70 deg")
    ax[0, 2].set_title("kalthoff_winkler: cracked particles")
    ax[0, 2].set_aspect("equal")
    ax[0, 2].legend(fontsize=7)
    figs = {"fracture.png": fig}
    if fb is not None:
        figs["fracture_branching.png"] = fb
    inter = [m for m in mach if m["speed"] == 3000.0 and m["mode"] == "II"]
    if inter:
        m = inter[-1]
        X, vy, tip, y0 = m["field"]
        f2, a2 = figure(1, 1, w=8.0, h=4.5)
        lim = float(np.percentile(np.abs(vy), 99)) or 1.0
        sc = a2[0, 0].scatter(X[:, 0] * 1e3, X[:, 1] * 1e3, c=vy, s=2, cmap="RdBu_r", vmin=-lim, vmax=lim)
        f2.colorbar(sc, ax=a2[0, 0], label="v_y (m/s)")
        al = math.radians(m["s_exact_deg"])
        for sg in (1, -1):
            a2[0, 0].plot([tip * 1e3, (tip - 0.025 / math.tan(al)) * 1e3], [y0 * 1e3, (y0 + sg * 0.025) * 1e3],
                          "k--", lw=0.8)
        a2[0, 0].set_title(f"prescribed_speed_crack, mode II, V = {m['speed']:g} m/s, dx = {m['dx_mm']:g} mm: "
                           f"v_y; dashed: asin(c_s/V) = {m['s_exact_deg']:.1f} deg", fontsize=8)
        a2[0, 0].set_aspect("equal")
        figs["fracture_mach.png"] = f2
    strip = lambda c: {k: v for k, v in c.items() if k not in ("crackX", "mainX", "field")}  # noqa: E731
    data = dict(cases=[strip(c) for c in cases], paths=paths, mach=[strip(m) for m in mach], faces=faces,
                stress_faces=stress_faces,
                threads=nthreads)
    return Report("fracture", md, data, figs)



#: spacings behind the tip the face measure leaves out: the cut's release rings along the
#: face with a wavelength of about 8 Δx, decaying to 1 % of the pre-stress by 20 Δx behind
#: the tip at every Δx measured (a wake of fixed length in spacings, so it shrinks with Δx)
TIP_WAKE = 20


def face_measure(sim, prestress, band=8, wake=TIP_WAKE, normal_rows=4):
    """Crack-face quality of a mode I prescribed-speed crack (issue 13, item 3), one snapshot.

    The window: the particles with ``x`` between the start's P circle (``c_p t + 2 Δx``)
    and ``wake`` spacings behind the tip, where the exact solution beside the face is
    uniform and traction-free (`solver.fracture.mach_solution`, region III). Each face is
    found from the cut pairs: its first row is the row of the cut pairs' endpoints nearest
    the crack line on that side. ``p``: the pre-stress (Pa); Cauchy stress
    (`solver.observers.cauchy_stress`). Returns a dict (None before the window opens):

    * ``traction_upper``, ``traction_lower``: ``max |σ_yy| / p`` on the face's first two rows;
    * ``traction_row1_upper/lower``: the mean ``σ_yy / p`` of the first row;
    * ``odd_even_upper/lower``: ``max |σ_k − 2σ_{k+1} + σ_{k+2}| / 4p`` of ``σ_yy`` over the
      face's first ``normal_rows`` rows ``k``, column by column (a ``±A`` oscillation normal
      to the face gives ``A``, a smooth profile ``O(Δx²)``; four rows keep the S front,
      ``2.4 y`` behind the tip at 6000 m/s, out of the window);
    * ``wake_upper/lower``: ``max |σ_yy| / p`` on the first two rows from ``wake`` to 2
      spacings behind the tip (the release's ringing, left out of the above);
    * ``symmetry``: ``max |σ(x, y₀ + d) − σ(x, y₀ − d)| / p`` over ``σ_xx``, ``σ_yy`` and the
      mirrored particle pairs of the window within ``band`` spacings of the plate's
      mid-line ``y₀`` (mode I is symmetric about it), and ``symmetry_vy``:
      ``max |v_y(+) + v_y(−)|`` over ``max |v_y|`` there;
    * ``rows_upper``, ``rows_lower``: the first face rows' distances from ``y₀`` in ``Δx``.
    """
    from solver.observers import cauchy_stress

    pc = sim.fracture.prescribed
    dx = sim.ref.dx
    X = sim.X[:, :2]
    y_mid = 0.5 * (X[:, 1].min() + X[:, 1].max())
    tip = pc.start[0] + min(pc.speed * sim.t, pc.length)
    x_lo = pc.start[0] + sim.cp * sim.t + 2 * dx
    x_hi = tip - wake * dx
    if x_hi <= x_lo:
        return None
    syy = cauchy_stress(sim)[:, 1, 1] / prestress
    sxx = cauchy_stress(sim)[:, 0, 0] / prestress
    cs = sim.cracks
    k = np.nonzero(cs.cut)[0]
    a, b = cs.owner[k], sim.ref.nbr[k]
    a, b = a[b < sim.n], b[b < sim.n]
    inwin = (X[a, 0] > x_lo) & (X[a, 0] < x_hi)
    if not inwin.any():
        return None
    first = {"upper": (np.maximum(X[a, 1], X[b, 1])[inwin].min(), 1.0),
             "lower": (np.minimum(X[a, 1], X[b, 1])[inwin].max(), -1.0)}
    col = (X[:, 0] > x_lo) & (X[:, 0] < x_hi)
    wake_col = (X[:, 0] >= x_hi) & (X[:, 0] < tip - 2 * dx)
    ix = np.rint(X[:, 0] / dx).astype(np.int64)
    out = dict(dx_mm=dx * 1e3, t_us=sim.t * 1e6, window_mm=(x_lo * 1e3, x_hi * 1e3),
               rows_upper=(first["upper"][0] - y_mid) / dx,
               rows_lower=(y_mid - first["lower"][0]) / dx)
    for name, (y1, sgn) in first.items():
        on_row = [np.abs(X[:, 1] - (y1 + sgn * r * dx)) < 0.25 * dx for r in range(band)]
        rows = [dict(zip(ix[col & m], syy[col & m], strict=True)) for m in on_row[:normal_rows]]
        out[f"traction_{name}"] = float(max(np.abs(syy[col & (on_row[0] | on_row[1])])))
        out[f"traction_row1_{name}"] = float(np.mean(syy[col & on_row[0]]))
        w = wake_col & (on_row[0] | on_row[1])
        out[f"wake_{name}"] = float(np.abs(syy[w]).max()) if w.any() else math.nan
        cols = sorted(set(rows[0]).intersection(*rows[1:]))
        s = np.array([[r[c] for r in rows] for c in cols])
        out[f"odd_even_{name}"] = float(np.abs(s[:, :-2] - 2 * s[:, 1:-1] + s[:, 2:]).max() / 4)
    # mirror pairs about the mid-line: (column, 2 (y − y₀)/Δx) and (column, −that)
    near = np.nonzero(col & (np.abs(X[:, 1] - y_mid) < (band + 0.5) * dx))[0]
    iy = np.rint(2 * (X[near, 1] - y_mid) / dx).astype(np.int64)
    key = {(int(i), int(j)): p for p, i, j in zip(near, ix[near], iy, strict=True)}
    pairs = np.array([(p, key[(i, -j)]) for (i, j), p in key.items() if j > 0 and (i, -j) in key])
    out["symmetry"] = out["symmetry_vy"] = math.nan
    if pairs.size:
        u, w = pairs[:, 0], pairs[:, 1]
        out["symmetry"] = float(max(np.abs(sxx[u] - sxx[w]).max(), np.abs(syy[u] - syy[w]).max()))
        vy = sim.v[:, 1]
        out["symmetry_vy"] = float(np.abs(vy[u] + vy[w]).max() / max(np.abs(vy[near]).max(), 1e-300))
    return out


def crack_face_case(resolution, speed=6000.0, prestress=1e6, t_end=None):
    """Run the mode I prescribed-speed crack (`presets/prescribed_speed_crack.py`) at
    ``resolution`` (particles across 100 mm) and measure its faces (`face_measure`) and the
    wedge states (`solver.observers.mach_states`: ``sigma_error`` over the pre-stress,
    ``v_error``) at ``t_end`` (default ``0.07 m / V``, as `mach_case`)."""
    from solver import presets
    from solver.observers import mach_states
    from solver.simulation import Simulation

    pr = presets.load("prescribed_speed_crack")
    t_end = t_end if t_end is not None else min(18e-6, 0.07 / speed)
    P = pr.resolve({"resolution": resolution, "crack_speed": speed, "t_end": t_end, "mode": "I",
                    "prestress": prestress})
    sim = Simulation(pr.build(P))
    t0 = time.perf_counter()
    sim.run(t_end)
    out = face_measure(sim, prestress) or {}
    st = mach_states(sim, np.array([[0.0, 0.0], [0.0, prestress]]))
    out.update(resolution=resolution, speed=speed, wall_s=time.perf_counter() - t0,
               sigma_error=math.nan if st is None else st["sigma_error"],
               v_error=math.nan if st is None else st["v_error"])
    return out


# ----------------------------------------------------------------------------- stress-driven faces
def mirror_index(X, y0, dx):
    """Index of each particle's mirror image about the line ``y = y0`` (−1 where none):
    particles on a lattice, matched by column and ``2 (y − y0) / Δx`` rounded."""
    ix = np.rint(X[:, 0] / (0.5 * dx)).astype(np.int64)
    iy = np.rint(2.0 * (X[:, 1] - y0) / dx).astype(np.int64)
    key = {(int(i), int(j)): p for p, (i, j) in enumerate(zip(ix, iy, strict=True))}
    return np.array([key.get((int(i), -int(j)), -1) for i, j in zip(ix, iy, strict=True)], np.int64)


def symmetry_measure(sim, y0, load, mirror=None):
    """Mirror symmetry of a mode I state about ``y = y0`` (the plate's mid-line).

    ``stress``: ``max |σ_xx(m) − σ_xx|, |σ_yy(m) − σ_yy|, |σ_xy(m) + σ_xy|`` over every
    particle and its mirror ``m``, over ``load`` (Pa); ``v_y``: ``max |v_y(m) + v_y|`` (and
    ``|v_x(m) − v_x|``) over ``max |v|``; ``cuts``: the number of cut pairs whose mirror
    image is not cut (the crack's connectivity mirrored); ``flags``: cracked particles
    whose mirror image is neither cracked nor a face mate (`CrackState.face_mate`).
    """
    from solver.observers import cauchy_stress

    m = mirror_index(sim.X, y0, sim.ref.dx) if mirror is None else mirror
    ok = m >= 0
    s = cauchy_stress(sim)
    i, j = np.nonzero(ok)[0], m[ok]
    stress = max(np.abs(s[i, 0, 0] - s[j, 0, 0]).max(), np.abs(s[i, 1, 1] - s[j, 1, 1]).max(),
                 np.abs(s[i, 0, 1] + s[j, 0, 1]).max()) / load
    v = sim.v
    vmax = max(float(np.abs(v).max()), 1e-300)
    vel = max(np.abs(v[i, 1] + v[j, 1]).max(), np.abs(v[i, 0] - v[j, 0]).max()) / vmax
    cs = sim.cracks
    k = np.nonzero(cs.cut)[0]
    a, b = cs.owner[k], sim.ref.nbr[k]
    real = b < sim.n
    cut = {(int(p), int(q)) for p, q in zip(a[real], b[real], strict=True)}
    bad = sum(1 for p, q in cut if m[p] < 0 or m[q] < 0 or (int(m[p]), int(m[q])) not in cut)
    face = (cs.crack != 0) | (cs.face_mate >= 0) if hasattr(cs, "face_mate") else cs.crack != 0
    c = np.nonzero(cs.crack)[0]
    flags = int(sum(1 for p in c if m[p] < 0 or not face[m[p]]))
    return dict(stress=float(stress), v=float(vel), cuts=int(bad), flags=flags)


def line_face_measure(sim, y0, x_start, load, wake=TIP_WAKE, normal_rows=4, mirror=None):
    """Crack-face quality of a crack grown along ``y = y0`` (between two particle rows) from
    ``x_start`` (the notch tip), one snapshot.

    A column is open where the pair from its first row above the line to its mirror below
    is cut; the open columns from ``x_start`` on, contiguous, end at the tip ``x_tip``. The
    window: ``x_start + 2 Δx < x < x_tip − wake Δx``. Over it, on each face (rows ``k =
    1, 2, …`` at ``y0 ± (k − ½) Δx``): ``traction_*`` ``max |σ_yy|`` and ``shear_*``
    ``max |σ_xy|`` on rows 1–2, ``row1_*`` the mean ``σ_yy`` of row 1, ``face_*`` ``max
    |1.5 σ_1 − 0.5 σ_2|`` of ``σ_yy`` (rows 1, 2 extrapolated to the face, ``Δx/2`` beyond row
    1: the traction the face carries, free of the field's own gradient), ``odd_even_*``
    ``max |σ_k − 2σ_{k+1} + σ_{k+2}| / 4`` of ``σ_yy`` over rows 1–``normal_rows``, column by
    column; all over ``load`` (Pa). Returns None while the window is empty.
    """
    from solver.observers import cauchy_stress

    dx = sim.ref.dx
    X = sim.X
    m = mirror_index(X, y0, dx) if mirror is None else mirror
    row1 = np.nonzero(np.abs(X[:, 1] - (y0 + 0.5 * dx)) < 0.25 * dx)[0]
    row1 = row1[np.argsort(X[row1, 0])]
    cs = sim.cracks
    ref = sim.ref
    open_x = []
    for a in row1:
        b = m[a]
        if b < 0:
            continue
        lo, hi = ref.indptr[a], ref.indptr[a + 1]
        k = lo + np.searchsorted(ref.nbr[lo:hi], b)
        if k < hi and ref.nbr[k] == b and cs.cut[k]:
            open_x.append(X[a, 0])
    open_x = np.array(open_x)
    run = open_x[open_x > x_start]
    if run.size == 0:
        return None
    gaps = np.nonzero(np.diff(run) > 1.5 * dx)[0]
    x_tip = run[gaps[0]] if gaps.size else run[-1]
    x_lo, x_hi = x_start + 2 * dx, x_tip - wake * dx
    if x_hi <= x_lo:
        return None
    s = cauchy_stress(sim)
    syy, sxy = s[:, 1, 1] / load, s[:, 0, 1] / load
    ix = np.rint(X[:, 0] / dx - 0.5).astype(np.int64)
    col = (X[:, 0] > x_lo) & (X[:, 0] < x_hi) & np.isin(np.round(X[:, 0] / dx, 6),
                                                         np.round(open_x / dx, 6))
    out = dict(dx_mm=dx * 1e3, t_us=sim.t * 1e6, tip_mm=x_tip * 1e3, window_mm=(x_lo * 1e3, x_hi * 1e3))
    for name, sgn in (("upper", 1.0), ("lower", -1.0)):
        on = [col & (np.abs(X[:, 1] - (y0 + sgn * (r + 0.5) * dx)) < 0.25 * dx)
              for r in range(normal_rows)]
        r12 = on[0] | on[1]
        out[f"traction_{name}"] = float(np.abs(syy[r12]).max())
        out[f"shear_{name}"] = float(np.abs(sxy[r12]).max())
        out[f"row1_{name}"] = float(np.mean(syy[on[0]]))
        rows = [dict(zip(ix[o], syy[o], strict=True)) for o in on]
        cols = sorted(set(rows[0]).intersection(*rows[1:]))
        S = np.array([[r[c] for r in rows] for c in cols])
        # the face itself lies Δx/2 beyond row 1: rows 1 and 2 extrapolated linearly to it
        out[f"face_{name}"] = float(np.abs(1.5 * S[:, 0] - 0.5 * S[:, 1]).max())
        out[f"odd_even_{name}"] = float(np.abs(S[:, :-2] - 2 * S[:, 1:-1] + S[:, 2:]).max() / 4)
    return out


FACE_KEYS = ("traction", "shear", "odd_even", "face")


def stress_crack_face_case(resolution, traction=1e6, t_end=36e-6, frames=10, sigma_max=None,
                           fracture_energy=None, cohesive=None, wake=TIP_WAKE, guided=False,
                           release=0.0, release_shape="linear", compatible=None):
    """The crack faces of a crack the principal-stress criterion grows (issue 13 item 3).

    `presets/crack_branching.py` (its pre-crack between two rows on the mid-line ``y0``; a
    step traction on the long edges, mode I: mirror-symmetric about ``y0``) up to
    ``t_end`` (default 36 µs, before the arms leave the line at 1 MPa at Δx = 1 mm); with
    ``guided`` only the two rows beside the line may crack (a straight crack, for a long
    face; the criterion still decides when). ``release``, ``release_shape``: the gradual
    release of the cut pairs (`solver.fracture.crack.release_step`; 0: at once);
    ``compatible``: the incompatible ``F`` reset at each insertion
    (`solver.fracture.crack.make_compatible`): None (the default, ``COMPATIBLE``: the normal
    column), False (``F`` kept), True (the normal column) or "full" (all of ``F``, §6.3's
    rule). At ``frames`` times
    `symmetry_measure` and `line_face_measure` (over the traction); the maxima over the
    frames are returned (``sym_stress``, ``sym_v``, ``sym_cuts``, ``sym_flags``, and for each
    face ``traction_*``, ``shear_*``, ``odd_even_*``, ``face_*``, ``row1_*`` the largest in
    magnitude),
    with the last frame's tip (mm) and the frames' rows (``frames_out``).
    """
    from solver import presets
    from solver.simulation import Callback, Simulation

    pr = presets.load("crack_branching")
    ov = {"resolution": resolution, "traction": traction, "t_end": t_end}
    for k, v in (("fracture.sigma_max", sigma_max), ("fracture.fracture_energy", fracture_energy),
                 ("fracture.cohesive", cohesive)):
        if v is not None:
            ov[k] = v
    P = pr.resolve(ov)
    scene = pr.build(P)
    y0 = 0.5 * (scene.X[:, 1].min() + scene.X[:, 1].max())
    if guided:
        import dataclasses

        scene.fracture = dataclasses.replace(
            scene.fracture, region=lambda X: np.abs(X[:, 1] - y0) < scene.dx)
    sim = Simulation(scene)
    sim.cracks.release = float(release)
    sim.cracks.release_shape = release_shape
    if compatible is not None:
        if compatible not in (True, False, "full"):
            raise ValueError(f"parameter 'compatible': value {compatible!r} is not allowed; "
                             "allowed: None, True, False, 'full'")
        sim.cracks.compatible = bool(compatible)
        sim.cracks.compatible_part = "full" if compatible == "full" else "normal"
    mirror = mirror_index(sim.X, y0, sim.ref.dx)
    x_start = 0.05
    rows = []

    def rec(s):
        r = dict(t_us=s.t * 1e6, **{f"sym_{k}": v for k, v in
                                    symmetry_measure(s, y0, traction, mirror).items()})
        f = line_face_measure(s, y0, x_start, traction, wake=wake, mirror=mirror)
        if f is not None:
            r.update(f)
        rows.append(r)

    t0 = time.process_time()
    sim.run(t_end, [Callback(fn=rec, times=np.linspace(t_end / frames, t_end, frames))])
    out = dict(resolution=resolution, dx_mm=sim.ref.dx * 1e3, traction=traction,
               sigma_c=sim.crack_threshold, cohesive=bool(sim.fracture.cohesive), guided=guided,
               G_f=float(sim.fracture.fracture_energy), cpu_s=time.process_time() - t0,
               release=float(release), release_shape=release_shape,
               compatible=(sim.cracks.compatible_part if sim.cracks.compatible else False),
               steps=sim.step_count, cracked=int(np.count_nonzero(sim.crack)),
               frames_out=rows, energies=sim.fracture_energies.tolist())
    for k in ("sym_stress", "sym_v", "sym_cuts", "sym_flags"):
        out[k] = max(r[k] for r in rows)
    faced = [r for r in rows if "traction_upper" in r]
    out["face_frames"] = len(faced)
    out["tip_mm"] = faced[-1]["tip_mm"] if faced else math.nan
    for side in ("upper", "lower"):
        for k in FACE_KEYS:
            out[f"{k}_{side}"] = max((r[f"{k}_{side}"] for r in faced), default=math.nan)
        out[f"row1_{side}"] = max((r[f"row1_{side}"] for r in faced), key=abs, default=math.nan)
    return out
