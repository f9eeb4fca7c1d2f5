"""The mesher's key sorting (flexdrake.environment.keys) against numpy's own, on random keys:
packed sorts (span and index within 63 bits) and the fallback alike."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from flexdrake.environment import keys

INT64 = hnp.arrays(
    np.int64,
    st.integers(0, 300),
    elements=st.integers(-(2**62), 2**62) | st.integers(-5, 5) | st.integers(2**40, 2**40 + 50),
)


@settings(max_examples=200, deadline=None)
@given(INT64)
def test_sort_with_order_is_a_stable_argsort(k):
    order, s = keys.sort_with_order(k)
    np.testing.assert_array_equal(order, np.argsort(k, kind="stable"))
    np.testing.assert_array_equal(s, np.sort(k))
    assert s.dtype == k.dtype


@settings(max_examples=200, deadline=None)
@given(INT64)
def test_unique_matches_numpy(k):
    u, first, inverse, counts = keys.unique(
        k, return_index=True, return_inverse=True, return_counts=True
    )
    nu, nfirst, ninverse, ncounts = np.unique(
        k, return_index=True, return_inverse=True, return_counts=True
    )
    for a, b in ((u, nu), (first, nfirst), (inverse, ninverse), (counts, ncounts)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dtype", [np.int32, np.uint32, np.uint64, np.int64])
def test_large_arrays_both_paths(dtype):
    rng = np.random.default_rng(0)
    # A small span packs with the index; the full 64-bit span cannot (the fallback).
    for high in (1000, np.iinfo(dtype).max // 2):
        k = rng.integers(0, high, 200_000, dtype=dtype)
        order, s = keys.sort_with_order(k)
        np.testing.assert_array_equal(order, np.argsort(k, kind="stable"))
        np.testing.assert_array_equal(s, np.sort(k))


@pytest.mark.parametrize("dtype", [np.int32, np.uint32, np.uint64, np.int64])
def test_unique_each_return_and_dtype(dtype):
    """Every combination of returns, on repeated keys of each dtype (the compiled run pass
    after the sort), as np.unique gives them, dtypes included; empty and single keys too."""
    rng = np.random.default_rng(2)
    for k in (rng.integers(0, 50, 5000).astype(dtype), np.array([], dtype), np.array([7], dtype)):
        for flags in (
            (False, False, False),
            (False, False, True),
            (True, False, False),
            (False, True, True),
            (True, True, True),
        ):
            got = keys.unique(k, *flags)
            want = np.unique(k, *flags)
            got, want = (got, want) if isinstance(got, tuple) else ((got,), (want,))
            assert len(got) == len(want) == 1 + sum(flags)
            for a, b in zip(got, want, strict=True):
                np.testing.assert_array_equal(a, b)
                assert a.dtype == b.dtype


def test_edge_keys_are_order_free_and_distinct():
    rng = np.random.default_rng(1)
    n = 5000
    a, b = rng.integers(0, n, 10_000), rng.integers(0, n, 10_000)
    np.testing.assert_array_equal(keys.edge_keys(a, b, n), keys.edge_keys(b, a, n))
    pairs = {(min(x, y), max(x, y)) for x, y in zip(a.tolist(), b.tolist(), strict=True)}
    assert len(np.unique(keys.edge_keys(a, b, n))) == len(pairs)
    h = keys.half_edge_keys(a, b, n)
    np.testing.assert_array_equal(h // n, a)
    np.testing.assert_array_equal(h % n, b)


def test_triple_keys_unpack_to_the_sorted_triples():
    from flexdrake.environment.triangulate import _key_faces, _triple_keys, consensus

    rng = np.random.default_rng(2)
    n = 2**21 - 1
    faces = rng.integers(0, n, (3000, 3))
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])]
    faces = faces[faces[:, 0] != faces[:, 2]][:2000]
    k = _triple_keys(faces, n)
    np.testing.assert_array_equal(_key_faces(k), np.sort(faces, axis=1))
    # Consensus by keys alone: each distinct triple once, with the number of its proposers.
    twice = np.concatenate([faces, faces[:500, [1, 2, 0]], faces[:100, [2, 1, 0]]])
    got, votes, _ = consensus(twice, None, n, 2)
    want = np.sort(faces[:500], axis=1)
    order = np.lexsort(want.T[::-1])
    np.testing.assert_array_equal(got, want[order])
    np.testing.assert_array_equal(votes, np.where(np.arange(500) < 100, 3, 2)[order])


def test_face_edges_and_index_bound():
    rng = np.random.default_rng(3)
    faces = rng.integers(0, 1000, (500, 3))
    a, b = keys.face_edges(faces)
    want = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    np.testing.assert_array_equal(np.c_[a, b], want)
    assert keys.index_bound(faces) == faces.max() + 1
    assert keys.index_bound(np.empty(0, dtype=int), faces[:3]) == faces[:3].max() + 1
    assert keys.index_bound(np.empty(0, dtype=int)) == 1
