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
"""

from __future__ import annotations

import numpy as np

__all__ = ["attitudes", "estimated_attitudes", "groundtruth_attitudes"]

SOURCES = ("groundtruth", "estimated", "none")


def groundtruth_attitudes(ds, frames) -> np.ndarray:
    """(F, 3, 3) ``R_cam_from_world`` of the frames from the dataset's metadata."""
    return np.stack([ds.cam_from_world(int(f)).R for f in frames])


def estimated_attitudes(ds, frames, *, solver: str = "five_point", detector: str = "sift",
                        R0=None) -> tuple[np.ndarray, list[str]]:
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

    Returns
    -------
    R : (F, 3, 3) ndarray
    reasons : list of str
        Per pair: "" when estimated, else why the previous rotation was kept.
    """
    import cv2

    from evaluation.rotation.images import MatchOptions, detect, match_features
    from evaluation.rotation.solvers import solve

    mo = MatchOptions(detector=detector, max_features=1000)
    if R0 is None:
        try:
            R0 = ds.cam_from_world(int(frames[0])).R
        except Exception:  # noqa: BLE001 - no poses recorded: start level
            R0 = np.eye(3)
    out = [np.asarray(R0, float)]
    reasons = []
    prev = None
    for f in frames:
        gray = cv2.cvtColor(ds.read_frame(int(f)), cv2.COLOR_RGB2GRAY)
        feat = detect(gray, mo)
        if prev is not None:
            uv1, uv2 = match_features(prev, feat, mo)
            res = solve(solver, uv1, uv2, ds.K) if len(uv1) >= 8 else None
            if res is not None and res.ok:
                out.append(res.R_cam2_from_cam1 @ out[-1])
                reasons.append("")
            else:
                out.append(out[-1])
                reasons.append(res.reason if res is not None else f"{len(uv1)} matches")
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
    return R, f"estimated (five-point on SIFT matches), {bad}/{len(reasons)} pairs kept the previous rotation"
