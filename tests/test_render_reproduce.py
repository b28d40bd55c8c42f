"""Re-renders on another CPU family: what may move, what may not (render/reproduce.py; no Blender needed)."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from fixture_paths import need_fixture as _need

from render import reproduce as rp
from render.writer import check_dataset_identity, write_static_files

ROOT = Path(__file__).parent.parent


def _last_bits(text: str, rel: float = 4e-16) -> str:
    """The same CSV with every float moved by a few ulps, as another CPU's NumPy kernels move them."""
    import io

    import pandas as pd

    df = pd.read_csv(io.StringIO(text))
    for c in df.columns:
        if df[c].dtype.kind == "f":
            df[c] = df[c] * (1 + rel)
    buf = io.StringIO()
    df.to_csv(buf, index=False, float_format="%.17g", lineterminator="\n")
    return buf.getvalue()


def test_cpu_signature_and_family():
    sig = rp.cpu_signature()
    assert set(sig) == {"machine", "model", "simd"} and sig["machine"]
    assert rp.same_cpu_family(sig, sig)
    assert not rp.same_cpu_family({**sig, "simd": sorted(set(sig["simd"]) ^ {"avx512f"})}, sig)
    assert not rp.same_cpu_family(None, sig)  # a dataset that records no CPU is not known to be ours
    assert not rp.same_cpu_family({"machine": "aarch64", "simd": sig["simd"]}, {**sig, "machine": "x86_64"})


def test_tables_equivalent_allows_last_bits_only():
    text = (_need("encounter") / "groundtruth.csv").read_text()
    moved = _last_bits(text)
    assert moved != text
    assert rp.tables_equivalent(text, moved) == (True, "equal within 1e-09 (last bits differ)")
    same, why = rp.tables_equivalent(text, _last_bits(text, rel=1e-7))  # a real change, ~1e-5 px and more
    assert not same and why.startswith("column 't_s' row 1")  # t = 0 at row 0 stays
    lines = text.splitlines(keepends=True)
    assert not rp.tables_equivalent(text, "".join(lines[:-1]))[0]  # a frame fewer
    assert "columns differ" in rp.tables_equivalent(text, text.replace("range_m", "range_km", 1))[1]
    flipped = text.replace("True,True,True", "True,False,True", 1)
    assert flipped != text and "visible" in rp.tables_equivalent(text, flipped)[1]
    # a float column whose values all print as integers reads back as int64: still compared as numbers
    ints = "frame,elevation_deg\n0,5\n1,5\n"
    assert rp.tables_equivalent("frame,elevation_deg\n0,4.999999999999999\n1,5.0\n", ints)[0]
    assert "elevation_deg" in rp.tables_equivalent("frame,elevation_deg\n0,4.9\n1,5.0\n", ints)[1]
    assert "frame" in rp.tables_equivalent(ints, "frame,elevation_deg\n0,5\n2,5\n")[1]   # integers stay exact


def test_coco_equivalent():
    text = (_need("encounter") / "annotations.coco.json").read_text()
    coco = json.loads(text)
    ann = coco["annotations"][0]
    ann["keypoints"] = [v * (1 + 4e-16) if isinstance(v, float) else v for v in ann["keypoints"]]
    assert rp.coco_equivalent(text, json.dumps(coco))[0]
    ann["keypoints"][0] += 0.01
    same, why = rp.coco_equivalent(text, json.dumps(coco))
    assert not same and "keypoints/0" in why


def test_frames_close_separates_a_cpu_change_from_a_real_one():
    root = _need("encounter")
    img = cv2.imread(str(root / "frames/000001.png"))
    mask = cv2.imread(str(root / "masks/000001.png"), cv2.IMREAD_UNCHANGED)
    rng = np.random.default_rng(0)
    # what another CPU family does, measured: most pixels +-1-2 levels, a few paths tens of levels off
    d = rng.choice([-2, -1, 0, 1, 2], size=img.shape, p=[0.15, 0.2, 0.3, 0.2, 0.15])
    d[rng.random(img.shape) < 5e-4] = 40
    cpu = np.clip(img.astype(int) + d, 0, 255).astype(np.uint8)
    c = rp.frames_close(cpu, img, mask, mask)
    assert c.ok and 0.5 < c.mean_abs_levels < 2.5 and c.mask_differing_px == 0, c
    assert rp.frames_close(root / "frames/000001.png", root / "frames/000001.png").mean_abs_levels == 0.0
    # another render seed's noise (measured: mean 4.8, 99.9th percentile 66 levels)
    seed = np.clip(img.astype(int) + rng.normal(0, 6, img.shape).round(), 0, 255).astype(np.uint8)
    bad = rp.frames_close(seed, img)
    assert not bad.ok and "mean" in bad.reason
    # a one-pixel shift (a pose error) and a different mask (the intruder elsewhere)
    assert not rp.frames_close(np.roll(img, 1, axis=1), img).ok
    m2 = np.roll(mask, 3, axis=0)
    assert "mask pixels differ" in rp.frames_close(img, img, m2, mask).reason
    assert "shapes differ" in rp.frames_close(img[:-1], img).reason
    with pytest.raises(ValueError, match="frame_a"):
        rp.frames_close(root / "nope.png", img)


def test_compare_renders_bytes_on_this_family_tolerance_elsewhere(tmp_path):
    root = _need("encounter")
    ref = tmp_path / "ref"
    shutil.copytree(root, ref)
    meta = json.loads((ref / "metadata.json").read_text())
    new = tmp_path / "new"
    shutil.copytree(root, new)
    (new / "groundtruth.csv").write_text(_last_bits((root / "groundtruth.csv").read_text()))
    # the reference recorded this machine's family: the last-bit difference fails the byte comparison
    meta.setdefault("versions", {})["cpu"] = rp.cpu_signature()
    (ref / "metadata.json").write_text(json.dumps(meta))
    r = rp.compare_renders(new, ref, 4)
    assert not r.ok and r.mode == "bytes" and "groundtruth.csv" in r.reason
    # rendered on another family: the same difference is within tolerance, pixels too
    meta["versions"]["cpu"] = {"machine": "x86_64", "model": "other", "simd": ["avx512f"]}
    (ref / "metadata.json").write_text(json.dumps(meta))
    r = rp.compare_renders(new, ref, 4)
    assert r.ok and r.mode == "tolerance" and r.worst_frame.mean_abs_levels == 0.0
    img = cv2.imread(str(new / "frames/000002.png"))
    cv2.imwrite(str(new / "frames/000002.png"), cv2.GaussianBlur(img, (5, 5), 2))
    r = rp.compare_renders(new, ref, 4)
    assert not r.ok and "frames/000002.png" in r.reason


def test_reused_dataset_keeps_ground_truth_that_differs_in_the_last_bits(tmp_path):
    """Reusing or resuming a dataset written on another CPU family must not rewrite its checksummed ground
    truth (that would break its checksums); a ground truth that really differs is rewritten / refused."""
    from vsaa.scenario import load_scenario, plan_frames

    plan = plan_frames(load_scenario(ROOT / "datasets/tiny-encounter.toml"))
    out = tmp_path / "ds"
    write_static_files(out, plan)
    exact = (out / "groundtruth.csv").read_text()
    elsewhere = _last_bits(exact)
    (out / "groundtruth.csv").write_text(elsewhere)
    check_dataset_identity(out, {}, {}, exact)  # no record but the ground truth: equal up to last bits
    write_static_files(out, plan)
    assert (out / "groundtruth.csv").read_text() == elsewhere  # kept
    other = _last_bits(exact, rel=1e-6)
    (out / "groundtruth.csv").write_text(other)
    with pytest.raises(ValueError, match="another dataset's ground truth"):
        check_dataset_identity(out, {}, {}, exact)
    write_static_files(out, plan)
    assert (out / "groundtruth.csv").read_text() == exact  # rewritten from the plan
