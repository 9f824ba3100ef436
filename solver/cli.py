"""The ``solidsph`` command line (also ``python -m solver``).

Exit status: 0 success; 2 invalid input (nothing run, nothing created, emptied or
overwritten: every input, the output paths included, is checked before any writer is made);
3 numerical failure (the run stopped with a diagnosis, the frames so far are kept in a file
whose ``status`` is ``failed: ...``); 4 an output could not be written (disk full, file-size
limit, I/O error: the message names the file and the cause, the file keeps every frame
completed before the fault and ``status = failed: cannot write ...``); 130 / 143 interrupted by SIGINT / SIGTERM (the frames
so far kept, ``status`` ``failed: interrupted by the user`` / ``failed: terminated``). See
``../shared/spec/interfaces.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from solver.session import InputError, build_simulation, load_preset, resolve

EXIT_OK, EXIT_INPUT, EXIT_NUMERICAL, EXIT_OUTPUT = 0, 2, 3, 4
EXIT_SIGINT, EXIT_SIGTERM = 130, 143  # 128 + the signal number

__all__ = ["InputError", "build_simulation", "load_preset", "main", "resolve", "run_cli"]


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
            r.add_argument("--out", metavar="FILE.nc", help="result set (default results/<preset>-<YYYYmmdd-HHMMSS-us>.nc)")
            r.add_argument("--vtk", metavar="DIR", help="also write ParaView files (.vtp per frame + .pvd)")
            r.add_argument("--overwrite", action="store_true", help="replace existing output")
            r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
            r.add_argument("--complevel", type=int, default=1, choices=range(0, 10), metavar="0-9",
                           help="zlib level of the result set (default 1)")
    sv = sub.add_parser("serve", help="the browser workbench")
    sv.add_argument("preset", nargs="?", default="twisting_column")
    sv.add_argument("--host", default="127.0.0.1")
    sv.add_argument("--port", type=int, default=8080, help="page port (the 3-D view takes the next)")
    sv.add_argument("--token", help="token required on every request (default: none on "
                                    "loopback, a generated one for any other --host)")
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
    if pr.expected:  # what `solidsph run` compares the probes' final values with
        print()
        print("expected final probe values (for the default physical parameters):")
        for e in pr.expected.values():
            print(f"  {e.probe} in {e.text()}  ({e.source}{', ' + e.at if e.at else ''})")
    return EXIT_OK


def cmd_check(args):
    preset, P, overrides = resolve(args.preset, args.sets, args.params)
    sim = build_simulation(preset, P, overrides)
    print(f"ok: preset {preset.name}: {sim.n} particles, {sim.ref.Xall.shape[0] - sim.n} ghosts, "
          f"{sim.ref.n_pairs} pairs, dim {sim.dim}, dt {sim.stable_dt():.4g} s, "
          f"fields {', '.join(n for n, _ in sim.layout)}")
    return EXIT_OK


def cmd_run(args):
    """``solidsph run``: SIGINT and SIGTERM end the run as exceptions (130, 143), so the
    result set is closed with the frames so far and a ``failed: ...`` status."""
    from solver.session import Terminated, signals_as_exceptions

    with signals_as_exceptions():  # raised at safe points (between steps, after the build)
        try:
            return _run(args)
        except KeyboardInterrupt:  # before the outputs were made: nothing to close
            print("interrupted before the run started; nothing written", file=sys.stderr)
            return EXIT_SIGINT
        except Terminated:
            print("terminated before the run started; nothing written", file=sys.stderr)
            return EXIT_SIGTERM


def _run(args):
    from solver import observers as O
    from solver.errors import OutputError
    from solver.session import (
        NetCDFOutput,
        Session,
        Terminated,
        VTKOutput,
        _critical,
        check_outputs,
        check_signals,
        default_out,
        short_run_note,
    )
    from solver.simulation import NumericalFailure

    preset, P, overrides = resolve(args.preset, args.sets, args.params)
    out = Path(args.out) if args.out else default_out(preset.name)
    # every output checked before the scene is built and before anything is created
    check_outputs(out, args.vtk, preset.name, args.overwrite, create_parent=not args.out)
    session = Session(preset, P, overrides, build_simulation(preset, P, overrides))
    check_signals()  # a signal during the build: stop before anything is created
    sim, t_end = session.sim, P["t_end"]
    note = short_run_note(P, sim)
    if note and not args.quiet:
        print(note, file=sys.stderr)
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=t_end, unit="s", unit_scale=False, disable=None, leave=False,
                   bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} s [{elapsed}<{remaining}{postfix}]")
    wall0 = time.perf_counter()
    state = {"last_t": 0.0}

    def on_progress(s):
        if bar is not None:
            bar.update(s.t - state["last_t"])
            state["last_t"] = s.t
            el = time.perf_counter() - wall0
            bar.set_postfix_str(f"steps={s.step_count}, {s.step_count / max(el, 1e-9):.0f} steps/s")

    outputs, new_out = [], not out.exists()
    try:
        # only now, with every input checked, are files created (or replaced with
        # --overwrite); a signal meanwhile waits until the writers are there to be closed
        with _critical():
            outputs.append(NetCDFOutput(out, preset, P, sim, overwrite=args.overwrite,
                                        complevel=args.complevel))
            if args.vtk:
                try:
                    outputs.append(VTKOutput(args.vtk, preset, overwrite=args.overwrite))
                except InputError:  # a race after check_outputs: no new result set left
                    outputs[0].fail("the ParaView output could not be made")
                    if new_out:
                        out.unlink(missing_ok=True)
                    raise
        session.run(outputs, progress=on_progress)
    except NumericalFailure as e:
        if bar is not None:
            bar.close()
        print(f"numerical failure: {e}; frames so far kept in {out} (status 'failed')", file=sys.stderr)
        return EXIT_NUMERICAL
    except OutputError as e:
        if bar is not None:
            bar.close()
        w = outputs[0].writer if outputs else None
        kept = ("; nothing written" if w is None else
                f"; {out} may not open: the write failed inside HDF5 (status not set)"
                if w.broken else f"; the {w.frames} frames completed before it are kept in "
                f"{out} (status 'failed: cannot write ...')")
        print(f"output error: {e}{kept}", file=sys.stderr)
        return EXIT_OUTPUT
    except (KeyboardInterrupt, Terminated) as e:
        sigint = isinstance(e, KeyboardInterrupt)
        why = "interrupted by the user" if sigint else "terminated"
        with _critical():  # closed by the session already, unless it came in between
            for o in outputs:
                o.fail(why)
        if bar is not None:
            bar.close()
        print(f"{'interrupted' if sigint else 'terminated'}; frames so far kept in {out} "
              f"(status 'failed: {why}')", file=sys.stderr)
        return EXIT_SIGINT if sigint else EXIT_SIGTERM
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - wall0
    if session.energy.failed_at is not None:  # said even with --quiet: the run is suspect
        print(f"warning: {session.energy.status()}; result set {out}", file=sys.stderr)
    if not args.quiet:
        e_unit = "J" if sim.dim == 3 else "J m-1"
        print(f"{preset.name}: t = {sim.t:.6g} s in {sim.step_count} steps, {sim.n} particles, "
              f"{wall:.2f} s wall ({sim.step_count / max(wall, 1e-9):.0f} steps/s), "
              f"ballistic energy {O.ballistic_energy(sim):.6g} {e_unit} (energy check "
              f"{session.energy.attributes()['energy_check']}, margin "
              f"{session.energy.attributes()['energy_margin']:.3g}), {P['frames']} frames -> {out}"
              + (f" and {args.vtk}" if args.vtk else "")
              + f" (output {100 * session.output_wall / max(wall, 1e-9):.1f} % of the run)")
        _print_probes(preset, P, sim)
    return EXIT_OK


def _print_probes(preset, P, sim):
    """The probes' final values with their units, each beside its expected range where the
    preset declares one (its ``EXPECTED`` record, `solver.presets.ExpectedRange`) and whether
    it lies in it, then the "Expected:" paragraph of its header (the prose around them).
    A range is stated for the preset's default physical parameters: with any of those
    changed the line says so instead of comparing."""
    import re

    from solver.presets import compare_expected, probe_unit

    expected, values = preset.expected, {}
    changed = preset.expected_changed(P) if expected else []
    for name, fn in dict(sim.scene.probes or {}).items():
        try:
            values[name] = float(fn(sim))
            v = f"{values[name]:.6g}"
        except Exception as e:  # noqa: BLE001 - a summary line must not end the command
            v = f"not available ({type(e).__name__})"
        unit = probe_unit(fn)
        line = f"  {name} = {v}{'' if unit == '1' else ' ' + unit}"
        e = expected.get(name)
        if e is not None:
            at = f", {e.at}" if e.at else ""
            verdict = (f"not compared: {', '.join(changed)} differ from the defaults the range "
                       "is for" if changed else compare_expected({name: e}, values)[name])
            line += f"   expected {e.text()} ({e.source}{at}): {verdict}"
        print(line)
    m = re.search(r"^Expected:(.*?)(?:\n\s*\n|\n[A-Z][a-z]+:|\Z)", preset.doc or "", re.S | re.M)
    if m:
        print("  expected:", " ".join(m.group(1).split()))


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
    except KeyboardInterrupt:  # Ctrl-C while a command starts (imports, a build, a compile)
        print("interrupted", file=sys.stderr)
        return EXIT_SIGINT


def main(argv=None):
    """The ``solidsph`` entry point: run the command and exit with its status.

    Always ends in ``SystemExit`` (as argparse does on a usage error), so that
    ``python -m solver``, the console script and a preset's ``main(["run", __file__])``
    all give the same exit status. Use `run_cli` to get the status as a return value.
    """
    try:
        status = run_cli(argv)
        sys.stdout.flush()
    except KeyboardInterrupt:  # Ctrl-C before a command's own handling (argument parsing)
        print("interrupted", file=sys.stderr)
        status = EXIT_SIGINT
    except BrokenPipeError:
        # the reader has gone (`solidsph presets | head`): no traceback; stdout goes to
        # devnull so that the interpreter's own flush at exit cannot raise again
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        status = 141  # 128 + SIGPIPE, as a tool killed by the broken pipe would end
    if status == EXIT_SIGINT:
        exit_interrupted()
    sys.exit(status)


def exit_interrupted():
    """End the process with status 130 after a handled Ctrl-C, the outputs already closed.

    Not `sys.exit(130)`: ``python -m solver check …`` interrupted 0.27–0.35 s after Python
    installed its SIGINT handler (during the imports) printed "interrupted" from the handler
    below and still ended with status −2 (killed by SIGINT) in 2 of 9 tries, and once in a
    CI run (tests/test_faults.py::test_ctrl_c_during_start_up_is_exit_130_without_traceback).
    CPython ends the interpreter by re-raising SIGINT on itself at exit when it believes a
    KeyboardInterrupt went unhandled (``_Py_UnhandledKeyboardInterrupt``); both tracebacks
    passed through an ``exec``/``eval`` of a string (``collections.namedtuple``, scipy's
    ``clone_module``), which sets that flag on its own path; a plain caught ``exec`` does not
    reproduce it, so the exact trigger is not pinned down. With this exit: 12 of 12 tries
    gave 130. Flushing stdio and ``os._exit`` skips only the interpreter's finalisation; a
    run's files are closed by its own handler before this.
    """
    import os

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(EXIT_SIGINT)


if __name__ == "__main__":
    main()
