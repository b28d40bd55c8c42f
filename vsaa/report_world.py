"""Plots of the world model: own paths, an encounter and the feature-point scene (demo, stage 1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd


def write_world_report(out: Path, seed: int = 0) -> list[Path]:
    """Write ``paths.png``, ``encounter.png``, ``features.png`` and ``paths_summary.csv`` into ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .camera import preset
    from .features import PrismOptions, prism_points, project_along
    from .paths import OwnPathOptions, closest_approach, encounter_from_cpa, own_trajectory

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    paths = {k: own_trajectory(OwnPathOptions(kind=k, seed=seed)) for k in ("sinusoidal", "zigzag")}
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), constrained_layout=True)
    rows = []
    for k, tr in paths.items():
        ax[0].plot(tr.pos_ned_m[:, 0], tr.pos_ned_m[:, 1], label=k)
        ax[1].plot(tr.t_s, np.degrees(tr.roll_rad), label=f"{k} roll")
        ax[2].plot(tr.t_s, np.degrees(tr.yaw_rad), label=f"{k} yaw")
        rows.append({"path": k, "samples": len(tr), "duration_s": tr.t_s[-1],
                     "peak_bank_deg": tr.info["peak_bank_deg"],
                     "peak_roll_rate_deg_s": float(np.degrees(np.abs(tr.body_rates_radps[:, 0]).max())),
                     "distance_m": float(np.sum(np.linalg.norm(np.diff(tr.pos_ned_m, axis=0), axis=1)))})
    ax[0].set(xlabel="north (m)", ylabel="east (m)", title="Own-aircraft paths (100 Hz, 70 s)")
    ax[1].set(xlabel="t (s)", ylabel="bank (deg)")
    ax[2].set(xlabel="t (s)", ylabel="heading (deg)")
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
        a.grid(alpha=0.3)
    files.append(out / "paths.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)
    df = pd.DataFrame(rows)
    files.append(out / "paths_summary.csv")
    df.to_csv(files[-1], index=False)

    own = paths["sinusoidal"]
    intr = encounter_from_cpa(own, t_cpa_s=40.0, miss_distance_m=150.0, miss_angle_deg=30.0, speed_mps=50.0)
    t_c, d_c, _ = closest_approach(own, intr)
    rel = intr.pos_ned_m - own.pos_ned_m
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    ax[0].plot(own.pos_ned_m[:, 1], own.pos_ned_m[:, 0], label="own (sinusoidal)")
    ax[0].plot(intr.pos_ned_m[:, 1], intr.pos_ned_m[:, 0], label="intruder")
    ax[0].set(xlabel="east (m)", ylabel="north (m)", title="Encounter, CPA 150 m at 40 s")
    ax[0].legend()
    ax[1].plot(own.t_s, np.linalg.norm(rel, axis=1))
    ax[1].axvline(t_c, ls="--", c="k")
    ax[1].set(xlabel="t (s)", ylabel="range (m)", yscale="log", title=f"sampled CPA {d_c:.1f} m at {t_c:.2f} s")
    files.append(out / "encounter.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)

    cam = preset("wvga_70")
    pts = prism_points(PrismOptions(seed=seed))
    scene = project_along(pts, own, cam, frames=[0, 3500, 7000])
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    ax[0].scatter(pts[:, 1], pts[:, 0], s=3, c=-pts[:, 2], cmap="viridis")
    ax[0].plot(own.pos_ned_m[:, 1], own.pos_ned_m[:, 0], "r-", lw=1)
    ax[0].set(xlabel="east (m)", ylabel="north (m)", title="350 feature points (prism) and the path")
    for k, f in enumerate(scene.frames):
        vis = scene.visible[k]
        ax[1].scatter(scene.uv[k, vis, 0], scene.uv[k, vis, 1], s=4, label=f"t={own.t_s[f]:.0f} s ({vis.sum()} seen)")
    ax[1].set(xlim=(-0.5, cam.width_px - 0.5), ylim=(cam.height_px - 0.5, -0.5), title="wvga_70 image",
              xlabel="u (px)", ylabel="v (px)")
    ax[1].legend(fontsize=8)
    files.append(out / "features.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)
    return files
