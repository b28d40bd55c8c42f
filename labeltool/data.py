"""Read-only view of a SPEC §5 dataset for the labelling tool.

The tool reads only what it needs straight from the format (``metadata.json`` camera size and K,
``groundtruth.csv``, ``frames/NNNNNN.png``, ``masks/NNNNNN.png``), so it works on any dataset that
follows the contract, rendered or not.

Pixel convention (:mod:`vsaa.conventions`): integer (u, v) are pixel centres, the top-left pixel's
centre is (0, 0), a W x H image spans [-0.5, W-0.5] x [-0.5, H-0.5].
"""

from __future__ import annotations

import math
import os
import re
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["FRAME_NAME_RE", "CropOptions", "CropWindow", "LabelDataset", "frame_file_name"]

FRAME_NAME_RE = re.compile(r"^(\d{6})\.png$")


def frame_file_name(frame: int) -> str:
    """``frames/`` file name of a frame index: ``000042.png``."""
    return f"{int(frame):06d}.png"


@dataclass(frozen=True, kw_only=True)
class CropOptions:
    """How the magnified crop around the intruder is chosen.

    Parameters
    ----------
    min_size_px : int
        Smallest crop side (image pixels); a 15-px intruder gets a 64 x 64 crop.
    margin_px : int
        Context kept around the intruder's bounding box on every side.
    view_px : int
        Target side of the magnified view on screen (CSS pixels).
    max_magnification : int
        Upper bound of the integer magnification.
    """

    min_size_px: int = 64
    margin_px: int = 12
    view_px: int = 768
    max_magnification: int = 16

    def __post_init__(self):
        for name in ("min_size_px", "margin_px", "view_px", "max_magnification"):
            val = getattr(self, name)
            if not isinstance(val, int) or isinstance(val, bool) or val < (0 if name == "margin_px" else 1):
                raise ValueError(f"{name}: {val!r} is not allowed; expected a positive integer")


@dataclass(frozen=True)
class CropWindow:
    """A square crop of whole pixels, shown at an integer magnification.

    Attributes
    ----------
    x0_px, y0_px : int
        Column and row index of the crop's top-left pixel.
    width_px, height_px : int
        Crop size in image pixels.
    magnification : int
        Screen (CSS) pixels per image pixel.
    source : str
        What centred it: ``"click"`` (the annotator's own click in the overview), ``"detection"`` (the
        frame's best declared detection from a ``vsaa detect`` file) or ``"image_centre"`` (neither: the
        annotator clicks the intruder in the overview). Never the ground truth: centring on the mask
        or the true centroid would show the annotator where the answer is.

    Notes
    -----
    The screen point ``x`` (CSS px from the crop's left edge) is image ``u = x0_px + x / magnification
    - 0.5``; the resolution of a click is ``1 / magnification`` px.
    """

    x0_px: int
    y0_px: int
    width_px: int
    height_px: int
    magnification: int
    source: str

    def to_dict(self) -> dict:
        return {"x0_px": self.x0_px, "y0_px": self.y0_px, "width_px": self.width_px,
                "height_px": self.height_px, "magnification": self.magnification, "source": self.source}


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


class LabelDataset:
    """A dataset folder opened read-only for labelling.

    Parameters
    ----------
    root : str or Path
        Dataset folder with ``metadata.json`` and ``frames/``; ``groundtruth.csv`` and ``masks/`` are
        optional (without them the crop falls back to the image centre and no report is possible).
    crop : CropOptions

    Attributes
    ----------
    root : Path (resolved)
    width_px, height_px : int
    K : (3, 3) ndarray or None
    frames : list of int
        Frame indices with a ``frames/NNNNNN.png`` file that is a regular file inside the dataset.
    groundtruth : pandas.DataFrame or None, indexed by ``frame``
    """

    def __init__(self, root, crop: CropOptions | None = None, detections=None):
        root_path = Path(root)
        if not root_path.is_dir():
            raise ValueError(f"DIR: {str(root)!r} is not a folder; expected a dataset folder (SPEC §5)")
        self.root = root_path.resolve()
        self.crop_options = crop or CropOptions()
        meta_path = self.root / "metadata.json"
        if not meta_path.is_file():
            raise ValueError(f"DIR: {str(root)!r} has no metadata.json; expected a dataset folder (SPEC §5)")
        from vsaa.dataset import read_json_object

        self.metadata = read_json_object(meta_path)
        cam = self.metadata.get("camera")
        if not isinstance(cam, dict):
            raise ValueError(f"{meta_path}: camera is missing or not an object")  # noqa: TRY004 - exit 2
        for key in ("width_px", "height_px"):
            v = cam.get(key)
            if isinstance(v, bool) or not isinstance(v, int) or not 2 <= v <= 65536:
                raise ValueError(f"{meta_path}: camera.{key} = {v!r} is not allowed; expected an integer 2..65536")
        self.width_px = int(cam["width_px"])
        self.height_px = int(cam["height_px"])
        self.K = None
        if "K" in cam:
            try:
                K = np.asarray(cam["K"], dtype=np.float64)
            except (TypeError, ValueError):
                K = None
            if K is None or K.shape != (3, 3) or not np.all(np.isfinite(K)):
                raise ValueError(f"{meta_path}: camera.K = {str(cam['K'])[:60]} is not allowed; expected a 3x3 "
                                 "matrix of finite numbers")
            self.K = K
        self.frames_dir = self.root / "frames"
        self.masks_dir = self.root / "masks"
        if not self.frames_dir.is_dir():
            raise ValueError(f"DIR: {str(root)!r} has no frames/ folder")
        frames = []
        for name in sorted(os.listdir(self.frames_dir)):
            m = FRAME_NAME_RE.match(name)
            if m and self.safe_frame_path(int(m.group(1))) is not None:
                frames.append(int(m.group(1)))
        self.frames = frames
        self._frame_set = set(frames)
        gt_path = self.root / "groundtruth.csv"
        self.groundtruth = None
        if gt_path.is_file():
            from vsaa.dataset import read_csv_checked, require_numeric
            gt = read_csv_checked(gt_path, "groundtruth.csv")
            if "frame" not in gt.columns:
                raise ValueError(f"{gt_path}: no 'frame' column (columns: {list(gt.columns)[:8]}...)")
            require_numeric(gt, gt_path, [c for c in ("frame", "left_u", "left_v", "right_u", "right_v",
                                                       "centroid_u", "centroid_v") if c in gt.columns],
                            integer=("frame",))
            self.groundtruth = gt.set_index("frame", drop=False)
        self._crop_cache: dict[int, CropWindow] = {}
        self._lock = threading.Lock()
        self.detections = self._read_detections(detections) if detections is not None else {}

    @property
    def name(self) -> str:
        return self.root.name

    def has_frame(self, frame: int) -> bool:
        return frame in self._frame_set

    def _inside(self, path: Path) -> Path | None:
        """Resolved ``path`` when it is a regular file inside the dataset folder, else None."""
        try:
            real = Path(os.path.realpath(path))
        except OSError:
            return None
        root = str(self.root) + os.sep
        if not str(real).startswith(root) or not real.is_file():
            return None
        return real

    def safe_frame_path(self, frame: int) -> Path | None:
        """Resolved path of ``frames/NNNNNN.png`` or None when missing or a link out of the dataset."""
        if not isinstance(frame, int) or frame < 0 or frame > 999_999:
            return None
        return self._inside(self.frames_dir / frame_file_name(frame))

    # -- ground truth (never sent to the page while labelling) -----------------------------------
    def groundtruth_row(self, frame: int) -> dict | None:
        if self.groundtruth is None or frame not in self.groundtruth.index:
            return None
        row = self.groundtruth.loc[frame]
        if getattr(row, "ndim", 1) > 1:  # duplicated frame rows: take the first
            row = row.iloc[0]
        return row.to_dict()

    def groundtruth_tips(self, frame: int):
        """((left_u, left_v), (right_u, right_v), left_visible, right_visible) or None."""
        row = self.groundtruth_row(frame)
        if row is None or not all(k in row for k in ("left_u", "left_v", "right_u", "right_v")):
            return None
        left = (float(row["left_u"]), float(row["left_v"]))
        right = (float(row["right_u"]), float(row["right_v"]))
        lv = bool(row.get("left_visible", True)) if _finite(row.get("left_visible", 1)) else True
        rv = bool(row.get("right_visible", True)) if _finite(row.get("right_visible", 1)) else True
        return left, right, lv, rv

    # -- crop window ------------------------------------------------------------------------------
    def _read_detections(self, path) -> dict:
        """Frame -> (u, v, size_px) of the best declared candidate of a ``vsaa detect`` file."""
        import pandas as pd
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"--detections: {str(path)!r} is not a file")
        from vsaa.dataset import check_sidecar_dataset

        check_sidecar_dataset(p, self.metadata.get("dataset_id", self.root.name), "--detections")
        df = pd.read_csv(p)
        need = ["frame", "u", "v", "size_px", "score", "detected"]
        missing = [c for c in need if c not in df.columns]
        if missing:
            raise ValueError(f"--detections: {p} lacks columns {missing}; expected a `vsaa detect` file")
        d = df[df["detected"].astype(int) == 1].sort_values(["frame", "score"], ascending=[True, False])
        d = d.drop_duplicates("frame")
        bad = sorted({int(f) for f in d["frame"]} - self._frame_set)
        if bad:
            raise ValueError(f"--detections: {p} has frames {bad[:5]} that are not in {self.root} (detections of "
                             "another dataset?)")
        out = {}
        for r in d.itertuples():
            if (_finite(r.u) and _finite(r.v) and -0.5 <= float(r.u) < self.width_px - 0.5
                    and -0.5 <= float(r.v) < self.height_px - 0.5):
                out[int(r.frame)] = (float(r.u), float(r.v), float(r.size_px) if _finite(r.size_px) else 0.0)
        return out

    def crop_window(self, frame: int, centre_uv=None) -> CropWindow:
        """The magnified window for ``frame``.

        Centred on ``centre_uv`` (the annotator's own click in the overview) when given, else on the
        frame's best declared detection (``detections``), else on the image centre, where the annotator
        is expected to click the intruder in the overview. The ground truth never places the crop. The
        side is the detection's size plus a margin, at least ``min_size_px``, rounded up to a multiple of
        16 and clipped to the image; the magnification is the largest integer that fits ``view_px`` (at
        most ``max_magnification``).

        Parameters
        ----------
        frame : int
        centre_uv : (float, float) or None
            Pixel (u, v) inside the image.
        """
        if not self.has_frame(frame):
            raise ValueError(f"frame: {frame!r} is not in this dataset")
        if centre_uv is not None:
            cu, cv = centre_uv
            if not (_finite(cu) and _finite(cv) and -0.5 <= float(cu) < self.width_px - 0.5
                    and -0.5 <= float(cv) < self.height_px - 0.5):
                raise ValueError(f"centre_uv: {centre_uv!r} is not allowed; expected a pixel inside the "
                                 f"{self.width_px}x{self.height_px} image")
        with self._lock:
            if centre_uv is None and frame in self._crop_cache:
                return self._crop_cache[frame]
        opts = self.crop_options
        extent = 0
        det = self.detections.get(frame)
        if centre_uv is not None:
            cu, cv, source = float(centre_uv[0]), float(centre_uv[1]), "click"
        elif det is not None:
            cu, cv, source = det[0], det[1], "detection"
            extent = math.ceil(det[2])
        else:
            cu, cv, source = (self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0, "image_centre"
        side = max(opts.min_size_px, extent + 2 * opts.margin_px)
        side = int(math.ceil(side / 16.0) * 16)
        w = min(side, self.width_px)
        h = min(side, self.height_px)
        x0 = round(cu - (w - 1) / 2.0)
        y0 = round(cv - (h - 1) / 2.0)
        x0 = min(max(x0, 0), self.width_px - w)
        y0 = min(max(y0, 0), self.height_px - h)
        mag = max(1, min(opts.max_magnification, opts.view_px // max(w, h)))
        win = CropWindow(x0, y0, w, h, mag, source)
        if centre_uv is None:
            with self._lock:
                self._crop_cache[frame] = win
        return win
