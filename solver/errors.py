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


class OutputError(RuntimeError):
    """An output that could not be written (disk full, file-size limit, quota, I/O error).

    ``solidsph run`` exits with status 4; the result set keeps every frame completed before
    the fault and ``status = "failed: <message>"``. Attributes: ``path`` (the file),
    ``cause`` (e.g. ``"No space left on device"``)."""

    def __init__(self, path, cause):
        super().__init__(f"cannot write '{path}': {cause}")
        self.path = str(path)
        self.cause = str(cause)
