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

Only the rotation is estimated. The camera's position is the navigation's (a UAV's GPS / INS; here the
dataset's recorded camera centres). It serves twice: each solve is refined with the known translation
(:func:`rotation_given_translation`: over terrain the five-point solver mistakes a small rotation for the
translation on a tenth of the pairs), and the ground-plane warp of the terrain detectors gets ``t = -R_est C``
(:func:`evaluation.detection.io.detect_dataset`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_RATE_DPS", "MIN_MATCHES", "attitudes", "estimated_attitudes", "groundtruth_attitudes",
           "rotation_given_translation"]

SOURCES = ("groundtruth", "estimated", "none")


def groundtruth_attitudes(ds, frames) -> np.ndarray:
    """(F, 3, 3) ``R_cam_from_world`` of the frames from the dataset's metadata."""
    return np.stack([ds.cam_from_world(int(f)).R for f in frames])


def _nearest_rotation(M):
    """The rotation matrix nearest ``M`` (3, 3) in the Frobenius norm (SVD projection onto SO(3))."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        R = U @ np.diag([1.0, 1.0, -1.0]) @ Vt
    return R


def _skew(t):
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def rotation_given_translation(uv1_px, uv2_px, K, R1_cam_from_world, R2_init, C1_world_m, C2_world_m, *,
                               f_scale: float = 1e-3):
    """The second camera's attitude from matches when both camera centres are known (navigation).

    Over terrain the five-point solver confuses a small rotation with the translation (forward flight, a shallow
    scene): on the suite's straight flights it reads 0.3-0.8 deg of rotation on a tenth of the pairs that have
    none, with ~97 % inliers. With the translation known the rotation is pinned: ``R2`` minimises the robust
    (Huber) Sampson distance of the matches to the epipolar geometry ``E = [t]x R2 R1^T``,
    ``t = R2 (C1 - C2)``, over the three parameters of a rotation about ``R2_init``.

    Parameters
    ----------
    uv1_px, uv2_px : (N, 2) ndarray
        Matched pixels in the first and the second frame.
    K : (3, 3) ndarray
    R1_cam_from_world : (3, 3) ndarray
        The first camera's attitude (taken as known: the chain's).
    R2_init : (3, 3) ndarray
        The starting attitude of the second camera (e.g. the five-point estimate chained onto ``R1``).
    C1_world_m, C2_world_m : (3,) ndarray
        The camera centres (world frame, m).
    f_scale : float
        The Huber loss's scale, in normalised image units (1e-3: ~0.5 px at 752x480 / 70 deg).

    Returns
    -------
    R2 : (3, 3) ndarray
    reason : str
        "" when refined; else why ``R2_init`` is returned unchanged (fewer than 5 matches, a baseline under
        1 cm: no translation to pin the rotation by, or the solver's failure).
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    uv1 = np.asarray(uv1_px, dtype=np.float64).reshape(-1, 2)
    uv2 = np.asarray(uv2_px, dtype=np.float64).reshape(-1, 2)
    if len(uv1) != len(uv2):
        raise ValueError(f"uv1_px, uv2_px: {len(uv1)} and {len(uv2)} points; expected the same number")
    R1 = np.asarray(R1_cam_from_world, dtype=np.float64)
    R0 = np.asarray(R2_init, dtype=np.float64)
    d = np.asarray(C1_world_m, dtype=np.float64) - np.asarray(C2_world_m, dtype=np.float64)
    if not (np.all(np.isfinite(R0)) and np.all(np.isfinite(R1)) and np.all(np.isfinite(uv1))
            and np.all(np.isfinite(uv2))):
        return R0, "non-finite input"
    if len(uv1) < 5:
        return R0, f"{len(uv1)} matches (< 5)"
    if not np.linalg.norm(d) >= 0.01:
        return R0, "baseline under 1 cm: the translation does not pin the rotation"
    Kinv = np.linalg.inv(np.asarray(K, dtype=np.float64))
    x1 = np.c_[uv1, np.ones(len(uv1))] @ Kinv.T
    x2 = np.c_[uv2, np.ones(len(uv2))] @ Kinv.T

    def residuals(w):
        R2 = Rotation.from_rotvec(w).as_matrix() @ R0
        t = R2 @ d
        E = _skew(t / np.linalg.norm(t)) @ (R2 @ R1.T)
        Ex1, Etx2 = x1 @ E.T, x2 @ E
        den = np.sqrt(Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2) + 1e-12
        return np.einsum("ij,ij->i", x2, Ex1) / den

    with np.errstate(all="ignore"):
        if not np.all(np.isfinite(residuals(np.zeros(3)))):
            return R0, "non-finite epipolar residuals at the start"
        try:
            fit = least_squares(residuals, np.zeros(3), loss="huber", f_scale=float(f_scale))
        except ValueError as exc:    # residuals turned non-finite on the way
            return R0, f"refinement failed: {exc}"
    if not (fit.success and np.all(np.isfinite(fit.x))):
        return R0, f"refinement failed: {fit.message}"
    return _nearest_rotation(Rotation.from_rotvec(fit.x).as_matrix() @ R0), ""


#: Default bound on the estimated rotation rate (deg/s). The suite's own aircraft turns at up to ~31 deg/s (its
#: zigzags); an agile small UAV rolls faster, but a pair reading more than this is a wrong solution (a five-point
#: solve on 8 sky matches once read 123 deg between two frames of a straight flight).
MAX_RATE_DPS = 90.0


#: Fewest matches a pair needs for a rotation. RANSAC's five-point solve on 8 matches has no redundancy to
#: reject a wrong one: on the suite's sky head-on the two such pairs read 9 and 123 deg of a straight flight.
MIN_MATCHES = 20


def estimated_attitudes(ds, frames, *, solver: str = "five_point", detector: str = "sift",
                        R0=None, max_rate_dps: float = MAX_RATE_DPS, min_matches: int = MIN_MATCHES,
                        translation: str = "navigation") -> tuple[np.ndarray, list[str], list[str]]:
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
    translation : {'navigation', 'none'}
        'navigation' (default): each solve is refined with the camera centres the navigation gives (the
        dataset's recorded ones; :func:`rotation_given_translation`), which takes the five-point solver's
        rotation-translation confusion out (frame-to-frame error at the 90th percentile 0.35-0.77 -> 0.014-0.021
        deg on four of the suite's terrain datasets). 'none': the solver's rotation as it is.

    Returns
    -------
    R : (F, 3, 3) ndarray
    reasons : list of str
        Per pair: "" when estimated, else why the previous rotation was kept.
    unrefined : list of str
        Per pair: "" when the pair's rotation was refined with the navigation's translation (or
        ``translation='none'``, or the previous rotation was kept), else why :func:`rotation_given_translation`
        declined and the solver's own rotation was taken (a hover, too few matches for the refinement).
    """
    import cv2

    from evaluation.rotation.images import MatchOptions, detect, match_features
    from evaluation.rotation.solvers import solve

    if not (np.isfinite(max_rate_dps) and max_rate_dps > 0):
        raise ValueError(f"max_rate_dps: {max_rate_dps!r} is not allowed; expected a finite number > 0")
    if isinstance(min_matches, bool) or not isinstance(min_matches, (int, np.integer)) or min_matches < 8:
        raise ValueError(f"min_matches: {min_matches!r} is not allowed; expected an integer >= 8")
    if translation not in ("navigation", "none"):
        raise ValueError(f"translation: {translation!r} is not allowed; expected 'navigation' or 'none'")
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
    reasons, unrefined = [], []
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
                if not np.all(np.isfinite(dR)):
                    why = f"{solver} gave a non-finite rotation"
            declined = ""
            if not why:
                if translation == "navigation":
                    R2, declined = rotation_given_translation(uv1, uv2, ds.K, out[-1], dR @ out[-1],
                                                       ds.cam_from_world(int(frames[k - 1])).centre,
                                                       ds.cam_from_world(int(f)).centre)
                    dR = R2 @ out[-1].T     # unrefined (a hover, a failure): the solver's own, as before
                deg = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0))))
                dt = float(t_s[k] - t_s[k - 1])
                if not (dt > 0 and deg / dt <= max_rate_dps):
                    why = f"implausible rotation: {deg:.1f} deg in {dt:.3g} s (> {max_rate_dps:g} deg/s)"
            if not why:
                out.append(_nearest_rotation(dR @ out[-1]))   # a chain of products drifts off SO(3) otherwise
                reasons.append("")
                unrefined.append(declined)
            else:
                out.append(out[-1])
                reasons.append(why)
                unrefined.append("")
        prev = feat
    return np.stack(out[: len(frames)]), reasons, unrefined


def attitudes(ds, frames, source: str):
    """(F, 3, 3) attitudes from ``source`` in :data:`SOURCES` (None for 'none'), and a note."""
    if source not in SOURCES:
        raise ValueError(f"attitude source: {source!r} is not allowed; expected one of {SOURCES}")
    if source == "none":
        return None, "no attitude: no ego-motion compensation, above_horizon unknown (0)"
    if source == "groundtruth":
        return groundtruth_attitudes(ds, frames), "ground-truth attitude"
    R, reasons, unrefined = estimated_attitudes(ds, frames)
    bad = sum(bool(r) for r in reasons)
    note = (f"estimated (five-point on SIFT matches, refined with the navigation's translation), {bad}/"
            f"{len(reasons)} pairs kept the previous rotation")
    declined = [u for u in unrefined if u]
    if declined:
        # the solver's own rotation was taken for these: say so, with the commonest reason
        common = max(set(declined), key=declined.count)
        note += f", {len(declined)} took the solver's unrefined rotation (e.g. {common})"
    return R, note + "; position from the navigation (the recorded camera centres)"
