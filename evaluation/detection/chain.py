"""The automatic chain end to end: detection -> wingtips -> alpha -> EKF (issue 13, item 5).

:func:`measurements_from_detections` extracts the wingtips inside each frame's best declared detection
window (:mod:`evaluation.direction.window`: local background, adaptive threshold, trust checks); a frame
without a declared detection, or whose window gives no trustworthy tips, is a *missed measurement* (NaN,
with its reason), never a guess. :func:`run_chain` runs the tracker on those measurements and, beside
it, on the ground-truth tips (rounded to pixels), and reports range, time-to-CPA and miss-distance
errors against the ground truth for both. The tracker is the one `vsaa track-benchmark` chose on its tune
encounters (:attr:`ChainOptions.tracker`, :func:`evaluation.tracking.encounters.tuned_options`: the wing
size model with alpha, the wingspan as a state, the rounded tips' own noise model for the ground-truth
tips), so that the two benchmarks report one filter.

The window's tips are not the ground truth's: below ~24 px of span their span is off by ~3-4 px rms
(the outer wing of a white aircraft fades into the render noise; sometimes a fragment, sometimes a
mirrored half too long) and their alpha by 30-55 deg. Fed to the tracker with the ground-truth-tips
noise (0.5 px, 3 deg) the filter believed them, was initialised with a wrong heading and then gated
every later, correct measurement (NIS 30-10 000 on the tune NMAC head-on: a range 100-560 % long to the
end). :class:`ChainNoise` is the automatic measurements' noise *measured on the tune encounters*
(:func:`measurement_errors`, :func:`calibrate_noise`; ``python -m evaluation.detection.chain calibrate``),
committed per camera as ``chain_noise.json`` (752x480 / 70 deg, the default for any other camera) and
``chain_noise_hd1080_50.json`` beside this module (:data:`CHAIN_NOISE_FILES`, :func:`load_chain_noise`;
``calibrate --camera NAME --write`` rewrites one) and read by its users for the dataset's camera
(:func:`calibrated_chain_noise`, the default of :class:`ChainOptions`);
optionally, spans below :attr:`ChainOptions.min_trusted_span_px` are missed measurements (reason
``untrusted_span``) that neither start nor update the track (off by default: no consistent gain on the
tune encounters).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import shlex
import sys
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .io import best_detections

__all__ = ["CHAIN_NOISE_FILE", "CHAIN_NOISE_FILES", "ChainNoise", "ChainOptions", "calibrate_noise",
           "calibrated_chain_noise", "chain_noise_file_for_camera", "choose_mirror_reading", "default_chain_tracker", "load_chain_noise", "measurement_errors",
           "measurements_from_detections", "mirror_comparison", "mirror_summary", "run_chain", "seen_from_behind",
           "span_ratio_summary", "span_ratio_table", "write_chain_noise"]

#: The committed calibration of :class:`ChainNoise` (read by :func:`load_chain_noise`, written by
#: ``python -m evaluation.detection.chain calibrate OUT --write``).
CHAIN_NOISE_FILE = Path(__file__).resolve().parent / "chain_noise.json"

#: The committed calibrations per camera preset (``calibrate OUT --camera NAME --write``). The window's span bias
#: is the camera's, not a constant (detection README, "The sky encounters rendered with the intruder's region at
#: 16 spp": at 1920x1080 / 50 deg the far spans read short, at 752x480 / 70 deg long), so each camera is measured
#: on its own tune encounters. A camera that is none of these (or a preset with its size or field of view
#: overridden) gets :data:`CHAIN_NOISE_FILE`, the 752x480 / 70 deg calibration (:func:`chain_noise_file_for_camera`).
CHAIN_NOISE_FILES = {"wvga_70": CHAIN_NOISE_FILE, "hd1080_50": CHAIN_NOISE_FILE.with_name("chain_noise_hd1080_50.json")}

#: Provenance keys of a noise file, beside its ``noise`` (all optional; ``camera`` is the preset name of the
#: encounters it was measured on).
CHAIN_NOISE_PROVENANCE = ("method", "camera", "tune_frames", "measured", "benchmark", "command")


@dataclass(frozen=True, kw_only=True)
class ChainNoise:
    """Noise of the automatic (window) measurements, for the tracker.

    The defaults are the 752x480 / 70 deg camera's, measured on the tune encounters' frames (``sense`` at its
    operating point of 2026-12-25 afternoon, the one tuned with clouds in the tune half, on ``reports/suite-fg``:
    185 measured frames of the eight tune encounters, among them the cloudy head-on's 13 and the cloudy converging's
    24 (the tune half's third encounter whose window reads a faint wing, new on 2026-12-25 evening), and 82 seen
    from behind; ``python -m evaluation.detection.chain calibrate reports/suite-fg --method sense --camera
    wvga_70``); nothing of a judge dataset went in. With seven tune encounters (161 + 82 frames, before the cloudy
    converging) the same point gave floor 1.80 px, 4.3 %, alpha 42.8 / 17.4 / 17.4 / 7.0 deg, span bias 0.9 px +
    0.0206 per px, tail 0.489. The calibration of 2026-12-25 morning, at the point before clouds (floor
    1.59 px, 4.3 %, alpha 38.9 / 17.4 / 17.4 / 7.0 deg, span bias 1.0 px + 0.0193 per px, tail 0.481; 152 + 82
    frames of six tune encounters) is what the clouds moved: the cloudy head-on reads its spans 0.73-0.96x the
    truth where the clear-sky ones read 1.03-1.16x (:func:`span_ratio_table`). The 2026-12-24 calibration (floor 1.55 px, 4.1 %, 0.49 px, alpha
    39.8 / 18.5 / 18.5 / 7.0 deg, span bias 1.12 px + 0.0071 per px, tail 0.483) was measured on tune datasets
    that a fresh render does not reproduce (detection README, "Every tune figure from one render"). Before, the
    span bias was a constant of 1.18 px, and before that they were those of the
    2026-12-23 benchmark with the sky encounters at 2 spp (47 frames; floor 2.45 px, 10.2 %, 1.25 px, alpha
    39.6 / 17.7 / 17.7 / 17.7 deg, no span bias) and ``sztaki_confirmed``'s of 2026-12-15 (57 frames; floor
    3.88 px, 2 %, 1.25 px, alpha 47.7 / 33.9 / 33.1 / 4.4 deg). The calibration its users
    apply is the committed file of the dataset's camera (:data:`CHAIN_NOISE_FILES`: :data:`CHAIN_NOISE_FILE`
    holds these same values until it is recalibrated; 1920x1080 / 50 deg has its own, measured on its tune
    crossing; :meth:`from_file`, :func:`calibrated_chain_noise`).

    Parameters
    ----------
    sigma_size_floor_px : float
        Span standard deviation at small spans: the rms of (window span - true span) over the tune
        frames below ``rel_from_px``, about ``span_bias_px`` (it hardly depends on the span there: 3.3-4.3 px
        rms from 6 to 24 px with ``sztaki_confirmed``; with ``sense`` 5.3 px on the 2-spp sky head-on, 1.1-1.3
        px on the 16-spp terrain encounters, 2.45 px over all; 1.54 px once the sky encounters' intruder is
        rendered at 16 spp too).
    sigma_size_rel : float
        Relative standard deviation at large spans (robust: 1.4826 MAD of the relative error over the tune
        frames from ``rel_from_px``; the rare gross outliers there are left to the tracker's NIS gate;
        with fewer than ``calibrate_noise``'s ``min_bin_frames`` such frames, as in the 2026-12-23
        calibration (2), ``floor / rel_from_px``). Per frame ``sigma = hypot(floor, rel * span)``.
    rel_from_px : float
    sigma_uv_px : float
        Standard deviation of the tips' midpoint (rms over u and v on the tune frames).
    alpha_span_edges_px, sigma_alpha_deg : tuple of float
        Alpha's standard deviation per span bin (``len(edges) + 1`` values; rms of the wrapped error on the
        tune frames). Above the tracker's ``alpha_init_max_sigma_deg`` (20 deg) alpha does not set the
        velocity prior.
    span_bias_px : float
        The window's median overshoot of the span (measured minus true, px) on the tune frames below
        ``rel_from_px``; :meth:`corrected_span_px` subtracts it before the tracker sees a span, and the
        sigmas above are measured about it. A faint wing rendered with the pixel filter's blur (the
        intruder's region at 16 spp, the cameras' optics) reads each tip about half a pixel long, so the
        uncorrected span is long by ~1 px and the range short by 11-14 % at 8 px (detection README, "The
        intruder's own samples"): 1.18 px on the tune frames as a constant. A calibration file without it
        (written before it existed) means 0. With ``span_bias_slope`` it is the line's value at a span of 0
        (0.87 px + 0.0079 per px of span on the 752x480 tune frames of the 2026-12-25 render, eight tune encounters;
        0.9 + 0.0206 with seven, 1.0 + 0.0193 with six, 1.12 + 0.0071 before).
    span_bias_slope : float
        How the bias grows with the measured span (px per px, dimensionless; default 0: a constant bias): the
        bias at a measured span ``s`` is ``span_bias_px + span_bias_slope * min(s, rel_from_px)``. The window's
        overshoot is not one number: at 752x480 / 70 deg it grows from +1.0 px at 3-6 px of span to +1.65 px at
        16-24 px; at 1920x1080 / 50 deg from -0.2 px at 6-8 px (the far, thinnest outer wing lost) to +0.9 px
        at 16-24 px, on the tune and the judge encounter alike. Measured by :func:`calibrate_noise` (a
        Theil-Sen line, ``span_bias="linear"``); a file without it means 0.
    tail_span_fraction : float
        The share of the (bias-corrected) span the window reads when the intruder is seen from behind, inside
        the inner cone of ``tail_cone_deg`` about its track: the median of corrected / true span over such tune
        frames (:func:`calibrate_noise`). Seen from behind and below, a high wing is edge-on and lit like the
        haze, and the window reads the fuselage and the inner wing (detection README, "Seen from behind"). The
        tracker scales its predicted span by it at the state's aspect (:func:`evaluation.tracking.ekf.tail_span_scale`).
        0.499 on the 752x480 tune overtaking (82 frames, 15-18 deg off its track, from behind and below); 1 where
        no such frame was measured (the 1920x1080 calibration, a file written before the field existed): the
        span read whole from every side.
    tail_cone_deg : (2,) tuple of float
        (inner, outer) half-angles (deg) about the intruder's track, seen from behind: the fraction holds fully
        inside the inner cone and not at all outside the outer (a smoothstep between). Tune frames inside the
        outer cone are left out of the other fields' fit (they read the fraction, not the noise).
    init_span_ratio_max : float or None
        Track confirmation (:func:`evaluation.tracking.track.run_tracker`'s ``init_span_ratio_max``): the tracker
        starts a track at a measurement only when the one before it, at most :data:`INIT_PAIR_MAX_GAP_S` earlier,
        reads a (corrected) span within this ratio of it. The 95th percentile of that ratio between consecutive
        measured tune frames (:func:`calibrate_noise` with ``init_ratio_quantile=0.95``: a pair of good readings
        passes 19 times in 20). At 4-5 px the window can read a span twice the truth (haze and noise joined to a
        faint wing); alone it starts the range at half the truth, 3-4 of its own sigmas off, and the filter needs
        most of the approach to recover. None (default, the committed calibrations; a file written before it
        existed): the first measurement starts the track. Measured on the tune encounters and left off: waiting
        one measurement cost more than the outliers it kept out (detection README, "A track confirmed before its
        range is trusted").
    init_size_sigma_factor : float
        The span sigma of the measurement that starts a track is multiplied by this (>= 1; run_tracker's
        ``init_size_sigma_factor``): the first span meets no prediction, so no gate keeps its tail out, and one
        read twice too long puts the truth 3-4 sigma outside the initial range's covariance. 1 (default; a file
        without the key): as any other measurement. Measured on the tune encounters and left off: 1.5 ties, 2-5
        lose (detection README, "A widened first span sigma").
    """

    sigma_size_floor_px: float = 1.89
    sigma_size_rel: float = 0.039
    rel_from_px: float = 24.0
    sigma_uv_px: float = 0.5
    alpha_span_edges_px: tuple = (12.0, 24.0, 32.0)
    sigma_alpha_deg: tuple = (45.6, 18.0, 18.0, 7.0)
    span_bias_px: float = 0.87
    span_bias_slope: float = 0.0079
    tail_span_fraction: float = 0.499
    tail_cone_deg: tuple = (20.0, 45.0)
    init_span_ratio_max: float | None = None
    init_size_sigma_factor: float = 1.0

    def __post_init__(self):
        f = self.init_size_sigma_factor
        if not (isinstance(f, (int, float)) and not isinstance(f, bool) and np.isfinite(f) and f >= 1):
            raise ValueError(f"init_size_sigma_factor: {f!r} is not allowed; expected a finite number >= 1")
        r = self.init_span_ratio_max
        if r is not None and not (isinstance(r, (int, float)) and not isinstance(r, bool) and np.isfinite(r) and r > 1):
            raise ValueError(f"init_span_ratio_max: {r!r} is not allowed; expected None or a finite number > 1")
        if not (isinstance(self.tail_span_fraction, (int, float)) and not isinstance(self.tail_span_fraction, bool)
                and np.isfinite(self.tail_span_fraction) and 0 < self.tail_span_fraction <= 1.5):
            raise ValueError(f"tail_span_fraction: {self.tail_span_fraction!r} is not allowed; expected a number in "
                             "(0, 1.5] (the share of the span read from behind; 1: as from elsewhere)")
        from evaluation.tracking.ekf import check_tail_cone_deg

        check_tail_cone_deg(self.tail_cone_deg, "tail_cone_deg")
        if not np.isfinite(self.span_bias_px) or abs(self.span_bias_px) >= self.rel_from_px:
            raise ValueError(f"span_bias_px: {self.span_bias_px!r} is not allowed; expected a finite number of "
                             f"pixels below rel_from_px={self.rel_from_px!r} in magnitude")
        if not (np.isfinite(self.span_bias_slope) and abs(self.span_bias_slope) < 0.5):
            raise ValueError(f"span_bias_slope: {self.span_bias_slope!r} is not allowed; expected a finite number "
                             "in (-0.5, 0.5) (px of bias per px of span)")
        for name in ("sigma_size_floor_px", "sigma_uv_px", "rel_from_px"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number > 0")
        if not (np.isfinite(self.sigma_size_rel) and self.sigma_size_rel >= 0):
            raise ValueError(f"sigma_size_rel: {self.sigma_size_rel!r}; expected a finite number >= 0")
        e = np.asarray(self.alpha_span_edges_px, dtype=np.float64)
        a = np.asarray(self.sigma_alpha_deg, dtype=np.float64)
        if e.ndim != 1 or np.any(np.diff(e) <= 0) or not np.all(np.isfinite(e)):
            raise ValueError(f"alpha_span_edges_px: {self.alpha_span_edges_px!r}; expected increasing finite spans")
        if a.shape != (len(e) + 1,) or np.any(~(a > 0)):
            raise ValueError(f"sigma_alpha_deg: {self.sigma_alpha_deg!r}; expected {len(e) + 1} values > 0 "
                             "(one per span bin)")

    @classmethod
    def from_file(cls, path=None) -> ChainNoise:
        """The noise of a calibration file (:func:`load_chain_noise`; None: the committed one)."""
        return load_chain_noise(path)

    def scaled(self, k: float) -> ChainNoise:
        """This noise with every standard deviation (span floor and relative share, midpoint, alpha per bin)
        multiplied by ``k`` (> 0); the span bias and the bins stay. The tracker's inflation of the measured
        noise (``EncounterEvalOptions.auto_noise_scale``, chosen on the tune encounters by `vsaa
        track-benchmark --auto-noise-scales`)."""
        if not (isinstance(k, (int, float)) and not isinstance(k, bool) and np.isfinite(k) and k > 0):
            raise ValueError(f"k: {k!r} is not allowed; expected a finite number > 0")
        k = float(k)
        return replace(self, sigma_size_floor_px=self.sigma_size_floor_px * k, sigma_size_rel=self.sigma_size_rel * k,
                       sigma_uv_px=self.sigma_uv_px * k, sigma_alpha_deg=tuple(a * k for a in self.sigma_alpha_deg))

    def span_bias_at_px(self, span_px) -> np.ndarray:
        """(N,) the window's span bias (px) at measured spans ``span_px``:
        ``span_bias_px + span_bias_slope * min(span, rel_from_px)``."""
        s = np.asarray(span_px, dtype=np.float64)
        return self.span_bias_px + self.span_bias_slope * np.minimum(s, self.rel_from_px)

    def corrected_span_px(self, span_px) -> np.ndarray:
        """(N,) spans with the window's bias removed: ``span - span_bias_at_px(span)``, never below half the span
        (NaN stays NaN: a missed measurement)."""
        s = np.asarray(span_px, dtype=np.float64)
        return np.maximum(s - self.span_bias_at_px(s), 0.5 * s)

    def corrected_z(self, z) -> np.ndarray:
        """A copy of (N, 3) measurements ``(u, v, span_px)`` with the span corrected
        (:meth:`corrected_span_px`). The tips' midpoint stays: its offset against sky (~0.4 px low) is not
        corrected, because taking it off did not pay (tracking README, tenth pass)."""
        z = np.array(z, dtype=np.float64, copy=True)
        if z.ndim != 2 or z.shape[1] != 3:
            raise ValueError(f"z: shape {z.shape} is not allowed; expected (N, 3) (u, v, span_px)")
        z[:, 2] = self.corrected_span_px(z[:, 2])
        return z

    def sigma_size_px(self, span_px) -> np.ndarray:
        """(N,) span standard deviation (px) at measured spans ``span_px`` (N,)."""
        s = np.asarray(span_px, dtype=np.float64)
        return np.hypot(self.sigma_size_floor_px, self.sigma_size_rel * s)

    def sigma_alpha_rad(self, span_px) -> np.ndarray:
        """(N,) alpha standard deviation (rad) at measured spans ``span_px`` (N,)."""
        s = np.asarray(span_px, dtype=np.float64)
        i = np.searchsorted(np.asarray(self.alpha_span_edges_px, dtype=np.float64), s, side="right")
        return np.radians(np.asarray(self.sigma_alpha_deg, dtype=np.float64)[i])

    def tracker_kwargs(self, span_px, options=None) -> dict:
        """Keyword arguments of :func:`evaluation.tracking.track.run_tracker` for measured spans.

        Parameters
        ----------
        span_px : (N,) ndarray
            Measured span per step (NaN = missed; its sigma is a placeholder the tracker never uses).
        options : evaluation.tracking.ekf.TrackerOptions or None
            Base options; their ``sigma_uv_px`` is replaced by this noise's.

        Returns
        -------
        dict
            ``sigma_size_px``, ``alpha_sigma_rad`` ((N,) each), ``options``, and the keys of
            :data:`CHAIN_TRACKER_KEYS` (``tail_span_fraction``, ``tail_cone_deg``, ``init_span_ratio_max``,
            ``init_pair_max_gap_s``, ``init_size_sigma_factor``), which the tracker takes as they are.
        """
        from dataclasses import replace

        from evaluation.tracking.ekf import TrackerOptions

        s = np.asarray(span_px, dtype=np.float64).reshape(-1)
        s = np.where(np.isfinite(s), s, self.rel_from_px)
        base = options if options is not None else TrackerOptions()
        return {"sigma_size_px": self.sigma_size_px(s), "alpha_sigma_rad": self.sigma_alpha_rad(s),
                "options": replace(base, sigma_uv_px=self.sigma_uv_px),
                "tail_span_fraction": float(self.tail_span_fraction), "tail_cone_deg": tuple(self.tail_cone_deg),
                "init_span_ratio_max": self.init_span_ratio_max, "init_pair_max_gap_s": INIT_PAIR_MAX_GAP_S,
                "init_size_sigma_factor": float(self.init_size_sigma_factor)}


#: :meth:`ChainNoise.tracker_kwargs` keys that go to ``run_tracker`` unchanged (the window's share of the span seen
#: from behind, the track confirmation).
CHAIN_TRACKER_KEYS = ("tail_span_fraction", "tail_cone_deg", "init_span_ratio_max", "init_pair_max_gap_s",
                      "init_size_sigma_factor")
#: The track confirmation's pair: consecutive measurements at most this far apart (s).
INIT_PAIR_MAX_GAP_S = 1.0


#: :class:`ChainNoise` fields a calibration file may lack (added since the first files), with the value such a
#: file meant (no span bias was measured before 2026-12-24).
_OPTIONAL_NOISE_KEYS = {"span_bias_px": 0.0, "span_bias_slope": 0.0, "tail_span_fraction": 1.0,
                        "tail_cone_deg": (20.0, 45.0), "init_span_ratio_max": None, "init_size_sigma_factor": 1.0}


def _noise_path(path) -> Path:
    return CHAIN_NOISE_FILE if path is None else Path(path)


def load_chain_noise(path=None) -> ChainNoise:
    """Read and validate a :class:`ChainNoise` calibration file.

    The file is a JSON object: ``noise`` (every field of :class:`ChainNoise`, ``span_bias_px`` optional: 0;
    the two span-bin fields as lists) beside optional provenance (:data:`CHAIN_NOISE_PROVENANCE`:
    ``method``, ``tune_frames``, ``measured``, ``benchmark``, ``command``), as written by
    :func:`write_chain_noise`.

    Parameters
    ----------
    path : str or Path or None
        The file (None: the committed calibration, :data:`CHAIN_NOISE_FILE`).

    Returns
    -------
    ChainNoise

    Raises
    ------
    ValueError
        The file is missing or unreadable or not valid JSON (the message names the path); a key is unknown
        or missing (named, with the allowed ones); a value is not a number (list of numbers) or is rejected
        by :class:`ChainNoise` itself.
    """
    p = _noise_path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"path: cannot read the chain noise file {p} ({e.strerror or e})") from e
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"path: {p} is not valid JSON ({e})") from e
    allowed = ("noise", *CHAIN_NOISE_PROVENANCE)
    if not isinstance(doc, dict):
        raise ValueError(f"path: {p} holds a {type(doc).__name__}; expected a JSON object "  # noqa: TRY004
                         f"with keys {list(allowed)}")
    for k in doc:
        if k not in allowed:
            raise ValueError(f"{p}: unknown key {k!r}; allowed: {list(allowed)}")
    if "noise" not in doc:
        raise ValueError(f"{p}: missing key 'noise'; expected an object with {[f.name for f in fields(ChainNoise)]}")
    noise = doc["noise"]
    names = [f.name for f in fields(ChainNoise)]
    if not isinstance(noise, dict):
        raise ValueError(f"{p}: noise: {noise!r}; expected an object with keys {names}")  # noqa: TRY004
    for k in noise:
        if k not in names:
            raise ValueError(f"{p}: unknown key 'noise.{k}'; allowed: {names}")
    missing = [k for k in names if k not in noise and k not in _OPTIONAL_NOISE_KEYS]
    if missing:
        raise ValueError(f"{p}: noise lacks {missing}; expected every one of {names}")
    isnum = (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool))
    kw = {}
    for k in names:
        if k not in noise:   # an optional key a file written before it existed lacks: what it meant then
            kw[k] = _OPTIONAL_NOISE_KEYS[k]
            continue
        v = noise[k]
        if k in ("alpha_span_edges_px", "sigma_alpha_deg", "tail_cone_deg"):
            if not (isinstance(v, list) and all(isnum(x) for x in v)):
                raise ValueError(f"{p}: noise.{k}: {v!r}; expected a list of numbers")
            kw[k] = tuple(float(x) for x in v)
        elif k == "init_span_ratio_max" and v is None:   # null: no track confirmation
            kw[k] = None
        else:
            if not isnum(v):
                raise ValueError(f"{p}: noise.{k}: {v!r}; expected a number")
            kw[k] = float(v)
    tf = doc.get("tune_frames")
    if tf is not None and not (isinstance(tf, int) and not isinstance(tf, bool) and tf >= 0):
        raise ValueError(f"{p}: tune_frames: {tf!r}; expected an integer >= 0")
    for k in ("method", "camera", "measured", "benchmark", "command"):
        if doc.get(k) is not None and not isinstance(doc[k], str):
            raise ValueError(f"{p}: {k}: {doc[k]!r}; expected a string")
    try:
        return ChainNoise(**kw)
    except ValueError as e:
        raise ValueError(f"{p}: noise.{e}") from e


@functools.lru_cache(maxsize=8)
def _cached_noise(path: str) -> ChainNoise:
    return load_chain_noise(path)


def calibrated_chain_noise(camera=None) -> ChainNoise:
    """A committed calibration, read once per process (cached; a :func:`write_chain_noise` to a committed file
    clears the cache).

    Parameters
    ----------
    camera : vsaa.camera.Camera or None
        The camera whose calibration to read (:func:`chain_noise_file_for_camera`); None: the default,
        :data:`CHAIN_NOISE_FILE` (752x480 / 70 deg).
    """
    p = CHAIN_NOISE_FILE if camera is None else chain_noise_file_for_camera(camera)
    return _cached_noise(str(p))


def chain_noise_file_for_camera(camera) -> Path:
    """The committed calibration file for a camera: :data:`CHAIN_NOISE_FILES` of its preset where the camera
    is that preset (same image size and field of view) and the file exists, else :data:`CHAIN_NOISE_FILE`.

    Parameters
    ----------
    camera : vsaa.camera.Camera

    Returns
    -------
    Path
    """
    from vsaa.camera import preset_of

    p = CHAIN_NOISE_FILES.get(preset_of(camera))
    return p if p is not None and p.is_file() else CHAIN_NOISE_FILE


def _noise_for(noise, camera):
    """:class:`ChainOptions.noise` resolved for a dataset's camera."""
    return calibrated_chain_noise(camera) if isinstance(noise, str) else noise


def write_chain_noise(noise: ChainNoise, path=None, **provenance) -> Path:
    """Write a :class:`ChainNoise` calibration file atomically (read back by :func:`load_chain_noise`).

    Parameters
    ----------
    noise : ChainNoise
    path : str or Path or None
        The file (None: the committed calibration, :data:`CHAIN_NOISE_FILE`).
    **provenance
        Any of :data:`CHAIN_NOISE_PROVENANCE` (``method``, ``tune_frames``, ``measured``, ``benchmark``,
        ``command``), written before ``noise``; None values are left out.

    Returns
    -------
    Path
        The file written.
    """
    from vsaa.dataset import atomic_write_text

    if not isinstance(noise, ChainNoise):
        raise TypeError(f"noise: expected ChainNoise, got {type(noise).__name__}")
    for k in provenance:
        if k not in CHAIN_NOISE_PROVENANCE:
            raise ValueError(f"provenance: unknown key {k!r}; allowed: {list(CHAIN_NOISE_PROVENANCE)}")
    p = _noise_path(path)
    doc = {k: provenance[k] for k in CHAIN_NOISE_PROVENANCE if provenance.get(k) is not None}
    doc["noise"] = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(noise).items()}
    atomic_write_text(p, json.dumps(doc, indent=1) + "\n")
    if p.resolve() in {f.resolve() for f in CHAIN_NOISE_FILES.values()}:
        _cached_noise.cache_clear()
    load_chain_noise(p)   # what was written reads back
    return p


@dataclass(frozen=True, kw_only=True)
class ChainOptions:
    """Options of :func:`run_chain`.

    Parameters
    ----------
    window : evaluation.direction.window.WindowOptions or None
        The wingtip window's options (None: its defaults).
    noise : ChainNoise or 'camera' or None
        The automatic measurements' noise handed to the tracker. 'camera' (default): the committed calibration
        of the dataset's camera (:func:`calibrated_chain_noise`, :func:`chain_noise_file_for_camera`); a
        :class:`ChainNoise`: that one for every camera; None: the tracker's own defaults (the ground-truth-tips
        noise, 0.5 px / 3 deg: the chain as it was before 2026-12-15 16:00 UTC; only with ``tracker=None``,
        which the old filter path reads).
    min_trusted_span_px : float
        Window spans below this are missed measurements (reason ``untrusted_span``), neither starting nor
        updating the track. Default 0: every span the window accepts (its own limit is 5 px,
        ``unresolved``). Measured on the tune encounters with the noise above: limits of 8 / 10 / 12 px
        moved their median range errors from 10.0 / 21.3 % to 8.1 / 30.4, 6.6 / 27.0, 6.8 / 20.0 % (the
        NMAC head-on / the head-on above) while dropping 13-65 % of the measured frames: no consistent
        gain, so none by default.
    tracker : evaluation.tracking.encounters.EncounterEvalOptions or None
        The filter all three sources fly (default :func:`default_chain_tracker`: the tracking benchmark's
        tune choice, one run, the wing size model with alpha): the ground-truth tips with the rounding model
        that filter was made consistent with (the tips' rounding correlation, the size's attitude noise),
        the detection-fed tips with ``noise``. Frames from ``stop_before_cpa_s`` before CPA on are not
        scored, and a source with fewer than ``min_measurements`` measured frames is not tracked (its
        figures NaN), as in `vsaa track-benchmark`. None: ``run_tracker``'s own defaults (the consider
        wingspan, 0.5 px white noise for the ground-truth tips; the chain as it was before 2026-12-24,
        kept to compare: its ground-truth-tips chain is overconfident, ``range_within_2sigma`` 0.2-0.6).
    mirror : {'window', 'history'}
        :func:`measurements_from_detections`' choice where the window mirrored a faded wing (default 'window').
    """

    window: object = None
    noise: ChainNoise | str | None = "camera"
    min_trusted_span_px: float = 0.0
    tracker: object = field(default_factory=lambda: default_chain_tracker())
    mirror: str = "window"

    def __post_init__(self):
        from evaluation.direction.window import WindowOptions

        if self.window is not None and not isinstance(self.window, WindowOptions):
            raise TypeError(f"window: expected WindowOptions or None, got {type(self.window).__name__}")
        if isinstance(self.noise, str):
            if self.noise != "camera":
                raise ValueError(f"noise: {self.noise!r} is not allowed; expected 'camera', a ChainNoise or None")
        elif self.noise is not None and not isinstance(self.noise, ChainNoise):
            raise TypeError(f"noise: expected ChainNoise, 'camera' or None, got {type(self.noise).__name__}")
        if not (np.isfinite(self.min_trusted_span_px) and self.min_trusted_span_px >= 0):
            raise ValueError(f"min_trusted_span_px: {self.min_trusted_span_px!r}; expected a finite number >= 0")
        from evaluation.tracking.encounters import EncounterEvalOptions

        if self.tracker is not None and not isinstance(self.tracker, EncounterEvalOptions):
            raise TypeError(f"tracker: expected EncounterEvalOptions or None, got {type(self.tracker).__name__}")
        if self.mirror not in MIRROR_CHOICES:
            raise ValueError(f"mirror: {self.mirror!r} is not allowed; expected one of {', '.join(MIRROR_CHOICES)}")


def default_chain_tracker():
    """The chain's filter: :func:`evaluation.tracking.encounters.tuned_options` for one run (the images are
    fixed), from the deployed prior, risk not sampled beyond what the steps table needs."""
    from evaluation.tracking.encounters import tuned_options

    return tuned_options(runs=1, prior_draw="fixed", risk_samples=50, sources=("gt_tips_wing", "auto_det"))


#: The mirror choice by history (:func:`measurements_from_detections`, ``mirror="history"``, not the default):
#: at most this many of the last measured spans, none older than this, and at least this many of them (chosen
#: on the tune encounters' per-frame span errors; detection README, "A mirrored wing checked against the last
#: spans").
MIRROR_HISTORY_SPANS, MIRROR_HISTORY_MAX_AGE_S, MIRROR_HISTORY_MIN_SPANS = 5, 2.0, 2
MIRROR_CHOICES = ("history", "window")


def choose_mirror_reading(span_px: float, unmirrored_span_px: float, recent_spans_px) -> bool:
    """Whether the unmirrored reading of an asymmetric blob is the one to keep.

    The window mirrors a wing it takes for faded about the blob's brightest pixel. When that pixel is not the
    root (a dark tail, engine or canopy pixel at one end of the whole aircraft), the mirrored span is up to twice
    the truth; when the wing really faded, the blob's own ends are half of it. One frame cannot tell them apart,
    the track's last spans can: the reading nearer (in log) to their median is kept.

    Parameters
    ----------
    span_px, unmirrored_span_px : float
        The window's (mirrored) span and the blob's own.
    recent_spans_px : sequence of float
        The spans measured on the last frames (at most :data:`MIRROR_HISTORY_SPANS`, none older than
        :data:`MIRROR_HISTORY_MAX_AGE_S`; the caller selects them).

    Returns
    -------
    bool
        True: keep the unmirrored reading. False (the window's choice) with fewer than
        :data:`MIRROR_HISTORY_MIN_SPANS` recent spans.
    """
    recent = np.asarray(recent_spans_px, dtype=np.float64)
    recent = recent[np.isfinite(recent) & (recent > 0)]
    if len(recent) < MIRROR_HISTORY_MIN_SPANS or not (span_px > 0 and unmirrored_span_px > 0):
        return False
    m = float(np.median(np.log(recent)))
    return abs(np.log(unmirrored_span_px) - m) < abs(np.log(span_px) - m)


def measurements_from_detections(ds, detections: pd.DataFrame, *, options=None, min_trusted_span_px: float = 0.0,
                                 mirror: str = "window"):
    """Wingtip measurements inside each frame's best declared detection window.

    The tips come from :func:`evaluation.direction.window.extract_wingtips_in_window` (local background,
    adaptive threshold, trust checks); a frame without a declared detection, or whose window gives no
    trustworthy tips, is a missed measurement (NaN) with its reason, never a guess.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    detections : DataFrame of a detections file
    options : evaluation.direction.window.WindowOptions or None
    min_trusted_span_px : float
        Tips closer than this are a missed measurement with reason ``untrusted_span`` (default 0: none).
    mirror : {'window', 'history'}
        Where the window mirrored a faded wing: 'window' (default) keeps the mirrored reading; 'history' the
        one nearer the last measured spans (:func:`choose_mirror_reading`; causal: only earlier frames). On the
        tune encounters 'history' cuts the spans read more than 1.3x too long from 20 % to 7 % and the median
        over encounters of the chain's median range error from 9.4 to 6.8 %, but it follows whichever bias the
        last spans carry: on the NMAC head-on, whose unmirrored spans read half the truth at 13-17 px, it
        undoes right mirrorings and the error goes from 9.4 to 32 % (the tune mean 9.8 -> 11.7 %). Not the
        default (detection README, "A mirrored wing checked against the last spans"; ``python -m
        evaluation.detection.chain mirror``).

    Returns
    -------
    evaluation.tracking.io.Measurements
        ``source`` = ``"detections+wingtips"``; ``z`` = (u, v, span_px) of the tip midpoint, ``tips_uv``
        filled where extracted, NaN elsewhere.
    reasons : list of str
        Per frame: ``ok``, ``no_detection`` or the window's failure reason (``no_blob``, ``low_snr``,
        ``cluttered``, ``several_blobs``, ``touches_border``, ``unresolved``, ``size_mismatch``, ...) or
        ``untrusted_span``.
    """
    if mirror not in MIRROR_CHOICES:
        raise ValueError(f"mirror: {mirror!r} is not allowed; expected one of {', '.join(MIRROR_CHOICES)}")
    return _measurements_from_windows(_window_results(ds, detections, options), min_trusted_span_px, mirror)


def _window_results(ds, detections: pd.DataFrame, options=None):
    """Per ground-truth frame (in order): the window's :class:`WingtipResult` inside the best declared
    detection, or the reason ``"no_detection"``; with the frames and their times. One extraction per frame,
    which every mirror choice then reads (:func:`_measurements_from_windows`)."""
    from evaluation.direction.window import WindowOptions, extract_wingtips_in_window

    o = options or WindowOptions()
    best = best_detections(detections)
    gt = ds.groundtruth.sort_values("frame").reset_index(drop=True)
    frames = gt["frame"].to_numpy(np.int64)
    results = []
    for f in frames:
        d = best.get(int(f))
        results.append("no_detection" if d is None else
                       extract_wingtips_in_window(ds.read_frame(int(f)), d[:2], max(float(d[2]), 1.0), o))
    return frames, gt["t_s"].to_numpy(np.float64), results


def _measurements_from_windows(windows, min_trusted_span_px: float, mirror: str):
    """:func:`measurements_from_detections` from :func:`_window_results`' output."""
    from evaluation.tracking.io import Measurements

    frames, t_s, results = windows
    z = np.full((len(frames), 3), np.nan)
    tips = np.full((len(frames), 2, 2), np.nan)
    reasons = []
    for i, res in enumerate(results):
        if isinstance(res, str) or not res.ok:
            reasons.append(res if isinstance(res, str) else res.reason)
            continue
        left, right, span = np.asarray(res.left_uv), np.asarray(res.right_uv), res.span_px
        ul, ur = np.asarray(res.unmirrored_left_uv), np.asarray(res.unmirrored_right_uv)
        if mirror == "history" and np.all(np.isfinite(ul)) and np.all(np.isfinite(ur)):
            past = [k for k in range(i) if np.isfinite(z[k, 2]) and t_s[i] - t_s[k] <= MIRROR_HISTORY_MAX_AGE_S]
            if choose_mirror_reading(span, float(np.hypot(*(ur - ul))), z[past[-MIRROR_HISTORY_SPANS:], 2]):
                left, right, span = ul, ur, float(np.hypot(*(ur - ul)))
        if not span >= min_trusted_span_px:
            reasons.append("untrusted_span")
            continue
        c = (left + right) / 2
        z[i] = [c[0], c[1], span]
        tips[i] = [left, right]
        reasons.append("ok")
    return Measurements(frames, t_s, z, None, "detections+wingtips", tips), reasons


def _errors(ds, meas, res, inp, idx, at=None) -> dict:
    from evaluation.tracking.risk import closest_approach

    xt = inp.x_true[idx]
    tr = np.linalg.norm(xt[:, :3], axis=1)
    ttc, tmiss = closest_approach(xt[:, :3], xt[:, 3:6])
    init = np.isfinite(res.range_m)
    upd = init & np.isfinite(meas.z[:, 0])
    with np.errstate(invalid="ignore"):
        rerr = 100 * np.abs(res.range_m - tr) / tr
        terr = np.abs(res.tcpa_s - ttc)
        merr = np.abs(res.miss_m - tmiss)
    med = (lambda a: float(np.nanmedian(a)) if np.isfinite(a).any() else np.nan)
    with np.errstate(invalid="ignore"):   # is the filter honest about its range? (an overconfident one is not)
        within = np.abs(res.range_m - tr) <= 2 * res.range_sigma_m
    extra = {}
    if at is not None:   # the same frames as another chain's updates (where the intruder was detected)
        extra["median_range_err_pct_at_detected"] = med(rerr[init & at]) if (init & at).any() else np.nan
    return {**extra, "frames": len(idx), "measured": int(np.isfinite(meas.z[:, 0]).sum()), "initialised": int(init.sum()),
            "median_range_err_pct": med(rerr[upd]), "median_range_err_pct_all": med(rerr[init]),
            "range_within_2sigma": float(within[upd].mean()) if upd.any() else np.nan,
            "median_tcpa_err_s": med(terr[init]), "median_miss_err_m": med(merr[init]),
            "final_range_err_pct": float(rerr[init][-1]) if init.any() else np.nan}


def _tracker_inputs(meas, inp, idx, ds, noise):
    """Keyword arguments of ``run_tracker`` for a measurement source: alpha and, for automatic tips, their
    measured noise (size, centroid and alpha sigma per frame)."""
    from evaluation.tracking.io import alpha_from_tips

    kw = {"alpha_rad": alpha_from_tips(meas.tips_uv, inp.R_cam_from_world[idx], ds.camera.K)}
    if noise is not None:
        kw.update(noise.tracker_kwargs(meas.z[:, 2]))
    return kw


def run_chain(ds, detections: pd.DataFrame, options: ChainOptions | None = None) -> list[dict]:
    """Detection-fed chain beside the ground-truth-tips chain on one encounter dataset.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    detections : DataFrame of a detections file (``detected`` = the operating point's declarations)
    options : ChainOptions or None

    Returns
    -------
    list of three dicts with the error figures of :func:`_errors`, ``source``:

    - ``detections``: the detection-fed chain, with ``detected`` (frames with a declared detection) and the
      extraction outcome counts ``n_<reason>`` (``measured`` = ``n_ok``);
    - ``groundtruth_tips``: the ground-truth tips (rounded to pixels) on every frame where both tips are
      visible; ``median_range_err_pct_at_detected`` is its error at the detection-fed chain's measured
      frames, a filter that has also seen every frame the detector missed;
    - ``groundtruth_tips_same_frames``: the ground-truth tips on the detection-fed chain's measured frames
      only, so that the two differ by the tips' quality alone, not by the detector's gaps (on a terrain
      encounter measured 8 times the first has 56 frames to average over).
    """
    from evaluation.tracking.io import dataset_inputs

    o = options or ChainOptions()
    if not isinstance(o, ChainOptions):
        raise TypeError(f"options: expected ChainOptions, got {type(o).__name__}")
    inp = dataset_inputs(ds)
    if inp.x_true is None:
        raise ValueError(f"dataset: {ds.root} has no intruder ground truth (a flyover?)")
    auto, reasons = measurements_from_detections(ds, detections, options=o.window,
                                                 min_trusted_span_px=o.min_trusted_span_px, mirror=o.mirror)
    return _chain_rows(ds, o, inp, auto, reasons)


def _chain_rows(ds, o: ChainOptions, inp, auto, reasons) -> list[dict]:
    """:func:`run_chain` from the detection-fed measurements (``inp``: the dataset's tracker inputs)."""
    from evaluation.tracking.io import measurements_from_groundtruth
    from evaluation.tracking.track import run_tracker

    pos = {int(f): i for i, f in enumerate(inp.frame)}
    out = []
    detected_at = None
    gtm = measurements_from_groundtruth(ds)
    if not np.array_equal(gtm.frame, auto.frame):   # both list the ground truth's frames in order
        raise ValueError(f"dataset: {ds.root}: the measurement sources list different frames")
    same = replace(gtm, z=np.where(np.isfinite(auto.z[:, :1]), gtm.z, np.nan),
                   tips_uv=np.where(np.isfinite(auto.z[:, :1, None]), gtm.tips_uv, np.nan))
    if o.tracker is not None:
        return _run_chain_tuned(ds, o, auto, reasons, gtm, same)
    for source, meas in (("detections", auto), ("groundtruth_tips", gtm), ("groundtruth_tips_same_frames", same)):
        idx = np.array([pos[int(f)] for f in meas.frame])
        noise = _noise_for(o.noise, ds.camera) if source == "detections" else None
        fed = meas if noise is None else replace(meas, z=noise.corrected_z(meas.z))   # the window's bias taken off
        kw = _tracker_inputs(fed, inp, idx, ds, noise)
        res = run_tracker(fed.t_s, fed.z, inp.R_cam_from_world[idx], ds.camera,
                          own_vel_ned_mps=inp.cam_vel_ned_mps[idx], use_alpha_init=True, compute_risk=False, **kw)
        if source == "detections":   # frames with an initialised detection-fed track and a measurement
            detected_at = np.isfinite(res.range_m) & np.isfinite(meas.z[:, 0])
        row = {"source": source, **_errors(ds, meas, res, inp, idx,
                                           at=detected_at if source != "detections" else None)}
        if source == "detections":
            row["detected"] = sum(r != "no_detection" for r in reasons)
            row["gated"] = sum(r == "gated" for r in res.reason)
            for r in sorted(set(reasons)):
                row[f"n_{r}"] = reasons.count(r)
        out.append(row)
    return out


def _errors_from_steps(st: pd.DataFrame, at=None) -> dict:
    """:func:`_errors`' figures from a tracking benchmark steps table (one run): the time to CPA and the miss
    distance against the encounter's own (``ttc_true_s``, ``true_miss_m``), as `vsaa track-benchmark` scores them."""
    rng = st["range_m"].to_numpy(float)
    init = np.isfinite(rng)
    upd = init & st["measured"].to_numpy(bool)
    rerr = np.abs(st["range_err_pct"].to_numpy(float))
    terr = np.abs(st["ttc_err_s"].to_numpy(float))
    merr = np.abs(st["miss_err_m"].to_numpy(float))
    med = (lambda a: float(np.nanmedian(a)) if np.isfinite(a).any() else np.nan)
    with np.errstate(invalid="ignore"):
        within = np.abs(rng - st["true_range_m"].to_numpy(float)) <= 2 * st["range_sigma_m"].to_numpy(float)
    extra = {}
    if at is not None:
        extra["median_range_err_pct_at_detected"] = med(rerr[init & at]) if (init & at).any() else np.nan
    return {**extra, "frames": len(st), "measured": int(st["measured"].sum()),
            "initialised": int(init.sum()),
            "median_range_err_pct": med(rerr[upd]), "median_range_err_pct_all": med(rerr[init]),
            "range_within_2sigma": float(within[upd].mean()) if upd.any() else np.nan,
            "median_tcpa_err_s": med(terr[init]), "median_miss_err_m": med(merr[init]),
            "final_range_err_pct": float(rerr[init][-1]) if init.any() else np.nan}


def _run_chain_tuned(ds, o: ChainOptions, auto, reasons, gtm, same) -> list[dict]:
    """:func:`run_chain` with the tracking benchmark's filter (``o.tracker``; see :class:`ChainOptions`)."""
    from evaluation.tracking.encounters import dataset_truth, evaluate_run

    _, truth, keep = dataset_truth(ds, o.tracker)
    out, detected_at = [], None
    for source, meas in (("detections", auto), ("groundtruth_tips", gtm), ("groundtruth_tips_same_frames", same)):
        kind = "auto_det" if source == "detections" else "gt_tips_wing"
        st = evaluate_run(truth, kind, 0, o.tracker, z=meas.z[keep], tips=meas.tips_uv[keep], source_label=source,
                          chain_noise=_noise_for(o.noise, ds.camera) if source == "detections" else None)
        if source == "detections":
            detected_at = np.isfinite(st["range_m"].to_numpy(float)) & st["measured"].to_numpy(bool)
        row = {"source": source, **_errors_from_steps(st, at=detected_at if source != "detections" else None)}
        row["tracked"] = bool(np.isfinite(st["range_m"].to_numpy(float)).any())
        if source == "detections":
            kept = [r for r, k in zip(reasons, keep) if k]
            row["detected"] = sum(r != "no_detection" for r in kept)
            row["gated"] = int((st["status"] == "gated").sum()) if "status" in st else 0
            for r in sorted(set(kept)):
                row[f"n_{r}"] = kept.count(r)
        out.append(row)
    return out


def measurement_errors(ds, detections: pd.DataFrame, *, options=None) -> pd.DataFrame:
    """Per measured frame, the window's measurement against the ground truth (for :func:`calibrate_noise`).

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
        An encounter dataset (ground-truth wingtips).
    detections : DataFrame of a detections file
    options : evaluation.direction.window.WindowOptions or None

    Returns
    -------
    DataFrame
        ``frame, t_s, span_meas_px, span_true_px, du_px, dv_px, alpha_err_deg`` (the tips' midpoint minus the
        true one; alpha folded to [-90, 90), NaN where either alpha is not estimable) and ``tail_cos``, the
        true aspect: the cosine between the line of sight and the intruder's ground velocity (+1 seen from
        behind, -1 nose-on; NaN without intruder ground truth), and ``wing_level``, the window's measure of how far
        the wing stands out of the noise (:func:`evaluation.direction.window.wing_level`, noise units).
    """
    from evaluation.tracking.io import alpha_from_tips, dataset_inputs

    windows = _window_results(ds, detections, options)
    meas, _ = _measurements_from_windows(windows, 0.0, "window")    # measurements_from_detections' defaults
    level = np.array([np.nan if isinstance(r, str) else r.wing_level for r in windows[2]], dtype=np.float64)
    inp = dataset_inputs(ds)
    gt = ds.groundtruth.sort_values("frame").reset_index(drop=True)
    tips_true = np.stack([gt[["left_u", "left_v"]].to_numpy(np.float64),
                          gt[["right_u", "right_v"]].to_numpy(np.float64)], axis=1)
    pos = {int(f): i for i, f in enumerate(inp.frame)}
    idx = np.array([pos[int(f)] for f in meas.frame])
    a_meas = alpha_from_tips(meas.tips_uv, inp.R_cam_from_world[idx], ds.camera.K)
    a_true = alpha_from_tips(tips_true, inp.R_cam_from_world[idx], ds.camera.K)
    ok = np.isfinite(meas.z[:, 0])
    mid = tips_true.mean(axis=1)
    da = (np.degrees(a_meas - a_true) + 90.0) % 180.0 - 90.0
    # the true aspect: cosine between the line of sight and the intruder's ground velocity (+1 seen from behind)
    tail_cos = np.full(len(idx), np.nan)
    if inp.x_true is not None:
        p = inp.x_true[idx, :3]
        v = inp.x_true[idx, 3:6] + inp.cam_vel_ned_mps[idx]
        with np.errstate(invalid="ignore", divide="ignore"):
            tail_cos = np.einsum("ij,ij->i", p, v) / (np.linalg.norm(p, axis=1) * np.linalg.norm(v, axis=1))
    return pd.DataFrame({"frame": meas.frame[ok], "t_s": meas.t_s[ok], "span_meas_px": meas.z[ok, 2],
                         "span_true_px": np.linalg.norm(tips_true[ok, 1] - tips_true[ok, 0], axis=1),
                         "du_px": meas.z[ok, 0] - mid[ok, 0], "dv_px": meas.z[ok, 1] - mid[ok, 1],
                         "alpha_err_deg": da[ok], "tail_cos": tail_cos[ok], "wing_level": level[ok]})


def seen_from_behind(errors: pd.DataFrame, cone_deg=(20.0, 45.0)) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bool masks of the frames of ``errors`` (:func:`measurement_errors`) seen from behind within the inner
    / the outer cone of ``cone_deg`` about the intruder's track, by their true aspect ``tail_cos``; all False
    without that column."""
    if "tail_cos" not in errors.columns:
        return np.zeros(len(errors), bool), np.zeros(len(errors), bool)
    c = errors["tail_cos"].to_numpy(np.float64)
    ok = np.isfinite(c)
    return (ok & (c >= np.cos(np.radians(cone_deg[0]))), ok & (c >= np.cos(np.radians(cone_deg[1]))))


#: True-span bins (px) of :func:`span_ratio_table`: the far blob (blur), the resolved far wing, mid range, near.
SPAN_RATIO_BINS_PX = (0.0, 8.0, 12.0, 24.0, np.inf)


def span_ratio_table(errors: pd.DataFrame, *, noise: dict | None = None, bins_px=SPAN_RATIO_BINS_PX,
                     tail_cone_deg=(20.0, 45.0)) -> pd.DataFrame:
    """The window's span scale per encounter and true-span bin: the median of measured over true span.

    A per-frame sigma cannot hold an error that every frame of an encounter shares; this table shows it. On
    the 752x480 encounters of 2026-12-25 the spans read 1.03-1.16x the truth against clear sky and 0.73-1.00x
    against clouds (a faint wing against a bright deck), so the one calibrated bias taken off (``corrected``)
    brings the first to ~1 and makes the second shorter still (detection README, "The chain's calibration at the
    cloud point"). Beside it, the median of the wing's own level in noise units (``wing_level``), which orders the
    ratio within a span bin (detection README, "The wing's own level").

    Parameters
    ----------
    errors : DataFrame
        :func:`measurement_errors`' frames with ``scenario`` and ``role`` (and ``camera``) columns.
    noise : dict or None
        ``{camera label: ChainNoise}``: the bias of each camera's calibration taken off the measured span
        (:meth:`ChainNoise.corrected_span_px`) for the ``median_corrected_ratio`` column (NaN without it).
    bins_px : sequence of float
        Increasing bin edges of the true span (px), at least two.
    tail_cone_deg : (float, float)
        Frames inside the outer cone about the intruder's track (seen from behind, :func:`seen_from_behind`) are
        counted in ``behind_frames`` and left out of the medians: their window reads a share of the span, which
        the calibration measures apart (``tail_span_fraction``).

    Returns
    -------
    DataFrame
        ``scenario, role, camera, span_bin, frames, median_ratio, q25_ratio, q75_ratio, median_corrected_ratio,
        median_wing_level, behind_frames``, one row per (encounter, bin) with frames; ``median_wing_level`` is the
        median of ``errors``' ``wing_level`` (NaN without that column).
    """
    edges = np.asarray(bins_px, dtype=np.float64)
    if edges.ndim != 1 or len(edges) < 2 or not np.all(np.diff(edges) > 0) or np.isnan(edges).any():
        raise ValueError(f"bins_px: {bins_px!r} is not allowed; expected two or more increasing edges (px)")
    missing = sorted({"scenario", "role", "span_meas_px", "span_true_px"} - set(errors.columns))
    if missing:
        raise ValueError(f"errors: missing columns {missing} (measurement_errors' frames with scenario and role)")
    e = errors.copy()
    if "camera" not in e.columns:
        e["camera"] = ""
    _, behind = seen_from_behind(e, tail_cone_deg)
    e["behind"] = behind
    e["ratio"] = e["span_meas_px"] / e["span_true_px"]
    e["corrected"] = np.nan
    if "wing_level" not in e.columns:
        e["wing_level"] = np.nan
    for cam, nz in (noise or {}).items():
        sel = e["camera"] == cam
        e.loc[sel, "corrected"] = nz.corrected_span_px(e.loc[sel, "span_meas_px"].to_numpy(np.float64)) / \
            e.loc[sel, "span_true_px"].to_numpy(np.float64)
    labels = [f"{a:g}-{b:g} px" if np.isfinite(b) else f">= {a:g} px" for a, b in itertools.pairwise(edges)]
    e["span_bin"] = pd.cut(e["span_true_px"], edges, labels=labels, right=False)
    rows = []
    for (name, role, cam, sb), g in e.groupby(["scenario", "role", "camera", "span_bin"], observed=True, sort=True):
        front = g[~g["behind"]]
        r = front["ratio"]
        rows.append({"scenario": name, "role": role, "camera": cam, "span_bin": sb, "frames": len(front),
                     "median_ratio": float(r.median()) if len(r) else np.nan,
                     "q25_ratio": float(r.quantile(0.25)) if len(r) else np.nan,
                     "q75_ratio": float(r.quantile(0.75)) if len(r) else np.nan,
                     "median_corrected_ratio": float(front["corrected"].median()) if front["corrected"].notna().any()
                     else np.nan,
                     "median_wing_level": float(front["wing_level"].median()) if front["wing_level"].notna().any()
                     else np.nan, "behind_frames": int(g["behind"].sum())})
    out = pd.DataFrame(rows, columns=["scenario", "role", "camera", "span_bin", "frames", "median_ratio", "q25_ratio",
                                      "q75_ratio", "median_corrected_ratio", "median_wing_level", "behind_frames"])
    out["span_bin"] = pd.Categorical(out["span_bin"].astype(str), categories=labels, ordered=True)
    return out


def span_ratio_summary(table: pd.DataFrame) -> str:
    """Markdown of :func:`span_ratio_table`'s output (its ``span_bin`` categorical): one row per encounter, its
    bins' medians (raw / bias taken off)."""
    if table.empty:
        return "No measured frame.\n"
    bins = [str(b) for b in table["span_bin"].cat.categories]   # the table's own bins, in order
    lines = ["| encounter | role | camera | " + " | ".join(bins) + " | behind |",
             "|---|---|---|" + "---|" * len(bins) + "---|"]
    for (name, role, cam), g in table.groupby(["scenario", "role", "camera"], sort=False):
        cells = []
        for b in bins:
            r = g[g["span_bin"].astype(str) == b]
            if not len(r) or not r["frames"].iloc[0]:
                cells.append("")
                continue
            x = r.iloc[0]
            cor = "" if not np.isfinite(x["median_corrected_ratio"]) else f" / {x['median_corrected_ratio']:.2f}"
            lvl = "" if not np.isfinite(x.get("median_wing_level", np.nan)) else f", wing {x['median_wing_level']:.0f}"
            cells.append(f"{x['median_ratio']:.2f}{cor} ({int(x['frames'])}{lvl})")
        lines.append(f"| {name} | {role} | {cam} | " + " | ".join(cells) + f" | {int(g['behind_frames'].sum())} |")
    return ("Measured span over the truth, median per true-span bin: raw / with the camera's calibrated bias taken "
            "off (frames, and the wing's median level along the window's line in noise units); frames seen from "
            "behind (inside the outer tail cone) are counted apart, not in the medians.\n\n" + "\n".join(lines) + "\n")


def calibrate_noise(errors: pd.DataFrame, *, rel_from_px: float = 24.0,
                    alpha_span_edges_px=(12.0, 24.0, 32.0), min_bin_frames: int = 5,
                    span_bias: str = "linear", tail_cone_deg=(20.0, 45.0),
                    init_ratio_quantile: float | None = None) -> ChainNoise:
    """The automatic measurements' noise from per-frame errors (:func:`measurement_errors`; tune frames only).

    ``span_bias`` says how the span's bias is measured on the frames below ``rel_from_px``, the size sigmas
    then being measured about it: 'linear' (default) a Theil-Sen line of the error against the true span
    (``span_bias_px`` its intercept, ``span_bias_slope`` its slope; a constant where fewer than
    ``min_bin_frames`` frames or less than 4 px of spans leave no slope to measure); 'constant' the median
    error (the 2026-12-24 morning calibration); 'none' no bias (the calibrations before).

    An alpha span bin with fewer than ``min_bin_frames`` frames takes the sigma of the bin below it (alpha's
    error falls with the span, so that is the conservative value; an rms of one or two frames is no
    estimate); with fewer large spans (>= ``rel_from_px``) than that, the relative size sigma is
    ``floor / rel_from_px`` (the floor's share at the boundary) instead of a MAD of a frame or two.

    Frames seen from behind (``tail_cos``, the true aspect of :func:`measurement_errors`, inside the outer cone of
    ``tail_cone_deg``) are left out of all of that: their window reads a share of the span at every range, an
    error shared by the encounter's frames, which the per-frame model would read as a floor and a slope for
    every encounter. Those inside the inner cone measure that share instead, ``tail_span_fraction``: the median
    of the bias-corrected span over the true one (1 with fewer than ``min_bin_frames`` such frames, or without
    the ``tail_cos`` column).

    With ``init_ratio_quantile`` (default None: off, the committed calibrations' choice), ``init_span_ratio_max``
    (the track confirmation) is that quantile of the ratio (larger over smaller) of the corrected spans of
    consecutive measured frames of one encounter at most :data:`INIT_PAIR_MAX_GAP_S` apart, over every frame (those
    from behind too: the confirmation asks for consistency, not accuracy); None without the ``scenario`` and
    ``t_s`` columns or with fewer than ``min_bin_frames`` such pairs. On the 752x480 tune encounters (0.95: 1.517)
    it raised the chain's median range error from 2.4 to 5.3 % (detection README, "A track confirmed before its
    range is trusted").

    Raises
    ------
    ValueError
        ``errors`` lacks a column, has no frame below ``rel_from_px``, or fewer than ``min_bin_frames`` in
        the smallest alpha bin.
    """
    need = ["span_meas_px", "span_true_px", "du_px", "dv_px", "alpha_err_deg"]
    missing = [c for c in need if c not in errors.columns]
    if missing:
        raise ValueError(f"errors: missing columns {missing}; expected {need} (from measurement_errors)")
    from evaluation.tracking.ekf import check_tail_cone_deg

    cone = check_tail_cone_deg(tail_cone_deg, "tail_cone_deg")
    if init_ratio_quantile is not None and not (np.isfinite(init_ratio_quantile) and 0 < init_ratio_quantile < 1):
        raise ValueError(f"init_ratio_quantile: {init_ratio_quantile!r} is not allowed; expected a number in (0, 1)")
    all_frames = errors
    inner, outer = seen_from_behind(errors, cone)
    tail = errors[inner] if "tail_cos" in errors.columns else None
    errors = errors[~outer]
    s = errors["span_meas_px"].to_numpy(np.float64)
    ds_px = s - errors["span_true_px"].to_numpy(np.float64)
    small = s < rel_from_px
    if not small.any():
        raise ValueError(f"errors: no frame with a span below rel_from_px={rel_from_px}; cannot calibrate the floor")
    if span_bias not in ("linear", "constant", "none"):
        raise ValueError(f"span_bias: {span_bias!r} is not allowed; expected 'linear', 'constant' or 'none'")
    bias, slope = (float(np.median(ds_px[small])) if span_bias != "none" else 0.0), 0.0
    t = errors["span_true_px"].to_numpy(np.float64)
    # against the TRUE span, on the frames whose true span is below rel_from_px: against the measured one the
    # error's own noise would read as a slope (regression dilution: var(noise) / var(span), ~0.3 with a 3-px
    # floor over 5-20 px), and choosing the frames by their measured span would cut off the long errors near
    # the boundary and the short ones of larger spans just beyond it (a false negative slope)
    fit_rows = np.isfinite(t) & (t < rel_from_px)
    if span_bias == "linear" and fit_rows.sum() >= max(2, int(min_bin_frames)) and np.ptp(t[fit_rows]) >= 4.0:
        from scipy.stats import theilslopes

        fit = theilslopes(ds_px[fit_rows], t[fit_rows])
        slope = float(np.clip(fit.slope, -0.45, 0.45))   # ChainNoise's own bound, with room to round
        bias = float(np.median(ds_px[fit_rows] - slope * t[fit_rows]))
    slope, bias = round(slope, 4), round(bias, 2)
    ds_px = ds_px - (bias + slope * np.minimum(s, rel_from_px))
    floor = float(np.sqrt(np.mean(ds_px[small] ** 2)))
    rel = ds_px[~small] / errors["span_true_px"].to_numpy(np.float64)[~small]
    if len(rel) >= max(1, int(min_bin_frames)):
        rel_sd = float(1.4826 * np.median(np.abs(rel - np.median(rel))))
    else:  # too few large spans to measure: the floor's share at rel_from_px, carried on proportionally
        rel_sd = floor / rel_from_px
    uv = float(np.sqrt(np.mean(np.concatenate([errors["du_px"], errors["dv_px"]]) ** 2)))
    edges = np.asarray(alpha_span_edges_px, dtype=np.float64)
    a = errors["alpha_err_deg"].to_numpy(np.float64)
    b = np.searchsorted(edges, s, side="right")
    sig_a = []
    for i in range(len(edges) + 1):
        v = a[(b == i) & np.isfinite(a)]
        if len(v) < max(1, int(min_bin_frames)):
            if i == 0:
                raise ValueError(f"errors: {len(v)} frames with an alpha in span bin 0 (below {edges[0]:g} px; "
                                 f"min_bin_frames={min_bin_frames}); cannot calibrate")
            sig_a.append(sig_a[-1])
            continue
        sig_a.append(round(float(np.sqrt(np.mean(v ** 2))), 1))
    noise = ChainNoise(sigma_size_floor_px=round(floor, 2), sigma_size_rel=round(rel_sd, 3), rel_from_px=rel_from_px,
                       sigma_uv_px=round(uv, 2), alpha_span_edges_px=tuple(float(e) for e in edges),
                       sigma_alpha_deg=tuple(sig_a), span_bias_px=bias, span_bias_slope=slope,
                       tail_span_fraction=1.0, tail_cone_deg=cone)   # 1 unless frames from behind measure it
    if tail is not None and len(tail) >= max(1, int(min_bin_frames)):
        ratio = noise.corrected_span_px(tail["span_meas_px"].to_numpy(np.float64)) / tail["span_true_px"].to_numpy(
            np.float64)
        noise = replace(noise, tail_span_fraction=round(float(np.clip(np.median(ratio), 0.05, 1.5)), 3))
    pairs = _consecutive_span_ratios(all_frames, noise) if init_ratio_quantile is not None else np.zeros(0)
    if len(pairs) >= max(1, int(min_bin_frames)):
        noise = replace(noise, init_span_ratio_max=round(max(float(np.quantile(pairs, init_ratio_quantile)), 1.01), 3))
    return noise


def _consecutive_span_ratios(errors: pd.DataFrame, noise: ChainNoise) -> np.ndarray:
    """(M,) ratios (>= 1) of the corrected spans of consecutive measured frames of each encounter at most
    :data:`INIT_PAIR_MAX_GAP_S` apart (empty without the ``scenario`` and ``t_s`` columns)."""
    if not {"scenario", "t_s"} <= set(errors.columns):
        return np.zeros(0)
    out = []
    for _, g in errors.sort_values(["scenario", "t_s"]).groupby("scenario", sort=False):
        t = g["t_s"].to_numpy(np.float64)
        c = noise.corrected_span_px(g["span_meas_px"].to_numpy(np.float64))
        close = np.diff(t) <= INIT_PAIR_MAX_GAP_S + 1e-9
        r = c[1:] / c[:-1]
        out.append(np.maximum(r, 1.0 / r)[close])
    return np.concatenate(out) if out else np.zeros(0)


def _tuned_declarations(out: Path, suite, method: str) -> dict:
    """Per encounter of ``suite`` rendered in ``out``: (role, dataset, detections declared at the tuned point),
    the benchmark's own selection (thresholds from the tune frames only)."""
    from vsaa.dataset import Dataset

    from .benchmark import _tuned_thresholds
    from .io import read_detections
    from .metrics import MetricOptions, classify_candidates, select, truth_table

    items = [it for it in suite.items if (out / "datasets" / it.name / "groundtruth.csv").is_file()
             and (out / "detections" / method / f"{it.name}.csv").is_file()]
    if not items:
        raise ValueError(f"out: {out} holds no dataset with {method} detections (run `vsaa benchmark` first)")
    dsets = {it.name: Dataset.open(out / "datasets" / it.name) for it in items}
    truths = {it.name: truth_table(dsets[it.name]) for it in items}
    dets = {it.name: classify_candidates(truths[it.name], read_detections(out / "detections" / method / f"{it.name}.csv"),
                                         MetricOptions()) for it in items}
    tune = [it for it in items if it.role == "tune"]
    # no tune frame, no tuned point: the detector's own declarations (as the benchmark scores such a suite)
    thr = (_tuned_thresholds([dets[it.name] for it in tune], sum(len(truths[it.name]) for it in tune), 1e-4)
           if tune else None)
    res = {}
    for it in items:
        if it.kind == "encounter":
            d = dets[it.name].copy()
            d["detected"] = select(d, thr)
            res[it.name] = (it.role, dsets[it.name], d)
    return res


def mirror_comparison(decl: dict) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The two mirror choices of :func:`measurements_from_detections` side by side, per encounter.

    Parameters
    ----------
    decl : dict
        name -> (role, dataset, detections declared at the tuned point), as :func:`_tuned_declarations` gives.

    Returns
    -------
    frames : DataFrame
        Per measured frame and choice: ``scenario, role, mirror, frame, span_meas_px, span_true_px,
        log_span_ratio`` (the window's frames where it mirrored have ``mirrored`` True).
    chain : DataFrame
        Per encounter and choice, :func:`run_chain`'s detection-fed row (``median_range_err_pct``, ``tracked``,
        ...) with ``gt_same_frames_err_pct``, the ground-truth-tips chain on the same frames.
    """
    from evaluation.tracking.io import dataset_inputs

    frames, chain = [], []
    for name, (role, ds, d) in decl.items():
        if not d["detected"].any():
            continue
        gt = ds.groundtruth.sort_values("frame").set_index("frame")
        inp = dataset_inputs(ds)
        if inp.x_true is None:
            raise ValueError(f"decl: {name}: {ds.root} has no intruder ground truth (a flyover?)")
        windows = _window_results(ds, d)      # extracted once; both choices read the same windows
        mirrored = np.array([not isinstance(r, str) and r.ok and bool(np.isfinite(r.unmirrored_left_uv).all())
                             for r in windows[2]])
        for choice in MIRROR_CHOICES:
            o = ChainOptions(mirror=choice)
            meas, reasons = _measurements_from_windows(windows, o.min_trusted_span_px, choice)
            ok = np.isfinite(meas.z[:, 2])
            f = meas.frame[ok]
            true = np.hypot(gt.loc[f, "right_u"] - gt.loc[f, "left_u"], gt.loc[f, "right_v"] - gt.loc[f, "left_v"])
            frames.append(pd.DataFrame({"scenario": name, "role": role, "mirror": choice, "frame": f,
                                        "mirrored": mirrored[ok], "span_meas_px": meas.z[ok, 2],
                                        "span_true_px": true.to_numpy(np.float64),
                                        "log_span_ratio": np.log(meas.z[ok, 2] / true.to_numpy(np.float64))}))
            rows = {r["source"]: r for r in _chain_rows(ds, o, inp, meas, reasons)}
            det = rows["detections"]
            chain.append({"scenario": name, "role": role, "mirror": choice, **det,
                          "gt_same_frames_err_pct": rows["groundtruth_tips_same_frames"]["median_range_err_pct"]})
    if not frames:
        raise ValueError("decl: no encounter has a declared detection")
    return pd.concat(frames, ignore_index=True), pd.DataFrame(chain)


def mirror_summary(frames: pd.DataFrame, chain: pd.DataFrame) -> str:
    """:func:`mirror_comparison`'s figures as a markdown table, tune and judge apart (tune decides)."""
    note = ("Encounters with a declared detection at the tuned point; tune decides, judge is reported. The chain "
            "figures are medians over the tracked encounters of each one's median range error.")
    head = ("| role | mirror | frames measured | mirrored by the window | rms log span ratio | spans > 1.3x | "
            "spans < 1/1.3x | chain median range error % (median over tracked) | ratio to gt tips, same frames | "
            "tracked |")
    lines = [note, "", head, "|---|---|---|---|---|---|---|---|---|---|"]
    for role in ("tune", "judge"):
        for choice in MIRROR_CHOICES:
            fr = frames[(frames["role"] == role) & (frames["mirror"] == choice)]
            ch = chain[(chain["role"] == role) & (chain["mirror"] == choice)]
            if not len(fr):
                continue
            lr = fr["log_span_ratio"].to_numpy(float)
            tr = ch[ch["tracked"].astype(bool)]
            e, g = tr["median_range_err_pct"].median(), tr["gt_same_frames_err_pct"].median()
            lines.append(f"| {role} | {choice} | {len(fr)} | {int(fr['mirrored'].sum())} | "
                         f"{np.sqrt(np.mean(lr ** 2)):.3f} | {np.mean(lr > np.log(1.3)):.1%} | "
                         f"{np.mean(lr < -np.log(1.3)):.1%} | {e:.2f} | {e / g:.2f} | {len(tr)}/{len(ch)} |")
    per = ("| scenario | role | frames measured | mirrored by the window | chain median range error %: window | "
           "history | gt tips, same frames (window's) |")
    lines += ["", per, "|---|---|---|---|---|---|---|"]
    nfr = frames[frames["mirror"] == "window"].groupby("scenario")["mirrored"].agg(["size", "sum"])
    by = chain.set_index(["scenario", "mirror"])
    for name, role in (chain[["scenario", "role"]].drop_duplicates()
                       .sort_values(["role", "scenario"], ascending=[False, True]).itertuples(index=False)):
        cells = []
        for choice in MIRROR_CHOICES[::-1]:   # window, then history
            r = by.loc[(name, choice)]
            cells.append(f"{r['median_range_err_pct']:.2f}" if bool(r["tracked"]) else "not tracked")
        g = by.loc[(name, "window")]
        cells.append(f"{g['gt_same_frames_err_pct']:.2f}" if bool(g["tracked"]) else "-")
        n, k = (nfr.loc[name, "size"], nfr.loc[name, "sum"]) if name in nfr.index else (0, 0)
        lines.append(f"| {name} | {role} | {n} | {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _camera_label(camera) -> str:
    """The preset a camera is (``vsaa.camera.preset_of``), else a label of its own that no committed file has
    (a scaled or overridden preset is not the preset: its calibration must not overwrite the preset's)."""
    from vsaa.camera import preset_of

    return preset_of(camera) or f"{camera.name} {camera.width_px}x{camera.height_px} {camera.hfov_deg:g} deg"


#: ``calibrate --write`` without a PATH: the camera's committed file (:data:`CHAIN_NOISE_FILES`).
_COMMITTED = Path("<the camera's committed file>")


def main(argv=None) -> int:
    """``python -m evaluation.detection.chain calibrate OUT [--suite S] [--method M] [--camera NAME] [--exclude
    NAME ...] [--write [PATH]]``: the noise of the automatic measurements measured on the tune encounters of one camera in a
    benchmark folder (JSON on stdout; the per-frame errors of every encounter, judge and other cameras included
    for reporting only, to ``OUT/chain_errors.csv``). ``--write`` also writes the noise with its provenance to
    PATH (default: the camera's committed file in :data:`CHAIN_NOISE_FILES`, which the chain's users read),
    atomically.

    ``python -m evaluation.detection.chain mirror OUT [--suite S] [--method M]``: :func:`mirror_comparison` on
    the same declarations; ``OUT/mirror.md`` (also on stdout), ``OUT/mirror_frames.csv``, ``OUT/mirror_chain.csv``.

    ``python -m evaluation.detection.chain spans OUT [--suite S] [--method M]``: :func:`span_ratio_table` of every
    encounter's measured frames (tune and judge, every camera, each with its committed calibration's bias);
    ``OUT/span_ratio_by_encounter.csv`` and its markdown (:func:`span_ratio_summary`) on stdout."""
    from .suite import load_suite

    ap = argparse.ArgumentParser(prog="python -m evaluation.detection.chain")
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("calibrate", help="measure ChainNoise on the tune encounters of a benchmark folder")
    c.add_argument("out", type=Path, help="a `vsaa benchmark` --out folder (datasets/, detections/)")
    c.add_argument("--suite", type=Path, default=Path("datasets/suite"))
    c.add_argument("--method", default="sztaki_confirmed")
    c.add_argument("--camera", default=None, metavar="NAME",
                   help="measure on the tune encounters of this camera (its preset name, e.g. wvga_70, hd1080_50); "
                        "default: the one camera of the tune encounters (several: name one)")
    c.add_argument("--exclude", nargs="+", default=(), metavar="NAME",
                   help="tune encounters left out of the calibration (named in its provenance). Frames seen from "
                        "behind need no such help: they are left out of the per-frame noise and measure the tail "
                        "fraction by their true aspect (calibrate_noise)")
    c.add_argument("--init-ratio-quantile", type=float, default=None, metavar="Q",
                   help="also measure the track confirmation's span ratio (ChainNoise.init_span_ratio_max) as this "
                        "quantile of consecutive tune spans' ratios (e.g. 0.95); default: off, as committed")
    c.add_argument("--write", nargs="?", type=Path, const=_COMMITTED, default=None, metavar="PATH",
                   help="also write the measured noise with its provenance to PATH (default: the camera's committed "
                        "file, evaluation/detection/chain_noise.json for wvga_70, chain_noise_hd1080_50.json for "
                        "hd1080_50, which the chain and `vsaa track` read)")
    m = sub.add_parser("mirror", help="the window's mirror choice against the last spans' ('history'), "
                                      "per frame and through the chain, tune and judge apart")
    m.add_argument("out", type=Path, help="a `vsaa benchmark` --out folder (datasets/, detections/)")
    m.add_argument("--suite", type=Path, default=Path("datasets/suite"))
    m.add_argument("--method", default="sztaki_confirmed")
    sp = sub.add_parser("spans", help="the window's span over the truth per encounter and span bin (tune and judge, "
                                      "for the record; nothing is measured or chosen from it)")
    sp.add_argument("out", type=Path, help="a `vsaa benchmark` --out folder (datasets/, detections/)")
    sp.add_argument("--suite", type=Path, default=Path("datasets/suite"))
    sp.add_argument("--method", default="sense")
    argv = list(sys.argv[1:] if argv is None else argv)
    a = ap.parse_args(argv)
    try:
        return _main(a, argv, load_suite)
    except ValueError as exc:   # bad input: one line naming it, as `vsaa` does
        print(f"python -m evaluation.detection.chain {a.cmd}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:   # an unwritable OUT or --write PATH: name the path, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"python -m evaluation.detection.chain {a.cmd}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2


def _main(a, argv, load_suite) -> int:
    from datetime import UTC, datetime

    decl = _tuned_declarations(a.out, load_suite(a.suite), a.method)
    if a.cmd == "mirror":
        frames, chain = mirror_comparison(decl)
        frames.to_csv(a.out / "mirror_frames.csv", index=False)
        chain.to_csv(a.out / "mirror_chain.csv", index=False)
        text = mirror_summary(frames, chain)
        (a.out / "mirror.md").write_text(text)
        sys.stdout.write(text)
        return 0
    errs, cameras = [], {}
    for name, (role, ds, d) in decl.items():
        if d["detected"].any():
            cam = _camera_label(ds.camera)
            errs.append(measurement_errors(ds, d).assign(scenario=name, role=role, camera=cam))
            cameras.setdefault(cam, ds.camera)
    if not errs:
        raise ValueError(f"out: no encounter in {a.out} has a declared {a.method} detection")
    e = pd.concat(errs, ignore_index=True)
    if a.cmd == "spans":
        table = span_ratio_table(e, noise={cam: calibrated_chain_noise(c) for cam, c in cameras.items()})
        table.to_csv(a.out / "span_ratio_by_encounter.csv", index=False)
        sys.stdout.write(span_ratio_summary(table))
        return 0
    e.to_csv(a.out / "chain_errors.csv", index=False)
    tune_names = sorted(e.loc[e["role"] == "tune", "scenario"].unique())
    unknown = [n for n in a.exclude if n not in tune_names]
    if unknown:
        raise ValueError(f"--exclude: {unknown} are not tune encounters with declared {a.method} detections in "
                         f"{a.out}; those are {tune_names}")
    tune = e[(e["role"] == "tune") & ~e["scenario"].isin(list(a.exclude))]
    if tune.empty:
        raise ValueError(f"suite: no tune encounter of {a.suite} has declared {a.method} detections in {a.out}; the "
                         "noise is measured on tune encounters only (the per-frame errors are in chain_errors.csv)")
    cams = sorted(tune["camera"].unique())
    camera = a.camera
    if camera is None:
        if len(cams) > 1:
            raise ValueError(f"--camera: the tune encounters in {a.out} are of several cameras {cams}; name one "
                             "(each camera is calibrated on its own)")
        camera = cams[0]
    elif camera not in cams:
        raise ValueError(f"--camera: {camera!r} has no tune encounter with declared {a.method} detections in "
                         f"{a.out}; cameras there: {cams}")
    tune = tune[tune["camera"] == camera]
    noise = calibrate_noise(tune, init_ratio_quantile=a.init_ratio_quantile)
    n_in, n_out = (int(m.sum()) for m in seen_from_behind(tune, noise.tail_cone_deg))
    behind = (f"; seen from behind: {n_out} frames left out of the noise, {n_in} of them (inside "
              f"{noise.tail_cone_deg[0]:g} deg of the track) measured tail_span_fraction" if n_out else "")
    if a.write is not None:
        path = a.write
        if path == _COMMITTED:
            if camera not in CHAIN_NOISE_FILES:
                raise ValueError(f"--write: camera {camera!r} has no committed calibration file (those of "
                                 f"{sorted(CHAIN_NOISE_FILES)}); give a PATH")
            path = CHAIN_NOISE_FILES[camera]
        when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        names = sorted(tune["scenario"].unique())
        write_chain_noise(noise, path, method=a.method, camera=camera, tune_frames=len(tune),
                          measured=f"{when} calibration, tune encounters only ({', '.join(names)})"
                          + (f"; left out: {', '.join(sorted(a.exclude))}" if a.exclude else "") + behind,
                          benchmark=str(a.out), command=shlex.join(["python", "-m", "evaluation.detection.chain",
                                                                    *argv]))
    json.dump({"method": a.method, "camera": camera, "tune_frames": len(tune), "noise": asdict(noise)}, sys.stdout,
              indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
