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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdrake.errors import SpecError
from flexdrake.planning.activity import Activity, start_posture
from flexdrake.planning.recheck import Recheck, contact_lines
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
    kto_time_s : wall-time budget of one KTO refinement (s; stopped there, with its reason)
    rrt_iterations : the batched RRT's first budget in iterations (four times that on the
    second attempt, within the limits; the same path on a busy machine as on an idle one)
    """

    seed: int | None = None
    refine: bool = True
    rrt_time_s: float = 3.0
    ik_candidates: int = 4
    n_grid: int = 400
    shave: float = 0.995
    dt: float = 0.01
    progress: bool | None = None
    replans: int = 2
    kto_time_s: float = 2.0
    rrt_iterations: int = 60


@dataclass
class StepOutcome:
    """What planning one step gave.

    status : ok, or why the step cannot be done (colliding, unreachable, invalid, failed);
    reason : why (empty when ok); timed : the TimedPath (None when not ok);
    planner : straight | via | rrtconnect | line | via_points | wait (+replan);
    refined : the KTO curve replaced the path; q_goal : (nq,) the posture at the end;
    lower_bound_s : the time no motion between the step's postures can beat;
    check : the re-check of ``timed`` (None until re-checked);
    info : a turn or cut step's figures (mode, deviations, cut length, feed held, regrips)."""

    status: Status = Status.OK
    reason: str = ""
    timed: TimedPath | None = None
    planner: str = ""
    refined: bool = False
    q_goal: np.ndarray | None = None
    lower_bound_s: float = 0.0
    check: Recheck | None = None
    refine_reason: str = ""
    # a motion step: the free polyline (k, nq) its trajectory follows or was refined from
    path: np.ndarray | None = None
    # turn / cut: the task figures (PlanStep.task); motion steps: how they were timed
    info: dict = field(default_factory=dict)


@dataclass
class _State:
    q: np.ndarray
    held: object = None  # flexdrake.world.held.HeldObject or None
    # the free polylines (k, nq) of the motion steps since the world last changed (a grip,
    # a drive, a task step), in order, the last ending at q: a way back the plan knows
    history: list = field(default_factory=list)


def lower_bound(robot, flow_model, pump_m3_s, q0, q1) -> float:
    """The time no motion between the postures q0 and q1 can beat: the largest rest-to-rest
    trapezoid |dq_i| at v_i, a_i, and the displaced volume over the pump flow."""
    dq = np.asarray(q1, float) - np.asarray(q0, float)
    t_joint = float(trapezoid_time(dq, robot.v_max, robot.a_max).max()) if len(dq) else 0.0
    t_pump = flow_model.volume(q0, q1) / pump_m3_s if flow_model is not None else 0.0
    return max(t_joint, t_pump)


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
        hyd = activity.hydraulics_of(self.robot)
        self.hydraulics = hyd
        self.flow = FlowModel(self.robot, hyd)
        self.pump = hyd.pump_flow_m3_s
        from flexdrake.planning.shortcut import segment_time

        self.segment_cost = segment_time(self.robot, self.flow, self.pump)
        self.roadmaps: dict = {}  # lazy roadmaps by world and fixed positions (path.py)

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
    def time(self, W=None, path=None) -> TimedPath:
        """toppra timing (rest to rest) of the path through waypoints W (k, nq), or of a
        toppra ``path``, under the rates, the accelerations and the pump flow."""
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
            path=path,
            lower=r.q_lower,
            upper=r.q_upper,
        )

    def time_segments(self, W) -> TimedPath:
        """Rest at every waypoint: each straight segment timed on its own (exactly the
        checked polyline)."""
        return concatenate([self.time(W[i : i + 2]) for i in range(len(W) - 1)])

    # -- motion steps ----------------------------------------------------------------------
    def goal(self, step, st: _State, world):
        """Stage 1: a :class:`~flexdrake.planning.goal.Goal` for a reach / move_tcp /
        posture step (a posture outside the limits: status invalid)."""
        from flexdrake.planning import goal as goals

        q0 = st.q
        if step.kind == "reach":
            return goals.reach_goal(
                world,
                q0,
                step.target_m,
                step.approach or None,
                step.approach_tol_deg,
                self.config.ik_candidates,
                self.rng,
            )
        if step.kind == "move_tcp":
            return goals.line_goal(world, q0, step.delta_m)
        return goals.posture_goal(
            self.robot, world, q0, step.posture_deg, step.posture_m, step.name
        )

    def motion(self, step, st: _State, world, retry: int = 0) -> StepOutcome:
        """Goal, path, refinement and timing of a reach / move_tcp / posture step (not yet
        re-checked unless refined). ``retry`` > 0: a re-plan after the timed trajectory failed
        its re-check (another seed, no straight or via shortcut)."""
        from flexdrake.planning.goal import goals_later
        from flexdrake.planning.path import plan_path

        q0 = st.q
        g = self.goal(step, st, world)
        if not Status(g.status).ok:
            why = g.reason + (f": {'; '.join(g.contacts)}" if g.contacts else "")
            return StepOutcome(Status(g.status), why, q_goal=g.q, info={"failed_at": "goal"})
        q1 = g.q
        if step.kind == "move_tcp":
            rep = _fast_check_path(world, g.waypoints)
            if not rep.free:
                lines = contact_lines(rep.report) if rep.report is not None else []
                why = f"the tcp line is blocked: {'; '.join(lines)}"
                return StepOutcome(Status.COLLIDING, why, planner="line", q_goal=q1)
            out = StepOutcome(timed=self.time(g.waypoints), planner="line", q_goal=q1)
            out.path = np.asarray(g.waypoints, float)
            return out
        seed = self.seed + 104729 * retry
        time_s = self.config.rrt_time_s
        cost = self.segment_cost
        alts = np.array(g.alternatives) if len(g.alternatives) else None
        pr = plan_path(
            world,
            q0,
            q1,
            seed=seed,
            time_s=time_s,
            direct=retry == 0,
            cost=cost,
            goals=alts,
            iterations=self.config.rrt_iterations,
            roadmaps=self.roadmaps,
            more_goals=goals_later(world, step, q0, g, self.rng) if step.kind == "reach" else None,
            history=st.history,
        )
        if Status(pr.status).ok:
            q1 = pr.waypoints[-1]  # the goal reached (another free IK goal, maybe)
        if not Status(pr.status).ok:
            why = pr.reason + (f": {'; '.join(pr.contacts)}" if pr.contacts else "")
            return StepOutcome(
                Status(pr.status), why, planner=pr.planner, q_goal=q1, info={"failed_at": "path"}
            )
        if pr.planner == "straight":
            out = StepOutcome(timed=self.time(pr.waypoints), planner="straight", q_goal=q1)
        else:
            out = self.detour(world, pr, q1)
        out.path = pr.waypoints
        return out

    def detour(self, world, pr, q1) -> StepOutcome:
        """The fastest re-checked timing of a via / RRT / roadmap path (shortened already):
        rest at every corner (exactly the checked polyline), or the whole path timed at once
        by toppra - corners rounded by short blends (:mod:`flexdrake.planning.blend`), or a
        spline through the corners - whichever is fastest and passes its re-check; then the
        KTO curve seeded from it (re-checked). The rest timing is made only where the
        fastest blend is not below its lower bound (the segments' rest-to-rest bounds), so
        the choice is the same. The re-check of the timing kept is kept in the outcome (not
        repeated)."""
        from flexdrake.planning.blend import BlendedPolyline, tighten_corners
        from flexdrake.planning.recheck import recheck
        from flexdrake.planning.shortcut import path_time

        W = pr.waypoints
        t_prof = {}
        out = StepOutcome(planner=pr.planner, q_goal=q1)
        t0 = time.perf_counter()
        cands = []
        if len(W) > 2:
            cands = [self.time(path=BlendedPolyline(W, f)) for f in (0.5, 0.25)]
            cands += [self.time(W), self.time(tighten_corners(W))]
            cands = sorted((c for c in cands if Status(c.status).ok), key=lambda c: c.duration)
        # resting at the corners is timed only when it may be faster than the fastest
        # blend: no rest-to-rest timing of the polyline beats its segments' lower bounds
        rest = None
        if not cands or cands[0].duration >= path_time(self.segment_cost, W):
            rest = self.time_segments(W)
            if Status(rest.status).ok:
                cands = [c for c in cands if c.duration < rest.duration]
        t_prof["rest"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        for blend in cands:  # the fastest free one
            chk = recheck(world, blend, dt=self.config.dt)
            if chk.free:
                out.timed, out.check, out.info["timing"] = blend, chk, "blend"
                break
        if out.timed is None:
            out.timed = rest if rest is not None else self.time_segments(W)
            out.info["timing"] = "rest"
        t_prof["blend"] = time.perf_counter() - t0
        out.info["shortcut"] = pr.shortcut
        if not self.config.refine:
            out.refine_reason = "refinement off"
        else:
            from flexdrake.planning.refine import refine_path

            t0 = time.perf_counter()
            lb = lower_bound(self.robot, self.flow, self.pump, W[0], W[-1])
            if out.timed.duration <= 1.05 * lb:
                ref, why = None, "within 5 % of the lower bound already"
            else:
                ref, why = refine_path(
                    world, W, out.timed.duration, self.time, budget_s=self.config.kto_time_s
                )
            if ref is not None:
                chk = recheck(world, ref, dt=self.config.dt)
                if chk.free:  # re-checked here, once: the plan uses this check
                    out.timed, out.refined, out.check = ref, True, chk
                    out.info["timing"] = "kto"
                else:
                    why = f"the KTO trajectory failed the re-check at t = {chk.t_s:.2f} s"
            out.refine_reason = why
            t_prof["kto"] = time.perf_counter() - t0
        out.info["profile_s"] = t_prof
        return out

    def grip(self, step, st: _State, world) -> StepOutcome:
        robot = self.robot
        i = robot.index("grip")
        q1 = st.q.copy()
        q1[i] = float(step.width_m)
        problems = robot.limit_problems(q1)
        if problems:
            raise SpecError(f"{self.activity.where}: step {step.name!r}: width_m: {problems[0]}")
        lb = lower_bound(robot, self.flow, self.pump, st.q, q1)
        return StepOutcome(
            timed=self.time(np.array([st.q, q1])), planner="straight", q_goal=q1, lower_bound_s=lb
        )

    def drive(self, step, st: _State, world) -> StepOutcome:
        from flexdrake.planning.drive import drive_lower_bound, plan_drive

        to = step.to
        dp = plan_drive(world, st.q, [to.x_m, to.y_m], math.radians(to.yaw_deg), seed=self.seed)
        if not Status(dp.status).ok:
            why = dp.reason + (f": {'; '.join(dp.contacts)}" if dp.contacts else "")
            return StepOutcome(Status.COLLIDING, why, planner=dp.planner)
        lb = drive_lower_bound(self.robot, st.q, dp.waypoints[-1])
        return StepOutcome(
            timed=dp.timed, planner=dp.planner, q_goal=dp.waypoints[-1], lower_bound_s=lb
        )

    def held_object(self, step, q):
        from flexdrake.world.held import HeldObject

        hold = step.hold
        if hold.file:
            path = self.activity.resolve(hold.file, f"step {step.name!r}: hold.file")
            return HeldObject.from_mesh_file(self.robot, q, path, hold.unit, self.world.margin_m)
        return HeldObject.cylinder(
            self.robot, q, hold.radius_m, hold.height_m, hold.offset_m, self.world.margin_m
        )

    # -- the re-check ----------------------------------------------------------------------
    def checked(self, world, out: StepOutcome) -> StepOutcome:
        """``out`` with its timed trajectory re-checked (once: a check made already, e.g.
        of a refined trajectory, is kept); a failed timing is ``failed``, a contact of the
        timed trajectory ``colliding``."""
        from flexdrake.planning.recheck import recheck

        if not Status(out.status).ok or out.timed is None:
            return out
        if not Status(out.timed.status).ok:
            return dataclasses.replace(out, status=Status.FAILED, reason=out.timed.reason)
        chk = out.check if out.check is not None else recheck(world, out.timed, dt=self.config.dt)
        out = dataclasses.replace(out, check=chk)
        if not chk.free:
            out.status = Status.COLLIDING
            out.reason = f"the timed trajectory touches at t = {chk.t_s:.2f} s: " + "; ".join(
                chk.contacts
            )
        return out


# -- one function per step kind: (planner, step, state, world) -> StepOutcome, re-checked ---
def plan_wait(pl: Planner, step, st: _State, world) -> StepOutcome:
    out = StepOutcome(
        timed=hold_path(st.q, step.seconds),
        planner="wait",
        q_goal=st.q,
        lower_bound_s=float(step.seconds),
    )
    return pl.checked(world, out)


def plan_grip(pl: Planner, step, st: _State, world) -> StepOutcome:
    return pl.checked(world, pl.grip(step, st, world))


def plan_drive_step(pl: Planner, step, st: _State, world) -> StepOutcome:
    return pl.checked(world, pl.drive(step, st, world))


def plan_motion(pl: Planner, step, st: _State, world) -> StepOutcome:
    """A reach / move_tcp / posture step; a reach or posture whose timed trajectory fails the
    re-check is planned again (``replans`` times, other seeds)."""

    def attempt(retry: int) -> StepOutcome:
        out = pl.motion(step, st, world, retry=retry)
        if Status(out.status).ok and out.timed is not None:
            out.lower_bound_s = lower_bound(pl.robot, pl.flow, pl.pump, st.q, out.q_goal)
        return pl.checked(world, out)

    out = attempt(0)
    for retry in range(1, pl.config.replans + 1) if step.kind in ("reach", "posture") else ():
        # repair: the timed trajectory touches where the path's samples did not (the
        # check's bounds differ between nearby samples): plan the step again
        if out.check is None or out.check.free:
            break
        alt = attempt(retry)
        if Status(alt.status).ok:
            alt.planner += "+replan"
            out = alt
    return out


def plan_task_step(pl: Planner, step, st: _State, world) -> StepOutcome:
    """A ``turn`` or ``cut`` step (:mod:`.task`), re-checked in the task's world (the
    workpiece allowance and the tool)."""
    if step.kind == "cut":
        from flexdrake.planning.task import plan_cut as plan_task
    else:
        from flexdrake.planning.turn import plan_turn as plan_task

    t = plan_task(pl, step, st, world)
    out = StepOutcome(
        status=Status(t.status),
        reason=t.reason,
        timed=t.timed,
        planner=t.planner,
        lower_bound_s=t.lower_bound_s,
        info=t.info,
    )
    return pl.checked(t.world if t.world is not None else world, out)


STEP_PLANNERS = {
    "wait": plan_wait,
    "grip": plan_grip,
    "drive": plan_drive_step,
    "reach": plan_motion,
    "move_tcp": plan_motion,
    "posture": plan_motion,
    "turn": plan_task_step,
    "cut": plan_task_step,
}
"""Step kind -> the function planning it (a new kind adds one entry)."""


def _progress(config: PlannerConfig, total: int):
    enabled = config.progress if config.progress is not None else sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="plan", unit="step", file=sys.stderr, leave=False)


@dataclass
class _Run:
    """What the steps planned so far add up to (see :func:`plan`)."""

    steps: list = field(default_factory=list)  # PlanStep
    pieces: list = field(default_factory=list)  # TimedPath
    t: float = 0.0
    status: Status = Status.OK
    reason: str = ""
    worst: tuple = (math.inf, 0.0, ())  # (clearance, t, parts)
    walls: list = field(default_factory=list)
    held: list = field(default_factory=list)
    details: list = field(default_factory=list)  # per step: the outcome's info


def _record(pl: Planner, run: _Run, step, st: _State, out: StepOutcome) -> bool:
    """Add the planned step to ``run`` and move ``st`` to its end; False when the step is
    not ok (the plan ends there)."""
    clearance = math.inf
    if out.check is not None and out.check.free:
        clearance = out.check.min_clearance_m
        if clearance < run.worst[0]:
            run.worst = (clearance, run.t + out.check.t_s, tuple(out.check.parts))
    common = dict(
        name=step.name,
        kind=step.kind,
        lower_bound_s=out.lower_bound_s,
        min_clearance_m=clearance,
        planner=out.planner,
        refined=out.refined,
        planning_time_s=run.walls[-1],
        self_clearance_bound_m=out.check.self_clearance_bound_m if out.check else None,
        env_clearance_m=out.check.env_clearance_m if out.check else math.inf,
        self_clearance_m=out.check.self_clearance_m if out.check else math.inf,
        refine_reason=out.refine_reason,
        timing=str(out.info.get("timing", "")),
        task=out.info if step.kind in ("turn", "cut") else {},
    )
    if not Status(out.status).ok:
        st_enum = Status.FAILED if out.status is Status.FAILED else Status.INFEASIBLE
        run.steps.append(
            PlanStep(st_enum, out.reason, t_start_s=run.t, t_end_s=run.t, duration_s=0.0, **common)
        )
        run.status = st_enum
        run.reason = f"step {step.name!r} ({step.kind}) {Status(out.status).value}: {out.reason}"
        return False
    d = float(out.timed.duration)
    run.steps.append(
        PlanStep(Status.OK, "", t_start_s=run.t, t_end_s=run.t + d, duration_s=d, **common)
    )
    run.pieces.append(out.timed)
    run.t += d
    st.q = np.asarray(out.timed.q(np.array([d]))[0], float)
    if out.path is not None and step.kind in ("reach", "move_tcp", "posture"):
        st.history.append(out.path)
    else:
        st.history = []  # another world (a grip), another base (a drive), a task's tool
    if step.kind == "grip":
        if run.held and run.held[-1]["t_end_s"] is None:
            run.held[-1]["t_end_s"] = run.t
        st.held = pl.held_object(step, st.q) if step.hold is not None else None
        if step.hold is not None and not step.hold.file:
            run.held.append(
                {
                    "t_start_s": run.t,
                    "t_end_s": None,
                    "radius_m": step.hold.radius_m,
                    "height_m": step.hold.height_m,
                }
            )
    return True


def _assemble(pl: Planner, run: _Run, q_start, t_wall: float) -> Plan:
    """The :class:`Plan` of the steps in ``run``: the whole trajectory every dt, the pump
    figures, the smallest clearance."""
    config, robot, activity, world = pl.config, pl.robot, pl.activity, pl.world
    for h in run.held:
        h["t_end_s"] = run.t if h["t_end_s"] is None else h["t_end_s"]
    from flexdrake.planning.task import tool_drawn

    run.held += tool_drawn(pl, run.t)
    whole = concatenate(run.pieces) if run.pieces else constant_path(q_start)
    tt = np.arange(0.0, whole.duration + 1e-9, config.dt)
    if len(tt) == 0 or tt[-1] < whole.duration - 1e-9:
        tt = np.append(tt, whole.duration)
    Q = whole.q(tt)
    V = whole.qd(tt)
    flow = pl.flow.flow_l_min(Q, V) if len(tt) else np.zeros(0)
    pump_l = pl.hydraulics.pump_flow_l_min
    at_limit = float(config.dt * np.count_nonzero(flow >= 0.98 * pump_l))
    return Plan(
        status=run.status,
        reason=run.reason,
        duration_s=float(whole.duration),
        planning_time_s=time.perf_counter() - t_wall,
        min_clearance_m=run.worst[0],
        t_s=float(run.worst[1]),
        parts=list(run.worst[2]),
        hydraulics={
            "pump_flow_l_min": float(pump_l),
            "peak_flow_l_min": float(flow.max()) if len(flow) else 0.0,
            "time_at_limit_s": at_limit,
        },
        steps=run.steps,
        trajectory=Trajectory(tt, Q, list(robot.position_names)),
        info={"step_wall_s": run.walls, "seed": pl.seed, "held": run.held, "steps": run.details},
        activity=str(Path(activity.source).resolve()) if activity.source else "",
        warnings=list(getattr(world, "warnings", [])),
        unknown_space=str(getattr(world, "unknown_mode", "none")),
    )


def plan(activity: Activity, world=None, config: PlannerConfig | None = None, **kw) -> Plan:
    """Plan ``activity`` (an :class:`Activity`) in ``world`` (default:
    :func:`~flexdrake.planning.load_world`). Keyword arguments override
    :class:`PlannerConfig` fields (``seed=3``, ``refine=False``)."""
    from flexdrake.planning.loading import load_world

    config = dataclasses.replace(config or PlannerConfig(), **kw)
    if world is None:
        _, _, world = load_world(activity)
    t_wall = time.perf_counter()
    pl = Planner(activity, world, config)
    q = start_posture(activity, world.robot)
    rep = pl.world_for(None).check(q)  # with the tool in the gripper
    if not rep.free:
        raise SpecError(
            f"{activity.where}: start posture in collision: {'; '.join(contact_lines(rep))}"
        )
    st = _State(q)
    run = _Run()
    bar = _progress(config, len(activity.steps))
    for step in activity.steps:
        t_step = time.perf_counter()
        out = STEP_PLANNERS[step.kind](pl, step, st, pl.world_for(st.held))
        run.walls.append(time.perf_counter() - t_step)
        run.details.append(out.info)
        if not _record(pl, run, step, st, out):
            break
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return _assemble(pl, run, q, t_wall)
