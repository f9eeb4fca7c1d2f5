"""The planar patches of the shadow stage (flexdrake.environment.planes, step 10 of
flexdrake.environment.shadow): a hole that joins a floor and a wall is closed on the floor's
plane and the wall's, never across the free space between them, and where rays crossed the
floor's part, that part stays open."""

from __future__ import annotations

import numpy as np

from flexdrake.environment import planes as P
from flexdrake.environment import quality as Q
from flexdrake.environment import shadow as S

STEP = 0.05  # metres, the grid of the test mesh
HOLE_FLOOR = (0.5, 2.0, 0.3, 1.7)  # x0, x1, y0, y1 of the floor's part of the hole
HOLE_WALL_Z = 1.2  # the wall's part: the same y, z from 0 to this


def _corner():
    """A floor (z = 0, x and y in 0..2 m, normal +z) and a wall (x = 2, y in 0..2, z in
    0..1.5, normal -x) sharing the crease, with one hole across the crease; (vertices,
    faces)."""
    key, verts, faces = {}, [], []

    def vid(p):
        k = tuple(np.round(np.asarray(p) / STEP).astype(int))
        if k not in key:
            key[k] = len(verts)
            verts.append(np.asarray(p, float))
        return key[k]

    x0, x1, y0, y1 = HOLE_FLOOR
    n = round(2.0 / STEP)
    for i in range(n):
        for j in range(n):
            cx, cy = (i + 0.5) * STEP, (j + 0.5) * STEP
            if x0 < cx < x1 and y0 < cy < y1:
                continue
            a, b = vid((i * STEP, j * STEP, 0)), vid(((i + 1) * STEP, j * STEP, 0))
            c, d = vid(((i + 1) * STEP, (j + 1) * STEP, 0)), vid((i * STEP, (j + 1) * STEP, 0))
            faces += [(a, b, c), (a, c, d)]
    for j in range(n):
        for k in range(round(1.5 / STEP)):
            cy, cz = (j + 0.5) * STEP, (k + 0.5) * STEP
            if y0 < cy < y1 and cz < HOLE_WALL_Z:
                continue
            a, b = vid((2.0, j * STEP, k * STEP)), vid((2.0, j * STEP, (k + 1) * STEP))
            c = vid((2.0, (j + 1) * STEP, (k + 1) * STEP))
            d = vid((2.0, (j + 1) * STEP, k * STEP))
            faces += [(a, b, c), (a, c, d)]  # counter-clockwise in (z, y): normal -x
    return np.asarray(verts), np.asarray(faces, dtype=np.int64)


def _rays_to_the_rest(v, station):
    """Rays from ``station`` to every vertex of the mesh outside the hole (none crosses it)."""
    return np.repeat(station[None], len(v), axis=0), v


def _run(v, f, origins, ends):
    nv, nf, stats = S.close_shadows(v, f, origins, ends, 0.25, STEP, flat_max_m=3.0)
    return np.concatenate([v, nv]), nf, stats


def _samples(rng, n):
    """Points of the true surface in the hole: floor part and wall part, (n, 3) each."""
    x0, x1, y0, y1 = HOLE_FLOOR
    floor = np.c_[rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), np.zeros(n)]
    wall = np.c_[np.full(n, 2.0), rng.uniform(y0, y1, n), rng.uniform(0.0, HOLE_WALL_Z, n)]
    return floor, wall


def test_a_hole_across_a_crease_is_closed_on_its_two_planes_only():
    v, f = _corner()
    station = np.array([0.4, 1.0, 1.0])
    allv, nf, stats = _run(v, f, *_rays_to_the_rest(v, station))
    assert stats["shadow_plane_closed"] >= 2
    patch = nf[np.isin(nf, np.arange(len(v)), invert=True).all(axis=1)]
    pv = allv[np.unique(patch)]
    # Every vertex of the patches on the floor's plane or the wall's (within float error):
    # no face through the free space between them.
    off = np.minimum(np.abs(pv[:, 2]), np.abs(pv[:, 0] - 2.0))
    assert off.max() < 1e-6
    # ... and none beyond the hole by more than the band of one grid cell along the rim.
    cell = max(S.PATCH_CELL * STEP, S.PATCH_CELL_M)
    x0, x1, y0, y1 = HOLE_FLOOR
    pad = cell * np.sqrt(2) + 1e-9
    assert (pv[:, 1] >= y0 - pad).all() and (pv[:, 1] <= y1 + pad).all()
    on_floor = np.abs(pv[:, 2]) < 1e-6
    assert (pv[on_floor, 0] >= x0 - pad).all() and (pv[on_floor, 0] <= x1 + pad).all()
    assert (pv[~on_floor, 2] <= HOLE_WALL_Z + pad).all()
    # The true surface of the hole within 10 mm of the mesh, up to the crease (whose
    # vertices face neither plane: each patch goes on to where its plane meets the other).
    import trimesh

    mesh = trimesh.Trimesh(allv, np.concatenate([f, nf]), process=False)
    floor, wall = _samples(np.random.default_rng(3), 4000)
    for pts in (floor, wall):
        d = Q.distance(Q.raycaster(mesh), pts)
        assert (d <= Q.TOL_M).mean() >= 0.99


def test_rays_through_the_floors_part_leave_it_open():
    v, f = _corner()
    station = np.array([0.4, 1.0, 1.0])
    origins, ends = _rays_to_the_rest(v, station)
    # The floor's part is an opening (a pit): rays from the station pass it (all over it,
    # 5 cm from its rim and more) to returns 1 m below.
    x0, x1, y0, y1 = HOLE_FLOOR
    gx, gy = np.meshgrid(
        np.linspace(x0 + 0.05, x1 - 0.1, 12), np.linspace(y0 + 0.05, y1 - 0.05, 12)
    )
    through = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    below = 2.0 * through - station  # the station is 1 m above the floor
    origins = np.r_[origins, np.repeat(station[None], len(below), axis=0)]
    ends = np.r_[ends, below]
    allv, nf, stats = _run(v, f, origins, ends)
    assert stats["shadow_plane_patches"] == 2 and stats["shadow_plane_closed"] == 1
    patch = nf[np.isin(nf, np.arange(len(v)), invert=True).all(axis=1)]
    pv = allv[np.unique(patch)]
    # No patch on the floor's part; the wall's part closed.
    inside = (pv[:, 0] > x0 + 0.1) & (pv[:, 0] < x1 - 0.1) & (np.abs(pv[:, 2]) < 1e-6)
    assert not inside.any()
    assert (np.abs(pv[:, 0] - 2.0) < 1e-6).sum() > 0
    # Each ray into the pit still passes the mesh.
    import trimesh

    mesh = trimesh.Trimesh(allv, np.concatenate([f, nf]), process=False)
    d = below - station
    t = Q.cast(
        Q.raycaster(mesh),
        np.repeat(station[None], len(d), axis=0),
        d / np.linalg.norm(d, axis=1)[:, None],
    )
    assert (t > np.linalg.norm(d, axis=1) - 0.02).all()


def test_winding_counts_the_turns_of_a_polygon_about_grid_points():
    # A square traced twice (winding 2 inside), and an L-shaped hexagon (1 inside, 0 in its
    # notch): against the even/odd count of crossings per edge.
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    xs, ys = np.meshgrid(np.linspace(-0.45, 1.45, 20), np.linspace(-0.45, 1.45, 20))
    g = np.c_[xs.ravel(), ys.ravel()]
    inside = (g > 0).all(axis=1) & (g < 1).all(axis=1)
    assert (P.winding(g, np.r_[sq, sq]) == 2 * inside).all()
    assert (P.winding(g, sq[::-1]) == -inside.astype(int)).all()
    ell = np.array([[0, 0], [1, 0], [1, 0.5], [0.5, 0.5], [0.5, 1], [0, 1]], float)
    in_ell = inside & ~((g[:, 0] > 0.5) & (g[:, 1] > 0.5))
    assert (P.winding(g, ell) == in_ell).all()


def _corner_loop(k=41):
    """A hole along a ceiling-wall corner (ceiling z = 2.94 m, normal -z; wall y = 3.08 m,
    normal -y), 2 m long: the ceiling seen up to y = 2.6, the wall down to z = 2.52, joined
    at the ends through the corner by vertices whose normals face neither plane (a rounded
    crease); (vertices, normals, loop)."""
    x = np.linspace(0.0, 2.0, k)
    ceil = np.c_[x, np.full(k, 2.6), np.full(k, 2.94)]
    wall = np.c_[x[::-1], np.full(k, 3.08), np.full(k, 2.52)]
    corner = np.array([0.0, 3.08, 2.94])

    def end(a, b):  # from a through the corner to b, ends excluded
        s = np.linspace(0.0, 1.0, 5)[1:, None]
        return np.r_[a + s * (corner - a), corner + s[:-1] * (b - corner)]

    end1 = end(ceil[-1], wall[0])
    end1[:, 0] = 2.0
    end2 = end(wall[-1], ceil[0])
    end2[:, 0] = 0.0
    v = np.r_[ceil, end1, wall, end2]
    diag = np.array([0.0, -1.0, -1.0]) / np.sqrt(2)
    n = np.r_[
        np.tile([0.0, 0.0, -1.0], (k, 1)),
        np.tile(diag, (len(end1), 1)),
        np.tile([0.0, -1.0, 0.0], (k, 1)),
        np.tile(diag, (len(end2), 1)),
    ]
    return v, n, np.arange(len(v))


def test_a_corner_strip_is_closed_on_both_planes_to_where_they_meet():
    import trimesh

    v, n, loop = _corner_loop()
    cell = 0.01
    patches = P.plane_patches(v, n, loop, cell, 3.0)
    # The two planes' patches to the corner (and the strips from their runs to it).
    assert len([pt for pt in patches if pt.fallback is not None]) == 2
    assert all(pt.corner for pt in patches)
    meshes = []
    for pt in patches:
        pv, pf = P.cell_faces(pt)
        on_ceiling = np.abs(pv[:, 2] - 2.94).max() < 1e-9
        on_wall = np.abs(pv[:, 1] - 3.08).max() < 1e-9
        assert on_ceiling != on_wall  # each patch on one of the planes, whole
        # Facing the room (the runs' normals).
        fn = np.cross(pv[pf[:, 1]] - pv[pf[:, 0]], pv[pf[:, 2]] - pv[pf[:, 0]])
        assert (fn @ (np.array([0, 0, -1.0]) if on_ceiling else np.array([0, -1.0, 0])) > 0).all()
        meshes.append(trimesh.Trimesh(pv, pf, process=False))
    mesh = trimesh.util.concatenate(meshes)
    rng = np.random.default_rng(5)
    m = 3000
    ceiling = np.c_[rng.uniform(0, 2, m), rng.uniform(2.6, 3.08, m), np.full(m, 2.94)]
    wall = np.c_[rng.uniform(0, 2, m), np.full(m, 3.08), rng.uniform(2.52, 2.94, m)]
    for pts in (ceiling, wall):
        assert (Q.distance(Q.raycaster(mesh), pts) <= Q.TOL_M).mean() >= 0.99
    # Nothing past the corner or the runs by more than a cell's diagonal.
    allv = mesh.vertices
    pad = cell * np.sqrt(2) + 1e-9
    assert allv[:, 1].max() <= 3.08 + pad and allv[:, 1].min() >= 2.6 - pad
    assert allv[:, 2].max() <= 2.94 + pad and allv[:, 2].min() >= 2.52 - pad


def test_corner_feet_only_in_a_concave_corner():
    # A ceiling's points and a wall's (as above) meet in a concave corner; a box's top
    # (normal +z) and its side (normal +y, the box behind it) in a convex edge.
    top = np.c_[np.linspace(0, 1, 5), np.full(5, 0.5), np.full(5, 1.0)]
    side = np.c_[np.linspace(0, 1, 5), np.full(5, 1.0), np.full(5, 0.6)]
    up, north = np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
    feet = P.corner_feet(top, top[0], -up, side, side[0], -north)  # ceiling-wall: concave
    assert np.allclose(feet, np.c_[top[:, 0], np.full(5, 1.0), np.full(5, 1.0)])
    assert len(P.corner_feet(top, top[0], up, side, side[0], north)) == 0  # convex edge
    assert len(P.corner_feet(top, top[0], -up, top + 0.3, top[0] + 0.3, -up)) == 0  # parallel


def test_corner_feet_when_the_other_run_lies_along_the_corner():
    # The wall is meshed up to the ceiling: its run of the loop is the wall's top edge, on
    # the corner's line (5 mm under the ceiling), in front of the ceiling by less than
    # PLANE_TOL_M. The corner is concave all the same: the ceiling's points lie in front
    # of the wall, and the wall's are not behind the ceiling.
    top = np.c_[np.linspace(0, 1, 5), np.full(5, 0.5), np.full(5, 1.0)]
    edge = np.c_[np.linspace(0, 1, 5), np.full(5, 1.0), np.full(5, 0.995)]
    up, north = np.array([0, 0, 1.0]), np.array([0, 1.0, 0])
    feet = P.corner_feet(top, top[0], -up, edge, edge[0], -north)
    assert np.allclose(feet, np.c_[top[:, 0], np.full(5, 1.0), np.full(5, 1.0)])
    # A box's edge with its side's run along the edge: the top (normal +z) lies behind
    # the side (normal -y, the box beyond y = 1), whichever is taken first: convex.
    box_top = np.c_[np.linspace(0, 1, 5), np.full(5, 1.3), np.full(5, 1.0)]
    side_edge = np.c_[np.linspace(0, 1, 5), np.full(5, 1.0), np.full(5, 0.995)]
    assert len(P.corner_feet(box_top, box_top[0], up, side_edge, side_edge[0], -north)) == 0
    assert len(P.corner_feet(side_edge, side_edge[0], -north, box_top, box_top[0], up)) == 0


def _quads(verts_key, verts, faces, origin, du, dv, nu, nv, skip):
    """Grid faces of the rectangle origin + i du + j dv (i < nu, j < nv), counter-clockwise
    in (du, dv), but for the cells whose centre ``skip(centre)`` holds."""

    def vid(p):
        k = tuple(np.round(np.asarray(p) / 1e-6).astype(np.int64))
        if k not in verts_key:
            verts_key[k] = len(verts)
            verts.append(np.asarray(p, float))
        return verts_key[k]

    for i in range(nu):
        for j in range(nv):
            if skip(origin + (i + 0.5) * du + (j + 0.5) * dv):
                continue
            a, b = vid(origin + i * du + j * dv), vid(origin + (i + 1) * du + j * dv)
            c, d = vid(origin + (i + 1) * du + (j + 1) * dv), vid(origin + i * du + (j + 1) * dv)
            faces += [(a, b, c), (a, c, d)]


def test_a_wall_patch_is_not_cancelled_by_a_parallel_face_on_the_loop():
    # A blind cone's hole in the corner of a narrow room: the floor (z = 0, x 0.8-2 m),
    # the wall (x = 2, normal -x) up to 1.2 m and a partition opposite (x = 0.8, normal
    # +x, 1.2 m in front of the wall) up to 0.5 m, all over y 0.3-1.7 m, as one loop. Seen
    # square to the wall, the partition's rim overlaps the wall's hole below 0.5 m.
    key, verts, faces = {}, [], []
    s = STEP
    y0, y1 = 0.3, 1.7
    ex, ey, ez = np.eye(3) * s
    _quads(
        key,
        verts,
        faces,
        np.array([0.8, 0, 0]),
        ex,
        ey,
        round(1.2 / s),
        round(2 / s),
        lambda c: y0 < c[1] < y1,
    )  # floor, normal +z
    _quads(
        key,
        verts,
        faces,
        np.array([2.0, 0, 0]),
        ez,
        ey,
        round(1.5 / s),
        round(2 / s),
        lambda c: y0 < c[1] < y1 and c[2] < 1.2,
    )  # wall, normal -x
    _quads(
        key,
        verts,
        faces,
        np.array([0.8, 0, 0]),
        ey,
        ez,
        round(2 / s),
        round(1.5 / s),
        lambda c: y0 < c[1] < y1 and c[2] < 0.5,
    )  # partition, normal +x
    v, f = np.asarray(verts), np.asarray(faces, dtype=np.int64)
    station = np.array([1.4, 1.0, 1.4])
    allv, nf, _ = _run(v, f, *_rays_to_the_rest(v, station))
    import trimesh

    mesh = trimesh.Trimesh(allv, np.concatenate([f, nf]), process=False)
    rng = np.random.default_rng(4)
    wall = np.c_[np.full(4000, 2.0), rng.uniform(y0, y1, 4000), rng.uniform(0.0, 1.2, 4000)]
    low = wall[:, 2] < 0.5
    d = Q.distance(Q.raycaster(mesh), wall)
    assert (d[low] <= Q.TOL_M).mean() >= 0.99 and (d <= Q.TOL_M).mean() >= 0.99


def _chamfered_corner_loop(step=0.03):
    """The loop of a hole in a concave vertical corner: a partition x = 0 (normal +x,
    meshed for y >= 0.09 m) and a wall y = 0 (normal +y, meshed for x >= 0.025 m; the
    faces the triangulation laid across the crease cut it), z 0.2 to 1.6 m; run as the
    faces run their edges: down the partition's rim, across the foot, up the wall's rim,
    back across the top. (vertices (L, 3), normals (L, 3), loop (L,))."""
    z = np.arange(0.2, 1.6 + 1e-9, step)
    k = 4
    across = np.linspace(0.0, 1.0, k + 2)[1:-1]
    part = np.c_[np.zeros_like(z), np.full_like(z, 0.09), z][::-1]
    wall = np.c_[np.full_like(z, 0.025), np.zeros_like(z), z]
    foot = np.c_[0.025 * across, 0.09 * (1 - across), np.full(k, 0.2)]
    top = np.c_[0.025 * (1 - across), 0.09 * across, np.full(k, 1.6)]
    v = np.concatenate([part, foot, wall, top])
    diag = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    n = np.concatenate(
        [
            np.tile([1.0, 0.0, 0.0], (len(z), 1)),
            np.tile(diag, (k, 1)),
            np.tile([0.0, 1.0, 0.0], (len(z), 1)),
            np.tile(diag, (k, 1)),
        ]
    )
    return v, n, np.arange(len(v))


def test_a_corner_cut_by_the_faces_across_its_crease_is_closed_to_its_line(monkeypatch):
    # The loop passes the corner's line 2.5 cm off the partition (the wall's rim), never
    # within 2 cm of both planes: the surfaces seen on the two planes go on to the line
    # where they meet, the partition's 9 cm and the wall's 2.5 cm.
    v, n, loop = _chamfered_corner_loop()
    cell = 0.005
    rng = np.random.default_rng(3)
    m = 3000
    part = np.c_[np.zeros(m), rng.uniform(0.0, 0.09, m), rng.uniform(0.2, 1.6, m)]
    wall = np.c_[rng.uniform(0.0, 0.025, m), np.zeros(m), rng.uniform(0.2, 1.6, m)]
    for near in (0.02, P.CORNER_NEAR_M):
        monkeypatch.setattr(P, "CORNER_NEAR_M", near)
        patches = P.plane_patches(v, n, loop, cell, 3.0)
        meshes = [P.cell_faces(pt) for pt in patches]
        if near == 0.02:  # taken as not coming to the corner: the band is left open
            got = [Q.distance(Q._scene(*pv_pf), part) for pv_pf in meshes]
            assert not got or (np.min(got, axis=0) <= Q.TOL_M).mean() < 0.5
    assert meshes
    pv = np.concatenate([x[0] for x in meshes])
    off = np.minimum(np.abs(pv[:, 0]), np.abs(pv[:, 1]))
    assert off.max() < 1e-9  # every vertex on the partition's plane or the wall's
    for pts in (part, wall):
        d = np.min([Q.distance(Q._scene(*x), pts) for x in meshes], axis=0)
        assert (d <= Q.TOL_M).mean() >= 0.99
    # Nothing past the corner, the rims or the top and foot by more than a cell's diagonal.
    pad = cell * np.sqrt(2) + 1e-9
    assert pv[:, 0].min() >= -pad and pv[:, 1].min() >= -pad
    assert pv[:, 0].max() <= 0.025 + pad and pv[:, 1].max() <= 0.09 + pad
    assert pv[:, 2].min() >= 0.2 - pad and pv[:, 2].max() <= 1.6 + pad


def test_corner_strips_go_from_a_run_to_the_corner_only_into_the_hole():
    # A partition's rim (x = 0, y = 0.3 m, z 0 to 1 m) and a wall y = 0: the strip from
    # the rim to the corner's line covers y 0..0.3 m; the rim of faces that lie between it
    # and the corner (into the hole pointing away, +y) gives none; nor does one farther
    # from the corner than CORNER_MAX_M.
    z = np.linspace(0.0, 1.0, 21)
    run = np.c_[np.zeros_like(z), np.full_like(z, 0.3), z]
    na, nb = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    u, w = P.plane_axes(na)
    c = run[0]
    cell = 0.01
    got = P.corner_strips(run, np.tile(-nb, (len(z), 1)), na, nb, np.zeros(3), u, w, c, cell, 3.0)
    assert len(got) == 1
    pt = P.Patch(c, u, w, *got[0], corner=True)
    pv, pf = P.cell_faces(pt)
    rng = np.random.default_rng(1)
    band = np.c_[np.zeros(2000), rng.uniform(0, 0.3, 2000), rng.uniform(0, 1, 2000)]
    assert (Q.distance(Q._scene(pv, pf), band) <= Q.TOL_M).mean() >= 0.99
    pad = cell * np.sqrt(2) + 1e-9
    assert np.abs(pv[:, 0]).max() < 1e-9
    assert pv[:, 1].min() >= -pad and pv[:, 1].max() <= 0.3 + pad
    away = np.tile(nb, (len(z), 1))
    assert P.corner_strips(run, away, na, nb, np.zeros(3), u, w, c, cell, 3.0) == []
    far = run + np.array([0.0, P.CORNER_MAX_M, 0.0])
    into = np.tile(-nb, (len(z), 1))
    assert P.corner_strips(far, into, na, nb, np.zeros(3), u, w, far[0], cell, 3.0) == []
