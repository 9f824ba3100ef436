"""The Yeoh model (solver/materials/yeoh.py): added through the registry alone.

``W = C1 (Ī1 − 3) + C2 (Ī1 − 3)² + C3 (Ī1 − 3)³ + ½κ(J − 1)²``, ``Ī1 = J^(−2/3) F:F``,
``C1 = μ/2``. Rubber as in test_materials (``ρ0 = 1100, E = 17 MPa, ν = 0.45``), with
coefficients large enough for the C2, C3 terms to matter at the test strains
(|F − I| = 0.1-0.3 gives Ī1 − 3 up to about 0.1) and the filled-rubber ratios of Yeoh
(1993) (C1 = 0.298, C2 = −0.014, C3 = 0.00086 MPa) scaled to this C1.
"""

import math
import time

import numpy as np
import pytest

from solver import presets
from solver.analysis import cube_convergence, observed_orders
from solver.materials import (
    MODELS,
    MaterialError,
    first_piola_py,
    make_material,
    model,
    strain_energy_py,
    volumetric_stress_py,
    wave_speeds,
)
from tests.test_materials import (
    _fd_piola,
    _random_F,
    _rng,
    _rotation,
    assert_linearised_wave_speeds,
)

RHO, E, NU = 1100.0, 17e6, 0.45
MU = E / (2 * (1 + NU))
C1 = MU / 2
#: (C2, C3) in Pa: stiffening, S-shaped (C2 < 0, the strongest allowed is -sqrt(3 C1 C3)),
#: and Yeoh's filled rubber (ratios to C1)
COEFFS = {
    "stiffening": (0.5 * C1, 0.3 * C1),
    "s_shaped": (-0.5 * C1, 0.2 * C1),
    "yeoh_1993": (-0.014 / 0.298 * C1, 0.00086 / 0.298 * C1),
}


def yeoh(c2, c3):
    return make_material("yeoh", RHO, E, NU, yeoh_c2=c2, yeoh_c3=c3)


def test_registered_with_its_facts():
    assert "yeoh" in MODELS
    m = model("yeoh")
    assert m.carries_J and not m.carries_H and not m.small_strain and not m.plastic
    assert [p.name for p in m.params] == ["yeoh_c2", "yeoh_c3"]
    assert all(p.unit == "Pa" and p.help.strip() for p in m.params)


@pytest.mark.parametrize("plane", [False, True], ids=["3d", "plane_strain"])
@pytest.mark.parametrize("case", sorted(COEFFS))
def test_piola_is_energy_gradient(case, plane):
    # the tolerance argument of test_materials.test_piola_is_energy_gradient holds here
    mat = yeoh(*COEFFS[case])
    for F in _random_F(_rng(5), plane=plane):
        P = first_piola_py(mat, F)
        Pfd = _fd_piola(mat, F)
        assert np.linalg.norm(P - Pfd) < 1e-6 * np.linalg.norm(P)


@pytest.mark.parametrize("case", sorted(COEFFS))
def test_mixed_form_with_a_carried_J(case):
    """With the carried ``J ≠ det F``: ``P = ∂W/∂F|_J + Σ_J cof F`` and ``Σ_J = ∂W/∂J|_F``
    (central differences of W in F at fixed J, and in J at fixed F)."""
    mat = yeoh(*COEFFS[case])
    step = 1e-6
    for F in _random_F(_rng(9)):
        J = np.linalg.det(F) * 1.03
        sJ = volumetric_stress_py(mat, F, J=J)
        dWdJ = (strain_energy_py(mat, F, J=J + step) - strain_energy_py(mat, F, J=J - step)) / (2 * step)
        assert sJ == pytest.approx(dWdJ, rel=1e-6)
        dWdF = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                dF = np.zeros((3, 3))
                dF[i, j] = step
                dWdF[i, j] = (strain_energy_py(mat, F + dF, J=J) - strain_energy_py(mat, F - dF, J=J)) / (2 * step)
        H = np.linalg.det(F) * np.linalg.inv(F).T
        P = first_piola_py(mat, F, J=J)
        expected = dWdF + sJ * H
        assert np.linalg.norm(P - expected) < 1e-6 * np.linalg.norm(P)


@pytest.mark.parametrize("case", sorted(COEFFS))
def test_objectivity(case):
    mat = yeoh(*COEFFS[case])
    rng = _rng(13)
    for F in _random_F(rng):
        Q = _rotation(rng)
        P = first_piola_py(mat, F)
        assert np.linalg.norm(first_piola_py(mat, Q @ F) - Q @ P) < 1e-12 * max(np.linalg.norm(P), E)
        assert strain_energy_py(mat, Q @ F) == pytest.approx(strain_energy_py(mat, F), rel=1e-12, abs=1e-6)


@pytest.mark.parametrize("case", sorted(COEFFS))
def test_stress_free_reference_and_wave_speeds(case):
    """At ``F = I``: no stress, no energy, and the speeds of ``E``, ``ν`` whatever C2, C3,
    both declared (`wave_speeds`) and from the acoustic tensor of ``∂P/∂F`` (as in
    test_materials.test_wave_speeds_match_linearised_stress)."""
    mat = yeoh(*COEFFS[case])
    assert np.abs(first_piola_py(mat, np.eye(3))).max() < 1e-8 * E
    assert abs(strain_energy_py(mat, np.eye(3))) < 1e-8 * E
    cp, cs = wave_speeds(mat)
    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    assert cp == pytest.approx(math.sqrt((lam + 2 * MU) / RHO), rel=1e-12)
    assert cs == pytest.approx(math.sqrt(MU / RHO), rel=1e-12)
    assert_linearised_wave_speeds(mat, RHO)


def test_zero_c2_c3_is_neo_hookean():
    nh = make_material("neo_hookean", RHO, E, NU)
    ye = yeoh(0.0, 0.0)
    for F in _random_F(_rng(17)):
        P = first_piola_py(nh, F)
        assert np.linalg.norm(first_piola_py(ye, F) - P) < 1e-13 * np.linalg.norm(P)
        assert strain_energy_py(ye, F) == pytest.approx(strain_energy_py(nh, F), rel=1e-13)


def test_the_higher_terms_act_at_large_strain():
    # uniaxial isochoric stretch 1.5: Ī1 − 3 = 0.583; C2, C3 > 0 stiffen, C2 < 0 softens
    lam_ = 1.5
    F = np.diag([lam_, lam_**-0.5, lam_**-0.5])
    base = first_piola_py(yeoh(0.0, 0.0), F)[0, 0]
    assert first_piola_py(yeoh(*COEFFS["stiffening"]), F)[0, 0] > 1.2 * base
    assert first_piola_py(yeoh(-0.2 * C1, 0.0 + 0.02 * C1), F)[0, 0] < 0.95 * base


@pytest.mark.parametrize("kwargs, name", [
    (dict(yeoh_c3=-1.0), "yeoh_c3"),
    (dict(yeoh_c3=float("nan")), "yeoh_c3"),
    (dict(yeoh_c2=float("inf")), "yeoh_c2"),
    (dict(yeoh_c2=-0.1 * C1), "yeoh_c2"),                   # C2 < 0 needs C3 > C2²/(3 C1)
    (dict(yeoh_c2=-0.5 * C1, yeoh_c3=0.08 * C1), "yeoh_c2"),  # 0.25 > 3 * 0.08
])
def test_validation(kwargs, name):
    with pytest.raises(MaterialError, match=name):
        make_material("yeoh", RHO, E, NU, **kwargs)


def test_every_preset_offers_it():
    for pname in ("low_dispersion_cube", "twisting_column"):
        pr = presets.load(pname)
        assert "yeoh" in pr.params["material.model"].choices
        assert pr.params["material.yeoh_c2"].unit == "Pa"
        P = pr.resolve({"material.model": "yeoh", "material.yeoh_c2": -1e4, "material.yeoh_c3": 1e3})
        mat = presets.material_from(P)
        assert (mat.c2, mat.c3) == (-1e4, 1e3) and mat.c1 == pytest.approx(MU / 2, rel=1e-12)


def test_second_order_on_the_low_dispersion_cube():
    """Velocity and stress errors against the exact (linear) standing mode fall at second
    order between 1/dx = 8 and 16. At the cube's amplitude (strain ~1e-3) Ī1 − 3 ~ 1e-6, so
    the C2, C3 terms change the stress by ~1e-7 relative: the check is of the model running
    through the scheme (carried J, spatial normals, its own Cauchy stress), not of them."""
    c2, c3 = COEFFS["yeoh_1993"]
    t0 = time.perf_counter()
    rows = cube_convergence([4, 8, 16], dim=3, overrides={
        "material.model": "yeoh", "material.yeoh_c2": c2, "material.yeoh_c3": c3})
    wall = time.perf_counter() - t0
    ov = observed_orders([4, 8, 16], [r["velocity"] for r in rows])
    os_ = observed_orders([4, 8, 16], [r["stress"] for r in rows])
    print(f"yeoh cube: velocity orders {ov}, stress orders {os_}, errors "
          f"{[(r['velocity'], r['stress']) for r in rows]}, {wall:.1f} s")
    assert ov[-1] >= 1.8, (ov, rows)
    assert os_[-1] >= 1.8, (os_, rows)
    assert rows[-1]["velocity"] < 0.02 and rows[-1]["stress"] < 0.02
