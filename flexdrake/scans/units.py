"""Length units of scan files and a plausibility check of the extent after reading."""

from __future__ import annotations

import contextlib
import math
import warnings

import numpy as np

from flexdrake.errors import InputError

#: metres per unit.
UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "ft": 0.3048, "in": 0.0254}

#: A scan of a room, plant area or hall has an extent in this range, in metres.
PLAUSIBLE_EXTENT_M = (0.05, 500.0)
#: Typical extent of a terrestrial scan, metres (used to rank other units).
TYPICAL_EXTENT_M = 10.0


def unit_scale(unit: str) -> float:
    """Metres per ``unit`` (one of m, mm, cm, ft, in)."""
    try:
        return UNITS[str(unit).lower()]
    except KeyError:
        raise InputError(f"unit {unit!r}: unknown (expected one of {', '.join(UNITS)})") from None


def likely_unit(extent_m: float, unit: str) -> str | None:
    """The unit that makes ``extent_m`` (the largest bounding-box side, read as ``unit``)
    closest to a typical scan size, if the current unit gives an implausible extent."""
    lo, hi = PLAUSIBLE_EXTENT_M
    if not (extent_m > 0.0) or lo <= extent_m <= hi:
        return None
    raw = extent_m / unit_scale(unit)  # the number in the file
    best, best_err = None, math.inf
    for name, scale in UNITS.items():
        e = raw * scale
        if not lo <= e <= hi:  # (also skips an extent that underflows to 0)
            continue
        err = abs(math.log(e / TYPICAL_EXTENT_M))
        if err < best_err:
            best, best_err = name, err
    return best


#: Beyond this distance from the origin a cloud is not in a robot's frame (georeferenced).
FAR_FROM_ORIGIN_M = 1e4
#: Coordinates beyond this are not a scan at all (a corrupt file or a mis-read format).
ABSURD_COORDINATE_M = 1e7


class ExtentWarning(UserWarning):
    """A cloud's size or position is implausible for a scan read in the given unit."""


def check_extent(points: np.ndarray, unit: str, source: str) -> None:
    """Warn (``warnings.warn``, :class:`ExtentWarning`) if ``points`` ((n, 3) float, metres,
    finite) are implausible for a scan read in ``unit``:

    * coordinates beyond 10,000 km: not a scan (a corrupt file, a wrong format); no unit
      is blamed;
    * an extent outside 5 cm - 500 m: the likely unit is named when one fits;
    * a centre more than 10 km from the origin: georeferenced (survey) coordinates, not the
      robot's frame (then the extent does not hint at a unit).
    """
    if len(points) == 0:
        return
    with np.errstate(over="ignore", invalid="ignore"):
        lo_p, hi_p = points.min(axis=0), points.max(axis=0)
        extent = float(np.max(hi_p - lo_p))
        reach = float(np.max(np.abs(points)))
        centre = float(np.linalg.norm(0.5 * lo_p + 0.5 * hi_p))
    if not np.isfinite(extent) or reach > ABSURD_COORDINATE_M:
        warnings.warn(
            f"{source}: coordinates reach {reach:.3g} m (read as unit={unit!r}): not "
            "plausible for a scan in any unit (a corrupt file, garbage values or a wrong "
            "format?)",
            ExtentWarning,
            stacklevel=3,
        )
        return
    lo, hi = PLAUSIBLE_EXTENT_M
    if centre > FAR_FROM_ORIGIN_M:
        # survey coordinates: the extent says nothing about the unit (outdoor surveys are big)
        warnings.warn(
            f"{source}: its centre is {centre / 1e3:.4g} km from the origin (extent "
            f"{extent:.4g} m): georeferenced survey coordinates, not the robot's frame; crop "
            "and place it (--crop, --transform X Y Z YAW_DEG)",
            ExtentWarning,
            stacklevel=3,
        )
        return
    if not lo <= extent <= hi:
        guess = likely_unit(extent, unit)
        hint = f"; probably in {guess} (pass unit={guess!r})" if guess else ""
        warnings.warn(
            f"{source}: extent {extent:.4g} m read as unit={unit!r} is outside the plausible "
            f"range {lo}-{hi} m for a scan{hint}",
            ExtentWarning,
            stacklevel=3,
        )


#: What an :class:`InputError` from :func:`strict_extent` tells the user to do.
EXTENT_HINT = (
    "give the file's unit (--unit, or unit: in an activity's environment entry: m, mm, cm, "
    "ft, in), or force it (--force, or force: true) to use it as it is"
)


@contextlib.contextmanager
def strict_extent(force: bool = False, hint: str = EXTENT_HINT):
    """Within the block, an :class:`ExtentWarning` (from :func:`check_extent`, while a scan
    or mesh is read) raises :class:`InputError` at once, with ``hint`` added; with ``force``
    it stays a warning. Every reader of world geometry (the environment's files) uses it, so
    a scan read in the wrong unit never becomes a 5 mm room or a 5 km one."""
    if force:
        yield
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error", ExtentWarning)
        try:
            yield
        except ExtentWarning as w:
            raise InputError(f"{w}; {hint}") from None
