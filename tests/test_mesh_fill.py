"""The fill stage's shortcuts give what the full computation gives (fill.py)."""

import numpy as np

from flexdrake.environment import fill


def _grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """An n x n grid of unit squares (two faces each, counter-clockwise about +z)."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    v = np.c_[i.ravel(), j.ravel(), np.zeros(i.size)].astype(float)
    a = (i[:-1, :-1] * (n + 1) + j[:-1, :-1]).ravel()
    b, c, d = a + (n + 1), a + (n + 1) + 1, a + 1
    return v, np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])


def _edge_counts(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return counts


def test_boundary_reports_an_edge_with_three_faces():
    _, faces = _grid(3)
    _, manifold = fill._boundary(faces)
    assert manifold
    extra = np.array([[faces[0, 1], faces[0, 2], 15]])  # a third face on an inner edge
    edges, manifold = fill._boundary(np.concatenate([faces, extra]))
    assert not manifold
    # The grid's rim (12 edges), the extra face's two other edges, and one half-edge of the
    # inner edge (the extra face runs it the way a grid face does: one of the two is left).
    assert len(edges) == 12 + 2 + 1


def test_accept_on_the_faces_near_the_new_ones_is_the_full_computation():
    rng = np.random.default_rng(3)
    v, faces = _grid(12)
    # Holes: squares taken out here and there.
    drop = rng.choice(len(faces) // 2, 30, replace=False)
    keep = np.ones(len(faces), dtype=bool)
    keep[drop] = keep[drop + len(faces) // 2] = False
    faces = faces[keep]
    edges = fill.boundary_edges(faces)
    # Proposals on the open edges, both ways round (some give an edge a third face, some
    # repeat a half-edge), with random priorities, and a few twice.
    third = rng.integers(0, len(v), len(edges))
    new = np.c_[edges[:, 1], edges[:, 0], third]
    new = np.concatenate([new, new[:, [1, 0, 2]], new[:40]])
    new = new[(new[:, 2] != new[:, 0]) & (new[:, 2] != new[:, 1])]
    prio = rng.random(len(new))
    prio[-20:] = prio[:20]  # ties
    full, p_full = fill._accept(faces, new, prio, manifold=False)
    near, p_near = fill._accept(faces, new, prio, manifold=True)
    assert len(full) > 0
    np.testing.assert_array_equal(near, full)
    np.testing.assert_array_equal(p_near, p_full)
    # And the result keeps the mesh edge-manifold, no half-edge run twice.
    both = np.concatenate([faces, full])
    assert _edge_counts(both).max() <= 2
    half = np.concatenate([both[:, [0, 1]], both[:, [1, 2]], both[:, [2, 0]]])
    assert len(np.unique(half, axis=0)) == len(half)
