# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 06 — Detecting the intruder: how visible it is, and what the detector makes of it (issue 13)
#
# The "sense" half of sense-and-avoid: `evaluation.detection` finds the intruder in every frame and scores it
# in the vocabulary of Amazon's Airborne Object Tracking challenge (Pd by span and background, encounter
# detection rate, false positives per frame). A span in pixels does not say whether the intruder can be seen
# at all: a white Cessna in front of a bright city can be as bright as the texture behind it. This notebook
# shows the intruder's **signal-to-clutter ratio** (`evaluation.detection.metrics.signal_to_clutter`:
# |mean(target) - mean(background ring)| / sigma(ring), from the rendered frame and the truth's mask) beside
# what the detector declares.
#
# Section 1 runs the detector on the encounter datasets it is given (the test fixture in quick mode);
# section 2 reads a `vsaa benchmark` output folder (the encounter suite, `make detect-benchmark`) when one
# exists. The booklet gives no detection figure; issue 13's goal is Pd >= 0.9 for spans >= 4 px against sky
# and >= 8 px against terrain.

# %% tags=["parameters"]
dataset_dirs = ["tests/fixtures", "datasets/rendered"]
quick = True
out_dir = "reports/notebooks/06-detection"
method = "sense"                          # a detector of evaluation.detection.registry
benchmark_dir = "reports/suite-fg"        # written by `vsaa benchmark datasets/suite --out ...` (section 2)
gallery_frames = 8                        # crops shown in section 1 (lowest to highest SCR)

# %%
import itertools

import _nbutil as nbu
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from evaluation.detection.io import detect_dataset
from evaluation.detection.metrics import SCR_BINS, match_frames, truth_table

out = nbu.setup(out_dir)
datasets, problems = nbu.find_datasets(dataset_dirs)
for p in problems:
    nbu.note(f"- {p}")
encounters = nbu.by_kind(datasets, "encounter")
if quick:
    encounters = encounters[:1]

# %% [markdown]
# ## 1. The detector on rendered encounters, frame by frame
#
# Per visible frame: span, SCR, whether `method` declared a candidate that matches the truth (AOT's extended
# IoU > 0.2) at its own operating point. A sequence's first frames are the detector's warm-up (the sky part's
# M-of-N persistence, the terrain part's five old frames), so a 4-frame fixture is mostly missed.

# %%
frames_all = []
if nbu.needs("encounter", "Section 1", encounters, dataset_dirs):
    for ds in encounters:
        truth = truth_table(ds, real_background=False)     # the SCR needs the frames and masks only
        det, info = detect_dataset(ds, method, progress=False)
        fr = match_frames(truth, det)
        fr.insert(0, "dataset", ds.root.name)
        frames_all.append(fr)
frames = pd.concat(frames_all, ignore_index=True) if frames_all else pd.DataFrame()
vis = frames[frames["visible"].astype(bool)] if len(frames) else frames
if len(vis):
    nbu.show(nbu.save_table(vis[["dataset", "frame", "range_m", "span_px", "background", "scr", "target_grey",
                                 "ring_grey", "ring_sd_grey", "matched", "n_fp"]], "frames"))

# %% [markdown]
# The intruder in its frames, ordered by SCR: below ~1 it is as bright as what is behind it.

# %%
if len(vis):
    show = vis.sort_values("scr").iloc[np.unique(np.linspace(0, len(vis) - 1, min(gallery_frames, len(vis)))
                                                 .round().astype(int))]
    fig, axes = plt.subplots(1, len(show), figsize=(2.2 * len(show), 2.6), squeeze=False)
    by_name = {d.root.name: d for d in encounters}
    for ax, r in zip(axes[0], show.itertuples()):
        ds = by_name[r.dataset]
        img = ds.read_frame(int(r.frame))
        half = int(max(12, 1.2 * r.extent_px))
        patch, ext = nbu.crop(img, (r.left + r.width / 2, r.top + r.height / 2), half)
        ax.imshow(patch, extent=ext, interpolation="nearest")
        ax.set_title(f"SCR {r.scr:.1f}, {r.span_px:.0f} px\n{'detected' if r.matched else 'missed'}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    nbu.savefig(fig, "gallery_by_scr")
    plt.show()
    nbu.record(n_frames=len(vis), scr_min=float(vis["scr"].min()), scr_max=float(vis["scr"].max()),
               n_scr_finite=int(vis["scr"].notna().sum()), pd_all=float(vis["matched"].mean()),
               method=method, datasets=sorted(vis["dataset"].unique()))

# %% [markdown]
# ## 2. The encounter suite (a `vsaa benchmark` output)
#
# Pd of the goal's populations per SCR bin, at the tuned operating point (thresholds chosen on the tune
# scenarios only), tune and judge side by side; then how the SCR is distributed against each real background
# (what is really behind the intruder, its lines of sight cast against the rendered terrain), and the intruder
# against terrain in the suite's renders from the lowest to the highest SCR. The SCR is a small-target
# measure: a near, many-coloured Cessna (tens of pixels) can have a low mean contrast and still be plain to see.

# %%
bdir = nbu.resolve(benchmark_dir)
scr_csv, frames_csv = bdir / "pd_by_scr.csv", bdir / "metrics" / f"frames_{method}_tuned.csv"
have_suite = scr_csv.is_file() and frames_csv.is_file()
if not have_suite:
    nbu.note(f"> **Section 2 needs a benchmark folder** with `pd_by_scr.csv` and `metrics/frames_{method}_tuned.csv`"
             f" (run `make detect-benchmark`); `{bdir}` has none. This part is skipped; nothing stands in for it.")

# %%
if have_suite:
    tab = pd.read_csv(scr_csv)
    tab = tab[tab["method"] == method]
    pops = ["real:sky_span_ge4", "real:terrain_span_ge8", "sky_span_ge4", "terrain_span_ge8"]
    bins = [str(pd.Interval(lo, hi, closed="left")) for lo, hi in itertools.pairwise(SCR_BINS)]
    fig, axes = plt.subplots(1, len(pops), figsize=(13, 3.4), sharey=True)
    for ax, pop in zip(axes, pops):
        for role, mk in (("tune", "o-"), ("judge", "s--")):
            t = tab[(tab["population"] == pop) & (tab["role"] == role)].set_index("bin").reindex(bins)
            ax.plot(range(len(bins)), t["pd"], mk, label=role)
            for i, (p, n) in enumerate(zip(t["pd"], t["n"])):
                if np.isfinite(p):
                    ax.annotate(f"{int(n)}", (i, p), fontsize=7, textcoords="offset points", xytext=(3, 3))
        ax.axhline(0.9, color="k", lw=0.8, ls=":")
        ax.set_xticks(range(len(bins)), [b.replace(".0", "") for b in bins], fontsize=7)
        ax.set_title(pop, fontsize=9)
        ax.set_xlabel("signal-to-clutter ratio")
        ax.set_ylim(-0.05, 1.05)
    axes[0].set_ylabel(f"Pd ({method}, tuned point)")
    axes[0].legend()
    nbu.savefig(fig, "suite_pd_by_scr")
    plt.show()
    nbu.show(nbu.save_table(tab.pivot_table(index=["population", "role"], columns="bin", values="pd"), "suite_pd_by_scr"))

# %%
if have_suite:
    fr = pd.read_csv(frames_csv)
    fr = fr[fr["visible"].astype(bool) & fr["scr"].notna()]
    fig, ax = plt.subplots(figsize=(6.5, 3.4))
    edges = np.logspace(-2, 2.2, 40)
    for bg in ("sky", "skyline", "terrain"):
        v = fr[fr["real_background"] == bg]
        if len(v):
            ax.hist(v["scr"].clip(edges[0], edges[-1]), bins=edges, histtype="step", lw=1.5,
                    label=f"{bg} ({len(v)} frames, median {v['scr'].median():.2f})")
    ax.set_xscale("log")
    ax.axvline(1.0, color="k", lw=0.8, ls=":")
    ax.set_xlabel("signal-to-clutter ratio of the intruder in the rendered frame")
    ax.set_ylabel("visible frames")
    ax.legend()
    nbu.savefig(fig, "suite_scr_by_background")
    plt.show()
    ter = fr[(fr["real_background"] == "terrain") & (fr["span_px"] >= 8)]
    summary = {}
    for role in ("tune", "judge"):
        t = ter[ter["role"] == role]
        summary[role] = {"n": len(t), "pd": float(t["matched"].mean()) if len(t) else None,
                         "n_scr_below_1": int((t["scr"] < 1).sum()),
                         "pd_scr_ge2": float(t.loc[t["scr"] >= 2, "matched"].mean()) if (t["scr"] >= 2).any() else None}
    # the intruder against terrain in the suite's own renders, lowest to highest SCR
    ter_d = ter[[(bdir / "datasets" / n / "metadata.json").is_file() for n in ter["scenario"]]].sort_values("scr")
    if len(ter_d):
        from vsaa.dataset import Dataset
        pick = ter_d.iloc[np.unique(np.linspace(0, len(ter_d) - 1, min(gallery_frames, len(ter_d))).round().astype(int))]
        fig, axes = plt.subplots(1, len(pick), figsize=(2.0 * len(pick), 2.5), squeeze=False)
        for ax, r in zip(axes[0], pick.itertuples()):
            img = Dataset.open(bdir / "datasets" / r.scenario).read_frame(int(r.frame))
            patch, ext = nbu.crop(img, (r.left + r.width / 2, r.top + r.height / 2), 20)
            ax.imshow(patch, extent=ext, interpolation="nearest")
            ax.set_title(f"SCR {r.scr:.2f}, {r.span_px:.0f} px\n{r.role}, {'detected' if r.matched else 'missed'}",
                         fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
        nbu.savefig(fig, "suite_terrain_gallery_by_scr")
        plt.show()
    nbu.note("Against real terrain at >= 8 px: " + "; ".join(
        f"{r}: Pd {s['pd']:.2f} of {s['n']} frames, {s['n_scr_below_1']} of them at SCR < 1, Pd at SCR >= 2 "
        f"{s['pd_scr_ge2'] if s['pd_scr_ge2'] is None else round(s['pd_scr_ge2'], 2)}"
        for r, s in summary.items() if s["n"]))
    nbu.record(suite_terrain_span_ge8=summary)
