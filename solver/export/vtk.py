"""ParaView output: one ``.vtp`` point cloud per frame and a ``.pvd`` time collection.

``DIR/<prefix>_00000.vtp, DIR/<prefix>_00001.vtp, ...`` hold the particles (points with
one vertex cell each, so ParaView renders them without a filter) and their point data;
``DIR/<prefix>.pvd`` lists them with their times. The ``.pvd`` is rewritten (atomically)
after every frame, so a run that dies leaves a usable series. Open the ``.pvd`` in
ParaView.
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Mapping
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from solver.export.netcdf import FIELDS

__all__ = ["VTKWriter"]

# Keys of a result frame (solver.export.netcdf.FIELDS) that are global, not per particle.
# Derived from the result-set schema, so a new global series (fracture's crack_length, ...)
# goes to field data without being listed twice.
_GLOBAL_KEYS = frozenset(k for k, spec in FIELDS.items()
                         if spec[0] not in ("particle", "vector", "tensor"))


def _pad3(a: np.ndarray) -> np.ndarray:
    """Pad (N, 2) to (N, 3) with zeros (2-D positions and vectors: z = 0)."""
    if a.ndim == 2 and a.shape[1] == 2:
        return np.column_stack([a, np.zeros(a.shape[0], dtype=a.dtype)])
    return a


class VTKWriter:
    """Write a particle time series for ParaView.

    Parameters
    ----------
    directory : str or path-like
        Output directory (created if needed).
    prefix : str
        File name prefix: ``<prefix>_%05d.vtp`` and ``<prefix>.pvd``.
    overwrite : bool
        Replace an existing series of this prefix (its ``.vtp`` frames are deleted when
        the writer opens). Without it, an existing ``<prefix>.pvd`` or
        ``<prefix>_*.vtp`` raises before anything is written.
    static : mapping, optional
        Per-particle arrays written into every frame (e.g. ``{"body": body}``);
        ``X`` (reference positions) is padded to 3 components like the positions.

    Raises
    ------
    FileExistsError
        If a series of this prefix exists and `overwrite` is false.
    """

    def __init__(self, directory: str | os.PathLike, *, prefix: str = "frame",
                 overwrite: bool = False, static: Mapping[str, Any] | None = None):
        if not prefix or os.sep in prefix or (os.altsep and os.altsep in prefix):
            raise ValueError(f"invalid prefix {prefix!r}")
        self.directory = os.fspath(directory)
        self.prefix = prefix
        self.pvd_path = os.path.join(self.directory, f"{prefix}.pvd")
        frame_re = re.compile(re.escape(prefix) + r"_\d{5,}\.vtp$")
        old = [f for f in glob.glob(os.path.join(glob.escape(self.directory), f"{prefix}_*.vtp"))
               if frame_re.search(os.path.basename(f))]
        if not overwrite and (os.path.exists(self.pvd_path) or old):
            what = self.pvd_path if os.path.exists(self.pvd_path) else old[0]
            raise FileExistsError(
                f"VTK series '{what}' already exists; use --overwrite to replace it")
        if os.path.exists(self.directory) and not os.path.isdir(self.directory):
            raise NotADirectoryError(f"'{self.directory}' exists and is not a directory")
        os.makedirs(self.directory, exist_ok=True)
        if overwrite:
            for f in old:
                os.remove(f)
            if os.path.exists(self.pvd_path):
                os.remove(self.pvd_path)
        self.static = {k: np.asarray(v) for k, v in (static or {}).items()}
        self._entries: list[tuple[float, str]] = []
        self._closed = False

    @property
    def frames(self) -> int:
        """Number of frames written."""
        return len(self._entries)

    @property
    def files(self) -> list[str]:
        """Paths of the ``.vtp`` files written, in order."""
        return [os.path.join(self.directory, f) for _, f in self._entries]

    def append(self, time: float, x: Any, point_data: Mapping[str, Any] | None = None,
               field_data: Mapping[str, Any] | None = None) -> str:
        """Write one frame.

        Parameters
        ----------
        time : float
            Frame time (s), the ``timestep`` of the ``.pvd`` entry.
        x : array_like, shape (N, 2) or (N, 3)
            Particle positions; 2-D positions get z = 0.
        point_data : mapping of str to array_like, optional
            Per-particle arrays: (N,) scalars, (N, 2) or (N, 3) vectors (2-component ones
            padded to 3), (N, 3, 3) tensors (stored as (N, 9), row-major). Booleans are
            stored as uint8.
        field_data : mapping of str to array_like, optional
            Global values (energies, ...) stored as VTK field data.

        Returns
        -------
        str
            Path of the ``.vtp`` written.
        """
        import pyvista as pv

        if self._closed:
            raise RuntimeError(f"VTK writer for '{self.pvd_path}' is closed")
        pts = np.asarray(x, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] not in (2, 3):
            raise ValueError(f"positions must have shape (N, 2) or (N, 3), got {pts.shape}")
        n = pts.shape[0]
        mesh = pv.PolyData(_pad3(pts))
        if mesh.n_verts != n:  # pyvista adds one vertex per point; make sure of it
            mesh.verts = np.column_stack([np.ones(n, np.int64), np.arange(n)]).ravel()
        data = dict(self.static)
        data.update(point_data or {})
        for name, value in data.items():
            a = np.asarray(value)
            if a.shape[:1] != (n,):
                raise ValueError(f"point data '{name}' must have {n} rows, got {a.shape}")
            if a.dtype == np.bool_:
                a = a.astype(np.uint8)
            if a.ndim == 3:
                a = a.reshape(n, -1)
            a = _pad3(a)
            mesh.point_data[name] = np.ascontiguousarray(a)
        for name, value in (field_data or {}).items():
            mesh.field_data[name] = np.atleast_1d(np.asarray(value))
        mesh.field_data["TimeValue"] = np.array([float(time)])
        fname = f"{self.prefix}_{len(self._entries):05d}.vtp"
        path = os.path.join(self.directory, fname)
        mesh.save(path, binary=True)
        self._entries.append((float(time), fname))
        self._write_pvd()
        return path

    def append_frame(self, frame: Mapping[str, Any]) -> str:
        """Write one result frame, the same mapping given to ``ResultWriter.append``.

        ``x`` gives the positions, the other per-particle fields become point data and
        the global series (energies, momenta, step, dt) field data.

        Parameters
        ----------
        frame : mapping
            Needs ``time`` and ``x``.

        Returns
        -------
        str
            Path of the ``.vtp`` written.
        """
        if "time" not in frame or "x" not in frame:
            raise ValueError("frame needs 'time' and 'x'")
        def is_global(k):
            return k in _GLOBAL_KEYS or k.startswith("probe_")

        pdata = {k: v for k, v in frame.items() if not is_global(k) and k != "x"}
        fdata = {k: v for k, v in frame.items() if is_global(k) and k != "time"}
        return self.append(frame["time"], frame["x"], pdata, fdata)

    def _write_pvd(self) -> None:
        lines = ['<?xml version="1.0"?>',
                 '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
                 "  <Collection>"]
        for t, fname in self._entries:
            lines.append(f'    <DataSet timestep="{t!r}" group="" part="0" '
                         f"file={quoteattr(fname)}/>")
        lines += ["  </Collection>", "</VTKFile>", ""]
        tmp = self.pvd_path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines))
        os.replace(tmp, self.pvd_path)

    def close(self) -> None:
        """Write the final ``.pvd`` (also written after every frame). Idempotent."""
        if not self._closed:
            self._write_pvd()
            self._closed = True

    def __enter__(self) -> VTKWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<VTKWriter '{self.pvd_path}', {self.frames} frames>"
