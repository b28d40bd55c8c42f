"""Reading tips for the direction estimator: ground truth, ``vsaa wingtips`` output, label CSVs (SPEC §5)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from vsaa.dataset import LABEL_COLUMNS, Dataset, DatasetError, read_csv_checked
from vsaa.dataset import require_numeric as _require_numbers

from .alpha import level_from_cam_rotation

__all__ = [
    "GT_TIP_COLUMNS",
    "WINGTIP_COLUMNS",
    "groundtruth_tips",
    "level_rotations",
    "match_unordered",
    "read_tips",
    "require_columns",
]

log = logging.getLogger(__name__)

WINGTIP_COLUMNS = ["frame", "left_u", "left_v", "right_u", "right_v", "centroid_u", "centroid_v", "span_px",
                   "ok", "reason"]
GT_TIP_COLUMNS = ["frame", "left_u", "left_v", "right_u", "right_v", "centroid_u", "centroid_v", "alpha_true_deg"]


def require_columns(df: pd.DataFrame, columns, what: str) -> None:
    """Raise ValueError naming the missing columns of ``df``."""
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{what}: missing columns {missing}; expected at least {list(columns)}")


def groundtruth_tips(ds: Dataset) -> pd.DataFrame:
    """Ground-truth tips of every intruder frame (``frame, left_u, ..., centroid_v, valid, reason``)."""
    gt = ds.groundtruth
    require_columns(gt, GT_TIP_COLUMNS, f"{ds.root / 'groundtruth.csv'}")
    out = gt[["frame", "left_u", "left_v", "right_u", "right_v", "centroid_u", "centroid_v"]].copy()
    vis = np.ones(len(gt), bool)
    for c in ("left_visible", "right_visible"):
        if c in gt.columns:
            vis &= gt[c].astype(bool).to_numpy()
    out["valid"] = vis
    out["reason"] = np.where(vis, "ok", "tip_not_visible")
    return out


def read_tips(path, ds: Dataset) -> pd.DataFrame:
    """Tips from a ``vsaa wingtips`` CSV or a label CSV, checked against the dataset.

    Parameters
    ----------
    path : str or Path
    ds : Dataset

    Returns
    -------
    DataFrame with ``frame, left_u, left_v, right_u, right_v, valid, reason, source`` (one row per frame
    of the file). Centroids are not taken from the file: alpha depends on the centroid only through the
    side of the horizontal plane, and the tips' midpoint is used.

    Raises
    ------
    ValueError
        Missing columns, frames not in the dataset, or pixels outside the image (a file for another
        dataset or camera).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--wingtips: {p} does not exist")
    head = read_csv_checked(p, "wingtips or label CSV", nrows=0)
    cols = set(head.columns)
    if {"annotator", "left_visible"} <= cols:
        df = ds.read_labels(p)
        vis = df["left_visible"].astype(bool).to_numpy() & df["right_visible"].astype(bool).to_numpy()
        finite = np.isfinite(df[["left_u", "left_v", "right_u", "right_v"]].to_numpy(float)).all(1)
        out = df[["frame", "left_u", "left_v", "right_u", "right_v"]].copy()
        out["valid"] = vis & finite
        out["reason"] = np.where(~vis, "tip_not_visible", np.where(~finite, "nan_pixels", "ok"))
        out["source"] = "labels:" + df["annotator"].astype(str).iloc[0] if len(df) else "labels"
        if out["frame"].duplicated().any():
            raise ValueError(f"{p}: frame values are duplicated (one label row per frame expected)")
        return out.reset_index(drop=True)
    if "ok" in cols or "span_px" in cols:
        df = read_csv_checked(p, "`vsaa wingtips` CSV")
        require_columns(df, WINGTIP_COLUMNS, f"{p} (a `vsaa wingtips` CSV)")
        _require_numbers(df, p, ["frame", "left_u", "left_v", "right_u", "right_v"], integer=("frame",))
    else:
        raise ValueError(f"{p}: neither a `vsaa wingtips` CSV (columns {WINGTIP_COLUMNS}) nor a label CSV "
                         f"(columns {LABEL_COLUMNS}); has {sorted(cols)}")
    bad = sorted(set(df["frame"]) - set(ds.frames))
    if bad:
        raise DatasetError(f"{p}: frames {bad[:5]} are not in dataset {ds.root} (a file for another dataset?)")
    if df["frame"].duplicated().any():
        raise ValueError(f"{p}: frame values are duplicated (one row per frame expected)")
    W, H = ds.camera.width_px, ds.camera.height_px
    for c, hi in (("left_u", W), ("right_u", W), ("left_v", H), ("right_v", H)):
        v = df[c].dropna()
        if ((v < -0.5) | (v > hi - 0.5)).any():
            raise DatasetError(f"{p}: column {c} has values outside the image [-0.5, {hi - 0.5}] "
                               "(a file for another dataset or camera?)")
    ok = df["ok"].astype(str).str.lower().isin(["true", "1"]).to_numpy()
    out = df[["frame", "left_u", "left_v", "right_u", "right_v"]].copy()
    out["valid"] = ok
    out["reason"] = np.where(ok, "ok", "extraction_failed:" + df["reason"].astype(str))
    out["source"] = "wingtips"
    return out.reset_index(drop=True)


def level_rotations(ds: Dataset, frames) -> np.ndarray | None:
    """(N, 3, 3) ``R_level_from_cam`` per frame from the dataset's poses, or None when it has none."""
    poses = ds.metadata.get("cam_from_world")
    if poses is None:
        gt = ds.groundtruth
        if {"own_roll_deg", "own_pitch_deg", "own_yaw_deg"} <= set(gt.columns):
            log.warning("%s: no cam_from_world in metadata.json; assuming a level camera", ds.root)
        return None
    R_wc = np.stack([ds.cam_from_world(int(f)).R.T for f in frames])
    return level_from_cam_rotation(R_wc)


def match_unordered(a_uv, b_uv, gt_a_uv, gt_b_uv):
    """Per-tip errors with the pair treated as unordered (match by the smaller total distance).

    Parameters
    ----------
    a_uv, b_uv, gt_a_uv, gt_b_uv : (N, 2) ndarray

    Returns
    -------
    err_a, err_b : (N,) ndarray, pixels (the errors of the matched estimates)
    """
    d_same = (np.hypot(*(a_uv - gt_a_uv).T), np.hypot(*(b_uv - gt_b_uv).T))
    d_swap = (np.hypot(*(a_uv - gt_b_uv).T), np.hypot(*(b_uv - gt_a_uv).T))
    swap = (d_swap[0] + d_swap[1]) < (d_same[0] + d_same[1])
    return np.where(swap, d_swap[0], d_same[0]), np.where(swap, d_swap[1], d_same[1])
