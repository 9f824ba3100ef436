"""The upwind term once per pair (`solver.rhs.upwind_pass` with `Pairs.rev`) is the pass that
forms it on both sides, bit for bit: ``D_ba = −D_ab`` exactly (`solver.rhs._upwind_term`)."""

import numpy as np
import pytest

from solver import rhs as R
from solver.materials import make_material
from solver.reference import box_particles
from solver.scene import Scene, Stabilisation, Velocity
from solver.simulation import Simulation


def stepped_box(dim, model, held, steps, **stab):
    """A small box (2-D 10x5 or 3-D 4x4x4 particles) with a smooth initial velocity, clamped at
    ``x < 0.1`` when ``held``, after ``steps`` steps and one `rates` call: the work arrays hold
    a stage's v, P, G, Hn (also used by tests/test_cheaper_kernels.py)."""
    lo, hi = ([0, 0, 0], [1, 1, 1]) if dim == 3 else ([0, 0], [1, 0.5])
    dx = 0.25 if dim == 3 else 0.1
    X, vol = box_particles(lo, hi, dx, dim)
    v0 = 0.5 * np.sin(np.pi * X[:, [1, 2, 0]]) if dim == 3 else np.c_[np.sin(np.pi * X[:, 1]),
                                                                       np.cos(np.pi * X[:, 0]), 0 * X[:, 0]]
    bcs = [Velocity(region=lambda X: X[:, 0] < 0.1, name="clamp")] if held else []
    sim = Simulation(Scene(X, vol, dx, dim, make_material(model, 1100.0, 17e6, 0.45), bcs,
                           initial_velocity=v0, stabilisation=Stabilisation(**stab)))
    for _ in range(steps):
        sim.step()
    sim.rates()
    return sim


def _args(dim, model, held, **stab):
    sim = stepped_box(dim, model, held, 3, **stab)
    d = sim.disc
    geo = R.Rates(np.zeros((sim.n, 3, 3))) if d.fused else d._no_rates
    fdiss = np.zeros((sim.n, 3))  # the upwind part alone, kept
    # the pass that forms every slot's term itself (2-D simulations carry the reverse slots)
    pairs, fields = d.pairs._replace(rev=R.NO_REVERSE), d.fields._replace(D=R.NO_TERMS)
    return [d.stab, d.recon, d.normal, d.space, pairs, fields, d.fext, np.zeros((sim.n, 3)), fdiss, geo]


@pytest.mark.parametrize("dim,model,held,stab", [
    (2, "saint_venant_kirchhoff", True, {}),
    (2, "neo_hookean", False, dict(limiter=True)),
    (2, "linear_elastic", True, {}),
    (2, "neo_hookean", True, dict(reconstruction=False)),
    (3, "mooney_rivlin", True, {}),
    (3, "neo_hookean", False, dict(limiter=True)),  # not antisymmetric: formed per slot
])
def test_upwind_once_per_pair_is_bit_for_bit(dim, model, held, stab):
    a = _args(dim, model, held, **stab)
    R.momentum_pass(*a)
    force, fdiss = a[7].copy(), a[8].copy()
    G = a[5].G.copy()
    pairs = a[4]
    rev = np.empty(pairs.nbr.shape[0], np.int64)
    found = R.reverse_slots(pairs.indptr, pairs.nbr, pairs.Cn, rev)
    n = pairs.indptr.shape[0] - 1
    real = pairs.nbr < n
    assert found == real.sum() > 0  # every real pair has its exact reverse here
    assert (rev[~real] == -1).all()
    b = list(a)
    b[4] = pairs._replace(rev=rev)
    b[5] = a[5]._replace(D=np.full((rev.shape[0], 3), np.nan))  # unwritten slots must not be read
    b[7], b[8] = np.zeros_like(force), np.zeros_like(fdiss)
    R.upwind_pass(*b[:6])
    R.momentum_pass(*b)
    assert np.array_equal(b[7], force) and np.array_equal(b[8], fdiss)
    assert np.abs(fdiss).max() > 0
    assert np.array_equal(b[5].G, G)
    if dim == 3 and stab.get("limiter"):
        assert np.isnan(b[5].D).all()  # upwind_pass left it alone


def test_reverse_slots_refuses_a_normal_that_is_not_the_reverse():
    a = _args(2, "neo_hookean", False)
    pairs = a[4]
    Cn = pairs.Cn.copy()
    Cn[0, 0] = np.nextafter(Cn[0, 0], 1.0)  # one ulp off
    rev = np.empty(pairs.nbr.shape[0], np.int64)
    R.reverse_slots(pairs.indptr, pairs.nbr, Cn, rev)
    assert rev[0] == -1
    k = pairs.nbr[0]  # the reverse slot, in b's list, points back to slot 0 no longer either
    rows = np.arange(pairs.indptr[k], pairs.indptr[k + 1])
    back = rows[pairs.nbr[rows] == 0]
    assert back.size == 1 and rev[back[0]] == -1


@pytest.mark.parametrize("model,held,stab", [
    ("saint_venant_kirchhoff", True, {}),
    ("neo_hookean", False, dict(limiter=True)),
    ("neo_hookean", True, dict(reconstruction=False)),
])
def test_2d_simulation_uses_it_and_steps_bit_for_bit(model, held, stab):
    """A 2-D `Simulation` without fracture forms each pair's upwind term once
    (`Discretisation.paired`); 40 steps give the state of the per-slot pass bit for bit."""
    X, vol = box_particles([0, 0], [1, 0.5], 0.1, 2)
    v0 = np.c_[np.sin(np.pi * X[:, 1]), np.cos(np.pi * X[:, 0]), 0 * X[:, 0]]
    bcs = [Velocity(region=lambda X: X[:, 0] < 0.1, name="clamp")] if held else []

    def sim():
        return Simulation(Scene(X, vol, 0.1, 2, make_material(model, 1100.0, 17e6, 0.45), bcs,
                                initial_velocity=v0, stabilisation=Stabilisation(**stab)))

    on, off = sim(), sim()
    assert on.disc.paired
    assert not off.disc.set_paired(False)
    for _ in range(40):
        dt = on.stable_dt()
        on.step(dt)
        off.step(dt)
    assert np.array_equal(on.U, off.U)
    assert np.abs(on.U - sim().U).max() > 0  # it moved
