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
    outlier_std : float
        A point is an outlier when its mean neighbour distance exceeds the global mean by this
        many standard deviations (default 3.0; 0 disables the test).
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
    target_points: int = 1_000_000
    voxel_m: float = 0.0
    regularise: float = 2.0
    outlier_k: int = 8
    outlier_std: float = 3.0
    preset: str = "pc"
    face_budget: int = 0
    merge: bool = True
    deviation_samples: int = 200_000
    neighbours: str = "auto"

    def validated(self) -> MeshConfig:
        """This config, checked; raises :class:`SpecError` naming the field and valid range."""

        def bad(field, value, expected):
            raise SpecError(f"MeshConfig.{field}: got {value!r}, expected {expected}")

        lo, hi = KS_RANGE
        if not isinstance(self.ks, int) or not lo <= self.ks <= hi:
            bad("ks", self.ks, f"an integer in {lo}..{hi}")
        t0, t1 = self.theta_t_min_deg, self.theta_t_max_deg
        if not (math.isfinite(t0) and 0.0 <= t0 < 60.0):
            bad("theta_t_min_deg", t0, "a number in [0, 60) degrees")
        if not (math.isfinite(t1) and 60.0 < t1 < 180.0):
            bad("theta_t_max_deg", t1, "a number in (60, 180) degrees")
        if not (math.isfinite(self.theta_n_max_deg) and 0.0 <= self.theta_n_max_deg < 90.0):
            bad("theta_n_max_deg", self.theta_n_max_deg, "a number in [0, 90) degrees")
        if not (math.isfinite(self.theta_s_max_deg) and 0.0 < self.theta_s_max_deg <= 90.0):
            bad("theta_s_max_deg", self.theta_s_max_deg, "a number in (0, 90] degrees")
        if not (math.isfinite(self.mu) and self.mu >= 1.0):
            bad("mu", self.mu, "a number >= 1")
        if not 3 <= self.fan_candidates <= 1000:
            bad("fan_candidates", self.fan_candidates, "an integer in 3..1000")
        if self.consensus not in (1, 2, 3):
            bad("consensus", self.consensus, "1, 2 or 3")
        if not 0 <= self.mend_rounds <= 10:
            bad("mend_rounds", self.mend_rounds, "an integer in 0..10")
        if self.target_points < 100:
            bad("target_points", self.target_points, "an integer >= 100")
        if not (math.isfinite(self.voxel_m) and self.voxel_m >= 0.0):
            bad("voxel_m", self.voxel_m, "a length >= 0 in metres (0: automatic)")
        if not (math.isfinite(self.regularise) and 0.0 <= self.regularise <= 10.0):
            bad("regularise", self.regularise, "a number in [0, 10] (0 disables)")
        if not 2 <= self.outlier_k <= hi:
            bad("outlier_k", self.outlier_k, f"an integer in 2..{hi}")
        if not (math.isfinite(self.outlier_std) and self.outlier_std >= 0.0):
            bad("outlier_std", self.outlier_std, "a number >= 0 (0 disables)")
        if self.preset not in PRESETS:
            bad("preset", self.preset, f"one of {sorted(PRESETS)}")
        if self.face_budget < 0:
            bad("face_budget", self.face_budget, "an integer >= 0 (0: the preset's budget)")
        if self.deviation_samples < 0:
            bad("deviation_samples", self.deviation_samples, "an integer >= 0")
        if self.neighbours not in ("auto", "kdtree", "grid"):
            bad("neighbours", self.neighbours, "auto, kdtree or grid")
        return self

    @property
    def vertex_budget(self) -> int:
        """Most vertices of the output (from the preset)."""
        return PRESETS[self.preset][0]

    @property
    def faces_max(self) -> int:
        """Most faces of the output: ``face_budget`` or the preset's."""
        return self.face_budget or PRESETS[self.preset][1]
