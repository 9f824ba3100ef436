"""``solidsph bench throughput``: right-hand-side throughput of a 3-D elastic block.

Reports particle-RK2-steps per second of the full scheme as it really runs (neo-Hookean,
upwind with reconstruction and spatial normals, angular projection off as in the fixed-base
presets), the same for a material that needs neither ``H`` nor ``J`` (linear elastic) and for
one that needs both (Mooney–Rivlin), and, as the yardstick, the roofline of this machine
(`solver.benchmarks.profile`: its measured triad bandwidth and double-precision peak) against
which each pair kernel of the neo-Hookean step is set by its flops and bytes per pair. Cold start (compilation into an empty cache, in a fresh process) and warm start
(a fresh process reading the cache) are measured in subprocesses.

The last line is exactly
``throughput: particle_steps_per_s=<float> pairs_per_s=<float> particles=<int> dim=3 threads=<int>``
where a particle step is one particle through one whole RK2 step and ``pairs_per_s`` counts
pair-slot visits of the two pair passes of both stages.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from solver.benchmarks.profile import block as _block

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HELP = "right-hand-side throughput of a 3-D block (prints a table; no --out files)"
WRITES_REPORT = False
OPTIONS = (
    (("--particles",), dict(type=int, default=32768, help="particles of the 3-D block")),
    (("--steps",), dict(type=int, default=10, help="timed RK2 steps")),
)


def _time_steps(sim, steps):
    dt = sim.stable_dt()
    sim.step(dt)  # compile / warm caches
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(dt)
    return (time.perf_counter() - t0) / steps


_START_SCRIPT = r"""
import time, sys
t0 = time.perf_counter()
from solver.benchmarks.throughput import _block
sim = _block(4096, "neo_hookean")
sim.step()
print(time.perf_counter() - t0)
"""


def _start_time(cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", _START_SCRIPT], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def throughput(particles=32768, steps=10, threads=None, starts=True):
    """Run the throughput benchmark and print its table; returns the exit status 0."""
    import numba

    if threads:
        numba.set_num_threads(threads)
    nthreads = numba.get_num_threads()
    rows = []
    for model in ("linear_elastic", "neo_hookean", "mooney_rivlin"):
        sim = _block(particles, model)
        per_step = _time_steps(sim, steps)
        rows.append((model, ", ".join(n for n, _ in sim.layout), sim.n, sim.ref.n_pairs, per_step))
    from solver.benchmarks import profile as PR

    sim = _block(particles, "neo_hookean")
    n, pairs = sim.n, sim.ref.n_pairs
    bw = PR.memory_bandwidth(n=1 << 22 if particles < 10000 else None)  # tiny: no GB arrays
    peak, llc = PR.dp_peak(), PR.last_level_cache()
    kernels = PR.with_roofline(PR.profile_sim(sim, steps)[0], peak, bw, pairs, llc)
    print(f"3-D block, {n} particles, {pairs / n:.1f} neighbours per particle, {nthreads} threads, {steps} timed RK2 steps")
    print("| variant | state fields | s per RK2 step | particle-steps/s | pair updates/s |")
    print("|---|---|---|---|---|")
    for model, fields, n_, p_, s in rows:
        print(f"| {model} | {fields} | {s:.4f} | {n_ / s:.3e} | {4 * p_ / s:.3e} |")
    main_rate = n / rows[1][4]
    print(f"roofline at {nthreads} threads: triad bandwidth {bw * 1e-9:.1f} GB/s, DP peak "
          f"{peak * 1e-9:.1f} GFLOP/s, last-level cache {llc / 1024 ** 2:.0f} MiB")
    print("| neo-Hookean pair kernel | flops/pair | bytes/pair streamed | pairs/s | roofline pairs/s "
          "| bound by | of roofline |")
    print("|---|---|---|---|---|---|---|")
    for k in kernels:
        if "flops" in k:
            print(f"| {k['kernel']} | {k['flops']} | {k['stream']} | {k['pairs_per_s']:.3e} | "
                  f"{k['bound_pairs_per_s']:.3e} | {k['limit']} | {100 * k['of_bound']:.1f} % |")
    print(f"linear elastic (no H, no J) vs neo-Hookean (J): {rows[1][4] / rows[0][4]:.2f}x faster; "
          f"vs Mooney-Rivlin (H, J): {rows[2][4] / rows[0][4]:.2f}x faster")
    if starts:
        with tempfile.TemporaryDirectory() as d:
            cold = _start_time(d)
            warm = _start_time(d)
        print(f"cold start (compile into an empty cache, 4k-particle scene, first step): {cold:.1f} s; "
              f"warm start (cached): {warm:.1f} s")
    print(f"throughput: particle_steps_per_s={main_rate:.6g} pairs_per_s={4 * pairs / rows[1][4]:.6g} "
          f"particles={n} dim=3 threads={nthreads}")
    return 0


def from_args(args):
    """``solidsph bench throughput [--particles N] [--steps N] [--threads N] [--tiny]``."""
    return throughput(particles=4096 if args.tiny else args.particles,
                      steps=2 if args.tiny else args.steps, threads=args.threads,
                      starts=not args.tiny)
