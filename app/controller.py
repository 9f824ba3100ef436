"""The run controller: one `Simulation` in a worker thread, commands in, frames out.

The workbench (and its tests) never touch the simulation directly. A `RunController`
owns it in a worker thread; everything else talks to it through

* **commands** (`run`, `pause`, `step`, `reset`, `rebuild`, `load_preset`, `set_param`,
  `export`) that go in through a queue and are carried out *between two steps*; each
  returns a `concurrent.futures.Future` that resolves once the worker has done it;
* **frames** that come out through a `LatestSlot`, a bounded (size one) latest-wins slot
  that any number of consumers (browser tabs, the 3-D viewer, a benchmark client) read
  at their own pace: the worker publishes at a wall-clock rate (default 25 Hz) however
  fast it steps, and a publish never waits for a consumer;
* **status** (`status()`: state, time, step, ``Δt``, steps/s, particles, compile state,
  the ballistic-energy indicator, pending edits, the last refusal) and **history**
  (`history`: energies, ``Δt`` and the preset's probes against time, for plots).

Parameters are the preset's own (`solver.presets.Preset.params`). An edit is validated
exactly as ``solidsph run --set NAME=VALUE`` validates it, so a refused value gets the
very message the CLI prints. A parameter declared ``live=True`` (load amplitudes, ramp
times) is applied between two steps of the running simulation: the preset's ``build`` is
called with the new value and the values and time functions of its boundary conditions
are copied, by name, onto the running simulation's boundary-condition objects. Any other
parameter is kept *pending* and applied when the scene is rebuilt (`reset` / `rebuild`).

The frames of the preset's output schedule (``frames`` evenly spaced over ``t_end``, as
``solidsph run`` writes them) are recorded in memory as the run goes; `export` writes
them, plus the current state, to a netCDF result set and a ParaView series in a
server-side folder.

Only the worker thread calls numba kernels (building, stepping, observers); consumers
only read arrays the worker has already copied.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import datetime as _dt
import json
import math
import os
import queue
import threading
import time
import traceback
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = [
    "FIELD_INFO",
    "EditRefused",
    "LatestSlot",
    "LiveFrame",
    "RunController",
    "SceneInfo",
]

#: Colour fields of the live view: name -> (label, unit).
FIELD_INFO: dict[str, tuple[str, str]] = {
    "von_mises": ("von Mises stress", "Pa"),
    "pressure": ("pressure", "Pa"),
    "speed": ("velocity magnitude |v|", "m s-1"),
    "displacement": ("displacement magnitude |u|", "m"),
    "J": ("Jacobian J", "1"),
    "plastic_strain": ("equivalent plastic strain", "1"),
    "crack": ("crack flag", "1"),
}

#: Fields every scene has; ``plastic_strain`` and ``crack`` appear only where the scene
#: computes them (the solver's result frame carries them).
BASE_FIELDS = ("von_mises", "pressure", "speed", "displacement", "J")

STATES = ("building", "idle", "compiling", "running", "paused", "finished", "failed")

# Whether a step has completed in this process (numba compiles or loads its kernels on
# the first one: the status says "compiling kernels" until then).
_KERNELS_READY = threading.Event()
#: a running scene that steps compiled (`solver.simulation.Simulation.steps_towards`) takes
#: its steps in calls of at most this much wall time (s) between the worker's turns (edits,
#: pause, publishing): about as fast as `solidsph run`, whose calls take up to
#: `solver.integrator.CHUNK_STEPS` steps, and an edit still lands between two steps
CHUNK_WALL = 0.02


class EditRefused(ValueError):
    """A parameter edit, preset or rebuild that was refused.

    ``message`` is exactly what ``solidsph`` prints after ``error: `` for the same input
    (``str(e)`` is the message; `cli_line` is the whole line the CLI prints).
    """

    def __init__(self, message: str, name: str | None = None, value: Any = None):
        super().__init__(message)
        self.message = message
        self.name = name
        self.value = value

    @property
    def cli_line(self) -> str:
        return f"error: {self.message}"

    def __str__(self) -> str:
        return self.message


@dataclass
class SceneInfo:
    """Static facts of the scene currently built (one per `generation`)."""

    generation: int
    preset: str
    particles: int
    dim: int
    dx: float
    X: np.ndarray  # (N, 3) float32 reference positions
    lo: np.ndarray  # (3,) bounding box of X
    hi: np.ndarray
    fields: tuple[str, ...]  # colour fields available
    probes: tuple[str, ...]


@dataclass
class LiveFrame:
    """One published state for live views (float32 copies; the solver keeps going)."""

    seq: int
    generation: int
    time: float
    step: int
    x: np.ndarray  # (N, 3) float32 current positions
    fields: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N,) float32
    crack: np.ndarray | None = None  # (N,) bool where the scene has fracture
    replay: int | None = None  # the timeline index when this is a replayed frame
    walls: tuple = ()  # the rigid walls' points at this time, (3,) m each (`scene_walls`)


def scene_walls(sim) -> list[tuple[Any, np.ndarray, np.ndarray]]:
    """The scene's rigid walls as ``(name, point, unit normal)`` now (``point`` at
    ``sim.t``: a die moves; the normal points into the body). Read from the solver's
    running wall states (`solver.boundary.rigid_wall.RigidWalls.state`)."""
    from solver.boundary import RigidWall

    out = []
    for bc in getattr(sim.scene, "boundaries", ()) or ():
        if isinstance(bc, RigidWall):
            kind, i = sim.boundary_of(bc)
            wall = kind.walls[i]
            pos, _ = kind.state(sim, wall, sim.t)
            out.append((bc.name, np.asarray(pos, float).copy(), np.asarray(wall.n, float).copy()))
    return out


def symmetry_planes(sim) -> list[tuple[np.ndarray, np.ndarray]]:
    """The scene's symmetry planes ``(point, unit normal)``: the mirror images across them
    are the rest of the body the model stands for (a quarter Taylor bar is the whole bar
    with its three images). Skew-symmetry planes are left out: their image is not a
    mirror image (the tangential displacement changes sign)."""
    from solver.boundary.mirror import Symmetry

    out = []
    for bc in getattr(sim.scene, "boundaries", ()) or ():
        if isinstance(bc, Symmetry):
            n = np.asarray(bc.normal, float)
            out.append((np.asarray(bc.point, float), n / np.linalg.norm(n)))
    return out


class LatestSlot:
    """A bounded, latest-wins hand-over of one item from a producer to many consumers.

    `put` never blocks on consumers (it replaces whatever was there); each consumer keeps
    the sequence number of the last item it took and asks for a newer one.
    """

    def __init__(self):
        self._cond = threading.Condition()
        self._item = None
        self._seq = 0

    def put(self, item) -> int:
        with self._cond:
            self._seq += 1
            if hasattr(item, "seq"):
                item.seq = self._seq
            self._item = item
            self._cond.notify_all()
            return self._seq

    @property
    def seq(self) -> int:
        return self._seq

    def latest(self):
        """The last item put (or ``None``)."""
        return self._item

    def wait_newer(self, seq: int, timeout: float | None = None):
        """The latest item if its sequence number is above ``seq``, waiting up to
        ``timeout`` seconds for one; ``None`` on timeout."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._seq > seq, timeout):
                return None
            return self._item


class History:
    """Global series sampled as the run goes (for plots): append-only columns.

    Columns: ``time``, ``step``, ``dt``, ``kinetic_energy`` ``K``, ``strain_energy``
    ``W_e``, ``ballistic_energy`` ``B = K + W_e``, ``external_work`` ``W_ext``,
    ``plastic_work`` ``W_p``, ``fracture_dissipation`` ``D_frac``, ``edit_work`` ``W_edit``
    (the jumps of ``K + W_e`` at live material edits), ``numerical_dissipation``
    ``E_0 + W_ext + W_edit − K − W_e − W_p − D_frac`` with ``E_0 = K + W_e`` at ``t = 0``
    (what the scheme dissipated, J; J m-1 in 2-D), ``c_p`` (m s-1); with fracture ``crack_length`` (m; m² in 3-D),
    ``crack_tip_distance`` (m, sub-spacing) and ``tip_speed`` (m s-1; both
    `solver.observers.crack_tip_motion`: a line through the last insertions), the
    Rayleigh speed ``c_R`` (m s-1; NaN without fracture); ``probe_<name>`` for the preset's
    probes, angles (unit rad or degree) unwrapped (no jump of a whole turn between samples).
    `generation` changes when the run is rebuilt (consumers then start over).
    """

    BASE = ("time", "step", "dt", "kinetic_energy", "strain_energy", "ballistic_energy",
            "external_work", "plastic_work", "fracture_dissipation", "edit_work",
            "numerical_dissipation", "c_p", "crack_length", "crack_tip_distance", "tip_speed",
            "c_R")

    def __init__(self, probes=(), generation=0):
        self._lock = threading.Lock()
        self.generation = generation
        self.columns = list(self.BASE) + [f"probe_{p}" for p in probes]
        self._data = {c: [] for c in self.columns}

    def append(self, row: dict):
        with self._lock:
            for c in self.columns:
                self._data[c].append(float(row.get(c, math.nan)))

    def __len__(self):
        return len(self._data["time"])

    def since(self, index: int = 0) -> dict[str, list[float]]:
        """Rows from ``index`` on, as columns."""
        with self._lock:
            return {c: v[index:] for c, v in self._data.items()}

    def column(self, name) -> np.ndarray:
        with self._lock:
            return np.asarray(self._data[name], float)


def _stamp() -> str:
    return _dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def _fmt_set_value(v: Any) -> str:
    """A resolved value as the text of a ``--set`` (round-trips through validation)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


class RunController:
    """Owns one simulation in a worker thread (see the module docstring).

    Parameters
    ----------
    preset : str
        Preset name (a file in ``presets/``) or path to a preset file.
    overrides : mapping, optional
        Parameter values (dotted names), as ``--set`` would give them.
    frame_rate : float
        Live frames published per wall-clock second (default 25).
    export_dir : path
        Server-side folder for exports (default ``results/workbench``).
    live_fields : iterable of str
        Colour fields computed for each live frame (the viewer changes them with
        `set_live_fields`); only these are computed, to keep the solver's cost down.
    history_points : int
        Target number of history samples over ``t_end`` (plus one every
        ``history_wall`` seconds of wall-clock time at the least).
    timeline_points, timeline_bytes, timeline_wall
        The replay timeline: up to ``timeline_points`` frames evenly spaced over
        ``t_end`` (and one every ``timeline_wall`` seconds of wall-clock time at the least),
        fewer where ``timeline_bytes`` would be exceeded; past that every second frame is
        dropped (the timeline keeps spanning the whole run).

    Raises
    ------
    EditRefused
        If the preset or overrides are invalid (the CLI's message); the scene itself is
        built in the worker (state ``building``), a failure there leaves state
        ``failed`` with the message.
    """

    def __init__(self, preset: str = "twisting_column", overrides=None, *,
                 frame_rate: float = 25.0, export_dir: str | os.PathLike = "results/workbench",
                 live_fields=("von_mises",), history_points: int = 400,
                 history_wall: float = 1.0, timeline_points: int = 200,
                 timeline_bytes: int = 256 * 2**20, timeline_wall: float = 0.25):
        self.frame_rate = float(frame_rate)
        self.export_dir = Path(export_dir)
        self.history_points = int(history_points)
        self.history_wall = float(history_wall)
        self.timeline_points = int(timeline_points)
        self.timeline_wall = float(timeline_wall)
        self._last_tl_wall = -math.inf
        self._tl_cost = 0.0  # wall-clock seconds the last timeline frame took
        self.timeline_bytes = int(timeline_bytes)
        self._timeline: list[LiveFrame] = []
        self._replay: int | None = None  # the timeline frame shown (None: the live state)
        self._replay_playing = False
        self._replay_clock = (0.0, 0.0)  # (wall clock, simulated time) when playback started
        self._loop = False
        self._speed: float | None = None  # simulated s per wall-clock s (None: full speed)
        self._pace = (0.0, 0.0)  # (wall clock, simulated time) when pacing started
        self._step_wall = 1.0  # wall time (s) of a compiled step at the last call (`_steps`)
        self.frames = LatestSlot()
        self._live_fields = frozenset(live_fields)
        self._q: queue.Queue = queue.Queue()
        self._lock = threading.RLock()
        self._closed = False
        self._recorded: list[dict] = []
        self._edits: list[dict] = []
        self._edit_work = 0.0  # J: the jumps of K + W_e at live material edits
        self._E0 = 0.0  # J: K + W_e at t = 0
        self._pending: dict[str, Any] = {}
        self._generation = 0
        self._sim = None
        self.scene_info: SceneInfo | None = None
        self.probe_units: dict[str, str] = {}
        #: probe name -> `solver.presets.ExpectedRange` of the scene now built, and the
        #: result-set attributes they give (``expected_applies`` says whether the run's
        #: initial physical parameters are the defaults the ranges are for)
        self.expected: dict = {}
        self.expected_attributes: dict[str, dict] = {}
        self.history = History()
        self._state = "building"
        self._message = ""
        self._last_error = ""
        self._status: dict[str, Any] = {}
        self._rate_window: collections.deque = collections.deque(maxlen=64)
        # validated in the caller's thread: a bad preset or value raises here
        self._preset, self._preset_arg = self._load(preset)
        self.P = self._resolve_all(self._preset, overrides or {})
        self._overrides = self._non_default(self._preset, self.P)
        self._t_end = float(self.P["t_end"])
        self._tol = 1e-9 * max(abs(self._t_end), 1e-30)
        self._update_status()
        self._thread = threading.Thread(target=self._worker, name="solidsph-run", daemon=True)
        self._thread.start()
        self._initial = self._submit("rebuild", preset=self._preset, P=self.P)

    # ================================================================== public API
    @property
    def preset(self):
        """The `solver.presets.Preset` of the current run."""
        return self._preset

    @property
    def state(self) -> str:
        return self._state

    @property
    def pending(self) -> dict[str, Any]:
        """Validated edits that wait for a rebuild (name -> value)."""
        with self._lock:
            return dict(self._pending)

    @property
    def generation(self) -> int:
        """Increments on every rebuild (live views and plots start over then)."""
        return self._generation

    def status(self) -> dict[str, Any]:
        """A snapshot of the run's state (a fresh dict; safe to keep)."""
        return dict(self._status)

    def param_specs(self) -> list[dict[str, Any]]:
        """The preset's parameters (`solver.params.Param.as_dict`) with their ``value``
        in the current run and a ``pending`` value where an edit waits for a rebuild."""
        with self._lock:  # one preset's list with that preset's values (a switch is atomic)
            preset, P, pend = self._preset, self.P, dict(self._pending)
        out = []
        for d in preset.params.as_list():
            d["value"] = P.get(d["name"], d["default"])
            d["pending"] = pend.get(d["name"])
            d["is_pending"] = d["name"] in pend
            d["preset"] = preset.name
            out.append(d)
        return out

    def ready(self, timeout: float = 60.0) -> "RunController":
        """Wait until the first build is done (re-raises a refused build)."""
        self._initial.result(timeout)
        return self

    def run(self) -> cf.Future:
        """Start or resume marching towards ``t_end`` (from the live state: a replay ends)."""
        return self._submit("run")

    # ---------------------------------------------------------------- the timeline
    def replay(self, index: int) -> cf.Future:
        """Show timeline frame ``index`` (negative: from the end) instead of the live state;
        a running run is paused first. Result: ``{"index", "time", "step", "frames"}``.

        The timeline holds up to ``timeline_points`` frames evenly spaced over ``t_end``
        (fewer where ``timeline_bytes`` would be exceeded: float32 positions and every
        colour field), each published exactly as it was when recorded."""
        return self._submit("replay", index=int(index))

    def replay_step(self, delta: int = 1) -> cf.Future:
        """Frame by frame: the timeline frame ``delta`` after (before) the one shown."""
        return self._submit("replay_step", delta=int(delta))

    def play_replay(self, on: bool = True) -> cf.Future:
        """Play the timeline from the frame shown (from the start when at its end), at the
        playback speed (`set_speed`; default: the whole timeline in 10 s), or stop it."""
        return self._submit("play_replay", on=bool(on))

    def live(self) -> cf.Future:
        """Leave the replay: show the live state again."""
        return self._submit("show_live")

    def set_loop(self, on: bool) -> cf.Future:
        """Loop: the replay starts again at its end, and a finished run replays in a loop."""
        return self._submit("set_loop", on=bool(on))

    def set_speed(self, factor: float | None) -> cf.Future:
        """Playback speed as simulated seconds per wall-clock second (1: real time, 1e-5:
        a 10 µs event over a second); ``None``: as fast as the machine goes. It paces the
        run (never faster than this) and the replay."""
        if factor is not None:
            f = float(factor)
            if not (math.isfinite(f) and f > 0):
                raise EditRefused(f"parameter 'speed': value {factor!r} is not allowed; allowed: "
                                  "a number > 0 (simulated seconds per second) or none",
                                  "speed", factor)
            factor = f
        return self._submit("set_speed", factor=factor)

    def continue_to(self, t_end) -> cf.Future:
        """Raise ``t_end`` (validated as ``--set t_end=...``; above the current time) and
        go on from where the run stands, without a reset: a finished run is paused, ready
        to run on; the output schedule goes on at the same spacing."""
        v = self.validate("t_end", t_end)
        return self._submit("continue_to", t_end=v)

    def pause(self) -> cf.Future:
        """Stop after the step in progress."""
        return self._submit("pause")

    def step(self, n: int = 1) -> cf.Future:
        """Take ``n`` steps (from idle or paused) and stay paused. Result: the step count."""
        return self._submit("step", n=int(n))

    def reset(self) -> cf.Future:
        """Rebuild the scene from ``t = 0`` with the current values and the pending edits
        (*Apply & reset*: a run that was going on goes on from ``t = 0``)."""
        return self.rebuild()

    def rebuild(self, overrides=None) -> cf.Future:
        """Rebuild with the pending edits and ``overrides`` (validated here first); a run
        that was going on goes on in the new scene.

        Raises `EditRefused` at once for an invalid value; a scene that cannot be built
        fails the future with `EditRefused` (the previous run is kept then).
        """
        with self._lock:
            merged = dict(self._overrides)
            merged.update(self._pending)
        for name, value in (overrides or {}).items():
            merged[name] = self.validate(name, value)
        P = self._resolve_all(self._preset, merged)
        return self._submit("rebuild", preset=self._preset, P=P, resume=True)

    def load_preset(self, preset: str, overrides=None) -> cf.Future:
        """Replace the run by a new preset (name or path) and rebuild."""
        pr, arg = self._load(preset)
        P = self._resolve_all(pr, overrides or {}, arg=arg)
        return self._submit("rebuild", preset=pr, P=P, preset_arg=arg)

    def validate(self, name: str, value: Any) -> Any:
        """Validate one edit as ``--set NAME=VALUE`` would; returns the converted value.

        Raises `EditRefused` with the CLI's message.
        """
        text = value if isinstance(value, str) else _fmt_set_value(value)
        P = self._cli_resolve(self._preset, self._preset_arg, [f"{name}={text}"])
        return P[name]

    def set_param(self, name: str, value: Any, preset: str | None = None) -> dict[str, Any]:
        """Edit one parameter (of ``preset``, when given: an edit made in the form of a
        preset that has been replaced meanwhile is refused, never applied to the new one).

        Returns ``{"name", "value", "live": bool, "future"}``: a live parameter is
        applied between two steps (``future`` resolves to ``{"step", "time"}`` of the
        moment it took effect); any other is kept pending until `reset` / `rebuild`
        (``future`` is ``None``). Raises `EditRefused` (the CLI's message) for an
        invalid value; nothing changes then.
        """
        if preset is not None and preset != self._preset.name:
            raise EditRefused(f"parameter '{name}': the form was that of preset '{preset}', the "
                              f"run is now '{self._preset.name}'; edit the new form", name, value)
        v = self.validate(name, value)
        spec = self._preset.params[name]
        if spec.live:
            fut = self._submit("live", name=name, value=v)
            with self._lock:
                self._pending.pop(name, None)
            return {"name": name, "value": v, "live": True, "future": fut}
        with self._lock:
            if v == self.P.get(name):
                self._pending.pop(name, None)
            else:
                self._pending[name] = v
        self._refresh_pending()
        return {"name": name, "value": v, "live": False, "future": None}

    def discard_pending(self):
        """Forget the edits that wait for a rebuild."""
        with self._lock:
            self._pending.clear()
        self._refresh_pending()

    def _refresh_pending(self):
        """Caller-thread status refresh: only the pending edits change."""
        st = dict(self._status)
        st["pending"] = self.pending
        self._status = st

    def refresh(self) -> cf.Future:
        """Publish a fresh live frame now (e.g. after `set_live_fields` while paused)."""
        return self._submit("publish")

    def set_live_fields(self, fields):
        """Colour fields to compute for live frames (unknown names are ignored)."""
        self._live_fields = frozenset(fields)

    def recorded_frames(self) -> int:
        with self._lock:
            return len(self._recorded)

    def export(self, netcdf: bool = True, vtk: bool = True, directory=None,
               include_current: bool = True, timeout: float = 120.0) -> dict[str, Any]:
        """Write the frames so far to a netCDF result set and/or a ParaView series.

        The frames of the output schedule recorded so far are written, and (with
        ``include_current``) the current state as a last frame when it is later than the
        last scheduled one. The file's ``status`` is ``complete`` when the run reached
        ``t_end``, ``partial`` for a paused or unfinished run and ``failed: ...`` after a
        numerical failure; ``workbench_run`` says where the run stood and
        ``parameters`` holds the values the run started from (its build) and ``edit_log``
        (JSON) every live edit since: ``step``, ``time`` (s), ``name``, ``old``, ``new``
        and what it changed (``c_p``, the next ``Δt``, the jump of ``K + W_e``). Runs in the caller's
        thread; only the snapshot of the current state is taken by the worker, between
        two steps.

        Returns ``{"netcdf": path, "vtk_dir": path, "pvd": path, "vtk_zip": path,
        "frames": n}`` (absolute paths; only the kinds asked for).
        """
        snap = self._submit("snapshot", current=include_current).result(timeout)
        frames, info = snap["frames"], snap["info"]
        if not frames:
            raise EditRefused("nothing to export yet: no frame has been recorded")
        out_dir = Path(directory) if directory is not None else self.export_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        base = f"{info['preset']}-{_stamp()}"
        k = 1
        while any(out_dir.glob(base + ("" if k == 1 else f"-{k}") + "*")):
            k += 1
        base = base + ("" if k == 1 else f"-{k}")
        result: dict[str, Any] = {"frames": len(frames)}
        # `complete` only for a run that reached t_end; a paused or unfinished one is
        # `partial` (../shared/spec/interfaces.md), a failed one `failed: ...`
        # (a finished run whose energy certificate failed: the CLI's
        # ``complete: energy check failed at t = ...``)
        status = {"finished": info["energy_status"], "failed": f"failed: {info['message']}"}.get(
            info["state"], "partial")
        if netcdf:
            import solver
            from solver.export.netcdf import ResultWriter

            path = (out_dir / f"{base}.nc").resolve()
            w = ResultWriter(path, preset=info["preset"], parameters=info["P0"],
                             static=info["static"], dim=info["dim"],
                             solver_version=solver.__version__,
                             title=f"solidsph {info['preset']}: {info['description']}",
                             probe_units=info["probe_units"],
                             probe_attributes=info.get("probe_attributes"))
            try:
                for fr in frames:
                    w.append(fr)
                w.set_attribute("workbench_run", info["run_note"])
                w.set_attribute("edit_log", json.dumps(info["edits"]))
                for k, v in info["energy"].items():  # energy_check, _margin, _tolerance
                    w.set_attribute(k, v)
            except BaseException as e:
                w.fail(f"export failed: {type(e).__name__}: {e}")
                raise
            w.close(status)
            result["netcdf"] = str(path)
        if vtk:
            from solver.export.vtk import VTKWriter

            vdir = (out_dir / f"{base}-paraview").resolve()
            with VTKWriter(vdir, prefix=info["preset"]) as vw:
                for fr in frames:
                    vw.append_frame({k: v for k, v in fr.items() if not k.startswith("probe_")})
                pvd = vw.pvd_path
            zpath = (out_dir / f"{base}-paraview.zip").resolve()
            with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as z:
                for f in sorted(os.listdir(vdir)):
                    z.write(vdir / f, arcname=f"{base}-paraview/{f}")
            result.update(vtk_dir=str(vdir), pvd=str(pvd), vtk_zip=str(zpath))
        return result

    def wait_for(self, predicate: Callable[[dict], bool], timeout: float = 30.0,
                 poll: float = 0.01) -> dict[str, Any]:
        """Wait until ``predicate(status())`` holds; returns that status (TimeoutError)."""
        end = time.monotonic() + timeout
        while True:
            s = self.status()
            if predicate(s):
                return s
            if time.monotonic() > end:
                raise TimeoutError(f"status did not reach the condition in {timeout} s: {s}")
            time.sleep(poll)

    def close(self, timeout: float = 10.0):
        """Stop the worker thread (the simulation is dropped)."""
        if self._closed:
            return
        self._closed = True
        self._q.put(("close", {}, cf.Future()))
        self._thread.join(timeout)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ================================================================== validation
    @staticmethod
    def _load(name):
        """Load a preset with the CLI's messages; returns (Preset, the name to reload it)."""
        from solver import presets, session

        try:
            pr = session.load_preset(name)
        except session.InputError as e:
            raise EditRefused(str(e), name="PRESET", value=name) from None
        arg = pr.name if pr.name in presets.available() and \
            Path(presets.available()[pr.name]).resolve() == Path(pr.path).resolve() else str(pr.path)
        return pr, arg

    @staticmethod
    def _cli_resolve(preset, preset_arg, sets):
        """Resolve ``--set`` items with the run session's validation (`solver.session.resolve`,
        the same code and messages as ``solidsph run --set``)."""
        from solver import session

        try:
            _, P, _ = session.resolve(preset_arg, sets)
            return P
        except session.InputError as e:
            name = sets[0].partition("=")[0].strip() if len(sets) == 1 else None
            raise EditRefused(str(e), name=name) from None

    def _resolve_all(self, preset, overrides, arg=None):
        """Validate a whole set of overrides (CLI messages); returns `Params`."""
        arg = self._preset_arg if arg is None else arg
        sets = [f"{k}={v if isinstance(v, str) else _fmt_set_value(v)}"
                for k, v in overrides.items()]
        if not sets:
            return preset.resolve({})
        return self._cli_resolve(preset, arg, sets)

    @staticmethod
    def _non_default(preset, P):
        return {p.name: P[p.name] for p in preset.params if P[p.name] != p.default}

    # ================================================================== worker side
    def _submit(self, kind, **kw) -> cf.Future:
        fut: cf.Future = cf.Future()
        if self._closed:
            fut.set_exception(RuntimeError("the run controller is closed"))
            return fut
        self._q.put((kind, kw, fut))
        return fut

    def _worker(self):
        while True:
            running = self._state == "running"
            wait = self._idle_wait() if not running else self._pace_wait()
            try:
                cmd = self._q.get_nowait() if wait == 0.0 else self._q.get(timeout=wait)
            except queue.Empty:
                cmd = None
            if cmd is not None:
                kind, kw, fut = cmd
                if kind == "close":
                    fut.set_result(None)
                    return
                try:
                    res = getattr(self, f"_do_{kind}")(**kw)
                    fut.set_result(res)
                except BaseException as e:  # noqa: BLE001 - reported through the future
                    if not isinstance(e, EditRefused):
                        traceback.print_exc()
                        self._last_error = f"{type(e).__name__}: {e}"
                    fut.set_exception(e)
                self._update_status()
                continue
            if self._state == "running":
                if self._pace_wait() > 0.0:
                    continue  # ahead of the playback speed
                try:
                    self._advance(chunked=True)
                except Exception as e:  # noqa: BLE001
                    self._fail(e)
            elif self._replay_playing:
                self._replay_tick()

    def _idle_wait(self):
        """How long the idle worker waits for a command (a playing replay ticks)."""
        return 1.0 / self.frame_rate if self._replay_playing else 0.1

    def _pace_wait(self):
        """Seconds the run is ahead of the playback speed (0: step now)."""
        if self._speed is None or self._sim is None:
            return 0.0
        w0, t0 = self._pace
        ahead = (self._sim.t - t0) / self._speed - (time.perf_counter() - w0)
        return min(max(ahead, 0.0), 1.0 / self.frame_rate)

    def _replay_speed(self):
        if self._speed is not None:
            return self._speed
        tl = self._timeline
        return max(tl[-1].time - tl[0].time, 1e-300) / 10.0  # the whole timeline in 10 s

    def _replay_tick(self):
        tl = self._timeline
        w0, t0 = self._replay_clock
        t_show = t0 + self._replay_speed() * (time.perf_counter() - w0)
        if t_show > tl[-1].time * (1 + 1e-12):
            if self._loop and len(tl) > 1:
                self._replay_clock = (time.perf_counter(), tl[0].time)
                self._show(0)
            else:
                self._replay_playing = False
                self._show(len(tl) - 1)
            return
        k = int(np.searchsorted([f.time for f in tl], t_show, side="right")) - 1
        if k != self._replay:
            self._show(max(k, 0))
        else:
            self._update_status()

    def _show(self, k):
        """Publish timeline frame ``k`` as it was recorded (the same arrays)."""
        import dataclasses

        self._replay = k
        fr = self._timeline[k]
        self.frames.put(dataclasses.replace(fr, replay=k))
        self._update_status()
        return {"index": k, "time": fr.time, "step": fr.step, "frames": len(self._timeline)}

    def _stop_for_replay(self):
        if not self._timeline:
            raise EditRefused("nothing to replay yet: no frame has been recorded")
        if self._state in ("running", "compiling"):
            self._state = "paused"

    def _do_replay(self, index):
        self._stop_for_replay()
        n = len(self._timeline)
        k = index + n if index < 0 else index
        if not 0 <= k < n:
            raise EditRefused(f"parameter 'frame': value {index} is not allowed; allowed: "
                              f"0 to {n - 1} (or -1 to -{n} from the end)", "frame", index)
        self._replay_playing = False
        return self._show(k)

    def _do_replay_step(self, delta):
        self._stop_for_replay()
        cur = len(self._timeline) - 1 if self._replay is None else self._replay
        self._replay_playing = False
        return self._show(min(max(cur + delta, 0), len(self._timeline) - 1))

    def _do_play_replay(self, on):
        if not on:
            self._replay_playing = False
            self._update_status()
            return self._replay
        self._stop_for_replay()
        tl = self._timeline
        k = 0 if self._replay is None or self._replay >= len(tl) - 1 else self._replay
        self._replay_clock = (time.perf_counter(), tl[k].time)
        self._replay_playing = True
        return self._show(k)

    def _do_show_live(self):
        self._replay, self._replay_playing = None, False
        self._publish()
        return self._state

    def _do_set_loop(self, on):
        self._loop = on
        if on and self._state == "finished" and len(self._timeline) > 1 and \
                not self._replay_playing:
            self._do_play_replay(True)
        return on

    def _do_set_speed(self, factor):
        self._speed = factor
        if self._sim is not None:
            self._pace = (time.perf_counter(), self._sim.t)
        if self._replay_playing and self._replay is not None:
            self._replay_clock = (time.perf_counter(), self._timeline[self._replay].time)
        return factor

    def _do_continue_to(self, t_end):
        sim = self._sim
        if sim is None or t_end <= sim.t + self._tol:
            t = 0.0 if sim is None else sim.t
            raise EditRefused(f"parameter 't_end': value {_fmt_set_value(t_end)} is not allowed; "
                              f"allowed: a time after the current t = {t:.6g} s", "t_end", t_end)
        old = self._t_end
        times = list(self._record_times)
        gap = (times[-1] - times[0]) / max(len(times) - 1, 1) if len(times) > 1 else t_end
        while times[-1] + gap < t_end * (1 - 1e-12):
            times.append(times[-1] + gap)
        if times[-1] < t_end:
            times.append(t_end)
        self._record_times = [t for t in times if t <= t_end * (1 + 1e-12)]
        self._t_end = float(t_end)
        self._tol = 1e-9 * max(abs(self._t_end), 1e-30)
        self._hist_dt = self._t_end / max(self.history_points, 1)
        P = type(self.P)(self.P)
        P["t_end"] = self._t_end
        P["frames"] = len(self._record_times)
        with self._lock:
            self.P = P
            self._edits.append({"name": "t_end", "old": old, "new": self._t_end,
                                "value": self._t_end, "time": float(sim.t),
                                "step": int(sim.step_count), "changed": ["t_end"]})
        if self._state == "finished":
            self._state, self._message = "paused", f"t_end raised to {t_end:g} s: Run goes on"
        self._update_status()
        return {"t_end": self._t_end, "state": self._state}

    # ---------------------------------------------------------------- commands
    def _do_rebuild(self, preset, P, preset_arg=None, resume=False):
        from solver import session
        from solver.session import frame_times

        prev_state, prev_msg = self._state, self._message
        self._state = "building"
        self._message = ("building the scene (first build compiles the neighbour kernels)"
                         if not _KERNELS_READY.is_set() else "building the scene")
        self._update_status()
        overrides = self._non_default(preset, P)
        try:
            sim = session.build_simulation(preset, P, overrides)
        except session.InputError as e:
            refused = EditRefused(str(e))
            self._last_error = refused.cli_line
            if self._sim is None:
                self._state, self._message = "failed", str(e)
            else:
                self._state, self._message = prev_state, prev_msg
            raise refused from None
        except Exception as e:
            if self._sim is None:
                self._state, self._message = "failed", f"{type(e).__name__}: {e}"
            else:
                self._state, self._message = prev_state, prev_msg
            raise
        from solver.observers import frame as _frame  # noqa: F401 - import in the worker

        with self._lock:
            self._preset = preset
            if preset_arg is not None:
                self._preset_arg = preset_arg
            self.P = P
            self._P0 = P  # the values the run starts from (a live edit replaces self.P)
            self._overrides = overrides
            self._pending.clear()
            self._recorded = []
            self._edits = []
            self._edit_work = 0.0
            self._generation += 1
            self._sim = sim
        self._last_error = ""
        self._t_end = float(P["t_end"])
        self._tol = 1e-9 * max(abs(self._t_end), 1e-30)
        self._record_times = [float(t) for t in frame_times(P)]  # `solidsph run`'s output times
        self._next_record = 0
        self._hist_dt = self._t_end / max(self.history_points, 1)
        self._next_hist = 0.0
        self._last_hist_wall = -math.inf
        self._last_pub = -math.inf
        self._rate_window.clear()
        self._probes = dict(sim.scene.probes)
        from solver.presets import expected_attributes, probe_units

        self.probe_units = probe_units(self._probes)  # name -> unit (UDUNITS)
        self.expected = preset.expected
        self.expected_attributes = expected_attributes(preset, P)
        self._last_angle: dict[str, float] = {}
        fields = list(BASE_FIELDS)
        extra = (["plastic_strain"] if getattr(sim, "plastic", False) else []) + \
            (["crack"] if getattr(sim, "crack", None) is not None else [])
        fields += extra
        X = np.asarray(sim.X, np.float32)
        self.scene_info = SceneInfo(self._generation, preset.name, sim.n, sim.dim,
                                    float(sim.ref.dx), X, X.min(axis=0), X.max(axis=0),
                                    tuple(fields), tuple(self._probes))
        self.history = History(self._probes, self._generation)
        self._static = {"X": sim.X, "volume": sim.volume, "mass": sim.mass, "body": sim.body}
        self._timeline = []
        self._replay, self._replay_playing = None, False
        # timeline frames: float32 positions and every colour field, within the budget
        per_frame = sim.n * 4 * (3 + len(fields) + 1)
        self._tl_cap = max(2, min(self.timeline_points, self.timeline_bytes // per_frame))
        self._tl_dt = self._t_end / max(self._tl_cap - 1, 1)
        self._next_tl = 0.0
        from solver.session import EnergyCertificate

        # `solidsph run`'s energy certificate, checked on the same output frames (`_record`)
        self._cert = EnergyCertificate(sim)
        self._record()
        self._sample_history()
        self._sample_timeline()
        self._state, self._message = "idle", ""
        if resume and prev_state in ("running", "compiling"):
            self._do_run()
        self._publish()
        return {"generation": self._generation, "particles": sim.n, "state": self._state}

    def _do_run(self):
        if self._state == "failed":
            raise EditRefused(f"the run has failed ({self._message}); Reset to start again")
        if self._state == "finished":
            self._message = "t_end reached: replay it, continue to a later t_end, or Reset"
            return "finished"
        if self._replay is not None:  # the run goes on from the live state, not the replay
            self._replay, self._replay_playing = None, False
        if self._state in ("idle", "paused"):
            self._state, self._message = "running", ""
            self._pace = (time.perf_counter(), self._sim.t)
            self._rate_window.clear()
            self._rate_window.append((time.perf_counter(), self._sim.step_count))
        return self._state

    def _do_pause(self):
        if self._state == "running":
            self._state = "paused"
            self._publish()
        return self._state

    def _do_step(self, n=1):
        if self._state == "failed":
            raise EditRefused(f"the run has failed ({self._message}); Reset to start again")
        if self._state == "running":
            self._state = "paused"
        self._replay, self._replay_playing = None, False  # a step is taken from the live state
        for _ in range(max(1, n)):
            if self._state == "finished":
                break
            self._state = "paused"
            try:
                self._advance()
            except Exception as e:  # noqa: BLE001
                self._fail(e)
                break
            if self._state not in ("finished", "failed"):
                self._state = "paused"
        self._sample_history(force=True)
        self._publish()
        return self._sim.step_count

    def _do_live(self, name, value):
        """Apply a live edit between two steps: replace records, never the scene.

        The preset builds its scene's records with the new value; each boundary-condition
        record that differs replaces the running one of the same kind and name
        (`Simulation.replace_boundary`: only load data, i.e. ``value``, ``velocity`` and
        ``time``, may change), and so does the fracture record (strength and energy,
        `Simulation.replace_fracture`). An edit that would change anything else (the number
        or kinds of conditions, their geometry) is refused: it needs a rebuild.
        """
        from solver.boundary import ReplaceRefused

        sim = self._sim
        if self.P.get(name) == value:  # nothing to apply (e.g. the same value sent twice)
            return {"step": int(sim.step_count), "time": float(sim.t), "changed": [],
                    "name": name, "old": value, "new": value}
        P = type(self.P)(self.P)
        P[name] = value
        new = self._preset.build(P)
        old_bcs = list(sim.scene.boundaries)
        new_bcs = list(new.boundaries)

        def refuse(why):
            raise EditRefused(
                f"parameter '{name}': value {_fmt_set_value(value)} cannot be applied while the "
                f"run goes on ({why}); allowed: the same value with Reset (a rebuild)")

        if [(type(b), getattr(b, "name", None)) for b in old_bcs] != \
                [(type(b), getattr(b, "name", None)) for b in new_bcs]:
            refuse("it changes the boundary conditions")
        of, nf = getattr(sim.scene, "fracture", None), getattr(new, "fracture", None)
        if (of is None) != (nf is None):
            refuse("it switches fracture on or off")
        if type(new.material) is not type(sim.material):
            refuse("it changes the constitutive model")
        # check every replacement before applying any (an edit lands whole or not at all)
        swaps = []
        try:
            for ob, nb in zip(old_bcs, new_bcs, strict=True):
                kind, i = sim.boundary_of(ob)
                if kind.changes(i, nb):  # refuses anything but load data
                    swaps.append((ob, nb))
        except ReplaceRefused as e:
            refuse(str(e))
        changed = []
        old_value = self.P.get(name)
        e_before = self._mechanical_energy()
        dt_before = float(sim.stable_dt())
        try:
            if sim.replace_material(new.material):
                changed.append("material")
            if of is not None:
                if sim.replace_fracture(nf):
                    changed.append(getattr(nf, "name", "fracture"))
            for ob, nb in swaps:
                sim.replace_boundary(ob, nb)
                changed.append(getattr(nb, "name", type(nb).__name__))
        except (ReplaceRefused, ValueError) as e:
            refuse(str(e))
        # a new E, ν or ρ0 gives the same state another energy K + W: that jump is the
        # edit's work, kept apart so that the energy balance and the certificate still hold
        jump = self._mechanical_energy() - e_before if "material" in changed else 0.0
        self._edit_work += jump
        # the certificate's allowance depends on the largest c_p Δt / h of the run: carry
        # the largest Δt so far over to the new c_p (the product stays what it was)
        cert = self._cert
        if sim.cp > 0 and cert.cp > 0:
            cert.dt_max *= cert.cp / float(sim.cp)
            cert.cp = float(sim.cp)
        entry = {"name": name, "old": old_value, "new": value, "value": value, "time": float(sim.t),
                 "step": int(sim.step_count), "changed": changed, "energy_jump": jump,
                 "dt_before": dt_before, "dt_next": float(sim.stable_dt()), "c_p": float(sim.cp), "c_s": float(sim.cs)}
        with self._lock:
            self.P = P
            self._overrides = self._non_default(self._preset, P)
            self._edits.append(entry)
        self._sample_history(force=True)
        self._publish()
        return dict(entry)

    def _mechanical_energy(self):
        from solver import observers as O

        return O.kinetic_energy(self._sim) + O.strain_energy(self._sim)

    def _do_publish(self):
        self._publish()
        return self.frames.seq

    def _do_snapshot(self, current=True):
        from solver.session import record_frame
        from solver.simulation import NumericalFailure

        sim = self._sim
        if sim is None:
            raise EditRefused("nothing to export: the scene has not been built")
        with self._lock:
            frames = list(self._recorded)
        if current and self._state != "failed" and sim is not None and frames \
                and sim.t > frames[-1]["time"] + self._tol:
            try:
                frames.append(record_frame(sim))
            except NumericalFailure:  # a non-finite current state: the recorded frames only
                pass
        s = self._status
        note = (f"state {self._state} at t = {sim.t:.6g} s (t_end {self._t_end:.6g} s), "
                f"step {sim.step_count}; {len(frames)} frames")
        info = {"preset": self._preset.name, "description": self._preset.description,
                "P0": dict(self._P0), "static": self._static, "dim": sim.dim,
                "probe_units": dict(self.probe_units),
                "probe_attributes": dict(self.expected_attributes),
                "state": self._state, "message": self._message or s.get("message", ""),
                "edits": list(self._edits), "run_note": note,
                "energy": self._cert.attributes(), "energy_status": self._cert.status()}
        return {"frames": frames, "info": info}

    # ---------------------------------------------------------------- stepping
    def _advance(self, chunked=False):
        """One step (the Step button's), or with ``chunked`` (a running scene) as many
        compiled steps as `_steps` takes in one call."""
        sim = self._sim
        t_end, tol = self._t_end, self._tol
        target = t_end
        if self._next_record < len(self._record_times):
            target = min(target, self._record_times[self._next_record])
        first = not _KERNELS_READY.is_set()
        if first:
            prev = self._state
            self._state, self._message = "compiling", "compiling kernels (first run)"
            self._update_status()
        from solver.simulation import NumericalFailure

        try:
            # the solver's own landing on output times, as `solidsph run` does (several
            # compiled steps in one call where the scene steps compiled, `_steps`)
            if first or not chunked or not self._steps(sim, target, tol):
                sim.step_towards(target, tol)
        except NumericalFailure as e:
            self._fail(e)
            return
        if first:
            _KERNELS_READY.set()
            self._state, self._message = prev, ""
        try:
            while (self._next_record < len(self._record_times)
                   and self._record_times[self._next_record] <= sim.t + tol):
                self._record()
        except NumericalFailure as e:  # a non-finite frame or a gross energy rise
            self._fail(e)
            return
        now = time.perf_counter()
        if sim.t >= self._next_hist - tol or now - self._last_hist_wall >= self.history_wall:
            self._sample_history()
        # on the wall-clock cadence at most 1/20 of the time goes to timeline frames (every
        # colour field of 100k particles is not free)
        if sim.t >= self._next_tl - tol or sim.t >= t_end - tol or \
                now - self._last_tl_wall >= max(self.timeline_wall, 20.0 * self._tl_cost):
            self._sample_timeline()
        if sim.t >= t_end - tol:
            self._state, self._message = "finished", f"t_end = {t_end:g} s reached"
            self._sample_history(force=True)
            self._publish()
            if self._loop and len(self._timeline) > 1:
                self._do_play_replay(True)
        elif now - self._last_pub >= 1.0 / self.frame_rate:
            self._publish()

    def _steps(self, sim, target, tol):
        """Several steps towards ``target`` in one compiled call (`Simulation.steps_towards`),
        each landed as `solver.integrator.step_towards` lands it, stopping after the step
        that reaches the next history or timeline sample time or, with a playback speed, the
        simulated time the pace allows one frame interval ahead; at most `CHUNK_WALL` of wall
        time by the last call's rate. The states, samples and records are the ones single
        steps give. False (nothing done) where the scene does not step compiled."""
        due = min(self._next_hist, self._next_tl)
        if target < self._t_end:
            due = min(due, target)
        if self._speed is not None:
            w0, t0 = self._pace
            due = min(due, t0 + self._speed * (time.perf_counter() - w0 + 1.0 / self.frame_rate))
        from solver.integrator import CHUNK_STEPS

        n = max(1, min(CHUNK_STEPS, int(CHUNK_WALL / max(self._step_wall, 1e-7))))
        w = time.perf_counter()
        done = sim.steps_towards(target, tol, due, self._t_end - tol, n)
        if done is None:
            return False
        if done:
            self._step_wall = (time.perf_counter() - w) / done
        return True

    def _fail(self, e):
        from solver.simulation import NumericalFailure

        if not isinstance(e, NumericalFailure):
            traceback.print_exc()
        self._state = "failed"
        self._message = (f"numerical failure: {e}" if isinstance(e, NumericalFailure)
                         else f"internal error: {type(e).__name__}: {e}")
        self._update_status()

    def _record(self):
        from solver.session import record_frame

        sim = self._sim
        fr = record_frame(sim)  # the same frame as the CLI's result set
        # the certificate sees the frame without the live edits' work: a new E, nu or rho0
        # gives the same state another B (`_do_edit` books the jump as ``W_edit``)
        self._cert.check({**fr, "ballistic_energy": fr["ballistic_energy"] - self._edit_work},
                         sim)  # a gross rise: NumericalFailure, the run fails as in the CLI
        with self._lock:
            self._recorded.append(fr)
        self._next_record += 1

    def _sample_timeline(self):
        """A timeline frame now (every colour field); past the cap every second one goes
        and the spacing doubles (the timeline keeps covering the whole run)."""
        sim = self._sim
        tl = self._timeline
        if tl and tl[-1].step == sim.step_count:
            return
        w0 = time.perf_counter()
        tl.append(self._live_frame(self.scene_info.fields))
        self._last_tl_wall = time.perf_counter()
        self._tl_cost = self._last_tl_wall - w0
        while self._next_tl <= sim.t + self._tol:
            self._next_tl += self._tl_dt
        if len(tl) > self._tl_cap:
            self._timeline = tl[:-1:2] + [tl[-1]] if (len(tl) - 1) % 2 else tl[::2]
            self._tl_dt *= 2.0

    def _sample_history(self, force=False):
        from solver import observers as O

        sim = self._sim
        hist = self.history
        if not force or len(hist) == 0 or hist.column("step")[-1] != sim.step_count:
            K = O.kinetic_energy(sim)
            W = O.strain_energy(sim)
            Wext = O.external_work(sim)
            if len(hist) == 0:
                self._E0 = K + W  # the energy the run starts with
            Wp = float(getattr(sim, "plastic_work", 0.0))
            Df = float(getattr(sim, "fracture_dissipation", 0.0))
            row = {"time": sim.t, "step": sim.step_count, "dt": sim.dt, "kinetic_energy": K,
                   "strain_energy": W, "ballistic_energy": K + W, "external_work": Wext,
                   "plastic_work": Wp, "fracture_dissipation": Df,
                   "edit_work": self._edit_work,
                   "numerical_dissipation": self._E0 + Wext + self._edit_work - K - W - Wp - Df,
                   "c_p": float(sim.cp)}
            if getattr(sim, "fracture", None) is not None:
                from solver.fracture.analytic import rayleigh_speed

                # sub-spacing tip distance and a speed fitted through the last
                # `O.TIP_WINDOW` insertions (the particle tip steps by whole spacings)
                d, v = O.crack_tip_motion(sim)
                row.update(crack_length=O.crack_length(sim), crack_tip_distance=d,
                           tip_speed=v, c_R=rayleigh_speed(sim.cp, sim.cs))
            for name, fn in self._probes.items():
                try:
                    row[f"probe_{name}"] = self._unwrapped(name, float(fn(sim)))
                except Exception:  # noqa: BLE001 - a probe must not stop the run
                    row[f"probe_{name}"] = math.nan
            hist.append(row)
        self._last_hist_wall = time.perf_counter()
        while self._next_hist <= sim.t + self._tol:
            self._next_hist += self._hist_dt

    #: the period of an angle probe, by unit
    TURN = {"rad": 2 * math.pi, "degree": 360.0}

    def _unwrapped(self, name, v):
        """An angle probe without jumps of a whole turn (the ±π of ``atan2``) between two
        samples: the turns are counted, the plot shows the angle turned through."""
        turn = self.TURN.get(self.probe_units.get(name))
        if turn is None or not math.isfinite(v):
            return v
        prev = self._last_angle.get(name)
        if prev is not None:
            v += turn * round((prev - v) / turn)
        self._last_angle[name] = v
        return v

    def _live_frame(self, want=None) -> LiveFrame:
        from solver import observers as O

        sim = self._sim
        want = self._live_fields if want is None else want
        fields: dict[str, np.ndarray] = {}
        if "von_mises" in want or "pressure" in want:
            from app.fields import stress_fields

            vm, p = stress_fields(sim)  # = observers.von_mises / pressure, fused
            if "von_mises" in want:
                fields["von_mises"] = vm.astype(np.float32)
            if "pressure" in want:
                fields["pressure"] = p.astype(np.float32)
        if "speed" in want:
            fields["speed"] = np.linalg.norm(sim.v, axis=1).astype(np.float32)
        if "displacement" in want:
            fields["displacement"] = np.linalg.norm(sim.x - sim.X, axis=1).astype(np.float32)
        if "J" in want:
            fields["J"] = np.asarray(O.jacobian(sim), np.float32)
        if "plastic_strain" in want and getattr(sim, "plastic", False):
            fields["plastic_strain"] = np.asarray(O.plastic_strain(sim), np.float32)
        crack = getattr(sim, "crack", None)
        crack = None if crack is None else np.asarray(crack, bool).copy()
        if crack is not None and "crack" in want:
            fields["crack"] = crack.astype(np.float32)
        walls = tuple(p for _, p, _ in scene_walls(sim))
        return LiveFrame(0, self._generation, float(sim.t), int(sim.step_count),
                         np.asarray(sim.x, np.float32), fields, crack, walls=walls)

    def _publish(self):
        if self._sim is None:
            return
        now = time.perf_counter()
        self._last_pub = now
        if self._replay is not None:  # a replay shows its frame until it is left
            self._show(self._replay)
            return
        if self._state != "failed":
            self.frames.put(self._live_frame())
        self._update_status(now)

    def _publish_status_only(self):
        self._update_status()

    def _ballistic(self):
        """The badge: the run's energy certificate (`solver.session.EnergyCertificate`,
        the one `solidsph run` checks), on the same output frames: ``B + W_p + D_frac −
        W_ext − W_edit`` may not rise above its initial value by more than
        ``(c_p Δt_max / h)⁴ / 4 + 1e-9`` of ``S = |B(0)| + max |W_ext|`` (``W_edit`` the
        jumps of ``B`` at live material edits). ``ok`` is False exactly when the run would
        end ``complete: energy check failed at t = ...``; ``margin`` the certificate's
        smallest ``(allowed − rise) / S`` so far."""
        cert = getattr(self, "_cert", None)
        if cert is None or cert.E0 is None:
            return {"ok": True, "margin": None, "text": "energy certificate: no frame yet"}
        a = cert.attributes()
        if cert.failed_at is None:
            text = (f"energy certificate holds (B + W_p + D_frac − W_ext − W_edit): margin "
                    f"{a['energy_margin']:.3g} of its scale, allowed rise "
                    f"{a['energy_tolerance']:.3g}; checked on the output frames")
        else:
            text = cert.status().replace("complete: ", "", 1)
        return {"ok": cert.failed_at is None, "margin": a["energy_margin"],
                "tolerance": a["energy_tolerance"], "failed_at": cert.failed_at, "text": text}

    def _update_status(self, now=None):
        sim = self._sim
        now = time.perf_counter() if now is None else now
        sps = 0.0
        if sim is not None and self._state in ("running", "compiling"):
            self._rate_window.append((now, sim.step_count))
            while len(self._rate_window) > 2 and now - self._rate_window[0][0] > 2.0:
                self._rate_window.popleft()
            (w0, s0), (w1, s1) = self._rate_window[0], self._rate_window[-1]
            if w1 > w0:
                sps = (s1 - s0) / (w1 - w0)
        with self._lock:
            pending = dict(self._pending)
            nrec = len(self._recorded)
            edits = list(self._edits)
        st = {
            "state": self._state,
            "message": self._message,
            "compiling": self._state == "compiling" or (self._state == "building"
                                                         and not _KERNELS_READY.is_set()),
            "preset": self._preset.name,
            "description": self._preset.description,
            "generation": self._generation,
            "t": float(sim.t) if sim is not None else 0.0,
            "t_end": float(self._t_end),
            "step": int(sim.step_count) if sim is not None else 0,
            "dt": float(sim.dt) if sim is not None else 0.0,
            "steps_per_s": sps,
            "c_p": float(sim.cp) if sim is not None else 0.0,
            "c_s": float(sim.cs) if sim is not None else 0.0,
            # wall-clock seconds to t_end at the present rate and step (None: not running)
            "remaining_s": ((self._t_end - sim.t) / (sim.dt * sps)
                            if sim is not None and sps > 0 and sim.dt > 0 else None),
            "particles": int(sim.n) if sim is not None else 0,
            "dim": int(sim.dim) if sim is not None else 0,
            "frames_recorded": nrec,
            "frames_planned": int(self.P["frames"]),
            "pending": pending,
            "edits": edits,
            "timeline_frames": len(self._timeline),
            "timeline_time": (self._timeline[-1].time if self._timeline else 0.0),
            "replay": (None if self._replay is None or self._replay >= len(self._timeline) else
                       {"index": self._replay, "time": self._timeline[self._replay].time,
                        "step": self._timeline[self._replay].step,
                        "playing": self._replay_playing}),
            "loop": self._loop,
            "speed": self._speed,
            "last_error": self._last_error,
            "ballistic": self._ballistic() if sim is not None else
            {"ok": True, "growth": 0.0, "text": ""},
        }
        self._status = st

