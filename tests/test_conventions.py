import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsaa import conventions as cv

angle = st.floats(-np.pi + 1e-6, np.pi - 1e-6)
pitch = st.floats(-np.pi / 2 + 1e-4, np.pi / 2 - 1e-4)


@settings(max_examples=200, deadline=None)
@given(angle, pitch, angle)
def test_euler_round_trip(roll, pitch_, yaw):
    R = cv.world_from_body_rotation(roll, pitch_, yaw)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    r2, p2, y2 = cv.euler_zyx_from_rotation(R)
    assert np.allclose([r2, p2, y2], [roll, pitch_, yaw], atol=1e-9)


def test_euler_vectorised_and_gimbal_lock():
    rng = np.random.default_rng(0)
    e = rng.uniform(-1, 1, (50, 3))
    R = cv.world_from_body_rotation(e[:, 0], e[:, 1], e[:, 2])
    assert R.shape == (50, 3, 3)
    back = np.stack(cv.euler_zyx_from_rotation(R), -1)
    assert np.allclose(back, e, atol=1e-12)
    R_lock = cv.world_from_body_rotation(0.3, np.pi / 2, 0.2)
    r, p, y = cv.euler_zyx_from_rotation(R_lock)
    assert np.allclose(cv.world_from_body_rotation(r, p, y), R_lock, atol=1e-9)


def test_zyx_order_matches_spec():
    # A pure yaw of 90 deg turns the nose (body x) to the east (world y).
    assert np.allclose(cv.world_from_body_rotation(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    # Positive pitch raises the nose (world z is down).
    assert cv.world_from_body_rotation(0, 0.1, 0)[2, 0] < 0
    # Positive roll puts the right wing down.
    assert cv.world_from_body_rotation(0.1, 0, 0)[2, 1] > 0


def test_forward_mount_axes():
    B = cv.BODY_FROM_CAM_FORWARD
    assert np.allclose(B @ [0, 0, 1], [1, 0, 0])   # optical axis -> nose
    assert np.allclose(B @ [1, 0, 0], [0, 1, 0])   # image right -> right wing
    assert np.allclose(B @ [0, 1, 0], [0, 0, 1])   # image down -> body down
    assert np.allclose(cv.body_from_cam_rotation(), B)
    # Tilting down: the optical axis gets a positive (down) body z component.
    assert cv.body_from_cam_rotation(0, np.radians(-10), 0)[2, 2] > 0


@settings(max_examples=100, deadline=None)
@given(angle, pitch, angle, st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3))
def test_rigid_transform_round_trip(r, p, y, t):
    T = cv.RigidTransform(cv.world_from_body_rotation(r, p, y), np.array(t))
    x = np.array([[1.0, 2.0, 3.0], [-5.0, 0.5, 100.0]])
    assert np.allclose(T.inverse().apply(T.apply(x)), x, atol=1e-8)
    assert np.allclose((T @ T.inverse()).matrix(), np.eye(4), atol=1e-9)
    assert np.allclose(cv.RigidTransform.from_matrix(T.matrix()).t, T.t)
    assert np.allclose(T.apply(T.centre * 0 + T.inverse().t), 0, atol=1e-6)


def test_rigid_transform_rejects_bad_input():
    with pytest.raises(ValueError, match="R"):
        cv.RigidTransform(np.diag([1, 1, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="t"):
        cv.RigidTransform(np.eye(3), np.zeros(2))


def test_ned_enu_round_trip():
    p = np.array([10.0, 20.0, -30.0])  # 10 N, 20 E, 30 up
    assert np.allclose(cv.ENU_FROM_NED @ p, [20, 10, 30])
    assert np.allclose(cv.NED_FROM_ENU @ cv.ENU_FROM_NED, np.eye(3))
    assert np.isclose(np.linalg.det(cv.ENU_FROM_NED), 1)  # both frames are right-handed


@settings(max_examples=100, deadline=None)
@given(angle, pitch, angle, st.lists(st.floats(-5e3, 5e3), min_size=3, max_size=3),
       st.lists(st.floats(-5e3, 5e3), min_size=3, max_size=3))
def test_blender_camera_matrix_round_trip(r, p, y, c, origin):
    R_wc = cv.world_from_body_rotation(r, p, y) @ cv.BODY_FROM_CAM_FORWARD
    cam_from_world = cv.RigidTransform(R_wc, np.array(c)).inverse()
    M = cv.blender_matrix_world_from_cam_from_world(cam_from_world, origin)
    assert np.isclose(np.linalg.det(M[:3, :3]), 1.0)
    back = cv.cam_from_world_from_blender_matrix_world(M, origin)
    assert np.allclose(back.R, cam_from_world.R, atol=1e-12)
    assert np.allclose(back.t, cam_from_world.t, atol=1e-7)


def test_blender_camera_looks_along_minus_z():
    # Level forward camera heading north: Blender camera's -Z must point to Blender +Y (north), +Y up (+Z).
    cam_from_world = cv.RigidTransform(cv.BODY_FROM_CAM_FORWARD, np.zeros(3)).inverse()
    M = cv.blender_matrix_world_from_cam_from_world(cam_from_world)
    assert np.allclose(M[:3, :3] @ [0, 0, -1], [0, 1, 0])
    assert np.allclose(M[:3, :3] @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(M[:3, :3] @ [1, 0, 0], [1, 0, 0])  # image right = east


def test_pixel_centre_convention():
    assert cv.image_extent_px(4, 3) == ((-0.5, 3.5), (-0.5, 2.5))
    uv = np.array([[0.0, 0.0], [0.49, -0.49], [3.49, 2.49], [3.5, 0.0], [-0.51, 0.0]])
    assert cv.uv_inside_image(uv, 4, 3).tolist() == [True, True, True, False, False]
    assert cv.pixel_index([[0.49, 0.51]]).tolist() == [[0, 1]]
    st_ = cv.uv_to_normalised_texture(np.array([[-0.5, -0.5], [3.5, 2.5]]), 4, 3)
    assert np.allclose(st_, [[0, 0], [1, 1]])
    assert np.allclose(cv.normalised_texture_to_uv(st_, 4, 3), [[-0.5, -0.5], [3.5, 2.5]])


def test_fold_line_angle():
    assert np.allclose(cv.fold_line_angle_deg([120.0, -120.0, 90.0, -90.0, 30.0, 180.0]),
                       [-60.0, 60.0, -90.0, -90.0, 30.0, 0.0])
