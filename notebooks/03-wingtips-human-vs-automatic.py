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
# **Labels:** where no human expert's label file exists in `<dataset>/labels/`, the "labelled" tips below come from a *scripted annotator* driving the labelling tool (click noise: ground truth + Gaussian σ = `click_sigma_px`, default 0.3 px, per coordinate, snapped to the tool's click resolution) — not from a person; the first output says which file each dataset used.
#
# # 03 — Wingtips: labelled vs automatic vs ground truth (thesis 1.3)
#
# The booklet claims (1.3) that on rendered images α from wingtips "selected by a human expert and extracted
# with a simple algorithm" can be "close to the theoretical value"; that "in the mid-range the performance
# of this really simple algorithm is almost the same as the performance of the human expert"; that at
# ±80° "the simple algorithm could not distinguish between the pixels of the wing and the pixels of the
# tail"; and that "with a simple time average the noise introduced by the wind can be filtered out".
#
# Sources of tips compared on each frame of a rendered sweep (SPEC §5 `sweep` datasets):
# * **ground truth** — the float64 projections of the wingtip points (`groundtruth.csv`); rounded to pixel
#   centres they give the **theoretical bound** of 1.2 (`gt_rounded`);
# * **automatic** — `evaluation.direction.wingtips.extract_wingtips` (extreme pixels, and a sub-pixel variant);
# * **labelled** — a label CSV of the labelling tool (`labeltool`): a real expert's file when there is one
#   (any `labels/NAME.csv` whose name does not start with `scripted` or `auto`), else the scripted annotator.
#
# The per-frame evaluation, the α bins and the time-averaging study are `evaluation.direction.study13`.
# Errors are signed where shown per frame (estimate − truth, "to show the direction of the error" as the
# booklet does) and absolute in the bins.

# %% tags=["parameters"]
dataset_dirs = ["tests/fixtures", "datasets/rendered"]
quick = True
out_dir = "reports/notebooks/03-wingtips-human-vs-automatic"
annotator = ""            # a label file name in labels/ without .csv; empty: choose automatically
click_sigma_px = 0.3      # click noise of the scripted annotator (used only when no expert file exists)
seed = 0

# %%
import shutil

import _nbutil as nbu
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import labeltool.scripted as sa
from evaluation.direction.io import match_unordered, read_tips
from evaluation.direction.studies import rounding_bound
from evaluation.direction.study13 import Study13Options, run_study13, time_average_study
from vsaa.aircraft import CESSNA172
from vsaa.camera import preset
from vsaa.dataset import Dataset

out = nbu.setup(out_dir)
opts = Study13Options(quick=quick, seed=seed)
datasets, problems = nbu.find_datasets(dataset_dirs)
sweeps = nbu.by_kind(datasets, "sweep")
synthetic = not sweeps
if synthetic:
    # No rendered sweep: synthetic (box-model, not Blender) frames from evaluation.direction.synth, written
    # with the world model's ground truth. Everything below then runs on these, and says so.
    from evaluation.direction.synth import write_synthetic_dataset
    cam = preset("hd1080_50")
    alphas = [-80, -60, -30, 0, 30, 60, 80] if quick else list(range(-80, 81, 10))
    cases = [{"alpha_deg": float(a), "distance_m": 1000.0, "elevation_deg": 5.0, "azimuth_deg": 10.0,
              "background": "sky", "seed": k} for k, a in enumerate(alphas)]
    root = out / "synthetic-sweep"
    shutil.rmtree(root, ignore_errors=True)
    sweeps = [Dataset.open(write_synthetic_dataset(root, cam, cases, name="synthetic-sweep"))]
nbu.needs("sweep", "The rendered part of 1.3", [] if synthetic else sweeps, dataset_dirs)
if synthetic:
    nbu.note("> **Synthetic stand-in:** the frames below are *not* renders: they are the box-model "
             "silhouettes of `evaluation.direction.synth` (Cessna 172 proportions, anti-aliased, sky background, "
             "2 grey levels of noise) at 1 km, elevation 5°, azimuth 10°. They show the pipeline and the "
             "geometry of the ±80° failure, not the photoreal result; run on a rendered `sweep-1km` for that.")


# %% [markdown]
# ## Which labels
# A real expert's file always wins; the scripted annotator's labels are produced in a scratch copy of the
# dataset (under this notebook's output folder), never written into the dataset itself.

# %%
label_files = {}
rows = []
for ds in sweeps:
    p, kind = sa.labels_for(ds.root, out / "scratch", annotator=annotator, sigma_px=click_sigma_px, seed=seed)
    label_files[ds.root.name] = (p, kind)
    rows.append({"dataset": ds.root.name, "labels": str(p), "kind": kind,
                 "model": "a human expert" if kind == "expert" else sa.click_noise_model(click_sigma_px)})
nbu.show(pd.DataFrame(rows))
kinds = {k for _, k in label_files.values()}
nbu.note("**Labels used: " + ("a human expert's file" if kinds == {"expert"} else
         "the scripted annotator (no human expert labels exist for these datasets)" if kinds == {"scripted"}
         else "a mix: see the table") + ".**")

# %% [markdown]
# ## The study
# `run_study13` per dataset: per-frame α errors of every tip source, α bins, the rounding bound of each
# frame, and the synthetic wind-jitter sequence of the time-averaging claim.

# %%
frames_all, bins_all, summaries = [], [], []
for ds in sweeps:
    p, kind = label_files[ds.root.name]
    t = run_study13(out / f"study13-{ds.root.name}", opts, datasets=[ds.root], labels=[p], plots=False)
    f = t["table_1_3_frames"].copy()
    f["dataset"] = ds.root.name
    # label tip errors (the study gives alpha errors for labels and tip errors for the automatic tips)
    tips = read_tips(p, ds).set_index("frame").reindex(f["frame"])
    gt = ds.groundtruth.set_index("frame").reindex(f["frame"])
    A = np.where(tips["valid"].fillna(False).to_numpy(bool)[:, None], tips[["left_u", "left_v"]].to_numpy(float), np.nan)
    ea, eb = match_unordered(A, tips[["right_u", "right_v"]].to_numpy(float),
                             gt[["left_u", "left_v"]].to_numpy(float), gt[["right_u", "right_v"]].to_numpy(float))
    f["tip_err_lab_a_px"], f["tip_err_lab_b_px"] = ea, eb
    lab_col = [c for c in f.columns if c.startswith("err_labels_")]
    f = f.rename(columns={lab_col[0]: "err_labels_deg"}) if lab_col else f
    frames_all.append(f)
    b = t["table_1_3_bins"].copy()
    b.insert(0, "dataset", ds.root.name)
    bins_all.append(b)
    s = t["summary_1_3"].copy()
    s.insert(0, "dataset", ds.root.name)
    if synthetic:
        s["ours"] = s["ours"].str.replace("1 rendered dataset(s)", "synthetic box-model frames (not Blender)", regex=False)
    summaries.append(s)
frames = nbu.save_table(pd.concat(frames_all, ignore_index=True), "frames")
bins = nbu.save_table(pd.concat(bins_all, ignore_index=True), "bins")
summary = nbu.save_table(pd.concat(summaries, ignore_index=True), "summary_1_3")
nbu.show(frames[["dataset", "frame", "alpha_true_deg", "span_px", "err_gt_exact_deg", "err_gt_rounded_deg",
                 "err_auto_deg", "err_labels_deg", "auto_reason"]], "{:.3g}")

# %% [markdown]
# ## Frames: the three kinds of tips
# Crops around the intruder: ground truth (+ left, x right, o centroid), automatic extreme-pixel tips
# (squares) and labelled tips (triangles). Near ±80° the wing's extent along u is shorter than the
# fuselage's, so the extreme pixels are the nose and the tail.

# %%
ds0 = sweeps[0]
p0, _ = label_files[ds0.root.name]
lab0 = read_tips(p0, ds0).set_index("frame")
from evaluation.direction.cli import wingtips_table

show_frames = ds0.frames if len(ds0.frames) <= 8 else ds0.frames[np.linspace(0, len(ds0.frames) - 1, 8).astype(int)]
auto0 = wingtips_table(ds0, show_frames, progress=False).set_index("frame")
fig, axes = plt.subplots(1, len(show_frames), figsize=(2.6 * len(show_frames), 3.0), squeeze=False)
gt0 = ds0.groundtruth.set_index("frame")
for ax, fr in zip(axes[0], show_frames):
    row = gt0.loc[fr]
    half = int(max(12, 0.8 * ds0.camera.fx_px * CESSNA172.wingspan_m / row.range_m))
    patch, ext = nbu.crop(ds0.read_frame(int(fr)), (row.centroid_u, row.centroid_v), half)
    ax.imshow(patch, extent=ext, interpolation="nearest")
    nbu.draw_tips(ax, row, label=fr == show_frames[0], size=50)
    a = auto0.loc[fr]
    ax.scatter([a.left_u, a.right_u], [a.left_v, a.right_v], marker="s", s=40, facecolors="none",
               edgecolors="cyan", label="automatic" if fr == show_frames[0] else None)
    if fr in lab0.index:
        l = lab0.loc[fr]
        ax.scatter([l.left_u, l.right_u], [l.left_v, l.right_v], marker="^", s=40, facecolors="none",
                   edgecolors="magenta", label="labelled" if fr == show_frames[0] else None)
    ax.set_title(f"α {row.alpha_true_deg:.0f}°, {row.get('span_px', np.nan):.0f} px", fontsize=8)
    ax.grid(False)
    ax.set_xticks([])
    ax.set_yticks([])
fig.legend(loc="lower center", ncol=5, fontsize=7, bbox_to_anchor=(0.5, -0.08))
nbu.savefig(fig, "fig_frames")
plt.show()

# %% [markdown]
# ## Tip errors in pixels
# Distance of each tip to its ground-truth tip, the pair matched unordered (SPEC §5).

# %%
fig, ax = plt.subplots(figsize=(8, 3.8))
for cols, lab, m in ((("tip_err_a_px", "tip_err_b_px"), "automatic (extreme pixels)", "s"),
                     (("tip_err_sub_a_px", "tip_err_sub_b_px"), "automatic (sub-pixel)", "D"),
                     (("tip_err_lab_a_px", "tip_err_lab_b_px"), "labelled", "^")):
    if cols[0] in frames.columns:
        e = np.maximum(frames[list(cols)].to_numpy(float), 1e-3)
        ax.scatter(np.repeat(frames["alpha_true_deg"].to_numpy(), 2) + {"s": -1, "D": 0, "^": 1}[m], e.ravel(),
                   marker=m, s=18, label=lab)
ax.set(yscale="log", xlabel="α true (deg)", ylabel="tip error (px)", title="tip errors by rotation angle")
ax.axhline(1, c="k", ls=":", lw=1)
ax.legend()
nbu.savefig(fig, "fig_tip_errors")
plt.show()
tip_cols = {"automatic": ["tip_err_a_px", "tip_err_b_px"], "automatic_subpix": ["tip_err_sub_a_px", "tip_err_sub_b_px"],
            "labelled": ["tip_err_lab_a_px", "tip_err_lab_b_px"]}
mid = np.abs(frames["alpha_true_deg"]) <= opts.mid_range_deg
tail = np.abs(frames["alpha_true_deg"]) >= 75
tip_tab = pd.DataFrame([{"source": k, "median_px_mid_range": np.nanmedian(frames.loc[mid, c].to_numpy(float)),
                         "median_px_at_pm80": np.nanmedian(frames.loc[tail, c].to_numpy(float)) if tail.any() else np.nan}
                        for k, c in tip_cols.items() if c[0] in frames.columns])
nbu.show(nbu.save_table(tip_tab, "tip_errors"), "{:.3g}")

# %% [markdown]
# ## α errors by rotation angle, with the theoretical bound
# Signed α error per frame for each tip source. The curve is the 1.2 rounding bound at the sweep's
# distance and elevation: mean |α error| of exactly projected tips rounded to pixel centres, over random
# sub-pixel placements (`evaluation.direction.studies.rounding_bound`).

# %%
fig, ax = plt.subplots(figsize=(9, 4.2))
for col, lab, m in (("err_gt_rounded_deg", "ground truth, rounded", "o"), ("err_auto_deg", "automatic", "s"),
                    ("err_auto_subpix_deg", "automatic (sub-pixel)", "D"), ("err_labels_deg", "labelled", "^")):
    if col in frames.columns:
        ax.scatter(frames["alpha_true_deg"], frames[col], marker=m, s=22, label=lab)
g0 = ds0.groundtruth
d_m = float(np.nanmedian(g0["sweep_distance_m"] if "sweep_distance_m" in g0 else g0["depth_m"]))
el_deg = float(np.nanmedian(g0["elevation_deg"]))
az_deg = float(np.nanmedian(g0["azimuth_deg"]))
al = np.arange(-85.0, 86.0, 5.0)
bound = rounding_bound(ds0.camera, al, d_m, el_deg, az_deg, phases=32 if quick else 128, seed=seed)
ax.fill_between(al, -bound["mean_abs_error_deg"], bound["mean_abs_error_deg"], color="k", alpha=0.12,
                label=f"± rounding bound ({d_m:.0f} m, el {el_deg:.1f}°)")
ax.axhline(0, c="k", lw=0.5)
ax.set(xlabel="α true (deg)", ylabel="α error (deg), estimate − truth", title="α errors by rotation angle",
       ylim=(-60, 60))
ax.legend(fontsize=7, ncol=2)
nbu.savefig(fig, "fig_alpha_errors")
plt.show()
nbu.show(bins, "{:.3g}")

# %% [markdown]
# ## The booklet's 1.3 claims beside ours

# %%
nbu.show(summary[["dataset", "claim", "booklet", "ours", "agrees"]])
def med(col, sel):
    return float(np.nanmedian(np.abs(frames.loc[sel, col]))) if col in frames.columns and sel.any() else np.nan
nbu.record(synthetic_frames=synthetic, label_kinds=sorted(kinds), n_frames=len(frames),
           auto_tip_err_mid_median_px=float(tip_tab.set_index("source").loc["automatic", "median_px_mid_range"]),
           auto_tip_err_pm80_median_px=float(tip_tab.set_index("source").loc["automatic", "median_px_at_pm80"]),
           labelled_tip_err_mid_median_px=float(tip_tab.set_index("source").loc["labelled", "median_px_mid_range"]),
           alpha_err_auto_mid_median_deg=med("err_auto_deg", mid),
           alpha_err_auto_pm80_median_deg=med("err_auto_deg", tail),
           alpha_err_labels_mid_median_deg=med("err_labels_deg", mid),
           alpha_err_bound_mid_median_deg=med("err_gt_rounded_deg", mid),
           alpha_err_gt_exact_max_deg=float(np.nanmax(np.abs(frames["err_gt_exact_deg"]))))

# %% [markdown]
# ## Time averaging on a jittered sequence
# The booklet's case is a model airplane fixed in wind, filmed for a while: its attitude jitters around a
# constant heading. `study13.time_average_study` simulates it with the world model — an approaching
# intruder whose roll, pitch and yaw carry a Gauss–Markov jitter, tips projected exactly and rounded (the
# set-up is printed below) — and averages α over a moving window (doubled-angle average, so the ±90° wrap
# does not bias it). This is a pure-geometry sequence, not rendered frames.

# %%
alpha_wind = 30.0
time_avg = time_average_study(opts, alpha_deg=alpha_wind)
s = time_avg.attrs.get("series")
r0 = time_avg.iloc[0]
nbu.note(f"Set-up: range {r0.range_m} m, elevation {r0.elevation_deg:g}°, jitter roll/pitch/yaw {r0.jitter_deg}° "
         f"(std), {r0.rate_hz:g} Hz, α without wind {alpha_wind:g}°.")
fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
if s is not None:
    axes[0].plot(s["t_s"], s["alpha_deg"], ".", ms=3, label="per frame (rounded pixels)")
    a2 = np.radians(2 * s["alpha_deg"].to_numpy())
    w = 25
    c, sn = (np.convolve(f(a2), np.ones(w) / w, "valid") for f in (np.cos, np.sin))
    axes[0].plot(s["t_s"].to_numpy()[w - 1:], np.degrees(np.arctan2(sn, c)) / 2, label=f"moving average, {w} frames")
    axes[0].axhline(alpha_wind, c="k", ls=":", label="α without wind")
    axes[0].set(xlabel="t (s)", ylabel="α (deg)", title="α on a wind-jittered sequence")
    axes[0].legend(fontsize=7)
for cond, g in time_avg.groupby("condition"):
    axes[1].plot(g["window_s"], g["rms_error_deg"], "o-", label=f"{cond} pixels")
axes[1].set(xscale="log", xlabel="averaging window (s)", ylabel="RMS α error (deg)",
            title="time averaging removes the jitter")
axes[1].legend()
nbu.savefig(fig, "fig_time_average")
plt.show()
nbu.show(time_avg, "{:.3g}")
r = time_avg[time_avg.condition == "rounded"].sort_values("window_frames")
nbu.record(time_avg_rms_per_frame_deg=float(r.rms_error_deg.iloc[0]), time_avg_rms_longest_deg=float(r.rms_error_deg.iloc[-1]))

# %% [markdown]
# ### Rendered sequences with attitude jitter
# Rendered `encounter` datasets whose scenario has intruder attitude jitter: α per frame from the automatic
# tips and from the ground truth, and its running mean. (The fixture encounter has a handful of frames: a
# pipeline check, not a statistic.)

# %%
enc = [d for d in nbu.by_kind(datasets, "encounter")
       if float(((d.metadata.get("scenario") or {}).get("intruder") or {}).get("attitude_jitter_deg", 0) or 0) > 0]
if nbu.needs("encounter (with attitude jitter)", "The rendered time-averaging check", enc, dataset_dirs):
    from evaluation.direction.study13 import evaluate_dataset
    fig, axes = plt.subplots(1, len(enc), figsize=(6 * len(enc), 3.5), squeeze=False)
    for ax, d in zip(axes[0], enc):
        ev = evaluate_dataset(d)
        t_s = d.groundtruth.set_index("frame").loc[ev["frame"], "t_s"].to_numpy()
        est = ev["alpha_true_deg"] + ev["err_auto_deg"]
        ax.plot(t_s, ev["alpha_true_deg"], "k.-", label="α true (with jitter)")
        ax.plot(t_s, est, "s", label="automatic, per frame")
        a2 = np.radians(2 * est.to_numpy())  # line angles: average the doubled angle (no +-90 wrap bias)
        ok = np.isfinite(a2)
        n = np.maximum(np.cumsum(ok), 1)
        run_mean = np.degrees(np.arctan2(np.cumsum(np.where(ok, np.sin(a2), 0)) / n,
                                         np.cumsum(np.where(ok, np.cos(a2), 0)) / n)) / 2
        ax.plot(t_s, run_mean, "-", label="automatic, running mean")
        ax.set(xlabel="t (s)", ylabel="α (deg)", title=d.root.name)
        ax.legend(fontsize=7)
    nbu.savefig(fig, "fig_rendered_jitter")
    plt.show()
for p in problems:
    print("note:", p)
