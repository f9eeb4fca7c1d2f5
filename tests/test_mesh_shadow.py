"""The shadow stage of the mesher (flexdrake.environment.shadow): holes no wider than the bound
that no scanner ray crosses are closed, openings stay open, nothing wider is filled."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexdrake.environment import MeshConfig, mesh_cloud
from flexdrake.environment import quality as Q
from flexdrake.environment import shadow as S


def _grid(nx, ny, step, hole=None):
    """A flat grid in z = 0 (vertices (n, 3), faces oriented +z); ``hole``: (x0, x1, y0, y1)
    cells left out."""
    xs, ys = np.meshgrid(np.arange(nx + 1) * step, np.arange(ny + 1) * step, indexing="ij")
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    idx = np.arange(v.shape[0]).reshape(nx + 1, ny + 1)
    faces = []
    for i in range(nx):
        for j in range(ny):
            if hole is not None:
                x0, x1, y0, y1 = hole
                if x0 <= i < x1 and y0 <= j < y1:
                    continue
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            faces += [(a, b, c), (a, c, d)]
    return v, np.asarray(faces, dtype=np.int64)


def test_loop_width_is_the_strips_width_not_its_length():
    # A 2 m x 4 cm rectangle, 1 cm edges along it: the widest disc is 4 cm across.
    x = np.linspace(0.0, 2.0, 201)
    v = np.r_[np.c_[x, np.zeros_like(x), 0 * x], np.c_[x[::-1], np.full_like(x, 0.04), 0 * x]]
    loop = np.arange(len(v))
    tri = S.zip_faces(v, loop)
    assert len(tri) == len(loop) - 2
    assert S.loop_width(v, loop, tri) == pytest.approx(0.04, abs=2e-3)


def test_simple_loops_cut_a_figure_eight_at_its_pinch():
    loops = S.simple_loops(np.array([0, 1, 2, 0, 3, 4]))
    assert sorted(sorted(x.tolist()) for x in loops) == [[0, 1, 2], [0, 3, 4]]


def test_arcs_and_circle_tangents_follow_a_circle():
    # Points on a circle of radius 5 cm; the hole spans 210 degrees of it.
    r, rng = 0.05, np.random.default_rng(0)
    a0 = rng.uniform(0, 2 * np.pi, 50)
    span = np.radians(210.0)

    def on(a):
        return np.c_[r * np.cos(a), r * np.sin(a), rng.uniform(-1, 1, len(a))[:, None] * 0]

    pa, pb = on(a0), on(a0 + span)
    pin_a, pin_b = on(a0 - 0.3), on(a0 + span + 0.3)  # inside the rim (on the seen side)
    ta = S.circle_tangents(pin_a, pa, pb)
    tb = S.circle_tangents(pin_b, pb, pa)
    true_ta = np.c_[-np.sin(a0), np.cos(a0), 0 * a0]  # on past pa, away from pin_a
    assert np.allclose(ta, true_ta, atol=1e-6)
    arc = S.arc_curves(pa, ta, pb, tb, 12)
    assert np.allclose(np.linalg.norm(arc[..., :2], axis=2), r, atol=1e-6)
    # The arc runs through the hole (the middle at a0 + span / 2), not the seen side.
    mid = arc[:, 6, :2]
    assert np.allclose(mid, on(a0 + span / 2)[:, :2], atol=1e-6)


def test_narrow_hole_closed_wide_hole_and_crossed_hole_left_open():
    step = 0.01
    # A 4 cm x 50 cm slot (narrow: closed) and, in a second grid, a 30 cm square (wide).
    v, f = _grid(80, 80, step, hole=(20, 24, 10, 60))
    origins = np.array([[0.4, 0.4, 1.0]] * 2)
    ends = np.array([[0.0, 0.0, 0.0], [0.8, 0.8, 0.0]])  # rays that miss the slot
    nv, nf, st = S.close_shadows(v, f, origins, ends, 0.06, step, curved=False)
    assert st["shadow_closed"] == 1 and st["shadow_width_max_m"] == pytest.approx(0.04, abs=5e-3)
    assert len(nv) == 0
    p = v[nf]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert 0.5 * np.linalg.norm(n, axis=1).sum() == pytest.approx(0.04 * 0.5, rel=0.02)
    assert (n[:, 2] > 0).all()  # the filling faces the way the grid does (+z)
    # The curved filling of a flat slot stays flat (its arcs do not turn).
    nv, nf, st = S.close_shadows(v, f, origins, ends, 0.06, step)
    assert st["shadow_curved_faces"] > 0
    assert np.abs(np.concatenate([v, nv])[nf][..., 2]).max() < 1e-6
    # The same slot, seen through by a ray: left open.
    through = np.array([[0.4, 0.4, 1.0]]), np.array([[0.04, 0.3, -1.0]])  # via (0.22, 0.35, 0)
    _, nf2, st2 = S.close_shadows(v, f, *through, 0.06, step)
    assert len(nf2) == 0 and st2["shadow_crossed"] == 1
    # A ray that grazes the slot's rim (3 mm inside it, where the surface was last seen)
    # says nothing about the hole: the slot is closed.
    graze = np.array([[0.4, 0.4, 1.0]]), np.array([[0.006, 0.3, -1.0]])  # via (0.203, 0.35)
    _, nf4, st4 = S.close_shadows(v, f, *graze, 0.06, step, curved=False)
    assert st4["shadow_closed"] == 1 and len(nf4) > 0
    # A 30 cm square hole is over the 6 cm bound: left open.
    v3, f3 = _grid(60, 60, step, hole=(15, 45, 15, 45))
    _, nf3, st3 = S.close_shadows(v3, f3, origins, ends, 0.06, step)
    assert len(nf3) == 0 and st3["shadow_narrow"] == 0


def _room_with_pipe():
    """A 3 m x 3 m room (walls 2 m high, a 1 m doorway in the south wall) with a 10 cm pipe
    15 cm in front of the north wall; (Scene, stations)."""
    import trimesh

    from flexdrake.scans.scene import Scene

    def box(lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        m = trimesh.creation.box(extents=hi - lo)
        m.apply_translation((lo + hi) / 2)
        return m

    s = Scene()
    s["floor"] = box([-2.0, -2.0, -0.1], [2.0, 2.0, 0.0])
    s["wall_n"] = box([-1.6, 1.5, 0.0], [1.6, 1.6, 2.0])
    s["wall_e"] = box([1.5, -1.5, 0.0], [1.6, 1.5, 2.0])
    s["wall_w"] = box([-1.6, -1.5, 0.0], [-1.5, 1.5, 2.0])
    s["wall_s0"] = box([-1.6, -1.6, 0.0], [-0.5, -1.5, 2.0])
    s["wall_s1"] = box([0.5, -1.6, 0.0], [1.6, -1.5, 2.0])
    pipe = trimesh.creation.cylinder(radius=0.05, segment=[[-1.2, 1.3, 1.0], [1.2, 1.3, 1.0]])
    s["pipe"] = pipe
    return s, np.array([[-0.6, -0.5, 1.2], [0.7, -0.2, 1.2]])


@pytest.fixture(scope="module")
def room_meshes():
    from flexdrake.scans import virtual

    scene, stations = _room_with_pipe()
    clouds = virtual.scan(scene, stations, virtual.VirtualScanConfig(target_points=150_000))
    on = mesh_cloud(clouds)
    off = mesh_cloud(clouds, config=MeshConfig(shadow_max_m=0.0))
    tight = mesh_cloud(clouds, config=MeshConfig(shadow_max_m=0.03))
    return scene, stations, on, off, tight


def test_shadow_stage_closes_the_pipe_and_its_shadow_keeps_the_doorway(room_meshes):
    scene, stations, on, off, _tight = room_meshes
    assert on.stats["shadow_closed"] > 0
    assert on.stats["shadow_width_max_m"] <= MeshConfig().shadow_max_m
    # Rays from inside the room towards the pipe and the wall behind it.
    origins = Q.free_points(scene, [-1.4, -1.4, 0.1], [1.4, 1.4, 1.9], 20_000, stations, 1)
    target = np.c_[
        np.random.default_rng(2).uniform(-1.1, 1.1, len(origins)),
        np.random.default_rng(3).uniform(1.22, 1.5, len(origins)),
        np.random.default_rng(4).uniform(0.85, 1.15, len(origins)),
    ]
    dirs = target - origins
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    r_on = Q.ray_stops(on.mesh, scene, origins, dirs)
    r_off = Q.ray_stops(off.mesh, scene, origins, dirs)
    # Measured: 72 % -> 95 % stopped (the pipe's back, the strip of wall behind it).
    assert r_on["stopped"] > r_off["stopped"] + 0.15, (r_on, r_off)
    assert r_on["stopped"] > 0.93
    # The arcs over the pipe's unseen back lie within about a centimetre of it: rays aimed
    # at the pipe alone hit them first a little more often (0.4 % -> 1.2 % phantom hits).
    assert r_on["phantom"] <= r_off["phantom"] + 0.015
    # Over rays in all directions, phantom hits barely move (0.15 % -> 0.22 % measured).
    dirs = Q.random_directions(len(origins), 7)
    a_on = Q.ray_stops(on.mesh, scene, origins, dirs)
    a_off = Q.ray_stops(off.mesh, scene, origins, dirs)
    assert a_on["phantom"] <= a_off["phantom"] + 0.003
    assert a_on["stopped"] > a_off["stopped"]
    # The doorway (x in -0.5..0.5, y = -1.55) stays open.
    rng = np.random.default_rng(5)
    door = np.c_[
        rng.uniform(-0.45, 0.45, len(origins)),
        np.full(len(origins), -1.55),
        rng.uniform(0.05, 1.95, len(origins)),
    ]
    assert Q.opening_passes(on.mesh, scene, origins, door)["passed"] >= 0.999


def test_shadow_stage_fills_nothing_wider_than_its_bound(room_meshes):
    _, _, on, off, tight = room_meshes
    # With a 3 cm bound, the pipe's 10 cm back and the 8 cm shadow strip stay open.
    assert tight.stats["shadow_width_max_m"] <= 0.03
    assert tight.mesh.area < on.mesh.area
    assert off.stats.get("shadow_closed", 0) == 0


def test_cli_shadow_flag_reaches_the_config(tmp_path, capsys):
    from flexdrake.cli import main
    from flexdrake.scans import virtual, write

    scene, stations = _room_with_pipe()
    cloud = virtual.scan(scene, stations[:1], virtual.VirtualScanConfig(target_points=30_000))[0]
    path = write(tmp_path / "room.e57", cloud)
    out = tmp_path / "room.ply"
    assert main(["mesh", str(path), "-o", str(out), "--json"]) == 0
    on = json.loads(capsys.readouterr().out)
    assert on["shadow_loops"] > 0
    assert main(["mesh", str(path), "-o", str(out), "--json", "--shadow-max-m", "0"]) == 0
    off = json.loads(capsys.readouterr().out)
    assert "shadow_loops" not in off
    bad = tmp_path / "bad.ply"
    assert main(["mesh", str(path), "-o", str(bad), "--shadow-max-m", "-1"]) == 2
    assert "MeshConfig.shadow_max_m = -1.0: expected" in capsys.readouterr().err
    assert not bad.exists()


def _half_tube(radius, seen_deg, length=2.0, step=0.02):
    """The seen front of a pipe along x (axis y = z = 0, a point at angle t round it at
    (y, z) = radius (cos t, sin t)): ``seen_deg`` degrees of it centred on -z, as a grid of
    faces (edges about ``step``) oriented outwards; (vertices, faces)."""
    na = int(np.ceil(np.radians(seen_deg) * radius / step))
    nx = int(np.ceil(length / step))
    a = np.radians(-90.0) + np.linspace(-0.5, 0.5, na + 1) * np.radians(seen_deg)
    x = np.linspace(-length / 2, length / 2, nx + 1)
    A, X = np.meshgrid(a, x, indexing="ij")
    v = np.c_[X.ravel(), radius * np.cos(A).ravel(), radius * np.sin(A).ravel()]
    idx = np.arange(len(v)).reshape(na + 1, nx + 1)
    f = []
    for i in range(na):
        for j in range(nx):
            p, q, r, s = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            f += [(p, s, r), (p, r, q)]
    f = np.asarray(f, dtype=np.int64)
    # Outwards: the face normals point away from the axis.
    c = v[f].mean(axis=1)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    if (np.einsum("ij,ij->i", n, c * [0, 1, 1]) < 0).mean() > 0.5:
        f = f[:, ::-1]
    return v, f


def test_the_back_of_a_pipe_wider_than_the_bound_is_closed_round_it():
    # A 40 cm pipe seen over 200 degrees from one station in front (-z): its open back is
    # 39 cm across, wider than the 25 cm bound; the curved filling follows the circle.
    r = 0.2
    v, f = _half_tube(r, 200.0)
    station = np.array([0.0, 0.0, -3.0])
    front = v[v[:, 2] < -0.05]
    origins, ends = np.broadcast_to(station, front.shape), front
    nv, nf, st = S.close_shadows(v, f, origins, ends, 0.25, 0.02, flat_max_m=3.0)
    assert st["shadow_curved_faces"] > 0
    allv = np.concatenate([v, nv])
    # The true back (the 160 degrees round +z), away from the pipe's open ends.
    rng = np.random.default_rng(0)
    ang = np.radians(90.0) + rng.uniform(-70.0, 70.0, 2000) * np.pi / 180
    back = np.c_[rng.uniform(-0.7, 0.7, len(ang)), r * np.cos(ang), r * np.sin(ang)]
    rcs = Q._scene(allv, np.concatenate([f, nf]))
    d = Q.distance(rcs, back)
    assert (d <= Q.TOL_M).mean() > 0.99, np.quantile(d, [0.5, 0.99])
    # Nothing off the pipe: every vertex of the filling within 1 cm of the circle, 30 cm
    # and more from the open ends (the faces of straight diagonals, which would join two
    # surfaces, are left out; at the ends the arcs turn along the axis).
    used = allv[np.unique(nf)]
    used = used[np.abs(used[:, 0]) < 0.7]
    assert np.abs(np.linalg.norm(used[:, 1:], axis=1) - r).max() < 0.01
    # Without the curved filling the back stays open (its flat chord would lie 20 cm
    # inside the pipe, not on it).
    _, nf0, _ = S.close_shadows(v, f, origins, ends, 0.25, 0.02, flat_max_m=3.0, curved=False)
    d0 = Q.distance(Q._scene(v, np.concatenate([f, nf0])), back)
    assert (d0 <= Q.TOL_M).mean() < 0.2


def test_a_ray_through_a_pipes_back_takes_out_the_faces_it_crosses_only():
    # A 10 cm pipe seen over 200 degrees: its back is closed; one ray that passes through
    # the back (from behind the pipe to a return beyond it) leaves the rest closed.
    r = 0.05
    v, f = _half_tube(r, 200.0, step=0.01)
    station = np.array([0.0, 0.0, -3.0])
    front = v[v[:, 2] < -0.02]
    origins, ends = np.broadcast_to(station, front.shape), front
    _, nf, st = S.close_shadows(v, f, origins, ends, 0.25, 0.01)
    assert st["shadow_closed"] == 1 and st["shadow_tubes_crossed"] == 0
    through_o = np.r_[origins, [[0.3037, 0.0037, 3.0]]]
    through_e = np.r_[ends, [[0.3037, 0.0037, -3.0]]]  # along -z through x = 0.3 (and the front)
    nv2, nf2, st2 = S.close_shadows(v, f, through_o, through_e, 0.25, 0.01)
    assert st2["shadow_closed"] == 0 and st2["shadow_tubes_crossed"] == 1
    # Most of the back is still closed; the ray's line is not.
    assert 0 < len(nf) - len(nf2) < 0.1 * len(nf)
    allv = np.concatenate([v, nv2])
    down = np.array([[0.0, 0.0, -1.0]])
    hit = Q.cast(Q._scene(allv, nf2), np.array([[0.3037, 0.0037, 3.0]]), down)
    assert not np.isfinite(hit[0]) or hit[0] > 3.0 + r
    hit = Q.cast(Q._scene(allv, nf2), np.array([[-0.3, 0.0, 3.0]]), down)
    assert hit[0] == pytest.approx(3.0 - r, abs=0.01)


def test_tube_strips_cut_a_pipes_back_out_of_a_loop_joined_with_a_wall():
    # A boundary loop as where a 30 cm pipe (axis x, seen over 200 degrees from -z) meets a
    # wall at x = 1: rim A along the pipe, a detour over the wall behind it (x = 1, 5-25 cm
    # behind the pipe's axis), rim B back along the pipe, the seen front's end arc at x = -1.
    from flexdrake.environment import tubes

    r, step = 0.15, 0.02
    xs = np.arange(-1.0, 1.0 + 1e-9, step)
    ta, tb = np.radians(10.0), np.radians(170.0)

    def rim(th, x):
        return np.c_[x, r * np.cos(th) + 0 * x, r * np.sin(th) + 0 * x]

    a = rim(ta, xs)
    wall_y = np.linspace(r * np.cos(ta), r * np.cos(tb), 16)[1:-1]
    wall = np.c_[np.ones_like(wall_y), wall_y, np.full_like(wall_y, 0.25)]
    b = rim(tb, xs[::-1])
    arc_t = np.linspace(tb, 2 * np.pi + ta, 40)[1:-1]  # the front, round -z
    arc = np.c_[np.full_like(arc_t, -1.0), r * np.cos(arc_t), r * np.sin(arc_t)]
    v = np.concatenate([a, wall, b, arc])
    radial = np.c_[np.zeros(len(v)), v[:, 1:]] / r
    normals = radial.copy()
    normals[len(a) : len(a) + len(wall)] = [-1.0, 0.0, 0.0]  # the wall faces the pipe
    loop = np.arange(len(v))
    strips = tubes.tube_strips(v, normals, loop, 1.0, 2 * step)
    assert len(strips) == 1
    s, one, two = strips[0]
    assert not np.isin(s, np.arange(len(a), len(a) + len(wall))).any()  # not the wall
    assert np.isin(s, np.arange(len(a))).sum() > 0.8 * len(a)
    # Its curved filling follows the pipe's back, away from the ends (the points two edges
    # inside each rim, on the seen front, give the arcs' tangents).
    inner = np.full_like(v, np.nan)
    inner[: len(a)] = rim(ta - 2 * step / r, xs)
    inner[len(a) + len(wall) : len(a) + len(wall) + len(b)] = rim(tb + 2 * step / r, xs[::-1])
    nv, f = S.curved_filling(v, normals, s, step, len(v), inner, True, sides=(one, two))
    allv = np.concatenate([v, nv])
    used = allv[np.unique(f)]
    used = used[np.abs(used[:, 0]) < 0.7]
    assert len(used) > 100
    assert np.abs(np.linalg.norm(used[:, 1:], axis=1) - r).max() < 0.01
    assert (used[:, 2] > 0).mean() > 0.95  # the back (+z), not the seen front
