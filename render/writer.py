"""Dataset files of SPEC §5 from a FramePlan (bpy-free): static tables, COCO, metadata, checksums.

Everything written here is a deterministic function of the plan and of the frame/mask files, so a
dataset rendered in shards into one folder is byte-identical (apart from ``created_at`` in
``metadata.json``) to one rendered in a single run.
"""

from __future__ import annotations

import hashlib
import io
import json
import platform
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from vsaa.conventions import CONVENTIONS
from vsaa.dataset import (
    FORMAT_VERSION,
    atomic_write_bytes,
    atomic_write_text,
    frame_name,
    sha256_file,
    write_metadata,
)

__all__ = [
    "MANIFEST",
    "all_frames_done",
    "check_or_write_manifest",
    "checksum_paths",
    "finalise_metadata",
    "frame_done",
    "png_bytes",
    "run_signature",
    "write_coco",
    "write_frame",
    "write_static_files",
]

MANIFEST = "render_manifest.json"
SCENE_INFO = "render_scene.json"


def _csv_text(df: pd.DataFrame) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.17g", lineterminator="\n")
    return buf.getvalue()


def run_signature(resolved_scenario: dict, renderer: dict) -> str:
    """SHA-256 of what determines the pixels: the resolved scenario and the renderer settings."""
    # Cycles CPU output is bit-identical for any thread count (SPEC §4), so threads do not split runs:
    # shards rendered with different --threads may share a folder.
    scen = json.loads(json.dumps(resolved_scenario, default=str))
    scen.get("render", {}).pop("threads", None)
    rend = {k: v for k, v in renderer.items() if k != "threads"}
    blob = json.dumps({"scenario": scen, "renderer": rend}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def check_or_write_manifest(out: Path, signature: str, info: dict) -> None:
    """Refuse to mix runs of different scenarios/settings in one folder (shards must agree)."""
    p = out / MANIFEST
    if p.is_file():
        old = json.loads(p.read_text())
        if old.get("signature") != signature:
            raise ValueError(f"--out: {out} holds frames of another scenario or other render settings "
                             f"(signature {old.get('signature', '?')[:12]} != {signature[:12]}); use an empty "
                             "folder, or the same scenario and options to resume")
        return
    atomic_write_text(p, json.dumps({"signature": signature, **info}, indent=1, sort_keys=True) + "\n")


def write_static_files(out: Path, plan) -> None:
    """groundtruth.csv (and .parquet if pyarrow exists) and targets.csv, from the float64 plan."""
    out.mkdir(parents=True, exist_ok=True)
    gt = plan.groundtruth
    text = _csv_text(gt)
    p = out / "groundtruth.csv"
    if not p.is_file() or p.read_text() != text:
        atomic_write_text(p, text)
    if plan.targets_px is not None:
        tp = plan.targets_px.copy()
        tp["frame"] = tp["frame"].astype(int)
        tp["target_id"] = tp["target_id"].astype(int)
        t2 = _csv_text(tp[["frame", "target_id", "u", "v"]])
        p = out / "targets.csv"
        if not p.is_file() or p.read_text() != t2:
            atomic_write_text(p, t2)
        t3 = _csv_text(plan.targets)
        p = out / "targets_world.csv"
        if not p.is_file() or p.read_text() != t3:
            atomic_write_text(p, t3)


def frame_done(out: Path, frame: int) -> bool:
    return (out / "frames" / frame_name(frame)).is_file() and (out / "masks" / frame_name(frame)).is_file()


def png_bytes(img: np.ndarray) -> bytes:
    """Deterministic PNG encoding (OpenCV, fixed compression); RGB (H, W, 3) or grey (H, W)."""
    import cv2

    arr = img[..., ::-1] if img.ndim == 3 else img
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(arr), [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_frame(out: Path, frame: int, rgb8: np.ndarray, mask: np.ndarray) -> None:
    """Mask first, then frame, each atomically: a frame file implies its mask exists."""
    atomic_write_bytes(out / "masks" / frame_name(frame), png_bytes(mask))
    atomic_write_bytes(out / "frames" / frame_name(frame), png_bytes(rgb8))


def all_frames_done(out: Path, frames) -> bool:
    return all(frame_done(out, int(f)) for f in frames)


def write_coco(out: Path, plan, kind: str) -> None:
    """COCO keypoints (left_wingtip, right_wingtip) from the ground truth and the masks.

    Visibility: 2 = tip in the image and on the silhouette (mask within 2 px), 1 = in the image but
    hidden (no intruder pixel within 2 px, e.g. behind terrain), 0 = outside the image or behind the
    camera (coordinates 0). Pixel coordinates follow the dataset convention (integer = pixel centre),
    not COCO's corner convention; ``info.pixel_convention`` says so.
    """
    import cv2

    cam = plan.camera
    gt = plan.groundtruth
    images, anns = [], []
    for row in gt.itertuples(index=False):
        f = int(row.frame)
        images.append({"id": f, "file_name": f"frames/{frame_name(f)}", "width": cam.width_px,
                       "height": cam.height_px})
        if kind not in ("encounter", "sweep"):
            continue
        mask = cv2.imread(str(out / "masks" / frame_name(f)), cv2.IMREAD_UNCHANGED)
        ys, xs = np.nonzero(mask > 0)
        kps = []
        nvis = 0
        for side in ("left", "right"):
            u, v = getattr(row, f"{side}_u"), getattr(row, f"{side}_v")
            vis_img = bool(getattr(row, f"{side}_visible")) and np.isfinite(u) and np.isfinite(v)
            if not vis_img:
                kps += [0.0, 0.0, 0]
                continue
            near = len(xs) > 0 and np.min((xs - u) ** 2 + (ys - v) ** 2) <= 4.0
            kps += [float(u), float(v), 2 if near else 1]
            nvis += 1
        if len(xs) == 0 and nvis == 0:
            continue
        bbox = ([float(xs.min() - 0.5), float(ys.min() - 0.5), float(xs.max() - xs.min() + 1),
                 float(ys.max() - ys.min() + 1)] if len(xs) else [0.0, 0.0, 0.0, 0.0])
        anns.append({"id": len(anns) + 1, "image_id": f, "category_id": 1, "keypoints": kps,
                     "num_keypoints": nvis, "bbox": bbox, "area": float(len(xs)), "iscrowd": 0})
    coco = {"info": {"description": f"vsaa {kind} dataset", "version": FORMAT_VERSION,
                     "pixel_convention": CONVENTIONS["pixels"]},
            "images": images, "annotations": anns,
            "categories": [{"id": 1, "name": "intruder", "supercategory": "aircraft",
                            "keypoints": ["left_wingtip", "right_wingtip"], "skeleton": [[1, 2]]}]}
    atomic_write_text(out / "annotations.coco.json", json.dumps(coco, indent=1) + "\n")


def checksum_paths(out: Path) -> list:
    """Relative paths covered by the checksum list (everything but metadata.json, labels/, temp files)."""
    paths = []
    for p in sorted(out.rglob("*")):
        if not p.is_file():
            continue
        rel = p.relative_to(out).as_posix()
        if rel == "metadata.json" or rel.startswith("labels/") or p.name.startswith(".") or rel in (MANIFEST, SCENE_INFO):
            continue
        paths.append(rel)
    return paths


def _git_commit() -> str:
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False,
                           cwd=Path(__file__).resolve().parent)
        return r.stdout.strip() if r.returncode == 0 and r.stdout.strip() else "unknown (no commit)"
    except Exception:  # noqa: BLE001 - git missing is fine
        return "unknown (git not available)"


def _versions() -> dict:
    import cv2

    import vsaa

    v = {"vsaa": getattr(vsaa, "__version__", "?"), "python": sys.version.split()[0],
         "numpy": np.__version__, "opencv": cv2.__version__, "pandas": pd.__version__,
         "platform": platform.platform()}
    try:
        from importlib.metadata import version

        v["bpy"] = version("bpy")
    except Exception:  # noqa: BLE001
        v["bpy"] = "?"
    return v


def finalise_metadata(out: Path, plan, scenario_resolved: dict, renderer: dict, extra: dict) -> dict:
    """metadata.json with checksums; written once every frame exists."""
    from vsaa.dataset import poses_to_json

    checks = {rel: sha256_file(out / rel) for rel in checksum_paths(out)}
    gt_hash = checks.get("groundtruth.csv", "")[:12]
    meta = {
        "format_version": FORMAT_VERSION,
        "dataset_id": f"{scenario_resolved['name']}-s{scenario_resolved['seed']}-{gt_hash}",
        "kind": scenario_resolved["kind"],
        "scenario": scenario_resolved,
        "seed": scenario_resolved["seed"],
        "n_frames": int(plan.n_frames),
        "camera": plan.camera.to_dict(),
        "mount": {k: float(v) for k, v in getattr(plan.mount, "__dict__", {}).items()
                  if isinstance(v, (int, float))},
        "conventions": CONVENTIONS,
        "renderer": renderer,
        "versions": _versions(),
        "git_commit": _git_commit(),
        "created_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "checksums": {"algorithm": "sha256", "files": checks},
        "cam_from_world": poses_to_json(plan.cam_from_world),
        **extra,
    }
    if plan.intruder_world_from_body is not None:
        meta["intruder_world_from_body"] = poses_to_json(plan.intruder_world_from_body)
    write_metadata(out, meta)
    return meta
