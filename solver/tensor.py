"""Point-wise 3x3 tensor algebra for numba kernels.

All tensors are 3x3 (plane strain embeds 2-D in 3-D with ``F33 = 1``). The tensor cross
product of Bonet, Gil & Ortigosa (2015),

    (A ⨯ B)_iI = ε_ijk ε_IJK A_jJ B_kK,

gives the cofactor ``H = ½ F ⨯ F`` and its variations ``dH = F ⨯ dF``; with it
``J = ⅓ H : F``. Functions write into caller-provided outputs and never allocate, so they can
be called inside ``prange`` loops.
"""

import numpy as np
from numba import njit


@njit(inline="always", nogil=True, cache=True)
def det3(A):
    """Determinant of a 3x3 array."""
    return (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )


@njit(inline="always", nogil=True, cache=True)
def cofactor3(A, out):
    """Cofactor ``cof A = det(A) A^-T`` (defined for singular ``A`` too), written to ``out``."""
    out[0, 0] = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    out[0, 1] = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    out[0, 2] = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    out[1, 0] = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    out[1, 1] = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    out[1, 2] = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    out[2, 0] = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    out[2, 1] = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    out[2, 2] = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]


@njit(inline="always", nogil=True, cache=True)
def cross_tensor(A, B, out):
    """Tensor cross product ``(A ⨯ B)_iI = ε_ijk ε_IJK A_jJ B_kK`` (symmetric in A, B).

    ``dH/dt = F ⨯ G`` is this product with ``G`` the material velocity gradient.
    """
    for i in range(3):
        j = (i + 1) % 3
        k = (i + 2) % 3
        for I in range(3):
            Jc = (I + 1) % 3
            K = (I + 2) % 3
            out[i, I] = (
                A[j, Jc] * B[k, K]
                - A[j, K] * B[k, Jc]
                - A[k, Jc] * B[j, K]
                + A[k, K] * B[j, Jc]
            )


@njit(inline="always", nogil=True, cache=True)
def inv3(A, out):
    """Inverse of a 3x3 array (no pivoting checks: callers guarantee ``det A != 0``)."""
    d = det3(A)
    cofactor3(A, out)
    # inverse = cof(A)^T / det
    for i in range(3):
        for j in range(i + 1, 3):
            t = out[i, j]
            out[i, j] = out[j, i]
            out[j, i] = t
    for i in range(3):
        for j in range(3):
            out[i, j] /= d


@njit(inline="always", nogil=True, cache=True)
def ddot(A, B):
    """Double contraction ``A : B = A_iI B_iI``."""
    s = 0.0
    for i in range(3):
        for j in range(3):
            s += A[i, j] * B[i, j]
    return s


@njit(inline="always", nogil=True, cache=True)
def sym_eigenvalues6(s00, s11, s22, s01, s02, s12):
    """Eigenvalues of the symmetric 3x3 matrix given by its six entries, ascending.

    Closed form (Smith 1961). Returns a tuple ``(l0, l1, l2)``. Used for the smallest
    principal stretch in the time step and for principal stresses; accuracy of about 1e-12
    relative is ample for both.
    """
    p1 = s01 * s01 + s02 * s02 + s12 * s12
    q = (s00 + s11 + s22) / 3.0
    p2 = (s00 - q) ** 2 + (s11 - q) ** 2 + (s22 - q) ** 2 + 2.0 * p1
    if p1 <= 1e-28 * p2 or p2 == 0.0:
        a, b, c = s00, s11, s22
        if a > b:
            a, b = b, a
        if b > c:
            b, c = c, b
        if a > b:
            a, b = b, a
        return a, b, c
    p = np.sqrt(p2 / 6.0)
    b00 = (s00 - q) / p
    b11 = (s11 - q) / p
    b22 = (s22 - q) / p
    b01 = s01 / p
    b02 = s02 / p
    b12 = s12 / p
    r = 0.5 * (
        b00 * (b11 * b22 - b12 * b12)
        - b01 * (b01 * b22 - b12 * b02)
        + b02 * (b01 * b12 - b11 * b02)
    )
    if r <= -1.0:
        phi = np.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = np.arccos(r) / 3.0
    e2 = q + 2.0 * p * np.cos(phi)
    e0 = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e1 = 3.0 * q - e0 - e2
    return e0, e1, e2


@njit(inline="always", nogil=True, cache=True)
def sym_eigenvalues(S):
    """Eigenvalues of a symmetric 3x3 array, ascending (see `sym_eigenvalues6`)."""
    return sym_eigenvalues6(S[0, 0], S[1, 1], S[2, 2], S[0, 1], S[0, 2], S[1, 2])


@njit(inline="always", nogil=True, cache=True)
def min_stretch(F):
    """Smallest principal stretch ``sqrt(min eig(FᵀF))`` of a 3x3 deformation gradient."""
    C00 = F[0, 0] ** 2 + F[1, 0] ** 2 + F[2, 0] ** 2
    C11 = F[0, 1] ** 2 + F[1, 1] ** 2 + F[2, 1] ** 2
    C22 = F[0, 2] ** 2 + F[1, 2] ** 2 + F[2, 2] ** 2
    C01 = F[0, 0] * F[0, 1] + F[1, 0] * F[1, 1] + F[2, 0] * F[2, 1]
    C02 = F[0, 0] * F[0, 2] + F[1, 0] * F[1, 2] + F[2, 0] * F[2, 2]
    C12 = F[0, 1] * F[0, 2] + F[1, 1] * F[1, 2] + F[2, 1] * F[2, 2]
    e0, _, _ = sym_eigenvalues6(C00, C11, C22, C01, C02, C12)
    return np.sqrt(max(e0, 0.0))
