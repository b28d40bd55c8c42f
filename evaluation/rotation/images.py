"""The rotation solvers on rendered frames: real features, real matching, real outliers (issue 5, item 4).

Reads a SPEC §5 dataset with :class:`vsaa.dataset.Dataset` (flyovers carry the own/camera pose columns
and per-frame ``cam_from_world``), detects and matches features between frame pairs with OpenCV
(SIFT by default, ORB or AKAZE), and runs every solver on the same matches. Ground truth: the relative
camera rotation from the poses; the body frame from the ``own_roll/pitch/yaw_deg`` columns (so a
camera mount angle is taken into account exactly).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from vsaa.conventions import world_from_body_rotation

from .geometry import body_from_cam_relative, euler_errors_deg, rotation_angle_rad
from .robust import RobustOptions
from .solvers import SOLVER_NAMES, solve

__all__ = ["MatchOptions", "dataset_pairs", "match_features"]

DETECTORS = ("sift", "orb", "akaze")


@dataclass(frozen=True, kw_only=True)
class MatchOptions:
    """Feature detection and matching.

    Attributes
    ----------
    detector : {'sift', 'orb', 'akaze'}
    max_features : int
        Keypoints per frame (SIFT/ORB ``nfeatures``; AKAZE keeps the strongest).
    ratio : float
        Lowe's ratio test, 0 < ratio <= 1.
    mutual : bool
        Keep only mutual nearest neighbours.
    """

    detector: str = "sift"
    max_features: int = 2000
    ratio: float = 0.8
    mutual: bool = True

    def __post_init__(self):
        if self.detector not in DETECTORS:
            raise ValueError(f"detector: {self.detector!r} is not allowed; expected one of {DETECTORS}")
        if self.max_features < 8:
            raise ValueError(f"max_features: {self.max_features!r} is not allowed; expected >= 8")
        if not 0 < self.ratio <= 1:
            raise ValueError(f"ratio: {self.ratio!r} is not allowed; expected 0 < ratio <= 1")


def _detector(opts: MatchOptions):
    if opts.detector == "sift":
        return cv2.SIFT_create(nfeatures=opts.max_features), cv2.NORM_L2
    if opts.detector == "orb":
        return cv2.ORB_create(nfeatures=opts.max_features), cv2.NORM_HAMMING
    return cv2.AKAZE_create(), cv2.NORM_HAMMING


def detect(gray, opts: MatchOptions):
    """Keypoints (K, 2) pixel coordinates (SPEC §2 convention: OpenCV's keypoint centres) and descriptors."""
    det, _ = _detector(opts)
    kps, desc = det.detectAndCompute(gray, None)
    if desc is None or len(kps) == 0:
        return np.zeros((0, 2)), None
    if opts.detector == "akaze" and len(kps) > opts.max_features:
        order = np.argsort([-k.response for k in kps])[: opts.max_features]
        kps, desc = [kps[i] for i in order], desc[order]
    return np.array([k.pt for k in kps], dtype=np.float64), desc


def match_features(f1, f2, opts: MatchOptions):
    """Match two (keypoints, descriptors) pairs: ratio test, optional mutual check.

    Returns
    -------
    uv1, uv2 : (M, 2) ndarray
        Matched pixels.
    """
    (p1, d1), (p2, d2) = f1, f2
    if d1 is None or d2 is None or len(p1) < 2 or len(p2) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    _, norm = _detector(opts)
    bf = cv2.BFMatcher(norm)
    knn = bf.knnMatch(d1, d2, k=2)
    good = {}
    for m in knn:
        if len(m) == 2 and m[0].distance <= opts.ratio * m[1].distance:
            good[m[0].queryIdx] = m[0].trainIdx
    if opts.mutual and good:
        back = bf.match(d2, d1)
        best_back = {m.queryIdx: m.trainIdx for m in back}
        good = {q: t for q, t in good.items() if best_back.get(t) == q}
    if not good:
        return np.zeros((0, 2)), np.zeros((0, 2))
    q = np.fromiter(good.keys(), int)
    t = np.fromiter(good.values(), int)
    return p1[q], p2[t]


def dataset_pairs(ds, *, steps=(1,), solvers=SOLVER_NAMES, match: MatchOptions | None = None,
                  sigma_px: float = 1.0, seed: int = 0) -> pd.DataFrame:
    """Every solver on the matches of frame pairs ``(f, f + step)`` of a dataset.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    steps : tuple of int
        Steps in dataset frames (not trajectory samples).
    solvers : tuple of str
    match : MatchOptions or None
    sigma_px : float
        MLESAC/MSAC inlier sigma for real features.
    seed : int

    Returns
    -------
    pandas.DataFrame
        The ``pairs.csv`` rows (path = dataset id, condition = detector).
    """
    match = match or MatchOptions()
    frames = [int(f) for f in ds.frames]
    gt = ds.groundtruth.set_index("frame")
    for col in ("own_roll_deg", "own_pitch_deg", "own_yaw_deg"):
        if col not in gt.columns:
            raise ValueError(f"dataset: groundtruth.csv lacks {col!r}; a flyover dataset carries the own pose")
    K = ds.K
    cpar = round(ds.camera.cpar_deg_per_px, 6)
    feats = {}

    def features(f):
        if f not in feats:
            gray = cv2.cvtColor(ds.read_frame(f), cv2.COLOR_RGB2GRAY)
            feats[f] = detect(gray, match)
        return feats[f]

    def body(f):
        r = gt.loc[f]
        return world_from_body_rotation(*np.radians([r["own_roll_deg"], r["own_pitch_deg"], r["own_yaw_deg"]]))

    rows = []
    fset = set(frames)
    for step in steps:
        for f1 in frames:
            f2 = f1 + int(step)
            if f2 not in fset:
                continue
            uv1, uv2 = match_features(features(f1), features(f2), match)
            c1, c2 = ds.cam_from_world(f1), ds.cam_from_world(f2)
            R_true = c2.R @ c1.R.T
            Rw1, Rw2 = body(f1), body(f2)
            Rbc = Rw1.T @ c1.R.T  # body from cam (mount included)
            for name in solvers:
                opts = RobustOptions(scoring=name, sigma_px=sigma_px, seed=seed) if name in ("mlesac", "msac") else None
                t0 = time.perf_counter()
                res = solve(name, uv1, uv2, K, opts) if len(uv1) else None
                dt = time.perf_counter() - t0
                row = {"path": ds.dataset_id, "condition": match.detector, "step": int(step), "cpar_deg_px": cpar,
                       "camera_scale": 1.0, "frame1": f1, "frame2": f2, "solver": name,
                       "ok": bool(res is not None and res.ok),
                       "reason": "no matches" if res is None else res.reason, "n_points": len(uv1),
                       "n_inliers": 0 if res is None else res.n_inliers, "seconds": dt,
                       "true_rotation_deg": float(np.degrees(rotation_angle_rad(R_true)))}
                if res is not None and res.ok:
                    e = euler_errors_deg(body_from_cam_relative(res.R_cam2_from_cam1, Rbc), Rw1, Rw2)
                    row.update(roll_err_deg=e[0], pitch_err_deg=e[1], yaw_err_deg=e[2],
                               rotation_err_deg=float(np.degrees(rotation_angle_rad(res.R_cam2_from_cam1 @ R_true.T))))
                else:
                    row.update(roll_err_deg=np.nan, pitch_err_deg=np.nan, yaw_err_deg=np.nan,
                               rotation_err_deg=np.nan)
                rows.append(row)
    return pd.DataFrame(rows)


def dataset_markdown(pairs: pd.DataFrame, summary: pd.DataFrame) -> str:
    """A short report: median error per solver in degrees and in pixels (CPAR)."""
    cpar = float(pairs["cpar_deg_px"].iloc[0]) if len(pairs) else float("nan")
    lines = ["# Rotation solvers on rendered frames", "",
             (f"Dataset `{pairs['path'].iloc[0] if len(pairs) else '?'}`, CPAR {cpar:.4f} deg/px; "
             f"{pairs[['frame1', 'frame2', 'step']].drop_duplicates().shape[0]} frame pairs; median matches "
             f"{pairs['n_points'].median() if len(pairs) else 0:.0f}."), "",
             "| detector | step | solver | ok | median rotation error deg | median / CPAR | mean roll / pitch / yaw deg |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (det, step, solver), g in pairs.groupby(["condition", "step", "solver"]):
        ok = g[g["ok"]]
        med = ok["rotation_err_deg"].median()
        axes = " / ".join(f"{ok[f'{a}_err_deg'].abs().mean():.3g}" for a in ("roll", "pitch", "yaw"))
        lines.append(f"| {det} | {step} | {solver} | {len(ok)}/{len(g)} | {med:.3g} | {med / cpar:.3g} | {axes} |")
    return "\n".join(lines) + "\n"
