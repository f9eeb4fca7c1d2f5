"""Typed configuration: dataclasses loaded from YAML with defaults, then a file, then overrides.

This follows the ``Scenario`` / ``LoadScenario`` pattern of RussTedrake/manipulation and uses
Drake's :func:`pydrake.common.yaml.yaml_load_typed`, which rejects unknown keys. Before Drake
sees the text, :func:`load_typed` parses it and checks it against the schema itself, so that a
syntax error, a truncated file, an unknown key or a value of the wrong type gives one line that
names the file, the line and the field (``spec.yaml:12: field 'arm.joints_per_set' = 'two':
expected an integer``).

Outputs are written with :func:`write_atomic`: a temporary file in the same folder, then a
rename; an existing output file is replaced unless the user made it read-only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
import types
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from flexdrake.errors import InputError, SpecError

T = TypeVar("T")

_YAML_TAG = "tag:yaml.org,2002:"


def load_typed(
    schema: type[T],  # a dataclass without `from __future__ import annotations`
    *,
    filename: str | os.PathLike | None = None,
    data: str | None = None,
    overrides: str | None = None,
    child_name: str | None = None,
) -> T:
    """Load ``schema`` (a dataclass type): its defaults, then ``filename``, then ``data``,
    then ``overrides`` (YAML text).

    Raises :class:`SpecError`, one line naming the file (or ``<data>``/``<overrides>``), the
    line and the field, for a missing or unreadable file, a YAML syntax error (a truncated
    file), a top level that is not a mapping, an unknown key or a value of the wrong type.
    """
    from pydrake.common.yaml import yaml_load_typed

    result = schema()
    sources: list[tuple[str, str]] = []
    if filename is not None:
        path = Path(filename)
        sources.append((str(path), read_yaml_text(path, schema.__name__)))
    if data is not None:
        sources.append(("<data>", data))
    if overrides is not None:
        sources.append(("<overrides>", overrides))
    for where, text in sources:
        if not text.strip():
            if where == "<data>" or where == "<overrides>":
                continue
            raise SpecError(f"{where}: the file is empty (expected a YAML mapping of "
                            f"{schema.__name__} fields)")  # fmt: skip
        node = check_yaml(text, schema, where=where, child_name=child_name)
        if node is None:
            continue  # an empty document (only comments): nothing to change
        try:
            result = yaml_load_typed(
                schema=schema, data=text, defaults=result, child_name=child_name
            )
        except Exception as exc:  # Drake: RuntimeError, AssertionError, TypeError, ValueError
            raise SpecError(f"{where}: {type(exc).__name__}: {exc}") from None
    return result


def read_yaml_text(path: Path, what: str = "the configuration") -> str:
    """The text of a YAML file; :class:`SpecError` naming it when it is missing, a folder,
    unreadable or not text."""
    if not path.exists():
        raise SpecError(f"{path}: file not found (expected a YAML file for {what})")
    if path.is_dir():
        raise SpecError(f"{path}: is a folder (expected a YAML file for {what})")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SpecError(f"{path}: cannot read it ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(
            f"{path}: not a text YAML file (byte {exc.start} is not UTF-8; expected a YAML "
            f"file for {what})"
        ) from None
    if "\x00" in text:
        raise SpecError(f"{path}: not a text YAML file (it holds NUL bytes)")
    return text


def _hint(where: str) -> str:
    suffix = Path(where).suffix.lower()
    if suffix in (".sdf", ".urdf", ".xml", ".world"):
        return (
            f" ({suffix} is an XML model; this option takes a YAML file, e.g. the robot "
            "spec models/flexarm.yaml)"
        )
    if suffix in (".json",):
        return ""
    if suffix and suffix not in (".yaml", ".yml"):
        return f" (a {suffix} file? expected YAML)"
    return ""


def check_yaml(text: str, schema: type, *, where: str = "<data>", child_name: str | None = None):
    """Parse ``text`` and check it against ``schema``; returns the composed root node (None
    for an empty document). Raises :class:`SpecError` naming ``where``, the line and the field."""
    import yaml

    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        n_lines = max(1, len(text.splitlines()))  # the end of the stream: its last line
        line = f":{min(mark.line + 1, n_lines)}" if mark is not None else ""
        problem = exc.problem or exc.context or "syntax error"
        raise SpecError(
            f"{where}{line}: YAML syntax error: {problem}{_hint(where)}"
            + (" (is the file truncated?)" if "end" in problem and "stream" in problem else "")
        ) from None
    except yaml.reader.ReaderError as exc:
        char = exc.character if isinstance(exc.character, str) else chr(exc.character)
        raise SpecError(
            f"{where}: not a text YAML file: character {char!r} at position {exc.position} "
            f"({exc.reason}){_hint(where)}"
        ) from None
    except yaml.YAMLError as exc:
        first = next((s.strip() for s in str(exc).splitlines() if s.strip()), "error")
        raise SpecError(f"{where}: YAML error: {first}{_hint(where)}") from None
    if root is None:
        return None
    node = root
    prefix = ""
    if child_name is not None:
        node = _child(root, child_name, where)
        prefix = f"{child_name}."
    if not isinstance(node, yaml.MappingNode):
        raise SpecError(
            f"{where}:{node.start_mark.line + 1}: expected a mapping of {schema.__name__} fields "
            f"at the top, got {_describe(node)}{_hint(where)}"
        )
    _check_node(node, schema, where, prefix.rstrip("."))
    return root


def _child(root, name: str, where: str):
    import yaml

    if isinstance(root, yaml.MappingNode):
        for k, v in root.value:
            if getattr(k, "value", None) == name:
                return v
    raise SpecError(f"{where}: no top-level key {name!r}")


def _describe(node) -> str:
    import yaml

    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    if node.tag == _YAML_TAG + "null":
        return "nothing (an empty value)"
    return repr(node.value)


def _mapping_items(node):
    """(key node, value node) pairs of a mapping, YAML merge keys (``<<``) expanded."""
    import yaml

    for k, v in node.value:
        if k.tag == _YAML_TAG + "merge" or getattr(k, "value", None) == "<<":
            merged = v.value if isinstance(v, yaml.SequenceNode) else [v]
            for m in merged:
                if isinstance(m, yaml.MappingNode):
                    yield from _mapping_items(m)
            continue
        yield k, v


def _scalar_ok(node, tp) -> bool:
    tag = node.tag.removeprefix(_YAML_TAG)
    if tag == "null":
        return False
    if tp is bool:
        return tag == "bool"
    if tag == "bool":
        return False
    if tp is str:
        return tag == "str"
    if tp is int:
        if tag in ("int", "str"):
            try:
                int(node.value)
                return True
            except ValueError:
                return tag == "int"
        return False
    if tp is float:
        if tag in ("int", "float"):
            return True
        try:
            float(node.value)
            return True
        except ValueError:
            return False
    return True


_EXPECTED = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _check_node(node, tp, where: str, field: str) -> None:
    """Raise SpecError if ``node`` (composed YAML) cannot be a ``tp``. Lenient for types it
    does not know (Drake then decides)."""
    import yaml

    line = f"{where}:{node.start_mark.line + 1}"
    name = f"field {field!r}" if field else "the top level"
    if not node.tag.startswith(_YAML_TAG):
        return  # a Drake variant tag (!Name): leave it to Drake
    if tp is Any or tp is object:
        return
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union or origin is types.UnionType:
        if node.tag == _YAML_TAG + "null" and type(None) in args:
            return
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            _check_node(node, options[0], where, field)
        return
    if dataclasses.is_dataclass(tp):
        if not isinstance(node, yaml.MappingNode):
            raise SpecError(
                f"{line}: {name} = {_describe(node)}: expected a mapping of {tp.__name__} fields"
            )
        try:
            hints = typing.get_type_hints(tp)
        except Exception:
            hints = {}
        names = [f.name for f in dataclasses.fields(tp)]
        for k, v in _mapping_items(node):
            key = getattr(k, "value", None)
            sub = f"{field}.{key}" if field else str(key)
            if not isinstance(key, str) or key not in names:
                raise SpecError(
                    f"{where}:{k.start_mark.line + 1}: unknown field {sub!r} in "
                    f"{tp.__name__} (expected one of: {', '.join(names)})"
                )
            if key in hints:
                _check_node(v, hints[key], where, sub)
        return
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(node, yaml.SequenceNode):
            raise SpecError(f"{line}: {name} = {_describe(node)}: expected a list")
        if args:
            for i, item in enumerate(node.value):
                _check_node(item, args[0], where, f"{field}[{i}]")
        return
    if origin is dict or tp is dict:
        if not isinstance(node, yaml.MappingNode):
            raise SpecError(f"{line}: {name} = {_describe(node)}: expected a mapping")
        if len(args) == 2:
            for k, v in _mapping_items(node):
                _check_node(v, args[1], where, f"{field}.{getattr(k, 'value', '?')}")
        return
    if tp in _EXPECTED:
        if not isinstance(node, yaml.ScalarNode) or not _scalar_ok(node, tp):
            expected = _EXPECTED[tp]
            if tp is str and isinstance(node, yaml.ScalarNode) and node.value:
                expected += f" (YAML reads {node.value!r} as {node.tag.split(':')[-1]}: quote it)"
            raise SpecError(f"{line}: {name} = {_describe(node)}: expected {expected}")


def to_dict(obj: Any) -> Any:
    """A dataclass as plain dicts and lists (for JSON and YAML output)."""
    return dataclasses.asdict(obj)


# --- writing outputs ----------------------------------------------------------------------


def _replaceable(path: str | os.PathLike) -> Path:
    """``path`` as a Path; InputError when a folder stands there or the user made the file
    read-only (no write permission bit, or not writable by this user: it is never replaced,
    even by root)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder (expected an output file name)")
    if path.exists() and (not os.access(path, os.W_OK) or not path.stat().st_mode & 0o222):
        raise InputError(
            f"{path}: the file is read-only; not replacing it (make it writable or choose "
            "another output)"
        )
    return path


def check_output(path: str | os.PathLike) -> Path:
    """Check that ``path`` can be written as an output; create its folder.

    Raises :class:`InputError` (naming ``path``) when it is a folder, when the user made an
    existing file read-only (no write permission bit, or not writable by this user: it is
    never replaced, even by root), or when the folder cannot be created or written."""
    path = _replaceable(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"{path}: cannot create the output folder {path.parent} ({exc.strerror})"
        ) from None
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write into the folder {path.parent} (permission denied)")
    return path


def check_writable(path: str | os.PathLike) -> Path:
    """:func:`check_output` without creating anything: before the work starts, an output that
    could not be written at the end (a read-only file, a folder in its place, a folder that
    cannot be created or written) raises :class:`InputError` naming ``path``."""
    path = _replaceable(path)
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent  # the first folder that exists: the rest would be created
    if not folder.is_dir():
        raise InputError(f"{path}: cannot create the output folder ({folder} is not a folder)")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write into the folder {folder} (permission denied)")
    return path


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """Context manager: yields a temporary path in ``path``'s folder (ending in ``suffix``,
    e.g. the output's extension for writers that pick the format by name); on success it is
    renamed onto ``path``, on failure removed. Errors name ``path``, never the temporary."""
    path = check_output(path)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror})") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        if not tmp.is_file():
            raise InputError(f"{path}: the writer produced no output")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename,
    so that a half-written file is never left behind. An existing file is replaced, unless
    it is read-only (then :class:`InputError`, naming ``path``)."""
    path = Path(path)
    mode = "wb" if isinstance(data, bytes) else "w"
    with atomic_output(path) as tmp, open(tmp, mode) as f:
        f.write(data)
    return path


def write_atomic_with(path: str | os.PathLike, writer: Callable[[Path], Any]) -> Path:
    """Call ``writer(tmp)`` on a temporary path with ``path``'s extension, then rename it
    onto ``path`` (see :func:`atomic_output`)."""
    path = Path(path)
    with atomic_output(path, suffix=path.suffix) as tmp:
        writer(tmp)
    return path
