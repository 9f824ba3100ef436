"""Fit-to-view with the mirror images: the quarter Taylor bar mirrored across its two
symmetry planes is fitted whole (centred on the axis, the view wide enough for -R0..R0)."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from app.controller import RunController
from app.viewer import Viewer


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_fit_to_view_includes_the_mirror_images(tmp_path):
    c = RunController("taylor_bar", {"resolution": 4}, export_dir=tmp_path / "e").ready(120)
    v = Viewer(c, port=_free_port())
    v._stop.set()  # drawn by the test alone
    v._thread.join(10)
    try:
        v._draw(c._live_frame())
        info = c.scene_info
        lo, hi = v._view_box(info)
        assert np.allclose(lo, info.lo) and np.allclose(hi, info.hi)  # mirror off: the body
        pos0, look0, _ = v._camera_pose("top")
        assert look0[0] == pytest.approx(0.5 * (info.lo[0] + info.hi[0]))
        v.set(mirror=True)
        lo, hi = v._view_box(info)
        for a in (0, 1):  # the images across x = 0 and y = 0: -hi .. hi
            assert lo[a] == pytest.approx(-info.hi[a]) and hi[a] == pytest.approx(info.hi[a])
        assert lo[2] == pytest.approx(info.lo[2]) and hi[2] == pytest.approx(info.hi[2])
        pos, look, _ = v._camera_pose("top")
        assert look[0] == pytest.approx(0.0, abs=1e-12) and look[1] == pytest.approx(0.0, abs=1e-12)
        # the top view's distance: half the depth (the bar's height, z) plus what the
        # fitted extent across the view needs: now the whole bar's 2 hi in x and y
        half_depth = 0.5 * (info.hi[2] - info.lo[2])
        across = max(2 * info.hi[1], 2 * info.hi[0] / v.ASPECT)
        fit = v.FIT_MARGIN * 0.5 * across / np.tan(0.5 * v.FOV)
        assert np.linalg.norm(pos - look) == pytest.approx(half_depth + fit, rel=1e-6)  # float32 images
        assert fit > 1.6 * (np.linalg.norm(pos0 - look0) - half_depth)  # about 2x the quarter
        v.set(mirror=False)
        pos1, look1, _ = v._camera_pose("top")
        assert np.allclose(look1, look0) and np.allclose(pos1, pos0)
    finally:
        v.close()
        c.close()
