"""Exports of a dataset (SPEC §5) in the formats the field's tools read (pure Python, no bpy).

======  ==========================================  =====================================================
format  what is written                              pixel convention
======  ==========================================  =====================================================
coco    one JSON file: keypoints, bbox, RLE masks   bbox: corner (top-left corner (0, 0));
                                                    keypoints: pixel centres
aot     ``ImageSets/groundtruth.json`` and           bb [left, top, w, h]: corner
        ``Images/<flight_id>/<img_name>`` links
yolo    ``data.yaml``, ``images/``, ``labels/``      normalised by W, H with (0, 0) the top-left corner;
                                                    tip u -> (u + 0.5) / W
======  ==========================================  =====================================================

:func:`export_dataset` writes any of them atomically; :func:`vsaa.export.aot.aot_groundtruth` and
:func:`vsaa.export.coco.coco_from_groundtruth` return the documents for code that needs them in memory.
"""

from __future__ import annotations

import importlib

FORMATS = ("coco", "aot", "yolo")

# Lazy attributes: ``vsaa --help`` imports this package's CLI, which must not pull in pandas.
_WHERE = {
    "ExportResult": "api", "dataset_coco": "api", "default_out": "api", "export_dataset": "api",
    "aot_groundtruth": "aot", "merge_aot_groundtruth": "aot", "validate_aot_groundtruth": "aot",
    "CocoInstance": "coco", "coco_document": "coco", "coco_from_groundtruth": "coco",
    "ExportSource": "source", "open_source": "source",
    "validate_yolo_folder": "yolo", "write_yolo": "yolo",
}

__all__ = [
    "FORMATS",
    "CocoInstance",
    "ExportResult",
    "ExportSource",
    "aot_groundtruth",
    "coco_document",
    "coco_from_groundtruth",
    "dataset_coco",
    "default_out",
    "export_dataset",
    "merge_aot_groundtruth",
    "open_source",
    "validate_aot_groundtruth",
    "validate_yolo_folder",
    "write_yolo",
]


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
