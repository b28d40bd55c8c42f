"""The automatic chain's measurement noise (evaluation.detection.chain, issue 13 item 5): the window's
spans and alphas are far noisier than ground-truth tips, and a tracker told otherwise gates every later,
correct measurement; ChainNoise (measured on the tune encounters) keeps it honest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evaluation.detection.chain import (
    ChainNoise,
    ChainOptions,
    calibrate_noise,
    measurements_from_detections,
    run_chain,
)

FIX = Path(__file__).resolve().parent / "fixtures"


def test_noise_options_validated():
    with pytest.raises(ValueError, match="sigma_size_floor_px"):
        ChainNoise(sigma_size_floor_px=0.0)
    with pytest.raises(ValueError, match="sigma_alpha_deg"):
        ChainNoise(alpha_span_edges_px=(12.0, 24.0), sigma_alpha_deg=(40.0, 5.0))
    with pytest.raises(ValueError, match="alpha_span_edges_px"):
        ChainNoise(alpha_span_edges_px=(24.0, 12.0), sigma_alpha_deg=(40.0, 30.0, 5.0))
    with pytest.raises(TypeError):
        ChainNoise(bogus=1)
    with pytest.raises(TypeError):
        ChainOptions(bogus=1)
    with pytest.raises(TypeError, match="noise"):
        ChainOptions(noise={"sigma_uv_px": 1.0})
    with pytest.raises(ValueError, match="min_trusted_span_px"):
        ChainOptions(min_trusted_span_px=-1.0)


def test_noise_per_span():
    n = ChainNoise(sigma_size_floor_px=4.0, sigma_size_rel=0.1, alpha_span_edges_px=(12.0, 32.0),
                   sigma_alpha_deg=(50.0, 30.0, 4.0))
    s = np.array([5.0, 12.0, 31.9, 32.0, 80.0, np.nan])
    np.testing.assert_allclose(n.sigma_size_px(s[:5]), np.hypot(4.0, 0.1 * s[:5]))
    np.testing.assert_allclose(np.degrees(n.sigma_alpha_rad(s[:5])), [50.0, 30.0, 30.0, 4.0, 4.0])
    kw = n.tracker_kwargs(s)
    assert np.all(np.isfinite(kw["sigma_size_px"])) and np.all(kw["sigma_size_px"] > 0)   # missed rows too
    assert kw["options"].sigma_uv_px == n.sigma_uv_px


def test_calibrate_noise_recovers_the_errors():
    rng = np.random.default_rng(3)
    small = rng.uniform(5, 20, 4000)
    large = rng.uniform(30, 80, 4000)
    true = np.concatenate([small, large])
    meas = np.concatenate([small + rng.normal(0, 3.0, 4000), large * (1 + rng.normal(0, 0.05, 4000))])
    alpha = np.where(meas < 12, rng.normal(0, 40, 8000), np.where(meas < 32, rng.normal(0, 20, 8000),
                                                                   rng.normal(0, 5, 8000)))
    e = pd.DataFrame({"span_meas_px": meas, "span_true_px": true, "du_px": rng.normal(0, 1.2, 8000),
                      "dv_px": rng.normal(0, 1.2, 8000), "alpha_err_deg": alpha})
    n = calibrate_noise(e, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    assert n.sigma_size_floor_px == pytest.approx(3.0, rel=0.05)
    assert n.sigma_size_rel == pytest.approx(0.05, rel=0.1)
    assert n.sigma_uv_px == pytest.approx(1.2, rel=0.05)
    assert n.sigma_alpha_deg == pytest.approx((40.0, 20.0, 5.0), rel=0.1)
    with pytest.raises(ValueError, match="missing columns"):
        calibrate_noise(e.drop(columns="du_px"))
    with pytest.raises(ValueError, match="rel_from_px"):
        calibrate_noise(e[e["span_meas_px"] > 40])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_measured_noise_keeps_the_tracker_from_gating_good_spans(seed):
    """The failure seen on the suite, reproduced on a simulated head-on at the micro camera (4 Hz, from
    ~4 px of span): window-like spans (~3.9 px rms, never below the window's 5 px) and a wrong alpha below
    32 px. With the ground-truth-tips noise the tracker is initialised overconfident and gates most later
    frames, ending >100 % off; with ChainNoise nothing is gated and the range converges."""
    from evaluation.tracking.simulate import EncounterSpec, simulate_encounter
    from evaluation.tracking.track import run_tracker

    spec = EncounterSpec(name="head_on", rel_heading_deg=180.0, intruder_speed_mps=30.0, own_speed_mps=30.0,
                         start_range_m=1400.0, rate_hz=4.0, camera="wvga_70", stop_before_cpa_s=4.0)
    sim = simulate_encounter(spec, condition="subpixel", sigma_px=1.0, seed=seed)
    rng = np.random.default_rng(seed)
    s_true = sim.z[:, 2]
    z = sim.z.copy()
    z[:, 2] = np.maximum(s_true + rng.normal(0, 3.9, len(z)), 5.0)
    alpha = sim.alpha_true_rad + np.radians(rng.choice([-80.0, 80.0], len(z)) * (s_true < 32))
    true_range = np.linalg.norm(sim.x_true[:, :3], axis=1)
    out = {}
    for name, kw in (("ground_truth_noise", {}), ("chain_noise", ChainNoise().tracker_kwargs(z[:, 2]))):
        res = run_tracker(sim.t_s, z, sim.R_cam_from_world, sim.camera, own_vel_ned_mps=sim.own_vel_ned_mps,
                          alpha_rad=alpha, use_alpha_init=True, compute_risk=False, **kw)
        out[name] = (sum(r == "gated" for r in res.reason), 100 * abs(res.range_m[-1] - true_range[-1]) / true_range[-1])
    assert out["ground_truth_noise"][0] >= 10 and out["ground_truth_noise"][1] > 50, out
    assert out["chain_noise"][0] == 0 and out["chain_noise"][1] < 20, out


def test_chain_counts_every_detected_frame():
    """On the FlightGear encounter fixture: every frame with a declared detection ends as a measurement
    or a named miss (``untrusted_span`` below the trust limit), and the counts add up."""
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIX / "encounter")
    gt = ds.groundtruth.set_index("frame")
    rows = []
    for f in ds.frames:
        g = gt.loc[int(f)]
        rows.append((int(f), 0, (g.left_u + g.right_u) / 2, (g.left_v + g.right_v) / 2, 0.8 * g.span_px, 5.0, 1, 1))
    det = pd.DataFrame(rows, columns=["frame", "candidate_id", "u", "v", "size_px", "score", "above_horizon",
                                      "detected"])
    meas, reasons = measurements_from_detections(ds, det)
    ok = [i for i, r in enumerate(reasons) if r == "ok"]
    assert ok, reasons
    limit = float(np.max(meas.z[ok, 2])) + 1.0
    _, strict = measurements_from_detections(ds, det, min_trusted_span_px=limit)
    assert [strict[i] for i in ok] == ["untrusted_span"] * len(ok)
    auto, gtips = run_chain(ds, det, ChainOptions())
    assert auto["source"] == "detections" and gtips["source"] == "groundtruth_tips"
    assert auto["detected"] == len(ds.frames)
    counted = sum(v for k, v in auto.items() if k.startswith("n_") and k != "n_no_detection")
    assert counted == auto["detected"] and auto["measured"] == auto.get("n_ok", 0) == len(ok)
