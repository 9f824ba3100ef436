"""``solidsph bench scaling``: time per step and memory per particle against size, 1 vs 2 threads.

3-D elastic blocks (the throughput block: neo-Hookean rubber, upwind with reconstruction,
angular projection off) of ``n³`` particles from about 1e3 up to ``max_particles`` (default
2.6e5; 1e6 by option). For each size: the time of the reference build (neighbours,
corrections, pair vectors), the time per RK2 step at 1 and at every available thread count
(numba's thread count changed in the same process), and the memory: the Python/numpy
allocations of building the simulation and taking one step as traced by ``tracemalloc``
(current after the step and peak during it), and the growth of the process's resident set.
Time per step should grow linearly with the particle count (the ns per particle-step column
should stay flat).
"""

from __future__ import annotations

import gc
import os
import time
import tracemalloc

import numpy as np

from solver.benchmarks.common import Report, figure, log, md_table


def _rss():
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return None


def sizes_up_to(max_particles, tiny=False):
    if tiny:
        return [6, 8]
    ns = [10, 16, 24, 32, 40, 48, 64, 80, 100]
    return [n for n in ns if n ** 3 <= max_particles * 1.01] or [10]  # 64^3 = 262144 ~ 2.6e5


HELP = "time and memory per step against particle count (3-D block)"
OPTIONS = (
    (("--max-particles",), dict(type=float, default=2.6e5,
                                help="largest 3-D block (default 2.6e5; 1e6 takes minutes and ~2 GB)")),
    (("--steps",), dict(type=int, default=10, help="timed RK2 steps")),
)


def from_args(args):
    return run(max_particles=5000 if args.tiny else args.max_particles,
               steps=2 if args.tiny else args.steps, tiny=args.tiny)


def run(max_particles=2.6e5, steps=5, tiny=False):
    import numba

    from solver.benchmarks.throughput import _block

    cores = os.cpu_count() or 1
    thread_counts = sorted({1, min(cores, numba.config.NUMBA_NUM_THREADS)})
    numba.set_num_threads(thread_counts[-1])
    _block(512, "neo_hookean").step()  # compile outside the timings
    rows = []
    for n in sizes_up_to(max_particles, tiny):
        N = n ** 3
        log(f"scaling: {N} particles")
        gc.collect()
        rss0 = _rss()
        tracemalloc.start()
        t0 = time.perf_counter()
        sim = _block(N, "neo_hookean")
        build = time.perf_counter() - t0
        cur_build, _ = tracemalloc.get_traced_memory()
        sim.step()
        cur, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rss1 = _rss()
        rec = dict(particles=sim.n, pairs=sim.ref.n_pairs, build_s=build,
                   traced_bytes=cur, traced_peak_bytes=peak, traced_build_bytes=cur_build,
                   rss_delta_bytes=(rss1 - rss0) if rss0 and rss1 else None, per_step_s={})
        dt = sim.stable_dt()
        sim.threads = None  # the thread counts below, not the small-scene rule (simulation.step_threads)
        for th in thread_counts:
            numba.set_num_threads(th)
            sim.step(dt)
            k = max(1, steps if (N > 2e4 or tiny) else steps * 10)
            t0 = time.perf_counter()
            for _ in range(k):
                sim.step(dt)
            rec["per_step_s"][th] = (time.perf_counter() - t0) / k
        numba.set_num_threads(thread_counts[-1])
        rows.append(rec)
        del sim
        gc.collect()
    table = []
    for r in rows:
        t1 = r["per_step_s"][1]
        tN = r["per_step_s"][thread_counts[-1]]
        table.append([r["particles"], f"{r['pairs'] / r['particles']:.1f}", r["build_s"], t1,
                      t1 / r["particles"] * 1e9, tN, tN / r["particles"] * 1e9, t1 / tN,
                      r["traced_bytes"] / r["particles"], r["traced_peak_bytes"] / r["particles"],
                      (r["rss_delta_bytes"] or 0) / r["particles"]])
    tn = thread_counts[-1]
    md = ("3-D block (neo-Hookean, upwind + reconstruction, spatial normals, angular projection "
          f"off), time per RK2 step at 1 and {tn} threads; memory per particle from tracemalloc "
          "(numpy arrays of the simulation after one step, and the peak during build + step) "
          "and from the resident-set growth (includes allocator slack; small sizes are noisy).\n\n"
          + md_table(["particles", "neighbours", "build s", "s/step 1 thread", "ns/particle-step 1 thr",
                      f"s/step {tn} threads", f"ns/particle-step {tn} thr", "speed-up",
                      "bytes/particle (traced)", "peak bytes/particle", "RSS bytes/particle"], table))
    if len(rows) >= 2:
        N = np.array([r["particles"] for r in rows], float)
        T = np.array([r["per_step_s"][1] for r in rows])
        slope = np.polyfit(np.log(N[N >= 4000] if (N >= 4000).sum() >= 2 else N),
                           np.log(T[N >= 4000] if (N >= 4000).sum() >= 2 else T), 1)[0]
        md += f"\n\nLog-log slope of time per step against particles (from 4e3 up, 1 thread): {slope:.2f} (1 = linear).\n"
    else:
        slope = None
    fig, ax = figure(1, 2, w=5.0, h=3.8)
    N = [r["particles"] for r in rows]
    for th in thread_counts:
        ax[0, 0].loglog(N, [r["per_step_s"][th] for r in rows], marker="o", label=f"{th} thread(s)")
        ax[0, 1].semilogx(N, [r["per_step_s"][th] / r["particles"] * 1e9 for r in rows], marker="o", label=f"{th} thread(s)")
    ax[0, 0].loglog(N, [rows[-1]["per_step_s"][1] * x / N[-1] for x in N], ":", color="grey", label="linear")
    ax[0, 0].set_xlabel("particles")
    ax[0, 0].set_ylabel("s per RK2 step")
    ax[0, 1].set_xlabel("particles")
    ax[0, 1].set_ylabel("ns per particle-step")
    for a in ax[0]:
        a.legend(fontsize=7)
        a.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return Report("scaling", md, {"rows": rows, "threads": thread_counts, "slope": slope}, {"scaling.png": fig})
