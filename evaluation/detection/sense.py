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

**Terrain above the line, by its colour.** Hills rise above the attitude's horizon line, and where their
texture is soft at the region split's quarter resolution the sky part scores it as sky (on the suite's tune
crossing below, one Ko'olau slope above the line set the sky side's tuned threshold with eleven frames of
candidates at 0.72-0.99 of it). Light scattered by the air is blue-shifted; vegetation and soil reflect
little blue. So a sky-part candidate above the line whose surroundings are warm -- the median of
``(R + G) / 2 - B`` over an annulus ``warmth_ring_px`` around it (:func:`ring_warmth_grey`) at or above
``terrain_warmth_grey`` grey levels -- is against terrain: it is scored and reported as on the line
(``line_declare``, ``above_horizon`` 0), the operating point for clutter next to the line. On the suite's
tune frames the sky-backed candidates read -39 to 4 grey levels and the terrain-backed ones 36 to 59, with
nothing between; 20 is the middle of that gap (evaluation/detection/README.md, "Terrain above the line").
Grey frames carry no colour: the test is skipped there.

**Scores.** The parts score on different scales (confirmed blob contrast, noise units of the change), and the
benchmark tunes one threshold per side of the horizon line (above = ``above_horizon == 1``; on the line and
below together), so each candidate's score is divided by its part's operating point: ``score / sky_declare``
above the line, ``score / line_declare`` on it (sky-part candidates within half their size of the line, and
those above it with terrain's colour around them), ``z / terrain_declare`` below it; a candidate is declared
from 1 up. The defaults are the benchmark's tuned point of 2026-12-23 (thresholds from the *tune* scenarios
only, the lowest with no false positive on their 257 frames; evaluation/detection/README.md): first run with
``sztaki_confirmed``'s own tuned thresholds of 2026-12-15 (above 4.99, below 10.48) and terrain_change's (6.97)
as units, the tuned point came out at 1.428 above the line and 1.015 on and below it, so the defaults were 4.99
x 1.428, 10.48 x 1.015 and 6.97 x 1.015. On 2026-12-24, with the terrain-coloured candidates above the line
moved to the line's operating point (above), the tune frames' highest sky-side false positive fell from 0.994 (a
Ko'olau slope) to 0.691 (a sky candidate of the near miss head-on), so ``sky_declare`` became 7.13 x 0.6912 =
4.93 (just above it: that candidate stays undeclared). On 2026-12-25 the tune half was scored again on one
render, every dataset checked against today's render code (evaluation/detection/README.md, "Every tune figure from
one render"): its highest false positive on and below the line came out at 1.0091 of the operating point (none
had before), so ``line_declare`` and ``terrain_declare`` became 10.64 and 7.07 x 1.0091, rounded up: 10.74 and
7.14. Above the line no tune false positive remains at any score reported, so ``sky_declare`` stays.

Without an attitude there is no horizon line and no ground warp: every sky-part candidate is "on the
line" (``above_horizon`` 0) and the terrain part returns nothing (reason of the frame: the sky part's).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .base import Candidate, Detector, FrameContext, FrameDetections, as_gray, horizon_line, horizon_side
from .confirm import ConfirmedDetector, ConfirmOptions, _window_grid
from .terrain_change import TerrainChangeDetector, TerrainChangeOptions

__all__ = ["SenseDetector", "SenseOptions", "ring_warmth_grey"]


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
        The same for sky-part candidates on the horizon line, and above it against terrain's colour (> 0).
    terrain_declare : float
        Terrain change ``z`` (noise units) that is one operating point below the line (> 0).
    terrain_warmth_grey : float or None
        A sky-part candidate above the line whose annulus reads a median ``(R + G) / 2 - B`` at or above this
        (grey levels, 0-255 scale) is against terrain and scored as on the line (module docstring); None: off.
    warmth_ring_px : (float, float)
        Inner and outer radius (px) of that annulus (0 <= inner < outer <= 30).
    """

    sky: dict = field(default_factory=dict)
    terrain: dict = field(default_factory=dict)
    sky_declare: float = 4.93
    line_declare: float = 10.74
    terrain_declare: float = 7.14
    terrain_warmth_grey: float | None = 20.0
    warmth_ring_px: tuple = (5.0, 9.0)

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
        w = self.terrain_warmth_grey
        if w is not None and not (isinstance(w, (int, float, np.floating, np.integer)) and -255 <= w <= 255):
            raise ValueError(f"terrain_warmth_grey: {w!r} is not allowed; expected a number in [-255, 255] or None")
        r = self.warmth_ring_px
        ok = (isinstance(r, (tuple, list)) and len(r) == 2
              and all(isinstance(x, (int, float, np.floating, np.integer)) and np.isfinite(x) for x in r))
        if not (ok and 0 <= r[0] < r[1] <= 30):
            raise ValueError(f"warmth_ring_px: {r!r} is not allowed; expected (inner, outer) px with "
                             "0 <= inner < outer <= 30")


def ring_warmth_grey(image, uv, ring_px=(5.0, 9.0)):
    """Median ``(R + G) / 2 - B`` (grey levels, 0-255 scale) over an annulus around each position.

    Sky light is blue-shifted by scattering (this is negative or near 0 against sky, haze and cloud);
    vegetation and soil reflect little blue (tens of grey levels positive). The frame is edge-padded at
    its border.

    Parameters
    ----------
    image : (H, W, 3) ndarray
        RGB frame: uint8, uint16 or float in [0, 1].
    uv : (M, 2) ndarray
        Pixel positions (SPEC §2: integer values are pixel centres).
    ring_px : (float, float)
        Inner and outer radius of the annulus, px.

    Returns
    -------
    (M,) float64 ndarray, or None for a grey frame (no colour).
    """
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] < 3:
        return None
    uv = np.asarray(uv, float).reshape(-1, 2)
    scale = 1.0 if a.dtype == np.uint8 else (1.0 / 257.0 if a.dtype == np.uint16 else 255.0)
    r0, r1 = float(ring_px[0]), float(ring_px[1])
    R = int(np.ceil(r1))
    rr = _window_grid(R)[2]                 # the confirmation stage's annulus geometry
    dy, dx = np.nonzero((rr >= r0) & (rr <= r1))
    dy, dx = dy - R, dx - R
    H, W = a.shape[:2]
    # every candidate's annulus gathered at once: (M, P) indices into the edge-padded frame
    rows = np.clip(np.round(uv[:, 1]).astype(np.intp)[:, None] + dy[None, :], 0, H - 1)
    cols = np.clip(np.round(uv[:, 0]).astype(np.intp)[:, None] + dx[None, :], 0, W - 1)
    px = a[rows, cols, :3].astype(np.float64) * scale                   # (M, P, 3)
    return np.median(0.5 * (px[..., 0] + px[..., 1]) - px[..., 2], axis=1)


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
        sky = [c for c in res.candidates if c.above_horizon >= 0]     # below the line the terrain part speaks
        side = [c.above_horizon for c in sky]
        up = [i for i, sd in enumerate(side) if sd == 1]
        if up and o.terrain_warmth_grey is not None:
            warm = ring_warmth_grey(image, [(sky[i].u, sky[i].v) for i in up], o.warmth_ring_px)
            if warm is not None:
                for i, w in zip(up, warm):
                    if w >= o.terrain_warmth_grey:
                        side[i] = 0       # terrain rising above the line: the clutter operating point
        cands = []
        for c, sd in zip(sky, side):
            s = c.score / (o.sky_declare if sd == 1 else o.line_declare)
            cands.append(Candidate(c.u, c.v, c.size_px, float(s), sd, bool(s >= 1.0), c.span_px, c.box_px))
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
