"""``solidsph bench features``: what a scene pays for what it uses.

Time per RK2 step of the same 3-D block (free, random smooth initial velocity) for each
combination of

* material: ``linear_elastic`` (carries neither ``H`` nor ``J``), ``neo_hookean`` (``J``),
  ``mooney_rivlin`` (``H`` and ``J``), ``hencky_von_mises`` (plasticity: a return map per
  particle and stage, internal variables committed once per step; yield 10 kPa so the
  block really yields);
* stabilisation: none (central), upwind piecewise constant, upwind reconstructed,
  + Barth–Jespersen limiter, + ``J`` dissipation;
* angular-momentum projection off / on.

Features are compile-time records (`solver.rhs`), so a feature that is off should cost
nothing; two checks of that are in the table: ``J`` dissipation requested for a material that
does not carry ``J`` (linear elastic: the kernel is not run) against not requested, and the
projection requested with no upwind dissipation (it is skipped). Elastic materials compile
kernels without the return map (`solver.materials.stress_with_state` dispatches at compile
time), so their rows are what a scene without plasticity pays.

Fracture (linear elastic, upwind reconstructed, no projection): off (no crack state at all)
against on with a strength never reached (``sigma_max = 1e30``: the maximum principal stress
of every particle is evaluated once per step, nothing cracks). A scene without fracture runs
exactly the kernels it ran before fracture existed (cut pairs are zero pair vectors, not a
branch), so "off" is the cost of a scene that does not use it.
"""

from __future__ import annotations

import time

import numpy as np

from solver.benchmarks.common import Report, figure, fmt, log, md_table, set_threads

MATERIALS = ("linear_elastic", "neo_hookean", "mooney_rivlin", "hencky_von_mises")
STABS = {
    "none": dict(kind="none"),
    "upwind constant": dict(kind="upwind", reconstruction=False),
    "upwind reconstructed": dict(kind="upwind", reconstruction=True),
    "+ limiter": dict(kind="upwind", reconstruction=True, limiter=True),
    "+ J dissipation": dict(kind="upwind", reconstruction=True, j_dissipation=True),
}


def _sim(particles, model, stab, projection, fracture=None):
    from solver import materials as M
    from solver.materials import make_material
    from solver.reference import box_particles
    from solver.scene import Scene, Stabilisation
    from solver.simulation import Simulation

    n = max(4, round(particles ** (1 / 3)))
    dx = 1.0 / n
    X, vol = box_particles([0, 0, 0], [1, 1, 1], dx, 3)
    rng = np.random.default_rng(0)
    plastic = dict(yield_stress=1e4, hardening_modulus=1e5) if M.model(model).plastic else {}
    mat = make_material(model, 1100.0, 17e6, 0.45, **plastic)

    def v0(X):
        return 0.5 * np.sin(np.pi * X[:, [1, 2, 0]]) + 0.01 * rng.standard_normal(X.shape)

    return Simulation(Scene(X, vol, dx, 3, mat, [], initial_velocity=v0,
                            stabilisation=Stabilisation(**stab), angular_projection=projection,
                            fracture=fracture))


def time_per_step(sim, steps, repeats=3):
    """Best of ``repeats`` means over ``steps`` steps (first call compiles, not timed)."""
    dt = sim.stable_dt()
    t0 = time.perf_counter()
    sim.step(dt)
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step(dt)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best, first


HELP = "what each feature costs (H, J, plasticity, fracture, limiter, ...) on a 3-D block"
OPTIONS = (
    (("--particles",), dict(type=int, default=32768, help="particles of the 3-D block")),
    (("--steps",), dict(type=int, default=10, help="timed RK2 steps")),
)


def from_args(args):
    return run(particles=1000 if args.tiny else args.particles, steps=2 if args.tiny else args.steps,
               tiny=args.tiny, threads=args.threads)


def run(particles=32768, steps=10, tiny=False, threads=None):
    nthreads = set_threads(threads)
    combos = []
    if tiny:
        combos = [("linear_elastic", "upwind reconstructed", False),
                  ("linear_elastic", "+ J dissipation", False)]
    else:
        combos = [(m, s, p) for m in MATERIALS for s in STABS for p in (False, True)]
    rows = []
    for model, sname, proj in combos:
        rec = dict(material=model, stabilisation=sname, projection=proj)
        try:
            sim = _sim(particles, model, STABS[sname], proj)
            per, first = time_per_step(sim, steps)
            rec.update(per_step_s=per, first_step_s=first, particles=sim.n,
                       fields=", ".join(n for n, _ in sim.layout), projection_active=sim.angular,
                       j_dissipation_active=sim._sJ is not None)
            log(f"features: {model}, {sname}, projection {proj}: {per * 1e3:.2f} ms/step")
        except Exception as e:
            rec.update(per_step_s=None, error=f"{type(e).__name__}: {str(e).splitlines()[0][:160]}")
            log(f"features: {model}, {sname}, projection {proj}: {rec['error']}")
        rows.append(rec)
    # fracture off / on with a strength never reached
    from solver.scene import Fracture

    frac_rows = []
    for label, fr in (("off", None), ("criterion every step, nothing cracks", Fracture(sigma_max=1e30))):
        sim = _sim(particles, "linear_elastic", STABS["upwind reconstructed"], False, fr)
        per, first = time_per_step(sim, steps)
        cracked = int(sim.crack.sum()) if fr is not None else 0
        frac_rows.append(dict(fracture=label, per_step_s=per, first_step_s=first, particles=sim.n,
                              cracked=cracked))
        log(f"features: fracture {label}: {per * 1e3:.2f} ms/step")
    base = {}
    for r in rows:
        if r["stabilisation"] == "upwind reconstructed" and not r["projection"] and r.get("per_step_s"):
            base[r["material"]] = r["per_step_s"]
    ref = base.get("linear_elastic")
    table = []
    for r in rows:
        per = r.get("per_step_s")
        table.append([r["material"], r.get("fields", "-"), r["stabilisation"],
                      "on" if r["projection"] else "off",
                      (per * 1e3) if per else "-",
                      (per / r["particles"] * 1e9) if per else "-",
                      (per / base[r["material"]]) if per and r["material"] in base else "-",
                      (per / ref) if per and ref else "-",
                      r.get("error", "") + ("" if per is None else (
                          ("" if r.get("projection_active") or not r["projection"] else "projection skipped (no upwind)")
                          + ("" if not r["stabilisation"].startswith("+ J") or r.get("j_dissipation_active")
                             else "J dissipation not run (no J carried)")))])
    md = (f"3-D free block, {rows[0].get('particles', particles)} particles, {nthreads} threads, "
          f"best of 3 means over {steps} RK2 steps. 'vs same material' is relative to upwind "
          "reconstructed without projection for that material; 'vs linear' relative to linear "
          "elastic with upwind reconstructed, no projection.\n\n"
          + md_table(["material", "state fields", "stabilisation", "projection", "ms/step",
                      "ns/particle-step", "vs same material", "vs linear", "note"], table) + "\n")
    # absent-feature checks
    checks = []
    le = {(r["stabilisation"], r["projection"]): r.get("per_step_s") for r in rows if r["material"] == "linear_elastic"}
    a, b = le.get(("+ J dissipation", False)), le.get(("upwind reconstructed", False))
    if a and b:
        checks.append(f"J dissipation requested on linear elastic (no J carried) / not requested: {a / b:.3f}")
    nn = {(r["material"], r["projection"]): r.get("per_step_s") for r in rows if r["stabilisation"] == "none"}
    for m in MATERIALS:
        a, b = nn.get((m, True)), nn.get((m, False))
        if a and b:
            checks.append(f"{m}, no upwind: projection requested / not: {a / b:.3f}")
    f0 = frac_rows[0]["per_step_s"]
    md += ("\nFracture (linear elastic, upwind reconstructed, no projection):\n\n"
           + md_table(["fracture", "ms/step", "vs off", "cracked"],
                      [[r["fracture"], r["per_step_s"] * 1e3, r["per_step_s"] / f0, r["cracked"]]
                       for r in frac_rows]) + "\n")
    if checks:
        md += "\nAbsent-feature checks (1.00 = costs nothing): " + "; ".join(checks) + ".\n"
    fig, ax = figure(1, 1, w=9.0, h=4.0)
    labels = [f"{r['material'][:6]}|{r['stabilisation']}|{'P' if r['projection'] else '-'}" for r in rows]
    vals = [(r.get("per_step_s") or 0) * 1e3 for r in rows]
    ax[0, 0].bar(range(len(rows)), vals, color=["C0" if r["material"] == MATERIALS[0] else
                                              ("C1" if r["material"] == MATERIALS[1] else "C2") for r in rows])
    ax[0, 0].set_xticks(range(len(rows)))
    ax[0, 0].set_xticklabels(labels, rotation=75, fontsize=6)
    ax[0, 0].set_ylabel("ms per RK2 step")
    ax[0, 0].grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return Report("features", md, {"rows": rows, "fracture_rows": frac_rows, "threads": nthreads, "checks": checks,
                                   "particles": particles}, {"features.png": fig})


__all__ = ["run", "fmt"]
