"""Real photographs with a known relative rotation, for judging the rotation solvers on real features.

Source: the Middlebury 2014 "Motorcycle" stereo pair shipped by scikit-image (``skimage.data.
stereo_motorcycle``, 741 x 500, down-sampled by 4, calibration in its docstring). The pair is rectified:
both cameras have the same orientation and a 193 mm horizontal baseline, so their relative rotation is
the identity and the parallax is real (depths 1-5 m). Each pair here re-images the right photograph with
a known rotation ``R`` about its centre, ``H = K0 R K1^-1`` (``K1`` has the right camera's principal
point, ``cx + doffs``): a rotation about the centre needs no depth, so the warp is exactly the view of a
camera rotated by ``R`` and imaged with ``K0``, and ``R_cam2_from_cam1 = R`` holds exactly (up to the
dataset's sub-pixel rectification). Features are detected and matched on the photographs (SIFT, ratio
test), so their localisation noise and the mismatches are those of real images; the only synthetic step
is the bilinear resampling of the warp.

This is far more parallax than the 100 Hz flight of the study (0.25 m at 300-3000 m): it tests the
solvers on real image noise and real outliers, not on the near-degenerate geometry.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["MOTORCYCLE_K", "PhotoPair", "motorcycle_pairs"]

# skimage.data.stereo_motorcycle docstring (valid for its 4x down-sampled images)
_F, _CX, _CY, _DOFFS = 994.978, 311.193, 254.877, 31.086
MOTORCYCLE_K = np.array([[_F, 0.0, _CX], [0.0, _F, _CY], [0.0, 0.0, 1.0]])
_K1 = np.array([[_F, 0.0, _CX + _DOFFS], [0.0, _F, _CY], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class PhotoPair:
    """Matched pixels of one photograph pair with its true rotation.

    Attributes
    ----------
    uv1, uv2 : (N, 2) ndarray
        SIFT matches (ratio test) in the left photograph and the rotated right one; some are wrong.
    K : (3, 3) ndarray
        Intrinsics of both images.
    R_cam2_from_cam1 : (3, 3) ndarray
        True relative rotation.
    rotation_deg : float
        Its angle.
    """

    uv1: np.ndarray
    uv2: np.ndarray
    K: np.ndarray
    R_cam2_from_cam1: np.ndarray
    rotation_deg: float


def motorcycle_pairs(n_pairs=10, *, max_angle_deg=3.0, ratio=0.8, max_features=4000, seed=0):
    """Pairs (left photograph, right photograph rotated by a known random rotation).

    Parameters
    ----------
    n_pairs : int
    max_angle_deg : float
        Rotation angles are drawn uniformly in [0.2, max_angle_deg] about uniformly random axes.
    ratio : float
        Lowe's ratio test threshold of the SIFT matching.
    max_features : int
    seed : int

    Returns
    -------
    list of PhotoPair
    """
    from skimage.data import stereo_motorcycle

    if n_pairs < 1:
        raise ValueError(f"n_pairs: {n_pairs!r} is not allowed; expected >= 1")
    if not 0.2 <= max_angle_deg <= 20.0:
        raise ValueError(f"max_angle_deg: {max_angle_deg!r} is not allowed; expected 0.2 to 20")
    left, right, _disp = stereo_motorcycle()
    g1 = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    g2 = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    sift = cv2.SIFT_create(nfeatures=max_features)
    k1, d1 = sift.detectAndCompute(g1, None)
    p1 = np.array([k.pt for k in k1])
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_pairs):
        ang = np.radians(rng.uniform(0.2, max_angle_deg))
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        R = cv2.Rodrigues(ax * ang)[0]
        H = MOTORCYCLE_K @ R @ np.linalg.inv(_K1)
        w = cv2.warpPerspective(g2, H, (g2.shape[1], g2.shape[0]), flags=cv2.INTER_LINEAR)
        k2, d2 = sift.detectAndCompute(w, None)
        p2 = np.array([k.pt for k in k2])
        good = [m for m, n2 in matcher.knnMatch(d1, d2, k=2) if m.distance < ratio * n2.distance]
        i1 = np.array([m.queryIdx for m in good])
        i2 = np.array([m.trainIdx for m in good])
        out.append(PhotoPair(uv1=p1[i1].astype(np.float64), uv2=p2[i2].astype(np.float64), K=MOTORCYCLE_K.copy(),
                             R_cam2_from_cam1=R, rotation_deg=float(np.degrees(ang))))
    return out

