"""Samples where they matter (issue 15 item 2): time per frame and SSIM against a 1024-spp reference of
today's default Cycles settings and of the alternatives, measured in one run.

    .venv/bin/python bench/bench_sampling.py [--json PATH] [--methods ...] [--reps 1]

What is measured (one Blender scene, the FlightGear world and FlightGear's Cessna 172P):
``datasets/tiny-encounter.toml`` -- the hd1080_50 camera at ``camera.scale = 0.25`` (480x270), the
intruder 140 m away so that it spans tens of pixels (~200-300 mask pixels, 0.2 % of the frame) -- with
today's default ``[render]`` settings restored (16 samples, adaptive threshold 0.05, OIDN fast). Frame 1
is the *tuning* frame (the candidate settings were chosen on it), frame 3 is *held out* (judged only).

Quality is SSIM (``skimage.metrics.structural_similarity``, RGB, data range 1) of the rendered image
(display-referred 16-bit, before the camera model adds sensor noise) against a reference rendered with
no adaptive sampling and no denoiser: the intruder's region (ground-truth projection of its body box + 4 px)
at 1024 spp through a render border, the whole frame at 1024 spp too (~10 CPU-minutes per 480x270 frame,
rendered once). References are cached under ``reports/bench-sampling/`` keyed by everything that shapes
them (scenario, frame, samples, region, Blender's version, the scene-building sources and a digest of every
mesh's data as built, so that a faster mesh builder that writes the same mesh keeps the cache); delete the
folder to redo them.

Time per frame = CPU seconds of this process's threads during the render call(s) on a warm scene
(persistent data, built once; wall seconds beside them), the methods interleaved frame by frame so that the
shared machine's load hits them alike. Whole-frame SSIM is also given per band (the SSIM map's mean over
the sky, where the default's mist is 1, and over the terrain). Targets (issue 15):
time ratio default / method >= 3x, intruder-region SSIM >= the default's, whole-frame SSIM >= 0.98. The
two-pass frame's mask is also compared with a single-pass frame at the region's settings (must be equal).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SCENARIO = ROOT / "datasets" / "tiny-encounter.toml"
TUNE_FRAMES = (1,)
JUDGE_FRAMES = (3,)
REF_SAMPLES = 1024
REF_WHOLE_SAMPLES = {1: 1024, 3: 1024}
SSIM_MARGIN_PX = 4.0
CACHE = ROOT / "reports" / "bench-sampling"
# Sources that shape a reference image (besides the scenario, the Cycles settings and Blender's version).
# render/meshes.py is not among them: the meshes it builds are keyed by their data (_mesh_digest).
SCENE_SOURCES = ["render/world.py", "render/terrain_fg.py", "render/intruder.py", "render/sky.py",
                 "render/blender_camera.py", "render/camera_params.py", "render/poses.py", "render/scene.py"]

# name -> dict(kind='single'|'two_pass', ...). 'default' is today's RenderSettings default. Two-pass 'bg'/'fg':
# render.sampling.PassSettings fields (samples, adaptive threshold, denoiser[, bounces, pattern]).
METHODS = {
    "default": {"kind": "single", "samples": 16, "adaptive_threshold": 0.05, "denoise": "fast"},
    "adaptive_0.2_min2": {"kind": "single", "samples": 16, "adaptive_threshold": 0.2, "min_samples": 2,
                          "denoise": "fast"},
    "4spp_oidn_accurate": {"kind": "single", "samples": 4, "adaptive_threshold": 0.0, "denoise": "accurate"},
    "default_bounces_1": {"kind": "single", "samples": 16, "adaptive_threshold": 0.05, "denoise": "fast",
                          "bounces": 1},
    "two_pass_2spp+16": {"kind": "two_pass", "bg": (2, 0.0, "accurate"), "fg": (16, 0.05, "fast"), "margin_px": 8.0},
    "two_pass_2spp_fast+16": {"kind": "two_pass", "bg": (2, 0.0, "fast"), "fg": (16, 0.05, "fast"), "margin_px": 8.0},
    "two_pass_1spp_fast+16": {"kind": "two_pass", "bg": (1, 0.0, "fast"), "fg": (16, 0.05, "fast"), "margin_px": 8.0},
    "24spp_oidn_fast": {"kind": "single", "samples": 24, "adaptive_threshold": 0.05, "denoise": "fast"},
    "32spp_oidn_fast": {"kind": "single", "samples": 32, "adaptive_threshold": 0.05, "denoise": "fast"},
    "16spp_oidn_fast_prefilter": {"kind": "single", "samples": 16, "adaptive_threshold": 0.05,
                                  "denoise": "fast_prefilter"},
    "two_pass_2spp_pf+16": {"kind": "two_pass", "bg": (2, 0.0, "fast_prefilter"), "fg": (16, 0.05, "fast"),
                            "margin_px": 8.0},
    "two_pass_1spp_pf+16": {"kind": "two_pass", "bg": (1, 0.0, "fast_prefilter"), "fg": (16, 0.05, "fast"),
                            "margin_px": 8.0},
    # the denoiser's knobs (quality, guide prefilter, guide passes; render/README.md "Readings")
    "16spp_no_denoise": {"kind": "single", "samples": 16, "adaptive_threshold": 0.05, "denoise": "none"},
    "16spp_oidn_high": {"kind": "single", "samples": 16, "adaptive_threshold": 0.05, "denoise": "fast",
                        "oidn": ("HIGH", "NONE", "RGB_ALBEDO_NORMAL")},
    "16spp_oidn_balanced": {"kind": "single", "samples": 16, "adaptive_threshold": 0.05, "denoise": "fast",
                            "oidn": ("BALANCED", "NONE", "RGB_ALBEDO_NORMAL")},
    "16spp_oidn_fast_albedo_only": {"kind": "single", "samples": 16, "adaptive_threshold": 0.05, "denoise": "fast",
                                    "oidn": ("FAST", "NONE", "RGB_ALBEDO")},
    "2spp_oidn_high": {"kind": "single", "samples": 2, "adaptive_threshold": 0.0, "denoise": "fast",
                       "oidn": ("HIGH", "NONE", "RGB_ALBEDO_NORMAL")},
    "2spp_oidn_fast_prefilter": {"kind": "single", "samples": 2, "adaptive_threshold": 0.0,
                                 "denoise": "fast_prefilter"},
    "2spp_oidn_fast_prefilter_accurate": {"kind": "single", "samples": 2, "adaptive_threshold": 0.0,
                                          "denoise": "fast", "oidn": ("FAST", "ACCURATE", "RGB_ALBEDO_NORMAL")},
    "two_pass_4spp+16": {"kind": "two_pass", "bg": (4, 0.0, "accurate"), "fg": (16, 0.05, "fast"), "margin_px": 8.0},
    "two_pass_4spp_blue+16": {"kind": "two_pass", "bg": (4, 0.0, "accurate", None, "BLUE_NOISE"),
                              "fg": (16, 0.05, "fast"), "margin_px": 8.0},
    "two_pass_4spp_b1+16": {"kind": "two_pass", "bg": (4, 0.0, "accurate", 1), "fg": (16, 0.05, "fast"),
                            "margin_px": 8.0},
}


# what `make bench-sampling` runs (the others: --methods; each 16-spp method costs ~10 CPU-s per frame;
# adaptive_0.2_min2 and default_bounces_1 gave the default's image at its cost in the run of 2026-12-15 08:25)
# (and 4spp_oidn_accurate, two_pass_2spp+16: OIDN accurate costs ~6 samples' CPU, whole SSIM 0.947 / 0.921 then)
DEFAULT_METHODS = ["default", "16spp_oidn_fast_prefilter", "24spp_oidn_fast", "32spp_oidn_fast",
                   "two_pass_2spp_fast+16", "two_pass_1spp_fast+16", "two_pass_2spp_pf+16", "two_pass_1spp_pf+16"]


def _scenario():
    from vsaa.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    return sc.with_overrides(render={"samples": 16, "adaptive_sampling": True, "denoise": "fast"})


def _set_bounces(c, bounces):
    if bounces is None:  # RenderSettings' light paths
        c.max_bounces, c.diffuse_bounces, c.glossy_bounces, c.transmission_bounces = 4, 2, 2, 4
    else:
        c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = int(bounces)


def _single(bs, m):
    from render.settings import apply_pass_sampling

    c = bs.scene.cycles
    apply_pass_sampling(c, m["samples"], m["adaptive_threshold"], m["denoise"])
    if "oidn" in m:  # OIDN quality, guide prefilter, guide passes beyond render.settings' modes
        c.denoising_quality, c.denoising_prefilter, c.denoising_input_passes = m["oidn"]
    c.adaptive_min_samples = int(m.get("min_samples", 0))
    _set_bounces(c, m.get("bounces"))
    try:
        return bs.render()
    finally:
        c.adaptive_min_samples = 0
        c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
        _set_bounces(c, None)


def _cpu_s():
    """CPU seconds of this process and its threads (Cycles renders in-process)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _two_pass(bs, m, region):
    from render.sampling import PassSettings, render_two_pass

    return render_two_pass(bs, region, PassSettings(*m["bg"]), PassSettings(*m["fg"]))


def _body_box(bs):
    v = np.array([tuple(p) for p in bs._intruder.bound_box], np.float64)
    return np.stack([v.min(0), v.max(0)])


def _mesh_digest() -> str:
    """sha256 of every mesh datablock's geometry, corners, UVs, materials and shading, as Blender holds it."""
    import bpy

    h = hashlib.sha256()
    for me in sorted(bpy.data.meshes, key=lambda m: m.name):
        h.update(json.dumps([me.name, len(me.vertices), len(me.loops), len(me.polygons),
                             [m.name if m else None for m in me.materials]]).encode())
        for coll, attr, dtype, width in ((me.vertices, "co", np.float32, 3), (me.loops, "vertex_index", np.int32, 1),
                                         (me.polygons, "loop_start", np.int32, 1),
                                         (me.polygons, "loop_total", np.int32, 1),
                                         (me.polygons, "material_index", np.int32, 1),
                                         (me.polygons, "use_smooth", bool, 1)):
            a = np.empty(len(coll) * width, dtype)
            coll.foreach_get(attr, a)
            h.update(a.tobytes())
        for layer in me.uv_layers:
            a = np.empty(len(me.loops) * 2, np.float32)
            layer.data.foreach_get("uv", a)
            h.update(layer.name.encode() + a.tobytes())
    return h.hexdigest()


_MESH_DIGEST: list = []


def _ref_key(sc, frame, samples, region) -> str:
    import bpy

    if not _MESH_DIGEST:
        _MESH_DIGEST.append(_mesh_digest())

    h = hashlib.sha256()
    res = sc.resolved()
    for k in ("strategy", "region_samples", "region_denoise", "region_margin_px"):  # two-pass only, not the ref's
        res.get("render", {}).pop(k, None)
    h.update(json.dumps(res, sort_keys=True, default=str).encode())
    h.update(json.dumps([frame, samples, None if region is None else [region.x0, region.y0, region.x1, region.y1],
                         bpy.app.version_string]).encode())
    for s in SCENE_SOURCES:
        h.update((ROOT / s).read_bytes())
    h.update(_MESH_DIGEST[0].encode())
    return h.hexdigest()[:20]


def _reference(bs, sc, frame, samples, region):
    """1024-spp (or ``samples``) reference rgb16, no adaptive sampling, no denoiser; cached on disk."""
    from render.sampling import set_border
    from render.settings import apply_pass_sampling

    path = CACHE / f"ref_f{frame}_{samples}spp_{'region' if region is not None else 'whole'}_" \
                   f"{_ref_key(sc, frame, samples, region)}.npz"
    if path.is_file():
        return np.load(path)["rgb"], 0.0
    apply_pass_sampling(bs.scene.cycles, samples, 0.0, "none")
    set_border(bs.scene, region)
    t = time.perf_counter()
    try:
        rgb, _, _ = bs.render()
    finally:
        set_border(bs.scene, None)
    dt = time.perf_counter() - t
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, rgb=rgb)
    return rgb, dt


def _ssim(a16, b16, bands=None):
    """SSIM of two rgb16 images; with ``bands`` ({name: (H, W) bool}) also the SSIM map's mean per band."""
    from skimage.metrics import structural_similarity

    a = a16.astype(np.float64) / 65535.0
    b = b16.astype(np.float64) / 65535.0
    if bands is None:
        return float(structural_similarity(a, b, channel_axis=2, data_range=1.0))
    m, full = structural_similarity(a, b, channel_axis=2, data_range=1.0, full=True)
    full = full.mean(axis=2)
    return float(m), {k: float(full[v].mean()) if v.any() else float("nan") for k, v in bands.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", default=DEFAULT_METHODS, choices=list(METHODS))
    ap.add_argument("--reps", type=int, default=1, help="timed renders per method and frame")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if "default" not in args.methods:
        args.methods = ["default", *args.methods]
    import bpy

    from render.engine import build_scene, renderer_settings
    from render.sampling import intruder_region
    from vsaa.scenario import plan_frames

    sc = _scenario()
    plan = plan_frames(sc)
    t0 = time.perf_counter()
    bs, _ = build_scene(sc, plan, renderer_settings(sc))
    build_s = time.perf_counter() - t0
    box = _body_box(bs)
    frames = list(TUNE_FRAMES) + list(JUDGE_FRAMES)
    times = {m: [] for m in args.methods}
    cpu = {m: [] for m in args.methods}
    (CACHE / "images").mkdir(parents=True, exist_ok=True)
    ssim_r = {m: {} for m in args.methods}
    ssim_w = {m: {} for m in args.methods}
    ssim_b = {m: {} for m in args.methods}
    masks = {}
    ref_s = {}
    try:
        for f in frames:
            bs.scene.cycles.seed = (int(renderer_settings(sc)["seed"]) + f) % 2 ** 31
            bs.set_pose(plan.cam_from_world[f], plan.intruder_world_from_body[f])
            r_ssim = intruder_region(plan.camera, plan.cam_from_world[f], plan.intruder_world_from_body[f], box,
                                     margin_px=SSIM_MARGIN_PX)
            ref_reg, ref_s[f"f{f}_region_{REF_SAMPLES}"] = _reference(bs, sc, f, REF_SAMPLES, r_ssim)
            ref_whole, ref_s[f"f{f}_whole_{REF_WHOLE_SAMPLES[f]}"] = _reference(bs, sc, f, REF_WHOLE_SAMPLES[f], None)
            if f == frames[0]:  # warm-up: the first render builds the BVH and loads the textures
                _single(bs, {"samples": 1, "adaptive_threshold": 0.0, "denoise": "fast"})
            for m in args.methods:
                spec = METHODS[m]
                for _ in range(args.reps):
                    t, c0 = time.perf_counter(), _cpu_s()
                    if spec["kind"] == "single":
                        rgb, index, mist = _single(bs, spec)
                    else:
                        reg = intruder_region(plan.camera, plan.cam_from_world[f], plan.intruder_world_from_body[f],
                                              box, margin_px=spec["margin_px"])
                        rgb, index, mist = _two_pass(bs, spec, reg)
                    times[m].append(time.perf_counter() - t)
                    cpu[m].append(_cpu_s() - c0)
                if m == "default":  # image bands from the default's mist: sky (no surface hit) and terrain
                    bands = {"sky": mist > 0.999, "terrain": mist <= 0.999}
                np.savez_compressed(CACHE / "images" / f"f{f}_{m}.npz", rgb=rgb, mask=index == 1)
                sl = r_ssim.slices
                ssim_r[m][f] = _ssim(rgb[sl], ref_reg[sl])
                ssim_w[m][f], ssim_b[m][f] = _ssim(rgb, ref_whole, bands)
                masks[(m, f)] = index == 1
                print(f"frame {f} {m}: {times[m][-1]:.2f} s wall, {cpu[m][-1]:.2f} CPU-s, region SSIM {ssim_r[m][f]:.4f}, "
                      f"whole SSIM {ssim_w[m][f]:.4f} (sky {ssim_b[m][f]['sky']:.4f}, terrain "
                      f"{ssim_b[m][f]['terrain']:.4f})", flush=True)
    finally:
        bs.close()
    base_t = float(np.mean(times["default"]))
    base_c = float(np.mean(cpu["default"]))
    rows = {}
    print(f"\nbpy {bpy.app.version_string}, 480x270 (hd1080_50 x 0.25), scene build {build_s:.1f} s once; "
          f"references (s, 0 = cached): {json.dumps({k: round(v, 1) for k, v in ref_s.items()})}")
    print("Speed-up = CPU-seconds of the default / of the method (this process's threads; the wall-clock ratio "
          "beside it is at the mercy of the other jobs on the machine).")
    print("\n| method | CPU-s/frame | wall s/frame | speed-up CPU (wall) vs default, target >= 3x | region SSIM tune / "
          "held-out, target >= default | whole SSIM tune / held-out, target >= 0.98 | sky / terrain SSIM, "
          "held-out | mask == single pass |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for m in args.methods:
        t, c = float(np.mean(times[m])), float(np.mean(cpu[m]))
        rt, rj = ssim_r[m][TUNE_FRAMES[0]], ssim_r[m][JUDGE_FRAMES[0]]
        wt, wj = ssim_w[m][TUNE_FRAMES[0]], ssim_w[m][JUDGE_FRAMES[0]]
        ok_r = all(ssim_r[m][f] >= ssim_r["default"][f] - 1e-12 for f in frames)
        spec = METHODS[m]
        same = "-"
        if spec["kind"] == "two_pass":
            same = ("yes" if all(np.array_equal(masks[(m, f)], masks[("default", f)]) for f in frames) else "NO") \
                if tuple(spec["fg"]) == (16, 0.05, "fast") else "n/a (region settings are not the default's)"
        rows[m] = {"spec": spec, "cpu_s_per_frame": c, "wall_s_per_frame": t, "speedup_cpu": base_c / c,
                   "speedup_wall": base_t / t, "region_ssim": ssim_r[m], "whole_ssim": ssim_w[m],
                   "band_ssim": ssim_b[m],
                   "mask_equal_single_pass": same, "times_s": times[m], "cpu_s": cpu[m]}
        print(f"| {m} | {c:.2f} | {t:.2f} | {base_c / c:.2f}x ({base_t / t:.2f}x) {'ok' if base_c / c >= 3 else 'MISS'} "
              f"| {rt:.4f} / {rj:.4f} {'ok' if ok_r else 'MISS'} | {wt:.4f} / {wj:.4f} "
              f"{'ok' if min(wt, wj) >= 0.98 else 'MISS'} | {ssim_b[m][JUDGE_FRAMES[0]]['sky']:.4f} / "
              f"{ssim_b[m][JUDGE_FRAMES[0]]['terrain']:.4f} | {same} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"build_s": build_s, "reference_s": ref_s, "results": rows},
                                              indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
