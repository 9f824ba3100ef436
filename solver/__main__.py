"""``python -m solver`` is the ``solidsph`` command."""

from solver.cli import main

main()
