"""YOLO-pose export in the ultralytics layout, checked by ultralytics' label rules (see vsaa.export.yolo).

ultralytics itself is not installed: it pulls in PyTorch (gigabytes) to import even its label reader,
so these tests restate its rules (verify_image_label, check_det_dataset) instead of calling it.
"""

import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml
from fixture_paths import need_fixture as _need

from vsaa.export import export_dataset, validate_yolo_folder
from vsaa.export.yolo import label_line


def _img2label(p: str) -> str:
    """ultralytics' rule: the last /images/ in the path becomes /labels/, the extension .txt."""
    sa, sb = f"{os.sep}images{os.sep}", f"{os.sep}labels{os.sep}"
    return sb.join(p.rsplit(sa, 1)).rsplit(".", 1)[0] + ".txt"


@pytest.mark.parametrize("name", ["encounter", "tiny-sweep"])
def test_labels_are_normalised_mask_boxes_and_tips(name, tmp_path):
    root = _need(name)
    res = export_dataset(root, "yolo", tmp_path / "y")
    out = res.out
    assert validate_yolo_folder(out) == []
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert data["kpt_shape"] == [2, 3] and data["flip_idx"] == [1, 0] and data["names"] == {0: "intruder"}
    assert "path" not in data and data["train"] == "images" and data["val"] == "images"
    gt = pd.read_csv(root / "groundtruth.csv").set_index("frame")
    H, W = cv2.imread(str(root / "frames" / "000000.png")).shape[:2]
    images = sorted((out / "images").glob("*.png"))
    assert len(images) == len(gt)
    for im in images:
        f = int(im.stem)
        assert im.read_bytes() == (root / "frames" / im.name).read_bytes()
        lb = Path(_img2label(str(im)))
        assert lb == out / "labels" / f"{im.stem}.txt" and lb.is_file()
        rows = [r.split() for r in lb.read_text().splitlines()]
        m = cv2.imread(str(root / "masks" / im.name), cv2.IMREAD_UNCHANGED) > 0
        if not m.any():
            assert rows == []
            continue
        (r,) = rows
        assert len(r) == 11 and r[0] == "0"
        cx, cy, w, h = (float(x) for x in r[1:5])
        ys, xs = np.nonzero(m)
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1  # corner convention
        assert cx == pytest.approx((x0 + x1) / 2 / W, abs=1e-6) and w == pytest.approx((x1 - x0) / W, abs=1e-6)
        assert cy == pytest.approx((y0 + y1) / 2 / H, abs=1e-6) and h == pytest.approx((y1 - y0) / H, abs=1e-6)
        for i, side in ((5, "left"), (8, "right")):
            vis = int(r[i + 2])
            if vis:
                assert float(r[i]) == pytest.approx((gt.loc[f, f"{side}_u"] + 0.5) / W, abs=1e-6)
                assert float(r[i + 1]) == pytest.approx((gt.loc[f, f"{side}_v"] + 0.5) / H, abs=1e-6)
            else:
                assert r[i:i + 3] == ["0.000000", "0.000000", "0"]
    assert res.n_objects == sum(1 for p in (out / "labels").glob("*.txt") if p.read_text().strip())


def test_flyover_gives_background_images(tmp_path):
    out = export_dataset(_need("flyover"), "yolo", tmp_path / "y").out
    assert validate_yolo_folder(out) == []
    labels = sorted((out / "labels").glob("*.txt"))
    assert len(labels) == 4 and all(p.read_text() == "" for p in labels)


def test_copy_images_makes_real_files(tmp_path):
    out = export_dataset(_need("encounter"), "yolo", tmp_path / "y", copy_images=True).out
    ims = list((out / "images").glob("*.png"))
    assert ims and not any(p.is_symlink() for p in ims)


def test_label_line_edges():
    # a tip exactly on the image's left edge (u = -0.5) maps to 0; one out of the image is 0 0 0
    line = label_line([0.0, 0.0, 10.0, 5.0], [-0.5, 2.0, 2, 0, 0, 0], 100, 50)
    vals = line.split()
    assert vals[:5] == ["0", "0.050000", "0.050000", "0.100000", "0.100000"]
    assert vals[5:8] == ["0.000000", "0.050000", "2"] and vals[8:] == ["0.000000", "0.000000", "0"]


def test_validator_catches_what_ultralytics_rejects(tmp_path):
    out = export_dataset(_need("encounter"), "yolo", tmp_path / "y").out
    lb = out / "labels" / "000000.txt"
    good = lb.read_text()
    for bad, what in (("0 0.5 0.5 0.1 0.1 0.2 0.2 2\n", "columns"),
                      (good.replace("0 ", "0 -", 1).replace("-0.", "-0.", 1), "negative"),
                      ("0 1.5 0.5 0.1 0.1 0.2 0.2 2 0.3 0.3 2\n", "above 1"),
                      ("1 0.5 0.5 0.1 0.1 0.2 0.2 2 0.3 0.3 2\n", "class"),
                      ("0 0.5 0.5 0.1 0.1 0.2 0.2 3 0.3 0.3 2\n", "visibility"),
                      (good + good, "duplicate")):
        lb.write_text(bad)
        errs = validate_yolo_folder(out)
        assert any(what in e for e in errs), (what, errs)
    lb.write_text(good)
    assert validate_yolo_folder(out) == []
    (out / "data.yaml").write_text("train: images\nval: images\nnames: {0: intruder}\nkpt_shape: [2, 3]\n"
                                   "flip_idx: [0, 0]\n")
    assert any("flip_idx" in e for e in validate_yolo_folder(out))
