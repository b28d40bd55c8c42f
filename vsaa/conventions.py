"""Frames, transforms and pixel conventions: the one module that owns them (SPEC §2).

Every other module imports its rotations, frame changes and pixel rules from here.

Frames
------
world
    Local NED: x north, y east, z down, metres; origin on the ground at the scenario's reference point.
body
    x nose, y right wing, z down.
cam
    OpenCV: x right, y down, z along the optical axis.
blender world
    Z-up ENU: x east, y north, z up.
blender cam
    Looks along its -Z with +Y up (x right).

Transforms are named ``a_from_b``: ``x_a = R_a_from_b @ x_b + t_a_from_b``.

Attitude is ZYX Euler (yaw psi, pitch theta, roll phi) with
``R_world_from_body = Rz(psi) @ Ry(theta) @ Rx(phi)``. Angles are radians inside code and degrees at
interfaces (CSV, TOML, reports); names carry the unit (``roll_rad``, ``alpha_deg``).

Pixels are ``(u, v)``, u to the right, v down; integer values are pixel *centres*, the top-left pixel's
centre is (0, 0) and a W x H image spans [-0.5, W-0.5] x [-0.5, H-0.5].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BLENDERCAM_FROM_CAM",
    "BODY_FROM_CAM_FORWARD",
    "CAM_FROM_BLENDERCAM",
    "CONVENTIONS",
    "ENU_FROM_NED",
    "NED_FROM_ENU",
    "PIXEL_CENTRE_OF_TOP_LEFT",
    "RigidTransform",
    "blender_matrix_world_from_cam_from_world",
    "body_from_cam_rotation",
    "cam_from_world_from_blender_matrix_world",
    "euler_zyx_from_rotation",
    "fold_line_angle_deg",
    "image_extent_px",
    "normalised_texture_to_uv",
    "pixel_index",
    "rot_x",
    "rot_y",
    "rot_z",
    "uv_inside_image",
    "uv_to_normalised_texture",
    "world_from_body_rotation",
    "wrap_angle_rad",
]


def _as_angle(a):
    return np.asarray(a, dtype=np.float64)


def rot_x(angle_rad):
    """Active rotation about x by ``angle_rad``; returns (3, 3) or (..., 3, 3) for array input."""
    a = _as_angle(angle_rad)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(angle_rad):
    """Active rotation about y by ``angle_rad``; returns (3, 3) or (..., 3, 3)."""
    a = _as_angle(angle_rad)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(angle_rad):
    """Active rotation about z by ``angle_rad``; returns (3, 3) or (..., 3, 3)."""
    a = _as_angle(angle_rad)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def world_from_body_rotation(roll_rad, pitch_rad, yaw_rad):
    """``R_world_from_body = Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX Euler).

    Parameters
    ----------
    roll_rad, pitch_rad, yaw_rad : float or (N,) ndarray

    Returns
    -------
    (3, 3) or (N, 3, 3) ndarray
    """
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def euler_zyx_from_rotation(R_world_from_body):
    """Inverse of :func:`world_from_body_rotation`.

    Parameters
    ----------
    R_world_from_body : (3, 3) or (N, 3, 3) ndarray

    Returns
    -------
    roll_rad, pitch_rad, yaw_rad : float or (N,) ndarray
        Pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi]. At pitch = +-90 deg (gimbal lock) roll is
        set to 0 and yaw absorbs the remaining rotation.
    """
    R = np.asarray(R_world_from_body, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R_world_from_body: expected shape (..., 3, 3), got {R.shape}")
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    lock = np.abs(R[..., 2, 0]) > 1.0 - 1e-12
    if np.any(lock):
        roll = np.where(lock, 0.0, roll)
        yaw = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), yaw)
    if np.ndim(roll) == 0:
        return float(roll), float(pitch), float(yaw)
    return roll, pitch, yaw


# Forward-looking camera: optical axis along the nose, image x along the right wing, image y down.
BODY_FROM_CAM_FORWARD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def body_from_cam_rotation(mount_roll_rad=0.0, mount_pitch_rad=0.0, mount_yaw_rad=0.0):
    """Rotation of the forward camera in the body frame, with optional mount angles on top.

    The mount angles are a ZYX Euler rotation of the camera's *boresight frame* (x forward, y right,
    z down, i.e. body-like axes) relative to the body; all zero gives ``BODY_FROM_CAM_FORWARD``.
    A negative ``mount_pitch_rad`` tilts the camera down.

    Returns
    -------
    (3, 3) ndarray ``R_body_from_cam``
    """
    return world_from_body_rotation(mount_roll_rad, mount_pitch_rad, mount_yaw_rad) @ BODY_FROM_CAM_FORWARD


ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_FROM_ENU = ENU_FROM_NED.T.copy()
# Blender camera axes (x right, y up, z backwards) from OpenCV camera axes (x right, y down, z forwards).
BLENDERCAM_FROM_CAM = np.diag([1.0, -1.0, -1.0])
CAM_FROM_BLENDERCAM = BLENDERCAM_FROM_CAM.copy()


@dataclass(frozen=True)
class RigidTransform:
    """A rigid transform ``a_from_b``: ``x_a = R @ x_b + t``.

    Attributes
    ----------
    R : (3, 3) ndarray
    t : (3,) ndarray, metres
    """

    R: np.ndarray
    t: np.ndarray

    def __post_init__(self):
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3):
            raise ValueError(f"R: expected shape (3, 3), got {R.shape}")
        if t.shape != (3,):
            raise ValueError(f"t: expected shape (3,), got {t.shape}")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ValueError("R: not a rotation matrix (R^T R != I or det < 0)")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    @classmethod
    def identity(cls) -> RigidTransform:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, M) -> RigidTransform:
        """From a (4, 4) or (3, 4) homogeneous matrix."""
        M = np.asarray(M, dtype=np.float64)
        if M.shape not in ((4, 4), (3, 4)):
            raise ValueError(f"M: expected shape (4, 4) or (3, 4), got {M.shape}")
        return cls(M[:3, :3], M[:3, 3])

    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous matrix."""
        M = np.eye(4)
        M[:3, :3] = self.R
        M[:3, 3] = self.t
        return M

    def inverse(self) -> RigidTransform:
        """``b_from_a`` from ``a_from_b``."""
        return RigidTransform(self.R.T, -self.R.T @ self.t)

    def __matmul__(self, other: RigidTransform) -> RigidTransform:
        """Composition: ``(a_from_b @ b_from_c) == a_from_c``."""
        return RigidTransform(self.R @ other.R, self.R @ other.t + self.t)

    def apply(self, points_b) -> np.ndarray:
        """Transform points. (3,) or (N, 3) in frame b -> same shape in frame a."""
        p = np.asarray(points_b, dtype=np.float64)
        return p @ self.R.T + self.t

    @property
    def centre(self) -> np.ndarray:
        """Origin of frame a expressed in frame b (for ``cam_from_world``: the camera centre in world)."""
        return -self.R.T @ self.t


def blender_matrix_world_from_cam_from_world(cam_from_world: RigidTransform, origin_ned_m=(0.0, 0.0, 0.0)):
    """Blender camera object's ``matrix_world`` (4, 4) for an OpenCV ``cam_from_world`` in NED.

    Parameters
    ----------
    cam_from_world : RigidTransform
        OpenCV camera from NED world.
    origin_ned_m : (3,) array_like
        Floating origin: the NED point placed at Blender's origin (keeps float32 coordinates small).

    Returns
    -------
    (4, 4) ndarray, Blender world (ENU, relative to the floating origin) from Blender camera axes.
    """
    world_from_cam = cam_from_world.inverse()
    R = ENU_FROM_NED @ world_from_cam.R @ CAM_FROM_BLENDERCAM
    t = ENU_FROM_NED @ (world_from_cam.t - np.asarray(origin_ned_m, dtype=np.float64))
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def cam_from_world_from_blender_matrix_world(matrix_world, origin_ned_m=(0.0, 0.0, 0.0)) -> RigidTransform:
    """Inverse of :func:`blender_matrix_world_from_cam_from_world`."""
    M = np.asarray(matrix_world, dtype=np.float64)
    R_wc = NED_FROM_ENU @ M[:3, :3] @ BLENDERCAM_FROM_CAM
    t_wc = NED_FROM_ENU @ M[:3, 3] + np.asarray(origin_ned_m, dtype=np.float64)
    return RigidTransform(R_wc, t_wc).inverse()


# Pixel-centre convention.
PIXEL_CENTRE_OF_TOP_LEFT = (0.0, 0.0)


def image_extent_px(width_px: int, height_px: int):
    """((u_min, u_max), (v_min, v_max)) of the image area: the outer edges of the border pixels."""
    return (-0.5, width_px - 0.5), (-0.5, height_px - 0.5)


def pixel_index(uv):
    """Integer (column, row) of the pixel containing each (u, v); (N, 2) -> (N, 2) int64."""
    return np.floor(np.asarray(uv, dtype=np.float64) + 0.5).astype(np.int64)


def uv_inside_image(uv, width_px: int, height_px: int):
    """Boolean (N,) mask: point lies inside the image area [-0.5, W-0.5) x [-0.5, H-0.5)."""
    uv = np.asarray(uv, dtype=np.float64)
    u, v = uv[..., 0], uv[..., 1]
    return (u >= -0.5) & (u < width_px - 0.5) & (v >= -0.5) & (v < height_px - 0.5)


def uv_to_normalised_texture(uv, width_px: int, height_px: int):
    """Pixel (u, v) -> texture coordinates in [0, 1] with origin at the image's top-left *edge*."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([(uv[..., 0] + 0.5) / width_px, (uv[..., 1] + 0.5) / height_px], -1)


def normalised_texture_to_uv(st, width_px: int, height_px: int):
    """Inverse of :func:`uv_to_normalised_texture`."""
    st = np.asarray(st, dtype=np.float64)
    return np.stack([st[..., 0] * width_px - 0.5, st[..., 1] * height_px - 0.5], -1)


def wrap_angle_rad(a):
    """Wrap to (-pi, pi]."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def fold_line_angle_deg(a_deg):
    """Fold the angle of an undirected line modulo 180 deg into [-90, 90)."""
    a = np.asarray(a_deg, dtype=np.float64)
    return np.mod(a + 90.0, 180.0) - 90.0


CONVENTIONS = {
    "world_frame": "local NED (x north, y east, z down), metres, origin on the ground at the reference point",
    "body_frame": "x nose, y right wing, z down",
    "attitude": "ZYX Euler, R_world_from_body = Rz(yaw) Ry(pitch) Rx(roll); degrees in files",
    "camera_frame": "OpenCV: x right, y down, z optical axis",
    "body_from_cam_forward": BODY_FROM_CAM_FORWARD.tolist(),
    "transforms": "a_from_b: x_a = R_a_from_b x_b + t_a_from_b",
    "pixels": "(u, v), u right, v down; integers are pixel centres; top-left centre (0, 0); "
              "image spans [-0.5, W-0.5] x [-0.5, H-0.5]",
    "intrinsics": "K = [[fx,0,cx],[0,fy,cy],[0,0,1]], fx = (W/2)/tan(HFOV/2), cx = (W-1)/2 when centred",
    "alpha_sign": "alpha_deg = atan2(w_forward, w_lateral) of the wing line w in the level camera frame "
                  "(camera yaw only), folded modulo 180 into [-90, 90): positive when the tip on the image's "
                  "right is farther away; for a wings-level intruder alpha = fold(camera_yaw - intruder_yaw)",
}
