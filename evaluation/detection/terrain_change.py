"""Against terrain: change against a multi-frame ground-stabilised background, noise-whitened (issue 13).

Below the horizon the intruder is a small bright object moving against the ground only by its parallax,
in front of city texture that the renders' 2-sample Monte Carlo noise turns into a carpet of bright and
dark pixels (per-pixel noise sigma 14-30 grey levels there, measured on the tune encounter). What
limits a single-frame inter-frame change (:mod:`.stabilised`) is that noise, not the registration
(the ground-plane homography registers the city to < 0.5 px, measured by phase correlation), so this
measurement is built to whiten it:

1. **Background.** The frames ``lags`` back are each warped onto the current frame by the ground-plane
   homography (:func:`.stabilised.ground_homography`; rotation AND translation from the pose, terrain
   the level plane ``ground_down_m``) and their per-pixel **median** is the background: the noise of
   one old frame is gone (a median of 5 keeps ~0.56 of it), and where the intruder was in one or two of
   them the median holds terrain.
2. **Misregistration tolerance.** The background is dilated by ``tolerance_px`` (the change is
   ``I - max over |d| <= r of B(x + d)``, bright side): texture misregistered by less than ``r`` px by
   relief or buildings off the plane is no change; a white aircraft brighter than everything around its
   place in the background is.
3. **Noise units.** The change is divided by its local standard deviation (``noise_px`` window, the
   valid pixels only), raised where the warped old frames disagree with each other (their per-pixel
   spread times ``spread_k``, box-smoothed over ``spread_px``: where the plane model fails the old frames
   disagree, and such a place gets no credit), then clipped at ``clip_sigma`` per pixel (a single
   firefly cannot make a blob) and box-filtered by the ``cores`` (horizontally elongated, 1-3 px tall, up
   to 15 px wide: the intruder's wing line at 8-22 px of span), each less ``flank_k`` times the larger
   positive response of the same box beside it, left or right (a compact change, not a line: thin
   runway markings aliased at 2 samples per pixel flicker along their whole length), each scaled to
   unit noise: ``z = (box(D) - mean(D)) / (sd / sqrt(n_core))``, the maximum over the cores.
4. **Candidates** below the horizon line (``horizon_margin_px`` below it and more) are the local maxima
   of ``z`` from ``candidate_z`` up, score ``z``, declared from ``declare_z`` up. Above the horizon the
   detector is :class:`.cmo_hmm.CmoHmmDetector` unchanged (its candidates, its posterior scores); the
   benchmark chooses one threshold per side of the horizon line, so the two score scales never mix.

Measured on the tune encounter's 22 terrain frames at >= 8 px of span (evaluation/detection/README.md,
section "Terrain, 2026-12-15 14:00"): without the compactness test the intruder's ``z`` is 1.2-4.4 up to
~15 px of span and 5.7-8.7 beyond, against a maximum of 6.0-6.2 elsewhere on that encounter and the
tune flyover, but up to ~12 on the other tune encounters (aliased runway markings); with it, the
largest false ``z`` on all 383 tune frames is 6.97 (the benchmark's tuned threshold), and the tuned
terrain Pd at >= 8 px is 0.05 (tune and judge), all of it from ~16 px of span up. A velocity-matched
sum over 3-6 derotated frames (track-before-detect) raised the intruder to 4-7 but the backgrounds'
shared old frames make the residual of one noisy old frame persist at the same pixel (clutter 9-10),
so it is not used.

Without the camera translation (estimated attitude) the warp is the rotation alone (the derotated
difference: the terrain streams and this measurement has little to say); without any attitude there is
no horizon and no ground warp, and the detector returns the CMO bank's candidates only.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numba as nb
import numpy as np

from .base import Candidate, FrameContext, horizon_line, horizon_side, local_maxima, residual_sizes
from .cmo_hmm import CmoHmmDetector, CmoHmmOptions
from .kernels import and_coverage, or_below_line
from .stabilised import ground_homography

__all__ = ["TerrainChangeDetector", "TerrainChangeOptions", "covers_whole_output", "median_var", "terrain_change_z",
           "terrain_change_z_reference"]


@dataclass(frozen=True, kw_only=True)
class TerrainChangeOptions(CmoHmmOptions):
    """Options of :class:`TerrainChangeDetector`: those of :class:`.cmo_hmm.CmoHmmOptions` (used above
    the horizon) and the terrain change below it.

    Parameters
    ----------
    lags : tuple of int
        The background is the median of the frames this many frames back (distinct, >= 1).
    min_lags : int
        Fewest of those frames (the first frames of a sequence) with which a background is formed.
    ground_down_m : float
        NED down coordinate of the ground plane, m.
    tolerance_px : int
        Misregistration tolerance: the background is dilated by a (2r+1)^2 square (0: none).
    noise_px : int
        Side of the window of the local mean and standard deviation of the change, px (odd).
    spread_k : float
        The local noise is at least ``spread_k`` times the (smoothed) spread of the warped old frames (0: off).
    spread_px : int
        Side of the box smoothing the spread's variance, px.
    clip_sigma : float
        Per-pixel clip of the change at this many local sigmas before the box filters (0: none).
    cores : tuple of (int, int)
        (height, width) px of the box filters.
    flank_k, flank_gap_px : float, int
        Compactness: each box's response less ``flank_k`` times the larger positive response of the same
        box ``width + flank_gap_px`` px to its left or right (0: off).
    border_px : int
        Pixels this close to the border of the region the old frames cover (or to the horizon margin) are
        not scored (the windows would reach outside).
    horizon_margin_px : float
        The change is scored only this far below the horizon line and more (the plane is undefined above).
    candidate_z, declare_z : float
        Below-horizon candidates from ``candidate_z`` up, declared from ``declare_z`` up (noise units).
    max_terrain_candidates : int
    """

    lags: tuple = (2, 3, 4, 5, 6)
    min_lags: int = 3
    ground_down_m: float = 0.0
    tolerance_px: int = 1
    noise_px: int = 31
    spread_k: float = 1.5
    spread_px: int = 5
    clip_sigma: float = 2.5
    cores: tuple = ((1, 5), (2, 7), (2, 11), (3, 15))
    flank_k: float = 1.0
    flank_gap_px: int = 2
    border_px: int = 12
    horizon_margin_px: float = 8.0
    candidate_z: float = 4.0
    declare_z: float = 6.5
    max_terrain_candidates: int = 30

    def __post_init__(self):
        super().__post_init__()
        lags = tuple(self.lags)
        if (not lags or any(not isinstance(k, (int, np.integer)) or k < 1 for k in lags)
                or len(set(lags)) != len(lags)):
            raise ValueError(f"lags: {self.lags!r} is not allowed; expected distinct positive integers")
        if not isinstance(self.min_lags, (int, np.integer)) or not 1 <= self.min_lags <= len(lags):
            raise ValueError(f"min_lags: {self.min_lags!r} is not allowed; expected an integer in [1, {len(lags)}]")
        for name, lo, hi in (("tolerance_px", 0, 5), ("border_px", 0, 100), ("max_terrain_candidates", 1, 1000)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
                raise ValueError(f"{name}: {v!r} is not allowed; expected an integer in [{lo}, {hi}]")
        for name in ("noise_px", "spread_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 3 or v % 2 == 0:
                raise ValueError(f"{name}: {v!r} is not allowed; expected an odd integer >= 3")
        if not self.cores or any(len(c) != 2 or int(c[0]) < 1 or int(c[1]) < 1 for c in self.cores):
            raise ValueError(f"cores: {self.cores!r} is not allowed; expected (height, width) pairs of positive px")
        if not isinstance(self.flank_gap_px, (int, np.integer)) or not 0 <= self.flank_gap_px <= 50:
            raise ValueError(f"flank_gap_px: {self.flank_gap_px!r} is not allowed; expected an integer in [0, 50]")
        for name in ("spread_k", "clip_sigma", "flank_k"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number >= 0")
        for name in ("ground_down_m", "horizon_margin_px", "candidate_z", "declare_z"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: {getattr(self, name)!r} is not allowed; expected a finite number")
        if self.candidate_z > self.declare_z:
            raise ValueError(f"candidate_z: {self.candidate_z!r} must not exceed declare_z ({self.declare_z!r})")


@nb.njit(cache=True, nogil=True)
def _median_var(old, med, var):
    N, H, W = old.shape
    buf = np.empty(N, np.float32)
    for v in range(H):
        for u in range(W):
            s = 0.0
            for k in range(N):
                x = old[k, v, u]
                s += x
                j = k  # insertion sort of the N values (N <= ~10)
                while j > 0 and buf[j - 1] > x:
                    buf[j] = buf[j - 1]
                    j -= 1
                buf[j] = x
            h = N // 2
            med[v, u] = buf[h] if N % 2 == 1 else np.float32(0.5) * (buf[h - 1] + buf[h])
            m = s / N
            s2 = 0.0
            for k in range(N):   # two-pass: no cancellation
                d = buf[k] - m
                s2 += d * d
            var[v, u] = s2 / N


@nb.njit(cache=True, nogil=True)
def _median_var5(old, med, var):
    """:func:`_median_var` for N = 5 (the default lags): a 9-comparator sorting network that LLVM turns into
    branch-free min / max over the row, ~20x faster; the same sorted values, summed in the same order, so
    the same bits."""
    _, H, W = old.shape
    for v in range(H):
        for u in range(W):
            a0, a1, a2, a3, a4 = old[0, v, u], old[1, v, u], old[2, v, u], old[3, v, u], old[4, v, u]
            s = 0.0
            s += a0
            s += a1
            s += a2
            s += a3
            s += a4
            if a0 > a1:
                a0, a1 = a1, a0
            if a3 > a4:
                a3, a4 = a4, a3
            if a2 > a4:
                a2, a4 = a4, a2
            if a2 > a3:
                a2, a3 = a3, a2
            if a0 > a3:
                a0, a3 = a3, a0
            if a0 > a2:
                a0, a2 = a2, a0
            if a1 > a4:
                a1, a4 = a4, a1
            if a1 > a3:
                a1, a3 = a3, a1
            if a1 > a2:
                a1, a2 = a2, a1
            med[v, u] = a2
            m = s / 5
            s2 = 0.0
            d = a0 - m
            s2 += d * d
            d = a1 - m
            s2 += d * d
            d = a2 - m
            s2 += d * d
            d = a3 - m
            s2 += d * d
            d = a4 - m
            s2 += d * d
            var[v, u] = s2 / 5


def median_var(old):
    """Per-pixel median and (population) variance of a stack, one compiled pass.

    Parameters
    ----------
    old : (N, H, W) float32 ndarray

    Returns
    -------
    med, var : (H, W) float32 ndarrays (``np.median(old, 0)``, ``old.var(0)`` to float32 rounding)
    """
    old = np.ascontiguousarray(old, np.float32)
    if old.ndim != 3 or len(old) < 1:
        raise ValueError(f"old: shape {old.shape} is not allowed; expected (N, H, W) with N >= 1")
    med = np.empty(old.shape[1:], np.float32)
    var = np.empty(old.shape[1:], np.float32)
    (_median_var5 if len(old) == 5 else _median_var)(old, med, var)
    return med, var


def covers_whole_output(M, src_shape, dst_shape, margin_px: float = 0.25) -> bool:
    """True when every output pixel of ``cv2.warpPerspective(src, M, ...)`` maps inside the source.

    The nearest-neighbour warp of a frame of ones is then all ones, so it need not run. The inverse map of
    the output's four corner pixels decides it: with a positive projective denominator at the four corners
    (so on the whole rectangle) the output rectangle maps onto the convex quadrilateral they span, so every
    output pixel lands within their extremes; those must lie ``margin_px`` inside the source's rounding
    range ``[-0.5, W - 0.5)`` (OpenCV rounds the inverse-mapped coordinate to the nearest pixel), a margin
    far above the ~1e-12 px by which OpenCV's own inverse and arithmetic can differ from these.

    Parameters
    ----------
    M : (3, 3) ndarray
        The forward map (source -> output pixels), as given to ``cv2.warpPerspective``.
    src_shape, dst_shape : (int, int)
        (rows, columns) of the source and the output.
    margin_px : float

    Returns
    -------
    bool
        False whenever it cannot be sure (the warp then runs).
    """
    Hs, Ws = src_shape
    Hd, Wd = dst_shape
    try:
        Minv = np.linalg.inv(np.asarray(M, np.float64))
    except np.linalg.LinAlgError:
        return False
    c = np.array([[0.0, 0.0, 1.0], [Wd - 1.0, 0.0, 1.0], [0.0, Hd - 1.0, 1.0], [Wd - 1.0, Hd - 1.0, 1.0]]) @ Minv.T
    if not np.all(np.isfinite(c)) or np.any(c[:, 2] <= 1e-9):
        return False
    x, y = c[:, 0] / c[:, 2], c[:, 1] / c[:, 2]
    lo = -0.5 + margin_px
    return bool(x.min() >= lo and x.max() <= Ws - 0.5 - margin_px and y.min() >= lo and y.max() <= Hs - 0.5 - margin_px)


# The compiled passes of terrain_change_z: each is the chain of NumPy expressions of
# terrain_change_z_reference named in its docstring, the same float32 operations in the same order.


@nb.njit(cache=True, nogil=True, inline="always")
def _np_max(a, b):
    """``np.maximum(a, b)`` of two scalars: a NaN in either propagates."""
    return a if (np.isnan(a) or a >= b) else b


@nb.njit(cache=True, nogil=True, inline="always")
def _np_min(a, b):
    """``np.minimum(a, b)`` of two scalars: a NaN in either propagates."""
    return a if (np.isnan(a) or a <= b) else b


@nb.njit(cache=True, nogil=True)
def _change_moments(gray, B, valid, D, m, Dm, DmD):
    """``D = gray - B``, ``m = valid.astype(float32)``, ``Dm = D * m``, ``DmD = Dm * D`` (the box filters' inputs)."""
    H, W = gray.shape
    one, zero = np.float32(1.0), np.float32(0.0)
    for v in range(H):
        g, b, ok, d_, m_, dm_, dmd_ = gray[v], B[v], valid[v], D[v], m[v], Dm[v], DmD[v]
        for u in range(W):
            d = g[u] - b[u]
            w = one if ok[u] else zero
            dm = d * w
            d_[u] = d
            m_[u] = w
            dm_[u] = dm
            dmd_[u] = dm * d


@nb.njit(cache=True, nogil=True, error_model="numpy")  # x / 0 is inf, as in NumPy (no check)
def _whiten(D, bm, bDm, bDmD, spread, spread_k, use_spread, clip_sigma, use_clip, mu, sd, Dc):
    """From the box-filtered ``m``, ``Dm``, ``DmD`` (``bm``, ``bDm``, ``bDmD``): ``cnt = maximum(bm, 1e-3)``,
    ``mu = bDm / cnt``, ``sd = sqrt(maximum(bDmD / cnt - mu * mu, 1))``, raised to ``spread_k * sqrt(spread)``
    (if ``use_spread``), and the change clipped to ``Dc = clip(D - mu, -c, c) + mu``, ``c = clip_sigma * sd``
    (if ``use_clip``; else ``Dc = D``)."""
    H, W = D.shape
    floor, one = np.float32(1e-3), np.float32(1.0)
    for v in range(H):
        d_, c_, s1, s2, sp, mu_, sd_, dc_ = D[v], bm[v], bDm[v], bDmD[v], spread[v], mu[v], sd[v], Dc[v]
        for u in range(W):
            cnt = _np_max(c_[u], floor)
            m = s1[u] / cnt
            s = np.sqrt(_np_max(s2[u] / cnt - m * m, one))
            if use_spread:
                s = _np_max(s, spread_k * np.sqrt(sp[u]))
            d = d_[u]
            if use_clip:
                c = clip_sigma * s
                d = _np_min(_np_max(d - m, -c), c) + m
            mu_[u] = m
            sd_[u] = s
            dc_[u] = d


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _core_px(c, left, right, m, s, gap, flank_k, scale):
    """One pixel of :func:`_core_z` before the maximum over the cores."""
    if gap > 0:
        c = c - flank_k * _np_max(_np_max(left, right) - m, np.float32(0.0))
    return (c - m) * (scale / s)


@nb.njit(cache=True, nogil=True, inline="always")
def _core_out(best, zk, ok, first, last):
    """The value :func:`_core_z` stores: the maximum over the cores so far, 0 outside ``valid`` at the last."""
    x = zk if first else _np_max(best, zk)
    if last and not ok:
        return np.float32(0.0)
    return x


@nb.njit(cache=True, nogil=True, error_model="numpy")  # x / 0 is inf, as in NumPy (no check)
def _core_z(core, mu, sd, valid, gap, flank_k, scale, first, last, best):
    """One core's ``z`` into ``best`` (its maximum over the cores so far): ``core`` less
    ``flank_k * maximum(flank - mu, 0)`` (``flank`` the larger of ``core`` ``gap`` px left and right, the edge
    column beyond the frame; ``gap`` 0: no flank test), then ``(core - mu) * (scale / sd)``. ``first``:
    ``best`` is set, not maximised; ``last``: the pixels outside ``valid`` are set to 0.

    Every pixel is computed (branch-free rows vectorise; the values outside ``valid`` are dropped at the
    last core), in three runs per row: the columns whose left neighbour is the edge column, those with both
    neighbours inside, those whose right neighbour is the edge column."""
    H, W = core.shape
    g = min(gap, W)
    for v in range(H):
        c_, mu_, sd_, ok, b_ = core[v], mu[v], sd[v], valid[v], best[v]
        first_col, last_col = c_[0], c_[W - 1]
        for u in range(g):                      # left neighbour beyond the frame: the edge column
            right = c_[u + gap] if u + gap < W else last_col
            zk = _core_px(c_[u], first_col, right, mu_[u], sd_[u], gap, flank_k, scale)
            b_[u] = _core_out(b_[u], zk, ok[u], first, last)
        n_mid = W - 2 * g
        if n_mid > 0:                           # both neighbours inside; slices keep the indices from 0
            cl, cc, cr = c_[:n_mid], c_[g:g + n_mid], c_[2 * g:]
            mm, ss, oo, bb = mu_[g:g + n_mid], sd_[g:g + n_mid], ok[g:g + n_mid], b_[g:g + n_mid]
            for i in range(n_mid):
                zk = _core_px(cc[i], cl[i], cr[i], mm[i], ss[i], gap, flank_k, scale)
                bb[i] = _core_out(bb[i], zk, oo[i], first, last)
        for u in range(max(g, W - g), W):       # right neighbour beyond the frame
            zk = _core_px(c_[u], c_[u - gap], last_col, mu_[u], sd_[u], gap, flank_k, scale)
            b_[u] = _core_out(b_[u], zk, ok[u], first, last)


def _change_inputs(gray, old_warped, valid):
    """``gray`` (H, W) and ``old_warped`` (N, H, W) as contiguous float32, ``valid`` as contiguous bool; a
    ``ValueError`` naming ``old_warped`` when its shape does not match the frame."""
    gray = np.ascontiguousarray(gray, np.float32)
    old = np.asarray(old_warped, np.float32)
    if old.ndim != 3 or old.shape[1:] != gray.shape:
        raise ValueError(f"old_warped: shape {old.shape} does not match the frame {gray.shape}; expected (N, H, W)")
    return gray, old, np.ascontiguousarray(valid, bool)


def _background(old, o: TerrainChangeOptions):
    """The old frames' median (dilated by ``tolerance_px``: misregistration by a pixel or two is no change)
    and their variance."""
    B, old_var = median_var(old)
    if o.tolerance_px > 0:
        r = int(o.tolerance_px)
        B = cv2.dilate(B, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    return B, old_var


def terrain_change_z(gray, old_warped, valid, options: TerrainChangeOptions):
    """The noise-whitened bright-side change of a frame against its warped old frames.

    The box filters are OpenCV's; the per-pixel arithmetic between them runs in three compiled passes
    (:func:`_change_moments`, :func:`_whiten`, :func:`_core_z`) with the float32 operations of
    :func:`terrain_change_z_reference` in the same order: the same bits, one pass each instead of ~30
    whole-frame NumPy temporaries.

    Parameters
    ----------
    gray : (H, W) float32 ndarray
        The current frame, grey 0-255.
    old_warped : (N, H, W) float32 ndarray
        The old frames, already warped onto the current one (ground-stabilised), N >= 1.
    valid : (H, W) bool ndarray
        Where to score (below the horizon, covered by every old frame, away from borders).
    options : TerrainChangeOptions

    Returns
    -------
    (H, W) float32 ndarray
        ``z`` in noise units (0 outside ``valid``).
    """
    o = options
    gray, old, valid = _change_inputs(gray, old_warped, valid)
    if not valid.any():
        return np.zeros(gray.shape, np.float32)
    B, old_var = _background(old, o)
    D, m, Dm, DmD = (np.empty_like(gray) for _ in range(4))
    _change_moments(gray, B, valid, D, m, Dm, DmD)
    # local mean and sd of the change over the valid pixels only (normalised convolution): next to the
    # horizon margin and the warp's border the invalid pixels would bias them
    n = (int(o.noise_px), int(o.noise_px))
    use_spread = o.spread_k > 0 and len(old) > 1
    spread = cv2.blur(old_var, (int(o.spread_px), int(o.spread_px))) if use_spread else old_var
    mu, sd, Dc = (np.empty_like(gray) for _ in range(3))
    _whiten(D, cv2.blur(m, n), cv2.blur(Dm, n), cv2.blur(DmD, n), spread, np.float32(o.spread_k), use_spread,
            np.float32(o.clip_sigma), o.clip_sigma > 0, mu, sd, Dc)
    z = np.empty_like(gray)
    for i, (h, w) in enumerate(o.cores):
        # the flank test (compactness) is in _core_z: see terrain_change_z_reference for its reasons
        gap = int(w) + int(o.flank_gap_px) if o.flank_k > 0 else 0
        _core_z(cv2.boxFilter(Dc, -1, (int(w), int(h))), mu, sd, valid, gap, np.float32(o.flank_k),
                np.float32(np.sqrt(int(h) * int(w))), i == 0, i == len(o.cores) - 1, z)
    return z


def terrain_change_z_reference(gray, old_warped, valid, options: TerrainChangeOptions):
    """:func:`terrain_change_z` in whole-frame NumPy operations (the reference its compiled passes equal bit
    for bit; tests/test_detection_terrain_change.py). Parameters and result as :func:`terrain_change_z`."""
    o = options
    gray, old, valid = _change_inputs(gray, old_warped, valid)
    z = np.zeros(gray.shape, np.float32)
    if not valid.any():
        return z
    B, old_var = _background(old, o)
    D = gray - B
    # local mean and sd of the change over the valid pixels only (normalised convolution): next to the
    # horizon margin and the warp's border the invalid pixels would bias them
    n = (int(o.noise_px), int(o.noise_px))
    m = valid.astype(np.float32)
    cnt = np.maximum(cv2.blur(m, n), np.float32(1e-3))
    Dm = D * m
    mu = cv2.blur(Dm, n) / cnt
    var = cv2.blur(Dm * D, n) / cnt - mu * mu
    sd = np.sqrt(np.maximum(var, np.float32(1.0)))
    if o.spread_k > 0 and len(old) > 1:
        spread = cv2.blur(old_var, (int(o.spread_px), int(o.spread_px)))
        np.maximum(sd, np.float32(o.spread_k) * np.sqrt(spread), out=sd)
    if o.clip_sigma > 0:
        c = np.float32(o.clip_sigma) * sd
        D = np.clip(D - mu, -c, c) + mu
    best = None
    for h, w in o.cores:
        core = cv2.boxFilter(D, -1, (int(w), int(h)))
        if o.flank_k > 0:
            # a compact change, not a line: the same box beside it (left or right, past a gap) must not
            # have changed as well; flickering thin lines (runway markings aliased at 2 samples per
            # pixel) and misregistered long edges change along their whole length
            g = int(w) + int(o.flank_gap_px)
            flank = np.empty_like(core)
            flank[:, g:] = core[:, :-g]
            flank[:, :g] = core[:, :1]
            np.maximum(flank[:, :-g], core[:, g:], out=flank[:, :-g])
            np.maximum(flank[:, -g:], core[:, -1:], out=flank[:, -g:])
            core = core - np.float32(o.flank_k) * np.maximum(flank - mu, np.float32(0.0))
        zk = (core - mu) * (np.float32(np.sqrt(int(h) * int(w))) / sd)
        best = zk if best is None else np.maximum(best, zk)
    z[valid] = best[valid]
    return z


class TerrainChangeDetector(CmoHmmDetector):
    """CMO + HMM bank above the horizon; below it the whitened change against a multi-frame
    ground-stabilised median background (:func:`terrain_change_z`), candidates its local maxima."""

    name = "terrain_change"

    def __init__(self, options: TerrainChangeOptions | None = None):
        opts = options or TerrainChangeOptions()
        if not isinstance(opts, TerrainChangeOptions):
            raise TypeError(f"options: expected TerrainChangeOptions, got {type(opts).__name__}")
        super().__init__(opts)

    def reset(self):
        super().reset()
        o = getattr(self, "options", None)
        self._history = deque(maxlen=max(o.lags) if isinstance(o, TerrainChangeOptions) else 1)
        self.last_z = None

    def _below_valid(self, shape, ctx: FrameContext):
        o = self.options
        H, W = shape
        below = np.zeros((H, W), bool)
        line = horizon_line(ctx.K, ctx.R_cam_from_world)
        if not np.all(np.isfinite(line)):
            return below, line
        uu = np.arange(W, dtype=np.float32) * np.float32(line[0])
        vv = np.arange(H, dtype=np.float32) * np.float32(line[1]) + np.float32(line[2] + o.horizon_margin_px)
        or_below_line(below, uu, vv)   # below |= a u + b v + c + margin <= 0
        return below, line

    def change_z(self, gray, ctx: FrameContext):
        """(H, W) float32 ``z`` below the horizon (0 elsewhere), or None (no attitude, too little history,
        nothing below the horizon)."""
        o = self.options
        if ctx.K is None or ctx.R_cam_from_world is None:
            return None
        H, W = gray.shape
        hist = [h for h in self._history if h[0].shape == gray.shape]
        n_back = len(hist)
        valid_full, _ = self._below_valid(gray.shape, ctx)
        rows = np.flatnonzero(valid_full.any(axis=1))
        if not len(rows):
            return None
        # Only the band of rows below the horizon is warped and scored, with a margin wider than every
        # filter's reach (so the scored pixels see what they would in the whole frame: identical output;
        # tests/test_detection_terrain_change.py). Above the horizon there is nothing to score.
        reach = (int(o.tolerance_px) + max(int(o.noise_px) // 2, int(o.spread_px) // 2,
                                           max(int(h) for h, _ in o.cores) // 2) + 2)
        top, bot = max(0, int(rows[0]) - reach), min(H, int(rows[-1]) + 1 + reach)
        valid = valid_full[top:bot].copy()
        shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -float(top)], [0.0, 0.0, 1.0]])  # full -> band rows
        Hb = bot - top
        r0 = float(rows[0] - top)       # the band's first row with a valid pixel
        R2 = np.asarray(ctx.R_cam_from_world, float)
        lags = [k for k in o.lags if k <= n_back]
        if len(lags) < o.min_lags:
            return None
        olds = np.empty((len(lags), Hb, W), np.float32)   # the warps write into it (no stacking copy)
        for i, k in enumerate(lags):
            prev, R1, t1 = hist[n_back - k]
            Hm = None
            if ctx.t_cam_from_world is not None and t1 is not None:
                Hm = ground_homography(ctx.K, R1, t1, R2, ctx.t_cam_from_world, o.ground_down_m)
            if Hm is None:
                Hm = ctx.K @ (R2 @ R1.T) @ np.linalg.inv(ctx.K)
            Hm = shift @ Hm
            cv2.warpPerspective(prev, Hm, (W, Hb), dst=olds[i], flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
            # the coverage matters only where ``valid`` can be True, the band's rows from r0 down: where the
            # old frame provably covers all of them, its warp of ones would change nothing
            if not covers_whole_output(np.array([[1.0, 0, 0], [0, 1.0, -r0], [0, 0, 1.0]]) @ Hm, (H, W), (Hb - r0, W)):
                valid = self._and_covered(valid, Hm, (H, W))
        if o.border_px > 0:
            b = int(o.border_px)
            valid = cv2.erode(valid.view(np.uint8), np.ones((2 * b + 1, 2 * b + 1), np.uint8),
                              borderType=cv2.BORDER_CONSTANT, borderValue=0).view(bool)
        if not valid.any():
            return None
        z = np.zeros((H, W), np.float32)
        z[top:bot] = terrain_change_z(gray[top:bot], olds, valid, o)
        return z

    def _and_covered(self, valid, Hm, src_shape):
        """``valid`` and the output pixels of the warp by ``Hm`` that the old frame covers: the nearest-neighbour
        warp of ones, by arithmetic (:func:`and_coverage`) or, where that declines, by the warp itself."""
        out = and_coverage(Hm, src_shape, valid)
        if out is None:
            cover = cv2.warpPerspective(self._ones(*src_shape), Hm, valid.shape[::-1], flags=cv2.INTER_NEAREST,
                                        borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            out = valid & cover.view(bool)
        return out

    def _ones(self, H, W):
        """A cached (H, W) uint8 frame of ones: the coverage warps' source."""
        ones = getattr(self, "_ones_cache", None)
        if ones is None or ones.shape != (H, W):
            ones = self._ones_cache = np.ones((H, W), np.uint8)
        return ones

    def terrain_candidates(self, gray, ctx: FrameContext):
        """The below-horizon half alone: the frame joins the history, its change ``z`` is scored
        (:meth:`change_z`, kept as ``last_z``) and its local maxima are the candidates.

        A fused stage (:mod:`.sense`) calls this without the CMO bank above the horizon. Call it once per
        frame, in order (it keeps the history).

        Parameters
        ----------
        gray : (H, W) float32 ndarray
            The frame's grey, 0-255.
        ctx : FrameContext

        Returns
        -------
        (reason, candidates): ``"warming_up"`` while fewer than ``min_lags`` old frames exist, ``"no_attitude"``
        without K and attitude (no horizon, no ground warp: no candidates), else ``"ok"``; the candidates
        below the horizon line (``above_horizon`` left 0: :meth:`Detector.detect` sets it).
        """
        o = self.options
        has_att = ctx.K is not None and ctx.R_cam_from_world is not None
        z = self.change_z(gray, ctx) if has_att else None
        self._history.append((np.asarray(gray, np.float32),
                              None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float),
                              None if ctx.t_cam_from_world is None else np.asarray(ctx.t_cam_from_world, float)))
        self.last_z = z
        if not has_att:
            return "no_attitude", []
        if z is None:
            n_back = len(self._history) - 1   # old frames there were for this one
            warming = sum(k <= n_back for k in o.lags) < o.min_lags
            return ("warming_up" if warming else "ok"), []
        vs, us = local_maxima(z, float(o.candidate_z), radius_px=4, max_count=int(o.max_terrain_candidates))
        if not len(vs):
            return "ok", []
        sizes = residual_sizes(gray, vs, us)
        return "ok", [Candidate(u=float(u), v=float(v), size_px=float(sz), score=float(z[v, u]),
                                detected=bool(z[v, u] >= o.declare_z)) for v, u, sz in zip(vs, us, sizes)]

    def _detect(self, gray, ctx: FrameContext):
        reason, cands = super()._detect(gray, ctx)
        why, below = self.terrain_candidates(gray, ctx)
        if why == "no_attitude":
            return reason, cands
        line = horizon_line(ctx.K, ctx.R_cam_from_world)
        if cands:
            # the CMO bank's candidates only where the benchmark counts them as above the horizon (the
            # same rule as Detector.detect); below it the terrain change speaks
            uv = np.array([[c.u, c.v] for c in cands])
            side = horizon_side(uv, line, np.array([0.5 * c.size_px + 1.0 for c in cands]))
            cands = [c for c, s in zip(cands, side) if s == 1]
        if why == "warming_up" and reason == "ok":
            reason = "warming_up"
        return reason, cands + below
