"""A distance field of the environment on a regular grid with *provable* bounds.

Node values: exact distances to the true triangles (open3d ``RaycastingScene``) for nodes in a
narrow band around the surface; outside the band, bounds from a Euclidean distance transform
of the surface-sample voxels (``lo = EDT - cover - sqrt(3)/2 h``, ``hi = EDT + sqrt(3)/2 h``).
Nodes inside a solid part are negative (signed distance; the signs are taken per group of
nodes whose bounds prove that no surface lies between them, :mod:`.signs`).

At a point x in a cell with corners c (trilinear weights w_c, offsets r_c = |x - c|), the true
signed distance d is 1-Lipschitz, and the squared unsigned distance satisfies
``|x|^2 - d(x)^2`` convex, so

* ``d(x) >= max_c (lo_c - r_c)``                          (Lipschitz),
* ``d(x) >= sum_c w_c lo_c - J(x)``, J = h sqrt(sum_axes t (1 - t)) <= sqrt(3)/2 h  (Jensen),
* ``d(x)^2 >= sum_c w_c lo_c^2 - J(x)^2`` when x is outside (all corners lo >= 0 and the
  bound exceeds the distance to a corner),
* ``d(x) <= min_c (hi_c + r_c)`` and ``<= sum_c w_c hi_c + J(x)``.

:meth:`DistanceField.bounds` returns the best of these; outside the grid the lower bound is
the distance to the environment's bounding box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError
from flexdrake.world.lattice import edt, occupied_nodes
from flexdrake.world.signs import (
    F32_EPS_M,
    _material_nodes,
)

_BITS = np.array(
    [[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], bool
)  # cell corners  # slack for open3d's float32 geometry (also covers 1e-6 relative at 10 m)


@dataclass
class FieldPart:
    """A part as the field sees it: triangles, and whether it encloses material.

    sign : ``solid`` (closed, outward faces: inside is material), ``hollow`` (closed, inward
        faces: outside is material) or ``surface`` (open: unsigned)
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    sign: str = "surface"
    occupancy_scene: object = field(default=None, repr=False, compare=False)
    occupancy_of: FieldPart | None = field(default=None, repr=False)  # closed original
    z_min: float = -math.inf  # material only above this height (the floor cut)
    _bbox: tuple | None = field(default=None, repr=False, compare=False)

    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo (3,), hi (3,)) of the vertices, metres (cached)."""
        if self._bbox is None:
            self._bbox = (self.vertices.min(axis=0), self.vertices.max(axis=0))
        return self._bbox


@dataclass
class DistanceField:
    """Node bounds ``lo <= d <= hi`` (float32, shape ``dims``) on the grid
    ``origin + h * index``; ``env_lo``, ``env_hi`` the environment's bounding box."""

    origin: np.ndarray
    h: float
    dims: tuple[int, int, int]
    lo: np.ndarray
    hi: np.ndarray
    env_lo: np.ndarray
    env_hi: np.ndarray
    has_hollow: bool = False
    info: dict = field(default_factory=dict)
    #: with ``build_field(share_above=z)``: (dims) float32 exact unsigned distances of the
    #: band nodes whose closest surface point lies above z (NaN elsewhere), for the floor
    #: field (:func:`build_field`'s ``reuse``); the caller drops it once used
    shared: np.ndarray | None = field(default=None, repr=False)

    def _cache(self) -> tuple:
        """Per-field constants of :meth:`bounds` (flat node arrays, corner offsets)."""
        c = self.__dict__.get("_consts")
        if c is None or c[0] is not self.lo or c[1] is not self.hi:
            sy, sz = self.dims[1] * self.dims[2], self.dims[2]
            c = (
                self.lo,
                self.hi,
                self.lo.reshape(-1),
                self.hi.reshape(-1),
                (_BITS @ np.array([sy, sz, 1])).astype(np.int64),
                np.array([sy, sz, 1], np.int64),
                np.array(self.dims, np.int64) - 2,
            )
            self.__dict__["_consts"] = c
        return c

    def _outside(self, x: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower (n,), upper (n,)) for the points x (n, 3) outside the grid (``~inside``):
        the distance to the parts' box (-inf with a hollow part), no upper bound; the rows
        inside are left for the caller to fill."""
        lower = np.empty(len(x))
        upper = np.full(len(x), np.inf)
        out = ~inside
        if self.has_hollow:
            lower[out] = -np.inf
        else:
            gap = np.maximum(np.maximum(self.env_lo - x[out], x[out] - self.env_hi), 0.0)
            lower[out] = np.linalg.norm(gap, axis=1)
        return lower, upper

    def bounds(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower (n,), upper (n,)) bounds on the signed distance at points x (n, 3), m."""
        _, _, lo_f, hi_f, corner, stride, top = self._cache()
        x = np.asarray(x, float)
        g = (x - self.origin) / self.h
        i0 = np.floor(g).astype(np.int64)
        inside = ((i0 >= 0) & (i0 <= top)).all(axis=1)
        if inside.all():
            lower = upper = None
            t = g - i0
        else:
            lower, upper = self._outside(x, inside)
            idx = np.flatnonzero(inside)
            if len(idx) == 0:
                return lower, upper
            i0, t = i0[idx], g[idx] - i0[idx]
        m = len(t)
        k = (i0 @ stride)[:, None] + corner  # (m, 8)
        lc = lo_f[k].astype(np.float64)
        hc = hi_f[k].astype(np.float64)
        # corner c = 4 bx + 2 by + bz: offsets r_c and trilinear weights w_c as outer
        # sums / products over the axes; f[:, 1] = t (bit 1: the far corner), f[:, 0] = 1 - t
        f = np.empty((m, 2, 3))
        f[:, 1] = t
        np.subtract(1.0, t, out=f[:, 0])
        u = f[:, 0]
        s2 = f[:, ::-1] ** 2  # squared offsets along each axis: t^2 (bit 0), (1 - t)^2 (bit 1)
        r2 = (s2[:, :, None, None, 0] + s2[:, None, :, None, 1]) + s2[:, None, None, :, 2]
        r = self.h * np.sqrt(r2.reshape(m, 8))
        w = (f[:, :, None, None, 0] * f[:, None, :, None, 1] * f[:, None, None, :, 2]).reshape(m, 8)
        J2 = self.h**2 * np.sum(t * u, axis=1)
        J = np.sqrt(J2)
        wl = w * lc
        lb = np.maximum((lc - r).max(axis=1), wl.sum(axis=1) - J)
        sq = np.sqrt(np.maximum((wl * lc).sum(axis=1) - J2, 0.0))
        use = (lc.min(axis=1) >= 0) & (sq > r.min(axis=1))
        np.maximum(lb, sq, out=lb, where=use)
        ub = np.minimum((hc + r).min(axis=1), (w * hc).sum(axis=1) + J)
        if lower is None:
            return lb, ub
        lower[idx] = lb
        upper[idx] = ub
        return lower, upper

    def node_bounds(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cheaper, looser (lower (n,), upper (n,)) bounds than :meth:`bounds` at points x
        (n, 3), m, from the nearest node n alone: d is 1-Lipschitz, so
        ``lo_n - |x - n| <= d(x) <= hi_n + |x - n|`` (at most sqrt(3)/2 h looser than the
        corner bound of :meth:`bounds`, which they never beat: its lower bound is at least,
        its upper at most these). Outside the grid the same bounds as :meth:`bounds`."""
        _, _, lo_f, hi_f, _, stride, top = self._cache()
        x = np.asarray(x, float)
        g = (x - self.origin) / self.h
        i0 = np.floor(g).astype(np.int64)
        inside = ((i0 >= 0) & (i0 <= top)).all(axis=1)
        nn = np.rint(g).astype(np.int64)  # a corner of the cell when inside
        if inside.all():
            k = nn @ stride
            r = self.h * np.sqrt(((g - nn) ** 2).sum(axis=1))
            return lo_f[k] - r, hi_f[k] + r
        lower, upper = self._outside(x, inside)
        idx = np.flatnonzero(inside)
        if len(idx):
            k = nn[idx] @ stride
            r = self.h * np.sqrt(((g[idx] - nn[idx]) ** 2).sum(axis=1))
            lower[idx] = lo_f[k] - r
            upper[idx] = hi_f[k] + r
        return lower, upper

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """(n, 3) gradient of the trilinear interpolation of the lower node values at x (n, 3)
        (about the distance's gradient: unit length near a surface); zero outside the grid."""
        x = np.asarray(x, float)
        g = (x - self.origin) / self.h
        i0 = np.floor(g).astype(np.int64)
        dims = np.array(self.dims)
        inside = np.all((i0 >= 0) & (i0 <= dims - 2), axis=1)
        out = np.zeros((len(x), 3))
        idx = np.flatnonzero(inside)
        if not len(idx):
            return out
        i0, t = i0[idx], g[idx] - i0[idx]
        sy, sz = self.dims[1] * self.dims[2], self.dims[2]
        k = (i0[:, 0] * sy + i0[:, 1] * sz + i0[:, 2])[:, None] + (_BITS @ np.array([sy, sz, 1]))
        lc = self.lo.reshape(-1)[k].astype(np.float64)  # (n, 8)
        tb = t[:, None, :]
        f = np.where(_BITS, tb, 1.0 - tb)  # (n, 8, 3) factors
        df = np.where(_BITS, 1.0, -1.0) / self.h  # (8, 3) their derivatives
        for a in range(3):
            others = [b for b in range(3) if b != a]
            w_a = df[None, :, a] * f[:, :, others[0]] * f[:, :, others[1]]
            out[idx, a] = (w_a * lc).sum(axis=1)
        return out

    def worst_gap_m(self) -> float:
        """Worst case of upper - lower inside the band (exact nodes), metres: sqrt(3) h."""
        return math.sqrt(3.0) * self.h + 2 * F32_EPS_M


def build_field(
    parts: list[FieldPart],
    h: float,
    band_m: float,
    pad_m: float,
    z_range: tuple[float, float] | None = None,
    max_nodes: int = 60_000_000,
    cover: tuple[np.ndarray, np.ndarray] | None = None,
    align_m: float | None = None,
    other=None,
    scene=None,
    share_above: float | None = None,
    reuse: DistanceField | None = None,
) -> DistanceField:
    """Build the field of ``parts`` (world, metres) with spacing ``h``; exact node values within
    ``band_m`` of the surface; the grid covers the parts' bounds padded by ``pad_m`` and the
    box ``cover`` (lo, hi) when given (and is clipped to ``z_range`` when given).

    other : optional function (origin (3,), h, dims) -> (lower, upper) float32 (dims) node
        bounds of another obstacle that will be merged into this field by ``min`` (the
        unknown space): a band node whose lower bound from the distance transform is above
        the other's upper bound keeps that bound instead of an exact distance, since the
        merged node is the other's either way (unsigned parts only; signed parts need every
        band node's sign).
    scene : optional open3d ``RaycastingScene`` holding exactly these parts' triangles
        (e.g. the verifier's), for the exact distances: its search tree is then built here
        once and reused by its owner.
    share_above : keep the exact distances of the band nodes whose closest surface point lies
        above this height in ``field.shared`` (for a field of the same room cut at that
        height: the floor field).
    reuse : a field built with ``share_above`` from a superset of these triangles whose
        parts above that height are exactly these (the whole room, for the room cut at the
        floor band): the grid is put on its lattice (unless ``align_m``), and a band node whose
        closest point in it lies above the cut takes its distance, with no query. Its
        distance to these triangles is the same: they hold that closest point, and they are
        part of the whole, so they cannot be nearer."""
    import time

    import open3d as o3d

    t0 = time.perf_counter()
    if not parts:
        raise InputError("distance field: no environment parts")
    V = np.concatenate([p.vertices for p in parts])
    offs = np.cumsum([0] + [len(p.vertices) for p in parts])
    F = np.concatenate([p.faces + o for p, o in zip(parts, offs[:-1], strict=True)])
    env_lo, env_hi = V.min(axis=0), V.max(axis=0)
    lo = env_lo - pad_m
    hi = env_hi + pad_m
    if cover is not None:  # the grid also covers this box (e.g. the scans' occupancy grid)
        lo = np.minimum(lo, np.asarray(cover[0], float))
        hi = np.maximum(hi, np.asarray(cover[1], float))
    if z_range is not None:
        lo[2], hi[2] = max(lo[2], z_range[0]), min(hi[2], z_range[1])
        if hi[2] <= lo[2]:
            lo[2], hi[2] = z_range
    if align_m:  # the grid's origin on a multiple of align_m (e.g. the occupancy voxels)
        lo = np.floor(lo / align_m) * align_m
    elif reuse is not None and reuse.shared is not None and reuse.h == h:
        lo = reuse.origin + np.floor((lo - reuse.origin) / h) * h  # on its lattice
    dims = tuple(int(v) for v in np.ceil((hi - lo) / h).astype(int) + 1)
    if int(np.prod(dims)) > max_nodes:
        raise InputError(
            f"distance field: {dims} = {np.prod(dims):,} nodes at h = {h} m exceeds max_nodes "
            f"{max_nodes:,}; raise the grid spacing (WorldConfig.grid_m)"
        )
    origin = lo
    # 1. surface samples -> occupied nodes -> EDT
    occ, n_samples, cover = occupied_nodes(V, F, h, origin, h, dims)
    t1 = time.perf_counter()
    edt_v = edt(occ, h)
    t2 = time.perf_counter()
    half_diag = 0.5 * math.sqrt(3.0) * h
    lo_v = edt_v - np.float32(cover + half_diag)
    np.maximum(lo_v, 0.0, out=lo_v)
    hi_v = edt_v + np.float32(half_diag)
    # 2. exact distances in the band
    # block by block (nearby queries in a row: the search tree's cache)
    from flexdrake.world.lattice_kernels import blocked_nonzero, node_points

    band = blocked_nonzero(lo_v <= band_m, 8)  # lo_v >= 0 and band_m > 0: the same nodes
    n_skipped, bounds_o = 0, None
    if other is not None and all(p.sign == "surface" for p in parts):
        bounds_o = other(origin, h, dims)
    if bounds_o is not None:
        hi_o = bounds_o[1].reshape(-1)
        need = lo_v.reshape(-1)[band] < hi_o[band] + np.float32(F32_EPS_M)
        n_skipped = int(len(band) - need.sum())
        band = band[need]
    if scene is None:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(V.astype(np.float32)), o3d.core.Tensor(F.astype(np.uint32))
        )
    d = np.full(len(band), np.nan, np.float32)
    n_reused = 0
    if reuse is not None and reuse.shared is not None and reuse.h == h:
        off = (origin - reuse.origin) / h
        if np.all(np.abs(off - np.rint(off)) < 1e-6):  # the same lattice
            J = np.column_stack(np.unravel_index(band, dims)) + np.rint(off).astype(np.int64)
            ok = np.all((J >= 0) & (J < np.array(reuse.shared.shape)), axis=1)
            d[ok] = reuse.shared[J[ok, 0], J[ok, 1], J[ok, 2]]
            n_reused = int(np.count_nonzero(~np.isnan(d)))
            del J
    ask = np.flatnonzero(np.isnan(d)) if n_reused else np.arange(len(band))
    dims_a, origin_a = np.array(dims, np.int64), np.asarray(origin, float)
    if not len(ask):  # build the search tree now all the same (open3d builds it lazily)
        scene.compute_distance(o3d.core.Tensor(origin[None].astype(np.float32)))
    shared = None
    if share_above is not None:
        shared = np.full(dims, np.nan, np.float32)
        sh_f = shared.reshape(-1)
        # above the cut by more than the float32 geometry's error
        z_share = float(share_above) + F32_EPS_M
    chunk = 1_000_000
    for s in range(0, len(ask), chunk):
        sl = ask[s : s + chunk]
        q = o3d.core.Tensor(node_points(band[sl], dims_a, origin_a, float(h)))
        if shared is None:
            d[sl] = scene.compute_distance(q).numpy()
            continue
        cp = scene.compute_closest_points(q)["points"].numpy()
        dd = np.linalg.norm(cp - q.numpy(), axis=1)  # what compute_distance gives
        d[sl] = dd
        up = cp[:, 2] > z_share
        sh_f[band[sl[up]]] = dd[up]
    t3 = time.perf_counter()
    lo_f, hi_f = lo_v.reshape(-1), hi_v.reshape(-1)
    lo_f[band] = d - F32_EPS_M
    hi_f[band] = d + F32_EPS_M
    # 3. signs (see :func:`_material_nodes`)
    signed = [p for p in parts if p.sign != "surface"]
    n_inside = n_shell = 0
    if signed:
        z_min = max(p.z_min for p in signed)
        mat_nodes, on, n_shell = _material_nodes(signed, lo_f, dims, origin, h)
        n_inside = int(mat_nodes.sum())
        # inside: d in [-hi_u, -lo_u]; with a floor cut the boundary also holds the cap at
        # z = z_min: inside d <= -min(lo_u, z - z_min), below the cut d >= min(lo_u, z_min - z)
        hi_in = lo_f
        lo_out = lo_f
        if math.isfinite(z_min):
            zn = (np.arange(dims[2]) * h + origin[2]).astype(np.float32)
            zf = np.broadcast_to(zn, dims).reshape(-1)
            hi_in = np.minimum(lo_f, np.maximum(zf - z_min, 0.0))
            lo_out = np.where(zf < z_min, np.minimum(lo_f, z_min - zf), lo_f)
        lo_new = np.where(mat_nodes | on, -hi_f, lo_out)
        hi_new = np.where(mat_nodes & ~on, -hi_in, hi_f)
        lo_f, hi_f = lo_new, hi_new
    t4 = time.perf_counter()
    info = {
        "grid_m": h,
        "dims": list(dims),
        "nodes": int(np.prod(dims)),
        "band_nodes": len(band),
        "band_nodes_merged_away": n_skipped,
        "band_nodes_reused": n_reused,
        "band_m": band_m,
        "inside_nodes": n_inside,
        "sign_tested_nodes": n_shell,
        "triangles": len(F),
        "samples": n_samples,
        "time_samples_s": t1 - t0,
        "time_edt_s": t2 - t1,
        "time_exact_s": t3 - t2,
        "time_sign_s": t4 - t3,
        "time_total_s": t4 - t0,
    }
    return DistanceField(
        origin=origin,
        h=float(h),
        dims=dims,
        lo=lo_f.reshape(dims).astype(np.float32),
        hi=hi_f.reshape(dims).astype(np.float32),
        env_lo=env_lo,
        env_hi=env_hi,
        has_hollow=any(p.sign == "hollow" for p in parts),
        info=info,
        shared=shared,
    )
