"""What every boundary-condition kind shares: time functions and the hook protocol.

A kind is one module of `solver.boundary`: its scene record (a dataclass a preset
builds) and a `Boundary` subclass registered for that record type with `register`. The
simulation groups a scene's records by kind (scene order kept within a kind), makes one
`Boundary` per kind present and calls the hooks below, kinds in ascending `Boundary.order`.
Every hook has a no-op default, so a kind implements only what it does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable, Sequence

import numpy as np

Region = Callable[[np.ndarray], np.ndarray]


@dataclass
class TimeFunction:
    """Piecewise-linear time dependence ``f(t)`` (dimensionless), constant beyond the table.

    Use `ramp_hold` for the common ramp-and-hold load, or give a table ``times``/``values``.
    """

    times: Sequence[float] = (0.0,)
    values: Sequence[float] = (1.0,)

    def __post_init__(self):
        t = np.asarray(self.times, float)
        if t.ndim != 1 or len(t) != len(self.values) or len(t) == 0:
            raise ValueError("time table: 'times' and 'values' must be 1-D of equal length > 0")
        if np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)):
            raise ValueError(f"time table: times must be finite and non-decreasing, got {list(t)}")

    @classmethod
    def ramp_hold(cls, t_ramp: float = 0.0, t_hold: float = math.inf) -> "TimeFunction":
        """0 → 1 linearly over ``t_ramp``, held for ``t_hold``, then released to 0."""
        if t_ramp < 0 or t_hold < 0:
            raise ValueError(f"ramp_hold: t_ramp={t_ramp}, t_hold={t_hold} must be >= 0")
        if t_ramp == 0.0:
            times, values = [0.0], [1.0]
        else:
            times, values = [0.0, t_ramp], [0.0, 1.0]
        if math.isfinite(t_hold):
            end = t_ramp + t_hold
            times += [end, end * (1 + 1e-12) + 1e-300]
            values += [1.0, 0.0]
        return cls(times, values)

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times, self.values))


#: record type -> `Boundary` subclass (filled by `register`)
KINDS: dict[type, type] = {}


def register(*record_types):
    """Class decorator: the `Boundary` subclass lowers records of ``record_types``."""

    def deco(cls):
        for rt in record_types:
            KINDS[rt] = cls
        cls.RECORDS = tuple(record_types)
        return cls

    return deco


class Boundary:
    """One boundary-condition kind of a running simulation, over all its records.

    Hooks (called by `solver.simulation.Simulation`):

    ``mirror_planes(records)`` (class method, before the reference is built)
        `solver.reference.MirrorPlane` s this kind adds (mirror ghosts).
    ``setup(sim)``
        on the reference configuration, after the reference and before the initial state.
    ``prescribe(mask)``
        mark the (N, 3) components whose velocity this kind prescribes.
    ``initial(sim)``
        on the initial state (t = 0).
    ``loads(sim, t, fext)``
        add external forces (N) at time ``t`` into ``fext`` (N, 3); only if ``has_loads``.
    ``gradient(sim, S, t, G, dF, dH, dJ)``
        after the velocity gradient ``G`` (N+G,3,3) and the rates ``dF``, ``dH``, ``dJ`` of
        state ``S`` at time ``t``, before anything reads them: add a boundary's terms.
    ``reactions(sim, S, t)``
        after the internal forces: remove what the constraint takes from ``sim._force``;
        returns the reaction's power on the body (W).
    ``impose(sim, U, t)``
        after a stage (state buffer ``U`` at time ``t``): impose the constraint; returns
        the work of the correction (J).
    ``advance(sim, t, dt)``
        after a whole step from ``t`` to ``t + dt``.
    ``changes(i, record)``, ``replace(i, record)``
        a live edit: record ``i`` of this kind checked against, then replaced by, a new one
        between two steps; its load data (``value``, ``velocity``, ``time``) may change,
        nothing else (`ReplaceRefused`).
    """

    RECORDS: tuple = ()
    order = 50  # hook order among kinds: loads are summed and constraints applied in it
    has_loads = False
    #: False where a kind's ``gradient`` hook has nothing to add in this scene (set in
    #: ``setup``): the hook is then not called at all (a stage's calls from Python count)
    has_gradient = True
    exerts_torque = False  # the angular-momentum projection is off where a kind does
    #: record fields a live edit may change (the rest is fixed at set-up)
    LIVE_FIELDS = ("value", "velocity", "time")

    def __init__(self, records):
        self.records = list(records)

    @classmethod
    def mirror_planes(cls, records):
        return []

    def setup(self, sim):
        pass

    def prescribe(self, mask):
        pass

    def initial(self, sim):
        pass

    def loads(self, sim, t, fext):
        pass

    def gradient(self, sim, S, t, G, dF, dH, dJ):
        pass

    def reactions(self, sim, S, t) -> float:
        return 0.0

    def impose(self, sim, U, t) -> float:
        return 0.0

    def advance(self, sim, t, dt):
        pass

    def changes(self, i, record):
        """The fields in which ``record`` differs from record ``i``; `ReplaceRefused` when it
        is of another type or differs in more than `LIVE_FIELDS` (a live edit's check)."""
        old = self.records[i]
        if type(record) is not type(old):
            raise ReplaceRefused(f"a {type(old).__name__} cannot become a {type(record).__name__}")
        changed = [f.name for f in fields(old) if not same_value(getattr(old, f.name), getattr(record, f.name))]
        fixed = [n for n in changed if n not in self.LIVE_FIELDS]
        if fixed:
            raise ReplaceRefused(f"it changes the {fixed[0]} of boundary condition "
                                 f"'{getattr(old, 'name', type(old).__name__)}'")
        return changed

    def replace(self, i, record):
        """Replace record ``i`` by ``record`` (checked by `changes`); returns the fields changed."""
        changed = self.changes(i, record)
        self.records[i] = record
        self.replaced(i, record)
        return changed

    def replaced(self, i, record):
        """Refresh what a kind derived from record ``i`` (default: nothing is cached)."""


class ReplaceRefused(ValueError):
    """A live record replacement that would change more than load data."""


def same_value(a, b) -> bool:
    """Whether two record field values are equal: regions (functions) are made anew by every
    build and count as equal; time functions compare by their tables, arrays element-wise,
    None only with None."""
    if isinstance(a, TimeFunction) and isinstance(b, TimeFunction):
        return a == b
    if callable(a) or callable(b):
        return True
    if a is None or b is None:
        return a is None and b is None
    try:
        return bool(np.array_equal(np.asarray(a, float), np.asarray(b, float)))
    except (TypeError, ValueError):
        return a == b
