"""The oscillating plate's defaults: a geometrically nonlinear material (like SPHinXsys's
Saint Venant-Kirchhoff) and a CFL number that is energy-stable over its resolution range."""

import pytest

from solver import observers as O
from solver import presets
from solver.simulation import Callback, Simulation


def _plate(**overrides):
    pr = presets.load("oscillating_plate")
    P = pr.resolve(overrides)
    return pr, P, Simulation(pr.build(P))


def test_default_material_is_geometrically_nonlinear():
    pr, P, _ = _plate()
    assert P["material.model"] == "saint_venant_kirchhoff"
    # a linear model would give exactly a tenth of the deflection at a tenth of the speed
    tips = []
    for vf in (0.05, 0.005):
        _, _, sim = _plate(resolution=4, vf=vf)
        sim.run(0.02)
        tips.append(pr.module.tip_y(sim))
    assert abs(tips[0] / tips[1] - 10.0) > 1e-3, tips


def _energy_excess(sim, t_end):
    """The largest ``B(t) / B(0) - 1`` after any step up to ``t_end`` (the clamp holds its
    particles at rest: it does no work, so ``B`` may not rise above its start)."""
    B0 = O.ballistic_energy(sim)
    B = []
    sim.run(t_end, [Callback(lambda s: B.append(O.ballistic_energy(s)), every_steps=1)])
    return max(B) / B0 - 1.0, len(B)


def test_default_cfl_is_energy_stable_at_the_coarsest_resolution():
    # H/4: the closure's dt_scale is 0.745, so the default 0.6 is c_p dt / (h lambda_min) =
    # 0.447 against an edge between 0.55 and 0.5875 (measured with B - W after every step,
    # docs/benchmarks.md "Plate time step"). Measured max excess over B(0): 2.6e-6 (at the
    # start: RK2's start-up transient), below the stability suite's 1e-5
    pr, P, sim = _plate(resolution=4)
    assert P["cfl"] == 0.6
    excess, steps = _energy_excess(sim, 0.05)
    assert steps > 500 and excess <= 1e-5, excess


def test_energy_edge_at_the_coarsest_resolution():
    # the check can fail: just past the measured edge (c_p dt / (h lambda_min) = 0.5875, the
    # closure's dt_scale set to 1) B reaches 6.8 B(0) by 0.03 s; at 0.55 it stays below B(0)
    from solver.benchmarks.stability import plate_cfl_edge

    lo, hi, runs = plate_cfl_edge(4, 0.55, 0.5875, 0.03, iters=0, dt_scale=1.0)
    assert (lo, hi) == (0.55, 0.5875), runs
    assert runs[0]["max_energy_excess"] <= 1e-5 and runs[1]["max_energy_excess"] > 1.0, runs


@pytest.mark.slow
def test_default_cfl_is_energy_stable_at_the_tightest_resolution():
    # H/20 had the smallest margin when the closure's solve stalled there (dt_scale = 1):
    # edge between CFL 0.70 and 0.7375 (RK2), default 0.6; it is now closed (dt_scale
    # 0.8355, shorter steps) and the default integrator is Verlet (edge 0.74-0.76, unclosed). About 2000 steps of
    # 5000 particles (58 s under load 12). Measured max excess 7.1e-8 over 0.3 s (26 693 steps)
    pr, P, sim = _plate(resolution=20)
    assert P["cfl"] == 0.6
    excess, steps = _energy_excess(sim, 0.03)
    assert steps > 1000 and excess <= 1e-5, excess
