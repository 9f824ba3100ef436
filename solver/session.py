"""The run session: the one way from a preset and its parameter sources to a running
simulation with its outputs.

    load      `load_preset` (a name in ``presets/`` or a preset file)
    resolve   `resolve` (defaults < TOML file < ``--set`` items; a browser edit is a
              ``--set`` item too): typed, validated values, or an `InputError` whose message
              names the parameter, the value given and what is allowed
    build     `build_simulation` (the preset's scene, the `Simulation`)
    run       `Session.run` with output callbacks (`NetCDFOutput`, `VTKOutput`, progress,
              live frames on a wall-clock cadence) on the schedule of `frame_times`

The CLI (`solver.cli`) and the workbench (`app.controller`) are thin layers over this module;
`record_frame` is the one definition of an output frame (fields, energies, probes) that the
result set, the ParaView files and the workbench's export share.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from solver.errors import OutputError


class InputError(Exception):
    """Bad user input: printed as ``error: ...`` with exit status 2."""


class Terminated(BaseException):
    """SIGTERM during a run (`signals_as_exceptions`): the outputs are closed as
    ``failed: terminated`` and ``solidsph run`` exits with 143, as ``KeyboardInterrupt``
    (SIGINT) closes them as ``failed: interrupted by the user`` and exits with 130."""


class _Signals:
    """SIGINT -> `KeyboardInterrupt`, SIGTERM -> `Terminated`, raised in the main thread at
    a safe point: the handler only records the first signal, and `check_signals` raises it
    between two steps (a callback of `Session.run`), after the build and after the writers
    are made. Raised from inside library code (numba compiling, an llvmlite ctypes callback
    that swallows exceptions) it could be lost or leave a half-written frame. A second
    signal raises at once (a long compile can still be stopped), except inside a
    `critical` section (an output frame being written, the outputs being closed): it is
    raised when the section ends."""

    def __init__(self):
        self.depth, self.pending = 0, None

    def handler(self, signum, frame):
        import signal

        exc = KeyboardInterrupt if signum == signal.SIGINT else Terminated
        if self.pending is None:
            self.pending = exc  # stop at the next safe point
            return
        if not self.depth:
            raise exc()

    def check(self):
        if self.pending is not None and not self.depth:
            exc, self.pending = self.pending, None  # delivered: the next one waits again
            raise exc()

    @contextlib.contextmanager
    def critical(self):
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
        self.check()


_SIGNALS: _Signals | None = None


@contextlib.contextmanager
def signals_as_exceptions():
    """Within the block, SIGINT raises `KeyboardInterrupt` and SIGTERM `Terminated` in the
    main thread at the next safe point (`check_signals`, see `_Signals`); the previous
    handlers are restored afterwards. Outside the main thread it does nothing."""
    import signal
    import threading

    global _SIGNALS
    if threading.current_thread() is not threading.main_thread() or _SIGNALS is not None:
        yield
        return
    sig = _Signals()
    # a signal the process was started ignoring (a background job's SIGINT) stays ignored
    old = {n: signal.signal(n, sig.handler) for n in (signal.SIGINT, signal.SIGTERM)
           if signal.getsignal(n) is not signal.SIG_IGN}
    _SIGNALS = sig
    try:
        yield
    finally:
        _SIGNALS = None
        for n, h in old.items():
            signal.signal(n, h)


def _critical():
    """The active `_Signals.critical` section, or a no-op."""
    return _SIGNALS.critical() if _SIGNALS is not None else contextlib.nullcontext()


def check_signals(*_):
    """Raise the signal received under `signals_as_exceptions`, if any (a safe point)."""
    if _SIGNALS is not None:
        _SIGNALS.check()



def _fmt(value):
    """A value as the user gave it, for a message: strings quoted, booleans as true/false."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    return str(value)


def load_preset(name):
    """ `solver.presets.load`, with every failure an `InputError` naming PRESET and the value."""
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
    from solver.sources import parse_set_args

    for item in items:
        name = item.partition("=")[0].strip()
        if "=" not in item or not name:
            problem = "has no '='" if "=" not in item else "has an empty parameter name"
            raise InputError(f"parameter '--set': value {item!r} {problem}; allowed: NAME=VALUE "
                             f"(e.g. --set material.poisson_ratio=0.3)")
    return parse_set_args(items)


def _load_params_file(path):
    """``--params FILE.toml`` -> dict, with messages naming '--params' and the file."""
    from solver.params import ParameterError
    from solver.sources import load_toml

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


def resolve(preset_arg, sets=(), params=None):
    """``(preset, P, overrides)`` from the parameter sources: the preset (name or file), a
    TOML file (``params``) and ``--set NAME=VALUE`` items (which win). The one validation of
    user input, for the CLI, a batch script and a browser edit alike: every failure an
    `InputError` with the CLI's message (parameter, value given, what is allowed)."""
    from solver.params import ParameterError, UnknownParameterError
    from solver.sources import merge_overrides

    preset = load_preset(preset_arg)
    sets = _parse_sets(list(sets))
    toml = _load_params_file(params) if params else {}
    overrides = merge_overrides(toml, sets)
    try:
        P = preset.resolve(overrides)
    except ParameterError as e:
        where = ""
        if e.name is not None and e.name not in sets and e.name in toml:
            where = f" (given in {params})"
        if isinstance(e, UnknownParameterError):
            hint = (f"did you mean: {', '.join(e.suggestions)}?; " if e.suggestions else "")
            raise InputError(
                f"parameter '{e.name}': value {_fmt(e.value)} not applied: preset '{preset.name}' "
                f"has no such parameter{where}; {hint}allowed: one of {e.allowed}") from None
        raise InputError(f"{e.message}{where}") from None
    return preset, P, overrides


def build_simulation(preset, P, overrides=None):
    """The `Simulation` of a preset for resolved ``P``; build failures as `InputError`."""
    from solver.materials import MaterialError
    from solver.params import ParameterError
    from solver.simulation import SceneError, Simulation

    try:
        _check_memory(preset, P, _particles_from_coarse(preset, P))  # before the build
        scene = preset.build(P)
        _check_memory(preset, P, scene.X.shape[0], scene)  # before the neighbours
        sim = Simulation(scene)
        cp, dt = float(sim.cp), float(sim.stable_dt())
    except (ParameterError, SceneError, MaterialError) as e:
        raise InputError(str(e)) from None
    except ArithmeticError as e:  # overflow, division by zero on extreme material values
        raise _material_range_error(P, overrides, f"{type(e).__name__}: {e}") from None
    except MemoryError:  # the estimate was too low for this scene: still exit 2, no traceback
        avail, what = memory_available()
        raise InputError(f"parameter 'PRESET': value {preset.name!r} ran out of memory while "
                         f"building its scene ({_bytes(avail)} free, {what}); allowed: a smaller "
                         f"scene (e.g. a lower resolution)") from None
    except ValueError as e:
        # A preset that cannot build its scene for these (individually valid) values,
        # e.g. a resolution that does not divide its geometry.
        given = ", ".join(f"{k}={_fmt(v)}" for k, v in (overrides or {}).items()) or "the defaults"
        raise InputError(f"parameter 'PRESET': value {preset.name!r} cannot build its scene with "
                         f"{given} ({e}); allowed: values for which the preset's geometry is "
                         f"consistent (see 'solidsph show {preset.name}')") from None
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - a preset's own bug (TypeError, KeyError, ...)
        given = ", ".join(f"{k}={_fmt(v)}" for k, v in (overrides or {}).items()) or "the defaults"
        where = ""
        tb = e.__traceback__
        while tb is not None:  # the innermost frame: where the preset (or what it calls) broke
            where = f" at {tb.tb_frame.f_code.co_filename}:{tb.tb_lineno}"
            tb = tb.tb_next
        raise InputError(f"parameter 'PRESET': value {preset.name!r} failed to build its scene "
                         f"with {given} ({type(e).__name__}: {e}{where}); allowed: a preset whose "
                         f"build(P) returns a Scene") from None
    if not (math.isfinite(cp) and cp > 0 and math.isfinite(dt) and dt > 0):
        raise _material_range_error(
            P, overrides, f"wave speed c_p = {cp:.4g} m s-1, CFL time step {dt:.4g} s")
    _check_steps(P, overrides, sim, dt)
    return sim


#: The most steps a run may be expected to take (``t_end / dt`` at the start): beyond it the
#: values are taken for a mistake (``density = 1e-300``: a wave speed of 1e150 m/s), not a run.
MAX_STEPS = 1e9


def _check_steps(P, overrides, sim, dt):
    """Refuse (`InputError`, exit 2) what no run should be started with:

    * energies that cannot be represented: the scale ``M (c_p + |v|_max)^2`` (total mass
      M, kg; J) must be finite with a factor `ENERGY_HEADROOM` to spare (``density =
      youngs_modulus = 1e306``: a finite wave speed, an infinite kinetic energy);
    * frames the integrator cannot tell apart (``t_end / (frames - 1)`` within ten times
      its time tolerance ``1e-9 max(t_end, 1e-30)``: ``t_end = 1e-40`` once gave one frame
      of three and ``complete``);
    * more than `MAX_STEPS` steps ``t_end / dt`` (``density = 1e-300``).

    The parameter named is ``t_end`` if it was given and no material value was, else the
    most extreme material value. (``t_end`` below one step is run: `short_run_note`.)"""
    import numpy as np

    t_end = float(P["t_end"]) if "t_end" in P else None
    name = _culprit(P, overrides)
    with np.errstate(over="ignore", invalid="ignore"):
        v = np.linalg.norm(sim.p, axis=1) * sim.volume / sim.mass  # p is momentum per volume
        v_max = float(np.max(v)) if sim.n else 0.0
        scale = float(np.sum(sim.mass)) * (float(sim.cp) + v_max) ** 2
    if not math.isfinite(scale * ENERGY_HEADROOM):
        name = _culprit(P, overrides, prefer=None)
        raise InputError(
            f"parameter '{name}': value {_fmt(P[name])} gives an energy scale M (c_p + v)^2 = "
            f"{scale:.4g} J that overflows (total mass {float(np.sum(sim.mass)):.4g} kg, "
            f"c_p = {float(sim.cp):.4g} m s-1); allowed: material values whose energies stay "
            f"{ENERGY_HEADROOM:.0e} times inside the floating-point range (about 1.8e308)")
    if t_end is None:
        return
    frames = int(P.get("frames", 2))
    tol = 1e-9 * max(abs(t_end), 1e-30)  # the time tolerance of `solver.integrator.run`
    if t_end > 0 and frames > 1 and t_end / (frames - 1) <= 10 * tol:
        raise InputError(
            f"parameter 't_end': value {_fmt(P['t_end'])} puts its {frames} frames closer than "
            f"the integrator can tell times apart ({tol:.3g} s); allowed: t_end / (frames - 1) "
            f"> {10 * tol:.3g} s (e.g. t_end >= 1e-20 s)")
    steps = t_end / dt
    if steps > MAX_STEPS:
        raise InputError(
            f"parameter '{name}': value {_fmt(P[name])} gives {steps:.3g} time steps to t_end = "
            f"{t_end:.4g} s (CFL time step {dt:.4g} s); allowed: values for which the run takes "
            f"at most {MAX_STEPS:.0e} steps (t_end / dt)")


def short_run_note(P, sim):
    """A note when ``t_end`` is shorter than one CFL step (the run is one shortened step,
    its frames closer than a step), else None; `solidsph run` prints it."""
    dt = float(sim.stable_dt())
    if "t_end" in P and 0 < float(P["t_end"]) < dt:
        return (f"note: t_end = {float(P['t_end']):.4g} s is shorter than one time step "
                f"(dt = {dt:.4g} s): the run is a single step of {float(P['t_end']):.4g} s")
    return None


#: Energies must stay this far inside the floating-point range at the start of a run.
ENERGY_HEADROOM = 1e6


def _culprit(P, overrides, prefer="t_end"):
    """The parameter to name for a time-step or energy refusal: ``prefer`` if given and no
    material value was, else the most extreme material value given (or of ``P``)."""
    overrides = overrides or {}
    names = [k for k in P.keys() if k.rsplit(".", 1)[-1] in _MATERIAL_SCALES]
    given = [k for k in names if k in overrides]
    if prefer in overrides and not given or not names:
        return prefer if prefer in P else "t_end"
    return max(given or names, key=_extremity(P))


def _extremity(P):
    """Key: how far a value is from 1 in decades (inf for 0 and non-finite values)."""
    def key(k):
        v = abs(float(P[k]))
        return abs(math.log10(v)) if 0 < v < math.inf else math.inf
    return key


# ----------------------------------------------------------------------------- memory
#: Peak memory of a run per particle and per neighbour pair (B), fitted to the peak RSS
#: growth of build + 3 steps + a frame (NUMBA_NUM_THREADS=1): twisting_column 3-D
#: (73 pairs per particle) 8.5 kB per particle, crack_branching 2-D (20 pairs, fracture on)
#: 3.4 kB per particle -> 1.42 kB + 97 B per pair; rounded up.
BYTES_PER_PARTICLE, BYTES_PER_PAIR = 1600, 110


def memory_estimate(n, dim, h_factor=1.3):
    """Peak bytes of a run of ``n`` particles: ``n (A + m B)``, ``m`` the neighbours of an
    interior particle within the kernel support ``R = SUPPORT h_factor dx`` (the ball:
    ``4/3 π (R/dx)³`` in 3-D, ``π (R/dx)²`` in 2-D), A, B = `BYTES_PER_PARTICLE`,
    `BYTES_PER_PAIR`."""
    from solver.kernels import SUPPORT

    r = SUPPORT * h_factor
    pairs = 4.0 / 3.0 * math.pi * r**3 if dim == 3 else math.pi * r**2
    return n * (BYTES_PER_PARTICLE + pairs * BYTES_PER_PAIR)


def memory_available():
    """``(bytes, what)``: the memory a run may still take, the least of ``MemAvailable``
    (/proc/meminfo), the cgroup's ``memory.max - memory.current`` and the address-space
    limit (``ulimit -v``) less what the process maps now; ``(inf, ...)`` if none is known."""
    import resource

    found = []
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                found.append((int(line.split()[1]) * 1024, "available memory"))
    with contextlib.suppress(OSError, ValueError):
        cg = Path("/sys/fs/cgroup")
        top = (cg / "memory.max").read_text().strip()
        if top != "max":
            used = int((cg / "memory.current").read_text())
            found.append((int(top) - used, "the cgroup's memory limit"))
    soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    if soft != resource.RLIM_INFINITY:
        vm = 0
        with contextlib.suppress(OSError, ValueError):
            for line in Path("/proc/self/status").read_text().splitlines():
                if line.startswith("VmSize:"):
                    vm = int(line.split()[1]) * 1024
        found.append((soft - vm, "the address-space limit (ulimit -v)"))
    return min(found) if found else (math.inf, "unknown")


def _bytes(b):
    """``b`` bytes as text with a decimal unit (``"1.3 TB"``)."""
    for unit in ("B", "kB", "MB", "GB"):
        if b < 1000:
            return f"{b:.3g} {unit}"
        b /= 1000.0
    return f"{b:.3g} TB"


def _particles_from_coarse(preset, P):
    """``(n, coarse scene)``: the particle count of ``P`` without building it, from the
    preset built at its smallest ``resolution`` scaled by ``(resolution / smallest)^dim``;
    None if the preset has no resolution, is near it, or cannot be built there (the exact
    count is checked after the build anyway)."""
    if "resolution" not in P or "resolution" not in preset.params:
        return None
    lo = preset.params["resolution"].lo
    if lo is None or not P["resolution"] > 2 * lo:
        return None
    try:
        coarse = preset.build(type(P)({**P, "resolution": lo}))
    except Exception:  # noqa: BLE001 - geometry that needs the real resolution: no early check
        return None
    return coarse.X.shape[0] * (P["resolution"] / lo) ** coarse.dim, coarse


def _check_memory(preset, P, n, scene=None):
    """Refuse (`InputError`, exit 2) a scene whose `memory_estimate` exceeds
    `memory_available`, before its arrays (or its neighbour lists) are allocated."""
    if n is None:
        return
    if isinstance(n, tuple):
        n, scene = n
    need = memory_estimate(n, scene.dim, scene.h_factor)
    avail, what = memory_available()
    if need <= avail:
        return
    name = "resolution" if "resolution" in P else "PRESET"
    value = _fmt(P["resolution"]) if name == "resolution" else repr(preset.name)
    fit = ""
    if name == "resolution":
        r, lo = int(P["resolution"] * (max(avail, 0) / need) ** (1 / scene.dim)), \
            preset.params["resolution"].lo
        fit = (f" (here: resolution at most about {r})" if lo is None or r >= lo else
               f" (even the smallest resolution, {lo}, does not fit here)")
    raise InputError(
        f"parameter '{name}': value {value} needs about {_bytes(need)} of memory ({n:.4g} "
        f"particles x {_bytes(need / max(n, 1))}, neighbours included); {_bytes(max(avail, 0))} "
        f"is free ({what}); allowed: a scene that fits in memory{fit}")


_MATERIAL_SCALES = ("youngs_modulus", "density", "bulk_modulus", "shear_modulus")


def _material_range_error(P, overrides, what):
    """An `InputError` for material values whose wave speed or time step is not finite and
    positive: it names the most extreme material value given (or the first one of ``P``)."""
    names = [k for k in P.keys() if k.rsplit(".", 1)[-1] in _MATERIAL_SCALES]
    if not names:
        return InputError(f"parameter 'material': the material gives {what}; allowed: "
                          f"material values with a finite, positive wave speed and time step")
    name = _culprit(P, overrides, prefer=None)
    others = ", ".join(f"{k} = {_fmt(P[k])}" for k in names if k != name)
    return InputError(
        f"parameter '{name}': value {_fmt(P[name])} gives a {what}, not finite and positive"
        + (f" (with {others})" if others else "")
        + "; allowed: material values whose wave speed (about sqrt(youngs_modulus / density)) "
          "and CFL time step are finite and positive (values far inside the floating-point "
          "range, which ends near 1.8e308)")


def default_out(name):
    """``results/<preset>-<YYYYmmdd-HHMMSS-microseconds>.nc``: the result set's name when
    none is given."""
    # microseconds: runs started together (a batch script) get names of their own
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    path = Path("results") / f"{name}-{stamp}.nc"
    return path if not path.exists() else path.with_name(f"{path.stem}-{os.getpid()}.nc")


def _nearest_existing(path):
    """The nearest existing ancestor of ``path`` (itself if it exists)."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable_dir(d):
    """Whether new entries can be made in the existing directory ``d``."""
    return d.is_dir() and os.access(d, os.W_OK | os.X_OK)


def check_outputs(out, vtk_dir, prefix, overwrite, create_parent=False):
    """Refuse bad output paths before anything is built, created, emptied or written
    (`InputError`, exit status 2). Every output is checked here and nothing is touched:
    the writers (`NetCDFOutput`, `VTKOutput`) are made only after this has passed.

    ``out``: the result set (a ``.nc`` path, not a directory, in an existing writable
    directory, or with ``create_parent`` (the default ``results/``) one that can be made;
    an existing file only with ``overwrite``). ``vtk_dir``: the ParaView directory (an
    existing writable directory, or a new one whose nearest existing ancestor is a writable
    directory; an existing ``prefix`` series only with ``overwrite``)."""
    out = Path(out)
    if out.suffix != ".nc":
        raise InputError(f"parameter '--out': value {str(out)!r} does not end in .nc; "
                         f"allowed: a path ending in .nc")
    if out.is_dir():
        raise InputError(f"parameter '--out': value {str(out)!r} is a directory; "
                         f"allowed: a file path ending in .nc")
    if out.exists() and not overwrite:
        raise InputError(f"parameter '--out': value {str(out)!r} exists; "
                         f"allowed: a new path, or add --overwrite")
    parent = Path(os.path.abspath(out)).parent
    if parent.exists() or not create_parent:
        if not parent.exists():
            problem = f"is in a directory that does not exist ({str(parent)!r})"
        elif not parent.is_dir():
            problem = f"is under {str(parent)!r}, which is not a directory"
        elif not _writable_dir(parent):
            problem = f"is in a directory that cannot be written ({str(parent)!r})"
        elif out.exists() and not os.access(out, os.W_OK):
            problem = "exists and cannot be written"
        else:
            problem = None
    else:
        base = _nearest_existing(parent)
        problem = (None if _writable_dir(base) else
                   f"needs the directory {str(parent)!r}, which cannot be created under "
                   f"{str(base)!r}")
    if problem:
        raise InputError(f"parameter '--out': value {str(out)!r} {problem}; "
                         f"allowed: a .nc path in an existing, writable directory")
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
    base = _nearest_existing(d)
    if not _writable_dir(base):
        what = ("cannot be written" if base == Path(os.path.abspath(d)) else
                f"cannot be created under {str(base)!r}"
                + ("" if base.is_dir() else ", which is not a directory"))
        raise InputError(f"parameter '--vtk': value {vtk_dir!r} {what}; allowed: a writable "
                         f"directory (new or existing)")
    if Path(os.path.abspath(d)) == Path(os.path.abspath(out)):
        raise InputError(f"parameter '--vtk': value {vtk_dir!r} is the --out path; "
                         f"allowed: a directory other than the result set")


# ----------------------------------------------------------------------------- frames
def frame_times(P):
    """Output times: ``frames`` evenly spaced over ``[0, t_end]``, both ends included (s)."""
    import numpy as np

    return np.linspace(0.0, P["t_end"], P["frames"])


def record_frame(sim, probes=None, safe_probes=False, check=True) -> dict:
    """One output frame: `solver.observers.frame` plus ``probe_<name>`` for each probe
    (``probes``: name -> function of the simulation; default the scene's). With
    ``safe_probes`` a probe that raises gives NaN instead of stopping the run. With
    ``check`` every value is checked (`check_frame`: a `NumericalFailure` naming the field
    otherwise), so no result set holds ``inf`` (or a NaN field) under a ``complete`` status."""
    import numpy as np

    from solver import observers as O

    with np.errstate(over="ignore", invalid="ignore"):  # reported by `check_frame` instead
        fr = O.frame(sim)
    unsafe = set()
    for name, fn in (sim.scene.probes if probes is None else probes).items():
        if safe_probes:
            try:
                fr[f"probe_{name}"] = float(fn(sim))
            except Exception:  # noqa: BLE001 - a live probe must not stop the run
                fr[f"probe_{name}"] = math.nan
                unsafe.add(f"probe_{name}")
        else:
            fr[f"probe_{name}"] = float(fn(sim))
    if check:
        check_frame(fr, sim, skip=unsafe)
    return fr


def check_frame(fr, sim, skip=()):
    """Raise `NumericalFailure` if a value of the frame ``fr`` is not finite: any NaN or
    ``±inf`` in the fields, energies, momenta and stresses, an ``±inf`` in a probe (a probe
    may be NaN: the presets' "not defined yet", e.g. a crack measure before any crack).
    The message names the field, the particle for a per-particle field, the time, the step."""
    import numpy as np

    from solver.errors import NumericalFailure

    for name, value in fr.items():
        if name in skip:
            continue
        if type(value) is float:  # most entries: no array made for them (~10 a frame)
            if math.isfinite(value) or name.startswith("probe_") and value != value:
                continue
        a = np.asarray(value)
        if a.dtype.kind not in "fc":
            continue
        probe = name.startswith("probe_")
        bad = np.isinf(a) if probe else ~np.isfinite(a)
        if not bad.any():
            continue
        where, particle = "", None
        if a.ndim >= 1 and a.shape[0] == sim.n:
            particle = int(np.argmax(bad.reshape(sim.n, -1).any(axis=1)))
            where = f" at particle {particle} (X = {np.asarray(sim.X[particle]).tolist()})"
        what = f"probe '{name[6:]}'" if probe else name
        bad = a[bad].flat[0]
        raise NumericalFailure(
            f"non-finite {what} ({bad}) in the output frame{where} at t = {sim.t:.6g} s, "
            f"step {sim.step_count}", name, particle, sim.t, sim.step_count)


# ----------------------------------------------------------------------------- energy
class EnergyCertificate:
    """The energy certificate of a run, checked at every output frame.

    The semi-discrete scheme cannot create energy (method.md §4: the upwind terms only
    dissipate), so the balance ``E = B + W_p + D_frac − W_ext`` (ballistic energy, plastic
    work, fracture dissipation, external work) may not rise above ``E(0)``, but for the
    time integration: TVD RK2 multiplies an undamped mode of frequency ω by
    ``|R|² = 1 + (ω Δt)⁴/4`` per step (tests/energy_bounds.py), and the fastest mode the CFL
    step resolves has ``ω = c_p / h``, so the allowance is one such step,

        E(t) − E(0) <= ((c_p Δt_max / h)⁴ / 4 + 1e-9) S(t),

    ``S(t) = |B(0)| + max_{s<=t} |W_ext(s)|``, the energy that entered legitimately (J;
    J m-1 in 2-D), ``Δt_max`` the largest step (s), 1e-9 for round-off. (2.0e-3 at cfl 0.3: far below
    the rises of an instability, e.g. 4.4 B(0) in issue 17.) A violation is recorded (the
    first time, the smallest margin) and the run goes on: its status is then
    ``complete: energy check failed at t = ...``. A rise beyond ``GROSS · S`` is no
    integration error: a `NumericalFailure` ends the run (exit 3).

    ``margin``: the smallest ``(allowed − rise) / S`` over the frames (negative: violated).

    With the Störmer–Verlet step (``integrator = verlet``) the ballistic energy oscillates
    by ``O((ω Δt)²)`` about a shadow energy that decays (docs/method-decisions.md,
    "Störmer–Verlet"): for the linear scheme at a constant step

        Ê = B − (Δt²/8) Σ_a Ω_a G_a:𝒞₀:G_a − (Δt/4) vᵀCv,
        Ê^{n+1} − Ê^n = −(Δt/4) (v^n + v^{n+1})ᵀ C (v^n + v^{n+1}) <= 0,

    (``G = ∇₀v``, ``𝒞₀`` the tangent at ``F = I``, ``vᵀCv`` the upwind dissipation rate,
    `solver.discretisation.Discretisation.verlet_shadow_terms`), so the balance is checked
    with ``Ê`` in place of ``B``, within the same allowance (here it covers the material's
    nonlinearity and the shortened landing steps, which the identity leaves out; measured
    rises of ``Ê`` on the plate: none). An instability makes ``Ê`` grow like ``B``: it is
    caught the same way (tests/test_verlet.py).
    """

    GROSS = 1.0
    ROUND_OFF = 1e-9

    def __init__(self, sim):
        self.cp, self.h = float(sim.cp), float(sim.ref.h)
        # the integrator in use (``"auto"`` resolved); stand-ins without one (tests): RK2's rule
        self.integrator = getattr(sim, "integrator", "rk2")
        self.shadow = self.integrator == "verlet"
        self.E0 = self.B0 = None
        self.scale = 0.0
        self.dt_max = 0.0
        self.margin = math.inf
        self.failed_at = None  # (t, rise / S, allowed / S) of the first violation

    @staticmethod
    def shadow_terms(sim):
        """The Verlet shadow energy's two terms ``(k, d)`` (J) at the present state, for the
        next CFL step (the step's velocity gradient formed first where the state has none)."""
        if sim._fsal is None or sim._fsal[0] != sim.step_count:
            sim.gradient_rates(sim.U, sim.t, sim._dU)
            sim._fsal = (sim.step_count, sim.t, 0.0)
        return sim.disc.verlet_shadow_terms(sim, float(sim.stable_dt()))

    def tolerance(self):
        """The allowed rise relative to ``S``: ``(c_p Δt_max / h)⁴ / 4 + 1e-9``."""
        return 0.25 * (self.cp * self.dt_max / self.h) ** 4 + self.ROUND_OFF

    def check(self, fr, sim):
        """Check one output frame ``fr`` (`record_frame`); raise `NumericalFailure` if gross."""
        from solver.errors import NumericalFailure

        parts = [float(fr.get(k, 0.0)) for k in ("ballistic_energy", "plastic_work",
                                                  "fracture_dissipation", "external_work")]
        E = parts[0] + parts[1] + parts[2] - parts[3]
        if self.shadow:
            E -= sum(self.shadow_terms(sim))
        if self.E0 is None:
            self.E0, self.B0 = E, abs(parts[0])
        # what entered legitimately: the energy at the start and the work done so far
        self.scale = max(self.scale, self.B0 + abs(parts[3]))
        self.dt_max = max(self.dt_max, float(fr.get("dt", 0.0)), float(sim.stable_dt()))
        if E == self.E0:
            return
        rise = (E - self.E0) / self.scale if self.scale > 0.0 else math.copysign(math.inf,
                                                                                E - self.E0)
        tol = self.tolerance()
        self.margin = min(self.margin, tol - rise)
        if rise > tol and self.failed_at is None:
            self.failed_at = (sim.t, rise, tol)
        if rise > self.GROSS:
            what = "shadow energy" if self.shadow else "energy balance"
            raise NumericalFailure(
                f"{what} B + W_p + D_frac - W_ext rose by {rise:.3g} of its scale "
                f"({self.scale:.4g} J) above its initial value at t = {sim.t:.6g} s, step "
                f"{sim.step_count} (allowed {tol:.3g}: an instability, not integration error)",
                "ballistic_energy", None, sim.t, sim.step_count)

    def status(self):
        """``complete`` or ``complete: energy check failed at t = ... s (...)``."""
        if self.failed_at is None:
            return "complete"
        t, rise, tol = self.failed_at
        return (f"complete: energy check failed at t = {t:.6g} s (B + W_p + D_frac - W_ext rose "
                f"{rise:.3g} of its scale, allowed {tol:.3g})")

    def attributes(self):
        """Global attributes for the result set: the margin, the tolerance, the verdict, and
        the integrator in use (``integrator = auto`` resolved; Verlet's check is on its
        shadow energy)."""
        return {"integrator": self.integrator,
                "energy_check": "failed" if self.failed_at is not None else "passed",
                "energy_margin": float(self.margin if math.isfinite(self.margin) else
                                       self.tolerance()),
                "energy_tolerance": float(self.tolerance())}


# ----------------------------------------------------------------------------- outputs
class NetCDFOutput:
    """The result set (`solver.export.netcdf.ResultWriter`) as an output callback, its
    frames written in slabs (``RUN_FLUSH_FRAMES`` frames or ``RUN_FLUSH_SECONDS`` s of
    `solver.export.netcdf`; `fail` and `close` write the rest)."""

    def __init__(self, path, preset, P, sim, *, overwrite=False, complevel=1):
        import solver
        from solver.export.netcdf import RUN_FLUSH_FRAMES, RUN_FLUSH_SECONDS, ResultWriter
        from solver.presets import expected_attributes, probe_units

        static = {"X": sim.X, "volume": sim.volume, "mass": sim.mass, "body": sim.body}
        self.path = Path(path)
        try:
            self.writer = ResultWriter(self.path, preset=preset.name, parameters=dict(P),
                                       static=static, dim=sim.dim, overwrite=overwrite,
                                       complevel=complevel, solver_version=solver.__version__,
                                       title=f"solidsph {preset.name}: {preset.description}",
                                       probe_units=probe_units(sim.scene.probes),
                                       probe_attributes=expected_attributes(preset, P),
                                       flush_frames=RUN_FLUSH_FRAMES,
                                       flush_seconds=RUN_FLUSH_SECONDS)
        except (FileExistsError, OSError) as e:
            raise InputError(f"parameter '--out': value {str(self.path)!r} cannot be written "
                             f"({e}); allowed: a new, writable path ending in .nc, or add "
                             f"--overwrite") from None

    def frame(self, fr):
        self.writer.append(fr)

    def set_attributes(self, attrs):
        """Extra global attributes (e.g. the energy certificate's margin)."""
        for k, v in attrs.items():
            self.writer.set_attribute(k, v)

    def fail(self, why):
        self.writer.fail(why)

    def close(self, status="complete"):
        self.writer.close(status)


class VTKOutput:
    """ParaView files (`solver.export.vtk.VTKWriter`: a ``.vtp`` per frame and a ``.pvd``)."""

    def __init__(self, directory, preset, *, overwrite=False):
        from solver.export.vtk import VTKWriter

        try:
            self.writer = VTKWriter(directory, prefix=preset.name, overwrite=overwrite)
        except (FileExistsError, OSError) as e:
            raise InputError(f"parameter '--vtk': value {str(directory)!r} cannot be used ({e}); "
                             f"allowed: a directory without a '{preset.name}' series, or add "
                             f"--overwrite") from None

    def frame(self, fr):
        try:
            self.writer.append_frame(fr)  # probes go to field data
        except OSError as e:  # disk full, file-size limit: the frames so far stay
            raise OutputError(self.writer.directory, e.strerror or str(e)) from e

    def fail(self, why):
        with contextlib.suppress(OSError):  # the .pvd as of the last frame stays
            self.writer.close()

    def close(self, status="complete"):
        self.writer.close()


# ----------------------------------------------------------------------------- the session
@dataclass
class Session:
    """A resolved preset and its simulation, ready to run with outputs.

    ``preset``: `solver.presets.Preset`; ``P``: the resolved `Params`; ``overrides``: the
    values given (for messages); ``sim``: the `Simulation` (built by `open`).
    """

    preset: Any
    P: Any
    overrides: dict = field(default_factory=dict)
    sim: Any = None
    output_wall: float = 0.0  # s spent in the outputs
    energy: Any = None  # the `EnergyCertificate` of the last `run`

    @classmethod
    def open(cls, preset_arg, sets=(), params=None) -> Session:
        """Load, resolve and build (`InputError` on any bad input; nothing written)."""
        preset, P, overrides = resolve(preset_arg, sets, params)
        s = cls(preset, P, overrides)
        s.sim = build_simulation(preset, P, overrides)
        return s

    def run(self, outputs=(), progress: Callable | None = None, progress_interval=0.2,
            live: Callable | None = None, live_interval=None):
        """Run to ``t_end`` writing a frame at each of `frame_times` into every output.

        ``progress(sim)`` is called every ``progress_interval`` s of wall time and
        ``live(sim)`` every ``live_interval`` s (live views). On a `NumericalFailure` or an
        interrupt the outputs are closed as failed (the frames so far kept) and the
        exception propagates; on success they are closed with the `EnergyCertificate`'s
        status (``complete``, or ``complete: energy check failed at t = ...``) and its
        margin as attributes (``energy_check``, ``energy_margin``, ``energy_tolerance``). Every frame is
        checked finite before it is written (`check_frame`): a non-finite energy, momentum,
        stress or probe is a `NumericalFailure` naming the field. Under
        `signals_as_exceptions` a SIGTERM closes them as ``failed: terminated``.
        """
        from solver.simulation import Callback, NumericalFailure

        sim, probes = self.sim, dict(self.sim.scene.probes)
        self.energy = cert = EnergyCertificate(sim)

        def on_frame(s):
            t0 = time.perf_counter()
            fr = record_frame(s, probes)  # checked finite before anything is written
            cert.check(fr, s)  # a gross energy rise fails the run before the frame is kept
            with _critical():  # a signal waits until the frame is in every output
                for o in outputs:
                    o.frame(fr)
            self.output_wall += time.perf_counter() - t0

        cbs = [Callback(on_frame, times=frame_times(self.P)),
               # a signal ends the run between steps (between compiled calls of steps:
               # at most integrator.CHUNK_STEPS steps later)
               Callback(check_signals, every_steps=1, coalesce=True)]
        if progress is not None:
            cbs.append(Callback(progress, wall_interval=progress_interval))
        if live is not None:
            cbs.append(Callback(live, wall_interval=live_interval))
        try:
            sim.run(self.P["t_end"], cbs)
        except BaseException as e:
            if isinstance(e, KeyboardInterrupt):
                why = "interrupted by the user"
            elif isinstance(e, Terminated):
                why = "terminated"
            else:
                why = (str(e) if isinstance(e, (NumericalFailure, OutputError))
                       else f"{type(e).__name__}: {e}")
            with _critical():  # a second signal waits until the outputs are closed
                for o in outputs:
                    o.fail(why)
            raise
        with _critical():
            for o in outputs:
                if hasattr(o, "set_attributes"):
                    o.set_attributes(cert.attributes())
                o.close(cert.status())
        return sim.t
