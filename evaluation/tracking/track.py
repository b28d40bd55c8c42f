"""Run the intruder EKF and the risk assessment over a measurement sequence [reconstructed].

:func:`run_tracker` is the one loop used by the ``vsaa track`` command and by the Monte Carlo study.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from vsaa.camera import Camera

from .ekf import (
    IntruderEKF,
    TrackerOptions,
    heading_sigma_rad,
    tail_span_scale,
    wing_direction_from_alpha,
    wing_direction_from_state,
)
from .risk import RiskAssessor, RiskOptions, closest_approach
from .rounding import (
    RoundingOptions,
    rounding_inflation,
    span_jitter_sd_px,
    tip_jitter_sd_px,
    tips_history_px,
)

__all__ = ["TrackOutput", "own_acceleration_inputs", "run_tracker"]


@dataclass(frozen=True)
class TrackOutput:
    """Per-step filter output (N steps).

    Attributes
    ----------
    t_s : (N,) ndarray
    x : (N, dim_x) ndarray
        Posterior state (NaN rows before initialisation; see ``reason``).
    P : (N, dim_x, dim_x) ndarray
    nis : (N,) ndarray
        NIS of the applied (or gated) update, NaN when there was none.
    updated : (N,) bool ndarray
        A measurement was applied (the initialising one counts).
    reason : list[str]
        ``"init"``, ``"reinit"`` (track dropped after gated measurements), ``"ok"``, ``"missed"``, ``"gated"``,
        ``"behind_camera"``, ``"bad_measurement"``, ``"not_initialised"``, ``"tentative"`` (a measurement held back
        until the next one confirms it: ``init_span_ratio_max``).
    range_m, range_sigma_m, tcpa_s, miss_m, p_nmac : (N,) ndarray
    alert : (N,) bool ndarray
        p_nmac >= ``alert_probability`` continuously for ``alert_persistence_s`` (RiskOptions).
    alpha_nis : (N,) ndarray
        NIS of the alpha update (1 dof; NaN where none was formed).
    alpha_status : list[str]
        ``"none"``, ``"init"``, ``"ok"``, ``"gated"``, ``"uninformative"``, ``"missed"``, ``"heading_undefined"``.
    heading_weight : (N,) ndarray
        Weight of the foreshortened wing in the ``"wing"`` size model (0 = plain model; NaN otherwise).
    mode_prob : (N, M) ndarray or None
        With an IMM bank (``TrackerOptions.accel_psd_models_m2ps3``, M models): each model's probability after
        the step (NaN before initialisation); None without one.
    """

    t_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    nis: np.ndarray
    updated: np.ndarray
    reason: list
    range_m: np.ndarray
    range_sigma_m: np.ndarray
    tcpa_s: np.ndarray
    miss_m: np.ndarray
    p_nmac: np.ndarray
    alert: np.ndarray
    alpha_nis: np.ndarray = None
    alpha_status: list = None
    heading_weight: np.ndarray = None
    mode_prob: np.ndarray = None

    @property
    def initialised(self) -> np.ndarray:
        return np.array([r not in ("not_initialised", "tentative") for r in self.reason])


def own_acceleration_inputs(t_s, own_vel_ned_mps=None, own_acc_ned_mps2=None) -> np.ndarray:
    """Own acceleration input of each interval k -> k+1, (N, 3) (the last row is unused).

    With velocities the input is ``(v[k+1] - v[k]) / dt`` (exact for the velocity change); otherwise the
    mean of the sampled accelerations at both ends; otherwise zero.
    """
    t = np.asarray(t_s, dtype=np.float64)
    n = len(t)
    u = np.zeros((n, 3))
    if n < 2:
        return u
    dt = np.diff(t)[:, None]
    if own_vel_ned_mps is not None:
        v = np.asarray(own_vel_ned_mps, dtype=np.float64)
        u[:-1] = np.diff(v, axis=0) / dt
    elif own_acc_ned_mps2 is not None:
        a = np.asarray(own_acc_ned_mps2, dtype=np.float64)
        u[:-1] = 0.5 * (a[1:] + a[:-1])
    return u


def _check_inputs(t, z, R):
    if t.ndim != 1 or len(t) == 0:
        raise ValueError(f"t_s: expected a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("t_s: times must be finite and strictly increasing")
    if z.shape != (len(t), 3):
        raise ValueError(f"z: expected shape ({len(t)}, 3) [u_px, v_px, size_px], got {z.shape}")
    if R.shape != (len(t), 3, 3):
        raise ValueError(f"R_cam_from_world: expected shape ({len(t)}, 3, 3), got {R.shape}")
    bad = np.isfinite(z[:, 2]) & (z[:, 2] <= 0)
    if np.any(bad):
        raise ValueError(f"z: size_px must be > 0 (row {int(np.argmax(bad))} has {z[np.argmax(bad), 2]!r})")


SIZE_MODELS = ("range", "broadside", "wing", "wing_alpha")


def _tip_rounding_factors(ekf, k, hist, t, R, v_own, own_disp, camera, ropt: RoundingOptions,
                          decorrelation_max: float) -> np.ndarray:
    """Rounding variance factors of ``[u, v, size]`` at step ``k`` from the tips' sawtooth correlation.

    The track's last measured frames (``hist``) are re-predicted from the current (prior) state: constant
    intruder velocity, the own displacement from its integrated velocity, so that ``p_j = p_k - v_i (t_k -
    t_j) + (o_k - o_j)``; the tips are projected with each frame's own attitude (own manoeuvres move the
    image) with a wings-level wing along the state's heading when that is known to 10 deg, else broadside.
    Returns the factors, (3,) ndarray, and the size's attitude-jitter variance (px^2; 0 unless
    ``ropt.size_jitter``).
    """
    w_max = int(min(decorrelation_max, ropt.window_frames))
    idx = np.array([*hist[-(w_max - 1):], k] if w_max > 1 else [k])
    x = ekf.x
    v_i = x[3:6] + v_own[k]
    p = x[:3] - np.outer(t[k] - t[idx], v_i) + (own_disp[k] - own_disp[idx])
    b = ekf.wingspan_m
    w = None
    if heading_sigma_rad(x, ekf.P, v_own[k]) < np.radians(10.0):
        w = wing_direction_from_state(x, v_own[k])
    tips = tips_history_px(p, R[idx], camera, b, w)
    w_k = w
    if w_k is None:
        h = np.hypot(x[0], x[1])
        w_k = np.array([-x[1] / h, x[0] / h, 0.0]) if h > 1e-9 else np.array([0.0, 1.0, 0.0])
    sd = tip_jitter_sd_px(x[:3], R[k], camera, b, w_k, np.radians(ropt.attitude_sigma_deg))
    h_s = ekf.HJacobian(x, R[k])[2]
    f = rounding_inflation(tips, t[idx], sd, ropt, span_sd_px=float(np.sqrt(max(h_s @ ekf.P @ h_s, 0.0))))
    var_jitter = 0.0
    if ropt.size_jitter and k > 0:
        sj = span_jitter_sd_px(x[:3], R[k], camera, b, w_k, np.radians(ropt.attitude_sigma_deg))
        rho = float(np.exp(-(t[k] - t[k - 1]) / ropt.attitude_tau_s))
        var_jitter = sj**2 * (1.0 + rho) / (1.0 - rho)  # a first-order process's long-run variance factor
    return f, var_jitter


def _even(m: int) -> np.ndarray:
    """Equal probabilities of an m-model bank (one weight 1 without a bank)."""
    return np.full(m, 1.0 / m) if m else np.ones(1)


def _moment_match(w, xs, Ps):
    """Mean and covariance of the Gaussian mixture with weights ``w`` (M,), means ``xs`` (M, d), covariances
    ``Ps`` (M, d, d): the IMM's mixing and its combined output."""
    x = w @ xs
    dx = xs - x
    return x, np.einsum("i,ijk->jk", w, Ps + dx[:, :, None] * dx[:, None, :])


def run_tracker(t_s, z, R_cam_from_world, camera: Camera, *, own_vel_ned_mps=None, own_acc_ned_mps2=None,
                alpha_rad=None, alpha_sigma_rad=None, sigma_size_px=None, use_alpha_init: bool = False,
                use_alpha_update: bool = False,
                size_model: str = "range", alpha_min_interval_s: float = 0.0, reinit_after_gated: int = 0,
                alpha_evidence: int = 0, wing_base: str = "range", decorrelation_max: float = 1.0,
                rounding: RoundingOptions | None = None, aspect_noise: bool = False,
                tail_span_fraction: float = 1.0, tail_cone_deg=(20.0, 45.0),
                init_span_ratio_max: float | None = None, init_pair_max_gap_s: float = 1.0,
                init_size_sigma_factor: float = 1.0,
                options: TrackerOptions | None = None, risk_options: RiskOptions | None = None,
                compute_risk: bool = True) -> TrackOutput:
    """Filter a whole sequence.

    Parameters
    ----------
    t_s : (N,) ndarray
        Measurement times, strictly increasing.
    z : (N, 3) ndarray
        ``[u_px, v_px, size_px]`` per step; a NaN in a row = missed detection.
    R_cam_from_world : (N, 3, 3) ndarray
        Own camera attitude per step.
    camera : Camera
    own_vel_ned_mps, own_acc_ned_mps2 : (N, 3) ndarray or None
        Own (camera) motion: the input of the prediction (see :func:`own_acceleration_inputs`); the
        velocity also converts the intruder's velocity prior and alpha.
    alpha_rad : (N,) ndarray or None
        Relative direction angle per step (NaN = none).
    alpha_sigma_rad : (N,) ndarray or None
        Its standard deviation per step (inf = uninformative; e.g.
        :func:`evaluation.tracking.alpha_noise.alpha_with_sigma`); None = ``options.sigma_alpha_deg``.
    sigma_size_px : (N,) ndarray or None
        Per-step standard deviation of the size (e.g. growing with the span under attitude jitter);
        None = ``options.sigma_size_px``.
    use_alpha_init, use_alpha_update : bool
        Use alpha for the velocity-direction prior at initialisation / as a measurement (NIS-gated).
    size_model : {'range', 'broadside', 'wing', 'wing_alpha'}
        'range': ``s = fx b / range`` (SPEC §7.3). 'broadside' (issue 14): a wings-level wing perpendicular to
        the line of sight projected through the pinhole, which keeps the perspective's off-axis stretch that
        ``fx b / range`` drops (13 % at 20 deg off axis; see
        :func:`~evaluation.tracking.ekf.broadside_direction_world`). 'wing' (issue 14): the projected length of a wings-level
        wing perpendicular to the *state's* heading, blended with 'range' by how well that heading is known
        (:func:`~evaluation.tracking.ekf.blended_size_measurement`); alpha, when given, informs the heading
        through NIS-gated updates with its own sigma (init and update are then implied), so the model
        degrades to 'range' where neither alpha nor the track says where the wing points.
        'wing_alpha' (issue 6, kept for comparison): the wing direction taken from each measured alpha as
        if it were exact (steps without alpha fall back to 'range'); needs ``alpha_rad``.
    alpha_min_interval_s : float
        Apply alpha updates at most this often (default 0: every step). Alpha errors are correlated over
        the intruder's attitude-jitter time and the slowly moving pixel lattice; treating each frame's alpha
        as independent over-counts it.
    alpha_evidence : int
        'wing' with ``alpha_rad``: the plain model is used until this many alpha updates (initialisation
        included) have been accepted in the current track. Default 0: the track's own heading may drive the
        foreshortening (on the suite, requiring 2 accepted alphas lost most of the wing model's gain on the
        oblique encounters and did not cure the converging NMAC near the horizon; see tracking.md).
    wing_base : {'range', 'broadside'}
        The plain model that 'wing' blends with (and initialises from).
    decorrelation_max : float
        >= 1. Pixel rounding is not white noise: the error of a coordinate moving by ``d`` px per frame is a
        sawtooth that stays correlated for ~``1 / d`` frames, so treating each frame as independent
        over-counts the information by that factor where the image moves slowly (long range, a steady
        bearing). The rounding share of each measurement variance (``options.sigma_uv_px``,
        ``options.sigma_size_px``; the rest of ``sigma_size_px`` is left alone) is multiplied by
        ``clip(1 / d, 1, decorrelation_max)`` with ``d`` the predicted per-frame change of that coordinate
        (u, v, size) from the previous posterior, and by at most the track's age in frames (a coordinate
        frozen for the whole track carries one frame's worth of information). Default 1: off (white
        rounding noise).
    rounding : RoundingOptions or None
        With ``decorrelation_max > 1``: None keeps the model above (the centroid's and the size's own
        predicted motion). Given: the exact correlation of the two tips' rounding errors
        (:mod:`~evaluation.tracking.rounding`): the track's last measured frames (at most
        ``decorrelation_max`` and ``rounding.window_frames``) are re-predicted from the current state (constant
        intruder velocity, the own velocity integrated), their tips projected with each frame's attitude,
        each tip's sawtooth correlation taken with the intruder's roll / yaw jitter, and the rounding share of
        each variance multiplied by the factor that covers the correlated errors of a straight-line fit over those
        frames (:func:`~evaluation.tracking.rounding.rounding_inflation`).
        A still centroid whose tips move apart or jitter is then no longer counted as one frozen
        coordinate.
    aspect_noise : bool
        The plain size models ('range', 'broadside', and 'wing' by its base's share) add the aspect noise of
        the centroid (:func:`~evaluation.tracking.ekf.aspect_centroid_cov_px2`: the tip midpoint's offset for a
        wing of unknown direction, ~1 px inside 100 m). It is a slowly varying bias, not white: its variance is
        multiplied by the frames it stays correlated over, the time its ``1 / r^2`` level takes to change,
        ``r / (2 |r_dot|)``, in frames, clipped to [1, min(decorrelation_max, the track's age)]. Default False.
    tail_span_fraction, tail_cone_deg : float, (2,) tuple of float
        The share of the span the measurements read when the intruder is seen from behind, and the cones
        (inner, outer half-angles about its track, deg) where that holds fully / not at all: each update's
        predicted size is scaled by :func:`~evaluation.tracking.ekf.tail_span_scale` of the predicted state.
        The automatic chain's calibration gives them (``ChainNoise.tracker_kwargs``; the window reads ~0.6 of a
        high wing seen from behind and below). Default 1: off (ground-truth tips read the whole wing).
    reinit_after_gated : int
        > 0: after this many consecutive gated measurements the track is dropped and re-initialised from
        the next measurement (reason ``"reinit"``); 0 (default) never.
    init_span_ratio_max, init_pair_max_gap_s : float or None, float
        Track confirmation: the filter initialises (or re-initialises) at a measurement only when the measurement
        before it, at most ``init_pair_max_gap_s`` earlier, has a size within ``init_span_ratio_max`` (> 1) of it
        either way; until then each measurement is held back (reason ``"tentative"``). One size read twice as long
        as the truth at 4 px, taken alone, starts the range at half the truth with a linearised sigma that puts
        the truth 3-4 sigma away, and the filter needs most of the approach to recover. None (default): the first
        measurement initialises. The automatic chain's calibration can measure the ratio on its tune frames
        (``ChainNoise.init_span_ratio_max``); measured on the tune encounters and left off, since waiting a
        measurement cost more than the outliers it kept out (detection README).
    init_size_sigma_factor : float
        The size sigma of the measurement that starts (or restarts) a track is multiplied by this (>= 1; default
        1: as every other). No prediction gates the first size, so its sigma must cover the tail the gate would
        cut off later: an automatic size read twice as long as the truth at 4 px is 3-4 of its own sigmas off.
        Only the initial range's covariance (and its correlation with the wingspan) widens; the state is the same.
        The automatic chain's calibration carries it (``ChainNoise.init_size_sigma_factor``); measured on the tune
        encounters and left at 1 there (detection README, "A widened first span sigma").
    options, risk_options : TrackerOptions, RiskOptions
    compute_risk : bool
        False skips the Monte Carlo p_nmac (NaN; alert False) -- faster for consistency studies.

    Returns
    -------
    TrackOutput
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    z = np.asarray(z, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    _check_inputs(t, z, R)
    n = len(t)
    v_own = np.zeros((n, 3)) if own_vel_ned_mps is None else np.asarray(own_vel_ned_mps, dtype=np.float64)
    if v_own.shape != (n, 3):
        raise ValueError(f"own_vel_ned_mps: expected shape ({n}, 3), got {v_own.shape}")
    if own_acc_ned_mps2 is not None and np.shape(own_acc_ned_mps2) != (n, 3):
        raise ValueError(f"own_acc_ned_mps2: expected shape ({n}, 3), got {np.shape(own_acc_ned_mps2)}")
    alpha = None if alpha_rad is None else np.asarray(alpha_rad, dtype=np.float64).reshape(-1)
    if alpha is not None and alpha.shape != (n,):
        raise ValueError(f"alpha_rad: expected shape ({n},), got {alpha.shape}")
    if size_model not in SIZE_MODELS:
        raise ValueError(f"size_model: {size_model!r} is not known; allowed: {', '.join(SIZE_MODELS)}")
    if (use_alpha_init or use_alpha_update or size_model == "wing_alpha") and alpha is None:
        raise ValueError("alpha_rad: needed when use_alpha_init, use_alpha_update or size_model='wing_alpha' "
                         "is set")
    if size_model == "wing" and alpha is not None:
        use_alpha_init = use_alpha_update = True
    o_ = options or TrackerOptions()
    if alpha_sigma_rad is None:
        a_sig = np.full(n, np.radians(o_.sigma_alpha_deg))
    else:
        a_sig = np.asarray(alpha_sigma_rad, dtype=np.float64).reshape(-1)
        if a_sig.shape != (n,) or np.any(~(a_sig > 0)):
            raise ValueError(f"alpha_sigma_rad: expected ({n},) values > 0 (inf = uninformative), got shape "
                             f"{a_sig.shape}")
    a_init_max = np.radians(o_.alpha_init_max_sigma_deg)
    if sigma_size_px is not None:
        s_sig = np.asarray(sigma_size_px, dtype=np.float64).reshape(-1)
        if s_sig.shape != (n,) or np.any(~(s_sig > 0)) or not np.all(np.isfinite(s_sig)):
            raise ValueError(f"sigma_size_px: expected ({n},) finite values > 0, got shape {s_sig.shape}")
    u_in = own_acceleration_inputs(t, own_vel_ned_mps, own_acc_ned_mps2)
    if not (np.isfinite(decorrelation_max) and decorrelation_max >= 1):
        raise ValueError(f"decorrelation_max: {decorrelation_max!r} is not allowed; expected a finite number >= 1")
    tail_span_scale(np.zeros(6), np.zeros(3), tail_span_fraction, tail_cone_deg)   # validates both, up front
    if init_span_ratio_max is not None and not (isinstance(init_span_ratio_max, (int, float))
                                                and not isinstance(init_span_ratio_max, bool)
                                                and np.isfinite(init_span_ratio_max) and init_span_ratio_max > 1):
        raise ValueError(f"init_span_ratio_max: {init_span_ratio_max!r} is not allowed; expected None or a finite "
                         "number > 1")
    if not (isinstance(init_size_sigma_factor, (int, float)) and not isinstance(init_size_sigma_factor, bool)
            and np.isfinite(init_size_sigma_factor) and init_size_sigma_factor >= 1):
        raise ValueError(f"init_size_sigma_factor: {init_size_sigma_factor!r} is not allowed; expected a finite "
                         "number >= 1")
    if not (np.isfinite(init_pair_max_gap_s) and init_pair_max_gap_s > 0):
        raise ValueError(f"init_pair_max_gap_s: {init_pair_max_gap_s!r} is not allowed; expected a finite number > 0 "
                         "(s)")

    qs = o_.accel_psd_models_m2ps3

    def new_filters():
        # one filter, or the IMM's bank: one per process model, each flying its own PSD
        if not qs:
            return [IntruderEKF(camera, o_)]
        return [IntruderEKF(camera, replace(o_, accel_psd_m2ps3=q, accel_psd_models_m2ps3=())) for q in qs]

    filters = new_filters()
    ekf = filters[0]
    out_f = IntruderEKF(camera, o_)     # holds the combined estimate of a bank (the output)
    risk = RiskAssessor(risk_options or RiskOptions(), ekf.dim_x)
    d = ekf.dim_x
    X = np.full((n, d), np.nan)
    P = np.full((n, d, d), np.nan)
    nis = np.full(n, np.nan)
    updated = np.zeros(n, bool)
    reason = ["not_initialised"] * n
    rng_m, rsd, tcpa, miss, pn = (np.full(n, np.nan) for _ in range(5))
    alert = np.zeros(n, bool)
    ropt = risk.options
    above_since = None
    alpha_nis = np.full(n, np.nan)
    alpha_status = ["none"] * n
    heading_w = np.full(n, np.nan)
    mode_p = np.full((n, len(qs)), np.nan) if qs else None
    mu = _even(len(qs))
    R0 = ekf.R.copy()
    last_alpha_t = -np.inf
    n_gated = 0
    ever_init = False
    n_alpha_ok = 0
    k_init = 0
    k_last_meas = None    # the latest measured step while not initialised (track confirmation)
    hist: list[int] = []  # measured frames of the current track (tip-rounding correlation)
    own_disp = np.zeros((n, 3))  # own displacement since the first frame (trapezoid of the velocity)
    if n > 1:
        own_disp[1:] = np.cumsum(0.5 * (v_own[1:] + v_own[:-1]) * np.diff(t)[:, None], axis=0)

    def filter_step(f, k, wing):
        """One filter's predict and updates of step k (the track's bookkeeping is read, not changed; its R was
        reset for the step at the loop's top)."""
        z_prev = f.hx(f.x, R[k - 1]) if decorrelation_max > 1 and k > 0 else None
        f.predict(t[k] - t[k - 1], u_in[k - 1])
        if rounding is not None and decorrelation_max > 1 and hist and (R[k] @ f.x[:3])[2] > 1e-6:
            fac, var_jitter = _tip_rounding_factors(f, k, hist, t, R, v_own, own_disp, camera, rounding,
                                                    decorrelation_max)
            f.R = np.diag(np.diag(f.R) + np.diag(R0) * (fac - 1.0) + np.array([0.0, 0.0, var_jitter]))
        elif z_prev is not None and (R[k] @ f.x[:3])[2] > 1e-6:
            step_px = np.abs(f.hx(f.x, R[k]) - z_prev)
            # a coordinate frozen for the whole track carries one frame's worth of information in all:
            # the correlation length is at most the track's age
            fac = np.clip(1.0 / np.maximum(step_px, 1e-12), 1.0, min(decorrelation_max, max(k - k_init, 1)))
            f.R = np.diag(np.diag(f.R) + np.diag(R0) * (fac - 1.0))
        n_asp = 0.0
        if aspect_noise:  # frames over which the aspect's centroid offset (a 1/r^2 bias) stays correlated
            rr_ = float(np.linalg.norm(f.x[:3]))
            rdot = abs(float(f.x[:3] @ f.x[3:6])) / max(rr_, 1e-9)
            tau_frames = rr_ / max(2.0 * rdot, 1e-9) / max(t[k] - t[k - 1], 1e-9)
            n_asp = float(np.clip(tau_frames, 1.0, max(1.0, min(decorrelation_max, len(hist) + 1))))
        # seen from behind, the measurement reads part of the span (the predicted state's aspect). The track's
        # range, read from the whole span until its heading says "from behind", is left to the updates: scaling
        # it about the camera at the switch was measured on the tune overtaking and lost (tracking README)
        k_size = tail_span_scale(f.x, v_own[k], tail_span_fraction, tail_cone_deg)
        if size_model == "wing":
            # optionally wait for alpha before trusting the track's heading for the foreshortening
            cap = 1.0 if (alpha is None or n_alpha_ok >= alpha_evidence) else 0.0
            res = f.update(z[k], R[k], size_model="wing", own_vel_ned_mps=v_own[k], heading_weight_max=cap,
                           wing_base=wing_base, aspect_frames=n_asp, size_scale=k_size)
        elif size_model == "broadside":
            res = f.update(z[k], R[k], size_model="broadside", aspect_frames=n_asp, size_scale=k_size)
        else:
            res = f.update(z[k], R[k], wing, aspect_frames=n_asp, size_scale=k_size)
        ra = None
        if use_alpha_update and np.isfinite(alpha[k]) and t[k] - last_alpha_t >= alpha_min_interval_s - 1e-9:
            ra = f.update_alpha(alpha[k], R[k], v_own[k], sigma_rad=a_sig[k])
        return res, ra

    for k in range(n):
        if reinit_after_gated > 0 and n_gated >= reinit_after_gated:
            filters = new_filters()
            ekf = filters[0]
            mu = _even(len(qs))
            n_gated = 0
            last_alpha_t = -np.inf
            k_last_meas = None
        for f in filters:  # per-step R (size sigma, decorrelation) starts from the options' one
            f.R = R0.copy()
            if sigma_size_px is not None:
                f.R[2, 2] = s_sig[k] ** 2
        wing = None
        if size_model == "wing_alpha" and np.isfinite(alpha[k]):
            wing = wing_direction_from_alpha(alpha[k], R[k])
        if not ekf.initialised and init_span_ratio_max is not None and np.all(np.isfinite(z[k])):
            # confirmation: the previous measurement, close enough in time, must agree on the size
            j, k_last_meas = k_last_meas, k
            if j is None or t[k] - t[j] > init_pair_max_gap_s + 1e-9 or not (
                    z[j, 2] > 0 and z[k, 2] > 0 and max(z[k, 2] / z[j, 2], z[j, 2] / z[k, 2]) <= init_span_ratio_max):
                reason[k] = "tentative"
                continue
        if not ekf.initialised:
            a0 = None
            if use_alpha_init and alpha is not None and np.isfinite(alpha[k]) and a_sig[k] <= a_init_max:
                a0 = alpha[k]
            broadside = size_model == "broadside" or (size_model == "wing" and wing_base == "broadside")
            for f in filters:   # the same measurement initialises every model alike
                if init_size_sigma_factor != 1.0:   # the first size is not gated: its sigma covers the tail
                    f.R[2, 2] *= float(init_size_sigma_factor) ** 2
                res = f.initialise(z[k], R[k], own_vel_ned_mps=v_own[k], alpha_rad=a0, wing_dir_world=wing,
                                   alpha_sigma_rad=a_sig[k] if a0 is not None else None, broadside=broadside)
            if not res.ok:
                continue
            mu = _even(len(qs))
            n_alpha_ok = 0
            if a0 is not None:
                last_alpha_t = t[k]
                n_alpha_ok = 1
            reason[k] = "reinit" if ever_init else "init"
            k_init = k
            hist = [k]
            ever_init = True
            updated[k] = True
            alpha_status[k] = "init" if a0 is not None else "none"
        else:
            if qs:  # IMM mixing: each model starts the step from the mixture the Markov chain gives it
                m = len(qs)
                p_sw = 1.0 - np.exp(-o_.model_switch_rate_per_s * max(float(t[k] - t[k - 1]), 0.0))
                trans = np.full((m, m), p_sw / (m - 1))
                np.fill_diagonal(trans, 1.0 - p_sw)
                c = trans.T @ mu
                w = trans * mu[:, None] / np.maximum(c[None, :], 1e-300)    # w[i, j] = P(model i | now j)
                xs, Ps = np.array([f.x for f in filters]), np.array([f.P for f in filters])
                for j, f in enumerate(filters):
                    f.x, f.P = _moment_match(w[:, j], xs, Ps)
            steps = [filter_step(f, k, wing) for f in filters]
            if qs:
                # each model's evidence: its innovation's likelihood, gated or not (a gated model has a poor one);
                # no innovation formed (a missed frame) leaves the chain's prior
                logl = np.array([r.log_likelihood for r, _ in steps])
                mu = c
                if np.all(np.isfinite(logl)):
                    post = c * np.exp(logl - np.max(logl))
                    mu = post / post.sum()
            j_best = int(np.argmax(mu))
            res, ra = steps[j_best]
            heading_w[k] = filters[j_best].last_heading_weight if size_model == "wing" else np.nan
            reason[k] = res.reason
            updated[k] = res.ok
            if res.ok:
                hist.append(k)
            nis[k] = res.nis if res.reason in ("ok", "gated") else np.nan
            n_gated = n_gated + 1 if res.reason == "gated" else (0 if res.ok else n_gated)
            if ra is not None:
                alpha_status[k] = ra.reason
                alpha_nis[k] = ra.nis
                if ra.ok:
                    last_alpha_t = t[k]
                    n_alpha_ok += 1
        if qs:  # the output: the models' probability-weighted combination
            out_f.x, out_f.P = _moment_match(mu, np.array([f.x for f in filters]), np.array([f.P for f in filters]))
            mode_p[k] = mu
        else:
            out_f = ekf
        X[k], P[k] = out_f.x, out_f.P
        rng_m[k], rsd[k] = out_f.range_m(), out_f.range_sigma_m()
        if compute_risk:
            rr = risk.assess(out_f.x, out_f.P)
            tcpa[k], miss[k], pn[k] = rr.tcpa_s, rr.miss_m, rr.p_nmac
            if rr.alert:
                above_since = t[k] if above_since is None else above_since
                alert[k] = t[k] - above_since >= ropt.alert_persistence_s - 1e-9
            else:
                above_since = None
        else:
            tc, ms = closest_approach(out_f.x[:3], out_f.x[3:6])
            tcpa[k], miss[k] = float(tc), float(ms)
    return TrackOutput(t, X, P, nis, updated, reason, rng_m, rsd, tcpa, miss, pn, alert, alpha_nis, alpha_status,
                       heading_w, mode_p)
