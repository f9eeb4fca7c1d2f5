"""The compiled lattice kernels of the field's build (:mod:`flexdrake.world.lattice_kernels`)
against independent computations: scipy's exact Euclidean distance transform, the numpy
surface sampling they replace, and the sampling's own promise (every surface point within
the spacing of a marked point, so within spacing + half a cell diagonal of a marked node)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from flexdrake.world.lattice import edt, occupied_nodes, occupied_nodes_numpy


@pytest.mark.parametrize(
    "shape, p", [((7, 9, 11), 0.05), ((30, 20, 25), 0.002), ((1, 5, 40), 0.1), ((40, 33, 27), 0.3)]
)
def test_edt_is_scipys(shape, p):
    rng = np.random.default_rng(int(1000 * p) + sum(shape))
    feat = rng.random(shape) < p
    feat.flat[rng.integers(feat.size)] = True  # at least one feature
    h = 0.025
    want = ndimage.distance_transform_edt(~feat, sampling=h).astype(np.float32)
    assert np.array_equal(edt(feat, h), want)


def test_edt_without_features_is_infinite():
    assert np.all(np.isinf(edt(np.zeros((4, 5, 6), bool), 0.1)))


def test_sampled_nodes_are_numpys_and_cover_the_surface():
    rng = np.random.default_rng(77)
    # random triangles of all sizes, some partly and some wholly off the lattice
    n = 400
    A = rng.uniform(-0.3, 1.3, (n, 3))
    V = np.concatenate([A, A + rng.normal(0, 0.15, (n, 3)), A + rng.normal(0, 0.15, (n, 3))])
    F = np.arange(3 * n).reshape(3, n).T.copy()
    h, spacing = 0.02, 0.02
    origin = np.zeros(3)
    dims = (51, 46, 41)
    occ, n_pts, cover = occupied_nodes(V, F, spacing, origin, h, dims)
    occ_np, n_np, _ = occupied_nodes_numpy(V, F, spacing, origin, h, dims)
    assert np.array_equal(occ, occ_np) and n_pts == n_np
    assert cover == pytest.approx(spacing / math.sqrt(3.0), rel=1e-9)
    # every point of a triangle inside the grid lies near a marked node
    nodes = np.argwhere(occ) * h + origin
    from scipy.spatial import cKDTree

    tree = cKDTree(nodes)
    u, v = rng.random((2, 20 * n))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    t = rng.integers(n, size=20 * n)
    P = V[F[t, 0]] + u[:, None] * (V[F[t, 1]] - V[F[t, 0]]) + v[:, None] * (V[F[t, 2]] - V[F[t, 0]])
    inside = np.all((P >= origin + h) & (P <= origin + (np.array(dims) - 2) * h), axis=1)
    d, _ = tree.query(P[inside])
    assert inside.sum() > 1000
    assert d.max() <= cover + 0.5 * math.sqrt(3.0) * h + 1e-9


def test_every_point_of_a_triangle_is_within_its_longest_edge_over_sqrt3_of_a_vertex():
    # the cover of :func:`occupied_nodes` (spacing / sqrt(3)): random triangles, slivers,
    # obtuse and near-equilateral ones, and the equilateral one, where it is reached
    rng = np.random.default_rng(20261225)
    T = rng.normal(size=(3000, 3, 3))
    T[:1000, 2] = T[:1000, 0] + rng.random((1000, 1)) * (T[:1000, 1] - T[:1000, 0])
    T[:1000, 2] += rng.normal(0, 1e-3, (1000, 3))  # slivers
    T[1000:2000, 2] = 0.5 * (T[1000:2000, 0] + T[1000:2000, 1]) + rng.normal(0, 0.3, (1000, 3))
    T[2000] = [[0, 0, 0], [1, 0, 0], [0.5, math.sqrt(3.0) / 2, 0]]
    u, v = rng.random((2, 500))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    u, v = np.r_[u, 1 / 3], np.r_[v, 1 / 3]  # the centroid (the equilateral's circumcentre)
    P = T[:, None, 0] + u[None, :, None] * (T[:, None, 1] - T[:, None, 0])
    P += v[None, :, None] * (T[:, None, 2] - T[:, None, 0])
    near = np.linalg.norm(P[:, :, None] - T[:, None], axis=3).min(axis=2).max(axis=1)
    e = np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2).max(axis=1)
    assert np.all(near <= e / math.sqrt(3.0) * (1 + 1e-12))
    assert near[2000] == pytest.approx(1 / math.sqrt(3.0), rel=1e-9)


def test_node_points_and_blocked_order_are_numpys():
    from flexdrake.world.lattice_kernels import blocked_nonzero, node_points

    rng = np.random.default_rng(3)
    for dims in [(13, 7, 29), (1, 1, 5), (17, 16, 15)]:
        mask = rng.random(dims) < 0.3
        for b in (1, 4, 8, 32):
            got = blocked_nonzero(mask, b)
            assert np.array_equal(np.sort(got), np.flatnonzero(mask))  # each once
            blk = np.column_stack(np.unravel_index(got, dims)) // b
            key = np.ravel_multi_index(blk.T, [-(-n // b) for n in dims])
            assert np.all(np.diff(key) >= 0)  # block by block
        origin, h = rng.normal(size=3), 0.0371
        idx = np.flatnonzero(mask)
        want = (np.column_stack(np.unravel_index(idx, dims)) * h + origin).astype(np.float32)
        assert np.array_equal(node_points(idx, np.array(dims, np.int64), origin, h), want)


def test_closed_and_wound_is_the_sorted_edge_rule():
    """The compiled closed-and-wound test against numpy's (every directed edge once, and the
    reversed edges the same multiset) on closed meshes and broken copies of them."""
    import trimesh

    from flexdrake.world.lattice_kernels import closed_and_wound

    def rule(F):
        E = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        n = int(F.max()) + 1
        fwd = np.sort(E[:, 0] * n + E[:, 1])
        return bool(
            np.all(fwd[1:] != fwd[:-1]) and np.array_equal(fwd, np.sort(E[:, 1] * n + E[:, 0]))
        )

    rng = np.random.default_rng(4)
    two = trimesh.util.concatenate(
        [trimesh.creation.icosphere(2), trimesh.creation.box().apply_translation([3, 0, 0])]
    )
    cases = []
    for m in (trimesh.creation.icosphere(3), trimesh.creation.cylinder(0.3, 1.0), two):
        F = np.asarray(m.faces, np.int64)
        flip = F.copy()
        flip[rng.integers(len(F))] = flip[rng.integers(len(F))][::-1]
        one = F.copy()
        one[5] = one[5][::-1]  # one face turned: inconsistent
        cases += [F, F[rng.permutation(len(F))], F[1:], np.r_[F, F[:1]], flip, one]
        cases.append(np.r_[F, F[:2, ::-1]])  # two faces doubled, reversed: four on some edges
    got = [bool(closed_and_wound(np.ascontiguousarray(F), int(F.max()) + 1)) for F in cases]
    assert got == [rule(F) for F in cases]
    assert any(got) and not all(got)


def test_volume6_is_numpys():
    import trimesh

    from flexdrake.world.lattice_kernels import volume6

    rng = np.random.default_rng(6)
    for m in (trimesh.creation.icosphere(2, 0.7), trimesh.creation.box(extents=[1, 2, 3])):
        m.apply_translation(rng.normal(size=3))
        V, F = np.asarray(m.vertices), np.asarray(m.faces, np.int64)
        want = float(np.einsum("ij,ij->", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])))
        assert volume6(V, F) == pytest.approx(want, rel=1e-12)
        assert volume6(V, F) / 6.0 == pytest.approx(m.volume, rel=1e-9)
        assert volume6(V, F[:, ::-1].copy()) == pytest.approx(-want, rel=1e-12)
