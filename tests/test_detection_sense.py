"""sense: the fused sensing stage, sztaki_confirmed above the horizon line, terrain_change's change below."""

from pathlib import Path

import numpy as np
import pytest

from evaluation.detection.base import FrameContext
from evaluation.detection.merge import declared_members
from evaluation.detection.registry import METHODS, make_detector
from evaluation.detection.sense import SenseDetector, SenseOptions, peak_residual_grey, ring_warmth_grey
from evaluation.detection.terrain_change import TerrainChangeOptions

FIXTURES = Path(__file__).parent / "fixtures"

from test_detection_terrain_change import _sequence


def _run(det, frames, ctxs):
    det.reset()
    return [det.detect(f, c) for f, c in zip(frames, ctxs)]


def _dataset_run(method, ds, **options):
    from evaluation.detection.io import detect_dataset

    table, info = detect_dataset(ds, method, options=options or None, progress=False)
    return table, info


def _frames_and_contexts(ds):
    """A dataset's frames and their ground-truth FrameContexts, in order."""
    frames = [ds.read_frame(int(f)) for f in ds.frames]
    ctxs = [FrameContext(frame=int(f), t_s=float(k), K=ds.K, R_cam_from_world=ds.cam_from_world(int(f)).R,
                         t_cam_from_world=ds.cam_from_world(int(f)).t) for k, f in enumerate(ds.frames)]
    return frames, ctxs


def test_registered_and_options_validated():
    assert "sense" in METHODS
    det = make_detector("sense")
    assert isinstance(det, SenseDetector) and det.name == "sense"
    for bad, match in (({"sky": {"window": 3}}, "sky: unknown keys"), ({"terrain": {"lag_frames": 2}}, "terrain"),
                       ({"sky": {"base": "stabilised"}}, "base"), ({"terrain_declare": 0.0}, "terrain_declare"),
                       ({"sky_declare": float("nan")}, "sky_declare"), ({"sky": [1]}, "sky")):
        with pytest.raises(ValueError, match=match):
            SenseOptions(**bad)
    with pytest.raises(ValueError, match="unknown keys"):
        make_detector("sense", declare_z=3.0)
    with pytest.raises(ValueError, match="min_lags"):         # the parts' own validation
        make_detector("sense", terrain={"min_lags": 9})
    with pytest.raises(TypeError):
        SenseDetector(object())


def test_below_the_horizon_it_is_terrain_change_in_units_of_its_operating_point():
    """On the synthetic textured ground (a target moving against it): the fused stage's below-horizon
    candidates are terrain_change's, each score divided by terrain_declare; declared from 1 up; the target
    found on every frame with a full background and nothing else declared below the line."""
    frames, ctxs, truth = _sequence(target=True)
    tdec = TerrainChangeOptions().declare_z      # terrain_change's own operating point on this sequence
    fused = _run(make_detector("sense", terrain_declare=tdec), frames, ctxs)
    tc = _run(make_detector("terrain_change"), frames, ctxs)
    assert [r.reason for r in fused[:3]] == ["warming_up"] * 3 and all(r.ok for r in fused)
    hits = 0
    for rf, rt, (u, v) in zip(fused[6:], tc[6:], truth[6:]):
        # below the line (-1) both lists are the terrain change's alone (on the line, 0, the fused stage also
        # keeps the sky part's candidates)
        fb = sorted((c.u, c.v, round(c.score * tdec, 4)) for c in rf.candidates if c.above_horizon == -1)
        tb = sorted((c.u, c.v, round(c.score, 4)) for c in rt.candidates if c.above_horizon == -1)
        assert fb == tb and len(fb)
        assert all(c.detected == (c.score >= 1.0) for c in rf.candidates)
        dec = [c for c in rf.declared if c.above_horizon != 1]
        assert all(np.hypot(c.u - u, c.v - v) < 6 for c in dec), (rf.frame, dec)
        hits += any(np.hypot(c.u - u, c.v - v) < 6 for c in dec)
    assert hits == len(frames) - 6
    # without a target nothing is declared below the line
    frames0, ctxs0, _ = _sequence(target=False, seed=5)
    res0 = _run(make_detector("sense", terrain_declare=tdec), frames0, ctxs0)
    assert not [c for r in res0 for c in r.declared if c.above_horizon != 1]


@pytest.mark.skipif(not (FIXTURES / "encounter" / "metadata.json").is_file(), reason="encounter fixture missing")
def test_above_the_horizon_it_is_sztaki_confirmed_and_declares_the_encounter_fixtures_intruder():
    """The tiny FlightGear encounter (the Cessna above the horizon line, 38-52 px of span): the fused
    stage's candidates on or above the line are sztaki_confirmed's, scores divided by sky_declare
    (line_declare on the line, and above it where terrain's colour surrounds them), and the intruder of the
    last frame is declared."""
    import cv2

    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "encounter")
    sky_dec, line_dec = 2.0, 7.0
    fused, _ = _dataset_run("sense", ds, sky_declare=sky_dec, line_declare=line_dec)
    conf, _ = _dataset_run("sztaki_confirmed", ds)
    conf = conf[conf["above_horizon"] >= 0].copy()
    # above the line against terrain's colour (ring_warmth_grey >= terrain_warmth_grey): on the line
    for f, g in conf[conf["above_horizon"] == 1].groupby("frame"):
        w = ring_warmth_grey(ds.read_frame(int(f)), g[["u", "v"]].to_numpy(float))
        conf.loc[g.index[w >= SenseOptions().terrain_warmth_grey], "above_horizon"] = 0
    assert (conf["above_horizon"] == 1).any()
    conf["score"] = conf["score"] / np.where(conf["above_horizon"] == 1, sky_dec, line_dec)
    # faint and extended above the line: the score faded by the peak residual (a cloud's contrast for its size)
    o = SenseOptions()
    from evaluation.detection.base import as_gray
    ext = conf[(conf["above_horizon"] == 1) & (conf["size_px"] >= o.faint_size_px)]
    for f, g in ext.groupby("frame"):
        peak = peak_residual_grey(as_gray(ds.read_frame(int(f))), g[["u", "v"]].to_numpy(float))
        conf.loc[g.index, "score"] *= np.minimum(1.0, peak / o.faint_contrast_grey)
    fused_sky = fused[fused["above_horizon"] >= 0]
    key = ["frame", "u", "v", "size_px", "above_horizon"]
    a = fused_sky.sort_values(key)[key + ["score"]].to_numpy(float)
    b = conf.sort_values(key)[key + ["score"]].to_numpy(float)
    assert a.shape == b.shape and len(a) > 0
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    # declared from 1 up (the file keeps one declaration per blob: the merged members count as declared)
    assert (declared_members(fused) == (fused["score"] >= 1.0)).all()
    last = int(ds.frames[-1])
    m = cv2.imread(str(ds.root / "masks" / f"{last:06d}.png"), cv2.IMREAD_UNCHANGED)
    vs, us = np.nonzero(m)
    d = fused[(fused["frame"] == last) & fused["detected"]]
    on = d[(d["u"] >= us.min() - 2) & (d["u"] <= us.max() + 2) & (d["v"] >= vs.min() - 2) & (d["v"] <= vs.max() + 2)]
    assert len(on), "the intruder of the last frame should be declared"


@pytest.mark.skipif(not (FIXTURES / "flyover" / "metadata.json").is_file(), reason="flyover fixture missing")
def test_real_flightgear_flyover_nothing_declared_below_the_line():
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "flyover")
    # four frames 0.5 s apart: the background is the median of the three before the last frame
    table, info = _dataset_run("sense", ds, terrain={"lags": (1, 2, 3)})
    assert info["status"][0] == "warming_up" and info["status"][-1] == "ok"
    below = table[(table["above_horizon"] != 1) & (table["frame"] == ds.frames[-1])]
    assert len(below) > 0                       # the change is scored there
    assert not below["detected"].any()
    # no sztaki (inter-frame) candidate below the line survives: every below-line candidate is the terrain part's
    assert (table["above_horizon"] >= -1).all()


def test_without_attitude_it_is_the_sky_part_alone():
    frames, _, _ = _sequence(n=5)
    res = _run(make_detector("sense"), frames, [FrameContext(frame=k) for k in range(5)])
    ref = _run(make_detector("sztaki_confirmed"), frames, [FrameContext(frame=k) for k in range(5)])
    assert all(r.ok for r in res)
    for r, q in zip(res, ref):
        assert all(c.above_horizon == 0 for c in r.candidates)
        assert sorted((c.u, c.v) for c in r.candidates) == sorted((c.u, c.v) for c in q.candidates)
        np.testing.assert_allclose(sorted(c.score for c in r.candidates),
                                   sorted(c.score / SenseOptions().line_declare for c in q.candidates))


def _warm_same_grey(rgb):
    """``rgb`` (H, W, 3) uint8 tinted warm -- red and green up, blue down, as terrain's colour differs from
    the sky's -- with OpenCV's grey unchanged, bit for bit (green nudged where rounding moved it)."""
    import cv2

    g0 = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(int)
    t = np.clip(rgb.astype(int) + np.array([8, 8, -62]), 0, 255)
    for _ in range(12):
        d = g0 - cv2.cvtColor(t.astype(np.uint8), cv2.COLOR_RGB2GRAY).astype(int)
        if not d.any():
            break
        t[..., 1] = np.clip(t[..., 1] + np.sign(d), 0, 255)
    out = t.astype(np.uint8)
    assert (cv2.cvtColor(out, cv2.COLOR_RGB2GRAY) == g0).all()
    return out


def test_ring_warmth_reads_sky_cold_and_terrain_warm_and_none_without_colour():
    H, W = 60, 80
    img = np.empty((H, W, 3), np.uint8)
    img[:] = (150, 172, 195)                  # clear sky: blue above red and green
    img[30:, :] = (147, 140, 88)              # a green-brown hillside below row 30
    uv = np.array([[40.0, 10.0], [40.0, 48.0], [0.0, 0.0], [79.0, 59.0]])
    w = ring_warmth_grey(img, uv)
    assert w.shape == (4,)
    np.testing.assert_allclose(w[[0, 2]], 0.5 * (150 + 172) - 195)      # the border is edge-padded
    np.testing.assert_allclose(w[[1, 3]], 0.5 * (147 + 140) - 88)
    # the same in 16 bits and in floats in [0, 1]
    np.testing.assert_allclose(ring_warmth_grey(img.astype(np.uint16) * 257, uv), w, atol=1e-9)
    np.testing.assert_allclose(ring_warmth_grey(img / 255.0, uv), w, atol=1e-9)
    # a candidate on the slope's edge: the annulus' median decides (more than half of it is sky at row 26)
    assert ring_warmth_grey(img, [[40.0, 26.0]])[0] < 0
    assert ring_warmth_grey(img[..., 0], uv) is None      # grey: no colour to read
    assert len(ring_warmth_grey(img, np.zeros((0, 2)))) == 0


def test_warmth_options_validated():
    for bad, match in (({"terrain_warmth_grey": "20"}, "terrain_warmth_grey"),
                       ({"terrain_warmth_grey": 300.0}, "terrain_warmth_grey"),
                       ({"warmth_ring_px": (9.0, 5.0)}, "warmth_ring_px"),
                       ({"warmth_ring_px": (5.0,)}, "warmth_ring_px"),
                       ({"warmth_ring_px": (5.0, 40.0)}, "warmth_ring_px")):
        with pytest.raises(ValueError, match=match):
            SenseOptions(**bad)
    assert SenseOptions(terrain_warmth_grey=None).terrain_warmth_grey is None


@pytest.mark.skipif(not (FIXTURES / "encounter" / "metadata.json").is_file(), reason="encounter fixture missing")
def test_terrain_coloured_surroundings_above_the_line_are_scored_as_on_the_line():
    """The tiny FlightGear encounter, its frames tinted warm with the grey unchanged bit for bit: the sky part
    sees the same pixels, so every candidate is where it was; those above the line (1), now with terrain's
    colour around them, are on the line (0) with their score rescaled from sky_declare to line_declare; the
    untinted frames keep them above (the sky's colour); grey frames skip the test; off, the tint changes
    nothing."""
    import cv2

    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "encounter")
    frames, ctxs = _frames_and_contexts(ds)
    warm = [_warm_same_grey(f) for f in frames]
    o = SenseOptions(faint_size_px=None)       # the colour rule alone (the cloud rule fades sky-side candidates only)

    def key(res):
        return [sorted((c.u, c.v, c.size_px) for c in r.candidates) for r in res]

    plain = _run(SenseDetector(o), frames, ctxs)
    tinted = _run(SenseDetector(o), warm, ctxs)
    assert key(plain) == key(tinted)
    n_up = 0
    for rp, rt in zip(plain, tinted):
        by = {(c.u, c.v, c.size_px): c for c in rt.candidates}
        for c in rp.candidates:
            t = by[(c.u, c.v, c.size_px)]
            if c.above_horizon == 1:
                n_up += 1
                assert t.above_horizon == 0
                np.testing.assert_allclose(t.score, c.score * o.sky_declare / o.line_declare, rtol=1e-12)
                assert t.detected == (t.score >= 1.0)
            else:
                assert (t.above_horizon, t.score) == (c.above_horizon, c.score)
    assert n_up > 0                      # the intruder against the sky, at least
    def table(res):
        return [[(c.u, c.v, c.score, c.above_horizon) for c in r.candidates] for r in res]

    off = SenseOptions(terrain_warmth_grey=None, faint_size_px=None)
    assert table(_run(SenseDetector(off), warm, ctxs)) == table(_run(SenseDetector(off), frames, ctxs))
    grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in warm]
    assert table(_run(SenseDetector(o), grey, ctxs)) == table(_run(SenseDetector(off), grey, ctxs))


def test_peak_residual_reads_an_objects_contrast_against_its_surroundings():
    g = np.full((60, 80), 100.0, np.float32)
    g[29:32, 39:42] += 30.0                      # a 3 x 3 px object 30 grey levels brighter
    g[10, 10] -= 12.0                            # a one-pixel dark speck
    uv = np.array([[40.0, 30.0], [41.0, 31.0], [10.0, 10.0], [70.0, 50.0], [-5.0, 200.0]])
    p = peak_residual_grey(g, uv)
    assert p.shape == (5,)
    np.testing.assert_allclose(p[0], 30.0 * (1 - 9 / 225), rtol=1e-5)      # minus the box mean's share
    np.testing.assert_allclose(p[1], p[0], rtol=1e-6)                       # anywhere in its 3 x 3
    np.testing.assert_allclose(p[2], 12.0 * (1 - 1 / 225), rtol=1e-5)      # dark reads as far as bright
    assert p[3] < 1e-4 and np.isfinite(p[4])                                # flat sky; clipped to the frame
    assert peak_residual_grey(g, np.zeros((0, 2))).shape == (0,)
    with pytest.raises(ValueError, match="gray"):
        peak_residual_grey(np.zeros((4, 4, 3)), uv)


def test_faint_options_validated():
    for bad, match in (({"faint_size_px": 0.0}, "faint_size_px"), ({"faint_size_px": 40.0}, "faint_size_px"),
                       ({"faint_size_px": "5"}, "faint_size_px"), ({"faint_contrast_grey": 0.0}, "faint_contrast_grey"),
                       ({"faint_contrast_grey": float("nan")}, "faint_contrast_grey"),
                       ({"faint_contrast_grey": 300.0}, "faint_contrast_grey")):
        with pytest.raises(ValueError, match=match):
            SenseOptions(**bad)
    assert SenseOptions(faint_size_px=None).faint_size_px is None


@pytest.mark.skipif(not (FIXTURES / "encounter" / "metadata.json").is_file(), reason="encounter fixture missing")
def test_faint_extended_candidates_above_the_line_are_faded_and_the_intruder_is_not():
    """The tiny FlightGear encounter with the cloud rule on and off: the same candidates at the same places; on
    the sky side those of faint_size_px and more have their score multiplied by min(1, peak / faint_contrast_grey),
    every other one is untouched; the Cessna (38-52 px, tens of grey levels off the sky) keeps its score."""
    from evaluation.detection.base import as_gray
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "encounter")
    frames, ctxs = _frames_and_contexts(ds)
    o = SenseOptions(faint_size_px=5.0, faint_contrast_grey=200.0)   # strong, so that the test sees a fade
    on = _run(SenseDetector(o), frames, ctxs)
    off = _run(SenseDetector(SenseOptions(faint_size_px=None)), frames, ctxs)
    n_faded = 0
    for img, a, b in zip(frames, on, off):
        by = {(c.u, c.v, c.size_px, c.above_horizon): c for c in b.candidates}
        assert sorted(by) == sorted((c.u, c.v, c.size_px, c.above_horizon) for c in a.candidates)
        for c in a.candidates:
            ref = by[(c.u, c.v, c.size_px, c.above_horizon)]
            k = 1.0
            if c.above_horizon == 1 and c.size_px >= 5.0:
                k = min(1.0, float(peak_residual_grey(as_gray(img), [(c.u, c.v)])[0]) / 200.0)
                n_faded += k < 1.0
            np.testing.assert_allclose(c.score, k * ref.score, rtol=1e-9)
            assert c.detected == (c.score >= 1.0)
    assert n_faded > 0
    # at the default contrast the intruder's declaration of the last frame stands (it is no cloud)
    last = _run(SenseDetector(), frames, ctxs)[-1]
    ref = off[-1]
    best = max(ref.candidates, key=lambda c: c.score)
    kept = [c for c in last.candidates if (c.u, c.v) == (best.u, best.v)]
    assert best.detected and kept and kept[0].score == pytest.approx(best.score)
