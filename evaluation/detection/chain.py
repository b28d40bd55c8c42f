"""The automatic chain end to end: detection -> wingtips -> alpha -> EKF (issue 13, item 5).

:func:`measurements_from_detections` extracts the wingtips inside each frame's best declared detection
window (:mod:`evaluation.direction.window`: local background, adaptive threshold, trust checks); a frame
without a declared detection, or whose window gives no trustworthy tips, is a *missed measurement* (NaN,
with its reason), never a guess. :func:`run_chain` runs the tracker on those measurements and, beside
it, on the ground-truth tips (rounded to pixels), and reports range, time-to-CPA and miss-distance
errors against the ground truth for both.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .io import best_detections

__all__ = ["measurements_from_detections", "run_chain"]


def measurements_from_detections(ds, detections: pd.DataFrame, *, options=None):
    """Wingtip measurements inside each frame's best declared detection window.

    The tips come from :func:`evaluation.direction.window.extract_wingtips_in_window` (local background,
    adaptive threshold, trust checks); a frame without a declared detection, or whose window gives no
    trustworthy tips, is a missed measurement (NaN) with its reason, never a guess.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    detections : DataFrame of a detections file
    options : evaluation.direction.window.WindowOptions or None

    Returns
    -------
    evaluation.tracking.io.Measurements
        ``source`` = ``"detections+wingtips"``; ``z`` = (u, v, span_px) of the tip midpoint, ``tips_uv``
        filled where extracted, NaN elsewhere.
    reasons : list of str
        Per frame: ``ok``, ``no_detection`` or the window's failure reason (``no_blob``, ``low_snr``,
        ``cluttered``, ``several_blobs``, ``touches_border``, ``unresolved``, ``size_mismatch``, ...).
    """
    from evaluation.direction.window import WindowOptions, extract_wingtips_in_window
    from evaluation.tracking.io import Measurements

    o = options or WindowOptions()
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
        res = extract_wingtips_in_window(ds.read_frame(int(f)), d[:2], max(float(d[2]), 1.0), o)
        if not res.ok:
            reasons.append(res.reason)
            continue
        c = (np.asarray(res.left_uv) + np.asarray(res.right_uv)) / 2
        z[i] = [c[0], c[1], res.span_px]
        tips[i] = [res.left_uv, res.right_uv]
        reasons.append("ok")
    return Measurements(frames, gt["t_s"].to_numpy(np.float64), z, None, "detections+wingtips", tips), reasons


def _errors(ds, meas, res, inp, idx, at=None) -> dict:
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
    extra = {}
    if at is not None:   # the same frames as another chain's updates (where the intruder was detected)
        extra["median_range_err_pct_at_detected"] = med(rerr[init & at]) if (init & at).any() else np.nan
    return {**extra, "frames": len(idx), "measured": int(np.isfinite(meas.z[:, 0]).sum()), "initialised": int(init.sum()),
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
    detected_at = None
    for source, meas in (("detections", auto), ("groundtruth_tips", measurements_from_groundtruth(ds))):
        idx = np.array([pos[int(f)] for f in meas.frame])
        alpha = alpha_from_tips(meas.tips_uv, inp.R_cam_from_world[idx], ds.camera.K)
        res = run_tracker(meas.t_s, meas.z, inp.R_cam_from_world[idx], ds.camera,
                          own_vel_ned_mps=inp.cam_vel_ned_mps[idx], alpha_rad=alpha, use_alpha_init=True,
                          compute_risk=False)
        if source == "detections":   # frames with an initialised detection-fed track and a measurement
            detected_at = np.isfinite(res.range_m) & np.isfinite(meas.z[:, 0])
        row = {"source": source, **_errors(ds, meas, res, inp, idx,
                                           at=detected_at if source == "groundtruth_tips" else None)}
        if source == "detections":
            for r in sorted(set(reasons)):
                row[f"n_{r}"] = reasons.count(r)
        out.append(row)
    return out
