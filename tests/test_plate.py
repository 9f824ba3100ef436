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
    # H/4 has the lowest measured edge under Verlet (the default integrator): between CFL 0.75
    # and 0.7625 (closure dt_scale 0.745; B - W after every step, docs/benchmarks.md "Plate
    # CFL under Verlet"); the default 0.69 keeps 8.0 %. Measured max excess over B(0): 0
    # (Verlet's B stays below its start here; RK2 showed a 2.6e-6 start-up transient)
    pr, P, sim = _plate(resolution=4)
    assert P["cfl"] == 0.69 and P["integrator"] == "auto"
    excess, steps = _energy_excess(sim, 0.05)
    assert steps > 500 and excess <= 1e-5, excess


def test_energy_edge_at_the_coarsest_resolution():
    # the check can fail: just past the measured Verlet edge (CFL 0.7625, the closure's own
    # dt_scale) B - W reaches 1.19 B(0) by 0.03 s (0.19 excess); at 0.75 it stays below B(0)
    from solver.benchmarks.stability import plate_cfl_edge

    lo, hi, runs = plate_cfl_edge(4, 0.75, 0.7625, 0.03, iters=0)
    assert (lo, hi) == (0.75, 0.7625), runs
    assert runs[0]["max_energy_excess"] <= 1e-5 and runs[1]["max_energy_excess"] > 0.05, runs


@pytest.mark.slow
def test_default_cfl_is_energy_stable_at_the_finest_measured_resolution():
    # H/40 (closed, dt_scale 0.8345): Verlet edge between CFL 0.77 and 0.78 over 0.03 s, the
    # lowest above H/6; the default 0.69 keeps 10-12 %. The run of the edge measurement: 5410
    # steps of 20 000 particles (about 70 s; the closure's set-up is cached on disk after the
    # first build). Measured max excess 0 (at 0.78 the growth is slow here: 1.7e-5 to 0.16
    # by 0.03 s, depending on the frame times)
    pr, P, sim = _plate(resolution=40)
    assert P["cfl"] == 0.69
    excess, steps = _energy_excess(sim, 0.03)
    assert steps > 5000 and excess <= 1e-5, excess
