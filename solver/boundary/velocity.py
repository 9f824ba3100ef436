"""Prescribed velocity, fixed supports included: a Dirichlet face of the free-face closure
where there is one, else imposed strongly after every stage.

Dirichlet faces (issue 13 item 2). On a body closed by `solver.boundary.faces` (lattice,
no fracture) the free lattice faces ``f`` owned by a region's particles, with the particle
behind them (along the inward normal) outside the region, are faces of the closure: they
belong to ``E = Rᵀ B R``. For a prescribed component ``c`` such a face is a Dirichlet face
of the same summation-by-parts operator (simultaneous approximation terms, Carpenter,
Gottlieb & Abarbanel, J. Comput. Phys. 111, 1994; Mattsson, J. Sci. Comput. 51, 2012):

    Ω_a dF_a/dt = (Q v)_a + Σ_f r_fa (v̄_f − (R v)_f) ⊗ |A_f| N_f          (gradient penalty)
    Ω_a dp_a/dt = −(Qᵀ P)_a + Σ_f r_fa t*_f |A_f|                          (momentum)
    t*_f = (R P)_f N_f + Z (v̄_f − (R v)_f)                                (face traction)

(component ``c`` only; ``r_f = (3/2, −1/2)`` on the owner and the particle behind it, or 1
on an owner alone; ``Z = ρ0 c_p`` for the normal component, ``ρ0 c_s`` for a tangential
one: the acoustic Riemann solver between the extrapolated face state and the prescribed
velocity). The strain rate sees the prescribed face velocity, the momentum the traction
extrapolated to the face (``−Qᵀ P`` subtracts ``Rᵀ B R P``, the face term of a free face;
adding it back leaves the linearly exact divergence ``Q P``), so a uniform state with
``v = v̄`` is steady in every layer and the layer's particles move by their equations
instead of as a rigid slab. The other components of the face stay traction-free.

Energy. With ``Σ_a v_a·(−Qᵀ P)_a + Σ_a P_a : (Q v)_a = 0`` (any pair vectors), the
penalties give ``d/dt (K + Π) = Σ_f t*_f·v̄_f |A_f| − Σ_f Z |v̄_f − (R v)_f|² |A_f| − D``:
the face's work is ``t*·v̄`` at the face (counted, per stage, as the external power
`dirichlet_traction` returns, integrated with the stages' weights like every other
power), the rest dissipates (``Z > 0``, ``D ≥ 0`` the upwind term): the ballistic energy
minus the work can only decay, the argument of the free faces (solver.boundary.faces).

Strong imposition (all other entries: fracture scenes, particle sets off a lattice, region
particles with no Dirichlet face). The constraint takes the internal force ``R`` of its
entries (reaction power ``−v̄ · R``, in the stages like the right-hand side), and the work
of the imposed velocity change is counted once per step as the exact kinetic-energy change
of the prescribed entries (`imposed_work`), so that ``B − W_ext`` obeys the energy
certificate however ``v̄(t)`` varies inside a step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numba import njit

from solver.boundary.base import Boundary, Region, TimeFunction, register
from solver.tensor import cofactor3

#: the Riemann term ``Z (v̄ − R v)`` in the Dirichlet faces' traction; False (central faces,
#: for comparison only) creates energy in the time integration (docs/method-decisions.md)
RIEMANN = True


@dataclass
class Velocity:
    """Prescribed velocity ``v̄(t) = value · time(t)`` (m/s) on ``region``.

    ``components`` selects which components are prescribed (default all); fixed is
    ``value = 0``. A region one particle layer deep at a face of a closed lattice body is a
    Dirichlet face (``v̄`` holds at the face, module docstring); any other region is imposed
    strongly after every stage.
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


@njit(inline="always")
def _face_velocity(v, a, b, c):
    """``(R v)_f``, component ``c``: the linear extrapolation ``(3/2) v_a − (1/2) v_b`` to the
    face of owner ``a`` with ``b`` behind it, or ``v_a`` where there is no ``b`` (``b < 0``)."""
    if b < 0:
        return v[a, c]
    return 1.5 * v[a, c] - 0.5 * v[b, c]


@njit(nogil=True, cache=True)
def dirichlet_gradient(fo, fi, fvec, fc, fbc, frow, vals, v, vol, dG):
    """The gradient penalty ``Ω_a⁻¹ Σ_f r_fa (v̄_f − (R v)_f) ⊗ |A_f| N_f`` (s-1) of the
    Dirichlet faces (module docstring) into ``dG`` (n_rows, 3, 3), zeroed here.

    Faces ``f`` (F,): owner ``fo``, the particle behind it ``fi`` (−1: none), area vector
    ``fvec`` (F,3) (m^(d−1)), component ``fc``, condition ``fbc``, and ``frow`` (F,2) the rows
    of ``dG`` of owner and behind. ``vals`` (K,3) the conditions' ``v̄`` (m/s), ``v`` (N+G,3)
    the velocities, ``vol`` (N,) the volumes. Serial: a scatter over a few faces."""
    dG[:] = 0.0
    for f in range(fo.shape[0]):
        a, b, c = fo[f], fi[f], fc[f]
        w = vals[fbc[f], c] - _face_velocity(v, a, b, c)
        ra = 1.0 if b < 0 else 1.5
        for j in range(3):
            dG[frow[f, 0], c, j] += ra * w * fvec[f, j] / vol[a]
            if b >= 0:
                dG[frow[f, 1], c, j] -= 0.5 * w * fvec[f, j] / vol[b]


@njit(nogil=True, cache=True)
def add_gradient(rows, dG, F, H, carry_H, carry_J, G, dF, dH, dJ):
    """Add ``dG`` (n_rows,3,3) of particles ``rows`` to the velocity gradient ``G`` and the
    geometric rates: ``dF += dG``, ``dH += F ⨯ dG = cof(F + dG) − cof F − cof dG`` (the
    cofactor is quadratic), ``dJ += H : dG`` (``cof F : dG`` where ``H`` is not carried)."""
    c1 = np.empty((3, 3))
    c2 = np.empty((3, 3))
    c3 = np.empty((3, 3))
    Fg = np.empty((3, 3))
    for m in range(rows.shape[0]):
        a = rows[m]
        for i in range(3):
            for j in range(3):
                G[a, i, j] += dG[m, i, j]
                dF[a, i, j] += dG[m, i, j]
        if carry_H:
            for i in range(3):
                for j in range(3):
                    Fg[i, j] = F[a, i, j] + dG[m, i, j]
            cofactor3(Fg, c1)
            cofactor3(F[a], c2)
            cofactor3(dG[m], c3)
            for i in range(3):
                for j in range(3):
                    dH[a, i, j] += c1[i, j] - c2[i, j] - c3[i, j]
        if carry_J:
            if carry_H:
                for i in range(3):
                    for j in range(3):
                        c2[i, j] = H[a, i, j]
            else:
                cofactor3(F[a], c2)
            s = 0.0
            for i in range(3):
                for j in range(3):
                    s += c2[i, j] * dG[m, i, j]
            dJ[a] += s


@njit(nogil=True, cache=True)
def dirichlet_traction(fo, fi, fvec, fc, fbc, fz, vals, v, P, force):
    """The Dirichlet faces' momentum ``Σ_f r_fa t*_f |A_f|`` into ``force`` (N) and their
    power ``Σ_f v̄_f·t*_f |A_f|`` (W), with ``t*_f = (R P)_f N_f + Z_f (v̄_f − (R v)_f)``
    (component ``fc``; ``fz`` (F,) the impedance ``Z_f |A_f|``, kg s-1 m^(d−3)). Arrays as in
    `dirichlet_gradient`; ``P`` (N+G,3,3) the first Piola stress (Pa)."""
    power = 0.0
    for f in range(fo.shape[0]):
        a, b, c = fo[f], fi[f], fc[f]
        vb = vals[fbc[f], c]
        t = fz[f] * (vb - _face_velocity(v, a, b, c))
        for j in range(3):
            if b < 0:
                t += P[a, c, j] * fvec[f, j]
            else:
                t += (1.5 * P[a, c, j] - 0.5 * P[b, c, j]) * fvec[f, j]
        if b < 0:
            force[a, c] += t
        else:
            force[a, c] += 1.5 * t
            force[b, c] -= 0.5 * t
        power += vb * t
    return power


def dirichlet_faces(sim, sets):
    """The Dirichlet faces of the prescribed regions (module docstring), or None where the
    body is not closed by the free-face closure.

    ``sets``: per condition ``(particle indices, components)``. Returns ``(fo, fi, fvec, fc,
    fbc)`` (one row per face and prescribed component) and ``weak`` (N, 3) bool, the entries
    the faces prescribe (those are no longer imposed)."""
    from solver.boundary.faces import lattice_faces, on_lattice

    ref, scene = sim.ref, sim.scene
    N, dim = ref.n, ref.dim
    if not (scene.close_faces and scene.fracture is None and on_lattice(ref.Xall, ref.dx, dim)):
        return None
    owner, inner, vec = lattice_faces(ref.X, ref.Xall, N, ref.dx, dim)
    if owner.size == 0:
        return None
    # the closure is in force where A_a = Σ_f r_fa |A_f| N_f (its identity A = E 1); a failed
    # solve (RuntimeWarning, the kernel's pair vectors kept) leaves the strong imposition
    A = np.zeros((N, 3))
    np.add.at(A, owner, np.where(inner[:, None] < 0, 1.0, 1.5) * vec)
    np.add.at(A, inner[inner >= 0], -0.5 * vec[inner >= 0])
    if np.abs(A - ref.A).max() > 1e-6 * ref.dx ** (dim - 1):
        return None
    rows = []
    weak = np.zeros((N, 3), bool)
    for k, (idx, comps) in enumerate(sets):
        region = np.zeros(N, bool)
        region[idx] = True
        behind = np.where(inner >= 0, region[np.maximum(inner, 0)], False)
        for f in np.nonzero(region[owner] & ~behind)[0]:
            for c in comps:
                if c < dim:
                    rows.append((f, int(c), k))
                    weak[owner[f], c] = True
    if not rows:
        return None
    r = np.array(rows, np.int64)
    f = r[:, 0]
    return (np.ascontiguousarray(owner[f]), np.ascontiguousarray(inner[f]),
            np.ascontiguousarray(vec[f]), np.ascontiguousarray(r[:, 1]),
            np.ascontiguousarray(r[:, 2])), weak


@register(Velocity)
class Velocities(Boundary):
    """All prescribed-velocity conditions: their Dirichlet faces (``faces``: owner, behind,
    area vector, component, condition per row; None if there are none) and the remaining
    strong entries, fused into flat (particle, component, condition) arrays so that one
    small kernel imposes them all at every stage."""

    order = 30

    def setup(self, sim):
        X = sim.ref.X
        self.sets = []  # per record: (particle indices, components)
        for bc in self.records:
            idx = np.nonzero(np.asarray(bc.region(X), bool))[0]
            self.sets.append((idx, np.asarray(bc.components, np.int64)))
        self.vals = np.zeros((max(1, len(self.records)), 3))
        found = dirichlet_faces(sim, self.sets)
        weak = np.zeros((sim.ref.n, 3), bool)
        self.faces = None
        if found is not None:
            self.faces, weak = found
            fo, fi, fvec, fc, _ = self.faces
            rho = float(sim.material.rho)
            from solver.materials import wave_speeds

            cp, cs = wave_speeds(sim.material)[:2]
            axis = np.argmax(np.abs(fvec), axis=1)
            z = np.where(axis == fc, rho * cp, rho * cs) * np.linalg.norm(fvec, axis=1)
            self.fz = np.ascontiguousarray(z if RIEMANN else 0.0 * z)
            # rows of the gradient penalty: the owners and the particles behind them
            self.rows = np.unique(np.concatenate([fo, fi[fi >= 0]]))
            row_of = np.full(sim.ref.n, -1, np.int64)
            row_of[self.rows] = np.arange(self.rows.size)
            behind = np.where(fi >= 0, row_of[np.maximum(fi, 0)], -1)
            self.frow = np.ascontiguousarray(np.stack([row_of[fo], behind], axis=1))
            self.dG = np.zeros((self.rows.size, 3, 3))
        self.has_gradient = self.faces is not None  # the penalty is the faces' only
        ent = [(i, c, k) for k, (idx, comps) in enumerate(self.sets) for i in idx for c in comps
               if not weak[i, c]]
        arr = np.array(ent, np.int64).reshape(-1, 3)
        self.pidx, self.pcomp, self.pbc = (np.ascontiguousarray(arr[:, j]) for j in range(3))
        # the strong entries as flat indices into the state buffer (momenta) and into the
        # (conditions, 3) value table, for the integrator's stage sweeps (`strong_entries`)
        self._flat = sim.layout.offset("p") + 3 * self.pidx + self.pcomp
        self._flat_val = 3 * self.pbc + self.pcomp
        self._val = np.zeros(self.pidx.size)

    def prescribe(self, mask):
        for idx, comps in self.sets:
            mask[np.ix_(idx, comps)] = True

    def _values(self, t, scale=1.0):
        # v̄ · scale per condition (scale = ρ0: momenta, rounded as the imposition always was)
        vals = self.vals
        for k, bc in enumerate(self.records):
            vals[k] = np.asarray(bc.value, float) * (scale * bc.time(t))
        return vals

    def initial(self, sim):
        self.impose(sim, sim.U, 0.0)
        # the velocity imposed at t = 0 is initial kinetic energy (in B(0)), not work
        self.p_start = np.ascontiguousarray(sim.p[self.pidx, self.pcomp])

    def impose(self, sim, U, t) -> float:
        # the work of these corrections is counted once per step, exactly, in `advance`
        if self.pidx.size:
            p = sim._views_of(U)["p"]
            impose_velocity(p, self.pidx, self.pcomp, self.pbc,
                            self._values(t, sim.material.rho))
        return 0.0

    def strong_entries(self, sim, t):
        """``(idx, val)``: the strong entries as flat indices into the state buffer and the
        momenta ``ρ0 v̄(t)`` they take (what `impose` writes, the same values bit for bit),
        for the integrator to write in its stage sweeps. No work is counted here (`advance`)."""
        if not self.pidx.size:
            return self._flat, self._val
        vals = self._values(t, sim.material.rho)
        np.take(vals.reshape(-1), self._flat_val, out=self._val)
        return self._flat, self._val

    def gradient(self, sim, S, t, G, dF, dH, dJ):
        # the Dirichlet faces' penalty: the strain rate sees the prescribed face velocity
        if self.faces is None:
            return
        fo, fi, fvec, fc, fbc = self.faces
        dirichlet_gradient(fo, fi, fvec, fc, fbc, self.frow, self._values(t), sim._v_ext,
                           sim.ref.volume, self.dG)
        H = S.get("H", sim._dummy3x3)
        add_gradient(self.rows, self.dG, S["F"], H, sim.carry_H, sim.carry_J, G, dF, dH, dJ)

    def reactions(self, sim, S, t) -> float:
        # the constraint takes the internal force of its entries: power −v̄ · R, integrated
        # with the stages' weights like the rest of the right-hand side
        return self.face_reactions(sim, S, t) + velocity_reaction(sim._force, sim._v_ext,
                                                                  self.pidx, self.pcomp)

    def face_reactions(self, sim, S, t) -> float:
        """The Dirichlet faces' part of `reactions` (0.0 without faces): their traction
        ``t*`` into ``sim._force`` and its power ``t*·v̄`` (W), the face's work. It comes
        first, so that a strong entry behind a face takes it with its reaction."""
        if self.faces is None:
            return 0.0
        fo, fi, fvec, fc, fbc = self.faces
        return 0.0 + dirichlet_traction(fo, fi, fvec, fc, fbc, self.fz, self._values(t),
                                        sim._v_ext, sim.disc.P_ext, sim._force)

    def reaction_entries(self):
        """``(pidx, pcomp)``: the strong entries whose whole internal force the constraint
        takes (`velocity_reaction`), for `solver.discretisation.assemble_rates` to take
        when no other constraint's reaction follows (the rest is `face_reactions`)."""
        return self.pidx, self.pcomp

    def advance(self, sim, t, dt):
        # The prescribed entries change only by imposition (their force is zeroed), so the
        # work of the imposed velocity change over the step is exactly their kinetic-energy
        # change, whatever v̄(t) does inside the step (a ramp's kink, a jump, a live edit).
        # The former trapezoidal ``v̄ m dv̄/dt`` missed a kink inside a step by O(m V²)
        # (kalthoff_winkler's 1 us ramp: +4.4 % of the work at 2 us).
        sim.external_work += imposed_work(sim.p, self.p_start, self.pidx, self.pcomp,
                                          sim.ref.volume, float(sim.material.rho))
