"""What a detector fires on where no aircraft is: the strongest candidates of the intruder-free frames, as crops.

A false-alarm count says how often; the crops say what (cloud wisps, a dark patch on a far slope, a roof), which
is what a designer needs to tell a missing cue from a threshold. :func:`false_alarm_candidates` ranks every
candidate of the intruder-free scenarios by its score over the threshold of its side of the horizon line (on such
frames every candidate is a false one, so a ratio >= 1 is a false positive), one per place and frame;
:func:`false_alarm_gallery` draws the top ones from the rendered frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .metrics import score_over_threshold

__all__ = ["false_alarm_candidates", "false_alarm_gallery"]


def false_alarm_candidates(dets: dict, threshold, k: int = 12, min_sep_px: float = 12.0,
                           per_scenario: int | None = None) -> pd.DataFrame:
    """The ``k`` strongest candidates of intruder-free scenarios, by score over their side's threshold.

    Parameters
    ----------
    dets : dict
        Scenario name -> candidates table (``frame``, ``u``, ``v``, ``score``, ``above_horizon``; ``size_px``
        optional) of the scenarios whose frames hold no intruder.
    threshold : dict or float
        ``{"above", "below"}`` (the benchmark's tuned point) or one number (> 0).
    k : int
        How many (>= 1).
    min_sep_px : float
        Candidates of one frame closer than this to a stronger one are the same place (one blob's duplicates).
    per_scenario : int, optional
        At most this many of one scenario (>= 1), so that one persistent place does not fill the gallery.

    Returns
    -------
    DataFrame
        ``scenario``, ``frame``, ``u``, ``v``, ``size_px``, ``above_horizon``, ``score``, ``ratio``, strongest first
        (fewer than ``k`` rows where there are fewer candidates).
    """
    for name, val in (("k", k), ("per_scenario", 1 if per_scenario is None else per_scenario)):
        if not (isinstance(val, (int, np.integer)) and val >= 1):
            raise ValueError(f"{name}: {val!r} is not allowed; expected an integer >= 1")
    parts = []
    for name, d in dets.items():
        if not len(d):
            continue
        ratio = score_over_threshold(d, threshold)
        ok = np.isfinite(ratio)
        size = d["size_px"].to_numpy(float) if "size_px" in d.columns else np.full(len(d), np.nan)
        parts.append(pd.DataFrame({"scenario": name, "frame": d["frame"].to_numpy(int), "u": d["u"].to_numpy(float),
                                   "v": d["v"].to_numpy(float), "size_px": size,
                                   "above_horizon": d["above_horizon"].to_numpy(int),
                                   "score": d["score"].to_numpy(float),
                                   "ratio": ratio})
                     [ok])
    cols = ["scenario", "frame", "u", "v", "size_px", "above_horizon", "score", "ratio"]
    if not parts:
        return pd.DataFrame(columns=cols)
    a = pd.concat(parts, ignore_index=True).sort_values("ratio", ascending=False, kind="stable")
    kept, taken, per = [], {}, {}
    for r in a.itertuples(index=False):
        near = taken.setdefault((r.scenario, r.frame), [])
        if any((r.u - u) ** 2 + (r.v - v) ** 2 < min_sep_px ** 2 for u, v in near):
            continue
        if per_scenario is not None and per.get(r.scenario, 0) >= per_scenario:
            continue
        near.append((r.u, r.v))
        per[r.scenario] = per.get(r.scenario, 0) + 1
        kept.append(r)
        if len(kept) == k:
            break
    return pd.DataFrame(kept, columns=cols)


def false_alarm_gallery(top: pd.DataFrame, read_frame, out_png: str | Path, title: str = "",
                        crop_px: int = 64, columns: int = 6) -> Path | None:
    """Crops of :func:`false_alarm_candidates`' rows from their frames, each titled with where and how strong.

    Parameters
    ----------
    top : DataFrame from :func:`false_alarm_candidates`
    read_frame : callable
        ``read_frame(scenario, frame) -> (H, W) or (H, W, 3) ndarray``.
    out_png : path
    title : str
    crop_px : int
        Side of each crop (centred on the candidate, edge-padded at the frame border).
    columns : int

    Returns
    -------
    Path or None (nothing to draw).
    """
    if not len(top):
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(top)
    cols = min(columns, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.1 * cols, 2.3 * rows + 0.4), squeeze=False)
    h = crop_px // 2
    for ax, r in zip(axes.ravel(), top.itertuples(index=False)):
        img = np.asarray(read_frame(r.scenario, int(r.frame)))
        pad = ((h, h), (h, h)) + (((0, 0),) if img.ndim == 3 else ())
        p = np.pad(img, pad, mode="edge")
        u, v = int(np.rint(r.u)) + h, int(np.rint(r.v)) + h
        ax.imshow(p[v - h:v + h, u - h:u + h], cmap=None if img.ndim == 3 else "gray", interpolation="nearest")
        side = {1: "above", 0: "on", -1: "below"}.get(int(r.above_horizon), "?")
        ax.set_title(f"{r.scenario[:22]}\nf{int(r.frame)} {side} x{r.ratio:.2f}", fontsize=6)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
