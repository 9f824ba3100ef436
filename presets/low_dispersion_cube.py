"""Low-dispersion cube: a standing elastic mode with an exact solution (convergence study).

Purpose: verify second-order convergence of velocity and stress against an exact solution,
with symmetry planes on the faces X_i = 0 and skew-symmetry planes on X_i = 1.
Field (3-D): u = U0 cos(w t) Phi(X), Phi = (A s1 c2 c3, B c1 s2 c3, C c1 c2 s3), k = pi/2,
s_i = sin(k X_i), c_i = cos(k X_i). For A + B + C = 0 the mode is divergence-free and
w = sqrt(3) k c_s (rubber: period 0.0316 s); other coefficients superpose the pressure mode
(1, 1, 1) with w_p = sqrt(3) k c_p, and `exact_solution` handles both. 2-D plane strain
(`dim = 2`): Phi = (A s1 c2, B c1 s2), w = sqrt(2) k c_s for A = -B (set mode_b = -1;
the default A = B = 1 is the 2-D pressure mode).
Expected: with reconstruction the volume-weighted L2 errors of v and sigma fall at second
order (about 1.9-2.2), without it at about first order.
Reference: ../shared/reference/benchmarks.md section 1; Lee, Gil, Ghavamian & Bonet,
CMAME 343 (2019); Haider et al., IJNME 109 (2017).
"""

import numpy as np

from solver.params import Param
from solver.presets import material_from, material_parameters, scene_options, standard_parameters
from solver.reference import box_particles
from solver.scene import Scene, SkewSymmetry, Symmetry

K = np.pi / 2.0

PARAMETERS = standard_parameters(
    resolution=8, resolution_help="particles across the unit cube (1/dx)", t_end=0.0316,
    frames=21, angular_projection=False,
) + material_parameters(model="linear_elastic", density=1100.0, youngs_modulus=17e6,
                        poisson_ratio=0.45) + [
    Param("dim", 3, "choice", "", "3-D cube or 2-D plane-strain square", choices=(2, 3)),
    Param("amplitude", 5e-4, "float", "m", "displacement amplitude U0", lo=0.0, hi=0.1),
    Param("mode_a", 1.0, "float", "", "mode coefficient A", lo=-10.0, hi=10.0),
    Param("mode_b", 1.0, "float", "", "mode coefficient B", lo=-10.0, hi=10.0),
    Param("mode_c", -2.0, "float", "", "mode coefficient C (3-D only)", lo=-10.0, hi=10.0),
]


def _coefficients(P):
    if P["dim"] == 3:
        return np.array([P["mode_a"], P["mode_b"], P["mode_c"]])
    return np.array([P["mode_a"], P["mode_b"], 0.0])


def mode_shapes(X, dim):
    """Per-component shapes ``phi_i(X)`` (N,3) and their gradients d phi_i/dX_j (N,3,3)."""
    s = np.sin(K * X)
    c = np.cos(K * X)
    phi = np.zeros((X.shape[0], 3))
    grad = np.zeros((X.shape[0], 3, 3))
    for i in range(dim):
        phi[:, i] = np.prod([s[:, m] if m == i else c[:, m] for m in range(dim)], axis=0)
        for j in range(dim):
            f = np.full(X.shape[0], K)
            for m in range(dim):
                if m == i:
                    f = f * (c[:, m] if j == m else s[:, m])
                else:
                    f = f * (-s[:, m] if j == m else c[:, m])
            grad[:, i, j] = f
    return phi, grad


def exact_solution(X, t, P):
    """Exact ``(u, v, sigma)`` at reference points ``X`` (N,3) and time ``t`` (linear elasticity).

    The coefficient vector splits into a divergence-free part (frequency ``w_s``) and a
    part along (1, 1[, 1]) (frequency ``w_p``).
    """
    dim = P["dim"]
    mat = material_from(P)
    from solver.materials import lame

    lam, mu = lame(P["material.youngs_modulus"], P["material.poisson_ratio"])
    rho = mat.rho
    coef = _coefficients(P)
    ones = np.zeros(3)
    ones[:dim] = 1.0
    cp_part = ones * (coef[:dim].sum() / dim)
    cs_part = coef - cp_part
    ws = np.sqrt(dim) * K * np.sqrt(mu / rho)
    wp = np.sqrt(dim) * K * np.sqrt((lam + 2 * mu) / rho)
    phi, grad = mode_shapes(X, dim)
    U0 = P["amplitude"]
    u = U0 * phi * (cs_part * np.cos(ws * t) + cp_part * np.cos(wp * t))
    v = -U0 * phi * (cs_part * ws * np.sin(ws * t) + cp_part * wp * np.sin(wp * t))
    gu = U0 * grad * (cs_part * np.cos(ws * t) + cp_part * np.cos(wp * t))[None, :, None]
    eps = 0.5 * (gu + gu.transpose(0, 2, 1))
    sigma = 2 * mu * eps + lam * np.trace(eps, axis1=1, axis2=2)[:, None, None] * np.eye(3)
    if dim == 2:  # plane strain: sigma33 = lam tr(eps)
        pass
    return u, v, sigma


def build(P):
    dim = P["dim"]
    dx = 1.0 / P["resolution"]
    X, vol = box_particles([0.0] * dim, [1.0] * dim, dx, dim)
    bcs = []
    for i in range(dim):
        e = np.zeros(3)
        e[i] = 1.0
        bcs += [Symmetry(point=np.zeros(3), normal=e), SkewSymmetry(point=e, normal=e)]
    U0 = P["amplitude"]
    coef = _coefficients(P)
    return Scene(X, vol, dx, dim, material_from(P), bcs,
                 initial_displacement=lambda X: U0 * mode_shapes(X, dim)[0] * coef,
                 **scene_options(P))


if __name__ == "__main__":
    from solver.cli import main

    main(["run", __file__])
