"""Prescribed velocity (strong: imposed after every stage), fixed supports included."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numba import njit

from solver.boundary.base import Boundary, Region, TimeFunction, register


@dataclass
class Velocity:
    """Prescribed velocity ``v̄(t) = value · time(t)`` (m/s) on ``region`` (strong, every stage).

    ``components`` selects which components are prescribed (default all); fixed is
    ``value = 0``.
    """

    region: Region
    value: Sequence[float] = (0.0, 0.0, 0.0)
    time: TimeFunction = field(default_factory=TimeFunction)
    components: Sequence[int] = (0, 1, 2)
    name: str = "velocity"


@njit(nogil=True, cache=True)
def impose_velocity(p, pidx, pcomp, pbc, vals):
    """Strong prescribed velocity: ``p[i, c] = vals[bc, c]`` for every prescribed entry."""
    for e in range(pidx.shape[0]):
        p[pidx[e], pcomp[e]] = vals[pbc[e], pcomp[e]]


@njit(nogil=True, cache=True)
def velocity_reaction(force, v, pidx, pcomp, pbc, rates, mass):
    """Reaction power ``Σ v̄_c (m dv̄_c/dt − R_c)`` of the prescribed entries, whose force is
    then zeroed (the constraint takes it). ``rates[bc, c]`` is ``dv̄_c/dt`` of each
    condition. Returns the power (W)."""
    power = 0.0
    for e in range(pidx.shape[0]):
        i = pidx[e]
        c = pcomp[e]
        power += v[i, c] * (mass[i] * rates[pbc[e], c] - force[i, c])
    for e in range(pidx.shape[0]):
        force[pidx[e], pcomp[e]] = 0.0
    return power


@register(Velocity)
class Velocities(Boundary):
    """All prescribed-velocity conditions, fused into flat (particle, component, condition)
    entries so that one small kernel imposes them all at every stage."""

    order = 30

    def setup(self, sim):
        X = sim.ref.X
        self.sets = []  # per record: (particle indices, components)
        ent = []
        for k, bc in enumerate(self.records):
            idx = np.nonzero(np.asarray(bc.region(X), bool))[0]
            comps = np.asarray(bc.components, np.int64)
            self.sets.append((idx, comps))
            ent += [(i, c, k) for i in idx for c in comps]
        arr = np.array(ent, np.int64).reshape(-1, 3)
        self.pidx, self.pcomp, self.pbc = (np.ascontiguousarray(arr[:, j]) for j in range(3))
        self.vals = np.zeros((max(1, len(self.records)), 3))

    def prescribe(self, mask):
        for idx, comps in self.sets:
            mask[np.ix_(idx, comps)] = True

    def initial(self, sim):
        self.impose(sim, sim.U, 0.0)

    def impose(self, sim, U, t) -> float:
        p = sim._views_of(U)["p"]
        vals = self.vals
        for k, bc in enumerate(self.records):
            vals[k] = np.asarray(bc.value, float) * (sim.material.rho * bc.time(t))
        impose_velocity(p, self.pidx, self.pcomp, self.pbc, vals)
        return 0.0

    def reactions(self, sim, S, t) -> float:
        # reaction power of the constraints: v̄ · (Ω ṗ̄ − R_int), with ṗ̄ from the table
        rates = self.vals
        eps = 1e-9 * max(1e-6, abs(t))
        for k, bc in enumerate(self.records):
            if t > eps:
                dv = (bc.time(t + eps) - bc.time(t - eps)) / (2 * eps)
            else:
                dv = (bc.time(t + eps) - bc.time(t)) / eps
            rates[k] = np.asarray(bc.value, float) * dv
        return velocity_reaction(sim._force, sim._v_ext, self.pidx, self.pcomp, self.pbc, rates,
                                 sim.mass)
