"""Baseline: today's full-frame candidate pass of the wingtip extractor, as a detector.

Same steps as :func:`evaluation.direction.wingtips.find_candidate` (area-downsample, subtract a box
background, divide by the local clutter, threshold, connected components), but every component is a
candidate (score = its peak residual-to-clutter ratio) and the detector declares the best one only, as
the extractor does. Single frame, no state.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .base import Candidate, Detector, FrameContext

__all__ = ["BaselineDetector", "BaselineOptions"]


@dataclass(frozen=True, kw_only=True)
class BaselineOptions:
    """Options (defaults = the wingtip extractor's :class:`~evaluation.direction.wingtips.ExtractOptions`).

    Parameters
    ----------
    downsample : int
    clutter_px : int
        Window of the clutter level, downsampled pixels.
    k_high : float
        Residual threshold, multiples of the noise level.
    min_contrast : float
        Threshold floor (grey levels, divided by sqrt(downsample)).
    k_candidate : float
        Minimum residual-to-clutter ratio of a candidate pixel.
    declare_score : float
        The best candidate is declared when its score reaches this (default: every best candidate, as
        the extractor takes it).
    max_candidates : int
    """

    downsample: int = 4
    clutter_px: int = 31
    k_high: float = 6.0
    min_contrast: float = 12.0
    k_candidate: float = 4.0
    declare_score: float = 0.0
    max_candidates: int = 20

    def __post_init__(self):
        for name in ("downsample", "clutter_px", "max_candidates"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}: {v!r} is not allowed; expected a positive integer")
        if self.k_high <= 0 or self.k_candidate <= 0:
            raise ValueError(f"k_high, k_candidate: {self.k_high!r}, {self.k_candidate!r}; expected > 0")


class BaselineDetector(Detector):
    """The extractor's candidate pass (full frame, one declared candidate)."""

    name = "baseline"

    def __init__(self, options: BaselineOptions | None = None):
        self.options = options or BaselineOptions()
        if not isinstance(self.options, BaselineOptions):
            raise TypeError(f"options: expected BaselineOptions, got {type(self.options).__name__}")

    def _detect(self, gray, ctx: FrameContext):
        o = self.options
        s = o.downsample
        H, W = gray.shape
        g8 = np.clip(gray, 0, 255).astype(np.uint8)
        small = cv2.resize(g8, (max(1, W // s), max(1, H // s)), interpolation=cv2.INTER_AREA)
        bg = cv2.blur(small, (9, 9))
        res = cv2.absdiff(small, bg).astype(np.float32)
        sigma = 1.4826 * float(np.median(res[::4, ::4])) + 0.5
        clutter = cv2.blur(res, (o.clutter_px, o.clutter_px))
        score = res / (clutter + sigma)
        thr = max(o.k_high * sigma, o.min_contrast / np.sqrt(s))
        m = ((res > thr) & (score > o.k_candidate)).astype(np.uint8)
        if not m.any():
            return "ok", []
        n, lab, stats, cents = cv2.connectedComponentsWithStats(m, connectivity=8)
        peak = np.zeros(n, np.float32)
        np.maximum.at(peak, lab[m > 0], score[m > 0])
        order = np.argsort(-peak[1:])[: o.max_candidates] + 1
        cands = []
        for rank, i in enumerate(order):
            size = float(max(stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT]) * s)
            cands.append(Candidate(u=float((cents[i, 0] + 0.5) * s - 0.5), v=float((cents[i, 1] + 0.5) * s - 0.5),
                                   size_px=size, score=float(peak[i]),
                                   detected=bool(rank == 0 and peak[i] >= o.declare_score)))
        return "ok", cands
