"""Detection metrics in the vocabulary of Amazon's Airborne Object Tracking challenge (SPEC §7.5).

Matching (AOT): a declared candidate matches the truth when the *extended IoU* of its box and the
truth's box exceeds 0.2 (boxes under 100 px² are first enlarged to 100 px², aspect kept); below 0.02 it is
a false positive; in between it is ignored. A candidate's box is centred on ``(u, v)``, ``size_px`` high and
``size_px`` wide, or as wide as the detector's span estimate ``span_px`` where it has one that is larger (our
detectors report a blob core and, some of them, the blob's major-axis extent, not a box: a near aircraft's core
is a few pixels of its 40-90 px wing, whose box the core square cannot reach an IoU of 0.2 with). The truth's box
is the exact mask's bounding box. A detector that reports its blob's box (``box_*`` columns: the confirmation
stage's isolated blob, so ``sztaki_confirmed`` and ``sense`` on and above the horizon line) is matched by the
smallest box holding that box and the core's, as AOT's detectors are matched by theirs.

Per frame (intruder datasets): ``visible`` (non-empty mask), ``range_m``, ``span_px`` (wingtip span),
``extent_px`` (larger side of the mask's box: the apparent size), ``background`` (``sky`` / ``horizon``
/ ``terrain`` from AOT's ``is_above_horizon`` computed from the ground truth: 1 / 0 / -1, the silhouette
against the *geometric* horizon line), ``real_background`` (``sky`` / ``skyline`` / ``terrain``: what is
really behind the intruder, its lines of sight cast past it against the rendered terrain,
:mod:`vsaa.background`; relief above the horizon line makes the two differ), whether a declared
candidate matched, and the false positives.

**Duplicates** (:func:`merge_duplicates`): several declared candidates on one aircraft (the two wing
halves of a near aircraft, a large inter-frame box around a small sky blob) are merged before scoring,
the best-scoring one kept, so one aircraft gives one declaration; the merged declaration matches when
one of its members matches and is a false positive only when all are; ``n_fp_unmerged`` /
``n_declared_unmerged`` keep the counts without merging beside it.

Figures:

- **AFDR**: frame-level detection rate of visible targets within ``max_range_m`` (AOT: 700 m), and Pd
  per range / span / extent bin and per background for all visible frames;
- **EDR**: encounter-level detection rate: an encounter is detected when the target is matched in
  consecutive frames (gaps of at most ``max_gap_frames``) for at least ``min_track_s`` (AOT: 3 s)
  before the range drops below ``alert_range_m`` (300 m); with it the *first-detection range* (range at
  the start of that track) and the *time to collision at first detection* (time to CPA from the ground
  truth relative motion);
- **FPPI** and **FA per hour** on intruder-free frames (flyovers), with the one-sided 95 % upper
  confidence bound of the per-frame rate (Poisson, ``chi2.ppf(0.95, 2 (n + 1)) / (2 N)``): with zero false
  alarms in N frames the bound is ~3/N, so it says how many frames a claimed rate needs;
- **Pd by signal-to-clutter ratio** (:func:`signal_to_clutter`, the small-target literature's
  ``SCR = |mu_target - mu_background| / sigma_background`` on the rendered grey, the truth's mask the
  target, a ring around it the background): how visible the intruder is in the pixels at all. Against a
  bright city an 8-12 px white Cessna can be as bright as the texture behind it (SCR < 1) -- invisible in
  the frame, whatever the detector -- so Pd at a span says little without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .merge import BOX_COLUMNS, MERGE_PAD_PX, declared_members, merge_duplicates

__all__ = [
    "MetricOptions",
    "classify_candidates",
    "encounter_summary",
    "extended_iou",
    "fa_upper_bound",
    "false_alarm_summary",
    "largest_score_over_threshold",
    "match_frames",
    "merge_duplicates",
    "pd_by_scr_table",
    "score_over_threshold",
    "signal_to_clutter",
    "span_estimate_table",
    "truth_table",
]

SPAN_BINS = (0.0, 2.0, 4.0, 8.0, 16.0, np.inf)
RANGE_BINS = (0.0, 300.0, 700.0, 1000.0, 1500.0, 2000.0, 3000.0, np.inf)
SCR_BINS = (0.0, 1.0, 2.0, 4.0, np.inf)   # round bins fixed before any figure (not a detector threshold)
SCR_RING_PX = (2, 7)                      # background ring: pixels 3..7 px (Chebyshev) off the mask
SCR_MIN_SD = 1.0                          # grey levels: the floor of the ring's sigma (a flat synthetic sky)
BACKGROUND = {1: "sky", 0: "horizon", -1: "terrain"}
REAL_BACKGROUNDS = ("sky", "skyline", "terrain")   # vsaa.background.BACKGROUND_LABELS


@dataclass(frozen=True, kw_only=True)
class MetricOptions:
    """Options of the scoring (AOT defaults).

    Parameters
    ----------
    iou_match, iou_fp : float
        Extended-IoU thresholds: match above ``iou_match``, false positive below ``iou_fp``.
    min_box_area_px2 : float
    max_range_m : float
        AFDR counts targets within this range.
    min_track_s, alert_range_m : float
        EDR: tracked for ``min_track_s`` before the range drops below ``alert_range_m``.
    max_gap_frames : int
        A track survives this many missed frames.
    merge_duplicates : bool
        Merge declared candidates of one object before scoring (:func:`merge_duplicates`).
    merge_pad_px : float
        Slack of that merge beyond the kept candidate's half extent, pixels.
    """

    iou_match: float = 0.2
    iou_fp: float = 0.02
    min_box_area_px2: float = 100.0
    max_range_m: float = 700.0
    min_track_s: float = 3.0
    alert_range_m: float = 300.0
    max_gap_frames: int = 1
    merge_duplicates: bool = True
    merge_pad_px: float = MERGE_PAD_PX

    def __post_init__(self):
        if not 0 <= self.iou_fp <= self.iou_match <= 1:
            raise ValueError(f"iou_fp, iou_match: {self.iou_fp!r}, {self.iou_match!r}; expected 0 <= iou_fp <= "
                             "iou_match <= 1")
        if self.max_gap_frames < 0:
            raise ValueError(f"max_gap_frames: {self.max_gap_frames!r}; expected >= 0")
        if not self.merge_pad_px >= 0:
            raise ValueError(f"merge_pad_px: {self.merge_pad_px!r}; expected >= 0")


def _enlarge(box, min_area):
    """(left, top, w, h) grown about its centre to ``min_area`` with its aspect kept."""
    l, t, w, h = box
    w, h = max(w, 1e-6), max(h, 1e-6)
    a = w * h
    if a >= min_area:
        return l, t, w, h
    s = np.sqrt(min_area / a)
    cx, cy = l + w / 2, t + h / 2
    return cx - w * s / 2, cy - h * s / 2, w * s, h * s


def extended_iou(box_a, box_b, min_area_px2: float = 100.0) -> float:
    """AOT's extended IoU of two (left, top, width, height) boxes."""
    la, ta, wa, ha = _enlarge(box_a, min_area_px2)
    lb, tb, wb, hb = _enlarge(box_b, min_area_px2)
    iw = max(0.0, min(la + wa, lb + wb) - max(la, lb))
    ih = max(0.0, min(ta + ha, tb + hb) - max(ta, tb))
    inter = iw * ih
    union = wa * ha + wb * hb - inter
    return float(inter / union) if union > 0 else 0.0


def _horizon_label(mask, K, cfw):
    try:  # the AOT exporter's definition (issue 17), when it is there
        from vsaa.export.aot import horizon_label
        return int(horizon_label(mask, K, cfw))
    except ImportError:
        from .base import horizon_line
        ys, xs = np.nonzero(mask)
        line = horizon_line(K, cfw.R)
        d = np.stack([xs, ys], -1) @ line[:2] + line[2]
        return 1 if d.min() > 1 else (-1 if d.max() < -1 else 0)


def _real_background(ds, real_background):
    """The real-background table of ``ds`` (:func:`vsaa.background.background_table`), or None with the
    reason logged when its terrain cannot be rebuilt here (no FlightGear data, an unknown world)."""
    if real_background is False:
        return None, "not computed (real_background=False)"
    from vsaa.background import BackgroundOptions, background_table
    opts = real_background if isinstance(real_background, BackgroundOptions) else None
    try:
        return background_table(ds, opts), ""
    except (ValueError, OSError, RuntimeError, KeyError) as exc:
        import logging
        logging.getLogger("vsaa.metrics").warning("%s: no real background label: %s", ds.root, exc)
        return None, f"{type(exc).__name__}: {exc}"[:200]


def signal_to_clutter(gray, mask, *, ring_px=SCR_RING_PX):
    """Signal-to-clutter ratio of a target in a frame: ``|mean(target) - mean(ring)| / max(sd(ring), 1)``.

    The target is the mask's pixels, the background the ring of pixels more than ``ring_px[0]`` and at most
    ``ring_px[1]`` px (Chebyshev) from it, clipped to the frame; the first ``ring_px[0]`` px are left out
    (the pixel filter blends the silhouette's edge into them). The sigma is floored at ``SCR_MIN_SD`` grey
    levels so that a noiseless synthetic background gives a large finite ratio, not a division by zero.

    Parameters
    ----------
    gray : (H, W) ndarray
        The rendered frame's grey (0-255).
    mask : (H, W) bool ndarray
        The target's silhouette.
    ring_px : (int, int)
        Inner and outer distance of the background ring, px (0 <= inner < outer).

    Returns
    -------
    dict
        ``scr``, ``target_grey``, ``ring_grey``, ``ring_sd_grey`` (floats; NaN when the mask or the ring is
        empty, with ``scr_reason`` saying which; ``""`` otherwise).
    """
    gray = np.asarray(gray, np.float64)
    mask = np.asarray(mask, bool)
    if gray.ndim != 2 or mask.shape != gray.shape:
        raise ValueError(f"gray, mask: shapes {gray.shape} and {mask.shape} are not allowed; expected one (H, W)")
    inner, outer = (int(x) for x in ring_px)
    if not 0 <= inner < outer:
        raise ValueError(f"ring_px: {ring_px!r} is not allowed; expected 0 <= inner < outer")
    nan = {"scr": np.nan, "target_grey": np.nan, "ring_grey": np.nan, "ring_sd_grey": np.nan}
    if not mask.any():
        return {**nan, "scr_reason": "empty mask"}
    import cv2
    m8 = mask.astype(np.uint8)
    near = cv2.dilate(m8, np.ones((2 * inner + 1,) * 2, np.uint8)) > 0 if inner else mask
    ring = (cv2.dilate(m8, np.ones((2 * outer + 1,) * 2, np.uint8)) > 0) & ~near
    if not ring.any():
        return {**nan, "target_grey": float(gray[mask].mean()), "scr_reason": "no background ring (mask fills the frame)"}
    mu_t, mu_b, sd_b = float(gray[mask].mean()), float(gray[ring].mean()), float(gray[ring].std())
    return {"scr": abs(mu_t - mu_b) / max(sd_b, SCR_MIN_SD), "target_grey": mu_t, "ring_grey": mu_b,
            "ring_sd_grey": sd_b, "scr_reason": ""}


def truth_table(ds, *, real_background=True, contrast=True) -> pd.DataFrame:
    """Per-frame truth for scoring: visibility, mask box, range, span, extent, background, time to CPA.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    real_background : bool or vsaa.background.BackgroundOptions
        Add the real background (lines of sight cast against the rendered terrain, cached per
        dataset); False leaves its columns empty.
    contrast : bool
        Add the intruder's signal-to-clutter ratio in the rendered frame (:func:`signal_to_clutter`;
        reads the frames of visible intruders); False leaves its columns NaN.

    Returns
    -------
    pandas.DataFrame
        ``frame, t_s, has_intruder, visible, left, top, width, height, range_m, span_px, extent_px,
        is_above_horizon, background, scr, target_grey, ring_grey, ring_sd_grey, real_background,
        bg_sky_fraction, bg_ring_sky_fraction, bg_terrain_m, bg_water_fraction, bg_reason, tcpa_s``. ``background`` is AOT's geometric
        split (sky / horizon / terrain), ``real_background`` what is behind the intruder (sky /
        skyline / terrain; ``""`` where not visible or not computed, ``bg_reason`` says why).
    """
    gt = ds.groundtruth
    has = "range_m" in gt.columns
    rows = []
    for r in gt.itertuples():
        f = int(r.frame)
        row = {"frame": f, "t_s": float(r.t_s), "has_intruder": has, "visible": False, "left": np.nan,
               "top": np.nan, "width": np.nan, "height": np.nan, "range_m": np.nan, "span_px": np.nan,
               "extent_px": np.nan, "is_above_horizon": np.nan, "background": "", "scr": np.nan,
               "target_grey": np.nan, "ring_grey": np.nan, "ring_sd_grey": np.nan}
        if has:
            row["range_m"] = float(r.range_m)
            row["span_px"] = float(getattr(r, "span_px", np.nan))
            mp = ds.mask_path(f)
            if mp.is_file():
                m = ds.read_mask(f) > 0
                if m.any():
                    ys, xs = np.nonzero(m)
                    row.update(visible=True, left=float(xs.min()) - 0.5, top=float(ys.min()) - 0.5,
                               width=float(xs.max() - xs.min() + 1), height=float(ys.max() - ys.min() + 1))
                    row["extent_px"] = max(row["width"], row["height"])
                    lab = _horizon_label(m, ds.K, ds.cam_from_world(f))
                    row["is_above_horizon"] = lab
                    row["background"] = BACKGROUND[lab]
                    if contrast and ds.frame_path(f).is_file():
                        from .base import as_gray
                        c = signal_to_clutter(as_gray(ds.read_frame(f)), m)
                        c.pop("scr_reason")
                        row.update(c)
        rows.append(row)
    df = pd.DataFrame(rows)
    bg, why = _real_background(ds, real_background) if has else (None, "no intruder")
    cols = ["real_background", "bg_sky_fraction", "bg_ring_sky_fraction", "bg_terrain_m", "bg_water_fraction",
            "bg_reason"]
    if bg is not None and len(df):
        df = df.merge(bg[["frame", *cols]], on="frame", how="left")
        df["real_background"] = df["real_background"].fillna("").astype(str)
        df["bg_reason"] = df["bg_reason"].fillna("").astype(str)
    else:
        for c in cols:
            df[c] = "" if c in ("real_background", "bg_reason") else np.nan
        if len(df):
            df["bg_reason"] = np.where(df["visible"].astype(bool), why, "")
    df["tcpa_s"] = np.nan
    if has and len(gt) >= 2:
        p = gt[["intr_n_m", "intr_e_m", "intr_d_m"]].to_numpy(float) - gt[["own_n_m", "own_e_m", "own_d_m"]].to_numpy(float)
        t = gt["t_s"].to_numpy(float)
        v = np.gradient(p, t, axis=0)
        vv = np.einsum("ij,ij->i", v, v)
        with np.errstate(invalid="ignore", divide="ignore"):
            df["tcpa_s"] = np.where(vv > 1e-9, -np.einsum("ij,ij->i", p, v) / vv, np.nan)
    return df


def _boxes(det):
    """(N, 4) candidate boxes (left, top, width, height): ``size_px`` high and as wide as ``span_px`` where that
    is known and larger (the module docstring), else square; joined with the detector's blob box (``box_*``
    columns: the smallest box holding both) where it reports one (an isolated blob can be a part of the
    aircraft, its fuselage, narrower than the core's reach)."""
    s = np.maximum(det["size_px"].to_numpy(float), 1.0)
    w = s
    if "span_px" in det.columns:
        sp = det["span_px"].to_numpy(float)
        w = np.where(np.isfinite(sp) & (sp > s), sp, s)
    out = np.stack([det["u"].to_numpy(float) - w / 2, det["v"].to_numpy(float) - s / 2, w, s], -1)
    if all(c in det.columns for c in BOX_COLUMNS):
        b = det[BOX_COLUMNS].to_numpy(float)
        has = np.all(np.isfinite(b), axis=1) & (b[:, 2] > 0) & (b[:, 3] > 0)
        lo = np.minimum(out[has, :2], b[has, :2])
        hi = np.maximum(out[has, :2] + out[has, 2:], b[has, :2] + b[has, 2:])
        out[has] = np.concatenate([lo, hi - lo], axis=1)
    return out


def classify_candidates(truth: pd.DataFrame, det: pd.DataFrame, options: MetricOptions | None = None) -> pd.DataFrame:
    """Every candidate's class against the truth: ``match`` / ``fp`` / ``ignore`` (column ``cls``).

    Parameters
    ----------
    truth : DataFrame from :func:`truth_table`
    det : DataFrame of the detections file

    Returns
    -------
    ``det`` with ``cls`` and ``eiou`` added (candidates of frames not in ``truth`` are dropped).
    """
    o = options or MetricOptions()
    t = truth.set_index("frame")
    d = det[det["frame"].isin(t.index)].copy()
    if d.empty:
        d["eiou"], d["cls"] = pd.Series(dtype=float), pd.Series(dtype=object)
        return d
    boxes = _boxes(d)
    tt = t.loc[d["frame"].to_numpy()]
    vis = tt["visible"].to_numpy(bool)
    tb = tt[["left", "top", "width", "height"]].to_numpy(float)
    e = np.array([extended_iou(b, x, o.min_box_area_px2) if v else 0.0 for b, x, v in zip(boxes, tb, vis)])
    d["eiou"] = e
    d["cls"] = np.where(e > o.iou_match, "match", np.where(e < o.iou_fp, "fp", "ignore"))
    # merged away when every candidate counts (threshold-free; what the threshold tuning uses)
    d["dup"] = ~merge_duplicates(d, None, o.merge_pad_px) if o.merge_duplicates else False
    return d


_CLS_RANK = {"fp": 0, "ignore": 1, "match": 2}


def _merged(c: pd.DataFrame, sel: np.ndarray, pad_px: float) -> pd.DataFrame:
    """The declarations left after merging, each with the best class among the candidates merged into it.

    A merged declaration stands for its members' blob: it matches the aircraft when one of them does
    (a near aircraft's small core box can miss the 0.2 IoU that its wing box reaches), and it is a false
    positive only when every member is one."""
    keep, owner = merge_duplicates(c, sel, pad_px, return_owner=True)
    out = c[keep].copy()
    if "cls" in c.columns and (sel & ~keep).any():
        rank = c["cls"].map(_CLS_RANK).fillna(0).to_numpy(int)
        best = rank.copy()
        m = sel & ~keep
        np.maximum.at(best, owner[m], rank[m])
        inv = {v: k for k, v in _CLS_RANK.items()}
        out["cls"] = [inv[int(b)] for b in best[keep]]
    return out


def declared(det: pd.DataFrame, threshold, options: MetricOptions | None = None) -> np.ndarray:
    """The candidates declared at ``threshold`` (:func:`select`), duplicates merged when
    ``options.merge_duplicates`` (the default)."""
    o = options or MetricOptions()
    sel = select(det, threshold)
    return merge_duplicates(det, sel, o.merge_pad_px) if o.merge_duplicates else sel


def score_over_threshold(det: pd.DataFrame, threshold) -> np.ndarray:
    """(N,) float ndarray: each candidate's score over the threshold of its side of the horizon line (1 = declared
    there), ``threshold`` a dict ``{"above", "below"}`` as :func:`select` applies it, or one number; NaN where the
    threshold is not > 0 (no ratio)."""
    score = det["score"].to_numpy(float)
    if isinstance(threshold, dict):
        thr = np.where(det["above_horizon"].to_numpy() == 1, float(threshold["above"]), float(threshold["below"]))
    else:
        thr = np.full(len(det), float(threshold))
    ok = thr > 0
    return np.where(ok, score / np.where(ok, thr, 1.0), np.nan)


def largest_score_over_threshold(det: pd.DataFrame, threshold) -> float:
    """The largest candidate score over the threshold of its side of the horizon line (:func:`score_over_threshold`).

    On an intruder-free scenario every candidate is a false one, so this is how near the scenario came to a
    false positive at ``threshold``. NaN without candidates, for ``threshold`` None (the detector's own
    declarations have no number) or where no threshold is > 0.
    """
    if threshold is None or not len(det):
        return float("nan")
    r = score_over_threshold(det, threshold)
    return float(np.nanmax(r)) if np.isfinite(r).any() else float("nan")


def select(det: pd.DataFrame, threshold) -> np.ndarray:
    """Boolean mask of the candidates declared at ``threshold`` (see :func:`match_frames`); no merging
    (:func:`declared` merges the duplicates)."""
    if threshold is None:
        # the detector's own declarations, as it made them (a merged table's members included: scoring
        # merges them again, with the same result)
        return declared_members(det)
    if isinstance(threshold, dict):
        above = det["above_horizon"].to_numpy() == 1
        thr = np.where(above, float(threshold["above"]), float(threshold["below"]))
        return det["score"].to_numpy(float) >= thr
    return det["score"].to_numpy(float) >= float(threshold)


def match_frames(truth: pd.DataFrame, det: pd.DataFrame, *, threshold: float | None = None,
                 options: MetricOptions | None = None, classified: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per frame: matched (bool), false positives, best matched score.

    Parameters
    ----------
    truth : DataFrame from :func:`truth_table`
    det : DataFrame of the detections file
    threshold : float, dict or None
        None: the detector's declared candidates; a number: every candidate with ``score >= threshold``;
        ``{"above": t1, "below": t2}``: per side of the horizon line (``above_horizon == 1`` or not).
    options : MetricOptions
    classified : DataFrame or None
        :func:`classify_candidates` output, to skip recomputing it in threshold sweeps.

    Returns
    -------
    DataFrame: ``truth`` columns plus ``matched, n_fp, n_declared, match_score`` (duplicates merged
    when ``options.merge_duplicates``), ``n_fp_above, n_fp_below`` (the false positives by the side of the
    horizon line the detector put them on, ``above_horizon == 1`` or not: the split of the tuned
    thresholds) and ``n_fp_unmerged, n_declared_unmerged`` (every selected candidate counted).
    """
    o = options or MetricOptions()
    c = classify_candidates(truth, det, o) if classified is None else classified
    sel = select(c, threshold)
    raw = c[sel]
    c = _merged(c, sel, o.merge_pad_px) if o.merge_duplicates else raw
    g = c.groupby("frame")
    n_dec = g.size()
    n_fp = c[c["cls"] == "fp"].groupby("frame").size()
    m = c[c["cls"] == "match"].groupby("frame")["score"].max()
    out = truth.copy()
    f = out["frame"]
    out["matched"] = f.map(m).notna().to_numpy()
    out["match_score"] = f.map(m).to_numpy(float)
    out["n_fp"] = f.map(n_fp).fillna(0).astype(int).to_numpy()
    out["n_declared"] = f.map(n_dec).fillna(0).astype(int).to_numpy()
    fpc = c[c["cls"] == "fp"]
    up = (fpc["above_horizon"] == 1) if "above_horizon" in fpc.columns else pd.Series(False, index=fpc.index)
    out["n_fp_above"] = f.map(fpc[up].groupby("frame").size()).fillna(0).astype(int).to_numpy()
    out["n_fp_below"] = out["n_fp"] - out["n_fp_above"]
    out["n_fp_unmerged"] = f.map(raw[raw["cls"] == "fp"].groupby("frame").size()).fillna(0).astype(int).to_numpy()
    out["n_declared_unmerged"] = f.map(raw.groupby("frame").size()).fillna(0).astype(int).to_numpy()
    return out


def encounter_summary(frames: pd.DataFrame, options: MetricOptions | None = None) -> dict:
    """EDR-style figures of one encounter from :func:`match_frames` output.

    Returns
    -------
    dict: ``detected`` (tracked >= min_track_s before alert_range_m), ``first_detection_range_m`` and
    ``first_detection_tcpa_s`` (start of that track; NaN if none), ``first_match_range_m``, ``afdr``
    (within max_range_m; NaN when no such frame), ``pd_visible``, ``n_visible``, ``fp``.
    """
    o = options or MetricOptions()
    f = frames.sort_values("frame").reset_index(drop=True)
    vis = f["visible"].to_numpy(bool)
    hit = f["matched"].to_numpy(bool) & vis
    t = f["t_s"].to_numpy(float)
    rng = f["range_m"].to_numpy(float)
    detected, start_i = False, None
    i = 0
    n = len(f)
    while i < n and not detected:
        if not hit[i] or rng[i] < o.alert_range_m:
            i += 1
            continue
        j, last, gap = i, i, 0
        while j + 1 < n and rng[j + 1] >= o.alert_range_m:
            j += 1
            if hit[j]:
                last, gap = j, 0
            else:
                gap += 1
                if gap > o.max_gap_frames:
                    break
        if t[last] - t[i] >= o.min_track_s - 1e-9:
            detected, start_i = True, i
        i = last + 1
    within = vis & (rng <= o.max_range_m)
    first = int(np.argmax(hit)) if hit.any() else None
    return {"detected": detected,
            "first_detection_range_m": float(rng[start_i]) if detected else np.nan,
            "first_detection_tcpa_s": float(f["tcpa_s"].iloc[start_i]) if detected else np.nan,
            "first_match_range_m": float(rng[first]) if first is not None else np.nan,
            "afdr": float(hit[within].mean()) if within.any() else np.nan, "n_within_range": int(within.sum()),
            "pd_visible": float(hit[vis].mean()) if vis.any() else np.nan, "n_visible": int(vis.sum()),
            "fp": int(f["n_fp"].sum()), "frames": n,
            "track_span_s": float(t[-1] - t[0]) if n else 0.0}


def fa_upper_bound(n_fp: int, n_frames: int, confidence: float = 0.95) -> float:
    """One-sided upper confidence bound of a per-frame Poisson false-alarm rate."""
    from scipy.stats import chi2
    if n_frames <= 0:
        return np.nan
    return float(chi2.ppf(confidence, 2 * (n_fp + 1)) / 2.0 / n_frames)


def false_alarm_summary(frames: pd.DataFrame, frame_interval_s: float) -> dict:
    """FPPI, FA per hour and the 95 % upper bound of the per-frame rate on intruder-free frames; the false
    positives also by the side of the horizon line they were declared on (``fp_above``, ``fp_below``)."""
    n = len(frames)
    fp = int(frames["n_fp"].sum())
    hours = n * frame_interval_s / 3600.0
    ub = fa_upper_bound(fp, n)
    side = {k: int(frames[f"n_fp_{k}"].sum()) if f"n_fp_{k}" in frames.columns else np.nan for k in ("above", "below")}
    return {"frames": n, "fp": fp, "fp_above": side["above"], "fp_below": side["below"],
            "fppi": fp / n if n else np.nan, "fppi_ub95": ub,
            "fa_per_hour": fp / hours if hours > 0 else np.nan,
            "fa_per_hour_ub95": ub * n / hours if hours > 0 else np.nan,
            "frames_with_fp": int((frames["n_fp"] > 0).sum()), "hours": hours}


def pd_table(frames: pd.DataFrame, by: str = "span_px", bins=SPAN_BINS) -> pd.DataFrame:
    """Pd of visible frames per background x bin of ``by`` (with counts).

    Rows with ``background`` sky / horizon / terrain are AOT's geometric split, ``all`` every visible
    frame, ``real:sky`` / ``real:skyline`` / ``real:terrain`` the real background (when the frames
    carry ``real_background``)."""
    v = frames[frames["visible"].astype(bool)].copy()
    if v.empty:
        return pd.DataFrame(columns=["background", "bin", "n", "pd"])
    v["bin"] = pd.cut(v[by], list(bins), right=False).astype(str)
    g = v.groupby(["background", "bin"], observed=True)["matched"]
    out = g.agg(n="size", pd="mean").reset_index()
    allbg = v.groupby("bin", observed=True)["matched"].agg(n="size", pd="mean").reset_index()
    allbg.insert(0, "background", "all")
    parts = [out, allbg]
    if "real_background" in v.columns:
        r = v[v["real_background"].isin(REAL_BACKGROUNDS)].copy()
        if len(r):
            r["background"] = "real:" + r["real_background"]
            parts.append(r.groupby(["background", "bin"], observed=True)["matched"].agg(n="size", pd="mean")
                         .reset_index())
    return pd.concat(parts, ignore_index=True)


def pd_by_scr_table(frames: pd.DataFrame, bins=SCR_BINS) -> pd.DataFrame:
    """Pd of the goal's populations (issue 13) per signal-to-clutter bin.

    Populations: ``sky_span_ge4`` / ``terrain_span_ge8`` (AOT's geometric split) and
    ``real:sky_span_ge4`` / ``real:skyline_span_ge4`` / ``real:terrain_span_ge8`` (what is really behind
    the intruder), visible frames with an ``scr`` only.

    Returns
    -------
    pandas.DataFrame
        ``population, bin, n, pd`` (bins as ``[lo, hi)`` strings; empty bins left out).
    """
    need = {"visible", "span_px", "scr", "matched", "background"}
    if not need <= set(frames.columns):
        raise ValueError(f"frames: columns {sorted(need - set(frames.columns))} are missing")
    v = frames[frames["visible"].astype(bool) & frames["scr"].notna()].copy()
    rb = v["real_background"] if "real_background" in v.columns else pd.Series("", index=v.index)
    pops = [("sky_span_ge4", (v["background"] == "sky") & (v["span_px"] >= 4)),
            ("terrain_span_ge8", (v["background"] == "terrain") & (v["span_px"] >= 8)),
            ("real:sky_span_ge4", (rb == "sky") & (v["span_px"] >= 4)),
            ("real:skyline_span_ge4", (rb == "skyline") & (v["span_px"] >= 4)),
            ("real:terrain_span_ge8", (rb == "terrain") & (v["span_px"] >= 8))]
    parts = []
    for name, sel in pops:
        p = v[sel]
        if p.empty:
            continue
        g = p.groupby(pd.cut(p["scr"], list(bins), right=False).astype(str), observed=True)["matched"]
        t = g.agg(n="size", pd="mean").reset_index().rename(columns={"scr": "bin"})
        t.insert(0, "population", name)
        parts.append(t)
    return (pd.concat(parts, ignore_index=True) if parts
            else pd.DataFrame(columns=["population", "bin", "n", "pd"]))


def span_estimate_table(truth: pd.DataFrame, classified: pd.DataFrame, threshold=None, bins=SPAN_BINS) -> pd.DataFrame:
    """How close the declared candidates' span estimates are to the ground-truth wingtip span, per span bin.

    Per frame the best-scoring declared candidate that matches the truth counts once. ``span_px`` (the
    detector's span estimate, NaN where it has none) and ``size_px`` (its blob core) are each divided by
    the truth's ``span_px``.

    Parameters
    ----------
    truth : DataFrame from :func:`truth_table`
    classified : DataFrame from :func:`classify_candidates` (``span_px`` optional)
    threshold : as in :func:`match_frames`
    bins : span bins, px

    Returns
    -------
    DataFrame: ``bin, n_matched, n_with_span, median_span_ratio, q25_span_ratio, q75_span_ratio,
    within_20pct, median_size_ratio`` (one row per bin, then ``all``).
    """
    c = classified[declared(classified, threshold) & (classified["cls"] == "match")]
    cols = ["bin", "n_matched", "n_with_span", "median_span_ratio", "q25_span_ratio", "q75_span_ratio",
            "within_20pct", "median_size_ratio"]
    if c.empty:
        return pd.DataFrame(columns=cols)
    c = c.sort_values(["frame", "score"], ascending=[True, False]).drop_duplicates("frame")
    true_span = truth.set_index("frame")["span_px"]
    est = c["span_px"].to_numpy(float) if "span_px" in c.columns else np.full(len(c), np.nan)
    t = true_span.loc[c["frame"].to_numpy()].to_numpy(float)
    df = pd.DataFrame({"true": t, "ratio": est / t, "size_ratio": c["size_px"].to_numpy(float) / t})
    df["bin"] = pd.cut(df["true"], list(bins), right=False).astype(str)

    def agg(g):
        r = g["ratio"].dropna()
        return {"n_matched": len(g), "n_with_span": len(r),
                "median_span_ratio": float(r.median()) if len(r) else np.nan,
                "q25_span_ratio": float(r.quantile(0.25)) if len(r) else np.nan,
                "q75_span_ratio": float(r.quantile(0.75)) if len(r) else np.nan,
                "within_20pct": float((np.abs(r - 1) <= 0.2).mean()) if len(r) else np.nan,
                "median_size_ratio": float(g["size_ratio"].median())}

    rows = [{"bin": b, **agg(g)} for b, g in df.groupby("bin", sort=False)]
    rows.sort(key=lambda r: float(r["bin"].strip("[)").split(",")[0]))
    rows.append({"bin": "all", **agg(df)})
    return pd.DataFrame(rows, columns=cols)
