"""Settings of the collision world: :class:`WorldConfig`, loaded from YAML with
:func:`flexdrake.config.load_typed` (defaults < file < explicit arguments).

This module has no ``from __future__ import annotations``: Drake's ``yaml_load_typed`` reads
the real field types.
"""

import dataclasses
import math
import os

from flexdrake.errors import SpecError


@dataclasses.dataclass
class WorldConfig:
    """Settings of :func:`flexdrake.world.build_world` (SI).

    margin_m : safety margin; a configuration whose clearance is below it is colliding
    grid_m : distance-field spacing h
    leaf_overshoot_m : how far the finest robot spheres may stick out of the primitives
    root_size_m : size of the coarsest sphere cells
    band_m : exact node values within this distance of the surface (0: margin + the
        largest leaf radius + 2 h, so that clearances up to the margin + 2 h stay within
        ``deviation_bound_m``)
    floor_band_m : the crawler ignores the environment below this height (< 0: the spec's
        ``crawler.floor_clearance_m``)
    horizon_m : room clearances below this are refined to the leaves (above it the reported
        clearance is still a valid lower bound, just looser)
    self_horizon_m : robot-robot distances are computed up to this; a larger self clearance
        is reported as this value with ``self_clearance_is_bound = true`` (">= value")
    verify_spacing_m : sample spacing of the exact verifier on the robot's surfaces
    limit_tol : a position may exceed its joint limit by this much (rad or m) and still be
        within the limits (solvers stop within ~1e-6 of a bound)
    threads : worker threads of check_many (0: all cores)
    max_nodes : largest distance-field grid
    chunk : configurations per work item of check_many
    unknown : ``unsafe`` (space no scanner saw is not free), ``free`` (surfaces only) or ""
        (unsafe when the environment holds scans with stations)
    known_free_clearance_m : around a known-free configuration (the start pose), this much
        more is marked known free
    """

    margin_m: float = 0.02
    grid_m: float = 0.025
    leaf_overshoot_m: float = 0.01
    root_size_m: float = 0.4
    band_m: float = 0.0
    floor_band_m: float = -1.0
    horizon_m: float = 0.3
    self_horizon_m: float = 0.1
    verify_spacing_m: float = 0.005
    limit_tol: float = 1e-6
    threads: int = 0
    max_nodes: int = 60_000_000
    chunk: int = 1024
    unknown: str = ""
    known_free_clearance_m: float = 0.2

    @classmethod
    def load(cls, filename: str | os.PathLike | None = None, overrides: str | None = None):
        """Defaults, then the YAML file ``filename``, then ``overrides`` (YAML text);
        validated. Unknown keys and bad values raise :class:`SpecError` naming them."""
        import yaml

        from flexdrake.config import load_typed

        try:
            config = load_typed(cls, filename=filename, overrides=overrides)
        except yaml.YAMLError as exc:
            where = filename if filename is not None else "<overrides>"
            line = str(exc).replace("\n", " ")
            raise SpecError(f"{where}: not valid YAML for WorldConfig ({line})") from None
        config.validate()
        return config

    def validate(self) -> "WorldConfig":
        """Raise :class:`SpecError` naming ``WorldConfig.field = value: expected ...`` for
        the first bad field; returns self."""

        def bad(name, expected):
            raise SpecError(f"WorldConfig.{name} = {getattr(self, name)!r}: expected {expected}")

        def number(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                bad(name, "a finite number")
            return float(v)

        for name in (
            "grid_m",
            "leaf_overshoot_m",
            "root_size_m",
            "horizon_m",
            "self_horizon_m",
            "verify_spacing_m",
        ):
            if number(name) <= 0:
                bad(name, "a positive length (m)")
        for name in ("margin_m", "band_m", "limit_tol"):
            if number(name) < 0:
                bad(name, ">= 0")
        number("floor_band_m")
        if number("known_free_clearance_m") < 0:
            bad("known_free_clearance_m", ">= 0 m")
        if self.unknown not in ("", "unsafe", "free"):
            bad("unknown", "'unsafe', 'free' or '' (unsafe for scans with stations)")
        for name, low in (("threads", 0), ("max_nodes", 1), ("chunk", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                bad(name, f"an integer >= {low}")
        return self
