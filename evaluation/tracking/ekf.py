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

__all__ = ["TrackerOptions", "IntruderEKF", "InitResult", "UpdateResult", "measurement_function",
           "measurement_jacobian", "alpha_function", "alpha_jacobian", "camera_yaw_rad",
           "process_matrices", "fold_half_turn_rad"]


@dataclass(frozen=True, kw_only=True)
class TrackerOptions:
    """Options of :class:`IntruderEKF` (SI units; pixels for image quantities).

    Parameters
    ----------
    wingspan_m : float
        Intruder wingspan b (prior mean when estimated). Default 11.0 m (Cessna 172).
    wingspan_sigma_m : float
        0 (default): b is a known parameter. > 0: b is a state with this prior standard deviation.
    accel_psd_m2ps3 : float
        White-noise acceleration PSD q of the intruder (m^2/s^3), > 0. Default 0.5.
    sigma_uv_px : float
        Standard deviation of the centroid pixel (u and v), > 0. Default 0.5 px.
    sigma_size_px : float
        Standard deviation of the image size, > 0. Default 0.5 px.
    sigma_alpha_deg : float
        Standard deviation of an alpha measurement, > 0. Default 3 deg.
    intruder_speed_sigma_mps : float
        Initial prior of the intruder's horizontal ground velocity: zero mean, this standard deviation
        per axis (when no alpha is used at initialisation). Default 40 m/s.
    intruder_vertical_sigma_mps : float
        Prior standard deviation of the intruder's vertical speed. Default 3 m/s.
    intruder_speed_prior_mps, intruder_speed_prior_sigma_mps : float
        Speed prior used with alpha at initialisation (mean 50, sigma 15 m/s).
    gate_nis : float
        Innovations with NIS above this are rejected (counted as a missed update, reason
        ``"gated"``); ``inf`` disables gating. Default 30 (chi-square 3 dof: p ~ 1e-6).
    """

    wingspan_m: float = 11.0
    wingspan_sigma_m: float = 0.0
    accel_psd_m2ps3: float = 0.5
    sigma_uv_px: float = 0.5
    sigma_size_px: float = 0.5
    sigma_alpha_deg: float = 3.0
    intruder_speed_sigma_mps: float = 40.0
    intruder_vertical_sigma_mps: float = 3.0
    intruder_speed_prior_mps: float = 50.0
    intruder_speed_prior_sigma_mps: float = 15.0
    gate_nis: float = 30.0

    def __post_init__(self):
        positive = ("wingspan_m", "accel_psd_m2ps3", "sigma_uv_px", "sigma_size_px", "sigma_alpha_deg",
                    "intruder_speed_sigma_mps", "intruder_vertical_sigma_mps",
                    "intruder_speed_prior_sigma_mps", "gate_nis")
        for name in positive:
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and val > 0):
                raise ValueError(f"{name}: {val!r} is not allowed; expected a number > 0")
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
    """

    ok: bool
    reason: str
    nis: float = float("nan")
    dof: int = 0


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


def measurement_function(x, R_cam_from_world, camera: Camera, wingspan_m: float = 11.0) -> np.ndarray:
    """h(x): centroid pixel and image size predicted from the state.

    Parameters
    ----------
    x : (6,) or (7,) ndarray
        State; with 7 entries the last one is the wingspan (``wingspan_m`` is then ignored).
    R_cam_from_world : (3, 3) ndarray
    camera : Camera
    wingspan_m : float

    Returns
    -------
    (3,) ndarray ``[u_px, v_px, size_px]``
    """
    x = np.asarray(x, dtype=np.float64)
    b = x[6] if x.shape[0] == 7 else wingspan_m
    Xc = np.asarray(R_cam_from_world) @ x[:3]
    r = np.linalg.norm(x[:3])
    return np.array([camera.fx_px * Xc[0] / Xc[2] + camera.cx, camera.fy * Xc[1] / Xc[2] + camera.cy,
                     camera.fx_px * b / r])


def measurement_jacobian(x, R_cam_from_world, camera: Camera, wingspan_m: float = 11.0) -> np.ndarray:
    """Analytic Jacobian of :func:`measurement_function`, (3, len(x))."""
    x = np.asarray(x, dtype=np.float64)
    R = np.asarray(R_cam_from_world, dtype=np.float64)
    b = x[6] if x.shape[0] == 7 else wingspan_m
    p = x[:3]
    X, Y, Z = R @ p
    fx, fy = camera.fx_px, camera.fy
    H = np.zeros((3, x.shape[0]))
    H[0, :3] = np.array([fx / Z, 0.0, -fx * X / Z**2]) @ R
    H[1, :3] = np.array([0.0, fy / Z, -fy * Y / Z**2]) @ R
    r = np.linalg.norm(p)
    H[2, :3] = -fx * b * p / r**3
    if x.shape[0] == 7:
        H[2, 6] = fx / r
    return H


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
            raise ValueError(f"camera: expected a vsaa.camera.Camera, got {type(camera).__name__}")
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
        self.initialised = False

    # -- helpers ----------------------------------------------------------------------------------
    @property
    def wingspan_m(self) -> float:
        return float(self.x[6]) if self.dim_x == 7 else self.options.wingspan_m

    def hx(self, x, R_cam_from_world):
        return measurement_function(x, R_cam_from_world, self.camera, self.options.wingspan_m)

    def HJacobian(self, x, R_cam_from_world):
        return measurement_jacobian(x, R_cam_from_world, self.camera, self.options.wingspan_m)

    @staticmethod
    def _z(z):
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        if z.shape != (3,):
            raise ValueError(f"z: expected [u_px, v_px, size_px], got {z!r}")
        return z

    # -- initialisation -----------------------------------------------------------------------------
    def initialise(self, z, R_cam_from_world, *, own_vel_ned_mps=None, alpha_rad=None) -> InitResult:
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
        r0 = cam.fx_px * b / s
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
            vi = np.zeros(3)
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
            sa = np.radians(o.sigma_alpha_deg)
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
        Sinv = np.linalg.inv(S)
        nis = float(y @ Sinv @ y)
        return S, Sinv, nis

    def _commit(self, y, H, R, S, Sinv):
        K = self.P @ H.T @ Sinv
        self.x = self.x + K @ y
        I_KH = np.eye(self.dim_x) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T  # Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        self.K = K

    def update(self, z, R_cam_from_world) -> UpdateResult:
        """Measurement update with ``z = [u_px, v_px, size_px]`` (NaN anywhere = missed detection).

        Returns
        -------
        UpdateResult
        """
        if not self.initialised:
            raise ValueError("update: the filter is not initialised; call initialise() first")
        z = self._z(z)
        R_cw = _check_R("R_cam_from_world", R_cam_from_world)
        self.nis = float("nan")
        if not np.all(np.isfinite(z)):
            return UpdateResult(False, "missed")
        if not z[2] > 0:
            return UpdateResult(False, "bad_measurement")
        if (R_cw @ self.x[:3])[2] <= 1e-6:
            return UpdateResult(False, "behind_camera")
        H = self.HJacobian(self.x, R_cw)
        y = z - self.hx(self.x, R_cw)
        S, Sinv, nis = self._apply(y, H, self.R)
        self.y, self.S, self.H = y, S, H
        if nis > self.options.gate_nis:
            return UpdateResult(False, "gated", nis, 3)
        self._commit(y, H, self.R, S, Sinv)
        self.nis = nis
        return UpdateResult(True, "ok", nis, 3)

    def update_alpha(self, alpha_rad: float, R_cam_from_world, own_vel_ned_mps) -> UpdateResult:
        """Scalar update with a relative direction angle (rad); innovation folded modulo 180 deg."""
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
        R = np.array([[np.radians(self.options.sigma_alpha_deg) ** 2]])
        S, Sinv, nis = self._apply(y, H, R)
        if nis > self.options.gate_nis:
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
