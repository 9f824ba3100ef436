"""Boundary accuracy (issue 13, items 1 and 2): the free strip and the driven wave
(`solver.benchmarks.boundary_cases`).

Measured on this branch (2-D, 4 particles across, h/dx = 1.3, cfl 0.3; orders between
consecutive resolutions 1/dx = 16, 32, 64):

==========================  ===============  =============
free strip                  errors           orders
==========================  ===============  =============
velocity, whole body        0.0123 … 6.4e-4  2.16, 2.10
σ_xx, whole body            0.0223 … 2.3e-3  1.69, 1.61
σ_xx, outer two layers      0.0279 … 5.9e-3  1.17, 1.07
==========================  ===============  =============

Driven wave (`Velocity` face, 1/dx = 25, 50, 100): plateau 0.998, 0.999, 1.000 of the
exact stress, prescribed layer 0.605, 0.592, 0.589 (it does not converge), next layer
0.887, 0.899, 0.904; transverse velocity at round-off.

The targets of the issue (strip stress order >= 1.8 from 32 to 64, outer layers >= 1.5,
a converging prescribed layer) are not met: they are strict xfails carrying the measured
values (docs/method-decisions.md, "Boundaries (issue 13)").
"""

import pytest

from solver.analysis import observed_orders
from solver.benchmarks.boundary_cases import driven_wave, free_strip
from tests.test_limiter import _one_thread  # noqa: F401 (autouse: a few hundred particles)


@pytest.fixture(scope="module")
def strip_16_32():
    return [free_strip(n) for n in (16, 32)]


@pytest.fixture(scope="module")
def wave_25_50():
    return [driven_wave(n) for n in (25, 50)]


def test_free_strip_velocity_is_second_order_and_energy_decays(strip_16_32):
    ov = observed_orders([16, 32], [r["velocity"] for r in strip_16_32])
    assert ov[-1] >= 1.9, (ov, strip_16_32)
    for r in strip_16_32:
        # the upwind scheme only dissipates: the ballistic energy of the free body decays
        assert 0.9 < r["energy_ratio"] <= 1.0, r


def test_free_strip_stress_converges(strip_16_32):
    """The measure itself: the stress converges, faster over the body than in its outer
    layers (1.69 against 1.17 from 1/dx 16 to 32 at present)."""
    os_ = observed_orders([16, 32], [r["stress"] for r in strip_16_32])
    ol = observed_orders([16, 32], [r["stress_layers"] for r in strip_16_32])
    assert os_[-1] > 1.4 and ol[-1] > 0.9, (os_, ol)
    assert strip_16_32[-1]["stress_layers"] > strip_16_32[-1]["stress"]


@pytest.mark.xfail(strict=True, reason="issue 13 item 1 not done: sigma_xx orders 1.61 "
                   "(whole body) and 1.07 (outer two layers) from 1/dx 32 to 64, "
                   "target 1.8 and 1.5")
def test_free_strip_stress_is_second_order_at_the_free_ends():
    rows = [free_strip(n) for n in (32, 64)]
    os_ = observed_orders([32, 64], [r["stress"] for r in rows])
    ol = observed_orders([32, 64], [r["stress_layers"] for r in rows])
    assert os_[-1] >= 1.8 and ol[-1] >= 1.5, (os_, ol)


def test_driven_wave_plateau_and_symmetry(wave_25_50):
    for r in wave_25_50:
        assert abs(r["plateau"] - 1.0) < 0.005, r
        assert r["transverse"] < 1e-12, r
        # the unlimited scheme overshoots behind the front (17-20 %), it does not blow up
        assert 0.05 < r["overshoot"] < 0.3, r


@pytest.mark.xfail(strict=True, reason="issue 13 item 2 not done: the prescribed layer "
                   "carries 0.605, 0.592 of the exact stress at 1/dx 25, 50 (0.589 at 100)")
def test_prescribed_layer_stress_converges(wave_25_50):
    e = [abs(r["layer"] - 1.0) for r in wave_25_50]
    assert e[1] < 0.7 * e[0], wave_25_50
