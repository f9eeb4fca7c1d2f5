"""The field build's shortcuts give the fields they replace: the floor field's distances
taken from the room field (closest point above the cut), the occupied nodes of the surface
samples, and the numpy closed-mesh rule."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh

from flexdrake.world.field import F32_EPS_M, FieldPart, build_field
from flexdrake.world.intersect import point_triangle
from flexdrake.world.lattice import occupied_nodes
from flexdrake.world.parts import sign_rule
from flexdrake.world.world import _floor_cut


def _distance(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(n,) exact float64 distance from the points x (n, 3) to the triangles T (f, 3, 3),
    brute force (every pair)."""
    out = np.empty(len(x))
    for i, p in enumerate(x):
        _, d2 = point_triangle(np.broadcast_to(p, (len(T), 3)), T)
        out[i] = math.sqrt(d2.min())
    return out


def _room() -> list[FieldPart]:
    """A closed room: a floor slab, a wall and a tilted box standing on the floor, a pipe
    crossing the floor band (subdivided, so that many triangles lie wholly above the cut)."""
    slab = trimesh.creation.box(extents=[3.0, 3.0, 0.2])
    slab.apply_translation([0, 0, -0.1])
    wall = trimesh.creation.box(extents=[0.2, 3.0, 1.5])
    wall.apply_translation([1.4, 0, 0.75])
    box = trimesh.creation.box(extents=[0.5, 0.4, 0.6])
    box.apply_transform(trimesh.transformations.rotation_matrix(0.4, [0, 0, 1]))
    box.apply_translation([-0.5, 0.3, 0.3])
    pipe = trimesh.creation.cylinder(radius=0.08, height=1.0, sections=24)
    pipe.apply_translation([0.4, -0.6, 0.4])
    parts = []
    for name, m in (("slab", slab), ("wall", wall), ("box", box), ("pipe", pipe)):
        V, F = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=0.15)
        parts.append(FieldPart(name, np.asarray(V, float), np.asarray(F, np.int64), "solid"))
    return parts


def test_floor_field_from_the_room_field_brackets_the_true_distance():
    h, band, pad, z_cut = 0.05, 0.15, 0.25, 0.01
    parts = _room()
    main = build_field(parts, h, band, pad, share_above=z_cut)
    assert main.shared is not None and np.isfinite(main.shared).any()
    floor = _floor_cut(parts, z_cut)
    reused = build_field(floor, h, band, pad, z_range=(-pad, 1.0), reuse=main)
    assert reused.info["band_nodes_reused"] > 0.3 * reused.info["band_nodes"]
    # on the room field's lattice
    off = (reused.origin - main.origin) / h
    np.testing.assert_allclose(off, np.rint(off), atol=1e-9)
    # the same field with every distance asked of the floor's own triangles
    plain = build_field(
        floor,
        h,
        band,
        pad,
        z_range=(-pad, 1.0),
        reuse=dataclasses.replace(main, shared=np.full_like(main.shared, np.nan)),
    )
    assert plain.info["band_nodes_reused"] == 0
    assert plain.dims == reused.dims and np.allclose(plain.origin, reused.origin)
    np.testing.assert_allclose(reused.lo, plain.lo, rtol=0, atol=F32_EPS_M)
    np.testing.assert_allclose(reused.hi, plain.hi, rtol=0, atol=F32_EPS_M)
    # against an independent exact distance (float64, every triangle) to the cut triangles, on band
    # nodes outside the material
    V = np.concatenate([p.vertices for p in floor])
    offs = np.cumsum([0] + [len(p.vertices) for p in floor])
    F = np.concatenate([p.faces + o for p, o in zip(floor, offs[:-1], strict=True)])
    rng = np.random.default_rng(3)
    lo, hi = reused.lo.reshape(-1), reused.hi.reshape(-1)
    near = np.flatnonzero((lo > 0) & (hi < band))
    pick = rng.choice(near, size=min(400, len(near)), replace=False)
    x = np.column_stack(np.unravel_index(pick, reused.dims)) * h + reused.origin
    d = _distance(V[F], x)
    assert np.all(lo[pick] <= d + 1e-9) and np.all(d <= hi[pick] + 1e-9)


def test_occupied_nodes_cover_the_surface_and_lie_on_it():
    rng = np.random.default_rng(5)
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.7)
    mesh.apply_translation([0.03, -0.02, 0.01])
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    V = np.vstack([V, [[5.0, 5.0, 5.0]]])  # a vertex of no triangle: not on the surface
    h = 0.05
    origin = np.array([-1.0, -1.0, -1.0])
    dims = (41, 41, 41)
    occ, n_points, cover = occupied_nodes(V, F, h, origin, h, dims)
    assert cover == pytest.approx(h / math.sqrt(3), rel=1e-9) and n_points > len(F)
    nodes = np.argwhere(occ) * h + origin
    d_node = _distance(V[F], nodes)
    assert d_node.max() <= 0.5 * math.sqrt(3) * h + 1e-9  # each occupied node is near it
    # every surface point is within cover + half a cell diagonal of an occupied node
    pts, _ = trimesh.sample.sample_surface(mesh, 4000, seed=rng)
    gap = np.min(np.linalg.norm(pts[:, None, :] - nodes[None, :, :], axis=2), axis=1)
    assert gap.max() <= cover + 0.5 * math.sqrt(3) * h + 1e-9


@pytest.mark.parametrize("make", ["box", "sphere", "cylinder", "open", "flipped", "inverted"])
def test_sign_rule_matches_trimesh(make):
    base = {
        "box": trimesh.creation.box(),
        "sphere": trimesh.creation.icosphere(),
        "cylinder": trimesh.creation.cylinder(0.2, 1.0),
    }
    m = base.get(make, trimesh.creation.cylinder(0.3, 0.5))
    if make == "open":
        m = trimesh.Trimesh(m.vertices, m.faces[1:], process=False)
    elif make == "flipped":
        faces = m.faces.copy()
        faces[3] = faces[3][::-1]
        m = trimesh.Trimesh(m.vertices, faces, process=False)
    elif make == "inverted":
        m = m.copy()
        m.invert()
    ref = trimesh.Trimesh(m.vertices, m.faces, process=False)
    closed = ref.is_watertight and ref.is_winding_consistent
    expected = ("solid" if ref.volume > 0 else "hollow") if closed else "surface"
    assert sign_rule(m) == expected
    assert expected == {"open": "surface", "flipped": "surface", "inverted": "hollow"}.get(
        make, "solid"
    )
