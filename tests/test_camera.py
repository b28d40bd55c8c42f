import numpy as np
import pytest

from vsaa.camera import MEASUREMENT_CONDITIONS, Camera, measure, preset


def test_known_values():
    hd = preset("hd1080_50")
    assert hd.fx_px == pytest.approx(2058.73, abs=0.005)
    assert (hd.cx, hd.cy) == (959.5, 539.5)
    wv = preset("wvga_70")
    assert wv.cpar_deg_per_px == pytest.approx(0.0931, abs=5e-5)
    assert wv.cpar_centre_deg_per_px == pytest.approx(np.degrees(np.arctan(1 / wv.fx_px)))
    assert wv.cpar_centre_deg_per_px > wv.cpar_deg_per_px  # the centre pixel subtends more than average


def test_scaling_keeps_fov():
    hd = preset("hd1080_50")
    half = hd.scaled(0.5)
    assert (half.width_px, half.height_px) == (960, 540)
    assert half.fx_px == pytest.approx(hd.fx_px / 2)
    assert half.cpar_deg_per_px == pytest.approx(2 * hd.cpar_deg_per_px)
    # The image edge is at the same angle in both.
    edge = lambda c: np.arctan((c.width_px - 0.5 - c.cx) / c.fx_px)
    assert edge(half) == pytest.approx(edge(hd))


def test_edge_rays_span_hfov():
    cam = Camera(width_px=100, height_px=50, hfov_deg=60.0)
    rays = cam.backproject(np.array([[-0.5, 24.5], [99.5, 24.5]]))
    ang = np.degrees(np.arctan2(rays[:, 0], rays[:, 2]))
    assert ang[1] - ang[0] == pytest.approx(60.0)


def test_project_backproject_round_trip_and_visibility():
    cam = preset("wvga_70")
    rng = np.random.default_rng(1)
    uv = rng.uniform([-0.5, -0.5], [751.5, 479.5], (200, 2))
    depth = rng.uniform(1, 3000, 200)
    pr = cam.project(cam.backproject(uv, depth))
    assert np.allclose(pr.uv, uv, atol=1e-9)
    assert pr.in_image.all() and pr.in_front.all()
    pr = cam.project(np.array([[0, 0, -10.0], [1e4, 0, 10.0], [0, 0, 10.0]]))
    assert pr.in_front.tolist() == [False, True, True]
    assert pr.in_image.tolist() == [False, False, True]
    assert np.isnan(pr.uv[0]).all()


def test_measurement_conditions():
    uv = np.random.default_rng(2).uniform(0, 500, (1000, 2))
    assert np.array_equal(measure(uv, "exact"), uv)
    r = measure(uv, "rounded")
    assert np.all(np.abs(r - uv) <= 0.5) and np.all(r == np.round(r))
    s1, s2 = measure(uv, "subpixel", seed=5), measure(uv, "subpixel", seed=5)
    assert np.array_equal(s1, s2)
    assert np.std(s1 - uv) == pytest.approx(0.5, rel=0.05)
    rn = measure(uv, "rounded_noisy", sigma_px=0.5, seed=5)
    assert np.all(rn == np.round(rn)) and np.array_equal(rn, np.round(s1))
    assert set(MEASUREMENT_CONDITIONS) == {"exact", "subpixel", "rounded", "rounded_noisy"}
    with pytest.raises(ValueError, match="condition"):
        measure(uv, "blurry")


def test_bad_camera_arguments():
    with pytest.raises(ValueError, match="hfov_deg"):
        Camera(width_px=10, height_px=10, hfov_deg=190)
    with pytest.raises(ValueError, match="width_px"):
        Camera(width_px=1, height_px=10, hfov_deg=50)
    with pytest.raises(ValueError, match="preset"):
        preset("gopro")


def test_preset_of_names_only_the_preset_a_camera_is():
    """What is calibrated per camera is looked up by the preset a camera is: a scaled preset, or one with its size
    or field of view overridden, keeps the preset's name but is not that preset."""
    from vsaa.camera import PRESETS, Camera, preset, preset_of
    from vsaa.scenario import CameraSpec

    for name in PRESETS:
        assert preset_of(preset(name)) == name
        assert preset_of(preset(name, 0.5)) is None
    assert preset_of(CameraSpec(preset="hd1080_50").build()) == "hd1080_50"
    assert preset_of(CameraSpec(preset="hd1080_50", hfov_deg=60.0).build()) is None
    assert preset_of(CameraSpec(preset="wvga_70", width_px=640).build()) is None
    assert preset_of(CameraSpec(preset="wvga_70", cx_px=380.0).build()) == "wvga_70"   # same size and lens
    assert preset_of(Camera(width_px=752, height_px=480, hfov_deg=70.0)) is None   # named 'custom'
    with pytest.raises(TypeError, match="camera"):
        preset_of("wvga_70")
