"""The sweep engine: independent tasks on Dask's distributed scheduler.

A task is a plain dict (``id``, the variant's activity as YAML text, ``source``, ``seed``,
``key`` of its world, ``compare``, ``kind``), so nothing of Drake is pickled. On the worker,
:func:`run_task` takes the world of ``key`` from the worker-side cache
(:mod:`flexdrake.sweep.cache`, built once per environment per worker process), plans (and
compares) the activity exactly as ``flexdrake plan`` does, and returns one row. A task never
raises: bad input is ``invalid``, a start posture in collision ``colliding``, anything else
``failed``, each with its reason; the sweep goes on.

Schedulers (:func:`run_tasks`):

* ``local`` (default): a ``LocalCluster`` of worker processes on this machine, one per core,
  one thread each;
* ``tcp://HOST:PORT``: an existing cluster (``dask scheduler``; ``dask worker ADDRESS
  --nthreads 1`` on each machine, with flexdrake importable and the activity's files at the
  same paths);
* ``none``: in this process, one task after the other (debugging).

A worker that dies takes its running task with it; Dask's scheduler gives the task to another
worker (up to ``distributed.scheduler.allowed-failures`` times), and tasks that raise are
retried ``retries`` times. Each result is handed to ``on_result`` as it arrives (the sweep
writes it at once), in the order of completion.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from collections.abc import Callable, Iterable

#: Dask retries of a task that raised (a task returns its failure as a row: this is for
#: errors outside it, e.g. a result that cannot be sent).
RETRIES = 2


def run_task(task: dict) -> dict:
    """Run one task on this process (a Dask worker, or the sweep itself); returns its row:
    variant, status, reason, optimal_s, manual_s, plan_status, min_clearance_m,
    planning_time_s, duration of each step (steps_s), the worker, whether this task built
    the world (world_built, world_build_s) and its own time (task_s, t_start, t_end: epoch
    seconds)."""
    t_start, t0 = time.time(), time.perf_counter()
    row = {
        "variant": task["id"],
        "status": "failed",
        "reason": "",
        "optimal_s": None,
        "manual_s": None,
        "plan_status": None,
        "min_clearance_m": None,
        "planning_time_s": None,
        "steps_s": None,
        "seed": task.get("seed"),
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "world_built": False,
        "world_build_s": 0.0,
    }
    try:
        _plan_task(task, row)
    except Exception as exc:  # a variant's failure never stops the sweep
        from flexdrake.errors import FlexdrakeError

        msg = " ".join(str(exc).split())
        if isinstance(exc, FlexdrakeError):
            row["status"] = "colliding" if "in collision" in msg else "invalid"
            row["reason"] = msg
        else:
            row["status"] = "failed"
            row["reason"] = f"{type(exc).__name__}: {msg}"
    _log_plan(task, row)
    row["t_start"] = t_start
    row["t_end"] = time.time()
    row["task_s"] = time.perf_counter() - t0
    return row


def _log_plan(task: dict, row: dict) -> None:
    """Append ``variant pid status`` to $FLEXDRAKE_SWEEP_PLAN_LOG when it is set: an audit
    of every plan a worker made (the resume test counts them)."""
    path = os.environ.get("FLEXDRAKE_SWEEP_PLAN_LOG")
    if path:
        with open(path, "a") as f:
            f.write(f"{task['id']} {os.getpid()} {row['status']}\n")


def activity_of(task: dict):
    """The task's activity, read from its YAML text as ``Activity.load`` reads a file."""
    from flexdrake.config import load_typed
    from flexdrake.planning import Activity

    act = load_typed(Activity, data=task["yaml"])
    act.source = task.get("source", "")
    act.validate()
    return act


def _plan_task(task: dict, row: dict) -> None:
    from flexdrake.sweep import cache

    act = activity_of(task)
    kind = task.get("kind", "plan")
    known_free = kind != "start"  # the start map asks where the start would be free
    _robot, _env, world, built, build_s = cache.world_for(task["key"], act, known_free)
    row["world_built"], row["world_build_s"] = built, build_s
    with cache.world_lock(task["key"]):
        if kind == "start":
            from flexdrake.sweep.starts import check_starts

            row.update(check_starts(world, act, task["poses"]))
            return
        if task.get("compare"):
            from flexdrake.compare import compare
            from flexdrake.planning import PlannerConfig

            c = compare(act, world=world, planner_config=PlannerConfig(seed=task["seed"]))
            p = getattr(c, "plan", None)
            plan_status = str(c.plan_status or c.status)
            row.update(
                status=str(c.status.value if hasattr(c.status, "value") else c.status),
                reason=" ".join(str(c.reason).split()),
                optimal_s=float(c.optimal_s) if plan_status == "ok" else None,
                manual_s=float(c.manual_s) if c.manual_s else None,
                plan_status=plan_status,
                manual_status=str(c.manual_status or ""),
            )
        else:
            from flexdrake.planning import plan

            p = plan(act, world, seed=task["seed"], progress=False)
            row.update(
                status=p.status.value,
                reason=" ".join(p.reason.split()),
                optimal_s=float(p.duration_s) if p.ok else None,
                plan_status=p.status.value,
            )
        if p is not None:
            mc = float(p.min_clearance_m)
            row["min_clearance_m"] = mc if mc != float("inf") else None
            row["planning_time_s"] = float(p.planning_time_s)
            row["steps_s"] = {s.name: float(s.duration_s) for s in p.steps}
            row["planners"] = {s.name: s.planner for s in p.steps}


def _progress(total: int, desc: str):
    from flexdrake import progress

    return progress.bar(total=total, desc=desc, unit="variant")


def run_tasks(
    tasks: list[dict],
    on_result: Callable[[dict], None],
    *,
    scheduler: str = "local",
    workers: int | None = None,
    desc: str = "sweep",
    retries: int = RETRIES,
    session: Session | None = None,
) -> dict:
    """Run ``tasks`` and call ``on_result(row)`` for each as it finishes. Returns
    {scheduler, workers, wall_s, cluster_s (time to start or reach the cluster)}.

    scheduler : ``local`` | ``none`` | a Dask scheduler address (``tcp://HOST:PORT``)
    workers : worker processes of the local cluster (default: one per core)
    session : an open :class:`Session` to use (its cluster stays up), instead of a new one
    """
    if session is not None:
        return session.run(tasks, on_result, desc=desc, retries=retries)
    with Session(scheduler, workers) as s:
        info = s.run(tasks, on_result, desc=desc, retries=retries)
    return info


class Session:
    """An open engine: a Dask client on a new LocalCluster (closed on exit), on the cluster
    at an address, or nothing (``none``: tasks run in this process). Several runs share its
    workers and so their cached worlds."""

    def __init__(self, scheduler: str = "local", workers: int | None = None):
        self.scheduler, self.workers = scheduler, workers
        self.cluster = self.client = None
        self.cluster_s = 0.0

    def __enter__(self) -> Session:
        t0 = time.perf_counter()
        if self.scheduler != "none":
            self.client = self._connect()
        self.cluster_s = time.perf_counter() - t0
        return self

    def run(self, tasks, on_result, *, desc="sweep", retries=RETRIES) -> dict:
        t0 = time.perf_counter()
        bar = _progress(len(tasks), desc)
        info: dict = {"scheduler": self.scheduler, "cluster_s": self.cluster_s}
        try:
            if self.client is None:
                info["workers"] = 1
                for t in tasks:
                    on_result(run_task(t))
                    bar.update(1)
            else:
                info["workers"] = len(self.client.scheduler_info(n_workers=-1)["workers"])
                _run_dask(self.client, tasks, on_result, bar, retries)
        finally:
            bar.close()
        info["wall_s"] = time.perf_counter() - t0
        return info

    def _connect(self):
        import logging

        from distributed import Client, LocalCluster

        from flexdrake.errors import InputError

        if self.scheduler == "local":
            n = self.workers or os.cpu_count() or 1
            self.cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                memory_limit=0,  # a world is large; the nanny must not kill a worker for it
                silence_logs=logging.ERROR,
            )
            return Client(self.cluster)
        if "://" not in self.scheduler:
            raise InputError(
                f"--scheduler {self.scheduler!r}: expected local, none or a Dask "
                "scheduler address such as tcp://127.0.0.1:8786"
            )
        try:
            client = Client(self.scheduler, timeout="20s")
        except OSError as exc:
            raise InputError(
                f"--scheduler {self.scheduler}: cannot reach a Dask scheduler ({exc})"
            ) from None
        client.wait_for_workers(1, timeout=60)
        return client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False


def _run_dask(client, tasks, on_result, bar, retries: int) -> None:
    import uuid

    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = {
        client.submit(
            run_task, t, key=f"flexdrake-{token}-{t['id']}", retries=retries, pure=False
        ): t
        for t in tasks
    }
    for fut in as_completed(futures):
        t = futures[fut]
        try:
            row = fut.result()
        except Exception as exc:  # e.g. KilledWorker: the task killed every worker it had
            row = {
                "variant": t["id"],
                "status": "failed",
                "reason": f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                "seed": t.get("seed"),
                "engine_error": True,  # not the variant's verdict: --resume runs it again
            }
        on_result(row)
        bar.update(1)
        fut.release()


def worker_pids(client) -> dict[str, int]:
    """{worker address: pid} of the cluster's workers."""
    return client.run(os.getpid)


def cache_stats(client=None) -> list[dict]:
    """:func:`flexdrake.sweep.cache.stats` of every worker (or of this process)."""
    from flexdrake.sweep import cache

    if client is None:
        return [cache.stats()]
    return list(client.run(cache.stats).values())


def chunks(items: Iterable, n: int) -> list[list]:
    """``items`` in lists of at most ``n``."""
    items = list(items)
    return [items[i : i + n] for i in range(0, len(items), max(1, n))]


def stderr_note(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
