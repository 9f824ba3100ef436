"""The crack state of a running simulation and the fracture step the time loop calls.

`CrackState` holds what fracture adds to a simulation (flags, normals, insertion times, the
cut-pair mask, the energy ledger, the cohesive debts, the tips of 2-D cracks); `setup`
makes it on the reference (notches and pre-cracks cut, the prescribed crack's path) and
`fracture_step` runs once after every time step: cohesive payments, then the insertions
that the prescribed path and the principal-stress criterion call for, then one local
rebuild of the corrections. The kernels are in `solver.fracture.kernels`, the physics in
the package docstring (`solver.fracture`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from solver import materials as M
from solver.boundary.base import same_value
from solver.errors import SceneError
from solver.fracture.analytic import critical_stress
from solver.fracture.cutting import (
    Corrections,
    PairGraph,
    cut_by_segment,
    cut_by_segment_local,
    mate_slots,
    rebuild_all_pairs,
    rebuild_local,
    slot_owners,
)
from solver.fracture.kernels import (
    CrackArrays,
    InsertionRule,
    Kinematics,
    insert_cracks,
    pay_cohesive_debts,
    principal_pass,
    select_local_maxima,
)


@dataclass
class CrackState:
    """What fracture adds to a simulation of ``N`` particles and ``M`` pair slots.

    crack (N,) int8: 1 where cracked; crack_normal (N,3): reference crack normals;
    crack_time (N,): insertion times (s, NaN where intact); cut (M,) int8: cut pair slots;
    energies (3,): released, dissipated, kinetic at insertions (J or J m-1);
    debt (N or 1,): cohesive rule, fracture energy still owed per particle (J or J m-1);
    log: (step, t, particles inserted, pairs cut, slots rebuilt); tips: 2-D crack tips
    ``{"pos", "dir", "active"}`` in the reference; E_prime: ``E/(1−ν²)`` (Pa).
    """

    crack: np.ndarray
    crack_normal: np.ndarray
    crack_time: np.ndarray
    cut: np.ndarray
    mate: np.ndarray
    owner: np.ndarray
    energies: np.ndarray
    debt: np.ndarray
    allowed: np.ndarray
    visited: np.ndarray
    E_prime: float
    log: list = field(default_factory=list)
    tips: list = field(default_factory=list)
    path: tuple | None = None
    precut_pairs: int = 0

    def arrays(self) -> CrackArrays:
        """The arrays the kernels write, bundled."""
        return CrackArrays(self.cut, self.crack, self.crack_normal, self.visited, self.debt,
                           self.energies)


def pair_graph(sim) -> PairGraph:
    """The reference's pair graph with the crack state's mates and owners."""
    ref, cs = sim.ref, sim.cracks
    return PairGraph(ref.Xall, ref.volume, ref.indptr, ref.nbr, cs.mate, cs.owner)


def _bad(name, value, allowed):
    raise SceneError(f"parameter '{name}': value {value!r} is not allowed; allowed: {allowed}")


def plane_strain_modulus(mat) -> float:
    """``E' = E / (1 − ν²) = 2μ / (1 − ν)`` (Pa) of a material record from its small-strain
    moduli (plane strain; a 3-D crack front is locally so)."""
    mu = M.shear_modulus(mat)
    K = M.bulk_modulus(mat)
    nu = (3 * K - 2 * mu) / (2 * (3 * K + mu))
    return 2 * mu / (1 - nu)


def setup(sim) -> CrackState:
    """The crack state of ``sim`` (its `Fracture` record validated), notches and pre-cracks
    cut, the prescribed crack's particles and arrival times."""
    fr = sim.fracture
    ref = sim.ref
    mat = sim.material
    N = ref.n
    bad = _bad
    if M.is_plastic(mat):
        bad("fracture", "with " + type(mat).__name__, "an elastic material (fracture with "
            "plasticity is not implemented)")
    if not (fr.sigma_max > 0) or math.isnan(fr.sigma_max):
        bad("fracture.sigma_max", fr.sigma_max, "value > 0 (inf: no stress-driven cracks)")
    if not (math.isfinite(fr.fracture_energy) and fr.fracture_energy >= 0):
        bad("fracture.fracture_energy", fr.fracture_energy, "finite value >= 0")
    if not (0.5 <= fr.face_extent <= 1.0):
        bad("fracture.face_extent", fr.face_extent, "0.5 <= value <= 1.0")
    if fr.precracks and sim.dim != 2:
        bad("fracture.precracks", "in 3-D", "segments in 2-D scenes only")
    allowed = np.ones(N, bool) if fr.region is None else np.asarray(fr.region(ref.X), bool)
    cs = CrackState(
        crack=np.zeros(N, np.int8), crack_normal=np.zeros((N, 3)), crack_time=np.full(N, np.nan),
        cut=np.zeros(ref.n_pairs, np.int8), mate=mate_slots(ref.indptr, ref.nbr, N),
        owner=slot_owners(ref.indptr), energies=np.zeros(3),
        debt=np.zeros(N if fr.cohesive else 1), allowed=allowed, visited=np.zeros(N, bool),
        E_prime=plane_strain_modulus(mat))
    sim.cracks = cs
    affected = np.zeros(N, bool)
    for seg in fr.precracks:
        p0 = np.asarray(seg[0], float)[:2]
        p1 = np.asarray(seg[1], float)[:2]
        if not (np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))) or np.allclose(p0, p1):
            bad("fracture.precracks", [list(p0), list(p1)], "two distinct finite points")
        cut_by_segment(p0, p1, pair_graph(sim), N, cs.cut, affected)
        u = np.zeros(3)
        u[:2] = (p1 - p0) / np.linalg.norm(p1 - p0)
        for end, direction in ((p1, u), (p0, -u)):
            pt = np.zeros(3)
            pt[:2] = end
            if _inside(sim, pt):
                _add_tip(sim, pt, direction)
    if affected.any():
        rebuild(sim, affected)
    cs.precut_pairs = int(cs.cut.sum())
    # prescribed-speed crack: the particles on its line and their arrival times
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
        arrival = pc.t_start + np.maximum(s_along[idx], 0.0) / pc.speed
        # in 2-D each line particle's share of the line is the segment of half-length
        # face_extent Δx round its foot on the line (overlapping: no pair bridges a gap)
        foot = np.asarray(pc.start, float)[None, :] + s_along[idx, None] * d[None, :]
        half = fr.face_extent * ref.dx * d
        cs.path = (idx, arrival, nX, np.stack([foot - half, foot + half], axis=1))
        if sim.dim == 2 and fr.fracture_energy > 0:
            if not fr.cohesive:
                bad("fracture.fracture_energy", fr.fracture_energy, "0 with a prescribed crack "
                    "unless fracture.cohesive is True (its faces pay G_f by the cohesive rule)")
            # G_f times the line's length, shared by the particles of each spacing of it
            col = np.rint(2.0 * s_along[idx] / ref.dx).astype(np.int64)  # half-spacing keys
            _, inv, count = np.unique(col, return_inverse=True, return_counts=True)
            cs.path += (fr.fracture_energy * ref.dx / count[inv],)
    return cs


def rebuild(sim, affected):
    """Rebuild the corrections of the ``affected`` particles (and, when a ghost's source is
    among them, every pair vector); returns the number of slots rewritten."""
    ref = sim.ref
    cs = sim.cracks
    N = ref.n
    g = PairGraph(ref.Xall, ref.vol_all, ref.indptr, ref.nbr, cs.mate, cs.owner)
    corr = Corrections(ref.L, ref.Xab, ref.Xba, ref.A, ref.Cn)
    n_slots = rebuild_local(affected, g, cs.cut, ref.h, sim.dim, N, corr)
    src = ref.ghost_src
    if src.shape[0] and affected[src].any():
        # a ghost's stencil mirrors its source's: refresh them and every pair vector
        T = ref.ghost_T
        ref.L[N:] = np.einsum("gij,gjk,glk->gil", T, ref.L[src], T)
        rebuild_all_pairs(g, cs.cut, ref.h, sim.dim, corr)
        n_slots = ref.n_pairs
    return n_slots


def threshold(sim) -> float:
    """Critical principal stress ``max(σ_max, sqrt(E' G_f / (π Δx)))`` (Pa) in use now."""
    fr = sim.fracture
    return critical_stress(fr.sigma_max, fr.fracture_energy, sim.cracks.E_prime, sim.ref.dx)


def insert_at(sim, indices, normals, forced=False, affected=None, track=None):
    """Insert cracks at particles ``indices`` now (jump state, velocity jump, pair cuts).

    ``normals`` (N,3): spatial principal directions (the reference normal is ``Fᵀn``
    normalised) or, with ``forced``, the reference crack normals themselves. ``track``
    (default: the scene's ``Fracture.tip_tracking``, 2-D only): a particle within
    ``1.5 Δx`` of an active crack tip, not behind it, extends that crack from the tip
    along its own crack plane (`tip_segment`); any other starts a crack through itself
    with two tips. Without ``affected`` the corrections are rebuilt at once; with it (a
    (N,) bool array) the caller rebuilds. Returns the number of pairs cut.
    """
    fr = sim.fracture
    cs = sim.cracks
    ref = sim.ref
    N = sim.n
    idx = np.asarray(indices, np.int64)
    own = affected is None
    if own:
        affected = np.zeros(N, bool)
    nrm = np.asarray(normals, float)[idx]
    if not forced:  # N ∝ Fᵀ n
        nrm = np.einsum("aji,aj->ai", sim.F[idx], nrm)
    if sim.dim == 2:
        nrm[:, 2] = 0.0
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    Nref = np.zeros((N, 3))
    Nref[idx] = nrm
    segs = np.zeros((idx.size, 2, 3))
    use = np.zeros(idx.size, bool)
    if track is None:
        track = fr.tip_tracking
    if track and sim.dim == 2:
        for q, a in enumerate(idx):
            seg = tip_segment(sim, int(a), nrm[q])
            if seg is not None:
                segs[q] = seg
                use[q] = True
    state = Kinematics(sim.F, sim._views.get("H", sim._dummy3x3), sim._views.get("J", sim._dummy1),
                       sim.p, sim.carry_H, sim.carry_J)
    rule = InsertionRule(sim.dim, ref.dx, fr.face_extent * ref.dx, float(fr.fracture_energy),
                         sim.material.rho, bool(fr.cohesive))
    ncut = insert_cracks(sim.material, idx, Nref, True, state, pair_graph(sim), cs.arrays(), rule,
                         affected, segs, use)
    cs.crack_time[idx] = sim.t
    if own and idx.size:
        n_slots = rebuild(sim, affected)
        cs.log.append((sim.step_count, sim.t, int(idx.size), int(ncut), n_slots))
        sim._scan_cache = None
    return ncut


def open_path(sim, now, affected):
    """Open the prescribed crack where its front has passed: ``now`` (bool, over the path's
    particles) marks the particles it reaches in this step. Returns the number of pairs cut.

    2-D: the pairs that cross the line within each such particle's share of it (the segment
    of half-length ``face_extent Δx`` round its foot) are cut, and the particle is flagged
    (crack, normal, time); its state is not touched. No jump state: the faces are released
    by the scheme's own waves, like any free surface. When the line lies between two rows
    (the preset's plate) both faces are alike and a mode I crack stays symmetric to
    round-off; the jump state at the particles of one row (the criterion's rule) put that
    row on one face with a fixed ``σ_yy`` and an odd–even oscillation normal to the face
    (issue 13 item 3; docs/method-decisions.md, "Crack faces"). With ``G_f > 0`` (cohesive
    rule) each flagged particle owes its share of ``G_f`` times the line's length, paid by
    `pay_cohesive_debts`. 3-D: the jump-state insertion through each particle's plane
    (`insert_at`).
    """
    cs = sim.cracks
    idx, _, nX, segs = cs.path[:4]
    due = idx[now]
    if sim.dim != 2:
        normals = np.zeros((sim.n, 3))
        normals[due] = nX
        return insert_at(sim, due, normals, True, affected, track=False)
    g = pair_graph(sim)
    before = int(cs.cut.sum())
    for a, seg in zip(due, segs[now]):
        cut_by_segment_local(seg[0], seg[1], int(a), g, sim.n, cs.cut, affected, cs.visited)
    cs.crack[due] = 1
    cs.crack_normal[due] = nX
    cs.crack_time[due] = sim.t
    if len(cs.path) > 4:
        cs.debt[due] += cs.path[4][now]
    return int(cs.cut.sum()) - before


def tip_segment(sim, a, N):
    """The crack of particle ``a`` (reference normal ``N``) as a tip extension, or None.

    The nearest active tip within ``1.5 Δx`` of ``X_a`` and not behind it (``(X_a − T)·d ≥
    −Δx/2``) grows along ``a``'s crack plane, forwards: from ``T`` by ``ℓ`` so that it passes
    ``X_a`` by half a spacing (``Δx/2 ≤ ℓ ≤ 1.5 Δx``); the tip moves to the segment's end.
    Without such a tip the crack starts at ``a`` (the plane through ``X_a``) and gets two
    tips at the ends of its face. Tips that leave the body stop.
    """
    dx = sim.ref.dx
    Xa = sim.X[a]
    d = np.array([-N[1], N[0], 0.0])
    best, bd = None, 1.5 * dx + 1e-12
    for t in sim.cracks.tips:
        if not t["active"]:
            continue
        r = Xa - t["pos"]
        dist = float(np.linalg.norm(r[:2]))
        if dist <= bd and float(r @ t["dir"]) >= -0.5 * dx:
            best, bd = t, dist
    if best is None:
        e = sim.fracture.face_extent * dx / max(abs(d[0]), abs(d[1]))
        for sgn in (1.0, -1.0):
            _add_tip(sim, Xa + sgn * e * d, sgn * d)
        return None
    if d @ best["dir"] < 0:
        d = -d
    ell = float(np.clip((Xa - best["pos"]) @ d + 0.5 * dx, 0.5 * dx, 1.5 * dx))
    p0 = best["pos"].copy()
    p1 = p0 + ell * d
    best["pos"] = p1
    best["dir"] = d
    if not _inside(sim, p1):
        best["active"] = False
    return np.stack([p0, p1])


def _inside(sim, point):
    """Whether a reference point lies within the body (a particle within ``Δx``)."""
    d2 = np.sum((sim.X[:, :2] - point[:2]) ** 2, axis=1)
    return bool(d2.min() <= sim.ref.dx**2)


def _add_tip(sim, pos, direction):
    sim.cracks.tips.append({"pos": np.asarray(pos, float).copy(),
                            "dir": np.asarray(direction, float).copy(),
                            "active": _inside(sim, pos)})


def fracture_step(sim):
    """Insert the cracks this step calls for, then rebuild locally (after every step)."""
    N = sim.n
    cs = sim.cracks
    if sim.fracture.cohesive:
        owing = np.nonzero(cs.debt > 0.0)[0]
        if owing.size:
            ref = sim.ref
            pay_cohesive_debts(owing, pair_graph(sim), cs.arrays(), sim.F, sim.p,
                               sim.material.rho, sim.free, N,
                               threshold(sim) * ref.dx ** (sim.dim - 1), sim.dt)
    affected = np.zeros(N, bool)
    inserted = 0
    ncut = 0
    if cs.path is not None:
        now = (cs.path[1] <= sim.t * (1 + 1e-12)) & (cs.crack[cs.path[0]] == 0)
        if now.any():
            ncut += open_path(sim, now, affected)
            inserted += int(now.sum())
    thr = threshold(sim)
    if math.isfinite(thr):
        ref = sim.ref
        H = sim._views.get("H", sim._dummy3x3)
        J = sim._views.get("J", sim._dummy1)
        eligible = (cs.crack == 0) & cs.allowed & sim.free
        sig1 = np.empty(N)
        nrm = np.zeros((N, 3))
        principal_pass(sim.material, sim.dim, sim.F, H, J, sim.carry_H, sim.carry_J, eligible,
                       thr, sig1, nrm)
        cand = np.nonzero(sig1 >= thr)[0]
        if cand.size:
            order = cand[np.argsort(-sig1[cand], kind="stable")].astype(np.int64)
            acc = select_local_maxima(order, ref.indptr, ref.nbr, N, np.zeros(N, bool))
            ncut += insert_at(sim, acc, nrm, False, affected)
            inserted += acc.size
    if inserted:
        n_slots = rebuild(sim, affected)
        cs.log.append((sim.step_count, sim.t, inserted, ncut, n_slots))
        sim._scan_cache = None


#: fields of the `Fracture` record a live edit may change (read at every step)
LIVE_FIELDS = ("sigma_max", "fracture_energy")


def replace_record(sim, new):
    """A live edit between two steps: the scene's `Fracture` record replaced by ``new``,
    which may differ only in `LIVE_FIELDS`; returns the names changed (``ValueError``
    naming the field otherwise)."""
    old = sim.fracture
    changed = []
    for f in fields(old):
        a, b = getattr(old, f.name), getattr(new, f.name)
        if f.name == "prescribed" or same_value(a, b):
            continue
        if f.name not in LIVE_FIELDS:
            raise ValueError(f"it changes the fracture {f.name}")
        changed.append(f.name)
    if not (new.sigma_max > 0) or math.isnan(new.sigma_max):
        _bad("fracture.sigma_max", new.sigma_max, "value > 0 (inf: no stress-driven cracks)")
    if not (math.isfinite(new.fracture_energy) and new.fracture_energy >= 0):
        _bad("fracture.fracture_energy", new.fracture_energy, "finite value >= 0")
    sim.fracture = sim.scene.fracture = new
    return changed
