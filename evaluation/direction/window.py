"""Wingtips inside a detection window: faint blobs accepted, untrustworthy ones refused (issue 13).

:func:`evaluation.direction.wingtips.extract_wingtips` was built for the thesis' frames: its threshold has
an absolute contrast floor and a window sized for a large aircraft, so a white Cessna of 2-6 px against a
hazy sky, a few grey levels off its background, comes back ``no_blob``. Here the window comes from a
detection (its centre and size) and everything inside it is relative to that window:

1. **window** of half size ``size_factor * size + pad`` around the detection (doubled while the blob
   touches its edge); a detector's size is often its filter's scale, far below a near aircraft's span,
   so a blob clearly larger than it is redone at its own size (window, background kernel, checks);
2. **local background**: a per-channel median over a kernel a little larger than the detected object (it
   keeps the horizon and ridge lines, which a plane or a box blur would smear into the residual); the
   residual is the colour distance to it;
3. **adaptive threshold**: hysteresis at ``bg + k sigma`` where ``bg`` and ``sigma`` are the median and
   the scaled MAD of the residual on the window *outside* the object's core, so the threshold follows
   the local noise and texture, with no absolute contrast floor;
4. **the blob**: hysteresis components grouped across 1-px gaps (thin wings break up), the heaviest group
   whose nearest pixel lies near the detection;
5. **trust checks**: every way the window can mislead is a reason, never a guess: nothing significant
   (``no_blob``, ``low_snr``: summed residual below ``min_snr`` noise units), a blob as strong elsewhere
   in the window (``cluttered``), two comparable blobs near the detection (``several_blobs``), a blob
   running out of the window or the image (``touches_border``), tips too close to be the wing's
   (``unresolved``), or a span far from the detection's size (``size_mismatch``);
6. **tips**: the extreme pixels of the blob (ties by its orientation), or, where it reaches further, a
   matched filter along the wing's line (:func:`wing_line_extent`) that follows the faint outer wing,
   thinner than a pixel, which no per-pixel threshold keeps.

Returns the same :class:`~evaluation.direction.wingtips.WingtipResult` as the full-frame extractor.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .wingtips import WingtipResult, _as_image, _subpixel_end, _tips_from_blob

__all__ = ["WindowOptions", "extract_wingtips_in_window", "window_half_px", "wing_level", "wing_line_extent"]


@dataclass(frozen=True, kw_only=True)
class WindowOptions:
    """Options of :func:`extract_wingtips_in_window`.

    Parameters
    ----------
    size_factor, pad_px : float, int
        Window half size = ``size_factor * size_px + pad_px``, clipped to [``min_half_px``, ``max_half_px``].
    min_half_px, max_half_px : int
    k_high, k_low : float
        Hysteresis thresholds in units of the window's residual noise (scaled MAD).
    min_snr : float
        The blob's summed residual above the background level, over ``sigma * sqrt(area)``.
    max_offset_px, offset_factor : float
        The blob's nearest pixel must lie within ``max_offset_px + offset_factor * size_px`` of the
        detection's centre.
    several_ratio : float
        A second blob near the detection with at least this fraction of the first's mass: ``several_blobs``.
    clutter_ratio : float
        A blob elsewhere in the window (not near the detection) with at least this fraction of the
        chosen blob's mass: ``cluttered`` (textured terrain as strong as the object).
    min_span_px : float
        Tips closer than this are ``unresolved``: at a few pixels the wing, thinner than a pixel, fades
        into the noise and the blob is the fuselage; its extent is not the span (it underestimates it
        by 30-60 % on our renders, i.e. a range too long by 40-150 %).
    max_size_ratio : float
        The extracted span must lie within [1/r, r] times the detection's size (both at least 1 px).
    min_area_px : int
    extend_along_line, k_extend : bool, float
        Follow the wing along its line (:func:`wing_line_extent`) with threshold ``k_extend`` noise units.
    smooth_bg_grey : float
        A window whose background image varies less than this (grey levels, std) is smooth ("sky").
    symmetric_wings, asymmetry_ratio : bool, float
        When one tip lies closer to the wing root (the blob's brightest pixel) than ``asymmetry_ratio``
        times the other, that wing has faded into the background (a white wing against haze): mirror the
        visible one about the root (a far aircraft projects affinely, the root is the tips' midpoint).
    line_offsets_px : tuple of float
        Offsets across the wing line searched with its direction (:func:`wing_line_extent` ``offsets_px``).
        Default (0,): the line through the blob's centre. Measured on the suite's tune encounters with -1.5 ...
        1.5 px: no better (detection README, "Seen from behind").
    line_end_drift : float or None
        The line's ends by CUSUM change point at this drift (noise units; :func:`wing_line_extent`
        ``end_drift``) instead of the per-sample threshold ``k_extend``. Default None. Measured at 1.5 and 2:
        every span read longer and their spread doubled (detection README, "Seen from behind").
    """

    size_factor: float = 2.5
    pad_px: int = 8
    min_half_px: int = 10
    max_half_px: int = 96
    k_high: float = 4.5
    k_low: float = 2.0
    min_snr: float = 6.0
    max_offset_px: float = 3.0
    offset_factor: float = 0.75
    several_ratio: float = 0.5
    clutter_ratio: float = 0.5
    min_span_px: float = 5.0
    max_size_ratio: float = 3.0
    min_area_px: int = 2
    extend_along_line: bool = True
    k_extend: float = 3.0
    smooth_bg_grey: float = 4.0
    symmetric_wings: bool = True
    asymmetry_ratio: float = 0.5
    line_offsets_px: tuple = (0.0,)
    line_end_drift: float | None = None

    def __post_init__(self):
        for name in ("pad_px", "min_half_px", "max_half_px", "min_area_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}: {v!r} is not allowed; expected a positive integer")
        if self.max_half_px < self.min_half_px:
            raise ValueError(f"max_half_px: {self.max_half_px} < min_half_px {self.min_half_px}")
        if not (0 < self.k_low <= self.k_high):
            raise ValueError(f"k_low, k_high: {self.k_low}, {self.k_high}; expected 0 < k_low <= k_high")
        for name in ("size_factor", "min_snr", "max_offset_px", "offset_factor", "k_extend", "smooth_bg_grey"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number >= 0")
        if not 0 < self.several_ratio <= 1:
            raise ValueError(f"several_ratio: {self.several_ratio!r}; expected in (0, 1]")
        if not 0 < self.clutter_ratio <= 1:
            raise ValueError(f"clutter_ratio: {self.clutter_ratio!r}; expected in (0, 1]")
        if not (np.isfinite(self.min_span_px) and self.min_span_px >= 0):
            raise ValueError(f"min_span_px: {self.min_span_px!r}; expected a finite number >= 0")
        if not self.max_size_ratio >= 1:
            raise ValueError(f"max_size_ratio: {self.max_size_ratio!r}; expected >= 1")
        offs = self.line_offsets_px
        if not (isinstance(offs, tuple) and offs and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                         and np.isfinite(x) for x in offs)):
            raise ValueError(f"line_offsets_px: {offs!r} is not allowed; expected a non-empty tuple of finite offsets "
                             "(px)")
        d = self.line_end_drift
        if d is not None and not (isinstance(d, (int, float)) and not isinstance(d, bool) and np.isfinite(d) and d > 0):
            raise ValueError(f"line_end_drift: {d!r} is not allowed; expected None or a finite number > 0 (noise units)")


def window_half_px(size_px: float, o: WindowOptions) -> int:
    """Half size (pixels) of the first window around a detection of ``size_px``."""
    return int(np.clip(round(o.size_factor * max(size_px, 1.0) + o.pad_px), o.min_half_px, o.max_half_px))


def _residual(win: np.ndarray, size_px: float):
    """Colour distance to a per-channel median background (kernel a little larger than the object)."""
    h, w = win.shape[:2]
    k = int(2 * np.ceil(max(size_px, 2.0)) + 5) | 1
    largest = min(h, w) - 2
    largest -= 1 - largest % 2          # the largest odd kernel that fits the window
    k = max(3, min(k, largest))
    w8 = np.clip(win, 0, 255).astype(np.uint8)
    bg = np.stack([cv2.medianBlur(np.ascontiguousarray(w8[..., c]), k) for c in range(w8.shape[2])], -1)
    diff = win.astype(np.float32) - bg.astype(np.float32)
    return np.sqrt((diff ** 2).sum(axis=2)), bg


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of a 2-D image at (u, v); 0 outside."""
    h, w = img.shape
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - u0, v - v0
    out = np.zeros(u.shape, np.float64)
    for du, dv, wt in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
        uu, vv = u0 + du, v0 + dv
        ok = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        out[ok] += wt[ok] * img[vv[ok], uu[ok]]
    return out


def _line_profile(excess, cu, cv_, s, c, sn, t0):
    """The residual summed across a ~2-px strip (offsets -0.5, 0, 0.5 px) along direction ``(c, sn)`` at the
    positions ``s`` (px) from ``(cu, cv_)``, the line shifted ``t0`` px across itself: (len(s),) ndarray."""
    cross = np.array([-0.5, 0.0, 0.5])
    uu = cu + s[:, None] * c - (t0 + cross[None, :]) * sn
    vv = cv_ + s[:, None] * sn + (t0 + cross[None, :]) * c
    return _bilinear(excess, uu, vv).sum(axis=1)


def _strip_noise(bgp):
    """Level (median) and noise (scaled MAD) of background strip profiles."""
    level = float(np.median(bgp))
    return level, 1.4826 * float(np.median(np.abs(bgp - level))) + 1e-6


def wing_level(excess: np.ndarray, centre_uv, left_uv, right_uv, size_px: float, *, core_px: float = 1.5) -> float:
    """The wing's own level along the line between two tips, in units of the line's noise.

    The median of :func:`wing_line_extent`'s profile (the residual summed across a ~2-px strip) over the samples
    between the tips, leaving out the fuselage (``core_px`` either side of the centre) and the last pixel inside
    each tip (the blurred end), minus the level of two parallel strips clear of the object, over their noise (the
    same strips as :func:`wing_line_extent`'s). It says how far the wing stands out of the noise, which the
    window's span follows: a wing at 20-40 noise units reads long (the blurred pixels past each tip clear the
    threshold), one at 5-10 short (its faint outer part stays under it) (detection README, "The wing's own
    level").

    Parameters
    ----------
    excess : (h, w) ndarray
        Residual above the background level (window coordinates).
    centre_uv, left_uv, right_uv : (2,) array_like
        The blob's centre and the two tips (window coordinates).
    size_px : float
        The detection's size (sets the strips' offset, as in :func:`wing_line_extent`).
    core_px : float
        Half length (px) about the centre left out (the fuselage).

    Returns
    -------
    float
        NaN where the tips leave no wing sample (tips within ``core_px + 1`` px of the centre on both sides).
    """
    excess = np.asarray(excess)
    if excess.ndim != 2:
        raise ValueError(f"excess: shape {excess.shape} is not allowed; expected (h, w)")
    for name, v in (("size_px", size_px), ("core_px", core_px)):
        if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number >= 0 (px)")
    c0 = np.asarray(centre_uv, dtype=np.float64).reshape(-1)
    a = np.asarray(left_uv, dtype=np.float64).reshape(-1)
    b = np.asarray(right_uv, dtype=np.float64).reshape(-1)
    for name, x in (("centre_uv", c0), ("left_uv", a), ("right_uv", b)):
        if x.shape != (2,):
            raise ValueError(f"{name}: {x.size} values are not allowed; expected (u, v)")
    d = b - a
    n = float(np.hypot(*d))
    if not (np.isfinite(n) and n > 0):
        return float("nan")
    c, sn = d / n
    e0, e1 = float((a - c0) @ d) / n, float((b - c0) @ d) / n
    lo, hi = min(e0, e1), max(e0, e1)
    L = int(np.ceil(max(1.5 * max(size_px, 2.0) + 4, abs(lo) + 2, abs(hi) + 2)))
    s = np.arange(-L, L + 1, dtype=np.float64)
    wing = ((s >= lo + 1) & (s <= -core_px)) | ((s >= core_px) & (s <= hi - 1))
    if not wing.any():
        return float("nan")
    off = max(size_px / 2.0, 2.0) + 4.0
    p = _line_profile(excess, c0[0], c0[1], s, c, sn, 0.0)
    level, noise = _strip_noise(np.concatenate([_line_profile(excess, c0[0], c0[1], s, c, sn, off),
                                                _line_profile(excess, c0[0], c0[1], s, c, sn, -off)]))
    return float(np.median((p[wing] - level) / noise))


def wing_line_extent(excess: np.ndarray, centre_uv, size_px: float, *, k: float = 3.0, theta_deg=None,
                     max_tilt_deg: float = 45.0, offsets_px=(0.0,), end_drift=None):
    """Ends of the wing along a line through the blob: a matched filter for a wing thinner than a pixel.

    Far away the wing is a fraction of a pixel thick and its pixels sit at 1-3 noise units each: per
    pixel it is lost, along its line it is not. The profile ``p(s)`` sums the residual across a ~2-px
    wide strip along direction ``theta`` through ``centre_uv``; ``theta`` is the one (within
    ``max_tilt_deg`` of the image rows, or ``theta_deg``) whose central segment of length ``size_px``
    holds most residual. The same profile on two parallel strips well clear of the object gives the
    level and noise; from the centre the line is followed outwards while the next sample, or the mean of
    the next two, stays ``k`` noise units above the level; each end is placed by linear interpolation of
    the threshold crossing.

    Parameters
    ----------
    excess : (h, w) ndarray
        Residual above the background level (window coordinates).
    centre_uv : (2,) array_like
        Blob centre in window coordinates.
    size_px : float
        Expected span (sets the search length and the strips' offset).
    k : float
    theta_deg : float or None
        Fixed direction (degrees from the image rows, v down); None searches.
    max_tilt_deg : float
    offsets_px : tuple of float
        Offsets of the line from ``centre_uv`` across its direction (px, positive = +v for a level line)
        searched with the direction, by the same score. Default (0,): through the centre. Seen from behind,
        the high wing lies a pixel or so above the fuselage, which pulls the centre onto itself.
    end_drift : float or None
        None (default): each end where the profile first stays below ``level + k noise`` (one sample, or the
        mean of the next two). A number ``d`` (noise units): each end is the maximum of the cumulative sum of
        ``p - level - d noise`` outwards from the centre, the likelihood-ratio change point of a step of
        ``2 d`` noise units (CUSUM, Page 1954): a wing at 3-5 noise units per sample with gaps, which a
        per-sample threshold leaves at its first gap, is followed to where it really ends.

    Returns
    -------
    left, right : (2,) ndarray
        The two ends (window coordinates), "left" at the smaller u.
    snr : float
        Summed profile over the found extent, in units of the profile noise.
    """
    cu, cv_ = float(centre_uv[0]), float(centre_uv[1])
    L = int(np.ceil(1.5 * max(size_px, 2.0) + 4))
    s = np.arange(-L, L + 1, dtype=np.float64)
    off = max(size_px / 2.0, 2.0) + 4.0
    thetas = [float(theta_deg)] if theta_deg is not None else list(np.arange(-max_tilt_deg, max_tilt_deg + 1e-9, 5.0))
    offsets = [float(x) for x in offsets_px]
    if not offsets or not all(np.isfinite(offsets)):
        raise ValueError(f"offsets_px: {offsets_px!r} is not allowed; expected one or more finite offsets (px)")
    best = None
    for th in thetas:
        c, sn = np.cos(np.radians(th)), np.sin(np.radians(th))

        def prof(t0, c=c, sn=sn):
            return _line_profile(excess, cu, cv_, s, c, sn, t0)

        for t0 in offsets:
            p = prof(t0)
            # the wing, not the bright fuselage (which every direction crosses), decides the direction
            centre_sum = p[(np.abs(s) >= 1.5) & (np.abs(s) <= max(size_px, 4.0) / 2)].sum()
            if best is None or centre_sum > best[0]:
                best = (centre_sum, th, t0, p, np.concatenate([prof(t0 + off), prof(t0 - off)]))
    _, th, t0, p, bgp = best
    level, noise = _strip_noise(bgp)
    thr = level + k * noise
    if end_drift is not None:
        if not (np.isfinite(end_drift) and end_drift > 0):
            raise ValueError(f"end_drift: {end_drift!r} is not allowed; expected None or a finite number > 0 "
                             "(noise units)")
        thr = level + float(end_drift) * noise
    i0 = L  # s = 0
    ends = []
    for step in (-1, +1):
        i = i0
        if end_drift is not None:
            out = p[i0 + 1:] if step > 0 else p[i0 - 1::-1]
            csum = np.concatenate([[0.0], np.cumsum(out - thr)])
            i = i0 + step * int(np.argmax(csum))
        while end_drift is None and 0 <= i + 2 * step < len(p) and 0 <= i + step < len(p):
            a, b = p[i + step], p[i + 2 * step]
            if a > thr or (0.5 * (a + b) > thr and a > level + 0.5 * (thr - level)):
                i += step
            else:
                break
        # sub-pixel: where the profile crosses the threshold between i and the next sample
        j = i + step
        frac = 0.0
        if 0 <= j < len(p) and p[i] > p[j]:
            frac = float(np.clip((p[i] - thr) / (p[i] - p[j]), 0.0, 1.0))
        ends.append(s[i] + step * frac)
    c, sn = np.cos(np.radians(th)), np.sin(np.radians(th))
    ou, ov = cu - t0 * sn, cv_ + t0 * c        # the chosen line's point abreast of the centre
    a = np.array([ou + ends[0] * c, ov + ends[0] * sn])
    b = np.array([ou + ends[1] * c, ov + ends[1] * sn])
    sel = (s >= ends[0] - 0.5) & (s <= ends[1] + 0.5)
    snr = float((p[sel] - level).sum() / (noise * np.sqrt(max(sel.sum(), 1))))
    left, right = (a, b) if a[0] <= b[0] else (b, a)
    return left, right, snr


def extract_wingtips_in_window(image, centre_uv, size_px, options: WindowOptions | None = None) -> WingtipResult:
    """Wingtips of the object a detector found at ``centre_uv`` with size ``size_px``.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) ndarray
        Frame (uint8, uint16 or float in [0, 1]).
    centre_uv : (2,) array_like
        The detection's centre (pixels).
    size_px : float
        The detection's size (pixels; > 0).
    options : WindowOptions or None

    Returns
    -------
    WingtipResult
        ``ok`` False with a ``reason`` (``no_blob``, ``low_snr``, ``cluttered``, ``several_blobs``,
        ``touches_border``, ``unresolved``, ``size_mismatch``, ``too_small``) when the window gives no trustworthy tips.
    """
    o = options or WindowOptions()
    if not isinstance(o, WindowOptions):
        raise TypeError(f"options: expected WindowOptions, got {type(o).__name__}")
    c = np.asarray(centre_uv, dtype=np.float64).reshape(-1)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise ValueError(f"centre_uv: expected a finite (u, v) pair, got {centre_uv!r}")
    if not (np.isfinite(size_px) and size_px > 0):
        raise ValueError(f"size_px: {size_px!r} is not allowed; expected a finite size > 0 pixels")
    img = _as_image(image)
    H, W = img.shape[:2]
    if not (-0.5 <= c[0] <= W - 0.5 and -0.5 <= c[1] <= H - 0.5):
        raise ValueError(f"centre_uv: {tuple(c)} lies outside the {W}x{H} image")
    # pass 1 at the detection's size (a detector's size is often its filter's scale, far below a near
    # aircraft's span); where the blob is clearly larger, pass 2 redoes the window, the background kernel
    # and the checks at the blob's own size, and must agree with pass 1
    res = _grow(img, c, float(size_px), o, upper=False)
    if res.ok and res.span_px > 1.5 * size_px:
        res2 = _grow(img, np.asarray(res.centroid_uv), float(res.span_px), o, upper=True)
        if not res2.ok:
            return res2
        if not (1 / 1.5 <= res2.span_px / res.span_px <= 1.5):
            return WingtipResult(ok=False, reason="size_mismatch", background=res2.background)
        return res2
    return res


def _grow(img, c, size, o: WindowOptions, upper: bool) -> WingtipResult:
    """:func:`_window_blob`, doubling the window (up to ``max_half_px``) while the blob touches its edge."""
    half = window_half_px(size, o)
    while True:
        res = _window_blob(img, c, size, half, o, upper)
        if res.reason != "grow":
            return res
        if half >= o.max_half_px:
            return WingtipResult(ok=False, reason="touches_border", background=res.background)
        half = min(o.max_half_px, 2 * half)


def _window_blob(img, c, size, half, o: WindowOptions, upper: bool = True) -> WingtipResult:
    H, W = img.shape[:2]
    cu, cv_ = int(np.rint(c[0])), int(np.rint(c[1]))
    u0, u1 = max(0, cu - half), min(W, cu + half + 1)
    v0, v1 = max(0, cv_ - half), min(H, cv_ + half + 1)
    if u1 - u0 < 8 or v1 - v0 < 8:
        return WingtipResult(ok=False, reason="touches_border")
    win = img[v0:v1, u0:u1].astype(np.float32)
    res, bg = _residual(win, size)
    h, w = res.shape
    yy, xx = np.mgrid[0:h, 0:w]
    lu, lv = c[0] - u0, c[1] - v0
    core_r = o.max_offset_px + max(size, 2.0)
    core = (xx - lu) ** 2 + (yy - lv) ** 2 <= core_r ** 2
    outside = res[~core]
    if outside.size < 20:
        return WingtipResult(ok=False, reason="no_blob")
    level = float(np.median(outside))
    sigma = 1.4826 * float(np.median(np.abs(outside - level))) + 0.25   # 0.25: quantisation floor (uint8)
    gray_bg = bg.astype(np.float32).mean(axis=2)
    kind = "sky" if float(gray_bg.std()) < o.smooth_bg_grey else "terrain"
    hi, lo = level + o.k_high * sigma, level + o.k_low * sigma
    strong, weak = res > hi, res > lo
    n, lab = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[np.unique(lab[strong])] = True
    keep[0] = False
    mask = keep[lab]
    if not mask.any():
        return WingtipResult(ok=False, reason="no_blob", background=kind)
    grouped = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8))
    ng, glab = cv2.connectedComponents(grouped, connectivity=8)
    glab = np.where(mask, glab, 0)
    excess = np.maximum(res - level, 0.0)
    mass = np.bincount(glab.ravel(), weights=excess.ravel(), minlength=ng)
    mass[0] = 0.0
    # distance of each group's nearest pixel to the detection's centre
    d2 = (xx - lu) ** 2 + (yy - lv) ** 2
    near = np.full(ng, np.inf)
    np.minimum.at(near, glab.ravel(), d2.ravel().astype(float))
    reach = o.max_offset_px + o.offset_factor * size
    cand = [g for g in range(1, ng) if mass[g] > 0 and near[g] <= reach ** 2]
    if not cand:
        return WingtipResult(ok=False, reason="no_blob", background=kind)
    # the group at the detection (nearest, then heaviest): a ridge or a field beside a small aircraft is
    # heavier but farther
    cand.sort(key=lambda g: (int(np.sqrt(near[g])), -mass[g]))
    best = cand[0]
    # competitors: compact groups only (one running out of the window is background structure: a ridge
    # line, a coast, a road)
    edge = np.zeros(ng, bool)
    for border in (glab[0], glab[-1], glab[:, 0], glab[:, -1]):
        edge[np.unique(border)] = True
    rivals = [g for g in cand[1:] if not edge[g]]
    if rivals and max(mass[g] for g in rivals) >= o.several_ratio * mass[best]:
        return WingtipResult(ok=False, reason="several_blobs", background=kind)
    others = [g for g in range(1, ng) if g not in cand and not edge[g]]
    if others and max(mass[g] for g in others) >= o.clutter_ratio * mass[best]:
        return WingtipResult(ok=False, reason="cluttered", background=kind)
    sel = glab == best
    vs, us = np.nonzero(sel)
    if len(us) < o.min_area_px:
        return WingtipResult(ok=False, reason="too_small", area_px=len(us), background=kind)
    snr = float(excess[sel].sum() / (sigma * np.sqrt(len(us))))
    if snr < o.min_snr:
        return WingtipResult(ok=False, reason="low_snr", area_px=len(us), background=kind)
    if (u0 == 0 and us.min() == 0) or (v0 == 0 and vs.min() == 0) or (u1 == W and us.max() == w - 1) or \
            (v1 == H and vs.max() == h - 1):
        return WingtipResult(ok=False, reason="touches_border", background=kind)
    if us.min() == 0 or vs.min() == 0 or us.max() == w - 1 or vs.max() == h - 1:
        return WingtipResult(ok=False, reason="grow", background=kind)
    wts = excess[sel].astype(np.float64) + 1e-6
    left, right, axis = _tips_from_blob(us.astype(float), vs.astype(float), wts)
    blob_ends = True        # the ends are the blob's extreme pixels (else: line filter / mirrored, sub-pixel)
    cen_w = np.array([np.average(us, weights=wts), np.average(vs, weights=wts)])    # the blob's centroid
    if o.extend_along_line:
        # the faint outer wing: a matched filter along the wing's line (through the blob's centroid; the
        # blob's own axis when it is long enough to have one)
        theta = None
        if np.hypot(*(right - left)) >= 4.0:
            theta = float(np.degrees(np.arctan2(right[1] - left[1], right[0] - left[0])))
            theta = (theta + 90.0) % 180.0 - 90.0
        la, lb, lsnr = wing_line_extent(excess, cen_w, max(size, 2.0), k=o.k_extend, theta_deg=theta,
                                        offsets_px=o.line_offsets_px, end_drift=o.line_end_drift)
        line_span = float(np.hypot(*(lb - la)))
        cap = o.max_size_ratio * max(size, 1.0) if upper else 2.0 * (2 * half + 1)
        if lsnr >= o.min_snr and np.hypot(*(right - left)) < line_span <= cap:
            left, right = la, lb
            axis = 0 if abs(lb[0] - la[0]) >= abs(lb[1] - la[1]) else 1
            blob_ends = False
    # how far the (visible) wing stands out of the noise, before any mirroring: what the span's scale follows
    level = wing_level(excess, cen_w, left, right, max(size, 2.0))
    unmirrored = None
    if o.symmetric_wings:
        # a far aircraft projects affinely: the wing root (the fuselage, the blob's brightest pixel) is the
        # midpoint of the two tips. A white wing against bright haze can vanish on one side (no contrast);
        # then the visible side, mirrored about the root, is the span.
        pk = int(np.argmax(wts))
        near_pk = (np.abs(us - us[pk]) <= 1) & (np.abs(vs - vs[pk]) <= 1)
        root = np.array([np.average(us[near_pk], weights=wts[near_pk]), np.average(vs[near_pk], weights=wts[near_pk])])
        d = right - left
        n = float(np.hypot(*d))
        if n > 0:
            e = d / n
            a, b = float((root - left) @ e), float((right - root) @ e)
            if 0 <= min(a, b) < o.asymmetry_ratio * max(a, b):
                # mirror the far (visible) end about the root; the blob's own ends stay the other reading
                unmirrored = (left.copy(), right.copy())
                if b >= a:
                    left = 2 * root - right
                else:
                    right = 2 * root - left
                if left[0] > right[0]:
                    left, right = right, left
                blob_ends = False
    span = float(np.hypot(*(right - left)))
    if span < o.min_span_px:
        return WingtipResult(ok=False, reason="unresolved", area_px=len(us), background=kind)
    ratio = max(span, 1.0) / max(size, 1.0)
    if ratio < 1.0 / o.max_size_ratio or (upper and ratio > o.max_size_ratio):
        return WingtipResult(ok=False, reason="size_mismatch", area_px=len(us), background=kind)
    usf, vsf = us.astype(float), vs.astype(float)
    if blob_ends:
        ls = _subpixel_end(usf, vsf, wts, left, axis, -1.0)
        rs = _subpixel_end(usf, vsf, wts, right, axis, +1.0)
    else:   # ends from the line filter: already sub-pixel
        ls, rs = left.copy(), right.copy()
    off = np.array([u0, v0], float)
    cen = np.array([np.average(usf, weights=wts), np.average(vsf, weights=wts)]) + off
    alt = {}
    if unmirrored is not None:
        # the other reading counts only where it passes the same checks as a span of its own
        a_span = float(np.hypot(*(unmirrored[1] - unmirrored[0])))
        a_ratio = max(a_span, 1.0) / max(size, 1.0)
        if a_span >= o.min_span_px and a_ratio >= 1.0 / o.max_size_ratio and not (upper and a_ratio > o.max_size_ratio):
            alt = {"unmirrored_left_uv": unmirrored[0] + off, "unmirrored_right_uv": unmirrored[1] + off}
    return WingtipResult(ok=True, reason="ok", left_uv=left + off, right_uv=right + off,
                         left_subpix_uv=ls + off, right_subpix_uv=rs + off, centroid_uv=cen, span_px=span,
                         area_px=len(us), bbox=(int(us.min() + u0), int(vs.min() + v0), int(us.max() + u0),
                                                int(vs.max() + v0)), background=kind, wing_level=level, **alt)
