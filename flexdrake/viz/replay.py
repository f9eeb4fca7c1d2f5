"""Self-contained Meshcat replays of a trajectory: :func:`write_replay_html`.

One HTML file (Drake's ``Meshcat.StaticHtml()``) that opens offline in any browser: the room
decimated to the mobile preset's display budget, the robot (drawn from the robot's own
SceneGraph) animated at real time with Meshcat's animation controls, the crawler's locus as
blue points on the floor, the tcp's locus as a line, the contact intervals (the bodies
involved turn red, a red marker at the contact point), the held object moving with the
gripper, an optional translucent ghost (a second trajectory, e.g. the manual run beside the
optimal plan), named camera presets, a text overlay (time, step, clearance) and the cut-away
view that shows the robot inside a closed room (:mod:`flexdrake.viz.cutaway`).
"""

from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError
from flexdrake.viz import cutaway, scene
from flexdrake.viz.keyframes import change_frames, keep_frames, quaternions
from flexdrake.viz.overlay import inject, overlay_html

FPS = 30
GHOST_ALPHA = 0.3


@dataclass
class ReplayInfo:
    """What :func:`write_replay_html` wrote. Usable as a path (``os.fspath``)."""

    path: Path
    size_bytes: int
    frames: int
    keyframes: int
    duration_s: float
    room_faces: int
    write_time_s: float
    contacts: int = 0
    notes: list[str] = field(default_factory=list)

    def __fspath__(self) -> str:
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)

    def to_dict(self) -> dict:
        return {
            "path": str(self.path),
            "size_bytes": self.size_bytes,
            "frames": self.frames,
            "keyframes": self.keyframes,
            "duration_s": self.duration_s,
            "room_faces": self.room_faces,
            "write_time_s": self.write_time_s,
            "contacts": self.contacts,
        }


def _as_dict(result) -> dict:
    if result is None:
        return {}
    if isinstance(result, dict):
        return result
    if hasattr(result, "to_dict"):
        return result.to_dict()
    raise InputError(f"replay: result must be a dict or a Result, got {type(result).__name__}")


def _check_traj(robot, t, Q, name: str):
    t = np.asarray(t, float).reshape(-1)
    Q = np.asarray(Q, float)
    if Q.ndim != 2 or Q.shape != (len(t), robot.nq):
        raise InputError(
            f"{name}: expected Q of shape ({len(t)}, {robot.nq}) for t of {len(t)} samples "
            f"(positions {robot.position_names}), got {Q.shape}"
        )
    if len(t) == 0:
        raise InputError(f"{name}: the trajectory is empty")
    if not (np.isfinite(t).all() and np.isfinite(Q).all()):
        raise InputError(f"{name}: the trajectory holds NaN or inf")
    if np.any(np.diff(t) < 0):
        raise InputError(f"{name}: the times must not decrease")
    return t, Q


def _resample(t, Q, times):
    """Q (m, nq) at ``times`` (k,) by linear interpolation, held at the ends."""
    return np.stack([np.interp(times, t, Q[:, j]) for j in range(Q.shape[1])], axis=1)


def _moving_frames(times: np.ndarray, tracks) -> np.ndarray:
    """Indices (k,) of the frames at ``times`` (n,) whose poses are computed: those within a
    frame of a step where a trajectory of ``tracks`` [(t (m,), Q (m, nq))] moves, and the
    first and last. A frame left out lies inside a stretch where every track stands still,
    as do its neighbours, so its pose is the one at both ends of its gap: the poses' memory
    and work scale with the time moved, not with a long wait."""
    n = len(times)
    keep = [np.array([0, n - 1])]
    for t, Q in tracks:
        moving = np.flatnonzero(np.any(Q[1:] != Q[:-1], axis=1))
        if not len(moving):
            continue
        lo = np.maximum(np.searchsorted(times, t[moving], "left") - 2, 0)
        hi = np.minimum(np.searchsorted(times, t[moving + 1], "right") + 1, n)
        # merge the ranges [lo, hi) of the moving steps, then list their frames
        order = np.argsort(lo, kind="stable")
        lo, hi = lo[order], np.maximum.accumulate(hi[order])
        start = np.r_[True, lo[1:] > hi[:-1]]
        ends = np.r_[np.flatnonzero(start)[1:] - 1, len(lo) - 1]
        for a, b in zip(lo[start], hi[ends], strict=True):
            keep.append(np.arange(a, b))
    return np.unique(np.concatenate(keep))


def _body_matches(body: str, parts) -> bool:
    for p in parts:
        words = re.split(r"[:/, ]+", str(p))
        if body == str(p) or body in words:
            return True
    return False


def _contacts(contacts, result: dict) -> list[dict]:
    raw = contacts if contacts is not None else result.get("contacts") or []
    out = []
    for k, c in enumerate(raw):
        c = _as_dict(c) if not isinstance(c, dict) else c
        try:
            t0 = float(c["t_start_s"])
            t1 = float(c["t_end_s"]) if c.get("t_end_s") is not None else t0
        except (KeyError, TypeError, ValueError):
            raise InputError(
                f"replay: contact {k} needs t_start_s (and t_end_s), got {c}"
            ) from None
        parts = c.get("parts") or [x for x in (c.get("link"), c.get("other")) if x]
        if isinstance(parts, str):
            parts = [parts]
        p = c.get("p_W", c.get("point_W"))
        pts = np.zeros((0, 3)) if p is None else np.asarray(p, float).reshape(-1, 3)
        out.append({"t_start_s": t0, "t_end_s": max(t1, t0), "parts": list(parts), "p_W": pts})
    return out


def _steps(result: dict) -> list[dict]:
    """The overlay's steps: a plan's ``steps``, else a manual run's ``operations``."""
    steps = result.get("steps") or []
    if not steps and isinstance(result.get("operations"), list):
        from flexdrake.viz.sources import operation_steps

        steps = operation_steps(result["operations"])
    out = []
    for k, s in enumerate(steps):
        if s.get("t_start_s") is None or s.get("t_end_s") is None:
            continue
        out.append(
            {
                "index": k,
                "name": str(s.get("name", f"step {k + 1}")),
                "kind": str(s.get("kind", "")),
                "t_start_s": float(s["t_start_s"]),
                "t_end_s": float(s["t_end_s"]),
                "min_clearance_m": s.get("min_clearance_m"),
            }
        )
    return out


def _held_shape(h: dict):
    from pydrake.geometry import Cylinder, Mesh

    if h.get("mesh"):
        return Mesh(str(h["mesh"]), float(h.get("scale", 1.0)))
    r, height = h.get("radius_m"), h.get("height_m")
    if r is None or height is None:
        raise InputError(f"replay: a held object needs radius_m and height_m, or mesh; got {h}")
    return Cylinder(float(r), float(height))


def _cameras(points: np.ndarray) -> dict:
    lo, hi = points.min(axis=0), points.max(axis=0)
    c = 0.5 * (lo + hi)
    c[2] = max(0.3, 0.5 * hi[2])
    r = max(2.0, 0.6 * float(np.linalg.norm(hi - lo)) + 1.5)
    P = {
        "iso": c + r * np.array([0.75, -0.75, 0.65]),
        "top": c + np.array([0.0, -0.01, 1.6 * r]),
        "front": c + np.array([0.0, -1.3 * r, 0.25 * r]),
        "side": c + np.array([1.3 * r, 0.0, 0.25 * r]),
    }
    return {k: {"position": v.tolist(), "target": c.tolist()} for k, v in P.items()}


class _Anim:
    """A MeshcatAnimation fed with keyframes; counts them."""

    def __init__(self, fps: int):
        from pydrake.geometry import MeshcatAnimation

        self.a = MeshcatAnimation(fps)
        self.a.set_autoplay(True)
        self.n = 0

    def poses(self, path: str, X: np.ndarray, frames: np.ndarray | None = None):
        """Keyframes of X (m, 4, 4) at ``frames`` (m,) (default 0..m-1), reduced."""
        from pydrake.common.eigen_geometry import Quaternion
        from pydrake.math import RigidTransform

        frames = np.arange(len(X)) if frames is None else np.asarray(frames)
        P = X[:, :3, 3]
        Qn = quaternions(X[:, :3, :3])
        # each run of consecutive frames on its own (a gap in ``frames`` is a still stretch:
        # the same pose at both of its ends, which three.js then holds)
        cuts = np.flatnonzero(np.diff(frames) > 1) + 1
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(frames)], strict=True):
            for k in keep_frames(P[a:b], Qn[a:b]) + a:
                q = Qn[k] / np.linalg.norm(Qn[k])
                self.a.SetTransform(int(frames[k]), path, RigidTransform(Quaternion(q), P[k]))
                self.n += 1

    def visible(self, path: str, on: np.ndarray):
        for k in change_frames(on):
            self.a.SetProperty(int(k), path, "visible", bool(on[k]))
            self.n += 1


def write_replay_html(
    path,
    *,
    robot,
    environment,
    t,
    Q,
    result=None,
    held=None,
    contacts=None,
    ghost=None,
    title: str = "",
    clearance=None,
    fps: int = FPS,
    max_faces: int = scene.DISPLAY_FACES,
    unknown=None,
    cut_away: bool = True,
) -> ReplayInfo:
    """Write a self-contained Meshcat replay of the trajectory (t, Q) to ``path`` (atomic).

    robot : :class:`flexdrake.robot.Robot` (its own plant and SceneGraph draw the robot)
    environment : :class:`flexdrake.environment.Environment`, a World's ``parts`` or None
    t : (m,) float, s, non-decreasing; Q : (m, nq) float, SI, in ``robot.position_names`` order
    result : plan.json / manual.json dict (or a Result): ``steps`` (name, kind, t_start_s,
        t_end_s, min_clearance_m) for the overlay, ``contacts`` when ``contacts`` is None
    held : list of {t_start_s, t_end_s, radius_m, height_m, offset_m} (a cylinder along the
        tcp's z, its centre offset_m from the tcp, default height / 2) or {.., mesh: file,
        X_TH: 4x4}; shown moving with the gripper. None: from the result's grip steps that
        carry ``hold`` (held from the end of that step to the end of the next grip)
    contacts : list of {t_start_s, t_end_s, parts: [body or "body:other" names], p_W: (3,) or
        (k, 3)}: those bodies turn red in the interval, with a red marker at p_W
    ghost : {t, Q, label} (or (t, Q)): a second, translucent robot in the same scene
    clearance : (m,) float, m, the clearance at each sample (shown in the overlay)
    fps : animation frames per second (real time)
    max_faces : display budget of the room (faces; the mobile preset's 10^5 by default)
    unknown : a :class:`flexdrake.occupancy.map.VoxelGrid`: its unknown space next to known
        free space drawn as translucent violet boxes (:mod:`flexdrake.viz.unknown`)
    cut_away : open with the cut-away view on (:mod:`flexdrake.viz.cutaway`: the ceiling and
        the room between the camera and the robot hidden, so that the robot is seen inside a
        closed room); the overlay's button (key C) switches it in the browser either way
    """
    from pydrake.geometry import Meshcat, Rgba

    from flexdrake.config import write_atomic

    t_wall = time.perf_counter()
    t, Q = _check_traj(robot, t, Q, "replay")
    res = _as_dict(result)
    g_t = g_Q = None
    g_label, g_res = "ghost", {}
    if ghost is not None:
        if isinstance(ghost, dict):
            g_t, g_Q, g_label = ghost["t"], ghost["Q"], str(ghost.get("label") or "ghost")
            g_res = {"steps": ghost.get("steps") or [], "contacts": ghost.get("contacts") or []}
        else:
            g_t, g_Q = ghost
        g_t, g_Q = _check_traj(robot, g_t, g_Q, "replay ghost")
    t0 = float(t[0])
    t_end = float(max(t[-1], g_t[-1] if g_t is not None else t[-1]))
    n_frames = math.floor((t_end - t0) * fps + 1e-9) + 1
    times = t0 + np.arange(n_frames) / fps
    if times[-1] < t_end - 1e-9:
        times = np.r_[times, t_end]  # the last keyframe lands on the end (fraction of a frame)
    frames = _moving_frames(times, [(t, Q)] + ([(g_t, g_Q)] if g_t is not None else []))
    Qf = _resample(t, Q, times[frames])

    meshcat = Meshcat()
    meshcat.Delete()
    meshcat.SetProperty("/Grid", "visible", False)
    room_faces = scene.set_room(meshcat, environment, "/room", max_faces)
    if unknown is not None:
        from flexdrake.viz.unknown import set_unknown

        set_unknown(meshcat, unknown)

    bodies = scene.robot_bodies(robot)
    scene.set_robot(meshcat, bodies, "/robot")
    anim = _Anim(fps)
    X = scene.body_poses(robot, bodies, Qf)
    for j, b in enumerate(bodies):
        anim.poses(f"/robot/{b.name}", X[:, j])

    # loci: the crawler on the floor (blue points), the tcp (a line)
    ix, iy = robot.index("crawler_x"), robot.index("crawler_y")
    step = max(1, len(t) // 4000)
    crawler = np.c_[Q[::step, ix], Q[::step, iy], np.full(len(Q[::step]), 0.01)]
    scene.set_points(meshcat, "/locus/crawler", crawler, scene.BLUE, 0.04)
    X_tcp = scene.tcp_poses(robot, Qf)
    scene.set_line(meshcat, "/locus/tcp", X_tcp[:, :3, 3], scene.TCP_RGBA, 2.0)

    legend = ["blue points: crawler locus", "green line: tcp locus", "red: contact"]
    X_all = [X]
    if g_t is not None:
        Qg = _resample(g_t, g_Q, times[frames])
        scene.set_robot(meshcat, bodies, "/ghost", alpha=GHOST_ALPHA)
        Xg = scene.body_poses(robot, bodies, Qg)
        X_all.append(Xg)
        for j, b in enumerate(bodies):
            anim.poses(f"/ghost/{b.name}", Xg[:, j])
        scene.set_line(meshcat, "/locus/ghost_tcp", scene.tcp_poses(robot, Qg)[:, :3, 3],
                       (1.0, 0.55, 0.0, 1.0), 2.0)  # fmt: skip
        legend.append(f"translucent robot, orange line: {g_label}")

    # contacts: red copies of the bodies involved, and markers, visible in their intervals
    cts = _contacts(contacts, res)
    tracks = [("/robot", "", cts)]
    if g_t is not None:
        tracks.append(("/ghost", g_label, _contacts(None, g_res)))
    n_contacts = 0
    overlay_contacts = []
    for prefix, label, track_cts in tracks:
        for c in track_cts:
            k = n_contacts
            n_contacts += 1
            on = (times >= c["t_start_s"] - 0.5 / fps) & (times <= c["t_end_s"] + 0.5 / fps)
            if not on.any():  # shorter than a frame: show it on the nearest frame
                on[int(np.argmin(np.abs(times - c["t_start_s"])))] = True
            for j, p in enumerate(c["p_W"]):
                mp = f"/contacts/{k}/marker{j}"
                scene.set_marker(meshcat, mp, p, 0.05, scene.RED)
                meshcat.SetProperty(mp, "visible", False)
                anim.visible(mp, on)
            for b in bodies:
                if _body_matches(b.name, c["parts"]):
                    hp = f"{prefix}/{b.name}/contact{k}"
                    scene.set_highlight(meshcat, b, hp, scene.RED)
                    anim.visible(hp, on)
            overlay_contacts.append(
                {
                    "t_start_s": c["t_start_s"],
                    "t_end_s": c["t_end_s"],
                    "parts": ([f"{label}:"] if label else []) + c["parts"],
                }
            )

    # held objects, attached to the tcp while held (default: grip steps with ``hold``)
    if held is None and res.get("steps"):
        from flexdrake.viz.sources import held_intervals

        held = held_intervals(list(res["steps"]), t_end)
    held_spans = []
    held_top = -np.inf
    for k, h in enumerate(held or []):
        h = dict(h)
        held_spans.append({"t_start_s": float(h["t_start_s"]), "t_end_s": float(h["t_end_s"])})
        hp = f"/held/{k}"
        meshcat.SetObject(f"{hp}/shape", _held_shape(h), Rgba(*scene.HELD_RGBA))
        meshcat.SetTransform(f"{hp}/shape", _X_TH(h))
        on = (times >= float(h["t_start_s"])) & (times <= float(h["t_end_s"]))
        meshcat.SetProperty(hp, "visible", False)
        anim.visible(hp, on)
        if on[frames].any():
            idx = np.flatnonzero(on[frames])
            anim.poses(hp, X_tcp[idx], frames[idx])
            held_top = max(held_top, _top(_held_shape(h), X_tcp[idx] @ _X_TH(h)))

    # cameras: around the loci (the room may be much larger than the work)
    pts = np.concatenate([X_tcp[:, :3, 3], crawler])
    cams = _cameras(pts)
    iso = cams["iso"]
    meshcat.SetCameraPose(np.array(iso["position"]), np.array(iso["target"]))
    meshcat.SetAnimation(anim.a)

    clear = None
    if clearance is not None:
        c = np.asarray(clearance, float).reshape(-1)
        if len(c) != len(t):
            raise InputError(f"replay: clearance has {len(c)} values for {len(t)} samples")
        ct = t0 + np.arange(int((t[-1] - t0) * 10) + 1) / 10.0
        vals = np.interp(ct, t, c)
        clear = {"t0": t0, "dt": 0.1, "values": [round(float(v), 5) for v in vals]}
    data = {
        "title": title or res.get("title", "") or "flexdrake replay",
        "t0": t0,
        "t_end": t_end,
        "steps": [{**s, "min_clearance_m": _finite(s["min_clearance_m"])} for s in _steps(res)],
        "contacts": overlay_contacts,
        "held": held_spans,
        "ghost_label": g_label if g_t is not None else "",
        "ghost_steps": [
            {**s, "min_clearance_m": _finite(s["min_clearance_m"])} for s in _steps(g_res)
        ],
        "clearance": clear,
        "cameras": cams,
        "legend": legend,
        "cutaway": (
            cutaway.settings(bodies, np.concatenate(X_all), held_top, on=cut_away)
            if room_faces or unknown is not None
            else None
        ),
    }
    html = inject(meshcat.StaticHtml(), overlay_html(data), data["title"])
    out = write_atomic(path, html)
    del meshcat
    return ReplayInfo(
        path=Path(out),
        size_bytes=os.path.getsize(out),
        frames=len(times),
        keyframes=anim.n,
        duration_s=t_end - t0,
        room_faces=room_faces,
        write_time_s=time.perf_counter() - t_wall,
        contacts=n_contacts,
    )


def _finite(v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _top(shape, X_WH: np.ndarray) -> float:
    """The highest z (m) of ``shape``'s bounding box at the poses X_WH (k, 4, 4)."""
    c = cutaway.shape_corners(shape)
    if c is None or not len(X_WH):
        return -np.inf
    z = X_WH[:, 2, :3] @ c.T + X_WH[:, 2, 3][:, None]
    return float(z.max())


def _X_TH(h: dict) -> np.ndarray:
    """The held object's pose in the tcp frame (4, 4): ``X_TH`` when given, else along the
    gripper axis (tcp +z) at ``offset_m`` (default: half the height, as the planner holds it;
    Drake's Cylinder is along its own z)."""
    if h.get("X_TH") is not None:
        X = np.asarray(h["X_TH"], float)
        if X.shape != (4, 4):
            raise InputError(f"replay: held X_TH must be 4x4, got {X.shape}")
        return X
    X = np.eye(4)
    offset = h.get("offset_m")
    if offset is None:
        offset = 0.5 * float(h.get("height_m") or 0.0)
    X[2, 3] = float(offset)
    return X
