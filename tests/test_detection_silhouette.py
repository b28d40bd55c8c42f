"""The wing's cross-section, nose-on against tail-on (evaluation/detection/silhouette.py): why the chain reads
~0.6 of the span on the suite's overtakings."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evaluation.detection.silhouette import compare, wing_cross_section

ROOT = Path(__file__).resolve().parents[1]


def test_cross_section_measures_a_bars_thickness_and_contrast():
    rng = np.random.default_rng(3)
    img = 180.0 + rng.normal(0.0, 1.0, (60, 120))
    img[29:33, 20:100] -= 40.0           # a wing 4 px thick, 40 grey darker than the sky
    t = wing_cross_section(img, (20.0, 30.5), (99.0, 30.5))
    assert (t.thickness_px == 4).all() and (t.contrast_grey < -35).all(), t
    assert (t.noise_grey > 0.5).all() and (t.noise_grey < 1.5).all()
    faint = 180.0 + rng.normal(0.0, 1.0, (60, 120))
    faint[30, 20:100] -= 2.0             # at two noise units: below the 3-sigma rule
    assert (wing_cross_section(faint, (20.0, 30.0), (99.0, 30.0)).thickness_px <= 1).all()
    for bad, word in [(((np.nan, 0), (5, 5), {}), "left_uv"),
                      (((1, 1), (1.5, 1), {}), "2 px apart"),
                      (((20, 30), (99, 30), {"fractions": (1.0,)}), "fractions"),
                      (((20, 30), (99, 30), {"half_width_px": 2}), "half_width_px")]:
        with pytest.raises(ValueError, match=word):
            wing_cross_section(img, bad[0], bad[1], **bad[2])
    with pytest.raises(ValueError, match="image"):
        wing_cross_section(np.zeros((2, 3, 4, 5)), (0, 0), (5, 5))


@pytest.mark.render
def test_the_wing_seen_from_behind_is_a_faint_edge(tmp_path):
    """The two study scenarios, rendered at half size and 16 spp (~4 s a frame): from ahead and below the wing
    shows its shaded underside, 0.35 m thick at ~-100 grey; from behind only its trailing edge, a few times fainter
    and thinner (about 1/8 of the nose-on signal at full size, `make detect-silhouette`)."""
    pytest.importorskip("bpy")
    from assets.fgdata import flightgear_root

    try:
        flightgear_root()
    except FileNotFoundError as exc:
        pytest.skip(f"FlightGear data missing ({exc}); run `make assets`")
    dirs = {}
    for view in ("nose", "tail"):
        dirs[view] = tmp_path / view
        subprocess.run([sys.executable, "-m", "vsaa.cli", "render", str(ROOT / "datasets" / f"wing-silhouette-{view}.toml"),
                        "--out", str(dirs[view]), "--resolution-scale", "0.5", "--samples", "16", "--no-progress", "-q"],
                       check=True, cwd=ROOT)
    tab = compare(dirs)
    by = tab.groupby("view").agg(t=("thickness_m", "median"), c=("contrast_grey", "median"))
    assert (abs(tab.range_m - 400) < 2).all() and (tab.span_px > 90).all()
    assert by.loc["nose", "c"] < -60 and by.loc["tail", "c"] > -25, by
    signal = by.t * by.c.abs()
    assert signal["nose"] > 5 * signal["tail"], by
    assert (tab.thickness_px[tab.view == "nose"] >= 2).all()
