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

**Faint and extended: cloud.** A wisp of cloud scores like an aircraft in the sky part: it is soft, so its
annulus' spread stays small (the clear-sky check passes), and it sits at infinity, so it persists in the derotated
frame as a collision-course intruder does (M-of-N passes). What it lacks is contrast for its size. A Cessna more
than a few pixels across is near, and at the suite's ranges it stands tens of grey levels off the sky; a cloud
blob of the same size stands a few. So a sky-part candidate above the line whose half-maximum blob (``size_px``)
is at least ``faint_size_px`` has its score multiplied by ``min(1, peak / faint_contrast_grey)``, ``peak`` its
peak residual against the local 15 px box mean (:func:`peak_residual_grey`, the residual that ``size_px`` is
measured on). Chosen on the tune half (2026-12-25; evaluation/detection/README.md, "Clouds in the tune half"): there
the 1280 cloud false positives of 5 px and more at or above the operating point read 3.5-8.9 grey levels (two on a
hazy ridge 31 and 35), the intruder's 20 matches of 5 px and more 23-129 but for two (4.7 and 7.4: a far blob
spread by the render, the last frame of a wing leaving the window); 16 is the middle of the gap 8.9-23.
A compact cloud fragment (3-4 px, 5-6 grey levels) is not touched: a distant Cessna reads the same.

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
On 2026-12-25 (later) the tune half gained clouds and haze (two cloudy flyovers, Molokai and the Waianae side, and
a head-on against clouds) and the cloud rule above; scored again, its highest false positives were at 1.8671 of the
point above the line (a compact cloud fragment, 3 px, 5.7 grey levels: a distant Cessna reads the same), at
1.3869 on the line (a bump of Molokai's hazy skyline, the sky part's) and at 0.9992 below it (the terrain part's).
The line and the terrain parts are tuned apart from here on, each the lowest point with no tune false positive of
its own part (the benchmark's one threshold for "on and below" would otherwise raise the terrain part's point with
the skyline's by 39 %): ``sky_declare`` 4.93 x 1.8671 = 9.21 and ``line_declare`` 10.74 x 1.3869 = 14.90, rounded
up; ``terrain_declare`` stays.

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

__all__ = ["SenseDetector", "SenseOptions", "peak_residual_grey", "ring_warmth_grey"]

# "Faint and extended" (module docstring): chosen on the tune frames (evaluation/detection/README.md, "Clouds")
FAINT_SIZE_PX = 5.0
FAINT_CONTRAST_GREY = 16.0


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
    faint_size_px : float or None
        A sky-part candidate above the line whose half-maximum blob (``size_px``) is at least this is *extended*
        (module docstring, "Faint and extended"); None: off.
    faint_contrast_grey : float
        An extended candidate's score is multiplied by ``min(1, peak / faint_contrast_grey)``, ``peak`` its
        peak residual against the local background (:func:`peak_residual_grey`, grey levels 0-255) (> 0).
    """

    sky: dict = field(default_factory=dict)
    terrain: dict = field(default_factory=dict)
    sky_declare: float = 9.21
    line_declare: float = 14.90
    terrain_declare: float = 7.14
    terrain_warmth_grey: float | None = 20.0
    warmth_ring_px: tuple = (5.0, 9.0)
    faint_size_px: float | None = FAINT_SIZE_PX
    faint_contrast_grey: float = FAINT_CONTRAST_GREY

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
        f = self.faint_size_px
        if f is not None and not (isinstance(f, (int, float, np.floating, np.integer)) and 1 <= f <= 33):
            raise ValueError(f"faint_size_px: {f!r} is not allowed; expected a number in [1, 33] (px) or None")
        c = self.faint_contrast_grey
        if not (isinstance(c, (int, float, np.floating, np.integer)) and np.isfinite(c) and 0 < c <= 255):
            raise ValueError(f"faint_contrast_grey: {c!r} is not allowed; expected a number in (0, 255] (grey levels)")


def peak_residual_grey(gray, uv, background_px=15):
    """Peak absolute residual of the grey against its local box mean, in the 3 x 3 px around each position.

    The quantity whose half-maximum blob is a candidate's ``size_px`` (:func:`.base.residual_sizes`): how far
    the object's brightest or darkest pixel stands from the background around it, in grey levels. A
    Cessna against the sky at the suite's ranges stands tens of grey levels off once it is more than a few
    pixels across; a wisp of cloud a few.

    Parameters
    ----------
    gray : (H, W) ndarray
        Grey frame, 0-255 (:func:`.base.as_gray`).
    uv : (M, 2) ndarray
        Pixel positions (SPEC §2: integer values are pixel centres).
    background_px : int
        Side of the box mean (odd, px).

    Returns
    -------
    (M,) float64 ndarray
    """
    import cv2

    g = np.asarray(gray, np.float32)
    if g.ndim != 2:
        raise ValueError(f"gray: shape {g.shape} is not allowed; expected (H, W)")
    uv = np.asarray(uv, float).reshape(-1, 2)
    if not len(uv):
        return np.zeros(0)
    res = np.abs(g - cv2.blur(g, (background_px, background_px), borderType=cv2.BORDER_REFLECT))
    peak = cv2.dilate(res, np.ones((3, 3), np.uint8))          # the 3 x 3 maximum at every pixel
    H, W = g.shape
    r = np.clip(np.round(uv[:, 1]).astype(np.intp), 0, H - 1)
    c = np.clip(np.round(uv[:, 0]).astype(np.intp), 0, W - 1)
    return peak[r, c].astype(np.float64)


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
        fade = np.ones(len(sky))
        if o.faint_size_px is not None:
            ext = [i for i, sd in enumerate(side) if sd == 1 and sky[i].size_px >= o.faint_size_px]
            if ext:
                peak = peak_residual_grey(gray, [(sky[i].u, sky[i].v) for i in ext])
                fade[ext] = np.minimum(1.0, peak / o.faint_contrast_grey)   # faint and extended: cloud
        cands = []
        for c, sd, k in zip(sky, side, fade):
            s = k * c.score / (o.sky_declare if sd == 1 else o.line_declare)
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
