"""Rigid frictionless plane walls (impact, dies): unilateral contact."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from solver.boundary.base import Boundary, TimeFunction, register


@dataclass
class RigidWall:
    """A rigid frictionless plane wall that particles press against and can leave.

    ``point`` lies on the wall at ``t = 0`` and ``normal`` points from the wall into the
    body. The wall moves with velocity ``velocity · time(t)`` (m/s; a die). A particle is in
    contact when its centre is within ``Δx/2`` of the wall (the body's surface touches it)
    and it does not move away faster than the wall: then its normal velocity is the wall's
    and the normal force pressing it into the wall is taken by the wall (the reaction, an
    observer). ``region`` (reference positions -> mask) limits which particles can touch it;
    ``extent`` (current positions -> mask) limits where the wall is, e.g. the embossed part
    of a die.
    """

    point: Sequence[float]
    normal: Sequence[float]
    velocity: Sequence[float] = (0.0, 0.0, 0.0)
    time: TimeFunction = field(default_factory=TimeFunction)
    region: Callable | None = None
    extent: Callable | None = None
    name: str = "wall"


@dataclass
class WallState:
    """A running wall: its record, unit normal ``n``, point ``p0`` at t = 0, the distance it
    has moved (``offset``, m), the particles that may touch it (``idx``) and the reaction
    force on the body at the last stage (N, or N m-1 in 2-D)."""

    bc: RigidWall
    n: np.ndarray
    p0: np.ndarray
    idx: np.ndarray
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    reaction: np.ndarray = field(default_factory=lambda: np.zeros(3))


@register(RigidWall)
class RigidWalls(Boundary):
    """Contact with rigid walls: the pressing normal force is the wall's (``reactions``),
    contact particles move with the wall normally and none penetrates it (``impose``)."""

    order = 40  # after the prescribed velocities: their reaction reads the unconstrained force
    exerts_torque = True

    def setup(self, sim):
        N = sim.n
        self.walls = []
        for bc in self.records:
            n_ = np.asarray(bc.normal, float)
            n_ = n_ / np.linalg.norm(n_)
            cand = np.ones(N, bool) if bc.region is None else np.asarray(bc.region(sim.ref.X), bool)
            self.walls.append(WallState(bc, n_, np.asarray(bc.point, float), np.nonzero(cand)[0]))

    def replaced(self, i, record):
        self.walls[i].bc = record

    def state(self, sim, wall, t):
        """Wall position (a point on it) and velocity at time ``t`` within the current step."""
        bc = wall.bc
        vel = np.asarray(bc.velocity, float)
        vw = vel * bc.time(t)
        dtau = t - sim.t
        pos = wall.p0 + wall.offset
        if dtau:
            pos = pos + 0.5 * dtau * (vel * bc.time(sim.t) + vw)
        return pos, vw

    def contact(self, sim, wall, x, v, pos, vw):
        """Indices in contact: centre within Δx/2 of the wall, not separating faster than it."""
        idx = wall.idx
        n_ = wall.n
        gap = (x[idx] - pos) @ n_ - 0.5 * sim.ref.dx
        vrel = (v[idx] - vw) @ n_
        vtol = 1e-9 * (np.abs(vw).max() + sim.cs)
        touch = (gap <= 1e-9 * sim.ref.dx) & (vrel <= vtol)
        ext = wall.bc.extent
        if ext is not None:
            touch &= np.asarray(ext(x[idx]), bool)
        return idx[touch], gap[touch]

    def reactions(self, sim, S, t) -> float:
        """Remove the normal force pressing contact particles into each wall (the reaction).
        Returns the reactions' power on the body (W)."""
        power = 0.0
        x = S["x"]
        v = S["p"] / sim.material.rho
        for wall in self.walls:
            pos, vw = self.state(sim, wall, t)
            idx, _ = self.contact(sim, wall, x, v, pos, vw)
            n_ = wall.n
            fn = sim._force[idx] @ n_
            push = fn < 0.0
            sel = idx[push]
            removed = fn[push]
            sim._force[sel] -= removed[:, None] * n_[None, :]
            wall.reaction = -removed.sum() * n_
            power += float(wall.reaction @ vw)
        return power

    def impose(self, sim, U, t) -> float:
        """After a stage: contact particles move with the wall normally; none penetrates it.

        Returns the work of this correction's impulse, ``v_wall · Σ_a Ω_a Δp_a`` (J): the
        contact points move with the wall, so that is what the wall does on the body.
        """
        V = sim._views_of(U)
        rho = sim.material.rho
        work = 0.0
        for wall in self.walls:
            pos, vw = self.state(sim, wall, t)
            x, p = V["x"], V["p"]
            idx, gap = self.contact(sim, wall, x, p / rho, pos, vw)
            n_ = wall.n
            vn = p[idx] @ n_ / rho - vw @ n_
            corr = np.minimum(vn, 0.0)
            p[idx] -= rho * corr[:, None] * n_[None, :]
            work -= rho * float(np.dot(sim.ref.volume[idx], corr)) * float(vw @ n_)
            x[idx] -= np.minimum(gap, 0.0)[:, None] * n_[None, :]
        return work

    def advance(self, sim, t, dt):
        for wall in self.walls:
            pos, _ = self.state(sim, wall, t + dt)
            wall.offset = pos - wall.p0
