"""The rotation study and its CLI (``vsaa rotation-study --quick``)."""

import numpy as np
import pandas as pd
import pytest

from evaluation.rotation.report import BOOKLET_TABLE1, claims
from evaluation.rotation.study import StudyOptions, quick_options, run_grid, summarise
from vsaa.cli import build_parser, main

SUMMARY_COLUMNS = ["path", "condition", "step", "cpar_deg_px", "solver", "axis", "mean_deg", "median_deg",
                   "std_deg"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rotq")
    assert main(["rotation-study", "--quick", "--out", str(out), "-q"]) == 0
    return out


def test_quick_cli_writes_the_three_files(quick_run):
    pairs = pd.read_csv(quick_run / "pairs.csv")
    summary = pd.read_csv(quick_run / "summary.csv")
    assert list(summary.columns[:9]) == SUMMARY_COLUMNS
    assert set(pairs["path"]) == {"sinusoidal", "zigzag"}
    assert set(pairs["condition"]) == {"exact", "subpixel", "rounded", "rounded_noisy"}
    assert set(summary["axis"]) == {"roll", "pitch", "yaw"}
    assert pairs["ok"].all()
    # Every solver saw the same correspondences: one row per solver per pair, same point count.
    g = pairs.groupby(["path", "condition", "step", "cpar_deg_px", "frame1"])
    assert (g["solver"].nunique() == pairs["solver"].nunique()).all()
    assert (g["n_points"].nunique() == 1).all()
    text = (quick_run / "table1.md").read_text()
    for cond_label in ("absolute precision", "subpixel", "pixelized"):
        assert cond_label in text
    assert f"{BOOKLET_TABLE1['exact']['five_point']:.2g}" in text
    for claim in ("2.1a", "2.1b", "2.1c", "2.1d", "2.2", "2.3a", "2.3b", "2.4a", "2.4b", "2.4c", "2.4d", "2.4e"):
        assert f"| {claim} " in text
    assert "altitude_m" in text and "euler_frame" in text  # the sensitivity run
    sens = pd.read_csv(quick_run / "sensitivity.csv")
    assert {"altitude_m", "speed_mps", "amplitude_m", "euler_frame", "euler_mode"} <= set(sens["parameter"])


def test_quick_numbers_are_physical(quick_run):
    s = pd.read_csv(quick_run / "summary.csv")
    cpar = s["cpar_deg_px"].iloc[0]
    ex = s[(s["condition"] == "exact") & (s["step"] == 1)]
    by = ex.groupby("solver")["mean_deg"].max()
    assert by["five_point"] < 1e-8
    assert by["eight_point"] < 0.01 * cpar and by["mlesac"] < 0.01 * cpar
    assert by["homography"] < cpar
    # Homography error under exact data grows with the step (translation is not modelled).
    h = s[(s["condition"] == "exact") & (s["solver"] == "homography") & (s["axis"] == "pitch")]
    m = h.groupby("step")["mean_deg"].mean()
    assert m.loc[20] > m.loc[5] > m.loc[1]
    # Rounding costs accuracy for the epipolar solvers.
    rd = s[(s["condition"] == "rounded") & (s["step"] == 1)].groupby("solver")["mean_deg"].mean()
    assert rd["eight_point"] > 100 * by["eight_point"]


def test_claims_decide_on_figures():
    rows = []
    for cond in ("exact", "subpixel", "rounded", "rounded_noisy"):
        for solver, err in (("five_point", 1e-12), ("eight_point", 1e-4), ("homography", 0.05), ("mlesac", 1e-4)):
            if cond != "exact":
                err = {"five_point": 0.09, "eight_point": 0.2, "homography": 0.12, "mlesac": 0.2}[solver]
                if cond == "subpixel" and solver != "five_point":
                    err /= 4
            for step in (1, 5):
                for ax in ("roll", "pitch", "yaw"):
                    rows.append({"path": "sinusoidal", "condition": cond, "step": step, "cpar_deg_px": 0.0931,
                                     "solver": solver, "axis": ax, "mean_deg": err * step, "median_deg": err, "std_deg": 0.0})
    c = claims(pd.DataFrame(rows), 250)
    assert [ok for _, ok, _ in c] == [True] * 12, c
    rows = [dict(r, mean_deg=r["mean_deg"] * (1e12 if r["solver"] == "five_point" and r["condition"] == "exact"
                                             else 1)) for r in rows]
    c = {text[:4]: ok for text, ok, _ in claims(pd.DataFrame(rows), 250)}
    assert c["2.1a"] is False and c["2.1b"] is False and c["2.1c"] is True  # five point no longer best


def test_options_validation_and_cli_errors(tmp_path, capsys):
    with pytest.raises(ValueError, match="conditions"):
        StudyOptions(conditions=("blurred",))
    with pytest.raises(ValueError, match="euler_frame"):
        StudyOptions(euler_frame="wing")
    with pytest.raises(ValueError, match="steps"):
        StudyOptions(steps=(0,))
    assert main(["rotation-study", "--quick", "--out", str(tmp_path), "--solvers", "nine_point"]) == 2
    assert "nine_point" in capsys.readouterr().err
    args = build_parser().parse_args(["rotation-study", "--out", "x", "--seed", "3", "--workers", "2"])
    assert args.seed == 3 and args.workers == 2


def test_workers_give_the_same_rows():
    o = quick_options(paths=("sinusoidal", "zigzag"), conditions=("rounded_noisy",), steps=(2,),
                      solvers=("eight_point", "homography"))
    a = run_grid(o, workers=1)
    b = run_grid(o, workers=2)
    cols = ["roll_err_deg", "pitch_err_deg", "yaw_err_deg"]
    assert np.array_equal(a[cols].to_numpy(), b[cols].to_numpy())
    s = summarise(a)
    assert len(s) == 2 * 2 * 3  # paths x solvers x axes
