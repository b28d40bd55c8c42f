"""Collision risk from a relative state estimate (SPEC §7.3) [reconstructed].

Straight-line relative motion over the horizon (constant relative velocity), as in the booklet's
"intruder modelled as a double integrator". Outputs: time to the closest point of approach (CPA), miss
distance, probability of a near mid-air collision (NMAC: inside a cylinder of 500 ft horizontal radius
and +-100 ft height around the own aircraft) at some time within the horizon, and an alert flag.

The probability is a Monte Carlo over the state covariance with common random numbers (one seeded
set of standard-normal draws reused at every step, so that p_nmac is smooth in time and reproducible);
each sample's straight path is tested against the cylinder exactly (interval intersection).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "FT_M",
    "RiskAssessor",
    "RiskOptions",
    "RiskResult",
    "closest_approach",
    "nmac_within_horizon",
]

FT_M = 0.3048


@dataclass(frozen=True, kw_only=True)
class RiskOptions:
    """Protected volume, horizon and alert threshold.

    Parameters
    ----------
    nmac_horizontal_m : float
        NMAC cylinder radius (default 500 ft = 152.4 m).
    nmac_vertical_m : float
        NMAC half height (default 100 ft = 30.48 m).
    horizon_s : float
        Look-ahead horizon (default 30 s).
    alert_probability : float
        Alert when p_nmac >= this (0 < p <= 1, default 0.3) ...
    alert_persistence_s : float
        ... continuously for at least this long (default 1.0 s; >= 0). Suppresses the transient while
        the velocity is still converging from its prior (the first second or two of a track).
    n_samples : int
        Monte Carlo samples per step (default 2000, >= 10).
    seed : int
        Seed of the common random numbers (default 0).
    """

    nmac_horizontal_m: float = 500 * FT_M
    nmac_vertical_m: float = 100 * FT_M
    horizon_s: float = 30.0
    alert_probability: float = 0.3
    alert_persistence_s: float = 1.0
    n_samples: int = 2000
    seed: int = 0

    def __post_init__(self):
        for name in ("nmac_horizontal_m", "nmac_vertical_m", "horizon_s"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and np.isfinite(val) and val > 0):
                raise ValueError(f"{name}: {val!r} is not allowed; expected a finite number > 0")
        if not (isinstance(self.alert_persistence_s, (int, float)) and 0 <= self.alert_persistence_s < 1e6):
            raise ValueError(f"alert_persistence_s: {self.alert_persistence_s!r} is not allowed; expected >= 0")
        if not (0 < self.alert_probability <= 1):
            raise ValueError(f"alert_probability: {self.alert_probability!r} is not allowed; expected 0 < p <= 1")
        if not (isinstance(self.n_samples, int) and self.n_samples >= 10):
            raise ValueError(f"n_samples: {self.n_samples!r} is not allowed; expected an integer >= 10")
        if not isinstance(self.seed, int):
            raise ValueError(f"seed: {self.seed!r} is not allowed; expected an integer")  # noqa: TRY004

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class RiskResult:
    """Risk at one step: ``tcpa_s`` (>= 0), ``miss_m``, ``p_nmac``, ``alert`` (p_nmac above the threshold
    at this step; :func:`~evaluation.tracking.track.run_tracker` adds the persistence)."""

    tcpa_s: float
    miss_m: float
    p_nmac: float
    alert: bool


def closest_approach(p_m, v_mps):
    """Time to CPA (clamped at 0: a receding intruder's CPA is now) and miss distance.

    Parameters
    ----------
    p_m, v_mps : (..., 3) ndarray
        Relative position and velocity.

    Returns
    -------
    tcpa_s, miss_m : (...) ndarray
    """
    p = np.asarray(p_m, dtype=np.float64)
    v = np.asarray(v_mps, dtype=np.float64)
    vv = np.sum(v * v, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(vv > 1e-12, -np.sum(p * v, -1) / vv, 0.0)
    t = np.maximum(t, 0.0)
    miss = np.linalg.norm(p + v * t[..., None], axis=-1)
    return t, miss


def nmac_within_horizon(p_m, v_mps, horizontal_m: float, vertical_m: float, horizon_s: float):
    """Whether the straight relative path enters the NMAC cylinder at some t in [0, horizon].

    Parameters
    ----------
    p_m, v_mps : (..., 3) ndarray
        Relative position and velocity in NED (d is the third component).

    Returns
    -------
    (...) bool ndarray
    """
    p = np.asarray(p_m, dtype=np.float64)
    v = np.asarray(v_mps, dtype=np.float64)
    ph, vh = p[..., :2], v[..., :2]
    a = np.sum(vh * vh, -1)
    b = np.sum(ph * vh, -1)
    c = np.sum(ph * ph, -1) - horizontal_m**2
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        moving = a > 1e-12
        t1 = np.where(moving, (-b - sq) / np.where(moving, a, 1.0), np.where(c < 0, -np.inf, np.inf))
        t2 = np.where(moving, (-b + sq) / np.where(moving, a, 1.0), np.where(c < 0, np.inf, -np.inf))
        t1 = np.where(moving & (disc <= 0), np.inf, t1)
        t2 = np.where(moving & (disc <= 0), -np.inf, t2)
        pd, vd = p[..., 2], v[..., 2]
        vmov = np.abs(vd) > 1e-12
        vd_safe = np.where(vmov, vd, 1.0)
        ta, tb = (-vertical_m - pd) / vd_safe, (vertical_m - pd) / vd_safe
        inside = np.abs(pd) < vertical_m
        t3 = np.where(vmov, np.minimum(ta, tb), np.where(inside, -np.inf, np.inf))
        t4 = np.where(vmov, np.maximum(ta, tb), np.where(inside, np.inf, -np.inf))
    lo = np.maximum(np.maximum(t1, t3), 0.0)
    hi = np.minimum(np.minimum(t2, t4), horizon_s)
    return lo <= hi


class RiskAssessor:
    """Per-step risk from a Gaussian relative state (seeded Monte Carlo over the covariance).

    Parameters
    ----------
    options : RiskOptions
    dim_x : int
        State dimension (6 or 7; only the first 6 entries matter).
    """

    def __init__(self, options: RiskOptions | None = None, dim_x: int = 6):
        self.options = options or RiskOptions()
        rng = np.random.default_rng(self.options.seed)
        self._z = rng.standard_normal((self.options.n_samples, 6))

    def p_nmac(self, x, P) -> float:
        """Probability of an NMAC within the horizon for ``x ~ N(x, P)`` (6 leading entries)."""
        x = np.asarray(x, dtype=np.float64)[:6]
        P = np.asarray(P, dtype=np.float64)[:6, :6]
        w, V = np.linalg.eigh(0.5 * (P + P.T))
        L = V * np.sqrt(np.maximum(w, 0.0))
        s = x + self._z @ L.T
        o = self.options
        hit = nmac_within_horizon(s[:, :3], s[:, 3:6], o.nmac_horizontal_m, o.nmac_vertical_m, o.horizon_s)
        return float(np.mean(hit))

    def assess(self, x, P) -> RiskResult:
        """Time to CPA, miss distance (of the mean), p_nmac and alert flag."""
        x = np.asarray(x, dtype=np.float64)
        tcpa, miss = closest_approach(x[:3], x[3:6])
        p = self.p_nmac(x, P)
        return RiskResult(float(tcpa), float(miss), p, bool(p >= self.options.alert_probability))
