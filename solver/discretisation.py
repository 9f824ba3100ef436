"""The corrected-SPH discretisation of the p–F conservation laws: the right-hand side.

``dp/dt = Σ_b (P_a X_ab − P_b X_ba) + upwind dissipation + loads`` (momentum, per unit
reference volume), ``dF/dt = Ω_a⁻¹ Σ_b (v_b − v_a) ⊗ X_ab`` (and ``H``, ``J`` when carried),
``dx/dt = v`` (method.md §3–5). A `Discretisation` holds the compile-time feature records
(upwind or none, reconstruction with or without the limiter, spatial or reference upwind
normal, 2-D or 3-D; `solver.rhs`) and the work arrays over real particles and ghosts, and
evaluates the stages' right-hand side for its simulation.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from solver import materials as M
from solver.rhs import (
    NO_HALVES,
    NO_OWNED,
    NO_REVERSE,
    NO_SUMS,
    NO_TERMS,
    Constant,
    NoRates,
    NoUpwind,
    Pairs,
    Plane2,
    Rates,
    Reconstruct,
    ReconstructLimited,
    ReferenceNormal,
    Space3,
    SpatialNormal,
    StageFields,
    Upwind,
    angular_projection,
    cofactor_rates,
    ghost_scalars,
    ghost_tensors,
    ghost_vectors,
    gradient_pass,
    half_offsets,
    j_dissipation_pass,
    limiter_pass,
    momentum_pass,
    owned_slots,
    owned_suffixes,
    pair_sums,
    particle_pass,
    reverse_slots,
    upwind_pass,
    volumetric_stress_pass,
)


@njit(nogil=True, cache=True)
def assemble_rates(force, vol, v, dp, dx, ridx, rcomp):
    """``dp = force / Ω`` and ``dx = v`` (the momentum and position rates), after the
    constraint of the entries ``(ridx, rcomp)`` (E,) took their internal force ``R``
    (N): its power ``−Σ v_c R_c`` (W) is returned and ``R`` zeroed (what
    `solver.boundary.velocity.velocity_reaction` does, in the same order: one compiled call
    instead of two). ``force`` (N,3) N, ``vol`` (N,) m³, ``v`` (N+G,3) m/s; ``dp`` (N,3),
    ``dx`` (N,3) the rates' views."""
    power = 0.0
    for e in range(ridx.shape[0]):
        power -= v[ridx[e], rcomp[e]] * force[ridx[e], rcomp[e]]
    for e in range(ridx.shape[0]):
        force[ridx[e], rcomp[e]] = 0.0
    for a in range(dp.shape[0]):
        # one division per particle, not three: x/Ω and x·(1/Ω) differ at round-off only
        # (the plate: 3.6 -> 1.4 µs per call)
        w = 1.0 / vol[a]
        for c in range(3):
            dp[a, c] = force[a, c] * w
            dx[a, c] = v[a, c]
    return power


@njit(nogil=True, cache=True)
def velocities_into(p, rho, v_ext):
    """``v_a = p_a / ρ0`` into ``v_ext[:N]`` (m s-1), as `solver.rhs.particle_pass` forms
    them (the same product by ``1/ρ0``, bit for bit) without the stresses; ``p`` (N,3)."""
    rinv = 1.0 / rho
    for a in range(p.shape[0]):
        for i in range(3):
            v_ext[a, i] = p[a, i] * rinv


def signed_permutation(M):
    """``(perm, ok)`` for matrices ``M`` (G,3,3): ``perm[g, i]`` the column of row ``i``'s one
    nonzero entry, and whether every row of every matrix has exactly one nonzero entry and it
    is ±1 (the reflections of mirror planes normal to an axis, and their products)."""
    M = np.asarray(M)
    nz = M != 0.0
    ok = bool(np.all(nz.sum(axis=2) == 1) and np.all(np.abs(M[nz]) == 1.0))
    return np.ascontiguousarray(np.argmax(nz, axis=2).astype(np.int64)), ok


def ghost_tensor_map(src, S, T, pS, pT):
    """``(idx, sgn)`` (G*9,) for `ghost_tensors_permuted`: entry ``e = 9 g + 3 i + j`` of the
    ghost rows is ``sgn[e] A.flat[idx[e]]`` with ``idx = 9 src_g + 3 k + m``, ``k = pS_g,i``,
    ``m = pT_g,j`` and ``sgn = S_g,ik T_g,jm`` (±1), for signed permutations ``S``, ``T``
    (G,3,3) with the columns ``pS``, ``pT`` (G,3) of their nonzero entries (`signed_permutation`)."""
    g = np.arange(src.shape[0])[:, None, None]
    i = np.arange(3)[None, :, None]
    j = np.arange(3)[None, None, :]
    k = pS[:, :, None]
    m = pT[:, None, :]
    idx = 9 * src[:, None, None] + 3 * k + m
    sgn = S[g, i, k] * T[g, j, m]
    return (np.ascontiguousarray(idx.reshape(-1).astype(np.int64)),
            np.ascontiguousarray(sgn.reshape(-1).astype(np.float64)))


@njit(nogil=True, cache=True)
def ghost_tensors_permuted(n_real, idx, sgn, A):
    """Ghost rows of a tensor array, ``A_g = S_g A_src T_gᵀ``, where ``S``, ``T`` are signed
    permutations: ``A_g,ij = 0 + sgn A_src,km``, the one nonzero term of
    `solver.rhs.ghost_tensors`'s 81-term sum, through the flat map ``(idx, sgn)`` (G*9,) of
    `ghost_tensor_map`; ``A`` (N+G,3,3), C-contiguous.

    Bit for bit that sum for finite ``A``: ``(S_ik A_km) T_jm = sgn A_km`` exactly (``±1``
    factors), the other 80 terms are ±0, which leave a nonzero term unchanged and make a zero
    one +0 (the sum starts at +0), and so does ``0 +`` here. One gather and product per entry
    instead of 81 products: on the swinging cube (2232 ghosts) the three tensor copies of a
    stage took 15 % of its step. Serial, as the ghost copies in `solver.rhs`; in ghost order,
    as there (a ghost's source is read after the ghosts before it are written).
    """
    Af = A.reshape(-1)
    base = 9 * n_real
    for e in range(idx.shape[0]):
        Af[base + e] = 0.0 + sgn[e] * Af[idx[e]]


class Discretisation:
    """The right-hand side of a simulation ``sim`` (its reference, material, boundaries and
    stabilisation options are read at construction; the boundaries must be set up).

    Attributes: ``cp``, ``cs`` (m s-1) the material's wave speeds at ``F = I``; ``angular``
    and ``angular_mode`` the angular-momentum projection in use (``"internal"``,
    ``"dissipation"`` or None); the work arrays ``v_ext``, ``P_ext``, ``G_ext`` (real
    particles then ghosts), ``force``, ``fext`` (N, 3).
    """

    def __init__(self, sim):
        mat, ref, N = sim.material, sim.ref, sim.n
        st = sim.scene.stabilisation
        cp, cs = M.wave_speeds(mat)
        self.cp, self.cs = cp, cs
        self.stab = Upwind(mat.rho, cp, cs, float(st.scale)) if st.kind == "upwind" else NoUpwind(0.0, 0.0, 0.0, 0.0)
        if not st.reconstruction:
            self.recon = Constant(0.0)
        else:
            self.recon = ReconstructLimited(0.0) if st.limiter else Reconstruct(0.0)
        spatial = st.spatial_normal
        if spatial is None:
            spatial = not M.is_small_strain(mat)
        self.normal = SpatialNormal(0.0) if (spatial and st.kind == "upwind") else ReferenceNormal(0.0)
        self.space = Space3(0.0) if sim.dim == 3 else Plane2(0.0)
        NG = ref.Xall.shape[0]
        self.v_ext = np.zeros((NG, 3))
        self.P_ext = np.zeros((NG, 3, 3))
        self.G_ext = np.zeros((NG, 3, 3))
        self.Hn_ext = np.zeros((NG, 3, 3)) if isinstance(self.normal, SpatialNormal) else sim._dummy3x3
        self.phi = np.ones(NG) if (st.limiter and st.reconstruction) else sim._dummy1
        self.sJ = np.zeros(NG) if (st.j_dissipation and sim.carry_J) else None
        self.force = np.zeros((N, 3))
        self.fext = np.zeros((N, 3))
        self.fzero = np.zeros((N, 3))
        # bundles of the arrays above and of the reference's (updated in place, never replaced)
        self.pairs = Pairs(ref.indptr, ref.nbr, ref.Xab, ref.Xba, ref.Cn, ref.Xall, ref.volume)
        self.fields = StageFields(self.v_ext, self.P_ext, self.G_ext, self.Hn_ext, self.phi)
        # 2-D: each real pair's upwind term formed once (`upwind_pass`), read by both ends
        # in `momentum_pass` (bit for bit: the term is exactly antisymmetric; plate step 0.85-0.92,
        # docs/benchmarks.md 7.9). Not in 3-D (its (M,3) term array costs more than it saves:
        # block 1.25-1.33x) nor with fracture (cuts change the pairs and Cn mid-run).
        self.set_paired(sim.dim == 2 and sim.scene.fracture is None and st.kind == "upwind")
        # A_a = Σ_b X_ab formed once: the stress term as P_a A_a − Σ_b P_b X_ba (round-off
        # moves, the sum is reordered). Not with fracture: cuts change the pairs and Xab mid-run
        self.set_pair_sums(sim.scene.fracture is None)
        self.angular = bool(sim.scene.angular_projection) and st.kind == "upwind"
        # without reconstruction the momentum pass reads no G: the gradient's sums are done
        # in its pair loop (one sweep over the pairs instead of two; bit for bit the same)
        self.fused = isinstance(self.recon, Constant)
        self._no_rates = NoRates(sim._dummy3x3)
        self.fdiss = np.zeros((1, 3))
        self._no_reaction = np.zeros(0)
        self._scratch = None  # `verlet_shadow_terms`' force arrays, made on use
        # mirror ghosts of planes normal to an axis: the tensor copies need one product per
        # entry (`ghost_tensors_permuted`), else the general `ghost_tensors`
        pS, okS = signed_permutation(ref.ghost_S)
        pT, okT = signed_permutation(ref.ghost_T)
        self._perm = None
        if okS and okT and ref.ghost_src.shape[0] > 0:
            src, Sg, Tg = ref.ghost_src, ref.ghost_S, ref.ghost_T
            self._perm = (ghost_tensor_map(src, Sg, Tg, pS, pT), ghost_tensor_map(src, Tg, Tg, pT, pT))
        # Angular-momentum projection (method.md §4). A free body: the whole internal force
        # is made torque-free about x̂ (its rate is then the exact external torque). With
        # prescribed velocities the supports exert an unknown torque through the internal
        # forces, so only the upwind forces are made torque-free over the free particles.
        # Mirror planes and walls exert torques of their own: the projection is switched off
        # there (forcing torque-freedom pumps energy in, tests/test_physics.py).
        self.angular_mode = None
        if self.angular:
            if any(b.exerts_torque for b in sim.boundaries):
                self.angular = False
            elif sim.prescribed.any():
                self.angular_mode = "dissipation"
                self.fdiss = np.zeros((N, 3))
            else:
                self.angular_mode = "internal"

    def rhs(self, sim, U, t, dU, x_hat=None):
        """Evaluate ``dU/dt`` at state ``U`` and time ``t`` into ``dU`` (both flat buffers laid
        out like ``sim.U``); ``x_hat`` the positions the angular projection acts about.

        Returns the external power (W) of tractions and body forces at this stage, plus the
        constraints' reaction power.
        """
        ref = sim.ref
        N = sim.n
        S = sim._views_of(U)
        R = sim._views_of(dU)
        mat = sim.material
        H = S.get("H", sim._dummy3x3)
        dH = R.get("H", sim._dummy3x3)
        dJ = R.get("J", sim._dummy1)
        src = ref.ghost_src
        has_ghosts = src.shape[0] > 0
        self._stage_stresses(sim, S)
        if self.fused:
            geo = Rates(R["F"])
        else:
            geo = self._no_rates
            gradient_pass(self.space, self.pairs, self.v_ext, self.G_ext, R["F"])
            self._boundary_gradients(sim, S, t, R, dH, dJ)
            self._gradient_ghosts(sim)
        if sim._has_fext:
            fext = sim._external_forces(t)
        else:
            fext = self.fext
        if self.paired:
            upwind_pass(self.stab, self.recon, self.normal, self.space, self.pairs, self.fields)
        momentum_pass(self.stab, self.recon, self.normal, self.space, self.pairs, self.fields,
                      fext, self.force, self.fdiss, geo)
        if self.fused:  # G is formed inside momentum_pass here (no reconstruction reads it)
            self._boundary_gradients(sim, S, t, R, dH, dJ)
        if dH.shape[0] > 1 or dJ.shape[0] > 1:
            cofactor_rates(mat, S["F"], H, self.G_ext, dH, dJ)
        if self.sJ is not None:
            self.pressure_like(sim, S, self.sJ)
            if has_ghosts:
                ghost_scalars(N, src, self.sJ)
            j_dissipation_pass(ref.indptr, ref.nbr, ref.Xab, ref.Xba, ref.volume, self.sJ,
                               mat.rho, self.cp, sim.scene.stabilisation.scale, dJ)
        if self.angular:
            xh = S["x"] if x_hat is None else x_hat
            if self.angular_mode == "internal":
                angular_projection(xh, ref.volume, self.force, fext, sim.free, self.force)
            else:
                angular_projection(xh, ref.volume, self.fdiss, self.fzero, sim.free, self.force)
        power = 0.0
        if sim._has_fext:
            power = float(np.einsum("ij,ij->", self.v_ext[:N], fext))
        # constraints take their reactions from the internal force (velocity, walls); the
        # last one's strong entries inside assemble_rates (`Simulation._stage_hooks`)
        for b in sim._reactors_head:
            power += b.reactions(sim, S, t)
        last = sim._reaction_kind
        fp = last.face_reactions(sim, S, t) if last is not None else 0.0
        ridx, rcomp = sim._reaction_idx
        vr = assemble_rates(self.force, ref.volume, self.v_ext, R["p"], R["x"], ridx, rcomp)
        if last is not None:
            power += fp + vr  # as its `reactions` sums them
        return power

    def gradient_rates(self, sim, U, t, dU):
        """The geometric rates alone: ``G_a = Ω_a⁻¹ Σ_b (v_b − v_a) ⊗ X_ab`` (s-1) of the
        velocities ``v = p/ρ0`` of state ``U`` into ``G_ext`` (ghost rows and the limiter
        included, for a reconstructing momentum pass that reads them) and ``dF = G`` into
        ``dU``, with the Dirichlet faces' penalty at time ``t`` (`_boundary_gradients`).

        Half of `rhs` for a split integrator (`solver.integrator.verlet_step`): the same
        `gradient_pass` over the pairs, no stress. ``U``, ``dU`` flat buffers laid out like
        ``sim.U``; ``H``, ``J`` rates are not formed (the Verlet integrator refuses
        materials that carry them). Writes ``v_ext`` (real and ghost rows).
        """
        N = sim.n
        ref = sim.ref
        S = sim._views_of(U)
        R = sim._views_of(dU)
        velocities_into(S["p"], float(sim.material.rho), self.v_ext)
        if ref.ghost_src.shape[0] > 0:
            ghost_vectors(N, ref.ghost_src, ref.ghost_S, self.v_ext)
        gradient_pass(self.space, self.pairs, self.v_ext, self.G_ext, R["F"])
        self._boundary_gradients(sim, S, t, R, sim._dummy3x3, sim._dummy1)
        self._gradient_ghosts(sim)

    def _gradient_ghosts(self, sim):
        """The ghost rows of ``G`` and, with the limiter, ``φ`` of the real rows (after the
        gradient and its boundary terms; shared by `rhs` and `gradient_rates`)."""
        ref = sim.ref
        N = sim.n
        src = ref.ghost_src
        has_ghosts = src.shape[0] > 0
        if has_ghosts:
            self._ghost_tensors(N, src, ref.ghost_S, ref.ghost_T, self.G_ext, 0)
        if self.phi.shape[0] > 1:
            limiter_pass(ref.indptr, ref.nbr, ref.Xall, self.v_ext, self.G_ext, self.phi)
            if has_ghosts:
                ghost_scalars(N, src, self.phi)

    def momentum_rates(self, sim, U, t, dU):
        """The momentum and position rates alone: ``dp = Ω⁻¹ [Σ_b (P_a X_ab − P_b X_ba) +
        Σ_b D_ab + fext]`` and ``dx = v`` at state ``U`` into ``dU`` (the other half of `rhs`,
        for `solver.integrator.verlet_step`). The stress is that of ``U``'s ``F``; the upwind
        jump reads ``U``'s velocities and, with reconstruction, the ``G_ext`` that
        `gradient_rates` left (of the same velocities); loads and the faces' prescribed
        velocities at ``t``. No gradient is formed (`momentum_pass` with `NoRates`).

        Returns ``(power_v, power_t, fext, R)``: the power (W) of the loads and of the
        strong entries' reactions at ``U``'s velocities (linear in the velocities at fixed
        forces: the integrator averages it with the end-of-step velocities), the power of
        the rest (the Dirichlet faces' traction ``t*·v̄(t)``, other reactors) taken at
        ``t``, the loads (N,3) N and the strong entries' internal forces ``R`` (E,) N that
        the constraint took (`assemble_rates`), for that average.
        """
        ref = sim.ref
        N = sim.n
        S = sim._views_of(U)
        Rv = sim._views_of(dU)
        self._stage_stresses(sim, S)
        fext = sim._external_forces(t) if sim._has_fext else self.fext
        power_v = 0.0
        if sim._has_fext:
            power_v = float(np.einsum("ij,ij->", self.v_ext[:N], fext))
        if self.paired:
            upwind_pass(self.stab, self.recon, self.normal, self.space, self.pairs, self.fields)
        momentum_pass(self.stab, self.recon, self.normal, self.space, self.pairs, self.fields,
                      fext, self.force, self.fdiss, self._no_rates)
        power_t = 0.0
        for b in sim._reactors_head:
            power_t += b.reactions(sim, S, t)
        last = sim._reaction_kind
        if last is not None:
            power_t += last.face_reactions(sim, S, t)
        ridx, rcomp = sim._reaction_idx
        R = self.force[ridx, rcomp] if ridx.shape[0] else self._no_reaction
        power_v += assemble_rates(self.force, ref.volume, self.v_ext, Rv["p"], Rv["x"], ridx, rcomp)
        return power_v, power_t, fext, R

    def _stage_stresses(self, sim, S):
        """``v``, ``P`` (and the spatial normal's factor) of the state views ``S`` (with its
        carried ``H``, ``J`` where the material has them) into the stage fields, ghost rows
        included (shared by `rhs`, `momentum_rates` and `verlet_shadow_terms`)."""
        N = sim.n
        ref = sim.ref
        particle_pass(sim.material, self.normal, self.space, S["p"], S["F"],
                      S.get("H", sim._dummy3x3), S.get("J", sim._dummy1), sim.Cp_inv, sim.eps_p,
                      self.v_ext, self.P_ext, self.Hn_ext)
        src, Sg, Tg = ref.ghost_src, ref.ghost_S, ref.ghost_T
        if src.shape[0] > 0:
            ghost_vectors(N, src, Sg, self.v_ext)
            self._ghost_tensors(N, src, Sg, Tg, self.P_ext, 0)
            if self.Hn_ext.shape[0] > 1:
                self._ghost_tensors(N, src, Tg, Tg, self.Hn_ext, 1)

    def verlet_shadow_terms(self, sim, dt):
        """``(k, d)`` (J; J m-1 in 2-D): ``k = (Δt²/8) Σ_a Ω_a G_a : 𝒞₀ : G_a`` and
        ``d = (Δt/4) vᵀ C v``, the two terms by which the Störmer–Verlet step's shadow energy
        ``Ê = K + W − k − d`` differs from the ballistic energy (docs/method-decisions.md,
        "Störmer–Verlet"; ``Ê`` decays exactly for the linear scheme at a constant step).

        ``G`` the velocity gradient the step left (`gradient_rates` of the present
        velocities, the Dirichlet faces' penalty included), ``𝒞₀`` the material's isotropic
        tangent at ``F = I`` (``G:𝒞₀:G = λ (tr G)² + μ (G:G + G:Gᵀ)``, ``λ = ρ0 (c_p² − 2 c_s²)``,
        ``μ = ρ0 c_s²``), ``vᵀCv = −Σ_a v_a · D_a(v) >= 0`` the upwind dissipation rate (W)
        of the present velocities (one momentum pass into scratch arrays; the step's own
        arrays are left as they are). ``dt`` the step (s).
        """
        N = sim.n
        rho = float(sim.material.rho)
        mu = rho * self.cs ** 2
        lam = rho * self.cp ** 2 - 2.0 * mu
        G = self.G_ext[:N]
        tr = np.trace(G, axis1=1, axis2=2)
        gg = np.einsum("aij,aij->a", G, G) + np.einsum("aij,aji->a", G, G)
        k = 0.125 * dt * dt * float(np.sum(sim.ref.volume * (lam * tr * tr + mu * gg)))
        if self._scratch is None:
            self._scratch = (np.zeros((N, 3)), np.zeros((N, 3)))
        force, fd = self._scratch
        self._stage_stresses(sim, sim._views)
        if self.paired:
            upwind_pass(self.stab, self.recon, self.normal, self.space, self.pairs, self.fields)
        momentum_pass(self.stab, self.recon, self.normal, self.space, self.pairs, self.fields,
                      self.fzero, force, fd, self._no_rates)
        d = -0.25 * dt * float(np.einsum("ij,ij->", self.v_ext[:N], fd))
        return k, d

    def set_paired(self, on):
        """Form each real pair's upwind term once (`upwind_pass` before `momentum_pass`,
        with the reverse slots of `reverse_slots` and an (M,3) term array) when ``on`` and
        some pair has an exact reverse, else every slot its own; returns whether it is on.
        Bit for bit the same either way (tests/test_upwind_pairs.py)."""
        self.paired = False
        self.pairs = self.pairs._replace(rev=NO_REVERSE, own=NO_OWNED, Xh=NO_HALVES)
        self.fields = self.fields._replace(D=NO_TERMS)
        p = self.pairs
        if on and p.nbr.shape[0] > 0:
            rev = np.empty(p.nbr.shape[0], np.int64)
            if reverse_slots(p.indptr, p.nbr, p.Cn, rev) > 0:
                Xh = np.empty((rev.shape[0], 3))
                half_offsets(p.indptr, p.nbr, p.Xall, Xh)
                # each row's owned slots its last ones (sorted rows): a plain slot loop;
                # else upwind_pass tests each slot
                own = owned_suffixes(p.indptr, owned_slots(p.indptr, p.nbr, rev))
                if own.shape[0] == 0:
                    own = NO_OWNED
                self.pairs = p._replace(rev=rev, own=own, Xh=Xh)
                self.fields = self.fields._replace(D=np.zeros((rev.shape[0], 3)))
                self.paired = True
        return self.paired

    def set_pair_sums(self, on):
        """Give `momentum_pass` the sums ``A_a = Σ_b X_ab`` (`pair_sums`, (N,3)) when ``on``, so
        that it forms the stress term as ``P_a A_a − Σ_b P_b X_ba``; else ``P_a X_ab`` per slot
        (the same sum in another order: results differ at round-off). Only for pair graphs and
        ``Xab`` that do not change during the run (no fracture). Returns whether it is on."""
        p = self.pairs
        n = p.indptr.shape[0] - 1
        Xs = NO_SUMS
        if on and n > 0:
            Xs = np.empty((n, 3))
            pair_sums(p.indptr, p.Xab, Xs)
        self.pairs = p._replace(Xsum=Xs)
        return Xs.shape[0] == n and n > 0

    def _ghost_tensors(self, N, src, S, T, A, which):
        """``A_g = S_g A_src T_gᵀ`` for the ghost rows (``which``: 0 for ``(S, T)`` = the
        ghosts' ``(S, T)``, 1 for ``(T, T)``), by `ghost_tensors_permuted` where it may."""
        if self._perm is None:
            ghost_tensors(N, src, S, T, A)
        else:
            ghost_tensors_permuted(N, *self._perm[which], A)

    def _boundary_gradients(self, sim, S, t, R, dH, dJ):
        """Boundary terms of the velocity gradient (Dirichlet faces' penalty) added to ``G``
        and ``dF``. They also write ``dH``/``dJ``, but `cofactor_rates` forms those afterwards
        from the penalised ``G`` (the same linear rate ``F⨯G``, ``H:G``), so the rates of
        ``H`` and ``J`` see the face velocity either way."""
        for b in sim._graders:
            b.gradient(sim, S, t, self.G_ext, R["F"], dH, dJ)

    def pressure_like(self, sim, S, out):
        """``Σ_J = ∂W/∂J`` per particle for the J dissipation (materials that carry ``J``)."""
        volumetric_stress_pass(sim.material, S["F"], S.get("H", sim._dummy3x3), S["J"], out)

    def first_piola(self, sim):
        """``P_a`` per particle (N,3,3) (Pa)."""
        P = np.empty((sim.n, 3, 3))
        v = np.empty((sim.n, 3))
        particle_pass(sim.material, ReferenceNormal(0.0), self.space, sim.p, sim.F,
                      sim._views.get("H", sim._dummy3x3), sim._views.get("J", sim._dummy1),
                      sim.Cp_inv, sim.eps_p, v, P, sim._dummy3x3)
        return P
