"""The paired upwind pass's set-up constants (issue 16 item 2): the owned-slot lists
(`solver.rhs.owned_slots`), the stored half offsets (`solver.rhs.half_offsets`) and the cut
pairs' zero terms leave the force bit for bit that of the pass that forms every slot's term
itself, and each can fail on its own (a wrong list, a wrong offset, a cut pair's term)."""

import numpy as np
import pytest

from solver import rhs as R
from solver.materials import make_material
from solver.reference import box_particles
from solver.scene import Scene, Stabilisation, Velocity
from solver.simulation import Simulation


def _sim(model="saint_venant_kirchhoff", **stab):
    X, vol = box_particles([0, 0], [1, 0.5], 0.1, 2)
    v0 = np.c_[np.sin(np.pi * X[:, 1]), np.cos(np.pi * X[:, 0]), 0 * X[:, 0]]
    bcs = [Velocity(region=lambda X: X[:, 0] < 0.1, name="clamp")]
    sim = Simulation(Scene(X, vol, 0.1, 2, make_material(model, 1100.0, 17e6, 0.45), bcs,
                           initial_velocity=v0, stabilisation=Stabilisation(**stab)))
    for _ in range(3):
        sim.step()
    sim.rates()  # the work arrays now hold a stage's v, P, G, Hn
    return sim


def _momentum(d, pairs, fields, n):
    """`upwind_pass` then `momentum_pass` with ``pairs``/``fields``: (force, upwind part, D)."""
    force, fdiss = np.zeros((n, 3)), np.zeros((n, 3))
    R.upwind_pass(d.stab, d.recon, d.normal, d.space, pairs, fields)
    R.momentum_pass(d.stab, d.recon, d.normal, d.space, pairs, fields, d.fext, force, fdiss, d._no_rates)
    return force, fdiss, fields.D.copy()


def test_owned_slots_list_each_real_pair_once():
    sim = _sim()
    p = sim.disc.pairs
    n = sim.n
    own = R.owned_slots(p.indptr, p.nbr, p.rev)
    assert own.shape[0] > n + 1 and own[0] == n + 1 and own[n] == own.shape[0]
    assert (np.diff(own[: n + 1]) >= 0).all()
    owner = np.repeat(np.arange(n), np.diff(p.indptr))
    listed = np.zeros(p.nbr.shape[0], int)
    for a in range(n):
        ks = own[own[a]: own[a + 1]]
        assert (owner[ks] == a).all() and (np.diff(ks) > 0).all()  # a's own slots, in order
        listed[ks] += 1
    want = ~((p.nbr < owner) & (p.rev >= 0))
    assert np.array_equal(listed, want.astype(int))
    # every real pair with an exact reverse: exactly one of its two slots is listed
    k = np.nonzero(p.rev >= 0)[0]
    assert (listed[k] + listed[p.rev[k]] == 1).all()


def test_half_offsets_are_the_gathered_ones():
    sim = _sim()
    p = sim.disc.pairs
    owner = np.repeat(np.arange(sim.n), np.diff(p.indptr))
    assert np.array_equal(p.Xh, 0.5 * (p.Xall[p.nbr] - p.Xall[owner]))
    assert np.abs(p.Xh[:, :2]).max() > 0


@pytest.mark.parametrize("model,stab", [
    ("saint_venant_kirchhoff", {}),  # spatial normal, linear reconstruction (the plate)
    ("linear_elastic", {}),  # reference normal
    ("neo_hookean", dict(limiter=True)),
])
def test_listed_and_stored_constants_are_bit_for_bit(model, stab):
    """Owned list + stored half offsets, the ownership test per slot + gathered offsets, and
    the per-slot pass: one force, bit for bit; with a wrong half offset it differs."""
    sim = _sim(model, **stab)
    d = sim.disc
    n = sim.n
    p = d.pairs
    # the scene runs the row suffixes (sorted rows); the list they come from is checked too
    assert d.paired and p.own.shape[0] == n + 1 and p.own[n] == -1
    assert p.Xh.shape[0] == p.nbr.shape[0]
    lst = R.owned_slots(p.indptr, p.nbr, p.rev)
    M = d.pairs.nbr.shape[0]
    fresh = d.fields._replace(D=np.full((M, 3), np.nan))  # unwritten slots must not be read
    f_list, e_list, D_list = _momentum(d, p._replace(own=lst), fresh, n)
    f_suf, e_suf, D_suf = _momentum(d, p, d.fields._replace(D=np.full((M, 3), np.nan)), n)
    assert np.array_equal(f_suf, f_list) and np.array_equal(e_suf, e_list)
    assert np.array_equal(D_suf, D_list, equal_nan=True)
    plain = d.pairs._replace(own=R.NO_OWNED, Xh=R.NO_HALVES)
    f_test, e_test, D_test = _momentum(d, plain, d.fields._replace(D=np.full((M, 3), np.nan)), n)
    perslot = d.pairs._replace(rev=R.NO_REVERSE, own=R.NO_OWNED, Xh=R.NO_HALVES)
    f_slot, e_slot = np.zeros((n, 3)), np.zeros((n, 3))
    R.momentum_pass(d.stab, d.recon, d.normal, d.space, perslot, d.fields._replace(D=R.NO_TERMS),
                    d.fext, f_slot, e_slot, d._no_rates)
    assert np.array_equal(f_list, f_slot) and np.array_equal(e_list, e_slot)
    assert np.array_equal(f_test, f_slot) and np.array_equal(e_test, e_slot)
    assert np.array_equal(D_list, D_test, equal_nan=True)
    assert np.abs(e_slot).max() > 0
    # the stored offsets are read: one wrong entry changes the force
    Xh = d.pairs.Xh.copy()
    k = lst[lst[0]]
    Xh[k] *= 2.0
    f_bad, _, _ = _momentum(d, d.pairs._replace(Xh=Xh), d.fields._replace(D=np.zeros((M, 3))), n)
    assert not np.array_equal(f_bad, f_slot)


def test_cut_pairs_add_nothing_bit_for_bit():
    """Pairs cut in both directions (``|C_ab| = 0``): `upwind_pass` stores their term as 0 and
    `momentum_pass` adds it without testing ``Cn``; the force is the per-slot pass's, which
    skips them, bit for bit, and differs from the uncut force."""
    sim = _sim()
    d = sim.disc
    n = sim.n
    p = d.pairs
    Cn = p.Cn.copy()
    k = np.nonzero(p.rev >= 0)[0][::7]
    Cn[k] = 0.0
    Cn[p.rev[k]] = 0.0
    rev = np.empty_like(p.rev)
    R.reverse_slots(p.indptr, p.nbr, Cn, rev)
    assert (rev[k] == p.rev[k]).all()  # still each other's reverse
    cut = p._replace(Cn=Cn, rev=rev, own=R.owned_slots(p.indptr, p.nbr, rev))
    M = p.nbr.shape[0]
    f_pair, e_pair, D = _momentum(d, cut, d.fields._replace(D=np.full((M, 3), np.nan)), n)
    listed = cut.own[n + 1:]
    zero = listed[Cn[listed, 3] == 0.0]
    assert zero.size > 0 and (D[zero] == 0.0).all() and not np.signbit(D[zero]).any()
    f_slot, e_slot = np.zeros((n, 3)), np.zeros((n, 3))
    R.momentum_pass(d.stab, d.recon, d.normal, d.space, cut._replace(rev=R.NO_REVERSE),
                    d.fields._replace(D=R.NO_TERMS), d.fext, f_slot, e_slot, d._no_rates)
    assert np.array_equal(f_pair, f_slot) and np.array_equal(e_pair, e_slot)
    f_all, _, _ = _momentum(d, p, d.fields._replace(D=np.zeros((M, 3))), n)
    assert not np.array_equal(f_all, f_slot)


def test_set_paired_off_drops_the_constants():
    sim = _sim()
    d = sim.disc
    assert not d.set_paired(False)
    assert d.pairs.own is R.NO_OWNED and d.pairs.Xh is R.NO_HALVES and d.pairs.rev is R.NO_REVERSE
    assert d.set_paired(True) and d.pairs.own.shape[0] > sim.n


def test_profile_counts_the_paired_passes_apart():
    """`bench profile` counts the paired 2-D passes as they now run: `upwind_pass` per owned
    pair with the upwind flops, `momentum_pass` per slot without them."""
    from solver.benchmarks.profile import PAIR_COUNTS, pair_counts

    sim = _sim()
    M = sim.ref.n_pairs
    up, m_up = pair_counts(sim, "upwind_pass")
    mo, m_mo = pair_counts(sim, "momentum_pass")
    p = sim.disc.pairs
    owned = R.owned_slots(p.indptr, p.nbr, p.rev).shape[0] - (sim.n + 1)
    assert m_mo == M and m_up == owned < M
    # the same count from the list form of the owned slots
    sim.disc.pairs = p._replace(own=R.owned_slots(p.indptr, p.nbr, p.rev))
    assert pair_counts(sim, "upwind_pass")[1] == owned
    sim.disc.pairs = p
    assert mo["flops"] < up["flops"] and mo["flops"] + up["flops"] / 2 < PAIR_COUNTS[(2, "momentum_pass")]["flops"]
    sim.disc.set_paired(False)
    assert pair_counts(sim, "momentum_pass") == (PAIR_COUNTS[(2, "momentum_pass")], M)
    assert pair_counts(sim, "upwind_pass") == (None, M)


def test_owned_suffixes_are_the_list_and_can_fail():
    """`owned_suffixes`: each row's owned slots as its last ones, the same slots as the list;
    a row whose owned slots are not its last gives no suffixes; a wrong start is seen."""
    sim = _sim()
    p = sim.disc.pairs
    n = sim.n
    lst = R.owned_slots(p.indptr, p.nbr, p.rev)
    suf = R.owned_suffixes(p.indptr, lst)
    assert suf.shape[0] == n + 1 and suf[n] == -1 and np.array_equal(suf, p.own)
    for a in range(n):
        assert np.array_equal(np.arange(suf[a], p.indptr[a + 1]), lst[lst[a]: lst[a + 1]])
    # a row listing a lower neighbour's slot (no exact reverse there): not a suffix
    rev = p.rev.copy()
    a = next(a for a in range(n) if suf[a] - p.indptr[a] >= 2)  # two lower neighbours at least
    rev[p.indptr[a]] = -1
    assert R.owned_suffixes(p.indptr, R.owned_slots(p.indptr, p.nbr, rev)).shape[0] == 0
    # the suffixes are read: a start one slot late leaves that slot's term unwritten
    d = sim.disc
    M = p.nbr.shape[0]
    late = suf.copy()
    late[a] += 1
    _, _, D_late = _momentum(d, p._replace(own=late), d.fields._replace(D=np.full((M, 3), np.nan)), n)
    assert np.isnan(D_late[suf[a]]).all() and not np.isnan(D_late[suf[a] + 1]).any()
