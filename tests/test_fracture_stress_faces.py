"""Stress-driven cracks with both faces alike (issue 13 item 3): a crack the principal-stress
criterion grows in a mirror-symmetric mode I problem stays mirror-symmetric about the crack
line, and neither face carries a particle in a jump state
(`solver.fracture.crack.insert_between`; `solver.benchmarks.fracture.stress_crack_face_case`;
docs/benchmarks.md, "Stress-driven crack faces")."""

import math

import numpy as np
import pytest

from solver.benchmarks.fracture import (
    line_face_measure,
    mirror_index,
    stress_crack_face_case,
    symmetry_measure,
)


def test_strength_driven_mode_one_crack_stays_mirror_symmetric_and_its_faces_alike():
    """crack_branching at dx = 1 mm, G_f = 0 (the strength governs), 1 MPa step, to 36 us,
    F kept (`compatible=False`): the crack runs 27 mm along the line; stress and velocity
    mirror images to round-off (measured 1.1e-10 of the load; before: 6.3 times the load,
    516 cut pairs without a cut mirror), the two faces' measures equal; nothing released at
    insertion."""
    f = stress_crack_face_case(100, fracture_energy=0.0, t_end=36e-6, frames=6,
                               compatible=False)
    assert f["cracked"] >= 20 and f["face_frames"] >= 1
    assert f["sym_stress"] < 1e-8 and f["sym_v"] < 1e-8
    assert f["sym_cuts"] == 0 and f["sym_flags"] == 0
    for k in ("traction", "shear", "odd_even", "row1"):
        assert f[f"{k}_upper"] == pytest.approx(f[f"{k}_lower"], rel=1e-6, abs=1e-9)
    # measured at dx = 1 mm: |syy| 0.086, odd-even 0.096 of the load (1.2 % of the released
    # critical stress 7.35 MPa); guard against a return of the jump state's +-0.3
    assert f["traction_upper"] < 0.15 and f["odd_even_upper"] < 0.15
    assert f["energies"] == [0.0, 0.0, 0.0]


def test_default_reset_makes_the_stress_driven_faces_traction_free():
    """The default (`COMPATIBLE`: the normal column F N reset at each stress-driven insertion,
    the particles just ahead of the tip spared) at dx = 1 mm, G_f = 0, to 36 us: the faces'
    traction extrapolated to the face 0.004 and the odd-even 0.016 of the load (0.096 and
    0.096 with F kept), both under issue 13's 3 %; still mirror images to round-off, the
    faces alike; the strain energy the reset removes booked as released (> 0)."""
    from solver.fracture import crack

    assert crack.COMPATIBLE and crack.COMPATIBLE_PART == "normal"
    f = stress_crack_face_case(100, fracture_energy=0.0, t_end=36e-6, frames=6)
    assert f["compatible"] == "normal"
    assert f["cracked"] >= 20 and f["face_frames"] >= 1
    assert f["face_upper"] < 0.03 and f["odd_even_upper"] < 0.03
    for k in ("traction", "shear", "odd_even", "row1", "face"):
        assert f[f"{k}_upper"] == pytest.approx(f[f"{k}_lower"], rel=1e-6, abs=1e-9)
    assert f["sym_stress"] < 1e-8 and f["sym_v"] < 1e-8 and f["sym_cuts"] == 0
    assert f["energies"][0] > 0.0 and f["energies"][1] == 0.0 and f["energies"][2] == 0.0


def test_the_presets_cohesive_branching_crack_stays_mirror_symmetric():
    """The preset's own rule (G_f = 3 J/m2, cohesive payments, S_max 7.35 MPa) at dx = 1 mm to
    80 us, through the branching: mirror images to round-off (measured 2.7e-10 of the load);
    the cohesive payments are order-independent (both faces owe half, paid together). The
    default reset of F N (`make_compatible`) books what it removes as released (>= 0)."""
    f = stress_crack_face_case(100, t_end=80e-6, frames=4)
    assert f["cracked"] >= 40
    assert f["sym_stress"] < 1e-8 and f["sym_v"] < 1e-8 and f["sym_cuts"] == 0
    released, dissipated, kinetic = f["energies"]
    assert released >= 0.0 and kinetic == 0.0 and dissipated > 0.0


def test_symmetry_measure_sees_a_broken_mirror():
    """The measure can fail: one particle's velocity and one cut pair off the mirror."""
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load("crack_branching")
    sim = Simulation(pr.build(pr.resolve({"resolution": 40, "t_end": 1e-6})))
    y0 = 0.5 * (sim.X[:, 1].min() + sim.X[:, 1].max())
    m = mirror_index(sim.X, y0, sim.ref.dx)
    assert np.all(m >= 0) and np.all(m[m] == np.arange(sim.n))
    clean = symmetry_measure(sim, y0, 1e6, m)
    assert clean["stress"] == 0.0 and clean["cuts"] == 0
    a = int(np.argmin(np.linalg.norm(sim.X[:, :2] - [0.07, y0 + 0.5 * sim.ref.dx], axis=1)))
    sim.p[a, 1] += 2450.0 * 0.1
    k = sim.ref.indptr[a]
    sim.cracks.cut[k] = 1
    bad = symmetry_measure(sim, y0, 1e6, m)
    assert bad["v"] > 0.1 and bad["cuts"] >= 1
    assert line_face_measure(sim, y0, 0.05, 1e6) is None  # no crack beyond the notch yet


@pytest.mark.slow
@pytest.mark.parametrize("resolution", [200, 400])
def test_strength_driven_mode_one_crack_faces_traction_free_when_refined(resolution):
    """dx = 0.5 / 0.25 mm, G_f = 0, the default reset of F N: mirror images to round-off
    (measured 1.4e-9 / 1.1e-8 of the load); traction extrapolated to the face 0.027 / 0.022
    and odd-even 0.011 / 0.014 of the load, under issue 13's 3 % (F kept: 0.104 / 0.100 and
    0.088 / 0.086)."""
    f = stress_crack_face_case(resolution, fracture_energy=0.0, t_end=36e-6, frames=6)
    assert f["sym_stress"] < 1e-7 and f["sym_v"] < 1e-7 and f["sym_cuts"] == 0
    assert f["face_frames"] >= 3
    assert f["traction_upper"] == pytest.approx(f["traction_lower"], rel=1e-6)
    assert f["face_upper"] < 0.03 and f["odd_even_upper"] < 0.03
    assert math.isfinite(f["row1_upper"]) and abs(f["row1_upper"]) < 0.03


def test_gradual_release_is_off_by_default_and_keeps_the_symmetry_when_on():
    """`CrackState.release` (the cut pairs' weight ramped from 1 to 0 over ``release`` acoustic
    times of dx, `release_step`) is 0 by default: every pair weight stays 1 and the cut mask
    governs. Switched on (release = 2, dx = 1 mm, to 36 us) the crack still runs, the state
    stays a mirror image to round-off, nothing is released or dissipated at insertion, and
    the bookkeeping holds: a slot in release is joined (not cut) at a weight in (0, 1], a cut
    slot has weight 1. Measured (docs/benchmarks.md §6.3): not quieter than the instantaneous
    cut (odd-even 0.17 against 0.086 of the load, guided crack to 60 us), hence off."""
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load("crack_branching")
    sim = Simulation(pr.build(pr.resolve({"resolution": 40, "t_end": 1e-6})))
    assert sim.cracks.release == 0.0 and np.all(sim.cracks.keep == 1.0)
    f = stress_crack_face_case(100, fracture_energy=0.0, t_end=36e-6, frames=6, release=2.0,
                               compatible=False)
    assert f["cracked"] >= 15
    assert f["sym_stress"] < 1e-8 and f["sym_v"] < 1e-8 and f["sym_cuts"] == 0
    assert f["energies"] == [0.0, 0.0, 0.0]


def test_release_step_ramps_a_held_cut_and_then_cuts_it():
    """`release_step` on a held slot: linear weight 1 - s at s = (t - t0)/tau, then cut with
    weight 1 once s >= 1; its particles are marked for the rebuild."""
    from solver import presets
    from solver.fracture.crack import _hold, release_step
    from solver.simulation import Simulation

    pr = presets.load("crack_branching")
    sim = Simulation(pr.build(pr.resolve({"resolution": 40, "t_end": 1e-6})))
    cs = sim.cracks
    cs.release = 2.0
    k = int(np.nonzero(cs.cut == 0)[0][0])
    m = int(cs.mate[k])
    slots = np.array([k, m])
    cs.cut[slots] = 1
    _hold(sim, slots)
    assert np.all(cs.cut[slots] == 0) and np.all(cs.release_t0[slots] == sim.t)
    tau = 2.0 * sim.ref.dx / sim.cp
    t0 = sim.t
    sim.t = t0 + 0.25 * tau
    aff = np.zeros(sim.n, bool)
    assert release_step(sim, aff) == 2
    assert cs.keep[slots] == pytest.approx(0.75, rel=1e-12) and np.all(cs.cut[slots] == 0)
    assert aff[cs.owner[k]] and aff[cs.owner[m]]
    sim.t = t0 + 1.01 * tau
    release_step(sim, aff)
    assert np.all(cs.cut[slots] == 1) and np.all(cs.keep[slots] == 1.0)
    assert np.all(np.isnan(cs.release_t0[slots]))
    assert release_step(sim, np.zeros(sim.n, bool)) == 0


def test_make_compatible_leaves_an_uncut_body_as_it_is():
    """On an uncut body `make_compatible` reproduces F (F advanced with fixed pair vectors is
    the discrete gradient of the positions, method.md section 4): after 30 loaded steps of the
    branching plate at dx = 2.5 mm the reset moves F by round-off only and changes no energy."""
    from solver import presets
    from solver.fracture.crack import make_compatible
    from solver.simulation import Simulation

    pr = presets.load("crack_branching")
    sim = Simulation(pr.build(pr.resolve({"resolution": 40, "t_end": 1e-5})))
    for _ in range(30):
        sim.step_towards(1e-5)
    F0 = sim.F.copy()
    strain = np.abs(F0 - np.eye(3)).max()
    assert strain > 1e-6  # the load has arrived: a test that can fail
    aff = np.ones(sim.n, bool)
    dW = make_compatible(sim, aff)
    assert np.abs(sim.F - F0).max() < 1e-9 * strain + 1e-14
    assert dW <= 0.0 and abs(dW) < 1e-9


def test_full_compatible_reset_quiets_the_stress_driven_faces():
    """With the full reset (`compatible="full"`: all of F of the rebuilt particles reset to
    the gradient of the positions on the new stencil at each insertion, `make_compatible`,
    §6.3's rule) the odd-even oscillation normal to the faces goes too: measured at dx = 1
    mm, 36 us, 0.016 of the load (0.096 with F kept); still mirror images to round-off, the
    strain energy the reset removes booked as released (> 0), none added (each particle's W
    does not rise)."""
    f = stress_crack_face_case(100, fracture_energy=0.0, t_end=36e-6, frames=6,
                               compatible="full")
    assert f["compatible"] == "full"
    assert f["face_frames"] >= 1 and f["cracked"] >= 20
    assert f["odd_even_upper"] < 0.03 and f["odd_even_upper"] == pytest.approx(
        f["odd_even_lower"], rel=1e-6, abs=1e-9)
    assert f["sym_stress"] < 1e-8 and f["sym_cuts"] == 0
    assert f["energies"][0] > 0.0 and f["energies"][1] == 0.0
