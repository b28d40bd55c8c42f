"""Wingtips inside a detection window (evaluation.direction.window; issue 13), on real renders: the
FlightGear fixtures and a tiny Blender render of a faint Cessna against haze at the micro camera's pixel
scale; and the chain's "no silent garbage" rule (evaluation.detection.chain)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evaluation.direction.window import (
    WindowOptions,
    extract_wingtips_in_window,
    wing_level,
    wing_line_extent,
)
from evaluation.direction.wingtips import FAILURE_REASONS, ExtractOptions, extract_wingtips

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures"

# 160x100 at the focal length of wvga_70 (537 px): a crop of the micro camera's view; flat world, sky
# with haze; head-on Cessna 172P passing 30 m above at 900 / 720 / 540 m (spans 6.7 / 8.4 / 11.2 px).
FAINT = """
kind = "encounter"
name = "faint-cessna"
seed = 7
[camera]
preset = "wvga_70"
width_px = 160
height_px = 100
hfov_deg = 16.93
[own]
kind = "straight"
altitude_m = 300.0
speed_mps = 30.0
duration_s = 20.0
[intruder]
speed_mps = 60.0
[intruder.cpa]
t_cpa_s = 11.5
miss_distance_m = 30.0
miss_angle_deg = 0.0
rel_heading_deg = 180.0
[frames]
start_s = 1.5
step = 200
count = 3
[render]
samples = 4
[scene]
terrain = "none"
haze = 0.6
"""


def _tip_error_px(res, row) -> float:
    """Larger of the two tip errors (pixels), tips matched in the better order."""
    t = np.array([[row.left_u, row.left_v], [row.right_u, row.right_v]])
    a, b = np.asarray(res.left_uv), np.asarray(res.right_uv)
    e1 = max(np.hypot(*(a - t[0])), np.hypot(*(b - t[1])))
    e2 = max(np.hypot(*(a - t[1])), np.hypot(*(b - t[0])))
    return float(min(e1, e2))


def _centre(row):
    return np.array([(row.left_u + row.right_u) / 2, (row.left_v + row.right_v) / 2])


@pytest.fixture(scope="module")
def faint(tmp_path_factory):
    pytest.importorskip("bpy")
    from vsaa.dataset import Dataset
    d = tmp_path_factory.mktemp("faint")
    (d / "faint.toml").write_text(FAINT)
    proc = subprocess.run([sys.executable, "-m", "vsaa.cli", "render", str(d / "faint.toml"), "--out", str(d / "ds"),
                           "--no-progress", "-q"], capture_output=True, text=True, cwd=ROOT, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return Dataset.open(d / "ds")


def test_encounter_fixture_tips_from_a_rough_detection():
    """FlightGear render (480x270, spans 38-52 px): a detection 1 px off with a size 20 % small gives tips
    within a few pixels and the span within 10 %."""
    from vsaa.dataset import Dataset
    ds = Dataset.open(FIX / "encounter")
    gt = ds.groundtruth.set_index("frame")
    ok = 0
    for f in ds.frames:
        row = gt.loc[int(f)]
        r = extract_wingtips_in_window(ds.read_frame(int(f)), _centre(row) + [1.0, -1.0], 0.8 * row.span_px)
        assert r.reason in FAILURE_REASONS
        if r.ok:
            ok += 1
            assert abs(r.span_px - row.span_px) / row.span_px < 0.10, (f, r.span_px, row.span_px)
            assert _tip_error_px(r, row) < 3.5
    assert ok >= 3


def test_faint_cessna_against_haze(faint):
    """The full-frame extractor's window (as the chain used it) finds nothing on any of the three faint
    frames; the detection window gives tips on the clearest one, and every tip it gives is close (at
    8 px the faint wing's end may be lost in the haze: up to ~20 % short)."""
    gt = faint.groundtruth.set_index("frame")
    new_ok, old_ok = [], []
    for f in faint.frames:
        row = gt.loc[int(f)]
        img = faint.read_frame(int(f))
        c, size = _centre(row), float(row.span_px)
        half = int(np.clip(2 * size + 8, 8, 48))
        old = extract_wingtips(img, roi_centre_uv=c, options=ExtractOptions(roi_half_px=half,
                                                                             max_roi_half_px=min(192, 4 * half)))
        old_ok.append(old.ok)
        r = extract_wingtips_in_window(img, c, size)
        assert r.reason in FAILURE_REASONS
        if r.ok:
            new_ok.append(int(f))
            assert abs(r.span_px - row.span_px) / row.span_px < 0.25, (f, r.span_px, row.span_px)
            assert _tip_error_px(r, row) < 2.5
    assert not any(old_ok)
    assert 2 in new_ok            # the 11 px frame: one wing is lost in the haze, mirrored about the root
    # the blob's own ends stay beside the mirrored tips: the one visible wing, about half the span
    r = extract_wingtips_in_window(faint.read_frame(2), _centre(gt.loc[2]), float(gt.loc[2].span_px))
    un = np.hypot(*(r.unmirrored_right_uv - r.unmirrored_left_uv))
    assert 5.0 <= un < 0.75 * r.span_px
    # the mirrored tips share the blob's line: one end is kept, the other is the root's mirror image of it
    kept = min(np.linalg.norm(r.left_uv - r.unmirrored_left_uv), np.linalg.norm(r.right_uv - r.unmirrored_right_uv))
    assert kept < 1e-9


def test_no_tips_on_empty_sky(faint):
    """A window on empty hazy sky (no aircraft) is a reasoned failure, not tips of noise."""
    img = faint.read_frame(0)
    for u, v in ((25, 25), (130, 25), (25, 75), (130, 75)):
        for size in (3.0, 6.0, 12.0):
            r = extract_wingtips_in_window(img, (u, v), size)
            assert not r.ok and r.reason in FAILURE_REASONS and np.isnan(r.span_px)


def test_flyover_windows_rarely_give_tips():
    """Intruder-free FlightGear frames (752x480, sky, ridge, city): almost every window is refused with a
    reason; what passes is what a detector's false alarm would hand over (the chain's business)."""
    from vsaa.dataset import Dataset
    ds = Dataset.open(FIX / "flyover")
    img = ds.read_frame(0)
    n = ok = 0
    for v in range(40, 460, 60):
        for u in range(40, 720, 60):
            r = extract_wingtips_in_window(img, (u, v), 4.0)
            n += 1
            ok += r.ok
            assert r.reason in FAILURE_REASONS
    assert ok / n < 0.1


def test_line_filter_follows_a_faint_wing():
    """A 12-px line at 4 noise units per pixel (below the 4.5-unit pixel threshold) beside a bright
    fuselage is followed to its ends (eight noise draws; at 3 noise units of profile threshold one draw
    in eight may stop short or run on)."""
    errs = []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        img = rng.normal(0.0, 1.0, (41, 41))
        img[20, 14:26] += 4.0          # u = 14..25: ends at the pixel edges 13.5 and 25.5
        img[20, 19:21] += 20.0         # the fuselage
        a, b, snr = wing_line_extent(img, (19.5, 20.0), 10.0, k=3.0)
        assert snr > 6 and abs(a[1] - 20) < 1 and abs(b[1] - 20) < 1
        errs.append(max(abs(a[0] - 13.5), abs(b[0] - 25.5)))
    assert np.median(errs) <= 0.75 and sorted(errs)[-2] <= 1.0, errs    # 7 of 8 draws within 1 px


def test_line_filter_searches_the_wings_offset_when_asked():
    """Seen from behind, a high wing runs a pixel or two above the fuselage, which holds the blob's centre: the
    line through the centre stops at the fuselage; with ``offsets_px`` the line two pixels up follows the wing to
    its ends (eight noise draws). The default (through the centre) is what the window flies: the search was
    measured on the suite's two overtakings and not adopted (detection README, "Seen from behind")."""
    errs, short = [], []
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        img = rng.normal(0.0, 1.0, (41, 41))
        img[18, 10:30] += 4.0          # the wing, two rows above the fuselage: ends at 9.5 and 29.5
        img[19:22, 18:22] += 20.0      # the fuselage, seen from behind
        a, b, snr = wing_line_extent(img, (19.5, 20.0), 20.0, k=3.0, theta_deg=0.0,
                                     offsets_px=(-2.0, -1.0, 0.0, 1.0, 2.0))
        assert snr > 6 and abs(a[1] - 18) < 0.01 and abs(b[1] - 18) < 0.01
        errs.append(max(abs(a[0] - 9.5), abs(b[0] - 29.5)))
        a0, b0, _ = wing_line_extent(img, (19.5, 20.0), 20.0, k=3.0, theta_deg=0.0)
        short.append(b0[0] - a0[0])
    assert np.median(errs) <= 1.25 and sorted(errs)[-2] <= 1.5, errs   # 7 of 8 draws: both ends within 1.5 px
    assert max(short) < 8.0, short     # through the centre: the fuselage only
    with pytest.raises(ValueError, match="offsets_px"):
        wing_line_extent(img, (19.5, 20.0), 20.0, offsets_px=())


def test_line_filter_cusum_end_follows_a_wing_with_gaps():
    """A 20-px wing at 2 noise units per pixel (its profile ~3 units a sample, often below the 3-unit threshold):
    the per-sample rule stops at the first gap; the change point of the cumulative sum (``end_drift``) finds
    both ends (eight noise draws). Measured on the suite it lengthens every span and doubles their spread, so
    the window does not fly it (detection README, "Seen from behind")."""
    errs, thr = [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        img = rng.normal(0.0, 1.0, (41, 61))
        img[20, 20:40] += 2.0          # ends at the pixel edges 19.5 and 39.5
        img[20, 29:31] += 20.0         # the fuselage
        a, b, _ = wing_line_extent(img, (29.5, 20.0), 20.0, k=3.0, theta_deg=0.0, end_drift=1.5)
        errs.append(max(abs(a[0] - 19.5), abs(b[0] - 39.5)))
        a, b, _ = wing_line_extent(img, (29.5, 20.0), 20.0, k=3.0, theta_deg=0.0)
        thr.append(max(abs(a[0] - 19.5), abs(b[0] - 39.5)))
    assert np.median(errs) <= 1.0 and sorted(errs)[-3] <= 1.0, errs     # 6 of 8 draws within a pixel
    assert np.median(thr) > 5.0, thr
    with pytest.raises(ValueError, match="end_drift"):
        wing_line_extent(img, (29.5, 20.0), 20.0, end_drift=0.0)


def test_wing_level_reads_the_wing_in_noise_units():
    """A 20-px wing at 4 and at 8 noise units per pixel beside a bright fuselage: its level along the line (the
    fuselage left out) reads about twice as high for the wing twice as strong (eight noise draws each), not the
    fuselage's; tips within the fuselage, or no line at all, leave no wing sample: NaN, not a number made up."""
    lv = {4.0: [], 8.0: []}
    for a, got in lv.items():
        for seed in range(8):
            rng = np.random.default_rng(seed)
            img = rng.normal(0.0, 1.0, (41, 61))
            img[20, 20:40] += a            # the wing: ends at the pixel edges 19.5 and 39.5
            img[20, 29:31] += 40.0         # the fuselage, ten times the strong wing
            got.append(wing_level(img, (29.5, 20.0), (19.5, 20.0), (39.5, 20.0), 20.0))
    lo, hi = np.median(lv[4.0]), np.median(lv[8.0])
    assert 3.0 < lo < 9.0 and 1.6 < hi / lo < 2.4, (lo, hi)
    assert np.isnan(wing_level(img, (29.5, 20.0), (28.5, 20.0), (30.5, 20.0), 20.0))    # the fuselage alone
    assert np.isnan(wing_level(img, (29.5, 20.0), (29.5, 20.0), (29.5, 20.0), 20.0))    # no direction
    with pytest.raises(ValueError, match="excess: shape"):
        wing_level(img[0], (29.5, 20.0), (19.5, 20.0), (39.5, 20.0), 20.0)
    with pytest.raises(ValueError, match="size_px: nan"):
        wing_level(img, (29.5, 20.0), (19.5, 20.0), (39.5, 20.0), float("nan"))
    with pytest.raises(ValueError, match="left_uv: 3 values"):
        wing_level(img, (29.5, 20.0), (19.5, 20.0, 1.0), (39.5, 20.0), 20.0)


def test_window_reports_how_far_the_wing_stands_out():
    """The window's result carries the wing's level: a dark wing against a grey sky at 12 and at 40 grey levels
    (noise 2) reads the second higher; a failed extraction carries NaN."""
    levels = []
    for depth in (12.0, 40.0):
        rng = np.random.default_rng(3)
        img = 180.0 + rng.normal(0.0, 2.0, (200, 200))
        img[100, 80:121] -= depth          # the wing, 41 px
        img[99:102, 98:103] -= 60.0        # the fuselage
        rgb = np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
        r = extract_wingtips_in_window(rgb, (100.0, 100.0), 40.0)
        assert r.ok, r.reason
        levels.append(r.wing_level)
    assert np.all(np.isfinite(levels)) and levels[1] > 1.5 * levels[0] > 0, levels
    sky = np.full((200, 200, 3), 180, np.uint8)
    assert np.isnan(extract_wingtips_in_window(sky, (100.0, 100.0), 40.0).wing_level)


def test_window_validation():
    img = np.zeros((50, 50, 3), np.uint8)
    with pytest.raises(ValueError, match="centre_uv"):
        extract_wingtips_in_window(img, (np.nan, 3), 4.0)
    with pytest.raises(ValueError, match="centre_uv"):
        extract_wingtips_in_window(img, (80, 3), 4.0)
    with pytest.raises(ValueError, match="size_px"):
        extract_wingtips_in_window(img, (20, 20), 0.0)
    with pytest.raises(ValueError, match="k_low"):
        WindowOptions(k_low=5.0, k_high=4.0)
    with pytest.raises(TypeError):
        WindowOptions(bogus=1)
    for bad in ((), (0.0, np.nan), [0.0]):
        with pytest.raises(ValueError, match="line_offsets_px"):
            WindowOptions(line_offsets_px=bad)
    for bad in (0.0, -1.0, np.inf, True):
        with pytest.raises(ValueError, match="line_end_drift"):
            WindowOptions(line_end_drift=bad)
    with pytest.raises(TypeError, match="WindowOptions"):
        extract_wingtips_in_window(img, (20, 20), 4.0, options=ExtractOptions())
    r = extract_wingtips_in_window(img, (20, 20), 4.0)      # flat image: nothing there
    assert not r.ok and r.reason == "no_blob"


def test_chain_misses_rather_than_guesses():
    """Detection-fed measurements on the FlightGear encounter fixture: a detection on the aircraft gives a
    measurement near the truth; one on empty sky, or none, is a missed measurement with its reason."""
    from evaluation.detection.chain import measurements_from_detections
    from vsaa.dataset import Dataset
    ds = Dataset.open(FIX / "encounter")
    gt = ds.groundtruth.set_index("frame")
    f0, f1, f2, f3 = (int(f) for f in ds.frames)
    rows = []
    for f in (f0, f1):
        c = _centre(gt.loc[f])
        rows.append((f, 0, c[0], c[1], 0.8 * gt.loc[f, "span_px"], 5.0, 1, 1))
    rows.append((f2, 0, 20.0, 20.0, 8.0, 5.0, 1, 1))          # a false alarm in the sky corner
    rows.append((f3, 0, 50.0, 50.0, 8.0, 5.0, 1, 0))          # a candidate not declared
    det = pd.DataFrame(rows, columns=["frame", "candidate_id", "u", "v", "size_px", "score", "above_horizon",
                                      "detected"])
    meas, reasons = measurements_from_detections(ds, det)
    assert reasons[2] != "ok" and reasons[3] == "no_detection"
    assert np.isnan(meas.z[2]).all() and np.isnan(meas.z[3]).all()
    for i, f in enumerate((f0, f1)):
        if reasons[i] == "ok":
            assert abs(meas.z[i, 2] - gt.loc[f, "span_px"]) / gt.loc[f, "span_px"] < 0.1
            assert np.hypot(*(meas.z[i, :2] - _centre(gt.loc[f]))) < 3
    assert reasons[:2].count("ok") >= 1
    # the per-frame errors the calibration reads carry the wing's level of each measured frame, as the window gave it
    from evaluation.detection.chain import measurement_errors
    from evaluation.direction.window import extract_wingtips_in_window as window

    e = measurement_errors(ds, det)
    assert list(e["frame"]) == [f for i, f in enumerate((f0, f1)) if reasons[i] == "ok"]
    for f, lvl in zip(e["frame"], e["wing_level"]):
        c = _centre(gt.loc[f])
        assert np.isfinite(lvl) and lvl == window(ds.read_frame(int(f)), c, 0.8 * gt.loc[f, "span_px"]).wing_level
