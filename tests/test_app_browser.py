"""The workbench in a real browser: playwright drives Debian's chromium, headless.

Opens the page, checks that the 3-D canvas renders (a screenshot that is not blank),
clicks Run and sees the step counter advance, stiffens the material while it runs (the wave
speed shown follows, t never returns to 0), edits a value that needs a rebuild (pending) and
an invalid one (refused beside its field, which reverts), pauses, replays timeline frame 2
(exactly as recorded, in the 3-D view too), saves a screenshot and a short recording, opens a second tab
on the same run, exports, downloads the netCDF file and opens it with xarray, and applies
the pending edit with a rebuild; then switches presets twice while running (the choices
error of a form racing the switch never shows).

Without chromium (or playwright) the test is skipped, unless SOLIDSPH_REQUIRE_BROWSER=1
(as in CI, whose .ci/run installs chromium with apt): then it fails.
"""

import io
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from solver import presets

LO = presets.load("twisting_column").params["resolution"].lo
PARTICLES = LO * LO * 6 * LO
CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-gl=angle",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _need_browser():
    why = None
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        why = "playwright is not installed"
    if why is None and not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        why = f"{CHROMIUM} is missing (apt-get install chromium)"
    if why is not None:
        if os.environ.get("SOLIDSPH_REQUIRE_BROWSER") == "1":
            pytest.fail(f"SOLIDSPH_REQUIRE_BROWSER=1 but {why}")
        pytest.skip(why)


def _free_port():
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        with socket.socket() as s2:  # the viser view goes on the next port
            try:
                s2.bind(("127.0.0.1", port + 1))
                return port
            except OSError:
                continue
    raise RuntimeError("no free pair of ports")


def _saturated_pixels(png: bytes) -> int:
    """Pixels with a clearly coloured (not grey/white) value: the colour-mapped particles."""
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
    spread = img.max(axis=2) - img.min(axis=2)
    return int(np.count_nonzero(spread > 0.25))


@pytest.fixture
def workbench(tmp_path):
    _need_browser()
    from app.server import start

    port = _free_port()
    # a run that can neither end nor blow up before the test pauses it, however fast the
    # machine (at resolution 3, 100 rad/s and t_end = 20 s a fast machine reached the
    # column's blow-up at t = 2.13 s before Pause was clicked): the coarsest column, a gentle
    # twist (small strain: the upwind dissipation makes the energy decay) and 5000 s to go
    wb = start("twisting_column", "127.0.0.1", port,
               overrides={"resolution": LO, "twist_rate": 20.0, "t_end": 5000.0, "frames": 201},
               export_dir=tmp_path / "exports")
    wb.controller.ready(120)
    yield wb
    wb.stop()


def _text(page, selector):
    return page.locator(selector).first.inner_text(timeout=10000).strip()


def _wait(predicate, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = predicate()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def test_workbench_in_chromium(workbench, tmp_path, capsys, monkeypatch):
    from playwright.sync_api import sync_playwright

    from solver.cli import run_cli

    external = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
        try:
            ctx = browser.new_context(viewport={"width": 1500, "height": 1000}, accept_downloads=True)
            page = ctx.new_page()
            page.on("request", lambda r: external.append(r.url)
                    if not r.url.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:"))
                    else None)
            page.goto(workbench.url)
            page.locator(".wb-state").first.wait_for(timeout=30000)
            assert _text(page, ".wb-state") == "idle"
            assert _text(page, ".wb-particles") == str(PARTICLES)

            # ---- the 3-D view renders: coloured particles in the iframe's canvas
            frame = page.frame_locator("#viser-view")
            frame.locator("canvas").last.wait_for(timeout=30000)

            def coloured():
                png = page.locator("#viser-view").screenshot()
                return _saturated_pixels(png) > 1500 and png

            png = _wait(coloured, 40, "coloured particles in the 3-D view")
            (tmp_path / "view.png").write_bytes(png)

            # ---- Run: the step counter advances
            page.get_by_text("▶ Run").first.click()
            s1 = _wait(lambda: int(_text(page, ".wb-step")) > 0 and int(_text(page, ".wb-step")),
                       30, "the step counter to advance")
            _wait(lambda: int(_text(page, ".wb-step")) > s1, 30, "more steps")
            assert _text(page, ".wb-state") in ("running", "compiling kernels")

            # ---- a live E edit while running: the wave speed shown doubles (4 E), the run
            # goes on and t never returns to 0
            def cp_shown():
                return float(page.locator(".wb-cp").first.get_attribute("data-value"))

            def t_shown():
                return float(_text(page, ".wb-time").split()[0])

            cp0, t0 = cp_shown(), t_shown()
            assert cp0 == pytest.approx(workbench.controller._sim.cp, rel=1e-12) and t0 > 0
            # E shows in MPa (stored in Pa): 17 MPa -> 68 MPa
            assert "MPa" in _text(page, ".wb-param-material-youngs_modulus label")
            box = page.locator(".wb-param-material-youngs_modulus input").first
            assert box.input_value() == "17"
            box.fill("68")
            box.press("Enter")
            times = [t0]

            def doubled():
                times.append(t_shown())
                return cp_shown() == pytest.approx(2 * cp0, rel=1e-9)

            _wait(doubled, 30, "the wave speed to follow the stiffer E")
            step_at = int(_text(page, ".wb-step"))
            _wait(lambda: times.append(t_shown()) or int(_text(page, ".wb-step")) > step_at, 30,
                  "the run to go on after the edit")
            assert min(times) > 0 and times == sorted(times), times  # never back to t = 0
            assert workbench.controller.pending == {}
            log = workbench.controller.status()["edits"]
            assert [(e["name"], e["old"], e["new"]) for e in log] == [
                ("material.youngs_modulus", 17e6, 68e6)]
            # ---- a value that needs a rebuild: pending until Apply & reset
            box = page.locator(".wb-param-h_factor input").first
            box.fill("1.4")
            box.press("Enter")
            _wait(lambda: "h_factor = 1.4" in _text(page, ".wb-pending"), 10,
                  "the pending edit to show")
            assert workbench.controller.pending == {"h_factor": 1.4}
            # ... and an invalid one: refused with the CLI's message beside its field, the
            # field marked and back to the value in use
            capsys.readouterr()
            assert run_cli(["check", "twisting_column", "--set", "material.poisson_ratio=0.7"]) == 2
            cli_line = capsys.readouterr().err.strip().splitlines()[-1]
            box = page.locator(".wb-param-material-poisson_ratio input").first
            box.fill("0.7")
            box.press("Enter")
            _wait(lambda: _text(page, ".wb-note-material-poisson_ratio .wb-msg-error") == cli_line,
                  10, "the refusal message beside the field")
            _wait(lambda: box.input_value() == "0.45", 10, "the field to revert to the value in use")
            assert page.locator(".wb-param-material-poisson_ratio.wb-refused").count() == 1
            # only the parameters that apply: neo-Hookean shows no Mooney-Rivlin split
            assert page.locator(".wb-param-material-mooney_beta_fraction").count() == 0 or \
                not page.locator(".wb-param-material-mooney_beta_fraction").first.is_visible()
            assert workbench.controller.P["material.poisson_ratio"] == 0.45

            # the timeline samples on a wall-clock cadence that stretches with the cost of a
            # sample (at most 1/20 of the time), so on a loaded machine three frames can take
            # a while: wait for them before pausing (the replay below steps to frame 2)
            _wait(lambda: workbench.controller.status()["timeline_frames"] >= 3, 180,
                  "three timeline frames")
            # ---- Pause: the counter stops
            page.get_by_text("❚❚ Pause").first.click()
            _wait(lambda: _text(page, ".wb-state") == "paused", 10, "the paused state")
            n = int(_text(page, ".wb-step"))
            time.sleep(0.6)
            assert int(_text(page, ".wb-step")) == n

            # ---- the timeline while paused: frame 2 replays exactly as recorded, in the
            # 3-D view too
            page.get_by_text("|◀◀").first.click()
            _wait(lambda: page.locator(".wb-replay").count() and
                  page.locator(".wb-replay").first.get_attribute("data-index") == "0", 20,
                  "the first timeline frame")
            for k in ("1", "2"):  # one click, one frame, each waited for: under load a second
                # click sent 0.3 s after the first was lost (CI replica: no frame 2 in 20 s)
                page.get_by_text("|▶").first.click()
                _wait(lambda k=k: page.locator(".wb-replay").first.get_attribute("data-index") == k,
                      30, f"timeline frame {k}")
            rec = workbench.controller._timeline[2]
            shown = float(page.locator(".wb-replay").first.get_attribute("data-time"))
            assert shown == rec.time
            viewer = workbench.viewer
            _wait(lambda: viewer._frame is not None and viewer._frame.replay == 2 and
                  viewer.colorbar().get("time") == rec.time, 20, "the view to draw frame 2")
            assert np.array_equal(viewer._frame.x, rec.x)
            assert all(np.array_equal(viewer._frame.fields[f], rec.fields[f]) for f in rec.fields)
            page.get_by_text("● live").first.click()
            _wait(lambda: page.locator(".wb-live").count() > 0, 20, "the live state again")
            assert int(_text(page, ".wb-step")) == n  # replaying took no step

            # ---- a screenshot of the view (a PNG with its colour bar, on the server)
            page.get_by_text("Screenshot (PNG)").first.click()
            shot = _wait(lambda: page.locator(".wb-path-png").count() and
                         _text(page, ".wb-path-png"), 60, "the screenshot")
            import matplotlib.image as mpimg

            img = mpimg.imread(shot)
            assert img.shape[0] > 400 and img.shape[1] >= 800
            assert _saturated_pixels(open(shot, "rb").read()) > 1500  # coloured particles
            # ---- a short recording: the timeline replayed into numbered PNGs (zipped); 5
            # frames here (60 on the page) keep the test short
            import app.server

            monkeypatch.setattr(app.server._Page, "RECORD_FRAMES", 5)
            page.get_by_text("Record replay (PNGs)").first.click()
            rec_zip = _wait(lambda: page.locator(".wb-path-recording").count() and
                            _text(page, ".wb-path-recording"), 120, "the recording")
            import zipfile

            with zipfile.ZipFile(rec_zip) as z:
                names = sorted(z.namelist())
            k_max = min(workbench.controller.status()["timeline_frames"], 5)
            assert len(names) == k_max and names[0].endswith("-0000.png")
            from app.video import video_unavailable  # and the same frames as an MP4

            if video_unavailable():  # imageio-ffmpeg not installed here: said on the page
                assert _text(page, ".wb-video-note").startswith("no video:")
            else:
                mp4 = Path(_text(page, ".wb-path-video"))
                assert mp4.suffix == ".mp4" and mp4.stat().st_size > 1000
            page.get_by_text("● live").first.click()

            # ---- a second tab sees the same run (and the pending edit)
            page2 = ctx.new_page()
            page2.goto(workbench.url)
            page2.locator(".wb-state").first.wait_for(timeout=30000)
            _wait(lambda: _text(page2, ".wb-state") == "paused" and
                  int(_text(page2, ".wb-step")) == n, 30, "the second tab to show the run")
            assert "h_factor = 1.4" in _text(page2, ".wb-pending")
            page2.close()

            # ---- Export: a file on the server and a download
            page.get_by_text("⤓ Export netCDF").first.click()
            path = _wait(lambda: page.locator(".wb-path-netcdf").count() and
                         _text(page, ".wb-path-netcdf"), 30, "the export")
            with page.expect_download(timeout=30000) as dl:
                page.locator(".wb-download-netcdf").first.click()
            got = tmp_path / "downloaded.nc"
            dl.value.save_as(got)

            # ---- Apply & reset: the pending value is used from t = 0 (the live E stays)
            page.get_by_text("Apply & reset").first.click()
            _wait(lambda: _text(page, ".wb-state") == "idle" and _text(page, ".wb-step") == "0",
                  30, "the rebuild")
            assert workbench.controller.P["h_factor"] == 1.4
            assert workbench.controller.P["material.youngs_modulus"] == 68e6
            page.screenshot(path=str(tmp_path / "page.png"))

            # ---- a preset switch under load (one step: choosing loads) never races the form:
            # the old form's values are never sent to the new preset
            def switch(to, marker):
                page.get_by_text("▶ Run").first.click()
                _wait(lambda: _text(page, ".wb-state") in ("running", "compiling kernels"), 30,
                      "the run before the switch")
                page.locator(".wb-preset select").first.select_option(to)
                seen = []

                def switched():
                    seen.append(page.locator("body").inner_text())
                    return workbench.controller.status()["preset"] == to and \
                        page.locator(marker).count() > 0

                _wait(switched, 60, f"the form of {to}")
                for _ in range(10):  # a few more refreshes of the new form
                    seen.append(page.locator("body").inner_text())
                    time.sleep(0.1)
                bad = [t for t in seen if "not one of the choices" in t or "the form was" in t]
                assert not bad, bad[-1][:2000]
                assert workbench.controller.status()["last_error"] == ""

            switch("bending_column", ".wb-param-loading")
            switch("twisting_column", ".wb-param-twist_rate")
        finally:
            browser.close()

    import xarray as xr

    for f in (path, got):
        with xr.open_dataset(f) as ds:
            assert ds.attrs["status"] == "partial"  # exported while paused, before t_end
            assert ds.sizes["particle"] == PARTICLES and ds.sizes["time"] >= 2
            assert float(ds.time[-1]) > 0 and int(ds.step[-1]) == n
    assert not external, f"the page requested outside resources: {external[:5]}"
    shutil.rmtree(tmp_path / "exports", ignore_errors=True)


def test_mirror_toggle_draws_the_whole_taylor_bar(tmp_path):
    """The quarter Taylor bar in chromium: ticking "mirror across symmetry planes" adds its
    three mirror images to the 3-D view (over 1.5x the particles' dark pixels: 15 400 -> 29 500
    measured at resolution 3), unticking removes them again."""
    _need_browser()
    from playwright.sync_api import sync_playwright

    from app.server import start

    wb = start("taylor_bar", "127.0.0.1", _free_port(), overrides={"resolution": 3},
               export_dir=tmp_path / "exports", demo=False)
    try:
        wb.controller.ready(120)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
            try:
                page = browser.new_page(viewport={"width": 1500, "height": 1000})
                page.goto(wb.url)
                page.locator(".wb-state").first.wait_for(timeout=30000)
                page.frame_locator("#viser-view").locator("canvas").last.wait_for(timeout=30000)

                def pixels():  # dark pixels: the particles at t = 0 (turbo's low end)
                    import matplotlib.image as mpimg

                    png = page.locator("#viser-view").screenshot()
                    img = mpimg.imread(io.BytesIO(png), format="png")[..., :3]
                    return int(np.count_nonzero(img.max(axis=2) < 0.35))

                quarter = _wait(lambda: (n := pixels()) > 300 and n, 40, "the quarter bar")
                time.sleep(1.0)
                quarter = pixels()  # settled
                page.locator(".wb-mirror input").first.check()
                _wait(lambda: wb.viewer.settings["mirror"] and len(wb.viewer._mirrors) == 3, 20,
                      "the three mirror images")
                whole = _wait(lambda: (n := pixels()) > 1.5 * quarter and n, 30,
                              f"more particle pixels than the quarter's {quarter}")
                page.locator(".wb-mirror input").first.uncheck()
                _wait(lambda: wb.viewer._mirrors == [] and pixels() < 0.7 * whole, 30,
                      "the images removed")
            finally:
                browser.close()
    finally:
        wb.stop()
