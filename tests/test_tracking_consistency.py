"""Why the tracker was inconsistent on the encounter suite, and the fixes (issue 14): the perspective's off-axis
stretch of the span (the 'broadside' size model), the midpoint of the projected tips as the centroid, the
frame-to-frame correlation of pixel rounding, the lattice phase of the Monte Carlo runs, and alpha near the
horizontal plane."""

import numpy as np
import pytest

from evaluation.tracking.alpha_noise import alpha_with_sigma
from evaluation.tracking.ekf import (
    IntruderEKF,
    TrackerOptions,
    broadside_direction_world,
    measurement_function,
    measurement_jacobian,
)
from evaluation.tracking.encounters import tips_measurements
from evaluation.tracking.track import run_tracker
from vsaa.camera import preset

CAM = preset("wvga_70")
# a level camera looking north: x east, y down, z north
R_LEVEL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def _project(P_ned):
    Xc = R_LEVEL @ P_ned
    return (CAM.K @ Xc)[:2] / Xc[2]


def _tips(p, w, b=11.0):
    return _project(p + 0.5 * b * w), _project(p - 0.5 * b * w)


@pytest.mark.parametrize("dim", [6, 7])
def test_broadside_and_two_tip_jacobians_match_finite_differences(dim):
    p = np.array([600.0, -230.0, 40.0])  # 21 deg to the left, 4 deg below
    x = np.concatenate([p, [-40.0, 10.0, 1.0]] + ([[11.3]] if dim == 7 else []))
    for w in (broadside_direction_world(p), np.array([0.3, 0.95, 0.0]) / np.hypot(0.3, 0.95)):
        H = measurement_jacobian(x, R_LEVEL, CAM, 11.0, wing_dir_world=w)
        Hn = np.zeros_like(H)
        for i in range(dim):
            d = np.zeros(dim)
            d[i] = 1e-4
            Hn[:, i] = (measurement_function(x + d, R_LEVEL, CAM, 11.0, wing_dir_world=w)
                        - measurement_function(x - d, R_LEVEL, CAM, 11.0, wing_dir_world=w)) / 2e-4
        np.testing.assert_allclose(H, Hn, rtol=1e-6, atol=1e-8)


def test_broadside_size_keeps_the_off_axis_stretch_that_fx_b_over_range_drops():
    # a wings-level intruder seen square-on 20 deg off the optical axis (the oblique encounters of the suite)
    for off_deg in (0.0, 10.0, 20.0, 30.0):
        p = 800.0 * np.array([np.cos(np.radians(off_deg)), -np.sin(np.radians(off_deg)), 0.0])
        w = broadside_direction_world(p)
        assert abs(w @ p) < 1e-9 and w[2] == 0.0
        a, b = _tips(p, w)
        true_span = np.linalg.norm(a - b)
        broadside = measurement_function(np.r_[p, 0, 0, 0], R_LEVEL, CAM, 11.0, wing_dir_world=w)[2]
        plain = measurement_function(np.r_[p, 0, 0, 0], R_LEVEL, CAM, 11.0)[2]
        assert broadside == pytest.approx(true_span, rel=1e-9)
        # fx b / range is short by cos^2 of the angle off axis along the image's radius (13 % at 20 deg)
        assert plain / true_span == pytest.approx(np.cos(np.radians(off_deg)) ** 2, rel=2e-3)
    assert broadside_direction_world([0.0, 0.0, -100.0]) is None  # straight up: undefined, said so


def test_the_centroid_is_the_midpoint_of_the_projected_tips():
    # an oblique wing 80 m away, off axis: the tips' midpoint is ~1 px off the projection of the wing centre
    p = np.array([80.0, -25.0, 12.0])
    w = np.array([np.cos(np.radians(60.0)), np.sin(np.radians(60.0)), 0.0])
    a, b = _tips(p, w)
    z = measurement_function(np.r_[p, 0, 0, 0], R_LEVEL, CAM, 11.0, wing_dir_world=w)
    np.testing.assert_allclose(z[:2], 0.5 * (a + b), atol=1e-9)
    assert z[2] == pytest.approx(np.linalg.norm(a - b), rel=1e-12)
    assert np.linalg.norm(z[:2] - _project(p)) > 0.5


def test_the_lattice_phase_changes_the_rounding_of_a_centred_wing():
    # a wing centred on the pixel boundary of the centre column: rounded alike in every run without a phase
    c = CAM.cx
    tips = np.array([[[c - 2.2, 200.0], [c + 2.2, 200.0]]])
    z0, _ = tips_measurements(tips)
    assert z0[0, 0] == pytest.approx(c) and z0[0, 2] == pytest.approx(5.0)  # centroid exact, span +0.6 px
    rng = np.random.default_rng(1)
    errs = np.array([tips_measurements(tips, rng.uniform(-0.5, 0.5, 2))[0][0] - [c, 200.0, 4.4]
                     for _ in range(400)])
    assert np.std(errs[:, 0]) > 0.15  # the centroid's rounding is no longer always zero
    assert abs(np.mean(errs[:, 2])) < 0.1  # nor is the span's error always +0.6
    assert np.all(np.abs(errs[:, :2]) <= 0.5 + 1e-9)


def _stationary_sequence(n=80, rate=5.0):
    """An intruder closing slowly head-on on the optical axis: the centroid sits still on the lattice."""
    t = np.arange(n) / rate
    p = np.stack([1500.0 - 10.0 * t, np.full(n, 0.3), np.full(n, -0.2)], 1)
    z = np.array([measurement_function(np.r_[q, -10, 0, 0], R_LEVEL, CAM, 11.0) for q in p])
    z = np.column_stack([np.round(z[:, :2]), z[:, 2]])
    return t, z, np.tile(R_LEVEL, (n, 1, 1))


def test_rounding_decorrelation_inflates_only_where_the_image_stands_still():
    t, z, R = _stationary_sequence()
    opts = TrackerOptions(accel_psd_m2ps3=0.01, sigma_uv_px=0.29, sigma_size_px=0.3)
    white = run_tracker(t, z, R, CAM, options=opts, compute_risk=False)
    corr = run_tracker(t, z, R, CAM, options=opts, compute_risk=False, decorrelation_max=25.0)
    # the still centroid's bearing is no longer believed to 1/sqrt(N): its cross-range sigma stays larger
    assert corr.P[-1, 1, 1] > 3.0 * white.P[-1, 1, 1]
    # the same measurements, a larger covariance: the state estimate moves less but stays finite
    assert np.all(np.isfinite(corr.x[-1]))
    with pytest.raises(ValueError, match="decorrelation_max"):
        run_tracker(t, z, R, CAM, options=opts, compute_risk=False, decorrelation_max=0.5)


def test_broadside_tracker_initialises_and_updates():
    t, z, R = _stationary_sequence(n=10)
    out = run_tracker(t, z, R, CAM, size_model="broadside", compute_risk=False)
    assert out.reason[0] == "init" and all(r == "ok" for r in out.reason[1:])
    ekf = IntruderEKF(CAM)
    ekf.initialise(z[0], R[0])
    with pytest.raises(ValueError, match="size_model"):
        ekf.update(z[1], R[1], size_model="square")
    with pytest.raises(ValueError, match="wing_base"):
        ekf.update(z[1], R[1], size_model="wing", own_vel_ned_mps=[0, 0, 0], wing_base="nope")


def test_alpha_is_uninformative_when_the_tips_vertical_difference_is_below_a_quarter_pixel():
    # 5 px span at 0.9 deg elevation: the tips' vertical difference is at most 0.08 px (the converging NMAC)
    p = np.array([1500.0, -500.0, -1500.0 * np.tan(np.radians(-0.9))])
    w = np.array([np.cos(np.radians(40.0)), np.sin(np.radians(40.0)), 0.0])
    a, b = _tips(p, w, b=11.0)
    tips = np.round(np.array([[a, b]]))
    res = alpha_with_sigma(tips, R_LEVEL[None], CAM.K)
    assert not np.isfinite(res.sigma_rad[0]) and res.reason[0] in ("uninformative", "near_plane", "degenerate") \
        or not np.isfinite(res.alpha_rad[0]), (res.sigma_rad, res.reason)
    # well above the plane the same wing is informative
    p2 = np.array([300.0, -100.0, 300.0 * np.tan(np.radians(12.0))])
    a, b = _tips(p2, w)
    res2 = alpha_with_sigma(np.round(np.array([[a, b]])), R_LEVEL[None], CAM.K)
    assert np.isfinite(res2.sigma_rad[0])
