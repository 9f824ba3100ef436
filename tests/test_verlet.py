"""The Störmer–Verlet step (`solver.integrator.verlet_step`): one gradient and one momentum
pass per step, the shadow energy that decays, the certificate that catches a blow-up, the
refusals, the work of prescribed velocities.

Small scenes only (2 cores): the oscillating plate at H/4 (208 particles) and a 2-D
square. docs/method-decisions.md ("Störmer–Verlet") has the energy argument.
"""

import dataclasses

import numpy as np
import pytest

from solver import observers as O
from solver.errors import NumericalFailure, SceneError
from solver.materials import make_material
from solver.presets import load
from solver.reference import box_particles
from solver.scene import Scene, TimeFunction, Velocity
from solver.session import EnergyCertificate
from solver.simulation import Simulation

PLATE = load("oscillating_plate")


def plate(integrator="verlet", res=4, cfl=0.6, t_end=0.01, stabilisation=None, scale=1.0, **more):
    # upwind scale 1 (the plate's default is 0.25 since session 9) and the spatial normal (its
    # default is the reference normal since session 10): the measurements quoted here, and
    # RK2, which the plate runs only at scale 1. (At scale 1, H/4, the reference normal blows
    # up more slowly: CFL 0.85 is a recorded violation within 0.05 s, not yet a failure;
    # measured 0.9 ends the run.)
    P = PLATE.resolve({"integrator": integrator, "resolution": res, "cfl": cfl, "t_end": t_end,
                       "clamp": "sphinxsys", "stabilisation.scale": scale,
                       "stabilisation.normal": "spatial", **more})
    scene = PLATE.build(P)
    if stabilisation is not None:
        scene.stabilisation = dataclasses.replace(scene.stabilisation, kind=stabilisation)
    return scene


def _fixed_steps(scene, n, T):
    sim = Simulation(scene)
    for _ in range(n):
        sim.step(T / n)
    return sim.x.copy(), sim.v.copy()


def _orders(make, T, n0, levels=3, ref_factor=32):
    """Orders from the max-norm errors of x and v at T for n0·2^k steps against n0·ref_factor
    steps (n0 = 90 over 4 ms is CFL 0.6 at H/4)."""
    xr, vr = _fixed_steps(make(), n0 * ref_factor, T)
    ex, ev = [], []
    for k in range(levels):
        x, v = _fixed_steps(make(), n0 * 2 ** k, T)
        ex.append(np.abs(x - xr).max())
        ev.append(np.abs(v - vr).max())
    return np.log2(np.array(ex[:-1]) / ex[1:]), np.log2(np.array(ev[:-1]) / ev[1:])


def test_one_gradient_and_one_momentum_pass_per_step():
    sim = Simulation(plate())
    calls = {"g": 0, "m": 0}
    g, m = sim.gradient_rates, sim.momentum_rates

    def gw(*a):
        calls["g"] += 1
        return g(*a)

    def mw(*a):
        calls["m"] += 1
        return m(*a)

    sim.gradient_rates, sim.momentum_rates = gw, mw
    sim.step()  # the first step forms G(v^0) too
    assert calls == {"g": 2, "m": 1}
    for _ in range(5):
        sim.step()
    assert calls == {"g": 7, "m": 6}  # then one of each per step (first same as last)
    # a live edit between steps clears the kept gradient: the next step forms it again
    sim.replace_material(sim.material._replace(mu=1.05 * sim.material.mu))
    sim.step()
    assert calls == {"g": 9, "m": 7}


def test_second_order_in_time_without_upwind():
    """The conservative part (stabilisation none): order 2 in x and v at a fixed Δx
    (measured 1.92, 2.00 in x and 1.83, 2.09 in v from CFL 0.6 to 0.15)."""
    ox, ov = _orders(lambda: plate(stabilisation="none", t_end=0.004), 0.004, 90)
    assert ox.min() > 1.75 and ov.min() > 1.75, (ox, ov)
    assert ox[-1] > 1.9 and ov[-1] > 1.9, (ox, ov)


def test_upwind_term_is_first_order_in_time():
    """The upwind force is taken at v^n (what keeps one momentum pass per step and the exact
    energy identity): first order in that term, measured 1.0-1.2 at H/4 (RK2: 2.0). Guards
    the documented figure both ways: it converges, and it is not second order."""
    ox, ov = _orders(lambda: plate(t_end=0.004), 0.004, 90)
    assert 0.8 < ox.min() and ox.max() < 1.6, ox
    assert 0.8 < ov.min() and ov.max() < 1.6, ov


def _shadow(sim, dt):
    k, d = sim.disc.verlet_shadow_terms(sim, dt)
    return O.ballistic_energy(sim) - sim.external_work - k - d


def test_shadow_energy_decays_at_every_step_linear_elastic():
    """Linear elastic plate, upwind on, a constant step: ``Ê = B − k − d`` never rises (the
    exact identity ``Ê^{n+1} − Ê^n = −(Δt/4)(v^n + v^{n+1})ᵀC(v^n + v^{n+1})``), while
    the ballistic energy itself is allowed to oscillate."""
    sim = Simulation(plate(**{"material.model": "linear_elastic"}))
    dt = sim.stable_dt()
    sim.gradient_rates(sim.U, sim.t, sim._dU)
    sim._fsal = (sim.step_count, sim.t, 0.0)
    E = [_shadow(sim, dt)]
    for _ in range(300):
        sim.step(dt)
        E.append(_shadow(sim, dt))
    E = np.array(E)
    rises = np.diff(E) / E[0]
    assert rises.max() <= 1e-13, rises.max()
    assert E[-1] < E[0] * (1 - 1e-6)  # the upwind term dissipates


def test_certificate_passes_at_the_default_and_catches_a_blow_up():
    """CFL 0.6 passes with its margin; beyond the edge (0.79-0.80 at H/10, lower at H/4) the
    shadow energy rises past the allowance within 0.05 s: recorded at CFL 0.8, and at 0.85
    grossly, a `NumericalFailure` from the certificate."""

    def run(cfl, t_end, frames=11):
        sim = Simulation(plate(cfl=cfl, t_end=t_end))
        cert = EnergyCertificate(sim)
        frames = np.linspace(0.0, t_end, frames)

        def frame():
            return {"ballistic_energy": O.ballistic_energy(sim), "external_work": sim.external_work,
                    "dt": sim.dt}

        cert.check(frame(), sim)
        for t in frames[1:]:
            while sim.t < t * (1 - 1e-12):
                sim.step_towards(t)
            cert.check(frame(), sim)
        return cert

    ok = run(0.6, 0.01)
    assert ok.failed_at is None and ok.margin > 0.0, (ok.failed_at, ok.margin)
    # beyond the edge at H/4: the certificate records the violation (measured: a rise of
    # 0.105 of the scale against 0.032 allowed at t = 6 ms) ...
    bad = run(0.8, 0.05, 51)
    assert bad.failed_at is not None and bad.failed_at[1] > bad.failed_at[2], bad.failed_at
    assert bad.status().startswith("complete: energy check failed")
    # ... and a gross rise ends the run (the time step has not collapsed yet)
    with pytest.raises(NumericalFailure, match="shadow energy"):
        run(0.85, 0.05, 51)


def test_refusals_name_the_integrator():
    with pytest.raises(SceneError, match="parameter 'integrator'.*angular_projection"):
        Simulation(plate(angular_projection=True))
    with pytest.raises(SceneError, match="parameter 'integrator'.*carries H or J"):
        Simulation(plate(**{"material.model": "neo_hookean"}))
    scene = plate()
    scene.integrator = "leapfrog"
    with pytest.raises(SceneError, match="'rk2', 'verlet', 'auto' or 'euler'"):
        Simulation(scene)
    assert "verlet" in next(p for p in PLATE.module.PARAMETERS if p.name == "integrator").choices


def test_rigid_translation_work_is_its_kinetic_energy():
    """As tests/test_velocity_work.py for RK2: every particle prescribed ``v_x = V f(t)``
    with a ramp's end and a jump inside steps: ``W_ext = K`` at every step (round-off)."""
    dx = 0.25
    X, vol = box_particles([0.0, 0.0], [1.0, 1.0], dx, 2)
    mat = make_material("linear_elastic", density=1000.0, youngs_modulus=1e6, poisson_ratio=0.3)
    scene = Scene(X, vol, dx, 2, mat, [Velocity(region=lambda X: np.ones(len(X), bool),
                                                value=(2.0, 0.0, 0.0), components=(0,))],
                  angular_projection=False, integrator="verlet")
    dt = Simulation(scene).stable_dt()
    scene.boundaries[0].time = TimeFunction((0.0, 2.9 * dt, 4.3 * dt, 4.3 * dt * (1 + 1e-9)),
                                            (0.0, 1.0, 1.0, 0.5))
    sim = Simulation(scene)
    B, W = [], []
    for _ in range(7):
        sim.step()
        B.append(O.ballistic_energy(sim))
        W.append(sim.external_work)
    K_end = 0.5 * 1000.0 * vol.sum() * 1.0 ** 2
    assert abs(B[-1] - K_end) < 1e-9 * K_end
    assert np.abs(np.array(W) - B).max() < 1e-12 * K_end


def test_plate_agrees_with_rk2():
    """Verlet and RK2 at CFL 0.6 on the H/4 plate over 0.02 s: the tip within 1e-5 of its
    displacement (both integrate the same semi-discretisation; measured 2e-7)."""
    tips = []
    for integ in ("rk2", "verlet"):
        sim = Simulation(plate(integrator=integ, t_end=0.02))
        sim.run(0.02)
        tip = sim.X[:, 0] > 0.2 - sim.ref.dx
        tips.append(float(np.mean(sim.x[tip, 1] - sim.X[tip, 1])))
    assert abs(tips[1] - tips[0]) < 1e-5 * abs(tips[0]), tips


def test_driven_strip_dirichlet_face_keeps_the_balance():
    """The strip driven by a `Velocity` face (a Dirichlet face of the closure, mirror planes
    at its sides) whose ramp ends 0.95 into a step: ``B − W_ext`` stays below zero at every
    step (the faces' traction power at the midpoint, the upwind dissipating), as with RK2
    (tests/test_velocity_work.py): measured −0.32, −0.13, −0.10 of W over the ramp, −0.029
    at step 40 (RK2 −0.41, −0.19, −0.11, −0.033)."""
    from solver.benchmarks.boundary_cases import driven_wave_scene

    scene = driven_wave_scene(20, across=2)
    scene.integrator = "verlet"
    dt = Simulation(scene).stable_dt()
    scene.boundaries[-1].time = TimeFunction.ramp_hold(2.95 * dt)
    sim = Simulation(scene)
    assert sim.boundaries[-1].faces is not None
    rise = []
    for _ in range(40):
        sim.step()
        rise.append((O.ballistic_energy(sim) - sim.external_work) / sim.external_work)
    rise = np.array(rise)
    assert rise.max() <= 0.25 * (sim.cp * dt / sim.ref.h) ** 4, rise.max()
    assert rise[3:].min() > -0.15 and rise[-1] > rise[3], rise


def test_low_dispersion_cube_3d_mirror_ghosts_and_reconstruction():
    """3-D, symmetry and skew-symmetry ghosts, reconstruction on (the unfused gradient with
    its ghost rows): the exact-solution errors over half a shear period equal RK2's within
    2 % (measured at 1/dx = 4: velocity 0.1324 against 0.1340, stress 0.2159 against 0.2171)."""
    from solver.analysis import cube_convergence

    rk2, = cube_convergence((4,), dim=3)
    ver, = cube_convergence((4,), dim=3, overrides={"integrator": "verlet"})
    for key in ("velocity", "stress"):
        assert abs(ver[key] / rk2[key] - 1.0) < 0.02, (key, ver[key], rk2[key])


def test_plate_runs_in_the_workbench_controller_with_live_edits(tmp_path):
    """The workbench steps the plate with Verlet, takes a live material edit (which clears
    the kept gradient) and exports."""
    from app.controller import RunController

    c = RunController("oscillating_plate", {"resolution": 4, "integrator": "verlet"},
                      export_dir=tmp_path).ready(300)
    try:
        c.step(3).result(120)
        assert c.set_param("material.youngs_modulus", 2.2e6)["future"].result(60)["step"] == 3
        c.step(3).result(120)
        out = c.export(vtk=False)
        assert out["frames"] >= 2
    finally:
        c.close()


def test_auto_picks_verlet_where_supported_and_rk2_elsewhere():
    """``integrator = auto`` (the plate's default) runs Verlet on the elastic plate and falls
    back to RK2 for a model Verlet refuses (neo-Hookean carries J), which ``verlet`` itself
    refuses; the certificate and the result set's attributes name the one in use."""
    assert PLATE.resolve({})["integrator"] == "auto"
    sim = Simulation(plate("auto"))
    assert sim.integrator == "verlet"
    assert EnergyCertificate(sim).attributes()["integrator"] == "verlet"
    nh = {"material.model": "neo_hookean"}
    sim = Simulation(plate("auto", **nh))
    assert sim.integrator == "rk2"
    cert = EnergyCertificate(sim)
    assert not cert.shadow and cert.attributes()["integrator"] == "rk2"
    with pytest.raises(SceneError, match="integrator"):
        Simulation(plate("verlet", **nh))
    a, b = Simulation(plate("auto")), Simulation(plate("verlet"))
    for _ in range(20):
        a.step()
        b.step()
    assert np.array_equal(a.U, b.U)
