"""The free box under compressive dead-load tractions (issue 13, item 5;
`solver.benchmarks.compression_box`).

Measured (unit cube, neo-Hookean ν = 0.45, h/dx = 1.3, cfl 0.3, the free-face closure on),
growth rates in s⁻¹ of the rotation / of the outer layer's non-affine displacement:

=======  ===========================  ===========================  ===================
1/Δx     p = 0.3 μ                    p = 0.6 μ                    p = 0.6 μ, no closure
=======  ===========================  ===========================  ===================
6        36.79 / 36.77                53.98 / 49.95                54.80 / 49.18
8        36.93 / 36.91                55.85 / 55.81                58.95 / 59.77
12       37.20 / 37.07                68.01 / 70.42                85.09 / 87.41
=======  ===========================  ===========================  ===================

The continuum's largest rate (Ritz, tensor Legendre degree 4, 6, 8): 37.19, 37.55, 37.72 at
0.3 μ (settling); 79.1, 141.9, 235.3 at 0.6 μ (growing without bound: edge and corner
modes, the module docstring). Under 0.3 μ the scheme grows at the physical rate at every
resolution; under 0.6 μ there is no Δx-independent physical rate to grow at, and the
scheme's rates stay below what the continuum already reaches at degree 4.
"""

import math

import pytest

from solver.benchmarks import compression_box as cb
from tests.test_limiter import _one_thread  # noqa: F401 (autouse: a few hundred particles)


@pytest.mark.parametrize("frac", [0.3, 0.6])
def test_rigid_estimate_is_the_affine_ritz_rate(frac):
    """``sqrt(12 p/(ρ0 λ L²))`` (the torque derivation) is the Ritz rate over affine fields,
    computed independently from ``∂P/∂F`` of the neo-Hookean model."""
    p = frac * cb.MU
    assert cb.continuum_rates(p, 1, count=1)[0] == pytest.approx(cb.rigid_rotation_rate(p), rel=1e-6)


def test_continuum_well_posed_at_0_3_and_not_at_0_6():
    """The continuum's largest rate settles under 0.3 μ and keeps rising under 0.6 μ."""
    low = [cb.continuum_rates(0.3 * cb.MU, q, count=1)[0] for q in (3, 4)]
    high = [cb.continuum_rates(0.6 * cb.MU, q, count=1)[0] for q in (3, 4)]
    assert low[1] / low[0] - 1 < 0.02  # 36.85 -> 37.19: +0.9 %
    assert high[1] / high[0] - 1 > 0.3  # 55.8 -> 79.1: +42 %


def test_box_grows_at_the_physical_rate_coarse():
    """1/Δx = 6 under 0.3 μ: the rotation and the outer layer grow within 4 % of the
    continuum's rate (Ritz degree 4, 37.19 s⁻¹; measured 36.79 and 36.77: −1.1 %), and the
    outer layer moves with the rotation (its non-affine displacement 2.4 % of θ L)."""
    r = cb.growth(6, 0.3)
    s = cb.continuum_rates(0.3 * cb.MU, 4, count=1)[0]
    assert abs(r["rotation_rate"] / s - 1) < 0.04, r
    assert abs(r["outer_rate"] / s - 1) < 0.04, r
    assert r["outer_ratio"] < 0.1, r


def test_pressure_past_the_limit_point_is_refused():
    with pytest.raises(ValueError, match="parameter 'pressure'.*allowed"):
        cb.equilibrium_stretch(0.5 * cb.KAPPA)


@pytest.mark.slow
def test_box_rate_independent_of_dx_three_resolutions():
    """1/Δx = 6, 8, 12 under 0.3 μ: every rate within 4 % of the continuum's (degree 8,
    37.72 s⁻¹) and within 2 % of each other; under 0.6 μ the rates rise with resolution, as
    the continuum's do, but stay below its degree-4 rate (79.1 s⁻¹): no mode of the
    discretisation outgrows the resolved continuum."""
    s = cb.continuum_rates(0.3 * cb.MU, 8, count=1)[0]
    rates = []
    for n in (6, 8, 12):
        r = cb.growth(n, 0.3)
        rates += [r["rotation_rate"], r["outer_rate"]]
        assert abs(r["rotation_rate"] / s - 1) < 0.04, r
        assert abs(r["outer_rate"] / s - 1) < 0.04, r
    assert max(rates) / min(rates) - 1 < 0.02, rates
    bound = cb.continuum_rates(0.6 * cb.MU, 4, count=1)[0]
    high = [cb.growth(n, 0.6) for n in (6, 8, 12)]
    for r in high:
        assert math.isfinite(r["outer_rate"]) and r["outer_rate"] < bound, r
    assert high[-1]["outer_rate"] > high[0]["outer_rate"], high
