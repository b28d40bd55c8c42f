"""Detectors, their interface and the AOT-style metrics on synthetic frames (issue 13)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from evaluation.detection import FrameContext, make_detector
from evaluation.detection.base import horizon_line, horizon_side, rotation_homography
from evaluation.detection.cmo_hmm import cmo_filter, transition_kernels
from evaluation.detection.metrics import (
    MetricOptions,
    encounter_summary,
    extended_iou,
    fa_upper_bound,
    match_frames,
    pd_by_scr_table,
    signal_to_clutter,
)

H, W = 240, 320
FX = 300.0
K = np.array([[FX, 0, (W - 1) / 2], [0, FX, (H - 1) / 2], [0, 0, 1]])
# camera looking north, level: x_cam = east, y_cam = down, z_cam = north
R_LEVEL = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])


def _frame(rng, target_uv=None, contrast=25.0, terrain=True, shift_px=0.0):
    """Sky gradient (top) over textured terrain (bottom third), sensor noise, optional 2x6 px blob."""
    v = np.mgrid[0:H, 0:W][0].astype(np.float32)
    img = 170.0 + 0.1 * v
    if terrain:
        # static terrain (the same fields every frame), moved by ``shift_px``
        tex = np.repeat(np.repeat(np.random.default_rng(99).uniform(-40, 40, (H // 4 + 1, W // 4 + 2)), 4, 0), 4, 1)
        s = round(shift_px)
        tex = np.roll(tex, s, axis=1)[:H, :W]
        img = np.where(v >= 2 * H // 3, 110.0 + tex, img)
    img = img + rng.normal(0, 2.0, img.shape)
    if target_uv is not None:
        tu, tv = round(target_uv[0]), round(target_uv[1])
        img[tv:tv + 2, tu - 3:tu + 3] -= contrast
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("method", ["sztaki", "cmo_hmm", "cmo_viterbi"])
def test_detectors_find_a_dim_blob_in_the_sky_above_terrain(method):
    rng = np.random.default_rng(1)
    det = make_detector(method)
    target = (200.0, 60.0)
    res = None
    for k in range(6):
        ctx = FrameContext(frame=k, t_s=0.1 * k, K=K, R_cam_from_world=R_LEVEL)
        res = det.detect(_frame(rng, target), ctx)
    assert res.ok and res.frame == 5
    best = res.candidates[0]
    assert abs(best.u - target[0]) <= 4 and abs(best.v - (target[1] + 0.5)) <= 3, best
    assert best.detected
    assert best.above_horizon == 1        # the horizon of a level camera is the middle row
    assert 3 <= best.size_px <= 12
    scores = [c.score for c in res.candidates]
    assert scores == sorted(scores, reverse=True)


def test_baseline_is_the_extractors_candidate_pass():
    """Same best candidate as the wingtip extractor's find_candidate; and it loses a dim target to the
    terrain's texture, the failure issue 13 reports."""
    from evaluation.direction.wingtips import find_candidate
    rng = np.random.default_rng(1)
    det = make_detector("baseline")
    for terrain in (False, True):
        img = _frame(rng, (200.0, 60.0), contrast=60.0 if not terrain else 25.0, terrain=terrain)
        res = det.detect(img)
        c = find_candidate(img)
        assert res.candidates[0].detected and sum(x.detected for x in res.candidates) == 1
        assert (res.candidates[0].u, res.candidates[0].v) == pytest.approx(tuple(c))
        hit = abs(c[0] - 200) <= 4 and abs(c[1] - 60.5) <= 3
        assert hit == (not terrain)


@pytest.mark.parametrize("method", ["sztaki", "cmo_hmm"])
def test_no_target_no_declared_detection_in_clear_sky(method):
    rng = np.random.default_rng(2)
    det = make_detector(method)
    for k in range(6):
        res = det.detect(_frame(rng, None, terrain=False), FrameContext(frame=k, K=K, R_cam_from_world=R_LEVEL))
        assert not res.declared, res.declared


def test_interface_validates_and_fails_as_values():
    det = make_detector("sztaki")
    with pytest.raises(ValueError, match="image"):
        det.detect(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="unknown keys"):
        make_detector("cmo_hmm", speed=3)
    with pytest.raises(ValueError, match="method"):
        make_detector("yolo")
    with pytest.raises(ValueError, match="speed_px"):
        make_detector("cmo_hmm", speed_px=0)
    with pytest.raises(TypeError, match="context"):
        det.detect(np.zeros((32, 32)), context={"frame": 1})
    rng = np.random.default_rng(3)
    first = det.detect(_frame(rng, (100, 50)), FrameContext(frame=0))
    assert first.ok and first.reason == "warming_up"   # terrain needs a previous frame
    # a singular intrinsic matrix is a value with a reason, not a crash
    det2 = make_detector("cmo_hmm")
    det2.detect(_frame(rng), FrameContext(frame=0, K=K, R_cam_from_world=R_LEVEL))
    bad = det2.detect(_frame(rng), FrameContext(frame=1, K=np.zeros((3, 3)), R_cam_from_world=R_LEVEL))
    assert not bad.ok and bad.reason.startswith("degenerate_geometry")


def test_cmo_keeps_small_blobs_and_removes_lines():
    img = np.full((64, 64), 100, np.uint8)
    img[20:23, 20:23] = 160        # 3x3 bright blob
    img[40, 5:60] = 160            # long line
    img[50:52, 30:34] = 40         # dark blob
    c = cmo_filter(img, (5, 11))
    assert c[21, 21] == 60 and c[50, 31] == 60
    assert c[40, 30] == 0


def test_transition_kernels():
    ks = transition_kernels(2, 0.4)
    assert len(ks) == 4
    for k in ks:
        assert k.shape == (5, 5) and k.sum() == pytest.approx(1.0) and k[2, 2] == pytest.approx(0.4)
    # the four quadrants together reach every offset of the disc
    reach = sum((k > 0).astype(int) for k in ks)
    assert reach[0, 0] == 0 and reach[2, 0] >= 1 and reach[0, 2] >= 1 and reach[4, 4] == 0


def test_ego_motion_compensation_keeps_the_track_while_the_camera_turns():
    """The camera yaws 0.02 rad per frame (6 px at fx 300, beyond speed_px = 2): a constant-bearing target
    and the scene move across the image. Compensated, the bank keeps the target; uncompensated it cannot."""
    rng = np.random.default_rng(4)
    out = {}
    for comp in (True, False):
        det = make_detector("cmo_hmm", compensate=comp)
        res = None
        for k in range(8):
            yaw = 0.02 * k
            c, s = np.cos(yaw), np.sin(yaw)
            R_yaw = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])   # world_from_body yaw
            R = R_LEVEL @ R_yaw.T
            # a fixed world direction (north, 0.25 rad up) projects here
            d = R @ np.array([1.0, 0.0, -0.25])
            uv = (K @ d)[:2] / (K @ d)[2]
            res = det.detect(_frame(rng, uv, terrain=False), FrameContext(frame=k, K=K, R_cam_from_world=R))
        near = [c for c in res.candidates if abs(c.u - uv[0]) < 5 and abs(c.v - uv[1]) < 5]
        out[comp] = near[0].score if near else 0.0
    assert out[True] >= 0.5 > out[False] + 0.2, out


def test_horizon_line_and_rotation_homography():
    line = horizon_line(K, R_LEVEL)
    # level camera: the horizon is the row through cy; above it is up
    assert line[0] == pytest.approx(0, abs=1e-12)
    assert -line[2] / line[1] == pytest.approx((H - 1) / 2)
    assert list(horizon_side([[10, 10], [10, (H - 1) / 2], [10, 200]], line, 2.0)) == [1, 0, -1]
    assert np.allclose(rotation_homography(K, np.eye(3)), np.eye(3))
    assert np.all(np.isnan(horizon_line(K, np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]))))  # looking down


def test_extended_iou():
    assert extended_iou((0, 0, 10, 10), (0, 0, 10, 10)) == pytest.approx(1.0)
    # small boxes are grown to 100 px^2 about their centres: a 2x2 and a 4x4 at the same centre match
    assert extended_iou((4, 4, 2, 2), (3, 3, 4, 4)) == pytest.approx(1.0)
    assert extended_iou((0, 0, 10, 10), (30, 30, 10, 10)) == 0.0
    assert extended_iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(50 / 150)


def test_a_near_aircraft_matches_by_its_span_estimate_not_its_core():
    """A near aircraft (46 x 11 px box) declared by a 9 px core: the core square's extended IoU is under 0.2
    (ignored, a miss); with the detector's span estimate (46 px) as the box's width it matches. A span estimate
    smaller than the core, or none, leaves the square; a candidate far away stays a false positive."""
    from evaluation.detection.metrics import classify_candidates

    truth = pd.DataFrame({"frame": [0], "visible": [True], "left": [936.0], "top": [290.0], "width": [46.0],
                          "height": [11.0]})
    det = pd.DataFrame({"frame": 0, "candidate_id": [0, 1, 2, 3], "u": [959.0, 959.0, 959.0, 300.0],
                        "v": 296.0, "size_px": 9.0, "score": 5.0, "above_horizon": 1, "detected": 1,
                        "span_px": [46.0, np.nan, 4.0, 46.0]})
    c = classify_candidates(truth, det)
    assert list(c["cls"]) == ["match", "ignore", "ignore", "fp"]
    assert c["eiou"].iloc[0] == pytest.approx(46 * 9 / (46 * 11), rel=1e-9)
    assert (classify_candidates(truth, det.drop(columns="span_px"))["cls"] == ["ignore", "ignore", "ignore", "fp"]).all()


def _truth(n, dt=0.5, r0=2000.0, closing=75.0, visible=True):
    t = np.arange(n) * dt
    return pd.DataFrame({"frame": np.arange(n), "t_s": t, "has_intruder": True, "visible": visible,
                         "left": 100.0, "top": 50.0, "width": 6.0, "height": 2.0, "range_m": r0 - closing * t,
                         "span_px": 6.0, "extent_px": 6.0, "is_above_horizon": 1, "background": "sky",
                         "tcpa_s": r0 / closing - t})


def _dets(frames, u=103.0, v=51.0, score=5.0, detected=1):
    return pd.DataFrame({"frame": frames, "candidate_id": 0, "u": u, "v": v, "size_px": 6.0, "score": score,
                         "above_horizon": 1, "detected": detected})


def test_match_frames_and_encounter_detection_rate():
    truth = _truth(20)                               # 2 Hz, 2000 m closing at 75 m/s
    hits = list(range(3, 11))                        # frames 3..10 = 3.5 s
    det = pd.concat([_dets(hits), _dets([15], u=300.0, v=200.0)], ignore_index=True)
    fr = match_frames(truth, det)
    assert fr["matched"].sum() == len(hits) and fr["n_fp"].sum() == 1 and fr.loc[15, "n_fp"] == 1
    assert fr.loc[15, "n_fp_above"] == 1 and fr["n_fp_below"].sum() == 0
    below = pd.concat([det, _dets([16], u=300.0, v=200.0).assign(above_horizon=-1)], ignore_index=True)
    fb = match_frames(truth, below)
    assert fb.loc[16, "n_fp_below"] == 1 and fb["n_fp_above"].sum() == 1 and fb["n_fp"].sum() == 2
    s = encounter_summary(fr)
    assert s["detected"] and s["first_detection_range_m"] == pytest.approx(2000 - 75 * 1.5)
    assert s["first_detection_tcpa_s"] == pytest.approx(2000 / 75 - 1.5)
    # 2.5 s of track is not enough; one missed frame inside a track is tolerated, two are not
    assert not encounter_summary(match_frames(truth, _dets(range(3, 9))))["detected"]
    gap1 = [3, 4, 5, 7, 8, 9, 10]
    assert encounter_summary(match_frames(truth, _dets(gap1)))["detected"]
    gap2 = [3, 4, 5, 8, 9, 10]
    assert not encounter_summary(match_frames(truth, _dets(gap2)))["detected"]
    # the track must happen before the intruder is within 300 m
    close = _truth(20, r0=600.0)
    assert not encounter_summary(match_frames(close, _dets(range(8, 20))), MetricOptions())["detected"]
    # a threshold instead of the declared flags
    weak = _dets(hits, score=1.0, detected=0)
    assert match_frames(truth, weak)["matched"].sum() == 0
    assert match_frames(truth, weak, threshold=0.5)["matched"].sum() == len(hits)


def test_false_alarm_upper_bound():
    assert fa_upper_bound(0, 30000) == pytest.approx(2.9957 / 30000, rel=1e-3)
    assert fa_upper_bound(3, 100) > 3 / 100


def test_signal_to_clutter_ratio():
    rng = np.random.default_rng(3)
    bg = rng.normal(150.0, 10.0, (60, 80))
    mask = np.zeros((60, 80), bool)
    mask[29:31, 30:42] = True                       # a 12 x 2 px wing line
    img = bg.copy()
    img[mask] = 180.0
    # the pixels next to the silhouette (the pixel filter's blend) are not background: brighten them, no effect
    img[27:33, 28:44][~mask[27:33, 28:44]] += 40.0
    c = signal_to_clutter(img, mask)
    assert c["scr_reason"] == "" and c["target_grey"] == pytest.approx(180.0)
    assert c["ring_grey"] == pytest.approx(150.0, abs=2.0) and c["ring_sd_grey"] == pytest.approx(10.0, rel=0.15)
    assert c["scr"] == pytest.approx(3.0, rel=0.15)
    # camouflage: as bright as the texture behind it -> SCR near 0, whatever its size
    img2 = bg.copy()
    img2[mask] = 150.0
    assert signal_to_clutter(img2, mask)["scr"] < 0.3
    # dark targets count by magnitude; a flat background's sigma is floored at 1 grey level
    flat = np.full((60, 80), 200.0)
    flat[mask] = 190.0
    assert signal_to_clutter(flat, mask)["scr"] == pytest.approx(10.0)
    # failures are values with a reason; bad input names the argument
    assert signal_to_clutter(img, np.zeros_like(mask))["scr_reason"] == "empty mask"
    full = signal_to_clutter(img, np.ones_like(mask))
    assert np.isnan(full["scr"]) and "ring" in full["scr_reason"]
    with pytest.raises(ValueError, match="ring_px"):
        signal_to_clutter(img, mask, ring_px=(3, 3))
    with pytest.raises(ValueError, match="gray, mask"):
        signal_to_clutter(img, mask[:10])


def test_pd_by_scr_table_splits_the_goal_populations():
    fr = pd.DataFrame({"visible": True, "span_px": [10.0, 10.0, 10.0, 5.0, 5.0, 3.0, 10.0],
                       "scr": [0.5, 0.7, 3.0, 2.5, 5.0, 5.0, np.nan],
                       "matched": [False, True, True, True, False, True, True],
                       "background": ["terrain"] * 3 + ["sky"] * 3 + ["terrain"],
                       "real_background": ["terrain", "terrain", "terrain", "sky", "sky", "sky", "terrain"]})
    t = pd_by_scr_table(fr).set_index(["population", "bin"])
    assert t.loc[("terrain_span_ge8", "[0.0, 1.0)"), "n"] == 2 and t.loc[("terrain_span_ge8", "[0.0, 1.0)"), "pd"] == 0.5
    assert t.loc[("real:terrain_span_ge8", "[2.0, 4.0)"), "pd"] == 1.0
    # the 3 px sky frame is outside the >= 4 px population; the frame without an SCR is left out
    assert t.loc[("sky_span_ge4", "[4.0, inf)"), "n"] == 1 and t.loc[("sky_span_ge4", "[4.0, inf)"), "pd"] == 0.0
    assert t.xs("terrain_span_ge8")["n"].sum() == 3
    with pytest.raises(ValueError, match="scr"):
        pd_by_scr_table(fr.drop(columns=["scr"]))


def test_estimated_attitudes_refuse_underdetermined_and_implausible_pairs(monkeypatch):
    """A pair with too few matches, or whose rotation reads faster than a small aircraft turns, keeps the previous
    rotation and says why (the five-point solve on 8 sky matches once read 123 deg of a straight flight)."""
    from types import SimpleNamespace

    from evaluation.detection import egomotion
    from evaluation.rotation import images, solvers
    from vsaa.conventions import rot_z

    frames = np.arange(5)
    ds = SimpleNamespace(groundtruth=pd.DataFrame({"frame": frames, "t_s": 0.25 * frames}),
                         K=np.eye(3), read_frame=lambda f: np.zeros((8, 8, 3), np.uint8),
                         cam_from_world=lambda f: SimpleNamespace(R=np.eye(3)))
    n_matches = {1: 40, 2: 12, 3: 40, 4: 40}            # pair k: frames k-1 -> k
    step_deg = {1: 2.0, 3: 40.0, 4: 3.0}                # 40 deg in 0.25 s: 160 deg/s
    count = iter(range(100))
    monkeypatch.setattr(images, "detect", lambda gray, mo: next(count))   # a frame's features: its index
    monkeypatch.setattr(images, "match_features",
                        lambda a, b, mo: (np.full((n_matches[b], 2), float(b)), np.zeros((n_matches[b], 2))))
    monkeypatch.setattr(solvers, "solve", lambda name, uv1, uv2, K: SimpleNamespace(
        ok=True, reason="", R_cam2_from_cam1=rot_z(np.radians(step_deg[int(uv1[0, 0])]))))
    R, reasons, unrefined = egomotion.estimated_attitudes(ds, frames, translation="none")
    assert reasons[0] == "" and reasons[1] == "12 matches (< 20)" and reasons[3] == ""
    assert reasons[2].startswith("implausible rotation: 40.0 deg in 0.25 s")
    assert unrefined == [""] * 4                        # nothing to refine with: nothing declined
    yaw = [np.degrees(np.arctan2(r[1, 0], r[0, 0])) for r in R]
    np.testing.assert_allclose(np.abs(yaw), [0, 2, 2, 2, 5], atol=1e-9)   # the refused pairs add nothing
    # a hover (the navigation's centres do not move): the refinement declines, the solver's rotation is taken,
    # and the pair says so instead of passing for a refined one
    ds.cam_from_world = lambda f: SimpleNamespace(R=np.eye(3), centre=np.zeros(3))
    count = iter(range(100))
    R2, reasons2, unrefined2 = egomotion.estimated_attitudes(ds, frames)
    assert reasons2 == reasons
    assert [bool(u) for u in unrefined2] == [True, False, False, True]   # the two estimated pairs
    assert all("baseline under 1 cm" in u for u in unrefined2 if u)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    with monkeypatch.context() as m:
        m.setattr(egomotion, "estimated_attitudes", lambda d, f: (R2, reasons2, unrefined2))
        _, note = egomotion.attitudes(ds, frames, "estimated")
    assert "2/4 pairs kept the previous rotation" in note and "2 took the solver's unrefined rotation" in note
    with pytest.raises(ValueError, match="min_matches"):
        egomotion.estimated_attitudes(ds, frames, min_matches=5)
    with pytest.raises(ValueError, match="max_rate_dps"):
        egomotion.estimated_attitudes(ds, frames, max_rate_dps=0)
    with pytest.raises(ValueError, match="translation"):
        egomotion.estimated_attitudes(ds, frames, translation="gps")


def test_rotation_given_translation_pins_what_the_five_point_solver_confuses():
    """Forward flight over a ground plane: a 0.3 deg yaw and a sideways look are hard to tell apart from the
    matches alone; with both camera centres known (navigation) the rotation is recovered to ~0.01 deg."""
    from evaluation.detection.egomotion import rotation_given_translation
    from vsaa.camera import preset
    from vsaa.conventions import BODY_FROM_CAM_FORWARD, rot_z, world_from_body_rotation

    cam = preset("wvga_70")
    K = cam.K
    rng = np.random.default_rng(4)
    R1 = (world_from_body_rotation(0.0, np.radians(-8.0), 0.0) @ BODY_FROM_CAM_FORWARD).T
    R2 = (world_from_body_rotation(0.0, np.radians(-8.0), np.radians(0.3)) @ BODY_FROM_CAM_FORWARD).T
    C1, C2 = np.array([0.0, 0.0, -250.0]), np.array([20.0, 0.5, -250.2])
    X = np.c_[rng.uniform(400, 3000, 400), rng.uniform(-1500, 1500, 400), np.zeros(400)]   # the ground (NED)

    def project(R, C):
        Xc = (X - C) @ R.T
        uv = Xc @ K.T
        return uv[:, :2] / uv[:, 2:], Xc[:, 2] > 0

    uv1, f1 = project(R1, C1)
    uv2, f2 = project(R2, C2)
    keep = f1 & f2 & (uv1[:, 0] > 0) & (uv1[:, 0] < 752) & (uv1[:, 1] > 0) & (uv1[:, 1] < 480)
    uv1 = uv1[keep] + rng.normal(0, 0.3, (keep.sum(), 2))
    uv2 = uv2[keep] + rng.normal(0, 0.3, (keep.sum(), 2))
    assert keep.sum() > 100

    def err_deg(a, b):
        return float(np.degrees(np.arccos(np.clip((np.trace(a @ b.T) - 1) / 2, -1, 1))))

    for start in (R1, rot_z(np.radians(1.0)) @ R2):      # no rotation assumed; 1 deg off the other way
        R, why = rotation_given_translation(uv1, uv2, K, R1, start, C1, C2)
        assert why == "" and err_deg(R, R2) < 0.02, err_deg(R, R2)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)   # a rotation, whatever the start's drift
    # a start off SO(3) (a chain of products drifts) comes back a rotation
    R, why = rotation_given_translation(uv1, uv2, K, R1, 1.01 * R2, C1, C2)
    assert why == "" and abs(np.linalg.det(R) - 1) < 1e-12 and err_deg(R, R2) < 0.05
    # no baseline, too few matches: the start comes back with the reason
    R, why = rotation_given_translation(uv1, uv2, K, R1, R1, C1, C1)
    assert R is not None and np.allclose(R, R1) and "baseline" in why
    R, why = rotation_given_translation(uv1[:3], uv2[:3], K, R1, R1, C1, C2)
    assert np.allclose(R, R1) and "3 matches" in why
    with pytest.raises(ValueError, match="uv1_px, uv2_px"):
        rotation_given_translation(uv1, uv2[:-1], K, R1, R1, C1, C2)


def test_largest_score_over_threshold_per_side_of_the_horizon_line():
    from evaluation.detection.metrics import largest_score_over_threshold

    det = pd.DataFrame({"score": [2.0, 9.0, 3.0], "above_horizon": [1, -1, 0]})
    assert largest_score_over_threshold(det, {"above": 4.0, "below": 10.0}) == pytest.approx(0.9)   # 9 / 10
    assert largest_score_over_threshold(det, {"above": 1.0, "below": 10.0}) == pytest.approx(2.0)   # 2 / 1
    assert largest_score_over_threshold(det, 3.0) == pytest.approx(3.0)
    assert np.isnan(largest_score_over_threshold(det, None))
    assert np.isnan(largest_score_over_threshold(det.iloc[:0], 3.0))
    assert np.isnan(largest_score_over_threshold(det, {"above": 0.0, "below": -1.0}))


def test_false_alarm_candidates_one_per_place_and_frame_strongest_first(tmp_path):
    from evaluation.detection.gallery import false_alarm_candidates, false_alarm_gallery

    a = pd.DataFrame({"frame": [0, 0, 0, 1], "u": [10.0, 15.0, 40.0, 10.0], "v": [10.0, 12.0, 10.0, 10.0],
                      "score": [8.0, 9.0, 2.0, 1.0], "above_horizon": [1, 1, -1, 1], "size_px": [3.0] * 4})
    b = pd.DataFrame({"frame": [5], "u": [1.0], "v": [1.0], "score": [30.0], "above_horizon": [-1], "size_px": [2.0]})
    top = false_alarm_candidates({"a": a, "b": b}, {"above": 10.0, "below": 20.0})
    # 9/10 and 8/10 on frame 0 are one place (5.4 px apart): the stronger kept; the same place on frame 1 is its own
    assert list(zip(top["scenario"], top["frame"], top["ratio"].round(3))) == [
        ("b", 5, 1.5), ("a", 0, 0.9), ("a", 0, 0.1), ("a", 1, 0.1)]
    assert len(false_alarm_candidates({"a": a}, 10.0, k=2)) == 2
    assert list(false_alarm_candidates({"a": a, "b": b}, {"above": 10.0, "below": 20.0}, per_scenario=1)["scenario"]) \
        == ["b", "a"]
    assert false_alarm_candidates({"a": a.iloc[:0]}, 10.0).empty
    with pytest.raises(ValueError, match="k: 0 is not allowed"):
        false_alarm_candidates({"a": a}, 10.0, k=0)
    img = np.zeros((20, 50, 3), np.uint8)
    png = false_alarm_gallery(top, lambda s, f: img, tmp_path / "g.png", crop_px=16)
    assert png.is_file() and false_alarm_gallery(top.iloc[:0], lambda s, f: img, tmp_path / "h.png") is None
