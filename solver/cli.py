"""The ``solidsph`` command line (also ``python -m solver``).

Exit status: 0 success; 2 invalid input (nothing run, nothing written or overwritten);
3 numerical failure (the run stopped with a diagnosis, the frames so far are kept in a file
whose ``status`` is ``failed: ...``). See ``../shared/spec/interfaces.md``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_INPUT, EXIT_NUMERICAL = 0, 2, 3


class InputError(Exception):
    """Bad user input: printed as ``error: ...`` with exit status 2."""


def _parser(full_bench=False):
    """The argument parser; the benchmarks' own options only with ``full_bench`` (they are
    declared by the benchmark modules, which import numba: only a ``bench`` command pays)."""
    p = argparse.ArgumentParser(prog="solidsph", description="Stabilised total-Lagrangian SPH for solid dynamics.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("presets", help="list the presets")
    s = sub.add_parser("show", help="a preset's parameters")
    s.add_argument("preset")
    for name, hlp in (("check", "validate parameters and build the scene without running"),
                      ("run", "run headless and write a result set")):
        r = sub.add_parser(name, help=hlp)
        r.add_argument("preset")
        r.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                       help="override one parameter (repeatable; dotted names)")
        r.add_argument("--params", metavar="FILE.toml", help="parameters from a TOML file (--set wins)")
        if name == "run":
            r.add_argument("--out", metavar="FILE.nc", help="result set (default results/<preset>-<timestamp>.nc)")
            r.add_argument("--vtk", metavar="DIR", help="also write ParaView files (.vtp per frame + .pvd)")
            r.add_argument("--overwrite", action="store_true", help="replace existing output")
            r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
            r.add_argument("--complevel", type=int, default=1, choices=range(0, 10), metavar="0-9",
                           help="zlib level of the result set (default 1)")
    sv = sub.add_parser("serve", help="the browser workbench")
    sv.add_argument("preset", nargs="?", default="twisting_column")
    sv.add_argument("--host", default="127.0.0.1")
    sv.add_argument("--port", type=int, default=8080)
    b = sub.add_parser("bench", help="benchmarks (table, PNG figures and JSON into --out)",
                       description="Benchmarks. Each (but throughput) writes NAME.md, NAME.json and "
                                   "PNG figures into --out (default bench-out/NAME/) and prints the "
                                   "table. See docs/benchmarks.md.")
    _bench_parsers(b, full_bench)
    return p


def _bench_parsers(b, full):
    """One sub-command per registered benchmark (`solver.benchmarks.BENCHMARKS`), each with
    the common options and, with ``full``, the options its module declares."""
    from solver import benchmarks

    sub = b.add_subparsers(dest="name", metavar="NAME", required=True)
    for name in benchmarks.NAMES:
        mod = benchmarks.load(name) if full else None
        n = sub.add_parser(name, help=mod.HELP if mod else None)
        n.add_argument("--out", metavar="DIR", help="output folder (default bench-out/NAME/)")
        n.add_argument("--threads", type=int, default=None,
                       help="numba threads (default: all cores; work-precision: 1)")
        n.add_argument("--tiny", action="store_true", help="smallest sizes (smoke test, seconds)")
        for flags, kw in (mod.OPTIONS if mod else ()):
            n.add_argument(*flags, **kw)


def _fmt(value):
    """A value as the user gave it, for a message: strings quoted, booleans as true/false."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    return str(value)


def load_preset(name):
    """Public seam (CLI and workbench): `solver.presets.load`, with every failure an `InputError` naming PRESET and the value."""
    from solver import presets
    from solver.params import ParameterError

    try:
        return presets.load(name)
    except ParameterError as e:
        msg = e.message
        lead = f"preset {name!r} "
        if msg.startswith(lead):  # "preset 'x' not found; allowed: ..."
            msg = msg[len(lead):]
        if not msg.startswith("not found"):
            msg = f"cannot be used: {msg}; allowed: a preset name or a preset .py file"
        raise InputError(f"parameter 'PRESET': value {name!r} {msg}") from None
    except Exception as e:  # a preset file that does not import (syntax error, ...)
        raise InputError(f"parameter 'PRESET': value {name!r} cannot be loaded "
                         f"({type(e).__name__}: {e}); allowed: a preset name or a preset .py file "
                         f"defining PARAMETERS and build(P)") from None


def _parse_sets(items):
    """``--set`` items -> dict, with messages naming '--set' and the item given."""
    from solver.params import parse_set_args

    for item in items:
        name = item.partition("=")[0].strip()
        if "=" not in item or not name:
            problem = "has no '='" if "=" not in item else "has an empty parameter name"
            raise InputError(f"parameter '--set': value {item!r} {problem}; allowed: NAME=VALUE "
                             f"(e.g. --set material.poisson_ratio=0.3)")
    return parse_set_args(items)


def _load_params_file(path):
    """``--params FILE.toml`` -> dict, with messages naming '--params' and the file."""
    from solver.params import ParameterError, load_toml

    if not Path(path).is_file():
        what = "is a directory" if Path(path).is_dir() else "does not exist"
        raise InputError(f"parameter '--params': value {path!r} {what}; allowed: an existing TOML file")
    try:
        return load_toml(path)
    except ParameterError as e:
        msg = e.message
        lead = f"{os.fspath(path)}: "
        if msg.startswith(lead):  # "FILE: line L, column C: invalid TOML: ...; allowed: ..."
            msg = msg[len(lead):]
        raise InputError(f"parameter '--params': value {path!r}: {msg}") from None


def resolve_args(args):
    """Public seam (CLI and workbench): ``(preset, P, overrides)`` from parsed arguments
    (``preset``, ``sets``, ``params``); every failure an `InputError` with the CLI's message."""
    from solver.params import ParameterError, UnknownParameterError, merge_overrides

    preset = load_preset(args.preset)
    sets = _parse_sets(args.sets)
    toml = _load_params_file(args.params) if args.params else {}
    overrides = merge_overrides(toml, sets)
    try:
        P = preset.resolve(overrides)
    except ParameterError as e:
        where = ""
        if e.name is not None and e.name not in sets and e.name in toml:
            where = f" (given in {args.params})"
        if isinstance(e, UnknownParameterError):
            hint = (f"did you mean: {', '.join(e.suggestions)}?; " if e.suggestions else "")
            raise InputError(
                f"parameter '{e.name}': value {_fmt(e.value)} not applied: preset '{preset.name}' "
                f"has no such parameter{where}; {hint}allowed: one of {e.allowed}") from None
        raise InputError(f"{e.message}{where}") from None
    return preset, P, overrides


def build_simulation(preset, P, overrides=None):
    """Public seam (CLI and workbench): the `Simulation`, build failures as `InputError`."""
    from solver.materials import MaterialError
    from solver.params import ParameterError
    from solver.simulation import SceneError, Simulation

    try:
        scene = preset.build(P)
        return Simulation(scene)
    except (ParameterError, SceneError, MaterialError) as e:
        raise InputError(str(e)) from None
    except ValueError as e:
        # A preset that cannot build its scene for these (individually valid) values,
        # e.g. a resolution that does not divide its geometry.
        given = ", ".join(f"{k}={_fmt(v)}" for k, v in (overrides or {}).items()) or "the defaults"
        raise InputError(f"parameter 'PRESET': value {preset.name!r} cannot build its scene with "
                         f"{given} ({e}); allowed: values for which the preset's geometry is "
                         f"consistent (see 'solidsph show {preset.name}')") from None


def cmd_presets(args):
    from solver import presets

    items = presets.available()
    width = max(len(n) for n in items)
    for name in items:
        print(f"{name:<{width}}  {presets.load(name).description}")
    return EXIT_OK


def cmd_show(args):
    pr = load_preset(args.preset)
    print(pr.doc)
    print()
    for line in pr.params.describe():
        print(line)
    return EXIT_OK


def cmd_check(args):
    preset, P, overrides = resolve_args(args)
    sim = build_simulation(preset, P, overrides)
    print(f"ok: preset {preset.name}: {sim.n} particles, {sim.ref.Xall.shape[0] - sim.n} ghosts, "
          f"{sim.ref.n_pairs} pairs, dim {sim.dim}, dt {sim.stable_dt():.4g} s, "
          f"fields {', '.join(n for n, _ in sim.layout)}")
    return EXIT_OK


def _default_out(name):
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("results") / f"{name}-{stamp}.nc"


def _check_outputs(out, vtk_dir, prefix, overwrite):
    """Refuse bad output paths before anything is built or written (exit status 2)."""
    if out.suffix != ".nc":
        raise InputError(f"parameter '--out': value {str(out)!r} does not end in .nc; "
                         f"allowed: a path ending in .nc")
    if out.is_dir():
        raise InputError(f"parameter '--out': value {str(out)!r} is a directory; "
                         f"allowed: a file path ending in .nc")
    if out.exists() and not overwrite:
        raise InputError(f"parameter '--out': value {str(out)!r} exists; "
                         f"allowed: a new path, or add --overwrite")
    if vtk_dir is None:
        return
    d = Path(vtk_dir)
    if d.exists() and not d.is_dir():
        raise InputError(f"parameter '--vtk': value {vtk_dir!r} is a file, not a directory; "
                         f"allowed: a directory (new or existing)")
    if d.is_dir() and not overwrite and ((d / f"{prefix}.pvd").exists()
                                         or any(d.glob(f"{prefix}_*.vtp"))):
        raise InputError(f"parameter '--vtk': value {vtk_dir!r} already holds a '{prefix}' series; "
                         f"allowed: another directory, or add --overwrite")


def cmd_run(args):
    import numpy as np

    import solver
    from solver import observers as O
    from solver.export.netcdf import ResultWriter
    from solver.export.vtk import VTKWriter
    from solver.simulation import Callback, NumericalFailure

    preset, P, overrides = resolve_args(args)
    out = Path(args.out) if args.out else _default_out(preset.name)
    _check_outputs(out, args.vtk, preset.name, args.overwrite)
    sim = build_simulation(preset, P, overrides)
    t_end, nframes = P["t_end"], P["frames"]
    times = np.linspace(0.0, t_end, nframes)
    probes = dict(sim.scene.probes)
    static = {"X": sim.X, "volume": sim.volume, "mass": sim.mass, "body": sim.body}
    vtk = None
    if args.vtk:
        try:
            vtk = VTKWriter(args.vtk, prefix=preset.name, overwrite=args.overwrite)
        except (FileExistsError, OSError) as e:
            raise InputError(f"parameter '--vtk': value {args.vtk!r} cannot be used ({e}); "
                             f"allowed: a directory without a '{preset.name}' series, or add --overwrite") from None
    try:
        writer = ResultWriter(out, preset=preset.name, parameters=dict(P), static=static, dim=sim.dim,
                              overwrite=args.overwrite, complevel=args.complevel,
                              solver_version=solver.__version__,
                              title=f"solidsph {preset.name}: {preset.description}")
    except (FileExistsError, OSError) as e:
        raise InputError(f"parameter '--out': value {str(out)!r} cannot be written ({e}); "
                         f"allowed: a new, writable path ending in .nc, or add --overwrite") from None

    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=t_end, unit="s", unit_scale=False, disable=None, leave=False,
                   bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} s [{elapsed}<{remaining}{postfix}]")
    wall0 = time.perf_counter()
    state = {"last_t": 0.0}

    def on_frame(s):
        t0 = time.perf_counter()
        fr = O.frame(s)
        for name, fn in probes.items():
            fr[f"probe_{name}"] = float(fn(s))
        writer.append(fr)
        if vtk is not None:
            vtk.append_frame(fr)  # probes go to field data
        state["output"] = state.get("output", 0.0) + time.perf_counter() - t0

    def on_progress(s):
        if bar is not None:
            bar.update(s.t - state["last_t"])
            state["last_t"] = s.t
            el = time.perf_counter() - wall0
            bar.set_postfix_str(f"steps={s.step_count}, {s.step_count / max(el, 1e-9):.0f} steps/s")

    cbs = [Callback(on_frame, times=times), Callback(on_progress, wall_interval=0.2)]
    status = EXIT_OK
    try:
        sim.run(t_end, cbs)
    except NumericalFailure as e:
        writer.fail(str(e))
        if vtk is not None:
            vtk.close()
        if bar is not None:
            bar.close()
        print(f"numerical failure: {e}; frames so far kept in {out} (status 'failed')", file=sys.stderr)
        return EXIT_NUMERICAL
    except KeyboardInterrupt:
        writer.fail("interrupted by the user")
        if vtk is not None:
            vtk.close()
        print(f"interrupted; frames so far kept in {out}", file=sys.stderr)
        return 130
    except BaseException as e:
        writer.fail(f"{type(e).__name__}: {e}")
        raise
    if bar is not None:
        bar.close()
    writer.close("complete")
    if vtk is not None:
        vtk.close()
    wall = time.perf_counter() - wall0
    if not args.quiet:
        print(f"{preset.name}: t = {sim.t:.6g} s in {sim.step_count} steps, {sim.n} particles, "
              f"{wall:.2f} s wall ({sim.step_count / max(wall, 1e-9):.0f} steps/s), "
              f"ballistic energy {O.ballistic_energy(sim):.6g}, {nframes} frames -> {out}"
              + (f" and {args.vtk}" if args.vtk else "")
              + f" (output {100 * state.get('output', 0.0) / max(wall, 1e-9):.1f} % of the run)")
    return status


def cmd_serve(args):
    """``solidsph serve``: the workbench registers itself (entry point group
    ``solidsph.commands``, name ``serve``, in pyproject.toml), so `solver` never imports `app`."""
    from importlib.metadata import entry_points

    found = [ep for ep in entry_points(group="solidsph.commands") if ep.name == "serve"]
    if not found:
        print("error: the browser workbench is not installed (no 'serve' in the entry point "
              "group solidsph.commands: install the project, e.g. make serve); use "
              "'solidsph run' for headless runs", file=sys.stderr)
        return 1
    return found[0].load()(args)


def _bench_argv(args):
    """The ``bench`` command line, rebuilt from the options that differ from their defaults."""
    defaults = vars(_parser(full_bench=True).parse_args(["bench", args.name]))
    out = ["bench", args.name]
    for key, val in vars(args).items():
        if key in ("command", "name") or val == defaults.get(key):
            continue
        opt = "--" + key.replace("_", "-")
        if val is True:
            out.append(opt)
        elif isinstance(val, list):
            out += [opt, ",".join(str(v) for v in val)]
        else:
            out += [opt, str(val)]
    return out


def cmd_bench(args):
    """``solidsph bench NAME``: the registered benchmark's `from_args` (`solver.benchmarks`)."""
    from solver import benchmarks

    mod = benchmarks.load(args.name)
    if not getattr(mod, "WRITES_REPORT", True):
        return mod.from_args(args)
    out = Path(args.out) if args.out else Path("bench-out") / args.name
    if out.exists() and not out.is_dir():
        raise InputError(f"parameter '--out': value {str(out)!r} is a file; allowed: a directory")
    from solver.benchmarks.common import machine

    started = time.perf_counter()
    info = machine()  # the commit and the load when the benchmark starts
    report = mod.from_args(args)
    paths = report.save(out, argv=_bench_argv(args), started=started, info=info)
    print(report.markdown)
    print(f"written: {', '.join(str(p) for p in paths)}")
    return report.status


COMMANDS = {"presets": cmd_presets, "show": cmd_show, "check": cmd_check, "run": cmd_run,
            "serve": cmd_serve, "bench": cmd_bench}


def run_cli(argv=None) -> int:
    """Run one command and return its exit status (argparse usage errors exit with 2)."""
    from solver.params import ParameterError

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser(full_bench="bench" in argv[:1])
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help(sys.stderr)
        return EXIT_INPUT
    try:
        return COMMANDS[args.command](args)
    except (InputError, ParameterError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT


def main(argv=None):
    """The ``solidsph`` entry point: run the command and exit with its status.

    Always ends in ``SystemExit`` (as argparse does on a usage error), so that
    ``python -m solver``, the console script and a preset's ``main(["run", __file__])``
    all give the same exit status. Use `run_cli` to get the status as a return value.
    """
    sys.exit(run_cli(argv))


if __name__ == "__main__":
    main()
