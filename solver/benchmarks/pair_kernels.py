"""The pair passes timed on their own, for comparing two source trees (issue 16, item 2).

``python -m solver.benchmarks.pair_kernels kernels CASE REPS [ROUNDS]`` builds ``CASE``
(``plate``: the oscillating plate at its preset defaults; ``plate:key=value,...``: with
parameters set; ``block:N``: the 3-D neo-Hookean block of ``bench throughput`` with N
particles), takes 10 CFL steps, captures the arguments of the next step's first
`gradient_pass` and `momentum_pass` calls, and calls each ``REPS`` times per round, printing
the process CPU time per call (µs) and a checksum of the outputs (``G``, ``dF``, the force) that
two trees must share to be bit for bit the same. ``... steps STEPS [CASE]`` times whole steps
(process CPU time per step) and prints a checksum of the state after them.

Run it from a tree's root with ``PYTHONPATH=.`` and ``NUMBA_NUM_THREADS=1`` (process CPU time is
then the kernel's own, the figure to read on a loaded machine; wall time is printed beside it
for ``steps``). With ``SOLIDSPH_CALLGRIND=1`` under ``valgrind --tool=callgrind
--instr-atstart=no`` the instrumentation is switched on for each kernel's calls alone and a
dump written after them (``callgrind_control``), so a dump's instruction total divided by
``REPS`` is the instruction count of one call.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time

import numpy as np


def build(case):
    """The simulation of ``case`` (see the module's docstring)."""
    from solver.simulation import Simulation

    if case.startswith("block"):
        from solver.benchmarks.profile import block

        return block(int(case.split(":")[1]) if ":" in case else 8000, "neo_hookean")
    from solver import presets

    pr = presets.load("oscillating_plate")
    kv = dict(s.split("=", 1) for s in case[6:].split(",")) if case.startswith("plate:") else {}
    return Simulation(pr.build(pr.resolve(kv)))


def _callgrind(*args):
    if os.environ.get("SOLIDSPH_CALLGRIND"):
        subprocess.run(["callgrind_control", *args, str(os.getpid())], capture_output=True, check=False)


def kernels(case, reps, rounds=3):
    """Per-call CPU time of the pair passes of ``case``; prints and returns ``{name: [µs]}``."""
    import solver.discretisation as D

    sim = build(case)
    sim.threads = None
    dt = sim.stable_dt()
    for _ in range(10):
        sim.step(dt)
    cap = {}
    orig = {"gradient_pass": D.gradient_pass, "momentum_pass": D.momentum_pass}

    def capture(name):
        def f(*a):
            cap.setdefault(name, a)
            return orig[name](*a)
        return f

    D.gradient_pass, D.momentum_pass = capture("gradient_pass"), capture("momentum_pass")
    try:
        sim.step(dt)
    finally:
        D.gradient_pass, D.momentum_pass = orig["gradient_pass"], orig["momentum_pass"]
    h = hashlib.sha1()
    if "gradient_pass" in cap:
        a = cap["gradient_pass"]
        orig["gradient_pass"](*a)
        h.update(a[3].tobytes())
        h.update(a[4].tobytes())
    a = cap["momentum_pass"]
    orig["momentum_pass"](*a)
    h.update(a[7].tobytes())
    if a[9].dF.shape[0] > 1:  # fused: G and dF formed in the momentum pass
        h.update(a[5].G.tobytes())
        h.update(a[9].dF.tobytes())
    print(case, "pairs", sim.ref.n_pairs, "fused", "gradient_pass" not in cap, "recon",
          type(a[1]).__name__, "normal", type(a[2]).__name__, "checksum", h.hexdigest()[:16], flush=True)
    out = {name: [] for name in cap}
    for r in range(rounds):
        line = []
        for name, args in cap.items():
            fn = orig[name]
            _callgrind("-i", "on")
            _callgrind("-z")
            t0 = time.process_time()
            for _ in range(reps):
                fn(*args)
            us = 1e6 * (time.process_time() - t0) / reps
            _callgrind("-d", f"{name}-round{r}")
            _callgrind("-i", "off")
            out[name].append(us)
            line.append(f"{name} {us:.1f} us")
        print("round", r, *line, flush=True)
    return out


def steps(n, case="plate"):
    """CPU and wall time per step of ``n`` CFL steps of ``case`` and the state's checksum."""
    sim = build(case)
    sim.threads = None
    dt = sim.stable_dt()
    for _ in range(3):
        sim.step(dt)
    t0, w0 = time.process_time(), time.perf_counter()
    for _ in range(n):
        sim.step(dt)
    cpu, wall = (time.process_time() - t0) / n, (time.perf_counter() - w0) / n
    digest = hashlib.sha1(np.ascontiguousarray(sim.U).tobytes()).hexdigest()[:16]
    print(case, f"cpu {1e6 * cpu:.1f} us/step wall {1e6 * wall:.1f} us/step checksum {digest}", flush=True)
    return cpu, wall, digest


def main(argv):
    usage = "usage: python -m solver.benchmarks.pair_kernels {kernels CASE REPS [ROUNDS] | steps STEPS [CASE]}"
    try:
        if argv[0] == "kernels":
            kernels(argv[1], int(argv[2]), int(argv[3]) if len(argv) > 3 else 3)
        elif argv[0] == "steps":
            steps(int(argv[1]), argv[2] if len(argv) > 2 else "plate")
        else:
            raise ValueError(argv[0])
    except (IndexError, ValueError) as e:
        print(f"{usage}\n(got {argv!r}: {e})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
