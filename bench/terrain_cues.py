"""Cues for the intruder against terrain that `sense` does not use, measured on the tune encounters.

A diagnostic, not a benchmark: it reruns the two measurements behind the detection README's section "Two
more cues against terrain, measured and dropped". For each cue it computes the terrain part's whitened change
``z`` (:meth:`evaluation.detection.terrain_change.TerrainChangeDetector.change_z`, `sense`'s options) on
every frame of the tune datasets, and compares the intruder's largest ``z`` in its box (the truth's box + 3
px) with the largest ``z`` anywhere else (10 px clear of the box) over all of them:

- ``colour``: the change measured below the horizon line on other features than the grey (min of R, G, B;
  2 min - max, a "whiteness"; the dark side, 255 - grey) on the tune terrain encounters and the tune flyover;
- ``above``: the change measured in a band up to 60 px *above* the line, registered by the rotation alone
  (distant terrain: the translation's parallax there is baseline / depth, small at 5-10 km), on every tune
  dataset (the near-miss head-on flies in front of the Ko'olau ridge).

Usage: ``python bench/terrain_cues.py colour|above [--bench-dir reports/suite-fg]`` (reads the rendered
datasets and the benchmark's ``metrics/truth_*.csv``; tens of seconds).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evaluation.detection.base import FrameContext, as_gray, horizon_line
from evaluation.detection.sense import SenseOptions
from evaluation.detection.terrain_change import TerrainChangeDetector, TerrainChangeOptions
from vsaa.dataset import Dataset

TUNE_TERRAIN = ["headon-below-straight-wvga", "oblique-below-crossing-wvga", "flyover-zigzag-wvga"]
TUNE_ALL = ["nearmiss-headon-straight-wvga", "nmac-headon-straight-wvga", "headon-above-straight-wvga",
            "flyover-zigzag-wvga", "overtaking-above-sinusoid-wvga", "foreshortened-above-crossing-wvga",
            "headon-below-straight-wvga", "oblique-below-crossing-wvga"]
FEATURES = {
    "grey": as_gray,
    "min_rgb": lambda a: a.min(axis=2).astype(np.float32),
    "whiteness": lambda a: 2.0 * a.min(axis=2).astype(np.float32) - a.max(axis=2),
    "dark_side": lambda a: 255.0 - as_gray(a),
}
DECLARE_Z = SenseOptions().terrain_declare   # sense's terrain operating point (7.07 before 2026-12-25)
ABOVE_PX = 60.0


class _AboveLine(TerrainChangeDetector):
    """The terrain part scored in a band above the horizon line instead of below it."""

    def _below_valid(self, shape, ctx):
        H, W = shape
        line = horizon_line(ctx.K, ctx.R_cam_from_world)
        uu, vv = np.meshgrid(np.arange(W), np.arange(H))
        d = line[0] * uu + line[1] * vv + line[2]
        return (d > -self.options.horizon_margin_px) & (d < ABOVE_PX), line


def _z_in_out(z, truth, f):
    """(intruder's max z in its box or NaN, max z 10 px clear of it, span px, real background)."""
    H, W = z.shape
    if f not in truth.index or not bool(truth.loc[f, "visible"]):
        return np.nan, float(z.max()), np.nan, ""
    r = truth.loc[f]
    left, top, w, h = (round(r[c]) for c in ("left", "top", "width", "height"))
    y0, y1, x0, x1 = max(0, top - 3), min(H, top + h + 3), max(0, left - 3), min(W, left + w + 3)
    zin = float(z[y0:y1, x0:x1].max()) if y1 > y0 and x1 > x0 else np.nan
    zz = z.copy()
    zz[max(0, y0 - 10):y1 + 10, max(0, x0 - 10):x1 + 10] = 0
    return zin, float(zz.max()), float(r["span_px"]), str(r["real_background"])


def measure(bench: Path, names, features, above: bool) -> pd.DataFrame:
    rows = []
    for name in names:
        ds = Dataset.open(bench / "datasets" / name)
        gt = ds.groundtruth.set_index("frame")
        truth = pd.read_csv(bench / "metrics" / f"truth_{name}.csv").set_index("frame")
        cls = _AboveLine if above else TerrainChangeDetector
        dets = {k: cls(TerrainChangeOptions()) for k in features}
        for f in ds.frames:
            a = ds.read_frame(int(f))
            pose = ds.cam_from_world(int(f))
            ctx = FrameContext(frame=int(f), t_s=float(gt.loc[f, "t_s"]), K=ds.K, R_cam_from_world=pose.R,
                               t_cam_from_world=None if above else pose.t)   # above: the rotation alone
            for k in features:
                dets[k].terrain_candidates(FEATURES[k](a), ctx)
                z = dets[k].last_z
                if z is not None:
                    zin, zout, span, bg = _z_in_out(z, truth, int(f))
                    rows.append({"dataset": name, "frame": int(f), "feature": k, "z_intruder": zin, "z_clutter": zout,
                                     "span_px": span, "real_background": bg})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cue", choices=["colour", "above"])
    p.add_argument("--bench-dir", type=Path, default=ROOT / "reports" / "suite-fg")
    a = p.parse_args(argv)
    cv2.setNumThreads(1)
    if a.cue == "colour":
        df = measure(a.bench_dir, TUNE_TERRAIN, list(FEATURES), above=False)
        pop = (df.span_px >= 8) & (df.real_background == "terrain")
        out = []
        for k, g in df.groupby("feature"):
            clutter = g.z_clutter.max()
            t = g[pop.loc[g.index]]
            out.append({"feature": k, "clutter_max_z": clutter, "frames_terrain_span_ge8": len(t),
                            "intruder_median_z": t.z_intruder.median(),
                            "above_clutter": (t.z_intruder > clutter).mean(),
                            "above_declare": (t.z_intruder > DECLARE_Z).mean()})
        g, d = (df[df.feature == k].set_index(["dataset", "frame"]) for k in ("grey", "dark_side"))
        both_in = np.fmax(g.z_intruder, d.z_intruder.reindex(g.index))
        both_clutter = float(np.fmax(g.z_clutter, d.z_clutter.reindex(g.index)).max())
        sel = (g.span_px >= 8) & (g.real_background == "terrain")
        out.append({"feature": "grey or dark_side", "clutter_max_z": both_clutter, "frames_terrain_span_ge8": int(sel.sum()),
                        "intruder_median_z": both_in[sel].median(), "above_clutter": (both_in[sel] > both_clutter).mean(),
                        "above_declare": np.nan})
        print(pd.DataFrame(out).round(3).to_string(index=False))
    else:
        df = measure(a.bench_dir, TUNE_ALL, ["grey"], above=True)
        clutter = df.z_clutter.max()
        t = df[df.span_px >= 4]
        print(f"clutter max z (every tune dataset, the band up to {ABOVE_PX:g} px above the line): {clutter:.2f}")
        print(t.groupby(["dataset", "real_background"]).agg(
            frames=("frame", "size"), intruder_median_z=("z_intruder", "median"),
            above_clutter=("z_intruder", lambda s: float((s > clutter).mean()))).round(3).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
