"""Detection at and above the skyline, the constant-velocity gate and the span estimate (issue 13).

The sky candidates of the confirmation stage: an aircraft just above a ridge (the ridge in the clear-sky
annulus), a near aircraft that moves faster than a fixed gate (the tiny encounter fixture), and the
span estimate that the chain needs instead of the filter's core.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from evaluation.detection import FrameContext, make_detector
from evaluation.detection.confirm import ConfirmedDetector, ConfirmOptions
from evaluation.detection.sztaki import _sign_consistent_min, directional_contrast

FIXTURES = Path(__file__).parent / "fixtures"
H, W = 240, 320
K = np.array([[300.0, 0, (W - 1) / 2], [0, 300.0, (H - 1) / 2], [0, 0, 1]])
R_LEVEL = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])  # looking north, level: horizon line at row 119.5


def _ridge_scene(rng, texture, *, blob_gap_px=4):
    """Sky (grey 200, noise 1) over a textured ridge whose skyline (rows ~86-94) lies ABOVE the horizon line,
    a dark 2x6 px aircraft ``blob_gap_px`` above the skyline at u = 200, and a ridge peak of the same size
    standing on the skyline at u = 100 (both static: a head-on intruder keeps its bearing)."""
    uu = np.arange(W)
    sky_row = np.round(90 + 4 * np.sin(uu / 13.0)).astype(int)
    img = 200.0 + rng.normal(0, 1.0, (H, W))
    vv = np.arange(H)[:, None]
    ridge = vv >= sky_row[None, :]
    img[ridge] = texture[ridge]
    v_blob = sky_row[197:203].min() - blob_gap_px - 2
    img[v_blob:v_blob + 2, 197:203] -= 60.0
    v_peak = sky_row[97:103].min() - 2
    img[v_peak:sky_row[97:103].min(), 97:103] = 110.0
    return np.clip(img, 0, 255).astype(np.uint8), (200.0, v_blob + 0.5), (100.0, v_peak + 0.5)


def _near(cands, uv, tol):
    return [c for c in cands if abs(c.u - uv[0]) <= tol and abs(c.v - uv[1]) <= tol]


def test_directional_contrast_answers_a_blob_not_a_step_edge():
    img = np.full((60, 60), 200.0)
    img[40:] = 100.0                            # a skyline: a horizontal step edge at row 40
    img[20:22, 27:33] = 150.0                   # a dark blob in the sky
    d = directional_contrast(img, np.array([20, 39, 40]), np.array([30, 30, 30]), ((2, 5),), 3)
    assert d.shape == (1, 4, 3)
    blob, above_edge, below_edge = d[0, :, 0], d[0, :, 1], d[0, :, 2]
    assert (blob < -30).all()                   # darker than all four sides
    # at the edge the core differs from one side, or from two with opposite signs: no blob
    assert not ((above_edge < -1).all() or (above_edge > 1).all())
    assert not ((below_edge < -1).all() or (below_edge > 1).all())
    m = _sign_consistent_min(d)[0]
    assert m[0] > 30 and m[1] == 0.0 and m[2] == 0.0


def test_aircraft_just_above_a_ridge_is_declared_and_the_ridge_peak_is_not():
    """Head-on, 4 px above the skyline of a ridge that stands above the horizon line: the annulus holds the
    ridge, the coarse sky/terrain split puts the aircraft on the terrain side (where an intruder that
    does not move after derotation shows no change). The skyline band and the isolation test find and
    keep it; a ridge peak of the same size is connected to the ridge and stays rejected."""
    rng = np.random.default_rng(11)
    texture = 110.0 + np.random.default_rng(12).uniform(-30, 30, (H, W))
    new = make_detector("sztaki_confirmed")
    old = make_detector("sztaki_confirmed", skyline_px=0, isolation=False, acquire_span_factor=None)
    for k in range(5):
        img, blob, peak = _ridge_scene(rng, texture)
        ctx = FrameContext(frame=k, K=K, R_cam_from_world=R_LEVEL)
        res_new, res_old = new.detect(img, ctx), old.detect(img, ctx)
    hit = _near(res_new.declared, blob, 3)
    assert hit and hit[0].above_horizon == 1
    assert 4.0 <= hit[0].span_px <= 9.0            # the 6 px blob's extent, not the filter's core
    assert not _near(res_new.declared, peak, 4)
    assert not _near(res_old.declared, blob, 3)    # without the band / isolation: missed


def test_constant_velocity_gate_confirms_a_fast_near_aircraft():
    """A 30 px wide dark aircraft crossing clear sky at 20 px a frame: the constant-velocity hypotheses,
    acquired within a gate scaled by the span estimate, confirm it at the wing's centre; the span estimate is
    the blob's extent. (The stationary gate here still finds support on the overlapping wing of the earlier
    frames; where it does not, on the real encounter fixture, see the next test.)"""
    rng = np.random.default_rng(3)
    runs = {}
    for name, opts in (("cv", {}),):
        det = make_detector("sztaki_confirmed", **opts)
        for k in range(5):
            img = 200.0 + rng.normal(0, 1.0, (H, W))
            u = 60 + 20 * k
            img[60:62, u - 15:u + 15] -= 50.0
            img[58:64, u - 2:u + 2] -= 50.0          # the fuselage
            res = det.detect(np.clip(img, 0, 255).astype(np.uint8),
                             FrameContext(frame=k, K=K, R_cam_from_world=R_LEVEL))
        runs[name] = _near(res.declared, (u - 0.5, 60.5), 16)
    assert runs["cv"], "the constant-velocity gate should confirm the crossing aircraft"
    assert max(c.span_px for c in runs["cv"]) == pytest.approx(30.0, rel=0.1)


def test_confirmed_detector_declares_the_encounter_fixtures_intruder():
    """The tiny FlightGear encounter (480x270, 2 Hz, Cessna 38-52 px of span moving 20-30 px a frame above a
    ridge): the confirmed detector declares the aircraft once it has three frames, with its span within
    15 %; with the stationary gate only (the earlier confirmation stage) it does not."""
    from vsaa.dataset import Dataset

    ds = Dataset.open(FIXTURES / "encounter")
    gt = ds.groundtruth.set_index("frame")

    def run(**opts):
        det = make_detector("sztaki_confirmed", **opts)
        out = []
        for f in ds.frames:
            c = ds.cam_from_world(int(f))
            out.append(det.detect(ds.read_frame(int(f)), FrameContext(frame=int(f), K=ds.K, R_cam_from_world=c.R)))
        return out

    def on_target(res, f):
        import cv2

        m = cv2.imread(str(ds.root / "masks" / f"{int(f):06d}.png"), cv2.IMREAD_UNCHANGED)
        vs, us = np.nonzero(m)
        return [c for c in res.declared if us.min() - 2 <= c.u <= us.max() + 2 and vs.min() - 2 <= c.v <= vs.max() + 2]

    res = run()
    last = ds.frames[-1]
    hits = on_target(res[-1], last)
    assert hits, "the intruder of the last frame should be declared"
    span_true = float(gt.loc[int(last), "span_px"]) if "span_px" in gt.columns else None
    if span_true is not None:
        assert max(c.span_px for c in hits) == pytest.approx(span_true, rel=0.15)
    assert not any(on_target(r, f) for r, f in zip(run(acquire_span_factor=None), ds.frames))


def test_confirm_options_reject_bad_values():
    with pytest.raises(ValueError, match="isolation_px"):
        ConfirmOptions(isolation_px=2)
    with pytest.raises(ValueError, match="acquire_span_factor"):
        ConfirmOptions(acquire_span_factor=-1.0)
    with pytest.raises(ValueError, match="skyline_px"):
        ConfirmOptions(skyline_px=-3)
    with pytest.raises(ValueError, match="skyline_px"):
        make_detector("sztaki", skyline_px=100)
    # the band is passed to a base that has it, and ignored by one that has not
    assert ConfirmedDetector(ConfirmOptions(skyline_px=7)).base.options.skyline_px == 7
    assert make_detector("stabilised_confirmed").base.name == "stabilised"
