"""Synthetic wing geometry in the level camera frame, for the pure-geometry studies (thesis 1.1, 1.2).

The wing is an 11 m line segment (Cessna 172 span) whose midpoint sits at a given distance, azimuth and
elevation from a level camera, rotated by alpha in the horizontal plane; the fuselage is neglected, as
in the booklet.
"""

from __future__ import annotations

import numpy as np

from vsaa.camera import Camera

__all__ = ["CESSNA_SPAN_M", "project_wing", "wing_points_cam"]

CESSNA_SPAN_M = 11.0
_DISTANCE_KINDS = ("forward", "range")


def wing_points_cam(alpha_deg, distance_m, elevation_deg, azimuth_deg, *, span_m: float = CESSNA_SPAN_M,
                    distance_kind: str = "forward"):
    """Wingtip and midpoint positions in the (level) camera frame.

    Parameters
    ----------
    alpha_deg, distance_m, elevation_deg, azimuth_deg : float or (N,) array_like (broadcast)
        Wing line angle (``atan2(w_forward, w_lateral)``), distance, elevation above the horizontal
        plane (positive up) and azimuth (positive right) of the midpoint.
    span_m : float
        Wingspan.
    distance_kind : {'forward', 'range'}
        ``forward``: distance along the camera's horizontal optical axis (the booklet's "distance along
        the x axis"); ``range``: straight-line distance to the midpoint.

    Returns
    -------
    tip_right, tip_left, mid : (N, 3) ndarray
        ``tip_right`` is the tip at ``mid + w/2`` with ``w = span (cos alpha, 0, sin alpha)``.
    """
    if distance_kind not in _DISTANCE_KINDS:
        raise ValueError(f"distance_kind: {distance_kind!r} is not known; allowed: {list(_DISTANCE_KINDS)}")
    if not (np.isfinite(span_m) and span_m > 0):
        raise ValueError(f"span_m: {span_m!r} is not allowed; expected > 0")
    al, d, el, az = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, dtype=np.float64))
                                          for x in (alpha_deg, distance_m, elevation_deg, azimuth_deg)))
    if np.any(~(d > 0)):
        raise ValueError("distance_m: expected > 0")
    al, el, az = np.radians(al), np.radians(el), np.radians(az)
    los = np.stack([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)], -1)
    rng = d if distance_kind == "range" else d / (np.cos(el) * np.cos(az))
    mid = los * rng[:, None]
    w = span_m * np.stack([np.cos(al), np.zeros_like(al), np.sin(al)], -1)
    return mid + w / 2, mid - w / 2, mid


def project_wing(camera: Camera, alpha_deg, distance_m, elevation_deg, azimuth_deg, **kw):
    """Project :func:`wing_points_cam` through a level ``camera``.

    Returns
    -------
    right_uv, left_uv, centroid_uv : (N, 2) ndarray
        Exact pixels (NaN behind the camera).
    in_image : (N,) bool
        All three points inside the image.
    """
    pr, pl, pm = wing_points_cam(alpha_deg, distance_m, elevation_deg, azimuth_deg, **kw)
    jr, jl, jm = camera.project(pr), camera.project(pl), camera.project(pm)
    return jr.uv, jl.uv, jm.uv, jr.in_image & jl.in_image & jm.in_image
