"""Lowering a `Scene` to arrays and kernels, and marching it in time.

State: one flat float64 buffer ``U`` with named, contiguous views (``x``, ``p``, ``F`` and,
only when the material reads them, ``H`` and ``J``). Runge–Kutta stages are whole-buffer
operations on ``U``. Time integration (method.md §6): TVD (SSP) Runge–Kutta 2,

    U* = U^n + Δt R(U^n),   U** = U* + Δt R(U*),   U^{n+1} = ½(U^n + U**),

with ``Δt = cfl · h / max_a(c_p / λ_min,a)`` (``λ_min`` the smallest principal stretch);
forward Euler is kept for tests.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numba import njit, prange

from solver import materials as M
from solver.fracture import (
    critical_stress,
    cut_by_segment,
    insert_cracks,
    mate_slots,
    pay_cohesive_debts,
    principal_pass,
    rebuild_all_pairs,
    rebuild_local,
    select_local_maxima,
    slot_owners,
)
from solver.materials.plasticity import plastic_commit
from solver.reference import MirrorPlane, build_reference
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
from solver.scene import BodyForce, RigidWall, Scene, SkewSymmetry, Symmetry, Traction, Velocity
from solver.tensor import det3, min_stretch


class NumericalFailure(RuntimeError):
    """A numerical blow-up: NaN/inf, ``J <= 0`` or a collapsing time step.

    Attributes ``field``, ``particle``, ``time``, ``step`` locate it.
    """

    def __init__(self, message, field=None, particle=None, time=None, step=None):
        super().__init__(message)
        self.field = field
        self.particle = particle
        self.time = time
        self.step = step


class SceneError(ValueError):
    """A scene that cannot be built; the message names the parameter and what is allowed."""


@dataclass
class Callback:
    """A function of the simulation called on a schedule during `Simulation.run`.

    ``times``: simulated times to land on exactly (the step is shortened to reach them);
    ``every_steps``: every N steps; ``wall_interval``: at most once per this many wall-clock
    seconds (for live views). A callback returning ``False`` stops the run.
    """

    fn: Callable
    times: Sequence[float] | None = None
    every_steps: int | None = None
    wall_interval: float | None = None

    def __post_init__(self):
        self._next = 0
        self._last_wall = -math.inf
        if self.times is not None:
            self.times = np.sort(np.asarray(self.times, float))


@njit(parallel=True, nogil=True, cache=True)
def _scan(F, J, carry_J, dim):
    """Per-step scan: ``(min J, its particle, min stretch)``; J is det F unless carried.

    In plane strain the stretches are those of the in-plane 2x2 block of ``C = FᵀF`` and
    ``F33 = 1`` (closed form, no trigonometry).
    """
    n = F.shape[0]
    jv = np.empty(n)
    sv = np.empty(n)
    for a in prange(n):
        Fa = F[a]
        jv[a] = J[a] if carry_J else det3(Fa)
        if dim == 2:
            c00 = Fa[0, 0] ** 2 + Fa[1, 0] ** 2
            c11 = Fa[0, 1] ** 2 + Fa[1, 1] ** 2
            c01 = Fa[0, 0] * Fa[0, 1] + Fa[1, 0] * Fa[1, 1]
            m = 0.5 * (c00 + c11)
            r = np.sqrt(0.25 * (c00 - c11) ** 2 + c01 * c01)
            sv[a] = min(np.sqrt(max(m - r, 0.0)), 1.0)
        else:
            sv[a] = min_stretch(Fa)
    k = np.argmin(jv)
    return jv[k], k, sv.min()


@njit(nogil=True, cache=True)
def _axpy(U, dU, dt):
    """``U += dt dU`` in place (no temporary)."""
    for i in range(U.shape[0]):
        U[i] += dt * dU[i]


@njit(nogil=True, cache=True)
def _rk2_final(U, U0, dU, dt):
    """``U = ½ (U0 + U + dt dU)``: the second stage and the TVD-RK2 average in one sweep."""
    for i in range(U.shape[0]):
        U[i] = 0.5 * (U0[i] + U[i] + dt * dU[i])


@njit(nogil=True, cache=True)
def _impose_velocity(p, pidx, pcomp, pbc, vals):
    """Strong prescribed velocity: ``p[i, c] = vals[bc, c]`` for every prescribed entry."""
    for e in range(pidx.shape[0]):
        p[pidx[e], pcomp[e]] = vals[pbc[e], pcomp[e]]


@njit(nogil=True, cache=True)
def _finish_rates(force, vol, v, pidx, pcomp, pbc, rates, mass, dp, dx):
    """Reaction power ``Σ v̄_c (m dv̄_c/dt − R_c)`` of the prescribed entries, whose force is
    then zeroed; ``dp = force / Ω`` and ``dx = v``. ``rates[bc, c]`` is ``dv̄_c/dt`` of each
    prescribed-velocity condition. Returns the power (W)."""
    power = 0.0
    for e in range(pidx.shape[0]):
        i = pidx[e]
        c = pcomp[e]
        power += v[i, c] * (mass[i] * rates[pbc[e], c] - force[i, c])
    for e in range(pidx.shape[0]):
        force[pidx[e], pcomp[e]] = 0.0
    for a in range(dp.shape[0]):
        for c in range(3):
            dp[a, c] = force[a, c] / vol[a]
            dx[a, c] = v[a, c]
    return power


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


class Simulation:
    """A lowered, runnable scene.

    Attributes
    ----------
    t : float, simulated time (s); ``step_count`` : int; ``dt`` : last step (s)
    x, p, F : views of the state buffer, shapes (N,3), (N,3), (N,3,3); ``H``, ``J`` when carried
    ref : `solver.reference.Reference`
    external_work : float, work of tractions, body forces and prescribed velocities (J)
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self._validate(scene)
        mat = scene.material
        self.material = mat
        self.dim = scene.dim
        planes = []
        for bc in scene.boundaries:
            if isinstance(bc, Symmetry):
                planes.append(MirrorPlane(np.asarray(bc.point, float), np.asarray(bc.normal, float), "symmetry"))
            elif isinstance(bc, SkewSymmetry):
                planes.append(MirrorPlane(np.asarray(bc.point, float), np.asarray(bc.normal, float), "skew"))
        try:
            self.ref = build_reference(scene.X, scene.volume, scene.dx, scene.dim, scene.h_factor, planes)
        except ValueError as e:
            raise SceneError(str(e)) from None
        ref = self.ref
        N = ref.n
        self.n = N
        # fracture: notches and pre-cracks cut pairs before anything reads the pair vectors
        self.fracture = scene.fracture
        if self.fracture is not None:
            self._setup_fracture()
        self.body = np.zeros(N, np.int64) if scene.body is None else np.asarray(scene.body, np.int64)
        self.mass = mat.rho * ref.volume
        # ---- state layout: only the fields the material reads
        fields = [("x", (3,)), ("p", (3,)), ("F", (3, 3))]
        self.carry_H = M.needs_H(mat)
        self.carry_J = M.needs_J(mat)
        if self.carry_H:
            fields.append(("H", (3, 3)))
        if self.carry_J:
            fields.append(("J", ()))
        self.layout = fields
        size = sum(N * int(np.prod(s)) for _, s in fields)
        self.U = np.zeros(size)
        self._dU = np.zeros(size)
        self._U0 = np.zeros(size)
        self._Ustage = np.zeros(size)
        self._views = {}
        self._rate_views = {}
        self.views(self.U, self._views)
        self.views(self._dU, self._rate_views)
        self._views0 = self.views(self._U0)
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
        # ---- boundary conditions
        self.tractions = []
        self.velocities = []
        self.body_forces = []
        self.walls = []
        prescribed = np.zeros((N, 3), bool)
        for bc in scene.boundaries:
            if isinstance(bc, Traction):
                idx, w = self._traction_weights(bc)
                self.tractions.append((bc, idx, w))
            elif isinstance(bc, Velocity):
                idx = np.nonzero(np.asarray(bc.region(ref.X), bool))[0]
                comps = np.asarray(bc.components, np.int64)
                prescribed[np.ix_(idx, comps)] = True
                # the fancy index is made once and used at every stage
                self.velocities.append((bc, idx, comps, np.ix_(idx, comps)))
            elif isinstance(bc, BodyForce):
                self.body_forces.append(bc)
            elif isinstance(bc, RigidWall):
                n_ = np.asarray(bc.normal, float)
                n_ = n_ / np.linalg.norm(n_)
                cand = np.ones(N, bool) if bc.region is None else np.asarray(bc.region(ref.X), bool)
                self.walls.append({"bc": bc, "n": n_, "p0": np.asarray(bc.point, float),
                                   "offset": np.zeros(3), "idx": np.nonzero(cand)[0],
                                   "reaction": np.zeros(3)})
        self.prescribed = prescribed
        self.free = ~prescribed.any(axis=1)
        # flattened (particle, component, condition) entries for the fused numba helpers
        ent = [(i, c, k) for k, (bc, idx, comps, _) in enumerate(self.velocities)
               for i in idx for c in comps]
        arr = np.array(ent, np.int64).reshape(-1, 3)
        self._pidx, self._pcomp, self._pbc = (np.ascontiguousarray(arr[:, j]) for j in range(3))
        self._pvals = np.zeros((max(1, len(self.velocities)), 3))
        # Angular-momentum projection (method.md §4). A free body: the whole internal force
        # is made torque-free about x̂ (its rate is then the exact external torque). With
        # prescribed velocities the supports exert an unknown torque through the internal
        # forces, so only the upwind forces are made torque-free over the free particles.
        # Mirror planes and walls exert torques of their own: the projection is switched off
        # there (forcing torque-freedom pumps energy in, tests/test_physics.py).
        self.angular_mode = None
        if self.angular:
            if planes or self.walls:
                self.angular = False
            elif prescribed.any():
                self.angular_mode = "dissipation"
                self._fdiss = np.zeros((N, 3))
            else:
                self.angular_mode = "internal"
        self._has_fext = bool(self.tractions or self.body_forces)
        # ---- initial state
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
        self._apply_velocity(self.U, 0.0)

    # ------------------------------------------------------------------ layout
    def _views_of(self, buf):
        """Views of the persistent buffers are made once (per-stage overhead, small scenes)."""
        if buf is self.U:
            return self._views
        if buf is self._dU:
            return self._rate_views
        if buf is self._U0:
            return self._views0
        return self.views(buf)

    def views(self, buf, out=None):
        """Named views of a flat buffer laid out like the state (dict name -> array)."""
        out = {} if out is None else out
        off = 0
        N = self.n
        for name, shape in self.layout:
            size = N * int(np.prod(shape))
            out[name] = buf[off : off + size].reshape((N,) + shape)
            off += size
        return out

    @property
    def x(self):
        return self._views["x"]

    @property
    def p(self):
        return self._views["p"]

    @property
    def F(self):
        return self._views["F"]

    @property
    def H(self):
        return self._views.get("H")

    @property
    def J(self):
        """The Jacobian carried by the scheme (``det F`` when ``J`` is not evolved)."""
        if self.carry_J:
            return self._views["J"]
        return np.linalg.det(self.F)

    @property
    def v(self):
        return self.p / self.material.rho

    @property
    def X(self):
        return self.ref.X

    @property
    def volume(self):
        return self.ref.volume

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
        if scene.integrator not in ("rk2", "euler"):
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
    def _setup_fracture(self):
        """Crack state (flags, normals, insertion times, cut-pair mask) and the pre-cracks."""
        fr = self.fracture
        ref = self.ref
        mat = self.material
        N = ref.n

        def bad(name, value, allowed):
            raise SceneError(f"parameter '{name}': value {value!r} is not allowed; allowed: {allowed}")

        if M.is_plastic(mat):
            bad("fracture", "with " + type(mat).__name__, "an elastic material (fracture with "
                "plasticity is not implemented)")
        if not (fr.sigma_max > 0) or math.isnan(fr.sigma_max):
            bad("fracture.sigma_max", fr.sigma_max, "value > 0 (inf: no stress-driven cracks)")
        if not (math.isfinite(fr.fracture_energy) and fr.fracture_energy >= 0):
            bad("fracture.fracture_energy", fr.fracture_energy, "finite value >= 0")
        if not (0.5 <= fr.face_extent <= 1.0):
            bad("fracture.face_extent", fr.face_extent, "0.5 <= value <= 1.0")
        if fr.precracks and self.dim != 2:
            bad("fracture.precracks", "in 3-D", "segments in 2-D scenes only")
        mu = M.shear_modulus(mat)
        K = M.bulk_modulus(mat)
        nu = (3 * K - 2 * mu) / (2 * (3 * K + mu))
        #: E' = E / (1 − ν²) = 2μ / (1 − ν) (plane strain; a 3-D crack front is locally so)
        self.E_prime = 2 * mu / (1 - nu)
        self.crack = np.zeros(N, np.int8)
        self.crack_normal = np.zeros((N, 3))
        self.crack_time = np.full(N, np.nan)
        self.cut = np.zeros(ref.n_pairs, np.int8)
        self._mate = mate_slots(ref.indptr, ref.nbr, N)
        self._owner = slot_owners(ref.indptr)
        self.fracture_energies = np.zeros(3)  # released, dissipated, kinetic (J or J m-1)
        #: cohesive rule: fracture energy still owed per particle (J or J m-1)
        self.crack_debt = np.zeros(N if fr.cohesive else 1)
        self.fracture_log = []  # (step, t, particles inserted, pairs cut, slots rebuilt)
        allowed = np.ones(N, bool) if fr.region is None else np.asarray(fr.region(ref.X), bool)
        self._crack_allowed = allowed
        self._visited = np.zeros(N, bool)
        self.crack_tips = []  # 2-D tip tracking: {"pos", "dir", "active"} in the reference
        affected = np.zeros(N, bool)
        for seg in fr.precracks:
            p0 = np.asarray(seg[0], float)[:2]
            p1 = np.asarray(seg[1], float)[:2]
            if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))) or np.allclose(p0, p1):
                bad("fracture.precracks", [list(p0), list(p1)], "two distinct finite points")
            cut_by_segment(p0, p1, ref.Xall, ref.indptr, ref.nbr, N, self._mate, self._owner,
                           self.cut, affected)
            u = np.zeros(3)
            u[:2] = (p1 - p0) / np.linalg.norm(p1 - p0)
            for end, direction in ((p1, u), (p0, -u)):
                pt = np.zeros(3)
                pt[:2] = end
                if self._inside(pt):
                    self._add_tip(pt, direction)
        if affected.any():
            self._rebuild(affected)
        self.precut_pairs = int(self.cut.sum())
        # prescribed-speed crack: the particles on its line and their arrival times
        self._path = None
        pc = fr.prescribed
        if pc is not None:
            d = np.asarray(pc.direction, float)
            d = d / np.linalg.norm(d)
            nX = np.asarray(pc.normal, float)
            nX = nX / np.linalg.norm(nX)
            rel = ref.X - np.asarray(pc.start, float)[None, :]
            s_along = rel @ d
            off = np.linalg.norm(rel - s_along[:, None] * d[None, :], axis=1)
            on = (off <= 0.5 * ref.dx + 1e-9 * ref.dx) & (s_along >= -0.5 * ref.dx) & (s_along <= pc.length)
            if not (pc.speed > 0 and math.isfinite(pc.speed)):
                bad("fracture.prescribed.speed", pc.speed, "finite value > 0")
            idx = np.nonzero(on)[0]
            # the line's particles crack when the front passes them (plane rule, no tracking)
            arrival = pc.t_start + np.maximum(s_along[idx], 0.0) / pc.speed
            self._path = (idx, arrival, nX)

    def _rebuild(self, affected):
        ref = self.ref
        N = ref.n
        n_slots = rebuild_local(affected, ref.Xall, ref.vol_all, ref.indptr, ref.nbr, self._mate,
                                self.cut, ref.h, self.dim, N, ref.L, ref.Xab, ref.Xba, ref.A, ref.Cn)
        src = ref.ghost_src
        if src.shape[0] and affected[src].any():
            # a ghost's stencil mirrors its source's: refresh them and every pair vector
            T = ref.ghost_T
            ref.L[N:] = np.einsum("gij,gjk,glk->gil", T, ref.L[src], T)
            rebuild_all_pairs(ref.Xall, ref.vol_all, ref.L, ref.indptr, ref.nbr, self.cut, ref.h,
                              self.dim, ref.Xab, ref.Xba, ref.A, ref.Cn)
            n_slots = ref.n_pairs
        return n_slots

    @property
    def crack_threshold(self):
        """Critical principal stress ``max(σ_max, sqrt(E' G_f / (π Δx)))`` (Pa) in use now."""
        fr = self.fracture
        return critical_stress(fr.sigma_max, fr.fracture_energy, self.E_prime, self.ref.dx)

    def insert_cracks_at(self, indices, normals, forced=False, affected=None, track=None):
        """Insert cracks at particles ``indices`` now (jump state, velocity jump, pair cuts).

        ``normals`` (N,3): spatial principal directions (the reference normal is ``Fᵀn``
        normalised) or, with ``forced``, the reference crack normals themselves. ``track``
        (default: the scene's ``Fracture.tip_tracking``, 2-D only): a particle within
        ``1.5 Δx`` of an active crack tip, not behind it, extends that crack from the tip
        along its own crack plane (`_tip_segment`); any other starts a crack through itself
        with two tips. Without ``affected`` the corrections are rebuilt at once; with it (a
        (N,) bool array) the caller rebuilds. Returns the number of pairs cut.
        """
        fr = self.fracture
        ref = self.ref
        N = self.n
        idx = np.asarray(indices, np.int64)
        own = affected is None
        if own:
            affected = np.zeros(N, bool)
        nrm = np.asarray(normals, float)[idx]
        if not forced:  # N ∝ Fᵀ n
            nrm = np.einsum("aji,aj->ai", self.F[idx], nrm)
        if self.dim == 2:
            nrm[:, 2] = 0.0
        nrm /= np.linalg.norm(nrm, axis=1)[:, None]
        Nref = np.zeros((N, 3))
        Nref[idx] = nrm
        segs = np.zeros((idx.size, 2, 3))
        use = np.zeros(idx.size, bool)
        if track is None:
            track = fr.tip_tracking
        if track and self.dim == 2:
            for q, a in enumerate(idx):
                seg = self._tip_segment(int(a), nrm[q])
                if seg is not None:
                    segs[q] = seg
                    use[q] = True
        ncut = insert_cracks(self.material, idx, Nref, True, self.F,
                             self._views.get("H", self._dummy3x3),
                             self._views.get("J", self._dummy1), self.p, self.carry_H, self.carry_J,
                             ref.Xall, ref.volume, ref.indptr, ref.nbr, self._mate, self._owner,
                             self.cut, self.dim, ref.dx, fr.face_extent * ref.dx,
                             float(fr.fracture_energy), self.material.rho, self.crack,
                             self.crack_normal, affected, self.fracture_energies, segs, use,
                             self._visited, bool(fr.cohesive), self.crack_debt)
        self.crack_time[idx] = self.t
        if own and idx.size:
            n_slots = self._rebuild(affected)
            self.fracture_log.append((self.step_count, self.t, int(idx.size), int(ncut), n_slots))
            self._scan_cache = None
        return ncut

    def _tip_segment(self, a, N):
        """The crack of particle ``a`` (reference normal ``N``) as a tip extension, or None.

        The nearest active tip within ``1.5 Δx`` of ``X_a`` and not behind it (``(X_a − T)·d ≥
        −Δx/2``) grows along ``a``'s crack plane, forwards: from ``T`` by ``ℓ`` so that it passes
        ``X_a`` by half a spacing (``Δx/2 ≤ ℓ ≤ 1.5 Δx``); the tip moves to the segment's end.
        Without such a tip the crack starts at ``a`` (the plane through ``X_a``) and gets two
        tips at the ends of its face. Tips that leave the body stop.
        """
        dx = self.ref.dx
        Xa = self.X[a]
        d = np.array([-N[1], N[0], 0.0])
        best, bd = None, 1.5 * dx + 1e-12
        for t in self.crack_tips:
            if not t["active"]:
                continue
            r = Xa - t["pos"]
            dist = float(np.linalg.norm(r[:2]))
            if dist <= bd and float(r @ t["dir"]) >= -0.5 * dx:
                best, bd = t, dist
        if best is None:
            e = self.fracture.face_extent * dx / max(abs(d[0]), abs(d[1]))
            for sgn in (1.0, -1.0):
                self._add_tip(Xa + sgn * e * d, sgn * d)
            return None
        if d @ best["dir"] < 0:
            d = -d
        ell = float(np.clip((Xa - best["pos"]) @ d + 0.5 * dx, 0.5 * dx, 1.5 * dx))
        p0 = best["pos"].copy()
        p1 = p0 + ell * d
        best["pos"] = p1
        best["dir"] = d
        if not self._inside(p1):
            best["active"] = False
        return np.stack([p0, p1])

    def _inside(self, point):
        """Whether a reference point lies within the body (a particle within ``Δx``)."""
        d2 = np.sum((self.X[:, :2] - point[:2]) ** 2, axis=1)
        return bool(d2.min() <= self.ref.dx**2)

    def _add_tip(self, pos, direction):
        self.crack_tips.append({"pos": np.asarray(pos, float).copy(),
                                "dir": np.asarray(direction, float).copy(),
                                "active": self._inside(pos)})

    def _fracture_step(self):
        """Insert the cracks this step calls for (`solver.fracture`), then rebuild locally."""
        N = self.n
        if self.fracture.cohesive:
            owing = np.nonzero(self.crack_debt > 0.0)[0]
            if owing.size:
                ref = self.ref
                pay_cohesive_debts(owing, self.crack_debt, ref.Xall, ref.indptr, ref.nbr,
                                   self.cut, self.crack_normal, self.F, self.p, ref.volume,
                                   self.material.rho, self.free, N, self.crack_threshold
                                   * ref.dx ** (self.dim - 1), self.dt, self.fracture_energies)
        affected = np.zeros(N, bool)
        inserted = 0
        ncut = 0
        if self._path is not None:
            idx, arrival, nX = self._path
            due = idx[(arrival <= self.t * (1 + 1e-12)) & (self.crack[idx] == 0)]
            if due.size:
                normals = np.zeros((N, 3))
                normals[due] = nX
                ncut += self.insert_cracks_at(due, normals, True, affected, track=False)
                inserted += due.size
        thr = self.crack_threshold
        if math.isfinite(thr):
            ref = self.ref
            H = self._views.get("H", self._dummy3x3)
            J = self._views.get("J", self._dummy1)
            eligible = (self.crack == 0) & self._crack_allowed & self.free
            sig1 = np.empty(N)
            nrm = np.zeros((N, 3))
            principal_pass(self.material, self.dim,
                           self.F, H, J, self.carry_H, self.carry_J, eligible, thr, sig1, nrm)
            cand = np.nonzero(sig1 >= thr)[0]
            if cand.size:
                order = cand[np.argsort(-sig1[cand], kind="stable")].astype(np.int64)
                acc = select_local_maxima(order, ref.indptr, ref.nbr, N, np.zeros(N, bool))
                ncut += self.insert_cracks_at(acc, nrm, False, affected)
                inserted += acc.size
        if inserted:
            n_slots = self._rebuild(affected)
            self.fracture_log.append((self.step_count, self.t, inserted, ncut, n_slots))
            self._scan_cache = None

    @property
    def fracture_dissipation(self):
        """Energy dissipated at crack insertions so far (J, J m-1 in 2-D)."""
        return 0.0 if self.fracture is None else float(self.fracture_energies[1])

    # ------------------------------------------------------------------ boundary conditions
    def _traction_weights(self, bc):
        """Particles loaded by a traction face and their weights ``N̄·A_a``.

        ``A_a`` is non-zero up to two kernel supports (``4h``) inside a face (the corrections
        of the first layers reach one support further), so the band is ``4h`` deep; a particle
        nearer to the opposite side of the body along ``N̄`` belongs to that side instead
        (thin bodies), and one exactly midway gets half.
        """
        ref = self.ref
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

    def _wall_state(self, wall, t):
        """Wall position (a point on it) and velocity at time ``t`` within the current step."""
        bc = wall["bc"]
        vel = np.asarray(bc.velocity, float)
        vw = vel * bc.time(t)
        dtau = t - self.t
        pos = wall["p0"] + wall["offset"]
        if dtau:
            pos = pos + 0.5 * dtau * (vel * bc.time(self.t) + vw)
        return pos, vw

    def _wall_contact(self, wall, x, v, pos, vw):
        """Indices in contact: centre within Δx/2 of the wall, not separating faster than it."""
        idx = wall["idx"]
        n_ = wall["n"]
        gap = (x[idx] - pos) @ n_ - 0.5 * self.ref.dx
        vrel = (v[idx] - vw) @ n_
        vtol = 1e-9 * (np.abs(vw).max() + self.cs)
        touch = (gap <= 1e-9 * self.ref.dx) & (vrel <= vtol)
        ext = wall["bc"].extent
        if ext is not None:
            touch &= np.asarray(ext(x[idx]), bool)
        return idx[touch], gap[touch]

    def _wall_forces(self, wall, S, t):
        """Remove the normal force pressing contact particles into the wall (the reaction).

        Returns the reaction's power on the body (W).
        """
        pos, vw = self._wall_state(wall, t)
        x = S["x"]
        v = S["p"] / self.material.rho
        idx, _ = self._wall_contact(wall, x, v, pos, vw)
        n_ = wall["n"]
        fn = self._force[idx] @ n_
        push = fn < 0.0
        sel = idx[push]
        removed = fn[push]
        self._force[sel] -= removed[:, None] * n_[None, :]
        wall["reaction"] = -removed.sum() * n_
        return float(wall["reaction"] @ vw)

    def _apply_walls(self, U, t_new):
        """After a stage: contact particles move with the wall normally; none penetrates it.

        Returns the work of this correction's impulse, ``v_wall · Σ_a Ω_a Δp_a`` (J): the
        contact points move with the wall, so that is what the wall does on the body.
        """
        V = self._views_of(U)
        rho = self.material.rho
        work = 0.0
        for wall in self.walls:
            pos, vw = self._wall_state(wall, t_new)
            x, p = V["x"], V["p"]
            idx, gap = self._wall_contact(wall, x, p / rho, pos, vw)
            n_ = wall["n"]
            vn = p[idx] @ n_ / rho - vw @ n_
            corr = np.minimum(vn, 0.0)
            p[idx] -= rho * corr[:, None] * n_[None, :]
            work -= rho * float(np.dot(self.ref.volume[idx], corr)) * float(vw @ n_)
            x[idx] -= np.minimum(gap, 0.0)[:, None] * n_[None, :]
        return work

    def _advance_walls(self, t, dt):
        for wall in self.walls:
            pos, _ = self._wall_state(wall, t + dt)
            wall["offset"] = pos - wall["p0"]

    def wall_reaction(self, i=0):
        """Reaction force (N, or N m-1 in 2-D) of wall ``i`` on the body at the last stage."""
        return self.walls[i]["reaction"].copy()

    def _apply_velocity(self, U, t):
        if not self.velocities:
            return
        p = self._views_of(U)["p"]
        vals = self._pvals
        for k, (bc, _, _, _) in enumerate(self.velocities):
            vals[k] = np.asarray(bc.value, float) * (self.material.rho * bc.time(t))
        _impose_velocity(p, self._pidx, self._pcomp, self._pbc, vals)

    def _external_forces(self, t):
        fext = self._fext
        fext[:] = 0.0
        for bc, idx, w in self.tractions:
            tv = np.asarray(bc.value, float) * bc.time(t)
            fext[idx] += w[:, None] * tv[None, :]
        for bc in self.body_forces:
            b = np.asarray(bc.value, float) * bc.time(t)
            fext += self.mass[:, None] * b[None, :]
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
        rates = self._pvals
        if self.velocities:
            # reaction power of the constraints: v̄ · (Ω ṗ̄ − R_int), with ṗ̄ from the table
            eps = 1e-9 * max(1e-6, abs(t))
            for k, (bc, _, _, _) in enumerate(self.velocities):
                if t > eps:
                    dv = (bc.time(t + eps) - bc.time(t - eps)) / (2 * eps)
                else:
                    dv = (bc.time(t + eps) - bc.time(t)) / eps
                rates[k] = np.asarray(bc.value, float) * dv
        if self.walls:
            # walls read the constrained forces: zero them first, finish the rates after
            if self.velocities:
                power += _finish_rates(self._force, ref.volume, self._v_ext, self._pidx, self._pcomp,
                                       self._pbc, rates, self.mass, R["p"], R["x"])
            for wall in self.walls:
                power += self._wall_forces(wall, S, t)
            np.divide(self._force, ref.volume[:, None], out=R["p"])
            R["x"][:] = self._v_ext[:N]
        else:
            power += _finish_rates(self._force, ref.volume, self._v_ext, self._pidx, self._pcomp,
                                   self._pbc, rates, self.mass, R["p"], R["x"])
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
            smin = _scan(self.F, self._views.get("J", self._dummy1), self.carry_J, self.dim)[2]
        smin = max(smin, 1e-12)
        return self.scene.cfl * self.ref.h * smin / self.cp

    def step(self, dt=None):
        """Advance one step of size ``dt`` (default: the CFL step). Returns ``dt``."""
        t0 = _time.perf_counter()
        if dt is None:
            dt = self.stable_dt()
        if self._dt0 is None:
            self._dt0 = self.stable_dt()
        U, U0, dU = self.U, self._U0, self._dU
        t = self.t
        rho = self.material.rho
        if self.scene.integrator == "euler":
            w1 = self.rhs(U, t, dU)
            U += dt * dU
            self._apply_velocity(U, t + dt)
            work = dt * w1
            if self.walls:
                work += self._apply_walls(U, t + dt)
        else:
            U0[:] = U
            w1 = self.rhs(U, t, dU)
            _axpy(U, dU, dt)  # U*
            self._apply_velocity(U, t + dt)
            wall_work1 = self._apply_walls(U, t + dt) if self.walls else 0.0
            x_hat = None
            if self.angular:
                V0 = self._views_of(U0)
                x_hat = V0["x"] + 0.5 * dt * (V0["p"] + self.p) / rho
            w2 = self.rhs(U, t + dt, dU, x_hat)
            _rk2_final(U, U0, dU, dt)  # ½ (U^n + U* + dt dU*) = ½ (U^n + U**)
            self._apply_velocity(U, t + dt)
            # the stage-1 correction reaches U^{n+1} with weight ½
            work = 0.5 * dt * (w1 + w2) + 0.5 * wall_work1
            if self.walls:
                work += self._apply_walls(U, t + dt)
        if self.walls:
            self._advance_walls(t, dt)
        if self.plastic:
            self.plastic_work += plastic_commit(self.material, self.F, self.Cp_inv, self.eps_p,
                                                self.ref.volume)
        self.t = t + dt
        self.step_count += 1
        self.dt = dt
        self.external_work += work
        if self.fracture is not None:
            self._fracture_step()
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
        jmin, k, smin = _scan(self.F, self._views.get("J", self._dummy1), self.carry_J, self.dim)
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

    def run(self, t_end, callbacks: Sequence[Callback] = ()):
        """Advance to ``t_end`` (s), calling ``callbacks`` on their schedules.

        Steps are shortened (evenly) to land on every callback time. Stops early when a
        callback returns ``False`` or ``stop_requested`` is set. Returns the final time.
        """
        callbacks = list(callbacks)
        tol = 1e-9 * max(abs(t_end), 1e-30)

        def fire(force_times=False):
            stop = False
            now = _time.perf_counter()
            for cb in callbacks:
                due = False
                if cb.times is not None:
                    while cb._next < len(cb.times) and cb.times[cb._next] <= self.t + tol:
                        cb._next += 1
                        due = True
                if cb.every_steps and self.step_count % cb.every_steps == 0:
                    due = True
                if cb.wall_interval is not None and now - cb._last_wall >= cb.wall_interval:
                    due = True
                if due:
                    cb._last_wall = now
                    if cb.fn(self) is False:
                        stop = True
            return stop

        if fire():
            return self.t
        while self.t < t_end - tol and not self.stop_requested:
            target = t_end
            for cb in callbacks:
                if cb.times is not None and cb._next < len(cb.times):
                    target = min(target, cb.times[cb._next])
            self.step_towards(target, tol)
            if fire():
                break
        return self.t

    def step_towards(self, target, tol=None):
        """One step towards the time ``target``, shortened to land on it exactly.

        When fewer than five CFL steps remain they are evened out, so the last one is not a
        sliver. Returns the step taken (s). The single place that decides output landing,
        shared by `run` and the workbench controller.
        """
        if tol is None:
            tol = 1e-9 * max(abs(target), 1e-30)
        dt = self.stable_dt()
        remaining = target - self.t
        if dt >= remaining - tol:
            dt = remaining
        else:
            nsteps = math.ceil(remaining / dt - 1e-9)
            if nsteps <= 4:
                dt = remaining / nsteps
        self.step(dt)
        if abs(self.t - target) < tol:
            self.t = target
        return dt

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
