"""Configuration of the environment mesher: :class:`MeshConfig` and its presets.

Angles typed by the user are in degrees (fields named ``*_deg``); everything else is SI.
"""

from __future__ import annotations

import dataclasses
import math

from flexdrake.errors import SpecError

#: Preset name -> (vertex budget, face budget). ``pc``: real time on a PC; ``mobile``: a tablet.
PRESETS: dict[str, tuple[int, int]] = {
    "pc": (1_000_000, 2_000_000),
    "mobile": (100_000, 200_000),
}

KS_RANGE = (10, 1000)


@dataclasses.dataclass
class MeshConfig:
    """Parameters of :func:`flexdrake.environment.mesh_cloud`.

    Attributes
    ----------
    ks : int
        Number of nearest neighbours of each point (Ks), 10..1000, default 50. They give the
        distance-weighted normal (PCA) and the candidates of the local triangulation.
    theta_t_min_deg, theta_t_max_deg : float
        Every triangle angle must lie in [theta_t_min, theta_t_max] (defaults 10 and 120 degrees,
        as in PCL's greedy projection triangulation).
    theta_n_max_deg : float
        Adjacent faces whose normals differ by less than this are merged into one planar face
        (default 5 degrees).
    theta_s_max_deg : float
        A neighbour whose normal differs from the point's normal by more than this is not a
        triangulation candidate (default 45 degrees; stops bridging across thin walls).
    mu : float
        Largest triangle edge, as a multiple of the local point spacing (default 3.0; the local
        spacing of a point is the median distance to its 6 nearest neighbours).
    fan_candidates : int
        The nearest ``min(ks, fan_candidates)`` neighbours are tried for the fan around a point
        (default 24); the others only weigh into the normal.
    consensus : int
        A triangle is kept when at least this many of its 3 vertices propose it (1..3, default 2).
    fill_gap : float
        Holes of the triangulation whose diameter is at most this many times the local point
        spacing (the one ``mu`` multiplies) are filled (default 3.0: the longest edge the
        triangulation itself accepts; 0 disables); see :mod:`flexdrake.environment.fill`.
        Larger openings (a doorway) stay open.
    fill_max_m : float
        No face the fill stage adds has an edge (or a filled hole a diameter) longer than
        this, metres (default 0.06, about the gaps a scan leaves at 10**6 points in a room;
        0: no cap). At low densities, where the spacing alone would allow more, it keeps
        the fill from bridging a real gap (a pipe 15 cm from a wall).
    shadow_max_m : float
        Holes of the mesh no wider than this, metres, that no scanner ray crosses are closed
        after the merge (default 0.25; 0 disables): the shadow of a pipe on the wall behind
        it, a grazing strip along a crease, the back of a pipe up to 250 mm across that
        faces away from every station (closed by arcs that go on with the pipe's seen
        surface). The width is that of the widest disc in the hole, so a long, narrow strip
        counts as narrow. Only space the scan did not see is filled: a doorway, seen
        through, stays open; holes the scanner saw into are left to ``fill_gap``. Needs the
        scanner positions (points without one are not used as rays; with none, nothing is
        closed); see :mod:`flexdrake.environment.shadow`.
    shadow_flat_max_m : float
        Flat holes (every rim vertex within ``shadow.FLAT_TOL_M``, 10 mm, of one plane) up to
        this wide, metres, are closed by the shadow stage under the same rule, no ray
        crossing them (default 3.0; 0: none wider than ``shadow_max_m``): the floor under a
        station's blind cone that no other station sees, the side of a cabinet or a tank
        that faces away from every station, a wall strip behind a cabinet. A doorway, seen
        through, stays open.
    mend_rounds : int
        Rounds of mending agreed triangles that break the angle bounds by dropping the point
        that forces them and triangulating its neighbours again (default 0: off). One round
        closes most sliver holes (boundary edges -80 % on the test field) but the dropped
        points raise the deviation (pump room p99 17 -> 30 mm), hence off by default.
    target_points : int
        Subsample by voxels to about this many points when the cleaned cloud has more
        (default 10**6).
    voxel_m : float
        Fixed voxel size in metres; 0 (default) chooses it from ``target_points``.
    regularise : float
        A cloud that needs no subsampling is averaged by voxels of this many times its median
        nearest-neighbour spacing (default 2.0; 0 disables): scan lines are dense along and
        sparse across, and the regular sampling lowers the p99 deviation on real scans
        (pump room 16.7 -> 11.6 mm, hall 21 -> 3.4 cm, room_scan1 67 -> 14 cm).
    outlier_k : int
        Neighbours used by the statistical outlier test (default 8; at most ``ks``).
    outlier_ratio : float
        A point is an outlier when its mean distance to its ``outlier_k`` nearest neighbours
        is more than this many times the median of the same over those neighbours (default
        2.0; 0 disables). Local, so that sparsely scanned regions are kept (a global mean +
        3 sigma test dropped 2 % of the test field, all real points, and left holes).
    preset : str
        ``pc`` (<= 10**6 vertices) or ``mobile`` (<= 10**5 vertices).
    face_budget : int
        Most faces of the output; 0 (default) takes the preset's budget.
    merge : bool
        Run the planar merge stage (default True).
    deviation_samples : int
        Input points sampled to measure the deviation of the mesh (default 200000).
    neighbours : str
        ``auto`` (the kd-tree: measured faster than the grid path here), ``kdtree``, or
        ``grid`` (a window of a single structured scan's row/column grid; no subsampling).
    """

    ks: int = 50
    theta_t_min_deg: float = 10.0
    theta_t_max_deg: float = 120.0
    theta_n_max_deg: float = 5.0
    theta_s_max_deg: float = 45.0
    mu: float = 3.0
    fan_candidates: int = 24
    consensus: int = 2
    mend_rounds: int = 0
    fill_gap: float = 3.0
    fill_max_m: float = 0.06
    shadow_max_m: float = 0.25
    shadow_flat_max_m: float = 3.0
    target_points: int = 1_000_000
    voxel_m: float = 0.0
    regularise: float = 2.0
    outlier_k: int = 8
    outlier_ratio: float = 2.0
    preset: str = "pc"
    face_budget: int = 0
    merge: bool = True
    deviation_samples: int = 200_000
    neighbours: str = "auto"

    def validate(self) -> None:
        """Raise :class:`SpecError` naming the first invalid field:
        ``MeshConfig.field = value: expected ...``."""
        lo, hi = KS_RANGE

        def num(x) -> bool:
            return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)

        def integer(x) -> bool:
            return isinstance(x, int) and not isinstance(x, bool)

        checks = [
            ("ks", integer(self.ks) and lo <= self.ks <= hi, f"an integer in {lo}..{hi}"),
            (
                "theta_t_min_deg",
                num(self.theta_t_min_deg) and 0.0 <= self.theta_t_min_deg < 60.0,
                "a number in [0, 60) degrees",
            ),
            (
                "theta_t_max_deg",
                num(self.theta_t_max_deg) and 60.0 < self.theta_t_max_deg < 180.0,
                "a number in (60, 180) degrees",
            ),
            (
                "theta_n_max_deg",
                num(self.theta_n_max_deg) and 0.0 <= self.theta_n_max_deg < 90.0,
                "a number in [0, 90) degrees",
            ),
            (
                "theta_s_max_deg",
                num(self.theta_s_max_deg) and 0.0 < self.theta_s_max_deg <= 90.0,
                "a number in (0, 90] degrees",
            ),
            ("mu", num(self.mu) and self.mu >= 1.0, "a number >= 1"),
            (
                "fan_candidates",
                integer(self.fan_candidates) and 3 <= self.fan_candidates <= 1000,
                "an integer in 3..1000",
            ),
            ("consensus", self.consensus in (1, 2, 3) and integer(self.consensus), "1, 2 or 3"),
            (
                "mend_rounds",
                integer(self.mend_rounds) and 0 <= self.mend_rounds <= 10,
                "an integer in 0..10",
            ),
            (
                "fill_gap",
                num(self.fill_gap) and 0.0 <= self.fill_gap <= 10.0,
                "a number in [0, 10] (0 disables)",
            ),
            (
                "fill_max_m",
                num(self.fill_max_m) and self.fill_max_m >= 0.0,
                "a length >= 0 in metres (0: no cap)",
            ),
            (
                "shadow_max_m",
                num(self.shadow_max_m) and self.shadow_max_m >= 0.0,
                "a length >= 0 in metres (0 disables)",
            ),
            (
                "shadow_flat_max_m",
                num(self.shadow_flat_max_m) and self.shadow_flat_max_m >= 0.0,
                "a length >= 0 in metres (0: flat holes only up to shadow_max_m)",
            ),
            (
                "target_points",
                integer(self.target_points) and self.target_points >= 100,
                "an integer >= 100",
            ),
            (
                "voxel_m",
                num(self.voxel_m) and self.voxel_m >= 0.0,
                "a length >= 0 in metres (0: automatic)",
            ),
            (
                "regularise",
                num(self.regularise) and 0.0 <= self.regularise <= 10.0,
                "a number in [0, 10] (0 disables)",
            ),
            (
                "outlier_k",
                integer(self.outlier_k) and 2 <= self.outlier_k <= hi,
                f"an integer in 2..{hi}",
            ),
            (
                "outlier_ratio",
                num(self.outlier_ratio) and (self.outlier_ratio == 0 or self.outlier_ratio > 1),
                "a number > 1 (0 disables)",
            ),
            ("preset", self.preset in PRESETS, f"one of {sorted(PRESETS)}"),
            (
                "face_budget",
                integer(self.face_budget) and self.face_budget >= 0,
                "an integer >= 0 (0: the preset's budget)",
            ),
            ("merge", isinstance(self.merge, bool), "true or false"),
            (
                "deviation_samples",
                integer(self.deviation_samples) and self.deviation_samples >= 0,
                "an integer >= 0",
            ),
            (
                "neighbours",
                self.neighbours in ("auto", "kdtree", "grid"),
                "auto, kdtree or grid",
            ),
        ]
        for field, ok, expected in checks:
            if not ok:
                raise SpecError(
                    f"MeshConfig.{field} = {getattr(self, field)!r}: expected {expected}"
                )

    def validated(self) -> MeshConfig:
        """This config after :meth:`validate` (for chaining)."""
        self.validate()
        return self

    @property
    def vertex_budget(self) -> int:
        """Most vertices of the output (from the preset)."""
        return PRESETS[self.preset][0]

    @property
    def faces_max(self) -> int:
        """Most faces of the output: ``face_budget`` or the preset's."""
        return self.face_budget or PRESETS[self.preset][1]
