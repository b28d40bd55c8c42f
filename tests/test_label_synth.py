"""Test helper: a tiny synthetic dataset in the SPEC §5 layout for the labelling-tool tests.

Used only until / unless a rendered fixture exists under tests/fixtures/. The intruder is a
supersampled (anti-aliased) dark wing bar with a fuselage, 15 px span in a 1920 x 1080 frame, with
sub-pixel wingtip positions; masks are its exact coverage (> 0).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from vsaa.camera import preset

SS = 8  # supersampling factor


def _quad(p, q, half_w):
    d = (q - p) / np.linalg.norm(q - p)
    n = np.array([-d[1], d[0]]) * half_w
    return np.array([p + n, q + n, q - n, p - n])


def _draw_intruder(patch_shape, origin_uv, left, right):
    """Coverage (0..1) of the intruder in a patch whose top-left pixel centre is ``origin_uv``."""
    h, w = patch_shape
    big = np.zeros((h * SS, w * SS), np.uint8)

    def to_big(uv):  # pixel-centre uv -> supersampled pixel-centre coords
        return (np.asarray(uv) - origin_uv + 0.5) * SS - 0.5

    span = np.linalg.norm(right - left)
    mid = 0.5 * (left + right)
    d = (right - left) / span
    nrm = np.array([-d[1], d[0]])
    polys = [_quad(left, right, 0.8),                                     # wing, flat ends at the tips
             _quad(mid - nrm * 0.45 * span, mid + nrm * 0.25 * span, 1.0),  # fuselage
             _quad(mid + nrm * 0.23 * span - d * 0.15 * span, mid + nrm * 0.23 * span + d * 0.15 * span, 0.6)]
    for poly in polys:
        pts = np.round(to_big(poly) * 16).astype(np.int32)
        cv2.fillPoly(big, [pts], 255, lineType=cv2.LINE_8, shift=4)
    cov = big.reshape(h, SS, w, SS).mean(axis=(1, 3)) / 255.0
    return cov


def build_dataset(root, *, n_frames=4, span_px=15.0, seed=7, with_empty_frame=True):
    """Write a synthetic dataset and return its ground truth as a list of dicts.

    Parameters
    ----------
    root : Path
        Folder to create (must not exist or be empty).
    n_frames : int
        Frames with an intruder; one more frame without it when ``with_empty_frame``.
    span_px : float
        Tip-to-tip distance in pixels.

    Returns
    -------
    list of dict, one per frame: frame, left (2,), right (2,), centroid (2,)
    """
    root = Path(root)
    (root / "frames").mkdir(parents=True, exist_ok=True)
    (root / "masks").mkdir(exist_ok=True)
    cam = preset("hd1080_50")
    W, H = cam.width_px, cam.height_px
    rng = np.random.default_rng(seed)
    sky = np.linspace(235, 170, H)[:, None] * np.ones((1, W))
    rows, truth = [], []
    total = n_frames + (1 if with_empty_frame else 0)
    for f in range(total):
        img = np.repeat((sky + rng.normal(0, 1.5, (H, W)))[..., None], 3, axis=2)
        img[..., 0] += 12  # bluish (BGR)
        mask = np.zeros((H, W), np.uint8)
        row = {"frame": f, "t_s": f * 0.01}
        if f < n_frames:
            c = np.array([rng.uniform(300, W - 300), rng.uniform(200, H - 200)])
            ang = np.radians(rng.uniform(-25, 25))
            d = np.array([np.cos(ang), np.sin(ang)])
            left, right = c - d * span_px / 2, c + d * span_px / 2
            o = np.floor(c).astype(int) - 24
            cov = _draw_intruder((48, 48), o.astype(float), left, right)
            sl = (slice(o[1], o[1] + 48), slice(o[0], o[0] + 48))
            for ch, val in enumerate((70, 60, 55)):
                img[sl + (ch,)] = img[sl + (ch,)] * (1 - cov) + val * cov
            mask[sl] = np.where(cov > 0, 255, 0).astype(np.uint8)
            row.update(left_u=left[0], left_v=left[1], right_u=right[0], right_v=right[1],
                       centroid_u=c[0], centroid_v=c[1], left_visible=1, right_visible=1, in_frame=1)
            truth.append({"frame": f, "left": left, "right": right, "centroid": c})
        else:
            row.update(left_u=np.nan, left_v=np.nan, right_u=np.nan, right_v=np.nan, centroid_u=np.nan,
                       centroid_v=np.nan, left_visible=0, right_visible=0, in_frame=0)
        rows.append(row)
        cv2.imwrite(str(root / "frames" / f"{f:06d}.png"), np.clip(img, 0, 255).astype(np.uint8))
        cv2.imwrite(str(root / "masks" / f"{f:06d}.png"), mask)
    # alpha_true from the exact tips through the same estimator the report uses
    import pandas as pd

    from labeltool.report import alpha_deg
    df = pd.DataFrame(rows)
    a = np.full(len(df), np.nan)
    ok = df["in_frame"] == 1
    a[ok.to_numpy()] = alpha_deg(df.loc[ok, ["left_u", "left_v"]].to_numpy(),
                                 df.loc[ok, ["right_u", "right_v"]].to_numpy(), cam.K)[0]
    df["alpha_true_deg"] = a
    df.to_csv(root / "groundtruth.csv", index=False, float_format="%.12g")
    # a level forward camera looking north: R_cam_from_world = R_body_from_cam^T (body = world axes)
    from vsaa.conventions import BODY_FROM_CAM_FORWARD
    pose = {"R": BODY_FROM_CAM_FORWARD.T.tolist(), "t": [0.0, 0.0, 0.0]}
    meta = {"kind": "synthetic test dataset (labeltool tests)", "camera": cam.to_dict(), "seed": seed,
            "cam_from_world": [pose] * total}
    (root / "metadata.json").write_text(json.dumps(meta, indent=1))
    return truth


def test_synthetic_mask_contains_tips(tmp_path):
    truth = build_dataset(tmp_path / "ds", n_frames=2, with_empty_frame=True)
    assert len(truth) == 2
    for t in truth:
        mask = cv2.imread(str(tmp_path / "ds" / "masks" / f"{t['frame']:06d}.png"), cv2.IMREAD_GRAYSCALE)
        _, xs = np.nonzero(mask)
        # the extreme mask pixels lie within 1 px of the tips along the wing direction
        span = np.hypot(*(t["right"] - t["left"]))
        assert 14.0 <= span <= 16.0
        assert xs.min() - 1 <= min(t["left"][0], t["right"][0]) <= xs.min() + 1
        assert xs.max() - 1 <= max(t["left"][0], t["right"][0]) <= xs.max() + 1
    empty = cv2.imread(str(tmp_path / "ds" / "masks" / "000002.png"), cv2.IMREAD_GRAYSCALE)
    assert empty.max() == 0
