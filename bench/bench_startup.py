"""A render shard's start-up and frames per hour for a 100-frame flyover at 752x480 (issue 15 item 3).

    .venv/bin/python bench/bench_startup.py [--frames 2] [--configs before after after_two_pass] [--json PATH]

Each configuration runs like one shard of ``vsaa render --frames A:B`` (``render.distributed`` starts a
fresh process per shard): a new Python process imports bpy, plans the scenario, builds the scene once
(factory settings, sky, FlightGear tiles from the parse caches in ``assets/cache/.../parsed``, ocean) and
renders ``--frames`` frames through ``render.engine.render_dataset`` into a temporary dataset. The child
times each stage; the parent times the process from spawn to exit.

Scenario: ``datasets/flyover-sinusoidal.toml`` (wvga_70, 752x480, FlightGear world at PHNL) cut to 100
frames at 10 Hz. Frames per hour of the 100-frame flyover are modelled from the measured parts, because
rendering 2 x 100 frames would cost ~30 min of these shared cores:

    wall(100) = n_shards * (process + import + build + (first frame - warm frame)) + 100 * warm frame

with ``n_shards`` the shard plan of ``render.distributed`` for one worker (shards of 25 frames: 4).

Configurations (today's default ``[render]``: 16 samples, adaptive 0.05, OIDN fast):
``before`` = the mesh builder as it was before issue 15 (per-element ``MeshVertex``/``MeshLoop``/
``MeshPolygon`` properties, ``validate()``; kept below as the baseline), default ``[render]``;
``after`` = ``render.meshes.mesh_from_triangles`` (attribute arrays, numpy checks instead of
``validate()``; the same mesh, tests/test_render_meshes.py), default ``[render]``;
``after_two_pass`` = ``after`` with ``[render] strategy = "two_pass"`` and a 2-spp OIDN-fast background
(issue 15 item 2, ``render/README.md``). Stage times are wall seconds, with the child's CPU seconds
(``time.process_time``, all threads) beside them: wall time on this shared machine follows the load.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SCENARIO = ROOT / "datasets" / "flyover-sinusoidal.toml"
N_FLYOVER = 100
SHARD_SIZE = 25  # render.distributed's default for 100 frames on one worker: min(25, ceil(100 / 4))
CONFIGS = {
    "before": {},
    "after": {},
    # issue 15's two-pass option (render/README.md); a flyover has no intruder, so only its background pass
    "after_two_pass": {"render": {"strategy": "two_pass", "samples": 2, "adaptive_sampling": False,
                                  "denoise": "fast"}},
}
LEGACY_MESH = {"before"}  # configurations built with render.meshes.mesh_from_triangles_reference


def _flyover(overrides: dict):
    from vsaa.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    kw = {"frames": {"start_s": 0.0, "step": 10, "count": N_FLYOVER}, "name": "bench-startup-flyover"}
    for k, v in overrides.items():
        kw[k] = v
    return sc.with_overrides(**kw)


def _child(spec: dict) -> dict:
    """Runs in the shard process: stage times (s since the interpreter's start of main)."""
    t0 = time.perf_counter()
    import bpy  # noqa: F401

    t_bpy = time.perf_counter() - t0
    import render.scene as rscene
    import render.terrain_fg as tfg
    from assets import fgterrain
    from render import meshes
    from render.engine import render_dataset

    if spec.get("legacy_mesh"):
        tfg.mesh_from_triangles = meshes.mesh_from_triangles_reference

    stages: dict = {}
    frames: list = []

    def timed(owner, name, key):
        fn = getattr(owner, name)

        def wrap(*a, **k):
            t, c = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **k)
            finally:
                stages[key] = stages.get(key, 0.0) + time.perf_counter() - t
                stages[key[:-2] + "_cpu_s"] = stages.get(key[:-2] + "_cpu_s", 0.0) + time.process_time() - c
        setattr(owner, name, wrap)

    timed(rscene.BlenderScene, "__init__", "scene_init_s")
    timed(rscene.BlenderScene, "add_sky", "sky_s")
    timed(fgterrain, "load_terrain", "terrain_load_s")
    timed(rscene.BlenderScene, "add_fg_terrain", "terrain_add_s")
    import render.engine as eng

    timed(eng, "build_scene", "build_s")
    render = rscene.BlenderScene.render

    def render_wrap(self, *a, **k):
        t = time.perf_counter()
        try:
            return render(self, *a, **k)
        finally:
            frames.append(time.perf_counter() - t)
    rscene.BlenderScene.render = render_wrap
    sc = _flyover(spec["overrides"])
    t = time.perf_counter()
    res = render_dataset(sc, spec["out"], frames=f"0:{spec['frames']}", progress=False)
    total = time.perf_counter() - t
    return {"import_bpy_s": t_bpy, **stages, "render_s": frames, "render_dataset_s": total,
            "frames_rendered": len(res.rendered)}


def _run_shard(name: str, frames: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="vsaa_bench_startup_") as tmp:
        spec = {"overrides": CONFIGS[name], "frames": frames, "out": str(Path(tmp) / "ds"),
                "legacy_mesh": name in LEGACY_MESH}
        res = Path(tmp) / "res.json"
        code = (f"import json, sys; sys.path.insert(0, {str(ROOT)!r}); from bench.bench_startup import _child; "
                "r = _child(json.loads(sys.argv[1])); open(sys.argv[2], 'w').write(json.dumps(r))")
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code, json.dumps(spec), str(res)], check=True, cwd=ROOT,
                       env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        r = json.loads(res.read_text())
    r["process_wall_s"] = wall
    fr = r["render_s"]
    r["first_frame_s"] = fr[0]
    r["warm_frame_s"] = sum(fr[1:]) / (len(fr) - 1) if len(fr) > 1 else fr[0]
    per_frame_other = (r["render_dataset_s"] - r["build_s"] - sum(fr)) / len(fr)  # camera model, PNG writes
    r["warm_frame_total_s"] = r["warm_frame_s"] + per_frame_other
    # everything a shard pays once: process + bpy + plan + build + the first frame's extra (BVH, textures)
    r["startup_s"] = wall - len(fr) * r["warm_frame_total_s"]
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=2, help="frames per measured shard (>= 2)")
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.frames < 2:
        raise SystemExit(f"--frames: {args.frames} is not allowed; expected >= 2 (first and warm frames)")
    n_shards = math.ceil(N_FLYOVER / SHARD_SIZE)
    rows = {}
    for name in args.configs:
        r = _run_shard(name, args.frames)
        wall100 = n_shards * r["startup_s"] + N_FLYOVER * r["warm_frame_total_s"]
        r["flyover_wall_s_model"] = wall100
        r["frames_per_hour"] = 3600.0 * N_FLYOVER / wall100
        rows[name] = r
        print(f"{name}: process {r['process_wall_s']:.1f} s for {args.frames} frames | import bpy "
              f"{r['import_bpy_s']:.2f} s, build {r['build_s']:.2f} s (scene init {r.get('scene_init_s', 0):.2f}, "
              f"sky {r.get('sky_s', 0):.2f}, terrain load {r.get('terrain_load_s', 0):.2f}, terrain add "
              f"{r.get('terrain_add_s', 0):.2f} s wall = {r.get('terrain_add_cpu_s', 0):.2f} CPU-s; build "
              f"{r.get('build_cpu_s', 0):.2f} CPU-s), first frame {r['first_frame_s']:.2f} s, warm frame "
              f"{r['warm_frame_s']:.2f} s (+{r['warm_frame_total_s'] - r['warm_frame_s']:.2f} s camera model and "
              f"writes) | start-up per shard {r['startup_s']:.1f} s | 100-frame flyover "
              f"{wall100 / 60:.1f} min = {r['frames_per_hour']:.0f} frames/h", flush=True)
    b = rows.get("before")
    for name in [n for n in ("after", "after_two_pass") if n in rows and b is not None]:
        a = rows[name]
        print(f"\n{name} / before: frames/h {a['frames_per_hour'] / b['frames_per_hour']:.2f}x; terrain add "
              f"{b.get('terrain_add_s', 0):.2f} -> {a.get('terrain_add_s', 0):.2f} s wall "
              f"({b.get('terrain_add_cpu_s', 0):.2f} -> {a.get('terrain_add_cpu_s', 0):.2f} CPU-s, "
              f"{b.get('terrain_add_cpu_s', 0) / max(a.get('terrain_add_cpu_s', 0), 1e-9):.1f}x); start-up per shard "
              f"{b['startup_s']:.1f} -> {a['startup_s']:.1f} s; start-up share of the 100-frame flyover "
              f"{n_shards * b['startup_s'] / b['flyover_wall_s_model']:.1%} -> "
              f"{n_shards * a['startup_s'] / a['flyover_wall_s_model']:.1%}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
