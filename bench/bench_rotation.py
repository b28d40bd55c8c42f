"""Compute cost of the rotation solvers: wall time per call beside OpenCV / pycolmap / PoseLib, and the
analytic multiplication counts (thesis 2.4). Run: ``.venv/bin/python bench/bench_rotation.py``.

A typical 100 Hz pair (step 1, rounded pixels, wvga_70) with 350 correspondences: the booklet's prism
is made denser so that 350 of its points are visible in both frames. Timings are the median of
``--repeat`` calls (after a warm-up), all measured in this run on this machine; the ratios, not the
microseconds, are what carries over between machines.

Targets (issue 5): each of our solvers within 1.5x of the OpenCV core estimator (8-point ->
findFundamentalMat FM_8POINT, five point -> findEssentialMat RANSAC, homography -> findHomography
(least squares) + decomposeHomographyMat), MLESAC under 2 ms.
"""

from __future__ import annotations

import os

for _k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")  # before numpy: small LAPACK calls must not oversubscribe

import argparse
import json
import sys
import time

import cv2
import numpy as np
import pycolmap

from evaluation.rotation import rotation_angle_rad, solve
from evaluation.rotation.cost import multiplications, svd_mults
from evaluation.rotation.robust import RobustOptions
from evaluation.rotation.solvers import (
    EightPointOptions,
    FivePointOptions,
    _pycolmap_camera,
    rotation_from_essential,
)
from vsaa.camera import measure, preset
from vsaa.features import PrismOptions, prism_points, project_along
from vsaa.paths import OwnPathOptions, own_trajectory


def typical_pair(n=350, seed=0):
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=2.0))
    cam = preset("wvga_70")
    sc = project_along(prism_points(PrismOptions(n_points=1000, seed=seed)), own, cam, frames=[100, 101])
    vis = np.nonzero(sc.visible[0] & sc.visible[1])[0][:n]
    if len(vis) < n:
        raise RuntimeError(f"only {len(vis)} points visible")
    uv1 = measure(sc.uv[0][vis], "rounded")
    uv2 = measure(sc.uv[1][vis], "rounded")
    R_true = sc.R_cam_from_world[1] @ sc.R_cam_from_world[0].T
    return uv1, uv2, cam, R_true


def agreement(n_pairs=20, outlier_fraction=0.3, seed=0):
    """Median angle (in CPAR) between MLESAC and the robust F / E estimators of pycolmap and OpenCV.

    Pairs i -> i + 1 along a 3 s sinusoidal path, prism points, with ``outlier_fraction`` of the second
    frame's points replaced by uniform random pixels; conditions exact and rounded.
    """
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=3.0))
    cam = preset("wvga_70")
    K = cam.K
    sc = project_along(prism_points(), own, cam)
    rng = np.random.default_rng(seed)
    out = {}
    for cond, sigma in (("exact", 0.05), ("rounded", 0.41)):
        d = {k: [] for k in ("mlesac-truth", "mlesac_sampson-truth", "pycolmap_F-truth", "opencv_usac_F-truth", "pycolmap_E-truth",
                             "mlesac-pycolmap_F", "mlesac-opencv_usac_F", "mlesac_sampson-pycolmap_F",
                             "mlesac_sampson-opencv_usac_F", "pycolmap_F-opencv_usac_F")}
        for i in np.linspace(0, 280, n_pairs).astype(int):
            v = sc.visible[i] & sc.visible[i + 1]
            uv1 = measure(sc.uv[i][v], cond)
            uv2 = measure(sc.uv[i + 1][v], cond)
            bad = rng.random(len(uv2)) < outlier_fraction
            uv2[bad] = rng.uniform([0, 0], [cam.width_px - 1, cam.height_px - 1], (bad.sum(), 2))
            R_true = sc.R_cam_from_world[i + 1] @ sc.R_cam_from_world[i].T
            thr = 2 * sigma
            Rm = solve("mlesac", uv1, uv2, K, RobustOptions(sigma_px=sigma)).R_cam2_from_cam1
            Rs = solve("mlesac", uv1, uv2, K, RobustOptions(sigma_px=sigma, sampson_refine=True)).R_cam2_from_cam1
            o = pycolmap.estimate_fundamental_matrix(uv1, uv2, pycolmap.RANSACOptions(max_error=thr, random_seed=0))
            Rp = rotation_from_essential(K.T @ o["F"] @ K)[0]
            F, _ = cv2.findFundamentalMat(uv1, uv2, cv2.USAC_ACCURATE, thr, 0.999)
            Ro = rotation_from_essential(K.T @ F[:3] @ K)[0]
            camc = _pycolmap_camera(K, np.vstack([uv1, uv2]))
            o = pycolmap.estimate_essential_matrix(uv1, uv2, camc, camc,
                                                   pycolmap.RANSACOptions(max_error=thr, random_seed=0))
            Re = rotation_from_essential(o["E"])[0]

            def ang(A, B):
                return float(np.degrees(rotation_angle_rad(A @ B.T))) / cam.cpar_deg_per_px
            for k, (A, B) in {"mlesac-truth": (Rm, R_true), "mlesac_sampson-truth": (Rs, R_true),
                              "mlesac_sampson-pycolmap_F": (Rs, Rp), "mlesac_sampson-opencv_usac_F": (Rs, Ro),
                              "pycolmap_F-truth": (Rp, R_true),
                              "opencv_usac_F-truth": (Ro, R_true), "pycolmap_E-truth": (Re, R_true),
                              "mlesac-pycolmap_F": (Rm, Rp), "mlesac-opencv_usac_F": (Rm, Ro),
                              "pycolmap_F-opencv_usac_F": (Rp, Ro)}.items():
                d[k].append(ang(A, B))
        out[cond] = {k: float(np.median(v)) for k, v in d.items()}
    return out


def timeit(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--json", default=None, help="also write the results here")
    a = ap.parse_args(argv)
    uv1, uv2, cam, R_true = typical_pair()
    K = cam.K
    n = len(uv1)
    cv2.setNumThreads(1)
    rows = {}

    def add(name, fn, kind):
        t = timeit(fn, a.repeat if "ransac" not in name and "pycolmap" not in name else max(20, a.repeat // 5))
        rows[name] = {"seconds": t, "kind": kind}

    ours = {
        "homography": lambda: solve("homography", uv1, uv2, K),
        "homography_decomp": lambda: solve("homography_decomp", uv1, uv2, K),
        "eight_point": lambda: solve("eight_point", uv1, uv2, K),
        "eight_point (eigh normal equations)": lambda: solve("eight_point", uv1, uv2, K,
                                                             EightPointOptions(method="eigh")),
        "eight_point (opencv backend)": lambda: solve("eight_point", uv1, uv2, K,
                                                      EightPointOptions(method="opencv")),
        "five_point (pycolmap, default)": lambda: solve("five_point", uv1, uv2, K),
        "five_point (opencv ransac)": lambda: solve("five_point", uv1, uv2, K, FivePointOptions(backend="opencv")),
        "mlesac": lambda: solve("mlesac", uv1, uv2, K, RobustOptions(sigma_px=0.41)),
        "msac": lambda: solve("msac", uv1, uv2, K, RobustOptions(scoring="msac", sigma_px=0.41)),
        "mlesac + sampson_refine": lambda: solve("mlesac", uv1, uv2, K,
                                                 RobustOptions(sigma_px=0.41, sampson_refine=True)),
    }
    for k, f in ours.items():
        add(k, f, "ours")
    camc = _pycolmap_camera(K, np.vstack([uv1, uv2]))
    ro = pycolmap.RANSACOptions(max_error=1.0, random_seed=0, min_num_trials=50, max_num_trials=1000)
    E_cv = cv2.findEssentialMat(uv1, uv2, K, cv2.RANSAC, 0.999, 1.0)[0][:3]
    H_ls = cv2.findHomography(uv1, uv2, 0)[0]
    refs = {
        "cv2.findFundamentalMat FM_8POINT": lambda: cv2.findFundamentalMat(uv1, uv2, cv2.FM_8POINT),
        "cv2.findFundamentalMat FM_RANSAC": lambda: cv2.findFundamentalMat(uv1, uv2, cv2.FM_RANSAC, 1.0, 0.99),
        "cv2.findEssentialMat RANSAC": lambda: cv2.findEssentialMat(uv1, uv2, K, cv2.RANSAC, 0.999, 1.0),
        "cv2.findHomography least squares": lambda: cv2.findHomography(uv1, uv2, 0),
        "cv2.decomposeHomographyMat": lambda: cv2.decomposeHomographyMat(H_ls, K),
        "cv2.recoverPose (given E)": lambda: cv2.recoverPose(E_cv, uv1, uv2, K),
        "pycolmap.estimate_essential_matrix": lambda: pycolmap.estimate_essential_matrix(uv1, uv2, camc, camc, ro),
        "pycolmap.estimate_fundamental_matrix": lambda: pycolmap.estimate_fundamental_matrix(uv1, uv2, ro),
    }
    try:
        import poselib
        pcam = {"model": "PINHOLE", "width": cam.width_px, "height": cam.height_px,
                "params": [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]}
        refs["poselib.estimate_relative_pose"] = lambda: poselib.estimate_relative_pose(
            uv1, uv2, pcam, pcam, {"max_epipolar_error": 1.0, "seed": 0, "min_iterations": 50, "max_iterations": 1000})
        refs["poselib.estimate_fundamental"] = lambda: poselib.estimate_fundamental(
            uv1, uv2, {"max_epipolar_error": 1.0, "seed": 0, "min_iterations": 50, "max_iterations": 1000})
        refs["poselib.estimate_homography"] = lambda: poselib.estimate_homography(
            uv1, uv2, {"max_reproj_error": 1.0, "seed": 0, "min_iterations": 50, "max_iterations": 1000})
    except ImportError:
        pass
    for k, f in refs.items():
        add(k, f, "reference")
    # Accuracy of each on this pair (deg, against ground truth), for context.
    err = {}
    for k, fn in ours.items():
        r = fn()
        err[k] = float(np.degrees(rotation_angle_rad(r.R_cam2_from_cam1 @ R_true.T))) if r.ok else float("nan")
    r = ours["mlesac"]()
    diag = dict(r.diagnostics)
    mults = {
        "homography": multiplications("homography", n),
        "homography_decomp": multiplications("homography_decomp", n),
        "eight_point": multiplications("eight_point", n),
        "eight_point (eigh normal equations)": multiplications("eight_point", n) - svd_mults(n, 9) + n * 45 + 9 * 9 ** 3,
        "eight_point (opencv backend)": multiplications("eight_point", n),
        "five_point (pycolmap, default)": multiplications("five_point", n),
        "five_point (opencv ransac)": multiplications("five_point", n),
        "mlesac": multiplications("mlesac", n, n_samples=diag["n_samples"], n_hypotheses=diag["n_hypotheses"],
                                  n_inliers=r.n_inliers),
        "msac": multiplications("msac", n, n_samples=diag["n_samples"], n_hypotheses=diag["n_hypotheses"],
                                n_inliers=r.n_inliers),
        "mlesac + sampson_refine": multiplications("mlesac", n, n_samples=diag["n_samples"],
                                                   n_hypotheses=diag["n_hypotheses"], n_inliers=r.n_inliers)
        + 10 * (6 * 40 * r.n_inliers + 5 * 5 * r.n_inliers + 200),  # 10 LM iterations, 6 residual passes
    }
    t = {k: v["seconds"] for k, v in rows.items()}
    targets = [
        ("eight_point", "cv2.findFundamentalMat FM_8POINT", None),
        ("eight_point (eigh normal equations)", "cv2.findFundamentalMat FM_8POINT", None),
        ("eight_point (opencv backend)", "cv2.findFundamentalMat FM_8POINT", None),
        ("five_point (pycolmap, default)", "cv2.findEssentialMat RANSAC", None),
        ("five_point (opencv ransac)", "cv2.findEssentialMat RANSAC", None),
        ("homography", "cv2.findHomography least squares", None),
        ("homography_decomp", "cv2.findHomography least squares", "cv2.decomposeHomographyMat"),
    ]
    print(f"# bench_rotation: N = {n} correspondences (rounded pixels, step 1, wvga_70), median of "
          f"{a.repeat} calls, {cv2.getNumThreads()} OpenCV thread(s)\n")
    print(f"{'estimator':40s} {'time/call':>12s} {'mults':>10s} {'err deg':>10s}")
    for k, v in rows.items():
        m = f"{mults[k]:10d}" if k in mults else " " * 10
        e = f"{err[k]:10.4f}" if k in err else ""
        print(f"{k:40s} {v['seconds'] * 1e6:10.1f}us {m} {e}")
    print("\n# ratios to the OpenCV core estimator (target <= 1.5)")
    verdict = {}
    for ours_k, ref_k, ref2 in targets:
        ref_t = t[ref_k] + (t[ref2] if ref2 else 0.0)
        ratio = t[ours_k] / ref_t
        verdict[ours_k] = ratio
        print(f"{ours_k:32s} / {ref_k + (' + decompose' if ref2 else ''):45s} = {ratio:6.2f}"
              f"  {'ok' if ratio <= 1.5 else 'MISSED'}")
    print(f"mlesac: {t['mlesac'] * 1e3:.2f} ms (target < 2 ms: {'ok' if t['mlesac'] < 2e-3 else 'MISSED'}); "
          f"{diag['n_samples']} samples, {diag['n_hypotheses']} hypotheses")
    print(f"multiplications five point / homography: {mults['five_point (pycolmap, default)'] / mults['homography']:.0f}x "
          "(booklet: two orders of magnitude)")
    agree = agreement()
    print("\n# agreement with pycolmap / OpenCV robust estimators, 30 % outliers, 20 pairs at 100 Hz: median angle "
          "in CPAR (target <= 0.1 between MLESAC and the references)")
    for cond, d in agree.items():
        print(f"{cond:8s} " + ", ".join(f"{k} {v:.3g}" for k, v in d.items()))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "mults": mults, "err_deg": err, "ratios": verdict, "n_points": n,
                       "agreement_cpar": agree}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
