"""``vsaa rotation-study``: the thesis 2 camera-rotation error study (SPEC §7.4, §8).

Writes ``DIR/pairs.csv`` (one row per frame pair and solver), ``DIR/summary.csv`` (path, condition,
step, cpar_deg_px, solver, axis, mean_deg, median_deg, std_deg, n_pairs, n_failed),
``DIR/sensitivity.csv`` and ``DIR/table1.md`` (our Table 1 beside the booklet's, the 2.1-2.4 claims,
the sensitivity to the unknown set-up values).

With ``--dataset FLYOVER`` the same solvers run on features matched between rendered frames (SIFT, ORB
or AKAZE) and the command writes ``pairs.csv``, ``summary.csv`` and ``dataset.md`` instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import time
from pathlib import Path

import pandas as pd

from .report import write_table1
from .solvers import SOLVER_NAMES
from .study import StudyOptions, quick_options, run_grid, summarise

NAME = "rotation-study"
log = logging.getLogger("vsaa.rotation")

SENSITIVITY = {"altitude_m": (80.0, 200.0), "speed_mps": (18.0, 35.0), "amplitude_m": (20.0, 60.0),
               "euler_frame": ("camera",), "euler_mode": ("attitude",)}


def _floats(text):
    return tuple(float(x) for x in text.split(",") if x.strip())


def _ints(text):
    return tuple(int(x) for x in text.split(",") if x.strip())


def _strs(text):
    return tuple(x.strip() for x in text.split(",") if x.strip())


def register(subparsers, parents):
    p = subparsers.add_parser(NAME, parents=parents, help="thesis 2 camera-rotation solver error study",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="a seconds-long grid (6 s path, steps 1,5,20, one camera)")
    p.add_argument("--workers", type=int, default=1, help="processes for the grid (default 1)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the grid's tasks on a running Dask scheduler instead (tcp://host:8786)")
    p.add_argument("--paths", type=_strs, default=None, help="comma list: sinusoidal,zigzag")
    p.add_argument("--conditions", type=_strs, default=None, help="comma list of measurement conditions")
    p.add_argument("--steps", type=_ints, default=None, help="comma list of frame steps (default 1,2,5,10,20)")
    p.add_argument("--scales", type=_floats, default=None, help="camera scale factors (default 0.5,1,2)")
    p.add_argument("--solvers", type=_strs, default=None, help=f"comma list from {','.join(SOLVER_NAMES)}")
    p.add_argument("--camera", default=None, help="camera preset (default wvga_70, CPAR 0.0931 deg/px)")
    p.add_argument("--duration-s", type=float, default=None, help="path length (default 70 s at 100 Hz)")
    p.add_argument("--pair-stride", type=int, default=None, help="evaluate a pair every N samples (default 10)")
    p.add_argument("--altitude-m", type=float, default=None, help="own altitude above ground (default 120)")
    p.add_argument("--speed-mps", type=float, default=None, help="own speed (default 25)")
    p.add_argument("--amplitude-m", type=float, default=None, help="sinusoid amplitude (default 40)")
    p.add_argument("--euler-frame", choices=("body", "camera"), default=None,
                   help="which axis is roll: body x (default) or camera x")
    p.add_argument("--euler-mode", choices=("relative", "attitude"), default=None,
                   help="errors of the relative rotation (default) or of the chained attitude")
    p.add_argument("--no-sensitivity", action="store_true", help="skip the sensitivity run")
    p.add_argument("--dataset", default=None,
                   help="rendered flyover dataset folder (SPEC 5): run the solvers on real features instead")
    p.add_argument("--detector", choices=("sift", "orb", "akaze"), default="sift",
                   help="--dataset: feature detector (default sift)")
    p.add_argument("--max-features", type=int, default=2000, help="--dataset: keypoints per frame")
    p.add_argument("--dataset-steps", type=_ints, default=(1, 2), help="--dataset: frame steps (default 1,2)")
    p.set_defaults(func=run)


def _options(args) -> StudyOptions:
    kw = {}
    for field, attr in [("paths", "paths"), ("conditions", "conditions"), ("steps", "steps"),
                        ("scales", "scales"), ("solvers", "solvers"), ("camera", "camera"),
                        ("duration_s", "duration_s"), ("pair_stride", "pair_stride"),
                        ("altitude_m", "altitude_m"), ("speed_mps", "speed_mps"), ("amplitude_m", "amplitude_m"),
                        ("euler_frame", "euler_frame"), ("euler_mode", "euler_mode")]:
        v = getattr(args, attr, None)
        if v is not None:
            kw[field] = v
    for s in kw.get("solvers", ()):
        if s not in SOLVER_NAMES:
            raise ValueError(f"--solvers: {s!r} is not known; allowed: {', '.join(SOLVER_NAMES)}")
    kw["seed"] = 0 if args.seed is None else int(args.seed)
    return quick_options(**kw) if args.quick else StudyOptions(**kw)


def _atomic_csv(df: pd.DataFrame, path: Path):
    tmp = path.with_suffix(path.suffix + ".tmp")
    df.to_csv(tmp, index=False)
    os.replace(tmp, path)


def sensitivity(opts: StudyOptions, quick: bool, workers: int, scheduler: str | None = None) -> pd.DataFrame:
    base = dataclasses.replace(opts, paths=("sinusoidal",), conditions=("exact", "rounded"), steps=(1,),
                               scales=(1.0,), pair_stride=max(opts.pair_stride, 100 if quick else 50))
    runs = [("default", "-", base)]
    for name, values in SENSITIVITY.items():
        for v in values:
            runs.append((name, v, dataclasses.replace(base, **{name: v})))
    frames = []
    for name, v, o in runs:
        s = summarise(run_grid(o, workers=workers, scheduler=scheduler))
        s.insert(0, "value", v)
        s.insert(0, "parameter", name)
        frames.append(s)
    return pd.concat(frames, ignore_index=True)


def run_dataset(args, out: Path) -> int:
    from vsaa.dataset import Dataset

    from .images import MatchOptions, dataset_markdown, dataset_pairs
    ds = Dataset.open(args.dataset)
    solvers = args.solvers or SOLVER_NAMES
    for s in solvers:
        if s not in SOLVER_NAMES:
            raise ValueError(f"--solvers: {s!r} is not known; allowed: {', '.join(SOLVER_NAMES)}")
    t0 = time.perf_counter()
    pairs = dataset_pairs(ds, steps=args.dataset_steps, solvers=solvers,
                          match=MatchOptions(detector=args.detector, max_features=args.max_features),
                          seed=0 if args.seed is None else int(args.seed))
    if pairs.empty:
        raise ValueError(f"--dataset: {args.dataset} has no frame pairs for steps {args.dataset_steps}")
    summary = summarise(pairs)
    _atomic_csv(pairs, out / "pairs.csv")
    _atomic_csv(summary, out / "summary.csv")
    tmp = out / "dataset.md.tmp"
    tmp.write_text(dataset_markdown(pairs, summary), encoding="utf-8")
    os.replace(tmp, out / "dataset.md")
    if not getattr(args, "quiet", False):
        print(f"rotation-study --dataset: {len(pairs)} estimates in {time.perf_counter() - t0:.1f} s; "
              f"wrote {out}/dataset.md")
    return 0


def run(args) -> int:
    if args.out is None:
        raise ValueError("--out: a folder is required")
    if args.workers < 1:
        raise ValueError(f"--workers: {args.workers!r} is not allowed; expected >= 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.dataset:
        return run_dataset(args, out)
    opts = _options(args)
    t0 = time.perf_counter()
    pairs = run_grid(opts, workers=args.workers, scheduler=args.scheduler)
    summary = summarise(pairs)
    _atomic_csv(pairs, out / "pairs.csv")
    _atomic_csv(summary, out / "summary.csv")
    sens = None if args.no_sensitivity else sensitivity(opts, args.quick, args.workers, args.scheduler)
    if sens is not None:
        _atomic_csv(sens, out / "sensitivity.csv")
    runtime = time.perf_counter() - t0
    n_typ = int(pairs.loc[pairs["step"] == min(opts.steps), "n_points"].median())
    text = ("Set-up: " + ", ".join(f"{f.name}={getattr(opts, f.name)}" for f in dataclasses.fields(opts))
            + f". Median visible points per pair: {n_typ}. MLESAC sigma per condition: see "
            "evaluation.rotation.study.SIGMA_BY_CONDITION. Errors are absolute, degrees; 'px' figures divide "
            "by the CPAR.")
    tmp = out / "table1.md.tmp"
    write_table1(tmp, summary, sens, options_text=text, runtime_s=runtime, n_points_typical=n_typ)
    os.replace(tmp, out / "table1.md")
    n_fail = int((~pairs["ok"]).sum())
    log.info("rotation-study: %d estimates (%d failed) in %.1f s -> %s", len(pairs), n_fail, runtime, out)
    if not getattr(args, "quiet", False):
        print(f"rotation-study: {len(pairs)} estimates ({n_fail} failed) in {runtime:.1f} s; wrote {out}/table1.md")
    return 0
