"""The real-background label (vsaa.background) and the merging of duplicate declarations (metrics)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evaluation.detection.metrics import (
    MetricOptions,
    classify_candidates,
    match_frames,
    merge_duplicates,
    pd_table,
)
from vsaa.background import (
    BackgroundOptions,
    FarSurface,
    TerrainSurface,
    background_label,
    flightgear_surface,
)
from vsaa.conventions import RigidTransform

ROOT = Path(__file__).resolve().parent.parent
SUITE = ROOT / "reports" / "suite-fg" / "datasets"

F_PX, W, H = 500.0, 400, 300
K = np.array([[F_PX, 0, (W - 1) / 2], [0, F_PX, (H - 1) / 2], [0, 0, 1.0]])
CAM_ALT_M = 200.0
# camera looking north, level: x right = east, y down = down, z forward = north
CFW = RigidTransform(np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]), np.zeros(3))
CFW = RigidTransform(CFW.R, -CFW.R @ np.array([0.0, 0.0, -CAM_ALT_M]))
RIDGE_N_M, RIDGE_TOP_M, RIDGE_HALF_M = 5000.0, 600.0, 300.0


def _ridge_surface(far=None):
    """A ridge running east-west 5 km north of the camera, 600 m high, flat ground at 0 elsewhere."""
    n = np.arange(-1000.0, 12000.0 + 1, 10.0)
    e = np.arange(-4000.0, 4000.0 + 1, 10.0)
    h = RIDGE_TOP_M * np.clip(1 - np.abs(n - RIDGE_N_M) / RIDGE_HALF_M, 0, 1)
    down = -np.repeat(h[:, None], len(e), 1)
    return TerrainSurface(n[0], e[0], 10.0, 10.0, down.astype(np.float32), np.zeros(down.shape, bool),
                          far or FarSurface("none"), "ridge")


def _row_at_elevation(elev_deg):
    return (H - 1) / 2 - F_PX * math.tan(math.radians(elev_deg))


def _mask(v_centre, u_centre=(W - 1) / 2, half_w=3, half_h=1):
    m = np.zeros((H, W), bool)
    v0, u0 = round(v_centre), round(u_centre)
    m[v0 - half_h:v0 + half_h + 1, u0 - half_w:u0 + half_w + 1] = True
    return m


CREST_ELEV_DEG = math.degrees(math.atan((RIDGE_TOP_M - CAM_ALT_M) / RIDGE_N_M))   # 4.57 deg


def test_ridge_behind_the_intruder_is_terrain_open_sky_above_it_is_sky():
    s = _ridge_surface()
    o = BackgroundOptions(ring_px=2)
    low = background_label(_mask(_row_at_elevation(2.0)), K, CFW, 1500.0, s, o)
    assert low.ok and low.label == "terrain" and low.sky_fraction == 0.0
    # the ray at 2 deg meets the ridge's near flank at horizontal distance x: 200 + x tan(2) = 2 x - 9400
    x_hit = 9600.0 / (2.0 - math.tan(math.radians(2.0)))
    assert low.terrain_m == pytest.approx(x_hit / math.cos(math.radians(2.0)), rel=0.01)
    high = background_label(_mask(_row_at_elevation(8.0)), K, CFW, 1500.0, s, o)
    assert high.ok and high.label == "sky" and high.sky_fraction == 1.0 and np.isnan(high.terrain_m)
    assert high.ring_sky_fraction == 1.0


def test_silhouette_on_the_crest_line_is_skyline_and_the_ring_sees_a_ridge_just_below():
    s = _ridge_surface()
    on = background_label(_mask(_row_at_elevation(CREST_ELEV_DEG), half_h=2), K, CFW, 1500.0, s)
    assert on.label == "skyline" and 0 < on.sky_fraction < 1
    # the silhouette's bottom row 1-2 px above the crest: open sky behind it, the 2 px ring reaches the ridge
    b = int(np.floor(_row_at_elevation(CREST_ELEV_DEG))) - 1
    above = np.zeros((H, W), bool)
    above[b - 2:b + 1, W // 2 - 3:W // 2 + 4] = True
    with_ring = background_label(above, K, CFW, 1500.0, s, BackgroundOptions(ring_px=2))
    without = background_label(above, K, CFW, 1500.0, s, BackgroundOptions(ring_px=0))
    assert without.label == "sky"
    assert with_ring.label == "skyline" and with_ring.sky_fraction == 1.0 and with_ring.ring_sky_fraction < 1.0


def test_lines_of_sight_start_past_the_intruder():
    s = _ridge_surface()
    m = _mask(_row_at_elevation(2.0))
    # an intruder beyond the ridge (it would be hidden; the rule is what lies behind it): open sky past it,
    # while its ring, cast from the camera, meets the ridge in front of it (what the image shows there)
    far = background_label(m, K, CFW, 6000.0, s)
    assert far.sky_fraction == 1.0 and far.ring_sky_fraction == 0.0 and far.label == "skyline"
    assert background_label(m, K, CFW, 6000.0, s, BackgroundOptions(ring_px=0)).label == "sky"
    # the visibility range cuts the ridge off
    assert background_label(m, K, CFW, 1500.0, s, BackgroundOptions(max_range_m=3000.0)).label == "sky"


def test_far_surfaces_sea_and_plane_analytic():
    # the flat ground plane beyond a tiny grid: pitched down 10 deg from 200 m -> 200 / sin(10 deg)
    flat = TerrainSurface(-1.0, -1.0, 2.0, 2.0, np.zeros((2, 2), np.float32), np.zeros((2, 2), bool),
                          FarSurface("plane", 0.0, 10000.0), "flat")
    d = np.array([[math.cos(math.radians(10)), 0.0, math.sin(math.radians(10))]])
    dist, water = flat.cast([0, 0, -200.0], d, 0.0, 60000.0)
    assert dist[0] == pytest.approx(200 / math.sin(math.radians(10)), rel=1e-9) and not water[0]
    # the curved sea from 200 m: a ray 0.3 deg down passes over it (the horizon's dip is 0.45 deg), one
    # 1 deg down meets it where -200 + s sin(1) = (s cos(1))^2 / 2R (nearer than on a flat sea, 11.46 km)
    sea = FarSurface("sea", 0.0, 60000.0, True)
    o = np.array([[0.0, 0.0, -200.0]])

    def ray(deg):
        return np.array([[math.cos(math.radians(deg)), 0.0, math.sin(math.radians(deg))]])

    a, b, c = math.cos(math.radians(1)) ** 2 / (2 * 6_371_000.0), -math.sin(math.radians(1)), 200.0
    expect = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    s1 = sea.first_hit(o, ray(1.0), np.zeros(1), np.full(1, 6e4))
    assert s1[0] == pytest.approx(expect, rel=1e-9) and expect > 200 / math.sin(math.radians(1))
    assert np.isnan(sea.first_hit(o, ray(0.3), np.zeros(1), np.full(1, 6e4))[0])
    assert np.isnan(sea.first_hit(o, ray(-1.0), np.zeros(1), np.full(1, 6e4))[0])     # rising
    assert np.isnan(sea.first_hit(o, ray(1.0), np.zeros(1), np.full(1, 1e4))[0])      # beyond the range


def test_rasterised_mesh_heights_are_exact_and_holes_are_sea():
    from assets.fgterrain import TerrainMesh, TerrainPart
    from vsaa.geodesy import LocalTangentPlane

    # a tilted square (down = -0.1 n - 0.05 e) of land and a water triangle beside it, a hole between
    v = np.array([[0, 0, 0], [1000, 0, -100], [1000, 1000, -150], [0, 1000, -50.0]])
    land = TerrainPart("Grass", v, np.array([[0, 1, 2], [0, 2, 3]]), np.zeros((2, 3, 2)), Path("g.png"), (1, 1))
    wv = np.array([[0, 1500, 0], [1000, 1500, 0], [0, 2500, 0.0]])
    sea = TerrainPart("Ocean", wv, np.array([[0, 1, 2]]), np.zeros((1, 3, 2)), Path("w.png"), (1, 1))
    mesh = TerrainMesh([land, sea], LocalTangentPlane(21.3, -157.9, 0.0), [], [])
    s = flightgear_surface(mesh, h0_m=5.0, spacing_m=50.0)
    n, e = np.meshgrid(np.arange(0, 1001, 50.0), np.arange(0, 1001, 50.0), indexing="ij")
    i, j = ((n - s.n0_m) / 50).astype(int), ((e - s.e0_m) / 50).astype(int)
    np.testing.assert_allclose(s.down_m[i, j], -0.1 * n - 0.05 * e, atol=1e-3)
    assert not s.water[i, j].any() and s.water[int((100 - s.n0_m) / 50), int((1600 - s.e0_m) / 50)]
    hole = s.down_m[int((900 - s.n0_m) / 50), int((1200 - s.e0_m) / 50)]   # between the two: the sea disc
    assert hole == pytest.approx(5.0 + 0.5 + 1500.0 ** 2 / (2 * 6_371_000.0), abs=1e-3)   # curved: 0.18 m


def test_label_options_and_degenerate_inputs():
    s = _ridge_surface()
    assert not background_label(np.zeros((H, W), bool), K, CFW, 1000.0, s).ok
    r = background_label(_mask(100), K, CFW, float("nan"), s)
    assert not r.ok and "range_m" in r.reason
    with pytest.raises(ValueError, match="ring_px"):
        BackgroundOptions(ring_px=-1)
    with pytest.raises(ValueError, match="max_range_m"):
        BackgroundOptions(max_range_m=0.0)
    with pytest.raises(ValueError, match="down_m"):
        TerrainSurface(0, 0, 1, 1, np.full((2, 2), np.nan, np.float32), np.zeros((2, 2), bool), FarSurface())


# -- the real datasets (rendered suite; git-ignored, so skipped where it is absent) ---------------------
def _suite(name):
    p = SUITE / name
    if not (p / "metadata.json").is_file():
        pytest.skip(f"{p} not rendered here")
    from vsaa.dataset import Dataset
    return Dataset.open(p)


def _labels(ds, frames):
    from vsaa.background import surface_for_dataset
    surf = surface_for_dataset(ds)
    gt = ds.groundtruth.set_index("frame")
    return [background_label(ds.read_mask(f) > 0, ds.K, ds.cam_from_world(f), float(gt.loc[f, "range_m"]), surf)
            for f in frames]


def test_suite_nearmiss_headon_ridge_frames_are_terrain_though_above_the_geometric_horizon():
    from vsaa.export.aot import horizon_label
    ds = _suite("nearmiss-headon-straight-wvga")
    frames = [22, 40, 60, 80, 100]
    for f, r in zip(frames, _labels(ds, frames)):
        assert horizon_label(ds.read_mask(f) > 0, ds.K, ds.cam_from_world(f)) == 1   # AOT: above the horizon
        assert r.label == "terrain" and 5000 < r.terrain_m < 20000, (f, r)          # the Ko'olau behind it


@pytest.mark.parametrize("name, frames", [("crossing-above-sinusoid-wvga", [13, 33, 53]),
                                          ("overtaking-above-straight-wvga", [13, 64, 114])])
def test_suite_judge_sea_backed_encounters_are_sky(name, frames):
    ds = _suite(name)
    for f, r in zip(frames, _labels(ds, frames)):
        assert r.label == "sky", (name, f, r)


# -- merging duplicate declarations ---------------------------------------------------------------------
def _cands(rows):
    return pd.DataFrame(rows, columns=["frame", "u", "v", "size_px", "score", "span_px"]).assign(
        candidate_id=0, above_horizon=1, detected=1)


def test_merge_keeps_the_best_candidate_of_one_blob():
    d = _cands([(0, 220, 178, 4, 177.0, 21.0),     # a near aircraft: fuselage ...
                (0, 211, 178, 1, 154.0, 8.0),      # ... and the two wing halves, declared separately
                (0, 227, 176, 2, 121.0, 4.0),
                (0, 300, 178, 1, 150.0, np.nan),   # another object 80 px away stays
                (1, 374, 223, 1, 63.0, 3.2),       # a small sky blob inside a large inter-frame box
                (1, 376, 219, 33, 8.3, np.nan),
                (1, 200, 100, 1, 9.0, np.nan)])
    keep = merge_duplicates(d)
    assert keep.tolist() == [True, False, False, True, True, False, True]
    # only among the selected ones: an unselected better candidate does not remove a selected one
    sel = np.array([False, True, True, True, True, True, True])
    # (the two wing halves, 16 px apart, are farther apart than their own 8 px / 4 px blobs)
    assert merge_duplicates(d, sel).tolist() == [False, True, True, True, True, False, True]
    # threshold-consistent: merging all then thresholding = thresholding then merging
    for t in (0.0, 9.0, 100.0, 160.0):
        above = d["score"].to_numpy() >= t
        assert (merge_duplicates(d, above) == (merge_duplicates(d) & above)).all()
    with pytest.raises(ValueError, match="selected"):
        merge_duplicates(d, np.ones(3, bool))


def test_match_frames_counts_one_declaration_per_aircraft():
    truth = pd.DataFrame({"frame": [0], "t_s": [0.0], "has_intruder": True, "visible": True, "left": 209.5,
                          "top": 175.5, "width": 21.0, "height": 5.0, "range_m": 350.0, "span_px": 21.0,
                          "extent_px": 21.0, "is_above_horizon": 1, "background": "sky",
                          "real_background": "sky", "tcpa_s": 5.0})
    # the truth box is 21 x 5 px; a 1 px candidate 8 px under its centre misses the box (FP, its 10 x 10 px
    # extended box does not overlap) but lies within the declared blob's reach (0.5 x 21 + 2 px)
    d = _cands([(0, 221, 178, 3, 177.0, 21.0), (0, 221, 186, 1, 120.0, np.nan)])
    c = classify_candidates(truth, d)
    assert c["cls"].tolist() == ["match", "fp"] and c["dup"].tolist() == [False, True]
    fr = match_frames(truth, d, classified=c)
    assert fr["matched"].iloc[0] and fr["n_fp"].iloc[0] == 0 and fr["n_fp_unmerged"].iloc[0] == 1
    assert fr["n_declared"].iloc[0] == 1 and fr["n_declared_unmerged"].iloc[0] == 2
    off = match_frames(truth, d, options=MetricOptions(merge_duplicates=False))
    assert off["n_fp"].iloc[0] == 1
    tab = pd_table(fr)
    assert set(tab["background"]) == {"sky", "all", "real:sky"}


def test_a_candidates_blob_box_is_what_aot_matches():
    """A near aircraft (18 x 10 px box) found by a 1 px core with its 18.5 px span: the core-high box stays under
    AOT's 0.2 extended IoU (ignored, not matched); joined with the detector's blob box it matches. A blob box far
    from the truth makes the joined box a false positive, and a NaN box falls back to the core box. A blob that is
    only the fuselage (1 px wide) does not shrink the core's box."""
    truth = pd.DataFrame({"frame": [0], "t_s": [0.0], "has_intruder": True, "visible": True, "left": 302.5,
                          "top": 180.5, "width": 18.0, "height": 10.0, "range_m": 320.0, "span_px": 18.7,
                          "extent_px": 18.0, "is_above_horizon": 1, "background": "sky",
                          "real_background": "sky", "tcpa_s": 5.0})
    d = _cands([(0, 312, 186, 1, 11.4, 18.48)])
    assert classify_candidates(truth, d)["cls"].tolist() == ["ignore"]
    boxed = d.assign(box_left=303.5, box_top=182.5, box_width=17.0, box_height=6.0)
    assert classify_candidates(truth, boxed)["cls"].tolist() == ["match"]
    assert match_frames(truth, boxed)["matched"].iloc[0]
    far = d.assign(box_left=100.5, box_top=50.5, box_width=17.0, box_height=6.0)
    assert classify_candidates(truth, far)["cls"].tolist() == ["fp"]
    nan = d.assign(box_left=np.nan, box_top=np.nan, box_width=np.nan, box_height=np.nan)
    assert classify_candidates(truth, nan)["cls"].tolist() == ["ignore"]
    from evaluation.detection.metrics import _boxes

    np.testing.assert_allclose(_boxes(boxed)[0], [312 - 18.48 / 2, 182.5, 18.48, 6.0])   # the core box is wider
    small = _cands([(0, 959, 504, 2, 1.9, 2.0)]).assign(box_left=958.5, box_top=502.5, box_width=1.0, box_height=2.0)
    np.testing.assert_allclose(_boxes(small)[0], [958.0, 502.5, 2.0, 2.5])


def test_aot_export_keeps_the_geometric_label_and_adds_the_real_one():
    from vsaa.dataset import Dataset
    from vsaa.export.aot import aot_groundtruth, validate_aot_groundtruth
    ds = Dataset.open(ROOT / "tests" / "fixtures" / "encounter")
    try:
        from vsaa.background import surface_for_dataset
        surface_for_dataset(ds)
    except (ValueError, OSError, RuntimeError) as exc:   # no FlightGear data here
        pytest.skip(f"terrain of the fixture cannot be rebuilt: {exc}")
    plain, real = aot_groundtruth(ds), aot_groundtruth(ds, real_background=True)
    ents = [e for e in next(iter(real["samples"].values()))["entities"] if "id" in e]
    base = [e for e in next(iter(plain["samples"].values()))["entities"] if "id" in e]
    assert ents and all(e["real_background"] == "sky" for e in ents)      # the fixture's intruder is in open sky
    assert [e["labels"] for e in ents] == [e["labels"] for e in base]     # AOT's is_above_horizon unchanged
    assert not any("real_background" in e for e in base) and validate_aot_groundtruth(real) == []


def test_a_merged_declaration_matches_when_one_of_its_members_does():
    # nmac-headon-straight-wvga frame 122 (tune): a 51 px aircraft. With the span estimate the frame gives
    # (51 px) every candidate's box is as wide as the aircraft and each one matches.
    truth = pd.DataFrame({"frame": [0], "t_s": [0.0], "has_intruder": True, "visible": True, "left": 347.5,
                          "top": 171.5, "width": 51.0, "height": 11.0, "range_m": 80.0, "span_px": 50.4,
                          "extent_px": 51.0, "is_above_horizon": 1, "background": "sky", "real_background": "sky",
                          "tcpa_s": 1.0})
    rows = [(0, 374, 175, 6, 260.9, 51.0), (0, 388, 175, 9, 247.9, 51.0), (0, 359, 175, 14, 199.7, 51.0),
            (0, 353, 174, 15, 150.9, 51.0)]
    c = classify_candidates(truth, _cands(rows))
    assert c["cls"].tolist() == ["match"] * 4
    fr = match_frames(truth, _cands(rows), classified=c)
    assert fr["matched"].iloc[0] and fr["n_declared"].iloc[0] == 1 and fr["n_declared_unmerged"].iloc[0] == 4
    # a detector without a span estimate: the boxes are the core squares. The best candidate's 6 px square
    # reaches an extended IoU of 0.18 (ignored), the 14 px one beside it 0.24 (a match), and the two are one
    # blob (within half the larger size + the pad): the merged declaration matches through its member.
    d = _cands([(0, 370, 175, 6, 260.9, np.nan), (0, 362, 175, 14, 199.7, np.nan)])
    c = classify_candidates(truth, d)
    assert c["cls"].tolist() == ["ignore", "match"]
    fr = match_frames(truth, d, classified=c)
    assert fr["matched"].iloc[0] and fr["n_declared"].iloc[0] == 1 and fr["n_declared_unmerged"].iloc[0] == 2
    assert fr["match_score"].iloc[0] == pytest.approx(260.9)     # the declaration is the best candidate
