"""A conservative screen for robot self-collision with the same sphere trees.

For every link pair that SceneGraph does not filter (Drake excludes parent-child pairs), the
root spheres are paired and refined (the larger sphere of a pair is split) while a pair's
lower bound ``|c_a - c_b| - r_a - r_b`` is below the margin. A configuration whose leaves
still come within the margin is *undecided* and goes to Drake's exact query; every other
configuration is free of self-collision with the pair bound as a lower bound on the clearance.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from flexdrake.world.drake_model import LazySelfPair
from flexdrake.world.spheres import SphereTree, group_min

#: the self screen's budget in :meth:`World.check` (tight: refined to the leaves, the
#: reported bound within the leaves' overshoot of the truth)
TIGHT_BUDGET = 1 << 30


def candidate_link_pairs(drake_model, link_names: list[str]) -> list[tuple[int, int]]:
    """Link index pairs (a < b) that SceneGraph checks for collision (not filtered)."""
    inspector = drake_model.scene_graph.model_inspector()
    index = {n: i for i, n in enumerate(link_names)}
    pairs = set()
    for ga, gb in inspector.GetCollisionCandidates():
        a = drake_model._body_of.get(ga)
        b = drake_model._body_of.get(gb)
        if a in index and b in index and a != b:
            i, j = sorted((index[a], index[b]))
            pairs.add((i, j))
    return sorted(pairs)


class SelfScreen:
    """Sphere-pair screen of self-collision (see the module docstring)."""

    def __init__(self, tree: SphereTree, link_pairs: list[tuple[int, int]], margin_m: float):
        self.tree = tree
        self.margin = margin_m
        roots_of = {}
        for r in tree.roots:
            roots_of.setdefault(int(tree.link[r]), []).append(int(r))
        a, b = [], []
        for i, j in link_pairs:
            for ra in roots_of.get(i, []):
                for rb in roots_of.get(j, []):
                    a.append(ra)
                    b.append(rb)
        self.a0 = np.array(a, np.int64)
        self.b0 = np.array(b, np.int64)
        # one bounding sphere per link, for link_bound
        self.links = np.array(sorted(roots_of), np.int64)
        pos = {int(k): i for i, k in enumerate(self.links)}
        self.link_centre = np.zeros((len(self.links), 3))
        self.link_radius = np.zeros(len(self.links))
        for k, rs in roots_of.items():
            c = tree.centre_L[rs].mean(axis=0)
            self.link_centre[pos[k]] = c
            self.link_radius[pos[k]] = float(
                (np.linalg.norm(tree.centre_L[rs] - c, axis=1) + tree.radius[rs]).max()
            )
        pairs = [(pos[i], pos[j]) for i, j in link_pairs if i in pos and j in pos]
        self.la = np.array([i for i, _ in pairs], np.int64)
        self.lb = np.array([j for _, j in pairs], np.int64)

    def link_bound(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(m,) lower bound on the self clearance from one sphere per link (containing the
        link's root spheres), over the candidate link pairs. Cheap and loose."""
        if not len(self.la):
            return np.full(len(R), np.inf)
        C = np.einsum("mnij,nj->mni", R[:, self.links], self.link_centre) + p[:, self.links]
        gap = np.linalg.norm(C[:, self.la] - C[:, self.lb], axis=2)
        return (gap - self.link_radius[self.la] - self.link_radius[self.lb]).min(axis=1)

    def screen(self, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link poses R (m, nl, 3, 3), p (m, nl, 3) -> (lower (m,), undecided (m,) bool)."""
        m = len(R)
        t = self.tree
        lower = np.full(m, np.inf)
        undecided = np.zeros(m, bool)
        n0 = len(self.a0)
        if n0 == 0:
            return lower, undecided
        cfg = np.repeat(np.arange(m), n0)
        a = np.tile(self.a0, m)
        b = np.tile(self.b0, m)
        while len(a):
            la, lb_ = t.link[a], t.link[b]
            ca = np.einsum("nij,nj->ni", R[cfg, la], t.centre_L[a]) + p[cfg, la]
            cb = np.einsum("nij,nj->ni", R[cfg, lb_], t.centre_L[b]) + p[cfg, lb_]
            low = np.linalg.norm(ca - cb, axis=1) - t.radius[a] - t.radius[b]
            close = low < self.margin
            both_leaf = t.leaf[a] & t.leaf[b]
            stuck = close & both_leaf
            undecided[cfg[stuck]] = True
            refine = close & ~both_leaf & ~undecided[cfg]
            final = ~refine
            group_min(low[final], cfg[final], lower)
            # split the larger non-leaf sphere of each pair
            split_a = refine & ~t.leaf[a] & ((t.radius[a] >= t.radius[b]) | t.leaf[b])
            split_b = refine & ~split_a
            new_cfg, new_a, new_b = [], [], []
            for sel, which in ((split_a, "a"), (split_b, "b")):
                if not sel.any():
                    continue
                ch = t.children[(a if which == "a" else b)[sel]]
                valid = ch >= 0
                k = valid.sum(axis=1)
                other = np.repeat((b if which == "a" else a)[sel], k)
                new_cfg.append(np.repeat(cfg[sel], k))
                new_a.append(ch[valid] if which == "a" else other)
                new_b.append(other if which == "a" else ch[valid])
            if not new_cfg:
                break
            cfg = np.concatenate(new_cfg)
            order = np.argsort(cfg, kind="stable")
            cfg = cfg[order]
            a = np.concatenate(new_a)[order]
            b = np.concatenate(new_b)[order]
        return lower, undecided


def candidate_shape_pairs(drake_model, link_names: list[str], shapes) -> tuple[list, list]:
    """The geometry pairs SceneGraph checks between different links, as pairs of the sphere
    trees' shapes: (pairs, geoms) with pairs[k] = (shape index a, shape index b) (-1 where a
    geometry is none of ``shapes``: the spheres cannot screen it) and geoms[k] = [(id_A,
    id_B)], ordered by id (as Drake orders a pairwise query's results)."""
    inspector = drake_model.scene_graph.model_inspector()
    index = {n: i for i, n in enumerate(link_names)}
    of_shape = {(s.link_name, s.name): k for k, s in enumerate(shapes)}
    found = []
    for ga, gb in inspector.GetCollisionCandidates():
        a = drake_model._body_of.get(ga)
        b = drake_model._body_of.get(gb)
        if a in index and b in index and a != b:
            if ga.get_value() > gb.get_value():
                ga, gb, a, b = gb, ga, b, a
            sa = of_shape.get((a, inspector.GetName(ga).split("::")[-1]), -1)
            sb = of_shape.get((b, inspector.GetName(gb).split("::")[-1]), -1)
            found.append(((ga.get_value(), gb.get_value()), (sa, sb), (ga, gb)))
    found.sort(key=lambda f: f[0])
    return [f[1] for f in found], [[f[2]] for f in found]


def self_rows(drake_model, link_names: list[str], shapes) -> tuple:
    """The world's self rows: (shape_pairs, geoms) of :func:`candidate_shape_pairs`, names
    [(link_a, link_b)] (Drake's bodies, as its results name them) and the rows' closed forms
    (:class:`.compiled_pairs.ClosedPairs`: capsule-capsule and box-capsule pairs, which
    Drake's GJK reads up to millimetres long)."""
    from flexdrake.world.compiled_pairs import ClosedPairs

    shape_pairs, geoms = candidate_shape_pairs(drake_model, link_names, shapes)
    body = drake_model._body_of
    names = [(body[g[0][0]], body[g[0][1]]) for g in geoms]
    return shape_pairs, geoms, names, ClosedPairs(shapes, shape_pairs)


def exact_rows(world, dm, rows, lo, R, p, horizon: float, detail_below: float):
    """The exact signed distances of the world's self rows ``rows`` (indices into its geometry
    pairs) at link poses R (nl, 3, 3), p (nl, 3), the configuration already set in ``dm`` (a
    RobotQuery): (d, pairs) as :meth:`RobotQuery.pair_distances` (d the smallest, capped at
    ``horizon``; pairs the :class:`SelfPair` closer than ``detail_below``, their witness
    points computed when read). ``lo`` (n_pairs,) is the screen's answer
    (:meth:`.compiled.Kernels.self_one`), whose capsule-capsule and box-capsule rows below
    the screen's threshold are their exact closed-form values (:mod:`.compiled_pairs`);
    Drake answers the other rows."""
    d = float(horizon)
    pairs = []
    if not len(rows):
        return d, pairs
    table = world._closed_pairs
    drake = []
    for k in rows.tolist() if isinstance(rows, np.ndarray) else rows:
        if table.closed[k]:
            dk = float(lo[k])
            d = min(d, dk)
            if dk < detail_below:
                w = partial(_closed_witness, table, k, R, p)
                pairs.append(LazySelfPair(*world._self_names[k], dk, w))
        else:
            drake.extend(world._self_geoms[k])
    if drake:
        poses = (R, p, dm.geometry_frames(world.kin.link_names))
        dd, more = dm.pair_distances(drake, horizon, detail_below, poses)
        d = min(d, dd)
        pairs += more
    return d, pairs


def _closed_witness(table, k, R, p) -> tuple:
    return table.witness(k, R, p)[1:]


def self_distance(world, dm, R, p, horizon: float, detail_below: float):
    """The robot-robot clearance at the configuration set in ``dm`` (a RobotQuery; link poses R
    (nl, 3, 3), p (nl, 3)): (d, pairs), d the smallest robot-robot signed distance (m, exact,
    capped at ``horizon``) and pairs the :class:`SelfPair` closer than ``detail_below``; exact
    (:func:`exact_rows`) pair by pair where the sphere bound
    (:func:`flexdrake.world.compiled._self_core`) does not rule a pair out: every pair whose
    bound is below the margin (the contacts come from them), then the others in the order of
    their bounds while a bound is below the smallest distance found (an unasked pair lies at
    least its bound away: it is not nearer)."""
    kern = world._kernels
    lo = kern.self_one(R, p, world.margin_m, horizon, TIGHT_BUDGET)[0]
    # the closed-form rows' values are exact: their smallest is known; the rest are bounds
    ask, d_closed, rest = kern.self_split(lo, world._closed_pairs.closed, world.margin_m)
    d, pairs = exact_rows(world, dm, ask, lo, R, p, horizon, detail_below)
    d = min(d, float(d_closed))
    for k in rest.tolist():  # usually none below d: a contact found is nearer than any bound
        if lo[k] >= d:
            break
        d = min(d, exact_rows(world, dm, [k], lo, R, p, horizon, -np.inf)[0])
    return d, pairs


def self_pairs(world, dm, R, p, max_distance: float) -> list:
    """Every robot-robot pair closer than ``max_distance`` (m) at the configuration set in
    ``dm`` (link poses R (nl, 3, 3), p (nl, 3)), exact (:func:`exact_rows`): the rows whose
    sphere bound (a lower bound) is below it."""
    lo = world._kernels.self_one(R, p, world.margin_m, max_distance, TIGHT_BUDGET)[0]
    rows = np.flatnonzero(lo < max_distance)
    return exact_rows(world, dm, rows, lo, R, p, max_distance, max_distance)[1]
