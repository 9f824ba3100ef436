"""Streaming benchmark: ~100k particles streamed to a websocket client while the solver runs.

    python -m app.bench_stream [--particles 100000] [--seconds 20] [--rate 25]

1. **Headless**: the preset's `Simulation` steps alone (`sim.step()` in a loop, nothing
   else) for ``seconds / 2`` of wall-clock time, in a worker thread as in the controller:
   the headless step rate. (It is also measured in the main thread, as ``solidsph run``
   steps, and reported; on a loaded machine numba's OpenMP pool was up to 3x slower there.)
2. **Streamed**: the same scene in a `RunController` (worker thread, frames published at
   ``rate``) with the workbench's `Viewer` (viser) sending every frame as float32 positions
   plus colours to a websocket client in another process, which decodes viser's wire format
   and counts the point-cloud updates that carry all the particles. The viewer re-sends the
   latest frame at ``rate`` even when the solver has not produced a new state since (at
   100k particles on two cores one step takes longer than a frame interval), so that the
   stream really moves ``rate`` full frames per second.
3. **Headless** again (the machine's load can drift; both baselines are reported and the
   ratio is taken against their mean).

The last line is exactly
``stream: frames_per_s=<float> particles=<int> mb_per_s=<float> headless_steps_per_s=<float>
streamed_steps_per_s=<float> step_rate_ratio=<float>`` (on one line). Targets (issue #4):
``frames_per_s >= 20`` and ``step_rate_ratio >= 0.8``. `main` can back a future
``solidsph bench stream``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

CLIENT = r'''
import json, sys, time
import msgspec, zstandard
from websockets.sync.client import connect
import viser
url, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
need = n * 3 * 4                       # float32 positions of every particle
dz = zstandard.ZstdDecompressor()
times = []
with connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
             open_timeout=30) as ws:
    print(json.dumps({"connected": True}), flush=True)
    end = time.monotonic() + seconds
    while True:
        left = end - time.monotonic()
        if left <= 0:
            break
        try:
            msg = ws.recv(timeout=left)
        except TimeoutError:
            break
        if isinstance(msg, str):
            continue
        size = int.from_bytes(msg[:8], "little")
        csize = int.from_bytes(msg[8:16], "little")
        inner = msgspec.msgpack.decode(dz.decompress(msg[16:16 + csize], max_output_size=size))
        if any(b == need for b in inner.get("binaryBufferLengths", ())):
            times.append((time.monotonic(), len(msg)))
print(json.dumps({"frames": times}), flush=True)
'''


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _headless_rate(preset, overrides, seconds, thread=True):
    """Steps per second of the bare simulation, stepped in a worker thread like the
    controller does (``thread=False``: in the main thread, like ``solidsph run``)."""
    import threading

    from solver.simulation import Simulation

    P = preset.resolve(overrides)
    sim = Simulation(preset.build(P))
    out = {}

    def work():
        sim.step()  # compile / warm caches
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < 2:
            sim.step()
            n += 1
        out["rate"] = n / (time.perf_counter() - t0)

    if thread:
        t = threading.Thread(target=work)
        t.start()
        t.join()
    else:
        work()
    return out["rate"], sim.n


def stream_benchmark(particles: int = 100_000, seconds: float = 20.0, rate: float = 25.0,
                     preset: str = "twisting_column", verbose: bool = True) -> dict:
    """Run the three phases (see the module docstring); returns the figures."""
    from app.controller import RunController
    from app.viewer import Viewer
    from solver import presets

    pr = presets.load(preset)
    if preset == "twisting_column":  # 1 x 1 x 6 m column: N = 6 r^3
        res = max(3, round((particles / 6) ** (1 / 3)))
    else:
        res = max(2, round(particles ** (1 / 3)))
    # the free-face closure off: its set-up solve at 1e5 particles of a 3-D column took longer
    # than the whole bench (over 9 min, 2026-12-15), and what is measured here (frames
    # streamed beside the stepping) does not depend on it (same kernels, same data per frame)
    overrides = {"resolution": res, "t_end": 100.0, "free_face_closure": False}
    say = print if verbose else (lambda *a, **k: None)
    say(f"[1/3] headless steps of {preset} at resolution {res} ...", flush=True)
    h1, n = _headless_rate(pr, overrides, seconds / 2)
    hm, _ = _headless_rate(pr, overrides, seconds / 4, thread=False)
    say(f"      {n} particles, {h1:.3f} steps/s in a worker thread ({hm:.3f} in the main "
        f"thread)", flush=True)

    say(f"[2/3] streamed at {rate:g} frames/s to a websocket client for {seconds:g} s ...",
        flush=True)
    c = RunController(preset, overrides, frame_rate=rate, export_dir=os.devnull).ready(600)
    v = Viewer(c, port=_free_port(), rate=rate, always_send=True)
    client = subprocess.Popen([sys.executable, "-c", CLIENT, f"ws://127.0.0.1:{v.port}", str(n),
                               str(seconds + 5)], stdout=subprocess.PIPE, text=True)
    try:
        json.loads(client.stdout.readline())  # connected
        c.step().result(600)  # warm up; then run
        c.run().result(60)
        time.sleep(1.0)
        s0, m0 = c.status()["step"], time.monotonic()
        t0 = time.perf_counter()
        time.sleep(seconds)
        s1, m1 = c.status()["step"], time.monotonic()
        wall = time.perf_counter() - t0
        c.pause().result(600)
        sent = v.frames_sent
        out, _ = client.communicate(timeout=seconds + 60)
        got = json.loads(out.strip().splitlines()[-1])["frames"]
    finally:
        if client.poll() is None:
            client.kill()
        v.close()
        c.close()
    streamed = (s1 - s0) / wall
    inside = [(t, b) for t, b in got if m0 <= t <= m1]  # same monotonic clock (Linux)
    fps = len(inside) / (m1 - m0)
    mbps = sum(b for _, b in inside) / (m1 - m0) / 1e6
    say(f"      client: {len(inside)} full frames in {m1 - m0:.1f} s = {fps:.1f} frames/s, "
        f"{mbps:.1f} MB/s; solver {streamed:.3f} steps/s", flush=True)

    say("[3/3] headless again ...", flush=True)
    h2, _ = _headless_rate(pr, overrides, seconds / 2)
    say(f"      {h2:.3f} steps/s", flush=True)
    headless = 0.5 * (h1 + h2)
    r = {"frames_per_s": fps, "particles": n, "mb_per_s": mbps, "headless_steps_per_s": headless,
         "headless_before": h1, "headless_after": h2, "streamed_steps_per_s": streamed,
         "step_rate_ratio": streamed / headless if headless > 0 else 0.0,
         "headless_main_thread": hm, "viewer_frames_sent": sent}
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.bench_stream", description=__doc__.split("\n")[0])
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--seconds", type=float, default=20.0, help="streamed phase (headless: half each)")
    ap.add_argument("--rate", type=float, default=25.0, help="frames per second to stream (the workbench default)")
    ap.add_argument("--preset", default="twisting_column")
    a = ap.parse_args(argv)
    r = stream_benchmark(a.particles, a.seconds, a.rate, a.preset)
    print(f"stream: frames_per_s={r['frames_per_s']:.2f} particles={r['particles']} "
          f"mb_per_s={r['mb_per_s']:.1f} headless_steps_per_s={r['headless_steps_per_s']:.4f} "
          f"streamed_steps_per_s={r['streamed_steps_per_s']:.4f} "
          f"step_rate_ratio={r['step_rate_ratio']:.3f}")
    return 0 if r["frames_per_s"] >= 20 and r["step_rate_ratio"] >= 0.8 else 1


if __name__ == "__main__":
    raise SystemExit(main())
