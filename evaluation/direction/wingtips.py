"""Wingtip extraction from frames (SPEC §7.2, thesis 1.3).

The thesis used multi-fovea cellular operators: a cheap full-frame pass that finds candidates, then small
windows around them. Here, likewise:

1. *candidates* (full frame, optional when a region of interest is given): the frame is area-downsampled,
   a median background is subtracted and the strongest connected residual is taken;
2. *segmentation in the region of interest*, sky/terrain-aware: the window's background is a robust
   plane fitted to its border ring when the border is smooth (sky), a median filter when it is textured
   (terrain); the colour residual is thresholded with hysteresis at multiples of a noise level measured
   on the border ring;
3. *the blob*: connected components grouped across 1-2 px gaps (a thin wing breaks up), the group with
   the largest residual mass; a second group of comparable mass is a failure (several blobs), so is a
   blob touching the image border; a blob touching the window border grows the window and retries;
4. *the tips*: the extreme pixels along u (or along v when the blob is taller than wide), ties broken in
   the order that matches the blob's orientation (its second moments) [reconstructed]; a sub-pixel
   variant refines each end with the residual mass of the end columns (partial coverage of the outermost
   pixel) and the mass-weighted v.

Known limit, as in the thesis: near alpha = +-80 deg the wing's extent along u falls below the
fuselage's, so the extremes are the nose and the tail.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["FAILURE_REASONS", "ExtractOptions", "WingtipResult", "extract_wingtips", "find_candidate"]

FAILURE_REASONS = {
    "ok": "tips extracted",
    "no_blob": "nothing above the contrast threshold in the region of interest",
    "several_blobs": "more than one blob of comparable mass in the region of interest",
    "touches_border": "the blob touches the image border (the intruder may be cut off)",
    "too_small": "the blob is smaller than min_area_px",
    # the detection window (evaluation.direction.window) and the detection-fed chain
    "low_snr": "the blob's summed residual is below min_snr noise units (not trustworthy)",
    "cluttered": "a blob elsewhere in the window is as strong as the detected one (textured terrain)",
    "unresolved": "the tips are too close to be the wing's (the blob is the fuselage; its extent is not the span)",
    "size_mismatch": "the extracted span is far from the detection's size (another object)",
    "no_detection": "no declared detection in this frame",
}


@dataclass(frozen=True, kw_only=True)
class ExtractOptions:
    """Options of :func:`extract_wingtips`.

    Parameters
    ----------
    roi_half_px : int
        Half size of the first window around the candidate (grown up to ``max_roi_half_px``).
    max_roi_half_px : int
    k_high, k_low : float
        Hysteresis thresholds, multiples of the border-ring noise level.
    min_contrast : float
        Floor of the high threshold, grey levels (0-255 scale, summed colour distance).
    gap_px : int
        Components closer than this are one blob.
    several_ratio : float
        A second blob with at least this fraction of the first's residual mass is "several blobs".
    min_area_px : int
    downsample : int
        Factor of the full-frame candidate pass.
    terrain_texture_ratio : float
        A border ring whose residual spread after a plane fit exceeds this multiple of the pixel noise
        is terrain (median background) rather than sky (plane background).
    clutter_px, k_candidate : int, float
        Candidate pass: window (downsampled pixels) of the local clutter level and the minimum ratio of
        residual to clutter.
    extend_along_line : bool
        Extend each end along the tip-to-tip line while a matched filter (the residual summed across the
        line, averaged over 2 columns) stays above ``k_extend`` times its noise: recovers the faint,
        sub-pixel-thick outer wing that the per-pixel threshold misses [reconstructed]. Sky windows only:
        on terrain texture it over-extends.
    k_extend : float
    """

    roi_half_px: int = 48
    max_roi_half_px: int = 192
    k_high: float = 6.0
    k_low: float = 3.0
    min_contrast: float = 12.0
    gap_px: int = 2
    several_ratio: float = 0.3
    min_area_px: int = 3
    downsample: int = 4
    terrain_texture_ratio: float = 2.0
    clutter_px: int = 31
    k_candidate: float = 4.0
    extend_along_line: bool = True
    k_extend: float = 3.0

    def __post_init__(self):
        for name in ("roi_half_px", "max_roi_half_px", "gap_px", "min_area_px", "downsample"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < (0 if name == "gap_px" else 1):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a positive integer")
        if self.max_roi_half_px < self.roi_half_px:
            raise ValueError(f"max_roi_half_px: {self.max_roi_half_px} < roi_half_px {self.roi_half_px}")
        if not (0 < self.k_low <= self.k_high):
            raise ValueError(f"k_low, k_high: {self.k_low}, {self.k_high}; expected 0 < k_low <= k_high")
        if not 0 < self.several_ratio <= 1:
            raise ValueError(f"several_ratio: {self.several_ratio!r}; expected in (0, 1]")


_NAN2 = np.array([np.nan, np.nan])


@dataclass(frozen=True)
class WingtipResult:
    """Result of :func:`extract_wingtips` for one frame.

    Attributes
    ----------
    ok : bool
    reason : str
        ``"ok"`` or a key of :data:`FAILURE_REASONS`.
    left_uv, right_uv : (2,) ndarray
        Extreme-pixel tips (pixel centres); "left" is the smaller u (smaller v for a tall blob). NaN on
        failure.
    left_subpix_uv, right_subpix_uv : (2,) ndarray
        Sub-pixel variant.
    centroid_uv : (2,) ndarray
        Residual-weighted centroid of the blob.
    span_px : float
        Distance between the extreme-pixel tips.
    area_px : int
    bbox : tuple (u0, v0, u1, v1), inclusive pixel indices of the blob, or None
    background : str
        ``"sky"`` or ``"terrain"``: which background model the window used.
    unmirrored_left_uv, unmirrored_right_uv : (2,) ndarray
        Where the window mirrored a faded wing about the root (:func:`evaluation.direction.window.
        extract_wingtips_in_window`), the ends it had before: the other reading of an asymmetric blob (the
        whole aircraft with a wrong root), itself a valid span; NaN where nothing was mirrored.
    wing_level : float
        The window's measure of how far the wing stands out of the noise: the median residual along the line
        between the (unmirrored) tips, the fuselage left out, in noise units (:func:`evaluation.direction.window.
        wing_level`). NaN from the full-frame extractor and on failure.
    """

    ok: bool
    reason: str
    left_uv: np.ndarray = field(default_factory=lambda: _NAN2.copy())
    right_uv: np.ndarray = field(default_factory=lambda: _NAN2.copy())
    left_subpix_uv: np.ndarray = field(default_factory=lambda: _NAN2.copy())
    right_subpix_uv: np.ndarray = field(default_factory=lambda: _NAN2.copy())
    centroid_uv: np.ndarray = field(default_factory=lambda: _NAN2.copy())
    span_px: float = float("nan")
    area_px: int = 0
    bbox: tuple | None = None
    background: str = ""
    unmirrored_left_uv: np.ndarray = field(default_factory=lambda: _NAN2.copy())
    unmirrored_right_uv: np.ndarray = field(default_factory=lambda: _NAN2.copy())
    wing_level: float = float("nan")


def _as_image(image):
    """Validate; return (H, W, C) uint8 or float32 (0-255 scale) without copying uint8 input."""
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4) or a.shape[0] < 8 or a.shape[1] < 8:
        raise ValueError(f"image: expected (H, W), (H, W, 3) or (H, W, 4) with H, W >= 8, got {np.shape(image)}")
    if a.shape[2] == 4:
        a = a[..., :3]
    if a.dtype == np.uint8:
        return a
    if a.dtype == np.uint16:
        return a.astype(np.float32) / 257.0
    if np.issubdtype(a.dtype, np.floating):
        return a.astype(np.float32) * (255.0 if np.nanmax(a) <= 1.0 else 1.0)
    raise ValueError(f"image: dtype {a.dtype} is not allowed; expected uint8, uint16 or float")


def find_candidate(image, options: ExtractOptions | None = None):
    """Full-frame candidate pass: the pixel (u, v) of the strongest compact residual, or None.

    Parameters
    ----------
    image : (H, W[, C]) ndarray

    Returns
    -------
    (2,) float ndarray (u, v) or None when nothing stands out.
    """
    o = options or ExtractOptions()
    img = _as_image(image)
    s = o.downsample
    H, W = img.shape[:2]
    if img.shape[2] == 3:
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    else:
        gray = np.ascontiguousarray(img[..., 0])
    if gray.dtype != np.uint8:
        gray = np.clip(gray, 0, 255).astype(np.uint8)
    small = cv2.resize(gray, (max(1, W // s), max(1, H // s)), interpolation=cv2.INTER_AREA)
    bg = cv2.blur(small, (9, 9))  # a box background: 20x cheaper than a median, good enough to rank
    res = cv2.absdiff(small, bg).astype(np.float32)
    # noise level from a subsample (the median of a full frame is the slow part)
    sub = res[::4, ::4]
    sigma = 1.4826 * float(np.median(sub)) + 0.5
    # sky/terrain awareness: divide by the local clutter (mean residual over a wide neighbourhood), so
    # that a lone blob in smooth sky outranks the texture of the terrain
    clutter = cv2.blur(res, (o.clutter_px, o.clutter_px))
    score = res / (clutter + sigma)
    thr = max(o.k_high * sigma, o.min_contrast / np.sqrt(s))
    m = ((res > thr) & (score > o.k_candidate)).astype(np.uint8)
    if not m.any():
        return None
    _n, lab, _stats, cents = cv2.connectedComponentsWithStats(m, connectivity=8)
    # the component with the highest peak contrast-to-clutter (a big textured field has a large mass,
    # the intruder in the sky the highest peak)
    best = int(lab.ravel()[int(np.argmax(np.where(m > 0, score, 0.0)))])
    return np.array([(cents[best, 0] + 0.5) * s - 0.5, (cents[best, 1] + 0.5) * s - 0.5])


def _fit_plane(ring_uv, ring_val):
    A = np.column_stack([ring_uv, np.ones(len(ring_uv))])
    coef, *_ = np.linalg.lstsq(A, ring_val, rcond=None)
    r = ring_val - A @ coef
    # one robust reweighting step
    s = 1.4826 * np.median(np.abs(r), axis=0) + 1e-6
    w = (np.abs(r) < 3 * s).all(axis=1)
    if w.sum() > 10:
        coef, *_ = np.linalg.lstsq(A[w], ring_val[w], rcond=None)
    return coef


def _segment_window(img, u0, v0, u1, v1, o: ExtractOptions):
    """Residual and hysteresis mask of the window img[v0:v1, u0:u1]."""
    win = img[v0:v1, u0:u1].astype(np.float32)
    h, w = win.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    ring = (yy < 3) | (yy >= h - 3) | (xx < 3) | (xx >= w - 3)
    ring_uv = np.column_stack([xx[ring], yy[ring]]).astype(np.float64)
    ring_val = win[ring].astype(np.float64)
    coef = _fit_plane(ring_uv, ring_val)
    plane = (np.column_stack([xx.ravel(), yy.ravel(), np.ones(h * w)]) @ coef).reshape(h, w, -1)
    r_ring = np.abs(ring_val - ring_uv @ coef[:2] - coef[2]).sum(axis=1)
    # pixel noise from horizontal neighbour differences on the ring (texture-insensitive)
    top = win[:3].astype(np.float64)
    pix = np.abs(np.diff(top, axis=1)).sum(axis=2).ravel() / np.sqrt(2)
    pix_sigma = 1.4826 * np.median(pix) + 1e-3
    ring_sigma = 1.4826 * np.median(r_ring) + 1e-3
    if ring_sigma > o.terrain_texture_ratio * pix_sigma:
        kind = "terrain"
        k = int(min(31, max(11, (min(h, w) // 4) | 1)))
        bg = np.stack([cv2.medianBlur(np.ascontiguousarray(np.clip(win[..., c], 0, 255)).astype(np.uint8), k)
                       for c in range(win.shape[2])], -1).astype(np.float32)
        res = np.abs(win - bg).sum(axis=2)
        rr = res[ring]
        sigma = 1.4826 * np.median(rr) + 1e-3
    else:
        kind = "sky"
        res = np.abs(win - plane).sum(axis=2)
        sigma = ring_sigma
    hi = max(o.k_high * sigma, o.min_contrast)
    lo = max(o.k_low * sigma, 0.5 * o.min_contrast)
    strong = res > hi
    weak = res > lo
    n, lab = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[np.unique(lab[strong])] = True
    keep[0] = False
    mask = keep[lab]
    return res.astype(np.float32), mask, kind, sigma


def _tips_from_blob(us, vs, wts):
    """Extreme pixels along the dominant image axis, ties in the order of the blob's orientation."""
    du = us.max() - us.min()
    dv = vs.max() - vs.min()
    mu, mv = np.average(us, weights=wts), np.average(vs, weights=wts)
    cov_uv = np.average((us - mu) * (vs - mv), weights=wts)
    slope_sign = 1.0 if cov_uv >= 0 else -1.0
    if du >= dv:
        a_sel = us == us.min()
        b_sel = us == us.max()
        # low-u end: with a positive slope (v grows with u) the tip is the upper pixel of that column
        a_v = vs[a_sel].min() if slope_sign > 0 else vs[a_sel].max()
        b_v = vs[b_sel].max() if slope_sign > 0 else vs[b_sel].min()
        left = np.array([us.min(), a_v], float)
        right = np.array([us.max(), b_v], float)
        axis = 0
    else:
        a_sel = vs == vs.min()
        b_sel = vs == vs.max()
        a_u = us[a_sel].min() if slope_sign > 0 else us[a_sel].max()
        b_u = us[b_sel].max() if slope_sign > 0 else us[b_sel].min()
        left = np.array([a_u, vs.min()], float)
        right = np.array([b_u, vs.max()], float)
        axis = 1
    return left, right, axis


def _subpixel_end(us, vs, wts, end_uv, axis, direction):
    """Refine one end: partial coverage of the outermost line of pixels and the mass-weighted cross coordinate."""
    along = us if axis == 0 else vs
    cross = vs if axis == 0 else us
    e = end_uv[axis]
    near = (np.abs(along - e) < 0.5) & (np.abs(cross - end_uv[1 - axis]) <= 2)
    m_end = wts[near].sum()
    ref = []
    for k in (2, 3, 4):
        sel = (along == e - direction * k)
        if sel.any():
            ref.append(wts[sel & (np.abs(cross - end_uv[1 - axis]) <= 3)].sum())
    m_ref = np.median(ref) if ref else m_end
    frac = float(np.clip(m_end / m_ref if m_ref > 0 else 1.0, 0.0, 1.0))
    out = np.array(end_uv, float)
    out[axis] = e + direction * (frac - 0.5)
    sel = near | (np.abs(along - (e - direction)) < 0.5) & (np.abs(cross - end_uv[1 - axis]) <= 2)
    out[1 - axis] = np.average(cross[sel], weights=wts[sel])
    return out


def _extend_along_line(res, sigma, left, right, axis, k):
    """Extend both ends along the left-right line through the residual image (window coordinates).

    The profile at column u is the residual summed over the 4 rows nearest the line; a column is taken
    while the mean of the next two exceeds ``base + k noise / sqrt(2)`` (the next one at least half way),
    or the next one alone exceeds it; base and noise are measured on the line's continuation far
    beyond the ends.
    """
    L = res if axis == 0 else res.T  # along = columns of L
    a, b = (left, right) if axis == 0 else (left[::-1], right[::-1])
    da = b[0] - a[0]
    if da <= 0:
        return left, right, 0.0, 0.0
    slope = (b[1] - a[1]) / da

    def prof(u):
        c = a[1] + slope * (u - a[0])
        r0 = int(np.floor(c)) - 1
        rows = [r for r in range(r0, r0 + 4) if 0 <= r < L.shape[0]]
        if not (0 <= u < L.shape[1]) or not rows:
            return 0.0
        return float(L[rows, u].sum())

    # noise of the profile itself, measured on the line's continuation well beyond both ends (adapts
    # to terrain texture and to correlated render noise)
    span = b[0] - a[0]
    far = [prof(int(a[0]) - j) for j in range(6, 6 + max(8, int(span)))] + \
          [prof(int(b[0]) + j) for j in range(6, 6 + max(8, int(span)))]
    far = np.asarray([x for x in far if x > 0] or [sigma * 4.0])
    base = float(np.median(far))
    noise = 1.4826 * float(np.median(np.abs(far - base))) + 1e-3
    thr = base + k * noise / np.sqrt(2.0)
    ends = []
    for start, step in ((int(a[0]), -1), (int(b[0]), +1)):
        u = start
        while True:
            nxt = [prof(u + step), prof(u + 2 * step)]
            pair = 0.5 * (nxt[0] + nxt[1]) > thr and nxt[0] > base + 0.5 * (thr - base)
            if pair or nxt[0] > thr:
                u += step
            else:
                break
            if not (0 < u < L.shape[1] - 1):
                break
        ends.append(u)
    na = np.array([ends[0], a[1] + slope * (ends[0] - a[0])])
    nb = np.array([ends[1], a[1] + slope * (ends[1] - a[0])])
    ext = (abs(ends[0] - a[0]), abs(ends[1] - b[0]))
    if axis == 1:
        na, nb = na[::-1], nb[::-1]
    return na, nb, ext[0], ext[1]


def extract_wingtips(image, *, roi_centre_uv=None, options: ExtractOptions | None = None) -> WingtipResult:
    """Extract the two wingtips of the intruder in one frame (SPEC §7.2) [reconstructed].

    Parameters
    ----------
    image : (H, W) or (H, W, 3) ndarray
        Grey or RGB frame (uint8, uint16 or float in [0, 1]).
    roi_centre_uv : (2,) array_like or None
        Centre of the first region of interest (e.g. a tracker's prediction); None runs the full-frame
        candidate pass.
    options : ExtractOptions or None

    Returns
    -------
    WingtipResult
        ``ok`` False with ``reason`` in :data:`FAILURE_REASONS` on failure.
    """
    o = options or ExtractOptions()
    if not isinstance(o, ExtractOptions):
        raise TypeError(f"options: expected ExtractOptions, got {type(o).__name__}")
    img = _as_image(image)
    H, W = img.shape[:2]
    if roi_centre_uv is None:
        c = find_candidate(img, o)
        if c is None:
            return WingtipResult(ok=False, reason="no_blob")
    else:
        c = np.asarray(roi_centre_uv, dtype=np.float64).reshape(-1)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"roi_centre_uv: expected a finite (u, v) pair, got {roi_centre_uv!r}")
    half = o.roi_half_px
    while True:
        cu, cv_ = round(c[0]), round(c[1])
        u0, u1 = max(0, cu - half), min(W, cu + half + 1)
        v0, v1 = max(0, cv_ - half), min(H, cv_ + half + 1)
        if u1 - u0 < 8 or v1 - v0 < 8:
            return WingtipResult(ok=False, reason="no_blob")
        res, mask, kind, sigma = _segment_window(img, u0, v0, u1, v1, o)
        if not mask.any():
            return WingtipResult(ok=False, reason="no_blob", background=kind)
        # group components across small gaps
        if o.gap_px > 0:
            kern = np.ones((2 * o.gap_px + 1, 2 * o.gap_px + 1), np.uint8)
            grouped = cv2.dilate(mask.astype(np.uint8), kern)
        else:
            grouped = mask.astype(np.uint8)
        n, lab = cv2.connectedComponents(grouped, connectivity=8)
        lab = np.where(mask, lab, 0)
        mass = np.bincount(lab.ravel(), weights=res.ravel(), minlength=n)
        mass[0] = 0
        order = np.argsort(mass)[::-1]
        best = int(order[0])
        sel = lab == best
        vs, us = np.nonzero(sel)
        h, w = mask.shape
        on_win_edge = us.min() == 0 or vs.min() == 0 or us.max() == w - 1 or vs.max() == h - 1
        win_is_image_edge = (u0 == 0 and us.min() == 0) or (v0 == 0 and vs.min() == 0) or \
                            (u1 == W and us.max() == w - 1) or (v1 == H and vs.max() == h - 1)
        if win_is_image_edge:
            return WingtipResult(ok=False, reason="touches_border", background=kind)
        if on_win_edge and half < o.max_roi_half_px:
            half = min(o.max_roi_half_px, 2 * half)
            c = np.array([u0 + (us.min() + us.max()) / 2, v0 + (vs.min() + vs.max()) / 2])
            continue
        if on_win_edge:
            return WingtipResult(ok=False, reason="touches_border", background=kind)
        break
    if n > 2 and mass[order[1]] >= o.several_ratio * mass[best]:
        return WingtipResult(ok=False, reason="several_blobs", background=kind)
    if len(us) < o.min_area_px:
        return WingtipResult(ok=False, reason="too_small", area_px=len(us), background=kind)
    wts = res[sel].astype(np.float64)
    left, right, axis = _tips_from_blob(us.astype(float), vs.astype(float), wts)
    if o.extend_along_line and kind == "sky":
        left_e, right_e, ea, eb = _extend_along_line(res, sigma, left, right, axis, o.k_extend)
        if ea or eb:
            # the extended ends are pixel positions on the line: snap the cross coordinate to a pixel centre
            left, right = np.round(left_e), np.round(right_e)
            grow = np.zeros_like(mask)
            for p in (left, right):
                grow[int(p[1]), int(p[0])] = True
            sel = sel | grow
            vs, us = np.nonzero(sel)
            wts = res[sel].astype(np.float64) + 1e-6
    # sub-pixel refinement on the residual mass (pixels of the blob and their weak neighbours)
    usf, vsf = us.astype(float), vs.astype(float)
    ls = _subpixel_end(usf, vsf, wts, left, axis, -1.0)
    rs = _subpixel_end(usf, vsf, wts, right, axis, +1.0)
    off = np.array([u0, v0], float)
    cen = np.array([np.average(usf, weights=wts), np.average(vsf, weights=wts)]) + off
    return WingtipResult(ok=True, reason="ok", left_uv=left + off, right_uv=right + off,
                         left_subpix_uv=ls + off, right_subpix_uv=rs + off, centroid_uv=cen,
                         span_px=float(np.hypot(*(right - left))), area_px=len(us),
                         bbox=(int(us.min() + u0), int(vs.min() + v0), int(us.max() + u0), int(vs.max() + v0)),
                         background=kind)
