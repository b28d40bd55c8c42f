"""Monte Carlo study of the tracking EKF on simulated encounters (issue 6, SPEC §7.3) [reconstructed].

For each encounter of :data:`~evaluation.tracking.simulate.STANDARD_ENCOUNTERS` (head-on, crossing,
overtaking; hits and near misses) and each run: simulate the own path, the intruder (white-noise
acceleration with the filter's PSD) and the camera measurements, run the EKF and the risk assessment,
and compare with the truth.

Consistency: the average NEES over runs at each step (ANEES, 6 dof) against the two-sided 95 %
chi-square interval for N runs, ``chi2.ppf([0.025, 0.975], 6 N) / N``; likewise the NIS (3 dof).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import chi2

from .ekf import TrackerOptions
from .risk import RiskOptions
from .simulate import STANDARD_ENCOUNTERS, EncounterSpec, simulate_encounter
from .track import run_tracker

__all__ = ["StudyOptions", "run_encounter_mc", "run_study"]


@dataclass(frozen=True, kw_only=True)
class StudyOptions:
    """Options of :func:`run_study`.

    Parameters
    ----------
    quick : bool
        4 runs per encounter and 200 risk samples (seconds).
    runs : int or None
        Runs per encounter (default 50; quick 4).
    condition : str
        Pixel condition (``vsaa.camera.measure``).
    sigma_px : float
        Pixel noise of the noisy conditions (default 0.5).
    size_source : {'model', 'wingtips'}
    seed : int
    risk_samples : int or None
        Monte Carlo samples of p_nmac per step (default 500; quick 200).
    iterations : int
        EKF update iterations (1 = EKF, > 1 = iterated EKF; default 5).
    size_model : {'range', 'wing'}
        The filter's size model ('wing' uses the simulated alpha measurement, 3 deg noise).
    """

    quick: bool = False
    runs: int | None = None
    condition: str = "subpixel"
    sigma_px: float = 0.5
    size_source: str = "model"
    seed: int = 0
    risk_samples: int | None = None
    iterations: int = 5
    size_model: str = "range"

    def __post_init__(self):
        if self.runs is not None and not (isinstance(self.runs, int) and self.runs >= 2):
            raise ValueError(f"runs: {self.runs!r} is not allowed; expected an integer >= 2")
        if self.condition not in ("exact", "subpixel", "rounded", "rounded_noisy"):
            raise ValueError(f"condition: {self.condition!r} is not known")
        if self.size_model not in ("range", "wing", "wing_alpha"):
            raise ValueError(f"size_model: {self.size_model!r} is not known; allowed: range, wing, wing_alpha")
        if self.size_source not in ("model", "wingtips"):
            raise ValueError(f"size_source: {self.size_source!r} is not known; allowed: model, wingtips")

    @property
    def n_runs(self) -> int:
        return self.runs if self.runs is not None else (4 if self.quick else 50)

    @property
    def n_risk_samples(self) -> int:
        return self.risk_samples if self.risk_samples is not None else (200 if self.quick else 500)

    def measurement_sigma_px(self) -> float:
        """The filter's pixel sigma matched to the condition (rounding = uniform, 1/sqrt(12) px)."""
        q = 1.0 / 12.0
        return {"exact": 0.05, "subpixel": self.sigma_px, "rounded": np.sqrt(q),
                "rounded_noisy": float(np.sqrt(self.sigma_px**2 + q))}[self.condition]


def run_encounter_mc(spec: EncounterSpec, opts: StudyOptions, *, seed0: int = 0):
    """All runs of one encounter.

    Returns
    -------
    steps : pandas.DataFrame
        One row per (run, step): t, true time to CPA, NEES, NIS, range errors, p_nmac, alert.
    runs : pandas.DataFrame
        One row per run: truth NMAC, first alert, time to CPA at the first alert.
    """
    sig = opts.measurement_sigma_px()
    # a span from two measured tips has sqrt(2) times the noise of one pixel
    sig_s = sig * np.sqrt(2.0) if opts.size_source == "wingtips" else sig
    topt = TrackerOptions(accel_psd_m2ps3=max(spec.accel_psd_m2ps3, 1e-4), sigma_uv_px=sig, sigma_size_px=sig_s,
                          iterations=opts.iterations)
    ropt = RiskOptions(n_samples=opts.n_risk_samples, seed=opts.seed)
    rows, runs = [], []
    for r in range(opts.n_runs):
        seed = opts.seed * 100003 + seed0 * 1009 + r
        sim = simulate_encounter(spec, condition=opts.condition, sigma_px=opts.sigma_px,
                                 size_source=opts.size_source, sigma_size_px=opts.sigma_px, seed=seed)
        out = run_tracker(sim.t_s, sim.z, sim.R_cam_from_world, sim.camera, own_vel_ned_mps=sim.own_vel_ned_mps,
                          alpha_rad=sim.alpha_meas_rad, size_model=opts.size_model, options=topt,
                          risk_options=ropt)
        init = out.initialised
        e = out.x[:, :6] - sim.x_true
        nees = np.full(len(sim.t_s), np.nan)
        if init.any():
            nees[init] = np.einsum("ni,nij,nj->n", e[init], np.linalg.inv(out.P[init][:, :6, :6]), e[init])
        tr = np.linalg.norm(sim.x_true[:, :3], axis=1)
        ttc = sim.t_cpa_s - sim.t_s
        mono = _monocular(sim)
        rows.append(pd.DataFrame({
            "encounter": spec.name, "run": r, "step": np.arange(len(sim.t_s)), "t_s": sim.t_s, "ttc_true_s": ttc,
            "true_range_m": tr, "range_m": out.range_m, "range_sigma_m": out.range_sigma_m,
            "range_err_pct": 100 * (out.range_m - tr) / tr, "nees": nees, "nis": out.nis,
            "missed": ~np.isfinite(sim.z[:, 0]), "p_nmac": out.p_nmac, "alert": out.alert,
            "tcpa_est_s": out.tcpa_s, "mono_tcpa_s": mono[0], "mono_dcpa_over_b": mono[1]}))
        first = int(np.argmax(out.alert)) if out.alert.any() else None
        runs.append({"encounter": spec.name, "run": r, "nmac_truth": sim.nmac_truth,
                     "t_cpa_s": sim.t_cpa_s, "alerted": first is not None,
                     "first_alert_t_s": sim.t_s[first] if first is not None else np.nan,
                     "ttc_at_first_alert_s": ttc[first] if first is not None else np.nan,
                     "alert_at_last_step": bool(out.alert[-1]),
                     "alert_fraction_of_steps": float(out.alert.mean()),
                     "correct": (first is not None) == sim.nmac_truth})
    return pd.concat(rows, ignore_index=True), pd.DataFrame(runs)


def _monocular(sim, window_s: float = 2.0):
    """Size-free time to CPA and miss distance in wingspans (Bauer et al.) from the simulated pixels."""
    from .monocular import sliding_monocular_rays

    cam, z = sim.camera, sim.z
    rays = np.stack([(z[:, 0] - cam.cx) / cam.fx_px, (z[:, 1] - cam.cy) / cam.fy, np.ones(len(z))], -1)
    d = np.einsum("nji,nj->ni", sim.R_cam_from_world, rays)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    res = sliding_monocular_rays(sim.t_s, d, z[:, 2], cam.fx_px, window_s=window_s)
    return np.array([r.tcpa_s for r in res]), np.array([r.dcpa_over_b for r in res])


def _consistency(steps: pd.DataFrame, col: str, dof: int):
    g = steps.groupby("step")
    mean = g[col].mean()
    n = g[col].count()
    lo = chi2.ppf(0.025, dof * n) / n
    hi = chi2.ppf(0.975, dof * n) / n
    inside = (mean >= lo) & (mean <= hi)
    valid = n >= 2
    return mean, lo, hi, inside, valid


def _summary(spec: EncounterSpec, steps: pd.DataFrame, runs: pd.DataFrame) -> dict:
    n_runs = int(runs.shape[0])
    anees, lo, hi, inside, valid = _consistency(steps, "nees", 6)
    anis, nlo, nhi, ninside, nvalid = _consistency(steps.dropna(subset=["nis"]), "nis", 3)
    g = steps.groupby("step")
    rms = np.sqrt(g["range_err_pct"].apply(lambda s: np.nanmean(s**2)))
    ttc = g["ttc_true_s"].mean()
    below = rms < 10.0
    # the time to CPA after which the RMS range error stays below 10 %
    if below.all():
        ttc_below = float(ttc.iloc[0])
    elif below.iloc[-1]:
        last_bad = int(np.where(~below.to_numpy())[0][-1])
        ttc_below = float(ttc.iloc[last_bad + 1])
    else:
        ttc_below = float("nan")
    at20 = (ttc - 20.0).abs().idxmin()
    chi_all = (chi2.ppf(0.025, 6 * steps["nees"].count()) / steps["nees"].count(),
               chi2.ppf(0.975, 6 * steps["nees"].count()) / steps["nees"].count())
    hits = runs[runs.nmac_truth]
    misses = runs[~runs.nmac_truth]
    return {
        "encounter": spec.name, "runs": n_runs, "steps": int(steps["step"].max() + 1),
        "closing_speed_mps": spec.closing_speed_mps(), "t_cpa_s": spec.t_cpa_s(),
        "start_range_m": float(steps.loc[steps.step == 0, "true_range_m"].mean()),
        "nmac_truth_fraction": float(runs.nmac_truth.mean()),
        "mean_anees": float(anees[valid].mean()), "anees_lo95": float(lo[valid].mean()),
        "anees_hi95": float(hi[valid].mean()),
        "mean_nees_all_samples_lo95": float(chi_all[0]), "mean_nees_all_samples_hi95": float(chi_all[1]),
        "frac_steps_anees_inside95": float(inside[valid].mean()),
        "mean_anis": float(anis[nvalid].mean()), "anis_lo95": float(nlo[nvalid].mean()),
        "anis_hi95": float(nhi[nvalid].mean()), "frac_steps_anis_inside95": float(ninside[nvalid].mean()),
        "rms_range_err_pct_first": float(rms.iloc[0]), "rms_range_err_pct_last": float(rms.iloc[-1]),
        "ttc_at_which_rms_range_err_below_10pct_s": ttc_below,
        "rms_range_err_pct_at_ttc20": float(rms.loc[at20]) if abs(ttc.loc[at20] - 20.0) < 0.2 else float("nan"),
        "missed_fraction": float(steps["missed"].mean()),
        "ekf_median_abs_tcpa_err_s_ttc_5_15": float((steps.tcpa_est_s - steps.ttc_true_s)[
            steps.ttc_true_s.between(5, 15)].abs().median()),
        "mono_median_abs_tcpa_err_s_ttc_5_15": float((steps.mono_tcpa_s - steps.ttc_true_s)[
            steps.ttc_true_s.between(5, 15)].abs().median()),
        "mono_median_dcpa_over_b_ttc_5_15": float(steps.mono_dcpa_over_b[steps.ttc_true_s.between(5, 15)].median()),
        "hit_runs": len(hits), "hit_alert_fraction": float(hits.alerted.mean()) if len(hits) else float("nan"),
        "hit_median_ttc_at_first_alert_s": float(hits.ttc_at_first_alert_s.median()) if len(hits) else float("nan"),
        "miss_runs": len(misses),
        "false_alert_fraction": float(misses.alerted.mean()) if len(misses) else float("nan"),
    }


def _plots(steps: pd.DataFrame, runs: pd.DataFrame, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    names = list(dict.fromkeys(steps["encounter"]))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for name in names:
        s = steps[steps.encounter == name]
        g = s.groupby("step")
        axes[0].plot(g["ttc_true_s"].mean(), g["nees"].mean(), lw=1, label=name)
        axes[1].plot(g["ttc_true_s"].mean(), np.sqrt(g["range_err_pct"].apply(lambda v: np.nanmean(v**2))), lw=1,
                     label=name)
    n = int(runs.groupby("encounter").size().min())
    lo, hi = chi2.ppf(0.025, 6 * n) / n, chi2.ppf(0.975, 6 * n) / n
    axes[0].axhspan(lo, hi, color="0.85", label=f"95% interval, {n} runs")
    axes[0].set(xlabel="true time to CPA (s)", ylabel="average NEES (6 dof)", title="Consistency",
                yscale="log")
    axes[1].axhline(10, color="k", ls="--", lw=0.8)
    axes[1].axvline(20, color="k", ls=":", lw=0.8)
    axes[1].set(xlabel="true time to CPA (s)", ylabel="RMS range error (%)", title="Range error", yscale="log")
    for ax in axes:
        ax.invert_xaxis()
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    f = out / "tracking_consistency_range.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, name in enumerate(names):
        r = runs[runs.encounter == name]
        y = r.ttc_at_first_alert_s.fillna(0.0)
        ax.scatter(np.full(len(r), i) + np.linspace(-0.2, 0.2, len(r)), y, s=10,
                   c=np.where(r.correct, "tab:green", "tab:red"))
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=8)
    ax.set(ylabel="time to CPA at first alert (s); 0 = no alert",
           title="First alert (green: correct, red: missed or false)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    f = out / "tracking_first_alert.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f)
    return files


def _encounter_task(task):
    """One encounter's Monte Carlo runs (a picklable unit for :func:`vsaa.fanout.run_tasks`)."""
    spec, opts, seed0 = task
    return run_encounter_mc(spec, opts, seed0=seed0)


def run_study(opts: StudyOptions, out, fanout=None) -> tuple[list[Path], str]:
    """Run the study and write ``tracking_summary.csv``, ``tracking_steps.csv``, ``tracking_runs.csv``,
    ``tracking_summary.json`` and two PNGs into ``out``.

    ``fanout`` (:class:`vsaa.fanout.FanoutOptions`) spreads the encounters over local processes or a
    Dask cluster; every encounter has its own seed, so the result does not depend on where it ran.

    Returns
    -------
    files : list of Path
    text : str
        A short human-readable summary (the done-criterion figures).
    """
    from vsaa.dataset import atomic_write_text

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from vsaa.fanout import FanoutOptions, run_tasks

    all_steps, all_runs, summ = [], [], []
    results = run_tasks(_encounter_task, [(spec, opts, i) for i, spec in enumerate(STANDARD_ENCOUNTERS)],
                        fanout or FanoutOptions(progress=False), desc="track-study", unit="encounter")
    for spec, (steps, runs) in zip(STANDARD_ENCOUNTERS, results):
        all_steps.append(steps)
        all_runs.append(runs)
        summ.append(_summary(spec, steps, runs))
    steps = pd.concat(all_steps, ignore_index=True)
    runs = pd.concat(all_runs, ignore_index=True)
    summary = pd.DataFrame(summ)
    files = []
    for name, df in (("tracking_summary.csv", summary), ("tracking_runs.csv", runs)):
        atomic_write_text(out / name, df.to_csv(index=False))
        files.append(out / name)
    agg = steps.groupby(["encounter", "step"]).agg(
        t_s=("t_s", "mean"), ttc_true_s=("ttc_true_s", "mean"), anees=("nees", "mean"), anis=("nis", "mean"),
        rms_range_err_pct=("range_err_pct", lambda v: float(np.sqrt(np.nanmean(v**2)))),
        mean_p_nmac=("p_nmac", "mean"), alert_fraction=("alert", "mean"),
        missed_fraction=("missed", "mean")).reset_index()
    atomic_write_text(out / "tracking_steps.csv", agg.to_csv(index=False))
    files.append(out / "tracking_steps.csv")
    files += _plots(steps, runs, out)
    head = summary.set_index("encounter").loc["head_on_hit"]
    consistent = bool(head.anees_lo95 <= head.mean_anees <= head.anees_hi95)
    meta = {"options": {**opts.__dict__, "n_runs": opts.n_runs, "n_risk_samples": opts.n_risk_samples,
                        "filter_sigma_px": opts.measurement_sigma_px()},
            "encounters": [s.__dict__ for s in STANDARD_ENCOUNTERS],
            "risk_thresholds": RiskOptions(n_samples=opts.n_risk_samples, seed=opts.seed).to_dict(),
            "done_criterion_head_on_1km": {
                "mean_anees": float(head.mean_anees), "interval95": [float(head.anees_lo95), float(head.anees_hi95)],
                "consistent": consistent,
                "rms_range_err_pct_first": float(head.rms_range_err_pct_first),
                "rms_range_err_pct_at_ttc20": float(head.rms_range_err_pct_at_ttc20),
                "ttc_at_which_rms_range_err_below_10pct_s": float(head.ttc_at_which_rms_range_err_below_10pct_s)},
            "summary": summ}
    atomic_write_text(out / "tracking_summary.json", json.dumps(meta, indent=2, default=str))
    files.append(out / "tracking_summary.json")
    lines = [f"{r.encounter:22s} ANEES {r.mean_anees:5.2f} [{r.anees_lo95:.2f}, {r.anees_hi95:.2f}] "
             f"inside {100 * r.frac_steps_anees_inside95:3.0f}%  ANIS {r.mean_anis:4.2f}  "
             f"range err RMS {r.rms_range_err_pct_first:4.1f}% -> {r.rms_range_err_pct_last:4.1f}%  "
             f"<10% from TTC {r.ttc_at_which_rms_range_err_below_10pct_s:5.1f} s  "
             f"alert hits {r.hit_alert_fraction:.2f} (TTC {r.hit_median_ttc_at_first_alert_s:4.1f} s) "
             f"false {r.false_alert_fraction:.2f}" for r in summary.itertuples()]
    return files, "\n".join(lines)
