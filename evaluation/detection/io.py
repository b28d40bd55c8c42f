"""The detections file (``vsaa detect --out detections.csv``) and running a detector over a dataset.

One row per candidate: ``frame, candidate_id, u, v, size_px, score, above_horizon, detected, span_px, box_left,
box_top, box_width, box_height, merged_into`` (``candidate_id`` 0.. per frame in decreasing score; ``detected``
1 for the candidates declared at the detector's operating point, one per blob: declared candidates on one blob,
such as the two wing halves of a near aircraft, are merged (:mod:`.merge`), the best kept ``detected`` and the
others kept as rows with ``detected`` 0 and ``merged_into`` the kept one's ``candidate_id``, -1 on every other
row; ``span_px`` the detector's wingtip-span estimate, NaN where it has none; ``box_left, box_top, box_width,
box_height`` the candidate's blob as a box in frame pixels with pixel edges (the truth's convention), NaN where
the detector has none; all optional on reading; a frame without candidates has no row). The scoring
(:mod:`.metrics`) rebuilds the declarations as the detector made them from ``detected`` and ``merged_into`` and
merges them itself, so a merged and an unmerged file score the same. A JSON sidecar beside the CSV records the
method, its options, the code version (:func:`code_version`), the attitude source, and per frame the status and
processing time.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from vsaa.codehash import code_fingerprint, sources_digest

from .base import FrameContext
from .merge import BOX_COLUMNS, MERGE_PAD_PX, merge_declared
from .registry import make_detector

log = logging.getLogger("vsaa.detect")

__all__ = ["DETECTION_COLUMNS", "best_detections", "code_fingerprint", "code_version", "detect_dataset", "read_detections", "write_detections"]

DETECTION_COLUMNS = ["frame", "candidate_id", "u", "v", "size_px", "score", "above_horizon", "detected"]
# span_px: written when the detector estimates it (the confirmation stage), NaN otherwise; merged_into: the
# candidate_id of the declaration a declared duplicate was merged into (.merge), -1 elsewhere. Optional on
# reading (NaN / -1 when absent: a file written before the merge)
# box_*: the candidate's blob box (Candidate.box_px, merge.BOX_COLUMNS), NaN where the detector has none
# (optional on reading: NaN)
OPTIONAL_COLUMNS = ["span_px", *BOX_COLUMNS, "merged_into"]


# scoring, reporting and the command line: their changes do not change a detection
NOT_DETECTION_CODE = frozenset({"__init__.py", "benchmark.py", "chain.py", "cli.py", "gallery.py", "metrics.py",
                                "suite.py"})


def code_version(package_dir=None) -> str:
    """sha256 (first 16 hex digits) of what the detection package's sources *do*: per module
    (``evaluation/detection/*.py``, file names included, less the modules that only score and report:
    :data:`NOT_DETECTION_CODE`) its :func:`code_fingerprint` (the syntax tree without docstrings; comments
    and layout are not in the tree). Detections cached by the benchmark are redone when any detector,
    kernel or the detections I/O changed, not only when a method's options did, and kept when only
    documentation, comments or formatting changed.

    Parameters
    ----------
    package_dir : str or Path or None
        Folder of the modules (None: this package's).
    """
    root = Path(__file__).parent if package_dir is None else Path(package_dir)
    return sources_digest((f.name, f.read_text(encoding="utf-8")) for f in sorted(root.glob("*.py"))
                          if f.name not in NOT_DETECTION_CODE)


def detect_dataset(ds, method: str, *, options: dict | None = None, attitude: str = "groundtruth", frames=None,
                   progress: bool = True):
    """Run detector ``method`` on the frames of a dataset in order.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    method : str
        A key of :data:`evaluation.detection.registry.METHODS`.
    options : dict or None
        Fields of the method's options dataclass (unknown keys raise ``ValueError``).
    attitude : {'groundtruth', 'estimated', 'none'}
        Where the camera attitude (ego-motion compensation, above_horizon) comes from. With 'estimated'
        (chained from the images, :func:`.egomotion.estimated_attitudes`) the camera's position is the
        navigation's, the dataset's recorded camera centre (a UAV's GPS / INS), so the ground-plane warp has its
        translation; 'none' has neither.
    frames : (F,) int array or None
    progress : bool
        tqdm progress bar on stderr.

    Returns
    -------
    table : pandas.DataFrame
        :data:`DETECTION_COLUMNS`.
    info : dict
        Method, options, attitude note, per-frame ``status`` and ``seconds``.
    """
    from tqdm import tqdm

    from .egomotion import attitudes

    det = make_detector(method, **(options or {}))
    frames = ds.frames if frames is None else np.asarray(frames)
    frames_dir = ds.root / "frames"
    if not frames_dir.is_dir():
        raise ValueError(f"dataset: {ds.root} has no frames/ folder (render it first)")
    R, note = attitudes(ds, frames, attitude)
    gt = ds.groundtruth.set_index("frame")
    rows, status, secs = [], [], []
    det.reset()
    for k, f in enumerate(tqdm(frames, desc=f"detect {method}", unit="frame", disable=not progress,
                               dynamic_ncols=True)):
        img = ds.read_frame(int(f))
        # the ground homography needs the camera's position too: with the estimated attitude it is the
        # navigation's (the recorded camera centre, as GPS / INS gives it), t = -R_est C
        t_cw = None
        if attitude == "groundtruth":
            t_cw = ds.cam_from_world(int(f)).t
        elif attitude == "estimated" and R is not None:
            t_cw = -R[k] @ ds.cam_from_world(int(f)).centre
        ctx = FrameContext(frame=int(f), t_s=float(gt.loc[int(f), "t_s"]) if "t_s" in gt.columns else float(k),
                           K=ds.K, R_cam_from_world=None if R is None else R[k], t_cam_from_world=t_cw)
        res = det.detect(img, ctx)
        status.append(res.reason)
        secs.append(res.seconds)
        for i, c in enumerate(res.candidates):
            rows.append((int(f), i, c.u, c.v, c.size_px, c.score, c.above_horizon, int(c.detected), c.span_px,
                         *c.box_px))
    # one declaration per blob: the other declared members stay as rows, detected 0, merged_into set
    table = merge_declared(pd.DataFrame(rows, columns=DETECTION_COLUMNS + ["span_px", *BOX_COLUMNS]), MERGE_PAD_PX)
    info = {"method": method, "options": dataclasses.asdict(det.options), "code_version": code_version(),
            "merge_pad_px": MERGE_PAD_PX,
            "attitude": attitude,
            "attitude_note": note, "dataset": str(ds.root), "dataset_id": ds.dataset_id,
            "frames": [int(f) for f in frames], "status": status, "seconds": secs,
            "median_ms_per_frame": 1000 * float(np.median(secs)) if secs else None,
            "columns": DETECTION_COLUMNS + OPTIONAL_COLUMNS}
    return table, info


def write_detections(table: pd.DataFrame, info: dict, path) -> Path:
    """Write the CSV and its JSON sidecar atomically; returns the CSV path."""
    from vsaa.dataset import atomic_write_text

    path = Path(path)
    if path.suffix.lower() != ".csv":
        raise ValueError(f"--out: {str(path)!r} is not allowed; expected a .csv file name")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, table.to_csv(index=False, float_format="%.4f"))
    atomic_write_text(path.with_suffix(".json"), json.dumps(info, indent=1, default=float))
    return path


def read_detections(path, ds=None) -> pd.DataFrame:
    """Read and check a detections CSV (columns, types; frames against ``ds`` when given).

    Raises
    ------
    ValueError
        A missing column, or (with ``ds``) frames not in the dataset or a sidecar naming another dataset,
        naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--detections: {str(path)!r} does not exist")
    df = pd.read_csv(path)
    missing = [c for c in DETECTION_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing}; a detections file has {DETECTION_COLUMNS}")
    df["detected"] = df["detected"].astype(int).astype(bool)
    for col in ("span_px", *BOX_COLUMNS):
        if col not in df.columns:
            df[col] = np.nan
    df["merged_into"] = (pd.to_numeric(df["merged_into"], errors="coerce").fillna(-1).astype(np.int64)
                         if "merged_into" in df.columns else np.full(len(df), -1, np.int64))
    if ds is not None:
        from vsaa.dataset import check_sidecar_dataset

        check_sidecar_dataset(path, ds.dataset_id, "--detections")   # same frame numbers, another dataset
        bad = sorted(set(df["frame"].astype(int)) - {int(f) for f in ds.frames})
        if bad:
            raise ValueError(f"{path}: frames {bad[:5]} are not in dataset {ds.root} (detections of another "
                             "dataset?)")
    return df


def best_detections(df: pd.DataFrame) -> dict:
    """Frame -> (u, v, size_px) of its best declared candidate (frames without one are absent)."""
    d = df[df["detected"].astype(bool)].sort_values(["frame", "score"], ascending=[True, False])
    d = d.drop_duplicates("frame")
    return {int(r.frame): (float(r.u), float(r.v), float(r.size_px)) for r in d.itertuples()}
