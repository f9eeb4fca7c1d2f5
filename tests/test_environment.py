"""The Environment container: parts from primitives, meshes and files; combine, move, save."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from flexdrake.environment import Environment
from flexdrake.errors import InputError, SpecError


def pose(seed):
    X = np.eye(4)
    X[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    X[:3, 3] = np.random.default_rng(seed).uniform(-2, 2, 3)
    return X


def sample_env():
    env = Environment()
    env.add_box("wall", [4.0, 0.2, 3.0], pose(1))
    env.add_cylinder("pipe", 0.1, 2.0, pose(2))
    env.add_sphere("tank", 0.5, pose(3))
    return env


def test_primitives_have_the_right_geometry():
    env = sample_env()
    assert env.names == ["wall", "pipe", "tank"]
    assert env["wall"].mesh.volume == pytest.approx(4.0 * 0.2 * 3.0)
    assert env["pipe"].mesh.volume == pytest.approx(np.pi * 0.01 * 2.0, rel=0.01)
    tank = env["tank"].mesh
    centre = pose(3)[:3, 3]
    r = np.linalg.norm(tank.vertices - centre, axis=1)
    assert np.allclose(r, 0.5)
    assert all(p.kind == "primitive" for p in env.parts)


def test_combined_keeps_part_index_and_bounds():
    env = sample_env()
    mesh = env.combined()
    part = mesh.face_attributes["part"]
    assert len(part) == len(mesh.faces) == sum(len(p.mesh.faces) for p in env.parts)
    for i, p in enumerate(env.parts):
        own = mesh.triangles[part == i]
        assert np.allclose(
            np.sort(own.reshape(-1, 3), axis=0), np.sort(p.mesh.triangles.reshape(-1, 3), axis=0)
        )
    lo, hi = env.bounds
    assert np.allclose(lo, mesh.vertices.min(axis=0)) and np.allclose(hi, mesh.vertices.max(axis=0))


def test_transformed_moves_every_part():
    env = sample_env()
    X = pose(4)
    moved = env.transformed(X)
    for a, b in zip(env.parts, moved.parts, strict=True):
        assert np.allclose(b.mesh.vertices, a.mesh.vertices @ X[:3, :3].T + X[:3, 3])
    assert moved.combined().volume == pytest.approx(env.combined().volume)


def test_save_and_load_round_trip(tmp_path):
    env = sample_env()
    path = env.save(tmp_path / "env.glb")
    back = Environment.load(path)
    assert back.names == env.names
    assert [p.kind for p in back.parts] == [p.kind for p in env.parts]
    for a, b in zip(env.parts, back.parts, strict=True):
        assert np.allclose(a.mesh.vertices, b.mesh.vertices, atol=1e-5)
    assert [p.name for p in tmp_path.iterdir()] == ["env.glb"]  # no temporary file left


def test_add_files_mesh_and_point_cloud(tmp_path, shared_scans):
    env = Environment()
    box = trimesh.creation.box(extents=[1, 2, 3])
    box.export(tmp_path / "crate.stl")
    env.add_file(tmp_path / "crate.stl")
    assert env["crate"].kind == "cad"
    assert env["crate"].mesh.volume == pytest.approx(6.0)
    env.add_file(shared_scans / "milk_carton.pcd", name="milk")
    assert env["milk"].kind == "scan" and len(env["milk"].mesh.faces) > 1000
    env.add_mesh("pipe2", trimesh.creation.cylinder(radius=0.05, height=1.0))
    assert env.names == ["crate", "milk", "pipe2"]
    # A mesh written by `flexdrake mesh` comes back as a scan part when told so.
    env["milk"].mesh.export(tmp_path / "milk_mesh.ply")
    part = env.add_file(tmp_path / "milk_mesh.ply", kind="scan")
    assert part.kind == "scan" and len(part.mesh.faces) == len(env["milk"].mesh.faces)


def test_bad_input_is_named(tmp_path):
    env = sample_env()
    with pytest.raises(InputError, match="not found"):
        env.add_file(tmp_path / "missing.obj")
    (tmp_path / "empty.ply").write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        env.add_file(tmp_path / "empty.ply")
    with pytest.raises(SpecError, match="already used"):
        env.add_box("wall", [1, 1, 1])
    with pytest.raises(SpecError, match="size"):
        env.add_box("b2", [1, -1, 1])
    with pytest.raises(SpecError, match="rotation"):
        env.add_sphere("s2", 1.0, np.diag([2.0, 1, 1, 1]))
    with pytest.raises(InputError, match="empty"):
        Environment().combined()
    with pytest.raises(SpecError, match=r"\.glb"):
        env.save(tmp_path / "env.obj")


def test_placement_is_recorded_and_survives_save_and_moves(tmp_path):
    from flexdrake.scans.placement import Placement

    box = trimesh.creation.box(extents=[1, 2, 3])
    box.export(tmp_path / "crate.stl")
    env = Environment()
    place = Placement(transform=[0.5, 0.0, 1.0, 90.0])
    part = env.add_file(tmp_path / "crate.stl", placement=place)
    X = np.array([[0, -1, 0, 0.5], [1, 0, 0, 0], [0, 0, 1, 1.0], [0, 0, 0, 1.0]])
    assert np.allclose(part.X_applied, X, atol=1e-12)
    moved_box = box.vertices @ X[:3, :3].T + X[:3, 3]  # the file reorders the vertices
    assert np.allclose(np.unique(part.mesh.vertices.round(9), axis=0), np.unique(moved_box, axis=0))
    assert part.placement["transform"] is not None
    env.add_box("plain", [1, 1, 1])
    assert np.array_equal(env["plain"].X_applied, np.eye(4)) and env["plain"].placement == {}
    back = Environment.load(env.save(tmp_path / "env.glb"))
    assert np.allclose(back["crate"].X_applied, X) and back["crate"].placement
    assert np.array_equal(back["plain"].X_applied, np.eye(4))
    Y = pose(7)
    moved = back.transformed(Y)
    assert np.allclose(moved["crate"].X_applied, Y @ X)
