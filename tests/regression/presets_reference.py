"""Regression references: every preset at a small resolution, a few steps, stored numbers.

Like TrixiParticles' validation references: ``compute(name)`` runs the preset (its smallest
allowed resolution, a short end time, the CFL step) for `STEPS` steps and returns its
energies, momenta, probes and checksums of the final state vector; ``reference.json`` holds
the values of the commit that wrote it. ``tests/regression/test_regression.py`` compares
every preset against them at `RTOL` relative: a refactoring that changes a result fails it.

Regenerate (only for a deliberate change of results, said in the commit message)::

    .venv/bin/python -m tests.regression.presets_reference
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

STEPS = 6
RTOL = 1e-12
# longer runs where six steps do not reach the physics that a change could break: crack
# insertion (forced and by the strength criterion), plastic flow past the first contact
LONG = {
    "prescribed_speed_crack@long": ("prescribed_speed_crack", {}, 60),
    "kalthoff_winkler@long": ("kalthoff_winkler", {}, 150),
    "taylor_bar@long": ("taylor_bar", {}, 100),
    "twisting_column@long": ("twisting_column", {}, 100),
}
REFERENCE = Path(__file__).with_name("reference.json")


def _checksums(U: np.ndarray) -> dict:
    """Three sums of the flat state: plain, absolute and weighted by a fixed sequence, so a
    permutation or a sign flip is caught, not only a change of the total."""
    U = np.asarray(U, dtype=np.float64).ravel()
    w = np.sin(np.arange(U.size) * 0.618034 + 0.1)
    return {"sum": float(U.sum()), "abs": float(np.abs(U).sum()), "weighted": float(w @ U),
            "size": int(U.size)}


def cases() -> list[str]:
    """Every shipped preset (six steps) and the `LONG` runs."""
    from solver import presets

    return sorted(presets.available()) + sorted(LONG)


def compute(case: str) -> dict:
    from solver import observers as O
    from solver import presets
    from solver.simulation import Simulation

    name, overrides, steps = LONG.get(case, (case, {}, STEPS))
    pr = presets.load(name)
    P = pr.resolve(dict(overrides, resolution=pr.params["resolution"].lo))
    sim = Simulation(pr.build(P))
    for _ in range(steps):
        sim.step()
    out = {
        "resolution": P["resolution"], "n": int(sim.n), "steps": int(sim.step_count),
        "t": float(sim.t), "dt": float(sim.dt),
        "kinetic_energy": O.kinetic_energy(sim), "strain_energy": O.strain_energy(sim),
        "ballistic_energy": O.ballistic_energy(sim), "external_work": O.external_work(sim),
        "linear_momentum": O.linear_momentum(sim).tolist(),
        "angular_momentum": O.angular_momentum(sim).tolist(),
        "state": _checksums(sim.U[: sim.U.size]),
        "von_mises": _checksums(O.von_mises(sim)),
    }
    if getattr(sim, "plastic", False):
        out["plastic_work"] = O.plastic_work(sim)
    if getattr(sim, "fracture", None) is not None:
        out["fracture_dissipation"] = O.fracture_dissipation(sim)
        out["cracked"] = int(np.count_nonzero(sim.crack)) if hasattr(sim, "crack") else None
    probes = {}
    for pname, fn in (sim.scene.probes or {}).items():
        probes[pname] = float(fn(sim))
    out["probes"] = probes
    return out


def flatten(d: dict, prefix="") -> dict:
    """``{"a": {"b": 1}, "c": [2, 3]}`` -> ``{"a.b": 1, "c[0]": 2, "c[1]": 3}``."""
    flat = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(flatten(v, key + "."))
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                flat[f"{key}[{i}]"] = x
        else:
            flat[key] = v
    return flat


def differences(got: dict, ref: dict, rtol: float = RTOL) -> list[str]:
    """What differs beyond ``rtol`` (relative to the larger magnitude of a pair, with an
    absolute floor of ``rtol`` times the largest magnitude of the same group)."""
    g, r = flatten(got), flatten(ref)
    bad = [f"{k}: missing now" for k in r if k not in g] + [f"{k}: new" for k in g if k not in r]
    scale = max((abs(v) for v in r.values() if isinstance(v, float) and math.isfinite(v)),
                default=1.0)
    for k in r.keys() & g.keys():
        a, b = g[k], r[k]
        if isinstance(b, float) or isinstance(a, float):
            if a is None or b is None:
                if a is not b:
                    bad.append(f"{k}: {a!r} against {b!r}")
                continue
            if math.isnan(a) or math.isnan(b):  # a probe undefined so far (no crack yet)
                if not (math.isnan(a) and math.isnan(b)):
                    bad.append(f"{k}: {a!r} against {b!r}")
                continue
            tol = rtol * max(abs(a), abs(b)) + 1e-300
            # components that vanish by symmetry are compared against the group's scale
            if max(abs(a), abs(b)) < 1e-9 * scale:
                tol = rtol * scale
            if not (abs(a - b) <= tol) :
                bad.append(f"{k}: {a!r} against {b!r} (rel {abs(a - b) / max(abs(b), 1e-300):.3g})")
        elif a != b:
            bad.append(f"{k}: {a!r} against {b!r}")
    return sorted(bad)


def main():
    ref = {case: compute(case) for case in cases()}
    REFERENCE.write_text(json.dumps(ref, indent=1, sort_keys=True) + "\n")
    print(f"wrote {REFERENCE} ({len(ref)} presets)")


if __name__ == "__main__":
    main()
