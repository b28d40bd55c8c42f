"""Monocular TTC/CPA (Bauer et al. 2019) and collision-risk outputs."""

import numpy as np
import pytest

from evaluation.tracking.monocular import monocular_ttc_cpa, sliding_monocular
from evaluation.tracking.risk import FT_M, RiskAssessor, RiskOptions, closest_approach, nmac_within_horizon

F_PX, B_M = 2058.73, 11.0
R0, V = np.array([50.0, -20.0, 2000.0]), np.array([-2.0, 1.0, -80.0])


def _spec_vector():
    t = np.arange(51) / 10.0  # 10 Hz for 5 s, both ends included
    r = R0 + V * t[:, None]
    return t, F_PX * r[:, 0] / r[:, 2], F_PX * r[:, 1] / r[:, 2], F_PX * B_M / r[:, 2]


def test_spec_vector_exact_pixels():
    t, x, y, S = _spec_vector()
    res = monocular_ttc_cpa(t, x, y, S, F_PX)
    assert res.ok
    assert res.ttc_s == pytest.approx(20.0, abs=1e-9)
    # closed form: the miss vector of r0 + v t at t_cpa, in wingspans
    tc = -(R0 @ V) / (V @ V)
    assert res.dcpa_over_b == pytest.approx(np.linalg.norm(R0 + V * tc) / B_M, rel=1e-9)
    assert res.dcpa_over_b == pytest.approx(0.455, abs=5e-4)
    assert res.tcpa_s == pytest.approx(tc - 5.0, abs=1e-9)
    np.testing.assert_allclose(res.velocity_over_b, V / B_M, rtol=1e-9)


def test_spec_vector_rounded_pixels():
    t, x, y, S = _spec_vector()
    res = monocular_ttc_cpa(t, np.round(x), np.round(y), np.round(S), F_PX)
    assert res.ok
    assert res.dcpa_over_b == pytest.approx(0.43, abs=0.01)
    assert res.ttc_s == pytest.approx(20.0, abs=0.5)


def test_monocular_does_not_need_the_size():
    t, x, y, S = _spec_vector()
    a = monocular_ttc_cpa(t, x, y, S, F_PX)
    b = monocular_ttc_cpa(t, x, y, S * 2.0, F_PX)  # an aircraft twice as big at twice the range
    assert a.ttc_s == pytest.approx(b.ttc_s)
    assert b.dcpa_over_b == pytest.approx(a.dcpa_over_b / 2.0)


def test_monocular_failures():
    t, x, y, S = _spec_vector()
    assert monocular_ttc_cpa(t[:2], x[:2], y[:2], S[:2], F_PX).reason == "too_few_samples"
    rec = monocular_ttc_cpa(t, x[::-1], y[::-1], S[::-1], F_PX)
    assert not rec.ok and rec.reason == "not_approaching"
    with pytest.raises(ValueError, match="fx_px"):
        monocular_ttc_cpa(t, x, y, S, -1.0)


def test_sliding_window():
    t, x, y, S = _spec_vector()
    out = sliding_monocular(t, x, y, S, F_PX, window_s=2.0)
    assert len(out) == len(t) and not out[0].ok
    ttc = np.array([o.ttc_s for o in out[5:]])
    np.testing.assert_allclose(ttc, 25.0 - t[5:], atol=1e-9)


def test_closest_approach():
    tc, miss = closest_approach(np.array([1000.0, 100.0, 0.0]), np.array([-50.0, 0.0, 0.0]))
    assert tc == pytest.approx(20.0) and miss == pytest.approx(100.0)
    tc, miss = closest_approach(np.array([1000.0, 100.0, 0.0]), np.array([50.0, 0.0, 0.0]))
    assert tc == 0.0 and miss == pytest.approx(np.hypot(1000, 100))


def test_nmac_cylinder():
    h, v = 500 * FT_M, 100 * FT_M
    p = np.array([[1000.0, 100.0, 0.0], [1000.0, 200.0, 0.0], [1000.0, 0.0, -40.0], [1000.0, 0.0, -20.0],
                  [1000.0, 0.0, 0.0]])
    vel = np.tile([-50.0, 0.0, 0.0], (5, 1))
    got = nmac_within_horizon(p, vel, h, v, 60.0)
    np.testing.assert_array_equal(got, [True, False, False, True, True])
    # horizon: entry at (1000 - 152.4) / 50 = 16.95 s
    assert not nmac_within_horizon(p[4], vel[4], h, v, 16.9)
    assert nmac_within_horizon(p[4], vel[4], h, v, 17.0)
    # a climbing intruder passes through the slab only briefly
    assert nmac_within_horizon(np.array([1000.0, 0, 200.0]), np.array([-50.0, 0, -10.0]), h, v, 60.0)
    assert not nmac_within_horizon(np.array([1000.0, 0, 400.0]), np.array([-50.0, 0, -10.0]), h, v, 60.0)
    # static intruder inside
    assert nmac_within_horizon(np.array([10.0, 0, 0]), np.zeros(3), h, v, 1.0)


def test_p_nmac_monte_carlo_against_analytic_1d():
    # Uncertainty only in the east offset: P(|e| < 152.4 m) for e ~ N(100, 50^2).
    from scipy.stats import norm
    x = np.array([1000.0, 100.0, 0.0, -50.0, 0.0, 0.0])
    P = np.diag([1e-6, 50.0**2, 1e-6, 1e-6, 1e-6, 1e-6])
    ra = RiskAssessor(RiskOptions(n_samples=20000, seed=1))
    expect = norm.cdf(152.4, 100, 50) - norm.cdf(-152.4, 100, 50)
    assert ra.p_nmac(x, P) == pytest.approx(expect, abs=0.01)
    res = ra.assess(x, P)
    assert res.alert and res.tcpa_s == pytest.approx(20.0) and res.miss_m == pytest.approx(100.0)
    # seeded: the same seed gives the same probability
    assert RiskAssessor(RiskOptions(n_samples=500, seed=3)).p_nmac(x, P) == \
        RiskAssessor(RiskOptions(n_samples=500, seed=3)).p_nmac(x, P)


def test_risk_options_validation():
    with pytest.raises(ValueError, match="alert_probability"):
        RiskOptions(alert_probability=0.0)
    with pytest.raises(ValueError, match="horizon_s"):
        RiskOptions(horizon_s=-1.0)
    with pytest.raises(TypeError):
        RiskOptions(unknown=1)


def test_derotated_monocular_is_invariant_to_camera_rotation():
    from scipy.spatial.transform import Rotation

    from evaluation.tracking.monocular import monocular_from_rays, sliding_monocular_rays

    t = np.arange(51) / 10.0
    r = R0 + V * t[:, None]  # a fixed (world) frame
    rots = Rotation.random(len(t), random_state=2).as_matrix()  # R_cam_from_world per frame, anything
    dirs = []
    for k in range(len(t)):
        xc = rots[k] @ r[k]
        ray_c = np.array([xc[0] / xc[2], xc[1] / xc[2], 1.0]) * np.sign(xc[2])  # what the pixels give
        d = rots[k].T @ ray_c
        dirs.append(d / np.linalg.norm(d))
    S = F_PX * B_M / np.linalg.norm(r, axis=1)
    res = monocular_from_rays(t, np.array(dirs), S, F_PX)
    tc = -(R0 @ V) / (V @ V)
    assert res.ok
    assert res.dcpa_over_b == pytest.approx(np.linalg.norm(R0 + V * tc) / B_M, rel=1e-6)
    assert res.tcpa_s == pytest.approx(tc - 5.0, abs=1e-6)
    out = sliding_monocular_rays(t, np.array(dirs), S, F_PX, window_s=1.0)
    assert out[30].ok and out[30].dcpa_over_b == pytest.approx(0.4545, abs=1e-3)


def test_alert_persistence_delays_the_alert_by_the_persistence_time():
    from evaluation.tracking.ekf import TrackerOptions
    from evaluation.tracking.simulate import STANDARD_ENCOUNTERS, simulate_encounter
    from evaluation.tracking.track import run_tracker

    spec = next(s for s in STANDARD_ENCOUNTERS if s.name == "head_on_hit")
    sim = simulate_encounter(spec, seed=3)
    first = {}
    for pers in (0.0, 1.0):
        out = run_tracker(sim.t_s, sim.z, sim.R_cam_from_world, sim.camera, own_vel_ned_mps=sim.own_vel_ned_mps,
                          options=TrackerOptions(accel_psd_m2ps3=spec.accel_psd_m2ps3),
                          risk_options=RiskOptions(n_samples=300, alert_persistence_s=pers))
        assert out.alert[-1]
        first[pers] = sim.t_s[np.argmax(out.alert)]
        # the alert is only on where p_nmac is above the threshold
        assert np.all(out.p_nmac[out.alert] >= 0.3)
    assert first[1.0] - first[0.0] >= 1.0 - 1e-9
    with pytest.raises(ValueError, match="alert_persistence_s"):
        RiskOptions(alert_persistence_s=-1.0)
