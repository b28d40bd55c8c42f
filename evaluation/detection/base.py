"""The detection interface: frames in, candidates out (issue 13).

Every detector is a :class:`Detector`: it is fed the frames of one sequence in order (``detect`` keeps
whatever state the method needs: the previous frame, the track-before-detect filter bank) and returns a
:class:`FrameDetections` per frame: candidates with pixel position, size and score, and which of them the
detector *declares* at its operating point (``detected``: these count as detections or false alarms).
A frame the detector cannot process is a value with ``ok = False`` and a ``reason``, never an exception.

Optional per-frame context (:class:`FrameContext`): the camera and its attitude ``R_cam_from_world``
(ground truth from the dataset, or estimated: see :mod:`.egomotion`). With an attitude every candidate
gets ``above_horizon`` (1 above, -1 below, 0 on the horizon line; AOT's ``is_above_horizon``) and
detectors that compensate ego-motion use the rotation between frames.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["Candidate", "Detector", "FrameContext", "FrameDetections", "as_gray", "horizon_line",
           "horizon_side", "local_maxima", "rotation_homography"]


@dataclass(frozen=True)
class Candidate:
    """One candidate.

    Attributes
    ----------
    u, v : float
        Pixel position (SPEC §2: integer values are pixel centres).
    size_px : float
        Apparent size: the larger side of the candidate's blob, px.
    score : float
        The detector's confidence (larger = more likely a target); comparable within one method only.
    above_horizon : int
        1 above, -1 below, 0 on/near the horizon line or unknown attitude.
    detected : bool
        Declared at the detector's operating point.
    span_px : float
        Estimated wingtip span (extent of the candidate's blob along its major axis), px; NaN where the
        detector does not estimate it (``size_px`` is the filter's core, often far smaller).
    box_px : (float, float, float, float)
        The candidate's blob as an axis-aligned box ``(left, top, width, height)``, frame pixels with pixel
        edges (a pixel centred at integer ``u`` spans ``u - 0.5 .. u + 0.5``; the truth's box is given the same
        way); NaN where the detector has no blob (then the metric builds a box from ``size_px`` and ``span_px``).
    """

    u: float
    v: float
    size_px: float
    score: float
    above_horizon: int = 0
    detected: bool = False
    span_px: float = float("nan")
    box_px: tuple = (float("nan"),) * 4


@dataclass(frozen=True)
class FrameDetections:
    """A detector's output for one frame.

    Attributes
    ----------
    frame : int
    ok : bool
    reason : str
        ``"ok"`` or why the frame could not be processed (e.g. ``"warming_up"`` for an inter-frame method
        on the first frame, which still returns ok=True with its single-frame candidates).
    candidates : tuple of Candidate
        Sorted by decreasing score.
    seconds : float
        Processing time of the frame.
    """

    frame: int
    ok: bool
    reason: str
    candidates: tuple = field(default_factory=tuple)
    seconds: float = 0.0

    @property
    def declared(self) -> tuple:
        return tuple(c for c in self.candidates if c.detected)

    def uv(self) -> np.ndarray:
        """(N, 2) ndarray of the candidates' positions."""
        return np.array([[c.u, c.v] for c in self.candidates], float).reshape(-1, 2)


@dataclass(frozen=True)
class FrameContext:
    """What a detector may know about a frame besides its pixels.

    Attributes
    ----------
    frame : int
    t_s : float
    K : (3, 3) ndarray or None
    R_cam_from_world : (3, 3) ndarray or None
        Camera attitude (world = local NED).
    t_cam_from_world : (3,) ndarray or None
        Translation of ``cam_from_world`` (``x_cam = R x_world + t``), m; known from the ground truth only.
        Detectors that stabilise the ground plane (:mod:`.stabilised`) need it; without it they fall back
        to the rotation alone.
    """

    frame: int = 0
    t_s: float = 0.0
    K: np.ndarray | None = None
    R_cam_from_world: np.ndarray | None = None
    t_cam_from_world: np.ndarray | None = None


def as_gray(image) -> np.ndarray:
    """(H, W) float32 grey in 0-255 from a grey or RGB frame (uint8, uint16 or float in [0, 1]).

    Raises
    ------
    ValueError
        Wrong shape or dtype, naming ``image``.
    """
    return _gray_pair(image)[0]


def _gray_pair(image) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`as_gray`, and the uint8 grey it was converted from (None unless the frame is uint8)."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = a[..., :3]
    elif a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim not in (2, 3) or a.shape[0] < 16 or a.shape[1] < 16:
        raise ValueError(f"image: expected (H, W) or (H, W, 3) with H, W >= 16, got shape {np.shape(image)}")
    if a.dtype == np.uint8:
        g = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY) if a.ndim == 3 else a
        return g.astype(np.float32), g
    if a.dtype == np.uint16:
        a = a.astype(np.float32) / 257.0
    elif np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.float32)
        if np.nanmax(a) <= 1.0:
            a = a * 255.0
    else:
        raise ValueError(f"image: dtype {a.dtype} is not allowed; expected uint8, uint16 or float")
    return (cv2.cvtColor(a, cv2.COLOR_RGB2GRAY) if a.ndim == 3 else a), None


def horizon_line(K, R_cam_from_world) -> np.ndarray:
    """The horizon (level plane at infinity) as a line ``a u + b v + c = 0``, scaled so ``(a, b)`` has norm 1.

    The sign is such that ``a u + b v + c > 0`` above the horizon (rays pointing up, NED ``d < 0``).

    Returns
    -------
    (3,) ndarray, or NaN when the camera looks straight up or down (no horizon line).
    """
    K = np.asarray(K, float)
    R_wc = np.asarray(R_cam_from_world, float).T
    # ray_world = R_wc K^-1 [u, v, 1]; its down component is row 2 of R_wc K^-1; up = -down
    line = -(R_wc[2] @ np.linalg.inv(K))
    n = np.hypot(line[0], line[1])
    if n < 1e-12:
        return np.full(3, np.nan)
    return line / n


def horizon_side(uv, line, margin_px) -> np.ndarray:
    """1 above / -1 below / 0 within ``margin_px`` of the horizon (or unknown line), per point.

    Parameters
    ----------
    uv : (N, 2) ndarray
    line : (3,) ndarray from :func:`horizon_line`
    margin_px : float or (N,) ndarray
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    if line is None or not np.all(np.isfinite(line)):
        return np.zeros(len(uv), int)
    d = uv @ line[:2] + line[2]
    out = np.where(d > margin_px, 1, np.where(d < -np.asarray(margin_px), -1, 0))
    return out.astype(int)


def rotation_homography(K, R_cam2_from_cam1) -> np.ndarray:
    """(3, 3) infinite homography ``K R K^-1`` mapping frame-1 pixels to frame-2 pixels (pure rotation)."""
    K = np.asarray(K, float)
    return K @ np.asarray(R_cam2_from_cam1, float) @ np.linalg.inv(K)


def local_maxima(score: np.ndarray, threshold: float, *, radius_px: int = 3, max_count: int = 50):
    """Pixels that are the maximum of their (2r+1)^2 neighbourhood and above ``threshold``.

    Returns
    -------
    vs, us : (M,) int ndarrays, sorted by decreasing score, at most ``max_count``.
    """
    k = np.ones((2 * radius_px + 1, 2 * radius_px + 1), np.uint8)
    peak = (score >= cv2.dilate(score, k)) & (score > threshold)
    vs, us = np.nonzero(peak)
    if len(vs) == 0:
        return vs, us
    s = score[vs, us]
    order = np.argsort(-s, kind="stable")[:max_count]
    return vs[order], us[order]


class Detector(abc.ABC):
    """Base class: a detector fed the frames of one sequence in order.

    Subclasses set ``name`` and implement :meth:`_detect` (one grey frame, its context) returning
    ``(reason, candidates)``; the base validates input, times the call, sorts the candidates and adds
    ``above_horizon`` from the attitude.
    """

    name: str = "detector"

    def reset(self) -> None:
        """Forget the sequence (call between sequences)."""

    @abc.abstractmethod
    def _detect(self, gray: np.ndarray, ctx: FrameContext) -> tuple[str, list[Candidate]]:
        ...

    def detect(self, image, context: FrameContext | None = None) -> FrameDetections:
        """Detect in the next frame of the sequence.

        Parameters
        ----------
        image : (H, W) or (H, W, 3) ndarray
        context : FrameContext or None

        Returns
        -------
        FrameDetections
        """
        import time

        ctx = context or FrameContext()
        if not isinstance(ctx, FrameContext):
            raise TypeError(f"context: expected FrameContext, got {type(ctx).__name__}")
        t0 = time.perf_counter()
        # the uint8 grey (when the frame is uint8) rides along for the frame: integer box sums and
        # morphology use it instead of converting the float grey back
        gray, self._gray_u8 = _gray_pair(image)
        self._last_gray = gray          # a wrapping stage (.confirm) reuses it instead of converting again
        try:
            reason, cands = self._detect(gray, ctx)
        except np.linalg.LinAlgError as exc:  # degenerate attitude input: a value, not a crash
            return FrameDetections(ctx.frame, False, f"degenerate_geometry: {exc}", (),
                                   time.perf_counter() - t0)
        finally:
            self._gray_u8 = None
        cands = sorted(cands, key=lambda c: -c.score)
        if ctx.K is not None and ctx.R_cam_from_world is not None and cands:
            line = horizon_line(ctx.K, ctx.R_cam_from_world)
            uv = np.array([[c.u, c.v] for c in cands])
            side = horizon_side(uv, line, np.array([0.5 * c.size_px + 1.0 for c in cands]))
            cands = [Candidate(c.u, c.v, c.size_px, c.score, int(s), c.detected, c.span_px, c.box_px)
                     for c, s in zip(cands, side)]
        ok = reason in ("ok", "warming_up")
        return FrameDetections(ctx.frame, ok, reason, tuple(cands), time.perf_counter() - t0)

    def detect_sequence(self, images, contexts=None) -> list[FrameDetections]:
        """:meth:`reset`, then :meth:`detect` on every frame in order."""
        self.reset()
        images = list(images)
        contexts = [None] * len(images) if contexts is None else list(contexts)
        if len(contexts) != len(images):
            raise ValueError(f"contexts: {len(contexts)} given for {len(images)} images")
        return [self.detect(im, c) for im, c in zip(images, contexts)]


def blob_size(mask_roi: np.ndarray) -> float:
    """Larger side of the bounding box of a boolean ROI mask, px (0 when empty)."""
    vs, us = np.nonzero(mask_roi)
    if len(vs) == 0:
        return 0.0
    return float(max(us.max() - us.min() + 1, vs.max() - vs.min() + 1))


def residual_sizes(gray: np.ndarray, vs, us, *, background_px: int = 15, half: int = 16,
                   integer_valued: bool = False) -> np.ndarray:
    """Apparent size of the blob at each peak from the grey residual against a local box background.

    In a window of ``2 half + 1`` px around each peak the residual ``|gray - box(gray)|`` is taken at half
    its value at (or next to) the peak; the blob is the connected pixels above that level; its size is
    the larger side of their bounding box, px.

    Parameters
    ----------
    gray : (H, W) float32 ndarray
    vs, us : (M,) int ndarrays
    integer_valued : bool
        ``gray`` holds integers (a uint8 frame's grey): one compiled pass gives the same sizes
        (:func:`.kernels.residual_sizes_integer`).

    Returns
    -------
    (M,) ndarray
    """
    if integer_valued:
        from .kernels import residual_sizes_integer

        return residual_sizes_integer(gray, vs, us, background_px=background_px, half=half)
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
