"""Intruder EKF: Jacobians, process model, initialisation, missed detections, filterpy agreement."""

import numpy as np
import pytest

from evaluation.tracking.ekf import (
    IntruderEKF,
    TrackerOptions,
    alpha_function,
    alpha_jacobian,
    camera_yaw_rad,
    measurement_function,
    measurement_jacobian,
    process_matrices,
)
from evaluation.tracking.track import run_tracker
from vsaa.camera import preset
from vsaa.conventions import BODY_FROM_CAM_FORWARD, world_from_body_rotation

CAM = preset("hd1080_50")
WVGA = preset("wvga_70")


def _R_cw(roll_deg=5.0, pitch_deg=-3.0, yaw_deg=20.0):
    R_wb = world_from_body_rotation(*np.radians([roll_deg, pitch_deg, yaw_deg]))
    return (R_wb @ BODY_FROM_CAM_FORWARD).T


def _num_jac(f, x, eps):
    x = np.asarray(x, float)
    cols = []
    for i in range(len(x)):
        d = np.zeros_like(x)
        d[i] = eps[i]
        cols.append((np.atleast_1d(f(x + d)) - np.atleast_1d(f(x - d))) / (2 * eps[i]))
    return np.stack(cols, -1)


@pytest.mark.parametrize("dim", [6, 7])
@pytest.mark.parametrize("seed", range(5))
def test_measurement_jacobian_matches_finite_differences(dim, seed):
    rng = np.random.default_rng(seed)
    R = _R_cw(*rng.uniform(-30, 30, 3))
    # a point in front of the camera, 200-2000 m away
    d_cam = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), 1.0])
    p = R.T @ (d_cam / np.linalg.norm(d_cam) * rng.uniform(200, 2000))
    x = np.concatenate([p, rng.normal(0, 30, 3)] + ([[rng.uniform(8, 14)]] if dim == 7 else []))
    H = measurement_jacobian(x, R, CAM, 11.0)
    Hn = _num_jac(lambda xx: measurement_function(xx, R, CAM, 11.0), x, np.full(dim, 1e-3))
    assert H.shape == (3, dim)
    np.testing.assert_allclose(H, Hn, rtol=1e-6, atol=1e-9)


def test_alpha_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    for _ in range(10):
        x = np.concatenate([rng.normal(0, 500, 3), rng.normal(0, 30, 3)])
        v_own = np.array([25.0, 3.0, 0.0])
        yaw = rng.uniform(-np.pi, np.pi)
        f = lambda xx, yaw=yaw, v_own=v_own: alpha_function(xx, yaw, v_own)
        # stay away from the fold discontinuity
        if abs(abs(f(x)) - np.pi / 2) < 0.05:
            continue
        np.testing.assert_allclose(alpha_jacobian(x, yaw, v_own), _num_jac(f, x, np.full(6, 1e-4)),
                                   rtol=1e-6, atol=1e-10)


def test_measurement_function_is_the_pinhole_projection():
    R = _R_cw()
    p = R.T @ np.array([30.0, -12.0, 900.0])
    z = measurement_function(np.concatenate([p, np.zeros(3)]), R, CAM, 11.0)
    uv = CAM.project(np.array([30.0, -12.0, 900.0])).uv[0]
    np.testing.assert_allclose(z[:2], uv, atol=1e-9)
    assert z[2] == pytest.approx(CAM.fx_px * 11.0 / np.linalg.norm(p))


def test_process_matrices():
    F, Q, B = process_matrices(0.1, 2.0)
    T, q = 0.1, 2.0
    assert Q[0, 0] == pytest.approx(q * T**3 / 3)
    assert Q[0, 3] == pytest.approx(q * T**2 / 2)
    assert Q[3, 3] == pytest.approx(q * T)
    assert F[1, 4] == pytest.approx(T)
    np.testing.assert_allclose(Q, Q.T)
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    # own acceleration of +1 m/s^2 north makes the relative velocity decrease by T
    assert (B @ np.array([1.0, 0, 0]))[3] == pytest.approx(-T)
    with pytest.raises(ValueError, match="dt_s"):
        process_matrices(0.0, 1.0)


def test_initialise_range_from_size_and_direction_from_centroid():
    R = _R_cw()
    p_true = R.T @ np.array([40.0, 10.0, 1200.0])
    z = measurement_function(np.concatenate([p_true, np.zeros(3)]), R, CAM, 11.0)
    ekf = IntruderEKF(CAM, TrackerOptions())
    assert ekf.initialise(z, R, own_vel_ned_mps=[25, 0, 0]).ok
    np.testing.assert_allclose(ekf.x[:3], p_true, rtol=1e-9)
    np.testing.assert_allclose(ekf.x[3:6], [-25, 0, 0])
    # range standard deviation = r * sigma_s / s
    assert ekf.range_sigma_m() == pytest.approx(np.linalg.norm(p_true) * 0.5 / z[2], rel=1e-6)


def test_initialise_velocity_from_alpha_picks_the_closing_heading():
    R = _R_cw(0, 0, 0)  # camera looks north
    p_true = np.array([1000.0, 0.0, 0.0])
    z = measurement_function(np.concatenate([p_true, np.zeros(3)]), R, CAM, 11.0)
    ekf = IntruderEKF(CAM, TrackerOptions(intruder_speed_prior_mps=40.0))
    ekf.initialise(z, R, own_vel_ned_mps=[25, 0, 0], alpha_rad=0.0)
    # head-on: intruder flies south at the prior speed
    np.testing.assert_allclose(ekf.x[3:6], [-65.0, 0.0, 0.0], atol=1e-9)
    assert camera_yaw_rad(R) == pytest.approx(0.0)


def test_bad_and_missing_measurements():
    ekf = IntruderEKF(CAM)
    R = _R_cw()
    assert ekf.initialise([np.nan, 1, 2], R).reason == "missed"
    assert ekf.initialise([1, 1, -2], R).reason == "bad_measurement"
    with pytest.raises(ValueError, match="not initialised"):
        ekf.predict(0.1)
    with pytest.raises(ValueError, match="z"):
        ekf.initialise([1, 2], R)
    with pytest.raises(ValueError, match="camera"):
        IntruderEKF("hd1080_50")
    with pytest.raises(ValueError, match="accel_psd_m2ps3"):
        TrackerOptions(accel_psd_m2ps3=-1.0)


def test_missed_detection_predicts_only():
    ekf = IntruderEKF(CAM)
    R = _R_cw(0, 0, 0)
    ekf.initialise([959.5, 539.5, 22.0], R)
    P0 = ekf.P.copy()
    ekf.predict(0.1)
    x1 = ekf.x.copy()
    res = ekf.update([np.nan, np.nan, np.nan], R)
    assert not res.ok and res.reason == "missed" and np.isnan(res.nis)
    np.testing.assert_array_equal(ekf.x, x1)
    assert np.trace(ekf.P) > np.trace(P0)


def test_one_step_agrees_with_filterpy():
    from filterpy.kalman import ExtendedKalmanFilter

    R = _R_cw()
    ekf = IntruderEKF(CAM, TrackerOptions(iterations=1))
    ekf.initialise([1000.0, 500.0, 25.0], R, own_vel_ned_mps=[25, 0, 0])
    fp = ExtendedKalmanFilter(dim_x=6, dim_z=3)
    fp.x = ekf.x.reshape(6, 1).copy()
    fp.P = ekf.P.copy()
    ekf.predict(0.1, u=[0.5, -0.2, 0.0])
    F, Q, B = process_matrices(0.1, ekf.options.accel_psd_m2ps3)
    fp.F, fp.Q, fp.B = F, Q, B
    fp.predict(u=np.array([[0.5], [-0.2], [0.0]]))
    np.testing.assert_allclose(fp.x[:, 0], ekf.x, rtol=1e-12)
    z = np.array([1001.0, 499.2, 25.3])
    res = ekf.update(z, R)
    fp.update(z.reshape(3, 1), lambda x: measurement_jacobian(x[:, 0], R, CAM),
              lambda x: measurement_function(x[:, 0], R, CAM).reshape(3, 1), R=ekf.R)
    np.testing.assert_allclose(fp.x[:, 0], ekf.x, rtol=1e-9)
    np.testing.assert_allclose(fp.P, ekf.P, rtol=1e-7, atol=1e-9)
    y = fp.y[:, 0]
    assert res.nis == pytest.approx(float(y @ np.linalg.solve(fp.S, y)), rel=1e-9)


def _head_on(seed, n=100, rate=10.0, q=0.2, wingspan=11.0, own_acc=None):
    """Level own flight north at 25 m/s, intruder head-on at 20 m/s from 1 km.

    ``own_acc(t)`` -> (3,) own acceleration (NED); returns t, z, R, X, v_own, a_own.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    R = np.repeat(_R_cw(0, 0, 0)[None], n, 0)
    T = 1 / rate
    F, Q, B = process_matrices(T, q)
    a_own = np.array([own_acc(tt) if own_acc else np.zeros(3) for tt in t])
    v_own = np.zeros((n, 3))
    v_own[0] = [25.0, 0.0, 0.0]
    X = np.zeros((n, 6))
    X[0] = np.array([1000.0, 5.0, -20.0, -45.0, 0.0, 0.0])
    for k in range(1, n):
        v_own[k] = v_own[k - 1] + a_own[k - 1] * T
        X[k] = F @ X[k - 1] + B @ a_own[k - 1] + rng.multivariate_normal(np.zeros(6), Q)
    z = np.array([measurement_function(x, R[0], CAM, wingspan) for x in X])
    z += rng.normal(0, 0.5, z.shape)
    return t, z, R, X, v_own


def test_filter_is_consistent_on_a_linear_head_on_closure():
    nees, nis = [], []
    for seed in range(20):
        t, z, R, X, v_own = _head_on(seed)
        out = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own,
                          options=TrackerOptions(accel_psd_m2ps3=0.2), compute_risk=False)
        e = out.x - X
        nees.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(out.P), e))
        nis.append(out.nis[1:])
    nees, nis = np.array(nees), np.array(nis)
    # 20 runs x 100 steps: the mean NEES of a consistent filter is 6 (dof); NIS 3.
    assert 5.0 < nees[:, 10:].mean() < 7.0
    assert 2.6 < nis.mean() < 3.4
    # range error at the end, in percent of range
    assert np.median(np.abs(out.range_m - np.linalg.norm(X[:, :3], axis=1))[-10:] /
                     np.linalg.norm(X[-10:, :3], axis=1)) < 0.03


def test_wingspan_state_becomes_observable_with_an_own_manoeuvre():
    # With constant own velocity the scene scale (hence b) is nearly unobservable from bearings and size
    # (only the intruder's velocity prior constrains it); a known own lateral manoeuvre makes it observable.
    opts = TrackerOptions(accel_psd_m2ps3=0.01, wingspan_sigma_m=2.0)
    weave = lambda tt: np.array([0.0, 4.0 * np.sin(2 * np.pi * tt / 4.0), 0.0])
    sd, est = {}, {}
    for name, acc in (("straight", None), ("weave", weave)):
        t, z, R, _, v_own = _head_on(1, n=150, q=0.01, own_acc=acc, wingspan=9.0)
        out = run_tracker(t, z, R, CAM, options=opts, own_vel_ned_mps=v_own, compute_risk=False)
        assert out.x.shape[1] == 7
        sd[name], est[name] = np.sqrt(out.P[-1, 6, 6]), out.x[-1, 6]
    assert sd["weave"] < 0.5 * sd["straight"]
    assert abs(est["weave"] - 9.0) < 3 * sd["weave"]
    assert abs(est["weave"] - 9.0) < 1.0


def test_alpha_at_initialisation_and_as_a_measurement_speeds_up_velocity_convergence():
    from evaluation.tracking.simulate import STANDARD_ENCOUNTERS, simulate_encounter

    spec = next(s for s in STANDARD_ENCOUNTERS if s.name == "crossing_hit")
    err = {False: [], True: []}
    nees = []
    for seed in range(8):
        sim = simulate_encounter(spec, seed=seed)
        for use in (False, True):
            out = run_tracker(sim.t_s, sim.z, sim.R_cam_from_world, sim.camera,
                              own_vel_ned_mps=sim.own_vel_ned_mps, alpha_rad=sim.alpha_meas_rad,
                              use_alpha_init=use, use_alpha_update=use,
                              options=TrackerOptions(accel_psd_m2ps3=spec.accel_psd_m2ps3), compute_risk=False)
            err[use].append(np.linalg.norm(out.x[:30, 3:6] - sim.x_true[:30, 3:6], axis=1))
            if use:
                e = out.x - sim.x_true
                nees.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(out.P), e))
    e0, e1 = np.mean(err[False], axis=0), np.mean(err[True], axis=0)
    # first 3 s: the velocity error with alpha is at most half of the one without
    assert np.mean(e1) < 0.5 * np.mean(e0)
    assert 3.0 < np.mean(nees) < 9.0


def test_iterated_update_stays_consistent_after_a_long_gap():
    # 13.5 s without detections, then re-acquisition at ~400 m: the plain EKF's update linearised about
    # the poor prediction overshoots (NEES in the thousands); the damped iterated EKF does not.
    worst = {}
    for it in (1, 5):
        peaks = []
        for seed in range(6):
            t, z, R, X, v_own = _head_on(seed, n=200, q=0.5)
            z[15:150] = np.nan
            out = run_tracker(t, z, R, CAM, options=TrackerOptions(accel_psd_m2ps3=0.5, iterations=it),
                              own_vel_ned_mps=v_own, compute_risk=False)
            assert all(r == "missed" for r in out.reason[15:150])
            e = out.x - X
            peaks.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(out.P), e)[150:160].max())
        worst[it] = np.median(peaks)
    assert worst[5] < 25.0
    assert worst[1] > 10 * worst[5]


@pytest.mark.parametrize("dim", [6, 7])
def test_wing_size_model_jacobian_and_projection(dim):
    from evaluation.tracking.ekf import wing_direction_from_alpha

    rng = np.random.default_rng(11)
    R = _R_cw(4.0, -2.0, 30.0)
    p = R.T @ np.array([60.0, -25.0, 700.0])
    x = np.concatenate([p, rng.normal(0, 20, 3)] + ([[11.0]] if dim == 7 else []))
    w = wing_direction_from_alpha(np.radians(35.0), R)
    H = measurement_jacobian(x, R, CAM, 11.0, wing_dir_world=w)
    Hn = _num_jac(lambda xx: measurement_function(xx, R, CAM, 11.0, wing_dir_world=w), x, np.full(dim, 1e-3))
    np.testing.assert_allclose(H, Hn, rtol=1e-6, atol=1e-9)
    # against the projected tips of an 11 m wing at that point
    tips = CAM.project((R @ (p[None] + np.outer([-5.5, 5.5], w)).T).T).uv
    s = measurement_function(x, R, CAM, 11.0, wing_dir_world=w)[2]
    assert s == pytest.approx(np.linalg.norm(tips[1] - tips[0]), rel=2e-3)


def test_wing_size_model_removes_the_foreshortening_bias():
    from evaluation.tracking.simulate import STANDARD_ENCOUNTERS, simulate_encounter

    spec = next(s for s in STANDARD_ENCOUNTERS if s.name == "crossing_near_miss")
    bias = {}
    for model in ("range", "wing"):
        errs = []
        for seed in range(4):
            sim = simulate_encounter(spec, size_source="wingtips", seed=seed)
            out = run_tracker(sim.t_s, sim.z, sim.R_cam_from_world, sim.camera, own_vel_ned_mps=sim.own_vel_ned_mps,
                              alpha_rad=sim.alpha_meas_rad, size_model=model,
                              options=TrackerOptions(accel_psd_m2ps3=spec.accel_psd_m2ps3), compute_risk=False)
            tr = np.linalg.norm(sim.x_true[:, :3], axis=1)
            errs.append(((out.range_m - tr) / tr)[:50])
        bias[model] = abs(np.nanmean(errs))
    # the wing of a crossing intruder is seen obliquely (span 10-27 % short): range 'range' is biased
    assert bias["range"] > 0.08
    assert bias["wing"] < 0.03


def test_wingspan_state_relinearises_after_a_long_gap():
    # the 7-state filter (span estimated) keeps the plain EKF update, except where that step is far from
    # linear: after 13.5 s without detections it iterates (TrackerOptions.relinearise_threshold)
    worst = {}
    for thr in (np.inf, 1.0):
        peaks, n_iter = [], 0
        for seed in range(6):
            t, z, R, X, v_own = _head_on(seed, n=200, q=0.5)
            z[15:150] = np.nan
            opt = TrackerOptions(accel_psd_m2ps3=0.5, wingspan_sigma_m=0.35, relinearise_threshold=thr)
            ekf = IntruderEKF(CAM, opt)
            ekf.initialise(z[0], R[0], own_vel_ned_mps=v_own[0])
            nees = []
            for k in range(1, 160):
                ekf.predict(t[k] - t[k - 1])
                ekf.update(z[k], R[k])
                n_iter += ekf.relinearised
                if k >= 150:
                    e = ekf.x[:6] - X[k]
                    nees.append(e @ np.linalg.solve(ekf.P[:6, :6], e))
            peaks.append(max(nees))
        worst[thr] = (np.median(peaks), n_iter)
    assert worst[np.inf][1] == 0
    assert 1 <= worst[1.0][1] <= 6 * 5  # only around the re-acquisition
    assert worst[1.0][0] < 25.0
    assert worst[np.inf][0] > 10 * worst[1.0][0]


def test_relinearise_threshold_is_validated():
    with pytest.raises(ValueError, match="relinearise_threshold"):
        TrackerOptions(relinearise_threshold=0.0)


def test_aspect_centroid_noise_covers_an_oblique_wing_and_scales_as_the_perspective():
    from evaluation.tracking.ekf import aspect_centroid_cov_px2, broadside_direction_world

    cam = preset("wvga_70")
    R = _R_cw(3.0, -2.0, 10.0)
    rng = np.random.default_rng(3)
    for depth in (75.0, 150.0):
        p = R.T @ np.array([20.0, 0.3 * depth, depth])  # ~17 deg below the axis, off to the side
        x = np.r_[p, 0.0, 0.0, 0.0, 11.27]
        base = broadside_direction_world(p)
        C = aspect_centroid_cov_px2(x, R, cam, base_dir_world=base)
        c0 = measurement_function(x, R, cam, wing_dir_world=base)[:2]
        # the grid's second moment is that of headings drawn uniformly (Monte Carlo)
        psi = rng.uniform(0, np.pi, 4000)
        off = np.array([measurement_function(x, R, cam, wing_dir_world=np.array([-np.sin(a), np.cos(a), 0.0]))[:2]
                        - c0 for a in psi])
        np.testing.assert_allclose(C, off.T @ off / len(psi), rtol=0.05, atol=0.03 * np.trace(C))
        # an oblique wing (55 deg off broadside) sits within 2 sigma of the model's centroid, and off it by > 0.1 px
        w = np.array([[np.cos(0.96), -np.sin(0.96), 0], [np.sin(0.96), np.cos(0.96), 0], [0, 0, 1]]) @ base
        d = measurement_function(x, R, cam, wing_dir_world=w)[:2] - c0
        assert 0.1 * (75.0 / depth) ** 2 < np.linalg.norm(d) < 2 * np.sqrt(np.trace(C))
        if depth == 75.0:
            near = np.trace(C)
    assert near / np.trace(C) == pytest.approx(16.0, rel=0.15)  # a (b/2)^2 / Z^2 offset: variance ~ 1 / Z^4


def test_aspect_frames_adds_the_aspect_noise_to_the_centroid():
    from evaluation.tracking.ekf import aspect_centroid_cov_px2, broadside_direction_world

    cam = preset("wvga_70")
    R = _R_cw(0.0, 0.0, 0.0)
    S = {}
    for n in (0.0, 4.0):
        ekf = IntruderEKF(cam, TrackerOptions(wingspan_m=11.0))
        z = measurement_function(np.r_[R.T @ np.array([5.0, 20.0, 90.0]), 0, 0, 0], R, cam, 11.0,
                                 wing_dir_world=broadside_direction_world(R.T @ np.array([5.0, 20.0, 90.0])))
        ekf.initialise(z, R, broadside=True)
        ekf.update(z, R, size_model="broadside", aspect_frames=n)
        S[n] = ekf.S.copy()
        x0 = ekf.x
    C = aspect_centroid_cov_px2(x0, R, cam, 11.0, base_dir_world=broadside_direction_world(x0[:3]))
    assert np.trace(C) > 0.01
    np.testing.assert_allclose(S[4.0][:2, :2] - S[0.0][:2, :2], 4.0 * C, rtol=0.05, atol=1e-6)
    with pytest.raises(ValueError, match="aspect_frames"):
        ekf.update(z, R, size_model="broadside", aspect_frames=-1.0)


def test_aspect_size_msd_is_the_foreshortening_spread_over_the_heading():
    """The wing model's base share of the size noise (issue 14, eighth pass): against a Monte Carlo over
    headings drawn from the state's own heading distribution, and the closed form for a uniform heading."""
    from evaluation.tracking.ekf import aspect_size_msd_px2, broadside_direction_world, heading_sigma_rad

    cam = preset("wvga_70")
    R = _R_cw(0.0, 0.0, 0.0)
    v_own = np.array([40.0, 0.0, 0.0])
    p = R.T @ np.array([-150.0, -60.0, 900.0])      # 9.5 deg left, 3.8 deg up
    x = np.r_[p, -55.0, -25.0, 0.0]                 # intruder ground velocity (-15, -25): crossing
    base = broadside_direction_world(p)
    s0 = measurement_function(x, R, cam, 11.0, wing_dir_world=base)[2]
    rng = np.random.default_rng(5)
    for sv in (2.0, 6.0):                          # heading sigma ~4 and ~12 deg
        P = np.diag([25.0, 25.0, 25.0, sv**2, sv**2, 1.0])
        sp = heading_sigma_rad(x, P, v_own)
        msd = aspect_size_msd_px2(x, R, cam, 11.0, v_own, P, base_dir_world=base)
        psi = np.arctan2(-25.0, -15.0) + sp * rng.standard_normal(20000)
        s = np.array([measurement_function(x, R, cam, 11.0, wing_dir_world=np.array([-np.sin(a), np.cos(a), 0]))[2]
                      for a in psi[:3000]])
        assert msd == pytest.approx(np.mean((s - s0) ** 2), rel=0.08)
        assert msd > 0.05 * s0**2                   # the wing is seen ~50 deg off broadside: it matters
    # heading unknown (zero ground speed or sigma beyond 60 deg): uniform over [0, 180) deg; on the axis at zero
    # elevation E[(|cos| - 1)^2] = 3/2 - 4/pi of the broadside size squared
    x_axis = np.r_[R.T @ np.array([0.0, 0.0, 2000.0]), -40.0, 0.0, 0.0]
    s_ax = measurement_function(x_axis, R, cam, 11.0)[2]
    msd_u = aspect_size_msd_px2(x_axis, R, cam, 11.0, v_own, np.eye(6), n_nodes=180)
    assert msd_u == pytest.approx((1.5 - 4 / np.pi) * s_ax**2, rel=0.01)


def test_aspect_size_noise_widens_the_wing_models_size_noise_only_while_the_heading_is_unknown():
    cam = preset("wvga_70")
    R = _R_cw(0.0, 0.0, 0.0)
    v_own = np.array([40.0, 0.0, 0.0])
    p = R.T @ np.array([-150.0, -60.0, 900.0])
    z = measurement_function(np.r_[p, 0, 0, 0], R, cam, 11.0)
    S = {}
    for on in (False, True):
        for sv in (40.0, 0.5):                      # the prior's unknown heading; a heading known to < 1 deg
            ekf = IntruderEKF(cam, TrackerOptions(wingspan_m=11.0, aspect_size_noise=on))
            ekf.initialise(z, R)
            ekf.x[3:6] = [-55.0, -25.0, 0.0]
            ekf.P[3:5, 3:5] = np.eye(2) * sv**2
            ekf.P[3:5, :3] = ekf.P[:3, 3:5] = 0.0
            ekf.update(z, R, size_model="wing", own_vel_ned_mps=v_own, wing_base="broadside")
            S[on, sv] = ekf.S[2, 2]
    assert S[True, 40.0] > 2.0 * S[False, 40.0]     # unknown heading: the base's foreshortening is noise
    assert S[True, 0.5] == pytest.approx(S[False, 0.5], rel=1e-2)   # known heading: (1 - lam)^2 ~ 0
    with pytest.raises(ValueError, match="aspect_size_noise"):
        TrackerOptions(aspect_size_noise="yes")


def test_an_imm_of_nearly_equal_process_models_is_the_single_filter():
    """Two models whose PSDs differ by 1e-9 relative: mixing and reweighting change nothing, the probabilities
    stay at one half."""
    t, z, R, _X, v_own = _head_on(3, n=60)
    one = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, options=TrackerOptions(accel_psd_m2ps3=0.2),
                      compute_risk=False)
    bank = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, compute_risk=False,
                       options=TrackerOptions(accel_psd_m2ps3=0.2, accel_psd_models_m2ps3=(0.2, 0.2 * (1 + 1e-9))))
    np.testing.assert_allclose(bank.x, one.x, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(bank.P, one.P, rtol=1e-6, atol=1e-9)
    assert one.mode_prob is None and bank.mode_prob.shape == (60, 2)
    np.testing.assert_allclose(bank.mode_prob, 0.5, atol=1e-6)


def test_the_imm_finds_the_manoeuvring_intruder_and_stays_consistent():
    """A quiet (1e-5) and a manoeuvring (2 m^2/s^3) model: an intruder flown with q = 2 ends with the manoeuvring
    model the more probable, one at constant velocity with the quiet one. The combined estimate is never
    overconfident (mean NEES below the 6 dof's upper range on both; a little conservative on the quiet one, as an
    IMM is, from the manoeuvring model's share early in the track), where the quiet model alone diverges on the
    manoeuvring intruder."""
    def run(q_true, models, seed):
        t, z, R, X, v_own = _head_on(seed, q=q_true)
        opts = TrackerOptions(accel_psd_m2ps3=models[-1], accel_psd_models_m2ps3=models if len(models) > 1 else ())
        out = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, compute_risk=False, options=opts)
        e = out.x - X
        return out, np.einsum("ni,nij,nj->n", e, np.linalg.inv(out.P), e)[20:].mean()

    p_end, nees = {}, {}
    for q_true in (1e-9, 2.0):
        ends, ns = [], []
        for seed in range(12):
            out, nn = run(q_true, (1e-5, 2.0), seed)
            assert np.allclose(out.mode_prob[1:].sum(axis=1), 1.0)
            ends.append(out.mode_prob[-20:, 1].mean())
            ns.append(nn)
        p_end[q_true], nees[q_true] = np.mean(ends), np.mean(ns)
    assert p_end[2.0] > 0.6 and p_end[1e-9] < 0.4, p_end
    assert 4.5 < nees[2.0] < 8.5 and 2.5 < nees[1e-9] < 8.5, nees
    quiet_on_manoeuvre = np.mean([run(2.0, (1e-5,), s)[1] for s in range(12)])
    assert quiet_on_manoeuvre > 100, quiet_on_manoeuvre


@pytest.mark.parametrize("models", [(0.1,), (0.1, -1.0), (0.1, float("nan")), [0.1, 0.2], (0.1, True)])
def test_the_process_model_bank_is_validated(models):
    with pytest.raises(ValueError, match="accel_psd_models_m2ps3"):
        TrackerOptions(accel_psd_models_m2ps3=models)


# --- seen from behind: the measured share of the span (the automatic chain's tail fraction) -------------------


def test_tail_view_weight_and_span_scale():
    from evaluation.tracking.ekf import tail_span_scale, tail_view_weight

    p = np.array([500.0, 0.0, -20.0])
    along = np.array([25.0, 0.0, 0.0])      # flying away from the camera: seen from behind
    assert tail_view_weight(p, along) == pytest.approx(1.0)
    assert tail_view_weight(p, -along) == 0.0                      # nose-on
    assert tail_view_weight(p, np.array([0.0, 25.0, 0.0])) == 0.0   # broadside
    def at(deg):
        return tail_view_weight(np.array([1.0, 0.0, 0.0]), 25.0 * np.array([np.cos(np.radians(deg)),
                                                                           np.sin(np.radians(deg)), 0.0]))
    assert at(19.0) == 1.0 and at(46.0) == 0.0 and 0.0 < at(40.0) < at(30.0) < at(25.0) < 1.0
    assert tail_view_weight(p, np.array([3.0, 0.0, 0.0])) == 0.0   # too slow to have a known heading
    with pytest.raises(ValueError, match="cone_deg"):
        tail_view_weight(p, along, (45.0, 20.0))
    x = np.concatenate([p, along - np.array([40.0, 0.0, 0.0])])     # relative velocity; own 40 m/s north
    v_own = np.array([40.0, 0.0, 0.0])
    assert tail_span_scale(x, v_own, 0.48) == pytest.approx(0.48)
    assert tail_span_scale(x, v_own, 1.0) == 1.0
    assert tail_span_scale(np.concatenate([p, -along - v_own]), v_own, 0.48) == 1.0   # nose-on: whole span
    for bad in (0.0, -0.5, 2.0, np.nan):
        with pytest.raises(ValueError, match="fraction"):
            tail_span_scale(x, v_own, bad)


def test_update_size_scale_scales_the_predicted_size_and_its_jacobian():
    R = _R_cw(0, 0, 0)
    f = IntruderEKF(CAM, TrackerOptions())
    x0 = np.array([800.0, 10.0, -30.0, -15.0, 0.0, 0.0])
    z_true = measurement_function(x0, R, CAM, 11.0)
    f.initialise(z_true, R)
    f.x = x0.copy()
    h = f.hx(f.x, R)
    res = f.update(z_true * np.array([1.0, 1.0, 0.5]), R, size_scale=0.5)
    assert res.ok
    # the measurement reads half the size the model predicts: no size innovation, the state stays put
    assert abs(f.y[2]) < 1e-9 and np.allclose(f.x[:3], x0[:3], atol=1e-6)
    np.testing.assert_allclose(f.H[2], 0.5 * measurement_jacobian(x0, R, CAM, 11.0)[2], rtol=1e-9)
    assert h[2] == pytest.approx(z_true[2])
    for bad in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="size_scale"):
            f.update(z_true, R, size_scale=bad)


def _overtaking(seed, n=150, rate=5.0, fraction=0.5):
    """Own aircraft north at 40 m/s overtaking an intruder 700 m ahead at 30 m/s, 30 m above, through the
    752x480 / 70 deg camera (spans 8-14 px): the camera sees it from behind, and the measurement reads
    ``fraction`` of its span."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    R = np.repeat(_R_cw(0, 0, 0)[None], n, 0)
    v_own = np.tile([40.0, 0.0, 0.0], (n, 1))
    X = np.zeros((n, 6))
    X[:, :3] = np.array([700.0, 8.0, -30.0]) + np.outer(t, [-10.0, 0.0, 0.0])
    X[:, 3:] = [-10.0, 0.0, 0.0]
    z = np.array([measurement_function(x, R[0], WVGA, 11.0) for x in X]) * np.array([1.0, 1.0, fraction])
    z += rng.normal(0, [0.5, 0.5, 1.5], z.shape)     # the automatic chain's noise, not the rounding's
    return t, z, R, X, v_own


def test_the_tail_fraction_takes_the_range_bias_of_a_tail_view_off_and_leaves_other_views_alone():
    # the state learns "from behind" from its own heading after a few frames; the chain's size noise (~20 % at
    # these spans) leaves the range it first read from the whole span loose enough for the updates to move it
    opts = TrackerOptions(accel_psd_m2ps3=0.01)
    err = {}
    for frac in (1.0, 0.5):
        e = []
        for seed in range(3):
            t, z, R, X, v_own = _overtaking(seed)
            out = run_tracker(t, z, R, WVGA, own_vel_ned_mps=v_own, tail_span_fraction=frac, options=opts,
                              sigma_size_px=np.full(len(t), 1.5), compute_risk=False)
            tr = np.linalg.norm(X[:, :3], axis=1)
            e.append(np.median(np.abs(out.range_m - tr)[75:] / tr[75:]))
        err[frac] = float(np.median(e))
    assert err[1.0] > 0.5      # half the span read as the whole wing: the intruder ~twice as far
    assert err[0.5] < 0.1
    # nose-on (a head-on closure): the fraction changes nothing, bit for bit
    t, z, R, X, v_own = _head_on(0)
    a = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, options=TrackerOptions(accel_psd_m2ps3=0.2),
                    compute_risk=False)
    b = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, options=TrackerOptions(accel_psd_m2ps3=0.2),
                    compute_risk=False, tail_span_fraction=0.5)
    np.testing.assert_array_equal(a.x, b.x)
    with pytest.raises(ValueError, match="fraction"):
        run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, tail_span_fraction=0.0)
    with pytest.raises(ValueError, match="cone_deg"):   # checked even where the fraction (1) leaves it unused
        run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, tail_cone_deg=(45.0, 20.0))


def test_track_confirmation_waits_for_two_sizes_that_agree():
    """A first size read twice the truth (a faint far wing joined to the noise) starts the range at half the truth
    when taken alone; with ``init_span_ratio_max`` the track waits for a measurement whose size agrees with the one
    before it, and starts from that."""
    t, z, R, X, v_own = _head_on(3)
    z = z.copy()
    z[0, 2] *= 2.0           # the outlier first reading
    z[1:4] = np.nan          # then three missed frames
    opts = TrackerOptions(accel_psd_m2ps3=0.2)
    plain = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, options=opts, compute_risk=False)
    conf = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, options=opts, compute_risk=False,
                       init_span_ratio_max=1.3)
    tr = np.linalg.norm(X[:, :3], axis=1)
    assert plain.reason[0] == "init" and abs(plain.range_m[0] / tr[0] - 0.5) < 0.05
    # frame 0 held back, frame 4 too (the one before it is 0.4 s back but reads twice its size), 5 confirms 4
    assert conf.reason[:6] == ["tentative", "not_initialised", "not_initialised", "not_initialised", "tentative",
                               "init"]
    assert not conf.initialised[:5].any() and conf.initialised[5:].all()
    assert np.isnan(conf.range_m[:5]).all() and abs(conf.range_m[5] / tr[5] - 1) < 0.1
    # the gap: a pair farther apart than init_pair_max_gap_s does not confirm
    gap = run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, options=opts, compute_risk=False,
                      init_span_ratio_max=1.3, init_pair_max_gap_s=0.05)
    assert all(r == "tentative" for r, zz in zip(gap.reason, z) if np.isfinite(zz).all())
    # once started, nothing else changes: bit for bit the filter started at frame 5 without the confirmation
    late = z.copy()
    late[:5] = np.nan
    ref = run_tracker(t, late, R, CAM, own_vel_ned_mps=v_own, options=opts, compute_risk=False)
    np.testing.assert_array_equal(conf.x[5:], ref.x[5:])
    assert conf.reason[5:] == ref.reason[5:]
    for bad in (1.0, 0.5, np.inf, True):
        with pytest.raises(ValueError, match="init_span_ratio_max"):
            run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, init_span_ratio_max=bad)
    with pytest.raises(ValueError, match="init_pair_max_gap_s"):
        run_tracker(t, z, R, CAM, own_vel_ned_mps=v_own, init_span_ratio_max=1.3, init_pair_max_gap_s=0.0)


def test_a_widened_first_size_sigma_lets_the_updates_pull_an_outlier_start_back():
    """No prediction gates the size that starts a track: read 1.5x too long (5.5 of its 2-px sigmas), it starts the
    range a third short and, with its own sigma, holds it there for seconds. ``init_size_sigma_factor`` widens only
    that first sigma: the state it starts from is the same, the range's variance grows with the factor squared,
    and the next sizes pull the range to the truth."""
    t, z, R, X, v_own = _head_on(0)
    z = z.copy()
    z[0, 2] *= 1.5
    kw = {"own_vel_ned_mps": v_own, "options": TrackerOptions(accel_psd_m2ps3=0.2), "compute_risk": False,
          "sigma_size_px": np.full(len(t), 2.0)}
    tr = np.linalg.norm(X[:, :3], axis=1)
    plain = run_tracker(t, z, R, CAM, **kw)
    wide = run_tracker(t, z, R, CAM, init_size_sigma_factor=4.0, **kw)
    np.testing.assert_array_equal(wide.x[0], plain.x[0])
    assert wide.P[0, 0, 0] / plain.P[0, 0, 0] == pytest.approx(16.0, rel=0.01)   # size-dominated range variance
    err_plain, err_wide = (float(np.median(np.abs(o.range_m / tr - 1)[1:30])) for o in (plain, wide))
    assert err_plain > 0.025 and err_wide < 0.5 * err_plain
    # 1 is the default, bit for bit
    np.testing.assert_array_equal(run_tracker(t, z, R, CAM, init_size_sigma_factor=1.0, **kw).x, plain.x)
    for bad in (0.5, np.nan, np.inf, True, "2"):
        with pytest.raises(ValueError, match="init_size_sigma_factor"):
            run_tracker(t, z, R, CAM, init_size_sigma_factor=bad, **kw)
