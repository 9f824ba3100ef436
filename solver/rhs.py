"""Semi-discrete right-hand side: gather-only pair kernels (method.md §4).

For real particle ``a`` with neighbours ``b`` (real or mirror ghost), per stage:

    G_a = (1/Ω_a) Σ_b (v_b − v_a) ⊗ X_ab                            (velocity gradient)
    dF_a/dt = G_a,  dH_a/dt = F_a ⨯ G_a,  dJ_a/dt = H_a : G_a,  dx_a/dt = v_a
    Ω_a dp_a/dt = Σ_b (P_a X_ab − P_b X_ba) + Σ_b D_ab + B_a + Ω_a f0
    D_ab = ½ ρ0 |C_ab| [c_p n⊗n + c_s (I − n⊗n)] ⟦v⟧_ab
    ⟦v⟧_ab = [v_b − φ_b G_b d/2] − [v_a + φ_a G_a d/2],   d = X_b − X_a

``n`` is ``N_ab`` (reference normal; small-strain models) or the spatial normal
``∝ H̄_ab N_ab``; ``φ`` is 1 or the Barth–Jespersen limiter. Decision (method.md **[check]**):
``F``, ``H``, ``J`` are *not* upwinded (only momentum is); the optional ``J`` dissipation of
Lee et al. (2019) is a separate kernel run only when enabled.

Features are compile-time: records such as `Upwind`/`NoUpwind`, `Reconstruct`/`ReconstructLimited`/`Constant`,
`SpatialNormal`/`ReferenceNormal` select code through constant-returning ``@overload`` flags,
so an absent feature costs nothing in the pair loop (no run-time flags are tested there).
All kernels are ``prange`` gathers: each particle writes only its own row (`upwind_pass`
writes the pair slots of its own rows of the CSR lists).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange, types
from numba.extending import overload

from solver.materials import carries_H, first_piola, stress_with_state, volumetric_stress
from solver.materials.pointwise import PLANE_MODELS, plane_piola
from solver.materials.registry import model_of_type
from solver.tensor import cofactor3

# ----------------------------------------------------------------------------- records


#: defaults of `Pairs.rev` and `StageFields.D`: one-row dummies that leave `momentum_pass`
#: forming every upwind term itself (never written); ``NO_REVERSE`` is int32, a type of its
#: own (the reverse slots are int64), so that `momentum_pass` compiles only the path it takes
#: (`has_reverse`)
NO_REVERSE = np.full(1, -1, np.int32)
#: default of `Pairs.own`: `upwind_pass` tests each slot's ownership itself
NO_OWNED = np.zeros(1, np.int64)
#: default of `Pairs.Xh`: the upwind term forms the half offsets from ``Xall`` itself
NO_HALVES = np.zeros((1, 3))
NO_TERMS = np.zeros((1, 3))
#: default of `Pairs.Xsum`: an empty 1-D array, a type of its own (the sums are (N,3)), so
#: that `momentum_pass` compiles only the per-slot ``P_a X_ab`` form for it (`has_sums`)
NO_SUMS = np.zeros(0)


class Pairs(NamedTuple):
    """The pair graph the momentum pass gathers over (`solver.reference.Reference`'s arrays,
    updated in place when fracture rebuilds them): CSR ``indptr`` (N+1,) and ``nbr`` (M,),
    pair vectors ``Xab``, ``Xba`` (M,3) (m²), ``Cn`` (M,4) the upwind normal and ``|C_ab|``,
    ``Xall`` (N+G,3) reference positions of particles and ghosts, ``vol`` (N,) volumes;
    ``rev`` (M,) the reverse slots (`reverse_slots`) to form each real pair's upwind term once
    (`upwind_pass`), or the one-entry default: every slot forms its own; ``own`` the slots
    each particle owns in `upwind_pass` as the (N+1,) row suffixes of `owned_suffixes`
    (where they are each row's last slots), or the one-entry default (or any other array,
    `owned_slots`' list included): `upwind_pass` tests every slot; ``Xh`` (M,3) the half offsets
    ``(X_b − X_a)/2`` the reconstruction reads (`half_offsets`, constant in time), or the
    one-row default: formed per pair and stage from ``Xall``; ``Xsum`` (N,3) ``A_a = Σ_b X_ab``
    (`pair_sums`, constant in time) for `momentum_pass` to form ``P_a A_a`` once per particle,
    or the empty 1-D default `NO_SUMS`: ``P_a X_ab`` formed per slot (the choice is by type,
    `has_sums`: a 2-D ``Xsum`` must have N rows)."""

    indptr: np.ndarray
    nbr: np.ndarray
    Xab: np.ndarray
    Xba: np.ndarray
    Cn: np.ndarray
    Xall: np.ndarray
    vol: np.ndarray
    rev: np.ndarray = NO_REVERSE
    own: np.ndarray = NO_OWNED
    Xh: np.ndarray = NO_HALVES
    Xsum: np.ndarray = NO_SUMS


class StageFields(NamedTuple):
    """The per-stage fields over particles and ghosts the momentum pass reads: velocities
    ``v`` (N+G,3), first Piola stress ``P`` (N+G,3,3), velocity gradient ``G`` (N+G,3,3),
    the spatial-normal factor ``Hn`` (N+G,3,3 or a one-row dummy) and the limiter ``phi``
    (N+G, or a one-entry dummy); ``D`` (M,3) the upwind terms `upwind_pass` writes when the
    pairs carry their reverse slots (a one-row dummy otherwise)."""

    v: np.ndarray
    P: np.ndarray
    G: np.ndarray
    Hn: np.ndarray
    phi: np.ndarray
    D: np.ndarray = NO_TERMS


class Upwind(NamedTuple):
    """Acoustic-Riemann upwind dissipation with wave speeds ``cp``, ``cs`` (m/s) and ``rho``."""

    rho: float
    cp: float
    cs: float
    scale: float


class NoUpwind(NamedTuple):
    """No dissipation (central scheme, for comparison only: it is not stable long-term).

    Same fields as `Upwind` so the pruned branch still types; they are never read.
    """

    rho: float
    cp: float
    cs: float
    scale: float


class Reconstruct(NamedTuple):
    """Linear reconstruction of velocities at pair midpoints."""

    unused: float


class ReconstructLimited(NamedTuple):
    """Linear reconstruction with the Barth–Jespersen limiter ``φ`` (shocks, impact)."""

    unused: float


class Constant(NamedTuple):
    """Piecewise-constant velocities (first order, over-dissipative)."""

    unused: float


class Space3(NamedTuple):
    """Three dimensions."""

    unused: float


class Plane2(NamedTuple):
    """Plane strain: out-of-plane velocity components and gradients are zero."""

    unused: float


class SpatialNormal(NamedTuple):
    """Upwind normal ``n ∝ H̄_ab N_ab`` (large strain)."""

    unused: float


class ReferenceNormal(NamedTuple):
    """Upwind normal ``n = N_ab`` (small strain)."""

    unused: float


class Rates(NamedTuple):
    """`momentum_pass` fused with the gradient (scenes without reconstruction, whose
    momentum pass reads no ``G``): ``G`` into the stage fields and ``dF = G`` into ``dF``
    (N,3,3), as `gradient_pass` writes them."""

    dF: np.ndarray


class NoRates(NamedTuple):
    """`momentum_pass` alone (``G`` comes from `gradient_pass`); ``dF`` a one-row dummy, never
    read (same fields as `Rates` so the pruned branch still types)."""

    dF: np.ndarray


def _flag(*classes):
    """Make a compile-time predicate: True for records of the types ``classes``."""

    def pred(rec):
        return isinstance(rec, classes)

    @overload(pred, inline="always")
    def _ov(rec):
        val = getattr(rec, "instance_class", None) in classes
        if val:
            return lambda rec: True
        return lambda rec: False

    return pred


is_upwind = _flag(Upwind)
is_reconstructed = _flag(Reconstruct, ReconstructLimited)
is_limited = _flag(ReconstructLimited)
is_spatial = _flag(SpatialNormal)
is_3d = _flag(Space3)
is_fused = _flag(Rates)


def has_sums(Xsum):
    """Compile-time: whether ``Xsum`` (`Pairs.Xsum`) holds the sums ``A_a`` ((N,3), 2-D) rather
    than the 1-D `NO_SUMS`."""
    return np.ndim(Xsum) == 2


@overload(has_sums, inline="always")
def _ov_has_sums(Xsum):
    if getattr(Xsum, "ndim", None) == 2:
        return lambda Xsum: True
    return lambda Xsum: False


def has_reverse(rev):
    """Compile-time: whether ``rev`` (`Pairs.rev`) holds the reverse slots (int64, (M,),
    `reverse_slots`) rather than the int32 `NO_REVERSE`."""
    return rev.dtype == np.int64


@overload(has_reverse, inline="always")
def _ov_has_reverse(rev):
    if getattr(rev, "dtype", None) == types.int64:
        return lambda rev: True
    return lambda rev: False


# ----------------------------------------------------------------------------- kernels


@njit(parallel=True, nogil=True, cache=True)
def particle_pass(mat, normal, space, p, F, H, J, Cp_inv, eps_p, v_ext, P_ext, Hn_ext):
    """Per particle ``a < N``: ``v_a = p_a/ρ0``, ``P_a = P(F_a, H_a, J_a[, C_p^-1, ε̄_p])`` and,
    with the spatial normal, its factor ``cof F_a`` (or the carried ``H_a``).

    ``p`` (N,3) momenta (kg m-2 s-1 per unit volume), ``F``, ``H`` (N,3,3), ``J`` (N,); ``H``,
    ``J`` and the internal variables ``Cp_inv``, ``eps_p`` may be one-row dummies when the
    material does not read them; ``Hn_ext`` is a one-row dummy unless ``normal`` is
    `SpatialNormal`. Writes ``v_ext[:N]`` (m/s), ``P_ext[:N]`` (Pa), ``Hn_ext[:N]``.

    ``space`` selects the stress at compile time (`particle_stress`): in `Plane2` every ``F``
    is a plane-strain gradient (``F_i3 = F_3i = 0``, ``F_33 = 1``: the 2-D rates have no
    out-of-plane part, tests/test_compile_dispatch.py), so a model of
    `solver.materials.pointwise.PLANE_MODELS` takes its 2x2 `plane_piola` (the same numbers
    as the 3x3 `first_piola`, a third of the arithmetic) and the cofactor its plane form;
    `Space3` and the other models compile only the 3x3 `stress_with_state` and `cofactor3`.
    """
    n = p.shape[0]
    rinv = 1.0 / mat.rho
    hs = 1 if H.shape[0] == n else 0
    js = 1 if J.shape[0] == n else 0
    ps = 1 if eps_p.shape[0] == n else 0
    for a in prange(n):
        for i in range(3):
            v_ext[a, i] = p[a, i] * rinv
        Fa = F[a]
        particle_stress(mat, space, Fa, H[a * hs], J[a * js], Cp_inv[a * ps], eps_p[a * ps],
                        P_ext[a])
        if is_spatial(normal):
            if carries_H(mat):
                for i in range(3):
                    for j in range(3):
                        Hn_ext[a, i, j] = H[a, i, j]
            else:
                particle_cofactor(mat, space, Fa, Hn_ext[a])


def _plane_stress(mat, space):
    """Typing-time (numba types): whether `particle_pass` takes the plane-strain forms for the
    record types ``mat`` and ``space`` (a `Plane2` scene of a model with `plane_piola`)."""
    return (getattr(space, "instance_class", None) is Plane2
            and getattr(mat, "instance_class", None) in PLANE_MODELS)


def particle_stress(mat, space, F, H, J, Cp_inv, eps_p, out):
    """``P(F, H, J[, C_p^-1, ε̄_p])`` (Pa) into ``out`` (3x3): `plane_piola` for a `Plane2`
    scene of a model of `PLANE_MODELS` (``F`` plane strain), else `stress_with_state`.

    Chosen at the type level (the ``@overload`` returns only one implementation): a constant
    ``if`` would have numba type and lower both (``_flag``'s pruning happens in LLVM only
    afterwards), and the 3x3 stress was a third of `particle_pass`'s compile time in 2-D."""
    raise NotImplementedError


@overload(particle_stress, inline="always")
def _ov_particle_stress(mat, space, F, H, J, Cp_inv, eps_p, out):
    # numba compiles every ``@overload`` implementation on its own as well as inlining it, so
    # each layer costs a compile of what it inlines: an elastic model's stress goes to its
    # `first_piola` directly (what its `stress_with_state` does), not through that layer
    if _plane_stress(mat, space):
        return lambda mat, space, F, H, J, Cp_inv, eps_p, out: plane_piola(mat, F, H, J, out)
    m = model_of_type(mat)
    if m is not None and not m.plastic:
        return lambda mat, space, F, H, J, Cp_inv, eps_p, out: first_piola(mat, F, H, J, out)
    return lambda mat, space, F, H, J, Cp_inv, eps_p, out: stress_with_state(
        mat, F, H, J, Cp_inv, eps_p, out)


def particle_cofactor(mat, space, F, out):
    """``cof F`` into ``out`` (3x3): `_cofactor_plane` where `particle_stress` takes the plane
    form (the same numbers for a plane-strain ``F``), else `cofactor3`; type-level as there."""
    raise NotImplementedError


@overload(particle_cofactor, inline="always")
def _ov_particle_cofactor(mat, space, F, out):
    if _plane_stress(mat, space):
        return lambda mat, space, F, out: _cofactor_plane(F, out)
    return lambda mat, space, F, out: cofactor3(F, out)


@njit(inline="always")
def _cofactor_plane(F, out):
    """`cofactor3` of a plane-strain ``F`` (``F_i3 = F_3i = 0``, ``F_33 = 1``): its terms with
    those zeros and ones dropped, ``x·1 − 0·0 = x``, the same numbers (zeros' signs aside)."""
    out[0, 0] = F[1, 1]
    out[0, 1] = 0.0 - F[1, 0]
    out[0, 2] = 0.0
    out[1, 0] = 0.0 - F[0, 1]
    out[1, 1] = F[0, 0]
    out[1, 2] = 0.0
    out[2, 0] = 0.0
    out[2, 1] = 0.0
    out[2, 2] = F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]


@njit(nogil=True, cache=True)
def ghost_vectors(n_real, src, S, u):
    """Ghost rows of a vector array: ``u_g = S_g u_src``.

    Serial on purpose: ghost copies are a few memory-bound flops each, and a parallel
    region's start-up costs more than the loop (measured 3 ms vs 0.05 ms on 2 cores).
    """
    for g in range(src.shape[0]):
        s = src[g]
        for i in range(3):
            u[n_real + g, i] = S[g, i, 0] * u[s, 0] + S[g, i, 1] * u[s, 1] + S[g, i, 2] * u[s, 2]


@njit(nogil=True, cache=True)
def ghost_tensors(n_real, src, S, T, A):
    """Ghost rows of a tensor array: ``A_g = S_g A_src T_gᵀ`` (serial, see `ghost_vectors`)."""
    for g in range(src.shape[0]):
        s = src[g]
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    for m in range(3):
                        acc += S[g, i, k] * A[s, k, m] * T[g, j, m]
                A[n_real + g, i, j] = acc


@njit(nogil=True, cache=True)
def ghost_scalars(n_real, src, u):
    """Ghost rows of a scalar array: ``u_g = u_src`` (serial, see `ghost_vectors`)."""
    for g in range(src.shape[0]):
        u[n_real + g] = u[src[g]]


@njit(inline="always")
def _store_gradient(a, g00, g01, g02, g10, g11, g12, g20, g21, g22, w, G_ext, dF):
    """``G_a = w Σ_b (v_b − v_a) ⊗ X_ab`` (the sums ``g``, ``w = 1/Ω_a``) into ``G_ext[a]``
    and ``dF_a = G_a`` (shared by `gradient_pass` and the fused `momentum_pass`)."""
    # the nine products written to both arrays from registers: copying G into dF read each
    # entry back from memory (the two may alias as far as LLVM knows)
    r = (g00 * w, g01 * w, g02 * w, g10 * w, g11 * w, g12 * w, g20 * w, g21 * w, g22 * w)
    G = G_ext[a]
    F = dF[a]
    for i in range(3):
        for j in range(3):
            G[i, j] = r[3 * i + j]
            F[i, j] = r[3 * i + j]


@njit(parallel=True, nogil=True, cache=True)
def cofactor_rates(mat, F, H, G_ext, dH, dJ):
    """``dH = F⨯G`` and ``dJ = H:G`` per particle from the velocity gradient ``G_ext`` (or
    ``dJ = cof(F):G`` when ``H`` is not carried); run after `gradient_pass` or the fused
    `momentum_pass` when the material carries ``H`` or ``J`` (``dH``/``dJ`` one-row dummies
    otherwise)."""
    n = F.shape[0]
    carry_J = dJ.shape[0] == n
    for a in prange(n):
        G = G_ext[a]
        if carries_H(mat):
            Fa = F[a]
            for i in range(3):
                j = (i + 1) % 3
                k = (i + 2) % 3
                for I in range(3):
                    Jc = (I + 1) % 3
                    K = (I + 2) % 3
                    dH[a, i, I] = (
                        Fa[j, Jc] * G[k, K]
                        - Fa[j, K] * G[k, Jc]
                        - Fa[k, Jc] * G[j, K]
                        + Fa[k, K] * G[j, Jc]
                    )
            if carry_J:
                s = 0.0
                for i in range(3):
                    for j in range(3):
                        s += H[a, i, j] * G[i, j]
                dJ[a] = s
        elif carry_J:
            # dJ = cof(F) : G with the cofactor formed from F (H is not carried)
            Fa = F[a]
            s = 0.0
            s += (Fa[1, 1] * Fa[2, 2] - Fa[1, 2] * Fa[2, 1]) * G[0, 0]
            s += (Fa[1, 2] * Fa[2, 0] - Fa[1, 0] * Fa[2, 2]) * G[0, 1]
            s += (Fa[1, 0] * Fa[2, 1] - Fa[1, 1] * Fa[2, 0]) * G[0, 2]
            s += (Fa[0, 2] * Fa[2, 1] - Fa[0, 1] * Fa[2, 2]) * G[1, 0]
            s += (Fa[0, 0] * Fa[2, 2] - Fa[0, 2] * Fa[2, 0]) * G[1, 1]
            s += (Fa[0, 1] * Fa[2, 0] - Fa[0, 0] * Fa[2, 1]) * G[1, 2]
            s += (Fa[0, 1] * Fa[1, 2] - Fa[0, 2] * Fa[1, 1]) * G[2, 0]
            s += (Fa[0, 2] * Fa[1, 0] - Fa[0, 0] * Fa[1, 2]) * G[2, 1]
            s += (Fa[0, 0] * Fa[1, 1] - Fa[0, 1] * Fa[1, 0]) * G[2, 2]
            dJ[a] = s


# Unsigned indices into flattened rows. Numba wraps a signed index (``i < 0 -> i + n``: a
# shift, a mask and an add per access) and scales a row index by the array's run-time
# shape; an unsigned index into a 1-D view skips the first and a literal row length (3, 4,
# 9) turns the second into an address mode. Only the addresses change, not one float: on
# the plate (callgrind) the momentum pass went from 160 to 109 instructions per pair slot and
# the gradient pass from 38 to 25, for 0.90 and 0.81 of their CPU time (docs/benchmarks.md 7.8).
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U3 = np.uint64(3)
_U4 = np.uint64(4)
_U5 = np.uint64(5)
_U6 = np.uint64(6)
_U7 = np.uint64(7)
_U8 = np.uint64(8)
_U9 = np.uint64(9)


@njit(inline="always")
def _flat(A):
    """A 1-D view of the C-contiguous array ``A`` (rows then columns), for `_U*` indexing."""
    return A.reshape(A.size)


@njit(inline="always")
def _gradient_sums(D3, g, vf, b3, va0, va1, va2, x0, x1, x2):
    """One pair's terms of ``Σ_b (v_b − v_a) ⊗ X_ab`` added to the nine sums ``g`` (a tuple,
    row-major; the out-of-plane six stay 0 unless ``D3``): ``vf`` the flattened velocities,
    ``b3 = 3 b`` (unsigned) the neighbour's row, ``x`` the pair vector ``X_ab``. Shared by
    `gradient_pass` and the fused `momentum_pass`, so the two add the same terms in the same
    order (bit for bit)."""
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = g
    d0 = vf[b3] - va0
    d1 = vf[b3 + _U1] - va1
    g00 += d0 * x0
    g01 += d0 * x1
    g10 += d1 * x0
    g11 += d1 * x1
    if D3:
        d2 = vf[b3 + _U2] - va2
        g02 += d0 * x2
        g12 += d1 * x2
        g20 += d2 * x0
        g21 += d2 * x1
        g22 += d2 * x2
    return g00, g01, g02, g10, g11, g12, g20, g21, g22


@njit(parallel=True, nogil=True, cache=True)
def gradient_pass(space, pairs, v_ext, G_ext, dF):
    """Velocity gradient ``G_a = Ω_a⁻¹ Σ_b (v_b − v_a) ⊗ X_ab`` into ``G_ext[:N]`` and the rate
    ``dF = G`` (`cofactor_rates` adds ``dH``, ``dJ`` when carried).

    ``pairs``: `Pairs` (``indptr``, ``nbr``, ``Xab``, ``vol`` read).
    """
    indptr, nbr, vol = pairs.indptr, pairs.nbr, pairs.vol
    xab = _flat(pairs.Xab)
    vf = _flat(v_ext)
    n = indptr.shape[0] - 1
    D3 = is_3d(space)
    for a in prange(n):
        g = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        va0 = v_ext[a, 0]
        va1 = v_ext[a, 1]
        va2 = v_ext[a, 2]
        for k in range(indptr[a], indptr[a + 1]):
            ku = np.uint64(k)
            k3 = ku * _U3
            x2 = 0.0
            if D3:
                x2 = xab[k3 + _U2]
            g = _gradient_sums(D3, g, vf, np.uint64(nbr[ku]) * _U3, va0, va1, va2, xab[k3],
                               xab[k3 + _U1], x2)
        g00, g01, g02, g10, g11, g12, g20, g21, g22 = g
        _store_gradient(a, g00, g01, g02, g10, g11, g12, g20, g21, g22, 1.0 / vol[a], G_ext, dF)


#: reconstructed increments ``|G_a d/2|_i`` at or below this fraction of the body's velocity
#: scale ``max_a |v_a|`` set no bound in `limiter_pass` (round-off, see there)
LIMITER_TOL = 1e-10


@njit(inline="always")
def _bj_bound(f, dv, up, down, eps):
    """Barth–Jespersen: ``f`` lowered so that ``f dv`` stays within ``[down, up]`` (``down <= 0
    <= up``); increments ``|dv| <= eps`` set no bound."""
    if dv > eps:
        return min(f, up / dv)
    if dv < -eps:
        return min(f, down / dv)
    return f


@njit(parallel=True, nogil=True, cache=True)
def limiter_pass(indptr, nbr, Xall, v_ext, G_ext, phi, tol=LIMITER_TOL):
    """Barth–Jespersen limiter ``φ_a ∈ [0, 1]`` per particle.

    The reconstructed midpoint values ``v_a + φ_a G_a d/2`` are kept within the range of
    ``v`` over ``a`` and its neighbours, component by component.

    Increments ``|G_a d/2|_i <= tol · V`` with ``V = max_a |v_a|`` over the real
    particles (the velocity scale of this stage) set no bound: they are round-off, not
    data. The bound ``(v_max − v_a)/dv`` is scale-invariant, so without this floor it reads
    round-off as if it were data. It does so (i) at a particle with ``v_a = v_max`` (a
    driven face; a free face the velocity is extremal across and uniform along), where the
    bound from a transverse gradient that is zero in exact arithmetic (``G_xy`` of a 1-D
    wave) is ``0/round-off``: ``φ_a`` is 0 or not with the sign of the round-off; and (ii) in the precursor ahead of a front (``|v| ~ 1e-40 .. 1e-15`` m/s),
    where the values are round-off in relative terms. The scalar ``φ_a`` scales the whole
    gradient, so either breaks the mirror symmetry of a 1-D wave at O(1), and (ii) grows
    with the front as it arrives (uniaxial strip, tests/test_limiter.py: |v_y| 9.6e-3
    against 1 m/s with ``tol = 0``, 6e-15 with ``tol = 1e-10``). Bounds at or above
    ``1e-14 V`` are untouched (the strip's overshoot is the same, 12.53 %, for
    ``tol = 1e-14 .. 1e-4``).
    """
    n = indptr.shape[0] - 1
    vv = 0.0
    for a in range(n):
        vv = max(vv, v_ext[a, 0] * v_ext[a, 0] + v_ext[a, 1] * v_ext[a, 1] + v_ext[a, 2] * v_ext[a, 2])
    eps = tol * np.sqrt(vv)
    for a in prange(n):
        v0 = v_ext[a, 0]
        v1 = v_ext[a, 1]
        v2 = v_ext[a, 2]
        lo0 = hi0 = v0
        lo1 = hi1 = v1
        lo2 = hi2 = v2
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            lo0 = min(lo0, v_ext[b, 0])
            hi0 = max(hi0, v_ext[b, 0])
            lo1 = min(lo1, v_ext[b, 1])
            hi1 = max(hi1, v_ext[b, 1])
            lo2 = min(lo2, v_ext[b, 2])
            hi2 = max(hi2, v_ext[b, 2])
        f = 1.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            d0 = Xall[b, 0] - Xall[a, 0]
            d1 = Xall[b, 1] - Xall[a, 1]
            d2 = Xall[b, 2] - Xall[a, 2]
            f = _bj_bound(f, 0.5 * (G_ext[a, 0, 0] * d0 + G_ext[a, 0, 1] * d1 + G_ext[a, 0, 2] * d2),
                          hi0 - v0, lo0 - v0, eps)
            f = _bj_bound(f, 0.5 * (G_ext[a, 1, 0] * d0 + G_ext[a, 1, 1] * d1 + G_ext[a, 1, 2] * d2),
                          hi1 - v1, lo1 - v1, eps)
            f = _bj_bound(f, 0.5 * (G_ext[a, 2, 0] * d0 + G_ext[a, 2, 1] * d1 + G_ext[a, 2, 2] * d2),
                          hi2 - v2, lo2 - v2, eps)
        phi[a] = max(0.0, min(1.0, f))


@njit(inline="always")
def _upwind_term(stab, recon, normal, D3, k4, bu, b3, b9, cnf, xf, vf, Gf, Hf, phi, va, Xa, pa, ga, ha,
                 hf, halves, k3):
    """The upwind term ``D_ab = ½ ρ0 |C_ab| [c_p n⊗n + c_s (I − n⊗n)] ⟦v⟧_ab`` of one pair slot
    (N, three components; the third 0 in plane strain) with ``|C_ab| > 0``: ``k4 = 4 k``,
    ``b3 = 3 b``, ``b9 = 9 b`` (unsigned) its rows in the flat views (`_flat`) of ``Cn``,
    ``Xall``, ``v``, ``G``, ``Hn``; ``va``, ``Xa`` (3-tuples), ``pa`` (``φ_a``), ``ga``, ``ha``
    (row-major 9-tuples of ``G_a`` and ``Hn_a``) the owner's values, hoisted; ``hf`` the flat
    half offsets ``(X_b − X_a)/2`` (`half_offsets`) read at ``k3 = 3 k`` when ``halves``, else
    formed from ``Xall`` (the same numbers).

    Exactly antisymmetric: with the reverse slot's data (``N_ba = −N_ab``, ``|C_ba| = |C_ab|``)
    every operation below negates exactly under ``a ↔ b`` in round-to-nearest (differences,
    the sums ``G_b + G_a`` and ``H_a + H_b``, products with one negated factor; ``m·m`` and
    ``j·m`` are unchanged, being products of two negated factors), so ``D_ba = −D_ab`` bit for
    bit (`upwind_pass`).

    With the spatial normal the projection ``(j·n) n``, ``n = m/|m|``, is formed as
    ``(j·m) m / (m·m)`` (the same number in exact arithmetic; no square root, one division).
    """
    ga00, ga01, ga02, ga10, ga11, ga12, ga20, ga21, ga22 = ga
    ha00, ha01, ha02, ha10, ha11, ha12, ha20, ha21, ha22 = ha
    va0, va1, va2 = va
    Xa0, Xa1, Xa2 = Xa
    # ½ s ρ0 c_s and ½ s ρ0 (c_p − c_s): constant per call, hoisted out of the pair loop by
    # LLVM; each pair then needs |C_ab| times each (two products) instead of ½ s ρ0 |C_ab|
    # and the bracket's product by it per component (one flop fewer per pair)
    half_rs = 0.5 * stab.scale * stab.rho
    rcs = half_rs * stab.cs
    rdc = half_rs * (stab.cp - stab.cs)
    cn = cnf[k4 + _U3]
    n0 = cnf[k4]
    n1 = cnf[k4 + _U1]
    n2 = 0.0
    if D3:
        n2 = cnf[k4 + _U2]
    mm = 1.0
    if is_spatial(normal):
        # n ∝ H̄_ab N_ab, formed as (H_a + H_b) N_ab = 2 H̄_ab N_ab: a factor
        # of 2 is exact in binary and cancels in (j·m) m/(m·m) bit for bit
        m0 = (ha00 + Hf[b9]) * n0 + (ha01 + Hf[b9 + _U1]) * n1
        m1 = (ha10 + Hf[b9 + _U3]) * n0 + (ha11 + Hf[b9 + _U4]) * n1
        m2 = 0.0
        if D3:
            m0 += (ha02 + Hf[b9 + _U2]) * n2
            m1 += (ha12 + Hf[b9 + _U5]) * n2
            m2 = ((ha20 + Hf[b9 + _U6]) * n0 + (ha21 + Hf[b9 + _U7]) * n1
                  + (ha22 + Hf[b9 + _U8]) * n2)
        # (j·n) n with n = m/|m| is (j·m) m / (m·m): one division for the square root and
        # the two (three) divisions of normalising m (plate: upwind_pass 55 -> 43 µs); m = 0
        # (a singular H_a + H_b) gives 0/0 = NaN as m/|m| did, caught by the step's check
        mm = m0 * m0 + m1 * m1
        if D3:
            mm += m2 * m2
        n0 = m0
        n1 = m1
        n2 = m2
    j0 = vf[b3] - va0
    j1 = vf[b3 + _U1] - va1
    j2 = 0.0
    if D3:
        j2 = vf[b3 + _U2] - va2
    if is_reconstructed(recon):
        if halves:
            # stored once (`half_offsets`: the same two operations, bit for bit)
            d0 = hf[k3]
            d1 = hf[k3 + _U1]
        else:
            d0 = 0.5 * (xf[b3] - Xa0)
            d1 = 0.5 * (xf[b3 + _U1] - Xa1)
        if is_limited(recon):
            pb = phi[bu]
            j0 -= pb * (Gf[b9] * d0 + Gf[b9 + _U1] * d1) + pa * (ga00 * d0 + ga01 * d1)
            j1 -= pb * (Gf[b9 + _U3] * d0 + Gf[b9 + _U4] * d1) + pa * (ga10 * d0 + ga11 * d1)
            if D3:
                d2 = hf[k3 + _U2] if halves else 0.5 * (xf[b3 + _U2] - Xa2)
                j0 -= pb * Gf[b9 + _U2] * d2 + pa * ga02 * d2
                j1 -= pb * Gf[b9 + _U5] * d2 + pa * ga12 * d2
                j2 -= pb * (Gf[b9 + _U6] * d0 + Gf[b9 + _U7] * d1 + Gf[b9 + _U8] * d2)
                j2 -= pa * (ga20 * d0 + ga21 * d1 + ga22 * d2)
        else:
            # (∇v_b + ∇v_a)(X_b − X_a)/2: the jump of the two reconstructions
            j0 -= (Gf[b9] + ga00) * d0 + (Gf[b9 + _U1] + ga01) * d1
            j1 -= (Gf[b9 + _U3] + ga10) * d0 + (Gf[b9 + _U4] + ga11) * d1
            if D3:
                d2 = hf[k3 + _U2] if halves else 0.5 * (xf[b3 + _U2] - Xa2)
                j0 -= (Gf[b9 + _U2] + ga02) * d2
                j1 -= (Gf[b9 + _U5] + ga12) * d2
                j2 -= ((Gf[b9 + _U6] + ga20) * d0 + (Gf[b9 + _U7] + ga21) * d1
                       + (Gf[b9 + _U8] + ga22) * d2)
    # in plane strain no 0·n2 term: IEEE rules keep it (measured: 8 % of the pass)
    jn = j0 * n0 + j1 * n1
    if D3:
        jn += j2 * n2
    # D_ab = (½ s ρ0 c_s |C|) j + (½ s ρ0 (c_p − c_s) |C| (j·n)) n: 2 + 3 per component flops
    # after j·n (was 2 + 4 per component: ½ s ρ0 |C| (c_s j + (c_p − c_s)(j·n) n)); exactly
    # antisymmetric as before (j, n negate; j·n, m·m and the coefficients do not)
    a_s = rcs * cn
    jn *= rdc * cn
    if is_spatial(normal):
        jn /= mm  # n = m unnormalised above: (j·m)(c_p − c_s)/(m·m)
    t2 = 0.0
    if D3:
        t2 = a_s * j2 + jn * n2
    return a_s * j0 + jn * n0, a_s * j1 + jn * n1, t2


@njit(inline="always")
def _row9(A, a, D3, keep):
    """``A[a]`` (3x3) as a row-major 9-tuple, hoisted for a pair loop: the out-of-plane
    entries 0 unless ``D3``, all 0 unless ``keep``."""
    a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
    if keep:
        a00 = A[a, 0, 0]
        a01 = A[a, 0, 1]
        a10 = A[a, 1, 0]
        a11 = A[a, 1, 1]
        if D3:
            a02 = A[a, 0, 2]
            a12 = A[a, 1, 2]
            a20 = A[a, 2, 0]
            a21 = A[a, 2, 1]
            a22 = A[a, 2, 2]
    return a00, a01, a02, a10, a11, a12, a20, a21, a22


@njit(parallel=True, nogil=True, cache=True)
def upwind_pass(stab, recon, normal, space, pairs, fields):
    """The upwind term of every pair slot a particle owns into ``fields.D`` (M, 3): slot
    ``k`` of ``a`` is owned unless its neighbour ``b < a`` is real and has the reverse slot
    ``pairs.rev[k] >= 0`` (`reverse_slots`), whose term is ``D_ab`` negated bit for bit
    (`_upwind_term`). `momentum_pass` then reads ``D`` instead of forming the term: each real
    pair's flux, its normal's square root and divisions included, is formed once, not twice.
    Entries of unowned slots are not written; those of cut pairs (``|C_ab| = 0``) are 0.
"""
    indptr, nbr, rev, own = pairs.indptr, pairs.nbr, pairs.rev, pairs.own
    v_ext, G_ext, Hn_ext, phi = fields.v, fields.G, fields.Hn, fields.phi
    Xall = pairs.Xall
    hf = _flat(pairs.Xh)
    halves = pairs.Xh.shape[0] == nbr.shape[0]
    cnf = _flat(pairs.Cn)
    xf = _flat(Xall)
    vf = _flat(v_ext)
    Gf = _flat(G_ext)
    Hf = _flat(Hn_ext)
    Df = _flat(fields.D)
    n = indptr.shape[0] - 1
    D3 = is_3d(space)
    if rev.shape[0] != nbr.shape[0] or (D3 and is_limited(recon)) or not is_upwind(stab):
        return  # momentum_pass forms the terms itself (see there)
    for a in prange(n):
        ga = _row9(G_ext, a, D3, True)
        ha = _row9(Hn_ext, a, D3, is_spatial(normal))
        va = (v_ext[a, 0], v_ext[a, 1], v_ext[a, 2])
        Xa = (Xall[a, 0], Xall[a, 1], Xall[a, 2])
        pa = 1.0
        if is_limited(recon):
            pa = phi[a]
        if own.shape[0] == n + 1 and own[n] < 0:
            # each row's owned slots are its slots from own[a] on (`owned_suffixes`): a
            # plain slot loop, no list entry loaded per slot, no index re-formed from it
            # (it replaced the loop over `owned_slots`' list: two loop bodies, not four, to
            # compile); ``halves`` as a literal in each loop (LLVM kept testing the run-time
            # flag per pair: 3 instructions)
            if halves:
                for k in range(own[a], indptr[a + 1]):
                    _upwind_store(stab, recon, normal, D3, np.uint64(k), nbr, cnf, xf, vf, Gf, Hf,
                                  Df, phi, va, Xa, pa, ga, ha, hf, True)
            else:
                for k in range(own[a], indptr[a + 1]):
                    _upwind_store(stab, recon, normal, D3, np.uint64(k), nbr, cnf, xf, vf, Gf, Hf,
                                  Df, phi, va, Xa, pa, ga, ha, hf, False)
        else:
            # the prange index is unsigned: ``b < a`` with int64 ``b`` would compare as
            # float64 (two conversions per slot); compare two int64s
            ai = np.int64(a)
            for k in range(indptr[a], indptr[a + 1]):
                ku = np.uint64(k)
                if nbr[ku] < ai and rev[ku] >= 0:
                    continue
                _upwind_store(stab, recon, normal, D3, ku, nbr, cnf, xf, vf, Gf, Hf, Df, phi, va,
                              Xa, pa, ga, ha, hf, halves)


@njit(inline="always")
def _upwind_store(stab, recon, normal, D3, ku, nbr, cnf, xf, vf, Gf, Hf, Df, phi, va, Xa, pa, ga, ha,
                  hf, halves):
    """`_upwind_term` of slot ``ku`` (unsigned) into ``Df`` (the flat ``D``), or 0 for a cut
    pair (``|C_ab| = 0``): the body of `upwind_pass`'s two loops."""
    k4 = ku * _U4
    k3 = ku * _U3
    t0 = t1 = t2 = 0.0
    if cnf[k4 + _U3] > 0.0:
        bu = np.uint64(nbr[ku])
        t0, t1, t2 = _upwind_term(stab, recon, normal, D3, k4, bu, bu * _U3, bu * _U9, cnf, xf, vf,
                                  Gf, Hf, phi, va, Xa, pa, ga, ha, hf, halves, k3)
    Df[k3] = t0
    Df[k3 + _U1] = t1
    Df[k3 + _U2] = t2


@njit(parallel=True, nogil=True, cache=True)
def half_offsets(indptr, nbr, Xall, Xh):
    """``Xh[k] = (X_b − X_a)/2`` (m) for slot ``k`` of ``a`` with neighbour ``b``: the offset from
    each particle to the pair's midpoint that the linear reconstruction of the upwind term reads
    (`_upwind_term`), constant in time, so stored once instead of gathered and formed per pair
    and stage; the same two operations as there, so bit for bit the same numbers. ``Xh``:
    (M, 3). Re-run it whenever the pair graph changes."""
    n = indptr.shape[0] - 1
    for a in prange(n):
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            for i in range(3):
                Xh[k, i] = 0.5 * (Xall[b, i] - Xall[a, i])


@njit(nogil=True, cache=True)
def owned_slots(indptr, nbr, rev):
    """The slots each particle owns in `upwind_pass` (``b >= a``, a ghost, or no exact reverse:
    ``rev[k] < 0``), as one int64 array: entries ``[0, N]`` the offsets of each particle's list
    into the array itself (``own[a] .. own[a+1]``), then the slot numbers, each row's in slot
    order ((N+1) + M_owned,). Re-run it with `reverse_slots` whenever ``rev`` changes."""
    n = indptr.shape[0] - 1
    m = 0
    for a in range(n):
        for k in range(indptr[a], indptr[a + 1]):
            if not (nbr[k] < a and rev[k] >= 0):
                m += 1
    own = np.empty(n + 1 + m, np.int64)
    j = n + 1
    for a in range(n):
        own[a] = j
        for k in range(indptr[a], indptr[a + 1]):
            if not (nbr[k] < a and rev[k] >= 0):
                own[j] = k
                j += 1
    own[n] = j
    return own


@njit(nogil=True, cache=True)
def owned_suffixes(indptr, own):
    """The owned-slot list ``own`` of `owned_slots` as row suffixes where it is one: ``(N+1,)``
    with ``s[a]`` the first slot ``a`` owns (its owned slots are then ``s[a] .. indptr[a+1]-1``;
    ``indptr[a+1]`` when it owns none) and ``s[N] = −1`` (what tells `upwind_pass` the two
    forms apart: a list's ``own[N]`` is its length); a zero-length array when some row's owned
    slots are not all its last ones (rows not sorted by neighbour, or a pair without an exact
    reverse among the lower neighbours). With rows sorted by neighbour, as
    `solver.reference.neighbour_search` makes them, and every real pair reversed, the owned
    slots (``b > a`` or a ghost) are each row's last ones."""
    n = indptr.shape[0] - 1
    s = np.empty(n + 1, np.int64)
    for a in range(n):
        m = own[a + 1] - own[a]
        start = indptr[a + 1] - m
        for j in range(m):
            if own[own[a] + j] != start + j:
                return np.empty(0, np.int64)
        s[a] = start
    s[n] = -1
    return s


@njit(nogil=True, cache=True)
def reverse_slots(indptr, nbr, Cn, rev):
    """``rev[k]``: the slot of pair ``(b, a)`` in ``b``'s list for slot ``k`` of pair ``(a, b)``
    with ``b`` real, when its stored normal is exactly the reverse (``Cn[k', :3] = −Cn[k, :3]``,
    ``Cn[k', 3] = Cn[k, 3]``, bit for bit); −1 otherwise (ghost neighbours, one-sided or
    differently cut pairs). Returns the number of slots with a reverse. Re-run it whenever the
    pair graph or ``Cn`` change (fracture)."""
    n = indptr.shape[0] - 1
    found = 0
    for a in range(n):
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            rev[k] = -1
            if b >= n:
                continue
            for kk in range(indptr[b], indptr[b + 1]):
                if nbr[kk] == a:
                    if (Cn[kk, 0] == -Cn[k, 0] and Cn[kk, 1] == -Cn[k, 1] and Cn[kk, 2] == -Cn[k, 2]
                            and Cn[kk, 3] == Cn[k, 3]):
                        rev[k] = kk
                        found += 1
                    break
    return found


@njit(parallel=True, nogil=True, cache=True)
def momentum_pass(stab, recon, normal, space, pairs, fields, fext, force, fdiss, geo):
    """Pair forces ``Σ_b (P_a X_ab − P_b X_ba) + Σ_b D_ab + fext_a`` into ``force`` (N).

    ``pairs``: `Pairs`; ``fields``: `StageFields`. ``geo``: `NoRates`, or `Rates` to do
    `gradient_pass`'s work in the same pair loop (``G_a`` into ``fields.G``, ``dF = G``),
    with the same sums in the same order (`_gradient_sums`), so bit for bit the same: allowed
    only when ``recon`` is `Constant` (the upwind jump then reads no ``G``). It saves a second
    sweep over the pairs (``nbr``, ``Xab``, the neighbours' ``v``).

    ``Cn`` (M, 4): ``(N_ab, |C_ab|)`` per slot, made with the pair vectors.
    ``space`` is `Space3` or `Plane2`: in plane strain every out-of-plane term is zero and
    is compiled out. ``fdiss`` receives the upwind part alone when it has N rows (for the
    angular-momentum projection); it is a one-row dummy otherwise. ``phi`` (the limiter) is
    read only when ``recon`` is `ReconstructLimited`. When ``pairs.rev`` holds the (M,) int64
    reverse slots (`reverse_slots`; not the int32 `NO_REVERSE`) the upwind terms are read from ``fields.D`` as
    `upwind_pass` left them (``D[k]``, or ``−D[k']`` for a pair its neighbour owns), the same
    numbers added in the same order; otherwise each slot forms its own (`_upwind_term`).

    When ``pairs.Xsum`` is 2-D, (N,3) (`pair_sums`: ``A_a = Σ_b X_ab`` m², constant while
    the pair graph is) the stress term is formed as ``P_a A_a − Σ_b P_b X_ba`` (the same sum
    in exact arithmetic, reordered): one matrix-vector product per particle instead of one per
    slot, and ``Xab`` is not streamed (unless the fused gradient reads it).
    """
    indptr, nbr = pairs.indptr, pairs.nbr
    v_ext, P_ext, G_ext, Hn_ext, phi = fields.v, fields.P, fields.G, fields.Hn, fields.phi
    Xall = pairs.Xall
    # neighbours' rows and per-pair rows through flat views and unsigned indices (`_U1`)
    xab = _flat(pairs.Xab)
    xba = _flat(pairs.Xba)
    cnf = _flat(pairs.Cn)
    xf = _flat(Xall)
    vf = _flat(v_ext)
    Pf = _flat(P_ext)
    Gf = _flat(G_ext)
    Hf = _flat(Hn_ext)
    Df = _flat(fields.D)
    hf = _flat(pairs.Xh)
    halves = pairs.Xh.shape[0] == nbr.shape[0]
    rev = pairs.rev
    n = indptr.shape[0] - 1
    keep_diss = fdiss.shape[0] == n
    D3 = is_3d(space)
    # the upwind terms from `upwind_pass` when the reverse slots are given (not with the
    # limiter in 3-D, whose jump is not exactly antisymmetric, see `upwind_pass`)
    # (by type, `has_reverse`: the path not taken, reading ``D`` or forming the term with
    # `_upwind_term`, is not compiled in)
    sym = has_reverse(rev) and not (D3 and is_limited(recon))
    fuse = is_fused(geo)
    dF = geo.dF
    vol = pairs.vol
    xs = _flat(pairs.Xsum)
    sums = has_sums(pairs.Xsum)
    # a's values are hoisted into scalars and b's read element-wise: taking array views
    # (P_ext[b], G_ext[a]) inside the pair loop cost a third of the pass (plate: 247 -> 160 µs)
    for a in prange(n):
        f0 = fext[a, 0]
        f1 = fext[a, 1]
        f2 = fext[a, 2]
        e0 = e1 = e2 = 0.0
        pa = _row9(P_ext, a, D3, True)
        # a's G and half of the pair-averaged cofactor H̄_ab, hoisted like P_a
        ga = _row9(G_ext, a, D3, True)
        ha = _row9(Hn_ext, a, D3, is_spatial(normal))
        va0 = v_ext[a, 0]
        va1 = v_ext[a, 1]
        va2 = v_ext[a, 2]
        va = (va0, va1, va2)
        Xa = (Xall[a, 0], Xall[a, 1], Xall[a, 2])
        fa = 1.0
        if is_limited(recon):
            fa = phi[a]
        ai = np.int64(a)  # int64 against int64 ``b`` (see `upwind_pass`)
        if sums:
            # P_a A_a first, then − P_b X_ba per slot (`_momentum_slot`); read through the flat
            # view so that the 1-D `NO_SUMS` types too (this branch is compiled out there)
            pa00, pa01, pa02, pa10, pa11, pa12, pa20, pa21, pa22 = pa
            a3 = np.uint64(a) * _U3
            A0 = xs[a3]
            A1 = xs[a3 + _U1]
            if D3:
                A2 = xs[a3 + _U2]
                f0 += pa00 * A0 + pa01 * A1 + pa02 * A2
                f1 += pa10 * A0 + pa11 * A1 + pa12 * A2
                f2 += pa20 * A0 + pa21 * A1 + pa22 * A2
            else:
                f0 += pa00 * A0 + pa01 * A1
                f1 += pa10 * A0 + pa11 * A1
        # the six sums (stress part f, upwind part e) and the fused gradient's nine
        acc = (f0, f1, f2, e0, e1, e2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        # one loop: ``sums`` is a compile-time constant (`has_sums` of the type of
        # ``pairs.Xsum``), so LLVM folds its branches in `_momentum_slot` before optimising
        # the loop; a run-time flag would be tested per pair (see `upwind_pass`), and the
        # two literal copies this replaces compiled the whole slot twice
        for k in range(indptr[a], indptr[a + 1]):
            acc = _momentum_slot(stab, recon, normal, D3, fuse, sym, sums, np.uint64(k), ai,
                                 nbr, rev, xab, xba, cnf, xf, vf, Pf, Gf, Hf, Df, hf,
                                 halves, phi, va, Xa, fa, pa, ga, ha, acc)
        f0, f1, f2, e0, e1, e2, g00, g01, g02, g10, g11, g12, g20, g21, g22 = acc
        force[a, 0] = f0 + e0
        force[a, 1] = f1 + e1
        force[a, 2] = f2 + e2
        if fuse:
            _store_gradient(a, g00, g01, g02, g10, g11, g12, g20, g21, g22, 1.0 / vol[a], G_ext, dF)
        if keep_diss:
            fdiss[a, 0] = e0
            fdiss[a, 1] = e1
            fdiss[a, 2] = e2


@njit(inline="always")
def _momentum_slot(stab, recon, normal, D3, fuse, sym, sums, ku, ai, nbr, rev, xab, xba, cnf, xf,
                   vf, Pf, Gf, Hf, Df, hf, halves, phi, va, Xa, fa, pa, ga, ha, acc):
    """One pair slot ``ku`` (unsigned) of particle ``ai``'s row in `momentum_pass`: its stress
    and upwind terms added to the sums ``acc = (f0, f1, f2, e0, e1, e2, g00, .., g22)`` (the
    stress part ``f``, the upwind part ``e``, and when ``fuse`` the gradient's nine ``g``);
    returns the new ``acc``. ``sums``: ``P_a X_ab`` is left out (`momentum_pass` added
    ``P_a A_a``). ``sym``: the upwind term read from ``D`` as `upwind_pass` left it (``D[k]``,
    or ``−D[k']`` for a pair ``b`` owns), else formed here (`_upwind_term`);
    ``va``, ``Xa``, ``fa`` (the limiter ``φ_a``), ``ga``, ``ha`` and the flat views as in
    `_upwind_term`. The sums and the gradient's nine in one 15-tuple ``acc``: CPython passes a
    call of more than 30 arguments as ``*args``, which numba cannot inline (a tuple of the
    arrays instead cost their reference counts per slot: 15x slower)."""
    f0, f1, f2, e0, e1, e2, g00, g01, g02, g10, g11, g12, g20, g21, g22 = acc
    g = (g00, g01, g02, g10, g11, g12, g20, g21, g22)
    pa00, pa01, pa02, pa10, pa11, pa12, pa20, pa21, pa22 = pa
    va0, va1, va2 = va
    b = nbr[ku]
    bu = np.uint64(b)
    k3 = ku * _U3
    k4 = ku * _U4
    b3 = bu * _U3
    b9 = bu * _U9
    xb0 = xba[k3]
    xb1 = xba[k3 + _U1]
    xb2 = 0.0
    if D3:
        xb2 = xba[k3 + _U2]
    if fuse or not sums:
        xa0 = xab[k3]
        xa1 = xab[k3 + _U1]
        xa2 = 0.0
        if D3:
            xa2 = xab[k3 + _U2]
        if fuse:
            g = _gradient_sums(D3, g, vf, b3, va0, va1, va2, xa0, xa1, xa2)
        if not sums:
            if D3:
                f0 += pa00 * xa0 + pa01 * xa1 + pa02 * xa2
                f1 += pa10 * xa0 + pa11 * xa1 + pa12 * xa2
                f2 += pa20 * xa0 + pa21 * xa1 + pa22 * xa2
            else:
                f0 += pa00 * xa0 + pa01 * xa1 - Pf[b9] * xb0 - Pf[b9 + _U1] * xb1
                f1 += pa10 * xa0 + pa11 * xa1 - Pf[b9 + _U3] * xb0 - Pf[b9 + _U4] * xb1
    if D3:
        f0 -= Pf[b9] * xb0 + Pf[b9 + _U1] * xb1 + Pf[b9 + _U2] * xb2
        f1 -= Pf[b9 + _U3] * xb0 + Pf[b9 + _U4] * xb1 + Pf[b9 + _U5] * xb2
        f2 -= Pf[b9 + _U6] * xb0 + Pf[b9 + _U7] * xb1 + Pf[b9 + _U8] * xb2
    elif sums:
        f0 -= Pf[b9] * xb0 + Pf[b9 + _U1] * xb1
        f1 -= Pf[b9 + _U3] * xb0 + Pf[b9 + _U4] * xb1
    if is_upwind(stab):
        # N_ab and |C_ab| made once (reference.pair_normals); 0 for a cut pair. With
        # the terms of `upwind_pass` (``sym``) a cut pair's term is stored as +0 and
        # added without this test (so ``Cn`` is not read): the sums start at +0 and
        # a round-to-nearest sum is -0 only if both terms are, so they never hold -0
        # and adding +0 (or subtracting it) leaves them bit for bit as they were
        if sym or cnf[k4 + _U3] > 0.0:
            if sym and b < ai and rev[ku] >= 0:
                # b owns the pair: its term, negated (exact, see `upwind_pass`);
                # IEEE 754 defines e - x as e + (-x), so subtracting is adding the
                # negated term bit for bit, without the sign flips
                r3 = np.uint64(rev[ku]) * _U3
                e0 -= Df[r3]
                e1 -= Df[r3 + _U1]
                if D3:
                    e2 -= Df[r3 + _U2]
            else:
                if sym:
                    t0 = Df[k3]
                    t1 = Df[k3 + _U1]
                    t2 = Df[k3 + _U2]
                else:
                    t0, t1, t2 = _upwind_term(stab, recon, normal, D3, k4, bu, b3, b9, cnf, xf,
                                              vf, Gf, Hf, phi, va, Xa, fa, ga, ha, hf, halves, k3)
                e0 += t0
                e1 += t1
                if D3:
                    e2 += t2
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = g
    return f0, f1, f2, e0, e1, e2, g00, g01, g02, g10, g11, g12, g20, g21, g22


@njit(parallel=True, nogil=True, cache=True)
def pair_sums(indptr, Xab, Xs):
    """``Xs[a] = A_a = Σ_b X_ab`` (m², (N,3)) over each particle's slots in slot order: the
    constant half of the stress term ``Σ_b (P_a X_ab − P_b X_ba) = P_a A_a − Σ_b P_b X_ba``
    (`momentum_pass`). Re-run it whenever the pair graph or ``Xab`` change (fracture cuts)."""
    n = indptr.shape[0] - 1
    for a in prange(n):
        s0 = s1 = s2 = 0.0
        for k in range(indptr[a], indptr[a + 1]):
            s0 += Xab[k, 0]
            s1 += Xab[k, 1]
            s2 += Xab[k, 2]
        Xs[a, 0] = s0
        Xs[a, 1] = s1
        Xs[a, 2] = s2


@njit(parallel=True, nogil=True, cache=True)
def volumetric_stress_pass(mat, F, H, J, out):
    """``Σ_J^a = ∂W/∂J (F_a, H_a, J_a)`` per real particle into ``out[:n]`` (Pa), for the
    J dissipation. ``H`` is a one-row dummy when the material does not carry it (the
    point-wise function then does not read it)."""
    n = J.shape[0]
    hs = 1 if H.shape[0] == n else 0
    for a in prange(n):
        out[a] = volumetric_stress(mat, F[a], H[a * hs], J[a])


@njit(parallel=True, nogil=True, cache=True)
def j_dissipation_pass(indptr, nbr, Xab, Xba, vol, sJ_ext, rho, cp, scale, dJ):
    """Add the ``J`` dissipation ``Ω_a⁻¹ Σ_b S^J_ab (Σ_J^b − Σ_J^a)`` to ``dJ``.

    ``S^J_ab = |C_ab| / (2 ρ0 c_p)`` (the small-strain form of Lee et al. 2019, where
    ``|H̄ C| ≈ |C|``). It smooths pressure checkerboards in near incompressibility.
    """
    n = indptr.shape[0] - 1
    for a in prange(n):
        acc = 0.0
        for k in range(indptr[a], indptr[a + 1]):
            b = nbr[k]
            c0 = Xab[k, 0] - Xba[k, 0]
            c1 = Xab[k, 1] - Xba[k, 1]
            c2 = Xab[k, 2] - Xba[k, 2]
            cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            acc += cn * (sJ_ext[b] - sJ_ext[a])
        dJ[a] += scale * acc / (2.0 * rho * cp * vol[a])


@njit(nogil=True, cache=True)
def angular_projection(x_hat, vol, ftot, fext, free, force):
    """Make the forces ``ftot − fext`` torque-free about the origin, keeping their sum.

    Adds ``Ω_a λ × (x̂_a − x̄)`` to ``force`` on free particles, with ``λ`` from
    ``I λ = −Σ_a x̂_a × (ftot_a − fext_a)`` and ``I = Σ_a Ω_a (|y_a|² I − y_a ⊗ y_a)``
    (volume-weighted inertia about the centroid ``x̄``). For a free body ``ftot`` is the
    whole force and ``fext`` the external one, so the angular-momentum rate becomes the
    exact external torque (method.md §4; Lee et al. 2019); with supports ``ftot`` is the
    upwind part alone and ``fext`` zero. Evaluate at ``x̂ = x^n`` in stage 1 and
    ``x̂ = x^n + ½Δt(v^n + v*)`` in stage 2 for exact conservation under RK2.
    """
    n = force.shape[0]
    V = 0.0
    c0 = c1 = c2 = 0.0
    for a in range(n):
        if free[a]:
            V += vol[a]
            c0 += vol[a] * x_hat[a, 0]
            c1 += vol[a] * x_hat[a, 1]
            c2 += vol[a] * x_hat[a, 2]
    if V == 0.0:
        return
    c0 /= V
    c1 /= V
    c2 /= V
    I = np.zeros((3, 3))
    t = np.zeros(3)
    for a in range(n):
        if free[a]:
            y0 = x_hat[a, 0] - c0
            y1 = x_hat[a, 1] - c1
            y2 = x_hat[a, 2] - c2
            w = vol[a]
            yy = y0 * y0 + y1 * y1 + y2 * y2
            I[0, 0] += w * (yy - y0 * y0)
            I[1, 1] += w * (yy - y1 * y1)
            I[2, 2] += w * (yy - y2 * y2)
            I[0, 1] -= w * y0 * y1
            I[0, 2] -= w * y0 * y2
            I[1, 2] -= w * y1 * y2
            fx = ftot[a, 0] - fext[a, 0]
            fy = ftot[a, 1] - fext[a, 1]
            fz = ftot[a, 2] - fext[a, 2]
            # torque about the origin; the correction has zero sum, so its torque is I λ
            x0 = x_hat[a, 0]
            x1 = x_hat[a, 1]
            x2 = x_hat[a, 2]
            t[0] -= x1 * fz - x2 * fy
            t[1] -= x2 * fx - x0 * fz
            t[2] -= x0 * fy - x1 * fx
    I[1, 0] = I[0, 1]
    I[2, 0] = I[0, 2]
    I[2, 1] = I[1, 2]
    # planar bodies (2-D): the inertia has a null direction only if all points are colinear
    lam = np.linalg.solve(I, t)
    for a in range(n):
        if free[a]:
            y0 = x_hat[a, 0] - c0
            y1 = x_hat[a, 1] - c1
            y2 = x_hat[a, 2] - c2
            w = vol[a]
            force[a, 0] += w * (lam[1] * y2 - lam[2] * y1)
            force[a, 1] += w * (lam[2] * y0 - lam[0] * y2)
            force[a, 2] += w * (lam[0] * y1 - lam[1] * y0)
