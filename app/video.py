"""The replay recording as a video: the recorded PNGs written as one H.264 MP4.

`imageio` with `imageio-ffmpeg` (pinned in pyproject.toml; the wheel carries its own ffmpeg
binary, no system package) writes it. Where either is missing the recording stays the PNGs
(zipped) and `write_video` says why instead of failing the recording.
"""

from __future__ import annotations

from pathlib import Path

#: frames per second of the video (the workbench records at most 60 frames of a replay:
#: 6 s at 10 fps)
FPS = 10


def video_unavailable() -> str:
    """Why no video can be written here ("" when it can)."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as e:  # noqa: BLE001 - ImportError, or no ffmpeg binary in the wheel
        return (f"no video: {type(e).__name__}: {e} (pip install imageio imageio-ffmpeg; "
                "the PNGs are kept)")
    return ""


def write_video(paths, out, fps: float = FPS):
    """Write the PNG files ``paths`` (same size, in order) as the MP4 ``out``.

    Returns ``(path, "")`` on success, ``(None, reason)`` where no video can be written
    (`video_unavailable`). Frames of odd width or height are padded by one black row or
    column (H.264 in yuv420p needs even sizes).
    """
    why = video_unavailable()
    if why:
        return None, why
    import imageio.v2 as iio
    import numpy as np

    out = Path(out)
    writer = iio.get_writer(out, fps=float(fps), codec="libx264", macro_block_size=1,
                            pixelformat="yuv420p", quality=8)
    try:
        for p in paths:
            img = np.asarray(iio.imread(p))[..., :3]
            h, w = img.shape[:2]
            if h % 2 or w % 2:
                img = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)))
            writer.append_data(np.ascontiguousarray(img, np.uint8))
    finally:
        writer.close()
    return out, ""
