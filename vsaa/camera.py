"""Pinhole camera model: presets, intrinsics, CPAR, projection and measurement conditions (SPEC §2-3).

Pixel convention (see :mod:`vsaa.conventions`): integer (u, v) are pixel centres, the image spans
[-0.5, W-0.5] x [-0.5, H-0.5]; a centred principal point is ``((W-1)/2, (H-1)/2)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .conventions import RigidTransform, uv_inside_image

__all__ = ["MEASUREMENT_CONDITIONS", "PRESETS", "Camera", "Projection", "measure", "preset", "preset_of"]


@dataclass(frozen=True, kw_only=True)
class Camera:
    """A pinhole camera with square pixels unless ``fy_px`` is given.

    Parameters
    ----------
    width_px, height_px : int
        Image size.
    hfov_deg : float
        Horizontal field of view (edge to edge of the image area), 0 < hfov < 180.
    cx_px, cy_px : float or None
        Principal point; ``None`` centres it at ``(W-1)/2``, ``(H-1)/2``.
    fy_px : float or None
        Vertical focal length; ``None`` means square pixels (``fy = fx``).
    name : str
        Preset name or a free label, recorded in datasets.
    """

    width_px: int
    height_px: int
    hfov_deg: float
    cx_px: float | None = None
    cy_px: float | None = None
    fy_px: float | None = None
    name: str = "custom"

    def __post_init__(self):
        for field in ("width_px", "height_px"):
            val = getattr(self, field)
            if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or val < 2:
                raise ValueError(f"{field}: {val!r} is not allowed; expected an integer >= 2")
        if not (0.0 < float(self.hfov_deg) < 180.0):
            raise ValueError(f"hfov_deg: {self.hfov_deg!r} is not allowed; expected 0 < hfov_deg < 180")
        if self.fy_px is not None and not float(self.fy_px) > 0:
            raise ValueError(f"fy_px: {self.fy_px!r} is not allowed; expected > 0")

    # -- intrinsics -------------------------------------------------------------------------------
    @property
    def fx_px(self) -> float:
        """``fx = (W/2) / tan(HFOV/2)``."""
        return (self.width_px / 2.0) / np.tan(np.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        return self.fx_px if self.fy_px is None else float(self.fy_px)

    @property
    def cx(self) -> float:
        return (self.width_px - 1) / 2.0 if self.cx_px is None else float(self.cx_px)

    @property
    def cy(self) -> float:
        return (self.height_px - 1) / 2.0 if self.cy_px is None else float(self.cy_px)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix."""
        return np.array([[self.fx_px, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def vfov_deg(self) -> float:
        return float(2 * np.degrees(np.arctan((self.height_px / 2.0) / self.fy)))

    @property
    def cpar_deg_per_px(self) -> float:
        """Average camera pixel angular resolution, ``HFOV / W`` (deg/px)."""
        return self.hfov_deg / self.width_px

    @property
    def cpar_centre_deg_per_px(self) -> float:
        """Angular size of the centre pixel, ``atan(1 / fx)`` (deg/px)."""
        return float(np.degrees(np.arctan(1.0 / self.fx_px)))

    def scaled(self, factor: float) -> Camera:
        """The same lens on a sensor with ``factor`` times the pixels in each direction.

        Resolution and ``K`` scale together (HFOV kept); a custom principal point is scaled about the
        image edge so it stays at the same place in the field of view.
        """
        if not float(factor) > 0:
            raise ValueError(f"factor: {factor!r} is not allowed; expected > 0")
        w = max(2, round(self.width_px * factor))
        h = max(2, round(self.height_px * factor))
        sx, sy = w / self.width_px, h / self.height_px
        return dataclasses.replace(
            self, width_px=w, height_px=h,
            cx_px=None if self.cx_px is None else (self.cx_px + 0.5) * sx - 0.5,
            cy_px=None if self.cy_px is None else (self.cy_px + 0.5) * sy - 0.5,
            fy_px=None if self.fy_px is None else self.fy_px * sy,
            name=f"{self.name}@x{factor:g}")

    def to_dict(self) -> dict:
        """Everything needed to rebuild the camera, plus derived K and CPAR (for metadata)."""
        return {"name": self.name, "width_px": self.width_px, "height_px": self.height_px,
                "hfov_deg": self.hfov_deg, "cx_px": self.cx, "cy_px": self.cy, "fx_px": self.fx_px,
                "fy_px": self.fy, "K": self.K.tolist(), "cpar_deg_per_px": self.cpar_deg_per_px,
                "cpar_centre_deg_per_px": self.cpar_centre_deg_per_px}

    # -- projection -------------------------------------------------------------------------------
    def project(self, points_cam) -> Projection:
        """Project points given in the camera (OpenCV) frame.

        Parameters
        ----------
        points_cam : (N, 3) or (3,) ndarray, metres

        Returns
        -------
        Projection
            ``uv`` (N, 2) (NaN behind the camera), ``in_front`` (N,), ``in_image`` (N,), ``depth_m`` (N,).
        """
        X = np.atleast_2d(np.asarray(points_cam, dtype=np.float64))
        if X.shape[-1] != 3:
            raise ValueError(f"points_cam: expected shape (N, 3), got {np.shape(points_cam)}")
        z = X[:, 2]
        in_front = z > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(in_front, self.fx_px * X[:, 0] / z + self.cx, np.nan)
            v = np.where(in_front, self.fy * X[:, 1] / z + self.cy, np.nan)
        uv = np.stack([u, v], -1)
        in_image = in_front & uv_inside_image(np.nan_to_num(uv, nan=-1e9), self.width_px, self.height_px)
        return Projection(uv=uv, in_front=in_front, in_image=in_image, depth_m=z)

    def project_world(self, points_world, cam_from_world: RigidTransform) -> Projection:
        """Project world (NED) points through ``cam_from_world``."""
        return self.project(cam_from_world.apply(np.atleast_2d(points_world)))

    def backproject(self, uv, depth_m=None) -> np.ndarray:
        """Rays (or points) in the camera frame for pixels.

        Parameters
        ----------
        uv : (N, 2) ndarray
        depth_m : None or float or (N,) ndarray
            None returns rays with z = 1; otherwise points at that depth (z, not range).

        Returns
        -------
        (N, 3) ndarray
        """
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        if uv.shape[-1] != 2:
            raise ValueError(f"uv: expected shape (N, 2), got {uv.shape}")
        rays = np.stack([(uv[:, 0] - self.cx) / self.fx_px, (uv[:, 1] - self.cy) / self.fy,
                         np.ones(len(uv))], -1)
        if depth_m is None:
            return rays
        return rays * np.asarray(depth_m, dtype=np.float64).reshape(-1, 1)


@dataclass(frozen=True)
class Projection:
    """Result of :meth:`Camera.project`: pixels and why a point may not be seen."""

    uv: np.ndarray
    in_front: np.ndarray
    in_image: np.ndarray
    depth_m: np.ndarray

    @property
    def visible(self) -> np.ndarray:
        return self.in_image


PRESETS = {
    # Thesis 1.x camera.
    "hd1080_50": Camera(width_px=1920, height_px=1080, hfov_deg=50.0, name="hd1080_50"),
    # The thesis' micro camera: assumed WVGA with a ~70 deg lens (its K was never published).
    "wvga_70": Camera(width_px=752, height_px=480, hfov_deg=70.0, name="wvga_70"),
}


def preset_of(camera: Camera) -> str | None:
    """The preset a camera *is*: its ``name`` when that is a preset with the same image size and field of view,
    else None: a custom camera, a scaled preset (named ``<preset>@x<factor>``), or a preset with its size or field
    of view overridden (which keeps the preset's name). What is calibrated per camera (the detection chain's
    noise, the tracker's inflation of it) is looked up by this."""
    if not isinstance(camera, Camera):
        raise TypeError(f"camera: expected vsaa.camera.Camera, got {type(camera).__name__}")
    base = PRESETS.get(camera.name)
    if base is None or (camera.width_px, camera.height_px) != (base.width_px, base.height_px):
        return None
    return camera.name if abs(float(camera.hfov_deg) - float(base.hfov_deg)) <= 1e-9 else None


def preset(name: str, scale: float = 1.0) -> Camera:
    """A preset camera, optionally scaled (see :meth:`Camera.scaled`)."""
    if name not in PRESETS:
        raise ValueError(f"camera preset: {name!r} is not known; allowed: {sorted(PRESETS)}")
    cam = PRESETS[name]
    return cam if scale == 1.0 else cam.scaled(scale)


MEASUREMENT_CONDITIONS = ("exact", "subpixel", "rounded", "rounded_noisy")
Condition = Literal["exact", "subpixel", "rounded", "rounded_noisy"]


def measure(uv, condition: Condition, *, sigma_px: float = 0.5, seed=None) -> np.ndarray:
    """Turn exact projections into the measurements of the studies.

    Parameters
    ----------
    uv : (..., 2) ndarray
        Exact pixel coordinates.
    condition : {'exact', 'subpixel', 'rounded', 'rounded_noisy'}
        ``exact``: unchanged. ``subpixel``: plus zero-mean Gaussian noise of ``sigma_px`` (a sub-pixel
        feature detector). ``rounded``: rounded to the nearest pixel centre (an integer detector).
        ``rounded_noisy``: noise first, then rounding (a noisy detector on a pixel grid).
    sigma_px : float
        Standard deviation of the noise, pixels (default 0.5, as in thesis 2.3).
    seed : int, numpy Generator or None
        Seed of the noise; the same seed gives the same measurements.

    Returns
    -------
    ndarray, same shape as ``uv``
    """
    if condition not in MEASUREMENT_CONDITIONS:
        raise ValueError(f"condition: {condition!r} is not known; allowed: {list(MEASUREMENT_CONDITIONS)}")
    if not sigma_px >= 0:
        raise ValueError(f"sigma_px: {sigma_px!r} is not allowed; expected >= 0")
    uv = np.asarray(uv, dtype=np.float64)
    if condition == "exact":
        return uv.copy()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if condition == "rounded":
        return np.round(uv)
    noisy = uv + rng.normal(0.0, sigma_px, size=uv.shape)
    return noisy if condition == "subpixel" else np.round(noisy)
