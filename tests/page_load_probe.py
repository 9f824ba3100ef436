"""Concurrent page loads against a running workbench, with the page server's IO loop timed.

``python -m tests.page_load_probe [N] [--repeat R]`` starts a workbench (twisting_column,
resolution 4) in this process, opens N sessions at once the way panel's browser client
does, and prints each load's times and the IO loop's longest block.

A session, as the browser opens it (bokeh's server protocol):

1. ``GET /``: the page server creates the session (runs `Workbench.page`) and answers the
   HTML with the session's token (``t_get``);
2. the websocket ``/ws`` (sub-protocols ``bokeh`` and the token): the server's ``ACK``, the
   client's ``PULL-DOC-REQ``, the server's ``PULL-DOC-REPLY`` with every model of the
   document (``t_doc``);
3. the client's ``PATCH-DOC`` with the ``document_ready`` event (what bokeh's JS sends once
   the page is rendered): panel runs the session's ``pn.state.onload`` callbacks, whose model
   changes come back as ``PATCH-DOC`` messages; the load is *complete* (``t_ready``) when
   the page's status line has arrived (the first ``wb-status`` markup in a message).

The probe: a coroutine on the page server's IO loop sleeps ``PROBE_S`` again and again;
how much later than asked it wakes is how long the loop was blocked (what an open tab's
updates and clicks wait for). ``max_block_s`` is the longest such wait from the first GET to
the last completed load.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import threading
import time

PROBE_S = 0.01


def _frames(ws, timeout):
    """One bokeh message from the websocket: header, metadata, content (+ buffers)."""
    header = json.loads(ws.recv(timeout=timeout))
    ws.recv(timeout=timeout)  # metadata
    content = ws.recv(timeout=timeout)
    for _ in range(header.get("num_buffers", 0)):
        ws.recv(timeout=timeout)
        ws.recv(timeout=timeout)
    return header, content


def _send(ws, msgtype, content, n=[0]):  # noqa: B006 - a message counter for the ids
    n[0] += 1
    ws.send(json.dumps({"msgid": f"probe-{n[0]}", "msgtype": msgtype}))
    ws.send("{}")
    ws.send(json.dumps(content))


READY = {"events": [{"kind": "MessageSent", "msg_type": "bokeh_event",
                     "msg_data": {"type": "event", "name": "document_ready",
                                  "values": {"type": "map"}}}]}


def open_session(port: int, timeout: float = 120.0, ready_marker: str = "wb-status",
                 token: str | None = None) -> dict:
    """Open one session on ``127.0.0.1:port`` as a browser tab does; the times (s) from the
    GET to the HTML (``t_get``), the document (``t_doc``) and the page complete
    (``t_ready``: a message carrying ``ready_marker``, in the document or after
    ``document_ready``). ``token``: the workbench's, sent as ``Authorization: Bearer``."""
    import http.client

    from websockets.sync.client import connect

    auth = {"Authorization": f"Bearer {token}"} if token else {}
    t0 = time.perf_counter()
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        c.request("GET", "/", headers=auth)
        r = c.getresponse()
        body = r.read().decode()
        status = r.status
    finally:
        c.close()
    out = {"status": status, "t_get": time.perf_counter() - t0}
    m = re.search(r'"token":\s*"([^"]+)"', body)
    if status != 200 or m is None:
        return out
    with connect(f"ws://127.0.0.1:{port}/ws", subprotocols=["bokeh", m.group(1)],
                 max_size=None, open_timeout=timeout, additional_headers=auth) as ws:
        header, _ = _frames(ws, timeout)
        assert header["msgtype"] == "ACK", header
        _send(ws, "PULL-DOC-REQ", {})
        while True:
            header, content = _frames(ws, timeout)
            if header["msgtype"] == "PULL-DOC-REPLY":
                break
        out["t_doc"] = time.perf_counter() - t0
        out["doc_bytes"] = len(content)
        if ready_marker in content:
            out["t_ready"] = out["t_doc"]
            return out
        _send(ws, "PATCH-DOC", READY)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            header, content = _frames(ws, max(end - time.monotonic(), 0.1))
            if ready_marker in content:
                out["t_ready"] = time.perf_counter() - t0
                break
    return out


class LoopProbe:
    """How long the asyncio loop ``loop`` is blocked: a coroutine on it sleeps `PROBE_S`
    again and again and records how late it wakes."""

    def __init__(self, loop):
        self.loop = loop
        self.samples: list[tuple[float, float]] = []  # (perf_counter at wake, lateness s)
        self._stop = False
        asyncio.run_coroutine_threadsafe(self._run(), loop)

    async def _run(self):
        while not self._stop:
            t0 = time.perf_counter()
            await asyncio.sleep(PROBE_S)
            t1 = time.perf_counter()
            self.samples.append((t1, t1 - t0 - PROBE_S))

    def watch_callbacks(self):
        """Record, from now on, each callback the loop runs with its CPU time on the loop's
        thread (``time.thread_time``: what the loop itself computes, without the waits for
        the GIL or a core that a loaded machine adds): ``self.callbacks``, (start, cpu s,
        wall s, what)."""
        import asyncio.events as ev

        self.callbacks: list[tuple[float, float, float, str]] = []
        tid = asyncio.run_coroutine_threadsafe(_ident(), self.loop).result(10)
        real = ev.Handle._run
        rec = self.callbacks

        def _run(handle):
            if threading.get_ident() != tid:
                return real(handle)
            what = _what(handle)  # before: a finished coroutine has no frame
            c0, w0 = time.thread_time(), time.perf_counter()
            try:
                return real(handle)
            finally:
                c = time.thread_time() - c0
                if c > 0.02:
                    rec.append((w0, c, time.perf_counter() - w0, what))

        ev.Handle._run = _run
        self._unwatch = lambda: setattr(ev.Handle, "_run", real)

    def max_cpu(self, t_from: float, t_to: float, gc: bool = False) -> float:
        """The most CPU time one callback took on the loop in ``[t_from, t_to]``: of those
        serving the pages, or (``gc``) of panel's garbage collection after discarded
        sessions (a full ``gc.collect()``, 5 s after a tab went)."""
        return max((c for t, c, _, what in self.callbacks
                    if t_from <= t <= t_to and ("_garbage_collect" in what) == gc), default=0.0)

    def max_block(self, t_from: float, t_to: float) -> float:
        """The longest lateness of a wake in ``[t_from, t_to]`` (one past it included: a
        block that began inside ends after)."""
        late = [d for t, d in self.samples if t >= t_from]
        inside = [d for t, d in self.samples if t_from <= t <= t_to]
        return max(inside + late[len(inside):len(inside) + 1], default=float("nan"))

    def stop(self):
        self._stop = True
        if hasattr(self, "_unwatch"):
            self._unwatch()


def _what(handle) -> str:
    """What a loop callback runs (a task's coroutine where it is a task's step)."""
    task = getattr(handle._callback, "__self__", None)
    coro = getattr(task, "get_coro", lambda: None)()
    if coro is None:
        return repr(handle)[:200]
    frame = getattr(coro, "cr_frame", None)
    loc = frame.f_locals if frame is not None else {}
    func = (loc.get("args") or (None,))[0] or loc.get("func")  # bokeh's locked call
    return f"{coro.__qualname__}" + (f"({getattr(func, '__qualname__', func)!s:.120})"
                                     if func is not None else "")


async def _ident():
    return threading.get_ident()


def open_sessions(port: int, n: int, timeout: float = 120.0, token=None) -> list[dict]:
    """`open_session` ``n`` times at once (threads of this process)."""
    loads: list[dict] = []
    errors: list[BaseException] = []

    def one():
        try:
            loads.append(open_session(port, timeout, token=token))
        except BaseException as e:  # noqa: BLE001 - reported by the caller
            errors.append(e)

    ts = [threading.Thread(target=one) for _ in range(n)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    if errors:
        raise errors[0]
    return loads


def concurrent_loads(wb, n: int, timeout: float = 120.0) -> dict:
    """Open ``n`` sessions at once on the workbench ``wb`` (started with ``block=False``)
    while a `LoopProbe` times its IO loop; each load's times, ``max_block_s`` (the loop's
    longest wait) and ``max_cpu_s`` (its longest callback's CPU time).

    The clients run in a separate process, as browsers do: in this one, their threads
    (receiving and parsing 165 kB documents) would compete with the server's for the GIL.
    """
    import subprocess
    import sys

    probe = LoopProbe(wb.server.asyncio_loop)  # the StoppableThread of pn.serve(threaded)
    probe.watch_callbacks()
    time.sleep(0.2)
    t0 = time.perf_counter()
    token = wb.access.token if wb.access is not None else None
    p = subprocess.run([sys.executable, "-m", "tests.page_load_probe", "--clients", str(n),
                        "--port", str(wb.port)] + ([f"--token={token}"] if token else []),
                       capture_output=True, text=True, timeout=timeout + 60)
    t1 = time.perf_counter()
    time.sleep(0.1)
    probe.stop()
    if p.returncode != 0:
        raise RuntimeError(f"the clients failed: {p.stderr[-2000:]}")
    loads = json.loads(p.stdout.strip().splitlines()[-1])
    return {"loads": sorted(loads, key=lambda d: d.get("t_ready", 1e9)),
            "max_block_s": probe.max_block(t0, t1), "max_cpu_s": probe.max_cpu(t0, t1),
            "gc_cpu_s": probe.max_cpu(t0, t1, gc=True),
            "slowest": sorted(probe.callbacks, key=lambda x: -x[1])[:3], "wall_s": t1 - t0}


def idle_block(wb, seconds: float = 3.0) -> float:
    """The IO loop's longest block over ``seconds`` with no page loading: the noise floor
    (other processes on the machine, the solver's thread, the open sessions' refresh)."""
    probe = LoopProbe(wb.server.asyncio_loop)
    t0 = time.perf_counter()
    time.sleep(seconds)
    probe.stop()
    return probe.max_block(t0, time.perf_counter())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("n", nargs="?", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--token", default=None, help="the workbench's token (--clients)")
    ap.add_argument("-v", "--verbose", action="store_true", help="the slowest callbacks")
    ap.add_argument("--clients", type=int, default=0,
                    help="only open this many sessions on --port (a JSON list of their times)")
    a = ap.parse_args(argv)
    if a.clients:
        print(json.dumps(open_sessions(a.port, a.clients, token=a.token)))
        return 0
    import tempfile

    from app.server import start
    from tests.test_faults import _free_port_pair

    port = a.port or _free_port_pair()
    with tempfile.TemporaryDirectory() as d:
        wb = start("twisting_column", "127.0.0.1", port, export_dir=f"{d}/exports",
                   overrides={"resolution": 4, "twist_rate": 20.0, "t_end": 5000.0})
        try:
            wb.controller.ready(120)  # the first scene built (a new one redraws every tab)
            one = open_session(port)  # warm: the first page imports and compiles
            print(f"warm-up load: {json.dumps({k: round(v, 3) for k, v in one.items()})}")
            for r in range(a.repeat):
                floor = idle_block(wb)
                res = concurrent_loads(wb, a.n)
                ready = [d.get("t_ready", float("nan")) for d in res["loads"]]
                get = [d["t_get"] for d in res["loads"]]
                print(f"[{r}] {a.n} concurrent loads: GET {min(get):.2f}-{max(get):.2f} s, "
                      f"complete {min(ready):.2f}-{max(ready):.2f} s; IO loop's longest "
                      f"block {res['max_block_s']:.3f} s (idle before: {floor:.3f} s), "
                      f"its longest callback {res['max_cpu_s']:.3f} s CPU (panel's "
                      f"gc.collect: {res['gc_cpu_s']:.3f} s)", flush=True)
                if a.verbose:
                    for _, c, w, what in res["slowest"]:
                        print(f"    {c:.3f} s CPU, {w:.3f} s wall: {what}")
        finally:
            wb.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
