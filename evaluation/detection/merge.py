"""One declaration per object: merging declared candidates that lie on one blob (issue 13).

:func:`merge_duplicates` is the rule (greedy, best score first); :func:`merge_declared` applies it to a
detections table, as ``vsaa detect`` writes it: per merged group only the best candidate (the group's
representative) stays ``detected``; the others stay as rows with ``detected`` false and ``merged_into``
= the representative's ``candidate_id`` (-1 on every other row), so nothing is lost and the scoring can
rebuild the declarations as the detector made them (:func:`declared_members`).

This module is detection code (its changes change :func:`.io.code_version`): the detections file holds
its result. :mod:`.metrics` re-exports :func:`merge_duplicates` for the scoring.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["BOX_COLUMNS", "MERGE_PAD_PX", "declared_members", "merge_declared", "merge_duplicates"]

# a candidate's blob box in the detections table (Candidate.box_px; NaN where the detector has none)
BOX_COLUMNS = ["box_left", "box_top", "box_width", "box_height"]

# slack of the merge beyond the kept candidate's half extent (8-connected neighbours, rounded centres)
MERGE_PAD_PX = 2.0


def merge_duplicates(det: pd.DataFrame, selected=None, pad_px: float = MERGE_PAD_PX, *, return_owner: bool = False):
    """Keep one declaration per object: greedy merging of declared candidates that lie on one blob.

    Per frame, the selected candidates are visited best score first; each one kept removes every
    later candidate whose centre lies within ``0.5 max(extent_a, extent_b) + pad_px`` of its own, the
    extent of a candidate being ``max(span_px, size_px)`` (the blob's span estimate where the detector
    gives one, else its size), or whose centres lie each inside the other's blob box (``box_*`` columns,
    grown by ``pad_px``; where both have one: two cores of one blob report its box). So the wing halves and
    the fuselage of one near aircraft, declared separately, give one declaration (the best); two candidates
    farther apart than their blobs stay.
    Greedy merging in score order is threshold-consistent: merging the candidates above a threshold
    gives the same survivors as merging all candidates and then applying the threshold. The kept
    candidates are pairwise out of each other's reach, so merging them again keeps them all.

    Parameters
    ----------
    det : DataFrame
        ``frame, u, v, size_px, score`` (``span_px`` and ``box_left, box_top, box_width, box_height``
        optional, NaN where unknown).
    selected : (N,) bool array_like or None
        The declared candidates (None: every row).
    pad_px : float
        Slack beyond the half extent, pixels (8-connected neighbours and rounding of the centres).
    return_owner : bool
        Also return, per row, the position of the kept candidate it was merged into (itself when
        kept, -1 when not selected).

    Returns
    -------
    keep : (N,) ndarray of bool
        ``selected`` with the merged-away duplicates cleared.
    owner : (N,) ndarray of int
        Only with ``return_owner``.
    """
    n = len(det)
    keep = np.ones(n, bool) if selected is None else np.array(selected, dtype=bool, copy=True)
    if keep.shape != (n,):
        raise ValueError(f"selected: shape {keep.shape}; expected ({n},)")
    if not pad_px >= 0:
        raise ValueError(f"pad_px: {pad_px!r}; expected >= 0")
    idx = np.nonzero(keep)[0]
    owner = np.where(keep, np.arange(n), -1)

    def done():
        return (keep, owner) if return_owner else keep

    if len(idx) < 2:
        return done()
    fr = det["frame"].to_numpy()[idx]
    score = det["score"].to_numpy(float)[idx]
    order = np.lexsort((-score, fr))
    idx, fr = idx[order], fr[order]
    starts = np.flatnonzero(np.r_[True, fr[1:] != fr[:-1]])
    ends = np.r_[starts[1:], len(fr)]
    multi = (ends - starts) >= 2
    if not multi.any():
        return done()
    u = det["u"].to_numpy(float)
    v = det["v"].to_numpy(float)
    size = det["size_px"].to_numpy(float)
    span = det["span_px"].to_numpy(float) if "span_px" in det.columns else np.full(n, np.nan)
    extent = np.fmax(np.nan_to_num(span, nan=0.0), np.nan_to_num(size, nan=0.0))
    box = det[BOX_COLUMNS].to_numpy(float) if all(c in det.columns for c in BOX_COLUMNS) else None
    for a, b in zip(starts[multi], ends[multi]):
        g = idx[a:b]                      # best score first
        dist = np.hypot(u[g, None] - u[None, g], v[g, None] - v[None, g])
        reach = 0.5 * np.maximum(extent[g, None], extent[None, g]) + pad_px
        near = dist <= reach
        if box is not None:
            x0, y0, w, h = (box[g, i] for i in range(4))       # NaN boxes compare False: no merge by box
            # inside[i, j]: candidate j's centre inside candidate i's box grown by the pad
            inside = ((u[None, g] >= x0[:, None] - pad_px) & (u[None, g] <= (x0 + w)[:, None] + pad_px)
                      & (v[None, g] >= y0[:, None] - pad_px) & (v[None, g] <= (y0 + h)[:, None] + pad_px))
            near |= inside & inside.T
        alive = np.ones(len(g), bool)
        for k in range(len(g)):
            if alive[k]:
                absorbed = alive[k + 1:] & near[k, k + 1:]
                owner[g[k + 1:][absorbed]] = g[k]
                alive[k + 1:] &= ~near[k, k + 1:]
        keep[g[~alive]] = False
    return done()


def declared_members(det: pd.DataFrame) -> np.ndarray:
    """(N,) bool: the candidates the detector declared before merging: the ``detected`` rows and those
    merged into one (``merged_into >= 0``; a table without that column was not merged)."""
    sel = det["detected"].astype(bool).to_numpy()
    if "merged_into" in det.columns:
        sel = sel | (pd.to_numeric(det["merged_into"], errors="coerce").fillna(-1).to_numpy() >= 0)
    return sel


def merge_declared(det: pd.DataFrame, pad_px: float | None = MERGE_PAD_PX, *, selected=None) -> pd.DataFrame:
    """A detections table with one declaration per merged group (:func:`merge_duplicates`).

    Parameters
    ----------
    det : DataFrame
        ``frame, candidate_id, u, v, size_px, score, detected`` (``span_px``, ``merged_into`` optional).
    pad_px : float or None
        The merge's slack, pixels; None: no merging (every selected candidate declared).
    selected : (N,) bool array_like or None
        The declared candidates before merging; None: :func:`declared_members` (so merging a merged
        table again rebuilds the same groups and gives the same table: idempotent).

    Returns
    -------
    DataFrame
        A copy of ``det``: ``detected`` true on each group's representative (its best candidate) only, in
        the input's dtype; ``merged_into`` (int) the representative's ``candidate_id`` on the other members,
        -1 elsewhere.
    """
    for c in ("frame", "candidate_id", "detected"):
        if c not in det.columns:
            raise ValueError(f"det: missing column {c!r}; expected a detections table (evaluation.detection.io)")
    sel = declared_members(det) if selected is None else np.asarray(selected, dtype=bool)
    if sel.shape != (len(det),):
        raise ValueError(f"selected: shape {sel.shape}; expected ({len(det)},)")
    out = det.copy()
    if pad_px is None:
        keep, owner = sel.copy(), np.where(sel, np.arange(len(det)), -1)
    else:
        keep, owner = merge_duplicates(det, sel, pad_px, return_owner=True)
    cid = det["candidate_id"].to_numpy(np.int64)
    absorbed = sel & ~keep
    into = np.full(len(det), -1, np.int64)
    into[absorbed] = cid[owner[absorbed]]
    out["detected"] = keep.astype(det["detected"].dtype)
    out["merged_into"] = into
    return out
