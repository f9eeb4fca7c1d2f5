"""``plan(activity, world=None) -> Plan``: every step of an activity, planned and timed.

Per motion step (reach, move_tcp, posture), four stages:

1. goal (:mod:`.goal`): a free IK posture (reach, move_tcp) or the posture asked for;
2. path (:mod:`.path`): the straight joint segment when free, else OMPL RRTConnect + shortcut;
3. refinement (:mod:`.refine`): Drake's KinematicTrajectoryOptimization of a non-straight
   path (duration cost, velocity / acceleration / position bounds, clearance by
   MinimumValueLowerBoundConstraint); the shortcut path is kept when it fails or is slower;
4. timing (:mod:`.timing`): toppra under the joint rates, accelerations and the pump flow.

Then every timed trajectory is re-checked (:mod:`.recheck`); a step is feasible only after
that. An infeasible step ends the plan (``status: infeasible``) naming the step and what
blocked it; the steps before it stay in the output.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdrake.errors import SpecError
from flexdrake.planning.activity import Activity, posture_values
from flexdrake.planning.recheck import check_path as _fast_check_path
from flexdrake.planning.result import Plan, PlanStep, Trajectory
from flexdrake.planning.timing import (
    TimedPath,
    concatenate,
    constant_path,
    hold_path,
    time_path,
    trapezoid_time,
)
from flexdrake.results import Status


@dataclass
class PlannerConfig:
    """How :func:`plan` works (SI).

    seed : random seed (IK seeds, OMPL, drive via points); None: the activity's
    refine : run the KTO refinement on non-straight paths
    rrt_time_s : OMPL time per attempt; ik_candidates : IK solutions drawn per reach
    n_grid, shave : toppra grid points and the limit factor
    dt : sampling of the trajectory (trajectory.csv and the re-check), s
    progress : a tqdm bar on stderr (None: when stderr is a tty)
    replans : re-plans of a reach or posture step whose timed trajectory fails the re-check
    """

    seed: int | None = None
    refine: bool = True
    rrt_time_s: float = 1.5
    ik_candidates: int = 4
    n_grid: int = 400
    shave: float = 0.995
    dt: float = 0.01
    progress: bool | None = None
    replans: int = 2


@dataclass
class _State:
    q: np.ndarray
    held: object = None  # flexdrake.world.held.HeldObject or None


def lower_bound(robot, flow_model, pump_m3_s, q0, q1) -> float:
    """The time no motion between the postures q0 and q1 can beat: the largest rest-to-rest
    trapezoid |dq_i| at v_i, a_i, and the displaced volume over the pump flow."""
    dq = np.asarray(q1, float) - np.asarray(q0, float)
    t_joint = float(trapezoid_time(dq, robot.v_max, robot.a_max).max()) if len(dq) else 0.0
    t_pump = flow_model.volume(q0, q1) / pump_m3_s if flow_model is not None else 0.0
    return max(t_joint, t_pump)


def start_posture(activity: Activity, robot) -> np.ndarray:
    b = activity.start.base
    values = {"crawler_x": b.x_m, "crawler_y": b.y_m, "crawler_qz": math.radians(b.yaw_deg)}
    values |= posture_values(
        robot, activity.start.posture_deg, activity.start.posture_m, f"{activity.where}: start"
    )
    q = robot.q_from_dict(values)
    problems = robot.limit_problems(q)
    if problems:
        raise SpecError(
            f"{activity.where}: start posture outside the limits: {'; '.join(problems)}"
        )
    return q


class Planner:
    """Plans one activity in one world; see :func:`plan`."""

    def __init__(self, activity: Activity, world, config: PlannerConfig):
        from flexdrake.robot.hydraulics import FlowModel

        self.activity = activity
        self.world = world
        self.robot = world.robot
        self.config = config
        self.seed = activity.seed if config.seed is None else config.seed
        self.rng = np.random.default_rng(self.seed)
        hyd = self.robot.spec.hydraulics
        if activity.hydraulics is not None:
            o = activity.hydraulics
            hyd = dataclasses.replace(
                hyd,
                **{
                    k: v
                    for k, v in (
                        ("pump_flow_l_min", o.pump_flow_l_min),
                        ("volumetric_efficiency", o.volumetric_efficiency),
                    )
                    if v is not None
                },
            )
        self.hydraulics = hyd
        self.flow = FlowModel(self.robot, hyd)
        self.pump = hyd.pump_flow_m3_s

    # -- worlds ----------------------------------------------------------------------------
    def world_for(self, held):
        if held is None:
            from flexdrake.planning.task import tool_held

            held = tool_held(self)  # the tool in the gripper (None without one)
        if held is None:
            return self.world
        from flexdrake.world.held import with_held

        return with_held(self.world, held)

    # -- timing ----------------------------------------------------------------------------
    def time(self, W) -> TimedPath:
        c = self.config
        r = self.robot
        return time_path(
            W,
            r.v_max,
            r.a_max,
            self.flow,
            self.pump,
            c.n_grid,
            c.shave,
            lower=r.q_lower,
            upper=r.q_upper,
        )

    def time_segments(self, W) -> TimedPath:
        """Rest at every waypoint: each straight segment timed on its own (exactly the
        checked polyline)."""
        return concatenate([self.time(W[i : i + 2]) for i in range(len(W) - 1)])

    # -- steps -----------------------------------------------------------------------------
    def motion(self, step, st: _State, world, retry: int = 0):
        """(status, reason, timed, planner, refined, q_goal) of a reach / move_tcp / posture.
        ``retry`` > 0: a re-plan after the timed trajectory failed its re-check (another
        seed, no straight or via shortcut)."""
        from flexdrake.planning import goal as goals
        from flexdrake.planning.path import plan_path

        robot, q0 = self.robot, st.q
        where = f"step {step.name!r}"
        if step.kind == "reach":
            g = goals.reach_goal(
                world,
                q0,
                step.target_m,
                step.approach or None,
                step.approach_tol_deg,
                self.config.ik_candidates,
                self.rng,
            )
        elif step.kind == "move_tcp":
            g = goals.line_goal(world, q0, step.delta_m)
        else:
            values = posture_values(robot, step.posture_deg, step.posture_m, where)
            q1 = q0.copy()
            for i, n in enumerate(robot.position_names):
                if not n.startswith("crawler") and n != "grip":
                    q1[i] = robot.q_default()[i]
            for n, v in values.items():
                q1[robot.index(n)] = v
            problems = robot.limit_problems(q1)
            if problems:
                return (
                    "invalid",
                    f"posture outside the limits: {'; '.join(problems)}",
                ) + (None,) * 4
            rep = world.check(q1)
            g = goals.Goal("ok", q=q1, waypoints=np.array([q0, q1]))
            if rep.colliding:
                from flexdrake.planning.recheck import contact_lines

                g = goals.Goal(
                    "colliding", "the posture touches something", q=q1, contacts=contact_lines(rep)
                )
        if g.status != "ok":
            why = g.reason + (f": {'; '.join(g.contacts)}" if g.contacts else "")
            return g.status, why, None, "", False, g.q
        q1 = g.q
        if step.kind == "move_tcp":
            W = g.waypoints
            rep = _fast_check_path(world, W)
            if rep.colliding:
                from flexdrake.planning.recheck import contact_lines

                lines = contact_lines(rep.report) if rep.report is not None else []
                return (
                    "colliding",
                    f"the tcp line is blocked: {'; '.join(lines)}",
                    None,
                    "line",
                    False,
                    q1,
                )
            return "ok", "", self.time(W), "line", False, q1
        seed = self.seed + 104729 * retry
        pr = plan_path(world, q0, q1, seed=seed, time_s=self.config.rrt_time_s, direct=retry == 0)
        for alt in g.alternatives if pr.status != "ok" else []:
            # another free IK goal may be easier to get to
            pa = plan_path(
                world, q0, alt, seed=seed + 1, time_s=self.config.rrt_time_s, direct=retry == 0
            )
            if pa.status == "ok":
                pr, q1 = pa, alt
                break
        if pr.status != "ok":
            why = pr.reason + (f": {'; '.join(pr.contacts)}" if pr.contacts else "")
            return "colliding", why, None, pr.planner, False, q1
        if pr.planner == "straight":
            return "ok", "", self.time(pr.waypoints), "straight", False, q1
        base = self.time_segments(pr.waypoints)
        timed, refined = base, False
        if self.config.refine:
            from flexdrake.planning.recheck import recheck
            from flexdrake.planning.refine import refine_path

            ref = refine_path(self, world, pr.waypoints, base.duration)
            if ref is not None and ref.duration < base.duration:
                if recheck(world, ref, dt=self.config.dt).free:
                    timed, refined = ref, True
        return "ok", "", timed, pr.planner, refined, q1

    def grip(self, step, st: _State, world):
        robot = self.robot
        i = robot.index("grip")
        q1 = st.q.copy()
        q1[i] = float(step.width_m)
        problems = robot.limit_problems(q1)
        if problems:
            raise SpecError(f"{self.activity.where}: step {step.name!r}: width_m: {problems[0]}")
        timed = self.time(np.array([st.q, q1]))
        return timed, q1

    def drive(self, step, st: _State, world):
        from flexdrake.planning.drive import plan_drive

        to = step.to
        return plan_drive(world, st.q, [to.x_m, to.y_m], math.radians(to.yaw_deg), seed=self.seed)

    def held_object(self, step, q):
        from flexdrake.world.held import HeldObject

        hold = step.hold
        if hold.file:
            path = self.activity.resolve(hold.file, f"step {step.name!r}: hold.file")
            return HeldObject.from_mesh_file(self.robot, q, path, hold.unit, self.world.margin_m)
        return HeldObject.cylinder(
            self.robot, q, hold.radius_m, hold.height_m, hold.offset_m, self.world.margin_m
        )


def _progress(config: PlannerConfig, total: int):
    enabled = config.progress if config.progress is not None else sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="plan", unit="step", file=sys.stderr, leave=False)


def plan(activity: Activity, world=None, config: PlannerConfig | None = None, **kw) -> Plan:
    """Plan ``activity`` (an :class:`Activity`) in ``world`` (default:
    :func:`~flexdrake.planning.load_world`). Keyword arguments override
    :class:`PlannerConfig` fields (``seed=3``, ``refine=False``)."""
    from flexdrake.planning.loading import load_world
    from flexdrake.planning.recheck import recheck

    config = dataclasses.replace(config or PlannerConfig(), **kw)
    if world is None:
        _, _, world = load_world(activity)
    t_wall = time.perf_counter()
    pl = Planner(activity, world, config)
    robot = world.robot
    q = start_posture(activity, robot)
    rep = pl.world_for(None).check(q)  # with the tool in the gripper
    if rep.colliding:
        from flexdrake.planning.recheck import contact_lines

        raise SpecError(
            f"{activity.where}: start posture in collision: {'; '.join(contact_lines(rep))}"
        )
    st = _State(q)
    steps: list[PlanStep] = []
    pieces: list[TimedPath] = []
    t = 0.0
    status, reason = Status.OK, ""
    worst = (math.inf, 0.0, [])
    bar = _progress(config, len(activity.steps))
    walls: list[float] = []
    held_log: list[dict] = []
    for step in activity.steps:
        t_step = time.perf_counter()
        world_now = pl.world_for(st.held)
        q0 = st.q
        planner, refined, lb = "", False, 0.0
        s_status, s_reason, timed = "ok", "", None
        task_info: dict = {}
        if step.kind in ("turn", "cut"):
            from flexdrake.planning.task import plan_task

            out = plan_task(pl, step, st, world_now)
            s_status, s_reason, timed, planner = out.status, out.reason, out.timed, out.planner
            lb, task_info = out.lower_bound_s, out.info
            world_now = out.world if out.world is not None else world_now
        elif step.kind == "wait":
            timed, planner = hold_path(q0, step.seconds), "wait"
            lb = float(step.seconds)
        elif step.kind == "grip":
            timed, q1 = pl.grip(step, st, world_now)
            planner = "straight"
            lb = lower_bound(robot, pl.flow, pl.pump, q0, q1)
        elif step.kind == "drive":
            dp = pl.drive(step, st, world_now)
            planner = dp.planner
            if dp.status != "ok":
                s_status, s_reason = (
                    "colliding",
                    dp.reason + (f": {'; '.join(dp.contacts)}" if dp.contacts else ""),
                )
            else:
                timed = dp.timed
                from flexdrake.planning.drive import drive_lower_bound

                lb = drive_lower_bound(robot, q0, dp.waypoints[-1])
        else:
            s_status, s_reason, timed, planner, refined, q1 = pl.motion(step, st, world_now)
            if timed is not None:
                lb = lower_bound(robot, pl.flow, pl.pump, q0, q1)
        clearance = math.inf
        if timed is not None and timed.status != "ok":
            s_status, s_reason, timed = "failed", timed.reason, None
        if timed is not None:
            chk = recheck(world_now, timed, dt=config.dt)
            for retry in range(1, config.replans + 1) if step.kind in ("reach", "posture") else ():
                # repair: the timed trajectory touches where the path's samples did not (the
                # check's bounds differ between nearby samples): plan the step again
                if chk.free:
                    break
                alt = pl.motion(step, st, world_now, retry=retry)
                if alt[0] != "ok" or alt[2] is None or alt[2].status != "ok":
                    continue
                chk_alt = recheck(world_now, alt[2], dt=config.dt)
                if chk_alt.free:
                    s_status, s_reason, timed, planner, refined, q1 = alt
                    planner += "+replan"
                    chk = chk_alt
            if not chk.free:
                s_status = "colliding"
                s_reason = f"the timed trajectory touches at t = {chk.t_s:.2f} s: " + "; ".join(
                    chk.contacts
                )
            else:
                clearance = chk.min_clearance_m
                if clearance < worst[0]:
                    worst = (clearance, t + chk.t_s, chk.parts)
        walls.append(time.perf_counter() - t_step)
        if s_status != "ok":
            st_enum = Status.FAILED if s_status == "failed" else Status.INFEASIBLE
            steps.append(
                PlanStep(
                    st_enum,
                    s_reason,
                    step.name,
                    step.kind,
                    t,
                    t,
                    0.0,
                    lb,
                    clearance,
                    planner,
                    refined,
                    walls[-1],
                    task_info,
                )
            )
            status = st_enum
            reason = f"step {step.name!r} ({step.kind}) {s_status}: {s_reason}"
            break
        d = float(timed.duration)
        steps.append(
            PlanStep(
                Status.OK,
                "",
                step.name,
                step.kind,
                t,
                t + d,
                d,
                lb,
                clearance,
                planner,
                refined,
                walls[-1],
                task_info,
            )
        )
        pieces.append(timed)
        t += d
        st.q = np.asarray(timed.q(np.array([d]))[0], float)
        if step.kind == "grip":
            if held_log and held_log[-1]["t_end_s"] is None:
                held_log[-1]["t_end_s"] = t
            st.held = pl.held_object(step, st.q) if step.hold is not None else None
            if step.hold is not None and not step.hold.file:
                held_log.append(
                    {
                        "t_start_s": t,
                        "t_end_s": None,
                        "radius_m": step.hold.radius_m,
                        "height_m": step.hold.height_m,
                    }
                )
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    for h in held_log:
        h["t_end_s"] = t if h["t_end_s"] is None else h["t_end_s"]
    from flexdrake.planning.task import tool_drawn

    held_log += tool_drawn(pl, t)
    whole = concatenate(pieces) if pieces else constant_path(q)
    tt = np.arange(0.0, whole.duration + 1e-9, config.dt)
    if len(tt) == 0 or tt[-1] < whole.duration - 1e-9:
        tt = np.append(tt, whole.duration)
    Q = whole.q(tt)
    V = whole.qd(tt)
    flow = pl.flow.flow_l_min(Q, V) if len(tt) else np.zeros(0)
    pump_l = pl.hydraulics.pump_flow_l_min
    at_limit = float(config.dt * np.count_nonzero(flow >= 0.98 * pump_l))
    return Plan(
        status=status,
        reason=reason,
        duration_s=float(whole.duration),
        planning_time_s=time.perf_counter() - t_wall,
        min_clearance_m=worst[0],
        t_s=float(worst[1]),
        parts=list(worst[2]),
        hydraulics={
            "pump_flow_l_min": float(pump_l),
            "peak_flow_l_min": float(flow.max()) if len(flow) else 0.0,
            "time_at_limit_s": at_limit,
        },
        steps=steps,
        trajectory=Trajectory(tt, Q, list(robot.position_names)),
        info={"step_wall_s": walls, "seed": pl.seed, "held": held_log},
        activity=str(Path(activity.source).resolve()) if activity.source else "",
        warnings=list(getattr(world, "warnings", [])),
        unknown_space=str(getattr(world, "unknown_mode", "none")),
    )
