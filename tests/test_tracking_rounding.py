"""The tip-rounding correlation model of the tracker (issue 14, evaluation.tracking.rounding): the sawtooth
correlation against Monte Carlo rounding, the straight-line-fit inflation against the sandwich covariance of a
Monte Carlo fit, and the tracker using them."""

import numpy as np
import pytest

from evaluation.tracking.ekf import TrackerOptions, measurement_function
from evaluation.tracking.rounding import (
    RoundingOptions,
    rounding_inflation,
    sawtooth_correlation,
    span_jitter_sd_px,
    tip_jitter_sd_px,
    tips_history_px,
    trend_inflation,
)
from evaluation.tracking.track import run_tracker
from vsaa.camera import preset

CAM = preset("wvga_70")
R_LEVEL = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # level camera looking north


def _saw(x):
    return np.round(x) - x


@pytest.mark.parametrize("mu,sd", [(0.0, 0.0), (0.3, 0.0), (0.0, 0.01), (0.0, 0.1), (0.2, 0.05), (0.9, 0.15),
                                   (0.9, 0.16), (0.7, 0.3), (-2.3, 0.5)])
def test_sawtooth_correlation_matches_monte_carlo_rounding(mu, sd):
    rng = np.random.default_rng(7)
    o = rng.uniform(0.0, 1.0, 400_000)
    j = rng.normal(0.0, sd, o.size) if sd > 0 else 0.0
    mc = 12.0 * np.mean(_saw(o) * _saw(o + mu + j))
    assert sawtooth_correlation(mu, sd**2) == pytest.approx(mc, abs=0.012)


def test_sawtooth_correlation_is_continuous_across_its_two_evaluations():
    d = np.linspace(-1.0, 1.0, 41)
    lo = sawtooth_correlation(d, 0.15**2 * (1 - 1e-9))
    hi = sawtooth_correlation(d, 0.15**2 * (1 + 1e-9))
    np.testing.assert_allclose(lo, hi, atol=1e-6)
    assert sawtooth_correlation(0.0, 0.0) == 1.0 and sawtooth_correlation(0.5, 0.0) == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="jitter_var_px2"):
        sawtooth_correlation(0.0, -1.0)
    with pytest.raises(ValueError, match="n_harmonics"):
        sawtooth_correlation(0.0, 0.1, n_harmonics=3)


def _mc_line_fit_factor(err, t):
    """lambda_max of (A'A)^-1 A' Cov(err) A, err (runs, W) in units of the white variance."""
    A = np.column_stack([np.ones(len(t)), (t - t[-1]) / (t[-1] - t[0])])
    G = np.linalg.solve(A.T @ A, A.T)
    th = err @ G.T
    cov = np.cov(th.T)
    Li = np.linalg.inv(np.linalg.cholesky(np.linalg.inv(A.T @ A)))
    return float(np.linalg.eigvalsh(Li @ cov @ Li.T).max())


@pytest.mark.parametrize("drift", [0.0, 0.02, 0.1])
def test_trend_inflation_is_the_sandwich_of_a_white_weighted_line_fit(drift):
    W, t = 30, np.arange(30) * 0.25
    x = drift * np.arange(W)
    C = sawtooth_correlation(x[:, None] - x[None, :])
    rng = np.random.default_rng(3)
    o = rng.uniform(0, 1, (20_000, 1))
    mc = _mc_line_fit_factor(12.0 * _saw(x[None] + o) / np.sqrt(12.0), t)
    assert trend_inflation(C, t) == pytest.approx(mc, rel=0.06)
    assert trend_inflation(np.eye(W), t) == pytest.approx(1.0)
    assert trend_inflation(np.ones((W, W)), t) == pytest.approx(W)  # frozen: one frame's worth on the level
    with pytest.raises(ValueError, match="C"):
        trend_inflation(np.eye(3), t)


def _two_tips(W=30, spread=0.02, jitter_sd=0.1, tau=0.5, dt=0.25, runs=20_000, seed=5):
    """Tips drifting apart about a still centroid, rolled in opposite directions: exact tips (W, 2, 2) and
    Monte Carlo rounded ones (runs, W, 2, 2) with a shared lattice phase per run."""
    k = np.arange(W)
    exact = np.zeros((W, 2, 2))
    exact[:, 0, 0], exact[:, 1, 0] = 100.3 - spread * k, 104.1 + spread * k
    exact[:, :, 1] = 50.2
    rng = np.random.default_rng(seed)
    a = np.exp(-dt / tau)
    j = np.zeros((runs, W))
    j[:, 0] = rng.normal(0, jitter_sd, runs)
    for i in range(1, W):
        j[:, i] = a * j[:, i - 1] + rng.normal(0, jitter_sd * np.sqrt(1 - a * a), runs)
    tips = np.broadcast_to(exact, (runs, W, 2, 2)).copy()
    tips[:, :, 0, 1] += j
    tips[:, :, 1, 1] -= j
    o = rng.uniform(0, 1, (runs, 1, 1, 2))
    return exact, np.round(tips + o) - o - tips, k * dt


@pytest.mark.parametrize("spread", [0.02, 0.04])
def test_rounding_inflation_of_the_centroid_and_size_matches_monte_carlo(spread):
    exact, err, t = _two_tips(spread=spread)
    sd = np.array([[0.0, 0.1], [0.0, 0.1]])
    f = rounding_inflation(exact, t, sd, RoundingOptions(attitude_tau_s=0.5))
    cen = err.mean(axis=2)  # (runs, W, axis)
    size = err[:, :, 1, 0] - err[:, :, 0, 0]  # horizontal wing
    mc_u = _mc_line_fit_factor(cen[..., 0] / np.sqrt(1 / 24), t)
    mc_v = _mc_line_fit_factor(cen[..., 1] / np.sqrt(1 / 24), t)
    mc_s = _mc_line_fit_factor(size / np.sqrt(1 / 6), t)
    assert f[0] == pytest.approx(max(mc_u, 1.0), rel=0.12)
    assert f[1] == pytest.approx(max(mc_v, 1.0), rel=0.12)
    assert f[2] == pytest.approx(max(mc_s, 1.0), rel=0.12)
    if spread >= 0.04:  # the centroid stands still, but its tips move apart by more than a pixel: not frozen
        assert f[0] < 0.1 * len(t)


def test_rounding_inflation_limits_frozen_and_jittered_tips():
    W, t = 20, np.arange(20) * 0.2
    frozen = np.tile(np.array([[[100.3, 50.2], [104.6, 50.2]]]), (W, 1, 1))
    f = rounding_inflation(frozen, t, np.zeros((2, 2)))
    # one frame's worth of information on the centroid, whose variance is that of two tips on one lattice:
    # 4.3 px apart horizontally (errors correlated by rho(0.3) = -0.26), level vertically (equal errors)
    assert f[:2] == pytest.approx([W * (1 + sawtooth_correlation(4.3)), 2 * W], rel=1e-3)
    assert rounding_inflation(frozen, t, np.zeros((2, 2)), span_sd_px=1.0)[:2] == pytest.approx([W, 2 * W], rel=0.02)  # along the wing only
    shaken = rounding_inflation(frozen, t, np.full((2, 2), 0.6), RoundingOptions(attitude_tau_s=0.01))
    assert np.all(shaken < 1.3)  # jitter of more than a pixel, uncorrelated frame to frame: white
    assert np.all(rounding_inflation(frozen[:1], t[:1], np.zeros((2, 2))) == 1.0)
    with pytest.raises(ValueError, match="tips_px"):
        rounding_inflation(frozen[:, 0], t, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="span_sd_px"):
        rounding_inflation(frozen, t, np.zeros((2, 2)), span_sd_px=-1.0)


def test_tip_geometry_and_jitter():
    p = np.array([800.0, 0.0, 0.0])  # dead ahead of the level camera, broadside wing along east
    tips = tips_history_px(p[None], R_LEVEL[None], CAM, 11.0)[0]
    z = measurement_function(np.r_[p, 0, 0, 0], R_LEVEL, CAM, 11.0)
    assert tips.mean(axis=0) == pytest.approx(z[:2], abs=1e-9)
    assert np.linalg.norm(tips[1] - tips[0]) == pytest.approx(z[2], rel=1e-9)
    sd = tip_jitter_sd_px(p, R_LEVEL, CAM, 11.0, np.array([0.0, 1.0, 0.0]), np.radians(1.0))
    # roll moves the tips up and down by (b/2) sigma; yaw moves them along the line of sight (no pixels)
    assert sd[:, 1] == pytest.approx(CAM.fy * 5.5 * np.radians(1.0) / 800.0, rel=1e-6)
    assert np.all(sd[:, 0] < 0.02 * sd[:, 1])  # (the perspective of the tip 5.5 m off the axis only)
    for bad in ({"window_frames": 0}, {"n_harmonics": 4}, {"attitude_tau_s": -1.0},
                {"attitude_sigma_deg": np.nan}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RoundingOptions(**bad)


def _span_px(p, R, b, w):
    tips = [R @ (p + s * 0.5 * b * w) for s in (-1.0, 1.0)]
    uv = [np.array([CAM.fx_px * X / Z, CAM.fy * Y / Z]) for X, Y, Z in tips]
    return float(np.linalg.norm(uv[1] - uv[0]))


@pytest.mark.parametrize("heading_deg, p", [(0.0, (300.0, 40.0, -60.0)), (30.0, (250.0, -80.0, 30.0)),
                                            (60.0, (400.0, 100.0, 50.0)), (0.0, (600.0, 0.0, 0.0))])
def test_span_jitter_matches_the_monte_carlo_of_roll_and_yaw(heading_deg, p):
    """The size's attitude-jitter sigma (first order) against the spans of Monte Carlo-rotated wings."""
    p = np.asarray(p)
    psi = np.radians(heading_deg)
    w = np.array([-np.sin(psi), np.cos(psi), 0.0])
    down = np.array([0.0, 0.0, 1.0])
    fwd = np.cross(w, down)
    sig = np.radians(1.0)
    rng = np.random.default_rng(3)
    s0 = _span_px(p, R_LEVEL, 11.0, w)
    spans = []
    for phi, yaw in rng.normal(0.0, sig, (4000, 2)):
        # small rotation of the wing about the body's forward axis (roll) and its down axis (yaw)
        wr = w + phi * down - yaw * fwd
        spans.append(_span_px(p, R_LEVEL, 11.0, wr / np.linalg.norm(wr)))
    sd_mc = float(np.std(spans))
    sd = span_jitter_sd_px(p, R_LEVEL, CAM, 11.0, w, sig)
    # the first-order sigma is the Monte Carlo's where it is not tiny; a square-on wing's span barely moves
    assert sd == pytest.approx(sd_mc, rel=0.1, abs=2e-3 * s0), (sd, sd_mc, s0)
    if p[1] == p[2] == 0.0:  # dead ahead, wing across the line of sight: seen square-on
        assert sd < 1e-3 * s0


def test_span_jitter_enters_the_size_variance_only_when_asked():
    p = np.array([300.0, 40.0, -60.0])
    t = np.arange(0.0, 6.0, 0.25)
    v = np.array([-20.0, 5.0, 0.0])
    X = np.array([np.r_[p + v * tt, v] for tt in t])
    w = np.array([0.0, 1.0, 0.0])
    z = np.array([measurement_function(x, R_LEVEL, CAM, 11.0, wing_dir_world=w) for x in X])
    outs = {}
    for jitter in (False, True):
        outs[jitter] = run_tracker(t, z, np.repeat(R_LEVEL[None], len(t), 0), CAM, size_model="broadside",
                                   decorrelation_max=40.0, options=TrackerOptions(sigma_size_px=0.3),
                                   rounding=RoundingOptions(size_jitter=jitter), compute_risk=False)
    # more size noise: the range is known less well at the end, never better
    assert outs[True].range_sigma_m[-1] >= outs[False].range_sigma_m[-1]
    assert RoundingOptions().size_jitter is False


def test_tracker_counts_a_still_centroid_with_moving_tips_between_white_and_frozen():
    """Head-on at 25 m/s closing from 1.2 km: the centroid stands still, the tips move apart."""
    n = 60
    t = np.arange(n) * 0.25
    p = np.column_stack([1200.0 - 25.0 * t, np.full(n, 0.3), np.full(n, 0.2)])
    R = np.tile(R_LEVEL, (n, 1, 1))
    tips = tips_history_px(p, R, CAM, 11.0)
    r = np.round(tips + 0.17) - 0.17
    z = np.column_stack([r.mean(axis=1), np.linalg.norm(r[:, 1] - r[:, 0], axis=1)])
    opts = TrackerOptions(accel_psd_m2ps3=0.01, sigma_uv_px=np.sqrt(1 / 24), sigma_size_px=np.sqrt(1 / 6))
    kw = {"options": opts, "compute_risk": False, "size_model": "broadside"}
    white = run_tracker(t, z, R, CAM, **kw)
    centroid = run_tracker(t, z, R, CAM, decorrelation_max=40.0, **kw)
    tipm = run_tracker(t, z, R, CAM, decorrelation_max=40.0, rounding=RoundingOptions(attitude_sigma_deg=0.0), **kw)
    east = [o.P[-1, 1, 1] for o in (white, tipm, centroid)]
    assert east[0] < east[1] < east[2], east
    assert np.all(np.isfinite(tipm.x[-1])) and tipm.reason[-1] == "ok"
