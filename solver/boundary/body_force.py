"""Body force per unit mass (gravity, a base acceleration)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from solver.boundary.base import Boundary, TimeFunction, register


@dataclass
class BodyForce:
    """Body force per unit mass ``b(t) = value · time(t)`` (m s-2), e.g. gravity."""

    value: Sequence[float]
    time: TimeFunction = field(default_factory=TimeFunction)
    name: str = "body_force"


@register(BodyForce)
class BodyForces(Boundary):
    """``f_a += m_a b(t)`` into the external forces."""

    order = 20
    has_loads = True

    def loads(self, sim, t, fext):
        for bc in self.records:
            b = np.asarray(bc.value, float) * bc.time(t)
            fext += sim.mass[:, None] * b[None, :]
