"""Alpha with its own uncertainty (issue 14): the propagated sigma against thesis 1.2's rounded-pixel errors,
the wing size model's Jacobians by finite differences, the consider wingspan and the NIS-gated alpha update."""

import numpy as np
import pytest

from evaluation.direction.geometry import project_wing
from evaluation.tracking.alpha_noise import AlphaNoiseOptions, alpha_with_sigma
from evaluation.tracking.ekf import (
    IntruderEKF,
    TrackerOptions,
    blended_size_measurement,
    heading_blend_weight,
    measurement_function,
    size_heading_derivative,
    wing_direction_from_state,
)
from vsaa.camera import preset
from vsaa.conventions import BODY_FROM_CAM_FORWARD, world_from_body_rotation

CAM = preset("hd1080_50")
# a level camera looking north: x east, y down, z north
R_LEVEL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def _R_cw(roll_deg=5.0, pitch_deg=-3.0, yaw_deg=20.0):
    R_wb = world_from_body_rotation(*np.radians([roll_deg, pitch_deg, yaw_deg]))
    return (R_wb @ BODY_FROM_CAM_FORWARD).T


def _rounded_case(alpha_deg, dist, el, n=300, seed=0):
    rng = np.random.default_rng(seed)
    pix = np.degrees(np.arctan(1 / CAM.fx_px))
    E = el + rng.uniform(-0.5, 0.5, n) * pix
    Z = 10 + rng.uniform(-0.5, 0.5, n) * pix
    r, l, _, _ = project_wing(CAM, np.full(n, alpha_deg), dist, E, Z)
    return np.stack([np.round(r), np.round(l)], 1), np.tile(R_LEVEL, (n, 1, 1))


def test_sigma_grows_towards_the_horizontal_plane_and_with_range():
    # thesis 1.2: "the closer the intruder is to the horizontal (y) axis the bigger the error of the alpha";
    # "the bigger the distance ... the spatial discretization gives higher error value"
    med = {}
    for el in (2.0, 5.0, 10.0):
        for d in (500.0, 1000.0, 2000.0):
            tips, R = _rounded_case(30.0, d, el)
            s = alpha_with_sigma(tips, R, CAM.K).sigma_rad
            med[el, d] = np.degrees(np.median(np.where(np.isfinite(s), s, 1e3)))
    # (1e3 = uninformative: the tips' largest vertical difference, span * sin(elevation), is under a pixel)
    for d in (500.0, 1000.0, 2000.0):
        assert med[2.0, d] >= med[5.0, d] >= med[10.0, d] and med[2.0, d] > med[10.0, d], med
    for el in (5.0, 10.0):
        assert med[el, 500.0] <= med[el, 1000.0] <= med[el, 2000.0] and med[el, 500.0] < med[el, 2000.0], med
    assert med[10.0, 500.0] < med[10.0, 1000.0] < med[10.0, 2000.0] < 1e3, med


@pytest.mark.parametrize("alpha_deg,dist,el", [(30.0, 500.0, 5.0), (60.0, 1000.0, 5.0), (30.0, 1000.0, 10.0),
                                               (60.0, 2000.0, 10.0), (45.0, 500.0, 10.0), (60.0, 500.0, 5.0)])
def test_sigma_matches_the_rounded_pixel_errors_of_thesis_1_2(alpha_deg, dist, el):
    tips, R = _rounded_case(alpha_deg, dist, el, n=400, seed=3)
    res = alpha_with_sigma(tips, R, CAM.K)
    err = np.mod(np.degrees(res.alpha_rad) - alpha_deg + 90, 180) - 90
    rms = np.sqrt(np.nanmean(err**2))
    pred = np.degrees(np.sqrt(np.mean(np.where(np.isfinite(res.sigma_rad), res.sigma_rad, np.nan) ** 2)))
    # a lattice is not Gaussian: the (inflated) sigma is never below the measured RMS error (never
    # overconfident, which the NIS gate would pay for) and within a factor of 20 of it (measured: 1.3-14x)
    assert pred / 20 < max(rms, 0.3) <= pred, (rms, pred)


def test_roll_jitter_dominates_near_the_horizon():
    tips, R = _rounded_case(20.0, 500.0, 5.0, n=50)
    s0 = np.median(alpha_with_sigma(tips, R, CAM.K).sigma_rad)
    s1 = np.median(alpha_with_sigma(tips, R, CAM.K, AlphaNoiseOptions(attitude_sigma_deg=1.0)).sigma_rad)
    # roll phi shifts the tips' vertical difference: sigma_alpha ~ sigma_phi / tan(elevation) (11 deg at 5 deg)
    assert np.degrees(s1) > 8.0 > np.degrees(s0) / 1.5
    assert s1 > s0


def test_near_the_horizontal_plane_alpha_is_uninformative_or_not_estimable():
    tips, R = _rounded_case(30.0, 2000.0, 0.3, n=50)
    res = alpha_with_sigma(tips, R, CAM.K, AlphaNoiseOptions(attitude_sigma_deg=1.0))
    # nearly all frames (one sub-pixel phase in 50 lands where the sigma points agree: the gate is for that)
    assert np.mean(~np.isfinite(res.sigma_rad)) >= 0.95
    assert set(res.reason) <= {"ok", "uninformative", "near_horizontal_plane", "equal_tips"}
    assert res.informative.mean() <= 0.05
    nan_tips = np.full((2, 2, 2), np.nan)
    r2 = alpha_with_sigma(nan_tips, np.tile(R_LEVEL, (2, 1, 1)), CAM.K)
    assert list(r2.reason) == ["nan_pixels", "nan_pixels"] and np.all(np.isinf(r2.sigma_rad))


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="tips_uv"):
        alpha_with_sigma(np.zeros((3, 4)), np.tile(R_LEVEL, (3, 1, 1)), CAM.K)
    with pytest.raises(ValueError, match="R_cam_from_world"):
        alpha_with_sigma(np.zeros((3, 2, 2)), R_LEVEL, CAM.K)
    with pytest.raises(ValueError, match="attitude_sigma_deg"):
        AlphaNoiseOptions(attitude_sigma_deg=-1.0)
    with pytest.raises(ValueError, match="inflation"):
        AlphaNoiseOptions(inflation=0.5)


def _state(dim, rng):
    R = _R_cw(4.0, -2.0, 30.0)
    p = R.T @ np.array([60.0, -25.0, 700.0])
    x = np.concatenate([p, rng.normal(0, 20, 3)] + ([[11.2]] if dim == 7 else []))
    return x, R


@pytest.mark.parametrize("dim", [6, 7])
@pytest.mark.parametrize("lam", [0.0, 0.4, 1.0])
def test_blended_size_model_jacobian_matches_finite_differences(dim, lam):
    x, R = _state(dim, np.random.default_rng(5))
    w = wing_direction_from_state(x, [25.0, 3.0, 0.0])
    z, H = blended_size_measurement(x, R, CAM, 11.0, w, lam)
    Hn = np.zeros_like(H)
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = 1e-4
        Hn[:, i] = (blended_size_measurement(x + d, R, CAM, 11.0, w, lam)[0]
                    - blended_size_measurement(x - d, R, CAM, 11.0, w, lam)[0]) / 2e-4
    np.testing.assert_allclose(H, Hn, rtol=1e-6, atol=1e-8)
    plain = measurement_function(x, R, CAM, 11.0)
    wing = measurement_function(x, R, CAM, 11.0, wing_dir_world=w)
    assert z[2] == pytest.approx((1 - lam) * plain[2] + lam * wing[2])


def test_size_heading_derivative_matches_finite_differences():
    x, R = _state(6, np.random.default_rng(6))
    v_own = np.array([25.0, 0.0, 0.0])
    vi = x[3:6] + v_own
    psi = np.arctan2(vi[1], vi[0])

    def s_of(p):
        w = np.array([-np.sin(p), np.cos(p), 0.0])
        return measurement_function(x, R, CAM, 11.0, wing_dir_world=w)[2]
    num = (s_of(psi + 1e-6) - s_of(psi - 1e-6)) / 2e-6
    assert size_heading_derivative(x, R, CAM, 11.0, v_own) == pytest.approx(num, rel=1e-5)


def test_heading_blend_weight_goes_from_plain_to_wing():
    x = np.array([800.0, 50.0, -30.0, -60.0, 5.0, 0.0])
    v_own = np.array([25.0, 0.0, 0.0])
    P_known = np.diag([100.0] * 3 + [0.5, 0.5, 0.5])
    P_unknown = np.diag([100.0] * 3 + [40.0**2] * 3)
    s = np.radians(12.0)
    assert heading_blend_weight(x, P_known, v_own, s) > 0.95
    assert heading_blend_weight(x, P_unknown, v_own, s) < 0.05
    x_slow = x.copy()
    x_slow[3:5] = -v_own[:2]  # intruder ground speed ~0: heading undefined
    assert heading_blend_weight(x_slow, P_known, v_own, s) == 0.0


def test_consider_wingspan_stays_at_its_prior_and_keeps_its_variance():
    R = _R_cw(0.0, 0.0, 0.0)
    opts = TrackerOptions(wingspan_sigma_m=0.35, wingspan_consider=True, accel_psd_m2ps3=0.05)
    ekf = IntruderEKF(CAM, opts)
    x = np.array([900.0, 20.0, -15.0, -70.0, 0.0, 0.0, 11.27])
    for k in range(30):
        z = measurement_function(x, R, CAM)
        if k == 0:
            assert ekf.initialise(z, R).ok
        else:
            ekf.predict(0.2)
            assert ekf.update(z, R).ok
        x[:3] += 0.2 * x[3:6]
    assert ekf.x[6] == pytest.approx(11.0)
    assert ekf.P[6, 6] == pytest.approx(0.35**2)
    # the span's share of the range uncertainty is kept: sigma_r / r >= sigma_b / b
    assert ekf.range_sigma_m() / ekf.range_m() > 0.9 * 0.35 / 11.0


def test_alpha_update_is_gated_and_infinite_sigma_is_uninformative():
    R = _R_cw(0.0, 0.0, 0.0)
    ekf = IntruderEKF(CAM, TrackerOptions())
    z = measurement_function(np.array([900.0, 20.0, -15.0, 0, 0, 0]), R, CAM)
    ekf.initialise(z, R, alpha_rad=np.radians(10.0), alpha_sigma_rad=np.radians(2.0))
    v_own = np.array([25.0, 0.0, 0.0])
    assert ekf.update_alpha(np.radians(10.0), R, v_own, sigma_rad=np.inf).reason == "uninformative"
    far = ekf.update_alpha(np.radians(70.0), R, v_own, sigma_rad=np.radians(1.0))
    assert far.reason == "gated" and far.nis > ekf.options.alpha_gate_nis
    with pytest.raises(ValueError, match="sigma_rad"):
        ekf.update_alpha(0.1, R, v_own, sigma_rad=0.0)
