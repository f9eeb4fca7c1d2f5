"""Is an IK posture free? With a :class:`flexdrake.world.World`, the world says
(``world.check(q)``: the room and the robot itself). Without one, the robot itself and the
floor plane:

* self-collision: the exact signed distance between the robot's collision shapes (the
  pairs SceneGraph checks, parent-child pairs filtered), as the world computes its
  robot-robot part: capsule-capsule and box-capsule pairs in closed form
  (:mod:`flexdrake.world.compiled_pairs`; Drake's GJK reads them up to millimetres long),
  the others by Drake, with the same default margin; a test checks the verdicts agree with
  ``build_world(robot, Environment()).check(q)``;
* floor: the lowest point of every collision shape (boxes, cylinders, capsules, spheres, in
  closed form from their world poses) stays at or above ``floor_z_m``; the crawler's shapes
  (the planar joint's child, which rests on the floor) are exempt.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class FreeVerdict:
    """free : bool; reason : str (empty when free); clearance_m : float, the clearance lower
    bound (m) the check saw (capped at its query distance); contacts : "link-other" names."""

    free: bool
    reason: str = ""
    clearance_m: float = float("inf")
    contacts: list[str] = field(default_factory=list)
    self_pairs: list = field(default_factory=list)  # (GeometryId, GeometryId) too close
    floor_hits: list = field(default_factory=list)  # geometry ids below the floor


def _lowest_offset(shape) -> tuple[str, np.ndarray]:
    """(kind, dims) of a Drake shape for the closed-form lowest point."""
    name = type(shape).__name__
    if name == "Box":
        return "box", np.array([shape.width(), shape.depth(), shape.height()]) / 2
    if name == "Cylinder":
        return "cylinder", np.array([shape.radius(), shape.length() / 2])
    if name == "Capsule":
        return "capsule", np.array([shape.radius(), shape.length() / 2])
    if name == "Sphere":
        return "sphere", np.array([shape.radius()])
    if name == "Ellipsoid":
        return "box", np.array([shape.a(), shape.b(), shape.c()])  # its bounding box
    return "none", np.zeros(0)


class SelfFloorCheck:
    """The check without a world, for one robot (see the module docstring)."""

    def __init__(self, chain):
        from pydrake.geometry import Role

        self.chain = chain
        robot = chain.robot
        self.scene_graph = robot.scene_graph
        plant = chain.plant
        inspector = self.scene_graph.model_inspector()
        crawler = set()
        for index in plant.GetJointIndices():
            j = plant.get_joint(index)
            if j.type_name() == "planar":
                crawler.add(j.child_body().name())
        self.body_of = {}
        self.floor_geoms = []  # (gid, kind, half dims, body name)
        for gid in inspector.GetAllGeometryIds(Role.kProximity):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
            name = body.name() if body is not None else "?"
            self.body_of[gid] = name
            if name in crawler:
                continue
            short = inspector.GetName(gid).split("::")[-1]
            if short != name:
                name = f"{name}/{short}"
            kind, dims = _lowest_offset(inspector.GetShape(gid))
            if kind != "none":
                self.floor_geoms.append((gid, kind, dims, name))
        self._closed_pairs(inspector)

    def _closed_pairs(self, inspector) -> None:
        """The candidate pairs with a closed form (each geometry its own "link", posed in
        world by SceneGraph): ``closed`` (:class:`ClosedPairs` of every candidate pair),
        ``closed_rows`` (its rows with a closed form), ``closed_ids`` [(id_A, id_B)] of
        those, ``closed_geoms`` (the geometries whose poses it reads)."""
        from types import SimpleNamespace

        from flexdrake.world.compiled_pairs import ClosedPairs

        def shape(gid, slot):  # Drake's dimensions; not _lowest_offset (an ellipsoid's box)
            s = inspector.GetShape(gid)
            name = type(s).__name__
            if name == "Box":
                kind, dims = "box", (s.width(), s.depth(), s.height())
            elif name == "Capsule":
                kind, dims = "capsule", (s.radius(), s.length())
            else:
                kind, dims = name.lower(), ()
            return SimpleNamespace(
                kind=kind, dims=dims, link=slot, R_LS=np.eye(3), p_LS=np.zeros(3)
            )

        geoms, shapes, pairs, ids = {}, [], [], []
        for ga, gb in inspector.GetCollisionCandidates():
            if ga.get_value() > gb.get_value():
                ga, gb = gb, ga
            for g in (ga, gb):
                if g not in geoms:
                    geoms[g] = len(shapes)
                    shapes.append(shape(g, len(shapes)))
            pairs.append((geoms[ga], geoms[gb]))
            ids.append((ga, gb))
        self.closed = ClosedPairs(shapes, pairs)
        self.closed_rows = np.flatnonzero(self.closed.closed)
        self.closed_ids = [ids[k] for k in self.closed_rows]
        self.closed_set = set(self.closed_ids)
        self.closed_geoms = list(geoms)

    def check(self, q, margin_m: float, floor_z_m: float | None, check_self: bool) -> FreeVerdict:
        chain = self.chain
        if chain.sg_context is None:
            from flexdrake.errors import SpecError

            raise SpecError(
                "IkConfig.check_self / floor_z_m: the robot has no SceneGraph to check its "
                "shapes; build it with one, or set check_self: false and floor_z_m: null"
            )
        chain.set_q(q)
        qo = self.scene_graph.get_query_output_port().Eval(chain.sg_context)
        contacts, clearance, pairs = [], float("inf"), []
        if check_self:
            clearance = max(margin_m, 0.0)
            found = []
            for r in qo.ComputeSignedDistancePairwiseClosestPoints(max(margin_m, 0.0)):
                ids = (
                    (r.id_A, r.id_B)
                    if r.id_A.get_value() < r.id_B.get_value()
                    else (r.id_B, r.id_A)
                )
                if ids not in self.closed_set:  # those in closed form below
                    found.append((ids, float(r.distance)))
            if self.closed_ids:
                X = [qo.GetPoseInWorld(g).GetAsMatrix4() for g in self.closed_geoms]
                M = np.array(X)
                R, p = M[:, :3, :3].copy(), M[:, :3, 3].copy()
                d = self.closed.distances(self.closed_rows, R, p)
                found += list(zip(self.closed_ids, d.tolist(), strict=True))
            for (ga, gb), d in found:
                clearance = min(clearance, d)
                if d < margin_m:
                    pairs.append((ga, gb))
                    contacts.append(
                        f"{self.body_of.get(ga, '?')}-{self.body_of.get(gb, '?')}"
                        f" ({d * 1e3:.1f} mm)"
                    )
        below, floor_hits = [], []
        if floor_z_m is not None:
            for gid, kind, dims, name in self.floor_geoms:
                X = qo.GetPoseInWorld(gid)
                Rz = X.rotation().matrix()[2]  # world z of each shape axis
                z = X.translation()[2]
                if kind == "box":
                    low = z - np.abs(Rz) @ dims
                elif kind == "cylinder":
                    az = abs(Rz[2])
                    low = z - az * dims[1] - dims[0] * np.sqrt(max(0.0, 1.0 - az * az))
                elif kind == "capsule":
                    low = z - abs(Rz[2]) * dims[1] - dims[0]
                else:
                    low = z - dims[0]
                clearance = min(clearance, float(low - floor_z_m))
                if low < floor_z_m:
                    below.append(f"{name}-floor ({(low - floor_z_m) * 1e3:.1f} mm)")
                    floor_hits.append(gid)
        contacts += below
        if not contacts:
            return FreeVerdict(True, "", clearance)
        what = []
        if len(contacts) > len(below):
            what.append(f"self-collision within the {margin_m} m margin")
        if below:
            what.append(f"below the floor plane z = {floor_z_m} m")
        return FreeVerdict(
            False,
            "; ".join(what) + ": " + ", ".join(contacts),
            clearance,
            contacts,
            self_pairs=pairs,
            floor_hits=floor_hits,
        )

    def floor_points(self, gid):
        """(body frame, points (k, 3) in the body frame, radius) whose heights bound the
        shape's lowest point: box corners (radius 0), the axis ends of round shapes."""
        inspector = self.scene_graph.model_inspector()
        plant = self.chain.plant
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        X_BG = inspector.GetPoseInFrame(gid)
        kind, dims = _lowest_offset(inspector.GetShape(gid))
        if kind == "box":
            s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
            P, r = s * dims[None, :], 0.0
        elif kind in ("cylinder", "capsule"):
            P, r = np.array([[0.0, 0.0, -dims[1]], [0.0, 0.0, dims[1]]]), dims[0]
        else:
            P, r = np.zeros((1, 3)), dims[0]
        return body.body_frame(), np.array([X_BG.multiply(p) for p in P]), float(r)


def _self_floor(chain) -> SelfFloorCheck:
    """The chain's (cached) :class:`SelfFloorCheck`."""
    sc = chain.__dict__.get("_self_floor")
    if sc is None:
        sc = chain.__dict__["_self_floor"] = SelfFloorCheck(chain)
    return sc


def free_check(chain, q, cfg, world=None) -> FreeVerdict:
    """Whether posture ``q`` (nq,) is free: in ``world`` when given, else against the robot
    itself and the floor plane (``cfg.check_self``, ``cfg.self_margin_m``, ``cfg.floor_z_m``)."""
    if world is not None:
        rep = world.check(q)
        names = [f"{c.link}-{c.other} ({c.distance_m * 1e3:.1f} mm)" for c in rep.contacts]
        if rep.free:
            return FreeVerdict(True, "", float(rep.min_clearance_m))
        what = (
            f"colliding in the world within its {rep.margin_m} m margin: " + ", ".join(names)
            if names
            else f"not free in the world: {rep.reason}"
        )
        return FreeVerdict(False, what, float(rep.min_clearance_m), names)
    if not cfg.check_self and cfg.floor_z_m is None:
        return FreeVerdict(True, "", float("inf"))
    return _self_floor(chain).check(q, cfg.self_margin_m, cfg.floor_z_m, cfg.check_self)


def add_avoidance(chain, ik, cfg, self_pairs, floor_gids) -> None:
    """Add to InverseKinematics ``ik``: the signed distance of each given pair of the robot's
    shapes >= the self margin (plus 2 mm), and heights >= the floor plane for the given
    shapes' bounding points (box corners, axis ends of round shapes less their radius)."""
    for pair in self_pairs:
        ik.AddDistanceConstraint(pair, cfg.self_margin_m + 0.002, np.inf)
    if floor_gids and cfg.floor_z_m is not None:
        sc = _self_floor(chain)
        big = 1e6
        for gid in floor_gids:
            frame, P, r = sc.floor_points(gid)
            lo = np.array([-big, -big, cfg.floor_z_m + r + 1e-4])
            hi = np.array([big, big, big])
            for p in P:
                ik.AddPositionConstraint(frame, p, chain.world, lo, hi)
