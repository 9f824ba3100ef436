"""Helpers shared by the benchmarks: output folder, Markdown tables, JSON, figures, machine.

Every benchmark returns a `Report`; `Report.save` writes ``<name>.md`` (the table(s), the
machine and the command), ``<name>.json`` (raw numbers) and the figures into the output
folder, and the table is printed.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent.parent


def set_threads(threads):
    """Set numba's thread count (None: leave the default); returns the count in force."""
    import numba

    if threads:
        numba.set_num_threads(int(threads))
    return numba.get_num_threads()


def loadavg():
    """1-minute load average (other processes share this machine's cores)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def machine():
    """A short description of this machine and software (for every report)."""
    import numba
    import numpy

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    commit = None
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        pass
    dirty = None
    try:
        st = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=5).stdout
        dirty = [ln[3:] for ln in st.splitlines() if ln.strip()]
    except (OSError, subprocess.SubprocessError):
        pass
    return {
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "modified_files": dirty,
        "cpu": cpu, "cores": os.cpu_count(), "memory_GiB": mem,
        "python": platform.python_version(), "numba": numba.__version__,
        "numpy": numpy.__version__, "numba_threads": numba.get_num_threads(),
        "loadavg_1min_at_start": loadavg(), "commit": commit,
    }


def fmt(x, digits=3):
    """A number for a table: None/NaN as '-', floats in 3 significant digits."""
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if not math.isfinite(x):
            return "-" if math.isnan(x) else ("inf" if x > 0 else "-inf")
        if x == 0:
            return "0"
        if 1e-3 <= abs(x) < 1e5:
            return f"{x:.{digits}g}"
        return f"{x:.{max(digits - 1, 1)}e}"
    return str(x)


def md_table(headers, rows):
    """A Markdown table; cells formatted with `fmt` unless already strings."""
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for r in rows:
        out.append("| " + " | ".join(c if isinstance(c, str) else fmt(c) for c in r) + " |")
    return "\n".join(out)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


@dataclass
class Report:
    """What a benchmark produced: Markdown text, raw data, figures (file name -> Figure)."""

    name: str
    markdown: str = ""
    data: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)
    status: int = 0

    def save(self, out_dir, argv=None, started=None, info=None):
        """Write ``<name>.md``, ``<name>.json`` and the figures into ``out_dir``; return paths.

        ``info``: `machine()` taken when the benchmark started (the commit and the load then);
        taken now when not given.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        info = dict(info) if info else machine()
        info["loadavg_1min_at_end"] = loadavg()
        if started is not None:
            info["wall_s"] = round(time.perf_counter() - started, 1)
        cmd = "solidsph " + " ".join(shlex.quote(a) for a in (argv or []))
        paths = []
        for fname, fig in self.figures.items():
            p = out / fname
            fig.savefig(p, dpi=80)
            paths.append(p)
            import matplotlib.pyplot as plt

            plt.close(fig)
        head = (f"Command: `{cmd}`  \nMachine: {info['cpu']}, {info['cores']} cores, "
                f"{info['memory_GiB']} GiB; numba {info['numba']} with {info['numba_threads']} "
                f"threads; load average {info['loadavg_1min_at_start']} at start, "
                f"{info['loadavg_1min_at_end']} at end (other processes share these cores); "
                f"{info['date']}, commit {info['commit']}"
                + (f" with uncommitted changes in {', '.join(info['modified_files'])}"
                   if info.get("modified_files") else "") + ".")
        figs = "".join(f"\n![{p.stem}]({p.name})" for p in paths)
        text = f"# solidsph bench {self.name}\n\n{head}\n\n{self.markdown}\n{figs}\n"
        (out / f"{self.name}.md").write_text(text)
        data = dict(self.data, machine=info, command=cmd)
        (out / f"{self.name}.json").write_text(json.dumps(_jsonable(data), indent=1))
        return [out / f"{self.name}.md", out / f"{self.name}.json"] + paths


def figure(nrows=1, ncols=1, w=6.0, h=4.0):
    """A matplotlib figure on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False)
    return fig, ax


def log(msg):
    """Progress on stderr (the table goes to stdout)."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- option types
def int_list(s):
    """``"4,8,16"`` -> ``[4, 8, 16]`` (an argparse type)."""
    import argparse

    try:
        return [int(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"value {s!r} is not a comma-separated list of integers") from None


def float_list(s):
    """``"0.3,0.7"`` -> ``[0.3, 0.7]`` (an argparse type)."""
    import argparse

    try:
        return [float(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"value {s!r} is not a comma-separated list of numbers") from None


def name_list(s):
    """``"pysph,lammps"`` -> ``["pysph", "lammps"]`` (an argparse type)."""
    return [x for x in s.split(",") if x]


def int_list_option(flag, help):
    """An option that takes ``N,N,...`` (default: None, the benchmark's own list)."""
    return ((flag,), dict(type=int_list, default=None, metavar="N,N,...", help=help))
