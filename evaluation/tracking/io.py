"""Measurement files and dataset inputs of ``vsaa track``.

Measurement CSV (one row per frame; empty cells = missed detection)::

    frame, t_s, centroid_u, centroid_v, size_px [, alpha_deg]

``size_px`` is the wingtip span in pixels; pixels follow SPEC §2 (integer values are pixel centres).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vsaa.aircraft import C172P, CESSNA172
from vsaa.conventions import world_from_body_rotation

log = logging.getLogger("vsaa.track")

__all__ = [
    "MEASUREMENT_COLUMNS",
    "DatasetInputs",
    "MeasurementFileError",
    "Measurements",
    "dataset_inputs",
    "measurements_from_frames",
    "measurements_from_groundtruth",
    "read_measurements",
]

MEASUREMENT_COLUMNS = ["frame", "t_s", "centroid_u", "centroid_v", "size_px"]


class MeasurementFileError(ValueError):
    """A measurement file that cannot be used (message names the file, the row and the rule)."""


@dataclass(frozen=True)
class Measurements:
    """Per-frame measurements (N rows).

    Attributes
    ----------
    frame : (N,) int ndarray
    t_s : (N,) ndarray
    z : (N, 3) ndarray
        ``[u_px, v_px, size_px]``, NaN rows for missed detections.
    alpha_rad : (N,) ndarray or None
    source : str
        Where they came from (recorded in the output metadata).
    tips_uv : (N, 2, 2) ndarray or None
        The two wingtip pixels behind ``z`` (sources that have them), for alpha.
    """

    frame: np.ndarray
    t_s: np.ndarray
    z: np.ndarray
    alpha_rad: np.ndarray | None
    source: str
    tips_uv: np.ndarray | None = None


def read_measurements(path) -> Measurements:
    """Read and validate a measurement CSV.

    Raises
    ------
    MeasurementFileError
        Missing columns, non-numeric cells, non-monotonic time or frames, partial rows, size <= 0.
    """
    p = Path(path)
    if not p.is_file():
        raise MeasurementFileError(f"{p}: measurement file does not exist")
    from vsaa.dataset import DatasetError, read_csv_checked
    try:
        # Cells as text: an empty cell is a missed detection, but a written nan/inf is an error below.
        df = read_csv_checked(p, "measurement CSV", skipinitialspace=True, dtype=str, keep_default_na=False)
    except DatasetError as exc:
        raise MeasurementFileError(str(exc)) from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in MEASUREMENT_COLUMNS if c not in df.columns]
    if missing:
        raise MeasurementFileError(f"{p}: missing columns {missing}; found {list(df.columns)}; a measurement "
                                   f"file has columns {MEASUREMENT_COLUMNS} (optional alpha_deg)")
    if len(df) == 0:
        raise MeasurementFileError(f"{p}: no rows")
    cols = MEASUREMENT_COLUMNS + (["alpha_deg"] if "alpha_deg" in df.columns else [])
    num = {}
    for c in cols:
        text = df[c].astype(str).str.strip()
        v = pd.to_numeric(text.where(text != ""), errors="coerce")
        arr = v.to_numpy(dtype=np.float64)
        bad = (text != "").to_numpy() & ~np.isfinite(arr)
        if bad.any():
            i = int(np.argmax(bad))
            raise MeasurementFileError(f"{p}: row {i + 2}, column {c}: {df[c].iloc[i]!r} is not a number; expected "
                                       "a finite number (an empty cell marks a missed detection)")
        num[c] = arr
    for c in ("frame", "t_s"):
        if np.isnan(num[c]).any():
            i = int(np.argmax(np.isnan(num[c])))
            raise MeasurementFileError(f"{p}: row {i + 2}: column {c} is empty (only the measurement cells "
                                       "may be empty)")
    frame = num["frame"]
    if np.any(frame != np.round(frame)) or np.any(frame < 0):
        raise MeasurementFileError(f"{p}: column frame must hold non-negative integers")
    t = num["t_s"]
    if not np.all(np.isfinite(t)):
        raise MeasurementFileError(f"{p}: column t_s must be finite")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        raise MeasurementFileError(f"{p}: t_s is not strictly increasing: row {i + 3} has t_s = {t[i + 1]!r} "
                                   f"after {t[i]!r} (rows must be in time order, one per frame)")
    if np.any(np.diff(frame) <= 0):
        i = int(np.argmax(np.diff(frame) <= 0))
        raise MeasurementFileError(f"{p}: frame is not strictly increasing at row {i + 3}")
    z = np.column_stack([num["centroid_u"], num["centroid_v"], num["size_px"]])
    have = np.isfinite(z)
    partial = have.any(axis=1) & ~have.all(axis=1)
    if partial.any():
        i = int(np.argmax(partial))
        raise MeasurementFileError(f"{p}: row {i + 2} is partly empty (centroid_u, centroid_v and size_px are "
                                   "all given or all empty for a missed detection)")
    neg = have[:, 2] & (z[:, 2] <= 0)
    if neg.any():
        i = int(np.argmax(neg))
        raise MeasurementFileError(f"{p}: row {i + 2}: size_px = {z[i, 2]!r} is not allowed; expected > 0 "
                                   "(or empty for a missed detection)")
    alpha = np.radians(num["alpha_deg"]) if "alpha_deg" in num else None
    return Measurements(frame.astype(np.int64), t, z, alpha, f"file:{p.name}")


@dataclass(frozen=True)
class DatasetInputs:
    """What the tracker needs from a dataset, per frame (F frames).

    Attributes
    ----------
    frame, t_s : (F,) ndarray
    R_cam_from_world : (F, 3, 3) ndarray
    cam_centre_ned_m, cam_vel_ned_mps : (F, 3) ndarray
    x_true : (F, 6) ndarray or None
        Wing midpoint relative to the camera centre and its velocity (finite differences), when the
        dataset has intruder ground truth.
    """

    frame: np.ndarray
    t_s: np.ndarray
    R_cam_from_world: np.ndarray
    cam_centre_ned_m: np.ndarray
    cam_vel_ned_mps: np.ndarray
    x_true: np.ndarray | None


def _gradient(y, t):
    return np.gradient(y, t, axis=0) if len(t) > 1 else np.zeros_like(y)


def _dataset_aircraft(ds):
    """The intruder geometry of a dataset (its resolved scenario's ``intruder.model``; Cessna 172 otherwise)."""
    try:
        meta = ds.metadata
        intr = (meta.get("scenario") or {}).get("intruder") or meta.get("intruder") or {}
        model = intr.get("model", "cessna172")
    except (AttributeError, TypeError):
        return CESSNA172
    return C172P if model == "c172p" else CESSNA172


def dataset_inputs(ds) -> DatasetInputs:
    """Poses, own motion and truth from a ``vsaa.dataset.Dataset``."""
    gt = ds.groundtruth.sort_values("frame").reset_index(drop=True)
    frame = gt["frame"].to_numpy(dtype=np.int64)
    t = gt["t_s"].to_numpy(dtype=np.float64)
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{ds.root}: groundtruth.csv t_s is not strictly increasing")
    Rs, Cs = [], []
    for f in frame:
        cw = ds.cam_from_world(int(f))
        Rs.append(cw.R)
        Cs.append(cw.centre)
    R = np.array(Rs)
    C = np.array(Cs)
    vel = _gradient(C, t)
    x_true = None
    need = ["intr_n_m", "intr_e_m", "intr_d_m", "intr_roll_deg", "intr_pitch_deg", "intr_yaw_deg"]
    if all(c in gt.columns for c in need) and gt[need].notna().all().all():
        pos = gt[need[:3]].to_numpy(dtype=np.float64)
        eul = np.radians(gt[need[3:]].to_numpy(dtype=np.float64))
        R_wb = world_from_body_rotation(eul[:, 0], eul[:, 1], eul[:, 2])
        mid = pos + R_wb @ _dataset_aircraft(ds).wing_midpoint_body_m()
        rel = mid - C
        x_true = np.concatenate([rel, _gradient(rel, t)], axis=1)
    return DatasetInputs(frame, t, R, C, vel, x_true)


def measurements_from_groundtruth(ds) -> Measurements:
    """Fallback: ground-truth wingtips rounded to pixel centres (centroid = midpoint of the rounded tips,
    size = their distance); missed where a tip is not visible."""
    gt = ds.groundtruth.sort_values("frame").reset_index(drop=True)
    need = ["left_u", "left_v", "right_u", "right_v"]
    if not all(c in gt.columns for c in need):
        raise ValueError(f"{ds.root}: groundtruth.csv has no wingtip columns {need} (a flyover dataset?); "
                         "give --measurements")
    L = np.round(gt[["left_u", "left_v"]].to_numpy(dtype=np.float64))
    Rt = np.round(gt[["right_u", "right_v"]].to_numpy(dtype=np.float64))
    vis = np.ones(len(gt), bool)
    for c in ("left_visible", "right_visible"):
        if c in gt.columns:
            vis &= gt[c].astype(str).str.lower().isin(["true", "1", "1.0"]).to_numpy()
    z = np.column_stack([(L + Rt) / 2, np.linalg.norm(Rt - L, axis=1)])
    z[~vis | ~np.all(np.isfinite(z), axis=1) | (z[:, 2] <= 0)] = np.nan
    tips = np.stack([L, Rt], axis=1)
    tips[np.isnan(z[:, 0])] = np.nan
    return Measurements(gt["frame"].to_numpy(dtype=np.int64), gt["t_s"].to_numpy(dtype=np.float64), z, None,
                        "groundtruth_tips_rounded", tips)


def measurements_from_frames(ds, *, max_jump_px: float = 200.0) -> Measurements:
    """Automatic wingtip extraction on the dataset's frames (``evaluation.direction.wingtips``).

    The first frame (and any frame after a loss) runs the full-frame candidate search; later frames use
    the previous detection as the region of interest. Centroid = midpoint of the two tips, size = span.
    """
    from evaluation.direction.wingtips import extract_wingtips

    gt = ds.groundtruth.sort_values("frame").reset_index(drop=True)
    frames = gt["frame"].to_numpy(dtype=np.int64)
    z = np.full((len(frames), 3), np.nan)
    tips = np.full((len(frames), 2, 2), np.nan)
    prev = None
    absent = [int(f) for f in frames if not ds.frame_path(int(f)).is_file()]
    if absent:
        raise ValueError(f"{ds.frame_path(absent[0])}: frame file is missing ({len(absent)} of {len(frames)} "
                         "frames missing); rerun `vsaa render` to complete the dataset, or use --source "
                         "groundtruth")
    for i, f in enumerate(frames):
        img = ds.read_frame(int(f))
        res = extract_wingtips(img, roi_centre_uv=prev)
        if not res.ok and prev is not None:
            res = extract_wingtips(img)
        if not res.ok or not np.isfinite(res.span_px) or res.span_px <= 0:
            prev = None
            continue
        c = (np.asarray(res.left_uv) + np.asarray(res.right_uv)) / 2
        if prev is not None and np.hypot(*(c - prev)) > max_jump_px:
            log.debug("frame %d: detection jumped %.0f px", f, np.hypot(*(c - prev)))
        z[i] = [c[0], c[1], res.span_px]
        tips[i] = [res.left_uv, res.right_uv]
        prev = c
    return Measurements(frames, gt["t_s"].to_numpy(dtype=np.float64), z, None,
                        "automatic:evaluation.direction.wingtips", tips)


def alpha_from_tips(tips_uv, R_cam_from_world, K) -> np.ndarray:
    """Relative direction angle (rad) per frame from wingtip pixels (``evaluation.direction.alpha``);
    NaN where it is not estimable (missing tips, intruder near the camera's horizontal plane)."""
    from evaluation.direction.alpha import estimate_alpha, level_from_cam_rotation

    tips = np.asarray(tips_uv, dtype=np.float64)
    out = np.full(len(tips), np.nan)
    ok = np.all(np.isfinite(tips.reshape(len(tips), -1)), axis=1)
    if ok.any():
        R_lc = level_from_cam_rotation(np.transpose(np.asarray(R_cam_from_world)[ok], (0, 2, 1)))
        res = estimate_alpha(tips[ok, 0], tips[ok, 1], None, K, R_level_from_cam=R_lc)
        out[ok] = np.radians(np.where(res.estimable, res.alpha_deg, np.nan))
    return out
