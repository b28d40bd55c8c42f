"""AOT groundtruth.json: the schema the challenge's code reads, boxes from the masks, horizon labels."""

import copy
import json
import math

import cv2
import numpy as np
import pandas as pd
import pytest
from fixture_paths import need_fixture as _need

from vsaa.camera import Camera
from vsaa.conventions import BODY_FROM_CAM_FORWARD, RigidTransform
from vsaa.dataset import Dataset
from vsaa.export import aot_groundtruth, export_dataset, merge_aot_groundtruth, validate_aot_groundtruth
from vsaa.export.aot import aot_img_name, flight_id_of, horizon_dip_deg, horizon_label


def _frames_as_the_metrics_read_them(doc):
    """The challenge's normalisation, re-stated: entities flattened with '_' and bb -> left/top/right/bottom."""
    df = pd.json_normalize(list(doc["samples"].values()), record_path="entities",
                           meta=[["metadata", "resolution", "width"], ["metadata", "resolution", "height"]], sep="_")
    bb = df["bb"] if "bb" in df else pd.Series([np.nan] * len(df))
    df["gt_left"] = [b[0] if isinstance(b, list) else np.nan for b in bb]
    df["gt_top"] = [b[1] if isinstance(b, list) else np.nan for b in bb]
    df["gt_right"] = [b[0] + b[2] if isinstance(b, list) else np.nan for b in bb]
    df["gt_bottom"] = [b[1] + b[3] if isinstance(b, list) else np.nan for b in bb]
    return df.rename(columns={"blob_frame": "frame", "blob_range_distance_m": "range_distance_m",
                              "labels_is_above_horizon": "is_above_horizon"})


@pytest.mark.parametrize("name", ["encounter", "tiny-sweep"])
def test_groundtruth_follows_the_schema_and_the_masks(name):
    root = _need(name)
    doc = aot_groundtruth(Dataset.open(root))
    assert validate_aot_groundtruth(doc) == []
    json.dumps(doc, allow_nan=False)
    ds = Dataset.open(root)
    fid = flight_id_of(ds.dataset_id)
    assert list(doc["samples"]) == [fid]
    meta = doc["samples"][fid]["metadata"]
    assert meta["resolution"] == {"width": ds.camera.width_px, "height": ds.camera.height_px}
    dt = float(np.median(np.diff(ds.groundtruth.t_s)))
    assert meta["fps"] == pytest.approx(1 / dt) and meta["number_of_frames"] == len(ds.groundtruth)
    assert meta["duration"] == pytest.approx(len(ds.groundtruth) * dt * 1000)  # ms, as AOT's 1199 -> 119900
    df = _frames_as_the_metrics_read_them(doc)
    assert df["img_name"].nunique() == len(ds.groundtruth)  # FPPI counts images by unique img_name
    gt = pd.read_csv(root / "groundtruth.csv", float_precision="round_trip").set_index("frame")
    for r in df.itertuples():
        assert r.flight_id == fid and r.img_name == aot_img_name(r.time, fid)
        assert r.time == round(gt.loc[r.frame, "t_s"] * 1e9)
        m = cv2.imread(str(root / "masks" / f"{r.frame:06d}.png"), cv2.IMREAD_UNCHANGED) > 0
        if not m.any():
            assert math.isnan(r.gt_left)
            continue
        ys, xs = np.nonzero(m)
        assert (r.gt_left, r.gt_top, r.gt_right, r.gt_bottom) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        assert r.range_distance_m == gt.loc[r.frame, "range_m"]  # planned: a number, not NaN
        assert r.is_above_horizon in (-1, 0, 1) and r.id == "Airplane1"
    assert len(df.query("range_distance_m == range_distance_m")) == int(df["id"].notna().sum())


def test_sweep_above_horizon_and_span():
    doc = aot_groundtruth(_need("tiny-sweep"))
    (s,) = doc["samples"].values()
    # 1 km away, 5 deg above the level line at 300 m: clearly above the 0.56 deg dip
    assert [e["labels"]["is_above_horizon"] for e in s["entities"]] == [1, 1, 1, 1]
    assert all(e["span_px"] > 0 for e in s["entities"])


def test_flyover_has_object_free_frames():
    doc = aot_groundtruth(_need("flyover"))
    assert validate_aot_groundtruth(doc) == []
    (s,) = doc["samples"].values()
    assert len(s["entities"]) == 4 and not any("id" in e or "bb" in e for e in s["entities"])


def test_validator_finds_broken_fields():
    doc = aot_groundtruth(_need("encounter"))
    (fid,) = doc["samples"]

    def broken(edit):
        d = copy.deepcopy(doc)
        edit(d["samples"][fid]["entities"][0])
        return validate_aot_groundtruth(d)

    assert any("bb" in e for e in broken(lambda e: e.update(bb=[1.0, 2.0, 0.0, 3.0])))
    assert any("leaves" in e for e in broken(lambda e: e.update(bb=[470.0, 2.0, 20.0, 3.0])))
    assert any("is_above_horizon" in e for e in broken(lambda e: e["labels"].update(is_above_horizon=2)))
    assert any("img_name" in e for e in broken(lambda e: e.update(img_name="000000.png")))
    assert any("time" in e for e in broken(lambda e: e.update(time=0.5)))
    assert any("range_distance_m" in e for e in broken(lambda e: e["blob"].update(range_distance_m=-3.0)))
    assert any("flight_id" in e for e in broken(lambda e: e.update(flight_id="other")))
    d = copy.deepcopy(doc)
    e0, e1 = d["samples"][fid]["entities"][:2]
    e1.update(time=e0["time"], img_name=e0["img_name"])  # two frames, one image name: FPPI would miscount
    assert any("also names frame" in e for e in validate_aot_groundtruth(d))
    assert validate_aot_groundtruth({"samples": {}}) != []


def test_merge_refuses_the_same_flight_twice():
    a = aot_groundtruth(_need("encounter"))
    b = aot_groundtruth(_need("tiny-sweep"))
    m = merge_aot_groundtruth([a, b])
    assert len(m["samples"]) == 2 and validate_aot_groundtruth(m) == []
    with pytest.raises(ValueError, match="twice"):
        merge_aot_groundtruth([a, a])


def test_flight_id_is_safe():
    assert flight_id_of("render-tiny-encounter-s21-01830731b1fc") == "render-tiny-encounter-s21-01830731b1fc"
    assert flight_id_of('a b/"c') == "a_b__c"


def _level_camera(alt_m=300.0):
    cam = Camera(width_px=200, height_px=100, hfov_deg=40.0)
    R_world_from_cam = BODY_FROM_CAM_FORWARD  # looking north, level
    C = np.array([0.0, 0.0, -alt_m])
    return cam, RigidTransform(R_world_from_cam, C).inverse()


def test_horizon_dip_and_labels():
    assert horizon_dip_deg(300.0) == pytest.approx(0.556, abs=1e-3)
    assert horizon_dip_deg(-5.0) == 0.0
    cam, cfw = _level_camera()
    K = cam.K
    v_h = K[1, 2] + K[1, 1] * math.tan(math.radians(horizon_dip_deg(300.0)))  # horizon row
    m = np.zeros((100, 200), bool)
    m[10:14, 90:110] = True
    assert horizon_label(m, K, cfw) == 1
    m[:] = False
    m[90:95, 90:110] = True
    assert horizon_label(m, K, cfw) == -1
    m[:] = False
    r = round(v_h)
    m[r - 2:r + 3, 90:110] = True  # straddles the horizon line
    assert horizon_label(m, K, cfw) == 0
    m[:] = False
    m[r - 5:r - 3, 90:110] = True  # two rows above: clear by more than the 1 px margin
    assert horizon_label(m, K, cfw) == 1
    with pytest.raises(ValueError, match="empty"):
        horizon_label(np.zeros((100, 200), bool), K, cfw)


def test_export_writes_starter_kit_layout(tmp_path):
    root = _need("encounter")
    res = export_dataset(root, "aot", tmp_path / "aot")
    doc = json.loads((res.out / "ImageSets" / "groundtruth.json").read_text())
    (fid, s), = doc["samples"].items()
    for e in s["entities"]:
        img = res.out / "Images" / fid / e["img_name"]
        assert img.read_bytes() == (root / e["frame_file"]).read_bytes()  # the link resolves to the frame
    assert res.n_objects == 4
