"""Prescribed velocity (strong: imposed after every stage), fixed supports included.

Energy: the constraint takes the internal force ``R`` of its entries (reaction power
``−v̄ · R``, in the stages like the right-hand side), and the work of the imposed velocity
change is counted once per step as the exact kinetic-energy change of the prescribed
entries (`imposed_work`), so that ``B − W_ext`` obeys the energy certificate however
``v̄(t)`` varies inside a step.
"""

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
def velocity_reaction(force, v, pidx, pcomp):
    """Reaction power ``−Σ v̄_c R_c`` of the prescribed entries (W): the constraint takes the
    internal force ``R`` (``force``, N) of its entries, which is then zeroed, so that the
    prescribed components change only where `impose_velocity` sets them."""
    power = 0.0
    for e in range(pidx.shape[0]):
        power -= v[pidx[e], pcomp[e]] * force[pidx[e], pcomp[e]]
    for e in range(pidx.shape[0]):
        force[pidx[e], pcomp[e]] = 0.0
    return power


@njit(nogil=True, cache=True)
def imposed_work(p, p_start, pidx, pcomp, volume, rho):
    """Work of the imposition over a step, ``Σ_(i,c) Ω_i (p_ic² − p⁰_ic²) / (2 ρ0)`` (J): the
    kinetic energy the prescribed entries gained since ``p_start`` (their momenta, kg m-2
    s-1, at the step's start, ``(n_entries,)``, overwritten with the present ones)."""
    w = 0.0
    for e in range(pidx.shape[0]):
        q = p[pidx[e], pcomp[e]]
        q0 = p_start[e]
        w += volume[pidx[e]] * (q * q - q0 * q0) / (2.0 * rho)
        p_start[e] = q
    return w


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
        # the velocity imposed at t = 0 is initial kinetic energy (in B(0)), not work
        self.p_start = np.ascontiguousarray(sim.p[self.pidx, self.pcomp])

    def impose(self, sim, U, t) -> float:
        # the work of these corrections is counted once per step, exactly, in `advance`
        p = sim._views_of(U)["p"]
        vals = self.vals
        for k, bc in enumerate(self.records):
            vals[k] = np.asarray(bc.value, float) * (sim.material.rho * bc.time(t))
        impose_velocity(p, self.pidx, self.pcomp, self.pbc, vals)
        return 0.0

    def reactions(self, sim, S, t) -> float:
        # the constraint takes the internal force of its entries: power −v̄ · R, integrated
        # with the stages' weights like the rest of the right-hand side
        return velocity_reaction(sim._force, sim._v_ext, self.pidx, self.pcomp)

    def advance(self, sim, t, dt):
        # The prescribed entries change only by imposition (their force is zeroed), so the
        # work of the imposed velocity change over the step is exactly their kinetic-energy
        # change, whatever v̄(t) does inside the step (a ramp's kink, a jump, a live edit).
        # The former trapezoidal ``v̄ m dv̄/dt`` missed a kink inside a step by O(m V²)
        # (kalthoff_winkler's 1 us ramp: +4.4 % of the work at 2 us).
        sim.external_work += imposed_work(sim.p, self.p_start, self.pidx, self.pcomp,
                                          sim.ref.volume, float(sim.material.rho))
