"""The replay as a video (`app.video`): with imageio and imageio-ffmpeg installed (pinned in
pyproject.toml) an MP4 with one frame per PNG; without them no video and a reason, the
recording's PNGs untouched."""

from __future__ import annotations

import numpy as np

from app import video


def _pngs(tmp_path, n=5, size=(61, 80)):
    import matplotlib.image as mpimg

    paths = []
    for i in range(n):
        p = tmp_path / f"f{i:04d}.png"
        img = np.zeros(size + (3,), np.float32)
        img[:, : (i + 1) * size[1] // n, 0] = 1.0  # a red bar growing frame by frame
        mpimg.imsave(p, img)
        paths.append(p)
    return paths


def test_the_recording_as_a_video_or_the_reason_there_is_none(tmp_path):
    paths = _pngs(tmp_path)
    out, why = video.write_video(paths, tmp_path / "replay.mp4")
    if video.video_unavailable():  # no imageio / imageio-ffmpeg here: PNGs only, said why
        assert out is None and why.startswith("no video:") and "imageio" in why
        assert not (tmp_path / "replay.mp4").exists()
        assert all(p.exists() for p in paths)
        return
    assert why == "" and out.exists() and out.stat().st_size > 0
    import imageio.v2 as iio

    r = iio.get_reader(out)
    frames = [np.asarray(f) for f in r]
    assert len(frames) == len(paths)
    assert frames[0].shape == (62, 80, 3)  # the odd height padded to even
    red = [float((f[:61, :, 0] > 128).mean()) for f in frames]  # the bar grows
    assert np.all(np.diff(red) > 0.1), red
