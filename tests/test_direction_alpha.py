"""Direction-angle estimator (SPEC §7.1): test vectors, exactness, sign, derotation, failures."""

import numpy as np
import pytest

from evaluation.direction.alpha import DirectionOptions, estimate_alpha, level_from_cam_rotation
from evaluation.direction.geometry import project_wing, wing_points_cam
from vsaa.camera import Camera, preset
from vsaa.conventions import (
    BODY_FROM_CAM_FORWARD,
    RigidTransform,
    fold_line_angle_deg,
    world_from_body_rotation,
)

CAM = preset("hd1080_50")
# The SPEC §7.1 vectors were computed on a pixel grid whose centres sit half a pixel off ours
# (principal point at (W/2, H/2), as in 1-based / pixel-corner code): same lens, same K up to cx, cy.
CAM_SPEC_GRID = Camera(width_px=1920, height_px=1080, hfov_deg=50.0, cx_px=960.0, cy_px=540.0)


def _rounded_alpha(cam, alpha, dist, el, az=10.0):
    r, l, c, ok = project_wing(cam, alpha, dist, el, az)
    assert ok.all()
    return estimate_alpha(np.round(r), np.round(l), np.round(c), cam.K)


@pytest.mark.parametrize("alpha,dist,el,expected,tol", [
    (30.0, 1000.0, 5.0, 29.4, 0.1),
    (30.0, 1000.0, 2.0, 0.0, 1e-9),
    (60.0, 1000.0, 5.0, 62.0, 0.1),
])
def test_spec_vectors_rounded(alpha, dist, el, expected, tol):
    res = _rounded_alpha(CAM_SPEC_GRID, alpha, dist, el)
    assert res.estimable[0]
    assert abs(res.alpha_deg[0] - expected) < tol


def test_spec_vector_collapse_is_one_row():
    r, l, _c, _ = project_wing(CAM_SPEC_GRID, 30.0, 1000.0, 2.0, 10.0)
    assert np.round(r)[0, 1] == np.round(l)[0, 1]
    assert np.round(r)[0, 0] != np.round(l)[0, 0]


def test_rounded_on_preset_grid_differs_by_pixel_phase():
    # Same geometry on the preset's own grid (cx = (W-1)/2): the rounding phase changes, the 2 deg case
    # no longer collapses; errors stay within what a one-pixel vertical quantum allows.
    res = _rounded_alpha(CAM, np.array([30.0, 30.0, 60.0]), 1000.0, np.array([5.0, 2.0, 5.0]))
    assert res.estimable.all()
    assert abs(res.alpha_deg[0] - 30.0) < 1.0
    assert abs(res.alpha_deg[1]) > 10.0  # not collapsed
    assert abs(res.alpha_deg[2] - 60.0) < 10.0


@pytest.mark.parametrize("alpha", [30.0, 60.0, -45.0, 0.0, 89.0, -89.9])
def test_spec_vectors_exact(alpha):
    r, l, c, _ = project_wing(CAM, alpha, 1000.0, 5.0, 10.0)
    res = estimate_alpha(r, l, c, CAM.K)
    assert abs(res.alpha_deg[0] - alpha) < 1e-9


def test_randomised_exact_grid():
    rng = np.random.default_rng(1)
    n = 5000
    alpha = rng.uniform(-90, 90, n)
    dist = rng.uniform(50, 5000, n)
    el = rng.choice([-1, 1], n) * rng.uniform(0.5, 20, n)
    az = rng.uniform(-20, 20, n)
    r, l, c, _ok = project_wing(CAM, alpha, dist, el, az)
    res = estimate_alpha(r, l, c, CAM.K)
    assert res.estimable.all()
    err = fold_line_angle_deg(res.alpha_deg - alpha)
    assert np.max(np.abs(err)) < 1e-9
    assert np.all((res.alpha_deg >= -90) & (res.alpha_deg < 90))


def test_order_independent_and_centroid_distance_free():
    rng = np.random.default_rng(2)
    alpha = rng.uniform(-89, 89, 200)
    r, l, c, _ = project_wing(CAM, alpha, 800.0, rng.uniform(1, 10, 200), 3.0)
    a1 = estimate_alpha(r, l, c, CAM.K).alpha_deg
    a2 = estimate_alpha(l, r, c, CAM.K).alpha_deg
    np.testing.assert_array_equal(np.isfinite(a1), True)
    assert np.max(np.abs(fold_line_angle_deg(a1 - a2))) < 1e-12


def test_sign_convention_matches_conventions_module():
    # Own aircraft level, flying north; intruder wings-level heading yaw_i, ahead and above.
    # CONVENTIONS: alpha = fold(camera_yaw - intruder_yaw); positive when the image-right tip is farther.
    own_yaw = np.radians(20.0)
    R_wc = world_from_body_rotation(0.0, 0.0, own_yaw) @ BODY_FROM_CAM_FORWARD
    cam_from_world = RigidTransform(R_wc, np.zeros(3)).inverse()
    for intr_yaw_deg in (-150.0, -60.0, 10.0, 45.0, 170.0):
        R_wb = world_from_body_rotation(0.0, 0.0, np.radians(intr_yaw_deg))
        centre = np.array([900.0 * np.cos(own_yaw), 900.0 * np.sin(own_yaw), -60.0])
        tips = centre + np.stack([R_wb @ [0, -5.5, 0], R_wb @ [0, 5.5, 0]])
        uv = CAM.project_world(tips, cam_from_world).uv
        cuv = CAM.project_world(centre, cam_from_world).uv
        res = estimate_alpha(uv[0], uv[1], cuv, CAM.K, R_level_from_cam=level_from_cam_rotation(R_wc))
        expected = fold_line_angle_deg(20.0 - intr_yaw_deg)
        assert abs(fold_line_angle_deg(res.alpha_deg[0] - expected)) < 1e-9
        # positive alpha <=> the tip on the image's right is farther away
        right = int(np.argmax(uv[:, 0]))
        depth = cam_from_world.apply(tips)[:, 2]
        if abs(expected) > 1:
            assert (expected > 0) == (depth[right] > depth[1 - right])


def test_derotation_with_attitude():
    rng = np.random.default_rng(3)
    n = 300
    roll = np.radians(rng.uniform(-30, 30, n))
    pitch = np.radians(rng.uniform(-10, 10, n))
    yaw = np.radians(rng.uniform(-180, 180, n))
    R_wc = world_from_body_rotation(roll, pitch, yaw) @ BODY_FROM_CAM_FORWARD
    R_lc = level_from_cam_rotation(R_wc)
    alpha = rng.uniform(-85, 85, n)
    pr, pl, pm = wing_points_cam(alpha, 1000.0, rng.uniform(3, 8, n), rng.uniform(-5, 5, n))
    # points are in the level frame; bring them into the tilted camera frame
    R_cl = np.swapaxes(R_lc, 1, 2)
    to_cam = lambda p: np.einsum("nij,nj->ni", R_cl, p)
    uv = [CAM.project(to_cam(p)).uv for p in (pr, pl, pm)]
    res = estimate_alpha(*uv, CAM.K, R_level_from_cam=R_lc)
    assert res.estimable.all()
    assert np.max(np.abs(fold_line_angle_deg(res.alpha_deg - alpha))) < 1e-9
    # without derotation the estimate is wrong
    res0 = estimate_alpha(*uv, CAM.K)
    assert np.nanmax(np.abs(fold_line_angle_deg(res0.alpha_deg - alpha))) > 5.0


def test_not_estimable_reasons():
    r, l, c, _ = project_wing(CAM, np.array([30.0, 30.0, 30.0, 30.0]), 1000.0,
                              np.array([5.0, 0.05, 5.0, 5.0]), 0.0)
    r = r.copy()
    r[2] = np.nan
    l = l.copy()
    l[3] = r[3]
    res = estimate_alpha(r, l, c, CAM.K)
    assert res.reason.tolist() == ["ok", "near_horizontal_plane", "nan_pixels", "equal_tips"]
    assert res.estimable.tolist() == [True, False, False, False]
    assert np.isfinite(res.alpha_deg[0]) and np.all(np.isnan(res.alpha_deg[1:]))
    # the threshold is a parameter
    res2 = estimate_alpha(r, l, c, CAM.K, options=DirectionOptions(min_elevation_deg=0.01))
    assert res2.reason[1] == "ok"
    res3 = estimate_alpha(r, l, c, CAM.K, options=DirectionOptions(min_elevation_deg=6.0))
    assert res3.reason[0] == "near_horizontal_plane"


def test_tip_ray_misses_plane():
    # centroid just above the horizon, one tip below it
    c = np.array([[959.5, 539.5 - 10.0]])
    a = np.array([[950.0, 539.5 + 3.0]])
    b = np.array([[970.0, 539.5 - 20.0]])
    res = estimate_alpha(a, b, c, CAM.K, options=DirectionOptions(min_elevation_deg=0.0))
    assert res.reason[0] == "tip_ray_misses_plane" and not res.estimable[0]


def test_strict_and_bad_arguments():
    with pytest.raises(ValueError, match="not estimable"):
        estimate_alpha([[1.0, np.nan]], [[3.0, 4.0]], None, CAM.K, strict=True)
    with pytest.raises(ValueError, match="tip_a_uv"):
        estimate_alpha(np.zeros((3, 3)), np.zeros((3, 2)), None, CAM.K)
    with pytest.raises(ValueError, match="K"):
        estimate_alpha([[1.0, 2.0]], [[3.0, 4.0]], None, np.eye(2))
    with pytest.raises(ValueError, match="differ"):
        estimate_alpha(np.zeros((3, 2)), np.zeros((2, 2)), None, CAM.K)
    with pytest.raises(ValueError, match="R_level_from_cam"):
        estimate_alpha([[1.0, 2.0]], [[3.0, 4.0]], None, CAM.K, R_level_from_cam=np.eye(4))
    with pytest.raises(ValueError, match="min_elevation_deg"):
        DirectionOptions(min_elevation_deg=-1.0)
    with pytest.raises(TypeError):
        DirectionOptions(bogus=1)  # unknown keys rejected


def test_level_rotation_matches_groundtruth_module():
    from vsaa.groundtruth import level_from_cam_rotation as lead_level

    rng = np.random.default_rng(4)
    for _ in range(20):
        R_wc = world_from_body_rotation(*np.radians(rng.uniform([-40, -20, -180], [40, 20, 180]))) @ BODY_FROM_CAM_FORWARD
        np.testing.assert_allclose(level_from_cam_rotation(R_wc), lead_level(R_wc), atol=1e-12)
    with pytest.raises(ValueError, match="vertical"):
        level_from_cam_rotation(np.eye(3))  # optical axis straight down
