"""``solidsph bench convergence``: observed orders on the low-dispersion cube.

For 2-D (plane strain, the shear mode ``A = −B``) and 3-D, with and without linear
reconstruction, for each ``h/Δx``: the RMS-over-half-a-period relative L2 errors of velocity
and stress (`solver.analysis.cube_convergence`, the same measure as the tests) and the
observed orders between consecutive resolutions (`solver.analysis.observed_orders`).
"""

from __future__ import annotations

import time

from solver.analysis import cube_convergence, observed_orders
from solver.benchmarks import geometry_cases
from solver.benchmarks.common import (
    Report,
    figure,
    float_list,
    fmt,
    int_list_option,
    log,
    md_table,
    set_threads,
)

HELP = "second-order convergence of the low-dispersion cube (2-D and 3-D)"
OPTIONS = (
    int_list_option("--resolutions", "2-D resolutions 1/dx (default 4,8,16,32; the geometry cases 8,16,32)"),
    int_list_option("--resolutions-3d", "3-D cube resolutions (default 4,8,16; 32 costs ~70 s)"),
    (("--h-factors",), dict(type=float_list, default=None, metavar="X,X",
                            help="h/dx values (default 1.3,1.6)")),
    int_list_option("--box-resolutions", "compressive-traction box resolutions (default 6,8,12; "
                                         "tiny 6; empty: leave the box out)"),
)


def from_args(args):
    tiny = args.tiny
    report = run(resolutions_2d=_given(args.resolutions, [4, 8] if tiny else [4, 8, 16, 32]),
                 resolutions_3d=_given(args.resolutions_3d, [4] if tiny else [4, 8, 16]),
                 h_factors=args.h_factors or ([1.3] if tiny else [1.3, 1.6]), threads=args.threads,
                 boundaries=((8, 16), (10, 20)) if tiny else ((16, 32, 64), (25, 50, 100)),
                 compression=_box(_given(args.box_resolutions, [6] if tiny else [6, 8, 12]), tiny))
    # jittered cube, free disc, free sphere (left out with an empty --resolutions-3d)
    return geometry_cases.extend(report, tiny, args.resolutions, args.resolutions_3d)


def _given(value, default):
    return default if value is None else value


def _box(resolutions, tiny):
    """The compressive-traction box's arguments (`solver.benchmarks.compression_box.report`),
    None to leave it out."""
    return dict(resolutions=tuple(resolutions), degrees=(2, 4) if tiny else (4, 6, 8)) if resolutions else None


def run(resolutions_2d=(4, 8, 16, 32), resolutions_3d=(4, 8, 16), h_factors=(1.3, 1.6),
        dims=(2, 3), threads=None, boundaries=None, compression=None):
    nthreads = set_threads(threads)
    cases = []
    for dim in dims:
        res = list(resolutions_2d if dim == 2 else resolutions_3d)
        if not res:
            continue
        for h in h_factors:
            for recon in (True, False):
                log(f"convergence: dim {dim}, h/dx {h}, reconstruction {recon}, 1/dx {res}")
                t0 = time.perf_counter()
                rows = cube_convergence(res, dim=dim, reconstruction=recon, h_factor=h)
                ev = [r["velocity"] for r in rows]
                es = [r["stress"] for r in rows]
                cases.append(dict(
                    dim=dim, h_factor=h, reconstruction=recon, resolutions=res,
                    particles=[r["particles"] for r in rows], steps=[r["steps"] for r in rows],
                    wall_s=[r["wall"] for r in rows], velocity_error=ev, stress_error=es,
                    velocity_order=list(observed_orders(res, ev)) if len(res) > 1 else [],
                    stress_order=list(observed_orders(res, es)) if len(res) > 1 else [],
                    total_s=time.perf_counter() - t0))
    headers = ["dim", "h/dx", "reconstruction", "1/dx", "velocity error", "velocity orders",
               "stress error", "stress orders", "wall s"]
    rows = []
    for c in cases:
        rows.append([str(c["dim"]), fmt(c["h_factor"]), "yes" if c["reconstruction"] else "no",
                     ", ".join(map(str, c["resolutions"])),
                     ", ".join(fmt(e) for e in c["velocity_error"]),
                     ", ".join(f"{o:.2f}" for o in c["velocity_order"]),
                     ", ".join(fmt(e) for e in c["stress_error"]),
                     ", ".join(f"{o:.2f}" for o in c["stress_order"]),
                     fmt(sum(c["wall_s"]))])
    md = ("Low-dispersion cube (linear elastic rubber, symmetry / skew-symmetry planes): "
          "volume-weighted L2 errors of v and sigma relative to the exact amplitude, RMS over "
          "21 frames across half a shear period; orders between consecutive resolutions. "
          f"{nthreads} numba threads.\n\n" + md_table(headers, rows) + "\n")
    extra = {}
    if boundaries:  # the free strip and the driven wave (solver.benchmarks.boundary_cases)
        from solver.benchmarks.boundary_cases import report

        bmd, extra = report(*boundaries)
        md += "\n" + bmd
    if compression is not None:  # keyword arguments of solver.benchmarks.compression_box.report
        from solver.benchmarks.compression_box import report as box_report

        bmd, box = box_report(**compression)
        md += "\n" + bmd
        extra = {**extra, **box}
    fig, ax = figure(len({c['dim'] for c in cases}) or 1, 2, w=5.0, h=3.8)
    dim_row = {d: i for i, d in enumerate(sorted({c["dim"] for c in cases}))}
    for c in cases:
        i = dim_row[c["dim"]]
        lab = f"h/dx={c['h_factor']}, {'recon' if c['reconstruction'] else 'no recon'}"
        ls = "-" if c["reconstruction"] else "--"
        for j, key in enumerate(("velocity_error", "stress_error")):
            ax[i, j].loglog(c["resolutions"], c[key], ls, marker="o", label=lab)
            ax[i, j].set_title(f"{c['dim']}-D {key.split('_')[0]}")
            ax[i, j].set_xlabel("1/dx")
            ax[i, j].set_ylabel("relative L2 error (RMS)")
    for axrow in ax:
        for a in axrow:
            if a.lines:
                r = a.lines[0].get_xdata()
                e0 = min(line.get_ydata()[0] for line in a.lines)
                a.loglog(r, [e0 * (r[0] / x) ** 2 for x in r], ":", color="grey", label="slope 2")
                a.legend(fontsize=7)
                a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return Report("convergence", md, {"cases": cases, "threads": nthreads, **extra},
                  {"convergence.png": fig})
