"""``vsaa check DIR``: verify a rendered dataset (bpy-free; SPEC §6).

Checks, each reported with numbers:

files
    metadata.json exists, every frame and mask of groundtruth.csv exists, every file of the checksum
    list matches its SHA-256 and no listed file is missing.
calibration (datasets with targets.csv)
    the area centroid of each sphere's id mask lies within 0.3 px of its projection and the mean offset
    over all targets within 0.05 px in u and in v. Targets whose mask touches another target's mask
    (one sphere partly hides another, so its visible centroid is not the projection of its centre) are
    excluded and counted.
wingtips (encounter, sweep)
    for frames with both tips visible, |alpha| <= 60 deg and span >= 15 px: each projected tip within
    2 px of the mask, and the mask's extreme pixels along the tip-to-tip line (mask pixels within
    1.5 px of that line) within 2 px of the tips.
flyover
    OpenCV five-point (RANSAC, then least-squares refined) on SIFT matches between frames 1-3 steps
    apart; the rotation angle of R_est^T R_true, median over pairs, must be below a tenth of a CPAR.
render code
    the code that made the dataset (``render_code`` in metadata.json, or the tree of its ``git_commit``)
    against today's (:func:`vsaa.codehash.render_code_version`). The same code passes. Other or unknown code
    is a note, not a failure (the files are still what they claim to be), until ``rerender=True``
    (``vsaa check --rerender``): then one frame is rendered again with today's code from the scenario the
    dataset records, and compared (:func:`render.reproduce.verify_by_rerender`: byte for byte on the CPU
    family that made it, within a re-render's spread on another), which passes or fails.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "CheckReport",
    "CheckResult",
    "check_calibration",
    "check_dataset",
    "check_files",
    "check_flyover",
    "check_render_code",
    "check_wingtips",
]


@dataclass(frozen=True)
class CheckResult:
    """One check: ``ok``, a one-line ``summary`` and the measured ``figures``; ``note``: informational, nothing
    was tested (``ok`` stays True)."""

    name: str
    ok: bool
    summary: str
    figures: dict = field(default_factory=dict)
    details: list = field(default_factory=list)
    note: bool = False


@dataclass(frozen=True)
class CheckReport:
    root: Path
    results: list

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results)

    def text(self) -> str:
        lines = [f"vsaa check {self.root}"]
        for r in self.results:
            lines.append(f"  [{'NOTE' if r.note else 'PASS' if r.ok else 'FAIL'}] {r.name}: {r.summary}")
            for d in r.details[:10]:
                lines.append(f"         {d}")
            if len(r.details) > 10:
                lines.append(f"         ... {len(r.details) - 10} more")
        lines.append("OK" if self.ok else "FAILED")
        return "\n".join(lines)


def _read_png(path):
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"{path}: cannot read image")
    return img


def check_files(root: Path) -> CheckResult:
    from vsaa.dataset import frame_name, sha256_file

    meta_p = root / "metadata.json"
    if not meta_p.is_file():
        return CheckResult("files", False, "metadata.json is missing (render not finished? rerun `vsaa render`)")
    meta = json.loads(meta_p.read_text())
    files = meta.get("checksums", {}).get("files", {})
    bad, missing = [], []
    for rel, digest in sorted(files.items()):
        p = root / rel
        if not p.is_file():
            missing.append(rel)
        elif sha256_file(p) != digest:
            bad.append(rel)
    import pandas as pd

    gt = pd.read_csv(root / "groundtruth.csv")
    absent = [f"frames/{frame_name(f)}" for f in gt.frame if not (root / "frames" / frame_name(f)).is_file()]
    absent += [f"masks/{frame_name(f)}" for f in gt.frame if not (root / "masks" / frame_name(f)).is_file()]
    unlisted = [a for a in absent if a not in files]
    ok = not bad and not missing and not absent
    details = [f"checksum mismatch: {b}" for b in bad] + [f"missing: {m}" for m in missing + unlisted]
    return CheckResult("files", ok, f"{len(files)} files listed, {len(bad)} mismatched, "
                       f"{len(missing) + len(unlisted)} missing", {"n_files": len(files), "n_bad": len(bad),
                                                                   "n_missing": len(missing) + len(unlisted)},
                       details)


def check_calibration(root: Path, max_px: float = 0.3, mean_px: float = 0.05) -> CheckResult:
    import pandas as pd
    from scipy import ndimage

    from vsaa.dataset import frame_name

    tp = pd.read_csv(root / "targets.csv")
    offs, excluded, absent = [], 0, 0
    for f, grp in tp.groupby("frame"):
        ids = _read_png(root / "masks" / frame_name(int(f))).astype(np.int64)
        for r in grp.itertuples(index=False):
            m = ids == int(r.target_id)
            if not m.any():
                absent += 1
                continue
            ring = ndimage.binary_dilation(m, iterations=2) & ~m
            if np.any((ids[ring] != 0) & (ids[ring] != int(r.target_id))):
                excluded += 1
                continue
            ys, xs = np.nonzero(m)
            offs.append((xs.mean() - r.u, ys.mean() - r.v))
    if not offs:
        return CheckResult("calibration", False, "no measurable target (all hidden or overlapping)")
    o = np.asarray(offs)
    norm = np.hypot(o[:, 0], o[:, 1])
    mean = o.mean(0)
    ok = bool(norm.max() <= max_px and abs(mean[0]) <= mean_px and abs(mean[1]) <= mean_px and absent == 0)
    figs = {"n_targets": len(o), "n_excluded_overlap": excluded, "n_absent": absent,
            "max_offset_px": float(norm.max()), "mean_offset_u_px": float(mean[0]),
            "mean_offset_v_px": float(mean[1]), "rms_offset_px": float(np.sqrt((norm ** 2).mean()))}
    details = [] if ok else [f"target offsets over {max_px} px: {int((norm > max_px).sum())}",
                             f"absent targets (no mask pixel): {absent}"]
    return CheckResult("calibration", ok,
                       f"{len(o)} targets ({excluded} overlapping excluded): max {norm.max():.3f} px "
                       f"(<= {max_px}), mean ({mean[0]:+.4f}, {mean[1]:+.4f}) px (<= {mean_px})", figs, details)


def check_wingtips(root: Path, tol_px: float = 2.0, max_alpha_deg: float = 60.0,
                   min_span_px: float = 15.0, band_px: float = 1.5) -> CheckResult:
    """Wingtips against masks (SPEC §6.2).

    "Extreme pixels along the tip-to-tip line" are read as: among the mask pixels whose centre lies
    within ``band_px`` of the (extended) line through the two projected tips, the two extremes along
    the line. Without the band, the horizontal tail of a C172 sticks out beyond the wing tip along
    the line direction for |alpha| above ~35 deg and the check would flag correct renders.
    """
    import pandas as pd

    from vsaa.dataset import frame_name

    gt = pd.read_csv(root / "groundtruth.csv")
    sel = gt[(gt.left_visible.astype(bool)) & (gt.right_visible.astype(bool)) &
             (gt.alpha_true_deg.abs() <= max_alpha_deg)]
    span = np.hypot(sel.right_u - sel.left_u, sel.right_v - sel.left_v)
    sel = sel[span >= min_span_px]
    if len(sel) == 0:
        return CheckResult("wingtips", True, "no frame qualifies (both tips visible, |alpha| <= 60 deg, span >= "
                           "15 px): nothing to check", {"n_frames": 0})
    worst, fails, rows = 0.0, [], []
    for r in sel.itertuples(index=False):
        mask = _read_png(root / "masks" / frame_name(int(r.frame)))
        ys, xs = np.nonzero(mask > 0)
        if len(xs) == 0:
            fails.append(f"frame {int(r.frame)}: empty mask")
            worst = np.inf
            continue
        P = np.stack([xs, ys], -1).astype(np.float64)
        tips = np.array([[r.left_u, r.left_v], [r.right_u, r.right_v]])
        d_tip = [float(np.sqrt(((P - t) ** 2).sum(1)).min()) for t in tips]
        axis = (tips[1] - tips[0]) / np.linalg.norm(tips[1] - tips[0])
        normal = np.array([-axis[1], axis[0]])
        on_line = np.abs((P - tips[0]) @ normal) <= band_px  # mask pixels on the (extended) tip line
        if not on_line.any():
            fails.append(f"frame {int(r.frame)}: no mask pixel on the tip line")
            worst = np.inf
            continue
        Q = P[on_line]
        s = (Q - tips[0]) @ axis
        ext = [Q[np.argmin(s)], Q[np.argmax(s)]]  # extreme pixels along the tip line
        d_ext = [float(np.linalg.norm(ext[0] - tips[0])), float(np.linalg.norm(ext[1] - tips[1]))]
        # pixel centres: the true extreme lies within half a pixel of the extreme pixel's centre
        e = max(d_tip + d_ext)
        worst = max(worst, e)
        rows.append(e)
        if e > tol_px:
            fails.append(f"frame {int(r.frame)}: tip-to-mask {d_tip[0]:.2f}/{d_tip[1]:.2f} px, extreme-to-tip "
                         f"{d_ext[0]:.2f}/{d_ext[1]:.2f} px (> {tol_px})")
    ok = not fails
    return CheckResult("wingtips", ok, f"{len(sel)} frames: worst {worst:.2f} px (<= {tol_px}), median "
                       f"{np.median(rows) if rows else float('nan'):.2f} px",
                       {"n_frames": len(sel), "worst_px": float(worst),
                        "median_px": float(np.median(rows)) if rows else None}, fails)


def _rotation_angle_deg(R):
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def _skew(t):
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])


def _sampson_px(F, pa, pb):
    xa = np.c_[pa, np.ones(len(pa))]
    xb = np.c_[pb, np.ones(len(pb))]
    Fx, Ftx = xa @ F.T, xb @ F
    return np.sum(xb * Fx, 1) / np.sqrt(Fx[:, 0] ** 2 + Fx[:, 1] ** 2 + Ftx[:, 0] ** 2 + Ftx[:, 1] ** 2)


def _refine_relative_pose(R, t, pa, pb, K):
    """Least-squares (Huber) refinement of (R, t direction) on the Sampson error in pixels."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    Ki = np.linalg.inv(K)
    t = np.asarray(t, float).ravel()
    t = t / np.linalg.norm(t)
    a = np.cross(t, [1.0, 0, 0]) if abs(t[0]) < 0.9 else np.cross(t, [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(t, a)

    def fun(x):
        Rx = Rotation.from_rotvec(x[:3]).as_matrix() @ R
        tx = t + x[3] * a + x[4] * b
        tx = tx / np.linalg.norm(tx)
        return _sampson_px(Ki.T @ _skew(tx) @ Rx @ Ki, pa, pb)

    r = least_squares(fun, np.zeros(5), loss="huber", f_scale=0.5, x_scale=1e-3)
    return Rotation.from_rotvec(r.x[:3]).as_matrix() @ R, float(np.sqrt(np.mean(r.fun ** 2)))


def check_flyover(root: Path, max_step: int = 3, tol_cpar: float = 0.1, max_pairs: int = 12) -> CheckResult:
    """Relative rotation from matched features against the ground-truth poses (SPEC §6.3).

    SIFT features, ratio-test matches, OpenCV's five-point solver in RANSAC (1 px), the rotation
    candidate closest to identity (frames a few steps apart: small rotations; cheirality is unreliable
    at short baselines), then a least-squares refinement of (R, t) on the inliers' Sampson errors.
    Pairs: every pair of frames 1..``max_step`` apart (at most ``max_pairs``); the check passes when
    the median angle of ``R_est^T R_true`` is below ``tol_cpar`` CPAR.
    """
    import cv2

    from vsaa.dataset import Dataset

    ds = Dataset.open(root)
    frames = list(ds.frames)
    if len(frames) < 2:
        return CheckResult("flyover", True, "fewer than 2 frames: nothing to check", {"n_pairs": 0})
    K = ds.K
    cpar = ds.camera.cpar_deg_per_px
    sift = cv2.SIFT_create(nfeatures=0, contrastThreshold=0.02)
    pairs = [(frames[i], frames[i + k]) for k in range(1, max_step + 1) for i in range(len(frames) - k)]
    pairs = pairs[:max_pairs]
    feats = {}
    for f in sorted({x for p in pairs for x in p}):
        feats[f] = sift.detectAndCompute(cv2.cvtColor(ds.read_frame(f), cv2.COLOR_RGB2GRAY), None)
    errs, raw, rms, details = [], [], [], []
    for a, b in pairs:
        (ka, da), (kb, db) = feats[a], feats[b]
        if da is None or db is None or len(ka) < 8 or len(kb) < 8:
            details.append(f"pair {a}-{b}: too few SIFT features")
            continue
        m = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
        good = [x[0] for x in m if len(x) == 2 and x[0].distance < 0.8 * x[1].distance]
        if len(good) < 15:
            details.append(f"pair {a}-{b}: {len(good)} matches (< 15)")
            continue
        # OpenCV keypoints use the dataset's pixel convention (integer = pixel centre).
        pa = np.float64([ka[g.queryIdx].pt for g in good])
        pb = np.float64([kb[g.trainIdx].pt for g in good])
        E, inl = cv2.findEssentialMat(pa, pb, K, method=cv2.RANSAC, prob=0.9999, threshold=1.0)
        if E is None or inl is None or inl.sum() < 8:
            details.append(f"pair {a}-{b}: five-point found no essential matrix")
            continue
        inl = inl.ravel().astype(bool)
        Rt = ds.cam_from_world(b).R @ ds.cam_from_world(a).R.T  # cam_b from cam_a
        R1, R2, t = cv2.decomposeEssentialMat(E[:3])
        R0 = min((R1, R2), key=_rotation_angle_deg)
        R, r = _refine_relative_pose(R0, t, pa[inl], pb[inl], K)
        raw.append(_rotation_angle_deg(R0.T @ Rt))
        errs.append(_rotation_angle_deg(R.T @ Rt))
        rms.append(r)
    if not errs:
        return CheckResult("flyover", False, "no frame pair gave a rotation estimate", {"n_pairs": 0}, details)
    med = float(np.median(errs))
    ok = med < tol_cpar * cpar
    return CheckResult("flyover", ok, f"{len(errs)} pairs (1..{max_step} frames apart): median rotation error "
                       f"{med:.5f} deg = {med / cpar:.3f} CPAR (< {tol_cpar}); five-point alone "
                       f"{np.median(raw) / cpar:.3f} CPAR; Sampson rms {np.median(rms):.3f} px",
                       {"n_pairs": len(errs), "median_err_deg": med, "median_err_cpar": med / cpar,
                        "median_err_cpar_ransac_only": float(np.median(raw)) / cpar,
                        "median_sampson_rms_px": float(np.median(rms)),
                        "errors_deg": [float(e) for e in errs]}, details)


def check_render_code(root: Path, rerender: bool = False, frame: int | None = None,
                      timeout_s: float = 1800.0) -> CheckResult:
    """The render code that made the dataset against today's; with ``rerender``, one frame rendered again.

    Parameters
    ----------
    root : Path
        A finished dataset (metadata.json present).
    rerender : bool
        Where the code differs or is unknown: render ``frame`` again from the scenario ``metadata.json``
        records and compare it (else the result is a note).
    frame : int, optional
        The frame to re-render (default :func:`render.reproduce.probe_frame`: the intruder at its largest).
    timeout_s : float
        Limit of the re-render (a timeout is a failed comparison that says so).
    """
    import shutil
    import tempfile

    import tomli_w

    from vsaa.codehash import recorded_render_code, render_code_version

    meta = json.loads((root / "metadata.json").read_text(encoding="utf-8"))
    code, how = recorded_render_code(meta)
    now = render_code_version()
    figs = {"render_code": code, "known_by": how, "render_code_now": now,
            "cpu": (meta.get("versions") or {}).get("cpu")}
    made = f"made by render code {code} ({how})" if code else "the render code that made it is not known (no " \
        "render_code, and its git_commit is not in this repository)"
    if code == now:
        return CheckResult("render code", True, f"made by today's render code {now} ({how})", figs)
    if not rerender:
        return CheckResult("render code", True, f"{made}; today's is {now}: its pixels may differ from a fresh "
                           "render (`vsaa check --rerender` renders one frame again to compare)", figs, note=True)
    if not isinstance(meta.get("scenario"), dict):
        return CheckResult("render code", False, f"{made}; metadata.json records no scenario to re-render", figs)
    from vsaa.commands import _drop_none

    from .reproduce import verify_by_rerender

    scratch = Path(tempfile.mkdtemp(prefix="vsaa_check_rerender_"))
    try:
        toml_path = scratch / "scenario.toml"
        toml_path.write_text(tomli_w.dumps(_drop_none(meta["scenario"])), encoding="utf-8")
        cmp, frame = verify_by_rerender(toml_path, root, scratch / "ds", frame=frame, timeout_s=timeout_s)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    figs.update({"rerendered_frame": frame, "compared_by": cmp.mode})
    if cmp.worst_frame is not None:
        figs["mean_abs_levels"] = float(cmp.worst_frame.mean_abs_levels)
    verdict = "the same" if cmp.ok else "not the same"
    return CheckResult("render code", bool(cmp.ok), f"{made}; today's {now} rendered frame {frame} again: "
                       f"{verdict} ({cmp.reason}; compared by {cmp.mode})", figs)


def _check_readable(root: Path) -> None:
    """Files the checks parse must parse: else one DatasetError naming the file and field (exit 2), not a
    traceback half-way through the checks."""
    import pandas as pd

    from vsaa.dataset import DatasetError, read_csv_checked, read_json_object

    meta_p = root / "metadata.json"
    if meta_p.is_file():
        meta = read_json_object(meta_p)
        cs = meta.get("checksums")
        if not isinstance(cs, dict) or not isinstance(cs.get("files"), dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in cs["files"].items()):
            raise DatasetError(f"{meta_p}: checksums.files is missing or not an object of path: sha256 strings")
        if not isinstance(meta.get("kind", ""), str):
            raise DatasetError(f"{meta_p}: kind = {meta['kind']!r} is not allowed; expected a string")
    gt_p = root / "groundtruth.csv"
    if not gt_p.is_file():
        raise DatasetError(f"{gt_p}: groundtruth.csv is missing")
    gt = read_csv_checked(gt_p, "groundtruth.csv")
    need = ["frame"]
    if meta_p.is_file() and meta.get("kind") in ("encounter", "sweep"):
        need += ["left_u", "left_v", "right_u", "right_v", "left_visible", "right_visible", "alpha_true_deg"]
    missing = [c for c in need if c not in gt.columns]
    if missing:
        raise DatasetError(f"{gt_p}: missing columns {missing}")
    for c in need:
        v = pd.to_numeric(gt[c], errors="coerce")
        bad = v.isna() & gt[c].notna()
        if c == "frame":
            bad |= v.isna() | (v % 1 != 0) | (v < 0)
        if bad.any():
            i = int(np.argmax(bad.to_numpy()))
            raise DatasetError(f"{gt_p}: row {i + 2}, column {c}: {gt[c].iloc[i]!r} is not a number")
    if (root / "targets.csv").is_file():
        tp = read_csv_checked(root / "targets.csv", "targets.csv")
        missing = [c for c in ("frame", "target_id", "u", "v") if c not in tp.columns]
        if missing:
            raise DatasetError(f"{root / 'targets.csv'}: missing columns {missing}")


def check_dataset(root, flyover_tol_cpar: float = 0.1, rerender: bool = False) -> CheckReport:
    """All checks that apply to the dataset's kind (``flyover_tol_cpar``: SPEC §6.3 default 0.1), and the render
    code (``rerender``: :func:`check_render_code`)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such dataset folder")
    _check_readable(root)
    results = [check_files(root)]
    if not results[0].ok and not (root / "metadata.json").is_file():
        return CheckReport(root, results)
    kind = json.loads((root / "metadata.json").read_text()).get("kind")
    if (root / "targets.csv").is_file():
        results.append(check_calibration(root))
    if kind in ("encounter", "sweep"):
        results.append(check_wingtips(root))
    if kind == "flyover":
        results.append(check_flyover(root, tol_cpar=flyover_tol_cpar))
    results.append(check_render_code(root, rerender=rerender))
    return CheckReport(root, results)
