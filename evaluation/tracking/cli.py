"""``vsaa track`` and ``vsaa track-study``: the intruder EKF on a dataset, and its Monte Carlo study."""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
from pathlib import Path

import numpy as np
import pandas as pd

log = logging.getLogger("vsaa.track")

OUTPUT_COLUMNS = ["frame", "t_s", "n_m", "e_m", "d_m", "vn_mps", "ve_mps", "vd_mps", "range_m", "range_sigma_m",
                  "tcpa_s", "miss_m", "p_nmac", "alert", "nis", "status", "mono_ttc_s", "mono_tcpa_s",
                  "mono_dcpa_over_b"]
TRUTH_COLUMNS = ["true_n_m", "true_e_m", "true_d_m", "true_vn_mps", "true_ve_mps", "true_vd_mps", "true_range_m",
                 "true_tcpa_s", "true_miss_m", "range_err_m", "range_err_pct", "pos_err_m", "nees"]


#: `vsaa track --filter manual`'s own settings and their defaults (None in the parser: with the default
#: ``--filter tuned`` giving one of them is refused by name, since the tuned filter sets them all).
MANUAL_DEFAULTS = {"use_alpha": False, "size_model": "range", "attitude_sigma_deg": 1.0, "wingspan_m": 11.0,
                   "wingspan_sigma_m": 0.0, "accel_psd": 0.5, "sigma_uv_px": 0.5, "sigma_size_px": 0.5,
                   "alert_p": 0.3, "alert_persistence_s": 1.0}


def _add_filter_options(p):
    g = p.add_argument_group("filter (--filter manual only)")
    g.add_argument("--wingspan-m", type=float, default=None, help="intruder wingspan b (default 11.0, Cessna 172)")
    g.add_argument("--wingspan-sigma-m", type=float, default=None,
                   help="> 0 estimates b as a state with this prior sigma (default 0: b known)")
    g.add_argument("--accel-psd", type=float, default=None, help="white-noise acceleration PSD q, m^2/s^3 (0.5)")
    g.add_argument("--sigma-uv-px", type=float, default=None, help="centroid pixel sigma (0.5)")
    g.add_argument("--sigma-size-px", type=float, default=None, help="size sigma, px (0.5)")
    g.add_argument("--alert-p", type=float, default=None, help="alert when p_nmac >= this (0.3) ...")
    g.add_argument("--alert-persistence-s", type=float, default=None, help="... for at least this long, s (1.0)")
    g = p.add_argument_group("risk")
    g.add_argument("--horizon-s", type=float, default=30.0, help="NMAC look-ahead horizon, s (30)")
    g.add_argument("--samples", type=int, default=2000, help="Monte Carlo samples per step for p_nmac (2000)")
    g.add_argument("--mono-window-s", type=float, default=2.0,
                   help="sliding window of the size-free monocular TTC/CPA fit (Bauer et al.), s (2.0)")


def register(subparsers, parents):
    p = subparsers.add_parser(
        "track", parents=parents, help="track the intruder with the EKF and assess the collision risk",
        description="Run the intruder EKF (SPEC §7.3) on a dataset's measurements and write one row per frame "
                    "(state, range and its sigma, time to CPA, miss distance, p_nmac, alert, NIS; truth and "
                    "errors when the dataset has intruder ground truth). A JSON sidecar beside --out records "
                    "the measurement source, options and alert thresholds.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (SPEC §5)")
    p.add_argument("--measurements", metavar="FILE.csv", default=None,
                   help="measurement CSV: frame, t_s, centroid_u, centroid_v, size_px (empty = missed); "
                        "default: automatic wingtip extraction on the frames")
    p.add_argument("--source", choices=["auto", "frames", "groundtruth"], default="auto",
                   help="without --measurements: 'frames' = automatic extraction, 'groundtruth' = "
                        "ground-truth tips rounded; 'auto' (default) uses frames when the dataset has them")
    p.add_argument("--detections", default=None, metavar="FILE.csv",
                   help="with --source frames/auto: take each frame's region of interest from a `vsaa detect` "
                        "file (its best declared detection); a frame without one is a missed measurement")
    p.add_argument("--filter", choices=["tuned", "manual"], default="tuned",
                   help="'tuned' (default): the filter `vsaa track-benchmark` chose on the suite's tune encounters "
                        "and reports (wing size model with alpha, wingspan as a state, one process noise for every "
                        "intruder, the tips' rounding noise for ground-truth tips or the detection chain's measured "
                        "noise for automatic ones and for --measurements files, the alert rule chosen for that "
                        "source; evaluation.tracking.encounters.TUNED_SETTINGS); 'manual': the options below (a "
                        "file's alpha_deg column is read by --filter manual --use-alpha only)")
    p.add_argument("--use-alpha", action="store_true", default=None,
                   help="(--filter manual) use alpha (the file's alpha_deg column, or computed from the extracted / "
                        "ground-truth tips) for the velocity prior and as a measurement")
    p.add_argument("--size-model", default=None, choices=["range", "wing", "wing_alpha"],
                   help="(--filter manual) size model: fx b / range (default, SPEC 7.3); 'wing': the projected wing "
                        "perpendicular to the track's heading, informed by alpha with its own sigma and blended with "
                        "fx b / range while the heading is unknown (issue 14); 'wing_alpha': the wing direction "
                        "from each alpha taken as exact (issue 6, for comparison)")
    p.add_argument("--attitude-sigma-deg", type=float, default=None,
                   help="(--filter manual) intruder roll/yaw jitter assumed by alpha's noise model, deg (1.0)")
    _add_filter_options(p)
    p.set_defaults(func=run)

    p = subparsers.add_parser(
        "track-study", parents=parents, help="Monte Carlo study of the tracking EKF on simulated encounters",
        description="Simulated head-on, crossing and overtaking encounters (hits and near misses): NEES/NIS "
                    "consistency, range error vs time to CPA, first correct alert. Writes CSV and PNG files "
                    "into --out (default reports/tracking).")
    p.add_argument("--quick", action="store_true", help="few runs, few samples (seconds; used by the tests)")
    p.add_argument("--runs", type=int, default=None, help="runs per encounter (default 50, quick 4)")
    p.add_argument("--condition", default="subpixel",
                   choices=["exact", "subpixel", "rounded", "rounded_noisy"], help="pixel condition (subpixel)")
    p.add_argument("--size-source", default="model", choices=["model", "wingtips"],
                   help="simulated size: the filter's model fx b / range (default) or the wingtip span")
    p.add_argument("--size-model", default="range", choices=["range", "wing", "wing_alpha"],
                   help="the filter's size model: fx b / range (default), 'wing' (heading from the track and "
                        "alpha, issue 14) or 'wing_alpha' (direction from each alpha as exact)")
    p.add_argument("--workers", type=int, default=1, help="encounters in N local processes (Dask LocalCluster)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run the encounters on a Dask scheduler")
    p.set_defaults(func=run_study)

    p = subparsers.add_parser(
        "track-benchmark", parents=parents, help="encounter-level tracking and alert evaluation on a suite",
        description="For every encounter of SUITE (a suite TOML or a folder with suite.toml, docs/suite_format.md): "
                    "range / time-to-CPA / miss-distance errors per range bin, NEES/NIS consistency and the alert "
                    "outcome (NMAC: alert due >= 12.5 s before CPA; otherwise none) per measurement source: "
                    "ground-truth tips rounded to pixels (plain and wing size model; no render needed), the "
                    "size-free method of Bauer et al. (2019), and automatic measurements where --bench-dir "
                    "holds rendered frames or detections. Alert thresholds are chosen on role=tune encounters "
                    "and reported on tune and judge. Writes tracking.md, CSV tables and PNGs into --out "
                    "(default reports/tracking-suite).")
    p.add_argument("suite", metavar="SUITE", help="suite TOML file or folder holding suite.toml")
    p.add_argument("--bench-dir", default=None, metavar="DIR",
                   help="a `vsaa benchmark` output folder (datasets/<name>/frames, detections/<method>/<name>.csv)")
    p.add_argument("--runs", type=int, default=10, help="Monte Carlo seeds per encounter, ground-truth sources (10)")
    p.add_argument("--quick", action="store_true", help="2 runs, 100 risk samples (the tests)")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME", help="evaluate only these encounters")
    p.add_argument("--sources", nargs="+", default=None, metavar="SRC",
                   help="measurement sources (default all: gt_tips gt_tips_wing bauer auto_tips auto_det)")
    p.add_argument("--risk-samples", type=int, default=300, help="Monte Carlo samples of p(NMAC) per step (300)")
    p.add_argument("--noise-scales", nargs="+", type=float, default=None, metavar="S",
                   help="candidate factors on the rounding sigmas, chosen on the tune encounters by ANEES "
                        "(default: the built-in 1)")
    p.add_argument("--no-extend", action="store_true",
                   help="ground-truth sources use the scenario's frames only (default: extended to CPA - 1 s)")
    p.add_argument("--wingspan-m", type=float, default=11.0,
                   help="the trackers' prior wingspan (default 11.0, the published Cessna 172 figure; 11.27 = the "
                        "c172p mesh's, to see what the prior's bias costs)")
    p.add_argument("--rounding-model", choices=["tips", "centroid"], default="tips",
                   help="frame-to-frame correlation of the pixel rounding: 'tips' (default; the two tips' sawtooth "
                        "correlation) or 'centroid' (the earlier model, the centroid's own motion)")
    p.add_argument("--wingspan-models", nargs="+", choices=["consider", "state"], default=None, metavar="M",
                   help="candidate wingspan models, chosen with the noise scale on the tune encounters: 'consider' "
                        "(a Schmidt consider parameter, never updated) and/or 'state' (estimated; its sigma shrinks "
                        "where own manoeuvres make the range observable). Default: state only (the tune choice)")
    p.add_argument("--size-noise-models", nargs="+", choices=["relative", "attitude"], default=None, metavar="M",
                   help="candidate size-noise models, chosen likewise: 'relative' (a flat 2 %% of the span) and/or "
                        "'attitude' (the span's first-order change under the intruder's roll / yaw jitter at the "
                        "tracked geometry). Default: attitude only (the tune choice; relative with --rounding-model centroid)")
    p.add_argument("--accel-psd-floor", nargs="+", type=float, default=None, metavar="Q",
                   help="candidate floors of the filter's white-acceleration PSD (m^2/s^3, > 0; under it the "
                        "scenario's own intruder noise), chosen likewise on the tune encounters. Default: the "
                        "built-in 1e-5 (chosen so on 2026-12-24)")
    p.add_argument("--accel-psd-manoeuvre", type=float, default=None, metavar="Q",
                   help="with --process-noise imm: the manoeuvring model's PSD (m^2/s^3; default 0.0025); "
                        "--accel-psd-floor then offers the quiet model's")
    p.add_argument("--process-noise", choices=["scenario", "fixed", "imm"], default=None,
                   help="'fixed' (the tune choice, TUNED_SETTINGS): the filter's acceleration PSD is "
                        "--accel-psd-floor itself for every encounter, the scenario's own intruder noise never read "
                        "(one setting, as in flight); --accel-psd-floor then offers the candidate PSDs. 'scenario': "
                        "each scenario's own intruder noise over the floor (a filter matched to each truth); "
                        "'imm': an interacting multiple model of a quiet (--accel-psd-floor) and a manoeuvring "
                        "(--accel-psd-manoeuvre) filter")
    p.add_argument("--no-random-prior", action="store_true",
                   help="skip the textbook Monte Carlo consistency test (each run's prior wingspan and intruder "
                        "velocity drawn around the truth); default: run it, report its ANEES beside the deployed "
                        "prior's and choose the filter settings by it")
    p.add_argument("--auto-noise", choices=["chain", "tips"], default="chain",
                   help="measurement noise the tracker assumes for the automatic sources: 'chain' (default; the "
                        "automatic chain's own, measured on tune encounters: evaluation/detection/chain_noise.json) "
                        "or 'tips' (the rounded ground-truth tips' model, as before, to compare)")
    p.add_argument("--auto-noise-scales", nargs="+", type=float, default=None, metavar="K",
                   help="candidate inflations of the chain's measured noise for the automatic sources (every sigma "
                        "x K, > 0), chosen on the tune encounters' auto_det ANEES (needs --bench-dir; after the "
                        "settings above). Default: the tune choice (TUNED_SETTINGS)")
    p.add_argument("--auto-noise-method", default="sense", metavar="METHOD",
                   help="the detector whose auto_det chain chooses --auto-noise-scales (default sense, the one the "
                        "chain noise is calibrated on)")
    p.add_argument("--auto-span-scale-sigma", type=float, default=0.0, metavar="S",
                   help="the automatic sources' encounter-level relative sigma of the span's scale (the visible "
                        "fraction of the wing), flown as a wider wingspan prior, hypot(0.35 m, 11 m x S); default 0 "
                        "(none; measured, not chosen: tracking README, thirteenth pass)")
    p.add_argument("--no-aspect-noise", action="store_true",
                   help="leave out the plain size model's centroid aspect noise (the tip midpoint's offset for a "
                        "wing of unknown direction, ~1 px inside 100 m; default: on)")
    p.add_argument("--no-aspect-size-noise", action="store_true",
                   help="leave out the wing size model's foreshortening noise (its base share carries the wing's "
                        "unknown foreshortening as size noise while the heading is not known; default: on)")
    p.add_argument("--relinearise-threshold", type=float, default=1.0, metavar="D2",
                   help="with the wingspan a state: iterate the update where the plain EKF step's linearisation "
                        "error exceeds this squared Mahalanobis distance (default 1; inf = never, the fourth "
                        "pass's plain update)")
    p.add_argument("--workers", type=int, default=1, help="encounters in N local processes (Dask LocalCluster)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run the encounters on a Dask scheduler")
    p.set_defaults(func=run_track_benchmark)


def _options(args):
    from .ekf import TrackerOptions
    from .risk import RiskOptions
    topt = TrackerOptions(wingspan_m=args.wingspan_m, wingspan_sigma_m=args.wingspan_sigma_m,
                          accel_psd_m2ps3=args.accel_psd, sigma_uv_px=args.sigma_uv_px,
                          sigma_size_px=args.sigma_size_px)
    ropt = RiskOptions(horizon_s=args.horizon_s, alert_probability=args.alert_p,
                       alert_persistence_s=args.alert_persistence_s, n_samples=args.samples,
                       seed=0 if args.seed is None else int(args.seed))
    return topt, ropt


def _select_measurements(args, ds):
    from .io import measurements_from_frames, measurements_from_groundtruth, read_measurements
    if args.measurements and getattr(args, "detections", None):
        raise ValueError("--detections: not allowed with --measurements (the file already holds the measurements)")
    if args.measurements:
        return read_measurements(args.measurements), None
    frames_dir = ds.root / "frames"
    has_frames = frames_dir.is_dir() and any(frames_dir.glob("*.png"))
    if getattr(args, "detections", None) and args.source == "groundtruth":
        raise ValueError("--detections: not allowed with --source groundtruth (detections seed the extraction "
                         "on frames)")
    if args.source == "frames" or (args.source == "auto" and has_frames):
        if not has_frames:
            raise ValueError(f"--source frames: {frames_dir} has no frames; render them or use --source "
                             "groundtruth")
        if getattr(args, "detections", None):
            from evaluation.detection.chain import measurements_from_detections
            from evaluation.detection.io import read_detections
            meas, reasons = measurements_from_detections(ds, read_detections(args.detections, ds))
            missed = len(reasons) - reasons.count("ok")
            return meas, f"regions of interest from {args.detections}; {missed}/{len(reasons)} frames missed"
        try:
            return measurements_from_frames(ds), None
        except ImportError as exc:  # extraction not installed in this checkout
            note = f"automatic extraction unavailable ({exc}); fell back to ground-truth tips rounded"
            log.warning(note)
            return measurements_from_groundtruth(ds), note
    note = None
    if args.source == "auto":
        note = "the dataset has no frames: measurements are the ground-truth wingtips rounded to pixels"
        log.warning(note)
    return measurements_from_groundtruth(ds), note


def _monocular_columns(meas, R_cw, camera, window_s):
    """Size-free TTC / CPA (in wingspans) from derotated lines of sight, per frame (NaN where not ok)."""
    from .monocular import sliding_monocular_rays

    z = meas.z
    rays = np.stack([(z[:, 0] - camera.cx) / camera.fx_px, (z[:, 1] - camera.cy) / camera.fy,
                     np.ones(len(z))], -1)
    d = np.einsum("nji,nj->ni", R_cw, rays)  # R_world_from_cam = R_cam_from_world^T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    res = sliding_monocular_rays(meas.t_s, d, z[:, 2], camera.fx_px, window_s=window_s)
    return {"mono_ttc_s": [r.ttc_s for r in res], "mono_tcpa_s": [r.tcpa_s for r in res],
            "mono_dcpa_over_b": [r.dcpa_over_b for r in res]}


def _check_filter_flags(args):
    """``--filter tuned`` sets every filter and alert option itself: one given by hand is refused by name (it
    would be silently ignored otherwise); ``--filter manual`` fills the ones not given with their defaults."""
    given = [k for k in MANUAL_DEFAULTS if getattr(args, k, None) is not None]
    if args.filter == "tuned" and given:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise ValueError(f"--filter: 'tuned' sets {flags} itself; add --filter manual to choose "
                         f"{'it' if len(given) == 1 else 'them'} by hand")
    for k, v in MANUAL_DEFAULTS.items():
        if getattr(args, k, None) is None:
            setattr(args, k, v)


def _alert_rule_text(ropt) -> str:
    return (f"alert = p_nmac >= {ropt.alert_probability} for >= {ropt.alert_persistence_s} s, NMAC = horizontal < "
            f"{ropt.nmac_horizontal_m:.2f} m and |vertical| < {ropt.nmac_vertical_m:.2f} m within {ropt.horizon_s} s")


def _track_tuned(args, ds, inp, meas, idx):
    """The tracking benchmark's tuned filter (:func:`evaluation.tracking.encounters.track_measurements`):
    ground-truth tips as its ``gt_tips_wing`` source, every other measurement as its ``auto_det`` source (the
    chain's measured noise of the dataset's camera), each with the alert rule chosen for that source."""
    from .encounters import TUNED_ALERT_RULES, risk_options, track_measurements, tuned_options

    automatic = meas.source != "groundtruth_tips_rounded"
    kind = "auto_det" if automatic else "gt_tips_wing"
    p, persist = TUNED_ALERT_RULES[kind]
    o = tuned_options(runs=1, prior_draw="fixed", horizon_s=args.horizon_s, risk_samples=args.samples,
                      alert_probability=p, alert_persistence_s=persist, seed=0 if args.seed is None else int(args.seed))
    tips = None if meas.tips_uv is None else np.asarray(meas.tips_uv, float)
    res, _alpha_sigma, noise = track_measurements(meas.t_s, meas.z, tips, inp.R_cam_from_world[idx], ds.camera,
                                               inp.cam_vel_ned_mps[idx], o, automatic=automatic)
    ropt = risk_options(o)
    noise_text = (f"evaluation.detection.chain.ChainNoise of this camera (measured on the suite's tune encounters), "
                  f"sigmas x {o.auto_noise_scale_for(ds.camera):g}, its span bias taken off" if automatic else
                  "the tips' rounding to pixels and the intruder's attitude jitter (evaluation.tracking.rounding)")
    return res, {"measurement_noise": noise_text, "filter_settings": o.to_dict(), "as_benchmark_source": kind,
                 "risk_options": ropt.to_dict(), "alert_rule": _alert_rule_text(ropt),
                 "use_alpha": tips is not None, "size_model": "wing",
                 "alpha_source": ("evaluation.tracking.alpha_noise.alpha_with_sigma on the measured tips"
                                  if tips is not None else None),
                 "chain_noise": None if noise is None else dataclasses.asdict(noise)}


def _track_manual(args, ds, inp, meas, idx):
    """The filter built from the command line's own options (``--filter manual``)."""
    from .track import run_tracker

    topt, ropt = _options(args)
    need_alpha = args.use_alpha or args.size_model in ("wing", "wing_alpha")
    alpha = meas.alpha_rad
    alpha_sigma = None
    alpha_source = "file:alpha_deg" if alpha is not None else None
    if need_alpha and alpha is None:
        if meas.tips_uv is None:
            if args.size_model != "wing":
                raise ValueError("--use-alpha/--size-model wing_alpha: the measurement file has no alpha_deg "
                                 "column")
        else:
            from .alpha_noise import AlphaNoiseOptions, alpha_with_sigma
            aw = alpha_with_sigma(meas.tips_uv, inp.R_cam_from_world[idx], ds.camera.K,
                                  AlphaNoiseOptions(attitude_sigma_deg=args.attitude_sigma_deg))
            alpha, alpha_sigma = aw.alpha_rad, aw.sigma_rad
            alpha_source = ("evaluation.direction.alpha.estimate_alpha on the measured tips, sigma from "
                            "evaluation.tracking.alpha_noise")
    sigma_size = None
    measurement_noise = None
    z_track, chain_kw = meas.z, {}
    if getattr(args, "detections", None):
        # automatic tips are far noisier than ground-truth ones: the tune-measured noise of the chain
        # (evaluation/detection/README.md) keeps the filter from gating out every later, correct frame;
        # the committed calibration of the dataset's camera (evaluation/detection/chain_noise*.json)
        from evaluation.detection.chain import CHAIN_TRACKER_KEYS

        from .encounters import auto_chain_noise, tuned_options
        # inflated as the tracking benchmark chose on its tune encounters (TUNED_SETTINGS' auto_noise_scale)
        tuned = tuned_options()
        k = tuned.auto_noise_scale_for(ds.camera)
        noise = auto_chain_noise(ds.camera, tuned)
        z_track = noise.corrected_z(meas.z)   # the window's span bias taken off (the file keeps what was measured)
        kw = noise.tracker_kwargs(z_track[:, 2], topt)
        topt, sigma_size = kw["options"], kw["sigma_size_px"]
        chain_kw = {k: kw[k] for k in CHAIN_TRACKER_KEYS}   # from behind; the track confirmation
        if need_alpha:
            alpha_sigma = (kw["alpha_sigma_rad"] if alpha_sigma is None
                           else np.maximum(alpha_sigma, kw["alpha_sigma_rad"]))
        measurement_noise = ("evaluation.detection.chain.ChainNoise (measured on the suite's tune encounters of "
                             f"this camera, sigmas x {k:g})")
    res = run_tracker(meas.t_s, z_track, inp.R_cam_from_world[idx], ds.camera,
                      own_vel_ned_mps=inp.cam_vel_ned_mps[idx], alpha_rad=alpha if need_alpha else None,
                      alpha_sigma_rad=alpha_sigma if need_alpha else None, sigma_size_px=sigma_size,
                      use_alpha_init=args.use_alpha, use_alpha_update=args.use_alpha, size_model=args.size_model,
                      options=topt, risk_options=ropt, **chain_kw)
    return res, {"measurement_noise": measurement_noise, "tracker_options": topt.to_dict(),
                 "risk_options": ropt.to_dict(), "alert_rule": _alert_rule_text(ropt),
                 "use_alpha": bool(args.use_alpha), "size_model": args.size_model,
                 "alpha_source": alpha_source if need_alpha else None}


def run(args) -> int:
    from vsaa.dataset import Dataset, atomic_write_text

    from .io import dataset_inputs
    from .risk import closest_approach

    if not args.out:
        raise ValueError("--out: required for `vsaa track` (the output CSV file)")
    out = Path(args.out)
    if out.suffix.lower() != ".csv":
        raise ValueError(f"--out: {args.out!r} is not allowed; expected a .csv file name")
    from vsaa.dataset import check_output_file
    check_output_file(out)
    check_output_file(out.with_suffix(".json"), "--out (its .json sidecar)")
    _check_filter_flags(args)
    ds = Dataset.open(args.dataset)
    inp = dataset_inputs(ds)
    meas, note = _select_measurements(args, ds)
    pos = {int(f): i for i, f in enumerate(inp.frame)}
    unknown = [int(f) for f in meas.frame if int(f) not in pos]
    if unknown:
        raise ValueError(f"measurements: frames {unknown[:5]} are not in dataset {ds.root} (frames "
                         f"{int(inp.frame[0])}..{int(inp.frame[-1])})")
    idx = np.array([pos[int(f)] for f in meas.frame])
    dt_bad = np.abs(meas.t_s - inp.t_s[idx]) > 1e-3
    if dt_bad.any():
        i = int(np.argmax(dt_bad))
        raise ValueError(f"measurements: frame {int(meas.frame[i])} has t_s = {meas.t_s[i]!r} but the dataset "
                         f"says {inp.t_s[idx][i]!r} (a measurement file for another dataset?)")
    if args.filter == "tuned":
        res, info = _track_tuned(args, ds, inp, meas, idx)
    else:
        res, info = _track_manual(args, ds, inp, meas, idx)
    df = pd.DataFrame({"frame": meas.frame, "t_s": meas.t_s})
    for j, c in enumerate(["n_m", "e_m", "d_m", "vn_mps", "ve_mps", "vd_mps"]):
        df[c] = res.x[:, j]
    df["range_m"], df["range_sigma_m"] = res.range_m, res.range_sigma_m
    df["tcpa_s"], df["miss_m"], df["p_nmac"] = res.tcpa_s, res.miss_m, res.p_nmac
    init = res.initialised
    df["alert"] = pd.array(np.where(init, res.alert.astype(int), 0), dtype="Int64")
    df.loc[~init, "alert"] = pd.NA
    df["nis"] = res.nis
    df["status"] = res.reason
    mono = _monocular_columns(meas, inp.R_cam_from_world[idx], ds.camera, args.mono_window_s)
    for c in ("mono_ttc_s", "mono_tcpa_s", "mono_dcpa_over_b"):
        df[c] = mono[c]
    summary = {"frames": len(df), "updates": int(res.updated.sum()),
               "missed": int(np.isnan(meas.z[:, 0]).sum()),
               "not_initialised": int(sum(r == "not_initialised" for r in res.reason)),
               "gated": int(sum(r == "gated" for r in res.reason)),
               "mean_nis": float(np.nanmean(res.nis)) if np.isfinite(res.nis).any() else None,
               "first_alert_t_s": float(meas.t_s[np.argmax(res.alert)]) if res.alert.any() else None}
    if inp.x_true is not None:
        xt = inp.x_true[idx]
        for j, c in enumerate(TRUTH_COLUMNS[:6]):
            df[c] = xt[:, j]
        tr = np.linalg.norm(xt[:, :3], axis=1)
        ttc, tmiss = closest_approach(xt[:, :3], xt[:, 3:6])
        df["true_range_m"], df["true_tcpa_s"], df["true_miss_m"] = tr, ttc, tmiss
        df["range_err_m"] = res.range_m - tr
        df["range_err_pct"] = 100 * (res.range_m - tr) / tr
        df["pos_err_m"] = np.linalg.norm(res.x[:, :3] - xt[:, :3], axis=1)
        e = res.x[:, :6] - xt
        with np.errstate(invalid="ignore"):
            nees = np.full(len(df), np.nan)
            ok = init
            if ok.any():
                nees[ok] = np.einsum("ni,nij,nj->n", e[ok], np.linalg.inv(res.P[ok][:, :6, :6]), e[ok])
        df["nees"] = nees
        err = np.abs(df["range_err_pct"].to_numpy(float))
        err = err[np.isfinite(err)]      # none while the filter never initialised: None, not NaN (strict JSON)
        summary.update({"mean_nees_velocity_by_finite_differences": float(np.nanmean(nees)) if ok.any() else None,
                        "median_abs_range_err_pct": float(np.median(err)) if len(err) else None})
    meta = {"command": "vsaa track", "dataset": str(ds.root), "dataset_id": ds.dataset_id,
            "measurement_source": meas.source, "measurement_note": note, "filter": args.filter,
            "camera": ds.camera.to_dict(), **info,
            "mono_window_s": args.mono_window_s, "columns": list(df.columns), "summary": summary,
            "units": "metres, seconds, pixels; NED relative to the own camera centre"}
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, df.to_csv(index=False))
    atomic_write_text(out.with_suffix(".json"), json.dumps(meta, indent=2, default=float))
    if not getattr(args, "quiet", False):
        print(f"wrote {out} ({len(df)} frames, measurements: {meas.source})")
    if not init.any():
        # a file of NaN states is not a track: say so on stderr (also under -q), the rows say why per frame
        print(f"vsaa track: warning: the filter never initialised ({len(df) - summary['missed']} of {len(df)} "
              f"frames measured; {note or meas.source}): {out} holds no track", file=sys.stderr)
    return 0


def run_study(args) -> int:
    from .study import StudyOptions
    from .study import run_study as _run

    out = Path(args.out or "reports/tracking")
    opts = StudyOptions(quick=args.quick, runs=args.runs, condition=args.condition,
                        size_source=args.size_source, size_model=args.size_model,
                        seed=0 if args.seed is None else int(args.seed))
    from vsaa.fanout import FanoutOptions

    fan = FanoutOptions(workers=args.workers, scheduler=args.scheduler, progress=False)
    files, summary = _run(opts, out, fan)
    if not getattr(args, "quiet", False):
        for f in files:
            print(f)
        print(summary)
    return 0


def run_track_benchmark(args) -> int:
    from .benchmark import run_track_benchmark as _run
    from .encounters import tuned_options

    kw = {"runs": 2 if args.quick else args.runs, "risk_samples": 100 if args.quick else args.risk_samples,
          "extend_to_cpa": not args.no_extend, "seed": 0 if args.seed is None else int(args.seed),
          "wingspan_m": args.wingspan_m, "rounding_model": args.rounding_model,
          "aspect_noise": not args.no_aspect_noise, "aspect_size_noise": not args.no_aspect_size_noise,
          "relinearise_threshold": args.relinearise_threshold,
          "auto_noise": args.auto_noise, "auto_span_scale_sigma": args.auto_span_scale_sigma}
    if args.process_noise:
        kw["process_noise"] = args.process_noise
    if args.accel_psd_manoeuvre is not None:
        kw["accel_psd_manoeuvre"] = args.accel_psd_manoeuvre
    if args.sources:
        kw["sources"] = tuple(args.sources)
    if args.rounding_model == "centroid":
        kw["size_noise_model"] = "relative"   # 'attitude' rests on the tips' geometry
    # without candidates the tune choice is flown (TUNED_SETTINGS), not the code's older defaults
    opts = tuned_options(**kw)
    out = Path(args.out or "reports/tracking-suite")
    cmd = "vsaa track-benchmark " + " ".join([args.suite] + (["--quick"] if args.quick else [f"--runs {args.runs}"])
                                             + ([f"--bench-dir {args.bench_dir}"] if args.bench_dir else [])
                                             + ([f"--only {' '.join(args.only)}"] if args.only else [])
                                             + [f"--out {out}"])
    if args.noise_scales:
        cmd += " --noise-scales " + " ".join(f"{x:g}" for x in args.noise_scales)
    if args.risk_samples != 300 and not args.quick:
        cmd += f" --risk-samples {args.risk_samples}"
    if args.sources:
        cmd += " --sources " + " ".join(args.sources)
    if args.wingspan_m != 11.0:
        cmd += f" --wingspan-m {args.wingspan_m:g}"
    if args.rounding_model != "tips":
        cmd += f" --rounding-model {args.rounding_model}"
    if args.wingspan_models:
        cmd += " --wingspan-models " + " ".join(args.wingspan_models)
    if args.size_noise_models:
        cmd += " --size-noise-models " + " ".join(args.size_noise_models)
    if args.accel_psd_floor:
        cmd += " --accel-psd-floor " + " ".join(f"{x:g}" for x in args.accel_psd_floor)
    if args.process_noise:
        cmd += f" --process-noise {args.process_noise}"
    if args.accel_psd_manoeuvre is not None:
        cmd += f" --accel-psd-manoeuvre {args.accel_psd_manoeuvre:g}"
    if args.no_random_prior:
        cmd += " --no-random-prior"
    if args.no_aspect_noise:
        cmd += " --no-aspect-noise"
    if args.no_aspect_size_noise:
        cmd += " --no-aspect-size-noise"
    if args.auto_noise != "chain":
        cmd += f" --auto-noise {args.auto_noise}"
    if args.relinearise_threshold != 1.0:
        cmd += f" --relinearise-threshold {args.relinearise_threshold:g}"
    if args.auto_span_scale_sigma:
        cmd += f" --auto-span-scale-sigma {args.auto_span_scale_sigma:g}"
    if args.auto_noise_scales:
        cmd += " --auto-noise-scales " + " ".join(f"{x:g}" for x in args.auto_noise_scales)
        if args.auto_noise_method != "sense":
            cmd += f" --auto-noise-method {args.auto_noise_method}"
    from vsaa.fanout import FanoutOptions
    fan = FanoutOptions(workers=args.workers, scheduler=args.scheduler, progress=False)
    files, conf = _run(args.suite, out, opts, bench_dir=args.bench_dir, only=args.only,
                       noise_scales=args.noise_scales, command=cmd, fanout=fan,
                       wingspan_models=args.wingspan_models, size_noise_models=args.size_noise_models,
                       accel_psd_floors=args.accel_psd_floor, random_prior=not args.no_random_prior,
                       auto_noise_scales=args.auto_noise_scales, auto_noise_method=args.auto_noise_method)
    if not getattr(args, "quiet", False):
        for f in files:
            print(f)
        print(conf.to_string(index=False))
    return 0
