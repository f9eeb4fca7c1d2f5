"""One result shape for every stage: a :class:`Status` and a :class:`Result` mixin.

Every result flexdrake returns (IK, meshing, collision, paths, plans, manual runs, schedules)
carries ``status`` (a :class:`Status`) and ``reason`` (why, empty when ok), and serialises with
one :meth:`Result.to_dict`: ``status`` first, then ``reason``, then the figures (units in the
names), so that ``--json``, the comparison and the schedule read every stage the same way.
Like toppra's ``ParameterizationReturnCode``, the status is an enum, not a free word.

>>> from flexdrake.results import Status
>>> Status("ok").ok, Status.UNREACHABLE.value
(True, 'unreachable')
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

import numpy as np


class Status(enum.StrEnum):
    """The one status vocabulary of flexdrake.

    OK : everything asked for holds (solved, free, feasible, meshed)
    COLLIDING : a configuration or motion touches the room or itself (within the margin)
    UNREACHABLE : proven out of reach (outside an outer bound of the reachable set)
    INFEASIBLE : the task cannot be done as posed (a step is blocked; named in ``reason``)
    INVALID : the input is outside what the robot can be (a position beyond its limits)
    FAILED : the solver or method did not succeed; nothing is proven
    """

    OK = "ok"
    COLLIDING = "colliding"
    UNREACHABLE = "unreachable"
    INFEASIBLE = "infeasible"
    INVALID = "invalid"
    FAILED = "failed"

    @property
    def ok(self) -> bool:
        return self is Status.OK


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: enums by value, arrays as lists, non-finite floats as
    None, dataclasses and results through their ``to_dict``."""
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, Result):
        return value.to_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if hasattr(value, "to_dict"):
            return value.to_dict()
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


class Result:
    """Mixin for result dataclasses that have ``status: Status`` and ``reason: str`` fields.

    ``to_dict()`` gives ``status``, ``reason``, then every other field in declaration order.
    A field with ``metadata={"json": False}`` is left out (large arrays, Drake objects);
    a subclass may extend the dict by overriding :meth:`extra_dict`.
    """

    status: Status
    reason: str

    @property
    def ok(self) -> bool:
        return Status(self.status) is Status.OK

    @property
    def exit_code(self) -> int:
        """0 when ok, 1 when the run finished but the result is not ok (README's rule)."""
        return 0 if self.ok else 1

    def extra_dict(self) -> dict:
        return {}

    def to_dict(self) -> dict:
        out: dict[str, Any] = {"status": Status(self.status).value, "reason": self.reason}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            if f.name in out or not f.metadata.get("json", True):
                continue
            out[f.name] = jsonable(getattr(self, f.name))
        out.update(jsonable(self.extra_dict()))
        return out


def worst(statuses) -> Status:
    """The least ok of several statuses (ok < colliding < unreachable < infeasible < invalid <
    failed), for results made of parts; OK for none."""
    order = list(Status)
    found = [Status(s) for s in statuses]
    return max(found, key=order.index) if found else Status.OK
