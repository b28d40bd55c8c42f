"""terrain_change: the whitened change against a multi-frame ground-stabilised background (issue 13)."""

from pathlib import Path

import cv2
import numpy as np
import pytest
from random_homography import near_identity_homography

from evaluation.detection.base import FrameContext, horizon_line
from evaluation.detection.registry import make_detector
from evaluation.detection.stabilised import ground_homography
from evaluation.detection.terrain_change import (
    TerrainChangeDetector,
    TerrainChangeOptions,
    covers_whole_output,
    median_var,
    terrain_change_z,
    terrain_change_z_reference,
)

FIXTURES = Path(__file__).parent / "fixtures"


def _camera(pitch_down_deg, north_m, down_m=-300.0):
    """R, t of a camera looking north, pitched down, at (north_m, 0, down_m) NED."""
    th = np.radians(pitch_down_deg)
    z = np.array([np.cos(th), 0.0, np.sin(th)])
    x = np.array([0.0, 1.0, 0.0])
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ np.array([north_m, 0.0, down_m])


def _sequence(n=10, target=True, seed=3, noise=12.0, W=320, H=240, pitch_deg=12.0):
    """A textured level ground seen from 300 m while flying north at 40 m/s (4 Hz): each frame is the
    first frame's ground warped by the ground-plane homography, with its own render-like noise; a
    bright 9x2 px bar (the intruder, +50 grey) moves 2 px down a frame against the ground."""
    rng = np.random.default_rng(seed)
    K = np.array([[300.0, 0, W / 2 - 0.5], [0, 300.0, H / 2 - 0.5], [0, 0, 1]])
    tex = cv2.GaussianBlur(rng.normal(0, 1, (H * 2, W * 2)).astype(np.float32), (0, 0), 1.2)
    tex = cv2.resize(tex, (W, H), interpolation=cv2.INTER_AREA)
    tex = (120 + 35 * tex / tex.std()).astype(np.float32)
    R0, t0 = _camera(pitch_deg, 0.0)
    frames, ctxs, truth = [], [], []
    for k in range(n):
        R, t = _camera(pitch_deg, 10.0 * k)
        Hm = ground_homography(K, R0, t0, R, t, 0.0)
        g = cv2.warpPerspective(tex, Hm, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        line = horizon_line(K, R)
        vv, uu = np.mgrid[0:H, 0:W]
        g[(line[0] * uu + line[1] * vv + line[2]) > -2] = 190.0          # sky above the horizon
        g = g + rng.normal(0, noise, g.shape).astype(np.float32)
        uv = (180.0, 120.0 + 2.0 * k)
        if target:
            u0, v0 = int(uv[0]) - 4, int(uv[1])
            g[v0:v0 + 2, u0:u0 + 9] += 50.0
        frames.append(np.clip(g, 0, 255).astype(np.uint8))
        ctxs.append(FrameContext(frame=k, t_s=0.25 * k, K=K, R_cam_from_world=R, t_cam_from_world=t))
        truth.append(uv)
    return frames, ctxs, truth


def test_median_var_is_numpys_median_and_variance():
    a = (np.random.default_rng(0).random((5, 37, 53)) * 255).astype(np.float32)
    for n in (1, 4, 5):
        med, var = median_var(a[:n])
        np.testing.assert_array_equal(med, np.median(a[:n], axis=0).astype(np.float32))
        np.testing.assert_allclose(var, a[:n].var(axis=0), rtol=1e-4, atol=1e-3)
    with pytest.raises(ValueError, match="old"):
        median_var(a[0])
    # N = 5 runs a sorting network: the same bits as the general insertion-sort kernel, ties included
    from evaluation.detection.terrain_change import _median_var

    b = np.round(a / 16).astype(np.float32)  # many ties
    for x in (a, b):
        m1, v1 = median_var(x)
        m2, v2 = np.empty_like(m1), np.empty_like(v1)
        _median_var(np.ascontiguousarray(x), m2, v2)
        np.testing.assert_array_equal(m1, m2)
        np.testing.assert_array_equal(v1, v2)


@pytest.mark.parametrize("shape", [(60, 97), (40, 20)])
def test_compiled_change_z_is_the_numpy_reference(shape):
    """Bit for bit the whole-frame NumPy expressions (terrain_change_z_reference): default options, each
    stage off, one old frame (no spread), one core, and a frame narrower than twice the flank distance."""
    rng = np.random.default_rng(shape[1])
    H, W = shape
    gray = np.round(rng.uniform(0, 255, shape)).astype(np.float32)
    old = (gray[None] + rng.normal(0, 15, (5, H, W))).astype(np.float32)
    valid = np.zeros(shape, bool)
    valid[8:, 3:W - 2] = True
    valid &= rng.random(shape) > 0.05
    for o in (TerrainChangeOptions(), TerrainChangeOptions(flank_k=0.0, clip_sigma=0.0),
              TerrainChangeOptions(spread_k=0.0, tolerance_px=0), TerrainChangeOptions(cores=((1, 3),), flank_gap_px=30)):
        for n in (5, 1):
            want = terrain_change_z_reference(gray, old[:n], valid, o)
            got = terrain_change_z(gray, old[:n], valid, o)
            np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    np.testing.assert_array_equal(terrain_change_z(gray, old, np.zeros(shape, bool), TerrainChangeOptions()), 0)


def test_finds_the_target_against_moving_textured_ground_and_nothing_else():
    frames, ctxs, truth = _sequence(target=True)
    det = make_detector("terrain_change")
    assert isinstance(det, TerrainChangeDetector)
    res = det.detect_sequence(frames, ctxs)
    assert [r.reason for r in res[:3]] == ["warming_up"] * 3
    hits = 0
    for r, (u, v) in zip(res[6:], truth[6:]):   # lags 2-6: all five old frames from frame 6 on
        below = [c for c in r.declared if c.above_horizon != 1]
        assert all(np.hypot(c.u - u, c.v - v) < 6 for c in below), (r.frame, below)
        hits += any(np.hypot(c.u - u, c.v - v) < 6 for c in below)
    assert hits == len(res) - 6
    # the ground-plane warp is what makes it work: the same frames derotated only (no translation, the
    # ground streams towards the camera) give no declared target
    det.reset()
    res_rot = det.detect_sequence(frames, [FrameContext(c.frame, c.t_s, c.K, c.R_cam_from_world, None) for c in ctxs])
    assert sum(any(np.hypot(c.u - u, c.v - v) < 6 for c in r.declared) for r, (u, v) in zip(res_rot[6:], truth[6:])) \
        < hits


def test_no_declared_candidate_without_a_target():
    frames, ctxs, _ = _sequence(target=False, seed=5)
    res = make_detector("terrain_change").detect_sequence(frames, ctxs)
    assert all(r.ok for r in res)
    assert not [c for r in res for c in r.declared if c.above_horizon != 1]


def test_misregistration_tolerance_suppresses_shifted_features_not_a_new_one():
    rng = np.random.default_rng(1)
    H, W = 120, 160
    scene = np.full((H, W), 120.0, np.float32)
    for v, u in [(30, 30), (30, 80), (60, 50), (90, 110), (60, 110)]:   # bright roofs, 4x15 px
        scene[v:v + 4, u:u + 15] += 60.0
    cur = scene.copy()
    cur[80:82, 40:49] += 60.0                                         # a new bright object (the intruder)
    cur += rng.normal(0, 4, scene.shape).astype(np.float32)
    # old frames: the roofs misregistered by two pixels (what relief off the plane does), own noise each
    olds = np.stack([np.roll(scene, 2, axis=0) + rng.normal(0, 4, scene.shape).astype(np.float32) for _ in range(5)])
    valid = np.zeros((H, W), bool)
    valid[15:-15, 15:-15] = True
    z_tol = terrain_change_z(cur, olds, valid, TerrainChangeOptions(tolerance_px=2))
    z_none = terrain_change_z(cur, olds, valid, TerrainChangeOptions(tolerance_px=0))
    roofs = np.zeros((H, W), bool)
    for v, u in [(30, 30), (30, 80), (60, 50), (90, 110), (60, 110)]:
        roofs[v - 3:v + 7, u - 3:u + 18] = True
    declare = TerrainChangeOptions().declare_z
    assert z_none[roofs].max() > declare          # the two-pixel misregistration passes as a change ...
    assert z_tol[roofs].max() < declare           # ... but not within the tolerance
    assert z_tol[78:84, 38:51].max() > declare    # while the new object stays
    assert not z_tol[~valid].any()


def test_compactness_rejects_a_changed_line_keeps_a_compact_change():
    rng = np.random.default_rng(2)
    H, W = 120, 200
    scene = np.full((H, W), 120.0, np.float32)
    olds = np.stack([scene + rng.normal(0, 4, scene.shape).astype(np.float32) for _ in range(5)])
    cur = scene + rng.normal(0, 4, scene.shape).astype(np.float32)
    cur[40:42, 30:170] += 60.0        # a thin line lit up along its whole length (an aliased runway marking)
    cur[85:87, 96:105] += 60.0        # a compact new object, 9x2 px
    valid = np.zeros((H, W), bool)
    valid[15:-15, 15:-15] = True
    declare = TerrainChangeOptions().declare_z
    z = terrain_change_z(cur, olds, valid, TerrainChangeOptions())
    z_off = terrain_change_z(cur, olds, valid, TerrainChangeOptions(flank_k=0.0))
    assert z_off[36:46, 20:180].max() > declare          # without the flank test the line is a change
    assert z[36:46, 20:180].max() < declare
    assert z[82:90, 90:110].max() > declare


def test_options_are_validated_and_no_attitude_is_a_value():
    for bad in ({"lags": (2, 2)}, {"lags": ()}, {"min_lags": 9}, {"tolerance_px": -1}, {"noise_px": 30},
                {"cores": ((0, 3),)}, {"clip_sigma": -1.0}, {"flank_k": -1.0}, {"flank_gap_px": -2}, {"candidate_z": 9.0, "declare_z": 5.0}):
        with pytest.raises(ValueError, match=next(iter(bad)) if "candidate_z" not in bad else "candidate_z"):
            TerrainChangeOptions(**bad)
    with pytest.raises(ValueError, match="unknown keys"):
        make_detector("terrain_change", lag_frames=2)
    with pytest.raises(TypeError):
        TerrainChangeDetector(object())
    frames, _, _ = _sequence(n=4)
    res = make_detector("terrain_change").detect_sequence(frames)   # no attitude: the CMO bank alone
    assert all(r.ok for r in res)


@pytest.mark.skipif(not (FIXTURES / "flyover" / "metadata.json").is_file(), reason="flyover fixture missing")
def test_real_flightgear_flyover_gives_no_declared_terrain_candidate():
    from evaluation.detection.io import detect_dataset
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "flyover")
    # four frames 0.5 s apart: the background is the median of the three before the last frame
    table, info = detect_dataset(ds, "terrain_change", options={"lags": (1, 2, 3)}, progress=False)
    assert info["status"][-1] == "ok" and info["status"][0] == "warming_up"
    below = table[(table["above_horizon"] != 1) & (table["frame"] == ds.frames[-1])]
    assert len(below) > 0                         # the change is scored there (candidates from 4 sigma)
    assert not below["detected"].any()


def _full_frame_change_z(det, gray, ctx):
    """The change of ``change_z`` computed over the whole frame, as before the band crop (the reference)."""
    o = det.options
    H, W = gray.shape
    hist = list(det._history)
    valid, _ = det._below_valid(gray.shape, ctx)
    olds = []
    for k in o.lags:
        if k > len(hist):
            continue
        prev, R1, t1 = hist[len(hist) - k]
        Hm = ground_homography(ctx.K, R1, t1, ctx.R_cam_from_world, ctx.t_cam_from_world, o.ground_down_m)
        olds.append(cv2.warpPerspective(prev, Hm, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))
        valid &= cv2.warpPerspective(np.ones((H, W), np.uint8), Hm, (W, H), flags=cv2.INTER_NEAREST,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0).view(bool)
    if len(olds) < o.min_lags:
        return None
    b = int(o.border_px)
    if b:
        valid = cv2.erode(valid.view(np.uint8), np.ones((2 * b + 1, 2 * b + 1), np.uint8),
                          borderType=cv2.BORDER_CONSTANT, borderValue=0).view(bool)
    return terrain_change_z(gray, np.stack(olds), valid, o)


@pytest.mark.parametrize("pitch_deg,border_px", [(12.0, 12), (3.0, 12), (3.0, 0)])
def test_band_crop_gives_the_whole_frames_change(pitch_deg, border_px):
    """change_z warps and scores only the rows below the horizon (plus the filters' reach): bit for bit the
    whole frame's result, with the horizon near the top (pitch 12 deg) and across the middle (3 deg), and
    without the border erosion (then the scored pixels reach the band's edge)."""
    frames, ctxs, _ = _sequence(n=9, pitch_deg=pitch_deg)
    det = TerrainChangeDetector(TerrainChangeOptions(border_px=border_px))
    det.reset()
    n_cmp = 0
    for img, ctx in zip(frames, ctxs):
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32) if img.ndim == 3 else img.astype(np.float32)
        ref = _full_frame_change_z(det, gray, ctx)
        z = det.change_z(gray, ctx)
        det._history.append((gray, ctx.R_cam_from_world, ctx.t_cam_from_world))
        assert (ref is None) == (z is None)
        if z is not None:
            np.testing.assert_array_equal(z, ref)
            n_cmp += 1
    assert n_cmp >= 5


def test_coverage_shortcut_only_where_the_warp_of_ones_is_all_ones():
    """change_z skips a coverage warp when covers_whole_output proves it all ones: never wrongly (random
    homographies near the identity, bands of any height, against OpenCV's own nearest-neighbour warp), and
    not vacuously (it proves most small shifts, and declines shifted views and a plane seen past its
    horizon, whose denominator changes sign)."""
    rng = np.random.default_rng(5)
    H, W = 240, 320
    ones = np.ones((H, W), np.uint8)
    proved = declined_partial = 0
    for _ in range(1500):
        Hb = int(rng.integers(20, H + 1))
        top = int(rng.integers(0, H - Hb + 1))
        s = float(rng.choice([0.3, 1.0, 3.0, 12.0]))
        M = near_identity_homography(rng, s, 0.002, 0.002, 3e-6)
        M = np.array([[1.0, 0, 0], [0, 1.0, -top], [0, 0, 1.0]]) @ M
        w = cv2.warpPerspective(ones, M, (W, Hb), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=0)
        if covers_whole_output(M, (H, W), (Hb, W)):
            assert w.all()
            proved += 1
        elif not w.all():
            declined_partial += 1
    assert proved > 100 and declined_partial > 300, (proved, declined_partial)
    # a shift of 1 px uncovers a column; a projective row past the plane's horizon is never proved
    assert not covers_whole_output(np.array([[1.0, 0, 1.0], [0, 1.0, 0], [0, 0, 1.0]]), (H, W), (H, W))
    assert not covers_whole_output(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0.01, 1.0]]), (H, W), (H, W))
    assert not covers_whole_output(np.zeros((3, 3)), (H, W), (H, W))
    # a forward flight over level ground (the synthetic sequence): the old frames cover the scored rows,
    # so the band test above runs through the shortcut
    _, ctxs, _ = _sequence(n=3)
    K = ctxs[0].K
    Hm = ground_homography(K, ctxs[0].R_cam_from_world, ctxs[0].t_cam_from_world, ctxs[2].R_cam_from_world,
                           ctxs[2].t_cam_from_world, 0.0)
    v_line = -horizon_line(K, ctxs[2].R_cam_from_world)[2] / horizon_line(K, ctxs[2].R_cam_from_world)[1]
    r0 = int(np.ceil(v_line + TerrainChangeOptions().horizon_margin_px))
    sub = np.array([[1.0, 0, 0], [0, 1.0, -r0], [0, 0, 1.0]]) @ Hm
    assert covers_whole_output(sub, (240, 320), (240 - r0, 320))
