"""One declaration per blob in the detections file (evaluation/detection/merge.py), scored as before."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evaluation.detection.merge import declared_members, merge_declared
from evaluation.detection.metrics import match_frames, truth_table

FIXTURES = Path(__file__).parent / "fixtures"


def _table():
    # frame 0: two wing halves of one near aircraft (both declared, 6 px apart, 20 px span) and a far
    # declared blob; frame 1: two declared candidates out of each other's reach; an undeclared neighbour
    rows = [(0, 0, 100.0, 50.0, 6.0, 9.0, 1, 1, 20.0), (0, 1, 106.0, 50.0, 5.0, 7.0, 1, 1, np.nan),
            (0, 2, 300.0, 80.0, 3.0, 6.0, 1, 1, np.nan), (0, 3, 101.0, 51.0, 3.0, 2.0, 1, 0, np.nan),
            (1, 0, 10.0, 10.0, 3.0, 5.0, 1, 1, np.nan), (1, 1, 40.0, 10.0, 3.0, 4.0, 1, 1, np.nan)]
    return pd.DataFrame(rows, columns=["frame", "candidate_id", "u", "v", "size_px", "score", "above_horizon",
                                       "detected", "span_px"])


def test_one_declared_per_blob_the_others_point_at_it_and_nothing_is_lost():
    t = _table()
    m = merge_declared(t)
    assert len(m) == len(t) and m["detected"].tolist() == [1, 0, 1, 0, 1, 1]
    assert m["merged_into"].tolist() == [-1, 0, -1, -1, -1, -1]
    assert declared_members(m).tolist() == t["detected"].astype(bool).tolist()
    pd.testing.assert_frame_equal(m.drop(columns=["detected", "merged_into"]), t.drop(columns=["detected"]))
    # idempotent: merging a merged table rebuilds the same groups
    pd.testing.assert_frame_equal(merge_declared(m), m)
    # no merging: every declared candidate stays declared
    assert merge_declared(t, None)["detected"].tolist() == t["detected"].tolist()
    with pytest.raises(ValueError, match="candidate_id"):
        merge_declared(t.drop(columns=["candidate_id"]))
    with pytest.raises(ValueError, match="pad_px"):
        merge_declared(t, -1.0)


@pytest.mark.skipif(not (FIXTURES / "encounter" / "metadata.json").is_file(), reason="encounter fixture missing")
@pytest.mark.parametrize("method", ["sztaki", "sztaki_confirmed"])
def test_detect_writes_the_merged_table_and_it_scores_as_the_unmerged_one(tmp_path, method):
    from evaluation.detection.io import detect_dataset, read_detections, write_detections
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "encounter")
    table, info = detect_dataset(ds, method, progress=False)
    assert "merged_into" in table.columns and info["merge_pad_px"] > 0
    assert (table["merged_into"] >= 0).any()        # the fixture's near Cessna is declared in pieces
    back = read_detections(write_detections(table, info, tmp_path / "d.csv"), ds)
    assert back["merged_into"].tolist() == table["merged_into"].tolist()
    # per frame and blob at most one declaration
    again = merge_declared(back)
    assert again["detected"].tolist() == back["detected"].astype(int).tolist()
    # the same file as the detector declared it, unmerged (as written before the merge): the same scores
    unmerged = back.assign(detected=declared_members(back)).drop(columns=["merged_into"])
    truth = truth_table(ds)
    for thr in (None, 0.0, {"above": 1.0, "below": 3.0}):
        a, b = match_frames(truth, back, threshold=thr), match_frames(truth, unmerged, threshold=thr)
        pd.testing.assert_frame_equal(a, b)
    # a file without the column reads with merged_into = -1
    p = tmp_path / "old.csv"
    unmerged.to_csv(p, index=False)
    assert (read_detections(p, ds)["merged_into"] == -1).all()


def test_two_cores_of_one_blob_box_merge_and_distinct_boxes_do_not():
    """Two declared cores 28 px apart on one 50 px aircraft, each reporting that blob's box: out of the span
    rule's reach (0.5 x 50 + 2 px), merged by the box rule; two blobs side by side, each with its own box
    reaching past the other's centre on one side only, stay two; NaN boxes fall back to the span rule."""
    from evaluation.detection.merge import merge_duplicates

    box = {"box_left": 292.5, "box_top": 38.5, "box_width": 50.0, "box_height": 13.0}
    d = pd.DataFrame([(2, 0, 330.0, 44.0, 6.0, 5.0, 50.0), (2, 1, 302.0, 42.0, 4.0, 4.0, 50.0)],
                     columns=["frame", "candidate_id", "u", "v", "size_px", "score", "span_px"]).assign(**box)
    assert merge_duplicates(d.assign(box_left=np.nan)).tolist() == [True, True]       # the span rule alone
    keep, owner = merge_duplicates(d, return_owner=True)
    assert keep.tolist() == [True, False] and owner.tolist() == [0, 0]
    # a small blob whose centre lies in a large neighbour's box, but not the other way round
    e = pd.DataFrame([(0, 0, 100.0, 50.0, 3.0, 9.0, 30.0, 84.5, 44.5, 35.0, 11.0),
                      (0, 1, 118.0, 50.0, 2.0, 8.0, 4.0, 115.5, 48.5, 5.0, 3.0)],
                     columns=["frame", "candidate_id", "u", "v", "size_px", "score", "span_px", "box_left",
                              "box_top", "box_width", "box_height"])
    assert merge_duplicates(e).tolist() == [True, True]
