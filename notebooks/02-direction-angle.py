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
# # 02 — Relative direction angle α: thesis 1.1 and 1.2
#
# The booklet (T. Zsedrovits, 2014) claims:
#
# * **1.1** — with exact (unrounded, noise-free) wingtip projections the α estimate "is comparable with
#   the numerical precision";
# * **1.2** — with rounded pixels (1920x1080, HFOV 50°, 11 m span at 1 km, intruder 15–20 px) the error
#   grows as the intruder gets closer to the camera's horizontal plane and as the distance grows; the
#   azimuth "has technically no effect"; on the horizontal plane α cannot be estimated at all.
#
# Everything here is pure geometry: the estimator is `evaluation.direction.estimate_alpha`
# (SPEC §7.1, **[reconstructed]**), the studies are `evaluation.direction.studies`. No rendered dataset
# is needed; if sweep or encounter datasets are given, their float64 ground truth is run through the same
# estimator as a consistency check at the end.

# %% tags=["parameters"]
dataset_dirs = ["tests/fixtures", "datasets/rendered"]  # dataset folders, or folders holding them
quick = True            # coarse grids (seconds) instead of the full grids
out_dir = "reports/notebooks/02-direction-angle"
camera_preset = "hd1080_50"
seed = 0

# %%
import _nbutil as nbu
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from evaluation.direction import DirectionOptions, estimate_alpha
from evaluation.direction.geometry import CESSNA_SPAN_M, project_wing
from evaluation.direction.studies import StudyOptions, rounding_bound, run_geometry_studies
from vsaa.camera import preset
from vsaa.conventions import fold_line_angle_deg

out = nbu.setup(out_dir)
cam = preset(camera_preset)
opts = StudyOptions(quick=quick, camera=camera_preset, seed=seed)
tables = run_geometry_studies(out / "studies", opts, plots=False)
nbu.note(f"Camera `{camera_preset}`: {cam.width_px}x{cam.height_px}, HFOV {cam.hfov_deg:g}°, "
         f"fx = {cam.fx_px:.2f} px, CPAR {cam.cpar_deg_per_px:.4f} °/px; quick = {quick}. "
         f"Tables written to `{out / 'studies'}`.")

# %% [markdown]
# ## The booklet's claims beside ours
# `agrees` is filled where the claim is a checkable inequality; empty where the booklet gives no number
# to compare with (our figure is then reported as is).

# %%
summary = tables["summary_1_1_1_2"]
nbu.save_table(summary, "summary_1_1_1_2")
nbu.show(summary[["claim", "booklet", "ours", "agrees"]])

# %% [markdown]
# ## Thesis 1.1 — exact projections
# Maximum |α error| over elevation and azimuth, per distance, against α. Values at the level of 1e-12° are
# floating-point round-off (double precision carries ~16 digits; the estimator takes arctangents of
# differences of intersected rays).

# %%
exact = tables["table_1_1_exact"]
fig, ax = plt.subplots(figsize=(7, 3.8))
for d, g in exact.groupby("distance_m"):
    m = g.groupby("alpha_true_deg")["error_deg"].apply(lambda e: np.nanmax(np.abs(e)))
    ax.semilogy(m.index, np.maximum(m.values, 1e-17), marker=".", label=f"{d:g} m")
ax.axhline(np.finfo(float).eps * 90, ls=":", c="k", label="90° x machine epsilon")
ax.set(xlabel="α true (deg)", ylabel="max |α error| (deg)", title="1.1: exact projections (ours)")
ax.legend(ncol=2)
nbu.savefig(fig, "fig_1_1_exact")
plt.show()
max_exact = float(np.nanmax(np.abs(exact["error_deg"])))
nbu.record(max_exact_error_deg=max_exact, n_exact_cases=len(exact),
           n_exact_not_estimable=int((~exact["estimable"]).sum()))
print(f"max |alpha error| over {len(exact)} exact cases: {max_exact:.3e} deg")

# %% [markdown]
# ## Thesis 1.2 — error maps with rounded pixels
# Mean |α error| over α ∈ [−85°, 85°] and random sub-pixel placements of the intruder (so that each cell
# is not one draw of the rounding lottery). Left: distance x elevation at azimuth 10°; right: azimuth x
# elevation at 1 km.

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
for ax, (name, xcol) in zip(axes, [("table_1_2_dist_el", "distance_m"), ("table_1_2_az_el", "azimuth_deg")]):
    piv = tables[name].pivot(index="elevation_deg", columns=xcol, values="mean_abs_error_deg")
    im = ax.imshow(np.log10(piv.values), origin="lower", aspect="auto", cmap="viridis", vmin=-2, vmax=1.8)
    ax.set_xticks(range(len(piv.columns)), [f"{x:g}" for x in piv.columns])
    ax.set_yticks(range(len(piv.index)), [f"{y:g}" for y in piv.index])
    for (i, j), v in np.ndenumerate(piv.values):
        ax.text(j, i, f"{v:.2g}", ha="center", va="center", fontsize=7, color="w")
    ax.set(xlabel=xcol.replace("_", " "), ylabel="elevation (deg)", title=f"mean |α error| (deg), {xcol.split('_')[0]} x elevation")
    ax.grid(False)
fig.colorbar(im, ax=axes, label="log10 (deg)")
nbu.savefig(fig, "fig_1_2_maps")
plt.show()

# %%
de = tables["table_1_2_dist_el"]
fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
for d, g in de.groupby("distance_m"):
    axes[0].loglog(g["elevation_deg"], g["mean_abs_error_deg"], marker="o", label=f"{d:g} m")
axes[0].set(xlabel="elevation (deg)", ylabel="mean |α error| (deg)", title="error vs elevation (azimuth 10°)")
axes[0].legend()
ae = tables["table_1_2_az_el"]
for e, g in ae.groupby("elevation_deg"):
    axes[1].semilogy(g["azimuth_deg"], g["mean_abs_error_deg"], marker="o", label=f"el {e:g}°")
axes[1].set(xlabel="azimuth (deg)", ylabel="mean |α error| (deg)", title="azimuth has (almost) no effect (1 km)")
axes[1].legend(ncol=2)
nbu.savefig(fig, "fig_1_2_profiles")
plt.show()

# %% [markdown]
# ## The horizontal-plane degeneracy
# On the camera's horizontal plane both wingtip rays lie in that plane, so the plane through the
# centroid contains the rays and α is not defined (SPEC §7.1 step 5): the estimator returns
# *not estimable* with a reason instead of a number. Near the plane the information is the vertical pixel
# difference between the tips, about `f·b·sin α·sin ε / d`: once it is below a pixel, rounding puts both
# tips on one row and the estimate collapses to 0°.

# %%
el = np.concatenate([-np.geomspace(10, 0.02, 30 if quick else 80), np.geomspace(0.02, 10, 30 if quick else 80)])
alpha_t = 30.0
r, l, c, _ = project_wing(cam, alpha_t, 1000.0, el, 10.0)
ex = estimate_alpha(r, l, c, cam.K)
ro = estimate_alpha(np.round(r), np.round(l), np.round(c), cam.K)
dv_px = cam.fx_px * CESSNA_SPAN_M * np.sin(np.radians(alpha_t)) * np.sin(np.radians(np.abs(el))) / 1000.0
fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
axes[0].plot(el, np.abs(fold_line_angle_deg(ro.alpha_deg - alpha_t)), ".-", label="rounded pixels")
axes[0].plot(el, np.maximum(np.abs(fold_line_angle_deg(ex.alpha_deg - alpha_t)), 1e-16), ".-", label="exact pixels")
ne = ~ex.estimable
axes[0].plot(el[ne], np.full(ne.sum(), 1e-15), "rx", label="not estimable (exact)")
axes[0].set(yscale="log", xlabel="elevation (deg)", ylabel="|α error| (deg)",
            title=f"α = {alpha_t:g}°, 1 km, azimuth 10°")
axes[0].legend()
axes[1].semilogy(el, dv_px, label="f b sin α sin ε / d")
axes[1].axhline(1.0, c="k", ls=":", label="1 px")
axes[1].set(xlabel="elevation (deg)", ylabel="vertical tip separation (px)", title="the information near the plane")
axes[1].legend()
nbu.savefig(fig, "fig_degeneracy")
plt.show()
reasons = pd.Series(ex.reason).value_counts().rename_axis("reason (exact pixels)").reset_index(name="cases")
nbu.show(reasons)
thr = DirectionOptions().min_elevation_deg
nbu.record(degeneracy_not_estimable_within_threshold=bool(np.all(~ex.estimable[np.abs(el) <= thr])),
           degeneracy_estimable_outside_threshold=bool(np.all(ex.estimable[np.abs(el) > thr])))

# %% [markdown]
# ## The pixel-size effect
# The same rounding study for the thesis camera scaled (resolution and K together) to other pixel
# angular resolutions (CPAR): mean |α error| at 1 km, elevation 5°, |α| ≤ 60°. Halving the CPAR doubles
# the intruder's size in pixels.

# %%
scales = [0.25, 0.5, 1.0, 2.0] if quick else [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0]
al = np.arange(-60.0, 61.0, 20.0 if quick else 5.0)
rows = []
for s in scales:
    cs = preset(camera_preset, s)
    b = rounding_bound(cs, al, 1000.0, 5.0, 10.0, phases=16 if quick else 128, seed=seed)
    rows.append({"scale": s, "width_px": cs.width_px, "cpar_deg_per_px": cs.cpar_deg_per_px,
                 "span_px_broadside": cs.fx_px * CESSNA_SPAN_M / 1000.0,
                 "mean_abs_error_deg": b["mean_abs_error_deg"].mean(),
                 "p90_abs_error_deg": b["p90_abs_error_deg"].mean()})
pix = nbu.save_table(pd.DataFrame(rows), "pixel_size_effect")
fig, ax = plt.subplots(figsize=(6.5, 3.8))
ax.loglog(pix["cpar_deg_per_px"], pix["mean_abs_error_deg"], "o-", label="mean |α error|")
ax.loglog(pix["cpar_deg_per_px"], pix["p90_abs_error_deg"], "s--", label="p90 |α error|")
for _, rr in pix.iterrows():
    ax.annotate(f"{rr.width_px:.0f} px wide", (rr.cpar_deg_per_px, rr.mean_abs_error_deg), fontsize=7,
                xytext=(4, -10), textcoords="offset points")
ax.set(xlabel="CPAR (deg/px)", ylabel="|α error| (deg)", title="rounding error vs pixel size (1 km, el 5°)")
ax.legend()
nbu.savefig(fig, "fig_pixel_size")
plt.show()
nbu.show(pix)
slope = float(np.polyfit(np.log(pix["cpar_deg_per_px"]), np.log(pix["mean_abs_error_deg"]), 1)[0])
nbu.record(pixel_size_loglog_slope=slope)
print(f"log-log slope of the error against CPAR: {slope:.2f} (1 = proportional)")

# %% [markdown]
# ## SPEC §7.1 test vectors
# The rounded-pixel vectors depend on where the pixel grid's centres lie: SPEC's numbers (≈29.4°, 0°,
# ≈62.0°) are reproduced with the principal point at (W/2, H/2); our preset's centred principal point
# (cx = (W−1)/2, SPEC §2) shifts the grid by half a pixel and changes which row each tip rounds to — a
# demonstration of how fragile a 15–20 px measurement is.

# %%
nbu.show(tables["table_spec_vectors"])

# %% [markdown]
# ## Ground truth of the given datasets through the same estimator
# For every sweep/encounter dataset found: α from the ground-truth tip projections (as 1.1: must equal
# `alpha_true_deg` wherever the intruder is off the horizontal plane **and its wings are level**) and from
# the same tips rounded to pixel centres (as 1.2). The estimator derotates with each frame's camera
# attitude. Datasets with intruder attitude jitter (wind) break the wings-level assumption of SPEC §7.1:
# there the difference measures what a degree of roll or pitch costs (a lot, at a few degrees of
# elevation), not a defect. The CSV's printed precision (10 significant digits) limits the exact case to
# ~1e-6°.

# %%
from evaluation.direction import level_from_cam_rotation

datasets, problems = nbu.find_datasets(dataset_dirs)
have = [d for d in datasets if d.kind in ("sweep", "encounter")]
rows = []
if nbu.needs("sweep or encounter", "This check", have, dataset_dirs):
    for ds in have:
        gt = ds.groundtruth
        R_lc = np.stack([level_from_cam_rotation(ds.cam_from_world(int(f)).R.T) for f in gt["frame"]])
        tips = [gt[["left_u", "left_v"]].to_numpy(), gt[["right_u", "right_v"]].to_numpy(),
                gt[["centroid_u", "centroid_v"]].to_numpy()]
        e = estimate_alpha(*tips, ds.K, R_level_from_cam=R_lc)
        rnd = estimate_alpha(*(np.round(t) for t in tips), ds.K, R_level_from_cam=R_lc)
        err_e = np.abs(fold_line_angle_deg(e.alpha_deg - gt["alpha_true_deg"].to_numpy()))
        err_r = np.abs(fold_line_angle_deg(rnd.alpha_deg - gt["alpha_true_deg"].to_numpy()))
        tilt = float(np.nanmax(np.abs(gt[["intr_roll_deg", "intr_pitch_deg"]].to_numpy(float))))
        rows.append({"dataset": ds.root.name, "kind": ds.kind, "frames": len(gt),
                     "max_intruder_roll_pitch_deg": tilt, "wings_level": tilt < 1e-6,
                     "estimable": int(e.estimable.sum()), "max_abs_err_exact_deg": np.nanmax(err_e),
                     "mean_abs_err_rounded_deg": np.nanmean(err_r)})
    gtcheck = nbu.save_table(pd.DataFrame(rows), "groundtruth_check")
    nbu.show(gtcheck, "{:.3g}")
    level = gtcheck[gtcheck["wings_level"]]
    if len(level):
        nbu.record(groundtruth_max_exact_error_deg_wings_level=float(level["max_abs_err_exact_deg"].max()))
for p in problems:
    print("note:", p)
