"""Dense IK along a task path: 1 m straight tool-point paths at 1 mm spacing (1001 samples,
the tool axis fixed), solved sample by sample from the previous one (flexdrake.ik.track),
side by side with Drake's InverseKinematics warm-started the same way (position and axis
constraints, a pull to the previous sample; timed on the first --peer samples and scaled to
the whole path).

Paths: from the tcp of a random posture (crawler at its default pose, tcp 0.3-1.8 m high,
arm bent by up to half its range), along a random horizontal direction. A path the arm
cannot follow to its end counts as not completed (the tracker stops at the first sample it
cannot reach within 0.1 mm / 1e-4 rad or that would jump); the time per completed path is
the figure of the target (<= 2 s). Seeds 9001.. (no test uses them).

    .venv/bin/python benchmarks/task.py            # 10 paths
    .venv/bin/python benchmarks/task.py --n 20 --peer 30

Timings are wall-clock medians on whatever else the machine runs: quote them with the load.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def random_start(robot, rng):
    q0 = robot.q_default()
    while True:
        q = q0.copy()
        for i, n in enumerate(robot.position_names):
            if n.startswith("crawler") or n == "grip":
                continue
            lo, hi = robot.q_lower[i], robot.q_upper[i]
            q[i] = rng.uniform(0.5 * lo, 0.5 * hi)
        p = robot.p_WTcp(q)
        if 0.3 < p[2] < 1.8:
            return q


class PeerIK:
    """Drake's InverseKinematics per sample: tool point on the target, tool axis along the
    path's axis, a quadratic pull to the previous sample, started from it."""

    def __init__(self, robot, free):
        from pydrake.multibody.inverse_kinematics import InverseKinematics

        from flexdrake.ik.program import get_solver

        self.robot, self.free = robot, free
        self.ctx = robot.plant.CreateDefaultContext()
        self.ik = InverseKinematics(robot.plant, self.ctx, with_joint_limits=True)
        z = np.zeros(3)
        w = robot.plant.world_frame()
        self.pos = self.ik.AddPositionConstraint(robot.tcp_frame, z, w, z, z)
        self.ang = self.ik.AddAngleBetweenVectorsConstraint(
            robot.tcp_frame, [0, 0, 1.0], w, [1.0, 0, 0], 0.0, 1e-4
        )
        prog = self.ik.get_mutable_prog()
        q = self.ik.q()
        self.fix = prog.AddBoundingBoxConstraint(
            np.zeros(int((~free).sum())), np.zeros(int((~free).sum())), q[~free]
        )
        self.cost = prog.AddQuadraticErrorCost(
            np.eye(int(free.sum())), np.zeros(int(free.sum())), q[free]
        )
        self.prog, self.q = prog, q
        self.solver, self.options = get_solver("snopt")

    def solve(self, q_prev, p, a):
        self.pos.evaluator().UpdateLowerBound(p - 1e-5)
        self.pos.evaluator().UpdateUpperBound(p + 1e-5)
        self.prog.RemoveConstraint(self.ang)
        w = self.robot.plant.world_frame()
        self.ang = self.ik.AddAngleBetweenVectorsConstraint(
            self.robot.tcp_frame, [0, 0, 1.0], w, a, 0.0, 1e-4
        )
        self.fix.evaluator().UpdateLowerBound(q_prev[~self.free])
        self.fix.evaluator().UpdateUpperBound(q_prev[~self.free])
        self.cost.evaluator().UpdateCoefficients(
            2 * np.eye(int(self.free.sum())), -2 * q_prev[self.free]
        )
        r = self.solver.Solve(self.prog, q_prev, self.options)
        return r.GetSolution(self.q), r.is_success()


def main(argv=None) -> int:
    from flexdrake.ik.track import Tracker
    from flexdrake.planning import taskpath as tp
    from flexdrake.planning.task import free_mask
    from flexdrake.robot import build

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--peer", type=int, default=20, help="peer samples per path")
    args = ap.parse_args(argv)
    robot = build()
    free = free_mask(robot)
    tracker = Tracker(robot, free)
    peer = PeerIK(robot, free)
    rows = []
    for k in range(args.n):
        rng = np.random.default_rng(9001 + k)
        q0 = random_start(robot, rng)
        p0, a0, _ = tracker.pose(q0)
        th = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(th), np.sin(th), 0.0])
        s, P = tp.polyline([p0, p0 + d], 0.001)
        A = np.repeat(a0[None], len(s), axis=0)
        t, c = time.perf_counter(), time.process_time()
        tr = tracker.track(q0, P, A, None, s=s)
        wall = time.perf_counter() - t
        cpu = time.process_time() - c
        m = min(args.peer, len(tr.q))
        t = time.perf_counter()
        qp, ok_p = q0.copy(), 0
        for j in range(m):
            qp, ok = peer.solve(qp, P[j], A[j])
            ok_p += int(ok)
        peer_wall = (time.perf_counter() - t) / max(m, 1) * len(s)
        n_ok = len(tr.q)
        rows.append((k, tr.ok, n_ok, wall, cpu, wall / max(n_ok, 1) * 1000, peer_wall, ok_p, m))
    print(f"load average: {os.getloadavg()[0]:.2f}")
    print("path  completed  samples  wall s  cpu s  ms/sample  peer s (scaled)  peer ok")
    for k, ok, n_ok, wall, cpu, ms, pw, okp, m in rows:
        print(
            f"{k:4d}  {ok!s:9s}  {n_ok:7d}  {wall:6.2f}  {cpu:5.2f}  {ms:9.3f}  {pw:15.1f}  "
            f"{okp}/{m}"
        )
    done = [r for r in rows if r[1]]
    per = np.array([r[5] for r in rows])
    cpu_per = np.array([r[4] / max(r[2], 1) * 1000 for r in rows])
    print(
        f"completed {len(done)} of {len(rows)}; per sample median {np.median(per):.3f} ms, "
        f"worst {per.max():.3f} ms; a 1001-sample path: median "
        f"{np.median(per) * 1.001:.2f} s, worst {per.max() * 1.001:.2f} s; "
        f"peer median {np.median([r[6] for r in rows]):.1f} s; CPU per sample median "
        f"{np.median(cpu_per):.3f} ms, worst {cpu_per.max():.3f} ms"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
