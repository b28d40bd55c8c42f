"""Linear kernels of the rotation solvers: the DLT homography, the normalised 8-point F, E -> R in closed
form (thesis 2, SPEC §7.4).

These take already validated float64 arrays (:func:`.result.validate_inputs` runs once at the public
boundary) and cost a fixed number of NumPy/OpenCV/LAPACK calls whatever N: no Python loop over points.
Both :mod:`.solvers` and :mod:`.robust` import from here, and neither imports the other's kernels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.linalg import lapack

from . import _kernels
from .geometry import essential_rotation_candidates, hartley_normalisation

__all__ = [
    "eight_point_core",
    "eight_point_normalised",
    "fit_fundamental_8point",
    "fit_homography_dlt",
    "rotation_from_essential",
    "rotation_from_essential_reference",
    "rotations_from_essential",
]

_TRIU9 = np.triu(np.ones((9, 9)))
_SQRT2 = math.sqrt(2.0)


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


def _design(uv1, uv2, weights=None):
    """Isotropically normalised 8-point system ``A`` (N, 9), Fortran-ordered, and the two normalisations.

    Normalisation (Hartley): centroid to the origin and RMS distance sqrt(2) (the RMS form needs no
    square root per point; H&Z 4.4.4: the precise scaling is not critical). Rows of A:
    ``[u x, u y, u, v x, v y, v, x, y, 1]`` with (x, y) in image 1 and (u, v) in image 2. One compiled
    pass (:func:`._kernels.design8`).
    """
    At, nm, _ = _kernels.design8(uv1, uv2, True)
    if weights is not None:
        At *= weights
    return At.T, (nm[0], nm[1], nm[2]), (nm[3], nm[4], nm[5])  # A (N, 9), Fortran-ordered: LAPACK takes it as is


def _normalisation_matrix(s, cx, cy):
    return np.array([[s, 0.0, -s * cx], [0.0, s, -s * cy], [0.0, 0.0, 1.0]])


def eight_point_normalised(uv1, uv2, weights=None, method="qr"):
    """Rank-2 8-point F in Hartley-normalised coordinates (H&Z alg. 11.1, steps (i)-(ii)).

    Parameters
    ----------
    uv1, uv2 : (N, 2) float64 ndarray, N >= 8
    weights : (N,) ndarray or None
        Row weights.
    method : {'qr', 'svd', 'eigh'}
        Null vector of the N x 9 system: ``qr`` (default) an SVD of the 9 x 9 R factor of its QR (the same singular values and precision as an SVD of A, at a fifth of the cost);
        ``svd`` an SVD of A itself; ``eigh`` the 9 x 9 normal equations (precision ~ sqrt of machine
        epsilon on exact data).

    Returns
    -------
    Fn : (3, 3) ndarray
        Rank 2, ``[q, 1] Fn [p, 1]^T = 0`` in normalised coordinates, Frobenius norm 1.
    norm1, norm2 : tuple (s, cx, cy)
        Normalisations ``p = s (uv - c)`` of the two images.
    conditioning : float
        s[-2] / s[0] of the normalised system (near 0: F not determined).
    """
    Fn, nm, cond = eight_point_core(uv1, uv2, weights, method)
    return Fn, (nm[0], nm[1], nm[2]), (nm[3], nm[4], nm[5]), cond


def eight_point_core(uv1, uv2, weights=None, method="qr"):
    """:func:`eight_point_normalised` with the normalisations as one (6,) array ``s1, c1x, c1y, s2, c2x, c2y``."""
    At, nm, _ = _kernels.design8(uv1, uv2, True)
    if weights is not None:
        At *= weights
    A = At.T  # (N, 9), Fortran-ordered: LAPACK takes it as is
    if method == "qr":
        # A = Q R: R (9 x 9) has the singular values and right singular vectors of A
        if A.shape[0] < 9:
            return None, nm, 0.0
        w, _, vt = cv2.SVDecomp(lapack.dgeqrf(A)[0][:9] * _TRIU9)
        f, cond = vt[8], (w[7, 0] / w[0, 0] if w[0, 0] > 0 else 0.0)
    elif method == "svd":
        _, s, vt = np.linalg.svd(A, full_matrices=False)
        f, cond = vt[-1], (s[-2] / s[0] if s[0] > 0 else 0.0)
    elif method == "eigh":
        w, V = np.linalg.eigh(A.T @ A)
        f, cond = V[:, 0], (math.sqrt(max(w[1], 0.0) / w[-1]) if w[-1] > 0 else 0.0)
    else:
        raise ValueError(f"method: {method!r} is not allowed; expected 'qr', 'svd' or 'eigh'")
    w3, u3, vt3 = cv2.SVDecomp(f.reshape(3, 3))
    Fn = (u3[:, :2] * w3[:2, 0]) @ vt3[:2]
    return Fn, nm, float(cond)


def fit_fundamental_8point(uv1, uv2, weights=None, method="qr"):
    """Hartley-normalised linear 8-point fundamental matrix in pixels, rank 2 enforced (H&Z alg. 11.1).

    Parameters
    ----------
    uv1, uv2 : (N, 2) float64 ndarray, N >= 8
    weights : (N,) ndarray or None
        Optional row weights (used by robust refinement).
    method : {'qr', 'svd', 'eigh'}
        Null-space solver, see :func:`eight_point_normalised`.

    Returns
    -------
    F : (3, 3) ndarray
        ``[u2, v2, 1] F [u1, v1, 1]^T = 0``, Frobenius norm 1 (NaN when fewer than 9 rows).
    conditioning : float
        s[-2] / s[0] of the normalised system (near 0: F not determined).
    """
    Fn, n1, n2, cond = eight_point_normalised(uv1, uv2, weights, method)
    if Fn is None:
        return np.full((3, 3), np.nan), 0.0
    F = _normalisation_matrix(*n2).T @ Fn @ _normalisation_matrix(*n1)
    return F / np.linalg.norm(F), cond


def rotation_from_essential(E):
    """Rotation of ``E`` closest to identity, in closed form, with the angles of both candidates.

    Compiled (:func:`._kernels.essential_rotation`); :func:`rotation_from_essential_reference` is the same
    closed form in Python (the derivation below).

    For ``E = [t]_x R`` the cofactor matrix is ``t t^T R`` and ``[t]_x E = (t t^T - |t|^2 I) R``, so
    ``R = (cof(E) - [t]_x E) / |t|^2``; ``-t`` gives the twisted-pair rotation ``(2 t t^T - I) R``. A rank-2
    E with unequal singular values ``a, b`` is first mapped to the closest essential matrix (singular
    values 1, 1, 0; the SVD's ``U diag(1, 1, 0) V^T``) without an SVD:
    ``E_hat = (((a + b)^2 - a b) E - E E^T E) / (a b (a + b))``, where ``a^2 + b^2 = |E|_F^2`` and
    ``a b = |cof(E)|_F``. A full-rank E (not produced by these solvers) falls back to the SVD.

    Parameters
    ----------
    E : (3, 3) ndarray
        ``x2^T E x1 = 0`` for normalised image points, any scale and sign.

    Returns
    -------
    R : (3, 3) ndarray or None
        None when E has rank < 2 (no rotation is determined).
    candidate_angles_deg : tuple of float
        Angles of the two candidate rotations (one near 0, the other near 180 at small motion).
    """
    E = np.ascontiguousarray(E, dtype=np.float64)
    R, ang, status = _kernels.essential_rotation(E)
    if status == 0:
        return R, (float(ang[0]), float(ang[1]))
    if status == 1:
        return None, (math.nan, math.nan)
    return rotation_from_essential_reference(E)


def rotation_from_essential_reference(E):
    """:func:`rotation_from_essential` in Python (the reference the compiled kernel is tested against)."""
    (a, b, c), (d, e, f), (g, h, i) = E.tolist()
    C = (e * i - f * h, f * g - d * i, d * h - e * g, h * c - i * b, i * a - g * c, g * b - h * a,
         b * f - c * e, c * d - a * f, a * e - b * d)
    n2 = a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i
    ab = math.sqrt(sum(x * x for x in C))
    if not ab > 1e-13 * n2:
        return None, (math.nan, math.nan)
    det = a * C[0] + b * C[1] + c * C[2]
    if abs(det) > 1e-9 * ab * math.sqrt(n2):  # not rank 2: the closed form's projection does not apply
        Rs, _ = essential_rotation_candidates(np.asarray(E, dtype=np.float64))
        tr = [Rs[k, 0, 0] + Rs[k, 1, 1] + Rs[k, 2, 2] for k in (0, 1)]
        ang = tuple(math.degrees(math.acos(min(1.0, max(-1.0, 0.5 * (x - 1.0))))) for x in tr)
        return Rs[0 if tr[0] >= tr[1] else 1], ang
    s = math.sqrt(n2 + 2.0 * ab)
    S00, S01, S02 = a * a + b * b + c * c, a * d + b * e + c * f, a * g + b * h + c * i
    S11, S12, S22 = d * d + e * e + f * f, d * g + e * h + f * i, g * g + h * h + i * i
    k1, k2 = (s * s - ab) / (ab * s), 1.0 / (ab * s)
    a, b, c, d, e, f, g, h, i = (
        k1 * a - k2 * (S00 * a + S01 * d + S02 * g), k1 * b - k2 * (S00 * b + S01 * e + S02 * h),
        k1 * c - k2 * (S00 * c + S01 * f + S02 * i), k1 * d - k2 * (S01 * a + S11 * d + S12 * g),
        k1 * e - k2 * (S01 * b + S11 * e + S12 * h), k1 * f - k2 * (S01 * c + S11 * f + S12 * i),
        k1 * g - k2 * (S02 * a + S12 * d + S22 * g), k1 * h - k2 * (S02 * b + S12 * e + S22 * h),
        k1 * i - k2 * (S02 * c + S12 * f + S22 * i))
    C = (e * i - f * h, f * g - d * i, d * h - e * g, h * c - i * b, i * a - g * c, g * b - h * a,
         b * f - c * e, c * d - a * f, a * e - b * d)
    # cof(E_hat) = t t^T R has rank 1: its largest column is t (up to sign and scale)
    m0 = C[0] * C[0] + C[3] * C[3] + C[6] * C[6]
    m1 = C[1] * C[1] + C[4] * C[4] + C[7] * C[7]
    m2 = C[2] * C[2] + C[5] * C[5] + C[8] * C[8]
    j = 0 if m0 >= m1 and m0 >= m2 else (1 if m1 >= m2 else 2)
    inv = 1.0 / math.sqrt((m0, m1, m2)[j])
    tx, ty, tz = C[j] * inv, C[3 + j] * inv, C[6 + j] * inv
    X = (ty * g - tz * d, ty * h - tz * e, ty * i - tz * f,
         tz * a - tx * g, tz * b - tx * h, tz * c - tx * i,
         tx * d - ty * a, tx * e - ty * b, tx * f - ty * c)  # [t]_x E_hat
    tr1 = C[0] + C[4] + C[8] - X[0] - X[4] - X[8]
    tr2 = C[0] + C[4] + C[8] + X[0] + X[4] + X[8]
    sg = -1.0 if tr1 >= tr2 else 1.0
    R = np.array([C[0] + sg * X[0], C[1] + sg * X[1], C[2] + sg * X[2],
                  C[3] + sg * X[3], C[4] + sg * X[4], C[5] + sg * X[5],
                  C[6] + sg * X[6], C[7] + sg * X[7], C[8] + sg * X[8]]).reshape(3, 3)
    return R, (math.degrees(math.acos(min(1.0, max(-1.0, 0.5 * (tr1 - 1.0))))),
               math.degrees(math.acos(min(1.0, max(-1.0, 0.5 * (tr2 - 1.0))))))


def _cofactor(M):
    r0, r1, r2 = M[..., 0, :], M[..., 1, :], M[..., 2, :]
    return np.stack([np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)], axis=-2)


def rotations_from_essential(E):
    """Batched :func:`rotation_from_essential` for rank-2 essential matrices (the same closed form).

    Parameters
    ----------
    E : (M, 3, 3) ndarray

    Returns
    -------
    R : (M, 3, 3) ndarray
        The candidate closest to identity; NaN where E has rank < 2 or is not finite.
    candidate_angles_deg : (M, 2) ndarray
    """
    E = np.asarray(E, dtype=np.float64)
    if E.ndim != 3 or E.shape[1:] != (3, 3):
        raise ValueError(f"E: shape {E.shape} is not allowed; expected (M, 3, 3)")
    C = _cofactor(E)
    n2 = np.einsum("mij,mij->m", E, E)
    ab = np.sqrt(np.einsum("mij,mij->m", C, C))
    bad = ~(ab > 1e-13 * n2)
    ab = np.where(bad, 1.0, ab)
    s = np.sqrt(n2 + 2.0 * ab)
    k1 = ((s * s - ab) / (ab * s))[:, None, None]
    k2 = (1.0 / (ab * s))[:, None, None]
    Eh = k1 * E - k2 * (E @ np.swapaxes(E, -1, -2) @ E)
    C = _cofactor(Eh)
    cn = np.einsum("mij,mij->mj", C, C)
    j = np.argmax(cn, axis=1)
    t = np.take_along_axis(C, j[:, None, None], axis=2)[..., 0]
    cj = np.take_along_axis(cn, j[:, None], axis=1)
    t = t / np.sqrt(np.where(cj > 0, cj, 1.0))
    tx = np.zeros_like(E)
    tx[:, 0, 1], tx[:, 0, 2], tx[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    tx[:, 1, 0], tx[:, 2, 0], tx[:, 2, 1] = t[:, 2], -t[:, 1], t[:, 0]
    X = tx @ Eh
    Ra, Rb = C - X, C + X
    tra = np.trace(Ra, axis1=1, axis2=2)
    trb = np.trace(Rb, axis1=1, axis2=2)
    R = np.where((tra >= trb)[:, None, None], Ra, Rb)
    R[bad] = np.nan
    ang = np.degrees(np.arccos(np.clip(0.5 * (np.stack([tra, trb], 1) - 1.0), -1.0, 1.0)))
    ang[bad] = np.nan
    return R, ang
