"""The crack state of a running simulation and the fracture step the time loop calls.

`CrackState` holds what fracture adds to a simulation (flags, normals, insertion times, the
cut-pair mask, the energy ledger, the cohesive debts, the tips of 2-D cracks); `setup`
makes it on the reference (notches and pre-cracks cut, the prescribed crack's path) and
`fracture_step` runs once after every time step: cohesive payments, then the insertions
that the prescribed path and the principal-stress criterion call for (`insert_at`: both
faces alike, `insert_between`, or the jump state), then one local rebuild of the
corrections. The kernels are in `solver.fracture.kernels`, the physics in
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
    cut_by_plane_at,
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
    face_mate (N,) int64: at the particle across a stress-driven crack from the one that
    failed (its face mate, `insert_between`) the failed particle's index, −1 elsewhere;
    debt (N or 1,): cohesive rule, fracture energy still owed per particle (J or J m-1);
    keep (M,): each pair slot's weight in the corrections (1; below 1 while a stress-driven
    cut is released gradually, `release_step`); release_t0 (M,): when that release began (s,
    NaN elsewhere); release: its duration in acoustic times of Δx (``τ = release Δx / c_p``;
    0, the default: the pairs are cut at once); release_shape: "linear" or "cosine" ramp;
    compatible: after a stress-driven insertion, reset the normal column ``F N`` of the
    rebuilt particles (but those just ahead of a crack tip) to the discrete gradient of the
    positions on the new stencil (`make_compatible`; default on, `COMPATIBLE`; off: F kept);
    compatible_part: "normal" (the default, ``F N``) or "full" (all of ``F`` and no particle
    spared ahead of a tip: the rule of docs/benchmarks.md §6.3, for comparison);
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
    face_mate: np.ndarray
    visited: np.ndarray
    E_prime: float
    keep: np.ndarray | None = None
    release_t0: np.ndarray | None = None
    release: float = 0.0
    release_shape: str = "linear"
    compatible: bool = False
    compatible_part: str = "normal"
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
        debt=np.zeros(N if fr.cohesive else 1), allowed=allowed, face_mate=np.full(N, -1, np.int64),
        visited=np.zeros(N, bool),
        E_prime=plane_strain_modulus(mat), keep=np.ones(ref.n_pairs),
        release_t0=np.full(ref.n_pairs, np.nan), compatible=COMPATIBLE,
        compatible_part=COMPATIBLE_PART)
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
    n_slots = rebuild_local(affected, g, cs.cut, cs.keep, ref.h, sim.dim, N, corr)
    src = ref.ghost_src
    if src.shape[0] and affected[src].any():
        # a ghost's stencil mirrors its source's: refresh them and every pair vector
        T = ref.ghost_T
        ref.L[N:] = np.einsum("gij,gjk,glk->gil", T, ref.L[src], T)
        rebuild_all_pairs(g, cs.cut, cs.keep, ref.h, sim.dim, corr)
        n_slots = ref.n_pairs
    return n_slots


def threshold(sim) -> float:
    """Critical principal stress ``max(σ_max, sqrt(E' G_f / (π Δx)))`` (Pa) in use now."""
    fr = sim.fracture
    return critical_stress(fr.sigma_max, fr.fracture_energy, sim.cracks.E_prime, sim.ref.dx)


def faces_alike(fr) -> bool:
    """Whether stress-driven insertions use the two-face rule (`insert_between`): always
    with the cohesive rule or without a fracture energy. The jump state (`insert_cracks`)
    is kept only where ``G_f > 0`` must be paid at insertion by the release alone (cohesive
    rule off): there no opening pays it later (docs/method-decisions.md, "Crack faces,
    stress-driven")."""
    return bool(fr.cohesive) or not fr.fracture_energy > 0.0


def insert_at(sim, indices, normals, forced=False, affected=None, track=None):
    """Insert cracks at particles ``indices`` now (pair cuts; the jump state only where
    `faces_alike` is false).

    ``normals`` (N,3): spatial principal directions (the reference normal is ``Fᵀn``
    normalised) or, with ``forced``, the reference crack normals themselves. ``track``
    (default: the scene's ``Fracture.tip_tracking``, 2-D only): a particle within
    ``1.5 Δx`` of an active crack tip, not behind it, extends that crack from the tip
    along its own crack plane (`tip_segment`); any other starts a crack with two tips.
    With `faces_alike` (the presets' cohesive rule, or ``G_f = 0``) the crack runs between
    the particle and its mate across it, both faces alike (`insert_between`); otherwise
    through the particle, which gets the traction-free jump state (`insert_cracks`).
    Without ``affected`` the corrections are rebuilt at once; with it (a (N,) bool array)
    the caller rebuilds. Returns the number of pairs cut.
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
    if track is None:
        track = fr.tip_tracking
    track = bool(track) and sim.dim == 2
    if faces_alike(fr):
        ncut = insert_between(sim, idx, nrm, not forced, affected, track)
    else:
        Nref = np.zeros((N, 3))
        Nref[idx] = nrm
        segs = np.zeros((idx.size, 2, 3))
        use = np.zeros(idx.size, bool)
        if track:
            for q, a in enumerate(idx):
                seg = tip_segment(sim, int(a), nrm[q])
                if seg is not None:
                    segs[q] = seg
                    use[q] = True
        state = Kinematics(sim.F, sim._views.get("H", sim._dummy3x3),
                           sim._views.get("J", sim._dummy1), sim.p, sim.carry_H, sim.carry_J)
        rule = InsertionRule(sim.dim, ref.dx, fr.face_extent * ref.dx, float(fr.fracture_energy),
                             sim.material.rho, bool(fr.cohesive))
        ncut = insert_cracks(sim.material, idx, Nref, True, state, pair_graph(sim), cs.arrays(),
                             rule, affected, segs, use)
    cs.crack_time[idx[cs.crack[idx] == 1]] = sim.t  # not a tie's mirror made a face mate
    if own and idx.size:
        n_slots = rebuild(sim, affected)
        cs.log.append((sim.step_count, sim.t, int(idx.size), int(ncut), n_slots))
        sim._scan_cache = None
    return ncut


#: relative difference of principal stresses below which neighbours crack in the same step
#: (`select_local_maxima`): round-off of a mirror-symmetric state is ~1e-11
TIE_RTOL = 1e-8
#: whether new crack states reset the incompatible F of stress-driven insertions
#: (`make_compatible`): on, docs/benchmarks.md §6.4 (faces traction-free to 3 %)
COMPATIBLE = True
#: which part of F the reset touches ("normal": the column F N; "full": all of F)
COMPATIBLE_PART = "normal"
#: `make_compatible` spares the rebuilt particles within this many spacings ahead of an
#: active 2-D crack tip: their stress decides the next insertion (the full reset there slowed
#: the branching plate's median tip speed from 0.311 to 0.295 c_R)
SPARE_AHEAD = 3.0
#: spacings the tip passes the failed particle by (`insert_between`, `tip_segment`)
TIP_PAST = 0.625


def _principal(sim, which):
    """Largest principal Cauchy stress (N,) and its spatial direction (N,3) of the particles
    ``which`` (bool (N,)); ``−inf`` and zeros elsewhere (`principal_pass`, no threshold)."""
    N = sim.n
    sig1 = np.full(N, -np.inf)
    nrm = np.zeros((N, 3))
    principal_pass(sim.material, sim.dim, sim.F, sim._views.get("H", sim._dummy3x3),
                   sim._views.get("J", sim._dummy1), sim.carry_H, sim.carry_J, which, 0.0, sig1,
                   nrm)
    return sig1, nrm


def face_mate(sim, a, N, side):
    """The particle across the crack plane of ``a`` (reference normal ``N``) on the side
    ``side · N``: of ``a``'s real neighbours still joined to it with ``s = side N·(X_b − X_a)
    > Δx/4`` the nearest, ties broken by the smaller offset along the plane, then the lower
    index; −1 if none. On a lattice with ``N`` along a lattice direction it is the next
    particle of the row across (the crack then lies midway between the two rows)."""
    ref = sim.ref
    cut = sim.cracks.cut
    X = ref.Xall
    best, key = -1, None
    for k in range(ref.indptr[a], ref.indptr[a + 1]):
        b = int(ref.nbr[k])
        if b >= sim.n or cut[k]:
            continue
        r = X[b] - X[a]
        s = side * float(r @ N)
        if s <= 0.25 * ref.dx:
            continue
        dist = float(r @ r)
        lat = float(np.linalg.norm(r - (r @ N) * N))
        kk = (round(dist / ref.dx**2, 9), round(lat / ref.dx, 9), b)
        if key is None or kk < key:
            best, key = b, kk
    return best


def insert_between(sim, idx, nrm, average, affected, track):
    """Stress-driven cracks with both faces alike (issue 13 item 3): at each failed
    particle ``a`` (``idx``, reference normals ``nrm`` (n,3)) the crack runs midway between
    ``a`` and its mate ``b`` across it (`face_mate`), and only pairs are cut: ``F``, ``p``
    (and ``H``, ``J``) are not touched, so the faces are released by the scheme's own waves,
    like any free surface and like the prescribed crack (`open_path`), with no jump state
    on one face. Returns the number of pairs cut.

    * Side: with an active crack tip near ``a`` (`tip_segment`'s rule), the mate lies across
      the tip's line through ``a``'s plane; otherwise on the side whose candidate mate has the
      larger principal stress (the mirror image of ``a`` in a symmetric problem).
    * Normal: with ``average`` (a normal from the stress, not forced) ``N ∝ σ1_a N_a + σ1_b
      N_b`` (each ``N ∝ Fᵀ n`` of its own principal direction, ``σ1_b > 0`` only), the same
      whichever of the two failed: mirror images give the mirror line's normal.
    * Cut: 2-D with a tip, the segment from the tip along the plane to ``TIP_PAST`` spacings
      past ``X_a`` (`tip_segment`; in a mode I problem ``X_a`` and ``X_b`` project to the same
      point; measured from the pair's midpoint ``M = (X_a + X_b)/2`` instead, the
      Kalthoff–Winkler angle fell to 61.7° at Δx = 1 mm and the Δx = 0.5 mm run failed);
      otherwise the plane through ``M`` within the square (cube) of half-size
      ``face_extent Δx`` round it (`cut_by_plane_at`), and in 2-D with tracking two tips at
      its ends.
    * Flags: ``a`` is cracked (``crack``, ``crack_normal``, the crack length counts it once
      per insertion, as ``G_f`` is charged); ``b`` becomes ``a``'s face mate
      (``face_mate[b] = a``, ``crack_normal[b]`` set), and neither is eligible again.
    * Energy: nothing is released or dissipated here (the state is untouched, so the
      ballistic energy is unchanged: the cut removes the pairs' fluxes, which is what a
      free surface has; `fracture_step` then resets the incompatible normal column of ``F``
      of the rebuilt particles, `make_compatible`, which only lowers it); with the
      cohesive rule each of ``a`` and ``b`` owes half of ``G_f Δx^(d−1)``, paid from the
      faces' opening (`pay_cohesive_debts`).
    """
    fr = sim.fracture
    cs = sim.cracks
    ref = sim.ref
    n = sim.n
    dx = ref.dx
    X = ref.Xall
    g = pair_graph(sim)
    half = fr.face_extent * dx
    share = fr.fracture_energy * dx ** (sim.dim - 1) if fr.cohesive else 0.0
    which = np.zeros(n, bool)
    which[idx] = True
    for a in idx:
        nb = ref.nbr[ref.indptr[a]:ref.indptr[a + 1]]
        which[nb[nb < n]] = True
    sig1, spatial = _principal(sim, which)
    before = int(cs.cut.sum())
    held = cs.cut.copy() if cs.release > 0 else None
    # the tips as they were before this step's insertions: a tip two particles extend in one
    # step (mirror images beside it, say) branches, each arm from where the tip was, so the
    # result does not depend on which of them comes first
    snap = [(t, t["pos"].copy(), t["dir"].copy()) for t in cs.tips if t["active"]] if track else []
    extended = set()
    for q, a in enumerate(idx):
        a = int(a)
        if cs.face_mate[a] >= 0:  # a tie's mirror image, faced by this step's insertion
            continue
        Na = nrm[q]
        tip = _nearest_tip(sim, X[a], snap) if track else None
        if tip is not None:
            pos, direction = next((p_, d_) for t_, p_, d_ in snap if t_ is tip)
            if id(tip) in extended:  # a second arm from the tip's old place
                tip = {"pos": pos.copy(), "dir": direction.copy(), "active": True}
                cs.tips.append(tip)
            extended.add(id(tip))
        side = 0.0
        if tip is not None:
            sg = float(Na @ (X[a] - pos))
            if abs(sg) > 1e-9 * dx:
                side = -math.copysign(1.0, sg)
        if side == 0.0:
            up, dn = face_mate(sim, a, Na, 1.0), face_mate(sim, a, Na, -1.0)
            su = sig1[up] if up >= 0 else -np.inf
            sd = sig1[dn] if dn >= 0 else -np.inf
            side = 1.0 if su >= sd else -1.0
        b = face_mate(sim, a, Na, side)
        Nc = Na.copy()
        if average and b >= 0 and sig1[b] > 0 and np.isfinite(sig1[a]):
            Nb = sim.F[b].T @ spatial[b]
            if sim.dim == 2:
                Nb[2] = 0.0
            Nb /= np.linalg.norm(Nb)
            if Nb @ Na < 0:
                Nb = -Nb
            Nc = max(sig1[a], 0.0) * Na + sig1[b] * Nb
            if np.linalg.norm(Nc) > 0:
                Nc /= np.linalg.norm(Nc)
            else:
                Nc = Na.copy()
        M = 0.5 * (X[a] + X[b]) if b >= 0 else X[a] + side * 0.5 * dx * Nc
        # the tip passes X_a by 5/8 Δx: on a lattice line between two rows every pair crosses
        # at a multiple of Δx/4 from a particle's column, so the tip never ends on a pair's
        # crossing point, where round-off would decide the cut (and break a mirror symmetry)
        seg = tip_segment(sim, a, Nc, past=TIP_PAST, tip=tip) if track else None
        if seg is not None:
            cut_by_segment_local(seg[0], seg[1], a, g, n, cs.cut, affected, cs.visited)
        else:
            cut_by_plane_at(a, M, Nc, -side, g, n, cs.cut, half, sim.dim, affected)
        cs.crack[a] = 1
        cs.crack_normal[a] = Nc
        if b >= 0:
            if cs.crack[b] == 0:
                cs.face_mate[b] = a
                cs.crack_normal[b] = Nc
            if share > 0:
                cs.debt[a] += 0.5 * share
                cs.debt[b] += 0.5 * share
        elif share > 0:
            cs.debt[a] += share
    ncut = int(cs.cut.sum()) - before
    if held is not None:
        _hold(sim, np.nonzero(cs.cut != held)[0])
    return ncut


def _hold(sim, slots):
    """The just-cut ``slots`` are kept joined, at full weight, and released from the next
    step on (`release_step`); a slot already being released keeps its start."""
    cs = sim.cracks
    cs.cut[slots] = 0
    fresh = slots[np.isnan(cs.release_t0[slots])]
    cs.release_t0[fresh] = sim.t


def release_step(sim, affected):
    """Advance the gradual release of stress-driven cuts (``CrackState.release > 0``).

    A pair slot cut at ``t0`` keeps a weight ``w(s)`` in the corrections (its moments in
    ``L`` and its pair vectors, `solver.fracture.cutting.rebuild_local`), ``s = (t − t0)/τ``,
    ``τ = release Δx / c_p``: ``w = 1 − s`` (linear) or ``(1 + cos π s)/2`` (cosine), cut
    (``w`` back to 1, the cut mask governing) once ``s ≥ 1``. The pair's flux fades instead
    of vanishing in one step: a cohesive zone a few acoustic times of Δx long, in place of
    the instantaneous release whose ringing is the faces' odd–even (docs/benchmarks.md
    §6.3). Energy: the scheme's pair vectors at each step still pair momentum and
    deformation alike (both read the same weighted ``X_ab``), so no energy is created or
    released by the fade; the ledger's insertion terms stay 0. Marks the particles whose
    corrections must be rebuilt in ``affected``; returns the number of slots in release.
    """
    cs = sim.cracks
    k = np.nonzero(np.isfinite(cs.release_t0))[0]
    if k.size == 0:
        return 0
    tau = cs.release * sim.ref.dx / sim.cp
    s_ = (sim.t - cs.release_t0[k]) / tau
    done = s_ >= 1.0 - 1e-12
    w = 1.0 - s_ if cs.release_shape == "linear" else 0.5 * (1.0 + np.cos(np.pi * s_))
    cs.keep[k] = np.where(done, 1.0, np.clip(w, 0.0, 1.0))
    cs.cut[k[done]] = 1
    cs.release_t0[k[done]] = np.nan
    owners = cs.owner[k]
    nb = sim.ref.nbr[k]
    affected[owners[owners < sim.n]] = True
    affected[nb[nb < sim.n]] = True
    return int(k.size)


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
    for a, seg in zip(due, segs[now], strict=True):
        cut_by_segment_local(seg[0], seg[1], int(a), g, sim.n, cs.cut, affected, cs.visited)
    cs.crack[due] = 1
    cs.crack_normal[due] = nX
    cs.crack_time[due] = sim.t
    if len(cs.path) > 4:
        cs.debt[due] += cs.path[4][now]
    return int(cs.cut.sum()) - before


def _nearest_tip(sim, point, tips=None):
    """The nearest active 2-D crack tip within ``1.5 Δx`` of ``point`` and not behind it
    (``(point − T)·d ≥ −Δx/2``), or None. ``tips``: ``(tip, pos, dir)`` to search (default
    the crack state's tips where they are now)."""
    dx = sim.ref.dx
    if tips is None:
        tips = [(t, t["pos"], t["dir"]) for t in sim.cracks.tips if t["active"]]
    best, bd = None, 1.5 * dx + 1e-12
    for t, pos, direction in tips:
        r = point - pos
        dist = float(np.linalg.norm(r[:2]))
        if dist <= bd and float(r @ direction) >= -0.5 * dx:
            best, bd = t, dist
    return best


def tip_segment(sim, a, N, at=None, past=0.5, tip=False):
    """The crack of particle ``a`` (reference normal ``N``) as a tip extension, or None.

    The nearest active tip within ``1.5 Δx`` of ``X_a`` and not behind it (``(X_a − T)·d ≥
    −Δx/2``) grows along ``a``'s crack plane, forwards: from ``T`` by ``ℓ`` so that it passes
    the point ``P`` by ``past`` spacings (``Δx/2 ≤ ℓ ≤ 1.5 Δx``); the tip moves to the
    segment's end. ``P`` is ``at`` (the midpoint of ``a`` and its face mate,
    `insert_between`) or ``X_a``. Without such a tip the crack starts at ``P`` (the plane through it) and gets two
    tips at the ends of its face. Tips that leave the body stop. ``tip``: the tip to extend
    (None: none, start a crack), found by the caller; False (default): search for it.
    """
    dx = sim.ref.dx
    Xa = sim.X[a]
    P = Xa if at is None else np.asarray(at, float)
    d = np.array([-N[1], N[0], 0.0])
    best = _nearest_tip(sim, Xa) if tip is False else tip
    if best is None:
        e = sim.fracture.face_extent * dx / max(abs(d[0]), abs(d[1]))
        for sgn in (1.0, -1.0):
            _add_tip(sim, P + sgn * e * d, sgn * d)
        return None
    if d @ best["dir"] < 0:
        d = -d
    ell = float(np.clip((P - best["pos"]) @ d + past * dx, 0.5 * dx, 1.5 * dx))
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
    # the particles rebuilt by this step's stress-driven insertions (the prescribed path
    # keeps F: its faces are free to 1.6 % already, docs/benchmarks.md §6.1)
    stress_driven = np.zeros(N, bool)
    inserted = 0
    ncut = 0
    releasing = release_step(sim, affected) if cs.release > 0 else 0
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
        # a face mate (`insert_between`) lies on a face already: not eligible
        eligible = (cs.crack == 0) & (cs.face_mate < 0) & cs.allowed & sim.free
        sig1 = np.empty(N)
        nrm = np.zeros((N, 3))
        principal_pass(sim.material, sim.dim, sim.F, H, J, sim.carry_H, sim.carry_J, eligible,
                       thr, sig1, nrm)
        cand = np.nonzero(sig1 >= thr)[0]
        if cand.size:
            order = cand[np.argsort(-sig1[cand], kind="stable")].astype(np.int64)
            acc = select_local_maxima(order, ref.indptr, ref.nbr, N, np.full(N, -np.inf), sig1,
                                      TIE_RTOL)
            ncut += insert_at(sim, acc, nrm, False, stress_driven)
            inserted += acc.size
    affected |= stress_driven
    if inserted or releasing:
        n_slots = rebuild(sim, affected)
        if cs.compatible and stress_driven.any():
            make_compatible(sim, stress_driven, cs.compatible_part)
        if inserted:
            cs.log.append((sim.step_count, sim.t, inserted, ncut, n_slots))
        sim._scan_cache = None


def make_compatible(sim, affected, part="normal"):
    """Reset the incompatible part of ``F`` of the ``affected`` particles: towards the
    discrete gradient of the current positions on their rebuilt stencils, ``F̂_a = I + Ω_a⁻¹
    Σ_b (u_b − u_a) ⊗ X_ab`` (the initial state's `_discrete_gradient`; ``u = x − X``), where
    every neighbour is a real particle (``H``, ``J`` from the new ``F`` where carried).

    ``part`` "normal" (default): only the column along the crack's reference normal,
    ``F ← F + (F̂_a − F_a) P_a``, ``P_a = N Nᵀ`` of the nearest cracked particle or face
    mate (the mean of ``N Nᵀ`` over ties, so mirror images get mirror projectors), and not
    at the particles within `SPARE_AHEAD` spacings ahead of an active 2-D crack tip
    (`_spared_ahead`). The cut removes the pairs across the crack, so what the new stencil
    can no longer see is the gradient along ``N`` (the opening): the tangential columns,
    still spanned by the pairs along the face, stay. "full": ``F ← F̂_a`` everywhere (docs/
    benchmarks.md §6.3; it moved Kalthoff–Winkler's angle at Δx = 1 mm to 64.0° and the
    branching plate's median tip speed to 0.295 c_R).

    Why: ``F`` advanced by ``G_a = Ω_a⁻¹ Σ_b (v_b − v_a) ⊗ X_ab`` stays the gradient of the
    positions only while the pair vectors are fixed (method.md §4); a cut changes the
    stencil of its particles, and the part of ``F`` the new one-sided stencil does not see
    is an incompatible strain no wave relaxes (the candidate for the faces' odd–even).
    Energy: a particle is reset only where ``W(F̂_a) ≤ W(F_a)`` (and ``det F̂_a > 0``), so an
    insertion never adds energy; the drop ``Σ Ω_a (W(F_a) − W(F̂_a)) ≥ 0`` is booked as
    released at insertion (``energies[0]``) and settles, up to what they owe, the cohesive
    debts of the rebuilt particles; the part that settles debts is ``G_f`` paid and booked
    as dissipated (``energies[1]``, in the ledger ``B + D_frac ≤ W_ext``), the rest leaves
    the ballistic energy as the upwind dissipation does. Returns the change
    ``Σ Ω_a (W(F̂_a) − W(F_a))`` (J, J m⁻¹ in 2-D; ≤ 0).
    """
    ref = sim.ref
    n = sim.n
    if part not in ("normal", "full"):
        _bad("compatible_part", part, '"normal" or "full"')
    idx = np.nonzero(affected)[0]
    if idx.size == 0:
        return 0.0
    # every rebuilt particle takes part in the ledger (and its cohesive debt in the
    # settlement below); the spared ones keep their F
    use = ~_spared_ahead(sim, idx) if part == "normal" else np.ones(idx.size, bool)
    proj = _normal_projectors(sim, idx) if part == "normal" else None
    W0 = sim.strain_energy_density()[idx]
    saved = (sim.F[idx].copy(), sim.H[idx].copy() if sim.carry_H else None,
            sim.J[idx].copy() if sim.carry_J else None)
    u = sim.x - ref.X
    for q, a in enumerate(idx):
        lo, hi = ref.indptr[a], ref.indptr[a + 1]
        nb = ref.nbr[lo:hi]
        if not use[q] or np.any(nb >= n):
            continue
        Fh = np.eye(3) + np.einsum("ki,kj->ij", u[nb] - u[a], ref.Xab[lo:hi]) / ref.volume[a]
        if sim.dim == 2:
            Fh[2, :2] = Fh[:2, 2] = 0.0
            Fh[2, 2] = sim.F[a, 2, 2]
        if proj is not None:
            Fh = sim.F[a] + (Fh - sim.F[a]) @ proj[q]
        if not np.linalg.det(Fh) > 0:  # an inverted stencil gradient: keep F
            continue
        sim.F[a] = Fh
        if sim.carry_H:
            sim.H[a] = np.linalg.det(Fh) * np.linalg.inv(Fh).T
        if sim.carry_J:
            sim.J[a] = np.linalg.det(Fh)
    W1 = sim.strain_energy_density()[idx]
    # only where the reset lowers the strain energy: the insertion then never adds energy
    # (the ballistic energy's certificate); measured without this guard, a step on the
    # Kalthoff-Winkler plate gained 15 J/m, the cohesive branching plate 0.013 J/m
    up = W1 > W0
    if up.any():
        r = idx[up]
        sim.F[r] = saved[0][up]
        if sim.carry_H:
            sim.H[r] = saved[1][up]
        if sim.carry_J:
            sim.J[r] = saved[2][up]
        W1[up] = W0[up]
    dW = float(np.dot(ref.volume[idx], W1 - W0))
    cs = sim.cracks
    cs.energies[0] -= dW
    if cs.debt.shape[0] == n and dW < 0.0:
        # the drop is released fracture energy: it settles the cohesive debts of the rebuilt
        # particles (in proportion, at most what they owe), so G_f is not charged twice
        own = idx[cs.debt[idx] > 0.0]
        total = float(cs.debt[own].sum())
        if total > 0.0:
            settled = min(-dW, total)
            cs.debt[own] -= settled * cs.debt[own] / total
            # G_f paid: dissipated, as the openings' payments (`pay_cohesive_debts`) book it
            cs.energies[1] += settled
    sim.cracks.compat_gain = max(getattr(sim.cracks, "compat_gain", -np.inf), dW)
    return dW


def _spared_ahead(sim, idx):
    """(n,) bool: which of the particles ``idx`` lie ahead of an active 2-D crack tip
    (``(X − T)·d > 0``) within `SPARE_AHEAD` spacings of it (reference positions)."""
    X = sim.ref.X[idx, :2]
    out = np.zeros(idx.size, bool)
    for t in sim.cracks.tips:
        if t["active"]:
            r = X - t["pos"][None, :2]
            out |= (r @ t["dir"][:2] > 0.0) & (np.linalg.norm(r, axis=1) < SPARE_AHEAD * sim.ref.dx)
    return out


def _normal_projectors(sim, idx):
    """(n,3,3): ``N Nᵀ`` of the crack normal nearest each particle of ``idx`` (cracked
    particles and face mates, reference positions), averaged over ties (within 1e-6 Δx²),
    so that mirror images get mirror-image projectors."""
    cs = sim.cracks
    X = sim.ref.X
    src = np.nonzero(((cs.crack == 1) | (cs.face_mate >= 0))
                     & np.any(cs.crack_normal != 0.0, axis=1))[0]
    out = np.empty((idx.size, 3, 3))
    if src.size == 0:  # no crack normal known: the whole F (cannot happen after an insertion)
        out[:] = np.eye(3)
        return out
    Nn = cs.crack_normal[src]
    for lo in range(0, idx.size, 256):  # blocks: the distance table stays small
        blk = idx[lo:lo + 256]
        d2 = ((X[blk, None, :] - X[None, src, :]) ** 2).sum(-1) / sim.ref.dx**2
        tie = (d2 <= d2.min(axis=1)[:, None] + 1e-6).astype(float)
        out[lo:lo + 256] = np.einsum("ab,bi,bj->aij", tie, Nn, Nn) / tie.sum(axis=1)[:, None, None]
    return out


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
