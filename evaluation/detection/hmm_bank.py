"""Compiled step of the HMM track-before-detect filter bank (numba, ``cache=True``; issue 13 speed).

One frame of the bank of :mod:`.cmo_hmm` is, per filter and per pixel: the prediction (a correlation
with the filter's transition kernel: sum for the forward recursion, weighted maximum for Viterbi), the
death/birth mixing with the tile's null state, the likelihood ratio, the per-tile sum, and after it the
per-tile normalisation and the maximum over the bank. With NumPy/OpenCV that is ten full-frame passes
per filter (each allocating a frame); here it is two passes over the (Q, H, W) posterior stack, row by
row, the prediction over each row's taps as contiguous (vectorised) loops. The arithmetic is the same
float32 arithmetic in the same order as the reference implementation :func:`hmm_step_reference` (kept
here, the tests compare both); only the order of the six-term sums of the forward prediction and of the
float64 tile sums may differ from OpenCV's / NumPy's, i.e. in the last bit.

The first call in a fresh checkout compiles (a few seconds); later processes load the compiled code
from ``__pycache__``.
"""

from __future__ import annotations

import cv2
import numba as nb
import numpy as np

__all__ = ["clutter_log_lr", "hmm_step", "hmm_step_reference", "kernel_taps", "median_mad_u8"]


def kernel_taps(kernels) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Non-zero entries of the bank's correlation kernels, raster order (as ``cv2.filter2D`` visits them).

    Parameters
    ----------
    kernels : list of Q (2r+1, 2r+1) float32 ndarrays (correlation kernels, :func:`.transition_kernels`)

    Returns
    -------
    dv, du : (Q, M) int64 ndarrays
        Offsets of the source pixel: ``pred[v, u] = sum_t w[q, t] * post[v + dv[q, t], u + du[q, t]]``.
    w : (Q, M) float32 ndarray
    n : (Q,) int64 ndarray
        Number of taps of each filter (rows are padded to M).
    """
    Q = len(kernels)
    r = kernels[0].shape[0] // 2
    taps = [[(a - r, b - r, float(k[a, b])) for a in range(k.shape[0]) for b in range(k.shape[1]) if k[a, b] != 0]
            for k in kernels]
    M = max(len(t) for t in taps)
    dv, du = np.zeros((Q, M), np.int64), np.zeros((Q, M), np.int64)
    w, n = np.zeros((Q, M), np.float32), np.zeros(Q, np.int64)
    for q, t in enumerate(taps):
        n[q] = len(t)
        for i, (a, b, x) in enumerate(t):
            dv[q, i], du[q, i], w[q, i] = a, b, x
    return dv, du, w, n


# Loops run over slices from index 0 (u in range(n) into a[u0:u1]): LLVM then knows the indices are
# non-negative, drops numba's negative-index wrap-around and vectorises; a[u + d] with a signed offset
# measured 30x slower.
@nb.njit(cache=True, nogil=True, fastmath={"reassoc"})
def _sum64(x):
    # float64 sum of a row segment; reassociation only (vectorised), no finite-math assumptions
    s = 0.0
    for u in range(x.shape[0]):
        s += np.float64(x[u])
    return s


@nb.njit(cache=True, nogil=True)
def _predict_unnormalised(post, lr, dv, du, w, n, c_birth, keep, T, viterbi, out, tile_sum):
    Q, H, W = post.shape
    tw = tile_sum.shape[2]
    acc = np.empty(W, np.float32)
    zero = np.float32(0.0)
    for q in range(Q):
        for v in range(H):
            acc[:] = zero
            for t in range(n[q]):
                vv = v + dv[q, t]
                if vv < 0 or vv >= H:
                    continue                    # outside the frame: probability 0 (constant border)
                d = du[q, t]
                wt = w[q, t]
                u0 = max(0, -d)
                u1 = min(W, W - d)
                a = acc[u0:u1]
                src = post[q, vv, u0 + d:u1 + d]
                if viterbi:
                    for u in range(a.shape[0]):
                        x = wt * src[u]
                        a[u] = max(a[u], x)
                else:
                    for u in range(a.shape[0]):
                        a[u] += wt * src[u]
            ty = v // T
            lrv = lr[v]
            for j in range(tw):
                c = c_birth[q, ty, j]
                u0 = j * T
                u1 = min(W, u0 + T)
                dst = out[q, v, u0:u1]
                a = acc[u0:u1]
                lv = lrv[u0:u1]
                for u in range(dst.shape[0]):
                    dst[u] = (keep * a[u] + c) * lv[u]
                tile_sum[q, ty, j] += _sum64(dst)


@nb.njit(cache=True, nogil=True)
def _normalise_and_max(out, total, T, best):
    Q, H, W = out.shape
    tw = total.shape[2]
    for q in range(Q):
        for v in range(H):
            ty = v // T
            for j in range(tw):
                tot = total[q, ty, j]
                u0 = j * T
                u1 = min(W, u0 + T)
                dst = out[q, v, u0:u1]
                b = best[v, u0:u1]
                if q == 0:
                    for u in range(dst.shape[0]):
                        y = dst[u] / tot
                        dst[u] = y
                        b[u] = y
                else:
                    for u in range(dst.shape[0]):
                        y = dst[u] / tot
                        dst[u] = y
                        b[u] = max(b[u], y)


def median_mad_u8(sample: np.ndarray) -> tuple[float, float]:
    """``np.median(x)`` and ``np.median(|x - median|)`` of a uint8 sample, from its histogram (exact).

    Parameters
    ----------
    sample : uint8 ndarray (any shape, at least one element)

    Returns
    -------
    median, mad : float
    """
    x = np.ascontiguousarray(sample).ravel()
    n = x.size
    if n == 0:
        raise ValueError("sample: empty")
    cum = np.cumsum(np.bincount(x, minlength=256))

    def kth(c, k):  # value of the k-th smallest (0-based) from a cumulative histogram
        return int(np.searchsorted(c, k, side="right"))

    lo, hi = (n - 1) // 2, n // 2
    med2 = kth(cum, lo) + kth(cum, hi)                    # twice the median: an integer
    d2 = np.abs(2 * x.astype(np.int32) - med2)            # twice |x - median|: integers
    cd = np.cumsum(np.bincount(d2))
    return med2 / 2.0, (kth(cd, lo) + kth(cd, hi)) / 4.0


@nb.njit(cache=True, nogil=True)
def _clutter_log_lr(c8, local_sum, scale, med, sigma, k, zmax, z0, gain, out):
    H, W = c8.shape
    zero = np.float32(0.0)
    for v in range(H):
        cv_, lv, ov = c8[v], local_sum[v], out[v]
        for u in range(W):
            e = np.float32(lv[u] * scale) - med     # the box mean as cv2.blur rounds it (double scale)
            e = max(e, zero)
            z = np.float32(cv_[u]) / (sigma + k * e)
            z = min(z, zmax)
            ov[u] = gain * (z - z0)


def clutter_log_lr(c8, local_sum, box_area, med, sigma, k, z_max, z0, gain, out=None):
    """``gain * (min(c / (sigma + k * max(local - med, 0)), z_max) - z0)`` in one float32 pass.

    The log-likelihood ratio of the clutter-normalised CMO (NumPy's float32 operations in NumPy's order:
    the same values as the expression on the float arrays).

    Parameters
    ----------
    c8 : (H, W) uint8 ndarray
        CMO response.
    local_sum : (H, W) int32 ndarray
        Its box sums over ``box_area`` pixels (``local = local_sum / box_area`` rounded as ``cv2.blur``
        rounds a float image: the exact sum times the double reciprocal, to float32).
    med, sigma, k, z_max, z0, gain : float

    Returns
    -------
    (H, W) float32 ndarray
    """
    if out is None:
        out = np.empty(c8.shape, np.float32)
    _clutter_log_lr(c8, local_sum, 1.0 / float(box_area), np.float32(med), np.float32(sigma), np.float32(k),
                    np.float32(z_max), np.float32(z0), np.float32(gain), out)
    return out


def hmm_step(post, lr, null, taps, *, p_birth, p_death, tile_px, viterbi, out=None, best=None):
    """One frame of the bank: predict, mix with the null state, weigh by the likelihood, normalise per tile.

    Parameters
    ----------
    post : (Q, H, W) float32 C-contiguous ndarray
        Posteriors of the Q filters, already registered to this frame.
    lr : (H, W) float32 ndarray
        Likelihood ratio of this frame's measurement.
    null : (Q, th, tw) float32 ndarray
        Posterior of "no target" per filter and tile (tiles of ``tile_px``, the last ones partial).
    taps : tuple from :func:`kernel_taps`
    p_birth, p_death : float
    tile_px : int
    viterbi : bool
        Max-product prediction (best predecessor weighted by its transition probability) instead of sum.
    out : (Q, H, W) float32 ndarray or None
        Where the new posteriors go (must not be ``post``).
    best : (H, W) float32 ndarray or None
        Where the maximum over the bank goes.

    Returns
    -------
    out : (Q, H, W) float32 ndarray
    null_new : (Q, th, tw) float32 ndarray
    best : (H, W) float32 ndarray
    """
    H, W = post.shape[1:]
    if out is None:
        out = np.empty_like(post)
    if best is None:
        best = np.empty((H, W), np.float32)
    null = np.asarray(null, np.float32)
    area = float(tile_px * tile_px)
    c_birth = (np.float32(p_birth / area) * null).astype(np.float32)
    tile_sum = np.zeros(null.shape, np.float64)
    dv, du, w, n = taps
    _predict_unnormalised(post, lr, dv, du, w, n, c_birth, np.float32(1.0 - p_death), int(tile_px), bool(viterbi),
                          out, tile_sum)
    null_new = (np.float32(1.0 - p_birth) * null + np.float32(p_death) * (np.float32(1.0) - null)).astype(np.float32)
    total = (tile_sum.astype(np.float32) + null_new).astype(np.float32)
    _normalise_and_max(out, total, int(tile_px), best)
    return out, (null_new / total).astype(np.float32), best


def hmm_step_reference(post, lr, null, kernels, *, p_birth, p_death, tile_px, viterbi):
    """The same step with OpenCV/NumPy, one filter at a time (the implementation :func:`hmm_step` replaced).

    Forward prediction: ``cv2.filter2D`` with the correlation kernel (constant-zero border); Viterbi: the
    weighted maximum over the kernel's shifts (``cv2.warpAffine`` by whole pixels, zero border).
    Arguments and returns as :func:`hmm_step` (``kernels``: the list from :func:`.transition_kernels`).
    """
    H, W = post.shape[1:]
    T = int(tile_px)
    th, tw = -(-H // T), -(-W // T)
    area = float(T * T)

    def up(t):
        return np.repeat(np.repeat(t, T, axis=0), T, axis=1)[:H, :W]

    def tile_sums(a):
        pad = np.zeros((th * T, tw * T), np.float32)
        pad[:H, :W] = a
        return pad.reshape(th, T, tw, T).sum(axis=(1, 3), dtype=np.float64).astype(np.float32)

    outs, nulls, best = [], [], None
    for q, k in enumerate(kernels):
        p, nl = post[q], null[q]
        if viterbi:
            r = k.shape[0] // 2
            pred = np.zeros_like(p)
            kk = k[::-1, ::-1]
            for dv in range(-r, r + 1):
                for du in range(-r, r + 1):
                    wt = kk[dv + r, du + r]
                    if wt <= 0:
                        continue
                    M = np.float32([[1, 0, du], [0, 1, dv]])
                    pred = np.maximum(pred, wt * cv2.warpAffine(p, M, (W, H), flags=cv2.INTER_NEAREST))
        else:
            pred = cv2.filter2D(p, -1, k, borderType=cv2.BORDER_CONSTANT)
        pred = (1.0 - p_death) * pred + (p_birth / area) * up(nl)
        tgt = pred * lr
        null_new = (1.0 - p_birth) * nl + p_death * (1.0 - nl)
        total = tile_sums(tgt) + null_new
        tgt /= up(total)
        outs.append(tgt)
        nulls.append(null_new / total)
        best = tgt if best is None else np.maximum(best, tgt)
    return np.stack(outs), np.stack(nulls).astype(np.float32), best
