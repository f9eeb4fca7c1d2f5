"""The merge stage: adjacent faces whose normals differ by less than ``theta_n_max`` are grown
into planar regions, and each region is re-triangulated from its boundary only, so that flat
walls and floors take few faces.

Regions come from connected components of the face-adjacency graph with the edges between
faces of near-equal normals (scipy.sparse.csgraph). Drift along gently curved surfaces is
guarded against by a second pass that drops faces farther than ``theta_n_max`` from their
region's mean normal. A region is re-triangulated (ear clipping of its boundary loops, holes
included, in its mean plane) only when the result covers the same projected area; otherwise
it keeps its faces. Boundary vertices are kept, so the mesh stays conforming with its
neighbours (no cracks or T-junctions).
"""

from __future__ import annotations

import numpy as np

from flexdrake.environment.keys import edge_keys, sort_with_order, unique
from flexdrake.environment.triangulate import _edge_keys, parallel_map, split_map

#: Regions with fewer faces than this are left alone.
MIN_REGION_FACES = 8
#: Holes inside a planar region with at most this many edges, and no face beyond, are filled.
FILL_HOLE_EDGES = 8
#: Rounds of removing the faces at pinch vertices before a region is given up.
PINCH_ROUNDS = 30
#: Regions with more faces are re-triangulated tile by tile (tiles of about this many faces).
TILE_FACES = 5000


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (f, 3) and face areas (f,) in square metres (compiled:
    :func:`flexdrake.environment.merge_kernels.face_normals`)."""
    from flexdrake.environment import merge_kernels as K

    return K.face_normals(_rows(vertices), _rows(faces, np.int64))


def _rows(a, dtype=None):
    """``a`` as a C-contiguous array (of ``dtype`` when given) for the kernels."""
    return np.ascontiguousarray(a, dtype=dtype)


def centroids_of(vertices, faces) -> np.ndarray:
    """(f, 3) face centroids."""
    if vertices.dtype == np.float64:
        from flexdrake.environment import merge_kernels as K

        return K.centroids(_rows(vertices), _rows(faces, np.int64))
    out = np.empty((len(faces), 3))
    for a in range(3):
        c = np.ascontiguousarray(vertices[:, a])
        out[:, a] = (c[faces[:, 0]] + c[faces[:, 1]] + c[faces[:, 2]]) / 3.0
    return out


def smooth_face_normals(faces, vertex_normals, geometric) -> np.ndarray:
    """Face normals (f, 3) as the mean of the vertices' (PCA) normals, signed like the
    ``geometric`` face normals; the PCA over Ks neighbours averages out the scanner noise that
    makes the normals of small triangles scatter by several degrees."""
    from flexdrake.environment import merge_kernels as K

    return K.smooth_face_normals(_rows(faces, np.int64), _rows(vertex_normals), _rows(geometric))


def planar_regions(
    vertices, faces, theta_n_max_rad: float, fn=None, geometric=None, sorted_edges=None
):
    """(f,) int labels of planar regions (faces joined across shared edges when their normals
    differ by less than ``theta_n_max_rad``, and each within it of the region's mean normal).

    ``geometric``: (normals, areas) of the faces when already computed; ``sorted_edges``:
    :func:`_sorted_edges` of the faces, likewise.
    ``fn`` (f, 3): smoothed face normals; faces are joined when either their geometric or
    their smoothed normals agree (geometric ones are exact on clean data up to sharp edges,
    smoothed ones are robust to noise)."""
    from flexdrake.environment import merge_kernels as K

    f = len(faces)
    geo, area = face_normals(vertices, faces) if geometric is None else geometric
    fn = geo if fn is None else fn
    ks, fs = _sorted_edges(faces) if sorted_edges is None else sorted_edges
    same = np.flatnonzero(ks[1:] == ks[:-1])
    # Edges with exactly two faces: pairs (fs[i], fs[i+1]) not part of a longer run.
    lone = np.ones(len(same), dtype=bool)
    if len(same) > 1:
        run = np.diff(same) == 1
        lone[1:] &= ~run
        lone[:-1] &= ~run
    same = same[lone]
    a, b = fs[same], fs[same + 1]
    cos_n = float(np.cos(theta_n_max_rad))
    fn, geo = np.ascontiguousarray(fn), np.ascontiguousarray(geo)
    close = split_map(lambda s: K.close_pairs(a[s], b[s], fn, geo, cos_n), len(a))
    a, b = a[close], b[close]
    # Connected components labelled as scipy's connected_components labels them.
    labels = K.components(a, b, f)
    for _ in range(2):
        nl = labels.max() + 1
        mean = K.region_sums(labels, fn, area, nl)
        mean /= np.maximum(np.linalg.norm(mean, axis=1), 1e-300)[:, None]
        inside = split_map(
            lambda s, mean=mean, labels=labels: K.inside_mean(
                fn[s], geo[s], mean, labels[s], cos_n
            ),
            f,
        )
        keep = inside[a] & inside[b]
        if keep.all():
            break
        a, b = a[keep], b[keep]
        labels = K.components(a, b, f)
    return labels


def _sorted_edges(faces: np.ndarray, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The (3f,) undirected edge keys of the faces (vertices below ``n``, by default one
    more than the largest index), sorted, and the face of each."""
    keys, face_of = _edge_keys(faces, n)
    order, keys = sort_with_order(keys)
    return keys, face_of[order]


def _inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(p,) bool: which 2D points (p, 2) lie inside a closed polygon (m, 2) (crossing number)."""
    x, y = points[:, :1], points[:, 1:]
    xa, ya = polygon[None, :, 0], polygon[None, :, 1]
    xb, yb = np.roll(xa, -1, axis=1), np.roll(ya, -1, axis=1)
    cross = (ya > y) != (yb > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = xa + (y - ya) * (xb - xa) / (yb - ya)
    return np.count_nonzero(cross & (xs > x), axis=1) % 2 == 1


def _retriangulate(vertices, faces_r, normal, is_open=None) -> np.ndarray | None:
    """New faces for one planar region from its boundary loops, or None to keep the old ones.

    ``is_open(edges (e, 2)) -> (e,) bool`` tells which edges have no face at all on their other
    side in the whole mesh; small holes (at most ``FILL_HOLE_EDGES`` edges) that are open all
    round are filled (a missing triangle or two inside a plane)."""
    import mapbox_earcut

    from flexdrake.environment import merge_kernels as K

    # Where the region touches itself at a vertex (a pinch: two boundary edges leave it), ear
    # clipping may overlap; faces at pinch vertices leave the region (they are kept as they are).
    stay, boundary, settled = K.pinch_rounds(faces_r, PINCH_ROUNDS)
    if not settled:
        return None
    kept_faces = faces_r[stay]
    faces_r = faces_r[~stay]
    if len(faces_r) < MIN_REGION_FACES:
        return None
    if K.count_distinct(boundary) >= K.count_distinct(faces_r):
        return None  # no interior vertex: nothing to gain.
    ring_all, lens, closed = K.boundary_loops(boundary)
    if not closed or len(lens) == 0:
        return None
    n_loops = len(lens)
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    starts = np.r_[0, np.cumsum(lens)[:-1]]
    seg = np.repeat(np.arange(n_loops), lens)
    nxt = np.arange(len(ring_all)) + 1
    nxt[starts + lens - 1] = starts
    xy = np.c_[vertices[ring_all] @ u, vertices[ring_all] @ v]
    cross = xy[:, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[:, 1]
    areas = 0.5 * np.bincount(seg, weights=cross, minlength=n_loops)
    outers = np.flatnonzero(areas > 0)
    if len(outers) == 0:
        return None
    outers = outers[np.argsort(areas[outers])]  # smallest first
    holes = np.flatnonzero(areas <= 0)
    fill = np.zeros(n_loops, dtype=bool)
    if is_open is not None and len(holes):
        small = holes[lens[holes] <= FILL_HOLE_EDGES]
        if len(small):
            idx = np.concatenate([np.arange(starts[h], starts[h] + lens[h]) for h in small])
            open_e = is_open(np.c_[ring_all[idx], ring_all[nxt[idx]]])
            all_open = np.bincount(seg[idx], weights=~open_e, minlength=n_loops) == 0
            fill[small[all_open[small]]] = True
    holes = holes[~fill[holes]]
    owner = np.full(n_loops, outers[-1])
    if len(outers) > 1 and len(holes):
        # Assign each hole to the smallest outer loop holding the mean of its vertices.
        probes = np.c_[
            np.bincount(seg, weights=xy[:, 0], minlength=n_loops) / lens,
            np.bincount(seg, weights=xy[:, 1], minlength=n_loops) / lens,
        ][holes]
        todo = np.ones(len(holes), dtype=bool)
        for o in outers[:-1]:
            if not todo.any():
                break
            sel = np.flatnonzero(todo)
            poly = xy[starts[o] : starts[o] + lens[o]]
            hit = sel[_inside(probes[sel], poly)]
            owner[holes[hit]] = o
            todo[hit] = False
    pieces = []
    for o in outers:
        order = [o, *holes[owner[holes] == o]]
        ring = np.concatenate([ring_all[starts[i] : starts[i] + lens[i]] for i in order])
        ends = np.cumsum(lens[order]).astype(np.uint32)
        tri = mapbox_earcut.triangulate_float64(
            np.c_[vertices[ring] @ u, vertices[ring] @ v], ends
        ).reshape(-1, 3)
        pieces.append(ring[tri])
    tri_count = sum(len(p) for p in pieces)
    if tri_count == 0 or tri_count + len(kept_faces) >= len(faces_r) + len(kept_faces):
        return None
    new = np.concatenate(pieces)

    # The new faces must cover the old projected area plus the filled holes (no folds).
    expected = K.projected_areas(vertices, faces_r, normal).sum() - areas[fill].sum()
    pa = K.projected_areas(vertices, new, normal)
    flip = pa < 0
    new[flip] = new[flip][:, [0, 2, 1]]
    # Ear clipping of loops that touch at pinch vertices may overlap slightly: allow 0.1 %.
    if abs(np.abs(pa).sum() - expected) > 1e-3 * max(expected, 1e-12) + 1e-12:
        return None
    return np.concatenate([kept_faces, new])


def _tiles(members, centroids, area, normal) -> list[np.ndarray]:
    """Split a large region into square tiles of about ``TILE_FACES`` faces in its plane, so
    that one bad spot (a fold, an overlap) costs one tile and not the whole region."""
    if len(members) <= TILE_FACES:
        return [members]
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    size = np.sqrt(area[members].sum() * TILE_FACES / len(members))
    c = centroids[members]
    iu = np.floor(c @ u / size).astype(np.int64)
    iv = np.floor(c @ v / size).astype(np.int64)
    iu -= iu.min()
    iv -= iv.min()
    _, tile = unique(iu * (iv.max() + 1) + iv, return_inverse=True)
    order = np.argsort(tile, kind="stable")
    cuts = np.flatnonzero(np.diff(tile[order])) + 1
    return np.split(members[order], cuts)


def merge_planar(
    vertices, faces, theta_n_max_deg: float, vertex_normals=None
) -> tuple[np.ndarray, dict]:
    """Merge near-coplanar adjacent faces and re-triangulate the planar regions.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (f, 3) int
    theta_n_max_deg : float, degrees
    vertex_normals : (n, 3) float or None; when given, face normals are their means
        (:func:`smooth_face_normals`), else the geometric face normals

    Returns
    -------
    faces : (g, 3) int64, with g <= f (same vertices; interior vertices become unused)
    stats : dict with ``regions``, ``regions_merged``, ``faces_before_merge``, ``faces_after_merge``
    """
    faces = np.asarray(faces, dtype=np.int64)
    stats = {"faces_before_merge": len(faces), "regions": 0, "regions_merged": 0}
    if len(faces) < MIN_REGION_FACES:
        stats["faces_after_merge"] = len(faces)
        return faces, stats
    n_vertices = len(vertices)
    ks, fs = _sorted_edges(faces, n_vertices)
    head = np.r_[True, ks[1:] != ks[:-1]]
    uniq_e = ks[head]
    count_e = np.diff(np.r_[np.flatnonzero(head), len(ks)])

    def is_open(edges):
        pos = np.searchsorted(uniq_e, edge_keys(edges[:, 0], edges[:, 1], n_vertices))
        return count_e[np.minimum(pos, len(uniq_e) - 1)] == 1

    # Element-wise per face: the faces split over the cores.
    f = len(faces)
    geo, area = split_map(lambda s: face_normals(vertices, faces[s]), f)
    if vertex_normals is None:
        fn = geo
    else:
        fn = split_map(lambda s: smooth_face_normals(faces[s], vertex_normals, geo[s]), f)
    labels = planar_regions(vertices, faces, np.radians(theta_n_max_deg), fn, (geo, area), (ks, fs))
    sizes = np.bincount(labels)
    big = np.flatnonzero(sizes >= MIN_REGION_FACES)
    stats["regions"] = len(big)
    order = np.argsort(labels, kind="stable")
    starts = np.r_[0, np.cumsum(sizes)]
    keep = np.ones(len(faces), dtype=bool)
    added = []
    centroids = split_map(lambda s: centroids_of(vertices, faces[s]), f)
    jobs = []
    for r in big:
        members = order[starts[r] : starts[r + 1]]
        normal = (fn[members] * area[members, None]).sum(axis=0)
        norm = np.linalg.norm(normal)
        if norm == 0:
            continue
        normal /= norm
        jobs += [(r, part, normal) for part in _tiles(members, centroids, area, normal)]
    # The tiles are independent: re-triangulated side by side (numpy releases the GIL),
    # the results taken in order.
    results = parallel_map(lambda j: _retriangulate(vertices, faces[j[1]], j[2], is_open), jobs)
    merged = set()
    for (r, part, _), new in zip(jobs, results, strict=True):
        if new is None:
            continue
        keep[part] = False
        added.append(new)
        merged.add(int(r))
    stats["regions_merged"] = len(merged)
    out = np.concatenate([faces[keep], *added]) if added else faces
    stats["faces_after_merge"] = len(out)
    return out, stats
