"""Typed configuration: dataclasses loaded from YAML with defaults, then a file, then overrides.

This follows the ``Scenario`` / ``LoadScenario`` pattern of RussTedrake/manipulation and uses
Drake's :func:`pydrake.common.yaml.yaml_load_typed`, which rejects unknown keys.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Any, TypeVar

from flexdrake.errors import SpecError

T = TypeVar("T")


def load_typed(
    schema: type[T],  # a dataclass without `from __future__ import annotations`
    *,
    filename: str | os.PathLike | None = None,
    data: str | None = None,
    overrides: str | None = None,
    child_name: str | None = None,
) -> T:
    """Load ``schema`` (a dataclass type): its defaults, then ``filename``, then ``data``,
    then ``overrides`` (YAML text). Unknown keys raise :class:`SpecError` naming the key."""
    from pydrake.common.yaml import yaml_load_typed

    result = schema()
    sources: list[tuple[str, dict[str, Any]]] = []
    if filename is not None:
        path = Path(filename)
        if not path.is_file():
            raise SpecError(f"{path}: file not found (expected a YAML file for {schema.__name__})")
        sources.append((str(path), {"filename": str(path)}))
    if data is not None:
        sources.append(("<data>", {"data": data}))
    if overrides is not None:
        sources.append(("<overrides>", {"data": overrides}))
    for where, kwargs in sources:
        try:
            result = yaml_load_typed(
                schema=schema, defaults=result, child_name=child_name, **kwargs
            )
        except (RuntimeError, AssertionError, TypeError, ValueError) as exc:
            # Drake reports schema problems as RuntimeError (unknown keys) or assertions.
            raise SpecError(f"{where}: {exc}") from exc
    return result


def to_dict(obj: Any) -> Any:
    """A dataclass as plain dicts and lists (for JSON and YAML output)."""
    return dataclasses.asdict(obj)


def write_atomic(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename,
    so that a half-written file is never left behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
