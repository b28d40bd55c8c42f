"""Relative camera rotation solvers behind one interface (thesis 2, SPEC §7.4).

Every solver takes matched pixels ``uv1`` (N, 2) and ``uv2`` (N, 2) of the same scene points in two
frames and the intrinsics ``K`` (3, 3), and returns a :class:`RotationResult` with
``R_cam2_from_cam1`` (``x_cam2 = R x_cam1 + t``, OpenCV camera frames). Bad arguments raise
ValueError; estimation failures (too few points, degenerate configurations) return ``ok=False`` with a
reason.

Solvers (registry :data:`SOLVERS`):

``homography``
    Normalised DLT homography, ``H_c = K^-1 H K`` scaled to det 1 and projected onto SO(3): the
    infinite homography of a distant scene.
``homography_decomp``
    The same H decomposed (``cv2.decomposeHomographyMat``, Malis-Vargas); the solution whose plane
    normal is closest to the expected ground normal is kept.
``eight_point``
    Hartley-normalised linear 8-point F, ``E = K^T F K``, rank 2, rotation closest to identity.
``five_point``
    Nister's five-point solver in a robust loop, from pycolmap (default) or OpenCV.
``mlesac``
    Torr-Zisserman MLESAC over 7-point F samples, implemented here (:mod:`.robust`).
``msac``
    The same sampler and refinement scored by truncated quadratic cost (the reference for MLESAC).

Rotation from E: both rotations of the twisted pair are formed and the one closest to identity is kept
(inter-frame motion at 100 Hz is a fraction of a degree); cheirality by triangulation is unreliable
at baselines of 0.25 m against 300-3000 m depths (see :func:`recover_pose_rotation`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from .geometry import (
    essential_rotation_candidates,
    hartley_normalisation,
    project_to_so3,
)
from .result import RotationResult, failure, success, validate_inputs

__all__ = [
    "SOLVERS",
    "SOLVER_NAMES",
    "EightPointOptions",
    "FivePointOptions",
    "HomographyOptions",
    "eight_point_rotation",
    "fit_fundamental_8point",
    "fit_homography_dlt",
    "five_point_rotation",
    "homography_decomposition_rotation",
    "homography_rotation",
    "options_for",
    "recover_pose_rotation",
    "rotation_from_essential",
    "solve",
]


def _check_options(options, cls, name):
    if options is None:
        return cls()
    if not isinstance(options, cls):
        raise ValueError(f"options: {type(options).__name__} is not allowed for solver {name!r}; "  # noqa: TRY004
                         f"expected {cls.__name__}")
    return options


# --------------------------------------------------------------------------------------------------
# Linear kernels
# --------------------------------------------------------------------------------------------------

def _null_vector(A, method="svd"):
    """Right null vector of ``A`` (M, 9) and the conditioning ratio s[-2] / s[0] (rank check).

    ``svd`` works on A itself (precise to the rounding of A); ``eigh`` uses the 9 x 9 normal equations
    (about 2.5x faster, relative precision ~ sqrt of machine epsilon on exact data).
    """
    if method == "eigh":
        w, V = np.linalg.eigh(A.T @ A)
        return V[:, 0], (float(np.sqrt(max(w[1], 0.0) / w[-1])) if w[-1] > 0 else 0.0)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    return Vt[-1], (s[-2] / s[0] if s[0] > 0 else 0.0)


def fit_homography_dlt(uv1, uv2):
    """Normalised DLT homography ``x2 ~ H x1`` in pixels (Hartley & Zisserman alg. 4.2).

    Parameters
    ----------
    uv1, uv2 : (N, 2) ndarray, N >= 4

    Returns
    -------
    H : (3, 3) ndarray
        In pixel coordinates, ``H[2, 2]`` not normalised.
    conditioning : float
        Ratio of the second-smallest to the largest singular value of the normalised system; near 0
        means the points do not determine H (e.g. collinear).
    """
    T1, p = hartley_normalisation(uv1)
    T2, q = hartley_normalisation(uv2)
    n = len(p)
    x, y = p[:, 0], p[:, 1]
    u, v = q[:, 0], q[:, 1]
    A = np.zeros((2 * n, 9))
    A[:n, 0], A[:n, 1], A[:n, 2] = x, y, 1.0
    A[:n, 6], A[:n, 7], A[:n, 8] = -u * x, -u * y, -u
    A[n:, 3], A[n:, 4], A[n:, 5] = x, y, 1.0
    A[n:, 6], A[n:, 7], A[n:, 8] = -v * x, -v * y, -v
    # Normal equations (9 x 9) instead of an SVD of the 2N x 9 system: the homography's residual is
    # dominated by the unmodelled translation, not by the squared condition number, and this keeps the
    # multiplication count at ~106 N (see :mod:`.cost`).
    w, V = np.linalg.eigh(A.T @ A)
    h = V[:, 0]
    cond = float(np.sqrt(max(w[1], 0.0) / w[-1])) if w[-1] > 0 else 0.0
    Hn = h.reshape(3, 3)
    return np.linalg.solve(T2, Hn @ T1), cond


def fit_fundamental_8point(uv1, uv2, weights=None, method="svd"):
    """Hartley-normalised linear 8-point fundamental matrix, rank 2 enforced (H&Z alg. 11.1).

    Parameters
    ----------
    uv1, uv2 : (N, 2) ndarray, N >= 8
    weights : (N,) ndarray or None
        Optional row weights (used by robust refinement).
    method : {'svd', 'eigh'}
        Null-space solver, see :func:`_null_vector`.

    Returns
    -------
    F : (3, 3) ndarray
        ``[u2, v2, 1] F [u1, v1, 1]^T = 0``, Frobenius norm 1.
    conditioning : float
        s[-2] / s[0] of the normalised system (near 0: F not determined).
    """
    T1, p = hartley_normalisation(uv1)
    T2, q = hartley_normalisation(uv2)
    x, y = p[:, 0], p[:, 1]
    u, v = q[:, 0], q[:, 1]
    A = np.empty((len(x), 9))
    A[:, 0], A[:, 1], A[:, 2] = u * x, u * y, u
    A[:, 3], A[:, 4], A[:, 5] = v * x, v * y, v
    A[:, 6], A[:, 7], A[:, 8] = x, y, 1.0
    if weights is not None:
        A = A * weights[:, None]
    f, cond = _null_vector(A, method)
    U, s, Vt = np.linalg.svd(f.reshape(3, 3))
    Fn = (U * np.array([s[0], s[1], 0.0])) @ Vt
    F = T2.T @ Fn @ T1
    return F / np.linalg.norm(F), cond


def rotation_from_essential(E):
    """Rotation of ``E`` closest to identity, with the angles of both candidates.

    Returns
    -------
    R : (3, 3) ndarray
    candidate_angles_deg : tuple of float
        Angles of the two candidate rotations (one near 0, the other near 180 at small motion).
    """
    Rs, _ = essential_rotation_candidates(E)
    tr = [Rs[k, 0, 0] + Rs[k, 1, 1] + Rs[k, 2, 2] for k in (0, 1)]
    angles = tuple(math.degrees(math.acos(min(1.0, max(-1.0, 0.5 * (x - 1.0))))) for x in tr)
    return Rs[0 if tr[0] >= tr[1] else 1], angles


# --------------------------------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class HomographyOptions:
    """Options of the homography solvers.

    Attributes
    ----------
    min_conditioning : float
        Reject as degenerate when the DLT system's s[-2]/s[0] is below this.
    ground_normal_cam1 : tuple of 3 float
        Expected plane normal in camera-1 coordinates for ``homography_decomp`` (pointing from the
        camera towards the ground; (0, 1, 0) is a level forward camera over flat ground). The study
        passes the true one (an INS prior).
    """

    min_conditioning: float = 1e-10
    ground_normal_cam1: tuple = (0.0, 1.0, 0.0)


def homography_rotation(uv1, uv2, K, options: HomographyOptions | None = None) -> RotationResult:
    """Infinite-homography rotation ``R = proj_SO3(K^-1 H K / det^(1/3))`` [reconstructed].

    Parameters
    ----------
    uv1, uv2 : (N, 2) array_like
        Matched pixels, N >= 4.
    K : (3, 3) array_like
    options : HomographyOptions or None

    Returns
    -------
    RotationResult
        Diagnostics: ``conditioning``, ``det_scale`` (cube root of det of ``K^-1 H K``).
        Exact data still leave an error of about |t| / depth (translation is not modelled).
    """
    name = "homography"
    opts = _check_options(options, HomographyOptions, name)
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    if len(uv1) < 4:
        return failure(name, f"too few points: {len(uv1)} < 4")
    H, cond = fit_homography_dlt(uv1, uv2)
    if not cond > opts.min_conditioning:
        return failure(name, f"degenerate configuration: DLT conditioning {cond:.3g}", conditioning=cond)
    Hc = np.linalg.solve(K, H @ K)
    d = np.linalg.det(Hc)
    if d == 0 or not np.isfinite(d):
        return failure(name, "degenerate homography: det(K^-1 H K) = 0", conditioning=cond)
    scale = np.cbrt(d)
    R = project_to_so3(Hc / scale)
    return success(name, R, len(uv1), conditioning=float(cond), det_scale=float(scale))


def homography_decomposition_rotation(uv1, uv2, K, options: HomographyOptions | None = None) -> RotationResult:
    """Full homography decomposition (Malis-Vargas via ``cv2.decomposeHomographyMat``) [reconstructed].

    Of the (up to four) solutions the one whose plane normal has the largest dot product with
    ``options.ground_normal_cam1`` is kept.

    Returns
    -------
    RotationResult
        Diagnostics: ``normal_cam1`` of the chosen solution, ``normal_dot``, ``n_solutions``.
    """
    name = "homography_decomp"
    opts = _check_options(options, HomographyOptions, name)
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    if len(uv1) < 4:
        return failure(name, f"too few points: {len(uv1)} < 4")
    H, cond = fit_homography_dlt(uv1, uv2)
    if not cond > opts.min_conditioning:
        return failure(name, f"degenerate configuration: DLT conditioning {cond:.3g}", conditioning=cond)
    n_ref = np.asarray(opts.ground_normal_cam1, dtype=np.float64)
    n_ref = n_ref / np.linalg.norm(n_ref)
    count, Rs, _ts, ns = cv2.decomposeHomographyMat(H / H[2, 2] if H[2, 2] != 0 else H, K)
    if count == 0:
        return failure(name, "decomposeHomographyMat returned no solution", conditioning=cond)
    dots = [float(np.ravel(n) @ n_ref) for n in ns]
    i = int(np.argmax(dots))
    return success(name, project_to_so3(np.asarray(Rs[i])), len(uv1), conditioning=float(cond),
                   normal_cam1=tuple(np.ravel(ns[i]).tolist()), normal_dot=dots[i], n_solutions=int(count))


@dataclass(frozen=True, kw_only=True)
class EightPointOptions:
    """Options of the linear 8-point solver.

    Attributes
    ----------
    min_conditioning : float
        Reject as degenerate when s[-2]/s[0] of the normalised system is below this.
    method : {'svd', 'eigh', 'opencv'}
        Null space by an SVD of the N x 9 system (default, exact data to ~1e-14 deg), by the 9 x 9
        normal equations (faster; exact data to ~1e-7 deg), or OpenCV's own normalised 8-point
        (``cv2.findFundamentalMat`` with ``FM_8POINT``: the fastest; no conditioning figure, so a
        degenerate set is reported only when OpenCV returns no F).
    """

    min_conditioning: float = 1e-12
    method: str = "svd"

    def __post_init__(self):
        if self.method not in ("svd", "eigh", "opencv"):
            raise ValueError(f"method: {self.method!r} is not allowed; expected 'svd', 'eigh' or 'opencv'")


def eight_point_rotation(uv1, uv2, K, options: EightPointOptions | None = None) -> RotationResult:
    """Hartley-normalised 8-point F, ``E = K^T F K``, rank 2, rotation closest to identity.

    Parameters
    ----------
    uv1, uv2 : (N, 2) array_like
        N >= 8.
    K : (3, 3) array_like
    options : EightPointOptions or None

    Returns
    -------
    RotationResult
        Diagnostics: ``conditioning``, ``candidate_angles_deg``.
    """
    name = "eight_point"
    opts = _check_options(options, EightPointOptions, name)
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    if len(uv1) < 8:
        return failure(name, f"too few points: {len(uv1)} < 8")
    if opts.method == "opencv":
        F, _ = cv2.findFundamentalMat(uv1, uv2, cv2.FM_8POINT)
        if F is None or F.shape != (3, 3):
            return failure(name, "degenerate configuration: OpenCV's 8-point returned no F")
        R, angles = rotation_from_essential(K.T @ F @ K)
        return success(name, R, len(uv1), conditioning=float("nan"), candidate_angles_deg=angles)
    F, cond = fit_fundamental_8point(uv1, uv2, method=opts.method)
    if not cond > opts.min_conditioning:
        return failure(name, f"degenerate configuration: 8-point conditioning {cond:.3g}", conditioning=cond)
    R, angles = rotation_from_essential(K.T @ F @ K)
    return success(name, R, len(uv1), conditioning=float(cond), candidate_angles_deg=angles)


@dataclass(frozen=True, kw_only=True)
class FivePointOptions:
    """Options of the robust five-point solver.

    Attributes
    ----------
    backend : {'pycolmap', 'opencv'}
        ``pycolmap`` (default): ``pycolmap.estimate_essential_matrix`` (5-point inside LO-RANSAC, whose
        local optimisation refines E on the inliers: <= 1e-8 deg on exact data). ``opencv``:
        ``cv2.findEssentialMat`` (5-point inside RANSAC; its RANSAC returns the best minimal-sample E
        unrefined, which on exact 100 Hz data is off by up to tenths of a degree, and on a 1 px
        threshold nearly every hypothesis has all points as inliers).
    method : {'ransac', 'lmeds', 'usac_accurate', 'usac_magsac'}
        OpenCV robust method.
    threshold_px : float
        Inlier threshold, pixels (OpenCV Sampson distance, pycolmap ``max_error``).
    confidence : float
        RANSAC confidence, 0 < confidence < 1.
    max_iterations : int
    min_iterations : int
        pycolmap only: its own default of 1000 costs ~50 ms a call; 20 left one exact-data pure-translation
        pair of the 70 s zigzag path at 0.13 deg, 50 brings every pair of the study to <= 3e-9 deg.
    seed : int
        pycolmap random seed (OpenCV uses ``cv2.setRNGSeed`` with it).
    refine : bool
        Levenberg-Marquardt refinement of (R, t) on the robust inliers (Sampson error, :mod:`.refine`).
        Off by default: it helps OpenCV's unrefined model on noisy points, but at 100 Hz parallax the
        cost is so flat that it does not bring that model to numerical precision on exact points, and
        it costs ~10 x the OpenCV estimator.
    """

    backend: str = "pycolmap"
    method: str = "ransac"
    threshold_px: float = 1.0
    confidence: float = 0.999
    max_iterations: int = 1000
    min_iterations: int = 50
    seed: int = 0
    refine: bool = False

    def __post_init__(self):
        if self.backend not in ("opencv", "pycolmap"):
            raise ValueError(f"backend: {self.backend!r} is not allowed; expected 'opencv' or 'pycolmap'")
        if self.method not in _CV_METHODS:
            raise ValueError(f"method: {self.method!r} is not allowed; expected one of {sorted(_CV_METHODS)}")
        if not self.threshold_px > 0:
            raise ValueError(f"threshold_px: {self.threshold_px!r} is not allowed; expected > 0")
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence: {self.confidence!r} is not allowed; expected 0 < confidence < 1")


_CV_METHODS = {"ransac": cv2.RANSAC, "lmeds": cv2.LMEDS, "usac_accurate": cv2.USAC_ACCURATE,
               "usac_magsac": cv2.USAC_MAGSAC}


def _pycolmap_camera(K, uv):
    import pycolmap
    w = int(max(2, np.ceil(max(2 * K[0, 2] + 1, uv[:, 0].max() + 1))))
    h = int(max(2, np.ceil(max(2 * K[1, 2] + 1, uv[:, 1].max() + 1))))
    return pycolmap.Camera(model="PINHOLE", width=w, height=h,
                           params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]])


def five_point_rotation(uv1, uv2, K, options: FivePointOptions | None = None) -> RotationResult:
    """Nister's five-point solver in a robust loop; rotation of E closest to identity.

    Parameters
    ----------
    uv1, uv2 : (N, 2) array_like
        N >= 5.
    K : (3, 3) array_like
    options : FivePointOptions or None

    Returns
    -------
    RotationResult
        Diagnostics: ``backend``, ``candidate_angles_deg``, ``n_models`` (OpenCV may return several
        stacked E; all are decomposed and the rotation closest to identity over all is kept).
    """
    name = "five_point"
    opts = _check_options(options, FivePointOptions, name)
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    if len(uv1) < 5:
        return failure(name, f"too few points: {len(uv1)} < 5")
    if opts.backend == "opencv":
        cv2.setRNGSeed(int(opts.seed))
        E, mask = cv2.findEssentialMat(uv1, uv2, K, method=_CV_METHODS[opts.method], prob=opts.confidence,
                                       threshold=opts.threshold_px, maxIters=int(opts.max_iterations))
        if E is None or E.shape[0] < 3 or E.shape[0] % 3 or not np.all(np.isfinite(E)):
            return failure(name, "findEssentialMat found no essential matrix", backend="opencv")
        Es = E.reshape(-1, 3, 3)
        n_in = int(mask.sum()) if mask is not None else len(uv1)
        out = None
    else:
        import pycolmap
        ro = pycolmap.RANSACOptions(max_error=opts.threshold_px, confidence=opts.confidence,
                                    max_num_trials=int(opts.max_iterations),
                                    min_num_trials=int(min(opts.min_iterations, opts.max_iterations)),
                                    random_seed=int(opts.seed))
        cam = _pycolmap_camera(K, np.vstack([uv1, uv2]))
        out = pycolmap.estimate_essential_matrix(uv1, uv2, cam, cam, ro)
        if out is None:
            return failure(name, "pycolmap found no essential matrix", backend="pycolmap")
        Es = np.asarray(out["E"], dtype=np.float64).reshape(1, 3, 3)
        mask = None
        n_in = int(out.get("num_inliers", np.sum(out.get("inlier_mask", np.ones(len(uv1))))))
    best, best_tr, all_angles, best_E = None, -np.inf, [], None
    for Ei in Es:
        R, angles = rotation_from_essential(Ei)
        all_angles.extend(angles)
        tr = float(np.trace(R))
        if tr > best_tr:
            best, best_tr, best_E = R, tr, Ei
    diag = {"backend": opts.backend, "candidate_angles_deg": tuple(all_angles), "n_models": len(Es)}
    if opts.refine:
        from .refine import refine_rotation_sampson
        inl = np.ones(len(uv1), bool) if opts.backend == "pycolmap" or mask is None else mask.ravel() > 0
        if opts.backend == "pycolmap":
            inl = np.asarray(out.get("inlier_mask", inl), bool)
        Kinv = np.linalg.inv(K)
        x1 = Kinv @ np.vstack([uv1[inl].T, np.ones(int(inl.sum()))])
        x2 = Kinv @ np.vstack([uv2[inl].T, np.ones(int(inl.sum()))])
        t0 = essential_rotation_candidates(best_E)[1]
        best, _t, info = refine_rotation_sampson(best, t0, x1, x2)
        diag.update(refine_iterations=info["iterations"], refine_cost0=info["cost0"], refine_cost=info["cost"])
    return success(name, best, n_in, **diag)


def recover_pose_rotation(uv1, uv2, K, E=None):
    """OpenCV's own cheirality choice (``cv2.recoverPose``), kept to show where it fails.

    Parameters
    ----------
    uv1, uv2 : (N, 2) array_like
    K : (3, 3) array_like
    E : (3, 3) ndarray or None
        Essential matrix to decompose; None estimates it with ``findEssentialMat``.

    Returns
    -------
    R : (3, 3) ndarray
        The rotation recoverPose picked (for a 0.25 m baseline and 300-3000 m depths its triangulated
        points fall beyond ``distanceThresh`` or on the wrong side, and the pick is arbitrary).
    n_good : int
        Points recoverPose counted in front of both cameras.
    """
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    if E is None:
        E, _ = cv2.findEssentialMat(uv1, uv2, K, method=cv2.RANSAC, prob=0.999, threshold=1.0)
        E = E[:3]
    n_good, R, _t, _m = cv2.recoverPose(E, uv1, uv2, K)
    return np.asarray(R, dtype=np.float64), int(n_good)


# --------------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------------

def _robust(scoring):
    def run(uv1, uv2, K, options=None):
        from .robust import RobustOptions, robust_rotation
        opts = _check_options(options, RobustOptions, scoring)
        if opts.scoring != scoring:
            opts = dataclasses.replace(opts, scoring=scoring)
        return robust_rotation(uv1, uv2, K, opts)
    run.__name__ = f"{scoring}_rotation"
    run.__doc__ = f"{scoring.upper()} over 7-point F samples; see :func:`evaluation.rotation.robust.robust_rotation`."
    return run


SOLVERS: dict[str, Callable[..., RotationResult]] = {
    "homography": homography_rotation,
    "homography_decomp": homography_decomposition_rotation,
    "eight_point": eight_point_rotation,
    "five_point": five_point_rotation,
    "mlesac": _robust("mlesac"),
    "msac": _robust("msac"),
}
SOLVER_NAMES = tuple(SOLVERS)


def options_for(name: str, **kwargs):
    """The options object of solver ``name`` built from keyword arguments (unknown keys rejected)."""
    from .robust import RobustOptions
    cls = {"homography": HomographyOptions, "homography_decomp": HomographyOptions,
           "eight_point": EightPointOptions, "five_point": FivePointOptions,
           "mlesac": RobustOptions, "msac": RobustOptions}.get(name)
    if cls is None:
        raise ValueError(f"solver: {name!r} is not known; allowed: {list(SOLVER_NAMES)}")
    allowed = {f.name for f in dataclasses.fields(cls)}
    bad = set(kwargs) - allowed
    if bad:
        raise ValueError(f"options: {sorted(bad)} not allowed for solver {name!r}; allowed: {sorted(allowed)}")
    return cls(**kwargs)


def solve(name: str, uv1, uv2, K, options=None) -> RotationResult:
    """Run solver ``name`` (one of :data:`SOLVER_NAMES`) on matched pixels.

    Parameters
    ----------
    name : str
    uv1, uv2 : (N, 2) array_like
        Matched pixels in frames 1 and 2.
    K : (3, 3) array_like
    options : the solver's options dataclass or None

    Returns
    -------
    RotationResult
    """
    if name not in SOLVERS:
        raise ValueError(f"solver: {name!r} is not known; allowed: {list(SOLVER_NAMES)}")
    return SOLVERS[name](uv1, uv2, K, options)
