"""`vsaa track` on a ground-truth-only encounter dataset, measurement-file validation, `vsaa track-study`."""

import json

import numpy as np
import pandas as pd
import pytest

from evaluation.tracking.io import MeasurementFileError, read_measurements
from vsaa.cli import main
from vsaa.dataset import poses_to_json, write_metadata
from vsaa.scenario import parse_scenario, plan_frames


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Head-on encounter, 10 Hz for 20 s, intruder 20 m/s from ~1 km; no rendered frames."""
    root = tmp_path_factory.mktemp("trk") / "headon"
    root.mkdir()
    sc = parse_scenario({"kind": "encounter", "name": "trk-headon", "own": {"duration_s": 24.0},
                         "intruder": {"speed_mps": 20.0, "cpa": {"t_cpa_s": 22.0, "miss_distance_m": 0.0}},
                         "frames": {"step": 10, "count": 200}})
    plan = plan_frames(sc)
    write_metadata(root, {"kind": "encounter", "dataset_id": "trk-headon", "scenario": sc.resolved(),
                          "camera": plan.camera.to_dict(), "cam_from_world": poses_to_json(plan.cam_from_world)})
    plan.groundtruth.to_csv(root / "groundtruth.csv", index=False)
    return root, plan


def _measurement_csv(path, plan, *, drop=(), noise=0.3, seed=0):
    gt = plan.groundtruth
    rng = np.random.default_rng(seed)
    L = gt[["left_u", "left_v"]].to_numpy()
    R = gt[["right_u", "right_v"]].to_numpy()
    c = gt[["centroid_u", "centroid_v"]].to_numpy() + rng.normal(0, noise, (len(gt), 2))
    s = np.linalg.norm(R - L, axis=1) + rng.normal(0, noise, len(gt))
    df = pd.DataFrame({"frame": gt.frame, "t_s": gt.t_s, "centroid_u": c[:, 0], "centroid_v": c[:, 1],
                       "size_px": s})
    df.loc[list(drop), ["centroid_u", "centroid_v", "size_px"]] = np.nan
    df.to_csv(path, index=False)
    return df


def test_track_with_measurement_file(dataset, tmp_path):
    root, plan = dataset
    mfile = tmp_path / "m.csv"
    _measurement_csv(mfile, plan, drop=range(50, 60))
    out = tmp_path / "track.csv"
    assert main(["track", str(root), "--measurements", str(mfile), "--out", str(out), "-q", "--filter", "manual",
                 "--sigma-uv-px", "0.3", "--sigma-size-px", "0.3"]) == 0
    df = pd.read_csv(out)
    for c in ["frame", "t_s", "n_m", "e_m", "d_m", "vn_mps", "ve_mps", "vd_mps", "range_m", "range_sigma_m",
              "tcpa_s", "miss_m", "p_nmac", "alert", "nis", "true_range_m", "range_err_m", "nees"]:
        assert c in df.columns, c
    assert len(df) == 200
    assert (df.status.iloc[50:60] == "missed").all() and df.nis.iloc[50:60].isna().all()
    # range within 5 % over the last half, and the alert is on before the true time to CPA is 15 s
    assert (df.range_err_pct.abs().iloc[100:] < 5).all()
    alert_t = df.t_s[df.alert == 1].min()
    assert 22.0 - alert_t > 15.0
    assert df.true_tcpa_s.iloc[0] == pytest.approx(22.0, abs=0.2)
    # size-free monocular estimate: time to CPA within 15 % over the second half; a head-on hit is
    # within a wingspan or two
    late = df.iloc[100:]
    assert (np.abs(late.mono_tcpa_s - late.true_tcpa_s) < 0.15 * late.true_tcpa_s + 0.3).mean() > 0.9
    assert late.mono_dcpa_over_b.median() < 2.0
    assert 2.0 < df.nis.mean() < 4.5
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["measurement_source"] == "file:m.csv"
    assert meta["risk_options"]["alert_probability"] == 0.3
    assert meta["risk_options"]["alert_persistence_s"] == 1.0
    assert meta["risk_options"]["nmac_horizontal_m"] == pytest.approx(152.4)


def test_track_without_frames_falls_back_to_groundtruth_tips(dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "t.csv"
    assert main(["track", str(root), "--out", str(out), "-q"]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["measurement_source"] == "groundtruth_tips_rounded"
    assert "no frames" in meta["measurement_note"]
    df = pd.read_csv(out)
    assert df.range_err_pct.abs().iloc[-50:].max() < 10


@pytest.mark.parametrize("edit, message", [
    (lambda df: df.iloc[[0, 2, 1] + list(range(3, len(df)))], "not strictly increasing"),
    (lambda df: df.rename(columns={"size_px": "span"}), "missing columns"),
    (lambda df: df.assign(size_px=np.where(df.index == 7, -3.0, df.size_px)), "size_px = -3.0"),
    (lambda df: df.assign(centroid_u=np.where(df.index == 4, np.nan, df.centroid_u)), "partly empty"),
    (lambda df: df.assign(t_s=df.t_s.astype(str).where(df.index != 3, "abc")), "not a number"),
])
def test_bad_measurement_files(dataset, tmp_path, capsys, edit, message):
    root, plan = dataset
    mfile = tmp_path / "m.csv"
    df = _measurement_csv(mfile, plan)
    edit(df).to_csv(mfile, index=False)
    with pytest.raises(MeasurementFileError, match=message):
        read_measurements(mfile)
    rc = main(["track", str(root), "--measurements", str(mfile), "--out", str(tmp_path / "o.csv")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "vsaa track: error" in err and message in err
    assert not (tmp_path / "o.csv").exists()


def test_measurement_file_for_another_dataset(dataset, tmp_path, capsys):
    root, plan = dataset
    mfile = tmp_path / "m.csv"
    df = _measurement_csv(mfile, plan)
    df.assign(t_s=df.t_s + 0.05).to_csv(mfile, index=False)
    assert main(["track", str(root), "--measurements", str(mfile), "--out", str(tmp_path / "o.csv")]) == 2
    assert "another dataset" in capsys.readouterr().err
    df.assign(frame=df.frame + 1000).to_csv(mfile, index=False)
    assert main(["track", str(root), "--measurements", str(mfile), "--out", str(tmp_path / "o.csv")]) == 2
    assert "not in dataset" in capsys.readouterr().err


def test_track_needs_out(dataset, capsys):
    root, _ = dataset
    assert main(["track", str(root)]) == 2
    assert "--out" in capsys.readouterr().err


def test_track_study_quick(tmp_path):
    out = tmp_path / "study"
    assert main(["track-study", "--quick", "--out", str(out), "-q"]) == 0
    for f in ["tracking_summary.csv", "tracking_steps.csv", "tracking_runs.csv", "tracking_summary.json",
              "tracking_consistency_range.png", "tracking_first_alert.png"]:
        assert (out / f).stat().st_size > 0, f
    s = pd.read_csv(out / "tracking_summary.csv").set_index("encounter")
    assert {"head_on_hit", "crossing_hit", "overtaking_near_miss"} <= set(s.index)
    # 4 runs: loose bounds, but a broken filter (NEES in the hundreds) or range fails here
    assert (s.mean_anees < 12).all() and (s.mean_anees > 2).all()
    assert s.loc["head_on_hit", "rms_range_err_pct_first"] < 10
    assert s.loc["head_on_hit", "hit_alert_fraction"] == 1.0
    assert s.loc["head_on_near_miss", "false_alert_fraction"] <= 0.5


def _draw_frame(row, W, H):
    """A grey sky with a dark wing line between the true tips and a small fuselage blob (anti-aliased)."""
    import cv2

    img = np.zeros((H, W), np.float32) + np.linspace(200, 170, H)[:, None]
    ss = 8
    L, R = np.array([row.left_u, row.left_v]), np.array([row.right_u, row.right_v])
    span = np.linalg.norm(R - L)
    big = np.zeros((H * ss, W * ss), np.uint8)
    sub = lambda q: tuple(round((x + 0.5) * ss - 0.5) for x in q)
    cv2.line(big, sub(L), sub(R), 255, thickness=max(1, int(0.02 * span * ss)))
    cv2.ellipse(big, sub((L + R) / 2 + [0, 0.06 * span]), (max(1, int(0.05 * span * ss)),
                max(1, int(0.08 * span * ss))), 0, 0, 360, 255, -1)
    cov = cv2.resize(big.astype(np.float32) / 255, (W, H), interpolation=cv2.INTER_AREA)
    return np.clip(img * (1 - cov) + 60 * cov, 0, 255).astype(np.uint8)


def test_track_on_frames_uses_the_automatic_extraction(tmp_path):
    import cv2

    from vsaa.dataset import frame_name

    root = tmp_path / "frames_ds"
    (root / "frames").mkdir(parents=True)
    sc = parse_scenario({"kind": "encounter", "name": "trk-frames", "camera": {"scale": 0.5},
                         "own": {"duration_s": 12.0, "altitude_m": 300.0},
                         "intruder": {"speed_mps": 30.0, "cpa": {"t_cpa_s": 10.0, "miss_distance_m": 20.0}},
                         "frames": {"step": 20, "count": 30}})
    plan = plan_frames(sc)
    write_metadata(root, {"kind": "encounter", "camera": plan.camera.to_dict(),
                          "cam_from_world": poses_to_json(plan.cam_from_world)})
    plan.groundtruth.to_csv(root / "groundtruth.csv", index=False)
    for row in plan.groundtruth.itertuples():
        cv2.imwrite(str(root / "frames" / frame_name(int(row.frame))),
                    _draw_frame(row, plan.camera.width_px, plan.camera.height_px))
    out = tmp_path / "t.csv"
    assert main(["track", str(root), "--out", str(out), "-q", "--filter", "manual", "--sigma-size-px", "0.7"]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["measurement_source"].startswith("automatic:")
    df = pd.read_csv(out)
    assert (df.status == "missed").sum() <= 2
    assert df.range_err_pct.abs().iloc[10:].median() < 8


def test_track_with_alpha_from_the_tips_and_the_wing_size_model(dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "t.csv"
    assert main(["track", str(root), "--out", str(out), "-q", "--source", "groundtruth", "--filter", "manual",
                 "--use-alpha", "--size-model", "wing"]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["size_model"] == "wing" and "estimate_alpha" in meta["alpha_source"]
    df = pd.read_csv(out)
    assert df.range_err_pct.abs().iloc[-50:].max() < 10


def test_track_with_an_alpha_column(dataset, tmp_path, capsys):
    root, plan = dataset
    mfile = tmp_path / "m.csv"
    df = _measurement_csv(mfile, plan)
    out = tmp_path / "t.csv"
    # --use-alpha without an alpha_deg column in a file: clear error
    assert main(["track", str(root), "--measurements", str(mfile), "--out", str(out), "--filter", "manual",
                 "--use-alpha"]) == 2
    assert "alpha_deg" in capsys.readouterr().err
    df.assign(alpha_deg=plan.groundtruth.alpha_true_deg + 1.0).to_csv(mfile, index=False)
    assert main(["track", str(root), "--measurements", str(mfile), "--out", str(out), "-q", "--filter", "manual",
                 "--use-alpha"]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["alpha_source"] == "file:alpha_deg"
    res = pd.read_csv(out)
    # alpha gives the velocity direction from the first frame (the speed comes from the 50 +- 15 m/s prior):
    # the cross-track velocity is right at once, and the closing direction is right
    assert (np.abs(res.ve_mps - res.true_ve_mps).iloc[:10] < 3.0).all()
    assert (res.vn_mps.iloc[:10] < -40).all()


def test_track_flies_the_benchmarks_tuned_filter_by_default(dataset, tmp_path):
    """`vsaa track` without filter options flies what `vsaa track-benchmark` chose and reports: ground-truth tips
    go through the benchmark's own ``gt_tips_wing`` code path (same ranges, step for step), with the alert rule
    chosen for that source and one process noise for every intruder (the scenario's own never read)."""
    from evaluation.tracking.encounters import (
        TUNED_ALERT_RULES,
        TUNED_SETTINGS,
        dataset_truth,
        evaluate_run,
        tuned_options,
    )
    from evaluation.tracking.io import measurements_from_groundtruth
    from vsaa.dataset import Dataset

    root, _ = dataset
    out = tmp_path / "t.csv"
    assert main(["track", str(root), "--source", "groundtruth", "--out", str(out), "-q", "--samples", "200"]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["filter"] == "tuned" and meta["as_benchmark_source"] == "gt_tips_wing"
    assert meta["size_model"] == "wing" and meta["use_alpha"] is True and "rounding" in meta["measurement_noise"]
    fs = meta["filter_settings"]
    assert all(fs[k] == json.loads(json.dumps(v)) for k, v in TUNED_SETTINGS.items())
    assert fs["process_noise"] == "fixed" and fs["prior_draw"] == "fixed"
    p, persist = TUNED_ALERT_RULES["gt_tips_wing"]
    assert (meta["risk_options"]["alert_probability"], meta["risk_options"]["alert_persistence_s"]) == (p, persist)
    df = pd.read_csv(out)
    # the benchmark's path on the same rounded tips, over the frames it scores
    o = tuned_options(runs=1, prior_draw="fixed", risk_samples=200, alert_probability=p, alert_persistence_s=persist)
    ds, truth, keep = dataset_truth(Dataset.open(root), o)
    m = measurements_from_groundtruth(ds)
    st = evaluate_run(truth, "gt_tips_wing", 0, o, z=m.z[keep], tips=m.tips_uv[keep])
    np.testing.assert_allclose(df.range_m.to_numpy()[keep], st.range_m.to_numpy(), rtol=1e-9, equal_nan=True)
    late = df.iloc[-100:]   # the span as a state: its error stays inside the filter's own range sigma
    assert late.range_err_pct.abs().max() < 10
    assert ((late.range_m - late.true_range_m).abs() <= 3 * late.range_sigma_m).mean() > 0.9


def test_the_tuned_filter_refuses_a_hand_set_option_by_name(dataset, tmp_path, capsys):
    root, _ = dataset
    out = tmp_path / "t.csv"
    assert main(["track", str(root), "--out", str(out), "--accel-psd", "0.1", "--alert-p", "0.5"]) == 2
    err = capsys.readouterr().err
    assert "--accel-psd, --alert-p" in err and "--filter manual" in err
    assert not out.exists()
