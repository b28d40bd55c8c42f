"""FlightGear's Cessna 172P rendered at a known pose: its mask agrees with the float64 ground truth.

A 128x80 window around the principal point of the hd1080_50 camera (the same fx, so the same pixels
as at 1920x1080), the intruder 600 m ahead at alpha 25 deg: both wingtips (the mesh's tip-cap centres,
``vsaa.aircraft.C172P``) lie within 2 px of the mask, the mask's extreme pixels along the tip line
within 2 px of the tips, and the mask's centroid within 2 px of the centroid of the mesh's own
silhouette, rasterised in numpy from the float64 pose (never read back from Blender).
"""

import numpy as np
import pytest

pytest.importorskip("bpy")

pytestmark = pytest.mark.render

W, H = 128, 80
RANGE_M = 600.0
ALPHA_DEG = 25.0


def _fg_root():
    from assets.fgdata import flightgear_root

    try:
        return flightgear_root()
    except FileNotFoundError as exc:
        pytest.skip(f"FlightGear data missing ({exc}); run `make assets`")


@pytest.fixture(scope="module")
def rendered():
    return render_c172p_at_known_pose()


def render_c172p_at_known_pose() -> dict:
    from assets.c172p import load_c172p
    from render.scene import BlenderScene, RenderSettings, SkyOptions
    from vsaa.aircraft import C172P
    from vsaa.camera import PRESETS, Camera
    from vsaa.conventions import RigidTransform, world_from_body_rotation

    mesh = load_c172p(_fg_root())
    fx = PRESETS["hd1080_50"].fx_px
    cam = Camera(width_px=W, height_px=H, hfov_deg=float(np.degrees(2 * np.arctan((W / 2) / fx))))
    assert cam.fx_px == pytest.approx(fx, rel=1e-12)
    # camera 300 m up looking north, level (x east, y down, z north)
    C = np.array([0.0, 0.0, -300.0])
    cfw = RigidTransform(np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]), C).inverse()
    # intruder heading back towards the camera, yawed by alpha; slightly banked and pitched
    R_i = world_from_body_rotation(np.radians(3.0), np.radians(2.0), np.radians(180.0 - ALPHA_DEG))
    mid = C + np.array([RANGE_M, 1.5, -2.0])
    iwb = RigidTransform(R_i, mid - R_i @ C172P.wing_midpoint_body_m())
    bs = BlenderScene(cam, RenderSettings(samples=4, denoise="none", adaptive_threshold=0.0))
    try:
        bs.add_sky(SkyOptions(), camera_altitude_m=300.0)
        bs.add_c172p(mesh)
        bs.set_pose(cfw, iwb)
        _, index, _ = bs.render()
    finally:
        bs.close()
    return {"mesh": mesh, "cam": cam, "cfw": cfw, "iwb": iwb, "mask": index == 1, "tips_body": C172P.wingtips_body_m()}


def _silhouette(r):
    """Mask of the mesh's projected triangles (pixel centres inside), from the float64 pose."""
    import cv2

    cam, cfw, iwb = r["cam"], r["cfw"], r["iwb"]
    sil = np.zeros((H, W), np.uint8)
    shift = 8
    for p in r["mesh"].parts:
        uv = cam.project_world(iwb.apply(p.vertices_body_m), cfw).uv
        pts = np.rint((uv[p.triangles] + 0.5) * (1 << shift)).astype(np.int32)  # pixel centre (0,0) -> 0.5
        cv2.fillPoly(sil, list(pts), 1, lineType=cv2.LINE_8, shift=shift)
    return sil.astype(bool)


def test_c172p_tips_and_span_at_1080p_pixels(rendered):
    r = rendered
    tips = r["cam"].project_world(r["iwb"].apply(r["tips_body"]), r["cfw"]).uv
    span = float(np.hypot(*(tips[1] - tips[0])))
    assert span >= 20.0, span
    ys, xs = np.nonzero(r["mask"])
    assert len(xs) > 50, "no intruder in the mask"
    pix = np.stack([xs, ys], -1).astype(float)
    for t in tips:
        assert np.hypot(*(pix - t).T).min() <= 2.0, (t, "tip farther than 2 px from the mask")
    # extreme mask pixels along the tip-to-tip line
    d = (tips[1] - tips[0]) / span
    s = (pix - tips[0]) @ d
    lo, hi = pix[np.argmin(s)], pix[np.argmax(s)]
    assert np.hypot(*(lo - tips[0])) <= 2.0 and np.hypot(*(hi - tips[1])) <= 2.0, (lo, hi, tips)


def test_c172p_mask_centroid_matches_the_mesh_silhouette(rendered):
    sil = _silhouette(rendered)
    m = rendered["mask"]
    assert sil.sum() > 50
    c_mask = np.array([np.nonzero(m)[1].mean(), np.nonzero(m)[0].mean()])
    c_sil = np.array([np.nonzero(sil)[1].mean(), np.nonzero(sil)[0].mean()])
    assert np.hypot(*(c_mask - c_sil)) <= 2.0, (c_mask, c_sil)
    # and the two silhouettes overlap (IoU), so the centroid test is not a coincidence
    iou = (m & sil).sum() / (m | sil).sum()
    assert iou >= 0.5, iou  # measured 0.64: thin struts and the coverage rule differ at the edges
