"""Length units of scan files and a plausibility check of the extent after reading."""

from __future__ import annotations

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
        err = abs(math.log(e / TYPICAL_EXTENT_M))
        if lo <= e <= hi and err < best_err:
            best, best_err = name, err
    return best


def check_extent(points: np.ndarray, unit: str, source: str) -> None:
    """Warn (``warnings.warn``) if the extent of ``points`` ((n, 3) float, metres) is not
    plausible for a scan read in ``unit``, naming the likely unit."""
    if len(points) == 0:
        return
    extent = float(np.max(points.max(axis=0) - points.min(axis=0)))
    lo, hi = PLAUSIBLE_EXTENT_M
    if lo <= extent <= hi:
        return
    centre = float(np.linalg.norm(0.5 * (points.max(axis=0) + points.min(axis=0))))
    if centre > 1e4 * unit_scale(unit) and extent > hi:
        hint = (
            f"; its centre is {centre:.4g} m from the origin: georeferenced survey coordinates "
            "(e.g. US state plane, often in ft: pass unit='ft'), not a room scan"
        )
    else:
        guess = likely_unit(extent, unit)
        hint = f"; probably in {guess} (pass unit={guess!r})" if guess else ""
    warnings.warn(
        f"{source}: extent {extent:.4g} m read as unit={unit!r} is outside the plausible "
        f"range {lo}-{hi} m for a scan{hint}",
        stacklevel=3,
    )
