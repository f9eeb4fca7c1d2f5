"""The worker-side world cache of a sweep.

Drake objects (the MultibodyPlant, the collision world) are never pickled: a task carries the
variant's activity as YAML text and the *key* of its environment, and the process that runs
it builds the world once per key and keeps it (:func:`world_for`). The key is the
environment's content: the SHA-256 of every environment file and of the robot file, each
entry's placement (unit, level_floor, transform, crop) and name, the margin, the unknown-space
mode and the start posture (the world holds the start's space as known free). Two activities
with the same key get the same world; a changed file (or a perturbed transform) gets a new one.

The cache lives in the worker process (a module global: one per Dask worker process, or the
sweep's own process under ``--scheduler none``) and holds the last :data:`MAX_WORLDS` worlds.
:func:`stats` counts the builds, for the tests and the benchmark.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from collections import OrderedDict
from pathlib import Path

#: Worlds kept per worker process (each holds a distance field: tens to hundreds of MB).
MAX_WORLDS = 2

_WORLDS: OrderedDict = OrderedDict()
_LOCK = threading.Lock()
_KEY_LOCKS: dict[str, threading.Lock] = {}
_BUILDS: list[dict] = []
_HASHES: dict[tuple, str] = {}


def file_hash(path) -> str:
    """SHA-256 (hex) of a file's bytes, memoised by (path, size, mtime)."""
    p = Path(path).resolve()
    st = p.stat()
    k = (str(p), st.st_size, st.st_mtime_ns)
    if k not in _HASHES:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _HASHES[k] = h.hexdigest()
    return _HASHES[k]


def world_key(activity, known_free: bool = True) -> str:
    """The content key (hex) of ``activity``'s world (see the module docstring);
    ``known_free=False``: the world without the start's known-free space (the start map of
    ``flexdrake place --step start``), whose key leaves the start out."""
    envs = []
    for i, e in enumerate(activity.environment):
        p = activity.resolve(e.file, f"environment[{i}].file")
        envs.append(
            {
                "sha256": file_hash(p),
                "suffix": p.suffix.lower(),
                "name": e.name or p.stem,
                "unit": e.unit,
                "level_floor": bool(e.level_floor),
                "transform": [round(float(v), 12) for v in e.transform],
                "crop": [float(v) for v in e.crop],
            }
        )
    robot = file_hash(activity.resolve(activity.robot, "robot")) if activity.robot else ""
    st = activity.start
    data = {
        "environment": envs,
        "robot": robot,
        "margin_m": float(activity.margin_m),
        "unknown": activity.unknown,
        "start": [
            [st.base.x_m, st.base.y_m, st.base.yaw_deg],
            sorted(st.posture_deg.items()),
            sorted(st.posture_m.items()),
        ]
        if known_free
        else "no known-free start",
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


def world_for(key: str, activity, known_free: bool = True):
    """(robot, environment, world, built, build_s) for ``key``: the cached world, or one
    built now from ``activity`` (whose world has that key). ``built`` says whether this call
    built it. Thread-safe: two tasks of one key never build it twice."""
    from flexdrake.planning import load_world

    with _LOCK:
        if key in _WORLDS:
            _WORLDS.move_to_end(key)
            return (*_WORLDS[key], False, 0.0)
        lock = _KEY_LOCKS.setdefault(key, threading.Lock())
    with lock:
        with _LOCK:
            if key in _WORLDS:
                return (*_WORLDS[key], False, 0.0)
        t0 = time.perf_counter()
        out = load_world(activity, cache=False) if known_free else _world_unseeded(activity)
        dt = time.perf_counter() - t0
        with _LOCK:
            _WORLDS[key] = out
            while len(_WORLDS) > MAX_WORLDS:
                _WORLDS.popitem(last=False)
            _BUILDS.append({"key": key, "pid": os.getpid(), "build_s": dt})
    return (*out, True, dt)


def _world_unseeded(activity):
    """(robot, environment, world) as :func:`flexdrake.planning.load_world` builds them, but
    without declaring the start pose's space known free."""
    from flexdrake.environment import Environment
    from flexdrake.planning.loading import _add_entry, load_spec_of
    from flexdrake.robot import build
    from flexdrake.world import build_world

    robot = build(load_spec_of(activity))
    env = Environment()
    for i, entry in enumerate(activity.environment):
        _add_entry(env, activity, i, entry)
    world = build_world(robot, env, margin_m=activity.margin_m, unknown=activity.unknown or None)
    return robot, env, world


def world_lock(key: str) -> threading.Lock:
    """The lock a task holds while it plans in the world of ``key``: a World is used by one
    thread at a time (a worker started with several threads then plans one task at a time
    per world; start workers with ``--nthreads 1``)."""
    with _LOCK:
        return _KEY_LOCKS.setdefault("plan:" + key, threading.Lock())


def stats() -> dict:
    """{pid, builds: [{key, pid, build_s}], worlds: cached keys} of this process."""
    with _LOCK:
        return {"pid": os.getpid(), "builds": list(_BUILDS), "worlds": list(_WORLDS)}


def clear() -> None:
    """Forget every world and build (tests)."""
    with _LOCK:
        _WORLDS.clear()
        _BUILDS.clear()
