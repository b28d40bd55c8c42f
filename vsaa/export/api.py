"""``export_dataset``: any format, written atomically (see :mod:`vsaa.export`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from . import FORMATS
from .aot import aot_groundtruth, aot_text, validate_aot_groundtruth
from .coco import coco_from_groundtruth, coco_text
from .source import ExportSource, open_source
from .yolo import write_yolo

__all__ = ["ExportResult", "dataset_coco", "default_out", "export_dataset"]


@dataclass(frozen=True)
class ExportResult:
    """What an export wrote.

    Attributes
    ----------
    format : str
    out : Path
        The file (coco) or folder (aot, yolo).
    n_frames : int
    n_objects : int
        Frames with an intruder annotation.
    """

    format: str
    out: Path
    n_frames: int
    n_objects: int


def default_out(root, fmt: str) -> Path:
    """Default output: ``DIR/exports/coco.json``, ``DIR/exports/aot/``, ``DIR/exports/yolo/``.

    ``exports/`` lives beside the rendered data (like ``labels/``): it is not in the checksum list.
    """
    return Path(root) / "exports" / ("coco.json" if fmt == "coco" else fmt)


def dataset_coco(src: ExportSource) -> dict:
    """COCO document of an opened dataset (the same writer as the dataset's ``annotations.coco.json``)."""
    ds = src.dataset
    return coco_from_groundtruth(ds.groundtruth, src.width_px, src.height_px, src.mask,
                                 has_intruder=src.has_intruder, description=f"vsaa {ds.kind} dataset",
                                 info={"dataset_id": ds.dataset_id})


def export_dataset(root, fmt: str, out=None, *, force: bool = False, copy_images: bool = False) -> ExportResult:
    """Export a dataset folder as ``coco``, ``aot`` or ``yolo``.

    Parameters
    ----------
    root : path
        Dataset folder (SPEC §5).
    fmt : {"coco", "aot", "yolo"}
    out : path, optional
        Output file (coco) or folder (aot, yolo); default :func:`default_out`.
    force : bool
        Replace an existing output (atomically: the old one stays until the new one is complete).
    copy_images : bool
        aot / yolo: copy the frames instead of linking them.

    Raises
    ------
    ValueError
        Unknown format; :class:`vsaa.dataset.DatasetError` (a ValueError) for a dataset that cannot be
        exported (no masks, frames missing, calibration scene).
    FileExistsError
        ``out`` exists and ``force`` is not set.
    """
    if fmt not in FORMATS:
        raise ValueError(f"--format: {fmt!r} is not allowed; expected one of {', '.join(FORMATS)}")
    src = open_source(root)
    out = Path(out) if out is not None else default_out(src.dataset.root, fmt)
    from .source import check_overwrite, link_or_copy, write_folder_atomically, write_text_atomically

    check_overwrite(out, force)  # before any work: fail fast
    if fmt == "coco":
        doc = dataset_coco(src)
        write_text_atomically(out, coco_text(doc), force=force)
        return ExportResult(fmt, out, len(doc["images"]), len(doc["annotations"]))
    if fmt == "aot":
        doc = aot_groundtruth(src)
        problems = validate_aot_groundtruth(doc)
        if problems:  # our own writer must satisfy our reading of the schema
            raise RuntimeError(f"AOT export failed its schema check: {problems[0]}")
        (fid, sample), = doc["samples"].items()

        def fill(tmp: Path, final: Path):
            (tmp / "ImageSets").mkdir()
            (tmp / "ImageSets" / "groundtruth.json").write_text(aot_text(doc))
            for e in sample["entities"]:
                rel = Path("Images") / fid / e["img_name"]
                if not (tmp / rel).exists():
                    link_or_copy(src.dataset.root / e["frame_file"], tmp / rel, final / rel, copy_images)

        write_folder_atomically(out, fill, force=force)
        n_obj = sum(1 for e in sample["entities"] if "id" in e)
        return ExportResult(fmt, out, len(src.frames), n_obj)
    stats = {}

    def fill_yolo(tmp: Path, final: Path):
        stats.update(write_yolo(src, tmp, final, copy_images=copy_images))

    write_folder_atomically(out, fill_yolo, force=force)
    return ExportResult(fmt, out, stats["n_frames"], stats["n_labelled"])
