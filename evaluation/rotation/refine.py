"""Non-linear refinement of a relative pose on its inliers (Sampson error, Levenberg-Marquardt).

Used by the OpenCV five-point backend, whose RANSAC returns the best *minimal-sample* essential matrix
unrefined: at 100 Hz parallax that model is off by up to tenths of a degree even on exact data. The
refinement minimises the sum of squared signed Sampson distances over ``R`` (3 parameters, a left
increment ``exp([w]_x) R``) and the baseline direction ``t`` (2 parameters on the unit sphere), with a
forward-difference Jacobian. [reconstructed: the booklet does not say how its five point was wrapped]
"""

from __future__ import annotations

import numpy as np

__all__ = ["refine_rotation_sampson", "sampson_signed"]


def _rodrigues(w):
    th = np.sqrt(w @ w)
    if th < 1e-300:
        return np.eye(3)
    k = w / th
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(th) * Kx + (1.0 - np.cos(th)) * (Kx @ Kx)


def sampson_signed(E, x1, x2):
    """Signed Sampson distances (N,) of normalised homogeneous points x1, x2 (3, N) to ``E``."""
    Ex1 = E @ x1
    Etx2 = E.T @ x2
    num = (x2 * Ex1).sum(axis=0)
    den = Ex1[0] ** 2 + Ex1[1] ** 2 + Etx2[0] ** 2 + Etx2[1] ** 2
    return num / np.sqrt(np.maximum(den, 1e-300))


def _essential(R, t):
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]) @ R


def refine_rotation_sampson(R0, t0, x1, x2, *, max_iterations=10, h=1e-7):
    """Levenberg-Marquardt on the Sampson error.

    Parameters
    ----------
    R0 : (3, 3) ndarray
        Starting rotation (cam2 from cam1).
    t0 : (3,) ndarray
        Starting baseline direction (any sign, any norm > 0).
    x1, x2 : (3, N) ndarray
        Normalised homogeneous image points ``K^-1 [u, v, 1]``.
    max_iterations : int
    h : float
        Forward-difference step.

    Returns
    -------
    R : (3, 3) ndarray
    t : (3,) ndarray, unit
    info : dict
        ``iterations``, ``cost0``, ``cost`` (sum of squared Sampson distances, normalised units).
    """
    R, t = R0.copy(), t0 / np.linalg.norm(t0)
    r = sampson_signed(_essential(R, t), x1, x2)
    cost0 = cost = float(r @ r)
    lam = 1e-3
    it = 0
    for it in range(1, max_iterations + 1):
        # Tangent basis of the sphere at t.
        a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        b1 = np.cross(t, a)
        b1 /= np.linalg.norm(b1)
        b2 = np.cross(t, b1)

        def params(d, R=R, t=t, b1=b1, b2=b2):
            Rn = _rodrigues(d[:3]) @ R
            tn = t + d[3] * b1 + d[4] * b2
            return Rn, tn / np.linalg.norm(tn)

        J = np.empty((len(r), 5))
        for k in range(5):
            d = np.zeros(5)
            d[k] = h
            J[:, k] = (sampson_signed(_essential(*params(d)), x1, x2) - r) / h
        JtJ = J.T @ J
        g = J.T @ r
        improved = False
        for _ in range(8):
            A = JtJ + lam * np.diag(np.diag(JtJ) + 1e-30)
            try:
                step = -np.linalg.solve(A, g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            Rn, tn = params(step)
            rn = sampson_signed(_essential(Rn, tn), x1, x2)
            cn = float(rn @ rn)
            if cn < cost:
                R, t, r = Rn, tn, rn
                done = cost - cn <= 1e-12 * cost or np.max(np.abs(step[:3])) < 1e-15
                cost = cn
                lam = max(lam / 10, 1e-12)
                improved = True
                break
            lam *= 10
        if not improved or done or cost == 0.0:
            break
    return R, t, {"iterations": it, "cost0": cost0, "cost": cost}
