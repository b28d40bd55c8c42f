"""Feature-point scenes for the rotation study (thesis 2, replacing the EGT toolbox; SPEC §3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .paths import CameraMount, Trajectory

__all__ = ["PrismOptions", "ProjectedScene", "prism_points", "project_along"]


@dataclass(frozen=True, kw_only=True)
class PrismOptions:
    """Uniform random points in a right prism, NED metres relative to the world origin.

    Defaults are the booklet's: 350 points, x (north) in [0, 3000], y (east) in [-1000, 1000], height
    from 3 m below the ground to 23 m above it (the booklet also says "30 m tall"; its explicit numbers
    are used).
    """

    n_points: int = 350
    n_range_m: tuple[float, float] = (0.0, 3000.0)
    e_range_m: tuple[float, float] = (-1000.0, 1000.0)
    height_range_m: tuple[float, float] = (-3.0, 23.0)
    seed: int = 0

    def __post_init__(self):
        if self.n_points < 1:
            raise ValueError(f"n_points: {self.n_points!r} is not allowed; expected >= 1")
        for name in ("n_range_m", "e_range_m", "height_range_m"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: {(lo, hi)!r} is not allowed; expected (low, high) with low < high")


def prism_points(opts: PrismOptions | None = None) -> np.ndarray:
    """(N, 3) ndarray of NED points (d = -height)."""
    opts = opts or PrismOptions()
    rng = np.random.default_rng(opts.seed)
    n = rng.uniform(*opts.n_range_m, opts.n_points)
    e = rng.uniform(*opts.e_range_m, opts.n_points)
    h = rng.uniform(*opts.height_range_m, opts.n_points)
    return np.stack([n, e, -h], -1)


@dataclass(frozen=True)
class ProjectedScene:
    """Exact projections of a fixed point set along a path.

    Attributes
    ----------
    frames : (F,) int ndarray
        Sample indices of the trajectory.
    uv : (F, N, 2) ndarray
        Exact pixels (NaN behind the camera).
    visible : (F, N) bool ndarray
        In front of the camera and inside the image.
    R_cam_from_world, t_cam_from_world : (F, 3, 3), (F, 3) ndarray
    """

    frames: np.ndarray
    uv: np.ndarray
    visible: np.ndarray
    R_cam_from_world: np.ndarray
    t_cam_from_world: np.ndarray


def project_along(points_ned_m, own: Trajectory, camera: Camera, mount: CameraMount | None = None,
                  frames=None) -> ProjectedScene:
    """Project world points with the camera carried along ``own``.

    Parameters
    ----------
    points_ned_m : (N, 3) ndarray
    own : Trajectory
    camera : Camera
    mount : CameraMount, optional
    frames : (F,) int array_like, optional
        Sample indices (default: every sample).
    """
    P = np.asarray(points_ned_m, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points_ned_m: expected shape (N, 3), got {P.shape}")
    idx = np.arange(len(own)) if frames is None else np.asarray(frames, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= len(own)):
        raise ValueError(f"frames: indices must lie in [0, {len(own) - 1}]")
    R_all, t_all = own.cam_from_world_all(mount)
    R, t = R_all[idx], t_all[idx]
    Xc = np.einsum("fij,nj->fni", R, P) + t[:, None, :]
    K = camera.K
    z = Xc[..., 2]
    front = z > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(front, K[0, 0] * Xc[..., 0] / z + K[0, 2], np.nan)
        v = np.where(front, K[1, 1] * Xc[..., 1] / z + K[1, 2], np.nan)
    uv = np.stack([u, v], -1)
    W, H = camera.width_px, camera.height_px
    with np.errstate(invalid="ignore"):
        inside = front & (u >= -0.5) & (u < W - 0.5) & (v >= -0.5) & (v < H - 0.5)
    return ProjectedScene(idx, uv, inside, R, t)
