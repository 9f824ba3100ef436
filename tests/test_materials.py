"""Tests for solver.materials: stress/energy consistency, objectivity, wave speeds, validation.

Rubber throughout: ``ρ0 = 1100, E = 17 MPa, ν = 0.45`` (shared/reference/benchmarks.md).
"""

import math

import numpy as np
import pytest

from solver.materials import (
    MODELS,
    MaterialError,
    first_piola_py,
    make_material,
    strain_energy_py,
    wave_speeds,
)

RHO, E, NU = 1100.0, 17e6, 0.45
FINITE_STRAIN = [m for m in MODELS if m != "linear_elastic"]


def rubber(model):
    return make_material(model, density=RHO, youngs_modulus=E, poisson_ratio=NU)


def _rng(seed=7):
    return np.random.default_rng(seed)


def _random_F(rng, plane=False, n=8):
    """F = I + D with |D| (Frobenius) between 0.1 and 0.3, det F > 0.5."""
    out = []
    while len(out) < n:
        D = rng.standard_normal((3, 3))
        if plane:
            D[2, :] = 0.0
            D[:, 2] = 0.0
        D *= rng.uniform(0.1, 0.3) / np.linalg.norm(D)
        F = np.eye(3) + D
        if np.linalg.det(F) > 0.5:
            out.append(F)
    return out


def _rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1.0
    return q


def _fd_piola(mat, F, step=1e-6):
    """Central difference of W(F, cof F, det F) with respect to each entry of F."""
    P = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            dF = np.zeros((3, 3))
            dF[i, j] = step
            P[i, j] = (strain_energy_py(mat, F + dF) - strain_energy_py(mat, F - dF)) / (2 * step)
    return P


@pytest.mark.parametrize("model", MODELS)
def test_stress_free_reference(model):
    mat = rubber(model)
    P = first_piola_py(mat, np.eye(3))
    # P(I) is a sum of terms of size μ, κ ~ 1e7 Pa that cancel: round-off ~1e7 * 1e-16
    assert np.abs(P).max() < 1e-8 * E
    assert abs(strain_energy_py(mat, np.eye(3))) < 1e-8 * E


@pytest.mark.parametrize("plane", [False, True], ids=["3d", "plane_strain"])
@pytest.mark.parametrize("model", MODELS)
def test_piola_is_energy_gradient(model, plane):
    # Central differences with step 1e-6 on O(1) entries: truncation ~ step² W''' ~ 1e-12 |P|,
    # round-off ~ eps |W| / step ~ 1e-16 * 1e6 / 1e-6 ~ 1e-4 Pa against |P| ~ 1e6 Pa, so a
    # relative tolerance of 1e-6 is 2-4 orders above the noise and far below any real error
    # (a missing term in P is an O(1) relative error). Measured: 0.7e-10 .. 3e-10.
    mat = rubber(model)
    for F in _random_F(_rng(), plane=plane):
        P = first_piola_py(mat, F)
        Pfd = _fd_piola(mat, F)
        assert np.linalg.norm(P - Pfd) < 1e-6 * np.linalg.norm(P)
        if plane:
            # plane strain: no out-of-plane shear stress (σ33 may be non-zero)
            for i, j in ((0, 2), (1, 2), (2, 0), (2, 1)):
                assert abs(P[i, j]) < 1e-9 * np.linalg.norm(P)


@pytest.mark.parametrize("model", FINITE_STRAIN)
def test_objectivity(model):
    # linear elasticity is deliberately excluded: ε = sym(F) − I is not invariant under a
    # superposed rotation (W(QF) ≠ W(F)), it is a small-strain model only.
    mat = rubber(model)
    rng = _rng(11)
    for F in _random_F(rng):
        Q = _rotation(rng)
        P = first_piola_py(mat, F)
        PQ = first_piola_py(mat, Q @ F)
        # round-off on |P| ~ 1e6 Pa made of terms ~ 1e7: 1e-12 relative is a safe bound
        assert np.linalg.norm(PQ - Q @ P) < 1e-12 * max(np.linalg.norm(P), E)
        assert strain_energy_py(mat, Q @ F) == pytest.approx(strain_energy_py(mat, F), rel=1e-12, abs=1e-6)


def test_linear_elastic_is_not_objective():
    # the reason linear elasticity is skipped above: a rigid rotation produces stress
    mat = rubber("linear_elastic")
    c, s = math.cos(0.3), math.sin(0.3)
    Q = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    assert np.abs(first_piola_py(mat, Q)).max() > 1e-3 * E


@pytest.mark.parametrize("model", MODELS)
def test_wave_speeds_rubber(model):
    mat = rubber(model)
    cp, cs = wave_speeds(mat)
    mu = E / (2 * (1 + NU))
    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    assert cp == pytest.approx(math.sqrt((lam + 2 * mu) / RHO), rel=1e-12)
    assert cs == pytest.approx(math.sqrt(mu / RHO), rel=1e-12)
    # benchmarks.md quotes four significant figures: c_s = 73.00 m/s, c_p = 242.1 m/s
    assert cs == pytest.approx(73.00, abs=0.005)
    assert cp == pytest.approx(242.1, abs=0.05)


@pytest.mark.parametrize("model", MODELS)
def test_wave_speeds_match_linearised_stress(model):
    """The declared speeds are those of the model's own elasticity tensor at F = I.

    Acoustic tensor ``Q_ik = C_iJkL N_J N_L`` with ``C = ∂P/∂F`` at ``I`` (central
    differences, exact up to O(step²) for these smooth models): its eigenvalues are
    ``ρ c_s², ρ c_s², ρ c_p²`` for every direction ``N``. 1e-6 relative: the difference is
    O(step²) = 1e-12 relative plus round-off ~1e-16 * 1e7 / 1e-6 Pa against C ~ 1e8 Pa.
    """
    assert_linearised_wave_speeds(rubber(model))


def assert_linearised_wave_speeds(mat, rho=RHO):
    """The acoustic tensor of ``∂P/∂F`` at ``F = I`` (central differences) has the
    eigenvalues ``ρ c_s², ρ c_s², ρ c_p²`` of the declared `wave_speeds` in three directions."""
    cp, cs = wave_speeds(mat)
    step = 1e-6
    C = np.empty((3, 3, 3, 3))
    for k in range(3):
        for L in range(3):
            dF = np.zeros((3, 3))
            dF[k, L] = step
            C[:, :, k, L] = (first_piola_py(mat, np.eye(3) + dF) - first_piola_py(mat, np.eye(3) - dF)) / (2 * step)
    rng = _rng(3)
    for _ in range(3):
        N = rng.standard_normal(3)
        N /= np.linalg.norm(N)
        Qac = np.einsum("iJkL,J,L->ik", C, N, N)
        ev = np.linalg.eigvalsh(0.5 * (Qac + Qac.T))
        np.testing.assert_allclose(ev, rho * np.array([cs**2, cs**2, cp**2]), rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, name, shown",
    [
        (dict(youngs_modulus=0.0), "youngs_modulus", "0.0"),
        (dict(youngs_modulus=-1.0), "youngs_modulus", "-1.0"),
        (dict(poisson_ratio=0.5), "poisson_ratio", "0.5"),
        (dict(poisson_ratio=-1.0), "poisson_ratio", "-1.0"),
        (dict(density=0.0), "density", "0.0"),
        (dict(density=float("nan")), "density", "nan"),
        (dict(youngs_modulus=float("nan")), "youngs_modulus", "nan"),
        (dict(poisson_ratio=float("nan")), "poisson_ratio", "nan"),
        (dict(youngs_modulus=float("inf")), "youngs_modulus", "inf"),
    ],
)
@pytest.mark.parametrize("model", MODELS)
def test_validation_rejects_bad_parameters(model, kwargs, name, shown):
    args = dict(density=RHO, youngs_modulus=E, poisson_ratio=NU)
    args.update(kwargs)
    with pytest.raises(MaterialError) as exc:
        make_material(model, **args)
    msg = str(exc.value)
    assert name in msg
    assert shown in msg


def test_validation_rejects_unknown_model():
    with pytest.raises(MaterialError) as exc:
        make_material("rubbery_goo", density=RHO, youngs_modulus=E, poisson_ratio=NU)
    assert "model" in str(exc.value)
    assert "rubbery_goo" in str(exc.value)


def test_validation_accepts_limits_inside_range():
    # just inside the open interval is allowed, and the moduli are the ones asked for
    from solver.materials import bulk_modulus, shear_modulus

    for nu in (-0.999, 0.499):
        for model in MODELS:
            mat = make_material(model, density=RHO, youngs_modulus=E, poisson_ratio=nu)
            mu, K = shear_modulus(mat), bulk_modulus(mat)
            assert mu == pytest.approx(E / (2 * (1 + nu)), rel=1e-12)
            assert K == pytest.approx(E / (3 * (1 - 2 * nu)), rel=1e-12)
            cp, cs = wave_speeds(mat)
            assert 0 < cs < cp and math.isfinite(cp)
    # and just outside it is refused, naming the parameter
    for nu in (-1.0, 0.5):
        with pytest.raises(MaterialError, match="poisson_ratio"):
            make_material("neo_hookean", density=RHO, youngs_modulus=E, poisson_ratio=nu)
