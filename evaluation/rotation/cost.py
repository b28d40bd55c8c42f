"""Analytic multiplication counts per estimate (thesis 2.4's compute-cost comparison) [reconstructed].

Counts are multiplications and divisions (square roots and exponentials counted as one each) for N
correspondences, with the textbook operation counts of the dense kernels (Golub & Van Loan): an SVD
of an m x n matrix (m >= n) costs ``4 m n^2 + 8 n^3`` when U is not needed (``4 m^2 n + 8 m n^2 +
9 n^3`` with the full U), a symmetric n x n eigen-decomposition about ``9 n^3``, a normal-equation
Gram matrix ``m n (n + 1) / 2``. Robust loops are charged per drawn sample and per hypothesis, with the
sample and hypothesis counts of the run (``diagnostics``) or a typical value.
"""

from __future__ import annotations

__all__ = ["NISTER_MINIMAL_MULTS", "multiplications", "svd_mults"]

# Nister (2004) five-point minimal solve: 5x9 null space, 10x20 constraint matrix, its Gauss-Jordan
# elimination, the degree-10 polynomial and its real roots by Sturm sequences, back-substitution of up
# to 10 roots. About 15 000 multiplications with the 5x9 SVD.
_HARTLEY = 4  # per point and image: 2 squares for the distance + 2 scalings (sqrt counted in the mean)
_SAMPSON = 26  # per point and model: F x1 (9), F^T x2 (9), x2^T F x1 (3), 4 squares, 1 division


def svd_mults(m: int, n: int, full_u: bool = False) -> int:
    """Multiplications of a Golub-Kahan-Reinsch SVD of an m x n matrix (m >= n)."""
    if m < n:
        m, n = n, m
    return 4 * m * m * n + 8 * m * n * n + 9 * n ** 3 if full_u else 4 * m * n * n + 8 * n ** 3


NISTER_MINIMAL_MULTS = svd_mults(5, 9, full_u=True) + 10 * 20 * 10 + 200 * 9 + 1000 + 1500 + 10 * 120

_SO3 = svd_mults(3, 3) + 27 + 9  # SVD, U D V^T, det
_E_TO_R = svd_mults(3, 3) + 2 * 27 + 2 * 9 + 2 * 4  # SVD of E, two candidates, dets, two angles


def _eight_point(n: int) -> int:
    return (2 * _HARTLEY * n + 4 * n + svd_mults(n, 9) + svd_mults(3, 3) + 27 + 2 * 27 + 2 * 27 + _E_TO_R)


def multiplications(solver: str, n_points: int, *, n_samples: int | None = None,
                    n_hypotheses: int | None = None, n_inliers: int | None = None,
                    em_iterations: int = 10, refine_iterations: int = 2) -> int:
    """Multiplications of one estimate.

    Parameters
    ----------
    solver : str
        A name of :data:`evaluation.rotation.SOLVER_NAMES`.
    n_points : int
        Correspondences N.
    n_samples, n_hypotheses : int or None
        Robust loops: drawn minimal samples and scored models (defaults: 100 samples for the five
        point, as pycolmap's LO-RANSAC needs at least that on clean data with its defaults scaled to
        ours; 8 samples x 2.5 hypotheses for MLESAC, its minimum).
    n_inliers : int or None
        Points of the final refit (default N).

    Returns
    -------
    int
    """
    n = int(n_points)
    m = n if n_inliers is None else int(n_inliers)
    if solver in ("homography", "homography_decomp"):
        base = (2 * _HARTLEY * n + 2 * 4 * n + 2 * n * 45 + 9 * 9 ** 3 + 2 * 27 * 2 + 54 + 9 + _SO3)
        return base + (0 if solver == "homography" else 600)  # Malis-Vargas closed form, ~600
    if solver == "eight_point":
        return _eight_point(n)
    if solver == "five_point":
        s = 100 if n_samples is None else int(n_samples)
        h = 4 * s if n_hypotheses is None else int(n_hypotheses)  # ~4 real roots per sample
        return 2 * 3 * n + s * NISTER_MINIMAL_MULTS + h * (_SAMPSON * n + 27) + 10 * _SAMPSON * n + _E_TO_R
    if solver in ("mlesac", "msac"):
        s = 8 if n_samples is None else int(n_samples)
        h = (5 * s) // 2 if n_hypotheses is None else int(n_hypotheses)
        per_sample = 7 * 4 + svd_mults(7, 9, full_u=True) + 4 * (27 + 9) + 4 * 4 + 20 + 3 * 9
        score = (_SAMPSON + (1 + 3 * em_iterations + 2) if solver == "mlesac" else _SAMPSON + 1) * n
        per_hyp = 54 + score
        refine = refine_iterations * (_eight_point(m) - _E_TO_R + _SAMPSON * n) + _SAMPSON * n
        return 2 * _HARTLEY * n + s * per_sample + h * per_hyp + refine + _E_TO_R
    raise ValueError(f"solver: {solver!r} is not known")
