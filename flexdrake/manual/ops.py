"""Operation files: what an operator does at the console, one operation a line.

An operation names a console ``part`` (from :func:`flexdrake.robot.operations.parts_table`,
plus ``wait``) and either an amount (signed; + is the part's named direction) or a
``duration_s`` for which the lever is held, with a direction.

CSV (header exactly ``part,amount,unit,duration_s,note``; an empty cell is "not given")::

    part,amount,unit,duration_s,note
    swing2,-20,deg,,raise the arm
    bend_down,,,3.0,hold the lever for 3 s (direction +)
    turn1,-,,2.5,hold the lever for 2.5 s turning the other way
    suspension,0.1,m,,
    wait,,,30,cut the rubble

``unit`` is ``deg`` or ``rad`` for angle parts, ``m`` or ``mm`` for length parts (empty: deg
or m, as a person types them). With ``duration_s`` the ``amount`` cell may hold the direction,
``+`` or ``-`` (empty: +).

YAML: a list (or ``{operations: [...]}``) of mappings with ``part``, ``amount_deg`` or
``amount_m`` (signed), or ``duration_s`` with ``direction`` (``+``/``-``/1/-1), and ``note``.

Every error names the file, the line and the field.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

from flexdrake.errors import InputError

CSV_HEADER = ("part", "amount", "unit", "duration_s", "note")
#: The longest operation, s (27.8 h: a lever held, or a wait, for more than a day is a typing
#: error). A still stretch costs the simulation nothing however long it is
#: (:func:`flexdrake.manual.console.knots`); a run lasts at most
#: :data:`flexdrake.manual.console.MAX_RUN_S` and moves for at most
#: :data:`flexdrake.manual.console.MAX_SAMPLES` samples.
MAX_DURATION_S = 1.0e5
WAIT = "wait"
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}


@dataclass
class Operation:
    """One console operation (SI inside).

    part : console part name, or ``wait``
    amount : signed stroke in the part's unit (rad or m), or None when ``duration_s`` is given
    duration_s : how long the lever is held (s), or None when ``amount`` is given
    direction : +1 or -1 (the sign of the motion for a duration operation)
    note : free text
    line : where it came from (for messages), 0 when built in code
    """

    part: str
    amount: float | None = None
    duration_s: float | None = None
    direction: float = 1.0
    note: str = ""
    line: int = 0

    def to_dict(self) -> dict:
        return {
            "part": self.part,
            "amount": self.amount,
            "duration_s": self.duration_s,
            "direction": self.direction,
            "note": self.note,
        }


def _parts(robot_or_parts) -> dict:
    if isinstance(robot_or_parts, dict):
        return robot_or_parts
    return robot_or_parts.parts


def _where(source: str, line: int) -> str:
    return f"{source}, line {line}" if line else source


def _number(text, source, line, field) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise InputError(f"{_where(source, line)}: {field} = {text!r}: expected a number") from None
    if not math.isfinite(v):
        raise InputError(f"{_where(source, line)}: {field} = {text!r}: expected a finite number")
    return v


def _direction(text, source, line, field) -> float:
    t = str(text).strip()
    if t in ("", "+", "+1", "1", "1.0", "+1.0"):
        return 1.0
    if t in ("-", "-1", "-1.0"):
        return -1.0
    raise InputError(
        f"{_where(source, line)}: {field} = {text!r}: with duration_s, expected a direction "
        "'+' or '-' (or empty for +)"
    )


def make_operation(
    parts: dict,
    *,
    part: str,
    amount=None,
    unit: str = "",
    duration_s=None,
    direction=None,
    note: str = "",
    source: str = "<operations>",
    line: int = 0,
    amount_field: str = "amount",
) -> Operation:
    """Validate one operation and convert it to SI. ``amount`` in ``unit`` (empty: deg or m);
    ``direction`` only with ``duration_s``. Raises InputError naming the line and field."""
    where = _where(source, line)
    name = str(part or "").strip()
    if not name:
        raise InputError(f"{where}: part is empty; expected one of {[*sorted(parts), WAIT]}")
    if name != WAIT and name not in parts:
        raise InputError(
            f"{where}: part = {name!r}: unknown part; expected one of {[*list(parts), WAIT]}"
        )
    has_duration = duration_s is not None and str(duration_s).strip() != ""
    has_amount = amount is not None and str(amount).strip() not in ("", "+", "-")
    if has_amount and has_duration and direction is None:
        try:
            float(amount)
        except (TypeError, ValueError):
            has_amount = False  # a direction cell with a duration: checked below
    if has_amount and has_duration:
        raise InputError(f"{where}: both {amount_field} and duration_s are given; give one of them")
    if not has_amount and not has_duration:
        raise InputError(
            f"{where}: both {amount_field} and duration_s are missing; give one of them"
        )
    if name == WAIT and has_amount:
        raise InputError(f"{where}: part = wait takes duration_s, not {amount_field}")
    if has_duration:
        d = _number(duration_s, source, line, "duration_s")
        if d < 0:
            raise InputError(f"{where}: duration_s = {duration_s!r}: expected >= 0 s")
        if d > MAX_DURATION_S:
            raise InputError(
                f"{where}: duration_s = {duration_s!r}: expected at most {MAX_DURATION_S:g} s "
                "(27.8 h) for one operation"
            )
        if direction is None and amount is not None:
            direction = amount
        sign = _direction("" if direction is None else direction, source, line, amount_field)
        return Operation(name, None, d, sign, str(note or ""), line)
    value = _number(amount, source, line, amount_field)
    unit_kind = parts[name].unit
    table = _ANGLE_UNITS if unit_kind == "rad" else _LENGTH_UNITS
    u = str(unit or "").strip() or ("deg" if unit_kind == "rad" else "m")
    if u not in table:
        expect = "an angle unit (deg, rad)" if unit_kind == "rad" else "a length unit (m, mm)"
        moves = "an angle" if unit_kind == "rad" else "a length"
        raise InputError(f"{where}: unit = {u!r}: part {name} moves {moves}; expected {expect}")
    return Operation(name, value * table[u], None, 1.0, str(note or ""), line)


def read_csv_text(text: str, parts, source: str = "<csv>") -> list[Operation]:
    """Operations from CSV text with the header ``part,amount,unit,duration_s,note``."""
    parts = _parts(parts)
    rows = list(csv.reader(io.StringIO(text)))
    # skip blank lines and # comments, keeping file line numbers
    numbered = [
        (i + 1, r)
        for i, r in enumerate(rows)
        if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")
    ]
    if not numbered:
        raise InputError(f"{source}: empty; expected the header {','.join(CSV_HEADER)}")
    line0, header = numbered[0]
    header = [h.strip() for h in header]
    if tuple(header) != CSV_HEADER:
        raise InputError(
            f"{source}, line {line0}: header {','.join(header)!r}: expected "
            f"{','.join(CSV_HEADER)!r}"
        )
    out = []
    for line, r in numbered[1:]:
        if len(r) > len(CSV_HEADER):
            raise InputError(
                f"{source}, line {line}: {len(r)} cells; expected at most {len(CSV_HEADER)} "
                f"({','.join(CSV_HEADER)}; quote a note that holds a comma)"
            )
        cells = dict(zip(CSV_HEADER, [c.strip() for c in r] + [""] * 5, strict=False))
        out.append(
            make_operation(
                parts,
                part=cells["part"],
                amount=cells["amount"],
                unit=cells["unit"],
                duration_s=cells["duration_s"],
                note=cells["note"],
                source=source,
                line=line,
            )
        )
    return out


def read_yaml_text(text: str, parts, source: str = "<yaml>") -> list[Operation]:
    """Operations from YAML: a list (or ``{operations: [...]}``) of mappings."""
    import yaml

    parts = _parts(parts)
    try:
        nodes = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"{source}: not valid YAML: {exc}") from None
    if isinstance(data, dict) and set(data) == {"operations"}:
        data = data["operations"]
        nodes = nodes.value[0][1]
    if not isinstance(data, list):
        raise InputError(f"{source}: expected a list of operations (or operations: [...])")
    allowed = {"part", "amount_deg", "amount_rad", "amount_m", "amount_mm", "duration_s"}
    allowed |= {"direction", "note"}
    out = []
    for k, item in enumerate(data):
        line = nodes.value[k].start_mark.line + 1 if nodes is not None else k + 1
        if not isinstance(item, dict):
            raise InputError(f"{source}, line {line}: expected a mapping with part, amount_deg ...")
        unknown = sorted(set(item) - allowed)
        if unknown:
            raise InputError(
                f"{source}, line {line}: unknown field {unknown[0]!r}; expected {sorted(allowed)}"
            )
        amounts = [
            key for key in ("amount_deg", "amount_rad", "amount_m", "amount_mm") if key in item
        ]
        if len(amounts) > 1:
            raise InputError(f"{source}, line {line}: both {amounts[0]} and {amounts[1]} given")
        known = parts.get(str(item.get("part", "")))
        default = "amount_m" if known is not None and known.unit == "m" else "amount_deg"
        field = amounts[0] if amounts else default
        unit = field.split("_", 1)[1] if amounts else ""
        duration = item.get("duration_s")
        direction = item.get("direction")
        if direction is not None and duration is None:
            raise InputError(f"{source}, line {line}: direction is given without duration_s")
        out.append(
            make_operation(
                parts,
                part=item.get("part", ""),
                amount=None if not amounts else item[field],
                unit=unit,
                duration_s=None if duration is None else str(duration),
                direction=None if direction is None else str(direction),
                note=item.get("note", ""),
                source=source,
                line=line,
                amount_field=field,
            )
        )
    return out


def load(path: str | os.PathLike, parts) -> list[Operation]:
    """Read an operation file (``.csv``, ``.yaml`` or ``.yml``) for a robot (or its parts
    table). Raises InputError naming the file, the line and the field."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: operation file not found")
    try:
        text = path.read_bytes().decode("utf-8-sig")  # a BOM (spreadsheets write one) is fine
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return read_csv_text(text, parts, str(path))
    if suffix in (".yaml", ".yml"):
        return read_yaml_text(text, parts, str(path))
    raise InputError(f"{path}: unknown extension {suffix!r}; expected .csv, .yaml or .yml")


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def to_csv_text(ops: list[Operation], parts) -> str:
    """The operations as an editable CSV (angles in deg, lengths in m)."""
    parts = _parts(parts)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_HEADER)
    for op in ops:
        if op.amount is None:
            direction = "-" if op.direction < 0 else ""
            w.writerow([op.part, direction, "", _fmt(op.duration_s or 0.0), op.note])
        elif parts[op.part].unit == "rad":
            w.writerow([op.part, _fmt(math.degrees(op.amount)), "deg", "", op.note])
        else:
            w.writerow([op.part, _fmt(op.amount), "m", "", op.note])
    return buf.getvalue()


def to_yaml_text(ops: list[Operation], parts) -> str:
    """The operations as a YAML list (``amount_deg`` / ``amount_m`` / ``duration_s``)."""
    import yaml

    parts = _parts(parts)
    items = []
    for op in ops:
        d: dict = {"part": op.part}
        if op.amount is None:
            d["duration_s"] = float(op.duration_s or 0.0)
            if op.direction < 0:
                d["direction"] = "-"
        elif parts[op.part].unit == "rad":
            d["amount_deg"] = round(math.degrees(op.amount), 6)
        else:
            d["amount_m"] = round(op.amount, 6)
        if op.note:
            d["note"] = op.note
        items.append(d)
    return yaml.safe_dump(items, sort_keys=False)
