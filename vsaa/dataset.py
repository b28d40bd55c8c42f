"""The dataset format of SPEC §5: layout, atomic writes, metadata and a reader.

::

    <dataset>/
      metadata.json          resolved scenario, seed, camera, conventions, renderer, versions, checksums,
                             per-frame cam_from_world
      frames/000000.png      RGB
      masks/000000.png       intruder silhouette (0 / 255), or target ids for calibration scenes
      groundtruth.csv        one row per frame
      annotations.coco.json  COCO keypoints (left_wingtip, right_wingtip)
      targets.csv            calibration scenes only: frame, target_id, u, v
      labels/<annotator>.csv labels, written beside (never inside) the rendered data
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .camera import Camera
from .conventions import RigidTransform

__all__ = [
    "FORMAT_VERSION",
    "LABEL_COLUMNS",
    "Dataset",
    "DatasetError",
    "atomic_write_bytes",
    "atomic_write_text",
    "frame_name",
    "sha256_file",
    "write_metadata",
]

FORMAT_VERSION = "1.0"
LABEL_COLUMNS = ["frame", "left_u", "left_v", "right_u", "right_v", "left_visible", "right_visible",
                 "annotator", "seconds_spent", "labelled_at"]


_UMASK = os.umask(0)
os.umask(_UMASK)


class DatasetError(ValueError):
    """A dataset folder that is incomplete or inconsistent."""


def frame_name(frame: int, ext: str = "png") -> str:
    """Zero-padded file name of a frame: ``000042.png``."""
    if frame < 0:
        raise ValueError(f"frame: {frame!r} is not allowed; expected >= 0")
    return f"{int(frame):06d}.{ext}"


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    A crash leaves either the old file or the new one, never a partial file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; datasets are meant to be shared
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_metadata(folder, metadata: dict) -> Path:
    """Write ``metadata.json`` atomically (sorted keys, NaN-free JSON)."""
    path = Path(folder) / "metadata.json"
    atomic_write_text(path, json.dumps(metadata, indent=1, sort_keys=True, default=_json_default,
                                       allow_nan=False) + "\n")
    return path


def poses_to_json(cam_from_world) -> list:
    """Per-frame ``cam_from_world`` as ``{"R": 3x3, "t": 3}`` lists (float64 repr round-trips)."""
    return [{"R": c.R.tolist(), "t": c.t.tolist()} for c in cam_from_world]


@dataclass(frozen=True)
class Dataset:
    """A dataset folder opened for reading.

    Attributes
    ----------
    root : Path
    metadata : dict
    groundtruth : pandas.DataFrame
    camera : Camera
    """

    root: Path
    metadata: dict
    groundtruth: pd.DataFrame
    camera: Camera

    @classmethod
    def open(cls, folder) -> Dataset:
        root = Path(folder)
        if not root.is_dir():
            raise DatasetError(f"{root}: not a dataset folder (does not exist)")
        meta_path = root / "metadata.json"
        if not meta_path.is_file():
            raise DatasetError(f"{root}: metadata.json is missing (not a dataset, or its render has not "
                               "finished: rerun `vsaa render` to complete it)")
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{meta_path}: not valid JSON: {exc}") from None
        gt_path = root / "groundtruth.csv"
        if not gt_path.is_file():
            raise DatasetError(f"{root}: groundtruth.csv is missing")
        gt = pd.read_csv(gt_path)
        if "frame" not in gt.columns:
            raise DatasetError(f"{gt_path}: column 'frame' is missing")
        cam_d = meta.get("camera")
        if not isinstance(cam_d, dict):
            raise DatasetError(f"{meta_path}: 'camera' is missing")
        camera = Camera(width_px=int(cam_d["width_px"]), height_px=int(cam_d["height_px"]),
                        hfov_deg=float(cam_d["hfov_deg"]), cx_px=float(cam_d["cx_px"]),
                        cy_px=float(cam_d["cy_px"]), fy_px=float(cam_d["fy_px"]),
                        name=str(cam_d.get("name", "custom")))
        return cls(root, meta, gt, camera)

    @property
    def kind(self) -> str:
        return self.metadata.get("kind", "unknown")

    @property
    def dataset_id(self) -> str:
        """Identifier recorded by the renderer (scenario name + seed + hash of the ground truth)."""
        return str(self.metadata.get("dataset_id", self.root.name))

    @property
    def frames(self) -> np.ndarray:
        return self.groundtruth["frame"].to_numpy()

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    def frame_path(self, frame: int) -> Path:
        return self.root / "frames" / frame_name(frame)

    def mask_path(self, frame: int) -> Path:
        return self.root / "masks" / frame_name(frame)

    def cam_from_world(self, frame: int) -> RigidTransform:
        poses = self.metadata.get("cam_from_world")
        if poses is None:
            raise DatasetError(f"{self.root}: metadata.json has no cam_from_world")
        p = poses[int(frame)]
        return RigidTransform(np.array(p["R"]), np.array(p["t"]))

    def read_frame(self, frame: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        from skimage import io
        path = self.frame_path(frame)
        if not path.is_file():
            raise DatasetError(f"{path}: frame file is missing")
        img = io.imread(path)
        return img[..., :3] if img.ndim == 3 else np.repeat(img[..., None], 3, -1)

    def read_mask(self, frame: int) -> np.ndarray:
        """(H, W) uint8 (0 / 255, or target ids for calibration scenes)."""
        from skimage import io
        path = self.mask_path(frame)
        if not path.is_file():
            raise DatasetError(f"{path}: mask file is missing")
        m = io.imread(path)
        return m if m.ndim == 2 else m[..., 0]

    def labels_dir(self) -> Path:
        return self.root / "labels"

    def read_labels(self, annotator_or_path) -> pd.DataFrame:
        """A label CSV (SPEC §5) checked against this dataset: columns, frames and image bounds."""
        p = Path(annotator_or_path)
        if not p.suffix:
            p = self.labels_dir() / f"{annotator_or_path}.csv"
        if not p.is_file():
            raise DatasetError(f"{p}: label file does not exist")
        df = pd.read_csv(p)
        missing = [c for c in LABEL_COLUMNS[:7] if c not in df.columns]
        if missing:
            raise DatasetError(f"{p}: missing columns {missing}; a label CSV has {LABEL_COLUMNS}")
        bad = sorted(set(df["frame"]) - set(self.frames))
        if bad:
            raise DatasetError(f"{p}: frames {bad[:5]} are not in dataset {self.root} (a label file for another "
                               "dataset?)")
        W, H = self.camera.width_px, self.camera.height_px
        for c, hi in (("left_u", W), ("right_u", W), ("left_v", H), ("right_v", H)):
            v = df[c].dropna()
            if ((v < -0.5) | (v > hi - 0.5)).any():
                raise DatasetError(f"{p}: column {c} has values outside the image [-0.5, {hi - 0.5}] (a label "
                                   "file for another camera?)")
        return df
