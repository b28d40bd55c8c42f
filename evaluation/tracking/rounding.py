"""Frame-to-frame correlation of pixel-rounding errors of the wingtips (issue 14) [reconstructed].

A tip pixel rounded to the lattice has the error ``e(x) = round(x + o) - (x + o)``, a sawtooth of the
sub-pixel phase. Over a uniformly distributed lattice phase ``o`` its autocovariance between two frames
whose exact coordinates differ by ``delta`` is the sawtooth's own::

    E[e(x) e(x + delta)] = (1/12) rho(delta),   rho(delta) = 1 - 6 f (1 - f),   f = frac(delta)
                         = (1/12) (6 / pi^2) sum_n cos(2 pi n delta) / n^2

When the coordinate also carries a Gaussian random displacement (the intruder's attitude jitter moves the
two tips in opposite directions; it does not move their midpoint), ``delta ~ N(mu, s^2)`` and every
harmonic is damped by its characteristic function, ``exp(-2 pi^2 n^2 s^2)``
(:func:`sawtooth_correlation`). This is the exact correlation of the rounding errors, which the EKF's
white measurement noise does not have; :func:`rounding_inflation` turns it into a variance factor per
measurement.

Why the tips and not the centroid: the centroid and the size are the mean and the distance of two
*independently* rounded tips. On an encounter whose image stands still (own straight, intruder dead
ahead) the centroid does not move, but each tip moves outward as the span grows, and each tip jitters
with the intruder's roll and yaw: the centroid's rounding error decorrelates at the tips' rate, not at
the centroid's. The first model (:func:`evaluation.tracking.track.run_tracker` with ``rounding=None``) took
the centroid's own predicted motion and counted a still centroid as one frame of information per
correlation length, which left the filter conservative on those encounters (ANEES 2.6-3.4 against a lower
95 % bound of 3.56; evaluation/tracking/README.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsaa.camera import Camera

__all__ = ["RoundingOptions", "rounding_inflation", "sawtooth_correlation", "span_jitter_sd_px",
           "tip_jitter_sd_px", "tips_history_px"]


@dataclass(frozen=True, kw_only=True)
class RoundingOptions:
    """Options of the tip-rounding correlation model (:func:`rounding_inflation`).

    Parameters
    ----------
    attitude_sigma_deg : float
        Standard deviation of the intruder's roll and yaw jitter (>= 0; default 1 deg, the suite's).
    attitude_tau_s : float
        Its correlation time (> 0; default 0.5 s: the scenario model's first-order jitter, ``jitter_tau_s``).
    window_frames : int
        At most this many past measured frames of the track enter the correlation (>= 1; default 150; the
        tracker also caps it by ``decorrelation_max``).
    n_harmonics : int
        Harmonics of the damped series (>= 8; default 8; see :func:`sawtooth_correlation`).
    size_jitter : bool
        Also add the size's own share of that attitude jitter to the size variance (the first-order change of
        the projected span under roll and yaw, :func:`span_jitter_sd_px`, times the first-order process's
        long-run variance factor ``(1 + rho) / (1 - rho)``, ``rho = exp(-dt / tau)``), for a caller that does
        not model it otherwise (default False: the caller's ``sigma_size_px`` covers it; the encounter
        benchmark's ``size_noise_model = 'attitude'`` sets it).
    """

    attitude_sigma_deg: float = 1.0
    attitude_tau_s: float = 0.5
    window_frames: int = 150
    n_harmonics: int = 8
    size_jitter: bool = False

    def __post_init__(self):
        if not (np.isfinite(self.attitude_sigma_deg) and self.attitude_sigma_deg >= 0):
            raise ValueError(f"attitude_sigma_deg: {self.attitude_sigma_deg!r} is not allowed; expected a finite "
                             "number >= 0")
        for name in ("attitude_tau_s",):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number > 0")
        for name, lo in (("window_frames", 1), ("n_harmonics", 8)):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= lo):
                raise ValueError(f"{name}: {v!r} is not allowed; expected an integer >= {lo}")


def _smoothed_sawtooth(f0, s):
    """``E[rho(f0 + s Z)]``, Z standard normal, exactly: the piecewise quadratic against the Gaussian on the
    unit intervals within 1 px of ``f0`` in [0, 1) (the Gaussian's mass beyond, 6.7 sigma at s = 0.15, is negligible)."""
    from scipy.special import ndtr

    out = np.zeros_like(f0)
    inv_s = 1.0 / s
    for m in (-1, 0, 1):  # on [m, m + 1]: rho = (1 + 6m + 6m^2) - (6 + 12m) y + 6 y^2
        za, zb = (m - f0) * inv_s, (m + 1 - f0) * inv_s
        pa, pb = np.exp(-0.5 * za**2) / np.sqrt(2 * np.pi), np.exp(-0.5 * zb**2) / np.sqrt(2 * np.pi)
        m0 = ndtr(zb) - ndtr(za)
        m1 = pa - pb
        m2 = m0 + za * pa - zb * pb
        ey = f0 * m0 + s * m1
        ey2 = f0**2 * m0 + 2 * f0 * s * m1 + s**2 * m2
        out += (1 + 6 * m + 6 * m * m) * m0 - (6 + 12 * m) * ey + 6 * ey2
    return out


def sawtooth_correlation(delta_px, jitter_var_px2=0.0, n_harmonics: int = 8) -> np.ndarray:
    """Correlation coefficient of the rounding errors of one coordinate at two frames.

    Parameters
    ----------
    delta_px : array_like
        Deterministic difference of the coordinate's exact values between the two frames (pixels).
    jitter_var_px2 : array_like
        Variance of the Gaussian random part of that difference (px^2, >= 0; broadcast with ``delta_px``).
    n_harmonics : int
        Harmonics of the damped Fourier series used where the jitter's sigma exceeds 0.15 px (>= 8: every
        harmonic beyond is damped below exp(-28)); below it the Gaussian-smoothed sawtooth is integrated
        exactly (:func:`_smoothed_sawtooth`).

    Returns
    -------
    ndarray
        ``rho`` in [-1/2, 1], broadcast shape (1 at ``delta`` = 0 without jitter).
    """
    d = np.asarray(delta_px, dtype=np.float64)
    s2 = np.asarray(jitter_var_px2, dtype=np.float64)
    if np.any(s2 < 0):
        raise ValueError("jitter_var_px2: variances must be >= 0")
    if n_harmonics < 8:
        raise ValueError(f"n_harmonics: {n_harmonics!r} is not allowed; expected an integer >= 8")
    d, s2 = np.broadcast_arrays(d, s2)
    shape = d.shape
    d, s2 = d.reshape(-1), s2.reshape(-1)
    f = d - np.floor(d)
    out = 1.0 - 6.0 * f * (1.0 - f)
    sd = np.sqrt(s2)
    small = (sd > 0) & (sd <= 0.15)
    if small.any():
        out[small] = _smoothed_sawtooth(f[small], sd[small])
    big = sd > 0.15
    if big.any():
        fb, qb = f[big], np.exp(-2.0 * np.pi**2 * s2[big])
        acc = np.zeros_like(fb)
        for n in range(1, n_harmonics + 1):
            acc += qb ** (n * n) * np.cos(2.0 * np.pi * n * fb) / n**2
        out[big] = (6.0 / np.pi**2) * acc
    return out.reshape(shape)


def trend_inflation(C, t_s) -> float:
    """Smallest factor on white noise that covers correlated errors for a white-weighted straight-line fit.

    The frames' errors have correlation ``C`` (W, W). A tracker with a constant-velocity model and white
    measurement noise fits, in effect, a level and a slope with equal weights: ``theta = (A' A)^-1 A' z``
    with ``A = [1, t - t_last]``. Its true covariance under ``C`` is the sandwich ``(A' A)^-1 A' C A (A' A)^-1``,
    while it believes ``f (A' A)^-1``; the factor is the largest eigenvalue of ``(A' A)^-1 A' C A``, so that
    the believed covariance is no smaller than the true one in any direction of ``[level, slope]``: W for a
    frozen coordinate (W equal errors: one frame's worth on the level), 1 for white errors, and above 1 for
    a slow steady drift, whose rounded value is a staircase that misleads the slope over less than a step.

    Parameters
    ----------
    C : (W, W) ndarray
    t_s : (W,) ndarray
        Frame times (the last one is the current frame).

    Returns
    -------
    float
        The factor (> 0; the caller clips it to ``[1, W]``).
    """
    C = np.asarray(C, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    W = len(t)
    if C.shape != (W, W):
        raise ValueError(f"C: expected shape ({W}, {W}) matching t_s, got {C.shape}")
    if W < 2:
        return 1.0
    span = t[-1] - t[0]
    if not span > 0:
        return float(C.sum() / W)
    A = np.column_stack([np.ones(W), (t - t[-1]) / span])
    Li = np.linalg.inv(np.linalg.cholesky(A.T @ A))
    return float(max(np.linalg.eigvalsh(Li @ (A.T @ C @ A) @ Li.T).max(), 1e-12))


def tips_history_px(p_ned_m, R_cam_from_world, camera: Camera, wingspan_m: float, wing_dir_world=None):
    """Projected tips of a wing at relative positions ``p`` (W, 3) seen with attitudes ``R`` (W, 3, 3).

    ``wing_dir_world`` (3,) or (W, 3): the wing's unit direction; None = broadside (horizontal and
    perpendicular to each line of sight; along east where the line of sight is vertical).

    Returns
    -------
    tips : (W, 2, 2) ndarray
        ``[[u_left, v_left], [u_right, v_right]]`` per frame (NaN behind the camera).
    """
    p = np.atleast_2d(np.asarray(p_ned_m, dtype=np.float64))
    R = np.asarray(R_cam_from_world, dtype=np.float64).reshape(-1, 3, 3)
    if wing_dir_world is None:
        h = np.hypot(p[:, 0], p[:, 1])
        ok = h > 1e-9
        w = np.where(ok[:, None], np.stack([-p[:, 1], p[:, 0], np.zeros(len(p))], 1) / np.where(ok, h, 1)[:, None],
                     [0.0, 1.0, 0.0])
    else:
        w = np.broadcast_to(np.asarray(wing_dir_world, dtype=np.float64), p.shape)
    out = np.full((len(p), 2, 2), np.nan)
    for i, sgn in enumerate((-1.0, 1.0)):
        Xc = np.einsum("nij,nj->ni", R, p + sgn * 0.5 * wingspan_m * w)
        front = Xc[:, 2] > 1e-6
        Z = np.where(front, Xc[:, 2], 1.0)
        out[:, i, 0] = np.where(front, camera.fx_px * Xc[:, 0] / Z + camera.cx, np.nan)
        out[:, i, 1] = np.where(front, camera.fy * Xc[:, 1] / Z + camera.cy, np.nan)
    return out


def tip_jitter_sd_px(p_ned_m, R_cam_from_world, camera: Camera, wingspan_m: float, wing_dir_world,
                     attitude_sigma_rad: float) -> np.ndarray:
    """Standard deviation of each tip's pixel coordinates under the intruder's roll and yaw jitter, (2, 2).

    A roll ``phi`` moves the tips by ``+-(b/2) phi`` along the body's down axis, a yaw ``psi`` by
    ``-+(b/2) psi`` along its forward axis (a wings-level intruder whose wing is ``wing_dir_world``);
    first order through the pinhole at each tip. Rows: left, right tip; columns: u, v.
    """
    p = np.asarray(p_ned_m, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    w = np.asarray(wing_dir_world, dtype=np.float64)
    down = np.array([0.0, 0.0, 1.0])
    fwd = np.cross(w, down)  # x_b = y_b x z_b
    out = np.zeros((2, 2))
    for i, sgn in enumerate((-1.0, 1.0)):
        X, Y, Z = R @ (p + sgn * 0.5 * wingspan_m * w)
        if Z <= 1e-6:
            return np.zeros((2, 2))
        A = np.array([[camera.fx_px / Z, 0.0, -camera.fx_px * X / Z**2], [0.0, camera.fy / Z, -camera.fy * Y / Z**2]])
        g = 0.5 * wingspan_m * attitude_sigma_rad * np.stack([A @ R @ down, A @ R @ fwd], 1)  # (2 axes, 2 angles)
        out[i] = np.sqrt(np.sum(g**2, axis=1))
    return out


def span_jitter_sd_px(p_ned_m, R_cam_from_world, camera: Camera, wingspan_m: float, wing_dir_world,
                      attitude_sigma_rad: float) -> float:
    """Standard deviation of the image span (px) under the intruder's roll and yaw jitter, first order.

    A roll ``phi`` moves the tips by ``+-(b/2) phi`` along the body's down axis and a yaw by ``-+(b/2) psi`` along
    its forward axis (:func:`tip_jitter_sd_px`); the span changes by the difference of the two tips' pixel
    motions along the image direction ``s_hat`` from the left to the right tip:
    ``d span = (b/2) angle s_hat . (A_r + A_l) R d`` with ``A`` the pinhole Jacobian at each tip and ``d`` the
    body axis. It vanishes for a wing seen square-on (roll moves the tips across the span, yaw in depth) and
    grows with the foreshortening; 0 where a tip is behind the camera.
    """
    p = np.asarray(p_ned_m, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    w = np.asarray(wing_dir_world, dtype=np.float64)
    down = np.array([0.0, 0.0, 1.0])
    fwd = np.cross(w, down)
    uv, A = [], []
    for sgn in (-1.0, 1.0):
        X, Y, Z = R @ (p + sgn * 0.5 * wingspan_m * w)
        if Z <= 1e-6:
            return 0.0
        uv.append(np.array([camera.fx_px * X / Z, camera.fy * Y / Z]))
        A.append(np.array([[camera.fx_px / Z, 0.0, -camera.fx_px * X / Z**2],
                           [0.0, camera.fy / Z, -camera.fy * Y / Z**2]]))
    d = uv[1] - uv[0]
    n = np.linalg.norm(d)
    if not n > 0:
        return 0.0
    s_hat = d / n
    g = [0.5 * wingspan_m * attitude_sigma_rad * s_hat @ (A[0] + A[1]) @ R @ ax for ax in (down, fwd)]
    return float(np.hypot(*g))


def rounding_inflation(tips_px, t_s, jitter_sd_px, options: RoundingOptions | None = None, *,
                       span_sd_px: float = 0.0) -> np.ndarray:
    """Variance factors of the rounding share of ``[u, v, size]`` at the last of ``W`` frames.

    The centroid is the mean of the two rounded tips and the size their distance (along the wing's image
    direction ``w`` at the last frame). Both tips are rounded on one lattice (one sub-pixel phase per axis),
    so the covariance of the centroid's errors between frames i and j (in units of 1/12 px^2) is
    ``(rho_ll + rho_rr + rho_lr + rho_rl) / 4`` and that of the size ``sum_a w_a^2 (rho_ll + rho_rr - rho_lr -
    rho_rl)``, each ``rho`` the sawtooth correlation (:func:`sawtooth_correlation`) of the two coordinates'
    difference: a tip with itself ``x_i - x_j`` with the jitter's share ``2 sd^2 (1 - exp(-lag / tau))`` (the
    first-order jitter of the scenario model), one tip with the other ``x_r,i - x_l,j``, whose jitter (the
    tips move in opposite directions) has ``2 sd^2 (1 + exp(-lag / tau))`` and to which the span's own
    uncertainty ``(w_a span_sd)^2`` is added (the cross terms then fade where the span is not known to a
    fraction of a pixel, and the tips count as independently rounded). The factor is
    :func:`trend_inflation` of that covariance over the white one the filter assumes (1/24 px^2 per centroid
    axis, 1/6 px^2 for the size: two independent tips), at least 1: up to ``W`` for a frozen coordinate (one
    frame's worth of information), and up to ``2 W`` where the shared lattice makes the two tips' errors add
    (a frozen wing whose span is a whole number of pixels: the centroid's error is a tip's, twice the variance
    assumed).

    Parameters
    ----------
    tips_px : (W, 2, 2) ndarray
        Predicted exact tips of the track's last ``W`` measured frames (oldest first; the current frame
        last), ``[[u_l, v_l], [u_r, v_r]]``.
    t_s : (W,) ndarray
        Their times.
    jitter_sd_px : (2, 2) ndarray
        Each tip coordinate's jitter standard deviation (:func:`tip_jitter_sd_px`).
    options : RoundingOptions or None
    span_sd_px : float
        Standard deviation of the predicted span (px, >= 0).

    Returns
    -------
    (3,) ndarray
        Factors for u, v and size (>= 1).
    """
    o = options or RoundingOptions()
    T = np.asarray(tips_px, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    if T.ndim != 3 or T.shape[1:] != (2, 2) or len(t) != len(T):
        raise ValueError(f"tips_px: expected shape (W, 2, 2) matching t_s ({len(t)},), got {T.shape}")
    if not (np.isfinite(span_sd_px) and span_sd_px >= 0):
        raise ValueError(f"span_sd_px: {span_sd_px!r} is not allowed; expected a finite number >= 0")
    sd = np.asarray(jitter_sd_px, dtype=np.float64).reshape(2, 2)
    W = len(T)
    if W < 2 or not np.all(np.isfinite(T)):
        return np.ones(3)
    lag = np.abs(t[:, None] - t[None, :])
    ex = np.exp(-lag / o.attitude_tau_s)
    wv = T[-1, 1] - T[-1, 0]
    nw = np.linalg.norm(wv)
    w = wv / nw if nw > 0 else np.array([1.0, 0.0])
    L, Rt = T[:, 0, :], T[:, 1, :]  # (W, axis)
    # per axis: [L with L, R with R, R_i with L_j]
    d = np.stack([np.stack([L[:, a, None] - L[None, :, a], Rt[:, a, None] - Rt[None, :, a],
                            Rt[:, a, None] - L[None, :, a]]) for a in range(2)])  # (axis, 3, W, W)
    v = np.stack([np.stack([2 * sd[0, a] ** 2 * (1 - ex), 2 * sd[1, a] ** 2 * (1 - ex),
                            sd[0, a] ** 2 + sd[1, a] ** 2 + 2 * sd[0, a] * sd[1, a] * ex + (w[a] * span_sd_px) ** 2])
                  for a in range(2)])
    rho = sawtooth_correlation(d, v, o.n_harmonics)
    cross = [rho[a, 2] + rho[a, 2].T for a in range(2)]
    cov_c = [(rho[a, 0] + rho[a, 1] + cross[a]) / 0.5 / 4 for a in range(2)]  # over the assumed 2/4
    cov_s = sum(w[a] ** 2 * (rho[a, 0] + rho[a, 1] - cross[a]) for a in range(2)) / 2.0
    return np.array([max(trend_inflation(c, t), 1.0) for c in (*cov_c, cov_s)])
