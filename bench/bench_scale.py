#!/usr/bin/env python
"""Rendering throughput across workers and Blender's memory over a long run (issue 9, SPEC §10).

For each preset, the same flyover frames are rendered three ways, all in this run:

1. serial: ``vsaa render`` in one process (the baseline);
2. ``--workers 2``: shards over a Dask LocalCluster of two single-threaded worker processes;
3. an explicit Dask cluster (``--scheduler`` address of a LocalCluster started here).

It prints frames per hour and the scaling efficiency ``fph(N workers) / (N x fph(serial))``. A Cycles
process uses every core, so on a 2-core machine efficiency near 0.5 means "no gain" and near 1 would mean
linear speed-up from processes alone.

Memory: one process renders ``--memory-frames`` frames while its resident set size is sampled; the
growth per frame after the first frames tells whether Blender must be restarted every K frames.

Usage: ``.venv/bin/python bench/bench_scale.py [--frames 4] [--samples 8] [--presets wvga_70,hd1080_50]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def scenario_toml(preset: str, frames: int, samples: int, scale: float) -> str:
    return f"""kind = "flyover"
name = "bench-{preset}"
seed = 5
[camera]
preset = "{preset}"
scale = {scale}
mount_pitch_deg = -10.0
[own]
kind = "sinusoidal"
altitude_m = 150.0
duration_s = {max(1.0, frames * 0.1 + 1)}
[frames]
step = 10
count = {frames}
[render]
samples = {samples}
"""


def _render(args_extra, scen: Path, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "vsaa.cli", "render", str(scen), "--out", str(out), "--no-progress",
                    "-q", *args_extra], check=True, cwd=ROOT)
    return time.perf_counter() - t0


def throughput(preset: str, frames: int, samples: int, scale: float, tmp: Path) -> list[dict]:
    from distributed import LocalCluster

    scen = tmp / f"{preset}.toml"
    scen.write_text(scenario_toml(preset, frames, samples, scale))
    rows = []
    t1 = _render([], scen, tmp / f"{preset}-serial")
    rows.append({"preset": preset, "mode": "serial (1 process)", "workers": 1, "seconds": t1})
    t2 = _render(["--workers", "2"], scen, tmp / f"{preset}-w2")
    rows.append({"preset": preset, "mode": "--workers 2 (Dask LocalCluster)", "workers": 2, "seconds": t2})
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        t3 = _render(["--scheduler", cluster.scheduler_address], scen, tmp / f"{preset}-dask")
    rows.append({"preset": preset, "mode": "--scheduler (external Dask cluster, 2 workers)", "workers": 2,
                 "seconds": t3})
    same = all((tmp / f"{preset}-{m}" / "frames" / f).read_bytes() == (tmp / f"{preset}-serial" / "frames" / f).read_bytes()
               for m in ("w2", "dask") for f in os.listdir(tmp / f"{preset}-serial" / "frames"))
    for r in rows:
        r["frames"] = frames
        r["frames_per_hour"] = frames * 3600.0 / r["seconds"]
        r["efficiency"] = r["frames_per_hour"] / (r["workers"] * rows[0]["frames_per_hour"])
        r["identical_to_serial"] = same
    return rows


def memory_growth(frames: int, tmp: Path) -> dict:
    import psutil

    scen = tmp / "memory.toml"
    scen.write_text(scenario_toml("wvga_70", frames, 1, 0.25))
    out = tmp / "memory"
    shutil.rmtree(out, ignore_errors=True)
    proc = subprocess.Popen([sys.executable, "-m", "vsaa.cli", "render", str(scen), "--out", str(out),
                             "--no-progress", "-q"], cwd=ROOT)
    p = psutil.Process(proc.pid)
    samples = []
    while proc.poll() is None:
        try:
            rss = p.memory_info().rss
        except psutil.Error:
            break
        done = len(list((out / "frames").glob("*.png"))) if (out / "frames").is_dir() else 0
        samples.append((done, rss))
        time.sleep(0.2)
    by_done = {}
    for done, rss in samples:
        by_done[done] = max(by_done.get(done, 0), rss)
    keys = sorted(k for k in by_done if k >= 1)
    if len(keys) < 3:
        return {"frames": frames, "note": "too few samples"}
    first, last = keys[0], keys[-1]
    growth = (by_done[last] - by_done[first]) / max(1, last - first)
    return {"frames": frames, "rss_mb_after_first_frame": by_done[first] / 2**20,
            "rss_mb_at_end": by_done[last] / 2**20, "growth_kb_per_frame": growth / 1024}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--scale", type=float, default=0.5, help="resolution scale of the presets (default 0.5)")
    ap.add_argument("--presets", default="wvga_70,hd1080_50")
    ap.add_argument("--memory-frames", type=int, default=40)
    ap.add_argument("--json", default=None, help="also write the figures here")
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="vsaa-bench-scale-"))
    try:
        rows = []
        for preset in a.presets.split(","):
            rows += throughput(preset, a.frames, a.samples, a.scale, tmp)
        mem = memory_growth(a.memory_frames, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"{'preset':<10} {'mode':<48} {'s':>7} {'frames/h':>9} {'eff.':>5} same")
    for r in rows:
        print(f"{r['preset']:<10} {r['mode']:<48} {r['seconds']:7.1f} {r['frames_per_hour']:9.0f} "
              f"{r['efficiency']:5.2f} {r['identical_to_serial']}")
    print("memory:", json.dumps(mem))
    print(f"GPU: not measured here ({os.cpu_count()} CPU cores, no GPU on this machine); "
          "`vsaa render --device gpu` uses Cycles CUDA/OptiX where one exists.")
    if a.json:
        Path(a.json).write_text(json.dumps({"throughput": rows, "memory": mem}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
