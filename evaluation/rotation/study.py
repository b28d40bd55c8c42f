"""The thesis 2 error study: every solver on the same correspondences along the own path (SPEC §8).

Grid: path (sinusoidal, zigzag) x measurement condition (exact, subpixel, rounded, rounded_noisy) x
frame step (1, 2, 5, 10, 20 samples at 100 Hz) x camera scale (CPAR) x solver. For each cell the
frame pairs ``(i, i + step)`` for ``i`` every ``pair_stride`` samples are evaluated; a pair uses the
prism points visible in both frames, measured once per pair and given to every solver.

Errors: roll/pitch/yaw of the estimated relative rotation, converted to the body frame, against the
ground truth (:func:`evaluation.rotation.geometry.euler_errors_deg`); summaries are the mean, median
and standard deviation of the absolute errors.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import pandas as pd

from vsaa.camera import MEASUREMENT_CONDITIONS, measure, preset
from vsaa.features import PrismOptions, prism_points, project_along
from vsaa.paths import CameraMount, OwnPathOptions, own_trajectory

from .geometry import body_from_cam_relative, euler_errors_deg, rotation_angle_rad
from .robust import RobustOptions
from .solvers import HomographyOptions, solve

__all__ = ["SIGMA_BY_CONDITION", "STUDY_SOLVERS", "StudyOptions", "run_grid", "summarise"]

STUDY_SOLVERS = ("five_point", "eight_point", "homography", "mlesac", "homography_decomp")
# MLESAC inlier sigma of the Sampson error per condition: sqrt(2) x the per-coordinate noise
# (0.5 px Gaussian; rounding ~ 1/sqrt(12) px), and a small floor for exact data.
SIGMA_BY_CONDITION = {"exact": 0.05, "subpixel": 0.71, "rounded": 0.41, "rounded_noisy": 0.82}
AXES = ("roll", "pitch", "yaw")
_BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True, kw_only=True)
class StudyOptions:
    """One study grid (degrees, metres, seconds at this interface).

    Attributes
    ----------
    paths : tuple of {'sinusoidal', 'zigzag'}
    conditions : tuple of measurement conditions (:data:`vsaa.camera.MEASUREMENT_CONDITIONS`)
    steps : tuple of int
        Frame steps (samples at ``rate_hz``).
    camera : str
        Camera preset; ``wvga_70`` (CPAR 0.0931 deg/px) is the booklet's Table 1 camera.
    scales : tuple of float
        Camera scale factors (CPAR = preset CPAR / scale).
    solvers : tuple of str
    duration_s : float
        Path length (the thesis: 70 s at 100 Hz).
    pair_stride : int
        Evaluate a pair every this many samples.
    altitude_m, speed_mps, amplitude_m : float
        Unknown in the booklet: own altitude above ground, speed, sinusoid amplitude.
    euler_frame : {'body', 'camera'}
        ``body``: roll is about the nose (body x). ``camera``: Euler angles of the camera-frame
        rotation, so "roll" is about the camera x axis (body y), the other reading of the booklet.
    euler_mode : {'relative', 'attitude'}
        See :func:`evaluation.rotation.geometry.euler_errors_deg`.
    sigma_px : float
        Measurement noise of the noisy conditions.
    n_points : int
    seed : int
    """

    paths: tuple = ("sinusoidal", "zigzag")
    conditions: tuple = MEASUREMENT_CONDITIONS
    steps: tuple = (1, 2, 5, 10, 20)
    camera: str = "wvga_70"
    scales: tuple = (0.5, 1.0, 2.0)
    solvers: tuple = STUDY_SOLVERS
    duration_s: float = 70.0
    pair_stride: int = 10
    altitude_m: float = 120.0
    speed_mps: float = 25.0
    amplitude_m: float = 40.0
    euler_frame: str = "body"
    euler_mode: str = "relative"
    sigma_px: float = 0.5
    n_points: int = 350
    seed: int = 0

    def __post_init__(self):
        for p in self.paths:
            if p not in ("sinusoidal", "zigzag", "straight"):
                raise ValueError(f"paths: {p!r} is not allowed; expected sinusoidal, zigzag or straight")
        for c in self.conditions:
            if c not in MEASUREMENT_CONDITIONS:
                raise ValueError(f"conditions: {c!r} is not allowed; expected one of {MEASUREMENT_CONDITIONS}")
        if not self.steps or any(int(s) < 1 for s in self.steps):
            raise ValueError(f"steps: {self.steps!r} is not allowed; expected integers >= 1")
        if self.pair_stride < 1:
            raise ValueError(f"pair_stride: {self.pair_stride!r} is not allowed; expected >= 1")
        if self.euler_frame not in ("body", "camera"):
            raise ValueError(f"euler_frame: {self.euler_frame!r} is not allowed; expected 'body' or 'camera'")
        if self.euler_mode not in ("relative", "attitude"):
            raise ValueError(f"euler_mode: {self.euler_mode!r} is not allowed; expected 'relative' or 'attitude'")
        if any(not s > 0 for s in self.scales):
            raise ValueError(f"scales: {self.scales!r} is not allowed; expected factors > 0")
        if self.duration_s * 100.0 <= max(self.steps):
            raise ValueError(f"duration_s: {self.duration_s!r} too short for step {max(self.steps)}")


def _path_options(opts: StudyOptions, kind: str) -> OwnPathOptions:
    return OwnPathOptions(kind=kind, speed_mps=opts.speed_mps, altitude_m=opts.altitude_m,
                          duration_s=opts.duration_s, amplitude_m=opts.amplitude_m, seed=opts.seed)


def _solver_options(name, condition, normal_cam1):
    if name in ("mlesac", "msac"):
        return RobustOptions(scoring=name, sigma_px=SIGMA_BY_CONDITION[condition])
    if name == "homography_decomp":
        return HomographyOptions(ground_normal_cam1=tuple(normal_cam1))
    return None


def _cell(args):
    """All pairs of one (path, scale) over every condition, step and solver -> list of row dicts."""
    opts, kind, scale = args
    own = own_trajectory(_path_options(opts, kind))
    cam = preset(opts.camera, scale)
    mount = CameraMount()
    Rbc = mount.body_from_cam.R
    pts = prism_points(PrismOptions(n_points=opts.n_points, seed=opts.seed))
    sc = project_along(pts, own, cam, mount)
    Rw = own.R_world_from_body
    K = cam.K
    cpar = round(cam.cpar_deg_per_px, 6)
    rows = []
    ci = {c: k for k, c in enumerate(MEASUREMENT_CONDITIONS)}
    for cond in opts.conditions:
        for step in opts.steps:
            for i in range(0, len(own) - step, opts.pair_stride):
                j = i + step
                vis = sc.visible[i] & sc.visible[j]
                rng = np.random.default_rng([opts.seed, ci[cond], int(step), i, round(scale * 1000)])
                uv1 = measure(sc.uv[i][vis], cond, sigma_px=opts.sigma_px, seed=rng)
                uv2 = measure(sc.uv[j][vis], cond, sigma_px=opts.sigma_px, seed=rng)
                R_true_c = sc.R_cam_from_world[j] @ sc.R_cam_from_world[i].T
                # Ground normal (NED down) in camera-1 coordinates: the INS prior for the decomposition.
                normal = sc.R_cam_from_world[i] @ np.array([0.0, 0.0, 1.0])
                for name in opts.solvers:
                    t0 = time.perf_counter()
                    res = solve(name, uv1, uv2, K, _solver_options(name, cond, normal))
                    dt = time.perf_counter() - t0
                    row = {"path": kind, "condition": cond, "step": int(step), "cpar_deg_px": cpar, "camera_scale": scale,
                               "frame1": i, "frame2": j, "solver": name, "ok": res.ok, "reason": res.reason,
                               "n_points": int(vis.sum()), "n_inliers": res.n_inliers, "seconds": dt,
                               "true_rotation_deg": float(np.degrees(rotation_angle_rad(R_true_c)))}
                    if res.ok:
                        if opts.euler_frame == "body":
                            e = euler_errors_deg(body_from_cam_relative(res.R_cam2_from_cam1, Rbc), Rw[i], Rw[j],
                                                 mode=opts.euler_mode)
                        else:  # Euler angles taken directly on the camera-frame rotations
                            Rc1, Rc2 = sc.R_cam_from_world[i].T, sc.R_cam_from_world[j].T
                            e = euler_errors_deg(res.R_cam2_from_cam1, Rc1, Rc2, mode=opts.euler_mode)
                        row.update(roll_err_deg=e[0], pitch_err_deg=e[1], yaw_err_deg=e[2])
                    else:
                        row.update(roll_err_deg=np.nan, pitch_err_deg=np.nan, yaw_err_deg=np.nan)
                    rows.append(row)
    return rows


def run_grid(opts: StudyOptions, workers: int = 1, scheduler: str | None = None) -> pd.DataFrame:
    """Evaluate the grid; one task per (path, camera scale), fanned out over ``workers`` processes.

    With ``scheduler`` (a Dask scheduler address) the tasks go to that cluster through
    :func:`vsaa.fanout.run_tasks` instead (start its workers with ``OPENBLAS_NUM_THREADS=1``).

    Returns
    -------
    pandas.DataFrame
        One row per frame pair and solver (the ``pairs.csv`` table); failed estimates have ``ok``
        False, the reason, and NaN errors.
    """
    tasks = [(opts, kind, float(s)) for kind in opts.paths for s in opts.scales]
    if scheduler is not None:
        from vsaa.fanout import FanoutOptions, run_tasks
        parts = run_tasks(_cell, tasks, FanoutOptions(scheduler=scheduler, progress=False), desc="rotation grid")
    elif workers <= 1 or len(tasks) == 1:
        parts = [_cell(t) for t in tasks]
    else:
        # Fresh interpreters with one BLAS thread each: forked workers inherit the parent's BLAS
        # thread pool, and oversubscribed small-matrix LAPACK calls ran 20x slower here.
        saved = {k: os.environ.get(k) for k in _BLAS_ENV}
        os.environ.update({k: "1" for k in _BLAS_ENV})
        try:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
                parts = list(ex.map(_cell, tasks))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    return pd.DataFrame([r for p in parts for r in p])


def summarise(pairs: pd.DataFrame) -> pd.DataFrame:
    """``summary.csv``: mean/median/std of the absolute error per cell, solver and axis.

    Columns: path, condition, step, cpar_deg_px, solver, axis, mean_deg, median_deg, std_deg, n_pairs,
    n_failed.
    """
    keys = ["path", "condition", "step", "cpar_deg_px", "solver"]
    out = []
    for k, g in pairs.groupby(keys, sort=True):
        ok = g[g["ok"]]
        for ax in AXES:
            a = ok[f"{ax}_err_deg"].abs()
            out.append(dict(zip(keys, k), axis=ax, mean_deg=a.mean(), median_deg=a.median(),
                            std_deg=a.std(ddof=0), n_pairs=len(g), n_failed=int((~g["ok"]).sum())))
    return pd.DataFrame(out)


def quick_options(**overrides) -> StudyOptions:
    """A grid small enough for the test suite (seconds): 6 s of path, three steps, one camera."""
    base = {"duration_s": 6.0, "pair_stride": 40, "steps": (1, 5, 20), "scales": (1.0,)}
    base.update(overrides)
    return StudyOptions(**base)


def replace(opts: StudyOptions, **kw) -> StudyOptions:
    return dataclasses.replace(opts, **kw)
