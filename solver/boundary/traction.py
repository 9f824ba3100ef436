"""Nominal traction on a face (dead load in the reference configuration)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from solver.boundary.base import Boundary, Region, TimeFunction, register


@dataclass
class Traction:
    """Nominal traction ``t̄(t) = value · time(t)`` (Pa) on the face through ``point`` with
    outward ``normal``.

    Enters particle ``a`` as ``t̄ (N̄·A_a)`` with ``A_a`` the boundary area vector, on the
    particles within ``4h`` inside the face (``A_a`` spreads over a few layers with
    alternating sign) that are nearer to this face than to the opposite side of the body;
    ``region`` optionally restricts this to part of the face. A uniform stress with ``t̄ = P N̄`` on every face is then in exact equilibrium.
    """

    point: Sequence[float]
    normal: Sequence[float]
    value: Sequence[float]
    time: TimeFunction = field(default_factory=TimeFunction)
    region: Region | None = None
    name: str = "traction"


def traction_weights(ref, bc):
    """Particles loaded by a traction face and their weights ``N̄·A_a``.

    ``A_a`` is non-zero up to two kernel supports (``4h``) inside a face (the corrections
    of the first layers reach one support further), so the band is ``4h`` deep; a particle
    nearer to the opposite side of the body along ``N̄`` belongs to that side instead
    (thin bodies), and one exactly midway gets half.
    """
    n_ = np.asarray(bc.normal, float)
    n_ = n_ / np.linalg.norm(n_)
    s = ref.X @ n_
    d = float(np.asarray(bc.point, float) @ n_) - s  # depth below the face
    d_opp = s - (s.min() - 0.5 * ref.dx)  # height above the opposite side
    tol = 1e-9 * ref.dx
    sel = (d >= -tol) & (d <= 4.0 * ref.h) & (d <= d_opp + tol)
    if bc.region is not None:
        sel &= np.asarray(bc.region(ref.X), bool)
    idx = np.nonzero(sel)[0]
    w = ref.A[idx] @ n_
    w[np.abs(d[idx] - d_opp[idx]) <= tol] *= 0.5
    return idx, w


@register(Traction)
class Tractions(Boundary):
    """All traction faces: ``f_a += t̄(t) (N̄·A_a)`` into the external forces."""

    order = 10  # before body forces: the load sum keeps the order it always had
    has_loads = True

    def setup(self, sim):
        #: per record: (particle indices, weights N̄·A_a (m²)), fixed on the reference
        self.faces = [traction_weights(sim.ref, bc) for bc in self.records]

    def loads(self, sim, t, fext):
        for bc, (idx, w) in zip(self.records, self.faces, strict=True):
            tv = np.asarray(bc.value, float) * bc.time(t)
            fext[idx] += w[:, None] * tv[None, :]
