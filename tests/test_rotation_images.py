"""``vsaa rotation-study --dataset``: solvers on real features of a (ray-cast) flyover dataset."""

import json

import numpy as np
import pandas as pd
import pytest
from skimage import data, io

from evaluation.rotation.images import MatchOptions, dataset_pairs, match_features
from vsaa.camera import Camera
from vsaa.cli import main
from vsaa.conventions import BODY_FROM_CAM_FORWARD, body_from_cam_rotation, world_from_body_rotation
from vsaa.dataset import Dataset


def height_m(g):
    return 4.0 * np.sin(g[:, 0] / 16.0) * np.cos(g[:, 1] / 20.0) + 2.0 * np.sin((g[:, 0] + g[:, 1]) / 9.0)


def raycast_flyover(root, n_frames=4):
    """Textured hilly ground seen by a camera pitched 45 deg down, in the SPEC §5 layout.

    Pure numpy: each pixel's ray is intersected with the height field and the texture is sampled
    bilinearly, so the geometry (and so the ground-truth rotation) is exact.
    """
    cam = Camera(width_px=320, height_px=240, hfov_deg=60.0, name="test")
    tex = data.grass().astype(np.float64)  # (512, 512)
    texel_m = 0.1
    mount = body_from_cam_rotation(0.0, np.radians(-45.0), 0.0)
    (root / "frames").mkdir(parents=True)
    rows, poses = [], []
    uu, vv = np.meshgrid(np.arange(cam.width_px, dtype=float), np.arange(cam.height_px, dtype=float))
    rays_c = cam.backproject(np.column_stack([uu.ravel(), vv.ravel()]))
    for f in range(n_frames):
        t = 0.1 * f
        roll, pitch, yaw = np.radians([3.0 + 4.0 * t, 1.0 - 2.0 * t, 10.0 + 5.0 * t])
        pos = np.array([25.0 * t, 1.0 * t, -40.0])
        R_wb = world_from_body_rotation(roll, pitch, yaw)
        R_wc = R_wb @ mount
        rays_w = rays_c @ R_wc.T
        # Hilly ground (a plane would make E two-fold ambiguous and F degenerate): fixed-point
        # intersection of each ray with the height field h(n, e), slopes <= 0.25.
        s = -pos[2] / rays_w[:, 2]
        for _ in range(30):
            g = pos[:2] + s[:, None] * rays_w[:, :2]
            s = (-height_m(g) - pos[2]) / rays_w[:, 2]
        g = pos[:2] + s[:, None] * rays_w[:, :2]
        x, y = g[:, 0] / texel_m, g[:, 1] / texel_m
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = x - x0, y - y0
        T = lambda a, b: tex[np.mod(a, 512), np.mod(b, 512)]
        img = ((1 - fx) * (1 - fy) * T(x0, y0) + fx * (1 - fy) * T(x0 + 1, y0) + (1 - fx) * fy * T(x0, y0 + 1)
               + fx * fy * T(x0 + 1, y0 + 1)).reshape(cam.height_px, cam.width_px)
        io.imsave(root / "frames" / f"{f:06d}.png", np.repeat(img.astype(np.uint8)[..., None], 3, -1),
                  check_contrast=False)
        R_cw = R_wc.T
        poses.append({"R": R_cw.tolist(), "t": (-R_cw @ pos).tolist()})
        rows.append({"frame": f, "t_s": t, "own_n_m": pos[0], "own_e_m": pos[1], "own_d_m": pos[2],
                     "own_roll_deg": np.degrees(roll), "own_pitch_deg": np.degrees(pitch),
                     "own_yaw_deg": np.degrees(yaw)})
    meta = {"kind": "flyover", "dataset_id": "raycast-test", "camera": cam.to_dict(), "cam_from_world": poses}
    (root / "metadata.json").write_text(json.dumps(meta))
    pd.DataFrame(rows).to_csv(root / "groundtruth.csv", index=False)
    return cam


@pytest.fixture(scope="module")
def flyover(tmp_path_factory):
    root = tmp_path_factory.mktemp("flyover")
    cam = raycast_flyover(root)
    return root, cam


def test_matching_finds_many_correspondences(flyover):
    root, _ = flyover
    ds = Dataset.open(root)
    import cv2

    from evaluation.rotation.images import detect
    f = [detect(cv2.cvtColor(ds.read_frame(i), cv2.COLOR_RGB2GRAY), MatchOptions()) for i in (0, 1)]
    uv1, _uv2 = match_features(f[0], f[1], MatchOptions())
    assert len(uv1) > 100


def test_solvers_on_real_features(flyover):
    root, cam = flyover
    pairs = dataset_pairs(Dataset.open(root), steps=(1,), solvers=("five_point", "mlesac", "eight_point"))
    assert len(pairs) == 3 * 3 and pairs["ok"].all()
    med = pairs.groupby("solver")["rotation_err_deg"].median()
    # SIFT on a bilinear texture, 2.5 m baseline at ~60 m: the robust solvers stay below a pixel, the
    # plain 8-point (no outlier rejection) does not.
    assert med["five_point"] < 0.5 * cam.cpar_deg_per_px
    assert med["mlesac"] < cam.cpar_deg_per_px
    assert med["eight_point"] > 2 * med["mlesac"]
    five = pairs[pairs["solver"] == "five_point"]
    body = five[["roll_err_deg", "pitch_err_deg", "yaw_err_deg"]].abs().max(axis=1)
    # Body-frame Euler errors (45 deg mount) are bounded by the rotation error itself.
    assert np.all(body <= 1.01 * five["rotation_err_deg"] + 1e-9)
    assert not np.allclose(BODY_FROM_CAM_FORWARD, Dataset.open(root).cam_from_world(0).R)


def test_dataset_cli(flyover, tmp_path):
    root, _ = flyover
    out = tmp_path / "out"
    assert main(["rotation-study", "--dataset", str(root), "--out", str(out), "--detector", "orb",
                 "--dataset-steps", "1", "-q"]) == 0
    text = (out / "dataset.md").read_text()
    assert "orb" in text and "five_point" in text
    s = pd.read_csv(out / "summary.csv")
    assert set(s["solver"]) >= {"five_point", "mlesac", "homography"}
    with pytest.raises(ValueError, match="detector"):
        MatchOptions(detector="surf")
