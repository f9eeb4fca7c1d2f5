"""Unknown-space benchmark (issue 14 section 4): the occluded-pocket test field scanned with
10^6 points from the three default stations, the collision world with ``unknown="unsafe"``
beside ``unknown="free"`` (surfaces only, today's behaviour), and the real pump room.

Rows:

* map build: OctoMap ray insertion of every scan from its station, then the dense voxel grid;
  beside it, the peer: the same insertion with octomap-python (the other OctoMap binding).
* pocket: configurations whose tcp lies in the cabinet's cavity (the pocket box shrunk by a
  voxel) and that the surfaces-only world calls free. They come from the spline IK (approach
  straight down, crawler placed at x 0.5..1.2 m, y 0.9..1.3 m, yaw within 0.3 rad of +x,
  targets uniform in the cavity below the rim, the free world as the IK's world): honest,
  not chosen by the unsafe world. Of those, the share the unsafe world calls not free
  (target 100 %); also reported for the subset whose tcp voxel is unknown in the map.
* observed free: random configurations with the arm low (crawler in the field's free middle,
  yaw any, swing1 and swing2 in the lower half of their ranges, every other position uniform
  in its limits) that are free with ``unknown="free"`` and whose every leaf sphere of the
  world's sphere tree lies in known-free voxels (each voxel that meets the sphere's bounding
  box is FREE; for the crawler's links, which obey the floor rule, voxels entirely below the
  floor band are left out and the floor's own occupied voxels allowed). "touching": the
  spheres themselves; "clear by the margin": the spheres grown by the safety margin (the
  sense in which "free" is meant for surfaces). The share the unsafe world calls not free
  (target <= 5 % more than free's 0 %); also the share over every random configuration
  (arm anywhere) free with ``unknown="free"``.
* check_many: time per configuration on the same random configurations, both worlds.
* pump room: unknown fraction of the scan's bounding box, and the map build time.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/unknown.py
    PYTHONPATH=$PWD .venv/bin/python benchmarks/unknown.py --points 300000 --random 2000

Timings are wall-clock medians on a shared 2-core machine (other work runs beside it): quote
them with the load average printed at the end.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings
from pathlib import Path

import numpy as np


def _median_time(fn, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def _leaf_centres(world, Q):
    """Yield (link index, leaf indices, centres (m, k, 3)) per link for configurations Q."""
    tr = world.tree
    leaves = np.flatnonzero(tr.leaf)
    lk = tr.link[leaves]
    R, p = world.kin.poses(Q)
    for L in np.unique(lk):
        idx = leaves[lk == L]
        c = np.einsum("mij,nj->mni", R[:, L], tr.centre_L[idx]) + p[:, L][:, None, :]
        yield L, idx, c


def in_known_free(world, grid, Q, pad_m=0.0, chunk=16):
    """(m,) bool: every leaf sphere of the robot at each row of Q lies in known-free voxels
    (every voxel meeting the sphere's bounding box FREE; crawler links: voxels below the
    floor band ignored and occupied floor voxels allowed up to 5 cm). ``pad_m``: the spheres
    grown by this much first (the safety margin: clear of unknown space by it)."""
    from flexdrake.occupancy.map import FREE, UNKNOWN

    r = grid.resolution_m
    dims = np.array(grid.dims)

    def table(bad):
        s = np.zeros(tuple(dims + 1), np.int32)
        s[1:, 1:, 1:] = bad.astype(np.int32).cumsum(0).cumsum(1).cumsum(2)
        return s

    top = grid.lo[2] + r * (np.arange(dims[2]) + 1)
    bad_arm = table(grid.state != FREE)
    floor_ok = (grid.state == UNKNOWN) & (top > world.floor_z)[None, None, :]
    floor_occ = (grid.state != FREE) & (top > 0.05 + 1e-9)[None, None, :]
    bad_floor = table(floor_ok | floor_occ)
    floor_links = {world.kin.link_names.index(n) for n in world.floor_links}
    tr = world.tree
    ok = np.ones(len(Q), bool)
    for s in range(0, len(Q), chunk):
        Qc = Q[s : s + chunk]
        good = np.ones(len(Qc), bool)
        for L, idx, c in _leaf_centres(world, Qc):
            if not good.any():
                break
            rad = tr.radius[idx][None, :, None] + pad_m
            a = np.floor((c - rad - grid.lo) / r).astype(np.int64)
            b = np.floor((c + rad - grid.lo) / r).astype(np.int64) + 1
            outside = np.any((a < 0) | (b > dims), axis=2).any(axis=1)
            a = np.clip(a, 0, dims)
            b = np.clip(b, 0, dims)
            S = bad_floor if L in floor_links else bad_arm
            cnt = (
                S[b[..., 0], b[..., 1], b[..., 2]]
                - S[a[..., 0], b[..., 1], b[..., 2]]
                - S[b[..., 0], a[..., 1], b[..., 2]]
                - S[b[..., 0], b[..., 1], a[..., 2]]
                + S[a[..., 0], a[..., 1], b[..., 2]]
                + S[a[..., 0], b[..., 1], a[..., 2]]
                + S[b[..., 0], a[..., 1], a[..., 2]]
                - S[a[..., 0], a[..., 1], a[..., 2]]
            )
            good &= ~outside & (cnt == 0).all(axis=1)
        ok[s : s + chunk] = good
    return ok


def pocket_configs(robot, world_free, grid, lo, hi, n_attempts, seed):
    """IK postures with the tcp in the pocket box [lo, hi] shrunk by a voxel, free in the
    surfaces-only world. Returns (Q (k, nq), tcp (k, 3), attempts)."""
    from flexdrake.ik import solve

    rng = np.random.default_rng(seed)
    r = grid.resolution_m
    t_lo = lo + r
    t_hi = np.array([hi[0] - r, hi[1] - r, 1.1])  # below the rim: the unseen part
    Q, P = [], []
    for _ in range(n_attempts):
        q0 = robot.q_from_dict(
            {
                "crawler_x": rng.uniform(0.5, 1.2),
                "crawler_y": rng.uniform(0.9, 1.3),
                "crawler_qz": rng.uniform(-0.3, 0.3),
            }
        )
        target = rng.uniform(t_lo, t_hi)
        res = solve(robot, target, approach=[0.0, 0.0, -1.0], q_seed=q0, world=world_free)
        if res.status != "ok":
            continue
        q = np.asarray(res.q_vector, float)
        p = robot.p_WTcp(q)
        if np.all(p > lo + r) and np.all(p < hi - r):
            Q.append(q)
            P.append(p)
    return (
        np.array(Q).reshape(-1, robot.plant.num_positions()),
        np.array(P).reshape(-1, 3),
        n_attempts,
    )


def random_configs(robot, n, seed, low=False):
    """Crawler in the test field's free middle (|x| < 1, |y| < 0.7), yaw any, the rest
    uniform in the limits; with ``low``, swing1 and swing2 in the lower half of their range
    (the arm below the walls' tops: the field has no ceiling, so above ~2.4 m no ray
    returned and the space is unknown)."""
    rng = np.random.default_rng(seed)
    Q = np.array([robot.random_q(rng) for _ in range(n)])
    if low:
        for name in ("swing1", "swing2"):
            i = robot.index(name)
            lo, hi = robot.q_lower[i], robot.q_upper[i]
            Q[:, i] = rng.uniform(lo, (lo + hi) / 2, n)
    Q[:, robot.index("crawler_x")] = rng.uniform(-1.0, 1.0, n)
    Q[:, robot.index("crawler_y")] = rng.uniform(-0.7, 0.7, n)
    return Q


def real_scan(path, resolution_m):
    from flexdrake import scans
    from flexdrake.occupancy.map import OccupancyConfig, OccupancyMap

    clouds = scans.read_scans(path)
    with_station = [c for c in clouds if c.scanner_position_W is not None]
    n = sum(len(c.points) for c in with_station)
    t = time.perf_counter()
    m = OccupancyMap(OccupancyConfig(resolution_m=resolution_m))
    for c in with_station:
        m.insert_cloud(c)
    t_ins = time.perf_counter() - t
    P = np.vstack([c.points for c in with_station])
    lo, hi = P.min(axis=0), P.max(axis=0)
    g = m.grid()
    t_all = time.perf_counter() - t
    return {
        "scans": len(clouds),
        "stations": len(with_station),
        "points": n,
        "insert_s": t_ins,
        "build_s": t_all,
        "bbox": (lo, hi),
        "fractions": g.fractions(lo, hi),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=1_000_000, help="virtual scan points")
    ap.add_argument("--random", type=int, default=4000, help="random configurations")
    ap.add_argument("--low", type=int, default=12000, help="arm-low random configurations")
    ap.add_argument("--ik", type=int, default=150, help="IK attempts into the pocket")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (median)")
    ap.add_argument("--real", default="../shared/scans/pump_room.e57")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from flexdrake.environment import Environment, mesh_cloud
    from flexdrake.occupancy.map import UNKNOWN, OccupancyMap
    from flexdrake.robot import build
    from flexdrake.scans.cloud import concatenate
    from flexdrake.scans.pocket import pocket_test_field
    from flexdrake.scans.scene import DEFAULT_STATIONS
    from flexdrake.scans.virtual import VirtualScanConfig, scan
    from flexdrake.world import build_world

    def say(msg):
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)

    rows = []
    scene, plo, phi = pocket_test_field()
    t = time.perf_counter()
    clouds = scan(scene, DEFAULT_STATIONS, VirtualScanConfig(target_points=args.points))
    n_pts = sum(len(c.points) for c in clouds)
    say(f"virtual scan: {n_pts:,} points, {len(clouds)} stations, {time.perf_counter() - t:.1f} s")

    def build_map():
        m = OccupancyMap()
        for c in clouds:
            m.insert_cloud(c)
        return m, m.grid()

    t_map, (omap, grid) = _median_time(build_map, args.repeats)
    rows.append(
        (
            f"map build, {n_pts:,} points, 3 stations (insert + grid)",
            f"{t_map:.1f} s (insert {omap.insert_time_s:.1f} s)",
            "<= 20 s",
        )
    )
    say(f"map: {t_map:.1f} s, grid {grid.dims}")
    try:
        import octomap

        def peer():
            tree = octomap.OcTree(grid.resolution_m)
            for c in clouds:
                P = np.ascontiguousarray(c.points, np.float64)
                tree.insertPointCloud(P, np.asarray(c.scanner_position_W, np.float64))

        def ours():
            m = OccupancyMap()
            for c in clouds:
                m.insert_cloud(c)

        t_peer, _ = _median_time(peer, args.repeats)
        t_ours, _ = _median_time(ours, args.repeats)
        rows.append(
            (
                "  insert only: pyoctomap (ours) vs octomap-python (peer)",
                f"{t_ours:.1f} s vs {t_peer:.1f} s ({t_peer / t_ours:.2f}x)",
                "",
            )
        )
    except ImportError:
        say("octomap-python not installed: no peer row")

    t = time.perf_counter()
    mesh = mesh_cloud(concatenate(clouds))
    say(f"mesh: {len(mesh.mesh.faces):,} faces, {time.perf_counter() - t:.1f} s")
    env = Environment()
    env.add_mesh("scan", mesh.mesh, kind="scan")
    env.add_rays(clouds)
    robot = build()
    t = time.perf_counter()
    w_unsafe = build_world(robot, env, unknown="unsafe")
    t_wu = time.perf_counter() - t
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w_free = build_world(robot, env, unknown="free")
    t_wf = time.perf_counter() - t
    rows.append(("build_world (one run)", f"unsafe {t_wu:.1f} s, free {t_wf:.1f} s", ""))
    say(f"worlds: unsafe {t_wu:.1f} s, free {t_wf:.1f} s")

    # -- the pocket ------------------------------------------------------------------------
    t = time.perf_counter()
    Qp, Pp, attempts = pocket_configs(robot, w_free, grid, plo, phi, args.ik, args.seed)
    say(f"pocket: {len(Qp)} IK postures of {attempts} attempts, {time.perf_counter() - t:.1f} s")
    if len(Qp):
        free_f = w_free.check_many(Qp).free
        Qp, Pp = Qp[free_f], Pp[free_f]
        col_u = ~w_unsafe.check_many(Qp).free
        single = np.array([w_unsafe.check(q).status != "ok" for q in Qp])
        unk_tcp = grid.classify(Pp) == UNKNOWN
        rows.append(
            (
                f"pocket, tcp in the cavity, free with free ({len(Qp)} of {attempts} IK tries)",
                f"{100 * col_u.mean():.1f} % not free with unsafe "
                f"(check: {100 * single.mean():.1f} %)",
                "100 %",
            )
        )
        if unk_tcp.any():
            rows.append(
                (
                    f"  of those, tcp voxel unknown in the map ({int(unk_tcp.sum())})",
                    f"{100 * col_u[unk_tcp].mean():.1f} % not free with unsafe",
                    "100 %",
                )
            )

    # -- observed free space and check_many timing -----------------------------------------
    Q = random_configs(robot, args.random, args.seed + 1)
    t_f, rep_f = _median_time(lambda: w_free.check_many(Q), args.repeats)
    t_u, rep_u = _median_time(lambda: w_unsafe.check_many(Q), args.repeats)
    free_f = rep_f.free
    # observed free space: random configurations with the arm low, free with free and every
    # leaf sphere in known-free voxels
    Ql = random_configs(robot, args.low, args.seed + 2, low=True)
    col_l_u = ~w_unsafe.check_many(Ql).free
    fl = w_free.check_many(Ql).free
    t = time.perf_counter()
    touch = np.zeros(len(Ql), bool)
    touch[fl] = in_known_free(w_free, grid, Ql[fl])
    known = np.zeros(len(Ql), bool)
    known[touch] = in_known_free(w_free, grid, Ql[touch], pad_m=w_free.margin_m)
    say(f"known-free test of {int(fl.sum())} configurations: {time.perf_counter() - t:.1f} s")
    if touch.any():
        rows.append(
            (
                f"observed free, touching ({int(touch.sum())} of {len(Ql)} arm-low random: free "
                "with free, every leaf sphere in FREE voxels)",
                f"{100 * col_l_u[touch].mean():.1f} % not free with unsafe (free: 0 %)",
                "<= 5 %",
            )
        )
    Qk = Ql[known]
    extra_known = float("nan")
    if len(Qk):
        tk_f, _rk_f = _median_time(lambda: w_free.check_many(Qk), args.repeats)
        tk_u, rk_u = _median_time(lambda: w_unsafe.check_many(Qk), args.repeats)
        extra_known = float((~rk_u.free).mean())
    extra_all = float((~rep_u.free)[free_f].mean()) if free_f.any() else float("nan")
    rows.append(
        (
            f"observed free, clear by the margin ({len(Qk)}: every leaf sphere grown by "
            f"{w_free.margin_m} m in FREE voxels)",
            f"{100 * extra_known:.1f} % not free with unsafe (free: 0 %)",
            "<= 5 %",
        )
    )
    rows.append(
        (
            f"every config free with free ({int(free_f.sum())} of {len(Q)} random, arm anywhere)",
            f"{100 * extra_all:.1f} % not free with unsafe",
            "",
        )
    )
    rows.append(
        (
            f"check_many per configuration ({len(Q)} random)",
            f"unsafe {1e6 * t_u / len(Q):.0f} us, free {1e6 * t_f / len(Q):.0f} us "
            f"({t_u / t_f:.2f}x)",
            "<= 1.5x",
        )
    )
    if len(Qk):
        rows.append(
            (
                f"check_many per configuration ({len(Qk)} observed-free configs)",
                f"unsafe {1e6 * tk_u / len(Qk):.0f} us, free {1e6 * tk_f / len(Qk):.0f} us "
                f"({tk_u / tk_f:.2f}x)",
                "<= 1.5x",
            )
        )
    sound = not np.any(rep_u.free & ~rep_f.free)
    rows.append(("free with unsafe => free with free (every random config)", str(sound), "True"))

    # -- the real pump room ----------------------------------------------------------------
    real = Path(args.real)
    if real.is_file():
        rs = real_scan(real, grid.resolution_m)
        lo, hi = rs["bbox"]
        fr = rs["fractions"]
        rows.append(
            (
                f"{real.name}: map build, {rs['points']:,} points, {rs['stations']} stations",
                f"{rs['build_s']:.1f} s (insert {rs['insert_s']:.1f} s)",
                "",
            )
        )
        rows.append(
            (
                f"{real.name}: bounding box {np.round(hi - lo, 2).tolist()} m",
                f"unknown {100 * fr['unknown']:.1f} %, free {100 * fr['free']:.1f} %, "
                f"occupied {100 * fr['occupied']:.1f} %",
                "",
            )
        )
    else:
        say(f"{real}: not found, skipped")

    w = max(len(r[0]) for r in rows)
    v = max(len(r[1]) for r in rows)
    print()
    print(f"{'figure':<{w}}  {'measured (median)':<{v}}  target")
    for a, b, c in rows:
        print(f"{a:<{w}}  {b:<{v}}  {c}")
    print(f"\nload average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
