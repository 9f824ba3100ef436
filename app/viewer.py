"""The 3-D view: a viser server showing the controller's live frames as a point cloud.

One `Viewer` serves every browser tab (viser broadcasts its scene to all clients). A
thread takes the latest frame from the controller's `LatestSlot` (never making the solver
wait), colours it by the chosen field and sends positions as float32 (viser's default
float16 keeps only about three significant digits). View settings (field, colour map,
automatic or fixed range, point size, reference or current configuration, camera preset)
are shared by all tabs and can be changed from any thread.
"""

from __future__ import annotations

import contextlib
import io
import threading
import time
from typing import Any

import numpy as np

from app.controller import FIELD_INFO

__all__ = ["CAMERAS", "COLORMAPS", "Viewer", "colormap_lut"]

#: Colour maps offered (matplotlib names); the default one per field is in `DEFAULT_CMAP`.
COLORMAPS = ("viridis", "turbo", "plasma", "coolwarm", "RdBu_r", "magma", "cividis")
DEFAULT_CMAP = {"von_mises": "turbo", "pressure": "coolwarm", "speed": "viridis",
                "displacement": "viridis", "J": "coolwarm", "plastic_strain": "magma",
                "crack": "cividis"}
#: Camera presets: name -> (direction from the centre to the camera, up vector).
CAMERAS = {
    "iso": ((1.0, -1.3, 0.8), (0, 0, 1)),
    "front": ((0.0, -1.0, 0.0), (0, 0, 1)),
    "side": ((1.0, 0.0, 0.0), (0, 0, 1)),
    "top": ((0.0, -1e-3, 1.0), (0, 1, 0)),
}
#: colour ranges: each frame's own, the widest over the run so far, fixed (from the range
#: on screen when chosen: a frozen range)
RANGES = ("auto", "whole run", "fixed")
CRACK_RGB = np.array([255, 0, 200], np.uint8)  # cracked particles: magenta, drawn larger

_LUTS: dict[str, np.ndarray] = {}


def colormap_lut(name: str, n: int = 256) -> np.ndarray:
    """(n, 3) uint8 colour table of a matplotlib colour map."""
    key = f"{name}:{n}"
    if key not in _LUTS:
        import matplotlib

        cmap = matplotlib.colormaps[name]
        _LUTS[key] = np.round(cmap(np.linspace(0.0, 1.0, n))[:, :3] * 255).astype(np.uint8)
    return _LUTS[key]


def auto_range(field: str, values: np.ndarray) -> tuple[float, float]:
    """Range for automatic colouring: symmetric about 0 (pressure) or 1 (J)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    if field == "pressure":
        m = max(abs(lo), abs(hi))
        lo, hi = -m, m
    elif field == "J":
        m = max(abs(lo - 1.0), abs(hi - 1.0))
        lo, hi = 1.0 - m, 1.0 + m
    if not hi > lo:  # a uniform field (a body at rest): one unit above it, not ±1e-6
        pad = max(abs(hi) * 1e-3, 1.0) if field in ("von_mises", "speed", "displacement",
                                                      "plastic_strain", "crack") else None
        if pad is not None and lo >= 0.0:
            return lo, lo + pad
        pad = max(abs(hi) * 1e-3, 1e-3 if field == "J" else 1.0)
        lo, hi = lo - pad, hi + pad
    return lo, hi


def colorize(values: np.ndarray, lo: float, hi: float, cmap: str) -> np.ndarray:
    """(N,) values -> (N, 3) uint8 colours; NaN shows grey."""
    lut = colormap_lut(cmap)
    scale = (len(lut) - 1) / (hi - lo) if hi > lo else 0.0
    idx = np.clip((values - lo) * scale, 0, len(lut) - 1)
    bad = ~np.isfinite(idx)
    idx = np.where(bad, 0, idx).astype(np.intp)
    rgb = lut[idx]
    if bad.any():
        rgb[bad] = (128, 128, 128)
    return rgb


def _z_to(n) -> tuple[float, float, float, float]:
    """The unit quaternion ``(w, x, y, z)`` turning the z axis onto the unit vector ``n``
    (half-angle form: ``q = (1 + z·n, z × n)`` normalised; ``n = -z``: a half turn about x)."""
    n = np.asarray(n, float)
    w = 1.0 + n[2]
    if w < 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    q = np.array([w, -n[1], n[0], 0.0])
    return tuple(q / np.linalg.norm(q))


def mirror_images(pts: np.ndarray, planes) -> list[np.ndarray]:
    """The images of the points ``pts`` (N, 3) across every combination of the symmetry
    ``planes`` (``(point, unit normal)`` each): reflection ``x' = x − 2 ((x − p)·n) n``,
    applied for each non-empty subset of the planes (2^k − 1 images, float32 (N, 3))."""
    out = []
    for mask in range(1, 1 << len(planes)):
        q = np.asarray(pts, np.float64).copy()
        for j, (p, n) in enumerate(planes):
            if mask >> j & 1:
                q -= 2.0 * ((q - p) @ n)[:, None] * n[None, :]
        out.append(np.ascontiguousarray(q, np.float32))
    return out


class Viewer:
    """viser scene fed by a `RunController`.

    Parameters
    ----------
    controller : app.controller.RunController
    host, port : where viser listens (it takes the next free port if ``port`` is busy;
        `port` holds the one it got).
    rate : float
        Most frames per second sent to the browsers.
    always_send : bool
        Re-send the latest frame at ``rate`` even when the solver has not produced a new
        one (the streaming benchmark); normally a frame is sent only when it is new or the
        view settings change.
    """

    def __init__(self, controller, host: str = "127.0.0.1", port: int = 8081,
                 rate: float = 25.0, always_send: bool = False, verbose: bool = False):
        import viser

        self.controller = controller
        self.rate = float(rate)
        self.always_send = always_send
        # viser prints a banner of its own port (a bare 3-D view) whatever `verbose` says:
        # the workbench prints its page's address instead, last and alone
        with contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.port = self.server.get_port()
        self.host = host
        try:
            self.server.gui.configure_theme(show_logo=False, show_share_button=False,
                                            brand_color=(31, 119, 180))
        except TypeError:  # pragma: no cover - older viser
            pass
        self.server.gui.main_panel.minimize()
        self._lock = threading.RLock()
        self._settings: dict[str, Any] = {
            "field": "von_mises", "cmap": DEFAULT_CMAP["von_mises"], "range": "auto",
            "vmin": 0.0, "vmax": 1.0, "point_scale": 0.9, "configuration": "current",
            "camera": None, "mirror": False,
        }
        self._colorbar: dict[str, Any] = {}
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self._cloud = None
        self._cracks = None
        self._grid = None
        self._precracks = None
        self._walls: list = []  # (handle, normal, half-size) of each rigid wall drawn
        self._planes: list = []  # the scene's symmetry planes (point, unit normal)
        self._mirrors: list = []  # point clouds of the mirror images (setting "mirror")
        self._run_range: dict = {}  # (generation, field) -> the whole-run colour range
        self._generation = -1
        self._frame = None
        self.frames_sent = 0
        self.bytes_sent = 0
        self._wanted = True
        self.controller.set_live_fields([self._settings["field"]])

        @self.server.on_client_connect
        def _(client):
            cam = self._settings.get("camera") or self._default_camera()
            self._camera_to(cam, [client])
            if not self._wanted:  # the first viewer: colour fields are needed again
                self._wanted = True
                self.controller.set_live_fields([self.settings["field"]])
                self.controller.refresh()

        @self.server.on_client_disconnect
        def _(client):
            # nobody looks: the solver need not compute colour fields for live frames
            if not self.server.get_clients() and not self.always_send:
                self._wanted = False
                self.controller.set_live_fields([])

        self._thread = threading.Thread(target=self._loop, name="solidsph-viewer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ settings
    @property
    def settings(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._settings)

    def fields(self) -> list[str]:
        info = self.controller.scene_info
        return list(info.fields) if info is not None else list(FIELD_INFO)

    def set(self, **kw):
        """Change view settings: ``field``, ``cmap``, ``range`` ('auto': each frame's own;
        'whole run': the widest over the frames drawn; 'fixed': ``vmin``..``vmax``), ``vmin``,
        ``vmax``, ``point_scale`` (x particle spacing), ``configuration``
        ('current'/'reference'), ``camera`` (a key of `CAMERAS`), ``mirror`` (bool: draw
        the mirror images across the scene's symmetry planes, `mirror_images`)."""
        with self._lock:
            for k, v in kw.items():
                if k not in self._settings:
                    raise KeyError(f"unknown view setting {k!r}")
                if k == "field" and v not in FIELD_INFO:
                    raise ValueError(f"unknown field {v!r}; allowed: {', '.join(FIELD_INFO)}")
                if k == "cmap" and v not in COLORMAPS:
                    raise ValueError(f"unknown colour map {v!r}; allowed: {', '.join(COLORMAPS)}")
                if k == "range" and v not in RANGES:
                    raise ValueError(f"unknown range {v!r}; allowed: {', '.join(RANGES)}")
                if k == "camera":
                    if v not in CAMERAS:
                        raise ValueError(f"unknown camera {v!r}; allowed: {', '.join(CAMERAS)}")
                if k in ("vmin", "vmax", "point_scale"):
                    v = float(v)
                if k == "mirror":
                    if not isinstance(v, (bool, np.bool_)):
                        raise ValueError(f"mirror must be True or False, not {v!r}")
                    v = bool(v)
                self._settings[k] = v
            if "field" in kw:
                if "cmap" not in kw:
                    self._settings["cmap"] = DEFAULT_CMAP.get(kw["field"], "viridis")
                if self._wanted:
                    self.controller.set_live_fields([self._settings["field"]])
                fr = self._frame
                if fr is None or kw["field"] not in fr.fields:
                    self.controller.refresh()  # a new frame with the field (also when paused)
        if "camera" in kw:
            self._camera_to(kw["camera"])
        elif "mirror" in kw:  # fitted again: the images enlarge (or no longer enlarge) the view
            self._camera_to(self.settings.get("camera") or self._default_camera())
        self._dirty.set()

    def colorbar(self) -> dict[str, Any]:
        """What the colour bar shows: field, label, unit, vmin, vmax, cmap, css gradient."""
        with self._lock:
            return dict(self._colorbar)

    # ------------------------------------------------------------------ camera
    def _default_camera(self):
        info = self.controller.scene_info
        return "top" if info is not None and info.dim == 2 else "iso"

    #: the view's vertical field of view (rad) and width / height where a client does not
    #: say (viser's default camera; the workbench's frame is about 1.8 wide per 1 high)
    FOV, ASPECT = 1.3, 1.8
    #: margin around the body when a view is fitted
    FIT_MARGIN = 1.1

    def _camera_pose(self, name, fov=None, aspect=None):
        """``(position, look_at, up)`` of camera ``name``. The axis-aligned views are fitted:
        the body's extent across the view fills it (with `FIT_MARGIN`), so a 2-D plate
        seen from the top fills the frame instead of a quarter of it."""
        info = self.controller.scene_info
        if info is None:
            return None
        lo, hi = self._view_box(info)
        c = 0.5 * (lo + hi)
        ext = np.maximum(hi - lo, 2 * info.dx)
        d, up = CAMERAS[name]
        d = np.asarray(d, float) / np.linalg.norm(d)
        axes = {"top": (0, 1, 2), "front": (0, 2, 1), "side": (1, 2, 0)}.get(name)
        if axes is None:  # iso: the bounding sphere
            return c + d * 1.5 * float(np.linalg.norm(ext)) * 0.75, c, np.asarray(up, float)
        fov = self.FOV if not fov else float(fov)
        aspect = self.ASPECT if not aspect else float(aspect)
        w, h, depth = ext[axes[0]], ext[axes[1]], ext[axes[2]]
        half = self.FIT_MARGIN * 0.5 * max(h, w / aspect)
        dist = half / np.tan(0.5 * fov) + 0.5 * depth
        return c + d * dist, c, np.asarray(up, float)

    def _view_box(self, info):
        """``(lo, hi)`` (3,) of what the view shows: the body's box, and with the mirror
        setting on the box of its images too (the 8 corners reflected across every
        combination of the symmetry planes, `mirror_images`), so a quarter model mirrored
        into a whole one is fitted whole."""
        lo, hi = info.lo.astype(float), info.hi.astype(float)
        planes = getattr(self, "_planes", None)
        if not (self.settings.get("mirror") and planes):
            return lo, hi
        corners = np.array([[(hi if k >> j & 1 else lo)[j] for j in range(3)]
                            for k in range(8)])
        every = np.vstack([corners] + mirror_images(corners, planes))
        return every.min(axis=0), every.max(axis=0)

    def _camera_to(self, name, clients=None):
        pose = self._camera_pose(name)
        if pose is None:
            return
        pos, look, up = pose
        self.server.initial_camera.position = tuple(pos)
        self.server.initial_camera.look_at = tuple(look)
        self.server.initial_camera.up = tuple(up)
        for client in (clients if clients is not None else self.server.get_clients().values()):
            try:  # fitted to this client's own view where it has reported one
                pos, look, up = self._camera_pose(name, client.camera.fov, client.camera.aspect)
            except Exception:  # noqa: BLE001 - a client that has not reported its camera yet
                pass
            # position first: setting it translates look_at along (viser's convention)
            with client.atomic():
                client.camera.position = tuple(pos)
                client.camera.look_at = tuple(look)
                client.camera.up_direction = tuple(up)

    # ------------------------------------------------------------------ drawing
    def _loop(self):
        """Send the latest frame at most `rate` times a second, on a steady cadence."""
        seq = 0
        period = 1.0 / self.rate
        next_due = time.perf_counter()
        fresh = False
        slot = self.controller.frames
        while not self._stop.is_set():
            due = fresh or self._dirty.is_set() or self.always_send
            now = time.perf_counter()
            fr = slot.wait_newer(seq, timeout=max(0.0, next_due - now) if due else period)
            if fr is not None:  # the latest frame wins; older ones are never sent
                seq, self._frame, fresh = fr.seq, fr, True
            if self._frame is None or not (fresh or self._dirty.is_set() or self.always_send):
                continue
            now = time.perf_counter()
            if now < next_due:
                continue
            next_due = max(next_due + period, now - period)  # no burst after a stall
            fresh = False
            self._dirty.clear()
            if not self._wanted and self._cloud is not None:
                continue  # nobody looks; a new tab asks for a fresh frame when it connects
            try:
                self._draw(self._frame)
            except Exception:  # noqa: BLE001 - a drawing error must not kill the view
                import traceback

                traceback.print_exc()

    def _draw(self, fr):
        info = self.controller.scene_info
        if info is None or fr.generation != info.generation:
            return
        s = self.settings
        key = (fr.seq, fr.generation, tuple(sorted(s.items())))
        if key == getattr(self, "_last_key", None) and self._cloud is not None:
            # the same frame and view again (the benchmark's re-send): nothing to recompute
            pts, rgb = self._last_arrays
            with self.server.atomic():
                self._cloud._queue_update("points", pts)
                self._cloud._queue_update("colors", rgb)
            self.frames_sent += 1
            self.bytes_sent += pts.nbytes + rgb.nbytes
            return
        field = s["field"]
        values = fr.fields.get(field)
        if values is None:
            values = next(iter(fr.fields.values()), None)
            if values is None:
                values = np.zeros(len(fr.x), np.float32)
            field = next(iter(fr.fields), field)
        if s["range"] == "fixed":
            lo, hi = s["vmin"], s["vmax"]
            if not hi > lo:
                hi = lo + max(abs(lo), 1.0) * 1e-6
        else:
            lo, hi = auto_range(field, values)
            if s["range"] == "whole run":  # every frame drawn since the scene was built
                key = (fr.generation, field)
                if key in self._run_range:
                    rlo, rhi = self._run_range[key]
                    lo, hi = min(lo, rlo), max(hi, rhi)
                self._run_range = {key: (lo, hi)}
        rgb = colorize(values, lo, hi, s["cmap"])
        pts = info.X if s["configuration"] == "reference" else fr.x
        pts = np.ascontiguousarray(pts, np.float32)
        size = s["point_scale"] * info.dx
        with self._lock:
            label, unit = FIELD_INFO.get(field, (field, ""))
            lut = colormap_lut(s["cmap"], 11)
            stops = ", ".join(f"rgb({r},{g},{b}) {100 * i / 10:.0f}%" for i, (r, g, b) in enumerate(lut))
            self._colorbar = {"field": field, "label": label, "unit": unit, "vmin": lo,
                              "vmax": hi, "cmap": s["cmap"], "range": s["range"],
                              "gradient": f"linear-gradient(to right, {stops})",
                              "time": fr.time, "step": fr.step}
        new_scene = self._cloud is None or self._generation != fr.generation
        if new_scene:
            self._new_scene(info, pts, rgb, size)
        else:
            with self.server.atomic():
                self._cloud.points = pts
                self._cloud.colors = rgb
                if self._cloud.point_size != size:
                    self._cloud.point_size = size
        # kept for a re-send of the same frame (only the benchmark re-sends: viser itself
        # skips an unchanged array, so `always_send` queues the update directly; these
        # arrays are never written to again, so the queued message may share them)
        self._last_key = key if self.always_send else None
        self._last_arrays = (pts, rgb)
        self._draw_cracks(fr, pts, size)
        self._draw_walls(fr, info)
        self._draw_mirrors(pts, rgb, size, s["mirror"])
        self.frames_sent += 1
        self.bytes_sent += pts.nbytes + rgb.nbytes

    def _new_scene(self, info, pts, rgb, size):
        if self._cloud is not None:
            self._cloud.remove()
        self._cloud = self.server.scene.add_point_cloud(
            "/particles", points=pts, colors=rgb, point_size=size, point_shape="rounded",
            precision="float32", point_shading="gradient")
        lo, hi = info.lo.astype(float), info.hi.astype(float)
        c = 0.5 * (lo + hi)
        ext = hi - lo
        if self._grid is not None:
            self._grid.remove()
            self._grid = None
        if info.dim == 3:  # a floor grid helps in 3-D; in 2-D it only distracts
            span = float(max(ext[0], ext[1], 4 * info.dx)) * 3.0
            cell = 10 ** np.floor(np.log10(max(span / 10, 1e-12)))
            self._grid = self.server.scene.add_grid(
                "/grid", width=span, height=span, cell_size=cell, section_size=10 * cell,
                position=(c[0], c[1], lo[2] - 0.5 * info.dx), plane="xy", shadow_opacity=0.0)
        self._draw_precracks(info)
        self._new_walls(info)
        from app.controller import symmetry_planes

        sim = getattr(self.controller, "_sim", None)
        self._planes = symmetry_planes(sim) if sim is not None else []
        self._generation = info.generation
        cam = self._settings.get("camera") or self._default_camera()
        self._camera_to(cam)

    def _draw_precracks(self, info):
        """The scene's notches and pre-cracks (2-D segments of its `Fracture` record) as
        black lines in the reference configuration, just above the particles."""
        if self._precracks is not None:
            self._precracks.remove()
            self._precracks = None
        sim = getattr(self.controller, "_sim", None)
        fr = getattr(sim, "fracture", None)
        segs = list(getattr(fr, "precracks", ()) or ())
        if not segs:
            return
        z = float(info.hi[2]) + 0.5 * info.dx
        pts = np.array([[[a[0], a[1], z], [b[0], b[1], z]] for a, b in segs], np.float32)
        self._precracks = self.server.scene.add_line_segments(
            "/precracks", points=pts, colors=(0, 0, 0), thickness=max(0.4 * info.dx, 1e-9),
            thickness_units="world")

    #: the walls' colour (grey, translucent: the body behind stays visible)
    WALL_RGB, WALL_OPACITY = (120, 124, 130), 0.45

    def _new_walls(self, info):
        """A thin translucent plate for each rigid wall of the scene (`scene_walls`),
        across the body's extent (1.5x), just behind the wall's plane; `_draw_walls` moves
        it with the wall."""
        from app.controller import scene_walls

        for h, _, _ in self._walls:
            h.remove()
        self._walls = []
        sim = getattr(self.controller, "_sim", None)
        if sim is None:
            return
        ext = float(np.max(info.hi - info.lo)) + 2 * info.dx
        side = 1.5 * ext
        thick = max(0.5 * info.dx, 1e-9)
        for k, (name, _, n) in enumerate(scene_walls(sim)):
            h = self.server.scene.add_box(
                f"/walls/{k}-{name}", color=self.WALL_RGB, dimensions=(side, side, thick),
                opacity=self.WALL_OPACITY, wxyz=_z_to(n), cast_shadow=False,
                receive_shadow=False)
            self._walls.append((h, n, thick))

    def _draw_walls(self, fr, info):
        """Each wall at its position at the frame's time (a replayed frame: where it was),
        centred on the body's centre projected onto the wall's plane."""
        if not self._walls or len(fr.walls) != len(self._walls):
            return
        c = 0.5 * (info.lo.astype(float) + info.hi.astype(float))
        with self.server.atomic():
            for (h, n, thick), p in zip(self._walls, fr.walls, strict=True):
                on_plane = c - float((c - p) @ n) * n
                h.position = tuple(on_plane - 0.5 * thick * n)  # behind it: n points in

    def _draw_mirrors(self, pts, rgb, size, on):
        """The mirror images across the symmetry planes (all 2^k - 1 of k planes), coloured
        as the particles they mirror; removed when ``on`` is False."""
        images = mirror_images(pts, self._planes) if on else []
        while len(self._mirrors) > len(images):
            self._mirrors.pop().remove()
        with self.server.atomic():
            for k, q in enumerate(images):
                if k < len(self._mirrors):
                    m = self._mirrors[k]
                    m.points, m.colors = q, rgb
                    if m.point_size != size:
                        m.point_size = size
                else:
                    self._mirrors.append(self.server.scene.add_point_cloud(
                        f"/mirror/{k}", points=q, colors=rgb, point_size=size,
                        point_shape="rounded", precision="float32", point_shading="gradient"))

    def _draw_cracks(self, fr, pts, size):
        crack = fr.crack
        if crack is None or not crack.any():
            if self._cracks is not None:
                self._cracks.remove()
                self._cracks = None
            return
        cp = pts[crack]
        if self._cracks is None:
            self._cracks = self.server.scene.add_point_cloud(
                "/cracks", points=cp, colors=CRACK_RGB, point_size=1.6 * size,
                point_shape="diamond", precision="float32", point_shading="flat")
        else:
            with self.server.atomic():
                self._cracks.points = cp
                self._cracks.point_size = 1.6 * size

    def screenshot(self, path, width: int = 800, height: int = 500, timeout: float = 30.0):
        """Save the 3-D view as a PNG with its colour bar and the time beside it.

        A connected browser renders the view (viser's ``get_render``: what that tab shows,
        from its camera); the colour bar of `colorbar` is drawn under it. Returns the path.
        Raises ``RuntimeError`` when no browser shows the view.
        """
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
        from matplotlib.colors import Normalize

        clients = list(self.server.get_clients().values())
        if not clients:
            raise RuntimeError("no browser shows the 3-D view: open the workbench page first")
        img = clients[0].get_render(height=int(height), width=int(width),
                                    transport_format="png", timeout=timeout)
        cb = self.colorbar()
        dpi = 100
        fig = plt.figure(figsize=(width / dpi, height / dpi * 1.14), dpi=dpi)
        ax = fig.add_axes((0, 0.14, 1, 0.86))
        ax.imshow(img)
        ax.set_axis_off()
        if cb:
            cax = fig.add_axes((0.1, 0.07, 0.8, 0.03))
            sm = plt.cm.ScalarMappable(norm=Normalize(cb["vmin"], cb["vmax"]), cmap=cb["cmap"])
            bar = fig.colorbar(sm, cax=cax, orientation="horizontal")
            unit = f" [{cb['unit']}]" if cb["unit"] not in ("", "1") else ""
            bar.set_label(f"{cb['label']}{unit} at t = {cb.get('time', 0.0):.6g} s, "
                          f"step {cb.get('step', 0)}", fontsize=10)
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        return path

    def close(self):
        self._stop.set()
        self._thread.join(5)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # "(viser) Server stopped"
                self.server.stop()
        except Exception:  # noqa: BLE001
            pass
