"""The fused sensing stage a system would fly: sky detector above the horizon, terrain change below (issue 13).

``sense`` is one detector with one interface (:class:`.base.Detector`): every frame goes to

- the **sky part**, ``sztaki_confirmed`` (:mod:`.confirm` over :mod:`.sztaki`: skyline band, clear-sky
  check and isolation test, M-of-N persistence), whose candidates are kept where the detector's own
  horizon line (from its attitude) puts them above or on the line (``above_horizon >= 0``);
- the **terrain part**, the below-horizon half of ``terrain_change`` (:meth:`.terrain_change.
  TerrainChangeDetector.terrain_candidates`: the whitened change against the median of five
  ground-stabilised old frames; the CMO + HMM bank that ``terrain_change`` runs above the horizon is not
  run), which scores only from ``horizon_margin_px`` below the line.

The sky part's own below-horizon candidates (SZTAKI's inter-frame change) are dropped: the terrain part
speaks there. The split is the one a system has in flight (the attitude's horizon line), not the truth's
background label.

**Scores.** The parts score on different scales (confirmed blob contrast, noise units of the change), and
the benchmark tunes one threshold per side of the horizon line (above = ``above_horizon == 1``; on the
line and below together), so each candidate's score is divided by its part's operating point:
``score / sky_declare`` above the line, ``score / line_declare`` on it (sky-part candidates within half
their size of the line), ``z / terrain_declare`` below it; a candidate is declared from 1 up. The
defaults are the benchmark's tuned point of 2026-12-23 (thresholds from the *tune* scenarios only, the
lowest with no false positive on their 257 frames; evaluation/detection/README.md): first run with
``sztaki_confirmed``'s own tuned thresholds of 2026-12-15 (above 4.99, below 10.48) and terrain_change's
(6.97) as units, the tuned point came out at 1.428 above the line and 1.015 on and below it, so the
defaults are 4.99 x 1.428, 10.48 x 1.015 and 6.97 x 1.015.

Without an attitude there is no horizon line and no ground warp: every sky-part candidate is "on the
line" (``above_horizon`` 0) and the terrain part returns nothing (reason of the frame: the sky part's).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .base import Candidate, Detector, FrameContext, FrameDetections, as_gray, horizon_line, horizon_side
from .confirm import ConfirmedDetector, ConfirmOptions
from .terrain_change import TerrainChangeDetector, TerrainChangeOptions

__all__ = ["SenseDetector", "SenseOptions"]


@dataclass(frozen=True, kw_only=True)
class SenseOptions:
    """Options of :class:`SenseDetector`.

    Parameters
    ----------
    sky : dict
        Fields of :class:`.confirm.ConfirmOptions` for the sky part (``base`` must stay ``"sztaki"``).
    terrain : dict
        Fields of :class:`.terrain_change.TerrainChangeOptions` for the terrain part (its CMO fields are
        unused: the bank is not run).
    sky_declare : float
        Sky-part score (confirmed) that is one operating point above the horizon line (> 0).
    line_declare : float
        The same for sky-part candidates on the horizon line (> 0).
    terrain_declare : float
        Terrain change ``z`` (noise units) that is one operating point below the line (> 0).
    """

    sky: dict = field(default_factory=dict)
    terrain: dict = field(default_factory=dict)
    sky_declare: float = 7.13
    line_declare: float = 10.64
    terrain_declare: float = 7.07

    def __post_init__(self):
        for name, cls in (("sky", ConfirmOptions), ("terrain", TerrainChangeOptions)):
            d = getattr(self, name)
            if not isinstance(d, dict):
                raise ValueError(f"{name}: {d!r} is not allowed; expected a dict of {cls.__name__} fields")  # noqa: TRY004
            allowed = {f.name for f in dataclasses.fields(cls)}
            unknown = sorted(set(d) - allowed)
            if unknown:
                raise ValueError(f"{name}: unknown keys {unknown}; allowed: {sorted(allowed)}")
        if self.sky.get("base", "sztaki") != "sztaki":
            raise ValueError(f"sky: base {self.sky['base']!r} is not allowed; the sky part is sztaki_confirmed")
        for name in ("sky_declare", "line_declare", "terrain_declare"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number > 0")


class SenseDetector(Detector):
    """``sztaki_confirmed`` above (and on) the horizon line, ``terrain_change``'s terrain change below it;
    scores in units of each part's operating point (module docstring)."""

    name = "sense"

    def __init__(self, options: SenseOptions | None = None):
        self.options = options or SenseOptions()
        if not isinstance(self.options, SenseOptions):
            raise TypeError(f"options: expected SenseOptions, got {type(self.options).__name__}")
        self.sky = ConfirmedDetector(ConfirmOptions(**{"base": "sztaki", **self.options.sky}))
        self.terrain = TerrainChangeDetector(TerrainChangeOptions(**self.options.terrain))
        self.reset()

    def reset(self):
        self.sky.reset()
        self.terrain.reset()

    def _detect(self, gray, ctx):  # pragma: no cover - detect() is overridden
        raise NotImplementedError

    def detect(self, image, context: FrameContext | None = None) -> FrameDetections:
        """The sky part on the frame, then the terrain part on the same grey; one candidate list.

        Parameters
        ----------
        image : (H, W) or (H, W, 3) ndarray
        context : FrameContext or None

        Returns
        -------
        FrameDetections
            Candidates sorted by decreasing fused score; ``reason`` the sky part's, or ``"warming_up"``
            while the terrain part has too few old frames (``ok`` stays True then).
        """
        ctx = context or FrameContext()
        if not isinstance(ctx, FrameContext):
            raise TypeError(f"context: expected FrameContext, got {type(ctx).__name__}")
        o = self.options
        res = self.sky.detect(image, ctx)
        if not res.ok:
            return FrameDetections(res.frame, False, res.reason, (), res.seconds)
        t0 = time.perf_counter()
        gray = getattr(self.sky.base, "_last_gray", None)      # the sky part's grey of this frame
        if gray is None:
            gray = as_gray(image)
        why, below = self.terrain.terrain_candidates(gray, ctx)
        cands = []
        for c in res.candidates:
            if c.above_horizon < 0:
                continue          # below the line the terrain part speaks
            s = c.score / (o.sky_declare if c.above_horizon == 1 else o.line_declare)
            cands.append(Candidate(c.u, c.v, c.size_px, float(s), c.above_horizon, bool(s >= 1.0), c.span_px))
        if below:
            line = horizon_line(ctx.K, ctx.R_cam_from_world)
            uv = np.array([[c.u, c.v] for c in below])
            side = horizon_side(uv, line, np.array([0.5 * c.size_px + 1.0 for c in below]))
            for c, sd in zip(below, side):
                s = c.score / o.terrain_declare
                # scored from horizon_margin_px below the line: never above it (0 for a large blob near the margin)
                cands.append(Candidate(c.u, c.v, c.size_px, float(s), int(min(sd, 0)), bool(s >= 1.0)))
        cands.sort(key=lambda x: -x.score)
        reason = "warming_up" if (why == "warming_up" and res.reason == "ok") else res.reason
        return FrameDetections(res.frame, True, reason, tuple(cands), res.seconds + time.perf_counter() - t0)
