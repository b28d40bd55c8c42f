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
import math
import os
import re
import socket
import tempfile
import time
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
    "check_sidecar_dataset",
    "frame_name",
    "remove_stale_temp_files",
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


def writer_tag() -> str:
    """``host-pid`` of this process: temporary files carry it, so a rerun can tell stale ones from a live
    writer's (shards of one dataset may write into one folder at the same time)."""
    host = re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname()) or "host"
    return f"{host}-{os.getpid()}"


_TEMP_RE = re.compile(r"^\..+\.(?P<host>[A-Za-z0-9_-]+)-(?P<pid>\d+)\.[A-Za-z0-9_]+\.(tmp|toml)$")
_LEGACY_TEMP_RE = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")  # untagged (before writer tags)
LEGACY_TEMP_AGE_S = 3600.0


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temp_files(folder, *, pids=None) -> list:
    """Remove temporary files left in ``folder`` (recursively) by writers that no longer run.

    A tagged temporary file (see :func:`writer_tag`) is stale when its writer ran on this host and its
    process is gone (or its pid is in ``pids``, the processes a caller has just stopped); an untagged one
    when it is older than ``LEGACY_TEMP_AGE_S``. Returns the removed paths.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    host = writer_tag().rsplit("-", 1)[0]
    gone = set(pids or ())
    removed = []
    now = time.time()
    for p in folder.rglob(".*"):
        try:
            if not p.is_file() or p.is_symlink():
                continue
            m = _TEMP_RE.match(p.name)
            if m:
                pid = int(m["pid"])
                stale = m["host"] == host and (pid in gone or (pid != os.getpid() and not pid_alive(pid)))
            else:
                stale = bool(_LEGACY_TEMP_RE.match(p.name)) and now - p.stat().st_mtime > LEGACY_TEMP_AGE_S
            if stale:
                p.unlink()
                removed.append(p)
        except FileNotFoundError:
            continue
    return removed


def atomic_write_bytes(path, data: bytes, mode: int | None = None) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    A crash leaves either the old file or the new one, never a partial file; the temporary file has a
    unique name beside the target, tagged with :func:`writer_tag`, and is removed on failure.
    ``mode`` defaults to the existing file's permissions, else to what the umask allows.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if mode is None:
        try:
            mode = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            mode = 0o666 & ~_UMASK
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{writer_tag()}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, mode)  # mkstemp makes 0600 files; datasets are meant to be shared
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


def atomic_write_text(path, text: str, mode: int | None = None) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), mode)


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


def read_json_object(path) -> dict:
    """A JSON file that must hold an object; DatasetError naming the file otherwise."""
    path = Path(path)
    try:
        obj = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a text (UTF-8) JSON file") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON: {exc}") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not isinstance(obj, dict):
        raise DatasetError(f"{path}: expected a JSON object, found {type(obj).__name__}")
    return obj


def check_sidecar_dataset(path, dataset_id: str, arg: str) -> None:
    """Refuse a derived CSV (``vsaa detect``'s, ...) whose JSON sidecar records another dataset.

    A file of another dataset can hold the very same frame numbers (every dataset counts from 0), so the
    frame check cannot see it; the sidecar's ``dataset_id`` can. A CSV without a sidecar, or a sidecar
    without ``dataset_id`` (a file made by hand), passes.

    Parameters
    ----------
    path : str or Path
        The CSV; its sidecar is the same name with ``.json``.
    dataset_id : str
        The dataset the file is given with (:attr:`Dataset.dataset_id`).
    arg : str
        The argument the file came from, for the message (``"--detections"``).

    Raises
    ------
    DatasetError
        The sidecar is not a JSON object, or names another ``dataset_id``.
    """
    side = Path(path).with_suffix(".json")
    if not side.is_file():
        return
    theirs = read_json_object(side).get("dataset_id")
    if theirs is not None and str(theirs) != str(dataset_id):
        raise DatasetError(f"{arg}: {path} was made from another dataset: its sidecar {side.name} records "
                           f"dataset_id {str(theirs)!r}, this dataset is {str(dataset_id)!r}")


def read_csv_checked(path, what: str = "CSV", **kw) -> pd.DataFrame:
    """``pandas.read_csv`` whose failures (empty, binary, torn rows) are one-line DatasetErrors naming the file."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
        if b"\0" in head:
            raise DatasetError(f"{path}: binary data, not a text {what}")
        return pd.read_csv(path, **kw)
    except pd.errors.EmptyDataError:
        raise DatasetError(f"{path}: empty file, not a {what} (no header row)") from None
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a text (UTF-8) {what}") from None
    except pd.errors.ParserError as exc:
        raise DatasetError(f"{path}: not a readable {what}: {str(exc).strip()}") from None
    except IsADirectoryError:
        raise DatasetError(f"{path}: is a folder, not a {what}") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _read_image(path: Path, what: str) -> np.ndarray:
    import warnings

    from skimage import io
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            img = io.imread(path)
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a bad file, named here
        raise DatasetError(f"{path}: not a readable {what} image ({type(exc).__name__}: "
                           f"{str(exc).strip()[:100] or 'corrupt or truncated'})") from None
    if not isinstance(img, np.ndarray) or img.ndim not in (2, 3) or img.size == 0:
        raise DatasetError(f"{path}: not a readable {what} image")
    return img


def require_numeric(df: pd.DataFrame, path, columns, integer=()) -> None:
    """Each column numeric (empty = NaN allowed except in ``integer`` columns, which hold integers >= 0);
    else a DatasetError naming the file, row and column."""
    for c in columns:
        raw = df[c]
        v = pd.to_numeric(raw, errors="coerce")
        bad = v.isna() & raw.notna()
        arr = v.to_numpy(float)
        if c in integer:
            bad = bad | ~np.isfinite(arr) | (np.nan_to_num(arr) % 1 != 0) | (np.nan_to_num(arr) < 0)
        else:
            bad = bad | np.isinf(arr)
        if bad.any():
            i = int(np.argmax(bad.to_numpy() if hasattr(bad, "to_numpy") else bad))
            want = "an integer >= 0" if c in integer else "a finite number (or empty)"
            raise DatasetError(f"{path}: row {i + 2}, column {c}: {raw.iloc[i]!r} is not allowed; expected {want}")
        df[c] = v.astype(np.int64) if c in integer else v


def check_output_file(path, option: str = "--out") -> Path:
    """Refuse early (before any work) an output file that cannot be written: an existing folder, a path
    under a file, or a folder without write permission. Returns the path."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{option}: {p} is a folder; expected a file name")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{option}: {p} is not allowed; {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{option}: {p} is not allowed; no permission to write into {parent}")
    if p.exists() and not os.access(p, os.W_OK) and not os.access(p.parent, os.W_OK):
        raise ValueError(f"{option}: {p} is not writable")
    return p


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
        meta = read_json_object(meta_path)
        gt_path = root / "groundtruth.csv"
        if not gt_path.is_file():
            raise DatasetError(f"{root}: groundtruth.csv is missing")
        # groundtruth.csv holds %.17g floats; pandas' default parser can be 1 ulp off, round_trip is exact.
        gt = read_csv_checked(gt_path, "groundtruth.csv", float_precision="round_trip")
        if "frame" not in gt.columns:
            raise DatasetError(f"{gt_path}: column 'frame' is missing")
        frames = pd.to_numeric(gt["frame"], errors="coerce")
        bad = ~np.isfinite(frames.to_numpy(float)) | (frames.to_numpy(float) % 1 != 0) | (frames.to_numpy(float) < 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise DatasetError(f"{gt_path}: row {i + 2}, column frame: {gt['frame'].iloc[i]!r} is not a frame "
                               "index (expected an integer >= 0)")
        gt["frame"] = frames.astype(np.int64)
        cam_d = meta.get("camera")
        if not isinstance(cam_d, dict):
            raise DatasetError(f"{meta_path}: 'camera' is missing")
        vals = {}
        for key in ("width_px", "height_px", "hfov_deg", "cx_px", "cy_px", "fy_px"):
            v = cam_d.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise DatasetError(f"{meta_path}: camera.{key} = {v!r} is not allowed; expected a finite number")
            vals[key] = v
        try:
            camera = Camera(width_px=int(vals["width_px"]), height_px=int(vals["height_px"]),
                            hfov_deg=float(vals["hfov_deg"]), cx_px=float(vals["cx_px"]),
                            cy_px=float(vals["cy_px"]), fy_px=float(vals["fy_px"]),
                            name=str(cam_d.get("name", "custom")))
        except ValueError as exc:
            raise DatasetError(f"{meta_path}: camera.{exc}") from None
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
        path = self.frame_path(frame)
        if not path.is_file():
            raise DatasetError(f"{path}: frame file is missing")
        img = _read_image(path, "frame")
        if img.ndim == 3 and img.shape[2] in (3, 4) and img.dtype == np.uint8:
            img = img[..., :3]
        elif img.ndim == 2 and img.dtype == np.uint8:
            img = np.repeat(img[..., None], 3, -1)
        else:
            raise DatasetError(f"{path}: frame image of shape {img.shape} and type {img.dtype} is not allowed; "
                               "expected 8-bit RGB")
        if img.shape[:2] != (self.camera.height_px, self.camera.width_px):
            raise DatasetError(f"{path}: frame is {img.shape[1]}x{img.shape[0]} px but metadata.json says "
                               f"{self.camera.width_px}x{self.camera.height_px}")
        return img

    def read_mask(self, frame: int) -> np.ndarray:
        """(H, W) uint8 (0 / 255, or target ids for calibration scenes)."""
        path = self.mask_path(frame)
        if not path.is_file():
            raise DatasetError(f"{path}: mask file is missing")
        m = _read_image(path, "mask")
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
        df = read_csv_checked(p, "label CSV")
        missing = [c for c in LABEL_COLUMNS[:7] if c not in df.columns]
        if missing:
            raise DatasetError(f"{p}: missing columns {missing}; a label CSV has {LABEL_COLUMNS}")
        require_numeric(df, p, LABEL_COLUMNS[:5], integer=("frame",))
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
