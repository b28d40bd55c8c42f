"""Execute every notebook of ``notebooks/`` in quick mode on the committed fixtures (issue 8).

Each notebook runs in a fresh kernel through ``notebooks/run.py`` (jupytext -> papermill -> HTML); a
cell that raises fails the test. Each notebook also writes ``summary.json`` with its key figures, and the
tests check a few of them against what the physics guarantees (so a notebook that runs but computes
nonsense fails too).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
FIXTURES = ROOT / "tests" / "fixtures"

pytestmark = pytest.mark.notebook


def _runner():
    spec = importlib.util.spec_from_file_location("vsaa_notebooks_run", NB_DIR / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


RUN = _runner()
NAMES = [p.stem for p in RUN.notebook_paths()]


def _tree(folder: Path) -> set:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")} if folder.is_dir() else set()


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """Run all notebooks once (quick, fixtures); returns (out_dir, {name: result})."""
    out = tmp_path_factory.mktemp("notebooks")
    before = _tree(FIXTURES)
    results = RUN.run_all(out, quick=True, dataset_dirs=[FIXTURES], log=lambda m: None)
    after = _tree(FIXTURES)
    return out, {r["name"]: r for r in results}, before, after


def _summary(out: Path, name: str) -> dict:
    return json.loads((out / name / "summary.json").read_text())


def test_all_six_notebooks_exist():
    prefixes = sorted(n[:2] for n in NAMES)
    assert prefixes == ["01", "02", "03", "04", "05", "06"], NAMES
    for p in RUN.notebook_paths():
        text = p.read_text()
        assert '# %% tags=["parameters"]' in text, p
        assert not (NB_DIR / f"{p.stem}.ipynb").exists(), "executed notebooks must not live beside the scripts"


@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes(executed, name):
    _, res, _, _ = executed
    r = res[name]
    assert r["ok"], f"{name} failed: {r['error']} (see {r['html']})"
    html = Path(r["html"]).read_text()
    assert "<img" in html or "image/png" in html, f"{name}: no figure in the HTML report"
    assert "Traceback" not in html


def test_notebooks_leave_the_fixtures_untouched(executed):
    _, _, before, after = executed
    assert after - before == set(), f"notebooks wrote into tests/fixtures: {sorted(after - before)[:5]}"


def test_direction_notebook_figures(executed):
    s = _summary(executed[0], "02-direction-angle")
    assert s["max_exact_error_deg"] < 1e-9          # thesis 1.1: numerical precision
    assert s["n_exact_not_estimable"] == 0
    assert s["degeneracy_not_estimable_within_threshold"] and s["degeneracy_estimable_outside_threshold"]
    assert 0.5 < s["pixel_size_loglog_slope"] < 1.5  # rounding error grows ~ with the pixel size
    if "groundtruth_max_exact_error_deg_wings_level" in s:  # rendered sweeps' ground truth obeys 1.1
        assert s["groundtruth_max_exact_error_deg_wings_level"] < 1e-4


def test_wingtip_notebook_figures(executed):
    s = _summary(executed[0], "03-wingtips-human-vs-automatic")
    assert s["n_frames"] >= 4
    # ground-truth tips through the estimator: exact (the c172p's tips are mirrored, vsaa.aircraft.C172P)
    assert s["alpha_err_gt_exact_max_deg"] < 1e-4
    if s["label_kinds"] == ["scripted"]:
        # scripted annotator: 0.3 px Gaussian per coordinate -> median radial error ~0.35 px
        assert 0.1 < s["labelled_tip_err_mid_median_px"] < 0.8
    assert s["time_avg_rms_longest_deg"] < s["time_avg_rms_per_frame_deg"]


def test_rotation_notebook_figures(executed):
    s = _summary(executed[0], "04-rotation-solvers")
    assert s["n_failed"] <= 0.05 * s["n_estimates"]
    assert s["exact_roll_mean_deg"]["five_point"] < 1e-6       # thesis 2.1: ~numerical precision
    assert s["exact_roll_mean_deg"]["homography"] < s["cpar_deg_px"]  # below a pixel
    assert s["five_point_over_homography_mults"] > 30           # "two orders of magnitude"


def test_tracking_notebook_figures(executed):
    s = _summary(executed[0], "05-tracking-and-risk")
    assert abs(s["one_run_final_range_err_pct"]) < 10
    assert s["hit_alert_fraction"] >= 0.75
    assert s["anees_inside_fraction"] > 0.6
    v = s["alpha_vel_err_first_5s_mps"]                         # alpha helps the velocity early on
    assert v["α at init + update"] < v["no α"]
    assert s["suite_nmac_runs"] >= 2                            # issue 14: NMAC encounters of the suite ...
    assert s["suite_true_alerts"] == s["suite_nmac_runs"]       # ... all alerted >= 12.5 s before CPA


def test_detection_notebook_figures(executed):
    s = _summary(executed[0], "06-detection")
    assert s["n_frames"] >= 4 and s["n_scr_finite"] == s["n_frames"]   # every visible frame has its SCR
    assert s["scr_min"] > 2.0          # the fixture's Cessna is seen against the sky: it stands out
    assert 0.0 <= s["pd_all"] <= 1.0 and s["method"] == "sense"


def test_a_broken_notebook_fails(tmp_path):
    bad = tmp_path / "99-broken.py"
    bad.write_text('# %% tags=["parameters"]\nquick = True\nout_dir = "x"\n\n# %%\nraise RuntimeError("boom")\n')
    r = RUN.execute_notebook(bad, tmp_path / "out", {"quick": True})
    assert not r["ok"] and "boom" in r["error"]
    assert Path(r["html"]).is_file()


def test_unknown_parameter_is_rejected(tmp_path):
    nb = tmp_path / "98-tiny.py"
    nb.write_text('# %% tags=["parameters"]\nquick = True\nout_dir = "x"\n\n# %%\nprint(quick)\n')
    with pytest.raises(ValueError, match="not declared"):
        RUN.execute_notebook(nb, tmp_path / "out", {"quikc": False})


def test_expert_labels_replace_the_scripted_annotator(tmp_path):
    """A person's label file in <dataset>/labels/ is used instead of the scripted annotator, no code change."""
    import pandas as pd

    from evaluation.direction.synth import write_synthetic_dataset
    from labeltool.store import FrameLabel, LabelStore, Tip
    from vsaa.camera import preset

    cases = [{"alpha_deg": a, "distance_m": 1000.0, "elevation_deg": 5.0, "azimuth_deg": 10.0} for a in (-80.0, 30.0, 60.0)]
    root = write_synthetic_dataset(tmp_path / "sweep-expert", preset("hd1080_50"), cases, name="sweep-expert")
    meta = json.loads((root / "metadata.json").read_text())
    meta["kind"] = "sweep"  # the synthetic writer calls it "intruder"; notebook 03 looks for sweeps
    (root / "metadata.json").write_text(json.dumps(meta))
    gt = pd.read_csv(root / "groundtruth.csv")
    store = LabelStore(root, "alice")
    for r in gt.itertuples():
        store.put(FrameLabel(frame=int(r.frame), left=Tip(u=r.left_u + 0.2, v=r.left_v),
                             right=Tip(u=r.right_u, v=r.right_v - 0.2), done=True))
    store.close()
    res = RUN.execute_notebook(NB_DIR / "03-wingtips-human-vs-automatic.py", tmp_path / "out",
                               {"quick": True, "dataset_dirs": [str(root)]})
    assert res["ok"], res["error"]
    s = _summary(tmp_path / "out", "03-wingtips-human-vs-automatic")
    assert s["label_kinds"] == ["expert"] and not s["synthetic_frames"]
    assert abs(s["labelled_tip_err_mid_median_px"] - 0.2) < 1e-3   # exactly alice's offsets
    assert not (root / "labels" / "scripted-expert.csv").exists()


def test_wingtip_notebook_says_where_its_labels_come_from_first():
    text = (NB_DIR / "03-wingtips-human-vs-automatic.py").read_text()
    first_md = text.split("# %% [markdown]\n", 1)[1].splitlines()[0]
    assert "scripted annotator" in first_md and "human expert" in first_md and "click noise" in first_md
