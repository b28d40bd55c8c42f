"""``vsaa detect`` and ``vsaa benchmark`` (issue 13)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

log = logging.getLogger("vsaa.detect")


def _method_options(text):
    if not text:
        return {}
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--options: {text!r} is not a JSON object: {exc}") from None
    if not isinstance(d, dict):  # a bad command-line value: ValueError = exit 2 with the message
        raise ValueError(f"--options: {text!r} is not allowed; expected a JSON object of option fields")  # noqa: TRY004
    return d


def register(subparsers, parents):
    from .egomotion import SOURCES
    from .registry import METHODS

    p = subparsers.add_parser(
        "detect", parents=parents, help="detect the intruder in every frame of a dataset (issue 13)",
        description="Run a detector over the frames of a dataset in order and write one row per candidate: "
                    "frame, candidate_id, u, v, size_px, score, above_horizon (1/0/-1, from the camera "
                    "attitude), detected (1 = declared at the detector's operating point, one per blob), span_px "
                    "(the wingtip-span estimate of the confirmation stage; empty for other detectors), merged_into "
                    "(for a declared duplicate on the same blob: the candidate_id it was merged into; -1 "
                    "elsewhere). A JSON sidecar "
                    "beside --out records the method, options, attitude source and per-frame status/time.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (SPEC §5)")
    p.add_argument("--method", required=True, choices=sorted(METHODS),
                   help="baseline (the wingtip extractor's candidate pass), sztaki (edge density, sky blob "
                        "filter, terrain inter-frame), cmo_hmm / cmo_viterbi (CMO + HMM track-before-detect), "
                        "stabilised (ground-stabilised differencing + the HMM bank), <base>_confirmed "
                        "(clear-sky check + M-of-N persistence over sztaki / stabilised), terrain_change (CMO + "
                        "HMM above the horizon, change against the median of ground-stabilised old frames below), "
                        "sense (the fused stage: sztaki_confirmed above the horizon line, terrain_change's change "
                        "below)")
    p.add_argument("--options", default=None, metavar="JSON",
                   help='method options as a JSON object, e.g. \'{"declare_score": 0.6}\'')
    p.add_argument("--attitude", choices=list(SOURCES), default="groundtruth",
                   help="camera attitude for ego-motion compensation and above_horizon: the dataset's "
                        "ground truth (default), estimated from the frames (homography solver), or none")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_detect)

    p = subparsers.add_parser(
        "benchmark", parents=parents, help="render, detect and score an encounter suite (issue 13)",
        description="Render the suite's missing datasets into --out/datasets (resumable), run the detectors, "
                    "score them in AOT terms (frame-level and encounter-level detection rates, first-detection "
                    "range and time to CPA, false positives per image and per hour on intruder-free frames, "
                    "by background and span) at their own and at a threshold tuned on the tune scenarios, run "
                    "the detection -> wingtips -> alpha -> EKF chain beside the ground-truth-tips chain, and "
                    "write table.csv/table.md and plots. Suite format: datasets/suite/suite.toml.")
    p.add_argument("suite", metavar="SUITE", help="suite TOML, or a folder holding suite.toml")
    p.add_argument("--methods", default="baseline,sztaki,cmo_hmm",
                   help="comma-separated detectors (default baseline,sztaki,cmo_hmm)")
    p.add_argument("--attitude", choices=list(SOURCES), default="groundtruth")
    p.add_argument("--target-fppi", type=float, default=1e-4,
                   help="false positives per frame allowed on the tune frames for the tuned threshold (1e-4)")
    p.add_argument("--no-render", action="store_true", help="fail instead of rendering missing datasets")
    p.add_argument("--skip-missing", action="store_true",
                   help="with --no-render: leave out scenarios not rendered yet (listed as not measured)")
    p.add_argument("--any-render-code", action="store_true",
                   help="score rendered datasets that other render code made without re-rendering one of their "
                        "frames to check them (listed as unchecked in table.md and benchmark.json)")
    p.add_argument("--thresholds-from", default=None, metavar="BENCHMARK_JSON",
                   help="score a suite with no tune scenario at the thresholds another benchmark tuned "
                        "(its benchmark.json or folder; e.g. reports/suite-fg for datasets/suite-fa)")
    p.add_argument("--no-chain", action="store_true", help="skip the detection -> EKF chain")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--workers", type=int, default=1, help="render / detect in N local processes (Dask)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run on a Dask scheduler")
    p.set_defaults(func=run_benchmark_cmd)


def run_detect(args) -> int:
    from vsaa.dataset import Dataset, check_output_file

    from .io import detect_dataset, write_detections

    if not args.out:
        raise ValueError("--out: required for `vsaa detect` (the detections CSV)")
    if not str(args.out).lower().endswith(".csv"):
        raise ValueError(f"--out: {args.out!r} is not allowed; expected a .csv file name")
    # refused before the frames are read, not after minutes of detection
    check_output_file(args.out)
    check_output_file(Path(args.out).with_suffix(".json"), "--out (its .json sidecar)")
    ds = Dataset.open(args.dataset)
    table, info = detect_dataset(ds, args.method, options=_method_options(args.options), attitude=args.attitude,
                                 progress=not (args.no_progress or args.quiet))
    write_detections(table, info, Path(args.out))
    if not args.quiet:
        n_dec = int(table["detected"].sum())
        n_merged = int((table["merged_into"] >= 0).sum())
        frames_dec = table.loc[table["detected"] == 1, "frame"].nunique()
        print(f"detect {args.method}: {len(info['frames'])} frames, {len(table)} candidates, {n_dec} declared on "
              f"{frames_dec} frames ({n_merged} duplicates merged into them), median {info['median_ms_per_frame']:.1f} ms/frame -> {args.out}")
    return 0


def run_benchmark_cmd(args) -> int:
    from vsaa.fanout import FanoutOptions

    from .benchmark import BenchmarkOptions, run_benchmark

    if not args.out:
        raise ValueError("--out: required for `vsaa benchmark` (the output folder)")
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    opts = BenchmarkOptions(methods=methods, attitude=args.attitude, target_fppi=args.target_fppi,
                            render=not args.no_render, skip_missing=args.skip_missing, chain=not args.no_chain,
                            plots=not args.no_plots, render_code="any" if args.any_render_code else "check",
                            thresholds_from=args.thresholds_from)
    fan = FanoutOptions(workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
    res = run_benchmark(args.suite, args.out, opts, fan)
    if not args.quiet:
        print((Path(args.out) / "table.md").read_text())
        print(f"benchmark: {len(res['summary']['scenarios'])} scenarios -> {args.out} "
              f"({res['summary']['seconds']:.0f} s)")
    return 0
