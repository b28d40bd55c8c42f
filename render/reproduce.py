"""What a re-render on another machine may change, and the comparisons that allow exactly that (bpy-free).

Cycles on CPU with a fixed seed is bit-identical run to run *on one CPU family*. Across families two things
move (measured 2026-12-23, fixtures rendered on an AVX-512 machine, re-rendered on an AMD EPYC with AVX2):

- **pixels**: a few grey levels, as the ray-intersection kernels chosen for the CPU's SIMD extensions round
  differently and some paths diverge (mean |difference| 0.18-1.5 levels, 99.9th percentile 5-7, largest 46
  on the four fixtures; masks identical). A different render seed, for scale, moves the tiny encounter by a
  mean of 4.8 levels (99.9th percentile 66) and 30-48 mask pixels; 8 instead of 4 samples by 3.4 (46).
- **ground truth**, in the last bits only (1e-15 to 3e-13 in angles and pixel positions): NumPy's matrix
  products and transcendental functions run CPU-specific kernels.

So a dataset records the CPU it was rendered on (:func:`cpu_signature`, in ``metadata.json`` under
``versions.cpu``); on the same family a re-render must match byte for byte, on another family
:func:`frames_close` and :func:`tables_equivalent` say whether it is the same dataset up to those effects.
"""

from __future__ import annotations

import io
import json
import math
import platform
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "FRAME_MAX_MEAN_ABS_LEVELS",
    "FRAME_MAX_P999_LEVELS",
    "TABLE_ATOL",
    "DatasetComparison",
    "FrameComparison",
    "coco_equivalent",
    "compare_renders",
    "cpu_signature",
    "frames_close",
    "recorded_cpu",
    "same_cpu_family",
    "tables_equivalent",
    "verify_by_rerender",
]

# Thresholds between the measured cross-CPU differences (<= 1.53 / 7) and a real change (>= 3.3 / 46).
FRAME_MAX_MEAN_ABS_LEVELS = 2.5
FRAME_MAX_P999_LEVELS = 16.0
MASK_MAX_DIFFERING_FRACTION = 2e-5  # cross-CPU: 0; another render seed: ~1.2e-4 of the tiny encounter
# Ground-truth floats: last-bit differences are <= 3e-13 (pixels, degrees, metres); 1e-9 is far below
# anything a pixel or a degree means, far above rounding.
TABLE_ATOL = 1e-9
TABLE_RTOL = 1e-12

_SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f")


def cpu_signature() -> dict:
    """The CPU a render ran on: what decides whether another run can be bit-identical.

    Returns
    -------
    dict
        ``machine`` (``platform.machine()``), ``model`` (the CPU's model name where the OS says it) and
        ``simd``: the sorted SIMD extensions among SSE4.2, AVX, AVX2, FMA and AVX-512F that the CPU has
        (x86 Linux; empty elsewhere), the ones the kernels of Cycles, Embree and NumPy's BLAS choose by.
    """
    model, flags = "", set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                key, _, val = line.partition(":")
                key = key.strip()
                if key == "model name" and not model:
                    model = val.strip()
                elif key == "flags" and not flags:
                    flags = set(val.split())
                if model and flags:
                    break
    except OSError:
        pass
    return {"machine": platform.machine(), "model": model or platform.processor(),
            "simd": sorted(f for f in _SIMD_FLAGS if f in flags)}


def same_cpu_family(recorded: dict | None, current: dict | None = None) -> bool:
    """True where a dataset's recorded ``versions.cpu`` names the same machine type and SIMD extensions.

    A dataset that records no CPU (rendered before it was recorded) is not known to be of this family:
    False.
    """
    if not isinstance(recorded, dict):
        return False
    current = cpu_signature() if current is None else current
    return (recorded.get("machine") == current.get("machine")
            and sorted(recorded.get("simd", [])) == sorted(current.get("simd", [])))


def recorded_cpu(dataset: str | Path) -> dict | None:
    """``versions.cpu`` of a dataset's ``metadata.json``, or None where it records none."""
    try:
        meta = json.loads((Path(dataset) / "metadata.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    cpu = meta.get("versions", {}).get("cpu") if isinstance(meta, dict) else None
    return cpu if isinstance(cpu, dict) else None


@dataclass(frozen=True)
class FrameComparison:
    """How far two renders of one frame are apart (8-bit levels) and whether that is a re-render's spread."""

    ok: bool
    reason: str
    mean_abs_levels: float
    p999_abs_levels: float
    max_abs_levels: float
    mask_differing_px: int


def frames_close(frame_a, frame_b, mask_a=None, mask_b=None) -> FrameComparison:
    """Whether two renders of one frame differ by no more than a re-render on another CPU family does.

    Parameters
    ----------
    frame_a, frame_b : (H, W, 3) or (H, W) uint8 ndarray, or path to a PNG
    mask_a, mask_b : (H, W) ndarray or path, optional
        The frames' masks; compared too when both are given.

    Returns
    -------
    FrameComparison
        ``ok`` when the mean |difference| is <= ``FRAME_MAX_MEAN_ABS_LEVELS``, its 99.9th percentile
        <= ``FRAME_MAX_P999_LEVELS`` and the masks differ in at most a ``MASK_MAX_DIFFERING_FRACTION``
        of their pixels; ``reason`` says which limit failed.
    """
    a, b = _image(frame_a, "frame_a"), _image(frame_b, "frame_b")
    if a.shape != b.shape:
        return FrameComparison(False, f"shapes differ: {a.shape} vs {b.shape}", math.nan, math.nan, math.nan, -1)
    d = np.abs(a.astype(np.int16) - b.astype(np.int16))
    mean, p999, mx = float(d.mean()), float(np.percentile(d, 99.9)), float(d.max())
    n_mask = 0
    if mask_a is not None and mask_b is not None:
        ma, mb = _image(mask_a, "mask_a"), _image(mask_b, "mask_b")
        if ma.shape != mb.shape:
            return FrameComparison(False, f"mask shapes differ: {ma.shape} vs {mb.shape}", mean, p999, mx, -1)
        n_mask = int(np.count_nonzero(ma != mb))
    reasons = []
    if mean > FRAME_MAX_MEAN_ABS_LEVELS:
        reasons.append(f"mean |difference| {mean:.2f} > {FRAME_MAX_MEAN_ABS_LEVELS} levels")
    if p999 > FRAME_MAX_P999_LEVELS:
        reasons.append(f"99.9th percentile {p999:.1f} > {FRAME_MAX_P999_LEVELS} levels")
    if mask_a is not None and n_mask > MASK_MAX_DIFFERING_FRACTION * a.shape[0] * a.shape[1]:
        reasons.append(f"{n_mask} mask pixels differ (> {MASK_MAX_DIFFERING_FRACTION:g} of the frame)")
    return FrameComparison(not reasons, "; ".join(reasons) or "within a re-render's spread on another CPU",
                           mean, p999, mx, n_mask)


def _image(x, name: str) -> np.ndarray:
    if isinstance(x, np.ndarray):
        return x
    import cv2

    img = cv2.imread(str(x), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{name}: {x} is not a readable image")
    return img


def tables_equivalent(text_a: str, text_b: str) -> tuple[bool, str]:
    """Whether two CSV texts (``groundtruth.csv``, ``targets.csv``) hold the same table up to last bits.

    Same columns in the same order, same number of rows, equal non-float columns, float columns equal
    within ``TABLE_ATOL`` + ``TABLE_RTOL`` * |value| (NaN equal to NaN).

    Returns
    -------
    (bool, str)
        The verdict and, where False, the first column that differs and by how much.
    """
    if text_a == text_b:
        return True, "identical"
    try:
        a, b = pd.read_csv(io.StringIO(text_a)), pd.read_csv(io.StringIO(text_b))
    except (ValueError, pd.errors.ParserError) as exc:
        return False, f"unreadable CSV ({type(exc).__name__})"
    if list(a.columns) != list(b.columns):
        return False, f"columns differ: {list(a.columns)} vs {list(b.columns)}"
    if len(a) != len(b):
        return False, f"rows differ: {len(a)} vs {len(b)}"
    def num(s):
        return pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s)

    for c in a.columns:
        x, y = a[c], b[c]
        # a float column whose values all print as integers ("5" for 4.999999999999999) reads back as int64
        if num(x) and num(y) and (pd.api.types.is_float_dtype(x) or pd.api.types.is_float_dtype(y)):
            xv, yv = x.to_numpy(float), y.to_numpy(float)
            bad = ~(np.isclose(xv, yv, rtol=TABLE_RTOL, atol=TABLE_ATOL) | (np.isnan(xv) & np.isnan(yv)))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                return False, f"column {c!r} row {i}: {xv[i]!r} vs {yv[i]!r}"
        elif not x.equals(y):
            i = int(np.flatnonzero((x != y).to_numpy())[0]) if len(x) else 0
            return False, f"column {c!r} row {i}: {x.iloc[i]!r} vs {y.iloc[i]!r}"
    return True, f"equal within {TABLE_ATOL:g} (last bits differ)"


def coco_equivalent(text_a: str, text_b: str) -> tuple[bool, str]:
    """Whether two COCO JSON texts are equal, floats within the tolerance of :func:`tables_equivalent`."""
    if text_a == text_b:
        return True, "identical"
    try:
        a, b = json.loads(text_a), json.loads(text_b)
    except ValueError as exc:
        return False, f"unreadable JSON ({type(exc).__name__})"
    where = _json_diff(a, b, "")
    return (where is None), ("equal within tolerance (last bits differ)" if where is None else f"differs at {where}")


def _json_diff(a, b, path: str):
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return f"{path or '/'} (keys)"
        for k in a:
            w = _json_diff(a[k], b[k], f"{path}/{k}")
            if w is not None:
                return w
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path} (length {len(a)} vs {len(b)})"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            w = _json_diff(x, y, f"{path}/{i}")
            if w is not None:
                return w
        return None
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) \
                and not isinstance(b, bool) and math.isclose(a, b, rel_tol=TABLE_RTOL, abs_tol=TABLE_ATOL):
            return None
        return f"{path} ({a!r} vs {b!r})"
    return None if a == b else f"{path} ({a!r} vs {b!r})"


@dataclass(frozen=True)
class DatasetComparison:
    """A re-render against a reference dataset: ``mode`` 'bytes' (same CPU family) or 'tolerance'."""

    ok: bool
    reason: str
    mode: str
    worst_frame: FrameComparison | None = None


def compare_renders(new: str | Path, reference: str | Path, n_frames: int | None = None,
                    tables=("groundtruth.csv",), coco: bool = True, frames=None) -> DatasetComparison:
    """Whether ``new`` reproduces ``reference``: byte for byte where both ran on one CPU family, else
    within the spread a re-render on another family shows (:func:`frames_close`, :func:`tables_equivalent`).

    Parameters
    ----------
    new, reference : path
        Dataset folders (SPEC §5). The family is the reference's recorded ``versions.cpu`` against this
        machine's; a reference that records none is compared by tolerance.
    n_frames : int, optional
        Frames ``0 .. n_frames - 1`` of ``frames/`` and ``masks/`` are compared.
    frames : sequence of int, optional
        Instead of ``n_frames``: the frame indices compared (a shard of a re-render).
    tables : sequence of str
        CSV files compared (by bytes, or by :func:`tables_equivalent`).
    coco : bool
        Compare ``annotations.coco.json`` too.
    """
    new, reference = Path(new), Path(reference)
    exact = same_cpu_family(recorded_cpu(reference))
    mode = "bytes" if exact else "tolerance"
    texts = list(tables) + (["annotations.coco.json"] if coco else [])
    for rel in texts:
        a, b = (new / rel).read_text(encoding="utf-8"), (reference / rel).read_text(encoding="utf-8")
        if exact:
            if a != b:
                return DatasetComparison(False, f"{rel} differs from the reference's (same CPU family)", mode)
            continue
        same, why = (coco_equivalent if rel.endswith(".json") else tables_equivalent)(a, b)
        if not same:
            return DatasetComparison(False, f"{rel}: {why}", mode)
    if (n_frames is None) == (frames is None):
        raise ValueError(f"n_frames / frames: give exactly one (got n_frames={n_frames!r}, frames={frames!r})")
    worst = None
    for i in (range(int(n_frames)) if frames is None else [int(f) for f in frames]):
        rel_f, rel_m = f"frames/{i:06d}.png", f"masks/{i:06d}.png"
        if exact:
            for rel in (rel_f, rel_m):
                if (new / rel).read_bytes() != (reference / rel).read_bytes():
                    return DatasetComparison(False, f"{rel} differs from the reference's (same CPU family)", mode)
            continue
        c = frames_close(new / rel_f, reference / rel_f, new / rel_m, reference / rel_m)
        if worst is None or c.mean_abs_levels > worst.mean_abs_levels or not c.ok:
            worst = c
        if not c.ok:
            return DatasetComparison(False, f"{rel_f}: {c.reason}", mode, c)
    return DatasetComparison(True, "byte-identical" if exact else
                             "within a re-render's spread on another CPU family", mode, worst)


def probe_frame(groundtruth: pd.DataFrame) -> int:
    """The frame a one-frame re-render checks: the intruder at its largest span in frame (its pixels and, in a
    two-pass render, the region pass are exercised), else the middle frame (a flyover)."""
    n = len(groundtruth)
    if n == 0:
        raise ValueError("groundtruth: no frames")
    if "span_px" in groundtruth and "in_frame" in groundtruth:
        inside = groundtruth[groundtruth["in_frame"].astype(str).str.lower().isin(("true", "1"))]
        span = pd.to_numeric(inside["span_px"], errors="coerce")
        if span.notna().any():
            return int(inside.loc[span.idxmax(), "frame"])
    return int(groundtruth["frame"].iloc[n // 2]) if "frame" in groundtruth else n // 2


def verify_by_rerender(scenario_toml: str | Path, dataset: str | Path, scratch: str | Path,
                       frame: int | None = None, timeout_s: float = 3600) -> tuple[DatasetComparison, int]:
    """Re-render one frame of a dataset with today's code and compare it (:func:`compare_renders`).

    What the benchmark does before it scores a dataset that other render code made (docs/dataset_identity.md):
    a render whose code changed but whose pixels did not passes, byte for byte on the CPU family that made it
    and within a re-render's spread on another.

    Parameters
    ----------
    scenario_toml : path
        The scenario the dataset was rendered from (resolved; its seed and render settings are the dataset's).
    dataset : path
        The finished dataset (SPEC §5).
    scratch : path
        An empty or missing folder for the re-render (left for the caller to remove).
    frame : int, optional
        The frame to re-render (default :func:`probe_frame`).

    Returns
    -------
    (DatasetComparison, int)
        The comparison (``ok`` False with the reason where the render failed) and the frame re-rendered.
    """
    import subprocess
    import sys

    dataset, scratch = Path(dataset), Path(scratch)
    gt = pd.read_csv(dataset / "groundtruth.csv")
    frame = probe_frame(gt) if frame is None else int(frame)
    if not 0 <= frame < len(gt):
        raise ValueError(f"frame: {frame} is not allowed; expected 0..{len(gt) - 1}")
    cmd = [sys.executable, "-m", "vsaa.cli", "render", str(scenario_toml), "--out", str(scratch),
           "--frames", f"{frame}:{frame + 1}", "--no-progress", "-q"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return DatasetComparison(False, f"the re-render of frame {frame} took more than {timeout_s:g} s", "none"), frame
    if proc.returncode != 0 or not (scratch / f"frames/{frame:06d}.png").is_file():
        why = (proc.stderr or proc.stdout).strip()[-600:]
        return DatasetComparison(False, f"the re-render of frame {frame} failed (exit {proc.returncode}): {why}",
                                 "none"), frame
    return compare_renders(scratch, dataset, frames=[frame], coco=False), frame
