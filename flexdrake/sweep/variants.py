"""The sweep file and its variants: a typed YAML naming activities and what to vary.

::

    activity: rubble_removal.yaml          # or  activities: [a.yaml, b.yaml]
    compare: false                         # true: also the manual way, and compare
    until: above                           # optional: plan the steps up to this one only
    vary:
      steps.to_rubble.to.x_m: {from: 0.0, to: 0.6, steps: 4}    # a grid axis
      steps.to_rubble.to.y_m: [0.0, 0.1, 0.2]                   # a list
      hydraulics.pump_flow_l_min: [20, 30, 40]
      environment.transform_noise: {sigma_m: 0.02, sigma_deg: 0.5}   # random, per variant
      seed: [0, 1, 2]
    samples: 0       # 0: the whole grid; N: N random variants drawn with `seed`
    seed: 0          # draws the random variants; the planner's seed unless vary names seed

A path is dotted into the activity file: ``steps.NAME`` addresses a step by its name (or
``steps.3`` by index), ``environment.0`` an environment entry, a ``dict`` field takes a key
(``steps.home.posture_deg.swing2``); a missing optional section (``hydraulics``) is created.
``seed`` is the planner's seed; ``environment.transform_noise`` draws, per variant, a rigid
perturbation X_noise of every environment entry's transform (x, y, z ~ N(0, sigma_m); roll,
pitch, yaw ~ N(0, sigma_deg)), applied after the entry's own transform: X = X_noise X_entry.

With ``samples: 0`` the variants are the product of the grid and list axes, in the file's
order (the last axis fastest); the noise of variant i is drawn from ``default_rng([seed,
i])``, so it does not depend on which variants run where. With ``samples: N`` each of the N
variants draws every grid axis uniformly in [from, to] and every list axis as one of its
values, from ``default_rng(seed)``.

Each variant is written as a plain activity file (every file name absolute): planning it with
``flexdrake plan VARIANT.yaml --seed S`` is the same plan as the sweep's.

This module must not use ``from __future__ import annotations``: Drake's ``yaml_load_typed``
reads the field types of :class:`SweepConfig`.
"""

import copy
import dataclasses
import itertools
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdrake.errors import SpecError

NOISE = "environment.transform_noise"
SEED = "seed"


@dataclass
class SweepConfig:
    """The typed part of a sweep file (``vary`` is read apart: see :func:`load_sweep`)."""

    activity: str = ""
    activities: list[str] = field(default_factory=list)
    compare: bool = False
    until: str = ""
    samples: int = 0
    seed: int = 0


@dataclass
class Axis:
    """One varied path. kind: ``grid`` (lo, hi, steps), ``list`` (values), ``noise``
    (sigma_m, sigma_deg). ``line``: where it is in the sweep file (for messages)."""

    path: str
    kind: str
    values: list = field(default_factory=list)
    lo: float = 0.0
    hi: float = 0.0
    steps: int = 0
    sigma_m: float = 0.0
    sigma_deg: float = 0.0
    line: int = 0

    def grid_values(self) -> list:
        if self.kind == "grid":
            if self.steps == 1:
                return [float(self.lo)]
            return [float(v) for v in np.linspace(self.lo, self.hi, self.steps)]
        return list(self.values)


@dataclass
class Sweep:
    """A loaded sweep: the config, its axes, the activities (loaded and validated) and where
    the file is."""

    config: SweepConfig
    axes: list[Axis]
    activities: list  # [flexdrake.planning.Activity]
    source: str = ""

    @property
    def paths(self) -> list[str]:
        return [a.path for a in self.axes]


@dataclass
class Variant:
    """One task of a sweep: ``id`` (v0000...), the activity's index, the values of the
    varied paths (noise: [x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg]), the planner's seed
    and the variant's activity as YAML text (:func:`dump_activity`)."""

    id: str
    activity_index: int
    values: dict
    seed: int
    yaml: str = ""
    key: str = ""


# -- reading the sweep file ----------------------------------------------------------------


def load_sweep(path, overrides: dict | None = None) -> Sweep:
    """Read and check a sweep file. ``overrides``: SweepConfig fields set over the file's.
    Raises :class:`SpecError` (one line: file, line, field, value, what was expected)."""
    import yaml

    from flexdrake.config import check_yaml, load_typed, read_yaml_text

    path = Path(path)
    text = read_yaml_text(path, "a sweep")
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        load_typed(SweepConfig, filename=path)  # raises the one-line syntax error
        raise
    if root is None:
        raise SpecError(f"{path}: the file is empty (expected a sweep: activity, vary, ...)")
    vary_node, lines = None, text.splitlines(keepends=True)
    for k, v in root.value if isinstance(root, yaml.MappingNode) else ():
        if isinstance(k, yaml.ScalarNode) and k.value == "vary":
            vary_node = v
            a, b = k.start_mark.line, v.end_mark.line
            end = b if v.end_mark.column == 0 else b + 1
            for i in range(a, min(end, len(lines))):  # blank it, keeping the line numbers
                lines[i] = "\n"
    blanked = "".join(lines)
    check_yaml(blanked, SweepConfig, where=str(path))
    cfg = load_typed(SweepConfig, data=blanked)
    for k, v in (overrides or {}).items():
        setattr(cfg, k, v)
    w = str(path)
    if bool(cfg.activity) == bool(cfg.activities):
        raise SpecError(f"{w}: activity / activities: expected one activity file or a list")
    if not (isinstance(cfg.samples, int) and cfg.samples >= 0):
        raise SpecError(f"{w}: samples = {cfg.samples!r}: expected 0 (the grid) or N > 0")
    from flexdrake.planning import Activity

    names = cfg.activities or [cfg.activity]
    acts = []
    for i, name in enumerate(names):
        p = Path(name)
        if not p.is_absolute():
            p = path.parent / p if (path.parent / p).is_file() else Path.cwd() / p
        if not p.is_file():
            field_name = f"activities[{i}]" if cfg.activities else "activity"
            raise SpecError(f"{w}: {field_name} = {name!r}: activity file not found")
        acts.append(Activity.load(p))
    axes = _read_axes(vary_node, w)
    sweep = Sweep(cfg, axes, acts, str(path))
    if cfg.until:
        for a in acts:
            if cfg.until not in [s.name for s in a.steps]:
                raise SpecError(
                    f"{w}: until = {cfg.until!r}: no such step in {a.where} (steps: "
                    f"{', '.join(s.name for s in a.steps)})"
                )
    for ax in axes:
        if ax.kind == "noise" or ax.path == SEED:
            continue
        for a in acts:
            try:
                set_path(
                    copy.deepcopy(a),
                    ax.path,
                    ax.grid_values()[0] if ax.kind != "grid" else float(ax.lo),
                )
            except SpecError as exc:
                raise SpecError(f"{w}:{ax.line}: vary.{ax.path}: {exc}") from None
    return sweep


def _read_axes(node, w: str) -> list[Axis]:
    import yaml

    if node is None:
        return []
    if not isinstance(node, yaml.MappingNode):
        raise SpecError(f"{w}:{node.start_mark.line + 1}: vary: expected a mapping PATH: VALUES")
    axes = []
    for k, v in node.value:
        path, line = str(k.value), k.start_mark.line + 1
        where = f"{w}:{line}: vary.{path}"
        data = yaml.safe_load(yaml.serialize(v))
        if path in [a.path for a in axes]:
            raise SpecError(f"{where}: named twice")
        if path == NOISE:
            if not (isinstance(data, dict) and set(data) <= {"sigma_m", "sigma_deg"} and data):
                raise SpecError(f"{where} = {data!r}: expected {{sigma_m: M, sigma_deg: D}}")
            sm, sd = data.get("sigma_m", 0.0), data.get("sigma_deg", 0.0)
            for name, s in (("sigma_m", sm), ("sigma_deg", sd)):
                if not (_number(s) and math.isfinite(s) and s >= 0):
                    raise SpecError(f"{where}.{name} = {s!r}: expected a number >= 0")
            axes.append(Axis(path, "noise", sigma_m=float(sm), sigma_deg=float(sd), line=line))
        elif isinstance(data, dict):
            if set(data) != {"from", "to", "steps"}:
                raise SpecError(f"{where} = {data!r}: expected {{from: A, to: B, steps: N}}")
            lo, hi, n = data["from"], data["to"], data["steps"]
            if not (_number(lo) and _number(hi) and math.isfinite(lo) and math.isfinite(hi)):
                raise SpecError(f"{where}: from/to = {lo!r}/{hi!r}: expected finite numbers")
            if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
                raise SpecError(f"{where}.steps = {n!r}: expected an integer >= 1")
            if path == SEED:
                raise SpecError(f"{where}: expected a list of integer seeds")
            axes.append(Axis(path, "grid", lo=float(lo), hi=float(hi), steps=n, line=line))
        elif isinstance(data, list) and data:
            if path == SEED and not all(_int(s) and s >= 0 for s in data):
                raise SpecError(f"{where} = {data!r}: expected integer seeds >= 0")
            axes.append(Axis(path, "list", values=data, line=line))
        else:
            raise SpecError(
                f"{where} = {data!r}: expected a list of values, {{from, to, steps}}"
                + (" or {sigma_m, sigma_deg}" if path.startswith("environment") else "")
            )
    return axes


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


# -- the variants --------------------------------------------------------------------------


def noise_draw(rng, ax: Axis) -> list[float]:
    """[x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg] ~ N(0, sigma) each."""
    t = rng.normal(0.0, ax.sigma_m, 3) if ax.sigma_m > 0 else np.zeros(3)
    r = rng.normal(0.0, ax.sigma_deg, 3) if ax.sigma_deg > 0 else np.zeros(3)
    return [float(v) for v in (*t, *r)]


def variants(sweep: Sweep) -> list[Variant]:
    """Every variant of ``sweep`` (see the module docstring for the order and the draws),
    each applied to its activity, validated and dumped. SpecError names the variant and the
    value that makes its activity invalid (e.g. a flow <= 0)."""
    cfg = sweep.config
    det = [a for a in sweep.axes if a.kind in ("grid", "list")]
    noise = [a for a in sweep.axes if a.kind == "noise"]
    combos: list[dict] = []
    for ai in range(len(sweep.activities)):
        if cfg.samples == 0:
            for values in itertools.product(*[a.grid_values() for a in det]):
                combos.append({"_a": ai, **{a.path: v for a, v in zip(det, values, strict=True)}})
        else:
            rng = np.random.default_rng(cfg.seed)
            for _ in range(cfg.samples):
                row = {"_a": ai}
                for a in det:
                    if a.kind == "grid":
                        row[a.path] = float(rng.uniform(a.lo, a.hi))
                    else:
                        row[a.path] = a.values[int(rng.integers(len(a.values)))]
                combos.append(row)
    width = max(4, len(str(len(combos) - 1)))
    out = []
    for i, row in enumerate(combos):
        ai = row.pop("_a")
        rng = np.random.default_rng([cfg.seed, i])
        for a in noise:
            row[a.path] = noise_draw(rng, a)
        seed = int(row.get(SEED, cfg.seed))
        vid = f"v{i:0{width}d}"
        act = variant_activity(sweep.activities[ai], row, cfg.until)
        try:
            act.validate()
        except SpecError as exc:
            raise SpecError(f"{sweep.source}: variant {vid} ({_describe(row)}): {exc}") from None
        from flexdrake.sweep.cache import world_key

        out.append(Variant(vid, ai, row, seed, dump_activity(act), world_key(act)))
    return out


def _describe(row: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in row.items())


def variant_activity(activity, values: dict, until: str = ""):
    """A copy of ``activity`` with ``values`` {path: value} set (noise composed into every
    environment transform; ``seed`` set as the activity's seed), truncated after step
    ``until`` when given."""
    act = copy.deepcopy(activity)
    for path, v in values.items():
        if path == NOISE:
            X = noise_matrix(v)
            for e in act.environment:
                e.transform = compose(X, e.transform)
        elif path == SEED:
            act.seed = int(v)
        else:
            set_path(act, path, v)
    if until:
        names = [s.name for s in act.steps]
        act.steps = act.steps[: names.index(until) + 1]
    return act


def noise_matrix(v) -> np.ndarray:
    """X_noise (4, 4) of [x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg] (R = Rz Ry Rx)."""
    x, y, z, r, p, w = (float(a) for a in v)
    r, p, w = math.radians(r), math.radians(p), math.radians(w)
    cr, sr, cp, sp, cw, sw = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        *(math.cos(w), math.sin(w)),
    )
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cw, -sw, 0], [sw, cw, 0], [0, 0, 1]])
    X = np.eye(4)
    X[:3, :3] = Rz @ Ry @ Rx
    X[:3, 3] = [x, y, z]
    return X


def compose(X: np.ndarray, transform: list) -> list[float]:
    """The 16 numbers (row-major) of X @ X_entry, X_entry from an entry's ``transform``
    ([], [x, y, z, yaw_deg] or 16 numbers)."""
    from flexdrake.scans.placement import transform_matrix

    return [float(v) for v in (X @ transform_matrix(list(transform))).reshape(-1)]


def set_path(activity, path: str, value):
    """Set the dotted ``path`` of ``activity`` to ``value`` (in place; returns it), with
    the field's type (an int for a float field becomes a float). SpecError when the path
    names nothing, or the value has the wrong type."""
    parts = path.split(".")
    obj = activity
    for i, seg in enumerate(parts):
        last = i == len(parts) - 1
        here = ".".join(parts[: i + 1])
        if isinstance(obj, list):
            if seg.isdigit() and int(seg) < len(obj):
                item = obj[int(seg)]
            else:
                named = [s for s in obj if getattr(s, "name", None) == seg]
                if not named:
                    have = [getattr(s, "name", "") or str(j) for j, s in enumerate(obj)]
                    raise SpecError(f"{here}: no such entry (have {', '.join(have)})")
                item = named[0]
            if last:
                raise SpecError(f"{path}: names a whole entry; expected a field of it")
            obj = item
            continue
        if isinstance(obj, dict):
            if not last:
                raise SpecError(f"{here}: a dict key must be the last part of the path")
            obj[seg] = _coerce(value, float, path)
            return activity
        if not dataclasses.is_dataclass(obj):
            raise SpecError(f"{here}: {type(obj).__name__} has no fields")
        hints = typing.get_type_hints(type(obj))
        if seg not in hints or seg == "source":
            raise SpecError(
                f"{here}: no such field (expected one of "
                f"{', '.join(f for f in hints if f != 'source')})"
            )
        tp = hints[seg]
        inner = _unoptional(tp)
        if last:
            setattr(obj, seg, _coerce(value, inner, path))
            return activity
        nxt = getattr(obj, seg)
        if nxt is None and dataclasses.is_dataclass(inner):
            nxt = inner()
            setattr(obj, seg, nxt)
        obj = nxt
    return activity


def _unoptional(tp):
    args = typing.get_args(tp)
    if typing.get_origin(tp) is typing.Union and type(None) in args:
        return next(a for a in args if a is not type(None))
    return tp


def _coerce(value, tp, path: str):
    if tp is float:
        if not _number(value):
            raise SpecError(f"{path} = {value!r}: expected a number")
        return float(value)
    if tp is int:
        if not _int(value):
            raise SpecError(f"{path} = {value!r}: expected an integer")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise SpecError(f"{path} = {value!r}: expected true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise SpecError(f"{path} = {value!r}: expected a string")
        return value
    if typing.get_origin(tp) is list:
        if not (isinstance(value, list) and all(_number(v) for v in value)):
            raise SpecError(f"{path} = {value!r}: expected a list of numbers")
        return [float(v) for v in value]
    if dataclasses.is_dataclass(tp) and isinstance(value, dict):
        try:
            return tp(**value)
        except TypeError as exc:
            raise SpecError(f"{path} = {value!r}: {exc}") from None
    raise SpecError(f"{path}: cannot vary a field of type {tp}")


# -- writing a variant's activity ----------------------------------------------------------


def dump_activity(activity) -> str:
    """``activity`` as YAML text that :meth:`Activity.load` reads back to the same activity,
    every file name made absolute (so it plans the same from any folder)."""
    import yaml

    act = copy.deepcopy(activity)
    for i, e in enumerate(act.environment):
        e.file = str(act.resolve(e.file, f"environment[{i}].file").resolve())
    if act.robot:
        act.robot = str(act.resolve(act.robot, "robot").resolve())
    for s in act.steps:
        if s.hold is not None and s.hold.file:
            s.hold.file = str(act.resolve(s.hold.file, f"steps.{s.name}.hold.file").resolve())
    data = _drop_none(dataclasses.asdict(act))
    data.pop("source", None)
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def _drop_none(x):
    if isinstance(x, dict):
        return {k: _drop_none(v) for k, v in x.items() if v is not None}
    if isinstance(x, list):
        return [_drop_none(v) for v in x]
    return x
