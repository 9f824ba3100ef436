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
import os
import time as _time
from contextlib import contextmanager

import numba
import numpy as np
from numba import njit, prange

from solver import boundary as BC
from solver import integrator as I
from solver import materials as M
from solver import verlet_loop as VL
from solver.discretisation import Discretisation
from solver.errors import NumericalFailure, SceneError  # noqa: F401 - re-exported
from solver.fracture import crack as FR
from solver.integrator import Callback  # noqa: F401 - part of this module's interface
from solver.materials.plasticity import plastic_commit
from solver.reference import build_reference
from solver.rhs import (
    ghost_vectors,
)
from solver.scene import Scene, validate
from solver.state import StateLayout

#: the step paths (`Simulation.step_path`); ``SOLIDSPH_STEP_PATH=python`` forces the Python one
STEP_PATHS = ("compiled", "python")


def requested_step_path(env=None):
    """The step path asked for by ``SOLIDSPH_STEP_PATH`` (default ``"compiled"``: the compiled
    Verlet step where it covers the scene, `solver.verlet_loop`); `SceneError` naming the
    variable, its value and the allowed values otherwise."""
    env = os.environ if env is None else env
    value = env.get("SOLIDSPH_STEP_PATH", "compiled")
    if value not in STEP_PATHS:
        raise SceneError(f"parameter 'SOLIDSPH_STEP_PATH': value {value!r} is not allowed; "
                         f"allowed: {', '.join(repr(v) for v in STEP_PATHS)}")
    return value

#: below this many pair slots a step runs on one thread (see `step_threads`)
SMALL_SCENE_PAIRS = 100_000


def step_threads(n_pairs, env=None):
    """The thread count a scene's steps run on: one for scenes too small to gain, else None
    (numba's count in force is left alone).

    A step is a few pair passes, each a parallel region whose start and end cost tens of
    microseconds and whose work is ``O(pairs)``: below ``SMALL_SCENE_PAIRS`` pair slots the
    second thread costs more than it gives. Measured (issue 16): the 2-D plate at dx = H/10
    (1250 particles, 22 050 pairs) took 86 s of wall time on two threads against 65-73 s on
    one; the 3-D block of 4096 particles (271 000 pairs) gained 1.6-2.0x on a quiet machine
    (docs/benchmarks.md, scaling). An explicit ``NUMBA_NUM_THREADS`` in the environment is
    the user's choice and is kept.
    """
    env = os.environ if env is None else env
    if "NUMBA_NUM_THREADS" in env or numba.config.NUMBA_NUM_THREADS < 2:
        return None
    return 1 if n_pairs < SMALL_SCENE_PAIRS else None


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


def _overriding(boundaries, hook):
    """The boundary kinds whose ``hook`` is not the no-op of `solver.boundary.Boundary`."""
    base = getattr(BC.Boundary, hook)
    return [b for b in boundaries if getattr(type(b), hook) is not base]


def _verlet_obstacles(sim):
    """What the Verlet step does not support yet in ``sim`` (an empty list: nothing):
    carried ``H``/``J`` (their rates, the J dissipation), plasticity, fracture, the
    angular-momentum projection and rigid walls (their contact is imposed per stage)."""
    why = []
    if sim.carry_H or sim.carry_J:
        why.append(f"material model {M.model_of(sim.material).name} carries H or J")
    if sim.plastic:
        why.append("plastic material")
    if sim.scene.fracture is not None:
        why.append("fracture")
    if sim.scene.angular_projection and sim.scene.stabilisation.kind == "upwind":
        why.append("angular_projection on")
    if any(getattr(b, "walls", None) for b in sim.boundaries):
        why.append("rigid walls")
    return why


def _refuse_for_verlet(sim):
    """`solver.errors.SceneError` (naming ``integrator``) where `_verlet_obstacles` finds any."""
    why = _verlet_obstacles(sim)
    if why:
        raise SceneError(f"parameter 'integrator': value 'verlet' is not allowed with "
                         f"{', '.join(why)}; allowed: 'rk2' or 'auto' (or verlet on an elastic "
                         f"scene without carried H/J, plasticity, fracture, angular projection "
                         f"or rigid walls)")


def resolve_integrator(sim, choice):
    """The integrator a scene asking for ``choice`` runs with: ``"auto"`` is Störmer–Verlet
    where it is supported (`_verlet_obstacles` finds nothing: one force evaluation per step,
    docs/method-decisions.md) and TVD RK2 elsewhere, so a preset defaulting to it still runs
    when a user picks, say, a J-carrying model; ``"verlet"`` is refused where unsupported."""
    if choice == "auto":
        return "rk2" if _verlet_obstacles(sim) else "verlet"
    if choice == "verlet":
        _refuse_for_verlet(sim)
    return choice


def _as_field(value, X, shape, name):
    if value is None:
        return np.zeros((X.shape[0],) + shape)
    arr = np.asarray(value(X) if callable(value) else value, dtype=float)
    if arr.shape != (X.shape[0],) + shape:
        raise SceneError(f"{name}: expected shape {(X.shape[0],) + shape}, got {arr.shape}")
    return arr.copy()


def _check_plane(F):
    """Refuse a 2-D ``initial_F`` that is not plane strain: the 2-D kernels keep ``F`` plane
    and take the plane-strain stress (`solver.rhs.particle_pass`), which reads only the
    in-plane block."""
    bad = ((F[:, :2, 2] != 0.0).any(axis=1) | (F[:, 2, :2] != 0.0).any(axis=1)
           | (F[:, 2, 2] != 1.0))
    if bad.any():
        a = int(np.argmax(bad))
        raise SceneError(f"initial_F: a 2-D scene is plane strain (F_13 = F_23 = F_31 = F_32 = 0 "
                         f"and F_33 = 1 exactly); particle {a} has F = {F[a].tolist()}")


#: attributes of the crack state that a simulation shows as its own (observers, tests)
_CRACK_ATTRS = {"crack": "crack", "crack_normal": "crack_normal", "crack_time": "crack_time",
                "cut": "cut", "fracture_energies": "energies", "crack_debt": "debt",
                "fracture_log": "log", "crack_tips": "tips", "precut_pairs": "precut_pairs",
                "E_prime": "E_prime", "_mate": "mate"}


#: the methods a caller may replace on an instance (instrumentation, tests): the compiled
#: step would not call them, so a replacement keeps the Python path
_HOOKS = frozenset({"gradient_rates", "momentum_rates", "strong_entries", "impose", "rhs",
                    "_step", "check", "stable_dt", "midpoint_positions"})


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
        validate(scene)
        mat = scene.material
        self.material = mat
        self.dim = scene.dim
        try:
            self.boundaries = BC.lower(scene.boundaries)
        except TypeError as e:
            raise SceneError(f"parameter 'boundaries': {e}") from None
        planes = [pl for b in self.boundaries for pl in b.mirror_planes(b.records)]
        try:
            # cracks rebuild pair vectors from L (solver.fracture): no face closure with them
            self.ref = build_reference(scene.X, scene.volume, scene.dx, scene.dim, scene.h_factor, planes,
                                       close_faces=scene.close_faces and scene.fracture is None,
                                       surface_area=scene.surface_area)
        except ValueError as e:
            raise SceneError(str(e)) from None
        ref = self.ref
        N = ref.n
        self.n = N
        # threads of the stepping (None: numba's count in force; set to None to control it)
        self.threads = step_threads(ref.n_pairs)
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
        self._Jv = self._views.get("J", self._dummy1)  # J for the per-step scan
        # small scenes scan serially, without temporaries, with the finiteness test fused
        # in (`solver.integrator.scan`); large ones over threads
        self._small = ref.n_pairs < SMALL_SCENE_PAIRS
        self._threads_held = False  # `run` holds the step's thread count for the whole run
        # internal variables (plasticity): frozen in the stages, committed once per step
        self.plastic = M.is_plastic(mat)
        if self.plastic:
            self.Cp_inv = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
            self.eps_p = np.zeros(N)
        else:
            self.Cp_inv = np.broadcast_to(np.eye(3), (1, 3, 3)).copy()
            self.eps_p = np.zeros(1)
        self.plastic_work = 0.0
        # ---- boundary conditions on the reference
        prescribed = np.zeros((N, 3), bool)
        for b in self.boundaries:
            b.setup(self)
            b.prescribe(prescribed)
        self.prescribed = prescribed
        self.free = ~prescribed.any(axis=1)
        self._loads = [b for b in self.boundaries if b.has_loads]
        # the kinds that do something in each per-stage hook (small scenes: every call counts)
        self._imposers = _overriding(self.boundaries, "impose")
        self._reactors = _overriding(self.boundaries, "reactions")
        self._graders = [b for b in _overriding(self.boundaries, "gradient") if b.has_gradient]
        self._advancers = _overriding(self.boundaries, "advance")
        self._stage_hooks()
        # ---- the discretisation: feature records and the right-hand side's work arrays
        self.disc = Discretisation(self)
        self.cp, self.cs = self.disc.cp, self.disc.cs
        self.angular, self.angular_mode = self.disc.angular, self.disc.angular_mode
        # the arrays the boundary hooks read and write (aliases, never reassigned)
        self._force, self._v_ext, self._sJ = self.disc.force, self.disc.v_ext, self.disc.sJ
        self._has_fext = bool(self._loads)
        #: the integrator in use (``scene.integrator`` with ``"auto"`` resolved)
        self.integrator = resolve_integrator(self, scene.integrator)
        self._step_rule = I.INTEGRATORS[self.integrator]
        lay = self.layout
        self._verlet_layout = (lay.offset("x"), lay.offset("p"), lay.offset("F"), N,
                               1.0 / float(mat.rho))
        #: whether steps may run compiled (`solver.verlet_loop`; False: always the Python path)
        self.compiled_path = requested_step_path() == "compiled"
        #: the path the last step ran: "compiled" or "python" (None before the first step)
        self.step_path = None
        self._serial = None  # what keeps the compiled path off (`solver.verlet_loop.serial_obstacles`)
        self._fs = np.zeros(5)
        self._ist = np.zeros(3, np.int64)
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
            if self.dim == 2:
                _check_plane(self.F)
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
        self._fsal = None  # the Verlet step's G(v^n), valid for (step_count, t) (`verlet_step`)
        for b in self.boundaries:
            b.initial(self)

    def _stage_hooks(self, fuse=True):
        """Split the constraints for the stage sweeps (small scenes: every call from Python
        costs about a microsecond, a step of the 2-D plate a few hundred).

        A leading imposer with ``strong_entries`` (the prescribed velocities, imposed first)
        has its strong entries written by the integrator's stage sweeps
        (`strong_entries`); the rest impose in their hooks. A last reactor with
        ``reaction_entries`` (the prescribed velocities when no wall follows them) has the
        internal force of its strong entries taken inside `assemble_rates`
        (`solver.discretisation`), its faces' part in ``face_reactions``. ``fuse=False``
        calls every hook instead (the same results bit for bit; tests compare the two).
        """
        imp = self._imposers
        self._serial = None
        self._strong_kind = imp[0] if fuse and imp and hasattr(imp[0], "strong_entries") else None
        self._imposers_rest = imp[1:] if self._strong_kind is not None else list(imp)
        self._no_entries = (np.zeros(0, np.int64), np.zeros(0))
        react = self._reactors
        last = react[-1] if fuse and react and hasattr(react[-1], "reaction_entries") else None
        self._reaction_kind = last
        self._reactors_head = react[:-1] if last is not None else list(react)
        self._reaction_idx = last.reaction_entries() if last is not None else (np.zeros(0, np.int64),) * 2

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

    def boundary_of(self, record):
        """``(kind, index)`` of the scene's boundary record ``record`` (the object itself)."""
        for b in self.boundaries:
            for i, rec in enumerate(b.records):
                if rec is record:
                    return b, i
        raise KeyError(getattr(record, "name", record))

    def replace_boundary(self, old, new):
        """A live edit between two steps: the scene's boundary record ``old`` (the object
        itself) replaced by ``new`` of the same kind and geometry; only load data may
        change (`solver.boundary.Boundary.replace`). Returns the fields changed."""
        kind, i = self.boundary_of(old)
        changed = kind.replace(i, new)
        self._fsal = None  # the faces' penalty in the Verlet step's G may change
        self._serial = None  # the time functions may change (`solver.verlet_loop`)
        bcs = self.scene.boundaries
        bcs[next(j for j, r in enumerate(bcs) if r is old)] = new
        return changed

    def replace_fracture(self, new):
        """A live edit of the fracture strength or energy (`solver.fracture.crack.replace_record`)."""
        return FR.replace_record(self, new)

    def replace_material(self, new):
        """A live edit between two steps: the material record replaced by ``new`` of the
        same model (any of its parameters may change: ``E``, ``ν``, ``ρ0``, the model's own).

        What depends on the material is brought up to date: the wave speeds at ``F = I``
        ``c_p = sqrt((κ + 4μ/3)/ρ0)``, ``c_s = sqrt(μ/ρ0)`` (hence the next CFL step
        ``Δt = cfl h / max_a(c_p / λ_min,a)``, `stable_dt`), the upwind stabilisation's
        ``ρ0, c_p, c_s`` (method.md §3), the particle masses ``ρ0 Ω_a`` and the crack
        modulus ``E'``. The deformation (``x``, ``F``, ``H``, ``J``) and the internal
        variables are kept, and so are the *velocities*: a new density scales the momentum
        ``p = ρ0 v`` by ``ρ0_new / ρ0_old`` (the motion goes on, its inertia changes). The
        energy ``K + W`` jumps by what the new constants give the same state (the caller
        accounts for it).

        A model change (another record type: other carried fields and kernels) is a
        ``ValueError``; it needs a rebuild. Returns the record fields changed (``[]``
        when ``new`` equals the record in use).
        """
        old = self.material
        if not M.is_material(new):
            raise ValueError(f"not a material record: {new!r}")
        if type(new) is not type(old):
            raise ValueError(f"it changes the constitutive model ({M.model_of(old).name} -> "
                             f"{M.model_of(new).name})")
        changed = [f for f in old._fields if getattr(old, f) != getattr(new, f)]
        if not changed:
            return []
        if new.rho != old.rho:
            self.p[:] *= new.rho / old.rho
            self.mass = new.rho * self.ref.volume
            self._verlet_layout = self._verlet_layout[:4] + (1.0 / float(new.rho),)
        self._fsal = None  # the Verlet step's G(v^n) is formed again
        self._serial = None
        self.material = self.scene.material = new
        disc = self.disc
        disc.cp, disc.cs = M.wave_speeds(new)
        disc.stab = disc.stab._replace(rho=float(new.rho), cp=disc.cp, cs=disc.cs)
        self.cp, self.cs = disc.cp, disc.cs
        if self.cracks is not None:
            self.cracks.E_prime = FR.plane_strain_modulus(new)
        return changed

    def wall_reaction(self, i=0):
        """Reaction force (N, or N m-1 in 2-D) of wall ``i`` on the body at the last stage."""
        walls = [w for b in self.boundaries for w in getattr(b, "walls", ())]
        return walls[i].reaction.copy()

    def impose(self, U, t, strong=True):
        """The constraints after a stage (every kind's ``impose``); their work (J). With
        ``strong=False`` the strong entries (`strong_entries`) are left out: the integrator's
        stage sweep has written them."""
        work = 0.0
        for b in (self._imposers if strong else self._imposers_rest):
            work += b.impose(self, U, t)
        return work

    def strong_entries(self, t):
        """``(idx, val)``: the entries of the state buffer that the constraints set to fixed
        values after a stage at time ``t`` (flat indices (E,) int64, values (E,)); the
        prescribed velocities' strong entries (their work is counted in their ``advance``),
        empty arrays when there are none."""
        kind = self._strong_kind
        if kind is None:
            return self._no_entries
        return kind.strong_entries(self, t)

    def midpoint_positions(self, U0, U, dt):
        """Positions at the step's midpoint about which the angular projection acts in stage 2."""
        if not self.angular:
            return None
        V0 = self._views_of(U0)
        return V0["x"] + 0.5 * dt * (V0["p"] + self.p) / self.material.rho

    def _external_forces(self, t):
        fext = self.disc.fext
        fext[:] = 0.0
        for b in self._loads:
            b.loads(self, t, fext)
        if self.dim == 2:
            fext[:, 2] = 0.0
        return fext

    # ------------------------------------------------------------------ right-hand side
    def rhs(self, U, t, dU, x_hat=None):
        """Evaluate ``dU/dt`` at state ``U`` and time ``t`` into ``dU``
        (`solver.discretisation.Discretisation.rhs`). Returns the external power (W)."""
        return self.disc.rhs(self, U, t, dU, x_hat)

    def gradient_rates(self, U, t, dU):
        """``dF = ∇₀v`` of ``U`` into ``dU`` (`solver.discretisation.Discretisation.gradient_rates`)."""
        self.disc.gradient_rates(self, U, t, dU)

    def momentum_rates(self, U, t, dU):
        """``dp``, ``dx`` of ``U`` into ``dU`` (`solver.discretisation.Discretisation.momentum_rates`)."""
        return self.disc.momentum_rates(self, U, t, dU)

    # ------------------------------------------------------------------ time stepping
    def stable_dt(self):
        """CFL time step ``cfl · h / max_a(c_p / λ_min,a)`` (s), times the reference's
        ``dt_scale`` (<= 1: the free-face closure's stiffer boundary operator)."""
        if self._scan_cache is not None and self._scan_cache[0] == self.step_count:
            smin = self._scan_cache[1]
        elif self._small:
            smin = I.scan(self.U, self.F, self._Jv, self.carry_J, self.dim)[3]
        else:
            smin = I.scan_parallel(self.F, self._Jv, self.carry_J, self.dim)[2]
        smin = max(smin, 1e-12)
        return self.scene.cfl * self.ref.h * smin / self.cp * self.ref.dt_scale

    def step(self, dt=None):
        """Advance one step of size ``dt`` (default: the CFL step). Returns ``dt``.

        Compiled (`solver.verlet_loop.verlet_chunk`, one call) where `compiled_ok`, else the
        Python path; the same results bit for bit either way (`step_path` says which ran)."""
        if (dt is None or dt > 0.0) and self.compiled_ok():  # (a zero step: Python's)
            self.steps_towards(math.inf, 0.0, math.inf, math.inf, 1,
                               self.stable_dt() if dt is None else dt)
            return self.dt
        self.step_path = "python"
        t0 = _time.perf_counter()
        # numba's thread count is per calling thread (the workbench steps in a worker):
        # set for this step and given back, so the caller's count is untouched (`run` sets
        # it once for all its steps)
        prev = numba.get_num_threads() if self.threads is not None and not self._threads_held else None
        if prev is not None and prev != self.threads:
            numba.set_num_threads(self.threads)
        try:
            self._step(dt)
        finally:
            if prev is not None and prev != self.threads:
                numba.set_num_threads(prev)
        self.wall_time += _time.perf_counter() - t0
        self.check()
        return self.dt

    def compiled_ok(self):
        """Whether the next steps run compiled: `compiled_path` is on, no method in
        ``_HOOKS`` is replaced on the instance, and `solver.verlet_loop.serial_obstacles`
        finds nothing (kept until a live edit or a change of the stage hooks clears it)."""
        if (not self.compiled_path or _HOOKS & self.__dict__.keys()
                or self._step_rule is not I.verlet_step):
            return False
        if self._serial is None:
            self._serial = VL.serial_obstacles(self)
        if self._serial == ["more than one thread"] or not VL.one_thread(self):
            self._serial = VL.serial_obstacles(self)  # the thread count may have changed
        return not self._serial

    def steps_towards(self, target, tol, t_due=math.inf, t_stop=math.inf, max_steps=1,
                      dt=0.0):
        """Up to ``max_steps`` compiled steps towards the time ``target`` (s), each as
        `solver.integrator.step_towards` takes it (landing within ``tol``), stopping after
        the step that reaches ``t_due - tol`` or ``t_stop``; ``dt > 0``: steps of that size
        instead, none landed (`step`, `solver.benchmarks.profile`). Returns the steps taken, or None when the compiled path does
        not cover this scene (`compiled_ok`; nothing done: take the Python path).

        The state, clock, step count, external work, the Verlet step's kept gradient
        (``_fsal``) and the scan (`check`'s, reused by `stable_dt`) come out as the Python
        path leaves them, bit for bit; ``wall_time`` grows by the call's wall time. A step
        whose scan fails stops the call and `check` raises its `NumericalFailure` (the same
        step, particle and message as the Python path)."""
        if not self.compiled_ok():
            return None
        if self._dt0 is None:
            self._dt0 = self.stable_dt()
        if self._scan_cache is not None and self._scan_cache[0] == self.step_count:
            smin = self._scan_cache[1]
        else:
            smin = I.scan(self.U, self.F, self._Jv, self.carry_J, self.dim)[3]
        fsal = self._fsal
        fs, ist = self._fs, self._ist
        fs[0], fs[1], fs[2], fs[3] = self.t, self.external_work, self.dt, smin
        fs[4] = 0.0 if fsal is None else fsal[1]
        ist[0], ist[1], ist[2] = self.step_count, -1 if fsal is None else fsal[0], 0
        prev = numba.get_num_threads() if self.threads is not None and not self._threads_held else None
        if prev is not None and prev != self.threads:
            numba.set_num_threads(self.threads)
        t0 = _time.perf_counter()
        try:
            taken = VL.verlet_chunk(*VL.chunk_arguments(self), fs, ist, float(dt), float(target),
                                    float(tol), float(t_due), float(t_stop), int(max_steps))
        finally:
            self.wall_time += _time.perf_counter() - t0
            if prev is not None and prev != self.threads:
                numba.set_num_threads(prev)
        self.t, self.external_work, self.dt = float(fs[0]), float(fs[1]), float(fs[2])
        self.step_count = int(ist[0])
        if taken:
            self._fsal = (int(ist[1]), float(fs[4]), self.dt)
            self._scan_cache = (self.step_count, float(fs[3]))
        self.step_path = "compiled"
        if ist[2]:
            self.check()  # raises the scan's failure with its diagnosis
        return taken

    def _step(self, dt):
        if dt is None:
            dt = self.stable_dt()
        if self._dt0 is None:
            self._dt0 = self.stable_dt()
        t = self.t
        work = self._step_rule(self, dt)
        for b in self._advancers:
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

    def check(self):
        """Raise `NumericalFailure` on NaN/inf, ``J <= 0`` or a collapsing time step."""
        if self._small:
            finite, jmin, k, smin = I.scan(self.U, self.F, self._Jv, self.carry_J, self.dim)
        else:
            finite = bool(np.all(np.isfinite(self.U)))
        if not finite:
            for name, arr in self._views.items():
                bad = ~np.isfinite(arr.reshape(self.n, -1)).all(axis=1)
                if bad.any():
                    a = int(np.argmax(bad))
                    raise NumericalFailure(
                        f"non-finite {name} at particle {a} (X = {self.X[a].tolist()}) at t = {self.t:.6g} s, "
                        f"step {self.step_count}", name, a, self.t, self.step_count)
        if not self._small:
            jmin, k, smin = I.scan_parallel(self.F, self._Jv, self.carry_J, self.dim)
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
        """Advance to ``t_end`` (s) with ``callbacks`` (`solver.integrator.run`), the step's
        thread count set once for the whole run (and given back after it)."""
        with self.holding_threads():
            return I.run(self, t_end, callbacks)

    @contextmanager
    def holding_threads(self):
        """Set the steps' thread count (`threads`) for the calling thread once, for every
        step inside (each `step` then skips setting it and giving it back: about 2 µs of a
        step); the caller's count is restored after. Callbacks inside run at that count."""
        if self.threads is None or self._threads_held:
            yield
            return
        prev = numba.get_num_threads()
        if prev != self.threads:
            numba.set_num_threads(self.threads)
        self._threads_held = True
        try:
            yield
        finally:
            self._threads_held = False
            if prev != self.threads:
                numba.set_num_threads(prev)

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
        return self.disc.first_piola(self)

    def velocity_gradient(self):
        """``G_a = ∇0 v`` per particle (N,3,3) as the scheme computes it (1/s)."""
        dU = np.zeros_like(self.U)
        self.rhs(self.U, self.t, dU)
        return self.disc.G_ext[: self.n].copy()

    def rates(self):
        """``dU/dt`` at the current state as named views."""
        dU = np.zeros_like(self.U)
        self.rhs(self.U.copy(), self.t, dU)
        return self.views(dU)


for _name, _field in _CRACK_ATTRS.items():
    setattr(Simulation, _name, property(lambda self, f=_field: getattr(self.cracks, f),
                                        doc=f"``cracks.{_field}`` (`solver.fracture.crack.CrackState`)"))
