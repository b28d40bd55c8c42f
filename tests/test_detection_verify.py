"""Ground-stabilised differencing, M-of-N confirmation with the clear-sky check, and the detection cache's
code version (issue 13, terrain and false alarms)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from evaluation.detection import FrameContext, make_detector
from evaluation.detection.base import Candidate, Detector, horizon_line, rotation_homography
from evaluation.detection.confirm import ConfirmedDetector, ConfirmOptions
from evaluation.detection.stabilised import StabilisedDetector, StabilisedOptions, ground_homography

FIXTURES = Path(__file__).parent / "fixtures"
H, W = 240, 320
K = np.array([[300.0, 0, (W - 1) / 2], [0, 300.0, (H - 1) / 2], [0, 0, 1]])
R_LEVEL = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])  # looking north, level


def _cam(R_world_to_cam, centre_ned):
    R = np.asarray(R_world_to_cam, float)
    return R, -R @ np.asarray(centre_ned, float)


def _project(R, t, X):
    x = (K @ (X @ R.T + t).T).T
    return x[:, :2] / x[:, 2:3]


def test_ground_homography_maps_ground_points_and_not_points_above_it():
    rng = np.random.default_rng(0)
    tilt = np.deg2rad(20.0)  # looking 20 deg down
    Rx = np.array([[1, 0, 0], [0, np.cos(tilt), np.sin(tilt)], [0, -np.sin(tilt), np.cos(tilt)]])
    R1, t1 = _cam(Rx @ R_LEVEL, [0.0, 0.0, -200.0])
    yaw = np.deg2rad(2.0)
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    R2, t2 = _cam(Rx @ R_LEVEL @ Rz.T, [12.0, 3.0, -201.0])
    G = np.c_[rng.uniform(300, 900, 50), rng.uniform(-200, 200, 50), np.full(50, 15.0)]  # ground at d = 15 m
    Hm = ground_homography(K, R1, t1, R2, t2, ground_down_m=15.0)
    p1, p2 = _project(R1, t1, G), _project(R2, t2, G)
    q = np.c_[p1, np.ones(len(p1))] @ Hm.T
    assert np.allclose(q[:, :2] / q[:, 2:3], p2, atol=1e-6)
    # an aircraft 190 m above that ground (at the own altitude) is not on the plane: it moves against it
    A = G.copy()
    A[:, 2] = -175.0
    a1, a2 = _project(R1, t1, A), _project(R2, t2, A)
    qa = np.c_[a1, np.ones(len(a1))] @ Hm.T
    assert np.median(np.linalg.norm(qa[:, :2] / qa[:, 2:3] - a2, axis=1)) > 1.0
    # the rotation alone misses the ground's motion (the translation's parallax)
    Hr = rotation_homography(K, R2 @ R1.T)
    qr = np.c_[p1, np.ones(len(p1))] @ Hr.T
    assert np.median(np.linalg.norm(qr[:, :2] / qr[:, 2:3] - p2, axis=1)) > 1.0
    # degenerate: the camera on the plane has no ground homography (a value, not a crash)
    assert ground_homography(K, R1, _cam(R1, [0, 0, 15.0])[1], R2, t2, ground_down_m=15.0) is None


def test_ground_warp_registers_real_terrain_better_than_the_rotation():
    """The FlightGear flyover fixture (Oahu from 150 m, frames 0.5 s apart): below the horizon the frame
    warped by the ground homography differs less from the next one than the derotated frame does."""
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "flyover")
    c0, c1 = ds.cam_from_world(int(ds.frames[0])), ds.cam_from_world(int(ds.frames[1]))
    g0 = cv2.cvtColor(ds.read_frame(int(ds.frames[0])), cv2.COLOR_RGB2GRAY).astype(np.float32)
    g1 = cv2.cvtColor(ds.read_frame(int(ds.frames[1])), cv2.COLOR_RGB2GRAY).astype(np.float32)
    Hh, Ww = g1.shape
    line = horizon_line(ds.K, c1.R)
    vv, uu = np.mgrid[0:Hh, 0:Ww]
    below = (uu * line[0] + vv * line[1] + line[2]) < -40
    errs = {}
    for name, Hm in (("ground", ground_homography(ds.K, c0.R, c0.t, c1.R, c1.t)),
                     ("rotation", rotation_homography(ds.K, c1.R @ c0.R.T))):
        w = cv2.warpPerspective(g0, Hm, (Ww, Hh), flags=cv2.INTER_LINEAR, borderValue=-1)
        ok = below & (w >= 0)
        ok[:40], ok[-40:], ok[:, :40], ok[:, -40:] = False, False, False, False
        errs[name] = float(np.median(np.abs(w[ok] - g1[ok])))
    assert errs["ground"] < 0.85 * errs["rotation"], errs


def _sky(rng, blobs=(), skyline_row=None):
    img = 180.0 + rng.normal(0, 1.0, (H, W))
    if skyline_row is not None:
        img[skyline_row:] = 90.0 + rng.uniform(-30, 30, (H - skyline_row, W))
    for u, v in blobs:
        img[v:v + 2, u - 3:u + 3] -= 30.0
    return np.clip(img, 0, 255).astype(np.uint8)


class _Scripted(Detector):
    """A stand-in base detector that returns the candidates it is given, frame by frame."""

    name = "scripted"

    def __init__(self, script):
        self.script, self.k = script, 0

        class _O:
            declare_score = 5.0
        self.options = _O()

    def reset(self):
        self.k = 0

    def _detect(self, gray, ctx):
        out = [Candidate(u, v, 6.0, s) for u, v, s in self.script[self.k]]
        self.k += 1
        return "ok", out


def test_confirmation_keeps_the_persistent_candidate_and_drops_flicker():
    rng = np.random.default_rng(4)
    det = ConfirmedDetector(ConfirmOptions(ring_mad_max=None))
    # the target at (100, 60) every frame (moving 1 px a frame), flicker at a new place every frame
    script = [[(100 + k, 60, 9.0), (rng.uniform(20, 300), rng.uniform(10, 100), 20.0)] for k in range(6)]
    det.base = _Scripted(script)
    det.reset()
    for k in range(6):
        res = det.detect(_sky(rng), FrameContext(frame=k, K=K, R_cam_from_world=R_LEVEL))
    best = res.candidates[0]
    assert (best.u, best.v) == (105, 60) and best.score == pytest.approx(9.0) and best.detected
    flicker = [c for c in res.candidates if c.u != 105]
    assert flicker and all(c.score == 0.0 and not c.detected for c in flicker)
    # never above the candidate's own score; warming up (fewer than min_hits frames): nothing confirmed
    det.base = _Scripted([[(100, 60, 9.0)], [(100, 60, 3.0)], [(100, 60, 9.0)]])
    det.reset()
    scores = [det.detect(_sky(rng), FrameContext(frame=k)).candidates[0].score for k in range(3)]
    assert scores[:2] == [0.0, 0.0] and scores[2] == pytest.approx(3.0)


def test_confirmation_follows_a_turning_camera():
    """The target stays fixed in the world; the camera yaws 1 deg a frame, so the target moves ~5 px a frame
    in the image: derotated, the gate still holds it."""
    rng = np.random.default_rng(5)
    # the stationary gate only: a constant image motion would also be followed by the constant-velocity
    # hypotheses, which is not what this test is about
    det = ConfirmedDetector(ConfirmOptions(ring_mad_max=None, gate_px=2.0, gate_px_per_frame=0.5,
                                           gate_size_factor=0.0, acquire_span_factor=None))
    X = np.array([1000.0, 50.0, -20.0])  # NED
    script, Rs = [], []
    for k in range(5):
        yaw = np.deg2rad(1.0 * k)
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        R = R_LEVEL @ Rz.T
        x = K @ (R @ X)
        script.append([(x[0] / x[2], x[1] / x[2], 9.0)])
        Rs.append(R)
    det.base = _Scripted(script)
    det.reset()
    for k in range(5):
        turned = det.detect(_sky(rng), FrameContext(frame=k, K=K, R_cam_from_world=Rs[k]))
    assert turned.candidates[0].score == pytest.approx(9.0)
    det.reset()
    for k in range(5):  # no attitude: no derotation, the gate loses it
        blind = det.detect(_sky(rng), FrameContext(frame=k))
    assert blind.candidates[0].score == 0.0


def test_clear_sky_check_penalises_the_skyline_not_the_sky():
    rng = np.random.default_rng(6)
    det = ConfirmedDetector(ConfirmOptions(window_frames=1, min_hits=1))
    img = _sky(rng, skyline_row=100)  # a ridge above the horizon line (row 119.5)
    spread = det.ring_spread(img.astype(np.float32), np.array([[80.0, 60.0], [200.0, 96.0]]))
    assert spread[0] < 2.0 and spread[1] > 10.0
    det.base = _Scripted([[(80.0, 60.0, 9.0), (200.0, 96.0, 9.0)]])
    det.reset()
    res = det.detect(img, FrameContext(frame=0, K=K, R_cam_from_world=R_LEVEL))
    by_v = {c.v: c for c in res.candidates}
    assert by_v[60.0].score == pytest.approx(9.0) and by_v[60.0].detected
    assert by_v[96.0].score < 0.5 and not by_v[96.0].detected


def test_confirmed_and_stabilised_methods_in_the_registry():
    det = make_detector("sztaki_confirmed", min_hits=2)
    assert isinstance(det, ConfirmedDetector) and det.options.base == "sztaki" and det.name == "sztaki_confirmed"
    assert make_detector("stabilised_confirmed").options.base == "stabilised"
    with pytest.raises(ValueError, match="unknown keys"):
        make_detector("sztaki_confirmed", hits=2)
    with pytest.raises(ValueError, match="min_hits"):
        ConfirmOptions(window_frames=3, min_hits=4)
    with pytest.raises(ValueError, match="base"):
        ConfirmOptions(base="sztaki_confirmed")
    with pytest.raises(ValueError, match="ring_px"):
        ConfirmOptions(ring_px=(12.0, 6.0))
    with pytest.raises(ValueError, match="lag_frames"):
        StabilisedOptions(lag_frames=0)
    with pytest.raises(TypeError, match="options"):
        StabilisedDetector(ConfirmOptions())


def test_stabilised_detector_sees_a_blob_moving_against_static_terrain():
    """Terrain static (camera still), a dark 2x6 px blob over the terrain moving 2 px a frame: the change
    below the horizon is at the blob, and the HMM bank declares it after a few frames; the CMO-only bank
    (the clutter normalisation of the terrain's texture) does not."""
    rng = np.random.default_rng(7)
    tex = np.repeat(np.repeat(np.random.default_rng(99).uniform(-40, 40, (H // 4 + 1, W // 4 + 1)), 4, 0), 4, 1)[:H, :W]
    det = make_detector("stabilised", lag_frames=1)
    cmo = make_detector("cmo_hmm")
    R = R_LEVEL
    for k in range(8):
        img = 120.0 + tex + rng.normal(0, 2.0, (H, W))
        u, v = 120 + 2 * k, 190
        img[v:v + 2, u - 3:u + 3] -= 60.0
        img = np.clip(img, 0, 255).astype(np.uint8)
        # a still camera 200 m above the ground plane: the ground homography is the identity
        ctx = FrameContext(frame=k, K=K, R_cam_from_world=R, t_cam_from_world=-R @ np.array([0.0, 0.0, -200.0]))
        res, res_cmo = det.detect(img, ctx), cmo.detect(img, ctx)
    assert res.ok
    best = res.declared[0]
    assert abs(best.u - (120 + 14)) <= 4 and abs(best.v - 190.5) <= 3 and best.above_horizon == -1
    assert not any(abs(c.u - 134) <= 4 and abs(c.v - 190.5) <= 3 for c in res_cmo.declared)


def test_detection_cache_is_keyed_to_the_code_version(tmp_path):
    from evaluation.detection.benchmark import detect_task
    from evaluation.detection.io import code_version

    v = code_version()
    assert len(v) == 16 and v == code_version()
    out = tmp_path / "baseline.csv"
    task = ("baseline", {}, "groundtruth", str(FIXTURES / "encounter"), str(out))
    detect_task(task)
    side = out.with_suffix(".json")
    info = json.loads(side.read_text())
    assert info["code_version"] == v
    stamp = side.stat().st_mtime_ns
    detect_task(task)
    assert side.stat().st_mtime_ns == stamp            # same code, options, dataset: reused
    info["code_version"] = "0" * 16                    # detections of another code version: redone
    side.write_text(json.dumps(info))
    detect_task(task)
    assert json.loads(side.read_text())["code_version"] == v
