"""Two-pass frames (issue 15): the intruder's region from the ground truth, and masks/ground truth equal
to a single-pass render at the region's settings (one tiny real render each)."""

import numpy as np
import pytest

from render.sampling import Region, intruder_region
from vsaa.scenario import load_scenario, parse_scenario, plan_frames

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
BOX = np.array([[-6.0, -5.7, -1.3], [2.1, 5.7, 1.5]])  # c172p-like body box, metres


def _tiny():
    return load_scenario(ROOT / "datasets" / "tiny-encounter.toml")


def test_region_holds_the_projected_wingtips_and_margin():
    sc = _tiny()
    plan = plan_frames(sc)
    for i in range(plan.n_frames):
        r = intruder_region(plan.camera, plan.cam_from_world[i], plan.intruder_world_from_body[i], BOX, margin_px=8)
        assert r.ok and not r.full and r.n_px < 0.1 * r.width_px * r.height_px
        tips = plan.camera.project_world(plan.intruder_world_from_body[i].apply(
            sc.intruder.aircraft().wingtips_body_m()), plan.cam_from_world[i]).uv
        assert np.all(tips[:, 0] >= r.x0 + 8 - 0.5) and np.all(tips[:, 0] <= r.x1 - 8 - 0.5)
        assert np.all(tips[:, 1] >= r.y0 + 8 - 0.5) and np.all(tips[:, 1] <= r.y1 - 8 - 0.5)
        r0 = intruder_region(plan.camera, plan.cam_from_world[i], plan.intruder_world_from_body[i], BOX, margin_px=0)
        assert (r.x0, r.y0) == (max(0, r0.x0 - 8), max(0, r0.y0 - 8))


def test_region_behind_camera_is_whole_frame_and_outside_is_not_ok():
    from vsaa.conventions import RigidTransform

    cam = plan_frames(_tiny()).camera
    eye = RigidTransform(np.eye(3), np.zeros(3))
    behind = intruder_region(cam, eye, RigidTransform(np.eye(3), [0.0, 0.0, 1.0]), BOX)  # straddles z = 0
    assert behind.ok and behind.full and "behind" in behind.reason
    aside = intruder_region(cam, eye, RigidTransform(np.eye(3), [5000.0, 0.0, 100.0]), BOX)
    assert not aside.ok and aside.n_px == 0 and "outside" in aside.reason
    small = intruder_region(cam, eye, RigidTransform(np.eye(3), [0.0, 0.0, 5000.0]), BOX, margin_px=0,
                            min_size_px=16)
    assert small.x1 - small.x0 == 16 and small.y1 - small.y0 == 16


@pytest.mark.parametrize("kw, match", [({"body_box_m": np.zeros((3, 3))}, "body_box_m"),
                                       ({"body_box_m": BOX[::-1]}, "body_box_m"),
                                       ({"margin_px": -1.0}, "margin_px"), ({"margin_px": np.nan}, "margin_px")])
def test_region_rejects_bad_input(kw, match):
    plan = plan_frames(_tiny())
    args = {"body_box_m": BOX, "margin_px": 8.0, **kw}
    with pytest.raises(ValueError, match=match):
        intruder_region(plan.camera, plan.cam_from_world[0], plan.intruder_world_from_body[0], **args)


def test_region_slices():
    r = Region(3, 5, 10, 9, 20, 12)
    a = np.zeros((12, 20))
    a[r.slices] = 1
    assert a.sum() == r.n_px == 28 and not r.full


def test_scenario_render_strategy_is_validated():
    base = {"kind": "encounter", "render": {"strategy": "tiles"}}
    with pytest.raises(ValueError, match="strategy"):
        parse_scenario(base, source="t")
    with pytest.raises(ValueError, match="region_samples"):
        parse_scenario({"kind": "encounter", "render": {"region_samples": 0}}, source="t")
    with pytest.raises(ValueError, match="region_margin"):
        parse_scenario({"kind": "encounter", "render": {"region_margin": 3}}, source="t")
    sc = parse_scenario({"kind": "encounter", "render": {"strategy": "two_pass"}}, source="t")
    from render.engine import renderer_settings

    st = renderer_settings(sc)
    assert st["strategy"] == "two_pass" and st["region_samples"] == 16 and st["region_denoise"] == "fast"
    assert "strategy" not in renderer_settings(parse_scenario({"kind": "encounter"}, source="t"))


def test_denoise_fast_prefilter_is_accepted_and_sets_the_guides_prefilter():
    bpy = pytest.importorskip("bpy")
    from render.engine import renderer_settings
    from render.sampling import PassSettings, validate_sampling
    from render.settings import apply_pass_sampling

    sc = parse_scenario({"kind": "encounter", "render": {"strategy": "two_pass", "denoise": "fast_prefilter",
                                                         "region_denoise": "fast_prefilter"}}, source="t")
    st = renderer_settings(sc)
    assert st["denoise"] == "fast_prefilter" and st["region_denoise"] == "fast_prefilter"
    assert PassSettings(1, 0.0, "fast_prefilter").denoise == "fast_prefilter"
    with pytest.raises(ValueError, match="denoise.*fast_prefilter"):
        validate_sampling(2, 0.0, "prefilter")
    with pytest.raises(ValueError, match="denoise"):
        parse_scenario({"kind": "encounter", "render": {"denoise": "prefilter"}}, source="t")
    c = bpy.data.scenes.new("t_denoise").cycles
    for mode, quality, prefilter in (("fast", "FAST", "NONE"), ("fast_prefilter", "FAST", "FAST"),
                                     ("accurate", "HIGH", "ACCURATE")):
        apply_pass_sampling(c, 2, 0.0, mode)
        assert c.use_denoising and (c.denoising_quality, c.denoising_prefilter) == (quality, prefilter), mode
        assert c.denoising_input_passes == "RGB_ALBEDO_NORMAL"
    apply_pass_sampling(c, 2, 0.0, "none")
    assert not c.use_denoising


@pytest.mark.render
def test_two_pass_mask_and_groundtruth_equal_single_pass(tmp_path):
    """Frame 1 of the tiny encounter at 240x135: two-pass (1 spp background + denoiser, 2 spp region) vs one
    pass at the region's settings: masks byte-equal, ground truth equal, rendered region pixels equal."""
    pytest.importorskip("bpy")
    import cv2

    from render.engine import render_dataset

    # camera model off: its Poisson noise draws a data-dependent amount from the generator, so a changed
    # background would shift the noise inside the region too
    base = _tiny().with_overrides(camera={"scale": 0.125}, frames={"count": 2}, postprocess={"enabled": False})
    single = base.with_overrides(render={"samples": 2, "adaptive_sampling": False, "denoise": "none"})
    two = base.with_overrides(render={"samples": 1, "adaptive_sampling": False, "denoise": "fast",
                                      "strategy": "two_pass", "region_samples": 2, "region_denoise": "none"})
    a, b = tmp_path / "single", tmp_path / "two"
    render_dataset(single, a, frames="1:2", progress=False)
    render_dataset(two, b, frames="1:2", progress=False)
    ma = cv2.imread(str(a / "masks" / "000001.png"), cv2.IMREAD_UNCHANGED)
    mb = cv2.imread(str(b / "masks" / "000001.png"), cv2.IMREAD_UNCHANGED)
    assert ma.max() == 255 and np.array_equal(ma, mb)
    assert (a / "groundtruth.csv").read_bytes() == (b / "groundtruth.csv").read_bytes()
    plan = plan_frames(two)
    r = intruder_region(plan.camera, plan.cam_from_world[1], plan.intruder_world_from_body[1], BOX,
                        margin_px=two.render.region_margin_px)
    fa = cv2.imread(str(a / "frames" / "000001.png"), cv2.IMREAD_UNCHANGED)
    fb = cv2.imread(str(b / "frames" / "000001.png"), cv2.IMREAD_UNCHANGED)
    inner = (slice(r.y0 + 2, r.y1 - 2), slice(r.x0 + 2, r.x1 - 2))  # BOX approximates the mesh's box
    assert np.array_equal(fa[inner], fb[inner])
    assert not np.array_equal(fa, fb)  # the background did change
