"""``vsaa export DIR --format coco|aot|yolo [--out PATH] [--force]``."""

from __future__ import annotations

import logging

from . import FORMATS

log = logging.getLogger("vsaa.export")

__all__ = ["register", "run_export"]


def register(subparsers, parents):
    p = subparsers.add_parser(
        "export", parents=parents, help="export a dataset as COCO (with masks), AOT groundtruth.json or YOLO-pose",
        description="Write a dataset's ground truth in a format the field's tools read. coco: one JSON file "
                    "(keypoints, corner-convention bbox, RLE masks; default DIR/exports/coco.json). aot: a folder "
                    "with ImageSets/groundtruth.json (Airborne Object Tracking schema) and Images/<flight_id>/ "
                    "(default DIR/exports/aot). yolo: a folder with data.yaml, images/ and labels/ in the "
                    "ultralytics pose layout (default DIR/exports/yolo). Outputs are written atomically and an "
                    "existing one is replaced only with --force.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (SPEC §5): encounter, sweep or flyover")
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.add_argument("--copy-images", action="store_true",
                   help="aot/yolo: copy the frames instead of relative symbolic links")
    p.set_defaults(func=run_export)


def run_export(args) -> int:
    from .api import export_dataset

    try:
        res = export_dataset(args.dataset, args.format, args.out, force=args.force, copy_images=args.copy_images)
    except FileExistsError as exc:
        raise ValueError(str(exc)) from None  # one line, exit 2
    print(f"vsaa export: {args.format}: {res.n_objects} intruder annotations over {res.n_frames} frames -> {res.out}")
    return 0
