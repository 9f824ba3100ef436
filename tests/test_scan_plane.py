"""The plane-strain scan (`solver.integrator.scan` with ``dim = 2``, issue 16): one sweep
with ``J = F00 F11 − F01 F10`` and skipped square roots gives what the 3-D formulas
(`det3`, a square root per particle: `scan_parallel`) give, bit for bit, on plane and
non-plane ``F``, signed zeros, infinities, NaN, ties and extreme magnitudes."""

import numpy as np
import pytest

from solver import integrator as I


def _bits(x):
    return np.asarray(x, dtype=np.float64).tobytes()


def _plane(rng, n, spread=0.3):
    F = np.zeros((n, 3, 3))
    F[:, :2, :2] = np.eye(2) + spread * rng.standard_normal((n, 2, 2))
    F[:, 2, 2] = 1.0
    F[np.linalg.det(F) < 0, 0, :2] *= -1.0  # J > 0: the fast path, not the fallback
    return F


def _check(F, J=None, carry_J=False):
    J = np.ones(1) if J is None else J
    U = np.zeros(10)
    finite, jmin, k, smin = I.scan(U, F, J, carry_J, 2)
    pj, pk, ps = I.scan_parallel(F, J, carry_J, 2)
    assert finite
    assert _bits(jmin) == _bits(pj), (jmin, pj)
    assert int(k) == int(pk), (k, pk)
    assert _bits(smin) == _bits(ps), (smin, ps)
    return jmin, k, smin


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("carry_J", [False, True])
def test_plane_scan_is_the_3d_formulas(seed, carry_J):
    rng = np.random.default_rng(seed)
    n = 2000
    F = _plane(rng, n, spread=[0.01, 0.3, 1.0][seed % 3])
    # sorted by decreasing stretch: no square root is skipped; random order: most are
    F_sorted = F[np.argsort([-np.linalg.eigvalsh(f.T @ f).min() for f in F])]
    J = rng.uniform(0.5, 1.5, n) if carry_J else np.ones(1)
    for G in (F, F_sorted, F * 1e-120, F * 1e120, F * 1e-160, F * 1e160):
        _check(np.ascontiguousarray(G), J, carry_J)


def test_plane_scan_edge_cases():
    rng = np.random.default_rng(7)
    F = _plane(rng, 300, spread=0.1)
    assert _check(F)[0] > 0.0
    G = F.copy()
    G[[5, 40, 77]] = G[5]  # ties: the first minimising particle
    G[5, :2, :2] = [[0.1, 0.02], [0.0, 0.1]]
    G[40] = G[77] = G[5]
    assert _check(G)[1] == 5
    # a signed zero J: det3 gives +0 where F00 F11 − F01 F10 gives −0
    G = F.copy()
    G[9, :2, :2] = [[-0.0, 0.0], [0.0, 1.0]]
    jmin, k, _ = _check(G)
    assert k == 9 and jmin == 0.0
    # infinities and NaN with a finite U (F not a view of it): det3's NaN wins
    for where, bad in (((12, 1, 1), np.inf), ((12, 0, 1), -np.inf), ((3, 0, 0), np.nan),
                       ((200, 1, 0), np.inf)):
        G = F.copy()
        G[where] = bad
        _check(G)
    # products that overflow (J = inf, NaN) and that underflow (J = 0)
    for scale in (1e170, 1e-170):
        G = F.copy()
        G[50, :2, :2] *= scale
        _check(G)
    # a non-plane F in a 2-D scan: the J part falls back to det3
    for where, value in (((8, 0, 2), 0.3), ((8, 2, 1), -0.2), ((8, 2, 2), 0.7),
                         ((8, 1, 2), 1e-300)):
        G = F.copy()
        G[where] = value
        _check(G)
    G = F.copy()
    G[:] = np.nan
    _check(G)
    # signed zeros out of the plane are zeros (the fast path), with zeros inside it too
    G = F.copy()
    G[::3, 0, 2] = G[1::3, 2, 1] = G[2::5, 2, 0] = -0.0
    G[4, 1, 1] = G[6, 0, 0] = -0.0
    G[7, 1, 0] = 0.0
    _check(G)
    G[11, 2, 2] = -1.0  # not plane
    _check(G)
    # a strided F (a view every other particle)
    H = _plane(rng, 600, spread=0.1)
    _check(H[::2])
    H[::2][40, 2, 0] = 0.5
    _check(H[::2])


def test_plane_scan_sees_a_non_finite_state():
    F = _plane(np.random.default_rng(1), 100)
    for bad in (np.nan, np.inf, -np.inf):
        U = np.zeros(50)
        U[17] = bad
        assert not I.scan(U, F, np.ones(1), False, 2)[0]
