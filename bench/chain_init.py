"""How much the detection-fed track owes to its first measurement (a diagnostic, not a benchmark).

Reruns the measurement behind the detection README's section "A track confirmed before its range is trusted":
the chain's filter (``ChainOptions().tracker``: the tracking benchmark's tune choice; the camera's committed
chain noise, ``calibrated_chain_noise``) on each rendered 752x480 encounter's `sense` detections, as the benchmark
flies it (``N1``), then with the first measured
span replaced by the median of the first 3 / 5 measured spans (``N3``, ``N5``: a median initialisation, emulated
with later frames), started one measurement later (``skip1``), and with the first span's sigma widened by
``ChainNoise.init_size_sigma_factor`` = k (``Fk``; ``Fk_anees``: the mean NEES over the tracked frames, 6 when
consistent). Each figure is the median |range error| (%) over the updated frames, per encounter, and its median
over the tune / judge encounters.

Usage: ``python bench/chain_init.py [--bench-dir reports/suite-fg]`` (~1-2 min).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evaluation.detection.chain import ChainOptions, calibrated_chain_noise, measurements_from_detections
from evaluation.detection.io import read_detections
from evaluation.detection.suite import load_suite
from evaluation.tracking.encounters import dataset_truth, evaluate_run
from vsaa.dataset import Dataset

#: The first span's sigma factors compared (``ChainNoise.init_size_sigma_factor``).
FACTORS = (1.5, 2.0, 3.0, 5.0)


def _errors(truth, z, tips, o, ds, factor=1.0):
    """(median |range error| %, ANEES) of the chain's filter on one encounter."""
    noise = replace(calibrated_chain_noise(ds.camera), init_size_sigma_factor=factor)
    st = evaluate_run(truth, "auto_det", 0, o.tracker, z=z, tips=tips, chain_noise=noise)
    upd = np.isfinite(st["range_m"].to_numpy(float)) & st["measured"].to_numpy(bool)
    err = float(np.median(np.abs(st["range_err_pct"].to_numpy(float)[upd]))) if upd.any() else np.nan
    nees = st["nees"].to_numpy(float)
    return err, float(np.nanmean(nees)) if np.isfinite(nees).any() else np.nan


def _median_err(truth, z, tips, o, ds):
    return _errors(truth, z, tips, o, ds)[0]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bench-dir", type=Path, default=ROOT / "reports" / "suite-fg")
    p.add_argument("--suite", type=Path, default=ROOT / "datasets" / "suite")
    a = p.parse_args(argv)
    o = ChainOptions()
    rows = []
    for it in load_suite(a.suite).items:
        root = a.bench_dir / "datasets" / it.name
        dets = a.bench_dir / "detections" / "sense" / f"{it.name}.csv"
        if it.kind != "encounter" or not (root / "metadata.json").is_file() or not dets.is_file():
            continue
        ds = Dataset.open(root)
        auto, _ = measurements_from_detections(ds, read_detections(dets, ds), options=o.window,
                                               min_trusted_span_px=o.min_trusted_span_px, mirror=o.mirror)
        _, truth, keep = dataset_truth(ds, o.tracker)
        z0, tips = auto.z[keep], auto.tips_uv[keep]
        m = np.flatnonzero(np.isfinite(z0[:, 2]))
        if len(m) < o.tracker.min_measurements:
            continue
        row = {"encounter": it.name, "role": it.role}
        row["N1"], row["N1_anees"] = _errors(truth, z0, tips, o, ds)   # as flown
        for n in (3, 5):
            z = z0.copy()
            z[m[0], 2] = np.median(z0[m[:n], 2])
            row[f"N{n}"] = _median_err(truth, z, tips, o, ds)
        z = z0.copy()
        z[m[0]] = np.nan
        row["skip1"] = _median_err(truth, z, tips, o, ds)
        for k in FACTORS:
            row[f"F{k:g}"], row[f"F{k:g}_anees"] = _errors(truth, z0, tips, o, ds, k)
        rows.append(row)
    df = pd.DataFrame(rows)
    pd.set_option("display.width", 200)
    print(df.round(2).to_string(index=False))
    cols = ["N1", "N3", "N5", "skip1"] + [f"F{k:g}" for k in FACTORS]
    print(df.groupby("role")[cols].median().round(2).to_string())
    print("ANEES (median over encounters; 6 when consistent):")
    print(df.groupby("role")[["N1_anees"] + [f"F{k:g}_anees" for k in FACTORS]].median().round(2).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
