"""The distance field's signs: the nodes far from every surface take the sign of their
connected component, the shell near the surfaces is tested node by node; every node's sign is
that of the ray-parity test made at the node itself (independent), thin walls, a hollow room,
overlapping solids and a floor cut included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexdrake.world.field import FieldPart, build_field
from flexdrake.world.signs import material


def _parts(z_min=-math.inf):
    import trimesh

    room = trimesh.creation.box(extents=[3.0, 2.6, 2.0])
    room.apply_translation([0.5, 0.2, 1.0])
    room.invert()  # a hollow room: outside its walls is material
    post = trimesh.creation.box(extents=[0.3, 0.2, 1.6])
    post.apply_translation([0.2, -0.3, 0.8])
    plate = trimesh.creation.box(extents=[1.0, 0.8, 0.03])  # thinner than the grid
    plate.apply_translation([0.9, 0.5, 0.9])
    ball = trimesh.creation.icosphere(3, 0.35)
    ball.apply_translation([0.3, -0.2, 1.5])  # overlaps the post
    solid = trimesh.util.concatenate([post, plate, ball])
    for m in (room, solid):  # off the grid's nodes (a node on a face has no sign)
        m.apply_translation([0.0123, 0.0071, 0.0047])
    return [
        FieldPart(name, np.asarray(m.vertices), np.asarray(m.faces), sign, z_min=z_min)
        for name, m, sign in (("room", room, "hollow"), ("solid", solid, "solid"))
    ]


@pytest.mark.parametrize("z_min", [-math.inf, 0.405])
def test_every_node_has_the_sign_of_its_own_parity_test(z_min):
    parts = _parts(z_min)
    h = 0.047  # no face of the parts on a node (the grid starts at their bounds less pad_m)
    fld = build_field(parts, h, band_m=0.12, pad_m=0.2)
    assert 0 < fld.info["sign_tested_nodes"] < fld.info["band_nodes"]
    idx = np.indices(fld.dims).reshape(3, -1).T
    pts = idx * h + fld.origin
    truth = material([p for p in parts if p.sign != "surface"], pts)
    # a node in material has an upper bound <= 0, one outside a lower bound >= 0
    inside = fld.hi.reshape(-1) <= 0
    outside = fld.lo.reshape(-1) >= 0
    on = ~(inside ^ outside)  # exactly on a surface (both bounds within the slack of 0)
    assert np.array_equal(inside[~on], truth[~on])
    assert on.mean() < 1e-3
    assert truth.any() and (~truth).any()


def test_components_are_trimesh_s_for_closed_meshes_and_none_otherwise():
    import trimesh

    from flexdrake.world.signs import components

    parts = [
        trimesh.creation.box(extents=[1, 2, 3]),
        trimesh.creation.icosphere(2, 0.5).apply_translation([3, 0, 0]),
        trimesh.creation.cylinder(0.2, 1.0).apply_translation([0, 4, 0]),
    ]
    whole = trimesh.util.concatenate(parts)
    got = components(np.asarray(whole.vertices), np.asarray(whole.faces))
    want = whole.split(only_watertight=False)

    def key(V, F):
        return (*np.round(np.sort(V[F].reshape(-1, 3), axis=0).sum(axis=0), 9).tolist(), len(F))

    assert sorted(key(V, F) for V, F in got) == sorted(
        key(np.asarray(c.vertices), np.asarray(c.faces)) for c in want
    )
    # two boxes sharing a face (vertices merged): edges of four faces, not a 2-manifold
    a, b = trimesh.creation.box(), trimesh.creation.box().apply_translation([1, 0, 0])
    shared = trimesh.util.concatenate([a, b])
    shared.merge_vertices()
    assert components(np.asarray(shared.vertices), np.asarray(shared.faces)) is None
    open_box = trimesh.Trimesh(a.vertices, a.faces[:-1])
    assert components(np.asarray(open_box.vertices), np.asarray(open_box.faces)) is None


def _box_sd(x, T, ext):
    """Signed distance (n,) of the points x (n, 3) to the box of extents ext at pose T (4, 4)."""
    q = np.abs((x - T[:3, 3]) @ T[:3, :3]) - 0.5 * np.asarray(ext)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_node_bounds_hold_on_boxes_with_faces_through_the_nodes(seed, shared):
    """Every node's bounds hold the signed distance to the triangles (analytic: boxes with
    disjoint insides, one flush on another: coincident faces), the band's are exact to the
    float32 slack (twice that on a face), with an axis-aligned box whose faces run through the
    lattice's nodes (the grid starts at its corner less 4 h): nodes on a face take both
    signs' bounds untested; with the field's own scene and with the verifier's."""
    import trimesh
    from scipy.spatial.transform import Rotation

    from flexdrake.world.field import F32_EPS_M
    from flexdrake.world.verify import _make_scene

    rng = np.random.default_rng(seed)
    h = 0.05
    ext = [np.array([0.5, 0.35, 0.4])]
    poses = [np.eye(4)]
    poses[0][:3, 3] = 0.5 * ext[0]  # corner at the origin: faces on the lattice's planes
    for c in ([1.1, 0.3, 0.3], [0.3, 1.1, 0.35], [1.1, 1.1, 1.0]):  # 0.8 apart: disjoint
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        T[:3, 3] = np.array(c) + rng.uniform(-0.05, 0.05, 3)
        poses.append(T)
        ext.append(rng.uniform(0.15, 0.45, 3))
    # on box 0, flush: faces coincident with its top (one geometry, two components)
    ext.append(np.array([0.5, 0.35, 0.2]))
    poses.append(np.eye(4))
    poses[-1][:3, 3] = [0.25, 0.175, 0.5]  # the same footprint
    meshes = [trimesh.creation.box(extents=e, transform=T) for e, T in zip(ext, poses, strict=True)]
    solid = trimesh.util.concatenate(meshes)
    part = FieldPart("boxes", np.asarray(solid.vertices), np.asarray(solid.faces), "solid")
    scene = _make_scene([part]).scene if shared else None
    band = 0.12
    fld = build_field([part], h, band_m=band, pad_m=4 * h, scene=scene)
    x = np.indices(fld.dims).reshape(3, -1).T * h + fld.origin
    sd = np.min([_box_sd(x, T, e) for e, T in zip(ext, poses, strict=True)], axis=0)
    lo, hi = fld.lo.reshape(-1).astype(float), fld.hi.reshape(-1).astype(float)
    assert np.all(lo <= sd) and np.all(sd <= hi)
    inner = np.abs(sd) < band - 2 * h  # surely in the band
    on = np.abs(sd) < 1e-9
    assert on.sum() > 100 and (sd < -h).sum() > 100
    gap = (hi - lo)[inner]
    assert np.all(gap <= np.where(on[inner], 4, 2) * F32_EPS_M * (1 + 1e-3))


def test_component_labels_are_scipys_on_shuffled_assemblies():
    import trimesh
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from flexdrake.world.signs import component_labels

    rng = np.random.default_rng(8)
    meshes = [trimesh.creation.icosphere(2, 0.3).apply_translation(rng.normal(size=3))]
    meshes += [trimesh.creation.box(extents=rng.uniform(0.1, 1, 3)) for _ in range(5)]
    meshes += [trimesh.creation.cylinder(0.2, 0.5, sections=17) for _ in range(3)]
    whole = trimesh.util.concatenate(meshes)
    V, F = np.asarray(whole.vertices), np.asarray(whole.faces)
    perm = rng.permutation(len(V))  # vertices and faces in random order
    F = np.argsort(perm)[F][rng.permutation(len(F))]
    label, n = component_labels(F)
    # scipy: faces sharing an edge (vertex pairs) joined
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, inv = np.unique(e, axis=0, return_inverse=True)
    face = np.repeat(np.arange(len(F)), 3)
    m = len(F) + int(inv.max()) + 1
    g = coo_matrix((np.ones(len(face)), (face, len(F) + inv.ravel())), shape=(m, m))
    n_want, want = connected_components(g, directed=False)
    assert n_want == len(meshes)
    assert n == len(meshes) and np.array_equal(label, want[: len(F)])
    assert component_labels(F[1:]) is None  # an open edge
    assert component_labels(np.r_[F, F[:1]]) is None  # an edge of three faces
