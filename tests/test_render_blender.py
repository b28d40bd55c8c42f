"""Real Blender renders (tiny): determinism against the fixtures, kill + resume, shards, GPU flag."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fixture_paths import need_fixture as _need

pytest.importorskip("bpy")

from render.engine import render_dataset
from render.reproduce import compare_renders
from vsaa.scenario import load_scenario

pytestmark = pytest.mark.render

ROOT = Path(__file__).parent.parent


def _same_files(a: Path, b: Path, n_frames: int, tables=("groundtruth.csv",)):
    """Byte for byte where the fixture was rendered on this CPU family, else within a re-render's spread
    on another family (render/reproduce.py says what moves and by how much)."""
    r = compare_renders(a, b, n_frames, tables=tables)
    assert r.ok, f"{r.reason} (compared by {r.mode})"


def test_calibration_rerender_is_bit_identical(tmp_path):
    fix = _need("calibration")
    res = render_dataset(load_scenario(ROOT / "datasets/tiny-calibration.toml"), tmp_path / "cal", progress=False)
    assert res.complete and res.rendered == [0]
    _same_files(tmp_path / "cal", fix, 1, tables=("groundtruth.csv", "targets.csv"))


def test_killed_render_resumes_and_shards_equal_one_run(tmp_path):
    """Kill a shard mid-run (SIGKILL), resume it, render the other shard: equal to the one-run fixture."""
    fix = _need("encounter")
    scen = ROOT / "datasets/tiny-encounter.toml"
    out = tmp_path / "enc"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen([sys.executable, "-m", "vsaa.cli", "render", str(scen), "--out", str(out), "--frames",
                          "0:2", "--no-progress"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    try:
        t0 = time.time()
        while not (out / "frames" / "000000.png").exists():
            assert p.poll() is None, "render exited before writing a frame"
            assert time.time() - t0 < 120, "no frame after 120 s"
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGKILL)
    finally:
        p.wait()
    assert not (out / "metadata.json").exists()
    sc = load_scenario(scen)
    r1 = render_dataset(sc, out, frames="0:2", progress=False)
    assert 0 in r1.skipped and 0 not in r1.rendered and not r1.complete
    r2 = render_dataset(sc, out, frames="2:4", progress=False)
    assert r2.rendered == [2, 3] and r2.complete
    _same_files(out, fix, 4)
    from render.check import check_dataset

    assert check_dataset(out).ok
    r3 = render_dataset(sc, out, progress=False)  # complete: nothing to do
    assert r3.rendered == [] and r3.complete


def test_other_scenario_into_same_folder_is_refused(tmp_path):
    out = tmp_path / "x"
    sc = load_scenario(ROOT / "datasets/tiny-calibration.toml")
    render_dataset(sc.with_overrides(camera={"width_px": 160, "height_px": 90}, calibration={"n_targets": 3}),
                   out, progress=False)
    with pytest.raises(ValueError, match="another scenario"):
        render_dataset(sc, out, progress=False)


def test_gpu_device_fails_clearly_without_gpu(tmp_path):
    from render.scene import gpu_devices

    if gpu_devices():
        pytest.skip("a GPU is present")
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", "render", str(ROOT / "datasets/tiny-calibration.toml"),
                        "--out", str(tmp_path / "g"), "--device", "gpu", "--no-progress"],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 2
    assert "Cycles found no GPU" in r.stderr


def test_nishita_sun_agrees_with_sun_lamp_direction():
    """The sky's sun disc lies where SkyOptions.sun_direction_enu (the lamp's direction) points."""
    import numpy as np

    from render.scene import BlenderScene, RenderSettings, SkyOptions
    from vsaa.camera import Camera
    from vsaa.conventions import NED_FROM_ENU, RigidTransform

    sky = SkyOptions(sun_elevation_deg=25.0, sun_azimuth_deg=120.0)
    cam = Camera(width_px=41, height_px=41, hfov_deg=12.0)
    bs = BlenderScene(cam, RenderSettings(samples=1, denoise="none", adaptive_threshold=0.0))
    try:
        bs.add_sky(sky)
        bs.scene.world.node_tree.nodes["Sky Texture"].sun_disc = True
        d_ned = NED_FROM_ENU @ sky.sun_direction_enu()  # optical axis towards the sun
        z = d_ned / np.linalg.norm(d_ned)
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        world_from_cam = RigidTransform(np.stack([x, y, z], 1), [0.0, 0.0, -100.0])
        bs.set_pose(world_from_cam.inverse())
        rgb, _, _ = bs.render()
    finally:
        bs.close()
    lum = rgb.astype(float).sum(-1)
    r, c = np.unravel_index(np.argmax(lum), lum.shape)
    assert abs(r - 20) <= 1 and abs(c - 20) <= 1


def _sky_render(clouds: bool, seed: int = 0):
    """A 64x48 view 35 deg up into the sky, away from the sun (1 sample: the sky is a background)."""
    import numpy as np

    from render.scene import BlenderScene, RenderSettings, SkyOptions
    from vsaa.camera import Camera
    from vsaa.conventions import NED_FROM_ENU, RigidTransform

    sky = SkyOptions(sun_elevation_deg=40.0, sun_azimuth_deg=150.0)
    cam = Camera(width_px=64, height_px=48, hfov_deg=60.0)
    bs = BlenderScene(cam, RenderSettings(samples=1, denoise="none", adaptive_threshold=0.0))
    try:
        bs.add_sky(sky, 300.0, 8000.0, clouds, seed)
        el, az = np.radians(35.0), np.radians(330.0)       # opposite the sun's azimuth
        z = NED_FROM_ENU @ np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        bs.set_pose(RigidTransform(np.stack([x, y, z], 1), [0.0, 0.0, -300.0]).inverse())
        rgb, _, _ = bs.render()
    finally:
        bs.close()
    return rgb.astype(float)


def test_clouds_render_on_bpy5_and_follow_the_seed():
    """``scene.clouds = true`` renders (it raised on bpy 5 until 2026-12-25: the noise node's "W" socket exists
    only once the node is 4-D): white-grey patches over the blue sky, placed by the scenario's seed."""
    import numpy as np

    clear, cloudy, other = _sky_render(False), _sky_render(True, seed=3), _sky_render(True, seed=4)
    blue_excess = lambda im: im[..., 2] - 0.5 * (im[..., 0] + im[..., 1])
    changed = np.abs(cloudy - clear).sum(-1) > 30
    assert 0.05 < changed.mean() < 0.95, changed.mean()         # patches, not a uniform veil or nothing
    assert np.median(blue_excess(cloudy)[changed]) < np.median(blue_excess(clear)[changed]) - 10  # greyer there
    assert np.abs(other - cloudy).sum(-1).mean() > 10          # another seed, other clouds
