"""Compute cost of the rotation solvers: wall time per call beside OpenCV / pycolmap / PoseLib, and the
analytic multiplication counts (thesis 2.4). Run: ``.venv/bin/python bench/bench_rotation.py``.

A typical 100 Hz pair (step 1, rounded pixels, wvga_70) with 350 correspondences: the booklet's prism
is made denser so that 350 of its points are visible in both frames. Timings are the median CPU time of
this thread (``time.thread_time``; BLAS and OpenCV pinned to one thread) over ``--repeat`` calls after a
warm-up, all measured in this run: on a shared machine the CPU time is not inflated by the time the
process waits for a core, and the ratios, not the microseconds, are what carries over between machines.

The speed targets are measured apart from the table, interleaved: ``--rounds`` rounds, each timing a
block of calls of ours and then a block of the OpenCV reference (the order alternating between rounds), so
that a change of load on this shared machine hits both alike. Each target prints the median of the
per-round ratios, their interquartile range and min-max, beside its target as ``met`` or ``MISSED by``.
The five-point reference is seeded like ours (``cv2.setRNGSeed``) so both run the same RANSAC samples.

Targets (issues 5 and 15), each printed with its figure and ``met`` / ``MISSED``:

* speed: eight_point and the default five point within 1.5x of the OpenCV core estimator (8-point ->
  findFundamentalMat FM_8POINT, five point -> findEssentialMat RANSAC; homography -> findHomography least
  squares + decomposeHomographyMat), MLESAC with its final refinement under 2 ms;
* accuracy: the default five point at pycolmap's accuracy (exact points <= 1e-8 deg; real photographs);
  MLESAC at least as accurate as OpenCV's USAC_MAGSAC fundamental matrix on real photographs with a known
  rotation (:mod:`evaluation.rotation.photos`) and on the outlier benchmark (30 % outliers, 100 Hz pairs).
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
from evaluation.rotation.linear import rotation_from_essential
from evaluation.rotation.photos import motorcycle_pairs
from evaluation.rotation.robust import RobustOptions
from evaluation.rotation.solvers import EightPointOptions, FivePointOptions, _pycolmap_camera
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


def _angle_deg(A, B):
    return float(np.degrees(rotation_angle_rad(A @ B.T)))


def _references(uv1, uv2, K, thr):
    """Rotations of the library estimators on one pair (closest to identity)."""
    out = {}
    o = pycolmap.estimate_fundamental_matrix(uv1, uv2, pycolmap.RANSACOptions(max_error=thr, random_seed=0))
    out["pycolmap_F"] = rotation_from_essential(K.T @ o["F"] @ K)[0]
    F, _ = cv2.findFundamentalMat(uv1, uv2, cv2.USAC_ACCURATE, thr, 0.999)
    out["opencv_usac_accurate_F"] = rotation_from_essential(K.T @ F[:3] @ K)[0]
    cv2.setRNGSeed(0)
    F, _ = cv2.findFundamentalMat(uv1, uv2, cv2.USAC_MAGSAC, thr, 0.999, 10000)
    out["opencv_magsac_F"] = rotation_from_essential(K.T @ F[:3] @ K)[0]
    E, _ = cv2.findEssentialMat(uv1, uv2, K, cv2.USAC_MAGSAC, 0.999, thr)
    out["opencv_magsac_E"] = rotation_from_essential(E[:3])[0]
    camc = _pycolmap_camera(K, np.vstack([uv1, uv2]))
    o = pycolmap.estimate_essential_matrix(uv1, uv2, camc, camc, pycolmap.RANSACOptions(max_error=thr, random_seed=0))
    out["pycolmap_E"] = rotation_from_essential(o["E"])[0]
    return out


def _ours(uv1, uv2, K, sigma):
    thr = 2 * sigma
    return {
        "mlesac": solve("mlesac", uv1, uv2, K, RobustOptions(sigma_px=sigma)).R_cam2_from_cam1,
        "mlesac (no refinement)": solve("mlesac", uv1, uv2, K,
                                        RobustOptions(sigma_px=sigma, sampson_refine=False)).R_cam2_from_cam1,
        "five_point": solve("five_point", uv1, uv2, K, FivePointOptions(threshold_px=thr)).R_cam2_from_cam1,
    }


def agreement(n_pairs=20, outlier_fraction=0.3, seed=0):
    """Outlier benchmark: median angle to the truth (CPAR) of MLESAC, the five point and the references.

    Pairs i -> i + 1 along a 3 s sinusoidal path, prism points, with ``outlier_fraction`` of the second
    frame's points replaced by uniform random pixels; conditions exact and rounded (threshold 2 sigma).
    """
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=3.0))
    cam = preset("wvga_70")
    K = cam.K
    sc = project_along(prism_points(), own, cam)
    rng = np.random.default_rng(seed)
    out = {}
    for cond, sigma in (("exact", 0.05), ("rounded", 0.41)):
        d = {}
        for i in np.linspace(0, 280, n_pairs).astype(int):
            v = sc.visible[i] & sc.visible[i + 1]
            uv1 = measure(sc.uv[i][v], cond)
            uv2 = measure(sc.uv[i + 1][v], cond)
            bad = rng.random(len(uv2)) < outlier_fraction
            uv2[bad] = rng.uniform([0, 0], [cam.width_px - 1, cam.height_px - 1], (bad.sum(), 2))
            R_true = sc.R_cam_from_world[i + 1] @ sc.R_cam_from_world[i].T
            for k, R in {**_ours(uv1, uv2, K, sigma), **_references(uv1, uv2, K, 2 * sigma)}.items():
                d.setdefault(k, []).append(_angle_deg(R, R_true) / cam.cpar_deg_per_px)
        out[cond] = {k: float(np.median(v)) for k, v in d.items()}
    return out


def photographs(n_pairs=10, sigma=0.5):
    """Real photographs with a known rotation (:func:`evaluation.rotation.photos.motorcycle_pairs`):
    median, mean and max angle to the truth, degrees."""
    d = {}
    n_matches = []
    for p in motorcycle_pairs(n_pairs):
        n_matches.append(len(p.uv1))
        for k, R in {**_ours(p.uv1, p.uv2, p.K, sigma), **_references(p.uv1, p.uv2, p.K, 2 * sigma)}.items():
            d.setdefault(k, []).append(_angle_deg(R, p.R_cam2_from_cam1))
    stats = {k: {"median": float(np.median(v)), "mean": float(np.mean(v)), "max": float(np.max(v))} for k, v in d.items()}
    return stats, int(np.median(n_matches))


def interleaved(ours, ref, rounds, per_round):
    """Per-round mean thread CPU time (s) of ``ours`` and ``ref``: blocks of ``per_round`` calls, alternated.

    Returns
    -------
    t_ours, t_ref : (rounds,) ndarray
    """
    ours(), ref()
    ta, tb = np.empty(rounds), np.empty(rounds)
    for r in range(rounds):
        for which in ((0, 1) if r % 2 == 0 else (1, 0)):
            fn = (ours, ref)[which]
            t0 = time.thread_time()
            for _ in range(per_round):
                fn()
            (ta, tb)[which][r] = (time.thread_time() - t0) / per_round
    return ta, tb


def timeit(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.thread_time()
        fn()
        ts.append(time.thread_time() - t0)
    return float(np.median(ts))


def _exact_pairs():
    """The unit tests' exact-data pairs (3 s sinusoidal path, steps 1-20)."""
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=3.0))
    cam = preset("wvga_70")
    sc = project_along(prism_points(), own, cam)
    for i, step in [(0, 1), (60, 1), (120, 5), (200, 2), (250, 20)]:
        v = sc.visible[i] & sc.visible[i + step]
        yield sc.uv[i][v], sc.uv[i + step][v], cam.K, sc.R_cam_from_world[i + step] @ sc.R_cam_from_world[i].T


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--photo-pairs", type=int, default=10, help="real-photograph pairs for the accuracy targets")
    ap.add_argument("--rounds", type=int, default=61, help="interleaved rounds per speed target")
    ap.add_argument("--json", default=None, help="also write the results here")
    a = ap.parse_args(argv)
    uv1, uv2, cam, R_true = typical_pair()
    K = cam.K
    n = len(uv1)
    cv2.setNumThreads(1)
    rows = {}

    def add(name, fn, kind):
        slow = any(w in name for w in ("ransac", "pycolmap", "five_point", "mlesac", "msac", "poselib", "recoverPose"))
        rows[name] = {"seconds": timeit(fn, max(20, a.repeat // 5) if slow else a.repeat), "kind": kind}

    ours = {
        "homography": lambda: solve("homography", uv1, uv2, K),
        "homography_decomp": lambda: solve("homography_decomp", uv1, uv2, K),
        "eight_point": lambda: solve("eight_point", uv1, uv2, K),
        "eight_point (svd of the N x 9 system)": lambda: solve("eight_point", uv1, uv2, K, EightPointOptions(method="svd")),
        "eight_point (eigh normal equations)": lambda: solve("eight_point", uv1, uv2, K,
                                                             EightPointOptions(method="eigh")),
        "eight_point (opencv backend)": lambda: solve("eight_point", uv1, uv2, K,
                                                      EightPointOptions(method="opencv")),
        "five_point (default: opencv ransac + refine)": lambda: solve("five_point", uv1, uv2, K),
        "five_point (opencv ransac, unrefined)": lambda: solve("five_point", uv1, uv2, K,
                                                               FivePointOptions(refine=False)),
        "five_point (pycolmap backend)": lambda: solve("five_point", uv1, uv2, K, FivePointOptions(backend="pycolmap")),
        "mlesac (default, with refinement)": lambda: solve("mlesac", uv1, uv2, K, RobustOptions(sigma_px=0.41)),
        "mlesac (no refinement)": lambda: solve("mlesac", uv1, uv2, K,
                                                RobustOptions(sigma_px=0.41, sampson_refine=False)),
        "msac": lambda: solve("msac", uv1, uv2, K, RobustOptions(scoring="msac", sigma_px=0.41)),
    }
    camc = _pycolmap_camera(K, np.vstack([uv1, uv2]))
    ro = pycolmap.RANSACOptions(max_error=1.0, random_seed=0, min_num_trials=50, max_num_trials=1000)
    E_cv = cv2.findEssentialMat(uv1, uv2, K, cv2.RANSAC, 0.999, 1.0)[0][:3]
    H_ls = cv2.findHomography(uv1, uv2, 0)[0]
    refs = {
        "cv2.findFundamentalMat FM_8POINT": lambda: cv2.findFundamentalMat(uv1, uv2, cv2.FM_8POINT),
        "cv2.findFundamentalMat FM_RANSAC": lambda: cv2.findFundamentalMat(uv1, uv2, cv2.FM_RANSAC, 1.0, 0.99),
        "cv2.findFundamentalMat USAC_MAGSAC": lambda: cv2.findFundamentalMat(uv1, uv2, cv2.USAC_MAGSAC, 0.82, 0.999),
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
    # interleave ours and the references twice so that a change of load hits both alike
    for _ in range(2):
        for k, f in ours.items():
            add(k, f, "ours")
        for k, f in refs.items():
            add(k, f, "reference")
    # Accuracy of each on this pair (deg, against ground truth), for context.
    err = {}
    for k, fn in ours.items():
        r = fn()
        err[k] = _angle_deg(r.R_cam2_from_cam1, R_true) if r.ok else float("nan")
    r = ours["mlesac (default, with refinement)"]()
    diag = dict(r.diagnostics)
    m_ml = multiplications("mlesac", n, n_samples=diag["n_samples"], n_hypotheses=diag["n_hypotheses"],
                           n_inliers=r.n_inliers)
    lm = diag["refine_iterations"] * (2 * 27 * r.n_inliers + 5 * 6 * r.n_inliers + 5 * 5 * r.n_inliers + 200)
    mults = {
        "homography": multiplications("homography", n),
        "homography_decomp": multiplications("homography_decomp", n),
        "eight_point": multiplications("eight_point", n),
        "eight_point (svd of the N x 9 system)": multiplications("eight_point", n),
        "eight_point (eigh normal equations)": multiplications("eight_point", n) - svd_mults(n, 9) + n * 45 + 9 * 9 ** 3,
        "eight_point (opencv backend)": multiplications("eight_point", n) - svd_mults(n, 9) + n * 45 + 9 * 9 ** 3,
        "five_point (default: opencv ransac + refine)": multiplications("five_point", n),
        "five_point (opencv ransac, unrefined)": multiplications("five_point", n),
        "five_point (pycolmap backend)": multiplications("five_point", n),
        "mlesac (default, with refinement)": m_ml + lm,  # LM: 2 x (12 x 9) products per point, Jacobian, J J^T
        "mlesac (no refinement)": m_ml,
        "msac": multiplications("msac", n, n_samples=diag["n_samples"], n_hypotheses=diag["n_hypotheses"],
                                n_inliers=r.n_inliers),
    }
    t = {k: v["seconds"] for k, v in rows.items()}
    print(f"# bench_rotation: N = {n} correspondences (rounded pixels, step 1, wvga_70), median thread CPU time "
          f"of {a.repeat} calls (pycolmap/RANSAC/robust: {max(20, a.repeat // 5)}), "
          f"{cv2.getNumThreads()} OpenCV thread(s)\n")
    print(f"{'estimator':46s} {'time/call':>12s} {'mults':>10s} {'err deg':>10s}")
    for k, v in rows.items():
        m = f"{mults[k]:10d}" if k in mults else " " * 10
        e = f"{err[k]:10.4f}" if k in err else ""
        print(f"{k:46s} {v['seconds'] * 1e6:10.1f}us {m} {e}")

    verdict = []

    def target(label, value, limit, unit="", fmt="{:.2f}", lower_is_better=True, spread=""):
        ok = value <= limit if lower_is_better else value >= limit
        verdict.append({"target": label, "value": value, "limit": limit, "ok": bool(ok)})
        if ok:
            how = "met"
        else:
            by = value / limit - 1.0 if lower_is_better else 1.0 - value / limit
            how = f"MISSED by {100 * by:.0f} %"
        print(f"  {label:66s} {fmt.format(value)}{unit}{spread}  (target {'<=' if lower_is_better else '>='} "
              f"{fmt.format(limit)}{unit})  {how}")

    def ratio_target(label, ours, ref, limit, per_round):
        ta, tb = interleaved(ours, ref, a.rounds, per_round)
        r = ta / tb
        q1, q3 = np.percentile(r, [25, 75])
        speed[label] = {"ours_s": float(np.median(ta)), "ref_s": float(np.median(tb)), "ratio_median": float(np.median(r)),
                        "ratio_iqr": [float(q1), float(q3)], "ratio_min_max": [float(r.min()), float(r.max())]}
        print(f"  {'':66s} ours {np.median(ta) * 1e6:.1f} us, reference {np.median(tb) * 1e6:.1f} us")
        target(label, float(np.median(r)), limit, "x",
               spread=f" [IQR {q1:.2f}-{q3:.2f}, min-max {r.min():.2f}-{r.max():.2f}]")

    def seeded_essential():
        cv2.setRNGSeed(0)
        return cv2.findEssentialMat(uv1, uv2, K, cv2.RANSAC, 0.999, 1.0)

    def find_h_and_decompose():
        cv2.decomposeHomographyMat(cv2.findHomography(uv1, uv2, 0)[0], K)

    speed = {}
    print(f"\n# speed targets: median of {a.rounds} interleaved rounds of ours / the OpenCV core estimator "
          "(per-round ratio; IQR and min-max across rounds)")
    ratio_target("eight_point (default) / cv2.findFundamentalMat FM_8POINT", ours["eight_point"],
                 refs["cv2.findFundamentalMat FM_8POINT"], 1.5, 40)
    ratio_target("eight_point (opencv backend) / cv2.findFundamentalMat FM_8POINT",
                 ours["eight_point (opencv backend)"], refs["cv2.findFundamentalMat FM_8POINT"], 1.5, 40)
    ratio_target("five_point (default) / cv2.findEssentialMat RANSAC (same seed)",
                 ours["five_point (default: opencv ransac + refine)"], seeded_essential, 1.5, 4)
    ratio_target("homography / cv2.findHomography least squares", ours["homography"],
                 refs["cv2.findHomography least squares"], 1.5, 10)
    ratio_target("homography_decomp / (cv2.findHomography + decomposeHomographyMat)", ours["homography_decomp"],
                 find_h_and_decompose, 1.5, 10)
    ta, tb = interleaved(ours["mlesac (default, with refinement)"], seeded_essential, a.rounds, 3)
    q1, q3 = np.percentile(ta * 1e3, [25, 75])
    speed["mlesac_ms"] = {"median": float(np.median(ta) * 1e3), "iqr": [float(q1), float(q3)],
                          "ratio_to_findEssentialMat": float(np.median(ta / tb))}
    target("mlesac with its final refinement, 350 points (ms)", float(np.median(ta) * 1e3), 2.0, " ms",
           spread=f" [IQR {q1:.2f}-{q3:.2f}]")
    print(f"  (mlesac / cv2.findEssentialMat RANSAC = {np.median(ta / tb):.2f}x in the same rounds; without "
          f"refinement {t['mlesac (no refinement)'] * 1e3:.2f} ms (table); {diag['n_samples']} samples, "
          f"{diag['n_hypotheses']} hypotheses, {diag['refine_iterations']} LM iterations)")
    print(f"  multiplications five point / homography: {mults['five_point (pycolmap backend)'] / mults['homography']:.0f}x "
          "(booklet: two orders of magnitude)")

    print("\n# accuracy targets")
    worst = {"five_point": 0.0, "pycolmap": 0.0}
    for p1, p2, Kp, Rt in _exact_pairs():
        worst["five_point"] = max(worst["five_point"], _angle_deg(solve("five_point", p1, p2, Kp).R_cam2_from_cam1, Rt))
        worst["pycolmap"] = max(worst["pycolmap"], _angle_deg(
            solve("five_point", p1, p2, Kp, FivePointOptions(backend="pycolmap")).R_cam2_from_cam1, Rt))
    target(f"five_point (default) worst error on the tests' exact pairs, deg (pycolmap {worst['pycolmap']:.1e})",
           worst["five_point"], 1e-8, fmt="{:.1e}")
    photo, n_match = photographs(a.photo_pairs)
    ph = {k: v["median"] for k, v in photo.items()}
    target("photographs: five_point (default) / pycolmap five point, median error",
           ph["five_point"] / ph["pycolmap_E"], 1.0, "x")
    target("photographs: mlesac / opencv USAC_MAGSAC F, median error", ph["mlesac"] / ph["opencv_magsac_F"], 1.0, "x")
    agree = agreement()
    for cond in ("exact", "rounded"):
        target(f"outlier benchmark ({cond}): mlesac / opencv USAC_MAGSAC F, median error",
               agree[cond]["mlesac"] / agree[cond]["opencv_magsac_F"], 1.0, "x")
    print(f"\n# photographs: Middlebury 2014 Motorcycle (skimage), right image rotated by known rotations "
          f"(0.2-3 deg), {a.photo_pairs} pairs, median {n_match} SIFT matches; MLESAC sigma 0.5 px, thresholds 1 px; "
          "angle to the truth, deg")
    for k, v in photo.items():
        print(f"  {k:28s} median {v['median']:.4f}  mean {v['mean']:.4f}  max {v['max']:.4f}")
    print("\n# outlier benchmark: 30 % outliers, 20 pairs at 100 Hz, median angle to the truth in CPAR "
          "(thresholds 2 sigma)")
    for cond, d in agree.items():
        print(f"  {cond:8s} " + ", ".join(f"{k} {v:.3g}" for k, v in d.items()))
    n_missed = sum(not v["ok"] for v in verdict)
    print(f"\n{len(verdict) - n_missed} of {len(verdict)} targets met" + (f"; MISSED: {n_missed}" if n_missed else ""))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "speed_targets": speed, "mults": mults, "err_deg": err, "targets": verdict, "n_points": n,
                       "photographs_deg": photo, "outlier_benchmark_cpar": agree}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
