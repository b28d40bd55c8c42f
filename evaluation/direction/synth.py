"""Synthetic intruder frames from projected geometry (for development, tests and benchmarks).

Not a renderer: the Cessna is a handful of boxes (wings with dihedral, fuselage, fin, tailplane),
each box's silhouette is the convex hull of its projected corners, drawn on a supersampled canvas and
area-averaged to pixel coverage (anti-aliasing), composited on a sky gradient or a terrain texture with
Gaussian noise. Ground-truth tips are the same points as :meth:`vsaa.aircraft.AircraftGeometry.wingtips_body_m`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vsaa.aircraft import CESSNA172, AircraftGeometry
from vsaa.camera import Camera
from vsaa.conventions import rot_x

__all__ = ["SynthFrame", "aircraft_boxes_body", "render_intruder", "synth_frame"]


def _box(x0, x1, y0, y1, z0, z1):
    return np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], dtype=np.float64)


def aircraft_boxes_body(ac: AircraftGeometry = CESSNA172):
    """List of (8, 3) corner arrays in the intruder body frame (x nose, y right, z down)."""
    half = ac.wingspan_m / 2
    tips = ac.wingtips_body_m()
    z_tip = tips[0, 2]
    boxes = []
    for sgn in (-1.0, 1.0):
        # wing: root chord at y=0 to tip chord at y=+-half; approximate with a box per half, slanted in z
        le = ac.wing_root_le_x_m
        b = _box(le - ac.root_chord_m, le, 0.0, sgn * half, -0.1, 0.1)
        # taper: pull the trailing edge in at the tip; dihedral: lift the outer corners
        for k in range(8):
            if abs(b[k, 1]) > 0:
                if b[k, 0] < le - 1e-9:
                    b[k, 0] = ac.tip_le_x_m - ac.tip_chord_m
                else:
                    b[k, 0] = ac.tip_le_x_m
                b[k, 2] += z_tip
            else:
                b[k, 2] += ac.wing_root_z_m
        boxes.append(b)
    L = ac.length_m
    boxes.append(_box(ac.nose_x_m - L, ac.nose_x_m, -0.55, 0.55, -1.0, 0.45))      # fuselage
    boxes.append(_box(ac.nose_x_m - L, ac.nose_x_m - L + 1.2, -0.05, 0.05, -ac.height_m + 0.7, -0.6))  # fin
    boxes.append(_box(ac.nose_x_m - L, ac.nose_x_m - L + 0.9, -ac.htail_span_m / 2, ac.htail_span_m / 2,
                      -0.35, -0.25))                                                   # tailplane
    return boxes


_MESH_CACHE = {}


def _silhouette_parts(ac: AircraftGeometry):
    """Faces of the renderer's Cessna mesh (``assets.cessna172``) when available, else box hulls."""
    if ac is CESSNA172:
        if "mesh" not in _MESH_CACHE:
            try:
                from assets.cessna172 import build_cessna172
                m = build_cessna172()
                _MESH_CACHE["mesh"] = [m.vertices[list(f)] for f in m.faces]
            except ImportError:  # pragma: no cover - renderer's asset not present
                _MESH_CACHE["mesh"] = None
        if _MESH_CACHE["mesh"] is not None:
            return _MESH_CACHE["mesh"]
    return None


def render_intruder(camera: Camera, cam_from_body_R, cam_from_body_t, *, supersample: int = 8,
                    ac: AircraftGeometry = CESSNA172):
    """Anti-aliased coverage (H, W) float32 in [0, 1] and the bounding pixel box.

    Returns
    -------
    coverage : (H, W) float32
    tips_uv : (2, 2) ndarray, projected left and right wingtip points
    mid_uv : (2,) ndarray, projected midpoint between the tips
    """
    R = np.asarray(cam_from_body_R, dtype=np.float64)
    t = np.asarray(cam_from_body_t, dtype=np.float64)
    H, W = camera.height_px, camera.width_px
    parts = _silhouette_parts(ac)
    hull = parts is None  # boxes: the silhouette of a convex box is the hull of its corners
    polys = []
    for b in (aircraft_boxes_body(ac) if hull else parts):
        pc = b @ R.T + t
        if np.any(pc[:, 2] <= 0.1):
            continue
        uv = camera.project(pc).uv
        polys.append(uv[cv2.convexHull(uv.astype(np.float32), returnPoints=False).ravel()] if hull else uv)
    cov = np.zeros((H, W), np.float32)
    if polys:
        allp = np.vstack(polys)
        u0 = int(max(0, np.floor(allp[:, 0].min()) - 2))
        u1 = int(min(W, np.ceil(allp[:, 0].max()) + 3))
        v0 = int(max(0, np.floor(allp[:, 1].min()) - 2))
        v1 = int(min(H, np.ceil(allp[:, 1].max()) + 3))
        if u1 > u0 and v1 > v0:
            s = supersample
            canvas = np.zeros(((v1 - v0) * s, (u1 - u0) * s), np.uint8)
            shift = 4  # fixed-point bits of cv2.fillConvexPoly
            for p in polys:
                # pixel (u, v) covers [u-0.5, u+0.5]; hi-res sample j of column u sits at u-0.5+(j+0.5)/s
                q = ((p - [u0 - 0.5, v0 - 0.5]) * s - 0.5) * (1 << shift)
                cv2.fillPoly(canvas, [np.round(q).astype(np.int32).reshape(-1, 1, 2)], 255,
                             lineType=cv2.LINE_8, shift=shift)
            small = canvas.reshape(v1 - v0, s, u1 - u0, s).mean(axis=(1, 3)) / 255.0
            cov[v0:v1, u0:u1] = small
    tips = camera.project(ac.wingtips_body_m() @ R.T + t).uv
    mid = camera.project((ac.wing_midpoint_body_m() @ R.T + t)[None]).uv[0]
    return cov, tips, mid


@dataclass(frozen=True)
class SynthFrame:
    """A synthetic frame with its ground truth.

    Attributes
    ----------
    image : (H, W, 3) uint8 RGB
    mask : (H, W) uint8, 255 where coverage >= 0.5
    coverage : (H, W) float32
    left_uv, right_uv, centroid_uv : (2,) ndarray
    alpha_true_deg : float
    """

    image: np.ndarray
    mask: np.ndarray
    coverage: np.ndarray
    left_uv: np.ndarray
    right_uv: np.ndarray
    centroid_uv: np.ndarray
    alpha_true_deg: float


def _background(kind, H, W, rng):
    if kind == "sky":
        v = np.linspace(0, 1, H, dtype=np.float32)[:, None, None]
        top = np.array([70, 120, 200], np.float32)
        bottom = np.array([170, 200, 235], np.float32)
        return np.broadcast_to(top + (bottom - top) * v, (H, W, 3)).copy()
    if kind == "terrain":
        from skimage import data
        tex = data.grass().astype(np.float32)
        reps = (int(np.ceil(H / tex.shape[0])), int(np.ceil(W / tex.shape[1])))
        tex = np.tile(tex, reps)[:H, :W]
        tex = cv2.GaussianBlur(tex, (0, 0), 1.5)  # distant terrain: soft texture
        g = 60 + 0.35 * tex
        return np.stack([g * 0.8, g, g * 0.6], -1)
    raise ValueError(f"background: {kind!r} is not known; allowed: ['sky', 'terrain']")


def synth_frame(camera: Camera, alpha_deg: float, distance_m: float, elevation_deg: float,
                azimuth_deg: float = 0.0, *, background: str = "sky", noise_sigma: float = 2.0,
                intruder_rgb=(235, 235, 235), seed=0, roll_deg: float = 0.0) -> SynthFrame:
    """A level-camera frame of a wings-level intruder at the given geometry.

    ``alpha_deg`` follows the project's convention (``atan2(w_forward, w_lateral)`` of the left-to-right
    wing vector); the intruder's body y axis is set to that direction, its nose perpendicular to it.
    ``roll_deg`` rolls the camera about its optical axis (for tests of derotation/orientation).
    """
    rng = np.random.default_rng(seed)
    H, W = camera.height_px, camera.width_px
    al, el, az = np.radians([alpha_deg, elevation_deg, azimuth_deg])
    los = np.array([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)])
    mid_target = los * distance_m / (np.cos(el) * np.cos(az))
    # intruder body axes in the level camera frame: y (right wing) along w, z down, x = y cross z
    y_b = np.array([np.cos(al), 0.0, np.sin(al)])
    z_b = np.array([0.0, 1.0, 0.0])
    x_b = np.cross(y_b, z_b)
    R_cb = np.stack([x_b, y_b, z_b], 1)
    R_roll = rot_x(0.0) if roll_deg == 0 else np.array(
        [[np.cos(np.radians(roll_deg)), -np.sin(np.radians(roll_deg)), 0],
         [np.sin(np.radians(roll_deg)), np.cos(np.radians(roll_deg)), 0], [0, 0, 1]])
    R_cb = R_roll @ R_cb
    t = R_roll @ mid_target - R_cb @ CESSNA172.wing_midpoint_body_m()
    cov, tips, mid = render_intruder(camera, R_cb, t)
    bg = _background(background, H, W, rng)
    img = bg * (1 - cov[..., None]) + np.asarray(intruder_rgb, np.float32) * cov[..., None]
    if noise_sigma > 0:
        img = img + rng.normal(0, noise_sigma, img.shape).astype(np.float32)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return SynthFrame(image=img, mask=((cov >= 0.5) * 255).astype(np.uint8), coverage=cov,
                      left_uv=tips[0], right_uv=tips[1], centroid_uv=mid, alpha_true_deg=float(alpha_deg))


def write_synthetic_dataset(root, camera: Camera, cases, *, noise_sigma: float = 2.0, name: str = "synthetic"):
    """Write a SPEC §5 dataset of synthetic frames (for tests and development, not a render).

    Parameters
    ----------
    root : str or Path
    camera : Camera
    cases : sequence of dict
        Keys ``alpha_deg, distance_m, elevation_deg`` and optional ``azimuth_deg`` (0),
        ``background`` ('sky'), ``seed`` (frame index).
    noise_sigma : float

    Returns
    -------
    Path of the dataset. The ground truth comes from :func:`vsaa.groundtruth.intruder_geometry` (the
    lead's definitions), so the estimator is checked against the project's alpha, not against itself.
    """
    from pathlib import Path

    import pandas as pd

    from vsaa.conventions import BODY_FROM_CAM_FORWARD, RigidTransform
    from vsaa.dataset import frame_name, poses_to_json, write_metadata
    from vsaa.groundtruth import intruder_geometry

    root = Path(root)
    (root / "frames").mkdir(parents=True, exist_ok=True)
    (root / "masks").mkdir(parents=True, exist_ok=True)
    R_wc = BODY_FROM_CAM_FORWARD  # own aircraft level, heading north, camera at the origin 120 m up
    C = np.array([0.0, 0.0, -120.0])
    cam_from_world = RigidTransform(R_wc, C).inverse()
    rows, poses = [], []
    for i, cs in enumerate(cases):
        f = synth_frame(camera, cs["alpha_deg"], cs["distance_m"], cs["elevation_deg"], cs.get("azimuth_deg", 0.0),
                        background=cs.get("background", "sky"), noise_sigma=noise_sigma, seed=cs.get("seed", i))
        cv2.imwrite(str(root / "frames" / frame_name(i)), f.image[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 1])
        cv2.imwrite(str(root / "masks" / frame_name(i)), f.mask, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        R_cb, t_cb = _pose_level(cs["alpha_deg"], cs["distance_m"], cs["elevation_deg"], cs.get("azimuth_deg", 0.0))
        wb = RigidTransform(R_wc @ R_cb, R_wc @ t_cb + C)
        g = intruder_geometry(cam_from_world, wb, camera)
        g.update({"frame": i, "t_s": i * 0.01, "own_n_m": 0.0, "own_e_m": 0.0, "own_d_m": -120.0,
                  "own_roll_deg": 0.0, "own_pitch_deg": 0.0, "own_yaw_deg": 0.0, "intr_n_m": wb.t[0],
                  "intr_e_m": wb.t[1], "intr_d_m": wb.t[2], "background": cs.get("background", "sky")})
        rows.append(g)
        poses.append(cam_from_world)
    gt = pd.DataFrame(rows)
    gt = gt[["frame"] + [c for c in gt.columns if c != "frame"]]
    gt.to_csv(root / "groundtruth.csv", index=False)
    write_metadata(root, {"kind": "intruder", "dataset_id": f"{name}-{len(cases)}", "camera": camera.to_dict(),
                          "renderer": {"engine": "evaluation.direction.synth (boxes, not Blender)"},
                          "cam_from_world": poses_to_json(poses)})
    return root


def _pose_level(alpha_deg, distance_m, elevation_deg, azimuth_deg):
    """Intruder ``cam_from_body`` (R, t) in a level camera, as in :func:`synth_frame` (no roll)."""
    al, el, az = np.radians([alpha_deg, elevation_deg, azimuth_deg])
    los = np.array([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)])
    mid_target = los * distance_m / (np.cos(el) * np.cos(az))
    y_b = np.array([np.cos(al), 0.0, np.sin(al)])
    z_b = np.array([0.0, 1.0, 0.0])
    R_cb = np.stack([np.cross(y_b, z_b), y_b, z_b], 1)
    return R_cb, mid_target - R_cb @ CESSNA172.wing_midpoint_body_m()
