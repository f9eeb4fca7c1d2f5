"""Generated plant rooms: closed, watertight, reproducible, the crawler's box kept free."""

import numpy as np
import open3d as o3d
import pytest

from flexdrake.scans.rooms import plant_room


def _scene(meshes):
    sc = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        sc.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
            o3d.core.Tensor(np.asarray(m.faces, np.uint32)),
        )
    return sc


def _signed(mesh, pts):
    """Signed distance (m, negative inside) to one watertight mesh, by open3d (float32)."""
    sc = _scene([mesh])
    return sc.compute_signed_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_room_is_closed_watertight_and_reproducible(seed):
    room = plant_room(seed)
    again = plant_room(seed)
    assert sorted(room.scene) == sorted(again.scene)
    for name, mesh in room.scene.items():
        assert mesh.is_watertight, name
        assert np.array_equal(mesh.vertices, again.scene[name].vertices)
    for part in ("floor", "ceiling", "wall_0", "wall_1", "wall_2", "wall_3", "tank"):
        assert part in room.scene
    assert any(n.startswith("pipe_") for n in room.scene)
    # closed: rays from the crawler's box in every direction hit a part
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rays = np.c_[np.tile([0.0, 0.0, 1.0], (len(d), 1)), d].astype(np.float32)
    hit = _scene(room.scene.values()).cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    assert np.isfinite(hit).all()


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_keepout_and_stations_are_free_by_the_meshes(seed):
    """Checked on the meshes themselves (open3d's signed distance to the triangles), not on
    the generator's own primitives."""
    room = plant_room(seed)
    keep = room.keepout_W
    rng = np.random.default_rng(seed)
    pts = rng.uniform(keep[0] + [0, 0, 0.01], keep[1], size=(400, 3))
    for name, mesh in room.scene.items():
        if name == "floor":
            continue
        assert (_signed(mesh, pts) > 0).all(), name
        assert (_signed(mesh, room.stations_W) > 0.3).all(), name
    # the generator's distance bound is below the truth
    d_bound = room.distance_to_obstacles(pts)
    for name, mesh in room.scene.items():
        if name in ("floor",):
            continue
        prim = [p for p in room.primitives if p[-1] == name]
        assert prim, name
        # float32 slack of open3d's distance at coordinates of a few metres: 1e-5 m
        assert (d_bound <= _signed(mesh, pts) + 1e-5).all(), name
