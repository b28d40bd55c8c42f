"""Benchmark: detection time per 752x480 frame on one core, every detector against the baseline (issue 13).

All detectors run in the same process on the same frames, one after the other and interleaved over
``--repeat`` rounds (so a noisy shared machine slows them alike), on ONE core: OpenCV with one thread,
and the BLAS / OpenMP / numba thread pools pinned to one thread before NumPy loads. Frames: the rendered
wvga_70 datasets given with ``--dataset`` (repeatable; default the FlightGear suite's straight head-on above the horizon, its straight
head-on below it and its crossing below with an own zigzag, where the terrain part and the ego-motion warp
run on every frame -- when they are rendered under reports/suite-fg/datasets; else the older suite's
straight head-on and sinusoid crossing under reports/suite/datasets), else synthetic 752x480 frames
(sky gradient over textured terrain, sensor noise, a small aircraft-like blob). Each detector first runs
once over the frames untimed (numba loads its compiled kernels on the first call). Reported per
dataset and method: median and p90 ms per frame, the ratio to the baseline measured in the same run,
and the 10 ms goal (100 Hz real time, as the thesis' FPGA aimed for): met, or missed by how much.
Sequential detectors (inter-frame, track-before-detect) are fed the frames in order, their state reset
each round.

``--reference`` adds ``sztaki_confirmed_reference``: the confirmed SZTAKI detector with the SZTAKI stage
frozen as it was on 2026-12-15 15:50 UTC (tests/sztaki_reference.py: sztaki.py and the blob sizes), timed
in the same rounds (the tests prove both give the same output). The compiled kernels and the confirmation
stage are today's in both, so its ratio to ``sztaki_confirmed`` understates the whole speed-up.

Usage::

    .venv/bin/python bench/bench_detect.py [--frames 12] [--repeat 3] [--dataset DIR ...] [--methods a,b]
                                           [--reference] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# one core: the thread pools are sized when their libraries load, so this comes before NumPy/OpenCV/numba
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# the FlightGear suite's renders first (`vsaa benchmark datasets/suite --out reports/suite-fg`): a sky encounter
# and the two terrain-backed ones the terrain part runs on; else the older DEM-world suite's
DEFAULT_DATASETS = {
    "suite-fg": tuple(ROOT / "reports" / "suite-fg" / "datasets" / n for n in (
        "headon-above-straight-wvga", "headon-below-straight-wvga", "crossing-below-zigzag-wvga")),
    "suite": tuple(ROOT / "reports" / "suite" / "datasets" / n for n in (
        "headon-above-straight-wvga", "crossing-above-sinusoid-wvga")),
}
GOAL_MS = 10.0
REFERENCE = "sztaki_confirmed_reference"


def _reference_confirmed():
    """``sztaki_confirmed`` with the frozen SZTAKI stage (tests/sztaki_reference.py; same output)."""
    from evaluation.detection import make_detector

    sys.path.insert(0, str(ROOT / "tests"))
    from sztaki_reference import SztakiDetectorReference

    det = make_detector("sztaki_confirmed")
    det.base = SztakiDetectorReference(det.base.options)
    return det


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
    return out, [K] * n, [R] * n, "synthetic 752x480", [np.zeros(3)] * n


def dataset_frames(root, n):
    from vsaa.dataset import Dataset
    ds = Dataset.open(root)
    frames = ds.frames[:n]
    poses = [ds.cam_from_world(int(f)) for f in frames]
    return ([ds.read_frame(int(f)) for f in frames], [ds.K] * len(frames), [c.R for c in poses],
            f"{ds.root.name} ({ds.camera.width_px}x{ds.camera.height_px})", [c.t for c in poses])


def goal_text(median_ms: float) -> str:
    """'met' or 'missed by +X ms (Y x the goal)' for the 10 ms goal."""
    if median_ms < GOAL_MS:
        return "met"
    return f"missed by +{median_ms - GOAL_MS:.1f} ms ({median_ms / GOAL_MS:.1f}x)"


def time_methods(methods, imgs, Ks, Rs, repeat, ts=None):
    """Per method: seconds per frame over ``repeat`` interleaved rounds (after one untimed warm-up round).

    ``ts``: the frames' ``t_cam_from_world`` (the ground-stabilised detector warps by the ground plane
    with them; None: rotation only)."""
    from evaluation.detection import FrameContext, make_detector

    dets = {m: _reference_confirmed() if m == REFERENCE else make_detector(m) for m in methods}
    times = {m: [] for m in methods}
    for rnd in range(repeat + 1):
        for m in methods:  # interleaved: each round runs every method over the frames
            d = dets[m]
            d.reset()
            for k, (img, K, R) in enumerate(zip(imgs, Ks, Rs)):
                ctx = FrameContext(frame=k, t_s=0.1 * k, K=K, R_cam_from_world=R,
                                   t_cam_from_world=None if ts is None else ts[k])
                t0 = time.perf_counter()
                d.detect(img, ctx)
                if rnd > 0:  # round 0 warms up (numba loads its compiled kernels on the first call)
                    times[m].append(time.perf_counter() - t0)
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dataset", action="append", default=None,
                    help="wvga_70 dataset folder (repeatable; default: the suite's straight head-on and sinusoid "
                         "crossing, if rendered)")
    ap.add_argument("--methods", default="baseline,sztaki,cmo_hmm,cmo_viterbi,stabilised,sztaki_confirmed,"
                    "stabilised_confirmed,terrain_change,sense")
    ap.add_argument("--reference", action="store_true",
                    help=f"also time {REFERENCE} (the SZTAKI stage before the speed work, same output)")
    ap.add_argument("--out", default=None, help="JSON results file")
    a = ap.parse_args(argv)
    if a.frames < 2 or a.repeat < 1:
        raise SystemExit("--frames: at least 2; --repeat: at least 1")
    cv2.setNumThreads(1)
    sources = []
    if a.dataset:
        for d in a.dataset:
            if not (Path(d) / "metadata.json").is_file():
                raise SystemExit(f"--dataset: {d} is not a rendered dataset")
            sources.append(dataset_frames(Path(d), a.frames))
    else:
        for group in DEFAULT_DATASETS.values():
            sources = [dataset_frames(d, a.frames) for d in group if (d / "metadata.json").is_file()]
            if sources:
                break
        if not sources:
            sources = [synthetic_frames(a.frames)]
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    if "baseline" not in methods:
        methods.insert(0, "baseline")
    if a.reference and REFERENCE not in methods:
        methods.append(REFERENCE)
    res = {"repeat": a.repeat, "opencv_threads": cv2.getNumThreads(), "goal_ms": GOAL_MS, "datasets": []}
    for imgs, Ks, Rs, source, ts in sources:
        times = time_methods(methods, imgs, Ks, Rs, a.repeat, ts)
        base = float(np.median(times["baseline"])) * 1000
        entry = {"source": source, "frames": len(imgs), "methods": {}}
        print(f"\ndetection per frame, one core, {source}, {len(imgs)} frames x {a.repeat} rounds")
        print(f"{'method':<22} {'median ms':>10} {'p90 ms':>8} {'x baseline':>11}   goal < {GOAL_MS:g} ms")
        for m in methods:
            t = np.asarray(times[m]) * 1000
            med = float(np.median(t))
            r = {"median_ms": med, "p90_ms": float(np.percentile(t, 90)), "ratio_to_baseline": med / base,
                 "meets_goal": bool(med < GOAL_MS), "goal": goal_text(med)}
            entry["methods"][m] = r
            print(f"{m:<22} {med:>10.2f} {r['p90_ms']:>8.2f} {r['ratio_to_baseline']:>11.2f}   {r['goal']}")
        res["datasets"].append(entry)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
