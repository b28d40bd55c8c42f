"""COCO keypoints export and the annotator agreement report (SPEC §5, §9).

Tips are compared as an unordered pair (SPEC §5): a labelled pair (a, b) is matched to a reference
pair (l, r) in the order with the smaller total distance ``|a-l| + |b-r|`` vs ``|a-r| + |b-l|``.
Direction angles come from :func:`evaluation.direction.estimate_alpha` when that package is
installed, else from :func:`_alpha_deg_local` (a minimal local copy of SPEC §7.1 for a level camera,
clearly marked as such); alpha does not depend on the order of the tips.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np

from .data import LabelDataset
from .store import ANNOTATOR_RE, FrameLabel, labels_dir, read_labels, validate_annotator

__all__ = [
    "AgreementReport",
    "agreement_report",
    "alpha_deg",
    "coco_keypoints",
    "format_report",
    "match_unordered",
]


# ------------------------------------------------------------------------------------------- tips
def match_unordered(a_uv, b_uv, left_uv, right_uv):
    """Match an unordered labelled pair to a reference (left, right) pair.

    Parameters
    ----------
    a_uv, b_uv, left_uv, right_uv : (N, 2) array_like
        Pixels (pixel-centre convention).

    Returns
    -------
    err_left_px, err_right_px : (N,) ndarray
        Distance of the tip matched to the reference left / right tip.
    swapped : (N,) bool ndarray
        True where ``a`` was matched to the reference *right* tip.
    """
    a, b, lt, rt = (np.atleast_2d(np.asarray(x, dtype=np.float64)) for x in (a_uv, b_uv, left_uv, right_uv))
    d_al, d_br = np.linalg.norm(a - lt, axis=1), np.linalg.norm(b - rt, axis=1)
    d_ar, d_bl = np.linalg.norm(a - rt, axis=1), np.linalg.norm(b - lt, axis=1)
    swapped = (d_ar + d_bl) < (d_al + d_br)
    return np.where(swapped, d_bl, d_al), np.where(swapped, d_ar, d_br), swapped


def _alpha_deg_local(tip_a_uv, tip_b_uv, K):
    """LOCAL FALLBACK, used only when ``evaluation.direction`` is not installed [reconstructed].

    SPEC §7.1 for a level camera, centroid at the tips' midpoint: rays ``K^-1 [u, v, 1]``, both tip rays
    cut with the horizontal plane through the centroid ray, ``alpha = atan2(w_z, w_x)`` folded as a line
    into [-90, 90). NaN where the centroid is within 0.1 deg of the horizontal plane.

    Parameters
    ----------
    tip_a_uv, tip_b_uv : (N, 2) ndarray
    K : (3, 3) ndarray

    Returns
    -------
    (N,) ndarray, degrees
    """
    a, b = np.atleast_2d(tip_a_uv).astype(float), np.atleast_2d(tip_b_uv).astype(float)
    Kinv = np.linalg.inv(np.asarray(K, dtype=float))
    h = lambda uv: np.concatenate([uv, np.ones((len(uv), 1))], 1) @ Kinv.T
    ra, rb, rc = h(a), h(b), h(0.5 * (a + b))
    C = rc / np.linalg.norm(rc, axis=1, keepdims=True)
    elev = np.degrees(np.arctan2(-rc[:, 1], np.hypot(rc[:, 0], rc[:, 2])))
    with np.errstate(divide="ignore", invalid="ignore"):
        w = ra * (C[:, 1] / ra[:, 1])[:, None] - rb * (C[:, 1] / rb[:, 1])[:, None]
        alpha = np.mod(np.degrees(np.arctan2(w[:, 2], w[:, 0])) + 90.0, 180.0) - 90.0
    return np.where(np.abs(elev) > 0.1, alpha, np.nan)


def alpha_deg(tip_a_uv, tip_b_uv, K, R_level_from_cam=None):
    """Direction angle (deg) of each wing line, NaN where not estimable.

    Uses ``evaluation.direction.estimate_alpha`` (centroid = midpoint of the tips) when importable;
    otherwise the local fallback for a level camera (``R_level_from_cam`` must then be None).

    Returns
    -------
    alpha : (N,) ndarray
    source : str
        ``"evaluation.direction"`` or ``"local fallback (level camera)"``.
    """
    try:
        from evaluation.direction import estimate_alpha
    except ImportError:
        return _alpha_deg_local(tip_a_uv, tip_b_uv, K), "local fallback (level camera)"
    res = estimate_alpha(tip_a_uv, tip_b_uv, None, K, R_level_from_cam=R_level_from_cam)
    return np.where(res.estimable, res.alpha_deg, np.nan), "evaluation.direction"


def _fold_diff_deg(a, b):
    """Difference of two line angles folded into [-90, 90)."""
    return np.mod(np.asarray(a) - np.asarray(b) + 90.0, 180.0) - 90.0


# ------------------------------------------------------------------------------------------- COCO
def coco_keypoints(dataset: LabelDataset, labels: dict[int, FrameLabel], annotator: str) -> dict:
    """COCO keypoints document of one annotator's labels, by the project's one COCO writer.

    One image per dataset frame (``file_name`` ``frames/NNNNNN.png``), one ``intruder`` annotation per
    labelled frame with keypoints ``[left_wingtip, right_wingtip]`` as ``[u, v, vis]``: vis 2 placed and
    visible, 1 placed but hidden (estimated), 0 not placed or out of frame (then u = v = 0). The
    keypoints are the annotator's (pixel-centre convention, as COCO keypoints); ``bbox`` is the
    pixel-sized squares around the placed tips in COCO's corner convention and there is no
    ``segmentation`` (the labels carry no mask). See :mod:`vsaa.export.coco`.
    """
    from vsaa.export.coco import CocoInstance, coco_document

    instances = []
    for f in sorted(labels):
        if not dataset.has_frame(f):
            continue
        lab = labels[f]
        kps = []
        for t in (lab.left, lab.right):
            placed = t.placed and t.state in ("visible", "hidden")
            kps += [t.u, t.v, 2 if t.state == "visible" else 1] if placed else [0, 0, 0]
        instances.append(CocoInstance(f, kps, None, {"annotator": annotator, "done": lab.done,
                                                     "seconds_spent": lab.seconds_spent,
                                                     "labelled_at": lab.labelled_at}))
    return coco_document(
        dataset.frames, dataset.width_px, dataset.height_px, instances,
        description=f"vsaa wingtip labels of {dataset.name} by {annotator}", keypoint_decimals=4,
        info={"annotator": annotator, "keypoint_source": "annotator labels (not the ground truth)",
              "date_created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")})


# ------------------------------------------------------------------------------------------- report
@dataclass(frozen=True)
class AgreementReport:
    """Per-annotator error against ground truth and pairwise agreement.

    Attributes
    ----------
    annotators : list of dict
        ``annotator, n_frames_labelled, n_compared, tip_err_mean_px, tip_err_median_px,
        tip_err_rms_px, tip_err_max_px, n_swapped, alpha_err_mean_abs_deg, alpha_err_vs_gt_tips_mean_abs_deg,
        n_alpha, seconds_per_frame``.
    pairs : list of dict
        ``a, b, n_compared, tip_diff_mean_px, tip_diff_median_px, tip_diff_max_px,
        alpha_diff_mean_abs_deg, n_alpha``.
    alpha_source : str
    rows : list of dict
        Per annotator and frame: errors of each tip and of alpha.
    """

    dataset: str
    annotators: list
    pairs: list
    alpha_source: str
    rotation_source: str
    rows: list

    def to_dict(self) -> dict:
        return {"dataset": self.dataset, "alpha_source": self.alpha_source,
                "rotation_source": self.rotation_source, "annotators": self.annotators,
                "pairs": self.pairs, "rows": self.rows}


def _both(lab: FrameLabel):
    return lab.left.placed and lab.right.placed and lab.left.state != "out_of_frame" \
        and lab.right.state != "out_of_frame"


def _stats(x):
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"mean": None, "median": None, "rms": None, "max": None}
    return {"mean": float(np.mean(x)), "median": float(np.median(x)),
            "rms": float(np.sqrt(np.mean(x ** 2))), "max": float(np.max(x))}


def _mean_abs(x):
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return (float(np.mean(np.abs(x))) if x.size else None), int(x.size)


def _level_rotations(dataset: LabelDataset, frames):
    """R_level_from_cam per frame from ``vsaa.dataset`` when it can give cam_from_world, else None."""
    try:
        from evaluation.direction import level_from_cam_rotation
        from vsaa.dataset import Dataset
        ds = Dataset.open(dataset.root)
        Rs = [level_from_cam_rotation(ds.cam_from_world(f).R.T) for f in frames]
        return np.stack(Rs), "vsaa.dataset cam_from_world"
    except Exception:  # noqa: BLE001 - any failure means: assume a level camera, and say so
        return None, "none (level camera assumed)"


def agreement_report(dataset_root, annotators=None) -> AgreementReport:
    """Build the agreement report of the label files in ``<dataset>/labels``.

    Parameters
    ----------
    dataset_root : str or Path
    annotators : list of str or None
        Which label files; None takes every ``labels/*.csv`` with a valid annotator name.
    """
    ds = LabelDataset(dataset_root)
    ldir = labels_dir(ds.root)
    if annotators is None:
        annotators = sorted(p.stem for p in ldir.glob("*.csv") if ANNOTATOR_RE.match(p.stem)) if ldir.is_dir() else []
    labels = {}
    for a in annotators:
        validate_annotator(a)
        p = ldir / f"{a}.csv"
        if not p.is_file():
            raise ValueError(f"annotator: {a!r} has no label file {p}")
        labels[a] = read_labels(p)
    K = ds.K
    if K is None:
        raise ValueError("metadata.json: camera.K is missing; it is needed for alpha")
    alpha_src = "n/a"
    rot_src = "n/a"
    rows, per = [], []
    for a in annotators:
        frames = [f for f, lab in sorted(labels[a].items()) if _both(lab) and ds.groundtruth_tips(f) is not None]
        A = np.array([[labels[a][f].left.u, labels[a][f].left.v] for f in frames]).reshape(-1, 2)
        B = np.array([[labels[a][f].right.u, labels[a][f].right.v] for f in frames]).reshape(-1, 2)
        gt = [ds.groundtruth_tips(f) for f in frames]
        L = np.array([g[0] for g in gt]).reshape(-1, 2)
        R = np.array([g[1] for g in gt]).reshape(-1, 2)
        if frames:
            el, er, sw = match_unordered(A, B, L, R)
            Rl, rot_src = _level_rotations(ds, frames)
            al, alpha_src = alpha_deg(A, B, K, Rl)
            ag, _ = alpha_deg(L, R, K, Rl)
            at = np.array([float(ds.groundtruth_row(f).get("alpha_true_deg", np.nan)) for f in frames])
            d_true = _fold_diff_deg(al, at)
            d_gt = _fold_diff_deg(al, ag)
        else:
            el = er = d_true = d_gt = np.zeros(0)
            sw = np.zeros(0, bool)
        errs = np.concatenate([el, er])
        s = _stats(errs)
        m_true, n_true = _mean_abs(d_true)
        m_gt, _ = _mean_abs(d_gt)
        done = [lab for lab in labels[a].values() if lab.done]
        per.append({"annotator": a, "n_frames_labelled": len(labels[a]), "n_done": len(done),
                    "n_compared": len(frames), "tip_err_mean_px": s["mean"], "tip_err_median_px": s["median"],
                    "tip_err_rms_px": s["rms"], "tip_err_max_px": s["max"], "n_swapped": int(np.sum(sw)),
                    "alpha_err_mean_abs_deg": m_true, "alpha_err_vs_gt_tips_mean_abs_deg": m_gt,
                    "n_alpha": n_true,
                    "seconds_per_frame": (float(np.mean([d.seconds_spent for d in done])) if done else None)})
        for i, f in enumerate(frames):
            rows.append({"annotator": a, "frame": f, "err_left_px": float(el[i]), "err_right_px": float(er[i]),
                         "swapped": bool(sw[i]), "alpha_err_deg": _nan_none(d_true[i]),
                         "alpha_err_vs_gt_tips_deg": _nan_none(d_gt[i])})
    pairs = []
    for a, b in combinations(annotators, 2):
        frames = sorted(f for f in set(labels[a]) & set(labels[b]) if _both(labels[a][f]) and _both(labels[b][f]))
        if frames:
            A1 = np.array([[labels[a][f].left.u, labels[a][f].left.v] for f in frames])
            B1 = np.array([[labels[a][f].right.u, labels[a][f].right.v] for f in frames])
            A2 = np.array([[labels[b][f].left.u, labels[b][f].left.v] for f in frames])
            B2 = np.array([[labels[b][f].right.u, labels[b][f].right.v] for f in frames])
            e1, e2, _ = match_unordered(A1, B1, A2, B2)
            Rl, rot_src = _level_rotations(ds, frames)
            x1, alpha_src = alpha_deg(A1, B1, K, Rl)
            x2, _ = alpha_deg(A2, B2, K, Rl)
            m, n = _mean_abs(_fold_diff_deg(x1, x2))
            s = _stats(np.concatenate([e1, e2]))
        else:
            s, m, n = _stats([]), None, 0
        pairs.append({"a": a, "b": b, "n_compared": len(frames), "tip_diff_mean_px": s["mean"],
                      "tip_diff_median_px": s["median"], "tip_diff_max_px": s["max"],
                      "alpha_diff_mean_abs_deg": m, "n_alpha": n})
    return AgreementReport(dataset=ds.name, annotators=per, pairs=pairs, alpha_source=alpha_src,
                           rotation_source=rot_src, rows=rows)


def _nan_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _f(x, nd=3):
    return "–" if x is None else f"{x:.{nd}f}"


def format_report(rep: AgreementReport) -> str:
    """Plain-text (Markdown) tables of :class:`AgreementReport`."""
    out = [f"# Wingtip label agreement: {rep.dataset}", "",
           (f"alpha from: {rep.alpha_source}; camera derotation: {rep.rotation_source}. Tips matched as an "
            "unordered pair (smaller total distance)."), "",
           "## Against ground truth", "",
           ("| annotator | labelled | done | compared | tip err mean px | median px | rms px | max px | swapped "
            "| abs alpha err vs alpha_true deg | vs alpha(gt tips) deg | s/frame |"),
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rep.annotators:
        out.append(f"| {r['annotator']} | {r['n_frames_labelled']} | {r['n_done']} | {r['n_compared']} | "
                   f"{_f(r['tip_err_mean_px'])} | {_f(r['tip_err_median_px'])} | {_f(r['tip_err_rms_px'])} | "
                   f"{_f(r['tip_err_max_px'])} | {r['n_swapped']} | {_f(r['alpha_err_mean_abs_deg'])} | "
                   f"{_f(r['alpha_err_vs_gt_tips_mean_abs_deg'])} | {_f(r['seconds_per_frame'], 1)} |")
    out += ["", "## Between annotators", "",
            "| a | b | compared | tip diff mean px | median px | max px | abs alpha diff deg |",
            "|---|---|---|---|---|---|---|"]
    for p in rep.pairs:
        out.append(f"| {p['a']} | {p['b']} | {p['n_compared']} | {_f(p['tip_diff_mean_px'])} | "
                   f"{_f(p['tip_diff_median_px'])} | {_f(p['tip_diff_max_px'])} | {_f(p['alpha_diff_mean_abs_deg'])} |")
    if not rep.pairs:
        out.append("| – | – | 0 | – | – | – | – |")
    return "\n".join(out) + "\n"


def write_json(path, obj) -> None:
    from .store import _atomic_write_text
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(p, json.dumps(obj, indent=1, allow_nan=False) + "\n")
