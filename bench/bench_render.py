"""Seconds per frame of the renderer: the new world beside the old, and default quality vs a naive
Cycles setup, in the same run.

    .venv/bin/python bench/bench_render.py [--presets hd1080_50 wvga_70] [--frames 3] [--scale 1.0]
                                           [--worlds old new] [--naive-samples 128] [--no-naive]
                                           [--device cpu|gpu]

Worlds: ``new`` = FlightGear's Oahu scenery at PHNL (the default world); ``old`` = the first renderer's
DEM with procedural flat-colour land cover and scatter (``terrain = "dem"``, ``dem_texture =
"procedural"``).

Default quality = the scenario defaults (16 samples max with adaptive sampling at threshold 0.05, OIDN
denoiser in FAST mode without prefilter, persistent data, one scene per run, poses updated per frame).
Naive = 128 samples, no adaptive sampling, no denoiser, no persistent data, the scene rebuilt for every
frame (terrain, textures, objects). Both render the same terrain flyover frames (+ camera model).
Prints a table and the ratio naive / default; ``--json`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


WORLDS = {"old": {"terrain": "dem", "dem_texture": "procedural"},
          "new": {"terrain": "flightgear", "location": "PHNL"}}


def _scenario(preset: str, scale: float, frames: int, device: str, world: str = "new"):
    from vsaa.scenario import parse_scenario

    return parse_scenario({
        "kind": "flyover", "name": f"bench-{preset}-{world}", "seed": 5,
        "camera": {"preset": preset, "scale": scale, "mount_pitch_deg": -10.0},
        "own": {"kind": "sinusoidal", "altitude_m": 150.0, "duration_s": 10.0},
        "frames": {"start_s": 1.0, "step": 10, "count": frames},
        "render": {"device": device}, "scene": WORLDS[world],
    }, source="bench")


def _time_default(sc, n):
    import numpy as np

    from render.engine import _camera_model, build_scene, renderer_settings
    from render.postprocess import apply_camera_model
    from vsaa.scenario import plan_frames

    plan = plan_frames(sc)
    st = renderer_settings(sc)
    t0 = time.perf_counter()
    bs, _ = build_scene(sc, plan, st)
    build = time.perf_counter() - t0
    per = []
    for i in range(n):
        t = time.perf_counter()
        bs.set_pose(plan.cam_from_world[i])
        rgb16, _, mist = bs.render()
        apply_camera_model(rgb16, mist, _camera_model(sc), np.random.default_rng(i))
        per.append(time.perf_counter() - t)
    bs.close()
    total = build + sum(per)
    return {"build_s": build, "frame_s": per, "s_per_frame_incl_build": total / n,
            "s_per_frame_warm": sum(per[1:]) / max(1, n - 1) if n > 1 else per[0]}


def _time_naive(sc, n, samples):
    import numpy as np

    from render.engine import _camera_model, build_scene, renderer_settings
    from render.postprocess import apply_camera_model
    from vsaa.scenario import plan_frames

    plan = plan_frames(sc)
    st = {**renderer_settings(sc), "samples": samples, "adaptive_threshold": 0.0, "denoise": "none"}
    per = []
    for i in range(n):
        t = time.perf_counter()
        bs, _ = build_scene(sc, plan, st)
        bs.scene.render.use_persistent_data = False
        bs.set_pose(plan.cam_from_world[i])
        rgb16, _, mist = bs.render()
        apply_camera_model(rgb16, mist, _camera_model(sc), np.random.default_rng(i))
        bs.close()
        per.append(time.perf_counter() - t)
    return {"frame_s": per, "s_per_frame_incl_build": sum(per) / n}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["hd1080_50", "wvga_70"])
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--scale", type=float, default=1.0, help="resolution scale of the presets")
    ap.add_argument("--naive-samples", type=int, default=128)
    ap.add_argument("--worlds", nargs="+", default=["old", "new"], choices=sorted(WORLDS))
    ap.add_argument("--no-naive", action="store_true", help="skip the naive Cycles setup")
    ap.add_argument("--device", choices=["cpu", "gpu"], default="cpu")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args(argv)
    if args.frames < 1:
        raise SystemExit("--frames: must be >= 1")
    import bpy

    rows = {}
    for p in args.presets:
        for w in args.worlds:
            sc = _scenario(p, args.scale, args.frames, args.device, w)
            d = _time_default(sc, args.frames)
            nv = None if args.no_naive else _time_naive(sc, args.frames, args.naive_samples)
            cam = sc.camera.build()
            r = rows[f"{p}/{w}"] = {"preset": p, "world": w, "size": f"{cam.width_px}x{cam.height_px}",
                                    "default": d, "naive": nv}
            r["ratio_naive_over_default"] = (nv["s_per_frame_incl_build"] / d["s_per_frame_incl_build"]
                                             if nv else None)
            print(f"{p} {cam.width_px}x{cam.height_px} {w} world: default {d['s_per_frame_incl_build']:.2f} s/frame "
                  f"(warm {d['s_per_frame_warm']:.2f}, build {d['build_s']:.1f} s once)"
                  + (f" | naive {nv['s_per_frame_incl_build']:.2f} s/frame | naive/default "
                     f"{r['ratio_naive_over_default']:.1f}x" if nv else ""), flush=True)
    info = {"device": args.device, "frames": args.frames, "scale": args.scale, "bpy": bpy.app.version_string,
            "naive_samples": args.naive_samples, "results": rows}
    print("\n| preset | world | size | default s/frame (incl. one build) | default warm s/frame | new / old warm "
          "| naive s/frame | naive / default |\n| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows.values():
        old = rows.get(f"{r['preset']}/old")
        vs = (f"{r['default']['s_per_frame_warm'] / old['default']['s_per_frame_warm']:.2f}x"
              if old and r["world"] == "new" else "-")
        nv = r["naive"]
        print(f"| {r['preset']} | {r['world']} | {r['size']} | {r['default']['s_per_frame_incl_build']:.2f} | "
              f"{r['default']['s_per_frame_warm']:.2f} | {vs} | "
              f"{nv['s_per_frame_incl_build']:.2f} | {r['ratio_naive_over_default']:.1f}x |" if nv else
              f"| {r['preset']} | {r['world']} | {r['size']} | {r['default']['s_per_frame_incl_build']:.2f} | "
              f"{r['default']['s_per_frame_warm']:.2f} | {vs} | - | - |")
    if args.json:
        Path(args.json).write_text(json.dumps(info, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
