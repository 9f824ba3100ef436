"""The free-face closure's cache (`solver.boundary.faces.close_free_faces`): a second build
of the same body reads the solved closure back bit-identically, a damaged entry is solved
again, and ``SOLIDSPH_CACHE_DIR=""`` turns the cache off."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import solver.boundary.faces as faces
from solver.reference import box_particles, build_reference

FIELDS = ("Xab", "Xba", "volume", "vol_all", "A")


def _body(dim=2, n=6):
    dx = 1.0 / n
    X, V = box_particles([0.0] * dim, [1.0] * dim, dx, dim)
    return X, V, dx, dim


def _same(a, b):
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in FIELDS) and (
        a.dt_scale == b.dt_scale)


@pytest.fixture
def counted(monkeypatch, tmp_path):
    """The cache in a fresh folder, and a count of the solves actually done."""
    monkeypatch.setenv("SOLIDSPH_CACHE_DIR", str(tmp_path))
    calls = []
    solve = faces.least_norm
    monkeypatch.setattr(faces, "least_norm", lambda *a, **k: calls.append(1) or solve(*a, **k))
    return tmp_path, calls


def test_second_build_reads_the_closure_back_bit_identically(counted):
    folder, calls = counted
    first = build_reference(*_body())
    assert len(calls) == 1 and len(list(folder.glob("*.npz"))) == 1
    second = build_reference(*_body())
    assert len(calls) == 1, "the second build solved again"
    assert _same(first, second)
    assert not np.array_equal(first.Xab, build_reference(*_body(), close_faces=False).Xab)


def test_another_body_is_another_entry(counted):
    folder, calls = counted
    build_reference(*_body(n=6))
    build_reference(*_body(n=7))
    assert len(calls) == 2 and len(list(folder.glob("*.npz"))) == 2


def test_a_damaged_entry_is_solved_again(counted):
    folder, calls = counted
    first = build_reference(*_body())
    (entry,) = folder.glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:100])
    again = build_reference(*_body())
    assert len(calls) == 2 and _same(first, again)


def test_empty_cache_dir_turns_the_cache_off(counted, monkeypatch):
    folder, calls = counted
    monkeypatch.setenv("SOLIDSPH_CACHE_DIR", "")
    a = build_reference(*_body())
    b = build_reference(*_body())
    assert len(calls) == 2 and _same(a, b) and not list(folder.glob("*.npz"))


def _captured_system(monkeypatch, X, V, dx, dim):
    """The closure's system ``(C, b, tol, local_rows)`` for a body, solved as usual."""
    cap = {}
    solve = faces.least_norm

    def grab(C, b, tol, **kw):
        cap.update(C=C, b=b, tol=tol, **kw)
        return solve(C, b, tol, **kw)

    monkeypatch.setenv("SOLIDSPH_CACHE_DIR", "")
    monkeypatch.setattr(faces, "least_norm", grab)
    build_reference(X, V, dx, dim)
    return cap["C"], cap["b"], cap["tol"], cap["local_rows"]


@pytest.mark.parametrize("dim,n", [(2, 8), (3, 5)])
def test_eliminating_the_pair_rows_gives_the_same_least_norm_solution(monkeypatch, dim, n):
    """``least_norm`` with the pair rows solved first (this module's solve) against Craig's
    method on the whole system (the solve before): the same solution to 1e-12, both within
    the tolerance."""
    C, b, tol, local = _captured_system(monkeypatch, *_body(dim, n))
    assert 0 < local < C.shape[0]
    x_new = faces.least_norm(C, b, tol, local_rows=local)
    x_old = faces._craig(C, b, tol)
    assert np.abs(C @ x_new - b).max() <= tol
    assert np.abs(x_new - x_old).max() <= 1e-12 * np.abs(x_old).max()


def test_local_solutions_are_orthonormal_and_exact():
    """``x = p + N z`` meets the local rows for any ``z``; ``N`` orthonormal, ``p ⊥ N``."""
    rng = np.random.default_rng(1)
    # three groups: two coupled pairs (one rank-deficient) and an untouched column
    C1 = np.zeros((4, 7))
    C1[0, [0, 1]] = 1.0, 2.0
    C1[1, [2, 3, 4]] = rng.standard_normal(3)
    C1[2, [2, 3, 4]] = 2 * C1[1, [2, 3, 4]]  # dependent row
    C1[3, [5]] = 3.0
    b1 = np.array([1.0, 0.5, 1.0, -3.0])
    p, N = faces._local_solutions(C1, b1, 7)
    N = N.toarray()
    assert N.shape == (7, 7 - 3)
    assert np.allclose(N.T @ N, np.eye(4)) and np.allclose(N.T @ p, 0.0)
    z = rng.standard_normal(4)
    assert np.allclose(C1 @ (p + N @ z), b1)
    assert np.allclose(p, np.linalg.pinv(C1) @ b1)


def test_no_solution_stops_early(monkeypatch):
    """A system without a solution (here: inconsistent rows) stops on the residual's growth
    or NaN, not after `PATIENCE` iterations (the caller then keeps the pair vectors)."""
    monkeypatch.setattr(faces, "PATIENCE", 10**9)
    calls = []
    dot = faces._dot
    monkeypatch.setattr(faces, "_dot", lambda u, w: calls.append(1) or dot(u, w))
    import scipy.sparse as sp  # faces imports it only where a closure is solved

    C = sp.csr_matrix(np.array([[1.0, 1.0], [1.0, 1.0], [1.0, -1.0]]))
    x = faces.least_norm(C, np.array([1.0, 2.0, 0.0]), 1e-14, maxiter=10**6)
    assert len(calls) < 1000 and not np.abs(C @ x - [1.0, 2.0, 0.0]).max() <= 1e-14


def test_cached_closure_needs_no_scipy_sparse(tmp_path):
    """A set-up whose closure is in the cache does not import scipy.sparse (10 ms of every
    run's start-up); a closure solved imports it where it is used."""
    code = ("import sys; from solver.session import Session; "
            "Session.open('oscillating_plate', ['clamp=sphinxsys']); "
            "print('scipy.sparse' in sys.modules)")
    env = {**os.environ, "SOLIDSPH_CACHE_DIR": str(tmp_path)}
    root = Path(__file__).resolve().parents[1]
    first, second = (subprocess.run([sys.executable, "-c", code], cwd=root, env=env,
                                    capture_output=True, text=True, check=True).stdout.split()[-1]
                     for _ in range(2))
    assert (first, second) == ("True", "False")  # solved (and stored), then read back
