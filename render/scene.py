"""The Blender scene: one per dataset, poses updated per frame, never rebuilt (imports bpy).

Coordinates: Blender world is ENU (x east, y north, z up) relative to a *floating origin*: every frame
the NED point placed at Blender's origin is the camera centre, so all coordinates Blender sees stay
small (float32). All poses come in float64 from the scenario model; nothing is read back from Blender
except the rendered pixels and the object-index pass.

This class only holds the scene together; each part is built by its own module: render settings and
passes (:mod:`render.settings`), camera (:mod:`render.blender_camera`), compositor outputs
(:mod:`render.compositor`, read back by :mod:`render.passes`), sky and sun (:mod:`render.sky`),
intruder (:mod:`render.intruder`), terrain (:mod:`render.terrain_dem`, :mod:`render.terrain_fg`),
scatter (:mod:`render.scatter`), calibration targets (:mod:`render.targets`) and poses
(:mod:`render.poses`).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile

import bpy
import numpy as np

from vsaa.camera import Camera
from vsaa.conventions import RigidTransform

from . import blender_camera, compositor, intruder, poses, sky, targets, terrain_dem, terrain_fg
from . import scatter as scatter_objects
from .camera_params import blender_camera_params
from .passes import INTRUDER_PASS_INDEX, merge_intruder_coverage, read_exr, read_exr_channel
from .settings import RenderSettings, configure_render, gpu_devices
from .sky import SkyOptions

__all__ = ["INTRUDER_PASS_INDEX", "BlenderScene", "RenderSettings", "SkyOptions", "gpu_devices"]


class BlenderScene:
    """One Blender scene for one dataset.

    Parameters
    ----------
    camera : vsaa.camera.Camera
    settings : RenderSettings
    """

    def __init__(self, camera: Camera, settings: RenderSettings):
        self.camera = camera
        self.settings = settings
        self.params = blender_camera_params(camera)
        self._tmp = tempfile.mkdtemp(prefix="vsaa_render_")
        self._anchors: list[poses.Anchor] = []  # fixed objects, moved by the floating origin
        self._intruder = None
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.scene = bpy.context.scene
        self.gpu_names = configure_render(self.scene, settings, self.params)
        self.cam_obj = blender_camera.add_camera(self.scene, self.params)
        compositor.add_compositor(self.scene, self._tmp)

    # -- content -------------------------------------------------------------------------------
    def add_sky(self, sky_opts: SkyOptions, camera_altitude_m: float = 100.0, mist_depth_m: float = 8000.0,
                clouds: bool = False, seed: int = 0):
        """Nishita sky and sun lamp (see :func:`render.sky.add_sky`)."""
        self.sun_obj = sky.add_sky(self.scene, sky_opts, camera_altitude_m, mist_depth_m, clouds, seed)
        self.sun_light = self.sun_obj.data

    def add_intruder(self, mesh):
        """The hand-built intruder (an :class:`assets.cessna172.Mesh`, body-frame vertices), object index 1."""
        self._intruder = intruder.add_cessna172(self.scene, mesh)
        return self._intruder

    def add_targets(self, table):
        """Calibration spheres: DataFrame with target_id, n_m, e_m, d_m, radius_m."""
        self._anchors += targets.add_targets(self.scene, table)

    def add_ground_plane(self, size_m=20000.0, colour=(0.3, 0.35, 0.25)):
        self._anchors += terrain_dem.add_ground_plane(self.scene, size_m, colour)

    def add_terrain(self, hf, texture_rgb, scatter=None, detail=None, detail_scale_m=25.0, material=None):
        """DEM terrain and far ground (see :func:`render.terrain_dem.add_dem_terrain`), optional scatter."""
        anchors = terrain_dem.add_dem_terrain(self.scene, hf, texture_rgb, detail, detail_scale_m, material)
        self._anchors += anchors
        if scatter is not None:
            self.add_scatter(scatter)
        return anchors[0].obj

    def add_c172p(self, mesh):
        """FlightGear's Cessna 172P (:class:`assets.c172p.IntruderMesh`), object index 1."""
        self._intruder = intruder.add_c172p(self.scene, mesh)
        return self._intruder

    def add_fg_terrain(self, terrain, h0_m: float = 0.0) -> dict:
        """FlightGear tiles and the ocean (see :func:`render.terrain_fg.add_fg_terrain`); returns facts."""
        anchors, info = terrain_fg.add_fg_terrain(self.scene, terrain, h0_m)
        self._anchors += anchors
        return info

    def add_scatter(self, sc):
        self._anchors += scatter_objects.add_scatter(self.scene, sc)

    # -- per frame -----------------------------------------------------------------------------
    def set_pose(self, cam_from_world: RigidTransform, intruder_world_from_body: RigidTransform | None = None):
        """Place the camera (and intruder) for one frame; the floating origin is the camera centre."""
        origin = cam_from_world.centre
        self.origin_ned_m = origin
        poses.place_camera(self.cam_obj, cam_from_world, origin)
        poses.place_anchors(self._anchors, origin)
        if self._intruder is not None:
            self._intruder.hide_render = intruder_world_from_body is None
            if intruder_world_from_body is not None:
                poses.place_body(self._intruder, intruder_world_from_body, origin)

    def render(self):
        """Render the current pose.

        Returns
        -------
        rgb16 : (H, W, 3) uint16 ndarray, display-referred (AgX, sRGB), RGB order
        index : (H, W) int32 ndarray, object index per pixel (0 = nothing indexed)
        mist : (H, W) float32 ndarray, Blender mist factor (0 near .. 1 at ``mist_depth_m``)

        The intruder's pixels in ``index`` are those whose centre sees it (the object-index pass) plus
        those it covers by at least ``INTRUDER_MIN_COVERAGE`` of the pixel's filtered footprint
        (Cryptomatte, :func:`render.passes.merge_intruder_coverage`).
        """
        import cv2

        for f in os.listdir(self._tmp):
            os.remove(os.path.join(self._tmp, f))
        self.scene.render.filepath = os.path.join(self._tmp, "rgb.png")
        with _quiet_stdout():
            bpy.ops.render.render(write_still=True)
        bgr = cv2.imread(os.path.join(self._tmp, "rgb.png"), cv2.IMREAD_UNCHANGED)
        if bgr is None:
            raise RuntimeError(f"render: Blender wrote no image into {self._tmp}")
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        index = read_exr_channel(os.path.join(self._tmp, "pass_index.exr"))
        mist = read_exr_channel(os.path.join(self._tmp, "pass_mist.exr"))
        if self._intruder is not None and not self._intruder.hide_render:
            crypto = read_exr(os.path.join(self._tmp, "pass_crypto.exr"))
            index = merge_intruder_coverage(index, crypto, self._intruder.name)
        H, W = self.camera.height_px, self.camera.width_px
        if rgb.shape[:2] != (H, W) or index.shape != (H, W):
            raise RuntimeError(f"render: expected {W}x{H}, got rgb {rgb.shape} index {index.shape}")
        return rgb, np.rint(index).astype(np.int32), mist.astype(np.float32)

    def close(self):
        shutil.rmtree(self._tmp, ignore_errors=True)


class _quiet_stdout:
    """Silence Blender's per-frame log lines on fd 1 (VSAA_BLENDER_LOG=1 keeps them)."""

    def __enter__(self):
        self.fd = None
        if os.environ.get("VSAA_BLENDER_LOG") == "1":
            return self
        try:
            sys.stdout.flush()
            self.fd = os.dup(1)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.close(devnull)
        except OSError:
            self.fd = None
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            os.dup2(self.fd, 1)
            os.close(self.fd)
        return False
