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

import functools
import itertools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import UnionType
from typing import Literal, Union, get_args, get_origin

import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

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


# Generic ceiling on the magnitude of any numeric field whose own bounds leave a side open: a value
# beyond it is a typo or an attack (1e300 overflows later, far from the key), never a scenario.
NUMBER_ABS_MAX = 1.0e6
MAX_IMAGE_SIDE_PX = 16384


def _numeric_bounds(info) -> tuple[float, float, bool, bool]:
    """(lo, hi, lo_strict, hi_strict) of a field: its own ge/gt/le/lt, else -/+ NUMBER_ABS_MAX."""
    lo, hi, lo_strict, hi_strict = -NUMBER_ABS_MAX, NUMBER_ABS_MAX, False, False
    for m in info.metadata:
        if getattr(m, "ge", None) is not None:
            lo, lo_strict = float(m.ge), False
        if getattr(m, "gt", None) is not None:
            lo, lo_strict = float(m.gt), True
        if getattr(m, "le", None) is not None:
            hi, hi_strict = float(m.le), False
        if getattr(m, "lt", None) is not None:
            hi, hi_strict = float(m.lt), True
    return lo, hi, lo_strict, hi_strict


def _field_types(annotation) -> tuple[set, bool]:
    """The scalar types a field accepts and whether it is a list of them."""
    origin = get_origin(annotation)
    if origin is list:
        inner, _ = _field_types(get_args(annotation)[0])
        return inner, True
    if origin in (Union, UnionType):
        acc = set()
        for a in get_args(annotation):
            acc |= _field_types(a)[0]
        return acc, False
    if origin is Literal:
        return {type(a) for a in get_args(annotation)}, False
    return ({annotation} if isinstance(annotation, type) else set()), False


def _check_number(value, types: set, bounds) -> str | None:
    """Why ``value`` is not an acceptable number for a field of ``types`` (None when it is)."""
    numeric = bool(types & {int, float})
    if isinstance(value, bool):
        return None if bool in types else f"{value!r} is not allowed; expected a number, not a boolean"
    if isinstance(value, (int, float)):
        if not numeric:
            if bool in types:
                return f"{value!r} is not allowed; expected true or false, not a number"
            return None  # let pydantic name the right type
        if isinstance(value, float) and not math.isfinite(value):
            return f"{value!r} is not allowed; expected a finite number"
        if float not in types and isinstance(value, float) and not value.is_integer():
            return None  # pydantic says "expected an integer"
        lo, hi, lo_s, hi_s = bounds
        if (value < lo or (lo_s and value == lo)) or (value > hi or (hi_s and value == hi)):
            return (f"{value!r} is not allowed; expected {'>' if lo_s else '>='} {lo:g} and "
                    f"{'<' if hi_s else '<='} {hi:g}")
        return None
    if isinstance(value, str) and numeric and str not in types:
        return f"{value!r} is not allowed; expected a number, not a string"
    if isinstance(value, str) and types == {bool}:
        return f"{value!r} is not allowed; expected true or false, not a string"
    return None


class _Model(BaseModel):
    """Base of every scenario section: unknown keys are errors, and every numeric field is checked
    generically (finite, a number and not a boolean or a string, within its bounds or within
    +-NUMBER_ABS_MAX where it has none), so fields added later get the same rules."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    @field_validator("*", mode="before")
    @classmethod
    def _finite_bounded_numbers(cls, value, info):
        field = cls.model_fields[info.field_name]
        types, is_list = _field_types(field.annotation)
        if not types & {int, float, bool}:
            return value
        bounds = _numeric_bounds(field)
        if is_list and isinstance(value, list):
            for k, v in enumerate(value):
                why = _check_number(v, types, bounds)
                if why:
                    raise ValueError(f"item {k}: {why}")
            return value
        why = _check_number(value, types, bounds)
        if why:
            raise ValueError(why)
        return value


class CameraSpec(_Model):
    """Camera preset and overrides."""

    preset: Literal["hd1080_50", "wvga_70"] = "hd1080_50"
    scale: float = Field(1.0, gt=0.0, le=4.0, description="resolution scale factor (K scales with it)")
    hfov_deg: float | None = Field(None, gt=0.0, lt=180.0)
    width_px: int | None = Field(None, ge=2, le=16384)
    height_px: int | None = Field(None, ge=2, le=16384)
    cx_px: float | None = Field(None, description="principal point, unscaled pixels; inside the image")
    cy_px: float | None = Field(None, description="principal point, unscaled pixels; inside the image")
    mount_roll_deg: float = Field(0.0, ge=-180, le=180)
    mount_pitch_deg: float = Field(0.0, ge=-90, le=90)
    mount_yaw_deg: float = Field(0.0, ge=-180, le=180)

    @model_validator(mode="after")
    def _sizes_after_scaling(self):
        # Limits apply to the image actually rendered, i.e. after ``scale``.
        base = PRESETS[self.preset]
        w0 = self.width_px if self.width_px is not None else base.width_px
        h0 = self.height_px if self.height_px is not None else base.height_px
        for key, v0 in (("width_px", w0), ("height_px", h0)):
            v = round(v0 * self.scale)
            if not 2 <= v <= MAX_IMAGE_SIDE_PX:
                raise ValueError(f"{key} * scale = {v0} * {self.scale:g} = {v} px is not allowed; expected "
                                 f"2..{MAX_IMAGE_SIDE_PX} px after scaling")
        for key, val, n in (("cx_px", self.cx_px, w0), ("cy_px", self.cy_px, h0)):
            if val is not None and not -0.5 <= val <= n - 0.5:
                raise ValueError(f"{key} = {val!r} is not allowed; expected inside the image, "
                                 f"[-0.5, {n - 0.5:g}] px (before scaling)")
        return self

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
    """Own-aircraft path (see :class:`vsaa.paths.OwnPathOptions`, whose defaults these are).

    ``altitude_ref`` says what ``altitude_m`` is measured from: "agl" (default) — above the ground at
    the scenario origin, i.e. above the NED origin (SPEC §2; what older files meant); "msl" — above
    mean sea level, converted with the origin's elevation (FlightGear terrain only: a real place). The
    path is flown at that constant height whatever the terrain below; the renderer warns where it
    comes within 50 m of the ground.
    """

    kind: Literal["sinusoidal", "zigzag", "straight"] = "straight"
    speed_mps: float = Field(25.0, gt=0.0, le=120.0)
    altitude_m: float = Field(120.0, ge=0.0, le=9000.0)
    altitude_ref: Literal["agl", "msl"] = "agl"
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
    turbulence_tau_s: float = Field(1.0, gt=0.0, le=600.0)

    def options(self, seed: int, origin_elevation_m: float = 0.0) -> OwnPathOptions:
        """Path options; ``origin_elevation_m`` (the NED origin above MSL) converts an "msl" altitude."""
        kw = self.model_dump(exclude={"altitude_ref"})
        kw["altitude_m"] = self.height_above_origin_m(origin_elevation_m)
        return OwnPathOptions(**kw, seed=seed)

    def height_above_origin_m(self, origin_elevation_m: float = 0.0) -> float:
        """The path's height above the NED origin (metres, float64)."""
        return float(self.altitude_m - origin_elevation_m) if self.altitude_ref == "msl" else float(self.altitude_m)


class GeometrySpec(_Model):
    """Encounter by initial geometry (at ``t0_s``) in the own aircraft's level frame."""

    range_m: float = Field(1000.0, gt=0.0, le=20000.0)
    azimuth_deg: float = Field(0.0, ge=-180.0, le=180.0)
    elevation_deg: float = Field(3.0, gt=-90.0, lt=90.0)
    rel_heading_deg: float = Field(180.0, ge=-360.0, le=360.0)
    t0_s: float = Field(0.0, ge=0.0, le=3600.0)


class CpaSpec(_Model):
    """Encounter by closest point of approach."""

    t_cpa_s: float = Field(..., ge=0.0, le=3600.0)
    miss_distance_m: float = Field(..., ge=0.0, le=5000.0)
    miss_angle_deg: float = Field(0.0, ge=-360.0, le=360.0)
    rel_heading_deg: float = Field(180.0, ge=-360.0, le=360.0)


def c172p_liveries() -> list[str]:
    """Names of the FlightGear c172p liveries: "default" (the model's own textures) and
    ``assets.c172p.LIVERIES`` (a static list; no asset cache needed to validate a scenario)."""
    from assets.c172p import DEFAULT_LIVERY, LIVERIES

    return [DEFAULT_LIVERY, *sorted(n for n in LIVERIES if n != DEFAULT_LIVERY)]


class IntruderSpec(_Model):
    """The intruder. ``model``: "c172p" (FlightGear's Cessna 172P mesh, the thesis simulator's aircraft,
    its mesh is the ground-truth geometry) or "cessna172" (the hand-built mesh of SPEC §3's nominal
    dimensions). ``livery``: one of FlightGear's c172p liveries (c172p only)."""

    model: Literal["c172p", "cessna172"] = "c172p"
    livery: str = Field("default", min_length=1, max_length=80)
    speed_mps: float = Field(50.0, gt=0.0, le=150.0)
    accel_noise_mps2: float = Field(0.0, ge=0.0, le=5.0)
    attitude_jitter_deg: float = Field(0.0, ge=0.0, le=20.0)
    jitter_tau_s: float = Field(0.5, gt=0.0, le=600.0)
    geometry: GeometrySpec | None = None
    cpa: CpaSpec | None = None

    @model_validator(mode="after")
    def _one_of(self):
        if self.geometry is not None and self.cpa is not None:
            raise ValueError("give either [intruder.geometry] or [intruder.cpa], not both")
        return self

    @field_validator("livery")
    @classmethod
    def _known_livery(cls, value, info):
        model = info.data.get("model")
        if model == "c172p":
            names = c172p_liveries()
            if value not in names:
                raise ValueError(f"{value!r} is not allowed; expected one of {names}")
        elif model is not None and value != "default":
            raise ValueError(f"{value!r} is not allowed with model {model!r}; liveries exist for model "
                             "'c172p' only (use 'default')")
        return value

    def aircraft(self):
        """The :class:`vsaa.aircraft.AircraftGeometry` whose wingtips are the ground truth."""
        from . import aircraft

        return aircraft.C172P if self.model == "c172p" else aircraft.CESSNA172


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
    depth_min_m: float = Field(40.0, gt=1.0, le=100000.0)
    depth_max_m: float = Field(120.0, gt=1.0, le=100000.0)
    frames: int = Field(1, ge=1, le=100)
    margin_px: float = Field(12.0, ge=0.0, le=1000.0)

    @model_validator(mode="after")
    def _order(self):
        if self.radius_px_min > self.radius_px_max:
            raise ValueError(f"calibration.radius_px_min: {self.radius_px_min} > radius_px_max "
                             f"{self.radius_px_max}")
        if self.depth_min_m > self.depth_max_m:
            raise ValueError(f"calibration.depth_min_m: {self.depth_min_m} > depth_max_m {self.depth_max_m}")
        return self


TERRAIN_KINDS = ("flightgear", "dem", "none")


class SceneSpec(_Model):
    """World around the aircraft (interpreted by the renderer).

    ``terrain``:
      "flightgear" (default) — FlightGear's real scenery (SimGear BTG tiles, landclass photo textures)
      at ``location`` (an ICAO airport code, default "PHNL", Honolulu) or at ``origin_lat_deg`` /
      ``origin_lon_deg``; tiles within ``scenery_radius_m`` of the camera path, an ocean beyond;
      "dem" — the USGS DEM of SPEC §3, textured with FlightGear's landclass photo textures
      (``dem_texture = "procedural"``: the first renderer's flat-colour land cover and scatter);
      "none" (or "off") — a flat ground plane at height 0.
      Booleans of older scenario files keep their geometry: ``true`` -> "dem", ``false`` -> "none"
      (add ``dem_texture = "procedural"`` for the old look as well).
    The NED origin is on the ground at the scenario origin (SPEC §2): its height above mean sea level
    is the ground elevation there (the airport's published elevation for an ICAO ``location``).
    """

    terrain: Literal["flightgear", "dem", "none"] = "flightgear"
    location: str | None = Field(None, min_length=3, max_length=8, pattern=r"^[A-Za-z0-9]+$",
                                 description="ICAO airport code of the scenario origin (flightgear)")
    origin_lat_deg: float | None = Field(None, ge=-90.0, le=90.0, description="WGS-84 latitude of the origin")
    origin_lon_deg: float | None = Field(None, ge=-180.0, le=180.0, description="WGS-84 longitude")
    scenery_radius_m: float = Field(12000.0, ge=500.0, le=60000.0,
                                    description="FlightGear tiles within this distance of the camera path")
    season: Literal["summer", "winter"] = "summer"
    dem_texture: Literal["flightgear", "procedural"] = Field(
        "flightgear", description="DEM terrain: FlightGear landclass photo textures, or the procedural land "
        "cover of the first renderer (fields, forest and roads in flat colours, scattered trees and houses)")
    terrain_size_m: float = Field(6000.0, gt=100.0, le=60000.0)
    terrain_offset_n_m: float = Field(0.0, ge=-100000.0, le=100000.0,
                                      description="DEM crop centre offset from the DEM centre")
    terrain_offset_e_m: float = Field(0.0, ge=-100000.0, le=100000.0)
    terrain_relief_scale: float = Field(1.0, ge=0.0, le=5.0, description="vertical exaggeration of the DEM")
    micro_relief_m: float = Field(1.5, ge=0.0, le=50.0)
    objects_per_km2: float = Field(40.0, ge=0.0, le=5000.0)
    sun_elevation_deg: float = Field(40.0, ge=-10.0, le=90.0)
    sun_azimuth_deg: float = Field(150.0, ge=-360.0, le=360.0, description="clockwise from north")
    sky: Literal["nishita_single", "nishita_multiple"] = "nishita_multiple"
    clouds: bool = False
    haze: float = Field(0.0, ge=0.0, le=1.0)

    @field_validator("terrain", mode="before")
    @classmethod
    def _terrain_from_bool(cls, value):
        # older files: terrain = true meant the DEM, false the flat ground plane (same world as before)
        if value is True:
            return "dem"
        if value is False or value == "off":
            return "none"
        return value

    @model_validator(mode="after")
    def _where(self):
        lat, lon = self.origin_lat_deg, self.origin_lon_deg
        if (lat is None) != (lon is None):
            raise ValueError(f"scene.origin_lat_deg / origin_lon_deg: give both or neither (got {lat!r}, {lon!r})")
        if lat is not None and self.location is not None:
            raise ValueError(f"scene.location: {self.location!r} and origin_lat_deg/origin_lon_deg given; "
                             "give one of them")
        if self.terrain != "flightgear" and (lat is not None or self.location is not None):
            raise ValueError(f"scene.location / origin_lat_deg: apply to terrain 'flightgear' only, not "
                             f"{self.terrain!r}")
        return self

    def origin(self) -> dict:
        """Where the scenario origin is: {"icao": code} or {"lat_deg", "lon_deg"} (flightgear terrain)."""
        if self.origin_lat_deg is not None:
            return {"lat_deg": float(self.origin_lat_deg), "lon_deg": float(self.origin_lon_deg)}
        return {"icao": (self.location or "PHNL").upper()}


# OIDN choices of a render (render.settings.apply_pass_sampling); the suite file takes the same ones
Denoise = Literal["none", "fast", "fast_prefilter", "oidn"]


class RenderSpec(_Model):
    engine: Literal["cycles"] = "cycles"
    device: Literal["cpu", "gpu"] = "cpu"
    samples: int = Field(16, ge=1, le=8192)
    adaptive_sampling: bool = True
    denoise: Denoise = "fast"  # fast_prefilter: render/README.md
    threads: int = Field(0, ge=0, le=1024, description="0 = all cores")
    seed: int | None = Field(None, ge=0, le=2**31 - 1, description="Cycles seed; default: the scenario seed")
    # issue 15: "two_pass" renders the whole frame at `samples`/`denoise`, then the intruder's region
    # (ground-truth projection + region_margin_px) at region_samples/region_denoise (render.sampling)
    strategy: Literal["single", "two_pass"] = "single"
    region_samples: int = Field(16, ge=1, le=8192, description="two_pass: samples in the intruder's region")
    region_denoise: Denoise = "fast"
    region_margin_px: float = Field(8.0, ge=0.0, le=512.0, description="two_pass: margin around the projection")


class PostprocessSpec(_Model):
    """Camera model applied after rendering (recorded in metadata)."""

    enabled: bool = True
    full_well_e: float = Field(8000.0, gt=0.0, le=1e7, description="electrons at white (shot noise)")
    read_noise_e: float = Field(4.0, ge=0.0, le=10000.0)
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

    @model_validator(mode="after")
    def _msl_needs_a_place(self):
        if self.own.altitude_ref == "msl" and self.scene.terrain != "flightgear":
            raise ValueError(f"own.altitude_ref: 'msl' is not allowed with scene.terrain "
                             f"{self.scene.terrain!r}; mean sea level needs a real place (terrain 'flightgear')")
        return self

    def origin_elevation_m(self) -> float:
        """The NED origin's height above mean sea level as far as the path is concerned.

        0.0 unless ``own.altitude_ref = "msl"`` (then :meth:`scene_origin_elevation_m`, which reads the
        FlightGear data): an "agl" path never needs the asset cache to be planned.
        """
        if self.own.altitude_ref != "msl":
            return 0.0
        return self.scene_origin_elevation_m()

    def scene_origin_latlon(self) -> tuple[float, float]:
        """WGS-84 (lat, lon) in degrees of the scenario origin (FlightGear terrain; reads its data)."""
        return _resolve_origin(tuple(sorted(self.scene.origin().items())), self.scene.season)[:2]

    def scene_origin_elevation_m(self) -> float:
        """Ground elevation above mean sea level at the scenario origin, from the FlightGear tiles.

        The NED origin lies on that ground (SPEC §2). 0.0 for the DEM and the flat plane.
        """
        if self.scene.terrain != "flightgear":
            return 0.0
        return _resolve_origin(tuple(sorted(self.scene.origin().items())), self.scene.season)[2]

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


@functools.lru_cache(maxsize=16)
def _resolve_origin(origin: tuple, season: str) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, ground elevation m MSL) of a scene origin, from FlightGear's data.

    The elevation is the tile's ground at that point (so the NED origin is on the rendered ground); an
    airport's published elevation is used only where its tile has no ground at the reference point.
    """
    from assets.fgdata import flightgear_root
    from assets.fgterrain import airport_location, load_terrain

    o = dict(origin)
    root = flightgear_root()
    published = None
    if "icao" in o:
        try:
            lat, lon, published = airport_location(root, o["icao"])
        except (KeyError, LookupError) as exc:
            raise ScenarioError(f"scene.location: {o['icao']!r} is not an airport in the FlightGear data "
                                f"({exc})") from None
    else:
        lat, lon = o["lat_deg"], o["lon_deg"]
    hit = load_terrain(root, lat, lon, 300.0, season).elevation_m(lat, lon)
    if hit.ok:
        return float(lat), float(lon), float(hit.elevation_m)
    if published is not None:
        return float(lat), float(lon), float(published)
    raise ScenarioError(f"scene.origin_lat_deg/origin_lon_deg: no FlightGear ground at ({lat}, {lon}): "
                        f"{hit.reason}")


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
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a text (UTF-8) TOML file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror or exc})") from None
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
    own = own_trajectory(sc.own.options(sc.seed, sc.origin_elevation_m()))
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
    gt = groundtruth_table(own.t_s[idx], own.pos_ned_m[idx], euler, cfw, iwb, camera, sc.intruder.aircraft())
    return FramePlan(sc, camera, mount, own.t_s[idx], cfw, iwb, gt, own=own, intruder=intr, sample_index=idx)


def _plan_sweep(sc: Scenario, camera: Camera, mount: CameraMount) -> FramePlan:
    """Level camera at the origin's altitude, heading north; intruder wing midpoint at each grid point."""
    sw = sc.sweep
    R_wb_own = world_from_body_rotation(0.0, 0.0, 0.0)
    C = np.array([0.0, 0.0, -sc.own.height_above_origin_m(sc.origin_elevation_m())])
    own_wb = RigidTransform(R_wb_own, C)
    cfw_one = (own_wb @ mount.body_from_cam).inverse()
    R_wl = cfw_one.inverse().R @ level_from_cam_rotation(cfw_one.inverse().R).T  # world_from_level
    cam_yaw = float(np.arctan2(R_wl[1, 2], R_wl[0, 2]))
    rng = np.random.default_rng(sc.seed)
    aircraft = sc.intruder.aircraft()
    mid_body = aircraft.wing_midpoint_body_m()
    # A measured mesh's tip-to-tip line can lean off the body y axis (c172p: 0.003 deg): turn the
    # heading by that much so that the ground-truth alpha (from the tips) is the grid value.
    w_body = np.diff(aircraft.wingtips_body_m(), axis=0)[0]
    tip_line_yaw = float(np.arctan2(w_body[0], w_body[1]))
    cfw, iwb, t = [], [], []
    grid = list(itertools.product(sw.alpha_deg, sw.distance_m, sw.elevation_deg, sw.azimuth_deg))
    for k, (alpha, dist, el, az) in enumerate(grid):
        lat = dist * np.tan(np.radians(az))
        up = np.hypot(dist, lat) * np.tan(np.radians(el))
        m_level = np.array([lat, -up, dist])       # level camera frame: x right, y down, z forward
        mid_w = R_wl @ m_level + C
        # alpha = fold(camera_yaw - intruder_yaw); choose the approaching heading.
        yaw_i = cam_yaw + np.pi - np.radians(alpha) + tip_line_yaw
        jit = (rng.normal(0, np.radians(sw.attitude_jitter_deg), 3) if sw.attitude_jitter_deg > 0
               else np.zeros(3))
        R_i = world_from_body_rotation(jit[0], jit[1], yaw_i + jit[2])
        iwb.append(RigidTransform(R_i, mid_w - R_i @ mid_body))
        cfw.append(cfw_one)
        t.append(float(k))
    t = np.asarray(t)
    pos = np.repeat(C[None], len(grid), 0)
    gt = groundtruth_table(t, pos, np.zeros((len(grid), 3)), cfw, iwb, camera, aircraft)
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
    C = np.array([0.0, 0.0, -sc.own.height_above_origin_m(sc.origin_elevation_m())])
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
