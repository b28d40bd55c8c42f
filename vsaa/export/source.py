"""What every export reads from a dataset (SPEC §5), checked once, and how every export writes.

An export reads ``groundtruth.csv``, ``metadata.json`` and the exact intruder masks; it refuses a
dataset it cannot export faithfully (no masks, frames missing, a calibration scene) with one line that
says what is wrong and what to do. Outputs are written atomically: a file through a temporary file and a
rename, a folder as a temporary sibling renamed into place, so an interrupted export leaves the old
output (or none), never half of a new one, and an existing output is replaced only when asked.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..dataset import Dataset, DatasetError, atomic_write_text, frame_name

__all__ = [
    "INTRUDER_KINDS",
    "TIP_ON_MASK_PX",
    "ExportSource",
    "check_overwrite",
    "link_or_copy",
    "mask_bool",
    "open_source",
    "tip_keypoints",
    "write_folder_atomically",
    "write_text_atomically",
]

#: Dataset kinds whose frames carry an intruder (ground-truth tips and masks).
INTRUDER_KINDS = ("encounter", "sweep")
#: Kinds an export accepts: intruder datasets and intruder-free flyovers (false-alarm frames).
EXPORTABLE_KINDS = INTRUDER_KINDS + ("flyover",)
#: A projected tip counts as visible (COCO v = 2) when an intruder pixel lies within this distance.
TIP_ON_MASK_PX = 2.0
TIP_COLUMNS = ("left_u", "left_v", "right_u", "right_v", "left_visible", "right_visible")


def mask_bool(mask) -> np.ndarray:
    """(H, W) bool intruder silhouette from a mask image (0 background, anything else intruder)."""
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m[..., 0]
    if m.ndim != 2:
        raise ValueError(f"mask: expected an (H, W) image, got shape {m.shape}")
    return m > 0


def read_mask_file(path: Path) -> np.ndarray:
    """(H, W) bool mask from a PNG (read with OpenCV, as the renderer writes it)."""
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise DatasetError(f"{path}: not a readable mask image")
    return mask_bool(m)


def tip_keypoints(row, mask: np.ndarray | None) -> list:
    """COCO-style keypoints ``[u_l, v_l, vis_l, u_r, v_r, vis_r]`` of one ground-truth row.

    Coordinates stay in the project's pixel-centre convention. Visibility: 2 = the tip projects into
    the image and an intruder pixel lies within :data:`TIP_ON_MASK_PX` of it; 1 = in the image but no
    intruder pixel near it (hidden, e.g. behind terrain or the fuselage); 0 = outside the image or
    behind the camera, written as ``0, 0, 0`` as COCO asks.

    Parameters
    ----------
    row : namedtuple or mapping
        A ``groundtruth.csv`` row with ``left_u, left_v, right_u, right_v, left_visible, right_visible``.
    mask : (H, W) bool ndarray or None
        The frame's silhouette; None counts as empty.
    """
    get = (lambda k: row[k]) if isinstance(row, dict) else (lambda k: getattr(row, k))
    if mask is not None and mask.any():
        ys, xs = np.nonzero(mask)
    else:
        ys = xs = np.zeros(0)
    kps: list = []
    for side in ("left", "right"):
        u, v = float(get(f"{side}_u")), float(get(f"{side}_v"))
        if not (_truthy(get(f"{side}_visible")) and np.isfinite(u) and np.isfinite(v)):
            kps += [0.0, 0.0, 0]
            continue
        near = len(xs) > 0 and float(np.min((xs - u) ** 2 + (ys - v) ** 2)) <= TIP_ON_MASK_PX ** 2
        kps += [u, v, 2 if near else 1]
    return kps


def _truthy(x) -> bool:
    if isinstance(x, str):
        return x.strip().lower() in ("true", "1", "yes")
    try:
        return bool(x) and not (isinstance(x, float) and np.isnan(x))
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class ExportSource:
    """A dataset opened and checked for export.

    Attributes
    ----------
    dataset : Dataset
    has_intruder : bool
        False for an intruder-free flyover (every frame is a false-alarm frame).
    """

    dataset: Dataset
    has_intruder: bool

    @property
    def frames(self) -> list[int]:
        return [int(f) for f in self.dataset.frames]

    @property
    def width_px(self) -> int:
        return self.dataset.camera.width_px

    @property
    def height_px(self) -> int:
        return self.dataset.camera.height_px

    def mask(self, frame: int) -> np.ndarray:
        """(H, W) bool silhouette of ``frame`` (all False on a flyover without masks)."""
        p = self.dataset.mask_path(frame)
        if not self.has_intruder and not p.is_file():
            return np.zeros((self.height_px, self.width_px), bool)
        m = read_mask_file(p)
        if m.shape != (self.height_px, self.width_px):
            raise DatasetError(f"{p}: mask is {m.shape[1]}x{m.shape[0]}, the camera is "
                               f"{self.width_px}x{self.height_px}")
        return m

    def rows(self):
        """``groundtruth.csv`` rows as namedtuples, in frame order."""
        return self.dataset.groundtruth.sort_values("frame").itertuples(index=False)


def open_source(root) -> ExportSource:
    """Open ``root`` for export; raise :class:`DatasetError` (one line) if it cannot be exported.

    Refused: a folder that is not a finished dataset, a calibration scene (its masks hold target ids,
    not an intruder), an intruder dataset without ``masks/`` or with frame or mask files missing.
    """
    # Dataset.open parses groundtruth.csv with round_trip precision, so exported keypoints equal the
    # renderer's float64 model (and its annotations.coco.json) exactly.
    ds = Dataset.open(root)
    kind = ds.kind
    if kind not in EXPORTABLE_KINDS:
        raise DatasetError(f"{ds.root}: kind {kind!r} cannot be exported (allowed: {', '.join(EXPORTABLE_KINDS)}); "
                           "a calibration scene has targets.csv, not an intruder")
    gt = ds.groundtruth
    has_intruder = kind in INTRUDER_KINDS
    if has_intruder:
        missing_cols = [c for c in TIP_COLUMNS + ("t_s", "range_m") if c not in gt.columns]
        if missing_cols:
            raise DatasetError(f"{ds.root / 'groundtruth.csv'}: columns {missing_cols} are missing "
                               f"(a {kind} dataset has them, SPEC §5)")
        if not (ds.root / "masks").is_dir():
            raise DatasetError(f"{ds.root}: masks/ is missing; the exports take boxes and segmentation from the "
                               "exact intruder masks (re-render the dataset with `vsaa render`)")
    frames = [int(f) for f in gt["frame"]]
    if len(set(frames)) != len(frames):
        raise DatasetError(f"{ds.root / 'groundtruth.csv'}: frame numbers repeat")
    dirs = ("frames", "masks") if has_intruder else ("frames",)
    for d in dirs:
        absent = [frame_name(f) for f in frames if not (ds.root / d / frame_name(f)).is_file()]
        if absent:
            shown = ", ".join(absent[:3]) + (", ..." if len(absent) > 3 else "")
            raise DatasetError(f"{ds.root}: {len(absent)} of {len(frames)} files missing in {d}/ ({shown}); "
                               "the render is incomplete: rerun `vsaa render` to finish it")
    return ExportSource(ds, has_intruder)


# ----------------------------------------------------------------------------------------------- writing
def check_overwrite(out: Path, force: bool) -> None:
    """Refuse to replace an existing output unless ``force``."""
    if out.exists() and not force:
        raise FileExistsError(f"--out: {out} exists; pass --force to replace it")


def write_text_atomically(out: Path, text: str, force: bool = False) -> Path:
    """Write a file through a temporary file with a unique name and a rename."""
    out = Path(out)
    check_overwrite(out, force)
    if out.is_dir():
        raise FileExistsError(f"--out: {out} is a folder; this format writes one file")
    atomic_write_text(out, text)
    return out


def write_folder_atomically(out: Path, fill, force: bool = False) -> Path:
    """Build a folder output in a temporary sibling, then rename it into place.

    Parameters
    ----------
    out : Path
        Final folder.
    fill : callable
        ``fill(tmp_dir: Path, final_dir: Path)`` writes the folder's content into ``tmp_dir``
        (``final_dir`` is where it will live, for relative links).
    force : bool
        Replace an existing ``out`` (the old one is removed only after the new one is complete).
    """
    out = Path(out).absolute()
    check_overwrite(out, force)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out: {out} is a file; this format writes a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    old = None
    try:
        fill(tmp, out)
        os.chmod(tmp, 0o777 & ~_umask())
        if out.exists():
            if not force:  # appeared while we were writing (another export)
                raise FileExistsError(f"--out: {out} exists; pass --force to replace it")
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.rmdir(old)
            os.replace(out, old)
        try:
            os.replace(tmp, out)
        except OSError as exc:  # a folder created there meanwhile: renaming onto it fails
            raise FileExistsError(f"--out: {out} could not be put in place ({exc.strerror})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not out.exists():
            os.replace(old, out)  # put the previous output back
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return out


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def link_or_copy(src: Path, dst: Path, final_dst: Path, copy: bool) -> None:
    """Make ``dst`` a relative symbolic link to ``src`` (valid once ``dst``'s folder is renamed to
    ``final_dst``'s), or a copy when ``copy`` is set or links are not supported."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if not copy:
        try:
            os.symlink(os.path.relpath(Path(src).absolute(), final_dst.parent), dst)
            return
        except OSError:
            pass  # e.g. a file system without symbolic links: copy instead
    shutil.copyfile(src, dst)
