"""Renderer pieces that need no Blender: assets, camera parameters, camera model, writer helpers."""

import numpy as np
import pytest

from assets.cessna172 import CessnaDimensions, build_cessna172, wingtip_points_body_m
from assets.terrain import TerrainOptions, build_heightfield, build_landcover_texture, scatter_objects
from render.camera_params import blender_camera_params
from render.engine import RenderOverrides, apply_overrides, parse_frame_range
from render.postprocess import CameraModel, apply_camera_model, linear_to_srgb, srgb_to_linear
from vsaa.aircraft import CESSNA172
from vsaa.camera import Camera, preset


def test_cessna_dimensions_match_spec():
    m = build_cessna172()
    ext = m.vertices.max(0) - m.vertices.min(0)
    np.testing.assert_allclose(ext, [8.28, 11.0, 2.72], atol=1e-9)
    assert len(m.faces) == len(m.material_ids) > 300
    assert set(np.unique(m.material_ids)) == {0, 1, 2, 3, 4}  # paint, stripe, glass, prop, tyres


def test_wingtips_are_the_outermost_mesh_points_at_mid_chord():
    m = build_cessna172()
    tips = wingtip_points_body_m()
    np.testing.assert_allclose(tips, CESSNA172.wingtips_body_m(), atol=1e-12)
    for tip, sign in zip(tips, (-1, 1)):
        cap = m.vertices[np.isclose(m.vertices[:, 1], sign * 5.5)]
        assert len(cap) >= 8
        # outermost: no vertex beyond the tip's y; mid-chord and mid-thickness of the tip cap
        assert (m.vertices[:, 1] * sign).max() == pytest.approx(5.5)
        np.testing.assert_allclose([cap[:, 0].min() + cap[:, 0].max(), cap[:, 2].min() + cap[:, 2].max()],
                                   [2 * tip[0], 2 * tip[2]], atol=1e-9)
    # dihedral: tips higher (more negative z) than the root by 5.5 tan(1.7 deg)
    assert tips[0, 2] - CESSNA172.wing_root_z_m == pytest.approx(-5.5 * np.tan(np.radians(1.7)))


def test_cessna_rejects_bad_options():
    with pytest.raises(ValueError, match="wing_thickness_root_m"):
        CessnaDimensions(wing_thickness_root_m=-1.0)


def test_terrain_heightfield_and_texture():
    opts = TerrainOptions(size_m=2000.0, spacing_m=40.0, texture_px=256)
    hf = build_heightfield(opts, seed=3)
    assert hf.height_m.shape == (51, 51)
    i0 = np.argmin(np.abs(hf.north_m)), np.argmin(np.abs(hf.east_m))
    assert abs(hf.height_m[i0]) < 1e-6  # ground at the origin is height 0
    assert 5.0 < np.ptp(hf.height_m) < 900.0  # real relief from the DEM
    # border blended flat to edge_height_m
    assert np.allclose(hf.height_m[0], hf.edge_height_m, atol=1e-6)
    hf2 = build_heightfield(opts, seed=3)
    np.testing.assert_array_equal(hf.height_m, hf2.height_m)
    tex = build_landcover_texture(hf, opts, seed=3)
    assert tex.shape == (256, 256, 3) and tex.dtype == np.float32
    assert 0.0 <= tex.min() and tex.max() <= 1.0 and tex.std() > 0.03
    sc = scatter_objects(hf, n_trees=20, n_buildings=5, seed=1)
    assert (sc.kind == 0).sum() == 20 and (sc.kind == 1).sum() == 5
    with pytest.raises(ValueError, match="size_m"):
        TerrainOptions(size_m=1e6)


@pytest.mark.parametrize("cam", [preset("hd1080_50"), preset("wvga_70"), preset("hd1080_50", 0.25),
                                 Camera(width_px=640, height_px=360, hfov_deg=50.0, cx_px=300.25, cy_px=190.75)])
def test_blender_camera_params_reproduce_K(cam):
    p = blender_camera_params(cam)
    assert p.sensor_fit == "HORIZONTAL"
    # fx from lens and sensor width; principal point from the shifts (Blender: shift in units of width)
    assert p.lens_mm * cam.width_px / p.sensor_width_mm == pytest.approx(cam.fx_px, rel=1e-12)
    assert (cam.width_px - 1) / 2 - p.shift_x * cam.width_px == pytest.approx(cam.cx, abs=1e-9)
    assert (cam.height_px - 1) / 2 + p.shift_y * cam.width_px == pytest.approx(cam.cy, abs=1e-9)


def test_blender_camera_rejects_non_square_pixels():
    with pytest.raises(ValueError, match="fy_px"):
        blender_camera_params(Camera(width_px=640, height_px=480, hfov_deg=60.0, fy_px=500.0))


def test_camera_model_is_seeded_and_physical():
    rgb16 = np.full((40, 60, 3), 30000, np.uint16)
    m = CameraModel(vignetting=0.3, full_well_e=2000.0, read_noise_e=3.0)
    a = apply_camera_model(rgb16, None, m, np.random.default_rng(5))
    b = apply_camera_model(rgb16, None, m, np.random.default_rng(5))
    c = apply_camera_model(rgb16, None, m, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # vignetting: corners darker than the centre; noise: non-zero spread in a flat patch
    assert a[:3, :3].mean() < a[18:22, 28:32].mean() - 5
    assert a[15:25, 25:35].std() > 0.5
    off = apply_camera_model(rgb16, None, CameraModel(enabled=False), np.random.default_rng(0))
    assert np.all(off == round(30000 / 65535 * 255))
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)
    with pytest.raises(ValueError, match="jpeg_quality"):
        CameraModel(jpeg_quality=101)


def test_frame_range_and_overrides():
    assert parse_frame_range("2:5", 10) == range(2, 5)
    assert parse_frame_range(":3", 10) == range(3)
    assert parse_frame_range(None, 4) == range(4)
    for bad in ("5", "3:2", "0:11", "a:b"):
        with pytest.raises(ValueError, match="--frames"):
            parse_frame_range(bad, 10)
    from vsaa.scenario import load_scenario

    sc = load_scenario("datasets/tiny-encounter.toml")
    s2 = apply_overrides(sc, RenderOverrides(samples=2, resolution_scale=2.0, seed=5, device="cpu"))
    assert s2.render.samples == 2 and s2.camera.scale == pytest.approx(0.5) and s2.seed == 5
    with pytest.raises(ValueError, match="--resolution-scale"):
        apply_overrides(sc, RenderOverrides(resolution_scale=-1.0))


def test_check_module_does_not_import_bpy():
    import subprocess
    import sys

    code = ("import sys, render.check, render.cli, render.writer, render.postprocess, render.camera_params;"
            "sys.exit(1 if 'bpy' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
