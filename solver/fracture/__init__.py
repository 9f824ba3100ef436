"""Dynamic fracture by crack insertion with jump conditions (method.md §7, slides 27–28).

The package: `crack` (the crack-state record and the fracture step the time loop calls),
`cutting` (numba: pair cutting, local rebuild), `kernels` (numba: criterion, insertion,
cohesive payments), `analytic` (Rayleigh
speed, exact Mach states, the critical stress). The names below are re-exported here.

What happens when a particle ``a`` cracks (`insert_cracks`, once per step, after the RK2
update):

1. **Criterion.** The maximum principal Cauchy stress ``σ1`` with direction ``n`` (in 2-D
   the in-plane pair) reaches the threshold ``σ_c = max(σ_max, σ_G)``, where
   ``σ_G = sqrt(E' G_f / (π Δx))`` is the tip stress at which the near-tip field
   ``σ = K / sqrt(2π r)`` sampled at ``r = Δx/2`` gives an energy release rate
   ``G = K²/E' = G_f`` (``E' = E/(1−ν²)``, plane strain or 3-D). With ``G_f = 0`` it is the
   plain strength criterion. Of several over-stressed particles within one neighbourhood
   only the most stressed cracks in a step (a local-maximum rule; the tip advances, it does
   not smear).
2. **Crack plane.** Normal ``N_X ∝ Fᵀ n`` (the principal direction pulled back to the
   reference configuration, Nanson's formula), through ``X_a`` (the plane rule, step 4). In
   2-D a crack is tracked as a polyline with tips: a particle cracking within ``1.5 Δx`` of
   an active tip, not behind it, extends that crack from the tip along its own plane
   (`cut_by_segment_local`; `solver.fracture.crack.tip_segment`), so paths are not tied to the
   lattice's 0/45/90° directions.
3. **Both faces alike** (`solver.fracture.crack.insert_between`; the rule whenever the
   cohesive rule is on or ``G_f = 0``, so in every preset). The crack runs midway between
   ``a`` and its mate ``b``, the nearest particle across the plane (`face_mate`; the side
   across the tip's line, or that of the more stressed candidate), with the normal
   ``N ∝ σ1_a N_a + σ1_b N_b``; only pairs are cut, ``F`` and ``p`` are untouched, so the
   faces are released by the scheme's own waves like any free surface (no jump state on one
   face: issue 13 item 3). ``a`` is flagged cracked, ``b`` its face mate; neither cracks
   again. Nothing is released at insertion: with the cohesive rule each owes half of
   ``G_f Δx^(d−1)``, paid from the opening (step 5). Neighbours whose principal stresses tie
   within ``1e-8`` crack in the same step (`select_local_maxima`), and a tip two of them
   extend in one step branches from where it was: a mirror-symmetric problem stays so.
   **Jump state** (only with ``G_f > 0`` and the cohesive rule off, where the release alone
   must pay ``G_f``): ``F_a⁺ = F_a − β ⊗ N_X`` with ``β`` solved (Newton, finite-difference
   Jacobian; one step for linear elasticity) from the traction-free condition
   ``P(F_a⁺) N_X = 0``; ``H⁺ = cof F⁺`` and ``J⁺ = det F⁺`` when the material carries them.
   The released strain energy ``Ω_a (W(F_a) − W(F_a⁺))`` pays the fracture energy
   ``G_f Δx^(d−1)`` (dissipated, counted in ``fracture_dissipation``); what is left becomes a
   velocity jump ``Δv n_a`` with ``½ ρ0 Ω_a (|v + Δv n_a|² − |v|²)`` equal to it, directed away
   from the opening (``n_a ∝ cof(F⁺) N_X``). When the release is smaller than
   ``G_f Δx^(d−1)`` all of it is dissipated and ``Δv = 0``.
4. **Connectivity.** Jump rule: ``a`` stays with the side of the plane where it has more
   intact neighbours (particles on the plane count with it); a pair ``(b, c)`` is cut when its
   endpoints lie on opposite sides and its segment crosses the plane inside the square
   (cube) of half-size ``face_extent · Δx`` around ``X_a`` (two-face rule: round the
   midpoint of ``a`` and ``b``, `cut_by_plane_at`). Cut pairs get zero pair
   vectors, so they contribute nothing to any stage kernel (a scene without fracture runs
   exactly the same kernels). The correction matrices ``L`` of the particles that lost a
   pair, their pair vectors (and the mates' that use them), the upwind normals and the
   boundary area vectors of their neighbourhoods are rebuilt; nothing else is touched. A
   particle left with a degenerate stencil (a splinter) gets ``L = 0`` (`_masked_L`).

5. **Cohesive rule** (``Fracture.cohesive``, the presets' default). What the release leaves
   of ``G_f Δx^(d−1)`` is owed and paid, after each step, from the opening of the new faces
   by a momentum-conserving impulse of at most ``σ_c Δx^(d−1) Δt`` (`pay_cohesive_debts`;
   all impulses of a step from the same velocities, so the order of the debtors does not matter):
   the dissipation is then ``G_f`` times the crack area, not the 16–27 % one particle's release
   pays. Rebuilt stencils get an eigenvalue floor and small fragments ``L = 0`` (`_masked_L`,
   `rebuild_local`).

Prescribed-speed crack (`Fracture.prescribed`, 2-D): no jump state; as the front passes, the
pairs crossing its line are cut and the particles beside it flagged
(`solver.fracture.crack.open_path`), so a line between two particle rows gives two alike
faces, released by the waves (issue 13 item 3). Exact reference states for it:
`mach_solution` (the piecewise-constant solution of the jump conditions behind the Mach
fronts).

Mirror ghosts: pairs to ghosts are cut like any other, but a ghost's own stencil is its
source's mirror image; a crack reaching a mirror plane is not mirrored (the presets keep
cracks away from their symmetry planes).

Energy: every insertion lowers the ballistic energy by exactly the dissipated share (zero
for the two-face rule, whose insertion changes no state; tests/test_fracture.py); the global balance is ``B + D_frac + D_num = B0 + W_ext`` with
``D_num ≥ 0`` the upwind dissipation.
"""

from solver.fracture.analytic import (  # noqa: F401
    critical_stress,
    mach_solution,
    plane_wave_speeds,
    rayleigh_speed,
)
from solver.fracture.cutting import (  # noqa: F401
    FLOOR,
    SPLINTER,
    cut_by_plane,
    cut_by_plane_at,
    cut_by_segment,
    cut_by_segment_local,
    mate_slots,
    rebuild_all_pairs,
    rebuild_local,
    slot_owners,
)
from solver.fracture.kernels import (  # noqa: F401
    insert_cracks,
    jump_state,
    pay_cohesive_debts,
    principal_pass,
    select_local_maxima,
)
