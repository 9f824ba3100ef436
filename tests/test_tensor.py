"""Tests for solver.tensor: the point-wise 3x3 algebra of the mixed (F, H, J) formulation.

The functions are numba ``inline='always'`` njit functions; numba dispatchers are callable
from Python, which is how they are exercised here (one compilation per signature).

Tolerances: all identities are polynomial in the entries of O(1) matrices, so they hold to
a few ulps; ``1e-12`` (absolute, on O(1) quantities) leaves two to three orders of margin
over the observed ~1e-15 and still catches any wrong sign or index (errors O(1)).
"""

import numpy as np
import pytest

from solver.tensor import (
    cofactor3,
    cross_tensor,
    ddot,
    det3,
    inv3,
    min_stretch,
    sym_eigenvalues,
    sym_eigenvalues6,
)

RTOL = 1e-12


def _rng():
    return np.random.default_rng(20240611)


def _random_F(rng, n=20, scale=0.5):
    """Random 3x3 matrices I + scale*N(0,1), kept away from singularity (det > 0.2)."""
    out = []
    while len(out) < n:
        F = np.eye(3) + scale * rng.standard_normal((3, 3))
        if np.linalg.det(F) > 0.2:
            out.append(F)
    return out


def _rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1.0
    return q


def cof(A):
    out = np.empty((3, 3))
    cofactor3(np.ascontiguousarray(A), out)
    return out


def cross(A, B):
    out = np.empty((3, 3))
    cross_tensor(np.ascontiguousarray(A), np.ascontiguousarray(B), out)
    return out


def cross_reference(A, B):
    """Definition ``(A ⨯ B)_iI = ε_ijk ε_IJK A_jJ B_kK`` with an explicit Levi-Civita."""
    eps = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        eps[i, j, k] = 1.0
        eps[i, k, j] = -1.0
    return np.einsum("ijk,IJK,jJ,kK->iI", eps, eps, A, B)


def test_det3_matches_numpy():
    for F in _random_F(_rng()):
        assert det3(F) == pytest.approx(np.linalg.det(F), rel=RTOL)


def test_cofactor_is_det_times_inverse_transpose():
    for F in _random_F(_rng()):
        expected = np.linalg.det(F) * np.linalg.inv(F).T
        np.testing.assert_allclose(cof(F), expected, rtol=0, atol=RTOL * np.abs(expected).max())


def test_cofactor_of_singular_matrix_is_defined():
    # rank-2 matrix: cof A = adj(A)^T is finite and A^T cof A = det(A) I = 0
    A = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [5.0, 7.0, 9.0]])
    C = cof(A)
    assert np.all(np.isfinite(C))
    assert np.abs(C).max() > 0.1  # not the zero matrix: rank 2 has a non-zero adjugate
    np.testing.assert_allclose(A.T @ C, np.zeros((3, 3)), atol=1e-12)


def test_cross_tensor_matches_levi_civita_definition():
    rng = _rng()
    for _ in range(10):
        A = rng.standard_normal((3, 3))
        B = rng.standard_normal((3, 3))
        np.testing.assert_allclose(cross(A, B), cross_reference(A, B), atol=RTOL * 10)


def test_half_F_cross_F_is_cofactor():
    for F in _random_F(_rng()):
        np.testing.assert_allclose(0.5 * cross(F, F), cof(F), atol=RTOL * 10)


def test_J_is_third_of_H_colon_F():
    for F in _random_F(_rng()):
        H = cof(F)
        assert ddot(H, F) / 3.0 == pytest.approx(det3(F), rel=RTOL)


def test_cross_tensor_is_symmetric():
    rng = _rng()
    for _ in range(10):
        A = rng.standard_normal((3, 3))
        B = rng.standard_normal((3, 3))
        np.testing.assert_allclose(cross(A, B), cross(B, A), atol=RTOL * 10)


def test_cross_tensor_triple_product_identity():
    # A : (B ⨯ C) = (A ⨯ B) : C
    rng = _rng()
    for _ in range(10):
        A, B, C = (rng.standard_normal((3, 3)) for _ in range(3))
        lhs = ddot(A, cross(B, C))
        rhs = ddot(cross(A, B), C)
        assert lhs == pytest.approx(rhs, rel=RTOL, abs=RTOL)


def test_dH_is_F_cross_dF():
    # directional derivative of the cofactor by central differences: cof is quadratic in F,
    # so the central difference is exact up to round-off (~eps/step ~ 1e-10 for step 1e-6)
    rng = _rng()
    step = 1e-6
    for F in _random_F(rng, n=10):
        dF = rng.standard_normal((3, 3))
        fd = (cof(F + step * dF) - cof(F - step * dF)) / (2 * step)
        np.testing.assert_allclose(fd, cross(F, dF), atol=1e-8)
        # and dJ = H : dF (J is cubic: central difference error is step^2 * O(1))
        dJ = (det3(F + step * dF) - det3(F - step * dF)) / (2 * step)
        assert dJ == pytest.approx(ddot(cof(F), dF), rel=1e-8, abs=1e-8)


def test_inv3():
    for F in _random_F(_rng()):
        out = np.empty((3, 3))
        inv3(F, out)
        np.testing.assert_allclose(out @ F, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(out, np.linalg.inv(F), rtol=0, atol=1e-12 * np.abs(out).max())


def test_sym_eigenvalues_distinct():
    rng = _rng()
    for _ in range(200):
        S = rng.standard_normal((3, 3))
        S = S + S.T
        e = np.array(sym_eigenvalues(S))
        ref = np.linalg.eigvalsh(S)
        # distinct eigenvalues: the closed form is accurate to ~1e-15 relative (measured 3e-15)
        np.testing.assert_allclose(e, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        assert e[0] <= e[1] <= e[2]


@pytest.mark.parametrize(
    "lam",
    [(1.0, 1.0, 2.0), (2.0, 2.0, 1.0), (0.0, 0.0, 1.0), (-1.0, -1.0, 5.0), (1.0, 1.0 + 1e-9, 2.0)],
)
def test_sym_eigenvalues_repeated(lam):
    rng = _rng()
    worst = 0.0
    for _ in range(50):
        Q = _rotation(rng)
        S = Q @ np.diag(lam) @ Q.T
        S = 0.5 * (S + S.T)
        e = np.array(sym_eigenvalues(S))
        ref = np.linalg.eigvalsh(S)
        worst = max(worst, np.abs(e - ref).max() / np.abs(ref).max())
    # A double eigenvalue puts r = det(B)/2 at ±1 where arccos has an infinite slope, so
    # the Smith closed form loses half the digits: measured ~5e-9 relative (not the ~1e-12
    # the docstring claims; ample for the time step). Bound 1e-7 keeps a 20x margin and
    # still fails for any real error (a wrong eigenvalue is O(1) off).
    assert worst < 1e-7


def test_sym_eigenvalues_triple_and_diagonal():
    # exactly diagonal and isotropic matrices take the sorting branch: exact
    assert sym_eigenvalues6(3.0, 1.0, 2.0, 0.0, 0.0, 0.0) == (1.0, 2.0, 3.0)
    Q = _rotation(_rng())
    S = Q @ (3.0 * np.eye(3)) @ Q.T
    np.testing.assert_allclose(sym_eigenvalues(0.5 * (S + S.T)), [3.0, 3.0, 3.0], atol=1e-12)


def test_min_stretch_matches_numpy():
    rng = _rng()
    for F in _random_F(rng, n=50, scale=0.3):
        ref = np.sqrt(np.linalg.eigvalsh(F.T @ F).min())
        assert min_stretch(F) == pytest.approx(ref, rel=1e-10)
        # = the smallest singular value
        assert min_stretch(F) == pytest.approx(np.linalg.svd(F, compute_uv=False).min(), rel=1e-10)
    # rotation times a stretch: the rotation does not matter
    Q = _rotation(rng)
    U = np.diag([0.7, 1.2, 1.5])
    assert min_stretch(Q @ U) == pytest.approx(0.7, rel=1e-10)
    # plane strain embedding F33 = 1 with in-plane compression
    F2 = np.diag([0.8, 1.1, 1.0])
    assert min_stretch(F2) == pytest.approx(0.8, rel=1e-12)
