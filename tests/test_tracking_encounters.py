"""Encounter-level evaluation on the suite (issue 14): truth, alert outcomes, the wing model against the plain
one, NMAC alerts and near misses, ``vsaa track-benchmark``, and encounters that cannot be tracked."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evaluation.tracking.benchmark import wing_vs_plain
from evaluation.tracking.encounters import (
    EncounterEvalOptions,
    SuiteEntry,
    alerts_from_p,
    broadside_span_ratio,
    encounter_table,
    encounter_truth,
    evaluate_encounter,
    load_suite,
    outcome,
)
from vsaa.cli import main
from vsaa.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "datasets" / "suite"
OURS = ["nmac-headon-straight-wvga", "nmac-converging-sinusoid-wvga", "nearmiss-headon-straight-wvga",
        "nearmiss-converging-zigzag-wvga", "oblique-above-converging-wvga", "oblique-below-crossing-wvga",
        "foreshortened-above-crossing-wvga", "foreshortened-below-crossing-wvga"]
FORESHORTENED = ["foreshortened-above-crossing-wvga", "foreshortened-below-crossing-wvga"]


def _entry(name, role="judge"):
    return SuiteEntry(name, role, (), SUITE / f"{name}.toml", load_scenario(SUITE / f"{name}.toml"))


def test_the_suite_holds_nmac_and_near_miss_encounters():
    _, entries = load_suite(SUITE)
    by = {e.name: e for e in entries}
    for name in OURS:
        assert name in by, f"{name} is missing from {SUITE / 'suite.toml'}"
    tags = [t for e in entries for t in e.tags]
    assert tags.count("nmac") >= 2 and tags.count("near-miss") >= 2
    roles = {by[n].role for n in OURS}
    assert roles == {"tune", "judge"}


@pytest.mark.parametrize("name,nmac,h_lo,h_hi,v_lo,v_hi", [
    ("nmac-headon-straight-wvga", True, 0, 40, 0, 30.48),
    ("nmac-converging-sinusoid-wvga", True, 0, 60, 0, 30.48),
    ("nearmiss-headon-straight-wvga", False, 152.4, 230, 0, 30.48),
    ("nearmiss-converging-zigzag-wvga", False, 0, 40, 30.48, 60)])
def test_truth_puts_the_encounters_inside_or_just_outside_the_nmac_volume(name, nmac, h_lo, h_hi, v_lo, v_hi):
    tr = encounter_truth(_entry(name).scenario)
    assert tr.nmac is nmac
    assert h_lo <= tr.miss_horizontal_m <= h_hi and v_lo <= tr.miss_vertical_m <= v_hi
    assert tr.t_s[-1] <= tr.t_cpa_s - 1.0 + 1e-9
    assert tr.t_cpa_s - tr.t_s[0] > 20.0  # the alert question needs the last 20 s covered


def test_alert_rule_and_outcomes():
    t = np.arange(10) * 0.5
    p = np.array([0, 0.5, 0.5, 0, 0.5, 0.5, 0.5, 0.5, np.nan, 0.5])
    np.testing.assert_array_equal(alerts_from_p(t, p, 0.3, 1.0), [0, 0, 0, 0, 0, 0, 1, 1, 0, 0])
    assert outcome(True, True, 13.0, 12.5) == "true_alert"
    assert outcome(True, True, 8.0, 12.5) == "late_alert"
    assert outcome(True, True, np.nan, 12.5) == "missed_alert"
    assert outcome(False, True, 3.0, 12.5) == "false_alert"
    assert outcome(False, True, np.nan, 12.5) == "correct_no_alert"
    assert outcome(True, False, np.nan, 12.5) == "not_tracked"


def test_bad_suite_and_options(tmp_path):
    (tmp_path / "suite.toml").write_text('name = "x"\nbogus = 1\n')
    with pytest.raises(ValueError, match="bogus"):
        load_suite(tmp_path)
    (tmp_path / "suite.toml").write_text(f'name = "x"\n[[scenario]]\nfile = "{SUITE / OURS[0]}.toml"\nrole = "train"\n')
    with pytest.raises(ValueError, match="role"):
        load_suite(tmp_path / "suite.toml")
    with pytest.raises(ValueError, match="sources"):
        EncounterEvalOptions(sources=("gps",))
    with pytest.raises(ValueError, match="runs"):
        EncounterEvalOptions(runs=0)


@pytest.fixture(scope="module")
def ours():
    """Ground-truth sources on the eight issue-14 encounters, two runs each."""
    o = EncounterEvalOptions(runs=2, risk_samples=150, sources=("gt_tips", "gt_tips_wing"))
    steps, runs = [], []
    for name in OURS:
        st, ru, _ = evaluate_encounter(_entry(name), o)
        steps.append(st)
        runs.append(ru)
    return pd.concat(steps, ignore_index=True), pd.concat(runs, ignore_index=True), o


def test_wing_model_never_worse_than_plain_by_more_than_its_sigma_and_better_when_foreshortened(ours):
    steps, _, _ = ours
    w = wing_vs_plain(steps).set_index("encounter")
    assert len(w) == len(OURS)
    assert w.wing_within_own_1sigma.all(), w.to_string()
    # Where the wing is foreshortened (true span <= 0.9 of the broadside model's at >= 5 deg elevation: the two
    # 'foreshortened' encounters, seen from the side), the wing model is better, and by a margin: the plain
    # model reads the short wing as a far intruder (+13-16 %), the heading of the track corrects it.
    fs = w.loc[FORESHORTENED]
    assert (fs.foreshortened_steps >= 50).all(), fs.to_string()
    assert fs.wing_better_when_foreshortened.all(), fs.to_string()
    assert (fs.wing_foreshortened_err_pct < 0.7 * fs.plain_foreshortened_err_pct).all(), fs.to_string()
    assert (fs.plain_foreshortened_err_pct > 8.0).all(), fs.to_string()  # the error the wing model exists for
    # The literal "seen obliquely" (|alpha| >= 20 deg at >= 5 deg elevation) also holds on the 'oblique'
    # encounters, whose wings are tilted in the image but ~0.98 of broadside (seen from above or below; see
    # test_oblique_wings_of_the_suite_are_foreshortened_by_a_few_percent_only). There the wing model is 0.1-1.8
    # points worse (tracking.md, wing_vs_plain.csv): it removes a 1-3 % foreshortening under the wingspan prior's
    # -2.4 % bias, which the plain model cancels by luck. Checked: no step of theirs counts as foreshortened, the
    # plain model meets the goal there, and the wing model is within its own 1 sigma of it.
    obl = w.loc[["oblique-above-converging-wvga", "oblique-below-crossing-wvga"]]
    assert (obl.oblique_steps >= 10).all() and (obl.foreshortened_steps == 0).all(), obl.to_string()
    assert (obl.plain_oblique_err_pct < 5.0).all(), obl.to_string()
    assert (obl.wing_oblique_err_pct <= obl.plain_oblique_err_pct + obl.wing_median_sigma_pct).all(), obl.to_string()


def test_foreshortened_encounters_see_the_wing_from_the_side():
    """The two encounters that test the wing model: at >= 5 deg elevation the true span is ~0.8 of the broadside
    model's for most of the approach (a slower intruder crossing at 115-120 deg, seen from its side within the
    70 deg field of view), tips visible, not NMACs; one tune, one judge."""
    _, entries = load_suite(SUITE / "suite.toml")
    by = {e.name: e for e in entries}
    assert {by[n].role for n in FORESHORTENED} == {"tune", "judge"}
    for name in FORESHORTENED:
        tr = encounter_truth(by[name].scenario)
        ratio = broadside_span_ratio(tr)
        high = np.isfinite(ratio) & (np.abs(tr.elevation_deg) >= 5.0)
        assert high.sum() >= 80, name
        assert 0.75 < float(np.median(ratio[high])) < 0.87, name
        assert by[name].scenario.intruder.speed_mps < by[name].scenario.own.speed_mps
        assert not tr.nmac


def test_the_suite_sees_an_intruder_from_behind_on_tune_and_judge():
    """A tail view in both halves of the suite: the two overtakings (own faster, the intruder ahead and above),
    whose line of sight stays within 20 deg of the intruder's own velocity on every rendered frame (where the window
    reads ~0.6 of the span: the outer wing is not in the pixels, detection README "Seen from behind"); one
    tune (own sinusoid), one judge (straight); both pass inside the NMAC volume."""
    _, entries = load_suite(SUITE / "suite.toml")
    tail = {e.name: e for e in entries if "overtaking" in e.tags}
    assert {e.role for e in tail.values()} == {"tune", "judge"}, sorted(tail)
    for name, e in tail.items():
        tr = encounter_truth(e.scenario, extend_to_cpa=False)     # the rendered frames (to ~280 m)
        rel, v_intr = tr.x_true[:, :3], tr.x_true[:, 3:6] + tr.own_vel_ned_mps
        cos = np.einsum("ij,ij->i", rel, v_intr) / (np.linalg.norm(rel, axis=1) * np.linalg.norm(v_intr, axis=1))
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 20.0, name
        assert tr.nmac and e.scenario.intruder.speed_mps < e.scenario.own.speed_mps, name


@pytest.mark.parametrize("name", ["oblique-above-converging-wvga", "oblique-below-crossing-wvga"])
def test_oblique_wings_of_the_suite_are_foreshortened_by_a_few_percent_only(name):
    """Why the wing model cannot be much better than the plain (broadside) one on the oblique encounters: at
    >= 5 deg elevation their true span is within 1-3 % of the broadside model's (alpha's 30-35 deg image tilt
    comes from looking down or up on a nearly broadside wing), the same size as, and of opposite sign to, the
    wingspan prior's bias (11.0 m against the c172p mesh's 11.27 m: -2.4 %), which the plain model then
    cancels by luck and the wing model exposes (tracking README, issue 14 item 2)."""
    tr = encounter_truth(_entry(name).scenario)
    ratio = broadside_span_ratio(tr)
    obl = np.isfinite(ratio) & (np.abs(tr.elevation_deg) >= 5.0)
    assert obl.sum() >= 50
    med = float(np.median(ratio[obl]))
    assert 0.965 < med < 0.995, med  # foreshortened by 0.5-3.5 %
    assert tr.info["true_wingspan_m"] / 11.0 - 1 > 0.02  # the prior's -2.4 % bias, larger than that
    assert np.all(np.abs(np.abs(tr.alpha_true_deg[obl]) - 30) < 25)  # and yet alpha is tens of degrees


def test_nmac_encounters_alerted_in_time_and_no_false_alert_on_near_misses(ours):
    _, runs, _ = ours
    gt = runs[runs.source == "gt_tips"]
    nm = gt[gt.nmac_truth]
    assert len(nm) == 4
    assert (nm.outcome == "true_alert").all(), nm[["encounter", "outcome", "ttc_at_first_alert_s"]].to_string()
    near = gt[gt.encounter.str.startswith("nearmiss")]
    assert (near.outcome == "correct_no_alert").all(), near[["encounter", "outcome"]].to_string()


def test_errors_and_consistency_are_reported_per_encounter(ours):
    steps, runs, o = ours
    enc = encounter_table(steps, runs, o)
    assert set(enc.encounter) == set(OURS)
    assert enc.median_abs_range_err_pct_span_ge8.notna().all()
    assert (enc.status == "tracked").all()
    assert np.isfinite(enc.anees).all() and (enc.anees_lo95 < enc.anees_hi95).all()


def test_an_encounter_that_cannot_be_tracked_says_so(tmp_path):
    text = (SUITE / "nmac-headon-straight-wvga.toml").read_text()
    # passes 3 km to the right: at a bearing of 57 deg or more throughout, outside the 70 deg field of view
    text = text.replace('name = "nmac-headon-straight-wvga"', 'name = "unseen"').replace(
        "miss_distance_m = 15.0", "miss_distance_m = 3000.0").replace("miss_angle_deg = 0.0", "miss_angle_deg = 90.0")
    f = tmp_path / "unseen.toml"
    f.write_text(text)
    entry = SuiteEntry("unseen", "judge", (), f, load_scenario(f))
    o = EncounterEvalOptions(runs=1, risk_samples=50, sources=("gt_tips", "bauer"))
    st, ru, _ = evaluate_encounter(entry, o)
    assert (ru.outcome == "not_tracked").all()
    enc = encounter_table(st, ru, o)
    assert enc.status.str.startswith("not tracked").all(), enc.status.tolist()


def test_track_benchmark_command(tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(["track-benchmark", str(SUITE), "--quick", "--only", "nmac-headon-straight-wvga",
               "nearmiss-headon-straight-wvga", "--sources", "gt_tips", "bauer", "auto_tips", "--out", str(out),
               "--wingspan-m", "11.27", "--rounding-model", "centroid", "--no-aspect-size-noise", "-q"])
    assert rc == 0
    md = (out / "tracking.md").read_text()
    assert "confusion" in md.lower() and "12.5" in md and "booklet" in md.lower()
    conf = pd.read_csv(out / "confusion.csv")
    assert {"gt_tips", "bauer"} <= set(conf.source)
    meta = json.loads((out / "tracking.json").read_text())
    assert any("auto_tips" in n for n in meta["notes"])  # no rendered frames: said, not faked
    assert meta["options"]["wingspan_m"] == 11.27 and meta["options"]["rounding_model"] == "centroid"
    assert "--wingspan-m 11.27 --rounding-model centroid" in meta["command"]
    assert meta["options"]["aspect_size_noise"] is False and "--no-aspect-size-noise" in meta["command"]
    # no candidates given: the tune choice is flown, not the code's older defaults (the attitude size noise
    # rests on the tips' rounding, so the centroid model flies the relative one)
    assert (meta["options"]["wingspan_model"], meta["options"]["size_noise_model"]) == ("state", "relative")
    for f in ("encounters.csv", "range_bins.csv", "runs.csv", "tuning.csv", "fig_error_vs_range.png"):
        assert (out / f).is_file(), f
    assert main(["track-benchmark", str(SUITE), "--only", "nope", "--out", str(out)]) == 2
    assert "nope" in capsys.readouterr().err
    # a mistyped --bench-dir is refused before anything is written, not run as if no detections existed
    for bad, why in ((tmp_path / "nowhere", "is not a folder"), (tmp_path, "holds neither datasets/ nor detections/")):
        fresh = tmp_path / "fresh"
        assert main(["track-benchmark", str(SUITE), "--bench-dir", str(bad), "--out", str(fresh)]) == 2
        assert why in capsys.readouterr().err and not fresh.exists()


def test_automatic_sources_on_a_rendered_dataset_say_not_tracked_and_use_its_own_scenario(tmp_path):
    """The detection + wingtips path on real (tiny) renders: 4 frames are too few to track, and the table says so;
    the closest approach is the rendered scenario's (metadata.json), not the suite file's, which may have changed."""
    from vsaa.dataset import Dataset
    from vsaa.scenario import parse_scenario

    fx = ROOT / "tests" / "fixtures" / "encounter"
    gt = pd.read_csv(fx / "groundtruth.csv")
    det = pd.DataFrame({"frame": gt.frame, "candidate_id": 0, "u": (gt.left_u + gt.right_u) / 2,
                        "v": (gt.left_v + gt.right_v) / 2,
                        "size_px": np.hypot(gt.right_u - gt.left_u, gt.right_v - gt.left_v) + 6.0,
                        "score": 1.0, "above_horizon": -1, "detected": 1})
    f = tmp_path / "oracle.csv"
    det.to_csv(f, index=False)
    entry = _entry("nmac-headon-straight-wvga")
    o = EncounterEvalOptions(runs=1, risk_samples=50, sources=("auto_tips", "auto_det"))
    st, ru, notes = evaluate_encounter(entry, o, dataset_dir=fx, detections={"oracle": f})
    assert set(ru.source) == {"auto_tips", "auto_det:oracle"}, notes
    assert (ru.outcome == "not_tracked").all()
    enc = encounter_table(st, ru, o)
    assert enc.status.str.startswith("not tracked").all(), enc.status.tolist()
    rendered = encounter_truth(parse_scenario(Dataset.open(fx).metadata["scenario"]), extend_to_cpa=False)
    assert ru.t_cpa_s.iloc[0] == pytest.approx(rendered.t_cpa_s)
    assert rendered.t_cpa_s != pytest.approx(encounter_truth(entry.scenario).t_cpa_s)
    # a dataset still being written (a frame missing) is a note, not a crash of the whole suite
    broken = tmp_path / "ds"
    import shutil
    shutil.copytree(fx, broken)
    (broken / "frames" / "000002.png").unlink()
    _, _, notes2 = evaluate_encounter(entry, o, dataset_dir=broken, detections=None)
    assert any("auto_tips" in n and "could not be read" in n for n in notes2), notes2


def test_oblique_encounters_flown_with_an_own_manoeuvre():
    """Fifth pass: the oblique encounters again, with an own zigzag (tune) / sinusoid (judge), so that the span
    is observable: the wing is seen at alpha ~ 30-35 deg on average at >= 5 deg elevation, and the own aircraft
    turns (its heading swings by several degrees)."""
    _, entries = load_suite(SUITE / "suite.toml")
    by = {e.name: e for e in entries}
    roles = {}
    for name, kind in (("oblique-below-crossing-zigzag-wvga", "zigzag"),
                       ("oblique-above-converging-sinusoid-wvga", "sinusoidal")):
        e = by[name]
        roles[name] = e.role
        assert e.scenario.own.kind == kind
        tr = encounter_truth(e.scenario)
        obl = np.isfinite(tr.span_px) & (np.abs(tr.elevation_deg) >= 5.0)
        assert obl.sum() >= 80
        assert 28.0 < np.mean(np.abs(tr.alpha_true_deg[obl])) < 36.0
        hdg = np.degrees(np.arctan2(tr.own_vel_ned_mps[:, 1], tr.own_vel_ned_mps[:, 0]))
        assert np.ptp(hdg) > 10.0
        assert not tr.nmac
    assert set(roles.values()) == {"tune", "judge"}


def test_automatic_sources_are_told_the_chain_noise_not_the_rounded_tips_one():
    """auto_noise 'chain' (default): the automatic sources' tracker assumes the chain's measured noise (a span
    sigma of ~4 px, not a rounding sigma of ~0.4 px), so its range sigma is several times wider on the same
    measurements; the ground-truth sources are unchanged by the option."""
    from dataclasses import replace

    from evaluation.detection.chain import calibrated_chain_noise
    from evaluation.tracking.encounters import evaluate_run, tips_measurements

    truth = encounter_truth(_entry("headon-above-straight-wvga").scenario, extend_to_cpa=False)
    z, tips = tips_measurements(truth.tips_uv)
    o = EncounterEvalOptions(runs=1, risk_samples=20)
    assert o.auto_noise == "chain"
    chain = evaluate_run(truth, "auto_det", 0, o, z=z, tips=tips, source_label="auto_det:gt")
    rounded = evaluate_run(truth, "auto_det", 0, replace(o, auto_noise="tips"), z=z, tips=tips)
    ok = chain.range_sigma_m.notna() & rounded.range_sigma_m.notna()
    assert ok.sum() > 10
    ratio = float(np.median(chain.range_sigma_m[ok] / rounded.range_sigma_m[ok]))
    assert ratio > 2.0, ratio
    # with that noise the filter is still honest about these (better) measurements: errors inside 3 sigma
    inside = (chain.range_m - chain.true_range_m).abs() <= 3 * chain.range_sigma_m
    assert inside[ok].mean() > 0.9
    assert calibrated_chain_noise().sigma_size_floor_px > 1.0
    for src in ("gt_tips", "gt_tips_wing"):
        a = evaluate_run(truth, src, 0, o, z=z, tips=tips)
        b = evaluate_run(truth, src, 0, replace(o, auto_noise="tips"), z=z, tips=tips)
        pd.testing.assert_series_equal(a.range_m, b.range_m)
    with pytest.raises(ValueError, match="auto_noise"):
        EncounterEvalOptions(auto_noise="chian")


def _oracle_bench(tmp_path, name="nmac-headon-straight-wvga", method="sense"):
    """A `vsaa benchmark` folder holding the tiny rendered encounter fixture as ``name`` and detections placed on
    its ground-truth tips (an oracle detector; the window still measures the tips in the pixels)."""
    fx = ROOT / "tests" / "fixtures" / "encounter"
    b = tmp_path / "bench"
    (b / "datasets").mkdir(parents=True)
    (b / "datasets" / name).symlink_to(fx, target_is_directory=True)
    gt = pd.read_csv(fx / "groundtruth.csv")
    det = pd.DataFrame({"frame": gt.frame, "candidate_id": 0, "u": (gt.left_u + gt.right_u) / 2,
                        "v": (gt.left_v + gt.right_v) / 2,
                        "size_px": np.hypot(gt.right_u - gt.left_u, gt.right_v - gt.left_v) + 6.0,
                        "score": 1.0, "above_horizon": -1, "detected": 1})
    (b / "detections" / method).mkdir(parents=True)
    det.to_csv(b / "detections" / method / f"{name}.csv", index=False)
    return b


def test_the_chain_noise_inflation_is_chosen_on_the_tune_encounters_auto_det_anees(tmp_path, capsys):
    """`auto_noise_scale` multiplies every sigma of the chain's measured noise (its span bias stays);
    :func:`tune_auto_noise_scale` runs the tune encounters' auto_det chain once per candidate and chooses the one
    whose ANEES is nearest 6. On real (tiny) renders: a wider noise gives a smaller ANEES; bad input is refused
    naming the option; the CLI refuses when no tune chain is tracked (4 frames) instead of choosing on nothing."""
    from dataclasses import replace

    from evaluation.detection.chain import ChainNoise, calibrated_chain_noise
    from evaluation.tracking.benchmark import auto_noise_choice, tune_auto_noise_scale
    from evaluation.tracking.encounters import evaluate_run, tips_measurements

    n = ChainNoise()
    k = n.scaled(2.0)
    assert (k.sigma_size_floor_px, k.sigma_size_rel, k.sigma_uv_px) == pytest.approx(
        (2 * n.sigma_size_floor_px, 2 * n.sigma_size_rel, 2 * n.sigma_uv_px))
    assert k.sigma_alpha_deg == pytest.approx(tuple(2 * a for a in n.sigma_alpha_deg))
    assert (k.span_bias_px, k.alpha_span_edges_px, k.rel_from_px) == (n.span_bias_px, n.alpha_span_edges_px,
                                                                       n.rel_from_px)
    for bad in (0.0, -1.0, float("inf"), True, "2"):
        with pytest.raises(ValueError, match="k: "):
            n.scaled(bad)
        if not isinstance(bad, (bool, str)):
            with pytest.raises(ValueError, match="auto_noise_scale"):
                EncounterEvalOptions(auto_noise_scale=bad)
    # the option is the scaled noise, on the automatic sources only
    truth = encounter_truth(_entry("headon-above-straight-wvga").scenario, extend_to_cpa=False)
    z, tips = tips_measurements(truth.tips_uv)
    o = EncounterEvalOptions(runs=1, risk_samples=20)
    two = evaluate_run(truth, "auto_det", 0, replace(o, auto_noise_scale=2.0), z=z, tips=tips)
    given = evaluate_run(truth, "auto_det", 0, o, z=z, tips=tips,
                         chain_noise=calibrated_chain_noise(truth.camera).scaled(2.0))
    one = evaluate_run(truth, "auto_det", 0, o, z=z, tips=tips)
    pd.testing.assert_series_equal(two.range_sigma_m, given.range_sigma_m)
    # per camera: an entry for this dataset's camera overrides the fallback, another camera's does not
    assert truth.camera.name == "wvga_70"
    by_cam = evaluate_run(truth, "auto_det", 0, replace(o, auto_noise_scale_by_camera=(("wvga_70", 2.0),)), z=z,
                          tips=tips)
    pd.testing.assert_series_equal(by_cam.range_sigma_m, given.range_sigma_m)
    other_cam = replace(o, auto_noise_scale=2.0, auto_noise_scale_by_camera=(("hd1080_50", 4.0),))
    from vsaa.camera import preset

    assert (other_cam.auto_noise_scale_for(preset("wvga_70")), other_cam.auto_noise_scale_for(preset("hd1080_50")),
            other_cam.auto_noise_scale_for(preset("hd1080_50", 0.5))) == (2.0, 4.0, 2.0)   # scaled: not the preset
    for bad in ((("wvga_70", 0.0),), (("wvga_70", 1.5), ("wvga_70", 2.0)), ("wvga_70", 1.5), ((1, 1.5),)):
        with pytest.raises(ValueError, match="auto_noise_scale_by_camera"):
            EncounterEvalOptions(auto_noise_scale_by_camera=bad)
    ok = one.range_sigma_m.notna() & two.range_sigma_m.notna()
    assert ok.sum() > 10 and (two.range_sigma_m[ok] > one.range_sigma_m[ok]).mean() > 0.9
    gt = [evaluate_run(truth, "gt_tips", 0, replace(o, auto_noise_scale=s), z=z, tips=tips).range_m for s in (1, 2)]
    pd.testing.assert_series_equal(*gt)
    # the choice, on the rendered fixture (4 frames: tracked with min_measurements 3)
    bench = _oracle_bench(tmp_path)
    entry = _entry("nmac-headon-straight-wvga", role="tune")
    o3 = EncounterEvalOptions(runs=1, risk_samples=20, min_measurements=3)
    tab = tune_auto_noise_scale([entry, _entry("headon-above-straight-wvga")], o3, [1, 3], bench)
    assert list(tab.auto_noise_scale) == [1.0, 3.0] and set(tab.encounter) == {entry.name}
    assert set(tab.camera) == {"wvga_70"}
    assert set(tab.source) == {"auto_det:sense"} and np.isfinite(tab.anees).all()
    assert tab.anees.iloc[1] < tab.anees.iloc[0]
    d = np.abs(np.log(tab.anees / 6.0))
    assert tab.chosen.sum() == 1 and tab.chosen.iloc[int(np.argmin(d))]
    # the choice goes to this camera's entry; another camera's stays
    picked = float(tab[tab.chosen].auto_noise_scale.iloc[0])
    after = auto_noise_choice(replace(o3, auto_noise_scale_by_camera=(("hd1080_50", 4.0),)), tab)
    assert after.auto_noise_scale_by_camera == (("hd1080_50", 4.0), ("wvga_70", picked))
    assert after.auto_noise_scale == o3.auto_noise_scale
    # each camera is chosen on its own tune encounters
    hd = tab.assign(camera="hd1080_50", anees=tab.anees[::-1].to_numpy())
    both = pd.concat([tab, hd], ignore_index=True)
    score = both.assign(d=np.abs(np.log(both.anees / 6.0))).groupby(["camera", "auto_noise_scale"]).d.mean()
    both["chosen"] = [score[c].idxmin() == k for c, k in zip(both.camera, both.auto_noise_scale)]
    assert dict(auto_noise_choice(o3, both).auto_noise_scale_by_camera) == {
        c: float(score[c].idxmin()) for c in ("wvga_70", "hd1080_50")}
    with pytest.raises(ValueError, match="auto_noise_scales: 0"):
        tune_auto_noise_scale([entry], o3, [1, 0], bench)
    with pytest.raises(ValueError, match="need --bench-dir"):
        tune_auto_noise_scale([entry], o3, [1], None)
    with pytest.raises(ValueError, match="no tune encounter has baseline detections"):
        tune_auto_noise_scale([entry], o3, [1], bench, method="baseline")
    with pytest.raises(ValueError, match="auto_noise is 'tips'"):
        tune_auto_noise_scale([entry], replace(o3, auto_noise="tips"), [1], bench)
    out = tmp_path / "out"
    assert main(["track-benchmark", str(SUITE), "--only", entry.name, "--quick", "--bench-dir", str(bench),
                 "--sources", "gt_tips", "auto_det", "--auto-noise-scales", "1", "2", "--no-random-prior",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "auto_noise_scales: no tune encounter's sense chain is tracked" in err
