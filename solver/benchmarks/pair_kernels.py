"""The pair passes timed on their own, for comparing two source trees (issue 16, item 2).

``python -m solver.benchmarks.pair_kernels kernels CASE REPS [ROUNDS]`` builds ``CASE``
(``plate``: the oscillating plate at its preset defaults; ``plate:key=value,...``: with
parameters set; ``block:N``: the 3-D neo-Hookean block of ``bench throughput`` with N
particles), takes 10 CFL steps, captures the arguments of the next step's first
`gradient_pass`, `upwind_pass` (2-D scenes that form each pair's upwind term once) and
`momentum_pass` calls, and calls each ``REPS`` times per round, printing the process CPU time
per call (µs) and a checksum of the outputs (``G``, ``dF``, the upwind terms ``D``, the force) that
two trees must share to be bit for bit the same. ``... paired CASE REPS [ROUNDS]`` times the
upwind term once per pair (`solver.rhs.upwind_pass` with the reverse slots) against the
per-slot momentum pass and checks they agree bit for bit. ``... steps STEPS [CASE]`` times
whole steps (process CPU time per step) and prints a checksum of the state after them;
``... steps STEPS CASE paired|perslot`` with the upwind term once per pair / per slot
(`Discretisation.set_paired`; without it, the scene's own choice).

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
    names = ("gradient_pass", "upwind_pass", "momentum_pass")
    orig = {name: getattr(D, name) for name in names}

    def capture(name):
        def f(*a):
            cap.setdefault(name, a)
            return orig[name](*a)
        return f

    for name in names:
        setattr(D, name, capture(name))
    try:
        sim.step(dt)
    finally:
        for name in names:
            setattr(D, name, orig[name])
    h = hashlib.sha1()
    if "gradient_pass" in cap:
        a = cap["gradient_pass"]
        orig["gradient_pass"](*a)
        h.update(a[3].tobytes())
        h.update(a[4].tobytes())
    if "upwind_pass" in cap:  # 2-D, each pair's term once: the terms of the owned slots
        a = cap["upwind_pass"]
        a[5].D[:] = 0.0
        orig["upwind_pass"](*a)
        h.update(a[5].D.tobytes())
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


def paired(case, reps, rounds=3):
    """The momentum pass per slot against `upwind_pass` + `momentum_pass` with the reverse
    slots (`solver.rhs.reverse_slots`), on one step's captured arguments: prints whether the
    two give the same force bit for bit and the CPU µs per call of each, ``rounds`` times."""
    import solver.discretisation as D
    from solver import rhs as R

    sim = build(case)
    sim.threads = None
    dt = sim.stable_dt()
    for _ in range(10):
        sim.step(dt)
    cap = []
    orig = D.momentum_pass

    def capture(*a):
        if not cap:
            cap.append(a)
        return orig(*a)

    D.momentum_pass = capture
    try:
        sim.step(dt)
    finally:
        D.momentum_pass = orig
    a = list(cap[0])
    # the per-slot pass (a 2-D simulation captures the reverse slots: set_paired)
    a[4], a[5] = a[4]._replace(rev=R.NO_REVERSE), a[5]._replace(D=R.NO_TERMS)
    pairs = a[4]
    rev = np.empty(pairs.nbr.shape[0], np.int64)
    found = R.reverse_slots(pairs.indptr, pairs.nbr, pairs.Cn, rev)
    b = list(a)
    b[4] = pairs._replace(rev=rev)
    b[5] = a[5]._replace(D=np.zeros((rev.shape[0], 3)))
    b[7], b[8] = np.zeros_like(a[7]), np.zeros_like(a[8])
    orig(*a)
    R.upwind_pass(*b[:6])
    orig(*b)
    same = np.array_equal(a[7], b[7]) and np.array_equal(a[8], b[8])
    print(case, "pairs", rev.shape[0], "with an exact reverse", found, "bit for bit", same, flush=True)
    for _ in range(rounds):
        t0 = time.process_time()
        for _ in range(reps):
            R.upwind_pass(*b[:6])
        t1 = time.process_time()
        for _ in range(reps):
            orig(*b)
        t2 = time.process_time()
        for _ in range(reps):
            orig(*a)
        t3 = time.process_time()
        us = [1e6 * t / reps for t in (t1 - t0, t2 - t1, t3 - t2)]
        print(f"upwind_pass {us[0]:.1f} + momentum_pass(rev) {us[1]:.1f} = {us[0] + us[1]:.1f} us; "
              f"momentum_pass per slot {us[2]:.1f} us", flush=True)
    return same


def steps(n, case="plate", paired_upwind=None):
    """CPU and wall time per step of ``n`` CFL steps of ``case`` and the state's checksum;
    ``paired_upwind`` True / False forms the upwind term once per pair / per slot
    (`solver.discretisation.Discretisation.set_paired`), None keeps the scene's choice
    (once per pair in 2-D without fracture)."""
    sim = build(case)
    sim.threads = None
    if paired_upwind is not None:
        sim.disc.set_paired(paired_upwind)
    return _timed_steps(sim, n, case)


def _timed_steps(sim, n, case):
    dt = sim.stable_dt()
    for _ in range(3):
        sim.step(dt)
    _callgrind("-i", "on")
    _callgrind("-z")
    t0, w0 = time.process_time(), time.perf_counter()
    for _ in range(n):
        sim.step(dt)
    cpu, wall = (time.process_time() - t0) / n, (time.perf_counter() - w0) / n
    _callgrind("-d", "steps")
    _callgrind("-i", "off")
    digest = hashlib.sha1(np.ascontiguousarray(sim.U).tobytes()).hexdigest()[:16]
    print(case, f"cpu {1e6 * cpu:.1f} us/step wall {1e6 * wall:.1f} us/step checksum {digest}", flush=True)
    return cpu, wall, digest


def main(argv):
    usage = ("usage: python -m solver.benchmarks.pair_kernels {kernels CASE REPS [ROUNDS] | paired CASE REPS [ROUNDS]"
             " | steps STEPS [CASE [paired|perslot]]}")
    try:
        if argv[0] == "kernels":
            kernels(argv[1], int(argv[2]), int(argv[3]) if len(argv) > 3 else 3)
        elif argv[0] == "paired":
            paired(argv[1], int(argv[2]), int(argv[3]) if len(argv) > 3 else 3)
        elif argv[0] == "steps":
            mode = {"paired": True, "perslot": False}
            if len(argv) > 3 and argv[3] not in mode:
                raise ValueError(argv[3])
            steps(int(argv[1]), argv[2] if len(argv) > 2 else "plate", mode.get(argv[3]) if len(argv) > 3 else None)
        else:
            raise ValueError(argv[0])
    except (IndexError, ValueError) as e:
        print(f"{usage}\n(got {argv!r}: {e})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
