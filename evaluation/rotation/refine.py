"""Non-linear refinement of a relative pose on its inliers (Sampson error, Levenberg-Marquardt).

The local refinement behind the default five point (OpenCV's RANSAC returns the best *minimal-sample*
essential matrix unrefined: at 100 Hz parallax that model is off by up to tenths of a degree even on
exact data) and behind MLESAC's final step. It minimises the sum of squared signed Sampson distances over
``R`` (3 parameters, a left increment ``exp([w]_x) R``) and the baseline direction ``t`` (2 parameters on
the unit sphere) with the analytic Jacobian: on exact points the problem has zero residual, so the
Gauss-Newton steps converge quadratically to float64 precision even where the cost is nearly flat in
``t`` (a 0.25 m baseline against 300-3000 m depths). [reconstructed: the booklet does not say how its
five point was wrapped]
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.linalg import lapack

from . import _kernels
from .linear import rotation_from_essential

__all__ = [
    "baseline_from_essential",
    "normalised_points",
    "refine_on_inliers",
    "refine_pose",
    "refine_pose_reference",
    "refine_rotation_sampson",
    "refine_rotation_sampson_reference",
    "refine_two_starts",
    "sampson_cost",
    "sampson_signed",
]

_TRIU9 = np.triu(np.ones((9, 9)))


def sampson_signed(E, x1, x2):
    """Signed Sampson distances (N,) of normalised homogeneous points x1, x2 (3, N) to ``E``."""
    Ex1 = E @ x1
    Etx2 = E.T @ x2
    num = (x2 * Ex1).sum(axis=0)
    den = Ex1[0] ** 2 + Ex1[1] ** 2 + Etx2[0] ** 2 + Etx2[1] ** 2
    return num / np.sqrt(np.maximum(den, 1e-300))


def sampson_cost(R, t, x1, x2):
    """Sum of squared Sampson distances (normalised units) of ``E = [t]_x R``."""
    return float(_kernels.sampson_cost_rt(R, np.asarray(t, dtype=np.float64), x1, x2))


def baseline_from_essential(E, R):
    """Unit baseline ``t`` with ``E ~ [t]_x R`` (sign undetermined): the skew part of ``E R^T``."""
    return _kernels.baseline(np.ascontiguousarray(E, dtype=np.float64), np.ascontiguousarray(R, dtype=np.float64))


def _skew(t):
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def _tangent_basis(t):
    """Two unit vectors (Python tuples) orthogonal to the unit vector ``t`` and to each other."""
    tx, ty, tz = t
    if abs(tx) < 0.9:  # b1 = t x (1, 0, 0)
        b = (0.0, tz, -ty)
    else:  # b1 = t x (0, 1, 0)
        b = (-tz, 0.0, tx)
    n = 1.0 / math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    b1 = (b[0] * n, b[1] * n, b[2] * n)
    b2 = (ty * b1[2] - tz * b1[1], tz * b1[0] - tx * b1[2], tx * b1[1] - ty * b1[0])
    return b1, b2


def _design(x1, x2):
    """Per-point products the residual and Jacobian are linear in (computed once per refinement).

    ``W`` (9, N) = x2 (x) x1 gives the epipolar numerators ``vec(G) . W``; ``V`` (18, N) = [x1 (x) x1;
    x2 (x) x2] gives the Sampson denominator and its derivatives from 3 x 3 products.
    """
    n = x1.shape[1]
    W = (x2[:, None, :] * x1[None, :, :]).reshape(9, n)
    V = np.concatenate(((x1[:, None, :] * x1[None, :, :]).reshape(9, n),
                        (x2[:, None, :] * x2[None, :, :]).reshape(9, n)))
    return W, V


def _residual_jacobian(R, t, W, V):
    """Sampson residuals r (N,) and their Jacobian (5, N) w.r.t. (w, beta) at (R, t).

    ``E = [t]_x R``; ``dE/dw_k = [t]_x [e_k]_x R = (e_k t^T - t_k I) R``; ``dE/dbeta_j = [b_j]_x R`` (the
    normalisation of t is second order). With ``G_p`` these six matrices, the numerators are
    ``vec(G_p) . (x2 (x) x1)`` and the denominator terms ``(G_p x1)_c (E x1)_c`` are ``vec(G_p[c]^T E[c]) .
    (x1 (x) x1)``: two matrix products for all points and parameters.
    """
    tx, ty, tz = t.tolist()
    b1, b2 = _tangent_basis((tx, ty, tz))
    L = np.array((0.0, -tz, ty, tz, 0.0, -tx, -ty, tx, 0.0,
                  0.0, ty, tz, 0.0, -tx, 0.0, 0.0, 0.0, -tx,
                  -ty, 0.0, 0.0, tx, 0.0, tz, 0.0, 0.0, -ty,
                  -tz, 0.0, 0.0, 0.0, -tz, 0.0, tx, ty, 0.0,
                  0.0, -b1[2], b1[1], b1[2], 0.0, -b1[0], -b1[1], b1[0], 0.0,
                  0.0, -b2[2], b2[1], b2[2], 0.0, -b2[0], -b2[1], b2[0], 0.0)).reshape(6, 3, 3)
    G = L @ R  # (6, 3, 3): E and its five derivatives
    E = G[0]
    Q = np.concatenate((np.swapaxes(G[:, :2], 1, 2) @ E[:2], G[:, :, :2] @ E[:, :2].T), axis=1)  # (6, 6, 3)
    num = G.reshape(6, 9) @ W  # (6, N): n and dn/dp
    DD = Q.reshape(6, 18) @ V  # (6, N): D and dD/dp / 2
    D = np.maximum(DD[0], 1e-300)
    inv_sd = 1.0 / np.sqrt(D)
    r = num[0] * inv_sd
    J = (num[1:] - DD[1:] * (num[0] / D)) * inv_sd
    return r, J, b1, b2


def refine_rotation_sampson(R0, t0, x1, x2, *, max_iterations=10, tol=1e-3):
    """Levenberg-Marquardt (analytic Jacobian) on the Sampson error of ``E = [t]_x R``, compiled.

    :func:`._kernels.lm_sampson`: the algorithm of :func:`refine_rotation_sampson_reference` (same
    parametrisation, damping and stopping rules) with the 5 x 5 normal equations accumulated point by
    point; about 15x faster at N = 350. Arguments and returns as there (without ``design``).
    """
    R, t, it, cost0, cost = _kernels.lm_sampson(np.ascontiguousarray(R0, dtype=np.float64),
                                                np.ascontiguousarray(t0, dtype=np.float64), x1, x2,
                                                int(max_iterations), float(tol))
    return R, t, {"iterations": int(it), "cost0": float(cost0), "cost": float(cost)}


def refine_rotation_sampson_reference(R0, t0, x1, x2, *, max_iterations=10, tol=1e-3, design=None):
    """Levenberg-Marquardt (analytic Jacobian) on the Sampson error of ``E = [t]_x R`` (NumPy reference).

    Parameters
    ----------
    R0 : (3, 3) ndarray
        Starting rotation (cam2 from cam1).
    t0 : (3,) ndarray
        Starting baseline direction (any sign, any norm > 0).
    x1, x2 : (3, N) ndarray
        Normalised homogeneous image points ``K^-1 [u, v, 1]``, N >= 5.
    max_iterations : int
    tol : float
        Stop when an iteration lowers the cost by less than this fraction. Along the shallow valley of
        a 100 Hz pair convergence is linear (the baseline direction drifts); at 1e-3 the rotation is
        within ~0.01 px of the converged one. Exact points converge quadratically to a cost below
        ``1e-26 N`` (Sampson RMS 1e-13 in normalised units), where it stops too.
    design : tuple or None
        ``_design(x1, x2)`` when the caller already has it.

    Returns
    -------
    R : (3, 3) ndarray
    t : (3,) ndarray, unit
    info : dict
        ``iterations``, ``cost0``, ``cost`` (sum of squared Sampson distances, normalised units).
    """
    R = np.array(R0, dtype=np.float64)
    t = np.asarray(t0, dtype=np.float64)
    t = t / math.sqrt(t @ t)
    W, V = _design(x1, x2) if design is None else design
    floor = 1e-26 * x1.shape[1]
    r, J, b1, b2 = _residual_jacobian(R, t, W, V)
    cost0 = cost = float(r @ r)
    lam = 1e-6
    it = 0
    for it in range(1, max_iterations + 1):
        if cost <= floor:
            it -= 1
            break
        A = J @ J.T
        g = -(J @ r)
        dA = A.diagonal().copy()
        improved = done = False
        tx, ty, tz = t.tolist()
        for _ in range(5):
            Ad = A.copy()
            Ad.flat[::6] += lam * dA
            ok, step = cv2.solve(Ad, g, flags=cv2.DECOMP_CHOLESKY)
            if not ok:
                lam *= 10.0
                continue
            s3, s4 = float(step[3, 0]), float(step[4, 0])
            Rn = cv2.Rodrigues(step[:3])[0] @ R
            u = (tx + s3 * b1[0] + s4 * b2[0], ty + s3 * b1[1] + s4 * b2[1], tz + s3 * b1[2] + s4 * b2[2])
            inv = 1.0 / math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            tn = np.array((u[0] * inv, u[1] * inv, u[2] * inv))
            rn, Jn, b1n, b2n = _residual_jacobian(Rn, tn, W, V)
            cn = float(rn @ rn)
            if cn <= cost:
                done = cost - cn <= tol * cost
                R, t, r, J, b1, b2, cost = Rn, tn, rn, Jn, b1n, b2n, cn
                lam = max(lam * 0.1, 1e-12)
                improved = True
                break
            lam *= 10.0
        if not improved or done:
            break
    return R, t, {"iterations": it, "cost0": cost0, "cost": cost}


_ALL = np.zeros(0, bool)  # "every point" for _kernels.reselect
_TOL = 1e-3  # refine_rotation_sampson's default stopping rule
_NO_NORMALISATION = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
_I3 = np.eye(3)


def _eight_point_start(x1, x2):
    """Rotation and baseline of the linear 8-point on normalised camera coordinates x1, x2 (3, N).

    Not Hartley-centred (normalised camera coordinates are already of order 1); used only as a second
    starting point, exact on exact points. Returns None when the points do not determine it.
    """
    At, _, _ = _kernels.design8(x1[:2].T, x2[:2].T, False)  # rows x2 (x) x1 (third coordinates are 1)
    E, R, _, status, cond = _kernels.eight_point_post(lapack.dgeqrf(At.T)[0], _NO_NORMALISATION, _I3)
    if not cond > 1e-12 or status == 1:
        return None
    if status == 2:
        R, _ = rotation_from_essential(E)
        if R is None:
            return None
    return R, baseline_from_essential(E, R)


def refine_two_starts(R0, E0, x1, x2, *, max_iterations=10):
    """Sampson Levenberg-Marquardt from a robust model and, where it fits better, from the linear 8-point.

    At 100 Hz parallax the Sampson cost has shallow local minima (rotation traded against the weakly
    observed baseline direction): from a minimal-sample start it can stop a tenth of a degree off with
    residuals of 1e-3 px. The linear 8-point on the same points is exact on exact points, so when it
    fits better than the refined robust model it is refined too and the lower cost wins (on noisy points
    the refined robust model nearly always fits better and is kept).

    Returns
    -------
    R : (3, 3) ndarray
    t : (3,) ndarray
    info : dict
        As :func:`refine_rotation_sampson`, plus ``start`` ('robust' or 'eight_point'); ``iterations``
        counts both runs.
    """
    n = x1.shape[1]
    floor = 1e-26 * n
    start, c8 = None, math.inf
    if n >= 9:
        start = _eight_point_start(x1, x2)
        if start is not None:
            c8 = sampson_cost(*start, x1, x2)
            if c8 <= floor:  # an exact fit of every point is the global minimum: nothing to refine
                return start[0], start[1], {"iterations": 0, "cost0": c8, "cost": c8, "start": "eight_point"}
    R, t, info = refine_rotation_sampson(R0, baseline_from_essential(E0, R0), x1, x2,
                                         max_iterations=max_iterations)
    info["start"] = "robust"
    if start is not None and c8 < info["cost"]:
        R8, t8, info8 = refine_rotation_sampson(*start, x1, x2, max_iterations=max_iterations)
        if info8["cost"] < info["cost"]:
            R, t, info = R8, t8, dict(info8, start="eight_point", cost0=info["cost0"],
                                      iterations=info["iterations"] + info8["iterations"])
    return R, t, info


def normalised_points(uv, Kinv):
    """Homogeneous normalised points ``K^-1 [u, v, 1]`` (3, N) of pixels (N, 2)."""
    x = np.empty((3, uv.shape[0]))
    x[:2] = uv.T
    x[2] = 1.0
    return Kinv @ x


def refine_pose(R0, E0, uv1, uv2, K, inliers, threshold_px, *, eight_point_start=False, max_iterations=10,
                reselect=2):
    """Sampson refinement of a robust model on its inliers, with inlier re-selection (local optimisation).

    One compiled call (:func:`._kernels.refine_pose`: the points are normalised, masked and refined
    without a return to Python in between); :func:`refine_pose_reference` is the same algorithm composed
    of the separate kernels (and the one that runs in the rare case of a full-rank 8-point start, which
    needs the SVD fallback of :func:`.linear.rotation_from_essential`). Arguments and returns as there.
    """
    inl = _ALL if inliers is None else np.ascontiguousarray(inliers, dtype=bool)
    R, _t, inl_out, it, cost0, cost, start, reselected, status = _kernels.refine_pose(
        np.ascontiguousarray(R0, dtype=np.float64), np.ascontiguousarray(E0, dtype=np.float64), uv1, uv2, K, inl,
        threshold_px / math.sqrt(K[0, 0] * K[1, 1]), bool(eight_point_start), int(max_iterations), _TOL, int(reselect))
    if status:
        return refine_pose_reference(R0, E0, uv1, uv2, K, inliers, threshold_px, eight_point_start=eight_point_start,
                                     max_iterations=max_iterations, reselect=reselect)
    return R, inl_out, {"iterations": it, "cost0": cost0, "cost": cost,
                        "start": "eight_point" if start else "robust", "reselected": reselected}


def refine_pose_reference(R0, E0, uv1, uv2, K, inliers, threshold_px, *, eight_point_start=False,
                          max_iterations=10, reselect=2):
    """Sampson refinement of a robust model on its inliers, with inlier re-selection (local optimisation).

    Parameters
    ----------
    R0 : (3, 3) ndarray
        Robust model's rotation (closest to identity).
    E0 : (3, 3) ndarray
        Its essential matrix (gives the starting baseline).
    uv1, uv2 : (N, 2) ndarray
        All matched pixels.
    K : (3, 3) ndarray
    inliers : (N,) bool ndarray or None
        The robust stage's inliers (None: all).
    threshold_px : float
        Inlier threshold on the Sampson distance, pixels (converted with ``sqrt(fx fy)``).
    eight_point_start : bool
        Also start from the linear 8-point (:func:`refine_two_starts`).
    max_iterations : int
    reselect : int
        Rounds of: inliers of the refined model, refine again when they changed (LO-RANSAC's idea: the
        robust stage's inliers come from a minimal-sample model).

    Returns
    -------
    R : (3, 3) ndarray
    inliers : (N,) bool ndarray
    info : dict
        ``iterations`` (all runs), ``cost0``, ``cost``, ``start``, ``reselected`` (rounds that changed the
        inlier set).
    """
    X = _kernels.normalised_pair(uv1, uv2, K)
    X1, X2 = X[0], X[1]
    if inliers is None:
        inl = _ALL
        x1, x2 = X1, X2
    else:
        inl = np.asarray(inliers, bool)
        x1, x2 = X1[:, inl], X2[:, inl]
    if eight_point_start:
        R, t, info = refine_two_starts(R0, E0, x1, x2, max_iterations=max_iterations)
    else:
        R, t, info = refine_rotation_sampson(R0, _kernels.baseline(E0, R0), x1, x2, max_iterations=max_iterations)
        info["start"] = "robust"
    thr = threshold_px / math.sqrt(K[0, 0] * K[1, 1])
    info["reselected"] = 0
    for _ in range(reselect):
        new, count, changed = _kernels.reselect(R, t, X1, X2, thr, inl)
        if count < 8 or not changed:
            break
        inl = new
        R, t, more = refine_rotation_sampson(R, t, X1[:, inl], X2[:, inl], max_iterations=max_iterations)
        info.update(cost=more["cost"], iterations=info["iterations"] + more["iterations"])
        info["reselected"] += 1
    if inl is _ALL:
        inl = np.ones(uv1.shape[0], bool)
    return R, inl, info


def refine_on_inliers(R0, E, uv1, uv2, Kinv, inliers=None, **kw):
    """:func:`refine_rotation_sampson` started from ``(R0, t(E))`` on pixels (N, 2) (optionally masked)."""
    if inliers is not None:
        uv1, uv2 = uv1[inliers], uv2[inliers]
    return refine_rotation_sampson(R0, baseline_from_essential(E, R0), normalised_points(uv1, Kinv),
                                   normalised_points(uv2, Kinv), **kw)
