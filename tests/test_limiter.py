"""The Barth–Jespersen limiter keeps the mirror symmetry of a 1-D problem (issue 13, item 4).

A uniaxial-strain wave in a strip 0 <= x <= 1 m, a few particles across, with symmetry
planes on the sides (y = 0 and y = 5 dx; in 3-D also z = 0 and z = 3 dx), driven by a
prescribed ``v_x = 1 m/s`` on the first column (``v_y``, ``v_z`` free), run until the front
has travelled 0.6 m (linear elastic, ρ0 = 1000, E = 1 MPa, ν = 0.3, 1/dx = 50 in 2-D and
40 in 3-D). The exact solution is 1-D, so ``v_y = v_z = 0``.

Measured (`solver.rhs.limiter_pass`; overshoot = max ``v_x − 1`` over the second half of
the run, behind the front, after the start-up of the step-driven face):

=================================  =============  =============  ==========
                                   max |v_y,z|    overshoot      min φ
=================================  =============  =============  ==========
2-D, limiter, before the fix       9.57e-3 m/s    8.73 %         0
2-D, limiter, after the fix        6.5e-15 m/s    12.53 %        0
2-D, no limiter                    3.8e-15 m/s    18.67 %        1
3-D, limiter, before / after       9.69e-3 / 2.1e-15 m/s
=================================  =============  =============  ==========

Before the fix the limiter read round-off as data (the transverse ``G_xy``, zero in exact
arithmetic; the precursor ahead of the front); the lower overshoot then came partly from
spurious ``φ = 0``. The 12.53 % is the limiter's own value (the same for any round-off
floor from 1e-14 to 1e-4 of the velocity scale).
"""

import numba
import numpy as np
import pytest

from solver.materials import make_material
from solver.reference import box_particles
from solver.scene import Scene, Stabilisation, Symmetry, Velocity
from solver.simulation import Simulation


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """A few hundred particles: one thread is faster than the prange launch (test_physics)."""
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(old)


def strip(limiter, dim=2, n=50, across=5):
    """The uniaxial-strain strip (module docstring)."""
    dx = 1.0 / n
    w = across * dx
    X, vol = box_particles([0.0, 0.0, 0.0][:dim], [1.0, w, w][:dim], dx, dim)
    mat = make_material("linear_elastic", density=1000.0, youngs_modulus=1e6, poisson_ratio=0.3)
    bcs = [Symmetry(point=(0, 0, 0), normal=(0, -1, 0)), Symmetry(point=(0, w, 0), normal=(0, 1, 0)),
           Velocity(region=lambda X: X[:, 0] < dx, value=(1.0, 0.0, 0.0), components=(0,))]
    if dim == 3:
        bcs += [Symmetry(point=(0, 0, 0), normal=(0, 0, -1)), Symmetry(point=(0, 0, w), normal=(0, 0, 1))]
    scene = Scene(X, vol, dx, dim, mat, bcs, stabilisation=Stabilisation(limiter=limiter),
                  angular_projection=False)
    return Simulation(scene)


def run(sim, travel=0.6):
    """Run until the front has travelled ``travel`` (m). Returns max |v_y, v_z| over the run,
    the overshoot of ``v_x`` over 1 m/s in the second half, and the final ``v``, ``φ``."""
    t_end = travel / sim.cp
    transverse = overshoot = 0.0
    while sim.t < t_end:
        sim.step()
        v = sim.p / sim.material.rho
        transverse = max(transverse, float(np.abs(v[:, 1:]).max()))
        if sim.t > 0.5 * t_end:
            overshoot = max(overshoot, float(v[:, 0].max()) - 1.0)
    return transverse, overshoot, v, sim.disc.phi[: sim.n].copy()


@pytest.fixture(scope="module")
def limited_2d():
    sim = strip(True)
    return sim, run(sim)


def test_limiter_keeps_a_1d_wave_1d(limited_2d):
    _, (transverse, _, _, _) = limited_2d
    # before the fix: 9.57e-3 m/s (the scalar φ set from round-off, different per particle)
    assert transverse < 1e-12


def test_limiter_keeps_a_1d_wave_1d_in_3d():
    transverse, overshoot, _, _ = run(strip(True, dim=3, n=40, across=3))
    # before the fix: 9.69e-3 m/s; after 2.1e-15 (overshoot 11.0 %)
    assert transverse < 1e-12
    assert overshoot < 0.15


def test_limiter_limits_the_overshoot(limited_2d):
    _, (_, limited, _, _) = limited_2d
    _, unlimited, _, phi = run(strip(False))
    # measured 12.53 % against 18.67 % unlimited
    assert 0.08 < limited < 0.15
    assert unlimited > 0.17
    assert np.all(phi == 1.0)


def test_limiter_is_active_behind_the_front(limited_2d):
    """φ = 0 at the crest of the overshoot (a local maximum of v_x), the same in every
    particle of a column; the monotone front itself (0.1 < v_x < 0.9) is not limited."""
    sim, (_, _, v, phi) = limited_2d
    col = np.round(sim.ref.X[:, 0] / sim.ref.dx - 0.5).astype(int)
    crest = col == col[np.argmax(v[:, 0])]
    assert v[crest, 0].min() > 1.05
    assert phi[crest].max() < 0.1
    behind = v[:, 0] > 0.1
    assert np.count_nonzero(phi[behind] < 0.5) >= 3 * 5
    spread = max(np.ptp(phi[col == c]) for c in np.unique(col[behind]))
    assert spread < 1e-6
