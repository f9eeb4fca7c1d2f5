"""Spline IK benchmark: random reachable tcp targets, side by side with Drake's plain
InverseKinematics started from the straight arm.

Targets come from forward kinematics of random postures inside the box limits and the piston
set cones (crawler and turn1 fixed), so each is reachable by construction.

    .venv/bin/python benchmarks/ik.py            # 1000 targets
    .venv/bin/python benchmarks/ik.py --n 200 --solver ipopt
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def reachable_targets(robot, chain, free, rng, n):
    q0 = robot.q_default()
    Q, P = [], []
    while len(P) < n:
        q = np.where(free, robot.random_q(rng), q0)
        if chain.limit_violation(q) == 0.0:
            Q.append(q)
            P.append(robot.p_WTcp(q))
    return np.array(Q), np.array(P)


def plain_ik(chain, free, q_init, target, solver_name="snopt"):
    """Drake's InverseKinematics as usually written: tcp position constraint, joint limits,
    the same set cones, and a quadratic pull to the start posture; no curve, no seed."""
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import QuadraticConstraint

    from flexdrake.ik.program import get_solver

    t0 = time.perf_counter()
    ik = InverseKinematics(chain.plant, chain.context, with_joint_limits=True)
    prog = ik.get_mutable_prog()
    q = ik.q()
    fixed = ~free
    prog.AddBoundingBoxConstraint(q_init[fixed], q_init[fixed], q[fixed])
    for j, lim in chain.sets:
        k = len(j)
        ones = np.ones((k, k))
        Q0 = 2.0 * np.block([[ones, np.zeros((k, k))], [np.zeros((k, k)), ones]])
        prog.AddConstraint(
            QuadraticConstraint(
                Q0,
                np.zeros(2 * k),
                -np.inf,
                lim * lim,
                QuadraticConstraint.HessianType.kPositiveSemidefinite,
            ),
            np.concatenate([q[chain.qx[j]], q[chain.qy[j]]]),
        )
    ik.AddPositionConstraint(chain.tcp_frame, np.zeros(3), chain.world, target, target)
    prog.AddQuadraticErrorCost(np.eye(int(free.sum())), q_init[free], q[free])
    solver, options = get_solver(solver_name)
    result = solver.Solve(prog, q_init, options)
    qs = np.asarray(result.GetSolution(q))
    return qs, time.perf_counter() - t0


def row(name, ok, times, err, rms=None):
    ok = np.asarray(ok)
    t = np.asarray(times) * 1e3
    e = np.asarray(err) * 1e3
    cells = [
        f"{name:40s}",
        f"{100 * ok.mean():6.1f}%",
        f"{np.median(t):7.1f}",
        f"{np.percentile(t, 95):7.1f}",
        f"{np.median(e):9.2e}",
        f"{np.percentile(e, 95):9.2e}",
    ]
    if rms is None:
        cells += [f"{'-':>8s}", f"{'-':>8s}"]
    else:
        r = np.asarray(rms) * 1e3
        cells += [f"{np.median(r):8.3f}", f"{np.percentile(r, 95):8.3f}"]
    print(" | ".join(cells))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="number of targets")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solver", choices=["snopt", "ipopt"], default="snopt")
    ap.add_argument("--step-rad", type=float, default=0.05, help="warm-start drag step, rad")
    args = ap.parse_args()

    from flexdrake.ik import IkConfig, solve
    from flexdrake.ik.chain import arm_chain
    from flexdrake.robot import build, load_spec

    robot = build(load_spec())
    chain = arm_chain(robot)
    cfg = IkConfig(solver=args.solver)
    free = chain.free_mask(cfg.free_joints)
    rng = np.random.default_rng(args.seed)
    t_all = time.perf_counter()
    Q, P = reachable_targets(robot, chain, free, rng, args.n)
    tol = 1e-3  # success: tcp within 1 mm and every limit and cone kept
    q_straight = robot.q_default()
    solve(robot, P[0], config=cfg)  # load the solver once, outside the timings

    cold = [solve(robot, p, config=cfg) for p in P]

    # Warm start: the target moves a little (a drag step of a random in-limit joint motion
    # of up to step-rad), seeded with the previous solution.
    warm, P2 = [], []
    for q, r in zip(Q, cold, strict=True):
        dq = rng.uniform(-args.step_rad, args.step_rad, q.shape) * free
        q2 = chain.project(q + dq)
        p2 = robot.p_WTcp(q2)
        P2.append(p2)
        warm.append(solve(robot, p2, q_seed=r.q_vector, config=cfg))

    def ok_of(res, targets):
        return [
            np.linalg.norm(chain.p_WTcp(r.q_vector) - p) < tol
            and chain.limit_violation(r.q_vector) <= 1e-6
            for r, p in zip(res, targets, strict=True)
        ]

    plain, plain_bent = [], []
    q_bent = q_straight.copy()
    q_bent[chain.qy] = 0.05
    for p in P:
        for out, q_init in ((plain, q_straight), (plain_bent, q_bent)):
            qs, dt = plain_ik(chain, free, q_init, p, args.solver)
            err = float(np.linalg.norm(chain.p_WTcp(qs) - p))
            ok = err < tol and chain.limit_violation(qs) <= 1e-6
            out.append((ok, dt, err))

    # Interactive mode (b): the controllers of each true posture (4 control points fitted to
    # its joint origins) and the tcp target; ours from the geometric seed, and the same
    # program (PositionCost per joint origin + tcp PositionConstraint) from the straight arm.
    from flexdrake.ik import fit_curve, follow
    from flexdrake.ik.program import Problem, solve_program
    from flexdrake.ik.spline import points_at_arc

    fol, fol_plain = [], []
    for q, p in zip(Q, P, strict=True):
        curve, _ = fit_curve(chain, q, cfg.n_controllers, cfg.curve_degree)
        r = follow(robot, curve, q_seed=q_straight, target_p_W=p, config=cfg)
        fol.append((r.q_vector, r.solve_time_s, r.curve_fit_rms_m))
        t0 = time.perf_counter()
        prob = Problem(
            q_init=q_straight,
            free=free,
            q_ref=q_straight,
            target_p_W=p,
            point_targets=points_at_arc(curve, chain.arc),
            smooth=False,
        )
        qs, _, _ = solve_program(chain, cfg, prob, args.solver)
        dt = time.perf_counter() - t0
        pts = chain.origins_W(qs)
        rms = float(np.sqrt(np.mean(np.sum((pts - points_at_arc(curve, chain.arc)) ** 2, 1))))
        fol_plain.append((qs, dt, rms))

    def follow_row(name, res):
        qs, dt, rms = zip(*res, strict=True)
        err = [np.linalg.norm(chain.p_WTcp(q) - p) for q, p in zip(qs, P, strict=True)]
        ok = [e < tol and chain.limit_violation(q) <= 1e-6 for e, q in zip(err, qs, strict=True)]
        row(name, ok, dt, err, rms)

    print(
        f"Spline IK, {args.n} random reachable targets (FK of random in-limit postures), "
        f"solver {args.solver}, success = tcp < {tol * 1e3:.0f} mm within limits and cones"
    )
    print(
        " | ".join(
            [
                f"{'method':40s}",
                "success",
                "med ms ",
                "p95 ms ",
                "tcp med  ",
                "tcp p95  ",
                "fit med ",
                "fit p95 ",
            ]
        )
    )
    print("-" * 118)
    print("(times in ms; tcp error and curve-fit RMS in mm)")
    row(
        "flexdrake.ik.solve, cold",
        ok_of(cold, P),
        [r.solve_time_s for r in cold],
        [r.tcp_error_m for r in cold],
        [r.curve_fit_rms_m for r in cold],
    )
    row(
        f"flexdrake.ik.solve, warm ({args.step_rad} rad step)",
        ok_of(warm, P2),
        [r.solve_time_s for r in warm],
        [r.tcp_error_m for r in warm],
        [r.curve_fit_rms_m for r in warm],
    )
    for name, res in (
        ("Drake IK, straight start", plain),
        ("Drake IK, bent 0.05 rad start", plain_bent),
    ):
        ok, dt, err = map(np.array, zip(*res, strict=True))
        row(name, ok, dt, err)
    follow_row("flexdrake.ik.follow, mode (b) + tcp", fol)
    follow_row("same program, straight start", fol_plain)
    statuses = [r.status for r in cold]
    print(
        f"cold statuses: { {s: statuses.count(s) for s in sorted(set(statuses))} }, "
        f"attempts (cold) median {np.median([r.attempts for r in cold]):.0f}, "
        f"max {max(r.attempts for r in cold)}; total wall time {time.perf_counter() - t_all:.0f} s"
    )


if __name__ == "__main__":
    main()
