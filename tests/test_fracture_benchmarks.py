"""Fracture benchmarks against their references (slow: `make test-slow`, minutes on 2 cores).

The same functions as `solidsph bench fracture` (solver/benchmarks/fracture.py); the
numbers measured with them are in docs/benchmarks.md §6.
"""

import numpy as np
import pytest

from solver.benchmarks.fracture import branching_case, kalthoff_case, mach_case, path_distance

pytestmark = pytest.mark.slow


# The references (../shared/reference/benchmarks.md §9, second hand) give bands ("30-35 us")
# or single figures ("about 10 us", "about 70 deg"); an "about" figure is read as +-20 %
# for times and +-5 deg for angles. Where we do not reach a band the test is a strict xfail
# carrying the measured value, and a regression test with an honest name guards today's
# figure.


def _arms_at_right_edge(c):
    """Separate cracks (single-link clusters, 2.5 dx) with particles within two spacings of
    the right edge (x = 100 mm): the same window as ``edge_us``."""
    from solver.observers import _clusters

    dx = c["dx_mm"] * 1e-3
    X = c["crackX"]
    near = X[X[:, 0] > 0.1 - dx / 2 - 2 * dx]
    return 0 if len(near) == 0 else int(_clusters(near, 2.5 * dx).max()) + 1


@pytest.fixture(scope="module")
def branching():
    fine = branching_case(200)  # the preset's defaults: 1 MPa step, S_max of the slides
    coarse = branching_case(100, sigma_max=1e6)  # G_c rule governing at dx = 1 mm too
    return fine, coarse


@pytest.fixture(scope="module")
def ramp():
    return branching_case(200, loading="ramp")  # the slides' ramp, 1 MPa over 0.515 us


def test_branching_plate_step_within_the_reference_bands(branching):
    """The presets' cohesive rule (docs/benchmarks.md §6.4, dx = 0.5 mm, both faces alike,
    the normal column of F reset at insertion): initiation about 10 us (measured 10), tip
    below c_R (0.48 c_R); and our own energy claims: 93 % of G_f x length dissipated, B + D <= W_ext. (The edge time: see the xfail
    below.)"""
    fine, _ = branching
    assert fine["status"] == "complete"
    assert 8.0 <= fine["initiation_us"] <= 12.0          # reference: about 10 us
    assert fine["branching_us"] is not None
    assert 0.0 < fine["v_max_over_cR"] < 1.0             # reference: below c_R
    assert fine["dissipation_share"] >= 0.8              # G_f x length paid
    assert fine["energy_residual"] <= 1e-6               # B + D_frac <= W_ext


def test_branching_plate_step_branches_in_the_reference_window(branching):
    """Arms from 32 us at dx = 0.5 mm (frames every 2 us; 36 us while the failed particle
    carried the jump state): inside the reference 30-35 us."""
    assert 30.0 <= branching[0]["branching_us"] <= 35.0


@pytest.mark.xfail(strict=True, reason="no arm reaches the right edge by 80 us at dx = 0.5 mm "
                   "(step and ramp): the two mirror-image arms end at x = 93.75 / 92.75 mm "
                   "(92.75 / 91.25 mm with F kept at insertion); the reference: at the right "
                   "edge by 75-80 us (76 us while the failed particle carried the jump state)")
def test_branching_plate_reaches_the_right_edge_in_the_reference_window(branching, ramp):
    for c in (branching[0], ramp):
        assert c["edge_us"] is not None and 75.0 <= c["edge_us"] <= 80.0


def test_branching_plate_step_branching_time_as_measured(branching):
    """Regression guard: arms from 32 us at dx = 0.5 mm, at 28.2 deg each to the line (32.1
    with F kept at insertion)."""
    assert 30.0 <= branching[0]["branching_us"] <= 34.0
    up, down = branching[0]["arm_angles_deg"]
    assert up == pytest.approx(down, abs=0.1) and 27.0 <= up <= 37.0


@pytest.mark.xfail(strict=True, reason="median tip speed 0.316 c_R (step) and 0.302 c_R (ramp) "
                   "measured at dx = 0.5 mm against the phase-field plateaus of 0.5-0.6 c_R")
def test_branching_plate_tip_speed_plateau_in_the_reference_band(branching, ramp):
    for c in (branching[0], ramp):
        assert 0.5 <= c["v_median_over_cR"] <= 0.6


def test_branching_plate_median_tip_speed_as_measured(branching, ramp):
    """Regression guard: median running speed 0.316 c_R (step), 0.302 c_R (ramp) (0.311,
    0.294 with F kept at insertion; 0.352,
    0.364 while the failed particle carried the jump state)."""
    for c in (branching[0], ramp):
        assert 0.25 <= c["v_median_over_cR"] <= 0.36


@pytest.mark.xfail(strict=True, reason="no arm reaches the right edge at dx = 0.5 mm (step "
                   "and ramp: two mirror-image arms end 6-8 mm short (7-9 with F kept), near "
                   "the upper and lower edges), against the references' two arms at the right edge by 75-80 us")
def test_branching_plate_two_arms_reach_the_right_edge(branching, ramp):
    for c in (branching[0], ramp):
        assert _arms_at_right_edge(c) >= 2


def test_branching_plate_under_the_slides_ramp_splits_into_two_arms(ramp):
    """The slides' ramp loading (1 MPa over t0 = 0.515 us), dx = 0.5 mm: the crack splits
    into two arms inside the reference window (arms at 32 us; reference 30-35 us), mirror
    images of each other at 32.2 deg to the line (reference about 30 deg; 30.8 with F kept at
    insertion). Regression guard of what the arms do (not the reference, see the xfails
    above): by 80 us they reach x = 92.75 mm (91.25 with F kept); the cracked particles beyond
    x = 85 mm spread over 32.5 mm in y, symmetric about the line."""
    c = ramp
    assert c["status"] == "complete"
    assert 30.0 <= c["branching_us"] <= 35.0             # reference: 30-35 us
    assert 0.0 < c["v_max_over_cR"] < 1.0                # reference: below c_R
    up, down = c["arm_angles_deg"]
    assert up == pytest.approx(down, abs=0.1) and 25.0 <= up <= 35.0  # reference: about 30
    far = c["crackX"][c["crackX"][:, 0] > 0.085]
    y0 = 0.02
    assert (far[:, 1] > y0 + 5e-3).any() and (far[:, 1] < y0 - 5e-3).any()  # both sides
    assert np.ptp(far[:, 1]) > 0.015
    assert abs((far[:, 1].max() - y0) - (y0 - far[:, 1].min())) < 0.5 * c["dx_mm"] * 1e-3


def test_branching_crack_paths_agree_at_two_resolutions(branching):
    fine, coarse = branching
    assert abs(coarse["initiation_us"] - fine["initiation_us"]) <= 2.0
    # the arms' reach at 80 us: 93.75 and 95.5 mm (92.75 and 92.5 with F kept)
    assert abs(coarse["crackX"][:, 0].max() - fine["crackX"][:, 0].max()) <= 2.0e-3
    d = path_distance(fine["crackX"], coarse["crackX"])
    # branched paths: 0.76 mm measured (1.83 with F kept at insertion; 1.67 mm while the
    # failed particle carried the jump
    # state), within two coarse spacings
    assert d <= 2.0e-3


def test_kalthoff_winkler_crack_angle_and_path_at_two_resolutions():
    a, b = kalthoff_case(100), kalthoff_case(200)
    for c in (a, b):
        assert c["status"] == "complete" and c["cracked"] > 10
        # reference about 70 deg, read as 65-75 (65.3 / 71.5 measured at dx = 1 / 0.5 mm
        # with the normal column of F reset at insertion, 65.6 / 69.6 with F kept, 71.5 /
        # 71.5 with the jump state; the release rule alone gives 78.0-78.6, outside). At
        # dx = 1 mm the margin is small and fragile: restrictions of the reset that leave
        # the faces as they are give 63.8-65.4 (docs/benchmarks.md §6.4)
        assert 65.0 <= c["angle_deg"] <= 75.0
    # the main cracks (from the notch tip) agree: 2.93 mm measured with the normal column of
    # F reset at insertion (1.01 mm with F kept): the guard was 2.5 mm, now 3 coarse spacings
    assert path_distance(a["mainX"], b["mainX"]) <= 3.0e-3


def test_prescribed_crack_mach_fronts():
    m = mach_case(100, speed=3000.0)  # intersonic: the shear front only
    # asin(c_s/V) = 51.0: 54.6 measured (54.1, 53.1 at dx 0.5, 0.25 mm); 52.6 (52.1, 51.6)
    # while the crack's line ran through a particle row given the jump state
    assert abs(m["s_angle_deg"] - m["s_exact_deg"]) <= 4.0
    m = mach_case(100, speed=4500.0)  # supersonic: both fronts
    assert abs(m["p_angle_deg"] - m["p_exact_deg"]) <= 1.0  # asin(c_p/V) = 57.8 (57.5 measured)
    assert m["tip_x_mm"] == pytest.approx(m["tip_x_expected_mm"], abs=1.01 * m["dx_mm"])
    m = mach_case(200, speed=4500.0)
    assert abs(m["s_angle_deg"] - m["s_exact_deg"]) <= 3.0  # 31.2 (29.4 measured)


def test_prescribed_crack_piecewise_constant_states_converge():
    """Supersonic mode II (6000 m/s): the wedge states approach the exact ones as dx falls
    (measured v 3.2 % -> 2.0 %, sigma 3.4 % -> 2.5 % from dx 0.5 to 0.25 mm), and the S and
    P fronts are within 2 deg of asin(c/V)."""
    a, b = mach_case(200, speed=6000.0), mach_case(400, speed=6000.0)
    for m in (a, b):
        assert m["exact_states"] and m["n_min"] >= 50
        assert abs(m["s_angle_deg"] - m["s_exact_deg"]) <= 2.0  # 22.9 (21.3, 21.8 measured)
        assert abs(m["p_angle_deg"] - m["p_exact_deg"]) <= 2.0  # 39.4
    assert b["v_error"] < a["v_error"] and b["sigma_error"] < a["sigma_error"]
    assert b["v_error"] < 0.03 and b["sigma_error"] < 0.04
    m = mach_case(200, speed=6000.0, mode="I")
    assert m["v_error"] < 0.09 and m["sigma_error"] < 0.08  # measured 5.2 %, 4.5 % (dx 0.5)
