"""Thesis 1.3: alpha from ground-truth, automatic and labelled tips on (rendered) sweeps; time averaging.

Writes ``table_1_3_frames.csv`` (per frame), ``table_1_3_bins.csv`` (per alpha bin: median and p90 tip
error, median |alpha error| per tip source, ratio automatic / rounding bound), ``table_1_3_time_average.csv``
and figures, and returns a ``summary_1_3`` table with the booklet's statements.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vsaa.camera import measure, preset
from vsaa.conventions import fold_line_angle_deg, rot_x, rot_y, rot_z

from .alpha import estimate_alpha
from .geometry import CESSNA_SPAN_M
from .io import level_rotations, match_unordered, read_tips
from .studies import write_csv


def moving_line_average_deg(alpha_deg, window: int):
    """Moving average of a line angle over ``window`` frames (doubled-angle mean, robust to the +-90 wrap).

    Parameters
    ----------
    alpha_deg : (N,) ndarray
        Line angles in degrees; NaN marks a frame without an estimate.
    window : int

    Returns
    -------
    avg_deg : (N - window + 1,) ndarray
    full : (N - window + 1,) bool ndarray
        Windows in which every frame had an estimate.
    """
    ang = np.radians(2 * np.asarray(alpha_deg, dtype=np.float64))
    ok = np.isfinite(ang)
    k = np.ones(window)
    c = np.convolve(np.where(ok, np.cos(ang), 0), k, "valid")
    s = np.convolve(np.where(ok, np.sin(ang), 0), k, "valid")
    full = np.convolve(ok.astype(float), k, "valid") == window
    return np.degrees(np.arctan2(s, c)) / 2, full

__all__ = ["BOOKLET_13", "Study13Options", "bin_table", "evaluate_dataset", "rounding_bound_frames", "run_study13",
           "time_average_encounter", "time_average_study"]

log = logging.getLogger(__name__)

BOOKLET_13 = {
    "expert": "the accuracy can be close to the theoretical value with wingtip points selected by a human "
              "expert and extracted with a simple algorithm on rendered images",
    "auto": "in the mid-range the performance of this really simple algorithm is almost the same as the "
            "performance of the human expert (close to the theoretical limit)",
    "tail": "when the intruder had been rotated with 80 deg and with -80 deg angles, the error of the estimation "
            "is bigger, because the simple algorithm could not distinguish between the pixels of the wing and "
            "the pixels of the tail",
    "average": "on real videos with a simple time average the noise introduced by the wind can be filtered out",
}


@dataclass(frozen=True, kw_only=True)
class Study13Options:
    """Options of the 1.3 study.

    Parameters
    ----------
    quick : bool
        Fewer synthetic frames.
    seed : int
    bin_deg : float
        Width of the alpha bins.
    mid_range_deg : float
        |alpha| limit of the "mid-range".
    """

    quick: bool = False
    seed: int = 0
    bin_deg: float = 10.0
    mid_range_deg: float = 60.0

    def __post_init__(self):
        if not self.bin_deg > 0 or not 0 < self.mid_range_deg < 90:
            raise ValueError(f"bin_deg, mid_range_deg: {self.bin_deg!r}, {self.mid_range_deg!r}; expected "
                             "bin_deg > 0 and 0 < mid_range_deg < 90")


def evaluate_dataset(ds, *, labels=(), auto: pd.DataFrame | None = None, extract=True) -> pd.DataFrame:
    """Per-frame alpha errors from every tip source of one dataset.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    labels : sequence of label CSV paths
    auto : DataFrame or None
        A :func:`.tables.wingtips_table` result; computed when None and ``extract``.

    Returns
    -------
    DataFrame: frame, alpha_true_deg, elevation_deg, span_px, err_<source>_deg for sources ``gt_exact``,
    ``gt_rounded`` (the 1.2 rounding bound of that frame), ``auto``, ``auto_subpix`` and
    ``labels_<annotator>``; tip errors ``tip_err_{a,b}_px`` and ``tip_err_sub_{a,b}_px``; ``auto_reason``.
    """
    from .tables import wingtips_table

    gt = ds.groundtruth
    need = ["frame", "left_u", "left_v", "right_u", "right_v", "centroid_u", "centroid_v", "alpha_true_deg"]
    missing = [c for c in need if c not in gt.columns]
    if missing:
        raise ValueError(f"{ds.root}: groundtruth.csv lacks {missing} (not an intruder dataset?)")
    frames = gt["frame"].to_numpy()
    L = gt[["left_u", "left_v"]].to_numpy(float)
    Rt = gt[["right_u", "right_v"]].to_numpy(float)
    C = gt[["centroid_u", "centroid_v"]].to_numpy(float)
    truth = gt["alpha_true_deg"].to_numpy(float)
    Rl = level_rotations(ds, frames)
    K = ds.K

    def err(a, b, c=None):
        r = estimate_alpha(a, b, c, K, R_level_from_cam=Rl)
        return fold_line_angle_deg(r.alpha_deg - truth), r

    out = pd.DataFrame({"frame": frames, "alpha_true_deg": truth})
    for c in ("elevation_deg", "azimuth_deg", "range_m", "span_px", "background"):
        if c in gt.columns:
            out[c] = gt[c].to_numpy()
    out["err_gt_exact_deg"], _ = err(L, Rt, C)
    out["err_gt_rounded_deg"], _ = err(measure(L, "rounded"), measure(Rt, "rounded"), measure(C, "rounded"))
    out["bound_mean_abs_deg"] = rounding_bound_frames(L, Rt, C, K, truth, R_level_from_cam=Rl)
    if auto is None and extract:
        auto = wingtips_table(ds, frames)
    if auto is not None:
        a = auto.set_index("frame").reindex(frames)
        ok = a["ok"].astype(bool).to_numpy()
        for tag, cols in (("auto", ("left_u", "left_v", "right_u", "right_v")),
                          ("auto_subpix", ("alt_left_u", "alt_left_v", "alt_right_u", "alt_right_v"))):
            if tag == "auto_subpix" and (a["variant"] == "subpixel").all():
                tag = "auto_extreme"
            A = a[[cols[0], cols[1]]].to_numpy(float)
            B = a[[cols[2], cols[3]]].to_numpy(float)
            A = np.where(ok[:, None], A, np.nan)
            e, _ = err(A, B)
            out[f"err_{tag}_deg"] = e
            ea, eb = match_unordered(A, B, L, Rt)
            suffix = "" if tag == "auto" else "_sub"
            out[f"tip_err{suffix}_a_px"], out[f"tip_err{suffix}_b_px"] = ea, eb
        out["auto_reason"] = a["reason"].to_numpy()
    for p in labels:
        t = read_tips(p, ds)
        tt = t.set_index("frame").reindex(frames)
        A = np.where(tt["valid"].fillna(False).to_numpy(bool)[:, None], tt[["left_u", "left_v"]].to_numpy(float), np.nan)
        e, _ = err(A, tt[["right_u", "right_v"]].to_numpy(float))
        name = str(t["source"].iloc[0]).replace("labels:", "") if len(t) else Path(p).stem
        out[f"err_labels_{name}_deg"] = e
    return out


def rounding_bound_frames(L, R, C, K, truth_deg, *, R_level_from_cam=None, phases: int = 64, seed: int = 0):
    """Per frame: the 1.2 rounding bound, mean |alpha error| of rounded tips over random pixel-grid phases.

    The pixel grid is shifted by a random (du, dv) in [-0.5, 0.5)^2 (the principal point moves with it),
    the three points rounded on that grid: the expectation over phases of one frame's rounding error.

    Returns
    -------
    (N,) ndarray, degrees
    """
    rng = np.random.default_rng(seed)
    acc = np.zeros(len(truth_deg))
    cnt = np.zeros(len(truth_deg))
    for d in rng.uniform(-0.5, 0.5, (phases, 2)):
        Kd = np.array(K, dtype=np.float64)
        Kd[0, 2] += d[0]
        Kd[1, 2] += d[1]
        r = estimate_alpha(np.round(L + d), np.round(R + d), np.round(C + d), Kd, R_level_from_cam=R_level_from_cam)
        e = np.abs(fold_line_angle_deg(r.alpha_deg - truth_deg))
        ok = np.isfinite(e)
        acc[ok] += e[ok]
        cnt[ok] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, acc / cnt, np.nan)


def bin_table(frames: pd.DataFrame, opts: Study13Options) -> pd.DataFrame:
    """Per alpha bin: n, tip error median/p90 (both tips as samples), median |alpha error| per source.

    ``ratio_auto_to_bound`` is the median |alpha error| from automatic tips over the mean rounding bound
    of the bin's frames (:func:`rounding_bound_frames`).
    """
    b = opts.bin_deg
    bins = np.round(frames["alpha_true_deg"].to_numpy() / b) * b
    rows = []
    err_cols = [c for c in frames.columns if c.startswith("err_") and c.endswith("_deg")]
    for v in np.unique(bins):
        g = frames[bins == v]
        row = {"alpha_bin_deg": v, "n_frames": len(g)}
        for pre in ("tip_err", "tip_err_sub"):
            if f"{pre}_a_px" in g.columns:
                e = np.concatenate([g[f"{pre}_a_px"], g[f"{pre}_b_px"]])
                e = e[np.isfinite(e)]
                tag = "auto" if pre == "tip_err" else "auto_subpix"
                row[f"tip_err_{tag}_median_px"] = np.median(e) if len(e) else np.nan
                row[f"tip_err_{tag}_p90_px"] = np.percentile(e, 90) if len(e) else np.nan
        for c in err_cols:
            e = np.abs(g[c].to_numpy(float))
            e = e[np.isfinite(e)]
            src = c[4:-4]
            row[f"alpha_err_{src}_median_deg"] = np.median(e) if len(e) else np.nan
            row[f"{src}_estimable"] = len(e) / len(g)
        if "bound_mean_abs_deg" in g.columns:
            row["rounding_bound_mean_deg"] = float(np.nanmean(g["bound_mean_abs_deg"]))
        if "alpha_err_auto_median_deg" in row:
            bnd = row.get("rounding_bound_mean_deg", row["alpha_err_gt_rounded_median_deg"])
            row["ratio_auto_to_bound"] = row["alpha_err_auto_median_deg"] / bnd if bnd > 0 else np.nan
            if "alpha_err_auto_subpix_median_deg" in row:
                row["ratio_auto_subpix_to_bound"] = row["alpha_err_auto_subpix_median_deg"] / bnd if bnd > 0 else np.nan
        if "auto_reason" in g.columns:
            row["auto_ok_fraction"] = float((g["auto_reason"] == "ok").mean())
        rows.append(row)
    return pd.DataFrame(rows)


def time_average_study(opts: Study13Options, *, alpha_deg=30.0, rate_hz=25.0, duration_s=None,
                       jitter_deg=(2.0, 2.0, 2.0), tau_s=0.2, windows=(1, 5, 10, 25, 50),
                       range_m=(400.0, 200.0), elevation_deg=10.0) -> pd.DataFrame:
    """alpha on an encounter sequence with attitude jitter (wind), and its moving averages [reconstructed].

    The intruder flies straight and level towards the camera over ``range_m`` (forward distance) at
    ``elevation_deg``, azimuth 5 deg (the booklet's case is a fixed model airplane in wind, so close
    range); its roll, pitch and yaw carry a first-order Gauss-Markov jitter (std ``jitter_deg``, time
    constant ``tau_s``). Tips are projected through hd1080_50, exact and rounded.

    Returns
    -------
    DataFrame: window_frames, window_s, rms_error_deg, mean_error_deg, std_error_deg, n.
    """
    rng = np.random.default_rng(opts.seed)
    cam = preset("hd1080_50")
    dur = duration_s or (10.0 if opts.quick else 40.0)
    n = int(dur * rate_hz)
    t = np.arange(n) / rate_hz
    dist = np.linspace(range_m[0], range_m[1], n)
    el, az = np.radians(elevation_deg), np.radians(5.0)
    los = np.array([np.cos(el) * np.sin(az), -np.sin(el), np.cos(el) * np.cos(az)])
    mid = los[None, :] * (dist / (np.cos(el) * np.cos(az)))[:, None]
    a = np.exp(-1.0 / (rate_hz * tau_s))
    jit = np.zeros((n, 3))
    sd = np.radians(np.asarray(jitter_deg, float))
    jit[0] = rng.normal(0, sd)
    for k in range(1, n):
        jit[k] = a * jit[k - 1] + np.sqrt(1 - a * a) * rng.normal(0, sd)
    # body axes in the level camera frame: nominal wing along (cos a, 0, sin a), down = +y
    al = np.radians(alpha_deg)
    y_b = np.array([np.cos(al), 0.0, np.sin(al)])
    z_b = np.array([0.0, 1.0, 0.0])
    R0 = np.stack([np.cross(y_b, z_b), y_b, z_b], 1)
    Rj = R0 @ rot_z(jit[:, 2]) @ rot_y(jit[:, 1]) @ rot_x(jit[:, 0])
    half = np.array([0.0, CESSNA_SPAN_M / 2, 0.0])
    tip_r = mid + np.einsum("nij,j->ni", Rj, half)
    tip_l = mid - np.einsum("nij,j->ni", Rj, half)
    rows = []
    series = {}
    for cond in ("exact", "rounded"):
        uvr, uvl, uvc = (measure(cam.project(p).uv, cond) for p in (tip_r, tip_l, mid))
        alpha = estimate_alpha(uvr, uvl, uvc, cam.K).alpha_deg
        series[cond] = alpha
        for w in windows:
            avg, full = moving_line_average_deg(alpha, w)
            e = fold_line_angle_deg(avg - alpha_deg)[full]
            rows.append({"condition": cond, "window_frames": w, "window_s": w / rate_hz,
                         "rms_error_deg": float(np.sqrt(np.mean(e ** 2))), "mean_error_deg": float(np.mean(e)),
                         "std_error_deg": float(np.std(e)), "n": len(e),
                         "jitter_deg": "/".join(f"{j:g}" for j in jitter_deg), "rate_hz": rate_hz,
                         "range_m": f"{range_m[0]:g}->{range_m[1]:g}", "elevation_deg": elevation_deg})
    alpha = series["rounded"]
    df = pd.DataFrame(rows)
    df.attrs["series"] = pd.DataFrame({"t_s": t, "alpha_deg": alpha, "distance_m": dist})
    return df


def _synthetic_sweep(root: Path, opts: Study13Options) -> Path:
    from .synth import write_synthetic_dataset

    alphas = [-80, -30, 0, 30, 60, 80] if opts.quick else list(range(-80, 81, 10))
    per = 1 if opts.quick else 6
    rng = np.random.default_rng(opts.seed)
    cases = []
    for a in alphas:
        for k in range(per):
            cases.append({"alpha_deg": float(a), "distance_m": float(rng.uniform(600, 1000)),
                          "elevation_deg": float(rng.uniform(4, 10)), "azimuth_deg": float(rng.uniform(-15, 15)),
                          "background": "sky" if (k + len(cases)) % 2 == 0 else "terrain", "seed": len(cases)})
    cam = preset("hd1080_50")
    return write_synthetic_dataset(root, cam, cases, name="synthetic-sweep")


def _plots(out: Path, bins: pd.DataFrame, ta: pd.DataFrame, tag: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for c in bins.columns:
        if c.startswith("alpha_err_") and c.endswith("_median_deg"):
            ax[0].plot(bins["alpha_bin_deg"], bins[c], marker="o", label=c[10:-11])
    ax[0].set(yscale="log", xlabel="alpha_true (deg)", ylabel="median |alpha error| (deg)", title=f"1.3 {tag}")
    ax[0].legend(fontsize=7)
    for c in ("tip_err_auto_median_px", "tip_err_auto_p90_px", "tip_err_auto_subpix_median_px"):
        if c in bins.columns:
            ax[1].plot(bins["alpha_bin_deg"], bins[c], marker="o", label=c[8:])
    ax[1].axhline(1.0, color="k", lw=0.5, ls="--")
    ax[1].set(xlabel="alpha_true (deg)", ylabel="tip error (px)", yscale="log", title="automatic tips")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"fig_1_3_{tag}.png", dpi=110)
    plt.close(fig)
    s = ta.attrs.get("series")
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))
    if s is not None:
        ax[0].plot(s["t_s"], s["alpha_deg"], ".", ms=2, label="per frame")
        a = np.radians(2 * s["alpha_deg"].to_numpy())
        w = 25
        c = np.convolve(np.cos(a), np.ones(w) / w, "same")
        sn = np.convolve(np.sin(a), np.ones(w) / w, "same")
        ax[0].plot(s["t_s"], np.degrees(np.arctan2(sn, c)) / 2, label=f"moving average ({w})")
        if "alpha_flight_deg" in s.columns:
            ax[0].plot(s["t_s"], s["alpha_flight_deg"], "k--", lw=0.8, label="flight direction (no jitter)")
        ax[0].set(xlabel="t (s)", ylabel="alpha (deg)", title="1.3 wind jitter on an encounter")
        ax[0].legend(fontsize=7)
    for cond, g in ta.groupby("condition"):
        ax[1].plot(g["window_s"], g["rms_error_deg"], marker="o", label=cond)
    ax[1].legend(fontsize=7)
    ax[1].set(xlabel="averaging window (s)", ylabel="RMS alpha error (deg)", xscale="log")
    fig.tight_layout()
    fig.savefig(out / "fig_1_3_time_average.png", dpi=110)
    plt.close(fig)


def run_study13(out_dir, opts: Study13Options | None = None, *, datasets=(), labels=(), plots=True) -> dict:
    """Run the 1.3 study; a synthetic (box-model) sweep replaces ``datasets`` when none is given."""
    from vsaa.dataset import Dataset

    opts = opts or Study13Options()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    srcs = list(datasets) or [_synthetic_sweep(out / "synthetic_sweep", opts)]
    synthetic = not datasets
    all_frames = []
    for d in srcs:
        ds = Dataset.open(d)
        f = evaluate_dataset(ds, labels=labels)
        f.insert(0, "dataset", ds.dataset_id)
        all_frames.append(f)
    frames = pd.concat(all_frames, ignore_index=True)
    bins = bin_table(frames, opts)
    ta_j = time_average_encounter(opts)
    ta_0 = time_average_encounter(opts, jitter_deg=0.0)
    series = ta_j.attrs.pop("series")
    ta_0.attrs.clear()
    ta = pd.concat([ta_j, ta_0], ignore_index=True)
    ta.attrs["series"] = series
    bins["booklet"] = BOOKLET_13["auto"] + "; " + BOOKLET_13["tail"]
    ta["booklet"] = BOOKLET_13["average"]
    tables = {"table_1_3_frames": frames, "table_1_3_bins": bins, "table_1_3_time_average": ta}
    for name, df in tables.items():
        write_csv(df, out / f"{name}.csv")
    src_note = "synthetic frames (assets.cessna172 mesh silhouette, not Blender)" if synthetic else f"{len(srcs)} rendered dataset(s)"
    mid = bins[np.abs(bins.alpha_bin_deg) <= opts.mid_range_deg]
    tail = bins[np.abs(bins.alpha_bin_deg) >= 75]
    rows = []
    if "ratio_auto_to_bound" in bins.columns:
        rows.append({"claim": "1.3 automatic (mid-range)", "booklet": BOOKLET_13["auto"],
                     "ours": f"{src_note}: |alpha| <= {opts.mid_range_deg:g}: tip error median "
                             f"{np.nanmedian(mid.tip_err_auto_median_px):.2f} px (bins {mid.tip_err_auto_median_px.min():.2f}-"
                             f"{mid.tip_err_auto_median_px.max():.2f}), alpha error / rounding bound median "
                             f"{np.nanmedian(mid.ratio_auto_to_bound):.2f} (sub-pixel variant "
                             f"{np.nanmedian(mid.get('ratio_auto_subpix_to_bound', np.nan)):.2f})",
                     "value": float(np.nanmedian(mid.ratio_auto_to_bound)), "unit": "ratio", "agrees": None})
        if len(tail):
            rows.append({"claim": "1.3 tail at +-80", "booklet": BOOKLET_13["tail"],
                         "ours": f"tip error median {np.nanmedian(tail.tip_err_auto_median_px):.1f} px at |alpha| >= 75 vs "
                                 f"{np.nanmedian(mid.tip_err_auto_median_px):.2f} px in mid-range; alpha error "
                                 f"{np.nanmedian(tail.alpha_err_auto_median_deg):.1f} deg vs rounding bound "
                                 f"{np.nanmedian(tail.rounding_bound_mean_deg):.1f} deg",
                         "value": float(np.nanmedian(tail.tip_err_auto_median_px)), "unit": "px",
                         "agrees": bool(np.nanmedian(tail.tip_err_auto_median_px) > np.nanmedian(mid.tip_err_auto_median_px))})
    lab_cols = [c for c in bins.columns if c.startswith("alpha_err_labels_")]
    for c in lab_cols:
        r = np.nanmedian(mid[c] / mid["rounding_bound_mean_deg"])
        rows.append({"claim": f"1.3 expert ({c[17:-11]})", "booklet": BOOKLET_13["expert"],
                     "ours": f"labelled tips, |alpha| <= {opts.mid_range_deg:g}: alpha error / rounding bound median "
                             f"{r:.2f}", "value": float(r), "unit": "ratio", "agrees": None})
    if not lab_cols:
        rows.append({"claim": "1.3 expert", "booklet": BOOKLET_13["expert"],
                     "ours": "no label CSV given (pass --labels)", "value": np.nan, "unit": "", "agrees": None})
    tr = ta[ta.condition == "rounded"]
    t0 = ta[ta.condition == "rounded, no jitter"]
    floor = t0.loc[t0.window_frames == t0.window_frames.max(), "rms_error_deg"].iloc[0]
    r1 = tr.loc[tr.window_frames == tr.window_frames.min(), "rms_error_deg"].iloc[0]
    rN = tr.loc[tr.window_frames == tr.window_frames.max(), "rms_error_deg"].iloc[0]
    rows.append({"claim": "1.3 time average", "booklet": BOOKLET_13["average"],
                 "ours": f"encounter from vsaa.paths (sinusoidal own path, intruder from {ta.range_m.iloc[0]:g} m, elevation "
                         f"{ta.elevation_deg.iloc[0]:g} deg, {ta.rate_hz.iloc[0]:g} Hz), attitude jitter "
                         f"{ta.jitter_deg.iloc[0]} deg, rounded pixels: RMS alpha error {r1:.2f} deg per frame -> "
                         f"{rN:.2f} deg with a {ta.window_s.max():g} s moving average (no-jitter floor {floor:.2f} deg)",
                 "value": float(rN / r1), "unit": "ratio", "agrees": bool(rN < r1)})
    summary = pd.DataFrame(rows)
    write_csv(summary, out / "summary_1_3.csv")
    tables["summary_1_3"] = summary
    if plots:
        _plots(out, bins, ta, "synthetic" if synthetic else "rendered")
    return tables


def time_average_encounter(opts: Study13Options, *, jitter_deg: float = 2.0, jitter_tau_s: float = 0.1,
                           step: int = 4, windows=(1, 5, 10, 25, 50), range_m: float = 300.0,
                           elevation_deg: float = 10.0, rel_heading_deg: float = 20.0) -> pd.DataFrame:
    """Time averaging on an encounter built with the project's models (``vsaa.paths``, ``vsaa.groundtruth``).

    Own aircraft on the default sinusoidal path (banking: the rays are derotated with its attitude),
    intruder from :func:`vsaa.paths.encounter_from_geometry` with ``attitude_jitter_deg`` Gauss-Markov
    jitter (the booklet's "fixed model airplane in wind"). Every ``step``-th 100 Hz sample is a frame;
    tips from the ground-truth model, rounded; alpha from each frame and from moving averages
    (doubled-angle mean) against the *un-jittered* wing direction (the flight direction, what averaging
    should recover).

    Returns
    -------
    DataFrame: condition, window_frames, window_s, rms_error_deg, mean_error_deg, std_error_deg, n.
    """
    from vsaa.aircraft import CESSNA172
    from vsaa.conventions import RigidTransform, world_from_body_rotation
    from vsaa.groundtruth import intruder_geometry
    from vsaa.paths import OwnPathOptions, encounter_from_geometry, own_trajectory

    from .alpha import level_from_cam_rotation

    cam = preset("hd1080_50")
    dur = 10.0 if opts.quick else 30.0
    own = own_trajectory(OwnPathOptions(duration_s=dur, seed=opts.seed))
    kw = {"range_m": range_m, "azimuth_deg": 5.0, "elevation_deg": elevation_deg,
          "rel_heading_deg": rel_heading_deg, "speed_mps": 30.0}
    intr = encounter_from_geometry(own, attitude_jitter_deg=jitter_deg, jitter_tau_s=jitter_tau_s, seed=opts.seed, **kw)
    idx = np.arange(0, len(own), step)
    rows_uv, truth_level, R_lc = [], [], []
    for i in idx:
        cw = own.cam_from_world(int(i))
        wb = intr.world_from_body(int(i))
        g = intruder_geometry(cw, wb, cam, CESSNA172)
        # the un-jittered wing: same position, heading of the flight path, wings level
        wb0 = RigidTransform(world_from_body_rotation(0.0, 0.0, np.arctan2(*intr.vel_ned_mps[int(i), 1::-1])), wb.t)
        truth_level.append(intruder_geometry(cw, wb0, cam, CESSNA172)["alpha_true_deg"])
        rows_uv.append([g["left_u"], g["left_v"], g["right_u"], g["right_v"], g["centroid_u"], g["centroid_v"]])
        R_lc.append(level_from_cam_rotation(cw.R.T))
    uv = np.asarray(rows_uv)
    truth = np.asarray(truth_level)
    R_lc = np.asarray(R_lc)
    rate = own.t_s.size / (own.t_s[-1] - own.t_s[0] + own.t_s[1] - own.t_s[0]) / step
    out = []
    series = {}
    for cond in ("exact", "rounded"):
        m = measure(uv.reshape(-1, 2), cond).reshape(-1, 6)
        label = cond + (", no jitter" if jitter_deg == 0 else "")
        alpha = estimate_alpha(m[:, 0:2], m[:, 2:4], m[:, 4:6], cam.K, R_level_from_cam=R_lc).alpha_deg
        series[cond] = alpha
        for w in windows:
            avg, full = moving_line_average_deg(alpha, w)
            ref, _ = moving_line_average_deg(truth, w)
            e = fold_line_angle_deg(avg - ref)[full]
            out.append({"condition": label, "window_frames": w, "window_s": w / rate,
                        "rms_error_deg": float(np.sqrt(np.mean(e ** 2))), "mean_error_deg": float(np.mean(e)),
                        "std_error_deg": float(np.std(e)), "n": len(e), "jitter_deg": f"{jitter_deg:g}",
                        "rate_hz": rate, "range_m": range_m, "elevation_deg": elevation_deg,
                        "model": "vsaa.paths sinusoidal own path + encounter_from_geometry"})
    df = pd.DataFrame(out)
    df.attrs["series"] = pd.DataFrame({"t_s": own.t_s[idx], "alpha_deg": series["rounded"],
                                       "alpha_exact_deg": series["exact"], "alpha_flight_deg": truth})
    return df
