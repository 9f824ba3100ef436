"""``solidsph bench throughput``: right-hand-side throughput of a 3-D elastic block.

Reports particle-RK2-steps per second of the full scheme as it really runs (neo-Hookean,
upwind with reconstruction and spatial normals, angular projection off as in the fixed-base
presets), the same for a material that needs neither ``H`` nor ``J`` (linear elastic) and for
one that needs both (Mooney–Rivlin), and a minimal numba gather that does only the
irreducible upwind work (velocity gradient, stress flux, reconstructed upwind jump) as the
yardstick. Cold start (compilation into an empty cache, in a fresh process) and warm start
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

import numpy as np
from numba import njit, prange

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HELP = "right-hand-side throughput of a 3-D block (prints a table; no --out files)"
WRITES_REPORT = False
OPTIONS = (
    (("--particles",), dict(type=int, default=32768, help="particles of the 3-D block")),
    (("--steps",), dict(type=int, default=10, help="timed RK2 steps")),
)


def _block(particles, model):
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

    return Simulation(Scene(X, vol, dx, 3, mat, [], initial_velocity=v0, angular_projection=False))


def _time_steps(sim, steps):
    dt = sim.stable_dt()
    sim.step(dt)  # compile / warm caches
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step(dt)
    return (time.perf_counter() - t0) / steps


@njit(parallel=True, nogil=True, cache=True)
def _minimal_gradient(indptr, nbr, Xab, vol, v, G):
    for a in prange(indptr.shape[0] - 1):
        g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = 0.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            d0 = v[b, 0] - v[a, 0]
            d1 = v[b, 1] - v[a, 1]
            d2 = v[b, 2] - v[a, 2]
            g00 += d0 * Xab[k, 0]
            g01 += d0 * Xab[k, 1]
            g02 += d0 * Xab[k, 2]
            g10 += d1 * Xab[k, 0]
            g11 += d1 * Xab[k, 1]
            g12 += d1 * Xab[k, 2]
            g20 += d2 * Xab[k, 0]
            g21 += d2 * Xab[k, 1]
            g22 += d2 * Xab[k, 2]
        w = 1.0 / vol[a]
        G[a, 0, 0] = g00 * w
        G[a, 0, 1] = g01 * w
        G[a, 0, 2] = g02 * w
        G[a, 1, 0] = g10 * w
        G[a, 1, 1] = g11 * w
        G[a, 1, 2] = g12 * w
        G[a, 2, 0] = g20 * w
        G[a, 2, 1] = g21 * w
        G[a, 2, 2] = g22 * w


@njit(parallel=True, nogil=True, cache=True)
def _minimal_flux(indptr, nbr, Xab, Xba, X, v, G, P, rho, cp, cs, f):
    for a in prange(indptr.shape[0] - 1):
        f0 = f1 = f2 = 0.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            c0 = Xab[k, 0] - Xba[k, 0]
            c1 = Xab[k, 1] - Xba[k, 1]
            c2 = Xab[k, 2] - Xba[k, 2]
            cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            n0 = c0 / cn
            n1 = c1 / cn
            n2 = c2 / cn
            d0 = X[b, 0] - X[a, 0]
            d1 = X[b, 1] - X[a, 1]
            d2 = X[b, 2] - X[a, 2]
            j0 = v[b, 0] - v[a, 0] - 0.5 * ((G[a, 0, 0] + G[b, 0, 0]) * d0 + (G[a, 0, 1] + G[b, 0, 1]) * d1 + (G[a, 0, 2] + G[b, 0, 2]) * d2)
            j1 = v[b, 1] - v[a, 1] - 0.5 * ((G[a, 1, 0] + G[b, 1, 0]) * d0 + (G[a, 1, 1] + G[b, 1, 1]) * d1 + (G[a, 1, 2] + G[b, 1, 2]) * d2)
            j2 = v[b, 2] - v[a, 2] - 0.5 * ((G[a, 2, 0] + G[b, 2, 0]) * d0 + (G[a, 2, 1] + G[b, 2, 1]) * d1 + (G[a, 2, 2] + G[b, 2, 2]) * d2)
            jn = j0 * n0 + j1 * n1 + j2 * n2
            s = 0.5 * rho * cn
            f0 += P[a, 0, 0] * Xab[k, 0] + P[a, 0, 1] * Xab[k, 1] + P[a, 0, 2] * Xab[k, 2]
            f0 -= P[b, 0, 0] * Xba[k, 0] + P[b, 0, 1] * Xba[k, 1] + P[b, 0, 2] * Xba[k, 2]
            f1 += P[a, 1, 0] * Xab[k, 0] + P[a, 1, 1] * Xab[k, 1] + P[a, 1, 2] * Xab[k, 2]
            f1 -= P[b, 1, 0] * Xba[k, 0] + P[b, 1, 1] * Xba[k, 1] + P[b, 1, 2] * Xba[k, 2]
            f2 += P[a, 2, 0] * Xab[k, 0] + P[a, 2, 1] * Xab[k, 1] + P[a, 2, 2] * Xab[k, 2]
            f2 -= P[b, 2, 0] * Xba[k, 0] + P[b, 2, 1] * Xba[k, 1] + P[b, 2, 2] * Xba[k, 2]
            f0 += s * (cs * j0 + (cp - cs) * jn * n0)
            f1 += s * (cs * j1 + (cp - cs) * jn * n1)
            f2 += s * (cs * j2 + (cp - cs) * jn * n2)
        f[a, 0] = f0
        f[a, 1] = f1
        f[a, 2] = f2


def _minimal_rate(sim, steps):
    ref = sim.ref
    v = sim.v.copy()
    G = np.zeros((sim.n, 3, 3))
    P = np.zeros((sim.n, 3, 3))
    f = np.zeros((sim.n, 3))

    def stage():
        _minimal_gradient(ref.indptr, ref.nbr, ref.Xab, ref.volume, v, G)
        _minimal_flux(ref.indptr, ref.nbr, ref.Xab, ref.Xba, ref.X, v, G, P, 1100.0, 240.0, 73.0, f)

    stage()
    t0 = time.perf_counter()
    for _ in range(steps):
        stage()
        stage()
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
    sim = _block(particles, "neo_hookean")
    t_min = _minimal_rate(sim, steps)
    n, pairs = sim.n, sim.ref.n_pairs
    print(f"3-D block, {n} particles, {pairs / n:.1f} neighbours per particle, {nthreads} threads, {steps} timed RK2 steps")
    print("| variant | state fields | s per RK2 step | particle-steps/s | pair updates/s |")
    print("|---|---|---|---|---|")
    for model, fields, n_, p_, s in rows:
        print(f"| {model} | {fields} | {s:.4f} | {n_ / s:.3e} | {4 * p_ / s:.3e} |")
    print(f"| minimal gather (yardstick) | - | {t_min:.4f} | {n / t_min:.3e} | {4 * pairs / t_min:.3e} |")
    main_rate = n / rows[1][4]
    print(f"full scheme (neo-Hookean) / minimal gather: {main_rate / (n / t_min):.2f}")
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
