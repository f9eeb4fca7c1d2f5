"""The shadow stage's geometry helpers on the vertices they use only (arcs.py),
against direct computations."""

import numpy as np

from flexdrake.environment import arcs


def _zip_reference(vertices, one, two):
    """The zip as first written: a Python walk, np.linalg.norm per step."""
    i = j = 0
    diag, steps = [(one[0], two[0])], []
    while i < len(one) - 1 or j < len(two) - 1:
        if j == len(two) - 1:
            a = True
        elif i == len(one) - 1:
            a = False
        else:
            da = np.linalg.norm(vertices[one[i + 1]] - vertices[two[j]])
            db = np.linalg.norm(vertices[one[i]] - vertices[two[j + 1]])
            a = da <= db
        i, j = (i + 1, j) if a else (i, j + 1)
        diag.append((one[i], two[j]))
        steps.append(0 if a else 1)
    return np.asarray(diag, dtype=np.int64), np.asarray(steps, dtype=np.int64)


def test_zip_pair_walks_as_the_python_zip():
    rng = np.random.default_rng(5)
    for trial in range(40):
        a, b = rng.integers(1, 30, 2)
        v = rng.normal(size=(a + b, 3)) * rng.uniform(0.01, 10.0)
        if trial % 4 == 0:  # ties: two sides on a grid
            v = np.round(v * 4) / 4
        one, two = np.arange(a), np.arange(a, a + b)
        diag, steps = arcs.zip_pair(v, one, two)
        ref_d, ref_s = _zip_reference(v, one, two)
        np.testing.assert_array_equal(diag, ref_d)
        np.testing.assert_array_equal(steps, ref_s)
        assert diag.dtype == np.int64 and steps.dtype == np.int64
        assert len(diag) == a + b - 1


def _grid(n):
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    v = np.c_[i.ravel(), j.ravel(), np.zeros(i.size)].astype(float)
    a = (i[:-1, :-1] * (n + 1) + j[:-1, :-1]).ravel()
    b, c, d = a + (n + 1), a + (n + 1) + 1, a + 1
    return v, np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])


def test_inner_points_and_normals_of_a_ring_in_a_larger_mesh():
    v, faces = _grid(8)
    # Extra vertices no face uses (the rest of a mesh), before and after.
    v = np.concatenate([v, np.full((50, 3), 7.0)])
    ring = faces[(v[faces][:, :, 0].max(axis=1) <= 4)]  # the faces with x <= 4
    on_b = np.zeros(len(v), dtype=bool)
    on_b[(v[:, 0] == 0) & (v[:, 2] == 0)] = True  # the rim x = 0
    inner = arcs.inner_points(v, ring, on_b)
    assert inner.shape == (len(v), 3)
    # Each rim vertex: its off-rim neighbours at x = 1 (along the faces' edges), theirs
    # one step further in at x = 2: the inner point lies two edges inside, in the plane.
    rim = np.flatnonzero(on_b)
    np.testing.assert_allclose(inner[rim, 0], 2.0, atol=1e-12)
    np.testing.assert_allclose(inner[rim, 2], 0.0, atol=1e-12)
    # And as the definition reads, edge by edge (each face's edges both ways).
    e = np.concatenate([ring[:, [0, 1]], ring[:, [1, 2]], ring[:, [2, 0]]]).tolist()
    e += [(y, x) for x, y in e]
    first = {r: [y for x, y in e if x == r and not on_b[y]] for r in rim}
    ring1 = {y for ys in first.values() for y in ys}
    second = {}
    for y in ring1:
        zs = [z for x, z in e if x == y and not on_b[z] and z not in ring1]
        if zs:
            second[y] = v[zs].mean(axis=0)
    for r in rim:
        expect = np.mean([second[y] for y in first[r] if y in second], axis=0)
        np.testing.assert_allclose(inner[r], expect, atol=1e-12)
    assert np.isnan(inner[~on_b]).all()
    n = arcs.vertex_normals(v, ring)
    used = np.unique(ring)
    np.testing.assert_allclose(n[used], np.tile([0.0, 0.0, 1.0], (len(used), 1)), atol=1e-12)
    assert not n[np.setdiff1d(np.arange(len(v)), used)].any()


def test_principal_axes_are_those_of_each_loop_alone():
    rng = np.random.default_rng(2)
    qs = [rng.normal(size=(int(n), 3)) * [3.0, 1.0, 0.1] for n in rng.integers(3, 12, 60)]
    got = arcs.principal_axes(qs)
    for q, vt in zip(qs, got, strict=True):
        np.testing.assert_array_equal(vt, np.linalg.svd(q, full_matrices=False)[2])
        # The long axis first: the spread along it is the largest.
        assert np.ptp(q @ vt[0]) >= np.ptp(q @ vt[2])
