"""Wingtip extractor (SPEC §7.2) on synthetic frames: accuracy, the +-80 deg tail failure, failure results."""

import numpy as np
import pytest

from evaluation.direction.io import match_unordered
from evaluation.direction.synth import synth_frame
from evaluation.direction.wingtips import ExtractOptions, extract_wingtips
from vsaa.camera import preset

CAM = preset("hd1080_50")


def _tip_errors(f, r, sub=False):
    a, b = (r.left_subpix_uv, r.right_subpix_uv) if sub else (r.left_uv, r.right_uv)
    ea, eb = match_unordered(a[None], b[None], f.left_uv[None], f.right_uv[None])
    return [ea[0], eb[0]]


@pytest.fixture(scope="module")
def mid_range_frames():
    rng = np.random.default_rng(5)
    out = []
    for k, al in enumerate([-30.0, -15.0, 0.0, 15.0, 30.0, 20.0]):
        f = synth_frame(CAM, al, rng.uniform(600, 1000), rng.uniform(4, 10), rng.uniform(-15, 15),
                        background="sky" if k % 2 else "terrain", seed=k)
        out.append((f, extract_wingtips(f.image)))
    return out


def test_mid_range_tip_error_below_one_pixel(mid_range_frames):
    errs, subs = [], []
    for f, r in mid_range_frames:
        assert r.ok, r.reason
        errs += _tip_errors(f, r)
        subs += _tip_errors(f, r, sub=True)
    assert np.median(errs) < 1.0
    assert np.median(subs) < 1.0
    assert np.max(errs) < 3.0


def test_extreme_pixels_are_pixel_centres_and_ordered(mid_range_frames):
    for f, r in mid_range_frames:
        assert np.all(r.left_uv == np.round(r.left_uv)) and np.all(r.right_uv == np.round(r.right_uv))
        assert r.left_uv[0] < r.right_uv[0]
        assert r.span_px > 10
        assert r.background in ("sky", "terrain")


def test_roi_hint_gives_same_tips(mid_range_frames):
    f, r = mid_range_frames[0]
    r2 = extract_wingtips(f.image, roi_centre_uv=f.centroid_uv + [3.0, -2.0])
    np.testing.assert_array_equal(r.left_uv, r2.left_uv)
    np.testing.assert_array_equal(r.right_uv, r2.right_uv)


@pytest.mark.parametrize("alpha", [80.0, -80.0])
def test_tail_confused_with_wing_at_80(alpha):
    f = synth_frame(CAM, alpha, 700.0, 6.0, 5.0, background="sky", seed=1)
    r = extract_wingtips(f.image)
    assert r.ok
    assert max(_tip_errors(f, r)) > 3.0  # the reproduced thesis limit


def test_no_blob():
    f = synth_frame(CAM, 0.0, 1e6, 5.0, 0.0, background="sky", seed=2)  # intruder far beyond a pixel
    r = extract_wingtips(f.image)
    assert not r.ok and r.reason == "no_blob"
    assert np.all(np.isnan(r.left_uv)) and np.isnan(r.span_px)


def test_several_blobs():
    f1 = synth_frame(CAM, 0.0, 900.0, 5.0, 0.0, background="sky", noise_sigma=0.0, seed=3)
    img = f1.image.astype(np.int16)
    bg = synth_frame(CAM, 0.0, 1e6, 5.0, 0.0, background="sky", noise_sigma=0.0, seed=3).image.astype(np.int16)
    second = np.roll(img - bg, 32, axis=1)
    both = np.clip(img + second, 0, 255).astype(np.uint8)
    r = extract_wingtips(both, roi_centre_uv=f1.centroid_uv + [16, 0])
    assert not r.ok and r.reason == "several_blobs"


def test_touches_border():
    # intruder centred on the image's left edge
    az = -np.degrees(np.arctan((CAM.cx + 2) / CAM.fx_px))
    f = synth_frame(CAM, 0.0, 500.0, 5.0, az, background="sky", seed=4)
    r = extract_wingtips(f.image, roi_centre_uv=[5.0, f.centroid_uv[1]])
    assert not r.ok and r.reason == "touches_border"


def test_bad_inputs():
    with pytest.raises(ValueError, match="image"):
        extract_wingtips(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="image"):
        extract_wingtips(np.zeros((100, 100, 2), np.uint8))
    with pytest.raises(ValueError, match="roi_centre_uv"):
        extract_wingtips(np.zeros((100, 100, 3), np.uint8), roi_centre_uv=[np.nan, 3])
    with pytest.raises(ValueError, match="k_low"):
        ExtractOptions(k_low=5.0, k_high=2.0)
