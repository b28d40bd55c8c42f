"""Intruder tracking EKF from monocular measurements (SPEC §7.3) [reconstructed].

The booklet only says that an FPGA runs "an EKF in order to predict the relative 3D position of the
intruder" from "the subtended angle and the size"; everything below is our reading, in filterpy's
vocabulary (``x, P, F, Q, H, R``, ``predict`` / ``update``; 1-D state vectors instead of filterpy's
column vectors). The filter is written here rather than taken from filterpy so that the library has no
run-time dependency on it (filterpy is a test dependency: a test checks one step against
``filterpy.kalman.ExtendedKalmanFilter``).

State (NED world frame, metres, m/s), relative to the own camera centre::

    x = [n, e, d, vn, ve, vd]            (6,)   wingspan a parameter
    x = [n, e, d, vn, ve, vd, b]         (7,)   wingspan a state with a Gaussian prior

Process: double integrator with white-noise acceleration of power spectral density ``q`` (m^2/s^3)::

    F = [[I, T I], [0, I]],   Q = q [[T^3/3 I, T^2/2 I], [T^2/2 I, T I]],
    x <- F x + B u,  B = [[-T^2/2 I], [-T I]],  u = own acceleration (NED, m/s^2)

(the relative acceleration is the intruder's minus the own aircraft's).

Measurement: the centroid pixel and the image size (wingtip span, pixels) through the pinhole model,
with the relative position rotated into the camera frame by the own attitude (``cam_from_world``)::

    X_c = R_cam_from_world p,   u = fx X/Z + cx,   v = fy Y/Z + cy,   s = fx b / |p|

Optionally the relative direction angle alpha (SPEC §7.1) as a measurement of the intruder's heading::

    alpha = fold(yaw_cam - atan2(ve_i, vn_i)),   v_i = v + v_own

with the innovation folded modulo 180 deg (alpha is a line direction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsaa.camera import Camera

__all__ = [
    "InitResult",
    "IntruderEKF",
    "TrackerOptions",
    "UpdateResult",
    "alpha_function",
    "alpha_jacobian",
    "aspect_size_msd_px2",
    "blended_size_measurement",
    "broadside_direction_world",
    "camera_yaw_rad",
    "check_tail_cone_deg",
    "fold_half_turn_rad",
    "heading_blend_weight",
    "heading_sigma_rad",
    "measurement_function",
    "measurement_jacobian",
    "process_matrices",
    "size_heading_derivative",
    "tail_span_scale",
    "tail_view_weight",
    "wing_direction_from_alpha",
    "wing_direction_from_state",
]


@dataclass(frozen=True, kw_only=True)
class TrackerOptions:
    """Options of :class:`IntruderEKF` (SI units; pixels for image quantities).

    Parameters
    ----------
    wingspan_m : float
        Intruder wingspan b (prior mean when estimated). Default 11.0 m (Cessna 172).
    wingspan_sigma_m : float
        0 (default): b is a known parameter. > 0: b is a state with this prior standard deviation.
    wingspan_consider : bool
        With ``wingspan_sigma_m > 0``: False (default) estimates b; True makes b a *consider* parameter
        (Schmidt-Kalman: its gain is held at zero, so b stays at its prior mean while its uncertainty, and
        its correlation with the position, stay in ``P``). Without an own manoeuvre b is not observable, and
        the consider form keeps the range covariance honest about a span known to +-sigma while keeping
        the iterated update (issue 14).
    accel_psd_m2ps3 : float
        White-noise acceleration PSD q of the intruder (m^2/s^3), > 0. Default 0.5.
    accel_psd_models_m2ps3 : tuple of float
        Empty (default): one process model, ``accel_psd_m2ps3``. Two or more PSDs (each > 0): `run_tracker`
        flies an interacting multiple model (IMM; Bar-Shalom, Li & Kirubarajan 2001, 11.6) of constant-velocity
        filters that differ only in their process noise (a quiet intruder and a manoeuvring one): each keeps its
        own state, they are mixed before every step by the Markov chain below, reweighted by their innovations'
        likelihoods, and the output is their probability-weighted combination. ``IntruderEKF`` itself always
        flies ``accel_psd_m2ps3``.
    model_switch_rate_per_s : float
        With a model bank: the rate (1/s) at which the intruder may change from one model to another (``1 -
        exp(-rate dt)`` per step, spread over the other models), > 0. Default 0.05.
    sigma_uv_px : float
        Standard deviation of the centroid pixel (u and v), > 0. Default 0.5 px.
    sigma_size_px : float
        Standard deviation of the image size, > 0. Default 0.5 px.
    sigma_alpha_deg : float
        Standard deviation of an alpha measurement, > 0. Default 3 deg.
    intruder_speed_sigma_mps : float
        Initial prior of the intruder's horizontal ground velocity: mean ``intruder_velocity_prior_ned_mps``
        (zero), this standard deviation per axis (when no alpha is used at initialisation). Default 40 m/s: a
        Cessna-class intruder flies at 25-70 m/s over ground in an unknown direction; that class's second
        moment, ``E|v_h|^2`` = 2425 m^2/s^2 for a speed uniform on 25-70 m/s, is matched by 34.8 m/s per axis,
        and 40 leaves room for ~15 m/s of wind.
    intruder_vertical_sigma_mps : float
        Prior standard deviation of the intruder's vertical speed. Default 3 m/s.
    intruder_speed_prior_mps, intruder_speed_prior_sigma_mps : float
        Speed prior used with alpha at initialisation (mean 50, sigma 15 m/s).
    iterations : int
        1: the plain EKF update. > 1 (default 5): iterated EKF (Gauss-Newton relinearisation about the updated
        state, Bell & Cathey 1993); it keeps the filter consistent when a measurement arrives after a long
        gap, when the linearisation about the predicted state is poor. Each Gauss-Newton step is halved
        until the MAP cost (prior + measurement) decreases (a damped IEKF), so iterating never does worse
        than the EKF's first step. With a wingspan state the plain EKF update is used except where it is far
        from linear (``relinearise_threshold``): the scale direction (p, v, b) -> c (p, v, b) leaves the
        measurements unchanged, and iterating every step was seen to run away along it.
    gate_nis : float
        Innovations with NIS above this are rejected (counted as a missed update, reason
        ``"gated"``); ``inf`` disables gating. Default 30 (chi-square 3 dof: p ~ 1e-6).
    alpha_gate_nis : float
        NIS gate of an alpha update (1 dof). Default 9 (chi-square 1 dof: p ~ 0.003): alpha near the
        horizon is heavy-tailed (thesis 1.2), and a gated alpha costs nothing but its information.
    alpha_init_max_sigma_deg : float
        Alpha initialises the velocity prior only when its sigma is below this (default 20 deg).
    heading_blend_sigma_deg : float
        The ``"wing"`` size model (wing direction from the state's heading) blends with the plain model by
        the weight ``exp(-sigma_psi^2 / (2 s^2))`` with ``sigma_psi`` the heading's standard deviation in
        ``P`` and ``s`` this value (default 12 deg): a heading that is not known yet (a fresh track, no
        informative alpha) gives the plain model ``fx b / range``, a known one the foreshortened wing.
    aspect_size_noise : bool
        The ``"wing"`` size model's base share carries the wing's unknown foreshortening as size noise,
        ``(1 - lam)^2`` :func:`aspect_size_msd_px2` (default True; False takes the base as exact, as the
        ``range`` / ``broadside`` models themselves do). Issue 14, eighth pass: without it a track whose
        heading is learnt late reads a wing seen from the side as a far intruder, with a confident covariance
        (the foreshortened crossing's textbook ANEES 15.1 against 8.0 with it).
    iterated_wingspan : bool
        With the wingspan a state (``wingspan_sigma_m > 0``, ``wingspan_consider=False``): False (default) uses
        the plain EKF update; True the damped iterated update as for 6 states. On the suite's straight head-on
        (issue 14, fourth pass) the iterations moved the track along the unobservable scale direction
        (p, v, b) -> c (p, v, b): median range error 5.3 % against 2.2 % with the plain update.
    relinearise_threshold : float
        With a wingspan state and ``iterated_wingspan`` False: the damped iterated update is used on the steps
        where the plain EKF step is far from linear, i.e. where the linearisation error of the predicted
        measurement at the updated state, ``h(x+) - h(x) - H (x+ - x)``, exceeds this squared Mahalanobis
        distance in the measurement covariance (default 1: a one-sigma model error). That is the first
        measurement after a long gap (the suite's converging NMAC, unmeasured for 7.8 s at 785-348 m: NEES 75 with
        the plain update) and the last frames before CPA; elsewhere the plain update is kept (iterating every
        step ran along the scale direction, above). ``inf`` = never.
    intruder_velocity_prior_ned_mps : (3,) tuple of float
        Mean of the intruder's ground-velocity prior at an initialisation without alpha (NED, m/s; default
        zero: the heading is unknown). The Monte Carlo consistency test draws it per run from the prior around
        the truth (``EncounterEvalOptions.prior_draw``).
    """

    wingspan_m: float = 11.0
    wingspan_sigma_m: float = 0.0
    wingspan_consider: bool = False
    accel_psd_m2ps3: float = 0.5
    accel_psd_models_m2ps3: tuple = ()
    model_switch_rate_per_s: float = 0.05
    sigma_uv_px: float = 0.5
    sigma_size_px: float = 0.5
    sigma_alpha_deg: float = 3.0
    intruder_speed_sigma_mps: float = 40.0
    intruder_vertical_sigma_mps: float = 3.0
    intruder_speed_prior_mps: float = 50.0
    intruder_speed_prior_sigma_mps: float = 15.0
    gate_nis: float = 30.0
    iterations: int = 5
    alpha_gate_nis: float = 9.0
    alpha_init_max_sigma_deg: float = 20.0
    heading_blend_sigma_deg: float = 12.0
    aspect_size_noise: bool = True
    iterated_wingspan: bool = False
    relinearise_threshold: float = 1.0
    intruder_velocity_prior_ned_mps: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 50):
            raise ValueError(f"iterations: {self.iterations!r} is not allowed; expected an integer in [1, 50]")
        positive = ("wingspan_m", "accel_psd_m2ps3", "sigma_uv_px", "sigma_size_px", "sigma_alpha_deg",
                    "intruder_speed_sigma_mps", "intruder_vertical_sigma_mps",
                    "intruder_speed_prior_sigma_mps", "gate_nis", "alpha_gate_nis", "alpha_init_max_sigma_deg",
                    "heading_blend_sigma_deg", "model_switch_rate_per_s")
        qs = self.accel_psd_models_m2ps3
        if not (isinstance(qs, tuple) and (len(qs) == 0 or len(qs) >= 2) and all(
                isinstance(q, (int, float)) and not isinstance(q, bool) and np.isfinite(q) and q > 0 for q in qs)):
            raise ValueError(f"accel_psd_models_m2ps3: {qs!r} is not allowed; expected () or a tuple of two or more "
                             "finite PSDs > 0 (m^2/s^3)")
        for name in positive:
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and val > 0):
                raise ValueError(f"{name}: {val!r} is not allowed; expected a number > 0")
        v = self.intruder_velocity_prior_ned_mps
        if not (isinstance(v, (tuple, list)) and len(v) == 3 and all(isinstance(c, (int, float)) and np.isfinite(c)
                                                                    for c in v)):
            raise ValueError(f"intruder_velocity_prior_ned_mps: {v!r} is not allowed; expected 3 finite numbers (m/s)")
        for name in ("wingspan_consider", "aspect_size_noise", "iterated_wingspan"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name}: {getattr(self, name)!r} is not allowed; expected True or False")  # noqa: TRY004
        rt = self.relinearise_threshold
        if not (isinstance(rt, (int, float)) and not np.isnan(rt) and rt > 0):
            raise ValueError(f"relinearise_threshold: {rt!r} is not allowed; expected a number > 0 (inf = never)")
        for name in ("wingspan_sigma_m", "intruder_speed_prior_mps"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and np.isfinite(val) and val >= 0):
                raise ValueError(f"{name}: {val!r} is not allowed; expected a finite number >= 0")

    @property
    def estimate_wingspan(self) -> bool:
        return self.wingspan_sigma_m > 0

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class InitResult:
    """Outcome of :meth:`IntruderEKF.initialise`: ``ok`` and, if not, ``reason``."""

    ok: bool
    reason: str = "ok"


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one :meth:`IntruderEKF.update`.

    Attributes
    ----------
    ok : bool
        True when the measurement was applied.
    reason : str
        ``"ok"``, ``"missed"`` (no measurement), ``"behind_camera"``, ``"gated"``, ``"bad_measurement"``.
    nis : float
        Normalised innovation squared ``y^T S^-1 y`` (NaN when no innovation was formed).
    dof : int
        Its degrees of freedom (measurement dimension).
    log_likelihood : float
        ``log N(y; 0, S)`` of the innovation at the prior (NaN when none was formed): the model's evidence in
        an interacting-multiple-model bank (:func:`evaluation.tracking.track.run_tracker`).
    """

    ok: bool
    reason: str
    nis: float = float("nan")
    dof: int = 0
    log_likelihood: float = float("nan")


def fold_half_turn_rad(a):
    """Fold an angle of a line (radians) into [-pi/2, pi/2)."""
    return np.mod(np.asarray(a, dtype=np.float64) + np.pi / 2, np.pi) - np.pi / 2


def process_matrices(dt_s: float, accel_psd_m2ps3: float, dim_x: int = 6):
    """F, Q and B of the double integrator for one step.

    Parameters
    ----------
    dt_s : float
        Step, > 0.
    accel_psd_m2ps3 : float
        White-noise acceleration PSD q.
    dim_x : int
        6, or 7 with a constant wingspan state (its rows of Q are zero).

    Returns
    -------
    F : (dim_x, dim_x) ndarray
    Q : (dim_x, dim_x) ndarray
    B : (dim_x, 3) ndarray
        Input matrix of the *own* acceleration (note the minus sign: relative = intruder - own).
    """
    T = float(dt_s)
    if not (np.isfinite(T) and T > 0):
        raise ValueError(f"dt_s: {dt_s!r} is not allowed; expected a finite step > 0")
    I3 = np.eye(3)
    F = np.eye(dim_x)
    F[:3, 3:6] = T * I3
    Q = np.zeros((dim_x, dim_x))
    q = float(accel_psd_m2ps3)
    Q[:3, :3] = q * T**3 / 3 * I3
    Q[:3, 3:6] = Q[3:6, :3] = q * T**2 / 2 * I3
    Q[3:6, 3:6] = q * T * I3
    B = np.zeros((dim_x, 3))
    B[:3] = -T**2 / 2 * I3
    B[3:6] = -T * I3
    return F, Q, B


def _wing_g(Xc, w_c, fx, fy):
    """Pixel displacement per metre of wing along ``w_c`` at camera point ``Xc``: (2,) and d/dXc (2, 3)."""
    X, Y, Z = Xc
    g = np.array([fx * (w_c[0] / Z - X * w_c[2] / Z**2), fy * (w_c[1] / Z - Y * w_c[2] / Z**2)])
    dg = np.array([[-fx * w_c[2] / Z**2, 0.0, fx * (-w_c[0] / Z**2 + 2 * X * w_c[2] / Z**3)],
                   [0.0, -fy * w_c[2] / Z**2, fy * (-w_c[1] / Z**2 + 2 * Y * w_c[2] / Z**3)]])
    return g, dg


def _pinhole(Xc, fx, fy, cx, cy):
    """Pixel of camera point ``Xc`` (3,) and its Jacobian d(u, v)/dXc (2, 3)."""
    X, Y, Z = Xc
    uv = np.array([fx * X / Z + cx, fy * Y / Z + cy])
    A = np.array([[fx / Z, 0.0, -fx * X / Z**2], [0.0, fy / Z, -fy * Y / Z**2]])
    return uv, A


def measurement_function(x, R_cam_from_world, camera: Camera, wingspan_m: float = 11.0, *,
                         wing_dir_world=None) -> np.ndarray:
    """h(x): centroid pixel and image size predicted from the state.

    Parameters
    ----------
    x : (6,) or (7,) ndarray
        State; with 7 entries the last one is the wingspan (``wingspan_m`` is then ignored).
    R_cam_from_world : (3, 3) ndarray
    camera : Camera
    wingspan_m : float
    wing_dir_world : (3,) ndarray or None
        None: the size model of SPEC §7.3, ``s = fx b / range`` (a wing seen square-on) and the centroid
        the projection of ``p``. A unit wing direction (NED; e.g. from alpha, see
        :func:`wing_direction_from_alpha`): the two tips ``p +- (b/2) w`` are projected through the pinhole;
        the centroid is the midpoint of the projected tips (as measured: the midpoint of the two tip
        pixels, which sits up to ~2 px off the projection of ``p`` for a wing seen obliquely inside 100 m,
        issue 14) and ``s`` their distance, which accounts for foreshortening and the perspective's
        off-axis stretch [reconstructed].

    Returns
    -------
    (3,) ndarray ``[u_px, v_px, size_px]``
    """
    x = np.asarray(x, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    b = x[6] if x.shape[0] == 7 else wingspan_m
    fx, fy, cx, cy = camera.fx_px, camera.fy, camera.cx, camera.cy
    Xc = R @ x[:3]
    if wing_dir_world is None:
        s = fx * b / np.linalg.norm(x[:3])
        return np.array([fx * Xc[0] / Xc[2] + cx, fy * Xc[1] / Xc[2] + cy, s])
    d = 0.5 * b * (R @ np.asarray(wing_dir_world, dtype=np.float64))
    up, _ = _pinhole(Xc + d, fx, fy, cx, cy)
    um, _ = _pinhole(Xc - d, fx, fy, cx, cy)
    c = 0.5 * (up + um)
    return np.array([c[0], c[1], np.linalg.norm(up - um)])


def measurement_jacobian(x, R_cam_from_world, camera: Camera, wingspan_m: float = 11.0, *,
                         wing_dir_world=None) -> np.ndarray:
    """Analytic Jacobian of :func:`measurement_function`, (3, len(x)) (the wing direction held fixed)."""
    x = np.asarray(x, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    b = x[6] if x.shape[0] == 7 else wingspan_m
    p = x[:3]
    Xc = R @ p
    X, Y, Z = Xc
    fx, fy = camera.fx_px, camera.fy
    H = np.zeros((3, x.shape[0]))
    if wing_dir_world is None:
        H[0, :3] = np.array([fx / Z, 0.0, -fx * X / Z**2]) @ R
        H[1, :3] = np.array([0.0, fy / Z, -fy * Y / Z**2]) @ R
        r = np.linalg.norm(p)
        H[2, :3] = -fx * b * p / r**3
        if x.shape[0] == 7:
            H[2, 6] = fx / r
        return H
    wc = R @ np.asarray(wing_dir_world, dtype=np.float64)
    d = 0.5 * b * wc
    up, Ap = _pinhole(Xc + d, fx, fy, camera.cx, camera.cy)
    um, Am = _pinhole(Xc - d, fx, fy, camera.cx, camera.cy)
    diff = up - um
    s = np.linalg.norm(diff)
    H[:2, :3] = 0.5 * (Ap + Am) @ R
    H[2, :3] = (diff / s) @ (Ap - Am) @ R
    if x.shape[0] == 7:  # d(tips)/db = +-(1/2) w
        H[:2, 6] = 0.25 * (Ap - Am) @ wc
        H[2, 6] = (diff / s) @ (0.5 * (Ap + Am) @ wc)
    return H


def _heading_terms(x, own_vel_ned_mps):
    """Intruder heading psi = atan2(ve_i, vn_i) of the ground velocity ``v + v_own``, the wing direction
    ``w = [-sin psi, cos psi, 0]``, dw/dpsi and dpsi/d(vn, ve)."""
    vi = np.asarray(x, dtype=np.float64)[3:6] + np.asarray(own_vel_ned_mps, dtype=np.float64)
    h2 = vi[0] ** 2 + vi[1] ** 2
    psi = np.arctan2(vi[1], vi[0])
    w = np.array([-np.sin(psi), np.cos(psi), 0.0])
    dw = np.array([-np.cos(psi), -np.sin(psi), 0.0])
    dpsi = np.array([-vi[1] / h2, vi[0] / h2]) if h2 > 0 else np.zeros(2)
    return w, dw, dpsi, h2


#: Below this ground speed (m/s) the intruder's heading, and so its aspect, is taken as unknown.
TAIL_MIN_SPEED_MPS = 5.0


def check_tail_cone_deg(cone_deg, name: str = "cone_deg") -> tuple:
    """``(inner, outer)`` half-angles (deg) of the tail-view cones as floats; ValueError naming ``name`` unless
    ``0 <= inner < outer < 90``."""
    try:
        c = tuple(float(v) for v in np.asarray(cone_deg, dtype=np.float64).reshape(-1))
    except (TypeError, ValueError):
        c = ()
    if len(c) != 2 or not (0.0 <= c[0] < c[1] < 90.0):
        raise ValueError(f"{name}: {cone_deg!r} is not allowed; expected (inner, outer) degrees with "
                         "0 <= inner < outer < 90")
    return c


def tail_view_weight(p_ned_m, v_intruder_ned_mps, cone_deg=(20.0, 45.0)) -> float:
    """How much the intruder is seen from behind: 1 inside the inner cone about its track, 0 outside the outer.

    The angle is between the line of sight ``p`` (own camera to intruder) and the intruder's ground velocity:
    0 deg when the camera looks along its track from behind (an overtaking), 180 deg nose-on. Between the two
    cones the weight falls smoothly (a cubic smoothstep in the angle's cosine).

    Parameters
    ----------
    p_ned_m : (3,) ndarray
        Intruder position relative to the camera (NED, m).
    v_intruder_ned_mps : (3,) ndarray
        The intruder's ground velocity (NED, m/s).
    cone_deg : (2,) tuple of float
        (inner, outer) half-angles, 0 <= inner < outer < 90.

    Returns
    -------
    float in [0, 1]; 0 where the line of sight or the ground speed (< :data:`TAIL_MIN_SPEED_MPS`) is too short
    to define the aspect.
    """
    inner, outer = check_tail_cone_deg(cone_deg)
    p = np.asarray(p_ned_m, dtype=np.float64).reshape(3)
    v = np.asarray(v_intruder_ned_mps, dtype=np.float64).reshape(3)
    r, sp = float(np.linalg.norm(p)), float(np.linalg.norm(v))
    if not (np.isfinite(r) and np.isfinite(sp)) or r < 1e-6 or sp < TAIL_MIN_SPEED_MPS:
        return 0.0
    c = float(p @ v) / (r * sp)
    c_in, c_out = np.cos(np.radians(inner)), np.cos(np.radians(outer))
    g = float(np.clip((c - c_out) / (c_in - c_out), 0.0, 1.0))
    return g * g * (3.0 - 2.0 * g)


def tail_span_scale(x, own_vel_ned_mps, fraction: float, cone_deg=(20.0, 45.0)) -> float:
    """The share of the span an image measurement reads at the state's aspect: ``1 - (1 - fraction) w``.

    ``w`` is :func:`tail_view_weight` of the state's line of sight and its ground velocity (``x[3:6]`` plus
    the own velocity). Seen from behind and below, a high wing is edge-on and lit like the haze: the
    automatic chain's window reads the fuselage and the inner wing, ~0.6 of the span at every range
    (detection README, "Seen from behind"); ``fraction`` is that share as calibrated
    (:attr:`evaluation.detection.chain.ChainNoise.tail_span_fraction`). Ground-truth tips read the whole wing:
    fraction 1, scale 1.

    Parameters
    ----------
    x : (6,) or (7,) ndarray
        State (relative position and velocity, NED; optionally the wingspan).
    own_vel_ned_mps : (3,) ndarray
    fraction : float
        In (0, 1.5].
    cone_deg : (2,) tuple of float

    Returns
    -------
    float
    """
    f = float(fraction)
    if not (np.isfinite(f) and 0.0 < f <= 1.5):
        raise ValueError(f"fraction: {fraction!r} is not allowed; expected a number in (0, 1.5]")
    check_tail_cone_deg(cone_deg)
    if f == 1.0:
        return 1.0
    x = np.asarray(x, dtype=np.float64)
    w = tail_view_weight(x[:3], x[3:6] + np.asarray(own_vel_ned_mps, dtype=np.float64).reshape(3), cone_deg)
    return 1.0 - (1.0 - f) * w


def broadside_direction_world(p_ned_m):
    """Unit wing direction (NED) of a wings-level wing seen square-on: horizontal and perpendicular to the
    line of sight ``p`` (3,). None when the line of sight is (nearly) vertical, where it is undefined.

    The ``"broadside"`` size model projects this wing through the pinhole (:func:`measurement_function` with
    ``wing_dir_world``): unlike ``fx b / |p|`` it keeps the off-axis stretch of the perspective projection,
    ``1 / cos^2`` of the angle off the optical axis for a wing along the image radius (13 % at 20 deg off
    axis, where issue 14's oblique encounters sit), and leaves only the wing's unknown foreshortening
    (heading) unmodelled.
    """
    p = np.asarray(p_ned_m, dtype=np.float64)
    h = np.hypot(p[0], p[1])
    if not h > 1e-6 * max(np.linalg.norm(p), 1e-12):
        return None
    return np.array([-p[1] / h, p[0] / h, 0.0])


def heading_sigma_rad(x, P, own_vel_ned_mps) -> float:
    """Standard deviation of the intruder's heading implied by ``P`` (rad; inf below 1 m/s)."""
    _, _, dpsi, h2 = _heading_terms(x, own_vel_ned_mps)
    if h2 < 1.0:
        return float("inf")
    P = np.asarray(P, dtype=np.float64)
    return float(np.sqrt(max(dpsi @ P[3:5, 3:5] @ dpsi, 0.0)))


def heading_blend_weight(x, P, own_vel_ned_mps, blend_sigma_rad: float) -> float:
    """Weight of the foreshortened wing in the ``"wing"`` size model: ``exp(-sigma_psi^2 / (2 s^2))``.

    1 when the heading is known, 0 (the plain model ``fx b / range``) when it is not: the model degrades
    gracefully where neither alpha nor the track carries heading information.
    """
    sp = heading_sigma_rad(x, P, own_vel_ned_mps)
    if not np.isfinite(sp):
        return 0.0
    return float(np.exp(-0.5 * (sp / float(blend_sigma_rad)) ** 2))


def wing_direction_from_state(x, own_vel_ned_mps) -> np.ndarray:
    """Unit wing direction (NED) of a wings-level intruder flying along the state's ground velocity."""
    return _heading_terms(x, own_vel_ned_mps)[0]


def blended_size_measurement(x, R_cam_from_world, camera: Camera, wingspan_m: float, wing_dir_world,
                             weight: float, base_dir_world=None):
    """h(x) and H of the ``"wing"`` size model [reconstructed].

    ``h = (1 - lam) h_plain + lam h_wing`` (centroid and size): the plain model blended with the projected
    length of a wing along ``w`` (from the state's heading before the update, see
    :func:`wing_direction_from_state`) by ``lam`` = ``weight`` (:func:`heading_blend_weight`). The wing
    direction is held fixed within an update: a size does not inform the heading (near a broadside wing
    the size is flat in the heading, and letting it pull the velocity was seen to wreck the track); the
    heading's own uncertainty enters the size noise instead (:meth:`IntruderEKF.update`).
    ``base_dir_world`` (e.g. :func:`broadside_direction_world`) replaces the plain model by the projected
    wing along that direction (the ``"broadside"`` base: off-axis-correct).

    Returns
    -------
    z_pred : (3,) ndarray ``[u_px, v_px, size_px]``
    H : (3, len(x)) ndarray
    """
    lam = float(weight)
    z0 = measurement_function(x, R_cam_from_world, camera, wingspan_m, wing_dir_world=base_dir_world)
    H0 = measurement_jacobian(x, R_cam_from_world, camera, wingspan_m, wing_dir_world=base_dir_world)
    if lam <= 0.0:
        return z0, H0
    z1 = measurement_function(x, R_cam_from_world, camera, wingspan_m, wing_dir_world=wing_dir_world)
    H1 = measurement_jacobian(x, R_cam_from_world, camera, wingspan_m, wing_dir_world=wing_dir_world)
    return (1 - lam) * z0 + lam * z1, (1 - lam) * H0 + lam * H1


def aspect_centroid_cov_px2(x, R_cam_from_world, camera: Camera, wingspan_m: float = 11.0, *,
                            base_dir_world=None, n_headings: int = 12) -> np.ndarray:
    """Second moment of the tips' midpoint about the model's centroid over an unknown wing aspect, (2, 2) px^2.

    The measured centroid is the midpoint of the two tip pixels; for a wing seen obliquely it sits off the
    projection of the wing centre by a second-order perspective term, ``~ fx (b/2)^2 / Z^2`` (1.3 px at 75 m
    on the suite's converging NMAC; 0.07 px at 300 m). A model that does not know the wing's direction (the
    ``range`` / ``broadside`` size models) predicts the centroid of *its* wing (the projection of ``p``, or
    the broadside wing's midpoint with ``base_dir_world``), so the offset of the real wing is an unmodelled
    error. This is its second moment over wings-level headings uniform on [0, 180) deg (``n_headings``
    of them), about the model's prediction: the plain model's aspect noise (issue 14, fifth pass).

    Parameters
    ----------
    x : (6,) or (7,) ndarray
        State (with 7 entries the 7th is the wingspan).
    R_cam_from_world : (3, 3) ndarray
    camera : Camera
    wingspan_m : float
        Used when ``x`` has 6 entries.
    base_dir_world : (3,) ndarray or None
        The model's wing direction (e.g. :func:`broadside_direction_world`); None = the projection of ``p``.
    n_headings : int

    Returns
    -------
    (2, 2) ndarray
    """
    x = np.asarray(x, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    b = x[6] if x.shape[0] == 7 else wingspan_m
    fx, fy, cx, cy = camera.fx_px, camera.fy, camera.cx, camera.cy
    Xc = R @ x[:3]
    if Xc[2] <= 1e-6:
        return np.zeros((2, 2))
    if base_dir_world is None:
        c0 = _pinhole(Xc, fx, fy, cx, cy)[0]
    else:
        c0 = measurement_function(x, R, camera, wingspan_m, wing_dir_world=base_dir_world)[:2]
    psi = np.arange(int(n_headings)) * (np.pi / int(n_headings))
    W = np.stack([-np.sin(psi), np.cos(psi), np.zeros_like(psi)], 1) @ R.T * (0.5 * b)  # (n, 3) camera frame
    Xp, Xm = Xc + W, Xc - W
    if np.any(Xp[:, 2] <= 1e-6) or np.any(Xm[:, 2] <= 1e-6):
        return np.zeros((2, 2))
    mid = 0.5 * (np.stack([fx * Xp[:, 0] / Xp[:, 2], fy * Xp[:, 1] / Xp[:, 2]], 1)
                 + np.stack([fx * Xm[:, 0] / Xm[:, 2], fy * Xm[:, 1] / Xm[:, 2]], 1)) + np.array([cx, cy])
    d = mid - c0
    return d.T @ d / len(psi)


def aspect_size_msd_px2(x, R_cam_from_world, camera: Camera, wingspan_m: float, own_vel_ned_mps, P, *,
                        base_dir_world=None, n_nodes: int = 9) -> float:
    """Mean square of the projected wing length about the base model's size over the heading's uncertainty, px^2.

    The ``"wing"`` size model blends its base (``fx b / range`` or the broadside wing) with the wing along the
    state's heading, ``(1 - lam) h_base + lam h_wing``; the heading's share of the error is the size noise
    ``(lam ds/dpsi sigma_psi)^2`` (:meth:`IntruderEKF.update`). The base's share is not noise-free: a wing seen
    from the side is shorter than the broadside one by up to its whole length, and while the heading is not
    known the base cannot say by how much. This is ``E[(s(psi) - s_base)^2]`` for a wings-level wing with the
    heading ``psi ~ N(psi_hat, sigma_psi^2)`` from ``P`` (Gauss-Hermite, ``n_nodes``), or uniform on [0, 180)
    deg when ``sigma_psi`` exceeds 60 deg or the heading is undefined; the update adds ``(1 - lam)^2`` of it
    (``TrackerOptions.aspect_size_noise``). For a wing on the optical axis at zero elevation and a uniform
    heading it is ``(1 - 2 (2/pi) + 1/2) s^2`` = (0.48 s)^2: the size then bounds the range from above only.

    Parameters
    ----------
    x : (6,) or (7,) ndarray
    R_cam_from_world : (3, 3) ndarray
    camera : Camera
    wingspan_m : float
        Used when ``x`` has 6 entries.
    own_vel_ned_mps : (3,) ndarray
        The own ground velocity (the heading is that of ``v + v_own``).
    P : (n, n) ndarray
        The state covariance (its velocity block gives ``sigma_psi``).
    base_dir_world : (3,) ndarray or None
        The base model's wing direction (:func:`broadside_direction_world`); None = ``fx b / range``.
    n_nodes : int

    Returns
    -------
    float
    """
    x = np.asarray(x, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    s0 = measurement_function(x, R, camera, wingspan_m, wing_dir_world=base_dir_world)[2]
    vi = x[3:6] + np.asarray(own_vel_ned_mps, dtype=np.float64)
    sp = heading_sigma_rad(x, P, own_vel_ned_mps)
    if not np.isfinite(sp) or sp > np.radians(60.0):
        psi = (np.arange(int(n_nodes)) + 0.5) * (np.pi / int(n_nodes))
        wts = np.full(len(psi), 1.0 / len(psi))
    else:
        t, wts = np.polynomial.hermite_e.hermegauss(int(n_nodes))
        psi = np.arctan2(vi[1], vi[0]) + sp * t
        wts = wts / wts.sum()
    s = np.array([measurement_function(x, R, camera, wingspan_m,
                                       wing_dir_world=np.array([-np.sin(a), np.cos(a), 0.0]))[2] for a in psi])
    ok = np.isfinite(s)
    if not ok.any() or not np.isfinite(s0):
        return 0.0
    return float(np.sum(wts[ok] * (s[ok] - s0) ** 2) / np.sum(wts[ok]))


def size_heading_derivative(x, R_cam_from_world, camera: Camera, wingspan_m: float, own_vel_ned_mps) -> float:
    """d(projected wing length)/d(heading) at the state (px/rad), for the heading's share of the size noise
    (the two-tip projection of :func:`measurement_function`)."""
    x = np.asarray(x, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    b = x[6] if x.shape[0] == 7 else wingspan_m
    w, dw, _, h2 = _heading_terms(x, own_vel_ned_mps)
    if h2 < 1e-6:
        return 0.0
    Xc = R @ x[:3]
    d = 0.5 * b * (R @ w)
    up, Ap = _pinhole(Xc + d, camera.fx_px, camera.fy, camera.cx, camera.cy)
    um, Am = _pinhole(Xc - d, camera.fx_px, camera.fy, camera.cx, camera.cy)
    diff = up - um
    return float((diff / np.linalg.norm(diff)) @ (Ap + Am) @ (0.5 * b * (R @ dw)))


def wing_direction_from_alpha(alpha_rad: float, R_cam_from_world) -> np.ndarray:
    """Unit wing direction (NED, horizontal) of a wings-level intruder from alpha.

    ``alpha = fold(yaw_cam - yaw_intruder)`` (``vsaa.conventions.CONVENTIONS['alpha_sign']``), so the
    intruder heading is ``yaw_cam - alpha`` (modulo 180 deg, which does not matter for a line) and its
    wing is perpendicular to it.
    """
    psi = camera_yaw_rad(R_cam_from_world) - float(alpha_rad)
    return np.array([-np.sin(psi), np.cos(psi), 0.0])


def camera_yaw_rad(R_cam_from_world) -> float:
    """Heading of the camera's optical axis in NED (rad): ``atan2(z_e, z_n)`` of the camera z axis."""
    z_world = np.asarray(R_cam_from_world, dtype=np.float64)[2]
    return float(np.arctan2(z_world[1], z_world[0]))


def alpha_function(x, yaw_cam_rad: float, own_vel_ned_mps) -> float:
    """Predicted alpha (rad), ``fold(yaw_cam - atan2(ve_i, vn_i))`` with ``v_i = v + v_own``."""
    vi = np.asarray(x, dtype=np.float64)[3:6] + np.asarray(own_vel_ned_mps, dtype=np.float64)
    return float(fold_half_turn_rad(yaw_cam_rad - np.arctan2(vi[1], vi[0])))


def alpha_jacobian(x, yaw_cam_rad: float, own_vel_ned_mps) -> np.ndarray:
    """Analytic Jacobian of :func:`alpha_function`, (1, len(x))."""
    x = np.asarray(x, dtype=np.float64)
    vi = x[3:6] + np.asarray(own_vel_ned_mps, dtype=np.float64)
    h2 = vi[0] ** 2 + vi[1] ** 2
    H = np.zeros((1, x.shape[0]))
    H[0, 3] = vi[1] / h2
    H[0, 4] = -vi[0] / h2
    return H


def _inv(A):
    """Inverse of a small matrix. ``np.linalg.solve(A, I)`` rather than ``np.linalg.inv``: with a
    multi-threaded OpenBLAS on a busy machine the latter was measured at ~750 us for a 6x6 matrix
    (thread spin-up) against ~20 us here."""
    return np.linalg.solve(A, np.eye(A.shape[0]))


def _check_R(name, R):
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ValueError(f"{name}: expected a (3, 3) rotation matrix, got shape {R.shape}")
    return R


def _vec3(name, v, default=None):
    if v is None:
        return np.zeros(3) if default is None else default
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {v!r}")
    return v


class IntruderEKF:
    """EKF of the intruder's position and velocity relative to the own camera (NED) [reconstructed].

    Attributes follow filterpy: ``x`` (dim_x,), ``P`` (dim_x, dim_x), ``F``, ``Q`` (of the last predict),
    ``H`` (3, dim_x), ``R`` (3, 3), ``y`` innovation, ``S`` its covariance, ``K`` gain, ``nis``.

    Parameters
    ----------
    camera : Camera
    options : TrackerOptions
    """

    def __init__(self, camera: Camera, options: TrackerOptions | None = None):
        if not isinstance(camera, Camera):
            raise ValueError(f"camera: expected a vsaa.camera.Camera, got {type(camera).__name__}")  # noqa: TRY004
        self.camera = camera
        self.options = options or TrackerOptions()
        self.dim_x = 7 if self.options.estimate_wingspan else 6
        self.dim_z = 3
        self.x = np.zeros(self.dim_x)
        self.P = np.eye(self.dim_x)
        self.F = np.eye(self.dim_x)
        self.Q = np.zeros((self.dim_x, self.dim_x))
        self.H = np.zeros((3, self.dim_x))
        o = self.options
        self.R = np.diag([o.sigma_uv_px**2, o.sigma_uv_px**2, o.sigma_size_px**2])
        self.y = np.zeros(3)
        self.S = np.eye(3)
        self.K = np.zeros((self.dim_x, 3))
        self.nis = float("nan")
        self.last_heading_weight = float("nan")
        self.relinearised = False  # the last update iterated (see TrackerOptions.relinearise_threshold)
        self.initialised = False

    # -- helpers ----------------------------------------------------------------------------------
    @property
    def wingspan_m(self) -> float:
        return float(self.x[6]) if self.dim_x == 7 else self.options.wingspan_m

    def hx(self, x, R_cam_from_world, wing_dir_world=None):
        return measurement_function(x, R_cam_from_world, self.camera, self.options.wingspan_m,
                                    wing_dir_world=wing_dir_world)

    def HJacobian(self, x, R_cam_from_world, wing_dir_world=None):
        return measurement_jacobian(x, R_cam_from_world, self.camera, self.options.wingspan_m,
                                    wing_dir_world=wing_dir_world)

    @staticmethod
    def _z(z):
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        if z.shape != (3,):
            raise ValueError(f"z: expected [u_px, v_px, size_px], got {z!r}")
        return z

    # -- initialisation -----------------------------------------------------------------------------
    def initialise(self, z, R_cam_from_world, *, own_vel_ned_mps=None, alpha_rad=None,
                   wing_dir_world=None, alpha_sigma_rad: float | None = None,
                   broadside: bool = False) -> InitResult:
        """Initialise from one measurement: direction from the centroid ray, range from the size.

        Parameters
        ----------
        z : (3,) array_like
            ``[u_px, v_px, size_px]``.
        R_cam_from_world : (3, 3) ndarray
            Own camera attitude at the measurement.
        own_vel_ned_mps : (3,) array_like or None
            Own (camera) velocity; the intruder's ground-velocity prior is converted to a relative one
            with it. None = 0.
        alpha_rad : float or None
            Relative direction angle; when given the intruder's velocity prior is along the heading it
            implies (of the two headings 180 deg apart, the one that closes faster), with the speed
            prior of the options.
        wing_dir_world : (3,) ndarray or None
            Wing direction for the foreshortened size model (see :func:`measurement_function`).
        alpha_sigma_rad : float or None
            Standard deviation of ``alpha_rad`` (default ``options.sigma_alpha_deg``); it sets the spread of
            the heading prior.
        broadside : bool
            Without ``wing_dir_world``: range from the ``"broadside"`` size model (a wing perpendicular to the
            ray, projected through the pinhole; :func:`broadside_direction_world`) instead of ``fx b / s``.

        Returns
        -------
        InitResult
        """
        o, cam = self.options, self.camera
        z = self._z(z)
        R_cw = _check_R("R_cam_from_world", R_cam_from_world)
        v_own = _vec3("own_vel_ned_mps", own_vel_ned_mps)
        if not np.all(np.isfinite(z)):
            return InitResult(False, "missed")
        if not z[2] > 0:
            return InitResult(False, "bad_measurement")
        u, v, s = z
        b = o.wingspan_m
        q = np.array([(u - cam.cx) / cam.fx_px, (v - cam.cy) / cam.fy, 1.0])
        nq = np.linalg.norm(q)
        d_c = q / nq
        R_wc = R_cw.T
        d_w = R_wc @ d_c
        if wing_dir_world is None and broadside:
            wing_dir_world = broadside_direction_world(d_w)
        if wing_dir_world is None:
            r0 = cam.fx_px * b / s
        else:  # s = b |g(d_c)| / r  (g scales as 1 / depth)
            g, _ = _wing_g(d_c, R_cw @ np.asarray(wing_dir_world, dtype=np.float64), cam.fx_px, cam.fy)
            r0 = b * np.linalg.norm(g) / s
        p0 = r0 * d_w
        # Jacobian of p0 wrt (u, v, s, b)
        dd = R_wc @ ((np.eye(3) - np.outer(d_c, d_c)) / nq)
        G = np.zeros((3, 4))
        G[:, 0] = r0 * dd[:, 0] / cam.fx_px
        G[:, 1] = r0 * dd[:, 1] / cam.fy
        G[:, 2] = -p0 / s
        G[:, 3] = p0 / b
        cov_in = np.diag([self.R[0, 0], self.R[1, 1], self.R[2, 2], o.wingspan_sigma_m**2])
        Ppp = G @ cov_in @ G.T
        # Velocity prior
        if alpha_rad is None:
            vi = np.asarray(o.intruder_velocity_prior_ned_mps, dtype=np.float64)
            Pvv = np.diag([o.intruder_speed_sigma_mps**2] * 2 + [o.intruder_vertical_sigma_mps**2])
        else:
            if not np.isfinite(alpha_rad):
                raise ValueError(f"alpha_rad: {alpha_rad!r} is not allowed; expected a finite angle")
            psi = camera_yaw_rad(R_cw) - float(alpha_rad)
            best = None
            for cand in (psi, psi + np.pi):
                h = np.array([np.cos(cand), np.sin(cand), 0.0])
                closing = (o.intruder_speed_prior_mps * h - v_own) @ d_w
                if best is None or closing < best[0]:
                    best = (closing, h)
            h = best[1]
            lat = np.array([-h[1], h[0], 0.0])
            sa = np.radians(o.sigma_alpha_deg) if alpha_sigma_rad is None else float(alpha_sigma_rad)
            vi = o.intruder_speed_prior_mps * h
            Pvv = (o.intruder_speed_prior_sigma_mps**2 * np.outer(h, h)
                   + (o.intruder_speed_prior_mps * sa) ** 2 * np.outer(lat, lat)
                   + o.intruder_vertical_sigma_mps**2 * np.outer([0, 0, 1.0], [0, 0, 1.0]))
        x = np.zeros(self.dim_x)
        x[:3] = p0
        x[3:6] = vi - v_own
        P = np.zeros((self.dim_x, self.dim_x))
        P[:3, :3] = Ppp
        P[3:6, 3:6] = Pvv
        if self.dim_x == 7:
            x[6] = b
            P[6, 6] = o.wingspan_sigma_m**2
            P[:3, 6] = P[6, :3] = G[:, 3] * o.wingspan_sigma_m**2
        self.x, self.P = x, 0.5 * (P + P.T)
        self.initialised = True
        return InitResult(True)

    # -- filter steps -------------------------------------------------------------------------------
    def predict(self, dt_s: float, u=None) -> None:
        """Propagate by ``dt_s`` with the own acceleration ``u`` (NED m/s^2, None = 0)."""
        if not self.initialised:
            raise ValueError("predict: the filter is not initialised; call initialise() first")
        F, Q, B = process_matrices(dt_s, self.options.accel_psd_m2ps3, self.dim_x)
        u = _vec3("u", u)
        self.F, self.Q = F, Q
        self.x = F @ self.x + B @ u
        self.P = F @ self.P @ F.T + Q
        self.P = 0.5 * (self.P + self.P.T)

    def _apply(self, y, H, R) -> float:
        S = H @ self.P @ H.T + R
        Sinv = _inv(S)
        nis = float(y @ Sinv @ y)
        return S, Sinv, nis

    @property
    def _consider(self) -> bool:
        return self.dim_x == 7 and self.options.wingspan_consider

    def _gain(self, H, Sinv):
        K = self.P @ H.T @ Sinv
        if self._consider:
            K[6] = 0.0  # Schmidt: the consider parameter is never updated
        return K

    def _commit(self, y, H, R, S, Sinv):
        K = self._gain(H, Sinv)
        self.x = self.x + K @ y
        I_KH = np.eye(self.dim_x) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T  # Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        self.K = K

    def update(self, z, R_cam_from_world, wing_dir_world=None, *, size_model: str = "range",
               own_vel_ned_mps=None, R=None, heading_weight_max: float = 1.0,
               wing_base: str = "range", aspect_frames: float = 0.0, size_scale: float = 1.0) -> UpdateResult:
        """Measurement update with ``z = [u_px, v_px, size_px]`` (NaN anywhere = missed detection).

        Parameters
        ----------
        z : (3,) array_like
        R_cam_from_world : (3, 3) ndarray
        wing_dir_world : (3,) ndarray or None
            A given wing direction: the foreshortened size model of :func:`measurement_function`
            (``size_model`` must then be ``"range"``).
        size_model : {'range', 'broadside', 'wing'}
            ``'range'``: ``s = fx b / |p|`` (SPEC §7.3). ``'broadside'``: a wings-level wing perpendicular to
            the line of sight projected through the pinhole (:func:`broadside_direction_world`; its direction
            is recomputed from each iterate, its change with ``p`` is left out of ``H``: the pinhole Jacobian
            annihilates it to first order). ``'wing'``: the wing direction from the state's heading, blended
            with the plain model by the heading's certainty (:func:`blended_size_measurement`); needs
            ``own_vel_ned_mps``.
        own_vel_ned_mps : (3,) array_like or None
        R : (3, 3) ndarray or None
            Measurement covariance of this step (default ``self.R``).
        heading_weight_max : float
            Cap on the wing model's blend weight (0 = the plain model; see :func:`run_tracker`, which
            holds it at 0 until alpha has informed the heading).
        wing_base : {'range', 'broadside'}
            The plain model the ``'wing'`` model blends with.
        aspect_frames : float
            > 0: the plain model's centroid gets the aspect noise of :func:`aspect_centroid_cov_px2` (the
            tip midpoint's offset for a wing of unknown direction) times this factor, the number of frames
            that offset stays correlated over (a slowly varying bias; see :func:`~.track.run_tracker`);
            the ``'wing'`` model gets its base model's share, ``(1 - lam)^2`` of it. 0 (default): off.
        size_scale : float
            The share of the modelled size the measurement reads (> 0; :func:`tail_span_scale`): the predicted
            size and its Jacobian row are multiplied by it, the scale held fixed within the update (as the
            wing direction is). Default 1.

        Returns
        -------
        UpdateResult
        """
        if size_model not in ("range", "broadside", "wing"):
            raise ValueError(f"size_model: {size_model!r} is not known; allowed: range, broadside, wing")
        if wing_base not in ("range", "broadside"):
            raise ValueError(f"wing_base: {wing_base!r} is not known; allowed: range, broadside")
        if size_model == "broadside" and wing_dir_world is not None:
            raise ValueError("wing_dir_world: give either a wing direction or size_model='broadside', not both")
        if size_model == "wing" and wing_dir_world is not None:
            raise ValueError("wing_dir_world: give either a wing direction or size_model='wing', not both")
        Rm = self.R if R is None else np.asarray(R, dtype=np.float64)
        if Rm.shape != (3, 3):
            raise ValueError(f"R: expected a (3, 3) covariance, got shape {Rm.shape}")
        if size_model == "wing":
            v_own = _vec3("own_vel_ned_mps", own_vel_ned_mps)
            lam = min(float(heading_weight_max),
                      heading_blend_weight(self.x, self.P, v_own, np.radians(self.options.heading_blend_sigma_deg)))
            b0 = self.options.wingspan_m
            w_dir = wing_direction_from_state(self.x, v_own)
            if lam > 0:  # the heading's uncertainty, held out of the state update, as size noise
                Rc = _check_R("R_cam_from_world", R_cam_from_world)
                ds = size_heading_derivative(self.x, Rc, self.camera, b0, v_own)
                Rm = Rm.copy()
                Rm[2, 2] += (lam * ds * heading_sigma_rad(self.x, self.P, v_own)) ** 2
            if self.options.aspect_size_noise and lam < 1:  # the base's unknown foreshortening
                Rc = _check_R("R_cam_from_world", R_cam_from_world)
                base = broadside_direction_world(self.x[:3]) if wing_base == "broadside" else None
                Rm = Rm.copy()
                Rm[2, 2] += (1.0 - lam) ** 2 * aspect_size_msd_px2(self.x, Rc, self.camera, b0, v_own, self.P,
                                                                   base_dir_world=base)

            def model(xx, R_cw):
                base = broadside_direction_world(xx[:3]) if wing_base == "broadside" else None
                return blended_size_measurement(xx, R_cw, self.camera, b0, w_dir, lam, base)
        elif size_model == "broadside":
            def model(xx, R_cw):
                w_b = broadside_direction_world(xx[:3])
                return self.hx(xx, R_cw, w_b), self.HJacobian(xx, R_cw, w_b)
        else:
            def model(xx, R_cw):
                return self.hx(xx, R_cw, wing_dir_world), self.HJacobian(xx, R_cw, wing_dir_world)
        self.last_heading_weight = lam if size_model == "wing" else float("nan")
        k_size = float(size_scale)
        if not (np.isfinite(k_size) and k_size > 0):
            raise ValueError(f"size_scale: {size_scale!r} is not allowed; expected a finite number > 0")
        if k_size != 1.0:
            unscaled = model

            def model(xx, R_cw):
                h_, H_ = unscaled(xx, R_cw)
                h_, H_ = np.array(h_, dtype=np.float64), np.array(H_, dtype=np.float64)
                h_[2] *= k_size
                H_[2] *= k_size
                return h_, H_
        if not self.initialised:
            raise ValueError("update: the filter is not initialised; call initialise() first")
        if not (np.isfinite(aspect_frames) and aspect_frames >= 0):
            raise ValueError(f"aspect_frames: {aspect_frames!r} is not allowed; expected a finite number >= 0")
        share = (1.0 - lam) ** 2 if size_model == "wing" else (1.0 if wing_dir_world is None else 0.0)
        if aspect_frames > 0 and share > 0:  # the unknown aspect's offset of the tip midpoint (plain model)
            Rc = _check_R("R_cam_from_world", R_cam_from_world)
            use_b = size_model == "broadside" or (size_model == "wing" and wing_base == "broadside")
            base = broadside_direction_world(self.x[:3]) if use_b else None
            Rm = Rm.copy()
            Rm[:2, :2] += aspect_frames * share * aspect_centroid_cov_px2(
                self.x, Rc, self.camera, self.options.wingspan_m, base_dir_world=base)
        z = self._z(z)
        R_cw = _check_R("R_cam_from_world", R_cam_from_world)
        self.nis = float("nan")
        if not np.all(np.isfinite(z)):
            return UpdateResult(False, "missed")
        if not z[2] > 0:
            return UpdateResult(False, "bad_measurement")
        if (R_cw @ self.x[:3])[2] <= 1e-6:
            return UpdateResult(False, "behind_camera")
        h0, H = model(self.x, R_cw)
        y = z - h0
        S, Sinv, nis = self._apply(y, H, Rm)
        self.y, self.S, self.H = y, S, H
        sign, logdet = np.linalg.slogdet(2.0 * np.pi * S)
        loglik = -0.5 * (nis + logdet) if sign > 0 else float("nan")
        if nis > self.options.gate_nis:
            return UpdateResult(False, "gated", nis, 3, loglik)
        plain = self.options.iterations == 1
        if not plain and self.dim_x == 7 and not self._consider and not self.options.iterated_wingspan:
            # span state: the plain update unless its step is far from linear (a long gap, close range)
            plain = True
            if np.isfinite(self.options.relinearise_threshold):
                x1 = self.x + self._gain(H, Sinv) @ y
                if (R_cw @ x1[:3])[2] > 1e-6:
                    lin = model(x1, R_cw)[0] - h0 - H @ (x1 - self.x)
                    plain = float(lin @ _inv(Rm) @ lin) <= self.options.relinearise_threshold
        self.relinearised = not plain
        if plain:
            self._commit(y, H, Rm, S, Sinv)
        else:
            x0, xi = self.x.copy(), self.x.copy()
            Pinv, Rinv = _inv(self.P), _inv(Rm)

            def cost(xx):
                if (R_cw @ xx[:3])[2] <= 1e-6:
                    return np.inf
                r_ = z - model(xx, R_cw)[0]
                d_ = xx - x0
                return float(d_ @ Pinv @ d_ + r_ @ Rinv @ r_)

            c_i = cost(xi)
            for _ in range(self.options.iterations):
                hi, Hi = model(xi, R_cw)
                Si = Hi @ self.P @ Hi.T + Rm
                Ki = self._gain(Hi, _inv(Si))
                step = x0 + Ki @ (z - hi - Hi @ (x0 - xi)) - xi
                # damped Gauss-Newton: halve the step until the MAP cost decreases
                for _ in range(8):
                    c_new = cost(xi + step)
                    if c_new < c_i:
                        break
                    step = 0.5 * step
                else:
                    break
                xi, c_i = xi + step, c_new
                if np.max(np.abs(step)) < 1e-6:
                    break
            Hi = model(xi, R_cw)[1]
            Si = Hi @ self.P @ Hi.T + Rm
            Sinv_i = _inv(Si)
            Ki = self._gain(Hi, Sinv_i)
            I_KH = np.eye(self.dim_x) - Ki @ Hi
            self.P = I_KH @ self.P @ I_KH.T + Ki @ Rm @ Ki.T
            self.P = 0.5 * (self.P + self.P.T)
            self.x, self.K, self.H = xi, Ki, Hi
        self.nis = nis
        return UpdateResult(True, "ok", nis, 3, loglik)

    def update_alpha(self, alpha_rad: float, R_cam_from_world, own_vel_ned_mps,
                     sigma_rad: float | None = None) -> UpdateResult:
        """Scalar update with a relative direction angle (rad); innovation folded modulo 180 deg.

        ``sigma_rad`` is this measurement's standard deviation (e.g. from
        :func:`evaluation.tracking.alpha_noise.alpha_with_sigma`: it grows without bound towards the
        horizontal plane); default ``options.sigma_alpha_deg``. The update is gated at
        ``options.alpha_gate_nis`` (reason ``"gated"``); an infinite sigma is reason ``"uninformative"``.
        """
        if not self.initialised:
            raise ValueError("update_alpha: the filter is not initialised; call initialise() first")
        if alpha_rad is None or not np.isfinite(alpha_rad):
            return UpdateResult(False, "missed")
        R_cw = _check_R("R_cam_from_world", R_cam_from_world)
        v_own = _vec3("own_vel_ned_mps", own_vel_ned_mps)
        vi = self.x[3:6] + v_own
        if np.hypot(vi[0], vi[1]) < 1.0:
            return UpdateResult(False, "heading_undefined")
        yaw = camera_yaw_rad(R_cw)
        H = alpha_jacobian(self.x, yaw, v_own)
        y = np.array([float(fold_half_turn_rad(alpha_rad - alpha_function(self.x, yaw, v_own)))])
        sig = np.radians(self.options.sigma_alpha_deg) if sigma_rad is None else float(sigma_rad)
        if not sig > 0:
            raise ValueError(f"sigma_rad: {sigma_rad!r} is not allowed; expected > 0")
        if not np.isfinite(sig):
            return UpdateResult(False, "uninformative")
        R = np.array([[sig**2]])
        S, Sinv, nis = self._apply(y, H, R)
        if nis > self.options.alpha_gate_nis:
            return UpdateResult(False, "gated", nis, 1)
        self._commit(y, H, R, S, Sinv)
        return UpdateResult(True, "ok", nis, 1)

    # -- derived outputs ----------------------------------------------------------------------------
    def range_m(self) -> float:
        return float(np.linalg.norm(self.x[:3]))

    def range_sigma_m(self) -> float:
        p = self.x[:3]
        J = p / np.linalg.norm(p)
        return float(np.sqrt(max(J @ self.P[:3, :3] @ J, 0.0)))
