"""COCO export, agreement report and the label commands (no browser)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_label_synth import build_dataset

from labeltool.data import LabelDataset
from labeltool.report import _alpha_deg_local, agreement_report, alpha_deg, coco_keypoints, match_unordered
from labeltool.store import FrameLabel, LabelStore, Tip, read_labels


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("label_report") / "ds"
    truth = build_dataset(root, n_frames=4, with_empty_frame=True)
    return root, truth


def _write(root, name, labels):
    store = LabelStore(root, name)
    try:
        for lab in labels:
            store.put(lab)
    finally:
        store.close()


def _lab(frame, a, b, **kw):
    return FrameLabel(frame=frame, left=Tip(u=float(a[0]), v=float(a[1])), right=Tip(u=float(b[0]), v=float(b[1])),
                      done=True, seconds_spent=kw.get("secs", 10.0))


def test_match_unordered_swaps_by_total_distance():
    L, R = np.array([[0.0, 0.0]]), np.array([[10.0, 0.0]])
    el, er, sw = match_unordered([[10.0, 0.3]], [[0.4, 0.0]], L, R)   # given in the other order
    assert sw[0] and el[0] == pytest.approx(0.4) and er[0] == pytest.approx(0.3)
    el, er, sw = match_unordered([[0.0, 0.3]], [[10.4, 0.0]], L, R)
    assert not sw[0] and el[0] == pytest.approx(0.3) and er[0] == pytest.approx(0.4)


def test_local_alpha_matches_evaluation_direction():
    pytest.importorskip("evaluation.direction")
    from vsaa.camera import preset
    rng = np.random.default_rng(3)
    K = preset("hd1080_50").K
    c = rng.uniform([100, 100], [1800, 450], (200, 2))      # above the horizon row 539.5
    d = rng.normal(size=(200, 2))
    a, b = c - d * 5, c + d * 5
    ours = _alpha_deg_local(a, b, K)
    theirs, src = alpha_deg(a, b, K)
    assert src == "evaluation.direction"
    assert np.all(np.isfinite(ours))
    np.testing.assert_allclose(ours, theirs, atol=1e-9)
    np.testing.assert_allclose(_alpha_deg_local(b, a, K), ours, atol=1e-9)  # order does not matter


def test_report_errors_and_agreement(ds):
    root, truth = ds
    offset = np.array([0.3, 0.0])
    _write(root, "exact", [_lab(t["frame"], t["right"], t["left"]) for t in truth])         # swapped order
    _write(root, "shifted", [_lab(t["frame"], t["left"] + offset, t["right"] + offset, secs=4.0) for t in truth[:3]])
    rep = agreement_report(root)
    by = {r["annotator"]: r for r in rep.annotators}
    assert set(by) == {"exact", "shifted"}
    assert by["exact"]["n_compared"] == 4 and by["exact"]["n_swapped"] == 4
    assert by["exact"]["tip_err_max_px"] == pytest.approx(0.0, abs=1e-4)
    assert by["exact"]["alpha_err_mean_abs_deg"] == pytest.approx(0.0, abs=1e-3)
    assert by["shifted"]["n_compared"] == 3 and by["shifted"]["n_swapped"] == 0
    assert by["shifted"]["tip_err_mean_px"] == pytest.approx(0.3, abs=1e-4)
    assert by["shifted"]["seconds_per_frame"] == pytest.approx(4.0)
    # a pure shift of both tips changes alpha only through the centroid ray: small but not zero
    assert 0 < by["shifted"]["alpha_err_mean_abs_deg"] < 1.0
    assert rep.rotation_source == "vsaa.dataset cam_from_world"
    (pair,) = rep.pairs
    assert pair["n_compared"] == 3 and pair["tip_diff_mean_px"] == pytest.approx(0.3, abs=1e-4)
    assert len(rep.rows) == 7


def test_coco_export(ds, tmp_path):
    root, truth = ds
    t = truth[0]
    labels = {0: FrameLabel(frame=0, left=Tip(u=float(t["left"][0]), v=float(t["left"][1])),
                            right=Tip(u=float(t["right"][0]), v=float(t["right"][1]), state="hidden"), done=True),
              4: FrameLabel(frame=4, left=Tip(state="out_of_frame"), right=Tip(state="out_of_frame"), done=True),
              1: FrameLabel(frame=1, left=Tip(u=5.0, v=6.0), right=Tip(state="out_of_frame"))}
    doc = coco_keypoints(LabelDataset(root), labels, "alice")
    assert [im["file_name"] for im in doc["images"]] == [f"frames/{f:06d}.png" for f in range(5)]
    assert doc["categories"][0]["keypoints"] == ["left_wingtip", "right_wingtip"]
    anns = {a["image_id"]: a for a in doc["annotations"]}
    assert set(anns) == {0, 1}                       # nothing placed on frame 4
    k = anns[0]["keypoints"]
    assert k[2] == 2 and k[5] == 1 and k[0] == pytest.approx(t["left"][0], abs=1e-4)
    assert anns[1]["keypoints"][3:] == [0, 0, 0] and anns[1]["num_keypoints"] == 1
    json.dumps(doc, allow_nan=False)


def test_cli_export_and_report(ds, tmp_path, capsys):
    from vsaa.cli import main
    root, truth = ds
    _write(root, "carol", [_lab(t["frame"], t["left"], t["right"]) for t in truth[:2]])
    out = tmp_path / "carol.coco.json"
    assert main(["label-export", str(root), "--annotator", "carol", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["annotations"]) == 2
    rep_json = tmp_path / "rep.json"
    assert main(["label-report", str(root), "--annotators", "carol", "--out", str(rep_json)]) == 0
    rep = json.loads(rep_json.read_text())
    assert rep["annotators"][0]["tip_err_max_px"] < 1e-3
    assert main(["label-report", str(root), "--annotators", "carol"]) == 0
    assert "| carol | 2 | 2 | 2 |" in capsys.readouterr().out
    assert main(["label-export", str(root), "--annotator", "../x"]) == 2
    assert main(["label-export", str(root), "--annotator", "nobody"]) == 2
    assert main(["label", str(root), "--annotator", "a/b", "--no-browser"]) == 2


def test_store_roundtrip_and_spec_only_files(tmp_path):
    (tmp_path / "labels").mkdir()
    p = tmp_path / "labels" / "old.csv"
    p.write_text("frame,left_u,left_v,right_u,right_v,left_visible,right_visible,annotator,seconds_spent,labelled_at\n"
                 "3,10.25,20.5,,,1,0,old,2.5,2026-01-01T00:00:00Z\n"
                 "4,1.0,2.0,3.0,4.0,0,1,old,1,x\n")
    labs = read_labels(p)
    assert labs[3].left.state == "visible" and labs[3].right.state == "out_of_frame" and not labs[3].right.placed
    assert labs[4].left.state == "hidden" and labs[4].left.u == 1.0 and labs[4].right.visible_flag == 1
    store = LabelStore(tmp_path, "old")        # resumes from the file
    try:
        assert set(store.labels) == {3, 4}
        store.put(FrameLabel(frame=5, left=Tip(u=-0.5, v=0.0), right=Tip(u=7.12345678, v=8.0)))
    finally:
        store.close()
    again = read_labels(p)
    assert set(again) == {3, 4, 5} and again[5].right.u == pytest.approx(7.1235) and again[3].seconds_spent == 2.5
