"""The thesis group's detector [reconstructed; SZTAKI: Zsedrovits, Zarándy, Bauer et al., IEEE AESM 2016].

What the papers describe, and our reading of it where they are not specific [reconstructed]:

1. *Region split by edge density* (and, when the attitude is known, the horizon line: a smooth field
   below it is not sky): structured regions (terrain, clouds) have many edges, the sky few. We
   threshold the Sobel gradient magnitude at ``edge_k`` times its robust noise level, take the fraction
   of edge pixels in a ``density_px`` box, and call a pixel structured when that fraction exceeds
   ``density_threshold``; the structured mask is closed (holes the size of an aircraft are filled) so
   that an intruder's own edges do not carve sky out of terrain or terrain out of sky.
2. *In the sky*: a 2-D filter tuned to horizontally elongated blobs 2-3 px high: a zero-sum kernel whose
   core is a ``core_h`` x ``core_w`` box and whose surround is a ``surround_h`` x ``surround_w`` box
   (centre-surround difference of boxes; the distant aircraft is a short horizontal streak: the wing).
   Two core widths cover small and larger spans. The absolute response (the aircraft may be brighter or
   darker than the sky) over the robust noise of the response in the sky is the score.
3. *Against terrain*: an inter-frame method. The previous frame is registered onto the current one by
   the rotation between them (the infinite homography ``K R K^-1``: ground truth or estimated attitude;
   identity without one); a pixel's change is how far it leaves the range [min, max] of the registered
   previous frame within ``change_px`` (what residual misregistration and parallax move by a pixel is
   not a change); the change image is filtered by the same blob kernel, in noise units. Known limit of
   any inter-frame method: an intruder on a collision course keeps its bearing, so after derotation it
   barely moves; it shows up only by its growth (looming) and by the own aircraft's lateral motion.

A candidate is declared when its score reaches ``declare_score`` (sky) / ``declare_score_terrain``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba as nb
import numpy as np

from .base import (
    Candidate,
    Detector,
    FrameContext,
    horizon_line,
    residual_sizes,
    rotation_homography,
)
from .kernels import (
    and_coverage,
    change_integral,
    integral_padded,
    or_below_line,
    ring_geometry,
    ring_response,
    row_span,
    sparse_local_maxima,
    terrain_score,
)

__all__ = ["SztakiDetector", "SztakiOptions"]


@dataclass(frozen=True, kw_only=True)
class SztakiOptions:
    """Options of :class:`SztakiDetector` (see the module docstring for what each step does).

    Parameters
    ----------
    edge_k : float
    density_px : int
        Box (odd, px) of the edge density.
    density_threshold : float
        Fraction of edge pixels above which a pixel is structured.
    close_px : int
        Closing of the structured mask (px).
    min_region_px : int
        Opening of the structured mask (px): a structured region must be larger than this, so that the
        edges of an aircraft up to about this size do not make it "terrain".
    cores : tuple of (int, int)
        Blob-filter cores, (height, width) px: horizontally elongated, 1-3 px tall (a distant wing is a
        1-2 px streak once the renderer's and the sensor's blur spread it).
    surround_pad : int
        The surround extends the core by this on each side (px).
    change_px : int
        Terrain: a pixel has changed when it leaves the range of the registered previous frame within
        this radius (tolerates residual misregistration and parallax of that size).
    clutter_px, clutter_k : int, float
        Terrain score = filtered change / (noise + clutter_k * mean |filtered change| over clutter_px).
    terrain : bool
        Run the inter-frame method in structured regions (False: sky only).
    use_horizon : bool
        With a known attitude, everything below the horizon line is "structured" too (smooth fields
        have a low edge density but are not sky).
    declare_score, declare_score_terrain : float
        Operating point: declared when the score reaches these (sky / terrain candidates).
    candidate_score : float
        Candidates (reported, not declared) from this score up.
    max_candidates : int
        Per region (sky, structured, skyline band).
    skyline_px : int
        Skyline band: structured pixels within this distance (px, Chebyshev) of the sky region, and above the
        horizon line when the attitude is known, are scored by the sky blob filter too (the maximum of it
        and the inter-frame score), with their own candidate list. The region split is coarse (a 15 px
        density box at a quarter of the resolution, closed over 15 px), so it widens the skyline by up
        to ~15 px and an aircraft just above a ridge falls inside it, where the inter-frame score of an
        intruder on a collision course (no motion after derotation) is weak. The band's sky score is not
        the centre-surround filter (a skyline's step edge answers it as strongly as an aircraft) but
        the sign-consistent minimum of the core's contrast to the four strips around it
        (:func:`directional_contrast`): a blob differs from every side, an edge from one. Ridge peaks
        still pass; the verification stage tells an isolated blob from a ridge (:mod:`.confirm`).
        0: off (the reconstruction as described).
    """

    edge_k: float = 4.0
    density_px: int = 15
    density_threshold: float = 0.08
    close_px: int = 15
    min_region_px: int = 33
    cores: tuple = ((1, 3), (2, 5), (3, 7))
    surround_pad: int = 3
    change_px: int = 1
    clutter_px: int = 31
    clutter_k: float = 2.0
    terrain: bool = True
    use_horizon: bool = True
    declare_score: float = 8.0
    declare_score_terrain: float = 8.0
    candidate_score: float = 4.0
    max_candidates: int = 15
    skyline_px: int = 0

    def __post_init__(self):
        for name in ("density_px", "close_px", "min_region_px", "surround_pad", "max_candidates"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}: {v!r} is not allowed; expected a positive integer")
        if not isinstance(self.skyline_px, (int, np.integer)) or not 0 <= self.skyline_px <= 64:
            raise ValueError(f"skyline_px: {self.skyline_px!r} is not allowed; expected an integer in [0, 64]")
        if not self.cores or any(len(c) != 2 or int(c[0]) < 1 or int(c[1]) < 1 for c in self.cores):
            raise ValueError(f"cores: {self.cores!r} is not allowed; expected (height, width) pairs of positive px")
        if not 0 < self.density_threshold < 1:
            raise ValueError(f"density_threshold: {self.density_threshold!r}; expected in (0, 1)")
        if self.candidate_score > min(self.declare_score, self.declare_score_terrain):
            raise ValueError("candidate_score: must not exceed declare_score / declare_score_terrain")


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


def directional_contrast(gray: np.ndarray, vs, us, cores, pad: int, *, integral=None) -> np.ndarray:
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
    integral : ndarray or None
        :func:`padded_integral` of ``gray`` for these ``cores`` and ``pad`` (several point sets of one frame
        share it); None: computed here.

    Returns
    -------
    (len(cores), 4, N) float64 ndarray
    """
    P = _integral_padding(cores, pad)
    I = padded_integral(gray, cores, pad) if integral is None else integral
    vs, us = np.asarray(vs, np.intp) + P, np.asarray(us, np.intp) + P

    # per core the inclusive (r0, r1, c0, c1) offsets of the core and of the strips above, below, left, right;
    # the box means in one compiled pass over the points (the same float64 operations, in the same order, as
    # :func:`_directional_contrast_reference`: bit for bit)
    out = np.empty((len(cores), 4, len(vs)))
    _directional_contrast_kernel(I, np.ascontiguousarray(vs), np.ascontiguousarray(us), _contrast_boxes(cores, pad),
                                 out)
    return out


def _contrast_boxes(cores, pad) -> np.ndarray:
    """(K, 5, 4) inclusive (r0, r1, c0, c1) offsets per core: the core, then the strips above, below, left, right."""
    boxes = np.empty((len(cores), 5, 4), np.intp)
    for k, (h, w) in enumerate(cores):
        t, b, l, r = -((int(h) - 1) // 2), int(h) // 2, -((int(w) - 1) // 2), int(w) // 2
        boxes[k] = [(t, b, l, r), (t - pad, t - 1, l - pad, r + pad), (b + 1, b + pad, l - pad, r + pad),
                    (t, b, l - pad, l - 1), (t, b, r + 1, r + pad)]
    return boxes


def band_score(gray, band, cores, pad, sigma, out, *, integral=None):
    """``out[band] = max_k sign_consistent_min(directional_contrast_k) / sigma_k`` over the pixels of ``band``.

    What ``_sign_consistent_min(directional_contrast(...)) / sigma[:, None]`` at ``np.nonzero(band)``, its
    maximum over the cores and the float32 assignment give, bit for bit, without the (K, 4, N) intermediate
    arrays: compiled, row by row; a row whose band pixels fill at least half of their column span is computed
    along the span (contiguous, vectorised), a sparse row pixel by pixel (the same operations).

    Parameters
    ----------
    gray : (H, W) ndarray
    band : (H, W) bool ndarray
    cores, pad : as :func:`directional_contrast`
    sigma : (K,) float64 ndarray
    out : (H, W) float32 ndarray, written at the band's pixels
    integral : as :func:`directional_contrast`
    """
    P = _integral_padding(cores, pad)
    I = padded_integral(gray, cores, pad) if integral is None else integral
    _band_kernel(I, np.ascontiguousarray(band), P, _contrast_boxes(cores, pad), np.asarray(sigma, np.float64), out)
    return out


@nb.njit(cache=True, nogil=True)
def _core_minus_flanks(I, v, u, boxes, k, d):
    # the mean of core box k minus the means of its four flank boxes, at (v, u) of the padded integral I
    core = 0.0
    for s in range(5):
        r0, r1, c0, c1 = boxes[k, s, 0], boxes[k, s, 1], boxes[k, s, 2], boxes[k, s, 3]
        a = I[v + r1 + 1, u + c1 + 1] - I[v + r0, u + c1 + 1] - I[v + r1 + 1, u + c0] + I[v + r0, u + c0]
        m = a / float((r1 - r0 + 1) * (c1 - c0 + 1))
        if s == 0:
            core = m
        else:
            d[s - 1] = core - m


@nb.njit(cache=True, nogil=True)
def _band_point(I, v, u, boxes, sig):
    # one pixel (v, u already shifted into the padded integral): the maximum over the cores
    best = 0.0
    d = np.empty(4)
    for k in range(boxes.shape[0]):
        _core_minus_flanks(I, v, u, boxes, k, d)
        pos = d[0] > 0 and d[1] > 0 and d[2] > 0 and d[3] > 0
        neg = d[0] < 0 and d[1] < 0 and d[2] < 0 and d[3] < 0
        m = min(min(abs(d[0]), abs(d[1])), min(abs(d[2]), abs(d[3])))
        x = (m if (pos or neg) else 0.0) / sig[k]
        if k == 0 or x > best:
            best = x
    return best


@nb.njit(cache=True, nogil=True)
def _band_kernel(I, band, P, boxes, sig, out):
    H, W = band.shape
    K = boxes.shape[0]
    best = np.empty(W)
    core = np.empty(W)
    dmin = np.empty(W)
    npos = np.empty(W, np.int64)
    nneg = np.empty(W, np.int64)
    for v in range(H):
        mrow = band[v]
        j0, j1 = row_span(mrow, W)
        if j1 == j0:
            continue
        n = j1 - j0
        cnt = 0
        for j in range(j0, j1):
            cnt += mrow[j]
        o = out[v]
        if 2 * cnt < n:                         # sparse row: pixel by pixel
            for j in range(j0, j1):
                if mrow[j]:
                    o[j] = np.float32(_band_point(I, v + P, j + P, boxes, sig))
            continue
        # dense row: every box mean along the span, the same float64 operations as _band_point
        for k in range(K):
            for s in range(5):
                r0, r1, c0, c1 = boxes[k, s, 0], boxes[k, s, 1], boxes[k, s, 2], boxes[k, s, 3]
                area = float((r1 - r0 + 1) * (c1 - c0 + 1))
                top, bot = I[v + P + r0], I[v + P + r1 + 1]
                a_, b_ = j0 + P + c0, j0 + P + c1 + 1
                t0, t1, b0, b1 = top[a_:a_ + n], top[b_:b_ + n], bot[a_:a_ + n], bot[b_:b_ + n]
                if s == 0:
                    for j in range(n):
                        core[j] = (b1[j] - t1[j] - b0[j] + t0[j]) / area
                    continue
                for j in range(n):
                    dd = core[j] - (b1[j] - t1[j] - b0[j] + t0[j]) / area
                    ad = abs(dd)
                    if s == 1:
                        dmin[j] = ad
                        npos[j] = 1 if dd > 0 else 0
                        nneg[j] = 1 if dd < 0 else 0
                    else:
                        dmin[j] = min(dmin[j], ad)
                        npos[j] += 1 if dd > 0 else 0
                        nneg[j] += 1 if dd < 0 else 0
            sk = sig[k]
            for j in range(n):
                x = (dmin[j] if (npos[j] == 4 or nneg[j] == 4) else 0.0) / sk
                if k == 0 or x > best[j]:
                    best[j] = x
        for j in range(n):
            if mrow[j0 + j]:
                o[j0 + j] = np.float32(best[j])


def _integral_padding(cores, pad) -> int:
    return max(max(int(c[0]) for c in cores), max(int(c[1]) for c in cores)) + pad + 1


def padded_integral(gray: np.ndarray, cores, pad: int, gray_u8=None) -> np.ndarray:
    """float64 integral image of the frame reflect-padded (np.pad's "reflect", OpenCV's BORDER_REFLECT_101)
    for :func:`directional_contrast`. With ``gray_u8`` (the uint8 frame ``gray`` was converted from: equal
    values) the sums are taken from it: exact integers, the same float64 values as from ``gray``, and
    ~50x faster than OpenCV's float64 integral."""
    P = _integral_padding(cores, pad)
    if P >= min(gray.shape):        # reflected more than once: np.pad's values
        return cv2.integral(np.pad(np.asarray(gray, np.float64), P, mode="reflect"))
    if gray_u8 is not None and gray_u8.shape == gray.shape and gray_u8.dtype == np.uint8:
        return cv2.integral(cv2.copyMakeBorder(gray_u8, P, P, P, P, cv2.BORDER_REFLECT_101), sdepth=cv2.CV_64F)
    return cv2.integral(cv2.copyMakeBorder(np.asarray(gray, np.float64), P, P, P, P, cv2.BORDER_REFLECT_101))


def _padded_integral(gray, vs, us, cores, pad):
    """Integral image of the reflect-padded frame and the points shifted into it (boxes never leave it)."""
    P = max(max(int(c[0]) for c in cores), max(int(c[1]) for c in cores)) + pad + 1
    I = cv2.integral(np.pad(np.asarray(gray, np.float64), P, mode="reflect"))
    return I, np.asarray(vs, np.intp) + P, np.asarray(us, np.intp) + P


@nb.njit(cache=True, nogil=True)
def _directional_contrast_kernel(I, vs, us, boxes, out):
    for k in range(boxes.shape[0]):
        for i in range(len(vs)):
            _core_minus_flanks(I, vs[i], us[i], boxes, k, out[k, :, i])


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


class SztakiDetector(Detector):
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
        sv, su = np.nonzero(sky[::10, ::10])     # the noise from a 1/100 sample of the sky
        sv, su = sv * 10, su * 10
        # one integral image for both point sets (from the uint8 frame when there is one: exact sums)
        g8 = getattr(self, "_gray_u8", None)
        I = padded_integral(gray, o.cores, o.surround_pad, g8)
        if len(sv) >= 50:
            d_sky = directional_contrast(gray, sv, su, o.cores, o.surround_pad, integral=I)
            # per core: the noise of one directional contrast in the sky (median |d| = 0.6745 sigma)
            sig = np.median(np.abs(d_sky), axis=(1, 2)) / 0.6745 + 1e-3
        else:
            sig = np.full(len(o.cores), 1.0)
        band_score(gray, band, o.cores, o.surround_pad, sig, out, integral=I)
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
                        # the pixels the previous frame covers: its nearest-neighbour warp of ones, by
                        # arithmetic where that decides every pixel (the same mask, ~10x faster)
                        cover = and_coverage(Hm, (H, W), valid.view(bool))
                        valid = (cover.view(np.uint8) if cover is not None else
                                 cv2.warpPerspective(valid, Hm, (W, H), flags=cv2.INTER_NEAREST,
                                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0))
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
        sizes = residual_sizes(gray, vs, us, integer_valued=g8 is not None and g8.shape == gray.shape)
        cands = []
        for v, u, sz in zip(vs, us, sizes):
            sc = float(score[v, u])
            # the band is scored on the sky's scale
            thr = o.declare_score_terrain if struct[v, u] and not (band is not None and band[v, u]) else o.declare_score
            cands.append(Candidate(float(u), float(v), float(sz), sc, detected=sc >= thr))
        return reason, cands
