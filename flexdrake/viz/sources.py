"""What a replay shows, read from a result: plan.json, manual.json or compare.json.

Keys read (all optional unless said):

- ``trajectory_csv``: the trajectory CSV, relative to the JSON's folder (default
  ``trajectory.csv`` for a plan, ``manual_trajectory.csv`` for a manual run); a compare
  result names the optimal one in ``trajectory_csv`` and the manual one in
  ``manual_trajectory_csv`` (defaults: those two names);
- ``activity``: the activity YAML (relative to the JSON's folder, or absolute): the robot and
  the environment come from it (``flexdrake.planning.load_world``), and so do the held
  objects (``grip`` steps with ``hold``);
- ``steps`` (plan: name, kind, t_start_s, t_end_s, min_clearance_m, optional ``hold``),
  ``operations`` (manual: part, t_start_s, t_end_s), ``contacts`` ({t_start_s, t_end_s,
  parts, p_W}), ``held`` ({t_start_s, t_end_s, radius_m, height_m, offset_m} or mesh);
- compare: ``plan`` / ``manual`` (the nested results) or ``steps`` with ``optimal_s``.

The CSV has a header ``t`` then Drake's position names (any order; every robot position
must be there; a ``clearance_m`` column, if any, goes to the overlay).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError

KINDS = ("plan", "manual", "compare")


@dataclass
class Track:
    """One trajectory to show: t (m,) s, Q (m, nq), its overlay steps and its contacts."""

    t: np.ndarray
    Q: np.ndarray
    steps: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    clearance: np.ndarray | None = None
    label: str = ""


@dataclass
class ViewSource:
    """A result read for viewing; ``kind`` is plan, manual or compare."""

    kind: str
    json_path: Path
    result: dict
    main: Track
    ghost: Track | None = None
    activity_path: Path | None = None
    held: list = field(default_factory=list)
    warnings: list = field(default_factory=list)


def read_json(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object (a plan, manual or compare result)")
    return data


def kind_of(data: dict, path: Path) -> str:
    """plan | manual | compare, from the keys (``kind`` when given)."""
    k = data.get("kind")
    if k in KINDS:
        return k
    if "optimal_s" in data and "manual_s" in data:
        return "compare"
    if "first_contact_s" in data or "n_operations" in data or "operations" in data:
        return "manual"
    if "steps" in data or "duration_s" in data:
        return "plan"
    raise InputError(
        f"{path}: not a plan, manual or compare result (expected keys such as steps, "
        "operations/first_contact_s, or optimal_s/manual_s)"
    )


def read_trajectory_csv(path, position_names: list[str]):
    """(t (m,), Q (m, nq), clearance (m,) or None) from a trajectory CSV; columns are matched
    by name to ``position_names``. InputError naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: trajectory file not found")
    with open(path) as f:
        header = [h.strip() for h in f.readline().strip().split(",")]
    if not header or header[0] != "t":
        raise InputError(f"{path}: the header must start with 't', got {header[:3]}")
    names = header[1:]
    missing = [n for n in position_names if n not in names]
    unknown = [n for n in names if n not in position_names and n != "clearance_m"]
    if missing or unknown:
        raise InputError(
            f"{path}: columns do not match the robot's positions (missing {missing}, "
            f"unknown {unknown}); expected t, {', '.join(position_names)}"
        )
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise InputError(f"{path}: not a numeric CSV ({exc})") from None
    if data.shape[1] != len(header):
        raise InputError(f"{path}: rows have {data.shape[1]} values for {len(header)} columns")
    if len(data) == 0:
        raise InputError(f"{path}: no samples")
    if not np.isfinite(data).all():
        r, c = np.argwhere(~np.isfinite(data))[0]
        raise InputError(f"{path}: row {r + 2}, column {header[c]} is {data[r, c]}")
    col = {n: i for i, n in enumerate(header)}
    t = data[:, 0]
    Q = data[:, [col[n] for n in position_names]]
    clearance = data[:, col["clearance_m"]] if "clearance_m" in col else None
    return t, Q, clearance


def _resolve(base: Path, name) -> Path:
    p = Path(str(name))
    return p if p.is_absolute() else base.parent / p


def _csv_path(data: dict, json_path: Path, key: str, default: str) -> Path:
    name = data.get(key) or default
    return _resolve(json_path, name)


def operation_steps(ops) -> list[dict]:
    out = []
    if not isinstance(ops, list):
        return out
    for op in ops:
        if not isinstance(op, dict) or op.get("t_start_s") is None:
            continue
        amount = next((f"{op[a]:+.1f} {a[7:]}" for a in ("amount_deg", "amount_m") if a in op), "")
        out.append(
            {
                "name": f"{op.get('part', 'op')} {amount}".strip(),
                "kind": "operation",
                "t_start_s": float(op["t_start_s"]),
                "t_end_s": float(op.get("t_end_s", op["t_start_s"])),
                "min_clearance_m": op.get("min_clearance_m"),
            }
        )
    return out


def _cumulative_steps(steps, key: str) -> list[dict]:
    out, t = [], 0.0
    for s in steps or []:
        d = s.get(key)
        if d is None:
            continue
        out.append(
            {
                "name": s.get("name", ""),
                "kind": s.get("kind", ""),
                "t_start_s": t,
                "t_end_s": t + float(d),
                "min_clearance_m": s.get("min_clearance_m"),
            }
        )
        t += float(d)
    return out


def held_intervals(steps: list[dict], t_end: float, activity_steps=None) -> list[dict]:
    """Held objects from the steps: from the end of a ``grip`` step with ``hold`` to the end of
    the next ``grip`` (the release), or ``t_end``. ``hold`` is read from the step dict or,
    by index, from the activity's steps (objects with ``hold``)."""
    out, current = [], None
    for k, s in enumerate(steps):
        if s.get("kind") != "grip" or s.get("t_end_s") is None:
            continue
        hold = s.get("hold")
        if hold is None and activity_steps is not None and k < len(activity_steps):
            h = getattr(activity_steps[k], "hold", None)
            if h is not None:
                hold = {
                    "radius_m": h.radius_m,
                    "height_m": h.height_m,
                    "offset_m": h.offset_m,
                    "mesh": getattr(h, "file", "") or None,
                }
        if current is not None:
            current["t_end_s"] = float(s["t_end_s"])
            out.append(current)
            current = None
        if hold:
            current = dict(hold)
            current["t_start_s"] = float(s["t_end_s"])
    if current is not None:
        current["t_end_s"] = float(t_end)
        out.append(current)
    return out


def read_source(path, robot, activity_steps=None) -> ViewSource:
    """Read a result JSON and its trajectory CSV(s) for ``robot`` (its position names)."""
    path = Path(path)
    data = read_json(path)
    kind = kind_of(data, path)
    names = list(robot.position_names)
    activity = data.get("activity")
    activity_path = _resolve(path, activity) if activity else None

    def track(key, default, steps, contacts, label):
        t, Q, c = read_trajectory_csv(_csv_path(data, path, key, default), names)
        return Track(t, Q, steps, contacts, c, label)

    contacts = data.get("contacts") or []
    if kind == "plan":
        main = track("trajectory_csv", "trajectory.csv", data.get("steps") or [], contacts, "plan")
        held = data.get("held")
        if held is None:
            held = held_intervals(main.steps, float(main.t[-1]), activity_steps)
        return ViewSource(kind, path, data, main, None, activity_path, held)
    if kind == "manual":
        steps = operation_steps(data.get("operations"))
        main = track("trajectory_csv", "manual_trajectory.csv", steps, contacts, "manual")
        return ViewSource(kind, path, data, main, None, activity_path, data.get("held") or [])
    plan = data.get("plan") if isinstance(data.get("plan"), dict) else {}
    manual = data.get("manual") if isinstance(data.get("manual"), dict) else {}
    steps = plan.get("steps") or _cumulative_steps(data.get("steps"), "optimal_s")
    msteps = operation_steps(manual.get("operations")) or _cumulative_steps(
        data.get("steps"), "manual_s"
    )
    mcontacts = manual.get("contacts") or contacts
    if not _csv_path(data, path, "trajectory_csv", "trajectory.csv").is_file():
        # no optimal trajectory beside the comparison: show the manual run alone
        main = track("manual_trajectory_csv", "manual_trajectory.csv", msteps, mcontacts, "manual")
        note = (
            f"{path}: no optimal trajectory ({data.get('trajectory_csv') or 'trajectory.csv'}) "
            "beside it: the manual run alone"
        )
        return ViewSource(kind, path, data, main, None, activity_path, [], [note])
    main = track("trajectory_csv", "trajectory.csv", steps, plan.get("contacts") or [], "optimal")
    ghost = track("manual_trajectory_csv", "manual_trajectory.csv", msteps, mcontacts, "manual")
    held = data.get("held") or held_intervals(steps, float(main.t[-1]), activity_steps)
    return ViewSource(kind, path, data, main, ghost, activity_path, held)
