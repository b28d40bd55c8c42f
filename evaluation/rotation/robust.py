"""MLESAC (Torr & Zisserman 2000) and MSAC over 7-point fundamental-matrix samples, implemented here.

No common library ships MLESAC. Both scorers share the sampler, the minimal solver and the final
refinement, so with the same seed they see the same hypotheses and differ only in the score:

* MLESAC: negative log-likelihood of the Sampson errors ``e`` (pixels) under a mixture of Gaussian
  inliers and uniform outliers, ``p(e) = gamma N(e; 0, sigma^2) + (1 - gamma) / v``, where the mixing
  weight ``gamma`` is estimated by EM for each hypothesis;
* MSAC: truncated quadratic ``sum min(e^2, T^2)`` with ``T^2 = 3.84 sigma^2`` (chi-square, 1 dof, 95 %).

[reconstructed] The booklet does not name the MLESAC variant of the thesis; this one follows the
original paper (7-point samples, EM for gamma, fixed sigma) with an adaptive number of samples, an
8-point refit on the inliers and a final Levenberg-Marquardt refinement of (R, t) on the Sampson error
of those inliers (:mod:`.refine`; the paper refines its F non-linearly too).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from . import _kernels
from .geometry import hartley_normalisation
from .linear import fit_fundamental_8point, rotation_from_essential
from .refine import refine_pose
from .result import RotationResult, failure, success_owned, validate_inputs

__all__ = [
    "RobustFit",
    "RobustOptions",
    "mixture_nll",
    "robust_fundamental",
    "robust_fundamental_reference",
    "robust_rotation",
    "sampson_sq_px",
    "seven_point_batch",
]

_CHI2_1DOF_95 = 3.841458820694124
# Inverse of the Vandermonde matrix at a = 0, 1, -1, 2 (cubic coefficients from four samples).
_VAND_INV = np.linalg.inv(np.vander(np.array([0.0, 1.0, -1.0, 2.0]), 4, increasing=True))


@dataclass(frozen=True, kw_only=True)
class RobustOptions:
    """Options of MLESAC / MSAC.

    Attributes
    ----------
    scoring : {'mlesac', 'msac'}
    sigma_px : float
        Inlier noise standard deviation of the Sampson error, pixels.
    outlier_range_px : float or None
        Width ``v`` of the uniform outlier density; None uses the diagonal of the points' bounding box.
    confidence : float
        Stop when a clean sample has been drawn with this probability (adaptive count).
    min_samples, max_samples : int
        Bounds on the number of 7-point samples.
    batch_size : int
        Samples solved and scored together (vectorised).
    em_iterations : int
        Maximum EM iterations for gamma per hypothesis (stops earlier at ``em_tol``).
    em_tol : float
    refine_iterations : int
        8-point re-fits on the inliers of the best hypothesis (inliers recomputed each time); one is
        enough before the Sampson refinement.
    min_conditioning : float
        Reject as degenerate when the 8-point system on the inliers has s[-2]/s[0] below this.
    sampson_refine : bool
        After the linear refits, refine (R, t) of ``E = K^T F K`` on the inliers by Levenberg-Marquardt
        on the Sampson error (:mod:`.refine`). On by default: without it the rotation of the linear
        refit is several times less accurate (the bench's outlier benchmark).
    sampson_iterations : int
        Maximum Levenberg-Marquardt iterations of that refinement.
    seed : int
        Seed of the sampler: the same seed gives the same samples for both scorers.
    """

    scoring: str = "mlesac"
    sigma_px: float = 0.5
    outlier_range_px: float | None = None
    confidence: float = 0.99
    min_samples: int = 8
    max_samples: int = 500
    batch_size: int = 8
    em_iterations: int = 10
    em_tol: float = 1e-4
    refine_iterations: int = 1
    min_conditioning: float = 1e-12
    sampson_refine: bool = True
    sampson_iterations: int = 10
    seed: int = 0

    def __post_init__(self):
        if self.scoring not in ("mlesac", "msac"):
            raise ValueError(f"scoring: {self.scoring!r} is not allowed; expected 'mlesac' or 'msac'")
        if not self.sigma_px > 0:
            raise ValueError(f"sigma_px: {self.sigma_px!r} is not allowed; expected > 0")
        if self.outlier_range_px is not None and not self.outlier_range_px > 0:
            raise ValueError(f"outlier_range_px: {self.outlier_range_px!r} is not allowed; expected > 0 or None")
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence: {self.confidence!r} is not allowed; expected 0 < confidence < 1")
        if not 1 <= self.min_samples <= self.max_samples:
            raise ValueError(f"min_samples/max_samples: {self.min_samples}/{self.max_samples} not allowed; "
                             "expected 1 <= min_samples <= max_samples")
        if self.batch_size < 1 or self.em_iterations < 1 or self.refine_iterations < 0 or self.sampson_iterations < 1:
            raise ValueError("batch_size, em_iterations, sampson_iterations: expected >= 1; "
                             "refine_iterations: expected >= 0")


def seven_point_batch(p, q):
    """Seven-point fundamental matrices for a batch of samples (normalised coordinates).

    Parameters
    ----------
    p, q : (M, 7, 2) ndarray
        Sample points in image 1 and image 2.

    Returns
    -------
    F : (M, 3, 3, 3) ndarray
        Up to three solutions per sample, ``q^T F p = 0``.
    valid : (M, 3) bool ndarray
        Which solutions are real roots of the cubic.
    """
    M = p.shape[0]
    x, y = p[..., 0], p[..., 1]
    u, v = q[..., 0], q[..., 1]
    At = np.stack([u * x, u * y, u, v * x, v * y, v, x, y, np.ones_like(x)], -2)  # (M, 9, 7) = A^T
    # The last two columns of the complete Q of A^T = Q R span the null space of A (half an SVD's cost)
    Q = np.linalg.qr(At, mode="complete")[0]
    F1 = np.ascontiguousarray(Q[:, :, 8]).reshape(M, 3, 3)
    F2 = np.ascontiguousarray(Q[:, :, 7]).reshape(M, 3, 3)
    D = F1 - F2
    a_s = np.array([0.0, 1.0, -1.0, 2.0])
    dets = np.linalg.det(F2[:, None] + a_s[None, :, None, None] * D[:, None])  # (M, 4)
    c = dets @ _VAND_INV.T  # (M, 4): c0 + c1 a + c2 a^2 + c3 a^3
    # Companion matrices of the monic cubic; a degenerate leading coefficient gives no valid root.
    c3 = c[:, 3]
    ok = np.abs(c3) > 1e-12 * np.abs(c).max(axis=1)
    c3s = np.where(ok, c3, 1.0)
    comp = np.zeros((M, 3, 3))
    comp[:, 0, :] = -(c[:, [2, 1, 0]] / c3s[:, None])
    comp[:, 1, 0] = 1.0
    comp[:, 2, 1] = 1.0
    roots = np.linalg.eigvals(comp)  # (M, 3)
    real = np.abs(roots.imag) <= 1e-8 * np.maximum(1.0, np.abs(roots.real))
    valid = real & ok[:, None]
    a = roots.real
    F = F2[:, None] + a[:, :, None, None] * D[:, None]
    F = F / np.maximum(np.linalg.norm(F, axis=(-2, -1), keepdims=True), 1e-300)
    return F, valid


def sampson_sq_px(F, x1h, x2h):
    """Squared Sampson distances of homogeneous pixels to fundamental matrices.

    Parameters
    ----------
    F : (H, 3, 3) ndarray
        In pixel coordinates.
    x1h, x2h : (N, 3) ndarray
        Homogeneous pixels ``[u, v, 1]``.

    Returns
    -------
    (H, N) ndarray, px^2
    """
    Fx1 = F @ x1h.T  # (H, 3, N)
    Ftx2 = np.swapaxes(F, -1, -2) @ x2h.T
    num = (Fx1 * x2h.T).sum(axis=1) ** 2
    den = (Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2) + (Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2)
    return num / np.maximum(den, 1e-300)


def mixture_nll(e2, sigma_px, v_px, *, iterations=10, tol=1e-4):
    """MLESAC score: the maximum-likelihood mixing weight and the negative log-likelihood, per hypothesis.

    The log-likelihood ``L(gamma) = sum log(gamma g + 1 - gamma)`` (``g`` the inlier/outlier density
    ratio of each residual) is concave in gamma, so EM and Newton's method reach the same maximum;
    safeguarded Newton steps (``gamma += L' / -L''``, kept inside (0, 1)) get there in 3-4 iterations
    where EM's fixed-point steps need about 10 (they converge linearly).

    Parameters
    ----------
    e2 : (H, N) ndarray
        Squared residuals, px^2.
    sigma_px : float
        Inlier standard deviation.
    v_px : float
        Width of the uniform outlier density.
    iterations, tol : int, float
        Stopping rule (all hypotheses are iterated together).

    Returns
    -------
    nll : (H,) ndarray
    gamma : (H,) ndarray
        Estimated inlier fraction.
    """
    h = np.exp(e2 * (-0.5 / sigma_px ** 2)) * (v_px / (np.sqrt(2.0 * np.pi) * sigma_px)) - 1.0  # g - 1
    # start from the 95 % inlier fraction (close to the maximum: few iterations)
    gamma = np.clip(np.count_nonzero(e2 < _CHI2_1DOF_95 * sigma_px ** 2, axis=1)[:, None] / e2.shape[1],
                    0.05, 0.95)
    for _ in range(iterations):
        q = h / (1.0 + gamma * h)  # d log(1 + gamma h) / d gamma
        new = np.clip(gamma + q.sum(axis=1, keepdims=True) / np.maximum(np.einsum("ij,ij->i", q, q)[:, None],
                                                                        1e-300), 1e-12, 1.0 - 1e-12)
        done = np.max(np.abs(new - gamma)) < tol
        gamma = new
        if done:
            break
    nll = e2.shape[1] * np.log(v_px) - np.log1p(gamma * h).sum(axis=1)
    return nll, gamma[:, 0]


@dataclass(frozen=True)
class RobustFit:
    """Output of :func:`robust_fundamental` (pixel-coordinate F, inlier mask and counters)."""

    F: np.ndarray
    inliers: np.ndarray
    gamma: float
    score: float
    n_samples: int
    n_hypotheses: int
    best_sample: np.ndarray
    conditioning: float = 0.0


_SEED_STATES: dict = {}
_LOCAL = threading.local()


def _generator(seed):
    """``np.random.default_rng(seed)`` without its seed hashing on every call (about 50 us): the PCG64
    state of each seed is computed once and loaded into this thread's generator."""
    state = _SEED_STATES.get(seed)
    if state is None:
        state = _SEED_STATES[seed] = np.random.PCG64(seed).state
    gen = getattr(_LOCAL, "gen", None)
    if gen is None:
        gen = _LOCAL.gen = np.random.Generator(np.random.PCG64(0))
    gen.bit_generator.state = state
    return gen


def robust_fundamental(uv1, uv2, opts: RobustOptions) -> RobustFit | str:
    """Sample, score, keep the best hypothesis, refine. Returns a RobustFit or a failure reason (str).

    Per batch two compiled calls (:func:`._kernels.sample_hypotheses`: the samples' indices from uniform
    keys, the 7-point solutions in pixels; :func:`._kernels.robust_scores`), and one for the linear refits
    at the end (:func:`._kernels.robust_refit`); :func:`robust_fundamental_reference` is the same algorithm
    step by step (same random keys, so the same samples).
    """
    n = len(uv1)
    rng = _generator(opts.seed)
    T1, T2, p, q, diag_px = _kernels.hartley_pair(uv1, uv2)
    v = float(max(diag_px, 10.0 * opts.sigma_px)) if opts.outlier_range_px is None else float(opts.outlier_range_px)
    t2 = _CHI2_1DOF_95 * opts.sigma_px ** 2
    mlesac = opts.scoring == "mlesac"
    best_score, best_F, best_gamma, best_sample = math.inf, None, 0.0, None
    needed, drawn, n_hyp = opts.max_samples, 0, 0
    log_fail = math.log(1.0 - opts.confidence)
    while drawn < min(needed, opts.max_samples):
        m = min(opts.batch_size, opts.max_samples - drawn)
        idx, Fh, row = _kernels.sample_hypotheses(p, q, rng.random((m, n)), T1, T2)
        drawn += m
        if len(Fh) == 0:
            continue
        n_hyp += len(Fh)
        score, gamma = _kernels.robust_scores(Fh, uv1, uv2, opts.sigma_px, v, mlesac, opts.em_iterations,
                                              opts.em_tol)
        i = int(np.argmin(score))
        if score[i] < best_score:
            best_score, best_F, best_gamma, best_sample = float(score[i]), Fh[i], float(gamma[i]), idx[row[i]]
            # Adaptive count (the standard bound): samples until an all-inlier 7-point sample has been
            # drawn with probability `confidence`, from the inlier fraction of the best hypothesis so far.
            w7 = min(max(best_gamma, 1e-9), 1.0) ** 7
            needed = opts.min_samples if w7 >= 1.0 - 1e-15 else math.ceil(log_fail / math.log1p(-w7))
            needed = max(needed, opts.min_samples)
    if best_F is None:
        return "no valid 7-point hypothesis (degenerate configuration)"
    F, inl, cond = _kernels.robust_refit(np.ascontiguousarray(best_F), uv1, uv2, t2, opts.refine_iterations)
    return RobustFit(F=F, inliers=inl, gamma=best_gamma, score=best_score, n_samples=drawn, n_hypotheses=n_hyp,
                     best_sample=best_sample, conditioning=float(cond))


def robust_fundamental_reference(uv1, uv2, opts: RobustOptions) -> RobustFit | str:
    """:func:`robust_fundamental` composed of NumPy steps and the per-step kernels (the reference the
    fused path is tested against; the same samples, hypotheses and refits)."""
    n = len(uv1)
    rng = _generator(opts.seed)
    T1, p = hartley_normalisation(uv1)
    T2, q = hartley_normalisation(uv2)
    if opts.outlier_range_px is None:
        ext = np.ptp(np.vstack([uv1, uv2]), axis=0)
        v = float(max(np.hypot(*ext), 10.0 * opts.sigma_px))
    else:
        v = float(opts.outlier_range_px)
    s2 = opts.sigma_px ** 2
    t2 = _CHI2_1DOF_95 * s2
    mlesac = opts.scoring == "mlesac"
    best = (np.inf, None, 0.0, None)
    needed, drawn, n_hyp = opts.max_samples, 0, 0
    log_fail = math.log(1.0 - opts.confidence)
    while drawn < min(needed, opts.max_samples):
        m = min(opts.batch_size, opts.max_samples - drawn)
        # Seven distinct indices per sample: the 7 smallest of uniform keys (vectorised, seeded), in
        # ascending order as the fused path takes them (the order changes the 7-point null-space basis, and
        # with it, in near-degenerate samples, which roots of the cubic pass as real)
        idx = np.sort(np.argpartition(rng.random((m, n)), 7, axis=1)[:, :7], axis=1)
        drawn += m
        Fn, valid = _kernels.seven_point(p, q, idx)  # compiled seven_point_batch(p[idx], q[idx])
        Fh = T2.T @ Fn[valid] @ T1  # pixel-coordinate F, (H, 3, 3)
        if len(Fh) == 0:
            continue
        n_hyp += len(Fh)
        # every hypothesis of the batch scored in one compiled call (Sampson error, EM weight, score)
        score, gamma = _kernels.robust_scores(Fh, uv1, uv2, opts.sigma_px, v, mlesac, opts.em_iterations,
                                              opts.em_tol)
        i = int(np.argmin(score))
        if score[i] < best[0]:
            best = (float(score[i]), Fh[i], float(gamma[i]), idx[np.nonzero(valid)[0][i]])
            # Adaptive count (the standard bound): samples until an all-inlier 7-point sample has been
            # drawn with probability `confidence`, from the inlier fraction of the best hypothesis so far.
            w7 = min(max(best[2], 1e-9), 1.0) ** 7
            needed = opts.min_samples if w7 >= 1.0 - 1e-15 else math.ceil(log_fail / math.log1p(-w7))
            needed = max(needed, opts.min_samples)
    if best[1] is None:
        return "no valid 7-point hypothesis (degenerate configuration)"
    score, F, gamma, sample = best
    inl = _kernels.sampson_sq(F[None], uv1, uv2)[0] < t2
    cond = None
    for _ in range(opts.refine_iterations):
        if inl.sum() < 8:
            break
        F, cond = fit_fundamental_8point(uv1[inl], uv2[inl])
        inl_new = _kernels.sampson_sq(F[None], uv1, uv2)[0] < t2
        if inl_new.sum() < 8:
            break
        inl = inl_new
    if cond is None and inl.sum() >= 8:
        cond = fit_fundamental_8point(uv1[inl], uv2[inl])[1]
    return RobustFit(F=F, inliers=inl, gamma=gamma, score=score, n_samples=drawn, n_hypotheses=n_hyp,
                     best_sample=sample, conditioning=float(cond or 0.0))


def robust_rotation(uv1, uv2, K, options: RobustOptions | None = None) -> RotationResult:
    """MLESAC or MSAC fundamental matrix, ``E = K^T F K``, rotation closest to identity [reconstructed].

    Parameters
    ----------
    uv1, uv2 : (N, 2) array_like
        Matched pixels, N >= 8 (7 for a sample, 8 for the refinement).
    K : (3, 3) array_like
    options : RobustOptions or None

    Returns
    -------
    RotationResult
        Diagnostics: ``gamma`` (MLESAC mixing weight or MSAC inlier fraction of the best hypothesis),
        ``score``, ``n_samples``, ``n_hypotheses``, ``candidate_angles_deg``, ``inlier_mask`` (N,) bool.
    """
    opts = options or RobustOptions()
    if not isinstance(opts, RobustOptions):
        raise ValueError(f"options: {type(opts).__name__} is not allowed; expected RobustOptions")  # noqa: TRY004
    name = opts.scoring
    uv1, uv2, K = validate_inputs(uv1, uv2, K)
    if len(uv1) < 8:
        return failure(name, f"too few points: {len(uv1)} < 8")
    fit = robust_fundamental(uv1, uv2, opts)
    if isinstance(fit, str):
        return failure(name, fit)
    if fit.inliers.sum() < 8:
        return failure(name, f"too few inliers: {int(fit.inliers.sum())} < 8", gamma=fit.gamma)
    if not fit.conditioning > opts.min_conditioning:
        return failure(name, f"degenerate configuration: inlier 8-point conditioning {fit.conditioning:.3g}")
    E = K.T @ fit.F @ K
    R, angles = rotation_from_essential(E)
    if R is None:
        return failure(name, "degenerate configuration: essential matrix of rank < 2", gamma=fit.gamma)
    diag = {}
    inl = fit.inliers
    if opts.sampson_refine:
        R, inl, info = refine_pose(R, E, uv1, uv2, K, inl, math.sqrt(_CHI2_1DOF_95) * opts.sigma_px,
                                   max_iterations=opts.sampson_iterations)
        diag = {"refine_cost0": info["cost0"], "refine_cost": info["cost"], "refine_iterations": info["iterations"],
                "refine_reselected": info["reselected"]}
    diag.update(gamma=fit.gamma, score=fit.score, n_samples=fit.n_samples, n_hypotheses=fit.n_hypotheses,
                candidate_angles_deg=angles, inlier_mask=inl.copy())
    return success_owned(name, R, int(inl.sum()), diag)
