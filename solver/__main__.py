"""``python -m solver`` is the ``solidsph`` command."""

import sys

try:
    from solver.cli import main
except KeyboardInterrupt:  # Ctrl-C while the command line is still being imported
    print("interrupted", file=sys.stderr)
    sys.exit(130)

main()
