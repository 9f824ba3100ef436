"""``solidsph bench profile``: where a step's time goes, kernel by kernel, against a roofline.

Each numba function a step calls (the pair passes, the particle pass, the ghost copies, the
integrator's sweeps and scan) and each boundary hook is wrapped, for the timed steps only,
by a timer (`time.perf_counter` around the call: a compiled call returns when its work is
done, so the time is the kernel's own plus about a microsecond of dispatch). What is left of
the step's wall time is Python between the calls ("other"). Cases: the oscillating plate at
its defaults (dx = H/10, the preset's material) and the 3-D elastic block of
``bench throughput`` (neo-Hookean, 32768 particles).

The roofline of this machine is measured, not quoted: the memory bandwidth by a STREAM-like
triad ``a = b + s c`` over arrays much larger than the last-level cache, the double-precision
peak by independent fused multiply-adds on data held in L1 (both numba; for the peak only the
fast-math flags ``contract, reassoc, nsz, arcp, afn``, without ``nnan``/``ninf``: it assumes
nothing about NaN or inf and measures the same 81 GFLOP/s per core as ``fastmath=True``, where
``contract`` alone does not vectorise (14 GFLOP/s); at the thread count in force). A pair kernel needs ``flops_per_pair`` operations
and streams ``bytes_per_pair`` of per-pair arrays (the neighbour index and the pair vectors;
the neighbour's particle rows are gathered and counted apart, since with neighbours close in
memory they come from cache); its bound is ``min(peak / flops, bandwidth / bytes)`` pairs per
second, and the table reports the measured rate against it.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager

import numpy as np
from numba import njit, prange

from solver.benchmarks.common import Report, fmt, log, md_table, set_threads

HELP = "kernel-by-kernel profile of the plate step and the 3-D block, against a roofline"
OPTIONS = (
    (("--steps",), dict(type=int, default=None, help="timed steps per case (default: plate 400, block 6)")),
    (("--particles",), dict(type=int, default=32768, help="particles of the 3-D block")),
    (("--cpu",), dict(action="store_true",
                      help="time in process CPU seconds instead of wall seconds (with --threads 1: "
                           "each kernel's own time on a machine other processes load)")),
)

#: numba functions a step calls, by the module whose global name the caller looks up
WRAPPED = {
    "solver.discretisation": ("particle_pass", "gradient_pass", "momentum_pass", "limiter_pass",
                              "ghost_vectors", "ghost_tensors", "ghost_scalars",
                              "angular_projection", "j_dissipation_pass", "assemble_rates", "cofactor_rates",
                              "upwind_pass", "ghost_tensors_permuted"),
    "solver.integrator": ("scan", "scan_parallel", "_axpy", "_rk2_final", "_drift", "_kick",
                          "_end_power"),
}
PAIR_KERNELS = ("gradient_pass", "momentum_pass", "limiter_pass")

# Operation counts per pair slot, read off the loop bodies of solver/rhs.py for the variant the
# cases run (upwind, linear reconstruction, spatial normals n ∝ H̄ N; a sqrt or a division
# counted as one operation). "stream": bytes of per-pair arrays (nbr 8, Xab 24, Xba 24, Cn 32);
# "gather": the neighbour's rows read (v 24, P 72, G 72, Hn 72, X 24 in 3-D; the in-plane
# parts in 2-D). Each pass runs twice per RK2 step, once per Verlet step. The spatial normal is formed as
# (H_a + H_b) N_ab without the factor 1/2 (exact, it cancels): 5 multiplications fewer
# in 3-D, 2 in 2-D; its projection (j·n) n, n = m/|m|, as (j·m) m/(m·m) (no sqrt, one
# division instead of three (3-D) or two (2-D): 3 operations fewer in 3-D, 2 in 2-D).
# 3-D scenes without fracture form the stress term as P_a A_a − Σ_b P_b X_ba (A_a = Σ_b X_ab
# once, `solver.rhs.pair_sums`): per slot P_b X_ba and its subtraction, 18 flops instead of 36,
# and Xab is not streamed (the block's case; P_a A_a, 18 flops per particle, not counted). The
# 2-D per-slot pass runs only in scenes that neither pair the upwind nor have the sums
# (fracture): P_a X_ab − P_b X_ba per slot there. The upwind term's coefficients as
# (½sρ0 c_s)|C| and (½sρ0 (c_p − c_s))|C| (two products, the per-call factors hoisted) times
# j and (j·n) n: 2 + 2 per component after j·n instead of 2 + 3 per component (3-D 2 flops
# fewer, 2-D 1).
PAIR_COUNTS = {
    (3, "gradient_pass"): dict(flops=21, stream=32, gather=24),
    (3, "momentum_pass"): dict(flops=102, stream=64, gather=264),
    (2, "gradient_pass"): dict(flops=10, stream=32, gather=16),
    (2, "momentum_pass"): dict(flops=65, stream=88, gather=128),
}
# 2-D with each real pair's upwind term formed once (`Discretisation.paired`, the plate):
# upwind_pass per *owned pair* (its row's rate is owned pairs/s): the two coefficients
# (½sρ0 c_s)|C|, (½sρ0 (c_p−c_s))|C| 2, m = (H_a+H_b)N 10, m·m 3, j = v_b − v_a 2, the
# reconstruction (G_b+G_a)·Xh 12, (j·m) times its coefficient /(m·m) 5, the term 6 = 40 flops
# (one division, no sqrt; the reference normal: 40 − 10 − 3 − 1 = 26); streamed: nbr 8, Cn 32,
# the stored half offsets Xh 24, the term D written 24 = 88 bytes (rows whose owned slots are
# their last ones, `solver.rhs.owned_suffixes`, the plate's: no owned-slot list; a list adds
# 8); gathered: v 16, G 32, Hn 32 = 80 bytes.
# momentum_pass per slot (with the sums A_a, as the plate runs): − P_b X_ba 8, the term ± D 2
# = 10 flops (P_a A_a, 8 flops per particle, not counted); streamed: nbr 8, Xba 24, rev 8,
# D 24 = 64 bytes (neither Cn nor Xab is read); gathered: P_b 32 bytes.
PAIRED_COUNTS = {
    (2, "upwind_pass"): dict(flops=40, stream=88, gather=80),
    (2, "momentum_pass"): dict(flops=10, stream=64, gather=32),
}


def pair_counts(sim, name):
    """``(counts, pair slots per call)`` of kernel ``name`` in ``sim`` (None if not a pair pass):
    `PAIRED_COUNTS` when the scene forms each pair's upwind term once, where `upwind_pass`
    works per owned slot (`solver.rhs.owned_slots`), else `PAIR_COUNTS` per slot."""
    disc = getattr(sim, "disc", None)
    if getattr(disc, "paired", False) and (sim.dim, name) in PAIRED_COUNTS:
        pairs = sim.ref.n_pairs
        if name == "upwind_pass":
            own = getattr(disc.pairs, "own", None)
            if own is not None and own.shape[0] == sim.n + 1 and own[sim.n] < 0:  # suffixes
                pairs = int((disc.pairs.indptr[1:] - own[: sim.n]).sum())
            elif own is not None and own.shape[0] > sim.n:
                pairs = own.shape[0] - (sim.n + 1)
            else:  # each slot tested: the owned ones are those without a reverse or with b > a
                p = disc.pairs
                a = np.repeat(np.arange(sim.n), np.diff(p.indptr))
                pairs = int((~((p.nbr < a) & (p.rev >= 0))).sum())
        return PAIRED_COUNTS[(sim.dim, name)], pairs
    counts = PAIR_COUNTS.get((sim.dim, name))
    return counts, sim.ref.n_pairs


# ----------------------------------------------------------------------------- roofline


@njit(parallel=True, nogil=True, cache=True)
def _triad(a, b, c, s):
    for i in prange(a.shape[0]):
        a[i] = b[i] + s * c[i]


@njit(parallel=True, nogil=True, cache=True, fastmath={"contract", "reassoc", "nsz", "arcp", "afn"})
def _fma_peak(x, reps):
    """``reps`` rounds of 8 chained multiply-adds on each element of a 1024-element block
    (16 flops per element and round; the elements are independent, so the inner loop is
    vectorised and the chains' latency hidden; one load and one store per 8 operations)."""
    n = x.shape[0]
    nb = n // 1024
    for blk in prange(nb):
        for _r in range(reps):
            for i in range(blk * 1024, (blk + 1) * 1024):
                t = x[i]
                t = t * 0.999999 + 1e-7
                t = t * 0.999999 + 1e-7
                t = t * 0.999999 + 1e-7
                t = t * 0.999999 + 1e-7
                t = t * 0.999999 + 1e-7
                t = t * 0.999999 + 1e-7
                t = t * 0.999999 + 1e-7
                x[i] = t * 0.999999 + 1e-7
    return 0.0


def memory_bandwidth(n=None, reps=5):
    """Triad bandwidth (bytes/s): 24 bytes per element (two reads, one write), the three arrays
    together twice the last-level cache (at least 96 MiB) unless ``n`` elements are given."""
    if n is None:
        n = max(1 << 22, 2 * last_level_cache() // 24)
    a, b, c = np.zeros(n), np.ones(n), np.ones(n)
    _triad(a, b, c, 0.5)
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        _triad(a, b, c, 0.5)
        best = min(best, time.perf_counter() - t0)
    return 24.0 * n / best


def dp_peak(reps=4000):
    """Double-precision multiply-add rate (flop/s) on a vector held in L1 per thread."""
    import numba

    x = np.ones(1024 * max(1, numba.get_num_threads()))
    _fma_peak(x, 2)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        _fma_peak(x, reps)
        best = min(best, time.perf_counter() - t0)
    return 16.0 * x.shape[0] * reps / best


def block(particles, model):
    """The 3-D elastic unit block of ``bench throughput`` (no boundaries, projection off).

    Built without the free-face closure: these benches time the step, which the closure does
    not change (same pairs, same kernels, only the face pairs' vectors differ), while its
    set-up solve grows steeply in 3-D (32 768 particles: several minutes; docs/benchmarks.md,
    "Closure set-up")."""
    from solver.materials import make_material
    from solver.reference import box_particles
    from solver.scene import Scene
    from solver.simulation import Simulation

    n = max(4, round(particles ** (1 / 3)))
    dx = 1.0 / n
    X, vol = box_particles([0, 0, 0], [1, 1, 1], dx, 3)
    rng = np.random.default_rng(0)
    k = np.pi
    mat = make_material(model, 1100.0, 17e6, 0.45)

    def v0(X):
        return 0.5 * np.sin(k * X[:, [1, 2, 0]]) + 0.01 * rng.standard_normal(X.shape)

    return Simulation(Scene(X, vol, dx, 3, mat, [], initial_velocity=v0, angular_projection=False,
                            close_faces=False))


# ----------------------------------------------------------------------------- timing


class Timers:
    """Accumulated seconds and calls per name, by ``clock`` (`time.perf_counter`, or
    `time.process_time` for CPU seconds)."""

    def __init__(self, clock=time.perf_counter):
        self.s, self.calls = {}, {}
        self.clock = clock

    def wrap(self, name, fn):
        clock = self.clock

        def timed(*args, **kw):
            t0 = clock()
            out = fn(*args, **kw)
            self.s[name] = self.s.get(name, 0.0) + clock() - t0
            self.calls[name] = self.calls.get(name, 0) + 1
            return out

        return timed


@contextmanager
def timed_kernels(sim, timers):
    """Wrap the step's numba functions and ``sim``'s boundary hooks in ``timers`` (undone after)."""
    import importlib

    undo = []
    for modname, names in WRAPPED.items():
        mod = importlib.import_module(modname)
        for name in names:
            if hasattr(mod, name):
                fn = getattr(mod, name)
                undo.append((mod, name, fn))
                setattr(mod, name, timers.wrap(name, fn))
    hooks = []
    for b in sim.boundaries:
        for hook in ("impose", "reactions", "loads", "advance"):
            hooks.append((b, hook))
            setattr(b, hook, timers.wrap(f"{type(b).__name__}.{hook} (Python hook)", getattr(b, hook)))
    try:
        yield timers
    finally:
        for mod, name, fn in undo:
            setattr(mod, name, fn)
        for b, hook in hooks:
            delattr(b, hook)


def compiled_steps(sim, steps, dt, clock=time.perf_counter):
    """Seconds per step of ``sim``'s compiled path (`solver.verlet_loop`), by ``clock``:
    ``(one call per step, all steps in one call)``, or None where it does not cover ``sim``.
    The kernels run inside one numba call, so they cannot be timed one by one there."""
    if not sim.compiled_ok():
        return None
    sim.step(dt)  # compiled (or loaded from the cache), caches warm
    t0 = clock()
    for _ in range(steps):
        sim.step(dt)
    one = (clock() - t0) / steps
    t0 = clock()
    sim.steps_towards(math.inf, 0.0, math.inf, math.inf, steps, dt)
    return one, (clock() - t0) / steps


def profile_sim(sim, steps, clock=time.perf_counter):
    """Time ``steps`` CFL steps of ``sim`` kernel by kernel by ``clock``; returns (rows, step
    seconds).

    The breakdown is that of the Python path (each kernel a call from Python that a wrapper
    can time). Where the compiled path covers ``sim`` (`solver.verlet_loop`, the path its
    steps take by default) its whole step is timed too: one compiled call per step
    (`Simulation.step`) and all ``steps`` in one call (as `Simulation.run` takes them).

    Returns ``(rows, s per step, compiled)``: the rows (their shares add up to the Python
    path's step), its seconds per step, and `compiled_steps` (None: not covered)."""
    dt = sim.stable_dt()
    compiled = compiled_steps(sim, steps, dt, clock)
    saved, sim.compiled_path = sim.compiled_path, False
    try:
        for _ in range(3):
            sim.step(dt)  # compiled, caches warm
        timers = Timers(clock)
        with timed_kernels(sim, timers):
            t0 = clock()
            for _ in range(steps):
                sim.step(dt)
            total = clock() - t0
    finally:
        sim.compiled_path = saved
    per_step = total / steps
    rows = []
    for name, s in sorted(timers.s.items(), key=lambda kv: -kv[1]):
        calls = timers.calls[name] / steps
        row = dict(kernel=name, calls_per_step=calls, us_per_step=s / steps * 1e6,
                   share=s / total)
        counts, pairs = pair_counts(sim, name)
        if counts:
            rate = pairs * calls * steps / s  # pair slots (upwind_pass paired: owned pairs) per second
            row.update(pairs=pairs, pairs_per_s=rate, flops=counts["flops"], stream=counts["stream"],
                       gather=counts["gather"], gflops=rate * counts["flops"] * 1e-9,
                       gbytes=rate * counts["stream"] * 1e-9)
        rows.append(row)
    other = total - sum(timers.s.values())
    rows.append(dict(kernel="other (Python between the calls)", calls_per_step=None,
                     us_per_step=other / steps * 1e6, share=other / total))
    return rows, per_step, compiled


def last_level_cache():
    """Bytes of the largest cache level of processor 0 (sysfs; 32 MiB when unreadable)."""
    from pathlib import Path

    best = 0
    for f in Path("/sys/devices/system/cpu/cpu0/cache").glob("index*/size"):
        txt = f.read_text().strip()
        mult = {"K": 1024, "M": 1024 ** 2}.get(txt[-1:], 1)
        try:
            best = max(best, int(txt.rstrip("KM")) * mult)
        except ValueError:
            continue
    return best or 32 * 1024 ** 2


def with_roofline(rows, peak, bandwidth, pairs, llc):
    """Add each pair kernel's roofline bound (pairs/s) and the measured fraction of it.

    The memory side of the roofline is the DRAM bandwidth only when the kernel's per-pair
    arrays (``stream`` bytes x ``pairs``) exceed the last-level cache ``llc``; a smaller scene
    (the plate: 2 MB) streams from cache and is bound by the operation count alone.
    """
    for r in rows:
        if "flops" in r:
            by_flops = peak / r["flops"]
            by_memory = bandwidth / r["stream"]
            m = r.get("pairs", pairs)
            r["working_set_MB"] = r["stream"] * m / 1e6
            if r["stream"] * m <= llc:
                by_memory = np.inf
            r["bound_pairs_per_s"] = min(by_flops, by_memory)
            r["limit"] = "flops" if by_flops <= by_memory else "DRAM"
            r["of_bound"] = r["pairs_per_s"] / r["bound_pairs_per_s"]
    return rows


def _plate():
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load("oscillating_plate")
    P = pr.resolve({})
    return Simulation(pr.build(P)), f"oscillating plate, preset defaults ({P['material.model']}, H/{P['resolution']})"


def _table(rows):
    out = []
    for r in rows:
        out.append([r["kernel"], r["calls_per_step"], r["us_per_step"], f"{100 * r['share']:.1f} %",
                    r.get("flops"), r.get("stream"), r.get("gather"), r.get("pairs_per_s"),
                    r.get("gflops"), r.get("gbytes"), r.get("working_set_MB"),
                    r.get("bound_pairs_per_s"), r.get("limit"),
                    f"{100 * r['of_bound']:.1f} %" if "of_bound" in r else None])
    return md_table(["kernel", "calls/step", "us/step", "share", "flops/pair", "bytes/pair streamed",
                     "bytes/pair gathered", "pairs/s", "GFLOP/s", "GB/s streamed", "pair arrays MB", "roofline pairs/s",
                     "bound by", "of roofline"], out)


def run(steps_plate=400, steps_block=6, particles=32768, threads=None, cpu=False):
    nthreads = set_threads(threads)
    clock = time.process_time if cpu else time.perf_counter
    log("profile: roofline (triad bandwidth, FMA peak)")
    bw = memory_bandwidth(n=1 << 22 if particles < 10000 else None)
    peak = dp_peak()
    llc = last_level_cache()
    data = {"threads": nthreads, "clock": "cpu" if cpu else "wall", "bandwidth_B_per_s": bw, "dp_peak_flop_per_s": peak,
            "last_level_cache_B": llc, "cases": []}
    md = [f"Roofline of this machine at {nthreads} thread(s): memory bandwidth {bw * 1e-9:.1f} GB/s "
          f"(triad), double-precision peak {peak * 1e-9:.1f} GFLOP/s (fused multiply-add, "
          f"L1-resident); ridge point {peak / bw:.2f} flop/byte; last-level cache "
          f"{llc / 1024 ** 2:.0f} MiB (pair arrays smaller than it are bound by flops alone)."]
    for label, make, steps in (("plate", _plate, steps_plate),
                               ("block", lambda: (block(particles, "neo_hookean"),
                                                  f"3-D block, neo-Hookean, {particles} particles"),
                                steps_block)):
        sim, title = make()
        if threads:
            sim.threads = None  # the count asked for, not the small-scene rule
        title += f", {sim.threads or nthreads} thread(s)"
        log(f"profile: {title}, {steps} steps")
        rows, per_step, compiled = profile_sim(sim, steps, clock)
        with_roofline(rows, peak, bw, sim.ref.n_pairs, llc)
        path = "python" if compiled is None else "compiled"
        data["cases"].append(dict(case=label, title=title, particles=sim.n, pairs=sim.ref.n_pairs,
                                  integrator=sim.integrator, s_per_step=per_step, rows=rows,
                                  step_path=path,
                                  s_per_step_compiled=None if compiled is None else compiled[0],
                                  s_per_step_compiled_run=None if compiled is None else compiled[1]))
        also = "" if compiled is None else (
            f" The compiled path's whole step: {fmt(compiled[0] * 1e6)} us with one call per "
            f"step, {fmt(compiled[1] * 1e6)} us with the {steps} steps in one call "
            f"({compiled[1] / per_step:.2f} of the Python path's step).")
        md.append(f"## {title}\n\n{sim.n} particles, {sim.ref.n_pairs / sim.n:.1f} neighbours per "
                  f"particle, {fmt(per_step * 1e3)} ms {'of CPU time ' if cpu else ''}per {sim.integrator} step ({fmt(sim.n / per_step)} "
                  f"particle-steps/s) on the Python path, {steps} timed steps; its steps run on the "
                  f"{path} path (solver.verlet_loop).{also}\n\n" + _table(rows))
    return Report("profile", "\n\n".join(md) + "\n", data, {})


def from_args(args):
    tiny = args.tiny
    return run(steps_plate=args.steps or (5 if tiny else 400), steps_block=args.steps or (2 if tiny else 6),
               particles=4096 if tiny else args.particles, threads=args.threads,
               cpu=getattr(args, "cpu", False))
