"""Relative direction angle alpha from two wingtip pixels and the centroid (SPEC §7.1) [reconstructed].

The level camera frame has the camera's axes convention (x lateral right, y down, z forward) but is
rotated with the camera's yaw only: y is along gravity, z is the horizontal projection of the optical
axis. For a level camera it is the camera frame itself.

Sign convention (``vsaa.conventions.CONVENTIONS["alpha_sign"]``):
``alpha = atan2(w_forward, w_lateral)`` of the wing line ``w`` in the level camera frame, folded modulo
180 deg into [-90, 90): positive when the tip on the image's right is farther away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsaa.conventions import fold_line_angle_deg

__all__ = ["REASONS", "DirectionOptions", "DirectionResult", "estimate_alpha", "level_from_cam_rotation"]

REASONS = {
    "ok": "estimated",
    "nan_pixels": "a wingtip or centroid pixel is NaN or infinite",
    "equal_tips": "the two wingtips are the same pixel (no wing line)",
    "near_horizontal_plane": "the centroid lies within min_elevation_deg of the camera's horizontal plane",
    "tip_ray_misses_plane": "a wingtip ray does not meet the centroid's horizontal plane in front of the camera",
}


@dataclass(frozen=True, kw_only=True)
class DirectionOptions:
    """Options of :func:`estimate_alpha`.

    Parameters
    ----------
    min_elevation_deg : float
        Centroids whose line of sight is within this angle of the level camera's horizontal plane are
        not estimable (the wingtip rays then lie in that plane). Default 0.1 deg; must be >= 0.
    min_tip_separation_px : float
        Tips closer than this (pixels) count as equal. Default 1e-9 px.
    """

    min_elevation_deg: float = 0.1
    min_tip_separation_px: float = 1e-9

    def __post_init__(self):
        if not (np.isfinite(self.min_elevation_deg) and 0.0 <= self.min_elevation_deg < 90.0):
            raise ValueError(f"min_elevation_deg: {self.min_elevation_deg!r} is not allowed; "
                             "expected 0 <= min_elevation_deg < 90")
        if not (np.isfinite(self.min_tip_separation_px) and self.min_tip_separation_px >= 0.0):
            raise ValueError(f"min_tip_separation_px: {self.min_tip_separation_px!r} is not allowed; "
                             "expected a finite value >= 0")


@dataclass(frozen=True)
class DirectionResult:
    """Per-frame direction angles.

    Attributes
    ----------
    alpha_deg : (N,) float ndarray
        Folded into [-90, 90); NaN exactly where ``estimable`` is False.
    estimable : (N,) bool ndarray
    reason : (N,) object ndarray of str
        ``"ok"`` or one of the keys of :data:`REASONS`.
    elevation_deg : (N,) float ndarray
        Elevation of the centroid's line of sight above the level camera's horizontal plane.
    """

    alpha_deg: np.ndarray
    estimable: np.ndarray
    reason: np.ndarray
    elevation_deg: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        """Alias of ``estimable``."""
        return self.estimable

    def __len__(self) -> int:
        return len(self.alpha_deg)


def _as_uv(name, uv):
    a = np.asarray(uv, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2) or (2,), got {np.shape(uv)}")
    return a


def level_from_cam_rotation(R_world_from_cam) -> np.ndarray:
    """Rotation from the camera frame to the level camera frame (camera yaw kept).

    Parameters
    ----------
    R_world_from_cam : (3, 3) or (N, 3, 3) ndarray
        Camera orientation in NED, e.g. ``world_from_body_rotation(roll, pitch, yaw) @ R_body_from_cam``
        or ``cam_from_world.R.T``.

    Returns
    -------
    (3, 3) or (N, 3, 3) ndarray ``R_level_from_cam``.
    """
    R = np.asarray(R_world_from_cam, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R_world_from_cam: expected shape (3, 3) or (N, 3, 3), got {R.shape}")
    z = R[..., :, 2]  # optical axis in NED
    horiz = np.hypot(z[..., 0], z[..., 1])
    if np.any(horiz < 1e-9):
        raise ValueError("R_world_from_cam: the optical axis is vertical; the camera yaw is undefined")
    yaw = np.arctan2(z[..., 1], z[..., 0])
    c, s = np.cos(yaw), np.sin(yaw)
    o = np.zeros_like(c)
    # Columns of R_world_from_level: lateral (right), down, forward.
    lat = np.stack([-s, c, o], -1)
    down = np.stack([o, o, o + 1.0], -1)
    fwd = np.stack([c, s, o], -1)
    R_world_from_level = np.stack([lat, down, fwd], -1)
    return np.swapaxes(R_world_from_level, -1, -2) @ R


def estimate_alpha(tip_a_uv, tip_b_uv, centroid_uv, K, *, R_level_from_cam=None,
                   options: DirectionOptions | None = None, strict: bool = False) -> DirectionResult:
    """Relative direction angle from wingtip pixels (SPEC §7.1) [reconstructed].

    Steps, in the level camera frame: rays ``r = R_level_from_cam K^-1 [u, v, 1]``; the centroid at an
    arbitrary distance along its ray; both tip rays intersected with the horizontal plane through it;
    ``alpha = atan2(w_forward, w_lateral)`` of ``w = P_a - P_b`` folded as a line into [-90, 90). The
    result does not depend on which tip is ``a``.

    Parameters
    ----------
    tip_a_uv, tip_b_uv : (N, 2) or (2,) array_like
        The two wingtip pixels, in either order.
    centroid_uv : (N, 2) or (2,) array_like or None
        Centroid pixel (projection of the midpoint between the tips); None uses the tips' midpoint.
    K : (3, 3) array_like
        Intrinsic matrix.
    R_level_from_cam : None, (3, 3) or (N, 3, 3) array_like
        Derotation of the camera rays (see :func:`level_from_cam_rotation`); None for a level camera.
    options : DirectionOptions or None
    strict : bool
        If True, raise ValueError for any frame that is not estimable instead of flagging it.

    Returns
    -------
    DirectionResult
        Arrays of length N.
    """
    opts = options or DirectionOptions()
    if not isinstance(opts, DirectionOptions):
        raise TypeError(f"options: expected DirectionOptions, got {type(opts).__name__}")
    a = _as_uv("tip_a_uv", tip_a_uv)
    b = _as_uv("tip_b_uv", tip_b_uv)
    c = None if centroid_uv is None else _as_uv("centroid_uv", centroid_uv)
    lens = [len(a), len(b)] + ([] if c is None else [len(c)])
    n = max(lens)
    if any(m not in (1, n) for m in lens):
        raise ValueError(f"tip_a_uv, tip_b_uv, centroid_uv: lengths {lens} differ (expected equal, or 1)")
    a, b = np.broadcast_to(a, (n, 2)), np.broadcast_to(b, (n, 2))
    c = 0.5 * (a + b) if c is None else np.broadcast_to(c, (n, 2))
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 \
            or not np.allclose(K[2], [0, 0, 1]):
        raise ValueError(f"K: not an intrinsic matrix (expected (3, 3) upper triangular, fx, fy > 0, "
                         f"last row [0, 0, 1]), got {K.tolist() if K.size <= 9 else K.shape}")
    Kinv = np.linalg.inv(K)
    if R_level_from_cam is None:
        R = np.eye(3)
    else:
        R = np.asarray(R_level_from_cam, dtype=np.float64)
        if R.shape not in ((3, 3), (n, 3, 3)):
            raise ValueError(f"R_level_from_cam: expected shape (3, 3) or ({n}, 3, 3), got {R.shape}")

    def rays(uv):
        h = np.concatenate([uv, np.ones((n, 1))], 1) @ Kinv.T
        return np.einsum("...ij,...j->...i", R, h) if R.ndim == 3 else h @ R.T

    finite = np.all(np.isfinite(a), 1) & np.all(np.isfinite(b), 1) & np.all(np.isfinite(c), 1)
    a0, b0, c0 = (np.where(finite[:, None], x, 0.0) for x in (a, b, c))
    equal = finite & (np.hypot(*(a0 - b0).T) <= opts.min_tip_separation_px)
    ra, rb, rc = rays(a0), rays(b0), rays(c0)
    # Elevation of the centroid ray (y is down in the level frame).
    elev_deg = np.degrees(np.arctan2(-rc[:, 1], np.hypot(rc[:, 0], rc[:, 2])))
    elev_deg = np.where(finite, elev_deg, np.nan)
    near = finite & ~equal & (np.abs(elev_deg) <= opts.min_elevation_deg)
    C = rc / np.linalg.norm(rc, axis=1, keepdims=True)
    Cy = C[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = Cy / ra[:, 1]
        tb = Cy / rb[:, 1]
    misses = finite & ~equal & ~near & ~((ta > 0) & (tb > 0) & np.isfinite(ta) & np.isfinite(tb))
    good = finite & ~equal & ~near & ~misses
    Pa = ra * np.where(good, ta, 0.0)[:, None]
    Pb = rb * np.where(good, tb, 0.0)[:, None]
    w = Pa - Pb
    alpha = fold_line_angle_deg(np.degrees(np.arctan2(w[:, 2], w[:, 0])))
    alpha = np.where(good, alpha, np.nan)
    reason = np.full(n, "ok", dtype=object)
    reason[~finite] = "nan_pixels"
    reason[equal] = "equal_tips"
    reason[near] = "near_horizontal_plane"
    reason[misses] = "tip_ray_misses_plane"
    if strict and not np.all(good):
        bad = np.flatnonzero(~good)
        raise ValueError(f"tip_a_uv/tip_b_uv/centroid_uv: frames {bad[:10].tolist()} are not estimable "
                         f"({', '.join(sorted(set(reason[bad])))}; see REASONS)")
    return DirectionResult(alpha_deg=alpha, estimable=good, reason=reason, elevation_deg=elev_deg)
