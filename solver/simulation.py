"""Lowering a `Scene` to arrays and kernels: the right-hand side and the per-step work.

The simulation assembles its ingredients and is the system the time integrator marches:

* the state (`solver.state.StateLayout`): one flat float64 buffer ``U`` with named views,
  laid out from what the formulation and the material declare (``x``, ``p``, ``F``; ``H``,
  ``J`` when the material reads them);
* the boundary conditions (`solver.boundary`): one `Boundary` per kind present, whose hooks
  set up on the reference, add loads to the right-hand side, take constraint reactions,
  impose after a stage and advance after a step;
* fracture (`solver.fracture.crack`): the crack state and the step after each time step;
* time integration, time-step control and the callback schedule (`solver.integrator`).
"""

from __future__ import annotations

import math
import time as _time

import numpy as np
from numba import njit, prange

from solver import boundary as BC
from solver import integrator as I
from solver import materials as M
from solver.errors import NumericalFailure, SceneError  # noqa: F401 - re-exported
from solver.fracture import crack as FR
from solver.integrator import Callback  # noqa: F401 - part of this module's interface
from solver.materials.plasticity import plastic_commit
from solver.reference import build_reference
from solver.rhs import (
    Constant,
    NoUpwind,
    Plane2,
    Reconstruct,
    ReconstructLimited,
    ReferenceNormal,
    Space3,
    SpatialNormal,
    Upwind,
    angular_projection,
    ghost_scalars,
    ghost_tensors,
    ghost_vectors,
    gradient_pass,
    j_dissipation_pass,
    limiter_pass,
    momentum_pass,
    particle_pass,
    volumetric_stress_pass,
)
from solver.scene import Scene
from solver.state import StateLayout


@njit(nogil=True, cache=True)
def _assemble_rates(force, vol, v, dp, dx):
    """``dp = force / Ω`` and ``dx = v`` (the momentum and position rates)."""
    for a in range(dp.shape[0]):
        for c in range(3):
            dp[a, c] = force[a, c] / vol[a]
            dx[a, c] = v[a, c]


@njit(parallel=True, nogil=True, cache=True)
def _energy_density(mat, F, H, J, Cp_inv, eps_p, out):
    n = F.shape[0]
    hs = 1 if H.shape[0] == n else 0
    js = 1 if J.shape[0] == n else 0
    ps = 1 if eps_p.shape[0] == n else 0
    for a in prange(n):
        out[a] = M.energy_with_state(mat, F[a], H[a * hs], J[a * js], Cp_inv[a * ps], eps_p[a * ps])


@njit(parallel=True, nogil=True, cache=True)
def _discrete_gradient(indptr, nbr, Xab, vol, u_ext, F):
    """``F_a = I + Ω_a⁻¹ Σ_b (u_b − u_a) ⊗ X_ab`` (the discrete gradient of positions)."""
    n = indptr.shape[0] - 1
    for a in prange(n):
        for i in range(3):
            for j in range(3):
                F[a, i, j] = 1.0 if i == j else 0.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            for i in range(3):
                du = u_ext[b, i] - u_ext[a, i]
                for j in range(3):
                    F[a, i, j] += du * Xab[k, j] / vol[a]


def _as_field(value, X, shape, name):
    if value is None:
        return np.zeros((X.shape[0],) + shape)
    arr = np.asarray(value(X) if callable(value) else value, dtype=float)
    if arr.shape != (X.shape[0],) + shape:
        raise SceneError(f"{name}: expected shape {(X.shape[0],) + shape}, got {arr.shape}")
    return arr.copy()


#: attributes of the crack state that a simulation shows as its own (observers, tests)
_CRACK_ATTRS = {"crack": "crack", "crack_normal": "crack_normal", "crack_time": "crack_time",
                "cut": "cut", "fracture_energies": "energies", "crack_debt": "debt",
                "fracture_log": "log", "crack_tips": "tips", "precut_pairs": "precut_pairs",
                "E_prime": "E_prime", "_mate": "mate"}


class Simulation:
    """A lowered, runnable scene.

    Attributes
    ----------
    t : float, simulated time (s); ``step_count`` : int; ``dt`` : last step (s)
    x, p, F : views of the state buffer, shapes (N,3), (N,3), (N,3,3); ``H``, ``J`` when carried
    ref : `solver.reference.Reference`
    boundaries : list of `solver.boundary.Boundary`, one per kind present, in hook order
    cracks : `solver.fracture.crack.CrackState` when the scene has fracture
    external_work : float, work of tractions, body forces and prescribed velocities (J)
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self._validate(scene)
        mat = scene.material
        self.material = mat
        self.dim = scene.dim
        try:
            self.boundaries = BC.lower(scene.boundaries)
        except TypeError as e:
            raise SceneError(f"parameter 'boundaries': {e}") from None
        planes = [pl for b in self.boundaries for pl in b.mirror_planes(b.records)]
        try:
            self.ref = build_reference(scene.X, scene.volume, scene.dx, scene.dim, scene.h_factor, planes)
        except ValueError as e:
            raise SceneError(str(e)) from None
        ref = self.ref
        N = ref.n
        self.n = N
        # fracture: notches and pre-cracks cut pairs before anything reads the pair vectors
        self.fracture = scene.fracture
        self.cracks = FR.setup(self) if self.fracture is not None else None
        self.body = np.zeros(N, np.int64) if scene.body is None else np.asarray(scene.body, np.int64)
        self.mass = mat.rho * ref.volume
        # ---- state layout: only the fields the material reads
        self.carry_H = M.needs_H(mat)
        self.carry_J = M.needs_J(mat)
        self.layout = StateLayout.assemble(N, carry_H=self.carry_H, carry_J=self.carry_J)
        size = self.layout.size
        self.U = np.zeros(size)
        self._dU = np.zeros(size)
        self._U0 = np.zeros(size)
        self._views = self.layout.views(self.U)
        self._rate_views = self.layout.views(self._dU)
        self._views0 = self.layout.views(self._U0)
        # dummies for fields the material does not read
        self._dummy3x3 = np.zeros((1, 3, 3))
        self._dummy1 = np.ones(1)
        # internal variables (plasticity): frozen in the stages, committed once per step
        self.plastic = M.is_plastic(mat)
        if self.plastic:
            self.Cp_inv = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
            self.eps_p = np.zeros(N)
        else:
            self.Cp_inv = np.broadcast_to(np.eye(3), (1, 3, 3)).copy()
            self.eps_p = np.zeros(1)
        self.plastic_work = 0.0
        # ---- feature records (compile-time dispatch)
        st = scene.stabilisation
        cp, cs = M.wave_speeds(mat)
        self.cp, self.cs = cp, cs
        self._stab = Upwind(mat.rho, cp, cs, float(st.scale)) if st.kind == "upwind" else NoUpwind(0.0, 0.0, 0.0, 0.0)
        if not st.reconstruction:
            self._recon = Constant(0.0)
        else:
            self._recon = ReconstructLimited(0.0) if st.limiter else Reconstruct(0.0)
        spatial = st.spatial_normal
        if spatial is None:
            spatial = not M.is_small_strain(mat)
        self._normal = SpatialNormal(0.0) if (spatial and st.kind == "upwind") else ReferenceNormal(0.0)
        self._space = Space3(0.0) if self.dim == 3 else Plane2(0.0)
        NG = ref.Xall.shape[0]
        self._v_ext = np.zeros((NG, 3))
        self._P_ext = np.zeros((NG, 3, 3))
        self._G_ext = np.zeros((NG, 3, 3))
        self._Hn_ext = np.zeros((NG, 3, 3)) if isinstance(self._normal, SpatialNormal) else self._dummy3x3
        self._phi = np.ones(NG) if (st.limiter and st.reconstruction) else self._dummy1
        self._sJ = np.zeros(NG) if (st.j_dissipation and self.carry_J) else None
        self._force = np.zeros((N, 3))
        self._fext = np.zeros((N, 3))
        self._fzero = np.zeros((N, 3))
        self.angular = bool(scene.angular_projection) and st.kind == "upwind"
        self._fdiss = np.zeros((1, 3))
        # ---- boundary conditions on the reference
        prescribed = np.zeros((N, 3), bool)
        for b in self.boundaries:
            b.setup(self)
            b.prescribe(prescribed)
        self.prescribed = prescribed
        self.free = ~prescribed.any(axis=1)
        self._loads = [b for b in self.boundaries if b.has_loads]
        # Angular-momentum projection (method.md §4). A free body: the whole internal force
        # is made torque-free about x̂ (its rate is then the exact external torque). With
        # prescribed velocities the supports exert an unknown torque through the internal
        # forces, so only the upwind forces are made torque-free over the free particles.
        # Mirror planes and walls exert torques of their own: the projection is switched off
        # there (forcing torque-freedom pumps energy in, tests/test_physics.py).
        self.angular_mode = None
        if self.angular:
            if any(b.exerts_torque for b in self.boundaries):
                self.angular = False
            elif prescribed.any():
                self.angular_mode = "dissipation"
                self._fdiss = np.zeros((N, 3))
            else:
                self.angular_mode = "internal"
        self._has_fext = bool(self._loads)
        self._step_rule = I.INTEGRATORS[scene.integrator]
        self._initial_state(scene)

    def _initial_state(self, scene):
        ref, N, mat = self.ref, self.n, self.material
        X = ref.X
        u0 = _as_field(scene.initial_displacement, X, (3,), "initial_displacement")
        v0 = _as_field(scene.initial_velocity, X, (3,), "initial_velocity")
        if self.dim == 2:
            u0[:, 2] = 0.0
            v0[:, 2] = 0.0
        self.x[:] = X + u0
        self.p[:] = mat.rho * v0
        if scene.initial_F is not None:
            self.F[:] = _as_field(scene.initial_F, X, (3, 3), "initial_F")
        else:
            u_ext = np.zeros((ref.Xall.shape[0], 3))
            u_ext[:N] = u0
            ghost_vectors(N, ref.ghost_src, ref.ghost_S, u_ext)
            _discrete_gradient(ref.indptr, ref.nbr, ref.Xab, ref.volume, u_ext, self.F)
        if self.carry_H:
            self.H[:] = np.linalg.det(self.F)[:, None, None] * np.linalg.inv(self.F).transpose(0, 2, 1)
        if self.carry_J:
            self.J[:] = np.linalg.det(self.F)
        self.t = 0.0
        self.step_count = 0
        self.dt = 0.0
        self.external_work = 0.0
        self.wall_time = 0.0
        self._dt0 = None
        self.stop_requested = False
        self._scan_cache = None
        for b in self.boundaries:
            b.initial(self)

    # ------------------------------------------------------------------ layout
    def _views_of(self, buf):
        """Views of the persistent buffers are made once (per-stage overhead, small scenes)."""
        if buf is self.U:
            return self._views
        if buf is self._dU:
            return self._rate_views
        if buf is self._U0:
            return self._views0
        return self.layout.views(buf)

    def views(self, buf, out=None):
        """Named views of a flat buffer laid out like the state (dict name -> array)."""
        return self.layout.views(buf, out)

    x = property(lambda self: self._views["x"], doc="current positions (N,3) (m)")
    p = property(lambda self: self._views["p"], doc="momentum per reference volume (N,3)")
    F = property(lambda self: self._views["F"], doc="deformation gradient (N,3,3)")
    H = property(lambda self: self._views.get("H"), doc="carried cofactor (N,3,3) or None")
    v = property(lambda self: self.p / self.material.rho, doc="velocities (N,3) (m s-1)")
    X = property(lambda self: self.ref.X, doc="reference positions (N,3) (m)")
    volume = property(lambda self: self.ref.volume, doc="reference volumes (N,) (m³)")

    @property
    def J(self):
        """The Jacobian carried by the scheme (``det F`` when ``J`` is not evolved)."""
        if self.carry_J:
            return self._views["J"]
        return np.linalg.det(self.F)

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _validate(scene):
        def bad(name, value, allowed):
            raise SceneError(f"parameter '{name}': value {value!r} is not allowed; allowed: {allowed}")

        if scene.dim not in (2, 3):
            bad("dim", scene.dim, "2 or 3")
        if not (math.isfinite(scene.cfl) and 0 < scene.cfl <= 1.0):
            bad("cfl", scene.cfl, "0 < value <= 1")
        if not (math.isfinite(scene.h_factor) and 1.0 <= scene.h_factor <= 2.5):
            bad("h_factor", scene.h_factor, "1.0 <= value <= 2.5")
        if not (math.isfinite(scene.dx) and scene.dx > 0):
            bad("dx", scene.dx, "value > 0")
        if scene.integrator not in I.INTEGRATORS:
            bad("integrator", scene.integrator, "'rk2' or 'euler'")
        if scene.stabilisation.kind not in ("upwind", "none"):
            bad("stabilisation.kind", scene.stabilisation.kind, "'upwind' or 'none'")
        if not M.is_material(scene.material):
            bad("material", scene.material, "a record from solver.materials")
        X = np.asarray(scene.X)
        if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 2:
            bad("X", X.shape, "an (N, 3) array with N >= 2")
        if not np.all(np.isfinite(X)):
            bad("X", "non-finite", "finite positions")

    # ------------------------------------------------------------------ fracture
    @property
    def crack_threshold(self):
        """Critical principal stress ``max(σ_max, sqrt(E' G_f / (π Δx)))`` (Pa) in use now."""
        return FR.threshold(self)

    def insert_cracks_at(self, indices, normals, forced=False, affected=None, track=None):
        """Insert cracks at particles ``indices`` now (`solver.fracture.crack.insert_at`)."""
        return FR.insert_at(self, indices, normals, forced, affected, track)

    @property
    def fracture_dissipation(self):
        """Energy dissipated at crack insertions so far (J, J m-1 in 2-D)."""
        return 0.0 if self.fracture is None else float(self.cracks.energies[1])

    # ------------------------------------------------------------------ boundary conditions
    def boundary(self, name):
        """``(kind, index)`` of the boundary-condition record called ``name`` (KeyError)."""
        for b in self.boundaries:
            for i, rec in enumerate(b.records):
                if getattr(rec, "name", None) == name:
                    return b, i
        raise KeyError(name)

    def replace_boundary(self, old, new):
        """A live edit between two steps: the scene's boundary record ``old`` (the object
        itself) replaced by ``new`` of the same kind and geometry; only load data may
        change (`solver.boundary.Boundary.replace`). Returns the fields changed."""
        for b in self.boundaries:
            for i, rec in enumerate(b.records):
                if rec is old:
                    changed = b.replace(i, new)
                    bcs = self.scene.boundaries
                    bcs[next(j for j, r in enumerate(bcs) if r is old)] = new
                    return changed
        raise KeyError(getattr(old, "name", old))

    def replace_fracture(self, new):
        """A live edit of the fracture strength or energy (`solver.fracture.crack.replace_record`)."""
        return FR.replace_record(self, new)

    def wall_reaction(self, i=0):
        """Reaction force (N, or N m-1 in 2-D) of wall ``i`` on the body at the last stage."""
        walls = [w for b in self.boundaries for w in getattr(b, "walls", ())]
        return walls[i].reaction.copy()

    def impose(self, U, t):
        """The constraints after a stage (every kind's ``impose``); their work (J)."""
        work = 0.0
        for b in self.boundaries:
            work += b.impose(self, U, t)
        return work

    def midpoint_positions(self, U0, U, dt):
        """Positions at the step's midpoint about which the angular projection acts in stage 2."""
        if not self.angular:
            return None
        V0 = self._views_of(U0)
        return V0["x"] + 0.5 * dt * (V0["p"] + self.p) / self.material.rho

    def _external_forces(self, t):
        fext = self._fext
        fext[:] = 0.0
        for b in self._loads:
            b.loads(self, t, fext)
        if self.dim == 2:
            fext[:, 2] = 0.0
        return fext

    # ------------------------------------------------------------------ right-hand side
    def rhs(self, U, t, dU, x_hat=None):
        """Evaluate ``dU/dt`` at state ``U`` and time ``t`` into ``dU``.

        Returns the external power (W) of tractions and body forces at this stage.
        """
        ref = self.ref
        N = self.n
        S = self._views_of(U)
        R = self._views_of(dU)
        mat = self.material
        H = S.get("H", self._dummy3x3)
        J = S.get("J", self._dummy1)
        dH = R.get("H", self._dummy3x3)
        dJ = R.get("J", self._dummy1)
        src, Sg, Tg = ref.ghost_src, ref.ghost_S, ref.ghost_T
        has_ghosts = src.shape[0] > 0
        particle_pass(mat, self._normal, S["p"], S["F"], H, J, self.Cp_inv, self.eps_p, self._v_ext,
                      self._P_ext, self._Hn_ext)
        if has_ghosts:
            ghost_vectors(N, src, Sg, self._v_ext)
            ghost_tensors(N, src, Sg, Tg, self._P_ext)
            if self._Hn_ext.shape[0] > 1:
                ghost_tensors(N, src, Tg, Tg, self._Hn_ext)
        gradient_pass(mat, self._space, ref.indptr, ref.nbr, ref.Xab, ref.volume, self._v_ext, S["F"], H,
                      self._G_ext, R["F"], dH, dJ)
        if has_ghosts and not isinstance(self._recon, Constant):
            ghost_tensors(N, src, Sg, Tg, self._G_ext)
        if self._phi.shape[0] > 1:
            limiter_pass(ref.indptr, ref.nbr, ref.Xall, self._v_ext, self._G_ext, self._phi)
            if has_ghosts:
                ghost_scalars(N, src, self._phi)
        if self._has_fext:
            fext = self._external_forces(t)
        else:
            fext = self._fext
        momentum_pass(self._stab, self._recon, self._normal, self._space, ref.indptr, ref.nbr, ref.Xab, ref.Xba, ref.Cn,
                      ref.Xall, ref.volume, self._v_ext, self._P_ext, self._G_ext, self._Hn_ext,
                      self._phi, fext, self._force, self._fdiss)
        if self._sJ is not None:
            self._pressure_like(S, self._sJ)
            if has_ghosts:
                ghost_scalars(N, src, self._sJ)
            j_dissipation_pass(ref.indptr, ref.nbr, ref.Xab, ref.Xba, ref.volume, self._sJ,
                               mat.rho, self.cp, self.scene.stabilisation.scale, dJ)
        if self.angular:
            xh = S["x"] if x_hat is None else x_hat
            if self.angular_mode == "internal":
                angular_projection(xh, ref.volume, self._force, fext, self.free, self._force)
            else:
                angular_projection(xh, ref.volume, self._fdiss, self._fzero, self.free, self._force)
        power = 0.0
        if self._has_fext:
            power = float(np.einsum("ij,ij->", self._v_ext[:N], fext))
        # constraints take their reactions from the internal force (velocity, walls)
        for b in self.boundaries:
            power += b.reactions(self, S, t)
        _assemble_rates(self._force, ref.volume, self._v_ext, R["p"], R["x"])
        return power

    def _pressure_like(self, S, out):
        """``Σ_J = ∂W/∂J`` per particle for the J dissipation (materials that carry ``J``)."""
        volumetric_stress_pass(self.material, S["F"], S.get("H", self._dummy3x3), S["J"], out)

    # ------------------------------------------------------------------ time stepping
    def stable_dt(self):
        """CFL time step ``cfl · h / max_a(c_p / λ_min,a)`` (s)."""
        if self._scan_cache is not None and self._scan_cache[0] == self.step_count:
            smin = self._scan_cache[1]
        else:
            smin = I.scan(self.F, self._views.get("J", self._dummy1), self.carry_J, self.dim)[2]
        smin = max(smin, 1e-12)
        return self.scene.cfl * self.ref.h * smin / self.cp

    def step(self, dt=None):
        """Advance one step of size ``dt`` (default: the CFL step). Returns ``dt``."""
        t0 = _time.perf_counter()
        if dt is None:
            dt = self.stable_dt()
        if self._dt0 is None:
            self._dt0 = self.stable_dt()
        t = self.t
        work = self._step_rule(self, dt)
        for b in self.boundaries:
            b.advance(self, t, dt)
        if self.plastic:
            self.plastic_work += plastic_commit(self.material, self.F, self.Cp_inv, self.eps_p,
                                                self.ref.volume)
        self.t = t + dt
        self.step_count += 1
        self.dt = dt
        self.external_work += work
        if self.fracture is not None:
            FR.fracture_step(self)
        self.wall_time += _time.perf_counter() - t0
        self.check()
        return dt

    def check(self):
        """Raise `NumericalFailure` on NaN/inf, ``J <= 0`` or a collapsing time step."""
        if not np.all(np.isfinite(self.U)):
            for name, arr in self._views.items():
                bad = ~np.isfinite(arr.reshape(self.n, -1)).all(axis=1)
                if bad.any():
                    a = int(np.argmax(bad))
                    raise NumericalFailure(
                        f"non-finite {name} at particle {a} (X = {self.X[a].tolist()}) at t = {self.t:.6g} s, "
                        f"step {self.step_count}", name, a, self.t, self.step_count)
        jmin, k, smin = I.scan(self.F, self._views.get("J", self._dummy1), self.carry_J, self.dim)
        self._scan_cache = (self.step_count, smin)  # reused by the next stable_dt()
        if jmin <= 0.0:
            raise NumericalFailure(
                f"J = {jmin:.3g} <= 0 at particle {int(k)} (X = {self.X[int(k)].tolist()}) at t = {self.t:.6g} s, "
                f"step {self.step_count}", "J", int(k), self.t, self.step_count)
        if self._dt0 is not None and smin < 1e-3:
            raise NumericalFailure(
                f"time step collapsed: smallest principal stretch {smin:.3g} (dt below 1e-3 of the "
                f"initial {self._dt0:.3g} s) at t = {self.t:.6g} s, step {self.step_count}",
                "dt", None, self.t, self.step_count)

    def run(self, t_end, callbacks=()):
        """Advance to ``t_end`` (s) with ``callbacks`` (`solver.integrator.run`)."""
        return I.run(self, t_end, callbacks)

    def step_towards(self, target, tol=None):
        """One step towards ``target`` (s), landing on it (`solver.integrator.step_towards`)."""
        return I.step_towards(self, target, tol)

    # ------------------------------------------------------------------ helpers
    def strain_energy_density(self):
        """``W_a`` per particle (J m-3)."""
        out = np.empty(self.n)
        _energy_density(self.material, self.F, self._views.get("H", self._dummy3x3),
                        self._views.get("J", self._dummy1), self.Cp_inv, self.eps_p, out)
        return out

    def first_piola(self):
        """``P_a`` per particle (N,3,3) (Pa)."""
        P = np.empty((self.n, 3, 3))
        v = np.empty((self.n, 3))
        particle_pass(self.material, ReferenceNormal(0.0), self.p, self.F,
                      self._views.get("H", self._dummy3x3), self._views.get("J", self._dummy1),
                      self.Cp_inv, self.eps_p, v, P, self._dummy3x3)
        return P

    def velocity_gradient(self):
        """``G_a = ∇0 v`` per particle (N,3,3) as the scheme computes it (1/s)."""
        dU = np.zeros_like(self.U)
        self.rhs(self.U, self.t, dU)
        return self._G_ext[: self.n].copy()

    def rates(self):
        """``dU/dt`` at the current state as named views."""
        dU = np.zeros_like(self.U)
        self.rhs(self.U.copy(), self.t, dU)
        return self.views(dU)


for _name, _field in _CRACK_ATTRS.items():
    setattr(Simulation, _name, property(lambda self, f=_field: getattr(self.cracks, f),
                                        doc=f"``cracks.{_field}`` (`solver.fracture.crack.CrackState`)"))
