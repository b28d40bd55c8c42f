"""Benchmark: detection time per 752x480 frame on one core, every detector against the baseline (issue 13).

All detectors run in the same process on the same frames, one after the other and interleaved over
``--repeat`` rounds (so a noisy shared machine slows them alike), with OpenCV on one thread. Frames: a
rendered wvga_70 dataset when given (``--dataset``; default the suite's tune encounter when it is
rendered under reports/suite/datasets), else synthetic 752x480 frames (sky gradient over textured
terrain, sensor noise, a small aircraft-like blob). Reported per method: median and p90 ms per frame,
the ratio to the baseline measured in the same run, and whether the median meets the 10 ms goal
(100 Hz real time, as the thesis' FPGA aimed for). Sequential detectors (inter-frame, track-before-
detect) are fed the frames in order, their state reset each round.

Usage::

    .venv/bin/python bench/bench_detect.py [--frames 12] [--repeat 3] [--dataset DIR] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_DATASET = ROOT / "reports" / "suite" / "datasets" / "headon-above-straight-wvga"
GOAL_MS = 10.0


def synthetic_frames(n, seed=0, H=480, W=752):
    rng = np.random.default_rng(seed)
    v = np.mgrid[0:H, 0:W][0].astype(np.float32)
    tex = np.repeat(np.repeat(rng.uniform(-30, 30, (H // 4 + 1, W // 4 + 1)), 4, 0), 4, 1)[:H, :W]
    base = np.where(v >= 0.6 * H, 110.0 + tex, 175.0 + 0.05 * v)
    out = []
    for k in range(n):
        img = base + rng.normal(0, 2.0, base.shape)
        img[150:152, 400 + k:406 + k] -= 25
        out.append(np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, -1))
    K = np.array([[537.0, 0, (W - 1) / 2], [0, 537.0, (H - 1) / 2], [0, 0, 1]])
    R = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])
    return out, [K] * n, [R] * n, "synthetic 752x480"


def dataset_frames(root, n):
    from vsaa.dataset import Dataset
    ds = Dataset.open(root)
    frames = ds.frames[:n]
    return ([ds.read_frame(int(f)) for f in frames], [ds.K] * len(frames),
            [ds.cam_from_world(int(f)).R for f in frames], f"{ds.root.name} ({ds.camera.width_px}x{ds.camera.height_px})")


def main(argv=None) -> int:
    from evaluation.detection import FrameContext, make_detector

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dataset", default=None, help="wvga_70 dataset folder (default: the suite's, if rendered)")
    ap.add_argument("--methods", default="baseline,sztaki,cmo_hmm,cmo_viterbi")
    ap.add_argument("--out", default=None, help="JSON results file")
    a = ap.parse_args(argv)
    if a.frames < 2 or a.repeat < 1:
        raise SystemExit("--frames: at least 2; --repeat: at least 1")
    cv2.setNumThreads(1)
    root = Path(a.dataset) if a.dataset else DEFAULT_DATASET
    if (root / "metadata.json").is_file():
        imgs, Ks, Rs, source = dataset_frames(root, a.frames)
    else:
        if a.dataset:
            raise SystemExit(f"--dataset: {a.dataset} is not a rendered dataset")
        imgs, Ks, Rs, source = synthetic_frames(a.frames)
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    if "baseline" not in methods:
        methods.insert(0, "baseline")
    times = {m: [] for m in methods}
    dets = {m: make_detector(m) for m in methods}
    for _ in range(a.repeat):
        for m in methods:  # interleaved: each round runs every method over the frames
            d = dets[m]
            d.reset()
            for k, (img, K, R) in enumerate(zip(imgs, Ks, Rs)):
                ctx = FrameContext(frame=k, t_s=0.1 * k, K=K, R_cam_from_world=R)
                t0 = time.perf_counter()
                d.detect(img, ctx)
                times[m].append(time.perf_counter() - t0)
    base = float(np.median(times["baseline"])) * 1000
    res = {"source": source, "frames": len(imgs), "repeat": a.repeat, "opencv_threads": cv2.getNumThreads(),
           "goal_ms": GOAL_MS, "methods": {}}
    print(f"detection per frame, one core, {source}, {len(imgs)} frames x {a.repeat} rounds")
    print(f"{'method':<12} {'median ms':>10} {'p90 ms':>8} {'x baseline':>11} {'< 10 ms':>8}")
    for m in methods:
        t = np.asarray(times[m]) * 1000
        med = float(np.median(t))
        r = {"median_ms": med, "p90_ms": float(np.percentile(t, 90)), "ratio_to_baseline": med / base,
             "meets_goal": bool(med < GOAL_MS)}
        res["methods"][m] = r
        print(f"{m:<12} {med:>10.2f} {r['p90_ms']:>8.2f} {r['ratio_to_baseline']:>11.2f} {r['meets_goal']!s:>8}")
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
