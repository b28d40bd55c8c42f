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
multiplied by ``min(1, (ring_mad_max / spread)^2)``. Known costs (measured, evaluation/detection/README.md):
an intruder seen just in front of the skyline is penalised too, and a near aircraft that moves faster
than the gate (the tiny encounter fixture: 38-52 px of span, 20-30 px a frame at 2 Hz, at the top of a
480x270 frame) is not confirmed.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from .base import Detector, FrameContext, FrameDetections, rotation_homography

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
        if self.ring_mad_max is not None and not self.ring_mad_max > 0:
            raise ValueError(f"ring_mad_max: {self.ring_mad_max!r} is not allowed; expected > 0 or None")


class ConfirmedDetector(Detector):
    """A registry detector whose candidates are rescored by M-of-N persistence (:mod:`.confirm`)."""

    def __init__(self, options: ConfirmOptions | None = None):
        from .registry import make_detector

        self.options = options or ConfirmOptions()
        if not isinstance(self.options, ConfirmOptions):
            raise TypeError(f"options: expected ConfirmOptions, got {type(self.options).__name__}")
        self.base = make_detector(self.options.base)
        self.name = f"{self.base.name}_confirmed"
        d = self.options.declare_score
        self._declare = float(d if d is not None else getattr(self.base.options, "declare_score", 0.0))
        self.reset()

    def reset(self):
        self.base.reset()
        self._hist = deque(maxlen=max(0, self.options.window_frames - 1))  # (uv (M, 2), scores (M,), R)

    def _detect(self, gray, ctx):  # pragma: no cover - detect() is overridden
        raise NotImplementedError

    def support(self, uv: np.ndarray, scores: np.ndarray, ctx: FrameContext, size_px=None) -> np.ndarray:
        """(M, N) per-frame support of the current candidates: column 0 their own scores, column j the
        best score j frames back within the gate (0: none).

        Parameters
        ----------
        uv : (M, 2) ndarray
        scores : (M,) ndarray
        ctx : FrameContext
        size_px : (M,) ndarray or None
            Sizes of the current candidates (the gate widens with them: a near aircraft moves faster).
        """
        o = self.options
        size = np.zeros(len(uv)) if size_px is None else np.asarray(size_px, float)
        S = np.zeros((len(uv), o.window_frames))
        S[:, 0] = scores
        R_now = None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float)
        for j, (uv_old, s_old, R_old) in enumerate(reversed(self._hist), start=1):
            if len(uv_old) == 0 or len(uv) == 0:
                continue
            p = uv_old
            if ctx.K is not None and R_now is not None and R_old is not None:
                Hm = rotation_homography(ctx.K, R_now @ R_old.T)
                q = np.c_[uv_old, np.ones(len(uv_old))] @ Hm.T
                p = q[:, :2] / q[:, 2:3]
            d2 = ((uv[:, None, :] - p[None, :, :]) ** 2).sum(-1)
            gate = o.gate_px + j * (o.gate_px_per_frame + o.gate_size_factor * size)  # (M,)
            S[:, j] = np.where(d2 <= (gate * gate)[:, None], s_old[None, :], 0.0).max(axis=1)
        return S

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
        yy, xx = np.mgrid[-R:R + 1, -R:R + 1]
        rr = np.hypot(yy, xx)
        pad = np.pad(gray, R, mode="reflect")
        H, W = gray.shape
        out = np.empty(len(uv))
        for i, (u, v) in enumerate(uv):
            ui, vi = int(np.clip(round(u), 0, W - 1)), int(np.clip(round(v), 0, H - 1))
            ring = (rr >= r0 + shift[i]) & (rr <= r1 + shift[i])
            x = pad[vi:vi + 2 * R + 1, ui:ui + 2 * R + 1][ring]
            q10, q90 = np.quantile(x, (0.1, 0.9))
            out[i] = float(q90 - q10) / 2.5631
        return out

    def detect(self, image, context: FrameContext | None = None) -> FrameDetections:
        """:meth:`Detector.detect` of the base, the clear-sky check of the candidates above the horizon,
        then every candidate rescored by its M-of-N support."""
        import time

        from .base import as_gray

        ctx = context or FrameContext()
        res = self.base.detect(image, ctx)
        t0 = time.perf_counter()
        c = res.candidates
        uv = np.array([[x.u, x.v] for x in c], float).reshape(-1, 2)
        s = np.array([x.score for x in c], float)
        o = self.options
        # above the horizon line and on it (the skyline is there)
        sky = np.array([x.above_horizon >= 0 for x in c], bool)
        if o.ring_mad_max is not None and sky.any():
            size = np.array([x.size_px for x in c], float)[sky]
            spread = self.ring_spread(as_gray(image), uv[sky], size)
            s[sky] *= np.minimum(1.0, (o.ring_mad_max / np.maximum(spread, 1e-6)) ** 2)
        S = self.support(uv, s, ctx, np.array([x.size_px for x in c], float))
        k = self.options.min_hits
        # never above the candidate's own score: the history confirms it, it does not replace it
        conf = np.minimum(S[:, 0], -np.sort(-S, axis=1)[:, k - 1]) if len(c) else np.zeros(0)
        self._hist.append((uv, s, None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float)))
        cands = [dataclasses.replace(x, score=float(v), detected=bool(v >= self._declare)) for x, v in zip(c, conf)]
        cands.sort(key=lambda x: -x.score)
        return FrameDetections(res.frame, res.ok, res.reason, tuple(cands), res.seconds + time.perf_counter() - t0)

