"""The browser workbench: a panel page over one shared `RunController` and a viser view.

``solidsph serve [PRESET] [--host 127.0.0.1] [--port 8080]`` calls `serve`: the page is
on ``http://HOST:PORT/``, the 3-D view (viser) on ``PORT + 1`` (or the next free port) and
is embedded in the page as an iframe. Every tab sees the same run; each tab has its own
widgets, refreshed from the controller four times a second.

The page: a sidebar with the preset picker, Run / Pause / Step / Reset and the preset's
parameters as generated from their metadata (unit and allowed range in the label, help
as a tooltip; live parameters apply at once between two steps, the others are pending
until *Apply & reset*; a refused value shows the CLI's message); a status line; the 3-D
view with its controls and colour bar; live plots of the energies, ``Δt`` and the
preset's probes; export buttons (download links and the files' paths on the server).
"""

from __future__ import annotations

import html
import logging
import math
import re
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Any

import numpy as np

from app.controller import FIELD_INFO, EditRefused, RunController
from app.viewer import CAMERAS, COLORMAPS, Viewer

__all__ = ["Workbench", "serve", "start"]

REFRESH_MS = 250
ACCENT = "#1f77b4"
STATE_COLOURS = {"building": "#8e44ad", "idle": "#7f8c8d", "compiling": "#8e44ad",
                 "running": "#27ae60", "paused": "#e67e22", "finished": "#2c3e50",
                 "failed": "#c0392b"}
GROUPS = (("Run", ("resolution", "t_end", "cfl", "frames", "h_factor", "integrator", "dim")),
          ("Material", ()), ("Loads and preset", ()), ("Stabilisation", ()))

FONT = "system-ui, -apple-system, 'Segoe UI', Roboto, 'DejaVu Sans', Arial, sans-serif"
CSS = """
:root { --accent: #1f77b4; }
.wb-status { font-size: 15px; display: flex; flex-wrap: wrap; gap: 6px 18px; align-items: center;
  padding: 6px 10px; background: #f6f8fa; border: 1px solid #dfe3e8; border-radius: 8px; }
.wb-status b { font-variant-numeric: tabular-nums; }
.wb-badge { color: white; padding: 2px 10px; border-radius: 12px; font-weight: 600; }
.wb-ok { color: #1e8449; font-weight: 600; } .wb-bad { color: #c0392b; font-weight: 600; }
.wb-progress { width: 140px; height: 8px; background: #dfe3e8; border-radius: 4px; overflow: hidden;
  display: inline-block; vertical-align: middle; }
.wb-progress > div { height: 100%; background: var(--accent); }
.wb-msg-error { color: #c0392b; font-family: monospace; font-size: 13px; white-space: pre-wrap; }
.wb-msg-info { color: #1e6f3e; font-size: 13px; }
.wb-cbar { font-size: 13px; }
.wb-cbar .bar { height: 14px; border-radius: 3px; border: 1px solid #bbb; }
.wb-cbar .ticks { display: flex; width: 100%; gap: 8px; white-space: nowrap; font-size: 12px; justify-content: space-between; font-variant-numeric: tabular-nums; }
.wb-cbar { width: 100%; }
.wb-field-note { font-size: 12px; margin: 0 0 2px 0; }
.wb-field-note .wb-msg-error { font-size: 12px; }
.wb-refused input, .wb-refused select { border: 2px solid #c0392b !important;
  background: #fdecea !important; }
.wb-pending { background: #fff4e5; border: 1px solid #f0b96b; border-radius: 6px; padding: 4px 8px;
  font-size: 13px; }
.wb-export a { font-weight: 600; }
.wb-export code { font-size: 12px; }
"""


def _fmt(v) -> str:
    """A parameter value as text for an input box (shortest exact form)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isfinite(v):
            g = f"{v:g}"
            return g if float(g) == v else repr(v)
        return repr(v)
    return str(v)


def _num(x: float, unit: str = "") -> str:
    """A number for the status line / colour bar (4 significant digits)."""
    if x == 0 or not math.isfinite(x):
        s = f"{x:g}"
    elif 1e-3 <= abs(x) < 1e5:
        s = f"{x:.4g}"
    else:
        s = f"{x:.3e}"
    return f"{s} {unit}".strip()


def _parse_float(name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise EditRefused(f"parameter '{name}': value {text!r} is not allowed; allowed: a number",
                          name, text) from None


def _remaining(s) -> str:
    """The wall-clock estimate to ``t_end`` at the present rate (running only)."""
    r = s.get("remaining_s")
    if r is None or s["state"] != "running" or not math.isfinite(r):
        return ""
    text = f"{r:.0f} s" if r < 120 else (f"{r / 60:.0f} min" if r < 7200 else f"{r / 3600:.1f} h")
    return f'<span title="wall-clock time to t_end at the present rate">≈ <b class="wb-eta">{text}</b> left</span>'


def _tick(x: float) -> str:
    """A colour-bar label: 3 significant digits."""
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    return f"{x:.3g}" if 1e-2 <= abs(x) < 1e4 else f"{x:.2e}"


def _group_of(name: str) -> str:
    if name in GROUPS[0][1]:
        return "Run"
    if name.startswith("stabilisation.") or name == "angular_projection":
        return "Stabilisation"
    if name.startswith("material.") or ".material." in name:
        return "Material"
    return "Loads and preset"


class Workbench:
    """The shared state of the served app: one controller, one viewer, the page factory."""

    def __init__(self, controller: RunController, viewer: Viewer, host: str, port: int):
        self.controller = controller
        self.viewer = viewer
        self.host = host
        self.port = port
        self.server = None
        self.access = None  # app.access.Access: who may use both ports
        self.demo = False  # presets chosen on the page start from their demo values

    # ------------------------------------------------------------------ serving
    def page(self):
        """A new page (one per browser tab / session)."""
        return _Page(self).layout

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        if ":" in host:
            host = f"[{host}]"
        token = self.access.token if self.access is not None else None
        return f"http://{host}:{self.port}/" + (f"?token={token}" if token else "")

    def stop(self):
        from app.access import uninstall_tornado

        uninstall_tornado(self.port)
        if self.server is not None:
            try:
                self.server.stop()
            except Exception:  # noqa: BLE001
                pass
        self.viewer.close()
        self.controller.close()


class _Page:
    """One session's widgets, bound to the shared workbench."""

    def __init__(self, wb: Workbench):
        import panel as pn

        self.pn = pn
        self.wb = wb
        self.c = wb.controller
        self.v = wb.viewer
        self._gen = None
        self._preset = None
        self._hist_index = 0
        self._hist_gen = None
        self._synced: dict[str, str] = {}
        self._widgets: dict[str, Any] = {}
        self._notes: dict[str, Any] = {}  # name -> the message pane beside the field
        self._rows: dict[str, Any] = {}  # name -> the field with its message pane
        self._exp: dict[str, int] = {}  # name -> decimal exponent of its display unit
        self._expiry: dict[str, float] = {}  # message key ("" = the sidebar's) -> when it goes
        self._refusals: list[tuple[str, str]] = []  # (name, message) from the worker thread
        self._form_preset = None  # the preset whose parameters the form shows
        self._export_result: dict[str, Any] | None = None
        self._export_busy = False
        self._last_error_seen = ""
        self._build_widgets()
        self.layout = self._build_layout()
        # a background callback: panel's busy accounting around every run of a periodic
        # callback sets the busy indicator of every open tab (N tabs: 8 N² model updates a
        # second, a third of the page server's loop with seven tabs); the refresh is not
        # work that the user waits for
        from panel.io.callbacks import PeriodicCallback

        self._refresher = PeriodicCallback(callback=self._refresh, period=REFRESH_MS,
                                           background=True)
        self._refresher.start()
        # where pn.state.add_periodic_callback keeps it: stopped when the session goes
        pn.state._periodic.setdefault(pn.state.curdoc, []).append(self._refresher)
        self._refresh()

    # ================================================================== widgets
    def _build_widgets(self):
        pn = self.pn
        from solver import presets

        names = list(presets.available())
        cur = self.c.status()["preset"]
        if cur not in names:
            names.append(cur)
        # one step: choosing a preset loads it (its default values, from t = 0)
        self.preset_select = pn.widgets.Select(label="Preset", options=names, value=cur,
                                               sizing_mode="stretch_width",
                                               css_classes=["wb-preset"])
        self.preset_select.param.watch(self._on_load, "value")
        self.preset_info = pn.pane.Markdown("", styles={"font-size": "13px", "color": "#555"},
                                            sizing_mode="stretch_width", margin=(0, 10))
        self.preset_doc = pn.pane.Markdown("", styles={"font-size": "12px"},
                                           sizing_mode="stretch_width")
        self.about = pn.Card(self.preset_doc, title="About this preset", collapsed=True,
                             sizing_mode="stretch_width", margin=(4, 4),
                             header_background="#eef3f8")
        b = dict(sizing_mode="stretch_width", margin=(4, 3))
        self.run_button = pn.widgets.Button(label="▶ Run", color="success", **b)
        self.pause_button = pn.widgets.Button(label="❚❚ Pause", color="warning", **b)
        self.step_button = pn.widgets.Button(label="▶❚ Step", color="primary", **b)
        self.reset_button = pn.widgets.Button(label="⟲ Reset", color="danger", **b)
        self.run_button.on_click(lambda e: self._command(self.c.run))
        self.pause_button.on_click(lambda e: self._command(self.c.pause))
        self.step_button.on_click(lambda e: self._command(self.c.step))
        self.reset_button.on_click(self._on_reset)
        self.edit_message = pn.pane.HTML("", sizing_mode="stretch_width", css_classes=["wb-edit-message"], stylesheets=[CSS],
                                         margin=(0, 10))
        self.pending_box = pn.pane.HTML("", sizing_mode="stretch_width", stylesheets=[CSS], margin=(0, 10))
        self.apply_button = pn.widgets.Button(label="Apply & reset", color="primary",
                                              visible=False, sizing_mode="stretch_width")
        self.discard_button = pn.widgets.Button(label="Discard", color="light",
                                                visible=False, width=90)
        self.apply_button.on_click(self._on_reset)
        self.discard_button.on_click(self._on_discard)
        self.params_column = pn.Column(sizing_mode="stretch_width")
        self._build_param_widgets()
        # ---- view controls
        fields = self.v.fields()
        st = self.v.settings
        self.field_select = pn.widgets.Select(
            label="Colour by", options={FIELD_INFO[f][0]: f for f in fields}, value=st["field"],
            width=190)
        self.cmap_select = pn.widgets.Select(label="Colour map", options=list(COLORMAPS),
                                             value=st["cmap"], width=120)
        self.range_toggle = pn.widgets.RadioButtonGroup(label="Range",
                                                        options=["auto", "whole run", "fixed"],
                                                        value=st["range"], color="light",
                                                        width=220)
        self.vmin_input = pn.widgets.FloatInput(label="min", value=0.0, width=110, disabled=True)
        self.vmax_input = pn.widgets.FloatInput(label="max", value=1.0, width=110, disabled=True)
        self.size_slider = pn.widgets.FloatSlider(label="Point size (× spacing)", start=0.2,
                                                  end=2.5, step=0.05, value=st["point_scale"],
                                                  width=190)
        self.config_toggle = pn.widgets.RadioButtonGroup(
            label="Configuration", options={"current": "current", "reference": "reference"},
            value=st["configuration"], color="light", width=190)
        # the whole body of a quarter / half model: its images across the symmetry planes
        self.mirror_toggle = pn.widgets.Checkbox(
            label="mirror across symmetry planes", value=st["mirror"], width=230,
            css_classes=["wb-mirror"])
        self.camera_buttons = [pn.widgets.Button(label=n, color="light", width=60, margin=(2, 2))
                               for n in CAMERAS]
        for btn in self.camera_buttons:
            btn.on_click(lambda e, n=btn.label: self.v.set(camera=n))
        self.field_select.param.watch(self._on_view, "value")
        self.cmap_select.param.watch(self._on_view, "value")
        self.range_toggle.param.watch(self._on_view, "value")
        self.vmin_input.param.watch(self._on_view, "value")
        self.vmax_input.param.watch(self._on_view, "value")
        self.size_slider.param.watch(self._on_view, "value_throttled")
        self.config_toggle.param.watch(self._on_view, "value")
        self.mirror_toggle.param.watch(self._on_view, "value")
        self._build_timeline()
        # the colour bar lies over the 3-D view (screen recordings keep it)
        self.colorbar = pn.pane.HTML("", width=300, stylesheets=[CSS], css_classes=["wb-colorbar"],
                                     styles={"position": "absolute", "left": "16px",
                                             "bottom": "18px", "z-index": "5",
                                             "background": "rgba(255,255,255,0.88)",
                                             "padding": "4px 8px", "border-radius": "6px"})
        self.shot_button = pn.widgets.Button(label="Screenshot (PNG)", color="light", width=150,
                                             description="save the 3-D view with its colour bar "
                                                         "as a PNG (download link under Export)")
        self.shot_button.on_click(self._on_screenshot)
        self.record_button = pn.widgets.Button(
            label="Record replay (PNGs)", color="light", width=190,
            description="replay the timeline (at most 60 frames, evenly chosen) into numbered "
                        "PNGs with the colour bar, zipped (download link under Export)")
        self.record_button.on_click(self._on_record)
        # the status line stays in sight while the page scrolls to the plots
        self.status = pn.pane.HTML("", sizing_mode="stretch_width", stylesheets=[CSS],
                                   css_classes=["wb-status-pane"],
                                   styles={"position": "sticky", "top": "0", "z-index": "20",
                                           "background": "white"})
        self.view_frame = pn.pane.HTML(self._iframe_html(), sizing_mode="stretch_width", height=560,
                                       margin=(0, 5))
        # ---- plots
        self._build_plots()
        # ---- export
        self.export_nc = pn.widgets.Button(label="⤓ Export netCDF", color="primary", width=170)
        self.export_vtk = pn.widgets.Button(label="⤓ Export ParaView", color="primary", width=170)
        self.export_nc.on_click(lambda e: self._on_export(netcdf=True, vtk=False))
        self.export_vtk.on_click(lambda e: self._on_export(netcdf=False, vtk=True))
        self.export_out = pn.pane.HTML("<span style='color:#666'>Exports the frames recorded so far "
                                       "(and the current state) into "
                                       f"<code>{html.escape(str(self.c.export_dir.resolve()))}</code>."
                                       "</span>", sizing_mode="stretch_width",
                                       css_classes=["wb-export"], stylesheets=[CSS])

    def _build_timeline(self):
        """The timeline under the view: replay slider, frame by frame, play, live, loop,
        playback speed and *continue to*."""
        pn = self.pn
        self.tl_slider = pn.widgets.IntSlider(label="Timeline frame", start=0, end=1, value=0,
                                              sizing_mode="stretch_width",
                                              css_classes=["wb-timeline-slider"])
        self.tl_slider.param.watch(self._on_scrub, "value_throttled")
        b = dict(width=46, margin=(2, 2), color="light")
        self.tl_first = pn.widgets.Button(label="|◀◀", description="first frame", **b)
        self.tl_prev = pn.widgets.Button(label="◀|", description="one frame back", **b)
        self.tl_play = pn.widgets.Button(label="▶ replay", description="play the recorded frames",
                                         width=90, margin=(2, 2), color="light")
        self.tl_next = pn.widgets.Button(label="|▶", description="one frame on", **b)
        self.tl_last = pn.widgets.Button(label="▶▶|", description="last frame", **b)
        self.tl_live = pn.widgets.Button(label="● live", description="back to the live state",
                                         width=70, margin=(2, 2), color="light")
        self.tl_first.on_click(lambda e: self._command(lambda: self.c.replay(0)))
        self.tl_last.on_click(lambda e: self._command(lambda: self.c.replay(-1)))
        self.tl_prev.on_click(lambda e: self._command(lambda: self.c.replay_step(-1)))
        self.tl_next.on_click(lambda e: self._command(lambda: self.c.replay_step(1)))
        self.tl_live.on_click(lambda e: self._command(self.c.live))
        self.tl_play.on_click(self._on_play_replay)
        self.tl_loop = pn.widgets.Checkbox(label="loop", value=False, width=60, margin=(8, 6))
        self.tl_loop.param.watch(lambda e: self._command(lambda: self.c.set_loop(e.new)), "value")
        self.tl_speed = pn.widgets.TextInput(
            label="speed (× real time)", value="", placeholder="full speed", width=150,
            description="simulated seconds per second: 1 = real time, 1e-5 shows 10 µs in "
                        "a second; empty: as fast as the machine goes (paces the run and the "
                        "replay)", css_classes=["wb-speed"])
        self.tl_speed.param.watch(self._on_speed, "value")
        self.tl_continue = pn.widgets.TextInput(label="continue to t_end [s]", value="", width=150,
                                                placeholder="a later time",
                                                css_classes=["wb-continue"])
        self.tl_continue_button = pn.widgets.Button(label="continue", width=90, margin=(22, 2, 2, 2),
                                                    color="primary")
        self.tl_continue_button.on_click(self._on_continue)
        self.tl_label = pn.pane.HTML("", css_classes=["wb-timeline-label"], stylesheets=[CSS],
                                     margin=(8, 6))
        self.timeline = pn.Column(
            pn.Row(self.tl_first, self.tl_prev, self.tl_play, self.tl_next, self.tl_last,
                   self.tl_live, self.tl_loop, self.tl_label, sizing_mode="stretch_width"),
            self.tl_slider,
            pn.Row(self.tl_speed, self.tl_continue, self.tl_continue_button),
            sizing_mode="stretch_width", margin=(0, 5))

    def _on_scrub(self, event):
        if event.new is not None:
            self._command(lambda: self.c.replay(int(event.new)))

    def _on_play_replay(self, event=None):
        r = self.c.status().get("replay")
        self._command(lambda: self.c.play_replay(not (r and r["playing"])))

    def _on_speed(self, event):
        text = (event.new or "").strip()
        try:
            self.c.set_speed(None if text in ("", "none") else _parse_float("speed", text))
            self._say(f"playback speed {text} × real time" if text else "full speed")
        except EditRefused as e:
            self._say(e.cli_line, error=True)

    def _on_continue(self, event=None):
        text = (self.tl_continue.value or "").strip()
        fut = None
        try:
            fut = self.c.continue_to(text)
        except EditRefused as e:
            self._say(e.cli_line, error=True)
            return

        def done(f):
            try:
                r = f.result()
                self._pending_say = (f"t_end = {_fmt(r['t_end'])} s: Run goes on from here", False,
                                     None)
            except EditRefused as e:
                self._pending_say = (e.cli_line, True, None)

        fut.add_done_callback(done)

    def _update_timeline(self, s):
        n = s["timeline_frames"]
        r = s.get("replay")
        end = max(n - 1, 1)
        if self.tl_slider.end != end:
            self.tl_slider.end = end
        k = r["index"] if r else n - 1
        if self.tl_slider.value != k:
            self.tl_slider.value = max(min(k, end), 0)
        self.tl_play.label = "❚❚ replay" if r and r["playing"] else "▶ replay"
        if self.tl_loop.value != s["loop"]:
            self.tl_loop.value = s["loop"]
        if r:
            text = (f'<b class="wb-replay" data-index="{r["index"]}" data-time="{r["time"]!r}">'
                    f'replay frame {r["index"]} / {n - 1}</b>, t = {_num(r["time"], "s")}, '
                    f'step {r["step"]}')
        else:
            text = f'<span class="wb-live">live</span> ({n} frames to replay)'
        self.tl_label.object = text

    def _iframe_html(self) -> str:
        host = self.wb.host
        try:
            req = self.pn.state.curdoc.session_context.request
            h = req.headers.get("Host", "")
            if h:
                host = h.rsplit(":", 1)[0] if not h.endswith("]") else h
        except Exception:  # noqa: BLE001
            pass
        if host in ("0.0.0.0", ""):
            host = "127.0.0.1"
        url = f"http://{host}:{self.v.port}/"
        return (f'<iframe id="viser-view" src="{html.escape(url)}" title="3-D view" '
                'style="width:100%;height:550px;border:1px solid #dfe3e8;border-radius:8px;" '
                'allow="fullscreen"></iframe>')

    def _param_widget(self, d: dict):
        from app.labels import PRETTY, display_unit, label

        pn = self.pn
        disp, exp = (display_unit(d["unit"], d["default"]) if d["kind"] == "float"
                     else (PRETTY.get(d["unit"], d["unit"]), 0))
        self._exp[d["name"]] = exp
        unit = f" [{disp}]" if disp else ""
        live = " ⚡" if d["live"] else ""
        text_label = f"{label(d['name'])}{unit}{live}"
        when = ("live: applies at once, between two steps" if d["live"]
                else "applies on Apply & reset")
        si = f", stored in {d['unit']}" if d["unit"] and exp else ""
        tip = f"{d['name']}{si}: {d['help']}. Allowed: {d['allowed']}. ({when})"
        value = d["pending"] if d["is_pending"] else d["value"]
        common = dict(label=text_label, description=tip, sizing_mode="stretch_width", margin=(2, 10),
                      css_classes=["wb-param", "wb-param-" + d["name"].replace(".", "-")])
        if d["kind"] == "bool":
            w = pn.widgets.Checkbox(value=bool(value), **{k: v for k, v in common.items()
                                                          if k != "description"})
            w.param.watch(lambda e, n=d["name"]: self._on_edit(n, e.new), "value")
            text = _fmt(bool(value))
        elif d["kind"] == "choice":
            opts = [str(c) for c in d["choices"]]
            w = pn.widgets.Select(options=opts, value=str(value), **common)
            w.param.watch(lambda e, n=d["name"]: self._on_edit(n, e.new), "value")
            text = str(value)
        else:
            text = self._text_of(d, value)
            w = pn.widgets.TextInput(value=text, placeholder=d["allowed"], **common)
            w.param.watch(lambda e, n=d["name"]: self._on_edit(n, e.new), "value")
        self._synced[d["name"]] = text
        w._wb_classes = list(common["css_classes"])
        return w

    def _build_param_widgets(self):
        pn = self.pn
        self._widgets.clear()
        self._synced.clear()
        self._notes.clear()
        groups: dict[str, list] = {g: [] for g, _ in GROUPS}
        specs = self.c.param_specs()
        self._form_preset = specs[0]["preset"] if specs else self.c.preset.name
        for d in specs:
            w = self._param_widget(d)
            note = pn.pane.HTML("", sizing_mode="stretch_width", margin=(0, 12), stylesheets=[CSS],
                                css_classes=["wb-field-note",
                                             "wb-note-" + d["name"].replace(".", "-")])
            self._widgets[d["name"]] = w
            self._notes[d["name"]] = note
            self._rows[d["name"]] = row = pn.Column(w, note, sizing_mode="stretch_width", margin=0)
            groups[_group_of(d["name"])].append(row)
        self._update_applies(specs)
        cards = []
        for g, _ in GROUPS:
            if groups[g]:
                cards.append(pn.Card(*groups[g], title=g, collapsed=g == "Stabilisation",
                                     sizing_mode="stretch_width", margin=(4, 4),
                                     header_background="#eef3f8"))
        self.params_column.objects = cards
        self._preset = self._form_preset
        self.preset_info.object = html.escape(self.c.preset.description)
        doc = self.c.preset.doc.split("\n", 1)
        body = doc[1].strip() if len(doc) > 1 else ""
        self.preset_doc.object = "\n\n".join(" ".join(par.split()) for par in body.split("\n\n"))

    def _build_plots(self):
        pn = self.pn

        self.plots = pn.GridBox(ncols=3, sizing_mode="stretch_width")
        self._plot_key = None
        # the figures come with the first refresh (`_update_history`, at the end of the
        # constructor): made here too, they were made twice for every new tab

    def _make_plots(self):
        """The figures of the scene now built: energies, Δt, one per probe family (its own
        axis and unit), crack length and tip speed against c_R where the scene has fracture.
        Made anew for every scene (no legend entries of an earlier preset stay)."""
        from bokeh.models import ColumnDataSource
        from bokeh.palettes import Category10_10 as C

        info = self.c.scene_info
        s = self.c.status()
        self._plot_units = units = plot_units(s["t_end"], info, self.c.probe_units)
        self.source = ColumnDataSource(self._empty_history())
        tu = units["time"][0]
        fig = self._figure
        e_unit = "J" if (info is None or info.dim == 3) else "J/m"
        fe = fig(f"Energies [{e_unit}]", e_unit, tu)
        lines = [("kinetic_energy", "kinetic K"), ("strain_energy", "strain W_e"),
                 ("external_work", "external work W_ext")]
        fields = info.fields if info is not None else ()
        if "plastic_strain" in fields:
            lines.append(("plastic_work", "plastic work W_p"))
        if "crack" in fields:
            lines.append(("fracture_dissipation", "fracture D_frac"))
        lines.append(("numerical_dissipation", "numerical = E₀ + W_ext − K − W_e"
                      + (" − W_p" if "plastic_strain" in fields else "")
                      + (" − D_frac" if "crack" in fields else "")))
        for i, (col, label) in enumerate(lines):
            fe.line("t_plot", col, source=self.source, legend_label=label, line_width=2,
                    color=C[i], line_dash="dashed" if col in ("external_work",
                                                              "numerical_dissipation") else "solid")
        _legend_below(fe)
        fe.legend[0].ncols = 2
        fe.height = 280
        figs = [fe]
        du = units["dt"]
        fd = fig(f"Time step Δt [{du[0]}]", du[0], tu)
        fd.line("t_plot", "dt_plot", source=self.source, line_width=2, color=C[4])
        figs.append(fd)
        for label, unit, _scale, names in units["families"].values():
            fp = fig(f"{label} [{unit}]" if unit else label, unit, tu)
            for i, p in enumerate(names):
                fp.line("t_plot", f"plot_probe_{p}", source=self.source, legend_label=p,
                        line_width=2, color=C[(i + 6) % 10])
            from app.expected import add_expected_bands  # the expected ranges (owner: F)

            add_expected_bands(fp, names, self.c.expected, _scale, unit,
                               [C[(i + 6) % 10] for i in range(len(names))],
                               self.c.expected_attributes)
            _legend_below(fp)
            figs.append(fp)
        if "crack" in fields:
            lu = units["crack_length"]
            fl = fig(f"Crack length [{lu[0]}]", lu[0], tu)
            fl.line("t_plot", "plot_crack_length", source=self.source, line_width=2, color=C[3],
                    legend_label="crack length")
            _legend_below(fl)
            fv = fig("Crack-tip speed [m/s]", "m/s", tu)
            fv.line("t_plot", "tip_speed", source=self.source, line_width=2, color=C[3],
                    legend_label="tip speed")
            fv.line("t_plot", "c_R", source=self.source, line_width=2, color="black",
                    line_dash="dashed", legend_label="Rayleigh speed c_R")
            _legend_below(fv)
            figs += [fl, fv]
        self.plots.objects = [self.pn.pane.Bokeh(f, sizing_mode="stretch_width") for f in figs]

    def _figure(self, title, unit, time_unit):
        from bokeh.models import PrintfTickFormatter
        from bokeh.plotting import figure

        f = figure(title=title, height=240, sizing_mode="stretch_width",
                   x_axis_label=f"t [{time_unit}]", y_axis_label=unit or None,
                   tools="pan,wheel_zoom,box_zoom,reset,save", toolbar_location="above")
        # short tick labels (no "6.000e−58.000e−5"): times are in µs / ms / s already
        f.xaxis.formatter = PrintfTickFormatter(format="%.4g")
        f.yaxis.formatter = PrintfTickFormatter(format="%.3g")
        return f

    def _to_plot(self, cols: dict) -> dict:
        """History columns plus those in display units (``t_plot``, ``dt_plot``,
        ``plot_probe_*``, ``plot_crack_length``)."""
        u = self._plot_units
        out = dict(cols)
        ts, ds = u["time"][1], u["dt"][1]
        out["t_plot"] = [t * ts for t in cols["time"]]
        out["dt_plot"] = [d * ds for d in cols["dt"]]
        for _label, _unit, scale, names in u["families"].values():
            for p in names:
                out[f"plot_probe_{p}"] = [v * scale for v in cols.get(f"probe_{p}", [])]
        cl = u["crack_length"][1]
        out["plot_crack_length"] = [v * cl for v in cols.get("crack_length", [])]
        return out

    def _build_layout(self):
        pn = self.pn
        view_controls = pn.Column(
            pn.pane.Markdown("**View**", margin=(0, 5)),
            self.field_select, self.cmap_select,
            pn.Row(self.range_toggle, margin=(0, 5)),
            pn.Row(self.vmin_input, self.vmax_input),
            self.size_slider,
            pn.pane.Markdown("Configuration", margin=(0, 10), styles={"font-size": "13px"}),
            self.config_toggle,
            self.mirror_toggle,
            pn.pane.Markdown("Camera", margin=(0, 10), styles={"font-size": "13px"}),
            pn.Row(*self.camera_buttons, margin=(0, 5)),
            pn.layout.Divider(),
            self.shot_button,
            self.record_button,
            width=240, margin=(0, 5))
        sidebar = [
            self.preset_select, self.preset_info, self.about,
            pn.Row(self.run_button, self.pause_button, sizing_mode="stretch_width"),
            pn.Row(self.step_button, self.reset_button, sizing_mode="stretch_width"),
            self.edit_message,
            self.pending_box,
            pn.Row(self.apply_button, self.discard_button, sizing_mode="stretch_width"),
            pn.pane.Markdown("**Parameters** — ⚡ applies live; hover a label for its help.",
                             margin=(4, 10), styles={"font-size": "13px"}),
            self.params_column,
        ]
        main = [
            self.status,
            pn.Row(pn.Column(pn.Column(self.view_frame, self.colorbar, sizing_mode="stretch_width",
                                       styles={"position": "relative"}, margin=0),
                             self.timeline, sizing_mode="stretch_width"),
                   view_controls, sizing_mode="stretch_width"),
            self.plots,
            pn.Card(pn.Row(self.export_nc, self.export_vtk), self.export_out,
                    title="Export", sizing_mode="stretch_width", header_background="#eef3f8"),
        ]
        tpl = pn.template.FastListTemplate(
            title="solidsph workbench", sidebar=sidebar, main=main, accent=ACCENT,
            design=_offline_design(),
            header_background=ACCENT, sidebar_width=330, main_layout=None,
            raw_css=[CSS], theme_toggle=False, font=FONT,
            font_url="data:text/css,/*no-web-font*/")
        return tpl

    # ================================================================== callbacks
    #: seconds a message stays (an error longer: it has to be read)
    MESSAGE_S = {False: 8.0, True: 20.0}

    def _say(self, text: str, error: bool = False, field: str | None = None):
        """A message in the sidebar, or beside the field ``field``; it goes after
        `MESSAGE_S` seconds (or when the next one comes)."""
        cls = "wb-msg-error" if error else "wb-msg-info"
        pane = self._notes.get(field) if field is not None else self.edit_message
        if pane is None:
            pane, field = self.edit_message, None
        pane.object = f'<div class="{cls}">{html.escape(text)}</div>' if text else ""
        self._expiry[field or ""] = time.monotonic() + self.MESSAGE_S[error]

    def _expire_messages(self):
        now = time.monotonic()
        for key, when in list(self._expiry.items()):
            if now < when:
                continue
            del self._expiry[key]
            pane = self._notes.get(key) if key else self.edit_message
            if pane is not None:
                pane.object = ""
            w = self._widgets.get(key)
            if w is not None:
                self._mark(key, False)

    def _mark(self, name: str, refused: bool):
        """Show the field ``name`` as refused (red) or not."""
        w = self._widgets.get(name)
        if w is None:
            return
        classes = list(w._wb_classes) + (["wb-refused"] if refused else [])
        if list(w.css_classes) != classes:
            w.css_classes = classes

    def _refuse(self, name: str, message: str):
        """A refused edit: the field is marked, the message stands beside it and the field
        goes back to the value in use (or the one pending for a rebuild)."""
        self._sync_widgets(force=True, only=name)
        self._mark(name, True)
        self._say(message, error=True, field=name)

    def _command(self, fn):
        try:
            fn()  # the last edit message stays until the next one
        except EditRefused as e:
            self._say(e.cli_line, error=True)

    def _on_edit(self, name: str, value):
        text = value if isinstance(value, str) else _fmt(value)
        if self._synced.get(name) == text:
            return  # a refresh from the controller, not the user
        if self._form_preset != self.c.preset.name:
            return  # a form left over from the preset before a switch: rebuilt at the refresh
        from app.labels import from_display

        si = from_display(value, self._exp.get(name, 0)) if isinstance(value, str) else value
        try:
            r = self.c.set_param(name, si, preset=self._form_preset)
        except EditRefused as e:
            self._refuse(name, e.cli_line)
            return
        self._mark(name, False)
        self._synced[name] = _fmt(r["value"]) if not isinstance(value, str) or \
            self._widgets[name].__class__.__name__ != "TextInput" else text
        if r["live"]:
            fut = r["future"]

            def done(f, name=name, v=r["value"]):  # in the worker thread: report at the refresh
                try:
                    res = f.result()
                    extra = (f"; c_p {_num(res['c_p'], 'm/s')}" if "material" in res["changed"]
                             else "")
                    self._pending_say = (f"applied at step {res['step']} "
                                         f"(t = {_num(res['time'], 's')}){extra}", False, name)
                except EditRefused as e:
                    self._refusals.append((name, e.cli_line))

            fut.add_done_callback(done)
            self._say("applying between two steps…", field=name)
        else:
            self._say("pending: it applies on Apply & reset.", field=name)

    def _on_reset(self, event=None):
        try:
            fut = self.c.reset()
        except EditRefused as e:
            self._say(e.cli_line, error=True)
            return
        self._say("rebuilding…")

        def done(f):  # the "rebuilding…" line never outlives the rebuild
            try:
                r = f.result()
                self._pending_say = (f"rebuilt: {r['particles']} particles from t = 0"
                                     + ("; running" if r["state"] == "running" else ""), False, None)
            except Exception as e:  # noqa: BLE001
                self._pending_say = (e.cli_line if isinstance(e, EditRefused) else
                                     f"rebuild failed: {type(e).__name__}: {e}", True, None)

        fut.add_done_callback(done)

    def _on_discard(self, event=None):
        self.c.discard_pending()
        self._sync_widgets(force=True)
        self._say("pending edits discarded")

    def _on_load(self, event=None):
        name = self.preset_select.value
        if name == self.c.preset.name:
            return  # the refresh showing the run's preset (another tab chose it)
        from app.demo import demo_overrides

        try:
            self.c.load_preset(name, demo_overrides(name) if self.wb.demo else None)
            self._say(f"loading preset {name}…")
        except EditRefused as e:
            self._say(e.cli_line, error=True)

    def _on_view(self, event):
        try:
            w = event.obj
            if w is self.field_select:
                self.v.set(field=event.new)
                self.cmap_select.value = self.v.settings["cmap"]
            elif w is self.cmap_select:
                self.v.set(cmap=event.new)
            elif w is self.range_toggle:
                fixed = event.new == "fixed"
                if fixed:  # start from the current automatic range
                    cb = self.v.colorbar()
                    if cb:
                        self.vmin_input.value = float(f"{cb['vmin']:.4g}")
                        self.vmax_input.value = float(f"{cb['vmax']:.4g}")
                self.vmin_input.disabled = self.vmax_input.disabled = not fixed
                self.v.set(range=event.new, vmin=self.vmin_input.value, vmax=self.vmax_input.value)
            elif w in (self.vmin_input, self.vmax_input):
                if event.new is not None:
                    self.v.set(vmin=self.vmin_input.value or 0.0, vmax=self.vmax_input.value or 0.0)
            elif w is self.size_slider:
                self.v.set(point_scale=event.new)
            elif w is self.config_toggle:
                self.v.set(configuration=event.new)
            elif w is self.mirror_toggle:
                self.v.set(mirror=bool(event.new))
        except (ValueError, KeyError) as e:
            self._say(str(e), error=True)

    def _in_background(self, what: str, work):
        """Run ``work()`` (it returns the result to show under Export) off the page's
        thread, one at a time; a failure is shown with the CLI's message or its type."""
        if self._export_busy:
            return
        self._export_busy = True
        self.export_out.object = f"<span>{html.escape(what)}…</span>"

        def run():
            try:
                self._export_result = {"ok": True, **work()}
            except EditRefused as e:
                self._export_result = {"ok": False, "error": e.cli_line}
            except Exception as e:  # noqa: BLE001
                self._export_result = {"ok": False,
                                       "error": f"{what} failed: {type(e).__name__}: {e}"}
            finally:
                self._export_busy = False

        threading.Thread(target=run, name=f"solidsph-{what}", daemon=True).start()

    def _on_screenshot(self, event=None):
        def shot():
            from app.controller import _stamp

            d = self.c.export_dir
            d.mkdir(parents=True, exist_ok=True)
            path = (d / f"{self.c.preset.name}-{_stamp()}-view.png").resolve()
            self.v.screenshot(path)
            return {"png": str(path), "frames": 1}

        self._in_background("screenshot", shot)

    #: most frames a recording takes from the timeline
    RECORD_FRAMES = 60

    def _on_record(self, event=None):
        def record():
            import zipfile

            from app.controller import _stamp

            n = self.c.status()["timeline_frames"]
            if n < 2:
                raise EditRefused("nothing to record yet: the timeline has fewer than 2 frames")
            ks = sorted({round(i * (n - 1) / (min(n, self.RECORD_FRAMES) - 1))
                         for i in range(min(n, self.RECORD_FRAMES))})
            base = f"{self.c.preset.name}-{_stamp()}-replay"
            d = (self.c.export_dir / base).resolve()
            d.mkdir(parents=True, exist_ok=True)
            paths = []
            for i, k in enumerate(ks):
                fr = self.c.replay(k).result(30)
                end = time.monotonic() + 30
                while time.monotonic() < end:  # the view has drawn frame k
                    f = self.v._frame
                    if f is not None and f.replay == k and self.v.colorbar().get("step") == fr["step"]:
                        break
                    time.sleep(0.02)
                paths.append(self.v.screenshot(d / f"{base}-{i:04d}.png"))
            zpath = d.with_suffix(".zip")
            with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as z:
                for p in paths:
                    z.write(p, arcname=f"{base}/{Path(p).name}")
            from app.video import write_video  # the same frames as an MP4 (owner: F)

            mp4, why = write_video(paths, d.with_suffix(".mp4"))
            return {"recording": str(zpath), "frames": len(paths),
                    **({"video": str(mp4)} if mp4 else {"video_note": why})}

        self._in_background("recording", record)

    def _on_export(self, netcdf: bool, vtk: bool):
        self._in_background("export", lambda: self.c.export(netcdf=netcdf, vtk=vtk))

    # ================================================================== refresh
    _pending_say: tuple[str, bool, str | None] | None = None

    def _refresh(self):
        s = self.c.status()
        if self.c.preset.name != self._form_preset:
            self._build_param_widgets()
            self.preset_select.value = self._form_preset
        if s["generation"] != self._gen:
            self._gen = s["generation"]
            self._sync_widgets(force=True)
            fields = self.v.fields()
            self.field_select.options = {FIELD_INFO[f][0]: f for f in fields}
        else:
            self._sync_widgets()
        self._update_status(s)
        self._update_timeline(s)
        self._update_history()
        self._update_colorbar()
        self._update_pending(s)
        if self._pending_say is not None:
            text, err, field = self._pending_say
            self._pending_say = None
            self._say(text, error=err, field=field)
        while self._refusals:
            self._refuse(*self._refusals.pop(0))
        self._expire_messages()
        if s["last_error"] and s["last_error"] != self._last_error_seen:
            self._last_error_seen = s["last_error"]
            self._say(s["last_error"], error=True)
        if self._export_result is not None:
            self._show_export(self._export_result)
            self._export_result = None

    def _text_of(self, d, v) -> str:
        """A value as its field shows it (floats in the field's display unit)."""
        from app.labels import to_display

        if d["kind"] == "choice":
            return str(v)
        if d["kind"] == "float":
            return to_display(v, self._exp.get(d["name"], 0))
        return _fmt(v)

    def _update_applies(self, specs):
        """Show only the parameters that apply: a model's own constants for that model (the
        one in use, or the one pending for a rebuild)."""
        from solver.materials.registry import models

        own = {p.name: m.name for m in models() for p in m.params + m.opt_in}
        chosen = {}
        for d in specs:
            if d["name"].endswith(".model") or d["name"] == "model":
                chosen[d["name"][:-len("model")]] = d["pending"] if d["is_pending"] else d["value"]
        for d in specs:
            prefix, _, short = d["name"].rpartition(".")
            model = chosen.get(prefix + "." if prefix else "")
            row = self._rows.get(d["name"])
            if row is None or model is None or short not in own:
                continue
            want = own[short] == model
            if row.visible != want:
                row.visible = want

    def _sync_widgets(self, force=False, only=None):
        """Show the controller's values (other tabs' edits too) where the user has not
        typed something else (``only``: that field alone)."""
        specs = self.c.param_specs()
        if specs and specs[0]["preset"] != self._form_preset:
            return  # the preset has changed: the form is rebuilt at the next refresh
        self._update_applies(specs)
        for d in specs:
            w = self._widgets.get(d["name"])
            if w is None or (only is not None and d["name"] != only):
                continue
            v = d["pending"] if d["is_pending"] else d["value"]
            text = self._text_of(d, v)
            cur = w.value if isinstance(w.value, str) else _fmt(w.value)
            if cur == text:
                self._synced[d["name"]] = text
                continue
            if force or cur == self._synced.get(d["name"]):
                self._synced[d["name"]] = text
                w.value = bool(v) if d["kind"] == "bool" else text

    def _update_status(self, s):
        colour = STATE_COLOURS.get(s["state"], "#555")
        state = s["state"] + (" — compiling kernels" if s["compiling"] and s["state"] != "compiling"
                              else "")
        if s["state"] == "compiling":
            state = "compiling kernels"
        frac = min(1.0, s["t"] / s["t_end"]) if s["t_end"] > 0 else 0.0
        bal = s["ballistic"]
        bal_html = (f'<span class="wb-ok" title="{html.escape(bal["text"])}">✓ energy</span>'
                    if bal["ok"] else
                    f'<span class="wb-bad" title="{html.escape(bal["text"])}">⚠ energy check failed</span>')
        msg = f'<span style="color:#555">{html.escape(s["message"])}</span>' if s["message"] else ""
        self.status.object = (
            '<div class="wb-status">'
            f'<span class="wb-badge wb-state" data-state="{s["state"]}" style="background:{colour}">'
            f'{html.escape(state)}</span>'
            f'<span>t = <b class="wb-time">{_num(s["t"], "s")}</b> / {_num(s["t_end"], "s")} '
            f'<span class="wb-progress"><div style="width:{100 * frac:.1f}%"></div></span></span>'
            f'<span>step <b class="wb-step">{s["step"]}</b></span>'
            f'<span>Δt = <b class="wb-dt">{_num(s["dt"], "s")}</b></span>'
            f'<span title="P-wave speed at F = I (shear: {_num(s["c_s"], "m/s")})">c<sub>p</sub> = '
            f'<b class="wb-cp" data-value="{s["c_p"]!r}">{_num(s["c_p"], "m/s")}</b></span>'
            f'<span><b class="wb-rate">{s["steps_per_s"]:.0f}</b> steps/s</span>'
            f'{_remaining(s)}'
            f'<span><b class="wb-particles">{s["particles"]}</b> particles</span>'
            f'<span>frames {s["frames_recorded"]}/{s["frames_planned"]}</span>'
            f'{bal_html}{msg}</div>')

    def _empty_history(self):
        return self._to_plot({c: [] for c in self.c.history.columns})

    def _update_history(self):
        h = self.c.history
        key = (h.generation, self.c.status()["t_end"])
        if key != self._hist_gen:  # a new scene, or t_end moved (the time unit may change)
            self._hist_gen = key
            self._hist_index = 0
            self._make_plots()
        new = self._to_plot(h.since(self._hist_index))
        n = len(new["time"])
        if n:
            if set(new) != set(self.source.data):
                self.source.data = self._to_plot(h.since(0))
            else:
                self.source.stream(new)
            self._hist_index += n

    def _update_colorbar(self):
        cb = self.v.colorbar()
        if not cb:
            return
        unit = f" [{cb['unit']}]" if cb["unit"] not in ("", "1") else ""
        mid = 0.5 * (cb["vmin"] + cb["vmax"])
        self.colorbar.object = (
            f'<div class="wb-cbar"><div><b>{html.escape(cb["label"])}</b>{html.escape(unit)}'
            f' <span style="color:#777">({cb["range"]})</span></div>'
            f'<div class="bar" style="background:{cb["gradient"]}"></div>'
            f'<div class="ticks"><span>{_tick(cb["vmin"])}</span><span>{_tick(mid)}</span>'
            f'<span>{_tick(cb["vmax"])}</span></div></div>')

    def _update_pending(self, s):
        pend = s["pending"]
        if pend:
            items = ", ".join(f"<code>{html.escape(k)} = {html.escape(_fmt(v))}</code>"
                              for k, v in pend.items())
            self.pending_box.object = (f'<div class="wb-pending">Pending (needs a rebuild): '
                                       f'{items}</div>')
        else:
            self.pending_box.object = ""
        self.apply_button.visible = self.discard_button.visible = bool(pend)

    def _show_export(self, r):
        if not r["ok"]:
            self.export_out.object = f'<div class="wb-msg-error">{html.escape(r["error"])}</div>'
            return
        root = self.c.export_dir.resolve()
        rows = []
        for key, label in (("png", "view (PNG)"), ("recording", "replay as PNGs (.zip)"),
                           ("video", "replay as video (.mp4)"),
                           ("netcdf", "netCDF result set"),
                           ("vtk_zip", "ParaView series (.zip)"),
                           ("pvd", "ParaView collection (.pvd) on the server")):
            if key not in r:
                continue
            p = Path(r[key])
            link = ""
            try:
                rel = p.relative_to(root)
                if key != "pvd":
                    link = (f'<a class="wb-download wb-download-{key}" href="/exports/{html.escape(rel.as_posix())}" '
                            f'download="{html.escape(p.name)}">download</a> ')
            except ValueError:
                pass
            rows.append(f"<li>{label}: {link}<code class='wb-path-{key}'>{html.escape(str(p))}</code></li>")
        what = "saved" if "png" in r else f"{r['frames']} frames exported"
        if "recording" in r:
            note = r.get("video_note")
            what = f"{r['frames']} frames recorded" + (
                f" (<span class='wb-video-note'>{html.escape(note)}</span>)" if note else "")
        self.export_out.object = f"<div>{what}:<ul>{''.join(rows)}</ul></div>"


#: probe families: unit -> (title, display unit, factor from the SI value)
FAMILIES = {"m": ("Lengths", "m", 1.0), "rad": ("Angles", "rad", 1.0),
            "degree": ("Angles", "°", 1.0), "N": ("Forces", "N", 1.0),
            "N m-1": ("Forces per thickness", "N/m", 1.0), "Pa": ("Stresses", "MPa", 1e-6),
            "J": ("Energies", "J", 1.0), "s": ("Times", "s", 1.0),
            "m s-1": ("Speeds", "m/s", 1.0), "1": ("Dimensionless", "", 1.0)}


def time_unit(t_end: float) -> tuple[str, float]:
    """The display unit of times over a run to ``t_end`` (s): µs, ms or s, and its factor."""
    if t_end < 2e-3:
        return "µs", 1e6
    if t_end < 2.0:
        return "ms", 1e3
    return "s", 1.0


def plot_units(t_end: float, info, probe_units: dict) -> dict:
    """Display units of the plots: ``time``, ``dt``, ``crack_length`` as (unit, factor);
    ``families``: unit -> (title, display unit, factor, probe names), one panel each.
    Lengths of a body under 0.5 m show in mm; Pa in MPa."""
    small = info is not None and float(np.max(info.hi - info.lo)) < 0.5
    fams: dict[str, list] = {}
    for name, unit in probe_units.items():
        title, disp, f = FAMILIES.get(unit, (unit, unit, 1.0))
        if unit == "m" and small:
            disp, f = "mm", 1e3
        fams.setdefault(unit, [title, disp, f, []])[3].append(name)
    du = time_unit(t_end / 1e3)  # a step is far shorter than the run
    return {"time": time_unit(t_end), "dt": du,
            "crack_length": ("mm", 1e3) if small else ("m", 1.0),
            "families": {k: tuple(v) for k, v in fams.items()}}


_DESIGN = None


def _offline_design():
    """panel's Fast design without its web-font link (the page must work offline)."""
    global _DESIGN
    if _DESIGN is None:
        from panel.theme.fast import Fast

        # the one resource panel cannot bundle: a link to a web font on the internet
        Fast._resources = {**Fast._resources, "font": {}}
        _DESIGN = Fast
    return _DESIGN


def _legend_below(fig):
    leg = fig.legend[0]
    fig.add_layout(leg, "below")
    leg.orientation = "horizontal"
    leg.label_text_font_size = "11px"
    leg.spacing = 4
    leg.margin = 2
    leg.padding = 2
    leg.border_line_alpha = 0


class _NoWildcardWarning(logging.Filter):
    """Drops bokeh's "Host wildcard '*' will allow connections ..." warning: for a bind to
    every interface bokeh's own origin list is ``*`` because `app.access` checks Host,
    Origin and the token of every request itself (the warning would say the opposite)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "Host wildcard" not in str(record.msg)


def _origins(host: str, port: int) -> list[str]:
    if host in ("0.0.0.0", "", "::"):
        lg = logging.getLogger("bokeh.server.util")
        if not any(isinstance(x, _NoWildcardWarning) for x in lg.filters):
            lg.addFilter(_NoWildcardWarning())
        return ["*"]
    return sorted({f"{host}:{port}", f"localhost:{port}", f"127.0.0.1:{port}"})


def start(preset: str = "twisting_column", host: str = "127.0.0.1", port: int = 8080, *,
          overrides=None, export_dir="results/workbench", viser_port: int | None = None,
          block: bool = False, verbose: bool = False, token: str | None = None,
          demo: bool = True) -> Workbench:
    """Start controller, viewer and page server; returns the `Workbench`.

    Every request to either port is checked (`app.access`): Host and Origin always, the
    token when one is given or generated (a bind to anything but loopback); ``wb.url``
    carries it. With ``demo`` every preset (this one and those chosen on the page) starts
    from its workbench demo values (`app.demo.DEMO`), under ``overrides``.

    With ``block=False`` the page server runs in a background thread (tests); stop it
    with `Workbench.stop`. Raises `EditRefused` for a bad preset or override.
    """
    import panel as pn

    from app.access import Access, guard_viser, install_tornado

    export_dir = Path(export_dir)
    export_dir.mkdir(parents=True, exist_ok=True)
    _quiet_tab_closes()
    from app.demo import demo_overrides

    controller = RunController(preset, demo_overrides(preset, overrides) if demo else overrides,
                               export_dir=export_dir)
    access = Access.for_bind(host, [port, viser_port or port + 1], token)
    install_tornado(access, port)  # Host, Origin and token on every route of the page server
    with guard_viser(access):  # ... and of the 3-D view's port
        viewer = Viewer(controller, host=host, port=viser_port or port + 1)
    wb = Workbench(controller, viewer, host, port)
    wb.access = access
    wb.demo = demo
    pn.extension(notifications=False, sizing_mode=None)
    _freeze_the_heap()
    kw = dict(port=port, address=host, websocket_origin=_origins(host, port), show=False,
              title="solidsph workbench", verbose=verbose,
              static_dirs={"exports": str(export_dir.resolve())})
    app = page_application(wb.page, kw["title"])  # pages built off the IO loop
    if block:
        wb.server = pn.serve({"/": app}, start=False, **kw)
    else:
        wb.server = pn.serve({"/": app}, threaded=True, **kw)
        _wait_port(host, port)
    return wb


class _PageWorker:
    """One thread that does the page server's heavy work for new tabs, away from the IO
    loop: serialising a document for a tab that waits for it (priority 0) before building
    a page (priority 1).

    One thread, not a pool: the work is pure Python and holds the GIL, so more threads
    would not build faster, only take the GIL from the loop more often. Measured on the
    shared 2-core machine (load 10-13): the loop's longest wait with one busy Python thread
    beside it 0.04 s, with two 0.30 s, with three 0.74 s.
    """

    def __init__(self):
        import queue

        self._queue: queue.PriorityQueue = queue.PriorityQueue()
        self._seq = 0
        self._lock = threading.Lock()
        self._thread = None

    def submit(self, priority: int, fn, *args):
        """``fn(*args)`` on the worker; an asyncio future of its result (call on a loop)."""
        import asyncio
        import concurrent.futures as cf

        fut: cf.Future = cf.Future()
        with self._lock:
            self._seq += 1
            self._queue.put((priority, self._seq, fn, args, fut))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="solidsph-pages",
                                                daemon=True)
                self._thread.start()
        return asyncio.wrap_future(fut)

    def _run(self):
        while True:
            _, _, fn, args, fut = self._queue.get()
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn(*args))
            except BaseException as e:  # noqa: BLE001 - handed to the awaiting coroutine
                fut.set_exception(e)


_PAGES = _PageWorker()


def page_application(page, title: str):
    """The panel application of the page ``page`` (a function returning a new one), whose
    sessions are built on a worker thread (`_PageWorker`) instead of the page server's IO
    loop.

    A browser tab's ``GET /`` makes bokeh create a session: it awaits the application's
    ``on_session_created`` hooks, then builds the document (``initialize_document``: here
    `_Page` and panel's bokeh models, about 1 s; 2 s on a loaded machine) in the IO loop's
    own thread. Five tabs opening together blocked that loop for 3.6-20 s, and every open
    tab's refresh and clicks waited. Here ``on_session_created`` has the document built on
    the worker and awaits it, so the loop goes on serving meanwhile; ``initialize_document``
    then finds the document built. The build touches nothing but its own new document (no
    session is attached to it yet) and the controller's and viewer's read accessors, which
    every tab's refresh already calls from the loop while the run's worker thread steps.

    panel records which thread a document belongs to (``state._thread_id_``: model changes
    made from any other thread are deferred to the loop); after the build the document is
    given back to the loop's thread, where the session's callbacks run.
    """
    from functools import partial

    from panel.io.application import Application, _eval_panel
    from panel.io.handlers import FunctionHandler
    from panel.io.state import state

    class ThreadedPages(Application):
        _built: weakref.WeakSet = weakref.WeakSet()

        async def on_session_created(self, session_context):
            await super().on_session_created(session_context)
            doc = session_context._document
            await _PAGES.submit(1, super().initialize_document, doc)
            state._thread_id_[doc] = threading.get_ident()  # the loop's thread from now on
            self._built.add(doc)

        def initialize_document(self, doc):
            if doc in self._built:
                self._built.discard(doc)
                return
            super().initialize_document(doc)  # the build on the worker failed: bokeh's path

    _pull_off_the_loop()
    return ThreadedPages(FunctionHandler(partial(_eval_panel, page, None, title, True, False)))


def _freeze_the_heap():
    """Keep what exists once the workbench is up (modules, compiled kernels, the first
    scene: 310 000 objects) out of the cyclic garbage collector's full passes.

    panel runs ``gc.collect()`` on the page server's IO loop 5 s after a session is
    discarded (a closed tab, or a page that never connected); a full pass over the whole
    heap took 0.13 s CPU, 0.3-0.7 s on the loaded machine, and every open tab waited.
    After `gc.freeze` it takes 0.04 s with three more pages open. Objects made before it
    are only freed by reference counting from then on (a scene replaced later: its arrays
    go, cycles among its Python objects stay)."""
    import gc

    gc.collect()
    gc.freeze()


def _pull_off_the_loop():
    """Serialise a document for its websocket (the ``PULL-DOC-REPLY`` a new tab asks for
    once its HTML has come: every model of the page, 165 kB of JSON, 0.1-0.3 s) on the
    `_PageWorker` instead of the IO loop, still under the session's document lock (no
    callback of that session can change the document meanwhile; no other session shares
    its models).

    bokeh's ``ServerSession._handle_pull`` is replaced once for the process; the lock is
    bokeh's own decorator, which awaits the serialisation inside the critical section."""
    from bokeh.server import session as bk_session

    cls = bk_session.ServerSession
    if getattr(cls, "_solidsph_pull_off_loop", False):
        return

    def _handle_pull(self, message, connection):
        return _PAGES.submit(0, connection.protocol.create, "PULL-DOC-REPLY",
                             message.header["msgid"], self.document)

    cls._handle_pull = bk_session._needs_document_lock(_handle_pull)
    cls._solidsph_pull_off_loop = True


#: what a browser tab that closes leaves in the logs: tornado's write to a closed
#: WebSocket (an unretrieved task exception) and bokeh's notes about the lost connection
_CLOSED_NOISE = ("WebSocketClosedError", "StreamClosedError", "connection was closed",
                 "Failed sending message", "WebSocket connection closed", "ServerConnection")


class _QuietTabCloses(logging.Filter):
    """Drops the log records of a tab that closed (nothing went wrong: the page is gone)."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if exc is not None and type(exc).__name__ in _CLOSED_NOISE:
            return False
        try:
            msg = record.getMessage()
        except Exception:  # noqa: BLE001
            return True
        return not any(k in msg for k in _CLOSED_NOISE)


def _quiet_tab_closes():
    f = _QuietTabCloses()
    for name in ("asyncio", "tornado.application", "tornado.general", "bokeh",
                 "bokeh.server.views.ws", "bokeh.server.protocol_handler", "bokeh.server.session"):
        lg = logging.getLogger(name)
        if not any(isinstance(x, _QuietTabCloses) for x in lg.filters):
            lg.addFilter(f)


def _wait_port(host, port, timeout=20.0):
    import socket

    end = time.monotonic() + timeout
    h = "127.0.0.1" if host in ("0.0.0.0", "") else host
    while time.monotonic() < end:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((h, port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"the workbench did not open {h}:{port} in {timeout} s")


def _bind_problem(host, port) -> str | None:
    """Why ``host:port`` cannot be bound (in use, not an address of this machine), or None."""
    import errno
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        return (f"parameter '--host': value {host!r} is not a known host name or address "
                f"({e}); allowed: 127.0.0.1 (default), 0.0.0.0 (every interface, needs the "
                f"token) or an address of this machine")
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                return (f"parameter '--port': value {port} is in use on {host}; "
                        f"allowed: a free port (try --port {port + 10})")
            if e.errno in (errno.EACCES, errno.EPERM):
                return (f"parameter '--port': value {port} may not be bound here ({e.strerror}); "
                        f"allowed: a port from 1024 to 65534")
            return (f"parameter '--host': value {host!r} cannot be bound ({e.strerror}); "
                    f"allowed: 127.0.0.1 (default), 0.0.0.0 or an address of this machine")
    return None


def serve(preset: str = "twisting_column", host: str = "127.0.0.1", port: int = 8080,
          **kw) -> int:
    """`solidsph serve`: start the workbench, print its address and block (Ctrl-C stops).

    Returns the exit status: 0 after Ctrl-C, 2 for a bad preset (the CLI's message), a bad
    or unusable ``--host``/``--port`` (in use, not this machine's, out of range).
    A bind to anything but loopback needs a token (``--token`` or a generated one), printed
    in the URL.
    """
    if not 1 <= int(port) <= 65534:
        print(f"error: parameter '--port': value {port} is out of range; allowed: 1 to 65534 "
              f"(the 3-D view takes the next port)", file=sys.stderr)
        return 2
    token = kw.get("token")
    if token is not None and not re.fullmatch(r"[A-Za-z0-9_.~-]{8,200}", token):
        print(f"error: parameter '--token': value {token!r} is not a token; allowed: 8 to 200 "
              f"letters, digits or _.~- (or leave it out for a generated one)", file=sys.stderr)
        return 2
    problem = _bind_problem(host, port)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        wb = start(preset, host, port, block=True, **kw)
    except EditRefused as e:
        print(e.cli_line, file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C while the preset builds or the kernels compile
        print("\nstopped before the workbench started", file=sys.stderr)
        return 130
    # the URL goes last and alone on its line (what a user copies, or a script reads with
    # ``tail -1``); everything about it comes before
    print(f"solidsph workbench: preset {wb.controller.preset.name}; 3-D view on port "
          f"{wb.viewer.port}; exports in {wb.controller.export_dir.resolve()}; Ctrl-C stops",
          flush=True)
    if wb.access.token is not None:
        print(f"token required (bound to {host}): open the URL below with its ?token=...; "
              f"anyone with it can run and edit this workbench", flush=True)
    print(wb.url, flush=True)
    try:
        wb.server.start()
        wb.server.io_loop.start()
    except KeyboardInterrupt:
        print("\nstopping the workbench", file=sys.stderr)
    finally:
        wb.stop()
    return 0


def serve_command(args) -> int:
    """``solidsph serve PRESET --host --port [--token]``: the CLI reaches this through the
    entry point ``solidsph.commands:serve`` (pyproject.toml); ``args`` is its parsed namespace."""
    return serve(args.preset, host=args.host, port=args.port,
                 token=getattr(args, "token", None))


if __name__ == "__main__":  # python -m app.server [PRESET]
    raise SystemExit(serve(*(sys.argv[1:2] or ["twisting_column"])))
