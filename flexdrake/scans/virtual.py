"""Virtual terrestrial laser scanner: ray-casts a CAD :class:`~flexdrake.scans.scene.Scene`
from scanner stations into structured scans with exactly known geometry.

Model (per station, scanner axes aligned with world): a row/column grid of rays, rows in
elevation from ``v_max_deg`` down to ``v_min_deg`` (the blind cone under the tripod),
columns in azimuth from ``h_start_deg`` over ``h_fov_deg``; true occlusion by ray casting
(open3d ``RaycastingScene``); returns outside ``[min_range_m, max_range_m]`` are lost;
Gaussian range noise along the ray (``range_noise_m + range_noise_per_m * range``); random
dropouts plus grazing-angle dropouts (probability ramps from 0 at ``grazing_soft_deg`` to 1
at ``grazing_cutoff_deg`` incidence); every ray without a return (out of range, missed or
dropped) is kept as a direction in ``miss_directions``, as a scanner's invalid grid cells
are; intensity = part reflectance x cos(incidence) with a
mild range falloff; colour = part colour.
"""

import dataclasses
import os
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError, SpecError
from flexdrake.progress import bar
from flexdrake.scans.cloud import PointCloud
from flexdrake.scans.scene import DEFAULT_STATIONS, Scene, test_field_scene


@dataclasses.dataclass
class VirtualScanConfig:
    """Scanner model. Angles in degrees (``*_deg``), lengths in metres.

    ``target_points`` > 0 overrides the angular steps: both steps are set equal and chosen
    so that all stations together return about that many points, then the excess is
    dropped at random (an extra dropout) so the total is exact when reachable.
    """

    h_step_deg: float = 0.36
    v_step_deg: float = 0.36
    h_start_deg: float = 0.0
    h_fov_deg: float = 360.0
    v_min_deg: float = -60.0
    v_max_deg: float = 90.0
    min_range_m: float = 0.4
    max_range_m: float = 80.0
    range_noise_m: float = 0.002
    range_noise_per_m: float = 0.0
    dropout_fraction: float = 0.01
    grazing_soft_deg: float = 75.0
    grazing_cutoff_deg: float = 87.0
    intensity: bool = True
    colors: bool = True
    normals: bool = False
    target_points: int = 0

    def validate(self) -> None:
        """Raise SpecError naming the first invalid field."""
        checks = [
            ("h_step_deg", self.h_step_deg > 0, "> 0"),
            ("v_step_deg", self.v_step_deg > 0, "> 0"),
            ("h_fov_deg", 0 < self.h_fov_deg <= 360, "in (0, 360]"),
            ("v_min_deg", -90 <= self.v_min_deg < self.v_max_deg, ">= -90 and < v_max_deg"),
            ("v_max_deg", self.v_max_deg <= 90, "<= 90"),
            ("min_range_m", 0 <= self.min_range_m < self.max_range_m, ">= 0, < max_range_m"),
            ("range_noise_m", self.range_noise_m >= 0, ">= 0"),
            ("range_noise_per_m", self.range_noise_per_m >= 0, ">= 0"),
            ("dropout_fraction", 0 <= self.dropout_fraction < 1, "in [0, 1)"),
            (
                "grazing_cutoff_deg",
                0 < self.grazing_soft_deg <= self.grazing_cutoff_deg <= 90,
                "with 0 < grazing_soft_deg <= grazing_cutoff_deg <= 90",
            ),
            ("target_points", self.target_points >= 0, ">= 0"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise SpecError(
                    f"VirtualScanConfig.{name} = {getattr(self, name)!r}: expected {expected}"
                )

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(elevation (rows,), azimuth (cols,)) of the ray grid, radians."""
        rows = int(np.floor((self.v_max_deg - self.v_min_deg) / self.v_step_deg + 1e-9)) + 1
        el = np.radians(self.v_max_deg - self.v_step_deg * np.arange(rows))
        if self.h_fov_deg >= 360.0 - 1e-9:
            cols = max(1, round(360.0 / self.h_step_deg))
        else:
            cols = int(np.floor(self.h_fov_deg / self.h_step_deg + 1e-9)) + 1
        az = np.radians(self.h_start_deg + self.h_step_deg * np.arange(cols))
        return el, az


@dataclasses.dataclass
class TestFieldSpec:
    """What ``scans/test_field.yaml`` holds: stations, seed, point count, scanner model."""

    __test__ = False  # not a pytest class

    seed: int = 0
    n_points: int = 50_000
    stations: list[list[float]] = dataclasses.field(
        default_factory=lambda: [list(s) for s in DEFAULT_STATIONS]
    )
    scanner: VirtualScanConfig = dataclasses.field(default_factory=VirtualScanConfig)


class _Caster:
    """An open3d raycasting scene of the parts; geometry id -> part index."""

    def __init__(self, scene: Scene):
        import open3d as o3d

        self.o3d = o3d
        self.names = list(scene)
        self.rcs = o3d.t.geometry.RaycastingScene()
        self.part_of_geometry = {}
        for i, name in enumerate(self.names):
            mesh = scene[name]
            gid = self.rcs.add_triangles(
                o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)),
            )
            self.part_of_geometry[int(gid)] = i

    def check_stations(self, stations: np.ndarray) -> None:
        """Raise InputError if a station lies inside a solid part."""
        occupied = self.rcs.compute_occupancy(
            self.o3d.core.Tensor(stations.astype(np.float32)), nsamples=3
        ).numpy()
        for k in np.flatnonzero(occupied > 0.5):
            raise InputError(
                f"stations[{k}] = {stations[k].tolist()}: inside a solid part of the scene"
            )

    def cast(self, origin: np.ndarray, dirs: np.ndarray, progress=None, chunk: int = 400_000):
        """(t (n,), normal (n, 3), part (n,) int, -1 where missed) of rays from origin, cast
        in chunks of ``chunk`` rays (``progress.update(n)`` after each, when given)."""
        rays = np.empty((len(dirs), 6), np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = dirs
        t_parts, gid_parts, n_parts = [], [], []
        for start in range(0, max(len(rays), 1), chunk):
            out = self.rcs.cast_rays(self.o3d.core.Tensor(rays[start : start + chunk]))
            t_parts.append(out["t_hit"].numpy().astype(np.float64))
            gid_parts.append(out["geometry_ids"].numpy().astype(np.int64))
            n_parts.append(out["primitive_normals"].numpy().astype(np.float64))
            if progress is not None:
                progress.update(len(t_parts[-1]))
        t, gid, normals = (np.concatenate(a) for a in (t_parts, gid_parts, n_parts))
        lut = np.full(max(self.part_of_geometry) + 2, -1, np.int64)
        for g, p in self.part_of_geometry.items():
            lut[g] = p
        part = np.where(np.isfinite(t), lut[np.clip(gid, 0, len(lut) - 2)], -1)
        return t, normals, part


def _directions(el: np.ndarray, az: np.ndarray) -> np.ndarray:
    """(rows * cols, 3) unit ray directions, row-major (row = elevation)."""
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    d = np.empty((len(el), len(az), 3))
    d[..., 0] = ce * np.cos(az)[None, :]
    d[..., 1] = ce * np.sin(az)[None, :]
    d[..., 2] = se
    return d.reshape(-1, 3)


def _stations(stations) -> np.ndarray:
    st = np.asarray(stations, dtype=float)
    if st.ndim == 1:
        st = st[None, :]
    if st.ndim != 2 or st.shape[1] != 3 or len(st) == 0 or not np.isfinite(st).all():
        raise InputError(f"stations: expected (k, 3) finite positions in metres, got {st.shape}")
    return st


def scan_labelled(
    scene: Scene,
    stations,
    config: VirtualScanConfig | None = None,
    seed: int = 0,
) -> tuple[list[PointCloud], list[np.ndarray]]:
    """Like :func:`scan`, also returning per point the index of the part it hit
    (into ``list(scene)``), one (n_i,) int array per station."""
    config = VirtualScanConfig() if config is None else config
    config.validate()
    st = _stations(stations)
    # one step for the set-up (ray-casting scene, point budget), one per station scanned
    with bar(total=len(st) + 1, desc="virtual scan", unit="step") as progress:
        caster = _Caster(scene)
        caster.check_stations(st)
        target = config.target_points
        if target > 0:
            config = _steps_for_target(caster, st, config, seed)
        progress.update(1)
        for _attempt in range(4):
            clouds, labels = [], []
            for k, origin in enumerate(st):
                rng = np.random.default_rng([seed, k])
                cloud, part = _scan_station(caster, scene, origin, config, rng, k)
                clouds.append(cloud)
                labels.append(part)
                if _attempt == 0:
                    progress.update(1)
            total = sum(len(c) for c in clouds)
            if target <= 0 or total >= target:
                break
            # too few: refine both steps by the shortfall (points ~ 1 / step^2) and rescan
            shrink = 0.98 * np.sqrt(total / target) if total else 0.5
            config = dataclasses.replace(
                config,
                h_step_deg=config.h_step_deg * shrink,
                v_step_deg=config.v_step_deg * shrink,
            )
    if target > 0:
        clouds, labels = _trim(clouds, labels, target, seed)
    return clouds, labels


def scan(
    scene: Scene,
    stations,
    config: VirtualScanConfig | None = None,
    seed: int = 0,
) -> list[PointCloud]:
    """Simulate one structured scan per station.

    Parameters
    ----------
    scene : Scene of watertight parts in world, metres
    stations : (k, 3) float, metres, scanner origins in world (e.g. 1.5 m tripods)
    config : VirtualScanConfig (defaults if None)
    seed : int; the same seed gives the same scans

    Returns
    -------
    list of PointCloud in world, one per station, with ``scanner_position_W``,
    ``grid_shape`` (rows, cols), ``grid_index`` (n, 2), intensity and colours.
    """
    return scan_labelled(scene, stations, config, seed)[0]


def _scan_station(caster, scene, origin, config, rng, k):
    el, az = config.grid()
    dirs = _directions(el, az)
    t, normals, part = caster.cast(origin, dirs)
    hit = (part >= 0) & (t >= config.min_range_m) & (t <= config.max_range_m)
    cos_inc = np.abs(np.einsum("ij,ij->i", normals, dirs))
    inc = np.degrees(np.arccos(np.clip(cos_inc, 0.0, 1.0)))
    ramp = (inc - config.grazing_soft_deg) / max(
        config.grazing_cutoff_deg - config.grazing_soft_deg, 1e-9
    )
    p_drop = np.clip(ramp, 0.0, 1.0)
    p_drop = 1.0 - (1.0 - p_drop) * (1.0 - config.dropout_fraction)
    keep = hit & (rng.random(len(t)) >= p_drop)
    idx = np.flatnonzero(keep)
    # no return: nothing within range, or a dropout (a real scanner cannot tell which)
    miss = np.flatnonzero(~keep)
    r_true = t[idx]
    sigma = config.range_noise_m + config.range_noise_per_m * r_true
    r = r_true + rng.normal(size=len(idx)) * sigma
    pts = origin + r[:, None] * dirs[idx]
    rows, cols = np.divmod(idx, len(az))
    parts = part[idx]
    names = caster.names
    intensity = colors = n_out = None
    if config.intensity or config.colors:
        albedo = np.array([scene.appearance(n)[1] for n in names])
        rgb = np.array([scene.appearance(n)[0] for n in names])
    if config.intensity:
        intensity = albedo[parts] * cos_inc[idx] / (1.0 + (r_true / 30.0) ** 2)
        intensity = np.clip(intensity + rng.normal(scale=0.01, size=len(idx)), 0.0, 1.0)
    if config.colors:
        colors = rgb[parts]
    if config.normals:
        n_out = (
            normals[idx]
            * np.where(np.einsum("ij,ij->i", normals[idx], dirs[idx]) > 0, -1, 1)[:, None]
        )
    cloud = PointCloud(
        points=pts,
        normals=n_out,
        colors=colors,
        intensity=intensity,
        scanner_position_W=origin.copy(),
        grid_shape=(len(el), len(az)),
        grid_index=np.column_stack([rows, cols]),
        source=f"virtual station {k}",
        miss_directions=dirs[miss],
        miss_grid_index=np.column_stack(np.divmod(miss, len(az))),
        max_range_m=config.max_range_m,
    )
    return cloud, parts


def _steps_for_target(caster, st, config, seed) -> VirtualScanConfig:
    """Equal h/v steps for about ``config.target_points`` points, estimated from a coarse
    pass (yield per ray), then a 3 % margin so that trimming reaches the exact count."""
    coarse = dataclasses.replace(config, h_step_deg=1.0, v_step_deg=1.0, target_points=0)
    el, az = coarse.grid()
    hits = 0
    for k, origin in enumerate(st):
        rng = np.random.default_rng([seed, k, 1])
        cloud, _ = _scan_station(caster, Scene(), origin, _plain(coarse), rng, k)
        hits += len(cloud)
    rays = len(st) * len(el) * len(az)
    if hits == 0:
        raise InputError("virtual scan: no ray from any station hits the scene")
    yield_per_ray = hits / rays
    area_deg2 = (config.v_max_deg - config.v_min_deg) * config.h_fov_deg  # rows*cols*step^2
    rays_needed = 1.03 * config.target_points / yield_per_ray / len(st)
    step = float(np.sqrt(area_deg2 / rays_needed))
    return dataclasses.replace(config, h_step_deg=step, v_step_deg=step)


def _plain(config):
    return dataclasses.replace(config, intensity=False, colors=False, normals=False)


def _trim(clouds, labels, target, seed):
    total = sum(len(c) for c in clouds)
    if total <= target:
        return clouds, labels
    rng = np.random.default_rng([seed, 99])
    keep = np.zeros(total, bool)
    keep[rng.choice(total, size=target, replace=False)] = True
    # the no-return rays are thinned in the same proportion (their own random stream, so
    # the points are those of a scan without misses)
    miss_rng = np.random.default_rng([seed, 98])
    fraction = target / total
    out_c, out_l, start = [], [], 0
    for c, lab in zip(clouds, labels, strict=True):
        m = keep[start : start + len(c)]
        c2 = c.select(m)
        if c.miss_directions is not None and len(c.miss_directions):
            n_m = len(c.miss_directions)
            pick = np.sort(miss_rng.choice(n_m, size=round(n_m * fraction), replace=False))
            c2 = dataclasses.replace(
                c2,
                miss_directions=c.miss_directions[pick],
                miss_grid_index=None if c.miss_grid_index is None else c.miss_grid_index[pick],
            )
        out_c.append(c2)
        out_l.append(lab[m])
        start += len(c)
    return out_c, out_l


def generate_test_field(
    n_points: int, seed: int = 0, config: VirtualScanConfig | None = None, stations=None
) -> list[PointCloud]:
    """Scans of :func:`~flexdrake.scans.scene.test_field_scene` from the default three
    stations (or ``stations``), ``n_points`` in total (exact), reproducible by ``seed``."""
    if int(n_points) <= 0:
        raise InputError(f"n_points = {n_points}: expected a positive point count")
    config = VirtualScanConfig() if config is None else config
    config = dataclasses.replace(config, target_points=int(n_points))
    st = DEFAULT_STATIONS if stations is None else stations
    return scan(test_field_scene(), st, config, seed=seed)


def load_spec(path: str | os.PathLike | None = None, overrides: str | None = None) -> TestFieldSpec:
    """A :class:`TestFieldSpec` from YAML (defaults, then ``path``, then ``overrides``)."""
    from flexdrake.config import load_typed

    spec = load_typed(TestFieldSpec, filename=path, overrides=overrides)
    spec.scanner.validate()
    _stations(spec.stations)
    return spec


def generate_from_spec(spec: TestFieldSpec) -> list[PointCloud]:
    """Scans of the test field as described by ``spec`` (``n_points`` 0: the spec's steps)."""
    if spec.n_points < 0:
        raise InputError(
            f"TestFieldSpec.n_points = {spec.n_points}: expected a positive point count "
            "(or 0: the scanner's own steps)"
        )
    config = spec.scanner
    if spec.n_points > 0:
        config = dataclasses.replace(config, target_points=int(spec.n_points))
    return scan(test_field_scene(), spec.stations, config, seed=spec.seed)


def default_spec_path() -> Path:
    """``scans/test_field.yaml`` in the repository checkout."""
    return Path(__file__).resolve().parents[2] / "scans" / "test_field.yaml"
