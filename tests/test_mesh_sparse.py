"""Patches on faces sampled too sparsely to triangulate (environment/sparse.py)."""

from __future__ import annotations

import numpy as np

from flexdrake.environment import sparse
from flexdrake.environment.quality import _scene, distance

#: A wall x = 0 from y = 0 to 1.6 m, z = 0 to 2.4 m, sampled in vertical scan lines.
LINE_GAP = 0.25
ALONG = 0.03
STATION = np.array([3.0, -5.0, 1.5])  # sees the wall at 70-80 degrees
CELL = 0.01


def _lines(ys, rng, noise=0.001):
    z = np.arange(0.0, 2.4 + 1e-9, ALONG)
    y, zz = np.meshgrid(ys, z, indexing="ij")
    p = np.column_stack([noise * rng.standard_normal(y.size), y.ravel(), zz.ravel()])
    return p


def _cloud(ys, seed=0):
    """(vertices, faces, normals): the wall's scan lines at ``ys`` (no face) and a small
    meshed floor square away from it (x 2-3 m), normals +x and +z."""
    rng = np.random.default_rng(seed)
    wall = _lines(ys, rng)
    floor = np.array([[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    v = np.concatenate([wall, floor])
    n = np.zeros_like(v)
    n[: len(wall), 0] = 1.0
    n[len(wall) :, 2] = 1.0
    k = len(wall)
    f = np.array([[k, k + 1, k + 2], [k, k + 2, k + 3]])
    return v, f, n, len(wall)


def _rays(v, n_wall, behind=None):
    """Rays from the station to each wall point (its grazing returns), and with
    ``behind`` (m, 3) rays to those points too."""
    ends = v[:n_wall]
    if behind is not None:
        ends = np.concatenate([ends, behind])
    return np.tile(STATION, (len(ends), 1)), ends


def _mesh(v, f, nv, nf):
    return _scene(np.concatenate([v, nv]), np.concatenate([f, nf]))


def _face_samples(y0, y1, seed=1, n=4000, z0=0.0, z1=2.4):
    rng = np.random.default_rng(seed)
    return np.column_stack([np.zeros(n), rng.uniform(y0, y1, n), rng.uniform(z0, z1, n)])


def _covered(mesh, y0, y1):
    """(share of the face y0..y1 within 10 mm of ``mesh``, share of it away from the lines'
    ends: z 0.1 to 2.3 m)."""
    whole = (distance(mesh, _face_samples(y0, y1)) <= 0.01).mean()
    inner = (distance(mesh, _face_samples(y0, y1, z0=0.1, z1=2.3)) <= 0.01).mean()
    return whole, inner


def _ends_loss(gap: float) -> float:
    """At the lines' ends the disc's closing leaves a bay at most r - sqrt(r^2 - g^2 / 4)
    deep over each gap g (r = CLOSE_M / 2), about 2/3 of g times that in area, at both
    ends of the 2.4 m lines: the share of the face between two lines it may leave open
    (less where the closings along the rows fill it)."""
    r = 0.5 * sparse.CLOSE_M
    bay = r - np.sqrt(r * r - 0.25 * gap * gap)
    return 2 * (2 / 3) * bay / 2.4


#: For lines LINE_GAP apart: 4.4 cm deep, 2.4 % of the face.
ENDS_LOSS = _ends_loss(LINE_GAP)


def test_scan_lines_far_apart_are_closed_on_their_plane():
    ys = np.arange(0.0, 1.6 + 1e-9, LINE_GAP)
    v, f, n, k = _cloud(ys)
    o, e = _rays(v, k)
    stats = {}
    nv, nf = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
    assert stats["sparse_patches"] == 1 and len(nf)
    # On the wall's plane only, facing the side its normals face (+x).
    assert np.abs(nv[:, 0]).max() < 0.005
    a, b, c = (nv[nf[:, i] - len(v)] for i in range(3))
    assert np.all(np.cross(b - a, c - a)[:, 0] > 0)
    # The face between the first and the last line within 10 mm: 99 % of it.
    whole, inner = _covered(_mesh(v, f, nv, nf), ys[0], ys[-1])
    assert inner >= 0.995 and whole >= 1.0 - ENDS_LOSS
    # Nothing beyond the points' outline by more than a cell's diagonal.
    assert nv[:, 1].min() >= ys[0] - 1.5 * CELL and nv[:, 1].max() <= ys[-1] + 1.5 * CELL
    assert nv[:, 2].min() >= -1.5 * CELL and nv[:, 2].max() <= 2.4 + 1.5 * CELL


def test_a_gap_wider_than_the_link_stays_open():
    # Two runs of lines with a 0.8 m doorway between them: two patches, the doorway open.
    ys = np.r_[np.arange(0.0, 0.5 + 1e-9, LINE_GAP), np.arange(1.3, 1.8 + 1e-9, LINE_GAP)]
    v, f, n, k = _cloud(ys)
    o, e = _rays(v, k)
    stats = {}
    nv, nf = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
    assert stats["sparse_patches"] == 2
    gap = _face_samples(0.5 + sparse.LINK_M / 2 + 2 * CELL, 1.3 - sparse.LINK_M / 2 - 2 * CELL)
    assert (distance(_mesh(v, f, nv, nf), gap) > 0.01).all()
    whole, inner = _covered(_mesh(v, f, nv, nf), 0.0, 0.5)
    assert inner >= 0.995 and whole >= 1.0 - ENDS_LOSS


def test_rays_through_the_lines_to_a_wall_behind_leave_it_open():
    # The "wall" is a row of posts: rays from the station reach a wall 1 m behind through
    # the gaps between its lines, so it is no surface.
    ys = np.arange(0.0, 1.6 + 1e-9, LINE_GAP)
    v, f, n, k = _cloud(ys)
    rng = np.random.default_rng(4)
    behind = np.column_stack(
        [np.full(20000, -1.0), rng.uniform(0, 4, 20000), rng.uniform(0, 2.4, 20000)]
    )
    o, e = _rays(v, k, behind)
    stats = {}
    _, nf = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
    assert stats["sparse_sets"] == 1 and stats["sparse_patches"] == 0 and len(nf) == 0


def test_points_on_the_mesh_and_curved_sets_make_no_patch():
    # The same lines, but a mesh already covers the wall: nothing to add.
    ys = np.arange(0.0, 1.6 + 1e-9, LINE_GAP)
    v, f, n, k = _cloud(ys)
    wall = np.array([[0.0, -0.1, -0.1], [0.0, 1.7, -0.1], [0.0, 1.7, 2.5], [0.0, -0.1, 2.5]])
    v2 = np.concatenate([v, wall])
    f2 = np.concatenate([f, len(v) + np.array([[0, 1, 2], [0, 2, 3]])])
    n2 = np.concatenate([n, np.tile([1.0, 0.0, 0.0], (4, 1))])
    o, e = _rays(v, k)
    stats = {}
    nv, _ = sparse.sparse_patches(v2, f2, n2, o, e, 0.02, CELL, len(v2), stats)
    assert len(nv) == 0
    # Lines on a cylinder of radius 0.3 m (a tank's side), normals radial: not flat.
    ang = np.linspace(0.0, np.pi, 9)
    z = np.arange(0.0, 2.4 + 1e-9, ALONG)
    a, zz = np.meshgrid(ang, z, indexing="ij")
    p = np.column_stack([0.3 * np.cos(a.ravel()), 0.3 * np.sin(a.ravel()), zz.ravel()])
    nrm = np.column_stack([np.cos(a.ravel()), np.sin(a.ravel()), np.zeros(a.size)])
    vv = np.concatenate([p, v[k:]])
    nn = np.concatenate([nrm, n[k:]])
    ff = f - k + len(p)
    stats = {}
    nv, _ = sparse.sparse_patches(vv, ff, nn, o[:1], e[:1], 0.02, CELL, len(vv), stats)
    assert len(nv) == 0


def test_lines_whose_normals_are_square_to_them_only_are_closed():
    # A point of a scan line far from the next has its Ks nearest on its own line: its
    # normal is any direction square to the line. Here each line's normals are turned
    # about the line (vertical) by up to 75 degrees off the wall's +x, most over 20
    # degrees off: they neither link nor agree with the plane. The points' own PCA over
    # LINK_M (across the lines) gives the wall's normal back.
    ys = np.arange(0.0, 1.6 + 1e-9, LINE_GAP)
    v, f, n, k = _cloud(ys)
    rng = np.random.default_rng(5)
    turn = np.radians(rng.uniform(-75.0, 75.0, k))
    n[:k] = np.column_stack([np.cos(turn), np.sin(turn), np.zeros(k)])
    assert (n[:k, 0] >= np.cos(np.radians(sparse.NORMAL_DEG))).mean() < 0.5
    got = sparse._set_normals(v[:k], n[:k])
    # Noise 1 mm over lines 0.3 m and more long: the plane within a degree.
    assert (got[:, 0] >= np.cos(np.radians(1.0))).mean() >= 0.99
    o, e = _rays(v, k)
    stats = {}
    nv, nf = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
    assert stats["sparse_patches"] == 1
    assert np.abs(nv[:, 0]).max() < 0.005
    whole, inner = _covered(_mesh(v, f, nv, nf), ys[0], ys[-1])
    assert inner >= 0.995 and whole >= 1.0 - ENDS_LOSS


def test_the_gap_to_a_meshed_line_is_closed():
    # The outer line (y = 1.6 m) is meshed with the surface beside it (a strip of faces
    # 2 cm wide); the loose lines end at y = 1.25 m: the gap of 0.35 m between them is
    # one the closing fills (up to CLOSE_M), so the patch reaches the meshed line.
    ys = np.arange(0.0, 1.25 + 1e-9, LINE_GAP)
    v, f, n, k = _cloud(ys)
    z = np.arange(0.0, 2.4 + 1e-9, ALONG)
    strip = np.concatenate(
        [np.column_stack([np.zeros_like(z), np.full_like(z, y), z]) for y in (1.6, 1.62)]
    )
    m = len(z)
    a = np.arange(m - 1)
    sf = np.concatenate([np.c_[a, a + m, a + 1], np.c_[a + 1, a + m, a + m + 1]]) + len(v)
    v2 = np.concatenate([v, strip])
    f2 = np.concatenate([f, sf])
    n2 = np.concatenate([n, np.tile([1.0, 0.0, 0.0], (len(strip), 1))])
    o, e = _rays(v2, k)
    stats = {}
    nv, nf = sparse.sparse_patches(v2, f2, n2, o, e, 0.02, CELL, len(v2), stats)
    assert stats["sparse_patches"] == 1
    assert np.abs(nv[:, 0]).max() < 0.005
    whole, inner = _covered(_mesh(v2, f2, nv, nf), 1.25, 1.6)
    assert inner >= 0.995 and whole >= 1.0 - _ends_loss(0.35)
    # Not beyond the meshed line by more than a cell and a half.
    assert nv[:, 1].max() <= 1.62 + 1.5 * CELL


def _grid(xs, y, z1, k0):
    """Vertices and faces of a meshed face y = ``y`` over the columns ``xs`` (metres),
    z 0 to ``z1`` in ALONG steps, numbered from ``k0``."""
    z = np.arange(0.0, z1 + 1e-9, ALONG)
    x, zz = np.meshgrid(xs, z, indexing="ij")
    v = np.column_stack([x.ravel(), np.full(x.size, y), zz.ravel()])
    m = len(z)
    a = (np.arange(len(xs) - 1)[:, None] * m + np.arange(m - 1)[None]).ravel()
    f = np.concatenate([np.c_[a, a + m, a + 1], np.c_[a + 1, a + m, a + m + 1]]) + k0
    return v, f


def test_a_few_lines_meshed_apart_from_the_surfaces_beside_them_are_carried_to_them(
    monkeypatch,
):
    # A cabinet's side x = 0 (facing +x), y 0 to 0.45 m, z 0 to 1.95 m, seen at 84 degrees:
    # three scan lines (y = 0.09, 0.20, 0.33 m) meshed among themselves, one piece with no
    # face to the cabinet's front (y = 0, facing -y, meshed up to x = -5 mm) or to the wall
    # it stands against (y = 0.45 m, facing -y, meshed from x = 4 mm): gaps of 9 and 12 cm,
    # as wide as those between loose lines, are left open on the side's plane.
    top = 1.95
    z = np.arange(0.0, top + 1e-9, ALONG)
    lines = [np.column_stack([np.zeros_like(z), np.full_like(z, y), z]) for y in (0.09, 0.2, 0.33)]
    m = len(z)
    a = np.arange(m - 1)
    band = np.concatenate([np.c_[a, a + m, a + 1], np.c_[a + 1, a + m, a + m + 1]])
    side = np.concatenate(lines)
    sf = np.concatenate([band, band + m])
    # The front and the wall: more vertices each than a piece taken as a set has.
    front, ff = _grid(np.linspace(-1.5, -0.005, 51), 0.0, top, len(side))
    wall, wf = _grid(np.linspace(0.004, 1.0, 34), 0.45, top, len(side) + len(front))
    assert min(len(front), len(wall)) > sparse.ISLAND_MAX
    v = np.concatenate([side, front, wall])
    f = np.concatenate([sf, ff, wf])
    n = np.zeros_like(v)
    n[: len(side), 0] = 1.0
    n[len(side) :, 1] = -1.0
    station = np.array([0.25, -2.5, 1.0])
    o, e = np.tile(station, (len(v), 1)), v
    before = sparse.ISLAND_MAX
    for cap in (0, before):
        monkeypatch.setattr(sparse, "ISLAND_MAX", cap)
        stats = {}
        nv, nf = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
        samples = _face_samples(0.0, 0.45, z0=0.0, z1=top)
        covered = (distance(_mesh(v, f, nv, nf), samples) <= 0.01).mean()
        if cap == 0:
            # Without the pieces, only the lines' band (24 cm of the 45) and 10 mm on
            # either side of it, of the front and of the wall (binomial s.d. of 4000
            # samples: 0.8 %).
            assert stats["sparse_patches"] == 0 and covered <= (0.24 + 0.04) / 0.45 + 0.025
    assert stats["sparse_patches"] == 1
    # The whole side within 10 mm (the closing keeps the outline to within a cell).
    assert covered >= 0.99
    # On the side's plane, facing +x, nothing past the front, the wall or the top by more
    # than a cell and a half.
    assert np.abs(nv[:, 0]).max() < 0.005
    p, q, r = (nv[nf[:, i] - len(v)] for i in range(3))
    assert np.all(np.cross(q - p, r - p)[:, 0] > 0)
    assert nv[:, 1].min() >= -1.5 * CELL and nv[:, 1].max() <= 0.45 + 1.5 * CELL
    assert nv[:, 2].min() >= -1.5 * CELL and nv[:, 2].max() <= top + 1.5 * CELL


def test_the_closings_agree_with_scipys():
    # The disc's closing by distance transforms and a segment's by shifted copies give
    # scipy's binary_closing, cell for cell (points kept a disc's radius off the border).
    from scipy import ndimage

    rng = np.random.default_rng(2)
    for r in (4, 13, 20):
        g = np.zeros((160, 90), dtype=bool)
        at = rng.integers(r + 1, [160 - r - 1, 90 - r - 1], size=(60, 2))
        g[at[:, 0], at[:, 1]] = True
        g[40:120:11, 30:60] = True
        a, b = np.mgrid[-r : r + 1, -r : r + 1]
        assert np.array_equal(
            ndimage.binary_closing(g, a * a + b * b <= r * r), sparse._close_disc(g, r)
        )
        t = np.arange(-r, r + 1)
        for ang in np.radians([0.0, 22.5, 45.0, 112.5]):
            off = np.c_[np.rint(r + t * np.cos(ang)), np.rint(r + t * np.sin(ang))].astype(int)
            seg = np.zeros((2 * r + 1, 2 * r + 1), dtype=bool)
            seg[off[:, 0], off[:, 1]] = True
            want = ndimage.binary_closing(g, seg)
            assert np.array_equal(want, sparse._close_along(g, np.unique(off - r, axis=0)))


def test_pieces_of_curved_surfaces_make_no_patch(monkeypatch):
    # A strip of a pipe (radius 0.14 m, 12 cm wide: its faces turn by 50 degrees) meshed
    # apart from the rest, and a cap of a sphere (radius 1.5 m, 0.3 m across, its faces
    # within 6 degrees of its plane) with the sphere's points beside it bending away: no
    # set, no patch (a flat patch there would lie up to 14 mm off the surface).
    z = np.arange(0.0, 1.5 + 1e-9, 0.15)  # sparsely meshed, as the planar merge leaves it
    ang = np.linspace(-0.43, 0.43, 4)
    cols = [np.column_stack([0.14 * np.cos(a) + 0 * z, 0.14 * np.sin(a) + 0 * z, z]) for a in ang]
    m = len(z)
    a = np.arange(m - 1)
    band = np.concatenate([np.c_[a, a + m, a + 1], np.c_[a + 1, a + m, a + m + 1]])
    v = np.concatenate(cols)
    f = np.concatenate([band + i * m for i in range(len(ang) - 1)])
    n = v * [1.0, 1.0, 0.0] / 0.14
    o, e = np.tile([2.0, 0.0, 0.7], (len(v), 1)), v
    stats = {}
    nv, _ = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
    assert stats["sparse_sets"] == 0 and len(nv) == 0
    # The cap: a few vertices (sparsely meshed, as the planar merge leaves it) at z up to
    # the top of the sphere, the sphere's loose points around it out to 0.6 m.
    rng = np.random.default_rng(6)
    r = 1.5

    def on_sphere(rho, phi):
        return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), np.sqrt(r * r - rho * rho)])

    rim = on_sphere(np.full(8, 0.15), np.linspace(0, 2 * np.pi, 8, endpoint=False))
    cap = np.concatenate([on_sphere(np.zeros(1), np.zeros(1)), rim])
    cf = np.array([[0, 1 + i, 1 + (i + 1) % 8] for i in range(8)])
    rho = 0.6 * np.sqrt(rng.uniform(0.0, 1.0, 4000))
    around = on_sphere(rho, rng.uniform(0.0, 2 * np.pi, 4000))
    v2 = np.concatenate([cap, around])
    n2 = v2 / r
    o2, e2 = np.zeros((len(v2), 3)), v2
    stats = {}
    nv, _ = sparse.sparse_patches(v2, cf, n2, o2, e2, 0.02, CELL, len(v2), stats)
    assert len(nv) == 0
    # The same cap on a plane (the points around it flat): a set of its own, besides the
    # loose points' (when it does not take them in: ``GROW_M`` 0).
    monkeypatch.setattr(sparse, "GROW_M", 0.0)
    flat = np.column_stack([v2[:, 0], v2[:, 1], np.full(len(v2), r)])
    nf = np.tile([0.0, 0.0, 1.0], (len(v2), 1))
    above = np.tile([0.0, 0.0, 3.0], (len(v2), 1))
    counts = []
    for cap_max in (0, sparse.ISLAND_MAX):
        monkeypatch.setattr(sparse, "ISLAND_MAX", cap_max)
        stats = {}
        sparse.sparse_patches(flat, cf, nf, above, flat, 0.02, CELL, len(v2), stats)
        counts.append(stats["sparse_sets"])
    assert counts[1] == counts[0] + 1
