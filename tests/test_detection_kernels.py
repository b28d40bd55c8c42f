"""The detectors' compiled kernels equal the NumPy/OpenCV expressions they replaced (issue 13 speed)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from random_homography import near_identity_homography

from evaluation.detection.base import local_maxima, residual_sizes
from evaluation.detection.cmo_hmm import cmo_filter, cmo_filter_reference, transition_kernels
from evaluation.detection.hmm_bank import (
    clutter_log_lr,
    hmm_step,
    hmm_step_reference,
    kernel_taps,
    median_mad_u8,
)
from evaluation.detection.kernels import (
    and_coverage,
    change_integral,
    integral_padded,
    masked_change,
    or_below_line,
    ring_geometry,
    ring_response,
    sparse_local_maxima,
    terrain_score,
)
from evaluation.detection.sztaki import blob_filter


def _bank_state(rng, Q=4, H=70, W=90, T=32):
    post = (rng.random((Q, H, W)) ** 8).astype(np.float32)       # mostly tiny, a few large
    post[:, 30:33, 40:44] = 0.3
    lr = np.exp(rng.normal(0, 2, (H, W))).astype(np.float32)
    null = rng.uniform(0.2, 0.99, (Q, -(-H // T), -(-W // T))).astype(np.float32)
    return post, lr, null


@pytest.mark.parametrize("speed_px", [1, 2, 3])
@pytest.mark.parametrize("viterbi", [False, True])
def test_hmm_step_equals_the_opencv_reference(speed_px, viterbi):
    """Forward: filter2D + NumPy tile sums; Viterbi: the weighted maximum over whole-pixel shifts."""
    rng = np.random.default_rng(speed_px)
    ks = transition_kernels(speed_px, 0.4)
    post, lr, null = _bank_state(rng)
    kw = {"p_birth": 0.05, "p_death": 0.05, "tile_px": 32, "viterbi": viterbi}
    want_post, want_null, want_best = hmm_step_reference(post, lr, null, ks, **kw)
    got_post, got_null, got_best = hmm_step(post, lr, null, kernel_taps(ks), **kw)
    if viterbi:  # maxima and products: bit for bit
        np.testing.assert_array_equal(got_post, want_post)
        np.testing.assert_array_equal(got_best, want_best)
    else:        # only the order of the six-term sums differs from filter2D's
        np.testing.assert_allclose(got_post, want_post, rtol=2e-6, atol=1e-30)
        np.testing.assert_allclose(got_best, want_best, rtol=2e-6, atol=1e-30)
    np.testing.assert_allclose(got_null, want_null, rtol=1e-6)
    # and the recursion stays equal over several frames (the reference fed its own output)
    p1, n1, p2, n2 = want_post, want_null, got_post, got_null
    for _ in range(4):
        p1, n1, b1 = hmm_step_reference(p1, lr, n1, ks, **kw)
        p2, n2, b2 = hmm_step(p2, lr, n2, kernel_taps(ks), **kw)
    np.testing.assert_allclose(b2, b1, rtol=1e-5, atol=1e-30)


def test_kernel_taps_are_the_nonzero_kernel_entries():
    ks = transition_kernels(2, 0.4)
    dv, du, w, n = kernel_taps(ks)
    for q, k in enumerate(ks):
        assert n[q] == np.count_nonzero(k)
        assert w[q, :n[q]].sum() == pytest.approx(1.0)
        for t in range(n[q]):
            assert k[dv[q, t] + 2, du[q, t] + 2] == w[q, t]


def test_four_channel_warp_is_four_single_plane_warps():
    """The bank's ego-motion warp of the (4, H, W) stack as one 4-channel image changes nothing."""
    rng = np.random.default_rng(5)
    post = rng.random((4, 60, 80)).astype(np.float32)
    Hm = np.array([[1.0, 0.01, 2.3], [-0.008, 1.0, -1.7], [1e-5, -2e-5, 1.0]])
    kw = {"flags": cv2.INTER_LINEAR, "borderMode": cv2.BORDER_CONSTANT, "borderValue": 0}
    four = cv2.warpPerspective(cv2.merge(list(post)), Hm, (80, 60), **kw)
    for q in range(4):
        np.testing.assert_array_equal(four[..., q], cv2.warpPerspective(post[q], Hm, (80, 60), **kw))


@pytest.mark.parametrize("se_px", [(5, 11), (3, 5, 7), (11,), (9, 5)])
def test_cmo_of_the_longest_line_is_the_maximum_over_lengths(se_px):
    rng = np.random.default_rng(len(se_px))
    smooth = cv2.GaussianBlur(rng.uniform(0, 255, (90, 120)).astype(np.float32), (0, 0), 3)
    for img in (rng.integers(0, 256, (90, 120)).astype(np.uint8), np.clip(smooth, 0, 255).astype(np.uint8)):
        img[10:13, 10:14] = 250           # blobs, lines and edges of every size, at the border too
        img[0:2, 50:60] = 0
        img[40, :] = 200
        img[:, 119] = 5
        np.testing.assert_array_equal(cmo_filter(img, se_px), cmo_filter_reference(img, se_px))


def test_median_mad_from_the_histogram_is_numpys():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 10, 101, 7452):
        for hi in (2, 9, 256):
            x = rng.integers(0, hi, n).astype(np.uint8)
            f = x.astype(np.float32)
            m = np.median(f)
            assert median_mad_u8(x) == (float(m), float(np.median(np.abs(f - m))))
    with pytest.raises(ValueError, match="sample"):
        median_mad_u8(np.zeros(0, np.uint8))


def test_clutter_log_lr_is_the_numpy_expression():
    rng = np.random.default_rng(8)
    c8 = rng.integers(0, 80, (50, 70)).astype(np.uint8)
    c = c8.astype(np.float32)
    n = 9
    local = cv2.blur(c, (n, n))
    med, sigma, k, zmax, z0, gain = 3.5, 2.2, 1.0, 25.0, 5.0, 0.6
    want = np.float32(gain) * (np.minimum(c / (sigma + k * np.maximum(local - med, 0.0)), zmax) - np.float32(z0))
    got = clutter_log_lr(c8, cv2.boxFilter(c8, cv2.CV_32S, (n, n), normalize=False), n * n, med, sigma, k, zmax,
                         z0, gain)
    np.testing.assert_array_equal(got, want)


CORES = ((1, 3), (2, 5), (3, 7))


def _counts(pad):
    return ([h * w for h, w in CORES], [(h + 2 * pad) * (w + 2 * pad) - h * w for h, w in CORES])


def test_ring_response_equals_the_box_filter_blob_filter():
    """Sky score (uint8 frame: exact) and terrain change filter (float: float32 rounding)."""
    rng = np.random.default_rng(9)
    pad = 3
    g8 = rng.integers(0, 256, (45, 64)).astype(np.uint8)
    g = g8.astype(np.float32)
    mask = rng.random(g.shape) > 0.3
    padding, geo = ring_geometry(CORES, pad)
    n_core, n_ring = _counts(pad)
    d = [1.7, 2.9, 0.4]
    want = None
    for k, (h, w) in enumerate(CORES):
        s = np.abs(blob_filter(g, h, w, pad)) / np.float32(d[k])
        want = s if want is None else np.maximum(want, s)
        # the strided noise sample of one core
        sample = ring_response(integral_padded(g8, padding), geo[k:k + 1], n_core[k:k + 1], n_ring[k:k + 1],
                               g.shape, step=5)
        np.testing.assert_array_equal(np.abs(sample), np.abs(blob_filter(g, h, w, pad))[::5, ::5])
    want = np.where(mask, want, 0.0).astype(np.float32)
    got = ring_response(integral_padded(g8, padding), geo, n_core, n_ring, g.shape, d=d, mask=mask)
    np.testing.assert_array_equal(got, want)
    change = np.maximum(rng.normal(0, 3, g.shape), 0).astype(np.float32)
    want_t = np.max([blob_filter(change, h, w, pad) for h, w in CORES], axis=0)
    got_t = ring_response(integral_padded(change, padding), geo, n_core, n_ring, g.shape)
    np.testing.assert_allclose(got_t, want_t, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("shape", [(48, 70), (9, 12)])
@pytest.mark.parametrize("change_px", [1, 2])
def test_change_integral_is_dilate_erode_change_then_padded_integral(shape, change_px):
    """Bit for bit: the fused change + padding + integral against OpenCV's three steps."""
    rng = np.random.default_rng(change_px)
    gray = rng.uniform(0, 255, shape).astype(np.float32)
    prev = (gray + rng.normal(0, 6, shape)).astype(np.float32)
    valid = rng.random(shape) > 0.1
    padding, _ = ring_geometry(CORES, 3)
    k = np.ones((2 * change_px + 1,) * 2, np.uint8)
    want = integral_padded(masked_change(gray, cv2.dilate(prev, k), cv2.erode(prev, k), valid), padding)
    np.testing.assert_array_equal(change_integral(gray, prev, valid, change_px, padding), want)


def test_masked_change_terrain_score_and_horizon_mask_are_the_numpy_expressions():
    rng = np.random.default_rng(10)
    H, W = 40, 60
    gray, hi, lo = (rng.uniform(0, 255, (H, W)).astype(np.float32) for _ in range(3))
    valid, struct = rng.random((H, W)) > 0.2, rng.random((H, W)) > 0.5
    want = np.where(valid, np.maximum(gray - hi, 0) + np.maximum(lo - gray, 0), 0).astype(np.float32)
    np.testing.assert_array_equal(masked_change(gray, hi, lo, valid), want)
    best, busy, sky = (rng.normal(0, 3, (H, W)).astype(np.float32) for _ in range(3))
    busy = np.abs(busy)
    noise, k = 0.37, 2.0
    want = np.where(struct, np.where(valid, best / (noise + k * busy), 0.0), sky).astype(np.float32)
    np.testing.assert_array_equal(terrain_score(best, busy, valid, struct, sky, noise, k), want)
    uu = np.arange(W, dtype=np.float32) * np.float32(0.13)
    vv = np.arange(H, dtype=np.float32) * np.float32(-0.99) + np.float32(17.2)
    m = struct.copy()
    np.testing.assert_array_equal(or_below_line(m, uu, vv), struct | (uu[None, :] + vv[:, None] <= 0))


def test_and_coverage_is_the_nearest_warp_of_ones():
    """Bit for bit OpenCV's nearest-neighbour warp of a frame of ones (ANDed into the mask) on random
    homographies (shifts, shears, strong perspective, partly uncovered outputs, bands of any height), or a
    decline (None) where a pixel lands too near an edge to decide by arithmetic; and it declines a
    denominator of exactly 0 at a pixel (OpenCV maps that pixel to the source's corner)."""
    rng = np.random.default_rng(11)
    H, W = 120, 188
    ones = np.ones((H, W), np.uint8)
    checked = partial = 0
    for _ in range(600):
        Hb = int(rng.integers(1, H + 1))
        s = float(rng.choice([0.3, 3.0, 12.0, 40.0]))
        p = float(rng.choice([3e-5, 1e-3, 1e-2]))
        M = near_identity_homography(rng, s, 0.02, 0.05, p)
        valid = rng.random((Hb, W)) > 0.1
        cover = cv2.warpPerspective(ones, M, (W, Hb), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                                    borderValue=0)
        got = and_coverage(M, (H, W), valid)
        if got is not None:
            np.testing.assert_array_equal(got, valid & cover.view(bool))
            checked += 1
            partial += not cover.all()
    assert checked > 590 and partial > 300, (checked, partial)
    Minv = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.01, 0, -0.5]])      # w = 0 at column 50
    assert and_coverage(np.linalg.inv(Minv), (H, W), np.ones((H, W), bool)) is None


@pytest.mark.parametrize("density", [0.001, 0.01, 0.2])
def test_sparse_local_maxima_equal_the_dense_dilation(density):
    rng = np.random.default_rng(int(density * 1000))
    H, W = 80, 100
    score = np.where(rng.random((H, W)) < density, rng.integers(1, 6, (H, W)), 0).astype(np.float32)
    score[10, 10] = score[10, 12] = 9.0           # a tie inside one neighbourhood: both stay peaks
    score[0, 0] = 7.0                             # at the border
    masks = (rng.random((H, W)) > 0.4, np.ones((H, W), bool))
    for thr in (0.0, 2.0):
        got = sparse_local_maxima(score, masks, thr, radius_px=4, max_count=15)
        for mask, (vs, us) in zip(masks, got):
            wv, wu = local_maxima(np.where(mask, score, 0.0).astype(np.float32), thr, radius_px=4, max_count=15)
            np.testing.assert_array_equal(vs, wv)
            np.testing.assert_array_equal(us, wu)
        vs, us = sparse_local_maxima(score, masks[0], thr, radius_px=4, max_count=15)
        np.testing.assert_array_equal(vs, got[0][0])
        np.testing.assert_array_equal(us, got[0][1])
    with pytest.raises(ValueError, match="threshold"):
        sparse_local_maxima(score, masks[0], -1.0)


def test_residual_sizes_measure_the_blob_around_each_peak():
    img = np.full((60, 80), 120.0, np.float32)
    img[20:22, 30:37] = 60.0                      # 7 x 2 dark streak
    img[40:45, 10:13] = 200.0                     # 3 x 5 bright blob
    sizes = residual_sizes(img, np.array([20, 42, 5]), np.array([33, 11, 70]))
    assert list(sizes[:2]) == [7.0, 5.0]


@pytest.mark.parametrize("method", ["baseline", "sztaki", "cmo_hmm", "cmo_viterbi"])
def test_false_alarm_hygiene_on_intruder_free_degenerate_frames(method):
    """Blank, saturated and noise-only frames (uint8 and float): no declaration, and every candidate list
    is clean (finite scores, sorted, one candidate per pixel, inside the frame)."""
    from evaluation.detection import FrameContext, make_detector

    H, W = 120, 160
    K = np.array([[150.0, 0, (W - 1) / 2], [0, 150.0, (H - 1) / 2], [0, 0, 1]])
    R = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])
    rng = np.random.default_rng(11)
    kinds = {
        "grey": lambda k: np.full((H, W), 128, np.uint8),
        "black": lambda k: np.zeros((H, W, 3), np.uint8),
        "white": lambda k: np.full((H, W), 255, np.uint8),
        "noise": lambda k: np.clip(128 + rng.normal(0, 2, (H, W)), 0, 255).astype(np.uint8),
        "float": lambda k: np.full((H, W), 0.5, np.float32),
    }
    for name, make in kinds.items():
        det = make_detector(method)
        for k in range(5):
            res = det.detect(make(k), FrameContext(frame=k, K=K, R_cam_from_world=R))
            assert res.ok, (name, res.reason)
            assert not res.declared, (name, k, res.declared)
            scores = [c.score for c in res.candidates]
            assert all(np.isfinite(scores)) and scores == sorted(scores, reverse=True), name
            uv = [(c.u, c.v) for c in res.candidates]
            assert len(set(uv)) == len(uv), name
            assert all(0 <= u < W and 0 <= v < H for u, v in uv), name
