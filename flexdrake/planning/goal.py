"""Stage 1, the goal: a collision-free IK posture for ``reach`` and ``move_tcp`` steps.

``reach``: a warm IK solve from the current posture, kept when its straight motion is free;
else several world-aware IK solutions (``ik.solve_candidates``), the free one nearest the
current posture (in time: the largest |dq_i| / v_i) whose straight motion is free first.
``move_tcp``: the tcp follows the straight line, as IK solutions every ``step_m`` (5 cm) along
it, each seeded by the last, with the gripper axis kept within a small angle of its start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.results import Status

ARM_FREE = ["turn1", "swing1", "swing2", "arm*", "swing3", "suspension", "turn2"]


@dataclass
class Goal:
    """status : ok | unreachable | colliding | failed; q : (nq,) goal posture;
    waypoints : (k, nq) for move_tcp (the line), else [q_start, q]; reason; contacts."""

    status: Status
    reason: str = ""
    q: np.ndarray | None = None
    waypoints: np.ndarray | None = None
    contacts: list[str] = field(default_factory=list)
    n_candidates: int = 0
    alternatives: list = field(default_factory=list)  # other free goals, nearest first


def time_distance(robot, q0, q1) -> float:
    return float(np.max(np.abs(np.asarray(q1) - np.asarray(q0)) / robot.v_max))


def _ik(robot, target, approach, tol_deg, q_seed, seed, posture_weight=None):
    from flexdrake import ik

    cfg = _config(tol_deg, seed, posture_weight)
    return ik.solve(robot, target, approach=approach, q_seed=q_seed, config=cfg)


def _config(tol_deg, seed, posture_weight=None):
    from flexdrake import ik

    cfg = ik.IkConfig(
        free_joints=list(ARM_FREE),
        approach_tol_deg=float(tol_deg),
        random_seed=int(seed),
        max_attempts=4,
    )
    if posture_weight is not None:
        cfg.posture_weight = float(posture_weight)
    return cfg


def _ok(res) -> bool:
    return str(getattr(res.status, "value", res.status)) == "ok"


def _straight_free(world, q0, qs) -> np.ndarray:
    """(len(qs),) bool: the straight motion q0 -> q is free, for every q, in one batch."""
    from flexdrake.world.paths import check_paths

    return check_paths(world, [np.array([q0, q]) for q in qs])


def redundancy_seeds(robot, q0, target, n_turn: int = 3) -> list[tuple[str, np.ndarray]]:
    """Seeds (name, q (nq,)) spread over the arm's redundancy for a tcp ``target`` (3,) m:
    turn1 aimed at the target's azimuth and 1 rad either side (and the other way round),
    swing3 at -60 %, 0 and +60 % of its range, the bend spread over the four arm joints or
    bunched in one, bending up or down; the crawler and the gripper as in q0."""
    names = robot.position_names
    base = np.asarray(robot.q_default(), float).copy()
    for i, n in enumerate(names):
        if n.startswith("crawler") or n == "grip":
            base[i] = q0[i]
    i1, i3 = robot.index("turn1"), robot.index("swing3")
    ix, iy, iz = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    az = math.atan2(target[1] - q0[iy], target[0] - q0[ix]) - q0[iz]
    az = (az + math.pi) % (2 * math.pi) - math.pi
    turns = [az, az + 1.0, az - 1.0, az + math.pi][: max(1, n_turn + 1)]
    qy = [i for i, n in enumerate(names) if n.startswith("arm") and n.endswith("_qy")]
    lim = float(min(robot.q_upper[qy].min(), -robot.q_lower[qy].max()))
    out = []
    for t in turns:
        t = (t + math.pi) % (2 * math.pi) - math.pi
        for frac3 in (0.0, -0.6, 0.6):
            for bend in ("spread", "bunched"):
                for sign in (1.0, -1.0):
                    q = base.copy()
                    q[i1] = np.clip(t, robot.q_lower[i1], robot.q_upper[i1])
                    q[i3] = frac3 * (robot.q_upper[i3] if frac3 > 0 else -robot.q_lower[i3])
                    if bend == "spread":
                        q[qy] = sign * 0.6 * lim
                    else:
                        q[qy[len(qy) // 2]] = sign * 0.95 * lim
                    name = f"turn1 {math.degrees(q[i1]):.0f} deg, swing3 {frac3:+.0%}, {bend}"
                    out.append((name + (" up" if sign > 0 else " down"), q))
    return out


def _tcp_body_reach(world, q0) -> float:
    """d (m): at every posture with q0's gripper, some point of the robot (a surface sample
    of a link rigid to the tcp) lies within d of the tcp; inf when none is known."""
    robot = world.robot
    rng = np.random.default_rng(0)
    Q = np.array(
        [q0] + [np.clip(robot.random_q(rng), robot.q_lower, robot.q_upper) for _ in range(2)]
    )
    Q[:, robot.index("grip")] = q0[robot.index("grip")]
    R, p = world.fk.many(Q)
    tcp = np.array([robot.p_WTcp(q) for q in Q])
    p_L = np.einsum("knji,knj->kni", R, tcp[:, None, :] - p)  # the tcp in every link frame
    rigid = np.all(np.abs(p_L - p_L[:1]).max(axis=2) < 1e-7, axis=0)
    best = math.inf
    ver = getattr(world, "verifier", None)
    for s, smp in zip(getattr(ver, "shapes", []), getattr(ver, "samples", []), strict=False):
        if not rigid[s.link]:
            continue
        P_L = smp.points @ np.asarray(s.R_LS).T + np.asarray(s.p_LS)
        best = min(best, float(np.linalg.norm(P_L - p_L[0, s.link], axis=1).min()))
    return best


def inside_proof(world, q0, target) -> str:
    """A proof that every posture with the tcp at ``target`` (3,) touches the room, or "":
    the target lies inside material, deeper than the distance d within which the robot has
    a point at every posture (:func:`_tcp_body_reach`) plus the margin."""
    from flexdrake.world.signs import material

    ver = getattr(world, "verifier", None)
    sc = getattr(ver, "full", None)
    if sc is None:
        return ""
    import open3d as o3d

    t = np.asarray(target, float)[None]
    signed = [q for q in sc.parts if q.sign != "surface"]
    if not signed or not material(signed, t)[0]:
        return ""
    depth = float(sc.scene.compute_distance(o3d.core.Tensor(t.astype(np.float32))).numpy()[0])
    d = _tcp_body_reach(world, q0)
    if depth > d + world.margin_m + ver.cover_m:
        return (
            f"the target lies {depth * 1000:.0f} mm inside material, and at every posture "
            f"the robot has a point within {d * 1000:.0f} mm of the tcp"
        )
    return ""


def reach_goal(
    world,
    q0,
    target,
    approach=None,
    tol_deg: float = 10.0,
    n: int = 4,
    rng=None,
    wide: bool = True,
    wide_time_s: float = 20.0,
):
    """A free IK goal for the tcp ``target`` (3,) m from the current posture q0 (nq,).

    1. a warm solve from q0 (in the world), kept when its straight motion is free;
    2. ``ik.solve_candidates`` in the world, twice (pulled towards q0, then not);
    3. ``wide``: when neither found a free posture, solves from :func:`redundancy_seeds`
       (turn1 and swing3 across their ranges, bends spread and bunched), each in the world,
       until ``n`` free postures are found or ``wide_time_s`` has passed.

    The free postures are sorted by time from q0; the first whose straight motion is free
    wins (else the nearest, with the others as ``alternatives``). None free: ``colliding``
    only with a proof covering every solution (:func:`inside_proof`), else ``failed`` with
    what was tried; ``unreachable`` from the IK's outer reach bound."""
    import time as _time

    from flexdrake import ik
    from flexdrake.planning.recheck import contact_lines

    robot = world.robot
    seed = int(rng.integers(1 << 30)) if rng is not None else 0
    cfg = _config(tol_deg, seed, posture_weight=1.0)
    tried: list[str] = []
    # one warm solve first: near the current posture; kept when its straight motion is free
    first = ik.solve(robot, target, approach=approach, q_seed=q0, config=cfg, world=world)
    tried.append(f"a warm solve ({first.status})")
    if _ok(first):
        q = np.asarray(first.q_vector, float)
        if robot.limit_violation(q) <= 1e-9 and _straight_free(world, q0, [q])[0]:
            return Goal(Status.OK, q=q, waypoints=np.array([q0, q]), n_candidates=1)
    elif str(getattr(first.status, "value", first.status)) == "unreachable":
        return Goal(Status.UNREACHABLE, f"target unreachable: {first.reason}")

    def free_candidates(config, attempts):
        cands = ik.solve_candidates(
            robot,
            target,
            approach=approach,
            q_seed=q0,
            world=world,
            n=n,
            config=config,
            max_attempts=attempts,
        )
        qs = [np.asarray(c.q_vector, float) for c in cands]
        return [q for q in qs if robot.limit_violation(q) <= 1e-9]

    qs = free_candidates(cfg, 2 * n + 2)
    tried.append(f"{2 * n + 2} candidate solves near the current posture")
    if not qs:  # none free: a second round, other seeds and three times the attempts
        # without the pull towards the current posture: other branches of the arm
        qs = free_candidates(_config(tol_deg, seed + 7919), 3 * (2 * n + 2))
        tried.append(f"{3 * (2 * n + 2)} from other seeds")
    if _ok(first) and robot.limit_violation(first.q_vector) <= 1e-9:
        qs.append(np.asarray(first.q_vector, float))
    clearest = first if str(first.status) == "colliding" else None
    proof = inside_proof(world, q0, target) if not qs else ""
    if not qs and wide and not proof:
        t0 = _time.perf_counter()
        seeds = redundancy_seeds(robot, q0, target)
        wcfg = _config(tol_deg, seed + 104729, posture_weight=0.3)
        wcfg.max_attempts = 1
        k = 0
        for _name, qs0 in seeds:
            k += 1
            res = ik.solve(robot, target, approach=approach, q_seed=qs0, config=wcfg, world=world)
            if _ok(res) and robot.limit_violation(res.q_vector) <= 1e-9:
                q = np.asarray(res.q_vector, float)
                if all(np.max(np.abs(q - o)) > 0.1 for o in qs):
                    qs.append(q)
            elif str(res.status) == "colliding" and clearest is None:
                clearest = res
            if len(qs) >= n or _time.perf_counter() - t0 > wide_time_s:
                break
        tried.append(
            f"{k} of {len(seeds)} solves across the redundancy (turn1 and swing3 across "
            "their ranges, bends spread and bunched, the world in the IK)"
        )
    if qs:
        qs.sort(key=lambda q: time_distance(robot, q0, q))
        free = _straight_free(world, q0, qs[:4])
        for q, ok in zip(qs[:4], free, strict=True):
            if ok:
                return Goal(Status.OK, q=q, waypoints=np.array([q0, q]), n_candidates=len(qs))
        return Goal(
            Status.OK,
            q=qs[0],
            waypoints=np.array([q0, qs[0]]),
            n_candidates=len(qs),
            alternatives=qs[1:],
        )
    what = "; ".join(tried)
    if clearest is not None:
        q = np.asarray(clearest.q_vector, float)
        contacts = contact_lines(world.check(q))
        if proof:
            return Goal(
                Status.COLLIDING,
                f"every posture reaching the target touches the room: {proof}",
                q=q,
                contacts=contacts,
            )
        return Goal(
            Status.FAILED,
            f"no free posture found for the target ({what}); postures that reach it touch "
            f"something ({clearest.reason}); not proven colliding",
            q=q,
            contacts=contacts,
        )
    if proof:
        return Goal(
            Status.COLLIDING, f"every posture reaching the target touches the room: {proof}"
        )
    return Goal(Status.FAILED, f"IK found no free posture ({what}): {first.reason}")


def spread_goals(
    world,
    q0,
    target,
    approach=None,
    tol_deg: float = 10.0,
    rng=None,
    n: int = 8,
    time_s: float = 15.0,
    known=(),
):
    """More free IK postures for the tcp ``target`` (3,) m, across the arm's redundancy
    (:func:`redundancy_seeds`, the world in the IK), distinct from ``known`` and each other
    (some position 0.1 rad or more apart): for a path search whose first goals could not be
    reached. Returns a list of (nq,) postures (at most ``n``, within ``time_s``)."""
    import time as _time

    from flexdrake import ik

    robot = world.robot
    seed = int(rng.integers(1 << 30)) if rng is not None else 0
    wcfg = _config(tol_deg, seed + 104729, posture_weight=0.3)
    wcfg.max_attempts = 1
    have = [np.asarray(q, float) for q in known]
    out: list[np.ndarray] = []
    t0 = _time.perf_counter()
    for _name, qs0 in redundancy_seeds(robot, q0, target):
        res = ik.solve(robot, target, approach=approach, q_seed=qs0, config=wcfg, world=world)
        if _ok(res) and robot.limit_violation(res.q_vector) <= 1e-9:
            q = np.asarray(res.q_vector, float)
            if all(np.max(np.abs(q - o)) > 0.1 for o in have + out):
                out.append(q)
        if len(out) >= n or _time.perf_counter() - t0 > time_s:
            break
    return out


def goals_later(world, step, q0, goal, rng):
    """A function that gives more free IK goals for the reach ``step`` from q0 (nq,) besides
    ``goal``'s (:func:`spread_goals`): asked only when no path to those was found."""

    def more():
        known = [goal.q, *goal.alternatives]
        return spread_goals(
            world,
            q0,
            step.target_m,
            step.approach or None,
            step.approach_tol_deg,
            rng,
            known=known,
        )

    return more


def line_goal(world, q0, delta, step_m: float = 0.05, tol_deg: float = 3.0):
    """IK postures along the straight tcp line from p_tcp(q0) to p_tcp(q0) + delta (3,) m,
    every ``step_m``, the gripper axis within ``tol_deg`` of its start direction."""
    from flexdrake.planning.recheck import contact_lines

    robot = world.robot
    X = robot.X_WTcp(q0)
    p0 = X.translation().copy()
    axis = X.rotation().matrix()[:, 2].copy()
    delta = np.asarray(delta, float)
    n = max(1, math.ceil(np.linalg.norm(delta) / step_m))
    qs = [np.asarray(q0, float)]
    for k in range(1, n + 1):
        target = p0 + delta * (k / n)
        res = _ik(robot, target, axis, tol_deg, qs[-1], k, posture_weight=1.0)
        if str(getattr(res.status, "value", res.status)) != "ok":
            return Goal(
                Status.UNREACHABLE if str(res.status) == "unreachable" else Status.FAILED,
                f"the tcp cannot follow the line past {np.round(target, 3).tolist()} m "
                f"({res.reason})",
            )
        q = np.asarray(res.q_vector, float)
        if time_distance(robot, qs[-1], q) > 3.0:  # the IK jumped to another branch
            return Goal(Status.FAILED, f"IK jumped to another posture at {np.round(target, 3)} m")
        qs.append(q)
    W = np.array(qs)
    rep = world.check(W[-1])
    if not rep.free:
        return Goal(
            Status.COLLIDING,
            "the end of the line touches something",
            q=W[-1],
            contacts=contact_lines(rep),
        )
    return Goal(Status.OK, q=W[-1], waypoints=W, n_candidates=n)


def posture_goal(robot, world, q0, posture_deg, posture_m, name: str = "") -> Goal:
    """The posture asked for by a ``posture`` step: the arm positions named (degrees /
    metres), the others at the spec's defaults, the crawler and the gripper as in q0 (nq,).
    Status invalid beyond the limits, colliding when the posture itself touches something
    (the step has no other solution), else ok."""
    from flexdrake.planning.activity import posture_values
    from flexdrake.planning.recheck import contact_lines

    values = posture_values(robot, posture_deg, posture_m, f"step {name!r}")
    q1 = np.asarray(q0, float).copy()
    for i, n in enumerate(robot.position_names):
        if not n.startswith("crawler") and n != "grip":
            q1[i] = robot.q_default()[i]
    for n, v in values.items():
        q1[robot.index(n)] = v
    problems = robot.limit_problems(q1)
    if problems:
        return Goal(Status.INVALID, f"posture outside the limits: {'; '.join(problems)}", q=q1)
    rep = world.check(q1)
    if not rep.free:
        return Goal(
            Status.COLLIDING, "the posture touches something", q=q1, contacts=contact_lines(rep)
        )
    return Goal(Status.OK, q=q1, waypoints=np.array([q0, q1]))
