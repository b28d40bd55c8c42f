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


def _detections_file(path, boxes):
    """A `vsaa detect` file with one declared candidate per box (centre, larger side) and a weaker one."""
    rows = ["frame,candidate_id,u,v,size_px,score,above_horizon,detected"]
    for f, box in enumerate(boxes):
        if box is None:
            continue
        u0, v0, u1, v1 = box
        rows.append(f"{f},0,{(u0 + u1) / 2},{(v0 + v1) / 2},{max(u1 - u0 + 1, v1 - v0 + 1)},9.0,1,1")
        rows.append(f"{f},1,5.0,5.0,3.0,1.0,1,0")   # not declared: never centres the crop
    path.write_text("\n".join(rows) + "\n")
    return path


BOXES = [(950, 530, 964, 536),      # 15 px wide: 64 px at 12x
         (700, 400, 899, 459),      # 200 px wide: 224 px at 3x
         (0, 0, 10, 4),             # in the corner: clamped to the image
         (1900, 1070, 1919, 1079),
         None]                      # no detection (mask and centroid exist but must not be used)


def test_crop_centred_on_detection_sizes_and_clamping(tmp_path):
    ds0 = _dataset(tmp_path / "ds", BOXES, gt_centroids={4: (100.0, 1000.0)})
    ds = LabelDataset(ds0.root, detections=_detections_file(tmp_path / "det.csv", BOXES))
    w = [ds.crop_window(f) for f in range(5)]
    assert (w[0].width_px, w[0].magnification, w[0].source) == (64, 12, "detection")
    assert w[0].x0_px <= 950 and w[0].x0_px + 63 >= 964
    assert abs((w[0].x0_px + 31.5) - 957) <= 0.5 and abs((w[0].y0_px + 31.5) - 533) <= 0.5
    assert (w[1].width_px, w[1].magnification) == (224, 3)
    assert w[1].x0_px <= 700 - 12 and w[1].x0_px + 223 >= 899 + 12
    assert (w[2].x0_px, w[2].y0_px) == (0, 0)
    assert (w[3].x0_px + w[3].width_px, w[3].y0_px + w[3].height_px) == (1920, 1080)
    # no detection: the image centre, not the ground-truth centroid (100, 1000) nor a mask
    assert w[4].source == "image_centre" and abs(w[4].x0_px + 31.5 - 959.5) <= 0.5


def test_crop_never_placed_by_ground_truth(tmp_path):
    """Masks and ground-truth centroids exist, but without detections or a click the crop is centred."""
    ds = _dataset(tmp_path / "ds", BOXES, gt_centroids={f: (100.0, 1000.0) for f in range(5)})
    for f in range(5):
        w = ds.crop_window(f)
        assert w.source == "image_centre"
        assert (w.x0_px, w.y0_px) == (928, 508)


def test_crop_centred_on_the_annotators_click(tmp_path):
    ds = _dataset(tmp_path / "ds", BOXES)
    w = ds.crop_window(1, (300.0, 200.0))
    assert w.source == "click" and abs(w.x0_px + 31.5 - 300) <= 0.5 and abs(w.y0_px + 31.5 - 200) <= 0.5
    assert ds.crop_window(1).source == "image_centre"   # a click is not cached as the frame's crop
    with pytest.raises(ValueError, match="centre_uv"):
        ds.crop_window(1, (5000.0, 10.0))


def test_detections_file_checked(tmp_path):
    ds = _dataset(tmp_path / "ds", BOXES[:2])
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,u,v\n0,1,2\n")
    with pytest.raises(ValueError, match="lacks columns"):
        LabelDataset(ds.root, detections=bad)
    other = _detections_file(tmp_path / "other.csv", BOXES)   # frames 2, 3 are not in this dataset
    with pytest.raises(ValueError, match="not in"):
        LabelDataset(ds.root, detections=other)
    # the same frame numbers, but `vsaa detect`'s sidecar says they were detected on another dataset
    mine = _detections_file(tmp_path / "mine.csv", BOXES[:2])
    mine.with_suffix(".json").write_text(json.dumps({"method": "sense", "dataset_id": "ds"}))
    assert set(LabelDataset(ds.root, detections=mine).detections) == {0, 1}
    mine.with_suffix(".json").write_text(json.dumps({"method": "sense", "dataset_id": "headon-s7-0123"}))
    with pytest.raises(ValueError, match="another dataset.*'headon-s7-0123'.*'ds'"):
        LabelDataset(ds.root, detections=mine)
    mine.with_suffix(".json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="mine.json: expected a JSON object"):
        LabelDataset(ds.root, detections=mine)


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
