"""The cheaper forms of the pair kernels and the particle pass (session 9, issue #16) are the
same mathematics: the spatial-normal projection ``(j·m) m/(m·m)`` against ``(j·n) n`` with
``n = m/|m|`` written out in NumPy, the stress term ``P_a A_a − Σ_b P_b X_ba`` (`rhs.pair_sums`)
against ``Σ_b (P_a X_ab − P_b X_ba)`` per slot, and the plane-strain stress of the in-plane
2x2 block (`materials.pointwise.plane_piola`) against the 3x3 `first_piola`, bit for bit."""

import math

import numpy as np
import pytest

from solver import rhs as R
from solver.materials import first_piola_py, make_material
from solver.reference import box_particles
from solver.scene import Fracture, Scene
from solver.simulation import Simulation
from tests.test_upwind_pairs import stepped_box


def _sim(dim, model="saint_venant_kirchhoff", held=True, **stab):
    return stepped_box(dim, model, held, 5, **stab)


def _momentum(sim, pairs, fields=None):
    d = sim.disc
    fields = d.fields if fields is None else fields
    force, fdiss = np.zeros((sim.n, 3)), np.zeros((sim.n, 3))
    if pairs.rev.shape[0] == pairs.nbr.shape[0]:
        R.upwind_pass(d.stab, d.recon, d.normal, d.space, pairs, fields)
    R.momentum_pass(d.stab, d.recon, d.normal, d.space, pairs, fields, d.fext, force, fdiss,
                    d._no_rates)
    return force, fdiss


@pytest.mark.parametrize("dim", [2, 3])
def test_spatial_normal_projection_is_the_normalised_one(dim):
    """The upwind part of the momentum pass against ``D_ab = ½ρ|C|[c_s j + (c_p − c_s)(j·n) n]``
    with ``n = m/|m|``, ``m = (H_a + H_b) N_ab`` and the reconstructed jump, in NumPy."""
    sim = _sim(dim)
    d = sim.disc
    assert isinstance(d.normal, R.SpatialNormal) and isinstance(d.recon, R.Reconstruct)
    p = d.pairs._replace(rev=R.NO_REVERSE)  # every slot forms its own term
    _, fdiss = _momentum(sim, p, d.fields._replace(D=R.NO_TERMS))
    n = sim.n
    a = np.repeat(np.arange(n), np.diff(p.indptr))
    b = p.nbr
    v, G, H, X = d.v_ext, d.G_ext, d.Hn_ext, p.Xall
    half = 0.5 * (X[b] - X[a])
    j = v[b] - v[a] - np.einsum("kij,kj->ki", G[b] + G[a], half)
    m = np.einsum("kij,kj->ki", H[a] + H[b], p.Cn[:, :3])
    nrm = m / np.linalg.norm(m, axis=1)[:, None]
    st = d.stab
    t = (0.5 * st.scale * st.rho * p.Cn[:, 3])[:, None] * (
        st.cs * j + (st.cp - st.cs) * np.einsum("ki,ki->k", j, nrm)[:, None] * nrm)
    want = np.zeros((n, 3))
    np.add.at(want, a, t)
    scale = np.abs(want).max()
    assert scale > 0
    assert np.abs(fdiss - want).max() <= 1e-13 * scale


@pytest.mark.parametrize("dim,model,held", [
    (2, "saint_venant_kirchhoff", True),
    (2, "neo_hookean", False),
    (3, "mooney_rivlin", False),
])
def test_pair_sums_are_the_per_slot_stress_term(dim, model, held):
    """``A_a = Σ_b X_ab`` formed once: the momentum pass agrees with the per-slot stress term
    to round-off, and a free body's internal forces still sum to zero (linear momentum)."""
    sim = _sim(dim, model, held)
    p = sim.disc.pairs
    assert p.Xsum.shape == (sim.n, 3)  # on by default without fracture
    want = np.add.reduceat(p.Xab, p.indptr[:-1], axis=0)
    assert np.allclose(p.Xsum, want, rtol=0, atol=1e-14 * np.abs(p.Xab).max())
    f_sum, e_sum = _momentum(sim, p)
    f_slot, e_slot = _momentum(sim, p._replace(Xsum=R.NO_SUMS))
    scale = np.abs(f_slot).max()
    assert scale > 0 and np.array_equal(e_sum, e_slot)  # the upwind part untouched
    assert np.abs(f_sum - f_slot).max() <= 1e-12 * scale
    if not held and not sim.ref.ghost_src.shape[0]:
        # no supports and no mirror ghosts: internal forces sum to zero
        assert np.abs(f_sum.sum(axis=0)).max() <= 1e-12 * np.abs(f_sum).sum()


def test_set_pair_sums_off_and_with_fracture():
    sim = _sim(2)
    d = sim.disc
    assert not d.set_pair_sums(False) and d.pairs.Xsum is R.NO_SUMS
    assert d.set_pair_sums(True) and d.pairs.Xsum.shape == (sim.n, 3)
    # fracture cuts change the pairs and Xab mid-run: the sums are not used there
    X, vol = box_particles([0, 0], [0.02, 0.01], 1e-3, 2)
    mat = make_material("linear_elastic", density=2450.0, youngs_modulus=32e9, poisson_ratio=0.2)
    fr = Simulation(Scene(X, vol, 1e-3, 2, mat, [], fracture=Fracture(sigma_max=math.inf)))
    assert fr.disc.pairs.Xsum.shape[0] == 0


@pytest.mark.parametrize("model", ["saint_venant_kirchhoff", "linear_elastic", "neo_hookean",
                                   "mooney_rivlin"])
def test_particle_pass_plane_strain_is_the_3x3_stress_bit_for_bit(model):
    """`particle_pass` in `Plane2` on plane-strain ``F`` (the 2x2 path where the model has
    one) and in `Space3` on general ``F`` (the 3x3 path) gives `first_piola` of each row
    exactly, and the cofactor (spatial normal) of `cofactor3`."""
    rng = np.random.default_rng(3)
    mat = make_material(model, 1100.0, 17e6, 0.45)
    n = 64
    F = np.tile(np.eye(3), (n, 1, 1))
    F[:, :2, :2] += 0.2 * rng.standard_normal((n, 2, 2))
    F[n // 2:] += 0.05 * rng.standard_normal((n - n // 2, 3, 3))  # not plane strain
    F[n // 2] = F[0]
    F[n // 2, 2, 2] = np.nextafter(1.0, 2.0)  # one ulp off plane strain
    J = np.linalg.det(F)
    H = np.linalg.det(F)[:, None, None] * np.linalg.inv(F).transpose(0, 2, 1)
    p = rng.standard_normal((n, 3))
    v, P, Hn = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3, 3))
    one = np.zeros((1, 3, 3))
    h = n // 2  # the plane-strain rows
    R.particle_pass(mat, R.SpatialNormal(0.0), R.Space3(0.0), p, F, H, J, one, np.zeros(1), v,
                    P, Hn)
    v2, P2, Hn2 = np.zeros((h, 3)), np.zeros((h, 3, 3)), np.zeros((h, 3, 3))
    R.particle_pass(mat, R.SpatialNormal(0.0), R.Plane2(0.0), p[:h], F[:h], H[:h], J[:h], one,
                    np.zeros(1), v2, P2, Hn2)
    for a in range(n):
        want = first_piola_py(mat, F[a], H=H[a], J=J[a])
        assert np.array_equal(P[a], want), (a, P[a] - want)
        if a < h:
            assert np.array_equal(P2[a], want), (a, P2[a] - want)
    assert np.array_equal(v, p * (1.0 / mat.rho))  # as the kernel forms it
    assert np.array_equal(v2, v[:h]) and np.array_equal(Hn2, Hn[:h])
    # the cofactor: cof F = det(F) F^-T, to round-off (the kernel's is exact products)
    assert np.allclose(Hn, H, rtol=0, atol=1e-14)
    from solver.materials.pointwise import PLANE_MODELS
    assert (type(mat) in PLANE_MODELS) == (model != "mooney_rivlin")
