"""The free-face closure's cache (`solver.boundary.faces.close_free_faces`): a second build
of the same body reads the solved closure back bit-identically, a damaged entry is solved
again, and ``SOLIDSPH_CACHE_DIR=""`` turns the cache off."""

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
