"""Thesis 1.3 on the renderer's committed fixture (tests/fixtures/tiny-sweep: Cycles frames, 1 km)."""

import numpy as np
import pandas as pd
import pytest

from evaluation.direction.cli import direction_table, wingtips_table
from evaluation.direction.io import match_unordered

FIX = "tests/fixtures/tiny-sweep"


@pytest.fixture(scope="module")
def ds(root):
    from vsaa.dataset import Dataset

    path = root / FIX
    if not (path / "metadata.json").is_file() or not any((path / "frames").glob("*.png")):
        pytest.skip("tiny-sweep fixture not rendered in this checkout")
    return Dataset.open(path)


@pytest.fixture(scope="module")
def auto(ds):
    return wingtips_table(ds, progress=False)


def test_groundtruth_alpha_on_fixture(ds):
    d = direction_table(ds)
    assert d.estimable.all()
    # groundtruth.csv stores full float64 precision (%.17g) and the c172p's tips are mirrored (tip line on
    # the body y axis, vsaa.aircraft.C172P), so ground-truth alpha from the tips is exact (thesis 1.1).
    assert np.max(np.abs(d.error_deg)) < 1e-9


def test_automatic_tips_on_rendered_frames(ds, auto):
    gt = ds.groundtruth.set_index("frame").loc[auto.frame]
    assert auto.ok.all()
    ea, eb = match_unordered(auto[["left_u", "left_v"]].to_numpy(float), auto[["right_u", "right_v"]].to_numpy(float),
                             gt[["left_u", "left_v"]].to_numpy(float), gt[["right_u", "right_v"]].to_numpy(float))
    a = np.abs(gt.alpha_true_deg.to_numpy())
    mid = a <= 30 + 1e-6
    tail = a >= 75 - 1e-6
    err_mid = np.concatenate([ea[mid], eb[mid]])
    assert np.median(err_mid) < 1.5
    if tail.any():  # the thesis' +-80 deg limit: the tail is taken for a wing
        assert np.max(np.concatenate([ea[tail], eb[tail]])) > np.max(err_mid)


def test_direction_from_automatic_tips(ds, auto, tmp_path):
    from evaluation.direction.io import read_tips

    p = tmp_path / "w.csv"
    auto.to_csv(p, index=False)
    d = direction_table(ds, read_tips(p, ds))
    assert d.estimable.all()
    assert set(d.columns) >= {"frame", "alpha_deg", "estimable", "reason", "alpha_true_deg", "error_deg"}
    assert pd.api.types.is_float_dtype(d.error_deg)


def test_encounter_fixture_derotation_and_wind(root):
    """Encounter fixture (own aircraft banking, intruder with attitude jitter): with the intruder's roll and
    pitch removed the estimate is exact after derotation; with them, the "wind" error of thesis 1.3 appears."""
    from evaluation.direction.alpha import estimate_alpha, level_from_cam_rotation
    from vsaa.conventions import RigidTransform, world_from_body_rotation
    from vsaa.dataset import Dataset
    from vsaa.groundtruth import intruder_geometry

    path = root / "tests/fixtures/encounter"
    if not (path / "metadata.json").is_file():
        pytest.skip("encounter fixture not in this checkout")
    ds = Dataset.open(path)
    gt = ds.groundtruth
    errs_level, errs_jitter = [], []
    for _, r in gt.iterrows():
        cw = ds.cam_from_world(int(r.frame))
        R_lc = level_from_cam_rotation(cw.R.T)
        wb = RigidTransform(world_from_body_rotation(0.0, 0.0, np.radians(r.intr_yaw_deg)),
                            [r.intr_n_m, r.intr_e_m, r.intr_d_m])
        g = intruder_geometry(cw, wb, ds.camera)
        res = estimate_alpha([g["left_u"], g["left_v"]], [g["right_u"], g["right_v"]],
                             [g["centroid_u"], g["centroid_v"]], ds.K, R_level_from_cam=R_lc)
        errs_level.append(res.alpha_deg[0] - g["alpha_true_deg"])
        res = estimate_alpha([r.left_u, r.left_v], [r.right_u, r.right_v], [r.centroid_u, r.centroid_v], ds.K,
                             R_level_from_cam=R_lc)
        errs_jitter.append(res.alpha_deg[0] - r.alpha_true_deg)
    assert np.max(np.abs(errs_level)) < 1e-9
    if np.max(np.abs(gt.intr_roll_deg)) > 0.1:
        assert np.max(np.abs(errs_jitter)) > 0.1
