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


def test_span_bias_validated_and_taken_off():
    for bad in (float("nan"), float("inf"), 24.0, -30.0):
        with pytest.raises(ValueError, match="span_bias_px"):
            ChainNoise(span_bias_px=bad)
    n = ChainNoise(span_bias_px=1.5, span_bias_slope=0.0)
    np.testing.assert_allclose(n.corrected_span_px([10.0, 4.0, 2.0]), [8.5, 2.5, 1.0])   # never below half
    z = np.array([[100.0, 50.0, 10.0], [np.nan, np.nan, np.nan]])
    zc = n.corrected_z(z)
    np.testing.assert_array_equal(zc[0], [100.0, 50.0, 8.5])
    assert np.isnan(zc[1]).all() and z[0, 2] == 10.0   # a missed frame stays missed; the input is not changed
    with pytest.raises(ValueError, match="z"):
        n.corrected_z(np.zeros((3, 2)))
    np.testing.assert_array_equal(ChainNoise(span_bias_px=0.0, span_bias_slope=0.0).corrected_z(z[:1]), z[:1])
    for bad in (float("nan"), 0.5, -0.7):
        with pytest.raises(ValueError, match="span_bias_slope"):
            ChainNoise(span_bias_slope=bad)
    # a bias that grows with the span, constant beyond rel_from_px: -0.5 + 0.05 s
    g = ChainNoise(span_bias_px=-0.5, span_bias_slope=0.05, rel_from_px=24.0)
    np.testing.assert_allclose(g.corrected_span_px([6.0, 20.0, 50.0]), [6.2, 19.5, 49.3])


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
    # a bin with too few frames (here 3 between 12 and 32 px) takes the sigma of the bin below it
    sparse = pd.concat([e[e.span_meas_px < 12], e[(e.span_meas_px >= 12) & (e.span_meas_px < 32)].head(3),
                        e[e.span_meas_px >= 32]])
    n2 = calibrate_noise(sparse, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    assert n2.sigma_alpha_deg[1] == n2.sigma_alpha_deg[0] == pytest.approx(40.0, rel=0.1)
    assert n2.sigma_alpha_deg[2] == pytest.approx(5.0, rel=0.1)
    few_large = pd.concat([e[e.span_meas_px < 24], e[e.span_meas_px >= 24].head(2)])
    assert calibrate_noise(few_large, alpha_span_edges_px=(12.0, 32.0)).sigma_size_rel == pytest.approx(
        calibrate_noise(few_large, alpha_span_edges_px=(12.0, 32.0)).sigma_size_floor_px / 24.0, abs=1e-3)
    with pytest.raises(ValueError, match="span bin 0"):
        calibrate_noise(e[e.span_meas_px >= 12], alpha_span_edges_px=(12.0, 32.0))
    assert abs(n.span_bias_px) < 0.15   # unbiased errors: no bias measured
    # a window that reads every span 1.2 px long (the pixel filter's blur): the bias is measured, the sigmas
    # about it; without span_bias the bias is left in the floor
    biased = e.assign(span_meas_px=e.span_meas_px + 1.2)
    nb = calibrate_noise(biased, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    assert nb.span_bias_px == pytest.approx(1.2, abs=0.15)
    assert nb.sigma_size_floor_px == pytest.approx(3.0, rel=0.05)
    assert nb.sigma_size_rel == pytest.approx(0.05, rel=0.15)
    assert abs(nb.span_bias_slope) < 0.02   # a constant bias is no slope (the line is against the TRUE span)
    const = calibrate_noise(biased, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0), span_bias="constant")
    assert const.span_bias_slope == 0.0 and const.span_bias_px == pytest.approx(1.2, abs=0.15)
    raw = calibrate_noise(biased, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0), span_bias="none")
    assert raw.span_bias_px == 0.0 and raw.sigma_size_floor_px == pytest.approx(np.hypot(3.0, 1.2), rel=0.05)
    with pytest.raises(ValueError, match="span_bias: False is not allowed"):
        calibrate_noise(biased, span_bias=False)
    # a bias that grows with the span, as at 1920x1080 (-0.2 px at 7 px, +0.9 px at 20 px): its line is measured
    # and the sigmas about it; a constant would leave its spread in the floor
    t = biased.span_true_px
    grows = e.assign(span_meas_px=e.span_meas_px - 0.8 + 0.085 * np.minimum(t, 24.0))
    ng = calibrate_noise(grows, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    assert ng.span_bias_slope == pytest.approx(0.085, abs=0.02) and ng.span_bias_px == pytest.approx(-0.8, abs=0.25)
    # the floor is what the tracker sees: the correction is applied at the measured span, so it takes the
    # slope's share of the noise off too (corrected = true + (1 - slope) * noise)
    assert ng.sigma_size_floor_px == pytest.approx(3.0 * (1 - 0.085), rel=0.05)
    corrected = ng.corrected_span_px(grows.span_meas_px) - grows.span_true_px
    assert abs(np.median(corrected[grows.span_true_px < 20])) < 0.15
    np.testing.assert_allclose(ng.span_bias_at_px([7.0, 20.0, 40.0]),
                               ng.span_bias_px + ng.span_bias_slope * np.array([7.0, 20.0, 24.0]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_measured_noise_keeps_the_tracker_from_gating_good_spans(seed):
    """The failure seen on the suite, reproduced on a simulated head-on at the micro camera (4 Hz, from
    ~4 px of span): window-like spans (~3.9 px rms, never below the window's 5 px) and a wrong alpha below
    32 px. With the ground-truth-tips noise the tracker is initialised overconfident and gates most later
    frames, ending >100 % off; with a ChainNoise measured on such spans (the 2026-12-23 calibration's, before
    the sky encounters' intruder was rendered at 16 spp) nothing is gated and the range converges."""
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
    measured = ChainNoise(sigma_size_floor_px=2.45, sigma_size_rel=0.102, sigma_uv_px=1.25,
                          sigma_alpha_deg=(39.6, 17.7, 17.7, 17.7), span_bias_px=0.0)
    for name, kw in (("ground_truth_noise", {}), ("chain_noise", measured.tracker_kwargs(z[:, 2]))):
        res = run_tracker(sim.t_s, z, sim.R_cam_from_world, sim.camera, own_vel_ned_mps=sim.own_vel_ned_mps,
                          alpha_rad=alpha, use_alpha_init=True, compute_risk=False, **kw)
        out[name] = (sum(r == "gated" for r in res.reason), 100 * abs(res.range_m[-1] - true_range[-1]) / true_range[-1])
    assert out["ground_truth_noise"][0] >= 10 and out["ground_truth_noise"][1] > 50, out
    assert out["chain_noise"][0] == 0 and out["chain_noise"][1] < 20, out


def _centred_detections(ds):
    """One declared detection per frame at the true tips' midpoint, 0.8 times the true span."""
    gt = ds.groundtruth.set_index("frame")
    rows = [(int(f), 0, (gt.loc[int(f)].left_u + gt.loc[int(f)].right_u) / 2,
             (gt.loc[int(f)].left_v + gt.loc[int(f)].right_v) / 2, 0.8 * gt.loc[int(f)].span_px, 5.0, 1, 1)
            for f in ds.frames]
    return pd.DataFrame(rows, columns=["frame", "candidate_id", "u", "v", "size_px", "score", "above_horizon",
                                       "detected"])


def test_chain_counts_every_detected_frame():
    """On the FlightGear encounter fixture: every frame with a declared detection ends as a measurement
    or a named miss (``untrusted_span`` below the trust limit), and the counts add up."""
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIX / "encounter")
    det = _centred_detections(ds)
    meas, reasons = measurements_from_detections(ds, det)
    ok = [i for i, r in enumerate(reasons) if r == "ok"]
    assert ok, reasons
    limit = float(np.max(meas.z[ok, 2])) + 1.0
    _, strict = measurements_from_detections(ds, det, min_trusted_span_px=limit)
    assert [strict[i] for i in ok] == ["untrusted_span"] * len(ok)
    auto, gtips, same = run_chain(ds, det, ChainOptions())
    assert auto["source"] == "detections" and gtips["source"] == "groundtruth_tips"
    # the ground-truth tips on the detection-fed chain's measured frames only
    assert same["source"] == "groundtruth_tips_same_frames" and same["measured"] == auto["measured"]
    assert gtips["measured"] >= same["measured"]
    assert auto["detected"] == len(ds.frames)
    counted = sum(v for k, v in auto.items() if k.startswith("n_") and k != "n_no_detection")
    assert counted == auto["detected"] and auto["measured"] == auto.get("n_ok", 0) == len(ok)


# --- the calibration as a committed file (chain_noise.json) ------------------------------------------


def _synthetic_errors(seed=3, n=4000):
    """A per-frame errors table like :func:`measurement_errors`' (spans 5-80 px, every alpha bin filled)."""
    rng = np.random.default_rng(seed)
    true = np.concatenate([rng.uniform(5, 20, n), rng.uniform(30, 80, n)])
    meas = np.concatenate([true[:n] + rng.normal(0, 3.0, n), true[n:] * (1 + rng.normal(0, 0.05, n))])
    return pd.DataFrame({"span_meas_px": meas, "span_true_px": true, "du_px": rng.normal(0, 1.2, 2 * n),
                         "dv_px": rng.normal(0, 1.2, 2 * n), "alpha_err_deg": rng.normal(0, 20, 2 * n)})


def test_calibrate_noise_measures_the_share_of_the_span_read_from_behind():
    """Frames seen from behind read ~half the span at every range: left out of the per-frame noise (whose floor
    they would inflate for every encounter), they measure ``tail_span_fraction`` by their true aspect."""
    rng = np.random.default_rng(5)
    e = _synthetic_errors().assign(tail_cos=np.cos(np.radians(rng.uniform(140, 180, 8000))))   # nose-on-ish
    true = rng.uniform(6, 20, 300)
    behind = pd.DataFrame({"span_meas_px": 0.5 * true + rng.normal(0, 0.5, 300), "span_true_px": true,
                           "du_px": rng.normal(0, 1.2, 300), "dv_px": rng.normal(0, 1.2, 300),
                           "alpha_err_deg": rng.normal(0, 20, 300),
                           "tail_cos": np.cos(np.radians(rng.uniform(2, 18, 300)))})
    between = behind.assign(tail_cos=np.cos(np.radians(30.0)), span_meas_px=0.1 * behind.span_true_px)
    ref = calibrate_noise(e, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    assert ref.tail_span_fraction == 1.0 and ref.tail_cone_deg == (20.0, 45.0)   # no frame from behind: whole
    n = calibrate_noise(pd.concat([e, behind, between]), rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    assert n.tail_span_fraction == pytest.approx(0.5, abs=0.03)
    # the noise is the other frames' alone: the frames inside the outer cone (45 deg) do not enter it
    assert (n.sigma_size_floor_px, n.span_bias_px, n.span_bias_slope) == (
        ref.sigma_size_floor_px, ref.span_bias_px, ref.span_bias_slope)
    # without the aspect column (an older errors table) every frame is noise, as before
    mixed = calibrate_noise(pd.concat([e, behind]).drop(columns="tail_cos"), rel_from_px=24.0,
                            alpha_span_edges_px=(12.0, 32.0))
    assert mixed.sigma_size_floor_px > ref.sigma_size_floor_px
    # too few frames from behind to measure: a span read whole (1)
    few = calibrate_noise(pd.concat([e, behind.head(3)]), rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    assert few.tail_span_fraction == 1.0
    with pytest.raises(ValueError, match="tail_cone_deg"):
        calibrate_noise(e, tail_cone_deg=(45.0, 20.0))


def test_calibrate_noise_measures_the_track_confirmations_ratio():
    """With ``init_ratio_quantile=0.95``, ``init_span_ratio_max`` is the 95th percentile of the ratio of consecutive
    corrected spans of one encounter (at most 1 s apart), over every frame, those from behind too; None without the
    encounter and time columns, and by default (measured on tune and left off)."""
    rng = np.random.default_rng(6)
    e = _synthetic_errors()
    assert calibrate_noise(e, rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0)).init_span_ratio_max is None
    rows = []
    for k in range(40):                       # 40 encounters of 30 frames at 5 Hz, a 4 % jitter on a slow growth
        t = np.arange(30) * 0.2
        true = 6.0 + 0.3 * t
        rows.append(pd.DataFrame({"scenario": f"e{k}", "t_s": t, "span_true_px": true,
                                  "span_meas_px": true * np.exp(rng.normal(0, 0.04, 30)) + 1.0}))
    seq = pd.concat(rows, ignore_index=True)
    seq = seq.assign(du_px=0.0, dv_px=0.0, alpha_err_deg=rng.normal(0, 20, len(seq)), tail_cos=-1.0)
    assert calibrate_noise(pd.concat([e, seq]), rel_from_px=24.0,
                           alpha_span_edges_px=(12.0, 32.0)).init_span_ratio_max is None   # off by default
    n = calibrate_noise(pd.concat([e, seq]), rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0),
                        init_ratio_quantile=0.95)
    # the ratio of two readings with a 4 % log-normal jitter each: |N(0, 0.04 sqrt 2)|'s 95th percentile ~ 0.111
    assert n.init_span_ratio_max == pytest.approx(np.exp(1.96 * 0.04 * np.sqrt(2)), abs=0.015)
    # frames more than 1 s apart are no pair; seen from behind they still count (consistency, not accuracy)
    sparse = seq.assign(t_s=seq.t_s * 10)
    assert calibrate_noise(pd.concat([e, sparse]), rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0),
                           init_ratio_quantile=0.95).init_span_ratio_max is None
    behind = calibrate_noise(pd.concat([e, seq.assign(tail_cos=1.0)]), rel_from_px=24.0,
                             alpha_span_edges_px=(12.0, 32.0), init_ratio_quantile=0.95)
    assert behind.init_span_ratio_max == pytest.approx(np.exp(1.96 * 0.04 * np.sqrt(2)), abs=0.02)
    kw = n.tracker_kwargs(np.array([8.0, np.nan]))
    assert kw["init_span_ratio_max"] == n.init_span_ratio_max and kw["init_pair_max_gap_s"] == 1.0
    with pytest.raises(ValueError, match="init_ratio_quantile"):
        calibrate_noise(e, init_ratio_quantile=1.0)
    with pytest.raises(ValueError, match="init_span_ratio_max"):
        ChainNoise(init_span_ratio_max=0.9)
    # the first size's sigma factor goes to the tracker as it is, and survives the noise's inflation
    assert kw["init_size_sigma_factor"] == 1.0
    wide = ChainNoise(init_size_sigma_factor=2.5)
    assert wide.tracker_kwargs(np.array([8.0]))["init_size_sigma_factor"] == 2.5
    assert wide.scaled(1.5).init_size_sigma_factor == 2.5
    for bad in (0.9, np.nan, np.inf, True, None):
        with pytest.raises(ValueError, match="init_size_sigma_factor"):
            ChainNoise(init_size_sigma_factor=bad)


def test_committed_noise_file_is_todays_calibration():
    import json

    from evaluation.detection.chain import CHAIN_NOISE_FILE, calibrated_chain_noise, load_chain_noise

    assert CHAIN_NOISE_FILE.name == "chain_noise.json" and CHAIN_NOISE_FILE.is_file()
    assert load_chain_noise() == ChainNoise() == ChainNoise.from_file() == calibrated_chain_noise()
    assert ChainNoise() == ChainNoise(sigma_size_floor_px=1.89, sigma_size_rel=0.039, rel_from_px=24.0,
                                      sigma_uv_px=0.5, alpha_span_edges_px=(12.0, 24.0, 32.0),
                                      sigma_alpha_deg=(45.6, 18.0, 18.0, 7.0), span_bias_px=0.87,
                                      span_bias_slope=0.0079, tail_span_fraction=0.499, tail_cone_deg=(20.0, 45.0))
    doc = json.loads(CHAIN_NOISE_FILE.read_text(encoding="utf-8"))
    # 185 frames measured the noise (the cloudy tune head-on's and converging's among them), the tune overtaking's
    # 82 seen from behind the tail fraction
    assert doc["method"] == "sense" and doc["tune_frames"] == 267 and "82 frames left out" in doc["measured"]
    assert "headon-above-clouds-sinusoid-wvga" in doc["measured"]
    assert "converging-above-clouds-zigzag-wvga" in doc["measured"]
    assert "tune encounters only" in doc["measured"] and "calibrate" in doc["command"]
    assert doc["camera"] == "wvga_70"   # measured on the 752x480 / 70 deg tune encounters
    # chain.py scores and reports only: the file and the module stay out of the detections' code version
    from evaluation.detection.io import NOT_DETECTION_CODE

    assert "chain.py" in NOT_DETECTION_CODE


def test_noise_file_round_trip(tmp_path):
    import json

    from evaluation.detection.chain import load_chain_noise, write_chain_noise

    n = calibrate_noise(_synthetic_errors(), rel_from_px=24.0, alpha_span_edges_px=(12.0, 32.0))
    p = write_chain_noise(n, tmp_path / "sub" / "noise.json", method="m", tune_frames=8000, benchmark="B",
                          measured="now", command="python -m evaluation.detection.chain calibrate B --write")
    assert p == tmp_path / "sub" / "noise.json"
    assert load_chain_noise(p) == ChainNoise.from_file(str(p)) == n
    doc = json.loads(p.read_text(encoding="utf-8"))
    assert list(doc) == ["method", "tune_frames", "measured", "benchmark", "command", "noise"]
    assert doc["tune_frames"] == 8000 and doc["noise"]["alpha_span_edges_px"] == [12.0, 32.0]
    assert not list(p.parent.glob(".*tmp"))   # atomic: no temporary file left
    q = write_chain_noise(ChainNoise(), tmp_path / "bare.json")   # provenance is optional
    assert list(json.loads(q.read_text(encoding="utf-8"))) == ["noise"] and load_chain_noise(q) == ChainNoise()
    with pytest.raises(ValueError, match="unknown key 'when'.*allowed"):
        write_chain_noise(n, tmp_path / "x.json", when="now")
    with pytest.raises(TypeError, match="noise"):
        write_chain_noise({"sigma_uv_px": 1.0}, tmp_path / "x.json")


def test_noise_file_rejects_bad_files(tmp_path):
    import json

    from evaluation.detection.chain import CHAIN_NOISE_FILE, load_chain_noise

    good = json.loads(CHAIN_NOISE_FILE.read_text(encoding="utf-8"))

    def write(name, doc):
        p = tmp_path / name
        p.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
        return p

    with pytest.raises(ValueError, match=r"unknown key 'sigma'.*allowed.*'noise'"):
        load_chain_noise(write("top.json", {**good, "sigma": 1.0}))
    with pytest.raises(ValueError, match=r"unknown key 'noise.sigma_px'.*allowed.*'sigma_uv_px'"):
        load_chain_noise(write("inner.json", {**good, "noise": {**good["noise"], "sigma_px": 1.0}}))
    short = {k: v for k, v in good["noise"].items() if k != "sigma_uv_px"}
    with pytest.raises(ValueError, match=r"lacks \['sigma_uv_px'\]"):
        load_chain_noise(write("short.json", {**good, "noise": short}))
    with pytest.raises(ValueError, match="missing key 'noise'"):
        load_chain_noise(write("nonoise.json", {"method": "m"}))
    # a file written before the span bias existed meant none (not today's default)
    old = {k: v for k, v in good["noise"].items() if k not in ("span_bias_px", "span_bias_slope")}
    n_old = load_chain_noise(write("old.json", {**good, "noise": old}))
    assert n_old.span_bias_px == 0.0 and n_old.span_bias_slope == 0.0
    # ... and before the tail fraction, a span read whole from every side
    old = {k: v for k, v in good["noise"].items() if k not in ("tail_span_fraction", "tail_cone_deg")}
    n_old = load_chain_noise(write("old_tail.json", {**good, "noise": old}))
    assert n_old.tail_span_fraction == 1.0 and n_old.tail_cone_deg == (20.0, 45.0)
    with pytest.raises(ValueError, match=r"tail_span_fraction: 0\.0 is not allowed.*\(0, 1\.5\]"):
        load_chain_noise(write("tail0.json", {**good, "noise": {**good["noise"], "tail_span_fraction": 0.0}}))
    with pytest.raises(ValueError, match=r"tail_cone_deg: \(50\.0, 40\.0\) is not allowed"):
        load_chain_noise(write("cone.json", {**good, "noise": {**good["noise"], "tail_cone_deg": [50.0, 40.0]}}))
    # ... and before the track confirmation, the first measurement starting the track (null says the same)
    old = {k: v for k, v in good["noise"].items() if k != "init_span_ratio_max"}
    assert load_chain_noise(write("old_init.json", {**good, "noise": old})).init_span_ratio_max is None
    null = {**good, "noise": {**good["noise"], "init_span_ratio_max": None}}
    assert load_chain_noise(write("null_init.json", null)).init_span_ratio_max is None
    with pytest.raises(ValueError, match=r"init_span_ratio_max: 1\.0 is not allowed.*None or a finite number > 1"):
        load_chain_noise(write("init1.json", {**good, "noise": {**good["noise"], "init_span_ratio_max": 1.0}}))
    # ... and before the first size's sigma factor, a start as any other measurement
    old = {k: v for k, v in good["noise"].items() if k != "init_size_sigma_factor"}
    assert load_chain_noise(write("old_factor.json", {**good, "noise": old})).init_size_sigma_factor == 1.0
    two = {**good, "noise": {**good["noise"], "init_size_sigma_factor": 2}}
    assert load_chain_noise(write("factor2.json", two)).init_size_sigma_factor == 2
    with pytest.raises(ValueError, match=r"init_size_sigma_factor: 0\.5 is not allowed.*>= 1"):
        load_chain_noise(write("factor05.json", {**good, "noise": {**good["noise"], "init_size_sigma_factor": 0.5}}))
    with pytest.raises(ValueError, match="span_bias_px.*expected a number"):
        load_chain_noise(write("bias.json", {**good, "noise": {**good["noise"], "span_bias_px": "1"}}))
    with pytest.raises(ValueError, match="sigma_size_floor_px"):   # ChainNoise's own check
        load_chain_noise(write("zero.json", {**good, "noise": {**good["noise"], "sigma_size_floor_px": 0.0}}))
    with pytest.raises(ValueError, match="sigma_alpha_deg"):
        load_chain_noise(write("bins.json", {**good, "noise": {**good["noise"], "sigma_alpha_deg": [40.0, 5.0]}}))
    with pytest.raises(ValueError, match="sigma_uv_px.*expected a number"):
        load_chain_noise(write("str.json", {**good, "noise": {**good["noise"], "sigma_uv_px": "1.25"}}))
    with pytest.raises(ValueError, match="tune_frames"):
        load_chain_noise(write("tf.json", {**good, "tune_frames": -1}))
    missing = tmp_path / "nope.json"
    with pytest.raises(ValueError, match=f"path: .*{missing.name}"):
        load_chain_noise(missing)
    with pytest.raises(ValueError, match="path: .*bad.json is not valid JSON"):
        load_chain_noise(write("bad.json", "{not json"))
    with pytest.raises(ValueError, match="path: .*list.json .*JSON object"):
        load_chain_noise(write("list.json", [1, 2]))


def _stub_dataset(camera_name: str):
    """A stand-in for a benchmark's dataset: the calibration reads only its camera."""
    from types import SimpleNamespace

    from vsaa.camera import preset

    return SimpleNamespace(camera=preset(camera_name))


_WVGA = _stub_dataset("wvga_70")


def _stub_benchmark(monkeypatch, tmp_path, errors):
    """A faked benchmark folder (no cheap fixture holds one): a tune and a judge encounter whose declarations and
    per-frame errors (``errors``) are stubbed; the rest of a ``chain`` command is the real one. Returns the folder."""
    from evaluation.detection import chain, suite

    det = pd.DataFrame({"detected": [True]})
    monkeypatch.setattr(suite, "load_suite", lambda path: None)
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {
        "enc-tune": ("tune", _WVGA, det), "enc-judge": ("judge", _WVGA, det)})
    monkeypatch.setattr(chain, "measurement_errors", lambda ds, d: errors.copy())
    out = tmp_path / "bench"
    out.mkdir()
    return out


def test_calibrate_write(tmp_path, monkeypatch, capsys):
    """``calibrate OUT --write PATH`` writes what it prints, with its provenance; without --write only
    ``chain_errors.csv`` is written. The benchmark folder is faked (no cheap fixture holds one): the
    declarations and the per-frame errors are stubbed, the rest of the command is the real one."""
    import json
    from dataclasses import asdict

    from evaluation.detection import chain
    from evaluation.detection.chain import load_chain_noise

    e = _synthetic_errors(n=200)
    det = pd.DataFrame({"detected": [True]})
    out = _stub_benchmark(monkeypatch, tmp_path, e)
    assert chain.main(["calibrate", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == ["chain_errors.csv"]
    target = tmp_path / "noise.json"
    assert chain.main(["calibrate", str(out), "--write", str(target)]) == 0
    assert json.loads(capsys.readouterr().out) == printed   # the same JSON as without --write
    assert sorted(p.name for p in out.iterdir()) == ["chain_errors.csv"]
    doc = json.loads(target.read_text(encoding="utf-8"))
    assert doc["noise"] == printed["noise"] == {k: list(v) if isinstance(v, tuple) else v
                                                for k, v in asdict(load_chain_noise(target)).items()}
    assert doc["method"] == "sztaki_confirmed" and doc["tune_frames"] == printed["tune_frames"] == len(e)
    assert doc["benchmark"] == str(out) and "UTC" in doc["measured"] and "enc-tune" in doc["measured"]
    assert "enc-judge" not in doc["measured"]
    assert doc["command"].startswith("python -m evaluation.detection.chain calibrate ") and "--write" in doc["command"]
    # --exclude leaves a tune encounter out (named in the provenance); a name that is no tune encounter is refused
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {
        "enc-tune": ("tune", _WVGA, det), "tail-tune": ("tune", _WVGA, det), "enc-judge": ("judge", _WVGA, det)})
    assert chain.main(["calibrate", str(out), "--exclude", "tail-tune", "--write", str(target)]) == 0
    left = json.loads(capsys.readouterr().out)
    assert left["noise"] == printed["noise"] and left["tune_frames"] == len(e)
    doc2 = json.loads(target.read_text(encoding="utf-8"))
    assert "(enc-tune); left out: tail-tune" in doc2["measured"] and "--exclude tail-tune" in doc2["command"]
    for bad in ("enc-judge", "nope"):
        assert chain.main(["calibrate", str(out), "--exclude", bad]) == 2
        err = capsys.readouterr().err
        assert "--exclude" in err and bad in err and "tail-tune" in err, err
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {
        "enc-tune": ("tune", _WVGA, det), "enc-judge": ("judge", _WVGA, det)})
    # frames seen from behind (their true aspect) measure the tail fraction, and the provenance counts them
    behind = e.assign(tail_cos=np.where(np.arange(len(e)) < 40, np.cos(np.radians(10.0)), -0.9),
                      span_meas_px=np.where(np.arange(len(e)) < 40, 0.6 * e.span_true_px, e.span_meas_px))
    monkeypatch.setattr(chain, "measurement_errors", lambda ds, d: behind.copy())
    assert chain.main(["calibrate", str(out), "--write", str(target)]) == 0
    tail = json.loads(capsys.readouterr().out)
    assert tail["noise"]["tail_span_fraction"] == pytest.approx(0.6, abs=0.05)
    assert "seen from behind: 40 frames left out of the noise, 40 of them" in json.loads(
        target.read_text(encoding="utf-8"))["measured"]
    monkeypatch.setattr(chain, "measurement_errors", lambda ds, d: e.copy())
    # a bare --write means the committed file: parsed to it, never written by this test
    written = []
    monkeypatch.setattr(chain, "write_chain_noise", lambda n, path, **kw: written.append(path))
    assert chain.main(["calibrate", str(out), "--write"]) == 0
    assert written == [chain.CHAIN_NOISE_FILE]
    assert json.loads(capsys.readouterr().out)["camera"] == doc["camera"] == "wvga_70"


def test_calibrate_measures_one_camera_at_a_time(tmp_path, monkeypatch, capsys):
    """Tune encounters of two cameras: without --camera the command refuses (one line naming both); with it only
    that camera's frames are measured, and a bare --write goes to that camera's committed file."""
    import json

    from evaluation.detection import chain, suite

    det = pd.DataFrame({"detected": [True]})
    wvga, hd = _synthetic_errors(n=200), _synthetic_errors(n=120, seed=5)
    hd = hd.assign(span_meas_px=hd["span_meas_px"] - 0.7)   # this camera reads its spans short
    monkeypatch.setattr(suite, "load_suite", lambda path: None)
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {
        "a-tune": ("tune", _WVGA, det), "b-tune": ("tune", _stub_dataset("hd1080_50"), det),
        "c-judge": ("judge", _WVGA, det)})
    monkeypatch.setattr(chain, "measurement_errors", lambda ds, d: (hd if ds.camera.name == "hd1080_50" else wvga).copy())
    out = tmp_path / "bench"
    out.mkdir()
    assert chain.main(["calibrate", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--camera" in err and "hd1080_50" in err and "wvga_70" in err
    errs = pd.read_csv(out / "chain_errors.csv")   # written for the record before the refusal
    assert sorted(errs["camera"].unique()) == ["hd1080_50", "wvga_70"]
    assert chain.main(["calibrate", str(out), "--camera", "nope"]) == 2
    assert "'nope' has no tune encounter" in capsys.readouterr().err
    # a scaled preset is not the preset: a bare --write refuses to file its calibration there
    from types import SimpleNamespace

    from vsaa.camera import preset

    half = SimpleNamespace(camera=preset("hd1080_50", 0.5))
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {"h-tune": ("tune", half, det)})
    assert chain.main(["calibrate", str(out), "--write"]) == 2
    err = capsys.readouterr().err
    assert "'hd1080_50@x0.5 960x540 50 deg' has no committed calibration file" in err, err
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {
        "a-tune": ("tune", _WVGA, det), "b-tune": ("tune", _stub_dataset("hd1080_50"), det),
        "c-judge": ("judge", _WVGA, det)})
    written = []
    monkeypatch.setattr(chain, "write_chain_noise", lambda n, path, **kw: written.append((path, kw, n)))
    assert chain.main(["calibrate", str(out), "--camera", "hd1080_50", "--write"]) == 0
    printed = json.loads(capsys.readouterr().out)
    path, kw, n = written[0]
    assert path == chain.CHAIN_NOISE_FILES["hd1080_50"] and kw["camera"] == "hd1080_50" and kw["tune_frames"] == len(hd)
    assert n == calibrate_noise(hd) and printed["tune_frames"] == len(hd) and n != calibrate_noise(wvga)


def test_each_camera_flies_its_own_committed_noise():
    """The chain's default noise is the committed calibration of the dataset's camera: 1920x1080 / 50 deg has its
    own file (measured on its tune encounter); a preset whose size or field of view is overridden, or any other
    camera, gets the 752x480 / 70 deg one."""
    import json

    from evaluation.detection.chain import (
        CHAIN_NOISE_FILE,
        CHAIN_NOISE_FILES,
        calibrated_chain_noise,
        chain_noise_file_for_camera,
        load_chain_noise,
    )
    from vsaa.camera import Camera, preset

    hd_file = CHAIN_NOISE_FILES["hd1080_50"]
    assert hd_file.is_file() and hd_file != CHAIN_NOISE_FILE
    assert chain_noise_file_for_camera(preset("hd1080_50")) == hd_file
    assert chain_noise_file_for_camera(preset("wvga_70")) == CHAIN_NOISE_FILE
    assert chain_noise_file_for_camera(preset("hd1080_50", 0.5)) == CHAIN_NOISE_FILE   # a scaled preset
    assert chain_noise_file_for_camera(Camera(width_px=1920, height_px=1080, hfov_deg=60.0,
                                              name="hd1080_50")) == CHAIN_NOISE_FILE
    assert chain_noise_file_for_camera(Camera(width_px=640, height_px=480, hfov_deg=60.0)) == CHAIN_NOISE_FILE
    with pytest.raises(TypeError, match="camera"):
        chain_noise_file_for_camera("hd1080_50")
    for name, p in CHAIN_NOISE_FILES.items():
        doc = json.loads(p.read_text(encoding="utf-8"))
        assert doc["camera"] == name and "tune encounters only" in doc["measured"] and "--camera" in doc["command"] \
            or name == "wvga_70", (name, doc)
        assert calibrated_chain_noise(preset(name)) == load_chain_noise(p)
    assert calibrated_chain_noise(preset("hd1080_50")) != calibrated_chain_noise(preset("wvga_70"))
    assert calibrated_chain_noise() == calibrated_chain_noise(preset("wvga_70"))
    assert ChainOptions().noise == "camera"
    with pytest.raises(ValueError, match="noise: 'file' is not allowed"):
        ChainOptions(noise="file")


# --- the chain flies the tracking benchmark's filter (2026-12-24) ------------------------------------


def test_chain_runs_the_tracking_benchmarks_filter():
    """Every source of the chain is the tracking benchmark's run of its kind on the same measurements: the
    ground-truth tips as ``gt_tips_wing`` (the rounding model), the window's tips as ``auto_det`` told the
    chain's noise; the default filter is the tracking benchmark's tune choice."""
    from evaluation.detection.chain import default_chain_tracker
    from evaluation.tracking.encounters import (
        TUNED_SETTINGS,
        dataset_truth,
        evaluate_run,
        tuned_options,
    )
    from evaluation.tracking.io import measurements_from_groundtruth
    from vsaa.dataset import Dataset

    assert {k: getattr(default_chain_tracker(), k) for k in TUNED_SETTINGS} == TUNED_SETTINGS
    assert ChainOptions().tracker == default_chain_tracker()
    ds = Dataset.open(FIX / "encounter")
    det = _centred_detections(ds)
    tracker = tuned_options(runs=1, min_measurements=2, risk_samples=20)
    noise = ChainNoise(sigma_size_floor_px=3.0)
    auto, gtips, same = run_chain(ds, det, ChainOptions(tracker=tracker, noise=noise))
    _, truth, keep = dataset_truth(ds, tracker)
    gtm = measurements_from_groundtruth(ds)
    ref = evaluate_run(truth, "gt_tips_wing", 0, tracker, z=gtm.z[keep], tips=gtm.tips_uv[keep])
    init = np.isfinite(ref["range_m"].to_numpy())
    assert init.any() and gtips["initialised"] == int(init.sum())
    assert gtips["median_range_err_pct_all"] == pytest.approx(float(np.median(np.abs(ref["range_err_pct"][init]))))
    meas, _ = measurements_from_detections(ds, det)
    ref_auto = evaluate_run(truth, "auto_det", 0, tracker, z=meas.z[keep], tips=meas.tips_uv[keep], chain_noise=noise)
    ok = np.isfinite(ref_auto["range_m"].to_numpy())
    assert auto["initialised"] == int(ok.sum())
    assert auto["median_range_err_pct_all"] == pytest.approx(float(np.median(np.abs(ref_auto["range_err_pct"][ok]))))
    # the noise handed over is the one the filter flies: another one gives another track
    other = evaluate_run(truth, "auto_det", 0, tracker, z=meas.z[keep], tips=meas.tips_uv[keep],
                         chain_noise=ChainNoise(sigma_size_floor_px=0.3))
    assert not np.allclose(other["range_sigma_m"][ok], ref_auto["range_sigma_m"][ok])
    assert same["measured"] == auto["measured"] and auto["tracked"] and gtips["tracked"]
    # the span bias handed over is taken off the spans before the filter: spans read 1.5 px long with a 1.5 px
    # bias fly exactly as the unbiased spans with none, and not as the long spans taken at their word
    zb = gtm.z[keep].copy()
    zb[:, 2] += 1.5
    kw = {"sigma_size_floor_px": 1.0, "span_bias_slope": 0.0}
    with_bias = evaluate_run(truth, "auto_det", 0, tracker, z=zb, tips=gtm.tips_uv[keep],
                             chain_noise=ChainNoise(**kw, span_bias_px=1.5))
    unbiased = evaluate_run(truth, "auto_det", 0, tracker, z=gtm.z[keep], tips=gtm.tips_uv[keep],
                            chain_noise=ChainNoise(**kw, span_bias_px=0.0))
    taken_long = evaluate_run(truth, "auto_det", 0, tracker, z=zb, tips=gtm.tips_uv[keep],
                              chain_noise=ChainNoise(**kw, span_bias_px=0.0))
    r = with_bias["range_m"].to_numpy()
    assert np.isfinite(r).any()
    np.testing.assert_allclose(r, unbiased["range_m"].to_numpy(), equal_nan=True)
    assert not np.allclose(r, taken_long["range_m"].to_numpy(), equal_nan=True)


def test_chain_says_not_tracked_and_keeps_the_old_filter_to_compare():
    """Fewer measured frames than the filter's minimum: the row says not tracked (NaN figures, counts kept);
    ``tracker=None`` runs ``run_tracker``'s own defaults on every frame, as the chain did before."""
    from evaluation.tracking.encounters import tuned_options
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIX / "encounter")
    det = _centred_detections(ds)
    auto, gtips, _ = run_chain(ds, det, ChainOptions(tracker=tuned_options(runs=1, min_measurements=50)))
    assert not auto["tracked"] and not gtips["tracked"] and np.isnan(gtips["median_range_err_pct"])
    assert auto["detected"] == len(ds.frames) and auto["initialised"] == 0
    old = run_chain(ds, det, ChainOptions(tracker=None))
    assert old[1]["initialised"] > 0 and "tracked" not in old[1]
    with pytest.raises(TypeError, match="tracker"):
        ChainOptions(tracker={"runs": 1})


def test_chain_needs_the_rendered_scenario(tmp_path):
    """The closest approach comes from the scenario in the dataset's metadata: without it the chain stops
    with an error naming the dataset, before any figure is computed."""
    import json
    import shutil

    from vsaa.dataset import Dataset

    dst = tmp_path / "encounter"
    shutil.copytree(FIX / "encounter", dst)
    meta = json.loads((dst / "metadata.json").read_text())
    meta.pop("scenario")
    (dst / "metadata.json").write_text(json.dumps(meta))
    try:
        ds = Dataset.open(dst)
    except ValueError:   # the dataset's own checks may already refuse it: also a clear stop
        pytest.skip("metadata without a scenario is refused by Dataset.open")
    with pytest.raises(ValueError, match="dataset: .*no scenario"):
        run_chain(ds, _centred_detections(ds), ChainOptions())


def test_mirror_reading_chosen_by_the_last_spans():
    """Where the window mirrored a faded wing, 'history' keeps the reading nearer (in log) the median of the
    last spans; with too short a history it keeps the window's; a bad choice is refused by name."""
    from evaluation.detection.chain import MIRROR_HISTORY_MIN_SPANS, choose_mirror_reading

    assert choose_mirror_reading(14.0, 7.2, [6.8, 7.0, 7.1])          # the whole aircraft about a wrong root
    assert not choose_mirror_reading(11.0, 5.6, [10.5, 10.8, 11.2])   # a wing that really faded
    assert not choose_mirror_reading(14.0, 7.2, [7.0] * (MIRROR_HISTORY_MIN_SPANS - 1))
    assert not choose_mirror_reading(14.0, 7.2, [np.nan] * 5)
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIX / "encounter")
    with pytest.raises(ValueError, match="mirror: 'both'"):
        measurements_from_detections(ds, _centred_detections(ds), mirror="both")
    with pytest.raises(ValueError, match="mirror"):
        ChainOptions(mirror="never")
    # on frames the window does not mirror both choices are the same measurements
    from evaluation.detection.io import best_detections
    from evaluation.direction.window import extract_wingtips_in_window

    det = _centred_detections(ds)
    a, _ = measurements_from_detections(ds, det, mirror="window")
    b, _ = measurements_from_detections(ds, det, mirror="history")
    best = best_detections(det)
    plain = [i for i, f in enumerate(a.frame) if np.isnan(extract_wingtips_in_window(
        ds.read_frame(int(f)), best[int(f)][:2], best[int(f)][2]).unmirrored_left_uv).all()]
    assert plain and np.array_equal(a.z[plain], b.z[plain], equal_nan=True)


def test_mirror_comparison_reports_both_choices_tune_and_judge_apart(tmp_path, monkeypatch, capsys):
    """``python -m evaluation.detection.chain mirror``'s figures: per measured frame and per encounter for both
    choices, the window's frames it did not mirror read alike, and the summary keeps tune and judge apart. The
    command writes them into the benchmark folder (its declarations stubbed with the fixture's, as above)."""
    from evaluation.detection import chain as chain_mod
    from evaluation.detection import suite
    from evaluation.detection.chain import MIRROR_CHOICES, mirror_comparison, mirror_summary
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIX / "encounter")
    det = _centred_detections(ds)
    frames, chain = mirror_comparison({"a": ("tune", ds, det), "b": ("judge", ds, det),
                                       "none": ("tune", ds, det.assign(detected=0))})
    assert set(frames["mirror"]) == set(MIRROR_CHOICES) and set(chain["scenario"]) == {"a", "b"}
    w = frames[(frames["scenario"] == "a") & (frames["mirror"] == "window")].set_index("frame")
    h = frames[(frames["scenario"] == "a") & (frames["mirror"] == "history")].set_index("frame")
    plain = w.index[~w["mirrored"]]
    assert len(plain) and np.allclose(w.loc[plain, "span_meas_px"], h.loc[plain, "span_meas_px"])
    assert np.allclose(w["log_span_ratio"], np.log(w["span_meas_px"] / w["span_true_px"]))
    text = mirror_summary(frames, chain)
    assert "| tune | window |" in text and "| judge | history |" in text and "| a | tune |" in text
    with pytest.raises(ValueError, match="decl: no encounter"):
        mirror_comparison({"none": ("tune", ds, det.assign(detected=0))})
    monkeypatch.setattr(suite, "load_suite", lambda path: None)
    monkeypatch.setattr(chain_mod, "_tuned_declarations", lambda out, s, method: {"a": ("tune", ds, det)})
    assert chain_mod.main(["mirror", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mirror.md", "mirror_chain.csv", "mirror_frames.csv"]
    assert capsys.readouterr().out == (tmp_path / "mirror.md").read_text() and "| a | tune |" in text


def test_chain_commands_refuse_bad_input_in_one_line(tmp_path, monkeypatch, capsys):
    """A folder without the method's detections, or a --write path below a file: exit 2 and one line that names
    it (no traceback), as `vsaa` does; nothing is written there."""
    from evaluation.detection import chain, suite

    for cmd in ("mirror", "calibrate"):
        assert chain.main([cmd, str(tmp_path / "nope"), "--method", "sense"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"chain {cmd}: error: out: " in err and "sense detections" in err
    assert not any(tmp_path.iterdir())
    det = pd.DataFrame({"detected": [True]})   # the declarations stubbed, as in test_calibrate_write
    monkeypatch.setattr(suite, "load_suite", lambda path: None)
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {"enc-tune": ("tune", _WVGA, det)})
    monkeypatch.setattr(chain, "measurement_errors", lambda ds, d: _synthetic_errors(n=200))
    (tmp_path / "bench").mkdir()
    (tmp_path / "a-file").write_text("kept")
    assert chain.main(["calibrate", str(tmp_path / "bench"), "--write", str(tmp_path / "a-file" / "noise.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "chain calibrate: error: " in err and "a-file" in err
    assert (tmp_path / "a-file").read_text() == "kept"


def test_calibrate_without_a_tune_encounter_says_so(tmp_path, monkeypatch, capsys):
    """A judge-only benchmark folder (as reports/suite-hd was before its tune crossing): the per-frame errors are
    written for the record, the noise is not measured (it comes from tune encounters only), one line says why,
    exit 2."""
    from evaluation.detection import chain, suite

    det = pd.DataFrame({"detected": [True]})
    monkeypatch.setattr(suite, "load_suite", lambda path: None)
    monkeypatch.setattr(chain, "_tuned_declarations", lambda out, s, method: {"enc-judge": ("judge", _WVGA, det)})
    monkeypatch.setattr(chain, "measurement_errors", lambda ds, d: _synthetic_errors(n=50))
    out = tmp_path / "bench"
    out.mkdir()
    assert chain.main(["calibrate", str(out), "--write", str(tmp_path / "noise.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no tune encounter" in err
    assert (out / "chain_errors.csv").is_file() and not (tmp_path / "noise.json").exists()


def test_span_ratio_table_reads_each_encounters_scale_apart():
    """Two encounters whose window reads 1.12x and 0.8x the truth: each (encounter, span bin) has its own median,
    the calibrated bias is taken off where a camera's noise is given, frames seen from behind are counted apart and
    stay out of the medians, and the markdown lists the bins in order."""
    from evaluation.detection.chain import ChainNoise, span_ratio_summary, span_ratio_table

    rng = np.random.default_rng(11)
    true = rng.uniform(5, 30, 400)
    clear = pd.DataFrame({"span_true_px": true, "span_meas_px": 1.12 * true, "scenario": "clear", "role": "tune",
                          "camera": "wvga_70", "tail_cos": -0.9, "wing_level": 2.0 * true})
    cloud = clear.assign(span_meas_px=0.8 * true, scenario="cloud", role="judge", wing_level=0.5 * true)
    behind = cloud.iloc[:30].assign(span_meas_px=0.3 * true[:30], tail_cos=np.cos(np.radians(10.0)))
    noise = ChainNoise(span_bias_px=1.0, span_bias_slope=0.0)
    t = span_ratio_table(pd.concat([clear, cloud, behind], ignore_index=True), noise={"wvga_70": noise})
    assert list(t["span_bin"].cat.categories) == ["0-8 px", "8-12 px", "12-24 px", ">= 24 px"]
    med = t.set_index(["scenario", "span_bin"])["median_ratio"]
    assert np.allclose(med.loc["clear"], 1.12) and np.allclose(med.loc["cloud"], 0.8)   # the behind frames left out
    assert t.loc[t.scenario == "cloud", "behind_frames"].sum() == 30 and t.loc[t.scenario == "clear", "behind_frames"].sum() == 0
    assert t.loc[t.scenario == "cloud", "frames"].sum() == 400
    # the bias taken off: a 1 px bias at 12-24 px brings 0.8 down by about 1 / 18
    row = t[(t.scenario == "cloud") & (t.span_bin == "12-24 px")].iloc[0]
    assert row["median_corrected_ratio"] < row["median_ratio"] - 0.03
    assert span_ratio_table(clear)["median_corrected_ratio"].isna().all()   # no noise given: no corrected column
    # the wing's level per bin: the cloud's wing a quarter of the clear one's at every bin
    lvl = t.set_index(["scenario", "span_bin"])["median_wing_level"]
    assert np.allclose(lvl.loc["cloud"].to_numpy() / lvl.loc["clear"].to_numpy(), 0.25, rtol=0.15)
    assert span_ratio_table(clear.drop(columns="wing_level"))["median_wing_level"].isna().all()
    text = span_ratio_summary(t)
    assert "| encounter | role | camera | 0-8 px | 8-12 px | 12-24 px | >= 24 px | behind |" in text
    assert "| cloud | judge | wvga_70 | 0.80 / " in text and ", wing " in text
    with pytest.raises(ValueError, match="bins_px"):
        span_ratio_table(clear, bins_px=(10.0, 5.0))
    with pytest.raises(ValueError, match="errors: missing columns \\['role'\\]"):
        span_ratio_table(clear.drop(columns="role"))


def test_spans_command_writes_the_table_for_every_encounter(tmp_path, monkeypatch, capsys):
    """``spans OUT``: tune and judge encounters alike (for the record), the table in OUT and its markdown on stdout;
    a folder without detections is one line, exit 2."""
    from evaluation.detection import chain

    out = _stub_benchmark(monkeypatch, tmp_path, _synthetic_errors(n=100))
    assert chain.main(["spans", str(out)]) == 0
    printed = capsys.readouterr().out
    t = pd.read_csv(out / "span_ratio_by_encounter.csv")
    assert set(t["scenario"]) == {"enc-tune", "enc-judge"} and "| enc-judge | judge | wvga_70 |" in printed
    assert t["median_corrected_ratio"].notna().all()   # the committed wvga_70 calibration's bias taken off
    assert chain.main(["spans", str(tmp_path / "nope"), "--method", "sense"]) == 2
