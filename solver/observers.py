"""Observers: named plain functions of a `Simulation`, shared by tests, export and the UI.

Global series (2-D values are per unit thickness):

* `kinetic_energy` ``K = Σ_a Ω_a |p_a|² / (2ρ0)``
* `strain_energy` ``Π = Σ_a Ω_a W_a``
* `ballistic_energy` ``B = K + Π`` (must not grow beyond `external_work` for the upwind
  scheme: the stability certificate of method.md §4)
* `external_work`, `plastic_work`, `linear_momentum` ``Σ Ω p``, `angular_momentum` ``Σ Ω x × p`` (about
  the origin), `min_J`, `time_step`

Per particle: `cauchy_stress` (N,3,3), `pressure`, `von_mises` (both at once, fused:
`von_mises_and_pressure`), `jacobian`, `plastic_strain`,
`involution_error` ``|F − F̂|`` with ``F̂`` the discrete gradient of the current positions.

Fracture (scenes with `solver.scene.Fracture`): `crack_length`, `fracture_dissipation`,
`crack_origin`, `main_crack`, `crack_tip` (position and distance from the origin),
`crack_branches` (arms on rings round the origin), `crack_angle`; `tip_speed` turns a series
of tip distances into speeds (of `crack_tip`'s whole-spacing staircase: smoothed over its
window, still stepping); `crack_front` and `crack_tip_motion` give a sub-spacing tip
distance and a smooth speed from the insertion times; `mach_states` compares a prescribed-speed crack's wedges with
the exact piecewise-constant states.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from solver import materials as M
from solver.materials import cauchy_stress as cauchy_stress_one
from solver.rhs import ghost_vectors


def kinetic_energy(sim) -> float:
    """``Σ_a Ω_a |p_a|² / (2 ρ0)`` (J)."""
    return float(0.5 * np.einsum("a,ai,ai->", sim.volume, sim.p, sim.p) / sim.material.rho)


def strain_energy(sim) -> float:
    """``Σ_a Ω_a W(F_a, H_a, J_a)`` (J)."""
    return float(np.dot(sim.volume, sim.strain_energy_density()))


def ballistic_energy(sim) -> float:
    """Kinetic plus strain energy (J)."""
    return kinetic_energy(sim) + strain_energy(sim)


def external_work(sim) -> float:
    """Work done on the body by tractions, body forces and prescribed velocities (J)."""
    return float(sim.external_work)


def plastic_work(sim) -> float:
    """Plastic work (dissipation plus stored hardening energy) so far (J); 0 if elastic."""
    return float(getattr(sim, "plastic_work", 0.0))


def plastic_strain(sim) -> np.ndarray:
    """Equivalent plastic strain per particle (N,)."""
    return sim.eps_p.copy() if sim.plastic else np.zeros(sim.n)


def linear_momentum(sim) -> np.ndarray:
    """``Σ_a Ω_a p_a`` (kg m s-1), shape (3,)."""
    return np.einsum("a,ai->i", sim.volume, sim.p)


def angular_momentum(sim) -> np.ndarray:
    """``Σ_a Ω_a x_a × p_a`` about the origin (kg m2 s-1), shape (3,)."""
    return np.einsum("a,ai->i", sim.volume, np.cross(sim.x, sim.p))


def jacobian(sim) -> np.ndarray:
    """The Jacobian carried by the scheme, ``J`` (or ``det F`` when not evolved)."""
    return np.asarray(sim.J, float).copy()


def min_J(sim) -> float:
    """Smallest Jacobian over the particles."""
    return float(np.min(sim.J))


def time_step(sim) -> float:
    """The last time step (s)."""
    return float(sim.dt)


@njit(parallel=True, nogil=True, cache=True)
def _cauchy_pass(mat, P, F, J, out):
    for a in prange(P.shape[0]):
        cauchy_stress_one(mat, F[a], P[a], J[a], out[a])


def cauchy_stress(sim, J=None) -> np.ndarray:
    """Cauchy stress ``σ = sym(J⁻¹ P Fᵀ)`` (Pa), (N,3,3); ``σ = sym P`` for small-strain
    models (`solver.materials.cauchy_stress`, with the carried ``J``).

    In plane strain ``σ33`` is in general non-zero and is kept. ``J`` (N,): ``sim.J``
    already at hand (`frame`: where ``J`` is not carried, ``sim.J`` is a fresh ``det F``,
    0.25 ms for 1300 particles, and the frame stores it too).
    """
    P = np.ascontiguousarray(sim.first_piola())
    out = np.empty_like(P)
    _cauchy_pass(sim.material, P, np.ascontiguousarray(sim.F),
                 np.ascontiguousarray(np.asarray(sim.J if J is None else J, float)), out)
    return out


def pressure(sim, sigma=None) -> np.ndarray:
    """``p = −tr σ / 3`` (Pa), (N,)."""
    s = cauchy_stress(sim) if sigma is None else sigma
    return -np.trace(s, axis1=1, axis2=2) / 3.0


def von_mises(sim, sigma=None) -> np.ndarray:
    """``sqrt(3/2 s:s)`` with ``s`` the deviator of ``σ`` (Pa), (N,)."""
    s = cauchy_stress(sim) if sigma is None else sigma
    dev = s - (np.trace(s, axis1=1, axis2=2) / 3.0)[:, None, None] * np.eye(3)
    return np.sqrt(1.5 * np.einsum("aij,aij->a", dev, dev))


@njit(parallel=True, nogil=True, cache=True)
def _vm_p(mat, P, F, J, vm, p):
    n = P.shape[0]
    for a in prange(n):
        s = np.empty((3, 3))
        cauchy_stress_one(mat, F[a], P[a], J[a], s)
        tr = (s[0, 0] + s[1, 1] + s[2, 2]) / 3.0
        d0 = s[0, 0] - tr
        d1 = s[1, 1] - tr
        d2 = s[2, 2] - tr
        vm[a] = np.sqrt(1.5 * (d0 * d0 + d1 * d1 + d2 * d2
                               + 2.0 * (s[0, 1] * s[0, 1] + s[0, 2] * s[0, 2] + s[1, 2] * s[1, 2])))
        p[a] = -tr


def von_mises_and_pressure(sim):
    """``(von_mises, pressure)`` per particle (Pa) in one fused pass over ``P`` and ``F``.

    The same definitions as `cauchy_stress`, `von_mises` and `pressure` (the one point-wise
    `solver.materials.cauchy_stress`) without the (N,3,3) temporaries: at 100k particles
    about 7 ms instead of 30 ms, which a live view pays at every frame.
    """
    Pk = np.ascontiguousarray(sim.first_piola())
    F = np.ascontiguousarray(sim.F)
    J = np.ascontiguousarray(np.asarray(sim.J, float))
    vm = np.empty(sim.n)
    p = np.empty(sim.n)
    _vm_p(sim.material, Pk, F, J, vm, p)
    return vm, p


def discrete_deformation_gradient(sim) -> np.ndarray:
    """``F̂_a = Ω_a⁻¹ Σ_b (x_b − x_a) ⊗ X_ab`` from the current positions (N,3,3)."""
    ref = sim.ref
    N = sim.n
    u = np.zeros((ref.Xall.shape[0], 3))
    u[:N] = sim.x - ref.X
    ghost_vectors(N, ref.ghost_src, ref.ghost_S, u)
    du = u[ref.nbr] - np.repeat(u[:N], np.diff(ref.indptr), axis=0)
    G = np.add.reduceat(np.einsum("ki,kj->kij", du, ref.Xab), ref.indptr[:-1], axis=0)
    return np.eye(3)[None] + G / ref.volume[:, None, None]


def involution_error(sim) -> np.ndarray:
    """``|F_a − F̂_a|`` (Frobenius) per particle: the involution (compatibility) check."""
    d = sim.F - discrete_deformation_gradient(sim)
    return np.sqrt(np.einsum("aij,aij->a", d, d))


GLOBAL = {
    "kinetic_energy": kinetic_energy,
    "strain_energy": strain_energy,
    "ballistic_energy": ballistic_energy,
    "external_work": external_work,
    "plastic_work": plastic_work,
    "linear_momentum": linear_momentum,
    "angular_momentum": angular_momentum,
    "min_J": min_J,
    "dt": time_step,
}


# ----------------------------------------------------------------------------- fracture
def fracture_dissipation(sim) -> float:
    """Energy dissipated at crack insertions (J, J m-1 in 2-D); 0 without fracture."""
    return float(sim.fracture_dissipation) if getattr(sim, "fracture", None) is not None else 0.0


def crack_length(sim) -> float:
    """Crack length (2-D, m) or area (3-D, m²): cracked particles × ``Δx^(d−1)``.

    The same measure the insertion charges ``G_f`` against, so
    ``fracture_dissipation / (G_f · crack_length)`` is the share of the fracture energy paid
    at insertion (1 when every release covered ``G_f``). Pre-cracks are not counted.
    """
    return float(np.count_nonzero(sim.crack)) * sim.ref.dx ** (sim.dim - 1)


def crack_origin(sim) -> np.ndarray:
    """Reference point crack-tip distances are measured from: ``Fracture.origin``, else the
    end of the first pre-crack, else the first cracked particle (else the body's centre)."""
    fr = sim.fracture
    if fr.origin is not None:
        o = np.zeros(3)
        o[: len(fr.origin)] = fr.origin
        return o
    if fr.precracks:
        o = np.zeros(3)
        o[:2] = np.asarray(fr.precracks[0][1], float)[:2]
        return o
    c = np.nonzero(sim.crack)[0]
    if c.size:
        first = c[np.nanargmin(sim.crack_time[c])]
        return sim.X[first].copy()
    return sim.X.mean(axis=0)


def crack_tip(sim):
    """``(X_tip (3,), distance)``: the cracked particle farthest from `crack_origin` that is
    connected to it through the main crack (`main_crack`); the origin and 0 when none."""
    o = crack_origin(sim)
    idx = main_crack(sim)
    if idx.size == 0:
        return o, 0.0
    d = np.linalg.norm(sim.X[idx] - o, axis=1)
    k = int(np.argmax(d))
    return sim.X[idx[k]].copy(), float(d[k])


def _clusters(P, link):
    """Single-link clusters of points ``P`` (n, 3) with link length ``link``: labels (n,)."""
    n = P.shape[0]
    lab = -np.ones(n, np.int64)
    cur = 0
    for s in range(n):
        if lab[s] >= 0:
            continue
        lab[s] = cur
        stack = [s]
        while stack:
            i = stack.pop()
            near = np.nonzero((lab < 0) & (np.sum((P - P[i]) ** 2, axis=1) <= link * link))[0]
            lab[near] = cur
            stack.extend(near.tolist())
        cur += 1
    return lab


def main_crack(sim) -> np.ndarray:
    """Indices of the cracked particles connected (links ≤ 2.5 Δx) to the one nearest the
    crack origin, within ``3 Δx`` of it; empty if no crack has started there."""
    c = np.nonzero(sim.crack)[0]
    if c.size == 0:
        return c
    o = crack_origin(sim)
    P = sim.X[c]
    lab = _clusters(P, 2.5 * sim.ref.dx)
    d = np.linalg.norm(P - o, axis=1)
    k = int(np.argmin(d))
    if d[k] > 3.0 * sim.ref.dx:
        return c[:0]
    return c[lab == lab[k]]


def crack_branches(sim) -> int:
    """Number of arms of the main crack: the most separate groups (links ≤ 2.5 Δx) found on
    any ring ``r ± Δx`` around the origin beyond ``r = 6 Δx``. 1: a single crack; ≥ 2:
    branched (the first frame with 2 gives the branching time)."""
    idx = main_crack(sim)
    if idx.size == 0:
        return 0
    dx = sim.ref.dx
    o = crack_origin(sim)
    P = sim.X[idx]
    r = np.linalg.norm(P - o, axis=1)
    best = 1
    for rr in np.arange(6.0 * dx, r.max() + dx, dx):
        ring = np.abs(r - rr) <= dx
        if np.count_nonzero(ring) < 2:
            continue
        best = max(best, int(_clusters(P[ring], 2.5 * dx).max()) + 1)
    return best


def crack_angle(sim, r_min, r_max) -> float:
    """Angle (degrees) between ``Fracture.reference_direction`` and the mean direction from
    the origin to the main crack's particles at distances ``r_min .. r_max`` (m); nan if
    none. Kalthoff–Winkler: about 70° from the notch line."""
    idx = main_crack(sim)
    o = crack_origin(sim)
    if idx.size == 0:
        return math.nan
    d = sim.X[idx] - o
    r = np.linalg.norm(d, axis=1)
    sel = (r >= r_min) & (r <= r_max)
    if not sel.any():
        return math.nan
    m = (d[sel] / r[sel, None]).mean(axis=0)
    ref = np.zeros(3)
    rd = sim.fracture.reference_direction
    ref[: len(rd)] = rd
    ref /= np.linalg.norm(ref)
    c = float(np.dot(m, ref) / np.linalg.norm(m))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def mach_states(sim, prestress, margin=None, start_speed=None):
    """Measured against exact states in the Mach wedges of a prescribed-speed crack.

    For a scene with ``Fracture.prescribed`` (a straight crack opened at speed ``V`` from
    ``start`` along ``direction = e_x``) through a plate at rest under the uniform plane
    stress ``prestress`` (2×2, Pa), the exact solution is piecewise constant where no
    other signal has arrived (`solver.fracture.mach_solution`). The regions measured, in each
    half: II (between the P and S fronts, supersonic cracks only) and III (between the S
    front and the crack face), each kept ``margin`` (m; default ``max(3 Δx, 1 mm)``) from its
    bounding fronts and the crack line, and outside the circle of radius ``c_p t + margin``
    round the start (the starting transient) and, once the crack has stopped, round the stop
    point (radius ``c_p (t − t_stop) + margin``), and ahead of the P fronts reflected from the
    plate's upper and lower edges (image tips). ``start_speed`` (m s-1, default ``c_p``) sets
    those circles' speed: an intersonic crack (``V < c_p``) lies inside its start's P circle,
    so only a looser check (``c_s``: outside the start's shear waves) has any region left.

    Returns
    -------
    dict or None
        None when no piecewise-constant solution exists (see `mach_solution`). Otherwise
        ``regions``: a list of dicts (``name``: 'II+', 'III+', 'II-', 'III-'; ``n`` particles;
        ``v``, ``v_exact`` (2,) m s-1; ``sigma``, ``sigma_exact`` (2, 2) Pa; ``v_spread``: RMS of
        ``|v − v_exact|`` over the region divided by ``v_scale``), ``v_scale`` (the largest
        exact ``|v|``), ``sigma_scale`` (``max |σ⁰_ij|``), and the worst relative errors of the
        region means, ``v_error`` and ``sigma_error`` (nan when every region is empty).
    """
    from solver.fracture import mach_solution

    pc = sim.fracture.prescribed
    mat = sim.material
    mu = M.shear_modulus(mat)  # the linearised moduli (exact for linear elasticity)
    lam = M.bulk_modulus(mat) - 2.0 * mu / 3.0
    rho = mat.rho
    cp = math.sqrt((lam + 2.0 * mu) / rho)
    V, t = pc.speed, sim.t
    dx = sim.ref.dx
    m = margin if margin is not None else max(3.0 * dx, 1e-3)
    x0 = np.asarray(pc.start, float)[:2]
    run = min(V * t, pc.length)
    tip = x0 + np.array([run, 0.0])
    X = sim.X[:, :2]
    d = X - x0
    eta = d[:, 1]
    c0 = cp if start_speed is None else float(start_speed)
    ok = np.linalg.norm(d, axis=1) > c0 * t + m
    if V * t > pc.length:
        ok &= np.linalg.norm(X - tip, axis=1) > c0 * (t - pc.length / V) + m
    y_hi, y_lo = X[:, 1].max() - x0[1], x0[1] - X[:, 1].min()
    sigma = cauchy_stress(sim)[:, :2, :2]
    v = sim.v[:, :2]
    out = dict(regions=[])
    sols = {}
    for side in (1, -1):
        sol = mach_solution(lam, mu, rho, V, prestress, side)
        if sol is None:
            return None
        sols[side] = sol
    v_scale = max(np.linalg.norm(r[1]) for s in sols.values() for r in s["regions"])
    s_scale = float(np.abs(np.asarray(prestress, float)[:2, :2]).max())
    ev, es = [], []
    for side, sol in sols.items():
        half = ok & (side * eta > m)
        # the P front reflected from the edge on this side: the image tip's Mach line
        n_img = np.array([sol["n_s"][0], -sol["n_s"][1]]) if sol["n_p"] is None else \
            np.array([sol["n_p"][0], -sol["n_p"][1]])
        img = tip + np.array([0.0, side * 2.0 * (y_hi if side > 0 else y_lo)])
        half &= (X - img) @ n_img > m
        ds = (X - tip) @ sol["n_s"]
        for name, ve, se in sol["regions"][1:]:
            if name == "II":
                sel = half & (ds > m) & ((X - tip) @ sol["n_p"] < -m)
            else:
                sel = half & (ds < -m)
            n = int(np.count_nonzero(sel))
            reg = dict(name=name + ("+" if side > 0 else "-"), n=n, v_exact=ve, sigma_exact=se,
                       v=np.full(2, np.nan), sigma=np.full((2, 2), np.nan), v_spread=math.nan)
            if n:
                reg["v"] = v[sel].mean(axis=0)
                reg["sigma"] = sigma[sel].mean(axis=0)
                reg["v_spread"] = float(np.sqrt(np.mean(np.sum((v[sel] - ve) ** 2, axis=1)))
                                    / v_scale)
                ev.append(np.linalg.norm(reg["v"] - ve) / v_scale)
                es.append(np.abs(reg["sigma"] - se).max() / s_scale)
            out["regions"].append(reg)
    out.update(v_scale=v_scale, sigma_scale=s_scale,
               v_error=max(ev) if ev else math.nan, sigma_error=max(es) if es else math.nan)
    return out


def tip_speed(times, distances, window=5):
    """Crack-tip speed (m s-1) per frame: least-squares slope of the tip distance over
    ``window`` frames centred on each (fewer at the ends); nan before the crack moves."""
    t = np.asarray(times, float)
    d = np.asarray(distances, float)
    out = np.full(t.shape, np.nan)
    h = window // 2
    for i in range(len(t)):
        lo, hi = max(0, i - h), min(len(t), i + h + 1)
        if hi - lo >= 2 and d[hi - 1] > 0:
            out[i] = np.polyfit(t[lo:hi], d[lo:hi], 1)[0]
    return out


#: front advances (insertion events that moved the tip) over which `crack_tip_motion`
#: fits the tip speed: about 12 spacings of growth (2 µs of the prescribed crack at
#: 6000 m s-1 and dx = 1 mm). Measured there (tests/test_crack_tip.py): 8 events leave an rms error of 2.2 % of V (the insertion
#: times are whole steps, dt = 0.6 dx / V), 12 events 0.7 %, 16 events 0.6 %; 12 is the
#: shortest window near the floor, and short against a branching plate's tens of µs
TIP_WINDOW = 12


def crack_front(sim):
    """The main crack's front history: ``(times (k,), distances (k,))``, the insertion times
    (s) and distances from `crack_origin` (m, reference configuration) of the `main_crack`
    particles that moved the tip, each farther than every particle cracked before it.

    The tip distance of `crack_tip` is the running maximum of these: a staircase in whole
    spacings. These events are its corners; `crack_tip_motion` fits a line through them.
    Particles cracked in the same step count as one event (the farthest).
    """
    idx = main_crack(sim)
    if idx.size == 0:
        return np.zeros(0), np.zeros(0)
    t = np.asarray(sim.crack_time[idx], float)
    d = np.linalg.norm(sim.X[idx] - crack_origin(sim), axis=1)
    ok = np.isfinite(t)
    t, d = t[ok], d[ok]
    order = np.lexsort((-d, t))  # by time, the farthest first within a step
    t, d = t[order], d[order]
    best = np.maximum.accumulate(d)
    new = np.ones(t.size, bool)
    new[1:] = d[1:] > best[:-1]  # the tip moved
    return t[new], d[new]


def crack_tip_motion(sim, window=TIP_WINDOW):
    """Sub-spacing crack-tip distance (m) and speed (m s-1) at ``sim.t``.

    The tip of `crack_tip` moves in whole spacings (its distance ``D`` steps at each
    insertion), so a difference of ``D`` is a train of spikes. Here the speed is the
    least-squares slope ``b`` of the last ``window`` front events (`crack_front`:
    ``(t_k, D_k)``, the corners of the staircase), and the distance is that line at
    ``sim.t``, kept within ``[D_last, D_last + s]`` (``s``: the median advance per event,
    at least ``Δx``: the tip has not reached the next particle, or it would have cracked):

    ``D(t) = clip(D_last + b (t − t_last), D_last, D_last + s)``.

    An arrested crack must read as slowing down although its last events still lie on a
    line: ``b`` is bounded by ``(D_last + s − D_first) / (t − t_first)`` over the window,
    which falls as ``1 / t`` once no event comes. Fewer than 2 events: ``(D_last or 0, 0)``.

    Parameters
    ----------
    sim : Simulation
        With a `solver.scene.Fracture`.
    window : int
        Front events in the fit (default `TIP_WINDOW`); the window is in events, not time,
        so that it spans about ``window`` spacings of growth at any speed.

    Returns
    -------
    (float, float)
        Distance from `crack_origin` (m) and speed (m s-1).
    """
    t, d = crack_front(sim)
    if t.size == 0:
        return 0.0, 0.0
    if t.size < 2:
        return float(d[-1]), 0.0
    tw, dw = t[-window:], d[-window:]
    step = max(float(sim.ref.dx), float(np.median(np.diff(d))))
    if tw[-1] > tw[0]:
        b = float(np.polyfit(tw - tw[0], dw, 1)[0])
    else:
        b = 0.0
    now = max(float(sim.t), float(tw[-1]))
    if now > tw[0]:
        b = min(b, (dw[-1] + step - dw[0]) / (now - tw[0]))
    b = max(b, 0.0)
    dist = min(max(dw[-1] + b * (now - tw[-1]), dw[-1]), dw[-1] + step)
    return float(dist), b


def frame(sim, fields=None) -> dict:
    """Everything the result set stores for one frame, as a dict of arrays/scalars."""
    J = jacobian(sim)
    sigma = cauchy_stress(sim, J)
    K = kinetic_energy(sim)
    W = strain_energy(sim)
    out = {
        "time": sim.t,
        "step": sim.step_count,
        "dt": sim.dt,
        "x": sim.x.copy(),
        "v": sim.v.copy(),
        "sigma": sigma,
        "F": sim.F.copy(),
        "J": J,
        "pressure": pressure(sim, sigma),
        "von_mises": von_mises(sim, sigma),
        "kinetic_energy": K,
        "strain_energy": W,
        "ballistic_energy": K + W,
        "external_work": external_work(sim),
        "linear_momentum": linear_momentum(sim),
        "angular_momentum": angular_momentum(sim),
    }
    if sim.plastic:
        out["plastic_strain"] = plastic_strain(sim)
        out["plastic_work"] = plastic_work(sim)
    if getattr(sim, "fracture", None) is not None:
        tip, dist = crack_tip(sim)
        out["crack"] = sim.crack.copy()
        out["crack_length"] = crack_length(sim)
        out["fracture_dissipation"] = fracture_dissipation(sim)
        out["crack_tip"] = tip
        out["crack_tip_distance"] = dist
        out["crack_branches"] = crack_branches(sim)
    if fields is not None:
        out = {k: v for k, v in out.items() if k in fields or k in ("time", "step", "dt")}
    return out
