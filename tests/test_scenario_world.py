"""Scenario options of the world (issue 12): intruder model and livery, terrain kind, origin, altitudes."""

import logging

import numpy as np
import pytest

from vsaa.aircraft import C172P, CESSNA172
from vsaa.scenario import ScenarioError, parse_scenario, plan_frames

BASE = {"kind": "sweep", "name": "w", "camera": {"width_px": 320, "height_px": 180},
        "sweep": {"alpha_deg": [0.0, 30.0], "distance_m": [500.0]}}


def _sc(**sections):
    d = {**BASE}
    for k, v in sections.items():
        d[k] = {**d.get(k, {}), **v}
    return parse_scenario(d)


def test_defaults_are_the_flightgear_world():
    sc = _sc()
    assert sc.intruder.model == "c172p" and sc.intruder.livery == "default"
    assert sc.scene.terrain == "flightgear" and sc.scene.origin() == {"icao": "PHNL"}
    assert sc.own.altitude_ref == "agl"
    assert sc.intruder.aircraft() is C172P
    assert sc.resolved()["scene"]["terrain"] == "flightgear"


@pytest.mark.parametrize(("value", "kind"), [(True, "dem"), (False, "none"), ("off", "none"), ("none", "none"),
                                             ("dem", "dem"), ("flightgear", "flightgear")])
def test_old_boolean_terrain_keeps_its_world(value, kind):
    assert _sc(scene={"terrain": value}).scene.terrain == kind


def test_bad_terrain_names_the_key():
    with pytest.raises(ScenarioError, match=r"scene\.terrain: 'moon' is not allowed"):
        _sc(scene={"terrain": "moon"})


def test_livery_is_validated_against_the_list():
    from assets.c172p import LIVERIES

    name = min(LIVERIES)
    assert _sc(intruder={"livery": name}).intruder.livery == name
    with pytest.raises(ScenarioError, match=r"intruder\.livery: 'NOPE' is not allowed; expected one of \['default'"):
        _sc(intruder={"livery": "NOPE"})
    with pytest.raises(ScenarioError, match=r"intruder\.livery: .*model 'c172p' only"):
        _sc(intruder={"model": "cessna172", "livery": name})


def test_origin_options_are_exclusive_and_flightgear_only():
    assert _sc(scene={"origin_lat_deg": 21.3, "origin_lon_deg": -157.9}).scene.origin() == \
        {"lat_deg": 21.3, "lon_deg": -157.9}
    with pytest.raises(ScenarioError, match="give both or neither"):
        _sc(scene={"origin_lat_deg": 21.3})
    with pytest.raises(ScenarioError, match="give one of them"):
        _sc(scene={"location": "PHNL", "origin_lat_deg": 21.3, "origin_lon_deg": -157.9})
    with pytest.raises(ScenarioError, match="terrain 'flightgear' only"):
        _sc(scene={"terrain": "dem", "location": "PHNL"})
    with pytest.raises(ScenarioError, match=r"scene\.origin_lat_deg"):
        _sc(scene={"origin_lat_deg": 91.0, "origin_lon_deg": 0.0})


def test_msl_needs_a_real_place():
    with pytest.raises(ScenarioError, match=r"own\.altitude_ref: 'msl' is not allowed with scene\.terrain 'dem'"):
        _sc(own={"altitude_ref": "msl"}, scene={"terrain": "dem"})


def test_agl_plan_needs_no_asset_cache_and_uses_the_model_geometry():
    """An 'agl' path is planned without reading FlightGear data; the tips are the chosen model's."""
    a = plan_frames(_sc(intruder={"model": "c172p"}))
    b = plan_frames(_sc(intruder={"model": "cessna172"}))
    span = lambda gt: np.hypot(gt.right_u - gt.left_u, gt.right_v - gt.left_v)
    ratio = (span(a.groundtruth) / span(b.groundtruth)).to_numpy()
    np.testing.assert_allclose(ratio, C172P.wingspan_m / CESSNA172.wingspan_m, rtol=2e-3)
    np.testing.assert_allclose(a.groundtruth.alpha_true_deg, [0.0, 30.0], atol=1e-9)  # grid alpha exact


def test_msl_altitude_is_converted_with_the_origin_ground():
    pytest.importorskip("assets.fgterrain")
    from assets.fgdata import flightgear_root

    try:
        flightgear_root()
    except FileNotFoundError as exc:
        pytest.skip(f"FlightGear data missing ({exc}); run `make assets`")
    agl = _sc(own={"altitude_m": 300.0})
    msl = _sc(own={"altitude_m": 300.0, "altitude_ref": "msl"})
    h0 = msl.scene_origin_elevation_m()
    assert 0.0 < h0 < 20.0  # PHNL: published 13 ft (3.96 m)
    d_agl = plan_frames(agl).cam_from_world[0].centre[2]
    d_msl = plan_frames(msl).cam_from_world[0].centre[2]
    assert d_agl == pytest.approx(-300.0) and d_msl == pytest.approx(-(300.0 - h0))


def test_clearance_warning_below_50_m(caplog):
    from render.clearance import CLEARANCE_WARN_M, clearance_along_path

    pts = np.array([[0.0, 0.0, -120.0], [100.0, 0.0, -120.0], [200.0, 0.0, -120.0]])
    with caplog.at_level(logging.WARNING, logger="vsaa.render"):
        c = clearance_along_path(pts, np.array([0.0, -80.0, np.nan]))
    assert CLEARANCE_WARN_M == 50.0
    assert c["min_clearance_m"] == pytest.approx(40.0) and c["at_ne_m"] == [100.0, 0.0] and c["warned"]
    assert "within 40.0 m" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="vsaa.render"):
        c = clearance_along_path(pts, np.array([0.0, 0.0, 0.0]))
    assert not c["warned"] and not caplog.text
    assert clearance_along_path(pts, np.full(3, np.nan))["min_clearance_m"] is None
