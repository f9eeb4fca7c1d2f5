"""The collision world: :func:`build_world` and :class:`World`.

Fast path (conservative): sphere trees that contain the robot's primitives, placed by
vectorised forward kinematics, against a distance field of the room with provable lower
bounds (:mod:`.field`); a sphere is refined only where its bound cannot decide (compiled:
:mod:`.compiled`). Robot self-collision: Drake's exact SceneGraph signed distance on the
robot's own plant (parent-child pairs filtered), asked pair by pair only where the same
sphere trees, pair by pair, do not rule a pair out. The world builds no Drake plant: it uses
``robot.plant`` and ``robot.scene_graph`` (contexts from a pool, one per thread) and keeps
what it derives from the robot (kinematics, shapes, sphere trees) on the robot
(:meth:`Robot.cached`).

A configuration beyond the joint limits (``robot.limit_violation(q) > limit_tol``) is never
free: its status is ``invalid``, naming each position, its value and its limit.

Many configurations at once: :mod:`.batch` (``check_many``). The fast path: :mod:`.fastpath`.

Floor rule (the crawler): the crawler's primitives start ``floor_clearance_m`` (10 mm) above
the floor at z = 0, and a scanned floor is noisy, so the crawler's links (the children of the
planar joint) are checked against the environment *cut at z = floor band* (every part sliced
by the plane, solids capped): the floor itself, markings and noise below the band are
exempt; walls, rubble and anything else reaching above the band still count, with the
full margin. Every other link sees the whole environment (the floor included).
"""

from __future__ import annotations

import contextlib
import math
import threading
from functools import partial

import numpy as np

from flexdrake.errors import InputError
from flexdrake.results import Status
from flexdrake.world import exact, paths
from flexdrake.world.batch import ManyChecks
from flexdrake.world.bounds import Reach, environment_box, far_part_warnings
from flexdrake.world.config import WorldConfig
from flexdrake.world.drake_model import RobotQuery, SelfPair
from flexdrake.world.fastpath import FastPath
from flexdrake.world.field import DistanceField, FieldPart, build_field
from flexdrake.world.kinematics import Kinematics
from flexdrake.world.lattice import clip_above
from flexdrake.world.parts import WorldPart
from flexdrake.world.reports import CollisionReport, Contact, LazyContact, PathReport
from flexdrake.world.selfcheck import (
    SelfScreen,
    candidate_link_pairs,
    self_distance,
    self_rows,
)
from flexdrake.world.selfcheck import self_pairs as exact_self_pairs
from flexdrake.world.shapes import robot_shapes
from flexdrake.world.spheres import SphereTree, build_sphere_tree
from flexdrake.world.verify import ExactVerifier, shape_samples

__all__ = ["World", "WorldConfig"]

_KIND = {True: "signed", False: "unsigned_distance"}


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


class _Laps:
    """``lap(name)`` stores the wall time since the previous lap under ``name`` (s)."""

    def __init__(self, out: dict):
        import time

        self.out, self.clock = out, time.perf_counter
        self.t = self.clock()

    def __call__(self, name: str) -> None:
        t = self.clock()
        self.out[name], self.t = t - self.t, t


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _stages(total: int, desc: str):
    """A progress bar over the build's stages on stderr (:mod:`flexdrake.progress`: shown
    only after ~2 s, on a terminal, not under --json); a silent stand-in without it."""
    try:
        from flexdrake.progress import bar
    except ImportError:
        return _NoBar()
    return bar(total=total, desc=desc, unit="stage")


def _contact_text(contacts: list[Contact], k: int = 3) -> str:
    names = [
        c.describe() if c.kind == "unknown" else f"{c.link}-{c.other} {c.distance_m:.3f} m"
        for c in contacts[:k]
    ]
    more = f" and {len(contacts) - k} more" if len(contacts) > k else ""
    return ", ".join(names) + more


class World(FastPath, ManyChecks):
    """The robot and its environment; see :func:`build_world`.

    Attributes for other stages (viewers, planners)
    -----------------------------------------------
    robot : the :class:`flexdrake.robot.Robot` it was built from (not copied)
    plant, scene_graph, diagram : ``robot.plant`` etc., the one plant of record (the room is
        not in it: draw it from :meth:`environment_meshes`)
    parts : list[WorldPart], the environment (name, trimesh mesh in world, m; kind; sign)
    config : WorldConfig; margin_m : its margin
    env_box : (lo (3,), hi (3,)) bounding box of the environment (m), or None
    warnings : build-time warnings (e.g. a part far from the origin), also in every report
    kin, shapes, tree : vectorised kinematics, collision primitives, sphere trees (shared
        by every world of the same robot)

    Thread safety: :meth:`check`, :meth:`check_many`, :meth:`clearance`, :meth:`verify`,
    :meth:`check_path` and :meth:`clearance_gradient` may be called from several threads at
    once: each call takes a Drake context of its own from a pool (:meth:`query`).
    """

    def __init__(
        self, robot, parts: list[WorldPart], config: WorldConfig, occupancy=None, known_free=()
    ):
        # occupancy: what the scans saw (OccupancyMap); its voxel grid (grown to hold the
        # known-free poses, which are carved into it) is then covered by the fields, their
        # nodes on its voxel corners, and its unknown space merges in exactly (see .unknown)
        self.config = config
        self.robot = robot
        self.spec = robot.spec
        self.parts = parts
        self.plant, self.scene_graph, self.diagram = robot.plant, robot.scene_graph, robot.diagram
        self.position_names = list(robot.position_names)
        self.nq = len(self.position_names)
        #: wall time of each build stage, s (sphere trees: ~0 when cached on the robot)
        self.build_times_s: dict[str, float] = {}
        lap = _Laps(self.build_times_s)
        stages = _stages(4, "world")
        self.kin: Kinematics = robot.cached("world.kinematics", lambda: Kinematics(robot))
        # the same poses compiled: check, check_many (cached per robot, as the kinematics)
        from flexdrake.world.compiled_kin import CompiledKinematics

        self.fk = robot.cached("world.fk", lambda: CompiledKinematics(self.kin))
        self.shapes = robot.cached("world.shapes", lambda: robot_shapes(robot, self.kin.link_names))
        key = ("world.sphere_tree", float(config.leaf_overshoot_m), float(config.root_size_m))
        self.tree: SphereTree = robot.cached(
            key,
            lambda: build_sphere_tree(self.shapes, config.leaf_overshoot_m, config.root_size_m),
        )
        stages.update(1)
        lap("robot_spheres")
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
        is_floor = np.array([self.kin.link_names[k] in self.floor_links for k in self.tree.link])
        self._node_floor = is_floor
        unknown_grid = cover = align = None
        pre = (None, None)
        if occupancy is not None:
            from flexdrake.world.unknown import known_free_grid, lattice_bounds

            unknown_grid = known_free_grid(self, occupancy, known_free)
            cover, align = (unknown_grid.lo, unknown_grid.hi), unknown_grid.resolution_m
            # unknown space on the fields' lattices first: band nodes where it is nearer
            # than the room need no exact room distance (it wins the merge)
            pre = lattice_bounds(unknown_grid, self.floor_z, band + math.sqrt(3.0) * h)
        lap("unknown_grid")
        kw = {"max_nodes": config.max_nodes, "cover": cover, "align_m": align}
        fparts = [_field_part(p) for p in parts]
        floor_parts = _floor_cut(fparts, self.floor_z)
        self._lock = threading.Lock()
        first = RobotQuery(robot)
        self._pool: list[RobotQuery] = [first]
        link_pairs = candidate_link_pairs(first, self.kin.link_names)
        self.self_screen = SelfScreen(self.tree, link_pairs, config.margin_m)
        # the compiled fast path (:mod:`.compiled`), and Drake's geometry pairs as pairs of
        # the trees' shapes: the exact self distance only for the pairs the spheres leave
        rows = self_rows(first, self.kin.link_names, self.shapes)
        shape_pairs, self._self_geoms, self._self_names, self._closed_pairs = rows
        from flexdrake.world.compiled import Kernels

        self._kernels = Kernels(self.tree, is_floor, shape_pairs, self._closed_pairs)
        spacing = float(config.verify_spacing_m)
        samples = robot.cached(
            ("world.verify_samples", spacing), lambda: shape_samples(self.shapes, spacing)
        )
        # the verifier's scenes first: each field's exact distances come from the same scene,
        # so its search tree is built once, while the field is built (not at the first query)
        self.verifier = ExactVerifier(
            self.shapes, fparts, floor_parts, self.floor_links, spacing, samples
        )
        stages.update(1)
        lap("self_and_verifier")
        self.field: DistanceField | None = None
        self.floor_field: DistanceField | None = None
        if fparts:
            sc = self.verifier.full.scene if self.verifier.full is not None else None
            # the floor field takes the distances whose closest point is above its cut
            share = self.floor_z if floor_parts else None
            self.field = build_field(
                fparts, h, band, pad, other=pre[0], scene=sc, share_above=share, **kw
            )
        stages.update(1)
        lap("field")
        if floor_parts:
            top = float((self.tree.centre_L[is_floor, 2] + self.tree.radius[is_floor]).max())
            z_range = (-pad, top + pad)
            sc = self.verifier.floor.scene if self.verifier.floor is not None else None
            self.floor_field = build_field(
                floor_parts,
                h,
                band,
                pad,
                z_range=z_range,
                other=pre[1],
                scene=sc,
                reuse=self.field,
                **kw,
            )
        if self.field is not None:
            self.field.shared = None
        stages.update(1)
        stages.close()
        lap("floor_field")
        # worst cases of (true clearance - reported lower bound): within the band of exact
        # node values (clearances up to near_band_m), and beyond it (EDT node bounds)
        self.band_m = band
        self.near_band_m = band - leaf_r
        self.deviation_bound_m = self.tree.leaf_overshoot_max + math.sqrt(3.0) * h + 4e-5
        self.deviation_bound_far_m = self.deviation_bound_m + (1.0 + math.sqrt(3.0)) * h
        self.angle_idx, self.linear_idx = paths.joint_kinds(self)
        self.env_box = environment_box(parts)
        self.reach = Reach(robot, self.kin, self.tree)
        self._box = (
            (self.env_box[0].tolist(), self.env_box[1].tolist())
            if self.env_box is not None and self.reach.base_link >= 0
            else None
        )
        self._q_lo_tol = np.asarray(robot.q_lower, float) - config.limit_tol
        self._q_hi_tol = np.asarray(robot.q_upper, float) + config.limit_tol
        self.warnings: list[str] = far_part_warnings(parts)
        # unknown space (see :mod:`.unknown`): set by build_world from the scans' rays
        self.unknown_mode: str = "none"
        self.unknown_grid = None
        self.unknown_field = self.floor_unknown_field = None
        self._room_field = self._room_floor_field = None
        if unknown_grid is not None:
            from flexdrake.world.unknown import attach

            attach(self, unknown_grid, pre)
            self.unknown_mode = "unsafe"
            lap("unknown_merge")
        if not parts:
            self.warnings.append("no environment parts: only robot self-collision is checked")
        from flexdrake.world.compiled import warm_up

        warm_up(self)  # numba compiles (or loads) the kernels here, not in the first check
        lap("compiled")

    # -- inputs ---------------------------------------------------------------------------
    @property
    def margin_m(self) -> float:
        return self.config.margin_m

    @property
    def clearance_kind(self) -> str:
        """``signed`` when every part of the room is closed (its inside is known), else
        ``unsigned_distance``: the room figures near an open part are distances to it."""
        closed = all(p.sign != "surface" for p in self.parts)
        return "signed" if closed else "unsigned_distance"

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

    # -- Drake contexts (one per thread) ---------------------------------------------------
    @contextlib.contextmanager
    def query(self):
        """A :class:`RobotQuery` (a context of the robot's diagram) for this thread alone,
        returned to the pool afterwards: ``with world.query() as dm: dm.set_positions(q)``."""
        with self._lock:
            dm = self._pool.pop() if self._pool else None
        if dm is None:
            dm = RobotQuery(self.robot)
        try:
            yield dm
        finally:
            dm.set_positions(None)  # positions left unapplied stay with their user
            with self._lock:
                self._pool.append(dm)

    def self_pairs(self, q, max_distance: float) -> list[SelfPair]:
        """Robot-robot pairs closer than ``max_distance`` (m) at q (nq,), exact (capsules in
        closed form, the other shapes by SceneGraph; see :func:`.selfcheck.exact_rows`)."""
        q = self.check_q(q)
        R, p = self.fk.one(q)
        with self.query() as dm:
            dm.set_positions(q)
            return exact_self_pairs(self, dm, R[0], p[0], max_distance)

    # -- limits and whereabouts -----------------------------------------------------------
    def _limits(self, q: np.ndarray) -> tuple[float, list[str]]:
        if (q >= self._q_lo_tol).all() and (q <= self._q_hi_tol).all():  # fast path
            return 0.0, []
        v = float(self.robot.limit_violation(q))
        if v <= self.config.limit_tol:
            return v, []
        return v, self.robot.limit_problems(q, tol=self.config.limit_tol)

    def _whereabouts(self, p_base: np.ndarray) -> list[str]:
        """Build-time warnings plus one if the reach ball about p_base (3,) misses the room."""
        out = list(self.warnings)
        if self._box is not None:
            # the distance from p_base to the box, in plain floats (this runs on every check)
            d2 = 0.0
            for x, a, b in zip(p_base.tolist(), *self._box, strict=True):
                g = a - x if x < a else (x - b if x > b else 0.0)
                d2 += g * g
            if d2 > self.reach.radius_m**2:
                out.append(self.reach.outside_warning(p_base, self.env_box))
        return out

    def _report(self, q, p_base, env_lo, env_up, self_d, self_h, contacts, exact=False):
        """The CollisionReport of one configuration from its bounds (see :meth:`check`)."""
        margin = self.margin_m
        lower = min(env_lo, self_d)
        violation, problems = self._limits(q)
        # how far ``lower`` may sit below the true minimum: the truth is at most the room's
        # upper bound and the exact self distance (unknown above the self horizon)
        upper = min(env_up, self_d if self_d < self_h else math.inf)
        deviation = max(upper - lower, 0.0) if upper > lower else 0.0
        if problems:
            status = Status.INVALID
            reason = "beyond the joint limits: " + "; ".join(problems)
            if lower < margin:
                reason += f"; and {len(contacts)} contact(s): {_contact_text(contacts)}"
        elif lower < margin:
            status = Status.COLLIDING
            reason = (
                f"{len(contacts)} contact(s) within the {margin} m margin: "
                f"{_contact_text(contacts)}"
            )
        else:
            status, reason = Status.OK, ""
        touching = True if upper < 0 else (False if lower >= 0 else None)
        return CollisionReport(
            status=status,
            reason=reason,
            min_clearance_m=float(lower),
            env_clearance_m=float(env_lo),
            self_clearance_m=float(self_d),
            self_clearance_is_bound=bool(self_d >= self_h),
            margin_m=margin,
            deviation_m=float(deviation),
            limit_violation=violation,
            limit_problems=problems,
            exact=exact,
            contacts=contacts,
            warnings=self._whereabouts(p_base),
            clearance_kind=self.clearance_kind,
            touching=touching,
        )

    def _base(self, p) -> np.ndarray:
        """(m, 3) crawler origins from link positions p (m, n_links, 3)."""
        k = self.reach.base_link
        return p[:, k] if k >= 0 else np.zeros((len(p), 3))

    def check(self, q) -> CollisionReport:
        """Conservative check of one configuration ``q`` (nq,): never ok when touching (the
        clearance lower bound is below the margin) or beyond the joint limits.

        Returns a :class:`CollisionReport`: status ok | colliding | invalid, the room and the
        self clearance apart (lower bounds, m), contacts, limit problems and warnings."""
        q = self.check_q(q)
        self_h = max(self.config.self_horizon_m, self.margin_m)
        R, p = self.fk.one(q)
        with self.query() as dm:
            dm.set_positions(q)  # Drake's kinematics only if a self pair is asked
            self_d, pairs = self_distance(self, dm, R[0], p[0], self_h, self.margin_m)
        lo, up, raw = self._env_one(R, p)
        margin = self.margin_m
        if lo[0] < margin <= up[0] and self._limits(q)[0] <= self.config.limit_tol:
            # the exact second opinion where the field's bound cannot decide
            lo = np.maximum(lo, exact.env_lower(self, R, p))
            raw = (exact.contact_lower(self, raw) or raw) if lo[0] < self.margin_m else []
        contacts = self._env_contacts(raw)
        for s in pairs:  # the witness point when first read (LazySelfPair)
            w = partial(getattr, s, "point_W")
            contacts.append(LazyContact(s.link_a, s.link_b, "self", s.distance_m, w))
        return self._report(
            q, self._base(p)[0], float(lo[0]), float(up[0]), self_d, self_h, contacts
        )

    def clearance(self, q, horizon_m: float | None = None) -> float:
        """A lower bound (m) on the clearance of q (nq,): min of the room and the self
        clearance, as :meth:`check` computes it but without contacts or report (geometry
        only: the joint limits are ``robot.limit_violation``'s business).

        horizon_m : room clearances below it are refined to the leaves (None: the config's
            ``horizon_m``, tight within ``deviation_bound_m``); 0 refines only as far as the
            margin needs (fastest: any value >= the margin is then a loose bound). The self
            part is capped at the config's ``self_horizon_m``."""
        q = self.check_q(q)
        self_h = max(self.config.self_horizon_m, self.margin_m)
        R, p = self.fk.one(q)
        with self.query() as dm:
            dm.set_positions(q)
            self_d = self_distance(self, dm, R[0], p[0], self_h, -math.inf)[0]
        lo, _, _ = self._env_one(R, p, horizon=horizon_m, keep_contacts=False)
        return float(min(lo[0], self_d))

    # -- paths (see :mod:`.paths`) ---------------------------------------------------------
    def max_displacement(self, Qa: np.ndarray, Qb: np.ndarray) -> np.ndarray:
        """(k,) bound (m) on how far any point of the robot moves between rows of Qa, Qb."""
        return paths.max_displacement(self, Qa, Qb)

    def max_displacement_along(self, Q: np.ndarray) -> np.ndarray:
        """(k - 1,) the bound between consecutive rows of Q (k, nq) (one FK per row)."""
        return paths.max_displacement_along(self, Q)

    def interpolate(self, qs, max_step_rad: float, max_step_m: float):
        """(Q (n, nq), segment (n,), t (n,)) samples of the path through qs (k, nq)."""
        return paths.interpolate(self, qs, max_step_rad, max_step_m)

    def check_path(
        self, qs, max_step_rad: float = math.radians(0.5), max_step_m: float = 0.005
    ) -> PathReport:
        """First step that is not free along the piecewise-linear path through qs (k, nq),
        checked at every interpolated step (see :func:`flexdrake.world.paths.check_path`).
        Status ok | colliding | invalid."""
        return paths.check_path(self, qs, max_step_rad, max_step_m)

    # -- exact ----------------------------------------------------------------------------
    def verify(self, q) -> CollisionReport:
        """The exact answer, independent of the field and the sphere trees: dense samples of
        every primitive against the true triangles (open3d), every triangle that may cross a
        primitive tested exactly against it, robot-robot by SceneGraph (see
        :mod:`flexdrake.world.verify`). ``touching`` is decided exactly; ``env_clearance_m``
        is negative exactly when touching: clear, the sampled room clearance (>= the truth by
        at most ``deviation_m`` = the sample cover); touching a closed part, the deepest
        sample (the robot reaches at least that deep); touching an open surface
        (``clearance_kind`` ``unsigned_distance``), minus the surface's depth in the robot.
        The status uses the lower end."""
        q = self.check_q(q)
        horizon = max(self.config.horizon_m, self.margin_m)
        with self.query() as dm:
            R, p = dm.link_poses(q, self.kin.link_names)
            pairs = exact_self_pairs(self, dm, R[0], p[0], horizon)
        res, skipped = self.verifier.shape_results(R[0], p[0], horizon)
        cover = self.verifier.cover_m
        env_d = min([r.distance_m for r in res], default=skipped)
        first = min(res, key=lambda r: (r.distance_m, not r.signed), default=None)
        kind = self.clearance_kind if first is None else _KIND[first.signed]
        touching = any(r.touching for r in res)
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
        # clear: the truth lies within the cover below the samples; touching: at most them
        env_lo = env_d - cover if math.isfinite(env_d) else env_d
        from flexdrake.world.unknown import leaf_unknown_clearance

        unk_d, unk_at = leaf_unknown_clearance(self, q)
        if unk_at is not None and unk_d < self.margin_m:
            contacts.append(
                Contact(self.kin.link_names[unk_at[0]], "unknown", "unknown", unk_d, unk_at[1])
            )
        if unk_d < env_d:  # unknown space is not exact: its lower bound is the figure
            env_d = env_lo = unk_d
        rep = self._report(q, self._base(p)[0], env_lo, env_d, self_d, horizon, contacts, True)
        # the exact verdict uses the lower end; the sampled values are the figures
        rep.env_clearance_m = float(env_d)
        rep.min_clearance_m = float(min(env_d, self_d))
        rep.deviation_m = cover
        rep.clearance_kind = kind
        rep.touching = bool(touching or self_d < 0)
        return rep

    # -- unknown space ----------------------------------------------------------------------
    def mark_known_free(self, q, clearance_m: float | None = None) -> int:
        """Mark the space the robot takes at ``q`` (nq,), padded by ``clearance_m`` (m;
        default the config's ``known_free_clearance_m``), as known free: the robot stood there,
        where the scanner could not see (under and around the crawler). Returns the number of
        voxels that changed (0 without unknown space)."""
        from flexdrake.world.unknown import mark_known_free

        c = self.config.known_free_clearance_m if clearance_m is None else clearance_m
        return mark_known_free(self, q, c)

    # -- drawing --------------------------------------------------------------------------
    def clearance_gradient(self, q):
        """The clearance lower bound at q (nq,) and its gradient (nq,) for optimisers (see
        :func:`flexdrake.world.gradient.clearance_gradient`)."""
        from flexdrake.world.gradient import clearance_gradient

        return clearance_gradient(self, q)

    def env_gradients(self, Q):
        """(lower (m,), gradient (m, nq)): the environment part of :meth:`clearance_gradient`
        for every row of Q (m, nq) in one batch (:func:`flexdrake.world.gradient.env_gradients`)."""
        from flexdrake.world.gradient import env_gradients

        return env_gradients(self, Q)

    def contact_points(self, report: CollisionReport) -> np.ndarray:
        """(k, 3) world points of the report's contacts, metres (for red markers)."""
        if not report.contacts:
            return np.zeros((0, 3))
        return np.array([c.point_W for c in report.contacts], float)

    def environment_meshes(self):
        """Yield (name, trimesh.Trimesh) of every environment part (world frame, m), for
        drawing (the room is not in the plant)."""
        for p in self.parts:
            yield p.name, p.mesh

    def info(self) -> dict:
        """What the world is made of, and how conservative it is."""
        return {
            "parts": [
                {
                    "name": p.name,
                    "kind": p.kind,
                    "sign": p.sign,
                    "X_applied": None if p.X_applied is None else p.X_applied.tolist(),
                }
                for p in self.parts
            ],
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
            "reach_m": self.reach.radius_m,
            "env_box_m": None if self.env_box is None else [b.tolist() for b in self.env_box],
            "warnings": list(self.warnings),
            "unknown": self.unknown_mode,
            "unknown_field": None if self.unknown_field is None else self.unknown_field.info,
        }
