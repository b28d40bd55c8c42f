"""The Blender camera object that reproduces the pinhole ``K`` (imports bpy; numbers: camera_params)."""

from __future__ import annotations

import bpy

__all__ = ["add_camera"]


def add_camera(scene, params):
    """Create the scene camera from :class:`render.camera_params.BlenderCameraParams`; returns the object."""
    cam = bpy.data.cameras.new("camera")
    cam.type = "PERSP"
    cam.sensor_fit = params.sensor_fit
    cam.sensor_width = params.sensor_width_mm
    cam.lens_unit = "MILLIMETERS"
    cam.lens = params.lens_mm
    cam.shift_x = params.shift_x
    cam.shift_y = params.shift_y
    cam.clip_start = 0.05
    cam.clip_end = 60_000.0
    obj = bpy.data.objects.new("camera", cam)
    scene.collection.objects.link(obj)
    scene.camera = obj
    return obj
