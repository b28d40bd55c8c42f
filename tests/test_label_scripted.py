"""The scripted annotator of notebook 03: it drives the real labelling tool and obeys its noise model."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


SA = importlib.import_module("labeltool.scripted")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from evaluation.direction.synth import write_synthetic_dataset
    from vsaa.camera import preset

    cam = preset("hd1080_50", 0.5)
    cases = [{"alpha_deg": a, "distance_m": 500.0, "elevation_deg": 5.0, "azimuth_deg": az}
             for a in (-60.0, -20.0, 20.0, 60.0) for az in (-10.0, 10.0)]
    root = write_synthetic_dataset(tmp_path_factory.mktemp("ann") / "sweep", cam, cases, name="sweep")
    gt = pd.read_csv(root / "groundtruth.csv")
    # one tip out of the image on the last frame
    gt.loc[gt.index[-1], "right_visible"] = False
    gt.to_csv(root / "groundtruth.csv", index=False)
    return root


def _errors(root, name):
    lab = pd.read_csv(root / "labels" / f"{name}.csv").set_index("frame")
    gt = pd.read_csv(root / "groundtruth.csv").set_index("frame").loc[lab.index]
    a, b = lab[["left_u", "left_v"]].to_numpy(float), lab[["right_u", "right_v"]].to_numpy(float)
    L, R = gt[["left_u", "left_v"]].to_numpy(float), gt[["right_u", "right_v"]].to_numpy(float)
    same = np.hypot(*(a - L).T) + np.hypot(*(b - R).T)
    swap = np.hypot(*(a - R).T) + np.hypot(*(b - L).T)
    return lab, np.fmin(same, swap), swap < same


def test_exact_clicks_land_on_the_tools_click_grid(dataset):
    path = SA.annotate(dataset, "scripted-exact", sigma_px=0.0, swap_probability=0.0, seed=1)
    assert path == dataset / "labels" / "scripted-exact.csv"
    lab, err, swapped = _errors(dataset, "scripted-exact")
    both = (lab["left_state"] == "visible") & (lab["right_state"] == "visible")
    # no noise: only the click quantisation of the crop (1 / magnification <= 1/2 px per axis)
    assert np.all(err[both.to_numpy()] <= 2 * np.hypot(0.25, 0.25) + 1e-9)
    assert not swapped[both.to_numpy()].any()
    assert (lab["done"] == 1).all()
    last = lab.iloc[-1]
    assert last["right_state"] == "out_of_frame" and np.isnan(last["right_u"]) and last["right_visible"] == 0


def test_click_noise_and_swaps_follow_the_stated_model(dataset):
    SA.annotate(dataset, "scripted-noisy", sigma_px=1.0, swap_probability=1.0, seed=2)
    lab, err, swapped = _errors(dataset, "scripted-noisy")
    both = ((lab["left_state"] == "visible") & (lab["right_state"] == "visible")).to_numpy()
    assert both.sum() == len(lab) - 1
    assert swapped[both].all()                    # swap probability 1
    per_tip = err[both] / 2
    assert 0.4 < np.median(per_tip) < 3.0          # ~ sigma sqrt(2 ln 2) = 1.18 px for sigma 1


def test_resumes_and_refuses_names_that_look_human(dataset):
    before = (dataset / "labels" / "scripted-exact.csv").read_text()
    SA.annotate(dataset, "scripted-exact", sigma_px=5.0, seed=3)     # all frames done: nothing relabelled
    assert (dataset / "labels" / "scripted-exact.csv").read_text() == before
    with pytest.raises(ValueError, match="must start with"):
        SA.annotate(dataset, "alice")
    with pytest.raises(ValueError, match="sigma_px"):
        SA.annotate(dataset, "scripted-x", sigma_px=-1.0)


def test_labels_for_prefers_a_human_expert(dataset, tmp_path):
    from labeltool.store import FrameLabel, LabelStore, Tip

    p, kind = SA.labels_for(dataset, tmp_path)
    assert kind == "scripted" and p.parent.parent == dataset    # an existing scripted file is reused
    store = LabelStore(dataset, "bob")
    store.put(FrameLabel(frame=0, left=Tip(u=10.0, v=10.0), right=Tip(u=20.0, v=10.0), done=True))
    store.close()
    p, kind = SA.labels_for(dataset, tmp_path)
    assert (p.name, kind) == ("bob.csv", "expert")
    meta = json.loads((dataset / "metadata.json").read_text())
    assert meta["camera"]["width_px"] == 960
