"""Time to collision and closest approach without a known size (Bauer et al. 2019) [reconstructed].

For a non-rotating (or derotated) camera and an intruder at constant relative velocity, with ``x, y``
the image coordinates relative to the principal point and ``S = f b / Z`` the image size of a
wingspan ``b``::

    X/b = x/S,   Y/b = (y/fy)/(S/fx),   Z/b = fx/S

are linear in time. Straight-line fits over a sliding window give the relative position and velocity in
units of b, hence the time to collision ``TTC = -Z/Vz`` (time until the intruder reaches the camera's
image plane), the time to CPA ``-r.v/|v|^2`` and the miss distance ``d_CPA/b`` -- without ever knowing
b. SPEC §7.3 test vector: f = 2058.73 px, b = 11 m, r0 = (50, -20, 2000) m, v = (-2, 1, -80) m/s,
10 Hz for 5 s: TTC 20.0 s and d_CPA/b = 0.455 at the end of the window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MonocularResult",
    "monocular_from_rays",
    "monocular_ttc_cpa",
    "sliding_monocular",
    "sliding_monocular_rays",
]


@dataclass(frozen=True)
class MonocularResult:
    """Outcome of :func:`monocular_ttc_cpa`.

    Attributes
    ----------
    ok : bool
    reason : str
        ``"ok"``, ``"too_few_samples"``, ``"not_approaching"`` (Z not decreasing), ``"bad_input"``.
    t_eval_s : float
        Time the quantities refer to.
    ttc_s, tcpa_s, dcpa_over_b : float
        Time to collision (Z = 0), time to CPA (>= 0), miss distance in wingspans (NaN when not ok).
    position_over_b, velocity_over_b : (3,) ndarray
        Relative position at ``t_eval_s`` and velocity, camera frame, in wingspans (per second).
    """

    ok: bool
    reason: str
    t_eval_s: float = float("nan")
    ttc_s: float = float("nan")
    tcpa_s: float = float("nan")
    dcpa_over_b: float = float("nan")
    position_over_b: np.ndarray = None
    velocity_over_b: np.ndarray = None


def monocular_ttc_cpa(t_s, x_px, y_px, size_px, fx_px: float, *, fy_px: float | None = None,
                      t_eval_s: float | None = None) -> MonocularResult:
    """Line fits of x/S, y/S, f/S over one window.

    Parameters
    ----------
    t_s : (N,) ndarray
        Times, strictly increasing.
    x_px, y_px : (N,) ndarray
        Centroid relative to the principal point (``u - cx``, ``v - cy``).
    size_px : (N,) ndarray
        Image size of the wingspan (> 0).
    fx_px, fy_px : float
        Focal lengths (fy defaults to fx).
    t_eval_s : float or None
        Evaluation time (default: the last sample).

    Returns
    -------
    MonocularResult
    """
    t = np.asarray(t_s, dtype=np.float64)
    x, y, S = (np.asarray(a, dtype=np.float64) for a in (x_px, y_px, size_px))
    if not (t.shape == x.shape == y.shape == S.shape and t.ndim == 1):
        raise ValueError(f"t_s, x_px, y_px, size_px: expected equal 1-D shapes, got "
                         f"{t.shape}, {x.shape}, {y.shape}, {S.shape}")
    if not fx_px > 0:
        raise ValueError(f"fx_px: {fx_px!r} is not allowed; expected > 0")
    fy = fx_px if fy_px is None else float(fy_px)
    good = np.isfinite(t) & np.isfinite(x) & np.isfinite(y) & np.isfinite(S) & (S > 0)
    t, x, y, S = t[good], x[good], y[good], S[good]
    if len(t) < 3:
        return MonocularResult(False, "too_few_samples")
    if np.any(np.diff(t) <= 0):
        return MonocularResult(False, "bad_input")
    te = float(t[-1]) if t_eval_s is None else float(t_eval_s)
    A = np.stack([np.ones_like(t), t - te], -1)
    Y = np.stack([x / S, (y / fy) * fx_px / S, fx_px / S], -1)
    coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
    r, v = coef[0], coef[1]
    if not v[2] < 0:
        return MonocularResult(False, "not_approaching", te, position_over_b=r, velocity_over_b=v)
    ttc = -r[2] / v[2]
    tcpa = max(0.0, -(r @ v) / (v @ v))
    d = float(np.linalg.norm(r + v * tcpa))
    return MonocularResult(True, "ok", te, float(ttc), float(tcpa), d, r, v)


def sliding_monocular(t_s, x_px, y_px, size_px, fx_px: float, *, window_s: float = 5.0,
                      fy_px: float | None = None) -> list[MonocularResult]:
    """:func:`monocular_ttc_cpa` over the trailing window ``(t - window_s, t]`` at every sample."""
    if not window_s > 0:
        raise ValueError(f"window_s: {window_s!r} is not allowed; expected > 0")
    t = np.asarray(t_s, dtype=np.float64)
    out = []
    for k in range(len(t)):
        sel = (t > t[k] - window_s - 1e-9) & (t <= t[k])
        out.append(monocular_ttc_cpa(t[sel], np.asarray(x_px)[sel], np.asarray(y_px)[sel],
                                     np.asarray(size_px)[sel], fx_px, fy_px=fy_px, t_eval_s=float(t[k])))
    return out


def monocular_from_rays(t_s, dir_world, size_px, fx_px: float, *, t_eval_s: float | None = None) -> MonocularResult:
    """Derotated variant for a rotating camera [reconstructed]: line fits of ``d fx / S`` in the world frame.

    With ``S = fx b / range`` (the size model of the EKF) and ``d`` the unit line of sight in a
    non-rotating frame, ``p / b = d fx / S`` is linear in time under constant relative velocity. The
    outputs are as in :func:`monocular_ttc_cpa` but in the world frame, and ``ttc_s`` is the range over
    the closing speed (``-|p| / (d|p|/dt)``), both in wingspans, so again without knowing b.

    Parameters
    ----------
    t_s : (N,) ndarray
    dir_world : (N, 3) ndarray
        Unit lines of sight (world frame).
    size_px : (N,) ndarray
    fx_px : float
    t_eval_s : float or None
    """
    t = np.asarray(t_s, dtype=np.float64)
    d = np.asarray(dir_world, dtype=np.float64)
    S = np.asarray(size_px, dtype=np.float64)
    if d.shape != (len(t), 3) or S.shape != t.shape:
        raise ValueError(f"dir_world, size_px: expected shapes ({len(t)}, 3) and ({len(t)},), got {d.shape}, "
                         f"{S.shape}")
    if not fx_px > 0:
        raise ValueError(f"fx_px: {fx_px!r} is not allowed; expected > 0")
    good = np.isfinite(t) & np.all(np.isfinite(d), axis=1) & np.isfinite(S) & (S > 0)
    t, d, S = t[good], d[good], S[good]
    if len(t) < 3:
        return MonocularResult(False, "too_few_samples")
    if np.any(np.diff(t) <= 0):
        return MonocularResult(False, "bad_input")
    te = float(t[-1]) if t_eval_s is None else float(t_eval_s)
    A = np.stack([np.ones_like(t), t - te], -1)
    coef, *_ = np.linalg.lstsq(A, d * (fx_px / S)[:, None], rcond=None)
    r, v = coef[0], coef[1]
    rdot = (r @ v) / np.linalg.norm(r)
    if not rdot < 0:
        return MonocularResult(False, "not_approaching", te, position_over_b=r, velocity_over_b=v)
    tcpa = max(0.0, -(r @ v) / (v @ v))
    dcpa = float(np.linalg.norm(r + v * tcpa))
    return MonocularResult(True, "ok", te, float(-np.linalg.norm(r) / rdot), float(tcpa), dcpa, r, v)


def sliding_monocular_rays(t_s, dir_world, size_px, fx_px: float, *, window_s: float = 2.0):
    """:func:`monocular_from_rays` over the trailing window at every sample."""
    if not window_s > 0:
        raise ValueError(f"window_s: {window_s!r} is not allowed; expected > 0")
    t = np.asarray(t_s, dtype=np.float64)
    d = np.asarray(dir_world, dtype=np.float64)
    S = np.asarray(size_px, dtype=np.float64)
    out = []
    for k in range(len(t)):
        sel = (t > t[k] - window_s - 1e-9) & (t <= t[k])
        out.append(monocular_from_rays(t[sel], d[sel], S[sel], fx_px, t_eval_s=float(t[k])))
    return out
