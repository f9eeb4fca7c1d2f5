"""The compiled kernels of the neighbour stage against the numpy they replace
(environment/agreement.py)."""

from __future__ import annotations

import numpy as np

from flexdrake.environment.agreement import agreeing, agreeing_count


def _unit_normals(rng, n):
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    # Pairs at exactly 45 degrees, square to each other and equal (ties at the cosine,
    # |dot| = 0 and 1): the first rows.
    v[0], v[1] = [1.0, 0.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5), 0.0]
    v[2], v[3], v[4] = [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]
    return v


def test_agreement_is_the_numpy_einsum_test():
    rng = np.random.default_rng(0)
    n, k = 5000, 24
    normals = _unit_normals(rng, n)
    nb = rng.integers(0, n, (n, k)).astype(np.int32)
    nb[:5, :5] = np.arange(5)  # the tied pairs among the first rows' neighbours
    for cos_min in (np.cos(np.radians(45.0)), np.cos(np.pi / 4), 0.0, 1.0):
        for rows in (np.arange(n), rng.permutation(n)[: n // 2]):
            sub = nb[: len(rows)]
            ref = np.abs(np.einsum("cj,ckj->ck", normals[rows], normals[sub])) >= cos_min
            got = agreeing(normals, rows, sub, cos_min)
            assert got.dtype == bool and np.array_equal(got, ref)
            assert np.array_equal(agreeing_count(normals, rows, sub, cos_min), ref.sum(axis=1))
    # A non-contiguous block of columns and int64 indices, as outlier_mask passes them.
    rows = np.arange(n)
    ref = np.abs(np.einsum("cj,ckj->ck", normals, normals[nb[:, :10]])) >= 0.5
    assert np.array_equal(agreeing(normals, rows, nb[:, :10], 0.5), ref)
    assert np.array_equal(
        agreeing(normals, rows, nb.astype(np.int64), 0.5).sum(1),
        (np.abs(np.einsum("cj,ckj->ck", normals, normals[nb])) >= 0.5).sum(1),
    )
    # Known geometry: a normal agrees with itself and its opposite, not with a square one.
    nrm = _unit_normals(rng, 5)
    got = agreeing(nrm, np.array([2]), np.array([[2, 4, 3, 0]]), np.cos(np.radians(45.0)))
    assert got.tolist() == [[True, True, False, False]]
    # Empty inputs.
    assert agreeing(normals, rows[:0], nb[:0], 0.5).shape == (0, k)
    assert agreeing_count(normals, rows[:0], nb[:0], 0.5).shape == (0,)
