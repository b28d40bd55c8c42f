"""``vsaa benchmark SUITE --out DIR``: render what is missing, detect, score, plot (issue 13, item 4).

Steps, each resumable (finished files are kept and reused):

1. **render** every scenario of the suite whose dataset ``DIR/datasets/<name>`` is not complete (one
   ``vsaa render`` process per scenario, fanned out with :mod:`vsaa.fanout`; the scenario with the suite's
   render overrides is written to ``DIR/scenarios/<name>.toml``); a finished dataset is reused only if it is of
   the suite's scenario and of today's render code, or one of its frames rendered again today is the same
   (``BenchmarkOptions.render_code``, ``DIR/render_code_checks.json``; docs/dataset_identity.md);
2. **detect** with every method on every dataset (``DIR/detections/<method>/<name>.csv``; redone only
   when the method's options, the attitude source, the dataset or the detection code
   (:func:`.io.code_version`) changed);
3. **score** (:mod:`.metrics`): per method, the detector's own operating point (``declared``) and a
   threshold *tuned on the tune scenarios only*: the lowest score threshold whose false positives per
   frame on the tune frames (flyovers and encounters) stay within ``target_fppi``; the judge scenarios
   are scored at that threshold and reported beside the tune figures;
4. **chain** (:mod:`.chain`): detection -> wingtips -> alpha -> EKF at the tuned threshold, beside the
   ground-truth-tips chain, on every encounter;
5. **evaluations**: the suite's ``[[evaluation]]`` entries (issue 14's encounter-level tracking);
6. tables (``table.csv``/``table.md``, ``pd_by_span.csv``, ``pd_by_range.csv``, ``encounters.csv``,
   ``false_alarms.csv``, ``chain.csv``) and plots (``pd_vs_range.png``, ``pd_vs_span.png``,
   ``soc.png``: detection range against false alarms per hour, the system operating characteristic).
"""

from __future__ import annotations

import dataclasses
import importlib
import itertools
import json
import logging
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .metrics import (
    RANGE_BINS,
    SCR_BINS,
    SPAN_BINS,
    MetricOptions,
    classify_candidates,
    encounter_summary,
    false_alarm_summary,
    largest_score_over_threshold,
    match_frames,
    pd_by_scr_table,
    pd_table,
    truth_table,
)
from .suite import Suite, load_suite

log = logging.getLogger("vsaa.benchmark")

__all__ = ["BenchmarkOptions", "run_benchmark"]

DEFAULT_METHODS = ("baseline", "sztaki", "cmo_hmm")


@dataclass(frozen=True, kw_only=True)
class BenchmarkOptions:
    """Options of :func:`run_benchmark`.

    Parameters
    ----------
    methods : tuple of str
    attitude : {'groundtruth', 'estimated', 'none'}
    target_fppi : float
        False positives per frame allowed on the tune frames when choosing the tuned threshold.
    render : bool
        Render missing datasets (False: a missing dataset is an error, unless ``skip_missing``).
    skip_missing : bool
        With ``render=False``: leave out scenarios whose dataset is not rendered (listed in
        ``benchmark.json`` as ``not_measured``) instead of failing.
    chain : bool
    plots : bool
    metrics : MetricOptions
    method_options : dict
        Method -> dict of options-dataclass fields.
    render_code : {'check', 'any'}
        A rendered dataset that records other render code than today's (``metadata.json`` ``render_code``,
        or for older datasets the digest of the git commit they record): 'check' (default) re-renders one of
        its frames and scores it only where the pixels are the same (byte for byte on its CPU family, else
        within a re-render's spread; the result is kept in ``DIR/render_code_checks.json``), and refuses it
        where they are not, or where rendering is off; 'any' scores it unchecked, listed as such in
        ``benchmark.json`` and ``table.md``.
    thresholds_from : str or Path or None
        Another benchmark's ``benchmark.json`` (or its folder): the suite, which must have no tune scenario
        (held out whole, e.g. datasets/suite-fa), is scored at the thresholds tuned there, on that suite's tune
        scenarios, beside each detector's declared point. That benchmark must have tuned every method asked for,
        with the same attitude source, metric options and method options (else its thresholds are on another
        scale); checked before anything is rendered.
    """

    methods: tuple = DEFAULT_METHODS
    attitude: str = "groundtruth"
    target_fppi: float = 1e-4
    render: bool = True
    skip_missing: bool = False
    chain: bool = True
    plots: bool = True
    metrics: MetricOptions = field(default_factory=MetricOptions)
    method_options: dict = field(default_factory=dict)
    render_code: str = "check"
    thresholds_from: str | Path | None = None

    def __post_init__(self):
        from .registry import METHODS
        if self.render_code not in ("check", "any"):
            raise ValueError(f"render_code: {self.render_code!r} is not allowed; expected 'check' or 'any'")
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise ValueError(f"methods: {bad or list(self.methods)} not allowed; expected some of {sorted(METHODS)}")
        if not self.target_fppi >= 0:
            raise ValueError(f"target_fppi: {self.target_fppi!r}; expected >= 0")


# -- tasks (module level: picklable for Dask) --------------------------------------------------------
def _dataset_complete(folder: Path) -> bool:
    return (folder / "metadata.json").is_file() and (folder / "groundtruth.csv").is_file()


def _stale_reason(folder: Path, resolved: dict) -> str:
    """"" when the rendered dataset in ``folder`` is of the suite's resolved scenario, else why not.

    A suite file edited after its datasets were rendered (another sample count, a two-pass region, a moved
    flight path) must not be scored from the old frames as if they were the new scenario's."""
    from vsaa.identity import scenario_difference

    try:
        meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return f"its metadata.json is unreadable ({type(exc).__name__})"
    if not isinstance(meta, dict) or not isinstance(meta.get("scenario"), dict):
        return "its metadata.json records no resolved scenario"
    return scenario_difference(meta["scenario"], resolved)


RENDER_CODE_CHECKS = "render_code_checks.json"


def _provenance_record(meta: dict, by_commit: dict) -> dict:
    """What a dataset's metadata says about the code and machine that rendered it."""
    from vsaa.codehash import recorded_render_code

    code, how = recorded_render_code(meta, by_commit)
    return {"render_code": code, "known_by": how, "dataset_id": meta.get("dataset_id"),
            "git_commit": meta.get("git_commit"), "cpu": (meta.get("versions") or {}).get("cpu")}


def probe_task(task: tuple) -> dict:
    """Re-render one frame of a finished dataset with today's code and compare (``render.reproduce``)."""
    import shutil
    import tempfile

    from render.reproduce import verify_by_rerender

    name, toml_path, ds_dir = task
    scratch = Path(tempfile.mkdtemp(prefix=f"vsaa_probe_{name}_"))
    try:
        cmp, frame = verify_by_rerender(toml_path, ds_dir, scratch / "ds")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    worst = cmp.worst_frame
    return {"name": name, "ok": bool(cmp.ok), "reason": cmp.reason, "mode": cmp.mode, "frame": frame,
            "mean_abs_levels": None if worst is None else float(worst.mean_abs_levels)}


def _check_render_code(items, suite, out: Path, opts, fan, stale: list) -> dict:
    """Provenance of every finished dataset: its render code against today's; re-renders a frame where they
    differ (``opts.render_code == 'check'`` and rendering on); appends to ``stale`` what cannot be scored."""
    import tomli_w

    from vsaa.codehash import render_code_version
    from vsaa.commands import _drop_none
    from vsaa.dataset import atomic_write_text

    now = render_code_version()
    checks_path = out / RENDER_CODE_CHECKS
    try:
        checks = json.loads(checks_path.read_text(encoding="utf-8")) if checks_path.is_file() else {}
    except (OSError, ValueError):
        checks = {}
    checks = checks if isinstance(checks, dict) else {}
    by_commit, prov, probes = {}, {}, []
    for it in items:
        ds_dir = out / "datasets" / it.name
        try:
            meta = json.loads((ds_dir / "metadata.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue   # not rendered yet, or unreadable (the scenario check reports it)
        rec = _provenance_record(meta, by_commit)
        code, how = rec["render_code"], rec["known_by"]
        if code == now:
            prov[it.name] = {**rec, "status": "current"}
            continue
        done = checks.get(it.name)
        if (isinstance(done, dict) and done.get("render_code_now") == now and done.get("ok")
                and done.get("dataset_id") == meta.get("dataset_id")):
            prov[it.name] = {**rec, "status": "verified", "check": done}
        elif opts.render_code == "any":
            prov[it.name] = {**rec, "status": "unchecked"}
        elif not opts.render:
            stale.append(f"{ds_dir} (rendered by other render code: {code or 'not recorded'} ({how}), today's "
                         f"{now}; rendering is off, so no frame can be re-rendered to check it: allow rendering, "
                         "or pass --any-render-code to score it unchecked)")
        else:
            toml_path = out / "scenarios" / f"{it.name}.toml"
            atomic_write_text(toml_path, tomli_w.dumps(_drop_none(suite.scenario(it).resolved())))
            probes.append(((it.name, str(toml_path), str(ds_dir)), rec))
    if probes:
        log.info("render code %s is not the one %d dataset(s) were made with: re-rendering one frame of each",
                 now, len(probes))
        from vsaa.fanout import run_tasks
        results = run_tasks(probe_task, [t for t, _ in probes], fan, desc="render-code check", unit="dataset")
        for (task, rec), res in zip(probes, results, strict=True):
            name, ds_dir = task[0], task[2]
            if res["ok"]:
                check = {**res, "render_code_now": now, "dataset_id": rec["dataset_id"],
                         "checked_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
                checks[name] = check
                prov[name] = {**rec, "status": "verified", "check": check}
            else:
                stale.append(f"{ds_dir} (rendered by other render code: {rec['render_code'] or 'not recorded'} "
                             f"({rec['known_by']}), today's {now}; frame {res['frame']} re-rendered today "
                             f"differs: {res['reason']})")
        atomic_write_text(checks_path, json.dumps(checks, indent=1, sort_keys=True, default=float) + "\n")
    return {"now": now, "datasets": prov}


def _provenance_md(prov: dict) -> list[str]:
    """table.md's lines on which render code and CPU made the datasets scored."""
    ds = prov.get("datasets", {})
    if not ds:
        return []
    n = {s: sum(1 for d in ds.values() if d["status"] == s) for s in ("current", "verified", "unchecked")}
    line = (f"Datasets: {len(ds)} scored, render code {prov['now']} (today's): {n['current']} made by it, "
            f"{n['verified']} made by other render code and checked by re-rendering a frame (the same pixels)")
    if n["unchecked"]:
        line += (f", **{n['unchecked']} made by other render code and not checked** (--any-render-code): "
                 + ", ".join(sorted(k for k, d in ds.items() if d["status"] == "unchecked")))
    cpus = {json.dumps(d.get("cpu"), sort_keys=True) for d in ds.values()}
    if len(cpus) > 1:
        line += (f"; rendered on {len(cpus)} CPU types (pixels differ by a few grey levels across CPU families, "
                 "render/README.md)")
    return [line + ".", ""]


def render_task(task: tuple) -> str:
    """Render one scenario TOML into a dataset folder (a fresh process; resumes)."""
    toml_path, out = task
    if _dataset_complete(Path(out)):
        return out
    cmd = [sys.executable, "-m", "vsaa.cli", "render", toml_path, "--out", out, "--no-progress", "-q"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0 or not _dataset_complete(Path(out)):
        raise RuntimeError(f"render of {toml_path} failed (exit {proc.returncode}): {proc.stderr.strip()[-1500:]}")
    return out


def detect_task(task: tuple) -> str:
    """Run one detector on one dataset unless its detections file is up to date."""
    from vsaa.dataset import Dataset

    from .io import code_version, detect_dataset, write_detections
    method, options, attitude, dataset_dir, out_csv = task
    out_csv = Path(out_csv)
    side = out_csv.with_suffix(".json")
    ds = Dataset.open(dataset_dir)
    if out_csv.is_file() and side.is_file():
        info = json.loads(side.read_text())
        from .registry import make_detector
        want = dataclasses.asdict(make_detector(method, **options).options)
        if (info.get("attitude") == attitude and json.loads(json.dumps(want)) == info.get("options")
                and info.get("dataset_id") == ds.dataset_id and info.get("code_version") == code_version()):
            return str(out_csv)
    table, info = detect_dataset(ds, method, options=options, attitude=attitude, progress=False)
    write_detections(table, info, out_csv)
    return str(out_csv)


# -- scoring -------------------------------------------------------------------------------------------
def _tuned_thresholds(classified: list[pd.DataFrame], n_frames: int, target_fppi: float) -> dict:
    """Per side of the horizon line (sky side / terrain side): the lowest threshold whose false positives
    on that side stay within half the false-positive budget ``target_fppi * n_frames``.

    One threshold per side, because the sky and the terrain scores of a detector live on different
    scales (a clean sky allows a low threshold that the terrain's clutter would not)."""
    out = {}
    for side, sel in (("above", lambda c: c["above_horizon"] == 1), ("below", lambda c: c["above_horizon"] != 1)):
        part = [c[sel(c)] for c in classified]
        out[side] = _tuned_threshold(part, n_frames, target_fppi / 2.0)
    return out


def _tuned_threshold(classified: list[pd.DataFrame], n_frames: int, target_fppi: float) -> float:
    """Lowest threshold with (false positives with score >= t) / n_frames <= target_fppi.

    A false positive merged into a better candidate of the same blob (``dup``, :func:`.metrics.merge_duplicates`)
    is never declared at any threshold that declares it, so it does not count."""
    def fps(c):
        sel = c["cls"] == "fp"
        if "dup" in c.columns:
            sel &= ~c["dup"].astype(bool)
        return c.loc[sel, "score"].to_numpy(float)

    fp = np.sort(np.concatenate([fps(c) for c in classified] or [np.zeros(0)]))[::-1]
    allowed = int(np.floor(target_fppi * n_frames + 1e-9))
    if len(fp) <= allowed:
        scores = np.concatenate([c["score"].to_numpy(float) for c in classified] or [np.zeros(0)])
        return float(scores.min()) if len(scores) else 0.0
    return float(np.nextafter(fp[allowed], np.inf))  # just above the (allowed+1)-th highest FP score


def _frame_interval(truth):
    t = truth["t_s"].to_numpy(float)
    return float(np.median(np.diff(t))) if len(t) > 1 else 1.0


def _score_method(items, truths, dets, opts, threshold):
    """Frame tables, encounter rows and false-alarm rows of one method at one threshold (None = declared)."""
    frames, enc, fa = [], [], []
    for it in items:
        fr = match_frames(truths[it.name], dets[it.name], threshold=threshold, options=opts.metrics,
                          classified=dets[it.name])
        fr.insert(0, "scenario", it.name)
        fr.insert(1, "role", it.role)
        frames.append(fr)
        if it.kind == "encounter":
            enc.append({"scenario": it.name, "role": it.role, "tags": ",".join(it.tags),
                        **encounter_summary(fr, opts.metrics)})
        else:
            fa.append({"scenario": it.name, "role": it.role, **false_alarm_summary(fr, _frame_interval(fr)),
                       # how near it came to a false positive (every candidate of a flyover is a false one)
                       "max_score_over_threshold": largest_score_over_threshold(dets[it.name], threshold)})
    return pd.concat(frames, ignore_index=True), pd.DataFrame(enc), pd.DataFrame(fa)


def _summary_row(method, role, point, thr, frames, enc, fa, ms):
    fr = frames[frames["role"] == role]
    vis = fr[fr["visible"].astype(bool) & fr["has_intruder"].astype(bool)]

    def pd_of(sel):
        return float(sel["matched"].mean()) if len(sel) else np.nan

    e = enc[enc["role"] == role] if len(enc) else enc
    f = fa[fa["role"] == role] if len(fa) else fa
    n_fa_frames = int(f["frames"].sum()) if len(f) else 0
    n_fp = int(f["fp"].sum()) if len(f) else 0
    hours = float(f["hours"].sum()) if len(f) else 0.0
    from .metrics import fa_upper_bound
    ub = fa_upper_bound(n_fp, n_fa_frames) if n_fa_frames else np.nan
    within = vis[vis["range_m"] <= 700.0]
    row = {"method": method, "role": role, "operating_point": point, "threshold": thr,
           "visible_frames": len(vis), "pd_all": pd_of(vis),
           "afdr_700m": pd_of(within), "n_within_700m": len(within),
           "pd_sky": pd_of(vis[vis["background"] == "sky"]), "pd_horizon": pd_of(vis[vis["background"] == "horizon"]),
           "pd_terrain": pd_of(vis[vis["background"] == "terrain"]),
           "pd_sky_span_ge4": pd_of(vis[(vis["background"] == "sky") & (vis["span_px"] >= 4)]),
           "n_sky_span_ge4": int(((vis["background"] == "sky") & (vis["span_px"] >= 4)).sum()),
           "pd_terrain_span_ge8": pd_of(vis[(vis["background"] == "terrain") & (vis["span_px"] >= 8)]),
           "n_terrain_span_ge8": int(((vis["background"] == "terrain") & (vis["span_px"] >= 8)).sum()),
           "pd_sky_extent_ge4": pd_of(vis[(vis["background"] == "sky") & (vis["extent_px"] >= 4)]),
           "pd_terrain_extent_ge8": pd_of(vis[(vis["background"] == "terrain") & (vis["extent_px"] >= 8)]),
           # the real background (lines of sight cast against the rendered terrain, vsaa.background)
           **_real_columns(vis),
           "encounters": len(e), "edr": float(e["detected"].mean()) if len(e) else np.nan,
           "mean_first_detection_range_m": float(e["first_detection_range_m"].mean()) if len(e) else np.nan,
           "mean_first_detection_tcpa_s": float(e["first_detection_tcpa_s"].mean()) if len(e) else np.nan,
           "fp_encounter_frames": int(fr.loc[fr["has_intruder"].astype(bool), "n_fp"].sum()),
           "intruder_free_frames": n_fa_frames, "fp_intruder_free": n_fp,
           "fppi_intruder_free": n_fp / n_fa_frames if n_fa_frames else np.nan, "fppi_ub95": ub,
           "fa_per_hour": n_fp / hours if hours else np.nan,
           "fa_per_hour_ub95": ub * n_fa_frames / hours if hours else np.nan,
           # AOT counts false alarms on every frame (an FP is a declared candidate off every aircraft): the
           # encounter frames add to the few intruder-free ones, a tighter bound on the same rate
           "frames_all": len(fr), "fp_all": int(fr["n_fp"].sum()),
           # by the side of the horizon line the detector declared them on (the tuned thresholds' split)
           "fp_all_above": int(fr["n_fp_above"].sum()) if "n_fp_above" in fr.columns else np.nan,
           "fp_all_below": int(fr["n_fp_below"].sum()) if "n_fp_below" in fr.columns else np.nan,
           "fppi_all": float(fr["n_fp"].sum()) / len(fr) if len(fr) else np.nan,
           "fppi_all_ub95": fa_upper_bound(int(fr["n_fp"].sum()), len(fr)) if len(fr) else np.nan,
           # every selected candidate counted, duplicates on one aircraft included (before merging)
           "fp_all_unmerged": int(fr["n_fp_unmerged"].sum()) if "n_fp_unmerged" in fr.columns else np.nan,
           "fppi_all_unmerged": (float(fr["n_fp_unmerged"].sum()) / len(fr) if len(fr) and "n_fp_unmerged" in fr.columns
                                 else np.nan),
           "median_ms_per_frame": ms}
    return row


def _real_columns(vis: pd.DataFrame) -> dict:
    """Pd by the real background: sky at spans >= 4 px, skyline, terrain at spans >= 8 px (with counts)."""
    rb = vis["real_background"] if "real_background" in vis.columns else pd.Series("", index=vis.index)
    out = {}
    for lab, span in (("sky", 4), ("skyline", 4), ("terrain", 8)):
        sel = (rb == lab) & (vis["span_px"] >= span)
        out[f"pd_{lab}_real_span_ge{span}"] = float(vis.loc[sel, "matched"].mean()) if sel.any() else np.nan
        out[f"n_{lab}_real_span_ge{span}"] = int(sel.sum())
    out["n_real_unlabelled"] = int((~rb.isin(["sky", "skyline", "terrain"])).sum())
    # the same where the intruder stands out in the pixels at all (signal-to-clutter ratio >= 2, the edge of
    # the fixed SCR bins: a reporting split, no detector parameter depends on it)
    scr = vis["scr"] if "scr" in vis.columns else pd.Series(np.nan, index=vis.index)
    for lab, span in (("sky", 4), ("terrain", 8)):
        sel = (rb == lab) & (vis["span_px"] >= span) & (scr >= 2.0)
        out[f"pd_{lab}_real_span_ge{span}_scr_ge2"] = float(vis.loc[sel, "matched"].mean()) if sel.any() else np.nan
        out[f"n_{lab}_real_span_ge{span}_scr_ge2"] = int(sel.sum())
    return out


def _soc(items, truths, dets, opts, role, tuned=None):
    """Threshold sweep: FA/h on the role's flyovers vs the mean range at the first declared match
    (undetected = 0 m); ``mean_track_range_m`` is the same for the start of a >= 3 s track (EDR's rule)."""
    sel = [it for it in items if it.role == role]
    per_side = {}
    for side, pick in (("above", lambda d: d["above_horizon"] == 1), ("below", lambda d: d["above_horizon"] != 1)):
        sc = np.concatenate([dets[it.name].loc[pick(dets[it.name]), "score"].to_numpy(float) for it in sel]
                            or [np.zeros(0)])
        per_side[side] = sc if len(sc) else np.zeros(1)
    if not any(len(v) > 1 for v in per_side.values()):
        return pd.DataFrame()
    # the same quantile of each side's scores (the tuned operating point has one threshold per side)
    levels = np.unique(np.concatenate([np.linspace(0, 0.9, 10), 1 - np.logspace(-4, -1, 25), [1.0]]))
    points = [(float(q), {side: float(np.quantile(v, q)) + (1e-9 if q == 1 else 0.0) for side, v in per_side.items()})
              for q in levels]
    if tuned is not None:
        points.append((np.nan, dict(tuned)))   # the tuned operating point itself (quantile NaN)
    rows = []
    for q, t in points:
        frames, enc, fa = _score_method(sel, truths, dets, opts, t)
        n = int(fa["frames"].sum()) if len(fa) else 0
        hours = float(fa["hours"].sum()) if len(fa) else 0.0
        # detection range = range at the first declared match (QUT's SOC); the >= 3 s track rule is EDR's
        rng = enc["first_match_range_m"].fillna(0.0) if len(enc) else pd.Series(dtype=float)
        trk = enc["first_detection_range_m"].fillna(0.0) if len(enc) else pd.Series(dtype=float)
        vis = frames[frames["visible"].astype(bool)]
        rows.append({"quantile": q, "threshold_above": t["above"], "threshold_below": t["below"],
                     "fa_per_hour": (fa["fp"].sum() / hours) if hours else np.nan,
                     "fppi": (fa["fp"].sum() / n) if n else np.nan,
                     "mean_detection_range_m": float(rng.mean()) if len(rng) else np.nan,
                     "mean_track_range_m": float(trk.mean()) if len(trk) else np.nan,
                     "edr": float(enc["detected"].mean()) if len(enc) else np.nan,
                     "pd_all": float(vis["matched"].mean()) if len(vis) else np.nan})
    return pd.DataFrame(rows)


def _plots(out: Path, frames_by_method: dict, soc: dict, point: str = "tuned"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for by, bins, name, xlabel in (("range_m", RANGE_BINS, "pd_vs_range.png", "range (m)"),
                                   ("span_px", SPAN_BINS, "pd_vs_span.png", "wingtip span (px)"),
                                   ("scr", SCR_BINS, "pd_vs_scr.png", "signal-to-clutter ratio (rendered)")):
        # top row: AOT's geometric split; bottom row: the real background (vsaa.background)
        fig, grid = plt.subplots(2, 3, figsize=(13, 7.4), sharey=True)
        panels = [(ax, "background", bg, f"against {bg} (geometric)") for ax, bg in
                  zip(grid[0], ("sky", "horizon", "terrain"))]
        panels += [(ax, "real_background", bg, f"against {bg} (real)") for ax, bg in
                   zip(grid[1], ("sky", "skyline", "terrain"))]
        axes = grid.ravel()
        for ax, col, bg, title in panels:
            for m, fr in frames_by_method.items():
                if col not in fr.columns:
                    continue
                v = fr[fr["visible"].astype(bool) & (fr[col] == bg)]
                if v.empty:
                    continue
                b = pd.cut(v[by], list(bins), right=False)
                g = v.groupby(b, observed=True)["matched"].agg(["mean", "size"])
                x = [iv.left * 1.25 if not np.isfinite(iv.right) else 0.5 * (iv.left + iv.right) for iv in g.index]
                ax.plot(x, g["mean"], "o-", label=m)
                for xi, yi, ni in zip(x, g["mean"], g["size"]):
                    ax.annotate(str(ni), (xi, yi), fontsize=6, textcoords="offset points", xytext=(2, 3))
            ax.set_title(title)
            ax.set_xlabel(xlabel)
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
        for ax in grid[:, 0]:
            ax.set_ylabel(f"P(detection), {point} threshold, judge+tune")
        with_lines = [ax for ax in axes if ax.get_lines()]
        if with_lines:
            with_lines[-1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(out / name)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for m, s in soc.items():
        if len(s):
            sweep = s[s["quantile"].notna()].sort_values("fa_per_hour")
            line = ax.plot(sweep["fa_per_hour"], sweep["mean_detection_range_m"], "o-", ms=3, label=m)[0]
            op = s[s["quantile"].isna()]
            if len(op):
                ax.plot(op["fa_per_hour"], op["mean_detection_range_m"], "*", ms=12, color=line.get_color(),
                        label=f"{m} tuned on tune set")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlabel("false alarms per hour (judge flyovers)")
    ax.set_ylabel("mean range at first detection (m, undetected = 0)")
    ax.set_title("system operating characteristic (judge)")
    ax.grid(alpha=0.3)
    if ax.get_lines():
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "soc.png", dpi=110)
    plt.close(fig)
    files.append(out / "soc.png")
    return files


def _scr_md(tab: pd.DataFrame) -> str:
    """Method x role x population rows, one ``pd (n)`` column per SCR bin."""
    bins = [str(pd.Interval(lo, hi, closed="left")) for lo, hi in itertools.pairwise(SCR_BINS)]
    lines = ["| method | role | population | " + " | ".join(f"SCR {b}" for b in bins) + " |",
             "|" + "---|" * (3 + len(bins))]
    for (m, role, pop), g in tab.groupby(["method", "role", "population"], sort=False):
        cell = {r.bin: f"{r.pd:.2f} ({int(r.n)})" for r in g.itertuples()}
        lines.append(f"| {m} | {role} | {pop} | " + " | ".join(cell.get(b, "-") for b in bins) + " |")
    return "\n".join(lines)


def _md_table(df: pd.DataFrame, cols) -> str:
    d = df[cols]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in d.itertuples(index=False):
        lines.append("| " + " | ".join(f"{x:.3g}" if isinstance(x, float) else str(x) for x in r) + " |")
    return "\n".join(lines)


def _run_evaluations(suite: Suite, items, out: Path) -> list[Path]:
    files = []
    for ev in suite.evaluations:
        mod, fn = ev["entry"].split(":")
        try:
            func = getattr(importlib.import_module(mod), fn)
        except (ImportError, AttributeError) as exc:
            log.warning("evaluation %s: %s cannot be loaded (%s); skipped", ev["name"], ev["entry"], exc)
            continue
        sub = out / "evaluations" / ev["name"]
        sub.mkdir(parents=True, exist_ok=True)
        rows = []
        for it in items:
            if it.role not in ev["roles"] or it.kind != "encounter":
                continue
            try:
                got = func(it, sub) or []
            except Exception as exc:  # noqa: BLE001 - one failing hook must not stop the benchmark
                log.warning("evaluation %s on %s failed: %s", ev["name"], it.name, exc)
                got = [{"error": f"{type(exc).__name__}: {exc}"}]
            rows += [{"scenario": it.name, "role": it.role, **r} for r in got]
        p = out / "evaluations" / f"{ev['name']}.csv"
        pd.DataFrame(rows).to_csv(p, index=False)
        files.append(p)
    return files


def _thresholds_from(path, opts: BenchmarkOptions, suite: Suite) -> tuple[dict, dict]:
    """The tuned thresholds of another benchmark (``opts.thresholds_from``) for every method asked for, and
    where they came from; ``ValueError`` naming what does not fit."""
    p = Path(path)
    p = p / "benchmark.json" if p.is_dir() else p
    what = f"thresholds_from: {str(path)!r}"
    if not p.is_file():
        raise ValueError(f"{what} is not allowed; expected a benchmark.json written by `vsaa benchmark` (or its "
                         "folder)")
    if any(it.role == "tune" for it in suite.items):
        raise ValueError(f"{what} is not allowed for suite {suite.path}: it has tune scenarios, and a suite with "
                         "tune scenarios is scored at the thresholds tuned on them")
    try:
        other = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{what}: {p} is not readable JSON ({exc})") from None
    tuned = other.get("tuned_thresholds") if isinstance(other, dict) else None
    if not isinstance(tuned, dict):
        raise ValueError(f"{what}: {p} has no tuned_thresholds")  # noqa: TRY004 - the file's content, not a type
    missing = [m for m in opts.methods if not (isinstance(tuned.get(m), dict) and all(
        isinstance(tuned[m].get(k), (int, float)) and np.isfinite(tuned[m][k]) for k in ("above", "below")))]
    if missing:
        raise ValueError(f"{what}: {p} has no tuned threshold for {missing} (it tuned "
                         f"{sorted(m for m, t in tuned.items() if t)}); run that benchmark with those methods")
    o = other.get("options") or {}
    mine = {"attitude": opts.attitude, "metrics": dataclasses.asdict(opts.metrics),
            "method_options": {m: dict(opts.method_options.get(m, {})) for m in opts.methods}}
    theirs = {"attitude": o.get("attitude"), "metrics": o.get("metrics"),
              "method_options": {m: dict((o.get("method_options") or {}).get(m, {})) for m in opts.methods}}
    diff = [k for k in mine if mine[k] != theirs[k]]
    if diff:
        raise ValueError(f"{what}: {p} was scored with other {', '.join(diff)} "
                         f"({', '.join(f'{k}={theirs[k]!r}' for k in diff)}; here "
                         f"{', '.join(f'{k}={mine[k]!r}' for k in diff)}): its thresholds are on another scale")
    src = {"file": str(p), "suite": other.get("suite"), "suite_name": other.get("suite_name")}
    return {m: {"above": float(tuned[m]["above"]), "below": float(tuned[m]["below"])} for m in opts.methods}, src


def run_benchmark(suite_path, out, options: BenchmarkOptions | None = None, fanout=None) -> dict:
    """Run the whole benchmark; returns the summary (also written to ``DIR/benchmark.json``).

    Parameters
    ----------
    suite_path : path
        Suite TOML or a folder with ``suite.toml``.
    out : path
    options : BenchmarkOptions
    fanout : vsaa.fanout.FanoutOptions or None
    """
    import tomli_w

    from vsaa.dataset import Dataset, atomic_write_text
    from vsaa.fanout import FanoutOptions, run_tasks

    from .io import read_detections

    opts = options or BenchmarkOptions()
    fan = fanout or FanoutOptions()
    t0 = time.perf_counter()
    suite = load_suite(suite_path)
    # thresholds tuned on another suite: checked before anything is rendered
    imported, imported_src = (_thresholds_from(opts.thresholds_from, opts, suite) if opts.thresholds_from
                              is not None else (None, None))
    out = Path(out)
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    # 1. render
    todo, skipped, stale, finished = [], [], [], []
    for it in suite.items:
        ds_dir = out / "datasets" / it.name
        if _dataset_complete(ds_dir):
            why = _stale_reason(ds_dir, suite.scenario(it).resolved())
            if why:
                stale.append(f"{ds_dir} ({why})")
            else:
                finished.append(it)
            continue
        if (not opts.render and opts.skip_missing) or not it.render:
            skipped.append(it.name)   # not rendered: listed as not measured
            continue
        if not opts.render:
            raise ValueError(f"dataset {ds_dir} is missing and rendering is off (--no-render); render it or "
                             "pass --skip-missing")
        sc = suite.scenario(it)
        toml_path = out / "scenarios" / f"{it.name}.toml"
        from vsaa.commands import _drop_none
        atomic_write_text(toml_path, tomli_w.dumps(_drop_none(sc.resolved())))
        todo.append((str(toml_path), str(ds_dir)))
    # of the scenario asked for, but made by today's render code? (stale appended; checked datasets recorded)
    provenance = _check_render_code(finished, suite, out, opts, fan, stale) if not stale else {}
    if stale:  # refused before anything is rendered or scored; nothing already written is touched
        raise ValueError(f"suite {suite_path}: {len(stale)} rendered dataset(s) are not of the suite's scenario "
                         f"as it now reads, or not shown to be of today's render code: {'; '.join(stale)}. Move or "
                         "remove those folders to render them again, or give another --out")
    if todo:
        log.info("rendering %d datasets", len(todo))
        run_tasks(render_task, todo, fan, desc="render", unit="dataset")
        for _, ds_dir in todo:   # rendered just now, by today's code
            meta = json.loads((Path(ds_dir) / "metadata.json").read_text(encoding="utf-8"))
            provenance.setdefault("datasets", {})[Path(ds_dir).name] = {**_provenance_record(meta, {}),
                                                                        "status": "current"}
    items = [dataclasses.replace(it, dataset_dir=out / "datasets" / it.name) for it in suite.items
             if it.name not in skipped]
    if skipped:
        log.warning("not rendered, left out: %s", ", ".join(skipped))
    # 2. detect
    tasks = []
    for m in opts.methods:
        for it in items:
            csv = out / "detections" / m / f"{it.name}.csv"
            tasks.append((m, dict(opts.method_options.get(m, {})), opts.attitude, str(it.dataset_dir), str(csv)))
    run_tasks(detect_task, tasks, fan, desc="detect", unit="dataset")
    items = [dataclasses.replace(it, detections={m: out / "detections" / m / f"{it.name}.csv"
                                                 for m in opts.methods}) for it in items]
    # 3. score
    (out / "metrics").mkdir(exist_ok=True)
    dsets = {it.name: Dataset.open(it.dataset_dir) for it in items}
    truths = {}
    for it in items:
        p = out / "metrics" / f"truth_{it.name}.csv"
        truths[it.name] = truth_table(dsets[it.name])
        truths[it.name].to_csv(p, index=False)
    roles = [r for r in ("tune", "judge") if any(it.role == r for it in items)]   # the roles the suite has
    has_tune = "tune" in roles   # without tune scenarios there is no tuned point (unless one is imported)
    has_tuned = has_tune or imported is not None
    rows, enc_all, fa_all, frames_tuned, soc, thresholds, span_tabs, range_tabs = [], [], [], {}, {}, {}, [], []
    chain_rows, span_est_tabs, scr_tabs, fa_tops, gallery_files = [], [], [], [], []
    for m in opts.methods:
        dets = {it.name: classify_candidates(truths[it.name], read_detections(it.detections[m]), opts.metrics)
                for it in items}
        ms = float(np.median(np.concatenate([json.loads(it.detections[m].with_suffix(".json").read_text())["seconds"]
                                             for it in items]))) * 1000
        tune = [it for it in items if it.role == "tune"]
        n_tune = sum(len(truths[it.name]) for it in tune)
        # no tune frame, no threshold to choose: the suite is scored at each detector's own operating point
        # (a threshold "chosen" on nothing would be 0 and declare every candidate)
        thr = _tuned_thresholds([dets[it.name] for it in tune], n_tune, opts.target_fppi) if n_tune else None
        if imported is not None:     # tuned on another suite's tune scenarios (this one has none)
            thr = dict(imported[m])
        thresholds[m] = thr
        for point, t in (("declared", None), ("tuned", thr)) if thr is not None else (("declared", None),):
            frames, enc, fa = _score_method(items, truths, dets, opts, t)
            for role in roles:
                thr_txt = "" if t is None else f"above {t['above']:.4g} / below {t['below']:.4g}"
                if t is not None and imported is not None:
                    thr_txt += f" (tuned on {imported_src['suite_name']})"
                rows.append(_summary_row(m, role, point, thr_txt, frames, enc, fa, ms))
            enc.insert(0, "method", m)
            enc.insert(1, "operating_point", point)
            fa.insert(0, "method", m)
            fa.insert(1, "operating_point", point)
            enc_all.append(enc)
            fa_all.append(fa)
            if point == "tuned" or thr is None:   # the tables below: at the tuned point, else the declared one
                frames_tuned[m] = frames
                frames.to_csv(out / "metrics" / f"frames_{m}_tuned.csv", index=False)
                for role in roles:
                    fr = frames[frames["role"] == role]
                    for by, bins, acc in (("span_px", SPAN_BINS, span_tabs), ("extent_px", SPAN_BINS, span_tabs),
                                          ("range_m", RANGE_BINS, range_tabs)):
                        tab = pd_table(fr, by, bins)
                        tab.insert(0, "by", by)
                        tab.insert(0, "role", role)
                        tab.insert(0, "method", m)
                        acc.append(tab)
                    tab = pd_by_scr_table(fr)
                    tab.insert(0, "role", role)
                    tab.insert(0, "method", m)
                    scr_tabs.append(tab)
        for role in roles:  # the span estimate against the truth, declared at the tuned point
            from .metrics import span_estimate_table
            enc_items = [it for it in items if it.role == role and it.kind == "encounter"]
            if enc_items:  # frames keyed per dataset
                tt = pd.concat([truths[it.name].assign(frame=truths[it.name]["frame"].astype(str) + "@" + it.name)
                                for it in enc_items])
                dd = pd.concat([dets[it.name].assign(frame=dets[it.name]["frame"].astype(str) + "@" + it.name)
                                for it in enc_items])
                st = span_estimate_table(tt, dd, thr)
                st.insert(0, "role", role)
                st.insert(0, "method", m)
                span_est_tabs.append(st)
        if opts.plots and thr is not None:   # what it fires on where no aircraft is
            from .gallery import false_alarm_candidates, false_alarm_gallery
            fa_items = [it for it in items if it.kind == "flyover"]
            top = false_alarm_candidates({it.name: dets[it.name] for it in fa_items}, thr, k=12,
                                         per_scenario=max(2, -(-12 // max(1, len(fa_items)))))
            top.insert(0, "method", m)
            fa_tops.append(top)
            g = false_alarm_gallery(top, lambda name, f: dsets[name].read_frame(f), out / f"fa_top_{m}.png",
                                    title=f"{m}: the strongest candidates on the intruder-free frames, score over "
                                          "the tuned threshold of their side (x >= 1: a false positive)")
            if g is not None:
                gallery_files.append(g)
        soc[m] = _soc(items, truths, dets, opts, "judge", thr)
        soc[m].insert(0, "method", m) if len(soc[m]) else None
        # 4. chain at the tuned threshold
        if opts.chain:
            from .chain import run_chain
            for it in items:
                if it.kind != "encounter":
                    continue
                d = dets[it.name].copy()
                from .metrics import declared
                d["detected"] = declared(d, thr, opts.metrics)   # one declaration per aircraft
                try:
                    for r in run_chain(dsets[it.name], d):
                        chain_rows.append({"method": m, "scenario": it.name, "role": it.role, **r})
                except Exception as exc:  # noqa: BLE001 - recorded, not fatal
                    log.warning("chain on %s (%s) failed: %s", it.name, m, exc)
                    chain_rows.append({"method": m, "scenario": it.name, "role": it.role, "error": str(exc)})
    table = pd.DataFrame(rows)
    table.to_csv(out / "table.csv", index=False)
    pd.concat(enc_all, ignore_index=True).to_csv(out / "encounters.csv", index=False)
    fa_tab = pd.concat(fa_all, ignore_index=True)
    fa_tab.to_csv(out / "false_alarms.csv", index=False)
    if fa_tops:
        pd.concat(fa_tops, ignore_index=True).to_csv(out / "fa_top_candidates.csv", index=False)
    if span_tabs:
        pd.concat(span_tabs, ignore_index=True).to_csv(out / "pd_by_span.csv", index=False)
    if range_tabs:
        pd.concat(range_tabs, ignore_index=True).to_csv(out / "pd_by_range.csv", index=False)
    if span_est_tabs:
        pd.concat(span_est_tabs, ignore_index=True).to_csv(out / "span_estimate.csv", index=False)
    scr_tab = pd.concat(scr_tabs, ignore_index=True) if scr_tabs else pd.DataFrame()
    if len(scr_tab):
        scr_tab.to_csv(out / "pd_by_scr.csv", index=False)
    socs = [s for s in soc.values() if len(s)]
    if socs:
        pd.concat(socs, ignore_index=True).to_csv(out / "soc.csv", index=False)
    chain = pd.DataFrame(chain_rows)
    if len(chain):
        chain.to_csv(out / "chain.csv", index=False)
    files = []
    if opts.plots:
        files = _plots(out, frames_tuned, soc, "tuned" if has_tuned else "declared") + gallery_files
    files += _run_evaluations(suite, items, out)
    cols = ["method", "role", "operating_point", "threshold", "visible_frames", "pd_all", "pd_sky_span_ge4",
            "n_sky_span_ge4", "pd_terrain_span_ge8", "n_terrain_span_ge8", "pd_sky_real_span_ge4",
            "n_sky_real_span_ge4", "pd_skyline_real_span_ge4", "n_skyline_real_span_ge4", "pd_terrain_real_span_ge8",
            "n_terrain_real_span_ge8", "pd_terrain_real_span_ge8_scr_ge2", "n_terrain_real_span_ge8_scr_ge2", "edr",
            "mean_first_detection_range_m", "mean_first_detection_tcpa_s", "intruder_free_frames", "fp_intruder_free", "fppi_ub95",
            "fa_per_hour_ub95", "frames_all", "fp_all", "fp_all_above", "fp_all_below", "fp_all_unmerged", "fppi_all",
            "fppi_all_ub95",
            "median_ms_per_frame"]
    md = [f"# Detection benchmark: {suite.name}", "", suite.description, "",
          (f"Suite {suite.path}; attitude {opts.attitude}; tuned thresholds (one per side of the horizon line): "
          f"lowest score with <= {opts.target_fppi:g} false positives per frame (half each side) on the tune frames. Goals (issue 13): Pd >= 0.9 for "
          "spans >= 4 px against sky and >= 8 px against terrain at <= 1e-4 FP/frame; fppi_ub95 is the 95 % "
          "upper bound of the per-frame false-alarm rate from the intruder-free frames rendered. "
          "pd_sky / pd_terrain: AOT's geometric split (the silhouette against the attitude's horizon line); "
          "*_real_*: what is really behind the intruder (its lines of sight cast against the rendered terrain: "
          "sky, skyline = split, terrain; vsaa.background); *_scr_ge2: those frames where the intruder's "
          "signal-to-clutter ratio in the rendered frame is >= 2 (it stands out in the pixels; section below). "
          "Declared candidates on one blob are merged (best score kept) before scoring; fp_all_unmerged counts "
          "them all; fp_all_above / fp_all_below split them by the side of the horizon line they were declared on."), "",
          _md_table(table, cols), ""]
    md += _provenance_md(provenance)
    if len(fa_tab):
        pt = "tuned" if has_tuned else "declared"
        ft = fa_tab[fa_tab["operating_point"] == pt]
        md += [f"## False alarms per intruder-free scenario ({pt} point)", "",
               ("fppi_ub95 / fa_per_hour_ub95: 95 % upper bounds from the scenario's frames alone; "
                "max_score_over_threshold: the largest candidate score over its side's threshold (1 would be "
                "declared), how near the scenario came to a false positive."), "",
               _md_table(ft, ["method", "scenario", "role", "frames", "fp", "fp_above", "fp_below", "fppi_ub95",
                              "fa_per_hour_ub95", "max_score_over_threshold"]), "",
               ("What they are: `fa_top_<method>.png` (crops of the strongest candidates, one per place and frame; "
                "`fa_top_candidates.csv`)." if fa_tops else ""), ""]
    if skipped:
        md += [f"Not measured (datasets not rendered): {', '.join(skipped)}.", ""]
    if imported is not None:
        md += [(f"No tune scenario here: the tuned point is the one tuned on suite {imported_src['suite_name']}'s "
                f"tune scenarios ({imported_src['file']}), so every scenario of this suite is held out from every "
                "threshold; the figures below (the chain, the SCR and span tables, the plots) are at that point."), ""]
    elif not has_tune:
        md += [("No tune scenario was measured: there is no tuned threshold, and every figure below (the chain, the "
                "SCR and span tables, the plots) is at each detector's declared operating point."), ""]
    if len(chain) and "median_range_err_pct" in chain.columns:
        ccols = [c for c in ("median_range_err_pct", "median_range_err_pct_at_detected", "range_within_2sigma",
                             "median_tcpa_err_s", "median_miss_err_m", "measured", "frames") if c in chain.columns]
        cc = chain.groupby(["method", "role", "source"])[ccols].median().reset_index()
        if "tracked" in chain.columns:   # encounters each source tracked (>= the filter's minimum of measured frames)
            tr = chain.groupby(["method", "role", "source"])["tracked"].agg(lambda x: f"{int(x.astype(bool).sum())}/{len(x)}")
            cc = cc.merge(tr.rename("tracked").reset_index(), on=["method", "role", "source"])
        md += ["## Chain: detection -> wingtips -> alpha -> EKF vs ground-truth tips (median over encounters)", "",
               ("The filter is `vsaa track-benchmark`'s tune choice (`ChainOptions.tracker`: wing size model, wingspan "
                "state, the rounded tips' noise model for the ground-truth tips, the chain's measured noise for the "
                "detection-fed ones); frames from 1 s before CPA on are not scored, and an encounter with fewer than 5 "
                "measured frames is not tracked (tracked: encounters tracked / encounters; the medians are over the "
                "tracked ones). range_within_2sigma: the share of an encounter's updated frames whose range estimate "
                "lies within 2 sigma of the truth (the filter is honest about its range: ~0.95 when it is)."), "",
               _md_table(cc, list(cc.columns)), ""]
    if len(scr_tab):
        md += ["## The goal's populations by signal-to-clutter ratio (tuned point)", "",
               ("SCR = |mean grey of the intruder's mask - mean grey of a ring 3-7 px around it| / the ring's "
                "sigma (floored at 1 level), from the rendered frame and the truth's mask "
                "(evaluation.detection.metrics.signal_to_clutter). Below ~1 the intruder is as bright as what "
                "is behind it: invisible in the pixels whatever the detector (a small-target measure: a near, "
                "many-coloured aircraft can score low and still be plain to see). Each cell: Pd (n frames)."), "",
               _scr_md(scr_tab), ""]
    if span_est_tabs:
        se = pd.concat(span_est_tabs, ignore_index=True)
        se = se[se["n_with_span"] > 0]
        if len(se):
            md += ["## Span estimate of the declared matches (tuned point) / ground-truth span", "",
                   _md_table(se, list(se.columns)), ""]
    atomic_write_text(out / "table.md", "\n".join(md))
    summary = {"suite": str(suite.path), "suite_name": suite.name, "options": {
        "methods": list(opts.methods), "attitude": opts.attitude, "target_fppi": opts.target_fppi,
        "metrics": dataclasses.asdict(opts.metrics), "method_options": opts.method_options},
        "tuned_thresholds": thresholds, "tuned_thresholds_from": imported_src,
        "datasets_rendered": len(todo), "not_measured": skipped,
        "render_code": provenance,
        "scenarios": [{"name": it.name, "role": it.role, "kind": it.kind, "tags": list(it.tags)} for it in items],
        "files": sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file() and "datasets" not in p.parts),
        "seconds": time.perf_counter() - t0}
    atomic_write_text(out / "benchmark.json", json.dumps(summary, indent=1, default=float))
    return {"table": table, "summary": summary, "files": files}
