"""Camera rotation between consecutive frames for ego-motion compensation (issue 13).

Two sources: the dataset's ground-truth attitude (``cam_from_world`` per frame in ``metadata.json``),
or an estimate chained from the thesis-2 rotation solvers (:mod:`evaluation.rotation`) on SIFT/ORB
matches between consecutive frames: ``R_k = R_{k-1,k} ... R_{0,1} R_0`` starting from the first frame's
attitude (ground truth or identity), so the horizon of the estimated chain is only as good as its start.
The default is the five-point solver on SIFT matches: at the suite's 2 Hz the own aircraft moves
12-25 m between frames over terrain 200 m below, and the infinite homography (right at 100 Hz, thesis 2)
then mistakes translation for rotation (measured on the suite's head-on encounter: 2-28 deg of chained
error after 11 frames with the homography on ORB, 0.5 deg with five-point on SIFT). A pair the solver
cannot handle (too few matches: e.g. a frame of pure sky) keeps the previous rotation
(no motion assumed) and is counted in the returned reasons.

Only the rotation is estimated. The camera's position, which the ground-plane warp of the terrain detectors
needs as well, is the navigation's (a UAV's GPS / INS; here the dataset's recorded camera centres):
:func:`evaluation.detection.io.detect_dataset` passes ``t = -R_est C``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_RATE_DPS", "MIN_MATCHES", "attitudes", "estimated_attitudes", "groundtruth_attitudes"]

SOURCES = ("groundtruth", "estimated", "none")


def groundtruth_attitudes(ds, frames) -> np.ndarray:
    """(F, 3, 3) ``R_cam_from_world`` of the frames from the dataset's metadata."""
    return np.stack([ds.cam_from_world(int(f)).R for f in frames])


#: Default bound on the estimated rotation rate (deg/s). The suite's own aircraft turns at up to ~31 deg/s (its
#: zigzags); an agile small UAV rolls faster, but a pair reading more than this is a wrong solution (a five-point
#: solve on 8 sky matches once read 123 deg between two frames of a straight flight).
MAX_RATE_DPS = 90.0


#: Fewest matches a pair needs for a rotation. RANSAC's five-point solve on 8 matches has no redundancy to
#: reject a wrong one: on the suite's sky head-on the two such pairs read 9 and 123 deg of a straight flight.
MIN_MATCHES = 20


def estimated_attitudes(ds, frames, *, solver: str = "five_point", detector: str = "sift",
                        R0=None, max_rate_dps: float = MAX_RATE_DPS,
                        min_matches: int = MIN_MATCHES) -> tuple[np.ndarray, list[str]]:
    """Attitudes chained from frame-to-frame rotation estimates.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    frames : (F,) int array
    solver : str
        One of :data:`evaluation.rotation.solvers.SOLVER_NAMES`.
    detector : {'sift', 'orb', 'akaze'}
    R0 : (3, 3) ndarray or None
        Attitude of the first frame (default: the ground truth's, else identity).
    max_rate_dps : float
        A pair whose rotation exceeds this rate (deg/s, over the frames' ``t_s`` difference) keeps the previous
        rotation, with the reason ``"implausible rotation: ..."``.
    min_matches : int
        A pair with fewer matches (>= 8, the eight-point solver's minimum) keeps the previous rotation.

    Returns
    -------
    R : (F, 3, 3) ndarray
    reasons : list of str
        Per pair: "" when estimated, else why the previous rotation was kept.
    """
    import cv2

    from evaluation.rotation.images import MatchOptions, detect, match_features
    from evaluation.rotation.solvers import solve

    if not (np.isfinite(max_rate_dps) and max_rate_dps > 0):
        raise ValueError(f"max_rate_dps: {max_rate_dps!r} is not allowed; expected a finite number > 0")
    if isinstance(min_matches, bool) or not isinstance(min_matches, (int, np.integer)) or min_matches < 8:
        raise ValueError(f"min_matches: {min_matches!r} is not allowed; expected an integer >= 8")
    mo = MatchOptions(detector=detector, max_features=1000)
    gt = ds.groundtruth.set_index("frame")
    t_s = (gt.loc[[int(f) for f in frames], "t_s"].to_numpy(float) if "t_s" in gt.columns
           else np.arange(len(frames), dtype=float))
    if R0 is None:
        try:
            R0 = ds.cam_from_world(int(frames[0])).R
        except Exception:  # noqa: BLE001 - no poses recorded: start level
            R0 = np.eye(3)
    out = [np.asarray(R0, float)]
    reasons = []
    prev = None
    for k, f in enumerate(frames):
        gray = cv2.cvtColor(ds.read_frame(int(f)), cv2.COLOR_RGB2GRAY)
        feat = detect(gray, mo)
        if prev is not None:
            uv1, uv2 = match_features(prev, feat, mo)
            res = solve(solver, uv1, uv2, ds.K) if len(uv1) >= min_matches else None
            if res is None:
                why = f"{len(uv1)} matches (< {min_matches})"
            else:
                why = "" if res.ok else (res.reason or f"{solver} failed")
            if not why:
                dR = np.asarray(res.R_cam2_from_cam1, float)
                deg = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0))))
                dt = float(t_s[k] - t_s[k - 1])
                if not (dt > 0 and deg / dt <= max_rate_dps):
                    why = f"implausible rotation: {deg:.1f} deg in {dt:.3g} s (> {max_rate_dps:g} deg/s)"
            if not why:
                out.append(dR @ out[-1])
                reasons.append("")
            else:
                out.append(out[-1])
                reasons.append(why)
        prev = feat
    return np.stack(out[: len(frames)]), reasons


def attitudes(ds, frames, source: str):
    """(F, 3, 3) attitudes from ``source`` in :data:`SOURCES` (None for 'none'), and a note."""
    if source not in SOURCES:
        raise ValueError(f"attitude source: {source!r} is not allowed; expected one of {SOURCES}")
    if source == "none":
        return None, "no attitude: no ego-motion compensation, above_horizon unknown (0)"
    if source == "groundtruth":
        return groundtruth_attitudes(ds, frames), "ground-truth attitude"
    R, reasons = estimated_attitudes(ds, frames)
    bad = sum(bool(r) for r in reasons)
    return R, (f"estimated (five-point on SIFT matches), {bad}/{len(reasons)} pairs kept the previous rotation; "
               "position from the navigation (the recorded camera centres)")
