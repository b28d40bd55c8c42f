"""Encounter-level evaluation of the tracker on the encounter suite (issue 14) [reconstructed].

For every encounter scenario of a suite (``docs/suite_format.md``; ``datasets/suite/suite.toml``) and every
measurement source, run the EKF (or the size-free method) and compare with the scenario's float64 truth:

- per step: range, time-to-CPA and miss-distance errors, NEES (6 dof) and NIS (3 dof);
- per encounter: those errors per range bin, ANEES / ANIS against their 95 % chi-square bands over the
  Monte Carlo runs, and the **alert outcome**: an encounter whose true path enters the NMAC volume
  (500 ft horizontal, 100 ft vertical) must be alerted at least ``alert_lead_s`` = 12.5 s before CPA
  (the human-pilot response time of the FAA's collision-avoidance guidance); any other must not be
  alerted. An encounter with too few measurements is ``not_tracked`` and says so.

Measurement sources (:data:`SOURCES`):

``gt_tips`` / ``gt_tips_wing``
    The ground-truth wingtips of the scenario model (no render needed), rounded to pixel centres;
    centroid = midpoint of the rounded tips, size = their distance. The intruder's attitude jitter is the
    scenario's. ``gt_tips`` uses the plain size model ``fx b / range``; ``gt_tips_wing`` the wing model
    with alpha and its own sigma (:mod:`.alpha_noise`).
``bauer``
    The size-free method of Bauer et al. (2019) (:func:`.monocular.sliding_monocular_rays`) on the same
    rounded tips: relative position and velocity in wingspans, turned into metres with the nominal 11 m
    only to compare with the NMAC volume.
``auto_tips``
    The automatic chain on rendered frames (``evaluation.tracking.io.measurements_from_frames``: the
    direction engineer's wingtip extraction), when the scenario's dataset has frames; the wing model.
``auto_det:<method>``
    The automatic chain detection + wingtips: a detector's candidates (``vsaa detect`` CSV of the
    benchmark), the wingtips extracted inside each frame's best declared detection window
    (:func:`evaluation.detection.chain.measurements_from_detections`; a frame whose window gives no
    trustworthy tips is a missed measurement); the wing model with alpha from those tips. The truth (and
    the closest approach) is the rendered dataset's own scenario (``metadata.json``).

Monte Carlo: the ground-truth sources run ``runs`` seeds per encounter (the scenario's seed + k: new
intruder attitude jitter, acceleration noise and own turbulence); rendered data is one run.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import chi2

from vsaa.camera import Camera
from vsaa.scenario import Scenario, load_scenario, plan_frames

from .alpha_noise import AlphaNoiseOptions, alpha_with_sigma
from .ekf import TrackerOptions
from .risk import FT_M, RiskOptions, closest_approach, nmac_within_horizon
from .rounding import RoundingOptions
from .track import run_tracker

log = logging.getLogger("vsaa.track")

__all__ = [
    "RANGE_BINS_M",
    "SOURCES",
    "TUNED_ALERT_RULES",
    "TUNED_SETTINGS",
    "EncounterEvalOptions",
    "EncounterTruth",
    "SuiteEntry",
    "alerts_from_p",
    "auto_chain_noise",
    "broadside_span_ratio",
    "dataset_truth",
    "encounter_truth",
    "evaluate_encounter",
    "evaluate_run",
    "load_suite",
    "outcome",
    "risk_options",
    "track_measurements",
    "tuned_options",
]

NMAC_H_M = 500 * FT_M
NMAC_V_M = 100 * FT_M
RANGE_BINS_M = (0.0, 250.0, 500.0, 1000.0, 2000.0, np.inf)
SOURCES = ("gt_tips", "gt_tips_wing", "bauer", "auto_tips", "auto_det")
_RATE_HZ_MAX = 1000.0
_VERTICAL_SIGMA_MPS = 3.0  # TrackerOptions.intruder_vertical_sigma_mps's default, which the benchmark keeps


@dataclass(frozen=True, kw_only=True)
class EncounterEvalOptions:
    """Options of the encounter-level evaluation.

    Parameters
    ----------
    runs : int
        Monte Carlo seeds per encounter for the ground-truth sources (>= 1; default 10).
    extend_to_cpa : bool
        Extend the ground-truth sources' frames (same start and step) up to ``stop_before_cpa_s`` before
        the CPA when the scenario's own path lasts that long (default True): the rendered plan may end
        far out, but the alert question is about the last 20 s.
    stop_before_cpa_s : float
        Last frame this long before CPA (default 1 s).
    accel_psd_m2ps3 : float
        The filter's white-noise acceleration PSD; None = as ``process_noise`` says.
    process_noise : {'scenario', 'fixed'}
        Where the PSD comes from when ``accel_psd_m2ps3`` is None. 'scenario' (default): the scenario's own
        intruder noise (``accel_noise_mps2^2 / 100 Hz``) with a floor of ``accel_psd_floor``: a filter matched
        to each encounter's truth, the textbook setting of a consistency test. 'fixed': ``accel_psd_floor`` for
        every encounter, the scenario's noise never read: one setting for all intruders, what a filter in flight
        can know (tracking README, twelfth pass). 'imm': an interacting multiple model of a quiet
        (``accel_psd_floor``) and a manoeuvring (``accel_psd_manoeuvre``) constant-velocity filter
        (``TrackerOptions.accel_psd_models_m2ps3``); the scenario's noise is not read either.
    accel_psd_manoeuvre : float
        The manoeuvring model's PSD with ``process_noise = 'imm'`` (default 0.0025 m^2/s^3, the single PSD the
        tune encounters chose for 'fixed').
    accel_psd_floor : float
        With ``process_noise = 'fixed'``: the PSD of every encounter (the tune choice, :data:`TUNED_SETTINGS`:
        0.0025 m^2/s^3 of 1e-5 ... 0.01, twelfth pass). With 'scenario': the floor under the scenario's own noise.
        Default 1e-5 m^2/s^3: the floor chosen on the suite's tune encounters by `vsaa track-benchmark
        --accel-psd-floor 0.00001 0.00003 0.0001 0.0004 0.001 0.0025` (2026-12-24, ninth pass; 0.0025 from
        2026-12-23, 0.01 before; evaluation/tracking/README.md). It only acts where the scenario's own intruder
        noise is below it: the suite's intruders fly either with 0.5 m/s^2 (0.0025 m^2/s^3, above every
        candidate) or with none, and for those the filter then assumes a velocity held to ~0.02 m/s over 30 s.
    attitude_sigma_deg : float
        Intruder roll/yaw jitter assumed by alpha's noise model (default 1 deg; the suite's wind jitter).
    alpha_inflation : float
        :class:`~.alpha_noise.AlphaNoiseOptions` inflation (default 1.5).
    size_sigma_rel : float
        Relative size noise added to the rounding noise with ``size_noise_model = 'relative'`` (default 0.02:
        the 1 deg attitude jitter changes the projected span by up to ~2 % of the span).
    size_noise_model : {'relative', 'attitude'}
        The size's attitude-jitter noise: 'relative' (default) ``size_sigma_rel`` of the span, white;
        'attitude' the first-order change of the projected span under ``attitude_sigma_deg`` of roll and yaw
        at the state's geometry, with the jitter's correlation time (``RoundingOptions.size_jitter``; needs
        ``rounding_model = 'tips'``). On the suite's jitter-only encounters the span's frame-to-frame jitter
        is 0.02-0.7 % of the span (two seeds' spans compared), far under the flat 2 %.
    noise_scale : float
        Factor on the rounding sigmas of centroid and size (``vsaa track-benchmark --noise-scales`` picks it
        on the tune encounters). Default 1: the rounding itself, now that its frame-to-frame correlation is
        modelled (``decorrelation_max_s``); the earlier 1.5-2 stood in for that correlation.
    alert_probability, alert_persistence_s : float
        The alert rule (:class:`~.risk.RiskOptions`): p(NMAC) >= p for >= the persistence.
    horizon_s : float
        Look-ahead of p(NMAC) (default 30 s).
    risk_samples : int
        Monte Carlo samples of p(NMAC) per step (default 300).
    alert_lead_s : float
        An NMAC must be alerted at least this long before CPA (default 12.5 s).
    min_measurements : int
        Fewer measured frames than this: the encounter is ``not_tracked`` (default 5).
    mono_window_s : float
        Sliding window of the size-free method (default 3 s).
    wingspan_m : float
        The trackers' prior wingspan (default 11 m, the published Cessna 172 figure; SPEC §3 keeps it so
        even when the truth is the c172p mesh's 11.27 m).
    wingspan_sigma_m : float
        > 0: the wingspan is a *consider* parameter of the filter with this sigma (default 0.35 m: a user
        knows the type, not the exact span; see ``TrackerOptions.wingspan_consider``); 0: a known
        parameter (then a 2.5 % span error is an unmodelled bias).
    wingspan_model : {'consider', 'state'}
        With ``wingspan_sigma_m > 0``: 'consider' (default) keeps the span a Schmidt consider parameter (never
        updated, its sigma always in the range covariance); 'state' estimates it (the 7-state filter,
        ``TrackerOptions.wingspan_consider=False``), so its sigma can shrink where own manoeuvres make the
        range observable from the bearings. NEES is over position and velocity in either case (6 dof, the
        marginal ``P[:6, :6]``, which carries the span's share of the range uncertainty).
    iterated_wingspan : bool
        'state' with the damped iterated update on every step (``TrackerOptions.iterated_wingspan``; default
        False: the plain EKF update, relinearised where it is far from linear, below).
    relinearise_threshold : float
        'state': ``TrackerOptions.relinearise_threshold`` (default 1; ``inf`` = the plain EKF update always, as
        in the fourth pass).
    intruder_speed_sigma_mps : float
        Per-axis sigma of the zero-mean prior of the intruder's horizontal ground velocity (default 40 m/s;
        ``TrackerOptions.intruder_speed_sigma_mps`` says why).
    prior_draw : {'fixed', 'random'}
        'fixed' (default): every Monte Carlo run starts from the deployed prior (wingspan ``wingspan_m``,
        intruder velocity zero): the errors of that prior's *mean*, the same in every run of an encounter, do
        not average over the runs, so the per-encounter ANEES band (independent runs) tests the filter
        conditionally on this one encounter's truth. 'random': the textbook Monte Carlo consistency test
        (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4: each run's initial estimate drawn from the filter's own
        prior around the truth): each run's prior wingspan is ``b_true + wingspan_sigma_m * N(0, 1)`` and its
        prior intruder velocity ``v_true + N(0, diag(s^2, s^2, 3^2))``, ``s = intruder_speed_sigma_mps``.
    alpha_max_sigma_deg : float
        Alpha with a larger sigma is treated as uninformative (default 15 deg: beyond it the rounding
        lattice and the jitter make alpha's errors far from Gaussian, and many of them, correlated, were
        seen to pull the heading off).
    alpha_min_interval_s : float
        At most one alpha update per this interval (default 0.5 s: the jitter's correlation time).
    reinit_after_gated : int
        Re-initialise a track after this many consecutive gated measurements (default 5).
    plain_size_model : {'broadside', 'range'}
        The size model of ``gt_tips`` / ``auto_det`` and the base the wing model blends with. Default
        'broadside' (the wing perpendicular to the line of sight, projected through the pinhole): SPEC §7.3's
        ``fx b / range`` drops the perspective's off-axis stretch, 1/cos^2 of the angle off axis, which was
        the main cause of the 15 % range errors and ANEES of 30+ on the oblique encounters (tracking.md).
    size_rounding_factor : float
        Rounding sigma of the size in units of ``noise_scale / sqrt(12)`` px: sqrt(2) (default) = the two tips'
        rounding errors independent (the lattice phase is drawn per run, ``random_lattice_phase``); 2 = opposed
        (a wing centred on a pixel boundary).
    random_lattice_phase : bool
        Draw the pixel lattice's sub-pixel phase per Monte Carlo run (default True; see
        :func:`tips_measurements`). Off, the suite's head-on encounters sit on a pixel boundary of the centre
        column in every run: the runs then share one rounding pattern and are not independent samples for
        the ANEES band.
    decorrelation_max_s : float
        Pixel rounding is a sawtooth, correlated over the time the image takes to move one pixel: each
        measurement's rounding variance is multiplied by that correlation length in frames, at most this
        long and at most the track's age (:func:`~.track.run_tracker` ``decorrelation_max``). Default 10 s;
        0 = white rounding noise.
    rounding_model : {'tips', 'centroid'}
        How that correlation length is found. 'tips' (default): the exact sawtooth correlation of the two
        tips' rounding errors, each tip moving with the re-predicted track and jittering with the intruder's
        attitude (:mod:`~.rounding`); 'centroid': the first model, ``1 / d`` frames with ``d`` the centroid's
        (or the size's) own predicted per-frame motion, which counts a still centroid as frozen even while
        its tips move (conservative on the straight head-on / overtaking / oblique encounters).
    aspect_noise : bool
        The plain size model's centroid carries the aspect noise of a wing of unknown direction (the tip
        midpoint's offset from the model's centroid, ~1 px inside 100 m, a slowly varying bias; see
        :func:`~.track.run_tracker` ``aspect_noise``); the wing model its base's share. Default True (issue
        14, fifth pass: the converging NMAC's horizontal cross-range was +5 sigma off inside 150 m without it).
    aspect_size_noise : bool
        The wing model's base share of the size carries the wing's unknown foreshortening while the heading is
        not known (``TrackerOptions.aspect_size_noise``, :func:`~.ekf.aspect_size_msd_px2`). Default True,
        chosen on the tune encounters (issue 14, eighth pass; `vsaa track-benchmark --no-aspect-size-noise`
        to compare).
    attitude_tau_s : float
        Correlation time of the intruder's attitude jitter assumed by the 'tips' model (default 0.5 s, the
        scenario model's ``jitter_tau_s``).
    sources : tuple of str
        Which sources to run (subset of :data:`SOURCES`; ``auto_*`` only where data exist).
    auto_noise : {'chain', 'tips'}
        The measurement noise the tracker is told for the automatic sources (``auto_tips``, ``auto_det``).
        'chain' (default): the automatic chain's own, measured on tune encounters and committed
        per camera (``evaluation/detection/chain_noise*.json``, :func:`evaluation.detection.chain.calibrated_chain_noise`):
        centroid sigma, size sigma per span, alpha sigma per span (the larger of it and the tips' model), no
        rounding correlation (the window's tips are not rounded ground truth), and its span bias taken off
        the measured spans. 'tips': the ground-truth
        tips' rounding model, as before 2026-12-23 (it tells the filter the automatic tips are as good as
        rounded ground truth; kept to compare).
    auto_noise_scale : float
        With ``auto_noise = 'chain'``: every standard deviation of that measured noise multiplied by this
        (``ChainNoise.scaled``; default 1: the calibration as measured). The calibration's sigmas are the
        window's per-frame scatter; its errors are correlated from frame to frame (a fragment or a long wing
        lasts several frames), which a white-noise filter counts as independent, so it is overconfident
        (auto_det ANEES 8-61 on the suite at 1). `vsaa track-benchmark --auto-noise-scales` chooses it on the
        tune encounters' auto_det ANEES (:data:`TUNED_SETTINGS`), per camera.
    auto_noise_scale_by_camera : tuple of (str, float)
        ``(camera preset name, scale)`` pairs that override ``auto_noise_scale`` for that camera's datasets
        (:meth:`auto_noise_scale_for`; default none). The window's errors last longer at one resolution than at
        another (tracking README, eleventh pass: 1.5 at 752x480 / 70 deg, 4 at 1920x1080 / 50 deg).
    auto_span_scale_sigma : float
        With the chain's noise (``auto_det``, ``auto_tips``): an encounter-level relative sigma of the measured
        span's scale, flown as a wider wingspan prior, ``hypot(wingspan_sigma_m, wingspan_m * s)`` (default 0:
        none). The window's span error has a part shared by every frame of an encounter, which no per-frame
        sigma represents: the visible fraction of the wing (~0.6 seen from behind on both overtakings, 0.93-1.15
        elsewhere; detection README, "Seen from behind"). In the span model the wingspan and that fraction are
        one factor, so the wingspan state carries it, and own manoeuvres can observe it. Measured, not chosen
        (tracking README, thirteenth pass): it rescues the tune overtaking, and costs the head-on NMAC.
    seed : int
        Seed of the risk Monte Carlo.
    """

    runs: int = 10
    extend_to_cpa: bool = True
    stop_before_cpa_s: float = 1.0
    accel_psd_m2ps3: float | None = None
    process_noise: str = "scenario"
    accel_psd_floor: float = 1e-5
    accel_psd_manoeuvre: float = 0.0025
    attitude_sigma_deg: float = 1.0
    alpha_inflation: float = 1.5
    size_sigma_rel: float = 0.02
    size_noise_model: str = "relative"
    noise_scale: float = 1.0
    alert_probability: float = 0.3
    alert_persistence_s: float = 1.0
    horizon_s: float = 30.0
    risk_samples: int = 300
    alert_lead_s: float = 12.5
    min_measurements: int = 5
    mono_window_s: float = 3.0
    wingspan_m: float = 11.0
    wingspan_sigma_m: float = 0.35
    wingspan_model: str = "consider"
    iterated_wingspan: bool = False
    relinearise_threshold: float = 1.0
    intruder_speed_sigma_mps: float = 40.0
    prior_draw: str = "fixed"
    alpha_max_sigma_deg: float = 15.0
    alpha_min_interval_s: float = 0.5
    reinit_after_gated: int = 5
    plain_size_model: str = "broadside"
    size_rounding_factor: float = float(np.sqrt(2.0))
    random_lattice_phase: bool = True
    decorrelation_max_s: float = 10.0
    rounding_model: str = "tips"
    attitude_tau_s: float = 0.5
    aspect_noise: bool = True
    aspect_size_noise: bool = True
    sources: tuple = SOURCES
    auto_noise: str = "chain"
    auto_noise_scale: float = 1.0
    auto_noise_scale_by_camera: tuple = ()
    auto_span_scale_sigma: float = 0.0
    seed: int = 0

    def __post_init__(self):
        if self.auto_noise not in ("chain", "tips"):
            raise ValueError(f"auto_noise: {self.auto_noise!r} is not allowed; expected 'chain' or 'tips'")
        pairs = self.auto_noise_scale_by_camera
        ok_pairs = isinstance(pairs, tuple) and all(
            isinstance(p, tuple) and len(p) == 2 and isinstance(p[0], str) and isinstance(p[1], (int, float))
            and not isinstance(p[1], bool) and np.isfinite(p[1]) and p[1] > 0 for p in pairs)
        if not ok_pairs or len({p[0] for p in pairs}) != len(pairs):
            raise ValueError(f"auto_noise_scale_by_camera: {pairs!r} is not allowed; expected a tuple of (camera "
                             "preset name, finite scale > 0) pairs, one per camera")
        if not (isinstance(self.runs, int) and 1 <= self.runs <= 1000):
            raise ValueError(f"runs: {self.runs!r} is not allowed; expected an integer in [1, 1000]")
        bad = [s for s in self.sources if s not in SOURCES]
        if bad:
            raise ValueError(f"sources: {bad} are not known; allowed: {', '.join(SOURCES)}")
        if self.rounding_model not in ("tips", "centroid"):
            raise ValueError(f"rounding_model: {self.rounding_model!r} is not allowed; expected 'tips' or "
                             "'centroid'")
        if self.wingspan_model not in ("consider", "state"):
            raise ValueError(f"wingspan_model: {self.wingspan_model!r} is not allowed; expected 'consider' or 'state'")
        if self.size_noise_model not in ("relative", "attitude"):
            raise ValueError(f"size_noise_model: {self.size_noise_model!r} is not allowed; expected 'relative' or "
                             "'attitude'")
        if self.size_noise_model == "attitude" and self.rounding_model != "tips":
            raise ValueError("size_noise_model: 'attitude' needs rounding_model = 'tips' (it uses the tips' geometry)")
        if self.process_noise not in ("scenario", "fixed", "imm"):
            raise ValueError(f"process_noise: {self.process_noise!r} is not allowed; expected 'scenario', 'fixed' or "
                             "'imm'")
        if self.prior_draw not in ("fixed", "random"):
            raise ValueError(f"prior_draw: {self.prior_draw!r} is not allowed; expected 'fixed' or 'random'")
        if not (isinstance(self.intruder_speed_sigma_mps, (int, float)) and np.isfinite(self.intruder_speed_sigma_mps)
                and self.intruder_speed_sigma_mps > 0):
            raise ValueError(f"intruder_speed_sigma_mps: {self.intruder_speed_sigma_mps!r} is not allowed; expected a "
                             "finite number > 0 (m/s)")
        if self.plain_size_model not in ("broadside", "range"):
            raise ValueError(f"plain_size_model: {self.plain_size_model!r} is not allowed; expected 'broadside' or "
                             "'range'")
        for name in ("stop_before_cpa_s", "accel_psd_floor", "attitude_sigma_deg", "size_sigma_rel",
                     "decorrelation_max_s", "auto_span_scale_sigma"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number >= 0")
        for name in ("horizon_s", "alert_lead_s", "mono_window_s", "wingspan_m", "noise_scale",
                     "size_rounding_factor", "attitude_tau_s", "auto_noise_scale", "accel_psd_manoeuvre"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number > 0")
        if not 0 < self.alert_probability <= 1:
            raise ValueError(f"alert_probability: {self.alert_probability!r} is not allowed; expected 0 < p <= 1")
        if not (isinstance(self.min_measurements, int) and self.min_measurements >= 2):
            raise ValueError(f"min_measurements: {self.min_measurements!r} is not allowed; expected an integer >= 2")

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}

    def auto_noise_scale_for(self, camera) -> float:
        """The chain-noise inflation for a camera (a ``vsaa.camera.Camera``): the entry of
        ``auto_noise_scale_by_camera`` for the preset it is (``vsaa.camera.preset_of``: a preset scaled or with
        its size or field of view overridden is none, as for its chain noise), else ``auto_noise_scale``."""
        from vsaa.camera import preset_of

        return float(dict(self.auto_noise_scale_by_camera).get(preset_of(camera), self.auto_noise_scale))


# The filter settings `vsaa track-benchmark` chose on the tune encounters where the code's defaults differ
# (tracking README, fourth pass: the wingspan as a state, the size's attitude noise; the ninth pass's floor
# 1e-5 m^2/s^3 is the default already; eleventh pass: the chain's noise x 1.5 for the automatic sources on
# their 752x480 tune encounters' auto_det:sense ANEES, x 4 on the 1920x1080 tune crossing's, `make
# track-benchmark` and `make track-benchmark-hd`; twelfth pass: one process noise for every intruder, 0.0025
# m^2/s^3 of the candidates 1e-5 ... 0.01, as a filter in flight cannot read each scenario's own intruder noise).
# `make track-benchmark` offers them among its candidates.
TUNED_SETTINGS = {"wingspan_model": "state", "size_noise_model": "attitude", "process_noise": "fixed",
                  "accel_psd_floor": 0.0025, "auto_noise_scale": 1.5, "auto_noise_scale_by_camera": (("hd1080_50", 2.0),)}


#: The alert rule (p(NMAC) threshold, persistence in s) that `vsaa track-benchmark` chose on the suite's tune
#: encounters for the deployed sources (tracking README, twelfth pass): the wing model on tips rounded to pixels,
#: and the detection chain (``auto_det:sense``). `vsaa track`'s default ``--filter tuned`` alerts by them. The
#: thirteenth pass's tune overtaking (a third tune NMAC) moved the wing model's from (0.1, 2 s) to (0.2, 0.5 s): both
#: alert all 12 tune NMAC runs in time with no bad outcome; the tie goes to the longer median warning (34.0 s).
#: On 2026-12-25, with every tune figure re-derived on one render (the chain's calibration included), the detection
#: chain's rule moved from (0.1, 1 s), which scores -1 there (a false alert), to (0.2, 0.5 s): score 0 (the
#: overtaking NMAC in time, the head-on NMAC late), no false alert, the longest median warning of the ties.
#: Later on 2026-12-25, with the chain's calibration measured again at `sense`'s new operating point (the cloudy tune
#: head-on among its encounters), both rules score 0 on tune and (0.1, 1 s) has the longer median warning (22.9 s
#: against 22.7 s), so the tie-break moves it back (tracking README, "The chain's calibration at the cloud point").
#: On 2026-12-25 evening the tune half gained a cloudy converging that passes 35.5 m above (5 m outside the NMAC
#: volume's 100 ft): the wing model's (0.2, 0.5 s) now has 5 bad outcomes on tune (none before; score 7), and the
#: tune choice is (0.5, 0.5 s): every tune NMAC run in time, no bad outcome, and the longest warning of the rules
#: that do so (32.1 s) (tracking README, "A near miss 5 m outside the volume"). The chain's rule stays.
TUNED_ALERT_RULES = {"gt_tips_wing": (0.5, 0.5), "auto_det": (0.1, 1.0)}


def tuned_options(**overrides) -> EncounterEvalOptions:
    """:class:`EncounterEvalOptions` with the tracking benchmark's tune choice (:data:`TUNED_SETTINGS`), then
    ``overrides`` (its fields; an unknown one raises ``TypeError`` naming it, a bad value ``ValueError``).

    The detection benchmark's chain (``evaluation.detection.chain.ChainOptions.tracker``) flies this tracker, so
    that its figures and the tracking benchmark's are of one filter."""
    return EncounterEvalOptions(**{**TUNED_SETTINGS, **overrides})


# ------------------------------------------------------------------------------------------------------
# suite
@dataclass(frozen=True)
class SuiteEntry:
    """One encounter scenario of a suite: ``name``, ``role`` (tune / judge), ``tags``, ``path``, ``scenario``."""

    name: str
    role: str
    tags: tuple
    path: Path
    scenario: Scenario


def load_suite(path) -> tuple[str, list[SuiteEntry]]:
    """Read a suite file with the detection benchmark's loader; return its name and its encounter entries.

    The format is the one of :func:`evaluation.detection.suite.load_suite` (``evaluation/detection/README.md``);
    flyovers are skipped: they have no intruder to track. Scenarios are taken as written, without the suite's
    render overrides (tracking from ground truth does not render).

    Raises
    ------
    ValueError
        Naming the file, the key, the value and what is allowed.
    """
    from evaluation.detection.suite import load_suite as load_detection_suite

    suite = load_detection_suite(path)
    entries = [SuiteEntry(it.name, it.role, tuple(it.tags), Path(it.scenario_path), load_scenario(it.scenario_path))
               for it in suite.items if it.kind == "encounter"]
    if not entries:
        raise ValueError(f"{suite.path}: no encounter scenarios (role tune or judge, kind encounter)")
    return suite.name, entries


# ------------------------------------------------------------------------------------------------------
# truth
@dataclass(frozen=True)
class EncounterTruth:
    """Per-frame truth of one encounter run (K frames) and its closest approach.

    Attributes
    ----------
    t_s : (K,) ndarray
    frame : (K,) int ndarray
    R_cam_from_world : (K, 3, 3) ndarray
    own_vel_ned_mps : (K, 3) ndarray
        Camera (INS) velocity, the filter's input.
    x_true : (K, 6) ndarray
        Wing midpoint relative to the camera centre, and its velocity (NED).
    tips_uv : (K, 2, 2) ndarray
        Exact projected wingtips (NaN where not visible).
    span_px, elevation_deg, alpha_true_deg : (K,) ndarray
    t_cpa_s, miss_m, miss_horizontal_m, miss_vertical_m : float
        Sampled (100 Hz) closest approach of the camera and the wing midpoint, extrapolated at constant
        velocity if it lies beyond the own path's end.
    nmac : bool
        The true path enters the NMAC cylinder (500 ft, +-100 ft).
    camera : Camera
    info : dict
    """

    t_s: np.ndarray
    frame: np.ndarray
    R_cam_from_world: np.ndarray
    own_vel_ned_mps: np.ndarray
    x_true: np.ndarray
    tips_uv: np.ndarray
    span_px: np.ndarray
    elevation_deg: np.ndarray
    alpha_true_deg: np.ndarray
    t_cpa_s: float
    miss_m: float
    miss_horizontal_m: float
    miss_vertical_m: float
    nmac: bool
    camera: Camera
    info: dict = field(default_factory=dict)


def _aircraft(scenario):
    """The intruder geometry whose wingtips are the ground truth (SPEC §3: the c172p mesh or the nominal one)."""
    return scenario.intruder.aircraft()


def _cpa_from_plan(plan):
    """Closest approach of the 100 Hz own camera centre and intruder wing midpoint."""
    own, intr = plan.own, plan.intruder
    mid_body = _aircraft(plan.scenario).wing_midpoint_body_m()
    _, t_cw = own.cam_from_world_all(plan.mount)
    R_cw, _ = own.cam_from_world_all(plan.mount)
    C = -np.einsum("nji,nj->ni", R_cw, t_cw)
    mid = intr.pos_ned_m + np.einsum("nij,j->ni", intr.R_world_from_body, mid_body)
    rel = mid - C
    d = np.linalg.norm(rel, axis=1)
    i = int(np.argmin(d))
    inside = (np.hypot(rel[:, 0], rel[:, 1]) < NMAC_H_M) & (np.abs(rel[:, 2]) < NMAC_V_M)
    v_rel = intr.vel_ned_mps[-1] - own.vel_ned_mps[-1]
    nmac = bool(inside.any())
    if i == len(d) - 1:  # still closing at the end of the own path: extrapolate at constant velocity
        tc, _ = closest_approach(rel[-1], v_rel)
        t_cpa = float(own.t_s[-1] + tc)
        m = rel[-1] + v_rel * float(tc)
        nmac = nmac or bool(nmac_within_horizon(rel[-1], v_rel, NMAC_H_M, NMAC_V_M, 3600.0))
    else:
        t_cpa, m = float(own.t_s[i]), rel[i]
    return t_cpa, float(np.linalg.norm(m)), float(np.hypot(m[0], m[1])), float(abs(m[2])), nmac


def encounter_truth(scenario: Scenario, *, seed: int | None = None, extend_to_cpa: bool = True,
                    stop_before_cpa_s: float = 1.0) -> EncounterTruth:
    """Truth of one run of an encounter scenario from the pure-Python scenario model (no render).

    Parameters
    ----------
    scenario : Scenario
        ``kind = "encounter"``.
    seed : int or None
        Overrides the scenario's seed (Monte Carlo runs).
    extend_to_cpa : bool
        Add frames (same step) until ``stop_before_cpa_s`` before the CPA, within the own path's duration.
    """
    if scenario.kind != "encounter":
        raise ValueError(f"scenario: {scenario.name!r} is kind {scenario.kind!r}; expected 'encounter'")
    sc = scenario if seed is None else scenario.with_overrides(seed=int(seed))
    plan = plan_frames(sc)
    t_cpa, miss, mh, mv, nmac = _cpa_from_plan(plan)
    if extend_to_cpa:
        f = sc.frames
        dt = f.step / sc.own.rate_hz
        t_last = min(t_cpa - stop_before_cpa_s, sc.own.duration_s)
        count = int(np.floor((t_last - f.start_s) / dt + 1e-9)) + 1
        if count > f.count:
            sc = sc.with_overrides(frames={"count": count})
            plan = plan_frames(sc)
    gt = plan.groundtruth
    idx = plan.sample_index
    R_cw = np.array([c.R for c in plan.cam_from_world])
    C = np.array([c.inverse().t for c in plan.cam_from_world])
    intr = plan.intruder
    mid = intr.pos_ned_m[idx] + np.einsum("nij,j->ni", intr.R_world_from_body[idx],
                                          _aircraft(sc).wing_midpoint_body_m())
    # camera-centre velocity: body velocity (the lever arm is zero in the suite; see CameraMount)
    v_own = plan.own.vel_ned_mps[idx]
    x_true = np.concatenate([mid - C, intr.vel_ned_mps[idx] - v_own], axis=1)
    tips = gt[["left_u", "left_v", "right_u", "right_v"]].to_numpy(dtype=np.float64, copy=True).reshape(-1, 2, 2)
    vis = gt["left_visible"].to_numpy(bool) & gt["right_visible"].to_numpy(bool)
    tips[~vis] = np.nan
    keep = plan.t_s <= t_cpa - stop_before_cpa_s + 1e-9
    if not keep.any():
        keep[:] = True
    return EncounterTruth(plan.t_s[keep], gt["frame"].to_numpy()[keep], R_cw[keep], v_own[keep], x_true[keep],
                          tips[keep], gt["span_px"].to_numpy(dtype=float)[keep],
                          gt["elevation_deg"].to_numpy(dtype=float)[keep],
                          gt["alpha_true_deg"].to_numpy(dtype=float)[keep], t_cpa, miss, mh, mv, nmac,
                          plan.camera, {"seed": sc.seed, "frames_planned": scenario.frames.count,
                                        "frames_used": int(keep.sum()),
                                        "accel_noise_mps2": sc.intruder.accel_noise_mps2,
                                        "true_wingspan_m": float(_aircraft(sc).wingspan_m),
                                        "attitude_jitter_deg": sc.intruder.attitude_jitter_deg})


def broadside_span_ratio(truth: EncounterTruth) -> np.ndarray:
    """True image span over the ``broadside`` model's span at the true position, per frame, (K,) (NaN where a
    tip is not visible).

    1 where the plain (broadside) size model is exact; below 1 by the foreshortening that the wing model
    (heading from the track) exists to correct: the most the wing model can gain over the plain one (issue 14,
    "better where the wing is seen obliquely"). The wingspan is the truth's own (``info["true_wingspan_m"]``).
    """
    from .ekf import broadside_direction_world, measurement_function

    b = float(truth.info.get("true_wingspan_m", 11.0))
    out = np.full(len(truth.t_s), np.nan)
    for i in np.flatnonzero(np.isfinite(truth.span_px)):
        p = truth.x_true[i, :3]
        w = broadside_direction_world(p)
        if w is None:
            continue
        s_b = measurement_function(np.r_[p, 0.0, 0.0, 0.0], truth.R_cam_from_world[i], truth.camera, b,
                                   wing_dir_world=w)[2]
        out[i] = truth.span_px[i] / s_b
    return out


def tips_measurements(tips_uv, lattice_offset_px=None):
    """Rounded tips -> ``z = [u, v, size]`` (centroid = midpoint of the rounded tips) and the rounded tips.

    ``lattice_offset_px`` (2,): the pixel lattice's sub-pixel phase, ``round(tips + o) - o`` (None = 0). The
    Monte Carlo runs draw it per run: a real encounter's phase is arbitrary, while the suite's head-on
    encounters sit exactly on a pixel boundary of the centre column, where every run would round alike
    (centroid error 0, span error twice a tip's) and the runs would not be independent samples.
    """
    off = np.zeros(2) if lattice_offset_px is None else np.asarray(lattice_offset_px, dtype=np.float64).reshape(2)
    t = np.round(np.asarray(tips_uv, dtype=np.float64) + off) - off
    z = np.column_stack([t.mean(axis=1), np.linalg.norm(t[:, 1] - t[:, 0], axis=1)])
    bad = ~np.all(np.isfinite(z), axis=1) | (z[:, 2] <= 0)
    z[bad] = np.nan
    t[bad] = np.nan
    return z, t


# ------------------------------------------------------------------------------------------------------
# alerts
def alerts_from_p(t_s, p_nmac, probability: float, persistence_s: float) -> np.ndarray:
    """Alert flags: ``p_nmac >= probability`` held continuously for ``persistence_s`` (NaN = below)."""
    t = np.asarray(t_s, dtype=np.float64)
    p = np.nan_to_num(np.asarray(p_nmac, dtype=np.float64), nan=-1.0)
    out = np.zeros(len(t), bool)
    since = None
    for k in range(len(t)):
        if p[k] >= probability:
            since = t[k] if since is None else since
            out[k] = t[k] - since >= persistence_s - 1e-9
        else:
            since = None
    return out


def outcome(nmac: bool, tracked: bool, ttc_first_alert_s: float, lead_s: float) -> str:
    """Alert outcome of one run.

    ``not_tracked`` (too few measurements), NMAC: ``true_alert`` (first alert >= ``lead_s`` before CPA),
    ``late_alert`` (alerted, but later), ``missed_alert``; no NMAC: ``false_alert`` or ``correct_no_alert``.
    """
    if not tracked:
        return "not_tracked"
    alerted = np.isfinite(ttc_first_alert_s)
    if nmac:
        if not alerted:
            return "missed_alert"
        return "true_alert" if ttc_first_alert_s >= lead_s - 1e-9 else "late_alert"
    return "false_alert" if alerted else "correct_no_alert"


# ------------------------------------------------------------------------------------------------------
# sources
def risk_options(o: EncounterEvalOptions) -> RiskOptions:
    """The alert rule, horizon and p(NMAC) sampling of ``o`` as the risk assessor's options (one place for the
    benchmark's runs, :func:`track_measurements` and `vsaa track`)."""
    return RiskOptions(horizon_s=o.horizon_s, alert_probability=o.alert_probability,
                       alert_persistence_s=o.alert_persistence_s, n_samples=o.risk_samples, seed=o.seed)


def _tracker_options(o: EncounterEvalOptions, truth: EncounterTruth, z) -> tuple[TrackerOptions, np.ndarray]:
    b_prior, v_prior = o.wingspan_m, (0.0, 0.0, 0.0)
    if o.prior_draw == "random":  # textbook MC: the prior's mean drawn around the truth, per run (one draw per seed)
        rng = np.random.default_rng([int(truth.info.get("seed", 0)), 15])
        k0 = int(np.argmax(np.isfinite(np.asarray(z)[:, 0])))
        v_true = truth.x_true[k0, 3:6] + truth.own_vel_ned_mps[k0]
        b_prior = float(truth.info.get("true_wingspan_m", o.wingspan_m)) + o.wingspan_sigma_m * rng.standard_normal()
        v_prior = tuple(float(c) for c in v_true + rng.standard_normal(3) * np.array([o.intruder_speed_sigma_mps] * 2
                                                                                    + [_VERTICAL_SIGMA_MPS]))
    q = o.accel_psd_m2ps3
    models = ()
    if q is None and o.process_noise == "fixed":
        q = o.accel_psd_floor          # one PSD for every intruder: the scenario's own noise is not read
    elif q is None and o.process_noise == "imm":
        q, models = o.accel_psd_manoeuvre, (float(o.accel_psd_floor), float(o.accel_psd_manoeuvre))
    elif q is None:
        q = max(truth.info.get("accel_noise_mps2", 0.0) ** 2 / 100.0, o.accel_psd_floor)
    rounding = o.noise_scale / np.sqrt(12.0)
    # centroid = mean of two rounded tips: 1/24 px^2 per axis when their rounding errors are independent;
    # size = their distance: the difference of the two errors, 1/6 px^2 when independent, up to 1/3 px^2
    # when opposed (a wing centred on a pixel boundary: every head-on encounter of the suite, where the
    # span's error is twice one tip's and the centroid's is zero). ``size_rounding_factor`` 2 = opposed.
    sig_uv = rounding / np.sqrt(2.0)
    sig_sr = rounding * o.size_rounding_factor
    topt = TrackerOptions(alpha_init_max_sigma_deg=min(10.0, o.alpha_max_sigma_deg), wingspan_m=b_prior,
                          intruder_velocity_prior_ned_mps=v_prior,
                          wingspan_sigma_m=o.wingspan_sigma_m, wingspan_consider=o.wingspan_model == "consider",
                          iterated_wingspan=o.iterated_wingspan, relinearise_threshold=o.relinearise_threshold,
                          aspect_size_noise=bool(o.aspect_size_noise),
                          intruder_speed_sigma_mps=o.intruder_speed_sigma_mps,
                          accel_psd_m2ps3=q, accel_psd_models_m2ps3=models,
                          sigma_uv_px=sig_uv, sigma_size_px=sig_sr)
    size = np.asarray(z)[:, 2]
    rel = o.size_sigma_rel if o.size_noise_model == "relative" else 0.0
    sig_s = np.sqrt(sig_sr**2 + (rel * np.nan_to_num(size)) ** 2)
    return topt, sig_s


def _decorrelation_factor(t_s, o: EncounterEvalOptions) -> float:
    """``decorrelation_max_s`` in frames of this sequence (>= 1; 1 = white rounding noise)."""
    if o.decorrelation_max_s <= 0 or len(t_s) < 2:
        return 1.0
    return max(1.0, o.decorrelation_max_s / float(np.median(np.diff(t_s))))


def auto_chain_noise(camera, o: EncounterEvalOptions, chain_noise=None):
    """The noise the automatic sources' tracker is told for a camera: ``chain_noise`` (a
    ``evaluation.detection.chain.ChainNoise``) or, with ``o.auto_noise = 'chain'``, the committed calibration of
    the camera; inflated by ``o.auto_noise_scale_for(camera)``. None with ``auto_noise = 'tips'`` and no
    ``chain_noise`` (the rounded tips' model). `vsaa track-benchmark`'s ``auto_*`` sources, the detection
    chain and `vsaa track --detections` all take it from here."""
    noise = chain_noise
    if noise is None and o.auto_noise == "chain":
        from evaluation.detection.chain import calibrated_chain_noise

        noise = calibrated_chain_noise(camera)
    k = o.auto_noise_scale_for(camera)
    return noise if noise is None or k == 1.0 else noise.scaled(k)


def _run_ekf(truth, z, tips, o: EncounterEvalOptions, *, size_model: str, risk: RiskOptions, chain_noise=None):
    """The tracker on one measurement sequence. ``chain_noise`` (a ``ChainNoise``): the automatic chain's
    measured noise replaces the rounded-tips model (``EncounterEvalOptions.auto_noise``), and its span bias is
    taken off the measured spans (``ChainNoise.corrected_z``)."""
    if chain_noise is not None:
        z = chain_noise.corrected_z(z)
    topt, sig_s = _tracker_options(o, truth, z)
    alpha = alpha_sig = None
    if size_model == "wing" and tips is not None:
        aw = alpha_with_sigma(tips, truth.R_cam_from_world, truth.camera.K,
                              AlphaNoiseOptions(attitude_sigma_deg=o.attitude_sigma_deg, wingspan_m=o.wingspan_m,
                                                inflation=o.alpha_inflation, max_sigma_deg=o.alpha_max_sigma_deg))
        alpha, alpha_sig = aw.alpha_rad, aw.sigma_rad
    rounding = (RoundingOptions(attitude_sigma_deg=o.attitude_sigma_deg, attitude_tau_s=o.attitude_tau_s,
                                size_jitter=o.size_noise_model == "attitude") if o.rounding_model == "tips" else None)
    decorrelation = _decorrelation_factor(truth.t_s, o)
    if chain_noise is not None:
        kw = chain_noise.tracker_kwargs(np.asarray(z)[:, 2], topt)
        topt, sig_s = kw["options"], kw["sigma_size_px"]
        if o.auto_span_scale_sigma > 0:   # the span's encounter-level scale error, carried by the wingspan state
            topt = replace(topt, wingspan_sigma_m=float(np.hypot(topt.wingspan_sigma_m,
                                                                 topt.wingspan_m * o.auto_span_scale_sigma)))
        if alpha_sig is not None:  # the window's alpha is no better than either model says
            alpha_sig = np.fmax(alpha_sig, kw["alpha_sigma_rad"])
            alpha_sig = np.where(alpha_sig > np.radians(o.alpha_max_sigma_deg), np.inf, alpha_sig)
        rounding, decorrelation = None, 1.0
    chain_kw = {}
    if chain_noise is not None:   # the window's share of the span seen from behind, the track confirmation
        from evaluation.detection.chain import CHAIN_TRACKER_KEYS

        chain_kw = {k: kw[k] for k in CHAIN_TRACKER_KEYS}
    out = run_tracker(truth.t_s, z, truth.R_cam_from_world, truth.camera, own_vel_ned_mps=truth.own_vel_ned_mps,
                      alpha_rad=alpha, alpha_sigma_rad=alpha_sig, sigma_size_px=sig_s, size_model=size_model, **chain_kw,
                      alpha_min_interval_s=o.alpha_min_interval_s, reinit_after_gated=o.reinit_after_gated,
                      wing_base=o.plain_size_model, decorrelation_max=decorrelation, options=topt,
                      rounding=rounding, aspect_noise=o.aspect_noise, risk_options=risk)
    return out, alpha_sig


def track_measurements(t_s, z, tips_uv, R_cam_from_world, camera: Camera, own_vel_ned_mps,
                       o: EncounterEvalOptions, *, automatic: bool, chain_noise=None):
    """The tracking benchmark's filter on one measured sequence, as a system would fly it (`vsaa track`).

    The same code path as the benchmark's ``gt_tips_wing`` source (``automatic`` False: tips rounded to
    pixels, their rounding and attitude noise model) or ``auto_det`` (``automatic`` True: the chain's measured
    noise and span bias, :func:`auto_chain_noise`), with the wing size model; nothing of the truth is read.

    Parameters
    ----------
    t_s : (N,) ndarray
    z : (N, 3) ndarray
        ``[u_px, v_px, span_px]`` per frame (NaN row: missed).
    tips_uv : (N, 2, 2) ndarray or None
        The tips the measurements come from (alpha and its sigma); None: the wing model without alpha.
    R_cam_from_world : (N, 3, 3) ndarray
    camera : vsaa.camera.Camera
    own_vel_ned_mps : (N, 3) ndarray
    o : EncounterEvalOptions
        Its filter and alert settings (e.g. :func:`tuned_options`). The process noise must not come from a
        scenario (``process_noise`` 'fixed' or 'imm', or ``accel_psd_m2ps3`` set) and the prior must be the deployed
        one (``prior_draw = 'fixed'``): a ``ValueError`` naming the option otherwise.
    automatic : bool
    chain_noise : evaluation.detection.chain.ChainNoise or None
        With ``automatic``: the noise the filter is told (None: the camera's committed calibration, inflated
        as ``o`` says).

    Returns
    -------
    out : evaluation.tracking.track.TrackOutput
    alpha_sigma_rad : (N,) ndarray or None
    noise : ChainNoise or None
        The chain noise flown (automatic only).
    """
    if o.accel_psd_m2ps3 is None and o.process_noise == "scenario":
        raise ValueError(f"process_noise: {o.process_noise!r} reads each scenario's own intruder noise, which a "
                         "measured sequence does not have; expected 'fixed' or 'imm' (or accel_psd_m2ps3 set)")
    if o.prior_draw != "fixed":
        raise ValueError(f"prior_draw: {o.prior_draw!r} draws the prior around the truth; expected 'fixed'")
    t_s = np.asarray(t_s, dtype=np.float64)
    n = len(t_s)
    nan = np.full(n, np.nan)
    seq = EncounterTruth(t_s, np.arange(n), np.asarray(R_cam_from_world, float), np.asarray(own_vel_ned_mps, float),
                         np.full((n, 6), np.nan), np.full((n, 2, 2), np.nan) if tips_uv is None else tips_uv,
                         nan, nan, nan, np.nan, np.nan, np.nan, np.nan, False, camera, {})
    risk = risk_options(o)
    noise = auto_chain_noise(camera, o, chain_noise) if automatic else None
    out, alpha_sig = _run_ekf(seq, np.asarray(z, float), tips_uv, o, size_model="wing", risk=risk, chain_noise=noise)
    return out, alpha_sig, noise


def _bauer(truth, z, o: EncounterEvalOptions):
    """Size-free relative state (wingspans) -> metres with the nominal span; per-step deterministic NMAC."""
    from .monocular import sliding_monocular_rays

    cam = truth.camera
    rays = np.stack([(z[:, 0] - cam.cx) / cam.fx_px, (z[:, 1] - cam.cy) / cam.fy, np.ones(len(z))], -1)
    d = np.einsum("nji,nj->ni", truth.R_cam_from_world, rays)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    res = sliding_monocular_rays(truth.t_s, d, z[:, 2], cam.fx_px, window_s=o.mono_window_s)
    n = len(z)
    rng_m, tcpa, miss, p = (np.full(n, np.nan) for _ in range(4))
    for k, r in enumerate(res):
        if r.position_over_b is None or not np.isfinite(z[k, 2]):
            continue
        pos, vel = r.position_over_b * o.wingspan_m, r.velocity_over_b * o.wingspan_m
        rng_m[k] = np.linalg.norm(pos)
        tc, ms = closest_approach(pos, vel)
        tcpa[k], miss[k] = float(tc), float(ms)
        p[k] = float(nmac_within_horizon(pos, vel, NMAC_H_M, NMAC_V_M, o.horizon_s))
    return rng_m, tcpa, miss, p


def _steps_frame(truth, z, src, run, rng_m, rng_sd, tcpa, miss, p, nees, nis, extra=None):
    tr = np.linalg.norm(truth.x_true[:, :3], axis=1)
    ttc_true = truth.t_cpa_s - truth.t_s
    _, miss_true_now = closest_approach(truth.x_true[:, :3], truth.x_true[:, 3:6])
    df = pd.DataFrame({
        "source": src, "run": run, "step": np.arange(len(truth.t_s)), "t_s": truth.t_s, "ttc_true_s": ttc_true,
        "true_range_m": tr, "span_px": truth.span_px, "elevation_deg": truth.elevation_deg,
        "alpha_true_deg": truth.alpha_true_deg, "measured": np.isfinite(z[:, 0]),
        "range_m": rng_m, "range_sigma_m": rng_sd, "range_err_pct": 100 * (rng_m - tr) / tr,
        "tcpa_s": tcpa, "ttc_err_s": tcpa - ttc_true, "miss_m": miss, "true_miss_m": truth.miss_m,
        "true_miss_now_m": miss_true_now, "miss_err_m": miss - truth.miss_m, "p_nmac": p, "nees": nees, "nis": nis,
        "broadside_ratio": broadside_span_ratio(truth)})
    for k, v in (extra or {}).items():
        df[k] = v
    return df


def evaluate_run(truth: EncounterTruth, source: str, run: int, o: EncounterEvalOptions, *, z=None, tips=None,
                 source_label: str | None = None, chain_noise=None):
    """One source on one run: the per-step table (see :func:`evaluate_encounter`).

    ``chain_noise`` (an ``evaluation.detection.chain.ChainNoise``): the noise an automatic source (``auto_*``)
    is told, instead of the committed calibration that ``o.auto_noise = 'chain'`` loads (ignored for the
    ground-truth sources)."""
    label = source_label or source
    if z is None:
        z, tips = tips_measurements(truth.tips_uv)
    risk = risk_options(o)
    n = len(truth.t_s)
    if int(np.isfinite(z[:, 0]).sum()) < o.min_measurements:
        nan = np.full(n, np.nan)
        return _steps_frame(truth, z, label, run, nan, nan, nan, nan, nan, nan, nan)
    if source == "bauer":
        rng_m, tcpa, miss, p = _bauer(truth, z, o)
        nan = np.full(n, np.nan)
        return _steps_frame(truth, z, label, run, rng_m, nan, tcpa, miss, p, nan, nan)
    size_model = "wing" if source in ("gt_tips_wing", "auto_tips", "auto_det") else o.plain_size_model
    noise = None
    if source.startswith("auto_"):
        noise = auto_chain_noise(truth.camera, o, chain_noise)
    out, alpha_sig = _run_ekf(truth, z, tips if size_model == "wing" else None, o, size_model=size_model, risk=risk,
                              chain_noise=noise)
    init = out.initialised
    e = out.x[:, :6] - truth.x_true
    nees = np.full(n, np.nan)
    if init.any():
        nees[init] = np.einsum("ni,nij,nj->n", e[init], np.linalg.inv(out.P[init][:, :6, :6]), e[init])
    extra = {"status": out.reason,
             "alpha_sigma_deg": np.degrees(alpha_sig) if alpha_sig is not None else np.nan,
             "alpha_status": out.alpha_status, "alpha_nis": out.alpha_nis, "heading_weight": out.heading_weight,
             **los_normalised_errors(truth.x_true, out.x[:, :6], out.P[:, :6, :6])}
    if out.mode_prob is not None:  # the IMM: the manoeuvring model's probability per step
        extra["p_manoeuvre"] = out.mode_prob[:, -1]
    if out.x.shape[1] == 7:  # the wingspan (state or consider parameter): estimate and sigma per step
        extra["wingspan_m"] = out.x[:, 6]
        extra["wingspan_sigma_m"] = np.sqrt(np.clip(out.P[:, 6, 6], 0.0, None))
    return _steps_frame(truth, z, label, run, out.range_m, out.range_sigma_m, out.tcpa_s, out.miss_m, out.p_nmac,
                        nees, out.nis, extra)


LOS_COMPONENTS = ("range", "cross_h", "cross_v", "range_rate", "cross_h_rate", "cross_v_rate")


def los_normalised_errors(x_true, x_est, P) -> dict:
    """Each state error over its own predicted sigma, in the true line-of-sight frame (range, horizontal and
    vertical cross-range, and their rates): ``{"z_<component>": (N,) ndarray}`` (NaN before initialisation).

    Where ANEES is off, this says which component's error the covariance misjudges (mean square ~1 when
    honest; a mean far from 0 is a bias), e.g. per range bin (:func:`component_table`).
    """
    x_true, x_est, P = (np.asarray(a, dtype=np.float64) for a in (x_true, x_est, P))
    p = x_true[:, :3]
    d = p / np.linalg.norm(p, axis=1, keepdims=True)
    a = np.cross(d, [0.0, 0.0, 1.0])
    na = np.linalg.norm(a, axis=1, keepdims=True)
    a = np.where(na > 1e-9, a / np.where(na > 1e-9, na, 1.0), [1.0, 0.0, 0.0])
    c = np.cross(d, a)
    T3 = np.stack([d, a, c], 1)  # (N, 3, 3): rows = range, horizontal cross, vertical cross
    e = x_est - x_true
    el = np.concatenate([np.einsum("nij,nj->ni", T3, e[:, :3]), np.einsum("nij,nj->ni", T3, e[:, 3:6])], 1)
    T = np.zeros((len(p), 6, 6))
    T[:, :3, :3] = T3
    T[:, 3:, 3:] = T3
    var = np.einsum("nij,njk,nik->ni", T, P, T)
    with np.errstate(invalid="ignore", divide="ignore"):
        zz = el / np.sqrt(var)
    return {f"z_{k}": zz[:, i] for i, k in enumerate(LOS_COMPONENTS)}


def component_table(steps: pd.DataFrame) -> pd.DataFrame:
    """Per encounter, source and true-range bin: mean square and mean of each line-of-sight component's
    normalised error (:func:`los_normalised_errors`) beside the ANEES: the per-component consistency."""
    cols = [f"z_{k}" for k in LOS_COMPONENTS]
    s = steps.dropna(subset=["nees"])
    if s.empty or not set(cols) <= set(s.columns):
        return pd.DataFrame()
    labels = [f"{int(a)}-{'inf' if not np.isfinite(b) else int(b)} m" for a, b in itertools.pairwise(RANGE_BINS_M)]
    s = s.assign(range_bin=pd.cut(s["true_range_m"], RANGE_BINS_M, labels=labels, right=False))
    rows = []
    for key, g in s.groupby(["encounter", "role", "source", "range_bin"], observed=True):
        r = dict(zip(("encounter", "role", "source", "range_bin"), key))
        r.update(steps=len(g), nees_mean=float(g.nees.mean()))
        for k in LOS_COMPONENTS:
            v = g[f"z_{k}"]
            r[f"ms_{k}"] = float(np.nanmean(v**2))
            r[f"mean_{k}"] = float(np.nanmean(v))
        rows.append(r)
    return pd.DataFrame(rows)


def run_summary(steps: pd.DataFrame, truth: EncounterTruth, o: EncounterEvalOptions, probability=None,
                persistence_s=None) -> dict:
    """Alert outcome and headline errors of one (source, run)."""
    pr = o.alert_probability if probability is None else probability
    ps = o.alert_persistence_s if persistence_s is None else persistence_s
    n_meas = int(steps["measured"].sum())
    tracked = n_meas >= o.min_measurements and bool(np.isfinite(steps["range_m"]).any())
    al = alerts_from_p(steps["t_s"], steps["p_nmac"], pr, ps)
    ttc_first = float(steps["ttc_true_s"].to_numpy()[np.argmax(al)]) if al.any() else np.nan
    return {"source": steps["source"].iloc[0], "run": int(steps["run"].iloc[0]), "nmac_truth": truth.nmac,
            "t_cpa_s": truth.t_cpa_s, "true_miss_m": truth.miss_m, "true_miss_horizontal_m": truth.miss_horizontal_m,
            "true_miss_vertical_m": truth.miss_vertical_m, "frames": len(steps), "measured_frames": n_meas,
            "ttc_first_frame_s": float(steps["ttc_true_s"].iloc[0]),
            "ttc_last_frame_s": float(steps["ttc_true_s"].iloc[-1]),
            "tracked": tracked, "alerted": bool(al.any()), "ttc_at_first_alert_s": ttc_first,
            "outcome": outcome(truth.nmac, tracked, ttc_first, o.alert_lead_s)}


# ------------------------------------------------------------------------------------------------------
def _dataset_scenario(ds, fallback: Scenario) -> Scenario:
    """The scenario the dataset was rendered from (its ``metadata.json``), else ``fallback``: a suite file may
    have changed since the render, and the closest approach must be the rendered encounter's."""
    from vsaa.scenario import parse_scenario

    data = ds.metadata.get("scenario")
    if not isinstance(data, dict):
        return fallback
    return parse_scenario(data, source=f"{ds.root}/metadata.json")


def dataset_truth(dataset, o: EncounterEvalOptions, scenario: Scenario | None = None):
    """Truth of a rendered encounter dataset's frames, as the tracking benchmark scores them.

    Parameters
    ----------
    dataset : vsaa.dataset.Dataset or path
        A rendered encounter (its own ``groundtruth.csv``; the closest approach from the scenario model it was
        rendered from, ``metadata.json``).
    o : EncounterEvalOptions
        ``stop_before_cpa_s``: frames later than that before CPA are dropped (as for every source).
    scenario : Scenario or None
        Used when the metadata holds no scenario (None: then a ``ValueError`` naming the dataset).

    Returns
    -------
    ds : vsaa.dataset.Dataset
    truth : EncounterTruth
        Over the kept frames.
    keep : (F,) bool ndarray
        Which of the dataset's frames (ground-truth order) are kept.
    """
    from vsaa.dataset import Dataset

    from .io import dataset_inputs

    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
    inp = dataset_inputs(ds)
    if inp.x_true is None:
        raise ValueError(f"dataset: {ds.root}: the dataset has no intruder ground truth")
    if scenario is None and not isinstance(ds.metadata.get("scenario"), dict):
        raise ValueError(f"dataset: {ds.root}: metadata.json holds no scenario (the closest approach comes from it)")
    full = encounter_truth(_dataset_scenario(ds, scenario), extend_to_cpa=False)
    gt = ds.groundtruth.sort_values("frame").reset_index(drop=True)
    tips = gt[["left_u", "left_v", "right_u", "right_v"]].to_numpy(dtype=np.float64, copy=True).reshape(-1, 2, 2)
    keep = inp.t_s <= full.t_cpa_s - o.stop_before_cpa_s + 1e-9
    tr = EncounterTruth(inp.t_s[keep], inp.frame[keep], inp.R_cam_from_world[keep], inp.cam_vel_ned_mps[keep],
                        inp.x_true[keep], tips[keep], gt["span_px"].to_numpy(float)[keep] if "span_px" in gt else
                        np.full(keep.sum(), np.nan), gt["elevation_deg"].to_numpy(float)[keep],
                        gt["alpha_true_deg"].to_numpy(float)[keep], full.t_cpa_s, full.miss_m,
                        full.miss_horizontal_m, full.miss_vertical_m, full.nmac, ds.camera,
                        {**full.info, "dataset": str(ds.root), "frames_rendered": len(gt)})
    return ds, tr, keep


def _auto_det_tips(ds, csv_path, keep):
    """Detector CSV -> wingtips inside each frame's best declared detection window
    (:func:`evaluation.detection.chain.measurements_from_detections`), restricted to ``keep``."""
    from evaluation.detection.chain import measurements_from_detections

    df = pd.read_csv(csv_path)
    need = {"frame", "u", "v", "size_px", "score", "detected"}
    if not need <= set(df.columns):
        raise ValueError(f"{csv_path}: detections need columns {sorted(need)}; found {list(df.columns)}")
    m, reasons = measurements_from_detections(ds, df)
    return m.z[keep], m.tips_uv[keep], [r for r, k in zip(reasons, keep) if k]


def evaluate_encounter(entry: SuiteEntry, o: EncounterEvalOptions, *, dataset_dir=None, detections=None):
    """All sources and runs of one encounter.

    Parameters
    ----------
    entry : SuiteEntry
    o : EncounterEvalOptions
    dataset_dir : Path or None
        The rendered dataset of this scenario (``auto_tips``), when it exists.
    detections : dict method -> Path, or None
        Detector CSVs of this dataset (``auto_det:<method>``).

    Returns
    -------
    steps : DataFrame
        One row per (source, run, step).
    runs : DataFrame
        One row per (source, run): truth, coverage, alert outcome.
    notes : list of str
        Sources that could not run and why.
    """
    steps, runs, notes = [], [], []
    gt_sources = [s for s in ("gt_tips", "gt_tips_wing", "bauer") if s in o.sources]
    for r in range(o.runs if gt_sources else 0):
        truth = encounter_truth(entry.scenario, seed=entry.scenario.seed + r, extend_to_cpa=o.extend_to_cpa,
                                stop_before_cpa_s=o.stop_before_cpa_s)
        off = (np.random.default_rng([entry.scenario.seed, r, 14]).uniform(-0.5, 0.5, 2) if o.random_lattice_phase
               else None)
        z, tips = tips_measurements(truth.tips_uv, off)
        for src in gt_sources:
            st = evaluate_run(truth, src, r, o, z=z, tips=tips)
            steps.append(st)
            runs.append(run_summary(st, truth, o))
    have_ds = dataset_dir is not None and (Path(dataset_dir) / "metadata.json").is_file()
    if "auto_tips" in o.sources:
        frames_ok = have_ds and any((Path(dataset_dir) / "frames").glob("*.png"))
        if not frames_ok:
            notes.append("auto_tips: no rendered frames for this scenario (run `vsaa benchmark` first)")
        else:
            from .io import measurements_from_frames
            try:  # a dataset still being rendered (frames missing) says so instead of stopping the suite
                ds, truth, keep = dataset_truth(dataset_dir, o, entry.scenario)
                m = measurements_from_frames(ds)
            except (ValueError, OSError, KeyError) as exc:
                notes.append(f"auto_tips: the rendered dataset could not be read ({exc})")
            else:
                st = evaluate_run(truth, "auto_tips", 0, o, z=m.z[keep], tips=m.tips_uv[keep])
                st["measurement_reason"] = np.where(np.isfinite(m.z[keep, 0]), "ok", "no_tips")
                steps.append(st)
                runs.append(run_summary(st, truth, o))
    if "auto_det" in o.sources:
        if not detections:
            notes.append("auto_det: no detector output for this scenario")
        elif not have_ds:
            notes.append("auto_det: detections given but no rendered dataset (its ground truth) beside them")
        else:
            try:
                ds, truth, keep = dataset_truth(dataset_dir, o, entry.scenario)
            except (ValueError, OSError, KeyError) as exc:
                notes.append(f"auto_det: the rendered dataset could not be read ({exc})")
                detections = {}
            for method, path in sorted(detections.items()):
                try:
                    z, tips, reasons = _auto_det_tips(ds, path, keep)
                except (ValueError, OSError, KeyError) as exc:
                    notes.append(f"auto_det:{method}: could not be read ({exc})")
                    continue
                st = evaluate_run(truth, "auto_det", 0, o, z=z, tips=tips, source_label=f"auto_det:{method}")
                st["measurement_reason"] = reasons
                steps.append(st)
                runs.append(run_summary(st, truth, o))
    steps_df = pd.concat(steps, ignore_index=True) if steps else pd.DataFrame()
    runs_df = pd.DataFrame(runs)
    for df in (steps_df, runs_df):
        if len(df):
            df.insert(0, "encounter", entry.name)
            df.insert(1, "role", entry.role)
            df.insert(2, "tags", ",".join(entry.tags))
    return steps_df, runs_df, notes


# ------------------------------------------------------------------------------------------------------
# tables
def consistency(steps: pd.DataFrame, col: str, dof: int) -> dict:
    """Per-step average of ``col`` over runs against the two-sided 95 % chi-square band (mean over steps)."""
    s = steps.dropna(subset=[col])
    if s.empty:
        return {"mean": np.nan, "lo95": np.nan, "hi95": np.nan, "frac_steps_inside": np.nan, "runs": 0}
    g = s.groupby("step")[col]
    m, n = g.mean(), g.count()
    lo, hi = chi2.ppf(0.025, dof * n) / n, chi2.ppf(0.975, dof * n) / n
    return {"mean": float(m.mean()), "lo95": float(lo.mean()), "hi95": float(hi.mean()),
            "frac_steps_inside": float(((m >= lo) & (m <= hi)).mean()), "runs": int(n.max())}


def range_bin_table(steps: pd.DataFrame) -> pd.DataFrame:
    """Median |range error| (%), |TTC error| (s), |miss error| (m) per encounter, source and true-range bin."""
    s = steps.copy()
    labels = [f"{int(a)}-{'inf' if not np.isfinite(b) else int(b)} m" for a, b in itertools.pairwise(RANGE_BINS_M)]
    s["range_bin"] = pd.cut(s["true_range_m"], RANGE_BINS_M, labels=labels, right=False)
    g = s.groupby(["encounter", "role", "source", "range_bin"], observed=True)
    return g.agg(steps=("step", "size"), measured=("measured", "mean"),
                 median_abs_range_err_pct=("range_err_pct", lambda v: float(np.nanmedian(np.abs(v))) if v.notna().any() else np.nan),
                 median_abs_ttc_err_s=("ttc_err_s", lambda v: float(np.nanmedian(np.abs(v))) if v.notna().any() else np.nan),
                 median_abs_miss_err_m=("miss_err_m", lambda v: float(np.nanmedian(np.abs(v))) if v.notna().any() else np.nan),
                 median_span_px=("span_px", "median")).reset_index()


def encounter_table(steps: pd.DataFrame, runs: pd.DataFrame, o: EncounterEvalOptions) -> pd.DataFrame:
    """One row per (encounter, source): errors, consistency, alert outcomes over the runs."""
    rows = []
    for (enc, src), st in steps.groupby(["encounter", "source"], sort=False):
        ru = runs[(runs.encounter == enc) & (runs.source == src)]
        big = st[(st.span_px >= 8) & st.measured]
        late = st[st.ttc_true_s <= 20.0]
        ne = consistency(st, "nees", 6)
        ni = consistency(st, "nis", 3)
        oc = ru["outcome"].value_counts()
        tracked = bool(ru["tracked"].any())

        def med(v):
            v = np.abs(v.to_numpy(dtype=float))
            return float(np.nanmedian(v)) if np.isfinite(v).any() else np.nan
        rows.append({
            "encounter": enc, "role": st.role.iloc[0], "tags": st.tags.iloc[0], "source": src, "runs": len(ru),
            "nmac_truth": bool(ru.nmac_truth.iloc[0]), "true_miss_m": float(ru.true_miss_m.iloc[0]),
            "true_miss_horizontal_m": float(ru.true_miss_horizontal_m.iloc[0]),
            "true_miss_vertical_m": float(ru.true_miss_vertical_m.iloc[0]),
            "ttc_first_frame_s": float(ru.ttc_first_frame_s.median()),
            "ttc_last_frame_s": float(ru.ttc_last_frame_s.median()),
            "span_px_range": f"{np.nanmin(st.span_px):.1f}-{np.nanmax(st.span_px):.1f}" if st.span_px.notna().any() else "",
            "measured_fraction": float(st.measured.mean()), "tracked": tracked,
            "median_abs_range_err_pct": med(st.range_err_pct),
            "median_abs_range_err_pct_span_ge8": med(big.range_err_pct) if len(big) else np.nan,
            "steps_span_ge8": len(big),
            "median_abs_ttc_err_s_last20s": med(late.ttc_err_s) if len(late) else np.nan,
            "median_abs_miss_err_m_last20s": med(late.miss_err_m) if len(late) else np.nan,
            "anees": ne["mean"], "anees_lo95": ne["lo95"], "anees_hi95": ne["hi95"],
            "anees_inside95": bool(ne["lo95"] <= ne["mean"] <= ne["hi95"]) if np.isfinite(ne["mean"]) else None,
            "anees_frac_steps_inside": ne["frac_steps_inside"],
            "anis": ni["mean"], "anis_lo95": ni["lo95"], "anis_hi95": ni["hi95"],
            "alpha_gated_fraction": float((st.get("alpha_status", pd.Series(dtype=object)) == "gated").mean())
            if "alpha_status" in st else np.nan,
            **{f"n_{k}": int(oc.get(k, 0)) for k in ("true_alert", "late_alert", "missed_alert", "false_alert",
                                                       "correct_no_alert", "not_tracked")},
            "median_ttc_at_first_alert_s": float(ru.ttc_at_first_alert_s.median()) if ru.alerted.any() else np.nan,
            "status": "tracked" if tracked else f"not tracked: {int(ru.measured_frames.max())} measured frames "
                                                f"(< {o.min_measurements})" + _why_missed(st)})
    return pd.DataFrame(rows)


def _why_missed(st: pd.DataFrame) -> str:
    """``; frames without a measurement: reason x count, ...`` for the automatic sources (else '')."""
    if "measurement_reason" not in st or st.measurement_reason.isna().all():
        return ""
    vc = st.loc[st.measurement_reason != "ok", "measurement_reason"].value_counts()
    return "; missed frames: " + ", ".join(f"{k} x{v}" for k, v in vc.items()) if len(vc) else ""


def confusion_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per source and role: NMAC runs alerted in time / late / missed, false alerts on the others."""
    rows = []
    for (src, role), r in runs.groupby(["source", "role"], sort=False):
        nm = r[r.nmac_truth]
        ok = r[~r.nmac_truth]
        rows.append({"source": src, "role": role, "nmac_runs": len(nm),
                     "true_alerts": int((nm.outcome == "true_alert").sum()),
                     "late_alerts": int((nm.outcome == "late_alert").sum()),
                     "missed_alerts": int((nm.outcome == "missed_alert").sum()),
                     "nmac_not_tracked": int((nm.outcome == "not_tracked").sum()),
                     "non_nmac_runs": len(ok), "false_alerts": int((ok.outcome == "false_alert").sum()),
                     "correct_no_alerts": int((ok.outcome == "correct_no_alert").sum()),
                     "non_nmac_not_tracked": int((ok.outcome == "not_tracked").sum()),
                     "median_ttc_at_first_alert_s_nmac": float(nm.ttc_at_first_alert_s.median())
                     if nm.alerted.any() else np.nan,
                     "min_ttc_at_first_alert_s_nmac": float(nm.ttc_at_first_alert_s.min())
                     if nm.alerted.any() else np.nan})
    return pd.DataFrame(rows)
