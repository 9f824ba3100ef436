"""Incremental netCDF-4 result-set writer (the result-set contract of interfaces.md).

The file is written in place as the run goes: static arrays when the writer opens, one
frame per :meth:`ResultWriter.append`, with ``sync()`` after each frame (or, with
``flush_frames`` > 1, after each slab of frames buffered in memory: ``solidsph run`` writes
slabs of up to `RUN_FLUSH_FRAMES` frames or `RUN_FLUSH_SECONDS` s, and every exit path the
writer sees — close, fail, the context manager — writes the buffer first), so that a run
that dies leaves a readable file holding the frames so far (a ``kill -9`` loses at most
the frames not flushed yet). The global attribute
``status`` is ``"running"`` while the writer is open, then ``"complete"``, ``"partial"``
(a workbench export of an unfinished run) or ``"failed: <diagnosis>"``.

Fault-safe writing
------------------
An HDF5 write that fails half-way (``EFBIG`` under ``ulimit -f``, ``ENOSPC``) leaves the
library's metadata inconsistent: the close fails too and the file no longer opens (measured:
``RuntimeError: NetCDF: HDF error`` and an unreadable file with every frame lost). So the
room a frame needs is checked *before* anything of it is written (:func:`room_for`: the
file-size limit ``RLIMIT_FSIZE`` and the free space of the file system): a frame that would
not fit raises :class:`solver.errors.OutputError` with nothing written, and the room kept
back (:data:`CLOSE_RESERVE`) lets :meth:`ResultWriter.fail` still write the status. A
failure the check cannot foresee (an I/O error, a quota) is an `OutputError` as well; the
file is then only as good as HDF5 leaves it.

Reading while the run writes
----------------------------
The writer opens the file without an HDF5 file lock (``HDF5_USE_FILE_LOCKING=FALSE``, set
before netCDF4 is first imported in the process), so a reader in another process can open
the file at any time with ``xarray.open_dataset`` and sees the frames synced so far
(reopen to see new ones; a read racing a frame being written may fail: retry).

Layout
------
Dimensions ``time`` (unlimited), ``particle``, ``component`` (2 or 3), ``i``, ``j`` and
``axis`` (3 each). Per-particle time-dependent fields are chunked one frame per chunk (the
tensors ``sigma``, ``F`` one frame and one component ``(i, j)`` per chunk when compressed)
and compressed (zlib + shuffle); every floating-point variable is float64, ``crack`` is int8,
``step`` int64 and ``body`` int32. Variables are created from the keys of the frames, so a
field the scene does not compute is absent from the file.

Examples
--------
>>> with ResultWriter("out.nc", preset="cube", parameters=P, static=static,
...                   dim=3) as w:                                  # doctest: +SKIP
...     w.append({"time": 0.0, "step": 0, "x": x, "v": v})
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

# Before the HDF5 library starts (it reads this once): the writer takes no file lock, so a
# reader can open a result set while its run writes it (see the module notes).
os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")
import netCDF4  # noqa: E402

from solver.errors import OutputError  # noqa: E402

__all__ = [
    "FIELDS",
    "STATIC",
    "ResultWriter",
    "check_schema",
    "open_result",
    "read_parameters",
]

# Shape classes of time-dependent fields -> netCDF dimensions.
_DIMS = {
    "scalar": ("time",),
    "particle": ("time", "particle"),
    "vector": ("time", "particle", "component"),
    "tensor": ("time", "particle", "i", "j"),
    "component": ("time", "component"),
    "axis": ("time", "axis"),
}

#: Time-dependent fields: name -> (shape class, dtype, units in 3-D, units in 2-D,
#: long_name, per unit thickness in 2-D).
FIELDS: dict[str, tuple[str, str, str, str, str, bool]] = {
    "time": ("scalar", "f8", "s", "s", "simulated time", False),
    "step": ("scalar", "i8", "1", "1", "time step count", False),
    "dt": ("scalar", "f8", "s", "s", "time step in use", False),
    "x": ("vector", "f8", "m", "m", "current position", False),
    "v": ("vector", "f8", "m s-1", "m s-1", "velocity", False),
    "sigma": ("tensor", "f8", "Pa", "Pa", "Cauchy stress", False),
    "F": ("tensor", "f8", "1", "1", "deformation gradient", False),
    "J": ("particle", "f8", "1", "1", "Jacobian carried by the scheme", False),
    "pressure": ("particle", "f8", "Pa", "Pa", "pressure, -trace(sigma)/3", False),
    "von_mises": ("particle", "f8", "Pa", "Pa", "von Mises equivalent stress", False),
    "crack": ("particle", "i1", "1", "1", "crack flag", False),
    "plastic_strain": ("particle", "f8", "1", "1", "equivalent plastic strain", False),
    "temperature": ("particle", "f8", "K", "K", "temperature", False),
    "kinetic_energy": ("scalar", "f8", "J", "J m-1", "kinetic energy", True),
    "strain_energy": ("scalar", "f8", "J", "J m-1", "strain energy", True),
    "ballistic_energy": ("scalar", "f8", "J", "J m-1",
                         "ballistic energy, kinetic plus strain energy", True),
    "external_work": ("scalar", "f8", "J", "J m-1", "work of external forces", True),
    "plastic_work": ("scalar", "f8", "J", "J m-1", "plastic work (only with plasticity)", True),
    "fracture_dissipation": ("scalar", "f8", "J", "J m-1",
                             "energy dissipated at crack insertions (only with fracture)", True),
    "crack_length": ("scalar", "f8", "m2", "m", "crack length (area in 3-D): cracked particles "
                     "times dx^(dim-1) (only with fracture)", False),
    "crack_tip": ("component", "f8", "m", "m", "reference position of the crack tip, the "
                  "cracked particle farthest from the crack origin (only with fracture)", False),
    "crack_tip_distance": ("scalar", "f8", "m", "m", "distance of the crack tip from the crack "
                           "origin (only with fracture)", False),
    "crack_branches": ("scalar", "i8", "1", "1", "number of crack arms of the main crack "
                       "(2 or more: branched; only with fracture)", False),
    "linear_momentum": ("component", "f8", "kg m s-1", "kg m s-1", "linear momentum", True),
    "angular_momentum": ("axis", "f8", "kg m2 s-1", "kg m2 s-1",
                         "angular momentum about the origin", True),
}

#: Static (reference) arrays: name -> (dims, dtype, units 3-D, units 2-D, long_name,
#: per unit thickness in 2-D).
STATIC: dict[str, tuple[tuple[str, ...], str, str, str, str, bool]] = {
    "X": (("particle", "component"), "f8", "m", "m", "reference position", False),
    "volume": (("particle",), "f8", "m3", "m2", "reference volume", True),
    "mass": (("particle",), "f8", "kg", "kg m-1", "mass", True),
    "body": (("particle",), "i4", "1", "1", "body index", False),
}

_THICKNESS_NOTE = "per unit thickness (2-D plane strain)"
_REQUIRED_ATTRS = ("Conventions", "title", "preset", "parameters", "solver_version",
                   "created", "status")


#: Scalar series a preset defines (``PROBES``) are stored as ``probe_<name>`` (time).
PROBE_PREFIX = "probe_"


def field_spec(name: str) -> tuple[str, str, str, str, str, bool]:
    """Schema entry of a frame field; ``probe_*`` names are preset scalar series."""
    if name in FIELDS:
        return FIELDS[name]
    if name.startswith(PROBE_PREFIX):
        return ("scalar", "f8", "1", "1", f"preset probe {name[len(PROBE_PREFIX):]}", False)
    raise KeyError(name)


#: Bytes kept free beyond every frame (what closing with a longer ``status`` and HDF5's
#: last metadata flush need when the next frame is refused).
CLOSE_RESERVE = 256 * 1024
#: Bytes allowed for HDF5 metadata per frame (chunk index entries) and per new variable
#: (its object header). Measured: a first frame of 26 variables grows the file by its raw
#: bytes plus about 6 kB per variable (the 4 kB first chunk of a scalar series included).
FRAME_METADATA, VARIABLE_METADATA = 16 * 1024, 4 * 1024
#: Frames per chunk of the small per-frame records (scalars, momenta).
SMALL_CHUNK = 512
#: ``solidsph run``'s buffer (`ResultWriter` ``flush_frames``, ``flush_seconds``): a slab
#: of 16 plate frames costs 1.95 ms a frame against 3.45 ms one by one (measured
#: 2026-12-24, docs/benchmarks.md), and a reader of the live file (or a ``kill -9``) is at
#: most half a second behind
RUN_FLUSH_FRAMES, RUN_FLUSH_SECONDS = 16, 0.5


def room_for(path: str, nbytes: int, size: int | None = None) -> str | None:
    """Why ``nbytes`` more bytes (plus :data:`CLOSE_RESERVE`) cannot go into ``path``, or None.

    Checks the soft file-size limit (``RLIMIT_FSIZE``, ``ulimit -f``) against the file's
    current size and the free space of its file system (``statvfs``, blocks available to
    this user). Neither check writes anything.

    Parameters
    ----------
    path : str
        The file (it may not exist yet: its size is then 0).
    nbytes : int
        Bytes the next write may add (B).
    size : int, optional
        The file's size now (B); default: its size on disk (0 if it does not exist).

    Returns
    -------
    str or None
        The cause (e.g. ``"file size limit exceeded (ulimit -f: 2048000 B, ...)"``).
    """
    import resource

    if size is None:
        size = os.stat(path).st_size if os.path.exists(path) else 0
    need = int(nbytes) + CLOSE_RESERVE
    soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if soft != resource.RLIM_INFINITY and size + need > soft:
        return (f"file size limit exceeded (ulimit -f: {soft} B; the file has {size} B and the "
                f"next write needs up to {need} B)")
    where = os.path.dirname(os.path.abspath(path))
    while not os.path.isdir(where) and os.path.dirname(where) != where:
        where = os.path.dirname(where)  # the directory that will hold it is not made yet
    st = os.statvfs(where)
    free = st.f_bavail * st.f_frsize
    if need > free:
        return (f"no space left on device ({free} B free; the next write needs up to {need} B)")
    return None


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"parameter value of type {type(o).__name__} is not JSON-serialisable")


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


class ResultWriter:
    """Write a result set frame by frame.

    Parameters
    ----------
    path : str or path-like
        Output file. Its parent directory is created if needed.
    preset : str
        Preset name (global attribute ``preset``).
    parameters : mapping
        Every parameter value actually used (stored as JSON in ``parameters``).
    static : mapping
        ``X`` (N, >=dim) reference positions (only the first `dim` columns are written),
        ``volume`` (N,), ``mass`` (N,) and optionally ``body`` (N,) int (default 0).
    dim : {2, 3}
        Spatial dimension (size of ``component``).
    fields : set of str, optional
        Time-dependent fields to write (see :data:`FIELDS`); keys of a frame outside this
        set are ignored. Default: every key the frames carry.
    overwrite : bool
        Replace an existing file. Without it an existing `path` raises before anything
        is created or changed.
    title : str, optional
        Global attribute ``title`` (default ``"solidsph result: <preset>"``).
    complevel : int
        zlib level, 0 (no compression) to 9.
    solver_version : str
        Global attribute ``solver_version``.
    flush_frames : int
        Frames kept in memory before they are written and synced (default 1: every frame
        on its own, as it comes). With more, :meth:`append` buffers the frames and
        :meth:`flush` writes them as one slab per variable with one ``sync()``: the same
        values, chunks and compression; measured on the plate (1300 particles, 17
        variables, 2026-12-24, load 6) 3.45 ms a frame one by one against 1.95 ms in slabs of
        16 (1.85 ms in 32), the ``sync()`` (1.1 ms) and netCDF4's per-write overhead (about 45 µs a
        variable) being paid once per slab. :meth:`close`, :meth:`fail` and the context
        manager write what is buffered first, so that an exception, a numerical failure
        or a signal handled by the caller keeps every frame accepted; a ``kill -9`` loses
        the frames not yet flushed (at most ``flush_frames`` frames or ``flush_seconds``).
    flush_seconds : float
        Also flush once this many seconds (wall clock) have passed since the last flush
        (a reader of the live file sees frames at least this often).

    Raises
    ------
    FileExistsError
        If `path` exists and `overwrite` is false.
    ValueError
        For inconsistent static arrays, an unknown field name or a bad `dim`.

    Notes
    -----
    Use as a context manager: leaving the block normally closes with status
    ``complete``, an exception closes with ``failed: <message>`` (and propagates).
    A writer that is never closed leaves status ``running``.
    """

    def __init__(self, path: str | os.PathLike, *, preset: str, parameters: Mapping[str, Any],
                 static: Mapping[str, Any], dim: int, fields: Iterable[str] | None = None,
                 overwrite: bool = False, title: str | None = None, complevel: int = 1,
                 solver_version: str = "0.1.0", probe_units: Mapping[str, str] | None = None,
                 probe_attributes: Mapping[str, Mapping[str, Any]] | None = None,
                 flush_frames: int = 1, flush_seconds: float = math.inf):
        self.path = os.fspath(path)
        if int(flush_frames) < 1 or not float(flush_seconds) > 0.0:
            raise ValueError(f"flush_frames must be >= 1 and flush_seconds > 0, got "
                             f"{flush_frames!r}, {flush_seconds!r}")
        self.flush_frames, self.flush_seconds = int(flush_frames), float(flush_seconds)
        self._pending: list[dict[str, np.ndarray]] = []  # frames accepted, not yet written
        self._pending_bytes = 0  # their `_frame_bytes`, kept free for them by `room_for`
        self._pending_names: set[str] = set()  # variables they will create
        self._written = 0  # frames in the file
        self._last_flush = time.monotonic()
        self.probe_units = dict(probe_units or {})  # probe name -> unit ("1" if absent)
        # probe name -> further attributes of its variable (the expected range, its source)
        self.probe_attributes = {k: dict(v) for k, v in (probe_attributes or {}).items()}
        if os.path.exists(self.path) and not overwrite:
            raise FileExistsError(
                f"output file '{self.path}' already exists; use --overwrite to replace it")
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        if not 0 <= int(complevel) <= 9:
            raise ValueError(f"complevel must be 0..9, got {complevel!r}")
        self.dim = int(dim)
        self.complevel = int(complevel)
        if fields is not None:
            fields = set(fields)
            unknown = sorted(fields - FIELDS.keys())
            if unknown:
                raise ValueError(f"unknown result fields {unknown}; known: {sorted(FIELDS)}")
            fields.add("time")
        self.fields = fields
        arrays = self._check_static(static)
        self.n = arrays["volume"].shape[0]
        params_json = json.dumps(dict(parameters), sort_keys=True, allow_nan=False,
                                 default=_json_default)

        static_bytes = sum(a.nbytes for a in arrays.values()) + len(params_json)
        cause = room_for(self.path, static_bytes + FRAME_METADATA, size=0)  # a new file
        if cause is not None:  # nothing created
            raise OutputError(self.path, cause)
        parent = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(parent, exist_ok=True)
        self._ds = netCDF4.Dataset(self.path, "w", format="NETCDF4", clobber=True)
        self._closed = False
        self._broken = False  # a write failed inside HDF5: the close may fail too
        self._frames = 0
        try:
            ds = self._ds
            ds.setncatts({
                "Conventions": "CF-1.10",
                "title": title if title is not None else f"solidsph result: {preset}",
                "preset": str(preset),
                "parameters": params_json,
                "solver_version": str(solver_version),
                "created": _utc_now(),
                "status": "running",
                "source": f"solidsph {solver_version}",
                "spatial_dimension": np.int32(self.dim),
            })
            ds.createDimension("time", None)
            ds.createDimension("particle", self.n)
            ds.createDimension("component", self.dim)
            ds.createDimension("i", 3)
            ds.createDimension("j", 3)
            ds.createDimension("axis", 3)
            self._vars: dict[str, netCDF4.Variable] = {}
            self._create_field("time")
            t = self._vars["time"]
            t.standard_name = "time"
            t.axis = "T"
            for name, (dims, dtype, u3, u2, long_name, per_thick) in STATIC.items():
                var = ds.createVariable(name, dtype, dims, **self._compression())
                self._set_meta(var, u3, u2, long_name, per_thick)
                var[...] = arrays[name]
            ds.sync()
        except BaseException as e:
            self._closed = True
            with contextlib.suppress(RuntimeError, OSError):
                self._ds.close()
            if isinstance(e, (RuntimeError, OSError)):  # an I/O error the room check missed
                raise OutputError(self.path, f"{type(e).__name__}: {e}") from e
            raise

    # ------------------------------------------------------------------ helpers
    def _compression(self) -> dict[str, Any]:
        if self.complevel == 0:
            return {}
        return {"compression": "zlib", "complevel": self.complevel, "shuffle": True}

    def _set_meta(self, var: netCDF4.Variable, u3: str, u2: str, long_name: str,
                  per_thick: bool) -> None:
        var.units = u3 if self.dim == 3 else u2
        var.long_name = long_name
        if per_thick and self.dim == 2:
            var.comment = _THICKNESS_NOTE

    def _check_static(self, static: Mapping[str, Any]) -> dict[str, np.ndarray]:
        unknown = sorted(set(static) - STATIC.keys())
        if unknown:
            raise ValueError(f"unknown static arrays {unknown}; known: {sorted(STATIC)}")
        for key in ("X", "volume", "mass"):
            if key not in static:
                raise ValueError(f"static array '{key}' is required")
        X = np.asarray(static["X"], dtype=np.float64)
        if X.ndim != 2 or X.shape[1] < self.dim or X.shape[0] == 0:
            raise ValueError(f"static 'X' must have shape (N>0, >={self.dim}), got {X.shape}")
        n = X.shape[0]
        out = {"X": X[:, : self.dim]}
        for key in ("volume", "mass"):
            a = np.asarray(static[key], dtype=np.float64)
            if a.shape != (n,):
                raise ValueError(f"static '{key}' must have shape ({n},), got {a.shape}")
            out[key] = a
        body = static.get("body")
        if body is None:
            out["body"] = np.zeros(n, dtype=np.int32)
        else:
            b = np.asarray(body)
            if b.shape != (n,) or not (np.issubdtype(b.dtype, np.integer)
                                        or b.dtype == np.bool_):
                raise ValueError(f"static 'body' must be integers of shape ({n},), "
                                 f"got {b.dtype} {b.shape}")
            out["body"] = b.astype(np.int32)
        return out

    def _create_field(self, name: str) -> netCDF4.Variable:
        cls, dtype, u3, u2, long_name, per_thick = field_spec(name)
        if name.startswith(PROBE_PREFIX):
            u3 = u2 = self.probe_units.get(name[len(PROBE_PREFIX):], u3)
        dims = _DIMS[cls]
        if cls == "scalar" or cls in ("component", "axis"):
            # Tiny per-frame records: uncompressed, many frames per chunk.
            chunks = (SMALL_CHUNK,) + tuple(self._ds.dimensions[d].size for d in dims[1:])
            kw: dict[str, Any] = {}
        else:
            chunks = (1,) + tuple(self._ds.dimensions[d].size for d in dims[1:])
            if cls == "tensor" and self.complevel:
                # One component per chunk: each compresses as a homogeneous series (shuffle
                # groups like bytes), and the constant components of a 2-D run (F_zz = 1,
                # the zero out-of-plane shears) cost next to nothing. Measured on plate
                # frames (1300 particles, zlib 1, sync per frame): sigma and F together
                # 1.74 -> 1.01 ms a frame, 16.0 -> 12.8 MB for 200 frames. Uncompressed,
                # nine chunks cost more than one: the frame stays one chunk.
                chunks = chunks[:2] + (1, 1)
            kw = self._compression()
        # Floats get a NaN fill (a frame lacking a field reads as NaN); integer variables
        # get none, so that xarray keeps them integer.
        fill = np.nan if dtype == "f8" else False
        var = self._ds.createVariable(name, dtype, dims, chunksizes=chunks,
                                      fill_value=fill, **kw)
        # The writer only writes plain arrays, with no scale_factor/add_offset: netCDF4's
        # masking and scaling would change nothing, and costs 9-10 µs a write (3 attribute
        # look-ups in HDF5; 17 writes a plate frame). A reader's view is unaffected.
        var.set_auto_maskandscale(False)
        self._set_meta(var, u3, u2, long_name, per_thick)
        if name.startswith(PROBE_PREFIX):
            for key, value in self.probe_attributes.get(name[len(PROBE_PREFIX):], {}).items():
                var.setncattr(key, value)
        if name == "crack":
            var.flag_values = np.array([0, 1], dtype=np.int8)
            var.flag_meanings = "intact cracked"
        self._vars[name] = var
        return var

    def _shape_value(self, name: str, value: Any) -> np.ndarray:
        cls, dtype = field_spec(name)[0], field_spec(name)[1]
        a = np.asarray(value)
        n, d = self.n, self.dim
        if cls == "scalar":
            if a.size != 1:
                raise ValueError(f"frame field '{name}' must be a scalar, got shape {a.shape}")
            a = a.reshape(())
        elif cls == "particle":
            if a.shape != (n,):
                raise ValueError(f"frame field '{name}' must have shape ({n},), got {a.shape}")
        elif cls == "vector":
            if a.ndim != 2 or a.shape[0] != n or a.shape[1] < d:
                raise ValueError(
                    f"frame field '{name}' must have shape ({n}, >={d}), got {a.shape}")
            a = a[:, :d]
        elif cls == "tensor":
            if a.shape == (n, 9):
                a = a.reshape(n, 3, 3)
            if a.shape != (n, 3, 3):
                raise ValueError(
                    f"frame field '{name}' must have shape ({n}, 3, 3), got {a.shape}")
        elif cls == "component":
            a = a.reshape(-1)
            if a.shape[0] < d:
                raise ValueError(
                    f"frame field '{name}' must have >= {d} components, got {a.shape}")
            a = a[:d]
        else:  # axis
            a = a.reshape(-1)
            if a.shape != (3,):
                raise ValueError(f"frame field '{name}' must have shape (3,), got {a.shape}")
        if dtype == "i1":
            return a.astype(np.int8)
        if dtype == "i8":
            return a.astype(np.int64)
        return a.astype(np.float64, copy=False)

    def _frame_bytes(self, values: Mapping[str, np.ndarray]) -> int:
        """Upper bound of the bytes the next frame adds to the file (B): every per-particle
        field uncompressed (zlib can only shrink it, but for a few bytes), a whole new chunk
        of :data:`SMALL_CHUNK` records for a small series starting one, the headers of new
        variables and :data:`FRAME_METADATA`."""
        total = FRAME_METADATA
        for name, a in values.items():
            new = name not in self._vars and name not in self._pending_names
            small = field_spec(name)[0] in ("scalar", "component", "axis")
            if small:
                total += a.nbytes * SMALL_CHUNK if self._frames % SMALL_CHUNK == 0 \
                    or new else 0
            else:
                total += a.nbytes + a.nbytes // 100 + 64
            total += VARIABLE_METADATA if new else 0
        return total

    # ------------------------------------------------------------------ public API
    @property
    def frames(self) -> int:
        """Number of frames accepted so far (written, or buffered until the next
        :meth:`flush`: `pending` of them)."""
        return self._frames

    @property
    def pending(self) -> int:
        """Number of frames accepted but not yet written (see ``flush_frames``)."""
        return len(self._pending)

    @property
    def broken(self) -> bool:
        """Whether a write failed inside HDF5 (the file may then not open; see the notes)."""
        return self._broken

    @property
    def closed(self) -> bool:
        """Whether the writer has been closed (or failed)."""
        return self._closed

    def append(self, frame: Mapping[str, Any]) -> int:
        """Write one frame and flush it to disk.

        Parameters
        ----------
        frame : mapping
            ``time`` (required) and any of the fields in :data:`FIELDS`: scalars
            (``step``, ``dt``, energies), (N, 3) vectors ``x``, ``v`` (the first `dim`
            columns are written), (N, 3, 3) tensors ``sigma``, ``F``, (N,) arrays ``J``,
            ``pressure``, ``von_mises``, ``crack``, ``plastic_strain``, ``temperature``,
            (3,) ``linear_momentum`` (first `dim` components) and ``angular_momentum``.
            The variable for a field is created the first time a frame carries it.

        Returns
        -------
        int
            Index of the frame written.

        Raises
        ------
        ValueError
            For a missing ``time``, an unknown key or a wrongly shaped value (nothing of
            the frame is written then).
        RuntimeError
            If the writer is closed.
        """
        if self._closed:
            raise RuntimeError(f"result writer for '{self.path}' is closed")
        if "time" not in frame:
            raise ValueError("frame needs 'time'")
        unknown = sorted(k for k in frame if k not in FIELDS and not k.startswith(PROBE_PREFIX))
        if unknown:
            raise ValueError(f"unknown frame fields {unknown}; known: {sorted(FIELDS)}")
        keys = [k for k in frame if self.fields is None or k in self.fields]
        values = {k: self._shape_value(k, frame[k]) for k in keys}  # validate all first
        # the room for the whole frame (and the frames buffered before it), before any of
        # it is written (see the module notes)
        nbytes = self._frame_bytes(values)
        cause = room_for(self.path, self._pending_bytes + nbytes)
        if cause is not None:
            raise OutputError(self.path, cause)
        k = self._frames
        if self.flush_frames > 1:  # kept past the call: the caller may change its arrays
            values = {n: a.copy() if a.ndim else a for n, a in values.items()}
        # time first: it defines the length of the unlimited dimension.
        self._pending.append({n: values[n] for n in ["time"] + [n for n in keys if n != "time"]})
        self._pending_bytes += nbytes
        self._pending_names.update(keys)
        self._frames += 1
        if len(self._pending) >= self.flush_frames or \
                time.monotonic() - self._last_flush >= self.flush_seconds:
            self.flush()
        return k

    def flush(self) -> None:
        """Write the buffered frames (one slab per variable where every one of them carries
        it, frame by frame otherwise) and ``sync()`` the file.

        Raises
        ------
        OutputError
            If HDF5 fails to write (the file may then not open: `broken`).
        """
        frames = self._pending
        if not frames or self._closed:
            return
        k0, m = self._written, len(frames)
        try:
            order = list(dict.fromkeys(n for fr in frames for n in fr))  # time first
            for name in order:
                var = self._vars.get(name)
                if var is None:
                    var = self._create_field(name)
                rows = [fr.get(name) for fr in frames]
                if m == 1:
                    var[k0] = rows[0]
                elif all(r is not None for r in rows):
                    var[k0:k0 + m] = np.stack(rows)
                else:  # a field some frames lack: those read as the fill value
                    for i, r in enumerate(rows):
                        if r is not None:
                            var[k0 + i] = r
            self._ds.sync()
        except (RuntimeError, OSError) as e:  # what the room check could not foresee
            self._broken = True
            self._frames = self._written  # the buffered frames did not reach the file
            raise OutputError(self.path, f"{type(e).__name__}: {e}") from e
        finally:
            self._pending = []
            self._pending_bytes = 0
            self._pending_names = set()
            self._last_flush = time.monotonic()
        self._written += m

    def set_attribute(self, name: str, value: Any) -> None:
        """Set an extra global attribute (e.g. a diagnostic summary).

        Parameters
        ----------
        name : str
        value : str or number
        """
        if self._closed:
            raise RuntimeError(f"result writer for '{self.path}' is closed")
        self._ds.setncattr(name, value)

    def close(self, status: str = "complete") -> None:
        """Write the buffered frames (`flush`), set ``status`` and close the file. Does
        nothing if already closed. A failed flush makes the status ``failed: <why>`` and
        raises its `OutputError` (unless ``status`` is a failure already: it is kept).

        Parameters
        ----------
        status : str
            ``"complete"``, ``"partial"`` (a workbench export of an unfinished run) or
            ``"failed: <diagnosis>"``.
        """
        if self._closed:
            return
        if self._pending and not self._broken:
            try:
                self.flush()  # the frames accepted go into the file before its status
            except OutputError as e:
                if not status.startswith("failed: "):
                    status = f"failed: {' '.join(str(e).split())}"
                    self.close(status)
                    raise
        try:
            self._ds.setncattr("status", status)
        except (RuntimeError, OSError):
            if not self._broken:
                raise
        finally:
            self._closed = True
            try:
                self._ds.close()
            except (RuntimeError, OSError):
                if not self._broken:  # after a failed write the close error is expected
                    raise

    def fail(self, diagnosis: str) -> None:
        """Close with ``status = "failed: <diagnosis>"``; the frames written are kept.

        Parameters
        ----------
        diagnosis : str
            Why the run stopped (e.g. ``"non-finite stress at step 1204 (t = 3.1e-4 s)"``).
        """
        text = " ".join(str(diagnosis).split()) or "unknown error"
        self.close(f"failed: {text}")

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close("complete")
        else:
            self.fail(str(exc) or exc_type.__name__)

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<ResultWriter '{self.path}' {state}, {self._frames} frames, dim={self.dim}>"


def open_result(path: str | os.PathLike, **kwargs: Any):
    """Open a result set with xarray.

    Parameters
    ----------
    path : str or path-like
    **kwargs
        Passed to :func:`xarray.open_dataset`.

    Returns
    -------
    xarray.Dataset
    """
    import xarray as xr

    return xr.open_dataset(path, **kwargs)


def read_parameters(ds) -> dict[str, Any]:
    """The parameters a result set was computed with.

    Parameters
    ----------
    ds : xarray.Dataset

    Returns
    -------
    dict
    """
    return json.loads(ds.attrs["parameters"])


def check_schema(ds, *, required_fields: Iterable[str] = ()) -> list[str]:
    """Check a result set against the result-set contract.

    Parameters
    ----------
    ds : xarray.Dataset
        E.g. from :func:`open_result`.
    required_fields : iterable of str
        Time-dependent fields that must be present besides ``time`` (e.g. ``("x", "v")``).

    Returns
    -------
    list of str
        Problems found; empty if the file conforms.
    """
    problems: list[str] = []
    for name in _REQUIRED_ATTRS:
        if name not in ds.attrs:
            problems.append(f"missing global attribute '{name}'")
    if "parameters" in ds.attrs:
        try:
            if not isinstance(json.loads(ds.attrs["parameters"]), dict):
                problems.append("global attribute 'parameters' is not a JSON object")
        except ValueError as exc:
            problems.append(f"global attribute 'parameters' is not valid JSON: {exc}")
    status = ds.attrs.get("status")
    if status is not None and not (status in ("complete", "partial", "running")
                                   or str(status).startswith(("complete: ", "failed: "))):
        problems.append(f"status {status!r} is not 'complete', 'complete: ...', 'partial', "
                        f"'running' or 'failed: ...'")
    if "created" in ds.attrs:
        try:
            _dt.datetime.fromisoformat(str(ds.attrs["created"]))
        except ValueError:
            problems.append(f"'created' {ds.attrs['created']!r} is not ISO 8601")

    for d in ("time", "particle", "component"):
        if d not in ds.sizes:
            problems.append(f"missing dimension '{d}'")
    dim = ds.sizes.get("component")
    if dim is not None and dim not in (2, 3):
        problems.append(f"dimension 'component' has size {dim}, expected 2 or 3")
    for d in ("i", "j", "axis"):
        if d in ds.sizes and ds.sizes[d] != 3:
            problems.append(f"dimension '{d}' has size {ds.sizes[d]}, expected 3")

    required = ["time", *STATIC, *required_fields]
    for name in required:
        if name not in ds.variables:
            problems.append(f"missing variable '{name}'")
    specs: dict[str, tuple[tuple[str, ...], str, str, str]] = {}
    for name, (cls, dtype, u3, u2, *_rest) in FIELDS.items():
        specs[name] = (_DIMS[cls], dtype, u3, u2)
    for name, (dims, dtype, u3, u2, *_rest) in STATIC.items():
        specs[name] = (dims, dtype, u3, u2)
    for name, (dims, dtype, u3, u2) in specs.items():
        if name not in ds.variables:
            continue
        var = ds.variables[name]
        if tuple(var.dims) != dims:
            problems.append(f"variable '{name}' has dims {tuple(var.dims)}, expected {dims}")
        units = var.attrs.get("units", var.encoding.get("units"))
        want = u2 if dim == 2 else u3
        if units != want:
            problems.append(f"variable '{name}' has units {units!r}, expected {want!r}")
        kind = np.dtype(dtype).kind
        if var.dtype.kind != kind:
            problems.append(f"variable '{name}' has dtype {var.dtype}, expected {dtype}")
        elif kind == "f" and var.dtype != np.float64:
            problems.append(f"variable '{name}' has dtype {var.dtype}, expected float64")
    return problems
