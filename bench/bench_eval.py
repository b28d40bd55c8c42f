"""Benchmark: wingtip extraction + alpha per 1920x1080 frame (ms), against a naive full-frame threshold.

Both run in the same process on the same frames (synthetic frames of the renderer's Cessna mesh over
sky and terrain, :mod:`evaluation.direction.synth`), on one core (OpenCV threads = 1). Reported:
ms per frame (median over frames), the ratio naive / ours, frames per second, and, for context, the
tip error of both (median, px) and their failure counts. Real time at 100 Hz means <= 10 ms per frame.

Usage::

    .venv/bin/python bench/bench_eval.py [--frames 40] [--repeat 3] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import cv2
import numpy as np


def naive_full_frame(image, K, k_sigma=6.0):
    """Baseline: global threshold of |grey - median| over the full frame, largest blob, u-extremes."""
    from evaluation.direction.alpha import estimate_alpha

    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    sub = gray[::8, ::8]
    med = float(np.median(sub))
    mad = 1.4826 * float(np.median(np.abs(sub.astype(np.float32) - med))) + 1.0
    diff = cv2.absdiff(gray, np.full_like(gray, round(med)))
    _, m = cv2.threshold(diff, k_sigma * mad, 255, cv2.THRESH_BINARY)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n < 2:
        return None, None, None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = stats[best, :4]
    vs, us = np.nonzero(lab[y:y + h, x:x + w] == best)
    a = np.array([us.min(), vs[us == us.min()].mean()]) + [x, y]
    b = np.array([us.max(), vs[us == us.max()].mean()]) + [x, y]
    return a, b, estimate_alpha(a, b, None, K)


def ours(image, K, hint=None):
    from evaluation.direction.alpha import estimate_alpha
    from evaluation.direction.wingtips import extract_wingtips

    r = extract_wingtips(image, roi_centre_uv=hint)
    if not r.ok:
        return None, None, None
    return r.left_uv, r.right_uv, estimate_alpha(r.left_uv, r.right_uv, r.centroid_uv, K)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1: one core)")
    ap.add_argument("--out", default=None, help="write the results as JSON")
    args = ap.parse_args(argv)
    cv2.setNumThreads(args.threads)

    from evaluation.direction.io import match_unordered
    from evaluation.direction.synth import synth_frame
    from vsaa.camera import preset

    cam = preset("hd1080_50")
    rng = np.random.default_rng(0)
    frames = []
    for i in range(args.frames):
        frames.append(synth_frame(cam, float(rng.uniform(-60, 60)), float(rng.uniform(400, 1200)),
                                  float(rng.uniform(3, 12)), float(rng.uniform(-20, 20)),
                                  background="sky" if i % 2 == 0 else "terrain", seed=i))
    K = cam.K
    methods = {"ours_full_frame": lambda f: ours(f.image, K),
               "ours_roi_hint": lambda f: ours(f.image, K, hint=np.round(f.centroid_uv) + 2.0),
               "naive_full_frame_threshold": lambda f: naive_full_frame(f.image, K)}
    results = {}
    for name, fn in methods.items():
        for f in frames[:2]:
            fn(f)  # warm-up
        best = None
        for _ in range(args.repeat):
            times, errs, fails = [], [], 0
            for f in frames:
                t0 = time.perf_counter()
                a, b, _res = fn(f)
                times.append(time.perf_counter() - t0)
                if a is None:
                    fails += 1
                    continue
                ea, eb = match_unordered(np.asarray(a)[None], np.asarray(b)[None], f.left_uv[None], f.right_uv[None])
                errs += [ea[0], eb[0]]
            ms = 1e3 * float(np.median(times))
            if best is None or ms < best["ms_per_frame"]:
                best = {"ms_per_frame": ms, "ms_mean": 1e3 * float(np.mean(times)),
                        "fps": 1e3 / ms, "tip_err_median_px": float(np.median(errs)) if errs else float("nan"),
                        "failures": fails, "frames": len(frames)}
        results[name] = best
    base = results["naive_full_frame_threshold"]["ms_per_frame"]
    for name, r in results.items():
        r["speed_ratio_vs_naive"] = base / r["ms_per_frame"]
    print(f"1920x1080 frames: {args.frames}, OpenCV threads {args.threads}, best of {args.repeat} (median per frame)")
    print(f"{'method':30s} {'ms/frame':>9s} {'fps':>7s} {'x naive':>8s} {'tip err px':>11s} {'fails':>6s}")
    for name, r in results.items():
        print(f"{name:30s} {r['ms_per_frame']:9.2f} {r['fps']:7.1f} {r['speed_ratio_vs_naive']:8.2f} "
              f"{r['tip_err_median_px']:11.2f} {r['failures']:6d}")
    ok = results["ours_full_frame"]["ms_per_frame"] <= 10.0
    print(f"real time at 100 Hz on one core (<= 10 ms, full-frame search): {'yes' if ok else 'no'}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
