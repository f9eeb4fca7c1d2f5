"""CPM speed: 10^4 activities in <= 1 s (issue 13), with a peer beside it.

Rows (medians of --repeat runs; timings are noisy on a shared 2-core machine):
- all relation types with lags: flexdrake.schedule.cpm (forward + backward pass, floats,
  critical path, networkx topological sort included) vs the test's independent longest paths
  (numpy Bellman-Ford on the event graph; forward only, the finish and early dates);
- FS only: flexdrake vs networkx.dag_longest_path_length on the same network (finish only);
- the JVM start and an XER read of the network through MPXJ (once per process).

With ``--mpxj N``: instead, the dates of N random 25-activity networks on two calendars
(tests/test_schedule_p6.py) against MPXJ's PrimaveraScheduler, per set of relation types:
dates that differ (as the same working instant of the activity's calendar), and how many of
those lie at or downstream of an activity whose MPXJ early dates break a relationship on the
wall clock or its duration (early dates; the reason the test asserts).

Run: PYTHONPATH=$PWD python benchmarks/schedule.py [--n 10000] [--repeat 5] [--mpxj 30]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def median_time(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--mpxj", type=int, default=0, help="networks to compare with MPXJ")
    args = ap.parse_args()
    if args.mpxj:
        return mpxj_agreement(args.mpxj)

    import networkx as nx
    from test_schedule_cpm import longest_path_reference, random_schedule

    from flexdrake.schedule.critical import cpm

    rows = []
    s = random_schedule(args.n, 42)
    nrel = sum(len(a.preds) for a in s.activities.values())
    t_ours, r = median_time(lambda: cpm(s), args.repeat)
    t_ref, ref = median_time(lambda: longest_path_reference(s), max(1, args.repeat // 2))
    rows.append(("all types + lags", t_ours, "numpy Bellman-Ford", t_ref,
                 abs(r.project_finish_h - ref[-1]) < 1e-6))  # fmt: skip

    fs = random_schedule(args.n, 43)
    for a in fs.activities.values():
        for rel in a.preds:
            rel.type, rel.lag_h = "FS", abs(rel.lag_h)

    def nx_peer():
        g = nx.DiGraph()
        for a in fs.activities.values():
            g.add_edge(("s", a.id), ("f", a.id), weight=a.duration_h)
            for rel in a.preds:
                g.add_edge(("f", rel.pred), ("s", a.id), weight=rel.lag_h)
        return nx.dag_longest_path_length(g, weight="weight")

    t_ours2, r2 = median_time(lambda: cpm(fs), args.repeat)
    t_nx, fin = median_time(nx_peer, args.repeat)
    rows.append(("FS only", t_ours2, "networkx dag_longest_path", t_nx,
                 abs(r2.project_finish_h - fin) < 1e-6))  # fmt: skip

    print(f"CPM on {args.n} activities, {nrel} relationships (medians of {args.repeat})")
    print(
        f"{'network':<18} {'flexdrake s':>12}  {'peer':<26} {'peer s':>8}  same finish  goal <= 1 s"
    )
    for name, a, peer, b, same in rows:
        print(f"{name:<18} {a:12.3f}  {peer:<26} {b:8.3f}  {same!s:<11}  {a <= 1.0}")

    import tempfile

    from flexdrake.schedule.io import load_schedule, save_schedule

    small = random_schedule(1000, 44)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        from flexdrake.schedule.mpxj_bridge import start_jvm

        start_jvm()
        t_jvm = time.perf_counter() - t
        p = Path(tmp) / "b.xer"
        save_schedule(p, small)
        t_read, x = median_time(lambda: load_schedule(p), 3)
    print(f"JVM start (once per process): {t_jvm:.2f} s; XER read of 1000 activities via MPXJ: "
          f"{t_read:.2f} s (median of 3); {len(x)} activities")  # fmt: skip
    return 0


def mpxj_agreement(networks: int) -> int:
    import tempfile

    import networkx as nx
    from test_schedule_p6 import _broken, _network, _slot_dates

    from flexdrake.schedule.io import load_schedule, save_schedule
    from flexdrake.schedule.mpxj_bridge import read_project, start_jvm

    start_jvm()
    from java.time import LocalDateTime  # type: ignore[import-not-found]
    from org.mpxj.cpm import PrimaveraScheduler  # type: ignore[import-not-found]

    print(f"dates against MPXJ's PrimaveraScheduler, {networks} networks x 100 dates")
    print(f"{'relations':<14} {'lags':<6} {'differ':>6} {'early':>6} {'early, MPXJ breaks':>19}")
    for types in (("FS", "SS"), ("FS", "SS", "FF"), ("FS", "SS", "FF", "SF")):
        for negative in (False, True):
            differ = early = explained = 0
            for seed in range(networks):
                with tempfile.TemporaryDirectory() as tmp:
                    path = Path(tmp) / "n.xer"
                    save_schedule(path, _network(seed, types, negative))
                    x = load_schedule(path)
                    project = read_project(path)
                PrimaveraScheduler().schedule(project, LocalDateTime.of(2027, 1, 4, 8, 0))
                theirs, mine, cal, g = _slot_dates(x, project)
                bad = _broken(x, theirs, cal, True)
                for k in x.activities:
                    for n in ("es", "ef", "ls", "lf"):
                        a, b = mine[k][n], theirs[k][n]
                        if a == b or cal[k].count[a] == cal[k].count[b]:
                            continue
                        differ += 1
                        if n in ("es", "ef"):
                            early += 1
                            explained += any(bad[u] for u in nx.ancestors(g, k) | {k})
            lags = "+/-" if negative else ">= 0"
            print(f"{'/'.join(types):<14} {lags:<6} {differ:>6} {early:>6} {explained:>19}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
