"""Issue 14, fourth pass: the wingspan as a state on the suite's encounters, the intruder-velocity prior's mean,
and the textbook Monte Carlo consistency test (each run's prior drawn around the truth)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evaluation.tracking.ekf import IntruderEKF, TrackerOptions, measurement_function
from evaluation.tracking.encounters import (
    EncounterEvalOptions,
    SuiteEntry,
    _tracker_options,
    encounter_truth,
    evaluate_run,
    tips_measurements,
)
from vsaa.camera import preset
from vsaa.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SUITE = ROOT / "datasets" / "suite"
CAM = preset("hd1080_50")


def _entry(name, role="judge"):
    return SuiteEntry(name, role, (), SUITE / f"{name}.toml", load_scenario(SUITE / f"{name}.toml"))


def _run(name, **kw):
    o = EncounterEvalOptions(runs=1, risk_samples=10, sources=("gt_tips",), **kw)
    e = _entry(name)
    truth = encounter_truth(e.scenario, seed=e.scenario.seed)
    z, tips = tips_measurements(truth.tips_uv, np.array([0.13, -0.21]))
    return evaluate_run(truth, "gt_tips", 0, o, z=z, tips=tips), truth


def test_wingspan_state_shrinks_its_sigma_under_own_manoeuvres_and_consider_does_not():
    """converging-below-sinusoid: the own sinusoid makes the range observable from the bearings, so an estimated
    span's sigma falls below its 0.35 m prior, and the range sigma with it; the consider parameter keeps 11.0 +-
    0.35 m (the old benchmark's only behaviour)."""
    st_c, _ = _run("converging-below-sinusoid-wvga", wingspan_model="consider")
    st_s, _ = _run("converging-below-sinusoid-wvga", wingspan_model="state")
    assert np.allclose(st_c.wingspan_m.dropna(), 11.0) and np.allclose(st_c.wingspan_sigma_m.dropna(), 0.35)
    end = st_s.dropna(subset=["wingspan_sigma_m"]).iloc[-10:]
    assert (end.wingspan_sigma_m < 0.8 * 0.35).all(), end.wingspan_sigma_m.tolist()
    # the estimate stays within its own 3 sigma of the span the broadside model effectively sees (the true
    # 11.27 m times the suite's ~2 % foreshortening)
    assert (np.abs(end.wingspan_m - 11.27 * 0.98) < 3 * end.wingspan_sigma_m).all(), end.wingspan_m.tolist()
    rel_c = (st_c.range_sigma_m / st_c.true_range_m).iloc[-10:].median()
    rel_s = (st_s.range_sigma_m / st_s.true_range_m).iloc[-10:].median()
    # the Schmidt filter already lets the bearings inform the range (through the span's correlation with it),
    # so the range's sigma gains less than the span's: a few per cent here
    assert rel_s < 0.97 * rel_c, (rel_s, rel_c)
    assert np.isfinite(st_s.nees).sum() > 0.9 * len(st_s)  # NEES over the 6 position/velocity states


def test_wingspan_state_stays_near_its_prior_without_an_own_manoeuvre():
    """nmac-headon-straight (own straight): the scale is not observable, the span's sigma stays near its prior."""
    st, _ = _run("nmac-headon-straight-wvga", wingspan_model="state")
    end = st.dropna(subset=["wingspan_sigma_m"]).iloc[-5:]
    assert (end.wingspan_sigma_m > 0.9 * 0.35).all(), end.wingspan_sigma_m.tolist()


def test_velocity_prior_mean_is_used_at_initialisation():
    R = np.eye(3)[[1, 2, 0]]  # camera looking north (x east, y down, z north)
    x = np.array([900.0, 20.0, -15.0, 0.0, 0.0, 0.0])
    z = measurement_function(x, R, CAM)
    v_own = np.array([30.0, 0.0, 0.0])
    for mean in ((0.0, 0.0, 0.0), (-45.0, 10.0, 0.0)):
        ekf = IntruderEKF(CAM, TrackerOptions(intruder_velocity_prior_ned_mps=mean))
        assert ekf.initialise(z, R, own_vel_ned_mps=v_own).ok
        assert np.allclose(ekf.x[3:6], np.array(mean) - v_own)
        assert np.allclose(np.diag(ekf.P)[3:6], [40.0**2, 40.0**2, 3.0**2])
    for bad in ((0.0, 0.0), (np.nan, 0.0, 0.0), "fast"):
        with pytest.raises(ValueError, match="intruder_velocity_prior_ned_mps"):
            TrackerOptions(intruder_velocity_prior_ned_mps=bad)


def test_random_prior_draw_is_centred_on_the_truth_with_the_filters_own_sigma():
    """prior_draw='random': the textbook Monte Carlo test draws each run's prior mean from the filter's own prior
    around the truth (wingspan 11.27 m +- 0.35 m, intruder velocity +- 40 m/s per horizontal axis);
    'fixed' keeps the deployed prior (11.0 m, zero velocity) in every run."""
    e = _entry("headon-above-straight-wvga")
    truth = encounter_truth(e.scenario, seed=e.scenario.seed)
    z, _ = tips_measurements(truth.tips_uv)
    k0 = int(np.argmax(np.isfinite(z[:, 0])))
    v_true = truth.x_true[k0, 3:6] + truth.own_vel_ned_mps[k0]
    fixed, _ = _tracker_options(EncounterEvalOptions(), truth, z)
    assert fixed.wingspan_m == 11.0 and fixed.intruder_velocity_prior_ned_mps == (0.0, 0.0, 0.0)
    b, v = [], []
    o = EncounterEvalOptions(prior_draw="random")
    for seed in range(400):
        info = {**truth.info, "seed": seed}
        t = type(truth)(**{**truth.__dict__, "info": info})
        topt, _ = _tracker_options(o, t, z)
        b.append(topt.wingspan_m)
        v.append(topt.intruder_velocity_prior_ned_mps)
    b, v = np.array(b), np.array(v) - v_true
    assert abs(b.mean() - 11.27) < 3 * 0.35 / 20 and 0.3 < b.std() < 0.4
    assert np.all(np.abs(v.mean(0)) < 3 * np.array([40.0, 40.0, 3.0]) / 20)
    assert np.allclose(v.std(0), [40.0, 40.0, 3.0], rtol=0.15)
    # the same seed gives the same draw (both ground-truth sources of a run share it)
    again = _tracker_options(o, type(truth)(**{**truth.__dict__, "info": {**truth.info, "seed": 0}}), z)[0]
    assert again.wingspan_m == b[0]


@pytest.mark.parametrize("kw, name", [({"wingspan_model": "known"}, "wingspan_model"),
                                      ({"prior_draw": "truth"}, "prior_draw"),
                                      ({"intruder_speed_sigma_mps": 0.0}, "intruder_speed_sigma_mps")])
def test_bad_options_name_the_field(kw, name):
    with pytest.raises(ValueError, match=name):
        EncounterEvalOptions(**kw)


def test_track_benchmark_chooses_the_wingspan_model_on_tune_and_reports_the_random_prior_anees(tmp_path):
    from vsaa.cli import main

    out = tmp_path / "rep"
    rc = main(["track-benchmark", str(SUITE), "--quick", "--only", "nmac-headon-straight-wvga",
               "converging-below-sinusoid-wvga", "--sources", "gt_tips", "--wingspan-models", "consider", "state",
               "--risk-samples", "20", "--out", str(out), "-q"])
    assert rc == 0
    tun = pd.read_csv(out / "tuning_noise_scale.csv")
    assert set(tun.wingspan_model) == {"consider", "state"} and set(tun.prior_draw) == {"random"}
    assert set(tun.encounter) == {"nmac-headon-straight-wvga"}  # the tune encounter only
    assert tun.chosen.any()
    enc = pd.read_csv(out / "encounters.csv")
    assert enc.anees_random_prior.notna().all() and set(enc.encounter) == {"nmac-headon-straight-wvga",
                                                                           "converging-below-sinusoid-wvga"}
    goals = pd.read_csv(out / "goals.csv")
    assert "encounters_anees_inside95_random_prior" in goals
    md = (out / "tracking.md").read_text()
    assert "anees_random_prior" in md and "wingspan model" in md
    assert "--wingspan-models consider state" in (out / "tracking.json").read_text()


def test_track_benchmark_chooses_the_process_noise_floor_on_tune(tmp_path):
    """``--accel-psd-floor`` candidates are scored on the tune encounters (textbook test) and the chosen one
    is the one the report and every encounter then run with."""
    from vsaa.cli import main

    out = tmp_path / "rep"
    rc = main(["track-benchmark", str(SUITE), "--quick", "--only", "nmac-headon-straight-wvga",
               "converging-below-sinusoid-wvga", "--sources", "gt_tips", "--process-noise", "scenario",
               "--accel-psd-floor", "0.0025", "0.04", "--risk-samples", "20", "--out", str(out), "-q"])
    assert rc == 0
    tun = pd.read_csv(out / "tuning_noise_scale.csv")
    assert sorted(set(tun.accel_psd_floor)) == [0.0025, 0.04]
    assert set(tun.encounter) == {"nmac-headon-straight-wvga"}
    best = tun.groupby("accel_psd_floor")["score_mean_abs_log_anees_over_6"].first().idxmin()
    assert tun[tun.chosen].accel_psd_floor.unique().tolist() == [best]
    assert f"process-noise floor {best:g} m^2/s^3" in (out / "tracking.md").read_text()
    assert "--accel-psd-floor 0.0025 0.04" in (out / "tracking.json").read_text()
    o = json.loads((out / "tracking.json").read_text())["options"]   # the models not offered: the tune choice
    assert (o["wingspan_model"], o["size_noise_model"]) == ("state", "attitude")
    assert set(tun.wingspan_model) == {"state"} and set(tun.size_noise_model) == {"attitude"}


@pytest.mark.parametrize("floors", [[], [0.0], [-1e-3], [float("nan")], ["x"]])
def test_accel_psd_floor_candidates_are_validated(floors):
    from evaluation.tracking.benchmark import check_accel_psd_floors

    with pytest.raises(ValueError, match="accel_psd_floors"):
        check_accel_psd_floors(floors)


def test_bad_accel_psd_floor_on_the_command_line_names_the_option(tmp_path, capsys):
    from vsaa.cli import main

    assert main(["track-benchmark", str(SUITE), "--quick", "--only", "nmac-headon-straight-wvga",
                 "--accel-psd-floor", "0", "--out", str(tmp_path / "r"), "-q"]) == 2
    assert "--accel-psd-floor" in capsys.readouterr().err
    assert not (tmp_path / "r" / "tracking.md").exists()


def test_judge_encounters_alone_run_the_settings_given_or_refuse_a_choice(tmp_path, capsys):
    """With only judge encounters selected there is nothing to choose filter settings on: one candidate each is
    flown as given (it was silently replaced by the code's defaults before), several are refused by name before
    anything is run."""
    from vsaa.cli import main

    judge = "converging-below-sinusoid-wvga"
    bad = tmp_path / "bad"
    assert main(["track-benchmark", str(SUITE), "--quick", "--only", judge, "--sources", "gt_tips",
                 "--accel-psd-floor", "0.0025", "0.04", "--wingspan-models", "state", "--out", str(bad), "-q"]) == 2
    err = capsys.readouterr().err
    assert "--accel-psd-floor" in err and "tune encounter" in err and "--wingspan-models" not in err
    assert not (bad / "tracking.md").exists()
    out = tmp_path / "rep"
    assert main(["track-benchmark", str(SUITE), "--quick", "--only", judge, "--sources", "gt_tips",
                 "--wingspan-models", "state", "--size-noise-models", "attitude", "--process-noise", "scenario",
                 "--accel-psd-floor", "0.04", "--risk-samples", "20", "--out", str(out), "-q"]) == 0
    md = (out / "tracking.md").read_text()
    assert ("Filter settings as given" in md and "wingspan model 'state'" in md and "size noise model 'attitude'" in md
            and "process-noise floor 0.04 m^2/s^3" in md)
    assert not (out / "tuning_noise_scale.csv").exists()
    o = json.loads((out / "tracking.json").read_text())["options"]
    assert (o["wingspan_model"], o["size_noise_model"], o["accel_psd_floor"]) == ("state", "attitude", 0.04)


def test_fixed_process_noise_never_reads_the_scenarios_intruder_noise():
    """``process_noise='scenario'`` matches the filter to each intruder's own white acceleration (0.5 m/s^2 on the
    NMAC head-on: 0.0025 m^2/s^3) over the floor; ``'fixed'`` flies the floor itself on every encounter, the
    truth's noise never read (what a filter in flight can know); an explicit PSD wins over both."""
    noisy = _entry("nmac-headon-straight-wvga")
    quiet = _entry("headon-above-straight-wvga")
    assert noisy.scenario.intruder.accel_noise_mps2 == 0.5 and quiet.scenario.intruder.accel_noise_mps2 == 0.0
    q = {}
    for e in (noisy, quiet):
        truth = encounter_truth(e.scenario, seed=e.scenario.seed)
        z, _ = tips_measurements(truth.tips_uv, np.array([0.13, -0.21]))
        for mode in ("scenario", "fixed"):
            o = EncounterEvalOptions(runs=1, process_noise=mode, accel_psd_floor=4e-4)
            q[e.name, mode] = _tracker_options(o, truth, z)[0].accel_psd_m2ps3
        o = EncounterEvalOptions(runs=1, process_noise="fixed", accel_psd_m2ps3=0.3)
        assert _tracker_options(o, truth, z)[0].accel_psd_m2ps3 == 0.3
    assert q[noisy.name, "scenario"] == pytest.approx(0.0025) and q[quiet.name, "scenario"] == 4e-4
    assert q[noisy.name, "fixed"] == q[quiet.name, "fixed"] == 4e-4
    with pytest.raises(ValueError, match="process_noise: 'known'"):
        EncounterEvalOptions(process_noise="known")
    # the IMM: a quiet and a manoeuvring model, the same bank on every encounter
    for e in (noisy, quiet):
        truth = encounter_truth(e.scenario, seed=e.scenario.seed)
        z, _ = tips_measurements(truth.tips_uv, np.array([0.13, -0.21]))
        topt = _tracker_options(EncounterEvalOptions(runs=1, process_noise="imm", accel_psd_floor=1e-5), truth, z)[0]
        assert topt.accel_psd_models_m2ps3 == (1e-5, 0.0025)
    with pytest.raises(ValueError, match="accel_psd_manoeuvre"):
        EncounterEvalOptions(process_noise="imm", accel_psd_manoeuvre=0.0)


def test_track_benchmark_chooses_one_fixed_process_noise_on_tune(tmp_path):
    """``--process-noise fixed --accel-psd-floor Q...``: the candidates are PSDs for every encounter, chosen on the
    tune encounters; the report says the scenario's noise was not read."""
    from vsaa.cli import main

    out = tmp_path / "rep"
    assert main(["track-benchmark", str(SUITE), "--quick", "--only", "nmac-headon-straight-wvga",
                 "converging-below-sinusoid-wvga", "--sources", "gt_tips", "--process-noise", "fixed",
                 "--accel-psd-floor", "0.0025", "0.04", "--risk-samples", "20", "--out", str(out), "-q"]) == 0
    tun = pd.read_csv(out / "tuning_noise_scale.csv")
    assert set(tun.process_noise) == {"fixed"}
    best = tun.groupby("accel_psd_floor")["score_mean_abs_log_anees_over_6"].first().idxmin()
    md = (out / "tracking.md").read_text()
    assert f"process noise {best:g} m^2/s^3 for every encounter" in md and "--process-noise fixed" in md
    assert json.loads((out / "tracking.json").read_text())["options"]["process_noise"] == "fixed"


def test_track_benchmark_flies_the_imm_when_asked(tmp_path):
    """``--process-noise imm``: the quiet model's PSD is chosen among ``--accel-psd-floor`` on tune, the report
    names the bank, and every ground-truth step carries the manoeuvring model's probability."""
    from vsaa.cli import main

    out = tmp_path / "rep"
    assert main(["track-benchmark", str(SUITE), "--quick", "--only", "nmac-headon-straight-wvga",
                 "converging-below-sinusoid-wvga", "--sources", "gt_tips_wing", "--process-noise", "imm",
                 "--accel-psd-floor", "0.00001", "0.0004", "--accel-psd-manoeuvre", "0.01", "--risk-samples", "20",
                 "--out", str(out), "-q"]) == 0
    md = (out / "tracking.md").read_text()
    assert "an IMM of a quiet model" in md and "manoeuvring one, 0.01 m^2/s^3" in md
    steps = pd.read_csv(out / "steps.csv.gz")
    p = steps.loc[steps.measured, "p_manoeuvre"]
    assert p.notna().all() and ((p >= 0) & (p <= 1)).all()


def test_auto_span_scale_sigma_widens_only_the_automatic_sources_wingspan_prior():
    """``auto_span_scale_sigma`` carries the window's encounter-level span scale (the visible fraction of the
    wing) in the wingspan state: the automatic source's prior sigma becomes hypot(0.35 m, 11 m x s); the
    ground-truth tips' filter is untouched; a negative value is refused by name."""
    from evaluation.detection.chain import ChainNoise
    from evaluation.tracking.encounters import _run_ekf, risk_options, tuned_options

    e = _entry("headon-above-straight-wvga")
    truth = encounter_truth(e.scenario, seed=e.scenario.seed)
    z, _ = tips_measurements(truth.tips_uv, np.array([0.13, -0.21]))
    sig = {}
    for s in (0.0, 0.2):
        o = tuned_options(runs=1, auto_span_scale_sigma=s)
        for auto in (False, True):
            out, _ = _run_ekf(truth, z, truth.tips_uv, o, size_model="wing", risk=risk_options(o),
                              chain_noise=ChainNoise() if auto else None)
            k = int(np.argmax(np.isfinite(out.range_m)))
            sig[s, auto] = float(np.sqrt(out.P[k][6, 6]))
    assert sig[0.0, True] == pytest.approx(0.35, rel=0.1)
    assert sig[0.2, True] == pytest.approx(np.hypot(0.35, 2.2), rel=0.1)
    assert sig[0.0, False] == sig[0.2, False]
    with pytest.raises(ValueError, match="auto_span_scale_sigma"):
        EncounterEvalOptions(auto_span_scale_sigma=-0.1)
