"""``python -m solver`` is the ``solidsph`` command."""

import sys

try:
    from solver.cli import main
except KeyboardInterrupt:  # Ctrl-C while the command line is still being imported
    import os

    # os._exit, not sys.exit: see `solver.cli.exit_interrupted` (CPython 3.11 would end with
    # SIGINT, status -2, when the interrupt passed through an exec of a string)
    print("interrupted", file=sys.stderr, flush=True)
    os._exit(130)

main()
