"""The compiled isolation test of the confirmation stage against its NumPy reference (issue 13, speed).

``ConfirmedDetector.isolation`` (plane fit compiled, windows cut from the frame by clipped indices) must give
what ``isolation_reference`` (the implementation it replaced) gives: the same isolated flags and span
estimates bit for bit, the spreads within the float64 summation order of the normal equations (the
reference sums them with BLAS), on real renders (tests/fixtures) and on synthetic candidates at the frame's
border and around a skyline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from evaluation.detection import FrameContext, make_detector
from evaluation.detection.base import as_gray, horizon_line
from evaluation.detection.confirm import _blob_against_sky, _blob_against_sky_reference

FIXTURES = Path(__file__).parent / "fixtures"
RTOL = 1e-9      # the spreads: float64 sums in another order; flags and spans must be identical


def _assert_same(det, gray, uv, line):
    a = det.isolation(gray, uv, line)
    b = det.isolation_reference(gray, uv, line)
    np.testing.assert_array_equal(a[1], b[1])                       # isolated
    np.testing.assert_array_equal(a[2], b[2])                       # span_px, NaN where not isolated
    np.testing.assert_array_equal(a[3], b[3])                       # box_px, NaN where not isolated
    np.testing.assert_array_equal(np.isnan(a[3]).any(axis=1), np.isnan(a[2]))
    np.testing.assert_allclose(a[0], b[0], rtol=RTOL, atol=1e-12)   # spread
    return a


def _ridge(rng, H=240, W=320):
    """Sky (grey 200, noise 1) over a textured ridge near the top-left corner, a dark 2x6 px aircraft 3 px
    above the skyline, one cut by the left border, one in the bottom-right corner."""
    uu = np.arange(W)
    sky_row = np.round(90 + 4 * np.sin(uu / 13.0)).astype(int)
    img = 200.0 + rng.normal(0, 1.0, (H, W))
    ridge = np.arange(H)[:, None] >= sky_row[None, :]
    img[ridge] = rng.uniform(60, 160, (H, W))[ridge]
    v = sky_row[197:203].min() - 5
    img[v:v + 2, 197:203] -= 60.0                                   # just above the skyline
    img[40:42, 0:4] -= 60.0                                         # cut by the left border
    img[0:2, W - 6:W] -= 60.0                                       # in the top-right corner
    img[60:61, 100:140] -= 50.0                                     # a long thin wing: the large window
    return np.clip(img, 0, 255).astype(np.uint8), sky_row, v


@pytest.mark.parametrize("name", ["encounter", "flyover"])
def test_isolation_matches_reference_on_fixture_renders(name):
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / name)
    det = make_detector("sztaki_confirmed")
    n_iso = n_all = 0
    for f in ds.frames:
        img = ds.read_frame(int(f))
        R = ds.cam_from_world(int(f)).R
        ctx = FrameContext(frame=int(f), K=ds.K, R_cam_from_world=R)
        gray = as_gray(img)
        H, W = gray.shape
        cands = det.base.detect(img, ctx).candidates
        # the detector's candidates, the intruder's pixels and a grid reaching every border and corner
        uv = [[c.u, c.v] for c in cands]
        mask_uv = np.argwhere(ds.read_mask(int(f)) > 0)[:, ::-1]
        uv += mask_uv[::max(1, len(mask_uv) // 20)].tolist()
        uv += [[u, v] for u in np.linspace(0, W - 1, 9) for v in np.linspace(0, H - 1, 7)]
        uv = np.array(uv, float)
        line = horizon_line(ds.K, R)
        for ln in (line, None):
            _spread, iso, _span, _box = _assert_same(det, gray, uv, ln)
            n_iso += int(iso.sum())
            n_all += len(uv)
    assert n_all > 200 and n_iso > 0       # isolated blobs were compared, not only fall-backs


def test_isolation_matches_reference_at_borders_and_skyline():
    rng = np.random.default_rng(5)
    img, sky_row, v_air = _ridge(rng)
    H, W = img.shape
    gray = img.astype(np.float32)
    det = make_detector("sztaki_confirmed")
    uv = [[200.0, v_air + 0.5], [1.0, 40.5], [W - 3.0, 0.5], [120.0, 60.0], [100.0, 60.0],
          [0.0, 0.0], [W - 1.0, H - 1.0], [0.0, H - 1.0], [W - 1.0, 0.0], [-3.0, 5.0], [W + 2.0, 7.0]]
    uv += [[u, float(sky_row[int(u)]) + dv] for u in range(0, W, 7) for dv in (-6, -2, 0, 1, 3)]
    uv = np.array(uv, float)
    lines = [None, np.array([0.0, 1.0, -119.5]), np.array([0.2, 1.0, -150.0]), np.array([1.0, 0.1, -300.0]),
             np.array([np.nan, 1.0, 0.0])]
    iso_any = False
    for line in lines:
        _, iso, _span, _box = _assert_same(det, gray, uv, line)
        iso_any |= bool(iso[0])
    assert iso_any          # the aircraft above the ridge is isolated under some line (the test compares it)
    # a larger window for the thin wing (isolation_px 48) and a small one only (isolation_px 16)
    for R in (16, 48):
        d = make_detector("sztaki_confirmed", isolation_px=R)
        _assert_same(d, gray, uv, None)


def test_blob_against_sky_matches_reference_per_window():
    rng = np.random.default_rng(11)
    img, _, v_air = _ridge(rng)
    pad = np.pad(img.astype(np.float32), 16, mode="edge")
    n = 33
    yy, xx = np.mgrid[-16:17, -16:17].astype(float)
    rr = np.hypot(yy, xx)
    side = (rr >= 6) & (rr <= 12) & (yy < 0)
    inside = np.ones((n, n), bool)
    for u, v in [(200, v_air), (100, 60), (50, 92), (300, 200), (10, 10)]:
        win = pad[v:v + n, u:u + n]
        a = _blob_against_sky(win, inside, side, 4.0, 1.0)
        b = _blob_against_sky_reference(win, inside, side, xx, yy, 4.0, 1.0)
        assert a[0] == pytest.approx(b[0], rel=RTOL, abs=1e-12)
        assert a[1] == b[1]
        np.testing.assert_array_equal(a[3], b[3])
        assert (a[2] is None) == (b[2] is None)
        if a[2] is not None:
            np.testing.assert_array_equal(a[2], b[2])


def test_confirmed_detector_output_unchanged_against_reference_isolation():
    """The whole stage on the encounter fixture's frames: the compiled isolation and the reference give the
    same candidates, flags, spans and scores (scores within RTOL)."""
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "encounter")
    new, ref = make_detector("sztaki_confirmed"), make_detector("sztaki_confirmed")
    ref.isolation = ref.isolation_reference
    for f in ds.frames:
        img = ds.read_frame(int(f))
        ctx = FrameContext(frame=int(f), K=ds.K, R_cam_from_world=ds.cam_from_world(int(f)).R)
        a, b = new.detect(img, ctx).candidates, ref.detect(img, ctx).candidates
        assert len(a) == len(b) and len(a) > 0
        for x, y in zip(a, b):
            assert (x.u, x.v, x.size_px, x.above_horizon, x.detected) == (y.u, y.v, y.size_px, y.above_horizon,
                                                                         y.detected)
            assert x.score == pytest.approx(y.score, rel=RTOL, abs=1e-12)
            assert x.span_px == y.span_px or (np.isnan(x.span_px) and np.isnan(y.span_px))
            np.testing.assert_array_equal(x.box_px, y.box_px)


@pytest.mark.parametrize("shape", [(480, 752), (40, 33), (31, 50)])
def test_ring_spread_matches_the_padded_frame(shape):
    """The annulus gathered by reflected indices: the values of the frame padded with np.pad 'reflect',
    bit for bit, at every border (frames down to just above the annulus' radius)."""
    H, W = shape
    rng = np.random.default_rng(3)
    gray = rng.uniform(0, 255, (H, W)).astype(np.float32)
    uv = np.array([[u, v] for u in np.linspace(-2, W + 1, 23) for v in np.linspace(-2, H + 1, 17)])
    det = make_detector("sztaki_confirmed")
    r0, r1 = det.options.ring_px
    R = int(np.ceil(r1))
    yy, xx = np.mgrid[-R:R + 1, -R:R + 1]
    ring = (np.hypot(yy, xx) >= r0) & (np.hypot(yy, xx) <= r1)
    pad = np.pad(gray, R, mode="reflect")
    want = []
    for u, v in uv:
        ui, vi = int(np.clip(round(u), 0, W - 1)), int(np.clip(round(v), 0, H - 1))
        q10, q90 = np.quantile(pad[vi:vi + 2 * R + 1, ui:ui + 2 * R + 1][ring], (0.1, 0.9))
        want.append(float(q90 - q10) / 2.5631)
    np.testing.assert_array_equal(det.ring_spread(gray, uv), np.array(want))


def test_directional_contrast_matches_reference_bit_for_bit():
    """The compiled directional contrast of the SZTAKI skyline band against its NumPy reference, on a fixture
    render, at every border and on an empty point set."""
    from evaluation.detection.sztaki import _directional_contrast_reference, directional_contrast
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "flyover")
    gray = as_gray(ds.read_frame(int(ds.frames[0])))
    H, W = gray.shape
    rng = np.random.default_rng(2)
    vs = np.r_[rng.integers(0, H, 500), 0, H - 1, 0, H - 1, 3]
    us = np.r_[rng.integers(0, W, 500), 0, W - 1, W - 1, 0, 1]
    for cores, pad in [(((2, 5),), 3), (((1, 3), (2, 5), (3, 8)), 4), (((4, 4),), 1)]:
        a = directional_contrast(gray, vs, us, cores, pad)
        b = _directional_contrast_reference(gray, vs, us, cores, pad)
        assert a.shape == b.shape == (len(cores), 4, len(vs))
        np.testing.assert_array_equal(a, b)
        assert directional_contrast(gray, vs[:0], us[:0], cores, pad).shape == (len(cores), 4, 0)


def test_isolation_reports_the_blobs_box_in_frame_pixels():
    """The isolated blob's box (left, top, width, height) with pixel edges, as the truth's boxes: the aircraft
    above the ridge (2 x 6 px), the one cut by the frame's left border (clipped there), the long thin wing (40 x 1
    px, the large window); NaN where nothing is isolated."""
    rng = np.random.default_rng(5)
    img, _sky_row, v_air = _ridge(rng)
    gray = img.astype(np.float32)
    uv = np.array([[200.0, v_air + 0.5], [1.0, 40.5], [120.0, 60.0], [150.0, 150.0]])
    det = make_detector("sztaki_confirmed", isolation_px=48)
    _spread, iso, span, box = det.isolation(gray, uv, None)
    assert iso[:3].all()
    np.testing.assert_array_equal(box[0], [196.5, v_air - 0.5, 6.0, 2.0])
    np.testing.assert_array_equal(box[1], [-0.5, 39.5, 4.0, 2.0])
    np.testing.assert_array_equal(box[2], [99.5, 59.5, 40.0, 1.0])
    assert span[2] == 40.0
    assert np.isnan(box[3]).all() and np.isnan(span[3])      # textured ridge: no isolated blob
