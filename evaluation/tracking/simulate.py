"""Simulated encounters for the tracking study: own path, intruder, camera measurements.

Uses ``vsaa.paths`` (own trajectory, ``encounter_from_cpa``), ``vsaa.aircraft`` (wingtip points) and
``vsaa.camera.measure`` (exact / subpixel / rounded / rounded_noisy pixels).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsaa.aircraft import CESSNA172
from vsaa.camera import Camera, measure, preset
from vsaa.conventions import fold_line_angle_deg, world_from_body_rotation
from vsaa.paths import OwnPathOptions, encounter_from_cpa, own_trajectory

from .ekf import camera_yaw_rad
from .risk import FT_M, nmac_within_horizon

__all__ = ["STANDARD_ENCOUNTERS", "EncounterSpec", "SimulatedEncounter", "simulate_encounter"]

_OWN_RATE_HZ = 100.0


@dataclass(frozen=True, kw_only=True)
class EncounterSpec:
    """One simulated encounter (degrees, metres, seconds).

    Parameters
    ----------
    name : str
    rel_heading_deg : float
        Intruder heading minus own heading (180 head-on, 0 overtaking).
    intruder_speed_mps, own_speed_mps : float
    start_range_m : float
        Approximate initial range (sets the time to CPA: ``start_range / closing speed``).
    miss_distance_m, miss_angle_deg : float
        Miss vector at CPA (see ``vsaa.paths.encounter_from_cpa``: 0 = above, 90 = right).
    own_path : {'straight', 'sinusoidal'}
    amplitude_m, period_s : float
        Sinusoid of the own path.
    altitude_m : float
    rate_hz : float
        Measurement rate (divides 100 Hz).
    stop_before_cpa_s : float
        Last measurement this long before CPA.
    accel_psd_m2ps3 : float
        Intruder white-noise acceleration PSD (m^2/s^3, default 0.05: about 1 m/s and 10 m of drift in
        20 s, so that "hits" stay inside the NMAC volume); the study gives the filter the same value.
    camera : str
        Camera preset name.
    """

    name: str = "head_on"
    rel_heading_deg: float = 180.0
    intruder_speed_mps: float = 20.0
    own_speed_mps: float = 25.0
    start_range_m: float = 1000.0
    miss_distance_m: float = 0.0
    miss_angle_deg: float = 0.0
    own_path: str = "straight"
    amplitude_m: float = 10.0
    period_s: float = 20.0
    altitude_m: float = 150.0
    rate_hz: float = 10.0
    stop_before_cpa_s: float = 1.0
    accel_psd_m2ps3: float = 0.05
    camera: str = "hd1080_50"

    def __post_init__(self):
        for name in ("intruder_speed_mps", "own_speed_mps", "start_range_m", "rate_hz", "period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: {getattr(self, name)!r} is not allowed; expected > 0")
        if self.own_path not in ("straight", "sinusoidal"):
            raise ValueError(f"own_path: {self.own_path!r} is not known; allowed: straight, sinusoidal")
        step = _OWN_RATE_HZ / self.rate_hz
        if abs(step - round(step)) > 1e-9:
            raise ValueError(f"rate_hz: {self.rate_hz!r} is not allowed; expected a divisor of 100 Hz")
        if self.miss_distance_m < 0 or self.accel_psd_m2ps3 < 0 or self.stop_before_cpa_s < 0:
            raise ValueError("miss_distance_m, accel_psd_m2ps3, stop_before_cpa_s: expected >= 0")

    def closing_speed_mps(self) -> float:
        h = np.radians(self.rel_heading_deg)
        return float(np.hypot(self.intruder_speed_mps * np.cos(h) - self.own_speed_mps,
                              self.intruder_speed_mps * np.sin(h)))

    def t_cpa_s(self) -> float:
        return float(np.sqrt(max(self.start_range_m**2 - self.miss_distance_m**2, 1.0))
                     / self.closing_speed_mps())

    def is_nmac(self) -> bool:
        """Truth: does the nominal miss vector lie inside the NMAC cylinder?"""
        b = np.radians(self.miss_angle_deg)
        vert = abs(self.miss_distance_m * np.cos(b))
        horiz = abs(self.miss_distance_m * np.sin(b))
        return bool(horiz < 500 * FT_M and vert < 100 * FT_M)


# Head-on / crossing / overtaking, hits and near misses. The crossing angle is limited by the 50 deg
# HFOV of the thesis camera: a collision-course intruder stays at a constant bearing, which must be
# inside +-25 deg.
STANDARD_ENCOUNTERS = (
    EncounterSpec(name="head_on_hit", rel_heading_deg=180.0, intruder_speed_mps=20.0),
    EncounterSpec(name="head_on_near_miss", rel_heading_deg=180.0, intruder_speed_mps=20.0,
                  miss_distance_m=250.0, miss_angle_deg=90.0),
    EncounterSpec(name="head_on_fast_hit", rel_heading_deg=180.0, intruder_speed_mps=50.0),
    EncounterSpec(name="head_on_weave_hit", rel_heading_deg=180.0, intruder_speed_mps=20.0,
                  own_path="sinusoidal"),
    EncounterSpec(name="crossing_hit", rel_heading_deg=150.0, intruder_speed_mps=40.0),
    EncounterSpec(name="crossing_near_miss", rel_heading_deg=150.0, intruder_speed_mps=40.0,
                  miss_distance_m=250.0, miss_angle_deg=90.0),
    EncounterSpec(name="overtaking_hit", rel_heading_deg=0.0, intruder_speed_mps=15.0, start_range_m=300.0),
    EncounterSpec(name="overtaking_near_miss", rel_heading_deg=0.0, intruder_speed_mps=15.0,
                  start_range_m=300.0, miss_distance_m=60.0, miss_angle_deg=0.0),
)


@dataclass(frozen=True)
class SimulatedEncounter:
    """Measurements and truth of one encounter at the measurement rate (K steps).

    Attributes
    ----------
    t_s : (K,) ndarray
    z : (K, 3) ndarray
        ``[u_px, v_px, size_px]``; NaN rows where the intruder is outside the image.
    R_cam_from_world : (K, 3, 3) ndarray
    own_vel_ned_mps : (K, 3) ndarray
    x_true : (K, 6) ndarray
        Wing midpoint relative to the camera centre and its velocity (NED).
    alpha_true_rad, alpha_meas_rad : (K,) ndarray
    tips_uv : (K, 2, 2) ndarray
        Measured left/right wingtip pixels.
    t_cpa_s : float
    nmac_truth : bool
        Whether the true relative path enters the NMAC cylinder (checked from the last step).
    camera : Camera
    spec : EncounterSpec
    """

    t_s: np.ndarray
    z: np.ndarray
    R_cam_from_world: np.ndarray
    own_vel_ned_mps: np.ndarray
    x_true: np.ndarray
    alpha_true_rad: np.ndarray
    alpha_meas_rad: np.ndarray
    tips_uv: np.ndarray
    t_cpa_s: float
    nmac_truth: bool
    camera: Camera
    spec: EncounterSpec
    info: dict = field(default_factory=dict)


def simulate_encounter(spec: EncounterSpec, *, condition: str = "subpixel", sigma_px: float = 0.5,
                       size_source: str = "model", sigma_size_px: float = 0.5, sigma_alpha_deg: float = 3.0,
                       seed: int = 0) -> SimulatedEncounter:
    """Simulate one encounter.

    Parameters
    ----------
    spec : EncounterSpec
    condition : {'exact', 'subpixel', 'rounded', 'rounded_noisy'}
        Pixel condition of the centroid (and of the tips), ``vsaa.camera.measure``.
    sigma_px : float
        Pixel noise of 'subpixel' / 'rounded_noisy'.
    size_source : {'model', 'wingtips'}
        'model': ``fx b / range`` (the filter's measurement model) with the same condition and
        ``sigma_size_px``; 'wingtips': the distance between the two measured wingtip pixels (shorter
        than the model when the wing is seen obliquely).
    sigma_size_px : float
    sigma_alpha_deg : float
        Noise of the simulated alpha measurement.
    seed : int

    Returns
    -------
    SimulatedEncounter
    """
    if size_source not in ("model", "wingtips"):
        raise ValueError(f"size_source: {size_source!r} is not known; allowed: model, wingtips")
    rng = np.random.default_rng(seed)
    camera = preset(spec.camera)
    t_cpa = spec.t_cpa_s()
    duration = t_cpa + 1.0
    own = own_trajectory(OwnPathOptions(
        kind=spec.own_path, speed_mps=spec.own_speed_mps, altitude_m=spec.altitude_m, duration_s=duration,
        rate_hz=_OWN_RATE_HZ, amplitude_m=spec.amplitude_m if spec.own_path == "sinusoidal" else 0.0,
        period_s=spec.period_s))
    noise = np.sqrt(spec.accel_psd_m2ps3 * _OWN_RATE_HZ) if spec.accel_psd_m2ps3 > 0 else 0.0
    intr = encounter_from_cpa(own, t_cpa_s=t_cpa, miss_distance_m=spec.miss_distance_m,
                              miss_angle_deg=spec.miss_angle_deg, rel_heading_deg=spec.rel_heading_deg,
                              speed_mps=spec.intruder_speed_mps, accel_noise_mps2=noise,
                              seed=int(rng.integers(2**31)))
    step = round(_OWN_RATE_HZ / spec.rate_hz)
    idx = np.arange(0, len(own), step)
    idx = idx[own.t_s[idx] <= t_cpa - spec.stop_before_cpa_s + 1e-9]
    R_cw_all, t_cw_all = own.cam_from_world_all()
    R_cw, t_cw = R_cw_all[idx], t_cw_all[idx]
    C = -np.einsum("nji,nj->ni", R_cw, t_cw)  # camera centres
    R_wb = world_from_body_rotation(intr.roll_rad[idx], intr.pitch_rad[idx], intr.yaw_rad[idx])
    tips_b = CESSNA172.wingtips_body_m()
    tips_w = intr.pos_ned_m[idx, None, :] + np.einsum("nij,kj->nki", R_wb, tips_b)  # (K, 2, 3)
    mid_w = tips_w.mean(axis=1)
    rel = mid_w - C
    x_true = np.concatenate([rel, intr.vel_ned_mps[idx] - own.vel_ned_mps[idx]], axis=1)
    Xc = np.einsum("nij,nj->ni", R_cw, rel)
    tips_c = np.einsum("nij,nkj->nki", R_cw, tips_w - C[:, None, :])
    pts = np.concatenate([Xc[:, None, :], tips_c], axis=1).reshape(-1, 3)
    proj = camera.project(pts)
    uv = proj.uv.reshape(-1, 3, 2)
    in_img = proj.in_image.reshape(-1, 3)[:, 0]
    meas = measure(np.nan_to_num(uv), condition, sigma_px=sigma_px, seed=rng)
    r = np.linalg.norm(rel, axis=1)
    if size_source == "model":
        s = camera.fx_px * CESSNA172.wingspan_m / r
        if condition in ("subpixel", "rounded_noisy"):
            s = s + rng.normal(0.0, sigma_size_px, len(s))
        if condition in ("rounded", "rounded_noisy"):
            s = np.round(s)
    else:
        s = np.linalg.norm(meas[:, 2] - meas[:, 1], axis=1)
    z = np.column_stack([meas[:, 0], np.maximum(s, 1e-3)])
    z[~in_img] = np.nan
    yaw_cam = np.array([camera_yaw_rad(R) for R in R_cw])
    alpha_true = np.radians(fold_line_angle_deg(np.degrees(yaw_cam - intr.yaw_rad[idx])))
    alpha_meas = np.radians(fold_line_angle_deg(np.degrees(
        alpha_true + rng.normal(0.0, np.radians(sigma_alpha_deg), len(idx)))))
    nmac = bool(nmac_within_horizon(x_true[-1, :3], x_true[-1, 3:], 500 * FT_M, 100 * FT_M, 60.0))
    return SimulatedEncounter(own.t_s[idx], z, R_cw, own.vel_ned_mps[idx], x_true, alpha_true, alpha_meas,
                              meas[:, 1:], float(t_cpa), nmac, camera, spec,
                              {"condition": condition, "sigma_px": sigma_px, "size_source": size_source,
                               "sigma_size_px": sigma_size_px, "seed": seed})
