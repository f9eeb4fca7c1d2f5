"""The exception hierarchy. Every error flexdrake raises on purpose derives from
:class:`FlexdrakeError`, so that callers (and the CLI) can catch one type.

Messages name the file, field or value at fault and what was expected.
"""


class FlexdrakeError(Exception):
    """Root of all flexdrake errors."""


class SpecError(FlexdrakeError, ValueError):
    """A configuration or robot spec is invalid; the message names the field."""


class InputError(FlexdrakeError, ValueError):
    """Bad user input: a file, an array or a value; the message names it."""


class ScanError(InputError):
    """A scan or mesh file cannot be read or holds no usable data."""


class ScheduleError(InputError):
    """A schedule file or value is invalid; the message names the file, line or activity."""
