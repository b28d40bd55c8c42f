"""COCO export read back by pycocotools: masks pixel for pixel, corner-convention boxes, one writer."""

import json
from types import SimpleNamespace

import cv2
import numpy as np
import pandas as pd
import pytest
from fixture_paths import need_fixture as _need
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from vsaa.export import export_dataset
from vsaa.export.coco import CocoInstance, coco_document, tips_bbox

INTRUDER = ["encounter", "tiny-sweep"]


def _mask(root, f):
    return cv2.imread(str(root / "masks" / f"{f:06d}.png"), cv2.IMREAD_UNCHANGED) > 0


@pytest.fixture(params=INTRUDER)
def exported(request, tmp_path):
    root = _need(request.param)
    out = tmp_path / "coco.json"
    res = export_dataset(root, "coco", out)
    assert res.out == out and out.is_file()
    return root, out


def test_pycocotools_reads_masks_pixel_for_pixel(exported):
    root, out = exported
    coco = COCO(str(out))
    gt = pd.read_csv(root / "groundtruth.csv")
    assert sorted(coco.getImgIds()) == sorted(gt.frame.tolist())
    n_ann = 0
    for f in gt.frame:
        mask = _mask(root, int(f))
        ann_ids = coco.getAnnIds(imgIds=[int(f)])
        if not mask.any():
            assert ann_ids == []
            continue
        (ann,) = coco.loadAnns(ann_ids)
        n_ann += 1
        back = coco.annToMask(ann).astype(bool)
        assert back.shape == mask.shape and np.array_equal(back, mask)
        ys, xs = np.nonzero(mask)
        # COCO corner convention: pixel (j, i) covers [j, j+1) x [i, i+1)
        assert ann["bbox"] == [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1),
                               float(ys.max() - ys.min() + 1)]
        assert ann["area"] == float(mask.sum())
        assert ann["iscrowd"] == 0 and ann["category_id"] == 1
    assert n_ann > 0


def test_keypoints_stay_pixel_centre_and_match_groundtruth(exported):
    root, out = exported
    doc = json.loads(out.read_text())
    gt = pd.read_csv(root / "groundtruth.csv", float_precision="round_trip").set_index("frame")
    assert doc["categories"][0]["keypoints"] == ["left_wingtip", "right_wingtip"]
    for a in doc["annotations"]:
        row = gt.loc[a["image_id"]]
        k = a["keypoints"]
        for i, side in ((0, "left"), (3, "right")):
            assert k[i + 2] in (0, 1, 2)
            if k[i + 2]:
                assert k[i] == row[f"{side}_u"] and k[i + 1] == row[f"{side}_v"]  # not shifted by 0.5
            else:
                assert k[i:i + 3] == [0, 0, 0]
        assert a["num_keypoints"] == sum(1 for v in (k[2], k[5]) if v > 0)


def test_issue_example_leftmost_column(tmp_path):
    """Issue 17: a sweep mask whose leftmost pixel is column 1318 must give bbox[0] = 1318.0, not the
    pixel-centre 1317.5 the old writer wrote (the column is read from the mask, not assumed)."""
    root = _need("tiny-sweep")
    doc = json.loads(export_dataset(root, "coco", tmp_path / "c.json").out.read_text())
    ann = next(a for a in doc["annotations"] if a["image_id"] == 0)
    xs = np.nonzero(_mask(root, 0))[1]
    assert ann["bbox"][0] == float(xs.min()) and ann["bbox"][0] != xs.min() - 0.5


def test_cocoeval_scores_truth_against_itself_perfectly(exported, tmp_path):
    _, out = exported
    coco = COCO(str(out))
    anns = coco.loadAnns(coco.getAnnIds())
    for iou in ("bbox", "segm"):
        dets = coco.loadRes([{"image_id": a["image_id"], "category_id": 1, "score": 1.0,
                              **({"bbox": a["bbox"]} if iou == "bbox" else {"segmentation": a["segmentation"]})}
                             for a in anns])
        ev = COCOeval(coco, dets, iou)
        ev.params.areaRng = [[0, 1e10]]
        ev.params.areaRngLbl = ["all"]
        ev.evaluate()
        ev.accumulate()
        prec = ev.eval["precision"][:, :, 0, 0, -1]  # every IoU threshold and recall, class 1, all areas, 100 dets
        assert np.all(prec == 1.0), iou


def test_render_writer_uses_the_same_writer(tmp_path):
    """``render.writer.write_coco`` (the dataset's annotations.coco.json) and ``vsaa export`` agree."""
    from render.writer import write_coco
    from vsaa.dataset import Dataset

    root = _need("encounter")
    ds = Dataset.open(root)
    gt = pd.read_csv(root / "groundtruth.csv", float_precision="round_trip")  # the renderer's float64 values
    out = tmp_path / "ds"
    (out / "masks").mkdir(parents=True)
    for p in (root / "masks").glob("*.png"):
        (out / "masks" / p.name).write_bytes(p.read_bytes())
    write_coco(out, SimpleNamespace(camera=ds.camera, groundtruth=gt), "encounter")
    a = json.loads((out / "annotations.coco.json").read_text())
    b = json.loads(export_dataset(root, "coco", tmp_path / "e.json").out.read_text())
    assert a["annotations"] == b["annotations"] and a["images"] == b["images"]
    assert a["categories"] == b["categories"]
    assert all("segmentation" in x for x in a["annotations"])
    # the dataset's own file, written by the renderer from its in-memory plan, is the same document
    c = json.loads((root / "annotations.coco.json").read_text())
    assert c["annotations"] == b["annotations"] and c["images"] == b["images"]


def test_flyover_has_images_and_no_annotations(tmp_path):
    root = _need("flyover")
    out = export_dataset(root, "coco", tmp_path / "f.json").out
    coco = COCO(str(out))
    assert len(coco.getImgIds()) == 4 and coco.getAnnIds() == []


def test_labels_without_mask_get_tip_boxes_in_corner_convention():
    kps = [5.0, 6.0, 2, 9.0, 8.0, 1]
    assert tips_bbox(kps) == [5.0, 6.0, 5.0, 3.0]  # pixel (5, 6) .. pixel (9, 8) inclusive
    assert tips_bbox([0, 0, 0, 3.0, 4.0, 2]) == [3.0, 4.0, 1.0, 1.0]
    assert tips_bbox([0, 0, 0, 0, 0, 0]) is None
    doc = coco_document([0, 1], 20, 10, [CocoInstance(0, kps), CocoInstance(1, [0, 0, 0, 0, 0, 0])],
                        description="t")
    (a,) = doc["annotations"]  # nothing placed on frame 1: no annotation
    assert a["bbox"] == [5.0, 6.0, 5.0, 3.0] and "segmentation" not in a and a["num_keypoints"] == 2


def test_bad_instances_are_refused():
    with pytest.raises(ValueError, match="visibility"):
        coco_document([0], 20, 10, [CocoInstance(0, [1, 1, 3, 0, 0, 0])], description="t")
    with pytest.raises(ValueError, match="frame 5"):
        coco_document([0], 20, 10, [CocoInstance(5, [1, 1, 2, 0, 0, 0])], description="t")
    with pytest.raises(ValueError, match="mask"):
        coco_document([0], 20, 10, [CocoInstance(0, [1, 1, 2, 0, 0, 0], np.ones((5, 5), bool))], description="t")
