"""Alpha with its own uncertainty: first-order propagation of the wingtip pixels' noise (issue 14).

Thesis 1.2 shows that alpha from rounded pixels is poor near the horizontal plane ("the closer the
intruder is to the horizontal (y) axis the bigger the error of the alpha") and at long range ("the
spatial discretization gives higher error value"). SPEC §7.1 says why: the information is the vertical
pixel difference of the tips, about ``f b sin(alpha) sin(elevation) / d``. A filter that gives every
alpha the same sigma (the 3 deg default) trusts alpha most exactly where it is worst.

:func:`alpha_with_sigma` gives each alpha its standard deviation, by propagating the tip pixels' noise::

    sigma_alpha^2 = J Sigma_tips J^T + sigma_yaw^2

with ``J Sigma J^T`` the spread of :func:`evaluation.direction.alpha.estimate_alpha` under the tips'
covariance, propagated through the estimator itself by the unscented transform (the estimator is an
arcsine of the tips' vertical difference near the horizontal plane, where a tangent line understates it),
``Sigma_tips`` the tips' pixel covariance -- independent pixel noise (rounding: 1/12 px^2 per coordinate)
plus the correlated, opposite displacement of the two tips that an intruder roll ``phi`` causes
(``+-(b/2) phi`` along the intruder's vertical, projected through the pinhole Jacobian; roll jitter is the
dominant term at low elevation: ``sigma_alpha ~ sigma_phi / tan(elevation)``) -- and ``sigma_yaw`` the yaw
jitter, which turns the wing line itself. Where the linearisation says more than ``max_sigma_deg`` (the
spread of a uniformly random line direction, 52 deg) the alpha carries no information and its sigma is
infinite.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from evaluation.direction.alpha import estimate_alpha, level_from_cam_rotation

__all__ = ["AlphaNoiseOptions", "AlphaWithSigma", "alpha_with_sigma"]

_UNIFORM_LINE_SIGMA_DEG = 180.0 / np.sqrt(12.0)  # std of a line direction uniform over 180 deg


@dataclass(frozen=True, kw_only=True)
class AlphaNoiseOptions:
    """Noise model of alpha (pixels, degrees, metres).

    Parameters
    ----------
    sigma_px : float
        Standard deviation of each tip coordinate (> 0). Default ``1/sqrt(12)``: tips rounded to pixels.
    attitude_sigma_deg : float
        Standard deviation of the intruder's roll and yaw about wings level (>= 0; wind jitter, SPEC §3).
        Default 0.
    wingspan_m : float
        Span used for the roll term (default 11 m).
    max_sigma_deg : float
        Sigma above which alpha is declared uninformative (inf). Default 52 deg (uniform line direction).
    min_sigma_deg : float
        Floor (default 0.2 deg: the wings-level and straight-flight assumptions are not exact).
    inflation : float
        Factor on the propagated sigma (>= 1, default 1.5). Rounding is a lattice, not Gaussian noise: the
        spread evaluated at the rounded tips understates the error where one pixel row changes alpha by
        tens of degrees (measured against the rounded-pixel errors of thesis 1.2's grid, see the test).
    """

    sigma_px: float = float(1.0 / np.sqrt(12.0))
    attitude_sigma_deg: float = 0.0
    wingspan_m: float = 11.0
    max_sigma_deg: float = float(_UNIFORM_LINE_SIGMA_DEG)
    min_sigma_deg: float = 0.2
    inflation: float = 1.5

    def __post_init__(self):
        for name in ("sigma_px", "wingspan_m", "max_sigma_deg", "min_sigma_deg"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number > 0")
        if not (isinstance(self.inflation, (int, float)) and 1.0 <= self.inflation < 100):
            raise ValueError(f"inflation: {self.inflation!r} is not allowed; expected 1 <= value < 100")
        a = self.attitude_sigma_deg
        if not (isinstance(a, (int, float)) and np.isfinite(a) and 0 <= a < 45):
            raise ValueError(f"attitude_sigma_deg: {a!r} is not allowed; expected 0 <= value < 45")


@dataclass(frozen=True)
class AlphaWithSigma:
    """Alpha per frame with its first-order standard deviation (N frames).

    Attributes
    ----------
    alpha_rad : (N,) ndarray
        NaN where not estimable (see ``reason``).
    sigma_rad : (N,) ndarray
        inf where alpha carries no information (``reason`` ``"uninformative"``) or is not estimable.
    elevation_deg : (N,) ndarray
        Elevation of the centroid's line of sight in the level camera frame.
    reason : (N,) object ndarray of str
        ``"ok"``, ``"uninformative"`` or a reason of :data:`evaluation.direction.alpha.REASONS`.
    """

    alpha_rad: np.ndarray
    sigma_rad: np.ndarray
    elevation_deg: np.ndarray
    reason: np.ndarray

    @property
    def informative(self) -> np.ndarray:
        return np.isfinite(self.sigma_rad) & np.isfinite(self.alpha_rad)


def _fold(a):
    return np.mod(a + 90.0, 180.0) - 90.0


def alpha_with_sigma(tips_uv, R_cam_from_world, K, options: AlphaNoiseOptions | None = None) -> AlphaWithSigma:
    """Alpha from two wingtip pixels per frame and its standard deviation.

    Parameters
    ----------
    tips_uv : (N, 2, 2) array_like
        The two wingtip pixels ``[[u_a, v_a], [u_b, v_b]]`` per frame, in either order (NaN = missing).
    R_cam_from_world : (N, 3, 3) array_like
        Own camera attitude per frame.
    K : (3, 3) array_like
        Intrinsic matrix.
    options : AlphaNoiseOptions or None

    Returns
    -------
    AlphaWithSigma
    """
    o = options or AlphaNoiseOptions()
    tips = np.asarray(tips_uv, dtype=np.float64)
    if tips.ndim != 3 or tips.shape[1:] != (2, 2):
        raise ValueError(f"tips_uv: expected shape (N, 2, 2), got {tips.shape}")
    n = len(tips)
    R_cw = np.asarray(R_cam_from_world, dtype=np.float64)
    if R_cw.shape != (n, 3, 3):
        raise ValueError(f"R_cam_from_world: expected shape ({n}, 3, 3), got {R_cw.shape}")
    K = np.asarray(K, dtype=np.float64)
    alpha = np.full(n, np.nan)
    sigma = np.full(n, np.inf)
    elev = np.full(n, np.nan)
    reason = np.full(n, "nan_pixels", dtype=object)
    ok = np.all(np.isfinite(tips.reshape(n, 4)), axis=1)
    if not ok.any():
        return AlphaWithSigma(alpha, sigma, elev, reason)
    t = tips[ok]
    m = len(t)
    R_wc = np.transpose(R_cw[ok], (0, 2, 1))
    R_lc = level_from_cam_rotation(R_wc)
    base = estimate_alpha(t[:, 0], t[:, 1], None, K, R_level_from_cam=R_lc)
    alpha[ok] = np.radians(base.alpha_deg)
    elev[ok] = base.elevation_deg
    reason[ok] = base.reason
    # tip covariance: independent pixel noise + the roll's opposite displacement of the two tips
    fx, fy = K[0, 0], K[1, 1]
    Kinv = np.linalg.inv(K)
    c = 0.5 * (t[:, 0] + t[:, 1])
    ray = np.concatenate([c, np.ones((m, 1))], 1) @ Kinv.T
    span = np.linalg.norm(t[:, 1] - t[:, 0], axis=1)
    depth = fx * o.wingspan_m / np.maximum(span, 1e-6)  # plain range estimate; enough for a sigma
    Xc = ray * (depth / np.linalg.norm(ray, axis=1))[:, None]
    X, Y, Z = Xc.T
    A = np.zeros((m, 2, 3))
    A[:, 0, 0], A[:, 0, 2] = fx / Z, -fx * X / Z**2
    A[:, 1, 1], A[:, 1, 2] = fy / Z, -fy * Y / Z**2
    down_c = R_cw[ok][:, :, 2]  # world down in camera coordinates
    dpix = np.einsum("nij,nj->ni", A, down_c) * (o.wingspan_m / 2)  # px per rad of roll, one tip
    Sig = np.tile(np.eye(4) * o.sigma_px**2, (m, 1, 1))
    sphi = np.radians(o.attitude_sigma_deg)
    g = np.concatenate([dpix, -dpix], 1)  # tip a up, tip b down (sign irrelevant: outer product)
    Sig += sphi**2 * np.einsum("ni,nj->nij", g, g)
    # Unscented propagation through the estimator itself (points at +-sqrt(4) sigma along each principal
    # axis): alpha is strongly non-linear in the tips near the horizontal plane (an arcsine of the tips'
    # vertical difference), where a tangent-line Jacobian would understate the spread.
    flat = t.reshape(m, 4)
    w_, V = np.linalg.eigh(Sig)
    L = V * np.sqrt(np.maximum(w_, 0.0))[:, None, :]  # (m, 4, 4): columns are principal axes
    var = np.zeros(m)
    for j in range(4):
        for sgn in (1.0, -1.0):
            pt = flat + sgn * 2.0 * L[:, :, j]
            a = estimate_alpha(pt[:, :2], pt[:, 2:], None, K, R_level_from_cam=R_lc).alpha_deg
            d = _fold(a - base.alpha_deg)
            d = np.where(np.isfinite(d), d, 90.0)  # a sigma point off the plane: no information
            var += d**2 / 8.0
    # The rounding lattice: the true tips lie anywhere in a box of +-sqrt(3) sigma_px (+-0.5 px) about the
    # rounded ones. Where the box's corners give alphas tens of degrees apart (tips a few pixels apart near
    # the horizontal plane, where their vertical difference is a fraction of a pixel), the sigma points
    # above can still land on one branch and claim ~10 deg (seen: an 84 deg error with sigma 12 deg at
    # 0.9 deg elevation on issue 14's converging NMAC). Alpha's spread over the box, as a uniform
    # distribution over that range, is a floor on its variance; a corner off the plane means no information.
    half = np.sqrt(3.0) * o.sigma_px
    lo_a, hi_a = np.zeros(m), np.zeros(m)
    for signs in itertools.product((-1.0, 1.0), repeat=4):
        pt = flat + half * np.asarray(signs)
        a = estimate_alpha(pt[:, :2], pt[:, 2:], None, K, R_level_from_cam=R_lc).alpha_deg
        d = _fold(a - base.alpha_deg)
        d = np.where(np.isfinite(d), d, 90.0)
        lo_a, hi_a = np.minimum(lo_a, d), np.maximum(hi_a, d)
    var = np.maximum(var, (hi_a - lo_a) ** 2 / 12.0)
    var += o.attitude_sigma_deg**2
    s = o.inflation * np.sqrt(np.maximum(var, o.min_sigma_deg**2))
    est = base.estimable & np.isfinite(s)
    s = np.where(est, s, np.inf)
    # Alpha's information is the tips' vertical difference, at most span * sin|elevation| (alpha = 90 deg):
    # below a quarter of the rounding quantum (2 sqrt(3) sigma_px = 1 px) the rounded tips resolve it only by
    # the lattice's phase, whatever the sigma points say (thesis 1.2: tens of degrees of error below 1 deg of
    # elevation; seen: errors of 60-84 deg claimed at 12 deg on the converging NMAC at 0.9 deg elevation
    # with a 5 px span, where that difference is 0.08 px).
    resolvable = span * np.abs(np.sin(np.radians(base.elevation_deg))) >= 0.5 * np.sqrt(3.0) * o.sigma_px
    unin = est & ((s > o.max_sigma_deg) | ~resolvable)
    s = np.where(unin, np.inf, s)
    sigma[ok] = np.radians(s)
    r = reason[ok]
    r[unin] = "uninformative"
    reason[ok] = r
    return AlphaWithSigma(alpha, sigma, elev, reason)
