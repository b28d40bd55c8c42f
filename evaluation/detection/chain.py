"""The automatic chain end to end: detection -> wingtips -> alpha -> EKF (issue 13, item 5).

:func:`measurements_from_detections` seeds the wingtip extractor's region of interest at each frame's
best declared detection; a frame without a declared detection, or whose extraction fails, is a *missed
measurement* (NaN), never a guess. :func:`run_chain` runs the tracker on those measurements and, beside
it, on the ground-truth tips (rounded to pixels), and reports range, time-to-CPA and miss-distance
errors against the ground truth for both.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .io import best_detections

__all__ = ["measurements_from_detections", "run_chain"]


def measurements_from_detections(ds, detections: pd.DataFrame, *, max_size_ratio: float = 3.0):
    """Wingtip measurements at the declared detections.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    detections : DataFrame of a detections file
    max_size_ratio : float
        An extracted span more than this times the detection's size (or less than 1/this) is not the
        detected object: the frame is missed.

    Returns
    -------
    evaluation.tracking.io.Measurements
        ``source`` = ``"detections+wingtips"``; ``tips_uv`` filled where extracted.
    reasons : list of str
        Per frame: ``ok``, ``no_detection``, the extractor's failure reason, or ``size_mismatch``.
    """
    from evaluation.direction.wingtips import ExtractOptions, extract_wingtips
    from evaluation.tracking.io import Measurements

    best = best_detections(detections)
    gt = ds.groundtruth.sort_values("frame").reset_index(drop=True)
    frames = gt["frame"].to_numpy(np.int64)
    z = np.full((len(frames), 3), np.nan)
    tips = np.full((len(frames), 2, 2), np.nan)
    reasons = []
    for i, f in enumerate(frames):
        d = best.get(int(f))
        if d is None:
            reasons.append("no_detection")
            continue
        # the window fits the detection (the extractor's 48-px default swallows the horizon in small frames)
        half = int(np.clip(2 * d[2] + 8, 8, 48))
        opts = ExtractOptions(roi_half_px=half, max_roi_half_px=max(half, min(192, 4 * half)))
        res = extract_wingtips(ds.read_frame(int(f)), roi_centre_uv=d[:2], options=opts)
        if not res.ok or not np.isfinite(res.span_px) or res.span_px <= 0:
            reasons.append(res.reason)
            continue
        size = max(d[2], 1.0)
        if not (1.0 / max_size_ratio <= max(res.span_px, 1.0) / size <= max_size_ratio):
            reasons.append("size_mismatch")
            continue
        c = (np.asarray(res.left_uv) + np.asarray(res.right_uv)) / 2
        z[i] = [c[0], c[1], res.span_px]
        tips[i] = [res.left_uv, res.right_uv]
        reasons.append("ok")
    return Measurements(frames, gt["t_s"].to_numpy(np.float64), z, None, "detections+wingtips", tips), reasons


def _errors(ds, meas, res, inp, idx) -> dict:
    from evaluation.tracking.risk import closest_approach

    xt = inp.x_true[idx]
    tr = np.linalg.norm(xt[:, :3], axis=1)
    ttc, tmiss = closest_approach(xt[:, :3], xt[:, 3:6])
    init = np.isfinite(res.range_m)
    upd = init & np.isfinite(meas.z[:, 0])
    with np.errstate(invalid="ignore"):
        rerr = 100 * np.abs(res.range_m - tr) / tr
        terr = np.abs(res.tcpa_s - ttc)
        merr = np.abs(res.miss_m - tmiss)
    med = (lambda a: float(np.nanmedian(a)) if np.isfinite(a).any() else np.nan)
    return {"frames": len(idx), "measured": int(np.isfinite(meas.z[:, 0]).sum()), "initialised": int(init.sum()),
            "median_range_err_pct": med(rerr[upd]), "median_range_err_pct_all": med(rerr[init]),
            "median_tcpa_err_s": med(terr[init]), "median_miss_err_m": med(merr[init]),
            "final_range_err_pct": float(rerr[init][-1]) if init.any() else np.nan}


def run_chain(ds, detections: pd.DataFrame) -> list[dict]:
    """Detection-fed chain beside the ground-truth-tips chain on one encounter dataset.

    Returns
    -------
    list of two dicts (``source`` = ``detections`` / ``groundtruth_tips``) with the error figures of
    :func:`_errors`, plus the extraction outcome counts for the detection-fed one.
    """
    from evaluation.tracking.io import alpha_from_tips, dataset_inputs, measurements_from_groundtruth
    from evaluation.tracking.track import run_tracker

    inp = dataset_inputs(ds)
    if inp.x_true is None:
        raise ValueError(f"dataset: {ds.root} has no intruder ground truth (a flyover?)")
    pos = {int(f): i for i, f in enumerate(inp.frame)}
    out = []
    auto, reasons = measurements_from_detections(ds, detections)
    for source, meas in (("detections", auto), ("groundtruth_tips", measurements_from_groundtruth(ds))):
        idx = np.array([pos[int(f)] for f in meas.frame])
        alpha = alpha_from_tips(meas.tips_uv, inp.R_cam_from_world[idx], ds.camera.K)
        res = run_tracker(meas.t_s, meas.z, inp.R_cam_from_world[idx], ds.camera,
                          own_vel_ned_mps=inp.cam_vel_ned_mps[idx], alpha_rad=alpha, use_alpha_init=True,
                          compute_risk=False)
        row = {"source": source, **_errors(ds, meas, res, inp, idx)}
        if source == "detections":
            for r in sorted(set(reasons)):
                row[f"n_{r}"] = reasons.count(r)
        out.append(row)
    return out
