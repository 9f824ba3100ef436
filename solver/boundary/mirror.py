"""Symmetry and skew-symmetry planes, by mirror ghosts (`solver.reference`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from solver.boundary.base import Boundary, register


@dataclass
class Symmetry:
    """Symmetry plane (roller): zero normal velocity and shear traction, by mirror ghosts."""

    point: Sequence[float]
    normal: Sequence[float]
    name: str = "symmetry"


@dataclass
class SkewSymmetry:
    """Skew-symmetry plane: zero tangential velocity and normal traction, by mirror ghosts."""

    point: Sequence[float]
    normal: Sequence[float]
    name: str = "skew_symmetry"


@register(Symmetry, SkewSymmetry)
class MirrorPlanes(Boundary):
    """Mirror planes act through the ghosts the reference carries; no hook at run time.
    They exert torques on the body, so the angular-momentum projection is off with them."""

    order = 0
    exerts_torque = True
    LIVE_FIELDS = ()

    @classmethod
    def mirror_planes(cls, records):
        from solver.reference import MirrorPlane

        return [MirrorPlane(np.asarray(bc.point, float), np.asarray(bc.normal, float),
                            "symmetry" if isinstance(bc, Symmetry) else "skew")
                for bc in records]
