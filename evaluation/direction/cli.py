"""``vsaa wingtips``, ``vsaa direction`` and ``vsaa direction-study`` (thesis 1)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import pandas as pd

from vsaa.conventions import fold_line_angle_deg

from .alpha import DirectionOptions, estimate_alpha
from .io import groundtruth_tips, level_rotations, read_tips
from .studies import write_csv
from .tables import wingtips_table  # re-exported (in __all__); lives there so study13 needs no cli import

log = logging.getLogger(__name__)

__all__ = ["direction_table", "register", "run_direction", "run_study", "run_wingtips", "wingtips_table"]


def register(subparsers, parents):
    p = subparsers.add_parser("wingtips", parents=parents,
                              help="extract the intruder's wingtips on every frame of a dataset (thesis 1.3)")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (SPEC §5)")
    p.add_argument("--subpixel", action="store_true", help="write the sub-pixel variant in the main columns")
    p.add_argument("--roi-from-groundtruth", action="store_true",
                   help="seed the region of interest at the ground-truth centroid (default: full-frame search)")
    p.add_argument("--track", action="store_true",
                   help="seed each frame's region of interest at the previous frame's blob (full-frame search "
                        "when that fails): the fast path for sequences")
    p.add_argument("--detections", default=None, metavar="FILE.csv",
                   help="region of interest at each frame's best declared detection (a `vsaa detect` file); a "
                        "frame without one is reported as ok=False, reason no_detection")
    p.add_argument("--frames", default=None, help="A:B, a slice of frame indices")
    p.set_defaults(func=run_wingtips)

    p = subparsers.add_parser("direction", parents=parents,
                              help="relative direction angle alpha per frame (thesis 1, SPEC §7.1)")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (SPEC §5)")
    p.add_argument("--wingtips", default=None, metavar="FILE.csv",
                   help="tips from `vsaa wingtips` or a label CSV (default: ground-truth tips)")
    p.add_argument("--min-elevation-deg", type=float, default=DirectionOptions().min_elevation_deg,
                   help="not estimable within this angle of the horizontal plane (default %(default)s)")
    p.set_defaults(func=run_direction)

    p = subparsers.add_parser("direction-study", parents=parents,
                              help="thesis 1.1-1.3 studies: CSV tables, PNG figures, booklet vs ours")
    p.add_argument("--quick", action="store_true", help="coarse grids (seconds)")
    p.add_argument("--dataset", action="append", default=[], metavar="DIR",
                   help="rendered sweep dataset for 1.3 (repeatable); default: synthetic frames")
    p.add_argument("--labels", action="append", default=[], metavar="CSV",
                   help="label CSV for the (single) --dataset (repeatable)")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=run_study)


def _frame_slice(frames, spec):
    if not spec:
        return frames
    try:
        a, b = (int(x) if x else None for x in spec.split(":"))
    except ValueError:
        raise ValueError(f"--frames: {spec!r} is not allowed; expected A:B") from None
    return frames[(frames >= (a or 0)) & (frames < (b if b is not None else np.iinfo(np.int64).max))]


def direction_table(ds, tips: pd.DataFrame | None = None, *, options: DirectionOptions | None = None) -> pd.DataFrame:
    """alpha per frame from ``tips`` (see :func:`.io.read_tips`) or from the ground-truth tips."""
    if tips is None:
        tips = groundtruth_tips(ds)
        cen = tips[["centroid_u", "centroid_v"]].to_numpy(float)
        source = "groundtruth"
    else:
        cen = None
        source = str(tips["source"].iloc[0]) if len(tips) else "file"
    a = tips[["left_u", "left_v"]].to_numpy(float)
    b = tips[["right_u", "right_v"]].to_numpy(float)
    valid = tips["valid"].to_numpy(bool)
    # invalid rows (tip not visible, extraction failed) are reported with their own reason
    a = np.where(valid[:, None], a, np.nan)
    frames = tips["frame"].to_numpy()
    R = level_rotations(ds, frames)
    res = estimate_alpha(a, b, cen, ds.K, R_level_from_cam=R, options=options)
    reason = np.where(valid, res.reason, tips["reason"].to_numpy(object))
    out = pd.DataFrame({"frame": frames, "alpha_deg": res.alpha_deg, "estimable": res.estimable,
                        "reason": reason, "source": source})
    gt = ds.groundtruth
    if "alpha_true_deg" in gt.columns:
        truth = gt.set_index("frame")["alpha_true_deg"].reindex(frames).to_numpy(float)
        out["alpha_true_deg"] = truth
        out["error_deg"] = fold_line_angle_deg(res.alpha_deg - truth)
    return out


def run_wingtips(args) -> int:
    from vsaa.dataset import Dataset, check_output_file

    if not args.out:
        raise ValueError("--out: required (the output CSV)")
    check_output_file(args.out)  # before minutes of extraction
    ds = Dataset.open(args.dataset)
    frames = _frame_slice(ds.frames, args.frames)
    if args.detections and (args.roi_from_groundtruth or args.track):
        raise ValueError("--detections: not allowed together with --roi-from-groundtruth or --track (one source "
                         "of the region of interest)")
    dets = None
    if args.detections:
        from evaluation.detection.io import read_detections
        dets = read_detections(args.detections, ds)
    df = wingtips_table(ds, frames, subpixel=args.subpixel, roi_from_groundtruth=args.roi_from_groundtruth,
                        track=args.track, detections=dets)
    write_csv(df, Path(args.out))
    n_ok = int(df["ok"].sum())
    if not args.quiet:
        print(f"wingtips: {n_ok}/{len(df)} frames ok -> {args.out}")
        for r, n in df.loc[~df["ok"], "reason"].value_counts().items():
            print(f"  {r}: {n}")
    return 0


def run_direction(args) -> int:
    from vsaa.dataset import Dataset, check_output_file

    if not args.out:
        raise ValueError("--out: required (the output CSV)")
    check_output_file(args.out)
    ds = Dataset.open(args.dataset)
    tips = read_tips(args.wingtips, ds) if args.wingtips else None
    df = direction_table(ds, tips, options=DirectionOptions(min_elevation_deg=args.min_elevation_deg))
    write_csv(df, Path(args.out))
    if not args.quiet:
        msg = f"direction: {int(df['estimable'].sum())}/{len(df)} frames estimable"
        if "error_deg" in df.columns and df["estimable"].any():
            e = np.abs(df.loc[df["estimable"], "error_deg"])
            msg += f"; |alpha error| median {e.median():.3g} deg, p90 {e.quantile(0.9):.3g} deg"
        print(msg + f" -> {args.out}")
    return 0


def run_study(args) -> int:
    from .studies import StudyOptions, run_geometry_studies
    from .study13 import Study13Options, run_study13

    if not args.out:
        raise ValueError("--out: required (the output folder)")
    if args.labels and len(args.dataset) != 1:
        raise ValueError("--labels: needs exactly one --dataset (labels belong to one dataset)")
    out = Path(args.out)
    seed = 0 if args.seed is None else args.seed
    t0 = time.perf_counter()
    tabs = run_geometry_studies(out, StudyOptions(quick=args.quick, seed=seed), plots=not args.no_plots)
    tabs13 = run_study13(out, Study13Options(quick=args.quick, seed=seed), datasets=args.dataset,
                         labels=args.labels, plots=not args.no_plots)
    summary = pd.concat([tabs["summary_1_1_1_2"], tabs13["summary_1_3"]], ignore_index=True)
    write_csv(summary, out / "summary.csv")
    if not args.quiet:
        for _, r in summary.iterrows():
            print(f"[{r['claim']}] booklet: {r['booklet']}\n    ours: {r['ours']}")
        print(f"direction-study: tables and figures in {out} ({time.perf_counter() - t0:.1f} s)")
    return 0
