"""Compiled inner loops of the rotation solvers (numba, ``cache=True``).

Each kernel replaces a chain of small NumPy calls whose per-call overhead, not arithmetic, dominated at
N = 350 points (issue 15): the 8-point design matrix with its normalisation and finiteness check in one
pass, the closed-form E -> R, MLESAC/MSAC scoring of many hypotheses (Sampson error, mixing weight by
Newton's method and the score fused per hypothesis: no (H, N) temporaries), and the whole Sampson
Levenberg-Marquardt refinement (Jacobian and 5 x 5 normal equations accumulated point by point, a
closed-form Cholesky solve, Rodrigues). Around them, whole stages in one call each, because at this size
the Python between ten small compiled calls cost as much as their arithmetic: the refinement of a robust
model with its 8-point second start and inlier re-selection (:func:`refine_pose`), everything of the
default five point after ``cv2.findEssentialMat`` (:func:`five_point_post`), and MLESAC's normalisation,
sampling and linear refits (:func:`hartley_pair`, :func:`sample_hypotheses`, :func:`robust_refit`). The
NumPy / step-by-step implementations they replace stay in :mod:`.robust` and :mod:`.refine` as references
(the tests compare both).

The first call in a fresh checkout compiles (a few seconds per kernel, one to two minutes for all of them
on a loaded 2-core machine); later processes load the compiled code from ``__pycache__``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "design8",
    "eight_point_start",
    "essential_rotation",
    "fit8_pixels",
    "five_point_post",
    "hartley_pair",
    "householder_r9",
    "lm_sampson",
    "refine_pose",
    "robust_refit",
    "robust_scores",
    "sample_hypotheses",
    "sampson_abs",
    "sampson_sq",
]

_SQRT2 = math.sqrt(2.0)
_CHI2_1DOF_95 = 3.841458820694124
# Reassociation lets LLVM vectorise the per-point sums (their order changes in the last bits only); no
# finite-math assumption, so the guards against 0 and non-finite values stay.
_FAST = {"reassoc", "contract", "nsz", "arcp"}


@nb.njit(cache=True, nogil=True)
def design8(uv1, uv2, normalise):
    """Isotropically normalised 8-point system, transposed: ``At`` (9, N), so ``At.T`` is Fortran (N, 9).

    Rows of ``A``: ``[u x, u y, u, v x, v y, v, x, y, 1]`` with (x, y) in image 1 and (u, v) in image 2.
    ``normalise`` False gives the plain products (already normalised camera coordinates).

    Returns
    -------
    At : (9, N) ndarray
    norms : (6,) ndarray
        ``s1, c1x, c1y, s2, c2x, c2y`` (``p = s (uv - c)``).
    finite : bool
        False when any input coordinate is not finite.
    """
    n = uv1.shape[0]
    sx1 = sy1 = sx2 = sy2 = 0.0
    q1 = q2 = 0.0
    for i in range(n):
        a, b, c, d = uv1[i, 0], uv1[i, 1], uv2[i, 0], uv2[i, 1]
        sx1 += a
        sy1 += b
        sx2 += c
        sy2 += d
        q1 += a * a + b * b
        q2 += c * c + d * d
    norms = np.empty(6)
    At = np.empty((9, n))
    finite = math.isfinite(sx1 + sy1 + sx2 + sy2 + q1 + q2)
    if normalise and n > 0:
        inv = 1.0 / n
        c1x, c1y, c2x, c2y = sx1 * inv, sy1 * inv, sx2 * inv, sy2 * inv
        v1 = q1 * inv - c1x * c1x - c1y * c1y
        v2 = q2 * inv - c2x * c2x - c2y * c2y
        s1 = _SQRT2 / math.sqrt(v1) if v1 > 0 else 1.0
        s2 = _SQRT2 / math.sqrt(v2) if v2 > 0 else 1.0
    else:
        c1x = c1y = c2x = c2y = 0.0
        s1 = s2 = 1.0
    norms[0], norms[1], norms[2], norms[3], norms[4], norms[5] = s1, c1x, c1y, s2, c2x, c2y
    for i in range(n):
        x = s1 * (uv1[i, 0] - c1x)
        y = s1 * (uv1[i, 1] - c1y)
        u = s2 * (uv2[i, 0] - c2x)
        v = s2 * (uv2[i, 1] - c2y)
        At[0, i] = u * x
        At[1, i] = u * y
        At[2, i] = u
        At[3, i] = v * x
        At[4, i] = v * y
        At[5, i] = v
        At[6, i] = x
        At[7, i] = y
        At[8, i] = 1.0
    return At, norms, finite


@nb.njit(cache=True, nogil=True)
def _acos_deg(x):
    return math.degrees(math.acos(min(1.0, max(-1.0, x))))


@nb.njit(cache=True, nogil=True)
def essential_rotation(E):
    """Closed-form rotation of a rank-2 ``E`` closest to identity (:func:`.linear.rotation_from_essential`).

    Returns
    -------
    R : (3, 3) ndarray
    angles : (2,) ndarray
        Angles of both candidates, degrees.
    status : int
        0 ok; 1 rank < 2 (no rotation); 2 full rank (the caller falls back to the SVD).
    """
    a, b, c = E[0, 0], E[0, 1], E[0, 2]
    d, e, f = E[1, 0], E[1, 1], E[1, 2]
    g, h, i = E[2, 0], E[2, 1], E[2, 2]
    R = np.empty((3, 3))
    ang = np.full(2, np.nan)
    C0, C1, C2 = e * i - f * h, f * g - d * i, d * h - e * g
    C3, C4, C5 = h * c - i * b, i * a - g * c, g * b - h * a
    C6, C7, C8 = b * f - c * e, c * d - a * f, a * e - b * d
    n2 = a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i
    ab = math.sqrt(C0 * C0 + C1 * C1 + C2 * C2 + C3 * C3 + C4 * C4 + C5 * C5 + C6 * C6 + C7 * C7 + C8 * C8)
    if not ab > 1e-13 * n2:
        return R, ang, 1
    det = a * C0 + b * C1 + c * C2
    if abs(det) > 1e-9 * ab * math.sqrt(n2):
        return R, ang, 2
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
    C0, C1, C2 = e * i - f * h, f * g - d * i, d * h - e * g
    C3, C4, C5 = h * c - i * b, i * a - g * c, g * b - h * a
    C6, C7, C8 = b * f - c * e, c * d - a * f, a * e - b * d
    m0 = C0 * C0 + C3 * C3 + C6 * C6
    m1 = C1 * C1 + C4 * C4 + C7 * C7
    m2 = C2 * C2 + C5 * C5 + C8 * C8
    if m0 >= m1 and m0 >= m2:
        inv = 1.0 / math.sqrt(m0)
        tx, ty, tz = C0 * inv, C3 * inv, C6 * inv
    elif m1 >= m2:
        inv = 1.0 / math.sqrt(m1)
        tx, ty, tz = C1 * inv, C4 * inv, C7 * inv
    else:
        inv = 1.0 / math.sqrt(m2)
        tx, ty, tz = C2 * inv, C5 * inv, C8 * inv
    X0, X1, X2 = ty * g - tz * d, ty * h - tz * e, ty * i - tz * f
    X3, X4, X5 = tz * a - tx * g, tz * b - tx * h, tz * c - tx * i
    X6, X7, X8 = tx * d - ty * a, tx * e - ty * b, tx * f - ty * c
    tr1 = C0 + C4 + C8 - X0 - X4 - X8
    tr2 = C0 + C4 + C8 + X0 + X4 + X8
    sg = -1.0 if tr1 >= tr2 else 1.0
    R[0, 0], R[0, 1], R[0, 2] = C0 + sg * X0, C1 + sg * X1, C2 + sg * X2
    R[1, 0], R[1, 1], R[1, 2] = C3 + sg * X3, C4 + sg * X4, C5 + sg * X5
    R[2, 0], R[2, 1], R[2, 2] = C6 + sg * X6, C7 + sg * X7, C8 + sg * X8
    ang[0] = _acos_deg(0.5 * (tr1 - 1.0))
    ang[1] = _acos_deg(0.5 * (tr2 - 1.0))
    return R, ang, 0


# --------------------------------------------------------------------------------------------------
# Robust scoring
# --------------------------------------------------------------------------------------------------

@nb.njit(cache=True, nogil=True, inline="always", fastmath=_FAST)
def _sampson_sq_px(F, k, x, y, u, v):
    """Squared Sampson distance of pixel pair (x, y) -> (u, v) to F[k] (3, 3)."""
    l0 = F[k, 0, 0] * x + F[k, 0, 1] * y + F[k, 0, 2]
    l1 = F[k, 1, 0] * x + F[k, 1, 1] * y + F[k, 1, 2]
    l2 = F[k, 2, 0] * x + F[k, 2, 1] * y + F[k, 2, 2]
    m0 = F[k, 0, 0] * u + F[k, 1, 0] * v + F[k, 2, 0]
    m1 = F[k, 0, 1] * u + F[k, 1, 1] * v + F[k, 2, 1]
    num = u * l0 + v * l1 + l2
    den = l0 * l0 + l1 * l1 + m0 * m0 + m1 * m1
    return num * num / max(den, 1e-300)


@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def sampson_sq(F, uv1, uv2):
    """Squared Sampson distances (H, N), px^2, of pixels (N, 2) to pixel-coordinate F (H, 3, 3)."""
    H, n = F.shape[0], uv1.shape[0]
    out = np.empty((H, n))
    for k in range(H):
        for i in range(n):
            out[k, i] = _sampson_sq_px(F, k, uv1[i, 0], uv1[i, 1], uv2[i, 0], uv2[i, 1])
    return out


@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def robust_scores(F, uv1, uv2, sigma_px, v_px, mlesac, iterations, tol):
    """MLESAC negative log-likelihood (or MSAC truncated cost) and mixing weight of each hypothesis.

    The same quantities as :func:`.robust.mixture_nll` / the MSAC sum over
    :func:`.robust.sampson_sq_px`, fused per hypothesis: Sampson errors into one (N,) scratch row, the
    inlier/outlier density ratio, safeguarded Newton steps on the concave log-likelihood in gamma (each
    hypothesis stops at its own convergence), the score. The log-likelihood sums logarithms of products
    of 16 factors (each factor lies in [1e-12, v / sigma]: no over- or underflow), a sixteenth of the
    logarithms; exponentials that would underflow to 0 are skipped.

    Returns
    -------
    score : (H,) ndarray
    gamma : (H,) ndarray
    """
    H, n = F.shape[0], uv1.shape[0]
    score = np.empty(H)
    gamma_out = np.empty(H)
    hh = np.empty(n)
    t2 = _CHI2_1DOF_95 * sigma_px * sigma_px
    a = -0.5 / (sigma_px * sigma_px)
    cst = v_px / (math.sqrt(2.0 * math.pi) * sigma_px)
    e2_max = 745.0 / -a  # beyond, exp(a e2) underflows to 0
    nlogv = n * math.log(v_px)
    for k in range(H):
        cnt = 0
        trunc = 0.0
        for i in range(n):
            e2 = _sampson_sq_px(F, k, uv1[i, 0], uv1[i, 1], uv2[i, 0], uv2[i, 1])
            if e2 < t2:
                cnt += 1
                trunc += e2
            else:
                trunc += t2
            if mlesac:
                hh[i] = math.exp(e2 * a) * cst - 1.0 if e2 < e2_max else -1.0
        if not mlesac:
            score[k] = trunc
            gamma_out[k] = cnt / n
            continue
        gamma = min(max(cnt / n, 0.05), 0.95)
        for _ in range(iterations):
            s1 = 0.0
            s2 = 0.0
            for i in range(n):
                q = hh[i] / (1.0 + gamma * hh[i])
                s1 += q
                s2 += q * q
            new = min(max(gamma + s1 / max(s2, 1e-300), 1e-12), 1.0 - 1e-12)
            done = abs(new - gamma) < tol
            gamma = new
            if done:
                break
        ll = 0.0
        i = 0
        while i < n:
            prod = 1.0
            for j in range(i, min(i + 16, n)):
                prod *= 1.0 + gamma * hh[j]
            ll += math.log(prod)
            i += 16
        score[k] = nlogv - ll
        gamma_out[k] = gamma
    return score, gamma_out


@nb.njit(cache=True, nogil=True)
def _det3(M):
    return (M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
            + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]))


@nb.njit(cache=True, nogil=True)
def seven_point(p, q, idx):
    """Seven-point fundamental matrices (:func:`.robust.seven_point_batch`) of samples ``idx`` (M, 7).

    Null space of each 7 x 9 system from the last two columns of the complete Householder Q of its
    transpose; the cubic det(F2 + a (F1 - F2)) = 0 from four determinants and its real roots from the
    companion matrix's eigenvalues, as the NumPy reference.

    Returns
    -------
    F : (M, 3, 3, 3) ndarray
        Up to three solutions per sample, Frobenius norm 1, ``q^T F p = 0``.
    valid : (M, 3) bool ndarray
    """
    M = idx.shape[0]
    F = np.zeros((M, 3, 3, 3))
    valid = np.zeros((M, 3), dtype=np.bool_)
    At = np.empty((9, 7))
    Q = np.empty((9, 9))
    v = np.empty(9)
    F1 = np.empty((3, 3))
    F2 = np.empty((3, 3))
    T = np.empty((3, 3))
    roots = np.empty(3)
    dets = np.empty(4)
    comp = np.zeros((3, 3), dtype=np.complex128)  # numba's eigvals keeps the input's (complex) domain
    comp[1, 0] = 1.0
    comp[2, 1] = 1.0
    a_s = (0.0, 1.0, -1.0, 2.0)
    for s in range(M):
        for c in range(7):
            j = idx[s, c]
            x, y, u, w = p[j, 0], p[j, 1], q[j, 0], q[j, 1]
            At[0, c], At[1, c], At[2, c] = u * x, u * y, u
            At[3, c], At[4, c], At[5, c] = w * x, w * y, w
            At[6, c], At[7, c], At[8, c] = x, y, 1.0
        Q[:, :] = 0.0
        for i in range(9):
            Q[i, i] = 1.0
        for k in range(7):
            nrm = 0.0
            for i in range(k, 9):
                nrm += At[i, k] * At[i, k]
            nrm = math.sqrt(nrm)
            if nrm == 0.0:
                continue
            alpha = -nrm if At[k, k] >= 0 else nrm
            for i in range(9):
                v[i] = 0.0
            for i in range(k, 9):
                v[i] = At[i, k]
            v[k] -= alpha
            vn = 0.0
            for i in range(k, 9):
                vn += v[i] * v[i]
            if vn == 0.0:
                continue
            beta = 2.0 / vn
            for c in range(k, 7):  # At <- H At
                d = 0.0
                for i in range(k, 9):
                    d += v[i] * At[i, c]
                d *= beta
                for i in range(k, 9):
                    At[i, c] -= d * v[i]
            for r in range(9):  # Q <- Q H
                d = 0.0
                for i in range(k, 9):
                    d += Q[r, i] * v[i]
                d *= beta
                for i in range(k, 9):
                    Q[r, i] -= d * v[i]
        for i in range(3):
            for j in range(3):
                F1[i, j] = Q[3 * i + j, 8]
                F2[i, j] = Q[3 * i + j, 7]
        for m in range(4):
            for i in range(3):
                for j in range(3):
                    T[i, j] = F2[i, j] + a_s[m] * (F1[i, j] - F2[i, j])
            dets[m] = _det3(T)
        # cubic coefficients from the values at a = 0, 1, -1, 2 (Lagrange / inverse Vandermonde)
        c0 = dets[0]
        c2 = 0.5 * (dets[1] + dets[2]) - dets[0]
        c3 = (dets[3] - 2.0 * dets[1] + dets[0] - 2.0 * c2) / 6.0
        c1 = dets[1] - dets[0] - c2 - c3
        cmax = max(max(abs(c0), abs(c1)), max(abs(c2), abs(c3)))
        if not abs(c3) > 1e-12 * cmax:
            continue
        # real roots as the reference finds them: eigenvalues of the companion matrix (LAPACK, balanced),
        # |imag| <= 1e-8 max(1, |real|). Closed forms (Cardano, trigonometric) lose roots here when the
        # coefficients span many orders of magnitude, which these cubics do.
        comp[0, 0], comp[0, 1], comp[0, 2] = -c2 / c3, -c1 / c3, -c0 / c3
        ev = np.linalg.eigvals(comp)
        m = 0
        for r in range(3):
            if abs(ev[r].imag) <= 1e-8 * max(1.0, abs(ev[r].real)):
                roots[m] = ev[r].real
                m += 1
        for r in range(m):
            a = roots[r]
            nrm = 0.0
            for i in range(3):
                for j in range(3):
                    val = F2[i, j] + a * (F1[i, j] - F2[i, j])
                    F[s, r, i, j] = val
                    nrm += val * val
            nrm = 1.0 / max(math.sqrt(nrm), 1e-300)
            for i in range(3):
                for j in range(3):
                    F[s, r, i, j] *= nrm
            valid[s, r] = True
    return F, valid


# --------------------------------------------------------------------------------------------------
# Sampson Levenberg-Marquardt on (R, t)
# --------------------------------------------------------------------------------------------------

@nb.njit(cache=True, nogil=True)
def _tangent(t):
    tx, ty, tz = t[0], t[1], t[2]
    if abs(tx) < 0.9:
        p0, p1, p2 = 0.0, tz, -ty
    else:
        p0, p1, p2 = -tz, 0.0, tx
    nn = 1.0 / math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    B = np.empty((2, 3))
    B[0, 0], B[0, 1], B[0, 2] = p0 * nn, p1 * nn, p2 * nn
    B[1, 0] = ty * B[0, 2] - tz * B[0, 1]
    B[1, 1] = tz * B[0, 0] - tx * B[0, 2]
    B[1, 2] = tx * B[0, 1] - ty * B[0, 0]
    return B


@nb.njit(cache=True, nogil=True)
def _skew_times(w, R, out):
    """out = [w]_x R."""
    for j in range(3):
        out[0, j] = -w[2] * R[1, j] + w[1] * R[2, j]
        out[1, j] = w[2] * R[0, j] - w[0] * R[2, j]
        out[2, j] = -w[1] * R[0, j] + w[0] * R[1, j]


@nb.njit(cache=True, nogil=True, inline="always", fastmath=_FAST)
def _sampson_terms(E, x1, x2, i):
    """Point i's epipolar residual x2^T E x1 and its Sampson denominator (floored at 1e-300)."""
    a1, b1, c1 = x1[0, i], x1[1, i], x1[2, i]
    a2, b2, c2 = x2[0, i], x2[1, i], x2[2, i]
    l0 = E[0, 0] * a1 + E[0, 1] * b1 + E[0, 2] * c1
    l1 = E[1, 0] * a1 + E[1, 1] * b1 + E[1, 2] * c1
    l2 = E[2, 0] * a1 + E[2, 1] * b1 + E[2, 2] * c1
    m0 = E[0, 0] * a2 + E[1, 0] * b2 + E[2, 0] * c2
    m1 = E[0, 1] * a2 + E[1, 1] * b2 + E[2, 1] * c2
    num = a2 * l0 + b2 * l1 + c2 * l2
    return num, max(l0 * l0 + l1 * l1 + m0 * m0 + m1 * m1, 1e-300)


@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def _cost(E, x1, x2):
    n = x1.shape[1]
    c = 0.0
    for i in range(n):
        num, den = _sampson_terms(E, x1, x2, i)
        c += num * num / den
    return c


@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def _normal_equations(R, t, B, x1, x2, A, g):
    """A = J J^T (5, 5) and g = -J r (5,) of the Sampson residuals, accumulated point by point; the cost.

    With ``y = R x1``: ``E x1 = t x y``, ``dE/dw_k x1 = (t . y) e_k - t_k y``, ``dE/db_j x1 = b_j x y``; the
    transposed products need only their first two components, ``(M^T x2)_c = x2 . (a x R[:, c])`` for
    ``M = [a]_x R``, from vectors fixed for the whole pass.
    """
    n = x1.shape[1]
    tx, ty, tz = t[0], t[1], t[2]
    # per-pass constants: P_c = t x R[:, c], Q_jc = b_j x R[:, c], rt = R^T t
    P = np.empty((2, 3))
    Q = np.empty((2, 2, 3))
    for c in range(2):
        r0, r1, r2 = R[0, c], R[1, c], R[2, c]
        P[c, 0], P[c, 1], P[c, 2] = ty * r2 - tz * r1, tz * r0 - tx * r2, tx * r1 - ty * r0
        for j in range(2):
            bx, by, bz = B[j, 0], B[j, 1], B[j, 2]
            Q[j, c, 0], Q[j, c, 1], Q[j, c, 2] = by * r2 - bz * r1, bz * r0 - bx * r2, bx * r1 - by * r0
    rt0 = R[0, 0] * tx + R[1, 0] * ty + R[2, 0] * tz
    rt1 = R[0, 1] * tx + R[1, 1] * ty + R[2, 1] * tz
    b10, b11, b12 = B[0, 0], B[0, 1], B[0, 2]
    b20, b21, b22 = B[1, 0], B[1, 1], B[1, 2]
    a00 = a01 = a02 = a03 = a04 = a11 = a12 = a13 = a14 = a22 = a23 = a24 = a33 = a34 = a44 = 0.0
    g0 = g1 = g2 = g3 = g4 = 0.0
    cost = 0.0
    for i in range(n):
        u1, v1, w1 = x1[0, i], x1[1, i], x1[2, i]
        u2, v2, w2 = x2[0, i], x2[1, i], x2[2, i]
        y0 = R[0, 0] * u1 + R[0, 1] * v1 + R[0, 2] * w1
        y1 = R[1, 0] * u1 + R[1, 1] * v1 + R[1, 2] * w1
        y2 = R[2, 0] * u1 + R[2, 1] * v1 + R[2, 2] * w1
        # E x1 = t x y, (E^T x2)_c = x2 . P_c
        l0, l1, l2 = ty * y2 - tz * y1, tz * y0 - tx * y2, tx * y1 - ty * y0
        m0 = u2 * P[0, 0] + v2 * P[0, 1] + w2 * P[0, 2]
        m1 = u2 * P[1, 0] + v2 * P[1, 1] + w2 * P[1, 2]
        n0 = u2 * l0 + v2 * l1 + w2 * l2
        D = max(l0 * l0 + l1 * l1 + m0 * m0 + m1 * m1, 1e-300)
        isd = 1.0 / math.sqrt(D)
        r = n0 * isd
        k = n0 / D
        cost += r * r
        ty_ = tx * y0 + ty * y1 + tz * y2
        xy = u2 * y0 + v2 * y1 + w2 * y2
        z0 = R[0, 0] * u2 + R[1, 0] * v2 + R[2, 0] * w2
        z1 = R[0, 1] * u2 + R[1, 1] * v2 + R[2, 1] * w2
        # rotation parameters: g^k = (t.y) e_k - t_k y, h^k_c = x2_k rt_c - t_k z_c
        # k = 0
        nn = ty_ * u2 - tx * xy
        dd = l0 * (ty_ - tx * y0) + l1 * (-tx * y1) + m0 * (u2 * rt0 - tx * z0) + m1 * (u2 * rt1 - tx * z1)
        j0 = (nn - dd * k) * isd
        nn = ty_ * v2 - ty * xy
        dd = l0 * (-ty * y0) + l1 * (ty_ - ty * y1) + m0 * (v2 * rt0 - ty * z0) + m1 * (v2 * rt1 - ty * z1)
        j1 = (nn - dd * k) * isd
        nn = ty_ * w2 - tz * xy
        dd = l0 * (-tz * y0) + l1 * (-tz * y1) + m0 * (w2 * rt0 - tz * z0) + m1 * (w2 * rt1 - tz * z1)
        j2 = (nn - dd * k) * isd
        # baseline parameters: g = b x y, h_c = x2 . Q_c
        q0, q1, q2 = b11 * y2 - b12 * y1, b12 * y0 - b10 * y2, b10 * y1 - b11 * y0
        nn = u2 * q0 + v2 * q1 + w2 * q2
        dd = (l0 * q0 + l1 * q1 + m0 * (u2 * Q[0, 0, 0] + v2 * Q[0, 0, 1] + w2 * Q[0, 0, 2])
              + m1 * (u2 * Q[0, 1, 0] + v2 * Q[0, 1, 1] + w2 * Q[0, 1, 2]))
        j3 = (nn - dd * k) * isd
        q0, q1, q2 = b21 * y2 - b22 * y1, b22 * y0 - b20 * y2, b20 * y1 - b21 * y0
        nn = u2 * q0 + v2 * q1 + w2 * q2
        dd = (l0 * q0 + l1 * q1 + m0 * (u2 * Q[1, 0, 0] + v2 * Q[1, 0, 1] + w2 * Q[1, 0, 2])
              + m1 * (u2 * Q[1, 1, 0] + v2 * Q[1, 1, 1] + w2 * Q[1, 1, 2]))
        j4 = (nn - dd * k) * isd
        g0 -= j0 * r
        g1 -= j1 * r
        g2 -= j2 * r
        g3 -= j3 * r
        g4 -= j4 * r
        a00 += j0 * j0
        a01 += j0 * j1
        a02 += j0 * j2
        a03 += j0 * j3
        a04 += j0 * j4
        a11 += j1 * j1
        a12 += j1 * j2
        a13 += j1 * j3
        a14 += j1 * j4
        a22 += j2 * j2
        a23 += j2 * j3
        a24 += j2 * j4
        a33 += j3 * j3
        a34 += j3 * j4
        a44 += j4 * j4
    A[0, 0], A[0, 1], A[0, 2], A[0, 3], A[0, 4] = a00, a01, a02, a03, a04
    A[1, 0], A[1, 1], A[1, 2], A[1, 3], A[1, 4] = a01, a11, a12, a13, a14
    A[2, 0], A[2, 1], A[2, 2], A[2, 3], A[2, 4] = a02, a12, a22, a23, a24
    A[3, 0], A[3, 1], A[3, 2], A[3, 3], A[3, 4] = a03, a13, a23, a33, a34
    A[4, 0], A[4, 1], A[4, 2], A[4, 3], A[4, 4] = a04, a14, a24, a34, a44
    g[0], g[1], g[2], g[3], g[4] = g0, g1, g2, g3, g4
    return cost


@nb.njit(cache=True, nogil=True)
def _cholesky_solve(A, b, x):
    """Solve the SPD 5 x 5 system A x = b in place of x; False when A is not positive definite."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    return True


@nb.njit(cache=True, nogil=True)
def _rodrigues_times(w0, w1, w2, R, out):
    """out = exp([w]_x) R."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-16:
        s = 1.0 - th2 / 6.0
        cc = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s = math.sin(th) / th
        cc = (1.0 - math.cos(th)) / th2
    M = np.empty((3, 3))
    M[0, 0] = 1.0 + cc * (w0 * w0 - th2)
    M[1, 1] = 1.0 + cc * (w1 * w1 - th2)
    M[2, 2] = 1.0 + cc * (w2 * w2 - th2)
    M[0, 1] = -s * w2 + cc * w0 * w1
    M[1, 0] = s * w2 + cc * w0 * w1
    M[0, 2] = s * w1 + cc * w0 * w2
    M[2, 0] = -s * w1 + cc * w0 * w2
    M[1, 2] = -s * w0 + cc * w1 * w2
    M[2, 1] = s * w0 + cc * w1 * w2
    for i in range(3):
        for j in range(3):
            out[i, j] = M[i, 0] * R[0, j] + M[i, 1] * R[1, j] + M[i, 2] * R[2, j]


@nb.njit(cache=True, nogil=True)
def lm_sampson(R0, t0, x1, x2, max_iterations, tol):
    """Levenberg-Marquardt on the Sampson error of ``E = [t]_x R`` (:func:`.refine.refine_rotation_sampson`).

    The same parametrisation, damping schedule and stopping rules as the NumPy reference; each iteration
    is one pass over the points for the 5 x 5 normal equations and one cost-only pass per trial step.

    Parameters
    ----------
    R0 : (3, 3) ndarray
    t0 : (3,) ndarray, any norm > 0
    x1, x2 : (3, N) ndarray
        Normalised homogeneous image points.
    max_iterations : int
    tol : float

    Returns
    -------
    R : (3, 3) ndarray
    t : (3,) ndarray, unit
    iterations : int
    cost0, cost : float
    """
    n = x1.shape[1]
    R = R0.copy()
    t = t0 / math.sqrt(t0[0] * t0[0] + t0[1] * t0[1] + t0[2] * t0[2])
    A = np.empty((5, 5))
    Ad = np.empty((5, 5))
    g = np.empty(5)
    step = np.empty(5)
    Rn = np.empty((3, 3))
    tn = np.empty(3)
    En = np.empty((3, 3))
    floor = 1e-26 * n
    B = _tangent(t)
    _skew_times(t, R, En)
    cost = _cost(En, x1, x2)
    cost0 = cost
    lam = 1e-6
    it = 0
    for it in range(1, max_iterations + 1):
        if cost <= floor:
            it -= 1
            break
        _normal_equations(R, t, B, x1, x2, A, g)
        improved = False
        done = False
        for _ in range(5):
            for p in range(5):
                for q in range(5):
                    Ad[p, q] = A[p, q]
                Ad[p, p] += lam * A[p, p]
            if not _cholesky_solve(Ad, g, step):
                lam *= 10.0
                continue
            _rodrigues_times(step[0], step[1], step[2], R, Rn)
            u0 = t[0] + step[3] * B[0, 0] + step[4] * B[1, 0]
            u1 = t[1] + step[3] * B[0, 1] + step[4] * B[1, 1]
            u2 = t[2] + step[3] * B[0, 2] + step[4] * B[1, 2]
            inv = 1.0 / math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            tn[0], tn[1], tn[2] = u0 * inv, u1 * inv, u2 * inv
            _skew_times(tn, Rn, En)
            cn = _cost(En, x1, x2)
            if cn <= cost:
                done = cost - cn <= tol * cost
                R[:, :] = Rn
                t[:] = tn
                B = _tangent(t)
                cost = cn
                lam = max(lam * 0.1, 1e-12)
                improved = True
                break
            lam *= 10.0
        if not improved or done:
            break
    return R, t, it, cost0, cost


@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def sampson_abs(R, t, x1, x2):
    """|signed Sampson distance| (N,) of normalised points (3, N) to ``E = [t]_x R``."""
    E = np.empty((3, 3))
    _skew_times(t, R, E)
    n = x1.shape[1]
    out = np.empty(n)
    for i in range(n):
        num, den = _sampson_terms(E, x1, x2, i)
        out[i] = abs(num) / math.sqrt(den)
    return out


@nb.njit(cache=True, nogil=True)
def sampson_cost_rt(R, t, x1, x2):
    """Sum of squared Sampson distances of ``E = [t]_x R`` (normalised units)."""
    E = np.empty((3, 3))
    _skew_times(t, R, E)
    return _cost(E, x1, x2)


@nb.njit(cache=True, nogil=True)
def essential_from_normalised(Fn, norms, K):
    """``E = K^T T2^T Fn T1 K`` for ``p = s (uv - c)`` normalisations ``norms`` = (s1, c1x, c1y, s2, c2x, c2y)."""
    s1, c1x, c1y, s2, c2x, c2y = norms[0], norms[1], norms[2], norms[3], norms[4], norms[5]
    fx, sk, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    M1 = np.zeros((3, 3))  # T1 K
    M1[0, 0], M1[0, 1], M1[0, 2] = s1 * fx, s1 * sk, s1 * (cx - c1x)
    M1[1, 1], M1[1, 2], M1[2, 2] = s1 * fy, s1 * (cy - c1y), 1.0
    M2 = np.zeros((3, 3))  # (T2 K)^T
    M2[0, 0], M2[1, 0], M2[2, 0] = s2 * fx, s2 * sk, s2 * (cx - c2x)
    M2[1, 1], M2[2, 1], M2[2, 2] = s2 * fy, s2 * (cy - c2y), 1.0
    T = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            T[i, j] = Fn[i, 0] * M1[0, j] + Fn[i, 1] * M1[1, j] + Fn[i, 2] * M1[2, j]
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            E[i, j] = M2[i, 0] * T[0, j] + M2[i, 1] * T[1, j] + M2[i, 2] * T[2, j]
    return E


# --------------------------------------------------------------------------------------------------
# Linear 8-point null space: Householder QR of the N x 9 system, one-sided Jacobi SVD of its R
# --------------------------------------------------------------------------------------------------

@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def _jacobi_svd(U, V):
    """One-sided (Hestenes) Jacobi on the columns of the square ``U`` in place: afterwards ``U_in V = U``
    with orthogonal columns, so the column norms of U are the singular values and V's columns the right
    singular vectors (high relative accuracy, also for the smallest singular value)."""
    n = U.shape[0]
    V[:, :] = 0.0
    for i in range(n):
        V[i, i] = 1.0
    for _sweep in range(60):
        rotated = False
        for i in range(n - 1):
            for j in range(i + 1, n):
                a = b = g = 0.0
                for k in range(n):
                    a += U[k, i] * U[k, i]
                    b += U[k, j] * U[k, j]
                    g += U[k, i] * U[k, j]
                if abs(g) <= 2.3e-16 * math.sqrt(a * b):
                    continue
                rotated = True
                z = (b - a) / (2.0 * g)
                t = math.copysign(1.0, z) / (abs(z) + math.sqrt(1.0 + z * z))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for k in range(n):
                    ui, uj = U[k, i], U[k, j]
                    U[k, i] = c * ui - s * uj
                    U[k, j] = s * ui + c * uj
                    vi, vj = V[k, i], V[k, j]
                    V[k, i] = c * vi - s * vj
                    V[k, j] = s * vi + c * vj
        if not rotated:
            break


@nb.njit(cache=True, nogil=True)
def eight_point_post(qr, nm, K):
    """Everything of the linear 8-point after LAPACK's QR of the normalised system, in one call.

    ``qr`` is ``dgeqrf``'s output for A (N, 9): its upper 9 x 9 triangle is R, which has the singular
    values and right singular vectors of A. One-sided Jacobi SVD of R (the precision of an SVD of A),
    null vector -> F in normalised coordinates, rank 2 by removing its smallest singular component,
    ``E = K^T T2^T Fn T1 K`` and the closed-form rotation.

    Returns
    -------
    E : (3, 3) ndarray
    R : (3, 3) ndarray
    angles : (2,) ndarray
    status : int
        As :func:`essential_rotation` (0 ok, 1 rank < 2, 2 full rank: use the SVD fallback).
    cond : float
        s[-2] / s[0] of A.
    """
    U = np.zeros((9, 9))
    for i in range(9):
        for j in range(i, 9):
            U[i, j] = qr[i, j]
    V = np.empty((9, 9))
    _jacobi_svd(U, V)
    sv = np.empty(9)
    for j in range(9):
        acc = 0.0
        for k in range(9):
            acc += U[k, j] * U[k, j]
        sv[j] = math.sqrt(acc)
    order = np.argsort(sv)
    cond = sv[order[1]] / sv[order[8]] if sv[order[8]] > 0 else 0.0
    Fn = rank2(V[:, order[0]].copy())
    E = essential_from_normalised(Fn, nm, K)
    R, ang, status = essential_rotation(E)
    return E, R, ang, status, cond


@nb.njit(cache=True, nogil=True)
def rank2(f):
    """Closest rank-2 matrix (Frobenius) to the 3 x 3 ``f.reshape(3, 3)``: the smallest singular
    component removed (``M V = U`` by one-sided Jacobi, ``M - U_k V_k^T``)."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = f[3 * i + j]
    U = M.copy()
    V = np.empty((3, 3))
    _jacobi_svd(U, V)
    k = 0
    best = math.inf
    for j in range(3):
        s = U[0, j] * U[0, j] + U[1, j] * U[1, j] + U[2, j] * U[2, j]
        if s < best:
            best, k = s, j
    for i in range(3):
        for j in range(3):
            M[i, j] -= U[i, k] * V[j, k]
    return M


@nb.njit(cache=True, nogil=True)
def normalised_pair(uv1, uv2, K):
    """``K^-1 [u, v, 1]`` of both images, (2, 3, N), with the closed-form inverse of the upper-triangular K."""
    n = uv1.shape[0]
    fx, sk, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    ify, ifx = 1.0 / fy, 1.0 / fx
    X = np.empty((2, 3, n))
    for i in range(n):
        y = (uv1[i, 1] - cy) * ify
        X[0, 0, i] = (uv1[i, 0] - cx - sk * y) * ifx
        X[0, 1, i] = y
        X[0, 2, i] = 1.0
        y = (uv2[i, 1] - cy) * ify
        X[1, 0, i] = (uv2[i, 0] - cx - sk * y) * ifx
        X[1, 1, i] = y
        X[1, 2, i] = 1.0
    return X


@nb.njit(cache=True, nogil=True)
def baseline(E, R):
    """Unit baseline ``t`` with ``E ~ [t]_x R`` (sign undetermined): the skew part of ``E R^T``."""
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = E[i, 0] * R[j, 0] + E[i, 1] * R[j, 1] + E[i, 2] * R[j, 2]
    t = np.empty(3)
    t[0], t[1], t[2] = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
    nn = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
    if nn > 0:
        t /= nn
    else:
        t[0], t[1], t[2] = 0.0, 0.0, 1.0
    return t


@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def reselect(R, t, x1, x2, thr, inl):
    """Inliers ``|Sampson| < thr`` of ``E = [t]_x R`` (N,), their count and whether they differ from
    ``inl`` (an empty ``inl`` stands for all points)."""
    d = sampson_abs(R, t, x1, x2)
    n = d.shape[0]
    new = np.empty(n, dtype=np.bool_)
    count = 0
    changed = False
    for i in range(n):
        b = d[i] < thr
        new[i] = b
        count += b
        if (inl[i] if inl.shape[0] else True) != b:
            changed = True
    return new, count, changed


# --------------------------------------------------------------------------------------------------
# The whole refinement of a robust model in one call (:func:`.refine.refine_pose`)
# --------------------------------------------------------------------------------------------------

@nb.njit(cache=True, nogil=True, fastmath=_FAST)
def householder_r9(At):
    """R factor (9, 9) of the Householder QR of ``A = At.T`` (N, 9), N >= 9: LAPACK ``dgeqrf``'s upper
    triangle up to the signs of its rows (which an SVD of R does not see). ``At`` (9, N) is not changed.

    Rows of the copy are worked on as 1-D slices (contiguous, so the loops vectorise: about half of
    LAPACK's time through SciPy at N = 350); each reflector is stored in place of its column.
    """
    W = At.copy()
    Rf = np.zeros((9, 9))
    for j in range(9):
        wj = W[j, j:]
        s = 0.0
        for k in range(wj.shape[0]):
            s += wj[k] * wj[k]
        if s == 0.0:  # column already zero on and below the diagonal
            for c in range(j + 1, 9):
                Rf[j, c] = W[c, j]
            continue
        w0 = wj[0]
        alpha = -math.sqrt(s) if w0 >= 0.0 else math.sqrt(s)
        wj[0] = w0 - alpha
        vn2 = s - w0 * w0 + wj[0] * wj[0]
        Rf[j, j] = alpha
        for c in range(j + 1, 9):
            wc = W[c, j:]
            d = 0.0
            for k in range(wc.shape[0]):
                d += wj[k] * wc[k]
            f = 2.0 * d / vn2
            for k in range(wc.shape[0]):
                wc[k] -= f * wj[k]
            Rf[j, c] = wc[0]
    return Rf


@nb.njit(cache=True, nogil=True)
def eight_point_start(x1, x2):
    """Linear 8-point on normalised camera points x1, x2 (3, N), N >= 9, third coordinates 1 (the second
    start of :func:`.refine.refine_two_starts`; not Hartley-centred).

    Returns
    -------
    E, R : (3, 3) ndarray
    status : int
        As :func:`essential_rotation`.
    cond : float
        s[-2] / s[0] of the system.
    """
    n = x1.shape[1]
    At = np.empty((9, n))
    for i in range(n):
        x, y, u, v = x1[0, i], x1[1, i], x2[0, i], x2[1, i]
        At[0, i], At[1, i], At[2, i] = u * x, u * y, u
        At[3, i], At[4, i], At[5, i] = v * x, v * y, v
        At[6, i], At[7, i], At[8, i] = x, y, 1.0
    nm = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    E, R, _, status, cond = eight_point_post(householder_r9(At), nm, np.eye(3))
    return E, R, status, cond


@nb.njit(cache=True, nogil=True)
def _gather(X, inl, m):
    """Columns ``inl`` (N,) bool of X (3, N), m of them, as a contiguous (3, m) array."""
    out = np.empty((3, m))
    j = 0
    for i in range(X.shape[1]):
        if inl[i]:
            out[0, j], out[1, j], out[2, j] = X[0, i], X[1, i], X[2, i]
            j += 1
    return out


@nb.njit(cache=True, nogil=True)
def refine_pose(R0, E0, uv1, uv2, K, inl, thr, two_starts, max_iterations, tol, reselect_rounds):
    """:func:`.refine.refine_pose_reference` in one call: normalised points, the robust inliers, the
    8-point second start, Levenberg-Marquardt from one or both starts and the inlier re-selection rounds.

    Parameters
    ----------
    R0, E0 : (3, 3) ndarray
        Robust model's rotation and essential matrix.
    uv1, uv2 : (N, 2) ndarray
        Pixels.
    K : (3, 3) ndarray
    inl : (N,) bool ndarray, or empty for every point
    thr : float
        Inlier threshold on |Sampson|, normalised units.
    two_starts : bool
    max_iterations : int
    tol : float
    reselect_rounds : int

    Returns
    -------
    R : (3, 3) ndarray
    t : (3,) ndarray
    inliers : (N,) bool ndarray
    iterations : int
    cost0, cost : float
    start : int
        0 the robust model, 1 the 8-point.
    reselected : int
    status : int
        0 done; 1 the 8-point start's E was not of rank 2 (the caller runs the reference, which has
        the SVD fallback).
    """
    N = uv1.shape[0]
    X = normalised_pair(uv1, uv2, K)
    X1 = X[0]
    X2 = X[1]
    cur = inl
    if inl.shape[0] == 0:
        x1, x2 = X1, X2
    else:
        m = 0
        for i in range(N):
            m += inl[i]
        x1, x2 = _gather(X1, inl, m), _gather(X2, inl, m)
    n = x1.shape[1]
    floor = 1e-26 * n
    R = R0.copy()
    t = np.zeros(3)
    R8 = R0.copy()
    t8 = np.zeros(3)
    it = 0
    cost0 = cost = c8 = math.inf
    start = 0
    have8 = False
    done = False
    if two_starts and n >= 9:
        E8, R8, st8, cond8 = eight_point_start(x1, x2)
        have8 = cond8 > 1e-12 and st8 != 1
        if have8 and st8 == 2:
            return R, t, np.ones(N, dtype=np.bool_), 0, cost0, cost, 0, 0, 1
        if have8:
            t8 = baseline(E8, R8)
            c8 = sampson_cost_rt(R8, t8, x1, x2)
            if c8 <= floor:  # an exact fit of every point: the global minimum, nothing to refine
                R, t, cost0, cost, start, done = R8, t8, c8, c8, 1, True
    if not done:
        R, t, it, cost0, cost = lm_sampson(R0, baseline(E0, R0), x1, x2, max_iterations, tol)
        if have8 and c8 < cost:
            Rb, tb, itb, _, cb = lm_sampson(R8, t8, x1, x2, max_iterations, tol)
            if cb < cost:
                R, t, cost, start = Rb, tb, cb, 1
                it += itb
    reselected = 0
    for _ in range(reselect_rounds):
        new, count, changed = reselect(R, t, X1, X2, thr, cur)
        if count < 8 or not changed:
            break
        cur = new
        R, t, more, _, cost = lm_sampson(R, t, _gather(X1, cur, count), _gather(X2, cur, count),
                                         max_iterations, tol)
        it += more
        reselected += 1
    out = cur.copy() if cur.shape[0] else np.ones(N, dtype=np.bool_)
    return R, t, out, it, cost0, cost, start, reselected, 0


@nb.njit(cache=True, nogil=True)
def five_point_post(Es, mask, uv1, uv2, K, thr, refine, max_iterations, tol, reselect_rounds):
    """Everything of the default five point after ``cv2.findEssentialMat``, in one call: the rotation
    closest to identity over OpenCV's stacked essential matrices, then :func:`refine_pose` (two starts)
    on its inliers.

    Parameters
    ----------
    Es : (3 k, 3) ndarray
        OpenCV's essential matrices, stacked.
    mask : (N, 1) uint8 ndarray, or (0, 1) when OpenCV gave none (every point an inlier)
    uv1, uv2, K, thr, max_iterations, tol, reselect_rounds
        As :func:`refine_pose`.
    refine : bool

    Returns
    -------
    R : (3, 3) ndarray
    angles : (2 k,) ndarray
        Both candidate angles of every E, degrees.
    n_inliers : int
    iterations : int
    cost0, cost : float
    start, reselected : int
        As :func:`refine_pose` (0 without refinement).
    status : int
        0 ok; 1 a non-finite E; 2 no E of rank 2; 3 an E or the 8-point start of full rank (the caller
        runs the Python path, which has the SVD fallback).
    """
    N = uv1.shape[0]
    k = Es.shape[0] // 3
    angles = np.full(2 * k, np.nan)
    best = -1
    best_tr = -math.inf
    R0 = np.zeros((3, 3))
    E0 = np.zeros((3, 3))
    for m in range(k):
        Ei = Es[3 * m:3 * m + 3].copy()
        for i in range(3):
            for j in range(3):
                if not math.isfinite(Ei[i, j]):
                    return R0, angles, 0, 0, math.nan, math.nan, 0, 0, 1
        R, ang, st = essential_rotation(Ei)
        if st == 2:
            return R0, angles, 0, 0, math.nan, math.nan, 0, 0, 3
        angles[2 * m], angles[2 * m + 1] = ang[0], ang[1]
        tr = R[0, 0] + R[1, 1] + R[2, 2]
        if st == 0 and tr > best_tr:
            best, best_tr = m, tr
            R0[:, :] = R
            E0[:, :] = Ei
    if best < 0:
        return R0, angles, 0, 0, math.nan, math.nan, 0, 0, 2
    n_in = N
    if mask.shape[0]:
        n_in = 0
        for i in range(N):
            n_in += mask[i, 0] != 0
    if not refine or n_in < 5:
        return R0, angles, n_in, 0, math.nan, math.nan, 0, 0, 0
    if n_in == N:
        inl = np.zeros(0, dtype=np.bool_)
    else:
        inl = np.empty(N, dtype=np.bool_)
        for i in range(N):
            inl[i] = mask[i, 0] != 0
    R, _t, out, it, cost0, cost, start, reselected, st = refine_pose(R0, E0, uv1, uv2, K, inl, thr, True,
                                                                  max_iterations, tol, reselect_rounds)
    if st:
        return R0, angles, 0, 0, math.nan, math.nan, 0, 0, 3
    n_in = 0
    for i in range(N):
        n_in += out[i]
    return R, angles, n_in, it, cost0, cost, start, reselected, 0


# --------------------------------------------------------------------------------------------------
# MLESAC / MSAC around the scoring (:func:`.robust.robust_fundamental`)
# --------------------------------------------------------------------------------------------------

@nb.njit(cache=True, nogil=True)
def _hartley(uv):
    n = uv.shape[0]
    cx = cy = 0.0
    for i in range(n):
        cx += uv[i, 0]
        cy += uv[i, 1]
    cx /= n
    cy /= n
    md = 0.0
    for i in range(n):
        md += math.hypot(uv[i, 0] - cx, uv[i, 1] - cy)
    md /= n
    s = math.sqrt(2.0) / md if md > 0 else 1.0
    T = np.zeros((3, 3))
    T[0, 0], T[0, 2], T[1, 1], T[1, 2], T[2, 2] = s, -s * cx, s, -s * cy, 1.0
    p = np.empty((n, 2))
    for i in range(n):
        p[i, 0] = (uv[i, 0] - cx) * s
        p[i, 1] = (uv[i, 1] - cy) * s
    return T, p


@nb.njit(cache=True, nogil=True)
def hartley_pair(uv1, uv2):
    """Hartley's isotropic normalisation of both images (:func:`.geometry.hartley_normalisation`: centroid
    to the origin, mean distance sqrt(2)) and the diagonal of the bounding box of all the points.

    Returns
    -------
    T1, T2 : (3, 3) ndarray
    p, q : (N, 2) ndarray
        Normalised coordinates.
    diagonal : float
        Pixels.
    """
    T1, p = _hartley(uv1)
    T2, q = _hartley(uv2)
    x0 = x1 = uv1[0, 0]
    y0 = y1 = uv1[0, 1]
    for i in range(uv1.shape[0]):
        x0, x1 = min(x0, uv1[i, 0], uv2[i, 0]), max(x1, uv1[i, 0], uv2[i, 0])
        y0, y1 = min(y0, uv1[i, 1], uv2[i, 1]), max(y1, uv1[i, 1], uv2[i, 1])
    return T1, T2, p, q, math.hypot(x1 - x0, y1 - y0)


@nb.njit(cache=True, nogil=True)
def sample_hypotheses(p, q, keys, T1, T2):
    """7-point samples from uniform keys and their fundamental matrices in pixels.

    Each row of ``keys`` (M, N) gives the sample of its 7 smallest keys (the set ``np.argpartition(keys,
    7, axis=1)[:, :7]`` picks, in ascending index order), solved by :func:`seven_point`, every valid
    solution mapped to pixels (``T2^T F T1``).

    Returns
    -------
    idx : (M, 7) int64 ndarray
    F : (H, 3, 3) ndarray
        The valid solutions of all samples, pixel coordinates.
    row : (H,) int64 ndarray
        Sample (row of ``idx``) of each solution.
    """
    M, n = keys.shape
    idx = np.empty((M, 7), dtype=np.int64)
    kv = np.empty(7)
    for s in range(M):
        # insertion into the 7 smallest so far (keys are distinct with probability 1)
        for c in range(7):
            kv[c] = np.inf
        for i in range(n):
            x = keys[s, i]
            if x < kv[6]:
                c = 6
                while c > 0 and kv[c - 1] > x:
                    kv[c] = kv[c - 1]
                    idx[s, c] = idx[s, c - 1]
                    c -= 1
                kv[c] = x
                idx[s, c] = i
        idx[s].sort()
    Fn, valid = seven_point(p, q, idx)
    H = 0
    for s in range(M):
        for r in range(3):
            H += valid[s, r]
    F = np.empty((H, 3, 3))
    row = np.empty(H, dtype=np.int64)
    T = np.empty((3, 3))
    h = 0
    for s in range(M):
        for r in range(3):
            if not valid[s, r]:
                continue
            for i in range(3):
                for j in range(3):
                    T[i, j] = Fn[s, r, i, 0] * T1[0, j] + Fn[s, r, i, 1] * T1[1, j] + Fn[s, r, i, 2] * T1[2, j]
            for i in range(3):
                for j in range(3):
                    F[h, i, j] = T2[0, i] * T[0, j] + T2[1, i] * T[1, j] + T2[2, i] * T[2, j]
            row[h] = s
            h += 1
    return idx, F, row


@nb.njit(cache=True, nogil=True)
def _inliers_px(F, uv1, uv2, t2):
    n = uv1.shape[0]
    inl = np.empty(n, dtype=np.bool_)
    cnt = 0
    F3 = F.reshape((1, 3, 3))
    for i in range(n):
        b = _sampson_sq_px(F3, 0, uv1[i, 0], uv1[i, 1], uv2[i, 0], uv2[i, 1]) < t2
        inl[i] = b
        cnt += b
    return inl, cnt


@nb.njit(cache=True, nogil=True)
def fit8_pixels(uv1, uv2, inl, m):
    """Hartley-normalised 8-point F in pixels on the m points ``inl`` (:func:`.linear.fit_fundamental_8point`,
    method 'qr': Householder R of the system, Jacobi SVD, rank 2), Frobenius norm 1, and its conditioning.
    NaN and 0 with fewer than 9 points."""
    if m < 9:
        return np.full((3, 3), np.nan), 0.0
    a = np.empty((m, 2))
    b = np.empty((m, 2))
    j = 0
    for i in range(uv1.shape[0]):
        if inl[i]:
            a[j, 0], a[j, 1], b[j, 0], b[j, 1] = uv1[i, 0], uv1[i, 1], uv2[i, 0], uv2[i, 1]
            j += 1
    At, nm, _ = design8(a, b, True)
    F, _R, _ang, _st, cond = eight_point_post(householder_r9(At), nm, np.eye(3))  # K = I: E is F in pixels
    nrm = 0.0
    for i in range(3):
        for k in range(3):
            nrm += F[i, k] * F[i, k]
    nrm = math.sqrt(nrm)
    if nrm > 0:
        F /= nrm
    return F, cond


@nb.njit(cache=True, nogil=True)
def robust_refit(F, uv1, uv2, t2, rounds):
    """The linear end of :func:`.robust.robust_fundamental`: inliers (squared Sampson < t2, px^2) of the
    best hypothesis, then ``rounds`` 8-point refits on the inliers with the inliers recomputed.

    Returns
    -------
    F : (3, 3) ndarray
    inliers : (N,) bool ndarray
    conditioning : float
        Of the last 8-point system on the inliers (0 when there was none).
    """
    inl, cnt = _inliers_px(F, uv1, uv2, t2)
    cond = -1.0
    for _ in range(rounds):
        if cnt < 8:
            break
        F, cond = fit8_pixels(uv1, uv2, inl, cnt)
        new, cn = _inliers_px(F, uv1, uv2, t2)
        if cn < 8:
            break
        inl, cnt = new, cn
    if cond < 0.0:
        cond = fit8_pixels(uv1, uv2, inl, cnt)[1] if cnt >= 8 else 0.0
    return F, inl, cond
