"""The one result type every rotation solver returns, and input validation shared by them."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = ["RotationResult", "failure", "success", "success_owned", "validate_inputs"]

_NAN33 = np.full((3, 3), np.nan)
_NAN33.setflags(write=False)


@dataclass(frozen=True, kw_only=True)
class RotationResult:
    """Outcome of one relative-rotation estimate.

    Attributes
    ----------
    ok : bool
        True when ``R_cam2_from_cam1`` holds an estimate.
    reason : str
        Empty when ok; otherwise why no estimate was made (too few points, degenerate input, ...).
    solver : str
        Registry name of the solver.
    R_cam2_from_cam1 : (3, 3) ndarray
        ``x_cam2 = R x_cam1 + t`` (OpenCV camera frames). All NaN when ``ok`` is False: check ``ok``.
    n_inliers : int
        Correspondences the estimate is based on (all of them for non-robust solvers, 0 on failure).
    diagnostics : Mapping[str, Any]
        Solver-specific read-only extras (iterations, mixing weight, candidate angles, ...).
    """

    ok: bool
    reason: str
    solver: str
    R_cam2_from_cam1: np.ndarray
    n_inliers: int = 0
    diagnostics: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        R = np.array(self.R_cam2_from_cam1, dtype=np.float64)
        R.setflags(write=False)
        object.__setattr__(self, "R_cam2_from_cam1", R)
        object.__setattr__(self, "diagnostics", MappingProxyType(dict(self.diagnostics)))


def failure(solver: str, reason: str, **diagnostics) -> RotationResult:
    return RotationResult(ok=False, reason=reason, solver=solver, R_cam2_from_cam1=_NAN33,
                          n_inliers=0, diagnostics=diagnostics)


def success(solver: str, R, n_inliers: int, **diagnostics) -> RotationResult:
    if not np.all(np.isfinite(R)):
        return failure(solver, "numerical failure: non-finite rotation", **diagnostics)
    return RotationResult(ok=True, reason="", solver=solver, R_cam2_from_cam1=R, n_inliers=int(n_inliers),
                          diagnostics=diagnostics)


def success_owned(solver: str, R: np.ndarray, n_inliers: int, diagnostics: dict) -> RotationResult:
    """:func:`success` for a fresh finite (3, 3) float64 ``R`` that nobody else holds: no copy, no checks.

    The solvers' hot path (a few microseconds less per call than the dataclass constructor); their
    closed-form E -> R returns None instead of a non-finite R, so finiteness is the caller's guarantee.
    """
    R.setflags(write=False)
    r = object.__new__(RotationResult)
    for k, v in (("ok", True), ("reason", ""), ("solver", solver), ("R_cam2_from_cam1", R),
                 ("n_inliers", int(n_inliers)), ("diagnostics", MappingProxyType(diagnostics))):
        object.__setattr__(r, k, v)
    return r


def validate_inputs(uv1, uv2, K):
    """Check and convert the common solver inputs.

    Parameters
    ----------
    uv1, uv2 : (N, 2) array_like
        Matched pixels in frame 1 and frame 2 (row i of each is the same scene point).
    K : (3, 3) array_like
        Intrinsics, upper triangular with ``K[2, 2] == 1`` and positive focal lengths.

    Returns
    -------
    uv1, uv2 : (N, 2) float64 ndarray
    K : (3, 3) float64 ndarray

    Raises
    ------
    ValueError
        Naming the argument, the offending value or shape, and what is allowed.
    """
    a = np.asarray(uv1, dtype=np.float64)
    b = np.asarray(uv2, dtype=np.float64)
    for name, x in (("uv1", a), ("uv2", b)):
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"{name}: shape {x.shape} is not allowed; expected (N, 2) pixels")
    if a.shape != b.shape:
        raise ValueError(f"uv2: shape {b.shape} does not match uv1 {a.shape}; expected the same (N, 2)")
    # one BLAS dot product for both arrays instead of (N, 2) boolean arrays: a NaN or an infinity in either
    # makes it non-finite (inf * 0 is NaN); only then (or on overflow) are the arrays checked one by one
    if not math.isfinite(float(np.dot(a.ravel(), b.ravel()))):
        for name, x in (("uv1", a), ("uv2", b)):
            if not np.isfinite(x).all():
                raise ValueError(f"{name}: contains non-finite values; expected finite pixels")
    Km = np.asarray(K, dtype=np.float64)
    if Km.shape != (3, 3):
        raise ValueError(f"K: shape {Km.shape} is not allowed; expected a finite (3, 3) matrix")
    (fx, _s, cx), (k10, fy, cy), (k20, k21, k22) = Km.tolist()
    if not (k22 == 1.0 and k10 == 0.0 and k20 == 0.0 and k21 == 0.0 and fx > 0 and fy > 0
            and math.isfinite(fx + _s + cx + fy + cy)):
        raise ValueError(f"K: {Km.tolist()} is not allowed; expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
                         "with finite fx, fy > 0")
    return a, b, Km
