"""Crack faces as free surfaces (issue 13 item 3): the mode I prescribed-speed crack's two
faces alike, traction-free, without an odd–even oscillation normal to them
(`solver.benchmarks.fracture.face_measure`; docs/benchmarks.md, "Crack faces")."""

import math

import numpy as np
import pytest

from solver.benchmarks.fracture import crack_face_case, face_measure


def _check(f):
    assert f["rows_upper"] == pytest.approx(0.5) and f["rows_lower"] == pytest.approx(0.5)
    # mirror images to round-off (before: 0.13 of the pre-stress, one face a row deeper)
    assert f["symmetry"] < 1e-9 and f["symmetry_vy"] < 1e-9
    for side in ("upper", "lower"):
        assert f[f"traction_{side}"] < 0.03  # before: 0.13 on the upper face
        assert f[f"odd_even_{side}"] < 0.02  # before: 0.107 on the upper face
        assert abs(f[f"traction_row1_{side}"]) < 0.01


def test_mode_one_crack_faces_are_alike_and_traction_free_coarse():
    """dx = 1 mm: |syy| 1.45 %, odd-even 0.98 %, symmetric to 0 (before: 13.1 %, 10.7 %,
    13.3 %); the wedge stress error 3.8 % (before 6.25 %)."""
    f = crack_face_case(100)
    _check(f)
    assert f["sigma_error"] < 0.05 and f["v_error"] < 0.075


def test_face_measure_sees_an_odd_even_oscillation_and_an_asymmetry():
    """The measure can fail: the same run with a ±5 % odd–even pattern added to σ_yy of the
    upper half's particles near the face is flagged (odd-even, symmetry)."""
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load("prescribed_speed_crack")
    P = pr.resolve({"resolution": 100, "crack_speed": 6000.0, "t_end": 0.07 / 6000.0, "mode": "I",
                    "prestress": 1e6})
    sim = Simulation(pr.build(P))
    sim.run(P["t_end"])
    clean = face_measure(sim, 1e6)
    # a 5 % strain pattern (+, −, +, ...) on the upper face's rows, through F_yy
    y0 = 0.5 * (sim.X[:, 1].min() + sim.X[:, 1].max())
    k = np.rint((sim.X[:, 1] - y0) / sim.ref.dx - 0.5).astype(int)
    up = (k >= 0) & (k < 6)
    E_p = 32e9 * (1 - 0.2) / ((1 + 0.2) * (1 - 0.4))  # λ + 2μ
    sim.F[up, 1, 1] += 0.05e6 / E_p * np.where(k[up] % 2 == 0, 1.0, -1.0)
    bad = face_measure(sim, 1e6)
    assert clean["odd_even_upper"] < 0.02 and bad["odd_even_upper"] > 0.04
    assert bad["odd_even_lower"] == pytest.approx(clean["odd_even_lower"])
    assert bad["symmetry"] > 0.04 and math.isfinite(bad["traction_upper"])


@pytest.mark.slow
def test_mode_one_crack_faces_are_traction_free_at_quarter_millimetre():
    """Done-when of issue 13 item 3 at dx = 0.25 mm: |syy| 1.6 %, odd-even 0.9 %, symmetric
    to 0 (before: 13.6 %, 10.8 %, 13.4 %); wedge stress error 3.1 % (before 3.5 %)."""
    f = crack_face_case(400)
    _check(f)
    assert f["sigma_error"] < 0.035 and f["v_error"] < 0.044


def _line_plate(**fr):
    """A 20 × 10 mm plate (dx = 1 mm, ten rows) under 1e-4 strain across a prescribed crack
    along y = 5 mm, between rows 5 and 6."""
    import math

    from solver import materials as M
    from solver.reference import box_particles
    from solver.scene import Fracture, PrescribedCrack, Scene
    from solver.simulation import Simulation

    X, vol = box_particles([0, 0], [0.02, 0.01], 1e-3, 2)
    F0 = np.broadcast_to(np.eye(3), (len(X), 3, 3)).copy()
    F0[:, 1, 1] += 1e-4
    mat = M.make_material("linear_elastic", density=2450.0, youngs_modulus=32e9, poisson_ratio=0.2)
    pc = PrescribedCrack(start=(0.0, 0.005, 0), direction=(1, 0, 0), speed=6000.0, length=0.012,
                         normal=(0, 1, 0))
    return Simulation(Scene(X, vol, 1e-3, 2, mat, [], initial_F=F0,
                            fracture=Fracture(sigma_max=math.inf, prescribed=pc, **fr)))


def test_prescribed_line_between_rows_cuts_only_the_pairs_across_it_and_keeps_the_state():
    sim = _line_plate()
    F0, p0 = sim.F.copy(), sim.p.copy()
    sim.t = 1.0  # past every arrival: open the whole line at once, no step taken
    from solver.fracture.crack import fracture_step

    fracture_step(sim)
    X = sim.X
    c = np.nonzero(sim.crack)[0]
    assert set(np.round(X[c, 1] * 1e4).astype(int)) == {45, 55}  # both face rows flagged
    assert np.all(X[c, 0] <= 0.012 + 0.5e-3)
    assert np.array_equal(sim.F, F0) and np.array_equal(sim.p, p0)  # no jump state, no kick
    assert np.all(sim.cracks.energies == 0.0)
    cs = sim.cracks
    a, b = cs.owner, sim.ref.nbr
    real = b < sim.n
    ya, yb = X[a[real], 1], X[b[real], 1]
    xa, xb = X[a[real], 0], X[b[real], 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = xa + (0.005 - ya) / (yb - ya) * (xb - xa)  # where the pair crosses y = 5 mm
    # the line particles' shares (x ± 0.75 dx, x = 0.5 … 11.5 mm) cover −0.25 … 12.25 mm
    cross = ((ya - 0.005) * (yb - 0.005) < 0) & (xc >= -0.25e-3) & (xc <= 12.25e-3)
    cut = cs.cut[real].astype(bool)
    assert np.array_equal(cut, cross)


def test_prescribed_crack_with_fracture_energy_needs_the_cohesive_rule_and_owes_its_share():
    from solver.errors import SceneError

    with pytest.raises(SceneError, match="fracture.fracture_energy"):
        _line_plate(fracture_energy=10.0)
    sim = _line_plate(fracture_energy=10.0, cohesive=True)
    sim.t = 1.0
    from solver.fracture.crack import fracture_step

    fracture_step(sim)
    c = np.nonzero(sim.crack)[0]
    # G_f Δx per spacing of the line, half to each face's particle
    assert sim.cracks.debt[c] == pytest.approx(np.full(c.size, 10.0 * 1e-3 / 2))
