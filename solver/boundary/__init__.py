"""Boundary conditions as ingredients: one module per kind.

| module | records | what it does in the time loop |
|---|---|---|
| `traction` | `Traction` | external force ``t̄ (N̄·A_a)`` on a face (dead load) |
| `body_force` | `BodyForce` | external force ``m_a b(t)`` |
| `velocity` | `Velocity` | prescribed velocity: Dirichlet faces of the free-face closure (gradient penalty, Riemann face traction, its power) where the region is one layer at a closed face, else imposed after every stage (reaction power) |
| `mirror` | `Symmetry`, `SkewSymmetry` | mirror ghosts in the reference (no run-time hook) |
| `rigid_wall` | `RigidWall` | unilateral frictionless contact; reaction force and work |

The hooks and their order are in `solver.boundary.base.Boundary`. Adding a kind is one new
module here: its record dataclass and a `Boundary` subclass decorated with
``@register(Record)``; every module of this package is imported below, so nothing else
needs to know it (export the record from `solver.scene` if presets should find it there).
"""

from __future__ import annotations

import importlib
import pkgutil

from solver.boundary.base import KINDS, Boundary, ReplaceRefused, TimeFunction, register

for _m in pkgutil.iter_modules(__path__):
    if _m.name != "base":
        importlib.import_module(f"{__name__}.{_m.name}")

from solver.boundary.body_force import BodyForce  # noqa: E402
from solver.boundary.mirror import SkewSymmetry, Symmetry  # noqa: E402
from solver.boundary.rigid_wall import RigidWall  # noqa: E402
from solver.boundary.traction import Traction  # noqa: E402
from solver.boundary.velocity import Velocity  # noqa: E402

__all__ = ["KINDS", "BodyForce", "Boundary", "ReplaceRefused", "RigidWall", "SkewSymmetry",
           "Symmetry", "TimeFunction", "Traction", "Velocity", "lower", "register"]


def lower(records):
    """One `Boundary` per kind present in ``records`` (scene order kept within a kind),
    sorted by the kinds' ``order``. Unknown record types raise ``TypeError``."""
    groups: dict[type, list] = {}
    for bc in records:
        kind = KINDS.get(type(bc))
        if kind is None:
            raise TypeError(f"{type(bc).__name__} is not a boundary condition kind; allowed: "
                            f"{', '.join(sorted(t.__name__ for t in KINDS))}")
        groups.setdefault(kind, []).append(bc)
    return sorted((kind(recs) for kind, recs in groups.items()), key=lambda b: b.order)
