"""The oscillating plate's defaults: a geometrically nonlinear material (like SPHinXsys's
Saint Venant-Kirchhoff) and a CFL number that is energy-stable over its resolution range."""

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


def test_default_cfl_is_energy_stable_at_the_coarsest_resolution():
    # the margin is smallest at H/4 (stable to between 0.6 and 0.7; the default is 0.5): the
    # ballistic energy never rises above its start by more than the stability suite's 1e-5
    # (the clamp does no work). Measured max rise: 2.9e-7 (cfl 0.3), 4.3e-6 (0.5, at step 2,
    # RK2's start-up transient), 8.1e-6 (0.6); at 0.7 it reaches 1.5 (B0 x 2.5) by t = 0.05 s
    pr, P, sim = _plate(resolution=4)
    assert P["cfl"] == 0.5
    B0 = O.ballistic_energy(sim)
    B = []
    sim.run(0.05, [Callback(lambda s: B.append(O.ballistic_energy(s)), every_steps=1)])
    assert len(B) > 500 and max(B) <= B0 * (1 + 1e-5), (max(B) / B0 - 1)
