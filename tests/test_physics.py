"""Physics tests of the assembled scheme (solver.scene / solver.simulation / solver.observers).

Patch test, rigid rotation, conservation of linear and angular momentum, the ballistic
energy certificate, the sign of the upwind flux and of the divergence, and stable runs of
the swinging cube and the twisting column at modest resolution. Rubber throughout
(``ρ0 = 1100, E = 17 MPa, ν = 0.45``).

Three solver bugs found while writing these tests (``kind='none'`` did not compile; the
angular-momentum projection removed only the upwind torque; the projection was applied with
mirror planes) were fixed; their tests now pass.

"Central only" below means ``Stabilisation(kind='upwind', scale=0.0)``: the upwind term
multiplied by zero; `test_stabilisation_kind_none` checks it equals ``kind='none'``.
"""

import math

import numba
import numpy as np
import pytest
from energy_bounds import rk2_energy_growth, rk2_step_growth

from solver import observers as O
from solver.materials import first_piola_py, make_material, wave_speeds
from solver.reference import box_particles
from solver.scene import Scene, SkewSymmetry, Stabilisation, Symmetry, Traction, Velocity
from solver.simulation import Callback, Simulation

RUBBER = dict(density=1100.0, youngs_modulus=17e6, poisson_ratio=0.45)
LE = make_material("linear_elastic", **RUBBER)
NH = make_material("neo_hookean", **RUBBER)
MATS = {"linear_elastic": LE, "neo_hookean": NH}
CENTRAL = Stabilisation(kind="upwind", scale=0.0)


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """Run this module's kernels on one thread. These bodies have 64..1331 particles, where
    the prange launch and join costs more than the work: measured 0.85 ms per step of the
    swinging cube on one thread against 6.7 ms (idle machine) to 27 ms (loaded) on two.
    Restored afterwards, so other modules are unaffected."""
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(old)


def box(dim, n, lo=0.0, hi=1.0):
    dx = (hi - lo) / n
    X, V = box_particles([lo] * dim, [hi] * dim, dx, dim)
    return X, V, dx


def faces(dim, lo=0.0, hi=1.0):
    """(point, outward normal) of the 2*dim faces of the box [lo, hi]^dim."""
    out = []
    for i in range(dim):
        for s, v in ((-1.0, lo), (1.0, hi)):
            n = np.zeros(3)
            n[i] = s
            p = np.full(3, 0.5 * (lo + hi))
            p[i] = v
            out.append((p, n))
    return out


def depth(X, dim, lo=0.0, hi=1.0):
    return np.min(np.minimum(X[:, :dim] - lo, hi - X[:, :dim]), axis=1)


def smooth_field(X, seed, amp=1.0):
    """A random smooth vector field (constant + one long-wave product per component)."""
    rng = np.random.default_rng(seed)
    out = np.zeros_like(X)
    for i in range(3):
        c = rng.standard_normal(4)
        out[:, i] = c[0] + c[1] * np.sin(0.5 * np.pi * X[:, 0] + c[2]) * np.cos(
            0.5 * np.pi * X[:, 1] - c[3]) * np.cos(0.5 * X[:, 2] + c[1])
    return amp * out


def mirror_planes(dim):
    """Symmetry planes at X_i = 0 and skew-symmetry planes at X_i = 1 (the cube's faces)."""
    bcs = []
    for i in range(dim):
        e = np.zeros(3)
        e[i] = 1.0
        bcs += [Symmetry(point=np.zeros(3), normal=e), SkewSymmetry(point=e, normal=e)]
    return bcs


# ============================================================================ patch test

E0 = np.array([[1e-3, 2e-4, 3e-4], [-1e-4, -5e-4, 1e-4], [3e-4, 2e-4, 7e-4]])  # small, not symmetric


def _uniform(dim, n, model, tractions):
    X, V, dx = box(dim, n)
    G0 = E0.copy()
    if dim == 2:
        G0[2, :] = 0.0
        G0[:, 2] = 0.0
    F0 = np.eye(3) + G0
    mat = MATS[model]
    P0 = first_piola_py(mat, F0)
    bcs = [Traction(point=p, normal=nrm, value=P0 @ nrm) for p, nrm in faces(dim)] if tractions else []
    sim = Simulation(Scene(X, V, dx, dim, mat, bcs, initial_displacement=lambda X: X @ G0.T,
                           angular_projection=False))
    # u = (F0 − I) X is linear, so the discrete gradient reproduces F0 exactly
    assert np.abs(sim.F - F0).max() < 1e-13
    return sim, P0, np.linalg.norm(P0) / dx


@pytest.mark.parametrize("model", ["linear_elastic", "neo_hookean"])
@pytest.mark.parametrize("dim, n", [(2, 12), (3, 11)])
def test_uniform_stress_internal_force_is_minus_P_A(dim, n, model):
    """The discrete divergence theorem behind the patch test, without the traction plumbing.

    With P uniform, Σ_b (P X_ab − P X_ba) = P Σ_b C_ab = −P A_a, so the free body's rate is
    ``−P A_a / Ω_a`` exactly. Scale ``|P|/dx``; round-off of sums of ~70 terms: measured
    (6.6 .. 8.9)e-13 relative, bound 1e-10. Also the free body is NOT in equilibrium: O(1)
    rates at the boundary (measured 1.24 |P|/dx in 2-D, 1.29 in 3-D).
    """
    sim, P0, scale = _uniform(dim, n, model, tractions=False)
    r = sim.rates()["p"]
    expected = -(sim.ref.A @ P0.T) / sim.volume[:, None]
    assert np.abs(r - expected).max() < 1e-10 * scale
    d = depth(sim.X, dim)
    assert np.linalg.norm(r[d < sim.ref.dx], axis=1).max() > 0.5 * scale
    # the deep interior is in equilibrium even without tractions
    deep = d > 2 * 2.6 * sim.ref.dx
    assert deep.sum() > 0
    assert np.abs(r[deep]).max() < 1e-10 * scale


@pytest.mark.parametrize("model", ["linear_elastic", "neo_hookean"])
@pytest.mark.parametrize("dim, n", [(2, 4), (2, 6), (2, 12), (3, 4), (3, 6), (3, 11)])
def test_patch_test_with_tractions(dim, n, model):
    """Uniform stress P(F0) held by t̄ = P(F0) N̄ on every face: zero rate to round-off.

    Scale ``|P|/dx``, bound 1e-10 (round-off measured 5e-13 .. 9e-13 where it passes). The
    resolutions cover a thick box (1/dx = 11, 12: A_a reaches 4h = 5.2 dx, the band must
    too), a thin one (1/dx = 4: bands of opposite faces overlap, A_a must be counted once)
    and 1/dx = 6 between the two. With the former 2h band (before f5f76f5) 1/dx = 4 failed
    with 0.22 |P|/dx (double loading), 1/dx >= 8 with 2.3e-3 (2-D) / 1.4e-3 (3-D) |P|/dx
    (4th layer unloaded), and 1/dx = 5..7 passed by accident.
    """
    sim, P0, scale = _uniform(dim, n, model, tractions=True)
    assert np.abs(sim.rates()["p"]).max() < 1e-10 * scale


# ============================================================================ rigid rotation


def _rotation_rates(dim, n, mat, omega, stab):
    X, V, dx = box(dim, n)
    c = X.mean(axis=0)
    sim = Simulation(Scene(X, V, dx, dim, mat, initial_velocity=lambda X: np.cross(omega, X - c),
                           stabilisation=stab, angular_projection=False))
    return sim.rates()["p"], mat.rho * np.linalg.norm(omega) * sim.cp  # scale ρ ω c_p ~ |D|/Ω


@pytest.mark.parametrize("dim, n, model, omega", [
    (2, 10, "linear_elastic", (0.0, 0.0, 1.0)),
    (3, 5, "neo_hookean", (0.3, -0.5, 0.8)),
])
def test_rigid_rotation_not_damped_with_reconstruction(dim, n, model, omega):
    # At t = 0 (F = I, P = 0) the central rate is exactly zero; a linear velocity field has an
    # exact corrected gradient, so the reconstructed jumps vanish and the upwind term must
    # too: round-off bound 1e-12 of ρ|ω|c_p (measured 1.7e-16 in 2-D, 2.3e-16 in 3-D).
    mat = MATS[model]
    omega = np.array(omega)
    r_up, scale = _rotation_rates(dim, n, mat, omega, Stabilisation(reconstruction=True))
    r_c, _ = _rotation_rates(dim, n, mat, omega, CENTRAL)
    assert np.abs(r_c).max() == 0.0
    assert np.abs(r_up - r_c).max() < 1e-12 * scale


def test_rigid_rotation_damped_without_reconstruction():
    # first order: ⟦v⟧ = v_b − v_a = ω × (X_b − X_a) ≠ 0, so the upwind term brakes the
    # rotation: measured max rate 0.34 ρ|ω|c_p (dx = 0.1), and it opposes the motion
    omega = np.array([0.0, 0.0, 1.0])
    r_up, scale = _rotation_rates(2, 10, LE, omega, Stabilisation(reconstruction=False))
    X, _, _ = box(2, 10)
    v = np.cross(omega, X - X.mean(axis=0))
    assert np.abs(r_up).max() > 1e-2 * scale
    assert np.einsum("ai,ai->", r_up, v) < 0.0  # dissipates kinetic energy


def test_stabilisation_kind_none():
    omega = np.array([0.0, 0.0, 1.0])
    X, V, dx = box(2, 8)
    u = 1e-4 * smooth_field(X, 3)
    rates = []
    for st in (Stabilisation(kind="none"), CENTRAL):
        sim = Simulation(Scene(X, V, dx, 2, LE, initial_velocity=lambda X: np.cross(omega, X),
                               initial_displacement=u, stabilisation=st, angular_projection=False))
        rates.append(sim.rates()["p"])
    np.testing.assert_allclose(rates[0], rates[1], rtol=0, atol=1e-9 * np.abs(rates[1]).max())


# ============================================================================ momentum


@pytest.fixture(scope="module")
def free_runs():
    """A free 2-D (linear elastic) and 3-D (neo-Hookean) box with a random smooth initial
    velocity, 50 RK2 steps each; per-step ballistic energy and linear momentum recorded."""
    out = {}
    for dim, n, mat in ((2, 12, LE), (3, 6, NH)):
        X, V, dx = box(dim, n)
        sim = Simulation(Scene(X, V, dx, dim, mat, initial_velocity=lambda X: smooth_field(X, 1)))
        B = [O.ballistic_energy(sim)]
        Pm = [O.linear_momentum(sim)]
        pscale = float(np.sum(sim.volume[:, None] * np.abs(sim.p)))
        for _ in range(50):
            sim.step()
            B.append(O.ballistic_energy(sim))
            Pm.append(O.linear_momentum(sim))
        out[dim] = dict(B=np.array(B), P=np.array(Pm), pscale=pscale, sim=sim)
    return out


@pytest.mark.parametrize("dim", [2, 3])
def test_linear_momentum_conserved(free_runs, dim):
    # the pair sums are antisymmetric and the angular projection adds a zero-sum field:
    # round-off only (measured 4e-16 of Σ Ω|p|); bound 1e-13
    run = free_runs[dim]
    drift = np.abs(run["P"] - run["P"][0]).max() / run["pscale"]
    assert drift < 1e-13
    assert np.abs(run["P"][0]).max() > 1e-2 * run["pscale"]  # non-trivial momentum


@pytest.mark.parametrize("dim", [2, 3])
def test_ballistic_energy_non_increasing(free_runs, dim):
    """No step raises the ballistic energy by more than RK2 may on an undamped mode
    (tests/energy_bounds.py: (ω Δt)⁴/4 per step, ω = c_p |k| of the smooth field's long
    wave, |k|² = 2 (π/2)² (+ 1/4 in 3-D): an upper bound, c_s < c_p), plus round-off 1e-13
    (the bound is 1.3e-4 per step in 3-D: it lets no instability through, which the overall
    decrease below also excludes). Measured:
    the energy falls on every step including the first (-9.2e-6 relative in 2-D, -7.0e-5
    in 3-D)."""
    run = free_runs[dim]
    B, sim = run["B"], run["sim"]
    omega = sim.cp * np.sqrt(2 * (0.5 * np.pi) ** 2 + (0.25 if dim == 3 else 0.0))
    d = np.diff(B) / B[0]
    allowed = rk2_step_growth(omega, sim.dt) + 1e-13
    assert allowed < 2e-4
    assert np.all(d <= allowed), (d.max(), np.argmax(d), allowed)
    # upwind dissipation: overall decrease (measured B50/B0 = 0.9987 in 2-D, 0.9953 in 3-D)
    assert B[-1] < (1 - 1e-4) * B[0]
    assert np.all(np.isfinite(sim.U))


def test_energy_undamped_start_first_step():
    """Undamped start (method.md §4): v = 0 with the 2-D low-dispersion shear mode displaced,
    mirror planes, no free surface. Every step, the first included, may rise by at most
    RK2's amplification of that mode, (ω Δt)⁴/4 with ω = √2 (π/2) c_s (the mode's exact
    frequency; tests/energy_bounds.py), plus round-off (measured: the first step already
    falls, by 3.5e-9 B0, and so does every later one)."""
    from solver.materials import wave_speeds

    X, V, dx = box(2, 8)
    k = 0.5 * np.pi
    U0 = 5e-4

    def u0(X):
        s, c = np.sin(k * X), np.cos(k * X)
        return U0 * np.stack([s[:, 0] * c[:, 1], -c[:, 0] * s[:, 1], 0 * X[:, 0]], axis=1)

    sim = Simulation(Scene(X, V, dx, 2, LE, mirror_planes(2), initial_displacement=u0,
                           angular_projection=False))
    B = [O.ballistic_energy(sim)]
    dts = []
    for _ in range(40):
        sim.step()
        dts.append(sim.dt)
        B.append(O.ballistic_energy(sim))
    omega = np.sqrt(2.0) * k * wave_speeds(LE)[1]
    d = (np.asarray(B[1:]) - B[0]) / B[0]
    bound = rk2_energy_growth(omega, dts) + 1e-13
    assert np.all(d <= bound), (d.max(), bound[np.argmax(d - bound)])
    assert np.all(np.diff(B) / B[0] <= rk2_step_growth(omega, max(dts)) + 1e-13)
    assert B[-1] < B[0]


# ============================================================================ angular momentum


@pytest.fixture(scope="module")
def spinning():
    """Spinning rubber cube [-½, ½]³ (neo-Hookean, 6³), v = ω × X about z, ω = 105 rad/s,
    100 steps with and without the angular projection: relative drift of Σ Ω x × p."""
    X, V, dx = box(3, 6, -0.5, 0.5)
    omega = np.array([0.0, 0.0, 105.0])
    out = {}
    for proj in (True, False):
        sim = Simulation(Scene(X, V, dx, 3, NH, initial_velocity=lambda X: np.cross(omega, X),
                               angular_projection=proj))
        L0 = O.angular_momentum(sim)
        P0 = O.linear_momentum(sim)
        for _ in range(100):
            sim.step()
        out[proj] = dict(drift=np.linalg.norm(O.angular_momentum(sim) - L0) / np.linalg.norm(L0),
                         dP=np.abs(O.linear_momentum(sim) - P0).max(),
                         pscale=float(np.sum(V[:, None] * np.abs(sim.p))), t=sim.t)
    return out


def test_spinning_cube_projection_reduces_drift(spinning):
    # measured at t = 0.0248 s (100 steps): drift ~2e-15 with the projection, 1.33e-3
    # without; the required factor is 100
    with_p = spinning[True]["drift"]
    without = spinning[False]["drift"]
    assert without > 100 * with_p, (with_p, without)
    for proj in (True, False):
        assert spinning[proj]["dP"] < 1e-12 * spinning[proj]["pscale"]


def test_spinning_cube_angular_momentum_conserved(spinning):
    assert spinning[True]["drift"] < 1e-10


@pytest.fixture(scope="module")
def spinning_preset():
    """The spinning_cube preset (6³, 105 rad/s, neo-Hookean, projection on) to t = 0.1 s:
    the ballistic energy after every step and the steps taken."""
    from solver import presets

    pr = presets.load("spinning_cube")
    P = pr.resolve({"resolution": 6, "t_end": 0.1})
    sim = Simulation(pr.build(P))
    B, dts = [O.ballistic_energy(sim)], []
    while sim.t < P["t_end"] * (1 - 1e-12):
        sim.step_towards(P["t_end"])
        B.append(O.ballistic_energy(sim))
        dts.append(sim.dt)
    return dict(B=np.array(B), dts=np.array(dts), omega=P["spin_rate"])


@pytest.mark.xfail(strict=True, reason=(
    "known energy violation (docs/benchmarks.md, stability: fast spin): the free spinning "
    "cube's ballistic energy rises 5.6e-06 B0 above its start by step 3 (5.60e-05 before "
    "the free-face closure of issue 13 and its smaller step, dt_scale 0.58) against RK2's bound (ω Δt)⁴/4 per step (1.6e-07 at the step before the closure); with reconstruction nothing "
    "damps a rigid rotation's truncation error"))
def test_spinning_cube_energy_never_rises_above_its_start(spinning_preset):
    r = spinning_preset
    rise = (r["B"][1:] - r["B"][0]) / r["B"][0]
    assert np.all(rise <= rk2_energy_growth(r["omega"], r["dts"]) + 1e-13), rise.max()


def test_spinning_cube_energy_rise_as_measured(spinning_preset):
    """Regression guard of today's figure (not a claim of correctness: see the strict xfail
    above): the rise peaks early at 5.6e-6 B0 (5.6e-5 before the free-face closure,
    solver.boundary.faces, whose stiffer edges lower the step: dt_scale 0.58), then the
    dissipation takes over (B(0.1 s) = 0.965 B0)."""
    r = spinning_preset
    rise = (r["B"] - r["B"][0]) / r["B"][0]
    assert 4e-6 <= rise.max() <= 8e-6, rise.max()
    assert int(np.argmax(rise)) <= 10
    assert 0.95 <= r["B"][-1] / r["B"][0] <= 0.98


# ============================================================================ upwind sign


@pytest.fixture(scope="module")
def strip():
    """A 2 x 0.25 strip, dx = 1/16 (32 x 4 particles)."""
    dx = 1.0 / 16
    X, V = box_particles([0.0, 0.0], [2.0, 0.25], dx, 2)
    return X, V, dx


def _collide(X):
    v = np.zeros_like(X)
    v[:, 0] = np.where(X[:, 0] < 1.0, 1.0, -1.0)
    return v


def test_riemann_strip_upwind_dissipates(strip):
    """Two halves of a 2 x 0.25 strip colliding at ±1 m/s: after 10 steps the upwind scheme
    has less kinetic energy than the central one and its ballistic energy fell, while the
    central one's grew (RK2 on an undamped discontinuity). Measured K/K0: upwind 0.843,
    central 0.859; B/B0: upwind 0.955, central 1.0032."""
    X, V, dx = strip
    res = {}
    for name, st in (("upwind", Stabilisation()), ("central", CENTRAL)):
        sim = Simulation(Scene(X, V, dx, 2, LE, initial_velocity=_collide, stabilisation=st,
                               angular_projection=False))
        K0, B0 = O.kinetic_energy(sim), O.ballistic_energy(sim)
        for _ in range(10):
            sim.step()
        res[name] = (O.kinetic_energy(sim) / K0, O.ballistic_energy(sim) / B0)
    assert res["upwind"][0] < res["central"][0] - 5e-3
    assert res["upwind"][1] < 0.99
    assert res["central"][1] > 1.0  # the central scheme alone is not dissipative


@pytest.mark.parametrize("st", [Stabilisation(reconstruction=False), Stabilisation()],
                         ids=["first_order", "reconstructed"])
def test_riemann_interface_rate_opposes_jump(strip, st):
    # at t = 0 P = 0, so the central rate is zero and the whole rate is the upwind term: the
    # particles next to the interface (v = +1 on the left, −1 on the right) must be pulled
    # towards each other's velocity. Measured (x-rate, Pa/m): first order −3.84e6 / +3.84e6,
    # reconstructed −2.93e6 / +2.93e6. (With limiter=True the rates equal the first-order
    # ones, φ = 0 at the jump; not tested here to save its ~4 s cold compilation.)
    X, V, dx = strip
    sim = Simulation(Scene(X, V, dx, 2, LE, initial_velocity=_collide, stabilisation=st,
                           angular_projection=False))
    r = sim.rates()["p"]
    central = Simulation(Scene(X, V, dx, 2, LE, initial_velocity=_collide, stabilisation=CENTRAL,
                               angular_projection=False)).rates()["p"]
    assert np.abs(central).max() == 0.0
    left = np.isclose(X[:, 0], 1.0 - 0.5 * dx)
    right = np.isclose(X[:, 0], 1.0 + 0.5 * dx)
    scale = LE.rho * sim.cp * 2.0 / dx  # ρ c_p |⟦v⟧| / dx
    assert np.all(r[left, 0] < -0.1 * scale)
    assert np.all(r[right, 0] > 0.1 * scale)
    # far from the interface the field is uniform: no force
    far = np.abs(X[:, 0] - 1.0) > 3 * 2.6 * dx
    assert np.abs(r[far]).max() < 1e-9 * scale


def test_single_pair_upwind_force():
    """One particle b moving in a body at rest, no reconstruction: every neighbour a has
    exactly one non-zero jump, so its rate is the pair term alone,
    ``Ω_a ṗ_a = ½ ρ0 |C_ab| [c_p n⊗n + c_s (I − n⊗n)] (v_b − v_a)``, n = C_ab/|C_ab|,
    which pulls v_a towards v_b; b itself is braked. Exact up to round-off (1e-12)."""
    X, V, dx = box(2, 10)
    b = 44  # an interior particle
    vb = np.array([0.7, -0.4, 0.0])

    def v0(X):
        v = np.zeros_like(X)
        v[b] = vb
        return v

    sim = Simulation(Scene(X, V, dx, 2, LE, initial_velocity=v0,
                           stabilisation=Stabilisation(reconstruction=False), angular_projection=False))
    r = sim.rates()["p"]
    ref = sim.ref
    cp, cs = wave_speeds(LE)
    checked = 0
    for a in range(ref.n):
        sl = slice(ref.indptr[a], ref.indptr[a + 1])
        nb = ref.nbr[sl]
        if a == b or b not in nb:
            continue
        k = ref.indptr[a] + int(np.nonzero(nb == b)[0][0])
        C = ref.Xab[k] - ref.Xba[k]
        n = C / np.linalg.norm(C)
        S = cp * np.outer(n, n) + cs * (np.eye(3) - np.outer(n, n))
        D = 0.5 * LE.rho * np.linalg.norm(C) * S @ vb
        Va = ref.volume[a]  # the free-face closure changes the volumes near the faces
        np.testing.assert_allclose(r[a], D / Va, rtol=1e-12, atol=1e-12 * np.abs(D / Va).max())
        assert r[a] @ vb > 0.0  # pulled towards v_b
        checked += 1
    assert checked > 15
    assert r[b] @ vb < 0.0


# ============================================================================ divergence sign

K_MODE = 0.5 * np.pi
COEF = np.array([1.0, 0.5, -0.25])  # A + B + C ≠ 0: the λ term is exercised too
U_DIV = 1e-4


def _mode(X, dim):
    s, c = np.sin(K_MODE * X), np.cos(K_MODE * X)
    u = np.zeros_like(X)
    for i in range(dim):
        t = COEF[i] * U_DIV * s[:, i]
        for j in range(dim):
            if j != i:
                t = t * c[:, j]
        u[:, i] = t
    return u


def _div_P(X, dim):
    """DIV σ = (λ+μ) ∇(div u) + μ Δu for u = U (A s1 c2 c3, B c1 s2 c3, C c1 c2 s3) (dim
    factors in 2-D): component i is −U k² [(λ+μ) ΣCOEF + dim μ COEF_i] s_i Π_{j≠i} c_j."""
    lam, mu = LE.lam, LE.mu
    s, c = np.sin(K_MODE * X), np.cos(K_MODE * X)
    out = np.zeros_like(X)
    for i in range(dim):
        t = -U_DIV * K_MODE**2 * ((lam + mu) * COEF[:dim].sum() + dim * mu * COEF[i]) * s[:, i]
        for j in range(dim):
            if j != i:
                t = t * c[:, j]
        out[:, i] = t
    return out


def _div_errors(dim, n, planes):
    X, V, dx = box(dim, n)
    sim = Simulation(Scene(X, V, dx, dim, LE, mirror_planes(dim) if planes else [],
                           initial_displacement=lambda X: _mode(X, dim), angular_projection=False))
    r = sim.rates()["p"]  # ρ0 dv/dt ≈ DIV P
    ex = _div_P(X, dim)
    sel = np.ones(len(X), bool) if planes else depth(X, dim) > 2 * 2.6 * dx
    nrm = np.linalg.norm(ex[sel])
    return np.linalg.norm(r[sel] - ex[sel]) / nrm, np.linalg.norm(-r[sel] - ex[sel]) / nrm


@pytest.mark.parametrize("dim, n, planes", [(2, 16, True), (3, 8, True), (2, 24, False)],
                         ids=["2d_mirror", "3d_mirror", "2d_free_interior"])
def test_divergence_sign(dim, n, planes):
    # The mirror box (symmetry at X_i = 0, skew at X_i = 1) has the mode's own boundary
    # conditions, so every particle counts; in the free box only particles deeper than two
    # support radii. Measured relative L2 errors: 2-D mirror 0.0091, 3-D mirror 0.050,
    # free interior 0.0040; with the sign flipped ~1.99. Bound 10 %.
    err, flipped = _div_errors(dim, n, planes)
    assert err < 0.1, err
    assert flipped > 1.8, flipped


def test_divergence_second_order():
    # 2-D mirror box, 1/dx = 8 → 16: measured errors 0.0358 → 0.0091, order 1.98
    e8, _ = _div_errors(2, 8, True)
    e16, _ = _div_errors(2, 16, True)
    assert math.log2(e8 / e16) > 1.8, (e8, e16)


# ============================================================================ benchmark cases


def _run_sampled(sim, t_end, every=10):
    B, W, strain = [], [], []

    def rec(s):
        B.append(O.ballistic_energy(s))
        W.append(s.external_work)
        strain.append(float(np.abs(s.F - np.eye(3)).max()))
        assert np.all(np.isfinite(s.U))

    sim.run(t_end, [Callback(rec, every_steps=every)])
    rec(sim)
    return np.array(B), np.array(W), np.array(strain)


def _swinging_cube(angular_projection):
    cs = wave_speeds(NH)[1]
    k = 0.5 * np.pi
    omega = math.sqrt(3.0) * k * cs  # 198.6 rad/s
    U0 = 0.03  # displacement gradient ~ U0 k |C| ≈ 0.1: measured peak max|F − I| 0.081

    def v0(X):
        s, c = np.sin(k * X), np.cos(k * X)
        phi = np.stack([s[:, 0] * c[:, 1] * c[:, 2], c[:, 0] * s[:, 1] * c[:, 2],
                        -2.0 * c[:, 0] * c[:, 1] * s[:, 2]], axis=1)
        return U0 * omega * phi

    X, V, dx = box(3, 4)
    return Simulation(Scene(X, V, dx, 3, NH, mirror_planes(3), initial_velocity=v0,
                            angular_projection=angular_projection))


def test_swinging_cube_stable():
    """Swinging cube, 1/dx = 4, to t = 0.3 s (~9.5 periods, 756 steps). Angular projection
    off: the mirror planes exert torques, so angular momentum is not an invariant here (and
    the projection destabilises the run, see the next test). Measured: B(0.3)/B0 = 0.0024
    (1/dx = 4 is very dissipative), every 10-step sample falling (largest change -3.1e-5 B0),
    peak max|F − I| 0.081, min J 0.99998 (the mode is isochoric)."""
    sim = _swinging_cube(False)
    B, W, strain = _run_sampled(sim, 0.3)
    assert sim.t == pytest.approx(0.3)
    assert np.all(np.diff(B) <= 1e-12 * B[0]), np.diff(B).max() / B[0]
    assert B[-1] < B[0]
    assert strain.max() > 0.05  # the run really is at large strain
    assert O.min_J(sim) > 0.0


def test_swinging_cube_default_options_stable():
    sim = _swinging_cube(True)
    B, _, _ = _run_sampled(sim, 0.05)
    assert np.all(np.diff(B) <= 1e-12 * B[0]), np.diff(B).max() / B[0]


def test_twisting_column_stable():
    """Twisting column 1 x 1 x 6, 1/dx = 3 (162 particles), base layer fixed, neo-Hookean
    rubber, v0 = ω(Z) × (X − X_axis), ω = 100 sin(πZ/12) rad/s, to t = 0.3 s (683 steps).
    The fixed base does no work (v̄ = 0), so B must not grow. Default options (angular
    projection on, over the free particles). Measured: B(0.3)/B0 = 0.857, every 10-step
    sample falling (largest change -3.1e-4 B0), external work 0, peak max|F − I| 2.04,
    min J 0.95."""
    dx = 1.0 / 3.0
    X, V = box_particles([-0.5, -0.5, 0.0], [0.5, 0.5, 6.0], dx, 3)

    def v0(X):
        w = 100.0 * np.sin(np.pi * X[:, 2] / 12.0)
        return np.stack([-w * X[:, 1], w * X[:, 0], np.zeros(len(X))], axis=1)

    base = Velocity(region=lambda X: X[:, 2] < dx, value=(0.0, 0.0, 0.0))
    sim = Simulation(Scene(X, V, dx, 3, NH, [base], initial_velocity=v0))
    fixed = X[:, 2] < dx
    assert fixed.sum() == 9
    B, W, strain = _run_sampled(sim, 0.3)
    assert sim.t == pytest.approx(0.3)
    assert np.all(W == 0.0)
    assert np.all(np.diff(B) <= 1e-12 * B[0]), np.diff(B).max() / B[0]
    assert B[-1] < B[0]
    # the base is a Dirichlet face (solver.boundary.velocity): the velocity extrapolated to
    # the face, not the layer's, is held (measured at most 1.12 m/s over the run against
    # 45 m/s in the column, 0.26 against 32 m/s at the end; B(0.3)/B0 0.795, 0.678 with the
    # layer imposed)
    nxt = (X[:, 2] > dx) & (X[:, 2] < 2 * dx)
    o1, o2 = (np.lexsort((X[m, 1], X[m, 0])) for m in (fixed, nxt))
    face = 1.5 * sim.v[fixed][o1] - 0.5 * sim.v[nxt][o2]
    assert np.abs(face).max() < 0.02 * np.abs(sim.v).max(), np.abs(face).max()
    assert strain.max() > 1.0  # strongly nonlinear twist
    assert O.min_J(sim) > 0.0
