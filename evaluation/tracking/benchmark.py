"""``vsaa track-benchmark SUITE``: the encounter-level tracking evaluation over a suite (issue 14).

Runs :func:`evaluation.tracking.encounters.evaluate_encounter` on every encounter of the suite, chooses
the alert thresholds on the ``tune`` encounters only, applies them to all, and writes the tables, the
figures and ``tracking.md`` (the booklet's statements beside our figures, the goals met or missed).
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from .encounters import (
    EncounterEvalOptions,
    alerts_from_p,
    component_table,
    confusion_table,
    encounter_table,
    evaluate_encounter,
    load_suite,
    outcome,
    range_bin_table,
)

log = logging.getLogger("vsaa.track")

__all__ = ["BOOKLET", "GOALS", "apply_thresholds", "check_accel_psd_floors", "run_track_benchmark",
           "tune_thresholds", "wing_vs_plain"]

BOOKLET = {
    "ekf": "an EKF in order to predict the relative 3D position of the intruder [from] the subtended angle and "
           "the size (no equations, no figures)",
    "alpha_in_ekf": "the direction angle can be used as a measurement for the EKF ... or at the initialization",
    "1.2": "the closer the intruder is to the horizontal (y) axis the bigger the error of the alpha; the bigger "
           "the distance ... the spatial discretization gives higher error value",
    "qut": "QUT's flight trials gave 8-10 s of warning at 400-900 m detection range (cited in issue 14)",
    "faa": "12.5 s: the human-pilot response time of the FAA's collision-avoidance guidance",
}
GOALS = {
    "range_err_span_ge8_pct": 5.0,
    "ttc_err_last20s_s": 1.0,
    "alert_lead_s": 12.5,
}
PROBABILITY_GRID = (0.1, 0.2, 0.3, 0.5, 0.7)
PERSISTENCE_GRID_S = (0.5, 1.0, 2.0)


def apply_thresholds(steps: pd.DataFrame, runs: pd.DataFrame, probability: float, persistence_s: float,
                     lead_s: float) -> pd.DataFrame:
    """Recompute every run's alert outcome for another alert rule (p(NMAC) >= p for >= persistence)."""
    out = runs.copy()
    first = {}
    for key, st in steps.groupby(["encounter", "source", "run"], sort=False):
        al = alerts_from_p(st["t_s"].to_numpy(), st["p_nmac"].to_numpy(), probability, persistence_s)
        first[key] = float(st["ttc_true_s"].to_numpy()[np.argmax(al)]) if al.any() else np.nan
    ttc = [first.get((r.encounter, r.source, r.run), np.nan) for r in out.itertuples()]
    out["ttc_at_first_alert_s"] = ttc
    out["alerted"] = np.isfinite(ttc)
    out["outcome"] = [outcome(bool(r.nmac_truth), bool(r.tracked), t, lead_s) for r, t in zip(out.itertuples(), ttc)]
    return out


def tune_thresholds(steps: pd.DataFrame, runs: pd.DataFrame, lead_s: float) -> pd.DataFrame:
    """Score every (source, p, persistence) on the tune encounters.

    Score = in-time alerts - (missed + late + false alerts); ties go to the larger median warning time, then
    to the default rule. Returns one row per candidate with ``chosen`` marking the pick per source.
    """
    tune_keys = set(runs.loc[runs.role == "tune", "encounter"])
    st = steps[steps.encounter.isin(tune_keys)]
    ru = runs[runs.encounter.isin(tune_keys)]
    rows = []
    for p in PROBABILITY_GRID:
        for ps in PERSISTENCE_GRID_S:
            r = apply_thresholds(st, ru, p, ps, lead_s)
            for src, g in r.groupby("source"):
                oc = g.outcome.value_counts()
                good = int(oc.get("true_alert", 0))
                bad = int(oc.get("missed_alert", 0) + oc.get("late_alert", 0) + oc.get("false_alert", 0))
                lead = g.loc[g.nmac_truth & g.alerted, "ttc_at_first_alert_s"]
                rows.append({"source": src, "alert_probability": p, "alert_persistence_s": ps, "score": good - bad,
                             "true_alerts": good, "bad_outcomes": bad,
                             "median_lead_s": float(lead.median()) if len(lead) else np.nan,
                             "is_default": p == 0.3 and ps == 1.0})
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    df["chosen"] = False
    for src, g in df.groupby("source"):
        g = g.assign(_lead=g.median_lead_s.fillna(-1.0))
        best = g.sort_values(["score", "_lead", "is_default"], ascending=False).index[0]
        df.loc[best, "chosen"] = True
    return df


FORESHORTENED_RATIO = 0.9
"""A step's wing is *foreshortened* where its true span is at most this fraction of the broadside model's
(``broadside_ratio``, :func:`.encounters.broadside_span_ratio`): 10 % short, four times the wingspan prior's
-2.4 % bias, so what the wing model can gain there is not hidden under that bias (tracking README)."""


def _oblique_and_foreshortened(d: pd.DataFrame):
    """The steps at >= 5 deg elevation with |alpha| >= 20 deg, and those whose wing is foreshortened."""
    high = d[np.abs(d.elevation_deg) >= 5]
    obl = high[np.abs(high.alpha_true_deg) >= 20]
    short = high[high.broadside_ratio <= FORESHORTENED_RATIO] if "broadside_ratio" in high else high.iloc[:0]
    return obl, short


def _median_abs_err(d: pd.DataFrame) -> float:
    return float(np.nanmedian(np.abs(d.range_err_pct))) if len(d) else np.nan


def wing_vs_plain(steps: pd.DataFrame) -> pd.DataFrame:
    """Issue 14's test of the wing model, per encounter: median |range error| of ``gt_tips_wing`` against
    ``gt_tips``

    - over all steps (never worse by more than the wing model's own median 1-sigma, in % of range);
    - over the steps at >= 5 deg elevation where the image of the wing is tilted, |alpha| >= 20 deg (the
      issue's "seen obliquely", literally: ``oblique_*``);
    - over the steps at >= 5 deg elevation where the wing is foreshortened, ``broadside_ratio`` <=
      :data:`FORESHORTENED_RATIO` (``foreshortened_*``): what the wing model exists to correct. A tilted image
      is not a foreshortened wing: seen from above or below, a broadside wing's image tilts by tens of degrees
      at full length (the suite's 'oblique' encounters: alpha 30-35 deg, ratio ~0.98).

    ``wing_better_when_*``: the wing model's median error there is below the plain one's (None without such
    steps)."""
    rows = []
    for enc, st in steps.groupby("encounter", sort=False):
        w = st[st.source == "gt_tips_wing"]
        p = st[st.source == "gt_tips"]
        if w.empty or p.empty:
            continue
        sig = float(np.nanmedian(100 * w.range_sigma_m / w.true_range_m))
        ew, ep = float(np.nanmedian(np.abs(w.range_err_pct))), float(np.nanmedian(np.abs(p.range_err_pct)))
        (wo, ws), (po, ps) = _oblique_and_foreshortened(w), _oblique_and_foreshortened(p)
        high_p = p[np.abs(p.elevation_deg) >= 5]
        rows.append({"encounter": enc, "role": st.role.iloc[0],
                     "plain_median_abs_range_err_pct": ep, "wing_median_abs_range_err_pct": ew,
                     "wing_median_sigma_pct": sig, "wing_within_own_1sigma": bool(ew <= ep + sig),
                     "broadside_ratio_median_el_ge5": (float(np.nanmedian(high_p.broadside_ratio))
                                                       if "broadside_ratio" in p and len(high_p) else np.nan),
                     "oblique_steps": len(wo), "plain_oblique_err_pct": _median_abs_err(po),
                     "wing_oblique_err_pct": _median_abs_err(wo),
                     "foreshortened_steps": len(ws), "plain_foreshortened_err_pct": _median_abs_err(ps),
                     "wing_foreshortened_err_pct": _median_abs_err(ws)})
    df = pd.DataFrame(rows)
    if len(df):
        for kind in ("oblique", "foreshortened"):
            df[f"wing_better_when_{kind}"] = np.where(df[f"{kind}_steps"] > 0,
                                                      df[f"wing_{kind}_err_pct"] < df[f"plain_{kind}_err_pct"], None)
    return df


def _plots(steps: pd.DataFrame, enc: pd.DataFrame, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    sources = list(dict.fromkeys(steps.source))
    bins = np.array([100, 200, 300, 400, 500, 700, 1000, 1400, 2000, 3000])
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    for src in sources:
        s = steps[(steps.source == src) & steps.range_err_pct.notna()]
        if s.empty:
            continue
        idx = np.digitize(s.true_range_m, bins)
        x, m1, m2, lo1, hi1 = [], [], [], [], []
        for i in np.unique(idx):
            g = s[idx == i]
            if len(g) < 5 or i == 0 or i == len(bins):
                continue
            x.append(np.sqrt(bins[i - 1] * bins[i]))
            a = np.abs(g.range_err_pct)
            m1.append(a.median())
            lo1.append(a.quantile(0.25))
            hi1.append(a.quantile(0.75))
            m2.append(np.nanmedian(np.abs(g.ttc_err_s)))
        axes[0].plot(x, m1, "o-", label=src)
        axes[0].fill_between(x, lo1, hi1, alpha=0.15)
        axes[1].plot(x, m2, "o-", label=src)
    axes[0].axhline(GOALS["range_err_span_ge8_pct"], c="k", ls="--", lw=0.8, label="goal 5 % (spans >= 8 px)")
    axes[0].set(xscale="log", yscale="log", xlabel="true range (m)", ylabel="|range error| (%), median and IQR",
                title="Range error vs true range, all encounters and runs")
    axes[1].axhline(GOALS["ttc_err_last20s_s"], c="k", ls="--", lw=0.8, label="goal 1 s (last 20 s)")
    axes[1].set(xscale="log", yscale="log", xlabel="true range (m)", ylabel="median |time-to-CPA error| (s)",
                title="Time-to-CPA error vs true range")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    files.append(out / "fig_error_vs_range.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    e = enc[enc.source.isin(["gt_tips", "gt_tips_wing", "auto_tips"]) & enc.anees.notna()]
    if len(e):
        fig, ax = plt.subplots(figsize=(12, 4.2))
        names = list(dict.fromkeys(e.encounter))
        for j, src in enumerate(dict.fromkeys(e.source)):
            g = e[e.source == src].set_index("encounter").reindex(names)
            xs = np.arange(len(names)) + (j - 1) * 0.25
            ax.errorbar(xs, g.anees, yerr=None, fmt="o", label=src)
            ax.vlines(xs, g.anees_lo95, g.anees_hi95, color="0.6", lw=3, alpha=0.5)
        ax.axhline(6, c="k", lw=0.6)
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=7)
        ax.set(yscale="log", ylabel="ANEES (6 dof; grey: 95 % band)", title="Consistency per encounter")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        files.append(out / "fig_anees.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files


def _md_table(df: pd.DataFrame, cols=None, fmt="{:.3g}") -> str:
    d = df if cols is None else df[cols]
    head = "| " + " | ".join(d.columns) + " |\n| " + " | ".join("---" for _ in d.columns) + " |\n"
    lines = []
    for r in d.itertuples(index=False):
        cells = []
        for v in r:
            if isinstance(v, (float, np.floating)):
                cells.append("" if not np.isfinite(v) else fmt.format(v))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def _goals(enc: pd.DataFrame, steps: pd.DataFrame, conf: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for src in ("gt_tips", "gt_tips_wing"):
        s = steps[steps.source == src]
        if s.empty:
            continue
        for role in ("tune", "judge", "all"):
            r = s if role == "all" else s[s.role == role]
            big = r[(r.span_px >= 8) & r.measured]
            late = r[r.ttc_true_s <= 20]
            e = enc[(enc.source == src) & ((enc.role == role) | (role == "all"))]
            re_ = float(np.nanmedian(np.abs(big.range_err_pct))) if len(big) else np.nan
            te = float(np.nanmedian(np.abs(late.ttc_err_s))) if len(late) else np.nan
            inside = e.anees_inside95.dropna()
            rnd = (e.anees_random_prior_inside95.dropna().astype(bool) if "anees_random_prior_inside95" in e
                   else pd.Series(dtype=bool))
            ru = runs[(runs.source == src) & ((runs.role == role) | (role == "all"))]
            nm = ru[ru.nmac_truth]
            near = ru[ru.tags.fillna("").str.contains("near-miss") & ~ru.nmac_truth]
            other = ru[~ru.nmac_truth]
            rows.append({"source": src, "role": role,
                         "nmac_alerted_in_time": f"{int((nm.outcome == 'true_alert').sum())}/{len(nm)}",
                         "alert_goal_met": bool(len(nm) and (nm.outcome == "true_alert").all()),
                         "false_alerts_near_miss_tagged": f"{int((near.outcome == 'false_alert').sum())}/{len(near)}",
                         "false_alerts_all_non_nmac": f"{int((other.outcome == 'false_alert').sum())}/{len(other)}",
                         "median_range_err_pct_span_ge8": re_, "range_goal_met": bool(re_ <= 5.0),
                         "median_ttc_err_s_last20s": te, "ttc_goal_met": bool(te <= 1.0),
                         "encounters_anees_inside95": f"{int(inside.sum())}/{len(inside)}",
                         "anees_goal_met": bool(len(inside) and inside.all()),
                         "encounters_anees_inside95_random_prior": f"{int(rnd.sum())}/{len(rnd)}" if len(rnd) else "",
                         "anees_goal_met_random_prior": bool(len(rnd) and rnd.all())})
    return pd.DataFrame(rows)


def _component_summary(comps: pd.DataFrame) -> pd.DataFrame:
    """Mean square of each line-of-sight component's normalised error per (encounter, source), all bins."""
    if comps is None or comps.empty:
        return pd.DataFrame()
    ms = [c for c in comps.columns if c.startswith("ms_")]
    rows = []
    for (enc, src), g in comps.groupby(["encounter", "source"], sort=False):
        ww = g.steps.to_numpy(float)
        rows.append({"encounter": enc, "role": g.role.iloc[0], "source": src,
                     **{c[3:]: float(np.average(g[c], weights=ww)) for c in ms}})
    return pd.DataFrame(rows)


def _auto_noise_paragraph(opts, auto_tab) -> str:
    """The report's sentence on the automatic sources' noise inflation (and its tuning table, when chosen)."""
    if opts.auto_noise != "chain":
        return "Automatic sources: the rounded ground-truth tips' noise model (`--auto-noise tips`)."
    per = ", ".join(f"{c} x {k:g}" for c, k in opts.auto_noise_scale_by_camera)
    head = (f"Automatic sources: the chain's measured noise (per camera, `evaluation/detection/chain_noise*.json`) "
            f"with every sigma x {opts.auto_noise_scale:g}" + (f" ({per})" if per else ""))
    if auto_tab is None or not len(auto_tab):
        return head + " (fixed; `--auto-noise-scales` chooses it on the tune encounters)."
    tab = (auto_tab.groupby(["camera", "auto_noise_scale"])
           .agg(score_mean_abs_log_anees_over_6=("score_mean_abs_log_anees_over_6", "first"),
                tracked=("anees", lambda a: int(np.isfinite(a).sum())),
                median_anees=("anees", "median"), median_abs_range_err_pct=("median_abs_range_err_pct", "median"),
                chosen=("chosen", "first")).reset_index())
    m = auto_tab["method"].iloc[0]
    return (head + f", chosen per camera on its tune encounters' `auto_det:{m}` ANEES (closest to 6 in the mean "
            "of |log(ANEES / 6)|; per encounter in `tuning_auto_noise_scale.csv`):\n\n" + _md_table(tab))


def write_report(out: Path, enc, bins, conf, goals, wing, tuning, notes, opts, suite_name, cmd,
                 noise_tuned=False, comps=None, auto_tab=None) -> Path:
    lines = [f"# Tracking and collision risk on the encounter suite `{suite_name}` (issue 14)", "",
             f"Written by `{cmd}`. Every number below comes from the CSV files beside this report.", "",
             "## What the booklet says, and what we measure", "",
             "| booklet / literature | ours |", "| --- | --- |",
             (f"| {BOOKLET['ekf']} | constant-velocity EKF on centroid + span (SPEC §7.3), alpha with its own sigma, "
              "damped iterated update; consistency and alerts below |"),
             (f"| {BOOKLET['1.2']} | alpha's sigma propagated from the tips' pixel noise and the intruder's roll "
              "jitter (`evaluation.tracking.alpha_noise`): it grows as 1/tan(elevation) and with range; the filter "
              "gates alpha by NIS and the wing model falls back to the plain one while the heading is unknown |"),
             (f"| {BOOKLET['alpha_in_ekf']} | 'wing' size model: alpha updates the heading (and the initial velocity "
              "prior) with its own sigma; see the wing-vs-plain table |"),
             (f"| {BOOKLET['faa']} | an NMAC counts as alerted only if the first alert came >= "
              f"{opts.alert_lead_s} s before CPA |"),
             f"| {BOOKLET['qut']} | median warning time per source in the confusion table |", "",
             "## Goals (ground-truth tips rounded to pixels, the scenario's 1 deg attitude jitter)", "",
             _md_table(goals), "",
             "## Alert confusion table (thresholds chosen on the tune encounters, reported on both)", "",
             _md_table(conf), "",
             "Chosen alert rules per source (tuning grid in `tuning.csv`):", "",
             _md_table(tuning[tuning.chosen][["source", "alert_probability", "alert_persistence_s", "score",
                                              "median_lead_s"]]) if len(tuning) else "(no tune encounters)\n", "",
             ("Filter settings as given (no tune encounter was selected to choose on): " if noise_tuned == "given" else
              "Filter settings chosen on the tune encounters: ") + "measurement-noise scale (the rounding sigmas' factor) "
             f"{opts.noise_scale:g}, wingspan model '{opts.wingspan_model}', size noise model "
             f"'{opts.size_noise_model}', "
             + (f"process noise {opts.accel_psd_floor:g} m^2/s^3 for every encounter (fixed: the scenario's own "
                "intruder noise not read)" if opts.process_noise == "fixed" else
                f"process noise an IMM of a quiet model, {opts.accel_psd_floor:g} m^2/s^3, and a manoeuvring one, "
                f"{opts.accel_psd_manoeuvre:g} m^2/s^3 (the scenario's own intruder noise not read)"
                if opts.process_noise == "imm" else
                f"process-noise floor {opts.accel_psd_floor:g} m^2/s^3 under the scenario's own intruder noise")
             + ("." if noise_tuned == "given"
                else " (candidates and their ANEES in `tuning_noise_scale.csv`)." if noise_tuned else
                " (fixed; rerun with `--noise-scales` / `--wingspan-models` / `--size-noise-models` / "
                "`--accel-psd-floor` to choose them)."), "",
             _auto_noise_paragraph(opts, auto_tab), "",
             ("ANEES is over the 6 position and velocity states (the marginal covariance, which carries the "
              "wingspan's share of the range uncertainty), against the two-sided 95 % chi-square band of 6 x runs "
              "dof per step, averaged over steps. `anees` runs every seed from the deployed prior (wingspan "
              f"{opts.wingspan_m:g} m, intruder velocity 0 +- {opts.intruder_speed_sigma_mps:g} m/s per axis), whose "
              "mean errors are the same in every run of an encounter; `anees_random_prior` is the textbook Monte "
              "Carlo test (Bar-Shalom et al. 2001, sec. 5.4), each run's prior drawn around the truth."), "",
             "## Wing size model against the plain one", "",
             _md_table(wing) if len(wing) else "(no wing runs)\n", "",
             "## Per encounter", "",
             _md_table(enc, ["encounter", "role", "source", "runs", "nmac_truth", "true_miss_horizontal_m",
                             "true_miss_vertical_m", "ttc_first_frame_s", "ttc_last_frame_s", "span_px_range",
                             "median_abs_range_err_pct", "median_abs_range_err_pct_span_ge8",
                             "median_abs_ttc_err_s_last20s", "median_abs_miss_err_m_last20s", "anees", "anees_lo95",
                             "anees_hi95"] + (["anees_random_prior"] if "anees_random_prior" in enc else [])
                            + ["n_true_alert", "n_late_alert", "n_missed_alert", "n_false_alert",
                             "median_ttc_at_first_alert_s", "status"]), "",
             "## Consistency by state component", "",
             ("Mean square of each error over its own predicted sigma in the true line-of-sight frame (1 = honest; "
              "per range bin, with the means that show a bias, in `consistency_components.csv`):"), "",
             _md_table(_component_summary(comps)) if comps is not None and len(comps) else "(none)\n", "",
             "Per range bin: `range_bins.csv`; per step: `steps.csv.gz`; per run: `runs.csv`.", "",
             "![error vs range](fig_error_vs_range.png)", "", "![ANEES](fig_anees.png)", ""]
    if notes:
        lines += ["## Sources that could not run", ""] + [f"- {n}" for n in sorted(set(notes))] + [""]
    lines += ["## Options", "", "```json", json.dumps(opts.to_dict(), indent=1, default=str), "```", ""]
    f = out / "tracking.md"
    from vsaa.dataset import atomic_write_text
    atomic_write_text(f, "\n".join(lines))
    return f


def _evaluate_task(task):
    """One encounter (a picklable unit for :func:`vsaa.fanout.run_tasks`): ``(entry, opts, dataset_dir,
    detections)`` -> ``evaluate_encounter``'s (steps, runs, notes)."""
    entry, o, ds_dir, det = task
    return evaluate_encounter(entry, o, dataset_dir=ds_dir, detections=det)


def _consistency_rows(tasks, results) -> list[dict]:
    rows = []
    for (e, o, _, _), (st, ru, _) in zip(tasks, results):
        for r in encounter_table(st, ru, o).itertuples():
            rows.append({"noise_scale": float(o.noise_scale), "wingspan_model": o.wingspan_model,
                         "size_noise_model": o.size_noise_model, "accel_psd_floor": float(o.accel_psd_floor),
                         "process_noise": o.process_noise, "prior_draw": o.prior_draw, "encounter": e.name,
                         "role": e.role, "source": r.source,
                         "anees": r.anees, "anees_lo95": r.anees_lo95, "anees_hi95": r.anees_hi95,
                         "anees_inside95": r.anees_inside95, "anis": r.anis})
    return rows


def _positive_candidates(values, name: str, what: str) -> list[float]:
    """Candidate values as floats; ``ValueError`` naming ``name`` unless there is one or more and every one is a
    finite number > 0 (``what`` says what they are in the message)."""
    vals = list(values)
    if not vals:
        raise ValueError(f"{name}: no candidate given; expected one or more finite numbers > 0 ({what})")
    out = []
    for v in vals:
        try:
            f = float(v) if not isinstance(v, bool) else float("nan")
        except (TypeError, ValueError):
            f = float("nan")
        if not (np.isfinite(f) and f > 0):
            raise ValueError(f"{name}: {v!r} is not allowed; expected finite numbers > 0 ({what})")
        out.append(f)
    return out


def check_accel_psd_floors(floors, name: str = "accel_psd_floors") -> list[float]:
    """Candidate process-noise floors (m^2/s^3) as floats; ``ValueError`` naming ``name`` unless every one is a
    finite number > 0 (a zero floor leaves a noise-free intruder without process noise, which the filter
    rejects)."""
    return _positive_candidates(floors, name, "m^2/s^3, the filter's white-acceleration PSD floor")


def _anees_score(anees) -> np.ndarray:
    """Per value, how far an ANEES is from the 6 of a consistent 6-state filter: ``|log(ANEES / 6)|`` (the
    candidates' score, averaged over encounters)."""
    return np.abs(np.log(np.asarray(anees, dtype=np.float64) / 6.0))


def tune_noise_scale(entries, opts: EncounterEvalOptions, scales, fanout=None, *, wingspan_models=None,
                     size_noise_models=None, accel_psd_floors=None, prior_draw: str | None = None) -> pd.DataFrame:
    """ANEES of the ground-truth tips sources on the tune encounters for each candidate filter setting.

    Parameters
    ----------
    entries : list of SuiteEntry
        Only the ``role == "tune"`` ones are run.
    opts : EncounterEvalOptions
    scales : sequence of float
        Candidate ``noise_scale`` values.
    fanout : vsaa.fanout.FanoutOptions or None
    wingspan_models : sequence of str or None
        Candidate ``wingspan_model`` values (None: ``opts.wingspan_model`` only).
    size_noise_models : sequence of str or None
        Candidate ``size_noise_model`` values (None: ``opts.size_noise_model`` only).
    accel_psd_floors : sequence of float or None
        Candidate ``accel_psd_floor`` values (m^2/s^3, each finite and > 0; None: ``opts.accel_psd_floor``
        only): the floor of the filter's white-acceleration PSD under the scenario's own intruder noise.
    prior_draw : {'fixed', 'random'} or None
        The consistency test the candidates are scored by (None: ``opts.prior_draw``); the benchmark uses
        'random', the textbook Monte Carlo test (see ``EncounterEvalOptions.prior_draw``).

    Returns
    -------
    DataFrame
        One row per (candidate, encounter, source) with ``score_mean_abs_log_anees_over_6`` (per candidate)
        and ``chosen``: the candidate whose ANEES is closest to the 6 of a consistent filter in the mean of
        ``|log(ANEES / 6)|`` over the tune encounters and the two ground-truth EKF sources.
    """
    from vsaa.fanout import FanoutOptions, run_tasks

    tune = [e for e in entries if e.role == "tune"]
    models = list(wingspan_models or [opts.wingspan_model])
    size_models = list(size_noise_models or [opts.size_noise_model])
    floors = (check_accel_psd_floors(accel_psd_floors) if accel_psd_floors is not None
              else [float(opts.accel_psd_floor)])
    draw = prior_draw or opts.prior_draw
    srcs = tuple(s for s in ("gt_tips", "gt_tips_wing") if s in opts.sources) or ("gt_tips",)
    # ANEES only: a few risk samples (p(NMAC) is not scored here)
    tasks = [(e, replace(opts, noise_scale=float(sc), wingspan_model=m, size_noise_model=sm, accel_psd_floor=fl,
                         prior_draw=draw, sources=srcs, risk_samples=10), None, None)
             for sc in scales for m in models for sm in size_models for fl in floors for e in tune]
    results = run_tasks(_evaluate_task, tasks, fanout or FanoutOptions(progress=False), desc="filter settings",
                        unit="encounter")
    df = pd.DataFrame(_consistency_rows(tasks, results))
    if len(df):
        key = ["noise_scale", "wingspan_model", "size_noise_model", "accel_psd_floor"]
        score = df.assign(d=_anees_score(df.anees)).groupby(key)["d"].mean()
        df["score_mean_abs_log_anees_over_6"] = [score[k] for k in zip(*(df[c] for c in key))]
        best = score.idxmin()
        df["chosen"] = np.all([df[c] == b for c, b in zip(key, best)], axis=0)
    return df


def _bench_inputs(bench_dir, entry):
    """``(dataset_dir, {method: detections CSV} or None)`` of one encounter in a ``vsaa benchmark`` folder."""
    if bench_dir is None:
        return None, None
    b = Path(bench_dir)
    det = {p.parent.name: p for p in sorted((b / "detections").glob(f"*/{entry.name}.csv"))} or None
    return b / "datasets" / entry.name, det


def tune_auto_noise_scale(entries, opts: EncounterEvalOptions, scales, bench_dir, fanout=None, *,
                          method: str = "sense") -> pd.DataFrame:
    """ANEES of the detection-fed source ``auto_det:<method>`` on the tune encounters for each candidate
    ``auto_noise_scale`` (the inflation of the chain's measured noise, ``ChainNoise.scaled``).

    Parameters
    ----------
    entries : list of SuiteEntry
        Only the ``role == "tune"`` ones with ``method``'s detections in ``bench_dir`` are run.
    opts : EncounterEvalOptions
        The filter (its other settings already chosen); ``auto_noise`` must be 'chain'.
    scales : sequence of float
        Candidates, each finite and > 0.
    bench_dir : path
        A ``vsaa benchmark`` output folder (``datasets/<name>``, ``detections/<method>/<name>.csv``).
    fanout : vsaa.fanout.FanoutOptions or None
    method : str
        The detector whose chain is scored (default 'sense', the one the chain noise is calibrated on).

    Returns
    -------
    DataFrame
        One row per (candidate, encounter) with ``camera`` (the scenario's preset), ``auto_noise_scale``,
        ``anees`` (one run: the images are fixed) and its band, ``score_mean_abs_log_anees_over_6`` (per camera
        and candidate, over that camera's tune encounters the chain tracks) and ``chosen`` (per camera, the
        lowest score): each camera is chosen on its own, since the window's errors last longer at one
        resolution than at another.

    Raises
    ------
    ValueError
        A candidate is not a finite number > 0; ``bench_dir`` is None, or no tune encounter has ``method``'s
        detections there, or none is tracked; ``opts.auto_noise`` is not 'chain'.
    """
    from vsaa.fanout import FanoutOptions, run_tasks

    vals = _positive_candidates(scales, "auto_noise_scales", "factors on the chain noise's sigmas")
    if opts.auto_noise != "chain":
        raise ValueError(f"auto_noise_scales: they scale the chain's measured noise; auto_noise is "
                         f"{opts.auto_noise!r}, expected 'chain'")
    if bench_dir is None:
        raise ValueError("auto_noise_scales: need --bench-dir (a `vsaa benchmark` folder with the tune encounters' "
                         "detections)")
    inputs = []
    for e in entries:
        if e.role != "tune":
            continue
        ds_dir, det = _bench_inputs(bench_dir, e)
        if det and method in det:
            inputs.append((e, ds_dir, {method: det[method]}))
    if not inputs:
        raise ValueError(f"auto_noise_scales: no tune encounter has {method} detections in {bench_dir}")
    tasks = [(e, replace(opts, auto_noise_scale=sc, auto_noise_scale_by_camera=(), sources=("auto_det",), runs=1,
                         risk_samples=10), d, det)
             for sc in vals for e, d, det in inputs]
    results = run_tasks(_evaluate_task, tasks, fanout or FanoutOptions(progress=False), desc="auto noise scales",
                        unit="encounter")
    rows = []
    for (e, o, _, _), (st, ru, _) in zip(tasks, results):
        for r in encounter_table(st, ru, o).itertuples():
            rows.append({"camera": e.scenario.camera.preset, "auto_noise_scale": o.auto_noise_scale,
                         "method": method, "encounter": e.name,
                         "role": e.role, "source": r.source, "anees": r.anees, "anees_lo95": r.anees_lo95,
                         "anees_hi95": r.anees_hi95, "anees_inside95": r.anees_inside95,
                         "median_abs_range_err_pct": r.median_abs_range_err_pct})
    df = pd.DataFrame(rows)
    ok = df[np.isfinite(df["anees"].to_numpy(float))] if len(df) else df
    if not len(ok):
        raise ValueError(f"auto_noise_scales: no tune encounter's {method} chain is tracked (too few measured "
                         "frames); nothing to choose on")
    score = ok.assign(d=_anees_score(ok.anees)).groupby(["camera", "auto_noise_scale"])["d"].mean()
    df["score_mean_abs_log_anees_over_6"] = [score.get((c, k), np.nan)
                                             for c, k in zip(df["camera"], df["auto_noise_scale"])]
    best = {c: g.idxmin()[1] for c, g in score.groupby(level="camera")}
    df["chosen"] = [best.get(c) == k for c, k in zip(df["camera"], df["auto_noise_scale"])]
    return df


def auto_noise_choice(opts: EncounterEvalOptions, tab: pd.DataFrame) -> EncounterEvalOptions:
    """``opts`` with :func:`tune_auto_noise_scale`'s choice per camera in ``auto_noise_scale_by_camera`` (the
    cameras it did not measure keep their entries; the fallback ``auto_noise_scale`` stays)."""
    chosen = {str(r.camera): float(r.auto_noise_scale) for r in tab[tab.chosen].itertuples()}
    pairs = {**dict(opts.auto_noise_scale_by_camera), **chosen}
    return replace(opts, auto_noise_scale_by_camera=tuple(sorted(pairs.items())))


def random_prior_consistency(entries, opts: EncounterEvalOptions, fanout=None, reuse=None) -> pd.DataFrame:
    """ANEES of the ground-truth tips sources with each run's prior drawn around the truth (``prior_draw =
    'random'``, the textbook Monte Carlo consistency test) for every encounter, at ``opts``' filter settings.

    ``reuse``: rows of :func:`tune_noise_scale` already run with these settings and that draw (the tune
    encounters), not run again. Returns one row per (encounter, source); see :func:`tune_noise_scale`.
    """
    from vsaa.fanout import FanoutOptions, run_tasks

    srcs = tuple(s for s in ("gt_tips", "gt_tips_wing") if s in opts.sources)
    if not srcs:
        return pd.DataFrame()
    old = pd.DataFrame() if reuse is None or not len(reuse) else reuse[
        (reuse.noise_scale == opts.noise_scale) & (reuse.wingspan_model == opts.wingspan_model)
        & (reuse.size_noise_model == opts.size_noise_model) & (reuse.prior_draw == "random") & reuse.source.isin(srcs)
        & (reuse.get("accel_psd_floor", opts.accel_psd_floor) == opts.accel_psd_floor)]
    done = set(old.encounter) if len(old) else set()
    tasks = [(e, replace(opts, prior_draw="random", sources=srcs, risk_samples=10), None, None)
             for e in entries if e.name not in done]
    results = run_tasks(_evaluate_task, tasks, fanout or FanoutOptions(progress=False), desc="random-prior ANEES",
                        unit="encounter") if tasks else []
    new = pd.DataFrame(_consistency_rows(tasks, results))
    keep = ["noise_scale", "wingspan_model", "size_noise_model", "accel_psd_floor", "process_noise", "prior_draw", "encounter", "role", "source", "anees", "anees_lo95",
            "anees_hi95", "anees_inside95", "anis"]
    parts = [d[keep] for d in (old, new) if len(d)]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def run_track_benchmark(suite, out, opts: EncounterEvalOptions | None = None, *, bench_dir=None,
                        only=None, noise_scales=None, command: str = "vsaa track-benchmark",
                        fanout=None, wingspan_models=None, size_noise_models=None, accel_psd_floors=None,
                        random_prior: bool = True, auto_noise_scales=None,
                        auto_noise_method: str = "sense") -> tuple[list[Path], pd.DataFrame]:
    """Evaluate every encounter of ``suite`` and write the report into ``out``.

    Parameters
    ----------
    suite : path
        Suite TOML file or folder holding ``suite.toml``.
    out : path
    opts : EncounterEvalOptions
    bench_dir : path or None
        A ``vsaa benchmark`` output folder: its ``datasets/<name>`` (frames, for ``auto_tips``) and
        ``detections/<method>/<name>.csv`` (``auto_det``) are used where present.
    only : list of str or None
        Evaluate only these encounter names.
    noise_scales : list of float or None
        Candidate ``noise_scale`` values, chosen on the tune encounters (:func:`tune_noise_scale`);
        None keeps ``opts.noise_scale``.
    fanout : vsaa.fanout.FanoutOptions or None
        Spread the encounters over local processes or a Dask cluster (default: serial).
    wingspan_models : list of str or None
        Candidate ``wingspan_model`` values ('consider', 'state'), chosen with the noise scale on the tune
        encounters; None keeps ``opts.wingspan_model``.
    size_noise_models : list of str or None
        Candidate ``size_noise_model`` values ('relative', 'attitude'), chosen likewise.
    accel_psd_floors : list of float or None
        Candidate ``accel_psd_floor`` values (m^2/s^3, finite and > 0), chosen likewise; None keeps
        ``opts.accel_psd_floor``.
    random_prior : bool
        Also run the textbook Monte Carlo consistency test (each run's prior drawn around the truth,
        :func:`random_prior_consistency`; default True): its ANEES is reported beside the deployed prior's
        (``anees_random_prior`` in ``encounters.csv``), and the filter settings are chosen by it.
    auto_noise_scales : list of float or None
        Candidate ``auto_noise_scale`` values (the automatic chain's noise inflation), chosen after the
        settings above, per camera, on its tune encounters' ``auto_det:<auto_noise_method>`` ANEES
        (:func:`tune_auto_noise_scale`, :func:`auto_noise_choice`: into ``auto_noise_scale_by_camera``; needs
        ``bench_dir``; ``tuning_auto_noise_scale.csv``). None keeps ``opts``' values; one value with no tune
        encounter selected is that setting for every camera.
    auto_noise_method : str
        The detector whose chain chooses the scale (default 'sense').

    Returns
    -------
    files, confusion table

    Raises
    ------
    ValueError
        ``bench_dir`` is not a folder, or holds neither ``datasets/`` nor ``detections/`` (checked before
        ``out`` is made); a bad suite, ``only`` name or candidate list.
    """
    from vsaa.dataset import atomic_write_text

    opts = opts or EncounterEvalOptions()
    if bench_dir is not None:
        b = Path(bench_dir)
        if not b.is_dir():
            raise ValueError(f"bench_dir (--bench-dir): {str(bench_dir)!r} is not a folder; expected a `vsaa benchmark` "
                             "output folder (datasets/<name>/frames, detections/<method>/<name>.csv)")
        if not (b / "datasets").is_dir() and not (b / "detections").is_dir():
            raise ValueError(f"bench_dir (--bench-dir): {str(bench_dir)!r} holds neither datasets/ nor detections/; "
                             "expected a `vsaa benchmark` output folder")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    suite_name, entries = load_suite(suite)
    if only:
        unknown = sorted(set(only) - {e.name for e in entries})
        if unknown:
            raise ValueError(f"--only: {unknown} are not encounters of the suite; known: {[e.name for e in entries]}")
        entries = [e for e in entries if e.name in only]
    if accel_psd_floors is not None:
        accel_psd_floors = check_accel_psd_floors(accel_psd_floors, "accel_psd_floors (--accel-psd-floor)")
    candidates = {"noise_scale": ("--noise-scales", noise_scales), "wingspan_model": ("--wingspan-models", wingspan_models),
                  "size_noise_model": ("--size-noise-models", size_noise_models),
                  "accel_psd_floor": ("--accel-psd-floor", accel_psd_floors)}
    offered = any(v for _, v in candidates.values())
    fixed_by_hand = False
    if offered and not any(e.role == "tune" for e in entries):
        # nothing to choose on: one candidate each is the setting itself; several cannot be chosen between
        several = [flag for flag, v in candidates.values() if v and len(set(v)) > 1]
        if several:
            raise ValueError(f"{', '.join(several)}: several candidates, but no tune encounter to choose on (the "
                             "encounters selected are judge ones only); give one value each, or include a tune "
                             "encounter")
        opts = replace(opts, **{k: (float(v[0]) if k in ("noise_scale", "accel_psd_floor") else str(v[0]))
                                for k, (_, v) in candidates.items() if v})
        fixed_by_hand = True
    noise_tab = pd.DataFrame()
    if offered and not fixed_by_hand:
        noise_tab = tune_noise_scale(entries, opts, noise_scales or [opts.noise_scale], fanout,
                                     wingspan_models=wingspan_models, size_noise_models=size_noise_models,
                                     accel_psd_floors=accel_psd_floors,
                                     prior_draw="random" if random_prior else opts.prior_draw)
        if len(noise_tab):
            pick = noise_tab[noise_tab.chosen].iloc[0]
            opts = replace(opts, noise_scale=float(pick.noise_scale), wingspan_model=str(pick.wingspan_model),
                           size_noise_model=str(pick.size_noise_model), accel_psd_floor=float(pick.accel_psd_floor))
        atomic_write_text(out / "tuning_noise_scale.csv", noise_tab.to_csv(index=False))
    auto_tab = pd.DataFrame()
    auto_tuned = False
    if auto_noise_scales:
        if not any(e.role == "tune" for e in entries):
            if len(set(auto_noise_scales)) > 1:
                raise ValueError("--auto-noise-scales: several candidates, but no tune encounter to choose on; give "
                                 "one value, or include a tune encounter")
            # a value given by hand is that setting for every camera
            opts = replace(opts, auto_noise_scale=float(auto_noise_scales[0]), auto_noise_scale_by_camera=())
        else:
            auto_tab = tune_auto_noise_scale(entries, opts, auto_noise_scales, bench_dir, fanout,
                                             method=auto_noise_method)
            opts = auto_noise_choice(opts, auto_tab)
            atomic_write_text(out / "tuning_auto_noise_scale.csv", auto_tab.to_csv(index=False))
            auto_tuned = True
    from vsaa.fanout import FanoutOptions, run_tasks

    all_steps, all_runs, notes = [], [], []
    tasks = []
    for e in entries:
        ds_dir, det = _bench_inputs(bench_dir, e)
        tasks.append((e, opts, ds_dir, det))
    results = run_tasks(_evaluate_task, tasks, fanout or FanoutOptions(progress=False), desc="track-benchmark",
                        unit="encounter")
    for (e, _, _, _), (st, ru, nt) in zip(tasks, results):
        all_steps.append(st)
        all_runs.append(ru)
        notes += [f"{e.name}: {n}" for n in nt]
    steps = pd.concat(all_steps, ignore_index=True)
    runs = pd.concat(all_runs, ignore_index=True)
    tuning = tune_thresholds(steps, runs, opts.alert_lead_s)
    chosen = {}
    if len(tuning):
        for r in tuning[tuning.chosen].itertuples():
            chosen[r.source] = (float(r.alert_probability), float(r.alert_persistence_s))
    # sources without tune encounters (rendered data for judge scenarios only) take the gt_tips rule
    parts = []
    for src, g in runs.groupby("source", sort=False):
        p, ps = chosen.get(src, chosen.get("gt_tips", (opts.alert_probability, opts.alert_persistence_s)))
        parts.append(apply_thresholds(steps[steps.source == src], g, p, ps, opts.alert_lead_s)
                     .assign(alert_probability=p, alert_persistence_s=ps))
    runs = pd.concat(parts).sort_index()
    enc = encounter_table(steps, runs, opts)
    rand = pd.DataFrame()
    if random_prior and opts.prior_draw == "fixed":
        rand = random_prior_consistency(entries, opts, fanout, reuse=noise_tab)
    if len(rand):
        enc = enc.merge(rand[["encounter", "source", "anees", "anees_inside95", "anees_lo95", "anees_hi95"]].rename(
            columns={"anees": "anees_random_prior", "anees_inside95": "anees_random_prior_inside95",
                     "anees_lo95": "anees_random_prior_lo95", "anees_hi95": "anees_random_prior_hi95"}),
            on=["encounter", "source"], how="left")
    bins = range_bin_table(steps)
    conf = confusion_table(runs)
    conf_all = confusion_table(runs.assign(role="all"))
    conf = pd.concat([conf, conf_all], ignore_index=True).sort_values(["source", "role"], kind="stable")
    wing = wing_vs_plain(steps)
    goals = _goals(enc, steps, conf, runs)
    files = []
    comps = component_table(steps)
    for name, df in (("encounters.csv", enc), ("range_bins.csv", bins), ("confusion.csv", conf),
                     ("consistency_components.csv", comps),
                     ("runs.csv", runs), ("tuning.csv", tuning), ("wing_vs_plain.csv", wing), ("goals.csv", goals)):
        atomic_write_text(out / name, df.to_csv(index=False))
        files.append(out / name)
    steps.to_csv(out / "steps.csv.gz", index=False, compression="gzip")
    files.append(out / "steps.csv.gz")
    files += _plots(steps, enc, out)
    meta = {"command": command, "suite": str(suite), "suite_name": suite_name,
            "encounters": [{"name": e.name, "role": e.role, "tags": list(e.tags), "file": str(e.path)} for e in entries],
            "options": opts.to_dict(), "chosen_alert_rules": chosen, "notes": notes,
            "nmac_volume": {"horizontal_m": 152.4, "vertical_m": 30.48}}
    atomic_write_text(out / "tracking.json", json.dumps(meta, indent=2, default=str))
    files.append(out / "tracking.json")
    files.append(write_report(out, enc, bins, conf, goals, wing, tuning, notes, opts, suite_name, command,
                              noise_tuned="given" if fixed_by_hand else bool(len(noise_tab)), comps=comps,
                              auto_tab=auto_tab if auto_tuned else None))
    return files, conf


def quick_options(**kw) -> EncounterEvalOptions:
    """Few runs and samples (the tests)."""
    return replace(EncounterEvalOptions(runs=2, risk_samples=100), **kw)
