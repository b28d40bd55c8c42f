"""The project's one COCO writer: keypoints, boxes and instance masks as COCO tools read them.

Used for the dataset's own ``annotations.coco.json`` (``render.writer``), for ``vsaa export --format
coco`` and for the labelling tool's ``vsaa label-export`` (keypoints from an annotator instead of the
ground truth).

Conventions (COCO's, not the project's):

- ``bbox`` ``[x, y, w, h]`` is in continuous image coordinates with the image's top-left *corner* at
  (0, 0): pixel (column j, row i) covers [j, j+1) x [i, i+1). A mask whose leftmost pixel is column
  1318 has ``bbox[0] = 1318.0`` (it would be 1317.5 in the project's pixel-centre coordinates).
- ``segmentation`` is compressed RLE made by pycocotools' own encoder from the exact mask, and
  ``area`` is that mask's pixel count; ``bbox`` is pycocotools' ``toBbox`` of the same RLE, so
  ``COCO.annToMask`` reproduces the mask pixel for pixel and the box encloses it exactly.
- ``keypoints`` ``[u, v, v_flag]`` keep the pixel-centre convention (integer = pixel centre), which is
  how COCO's own keypoints are understood: integer pixel indices (Detectron2 adds 0.5 to move them to
  its continuous coordinates). Visibility 0 = not in the image (``0, 0, 0``), 1 = in the image but
  hidden, 2 = visible.
"""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from ..dataset import FORMAT_VERSION, frame_name

__all__ = [
    "CATEGORY",
    "KEYPOINT_NAMES",
    "PIXEL_CONVENTION",
    "CocoInstance",
    "coco_document",
    "coco_from_groundtruth",
    "coco_text",
    "encode_mask",
    "tips_bbox",
]

KEYPOINT_NAMES = ["left_wingtip", "right_wingtip"]
CATEGORY = {"id": 1, "name": "intruder", "supercategory": "aircraft", "keypoints": KEYPOINT_NAMES,
            "skeleton": [[1, 2]]}
PIXEL_CONVENTION = {
    "bbox": "COCO: [x, y, w, h] in continuous coordinates, image top-left corner at (0, 0); pixel (j, i) "
            "covers [j, j+1) x [i, i+1)",
    "segmentation": "compressed RLE (pycocotools.mask.encode) of the exact intruder mask; area = its pixel count",
    "keypoints": "[u, v, visibility]: pixel-centre convention (integer = pixel centre, top-left pixel centre "
                 "(0, 0)), as COCO keypoints are pixel indices; v = 0 not in image (0, 0, 0), 1 hidden, 2 visible",
}


@dataclass(frozen=True)
class CocoInstance:
    """One annotation to write.

    Attributes
    ----------
    frame : int
        Image id (the dataset frame number).
    keypoints : list of 6 numbers
        ``[u_l, v_l, vis_l, u_r, v_r, vis_r]``, pixel-centre convention.
    mask : (H, W) bool ndarray or None
        Exact silhouette: gives ``segmentation``, ``area`` and ``bbox``. Without a mask the box is the
        pixel-sized squares around the placed tips and there is no ``segmentation``.
    attributes : dict
        Extra fields stored under ``attributes`` (e.g. the annotator).
    """

    frame: int
    keypoints: list
    mask: np.ndarray | None = None
    attributes: dict = field(default_factory=dict)


def encode_mask(mask) -> tuple[dict, float, list]:
    """pycocotools RLE of a mask, its area and its COCO box.

    Parameters
    ----------
    mask : (H, W) bool ndarray

    Returns
    -------
    rle : dict
        ``{"size": [H, W], "counts": str}`` (JSON-ready compressed RLE).
    area_px : float
    bbox : list of 4 floats, ``[x, y, w, h]`` (COCO corner convention)
    """
    from pycocotools import mask as mask_utils

    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask: expected an (H, W) array, got shape {m.shape}")
    rle = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
    area = float(mask_utils.area(rle))
    bbox = [float(x) for x in mask_utils.toBbox(rle)]
    return {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")}, area, bbox


def tips_bbox(keypoints) -> list | None:
    """COCO box ``[x, y, w, h]`` around the placed tips (one pixel-sized square each), or None.

    A tip at pixel-centre coordinate u lies at the continuous coordinate u + 0.5; its pixel-sized
    square spans [u, u + 1).
    """
    pts = [(keypoints[i], keypoints[i + 1]) for i in range(0, len(keypoints), 3) if keypoints[i + 2] > 0]
    if not pts:
        return None
    us, vs = [p[0] for p in pts], [p[1] for p in pts]
    return [float(min(us)), float(min(vs)), float(max(us) - min(us) + 1.0), float(max(vs) - min(vs) + 1.0)]


def _round(x, nd):
    return float(round(float(x), nd)) if nd is not None else float(x)


def coco_document(frames: Iterable[int], width_px: int, height_px: int, instances: Iterable[CocoInstance], *,
                  description: str, info: dict | None = None, keypoint_decimals: int | None = None) -> dict:
    """COCO document (keypoints + instance segmentation) of one dataset.

    Parameters
    ----------
    frames : iterable of int
        Every frame of the dataset: one ``images`` entry each, ``file_name`` ``frames/NNNNNN.png``
        relative to the dataset folder.
    width_px, height_px : int
    instances : iterable of CocoInstance
        At most one per frame; an instance with an empty mask and no placed tip is skipped.
    description : str
    info : dict, optional
        Merged into ``info``.
    keypoint_decimals : int, optional
        Round keypoint coordinates (labels are stored to 1e-4 px); None keeps full precision.

    Returns
    -------
    dict
        JSON-ready (no NaN).
    """
    frames = [int(f) for f in frames]
    known = set(frames)
    images = [{"id": f, "file_name": f"frames/{frame_name(f)}", "width": int(width_px), "height": int(height_px)}
              for f in frames]
    anns = []
    for inst in instances:
        if inst.frame not in known:
            raise ValueError(f"instances: frame {inst.frame} is not one of the dataset's frames")
        kps = []
        for i in range(0, 6, 3):
            vis = int(inst.keypoints[i + 2])
            if vis not in (0, 1, 2):
                raise ValueError(f"keypoints: visibility {vis!r} of frame {inst.frame}; allowed 0, 1, 2")
            kps += ([0, 0, 0] if vis == 0 else [_round(inst.keypoints[i], keypoint_decimals),
                                                 _round(inst.keypoints[i + 1], keypoint_decimals), vis])
        ann = {"id": len(anns) + 1, "image_id": inst.frame, "category_id": 1, "iscrowd": 0}
        if inst.mask is not None and np.any(inst.mask):
            if inst.mask.shape != (height_px, width_px):
                raise ValueError(f"mask: frame {inst.frame} mask is {inst.mask.shape[::-1]}, the image "
                                 f"{width_px}x{height_px}")
            rle, area, bbox = encode_mask(inst.mask)
            ann.update(segmentation=rle, area=area, bbox=bbox)
        else:
            bbox = tips_bbox(kps)
            if bbox is None:
                continue  # nothing visible and nothing placed: no annotation
            ann.update(area=float(bbox[2] * bbox[3]), bbox=bbox)
        ann.update(keypoints=kps, num_keypoints=sum(1 for i in range(2, 6, 3) if kps[i] > 0))
        if inst.attributes:
            ann["attributes"] = dict(inst.attributes)
        anns.append(ann)
    doc_info = {"description": description, "version": FORMAT_VERSION, "pixel_convention": PIXEL_CONVENTION,
                "image_root": "the dataset folder (file_name is relative to it)"}
    doc_info.update(info or {})
    return {"info": doc_info, "licenses": [], "images": images, "annotations": anns,
            "categories": [dict(CATEGORY)]}


def coco_from_groundtruth(groundtruth, width_px: int, height_px: int, read_mask: Callable[[int], np.ndarray], *,
                          has_intruder: bool, description: str, info: dict | None = None) -> dict:
    """COCO document of a dataset's ground truth: tips from ``groundtruth.csv``, masks from ``read_mask``.

    A frame whose mask has no intruder pixel gets no annotation (the intruder is out of view, hidden or
    smaller than a pixel sample); its tips stay in ``groundtruth.csv``. Keypoint visibility follows
    :func:`vsaa.export.source.tip_keypoints`.

    Parameters
    ----------
    groundtruth : pandas.DataFrame
        ``groundtruth.csv``.
    width_px, height_px : int
    read_mask : callable
        ``read_mask(frame) -> (H, W) bool ndarray``.
    has_intruder : bool
        False (flyover, calibration): images only.
    description : str
    """
    from .source import tip_keypoints

    gt = groundtruth.sort_values("frame")
    frames = [int(f) for f in gt["frame"]]

    def instances():
        if not has_intruder:
            return
        for row in gt.itertuples(index=False):
            f = int(row.frame)
            mask = read_mask(f)
            if not mask.any():
                continue
            yield CocoInstance(f, tip_keypoints(row, mask), mask)

    return coco_document(frames, width_px, height_px, instances(), description=description, info=info)


def coco_text(doc: dict) -> str:
    """Deterministic JSON text of a COCO document (NaN refused)."""
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def now_utc() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
