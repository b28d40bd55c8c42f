"""``vsaa render`` and ``vsaa check`` (bpy is imported only when a render actually runs)."""

from __future__ import annotations

import json
import logging
import sys

log = logging.getLogger("vsaa.render")


def register(subparsers, parents):
    p = subparsers.add_parser(
        "render", parents=parents, help="render a dataset (Blender Cycles) from a scenario file",
        description="Render the frames, masks and ground truth of a scenario into --out (SPEC §5). Frames are "
                    "written atomically; a rerun renders only what is missing; --frames A:B renders a shard "
                    "(shards into one folder equal one run). metadata.json and the checksums are written once "
                    "every frame exists.")
    p.add_argument("scenario", help="scenario TOML file (see datasets/)")
    p.add_argument("--frames", default=None, metavar="A:B", help="frame range to render, B exclusive (a shard)")
    p.add_argument("--samples", type=int, default=None, help="Cycles samples per pixel (default: the scenario's)")
    p.add_argument("--resolution-scale", type=float, default=None, metavar="S",
                   help="scale the camera's resolution and K by S")
    p.add_argument("--device", choices=["cpu", "gpu"], default=None, help="Cycles device (default: scenario's)")
    p.add_argument("--threads", type=int, default=None, help="Cycles threads per process (0 = all cores; "
                   "does not change the pixels)")
    g = p.add_argument_group("fan-out (SPEC §10)")
    g.add_argument("--workers", type=int, default=1, help="render shards in N local worker processes (a Dask "
                   "LocalCluster); default 1 = this process")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="submit shards to a running Dask scheduler (e.g. tcp://host:8786); the output folder "
                        "must be shared with its workers")
    g.add_argument("--shard-size", type=int, default=None, metavar="K",
                   help="frames per task (one Blender process each, which also bounds memory); default: "
                        "4 shards per worker, at most 25 frames")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_render)

    p = subparsers.add_parser(
        "check", parents=parents, help="verify a rendered dataset: checksums and ground-truth fidelity",
        description="Check files and checksums, calibration targets (centroids within 0.3 px, mean within "
                    "0.05 px), wingtips against masks (2 px) and, for flyovers, the relative rotation from "
                    "five-point on SIFT matches (median < 0.1 CPAR), and the render code that made it against "
                    "today's (--rerender: one frame rendered again and compared). Exit code 1 when a check fails.")
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--flyover-tol-cpar", type=float, default=0.1, metavar="X",
                   help="flyover check: median rotation error limit in CPAR (SPEC §6.3: 0.1)")
    p.add_argument("--rerender", action="store_true",
                   help="where other (or unknown) render code made the dataset: render one frame again with "
                        "today's code and compare (a Blender start and one frame)")
    p.set_defaults(func=run_check)


def run_render(args) -> int:
    from vsaa.scenario import load_scenario

    from .engine import RenderOverrides, apply_overrides, render_dataset

    if not args.out:
        raise ValueError("--out: required for `vsaa render` (the dataset folder)")
    sc = load_scenario(args.scenario)
    sc = apply_overrides(sc, RenderOverrides(samples=args.samples, resolution_scale=args.resolution_scale,
                                             device=args.device, seed=args.seed, threads=args.threads))
    progress = not (args.no_progress or getattr(args, "quiet", False))
    if not (args.workers > 1 or args.scheduler):
        return _render_supervised(sc, args.out, args.frames, progress)
    try:
        if args.workers > 1 or args.scheduler:
            from vsaa.fanout import FanoutOptions

            from .distributed import render_distributed
            res = render_distributed(sc, args.out, frames=args.frames,
                                     fanout=FanoutOptions(workers=args.workers, scheduler=args.scheduler,
                                                          progress=progress),
                                     shard_size=args.shard_size,
                                     threads_per_worker=args.threads if args.threads is not None else 1)
        else:
            res = render_dataset(sc, args.out, frames=args.frames, progress=progress)
    except RuntimeError as exc:
        if "no GPU" in str(exc):
            print(f"vsaa render: error: {exc}", file=sys.stderr)
            return 2
        raise
    state = "complete" if res.complete else "incomplete (other shards missing)"
    print(f"vsaa render: {len(res.rendered)} frames rendered, {len(res.skipped)} already there, dataset "
          f"{state}: {res.out} ({res.seconds_per_frame:.2f} s/frame)", file=sys.stderr)
    return 0


def _render_supervised(sc, out, frames, progress) -> int:
    """Serial render in a Blender child this process supervises (Ctrl-C stops it cleanly: exit 130)."""
    import signal
    from pathlib import Path

    from vsaa.scenario import plan_frames

    from . import writer
    from .engine import parse_frame_range, renderer_settings
    from .supervise import Interrupted, render_in_child

    out = Path(out)
    plan = plan_frames(sc)
    parse_frame_range(frames, plan.n_frames)
    # Refuse another dataset's folder here already, before a Blender process starts.
    writer.check_dataset_identity(out, sc.resolved(), renderer_settings(sc), writer.groundtruth_text(plan))
    try:
        res = render_in_child(sc.resolved(), out, frames=frames, progress=progress)
    except Interrupted as exc:
        print(f"vsaa render: interrupted ({exc}); finished frames are kept in {out}, nothing half-written; "
              "rerun the same command to resume", file=sys.stderr)
        return exc.exit_code
    if res.returncode < 0:
        print(f"vsaa render: error: the Blender process died ({signal.Signals(-res.returncode).name}); finished "
              f"frames are kept in {out}; rerun to resume", file=sys.stderr)
        return 1
    if res.returncode != 0 or res.result is None:
        return res.returncode or 1
    r = res.result
    state = "complete" if r["complete"] else "incomplete (other shards missing)"
    print(f"vsaa render: {len(r['rendered'])} frames rendered, {len(r['skipped'])} already there, dataset "
          f"{state}: {r['out']} ({r['seconds_per_frame']:.2f} s/frame)", file=sys.stderr)
    return 0


def run_check(args) -> int:
    from .check import check_dataset

    if not args.flyover_tol_cpar > 0:
        raise ValueError(f"--flyover-tol-cpar: {args.flyover_tol_cpar!r} is not allowed; expected > 0")
    rep = check_dataset(args.dataset, flyover_tol_cpar=args.flyover_tol_cpar, rerender=args.rerender)
    if args.json:
        print(json.dumps({"ok": rep.ok, "results": [{"name": r.name, "ok": r.ok, "note": r.note, "summary": r.summary,
                                                     "figures": r.figures, "details": r.details}
                                                    for r in rep.results]}, indent=1, default=float))
    else:
        print(rep.text())
    return 0 if rep.ok else 1
