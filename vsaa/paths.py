"""Flight paths: the own aircraft's kinematic coordinated-turn model and the intruder's double integrator.

All trajectories are sampled on a common clock (default 100 Hz) in the NED world frame (metres,
seconds, radians inside). The own aircraft flies at constant airspeed in coordinated turns, so its bank
angle obeys ``tan(phi) = V * psi_dot / g`` and its pitch follows the flight-path angle (no wind, no angle
of attack: a kinematic model, as the thesis' HIL simulator's own-aircraft path is reproduced only in
shape). Two path families (SPEC §3):

* ``sinusoidal``: lateral offset ``A sin(2 pi t / T)`` around a straight track; the along-track speed is
  ``sqrt(V^2 - y'(t)^2)`` so that the ground speed stays exactly ``V``;
* ``zigzag``: straight legs at +-``zigzag_half_angle_deg`` to the track, joined by turns whose bank
  ramps at a finite roll rate up to ``max_bank_deg`` and back.

Defaults (the booklet leaves them open): V = 25 m/s, 120 m above the reference ground point, 70 s,
sinusoid A = 40 m, T = 20 s (peak bank ~ 22 deg); zigzag legs 10 s at +-20 deg, bank <= 30 deg at 30 deg/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .conventions import RigidTransform, body_from_cam_rotation, world_from_body_rotation

G_MPS2 = 9.80665

__all__ = [
    "G_MPS2",
    "CameraMount",
    "OwnPathOptions",
    "Trajectory",
    "closest_approach",
    "encounter_from_cpa",
    "encounter_from_geometry",
    "intruder_track",
    "own_trajectory",
]


@dataclass(frozen=True, kw_only=True)
class CameraMount:
    """Camera mounting on the airframe: mount angles (deg) on top of the forward mount, lever arm (m)."""

    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    lever_arm_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def body_from_cam(self) -> RigidTransform:
        R = body_from_cam_rotation(np.radians(self.roll_deg), np.radians(self.pitch_deg),
                                   np.radians(self.yaw_deg))
        return RigidTransform(R, np.asarray(self.lever_arm_body_m, dtype=np.float64))


@dataclass(frozen=True, kw_only=True)
class OwnPathOptions:
    """Own-aircraft path parameters (degrees, metres, seconds at this interface).

    Parameters
    ----------
    kind : {'sinusoidal', 'zigzag', 'straight'}
    speed_mps : float
        Constant ground speed (no wind), > 0.
    altitude_m : float
        Height above the world origin (NED ``d = -altitude_m``).
    duration_s, rate_hz : float
        Length and sampling rate; the thesis uses >= 70 s at 100 Hz.
    heading_deg : float
        Direction of the mean track (0 = north).
    start_n_m, start_e_m : float
        Start position.
    amplitude_m, period_s : float
        Sinusoid lateral amplitude and period (needs ``2 pi A / T < V``).
    zigzag_half_angle_deg, zigzag_leg_s : float
        Heading offset of each leg from the track and the time between turn centres.
    max_bank_deg, roll_rate_deg_s : float
        Bank limit and roll rate of the zigzag turns.
    climb_rate_mps : float
        Constant climb rate (positive up); pitch follows the flight-path angle.
    turbulence_deg : float
        Standard deviation of a first-order Gauss-Markov attitude disturbance (roll, pitch, yaw) added on
        top of the kinematic attitude; 0 disables it (the attitude is then exactly consistent with the
        trajectory).
    turbulence_tau_s : float
        Correlation time of that disturbance.
    seed : int
        Seed of the turbulence.
    """

    kind: Literal["sinusoidal", "zigzag", "straight"] = "sinusoidal"
    speed_mps: float = 25.0
    altitude_m: float = 120.0
    duration_s: float = 70.0
    rate_hz: float = 100.0
    heading_deg: float = 0.0
    start_n_m: float = 0.0
    start_e_m: float = 0.0
    amplitude_m: float = 40.0
    period_s: float = 20.0
    zigzag_half_angle_deg: float = 20.0
    zigzag_leg_s: float = 10.0
    max_bank_deg: float = 30.0
    roll_rate_deg_s: float = 30.0
    climb_rate_mps: float = 0.0
    turbulence_deg: float = 0.0
    turbulence_tau_s: float = 1.0
    seed: int = 0

    def __post_init__(self):
        if self.kind not in ("sinusoidal", "zigzag", "straight"):
            raise ValueError(f"kind: {self.kind!r} is not known; allowed: sinusoidal, zigzag, straight")
        for name in ("speed_mps", "duration_s", "rate_hz", "period_s", "zigzag_leg_s", "roll_rate_deg_s",
                     "turbulence_tau_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: {getattr(self, name)!r} is not allowed; expected > 0")
        if not 0 < self.max_bank_deg < 80:
            raise ValueError(f"max_bank_deg: {self.max_bank_deg!r} is not allowed; expected 0 < x < 80")
        if self.amplitude_m < 0 or self.turbulence_deg < 0:
            raise ValueError("amplitude_m and turbulence_deg must be >= 0")
        if abs(self.climb_rate_mps) >= self.speed_mps:
            raise ValueError(f"climb_rate_mps: {self.climb_rate_mps!r} must be smaller than speed_mps")
        if self.kind == "sinusoidal" and 2 * np.pi * self.amplitude_m / self.period_s >= 0.9 * self.speed_mps:
            raise ValueError(f"amplitude_m: {self.amplitude_m!r} too large for period_s={self.period_s} and "
                             f"speed_mps={self.speed_mps}; need 2*pi*A/T < 0.9*V")
        if not 0 < self.zigzag_half_angle_deg < 80:
            raise ValueError(f"zigzag_half_angle_deg: {self.zigzag_half_angle_deg!r} not in (0, 80)")


@dataclass(frozen=True)
class Trajectory:
    """A sampled rigid-body trajectory in NED.

    Attributes
    ----------
    t_s : (N,) ndarray
    pos_ned_m, vel_ned_mps, acc_ned_mps2 : (N, 3) ndarray
    roll_rad, pitch_rad, yaw_rad : (N,) ndarray
        ZYX Euler attitude, ``R_world_from_body = Rz(yaw) Ry(pitch) Rx(roll)``.
    body_rates_radps : (N, 3) ndarray
        Angular velocity (p, q, r) in the body frame.
    """

    t_s: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    body_rates_radps: np.ndarray
    info: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.t_s)

    @property
    def R_world_from_body(self) -> np.ndarray:
        """(N, 3, 3) ndarray."""
        return world_from_body_rotation(self.roll_rad, self.pitch_rad, self.yaw_rad)

    def world_from_body(self, i: int) -> RigidTransform:
        return RigidTransform(world_from_body_rotation(self.roll_rad[i], self.pitch_rad[i], self.yaw_rad[i]),
                              self.pos_ned_m[i])

    def cam_from_world(self, i: int, mount: CameraMount | None = None) -> RigidTransform:
        """OpenCV camera from NED world at sample ``i``."""
        mount = mount or CameraMount()
        return (self.world_from_body(i) @ mount.body_from_cam).inverse()

    def cam_from_world_all(self, mount: CameraMount | None = None):
        """Vectorised poses: ``R`` (N, 3, 3) and ``t`` (N, 3) of cam_from_world."""
        mount = mount or CameraMount()
        bc = mount.body_from_cam
        R_wc = self.R_world_from_body @ bc.R
        C = self.pos_ned_m + self.R_world_from_body @ bc.t
        R_cw = np.transpose(R_wc, (0, 2, 1))
        return R_cw, -np.einsum("nij,nj->ni", R_cw, C)

    def slice(self, idx) -> Trajectory:
        return Trajectory(self.t_s[idx], self.pos_ned_m[idx], self.vel_ned_mps[idx], self.acc_ned_mps2[idx],
                          self.roll_rad[idx], self.pitch_rad[idx], self.yaw_rad[idx],
                          self.body_rates_radps[idx], dict(self.info))


def _euler_rates_to_body(roll, pitch, droll, dpitch, dyaw):
    p = droll - dyaw * np.sin(pitch)
    q = dpitch * np.cos(roll) + dyaw * np.sin(roll) * np.cos(pitch)
    r = -dpitch * np.sin(roll) + dyaw * np.cos(roll) * np.cos(pitch)
    return np.stack([p, q, r], -1)


def _cumtrapz(y, dx):
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dx, axis=0)
    return out


def _zigzag_bank_profile(opts: OwnPathOptions, t_fine):
    """Bank angle (rad) on the fine grid: trapezoidal roll-in/roll-out at each leg junction."""
    V, g = opts.speed_mps, G_MPS2
    dpsi = 2 * np.radians(opts.zigzag_half_angle_deg)
    p = np.radians(opts.roll_rate_deg_s)
    phi_max = np.radians(opts.max_bank_deg)

    def heading_change(phi_peak):
        # Trapezoid: ramp to phi_peak, hold, ramp down; heading change of the two ramps by quadrature.
        tr = phi_peak / p
        s = np.linspace(0, tr, 401)
        ramp = np.trapz(g * np.tan(p * s) / V, s)
        return 2 * ramp, tr

    ramps, tr = heading_change(phi_max)
    if ramps <= dpsi:
        hold = (dpsi - ramps) / (g * np.tan(phi_max) / V)
        peak = phi_max
    else:  # triangular: solve for the peak bank that gives exactly dpsi
        lo, hi = 0.0, phi_max
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if heading_change(mid)[0] < dpsi else (lo, mid)
        peak, hold = 0.5 * (lo + hi), 0.0
        tr = peak / p
    turn_s = 2 * tr + hold
    if turn_s >= opts.zigzag_leg_s:
        raise ValueError(f"zigzag_leg_s: {opts.zigzag_leg_s!r} is shorter than one turn ({turn_s:.2f} s); "
                         "increase it or the roll rate / bank limit")
    # The first leg is half as long so that the mean track follows heading_deg.
    phi = np.zeros_like(t_fine)
    k = 0
    centre = opts.zigzag_leg_s / 2.0
    while centre - turn_s / 2 < t_fine[-1]:
        sign = 1.0 if k % 2 == 0 else -1.0  # first leg is to the left of the track, so turn right first
        t0 = centre - turn_s / 2
        tau = t_fine - t0
        prof = np.clip(np.minimum(p * tau, p * (turn_s - tau)), 0.0, peak)
        prof = np.where((tau >= 0) & (tau <= turn_s), prof, 0.0)
        phi += sign * prof
        centre += opts.zigzag_leg_s
        k += 1
    return phi, {"turn_s": turn_s, "peak_bank_deg": float(np.degrees(peak)), "hold_s": hold}


def own_trajectory(opts: OwnPathOptions | None = None) -> Trajectory:
    """Sample the own aircraft's path.

    Parameters
    ----------
    opts : OwnPathOptions

    Returns
    -------
    Trajectory
        With ``info`` holding derived figures (peak bank, turn time, options).
    """
    opts = opts or OwnPathOptions()
    n = round(opts.duration_s * opts.rate_hz) + 1
    t = np.arange(n) / opts.rate_hz
    V, g = opts.speed_mps, G_MPS2
    psi0 = np.radians(opts.heading_deg)
    vz_up = opts.climb_rate_mps
    Vh = np.sqrt(V**2 - vz_up**2)  # horizontal speed
    info = {"kind": opts.kind}

    if opts.kind in ("sinusoidal", "straight"):
        A = opts.amplitude_m if opts.kind == "sinusoidal" else 0.0
        w = 2 * np.pi / opts.period_s
        # Track frame (x along track, y right of it): y = A sin(wt) exactly.
        yd, ydd, yddd = A * w * np.cos(w * t), -A * w**2 * np.sin(w * t), -A * w**3 * np.cos(w * t)
        y = A * np.sin(w * t)
        xd = np.sqrt(Vh**2 - yd**2)
        xdd = -yd * ydd / xd
        # x by fine quadrature of xd (Simpson on a 16x grid) for ~1e-10 m accuracy.
        sub = 16
        tf = np.linspace(0, t[-1], (n - 1) * sub + 1)
        xdf = np.sqrt(Vh**2 - (A * w * np.cos(w * tf))**2)
        xf = _cumtrapz(xdf, tf[1] - tf[0])
        # Richardson-corrected trapezoid: compare with half resolution
        xf2 = _cumtrapz(xdf[::2], 2 * (tf[1] - tf[0]))
        x = xf[::sub] + (xf[::sub] - xf2[::sub // 2]) / 3.0
        chi = np.arctan2(yd, xd)                   # track angle relative to the mean track
        chid = (xd * ydd - yd * xdd) / Vh**2       # its rate
        xddd = -(ydd**2 + yd * yddd) / xd - xdd**2 / xd
        chidd = ((xd * yddd - yd * xddd) * Vh**2) / Vh**4  # d/dt of (xd ydd - yd xdd)/Vh^2 (Vh const)
        yaw = psi0 + chi
        yaw_rate = chid
        roll = np.arctan(V * yaw_rate / g)
        roll_rate = (V / g) * chidd / (1 + (V * yaw_rate / g) ** 2)
        n_t, e_t = x, y
        vn_t, ve_t = xd, yd
        an_t, ae_t = xdd, ydd
    else:
        sub = 16
        tf = np.linspace(0, t[-1], (n - 1) * sub + 1)
        phi_f, zinfo = _zigzag_bank_profile(opts, tf)
        info.update(zinfo)
        psid_f = g * np.tan(phi_f) / V
        chi_f = _cumtrapz(psid_f, tf[1] - tf[0]) - np.radians(opts.zigzag_half_angle_deg)
        vn_f, ve_f = Vh * np.cos(chi_f), Vh * np.sin(chi_f)
        n_f = _cumtrapz(vn_f, tf[1] - tf[0])
        e_f = _cumtrapz(ve_f, tf[1] - tf[0])
        chi = chi_f[::sub]
        yaw = psi0 + chi
        yaw_rate = psid_f[::sub]
        roll = phi_f[::sub]
        roll_rate = np.gradient(phi_f, tf)[::sub]
        n_t, e_t = n_f[::sub], e_f[::sub]
        vn_t, ve_t = vn_f[::sub], ve_f[::sub]
        an_t, ae_t = -ve_t * yaw_rate, vn_t * yaw_rate

    c, s = np.cos(psi0), np.sin(psi0)
    pos = np.stack([opts.start_n_m + c * n_t - s * e_t, opts.start_e_m + s * n_t + c * e_t,
                    -opts.altitude_m - vz_up * t], -1)
    vel = np.stack([c * vn_t - s * ve_t, s * vn_t + c * ve_t, np.full(n, -vz_up)], -1)
    acc = np.stack([c * an_t - s * ae_t, s * an_t + c * ae_t, np.zeros(n)], -1)
    pitch = np.full(n, np.arcsin(vz_up / V))
    rates = _euler_rates_to_body(roll, pitch, roll_rate, np.zeros(n), yaw_rate)
    if opts.turbulence_deg > 0:
        rng = np.random.default_rng(opts.seed)
        dt = 1.0 / opts.rate_hz
        a = np.exp(-dt / opts.turbulence_tau_s)
        sd = np.radians(opts.turbulence_deg)
        dist = np.zeros((n, 3))
        dist[0] = rng.normal(0, sd, 3)
        drive = rng.normal(0, sd * np.sqrt(1 - a * a), (n, 3))
        for i in range(1, n):
            dist[i] = a * dist[i - 1] + drive[i]
        roll, pitch, yaw = roll + dist[:, 0], pitch + dist[:, 1], yaw + dist[:, 2]
        d_rates = np.gradient(dist, t, axis=0)
        rates = _euler_rates_to_body(roll, pitch, roll_rate + d_rates[:, 0], d_rates[:, 1],
                                     yaw_rate + d_rates[:, 2])
    info["peak_bank_deg"] = float(np.degrees(np.max(np.abs(roll))))
    return Trajectory(t, pos, vel, acc, roll, pitch, yaw, rates, info)


def intruder_track(p0_ned_m, v_ned_mps, t_s, *, accel_noise_mps2: float = 0.0,
                   attitude_jitter_deg: float = 0.0, jitter_tau_s: float = 0.5, seed: int = 0) -> Trajectory:
    """Intruder as a double integrator on a straight, level, wings-level path.

    Parameters
    ----------
    p0_ned_m, v_ned_mps : (3,) array_like
        Position at ``t_s[0]`` and velocity.
    t_s : (N,) ndarray
        Sample times (the own trajectory's clock).
    accel_noise_mps2 : float
        Standard deviation of a white-noise acceleration (per sample, integrated exactly); 0 = constant
        velocity.
    attitude_jitter_deg : float
        Gauss-Markov roll/pitch/yaw jitter on top of the wings-level attitude (the "fixed model airplane in
        wind" case of thesis 1.3); the ground-truth tips follow the jittered attitude.
    seed : int

    Returns
    -------
    Trajectory
        Yaw along the horizontal velocity, pitch along the flight-path angle, roll 0 (+ jitter).
    """
    t = np.asarray(t_s, dtype=np.float64)
    p0 = np.asarray(p0_ned_m, dtype=np.float64).reshape(3)
    v0 = np.asarray(v_ned_mps, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(p0)) or not np.all(np.isfinite(v0)):
        raise ValueError("p0_ned_m, v_ned_mps: must be finite")
    if np.hypot(v0[0], v0[1]) < 1e-6:
        raise ValueError("v_ned_mps: the intruder needs a horizontal velocity to define its heading")
    n = len(t)
    rng = np.random.default_rng(seed)
    acc = np.zeros((n, 3))
    if accel_noise_mps2 > 0:
        acc[:-1] = rng.normal(0, accel_noise_mps2, (n - 1, 3))
    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    pos[0], vel[0] = p0, v0
    dt = np.diff(t)
    for i in range(n - 1):  # exact integration of piecewise-constant acceleration
        pos[i + 1] = pos[i] + vel[i] * dt[i] + 0.5 * acc[i] * dt[i] ** 2
        vel[i + 1] = vel[i] + acc[i] * dt[i]
    yaw = np.arctan2(vel[:, 1], vel[:, 0])
    pitch = np.arctan2(-vel[:, 2], np.hypot(vel[:, 0], vel[:, 1]))
    roll = np.zeros(n)
    if attitude_jitter_deg > 0:
        sd = np.radians(attitude_jitter_deg)
        jit = np.zeros((n, 3))
        jit[0] = rng.normal(0, sd, 3)
        for i in range(1, n):
            a = np.exp(-dt[i - 1] / jitter_tau_s)
            jit[i] = a * jit[i - 1] + rng.normal(0, sd * np.sqrt(1 - a * a), 3)
        roll, pitch, yaw = roll + jit[:, 0], pitch + jit[:, 1], yaw + jit[:, 2]
    if n > 2:
        droll, dpitch, dyaw = (np.gradient(np.unwrap(a), t) for a in (roll, pitch, yaw))
    else:
        droll = dpitch = dyaw = np.zeros(n)
    rates = _euler_rates_to_body(roll, pitch, droll, dpitch, dyaw)
    return Trajectory(t, pos, vel, acc, roll, pitch, yaw, rates,
                      {"accel_noise_mps2": accel_noise_mps2, "attitude_jitter_deg": attitude_jitter_deg})


def _level_axes(yaw):
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    right = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return fwd, right, np.array([0.0, 0.0, -1.0])


def encounter_from_geometry(own: Trajectory, *, range_m: float, azimuth_deg: float, elevation_deg: float,
                            rel_heading_deg: float = 180.0, speed_mps: float = 50.0, t0_index: int = 0,
                            **track_kw) -> Trajectory:
    """Intruder from its initial geometry relative to the own aircraft.

    Parameters
    ----------
    own : Trajectory
    range_m : float
        Initial distance, > 0.
    azimuth_deg, elevation_deg : float
        Initial line of sight in the own aircraft's level frame (azimuth right of the nose heading,
        elevation above the horizontal), |elevation| < 90.
    rel_heading_deg : float
        Intruder heading minus own heading (180 = head-on).
    speed_mps : float
        Intruder ground speed, > 0.
    t0_index : int
        Sample at which the geometry holds.
    """
    if not range_m > 0:
        raise ValueError(f"range_m: {range_m!r} is not allowed; expected > 0")
    if not abs(elevation_deg) < 90:
        raise ValueError(f"elevation_deg: {elevation_deg!r} is not allowed; expected -90 < x < 90")
    if not speed_mps > 0:
        raise ValueError(f"speed_mps: {speed_mps!r} is not allowed; expected > 0")
    yaw = own.yaw_rad[t0_index]
    fwd, right, up = _level_axes(yaw)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    los = np.cos(el) * (np.cos(az) * fwd + np.sin(az) * right) + np.sin(el) * up
    p_at_t0 = own.pos_ned_m[t0_index] + range_m * los
    hdg = yaw + np.radians(rel_heading_deg)
    v = speed_mps * np.array([np.cos(hdg), np.sin(hdg), 0.0])
    p0 = p_at_t0 - v * (own.t_s[t0_index] - own.t_s[0])
    return intruder_track(p0, v, own.t_s, **track_kw)


def encounter_from_cpa(own: Trajectory, *, t_cpa_s: float, miss_distance_m: float, miss_angle_deg: float = 0.0,
                       rel_heading_deg: float = 180.0, speed_mps: float = 50.0, **track_kw) -> Trajectory:
    """Intruder that passes the own aircraft at ``miss_distance_m`` exactly at ``t_cpa_s``.

    The intruder's position at ``t_cpa_s`` is the own position plus a miss vector perpendicular to the
    relative velocity there, so ``t_cpa_s`` is a stationary point of the distance and the distance there
    equals ``miss_distance_m`` (exact for a straight own path; for a turning own path the minimum of the
    sampled distance stays within the own aircraft's curvature effect, see :func:`closest_approach`).

    Parameters
    ----------
    miss_angle_deg : float
        Direction of the miss vector around the relative velocity: 0 = intruder passes above, 90 = on the
        right (as the own aircraft sees the approaching intruder), 180 = below.
    rel_heading_deg : float
        Intruder heading minus own heading at CPA (180 = head-on, 90 = crossing left to right,
        0 = same direction: overtaking or being overtaken, by the speeds).
    """
    if not (own.t_s[0] <= t_cpa_s <= own.t_s[-1] + 3600):
        raise ValueError(f"t_cpa_s: {t_cpa_s!r} is not allowed; expected >= {own.t_s[0]}")
    if not miss_distance_m >= 0:
        raise ValueError(f"miss_distance_m: {miss_distance_m!r} is not allowed; expected >= 0")
    if not speed_mps > 0:
        raise ValueError(f"speed_mps: {speed_mps!r} is not allowed; expected > 0")
    i = int(np.clip(np.searchsorted(own.t_s, t_cpa_s), 0, len(own) - 1))
    # Own state at t_cpa by constant-velocity extrapolation from the nearest sample (exact on the samples).
    p_own = own.pos_ned_m[i] + own.vel_ned_mps[i] * (t_cpa_s - own.t_s[i])
    v_own = own.vel_ned_mps[i]
    hdg = own.yaw_rad[i] + np.radians(rel_heading_deg)
    v = speed_mps * np.array([np.cos(hdg), np.sin(hdg), 0.0])
    vr = v - v_own
    if np.linalg.norm(vr) < 1e-6:
        raise ValueError("rel_heading_deg/speed_mps: zero relative velocity, no closest approach")
    vr_hat = vr / np.linalg.norm(vr)
    up = np.array([0.0, 0.0, -1.0])
    up_perp = up - vr_hat * (up @ vr_hat)
    if np.linalg.norm(up_perp) < 1e-9:
        up_perp = np.array([1.0, 0.0, 0.0]) - vr_hat * vr_hat[0]
    up_perp /= np.linalg.norm(up_perp)
    # Seen from the own aircraft looking at the approaching intruder (along -vr): its right-hand side.
    right_perp = np.cross(-vr_hat, up_perp)
    b = np.radians(miss_angle_deg)
    miss = miss_distance_m * (np.cos(b) * up_perp + np.sin(b) * right_perp)
    p_cpa = p_own + miss
    p0 = p_cpa - v * (t_cpa_s - own.t_s[0])
    track = intruder_track(p0, v, own.t_s, **track_kw)
    track.info.update({"t_cpa_s": t_cpa_s, "miss_distance_m": miss_distance_m})
    return track


def closest_approach(own: Trajectory, intruder: Trajectory):
    """Sampled closest approach: (t_s, distance_m, index)."""
    d = np.linalg.norm(intruder.pos_ned_m - own.pos_ned_m, axis=1)
    i = int(np.argmin(d))
    return float(own.t_s[i]), float(d[i]), i
