"""``vsaa benchmark`` on the tiny suite (real Blender renders: 3 scenarios x 3 frames of 240x135), and
``vsaa detect`` / ``vsaa wingtips --detections`` / ``vsaa track --detections`` on its datasets (issue 13)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from evaluation.detection.suite import load_suite

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "datasets" / "suite" / "tiny.toml"
HOOK_ROWS = []


def vsaa(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "vsaa.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"), check=False)
    if check and proc.returncode != 0:
        raise AssertionError(f"vsaa {args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    pytest.importorskip("bpy")
    out = tmp_path_factory.mktemp("bench") / "out"
    vsaa("benchmark", TINY, "--out", out, "-q")
    return out


def hook(item, out_dir):
    """An [[evaluation]] entry as issue 14's tracking evaluation would be: rows per scenario."""
    assert item.dataset_dir.is_dir() and set(item.detections) == {"baseline", "sztaki", "cmo_hmm"}
    (out_dir / f"{item.name}.txt").write_text("seen")
    return [{"frames": len(pd.read_csv(item.dataset_dir / "groundtruth.csv")), "kind": item.kind}]


def broken_hook(item, out_dir):
    raise RuntimeError("deliberately broken")


def test_benchmark_outputs(bench):
    for name in ("table.csv", "table.md", "encounters.csv", "false_alarms.csv", "pd_by_span.csv",
                 "pd_by_range.csv", "pd_by_scr.csv", "chain.csv", "soc.csv", "pd_vs_range.png", "pd_vs_span.png",
                 "pd_vs_scr.png", "soc.png",
                 "benchmark.json"):
        assert (bench / name).is_file(), name
    table = pd.read_csv(bench / "table.csv")
    assert len(table) == 3 * 2 * 2   # methods x roles x operating points
    assert set(table["role"]) == {"tune", "judge"} and set(table["operating_point"]) == {"declared", "tuned"}
    tune = table[(table["role"] == "tune")]
    assert (tune["intruder_free_frames"] == 3).all() and (tune["visible_frames"] == 3).all()
    # the tuned threshold keeps the tune flyover's false alarms within 1e-4 per frame, i.e. none
    tuned = tune[tune["operating_point"] == "tuned"]
    assert (tuned["fp_intruder_free"] == 0).all()
    assert (tuned["fppi_ub95"] > 0.99).all()    # 3 frames bound nothing: chi2(0.95, 2) / 2 / 3
    # false positives split by the side of the horizon line they were declared on
    assert (table["fp_all_above"] + table["fp_all_below"] == table["fp_all"]).all()
    fa = pd.read_csv(bench / "false_alarms.csv")
    assert (fa["fp_above"] + fa["fp_below"] == fa["fp"]).all()
    # how near each flyover came to a false positive: every candidate there is a false one, so a ratio >= 1 is
    # a false positive and one below 1 is none
    at = fa[fa["operating_point"] == "tuned"].dropna(subset=["max_score_over_threshold"])
    assert len(at) and ((at["max_score_over_threshold"] >= 1) == (at["fp"] > 0)).all()
    assert fa.loc[fa["operating_point"] == "declared", "max_score_over_threshold"].isna().all()
    assert "## False alarms per intruder-free scenario (tuned point)" in (bench / "table.md").read_text()
    # what they are: the strongest candidates of the flyover, crops drawn (fa_top_<method>.png)
    top = pd.read_csv(bench / "fa_top_candidates.csv")
    for m, t in top.groupby("method"):
        assert (bench / f"fa_top_{m}.png").is_file() and t["ratio"].is_monotonic_decreasing
        assert t["ratio"].max() == pytest.approx(at.set_index("method").loc[m, "max_score_over_threshold"])
    judge = table[table["role"] == "judge"]
    assert judge["intruder_free_frames"].fillna(0).eq(0).all() and (judge["visible_frames"] == 3).all()
    enc = pd.read_csv(bench / "encounters.csv")
    assert set(enc["scenario"]) == {"tiny-headon-tune", "tiny-converging-judge"}
    truth = pd.read_csv(bench / "metrics" / "truth_tiny-converging-judge.csv")
    assert set(truth["background"]) == {"terrain"}           # below the horizon, from the ground truth
    head = pd.read_csv(bench / "metrics" / "truth_tiny-headon-tune.csv")
    assert set(head["background"]) == {"sky"}
    # the intruder's signal-to-clutter ratio from the rendered frames: a Cessna seen against the sky stands out
    assert head["scr"].notna().all() and (head["scr"] > 1.0).all() and (head["ring_sd_grey"] > 0).all()
    scr = pd.read_csv(bench / "pd_by_scr.csv")
    assert {"method", "role", "population", "bin", "n", "pd"} <= set(scr.columns)
    assert "signal-to-clutter" in (bench / "table.md").read_text()
    # rendered just now: every dataset records today's render code, and the report says so
    from vsaa.codehash import render_code_version
    prov = json.loads((bench / "benchmark.json").read_text())["render_code"]
    assert prov["now"] == render_code_version() and len(prov["datasets"]) == 3
    assert {d["status"] for d in prov["datasets"].values()} == {"current"}
    for ds in prov["datasets"]:
        meta = json.loads((bench / "datasets" / ds / "metadata.json").read_text())
        manifest = json.loads((bench / "datasets" / ds / "render_manifest.json").read_text())
        assert meta["render_code"] == manifest["render_code"] == render_code_version()
    assert "Datasets: 3 scored, render code" in (bench / "table.md").read_text()
    chain = pd.read_csv(bench / "chain.csv")
    assert set(chain["source"]) == {"detections", "groundtruth_tips", "groundtruth_tips_same_frames"}
    gt_chain = chain[chain["source"] == "groundtruth_tips"]
    # three frames are fewer than the tracking benchmark's filter needs (5): the chain says so, no figures
    assert (gt_chain["measured"] == 3).all() and (~gt_chain["tracked"].astype(bool)).all()
    assert gt_chain["median_range_err_pct"].isna().all() and (gt_chain["initialised"] == 0).all()
    meta = json.loads((bench / "benchmark.json").read_text())
    assert meta["datasets_rendered"] == 3 and set(meta["tuned_thresholds"]) == {"baseline", "sztaki", "cmo_hmm"}
    assert "Pd >= 0.9" in (bench / "table.md").read_text()


def test_benchmark_resumes_without_rework(bench):
    det = bench / "detections" / "sztaki" / "tiny-headon-tune.csv"
    before = det.stat().st_mtime_ns
    vsaa("benchmark", TINY, "--out", bench, "--no-render", "--no-chain", "--no-plots", "-q")
    assert json.loads((bench / "benchmark.json").read_text())["datasets_rendered"] == 0
    assert det.stat().st_mtime_ns == before


def test_evaluation_hooks(bench, tmp_path):
    from evaluation.detection.benchmark import BenchmarkOptions, run_benchmark
    suite = tmp_path / "suite.toml"
    files = "\n".join(f'[[scenario]]\nfile = "{ROOT / "datasets" / "suite" / f}"\nrole = "{r}"\n'
                      for f, r in (("tiny-encounter-tune.toml", "tune"), ("tiny-flyover.toml", "tune"),
                                   ("tiny-encounter-judge.toml", "judge")))
    suite.write_text('name = "hooked"\n[render]\nframe_count = 3\n' + files +
                     '[[evaluation]]\nname = "tracking"\nentry = "test_detection_benchmark:hook"\n'
                     '[[evaluation]]\nname = "broken"\nentry = "test_detection_benchmark:broken_hook"\n'
                     'roles = ["judge"]\n')
    run_benchmark(suite, bench, BenchmarkOptions(render=False, chain=False, plots=False))
    rows = pd.read_csv(bench / "evaluations" / "tracking.csv")
    assert list(rows["scenario"]) == ["tiny-headon-tune", "tiny-converging-judge"]   # encounters only
    assert list(rows["frames"]) == [3, 3] and (bench / "evaluations" / "tracking" / "tiny-headon-tune.txt").is_file()
    broken = pd.read_csv(bench / "evaluations" / "broken.csv")
    assert list(broken["scenario"]) == ["tiny-converging-judge"] and "deliberately" in broken["error"][0]


def test_detect_wingtips_and_track_from_detections(bench, tmp_path):
    ds = bench / "datasets" / "tiny-headon-tune"
    out = tmp_path / "det.csv"
    p = vsaa("detect", ds, "--method", "sztaki", "--out", out, "--no-progress")
    assert "declared" in p.stdout
    df = pd.read_csv(out)
    assert list(df.columns) == ["frame", "candidate_id", "u", "v", "size_px", "score", "above_horizon", "detected",
                                "span_px", "box_left", "box_top", "box_width", "box_height", "merged_into"]
    assert df["span_px"].isna().all()          # plain SZTAKI does not estimate the span, nor its blob's box
    assert df[["box_left", "box_top", "box_width", "box_height"]].isna().all().all()
    # one declaration per blob; a merged member names its declaration, on the same frame
    m = df[df["merged_into"] >= 0]
    reps = df.set_index(["frame", "candidate_id"])
    assert all(reps.loc[(r.frame, r.merged_into), "detected"] == 1 for r in m.itertuples())
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["method"] == "sztaki" and len(side["status"]) == 3 and side["attitude"] == "groundtruth"
    # wingtips with the region of interest from the detections; frames without one say so
    none = tmp_path / "none.csv"
    df.assign(detected=0).to_csv(none, index=False)
    tips = tmp_path / "tips.csv"
    vsaa("wingtips", ds, "--detections", none, "--out", tips, "-q")
    t = pd.read_csv(tips)
    assert len(t) == 3 and set(t["reason"]) == {"no_detection"} and not t["ok"].any()
    vsaa("wingtips", ds, "--detections", out, "--out", tips, "-q")
    assert len(pd.read_csv(tips)) == 3
    trk = tmp_path / "track.csv"
    vsaa("track", ds, "--source", "frames", "--detections", out, "--out", trk, "-q")
    meta = json.loads(trk.with_suffix(".json").read_text())
    assert meta["measurement_source"] == "detections+wingtips" and "regions of interest" in meta["measurement_note"]
    assert meta["measurement_noise"].startswith("evaluation.detection.chain.ChainNoise")
    # a track without a single measurement says so, and its summary holds no NaN (strict JSON)
    p = vsaa("track", ds, "--source", "frames", "--detections", none, "--out", trk, "-q")
    assert "never initialised (0 of 3 frames measured" in p.stderr
    summary = json.loads(trk.with_suffix(".json").read_text(), parse_constant=lambda c: pytest.fail(c))["summary"]
    assert summary["updates"] == 0 and summary["median_abs_range_err_pct"] is None
    # detections of another dataset with the same frame numbers: refused by their sidecar's dataset_id
    other = tmp_path / "other.csv"
    vsaa("detect", bench / "datasets" / "tiny-converging-judge", "--method", "sztaki", "--out", other,
         "--no-progress", "-q")
    assert set(pd.read_csv(other)["frame"]) <= set(df["frame"])
    for cmd in (("wingtips", ds, "--detections", other, "--out", tips),
                ("track", ds, "--source", "frames", "--detections", other, "--out", trk)):
        bad = vsaa(*cmd, check=False)
        assert bad.returncode == 2 and "another dataset" in bad.stderr and "tiny-converging-judge" in bad.stderr
    # ego-motion from the images (thesis-2 five-point solver) instead of the ground-truth attitude
    est = tmp_path / "est.csv"
    vsaa("detect", ds, "--method", "cmo_hmm", "--attitude", "estimated", "--out", est, "--no-progress", "-q")
    note = json.loads(est.with_suffix(".json").read_text())["attitude_note"]
    assert note.startswith("estimated") and "position from the navigation" in note
    # bad inputs: clear errors naming the argument
    bad = vsaa("wingtips", ds, "--detections", tmp_path / "missing.csv", "--out", tips, check=False)
    assert bad.returncode == 2 and "--detections" in bad.stderr
    bad = vsaa("detect", ds, "--method", "cmo_hmm", "--options", '{"nope": 1}', "--out", out, check=False)
    assert bad.returncode == 2 and "nope" in bad.stderr
    bad = vsaa("detect", ds, "--method", "sztaki", "--out", tmp_path / "x.txt", check=False)
    assert bad.returncode == 2 and "--out" in bad.stderr
    # an output that cannot be written is refused before any frame is detected (no progress bar started)
    (tmp_path / "afile").write_text("")
    bad = vsaa("detect", ds, "--method", "sztaki", "--out", tmp_path / "afile" / "d.csv", check=False)
    assert bad.returncode == 2 and "--out" in bad.stderr and "is a file" in bad.stderr and "detect sztaki" not in bad.stderr
    (tmp_path / "folder.csv").mkdir()
    bad = vsaa("detect", ds, "--method", "sztaki", "--out", tmp_path / "folder.csv", check=False)
    assert bad.returncode == 2 and "is a folder" in bad.stderr


def test_estimated_attitude_keeps_the_navigations_position(bench, monkeypatch):
    """With the estimated attitude the ground-plane warp still has its translation, t = -R_est C (the recorded
    camera centre, as navigation gives it): an estimate equal to the truth detects exactly as the truth does
    (without the translation the stabilised detector's warp is the rotation's alone, and its output differs)."""
    from evaluation.detection import egomotion
    from evaluation.detection.io import detect_dataset
    from vsaa.dataset import Dataset

    ds = Dataset.open(bench / "datasets" / "tiny-headon-tune")
    monkeypatch.setattr(egomotion, "estimated_attitudes", lambda d, frames, **kw: (
        egomotion.groundtruth_attitudes(d, frames), [""] * (len(frames) - 1), [""] * (len(frames) - 1)))
    gt, _ = detect_dataset(ds, "stabilised", attitude="groundtruth")
    est, info = detect_dataset(ds, "stabilised", attitude="estimated")
    pd.testing.assert_frame_equal(gt, est)
    assert "position from the navigation" in info["attitude_note"]


def test_suite_file_validation(tmp_path):
    s = load_suite(TINY)
    assert [i.role for i in s.items] == ["tune", "tune", "judge"] and s.items[1].kind == "flyover"
    real = load_suite(ROOT / "datasets" / "suite")
    kinds = {(i.role, i.kind) for i in real.items}
    assert kinds == {("tune", "encounter"), ("tune", "flyover"), ("judge", "encounter"), ("judge", "flyover")}
    enc = ROOT / "datasets" / "suite" / "tiny-encounter-tune.toml"
    head = 'name = "x"\n[[scenario]]\nfile = "' + str(enc) + '"\n'
    cases = {
        head.replace('name = "x"', 'name = "x"\nbogus = 1') + 'role = "tune"\n': "bogus",
        head + 'role = "train"\n': "role",
        'name = "x"\n[[scenario]]\nfile = "nope.toml"\nrole = "tune"\n': "nope.toml",
        head + 'role = "tune"\n[[scenario]]\nfile = "' + str(enc) + '"\nrole = "judge"\n': "twice",
        head + 'role = "tune"\n[[evaluation]]\nname = "t"\nentry = "no colon"\n': "entry",
    }
    for i, (text, word) in enumerate(cases.items()):
        p = tmp_path / f"s{i}.toml"
        p.write_text(text)
        with pytest.raises(ValueError, match=word):
            load_suite(p)
    with pytest.raises(ValueError, match="SUITE"):
        load_suite(tmp_path / "missing")


def _suite_on_rendered(bench, tmp_path, name, datasets, entries):
    """A suite file over the tiny suite's scenario files, ``entries`` (file, role, render), and an --out folder
    whose ``datasets`` link to the module's renders of ``datasets`` (nothing is rendered again)."""
    out = tmp_path / "out"
    (out / "datasets").mkdir(parents=True)
    for ds in datasets:
        (out / "datasets" / ds).symlink_to(bench / "datasets" / ds)
    suite = tmp_path / "suite.toml"
    suite.write_text(f'name = "{name}"\n[render]\nframe_count = 3\n' + "\n".join(
        f'[[scenario]]\nfile = "{ROOT / "datasets" / "suite" / f}"\nrole = "{r}"\nrender = {x}\n'
        for f, r, x in entries))
    return suite, out


def test_render_false_entries_are_not_rendered(bench, tmp_path):
    """`render = false`: the benchmark scores what is there and lists the rest as not measured."""
    from evaluation.detection.benchmark import BenchmarkOptions, run_benchmark
    suite, out = _suite_on_rendered(bench, tmp_path, "partial", ("tiny-headon-tune", "tiny-flyover-fa"),
                                    (("tiny-encounter-tune.toml", "tune", "true"), ("tiny-flyover.toml", "tune", "true"),
                                     ("tiny-encounter-judge.toml", "judge", "false")))
    res = run_benchmark(suite, out, BenchmarkOptions(methods=("baseline",), chain=False, plots=False))
    assert res["summary"]["datasets_rendered"] == 0
    assert res["summary"]["not_measured"] == ["tiny-converging-judge"]
    assert not (out / "datasets" / "tiny-converging-judge").exists()
    assert "Not measured" in (out / "table.md").read_text()


def test_a_dataset_the_suite_no_longer_describes_is_refused(bench, tmp_path):
    """A suite file edited after its datasets were rendered (here: another sample count for one entry) is not
    scored from the old frames: refused before anything is written, naming the dataset and the key."""
    from evaluation.detection.benchmark import BenchmarkOptions, run_benchmark
    suite, out = _suite_on_rendered(bench, tmp_path, "edited", ("tiny-headon-tune", "tiny-flyover-fa"),
                                    (("tiny-encounter-tune.toml", "tune", "true"), ("tiny-flyover.toml", "tune", "true")))
    for opts in (BenchmarkOptions(methods=("baseline",), plots=False),
                 BenchmarkOptions(methods=("baseline",), render=False, plots=False)):
        run_benchmark(suite, out, opts)   # as rendered: scored
    (out / "table.csv").unlink()
    text = suite.read_text()
    suite.write_text(text.replace('role = "tune"\nrender = true\n', 'role = "tune"\nrender = true\nsamples = 3\n', 1))
    before = sorted(p.name for p in (out / "datasets" / "tiny-headon-tune" / "frames").iterdir())
    with pytest.raises(ValueError, match=r"tiny-headon-tune .*scenario\.render\.samples: recorded 2, this run 3"):
        run_benchmark(suite, out, BenchmarkOptions(methods=("baseline",), plots=False))
    assert not (out / "table.csv").exists()
    assert sorted(p.name for p in (out / "datasets" / "tiny-headon-tune" / "frames").iterdir()) == before


def test_a_suite_without_tune_scenarios_has_no_tuned_point(bench, tmp_path):
    """A judge-only suite (as suite-hd.toml was before its tune crossing): no threshold is chosen on nothing;
    every figure, the chain included, is at each detector's declared operating point, and table.md says so."""
    from evaluation.detection.benchmark import BenchmarkOptions, run_benchmark
    suite, out = _suite_on_rendered(bench, tmp_path, "judge-only", ("tiny-converging-judge", "tiny-flyover-fa"),
                                    (("tiny-encounter-judge.toml", "judge", "true"), ("tiny-flyover.toml", "judge", "true")))
    res = run_benchmark(suite, out, BenchmarkOptions(methods=("baseline", "sztaki"), render=False, plots=False))
    table = pd.read_csv(out / "table.csv")
    assert set(table["operating_point"]) == {"declared"} and list(table["role"]) == ["judge", "judge"]
    assert res["summary"]["tuned_thresholds"] == {"baseline": None, "sztaki": None}
    assert "No tune scenario" in (out / "table.md").read_text()
    assert set(pd.read_csv(out / "encounters.csv")["operating_point"]) == {"declared"}
    assert (out / "chain.csv").is_file() and (out / "pd_by_span.csv").is_file()


def test_suite_scene_override_keeps_the_geometry(tmp_path):
    """The real suite's [scene] moves issue 14's DEM-world files into FlightGear; the flight geometry (what
    `vsaa track-benchmark` reads from the files) is the same."""
    from vsaa.scenario import load_scenario, plan_frames
    real = load_suite(ROOT / "datasets" / "suite")
    rendered = [i for i in real.items if i.render]
    assert {i.name for i in rendered} >= {"nmac-headon-straight-wvga", "nmac-converging-sinusoid-wvga"}
    assert all(real.scenario(i).scene.terrain == "flightgear" for i in rendered)
    nmac = next(i for i in real.items if i.name == "nmac-headon-straight-wvga")
    as_written, as_rendered = load_scenario(nmac.scenario_path), real.scenario(nmac)
    assert as_written.scene.terrain == "dem" and as_rendered.render.samples == 2
    a, b = plan_frames(as_written).groundtruth, plan_frames(as_rendered).groundtruth
    pd.testing.assert_frame_equal(a, b)
    enc = ROOT / "datasets" / "suite" / "tiny-encounter-tune.toml"
    for extra, word in (('[scene]\nterrain = "moon"\n', "terrain"), ('[scene]\nhaze = 0.5\n', "haze"),
                        ('[render]\ndenoise = "max"\n', "denoise")):
        p = tmp_path / "bad.toml"
        p.write_text(f'name = "x"\n{extra}[[scenario]]\nfile = "{enc}"\nrole = "tune"\n')
        with pytest.raises(ValueError, match=word):
            load_suite(p)
    # the suite takes every denoiser a scenario takes (it passes the choice on to each scenario)
    p = tmp_path / "prefilter.toml"
    p.write_text(f'name = "x"\n[render]\nsamples = 2\ndenoise = "fast_prefilter"\n[[scenario]]\nfile = "{enc}"\n'
                 'role = "tune"\n')
    s = load_suite(p)
    assert s.scenario(s.items[0]).render.denoise == "fast_prefilter"
    # an entry's own samples / denoiser win over the suite's [render]; a bad one is refused by name
    p = tmp_path / "entry.toml"
    p.write_text(f'name = "x"\n[render]\nsamples = 2\ndenoise = "none"\n[[scenario]]\nfile = "{enc}"\n'
                 'role = "tune"\nsamples = 16\n')
    s = load_suite(p)
    assert s.items[0].render_overrides == {"samples": 16}
    r = s.scenario(s.items[0]).render
    assert (r.samples, r.denoise) == (16, "none")
    p.write_text(f'name = "x"\n[[scenario]]\nfile = "{enc}"\nrole = "tune"\nsamples = 0\n')
    with pytest.raises(ValueError, match="samples"):
        load_suite(p)
    # the two-pass keys (the intruder's region at its own samples over a cheap frame), for the suite and an entry
    p.write_text(f'name = "x"\n[render]\nsamples = 2\ndenoise = "none"\nstrategy = "two_pass"\nregion_samples = 16\n'
                 f'region_denoise = "none"\n[[scenario]]\nfile = "{enc}"\nrole = "tune"\n[[scenario]]\n'
                 f'file = "{ROOT / "datasets" / "suite" / "tiny-flyover.toml"}"\nrole = "tune"\nstrategy = "single"\n'
                 'samples = 16\n')
    s = load_suite(p)
    r = s.scenario(s.items[0]).render
    assert (r.strategy, r.samples, r.denoise, r.region_samples, r.region_denoise) == ("two_pass", 2, "none", 16, "none")
    assert s.items[1].render_overrides == {"samples": 16, "strategy": "single"}
    r = s.scenario(s.items[1]).render
    assert (r.strategy, r.samples) == ("single", 16)
    for bad, word in (('strategy = "three_pass"', "strategy"), ("region_samples = 0", "region_samples"),
                      ("region_margin_px = -1.0", "region_margin_px")):
        p.write_text(f'name = "x"\n[render]\n{bad}\n[[scenario]]\nfile = "{enc}"\nrole = "tune"\n')
        with pytest.raises(ValueError, match=word):
            load_suite(p)


def test_suite_holds_a_held_out_false_alarm_set():
    """The judge false-alarm bound the README reports (0 of 108 intruder-free frames, 0.028 per frame) needs
    the rendered judge flyovers: the held-out east flyover (100 frames of scenery no threshold saw) and the
    sinusoid (8), all in the FlightGear world."""
    from vsaa.scenario import plan_frames
    real = load_suite(ROOT / "datasets" / "suite")
    fly = [i for i in real.items if i.kind == "flyover" and i.role == "judge" and i.render]
    assert {i.name for i in fly} >= {"flyover-straight-east-wvga", "flyover-sinusoid-wvga"}
    frames = {i.name: len(plan_frames(real.scenario(i)).groundtruth) for i in fly}
    assert sum(frames.values()) >= 108 and frames["flyover-straight-east-wvga"] == 100, frames
    assert all(real.scenario(i).scene.terrain == "flightgear" for i in fly)
    assert all(real.scenario(i).render.samples == 16 for i in fly)   # terrain behind: 16 spp, as the others


def test_the_false_alarm_suite_is_held_out_whole_in_scenery_the_encounter_suite_never_shows():
    """datasets/suite-fa (`make detect-false-alarms`): 600 intruder-free frames, all judge (so it is scored at the
    encounter suite's tuned thresholds, `--thresholds-from`), at the encounter suite's camera and terrain sample
    count, on other islands or windward Oahu, with the conditions the encounter suite lacks."""
    from vsaa.scenario import plan_frames
    fa, enc = load_suite(ROOT / "datasets" / "suite-fa"), load_suite(ROOT / "datasets" / "suite")
    assert {i.role for i in fa.items} == {"judge"} and {i.kind for i in fa.items} == {"flyover"}
    scen = [fa.scenario(i) for i in fa.items]
    assert sum(len(plan_frames(s).groundtruth) for s in scen) == 600
    assert all(s.camera.preset == "wvga_70" and s.camera.scale == 1.0 for s in scen)
    assert all(s.render.samples == 16 and s.render.strategy == "single" for s in scen)
    assert all(s.scene.terrain == "flightgear" for s in scen)
    assert {s.scene.location for s in scen}.isdisjoint({enc.scenario(i).scene.location or "PHNL" for i in enc.items})
    assert sum(s.scene.clouds for s in scen) >= 2 and any(s.scene.haze > 0 for s in scen)
    assert any(s.scene.sun_elevation_deg < 20 for s in scen)
    assert {s.own.kind for s in scen} == {"straight", "sinusoidal", "zigzag"}


def test_clouds_are_in_the_tune_half_and_their_held_out_twins_elsewhere():
    """A cloud rule is chosen where thresholds are: the encounter suite's tune half holds cloudy intruder-free
    flyovers and an encounter against clouds. datasets/suite-cloud (`make detect-clouds`) holds their held-out
    twins, all judge, on islands that neither the tune half nor the already-seen datasets/suite-fa shows."""
    from vsaa.scenario import plan_frames
    enc, cloud = load_suite(ROOT / "datasets" / "suite"), load_suite(ROOT / "datasets" / "suite-cloud")
    fa = load_suite(ROOT / "datasets" / "suite-fa")
    tune = [i for i in enc.items if i.role == "tune" and i.render and enc.scenario(i).scene.clouds]
    assert {i.kind for i in tune} == {"flyover", "encounter"}
    assert sum(len(plan_frames(enc.scenario(i)).groundtruth) for i in tune if i.kind == "flyover") >= 120
    assert {i.role for i in cloud.items} == {"judge"} and {i.kind for i in cloud.items} == {"flyover", "encounter"}
    scen = [cloud.scenario(i) for i in cloud.items]
    assert all(s.scene.clouds and s.scene.terrain == "flightgear" and s.camera.preset == "wvga_70" for s in scen)
    seen = {enc.scenario(i).scene.location or "PHNL" for i in enc.items} | {fa.scenario(i).scene.location for i in fa.items}
    assert {s.scene.location for s in scen}.isdisjoint(seen)
    for it, s in zip(cloud.items, scen):   # rendered as the encounter suite renders the same kind
        r = s.render
        if it.kind == "flyover":
            assert (r.strategy, r.samples, r.denoise) == ("single", 16, "none"), it.name
        else:
            assert (r.strategy, r.samples, r.region_samples, r.region_denoise) == ("two_pass", 2, 16, "none"), it.name
    assert {s.seed for s in scen}.isdisjoint({enc.scenario(i).seed for i in enc.items})


def test_suite_renders_the_intruder_against_sky_at_16_spp_and_terrain_in_one_pass():
    """What suite.toml says of its renders: the encounters with sky behind the intruder have its region at
    16 spp over a 2-spp frame (two-pass, no denoiser); whatever has land behind the intruder or in view is
    rendered in one pass, where a 16-spp region over a 2-spp city would be a tell."""
    real = load_suite(ROOT / "datasets" / "suite")
    sky = []
    for it in real.items:
        r = real.scenario(it).render
        if r.strategy == "two_pass":
            sky.append(it.name)
            assert (r.samples, r.region_samples, r.region_denoise, r.denoise) == (2, 16, "none", "none"), it.name
            assert "below" not in it.tags and it.kind == "encounter", it.name
    rendered_sky = {i.name for i in real.items if i.render and "below" not in i.tags and i.kind == "encounter"}
    assert rendered_sky <= set(sky) and len(rendered_sky) == 12, sorted(rendered_sky - set(sky))
    assert all(real.scenario(i).render.strategy == "single" for i in real.items if "below" in i.tags or i.kind == "flyover")
    hd = load_suite(ROOT / "datasets" / "suite" / "suite-hd.toml")
    assert [i.name for i in hd.items if hd.scenario(i).render.strategy == "two_pass"] == [
        "crossing-above-sinusoid-hd", "headon-above-straight-hd"]


def test_a_dataset_other_render_code_made_is_scored_only_once_a_rerendered_frame_matches(bench, tmp_path, monkeypatch):
    """A dataset whose recorded render code is not today's is not reused on its word: one of its frames is
    rendered again and compared (byte for byte on this CPU). Rendering off, it is refused, unless the user
    accepts it unchecked; a frame that no longer matches is refused by name; a passed check is kept."""
    import shutil

    import evaluation.detection.benchmark as bm
    from evaluation.detection.benchmark import BenchmarkOptions, run_benchmark
    from render.reproduce import probe_frame
    from vsaa.codehash import render_code_version

    suite, out = _suite_on_rendered(bench, tmp_path, "code", (),
                                    (("tiny-encounter-tune.toml", "tune", "true"), ("tiny-flyover.toml", "tune", "true")))
    for ds in ("tiny-headon-tune", "tiny-flyover-fa"):      # copies: the module's renders stay as they are
        shutil.copytree(bench / "datasets" / ds, out / "datasets" / ds)
    quick = {"methods": ("baseline",), "chain": False, "plots": False}
    res = run_benchmark(suite, out, BenchmarkOptions(**quick, render=False))
    prov = res["summary"]["render_code"]
    assert prov["now"] == render_code_version()
    assert {d["status"] for d in prov["datasets"].values()} == {"current"}
    assert {d["known_by"] for d in prov["datasets"].values()} == {"recorded"}

    meta_p = out / "datasets" / "tiny-headon-tune" / "metadata.json"
    meta = json.loads(meta_p.read_text())
    meta["render_code"] = "0" * 16                         # as if an older renderer had made it
    meta_p.write_text(json.dumps(meta))
    (out / "table.csv").unlink()
    with pytest.raises(ValueError, match=r"tiny-headon-tune \(rendered by other render code: 0{16} \(recorded\), "
                                         r"today's [0-9a-f]{16}; rendering is off"):
        run_benchmark(suite, out, BenchmarkOptions(**quick, render=False))
    assert not (out / "table.csv").exists()
    res = run_benchmark(suite, out, BenchmarkOptions(**quick, render=False, render_code="any"))
    assert res["summary"]["render_code"]["datasets"]["tiny-headon-tune"]["status"] == "unchecked"
    assert "1 made by other render code and not checked** (--any-render-code): tiny-headon-tune" in (
        out / "table.md").read_text()

    res = run_benchmark(suite, out, BenchmarkOptions(**quick))   # rendering on: one frame re-rendered, the same
    d = res["summary"]["render_code"]["datasets"]["tiny-headon-tune"]
    gt = pd.read_csv(out / "datasets" / "tiny-headon-tune" / "groundtruth.csv")
    assert d["status"] == "verified" and d["check"]["ok"] and d["check"]["frame"] == probe_frame(gt)
    assert d["check"]["mode"] == "bytes" and d["check"]["reason"] == "byte-identical"
    checks = json.loads((out / bm.RENDER_CODE_CHECKS).read_text())
    assert checks["tiny-headon-tune"]["render_code_now"] == render_code_version()
    assert "1 made by other render code and checked by re-rendering a frame" in (out / "table.md").read_text()

    def no_probe(task):
        raise AssertionError(f"re-rendered again: {task}")
    monkeypatch.setattr(bm, "probe_task", no_probe)              # the passed check is kept
    assert run_benchmark(suite, out, BenchmarkOptions(**quick))["summary"]["render_code"]["datasets"][
        "tiny-headon-tune"]["status"] == "verified"
    monkeypatch.undo()

    # pixels that today's code does not make: refused, naming the frame; the dataset is left as it was
    frame_p = out / "datasets" / "tiny-headon-tune" / "frames" / f"{probe_frame(gt):06d}.png"
    import cv2
    img = cv2.imread(str(frame_p))
    img[:, :, 1] = 255 - img[:, :, 1]
    cv2.imwrite(str(frame_p), img)
    tampered = frame_p.read_bytes()
    (out / bm.RENDER_CODE_CHECKS).unlink()
    with pytest.raises(ValueError, match=rf"tiny-headon-tune \(rendered by other render code: 0{{16}} \(recorded\), "
                                         rf"today's [0-9a-f]{{16}}; frame {probe_frame(gt)} re-rendered today "
                                         r"differs: frames/0000\d\d\.png differs"):
        run_benchmark(suite, out, BenchmarkOptions(**quick))
    assert frame_p.read_bytes() == tampered

    # a dataset from before render_code was recorded, whose git commit is unknown: nothing names its code
    meta.pop("render_code")
    meta["git_commit"] = "unknown (no commit)"
    meta_p.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"rendered by other render code: not recorded \(unknown\)"):
        run_benchmark(suite, out, BenchmarkOptions(**quick, render=False))
    with pytest.raises(ValueError, match="render_code: 'maybe' is not allowed; expected 'check' or 'any'"):
        BenchmarkOptions(render_code="maybe")


def test_a_suite_held_out_whole_is_scored_at_thresholds_another_benchmark_tuned(bench, tmp_path):
    """``thresholds_from`` (``--thresholds-from``): a suite with no tune scenario (datasets/suite-fa) scored at the
    thresholds the tiny suite tuned on its tune half: the same judge figures as in the tiny suite's own run, the
    source named; refused, before anything is rendered, where the thresholds do not apply."""
    from evaluation.detection.benchmark import BenchmarkOptions, run_benchmark
    from evaluation.detection.metrics import MetricOptions

    methods = ("baseline", "sztaki", "cmo_hmm")
    suite, out = _suite_on_rendered(bench, tmp_path, "held-out", ("tiny-converging-judge",),
                                    (("tiny-encounter-judge.toml", "judge", "true"),))
    opts = {"methods": methods, "chain": False, "plots": False, "render": False}
    res = run_benchmark(suite, out, BenchmarkOptions(**opts, thresholds_from=bench))
    theirs = json.loads((bench / "benchmark.json").read_text())   # the tiny suite's run (another test reruns it
    name = theirs["suite_name"]                                    # into the same folder under another name)
    assert res["summary"]["tuned_thresholds"] == {m: theirs["tuned_thresholds"][m] for m in methods}
    assert res["summary"]["tuned_thresholds_from"]["suite_name"] == name
    mine, ref = pd.read_csv(out / "table.csv"), pd.read_csv(bench / "table.csv")
    tuned = mine[mine["operating_point"] == "tuned"]
    assert len(tuned) == 3 and tuned["threshold"].str.endswith(f"(tuned on {name})").all()
    key = ["method", "role", "operating_point"]
    cols = ["visible_frames", "pd_all", "fp_all", "frames_all"]
    got = mine.set_index(key)[cols].sort_index()
    want = ref[ref["role"] == "judge"].set_index(key)[cols].sort_index()
    pd.testing.assert_frame_equal(got, want)            # the judge encounter at the same two points
    assert f"tuned on suite {name}'s tune scenarios" in (out / "table.md").read_text()

    # what does not fit is refused before anything is rendered
    suite2, out2 = _suite_on_rendered(bench, tmp_path / "b", "with-tune", (),
                                      (("tiny-encounter-tune.toml", "tune", "true"),))
    with pytest.raises(ValueError, match="it has tune scenarios"):
        run_benchmark(suite2, out2, BenchmarkOptions(**{**opts, "render": True}, thresholds_from=bench))
    assert not any((out2 / "datasets").iterdir())
    with pytest.raises(ValueError, match=r"has no tuned threshold for \['sense'\]"):
        run_benchmark(suite, out, BenchmarkOptions(**{**opts, "methods": ("baseline", "sense")},
                                                   thresholds_from=bench))
    with pytest.raises(ValueError, match="other metrics"):
        run_benchmark(suite, out, BenchmarkOptions(**opts, thresholds_from=bench,
                                                   metrics=MetricOptions(max_range_m=500.0)))
    with pytest.raises(ValueError, match="expected a benchmark.json"):
        run_benchmark(suite, out, BenchmarkOptions(**opts, thresholds_from=tmp_path / "nothing.json"))
