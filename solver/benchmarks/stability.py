"""``solidsph bench stability``: a stress suite with a pass/fail table.

Rows (coarse resolutions, seconds to a few minutes in all):

* largest stable CFL number by bisection, per stabilisation variant, on the swinging cube
  and the twisting column: stable = no `NumericalFailure` and the ballistic energy minus the
  external work non-increasing (sampled every step, tolerance 1e-9 of its initial value)
  over a fixed simulated time;
* near incompressibility ``ν = 0.45, 0.49, 0.499`` on the twisting column and the swinging
  cube, with and without ``stabilisation.j_dissipation``: no blow-up, and a pressure
  smoothness measure ``S = RMS_a(p_a − p̄_a) / (max p − min p)`` with ``p̄_a`` the plain mean
  over a's real neighbours (largest over the frames); a ±1 checkerboard on the same lattice
  gives the reference value quoted in the table;
* particles jittered by ±10 % and ±20 % of ``Δx`` (uniform, seeded): the swinging cube's
  stability and the observed order on the 2-D low-dispersion cube
  (`solver.analysis.rms_errors_against`, `observed_orders`);
* long runs: 20+ periods of the swinging cube, more than 1 s of the twisting column;
* fast spin: the spinning cube at increasing spin rates (angular projection on);
* a bar pulled in tension (prescribed end velocity, and a traction): no tensile
  instability, i.e. the smallest current distance between neighbours over ``Δx`` stays above
  0.5 (it starts at 1).

Each row records the ballistic energy history (JSON), the angular-momentum drift
``max_t |L(t) − L(0)| / Σ_a Ω_a |x_a||p_a|(0)`` (an invariant only for the free spinning
cube: mirror planes and fixed bases exert torques) and the minimum ``J``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from solver import observers as O
from solver.benchmarks.common import Report, figure, fmt, log, md_table, set_threads

ENERGY_TOL = 1e-9   # per-step monotonicity (reported)
BOUND_TOL = 1e-5    # B(t) - W(t) <= B(0) + BOUND_TOL max(B0, |W|): the pass criterion (W is a
#                     trapezoidal quadrature over the RK stages, exact only to about this)

VARIANTS = {
    "upwind + reconstruction": dict(kind="upwind", reconstruction=True, limiter=False),
    "upwind + reconstruction + limiter": dict(kind="upwind", reconstruction=True, limiter=True),
    "upwind, no reconstruction": dict(kind="upwind", reconstruction=False, limiter=False),
    "none (central)": dict(kind="none", reconstruction=True, limiter=False),
}


def _sim(preset, overrides, jitter=0.0, seed=0):
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load(preset)
    P = pr.resolve(overrides)
    scene = pr.build(P)
    if jitter:
        rng = np.random.default_rng(seed)
        d = rng.uniform(-jitter, jitter, scene.X.shape) * scene.dx
        if scene.dim == 2:
            d[:, 2] = 0.0
        scene.X = scene.X + d
    return Simulation(scene), P, pr


def _stab(d):
    return {f"stabilisation.{k}": v for k, v in d.items()}


def smoothness(sim, p=None):
    """``RMS(p − p̄) / (max p − min p)``, ``p̄`` the mean over the face neighbours (real
    particles nearer than 1.2 Δx in the reference configuration): about 0.05 for a smooth
    field at 4 particles across (one-sided means at the boundary), 1 for a checkerboard."""
    if p is None:
        p = O.pressure(sim)
    ref = sim.ref
    n = sim.n
    cnt = np.diff(ref.indptr)
    owner = np.repeat(np.arange(n), cnt)
    real = ref.nbr < n
    d = ref.Xall[ref.nbr] - ref.X[owner]
    near = real & (np.einsum("ki,ki->k", d, d) < (1.2 * ref.dx) ** 2)
    s = np.bincount(owner[near], weights=p[ref.nbr[near]], minlength=n)
    c = np.bincount(owner[near], minlength=n)
    has = c > 0
    pbar = np.where(has, s / np.maximum(c, 1), p)
    rng = float(p.max() - p.min())
    if rng <= 0 or not has.any():
        return 0.0
    return float(np.sqrt(np.mean((p - pbar)[has] ** 2)) / rng)


def checkerboard_reference(sim):
    """`smoothness` of a ±1 checkerboard on the scene's lattice (the value to stay far below)."""
    k = np.floor(sim.X / sim.ref.dx + 1e-9).astype(np.int64)
    return smoothness(sim, (-1.0) ** (k[:, : sim.dim].sum(axis=1)))


def min_pair_distance(sim):
    """Smallest current distance between real neighbours, over ``Δx``."""
    ref = sim.ref
    n = sim.n
    owner = np.repeat(np.arange(n), np.diff(ref.indptr))
    real = ref.nbr < n
    d = sim.x[owner[real]] - sim.x[ref.nbr[real]]
    return float(np.sqrt(np.einsum("ki,ki->k", d, d).min()) / ref.dx)


def run_case(sim, t_end, frames=20, extra=None, max_steps=200000):
    """Run with per-step energy sampling; returns the row's record (never raises)."""
    from solver.simulation import Callback, NumericalFailure

    B0 = O.ballistic_energy(sim)
    L0 = O.angular_momentum(sim)
    Lscale = float(np.sum(sim.volume * np.linalg.norm(sim.x, axis=1) * np.linalg.norm(sim.p, axis=1))) or 1.0
    rec = dict(t=[0.0], B=[B0], W=[0.0], minJ=[O.min_J(sim)], Ldrift=[0.0], extra=[], ok=True, failure=None)
    worst = {"inc": -math.inf, "excess": -math.inf, "W": 0.0}
    last = {"BW": B0}
    scale0 = abs(B0)
    if extra is not None:
        rec["extra"].append(extra(sim))

    def every(s):
        B = O.ballistic_energy(s)
        bw = B - s.external_work
        # relative to the initial energy, or to the energy so far for a body starting at rest
        scale = max(scale0, abs(B), abs(s.external_work), 1e-300)
        worst["inc"] = max(worst["inc"], (bw - last["BW"]) / scale)
        worst["excess"] = max(worst["excess"], bw - B0)
        worst["W"] = max(worst["W"], abs(s.external_work))
        last["BW"] = bw
        if s.step_count >= max_steps:
            return False

    def frame(s):
        rec["t"].append(s.t)
        rec["B"].append(O.ballistic_energy(s))
        rec["W"].append(s.external_work)
        rec["minJ"].append(O.min_J(s))
        rec["Ldrift"].append(float(np.linalg.norm(O.angular_momentum(s) - L0)) / Lscale)
        if extra is not None:
            rec["extra"].append(extra(s))

    t0 = time.perf_counter()
    try:
        sim.run(t_end, [Callback(every, every_steps=1),
                        Callback(frame, times=np.linspace(0, t_end, frames + 1)[1:])])
    except NumericalFailure as e:
        rec["ok"] = False
        rec["failure"] = str(e)
    except Exception as e:  # e.g. a variant that does not compile
        rec["ok"] = False
        rec["failure"] = f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
    rec["wall_s"] = time.perf_counter() - t0
    rec["steps"] = sim.step_count
    rec["t_reached"] = sim.t
    rec["max_energy_increase"] = worst["inc"] if math.isfinite(worst["inc"]) else None
    scale = max(abs(B0), worst["W"], 1e-300)
    rec["max_energy_excess"] = worst["excess"] / scale if math.isfinite(worst["excess"]) else None
    rec["monotone"] = rec["max_energy_increase"] is None or rec["max_energy_increase"] <= ENERGY_TOL
    # the stability certificate: B(t) - W(t) never above B(0) (the fully discrete RK2 is not
    # exactly monotone where the upwind dissipation is weak: see the per-step column)
    rec["energy_ok"] = rec["max_energy_excess"] is None or rec["max_energy_excess"] <= BOUND_TOL
    rec["B_end_over_B0"] = rec["B"][-1] / B0 if B0 else None
    rec["W_end"] = rec["W"][-1]
    rec["min_J"] = float(np.nanmin(rec["minJ"]))
    rec["L_drift"] = float(np.nanmax(rec["Ldrift"]))
    rec["particles"] = sim.n
    return rec


def _build_or_fail(preset, overrides, **kw):
    try:
        return _sim(preset, overrides, **kw), None
    except Exception as e:
        return None, f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"


def _stable_at(preset, overrides, cfl, t_end):
    built, why = _build_or_fail(preset, dict(overrides, cfl=min(cfl, 1.0)))
    if built is None:
        return False, {"ok": False, "failure": why}
    sim = built[0]
    if cfl > 1.0:
        # scenes accept cfl <= 1: beyond that, scale the solver's own CFL step
        base = sim.stable_dt
        sim.stable_dt = lambda: cfl * base()
    rec = run_case(sim, t_end, frames=10)
    # stable: no failure and B - W non-increasing at every step (the bound alone can hide a
    # mode growing from round-off for a few periods while the rest of the energy decays)
    return rec["ok"] and rec["energy_ok"] and rec["monotone"], rec


def bisect_cfl(preset, overrides, t_end, lo=0.05, hi=2.0, iters=6):
    """Largest stable CFL in ``[lo, hi]`` (None when even ``lo`` is not); the runs' records."""
    ok, rec = _stable_at(preset, overrides, hi, t_end)
    tried = [(hi, ok, rec)]
    if ok:
        return hi, tried
    ok, rec = _stable_at(preset, overrides, lo, t_end)
    tried.append((lo, ok, rec))
    if not ok:
        return None, tried
    a, b = lo, hi
    for _ in range(iters):
        m = 0.5 * (a + b)
        ok, rec = _stable_at(preset, overrides, m, t_end)
        tried.append((m, ok, rec))
        a, b = (m, b) if ok else (a, m)
    return a, tried



def _bisect(trial, lo, hi, iters):
    """Bisection of a stability edge: ``trial(x) -> (stable, record)`` at both ends, then
    ``iters`` halvings (midpoints rounded to 6 digits). Returns ``(lo, hi, runs)``, or
    ``(None, None, runs)`` when ``lo`` is not stable or ``hi`` not unstable."""
    runs = []
    for x in (lo, hi):
        runs.append(trial(x)[1])
    if not (runs[0]["stable"] and not runs[1]["stable"]):
        return None, None, runs
    for _ in range(iters):
        m = round(0.5 * (lo + hi), 6)
        ok, r = trial(m)
        runs.append(r)
        lo, hi = (m, hi) if ok else (lo, m)
    return lo, hi, runs


def plate_cfl_edge(resolution, lo, hi, t_end, iters=4, dt_scale=None, overrides=None):
    """Energy-stability edge of the oscillating plate in ``c_p Δt / (h λ_min)`` by bisection.

    The step is ``Δt = θ h λ_min / c_p`` with ``θ = cfl · dt_scale`` (`Simulation.stable_dt`):
    the run is at ``cfl = θ`` with the reference's ``dt_scale`` set to 1 when ``dt_scale`` is
    1.0 (``None``: the closure's own, so ``θ = cfl · dt_scale`` and the bounds are CFL
    numbers). Stable: no `NumericalFailure` and ``B(t) − W(t) ≤ B(0) + BOUND_TOL B(0)``
    after every step to ``t_end`` (s). Unlike `bisect_cfl` a per-step rise is allowed: the
    plate's RK2 start-up transient raises ``B`` by 1e-7–5e-6 of ``B(0)`` in its first steps at
    every CFL (0.3 included), while an unstable step raises it by O(1) within 0.03–0.1 s.

    Returns ``(stable, unstable, runs)``: the bracket (``θ`` or CFL) and one record per run
    (``theta``, ``dt_scale``, ``steps``, ``max_energy_excess``, ``B_end_over_B0``, ``ok``).
    Reference: docs/benchmarks.md, "Plate time step" (issue 16, item 1).
    """
    def trial(x):
        built, why = _build_or_fail("oscillating_plate",
                                    dict(overrides or {}, resolution=resolution, cfl=x))
        if built is None:
            return False, dict(cfl=x, theta=None, failure=why, ok=False, stable=False)
        sim = built[0]
        if dt_scale is not None:
            sim.ref.dt_scale = float(dt_scale)
        rec = run_case(sim, t_end, frames=4)
        stable = bool(rec["ok"] and rec["energy_ok"] and rec["B_end_over_B0"] < 1.0)
        return stable, dict(cfl=x, theta=x * sim.ref.dt_scale, dt_scale=sim.ref.dt_scale,
                            steps=rec["steps"], max_energy_excess=rec["max_energy_excess"],
                            B_end_over_B0=rec["B_end_over_B0"], ok=rec["ok"], stable=stable)

    return _bisect(trial, lo, hi, iters)


def theta_edge(preset, lo, hi, t_end, iters=5, overrides=None, noise=0.0, seed=0):
    """Energy-stability edge in ``θ = c_p Δt / (h λ_min)`` (the step with ``dt_scale`` folded
    in), by bisection; unlike `plate_cfl_edge` not capped at ``cfl <= 1``.

    Each trial runs at ``cfl = 1`` with the reference's ``dt_scale`` set to ``θ``, so
    ``Δt = θ h λ_min / c_p`` (`Simulation.stable_dt`) for any ``θ`` and any closure. Stable as
    in `plate_cfl_edge`: no `NumericalFailure`, ``B − W ≤ B(0)(1 + BOUND_TOL)`` after every
    step to ``t_end`` (s) and ``B(t_end) < B(0)``. ``noise`` > 0 adds to the initial velocity
    a uniform random field of that amplitude times the largest initial speed (seeded), so a
    scene with a smooth initial state (a mirror-bounded patch) excites its fastest modes from
    the start rather than from round-off.

    Parameters
    ----------
    preset : preset name; ``overrides`` its parameters (``cfl`` is set here).
    lo, hi : bracket in ``θ``; ``lo`` must be stable and ``hi`` unstable, else the bracket
        ``(None, None)`` comes back with the two runs.
    t_end : simulated time per trial (s); ``iters`` bisection steps.

    Returns
    -------
    ``(stable, unstable, runs)``: the final bracket in ``θ`` and one record per run
    (``theta``, ``dt_scale_closure`` the scene's own, ``cfl_equiv = θ / dt_scale_closure``,
    ``steps``, ``max_energy_excess``, ``B_end_over_B0``, ``ok``, ``stable``).
    Reference: docs/benchmarks.md, "Verlet edge against the upwind scale" (issue 16).
    """
    def trial(x):
        built, why = _build_or_fail(preset, dict(overrides or {}, cfl=1.0))
        if built is None:
            return False, dict(theta=x, failure=why, ok=False, stable=False)
        sim = built[0]
        own = float(sim.ref.dt_scale)
        if noise:
            rng = np.random.default_rng(seed)
            vmax = float(np.abs(sim.v).max()) or 1.0
            dv = rng.uniform(-1.0, 1.0, sim.v.shape) * noise * vmax
            if sim.dim == 2:
                dv[:, 2] = 0.0
            sim.p[:] = sim.p + sim.material.rho * dv
        sim.ref.dt_scale = float(x)
        rec = run_case(sim, t_end, frames=4)
        stable = bool(rec["ok"] and rec["energy_ok"] and rec["B_end_over_B0"] < 1.0)
        return stable, dict(theta=x, dt_scale_closure=own, cfl_equiv=x / own,
                            steps=rec["steps"], max_energy_excess=rec["max_energy_excess"],
                            B_end_over_B0=rec["B_end_over_B0"], ok=rec["ok"], stable=stable)

    return _bisect(trial, lo, hi, iters)


HELP = "stability stress tests: near incompressibility, jitter, long runs, fast spin, tension"
OPTIONS = ()


def from_args(args):
    return run(tiny=args.tiny, threads=args.threads)


def run(tiny=False, threads=None):
    nthreads = set_threads(threads)
    data = {"threads": nthreads, "energy_tolerance": ENERGY_TOL, "rows": []}

    def add(group, case, rec, passed, note="", **extra_cols):
        row = dict(group=group, case=case, passed=bool(passed), note=note, **extra_cols)
        row.update({k: rec.get(k) for k in ("ok", "failure", "energy_ok", "max_energy_increase", "W_end",
                                            "max_energy_excess", "monotone",
                                            "B_end_over_B0", "min_J", "L_drift", "steps", "t_reached",
                                            "wall_s", "particles")})
        row["history"] = {k: rec.get(k) for k in ("t", "B", "W", "minJ", "Ldrift", "extra")}
        data["rows"].append(row)
        log(f"stability: {group}: {case}: {'PASS' if passed else 'FAIL'} {note}")

    swing = {"resolution": 4 if tiny else 6, "velocity_amplitude": 10.0}
    column = {"resolution": 3 if tiny else 4}
    # ------------------------------------------------------------ CFL by bisection
    scenes = [("swinging_cube", swing, 0.02 if tiny else 0.1)] + ([] if tiny else [("twisting_column", column, 0.2)])
    variants = dict(list(VARIANTS.items())[:1]) if tiny else VARIANTS
    for preset, ov, t_end in scenes:
        for vname, st in variants.items():
            cfl, tried = bisect_cfl(preset, dict(ov, **_stab(st)), t_end, iters=1 if tiny else 6)
            best = [r for c, ok, r in tried if ok and c == cfl]
            rec = best[0] if best else tried[-1][2]
            note = ("stable at the top of the search range" if cfl == 2.0 else
                    ("unstable even at 0.05: " + str(tried[-1][2].get("failure") or "energy grows")
                     if cfl is None else f"bisection over {len(tried)} runs"))
            add("largest stable CFL", f"{preset} {ov['resolution']}, t = {t_end} s, {vname}",
                rec if "t" in rec else {}, cfl is not None, note, cfl=cfl,
                tried=[(c, ok) for c, ok, _ in tried])
    # ------------------------------------------------------------ near incompressibility
    nus = (0.499,) if tiny else (0.45, 0.49, 0.499)
    inc_scenes = ([] if tiny else [("twisting_column", column, 0.3)]) + [
        ("swinging_cube", swing, 0.01 if tiny else 0.1)]
    for preset, ov, t_end in inc_scenes:
        for nu in nus:
            for jd in (False, True):
                built, why = _build_or_fail(preset, dict(ov, **{"material.poisson_ratio": nu,
                                                                "stabilisation.j_dissipation": jd}))
                if built is None:
                    add("near incompressibility", f"{preset} nu={nu} J-diss={jd}", {}, False, why)
                    continue
                sim = built[0]
                cb = checkerboard_reference(sim)
                rec = run_case(sim, t_end, frames=10, extra=smoothness)
                S = float(np.nanmax(rec["extra"][1:])) if len(rec["extra"]) > 1 else None
                passed = rec["ok"] and rec["energy_ok"] and S is not None and S < 0.25 * cb
                add("near incompressibility", f"{preset} {ov['resolution']}, nu = {nu}, "
                    f"j_dissipation {'on' if jd else 'off'}, t = {t_end} s", rec, passed,
                    f"smoothness {fmt(S)} (checkerboard {fmt(cb)})", smoothness=S, checkerboard=cb)
    # ------------------------------------------------------------ jitter
    jit = (0.1,) if tiny else (0.1, 0.2)
    for j in jit:
        built, why = _build_or_fail("swinging_cube", swing, jitter=j)
        if built is None:
            add("jittered particles", f"swinging cube +-{j:.0%} dx", {}, False, why)
            continue
        rec = run_case(built[0], 0.02 if tiny else 0.3, frames=10)
        add("jittered particles", f"swinging_cube {swing['resolution']}, +-{j:.0%} dx, t = "
            f"{0.02 if tiny else 0.3} s", rec, rec["ok"] and rec["energy_ok"])
    data["jitter_orders"] = _jitter_orders(jit if tiny else (0.0,) + jit, [4, 8] if tiny else [8, 16, 32])
    # ------------------------------------------------------------ long runs
    longs = [("swinging_cube", swing, 0.05 if tiny else 0.7, "swinging cube, ~22 periods"),
             ("twisting_column", column, 0.05 if tiny else 1.2, "twisting column, 1.2 s (~3.3 periods)")]
    for preset, ov, t_end, label in longs:
        built, why = _build_or_fail(preset, ov)
        rec = run_case(built[0], t_end, frames=40) if built else {}
        add("long runs", f"{label}, resolution {ov['resolution']}, t = {t_end} s", rec,
            bool(rec) and rec["ok"] and rec["energy_ok"], why or "")
    # ------------------------------------------------------------ fast spin
    rates = (105.0,) if tiny else (105.0, 300.0, 600.0)
    for w in rates:
        for proj in ((True,) if tiny else (True, False)):
            built, why = _build_or_fail("spinning_cube", {"resolution": 4 if tiny else 6, "spin_rate": w,
                                                          "angular_projection": proj})
            rec = run_case(built[0], 0.02 if tiny else 0.1, frames=20) if built else {}
            add("fast spin", f"spinning_cube {4 if tiny else 6}, {w:g} rad/s (corner speed "
                f"{w * 0.5 * math.sqrt(2):.0f} m/s), projection {'on' if proj else 'off'}, "
                f"t = {0.02 if tiny else 0.1} s", rec, bool(rec) and rec["ok"] and rec["energy_ok"],
                why or "", L_invariant=True)
    # ------------------------------------------------------------ tension
    for kind in ("velocity", "traction"):
        sim = _tension_bar(kind, 2 if tiny else 4)
        rec = run_case(sim, 0.02 if tiny else 0.1, frames=20, extra=min_pair_distance)
        dmin = float(np.nanmin(rec["extra"])) if rec["extra"] else None
        strain = float(np.max(np.linalg.norm(sim.F, axis=(1, 2)) / math.sqrt(3) - 1.0)) if rec["ok"] else None
        add("tension bar", f"bar 4 x 1 x 1 m, dx = {1 / (2 if tiny else 4):g} m, pulled by a {kind}, "
            f"t = {0.02 if tiny else 0.1} s", rec, rec["ok"] and rec["energy_ok"] and dmin is not None and dmin > 0.5,
            f"min neighbour distance / dx {fmt(dmin)}", min_pair_distance=dmin, end_strain_measure=strain)
    return _report(data)


def _tension_bar(kind, res):
    from solver.materials import make_material
    from solver.reference import box_particles
    from solver.scene import Scene, TimeFunction, Traction, Velocity
    from solver.simulation import Simulation

    dx = 1.0 / res
    X, vol = box_particles([0, 0, 0], [4, 1, 1], dx, 3)
    mat = make_material("neo_hookean", 1100.0, 17e6, 0.45)
    bcs = [Velocity(region=lambda X: X[:, 0] < dx, name="base")]
    if kind == "velocity":  # 10 m/s after a 0.02 s ramp: ~20 % stretch at 0.1 s
        bcs.append(Velocity(region=lambda X: X[:, 0] > 4 - dx, value=(10.0, 0.0, 0.0),
                            time=TimeFunction([0.0, 0.02], [0.0, 1.0]), name="pull"))
    else:  # 3 MPa nominal traction ramped over 0.02 s (~18 % static stretch)
        bcs.append(Traction(point=(4, 0, 0), normal=(1, 0, 0), value=(3e6, 0, 0),
                            time=TimeFunction.ramp_hold(0.02), name="pull"))
    return Simulation(Scene(X, vol, dx, 3, mat, bcs, angular_projection=False))


def _jitter_orders(jitters, resolutions):
    """Observed orders of the 2-D low-dispersion cube with jittered particles."""
    from solver import presets
    from solver.analysis import observed_orders, rms_errors_against
    from solver.materials import lame

    pr = presets.load("low_dispersion_cube")
    out = []
    for j in jitters:
        errs = []
        for n in resolutions:
            sim, P, _ = _sim("low_dispersion_cube", {"resolution": n, "dim": 2, "mode_b": -1.0}, jitter=j, seed=n)
            _, mu = lame(P["material.youngs_modulus"], P["material.poisson_ratio"])
            omega = math.sqrt(2) * (math.pi / 2) * math.sqrt(mu / P["material.density"])
            try:
                r = rms_errors_against(sim, lambda X, t, P=P: pr.module.exact_solution(X, t, P), math.pi / omega, 21)
                errs.append((r["velocity"], r["stress"]))
            except Exception as e:
                errs.append((float("nan"), float("nan")))
                log(f"stability: jitter {j} resolution {n}: {e}")
        ev = [e[0] for e in errs]
        es = [e[1] for e in errs]
        out.append(dict(jitter=j, resolutions=list(resolutions), velocity_error=ev, stress_error=es,
                        velocity_order=list(observed_orders(resolutions, ev)),
                        stress_order=list(observed_orders(resolutions, es))))
        log(f"stability: jitter {j}: velocity orders {out[-1]['velocity_order']}, stress {out[-1]['stress_order']}")
    return out


def _report(data):
    rows = []
    for r in data["rows"]:
        extra = ""
        if r.get("cfl", "n/a") != "n/a" and "cfl" in r:
            extra = f"CFL {fmt(r['cfl'])}; "
        fail = f"; failure: {r['failure'][:120]}" if r.get("failure") else ""
        L = r.get("L_drift") if r.get("L_invariant") else "n/a"
        B = r.get("B_end_over_B0")
        if r["group"] == "tension bar" and r.get("W_end") is not None:
            B = f"B {fmt(r['history']['B'][-1])} J, W {fmt(r['W_end'])} J"
        rows.append([r["group"], r["case"], "PASS" if r["passed"] else "FAIL",
                     extra + (r.get("note") or "") + fail, B, r.get("max_energy_excess"),
                     r.get("max_energy_increase"), L, r.get("min_J"), r.get("steps")])
    md = ("Coarse resolutions; stable = no numerical failure and the ballistic energy B minus "
          "the external work W never above its initial value B0 (checked at every step, "
          f"tolerance {BOUND_TOL:g} of max(B0, |W|)); the largest per-step increase of B - W "
          "(relative to B0, or to the energy so far for the bar that starts at rest) is shown too: "
          "the fully discrete RK2 is not exactly monotone where the upwind dissipation is weak "
          "(rigid rotation, centrifugal stretching). CFL "
          "bisection over [0.05, 2] (scenes accept cfl <= 1, the default is 0.3; above 1 the "
          "solver's own CFL step is scaled); there stable also requires B - W non-increasing at "
          f"every step (per-step increase <= {ENERGY_TOL:g}). Angular-momentum drift "
          "max|L(t) - L(0)| / sum(vol |x| |p|)(0) is shown only for the free spinning cube "
          "(mirror planes and fixed bases exert torques elsewhere). Pressure smoothness S = "
          "RMS(p - face-neighbour mean) / (max p - min p), largest over 10 frames; pass: S below "
          "a quarter of a +-1 checkerboard's value on the same lattice. "
          f"{data['threads']} numba threads.\n\n"
          + md_table(["group", "case", "result", "details", "B(end)/B0",
                      "max (B - W - B0) / B0", "largest per-step increase of B - W",
                      "L drift", "min J", "steps"], rows))
    jrows = []
    for j in data["jitter_orders"]:
        jrows.append([f"+-{j['jitter']:.0%} dx", ", ".join(map(str, j["resolutions"])),
                      ", ".join(fmt(e) for e in j["velocity_error"]),
                      ", ".join(f"{o:.2f}" for o in j["velocity_order"]),
                      ", ".join(fmt(e) for e in j["stress_error"]),
                      ", ".join(f"{o:.2f}" for o in j["stress_order"])])
    md += ("\n\nObserved order with jittered particles (2-D low-dispersion cube, linear elastic, "
           "h/dx = 1.3, reconstruction on, volumes kept at dx^2, RMS over half a period):\n\n"
           + md_table(["jitter", "1/dx", "velocity error", "velocity orders", "stress error",
                       "stress orders"], jrows) + "\n")
    n_pass = sum(r["passed"] for r in data["rows"])
    md += f"\n{n_pass} of {len(data['rows'])} rows pass.\n"
    figs = {}
    groups = ["near incompressibility", "jittered particles", "long runs", "fast spin", "tension bar"]
    fig, ax = figure(2, 3, w=4.6, h=3.2)
    for g, a in zip(groups, ax.ravel()[:5], strict=True):
        for r in data["rows"]:
            h = r["history"]
            if r["group"] != g or not h.get("t") or len(h["t"]) < 3:
                continue
            W = np.asarray(h["W"], float)
            B = np.asarray(h["B"], float) - W
            scale = max(abs(B[0]), float(np.nanmax(np.abs(W))), 1e-300)
            label = r["case"].split(", t =")[0].replace("twisting_column", "column").replace(
                "swinging_cube", "cube").replace("spinning_cube", "spin").replace("j_dissipation", "J-diss").replace(
                "corner speed ", "").replace("projection", "proj")
            a.plot(h["t"], B / scale, lw=1, label=label[:48] + ("" if r["passed"] else " (FAIL)"))
        a.set_title(g, fontsize=9)
        a.set_xlabel("t (s)")
        a.set_ylabel("(B - W) / max(B0, |W|)")
        a.grid(alpha=0.3)
        a.legend(fontsize=5)
    a = ax.ravel()[-1]
    for r in data["rows"]:
        h = r["history"]
        if r["group"] in groups and h.get("t") and len(h["t"]) >= 3:
            a.plot(np.asarray(h["t"]) / max(h["t"][-1], 1e-30), h["minJ"], lw=0.8)
    a.set_title("min J, every row", fontsize=9)
    a.set_xlabel("t / t_end")
    a.set_ylabel("min J")
    a.grid(alpha=0.3)
    fig.tight_layout()
    figs["stability_energy.png"] = fig
    return Report("stability", md, data, figs, status=0)
