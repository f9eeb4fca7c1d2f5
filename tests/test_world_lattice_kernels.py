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
    assert np.array_equal(occ, occ_np) and n_pts == n_np and cover == spacing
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
    assert d.max() <= spacing + 0.5 * math.sqrt(3.0) * h + 1e-9
