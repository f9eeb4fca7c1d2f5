"""Sphere trees that *contain* the robot's collision primitives.

Each primitive is split into cells; every cell gets the sphere that circumscribes it, so the
union of a level's spheres contains the primitive. A cell's children split it (boxes and
cylinders: axis-aligned sub-boxes, cylinders keep only those touching the shape; capsules:
halves of the axis interval, plus one sphere of the capsule's radius at each end). The
queries start from the roots and refine a sphere only where its clearance bound is too low
to decide, so most configurations touch a few dozen spheres while the leaves stay tight.

Every node stores ``overshoot`` = radius + sd_S(centre): no point of the sphere lies farther
than that from the shape, and the shape's true clearance is at most the centre's clearance
plus sd_S(centre). Leaves are built so that the overshoot is <= ``leaf_overshoot_m`` where the
shape allows it (thin plates: a little more; the actual maximum is reported).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from flexdrake.world.shapes import RobotShape

MAX_CHILDREN = 8
#: The most nodes one shape's tree may take (about a second to build). A larger shape (a
#: held object the size of the room) gets interior cells as leaves, then coarser leaves and
#: roots, so that its tree still contains it (never "free" where it is not) at a bounded cost.
MAX_NODES = 100_000


def area_volume(kind: str, dims) -> tuple[float, float]:
    """(surface area m^2, volume m^3) of a primitive."""
    if kind == "box":
        a, b, c = (float(v) for v in dims[:3])
        return 2.0 * (a * b + b * c + c * a), a * b * c
    r = float(dims[0])
    if kind == "sphere":
        return 4.0 * math.pi * r * r, 4.0 / 3.0 * math.pi * r**3
    h = float(dims[1])
    if kind == "cylinder":
        return 2.0 * math.pi * r * (r + h), math.pi * r * r * h
    if kind == "capsule":
        return 2.0 * math.pi * r * h + 4.0 * math.pi * r * r, math.pi * r * r * (h + 4.0 / 3.0 * r)
    raise NotImplementedError(f"shape kind {kind!r}")


def tree_budget(kind: str, dims, leaf_overshoot_m: float, root_size_m: float, max_nodes=MAX_NODES):
    """(leaf_overshoot_m, root_size_m, interior_leaves) for one shape so that its tree takes
    about ``max_nodes`` nodes at most: unchanged for robot-sized shapes (the full tree, cells
    refined to the leaf size everywhere, fits); else interior cells become leaves whatever
    their size (the tree then scales with the surface), and when even the surface cells do
    not fit, the leaf overshoot and the roots grow (a looser but still containing tree)."""
    area, volume = area_volume(kind, dims)
    leaf_a = leaf_overshoot_m / (math.sqrt(3) / 2 - 0.5)
    # nodes along the surface: ~18 per leaf_a^2 of area (measured on cylinders: the cells
    # across a curved face refine down to leaf_a / 4); the full tree adds the interior's
    need = 18.0 * area / leaf_a**2
    if need + volume / leaf_a**3 <= max_nodes:
        return leaf_overshoot_m, root_size_m, False
    if need > 0.75 * max_nodes:  # the roots take the other quarter
        leaf_a *= math.sqrt(need / (0.75 * max_nodes))
    root = max(root_size_m, (volume / (0.25 * max_nodes)) ** (1.0 / 3.0), leaf_a)
    return leaf_a * (math.sqrt(3) / 2 - 0.5), root, True


def group_min(values: np.ndarray, group: np.ndarray, out: np.ndarray) -> None:
    """out[g] = min(out[g], min of values in group g); ``group`` sorted ascending."""
    if len(values) == 0:
        return
    if group[0] == group[-1]:  # one group (a single configuration)
        g = group[0]
        out[g] = np.minimum(out[g], values.min())
        return
    first = np.empty(len(group), bool)
    first[0] = True
    np.not_equal(group[1:], group[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    mins = np.minimum.reduceat(values, starts)
    g = group[starts]
    out[g] = np.minimum(out[g], mins)


@dataclass
class SphereTree:
    """All nodes of every shape's tree, flat.

    centre_L (n, 3) m in the link frame; radius (n,); overshoot (n,) m; link (n,) int;
    shape (n,) int (index into ``shapes``); children (n, 8) int (-1: none); leaf (n,) bool;
    roots (k,) int.
    """

    shapes: list[RobotShape]
    centre_L: np.ndarray
    radius: np.ndarray
    overshoot: np.ndarray
    link: np.ndarray
    shape: np.ndarray
    children: np.ndarray
    leaf: np.ndarray
    roots: np.ndarray

    @property
    def leaf_overshoot_max(self) -> float:
        """Largest overshoot of any leaf sphere beyond its shape, metres."""
        return float(self.overshoot[self.leaf].max())

    def summary(self) -> dict:
        return {
            "shapes": len(self.shapes),
            "root_spheres": len(self.roots),
            "nodes": len(self.radius),
            "leaf_spheres": int(self.leaf.sum()),
            "leaf_overshoot_max_m": self.leaf_overshoot_max,
        }


def _sd_point(kind: str, dims, p) -> float:
    """:func:`signed_distance` of one point p (3,) in plain floats (the tree builder calls
    it ~10^5 times; numpy's per-call overhead dominated the build)."""
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    if kind == "box":
        qx, qy, qz = abs(x) - 0.5 * dims[0], abs(y) - 0.5 * dims[1], abs(z) - 0.5 * dims[2]
        out = math.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
        return out + min(max(qx, qy, qz), 0.0)
    if kind == "cylinder":
        qr, qz = math.hypot(x, y) - dims[0], abs(z) - 0.5 * dims[1]
        return math.hypot(max(qr, 0.0), max(qz, 0.0)) + min(max(qr, qz), 0.0)
    if kind == "capsule":
        half = 0.5 * dims[1]
        zc = min(max(z, -half), half)
        return math.sqrt(x * x + y * y + (z - zc) ** 2) - dims[0]
    if kind == "sphere":
        return math.sqrt(x * x + y * y + z * z) - dims[0]
    raise NotImplementedError(f"shape kind {kind!r}")


class _Builder:
    def __init__(self):
        self.c, self.r, self.o, self.link, self.shape, self.kids, self.leaf = ([] for _ in range(7))

    def add(self, c, r, o, link, shape, leaf) -> int:
        self.c.append(c)
        self.r.append(r)
        self.o.append(o)
        self.link.append(link)
        self.shape.append(shape)
        self.kids.append([])
        self.leaf.append(leaf)
        return len(self.r) - 1


def _box_cells(lo, hi, leaf_a: float, tau: float, keep, node_of, b: _Builder, depth: int = 0,
               interior: bool = False):  # fmt: skip
    """Recursively add the cell [lo, hi] (shape frame) and its children; returns its id.
    A cell is a leaf when it is small (<= leaf_a) and overshoots by <= tau, or when it is
    four times smaller than that (curved boundaries); with ``interior``, also when its sphere
    lies inside the shape (overshoot <= 0: it adds nothing beyond the shape, whatever its
    size)."""
    ext = hi - lo
    c = 0.5 * (lo + hi)
    nid = node_of(c, 0.5 * math.sqrt(float(ext @ ext)), False)
    small = ext.max() <= leaf_a
    inside = interior and b.o[nid] <= 0.0
    if (small and b.o[nid] <= 1.05 * tau) or inside or ext.max() <= 0.25 * leaf_a or depth > 14:
        b.leaf[nid] = True
        return nid
    split = ext > 0.6 * ext.max()
    cuts = [
        np.array([lo[i], c[i], hi[i]]) if split[i] else np.array([lo[i], hi[i]]) for i in range(3)
    ]
    kids = []
    for ix in range(len(cuts[0]) - 1):
        for iy in range(len(cuts[1]) - 1):
            for iz in range(len(cuts[2]) - 1):
                clo = np.array([cuts[0][ix], cuts[1][iy], cuts[2][iz]])
                chi = np.array([cuts[0][ix + 1], cuts[1][iy + 1], cuts[2][iz + 1]])
                if keep(clo, chi):
                    kids.append(
                        _box_cells(clo, chi, leaf_a, tau, keep, node_of, b, depth + 1, interior)
                    )
    b.kids[nid] = kids
    return nid


def _tile(lo, hi, size):
    """Split [lo, hi] into equal cells no larger than ``size`` along each axis."""
    n = np.maximum(1, np.ceil((hi - lo) / size - 1e-9)).astype(int)
    edges = [np.linspace(lo[i], hi[i], n[i] + 1) for i in range(3)]
    for ix in range(n[0]):
        for iy in range(n[1]):
            for iz in range(n[2]):
                yield (
                    np.array([edges[0][ix], edges[1][iy], edges[2][iz]]),
                    np.array([edges[0][ix + 1], edges[1][iy + 1], edges[2][iz + 1]]),
                )


_CACHE: dict = {}


def build_sphere_tree(
    shapes: list[RobotShape], leaf_overshoot_m: float = 0.01, root_size_m: float = 0.4
) -> SphereTree:
    """Sphere trees for ``shapes``; leaves overshoot their shape by about
    ``leaf_overshoot_m`` at most (cubic cells of side 2.73 x that). Trees are cached by the
    shapes' geometry (building one takes a few seconds)."""
    key = (
        float(leaf_overshoot_m),
        float(root_size_m),
        tuple(
            (s.kind, s.dims, s.link, s.R_LS.round(12).tobytes(), s.p_LS.round(12).tobytes())
            for s in shapes
        ),
    )
    if key not in _CACHE:
        if len(_CACHE) > 8:
            _CACHE.clear()
        _CACHE[key] = _build(shapes, leaf_overshoot_m, root_size_m)
    tree = _CACHE[key]
    return dataclasses.replace(tree, shapes=list(shapes))


def _build(shapes: list[RobotShape], leaf_overshoot_m: float, root_size_m: float) -> SphereTree:
    b = _Builder()
    roots: list[int] = []
    for si, s in enumerate(shapes):
        # the shape's own budget: the given leaves and roots unless its tree would not fit
        tau, root, interior = tree_budget(s.kind, s.dims, leaf_overshoot_m, root_size_m)
        leaf_a = tau / (math.sqrt(3) / 2 - 0.5)

        def node_of(c_S, r, is_leaf, s=s, si=si):
            sd = _sd_point(s.kind, s.dims, c_S)
            c_L = s.R_LS @ c_S + s.p_LS
            return b.add(c_L, r, r + sd, s.link, si, is_leaf)

        if s.kind in ("box", "cylinder"):
            if s.kind == "box":
                h = 0.5 * np.asarray(s.dims, float)

                def keep(lo, hi):
                    return True
            else:
                rad, half = s.dims[0], 0.5 * s.dims[1]
                h = np.array([rad, rad, half])

                def keep(lo, hi, rad=rad):
                    nearest = np.clip(0.0, lo[:2], hi[:2])
                    return float(np.hypot(*nearest)) < rad

            for lo, hi in _tile(-h, h, root):
                if keep(lo, hi):
                    roots.append(_box_cells(lo, hi, leaf_a, tau, keep, node_of, b, 0, interior))
        elif s.kind == "capsule":
            rad, half = s.dims
            rad, half = float(rad), 0.5 * float(half)
            s_leaf = 2.0 * math.sqrt((rad + tau) ** 2 - rad**2)

            def interval(a, z1, node_of=node_of, rad=rad, s_leaf=s_leaf):
                length = z1 - a
                r = math.hypot(rad, 0.5 * length)
                is_leaf = length <= s_leaf
                nid = node_of(np.array([0.0, 0.0, 0.5 * (a + z1)]), r, is_leaf)
                if not is_leaf:
                    m = 0.5 * (a + z1)
                    b.kids[nid] = [interval(a, m), interval(m, z1)]
                return nid

            n_root = max(1, math.ceil(2 * half / root))
            edges = np.linspace(-half, half, n_root + 1)
            for a, z1 in itertools.pairwise(edges):
                roots.append(interval(float(a), float(z1)))
            for z in (-half, half):
                roots.append(node_of(np.array([0.0, 0.0, z]), rad, True))
        elif s.kind == "sphere":
            roots.append(node_of(np.zeros(3), float(s.dims[0]), True))
        else:
            raise NotImplementedError(f"shape kind {s.kind!r}")
    children = np.full((len(b.r), MAX_CHILDREN), -1, dtype=np.int64)
    for i, k in enumerate(b.kids):
        children[i, : len(k)] = k
    return SphereTree(
        shapes=shapes,
        centre_L=np.array(b.c, float),
        radius=np.array(b.r, float),
        overshoot=np.array(b.o, float),
        link=np.array(b.link, np.int64),
        shape=np.array(b.shape, np.int64),
        children=children,
        leaf=np.array(b.leaf, bool),
        roots=np.array(roots, np.int64),
    )
