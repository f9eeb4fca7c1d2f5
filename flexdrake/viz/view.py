"""``flexdrake view``: the replay of a plan, a manual run or a comparison (:func:`view`)."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

from flexdrake.errors import InputError, SpecError
from flexdrake.results import Result, Status
from flexdrake.viz.scene import DISPLAY_FACES


@dataclass
class ViewConfig:
    """Settings of :func:`view`.

    result : plan.json, manual.json or compare.json
    output : the HTML to write; empty: beside the result, ``<stem>.html``
    activity : the activity YAML (robot, room, held objects); empty: the result's
        ``activity`` key
    spec : robot spec YAML when there is no activity (empty: the default spec)
    environment : mesh / scan / GLB files shown instead of the activity's environment
    max_faces : display budget of the room (faces)
    fps : animation frames per second
    unknown : also draw the unknown space (no scanner saw it) next to known free space
    whole_room : open with the whole room shown (the cut-away view off); the replay's
        ``cut-away`` button (key C) switches it either way
    """

    result: str = ""
    output: str = ""
    activity: str = ""
    spec: str = ""
    environment: list[str] = field(default_factory=list)
    max_faces: int = DISPLAY_FACES
    fps: int = 30
    unknown: bool = False
    whole_room: bool = False

    def validate(self) -> None:
        if not self.result:
            raise SpecError("ViewConfig.result = '': expected a plan, manual or compare JSON")
        if self.max_faces < 100:
            raise SpecError(f"ViewConfig.max_faces = {self.max_faces}: expected >= 100 faces")
        if not (1 <= self.fps <= 120):
            raise SpecError(f"ViewConfig.fps = {self.fps}: expected 1..120 frames per second")


@dataclass
class ViewResult(Result):
    """What ``view`` wrote."""

    status: Status
    reason: str
    kind: str = ""
    html: str = ""
    size_bytes: int = 0
    duration_s: float = 0.0
    frames: int = 0
    keyframes: int = 0
    room_faces: int = 0
    contacts: int = 0
    write_time_s: float = 0.0
    warnings: list = field(default_factory=list)


def _warn(msg: str, warnings: list) -> None:
    warnings.append(msg)
    print(f"flexdrake view: warning: {msg}", file=sys.stderr)


def load_scene(activity_path: Path | None, config: ViewConfig, warnings: list):
    """(robot, environment or None, activity steps or None) for a result: the activity's
    robot and room (``flexdrake.planning``), the files of ``config.environment`` instead of
    its room when given, or the spec alone."""
    from flexdrake.environment import Environment
    from flexdrake.robot import build, load_spec

    robot = env = steps = None
    if activity_path is not None:
        try:
            from flexdrake.planning import Activity, load_world
        except ImportError:
            _warn(f"{activity_path}: flexdrake.planning is not available to read it", warnings)
        else:
            activity = Activity.load(activity_path)
            steps = list(activity.steps)
            from flexdrake.planning.loading import load_spec_of

            robot = build(load_spec_of(activity))
            if not config.environment:
                env = activity_environment(activity, load_world)
    if robot is None:
        robot = build(load_spec(config.spec or None))
    if config.environment:
        env = Environment()
        for f in config.environment:
            env.add_file(f)
    if env is None:
        _warn("no environment (no activity in the result, no --environment): robot only", warnings)
    return robot, env, steps


def activity_environment(activity, load_world):
    """The activity's room without its collision world (a replay draws, it does not check):
    ``flexdrake.planning.loading.load_environment`` when there is one, else the loader's
    entries one by one, else ``load_world``."""
    from flexdrake.environment import Environment
    from flexdrake.planning import loading

    if hasattr(loading, "load_environment"):
        return loading.load_environment(activity)
    if hasattr(loading, "_add_entry"):
        env = Environment()
        for i, entry in enumerate(activity.environment):
            loading._add_entry(env, activity, i, entry)
        return env
    return load_world(activity)[1]


def _unknown_grid(env, config: ViewConfig, warnings: list):
    if not config.unknown:
        return None
    occupancy = getattr(env, "occupancy", None)
    if occupancy is None:
        _warn("--unknown: the environment holds no scans with stations", warnings)
        return None
    return occupancy.grid()


def view(config: ViewConfig) -> ViewResult:
    """Write the replay HTML of ``config.result``; see :mod:`flexdrake.viz.sources` for the
    keys read."""
    from flexdrake.viz.replay import write_replay_html
    from flexdrake.viz.sources import kind_of, read_json, read_source

    config.validate()
    path = Path(config.result)
    data = read_json(path)
    kind = kind_of(data, path)
    warnings: list[str] = []
    activity_path = None
    if config.activity:
        activity_path = Path(config.activity)
        if not activity_path.is_file():
            raise InputError(f"--activity {config.activity}: file not found")
    elif data.get("activity"):
        activity = str(data["activity"])
        activity_path = Path(activity) if Path(activity).is_absolute() else path.parent / activity
        if not activity_path.is_file():
            raise InputError(f"{path}: activity = {activity!r}: file not found ({activity_path})")
    robot, env, steps = load_scene(activity_path, config, warnings)
    src = read_source(path, robot, steps)
    for w in src.warnings:
        _warn(w, warnings)
    out = Path(config.output) if config.output else path.with_suffix(".html")
    ghost = None
    if src.ghost is not None:
        g = src.ghost
        ghost = {"t": g.t, "Q": g.Q, "label": g.label, "steps": g.steps, "contacts": g.contacts}
    m = src.main
    title = f"{kind}: {path.name}"
    if kind == "compare" and ghost is not None:
        title += f" (solid: optimal, translucent: manual; ratio {data.get('ratio', '?')})"
    info = write_replay_html(
        out,
        robot=robot,
        environment=env,
        t=m.t,
        Q=m.Q,
        result={"steps": m.steps, "contacts": m.contacts},
        held=src.held,
        ghost=ghost,
        title=title,
        clearance=m.clearance,
        fps=config.fps,
        max_faces=config.max_faces,
        unknown=_unknown_grid(env, config, warnings),
        cut_away=not config.whole_room,
    )
    d = info.to_dict()
    d.pop("path")
    return ViewResult(Status.OK, "", kind=kind, html=str(out), warnings=warnings, **d)


def replace(config: ViewConfig, **changes) -> ViewConfig:
    """``config`` with the explicitly given (not None) fields changed."""
    return dataclasses.replace(config, **{k: v for k, v in changes.items() if v is not None})
