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

from vsaa.codehash import render_code_version
from vsaa.conventions import CONVENTIONS
from vsaa.dataset import (
    FORMAT_VERSION,
    atomic_write_bytes,
    atomic_write_text,
    frame_name,
    sha256_file,
    write_metadata,
)
from vsaa.identity import identity_diff, scenario_difference

from .reproduce import cpu_signature, tables_equivalent

__all__ = [
    "MANIFEST",
    "all_frames_done",
    "check_dataset_identity",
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


def check_or_write_manifest(out: Path, signature: str, info: dict, resolved_scenario: dict | None = None,
                            renderer: dict | None = None, render_code: str | None = None) -> None:
    """Refuse to mix runs of different scenarios/settings in one folder (shards must agree).

    The manifest records the signature and, since issue 16, the resolved scenario and renderer settings
    themselves, so that a resume compares values (defaults of fields added since are filled in) and
    names the keys that differ. Since 2026-12-25 it records the render code's digest too
    (:func:`vsaa.codehash.render_code_version`): frames made by other render code are not resumed into.
    """
    p = out / MANIFEST
    if p.is_file():
        old = json.loads(p.read_text())
        rec_code = old.get("render_code")
        if (render_code and isinstance(rec_code, str) and rec_code != render_code
                and any((out / "frames").glob("*.png"))):
            raise ValueError(f"--out: {out} holds frames made by other render code ({MANIFEST}: render_code "
                             f"recorded {rec_code}, this code {render_code}); finish the render with the code "
                             "that started it, or render into an empty folder")
        if resolved_scenario is not None and isinstance(old.get("scenario"), dict):
            _compare_recorded(out, p, old["scenario"], old.get("renderer"), old["scenario"].get("seed"),
                              resolved_scenario, renderer or {})
        elif old.get("signature") != signature and not (out / "metadata.json").is_file():
            # (a legacy manifest holds only the hash; with metadata.json, check_dataset_identity compared
            # the recorded values, which survive fields added to the scenario model since)
            raise ValueError(f"--out: {out} holds frames of another scenario or other render settings "
                             f"(signature {old.get('signature', '?')[:12]} != {signature[:12]}); use an empty "
                             "folder, or the same scenario and options to resume")
        return
    rec = {"signature": signature, **info}
    if render_code:
        rec["render_code"] = render_code
    if resolved_scenario is not None:
        rec.update(scenario=resolved_scenario, renderer=renderer or {})
    atomic_write_text(p, json.dumps(rec, indent=1, sort_keys=True, default=str) + "\n")


_HINT = "use an empty folder, or the same scenario, seed and options to resume"


def _compare_recorded(out: Path, source: Path, rec_scenario: dict, rec_renderer, rec_seed, resolved_scenario: dict,
                      renderer: dict) -> None:
    """Raise ValueError naming the first differing keys when a recorded run is not this run."""
    scen_diff = scenario_difference(rec_scenario, resolved_scenario)
    rec_rend = rec_renderer if isinstance(rec_renderer, dict) else {}
    rend_diff = {k for k in set(rec_rend) & set(renderer) if k != "threads" and rec_rend[k] != renderer[k]}
    seed_diff = rec_seed is not None and rec_seed != resolved_scenario.get("seed")
    if not scen_diff and not rend_diff and not seed_diff:
        return
    if scen_diff:
        what = scen_diff
    elif seed_diff:
        what = f"seed: recorded {rec_seed!r}, this run {resolved_scenario.get('seed')!r}"
    else:
        what = (identity_diff({k: rec_rend[k] for k in rend_diff}, {k: renderer[k] for k in rend_diff})
                or "render settings differ")
    raise ValueError(f"--out: {out} holds another dataset (another scenario, seed or render settings; "
                     f"{source.name}: {what}); {_HINT}")


def check_dataset_identity(out: Path, resolved_scenario: dict, renderer: dict, groundtruth_text: str) -> None:
    """Refuse, before any file is touched, to render into a folder that holds another dataset.

    The guard rests on what the dataset itself records (docs/dataset_identity.md): the resolved
    scenario (seed included) and renderer settings in ``metadata.json``; for an unfinished render the
    run signature in ``render_manifest.json``; and where neither exists, ``groundtruth.csv`` must be
    the one this run would write and no frame or mask may be there.

    Raises
    ------
    ValueError
        Naming the folder, the file that says so and the first differing keys.
    """
    out = Path(out)
    if not out.exists():
        parent = out.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise ValueError(f"--out: {out} is not allowed; {parent} is a file, not a folder")
        return
    if not out.is_dir():
        raise ValueError(f"--out: {out} is a file, not a dataset folder")
    hint = _HINT
    meta_p = out / "metadata.json"
    if meta_p.exists():
        try:
            meta = json.loads(meta_p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"--out: {meta_p} is unreadable ({type(exc).__name__}: {str(exc)[:80]}), so what "
                             f"the folder holds cannot be verified; {hint}") from None
        if not isinstance(meta, dict) or not isinstance(meta.get("scenario"), dict):
            raise ValueError(f"--out: {meta_p} records no resolved 'scenario', so what the folder holds cannot "
                             f"be verified; {hint}")
        _compare_recorded(out, meta_p, meta["scenario"], meta.get("renderer"), meta.get("seed"),
                          resolved_scenario, renderer)
    man = out / MANIFEST
    if man.exists():
        try:
            old = json.loads(man.read_text(encoding="utf-8"))
            sig = old.get("signature") if isinstance(old, dict) else None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            old, sig = None, None
        if not isinstance(sig, str):
            raise ValueError(f"--out: {man} is unreadable or has no 'signature', so what the folder holds cannot "
                             f"be verified; {hint}")
        signature = run_signature(resolved_scenario, renderer)
        if isinstance(old.get("scenario"), dict):  # values recorded: compare them (and name the keys)
            _compare_recorded(out, man, old["scenario"], old.get("renderer"), old["scenario"].get("seed"),
                              resolved_scenario, renderer)
        elif sig != signature and not meta_p.exists():  # legacy manifest: metadata.json, if any, decided
            raise ValueError(f"--out: {out} holds frames of another scenario or other render settings "
                             f"({man.name}: signature {sig[:12]} != {signature[:12]}); {hint}")
    if meta_p.exists() or man.exists():
        return
    # Neither record: only a folder without frames whose ground truth (if any) is ours may be reused.
    pngs = sorted(p for d in ("frames", "masks") if (out / d).is_dir() for p in (out / d).glob("*.png"))
    if pngs:
        raise ValueError(f"--out: {out} holds frames ({pngs[0].relative_to(out)}) but neither metadata.json nor "
                         f"{MANIFEST} says which scenario they are of; {hint}")
    gt = out / "groundtruth.csv"
    if gt.exists():
        try:  # written on another CPU family it differs in the last bits only (render/reproduce.py)
            same = tables_equivalent(gt.read_text(encoding="utf-8"), groundtruth_text)[0]
        except (OSError, UnicodeDecodeError):
            same = False
        if not same:
            raise ValueError(f"--out: {gt} is another dataset's ground truth (it differs from this scenario's); "
                             f"{hint}")


def groundtruth_text(plan) -> str:
    """The exact ``groundtruth.csv`` text of a plan."""
    return _csv_text(plan.groundtruth)


def write_static_files(out: Path, plan) -> None:
    """groundtruth.csv (and .parquet if pyarrow exists) and targets.csv, from the float64 plan.

    A table already there that equals the plan's up to the last bits (written by the same scenario on
    another CPU family, :func:`render.reproduce.tables_equivalent`) is kept, so that resuming or reusing a
    dataset made elsewhere leaves its checksummed files as they are.
    """
    out.mkdir(parents=True, exist_ok=True)
    _write_table(out / "groundtruth.csv", _csv_text(plan.groundtruth))
    if plan.targets_px is not None:
        tp = plan.targets_px.copy()
        tp["frame"] = tp["frame"].astype(int)
        tp["target_id"] = tp["target_id"].astype(int)
        _write_table(out / "targets.csv", _csv_text(tp[["frame", "target_id", "u", "v"]]))
        _write_table(out / "targets_world.csv", _csv_text(plan.targets))


def _write_table(p: Path, text: str) -> None:
    if p.is_file():
        try:
            if tables_equivalent(p.read_text(encoding="utf-8"), text)[0]:
                return
        except (OSError, UnicodeDecodeError):
            pass
    atomic_write_text(p, text)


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
    """``annotations.coco.json`` from the ground truth and the masks, by the project's one COCO writer.

    See :mod:`vsaa.export.coco`: keypoints (left_wingtip, right_wingtip) in the pixel-centre convention
    with visibility 2/1/0, ``bbox`` in COCO's corner convention, ``segmentation`` as pycocotools RLE of
    the exact mask and ``area`` its pixel count. Deterministic: shards give byte-identical files.
    """
    import cv2

    from vsaa.export.coco import coco_from_groundtruth, coco_text

    def read_mask(f):
        return cv2.imread(str(out / "masks" / frame_name(f)), cv2.IMREAD_UNCHANGED) > 0

    coco = coco_from_groundtruth(plan.groundtruth, plan.camera.width_px, plan.camera.height_px, read_mask,
                                 has_intruder=kind in ("encounter", "sweep"), description=f"vsaa {kind} dataset")
    atomic_write_text(out / "annotations.coco.json", coco_text(coco))


def checksum_paths(out: Path) -> list:
    """Relative paths covered by the checksum list (everything but metadata.json, labels/, temp files)."""
    paths = []
    for p in sorted(out.rglob("*")):
        if not p.is_file():
            continue
        rel = p.relative_to(out).as_posix()
        # labels/ and exports/ live beside the rendered data (SPEC §5), not in its checksum list
        if (rel == "metadata.json" or rel.startswith(("labels/", "exports/")) or p.name.startswith(".")
                or rel in (MANIFEST, SCENE_INFO)):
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
         "platform": platform.platform(), "cpu": cpu_signature()}
    try:
        from importlib.metadata import version

        v["bpy"] = version("bpy")
    except Exception:  # noqa: BLE001
        v["bpy"] = "?"
    return v


def _started_render_code(out: Path) -> str:
    """The render code the frames were made with: the manifest's (written at the start), else today's."""
    try:
        code = json.loads((out / MANIFEST).read_text(encoding="utf-8")).get("render_code")
    except (OSError, ValueError, AttributeError):
        code = None
    return code if isinstance(code, str) and code else render_code_version()


def finalise_metadata(out: Path, plan, scenario_resolved: dict, renderer: dict, extra: dict) -> dict:
    """metadata.json with checksums; written once every frame exists."""
    from vsaa.dataset import poses_to_json

    checks = {rel: sha256_file(out / rel) for rel in checksum_paths(out)}
    gt_hash = checks.get("groundtruth.csv", "")[:12]
    meta = {
        "format_version": FORMAT_VERSION,
        "dataset_id": f"{scenario_resolved['name']}-s{scenario_resolved['seed']}-{gt_hash}",
        "render_signature": run_signature(scenario_resolved, renderer),
        "render_code": _started_render_code(out),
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
