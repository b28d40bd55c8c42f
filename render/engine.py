"""Render a dataset from a scenario: one Blender scene per run, frames resumable and shardable.

``render_dataset`` builds the scene once (sky, terrain, intruder or calibration targets), then for each
missing frame of the requested range sets the float64 poses of the plan (floating origin at the
camera), renders with Cycles, applies the camera model and writes mask and frame atomically. Static
files (groundtruth.csv, targets.csv) are written from the plan; metadata.json, checksums and the COCO
export are finalised once every frame of the plan exists, whichever run completes the set.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsaa.codehash import render_code_version
from vsaa.dataset import remove_stale_temp_files
from vsaa.scenario import Scenario, plan_frames

from . import writer
from .postprocess import CameraModel, apply_camera_model
from .sampling import intruder_region, render_two_pass

__all__ = [
    "RenderOverrides",
    "RenderResult",
    "apply_overrides",
    "parse_frame_range",
    "render_dataset",
    "renderer_settings",
]

log = logging.getLogger("vsaa.render")


@dataclass(frozen=True, kw_only=True)
class RenderOverrides:
    """Command-line overrides of a scenario (None = keep the scenario's value)."""

    samples: int | None = None
    resolution_scale: float | None = None
    device: str | None = None
    seed: int | None = None
    threads: int | None = None


def apply_overrides(sc: Scenario, ov: RenderOverrides) -> Scenario:
    """A revalidated scenario with the overrides applied (recorded as the resolved scenario)."""
    kw = {}
    if ov.samples is not None:
        kw.setdefault("render", {})["samples"] = int(ov.samples)
    if ov.device is not None:
        if ov.device not in ("cpu", "gpu"):
            raise ValueError(f"--device: {ov.device!r} is not allowed; expected cpu|gpu")
        kw.setdefault("render", {})["device"] = ov.device
    if ov.resolution_scale is not None:
        if not 0 < ov.resolution_scale <= 4:
            raise ValueError(f"--resolution-scale: {ov.resolution_scale!r} is not allowed; expected 0 < s <= 4")
        kw["camera"] = {"scale": float(sc.camera.scale) * float(ov.resolution_scale)}
    if ov.seed is not None:
        kw["seed"] = int(ov.seed)
    if ov.threads is not None:
        if ov.threads < 0:
            raise ValueError(f"--threads: {ov.threads!r} is not allowed; expected >= 0 (0 = all cores)")
        kw.setdefault("render", {})["threads"] = int(ov.threads)
    return sc.with_overrides(**kw) if kw else sc


def parse_frame_range(text: str | None, n_frames: int) -> range:
    """``A:B`` (B exclusive, either side may be empty) -> range; None -> all frames."""
    if text is None or text == "":
        return range(n_frames)
    if ":" not in text:
        raise ValueError(f"--frames: {text!r} is not allowed; expected A:B (B exclusive), e.g. 0:10")
    a, b = text.split(":", 1)
    try:
        a = int(a) if a.strip() else 0
        b = int(b) if b.strip() else n_frames
    except ValueError:
        raise ValueError(f"--frames: {text!r} is not allowed; A and B must be integers") from None
    if not (0 <= a <= b <= n_frames):
        raise ValueError(f"--frames: {text!r} is not allowed; expected 0 <= A <= B <= {n_frames}")
    return range(a, b)


_DENOISE = {"none": "none", "fast": "fast", "fast_prefilter": "fast_prefilter", "oidn": "accurate"}  # scenario -> Cycles


def renderer_settings(sc: Scenario) -> dict:
    """The render settings derived from a scenario (what the pixels depend on besides the plan)."""
    r = sc.render
    out = {
        "engine": "CYCLES", "device": r.device, "samples": r.samples,
        "adaptive_threshold": 0.05 if r.adaptive_sampling else 0.0,
        "denoise": _DENOISE[r.denoise],
        "seed": r.seed if r.seed is not None else sc.seed, "seed_per_frame": "seed + frame",
        "threads": r.threads, "persistent_data": True, "view_transform": "AgX", "display": "sRGB",
        "max_bounces": 4, "filter_width_px": 1.5, "pass_for_masks": "Object Index (not anti-aliased)",
        "floating_origin": "camera centre per frame",
    }
    if r.strategy == "two_pass":  # only then: single-pass datasets keep their recorded settings
        out.update({"strategy": "two_pass", "region_samples": r.region_samples,
                    "region_adaptive_threshold": 0.05 if r.adaptive_sampling else 0.0,
                    "region_denoise": _DENOISE[r.region_denoise],
                    "region_margin_px": float(r.region_margin_px),
                    "region": "ground-truth projection of the intruder's body box + margin, render border"})
    return out


def _camera_model(sc: Scenario) -> CameraModel:
    pp = sc.postprocess
    return CameraModel(enabled=pp.enabled, full_well_e=pp.full_well_e, read_noise_e=pp.read_noise_e,
                       vignetting=pp.vignetting, haze=sc.scene.haze, jpeg_quality=pp.jpeg_quality)


def _motion_blur_px(plan, i: int, shutter_s: float):
    """Image motion (du, dv) of the principal ray during the shutter, from the 100 Hz trajectory."""
    own = plan.own
    if own is None or plan.sample_index is None:
        return None
    k = int(plan.sample_index[i])
    k2 = min(k + 1, len(own) - 1)
    if k2 == k:
        return None
    dt = own.t_s[k2] - own.t_s[k]
    c1 = plan.cam_from_world[i]
    c2 = own.cam_from_world(k2, plan.mount)
    far = c1.inverse().apply(np.array([0.0, 0.0, 1e6]))
    uv = plan.camera.project_world(far, c2).uv[0]
    d = (uv - np.array([plan.camera.cx, plan.camera.cy])) * (shutter_s / dt)
    return (float(d[0]), float(d[1]))


@dataclass(frozen=True)
class RenderResult:
    """What a render run did."""

    out: Path
    rendered: list
    skipped: list
    complete: bool
    seconds: float
    seconds_per_frame: float


def build_scene(sc: Scenario, plan, settings_dict: dict):
    """Create the one Blender scene of a run (imports bpy); its content is :func:`render.world.build_world`."""
    from .scene import BlenderScene, RenderSettings
    from .world import build_world

    rs = RenderSettings(samples=settings_dict["samples"], adaptive_threshold=settings_dict["adaptive_threshold"],
                        denoise=settings_dict["denoise"], device=settings_dict["device"],
                        seed=int(settings_dict["seed"]), threads=settings_dict["threads"],
                        max_bounces=settings_dict["max_bounces"], filter_width_px=settings_dict["filter_width_px"])
    bs = BlenderScene(plan.camera, rs)
    try:
        info = build_world(bs, sc, plan)
    except BaseException:
        bs.close()
        raise
    return bs, info


def render_dataset(sc: Scenario, out, frames: str | None = None, progress: bool = True,
                   max_frames: int | None = None) -> RenderResult:
    """Render (the missing frames of) a dataset.

    Parameters
    ----------
    sc : Scenario
        With overrides already applied (:func:`apply_overrides`).
    out : path
        Dataset folder; created if needed. Reusing it resumes.
    frames : str or None
        ``A:B`` shard of the frame indices (B exclusive); None = all.
    progress : bool
        Show a tqdm progress bar (frames done / total, rate, ETA) on stderr.
    max_frames : int or None
        Stop after rendering this many frames (tests use it to simulate an interrupted run).

    Returns
    -------
    RenderResult
    """
    out = Path(out)
    t0 = time.perf_counter()
    plan = plan_frames(sc)
    todo_range = parse_frame_range(frames, plan.n_frames)
    resolved = sc.resolved()
    settings = renderer_settings(sc)
    signature = writer.run_signature(resolved, settings)
    writer.check_dataset_identity(out, resolved, settings, writer.groundtruth_text(plan))  # before any write
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(out)  # left by killed runs; a live writer's are tagged with its pid and kept
    writer.check_or_write_manifest(out, signature, {"scenario_name": sc.name, "n_frames": plan.n_frames},
                                   resolved, settings, render_code_version())
    writer.write_static_files(out, plan)
    todo = [i for i in todo_range if not writer.frame_done(out, i)]
    skipped = [i for i in todo_range if i not in set(todo)]
    if max_frames is not None:
        todo = todo[:max_frames]
    cam_model = _camera_model(sc)
    rendered = []
    info = {}
    if todo:
        bs, info = build_scene(sc, plan, settings)
        writer.atomic_write_text(out / writer.SCENE_INFO, json.dumps(info, indent=1, sort_keys=True,
                                                                       default=float) + "\n")
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(todo_range), initial=len(skipped), unit="frame", disable=not progress,
                       desc=f"render {sc.name}", dynamic_ncols=True,
                       bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}]")
            base_seed = int(settings["seed"])
            two_pass = _two_pass_setup(bs, settings)
            for i in todo:
                bs.scene.cycles.seed = (base_seed + i) % (2 ** 31)
                iwb = None if plan.intruder_world_from_body is None else plan.intruder_world_from_body[i]
                bs.set_pose(plan.cam_from_world[i], iwb)
                if two_pass is not None and iwb is not None:
                    region = intruder_region(plan.camera, plan.cam_from_world[i], iwb, two_pass["box"],
                                             margin_px=settings["region_margin_px"])
                    rgb16, index, mist = render_two_pass(bs, region, two_pass["bg"], two_pass["fg"])
                else:
                    rgb16, index, mist = bs.render()
                mb = (_motion_blur_px(plan, i, sc.postprocess.shutter_s) if sc.postprocess.motion_blur else None)
                model = cam_model if mb is None else CameraModel(**{**cam_model.__dict__, "motion_blur_px": mb})
                rng = np.random.default_rng([int(sc.seed), int(i), 7])
                rgb8 = apply_camera_model(rgb16, mist, model, rng)
                if sc.kind == "calibration":
                    mx = int(index.max())
                    mask = index.astype(np.uint8 if mx <= 255 else np.uint16)
                else:
                    from .scene import INTRUDER_PASS_INDEX

                    mask = np.where(index == INTRUDER_PASS_INDEX, 255, 0).astype(np.uint8)
                writer.write_frame(out, i, rgb8, mask)
                rendered.append(i)
                bar.update(1)
            bar.close()
        finally:
            bs.close()
    complete = writer.all_frames_done(out, range(plan.n_frames))
    if complete and (rendered or not (out / "metadata.json").is_file()):
        _finalise(out, sc, plan, settings, info)
    dt = time.perf_counter() - t0
    return RenderResult(out, rendered, skipped, complete, dt, dt / max(1, len(rendered)))


def _two_pass_setup(bs, settings: dict):
    """The passes of a two-pass frame (``[render] strategy = "two_pass"``), or None (single pass)."""
    if settings.get("strategy") != "two_pass" or getattr(bs, "_intruder", None) is None:
        return None
    from .sampling import PassSettings, body_box_m

    return {"box": body_box_m(bs._intruder),
            "bg": PassSettings(settings["samples"], settings["adaptive_threshold"], settings["denoise"]),
            "fg": PassSettings(settings["region_samples"], settings["region_adaptive_threshold"],
                               settings["region_denoise"])}


def _finalise(out: Path, sc: Scenario, plan, settings: dict, info: dict):
    writer.write_coco(out, plan, sc.kind)
    extra = {"scene": info, "camera_model": _camera_model(sc).to_dict(),
             "intruder_geometry": None, "blender_camera": None}
    from .camera_params import blender_camera_params

    extra["blender_camera"] = blender_camera_params(plan.camera).to_dict()
    if plan.intruder_world_from_body is not None:
        extra["intruder_geometry"] = {**sc.intruder.aircraft().to_dict(), "model": sc.intruder.model,
                                      "livery": sc.intruder.livery}
    if (out / writer.SCENE_INFO).is_file():  # the same for every shard
        extra["scene"] = json.loads((out / writer.SCENE_INFO).read_text())
    writer.finalise_metadata(out, plan, sc.resolved(), settings, extra)
