"""Warm numba's on-disk cache for every shipped preset: ``python -m solver.warm``.

The kernels are compiled with ``cache=True``: the first process that needs a specialisation
(material record x feature records x dimension) compiles it and writes it to ``__pycache__``
beside the source; later processes load it in well under a second. A fresh clone therefore
pays 15-40 s of compilation on its first ``solidsph run`` or Run press. ``make`` runs this
module once after installing (the ``.venv/.installed`` stamp), so that the first run a user
starts loads compiled kernels instead.

What it does is what ``solidsph run PRESET`` does, at each preset's coarsest resolution for
one short step with two frames (so the set-up, the stepping, the observers of a frame and
the result-set writer all meet their kernels): the specialisations depend on types, never
on sizes, so the preset's default resolution then finds them all in the cache.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def warm_preset(name, outdir) -> tuple[int, float]:
    """Run preset ``name`` for one step at its coarsest resolution (``solidsph run`` path).

    Returns ``(exit status, wall seconds)``; the result set goes to ``outdir`` (thrown away).
    """
    from solver import presets
    from solver.cli import run_cli

    pr = presets.load(name)
    lo = pr.params["resolution"].lo if "resolution" in pr.params else None
    sets = ["t_end=1e-9", "frames=2"] + ([f"resolution={int(lo)}"] if lo is not None else [])
    argv = ["run", name, "--quiet", "--overwrite", "--out", str(Path(outdir) / f"{name}.nc")]
    for s in sets:
        argv += ["--set", s]
    t0 = time.perf_counter()
    status = run_cli(argv)
    return status, time.perf_counter() - t0


def main(argv=None) -> int:
    from solver import presets

    ap = argparse.ArgumentParser(prog="python -m solver.warm", description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="presets to warm (default: every shipped preset)")
    args = ap.parse_args(argv)
    known = presets.available()
    names = args.names or list(known)
    unknown = [n for n in names if n not in known]
    if unknown:
        print(f"error: parameter 'names': unknown preset(s) {', '.join(unknown)}; allowed: "
              f"{', '.join(known)}", file=sys.stderr)
        return 2
    failed = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="solidsph-warm-") as tmp:
        for name in names:
            status, wall = warm_preset(name, tmp)
            print(f"warm {name}: {wall:.1f} s" + ("" if status == 0 else f" (exit {status})"),
                  flush=True)
            if status != 0:
                failed.append(name)
    print(f"numba cache warmed for {len(names) - len(failed)} of {len(names)} presets in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
