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
# # 05 — Tracking the intruder and assessing the risk (application of thesis 1)
#
# The booklet's system sends "the subtended angle and the size" of the intruder to an FPGA that runs "an
# EKF in order to predict the relative 3D position of the intruder"; α "can be used as a measurement for
# the EKF" or "at the initialization". It gives no equations and no numbers, so everything here is our
# **[reconstructed]** reading (SPEC §7.3): `evaluation.tracking` — a constant-velocity EKF on the centroid
# pixel and the image size (`s ≈ fx b / range`), a Monte Carlo risk of a near mid-air collision (NMAC:
# 500 ft horizontal, ±100 ft vertical) within a horizon, and an alert when that probability crosses a
# threshold. There is no booklet figure to put beside these; what we can check is the filter's
# **consistency** (NEES/NIS inside their chi-square bands) and the **alert timing** (hits alerted early,
# near misses not alerted).
#
# Sections 1–3 run on simulated encounters (`evaluation.tracking.simulate`, pure Python world model); section
# 4 runs the same filter on rendered `encounter` datasets when they are given.

# %% tags=["parameters"]
dataset_dirs = ["tests/fixtures", "datasets/rendered"]
quick = True
out_dir = "reports/notebooks/05-tracking-and-risk"
condition = "subpixel"     # pixel condition of the simulated measurements (vsaa.camera.measure)
track_benchmark_dir = "reports/tracking-suite"  # written by `vsaa track-benchmark datasets/suite` (section 5)
runs = None                # Monte Carlo runs per encounter (None: 4 quick, 50 full)
seed = 0

# %%
import _nbutil as nbu
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy.stats import chi2

from evaluation.tracking.ekf import TrackerOptions
from evaluation.tracking.monocular import sliding_monocular
from evaluation.tracking.risk import RiskOptions
from evaluation.tracking.simulate import STANDARD_ENCOUNTERS, simulate_encounter
from evaluation.tracking.study import StudyOptions, run_encounter_mc
from evaluation.tracking.track import run_tracker

out = nbu.setup(out_dir)
sopts = StudyOptions(quick=quick, runs=runs, condition=condition, seed=seed)
encounters = {e.name: e for e in STANDARD_ENCOUNTERS}
selected = (["head_on_hit", "head_on_near_miss", "crossing_hit", "crossing_near_miss"] if quick
            else list(encounters))
nbu.note(f"Condition `{condition}`, {sopts.n_runs} runs per encounter, {sopts.n_risk_samples} risk samples per "
         f"step; encounters: {', '.join(selected)}.")

# %% [markdown]
# ## 1. One run: head-on collision course
# Range estimate and its 3σ band against the truth, the estimated time to the closest approach (CPA) and
# miss distance, and the NMAC probability with the alert threshold.

# %%
spec = encounters["head_on_hit"]
sim = simulate_encounter(spec, condition=condition, seed=seed)
sig = sopts.measurement_sigma_px()
topt = TrackerOptions(accel_psd_m2ps3=max(spec.accel_psd_m2ps3, 1e-4), sigma_uv_px=sig, sigma_size_px=sig)
ropt = RiskOptions(n_samples=sopts.n_risk_samples, seed=seed)
trk = run_tracker(sim.t_s, sim.z, sim.R_cam_from_world, sim.camera, own_vel_ned_mps=sim.own_vel_ned_mps,
                  options=topt, risk_options=ropt)
r_true = np.linalg.norm(sim.x_true[:, :3], axis=1)
fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
axes[0].plot(sim.t_s, r_true, "k-", label="true range")
axes[0].plot(trk.t_s, trk.range_m, "C0-", label="EKF range")
axes[0].fill_between(trk.t_s, trk.range_m - 3 * trk.range_sigma_m, trk.range_m + 3 * trk.range_sigma_m,
                     color="C0", alpha=0.25, label="±3σ")
axes[0].set(xlabel="t (s)", ylabel="range (m)", title=f"{spec.name}: range")
axes[0].legend()
axes[1].plot(trk.t_s, trk.tcpa_s, label="EKF time to CPA")
axes[1].plot(sim.t_s, np.maximum(sim.t_cpa_s - sim.t_s, 0), "k--", label="true time to CPA")
axes[1].plot(trk.t_s, trk.miss_m / 10, label="EKF miss distance / 10 (m)")
axes[1].set(xlabel="t (s)", ylabel="s  |  m/10", title="time to CPA and miss distance")
axes[1].legend()
axes[2].plot(trk.t_s, trk.p_nmac, label="p(NMAC within horizon)")
axes[2].axhline(ropt.alert_probability, c="r", ls=":", label=f"alert threshold {ropt.alert_probability:g}")
if trk.alert.any():
    axes[2].axvline(trk.t_s[np.argmax(trk.alert)], c="r", lw=1, label="first alert")
axes[2].set(xlabel="t (s)", ylabel="probability", title="NMAC risk", ylim=(-0.02, 1.02))
axes[2].legend()
nbu.savefig(fig, "fig_one_run")
plt.show()
k_last = np.flatnonzero(trk.initialised)[-1]
nbu.record(one_run_final_range_err_pct=float(100 * (trk.range_m[k_last] - r_true[k_last]) / r_true[k_last]),
           one_run_alerted=bool(trk.alert.any()),
           one_run_ttc_at_first_alert_s=float(sim.t_cpa_s - trk.t_s[np.argmax(trk.alert)]) if trk.alert.any() else None)

# %% [markdown]
# ### The monocular alternative without a known size (Bauer et al. 2019)
# `X/b = x/S`, `Y/b = y/S`, `Z/b = f/S` are linear in time under constant velocity: line fits over a trailing
# 5 s window give the time to collision and the miss distance in wingspans, with no range at all.

# %%
cx, cy = sim.camera.cx, sim.camera.cy
mono = sliding_monocular(sim.t_s, sim.z[:, 0] - cx, sim.z[:, 1] - cy, sim.z[:, 2], sim.camera.fx_px, window_s=5.0)
ttc_m = np.array([m.ttc_s if m.ok else np.nan for m in mono])
d_m = np.array([m.dcpa_over_b if m.ok else np.nan for m in mono])
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
axes[0].plot(sim.t_s, ttc_m, label="monocular TTC")
axes[0].plot(sim.t_s, sim.t_cpa_s - sim.t_s, "k--", label="true time to CPA")
axes[0].set(xlabel="t (s)", ylabel="s", title="time to collision, 5 s window")
axes[0].legend()
axes[1].plot(sim.t_s, d_m, label="monocular d_CPA / b")
axes[1].set(xlabel="t (s)", ylabel="wingspans", title="miss distance in wingspans (truth: 0, a hit)")
axes[1].legend()
nbu.savefig(fig, "fig_monocular")
plt.show()

# %% [markdown]
# ### α in the filter
# The booklet's application: "the direction angle can be used as a measurement for the EKF. Another
# possibility is that the calculated α angle is used at the initialization of the EKF." Velocity error of
# the filter (mean over runs of a crossing collision course) without α, with α at initialisation only, and
# with α at initialisation and as a measurement (α measured with 3° noise, `simulate_encounter`).

# %%
n_alpha_runs = 3 if quick else 20
variants = {"no α": {}, "α at init": {"use_alpha_init": True},
            "α at init + update": {"use_alpha_init": True, "use_alpha_update": True}}
verr = {k: [] for k in variants}
for r in range(n_alpha_runs):
    sim_a = simulate_encounter(encounters["crossing_hit"], condition=condition, sigma_alpha_deg=3.0, seed=seed + 100 + r)
    for k, kw in variants.items():
        o = run_tracker(sim_a.t_s, sim_a.z, sim_a.R_cam_from_world, sim_a.camera,
                        own_vel_ned_mps=sim_a.own_vel_ned_mps, alpha_rad=sim_a.alpha_meas_rad, options=topt,
                        compute_risk=False, **kw)
        verr[k].append(np.linalg.norm(o.x[:, 3:6] - sim_a.x_true[:, 3:6], axis=1))
fig, ax = plt.subplots(figsize=(8, 3.6))
for k, v in verr.items():
    ax.plot(sim_a.t_s, np.nanmean(np.array(v), axis=0), label=k)
ax.set(yscale="log", xlabel="t (s)", ylabel="|velocity error| (m/s)", title=f"crossing_hit, mean of {n_alpha_runs} runs")
ax.legend()
nbu.savefig(fig, "fig_alpha_in_ekf")
plt.show()
k5 = np.searchsorted(sim_a.t_s, sim_a.t_s[0] + 5.0)
alpha_tab = pd.DataFrame([{"variant": k, "mean_vel_err_first_5s_mps": float(np.nanmean(np.array(v)[:, :k5])),
                           "mean_vel_err_last_mps": float(np.nanmean(np.array(v)[:, -1]))} for k, v in verr.items()])
nbu.show(nbu.save_table(alpha_tab, "alpha_in_ekf"), "{:.3g}")
nbu.record(alpha_vel_err_first_5s_mps=dict(zip(alpha_tab.variant, alpha_tab.mean_vel_err_first_5s_mps)))

# %% [markdown]
# ## 2. Consistency over Monte Carlo runs
# Average NEES over runs at each step (6 dof: position and velocity) and average NIS (3 dof: u, v, size),
# against the two-sided 95 % chi-square band for the number of runs. A consistent filter keeps ~95 % of
# the steps inside the band.

# %%
steps_all, runs_all = [], []
for k, name in enumerate(selected):
    st, ru = run_encounter_mc(encounters[name], sopts, seed0=k)
    steps_all.append(st)
    runs_all.append(ru)
steps = pd.concat(steps_all, ignore_index=True)
runs_df = pd.concat(runs_all, ignore_index=True)
rows = []
fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
for name, g in steps.groupby("encounter", sort=False):
    for ax, col, dof in ((axes[0], "nees", 6), (axes[1], "nis", 3)):
        gg = g.dropna(subset=[col]).groupby("step")
        m, n, ttc = gg[col].mean(), gg[col].count(), gg["ttc_true_s"].mean()
        lo, hi = chi2.ppf(0.025, dof * n) / n, chi2.ppf(0.975, dof * n) / n
        ax.semilogy(ttc, m, lw=1, label=name)
        valid = n >= 2
        rows.append({"encounter": name, "statistic": col.upper(), "dof": dof, "mean": float(m[valid].mean()),
                     "band_lo95": float(lo[valid].mean()), "band_hi95": float(hi[valid].mean()),
                     "frac_steps_inside95": float(((m >= lo) & (m <= hi))[valid].mean())})
    n_runs = g["run"].nunique()
for ax, dof, lab in ((axes[0], 6, "ANEES"), (axes[1], 3, "ANIS")):
    lo, hi = chi2.ppf(0.025, dof * n_runs) / n_runs, chi2.ppf(0.975, dof * n_runs) / n_runs
    ax.axhspan(lo, hi, color="k", alpha=0.1, label=f"95 % band ({n_runs} runs)")
    ax.set(ylabel=lab)
    ax.legend(fontsize=7, ncol=3)
axes[1].set(xlabel="true time to CPA (s)")
axes[1].invert_xaxis()
nbu.savefig(fig, "fig_consistency")
plt.show()
cons = nbu.save_table(pd.DataFrame(rows), "consistency")
nbu.show(cons, "{:.3g}")

# %% [markdown]
# ## 3. Alert timing
# For every run: was an alert raised, and how long before the CPA? Hits (the true path enters the NMAC
# cylinder) should be alerted early; near misses should not be alerted.

# %%
nbu.save_table(runs_df, "runs")
alerts = (runs_df.groupby("encounter", sort=False)
          .agg(nmac_truth_fraction=("nmac_truth", "mean"), runs=("run", "count"), alerted=("alerted", "mean"),
               median_ttc_at_first_alert_s=("ttc_at_first_alert_s", "median"), correct=("correct", "mean"))
          .reset_index())
nbu.save_table(alerts, "alerts")
nbu.show(alerts, "{:.3g}")
fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
for name, g in steps.groupby("encounter", sort=False):
    p = g.groupby("step").agg(ttc=("ttc_true_s", "mean"), p=("p_nmac", "mean"))
    axes[0].plot(p.ttc, p.p, label=name)
axes[0].axhline(RiskOptions().alert_probability, c="r", ls=":")
axes[0].invert_xaxis()
axes[0].set(xlabel="true time to CPA (s)", ylabel="mean p(NMAC)", title="risk over the encounter (mean of runs)")
axes[0].legend(fontsize=7)
hits = runs_df[runs_df.nmac_truth & runs_df.alerted]
if len(hits):
    axes[1].boxplot([g["ttc_at_first_alert_s"].dropna() for _, g in hits.groupby("encounter", sort=False)],
                    tick_labels=[n for n, _ in hits.groupby("encounter", sort=False)])
axes[1].set(ylabel="time to CPA at first alert (s)", title="warning time on hits")
axes[1].tick_params(axis="x", rotation=20)
nbu.savefig(fig, "fig_alerts")
plt.show()
hit_rows = runs_df[runs_df.nmac_truth]
miss_rows = runs_df[~runs_df.nmac_truth]
nbu.record(hit_alert_fraction=float(hit_rows.alerted.mean()) if len(hit_rows) else None,
           false_alert_fraction=float(miss_rows.alerted.mean()) if len(miss_rows) else None,
           median_warning_time_s=float(hit_rows.ttc_at_first_alert_s.median()) if len(hit_rows) else None,
           anees_inside_fraction=float(cons[cons.statistic == "NEES"].frac_steps_inside95.mean()))

# %% [markdown]
# ## 4. Rendered encounters
# The filter on each rendered `encounter` dataset, with two measurement sources: the automatic wingtip
# extraction on the frames (`evaluation.tracking.io.measurements_from_frames`) and the float64 ground-truth
# tips rounded to pixel centres (`measurements_from_groundtruth`), against the dataset's ground truth.

# %%
from evaluation.tracking.io import dataset_inputs, measurements_from_frames, measurements_from_groundtruth

datasets, problems = nbu.find_datasets(dataset_dirs)
enc = nbu.by_kind(datasets, "encounter")
rows = []
if nbu.needs("encounter", "Tracking on rendered frames", enc, dataset_dirs):
    fig, axes = plt.subplots(1, len(enc), figsize=(6 * len(enc), 3.6), squeeze=False)
    for ax, ds in zip(axes[0], enc):
        inp = dataset_inputs(ds)
        r_true = np.linalg.norm(inp.x_true[:, :3], axis=1) if inp.x_true is not None else None
        if r_true is not None:
            ax.plot(inp.t_s, r_true, "k-", label="true range")
        for meas in (measurements_from_frames(ds), measurements_from_groundtruth(ds)):
            o = run_tracker(inp.t_s, meas.z, inp.R_cam_from_world, ds.camera, own_vel_ned_mps=inp.cam_vel_ned_mps,
                            options=TrackerOptions(), risk_options=RiskOptions(n_samples=200, seed=seed))
            ax.plot(inp.t_s, o.range_m, "o-", ms=3, label=meas.source)
            ok = o.initialised
            rows.append({"dataset": ds.root.name, "source": meas.source, "frames": len(inp.t_s),
                         "detected": int(np.isfinite(meas.z[:, 0]).sum()),
                         "final_range_m": float(o.range_m[ok][-1]) if ok.any() else np.nan,
                         "true_final_range_m": float(r_true[ok][-1]) if (r_true is not None and ok.any()) else np.nan,
                         "alerted": bool(o.alert.any())})
        ax.set(xlabel="t (s)", ylabel="range (m)", title=ds.root.name)
        ax.legend(fontsize=7)
    nbu.savefig(fig, "fig_rendered")
    plt.show()
    rendered = nbu.save_table(pd.DataFrame(rows), "rendered_tracking")
    nbu.show(rendered, "{:.4g}")
    if quick:
        nbu.note("Quick mode: the fixtures are a few frames only, so these runs show that the pipeline works "
                 "end to end on rendered data, not how well the filter converges.")
for p in problems:
    print("note:", p)

# %% [markdown]
# ## 5. Encounter-level evaluation on the suite (issue 14)
# `vsaa track-benchmark datasets/suite --out reports/tracking-suite` runs the tracker on every encounter of the
# suite and writes `tracking.md` and its tables; this section only loads and plots them. The booklet gives no
# tracking figure; beside ours stand the statements it does make (thesis 1.2 on α near the horizon) and the
# literature's alert figures: an NMAC (500 ft horizontal, 100 ft vertical) must be alerted ≥ 12.5 s before CPA
# (the FAA's human-pilot response time); QUT's flight trials gave 8–10 s of warning at 400–900 m.
# Measurement sources: ground-truth tips rounded to pixels with the plain (`gt_tips`) or the wing size model
# (`gt_tips_wing`, α with its own σ), the size-free method of Bauer et al. (`bauer`), and automatic
# measurements on rendered frames where the benchmark has them. Without a report (the quick test run) a tiny one
# is made here on two encounters by the same package function.

# %%
from pathlib import Path as _Path

from evaluation.tracking.benchmark import run_track_benchmark
from evaluation.tracking.encounters import EncounterEvalOptions

tb = nbu.resolve(track_benchmark_dir)
if not (tb / "tracking.json").is_file():
    tb = _Path(out) / "track-benchmark"
    nbu.note(f"No report in `{track_benchmark_dir}`: a quick one (2 runs, 2 encounters) is written to `{tb}`.")
    run_track_benchmark(nbu.resolve("datasets/suite"), tb,
                        EncounterEvalOptions(runs=2, risk_samples=100, sources=("gt_tips", "gt_tips_wing", "bauer")),
                        only=["nmac-headon-straight-wvga", "nearmiss-headon-straight-wvga"],
                        command="(notebook 05, quick)")
tb_steps = pd.read_csv(tb / "steps.csv.gz")
tb_conf = pd.read_csv(tb / "confusion.csv")
tb_enc = pd.read_csv(tb / "encounters.csv")
tb_goals = pd.read_csv(tb / "goals.csv")
tb_wing = pd.read_csv(tb / "wing_vs_plain.csv")
nbu.show(tb_goals, "{:.3g}")
nbu.show(tb_conf, "{:.3g}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
edges = np.array([100, 200, 300, 400, 500, 700, 1000, 1400, 2000, 3000])
for src, g in tb_steps.groupby("source", sort=False):
    g = g[g.range_err_pct.notna()]
    b = np.digitize(g.true_range_m, edges)
    x = [np.sqrt(edges[i - 1] * edges[i]) for i in range(1, len(edges)) if (b == i).sum() >= 5]
    r = [np.median(np.abs(g.range_err_pct[b == i])) for i in range(1, len(edges)) if (b == i).sum() >= 5]
    t = [np.nanmedian(np.abs(g.ttc_err_s[b == i])) for i in range(1, len(edges)) if (b == i).sum() >= 5]
    axes[0].plot(x, r, "o-", label=src)
    axes[1].plot(x, t, "o-", label=src)
axes[0].axhline(5, c="k", ls="--", lw=0.8, label="goal 5 %")
axes[1].axhline(1, c="k", ls="--", lw=0.8, label="goal 1 s")
axes[0].set(xscale="log", yscale="log", xlabel="true range (m)", ylabel="median |range error| (%)",
            title="range error vs true range")
axes[1].set(xscale="log", yscale="log", xlabel="true range (m)", ylabel="median |TTC error| (s)",
            title="time-to-CPA error vs true range")
for ax in axes:
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
nbu.savefig(fig, "fig_suite_error_vs_range")
plt.show()

# %%
fig, ax = plt.subplots(figsize=(11, 3.8))
g = tb_enc[tb_enc.source == "gt_tips"].reset_index(drop=True)
colors = np.where(g.nmac_truth, "tab:red", "tab:blue")
ax.bar(range(len(g)), g.median_ttc_at_first_alert_s.fillna(0), color=colors)
ax.axhline(12.5, c="k", ls="--", lw=0.8, label="alert due >= 12.5 s before CPA (NMAC)")
ax.set_xticks(range(len(g)), g.encounter, rotation=30, ha="right", fontsize=7)
ax.set(ylabel="time to CPA at first alert (s); 0 = none",
       title="gt_tips: first alert per encounter (red: NMAC, blue: no NMAC)")
ax.legend(fontsize=7)
nbu.savefig(fig, "fig_suite_alerts")
plt.show()
nbu.show(tb_wing, "{:.3g}")

# %% [markdown]
# ### Consistency per encounter and per state component
# ANEES of each encounter against its 95 % band over the Monte Carlo runs, and which component of the state the
# covariance misjudges: the mean square of each error over its own predicted σ in the true line-of-sight frame
# (range, horizontal and vertical cross-range, and their rates; 1 = honest), from the report's
# `consistency_components.csv`.

# %%
comp_path = tb / "consistency_components.csv"
tb_comp = pd.read_csv(comp_path) if comp_path.is_file() else pd.DataFrame()
e = tb_enc[tb_enc.source.isin(["gt_tips", "gt_tips_wing"]) & tb_enc.anees.notna()]
fig, axes = plt.subplots(1, 2, figsize=(14, 4.4), gridspec_kw={"width_ratios": [1.1, 1]})
names = list(dict.fromkeys(e.encounter))
for j, (src, g) in enumerate(e.groupby("source", sort=False)):
    g = g.set_index("encounter").reindex(names)
    xs = np.arange(len(names)) + (j - 0.5) * 0.3
    axes[0].vlines(xs, g.anees_lo95, g.anees_hi95, color="0.7", lw=4)
    axes[0].plot(xs, g.anees, "o", label=src)
axes[0].axhline(6, c="k", lw=0.6)
axes[0].set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=7)
axes[0].set(yscale="log", ylabel="ANEES (6 dof; grey: 95 % band)", title="consistency per encounter")
axes[0].legend(fontsize=7)
if len(tb_comp):
    comps = [c for c in tb_comp.columns if c.startswith("ms_")]
    c = tb_comp[tb_comp.source == "gt_tips_wing"]
    w = c.groupby("encounter").apply(lambda d: pd.Series({k: np.average(d[k], weights=d.steps) for k in comps}))
    im = axes[1].imshow(np.log10(w.to_numpy(float)), cmap="RdBu_r", vmin=-1.5, vmax=1.5, aspect="auto")
    axes[1].set_xticks(range(len(comps)), [k[3:] for k in comps], rotation=30, ha="right", fontsize=7)
    axes[1].set_yticks(range(len(w)), w.index, fontsize=7)
    axes[1].set_title("gt_tips_wing: log10 mean square of error / sigma")
    fig.colorbar(im, ax=axes[1])
nbu.savefig(fig, "fig_suite_consistency")
plt.show()

# %% [markdown]
# ### The textbook Monte Carlo test per encounter
# The ANEES above starts every run from the deployed prior (wingspan 11.0 m, intruder velocity 0 ± 40 m/s), whose
# mean error is the same in all runs of an encounter. The textbook test (Bar-Shalom, Li & Kirubarajan 2001,
# sec. 5.4; `anees_random_prior` in `encounters.csv`) draws each run's prior around the truth with the filter's
# own sigmas; the filter settings are chosen on the tune encounters by it. Each encounter's ANEES against its
# two-sided 95 % band (chi-square over the runs); open markers: outside. The booklet gives no consistency figure.

# %%
er = tb_enc[tb_enc.source.isin(["gt_tips", "gt_tips_wing"])]
if "anees_random_prior" in er and er.anees_random_prior.notna().any():
    er = er[er.anees_random_prior.notna()]
    er = er.assign(lo=er.get("anees_random_prior_lo95", er.anees_lo95),
                   hi=er.get("anees_random_prior_hi95", er.anees_hi95))
    names = list(dict.fromkeys(er.encounter))
    fig, ax = plt.subplots(figsize=(12, 4.2))
    for j, (src, g) in enumerate(er.groupby("source", sort=False)):
        g = g.set_index("encounter").reindex(names)
        xs = np.arange(len(names)) + (j - 0.5) * 0.3
        inside = (g.anees_random_prior >= g.lo) & (g.anees_random_prior <= g.hi)
        ax.vlines(xs, g.lo, g.hi, color="0.75", lw=5)
        line, = ax.plot(xs[inside], g.anees_random_prior[inside], "o", label=f"{src}: inside")
        ax.plot(xs[~inside], g.anees_random_prior[~inside], "o", mfc="none", mec=line.get_color(), mew=1.5,
                label=f"{src}: outside")
    ax.axhline(6, c="k", lw=0.6)
    roles = er.drop_duplicates("encounter").set_index("encounter").role.reindex(names)
    ax.set_xticks(range(len(names)), [f"{n} ({r})" for n, r in zip(names, roles)], rotation=35, ha="right",
                  fontsize=7)
    ax.set(yscale="log", ylabel="ANEES, prior drawn per run (6 dof)",
           title="textbook Monte Carlo test per encounter (grey: 95 % band)")
    ax.legend(fontsize=7, ncol=2)
    nbu.savefig(fig, "fig_suite_textbook_anees")
    plt.show()
    inside_all = (er.anees_random_prior >= er.lo) & (er.anees_random_prior <= er.hi)
    nbu.record(textbook_anees_inside={src: f"{int(v.sum())}/{len(v)}" for src, v in inside_all.groupby(er.source)})
else:
    nbu.note("This report has no textbook-test ANEES (`vsaa track-benchmark --no-random-prior`).")

# %% [markdown]
# ### Pixel rounding is correlated frame to frame; where the wing is foreshortened
# The filter's measurement noise is the rounding of the two tips to pixels. It is not white: over a random
# lattice phase the errors of one coordinate at two frames correlate as the sawtooth's own
# `rho = 1 - 6 f (1 - f)` of the fractional difference of its exact values, smoothed by the intruder's attitude
# jitter (`evaluation.tracking.rounding`). Left: that correlation against the frames' separation, for a tip
# creeping at 0.02 px per frame with and without 0.1 px of jitter. The tracker turns it into a variance factor
# per measurement (the third pass of `evaluation/tracking/README.md`). Right: the true span at >= 5° elevation
# over the broadside model's (`encounters.broadside_span_ratio`), the most the wing model can gain over the plain
# one. On the 'oblique' encounters the wing's image is tilted (α 30–35°) but the wing is within 1–3 % of
# broadside beyond ~300 m, under the wingspan prior's −2.4 % bias (11.0 m against the c172p mesh's 11.27 m): seen
# from above or below, not from the side. The two 'foreshortened' encounters (eighth pass: a slower intruder
# crossing at 115–120°, seen from its side) sit at 16–20 % short, where the wing model earns its keep (the
# wing-vs-plain table above). The booklet says nothing on either; thesis 1.2's statement is about α near the
# horizon (tens of degrees of error below 1° of elevation), which α's own σ carries.

# %%
from evaluation.tracking.encounters import broadside_span_ratio, encounter_truth, load_suite
from evaluation.tracking.rounding import sawtooth_correlation

fig, axes = plt.subplots(1, 2, figsize=(13, 3.8))
lag = np.arange(0, 120)
for sd, lab in ((0.0, "no jitter"), (0.1, "0.1 px jitter (tau = 2 frames)")):
    share = 2 * sd**2 * (1 - np.exp(-lag / 2.0))
    axes[0].plot(lag, sawtooth_correlation(0.02 * lag, share), label=lab)
axes[0].set(xlabel="frames apart", ylabel="correlation of the rounding errors",
            title="a tip creeping 0.02 px per frame")
axes[0].axhline(0, c="k", lw=0.6)
axes[0].legend(fontsize=7)
_, suite_entries = load_suite(nbu.resolve("datasets/suite"))
for entry in suite_entries:
    if not any(t in entry.tags for t in ("oblique", "foreshortened", "converging", "crossing")):
        continue
    tr = encounter_truth(entry.scenario)
    ratio = broadside_span_ratio(tr)
    ok = np.isfinite(ratio) & (np.abs(tr.elevation_deg) >= 5)
    if ok.sum() >= 5:
        axes[1].plot(np.linalg.norm(tr.x_true[ok, :3], axis=1), 100 * (ratio[ok] - 1), ".", ms=3, label=entry.name)
axes[1].axhline(100 * (11.0 / 11.27 - 1), c="k", ls="--", lw=0.8, label="wingspan prior's bias (11.0 / 11.27)")
axes[1].set(xscale="log", xlabel="true range (m)", ylabel="true span / broadside model - 1 (%)",
            title="foreshortening at >= 5° elevation")
axes[1].legend(fontsize=6)
nbu.savefig(fig, "fig_suite_rounding_and_foreshortening")
plt.show()

# %% [markdown]
# ### Automatic measurements (detection + wingtips)
# The same confusion table for the automatic chain on the rendered suite (`--bench-dir`): `auto_tips` (wingtip
# extraction on the whole frame) and `auto_det:<method>` (tips inside each detection window). Encounters without a
# rendered dataset, or with too few measured frames, are listed as such, not dropped.

# %%
auto = tb_enc[tb_enc.source.str.startswith("auto")]
if len(auto):
    nbu.show(auto[["encounter", "role", "source", "nmac_truth", "measured_fraction", "median_abs_range_err_pct",
                   "n_true_alert", "n_late_alert", "n_missed_alert", "n_false_alert", "median_ttc_at_first_alert_s",
                   "status"]], "{:.3g}")
else:
    nbu.note("No automatic measurements in this report (no rendered suite given with `--bench-dir`).")
gt = tb_conf[(tb_conf.source == "gt_tips") & (tb_conf.role == "all")]
nbu.record(suite_true_alerts=int(gt.true_alerts.sum()), suite_nmac_runs=int(gt.nmac_runs.sum()),
           suite_false_alerts=int(gt.false_alerts.sum()), suite_report=str(tb))
