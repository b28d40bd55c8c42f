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
# # 04 — Camera rotation between frames: thesis 2 (four solvers)
#
# The booklet compares four relative-pose solvers for the own aircraft's attitude change — homography,
# eight point, five point and MLESAC — on 350 random feature points in a 2000 m x 3000 m prism seen by the
# 752x480 micro camera (CPAR 0.093°/px) along a sinusoidal and a zigzag path (70 s at 100 Hz), and claims:
#
# * **2.1** exact points: five point best (≈ numerical precision); 8-point and MLESAC an order of magnitude
#   below a pixel; homography below a pixel;
# * **2.2** the error grows with the frame step, except the five point in some cases;
# * **2.3** 0.5 px Gaussian noise ("subpixel"): all but the five point benefit;
# * **2.4** rounded and rounded+noisy: five point best (mean ≈ 1 px), homography close (≈ 1.5 px) at about
#   1/100 of the multiplications.
#
# The study is `evaluation.rotation.study` (grid of path x condition x step x CPAR x solver, one set of
# measured correspondences per frame pair given to every solver); Table 1 and the claim checks are
# `evaluation.rotation.report`; the multiplication counts `evaluation.rotation.cost`. This notebook loads a
# finished `vsaa rotation-study` run from `results_dir` when there is one, otherwise it runs the grid
# itself (quick mode: a 6 s path, seconds; full mode: the whole grid, long).
#
# *Rendered flyovers:* the last section runs the solvers on SIFT matches of rendered terrain frames
# (`evaluation.rotation.images`) when a `flyover` dataset is given.

# %% tags=["parameters"]
dataset_dirs = ["tests/fixtures", "datasets/rendered"]  # for the flyover check at the end
quick = True
out_dir = "reports/notebooks/04-rotation-solvers"
results_dir = "reports/rotation-study"   # a `vsaa rotation-study --out DIR` folder (pairs.csv); loaded in full mode if present
seed = 0
workers = 1
flyover_pair_every = 250   # full mode: frame pairs of rendered flyovers start every this many frames

# %%
import dataclasses
import time

import _nbutil as nbu
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from evaluation.rotation import study
from evaluation.rotation.cost import multiplications
from evaluation.rotation.report import BOOKLET_TABLE1, THESIS_SOLVERS, claims, table1_cpar, table1_markdown

out = nbu.setup(out_dir)
res_dir = nbu.resolve(results_dir)
t0 = time.perf_counter()
if not quick and (res_dir / "pairs.csv").is_file():
    pairs = pd.read_csv(res_dir / "pairs.csv")
    source = f"loaded from `{res_dir}` (a `vsaa rotation-study` run)"
else:
    opts = (study.quick_options(scales=(0.5, 1.0, 2.0), pair_stride=120, seed=seed) if quick
            else study.StudyOptions(seed=seed))
    pairs = study.run_grid(opts, workers=workers)
    source = (f"computed here in {time.perf_counter() - t0:.0f} s with "
              + ", ".join(f"{f.name}={getattr(opts, f.name)}" for f in dataclasses.fields(opts)
                          if f.name in ("paths", "conditions", "steps", "scales", "duration_s", "pair_stride")))
summary = nbu.save_table(study.summarise(pairs), "summary")
cpar = table1_cpar(summary)
n_typ = int(pairs.loc[pairs["step"] == pairs["step"].min(), "n_points"].median())
nbu.note(f"Study {source}. {len(pairs)} estimates, {int((~pairs['ok']).sum())} failed; median visible points "
         f"per pair {n_typ}; Table 1 camera CPAR {cpar:.4f} °/px." + (" **Quick mode: a 6 s path and few pairs — "
         "the numbers are indicative only.**" if quick else ""))

# %% [markdown]
# ## Table 1 side by side
# Mean |roll| error (degrees), step 1 (100 Hz), both paths pooled: **ours** / booklet. The booklet does not
# say which axis it calls roll; the second table takes roll as the rotation about the camera's x axis
# (our body pitch).

# %%
nbu.note(table1_markdown(summary, axis="roll"))
nbu.note(table1_markdown(summary, axis="pitch", title="Other reading: mean |pitch| error (deg), step 1: "
                         "**ours** / booklet's roll"))
rows = []
for cond, ref in BOOKLET_TABLE1.items():
    s = summary[(summary.condition == cond) & (summary.step == 1) & (summary.axis == "roll")
                & np.isclose(summary.cpar_deg_px, cpar)]
    m = s.groupby("solver")["mean_deg"].mean()
    for sol in THESIS_SOLVERS:
        rows.append({"condition": cond, "solver": sol, "ours_deg": m.get(sol, np.nan), "booklet": ref[sol],
                     "ours_over_booklet": m.get(sol, np.nan) / ref[sol]})
t1 = nbu.save_table(pd.DataFrame(rows), "table1_side_by_side")
fig, ax = plt.subplots(figsize=(9, 3.8))
x = np.arange(len(THESIS_SOLVERS))
for k, cond in enumerate(BOOKLET_TABLE1):
    g = t1[t1.condition == cond].set_index("solver").loc[list(THESIS_SOLVERS)]
    ax.scatter(x + 0.25 * (k - 1), g["ours_deg"], marker="o", s=40, color=f"C{k}", label=f"ours, {cond}")
    ax.scatter(x + 0.25 * (k - 1), g["booklet"], marker="_", s=300, color=f"C{k}", label=f"booklet, {cond}")
ax.set(yscale="log", xticks=x, xticklabels=THESIS_SOLVERS, ylabel="mean |roll| error (deg)",
       title=f"Table 1: ours (dots) vs booklet (bars), CPAR {cpar:.3f} °/px, step 1")
ax.axhline(cpar, c="k", ls=":", lw=1)
ax.text(len(x) - 0.6, cpar * 1.15, "1 px", fontsize=8)
ax.legend(ncol=3, fontsize=7)
nbu.savefig(fig, "fig_table1")
plt.show()

# %% [markdown]
# ## The claims, checked on this run

# %%
cl = pd.DataFrame(claims(summary, n_typ), columns=["claim", "reproduced", "deciding figure"])
nbu.save_table(cl, "claims")
nbu.show(cl)
if not quick and (res_dir / "sensitivity.csv").is_file():
    from evaluation.rotation.report import sensitivity_markdown
    nbu.note("### Sensitivity to the booklet's unknowns (from the loaded run)\n\n"
             + sensitivity_markdown(pd.read_csv(res_dir / "sensitivity.csv")))

# %% [markdown]
# ## Error vs frame step (2.2)
# Mean |pitch| error (the axis the booklet shows) for exact points, per path; a larger step means a
# larger baseline and rotation between the two frames.

# %%
paths = sorted(pairs["path"].unique())
fig, axes = plt.subplots(1, len(paths), figsize=(6 * len(paths), 3.8), squeeze=False)
for ax, p in zip(axes[0], paths):
    s = summary[(summary.path == p) & (summary.condition == "exact") & (summary.axis == "pitch")
                & np.isclose(summary.cpar_deg_px, cpar)]
    for sol, g in s.groupby("solver"):
        ax.semilogy(g["step"], g["mean_deg"], "o-", label=sol)
    ax.set(xlabel="frame step (samples at 100 Hz)", ylabel="mean |pitch| error (deg)", title=f"{p}, exact points")
    ax.legend()
nbu.savefig(fig, "fig_error_vs_step")
plt.show()

# %% [markdown]
# ## Error vs measurement condition (2.3, 2.4)
# Mean error over roll, pitch and yaw in pixels (degrees / CPAR), step 1. `subpixel` is exact + 0.5 px
# Gaussian noise, `rounded` is pixel-centre rounding, `rounded_noisy` is both.

# %%
s = summary[(summary.step == 1) & np.isclose(summary.cpar_deg_px, cpar)]
px = (s.groupby(["condition", "solver"])["mean_deg"].mean() / cpar).unstack("solver")
px = px.reindex(["exact", "subpixel", "rounded", "rounded_noisy"]).dropna(how="all")
fig, ax = plt.subplots(figsize=(9, 3.8))
w = 0.8 / len(px.columns)
for k, sol in enumerate(px.columns):
    ax.bar(np.arange(len(px)) + k * w, px[sol].values, width=w, label=sol)
ax.set(yscale="log", xticks=np.arange(len(px)) + 0.4 - w / 2, xticklabels=px.index,
       ylabel="mean error (px = deg / CPAR)", title="error vs measurement condition, step 1")
ax.axhline(1.0, c="k", ls=":", lw=1)
ax.legend(ncol=3)
nbu.savefig(fig, "fig_error_vs_condition")
plt.show()
nbu.show(px.reset_index(), "{:.3g}")

# %% [markdown]
# ## Error vs camera pixel size (CPAR)
# The camera matrix scaled (resolution and K together); mean error over the three axes in degrees, step 1.

# %%
cpars = np.sort(summary["cpar_deg_px"].unique())
if len(cpars) < 2:
    nbu.note("> Only one CPAR in this run: the CPAR sweep needs `scales` with several values.")
else:
    conds = [c for c in ("exact", "rounded") if c in set(summary.condition)]
    fig, axes = plt.subplots(1, len(conds), figsize=(6 * len(conds), 3.8), squeeze=False)
    for ax, c in zip(axes[0], conds):
        g = summary[(summary.condition == c) & (summary.step == 1)].groupby(["solver", "cpar_deg_px"])["mean_deg"].mean()
        for sol in g.index.get_level_values(0).unique():
            ax.loglog(g.loc[sol].index, g.loc[sol].values, "o-", label=sol)
        ax.loglog(cpars, cpars, "k:", label="1 px")
        ax.set(xlabel="CPAR (deg/px)", ylabel="mean error (deg)", title=f"{c} points, step 1")
        ax.legend(fontsize=7)
    nbu.savefig(fig, "fig_error_vs_cpar")
    plt.show()

# %% [markdown]
# ## Compute cost
# Analytic multiplications per estimate (`evaluation.rotation.cost`, [reconstructed] operation counts) at
# the median number of visible points, and the measured wall time per estimate in this run (Python +
# OpenCV/pycolmap on this machine: a relative figure only).

# %%
cost = pd.DataFrame({"solver": sorted(pairs["solver"].unique())})
cost["multiplications"] = [multiplications(s, n_typ) for s in cost.solver]
cost["ms_per_estimate"] = [1e3 * pairs.loc[pairs.solver == s, "seconds"].mean() for s in cost.solver]
cost["mults_vs_homography"] = cost["multiplications"] / cost.loc[cost.solver == "homography", "multiplications"].iloc[0]
nbu.save_table(cost, "cost")
nbu.show(cost, "{:.3g}")
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.barh(cost.solver, cost.multiplications)
ax.set(xscale="log", xlabel=f"multiplications per estimate (N = {n_typ})", title="compute cost (analytic)")
nbu.savefig(fig, "fig_cost")
plt.show()
ratio = float(cost.set_index("solver").loc["five_point", "multiplications"]
              / cost.set_index("solver").loc["homography", "multiplications"])
tab = t1.set_index(["condition", "solver"])["ours_deg"]
nbu.record(five_point_over_homography_mults=ratio, cpar_deg_px=cpar, n_estimates=len(pairs),
           n_failed=int((~pairs["ok"]).sum()),
           exact_roll_mean_deg={s: tab.get(("exact", s), np.nan) for s in THESIS_SOLVERS},
           rounded_roll_mean_deg={s: tab.get(("rounded", s), np.nan) for s in THESIS_SOLVERS},
           claims_reproduced={c.split(" ")[0]: r for c, r in zip(cl["claim"], cl["reproduced"])})
print(f"five point / homography multiplications: {ratio:.0f}x (booklet: two orders of magnitude)")

# %% [markdown]
# ## Rendered flyovers
# The same solvers on real image features: SIFT matches (ratio test, mutual nearest neighbours) between
# rendered terrain frames, with real localisation noise and real outliers
# (`evaluation.rotation.images.dataset_pairs`); the truth is the relative camera rotation from the
# dataset's poses. Beside it, SPEC §6.3's dataset check (`render.check.check_flyover`).

# %%
datasets, problems = nbu.find_datasets(dataset_dirs)
fly = nbu.by_kind(datasets, "flyover")
if nbu.needs("flyover", "The image-based rotation study", fly, dataset_dirs):
    from evaluation.rotation.images import dataset_pairs
    from render.check import check_flyover
    steps_img = (1, 2) if quick else (1, 2, 5, 10)

    def pair_frames(ds):
        """Quick: every frame; full: windows of frames (w, w + step) every `flyover_pair_every` frames."""
        if quick:
            return ds
        f = ds.groundtruth["frame"]
        want = {w + s for w in range(int(f.min()), int(f.max()) + 1, flyover_pair_every) for s in (0, *steps_img)}
        return dataclasses.replace(ds, groundtruth=ds.groundtruth[f.isin(want)].reset_index(drop=True))

    img_pairs = pd.concat([dataset_pairs(pair_frames(ds), steps=steps_img, seed=seed).assign(dataset=ds.root.name)
                           for ds in fly], ignore_index=True)
    nbu.save_table(img_pairs, "image_pairs")
    ok = img_pairs[img_pairs["ok"]]
    img = (img_pairs.groupby(["dataset", "step", "solver"])
           .agg(pairs=("ok", "size"), ok=("ok", "sum"), median_matches=("n_points", "median"),
                median_rotation_err_deg=("rotation_err_deg", "median"), cpar_deg_px=("cpar_deg_px", "first"))
           .reset_index())
    img["median_err_px"] = img["median_rotation_err_deg"] / img["cpar_deg_px"]
    nbu.show(nbu.save_table(img, "image_summary"), "{:.3g}")
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for (d, st), g in img.groupby(["dataset", "step"]):
        ax.plot(g["solver"], g["median_err_px"], "o-", label=f"{d}, step {st}")
    ax.set(yscale="log", ylabel="median rotation error (px = deg / CPAR)", title="solvers on SIFT matches of rendered frames")
    ax.axhline(1, c="k", ls=":", lw=1)
    ax.legend(fontsize=7)
    nbu.savefig(fig, "fig_image_solvers")
    plt.show()
    chk = pd.DataFrame([{"dataset": ds.root.name, "ok": r.ok, "summary": r.summary}
                        for ds in fly for r in [check_flyover(ds.root)]])
    nbu.show(chk)
    nbu.record(image_pairs=len(img_pairs), image_ok_fraction=float(img_pairs["ok"].mean()),
               image_median_err_px={s: float(g["median_err_px"].median()) for s, g in img.groupby("solver")})
    if quick:
        nbu.note("Quick mode: the fixture flyover has a few small frames, so these are a handful of pairs — a "
                 "pipeline check, not a statistic.")
for p in problems:
    print("note:", p)
