"""`vsaa wingtips`, `vsaa direction`, `vsaa direction-study`: outputs and clear errors on bad inputs."""

import numpy as np
import pandas as pd
import pytest

from evaluation.direction.io import WINGTIP_COLUMNS
from evaluation.direction.synth import write_synthetic_dataset
from vsaa.camera import preset
from vsaa.cli import main

CAM = preset("hd1080_50")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "sweep"
    cases = [{"alpha_deg": a, "distance_m": 700.0, "elevation_deg": 6.0, "azimuth_deg": 4.0,
              "background": "sky" if i % 2 else "terrain"} for i, a in enumerate([-30.0, 0.0, 20.0, 80.0])]
    return write_synthetic_dataset(root, CAM, cases)


def _labels(dataset, path, *, frames=None, shift=0.0, drop=None, nan_frame=None):
    gt = pd.read_csv(dataset / "groundtruth.csv")
    df = pd.DataFrame({"frame": gt.frame if frames is None else frames})
    for c in ("left_u", "left_v", "right_u", "right_v"):
        df[c] = np.round(np.resize(gt[c].to_numpy(), len(df)) + shift)
    df["left_visible"] = 1
    df["right_visible"] = 1
    df["annotator"] = "expert1"
    df["seconds_spent"] = 12.5
    df["labelled_at"] = "2026-12-14T17:00:00Z"
    if nan_frame is not None:
        df.loc[nan_frame, "left_u"] = np.nan
    if drop:
        df = df.drop(columns=drop)
    df.to_csv(path, index=False)
    return path


def test_direction_from_groundtruth(dataset, tmp_path, capsys):
    out = tmp_path / "d.csv"
    assert main(["direction", str(dataset), "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert list(df.columns[:4]) == ["frame", "alpha_deg", "estimable", "reason"]
    assert df.estimable.all()
    assert np.max(np.abs(df.error_deg)) < 1e-9
    np.testing.assert_allclose(df.alpha_true_deg, [-30.0, 0.0, 20.0, 80.0], atol=1e-9)


def test_wingtips_then_direction(dataset, tmp_path):
    wt = tmp_path / "w.csv"
    assert main(["wingtips", str(dataset), "--out", str(wt), "-q"]) == 0
    w = pd.read_csv(wt)
    assert list(w.columns[: len(WINGTIP_COLUMNS)]) == WINGTIP_COLUMNS
    assert len(w) == 4 and w.ok.all()
    wt2 = tmp_path / "w2.csv"
    assert main(["wingtips", str(dataset), "--out", str(wt2), "-q", "--track"]) == 0
    pd.testing.assert_frame_equal(pd.read_csv(wt2)[WINGTIP_COLUMNS], w[WINGTIP_COLUMNS])
    gt = pd.read_csv(dataset / "groundtruth.csv")
    mid = np.abs(gt.alpha_true_deg) <= 30
    e = np.minimum(np.hypot(w.left_u - gt.left_u, w.left_v - gt.left_v) + np.hypot(w.right_u - gt.right_u, w.right_v - gt.right_v),
                   np.hypot(w.left_u - gt.right_u, w.left_v - gt.right_v) + np.hypot(w.right_u - gt.left_u, w.right_v - gt.left_v))
    assert np.all(e[mid] < 3.0)
    out = tmp_path / "d.csv"
    assert main(["direction", str(dataset), "--wingtips", str(wt), "--out", str(out), "-q"]) == 0
    d = pd.read_csv(out)
    assert d.estimable.all() and "error_deg" in d.columns
    assert np.all(np.abs(d.error_deg[mid]) < 30.0)


def test_direction_from_labels(dataset, tmp_path):
    lab = _labels(dataset, tmp_path / "expert1.csv", nan_frame=2)
    out = tmp_path / "d.csv"
    assert main(["direction", str(dataset), "--wingtips", str(lab), "--out", str(out), "-q"]) == 0
    d = pd.read_csv(out)
    assert d.source.iloc[0] == "labels:expert1"
    assert d.reason.tolist()[2] == "nan_pixels" and not d.estimable[2]
    assert d.estimable[[0, 1, 3]].all()
    lab2 = pd.read_csv(lab)
    lab2.loc[1, "right_visible"] = 0
    lab2.to_csv(tmp_path / "hidden.csv", index=False)
    assert main(["direction", str(dataset), "--wingtips", str(tmp_path / "hidden.csv"), "--out", str(out), "-q"]) == 0
    d = pd.read_csv(out)
    assert d.reason[1] == "tip_not_visible" and not d.estimable[1] and np.isnan(d.alpha_deg[1])


def test_label_file_for_another_dataset(dataset, tmp_path, capsys):
    lab = _labels(dataset, tmp_path / "other.csv", frames=[0, 1, 2, 3, 7, 8])
    rc = main(["direction", str(dataset), "--wingtips", str(lab), "--out", str(tmp_path / "d.csv")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "another dataset" in err and "[7, 8]" in err


def test_label_pixels_outside_image(dataset, tmp_path, capsys):
    lab = _labels(dataset, tmp_path / "far.csv", shift=5000.0)
    assert main(["direction", str(dataset), "--wingtips", str(lab), "--out", str(tmp_path / "d.csv")]) == 2
    assert "outside the image" in capsys.readouterr().err


def test_missing_columns(dataset, tmp_path, capsys):
    lab = _labels(dataset, tmp_path / "cols.csv", drop=["right_v"])
    assert main(["direction", str(dataset), "--wingtips", str(lab), "--out", str(tmp_path / "d.csv")]) == 2
    assert "right_v" in capsys.readouterr().err
    wt = tmp_path / "w.csv"
    pd.DataFrame({"frame": [0], "left_u": [1.0], "ok": [True]}).to_csv(wt, index=False)
    assert main(["direction", str(dataset), "--wingtips", str(wt), "--out", str(tmp_path / "d.csv")]) == 2
    assert "missing columns" in capsys.readouterr().err
    junk = tmp_path / "junk.csv"
    pd.DataFrame({"a": [1]}).to_csv(junk, index=False)
    assert main(["direction", str(dataset), "--wingtips", str(junk), "--out", str(tmp_path / "d.csv")]) == 2
    assert "neither" in capsys.readouterr().err


def test_missing_out_and_dataset(tmp_path, capsys):
    assert main(["direction", str(tmp_path / "nope"), "--out", str(tmp_path / "d.csv")]) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["wingtips", str(tmp_path)]) == 2
    assert "--out" in capsys.readouterr().err


def test_direction_study_quick(tmp_path):
    out = tmp_path / "study"
    assert main(["direction-study", "--out", str(out), "--quick", "-q"]) == 0
    s = pd.read_csv(out / "summary.csv")
    assert {"claim", "booklet", "ours"} <= set(s.columns)
    claims = set(s.claim)
    assert {"1.1", "1.2 elevation", "1.2 azimuth", "1.3 tail at +-80", "1.3 time average"} <= claims
    assert s.set_index("claim").loc["1.1", "value"] < 1e-9
    for f in ("fig_1_1_exact.png", "fig_1_2_dist_el.png", "fig_1_2_az_el.png", "fig_1_3_synthetic.png",
              "fig_1_3_time_average.png", "table_1_3_bins.csv", "table_1_2_dist_el.csv"):
        assert (out / f).stat().st_size > 0
    bins = pd.read_csv(out / "table_1_3_bins.csv")
    assert {"tip_err_auto_median_px", "tip_err_auto_p90_px", "ratio_auto_to_bound"} <= set(bins.columns)


def test_direction_study_on_dataset_with_labels(dataset, tmp_path):
    lab = _labels(dataset, tmp_path / "expert1.csv")
    out = tmp_path / "study"
    assert main(["direction-study", "--out", str(out), "--quick", "--no-plots", "-q", "--dataset", str(dataset),
                 "--labels", str(lab)]) == 0
    s = pd.read_csv(out / "summary.csv").set_index("claim")
    assert "1.3 expert (expert1)" in s.index
    assert np.isfinite(s.loc["1.3 expert (expert1)", "value"])
    frames = pd.read_csv(out / "table_1_3_frames.csv")
    assert {"err_gt_exact_deg", "err_gt_rounded_deg", "bound_mean_abs_deg", "err_auto_deg",
            "err_labels_expert1_deg", "tip_err_a_px"} <= set(frames.columns)
    assert np.max(np.abs(frames.err_gt_exact_deg)) < 1e-9
    # labels = rounded ground-truth tips: alpha depends on the centroid only through the side of the
    # horizontal plane, so they reproduce the rounded ground truth exactly
    np.testing.assert_allclose(frames.err_labels_expert1_deg, frames.err_gt_rounded_deg, atol=1e-9)
    assert main(["direction-study", "--out", str(out), "--quick", "--labels", str(lab)]) == 2
