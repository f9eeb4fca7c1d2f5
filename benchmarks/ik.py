"""Spline IK benchmark: random reachable tcp targets, side by side with Drake's plain
InverseKinematics on the same targets.

Targets: forward kinematics of random postures inside the plant's limits (every position
random except the crawler, which stays at its default pose), tcp z > 5 cm: reachable by
construction. The spline IK's ok also means free of self-collision and above the floor;
the rows "free targets" keep only targets whose generating posture is itself free (so a free
answer is known to exist). Warm: each target's neighbour (the generating posture moved by a
random step of up to --step-rad per position) solved seeded with the target's cold solution,
as a planner's inner loop does.

    .venv/bin/python benchmarks/ik.py            # 1000 targets
    .venv/bin/python benchmarks/ik.py --n 200 --solver ipopt

Timings are wall-clock medians on whatever else the machine runs: quote them with the load.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def reachable_targets(robot, rng, n, z_min=0.05):
    """(Q (n, nq), P (n, 3)): random in-limit postures, crawler at its default pose."""
    q0 = robot.q_default()
    Q, P = [], []
    crawler = [robot.index(k) for k in ("crawler_x", "crawler_y", "crawler_qz")]
    while len(P) < n:
        q = robot.random_q(rng)
        q[crawler] = q0[crawler]
        assert robot.limit_violation(q) == 0.0
        p = robot.p_WTcp(q)
        if p[2] > z_min:
            Q.append(q)
            P.append(p)
    return np.array(Q), np.array(P)


class PlainIK:
    """Drake's InverseKinematics as usually written: tcp position constraint, joint limits,
    a quadratic pull to the start posture, started from the start posture; built once, the
    target changed by its bounds (as the spline IK's own program)."""

    def __init__(self, chain, free, q_init, solver_name):
        from pydrake.multibody.inverse_kinematics import InverseKinematics

        from flexdrake.ik.program import get_solver

        self.chain, self.q_init = chain, q_init
        self.ik = InverseKinematics(chain.plant, chain.context, with_joint_limits=True)
        prog = self.ik.get_mutable_prog()
        q = self.ik.q()
        prog.AddBoundingBoxConstraint(q_init[~free], q_init[~free], q[~free])
        prog.AddQuadraticErrorCost(np.eye(int(free.sum())), q_init[free], q[free])
        z = np.zeros(3)
        self.pos = self.ik.AddPositionConstraint(chain.tcp_frame, z, chain.world, z, z)
        self.prog, self.q = prog, q
        self.solver, self.options = get_solver(solver_name)

    def solve(self, target):
        t0, c0 = time.perf_counter(), time.process_time()
        self.pos.evaluator().set_bounds(target, target)
        result = self.solver.Solve(self.prog, self.q_init, self.options)
        qs = np.asarray(result.GetSolution(self.q))
        return qs, time.perf_counter() - t0, time.process_time() - c0


def row(name, ok, times, err=None, rms=None, cpu=None):
    ok = np.asarray(ok, bool)
    t = np.asarray(times) * 1e3
    c = np.asarray(cpu) * 1e3 if cpu is not None else None
    cells = [
        f"{name:44s}",
        f"{len(ok):5d}",
        f"{100 * ok.mean():6.1f}%",
        f"{np.median(t):7.2f}",
        f"{np.percentile(t, 95):7.1f}",
        f"{np.median(c):7.2f}" if c is not None else f"{'-':>7s}",
    ]
    if err is not None and ok.any():
        e = np.asarray(err)[ok] * 1e3
        cells.append(f"{np.median(e):9.1e}")
    else:
        cells.append(f"{'-':>9s}")
    if rms is not None and ok.any():
        r = np.asarray(rms)[ok] * 1e3
        cells.append(f"{np.median(r):7.3f}")
    else:
        cells.append(f"{'-':>7s}")
    print(" | ".join(cells))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="number of targets")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solver", choices=["snopt", "ipopt"], default="snopt")
    ap.add_argument("--step-rad", type=float, default=0.05, help="warm-start step, rad")
    args = ap.parse_args()

    from flexdrake.ik import IkConfig, solve
    from flexdrake.ik.chain import arm_chain
    from flexdrake.ik.free import free_check
    from flexdrake.results import Status
    from flexdrake.robot import build, load_spec

    robot = build(load_spec())
    chain = arm_chain(robot)
    cfg = IkConfig(solver=args.solver)
    free = chain.free_mask(cfg.free_joints)
    rng = np.random.default_rng(args.seed)
    t_all = time.perf_counter()
    Q, P = reachable_targets(robot, rng, args.n)
    gen_free = np.array([free_check(chain, q, cfg).free for q in Q])
    solve(robot, P[0], config=cfg)  # build the program and load the solver once

    cpu = {}  # id(result) -> process CPU seconds of its solve (robust to other load)

    def timed(*a, **k):
        c0 = time.process_time()
        r = solve(*a, **k)
        cpu[id(r)] = time.process_time() - c0
        return r

    cold = [timed(robot, p, config=cfg) for p in P]

    warm, P2 = [], []
    for q, r in zip(Q, cold, strict=True):
        while True:  # a neighbour target as the targets: tcp z > 5 cm
            dq = rng.uniform(-args.step_rad, args.step_rad, q.shape) * free
            p2 = robot.p_WTcp(chain.project(q + dq))
            if p2[2] > 0.05:
                break
        P2.append(p2)
        seed = r.q_vector if r.success else None
        warm.append(timed(robot, p2, q_seed=seed, config=cfg) if seed is not None else None)

    # The verdicts must be honest: check every ok answer independently.
    def ok_of(res, targets):
        out = []
        for r, p in zip(res, targets, strict=True):
            good = (
                r is not None
                and r.status == Status.OK
                and np.linalg.norm(robot.p_WTcp(r.q_vector) - p) <= cfg.tcp_tol_m
                and robot.limit_violation(r.q_vector) <= 1e-9
            )
            out.append(good)
        return np.array(out)

    cold_ok = ok_of(cold, P)
    warm_idx = [i for i, w in enumerate(warm) if w is not None]
    warm_res = [warm[i] for i in warm_idx]
    warm_ok = ok_of(warm_res, [P2[i] for i in warm_idx])
    # the same neighbour targets solved cold: a warm start may be faster, never worse
    cold2 = [timed(robot, P2[i], config=cfg) for i in warm_idx]
    cold2_ok = ok_of(cold2, [P2[i] for i in warm_idx])

    q_straight = robot.q_default()
    q_bent = q_straight.copy()
    q_bent[chain.qy] = 0.05
    plain = {}
    for label, q_init in (("straight", q_straight), ("bent 0.05 rad", q_bent)):
        solver = PlainIK(chain, free, q_init, args.solver)
        solver.solve(P[0])
        res = []
        for p in P:
            qs, dt, dc = solver.solve(p)
            qs = chain.project(qs)
            err = float(np.linalg.norm(robot.p_WTcp(qs) - p))
            reached = err <= cfg.tcp_tol_m and robot.limit_violation(qs) <= 1e-9
            res.append((reached, reached and free_check(chain, qs, cfg).free, dt, dc, err))
        plain[label] = res

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"Spline IK, {args.n} targets = FK of random in-limit postures (crawler at its default "
        f"pose, tcp z > 5 cm), solver {args.solver}; load average {load:.1f} on "
        f"{os.cpu_count()} cores"
    )
    print(
        f"ok = tcp within {cfg.tcp_tol_m * 1e3:.1f} mm (independent FK), in the plant's box, "
        "free of self-collision and above the floor (for Drake IK: 'reached' ignores "
        "collisions, 'reached+free' applies the same check)"
    )
    head = ["method", "    n", "success", " med ms", " p95 ms", "cpu med", "tcp med mm", "fit mm"]
    print(" | ".join([f"{head[0]:44s}", *head[1:]]))
    print("-" * 114)
    print("(med/p95 ms: wall clock; cpu med: this process's CPU ms per solve, robust to load)")
    times = np.array([r.solve_time_s for r in cold])
    errs = np.array([r.tcp_error_m for r in cold])
    rms = np.array([r.curve_fit_rms_m for r in cold])
    ccpu = np.array([cpu[id(r)] for r in cold])
    row("flexdrake.ik.solve, cold, all targets", cold_ok, times, errs, rms, ccpu)
    row("flexdrake.ik.solve, cold, free targets", cold_ok[gen_free], times[gen_free],
        errs[gen_free], rms[gen_free], ccpu[gen_free])  # fmt: skip
    wt = np.array([r.solve_time_s for r in warm_res])
    row(
        f"flexdrake.ik.solve, warm ({args.step_rad} rad step)",
        warm_ok,
        wt,
        [r.tcp_error_m for r in warm_res],
        [r.curve_fit_rms_m for r in warm_res],
        [cpu[id(r)] for r in warm_res],
    )
    row(
        "  the same neighbour targets, cold",
        cold2_ok,
        [r.solve_time_s for r in cold2],
        [r.tcp_error_m for r in cold2],
        [r.curve_fit_rms_m for r in cold2],
        [cpu[id(r)] for r in cold2],
    )
    for label, res in plain.items():
        reached, free_ok, dt, dc, err = map(np.array, zip(*res, strict=True))
        row(f"Drake IK from {label}, reached", reached, dt, err, cpu=dc)
        row(f"Drake IK from {label}, reached+free", free_ok, dt, err, cpu=dc)
    statuses = [str(r.status) for r in cold]
    ws = [str(r.status) for r in warm_res]
    print(
        f"cold statuses: { {s: statuses.count(s) for s in sorted(set(statuses))} } "
        f"(free targets: {int(gen_free.sum())}); attempts median "
        f"{np.median([r.attempts for r in cold]):.0f}, max {max(r.attempts for r in cold)}"
    )
    print(
        f"warm statuses: { {s: ws.count(s) for s in sorted(set(ws))} }; answered by the "
        f"Newton projection: {sum(r.solver == 'newton' for r in warm_res)}, "
        f"cold fallbacks: {sum(not r.warm for r in warm_res)}; warm not ok where cold ok: "
        f"{int(np.sum(cold2_ok & ~warm_ok))}, warm ok where cold not: "
        f"{int(np.sum(warm_ok & ~cold2_ok))}"
    )
    print(
        f"false 'unreachable' on reachable targets: "
        f"{statuses.count('unreachable')}; total wall time {time.perf_counter() - t_all:.0f} s"
    )


if __name__ == "__main__":
    main()
