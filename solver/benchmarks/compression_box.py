"""A free box under compressive dead-load tractions (issue 13, item 5).

The case. A unit cube ``[0, L]³`` (neo-Hookean, ρ0 = 1000 kg m-3, E = 1 MPa, ν = 0.45,
``μ = E/(2(1+ν))``, ``κ = E/(3(1−2ν))``), free, loaded on all six faces by the nominal
(reference-normal, dead-load) traction ``t̄ = −p N̄`` ramped linearly over ``t_ramp`` and
then held; seeded with a rigid spin ``ω0 = 1e-6 rad/s`` about the axis (1, 2, 3)/√14 and a
random velocity of 1e-7 m/s. Measured: the growth rate of the rotation angle ``|θ|`` (the
rotation of the polar decomposition of the mass-weighted best affine fit
``x − x̄ ≈ A (X − X̄)``) and of the RMS non-affine displacement ``x − x̄ − A(X − X̄)`` of the
outermost particle layer (and of the interior), each fitted as the slope of ``log`` against
time over the last three e-folds before ``|θ|`` reaches 1e-2 rad (the linear regime).

Equilibrium. ``F0 = λ I``: with ``J = λ³`` the neo-Hookean ``P = μ J^(−2/3) F + [κ(J−1) −
(μ/3) J^(−5/3) F:F] H`` gives ``P0 = κ λ² (λ³ − 1) I``, so ``λ`` solves
``κ λ² (1 − λ³) = p`` (`equilibrium_stretch`; a dead load has a limit point at
``λ³ = 2/5``, ``p = 0.326 κ``, beyond which no compressed state exists).

Rigid-rotation estimate (`rigid_rotation_rate`). Rotate the compressed body rigidly,
``x = λ R X``, ``R = I + [θ]×``. The dead-load forces ``−p N̄ dA`` keep their direction but
act at ``λ R X``; their torque about the centre is

    τ = −p λ ∮ (θ × X) × N̄ dA = −p λ ∮ [X (θ·N̄) − θ (X·N̄)] dA = −p λ (V θ − 3 V θ) = 2 p λ V θ

(divergence theorem: ``∮ X ⊗ N̄ dA = V I``, ``∮ X·N̄ dA = 3V``; for θ = 0 the torque
vanishes), destabilising. The angular momentum is ``ρ0 λ² J0 θ̇`` (``J0 = V L²/6`` the
reference moment of inertia per unit density of a cube about any centroidal axis), so
``θ̈ = 2 p λ V θ / (ρ0 λ² V L²/6)`` and

    s_rigid = sqrt(12 p / (ρ0 λ L²)).

Equivalently, ``s_rigid²`` is the Rayleigh quotient of the rigid rotation in the
linearised problem below (its incremental stress is ``W P0 = −p W``, ``W`` skew), so it is
a lower bound of the most unstable physical rate: the rigid rotation is not an exact mode
(``−p W N̄ ≠ 0`` on the faces: the rotation drags a deformation along).

Continuum rates (`continuum_rates`). Dead loads are conservative, so the linearised problem
about ``F0`` is symmetric: ``ρ0 ü = Div(𝔸 : Grad u)``, ``(𝔸 : Grad u) N̄ = 0`` on the
faces, ``𝔸 = ∂P/∂F`` at ``F0``, and its growth rates ``s`` satisfy
``s² = max −∫ Grad u : 𝔸 : Grad u dV / ∫ ρ0 |u|² dV``. The Ritz method on tensor Legendre
polynomials of degree ``<= q`` per direction gives nested lower bounds of the largest
``s``. Writing ``𝔸`` through its action, ``Grad u : 𝔸 : Grad u = a (div u)² + 2μ*|ε|² −
(p/λ)|ω|²`` (``ε``, ``ω`` the symmetric and skew parts): the compression enters only as a
negative weight on the rotation. Korn's inequality bounds ``∫|ω|²`` by ``∫|ε|²`` with a
constant that does not depend on scale and is largest for fields concentrated at edges and
corners, so above a critical pressure there are unstable fields at every scale near the
edges, and the rates grow without bound as the scale shrinks: the problem is ill-posed
there. Measured (ν = 0.45): the largest Ritz rate settles for ``p = 0.3 μ`` (35.42, 37.19,
37.55, 37.72 s⁻¹ at q = 2, 4, 6, 8: its increments shrink) and creeps for ``p = 0.35 μ``
(40.71, 41.51, 42.18 at q = 4, 6, 8), but keeps growing for ``p = 0.4 μ`` (44.2, 46.6,
61.3) and ``p = 0.6 μ`` (50.39, 79.1, 141.9, 235.3 at q = 2, 4, 6, 8: about as q², the
scale polynomials resolve at a corner). At ``q = 1`` (affine fields, rotations included)
the Ritz rate is ``s_rigid`` exactly, a check of the derivation above. A flat face alone
is stable (the plane-strain half-space has no growing surface mode up to ``p = 0.7 μ``):
the modes live at the edges and corners. So under ``p = 0.6 μ`` a growth rate that rises as Δx shrinks is
what a consistent discretisation of this continuum must do (docs/method-decisions.md).

Used by ``solidsph bench convergence`` and `tests/test_compression_box.py`.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from solver.boundary.base import TimeFunction
from solver.materials import make_material
from solver.reference import box_particles
from solver.scene import Scene, Traction
from solver.simulation import Simulation

RHO, E, NU, L = 1000.0, 1e6, 0.45, 1.0
MU = E / (2 * (1 + NU))
KAPPA = E / (3 * (1 - 2 * NU))
#: the growth window ends when the rotation reaches this angle (rad): still linear
THETA_END = 1e-2
#: e-folds of growth the rates are fitted over
EFOLDS = 3.0


def _material():
    return make_material("neo_hookean", density=RHO, youngs_modulus=E, poisson_ratio=NU)


def _first_piola(F, mu=MU, kappa=KAPPA):
    """The neo-Hookean ``P(F)`` of `solver.materials.neo_hookean` with ``J = det F``
    (the carried ``J`` equals it to first order in a perturbation), numpy, one (3,3)."""
    J = np.linalg.det(F)
    H = J * np.linalg.inv(F).T
    return mu * J ** (-2 / 3) * F + (kappa * (J - 1) - mu / 3 * J ** (-5 / 3) * np.sum(F * F)) * H


def equilibrium_stretch(p, kappa=KAPPA):
    """``λ`` of the dead-load equilibrium ``κ λ²(1 − λ³) = p`` on the branch through
    ``λ = 1`` (``λ³ > 2/5``); ValueError past the limit point ``p > 0.3257 κ``."""
    from scipy.optimize import brentq

    lo = 0.4 ** (1 / 3)
    p_max = kappa * lo * lo * (1 - lo ** 3)
    if not 0 <= p <= p_max:
        raise ValueError(f"parameter 'pressure': value {p!r} Pa is not allowed; allowed: "
                         f"0 <= p <= {p_max:.6g} Pa (the dead-load limit point 0.3257 kappa)")
    if p == 0:
        return 1.0
    return brentq(lambda s: kappa * s * s * (1 - s ** 3) - p, lo, 1.0, xtol=1e-15)


def rigid_rotation_rate(p, rho=RHO, length=L):
    """``s_rigid = sqrt(12 p / (ρ0 λ L²))`` (s-1): the torque of dead-load pressure ``p``
    on a rigidly rotated compressed cube over its angular inertia (module docstring)."""
    return math.sqrt(12.0 * p / (rho * equilibrium_stretch(p) * length * length))


def continuum_rates(p, degree, count=6, rho=RHO, length=L):
    """The largest growth rates (s-1, descending, at most ``count``) of the linearised
    continuum problem of the cube under dead-load pressure ``p`` (module docstring), by
    the Ritz method on tensor Legendre polynomials of degree ``<= degree`` per direction
    (``3 (degree+1)³`` unknowns; nested, so each rate is a lower bound that rises with
    ``degree``). Empty if none grows."""
    from numpy.polynomial import legendre as Lg
    from scipy.linalg import eigh

    F0 = equilibrium_stretch(p) * np.eye(3)
    A = np.zeros((3, 3, 3, 3))  # 𝔸_iJkL = ∂P_iJ/∂F_kL by central differences
    e = 1e-6
    for k, l in itertools.product(range(3), range(3)):
        d = np.zeros((3, 3))
        d[k, l] = e
        A[:, :, k, l] = (_first_piola(F0 + d) - _first_piola(F0 - d)) / (2 * e)
    g, w = Lg.leggauss(degree + 2)
    eye = np.eye(degree + 1)
    V = np.array([Lg.legval(g, eye[j]) for j in range(degree + 1)]).T  # (q, j) on [-1, 1]
    D = np.array([Lg.legval(g, Lg.legder(eye[j])) for j in range(degree + 1)]).T * (2 / length)
    w = w * length / 2
    m11 = np.einsum("q,qa,qb->ab", w, V, V)
    k11 = np.einsum("q,qa,qb->ab", w, D, D)
    k10 = np.einsum("q,qa,qb->ab", w, D, V)

    def kron3(m):
        return np.kron(np.kron(m[0], m[1]), m[2])

    def factor(d, J, Lx):  # 1-D factor of ∫ ∂_J φ_a ∂_L φ_b along direction d
        return k11 if d == J == Lx else k10 if d == J else k10.T if d == Lx else m11

    G = {(J, Lx): kron3([factor(d, J, Lx) for d in range(3)])
         for J, Lx in itertools.product(range(3), range(3))}
    nb = (degree + 1) ** 3
    K = np.zeros((3 * nb, 3 * nb))
    for i, k in itertools.product(range(3), range(3)):
        K[i * nb:(i + 1) * nb, k * nb:(k + 1) * nb] = sum(
            A[i, J, k, Lx] * G[(J, Lx)] for J, Lx in itertools.product(range(3), range(3)))
    M = np.kron(np.eye(3), rho * kron3([m11] * 3))
    ev = eigh(0.5 * (K + K.T), M, eigvals_only=True, subset_by_index=[0, min(count, 3 * nb) - 1])
    grow = ev < -1e-9 * abs(ev).max()  # the six rigid modes are zero to round-off
    return np.sqrt(-ev[grow])


def box_scene(n, pressure_fraction=0.6, t_ramp=0.05, close_faces=True, seed=0):
    """The cube at ``1/Δx = n`` under ``t̄ = −p N̄`` (``p = pressure_fraction · μ``) ramped
    over ``t_ramp`` (s) and held, with the rotational and random seeds of the module
    docstring."""
    p = pressure_fraction * MU
    equilibrium_stretch(p)  # refuse a load past the limit point
    dx = L / n
    X, vol = box_particles([0.0, 0.0, 0.0], [L, L, L], dx, 3)
    bcs = []
    for ax, side in itertools.product(range(3), (-1.0, 1.0)):
        normal = np.zeros(3)
        normal[ax] = side
        point = np.full(3, 0.5 * L)
        point[ax] = L if side > 0 else 0.0
        bcs.append(Traction(point=tuple(point), normal=tuple(normal), value=tuple(-p * normal),
                            time=TimeFunction.ramp_hold(t_ramp), name=f"pressure {ax}{side:+.0f}"))
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    rng = np.random.default_rng(seed)

    def v0(X):
        return np.cross(1e-6 * axis, X - 0.5 * L) + 1e-7 * rng.standard_normal(X.shape)

    return Scene(X, vol, dx, 3, _material(), bcs, initial_velocity=v0, close_faces=close_faces,
                 name="compression_box")


def _measure(x, Xc, m, outer):
    """``|θ|`` of the best affine fit and the RMS non-affine displacement (outer, inner)."""
    xc = x - (m @ x) / m.sum()
    sw = np.sqrt(m)[:, None]
    A = np.linalg.lstsq(Xc * sw, xc * sw, rcond=None)[0].T
    U, _, Vt = np.linalg.svd(A)
    R = U @ Vt
    theta = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    res = np.sum((xc - Xc @ A.T) ** 2, axis=1)
    return float(np.linalg.norm(theta)), math.sqrt(res[outer].mean()), math.sqrt(res[~outer].mean())


def _rate(t, y):
    """Slope of ``log y`` over the last `EFOLDS` e-folds of the series (s-1)."""
    below = np.nonzero(y <= y[-1] * math.exp(-EFOLDS))[0]
    start = below[-1] + 1 if below.size else 0
    if len(t) - start < 4:
        return math.nan
    return float(np.polyfit(t[start:], np.log(y[start:]), 1)[0])


def growth(n, pressure_fraction=0.6, close_faces=True, t_max=1.0, sample=2.5e-3):
    """The box at ``1/Δx = n``: growth rates of the rotation and of the outer-layer mode.

    Returns
    -------
    dict with ``rotation_rate``, ``outer_rate``, ``inner_rate`` (s-1, fitted over the last
    `EFOLDS` e-folds before ``|θ|`` reaches `THETA_END`), ``rigid_rate`` (the analytic
    estimate), ``outer_ratio`` (outer-layer non-affine displacement over ``|θ| L`` at the
    end: small for the rigid-rotation mode, O(1) once an edge mode dominates),
    ``t_end``, ``particles``, ``steps``. Raises RuntimeError if ``|θ|`` does not reach
    `THETA_END` by ``t_max`` or a NaN appears.
    """
    sc = box_scene(n, pressure_fraction, close_faces=close_faces)
    sim = Simulation(sc)
    m = sim.volume * RHO
    Xc = sim.X - (m @ sim.X) / m.sum()
    depth = np.min(np.minimum(sim.X, L - sim.X), axis=1)
    outer = depth < sc.dx
    ts, rows = [], []
    while sim.t < t_max:
        sim.step_towards(min(t_max, sim.t + sample))
        r = _measure(sim.x, Xc, m, outer)
        if not all(map(math.isfinite, r)):
            raise RuntimeError(f"compression box 1/dx={n}: non-finite state at t={sim.t:.4g} s")
        ts.append(sim.t)
        rows.append(r)
        if r[0] >= THETA_END:
            break
    else:
        raise RuntimeError(f"compression box 1/dx={n}: |theta| {rows[-1][0]:.3g} rad did not "
                           f"reach {THETA_END} by t = {t_max} s")
    t = np.asarray(ts)
    y = np.asarray(rows)
    return dict(resolution=n, pressure_fraction=pressure_fraction, close_faces=close_faces,
                rotation_rate=_rate(t, y[:, 0]), outer_rate=_rate(t, y[:, 1]),
                inner_rate=_rate(t, y[:, 2]),
                rigid_rate=rigid_rotation_rate(pressure_fraction * MU),
                outer_ratio=float(y[-1, 1] / (y[-1, 0] * L)), t_end=float(t[-1]),
                particles=sim.n, steps=sim.step_count)


def report(resolutions=(6, 8, 12), pressures=(0.3, 0.6), degrees=(4, 6, 8)):
    """Growth rates by resolution and pressure against the continuum's, as markdown and data
    (for ``solidsph bench convergence``)."""
    from solver.benchmarks.common import fmt, log, md_table

    rows, data = [], []
    for frac in pressures:
        log(f"convergence: compression box p = {frac} mu, Ritz degrees {list(degrees)}")
        ritz = [float(continuum_rates(frac * MU, q, count=1)[0]) for q in degrees]
        for n in resolutions:
            log(f"convergence: compression box p = {frac} mu, 1/dx {n}")
            r = growth(n, frac)
            r["continuum_rates"] = dict(zip(map(str, degrees), ritz, strict=True))
            data.append(r)
            rows.append([fmt(frac), str(n), fmt(r["rotation_rate"]), fmt(r["outer_rate"]),
                         fmt(r["outer_ratio"]), fmt(r["rigid_rate"]),
                         ", ".join(f"{s:.1f}" for s in ritz)])
    md = ("Compressive-traction box (unit cube, neo-Hookean nu = 0.45, dead-load pressure "
          "p on every face; growth rates s-1 of the rotation and of the outer layer's "
          "non-affine displacement; the rigid-rotation estimate sqrt(12 p/(rho lambda L^2)) "
          f"and the continuum's largest rate by Ritz degree {', '.join(map(str, degrees))}, "
          "which converges only below p ~ 0.35-0.4 mu):\n\n"
          + md_table(["p/mu", "1/dx", "rotation", "outer layer", "outer/theta L", "rigid",
                      "continuum (Ritz)"], rows) + "\n")
    return md, {"compression_box": data}
