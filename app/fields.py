"""Colour fields for live frames: the fused observer `solver.observers.von_mises_and_pressure`."""

from solver.observers import von_mises_and_pressure as stress_fields  # noqa: F401
