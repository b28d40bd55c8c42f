"""Per-frame placement with a floating origin (imports bpy through mathutils only).

Every frame the NED point placed at Blender's origin is the camera centre, so all coordinates Blender
sees stay small (float32). Fixed objects remember their float64 pose in the NED world (or their ENU
position) and are moved by the origin each frame; nothing is read back from Blender.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsaa.conventions import ENU_FROM_NED, RigidTransform, blender_matrix_world_from_cam_from_world

__all__ = ["Anchor", "mat4", "place_anchors", "place_body", "place_camera"]


def mat4(M):
    """(4, 4) array -> mathutils.Matrix."""
    from mathutils import Matrix

    return Matrix([list(map(float, row)) for row in np.asarray(M)])


@dataclass(frozen=True)
class Anchor:
    """A fixed object and where it sits.

    mode : 'ned' — ``T`` is world_from_local in NED (rotation and position set every frame);
           'enu' — ``T.t`` is the object's ENU position, its own rotation and scale are kept.
    """

    obj: object
    T: RigidTransform
    mode: str = "ned"


def place_camera(cam_obj, cam_from_world: RigidTransform, origin_ned_m):
    cam_obj.matrix_world = mat4(blender_matrix_world_from_cam_from_world(cam_from_world, origin_ned_m))


def place_anchors(anchors, origin_ned_m):
    """Move every anchored object by the floating origin (NED, float64)."""
    origin_enu = ENU_FROM_NED @ origin_ned_m
    for a in anchors:
        if a.mode == "ned":
            M = np.eye(4)
            M[:3, :3] = ENU_FROM_NED @ a.T.R @ ENU_FROM_NED.T
            M[:3, 3] = ENU_FROM_NED @ (a.T.t - origin_ned_m)
            a.obj.matrix_world = mat4(M)
        else:
            a.obj.location = tuple(map(float, a.T.t - origin_enu))


def place_body(obj, world_from_body: RigidTransform, origin_ned_m):
    """An object whose mesh is in the body frame (x nose, y right, z down) at a NED pose."""
    M = np.eye(4)
    M[:3, :3] = ENU_FROM_NED @ world_from_body.R
    M[:3, 3] = ENU_FROM_NED @ (world_from_body.t - origin_ned_m)
    obj.matrix_world = mat4(M)
