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
    Hartley-normalised linear 8-point F, ``E = K^T F K``, rank 2, rotation closest to identity (in
    closed form, :func:`.linear.rotation_from_essential`).
``five_point``
    Nister's five-point solver in OpenCV's RANSAC, refined on its inliers by our Levenberg-Marquardt
    on the Sampson error (default), or pycolmap's LO-RANSAC.
``mlesac``
    Torr-Zisserman MLESAC over 7-point F samples, implemented here (:mod:`.robust`).
``msac``
    The same sampler and refinement scored by truncated quadratic cost (the reference for MLESAC).

Layout: the linear kernels live in :mod:`.linear`, the non-linear refinement in :mod:`.refine`, MLESAC in
:mod:`.robust`; this module imports those and none of them imports this one.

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
from scipy.linalg import lapack

from . import _kernels
from .geometry import project_to_so3
from .linear import (
    eight_point_core,
    fit_fundamental_8point,
    fit_homography_dlt,
    rotation_from_essential,
)
from .refine import refine_pose
from .result import RotationResult, failure, success, success_owned, validate_inputs
from .robust import RobustOptions, robust_rotation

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
    method : {'qr', 'svd', 'eigh', 'opencv'}
        Null space from the SVD of the 9 x 9 R factor of a QR decomposition of the N x 9 system
        (default: the precision of an SVD of the system, exact data to ~1e-14 deg, at a fifth of its
        cost), by an SVD of the N x 9 system itself, by the 9 x 9 normal equations (exact data to
        ~1e-7 deg), or OpenCV's own normalised 8-point (``cv2.findFundamentalMat`` with ``FM_8POINT``,
        normal equations; no conditioning figure, so a degenerate set is reported only when OpenCV
        returns no F).
    """

    min_conditioning: float = 1e-12
    method: str = "qr"

    def __post_init__(self):
        if self.method not in ("qr", "svd", "eigh", "opencv"):
            raise ValueError(f"method: {self.method!r} is not allowed; expected 'qr', 'svd', 'eigh' or 'opencv'")


_EIGHT_POINT_DEFAULT = EightPointOptions()
_NO_NORMALISATION = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])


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
    opts = _EIGHT_POINT_DEFAULT if options is None else _check_options(options, EightPointOptions, name)
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    n = uv1.shape[0]
    if n < 8:
        return failure(name, f"too few points: {n} < 8")
    if opts.method == "qr":
        # one compiled pass for the normalised system, LAPACK's QR, one compiled call for the rest
        At, nm, _ = _kernels.design8(uv1, uv2, True)
        if n < 9:
            return failure(name, "degenerate configuration: 8-point conditioning 0", conditioning=0.0)
        E, R, ang, status, cond = _kernels.eight_point_post(lapack.dgeqrf(At.T)[0], nm, K)
        if not cond > opts.min_conditioning:
            return failure(name, f"degenerate configuration: 8-point conditioning {cond:.3g}", conditioning=cond)
        if status == 0:
            return success_owned(name, R, n, {"conditioning": cond, "candidate_angles_deg": (ang[0], ang[1])})
        R, angles = rotation_from_essential(E)
    elif opts.method == "opencv":
        F, _ = cv2.findFundamentalMat(uv1, uv2, cv2.FM_8POINT)
        if F is None or F.shape != (3, 3):
            return failure(name, "degenerate configuration: OpenCV's 8-point returned no F")
        E, cond = _kernels.essential_from_normalised(F, _NO_NORMALISATION, K), math.nan  # K^T F K
        R, angles = rotation_from_essential(E)
    else:
        Fn, nm, cond = eight_point_core(uv1, uv2, method=opts.method)
        if Fn is None or not cond > opts.min_conditioning:
            return failure(name, f"degenerate configuration: 8-point conditioning {cond:.3g}", conditioning=cond)
        E = _kernels.essential_from_normalised(Fn, nm, K)
        R, angles = rotation_from_essential(E)
    if R is None:
        return failure(name, "degenerate configuration: essential matrix of rank < 2", conditioning=cond)
    return success_owned(name, R, n, {"conditioning": cond, "candidate_angles_deg": angles})


@dataclass(frozen=True, kw_only=True)
class FivePointOptions:
    """Options of the robust five-point solver.

    Attributes
    ----------
    backend : {'opencv', 'pycolmap'}
        ``opencv`` (default): ``cv2.findEssentialMat`` (Nister's 5-point inside RANSAC). Its RANSAC
        returns the best minimal-sample E unrefined, which on exact 100 Hz data is off by up to tenths
        of a degree, hence ``refine``. ``pycolmap``: ``pycolmap.estimate_essential_matrix`` (5-point
        inside LO-RANSAC, whose local optimisation refines E on the inliers: <= 1e-8 deg on exact data;
        about 15x the cost of the default).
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
        Random seed (OpenCV: ``cv2.setRNGSeed``; pycolmap: ``random_seed``).
    refine : bool
        Levenberg-Marquardt with the analytic Jacobian on the Sampson error of (R, t) over the robust
        inliers (:mod:`.refine`), started from the robust model. On by default: it brings OpenCV's
        minimal-sample model to float64 precision on exact points (as pycolmap's LO-RANSAC) at about a
        third of the OpenCV estimator's cost.
    refine_iterations : int
        Maximum Levenberg-Marquardt iterations.
    """

    backend: str = "opencv"
    method: str = "ransac"
    threshold_px: float = 1.0
    confidence: float = 0.999
    max_iterations: int = 1000
    min_iterations: int = 50
    seed: int = 0
    refine: bool = True
    refine_iterations: int = 10

    def __post_init__(self):
        if self.backend not in ("opencv", "pycolmap"):
            raise ValueError(f"backend: {self.backend!r} is not allowed; expected 'opencv' or 'pycolmap'")
        if self.method not in _CV_METHODS:
            raise ValueError(f"method: {self.method!r} is not allowed; expected one of {sorted(_CV_METHODS)}")
        if not self.threshold_px > 0:
            raise ValueError(f"threshold_px: {self.threshold_px!r} is not allowed; expected > 0")
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence: {self.confidence!r} is not allowed; expected 0 < confidence < 1")
        if self.refine_iterations < 1:
            raise ValueError(f"refine_iterations: {self.refine_iterations!r} is not allowed; expected >= 1")


_NO_MASK = np.zeros((0, 1), np.uint8)
_REFINE_TOL = 1e-3  # .refine.refine_rotation_sampson's default
_RESELECT = 2  # .refine.refine_pose's default
_CV_METHODS = {"ransac": cv2.RANSAC, "lmeds": cv2.LMEDS, "usac_accurate": cv2.USAC_ACCURATE,
               "usac_magsac": cv2.USAC_MAGSAC}
_FIVE_POINT_DEFAULT = FivePointOptions()


def _pycolmap_camera(K, uv):
    import pycolmap
    w = int(max(2, np.ceil(max(2 * K[0, 2] + 1, uv[:, 0].max() + 1))))
    h = int(max(2, np.ceil(max(2 * K[1, 2] + 1, uv[:, 1].max() + 1))))
    return pycolmap.Camera(model="PINHOLE", width=w, height=h,
                           params=[K[0, 0], K[1, 1], K[0, 2], K[1, 2]])


def five_point_rotation(uv1, uv2, K, options: FivePointOptions | None = None) -> RotationResult:
    """Nister's five-point solver in a robust loop, refined on its inliers; rotation closest to identity.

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
        stacked E; all are decomposed and the rotation closest to identity over all is kept), and with
        ``refine`` ``refine_iterations``, ``refine_cost0``, ``refine_cost``.
    """
    name = "five_point"
    opts = _FIVE_POINT_DEFAULT if options is None else _check_options(options, FivePointOptions, name)
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    n = uv1.shape[0]
    if n < 5:
        return failure(name, f"too few points: {n} < 5")
    if opts.backend == "opencv":
        cv2.setRNGSeed(int(opts.seed))
        E, mask = cv2.findEssentialMat(uv1, uv2, K, method=_CV_METHODS[opts.method], prob=opts.confidence,
                                       threshold=opts.threshold_px, maxIters=int(opts.max_iterations))
        if E is None or E.ndim != 2 or E.shape[1] != 3 or E.shape[0] < 3 or E.shape[0] % 3:
            return failure(name, "findEssentialMat found no essential matrix", backend="opencv")
        # the hot path: model choice and refinement in one compiled call (status 3: the Python path
        # below, which has the SVD fallback for a full-rank E)
        R, ang, n_in, it, c0, c1, start, resel, status = _kernels.five_point_post(
            E, _NO_MASK if mask is None else mask, uv1, uv2, K, opts.threshold_px / math.sqrt(K[0, 0] * K[1, 1]),
            opts.refine, int(opts.refine_iterations), _REFINE_TOL, _RESELECT)
        if status == 1:
            return failure(name, "findEssentialMat found no essential matrix", backend="opencv")
        if status == 2:
            return failure(name, "degenerate configuration: essential matrix of rank < 2", backend="opencv")
        if status == 0:
            diag = {"backend": "opencv", "candidate_angles_deg": tuple(ang.tolist()), "n_models": E.shape[0] // 3}
            if not math.isnan(c0):  # refined (NaN when not: refine off or fewer than 5 inliers)
                diag.update(refine_iterations=it, refine_cost0=c0, refine_cost=c1,
                            refine_start="eight_point" if start else "robust", refine_reselected=resel)
            return success_owned(name, R, n_in, diag)
        Es = E.reshape(-1, 3, 3)
        inl = mask.ravel().astype(bool) if mask is not None else None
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
        inl = np.asarray(out["inlier_mask"], bool) if "inlier_mask" in out else None
    best, best_tr, all_angles, best_E = None, -math.inf, [], None
    for Ei in Es:
        R, angles = rotation_from_essential(Ei)
        all_angles.extend(angles)
        if R is not None and (tr := R[0, 0] + R[1, 1] + R[2, 2]) > best_tr:
            best, best_tr, best_E = R, tr, Ei
    if best is None:
        return failure(name, "degenerate configuration: essential matrix of rank < 2", backend=opts.backend)
    n_in = int(inl.sum()) if inl is not None else n
    diag = {"backend": opts.backend, "candidate_angles_deg": tuple(all_angles), "n_models": len(Es)}
    if opts.refine and n_in >= 5:
        best, inl, info = refine_pose(best, best_E, uv1, uv2, K, None if n_in == n else inl, opts.threshold_px,
                                      eight_point_start=True, max_iterations=opts.refine_iterations)
        n_in = int(inl.sum())
        diag.update(refine_iterations=info["iterations"], refine_cost0=info["cost0"], refine_cost=info["cost"],
                    refine_start=info["start"], refine_reselected=info["reselected"])
    return success_owned(name, best, n_in, diag)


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
