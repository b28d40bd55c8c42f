"""The sped-up SZTAKI detector (issue 13, speed) against its frozen reference (tests/sztaki_reference.py, and
the confirmation stage's ``isolation_reference``).

``sztaki`` and ``sztaki_confirmed`` must give what they gave before the speed work: the same candidates
(positions, sizes), ``above_horizon``, declared flags and ``span_px`` bit for bit, scores within 1e-12
relative. Compared on the real renders of tests/fixtures and, where they are rendered (reports/ is not
committed), on the FlightGear suite's head-on and sinusoid crossing frames, where the skyline band, the
terrain change and the ego-motion warp all run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sztaki_reference import SztakiDetectorReference

from evaluation.detection import FrameContext, make_detector

FIXTURES = Path(__file__).parent / "fixtures"
SUITE = Path(__file__).resolve().parents[1] / "reports" / "suite-fg" / "datasets"
RTOL = 1e-12


def _pair(method, **options):
    """(new, reference) detectors of ``method``: the reference's SZTAKI stage is the frozen one."""
    new, ref = make_detector(method, **options), make_detector(method, **options)
    if method == "sztaki":
        return new, SztakiDetectorReference(ref.options)
    ref.base = SztakiDetectorReference(ref.base.options)
    ref.isolation = ref.isolation_reference       # the confirmation's isolation test as it was, too
    return new, ref


def _same(a, b, where):
    assert a.ok == b.ok and a.reason == b.reason, where
    assert len(a.candidates) == len(b.candidates), where
    for x, y in zip(a.candidates, b.candidates):
        assert (x.u, x.v, x.size_px, x.above_horizon, x.detected) == (y.u, y.v, y.size_px, y.above_horizon,
                                                                     y.detected), where
        assert x.score == pytest.approx(y.score, rel=RTOL, abs=1e-300), where
        assert x.span_px == y.span_px or (np.isnan(x.span_px) and np.isnan(y.span_px)), where


def _compare(root, frames, method, **options):
    from vsaa.dataset import Dataset

    ds = Dataset.open(root)
    new, ref = _pair(method, **options)
    n = 0
    for f in frames:
        img = ds.read_frame(int(f))
        ctx = FrameContext(frame=int(f), K=ds.K, R_cam_from_world=ds.cam_from_world(int(f)).R)
        a, b = new.detect(img, ctx), ref.detect(img, ctx)
        _same(a, b, f"{root.name} frame {f}")
        n += len(a.candidates)
    return n


@pytest.mark.parametrize("method", ["sztaki", "sztaki_confirmed"])
@pytest.mark.parametrize("name", ["encounter", "flyover"])
def test_same_output_as_reference_on_fixture_renders(name, method):
    from vsaa.dataset import Dataset

    frames = Dataset.open(FIXTURES / name).frames
    assert _compare(FIXTURES / name, frames, method) > 0


@pytest.mark.parametrize("options", [{}, {"skyline_px": 0}])
def test_same_output_as_reference_without_attitude(options):
    """No attitude: no horizon line, no warp (the identity path)."""
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "encounter")
    new, ref = _pair("sztaki_confirmed", **options)
    for f in ds.frames:
        img = ds.read_frame(int(f))
        _same(new.detect(img, FrameContext(frame=int(f))), ref.detect(img, FrameContext(frame=int(f))), f)


@pytest.mark.parametrize("name, frames", [("headon-above-straight-wvga", range(12)),
                                          ("crossing-above-sinusoid-wvga", range(8)),
                                          ("nmac-headon-straight-wvga", range(80, 92))])
def test_same_output_as_reference_on_suite_frames(name, frames):
    if not (SUITE / name / "metadata.json").is_file():
        pytest.skip(f"{name} is not rendered here (reports/suite-fg is not committed)")
    assert _compare(SUITE / name, frames, "sztaki_confirmed") > 0


def test_compiled_residual_sizes_match_opencv_version():
    """The compiled blob size (box mean, residual, half-peak component as OpenCV labels it) against the
    OpenCV version, on integer-valued frames: textured, smooth, binary (many touching components), small."""
    import cv2

    from evaluation.detection.base import residual_sizes

    rng = np.random.default_rng(1)
    n = 0
    for it in range(120):
        H, W = (int(x) for x in rng.integers(16, 100, 2))
        g = rng.integers(0, 256, (H, W)).astype(np.float32)
        if it % 3 == 0:
            g = np.round(cv2.GaussianBlur(g, (0, 0), 2.0)).astype(np.float32)
        elif it % 3 == 1:
            g = (rng.random((H, W)) < 0.3).astype(np.float32) * 200
        vs, us = rng.integers(0, H, 30), rng.integers(0, W, 30)
        vs[:4], us[:4] = [0, H - 1, 0, H - 1], [0, W - 1, W - 1, 0]        # the corners
        a = residual_sizes(g, vs, us)
        b = residual_sizes(g, vs, us, integer_valued=True)
        np.testing.assert_array_equal(a, b)
        n += int((a > 1).sum())
    assert n > 100                     # blobs were measured, not only the 1 px fall-back


def test_band_score_matches_numpy_formula_bit_for_bit():
    """The compiled skyline-band score against ``_sign_consistent_min(directional_contrast) / sigma``, max over
    the cores, on a fixture render: dense rows (a skyline-like strip), sparse rows, the frame's borders."""
    from evaluation.detection.base import as_gray
    from evaluation.detection.sztaki import (
        _directional_contrast_reference,
        _sign_consistent_min,
        band_score,
        padded_integral,
    )
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "flyover")
    img = ds.read_frame(int(ds.frames[0]))
    gray = as_gray(img)
    H, W = gray.shape
    rng = np.random.default_rng(4)
    band = np.zeros((H, W), bool)
    band[H // 3:H // 3 + 6, 5:W - 5] = True                     # dense rows
    band[rng.random((H, W)) < 0.02] = True                       # sparse rows
    band[0, :], band[:, W - 1] = True, True                      # the borders
    for cores, pad in [(((1, 3), (2, 5), (3, 7)), 3), (((2, 5),), 2)]:
        sigma = rng.uniform(0.5, 3.0, len(cores))
        vs, us = np.nonzero(band)
        want = np.zeros((H, W), np.float32)
        d = _directional_contrast_reference(gray, vs, us, cores, pad)
        want[vs, us] = (_sign_consistent_min(d) / sigma[:, None]).max(axis=0)
        for integral in (None, padded_integral(gray, cores, pad)):
            got = band_score(gray, band, cores, pad, sigma, np.zeros((H, W), np.float32), integral=integral)
            np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
        assert (want > 0).sum() > 50
