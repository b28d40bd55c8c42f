"""Small geometry kernels shared by the rotation solvers (thesis 2, SPEC §7.4).

All functions work in float64 and radians; pixels follow :mod:`vsaa.conventions`.
"""

from __future__ import annotations

import numpy as np

from vsaa.conventions import BODY_FROM_CAM_FORWARD, euler_zyx_from_rotation, wrap_angle_rad

__all__ = [
    "body_from_cam_relative",
    "closest_to_identity",
    "essential_rotation_candidates",
    "euler_errors_deg",
    "hartley_normalisation",
    "project_to_so3",
    "rotation_angle_rad",
    "skew",
]

# W of the SVD decomposition of an essential matrix (Hartley & Zisserman, 9.14).
_W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def hartley_normalisation(uv):
    """Hartley's isotropic normalisation: centroid to the origin, mean distance sqrt(2).

    Parameters
    ----------
    uv : (N, 2) ndarray
        Pixels.

    Returns
    -------
    T : (3, 3) ndarray
        ``x_norm = T @ [u, v, 1]``.
    xy : (N, 2) ndarray
        Normalised coordinates.
    """
    n = uv.shape[0]
    c = np.dot(np.full(n, 1.0 / n), uv)  # BLAS gemv: much cheaper than a strided axis-0 sum
    d = uv - c
    mean_dist = np.hypot(d[:, 0], d[:, 1]).sum() / n
    s = np.sqrt(2.0) / mean_dist if mean_dist > 0 else 1.0
    T = np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])
    return T, d * s


def _det3(m):
    """Determinant of a (3, 3) ndarray (cheaper than np.linalg.det for one matrix)."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def project_to_so3(M):
    """Closest rotation (Frobenius norm) to a (3, 3) matrix: ``U diag(1, 1, det(U V^T)) V^T``."""
    U, _, Vt = np.linalg.svd(M)
    if _det3(U) * _det3(Vt) < 0:
        U = U * np.array([1.0, 1.0, -1.0])
    return U @ Vt


def rotation_angle_rad(R):
    """Angle of a rotation (3, 3) or (..., 3, 3), radians in [0, pi] (numerically stable form)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R, axis1=-2, axis2=-1)
    # sin from the skew part, cos from the trace: atan2 keeps precision near 0 and near pi.
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    return np.arctan2(0.5 * np.linalg.norm(w, axis=-1), 0.5 * (tr - 1.0))


def skew(t):
    """Cross-product matrix ``[t]_x`` of a (3,) vector."""
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def essential_rotation_candidates(E):
    """The two rotations of an essential matrix ``E = [t]_x R`` (camera 2 from camera 1).

    The four classical (R, t) candidates pair these two rotations with ``+t`` and ``-t``; for the
    rotation only the two matter. They differ by a half turn about the baseline.

    Parameters
    ----------
    E : (3, 3) ndarray
        With ``x2^T E x1 = 0`` for normalised image points.

    Returns
    -------
    R : (2, 3, 3) ndarray
        ``U W V^T`` and ``U W^T V^T`` with det +1.
    t : (3,) ndarray
        Unit baseline direction (third column of U), sign undetermined.
    """
    U, _, Vt = np.linalg.svd(E)
    if _det3(U) < 0:
        U = -U
    if _det3(Vt) < 0:
        Vt = -Vt
    UW = U @ _W
    UWt = U @ _W.T
    return np.array([UW @ Vt, UWt @ Vt]), U[:, 2].copy()


def closest_to_identity(R_candidates):
    """Index of the candidate rotation with the smallest angle (the small-motion choice, SPEC §7.4).

    At 100 Hz the true inter-frame rotation is a fraction of a degree while the wrong twisted-pair
    candidate is about a half turn away, so this choice is safe wherever cheirality by triangulation
    is not (baselines of 0.25 m against 300-3000 m depths). The angle is monotone in the trace, so the
    largest trace wins.
    """
    return int(np.argmax(np.trace(np.asarray(R_candidates), axis1=-2, axis2=-1)))


def body_from_cam_relative(R_cam2_from_cam1, R_body_from_cam=BODY_FROM_CAM_FORWARD):
    """Relative body rotation ``R_body2_from_body1`` from a relative camera rotation (rigid mount).

    ``R_b2_from_b1 = R_body_from_cam @ R_cam2_from_cam1 @ R_body_from_cam^T``. Works on (..., 3, 3).
    """
    Rbc = np.asarray(R_body_from_cam, dtype=np.float64)
    return Rbc @ np.asarray(R_cam2_from_cam1, dtype=np.float64) @ Rbc.T


def euler_errors_deg(R_body2_from_body1_est, R_world_from_body1, R_world_from_body2, *, mode="relative"):
    """Roll, pitch and yaw errors (degrees, signed) of an estimated relative body rotation.

    Parameters
    ----------
    R_body2_from_body1_est : (..., 3, 3) ndarray
        Estimated relative rotation in the body frame.
    R_world_from_body1, R_world_from_body2 : (..., 3, 3) ndarray
        Ground-truth attitudes of the two frames.
    mode : {'relative', 'attitude'}
        ``relative``: ZYX Euler angles of the estimated relative rotation ``R_body1_from_body2`` minus
        those of the true one (the attitude *change*). ``attitude``: the frame-2 attitude obtained by
        chaining the true frame-1 attitude with the estimate, ``R_wb1 @ R_b1b2_est``, minus the true
        frame-2 attitude, both as ZYX Euler angles. [reconstructed: the booklet does not say which
        the EGT study used]

    Returns
    -------
    (..., 3) ndarray
        (roll, pitch, yaw) errors in degrees, wrapped to (-180, 180].
    """
    Rw1 = np.asarray(R_world_from_body1, dtype=np.float64)
    Rw2 = np.asarray(R_world_from_body2, dtype=np.float64)
    R12_est = np.swapaxes(np.asarray(R_body2_from_body1_est, dtype=np.float64), -1, -2)
    if mode == "relative":
        est = R12_est
        true = np.swapaxes(Rw1, -1, -2) @ Rw2
    elif mode == "attitude":
        est = Rw1 @ R12_est
        true = Rw2
    else:
        raise ValueError(f"mode: {mode!r} is not allowed; expected 'relative' or 'attitude'")
    e = np.stack(euler_zyx_from_rotation(est), -1)
    g = np.stack(euler_zyx_from_rotation(true), -1)
    return np.degrees(wrap_angle_rad(e - g))
