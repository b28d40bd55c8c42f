import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vsaa.camera import preset
from vsaa.features import PrismOptions, prism_points, project_along
from vsaa.paths import OwnPathOptions, own_trajectory
from vsaa.scenario import ScenarioError, load_scenario, parse_scenario, plan_frames

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


@pytest.mark.parametrize("path", sorted(DATASETS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_validate_and_plan(path):
    sc = load_scenario(path)
    if sc.frames.count > 1000:
        sc = sc.with_overrides(frames={"count": 50})
    plan = plan_frames(sc)
    assert plan.n_frames == len(plan.groundtruth) == len(plan.cam_from_world)
    assert np.isfinite(plan.groundtruth["own_n_m"]).all()


def test_resolved_scenario_round_trips():
    sc = load_scenario(DATASETS / "tiny-encounter.toml")
    again = parse_scenario(sc.resolved())
    assert again == sc
    assert sc.resolved()["render"]["denoise"] == "fast"  # defaults filled in


@pytest.mark.parametrize("data, needle", [
    ({"kind": "encounter", "own": {"sped_mps": 3}}, "own.sped_mps: unknown key"),
    ({"kind": "encounter", "own": {"speed_mps": -5}}, "own.speed_mps: -5 is not allowed"),
    ({"kind": "sweep", "sweep": {"elevation_deg": [95.0]}}, "sweep.elevation_deg: 95.0 is out of range"),
    ({"kind": "encounter", "intruder": {"geometry": {"elevation_deg": 91}}}, "intruder.geometry.elevation_deg"),
    ({"kind": "encounter", "camera": {"preset": "gopro"}}, "camera.preset: 'gopro' is not allowed"),
    ({"kind": "party"}, "kind: 'party' is not allowed"),
    ({"kind": "encounter", "frames": {"count": 100000, "step": 1}}, "beyond own.duration_s"),
])
def test_bad_scenarios_name_the_problem(data, needle):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data)
    msg = str(exc.value)
    assert needle in msg
    assert "\n" not in msg


def test_cli_scenario_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "encounter"\n[own]\nspeed_mps = -1\n')
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", "scenario", str(bad)], capture_output=True, text=True, check=False)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "own.speed_mps" in r.stderr
    ok = subprocess.run([sys.executable, "-m", "vsaa.cli", "scenario", str(DATASETS / "tiny-sweep.toml")],
                        capture_output=True, text=True, check=False)
    assert ok.returncode == 0 and "[postprocess]" in ok.stdout


def test_sweep_ground_truth_hits_the_grid():
    plan = plan_frames(load_scenario(DATASETS / "tiny-sweep.toml"))
    gt = plan.groundtruth
    assert np.allclose(gt.alpha_true_deg, gt.sweep_alpha_deg, atol=1e-9)
    assert np.allclose(gt.elevation_deg, 5.0, atol=1e-9) and np.allclose(gt.azimuth_deg, 10.0, atol=1e-9)
    assert np.allclose(gt.depth_m, 1000.0)


def test_calibration_targets_project_inside():
    plan = plan_frames(load_scenario(DATASETS / "tiny-calibration.toml"))
    px = plan.targets_px
    cam = plan.camera
    assert len(px) == 40 and px.u.between(0, cam.width_px - 1).all() and px.v.between(0, cam.height_px - 1).all()
    r_px = plan.targets.radius_m * cam.fx_px / 1.0
    assert (plan.targets.radius_m > 0).all() and np.isfinite(r_px).all()


def test_prism_and_projection():
    pts = prism_points(PrismOptions())
    assert pts.shape == (350, 3)
    assert pts[:, 0].min() >= 0 and pts[:, 0].max() <= 3000
    assert (-pts[:, 2]).min() >= -3 and (-pts[:, 2]).max() <= 23
    own = own_trajectory(OwnPathOptions(kind="sinusoidal", duration_s=2))
    sc = project_along(pts, own, preset("wvga_70"), frames=[0, 100, 200])
    assert sc.uv.shape == (3, 350, 2) and sc.visible.any(axis=1).all()
    assert not np.isnan(sc.uv[sc.visible]).any()
    with pytest.raises(ValueError, match="n_points"):
        PrismOptions(n_points=0)


def test_calibration_discs_do_not_overlap():
    plan = plan_frames(load_scenario(DATASETS / "calibration.toml"))
    px = plan.targets_px[plan.targets_px.frame == 0]
    P = plan.cam_from_world[0].apply(plan.targets[["n_m", "e_m", "d_m"]].to_numpy())
    r = plan.targets.radius_m.to_numpy() * plan.camera.fx_px / P[:, 2]
    uv = px[["u", "v"]].to_numpy()
    d = np.hypot(*(uv[:, None, :] - uv[None, :, :]).transpose(2, 0, 1))
    gap = d - (r[:, None] + r[None, :])
    np.fill_diagonal(gap, np.inf)
    assert gap.min() > 1.5
