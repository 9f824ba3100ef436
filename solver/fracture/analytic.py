"""Dynamic fracture, the analytical pieces: wave speeds (the exact Rayleigh speed), the
exact piecewise-constant Mach states behind a crack driven at a prescribed speed, and the
critical stress of the insertion criterion. Pure Python (no kernels), shared by the
simulation, the observers, the benchmarks and the tests.
"""

from __future__ import annotations

import math

import numpy as np


# ----------------------------------------------------------------------------- wave speeds
def rayleigh_speed(cp: float, cs: float) -> float:
    """Rayleigh wave speed (m s-1) from the exact Rayleigh equation.

    ``(2 − ξ²)² = 4 sqrt(1 − ξ²) sqrt(1 − ξ² c_s²/c_p²)``, ``ξ = c_R/c_s`` in (0, 1), solved by
    bisection. Pass the plane-strain ``c_p = sqrt((λ+2μ)/ρ)`` for plane strain, or the
    plane-stress ``c_p = sqrt(E / (ρ (1−ν²)))`` for plane stress.
    """
    k2 = (cs / cp) ** 2

    def f(x):
        x2 = x * x
        return (2.0 - x2) ** 2 - 4.0 * math.sqrt(1.0 - x2) * math.sqrt(1.0 - x2 * k2)

    # f ≈ −2(1 − k2) ξ² < 0 near 0 and f(1) = 1 > 0: one root in (0, 1); bracket, then bisect
    xs = np.linspace(0.01, 1.0 - 1e-12, 2001)
    vals = np.array([f(x) for x in xs])
    idx = np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
    if len(idx) == 0:
        raise ValueError(f"no Rayleigh root for c_s/c_p = {cs / cp}")
    lo, hi = xs[idx[-1]], xs[idx[-1] + 1]
    flo = f(lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi) * cs


def plane_wave_speeds(E: float, nu: float, rho: float, plane: str = "strain"):
    """``(c_p, c_s, c_R)`` (m s-1) for plane strain (``plane='strain'``) or plane stress."""
    mu = E / (2.0 * (1.0 + nu))
    if plane == "strain":
        lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
        cp = math.sqrt((lam + 2.0 * mu) / rho)
    elif plane == "stress":
        cp = math.sqrt(E / (rho * (1.0 - nu * nu)))
    else:
        raise ValueError(f"plane: {plane!r}; allowed: 'strain', 'stress'")
    cs = math.sqrt(mu / rho)
    return cp, cs, rayleigh_speed(cp, cs)


def mach_solution(lam: float, mu: float, rho: float, V: float, prestress, side: int = 1):
    """Exact piecewise-constant states round a straight crack opened at a constant speed.

    A crack runs along ``+x`` at speed ``V`` through a plate under the uniform plane stress
    ``σ⁰`` (2×2, Pa; the crack line is ``y = 0``, ``side = +1`` the half ``y > 0``,
    ``−1`` the other), with the material at rest. The crack faces must be traction-free,
    ``σ e₂ = 0``. Linear elastodynamics as conservation laws (the talk, slides 19–21) has
    plane fronts through the tip at ``sin α = c / V`` from the crack line, across which
    (``[q]`` = behind − ahead, ``n`` the front normal pointing ahead)

        ``ρ c [v] = −[σ] n``,   ``c [∇u] = −[v] ⊗ n``,   ``σ = λ tr ∇u I + μ(∇u + ∇uᵀ)``;

    a P front carries ``[v] = a n``, ``[σ] = −(a/c_p)(λ I + 2μ n⊗n)``, an S front
    ``[v] = b t`` (``t ⊥ n``), ``[σ] = −(b/c_s) μ (t⊗n + n⊗t)``. Supersonic (``V > c_p``):
    region I (``σ⁰``, at rest) ahead of the P front, II between the fronts, III between the
    S front and the crack face; the two face conditions fix ``a, b`` (a 2×2 solve).
    Intersonic (``c_s < V ≤ c_p``): the S front alone, two conditions for one amplitude: a
    piecewise-constant solution exists only where they agree (mode I at ``V = √2 c_s``, where
    the S front carries no shear on planes parallel to the crack); mode II has none.
    At ``V`` with ``cos α_s = c_p/(2 c_s)`` (``α_p = 2α_s``) mode II gives the slides'
    ``v⁽ᴵᴵᴵ⁾ = ±τ(λ+2μ)/(ρ c_p λ) e₁``, ``σ⁽ᴵᴵᴵ⁾ = ±2τ (λ+μ)/λ sqrt((2μ−λ)/(2μ+λ)) e₁⊗e₁``
    (``tests/test_fracture.py`` checks it).

    Parameters
    ----------
    lam, mu : float
        Lamé constants (Pa; plane strain).
    rho : float
        Density (kg m-3).
    V : float
        Crack speed (m s-1).
    prestress : array_like, shape (2, 2)
        ``σ⁰`` (Pa), symmetric.
    side : {1, -1}
        Which half-plane.

    Returns
    -------
    dict or None
        ``alpha_p`` / ``alpha_s`` (rad; ``alpha_p`` None when intersonic), front normals
        ``n_p`` / ``n_s`` (shape (2,)), and ``regions``: a list of ``(name, v, sigma)`` from
        the far field inwards (``'I'``, ``'II'`` when supersonic, ``'III'``), ``v`` in m s-1,
        ``sigma`` in Pa. None when no piecewise-constant solution exists (``V ≤ c_s``, or
        intersonic with inconsistent face conditions, residual above 1e-9 ``|σ⁰|``).

    References
    ----------
    Bonet & Gil, Mathematical models of supersonic and intersonic crack propagation in linear
    elastodynamics, Int J Fract (2021); ``../shared/reference/benchmarks.md`` §9.
    """
    cp = math.sqrt((lam + 2.0 * mu) / rho)
    cs = math.sqrt(mu / rho)
    S0 = np.asarray(prestress, float)[:2, :2]
    I2 = np.eye(2)

    def stress(G):
        return lam * np.trace(G) * I2 + mu * (G + G.T)

    if V <= cs:
        return None
    s = 1.0 if side >= 0 else -1.0
    a_s = math.asin(cs / V)
    n_s = np.array([math.sin(a_s), s * math.cos(a_s)])
    t_s = np.array([math.cos(a_s), -s * math.sin(a_s)])
    dS_s = stress(-np.outer(t_s, n_s) / cs)  # stress jump per unit b
    e2 = np.array([0.0, s])  # outward face normal of this half is −e2·s; traction ∝ σ e2
    rhs = -(S0 @ e2)
    out = dict(alpha_s=a_s, n_s=n_s, alpha_p=None, n_p=None)
    if V > cp:
        a_p = math.asin(cp / V)
        n_p = np.array([math.sin(a_p), s * math.cos(a_p)])
        dS_p = stress(-np.outer(n_p, n_p) / cp)
        A = np.column_stack([dS_p @ e2, dS_s @ e2])
        a, b = np.linalg.solve(A, rhs)
        S2 = S0 + a * dS_p
        out.update(alpha_p=a_p, n_p=n_p, regions=[("I", np.zeros(2), S0), ("II", a * n_p, S2),
                                                  ("III", a * n_p + b * t_s, S2 + b * dS_s)])
        return out
    col = dS_s @ e2
    b = float(col @ rhs / (col @ col))
    if np.linalg.norm(b * col - rhs) > 1e-9 * max(np.abs(S0).max(), 1e-300):
        return None
    out.update(regions=[("I", np.zeros(2), S0), ("III", b * t_s, S0 + b * dS_s)])
    return out


def critical_stress(sigma_max: float, G_f: float, E_prime: float, dx: float) -> float:
    """``σ_c = max(σ_max, sqrt(E' G_f / (π Δx)))`` (Pa), see the module docstring."""
    if G_f <= 0.0:
        return float(sigma_max)
    return max(float(sigma_max), math.sqrt(E_prime * G_f / (math.pi * dx)))


