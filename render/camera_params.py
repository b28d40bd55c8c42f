"""Blender camera settings that reproduce a pinhole ``K`` exactly (bpy-free, SPEC §4).

Blender's camera with ``sensor_fit='HORIZONTAL'`` maps the sensor width onto the image width, so
``lens_mm = fx_px * sensor_width_mm / W``. Blender's optical axis meets the image at its geometric
centre, which in the pixel-centre convention (integer = pixel centre, image spans [-0.5, W-0.5]) is
``((W-1)/2, (H-1)/2)``: exactly the centred principal point of SPEC §2, so no half-pixel correction is
needed. A principal point elsewhere becomes ``shift_x``/``shift_y``, which Blender expresses in units
of the image width (the fitted dimension): ``shift_x = ((W-1)/2 - cx) / W`` and
``shift_y = (cy - (H-1)/2) / W`` (a positive ``shift_y`` moves the view up, the principal point down).
Verified by the calibration-target renders (tests/test_render_calibration.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from vsaa.camera import Camera

__all__ = ["SENSOR_WIDTH_MM", "BlenderCameraParams", "blender_camera_params"]

SENSOR_WIDTH_MM = 36.0


@dataclass(frozen=True, kw_only=True)
class BlenderCameraParams:
    """Values for ``bpy.types.Camera`` and ``scene.render`` (see :func:`blender_camera_params`)."""

    resolution_x: int
    resolution_y: int
    sensor_fit: str
    sensor_width_mm: float
    lens_mm: float
    shift_x: float
    shift_y: float
    pixel_aspect_x: float
    pixel_aspect_y: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def blender_camera_params(camera: Camera) -> BlenderCameraParams:
    """Blender camera data that reproduces ``camera.K`` and its image size.

    Parameters
    ----------
    camera : vsaa.camera.Camera
        Square pixels (``fy == fx``) are required: Blender's pixel aspect is not supported here.

    Returns
    -------
    BlenderCameraParams
    """
    if not isinstance(camera, Camera):
        raise ValueError(f"camera: {camera!r} is not allowed; expected a vsaa.camera.Camera")  # noqa: TRY004
    if abs(camera.fy - camera.fx_px) > 1e-9 * camera.fx_px:
        raise ValueError(f"camera.fy_px: {camera.fy_px!r} is not allowed; the renderer supports square "
                         f"pixels only (fy == fx == {camera.fx_px})")
    W, H = camera.width_px, camera.height_px
    return BlenderCameraParams(
        resolution_x=W, resolution_y=H, sensor_fit="HORIZONTAL", sensor_width_mm=SENSOR_WIDTH_MM,
        lens_mm=camera.fx_px * SENSOR_WIDTH_MM / W,
        shift_x=((W - 1) / 2.0 - camera.cx) / W,
        shift_y=(camera.cy - (H - 1) / 2.0) / W,
        pixel_aspect_x=1.0, pixel_aspect_y=1.0)
