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
# # 01 — A tour of the datasets
#
# What the renderer (`render/`, Blender Cycles) writes (SPEC §5): frames, the intruder's exact silhouette
# masks, and float64 ground truth computed from the scenario model (never read back from Blender). For each
# dataset kind found — `encounter` (an approach along a flight path), `sweep` (one frame per rotation angle
# at a fixed geometry), `flyover` (terrain seen along the own path, thesis 2 on images) and `calibration`
# (spheres at known points, the sub-pixel proof of SPEC §6.1) — this notebook shows frames with the
# ground-truth overlays (wingtips, centroid, true horizon), mask close-ups, the intruder's size against its
# range, and the fidelity checks of SPEC §6 (`render.check`).

# %% tags=["parameters"]
dataset_dirs = ["tests/fixtures", "datasets/rendered"]  # dataset folders, or folders holding them
quick = True
out_dir = "reports/notebooks/01-dataset-tour"
max_frames = 4           # frames shown per dataset
run_checks = True        # run the SPEC §6 fidelity checks (render.check)

# %%
import _nbutil as nbu
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from vsaa.aircraft import CESSNA172
from vsaa.scenario import parse_scenario, plan_frames

out = nbu.setup(out_dir)
datasets, problems = nbu.find_datasets(dataset_dirs)
rows = []
for ds in datasets:
    m, cam = ds.metadata, ds.camera
    r = m.get("renderer", {})
    rows.append({"dataset": ds.root.name, "kind": ds.kind, "frames": len(ds.groundtruth),
                 "camera": cam.name, "size": f"{cam.width_px}x{cam.height_px}", "hfov_deg": cam.hfov_deg,
                 "cpar_deg_per_px": cam.cpar_deg_per_px, "engine": r.get("engine", ""), "samples": r.get("samples", ""),
                 "created_at": m.get("created_at", ""), "path": str(ds.root)})
nbu.show(nbu.save_table(pd.DataFrame(rows), "datasets") if rows else pd.DataFrame({"dataset": []}))
for p in problems:
    print("note:", p)
nbu.record(n_datasets=len(datasets), kinds=sorted({d.kind for d in datasets}))


def pick(ds, n):
    f = ds.frames
    return f if len(f) <= n else f[np.linspace(0, len(f) - 1, n).astype(int)]


def is_true(x):
    return str(x).strip().lower() in ("true", "1", "1.0")


# %% [markdown]
# ## Intruder datasets: frames with the ground truth
# Whole frames with the true horizon (the vanishing line of the NED horizontal plane through the camera's
# attitude) and the centroid; below each, a magnified crop with the projected wingtips (+ left, x right:
# the intruder's own left and right wing) and the centroid (o, the projection of the 3D midpoint between
# the tips).

# %%
intruder = [d for d in datasets if d.kind in ("encounter", "sweep")]
for ds in intruder if nbu.needs("encounter or sweep", "Intruder frames", intruder, dataset_dirs) else []:
    fr = pick(ds, max_frames)
    gt = ds.groundtruth.set_index("frame")
    fig, axes = plt.subplots(2, len(fr), figsize=(3.6 * len(fr), 5.4), squeeze=False)
    for k, f in enumerate(fr):
        img = ds.read_frame(int(f))
        row = gt.loc[f]
        ax = axes[0, k]
        ax.imshow(img)
        hz = nbu.horizon_uv(ds.camera, ds.cam_from_world(int(f)).R)
        if len(hz):
            ax.plot(hz[:, 0], hz[:, 1], "w--", lw=0.8, label="true horizon")
        ax.scatter([row.centroid_u], [row.centroid_v], s=120, facecolors="none", edgecolors="yellow")
        ax.set_title(f"{ds.root.name} #{f}\nrange {row.range_m:.0f} m, α {row.alpha_true_deg:.1f}°", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.grid(False)
        half = int(np.clip(0.8 * ds.camera.fx_px * CESSNA172.wingspan_m / row.range_m, 10, 120))
        patch, ext = nbu.crop(img, (row.centroid_u, row.centroid_v), half)
        ax = axes[1, k]
        ax.imshow(patch, extent=ext, interpolation="nearest")
        nbu.draw_tips(ax, row, label=k == 0)
        ax.set_title(f"span {row.get('span_px', np.nan):.1f} px, el {row.elevation_deg:.1f}°", fontsize=8)
        ax.grid(False)
    axes[1, 0].legend(fontsize=7, loc="lower left")
    nbu.savefig(fig, f"fig_frames_{ds.root.name}")
    plt.show()

# %% [markdown]
# ## Mask close-ups
# The intruder's silhouette from Blender's object-index pass (not thresholded from the image, not
# anti-aliased), with the ground-truth tips on top: at 1 km the wing is a third of a pixel thick, so the
# mask is a coarse witness of the tips (SPEC §6.2 allows 2 px), never their definition.

# %%
for ds in intruder:
    fr = pick(ds, max_frames)
    gt = ds.groundtruth.set_index("frame")
    fig, axes = plt.subplots(1, len(fr), figsize=(3.2 * len(fr), 3.0), squeeze=False)
    for k, f in enumerate(fr):
        row = gt.loc[f]
        if not ds.mask_path(int(f)).is_file():
            axes[0, k].set_title("no mask file")
            continue
        mask = ds.read_mask(int(f))
        half = int(np.clip(0.7 * ds.camera.fx_px * CESSNA172.wingspan_m / row.range_m, 8, 100))
        patch, ext = nbu.crop(mask, (row.centroid_u, row.centroid_v), half)
        ax = axes[0, k]
        ax.imshow(patch, extent=ext, cmap="gray", interpolation="nearest", vmin=0, vmax=255)
        nbu.draw_tips(ax, row, label=k == 0, size=50)
        ax.set_title(f"#{f}: {int((mask > 0).sum())} mask px", fontsize=8)
        ax.grid(False)
    axes[0, 0].legend(fontsize=6, loc="lower left")
    nbu.savefig(fig, f"fig_masks_{ds.root.name}")
    plt.show()

# %% [markdown]
# ## Intruder size against range
# The tip-to-tip span in pixels of every intruder frame (dots), against `fx·b / range` (dotted: a broadside
# wing; oblique wings are shorter) and, for encounters, the span along the whole scenario path computed by
# the world model (`vsaa.scenario.plan_frames`, solid). The booklet: at 1 km on 1920x1080 / 50°, "the size of intruder in the image
# plane is between 15 and 20 pixels, depending on the rotation angle and the position".

# %%
if intruder:
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    r = np.geomspace(50, 5000, 100)
    for k, ds in enumerate(intruder):
        g = ds.groundtruth
        ax.scatter(g["range_m"], g["span_px"], s=18, color=f"C{k}", label=f"{ds.root.name} ({ds.camera.name})")
        ax.plot(r, ds.camera.fx_px * CESSNA172.wingspan_m / r, color=f"C{k}", lw=0.8, ls=":")
        if ds.kind == "encounter" and "scenario" in ds.metadata:
            # the whole scenario path from the world model (every 0.1 s), the rendered frames on it
            sc = parse_scenario(ds.metadata["scenario"])
            n = int(sc.own.duration_s * sc.own.rate_hz) // 10
            path = plan_frames(sc.with_overrides(frames={"start_s": 0.0, "step": 10, "count": n})).groundtruth
            path = path[path["in_frame"].astype(bool)]
            ax.plot(path["range_m"], path["span_px"], color=f"C{k}", lw=1, alpha=0.6,
                    label=f"{ds.root.name}: world model along the path")
    ax.add_patch(plt.Rectangle((950, 15), 100, 5, color="k", alpha=0.2, label="booklet: 15-20 px at 1 km (1080p)"))
    ax.set(xscale="log", yscale="log", xlabel="range (m)", ylabel="span (px)",
           title="intruder size vs range (dotted: fx·b/range for each camera)")
    ax.legend(fontsize=7)
    nbu.savefig(fig, "fig_size_vs_range")
    plt.show()
    allg = pd.concat([d.groundtruth.assign(dataset=d.root.name) for d in intruder])
    near1k = allg[(allg.range_m > 900) & (allg.range_m < 1100)]
    if len(near1k):
        nbu.show(near1k.groupby("dataset")["span_px"].agg(["min", "max", "count"]).reset_index())
else:
    # No rendered intruder dataset: the same curve from the world model alone (no images), for the
    # scenarios shipped in datasets/ -- clearly not a render.
    from vsaa.scenario import load_scenario
    nbu.note("> **World model only:** no rendered intruder dataset was found, so this plot is computed from "
             "the scenario files `datasets/approach-1km.toml` and `datasets/sweep-1km.toml` with "
             "`vsaa.scenario.plan_frames` (float64 ground truth, no rendering).")
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for k, name in enumerate(("approach-1km", "sweep-1km")):
        sc = load_scenario(nbu.ROOT / "datasets" / f"{name}.toml")
        g = plan_frames(sc).groundtruth
        ax.scatter(g["range_m"], g["span_px"], s=12, color=f"C{k}", label=f"{name} (world model)")
    ax.add_patch(plt.Rectangle((950, 15), 100, 5, color="k", alpha=0.2, label="booklet: 15-20 px at 1 km (1080p)"))
    ax.set(xscale="log", yscale="log", xlabel="range (m)", ylabel="span (px)", title="intruder size vs range (world model)")
    ax.legend(fontsize=7)
    nbu.savefig(fig, "fig_size_vs_range_world_model")
    plt.show()

# %% [markdown]
# ## Flyovers
# Terrain frames along the own path (the images the thesis-2 solvers would match), with the true horizon
# and the own attitude of each frame.

# %%
fly = nbu.by_kind(datasets, "flyover")
for ds in fly if nbu.needs("flyover", "Flyover frames", fly, dataset_dirs) else []:
    fr = [f for f in pick(ds, max_frames) if ds.frame_path(int(f)).is_file()]
    if not fr:
        print(f"{ds.root.name}: no frame files yet")
        continue
    gt = ds.groundtruth.set_index("frame")
    fig, axes = plt.subplots(1, len(fr), figsize=(4.2 * len(fr), 3.0), squeeze=False)
    for ax, f in zip(axes[0], fr):
        ax.imshow(ds.read_frame(int(f)))
        hz = nbu.horizon_uv(ds.camera, ds.cam_from_world(int(f)).R)
        if len(hz):
            ax.plot(hz[:, 0], hz[:, 1], "w--", lw=0.8)
        row = gt.loc[f]
        ax.set_title(f"#{f} t={row.t_s:.2f} s\nroll {row.own_roll_deg:.1f}° pitch {row.own_pitch_deg:.1f}° "
                     f"yaw {row.own_yaw_deg:.1f}°", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.grid(False)
    nbu.savefig(fig, f"fig_flyover_{ds.root.name}")
    plt.show()

# %% [markdown]
# ## Calibration targets (SPEC §6.1)
# Spheres of 3–6 px radius at known 3D points; the mask holds each sphere's id. The area centroid of each
# sphere's mask must fall within 0.3 px of the projection of its centre through `K` and `cam_from_world`
# (mean offset within 0.05 px): the proof that the Blender camera reproduces the pinhole model to a
# fraction of a pixel.

# %%
cal = nbu.by_kind(datasets, "calibration")
for ds in cal if nbu.needs("calibration", "Calibration targets", cal, dataset_dirs) else []:
    tp = pd.read_csv(ds.root / "targets.csv")
    f0 = int(tp.frame.min())
    ids = ds.read_mask(f0).astype(int) if ds.mask_path(f0).is_file() else None
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
    axes[0].imshow(ds.read_frame(f0))
    t0 = tp[tp.frame == f0]
    axes[0].scatter(t0.u, t0.v, s=10, marker="+", c="r", label="projected centres")
    axes[0].set(title=f"{ds.root.name} frame {f0}")
    axes[0].legend(fontsize=7)
    axes[0].grid(False)
    if ids is not None:
        offs = []
        for r in t0.itertuples():
            ys, xs = np.nonzero(ids == r.target_id)
            if len(xs):
                offs.append((r.u, r.v, xs.mean() - r.u, ys.mean() - r.v))
        o = np.array(offs)
        q = axes[1].quiver(o[:, 0], o[:, 1], o[:, 2], o[:, 3], np.hypot(o[:, 2], o[:, 3]), angles="xy",
                           scale_units="xy", scale=0.005, cmap="viridis")
        fig.colorbar(q, ax=axes[1], label="offset (px)")
        axes[1].set(xlim=(-0.5, ds.camera.width_px - 0.5), ylim=(ds.camera.height_px - 0.5, -0.5),
                    title="mask centroid − projection (arrows x200; overlapping spheres not excluded here)")
    nbu.savefig(fig, f"fig_calibration_{ds.root.name}")
    plt.show()

# %% [markdown]
# ## Fidelity checks (SPEC §6, `render.check`)

# %%
if run_checks and datasets:
    from render.check import check_dataset
    rows = []
    for ds in datasets:
        rep = check_dataset(ds.root)
        for r in rep.results:
            rows.append({"dataset": ds.root.name, "check": r.name, "ok": r.ok, "summary": r.summary})
    checks = nbu.save_table(pd.DataFrame(rows), "checks")
    nbu.show(checks)
    nbu.record(checks_failed=[f"{r['dataset']}:{r['check']}" for r in rows if not r["ok"]])
