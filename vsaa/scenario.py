"""Scenario files (TOML): validated, fully resolved descriptions of a dataset (SPEC §3).

A scenario plus its seed fully determines a dataset. Kinds:

``encounter``
    The intruder approaches along a straight path while the own aircraft flies its path; frames are
    samples of the 100 Hz clock (every ``frames.step``-th).
``sweep``
    One frame per grid point over alpha x distance x elevation x azimuth (thesis 1.2/1.3); the camera is
    level, the intruder's wing midpoint sits at the grid point.
``flyover``
    Terrain seen along the own path (rotation study on images).
``calibration``
    Small spheres at known 3D points over the whole image (SPEC §6.1).

Loading validates every key: an unknown key, a wrong type or an out-of-range value raises
:class:`ScenarioError` whose message names the key, the value and what is allowed.
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .aircraft import CESSNA172
from .camera import PRESETS, Camera
from .conventions import RigidTransform, world_from_body_rotation
from .groundtruth import groundtruth_table, level_from_cam_rotation, own_pose_table
from .paths import (
    CameraMount,
    OwnPathOptions,
    Trajectory,
    encounter_from_cpa,
    encounter_from_geometry,
    own_trajectory,
)

__all__ = ["FramePlan", "Scenario", "ScenarioError", "load_scenario", "parse_scenario", "plan_frames"]


class ScenarioError(ValueError):
    """A scenario file that does not validate; the message names key, value and what is allowed."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class CameraSpec(_Model):
    """Camera preset and overrides."""

    preset: Literal["hd1080_50", "wvga_70"] = "hd1080_50"
    scale: float = Field(1.0, gt=0.0, le=4.0, description="resolution scale factor (K scales with it)")
    hfov_deg: float | None = Field(None, gt=0.0, lt=180.0)
    width_px: int | None = Field(None, ge=2, le=16384)
    height_px: int | None = Field(None, ge=2, le=16384)
    cx_px: float | None = None
    cy_px: float | None = None
    mount_roll_deg: float = Field(0.0, ge=-180, le=180)
    mount_pitch_deg: float = Field(0.0, ge=-90, le=90)
    mount_yaw_deg: float = Field(0.0, ge=-180, le=180)

    def build(self) -> Camera:
        base = PRESETS[self.preset]
        over = {k: getattr(self, k) for k in ("hfov_deg", "width_px", "height_px", "cx_px", "cy_px")
                if getattr(self, k) is not None}
        cam = Camera(**{"width_px": base.width_px, "height_px": base.height_px, "hfov_deg": base.hfov_deg,
                        "name": base.name, **over})
        return cam if self.scale == 1.0 else cam.scaled(self.scale)

    def mount(self) -> CameraMount:
        return CameraMount(roll_deg=self.mount_roll_deg, pitch_deg=self.mount_pitch_deg,
                           yaw_deg=self.mount_yaw_deg)


class OwnSpec(_Model):
    """Own-aircraft path (see :class:`vsaa.paths.OwnPathOptions`, whose defaults these are)."""

    kind: Literal["sinusoidal", "zigzag", "straight"] = "straight"
    speed_mps: float = Field(25.0, gt=0.0, le=120.0)
    altitude_m: float = Field(120.0, ge=0.0, le=5000.0)
    duration_s: float = Field(70.0, gt=0.0, le=3600.0)
    rate_hz: float = Field(100.0, gt=0.0, le=1000.0)
    heading_deg: float = Field(0.0, ge=-360, le=360)
    start_n_m: float = 0.0
    start_e_m: float = 0.0
    amplitude_m: float = Field(40.0, ge=0.0, le=2000.0)
    period_s: float = Field(20.0, gt=0.0, le=600.0)
    zigzag_half_angle_deg: float = Field(20.0, gt=0.0, lt=80.0)
    zigzag_leg_s: float = Field(10.0, gt=0.0, le=600.0)
    max_bank_deg: float = Field(30.0, gt=0.0, lt=80.0)
    roll_rate_deg_s: float = Field(30.0, gt=0.0, le=360.0)
    climb_rate_mps: float = Field(0.0, ge=-20.0, le=20.0)
    turbulence_deg: float = Field(0.0, ge=0.0, le=10.0)
    turbulence_tau_s: float = Field(1.0, gt=0.0)

    def options(self, seed: int) -> OwnPathOptions:
        return OwnPathOptions(**self.model_dump(), seed=seed)


class GeometrySpec(_Model):
    """Encounter by initial geometry (at ``t0_s``) in the own aircraft's level frame."""

    range_m: float = Field(1000.0, gt=0.0, le=20000.0)
    azimuth_deg: float = Field(0.0, ge=-180.0, le=180.0)
    elevation_deg: float = Field(3.0, gt=-90.0, lt=90.0)
    rel_heading_deg: float = Field(180.0, ge=-360.0, le=360.0)
    t0_s: float = Field(0.0, ge=0.0)


class CpaSpec(_Model):
    """Encounter by closest point of approach."""

    t_cpa_s: float = Field(..., ge=0.0)
    miss_distance_m: float = Field(..., ge=0.0, le=5000.0)
    miss_angle_deg: float = Field(0.0, ge=-360.0, le=360.0)
    rel_heading_deg: float = Field(180.0, ge=-360.0, le=360.0)


class IntruderSpec(_Model):
    model: Literal["cessna172"] = "cessna172"
    speed_mps: float = Field(50.0, gt=0.0, le=150.0)
    accel_noise_mps2: float = Field(0.0, ge=0.0, le=5.0)
    attitude_jitter_deg: float = Field(0.0, ge=0.0, le=20.0)
    jitter_tau_s: float = Field(0.5, gt=0.0)
    geometry: GeometrySpec | None = None
    cpa: CpaSpec | None = None

    @model_validator(mode="after")
    def _one_of(self):
        if self.geometry is not None and self.cpa is not None:
            raise ValueError("give either [intruder.geometry] or [intruder.cpa], not both")
        return self


class FramesSpec(_Model):
    """Which samples of the 100 Hz clock become frames (encounter, flyover)."""

    start_s: float = Field(0.0, ge=0.0)
    step: int = Field(1, ge=1, le=100000, description="take every step-th sample")
    count: int = Field(10, ge=1, le=1_000_000)


class SweepSpec(_Model):
    """Grid of the sweep kind; distance is along the camera's (level) optical axis, as in thesis 1.2."""

    alpha_deg: list[float] = Field(default_factory=lambda: [-80.0, -60.0, -30.0, 0.0, 30.0, 60.0, 80.0])
    distance_m: list[float] = Field(default_factory=lambda: [1000.0])
    elevation_deg: list[float] = Field(default_factory=lambda: [5.0])
    azimuth_deg: list[float] = Field(default_factory=lambda: [10.0])
    attitude_jitter_deg: float = Field(0.0, ge=0.0, le=20.0)

    @model_validator(mode="after")
    def _ranges(self):
        checks = {"alpha_deg": (-90.0, 90.0), "distance_m": (1.0, 20000.0), "elevation_deg": (-60.0, 60.0),
                  "azimuth_deg": (-80.0, 80.0)}
        for key, (lo, hi) in checks.items():
            vals = getattr(self, key)
            if not vals:
                raise ValueError(f"sweep.{key}: empty list; give at least one value")
            for v in vals:
                if not lo <= v <= hi:
                    raise ValueError(f"sweep.{key}: {v!r} is out of range; allowed [{lo}, {hi}]")
        return self


class CalibrationSpec(_Model):
    """Calibration-target spheres (SPEC §6.1)."""

    n_targets: int = Field(60, ge=1, le=2000)
    radius_px_min: float = Field(3.0, gt=0.5, le=50.0)
    radius_px_max: float = Field(6.0, gt=0.5, le=50.0)
    depth_min_m: float = Field(40.0, gt=1.0)
    depth_max_m: float = Field(120.0, gt=1.0)
    frames: int = Field(1, ge=1, le=100)
    margin_px: float = Field(12.0, ge=0.0)

    @model_validator(mode="after")
    def _order(self):
        if self.radius_px_min > self.radius_px_max:
            raise ValueError(f"calibration.radius_px_min: {self.radius_px_min} > radius_px_max "
                             f"{self.radius_px_max}")
        if self.depth_min_m > self.depth_max_m:
            raise ValueError(f"calibration.depth_min_m: {self.depth_min_m} > depth_max_m {self.depth_max_m}")
        return self


class SceneSpec(_Model):
    """World around the aircraft (interpreted by the renderer)."""

    terrain: bool = True
    terrain_size_m: float = Field(6000.0, gt=100.0, le=60000.0)
    terrain_offset_n_m: float = Field(0.0, description="DEM crop centre offset from the DEM centre")
    terrain_offset_e_m: float = 0.0
    terrain_relief_scale: float = Field(1.0, ge=0.0, le=5.0, description="vertical exaggeration of the DEM")
    micro_relief_m: float = Field(1.5, ge=0.0, le=50.0)
    objects_per_km2: float = Field(40.0, ge=0.0, le=5000.0)
    sun_elevation_deg: float = Field(40.0, ge=-10.0, le=90.0)
    sun_azimuth_deg: float = Field(150.0, ge=-360.0, le=360.0, description="clockwise from north")
    sky: Literal["nishita_single", "nishita_multiple"] = "nishita_multiple"
    clouds: bool = False
    haze: float = Field(0.0, ge=0.0, le=1.0)


class RenderSpec(_Model):
    engine: Literal["cycles"] = "cycles"
    device: Literal["cpu", "gpu"] = "cpu"
    samples: int = Field(16, ge=1, le=8192)
    adaptive_sampling: bool = True
    denoise: Literal["none", "fast", "oidn"] = "fast"
    threads: int = Field(0, ge=0, le=1024, description="0 = all cores")
    seed: int | None = Field(None, description="Cycles seed; default: the scenario seed")


class PostprocessSpec(_Model):
    """Camera model applied after rendering (recorded in metadata)."""

    enabled: bool = True
    full_well_e: float = Field(8000.0, gt=0.0, description="electrons at white (shot noise)")
    read_noise_e: float = Field(4.0, ge=0.0)
    vignetting: float = Field(0.15, ge=0.0, le=1.0, description="relative fall-off at the image corner")
    motion_blur: bool = False
    shutter_s: float = Field(0.002, gt=0.0, le=0.1)
    jpeg_quality: int = Field(0, ge=0, le=100, description="0 = PNG, no JPEG compression")


class Scenario(_Model):
    """A complete scenario. ``seed`` drives noise, random scenes and the renderer's sampler."""

    kind: Literal["encounter", "sweep", "flyover", "calibration"]
    name: str = Field("scenario", min_length=1, max_length=100, pattern=r"^[A-Za-z0-9._-]+$")
    description: str = ""
    seed: int = Field(0, ge=0, le=2**31 - 1)
    camera: CameraSpec = Field(default_factory=CameraSpec)
    own: OwnSpec = Field(default_factory=OwnSpec)
    intruder: IntruderSpec = Field(default_factory=IntruderSpec)
    frames: FramesSpec = Field(default_factory=FramesSpec)
    sweep: SweepSpec = Field(default_factory=SweepSpec)
    calibration: CalibrationSpec = Field(default_factory=CalibrationSpec)
    scene: SceneSpec = Field(default_factory=SceneSpec)
    render: RenderSpec = Field(default_factory=RenderSpec)
    postprocess: PostprocessSpec = Field(default_factory=PostprocessSpec)

    @model_validator(mode="after")
    def _frames_fit(self):
        if self.kind in ("encounter", "flyover"):
            last_s = self.frames.start_s + (self.frames.count - 1) * self.frames.step / self.own.rate_hz
            if last_s > self.own.duration_s + 1e-9:
                raise ValueError(f"frames: the last frame at {last_s:.3f} s lies beyond own.duration_s="
                                 f"{self.own.duration_s}; allowed start_s + (count-1)*step/rate_hz <= duration_s")
        return self

    def resolved(self) -> dict:
        """Every value, defaults filled in (what datasets record)."""
        return self.model_dump(mode="json")

    def with_overrides(self, **sections) -> Scenario:
        """A copy with some fields replaced, e.g. ``with_overrides(render={"samples": 4})``; revalidated."""
        data = self.model_dump()
        for key, val in sections.items():
            if isinstance(val, dict):
                data[key] = {**data[key], **val}
            else:
                data[key] = val
        return parse_scenario(data, source="overrides")


def _format_errors(exc: ValidationError, source: str) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            parts.append(f"{loc}: unknown key (value {err['input']!r}); check the spelling")
        elif err["type"] == "missing":
            parts.append(f"{loc}: required key is missing")
        elif err["type"].startswith("literal"):
            parts.append(f"{loc}: {err['input']!r} is not allowed; {msg.lower()}")
        elif err["type"] == "value_error":
            parts.append(f"{loc}: {msg}" if loc != "(top level)" else msg)
        else:
            parts.append(f"{loc}: {err.get('input')!r} is not allowed; {msg.lower()}")
    return f"{source}: " + "; ".join(parts)


def parse_scenario(data: dict, source: str = "scenario") -> Scenario:
    """Validate a scenario dict; raises :class:`ScenarioError` (one line)."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_format_errors(exc, source)) from None


def load_scenario(path) -> Scenario:
    """Load and validate a TOML scenario file."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return parse_scenario(data, source=str(path))


# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FramePlan:
    """Everything the renderer and the evaluation need per frame, in float64.

    Attributes
    ----------
    scenario : Scenario
    camera : Camera
    mount : CameraMount
    t_s : (F,) ndarray
    cam_from_world : list of F RigidTransform
        OpenCV camera from NED world.
    intruder_world_from_body : list of F RigidTransform, or None (flyover, calibration)
    groundtruth : pandas.DataFrame
        SPEC §5 ``groundtruth.csv`` (own columns only for flyover and calibration).
    targets : pandas.DataFrame or None
        Calibration spheres: target_id, n_m, e_m, d_m, radius_m.
    targets_px : pandas.DataFrame or None
        frame, target_id, u, v (projection of each centre).
    own, intruder : Trajectory or None
        The full 100 Hz trajectories behind encounter / flyover frames.
    sample_index : (F,) int ndarray or None
        Sample of the trajectory behind each frame.
    """

    scenario: Scenario
    camera: Camera
    mount: CameraMount
    t_s: np.ndarray
    cam_from_world: list
    intruder_world_from_body: list | None
    groundtruth: pd.DataFrame
    targets: pd.DataFrame | None = None
    targets_px: pd.DataFrame | None = None
    own: Trajectory | None = None
    intruder: Trajectory | None = None
    sample_index: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return len(self.t_s)


def _sample_indices(sc: Scenario) -> np.ndarray:
    f = sc.frames
    start = round(f.start_s * sc.own.rate_hz)
    return start + f.step * np.arange(f.count)


def _plan_trajectory(sc: Scenario, camera: Camera, mount: CameraMount) -> FramePlan:
    own = own_trajectory(sc.own.options(sc.seed))
    idx = _sample_indices(sc)
    cfw = [own.cam_from_world(int(i), mount) for i in idx]
    euler = np.stack([own.roll_rad[idx], own.pitch_rad[idx], own.yaw_rad[idx]], -1)
    intr, iwb = None, None
    if sc.kind == "encounter":
        spec = sc.intruder
        kw = {"speed_mps": spec.speed_mps, "accel_noise_mps2": spec.accel_noise_mps2,
              "attitude_jitter_deg": spec.attitude_jitter_deg, "jitter_tau_s": spec.jitter_tau_s, "seed": sc.seed + 1}
        if spec.cpa is not None:
            c = spec.cpa
            intr = encounter_from_cpa(own, t_cpa_s=c.t_cpa_s, miss_distance_m=c.miss_distance_m,
                                      miss_angle_deg=c.miss_angle_deg, rel_heading_deg=c.rel_heading_deg, **kw)
        else:
            g = spec.geometry or GeometrySpec()
            t0 = int(np.clip(round(g.t0_s * sc.own.rate_hz), 0, len(own) - 1))
            intr = encounter_from_geometry(own, range_m=g.range_m, azimuth_deg=g.azimuth_deg,
                                           elevation_deg=g.elevation_deg, rel_heading_deg=g.rel_heading_deg,
                                           t0_index=t0, **kw)
        iwb = [intr.world_from_body(int(i)) for i in idx]
    gt = groundtruth_table(own.t_s[idx], own.pos_ned_m[idx], euler, cfw, iwb, camera)
    return FramePlan(sc, camera, mount, own.t_s[idx], cfw, iwb, gt, own=own, intruder=intr, sample_index=idx)


def _plan_sweep(sc: Scenario, camera: Camera, mount: CameraMount) -> FramePlan:
    """Level camera at the origin's altitude, heading north; intruder wing midpoint at each grid point."""
    sw = sc.sweep
    R_wb_own = world_from_body_rotation(0.0, 0.0, 0.0)
    C = np.array([0.0, 0.0, -sc.own.altitude_m])
    own_wb = RigidTransform(R_wb_own, C)
    cfw_one = (own_wb @ mount.body_from_cam).inverse()
    R_wl = cfw_one.inverse().R @ level_from_cam_rotation(cfw_one.inverse().R).T  # world_from_level
    cam_yaw = float(np.arctan2(R_wl[1, 2], R_wl[0, 2]))
    rng = np.random.default_rng(sc.seed)
    mid_body = CESSNA172.wing_midpoint_body_m()
    cfw, iwb, t = [], [], []
    grid = list(itertools.product(sw.alpha_deg, sw.distance_m, sw.elevation_deg, sw.azimuth_deg))
    for k, (alpha, dist, el, az) in enumerate(grid):
        lat = dist * np.tan(np.radians(az))
        up = np.hypot(dist, lat) * np.tan(np.radians(el))
        m_level = np.array([lat, -up, dist])       # level camera frame: x right, y down, z forward
        mid_w = R_wl @ m_level + C
        # alpha = fold(camera_yaw - intruder_yaw); choose the approaching heading.
        yaw_i = cam_yaw + np.pi - np.radians(alpha)
        jit = (rng.normal(0, np.radians(sw.attitude_jitter_deg), 3) if sw.attitude_jitter_deg > 0
               else np.zeros(3))
        R_i = world_from_body_rotation(jit[0], jit[1], yaw_i + jit[2])
        iwb.append(RigidTransform(R_i, mid_w - R_i @ mid_body))
        cfw.append(cfw_one)
        t.append(float(k))
    t = np.asarray(t)
    pos = np.repeat(C[None], len(grid), 0)
    gt = groundtruth_table(t, pos, np.zeros((len(grid), 3)), cfw, iwb, camera)
    gt["sweep_alpha_deg"] = [g[0] for g in grid]
    gt["sweep_distance_m"] = [g[1] for g in grid]
    gt["sweep_elevation_deg"] = [g[2] for g in grid]
    gt["sweep_azimuth_deg"] = [g[3] for g in grid]
    return FramePlan(sc, camera, mount, t, cfw, iwb, gt)


def _plan_calibration(sc: Scenario, camera: Camera, mount: CameraMount) -> FramePlan:
    """Spheres at random pixels and depths with 3-6 px projected radius; camera yawed per frame."""
    cal = sc.calibration
    rng = np.random.default_rng(sc.seed)
    W, H = camera.width_px, camera.height_px
    m = cal.margin_px + cal.radius_px_max
    # Rejection sampling: projected discs keep a 2 px gap, so no sphere hides part of another (a partly
    # hidden sphere's mask centroid is not its projected centre).
    u, v, r_px = [], [], []
    for _ in range(200 * cal.n_targets):
        if len(u) == cal.n_targets:
            break
        cu, cv_, cr = rng.uniform(m, W - 1 - m), rng.uniform(m, H - 1 - m), rng.uniform(cal.radius_px_min,
                                                                                     cal.radius_px_max)
        if all(np.hypot(cu - a, cv_ - b) > cr + r + 2.0 for a, b, r in zip(u, v, r_px)):
            u.append(cu)
            v.append(cv_)
            r_px.append(cr)
    if len(u) < cal.n_targets:
        raise ValueError(f"calibration.n_targets: {cal.n_targets} spheres of {cal.radius_px_min}-"
                         f"{cal.radius_px_max} px do not fit without overlap in {W}x{H} px; use fewer")
    u, v, r_px = np.array(u), np.array(v), np.array(r_px)
    depth = rng.uniform(cal.depth_min_m, cal.depth_max_m, cal.n_targets)
    C = np.array([0.0, 0.0, -sc.own.altitude_m])
    cfw0 = (RigidTransform(np.eye(3), C) @ mount.body_from_cam).inverse()
    P_cam = camera.backproject(np.stack([u, v], -1), depth)
    P_w = cfw0.inverse().apply(P_cam)
    radius_m = r_px * depth / camera.fx_px
    targets = pd.DataFrame({"target_id": np.arange(1, cal.n_targets + 1), "n_m": P_w[:, 0], "e_m": P_w[:, 1],
                            "d_m": P_w[:, 2], "radius_m": radius_m})
    cfw, rows, t = [], [], []
    for f in range(cal.frames):
        # Later frames: small camera rotations about its own centre (targets stay in view).
        if f == 0:
            c = cfw0
        else:
            ang = rng.uniform(-0.01, 0.01, 3)
            dR = world_from_body_rotation(*ang)
            c = RigidTransform(dR @ cfw0.R, dR @ cfw0.t)
        cfw.append(c)
        proj = camera.project_world(P_w, c)
        for tid, (uu, vv) in zip(targets.target_id, proj.uv):
            rows.append({"frame": f, "target_id": int(tid), "u": uu, "v": vv})
        t.append(float(f))
    t = np.asarray(t)
    gt = own_pose_table(t, np.repeat(C[None], len(t), 0), np.zeros((len(t), 3)))
    return FramePlan(sc, camera, mount, t, cfw, None, gt, targets=targets, targets_px=pd.DataFrame(rows))


def plan_frames(scenario: Scenario) -> FramePlan:
    """Resolve a scenario into per-frame poses and ground truth (pure Python, float64)."""
    camera = scenario.camera.build()
    mount = scenario.camera.mount()
    if scenario.kind in ("encounter", "flyover"):
        return _plan_trajectory(scenario, camera, mount)
    if scenario.kind == "sweep":
        return _plan_sweep(scenario, camera, mount)
    return _plan_calibration(scenario, camera, mount)
