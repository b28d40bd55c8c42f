"""Crop windows of the labelling tool (no browser, no server)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from labeltool.data import CropOptions, LabelDataset


def _dataset(root, boxes, W=1920, H=1080, gt_centroids=None):
    (root / "frames").mkdir(parents=True)
    (root / "masks").mkdir()
    K = [[2058.7, 0, (W - 1) / 2], [0, 2058.7, (H - 1) / 2], [0, 0, 1]]
    (root / "metadata.json").write_text(json.dumps({"camera": {"width_px": W, "height_px": H, "K": K}}))
    rows = ["frame,centroid_u,centroid_v"]
    for f, box in enumerate(boxes):
        cv2.imwrite(str(root / "frames" / f"{f:06d}.png"), np.zeros((H, W, 3), np.uint8))
        mask = np.zeros((H, W), np.uint8)
        if box is not None:
            u0, v0, u1, v1 = box
            mask[v0:v1 + 1, u0:u1 + 1] = 255
            cv2.imwrite(str(root / "masks" / f"{f:06d}.png"), mask)
        c = (gt_centroids or {}).get(f, (np.nan, np.nan))
        rows.append(f"{f},{c[0]},{c[1]}")
    (root / "groundtruth.csv").write_text("\n".join(rows) + "\n")
    return LabelDataset(root)


def test_crop_sizes_and_clamping(tmp_path):
    ds = _dataset(tmp_path / "ds", [(950, 530, 964, 536),      # 15 px wide: 64 px at 12x
                                    (700, 400, 899, 459),      # 200 px wide: 224 px at 3x
                                    (0, 0, 10, 4),             # in the corner: clamped to the image
                                    (1900, 1070, 1919, 1079),
                                    None],                     # no mask, centroid from ground truth
                  gt_centroids={4: (100.0, 1000.0)})
    w = [ds.crop_window(f) for f in range(5)]
    assert (w[0].width_px, w[0].magnification, w[0].source) == (64, 12, "mask")
    assert w[0].x0_px <= 950 and w[0].x0_px + 63 >= 964
    assert abs((w[0].x0_px + 31.5) - 957) <= 0.5 and abs((w[0].y0_px + 31.5) - 533) <= 0.5
    assert (w[1].width_px, w[1].magnification) == (224, 3)
    assert w[1].x0_px <= 700 - 12 and w[1].x0_px + 223 >= 899 + 12
    assert (w[2].x0_px, w[2].y0_px) == (0, 0)
    assert (w[3].x0_px + w[3].width_px, w[3].y0_px + w[3].height_px) == (1920, 1080)
    assert w[4].source == "centroid" and w[4].x0_px <= 100 <= w[4].x0_px + 63
    assert w[4].y0_px + w[4].height_px <= 1080


def test_crop_options_validated():
    with pytest.raises(ValueError, match="min_size_px"):
        CropOptions(min_size_px=0)
    with pytest.raises(TypeError):
        CropOptions(64)  # keyword only


def test_frame_not_in_dataset(tmp_path):
    ds = _dataset(tmp_path / "ds", [None])
    with pytest.raises(ValueError, match="frame"):
        ds.crop_window(5)
    assert ds.crop_window(0).source == "image_centre"
