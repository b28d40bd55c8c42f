"""YOLO / YOLO-pose labels in the ultralytics layout (what AVOIDDS ships and ultralytics trains on).

Layout written (one folder)::

    data.yaml            train/val: images, names {0: intruder}, kpt_shape [2, 3], flip_idx [1, 0]
    images/NNNNNN.png    the dataset's frames (relative symbolic links, or copies)
    labels/NNNNNN.txt    one line per intruder: class cx cy w h  x_l y_l v_l  x_r y_r v_r

ultralytics finds a label by replacing ``/images/`` with ``/labels/`` in the image path, hence the two
sibling folders. Every frame gets a label file; an empty one marks a frame without a visible intruder
(a background image).

Conventions (ultralytics'): every coordinate is normalised by the image size with (0, 0) the image's
top-left *corner* and (1, 1) its bottom-right corner. The box is the exact mask's box (the COCO box
divided by W and H); a pixel-centre tip (u, v) is written as ((u + 0.5) / W, (v + 0.5) / H), the same
mapping ultralytics applies to boxes, so tips and boxes scale together under its augmentations.
Visibility as COCO's: 0 not in the image (written ``0 0 0``), 1 hidden, 2 visible. ``flip_idx [1, 0]``
swaps the two tips under a horizontal flip: the labels name the intruder's own left and right wing,
and a mirror image turns one into the other. Rules checked by :func:`validate_yolo_folder` are those
of ultralytics' ``verify_image_label`` for pose data: ``5 + 2 * 3`` columns, box and keypoint
coordinates within [0, 1], no negative value, class ids below ``nc``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..conventions import uv_to_normalised_texture
from ..dataset import frame_name

__all__ = ["CLASS_NAMES", "FLIP_IDX", "KPT_SHAPE", "data_yaml", "label_line", "validate_yolo_folder", "write_yolo"]

CLASS_NAMES = {0: "intruder"}
KPT_SHAPE = [2, 3]
FLIP_IDX = [1, 0]
_FMT = "{:.6f}"


def label_line(bbox_coco, keypoints, width_px: int, height_px: int, cls: int = 0) -> str:
    """One YOLO-pose label line.

    Parameters
    ----------
    bbox_coco : list of 4 float
        ``[x, y, w, h]``, COCO corner convention (pixels).
    keypoints : list of 6
        ``[u_l, v_l, vis_l, u_r, v_r, vis_r]``, pixel-centre convention.
    width_px, height_px : int

    Returns
    -------
    str
        ``cls cx cy w h x_l y_l v_l x_r y_r v_r`` (normalised, 6 decimals), no newline.
    """
    x, y, w, h = (float(b) for b in bbox_coco)
    vals = [(x + w / 2) / width_px, (y + h / 2) / height_px, w / width_px, h / height_px]
    out = [str(int(cls))] + [_FMT.format(min(max(v, 0.0), 1.0)) for v in vals]
    for i in range(0, 6, 3):
        vis = int(keypoints[i + 2])
        if vis == 0:
            out += ["0.000000", "0.000000", "0"]
            continue
        st = uv_to_normalised_texture([keypoints[i], keypoints[i + 1]], width_px, height_px)
        # a tip inside the image area maps into [0, 1); clip the last 1e-9 of rounding
        out += [_FMT.format(min(max(float(st[0]), 0.0), 1.0)), _FMT.format(min(max(float(st[1]), 0.0), 1.0)),
                str(vis)]
    return " ".join(out)


def data_yaml(info: dict) -> str:
    """``data.yaml`` text (ultralytics pose dataset), with the conventions as a comment header."""
    import yaml

    doc = {"train": "images", "val": "images", "nc": len(CLASS_NAMES), "names": dict(CLASS_NAMES),
           "kpt_shape": list(KPT_SHAPE), "flip_idx": list(FLIP_IDX),
           "kpt_names": {0: ["left_wingtip", "right_wingtip"]}}
    head = ["# vsaa YOLO-pose export of " + str(info.get("dataset_id", "?")),
            "# coordinates normalised by W and H, (0, 0) = image top-left corner; tip u (pixel centre) -> (u + 0.5) / W",
            "# keypoints: left_wingtip, right_wingtip (x y visibility; 0 not in image, 1 hidden, 2 visible)",
            "# no 'path': ultralytics resolves train/val relative to this file's folder",
            "# train and val are the same frames: split by dataset (encounter) yourself"]
    return "\n".join(head) + "\n" + yaml.safe_dump(doc, sort_keys=False)


def write_yolo(src, tmp: Path, final: Path, *, copy_images: bool = False) -> dict:
    """Fill ``tmp`` (renamed to ``final`` afterwards) with the YOLO-pose layout of ``src``.

    Parameters
    ----------
    src : vsaa.export.source.ExportSource
    tmp, final : Path
    copy_images : bool
        Copy the frames instead of linking them.

    Returns
    -------
    dict
        ``n_frames``, ``n_labelled`` (frames with an intruder line).
    """
    from .coco import encode_mask
    from .source import link_or_copy, tip_keypoints

    (tmp / "images").mkdir()
    (tmp / "labels").mkdir()
    W, H = src.width_px, src.height_px
    n_lab = 0
    for row in src.rows():
        f = int(row.frame)
        link_or_copy(src.dataset.frame_path(f), tmp / "images" / frame_name(f), final / "images" / frame_name(f),
                     copy_images)
        text = ""
        if src.has_intruder:
            mask = src.mask(f)
            if mask.any():
                _, _, bbox = encode_mask(mask)
                text = label_line(bbox, tip_keypoints(row, mask), W, H) + "\n"
                n_lab += 1
        (tmp / "labels" / frame_name(f, "txt")).write_text(text)
    (tmp / "data.yaml").write_text(data_yaml({"dataset_id": src.dataset.dataset_id}))
    return {"n_frames": len(src.frames), "n_labelled": n_lab}


def validate_yolo_folder(folder) -> list[str]:
    """Check a YOLO-pose folder by the rules of ultralytics' dataset checks (see module docstring).

    Returns
    -------
    list of str
        Problems, each naming the file; empty when valid.
    """
    import yaml
    from PIL import Image

    root = Path(folder)
    errs: list[str] = []
    try:
        data = yaml.safe_load((root / "data.yaml").read_text())
    except (OSError, yaml.YAMLError) as exc:
        return [f"data.yaml: {exc}"]
    for k in ("train", "val", "names", "kpt_shape"):
        if k not in data:
            errs.append(f"data.yaml: '{k}' is missing")
    if errs:
        return errs
    nkpt, ndim = data["kpt_shape"]
    if ndim not in (2, 3):
        errs.append(f"data.yaml: kpt_shape {data['kpt_shape']} must be [n, 2] or [n, 3]")
    flip = data.get("flip_idx")
    if flip is not None and (len(flip) != nkpt or sorted(flip) != list(range(nkpt))):
        errs.append(f"data.yaml: flip_idx {flip} must be a permutation of 0..{nkpt - 1}")
    nc = len(data["names"])
    if "nc" in data and data["nc"] != nc:
        errs.append(f"data.yaml: nc {data['nc']} != {nc} names")
    images = sorted((root / data["train"]).glob("*.png"))
    if not images:
        errs.append(f"{data['train']}: no images")
    for im_path in images:
        lb = root / "labels" / (im_path.stem + ".txt")
        try:
            with Image.open(im_path) as im:
                im.verify()
            with Image.open(im_path) as im:
                if min(im.size) < 10:
                    errs.append(f"{im_path.name}: image smaller than 10 px")
        except Exception as exc:  # noqa: BLE001 - any unreadable image is a finding
            errs.append(f"{im_path.name}: unreadable image ({exc})")
        if not lb.is_file():
            errs.append(f"{lb.name}: label file missing")
            continue
        rows = [r.split() for r in lb.read_text().strip().splitlines() if r.strip()]
        if not rows:
            continue
        try:
            a = np.array(rows, dtype=np.float32)
        except ValueError:
            errs.append(f"{lb.name}: rows of unequal length or non-numbers")
            continue
        if a.shape[1] != 5 + nkpt * ndim:
            errs.append(f"{lb.name}: {a.shape[1]} columns, a pose label needs {5 + nkpt * ndim}")
            continue
        pts = np.concatenate([a[:, 1:5].reshape(-1), a[:, 5:].reshape(-1, ndim)[:, :2].reshape(-1)])
        if pts.max() > 1:
            errs.append(f"{lb.name}: coordinates above 1 (not normalised)")
        if a.min() < 0:
            errs.append(f"{lb.name}: negative values")
        if a[:, 0].max() >= nc or np.any(a[:, 0] != np.round(a[:, 0])):
            errs.append(f"{lb.name}: class ids must be integers below {nc}")
        if ndim == 3 and not np.isin(a[:, 5:].reshape(-1, 3)[:, 2], (0, 1, 2)).all():
            errs.append(f"{lb.name}: keypoint visibility must be 0, 1 or 2")
        if len(np.unique(a, axis=0)) < len(a):
            errs.append(f"{lb.name}: duplicate rows")
    return errs
