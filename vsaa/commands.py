"""Subcommands of the world model: ``vsaa scenario`` and ``vsaa world-report``."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

log = logging.getLogger("vsaa.commands")


def register(subparsers, parents):
    p = subparsers.add_parser("scenario", parents=parents,
                              help="validate a scenario file and print it fully resolved",
                              description="Validate a TOML scenario; print it with every default filled in "
                                          "(TOML, or JSON with --json). Exit code 2 on an invalid file.")
    p.add_argument("file", help="scenario TOML file")
    p.add_argument("--json", action="store_true", help="print JSON instead of TOML")
    p.add_argument("--summary", action="store_true", help="also print the frame plan (frames, intruder size)")
    p.set_defaults(func=run_scenario)

    p = subparsers.add_parser("world-report", parents=parents,
                              help="plot the flight paths, an encounter and the feature-point scene",
                              description="Write PNG plots and a CSV summary of the own-aircraft paths "
                                          "(sinusoidal, zigzag), an encounter and the 350-point prism into "
                                          "--out (default reports/demo/world).")
    p.set_defaults(func=run_world_report)


def run_scenario(args) -> int:
    import tomli_w

    from .dataset import atomic_write_text, check_output_file
    from .scenario import load_scenario, plan_frames
    if args.out:
        check_output_file(args.out)
    sc = load_scenario(args.file)
    if args.seed is not None:
        sc = sc.with_overrides(seed=args.seed)
    resolved = sc.resolved()
    text = json.dumps(resolved, indent=2) if args.json else tomli_w.dumps(_drop_none(resolved))
    out = sys.stdout
    if args.out:
        atomic_write_text(Path(args.out), text)
        log.info("wrote %s", args.out)
    else:
        out.write(text if text.endswith("\n") else text + "\n")
    if args.summary:
        plan = plan_frames(sc)
        gt = plan.groundtruth
        print(f"# {plan.n_frames} frames, camera {plan.camera.name} {plan.camera.width_px}x"
              f"{plan.camera.height_px}, fx={plan.camera.fx_px:.2f} px, CPAR {plan.camera.cpar_deg_per_px:.4f} "
              "deg/px", file=sys.stderr)
        if "span_px" in gt:
            print(f"# intruder span {gt.span_px.min():.1f}-{gt.span_px.max():.1f} px, range "
                  f"{gt.range_m.min():.0f}-{gt.range_m.max():.0f} m", file=sys.stderr)
    return 0


def _drop_none(d):
    """TOML has no null: drop keys whose value is None (they mean 'use the default')."""
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    return d


def run_world_report(args) -> int:
    from .report_world import write_world_report
    out = Path(args.out or "reports/demo/world")
    files = write_world_report(out, seed=args.seed or 0)
    for f in files:
        print(f)
    return 0
