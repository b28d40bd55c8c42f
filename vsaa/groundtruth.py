"""Ground truth of SPEC §5, computed in float64 from the scenario model (never read back from Blender)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .aircraft import CESSNA172, AircraftGeometry
from .camera import Camera
from .conventions import BODY_FROM_CAM_FORWARD, RigidTransform, fold_line_angle_deg, rot_z

__all__ = [
    "GROUNDTRUTH_COLUMNS",
    "OWN_COLUMNS",
    "camera_yaw_rad",
    "groundtruth_table",
    "intruder_geometry",
    "level_from_cam_rotation",
    "own_pose_table",
]

OWN_COLUMNS = ["frame", "t_s", "own_n_m", "own_e_m", "own_d_m", "own_roll_deg", "own_pitch_deg", "own_yaw_deg"]
INTRUDER_COLUMNS = ["intr_n_m", "intr_e_m", "intr_d_m", "intr_roll_deg", "intr_pitch_deg", "intr_yaw_deg",
                    "range_m", "azimuth_deg", "elevation_deg", "alpha_true_deg", "left_u", "left_v", "right_u",
                    "right_v", "centroid_u", "centroid_v", "left_visible", "right_visible", "in_frame"]
GROUNDTRUTH_COLUMNS = OWN_COLUMNS + INTRUDER_COLUMNS
# Added beyond SPEC §5 (SPEC allows more columns): span in pixels and depth of the tip midpoint.
EXTRA_COLUMNS = ["span_px", "depth_m"]


def camera_yaw_rad(R_world_from_cam) -> float:
    """Heading of the optical axis projected on the horizontal plane (NED)."""
    b = np.asarray(R_world_from_cam)[:, 2]
    return float(np.arctan2(b[1], b[0]))


def level_from_cam_rotation(R_world_from_cam) -> np.ndarray:
    """(3, 3) rotation from the camera frame to the *level camera frame*.

    The level camera frame has the camera's heading but no roll or pitch: x lateral (right), y down,
    z forward along the horizontal projection of the optical axis.
    """
    R_world_from_level = rot_z(camera_yaw_rad(R_world_from_cam)) @ BODY_FROM_CAM_FORWARD
    return R_world_from_level.T @ np.asarray(R_world_from_cam)


def intruder_geometry(cam_from_world: RigidTransform, intruder_world_from_body: RigidTransform, camera: Camera,
                      aircraft: AircraftGeometry = CESSNA172) -> dict:
    """Ground truth of one frame: tips, centroid, range, azimuth/elevation and alpha.

    Returns
    -------
    dict with the SPEC §5 intruder columns (degrees, metres, pixels).
    """
    tips_w = intruder_world_from_body.apply(aircraft.wingtips_body_m())  # (2, 3) left, right
    mid_w = tips_w.mean(axis=0)
    proj = camera.project(cam_from_world.apply(np.vstack([tips_w, mid_w])))
    world_from_cam = cam_from_world.inverse()
    R_lc = level_from_cam_rotation(world_from_cam.R)
    C = world_from_cam.t
    R_wl = world_from_cam.R @ R_lc.T  # world_from_level
    m = R_wl.T @ (mid_w - C)            # midpoint in the level frame
    w = R_wl.T @ (tips_w[1] - tips_w[0])
    uv = proj.uv
    span = float(np.hypot(*(uv[1] - uv[0]))) if np.all(proj.in_front[:2]) else np.nan
    return {
        "range_m": float(np.linalg.norm(mid_w - C)),
        "azimuth_deg": float(np.degrees(np.arctan2(m[0], m[2]))),
        "elevation_deg": float(np.degrees(np.arctan2(-m[1], np.hypot(m[0], m[2])))),
        "alpha_true_deg": float(fold_line_angle_deg(np.degrees(np.arctan2(w[2], w[0])))),
        "left_u": uv[0, 0], "left_v": uv[0, 1], "right_u": uv[1, 0], "right_v": uv[1, 1],
        "centroid_u": uv[2, 0], "centroid_v": uv[2, 1],
        "left_visible": bool(proj.in_image[0]), "right_visible": bool(proj.in_image[1]),
        "in_frame": bool(proj.in_image[2]),
        "span_px": span, "depth_m": float(proj.depth_m[2]),
    }


def own_pose_table(t_s, own_pos_ned_m, own_euler_rad) -> pd.DataFrame:
    """Own/camera-platform pose columns; ``own_euler_rad`` (F, 3) is roll, pitch, yaw."""
    e = np.degrees(np.asarray(own_euler_rad, dtype=np.float64))
    p = np.asarray(own_pos_ned_m, dtype=np.float64)
    return pd.DataFrame({"frame": np.arange(len(t_s)), "t_s": np.asarray(t_s, dtype=np.float64),
                         "own_n_m": p[:, 0], "own_e_m": p[:, 1], "own_d_m": p[:, 2],
                         "own_roll_deg": e[:, 0], "own_pitch_deg": e[:, 1], "own_yaw_deg": e[:, 2]})


def groundtruth_table(t_s, own_pos_ned_m, own_euler_rad, cam_from_world, intruder_world_from_body,
                      camera: Camera, aircraft: AircraftGeometry = CESSNA172) -> pd.DataFrame:
    """The full ``groundtruth.csv`` table.

    Parameters
    ----------
    t_s : (F,) ndarray
    own_pos_ned_m : (F, 3) ndarray
    own_euler_rad : (F, 3) ndarray
    cam_from_world : sequence of F RigidTransform
    intruder_world_from_body : sequence of F RigidTransform, or None for flyovers (own columns only)
    camera : Camera
    """
    df = own_pose_table(t_s, own_pos_ned_m, own_euler_rad)
    if intruder_world_from_body is None:
        return df
    rows = []
    from .conventions import euler_zyx_from_rotation
    for cw, wb in zip(cam_from_world, intruder_world_from_body):
        g = intruder_geometry(cw, wb, camera, aircraft)
        r, p, y = euler_zyx_from_rotation(wb.R)
        g.update({"intr_n_m": wb.t[0], "intr_e_m": wb.t[1], "intr_d_m": wb.t[2], "intr_roll_deg": np.degrees(r),
                  "intr_pitch_deg": np.degrees(p), "intr_yaw_deg": np.degrees(y)})
        rows.append(g)
    intr = pd.DataFrame(rows)[INTRUDER_COLUMNS + EXTRA_COLUMNS]
    return pd.concat([df, intr], axis=1)
