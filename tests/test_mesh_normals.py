"""Normals by the other sheet's rule (environment/prepare.py, ``neighbours_kdtree(sides=True)``)."""

from __future__ import annotations

import numpy as np

from flexdrake.environment import prepare

#: The rule's distance as shipped (the tests set it to 0 to compare).
OFF_M = prepare.OFF_PLANE_M


def _corner(seed=0):
    """A wall y = 0 sampled densely (1 cm grid) and a face x = 0 square to it sampled in
    vertical lines 9 cm apart (3 cm along), the first 2.5 cm from the wall (a partition's
    face seen at a slant, meeting the wall in a corner); 1 mm noise. Returns (points,
    number of wall points, the face's points (m, 3) without noise)."""
    rng = np.random.default_rng(seed)
    x, z = np.meshgrid(np.arange(0.0, 1.0, 0.01), np.arange(0.0, 1.0, 0.01))
    wall = np.c_[x.ravel(), np.zeros(x.size), z.ravel()]
    y, zz = np.meshgrid(0.025 + 0.09 * np.arange(5), np.arange(0.0, 1.0, 0.03))
    face = np.c_[np.zeros(y.size), y.ravel(), zz.ravel()]
    pts = np.concatenate([wall, face]) + 0.001 * rng.standard_normal((len(wall) + len(face), 3))
    return pts, len(wall), face


def test_a_sparse_face_by_a_dense_wall_keeps_its_own_normal(monkeypatch):
    pts, k, face = _corner()
    cos10 = np.cos(np.radians(10.0))
    first = (np.abs(face[:, 1] - 0.025) < 1e-9) & (face[:, 2] > 0.1) & (face[:, 2] < 0.9)

    def good(off_m):
        monkeypatch.setattr(prepare, "OFF_PLANE_M", off_m)
        h = prepare.neighbours_kdtree(pts, 50, 24, sides=True)
        assert (np.abs(h.normals[:k, 1]) >= cos10).all()  # the wall's are untouched
        return (np.abs(h.normals[k:][first, 0]) >= cos10).mean()

    # The first line's Ks neighbours are mostly the wall's, 2.5 cm off its plane and well
    # within 30 degrees of it: by the angle alone none of it gets the face's normal.
    assert good(0.0) < 0.05
    assert OFF_M > 0 and good(OFF_M) >= 0.3


def test_curved_surfaces_keep_their_normals(monkeypatch):
    # Pipes of 5 and 12.5 cm radius sampled at 1 cm: a row and its neighbours on a pipe are
    # alike (trusted flat or not), and only the flat neighbours of rows that are not are
    # dropped; the normals stay radial.
    rng = np.random.default_rng(1)
    for r in (0.05, 0.125):
        a, z = np.meshgrid(np.arange(0.0, 2 * np.pi, 0.01 / r), np.arange(0.0, 0.6, 0.01))
        p = np.c_[r * np.cos(a.ravel()), r * np.sin(a.ravel()), z.ravel()]
        p += 0.001 * rng.standard_normal(p.shape)
        out = []
        for off_m in (0.0, OFF_M):
            monkeypatch.setattr(prepare, "OFF_PLANE_M", off_m)
            out.append(prepare.neighbours_kdtree(p, 50, 24, sides=True).normals)
        radial = np.c_[np.cos(a.ravel()), np.sin(a.ravel()), np.zeros(a.size)]
        inner = (z.ravel() > 0.1) & (z.ravel() < 0.5)
        cos = np.abs(np.einsum("ij,ij->i", out[1], radial))[inner]
        assert (cos >= np.cos(np.radians(5.0))).mean() >= 0.99
        # Against the angle rule alone: at most 1 % of the rows moved, by at most 5 degrees.
        turn = np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", *out)), 0.0, 1.0)))
        assert (turn > 0.01).mean() <= 0.01 and turn.max() <= 5.0
