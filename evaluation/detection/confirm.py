"""Candidate verification by persistence: M-of-N confirmation over the last frames (issue 13, false alarms).

A single-frame detector tuned to see a 3-6 px aircraft in haze (the SZTAKI blob filter) also fires on
render noise, wave crests and texture; those flicker from frame to frame, whereas the intruder is there
in every frame, near where it was (derotated: a collision course keeps its bearing; a crossing moves a
pixel or two a frame). The confirmation stage wraps any detector of the registry and rescores each
candidate by its *track evidence*: for every one of the last ``window_frames`` frames (the current one
included) the best per-frame score among that frame's candidates within the gate (mapped into the current
frame by the camera rotation ``K R K^-1`` when the attitude is known), 0 when none; the confirmed score
is the ``min_hits``-th largest of these ``window_frames`` values, capped at the candidate's own score
(M-of-N with strength: a candidate scores ``s`` only if it had a score of at least ``s`` in ``min_hits``
of the frames, the current one among them). Standard practice in
track confirmation (M-of-N logic); the values of the window, hits and gate are chosen on the tune
scenarios only (evaluation/detection/README.md).

Before the persistence test each candidate above or on the horizon line is checked for *clear sky around it*
(``ring_mad_max``): the spread ``(q90 - q10) / 2.5631`` (grey levels 0-255) of the grey in an
annulus ``ring_px`` around it. An aircraft in the sky is surrounded by sky (a spread of about one grey level:
the sensor noise); the persistent false alarms of a blob filter in the sky are the skyline (peaks of
the ridge above the horizon line, a coast), whose annulus holds sky and land. The per-frame score is
multiplied by ``min(1, (ring_mad_max / spread)^2)``.

*Isolated against the sky* (``isolation``, horizon-aware): the annulus alone penalises an aircraft just
above a ridge (the ridge is in the annulus' lower half) and a near aircraft (its own wings are). So the
background is modelled from the *sky side* of the candidate only (the half of the annulus towards the
sky, from the horizon line's normal; "up" without an attitude): a plane fitted to those pixels and the
spread of its residual. The pixels of a window ``isolation_px`` around the candidate that leave that model
by more than ``isolation_k`` spreads are foreground; the candidate's blob is the foreground component at
it. When that blob stays inside the window (surrounded by sky-like pixels: an object in the sky, however
close to a skyline) the clear-sky factor is taken from the sky side's spread; when it reaches the window's
border (a ridge peak, a coast, a cloud edge: connected to extended structure) the whole annulus' spread
decides, as above. The blob's extent along its major axis is the candidate's span estimate
(``span_px``: the wingtip span the chain needs, not the filter's core).

*Motion*: a near aircraft moves faster than any fixed gate (the tiny encounter fixture: 38-52 px of span,
20-30 px a frame at 2 Hz). Besides the stationary hypothesis (after derotation, the gate above), every
earlier candidate within an *acquisition* gate that scales with the candidate's span
(``gate_px + j (gate_px_per_frame + acquire_span_factor * span)``, j frames back) proposes a constant
image velocity; the other frames support it within the ordinary gate around the positions that velocity
predicts; the hypothesis with the best M-of-N evidence counts.
"""

from __future__ import annotations

import dataclasses
import functools
from collections import deque
from dataclasses import dataclass

import numba as nb
import numpy as np

from .base import Candidate, Detector, FrameContext, FrameDetections

__all__ = ["ConfirmOptions", "ConfirmedDetector"]


@dataclass(frozen=True, kw_only=True)
class ConfirmOptions:
    """Options of :class:`ConfirmedDetector`.

    Parameters
    ----------
    base : str
        The wrapped method (a key of :data:`.registry.METHODS`, not itself a confirmed one).
    window_frames : int
        N: frames looked at, the current one included.
    min_hits : int
        M: the confirmed score is the M-th largest of the N per-frame scores.
    gate_px, gate_px_per_frame : float
        A candidate j frames back supports the current one within ``gate_px + j * gate_px_per_frame``
        (after derotation).
    gate_size_factor : float
        The gate grows by this times the candidate's size per frame back (a near aircraft moves and
        looms faster).
    declare_score : float or None
        Declared from this confirmed score up (None: the base detector's own declaration threshold
        for sky candidates, ``declare_score`` of its options).
    ring_px : (float, float)
        Inner and outer radius of the clear-sky annulus, px.
    ring_mad_max : float or None
        Spread (grey levels) of a clear annulus; None: no clear-sky check.
    ring_size_factor : float
        The annulus moves out to start at ``ring_size_factor * size_px`` where that is beyond
        ``ring_px[0]`` (its width kept; at most 30 px out).
    isolation : bool
        The sky-side background model and the isolation test (module docstring); False: the annulus only.
    isolation_px : int
        Half-size of the largest isolation window, px (an aircraft up to about twice this span fits). The
        test runs in a 16 px one first and moves to this one only for a blob that reaches the small
        window's border while filling less than a quarter of it (a wing, not a ridge).
    isolation_k : float
        Foreground: more than this many sky-side spreads from the sky-side plane (the spread floored at
        ``isolation_floor``).
    isolation_floor : float
        Smallest spread (grey levels) used for the foreground threshold (quantisation and render noise).
    acquire_span_factor : float or None
        Constant-velocity hypotheses from earlier candidates within the acquisition gate (module
        docstring), px per frame back per px of span estimate; None: stationary gate only.
    skyline_px : int
        Passed to the base detector's ``skyline_px`` (the SZTAKI skyline band) when it has that option;
        ignored otherwise.
    """

    base: str = "sztaki"
    window_frames: int = 5
    min_hits: int = 3
    gate_px: float = 3.0
    gate_px_per_frame: float = 1.5
    gate_size_factor: float = 0.25
    declare_score: float | None = None
    ring_px: tuple = (6.0, 12.0)
    ring_mad_max: float | None = 3.0
    ring_size_factor: float = 0.0
    isolation: bool = True
    isolation_px: int = 48
    isolation_k: float = 4.0
    isolation_floor: float = 1.0
    acquire_span_factor: float | None = 0.75
    skyline_px: int = 12

    def __post_init__(self):
        from .registry import METHODS

        if self.base not in METHODS or METHODS[self.base][0] is ConfirmedDetector:
            raise ValueError(f"base: {self.base!r} is not allowed; expected one of "
                             f"{sorted(k for k, v in METHODS.items() if v[0] is not ConfirmedDetector)}")
        if not isinstance(self.window_frames, (int, np.integer)) or not 1 <= self.window_frames <= 30:
            raise ValueError(f"window_frames: {self.window_frames!r} is not allowed; expected an integer in [1, 30]")
        if not isinstance(self.min_hits, (int, np.integer)) or not 1 <= self.min_hits <= self.window_frames:
            raise ValueError(f"min_hits: {self.min_hits!r} is not allowed; expected an integer in "
                             f"[1, window_frames={self.window_frames}]")
        if not (self.gate_px > 0 and self.gate_px_per_frame >= 0 and self.gate_size_factor >= 0):
            raise ValueError(f"gate_px, gate_px_per_frame, gate_size_factor: {self.gate_px!r}, "
                             f"{self.gate_px_per_frame!r}, {self.gate_size_factor!r}; expected gate_px > 0 and "
                             "the others >= 0")
        if len(self.ring_px) != 2 or not 0 <= self.ring_px[0] < self.ring_px[1] <= 30:
            raise ValueError(f"ring_px: {self.ring_px!r} is not allowed; expected (inner, outer) with "
                             "0 <= inner < outer <= 30")
        if not 0 <= self.ring_size_factor <= 2:
            raise ValueError(f"ring_size_factor: {self.ring_size_factor!r} is not allowed; expected in [0, 2]")
        if not isinstance(self.isolation_px, (int, np.integer)) or not 4 <= self.isolation_px <= 64:
            raise ValueError(f"isolation_px: {self.isolation_px!r} is not allowed; expected an integer in [4, 64]")
        if not (self.isolation_k > 0 and self.isolation_floor > 0):
            raise ValueError(f"isolation_k, isolation_floor: {self.isolation_k!r}, {self.isolation_floor!r}; "
                             "expected both > 0")
        if self.acquire_span_factor is not None and not 0 <= self.acquire_span_factor <= 5:
            raise ValueError(f"acquire_span_factor: {self.acquire_span_factor!r} is not allowed; expected in "
                             "[0, 5] or None")
        if not isinstance(self.skyline_px, (int, np.integer)) or not 0 <= self.skyline_px <= 64:
            raise ValueError(f"skyline_px: {self.skyline_px!r} is not allowed; expected an integer in [0, 64]")
        if self.ring_mad_max is not None and not self.ring_mad_max > 0:
            raise ValueError(f"ring_mad_max: {self.ring_mad_max!r} is not allowed; expected > 0 or None")


def _median(x: np.ndarray) -> float:
    """Median of a 1-D array (np.partition; the small arrays here make np.median's overhead dominate)."""
    n = len(x)
    if n % 2:
        return float(np.partition(x, n // 2)[n // 2])
    p = np.partition(x, (n // 2 - 1, n // 2))
    return 0.5 * float(p[n // 2 - 1] + p[n // 2])


def _blob_against_sky_reference(win, inside, use, xx, yy, k, floor):
    """The NumPy reference of :func:`_blob_against_sky` (the implementation before the compiled fit; the tests
    compare the two). One pass of the isolation test on a (2R+1, 2R+1) window: a plane fitted to the pixels ``use`` (trimmed
    least squares), the spread ``(q90 - q10) / 2.5631`` of its residual there, foreground
    ``|win - plane| > k max(sigma, floor)`` (sigma: the scaled MAD of the kept residuals; in the frame only),
    the 8-connected foreground component at the centre (3x3); the blob is that component with the pieces
    1 px apart (a thin wing breaks up at the threshold) unless those reach the border.

    Returns
    -------
    (spread, isolated, blob, foreground): ``blob`` the component's (2R+1, 2R+1) bool mask or None when there is none at
    the centre (not isolated then); isolated: the component does not reach the window's border.
    """
    import cv2

    R = win.shape[0] // 2
    x = win[use].astype(float)
    A = np.c_[np.ones(len(x)), xx[use], yy[use]]
    keep = np.ones(len(x), bool)
    for _ in range(3):  # trimmed least squares: a wing or a ridge in the sample must not tilt the plane
        Ak = A[keep]
        coef = np.linalg.solve(Ak.T @ Ak + 1e-9 * np.eye(3), Ak.T @ x[keep])
        r = x - A @ coef
        rk = r[keep]
        sigma = 1.4826 * _median(np.abs(rk - _median(rk))) + 1e-6
        nk = np.abs(r) <= 3.0 * max(sigma, 0.5 * floor)
        if nk.sum() < 6 or (nk == keep).all():
            break
        keep = nk
    n_r = len(r)
    part = np.partition(r, (int(0.1 * (n_r - 1)), int(np.ceil(0.9 * (n_r - 1)))))
    spread = float(part[int(np.ceil(0.9 * (n_r - 1)))] - part[int(0.1 * (n_r - 1))]) / 2.5631
    model = coef[0] + coef[1] * xx + coef[2] * yy
    fg = ((np.abs(win - model) > k * max(sigma, floor)) & inside).astype(np.uint8)
    fgb = fg.view(bool)
    n = 2 * R + 1
    # isolation on the 8-connected foreground (an aircraft 2 px above a ridge is apart from it) ...
    _, lab, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    c = int(lab[R - 1:R + 2, R - 1:R + 2].max())
    if c == 0:      # nothing at the candidate leaves the sky model: no blob to call isolated
        return spread, False, None, fgb
    l, t, w, h = (int(stats[c, j]) for j in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    if not (l > 0 and t > 0 and l + w < n and t + h < n):
        return spread, False, lab == c, fgb
    # ... the blob across 1 px gaps (a thin wing breaks up at the threshold), within the window
    _, lab2 = cv2.connectedComponents(cv2.dilate(fg, np.ones((3, 3), np.uint8)), connectivity=8)
    blob = fgb & (lab2 == lab2[lab == c][0])
    vs, us = np.nonzero(blob)
    if us.min() == 0 or vs.min() == 0 or us.max() == n - 1 or vs.max() == n - 1:
        blob = lab == c          # the bridged blob reaches the border: keep the component itself
    return spread, True, blob, fgb


@nb.njit(cache=True, nogil=True)
def _median_sorted(a):
    """Median of a sorted 1-D array (the values ``_median`` takes from its partition)."""
    n = len(a)
    if n % 2:
        return a[n // 2]
    return 0.5 * (a[n // 2 - 1] + a[n // 2])


@nb.njit(cache=True, nogil=True)
def _sky_fit(win, use, inside, k, floor, fg):
    """Compiled core of :func:`_blob_against_sky`: the trimmed least-squares plane over the pixels ``use`` of
    the (n, n) float32 window ``win`` (x, y from the centre), the spread of its residual and the foreground
    mask written into ``fg`` ((n, n) uint8). The same operations as the NumPy reference; the normal equations
    are summed in pixel order (BLAS' blocked order in the reference), so sigma and the plane may differ from
    it in the last bits. Returns (spread, sigma)."""
    n = win.shape[0]
    R = n // 2
    m = 0
    for v in range(n):
        for u in range(n):
            if use[v, u]:
                m += 1
    x = np.empty(m)
    X = np.empty(m)
    Y = np.empty(m)
    i = 0
    for v in range(n):
        for u in range(n):
            if use[v, u]:
                x[i] = win[v, u]
                X[i] = u - R
                Y[i] = v - R
                i += 1
    keep = np.ones(m, np.bool_)
    nk = np.empty(m, np.bool_)
    r = np.empty(m)
    N = np.empty((3, 3))
    b = np.empty(3)
    c0 = c1 = c2 = 0.0
    sigma = 0.0
    for _ in range(3):
        s0 = sx = sy = sxx = sxy = syy = b0 = b1 = b2 = 0.0
        nkeep = 0
        for i in range(m):
            if keep[i]:
                xi, yi, zi = X[i], Y[i], x[i]
                s0 += 1.0
                sx += xi
                sy += yi
                sxx += xi * xi
                sxy += xi * yi
                syy += yi * yi
                b0 += zi
                b1 += xi * zi
                b2 += yi * zi
                nkeep += 1
        N[0, 0], N[0, 1], N[0, 2] = s0 + 1e-9, sx, sy
        N[1, 0], N[1, 1], N[1, 2] = sx, sxx + 1e-9, sxy
        N[2, 0], N[2, 1], N[2, 2] = sy, sxy, syy + 1e-9
        b[0], b[1], b[2] = b0, b1, b2
        coef = np.linalg.solve(N, b)
        c0, c1, c2 = coef[0], coef[1], coef[2]
        rk = np.empty(nkeep)
        j = 0
        for i in range(m):
            r[i] = x[i] - (c0 + c1 * X[i] + c2 * Y[i])
            if keep[i]:
                rk[j] = r[i]
                j += 1
        rk.sort()
        med = _median_sorted(rk)
        for i in range(nkeep):
            rk[i] = abs(rk[i] - med)
        rk.sort()
        sigma = 1.4826 * _median_sorted(rk) + 1e-6
        thr = 3.0 * max(sigma, 0.5 * floor)
        cnt = 0
        same = True
        for i in range(m):
            nk[i] = abs(r[i]) <= thr
            cnt += nk[i]
            if nk[i] != keep[i]:
                same = False
        if cnt < 6 or same:
            break
        keep[:] = nk
    rs = np.sort(r)
    lo = int(0.1 * (m - 1))
    hi = int(np.ceil(0.9 * (m - 1)))
    spread = (rs[hi] - rs[lo]) / 2.5631
    thr = k * max(sigma, floor)
    for v in range(n):
        for u in range(n):
            model = c0 + c1 * (u - R) + c2 * (v - R)
            fg[v, u] = 1 if (inside[v, u] and abs(win[v, u] - model) > thr) else 0
    return spread, sigma


def _blob_against_sky(win, inside, use, k, floor):
    """One pass of the isolation test on a (2R+1, 2R+1) float32 window (:func:`_blob_against_sky_reference`,
    the plane fit compiled: :func:`_sky_fit`); ``inside`` and ``use`` (2R+1, 2R+1) bool masks.

    Returns
    -------
    (spread, isolated, blob, foreground), as :func:`_blob_against_sky_reference`.
    """
    import cv2

    n = win.shape[0]
    R = n // 2
    fg = np.empty((n, n), np.uint8)
    spread, _ = _sky_fit(win, use, inside, float(k), float(floor), fg)
    fgb = fg.view(bool)
    _, lab, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    c = int(lab[R - 1:R + 2, R - 1:R + 2].max())
    if c == 0:
        return spread, False, None, fgb
    l, t, w, h = (int(stats[c, j]) for j in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    if not (l > 0 and t > 0 and l + w < n and t + h < n):
        return spread, False, lab == c, fgb
    comp = lab == c
    _, lab2 = cv2.connectedComponents(cv2.dilate(fg, np.ones((3, 3), np.uint8)), connectivity=8)
    blob = fgb & (lab2 == lab2[R - 1 + np.argmax(comp[R - 1:R + 2, R - 1:R + 2]) // 3,
                               R - 1 + np.argmax(comp[R - 1:R + 2, R - 1:R + 2]) % 3])
    vs, us = np.nonzero(blob)
    if us.min() == 0 or vs.min() == 0 or us.max() == n - 1 or vs.max() == n - 1:
        blob = comp
    return spread, True, blob, fgb


def _sky_normal(line) -> np.ndarray:
    """(2,) unit normal of the horizon line ``(a, b, c)`` (pixel coordinates), or straight up (0, -1) without one."""
    if line is not None and np.all(np.isfinite(line)) and np.hypot(line[0], line[1]) > 0:
        return np.asarray(line[:2], float) / np.hypot(line[0], line[1])
    return np.array([0.0, -1.0])


def _blob_box_px(blob: np.ndarray, ui: int, vi: int, Rw: int, shape) -> tuple:
    """Axis-aligned bounding box ``(left, top, width, height)`` in frame pixels (pixel edges: a pixel centred
    at integer ``u`` spans ``u - 0.5 .. u + 0.5``) of a blob mask cut from the window of half-size ``Rw``
    centred on pixel ``(ui, vi)``; clipped to the frame of ``shape`` (H, W) (the window is edge-padded there)."""
    vs, us = np.nonzero(blob)
    H, W = shape
    c0, c1 = max(ui - Rw + int(us.min()), 0), min(ui - Rw + int(us.max()), W - 1)
    r0, r1 = max(vi - Rw + int(vs.min()), 0), min(vi - Rw + int(vs.max()), H - 1)
    return (c0 - 0.5, r0 - 0.5, float(c1 - c0 + 1), float(r1 - r0 + 1))


def _blob_span_px(blob: np.ndarray) -> float:
    """Extent in px of a blob mask ((h, w) bool ndarray) along its major axis, end pixels included."""
    vs, us = np.nonzero(blob)
    pts = np.c_[us, vs].astype(float)
    if len(pts) == 1:
        return 1.0
    _evals, evecs = np.linalg.eigh(np.cov(pts.T))
    proj = pts @ evecs[:, -1]
    return float(proj.max() - proj.min()) + 1.0


@functools.lru_cache(maxsize=16)
def _window_grid(R: int):
    """(yy, xx, hypot(yy, xx)) of a (2R+1, 2R+1) window, float64, offsets from its centre (read-only; the same
    values as ``np.mgrid`` and ``np.hypot`` each frame, computed once)."""
    yy, xx = np.mgrid[-R:R + 1, -R:R + 1].astype(float)
    rr = np.hypot(yy, xx)
    for a in (yy, xx, rr):
        a.flags.writeable = False
    return yy, xx, rr


class ConfirmedDetector(Detector):
    """A registry detector whose candidates are rescored by M-of-N persistence (:mod:`.confirm`)."""

    def __init__(self, options: ConfirmOptions | None = None):
        from .registry import make_detector

        self.options = options or ConfirmOptions()
        if not isinstance(self.options, ConfirmOptions):
            raise TypeError(f"options: expected ConfirmOptions, got {type(self.options).__name__}")
        from .registry import METHODS

        base_fields = {f.name for f in dataclasses.fields(METHODS[self.options.base][1])}
        kw = {"skyline_px": int(self.options.skyline_px)} if "skyline_px" in base_fields else {}
        self.base = make_detector(self.options.base, **kw)
        self.name = f"{self.base.name}_confirmed"
        d = self.options.declare_score
        self._declare = float(d if d is not None else getattr(self.base.options, "declare_score", 0.0))
        self.reset()

    def reset(self):
        self.base.reset()
        self._hist = deque(maxlen=max(0, self.options.window_frames - 1))  # (uv (M, 2), scores (M,), R)

    def _detect(self, gray, ctx):  # pragma: no cover - detect() is overridden
        raise NotImplementedError

    def _history_in_current(self, ctx):
        """The history's candidates mapped into the current frame: list over j = 1.. of (P (Q, 2), s (Q,))."""
        R_now = None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float)
        K = None if ctx.K is None else np.asarray(ctx.K, float)
        K_inv = None if K is None else np.linalg.inv(K)
        out = []
        for uv_old, s_old, R_old in reversed(self._hist):
            p = uv_old
            if len(uv_old) and K is not None and R_now is not None and R_old is not None:
                Hm = K @ (R_now @ R_old.T) @ K_inv          # rotation_homography, K inverted once a frame
                q = np.c_[uv_old, np.ones(len(uv_old))] @ Hm.T
                p = q[:, :2] / q[:, 2:3]
            out.append((p, s_old))
        return out

    def support(self, uv: np.ndarray, scores: np.ndarray, ctx: FrameContext, size_px=None,
                span_px=None) -> np.ndarray:
        """(M, N) per-frame support of the current candidates: column 0 their own scores, column j the
        best score j frames back within the gate (0: none), under the best motion hypothesis.

        Parameters
        ----------
        uv : (M, 2) ndarray
        scores : (M,) ndarray
        ctx : FrameContext
        size_px : (M,) ndarray or None
            Sizes of the current candidates (the gate widens with them: a near aircraft moves faster).
        span_px : (M,) ndarray or None
            Span estimates (NaN: unknown, then ``size_px``): the acquisition gate of the constant-velocity
            hypotheses scales with them.

        Notes
        -----
        Hypotheses per candidate: velocity 0 (the stationary gate), and with ``acquire_span_factor`` one
        velocity ``(p - q) / j`` per earlier candidate ``q`` (j frames back, derotated, score > 0) within
        ``gate_px + j (gate_px_per_frame + acquire_span_factor * span)``. A hypothesis' support in frame j
        is the best score within ``gate_px + j (gate_px_per_frame + gate_size_factor * size)`` of
        ``p - j v``; the hypothesis whose ``min_hits``-th largest support is largest is returned (the
        stationary one on ties).
        """
        o = self.options
        M = len(uv)
        size = np.zeros(M) if size_px is None else np.asarray(size_px, float)
        span = size.copy() if span_px is None else np.where(np.isfinite(span_px), span_px, size)
        S = np.zeros((M, o.window_frames))
        S[:, 0] = scores
        hist = self._history_in_current(ctx)
        if M == 0 or not any(len(p) for p, _ in hist):
            return S
        k = o.min_hits
        # hypotheses, all candidates at once: (owner, velocity); the stationary one first for every owner
        owner, V = [np.arange(M)], [np.zeros((M, 2))]
        if o.acquire_span_factor is not None:
            for j, (p, s_old) in enumerate(hist, start=1):
                if len(p) == 0:
                    continue
                d = uv[:, None, :] - p[None, :, :]                          # (M, Q, 2)
                acq = o.gate_px + j * (o.gate_px_per_frame + o.acquire_span_factor * span)   # (M,)
                ii, qq = np.nonzero(((d * d).sum(-1) <= (acq * acq)[:, None]) & (s_old > 0)[None, :])
                owner.append(ii)
                V.append(d[ii, qq] / j)
        owner, V = np.concatenate(owner), np.concatenate(V)
        Sh = np.zeros((len(owner), o.window_frames))
        Sh[:, 0] = scores[owner]
        for j, (p, s_old) in enumerate(hist, start=1):
            if len(p) == 0:
                continue
            g = o.gate_px + j * (o.gate_px_per_frame + o.gate_size_factor * size[owner])    # (n_h,)
            pred = uv[owner] - j * V                                        # (n_h, 2)
            d2 = ((pred[:, None, :] - p[None, :, :]) ** 2).sum(-1)          # (n_h, Q)
            Sh[:, j] = np.where(d2 <= (g * g)[:, None], s_old[None, :], 0.0).max(axis=1)
        kth = -np.sort(-Sh, axis=1)[:, k - 1]
        # per owner the hypothesis with the largest kth support; the stationary one (first) on ties
        order = np.lexsort((np.arange(len(owner)), -kth, owner))
        first = np.r_[True, owner[order][1:] != owner[order][:-1]]
        best = order[first]
        S[owner[best]] = Sh[best]
        return S

    def isolation(self, gray: np.ndarray, uv: np.ndarray, line=None):
        """The sky-side background model and the isolation test (module docstring) of each candidate.

        Parameters
        ----------
        gray : (H, W) float ndarray
        uv : (M, 2) ndarray
        line : (3,) ndarray or None
            Horizon line (:func:`.base.horizon_line`): its normal gives the sky side; None: image up.

        Returns
        -------
        spread_sky : (M,) ndarray
            Spread ``(q90 - q10) / 2.5631`` of the sky side of the annulus after removing a fitted plane.
        isolated : (M,) bool ndarray
            The candidate's foreground blob stays inside the window (False where there is none at it:
            then the whole annulus decides, as without the test).
        span_px : (M,) ndarray
            Extent of that blob along its major axis, px (NaN: no blob at the candidate, or not isolated).
        box_px : (M, 4) ndarray
            That blob's axis-aligned bounding box ``(left, top, width, height)`` in frame pixels, pixel edges
            (NaN where the span is NaN): the candidate's box for AOT's matching.

        Notes
        -----
        :meth:`isolation_reference` with the plane fit compiled (:func:`_sky_fit`) and the windows taken
        from the frame by clipped indices (the values of the edge-padded frame, without padding it).
        """
        import cv2

        o = self.options
        r0, r1 = o.ring_px
        R = int(o.isolation_px)
        n = _sky_normal(line)
        g32 = np.ascontiguousarray(gray, np.float32)
        H, W = gray.shape
        radii = sorted({min(R, max(int(np.ceil(r1)) + 2, 16)), R})
        geo = {}
        for Rw in radii:
            yy, xx, rr = _window_grid(Rw)
            geo[Rw] = (np.arange(-Rw, Rw + 1), (rr >= r0) & (rr <= r1) & (xx * n[0] + yy * n[1] > 0))
        M = len(uv)
        spread, iso, span = np.empty(M), np.zeros(M, bool), np.full(M, np.nan)
        box = np.full((M, 4), np.nan)
        grow = np.ones((5, 5), np.uint8)
        for i, (u, v) in enumerate(uv):
            ui, vi = min(max(int(round(u)), 0), W - 1), min(max(int(round(v)), 0), H - 1)  # noqa: RUF046 (np.clip's values)
            for Rw in radii:
                off, side = geo[Rw]
                if Rw <= vi < H - Rw and Rw <= ui < W - Rw:       # inside the frame: a view
                    win = g32[vi - Rw:vi + Rw + 1, ui - Rw:ui + Rw + 1]
                    inside = np.ones(side.shape, bool)
                    use = side
                else:                                               # at the border: the edge-padded values
                    rows, cols = vi + off, ui + off
                    win = g32[np.clip(rows, 0, H - 1)[:, None], np.clip(cols, 0, W - 1)[None, :]]
                    inside = ((rows >= 0) & (rows < H))[:, None] & ((cols >= 0) & (cols < W))[None, :]
                    use = side & inside
                    if np.count_nonzero(use) < 12:
                        use = side
                spread[i], iso[i], blob, fg = _blob_against_sky(win, inside, use, o.isolation_k, o.isolation_floor)
                if iso[i] or blob is None or np.count_nonzero(blob) >= 0.25 * blob.size:
                    break
            if iso[i] and blob is not None:
                # again without the foreground (grown by 2 px): a near aircraft's wing reaches into the
                # annulus and is not the background; kept only if the blob stays isolated
                rest = use & ~cv2.dilate(fg.view(np.uint8), grow).view(bool)
                nr = np.count_nonzero(rest)
                if nr >= max(12, np.count_nonzero(use) // 4) and nr != np.count_nonzero(use):
                    again = _blob_against_sky(win, inside, rest, o.isolation_k, o.isolation_floor)
                    if again[1] and again[2] is not None:
                        spread[i], blob = again[0], again[2]
            if iso[i] and blob is not None:
                span[i] = _blob_span_px(blob)
                box[i] = _blob_box_px(blob, ui, vi, Rw, (H, W))
        return spread, iso, span, box

    def isolation_reference(self, gray: np.ndarray, uv: np.ndarray, line=None):
        """The NumPy reference of :meth:`isolation` (the implementation before the compiled fit and the
        unpadded windows; same parameters and returns; the tests compare the two)."""
        import cv2

        o = self.options
        r0, r1 = o.ring_px
        R = int(o.isolation_px)
        n = _sky_normal(line)
        pad = np.pad(np.asarray(gray, np.float32), R, mode="edge")
        H, W = gray.shape
        inframe = np.pad(np.ones((H, W), bool), R, mode="constant", constant_values=False)
        # a small window first (most candidates are settled there); the full one only for a thin blob
        # that reaches the small window's border (a near aircraft's wing), not for one that fills it (a ridge)
        radii = sorted({min(R, max(int(np.ceil(r1)) + 2, 16)), R})
        geo = {}
        for Rw in radii:
            yy, xx = np.mgrid[-Rw:Rw + 1, -Rw:Rw + 1].astype(float)
            rr = np.hypot(yy, xx)
            geo[Rw] = (xx, yy, (rr >= r0) & (rr <= r1) & (xx * n[0] + yy * n[1] > 0))
        M = len(uv)
        spread, iso, span = np.empty(M), np.zeros(M, bool), np.full(M, np.nan)
        box = np.full((M, 4), np.nan)
        grow = np.ones((5, 5), np.uint8)
        for i, (u, v) in enumerate(uv):
            ui, vi = int(np.clip(round(u), 0, W - 1)), int(np.clip(round(v), 0, H - 1))
            for Rw in radii:
                xx, yy, side = geo[Rw]
                sl = (slice(vi + R - Rw, vi + R + Rw + 1), slice(ui + R - Rw, ui + R + Rw + 1))
                win, inside = pad[sl], inframe[sl]
                use = side & inside
                if use.sum() < 12:
                    use = side
                spread[i], iso[i], blob, fg = _blob_against_sky_reference(win, inside, use, xx, yy, o.isolation_k,
                                                                o.isolation_floor)
                if iso[i] or blob is None or blob.sum() >= 0.25 * blob.size:
                    break
            if iso[i] and blob is not None:
                # again without the foreground (grown by 2 px): a near aircraft's wing reaches into the
                # annulus and is not the background; kept only if the blob stays isolated
                rest = use & ~cv2.dilate(fg.view(np.uint8), grow).view(bool)
                if rest.sum() >= max(12, use.sum() // 4) and not (rest == use).all():
                    again = _blob_against_sky_reference(win, inside, rest, xx, yy, o.isolation_k, o.isolation_floor)
                    if again[1] and again[2] is not None:
                        spread[i], blob = again[0], again[2]
            if iso[i] and blob is not None:
                span[i] = _blob_span_px(blob)
                box[i] = _blob_box_px(blob, ui, vi, Rw, (H, W))
        return spread, iso, span, box

    def ring_spread(self, gray: np.ndarray, uv: np.ndarray, size_px=None) -> np.ndarray:
        """(M,) spread of the grey in the annulus ``ring_px`` around each position of ``uv`` ((M, 2) ndarray):
        ``(q90 - q10) / 2.5631`` (a Gaussian's sigma; the 10 % tails, so that a skyline crossing a tenth
        of the annulus counts, where a MAD would not see it), grey levels; the frame reflected at its
        border."""
        o = self.options
        r0, r1 = o.ring_px
        # the annulus clears the candidate's own extent (a near aircraft's wings are not clutter)
        shift = (np.zeros(len(uv)) if size_px is None
                 else np.clip(o.ring_size_factor * np.asarray(size_px, float) - r0, 0.0, 30.0 - r1))
        R = int(np.ceil(r1 + (shift.max() if len(shift) else 0.0)))
        rr = _window_grid(R)[2]
        H, W = gray.shape
        out = np.empty(len(uv))
        if len(uv) and np.all(shift == shift[0]) and R < min(H, W):
            # one annulus for all: gathered at once, the quantiles in one call (the same values as per candidate);
            # the reflected border by reflected indices (np.pad's "reflect" values, without padding the frame)
            dy, dx = np.nonzero((rr >= r0 + shift[0]) & (rr <= r1 + shift[0]))
            ui = np.clip(np.round(uv[:, 0]), 0, W - 1).astype(np.intp)
            vi = np.clip(np.round(uv[:, 1]), 0, H - 1).astype(np.intp)
            rows = np.abs(vi[:, None] + (dy - R)[None, :])
            cols = np.abs(ui[:, None] + (dx - R)[None, :])
            rows = np.where(rows > H - 1, 2 * (H - 1) - rows, rows)
            cols = np.where(cols > W - 1, 2 * (W - 1) - cols, cols)
            x = np.asarray(gray)[rows, cols]
            q10, q90 = np.quantile(x, (0.1, 0.9), axis=1)
            return (q90 - q10).astype(float) / 2.5631
        pad = np.pad(gray, R, mode="reflect")
        for i, (u, v) in enumerate(uv):
            ui, vi = int(np.clip(round(u), 0, W - 1)), int(np.clip(round(v), 0, H - 1))
            ring = (rr >= r0 + shift[i]) & (rr <= r1 + shift[i])
            x = pad[vi:vi + 2 * R + 1, ui:ui + 2 * R + 1][ring]
            q10, q90 = np.quantile(x, (0.1, 0.9))
            out[i] = float(q90 - q10) / 2.5631
        return out

    def detect(self, image, context: FrameContext | None = None) -> FrameDetections:
        """:meth:`Detector.detect` of the base, the clear-sky check (and isolation test) of the candidates
        above or on the horizon line, then every candidate rescored by its M-of-N support; candidates of
        the sky side carry their span estimate (``span_px``)."""
        import time

        from .base import as_gray, horizon_line

        ctx = context or FrameContext()
        res = self.base.detect(image, ctx)
        t0 = time.perf_counter()
        c = res.candidates
        uv = np.array([[x.u, x.v] for x in c], float).reshape(-1, 2)
        s = np.array([x.score for x in c], float)
        size = np.array([x.size_px for x in c], float)
        span = np.full(len(c), np.nan)
        box = np.full((len(c), 4), np.nan)
        o = self.options
        # above the horizon line and on it (the skyline is there)
        sky = np.array([x.above_horizon >= 0 for x in c], bool)
        if o.ring_mad_max is not None and sky.any():
            gray = getattr(self.base, "_last_gray", None)      # the base's grey of this frame (as_gray's)
            if gray is None:
                gray = as_gray(image)
            spread = self.ring_spread(gray, uv[sky], size[sky])
            if o.isolation:
                line = None
                if ctx.K is not None and ctx.R_cam_from_world is not None:
                    line = horizon_line(ctx.K, ctx.R_cam_from_world)
                spread_sky, iso, span_sky, box_sky = self.isolation(gray, uv[sky], line)
                spread = np.where(iso, spread_sky, spread)
                span[sky] = span_sky
                box[sky] = box_sky
            s[sky] *= np.minimum(1.0, (o.ring_mad_max / np.maximum(spread, 1e-6)) ** 2)
        S = self.support(uv, s, ctx, size, span)
        k = self.options.min_hits
        # never above the candidate's own score: the history confirms it, it does not replace it
        conf = np.minimum(S[:, 0], -np.sort(-S, axis=1)[:, k - 1]) if len(c) else np.zeros(0)
        self._hist.append((uv, s, None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float)))
        # the fields set directly (what dataclasses.replace gives for the plain Candidate, without its overhead)
        cands = [Candidate(x.u, x.v, x.size_px, float(v), x.above_horizon, bool(v >= self._declare), float(b),
                           tuple(map(float, bx)))
                 if type(x) is Candidate else
                 dataclasses.replace(x, score=float(v), detected=bool(v >= self._declare), span_px=float(b),
                                     box_px=tuple(map(float, bx)))
                 for x, v, b, bx in zip(c, conf, span, box)]
        cands.sort(key=lambda x: -x.score)
        return FrameDetections(res.frame, res.ok, res.reason, tuple(cands), res.seconds + time.perf_counter() - t0)
