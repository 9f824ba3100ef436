"""The oscillating plate's defaults: a geometrically nonlinear material (like SPHinXsys's
Saint Venant-Kirchhoff), an upwind scale and a CFL number that are energy-stable under Verlet
over its resolution range, and the RK2 settings the plate refuses (RK2 needs the full upwind)."""

import pytest

from solver import observers as O
from solver import presets
from solver.params import ParameterError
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


def test_default_runs_the_reference_upwind_normal():
    # the plate departs from the method's spatial normal (docs/method-decisions.md, "The
    # plate's upwind normal"): same edges, period and amplitude, 0.83 of the step's CPU time
    from solver.rhs import ReferenceNormal

    _, P, sim = _plate(resolution=4)
    assert P["stabilisation.normal"] == "reference"
    assert sim.scene.stabilisation.spatial_normal is False
    assert type(sim.disc.normal) is ReferenceNormal


def test_spatial_normal_still_runs_energy_stable_at_the_default_cfl():
    # the method's normal stays a choice: at H/4 its edge is the reference normal's (theta
    # 0.80-0.8125, CFL 1.074-1.090), so the default CFL 0.91 keeps B - W below B(0)
    from solver.rhs import SpatialNormal

    _, P, sim = _plate(resolution=4, **{"stabilisation.normal": "spatial"})
    assert type(sim.disc.normal) is SpatialNormal and P["cfl"] == 0.91
    excess, steps = _energy_excess(sim, 0.05)
    assert steps > 400 and excess <= 1e-5, excess


def _energy_excess(sim, t_end):
    """The largest ``B(t) / B(0) - 1`` after any step up to ``t_end`` (the clamp holds its
    particles at rest: it does no work, so ``B`` may not rise above its start)."""
    B0 = O.ballistic_energy(sim)
    B = []
    sim.run(t_end, [Callback(lambda s: B.append(O.ballistic_energy(s)), every_steps=1)])
    return max(B) / B0 - 1.0, len(B)


def test_default_cfl_is_energy_stable_at_the_coarsest_resolution():
    # H/4 under Verlet at the default upwind scale 0.25: edge between theta = c_p dt/(h
    # lambda_min) 0.80 and 0.8125, CFL 1.074-1.090 with the closure's dt_scale 0.745
    # (docs/benchmarks.md "Fewer steps on the plate"); the default 0.91 keeps 15 %. Measured
    # max excess over B(0): 0
    pr, P, sim = _plate(resolution=4)
    assert P["cfl"] == 0.91 and P["stabilisation.scale"] == 0.25 and P["integrator"] == "auto"
    excess, steps = _energy_excess(sim, 0.05)
    assert steps > 400 and excess <= 1e-5, excess


def test_default_cfl_is_energy_stable_at_the_lowest_edge():
    # H/10 has the lowest edge in CFL numbers at scale 0.25 (with H/20): theta 0.825-0.8375,
    # CFL 0.988-1.003 (dt_scale 0.835); the default 0.91 keeps 7.9-9.2 %. Measured: 0
    pr, P, sim = _plate(resolution=10)
    excess, steps = _energy_excess(sim, 0.03)
    assert steps > 900 and excess <= 1e-5, excess


def test_energy_edge_at_the_lowest_resolution_edge():
    # the check can fail: just past the measured edge at H/10 (theta 0.8375, scale 0.25) B - W
    # rises to 1.038 B(0) within 0.05 s; at 0.825 it stays below B(0) (measured excess 0)
    from solver.benchmarks.stability import theta_edge

    lo, hi, runs = theta_edge("oscillating_plate", 0.825, 0.8375, 0.05, iters=0,
                              overrides={"resolution": 10})
    assert (lo, hi) == (0.825, 0.8375), runs
    assert runs[0]["max_energy_excess"] <= 1e-5 and runs[1]["max_energy_excess"] > 0.01, runs


def test_smaller_upwind_scale_raises_the_edge():
    # the reason for scale 0.25: at scale 1 the H/4 edge is theta 0.5625-0.575, so 0.70 is
    # unstable there (measured excess 283 B(0) within 0.1 s) and stable at 0.25 (excess 0)
    from solver.benchmarks.stability import theta_edge

    for scale, stable in ((1.0, False), (0.25, True)):
        _, _, runs = theta_edge("oscillating_plate", 0.7, 0.7, 0.05, iters=0,
                                overrides={"resolution": 4, "stabilisation.scale": scale})
        assert runs[0]["stable"] is stable, (scale, runs[0])


def test_rk2_takes_its_own_defaults_and_given_verlet_settings_are_refused():
    # RK2 needs the full upwind (at scale 0.25 it is energy-unstable even at CFL 0.54): where
    # the plate steps with RK2 (asked for, or `auto` falling back for a model carrying H or J)
    # the settings not given become RK2's (scale 1, CFL 0.69), and the ones given outside them
    # are refused, naming the parameter and the fix
    pr = presets.load("oscillating_plate")
    verlet = pr.resolve({"resolution": 4})
    assert (verlet["stabilisation.scale"], verlet["cfl"], verlet["stabilisation.normal"]) == \
        (0.25, 0.91, "reference")
    for over in ({"integrator": "rk2"}, {"material.model": "neo_hookean"}):
        P = pr.resolve(dict(over, resolution=4))
        # and the spatial normal: with the reference one RK2's H/4 edge is a bisection step lower
        assert (P["stabilisation.scale"], P["cfl"], P["stabilisation.normal"]) == \
            (1.0, 0.69, "spatial"), over
        assert Simulation(pr.build(P)).integrator == "rk2"
    P = pr.resolve({"integrator": "rk2", "cfl": 0.5, "resolution": 4})
    assert (P["stabilisation.scale"], P["cfl"]) == (1.0, 0.5)  # a given cfl is kept
    P = pr.resolve({"integrator": "rk2", "stabilisation.normal": "reference", "resolution": 4})
    assert P["stabilisation.normal"] == "reference"  # and a given normal (stable at CFL 0.69)
    for over, name in (({"integrator": "rk2", "stabilisation.scale": 0.25}, "stabilisation.scale"),
                       ({"material.model": "neo_hookean", "stabilisation.scale": 0.5}, "stabilisation.scale"),
                       ({"integrator": "rk2", "cfl": 0.91}, "cfl")):
        with pytest.raises(ParameterError) as e:
            pr.build(pr.resolve(dict(over, resolution=4)))
        assert e.value.name == name, e.value
        assert f"parameter '{name}'" in str(e.value) and "--set stabilisation.scale=1 --set cfl=0.69" in str(e.value)
    pr.build(pr.resolve({"resolution": 4, "integrator": "rk2", "stabilisation.scale": 1.0,
                         "cfl": 0.69}))


@pytest.mark.parametrize("over", [
    {}, {"material.model": "linear_elastic"}, {"material.model": "neo_hookean"},
    {"material.model": "mooney_rivlin"},
    {"material.model": "yeoh"}, {"angular_projection": True}, {"integrator": "rk2"},
    {"integrator": "verlet"}])
def test_rk2_reason_matches_the_integrator_the_simulation_picks(over):
    # the preset's own test of "will this run RK2" must agree with
    # solver.simulation.resolve_integrator, or the refusal above checks the wrong runs
    pr = presets.load("oscillating_plate")
    P = pr.resolve(dict(over, resolution=4, **{"stabilisation.scale": 1.0, "cfl": 0.69}))
    sim = Simulation(pr.build(P))
    assert bool(pr.module.rk2_reason(P, sim.material)) == (sim.integrator == "rk2"), sim.integrator


@pytest.mark.slow
def test_default_cfl_is_energy_stable_at_the_finest_measured_resolution():
    # H/40 (closed, dt_scale 0.8345) at scale 0.25: edge between theta 0.835 and 0.86 over
    # 0.03 s, CFL 1.001-1.031; the default 0.91 keeps 9.1-12 %. About 4100 steps of 20 000
    # particles (about 60 s; the closure's set-up is cached on disk after the first build).
    # Measured max excess 0 (at theta 0.76, i.e. CFL 0.9107)
    pr, P, sim = _plate(resolution=40)
    assert P["cfl"] == 0.91
    excess, steps = _energy_excess(sim, 0.03)
    assert steps > 4000 and excess <= 1e-5, excess
