"""``solidsph bench <name>``: benchmarks that write a Markdown table, PNG figures and a JSON
of the raw numbers into an output folder (default ``bench-out/<name>/``) and print the table.

Modules: `convergence`, `work_precision` (with `peers`: PySPH and LAMMPS in their own virtual
environments), `stability`, `scaling`, `features`; the older ``throughput`` benchmark stays
in `solver.bench`. Shared helpers (output folder, tables, machine description) are in
`solver.benchmarks.common`.
"""

NAMES = ("throughput", "convergence", "work-precision", "stability", "scaling", "features")
