"""Frozen reference: ``evaluation/detection/sztaki.py`` as it was before the speed work of 2026-12-15 15:50 UTC
(issue 13). The tests compare the current detector with it (tests/test_detection_sztaki_speed.py): the same
candidates, declared flags and ``span_px`` bit for bit, scores within float64 summation order. Not used by
the package; the options are the package's own (:class:`evaluation.detection.sztaki.SztakiOptions`).
"""

from __future__ import annotations

import cv2
import numba as nb
import numpy as np

from evaluation.detection.base import (
    Candidate,
    Detector,
    FrameContext,
    horizon_line,
    rotation_homography,
)
from evaluation.detection.kernels import (
    change_integral,
    integral_padded,
    or_below_line,
    ring_geometry,
    ring_response,
    sparse_local_maxima,
    terrain_score,
)
from evaluation.detection.sztaki import SztakiOptions

__all__ = ["SztakiDetectorReference"]


def _robust_sigma(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return 1.0
    med = np.median(x)
    return float(1.4826 * np.median(np.abs(x - med))) + 1e-3


def blob_filter(gray: np.ndarray, core_h: int, core_w: int, pad: int) -> np.ndarray:
    """Zero-sum centre-surround response of a ``core_h`` x ``core_w`` box in a padded box (float32).

    Parameters
    ----------
    gray : (H, W) float32 ndarray

    Returns
    -------
    (H, W) float32 ndarray: mean of the core minus mean of the surround ring.
    """
    sh, sw = core_h + 2 * pad, core_w + 2 * pad
    core = cv2.boxFilter(gray, cv2.CV_32F, (core_w, core_h), normalize=False, borderType=cv2.BORDER_REFLECT)
    outer = cv2.boxFilter(gray, cv2.CV_32F, (sw, sh), normalize=False, borderType=cv2.BORDER_REFLECT)
    n_core, n_ring = core_h * core_w, sh * sw - core_h * core_w
    return core / n_core - (outer - core) / n_ring


def directional_contrast(gray: np.ndarray, vs, us, cores, pad: int) -> np.ndarray:
    """Core mean minus the mean of each of the four strips around it (above, below, left, right), per core.

    A blob differs from its background on every side with the same sign; a step edge (a skyline, a coast)
    differs from one side only. The core of (h, w) covers rows ``v - (h-1)//2 .. v + h//2`` and columns
    ``u - (w-1)//2 .. u + w//2``; the strips are ``pad`` px wide (above/below as wide as the core plus the pad
    on both sides).

    Parameters
    ----------
    gray : (H, W) ndarray
    vs, us : (N,) int ndarrays
    cores : sequence of (h, w)
    pad : int

    Returns
    -------
    (len(cores), 4, N) float64 ndarray
    """
    I, vs, us = _padded_integral(gray, vs, us, cores, pad)

    # per core the inclusive (r0, r1, c0, c1) offsets of the core and of the strips above, below, left, right;
    # the box means in one compiled pass over the points (the same float64 operations, in the same order, as
    # :func:`_directional_contrast_reference`: bit for bit)
    boxes = np.empty((len(cores), 5, 4), np.intp)
    for k, (h, w) in enumerate(cores):
        t, b, l, r = -((int(h) - 1) // 2), int(h) // 2, -((int(w) - 1) // 2), int(w) // 2
        boxes[k] = [(t, b, l, r), (t - pad, t - 1, l - pad, r + pad), (b + 1, b + pad, l - pad, r + pad),
                    (t, b, l - pad, l - 1), (t, b, r + 1, r + pad)]
    out = np.empty((len(cores), 4, len(vs)))
    _directional_contrast_kernel(I, np.ascontiguousarray(vs), np.ascontiguousarray(us), boxes, out)
    return out


def _padded_integral(gray, vs, us, cores, pad):
    """Integral image of the reflect-padded frame and the points shifted into it (boxes never leave it)."""
    P = max(max(int(c[0]) for c in cores), max(int(c[1]) for c in cores)) + pad + 1
    I = cv2.integral(np.pad(np.asarray(gray, np.float64), P, mode="reflect"))
    return I, np.asarray(vs, np.intp) + P, np.asarray(us, np.intp) + P


@nb.njit(cache=True, nogil=True)
def _directional_contrast_kernel(I, vs, us, boxes, out):
    for k in range(boxes.shape[0]):
        for i in range(len(vs)):
            v, u = vs[i], us[i]
            core = 0.0
            for s in range(5):
                r0, r1, c0, c1 = boxes[k, s, 0], boxes[k, s, 1], boxes[k, s, 2], boxes[k, s, 3]
                a = I[v + r1 + 1, u + c1 + 1] - I[v + r0, u + c1 + 1] - I[v + r1 + 1, u + c0] + I[v + r0, u + c0]
                m = a / float((r1 - r0 + 1) * (c1 - c0 + 1))
                if s == 0:
                    core = m
                else:
                    out[k, s - 1, i] = core - m


def _directional_contrast_reference(gray: np.ndarray, vs, us, cores, pad: int) -> np.ndarray:
    """The NumPy reference of :func:`directional_contrast` (before the compiled pass; the tests compare them)."""
    I, vs, us = _padded_integral(gray, vs, us, cores, pad)

    def mean(r0, r1, c0, c1):  # inclusive offsets
        a = I[vs + r1 + 1, us + c1 + 1] - I[vs + r0, us + c1 + 1] - I[vs + r1 + 1, us + c0] + I[vs + r0, us + c0]
        return a / float((r1 - r0 + 1) * (c1 - c0 + 1))

    out = np.empty((len(cores), 4, len(vs)))
    for k, (h, w) in enumerate(cores):
        t, b, l, r = -((int(h) - 1) // 2), int(h) // 2, -((int(w) - 1) // 2), int(w) // 2
        core = mean(t, b, l, r)
        out[k, 0] = core - mean(t - pad, t - 1, l - pad, r + pad)
        out[k, 1] = core - mean(b + 1, b + pad, l - pad, r + pad)
        out[k, 2] = core - mean(t, b, l - pad, l - 1)
        out[k, 3] = core - mean(t, b, r + 1, r + pad)
    return out


def _sign_consistent_min(d: np.ndarray) -> np.ndarray:
    """(..., 4, N) -> (..., N): the smallest |difference| where all four share a sign, else 0."""
    pos = (d > 0).all(axis=-2)
    neg = (d < 0).all(axis=-2)
    m = np.abs(d).min(axis=-2)
    return np.where(pos | neg, m, 0.0)


class SztakiDetectorReference(Detector):
    """Edge-density region split; blob filter in the sky; registered frame difference against terrain."""

    name = "sztaki"

    def __init__(self, options: SztakiOptions | None = None):
        self.options = options or SztakiOptions()
        if not isinstance(self.options, SztakiOptions):
            raise TypeError(f"options: expected SztakiOptions, got {type(self.options).__name__}")
        self.reset()

    def reset(self):
        self._prev = None
        self._prev_R = None

    def structured_mask(self, gray: np.ndarray) -> np.ndarray:
        """(H, W) bool: terrain / cloud (True) versus sky (False), from the edge density.

        Computed at a quarter of the resolution (a region split, not a pixel classification) and
        brought back with nearest-neighbour interpolation.
        """
        o = self.options
        H, W = gray.shape
        f = 4 if min(H, W) >= 64 else 1
        small = cv2.resize(gray, (W // f, H // f), interpolation=cv2.INTER_AREA) if f > 1 else gray
        gx = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(small, cv2.CV_32F, 0, 1, ksize=3)
        mag = cv2.magnitude(gx, gy)
        # edge threshold from the pixel noise: the median absolute gradient of the smoothest quarter
        q = np.sort(mag[::2, ::2].ravel())
        noise = float(np.median(q[: max(1, len(q) // 4)])) * 2.0 + 0.5
        edges = (mag > o.edge_k * noise).astype(np.float32)
        k = max(3, (o.density_px // f) | 1)
        dens = cv2.blur(edges, (k, k))
        m = (dens > o.density_threshold).astype(np.uint8)
        c = max(3, (o.close_px // f) | 1)
        kern = np.ones((c, c), np.uint8)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, kern)
        o_ = max(3, (o.min_region_px // f) | 1)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((o_, o_), np.uint8))  # an aircraft is not terrain
        if f > 1:
            m = cv2.resize(m, (W, H), interpolation=cv2.INTER_NEAREST)
        return m.astype(bool)

    def _counts(self):
        o, p = self.options, self.options.surround_pad
        n_core = [int(ch) * int(cw) for ch, cw in o.cores]
        n_ring = [(int(ch) + 2 * p) * (int(cw) + 2 * p) - int(ch) * int(cw) for ch, cw in o.cores]
        return n_core, n_ring

    def _blob_score(self, img, region, noise_region=None):
        """Sky score: per core ``|blob_filter|`` over its robust noise in ``region``, maximum over the cores,
        0 outside ``region`` (the noise from ``noise_region``, default ``region``): every box sum from one integral image (exact integers for a uint8 frame, so
        the same values as ``cv2.boxFilter`` on the float grey), then one fused pass
        (:func:`.kernels.ring_response`)."""
        o = self.options
        padding, geo = ring_geometry(o.cores, o.surround_pad)
        I = integral_padded(img, padding)
        n_core, n_ring = self._counts()
        sub_m = (region if noise_region is None else noise_region)[::5, ::5]
        d = []
        for k in range(len(o.cores)):
            # the noise from the 1/25 sample, computed at the sample's pixels only
            sub_r = np.abs(ring_response(I, geo[k:k + 1], n_core[k:k + 1], n_ring[k:k + 1], img.shape, step=5))
            sel = sub_r[sub_m] if sub_m.any() else sub_r.ravel()
            # sigma of a zero-mean response from its absolute values: median |r| = 0.6745 sigma
            d.append(float(np.median(sel)) / 0.6745 + 1e-3)
        return ring_response(I, geo, n_core, n_ring, img.shape, d=d, mask=region)

    def _band_score(self, gray, sky, band):
        """Skyline band score (H, W) float32: per core the sign-consistent minimum of the four directional
        contrasts (:func:`directional_contrast`) over its robust noise on a sample of the sky, the maximum
        over the cores; 0 outside ``band``. The skyline's step edge, which the centre-surround filter
        answers strongly, differs from one side only and scores ~0; an aircraft above it differs from all."""
        o = self.options
        out = np.zeros(gray.shape, np.float32)
        bv, bu = np.nonzero(band)
        sv, su = np.nonzero(sky[::10, ::10])     # the noise from a 1/100 sample of the sky
        sv, su = sv * 10, su * 10
        d_band = directional_contrast(gray, bv, bu, o.cores, o.surround_pad)
        if len(sv) >= 50:
            d_sky = directional_contrast(gray, sv, su, o.cores, o.surround_pad)
            # per core: the noise of one directional contrast in the sky (median |d| = 0.6745 sigma)
            sig = np.median(np.abs(d_sky), axis=(1, 2)) / 0.6745 + 1e-3
        else:
            sig = np.full(len(o.cores), 1.0)
        sc = _sign_consistent_min(d_band) / sig[:, None]
        out[bv, bu] = sc.max(axis=0)
        return out

    def _detect(self, gray, ctx: FrameContext):
        o = self.options
        H, W = gray.shape
        struct = self.structured_mask(gray)
        band = None
        if o.skyline_px > 0 and struct.any() and not struct.all():
            # the structured pixels next to the sky (before the horizon line is added: the band ends there)
            k = 2 * int(o.skyline_px) + 1
            # a square (Chebyshev) neighbourhood: OpenCV's rectangular dilation is separable and fast
            near_sky = cv2.dilate((~struct).view(np.uint8), np.ones((k, k), np.uint8))
            band = struct & near_sky.view(bool)
        if o.use_horizon and ctx.K is not None and ctx.R_cam_from_world is not None:
            # with an attitude, smooth fields below the horizon are not sky [reconstructed]
            line = horizon_line(ctx.K, ctx.R_cam_from_world)
            if np.all(np.isfinite(line)):
                uu = np.arange(W, dtype=np.float32) * np.float32(line[0])
                vv = np.arange(H, dtype=np.float32) * np.float32(line[1]) + np.float32(line[2])
                or_below_line(struct, uu, vv)          # struct |= uu[None, :] + vv[:, None] <= 0
                if band is not None:
                    below = np.zeros_like(struct)
                    or_below_line(below, uu, vv)
                    band &= ~below
        sky = ~struct
        if band is not None and not band.any():
            band = None
        g8 = getattr(self, "_gray_u8", None)
        img = g8 if g8 is not None and g8.shape == gray.shape else gray
        if band is None:
            score = self._blob_score(img, sky) if sky.any() else np.zeros_like(gray)
            blob = None
        else:
            score = self._blob_score(img, sky) if sky.any() else np.zeros_like(gray)
            blob = self._band_score(gray, sky, band)
        reason = "ok"
        if struct.any() and o.terrain:
            if self._prev is None or self._prev.shape != gray.shape:
                reason = "warming_up"  # terrain needs a previous frame
            else:
                prev = self._prev
                valid = np.ones((H, W), np.uint8)
                if ctx.K is not None and ctx.R_cam_from_world is not None and self._prev_R is not None:
                    Hm = rotation_homography(ctx.K, ctx.R_cam_from_world @ self._prev_R.T)
                    if not np.array_equal(Hm, np.eye(3)):   # the identity warp is an exact copy: skip it
                        prev = cv2.warpPerspective(prev, Hm, (W, H), flags=cv2.INTER_LINEAR,
                                                   borderMode=cv2.BORDER_REPLICATE)
                        valid = cv2.warpPerspective(valid, Hm, (W, H), flags=cv2.INTER_NEAREST,
                                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                # change against the previous frame's neighbourhood range [min, max] (+-change_px): what
                # residual misregistration and parallax move by a few pixels is not a change
                hmax = max(int(c[0]) for c in o.cores)
                margin = hmax + 2 * o.surround_pad + o.change_px
                valid = cv2.erode(valid, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)).view(bool)
                # the masked change goes straight into the padded frame of its integral image
                padding, geo = ring_geometry(o.cores, o.surround_pad)
                I = change_integral(gray, prev, valid, int(o.change_px), padding)
                best = ring_response(I, geo, *self._counts(), gray.shape)
                sv = (struct & valid)[::5, ::5]
                noise = _robust_sigma(best[::5, ::5][sv]) if sv.any() else 1.0
                # local clutter (CFAR-like) [reconstructed]: where parallax or misregistration change a
                # whole area (the near terrain), a change is no evidence; a lone compact change is
                busy = cv2.blur(np.abs(best), (o.clutter_px, o.clutter_px))
                score = terrain_score(best, busy, valid, struct, score, noise, o.clutter_k)
        if blob is not None:
            score = np.where(band, np.maximum(score, blob), score).astype(np.float32)
        self._prev = gray
        self._prev_R = None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float)
        b = max(int(c[1]) for c in o.cores) // 2 + o.surround_pad + 1  # filter borders are not evidence
        score[:b], score[-b:], score[:, :b], score[:, -b:] = 0, 0, 0, 0
        # candidates per region: the terrain's many changes must not crowd the sky's few out of the list
        vs, us = [], []
        regions = (sky, struct) if band is None else (sky, struct & ~band, band)
        for a, b_ in sparse_local_maxima(score, regions, o.candidate_score, radius_px=4,
                                         max_count=o.max_candidates):
            vs.append(a)
            us.append(b_)
        vs, us = np.concatenate(vs).astype(int), np.concatenate(us).astype(int)
        sizes = residual_sizes_reference(gray, vs, us)
        cands = []
        for v, u, sz in zip(vs, us, sizes):
            sc = float(score[v, u])
            # the band is scored on the sky's scale
            thr = o.declare_score_terrain if struct[v, u] and not (band is not None and band[v, u]) else o.declare_score
            cands.append(Candidate(float(u), float(v), float(sz), sc, detected=sc >= thr))
        return reason, cands


def residual_sizes_reference(gray: np.ndarray, vs, us, *, background_px: int = 15, half: int = 16) -> np.ndarray:
    """Apparent size of the blob at each peak from the grey residual against a local box background.

    In a window of ``2 half + 1`` px around each peak the residual ``|gray - box(gray)|`` is taken at half
    its value at (or next to) the peak; the blob is the connected pixels above that level; its size is
    the larger side of their bounding box, px.

    Parameters
    ----------
    gray : (H, W) float32 ndarray
    vs, us : (M,) int ndarrays

    Returns
    -------
    (M,) ndarray
    """
    H, W = gray.shape
    out = np.zeros(len(vs))
    for i, (v, u) in enumerate(zip(vs, us)):
        v0, v1, u0, u1 = max(0, v - half), min(H, v + half + 1), max(0, u - half), min(W, u + half + 1)
        win = gray[v0:v1, u0:u1]
        res = np.abs(win - cv2.blur(win, (background_px, background_px), borderType=cv2.BORDER_REFLECT))
        pv, pu = v - v0, u - u0
        peak = res[max(0, pv - 1):pv + 2, max(0, pu - 1):pu + 2].max()
        _, lab, stats, _ = cv2.connectedComponentsWithStats((res > 0.5 * peak).view(np.uint8), connectivity=8)
        near = lab[max(0, pv - 1):pv + 2, max(0, pu - 1):pu + 2]
        c = int(near.max())
        # the component's bounding box from the labelling's own statistics (what blob_size measures)
        out[i] = float(max(stats[c, cv2.CC_STAT_WIDTH], stats[c, cv2.CC_STAT_HEIGHT])) if c > 0 else 1.0
    return out
