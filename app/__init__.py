"""solidsph workbench (issue #4): a browser page over a background solver thread.

    solidsph serve [PRESET] [--host 127.0.0.1] [--port 8080]    # or: make serve PRESET=...
    python -m app.bench_stream [--particles 100000] [--seconds 20]  # streaming benchmark

* `app.controller` — `RunController`: owns the `Simulation` in a worker thread; commands in
  through a queue, live frames out through a latest-wins slot at a wall-clock rate, status
  and history for plots, live edits between two steps, export to netCDF and ParaView.
* `app.viewer` — `Viewer`: the viser 3-D view (float32 point cloud, colour fields).
* `app.server` — `serve`: the panel page (controls generated from the preset's parameters,
  status line, plots, export) with the viser view embedded (its port is PORT + 1).
* `app.fields` — fused colour fields for live frames.
* `app.bench_stream` — 100k particles streamed to a websocket client vs the headless rate.

The solver never imports app/.
"""
