"""Ground-stabilised inter-frame differencing + the HMM track-before-detect bank (issue 13, terrain).

The thesis group's inter-frame method against terrain [reconstructed; SZTAKI: Zsedrovits, Zarándy,
Bauer et al.] with Lai et al.'s track-before-detect behind it:

1. **Stabilise the ground.** The frame ``lag_frames`` back is warped onto the current one by the
   homography the *ground plane* induces (:func:`ground_homography`: the camera rotation AND translation
   between the frames, terrain taken as the level plane ``d = ground_down_m``, NED), so that the terrain
   stays on its pixels while the own aircraft flies over it. Derotation alone (``K R K^-1``) leaves the
   terrain streaming away from the focus of expansion, and a collision-course intruder, which keeps its
   bearing, stays put: a derotated difference then sees the terrain move and not the intruder. After the
   ground warp the roles swap: the terrain is still and the intruder, which is not on the plane (it is
   at the own altitude, far above the ground behind it), moves by its parallax against the ground.
2. **Change.** A pixel has changed where it leaves the range [min, max] of the warped old frame within
   ``change_px`` (what a pixel of misregistration, hills and buildings off the plane move is not a
   change; one-sided: the place the intruder left holds terrain now, which lies inside the old range,
   so no ghost); the change image is filtered by the SZTAKI blob kernels (centre-surround boxes) and
   divided by its robust noise plus ``change_clutter_k`` times its local mean (CFAR-like: a whole area
   of change, where the plane model fails, is no evidence; a lone compact change is).
3. **Persistence** (the HMM bank of :mod:`.cmo_hmm`, unchanged): the change's likelihood ratio feeds the
   bank below the horizon line (above it the CMO measurement as in :class:`.cmo_hmm.CmoHmmDetector`;
   the plane is undefined there). The bank's own ego-motion compensation is the rotation: the intruder's
   residual stays on its derotated pixel (or moves by at most ``speed_px`` a frame) frame after frame,
   whereas the residual clutter of parallax moves with the terrain's flow and flickers with the noise.

Without the camera translation (estimated attitude) the warp is the rotation alone and the method is the
derotated difference, with the limit above. Known limit (measured, evaluation/detection/README.md):
the renders' 2-sample noise and the white aircraft's low contrast against city texture keep the change
at the intruder at 2-5 noise units below ~12 px of span, among terrain residuals of 5-9.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from .base import FrameContext, horizon_line
from .cmo_hmm import CmoHmmDetector, CmoHmmOptions
from .kernels import change_integral, or_below_line, ring_geometry, ring_response

__all__ = ["StabilisedDetector", "StabilisedOptions", "ground_homography"]


def ground_homography(K, R1, t1, R2, t2, ground_down_m: float = 0.0):
    """(3, 3) homography mapping frame-1 pixels of the level ground plane to frame-2 pixels.

    With ``x_cam = R x_world + t`` (NED world) and the plane ``d_world = ground_down_m``:
    ``H = K (R_21 + t_21 n_1^T / d_1) K^-1``, ``R_21 = R2 R1^T``, ``t_21 = t2 - R_21 t1``, ``n_1 = R1 e_down``
    and ``d_1 = ground_down_m + n_1 . t1`` (the plane is ``n_1 . x_cam1 = d_1`` in camera 1).

    Parameters
    ----------
    K : (3, 3) ndarray
    R1, R2 : (3, 3) ndarrays
        ``R_cam_from_world`` of the two frames.
    t1, t2 : (3,) ndarrays
        ``t_cam_from_world`` of the two frames, m.
    ground_down_m : float
        NED down coordinate of the ground plane (0: the world origin's level).

    Returns
    -------
    (3, 3) ndarray, or None when camera 1 is on (within 1 m of) the plane (no homography).
    """
    K = np.asarray(K, float)
    R1, R2 = np.asarray(R1, float), np.asarray(R2, float)
    t1, t2 = np.asarray(t1, float).reshape(3), np.asarray(t2, float).reshape(3)
    R21 = R2 @ R1.T
    t21 = t2 - R21 @ t1
    n1 = R1 @ np.array([0.0, 0.0, 1.0])
    d1 = float(ground_down_m) + float(n1 @ t1)
    if abs(d1) < 1.0:
        return None
    return K @ (R21 + np.outer(t21, n1) / d1) @ np.linalg.inv(K)


@dataclass(frozen=True, kw_only=True)
class StabilisedOptions(CmoHmmOptions):
    """Options of :class:`StabilisedDetector`: those of :class:`.cmo_hmm.CmoHmmOptions` (the bank, and the
    CMO measurement above the horizon) and the ground-stabilised change below it.

    Parameters
    ----------
    lag_frames : int
        The change is against the frame this many frames back (more: more parallax for the intruder
        against the ground, and more misregistration off the plane).
    ground_down_m : float
        NED down coordinate of the ground plane, m (0: the level of the world's origin; the suite flies
        at a height above ground there).
    change_px : int
        Misregistration tolerance of the change (px).
    cores : tuple of (int, int)
        Blob-filter cores of the change, (height, width) px.
    surround_pad : int
    change_clutter_px, change_clutter_k : int, float
        ``z = filtered change / (noise + change_clutter_k * mean |filtered change| over change_clutter_px)``.
    change_gain, change_z0 : float
        Likelihood ratio ``exp(change_gain (min(z, z_max) - change_z0))`` of the change ``z``.
    horizon_margin_px : float
        The change is used only this far below the horizon line (the plane is undefined above it).
    """

    speed_px: int = 3              # below the horizon a near intruder drifts 1-4 px a frame (head-on, 90 m below)
    lag_frames: int = 2
    ground_down_m: float = 0.0
    change_px: int = 1
    cores: tuple = ((1, 3), (2, 5), (3, 7))
    surround_pad: int = 3
    change_clutter_px: int = 31
    change_clutter_k: float = 2.0
    change_gain: float = 2.0
    change_z0: float = 3.0
    horizon_margin_px: float = 8.0

    def __post_init__(self):
        super().__post_init__()
        for name in ("lag_frames", "surround_pad", "change_clutter_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}: {v!r} is not allowed; expected a positive integer")
        if not isinstance(self.change_px, (int, np.integer)) or not 0 <= self.change_px <= 5:
            raise ValueError(f"change_px: {self.change_px!r} is not allowed; expected an integer in [0, 5]")
        if not self.cores or any(len(c) != 2 or int(c[0]) < 1 or int(c[1]) < 1 for c in self.cores):
            raise ValueError(f"cores: {self.cores!r} is not allowed; expected (height, width) pairs of positive px")
        if self.change_gain <= 0 or not np.isfinite(self.change_z0) or self.change_clutter_k < 0:
            raise ValueError(f"change_gain, change_z0, change_clutter_k: {self.change_gain!r}, {self.change_z0!r}, "
                             f"{self.change_clutter_k!r}; expected gain > 0, finite z0, k >= 0")
        if not np.isfinite(self.ground_down_m):
            raise ValueError(f"ground_down_m: {self.ground_down_m!r}; expected a finite number")


class StabilisedDetector(CmoHmmDetector):
    """Ground-stabilised change (below the horizon) and CMO (above), tracked by the HMM bank."""

    name = "stabilised"

    def __init__(self, options: StabilisedOptions | None = None):
        opts = options or StabilisedOptions()
        if not isinstance(opts, StabilisedOptions):
            raise TypeError(f"options: expected StabilisedOptions, got {type(opts).__name__}")
        super().__init__(opts)
        o = self.options
        self._padding, self._geo = ring_geometry(o.cores, o.surround_pad)
        p = o.surround_pad
        self._n_core = [int(h) * int(w) for h, w in o.cores]
        self._n_ring = [(int(h) + 2 * p) * (int(w) + 2 * p) - int(h) * int(w) for h, w in o.cores]

    def reset(self):
        super().reset()
        self._history = deque(maxlen=getattr(getattr(self, "options", None), "lag_frames", 1))

    def change_z(self, gray, ctx: FrameContext):
        """The ground-stabilised change in noise units below the horizon, (H, W) float32 (0 elsewhere),
        or None when there is nothing to compare with yet (or no region below the horizon)."""
        o = self.options
        H, W = gray.shape
        old = self._history[0] if len(self._history) == o.lag_frames else None
        if old is None or old[0].shape != gray.shape:
            return None
        prev, R1, t1 = old
        Hm = None
        if ctx.K is not None and ctx.R_cam_from_world is not None and R1 is not None:
            if ctx.t_cam_from_world is not None and t1 is not None:
                Hm = ground_homography(ctx.K, R1, t1, ctx.R_cam_from_world, ctx.t_cam_from_world, o.ground_down_m)
            if Hm is None:
                Hm = ctx.K @ (np.asarray(ctx.R_cam_from_world, float) @ np.asarray(R1, float).T) @ np.linalg.inv(ctx.K)
        below = np.zeros((H, W), bool)
        if ctx.K is not None and ctx.R_cam_from_world is not None:
            line = horizon_line(ctx.K, ctx.R_cam_from_world)
            if np.all(np.isfinite(line)):
                uu = np.arange(W, dtype=np.float32) * np.float32(line[0])
                vv = (np.arange(H, dtype=np.float32) * np.float32(line[1])
                      + np.float32(line[2] + o.horizon_margin_px))
                or_below_line(below, uu, vv)   # below |= a u + b v + c + margin <= 0
        else:
            below[:] = True                    # no attitude: no horizon, the whole frame
        if not below.any():
            return None
        valid = np.ones((H, W), np.uint8)
        if Hm is not None:
            prev = cv2.warpPerspective(prev, Hm, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            valid = cv2.warpPerspective(valid, Hm, (W, H), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                                        borderValue=0)
        margin = max(int(c[0]) for c in o.cores) + 2 * o.surround_pad + o.change_px
        valid = cv2.erode(valid, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)).view(bool) & below
        if not valid.any():
            return None
        I = change_integral(gray, prev, valid, int(o.change_px), self._padding)
        best = ring_response(I, self._geo, self._n_core, self._n_ring, gray.shape)
        sample = best[::5, ::5][valid[::5, ::5]]
        noise = (float(np.median(np.abs(sample))) / 0.6745 if sample.size else 1.0) + 1e-3
        best[~valid] = 0.0
        # local mean |change| over the valid pixels only (normalised convolution): next to the horizon
        # line and the frame's border the invalid zeros would dilute it and inflate z there
        n = (o.change_clutter_px, o.change_clutter_px)
        busy = cv2.blur(np.abs(best), n) / np.maximum(cv2.blur(valid.astype(np.float32), n), np.float32(1e-3))
        z = best / (np.float32(noise) + np.float32(o.change_clutter_k) * busy)
        z[~valid] = 0.0
        return z

    def _measurement(self, gray, ctx: FrameContext | None = None):
        o = self.options
        ctx = ctx or FrameContext()
        lr = super()._measurement(gray, ctx)
        z = self.change_z(gray, ctx)
        self._history.append((gray, None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float),
                              None if ctx.t_cam_from_world is None else np.asarray(ctx.t_cam_from_world, float)))
        if z is not None:
            lr_change = np.exp(np.float32(o.change_gain) * (np.minimum(z, np.float32(o.z_max)) - np.float32(o.change_z0)))
            # below the horizon the better of the two measurements (the CMO still sees a dark blob there)
            np.maximum(lr, lr_change.astype(np.float32), out=lr)
        return lr
