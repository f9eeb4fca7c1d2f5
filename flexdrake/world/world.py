"""The collision world: :func:`build_world` and :class:`World`.

Fast path (conservative): sphere trees that contain the robot's primitives, placed by
vectorised forward kinematics, against a distance field of the room with provable lower
bounds (:mod:`.field`); a sphere is refined only where its bound cannot decide. Robot
self-collision: Drake's exact SceneGraph signed distance (parent-child pairs filtered).

Floor rule (the crawler): the crawler's primitives start ``floor_clearance_m`` (10 mm) above
the floor at z = 0, and a scanned floor is noisy, so the crawler's links (the children of the
planar joint) are checked against the environment *cut at z = floor band* (every part sliced
by the plane, solids capped): the floor itself, markings and noise below the band are
exempt; walls, rubble and anything else reaching above the band still count, with the
full margin. Every other link sees the whole environment (the floor included).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from flexdrake.errors import InputError
from flexdrake.world import paths
from flexdrake.world.drake_model import DrakeModel
from flexdrake.world.field import DistanceField, FieldPart, build_field, clip_above
from flexdrake.world.kinematics import Kinematics
from flexdrake.world.parts import WorldPart, environment_parts
from flexdrake.world.reports import CollisionReport, Contact, ManyReport, PathReport
from flexdrake.world.selfcheck import SelfScreen, candidate_link_pairs
from flexdrake.world.shapes import robot_shapes
from flexdrake.world.spheres import SphereTree, build_sphere_tree
from flexdrake.world.verify import ExactVerifier


@dataclass
class WorldConfig:
    """Settings of :func:`build_world` (SI).

    margin_m : safety margin; a configuration whose clearance is below it is colliding
    grid_m : distance-field spacing h
    leaf_overshoot_m : how far the finest robot spheres may stick out of the primitives
    root_size_m : size of the coarsest sphere cells
    band_m : exact node values within this distance of the surface (0: margin + the
        largest leaf radius + 2 h, so that clearances up to the margin + 2 h stay within
        ``deviation_bound_m``)
    floor_band_m : the crawler ignores the environment below this height (< 0: the spec's
        ``crawler.floor_clearance_m``)
    horizon_m : clearances below this are refined to the leaves (above it the reported
        clearance is still a valid lower bound, just looser)
    self_horizon_m : robot-robot distances are computed up to this (a larger self clearance
        is reported as this value, still a lower bound)
    verify_spacing_m : sample spacing of the exact verifier on the robot's surfaces
    threads : worker threads of check_many (0: all cores)
    max_nodes : largest distance-field grid
    """

    margin_m: float = 0.02
    grid_m: float = 0.025
    leaf_overshoot_m: float = 0.01
    root_size_m: float = 0.4
    band_m: float = 0.0
    floor_band_m: float = -1.0
    horizon_m: float = 0.3
    self_horizon_m: float = 0.1
    verify_spacing_m: float = 0.005
    threads: int = 0
    max_nodes: int = 60_000_000
    chunk: int = 1024

    def validate(self) -> None:
        for name in ("grid_m", "leaf_overshoot_m", "root_size_m", "horizon_m", "verify_spacing_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"WorldConfig.{name} = {v!r}: expected a positive length (m)")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise InputError(f"WorldConfig.margin_m = {self.margin_m!r}: expected >= 0 m")


def _field_part(p: WorldPart) -> FieldPart:
    return FieldPart(
        p.name, np.asarray(p.mesh.vertices, float), np.asarray(p.mesh.faces, np.int64), p.sign
    )


def _floor_cut(fparts: list[FieldPart], z_cut: float) -> list[FieldPart]:
    """The environment above the plane z = z_cut: triangles clipped to it; closed parts keep
    their material (above the cut) through the original mesh's occupancy."""
    out = []
    for p in fparts:
        V, F = clip_above(p.vertices, p.faces, z_cut)
        if len(F) == 0:
            continue
        if p.sign == "surface":
            out.append(FieldPart(p.name, V, F, "surface"))
        else:
            out.append(FieldPart(p.name, V, F, p.sign, occupancy_of=p, z_min=z_cut))
    return out


def _group_min(values: np.ndarray, group: np.ndarray, out: np.ndarray) -> None:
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


class World:
    """The robot and its environment; see :func:`build_world`."""

    def __init__(self, robot, parts: list[WorldPart], config: WorldConfig):
        self.config = config
        self.robot = robot
        self.spec = robot.spec
        self.parts = parts
        self.position_names = list(robot.position_names)
        self.nq = len(self.position_names)
        self.kin = Kinematics(self.spec, self.position_names)
        self.shapes = robot_shapes(self.spec, self.kin.link_names)
        self.tree: SphereTree = build_sphere_tree(
            self.shapes, config.leaf_overshoot_m, config.root_size_m
        )
        h = config.grid_m
        leaf_r = float(self.tree.radius[self.tree.leaf].max())
        band = config.band_m or (config.margin_m + leaf_r + 2.0 * h)
        band = max(band, 2.0 * h)
        pad = band + 2.0 * h
        self.floor_links = set(self.kin.planar_children)
        self.floor_z = (
            config.floor_band_m
            if config.floor_band_m >= 0
            else float(self.spec.crawler.floor_clearance_m)
        )
        fparts = [_field_part(p) for p in parts]
        floor_parts = _floor_cut(fparts, self.floor_z)
        self.field: DistanceField | None = None
        self.floor_field: DistanceField | None = None
        if fparts:
            self.field = build_field(fparts, h, band, pad, max_nodes=config.max_nodes)
        is_floor = np.array([self.kin.link_names[k] in self.floor_links for k in self.tree.link])
        self._node_floor = is_floor
        if floor_parts:
            top = float((self.tree.centre_L[is_floor, 2] + self.tree.radius[is_floor]).max())
            self.floor_field = build_field(
                floor_parts, h, band, pad, z_range=(-pad, top + pad), max_nodes=config.max_nodes
            )
        self.drake = DrakeModel(self.spec, parts)
        if self.drake.position_names != self.position_names:
            raise InputError("world: the robot's position names differ from the diagram's")
        import threading

        self._lock = threading.Lock()
        self._spare = [self.drake]
        self.self_screen = SelfScreen(
            self.tree, candidate_link_pairs(self.drake, self.kin.link_names), config.margin_m
        )
        self.verifier = ExactVerifier(
            self.shapes, fparts, floor_parts, self.floor_links, config.verify_spacing_m
        )
        # worst cases of (true clearance - reported lower bound): within the band of exact
        # node values (clearances up to near_band_m), and beyond it (EDT node bounds)
        self.band_m = band
        self.near_band_m = band - leaf_r
        self.deviation_bound_m = self.tree.leaf_overshoot_max + math.sqrt(3.0) * h + 4e-5
        self.deviation_bound_far_m = self.deviation_bound_m + (1.0 + math.sqrt(3.0)) * h
        self._angle_idx, self._linear_idx = paths.joint_kinds(self)

    # -- inputs ---------------------------------------------------------------------------
    @property
    def margin_m(self) -> float:
        return self.config.margin_m

    def check_q(self, q, name: str = "q") -> np.ndarray:
        """``q`` as (nq,) float; InputError naming the problem (length, NaN)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise InputError(
                f"{name}: expected shape ({self.nq},) (positions {self.position_names}), "
                f"got {q.shape}"
            )
        if not np.isfinite(q).all():
            bad = [self.position_names[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise InputError(f"{name}: non-finite values for {bad}")
        return q

    def check_Q(self, Q, name: str = "Q") -> np.ndarray:
        Q = np.asarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.nq:
            raise InputError(f"{name}: expected shape (m, {self.nq}), got {Q.shape}")
        bad = ~np.isfinite(Q)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise InputError(f"{name}: row {r}, {self.position_names[c]} is {Q[r, c]}")
        return Q

    def q_from_dict(self, values: dict[str, float]) -> np.ndarray:
        return self.robot.q_from_dict(values)

    # -- the fast path --------------------------------------------------------------------
    def _field_bounds(self, c: np.ndarray, floor: np.ndarray):
        # one field for every sphere: no split (same values as the split below)
        n_floor = int(np.count_nonzero(floor))
        if n_floor == 0 and self.field is not None:
            return self.field.bounds(c)
        if n_floor == len(c) and self.floor_field is not None:
            return self.floor_field.bounds(c)
        lo = np.full(len(c), np.inf)
        hi = np.full(len(c), np.inf)
        for fld, sel in ((self.field, ~floor), (self.floor_field, floor)):
            if fld is None or not sel.any():
                continue
            a, b = fld.bounds(c[sel])
            lo[sel], hi[sel] = a, b
        return lo, hi

    def _env(self, R, p, keep_contacts=False, decide=False, horizon=None, witness=None):
        """Robot-environment clearance bounds for link poses R (m, nl, 3, 3), p (m, nl, 3).

        A sphere is refined while its lower bound is below max(margin, U) (U: the config's
        best upper bound, capped at the horizon), unless its upper bound is already below the
        margin (a certain contact). With ``decide``, a configuration stops as soon as its
        verdict is fixed (a final sphere below the margin); its lower bound then is the
        minimum over its current spheres (still a valid lower bound). ``horizon`` overrides
        the config's (0: refine only to decide the verdict).

        Returns (lower (m,), upper (m,), contacts) where contacts is a list of arrays
        (config (k,), node (k,), centre_W (k, 3), lower (k,)) of final spheres below the
        margin, one entry per level."""
        m = len(R)
        t = self.tree
        margin = self.config.margin_m
        horizon = self.config.horizon_m if horizon is None else horizon
        lower = np.full(m, np.inf)
        upper = np.full(m, np.inf)
        contacts = []
        if self.field is None and self.floor_field is None:
            return lower, upper, contacts
        cfg = np.repeat(np.arange(m), len(t.roots))
        node = np.tile(t.roots, m)
        parent_lb = np.full(len(node), -np.inf)
        link_hit = np.zeros((m, len(self.kin.link_names)), bool) if keep_contacts else None
        while len(node):
            lk = t.link[node]
            c = np.einsum("nij,nj->ni", R[cfg, lk], t.centre_L[node]) + p[cfg, lk]
            flo, fhi = self._field_bounds(c, self._node_floor[node])
            # a child holds part of its parent's piece of the shape, so the parent's bound
            # holds for it too: bounds only rise with refinement (verdicts are monotone)
            slb = np.maximum(flo - t.radius[node], parent_lb)
            # the shape's clearance is at most d(c) + sd_S(c) when c is outside the shape;
            # inside (depth delta), at most d(c) - min(delta, d(c)) (walk towards the room)
            sd = t.overshoot[node] - t.radius[node]
            sub = np.where(sd >= 0, fhi + sd, fhi - np.clip(flo, 0.0, -sd))
            _group_min(sub, cfg, upper)
            thr = np.maximum(margin, np.minimum(upper, horizon))[cfg]
            refine = (slb < thr) & ~t.leaf[node] & (sub >= margin)
            final = ~refine
            _group_min(slb[final], cfg[final], lower)
            if witness is not None:
                witness.append((cfg[final], node[final], c[final], slb[final]))
            if keep_contacts:
                hit = final & (slb < margin)
                if hit.any():
                    contacts.append((cfg[hit], node[hit], c[hit], slb[hit]))
                    link_hit[cfg[hit], lk[hit]] = True
                # a link already in contact needs no finer spheres below the margin
                drop = refine & (slb < margin) & link_hit[cfg, lk]
                if drop.any():
                    _group_min(slb[drop], cfg[drop], lower)
                    refine &= ~drop
            if decide:
                done = (lower < margin)[cfg]
                _group_min(slb[refine & done], cfg[refine & done], lower)
                refine &= ~done
            ch = t.children[node[refine]]
            valid = ch >= 0
            k = valid.sum(axis=1)
            cfg = np.repeat(cfg[refine], k)
            parent_lb = np.repeat(slb[refine], k)
            node = ch[valid]
        return lower, upper, contacts

    def _env_contacts(self, raw) -> list[Contact]:
        """Group raw sphere contacts (one configuration) by (link, part); the part and the
        point come from the true mesh (closest point to the sphere centre)."""
        import open3d as o3d

        if not raw:
            return []
        node = np.concatenate([r[1] for r in raw])
        centre = np.concatenate([r[2] for r in raw])
        lb = np.concatenate([r[3] for r in raw])
        out = []
        for floor in (False, True):
            sc = self.verifier.floor if floor else self.verifier.full
            sel = np.flatnonzero(self._node_floor[node] == floor)
            if not len(sel) or sc is None:
                continue
            res = sc.scene.compute_closest_points(o3d.core.Tensor(centre[sel].astype(np.float32)))
            cp = res["points"].numpy().astype(float)
            gid = res["geometry_ids"].numpy().astype(np.int64)
            link = self.tree.link[node[sel]]
            key = link * (len(sc.names) + 1) + gid
            order = np.lexsort((lb[sel], key))
            first = order[np.r_[True, key[order][1:] != key[order][:-1]]]
            for i in first:
                out.append(
                    Contact(
                        self.kin.link_names[link[i]],
                        sc.names[int(gid[i])],
                        "environment",
                        float(lb[sel][i]),
                        cp[i],
                    )
                )
        return sorted(out, key=lambda c: c.distance_m)

    def check(self, q) -> CollisionReport:
        """Conservative check of one configuration ``q`` (nq,): never free when touching."""
        q = self.check_q(q)
        self_h = max(self.config.self_horizon_m, self.margin_m)
        R, p, self_d, pairs = self.drake.poses_and_self(
            q, self.kin.link_names, self_h, self.margin_m
        )
        lo, up, raw = self._env(R, p, keep_contacts=True)
        contacts = self._env_contacts(raw)
        for s in pairs:
            contacts.append(Contact(s.link_a, s.link_b, "self", s.distance_m, s.point_W))
        env_lo, env_up = float(lo[0]), float(up[0])
        lower = min(env_lo, self_d)
        upper = min(env_up, self_d)
        colliding = lower < self.margin_m
        return CollisionReport(
            colliding=bool(colliding),
            min_clearance_m=lower,
            contacts=contacts,
            margin_m=self.margin_m,
            deviation_m=float(max(upper - lower, 0.0)) if math.isfinite(upper) else math.inf,
            status="colliding" if colliding else "free",
            reason=(
                f"{len(contacts)} contact(s) within the {self.margin_m} m margin"
                if colliding
                else f"clearance >= {lower:.4f} m"
            ),
            env_clearance_m=env_lo,
            self_clearance_m=self_d,
        )

    def _many_chunk(self, Q: np.ndarray, accurate: bool = False):
        """Environment bounds for a chunk; self clearance exactly (Drake) where the
        environment says free, else the root-sphere-pair lower bound (the verdict is already
        colliding, and the minimum stays a valid lower bound)."""
        R, p = self.kin.poses(Q)
        env, _, _ = self._env(R, p, decide=True, horizon=None if accurate else 0.0)
        self_d = np.empty(len(Q))
        col = env < self.margin_m
        if col.any():
            self_d[col] = self.self_screen.link_bound(R[col], p[col])
        horizon = max(self.config.self_horizon_m, self.margin_m)
        model = self._acquire_drake()
        try:
            for i in np.flatnonzero(~col):
                self_d[i] = model.min_self_distance(Q[i], horizon)
        finally:
            self._release_drake(model)
        return env, self_d

    def _acquire_drake(self) -> DrakeModel:
        with self._lock:
            if self._spare:
                return self._spare.pop()
        return DrakeModel(self.spec, [])  # robot only: self-collision needs nothing else

    def _release_drake(self, model: DrakeModel) -> None:
        with self._lock:
            self._spare.append(model)

    def check_many(self, Q, accurate: bool = False) -> ManyReport:
        """Check every row of Q (m, nq): arrays ``colliding`` (m,) and ``min_clearance_m``
        (m,), in threads over chunks (one Drake context per thread).

        The verdicts are those of :meth:`check`. ``min_clearance_m`` is always a lower bound;
        by default spheres are refined only as far as the verdict needs (fast), with
        ``accurate`` as far as :meth:`check` refines (within its deviation bound below the
        horizon). For colliding configurations the self-collision part of the bound is
        coarse (one sphere per link)."""
        Q = self.check_Q(Q)
        m = len(Q)
        n_threads = self.config.threads or os.cpu_count() or 1
        chunk = self.config.chunk
        pieces = [Q[s : s + chunk] for s in range(0, m, chunk)]
        if n_threads > 1 and len(pieces) > 1:
            with ThreadPoolExecutor(n_threads) as pool:
                out = list(pool.map(lambda x: self._many_chunk(x, accurate), pieces))
        else:
            out = [self._many_chunk(x, accurate) for x in pieces]
        if not out:
            z = np.zeros(0)
            return ManyReport(z.astype(bool), z, z, z)
        env = np.concatenate([o[0] for o in out])
        self_d = np.concatenate([o[1] for o in out])
        lower = np.minimum(env, self_d)
        return ManyReport(lower < self.margin_m, lower, env, self_d)

    # -- paths ----------------------------------------------------------------------------
    # -- paths (see :mod:`.paths`) ---------------------------------------------------------
    def max_displacement(self, Qa: np.ndarray, Qb: np.ndarray) -> np.ndarray:
        """(k,) bound (m) on how far any point of the robot moves between rows of Qa, Qb."""
        return paths.max_displacement(self, Qa, Qb)

    def interpolate(self, qs, max_step_rad: float, max_step_m: float):
        """(Q (n, nq), segment (n,), t (n,)) samples of the path through qs (k, nq)."""
        return paths.interpolate(self, qs, max_step_rad, max_step_m)

    def check_path(
        self, qs, max_step_rad: float = math.radians(0.5), max_step_m: float = 0.005
    ) -> PathReport:
        """First contact along the piecewise-linear path through qs (k, nq), checked at
        every interpolated step (see :func:`flexdrake.world.paths.check_path`)."""
        return paths.check_path(self, qs, max_step_rad, max_step_m)

    # -- exact ----------------------------------------------------------------------------
    def verify(self, q) -> CollisionReport:
        """The exact answer, independent of the field and the sphere trees: dense samples of
        every primitive against the true triangles (open3d), robot-robot by SceneGraph.
        ``min_clearance_m`` is the sampled clearance (>= the truth by at most
        ``deviation_m`` = the sample cover); ``colliding`` uses the lower end."""
        q = self.check_q(q)
        R, p = self.drake.link_poses(q, self.kin.link_names)
        horizon = max(self.config.horizon_m, self.margin_m)
        res, skipped = self.verifier.shape_results(R[0], p[0], horizon)
        cover = self.verifier.cover_m
        pairs = self.drake.self_pairs(q, horizon)
        env_d = min([r.distance_m for r in res], default=skipped)
        self_d = min([s.distance_m for s in pairs], default=horizon)
        contacts = []
        seen = {}
        for r in res:
            if r.distance_m - cover < self.margin_m:
                key = (r.link, r.part)
                if key not in seen or r.distance_m < seen[key].distance_m:
                    seen[key] = Contact(r.link, r.part, "environment", r.distance_m, r.point_env_W)
        contacts += sorted(seen.values(), key=lambda c: c.distance_m)
        for s in pairs:
            if s.distance_m < self.margin_m:
                contacts.append(Contact(s.link_a, s.link_b, "self", s.distance_m, s.point_W))
        sampled = min(env_d, self_d)
        lower = min(env_d - cover, self_d)
        colliding = lower < self.margin_m
        return CollisionReport(
            colliding=bool(colliding),
            min_clearance_m=float(sampled),
            contacts=contacts,
            margin_m=self.margin_m,
            deviation_m=cover,
            status="colliding" if colliding else "free",
            reason="exact: sampled primitives vs the true triangles; robot-robot by SceneGraph",
            exact=True,
            env_clearance_m=float(env_d),
            self_clearance_m=float(self_d),
        )

    # -- drawing --------------------------------------------------------------------------
    def clearance_gradient(self, q):
        """The clearance lower bound at q (nq,) and its gradient (nq,) for optimisers (see
        :func:`flexdrake.world.gradient.clearance_gradient`)."""
        from flexdrake.world.gradient import clearance_gradient

        return clearance_gradient(self, q)

    def contact_points(self, report: CollisionReport) -> np.ndarray:
        """(k, 3) world points of the report's contacts, metres (for red markers)."""
        if not report.contacts:
            return np.zeros((0, 3))
        return np.array([c.point_W for c in report.contacts], float)

    def environment_meshes(self):
        """Yield (name, trimesh.Trimesh) of every environment part, for drawing."""
        for p in self.parts:
            yield p.name, p.mesh

    def info(self) -> dict:
        """What the world is made of, and how conservative it is."""
        return {
            "parts": [{"name": p.name, "kind": p.kind, "sign": p.sign} for p in self.parts],
            "margin_m": self.margin_m,
            "floor_band_m": self.floor_z,
            "floor_links": sorted(self.floor_links),
            "spheres": self.tree.summary(),
            "field": None if self.field is None else self.field.info,
            "floor_field": None if self.floor_field is None else self.floor_field.info,
            "deviation_bound_m": self.deviation_bound_m,
            "deviation_bound_far_m": self.deviation_bound_far_m,
            "near_band_m": self.near_band_m,
            "verify_cover_m": self.verifier.cover_m,
        }


def build_world(robot=None, environment=None, margin_m: float = 0.02, config=None) -> World:
    """Build the collision world of ``robot`` (a :class:`flexdrake.robot.Robot`, a
    RobotSpec, or None for the default spec) in ``environment`` (see
    :func:`flexdrake.world.parts.environment_parts`: an Environment, a dict of meshes, files,
    primitives, or a list of them).

    margin_m : safety margin (m), overrides ``config.margin_m``
    config : :class:`WorldConfig`
    """
    import dataclasses

    from flexdrake.robot import RobotSpec, build, load_spec

    config = dataclasses.replace(config or WorldConfig(), margin_m=float(margin_m))
    config.validate()
    if robot is None or isinstance(robot, RobotSpec):
        robot = build(robot or load_spec())
    parts = environment_parts(environment)
    return World(robot, parts, config)
