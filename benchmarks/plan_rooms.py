"""Activity plans in generated plant rooms nobody tuned for (issue 20 §3):
``benchmarks/plan.py --rooms N`` (this module does the work).

Rooms: :func:`flexdrake.scans.rooms.plant_room` from seeds 1000 + k (no test uses seeds
>= 1000): walls, a ceiling, a partition with a doorway, pipes at several heights, a tank,
cabinets. The world is built from the scene's watertight meshes directly (CAD parts, known
space: no scan, no meshing).

Activities: from a free start posture at the origin, four motion steps - a reach (with the
approach direction of the posture it came from), a posture, a second reach and the posture
home - whose goal postures were drawn free by >= 5 cm of the room and of the robot itself
(``World.verify``; the crawler-column and column-segment0 pairs, within 6 cm of each other
by design at every posture, left out), with the straight joint segment from the previous
goal blocked in at least half of the motion steps (drawn until blocked, for the first and
the third step).

Per motion step: the duration over the straight-line lower bound; for the steps whose
straight segment (between the postures the plan actually starts and ends the step in) is
blocked, the duration over a reference: the best of ``--ref-runs`` runs of OMPL's BIT* with a
time objective (per edge the rest-to-rest trapezoid time, max over the joints, and the pump;
``--ref-time-s`` each, 60 s by default as the issue asks), each then shortened by the same
time-aware shortcutting and timed by the same toppra timing as the planner (no KTO). Also
the planning time per motion step and per activity, the success rate, exact-check violations
(:func:`plan._violations`), and the reach goals missed where the generator knows a free
posture. Medians and 95th percentiles.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
# pairs within 6 cm of each other at every posture (adjacent by design: 60 of 60 random
# postures): the "free by 5 cm of itself" is over the other pairs
FIXED_SELF = {frozenset(("crawler_body", "column")), frozenset(("column", "segment0"))}
MOTION = ("reach", "move_tcp", "posture")


def room_world(seed: int, grid_m: float | None):
    from flexdrake.robot import build
    from flexdrake.scans.rooms import plant_room
    from flexdrake.world.build import build_world
    from flexdrake.world.config import WorldConfig

    room = plant_room(seed)
    cfg = WorldConfig() if grid_m is None else WorldConfig(grid_m=grid_m)
    world = build_world(build(), dict(room.scene), margin_m=0.02, config=cfg)
    return room, world


def clearances(world, q) -> tuple[float, float]:
    """(room, self) clearance (m) of q by the exact verifier; self without the fixed pair."""
    rep = world.verify(q)
    pairs = world.self_pairs(q, 0.3)
    slf = min(
        (s.distance_m for s in pairs if frozenset((s.link_a, s.link_b)) not in FIXED_SELF),
        default=0.3,
    )
    return float(rep.env_clearance_m), float(slf)


def _random_arm(robot, q_base, rng):
    q = q_base.copy()
    for i, n in enumerate(robot.position_names):
        if n.startswith("crawler") or n == "grip":
            continue
        q[i] = rng.uniform(robot.q_lower[i], robot.q_upper[i])
    return q


def free_posture(world, robot, q_base, rng, clear_m=0.05, blocked_from=None, tries=3000):
    """A posture free by ``clear_m`` (room and self) with its tcp above 0.2 m; with
    ``blocked_from`` (nq,) one whose straight segment from there is blocked when one is
    found in the tries (else any). Returns (q, blocked) or (None, False)."""
    fallback = None
    n_free = 0
    for _ in range(tries):
        q = _random_arm(robot, q_base, rng)
        if robot.p_WTcp(q)[2] < 0.2 or not world.check(q).free:
            continue
        env, slf = clearances(world, q)
        if min(env, slf) < clear_m:
            continue
        if blocked_from is None:
            return q, False
        blocked = not world.check_path(np.array([blocked_from, q])).free
        if blocked:
            return q, True
        fallback = fallback if fallback is not None else q
        n_free += 1
        if n_free >= 40:
            break
    return fallback, False


def start_posture(world, robot):
    for s2 in (-0.785, -0.6, -0.4, -0.2, 0.0):
        for t1 in (0.0, 1.57, -1.57, 3.0, 0.8, -0.8):
            q = robot.q_from_dict({"swing2": s2, "turn1": t1})
            if world.check(q).free:
                return q
    return None


def make_activity(world, robot, rng, stl: str):
    """The activity (Activity), the generator's goal postures and blocked flags, or None."""
    from flexdrake.planning.activity import Activity, BasePose, EnvironmentEntry, Start, Step

    q_start = start_posture(world, robot)
    if q_start is None:
        return None
    ang = robot.angular_mask()

    def posture_fields(q):
        deg = {
            n: math.degrees(q[i])
            for i, n in enumerate(robot.position_names)
            if ang[i] and not n.startswith("crawler")
        }
        return deg, {"suspension": float(q[robot.index("suspension")])}

    goals, blocked = [], []
    prev = q_start
    for k in range(3):
        q, b = free_posture(world, robot, q_start, rng, blocked_from=prev if k != 1 else None)
        if q is None:
            return None
        goals.append(q)
        blocked.append(b)
        prev = q
    blocked.append(not world.check_path(np.array([prev, q_start])).free)
    a, b_, c = goals
    axis = robot.X_WTcp(a).rotation().matrix()[:, 2]
    deg_b, m_b = posture_fields(b_)
    deg_h, m_h = posture_fields(q_start)
    steps = [
        {
            "name": "pick",
            "kind": "reach",
            "target_m": robot.p_WTcp(a).tolist(),
            "approach": axis.tolist(),
            "approach_tol_deg": 15.0,
        },
        {"name": "side", "kind": "posture", "posture_deg": deg_b, "posture_m": m_b},
        {"name": "place", "kind": "reach", "target_m": robot.p_WTcp(c).tolist()},
        {"name": "home", "kind": "posture", "posture_deg": deg_h, "posture_m": m_h},
    ]
    s_deg, s_m = posture_fields(q_start)
    act = Activity(
        environment=[EnvironmentEntry(file=stl)],
        margin_m=0.02,
        start=Start(BasePose(0.0, 0.0, 0.0), s_deg, s_m),
        steps=[Step(**s) for s in steps],
    )
    act.source = str(REPO / "benchmarks" / "<rooms>")
    act.validate()
    return act, goals, blocked


def _q_at(p, t):
    tt = p.trajectory.t
    k = int(np.clip(np.searchsorted(tt, t - 1e-9), 0, len(tt) - 1))
    return p.trajectory.q[k]


def run_rooms(
    n_rooms: int,
    first_seed: int,
    ref_time_s: float,
    ref_runs: int,
    grid_m,
    out=None,
    ref_cache=None,
    near_bound: float = 0.0,
):
    from flexdrake.planning import plan

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from plan import _violations  # the same exact-check violations as the other tables
    from plan_refs import RefCache, reference_duration, witness_path

    rows, acts = [], []
    cache = RefCache(ref_cache)
    tmp = Path(tempfile.mkdtemp(prefix="rooms_"))
    for k in range(n_rooms):
        seed = first_seed + k
        t0 = time.perf_counter()
        room, world = room_world(seed, grid_m)
        t_build = time.perf_counter() - t0
        stl = tmp / f"room_{seed}.stl"
        room.scene.combined().export(stl)
        rng = np.random.default_rng(seed)
        made = make_activity(world, world.robot, rng, str(stl))
        if made is None:
            print(f"(room {seed}: no feasible activity drawn)", file=sys.stderr)
            continue
        act, gen_goals, gen_blocked = made
        p = plan(act, world, seed=seed, progress=False)
        bad = _violations(world, p)
        acts.append(
            {
                "seed": seed,
                "ok": p.ok,
                "plan_s": p.planning_time_s,
                "build_s": t_build,
                "violations": bad,
                "gen_blocked": gen_blocked,
                "reason": p.reason,
                "ref_time_s": ref_time_s,
                "ref_runs": ref_runs,
            }
        )
        details = p.info.get("steps", [])
        for j, s in enumerate(p.steps):
            row = {
                "seed": seed,
                "step": s.name,
                "kind": s.kind,
                "ok": bool(s.ok),
                "duration": s.duration_s,
                "lb": s.lower_bound_s,
                "wall": s.planning_time_s,
                "planner": s.planner,
                "timing": s.timing,
                "refined": s.refined,
                "refine_reason": s.refine_reason,
                "failed_at": (details[j] if j < len(details) else {}).get("failed_at", ""),
                "blocked": False,
                "ref": math.nan,
            }
            if s.ok and s.kind in MOTION:
                q0, q1 = _q_at(p, s.t_start_s), _q_at(p, s.t_end_s)
                row["blocked"] = not world.check_path(np.array([q0, q1])).free
                if row["blocked"] and ref_runs > 0 and s.duration_s <= near_bound * s.lower_bound_s:
                    # no reference can beat the lower bound: the ratio to the bound is at
                    # least the ratio to any reference (a figure that errs against the plan)
                    row["ref"], row["ref_is_bound"] = s.lower_bound_s, True
                elif row["blocked"] and ref_runs > 0:
                    row["ref"] = reference_duration(
                        world, act, q0, q1, ref_time_s, ref_runs, seed * 10 + j, cache
                    )
            elif not s.ok and s.kind in MOTION and ref_runs > 0 and j < 4:
                # is the task feasible? the reference from where the plan stopped to the
                # generator's free goal posture (a found path proves it; none proves nothing)
                from flexdrake.planning.activity import start_posture

                q_home = start_posture(act, world.robot)
                q0 = p.trajectory.q[-1] if len(p.trajectory.t) else q_home
                q1 = gen_goals[j] if j < 3 else q_home
                ref = reference_duration(
                    world, act, q0, q1, ref_time_s, ref_runs, seed * 10 + j, cache
                )
                # and OMPL's RRTConnect, quicker than BIT* to a first path, for as long
                feasible = bool(np.isfinite(ref)) or (
                    witness_path(world, q0, q1, seed * 10 + j, ref_time_s) is not None
                )
                row["ref_feasible"] = feasible
            rows.append(row)
        if out is not None:  # one JSON line per room, as it finishes
            import json

            with open(out, "a") as fh:
                room_rows = [r for r in rows if r["seed"] == seed]
                fh.write(json.dumps({"activity": acts[-1], "rows": room_rows}) + "\n")
        print(
            f"room {seed}: {_status_text(p)} in {p.planning_time_s:.1f} s (world {t_build:.0f} s); "
            + ", ".join(
                f"{r['step']} {r['planner']}/{r['timing'] or '-'} {r['duration']:.2f}/"
                f"{r['lb']:.2f}" + (f" ref {r['ref']:.2f}" if r["ref"] == r["ref"] else "")
                for r in rows
                if r["seed"] == seed
            ),
            file=sys.stderr,
            flush=True,
        )
    return rows, acts


def load_rows(files):
    """(rows, activities) from the JSON lines of one or more ``--out`` files."""
    import json

    rows, acts = [], []
    for f in files:
        for line in Path(f).read_text().splitlines():
            d = json.loads(line)
            acts.append(d["activity"])
            rows += [{k: (math.nan if v is None else v) for k, v in r.items()} for r in d["rows"]]
    return rows, acts


def _status_text(p) -> str:
    return str(getattr(p.status, "value", p.status))


def _stats(xs):
    xs = np.array([x for x in xs if x == x], float)
    if not len(xs):
        return "-", "-", 0
    return f"{np.median(xs):.3f}", f"{np.percentile(xs, 95):.3f}", len(xs)


def print_table(rows, acts, args) -> None:
    motion = [r for r in rows if r["kind"] in MOTION]
    ok_motion = [r for r in motion if r["ok"]]
    blocked = [r for r in ok_motion if r["blocked"]]
    seeds = sorted(a["seed"] for a in acts)
    # the reference's runs and time as the rows were made (--table-from: from the files)
    refs = {(a.get("ref_runs", "?"), a.get("ref_time_s", "?")) for a in acts}
    if acts and all("ref_runs" in a for a in acts) and len(refs) == 1:
        args.ref_runs, args.ref_time_s = next(iter(refs))
    elif acts and any("ref_runs" not in a for a in acts):
        args.ref_runs, args.ref_time_s = "?", math.nan
    print(
        f"== {len(acts)} generated plant rooms (seeds {seeds[0] if seeds else '-'}..."
        f"{seeds[-1] if seeds else '-'}), one activity of 4 motion steps each; reference: "
        f"best of {args.ref_runs} BIT* run(s) x {args.ref_time_s:g} s + time-aware shortcuts"
        " (the runs and time as the rows were made; ? where a file does not say)"
    )
    print(f"{'figure':<48} {'median':>8} {'p95':>8} {'n':>4}")

    def line(label, xs):
        m, p95, n = _stats(xs)
        print(f"{label:<48} {m:>8} {p95:>8} {n:>4}")

    line(
        "motion steps: duration / straight-line bound",
        [r["duration"] / r["lb"] for r in ok_motion if r["lb"] > 0],
    )
    line(
        "blocked steps: duration / straight-line bound",
        [r["duration"] / r["lb"] for r in blocked if r["lb"] > 0],
    )
    line("blocked steps: duration / reference", [r["duration"] / r["ref"] for r in blocked])
    n_bound = sum(1 for r in blocked if r.get("ref_is_bound"))
    if n_bound:
        print(
            f"  (of them {n_bound} within --ref-near-bound of the lower bound, no reference run: "
            "their ratio is to the bound, which no reference beats)"
        )
    line("planning s per motion step", [r["wall"] for r in motion])
    line("planning s per blocked step", [r["wall"] for r in blocked])
    line("planning s per activity", [a["plan_s"] for a in acts])
    n_steps = len(motion)
    n_ok = sum(r["ok"] for r in motion)
    n_act_ok = sum(a["ok"] for a in acts)
    reach = [r for r in motion if r["kind"] == "reach"]
    missed = sum(1 for r in reach if not r["ok"] and r["failed_at"] == "goal")
    failed = [r for r in motion if not r["ok"]]
    proven = sum(1 for r in failed if r.get("ref_feasible") is True)
    unknown = sum(1 for r in failed if r.get("ref_feasible") is False)
    unprobed = len(failed) - proven - unknown
    print(
        f"failed motion steps: {len(failed)}; of them feasible (the reference or OMPL's "
        f"RRTConnect found a path to the generator's goal from where the plan stopped): "
        f"{proven}; feasibility unknown (no path found by any): {unknown}; not probed "
        f"(rows without the probe): {unprobed}; success on the steps known feasible: "
        f"{n_ok}/{n_ok + proven} ({100 * n_ok / max(n_ok + proven, 1):.1f} %)"
    )
    print(
        f"success: {n_act_ok}/{len(acts)} activities, {n_ok}/{n_steps} motion steps "
        f"({100 * n_ok / max(n_steps, 1):.1f} %); exact-check violations: "
        f"{sum(a['violations'] for a in acts)}; reach goals found: {len(reach) - missed}/"
        f"{len(reach)} (all have a free posture the generator knows)"
    )
    gen = [b for a in acts for b in a["gen_blocked"]]
    print(
        f"straight segments blocked (generator's postures): {sum(gen)}/{len(gen)}; "
        f"(plan's postures): {len(blocked)}/{len(ok_motion)}"
    )
    timing = {}
    for r in blocked:
        timing[r["timing"] or "-"] = timing.get(r["timing"] or "-", 0) + 1
    print(f"blocked steps timed by: {timing}; refined (KTO): {sum(r['refined'] for r in blocked)}")
    reasons, kept = {}, {}
    for r in blocked:
        if r["refine_reason"]:
            key = r["refine_reason"].split("(")[0].strip()
            into = kept if r["refined"] else reasons
            into[key] = into.get(key, 0) + 1
    print(f"KTO gave up: {reasons}")
    print(f"KTO refined, SNOPT stopped early (its last clear iterate kept): {kept}")
    for a in acts:
        if not a["ok"]:
            print(f"  room {a['seed']}: {a['reason'][:200]}")
