"""Camera model applied after rendering (bpy-free): haze, vignetting, motion blur, noise, JPEG.

The renderer's output is display-referred (AgX view transform, sRGB). The model works in linear light:
``sRGB -> linear``, aerial haze from Blender's mist pass, radial vignetting, an optional linear motion
blur, sensor noise (Poisson shot noise at ``full_well_e`` electrons for white plus Gaussian read noise
in electrons), then back to sRGB, quantised to 8 bits and optionally JPEG-compressed and decoded.
All randomness comes from a generator seeded by (dataset seed, frame), so a frame is reproducible
whatever shard renders it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CameraModel", "apply_camera_model", "linear_to_srgb", "srgb_to_linear"]


@dataclass(frozen=True, kw_only=True)
class CameraModel:
    """Parameters of the post-render camera model (recorded in ``metadata.json``).

    enabled : False returns the rendered image, only quantised to 8 bits.
    full_well_e : electrons at white (shot noise).
    read_noise_e : read noise, electrons RMS.
    vignetting : relative brightness loss at the image corner (``1 - v r^2 / r_corner^2``).
    haze : strength of aerial haze mixed in by the mist factor (0 = none).
    haze_rgb_linear : colour of the haze, linear RGB.
    motion_blur_px : (du, dv) length of a linear motion blur in pixels, or None.
    jpeg_quality : 0 = no JPEG; otherwise JPEG round trip at that quality.
    """

    enabled: bool = True
    full_well_e: float = 8000.0
    read_noise_e: float = 4.0
    vignetting: float = 0.15
    haze: float = 0.0
    haze_rgb_linear: tuple = (0.62, 0.68, 0.78)
    motion_blur_px: tuple | None = None
    jpeg_quality: int = 0

    def __post_init__(self):
        if not self.full_well_e > 0:
            raise ValueError(f"full_well_e: {self.full_well_e!r} is not allowed; expected > 0")
        if not self.read_noise_e >= 0:
            raise ValueError(f"read_noise_e: {self.read_noise_e!r} is not allowed; expected >= 0")
        if not 0 <= self.vignetting <= 1:
            raise ValueError(f"vignetting: {self.vignetting!r} is not allowed; expected 0..1")
        if not 0 <= self.haze <= 1:
            raise ValueError(f"haze: {self.haze!r} is not allowed; expected 0..1")
        if not (isinstance(self.jpeg_quality, int) and 0 <= self.jpeg_quality <= 100):
            raise ValueError(f"jpeg_quality: {self.jpeg_quality!r} is not allowed; expected an integer 0..100")

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["haze_rgb_linear"] = list(self.haze_rgb_linear)
        d["motion_blur_px"] = None if self.motion_blur_px is None else list(self.motion_blur_px)
        return d


def srgb_to_linear(x):
    """sRGB transfer function inverse; x in [0, 1]."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x):
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _motion_blur(img, du, dv):
    import cv2

    L = float(np.hypot(du, dv))
    if L < 0.5:
        return img
    n = int(np.ceil(L)) * 2 + 1
    k = np.zeros((n, n), np.float32)
    c = n // 2
    for s in np.linspace(-0.5, 0.5, 4 * n):
        k[round(c + s * dv), round(c + s * du)] += 1
    k /= k.sum()
    return cv2.filter2D(img.astype(np.float32), -1, k, borderType=cv2.BORDER_REFLECT)


def apply_camera_model(rgb16, mist, model: CameraModel, rng: np.random.Generator) -> np.ndarray:
    """Apply the camera model.

    Parameters
    ----------
    rgb16 : (H, W, 3) uint16 ndarray, display-referred sRGB
    mist : (H, W) float ndarray in [0, 1] (0 near), or None
    model : CameraModel
    rng : numpy Generator

    Returns
    -------
    (H, W, 3) uint8 ndarray, RGB
    """
    rgb16 = np.asarray(rgb16)
    if rgb16.ndim != 3 or rgb16.shape[2] != 3 or rgb16.dtype != np.uint16:
        raise ValueError(f"rgb16: expected (H, W, 3) uint16, got {rgb16.shape} {rgb16.dtype}")
    x = rgb16.astype(np.float64) / 65535.0
    if not model.enabled:
        return np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)
    lin = srgb_to_linear(x)
    H, W = lin.shape[:2]
    if model.haze > 0 and mist is not None:
        m = np.clip(np.asarray(mist, dtype=np.float64), 0, 1)[..., None] * model.haze
        lin = lin * (1 - m) + m * np.asarray(model.haze_rgb_linear)[None, None, :]
    if model.vignetting > 0:
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
        r2 = ((xx - (W - 1) / 2) ** 2 + (yy - (H - 1) / 2) ** 2) / (((W - 1) / 2) ** 2 + ((H - 1) / 2) ** 2)
        lin = lin * (1 - model.vignetting * r2)[..., None]
    if model.motion_blur_px is not None:
        lin = _motion_blur(lin, *model.motion_blur_px).astype(np.float64)
    e = np.clip(lin, 0, None) * model.full_well_e
    e = rng.poisson(e).astype(np.float64) + rng.normal(0.0, model.read_noise_e, e.shape)
    lin = e / model.full_well_e
    out = np.clip(np.rint(linear_to_srgb(lin) * 255.0), 0, 255).astype(np.uint8)
    if model.jpeg_quality:
        import cv2

        ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(model.jpeg_quality)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()
    return out
