"""``solidsph bench <name>``: benchmarks by registry.

Each benchmark is one module of this package that declares what the command line needs:

``HELP``
    one line for ``solidsph bench --help``;
``OPTIONS``
    its own options, ``((flags...), argparse keyword arguments)`` pairs (``--out``,
    ``--threads`` and ``--tiny`` are common to all and added by the CLI);
``from_args(args)``
    runs it from the parsed options and returns a `common.Report` (written to ``--out``,
    default ``bench-out/<name>/``: a Markdown table, PNG figures and a JSON of the raw
    numbers) or, with ``WRITES_REPORT = False``, an exit status after printing its table.

Adding a benchmark is one new module and one line in `BENCHMARKS`. Shared helpers (output
folder, tables, machine description, list parsers) are in `solver.benchmarks.common`. The
modules are imported only when a ``bench`` command is parsed (they pull in numba).
"""

from __future__ import annotations

import importlib

#: name on the command line -> module of this package
BENCHMARKS = {
    "throughput": "throughput",
    "convergence": "convergence",
    "work-precision": "work_precision",
    "stability": "stability",
    "scaling": "scaling",
    "features": "features",
    "fracture": "fracture",
    "profile": "profile",
}

NAMES = tuple(BENCHMARKS)


def load(name: str):
    """The module of benchmark ``name`` (KeyError for an unknown name)."""
    return importlib.import_module(f"solver.benchmarks.{BENCHMARKS[name]}")
