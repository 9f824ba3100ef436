"""Dynamic fracture (solver/fracture/): Rayleigh speed, jump state, pair cutting, local
rebuild of the corrections, energy at insertion, crack growth, result-set fields."""

import math

import numpy as np
import pytest

from solver import materials as M
from solver import observers as O
from solver.fracture import jump_state, mach_solution, plane_wave_speeds, rayleigh_speed
from solver.kernels import wendland_c2_dr
from solver.reference import box_particles
from solver.scene import Fracture, PrescribedCrack, Scene, Traction
from solver.simulation import SceneError, Simulation

GLASS = dict(density=2450.0, youngs_modulus=32e9, poisson_ratio=0.2)


def _plate(dx=1e-3, W=0.02, Hh=0.01, fracture=None, model="linear_elastic", stress=None, dim=2):
    if dim == 2:
        X, vol = box_particles([0, 0], [W, Hh], dx, 2)
    else:
        X, vol = box_particles([0, 0, 0], [W, Hh, 4 * dx], dx, 3)
    mat = M.make_material(model, **GLASS)
    F0 = None
    if stress is not None:
        F0 = stress
    sc = Scene(X, vol, dx, dim, mat, [], initial_F=F0,
               fracture=fracture if fracture is not None else Fracture(sigma_max=math.inf))
    return Simulation(sc)


def _uniaxial_F(eps_xx=0.0, eps_yy=1e-4, gamma=0.0):
    def F(X):
        out = np.broadcast_to(np.eye(3), (len(X), 3, 3)).copy()
        out[:, 0, 0] += eps_xx
        out[:, 1, 1] += eps_yy
        out[:, 0, 1] += gamma
        return out
    return F


# ----------------------------------------------------------------------------- wave speeds
def test_rayleigh_speed_solves_the_rayleigh_equation():
    cp, cs, cr = plane_wave_speeds(32e9, 0.2, 2450.0, "strain")
    assert cr == pytest.approx(2125.0, abs=3.0)  # benchmarks.md §9 [derived]
    k2 = (cs / cp) ** 2
    x = cr / cs
    resid = (2 - x * x) ** 2 - 4 * math.sqrt(1 - x * x) * math.sqrt(1 - x * x * k2)
    assert abs(resid) < 1e-10
    # Viktorov's approximation (0.862 + 1.14ν)/(1 + ν) is good to about 0.5 %
    assert cr / cs == pytest.approx((0.862 + 1.14 * 0.2) / 1.2, rel=5e-3)
    # plane stress has the smaller c_p and so the smaller c_R
    assert plane_wave_speeds(32e9, 0.2, 2450.0, "stress")[2] < cr
    assert rayleigh_speed(cp, cs) == cr


# ----------------------------------------------------------------------------- jump state
@pytest.mark.parametrize("model", ["linear_elastic", "neo_hookean", "mooney_rivlin",
                                   "saint_venant_kirchhoff"])
@pytest.mark.parametrize("dim", [2, 3])
def test_jump_state_is_traction_free_and_releases_energy(model, dim):
    rng = np.random.default_rng(3)
    mat = M.make_material(model, density=1000.0, youngs_modulus=1e7, poisson_ratio=0.3)
    for _ in range(5):
        F = np.eye(3) + 0.05 * rng.standard_normal((3, 3))
        N = rng.standard_normal(3)
        if dim == 2:
            F[2, :2] = F[:2, 2] = 0.0
            F[2, 2] = 1.0
            N[2] = 0.0
        N /= np.linalg.norm(N)
        Fp = np.empty((3, 3))
        res = jump_state(mat, F, N, dim, Fp)
        P0 = M.first_piola_py(mat, F)
        P1 = M.first_piola_py(mat, Fp)
        assert res < 1e-10
        assert np.linalg.norm(P1 @ N) < 1e-9 * np.linalg.norm(P0 @ N)
        # the jump is rank one along N: (F − F⁺) t = 0 for every t ⊥ N
        t = np.cross(N, [0.3, 0.1, 1.0] if dim == 3 else [0, 0, 1.0])
        assert np.linalg.norm((F - Fp) @ t) < 1e-14
        assert M.strain_energy_py(mat, Fp) <= M.strain_energy_py(mat, F) + 1e-12


# ----------------------------------------------------------------------------- pair cutting
def _expected_cuts(sim, a, N, side, half, P=None):
    """Brute force over every slot: endpoints on opposite sides of the plane through ``P``
    (default ``X_a``), crossing inside the square round ``P``."""
    ref = sim.ref
    Xa = ref.X[a] if P is None else P
    tol = 1e-9 * half
    exp = np.zeros(ref.n_pairs, bool)
    for b in range(sim.n):
        for k in range(ref.indptr[b], ref.indptr[b + 1]):
            c = ref.nbr[k]
            sb = side * N @ (ref.Xall[b] - Xa)
            sc = side * N @ (ref.Xall[c] - Xa)
            if (sb >= -tol) == (sc >= -tol):
                continue
            t = 0.0 if abs(sb) <= tol else (1.0 if abs(sc) <= tol else sb / (sb - sc))
            y = ref.Xall[b] + t * (ref.Xall[c] - ref.Xall[b])
            exp[k] = np.all(np.abs(y[: sim.dim] - Xa[: sim.dim]) <= half + tol)
    return exp


def _mate(sim, a, N, side):
    """Brute force: the nearest particle within the support with ``side N·(X_b − X_a) >
    Δx/4`` (ties: the smaller offset along the plane, then the lower index)."""
    X = sim.X
    r = X - X[a]
    s = side * r @ N
    d2 = np.round(np.sum(r * r, axis=1) / sim.ref.dx**2, 9)
    lat = np.round(np.linalg.norm(r - np.outer(r @ N, N), axis=1) / sim.ref.dx, 9)
    ok = (s > 0.25 * sim.ref.dx) & (d2 <= (2 * sim.ref.h / sim.ref.dx) ** 2)
    cand = np.nonzero(ok)[0]
    return int(min(cand, key=lambda b: (d2[b], lat[b], b)))


@pytest.mark.parametrize("angle,dim", [(0.0, 2), (30.0, 2), (45.0, 2), (73.0, 2), (30.0, 3)])
@pytest.mark.parametrize("rule", ["between", "jump"])
def test_cut_pairs_are_exactly_those_crossing_the_crack_plane(angle, dim, rule):
    """The two-face rule (G_f = 0 or cohesive): the plane midway between the particle and
    its mate across it, the state untouched. The jump rule (G_f > 0 paid by the release
    alone): the plane through the particle, which stays with the side where it has more
    intact neighbours."""
    fr = (Fracture(sigma_max=math.inf) if rule == "between"
          else Fracture(sigma_max=math.inf, fracture_energy=1e-3))
    sim = _plate(dx=1e-3, W=0.012, Hh=0.012, dim=dim, fracture=fr)
    a = int(np.argmin(np.linalg.norm(sim.X - [0.0065, 0.0055, 0.0025 if dim == 3 else 0], axis=1)))
    th = math.radians(angle)
    N = np.array([math.sin(th), math.cos(th), 0.3 if dim == 3 else 0.0])
    N /= np.linalg.norm(N)
    normals = np.zeros((sim.n, 3))
    normals[a] = N
    F0 = sim.F.copy()
    sim.insert_cracks_at([a], normals, forced=True)
    if rule == "between":
        # an unstressed plate: both candidate mates at zero stress, the tie goes to +N
        b = _mate(sim, a, N, 1.0)
        P = 0.5 * (sim.X[a] + sim.X[b])
        exp = _expected_cuts(sim, a, N, -1.0, 0.75 * sim.ref.dx, P)
        assert sim.cracks.face_mate[b] == a and sim.cracks.face_mate[a] == -1
        np.testing.assert_array_equal(sim.F, F0)
        # the two particles are now on opposite faces
        k = sim.ref.indptr[a] + np.searchsorted(sim.ref.nbr[sim.ref.indptr[a]:sim.ref.indptr[a + 1]], b)
        assert sim.cut[k] == 1
    else:
        # a stays with the side where it has more intact neighbours (ties: +N)
        plus = sum(1 for b in sim.ref.nbr[sim.ref.indptr[a]:sim.ref.indptr[a + 1]]
                   if N @ (sim.ref.Xall[b] - sim.X[a]) > 1e-12)
        minus = sum(1 for b in sim.ref.nbr[sim.ref.indptr[a]:sim.ref.indptr[a + 1]]
                    if N @ (sim.ref.Xall[b] - sim.X[a]) < -1e-12)
        side = 1.0 if plus >= minus else -1.0
        exp = _expected_cuts(sim, a, N, side, 0.75 * sim.ref.dx)
    assert exp.sum() > 0
    np.testing.assert_array_equal(sim.cut.astype(bool), exp)
    # symmetric: slot (a, b) is cut iff slot (b, a) is
    m = sim._mate >= 0
    np.testing.assert_array_equal(sim.cut[m], sim.cut[sim._mate[m]])
    assert sim.crack[a] == 1 and sim.crack.sum() == 1


def test_precrack_cuts_exactly_the_pairs_crossing_the_segment():
    p0, p1 = np.array([-1e-3, 5e-3]), np.array([8e-3, 5e-3])
    sim = _plate(dx=1e-3, fracture=Fracture(sigma_max=math.inf, precracks=[(p0, p1)]))
    ref = sim.ref
    exp = np.zeros(ref.n_pairs, bool)
    for a in range(sim.n):
        for k in range(ref.indptr[a], ref.indptr[a + 1]):
            A, B = ref.Xall[a, :2], ref.Xall[ref.nbr[k], :2]
            if (A[1] - 5e-3) * (B[1] - 5e-3) < 0:
                x = A[0] + (5e-3 - A[1]) / (B[1] - A[1]) * (B[0] - A[0])
                exp[k] = p0[0] <= x <= p1[0]
    assert exp.sum() > 0
    np.testing.assert_array_equal(sim.cut.astype(bool), exp)
    assert sim.crack.sum() == 0  # a notch flags no particle


def _full_rebuild(sim):
    """L, pair vectors and area vectors of every particle from scratch with the cut mask."""
    ref = sim.ref
    n, d, h = sim.n, sim.dim, ref.h
    L = np.zeros((n, 3, 3))
    owners = np.repeat(np.arange(n), np.diff(ref.indptr[: n + 1]))
    lost = np.zeros(n, bool)  # only these are rebuilt, with the eigenvalue floor
    lost[owners[sim.cut[: len(owners)].astype(bool)]] = True
    for a in range(n):
        m = np.zeros((3, 3))
        for k in range(ref.indptr[a], ref.indptr[a + 1]):
            if sim.cut[k]:
                continue
            b = ref.nbr[k]
            dd = ref.Xall[b] - ref.Xall[a]
            r = np.linalg.norm(dd)
            m += np.outer(-ref.vol_all[b] * wendland_c2_dr(r, h, d) / r * dd, dd)
        if d == 2:
            m[2, :] = m[:, 2] = 0.0
            m[2, 2] = 1.0
        w, V = np.linalg.eigh(m)
        if lost[a] and 0.1 < w.min() < 0.3:  # the eigenvalue floor of a rebuilt stencil
            m = V @ np.diag(np.maximum(w, 0.3)) @ V.T
        L[a] = np.linalg.inv(m) if w.min() > 0.1 else np.zeros((3, 3))
    Xab = np.zeros((ref.n_pairs, 3))
    Xba = np.zeros((ref.n_pairs, 3))
    for a in range(n):
        for k in range(ref.indptr[a], ref.indptr[a + 1]):
            if sim.cut[k]:
                continue
            b = ref.nbr[k]
            dd = ref.Xall[b] - ref.Xall[a]
            r = np.linalg.norm(dd)
            g = -ref.vol_all[a] * ref.vol_all[b] * wendland_c2_dr(r, h, d) / r * dd
            Xab[k] = L[a] @ g
            Xba[k] = -L[b] @ g
    A = -np.add.reduceat(Xab - Xba, ref.indptr[:-1], axis=0)
    return L, Xab, Xba, A


def test_corrections_are_rebuilt_where_needed_and_only_there():
    sim = _plate(dx=1e-3, W=0.014, Hh=0.014)
    ref = sim.ref
    L0, Xab0 = ref.L[: sim.n].copy(), ref.Xab.copy()
    a = int(np.argmin(np.linalg.norm(sim.X - [0.0075, 0.0075, 0], axis=1)))
    normals = np.zeros((sim.n, 3))
    normals[a] = [0.0, 1.0, 0.0]
    sim.insert_cracks_at([a], normals, forced=True)
    L, Xab, Xba, A = _full_rebuild(sim)
    np.testing.assert_allclose(ref.L[: sim.n], L, atol=1e-12)
    np.testing.assert_allclose(ref.Xab, Xab, atol=1e-18)
    np.testing.assert_allclose(ref.Xba, Xba, atol=1e-18)
    np.testing.assert_allclose(ref.A, A, atol=1e-18)
    # only the particles that lost a pair got a new L; every other L is bit-identical
    lost = np.zeros(sim.n, bool)
    owners = np.repeat(np.arange(sim.n), np.diff(ref.indptr))
    lost[owners[sim.cut.astype(bool)]] = True
    changed = np.any(ref.L[: sim.n] != L0, axis=(1, 2))
    assert changed.any()
    assert not np.any(changed & ~lost)
    log = sim.fracture_log[-1]
    assert log[4] < 0.25 * ref.n_pairs  # slots rewritten: a neighbourhood, not the whole set
    untouched = ~np.isin(owners, np.nonzero(lost)[0]) & ~np.isin(ref.nbr, np.nonzero(lost)[0])
    np.testing.assert_array_equal(ref.Xab[untouched], Xab0[untouched])


def test_a_small_fragment_cut_free_gets_no_gradient():
    """Pre-cracks boxing in 2 x 2 particles cut them free: fewer than half a stencil, their
    L is zero (rigid lumps); the particles outside keep invertible corrections."""
    dx = 1e-3
    x0, x1 = 0.004, 0.006  # the box's sides fall between particle rows (cell centres at k+0.5)
    box = [((x0, x0), (x1, x0)), ((x1, x0), (x1, x1)), ((x1, x1), (x0, x1)), ((x0, x1), (x0, x0))]
    sim = _plate(dx=dx, W=0.01, Hh=0.01, fracture=Fracture(sigma_max=math.inf, precracks=box))
    inside = np.all((sim.X[:, :2] > x0) & (sim.X[:, :2] < x1), axis=1)
    assert inside.sum() == 4
    L = sim.ref.L[: sim.n]
    assert np.all(L[inside] == 0.0)
    assert np.all(np.abs(np.linalg.det(L[~inside][:, :2, :2])) > 0)
    # no intact pair joins the fragment to the rest
    ref = sim.ref
    owners = np.repeat(np.arange(sim.n), np.diff(ref.indptr[: sim.n + 1]))
    nb = ref.nbr[: len(owners)]
    real = nb < sim.n
    joins = real & (inside[owners] != inside[np.minimum(nb, sim.n - 1)]) & (sim.cut[: len(owners)] == 0)
    assert not joins.any()


# ----------------------------------------------------------------------------- energy
@pytest.mark.parametrize("G_f", [0.0, 1e-3, 50.0])
def test_energy_is_accounted_for_at_insertion(G_f):
    """G_f = 0 (two-face rule): nothing is touched but the pairs, so nothing is released and
    the ballistic energy is unchanged. G_f > 0 without the cohesive rule (jump rule): the
    release pays min(release, G_f dx), the rest is the face's kinetic energy, the face is
    traction-free."""
    sim = _plate(dx=1e-3, W=0.012, Hh=0.012, stress=_uniaxial_F(1e-4, 3e-4, 5e-5),
                 fracture=Fracture(sigma_max=math.inf, fracture_energy=G_f))
    sim.p[:] = 2450.0 * np.array([0.3, -0.2, 0.0])  # a moving body: the jump sees v·n
    B0, K0 = O.ballistic_energy(sim), O.kinetic_energy(sim)
    F0, p0 = sim.F.copy(), sim.p.copy()
    a = int(np.argmin(np.linalg.norm(sim.X - [0.0065, 0.0065, 0], axis=1)))
    normals = np.zeros((sim.n, 3))
    normals[a] = [0.0, 1.0, 0.0]
    sim.insert_cracks_at([a], normals, forced=True)
    released, diss, kin = sim.fracture_energies
    if G_f == 0.0:
        assert released == diss == kin == 0.0 and sim.cut.sum() > 0
        assert np.array_equal(sim.F, F0) and np.array_equal(sim.p, p0)
        assert O.ballistic_energy(sim) == pytest.approx(B0, rel=1e-14)
        return
    assert released > 0
    assert diss == pytest.approx(min(released, G_f * sim.ref.dx), rel=1e-12)
    assert released == pytest.approx(diss + kin, rel=1e-12)
    assert O.kinetic_energy(sim) - K0 == pytest.approx(kin, rel=1e-9, abs=1e-12 * B0)
    assert B0 - O.ballistic_energy(sim) == pytest.approx(diss, rel=1e-9, abs=1e-12 * B0)
    # the cracked particle's face is traction-free
    P = sim.first_piola()[a]
    assert np.linalg.norm(P @ [0, 1, 0]) < 1e-9 * np.linalg.norm(P)


def test_cohesive_debt_is_paid_from_the_opening_and_only_what_is_owed():
    """Cohesive rule: the insertion (two-face rule: nothing released) owes G_f dx, half on
    each face's particle; each payment keeps the momentum, lowers the kinetic energy by
    exactly what it pays, never reverses an opening and never pays more than owed
    (pay_cohesive_debts)."""
    from solver.fracture import pay_cohesive_debts
    from solver.fracture.crack import pair_graph

    G_f = 50.0
    sim = _plate(dx=1e-3, W=0.012, Hh=0.012, stress=_uniaxial_F(1e-4, 3e-4, 5e-5),
                 fracture=Fracture(sigma_max=math.inf, fracture_energy=G_f, cohesive=True))
    a = int(np.argmin(np.linalg.norm(sim.X - [0.0065, 0.0065, 0], axis=1)))
    normals = np.zeros((sim.n, 3))
    normals[a] = [0.0, 1.0, 0.0]
    sim.insert_cracks_at([a], normals, forced=True)
    released, diss, _ = sim.fracture_energies
    assert released == diss == 0.0
    b = int(np.nonzero(sim.cracks.face_mate == a)[0][0])
    assert sim.crack_debt[a] == sim.crack_debt[b] == pytest.approx(G_f * sim.ref.dx / 2, rel=1e-12)
    assert np.count_nonzero(sim.crack_debt) == 2
    ref = sim.ref
    rho = sim.material.rho
    # the faces open: the rows above the particle move up, those below down, its own row stands
    dy = sim.X[:, 1] - sim.X[a, 1]
    sim.p[:] = 0.0
    sim.p[dy > 0.5 * ref.dx, 1] = rho * 0.4
    sim.p[dy < -0.5 * ref.dx, 1] = -rho * 0.3
    m = rho * ref.volume

    def state():
        v = sim.p / rho
        return (m[:, None] * v).sum(axis=0), 0.5 * float((m * (v**2).sum(axis=1)).sum())

    owed = float(sim.crack_debt[a])
    paid = 0.0
    for cap in (1e3, 1e5, 1e9):  # small, middling and effectively unlimited traction
        P0, K0 = state()
        d0, D0 = float(sim.crack_debt[a]), float(sim.fracture_energies[1])
        pay_cohesive_debts(np.array([a]), pair_graph(sim), sim.cracks.arrays(), sim.F, sim.p,
                           rho, sim.free, sim.n, cap, 1e-7)
        P1, K1 = state()
        step = d0 - float(sim.crack_debt[a])
        np.testing.assert_allclose(P1, P0, atol=1e-12 * np.abs(m).sum())
        assert K0 - K1 == pytest.approx(step, rel=1e-9, abs=1e-15)
        assert float(sim.fracture_energies[1]) - D0 == pytest.approx(step, rel=1e-12, abs=1e-15)
        assert sim.crack_debt[a] >= 0.0
        paid += step
    assert 0 < paid <= owed * (1 + 1e-12)
    # openings slowed, none reversed: every cut pair of a still separates or stands still
    v = sim.p / rho
    for k in range(ref.indptr[a], ref.indptr[a + 1]):
        b = ref.nbr[k]
        if sim.cut[k] and b < sim.n:
            s = np.sign((ref.Xall[b] - ref.Xall[a]) @ sim.crack_normal[a])
            assert s * (v[b, 1] - v[a, 1]) >= -1e-12


def test_cohesive_rule_dissipates_the_fracture_energy():
    """Along a growing crack the release alone pays a small share of G_f x length; with the
    cohesive rule the faces' opening pays the rest (share near 1)."""
    shares = {}
    for coh in (False, True):
        sim, frames = _strip(0.5e-3, 4e6, G_f=3.0, cohesive=coh)
        L = O.crack_length(sim)
        assert L > 5e-3
        shares[coh] = O.fracture_dissipation(sim) / (3.0 * L)
    assert shares[False] < 0.5 and shares[True] > 0.8


# ----------------------------------------------------------------------------- growth
def _strip(dx, sigma, G_f=0.0, t_end=12e-6, cohesive=False):
    W, Hh = 0.04, 0.02
    X, vol = box_particles([0, 0], [W, Hh], dx, 2)
    mat = M.make_material("linear_elastic", **GLASS)
    fr = Fracture(sigma_max=3e6, fracture_energy=G_f, cohesive=cohesive,
                  precracks=[((-dx, Hh / 2), (0.3 * W, Hh / 2))],
                  region=lambda X: np.abs(X[:, 1] - Hh / 2) < Hh / 4)  # away from the loaded edges
    bcs = [Traction(point=(0, Hh, 0), normal=(0, 1, 0), value=(0, sigma, 0), name="top"),
           Traction(point=(0, 0, 0), normal=(0, -1, 0), value=(0, -sigma, 0), name="bottom")]
    sim = Simulation(Scene(X, vol, dx, 2, mat, bcs, fracture=fr))
    frames = []
    sim.run(t_end, [__import__("solver.simulation", fromlist=["Callback"]).Callback(
        fn=lambda s: frames.append(O.frame(s)), times=np.linspace(0, t_end, 7))])
    return sim, frames


def test_mode_one_crack_grows_from_the_notch_along_its_line():
    sim, frames = _strip(1e-3, 1.5e6, G_f=3.0)
    c = np.nonzero(sim.crack)[0]
    assert c.size >= 5
    # it starts at the notch tip and stays on the notch line (within a spacing)
    assert np.all(np.abs(sim.X[c, 1] - 0.01) <= sim.ref.dx)
    assert sim.X[c, 0].min() <= 0.012 + 1.5 * sim.ref.dx
    d = [f["crack_tip_distance"] for f in frames]
    assert d[-1] > d[0] and np.all(np.diff(d) >= 0)
    assert frames[-1]["crack_branches"] == 1
    assert frames[-1]["crack_length"] == pytest.approx(c.size * sim.ref.dx)
    _, _, cR = plane_wave_speeds(32e9, 0.2, 2450.0)
    v = O.tip_speed([f["time"] for f in frames], d)
    assert np.nanmax(v) < 1.2 * cR
    # energy: B + dissipation never exceeds the initial energy plus the external work
    for f in frames:
        assert f["ballistic_energy"] + f["fracture_dissipation"] <= f["external_work"] * (1 + 1e-6) + 1e-12


def test_no_crack_below_the_threshold_and_scenes_without_fracture_carry_nothing():
    sim, frames = _strip(1e-3, 0.2e6, t_end=4e-6)
    assert sim.crack.sum() == 0
    X, vol = box_particles([0, 0], [0.01, 0.01], 1e-3, 2)
    plain = Simulation(Scene(X, vol, 1e-3, 2, M.make_material("linear_elastic", **GLASS)))
    assert plain.fracture is None and not hasattr(plain, "crack")
    fr = O.frame(plain)
    assert "crack" not in fr and "crack_length" not in fr


def test_prescribed_speed_crack_advances_at_its_speed():
    dx = 1e-3
    V = 1500.0
    fr = Fracture(sigma_max=math.inf, prescribed=PrescribedCrack(
        start=(0.0, 0.0105, 0), direction=(1, 0, 0), speed=V, length=0.03, normal=(0, 1, 0)))
    sim = _plate(dx=dx, W=0.04, Hh=0.02, stress=_uniaxial_F(0, 1e-4), fracture=fr)
    sim.run(10e-6)
    c = np.nonzero(sim.crack)[0]
    # one row, from x = 0 to V t (within a spacing)
    assert np.all(np.abs(sim.X[c, 1] - 0.0105) < 0.5 * dx + 1e-12)
    assert sim.X[c, 0].max() == pytest.approx(V * 10e-6, abs=1.01 * dx)
    assert np.all(sim.crack_time[c] <= sim.X[c, 0] / V + 2 * sim.dt)


def _lame():
    E, nu, rho = GLASS["youngs_modulus"], GLASS["poisson_ratio"], GLASS["density"]
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu)), rho


@pytest.mark.parametrize("mode", ["I", "II"])
@pytest.mark.parametrize("V", [4000.0, 6000.0, 12000.0])
def test_mach_solution_satisfies_the_jump_conditions(mode, V):
    lam, mu, rho = _lame()
    cp, cs = math.sqrt((lam + 2 * mu) / rho), math.sqrt(mu / rho)
    tau = 5e6
    S0 = np.array([[0, tau], [tau, 0]]) if mode == "II" else np.array([[0, 0], [0, tau]])
    for side in (1, -1):
        sol = mach_solution(lam, mu, rho, V, S0, side)
        names = [r[0] for r in sol["regions"]]
        assert names == ["I", "II", "III"]
        fronts = [(cp, sol["n_p"]), (cs, sol["n_s"])]
        for (c, n), (_, va, Sa), (_, vb, Sb) in zip(fronts, sol["regions"][:-1], sol["regions"][1:],
                                                        strict=True):
            dv, dS = vb - va, Sb - Sa
            assert np.allclose(rho * c * dv, -dS @ n, atol=1e-9 * tau)  # momentum
            dG = -np.outer(dv, n) / c  # compatibility, then the stress it carries
            assert np.allclose(lam * np.trace(dG) * np.eye(2) + mu * (dG + dG.T), dS,
                               atol=1e-9 * tau)
            assert math.isclose(V * n[0], c, rel_tol=1e-12)  # the front moves with the tip
        v3, S3 = sol["regions"][-1][1:]
        assert np.allclose(S3 @ [0, 1], 0, atol=1e-9 * tau)  # traction-free faces
        assert np.linalg.norm(v3) > 0


def test_mach_solution_reproduces_the_slides_mode_II_state():
    lam, mu, rho = _lame()
    cp, cs = math.sqrt((lam + 2 * mu) / rho), math.sqrt(mu / rho)
    V = cs / math.sin(math.acos(cp / (2 * cs)))  # alpha_p = 2 alpha_s
    tau = 1e6
    sol = mach_solution(lam, mu, rho, V, [[0, tau], [tau, 0]])
    assert math.isclose(sol["alpha_p"], 2 * sol["alpha_s"], rel_tol=1e-12)
    v3, S3 = sol["regions"][-1][1:]
    v_slide = tau * (lam + 2 * mu) / (rho * cp * lam)
    s_slide = 2 * tau * (lam + mu) / lam * math.sqrt((2 * mu - lam) / (2 * mu + lam))
    # the slides give +- (the two halves); this half's sign follows from the pre-stress sign
    assert np.allclose(np.abs(v3), [v_slide, 0], atol=1e-12 * v_slide)
    assert np.allclose(np.abs(S3), [[s_slide, 0], [0, 0]], atol=1e-9 * tau)


def test_mach_solution_intersonic_exists_only_for_mode_I_at_sqrt2_cs():
    lam, mu, rho = _lame()
    cs = math.sqrt(mu / rho)
    tau = 1e6
    assert mach_solution(lam, mu, rho, 0.9 * cs, [[0, 0], [0, tau]]) is None
    for V in (1.2 * cs, math.sqrt(2) * cs, 1.6 * cs):
        assert mach_solution(lam, mu, rho, V, [[0, tau], [tau, 0]]) is None  # mode II: none
    assert mach_solution(lam, mu, rho, 1.2 * cs, [[0, 0], [0, tau]]) is None
    sol = mach_solution(lam, mu, rho, math.sqrt(2) * cs, [[0, 0], [0, tau]])
    assert [r[0] for r in sol["regions"]] == ["I", "III"] and sol["n_p"] is None
    v3, S3 = sol["regions"][-1][1:]
    assert np.allclose(S3, [[tau, 0], [0, 0]], atol=1e-9 * tau)  # sigma_yy moved to sigma_xx


def test_prescribed_supersonic_crack_reaches_the_exact_wedge_states():
    """Mode II at 6000 m/s, dx = 1 mm: the mean states of the four wedges (II and III on each
    side) within 8 % (velocity) and 10 % (stress) of the jump conditions' exact states
    (measured 6.3 % and 7.0 %; 2.0 % and 2.5 % at dx = 0.25 mm, docs/benchmarks.md §6)."""
    from solver import presets
    from solver.observers import mach_states

    pr = presets.load("prescribed_speed_crack")
    P = pr.resolve({"resolution": 100, "crack_speed": 6000.0, "t_end": 0.07 / 6000.0})
    sim = Simulation(pr.build(P))
    sim.run(P["t_end"])
    tau = P["prestress"]
    st = mach_states(sim, [[0, tau], [tau, 0]])
    assert [r["name"] for r in st["regions"]] == ["II+", "III+", "II-", "III-"]
    assert min(r["n"] for r in st["regions"]) >= 5
    assert st["v_error"] < 0.08 and st["sigma_error"] < 0.10
    # and the probes the preset records say the same
    assert sim.scene.probes["mach_v_error"](sim) == pytest.approx(st["v_error"])


def test_fracture_input_errors_name_the_parameter():
    with pytest.raises(SceneError, match="fracture.sigma_max"):
        _plate(fracture=Fracture(sigma_max=-1.0))
    with pytest.raises(SceneError, match="fracture.fracture_energy"):
        _plate(fracture=Fracture(sigma_max=1e6, fracture_energy=-2.0))
    with pytest.raises(SceneError, match="fracture.precracks"):
        _plate(fracture=Fracture(sigma_max=1e6, precracks=[((0, 0), (0, 0))]))
    with pytest.raises(SceneError, match="plasticity"):
        X, vol = box_particles([0, 0], [0.01, 0.01], 1e-3, 2)
        mat = M.make_material("hencky_von_mises", yield_stress=1e6, **GLASS)
        Simulation(Scene(X, vol, 1e-3, 2, mat, fracture=Fracture(sigma_max=1e6)))


def test_cli_run_writes_the_crack_fields_to_netcdf_and_paraview(tmp_path):
    import pyvista as pv
    import xarray as xr

    from solver.cli import run_cli

    out, vtk = tmp_path / "cb.nc", tmp_path / "vtk"
    sets = ["resolution=40", "t_end=4e-5", "frames=3", "traction=3e6"]
    assert run_cli(["run", "crack_branching", *[x for s in sets for x in ("--set", s)],
                    "--out", str(out), "--vtk", str(vtk), "--quiet"]) == 0
    with xr.open_dataset(out) as ds:
        assert ds.attrs["status"] == "complete"
        assert ds["crack"].dtype == np.int8 and ds["crack"].dims == ("time", "particle")
        n = int(ds["crack"].isel(time=-1).sum())
        assert n > 0 and int(ds["crack"].isel(time=0).sum()) == 0
        assert float(ds["crack_length"][-1]) == pytest.approx(n * 0.1 / 40)
        assert ds["crack_tip"].dims == ("time", "component")
        assert ds["fracture_dissipation"].attrs["units"] == "J m-1"
        assert np.all(np.diff(ds["crack_tip_distance"].values) >= 0)
    last = pv.read(sorted(vtk.glob("*.vtp"))[-1])
    assert int(last.point_data["crack"].sum()) == n
    assert "crack_length" in last.field_data


def _crosses(A, B, p0, p1):
    """Brute force: does the pair segment A-B properly cross the segment p0-p1 (2-D)?"""
    e = p1 - p0
    sa = e[0] * (A[1] - p0[1]) - e[1] * (A[0] - p0[0])
    sb = e[0] * (B[1] - p0[1]) - e[1] * (B[0] - p0[0])
    if (sa >= 0) == (sb >= 0):
        return False
    y = A + sa / (sa - sb) * (B - A)
    s = (y - p0) @ e / (e @ e)
    return 0.0 <= s <= 1.0


@pytest.mark.parametrize("theta", [0.0, 20.0, -35.0])
def test_a_crack_tip_grows_along_the_cracking_particles_plane(theta):
    dx = 1e-3
    p0, p1 = np.array([-dx, 5e-3]), np.array([6.5e-3, 5e-3])
    sim = _plate(dx=dx, W=0.014, Hh=0.01, fracture=Fracture(sigma_max=math.inf, precracks=[(p0, p1)]))
    tip = next(t for t in sim.crack_tips if t["active"])
    np.testing.assert_allclose(tip["pos"][:2], p1)
    a = int(np.argmin(np.linalg.norm(sim.X - [7.5e-3, 5.5e-3, 0], axis=1)))
    th = math.radians(theta)
    N = np.array([math.sin(th), math.cos(th), 0.0])
    normals = np.zeros((sim.n, 3))
    normals[a] = N
    sim.insert_cracks_at([a], normals, forced=True)
    d = np.array([math.cos(th), -math.sin(th)])  # along the plane, forwards
    # the mate is the particle across the tip's line through a's plane (below for 0, 20
    # deg, above for -35 deg); the segment passes a by TIP_PAST spacings
    from solver.fracture.crack import TIP_PAST

    b = _mate(sim, a, N, -math.copysign(1.0, N[:2] @ (sim.X[a, :2] - p1)))
    assert sim.cracks.face_mate[b] == a
    ell = np.clip((sim.X[a, :2] - p1) @ d + TIP_PAST * dx, 0.5 * dx, 1.5 * dx)
    q1 = p1 + ell * d
    np.testing.assert_allclose(tip["pos"][:2], q1, atol=1e-15)
    ref = sim.ref
    exp = np.zeros(ref.n_pairs, bool)
    for b in range(sim.n):
        for k in range(ref.indptr[b], ref.indptr[b + 1]):
            A, B = ref.Xall[b, :2], ref.Xall[ref.nbr[k], :2]
            exp[k] = _crosses(A, B, p0, p1) or _crosses(A, B, p1, q1)
    np.testing.assert_array_equal(sim.cut.astype(bool), exp)
    # the corrections are those of the new connectivity
    L, Xab, _, _ = _full_rebuild(sim)
    np.testing.assert_allclose(ref.L[: sim.n], L, atol=1e-12)
    np.testing.assert_allclose(ref.Xab, Xab, atol=1e-18)


@pytest.mark.parametrize("cohesive", [False, True])
def test_a_3d_bar_in_tension_cracks_and_stays_finite(cohesive):
    """3-D: the criterion, the jump and the plane rule in a run (no tip tracking in 3-D),
    with and without the cohesive rule."""
    dx = 1e-3
    X, vol = box_particles([0, 0, 0], [0.006, 0.006, 0.012], dx, 3)
    mat = M.make_material("linear_elastic", **GLASS)
    bcs = [Traction(point=(0, 0, 0.012), normal=(0, 0, 1), value=(0, 0, 4e6), name="top"),
           Traction(point=(0, 0, 0), normal=(0, 0, -1), value=(0, 0, -4e6), name="bottom")]
    fr = Fracture(sigma_max=5e6, region=lambda X: np.abs(X[:, 2] - 0.006) < 0.003,
                  fracture_energy=3.0 if cohesive else 0.0, cohesive=cohesive)
    sim = Simulation(Scene(X, vol, dx, 3, mat, bcs, fracture=fr))
    sim.run(6e-6)
    c = np.nonzero(sim.crack)[0]
    assert c.size > 0 and np.all(np.isfinite(sim.U))
    # the step load doubles where the two waves meet (mid-height): cracks normal to z there
    # (tilted near the free edges once neighbours have cracked)
    assert np.median(np.abs(sim.crack_normal[c, 2])) > 0.95 and np.all(np.abs(sim.crack_normal[c, 2]) > 0.5)
    assert np.all(np.abs(sim.X[c, 2] - 0.006) < 0.003)
    assert O.ballistic_energy(sim) + sim.fracture_dissipation <= sim.external_work * (1 + 1e-9)
    released, diss, kin = sim.fracture_energies
    # the two-face rule leaves v and p as they are; the default reset of F N at insertion
    # (`make_compatible`) only lowers the strain energy and books the drop as released
    assert released >= 0.0 and kin == 0.0
    if cohesive:  # the faces opened and paid their debts
        assert diss > 0.0 and diss <= 3.0 * c.size * dx**2 * (1 + 1e-12)
    else:
        assert diss == 0.0


def test_critical_stress_against_its_formula():
    """``σ_c = max(σ_max, sqrt(E' G_f / (π Δx)))``: the strength where it governs, the
    energy rule (LEFM: a crack of length Δx at stress σ releases π Δx σ² / E' per unit
    area) where it is larger, the strength alone without a fracture energy."""
    from solver.fracture import critical_stress

    E_p = 2 * 13.333e9 / (1 - 0.2)  # glass, plane strain: E' = 2 mu / (1 - nu)
    G_f, dx = 3.0, 0.5e-3
    energy = math.sqrt(E_p * G_f / (math.pi * dx))
    assert energy == pytest.approx(7.98e6, rel=2e-3)  # docs/benchmarks.md §6: 7.98 MPa
    assert critical_stress(7.3485e6, G_f, E_p, dx) == pytest.approx(energy, rel=1e-15)
    assert critical_stress(9e6, G_f, E_p, dx) == 9e6  # the strength governs
    assert critical_stress(7.3485e6, G_f, E_p, 1e-3) == 7.3485e6  # coarser: 5.64 MPa < S_max
    assert critical_stress(1e6, G_f, E_p, 1e-3) == pytest.approx(
        math.sqrt(E_p * G_f / (math.pi * 1e-3)), rel=1e-15)
    assert critical_stress(5e6, 0.0, E_p, dx) == 5e6  # no fracture energy: strength only
    # halving dx raises the energy rule by sqrt(2)
    assert critical_stress(0.0, G_f, E_p, dx / 2) == pytest.approx(math.sqrt(2) * energy, rel=1e-14)
    # and the simulation uses it with its own E' and dx
    sim = _plate(dx=dx, fracture=Fracture(sigma_max=1e6, fracture_energy=G_f))
    assert sim.crack_threshold == pytest.approx(
        math.sqrt(sim.E_prime * G_f / (math.pi * dx)), rel=1e-15)
    mu = M.shear_modulus(sim.material)
    assert sim.E_prime == pytest.approx(32e9 / (1 - 0.2**2), rel=1e-12) and mu > 0
