"""Compiled per-pixel passes of the detectors (numba, ``cache=True``; issue 13 speed).

Each kernel fuses a chain of whole-frame NumPy operations (each a pass over the frame and a new
temporary) into one pass, with the same float32 operations in the same order, so the results are the
NumPy results bit for bit (the tests compare them with the NumPy expressions they replace):

- :func:`ring_response` -- the SZTAKI blob filter ``core / n_core - (outer - core) / n_ring`` of every
  core from one integral image (:func:`integral_padded`, reflected border as ``cv2.boxFilter``): for
  the sky ``max_k |r_k| / d_k`` inside the sky mask, for the terrain change ``max_k r_k``. On a uint8
  frame the sums are exact integers, i.e. ``cv2.boxFilter``'s values; on the float change image the
  float64 integral may differ from OpenCV's sliding double sums in the last bit of the float32 result;
- :func:`change_integral` -- the terrain change (how far a pixel leaves the ``[min, max]`` range of the
  registered previous frame, fused with that dilation/erosion) written into the padded frame, and its
  integral image (``cv2.integral``'s order of sums): what ``copyMakeBorder`` + ``cv2.integral`` give;
- :func:`masked_change` -- the same change from a dilated and an eroded previous frame (small frames);
- :func:`terrain_score` -- the clutter-normalised terrain score merged with the sky score;
- :func:`or_below_line` -- the pixels below the horizon line added to a mask;
- :func:`and_coverage` -- a mask less the output pixels a warped frame does not cover (what the
  nearest-neighbour warp of a frame of ones gives, by arithmetic, a row at a time);
- :func:`sparse_local_maxima` -- the peaks of a masked score map among its few pixels above a threshold
  (what ``cv2.dilate`` + comparison gives, without the whole-frame passes).

Loops run over rows and, inside a row, from index 0 (LLVM then knows the indices are non-negative and
vectorises; numba's negative-index wrap-around otherwise costs ~30x).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["and_coverage", "change_integral", "integral_padded", "masked_change", "or_below_line", "ring_geometry", "ring_response", "sparse_local_maxima",
           "terrain_score"]


@nb.njit(cache=True, nogil=True)
def _masked_change(gray, hi, lo, valid, out):
    H, W = gray.shape
    zero = np.float32(0.0)
    for v in range(H):
        g, h, l_, m, o = gray[v], hi[v], lo[v], valid[v], out[v]
        for u in range(W):
            a = g[u] - h[u]
            b = l_[u] - g[u]
            x = (max(zero, a)) + (max(zero, b))
            o[u] = x if m[u] else zero


def masked_change(gray, hi, lo, valid, out=None):
    """``where(valid, max(gray - hi, 0) + max(lo - gray, 0), 0)`` (float32, one pass).

    Parameters
    ----------
    gray, hi, lo : (H, W) float32 ndarrays
        The frame, the dilated and the eroded registered previous frame.
    valid : (H, W) bool or uint8 ndarray

    Returns
    -------
    (H, W) float32 ndarray
    """
    if out is None:
        out = np.empty_like(gray)
    _masked_change(gray, hi, lo, valid, out)
    return out


@nb.njit(cache=True, nogil=True)
def _terrain_score(best, busy, valid, struct, sky_score, noise, k, out):
    H, W = best.shape
    zero = np.float32(0.0)
    for v in range(H):
        b, y, m, s, sk, o = best[v], busy[v], valid[v], struct[v], sky_score[v], out[v]
        for u in range(W):
            x = b[u] / (noise + k * y[u])
            t = x if m[u] else zero
            o[u] = t if s[u] else sk[u]


def terrain_score(best, busy, valid, struct, sky_score, noise, k, out=None):
    """``where(struct, where(valid, best / (noise + k * busy), 0), sky_score)`` (float32, one pass)."""
    if out is None:
        out = np.empty_like(best)
    _terrain_score(best, busy, valid, struct, sky_score, np.float32(noise), np.float32(k), out)
    return out


@nb.njit(cache=True, nogil=True)
def _sparse_peaks(score, mask, vs, us, r):
    H, W = score.shape
    keep = np.zeros(vs.shape[0], np.bool_)
    for i in range(vs.shape[0]):
        v, u = vs[i], us[i]
        s = score[v, u]
        ok = True
        for a in range(max(0, v - r), min(H, v + r + 1)):
            row, mrow = score[a], mask[a]
            for b in range(max(0, u - r), min(W, u + r + 1)):
                x = row[b] if mrow[b] else np.float32(0.0)
                if x > s:
                    ok = False
                    break
            if not ok:
                break
        keep[i] = ok
    return keep


@nb.njit(cache=True, nogil=True)
def _above_points(score, thr, mask, masked):
    H, W = score.shape
    n = 0
    for v in range(H):
        row = score[v]
        for u in range(W):
            if row[u] > thr and (not masked or mask[v, u]):
                n += 1
    vs = np.empty(n, np.intp)
    us = np.empty(n, np.intp)
    i = 0
    for v in range(H):
        row = score[v]
        for u in range(W):
            if row[u] > thr and (not masked or mask[v, u]):
                vs[i] = v
                us[i] = u
                i += 1
    return vs, us


def sparse_local_maxima(score, masks, threshold, *, radius_px=3, max_count=50, dense_fraction=0.02):
    """:func:`.base.local_maxima` of ``where(mask, score, 0)`` per mask, visiting only the pixels above ``threshold``.

    A pixel is a peak when it is above ``threshold`` (``threshold >= 0``) and no pixel of the masked map in
    its (2r+1)^2 neighbourhood (inside the frame) is larger: exactly what ``cv2.dilate`` + comparison
    gives. Where more than ``dense_fraction`` of the frame is above the threshold the dense version runs.

    Parameters
    ----------
    score : (H, W) float32 ndarray
    masks : (H, W) bool ndarray, or a tuple of them (the score is scanned once for all)

    Returns
    -------
    vs, us : (M,) int ndarrays, by decreasing score (ties in raster order), at most ``max_count``; a list
    of such pairs, one per mask, when ``masks`` is a tuple.
    """

    from .base import local_maxima

    if threshold < 0:
        raise ValueError(f"threshold: {threshold!r}; expected >= 0 (masked-out pixels are 0)")
    many = isinstance(masks, tuple)
    # the pixels above the threshold (inside the mask when there is one), in raster order: one compiled scan
    # (what cv2.findNonZero of ``score > threshold`` gives, without the whole-frame temporaries)
    one = masks if not many else np.ones((1, 1), np.bool_)
    vs_all, us_all = _above_points(score, np.float32(threshold), one, not many)
    masks = masks if many else (masks,)
    out = []
    for mask in masks:
        if len(vs_all) == 0:
            out.append((np.zeros(0, np.intp), np.zeros(0, np.intp)))
            continue
        us, vs = us_all, vs_all
        inside = mask[vs, us]
        vs, us = vs[inside], us[inside]
        if len(vs) > dense_fraction * score.size:
            masked = np.where(mask, score, np.float32(0.0)).astype(np.float32)
            out.append(local_maxima(masked, threshold, radius_px=radius_px, max_count=max_count))
            continue
        keep = _sparse_peaks(score, mask, vs, us, int(radius_px))
        vs, us = vs[keep], us[keep]
        s = score[vs, us]
        order = np.argsort(-s, kind="stable")[:max_count]
        out.append((vs[order], us[order]))
    return out if many else out[0]


@nb.njit(cache=True, nogil=True)
def _or_below_line(mask, uu, vv):
    H, W = mask.shape
    zero = np.float32(0.0)
    for v in range(H):
        m = mask[v]
        c = vv[v]
        for u in range(W):
            if uu[u] + c <= zero:
                m[u] = True


def or_below_line(mask, uu, vv):
    """``mask |= uu[None, :] + vv[:, None] <= 0`` in place (float32 sums, one pass, no temporaries).

    Parameters
    ----------
    mask : (H, W) bool ndarray
    uu : (W,) float32 ndarray
    vv : (H,) float32 ndarray
    """
    _or_below_line(mask, np.asarray(uu, np.float32), np.asarray(vv, np.float32))
    return mask


# -- centre-surround box sums from one integral image ---------------------------------------------------
def ring_geometry(cores, pad):
    """Padding and box offsets of the blob filter's boxes for :func:`ring_response` (BORDER_REFLECT).

    A (h, w) box at pixel (v, u) covers rows ``v - h // 2 .. v - h // 2 + h - 1`` (``cv2.boxFilter``'s
    default anchor), columns likewise. Returns ``(top, bottom, left, right)`` padding and a (K, 8) int64
    array: per core, the integral-image row/column offsets ``y0, y1, x0, x1`` of the core box, then of its
    surround box, relative to the padded pixel.
    """
    boxes = []
    for ch, cw in cores:
        ch, cw = int(ch), int(cw)
        boxes.append(((ch, cw), (ch + 2 * pad, cw + 2 * pad)))
    top = max(h // 2 for b in boxes for h, _ in b)
    bottom = max(h - 1 - h // 2 for b in boxes for h, _ in b)
    left = max(w // 2 for b in boxes for _, w in b)
    right = max(w - 1 - w // 2 for b in boxes for _, w in b)
    geo = np.zeros((len(boxes), 8), np.int64)
    for k, b in enumerate(boxes):
        for j, (h, w) in enumerate(b):
            geo[k, 4 * j:4 * j + 4] = (top - h // 2, top - h // 2 + h, left - w // 2, left - w // 2 + w)
    return (top, bottom, left, right), geo


@nb.njit(cache=True, nogil=True)
def _ring_row(a0, a1, b0, b1, g, nc, nr, dk, absolute, first, o):
    # one row, one core: a*/b* are the four integral rows of the core / surround box
    cx0, cx1, sx0, sx1 = g[2], g[3], g[6], g[7]
    Wo = o.shape[0]
    a00, a01, a10, a11 = a0[cx0:cx0 + Wo], a0[cx1:cx1 + Wo], a1[cx0:cx0 + Wo], a1[cx1:cx1 + Wo]
    b00, b01, b10, b11 = b0[sx0:sx0 + Wo], b0[sx1:sx1 + Wo], b1[sx0:sx0 + Wo], b1[sx1:sx1 + Wo]
    for j in range(Wo):
        c = np.float32(a11[j] - a01[j] - a10[j] + a00[j])
        s = np.float32(b11[j] - b01[j] - b10[j] + b00[j])
        r = c / nc - (s - c) / nr
        if absolute:
            r = abs(r) / dk
        if first or r > o[j]:
            o[j] = r


@nb.njit(cache=True, nogil=True)
def row_span(m, W):
    """(j0, j1): the first and one past the last True of the row mask ``m[:W]`` (j0 == j1 when none)."""
    j0 = 0
    while j0 < W and not m[j0]:
        j0 += 1
    j1 = W
    while j1 > j0 and not m[j1 - 1]:
        j1 -= 1
    return j0, j1


@nb.njit(cache=True, nogil=True)
def _ring(I, geo, n_core, n_ring, d, mask, absolute, step, Wfull, out):
    K = geo.shape[0]
    Ho, Wo = out.shape
    zero = np.float32(0.0)
    if step == 1:
        for v in range(Ho):
            o = out[v]
            j0, j1 = 0, Wo
            if absolute:
                # masked: only the row's span of mask pixels is computed (the rest is 0 anyway)
                j0, j1 = row_span(mask[v], Wo)
                for j in range(j0):
                    o[j] = zero
                for j in range(j1, Wo):
                    o[j] = zero
                if j1 == j0:
                    continue
            for k in range(K):
                g = geo[k]
                _ring_row(I[v + g[0], j0:], I[v + g[1], j0:], I[v + g[4], j0:], I[v + g[5], j0:], g, n_core[k],
                          n_ring[k], d[k], absolute, k == 0, o[j0:j1])
            if absolute:
                m = mask[v]
                for j in range(j0, j1):
                    if not m[j]:
                        o[j] = zero
        return
    # strided sample (the noise estimate): the sampled pixels only, the same operations as a full row's
    for i in range(Ho):
        v = i * step
        o = out[i]
        for k in range(K):
            g = geo[k]
            a0, a1, b0, b1 = I[v + g[0]], I[v + g[1]], I[v + g[4]], I[v + g[5]]
            cx0, cx1, sx0, sx1 = g[2], g[3], g[6], g[7]
            nc, nr, dk = n_core[k], n_ring[k], d[k]
            for j in range(Wo):
                u = j * step
                c = np.float32(a1[cx1 + u] - a0[cx1 + u] - a1[cx0 + u] + a0[cx0 + u])
                s = np.float32(b1[sx1 + u] - b0[sx1 + u] - b1[sx0 + u] + b0[sx0 + u])
                r = c / nc - (s - c) / nr
                if absolute:
                    r = abs(r) / dk
                if k == 0 or r > o[j]:
                    o[j] = r
        if absolute:
            for j in range(Wo):
                if not mask[v, j * step]:
                    o[j] = zero


def integral_padded(img, padding, border=None):
    """Integral image of ``img`` padded by ``(top, bottom, left, right)`` (BORDER_REFLECT by default).

    uint8 gives exact integer sums (int32 while they fit, else float64); float32 gives float64.
    """
    import cv2

    t, b, l_, r = padding
    p = cv2.copyMakeBorder(img, t, b, l_, r, cv2.BORDER_REFLECT if border is None else border)
    if img.dtype == np.uint8 and 255.0 * p.size < 2 ** 31:
        return cv2.integral(p, sdepth=cv2.CV_32S)
    return cv2.integral(p, sdepth=cv2.CV_64F)


def ring_response(I, geo, n_core, n_ring, shape, *, d=None, mask=None, step=1, out=None):
    """Blob-filter response ``core / n_core - (outer - core) / n_ring`` of every core from one integral image.

    Parameters
    ----------
    I : integral image from :func:`integral_padded` with :func:`ring_geometry`'s padding
    geo : (K, 8) int64 ndarray from :func:`ring_geometry`
    n_core, n_ring : (K,) sequences of float
    shape : (H, W) of the frame
    d : (K,) sequence of float or None
        With ``d``: ``|response_k| / d_k`` (the sky score), maximum over k, 0 outside ``mask``.
        Without: the maximum over k of the signed response (the terrain change filter).
    mask : (H, W) bool ndarray (with ``d``)
    step : int
        Every ``step``-th row and column only (the noise sample).

    Returns
    -------
    (ceil(H / step), ceil(W / step)) float32 ndarray
    """
    H, W = shape
    Ho, Wo = -(-H // step), -(-W // step)
    if out is None:
        out = np.empty((Ho, Wo), np.float32)
    absolute = d is not None
    dd = np.asarray(d if absolute else np.ones(len(geo)), np.float32)
    mm = mask if absolute else np.ones((1, 1), np.bool_)
    _ring(I, geo, np.asarray(n_core, np.float32), np.asarray(n_ring, np.float32), dd, mm, absolute, int(step), int(W),
          out)
    return out



# -- the terrain change image and its integral in two passes -------------------------------------------
@nb.njit(cache=True, nogil=True)
def _change_padded(gray, prev, valid, r, top, left, out):
    H, W = gray.shape
    zero = np.float32(0.0)
    big = np.float32(np.inf)
    # column max / min rows with r sentinels each side (the frame's outside is ignored, as by cv2.dilate)
    pmax = np.full(W + 2 * r, -big, np.float32)
    pmin = np.full(W + 2 * r, big, np.float32)
    hi = np.empty(W, np.float32)
    lo = np.empty(W, np.float32)
    cmax, cmin = pmax[r:r + W], pmin[r:r + W]
    for v in range(H):
        a0, a1 = max(0, v - r), min(H, v + r + 1)
        row = prev[a0]
        for u in range(W):
            cmax[u] = row[u]
            cmin[u] = row[u]
        for a in range(a0 + 1, a1):
            row = prev[a]
            for u in range(W):
                cmax[u] = max(cmax[u], row[u])
                cmin[u] = min(cmin[u], row[u])
        for u in range(W):
            hi[u] = pmax[u]
            lo[u] = pmin[u]
        for d in range(1, 2 * r + 1):
            smax, smin = pmax[d:d + W], pmin[d:d + W]
            for u in range(W):
                hi[u] = max(hi[u], smax[u])
                lo[u] = min(lo[u], smin[u])
        g, m = gray[v], valid[v]
        o = out[top + v, left:left + W]
        for u in range(W):
            x = max(g[u] - hi[u], zero) + max(lo[u] - g[u], zero)
            o[u] = x if m[u] else zero


@nb.njit(cache=True, nogil=True)
def _integral64(p, out):
    # cv2.integral's order: a running row sum added to the row above; four rows at a time (four independent
    # running sums per column step: the same additions, in the same order per row, without waiting on one)
    Hp, Wp = p.shape
    for x in range(Wp + 1):
        out[0, x] = 0.0
    y = 0
    while y + 4 <= Hp:
        r0, r1, r2, r3, r4 = out[y], out[y + 1], out[y + 2], out[y + 3], out[y + 4]
        p0, p1, p2, p3 = p[y], p[y + 1], p[y + 2], p[y + 3]
        r1[0] = 0.0
        r2[0] = 0.0
        r3[0] = 0.0
        r4[0] = 0.0
        s0 = s1 = s2 = s3 = 0.0
        for x in range(Wp):
            s0 += np.float64(p0[x])
            s1 += np.float64(p1[x])
            s2 += np.float64(p2[x])
            s3 += np.float64(p3[x])
            a = r0[x + 1] + s0
            r1[x + 1] = a
            b = a + s1
            r2[x + 1] = b
            c = b + s2
            r3[x + 1] = c
            r4[x + 1] = c + s3
        y += 4
    for yy in range(y, Hp):
        above, cur, src = out[yy], out[yy + 1], p[yy]
        cur[0] = 0.0
        s = 0.0
        for x in range(Wp):
            s += np.float64(src[x])
            cur[x + 1] = above[x + 1] + s


def change_integral(gray, prev, valid, change_px, padding):
    """Integral image of the reflected-padded terrain change, in two passes (float64, ``cv2.integral``'s values).

    The change is ``where(valid, max(gray - dilate(prev), 0) + max(erode(prev) - gray, 0), 0)`` with a
    (2 change_px + 1)^2 square (OpenCV's dilation/erosion border: the outside is ignored), written
    straight into the padded frame; the BORDER_REFLECT padding is copied in; the integral follows.

    Parameters
    ----------
    gray, prev : (H, W) float32 ndarrays
        The frame and the registered previous frame.
    valid : (H, W) bool ndarray
    change_px : int
    padding : (top, bottom, left, right) from :func:`ring_geometry`

    Returns
    -------
    (H + top + bottom + 1, W + left + right + 1) float64 ndarray
    """
    t, b, l_, r = padding
    H, W = gray.shape
    if min(H, W) <= max(t, b, l_, r):
        import cv2

        change = masked_change(gray, cv2.dilate(prev, np.ones((2 * change_px + 1,) * 2, np.uint8)),
                               cv2.erode(prev, np.ones((2 * change_px + 1,) * 2, np.uint8)), valid)
        return integral_padded(change, padding)
    p = np.empty((H + t + b, W + l_ + r), np.float32)
    _change_padded(gray, prev, valid, int(change_px), t, l_, p)
    # BORDER_REFLECT (fedcba|abcdef|fedcba): rows, then columns (corners follow)
    if t:
        p[:t, l_:l_ + W] = p[2 * t - 1:t - 1:-1, l_:l_ + W]
    if b:
        p[t + H:, l_:l_ + W] = p[t + H - 1:t + H - 1 - b:-1, l_:l_ + W]
    if l_:
        p[:, :l_] = p[:, 2 * l_ - 1:l_ - 1:-1]
    if r:
        p[:, l_ + W:] = p[:, l_ + W - 1:l_ + W - 1 - r:-1]
    out = np.empty((p.shape[0] + 1, p.shape[1] + 1), np.float64)
    _integral64(p, out)
    return out



# -- the apparent size of each peak's blob (base.residual_sizes), compiled -----------------------------
@nb.njit(cache=True, nogil=True)
def _box_mean_reflect(win, k, out):
    # cv2.blur(win, (k, k), borderType=BORDER_REFLECT) of an integer-valued float32 window: the box sums are
    # exact integers in float64 (as OpenCV's double running sums of them), scaled by 1 / k^2 and rounded to
    # float32 as OpenCV does
    h, w = win.shape
    r = k // 2
    inv = 1.0 / (k * k)
    rows = np.empty(h + 2 * r, np.intp)
    cols = np.empty(w + 2 * r, np.intp)
    for a in range(-r, h + r):
        aa = a
        while aa < 0 or aa >= h:      # fedcba|abcdef|fedcba
            aa = -aa - 1 if aa < 0 else 2 * h - aa - 1
        rows[a + r] = aa
    for b in range(-r, w + r):
        bb = b
        while bb < 0 or bb >= w:
            bb = -bb - 1 if bb < 0 else 2 * w - bb - 1
        cols[b + r] = bb
    rs = np.empty((h, w + 2 * r))       # per row the values along the padded columns, then horizontal sums
    for v in range(h):
        for j in range(w + 2 * r):
            rs[v, j] = win[v, cols[j]]
    # sliding sums: every partial sum is an integer below 2^53, so exact in any order
    hs = np.empty((h, w))
    for v in range(h):
        s = 0.0
        for j in range(k):
            s += rs[v, j]
        hs[v, 0] = s
        for u in range(1, w):
            s += rs[v, u + k - 1] - rs[v, u - 1]
            hs[v, u] = s
    col = np.zeros(w)
    for a in range(k):
        for u in range(w):
            col[u] += hs[rows[a], u]
    for v in range(h):
        if v > 0:
            for u in range(w):
                col[u] += hs[rows[v + k - 1], u] - hs[rows[v - 1], u]
        for u in range(w):
            out[v, u] = np.float32(col[u] * inv)


@nb.njit(cache=True, nogil=True)
def _residual_sizes(gray, vs, us, background_px, half, out):
    H, W = gray.shape
    n = 2 * half + 1
    blur = np.empty((n, n), np.float32)
    res = np.empty((n, n), np.float32)
    seen = np.zeros((n, n), np.int32)
    stack = np.empty((n * n, 2), np.intp)
    for i in range(len(vs)):
        v, u = vs[i], us[i]
        v0, v1, u0, u1 = max(0, v - half), min(H, v + half + 1), max(0, u - half), min(W, u + half + 1)
        win = gray[v0:v1, u0:u1]
        h, w = v1 - v0, u1 - u0
        b = blur[:h, :w]
        _box_mean_reflect(win, background_px, b)
        for a in range(h):
            for c in range(w):
                res[a, c] = abs(win[a, c] - b[a, c])
        pv, pu = v - v0, u - u0
        a0, a1, c0, c1 = max(0, pv - 1), min(h, pv + 2), max(0, pu - 1), min(w, pu + 2)
        peak = res[a0, c0]
        for a in range(a0, a1):
            for c in range(c0, c1):
                peak = max(peak, res[a, c])
        thr = np.float32(0.5) * peak
        # the 8-connected components of res > thr that touch the 3x3 around the peak; the one OpenCV labels
        # last (its labels follow the first 2x2 block of each component in block-raster order) decides
        for a in range(h):
            for c in range(w):
                seen[a, c] = 0
        best_key, best_size = -1, 1.0
        for a in range(a0, a1):
            for c in range(c0, c1):
                if seen[a, c] or not res[a, c] > thr:
                    continue
                seen[a, c] = 1
                top = 0
                stack[0, 0], stack[0, 1] = a, c
                top = 1
                key = (a // 2) * n + c // 2
                ymin, ymax, xmin, xmax = a, a, c, c
                while top > 0:
                    top -= 1
                    y, x = stack[top, 0], stack[top, 1]
                    key = min(key, (y // 2) * n + x // 2)
                    ymin, ymax, xmin, xmax = min(ymin, y), max(ymax, y), min(xmin, x), max(xmax, x)
                    for dy in range(-1, 2):
                        yy = y + dy
                        if yy < 0 or yy >= h:
                            continue
                        for dx in range(-1, 2):
                            xx = x + dx
                            if xx < 0 or xx >= w or seen[yy, xx] or not res[yy, xx] > thr:
                                continue
                            seen[yy, xx] = 1
                            stack[top, 0], stack[top, 1] = yy, xx
                            top += 1
                if key > best_key:
                    best_key = key
                    best_size = float(max(xmax - xmin + 1, ymax - ymin + 1))
        out[i] = best_size


def residual_sizes_integer(gray, vs, us, *, background_px: int = 15, half: int = 16):
    """:func:`.base.residual_sizes` in one compiled pass, for an integer-valued float32 frame (from uint8).

    The same values as the OpenCV version there (box mean, residual, half-peak threshold, the 8-connected
    component OpenCV's labelling picks); the tests compare them.

    Returns
    -------
    (M,) float64 ndarray
    """
    out = np.zeros(len(vs))
    _residual_sizes(np.ascontiguousarray(gray, np.float32), np.asarray(vs, np.intp), np.asarray(us, np.intp),
                    int(background_px), int(half), out)
    return out


@nb.njit(cache=True, nogil=True, inline="always")
def _edge_margins(Minv, u, v, src_h, src_w):
    """The output pixel (u, v)'s inverse-mapped point's margins inside the four edges of the source's
    rounding range ``(-0.5, W - 0.5) x (-0.5, H - 0.5)`` (positive inside), in units of ``|w|`` (the
    projective denominator, returned too): multiplied through by it, no division."""
    w = Minv[2, 0] * u + Minv[2, 1] * v + Minv[2, 2]
    aw = abs(w)
    s = 1.0 if w > 0 else -1.0
    nx = s * (Minv[0, 0] * u + Minv[0, 1] * v + Minv[0, 2])
    ny = s * (Minv[1, 0] * u + Minv[1, 1] * v + Minv[1, 2])
    return nx + 0.5 * aw, (src_w - 0.5) * aw - nx, ny + 0.5 * aw, (src_h - 0.5) * aw - ny, aw


@nb.njit(cache=True, nogil=True, inline="always")
def _pixel_cover(Minv, u, v, src_h, src_w, eps):
    """(covered, near) of one output pixel: its point inside the rounding range; within ``eps`` px of an
    edge of it, or a near-zero denominator (then rounding could decide otherwise)."""
    dl, dr, dt, db, aw = _edge_margins(Minv, u, v, src_h, src_w)
    near = min(min(abs(dl), abs(dr)), min(abs(dt), abs(db))) < eps * aw or aw < 1e-9
    return min(min(dl, dr), min(dt, db)) > 0, near


@nb.njit(cache=True, nogil=True)
def _row_run(Minv, v, W, src_h, src_w, eps):
    """The covered columns [a, b] of output row ``v``, or (-1, -1) when not proved (none covered, or the
    denominator changing sign along the row: the row is then decided pixel by pixel).

    Along a row whose denominator keeps its sign every edge margin is affine in ``u``, so the covered set
    is one run, bounded by the margins' roots. The run's ends and their outer neighbours are then
    checked pixel by pixel (:func:`_pixel_cover`: covered, not covered, none near): affine margins that
    clear ``eps`` there clear it on the whole run and beyond it, so every pixel is decided."""
    w0 = Minv[2, 0] * 0.0 + Minv[2, 1] * v + Minv[2, 2]
    w1 = Minv[2, 0] * (W - 1.0) + Minv[2, 1] * v + Minv[2, 2]
    if (w0 > 0) != (w1 > 0) or min(abs(w0), abs(w1)) < 1e-9:
        return -1, -1                        # the denominator changes sign (or nearly) along the row
    lo_u, hi_u = -1.0, W * 1.0
    e0 = _edge_margins(Minv, 0.0, v, src_h, src_w)
    e1 = _edge_margins(Minv, 1.0, v, src_h, src_w)
    for k in range(4):                       # margin k = beta + alpha u > 0
        beta, alpha = e0[k], e1[k] - e0[k]
        if alpha > 0:
            lo_u = max(lo_u, -beta / alpha)
        elif alpha < 0:
            hi_u = min(hi_u, -beta / alpha)
        elif beta <= 0:
            return -1, -1                    # no column covered (or all near an edge): pixel by pixel
    if not (lo_u < hi_u):
        return -1, -1
    a = max(int(np.floor(lo_u)) + 1, 0)
    b = min(int(np.ceil(hi_u)) - 1, W - 1)
    if a > b:
        return -1, -1
    for u, want in ((a, True), (b, True), (a - 1, False), (b + 1, False)):
        if 0 <= u < W:
            cov, near = _pixel_cover(Minv, float(u), v, src_h, src_w, eps)
            if near or cov != want:
                return -1, -1
    return a, b


@nb.njit(cache=True, nogil=True)
def _and_coverage(Minv, src_h, src_w, valid, eps, out):
    """``out = valid & covered`` (:func:`and_coverage`); False (``out`` then incomplete) where a pixel is
    near an edge. A row is one run where :func:`_row_run` proves it, else decided pixel by pixel."""
    H, W = valid.shape
    for v in range(H):
        ok, o = valid[v], out[v]
        fv = float(v)
        a, b = _row_run(Minv, fv, W, src_h, src_w, eps)
        if a >= 0:
            for u in range(W):
                o[u] = ok[u] and a <= u <= b
            continue
        for u in range(W):
            cov, near = _pixel_cover(Minv, float(u), fv, src_h, src_w, eps)
            if near:
                return False
            o[u] = ok[u] and cov
    return True


def and_coverage(M, src_shape, valid, eps_px: float = 1e-6):
    """``valid`` less the pixels a warped frame does not cover: ``valid & warpPerspective(ones, M,
    INTER_NEAREST, BORDER_CONSTANT 0)``, computed without the warp.

    OpenCV's nearest-neighbour warp maps each output pixel through the inverse of ``M`` in double
    precision and rounds to the nearest source pixel; the pixel is covered when that lands inside the
    source, i.e. when the unrounded point lies inside ``(-0.5, W - 0.5) x (-0.5, H - 0.5)``. This
    evaluates the same map (the inverse by ``cv2.invert``, as the warp inverts it), a row at a time as one
    run of covered columns (:func:`_row_run`), ~10x faster than the warp of ones. Where a point falls
    within ``eps_px`` of that range's edge (far above double rounding, so OpenCV's own arithmetic cannot
    land on the other side of it) or the map's denominator is near 0, it declines and returns None: the
    warp then decides (tests/test_detection_kernels.py compares both on random homographies).

    Parameters
    ----------
    M : (3, 3) ndarray
        The forward map (source -> output pixels), as given to ``cv2.warpPerspective``.
    src_shape : (int, int)
        (rows, columns) of the source.
    valid : (H, W) bool ndarray
        The output's pixels still valid (H, W its size).
    eps_px : float

    Returns
    -------
    (H, W) bool ndarray or None
    """
    import cv2

    ok, Minv = cv2.invert(np.asarray(M, np.float64))
    if not ok or not np.all(np.isfinite(Minv)):
        return None
    valid = np.ascontiguousarray(valid, bool)
    out = np.empty_like(valid)
    Hs, Ws = src_shape
    return out if _and_coverage(Minv, float(Hs), float(Ws), valid, float(eps_px), out) else None
