"""The solver's exceptions (shared by the simulation and its ingredients)."""

from __future__ import annotations


class NumericalFailure(RuntimeError):
    """A numerical blow-up: NaN/inf, ``J <= 0`` or a collapsing time step.

    Attributes ``field``, ``particle``, ``time``, ``step`` locate it.
    """

    def __init__(self, message, field=None, particle=None, time=None, step=None):
        super().__init__(message)
        self.field = field
        self.particle = particle
        self.time = time
        self.step = step


class SceneError(ValueError):
    """A scene that cannot be built; the message names the parameter and what is allowed."""
