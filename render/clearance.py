"""Terrain clearance along the flight path (bpy-free): the renderer warns below 50 m (issue 12)."""

from __future__ import annotations

import logging

import numpy as np

__all__ = ["CLEARANCE_WARN_M", "Clearance", "clearance_along_path", "path_points_ned"]

log = logging.getLogger("vsaa.render")

CLEARANCE_WARN_M = 50.0


class Clearance(dict):
    """``min_clearance_m`` (None where no ground was found under the path) and where it happens."""


def path_points_ned(plan, every_s: float = 0.1) -> np.ndarray:
    """(P, 3) NED camera centres along the path: the frames' centres plus the trajectory every ``every_s``."""
    pts = [c.centre for c in plan.cam_from_world]
    if plan.own is not None and len(plan.own.t_s) > 1:
        dt = float(np.median(np.diff(plan.own.t_s)))
        step = max(1, round(every_s / max(dt, 1e-9)))
        pts += list(np.asarray(plan.own.pos_ned_m)[::step])
    return np.asarray(pts, float)


def clearance_along_path(points_ned: np.ndarray, ground_down_m: np.ndarray, what: str = "ground",
                         warn_below_m: float = CLEARANCE_WARN_M) -> Clearance:
    """Height of the path above the ground below it; logs a warning where it is under ``warn_below_m``.

    Parameters
    ----------
    points_ned : (P, 3) ndarray
        Path points, NED metres (d negative above the origin).
    ground_down_m : (P,) ndarray
        NED down coordinate of the ground below each point; NaN where unknown (no tile, off the DEM).
    what : str
        Named in the warning.

    Returns
    -------
    Clearance
        ``min_clearance_m`` (float or None), ``at_ne_m`` ([n, e] or None), ``warned`` (bool).
    """
    P = np.asarray(points_ned, float)
    g = np.asarray(ground_down_m, float)
    if P.ndim != 2 or P.shape[1] != 3 or g.shape != (len(P),):
        raise ValueError(f"points_ned {P.shape} / ground_down_m {g.shape}: expected (P, 3) and (P,)")
    ok = np.isfinite(g)
    if not ok.any():
        return Clearance(min_clearance_m=None, at_ne_m=None, warned=False)
    c = g[ok] - P[ok, 2]
    k = int(np.argmin(c))
    at = P[ok][k, :2]
    warned = bool(c[k] < warn_below_m)
    if warned:
        log.warning("the flight path comes within %.1f m of the %s (at n=%.0f m, e=%.0f m; warning below %.0f m):"
                    " raise own.altitude_m or move the path", c[k], what, at[0], at[1], warn_below_m)
    return Clearance(min_clearance_m=float(c[k]), at_ne_m=[float(at[0]), float(at[1])], warned=warned)
