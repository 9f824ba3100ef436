"""Return map of the Hencky–von Mises model and the Taylor bar (issue #6 groundwork).

Unit checks of ``solver.materials.plasticity.hencky_return``: elastic trial states are
untouched; a plastic step lands on the updated yield surface; radial return is exact for
proportional loading; the update matches a hand computation for uniaxial strain. Then the
internal variables are committed once per step and the plastic work enters the energy
balance of an impact.
"""

import math

import numpy as np
import pytest

from solver.materials import make_material
from solver.materials.plasticity import hencky_return, jacobi_eig3

MAT = make_material("hencky_von_mises", 8930.0, 117e9, 0.35, yield_stress=0.4e9,
                    hardening_modulus=0.1e9)


def ret(F, Cp=None, ep=0.0, mat=MAT):
    P = np.empty((3, 3))
    Cn = np.empty((3, 3))
    Cp = np.eye(3) if Cp is None else Cp
    e, dg, W = hencky_return(mat, np.asarray(F, float), np.asarray(Cp, float), ep, P, Cn)
    return P, Cn, e, dg, W


def kirchhoff_eq(P, F):
    tau = P @ F.T
    dev = tau - np.trace(tau) / 3 * np.eye(3)
    return math.sqrt(1.5 * np.sum(dev * dev)), tau


def test_jacobi_eigen_decomposition():
    rng = np.random.default_rng(1)
    for A in [np.eye(3), np.diag([2.0, 2.0, 5.0])] + [(lambda M: M + M.T)(rng.standard_normal((3, 3))) for _ in range(5)]:
        w = np.empty(3)
        V = np.empty((3, 3))
        jacobi_eig3(A, w, V)
        assert np.allclose(V @ np.diag(w) @ V.T, A, atol=1e-12)
        assert np.allclose(V.T @ V, np.eye(3), atol=1e-12)


def test_elastic_trial_untouched():
    F = np.eye(3) + 1e-4 * np.array([[1.0, 0.3, 0], [0.1, -0.5, 0.2], [0, 0.1, 0.2]])
    P, Cn, e, dg, _ = ret(F)
    assert dg == 0.0 and e == 0.0
    assert np.allclose(Cn, np.eye(3), atol=1e-14)
    teq, _ = kirchhoff_eq(P, F)
    assert teq < MAT.yield_stress


def test_plastic_step_lands_on_updated_yield_surface():
    F = np.diag([1.05, 0.98, 0.99])
    F[0, 1] = 0.02
    P, Cn, e, dg, _ = ret(F, ep=0.1)
    assert dg > 0
    teq, _ = kirchhoff_eq(P, F)
    assert teq == pytest.approx(MAT.yield_stress + MAT.hardening * e, rel=1e-10)
    assert e == pytest.approx(0.1 + dg)
    # plastic flow is isochoric: det Cp^-1 = 1
    assert np.linalg.det(Cn) == pytest.approx(1.0, rel=1e-10)


def test_radial_return_exact_for_proportional_loading():
    # isochoric proportional path F(s) = diag(e^(s a), e^(s b), e^(-s (a+b))): one big step
    # equals many small steps (linear hardening, fixed flow direction)
    a, b = 0.03, -0.01

    def F(s):
        return np.diag(np.exp([s * a, s * b, -s * (a + b)]))

    P1, C1, e1, _, _ = ret(F(1.0))
    Cp, ep = np.eye(3), 0.0
    for s in np.linspace(0.05, 1.0, 20):
        P, Cp, ep, _, _ = ret(F(s), Cp, ep)
    assert ep == pytest.approx(e1, rel=1e-10)
    assert np.allclose(P, P1, rtol=1e-9, atol=1e-6 * np.abs(P1).max())


def test_uniaxial_strain_matches_hand_computation():
    lam1 = 1.02
    F = np.diag([lam1, 1.0, 1.0])
    mu, kappa, sy, H = MAT.mu, MAT.kappa, MAT.yield_stress, MAT.hardening
    lnl = math.log(lam1)
    teq_trial = 2 * mu * lnl  # sqrt(3/2) |2 mu dev(eps)| for eps = (ln l, 0, 0)
    dg = (teq_trial - sy) / (3 * mu + H)
    teq = teq_trial - 3 * mu * dg
    tau11 = 2.0 / 3.0 * teq + kappa * lnl
    tau22 = -1.0 / 3.0 * teq + kappa * lnl
    P, Cn, e, dgc, W = ret(F)
    assert dgc == pytest.approx(dg, rel=1e-12)
    _, tau = kirchhoff_eq(P, F)
    assert tau[0, 0] == pytest.approx(tau11, rel=1e-10)
    assert tau[1, 1] == pytest.approx(tau22, rel=1e-10)
    assert tau[2, 2] == pytest.approx(tau22, rel=1e-10)
    # elastic energy of the returned state
    eps_e = np.array([lnl - dg, 0.5 * dg, 0.5 * dg])  # N = (1, -1/2, -1/2) for uniaxial
    dev = eps_e - lnl / 3
    assert W == pytest.approx(mu * np.sum(dev**2) + 0.5 * kappa * lnl**2, rel=1e-10)


def test_bad_plastic_parameters_rejected():
    from solver.materials import MaterialError

    with pytest.raises(MaterialError, match="yield_stress"):
        make_material("hencky_von_mises", 8930.0, 117e9, 0.35, yield_stress=-1.0)
    with pytest.raises(MaterialError, match="hardening_modulus"):
        make_material("hencky_von_mises", 8930.0, 117e9, 0.35, yield_stress=1e8, hardening_modulus=-5.0)


def test_taylor_bar_energy_balance_and_commit():
    from solver import observers as O
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load("taylor_bar")
    P = pr.resolve({"resolution": 2, "t_end": 10e-6})
    sim = Simulation(pr.build(P))
    K0 = O.kinetic_energy(sim)
    assert K0 == pytest.approx(0.5 * sim.mass.sum() * 227.0**2, rel=1e-12)
    # quarter model: 1/4 of 239.8 J, up to the staircase section (-6 % at R0/dx = 2, +2 % at 4)
    assert K0 == pytest.approx(239.8 / 4, rel=0.08)
    sim.run(P["t_end"])
    K, W, Wp = O.kinetic_energy(sim), O.strain_energy(sim), sim.plastic_work
    assert sim.eps_p.max() > 0.1  # it has flowed
    assert np.all(sim.eps_p >= 0)
    # committed state: det Cp^-1 = 1 everywhere (isochoric plastic flow)
    assert np.allclose(np.linalg.det(sim.Cp_inv), 1.0, atol=1e-8)
    # energy: nothing created; what is not kinetic, elastic or plastic is numerical dissipation
    assert K + W + Wp <= K0 * (1 + 1e-9)
    assert Wp > 0.1 * K0
    assert sim.wall_reaction(0)[2] >= 0.0  # the wall pushes, never pulls


@pytest.fixture(scope="module")
def taylor_runs():
    """The taylor_bar preset to 80 us at R0/dx = 4 and 6: (final length, impact-face radius,
    peak equivalent plastic strain) each."""
    from solver import presets
    from solver.simulation import Simulation

    pr = presets.load("taylor_bar")
    out = {}
    for res in (4, 6):
        P = pr.resolve({"resolution": res})
        sim = Simulation(pr.build(P))
        sim.run(P["t_end"])
        out[res] = (pr.module.final_length(sim), pr.module.impact_radius(sim), float(sim.eps_p.max()))
    return out


# the literature at 80 us (../shared/reference/benchmarks.md §7, second hand): final length
# about 21.4-21.5 mm, impact-face radius about 7.0-7.1 mm, peak plastic strain about 2.9-3.2
@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="R0/dx = 6 measured: final length 21.91 mm against "
                   "21.4-21.5 mm (1.9 % long; 21.96 mm before the free-face closure)")
def test_taylor_bar_final_length_in_the_literature_band(taylor_runs):
    assert 21.4e-3 <= taylor_runs[6][0] <= 21.5e-3


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="R0/dx = 6 measured: impact-face radius 6.13 mm against "
                   "7.0-7.1 mm (the mushroom is under-resolved at 6 particles per radius; "
                   "6.32 mm before the free-face closure)")
def test_taylor_bar_impact_radius_in_the_literature_band(taylor_runs):
    assert 7.0e-3 <= taylor_runs[6][1] <= 7.1e-3


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="R0/dx = 6 measured: peak plastic strain 2.01 against "
                   "2.9-3.2 (it grows with resolution: 1.39 at R0/dx = 4; 2.12 and 1.58 "
                   "before the free-face closure)")
def test_taylor_bar_peak_plastic_strain_in_the_literature_band(taylor_runs):
    assert 2.9 <= taylor_runs[6][2] <= 3.2


@pytest.mark.slow
def test_taylor_bar_as_measured_and_converging_towards_the_bands(taylor_runs):
    """Regression guard of today's figures (L 21.67 / 21.91 mm, R 5.65 / 6.13 mm, peak
    plastic strain 1.39 / 2.01 at R0/dx = 4 / 6, with the free-face closure of issue 13;
    before it 21.81 / 21.96 mm, 5.99 / 6.32 mm, 1.58 / 2.12), and the direction of
    refinement: radius and peak strain grow towards the literature's bands."""
    (L4, R4, e4), (L6, R6, e6) = taylor_runs[4], taylor_runs[6]
    assert L4 == pytest.approx(21.67e-3, rel=5e-3) and L6 == pytest.approx(21.91e-3, rel=5e-3)
    assert R4 == pytest.approx(5.65e-3, rel=1e-2) and R6 == pytest.approx(6.13e-3, rel=1e-2)
    assert e4 == pytest.approx(1.39, rel=3e-2) and e6 == pytest.approx(2.01, rel=3e-2)
    assert R4 < R6 < 7.0e-3 and e4 < e6 < 2.9
