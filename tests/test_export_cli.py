"""``vsaa export``: one-line errors, no silent overwrite, no half-written output."""

import json
import shutil
from pathlib import Path

import pytest

from vsaa.cli import main

FIX = Path(__file__).parent / "fixtures"


def _copy(name, tmp_path):
    src = FIX / name
    if not (src / "metadata.json").is_file():
        pytest.skip(f"fixture {name} not rendered")
    dst = tmp_path / name
    shutil.copytree(src, dst)
    return dst


def _err_line(capsys):
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.parametrize("fmt,rel", [("coco", "exports/coco.json"), ("aot", "exports/aot/ImageSets/groundtruth.json"),
                                     ("yolo", "exports/yolo/data.yaml")])
def test_default_out_beside_the_data_and_no_silent_overwrite(fmt, rel, tmp_path, capsys):
    root = _copy("encounter", tmp_path)
    assert main(["export", str(root), "--format", fmt]) == 0
    target = root / rel
    assert target.is_file()
    before = target.read_bytes()
    assert main(["export", str(root), "--format", fmt]) == 2
    err = _err_line(capsys)
    assert "exists" in err and "--force" in err
    assert target.read_bytes() == before
    assert main(["export", str(root), "--format", fmt, "--force"]) == 0
    assert target.read_bytes() == before  # deterministic
    assert not [p for p in (root / "exports").iterdir() if p.name.startswith(".")]  # no temp left
    from render.writer import checksum_paths

    assert not any(p.startswith("exports/") for p in checksum_paths(root))  # beside, not inside, the data


def test_dataset_without_masks_is_refused(tmp_path, capsys):
    root = _copy("encounter", tmp_path)
    shutil.rmtree(root / "masks")
    for fmt in ("coco", "aot", "yolo"):
        assert main(["export", str(root), "--format", fmt, "--out", str(tmp_path / f"o-{fmt}")]) == 2
        assert "masks/ is missing" in _err_line(capsys)
        assert not (tmp_path / f"o-{fmt}").exists()


def test_missing_frames_are_refused(tmp_path, capsys):
    root = _copy("encounter", tmp_path)
    (root / "frames" / "000002.png").unlink()
    (root / "masks" / "000003.png").unlink()
    assert main(["export", str(root), "--format", "aot", "--out", str(tmp_path / "o")]) == 2
    err = _err_line(capsys)
    assert "1 of 4 files missing in frames/ (000002.png)" in err and "vsaa render" in err
    assert not (tmp_path / "o").exists()


def test_calibration_and_non_datasets_are_refused(tmp_path, capsys):
    root = _copy("calibration", tmp_path)
    assert main(["export", str(root), "--format", "coco", "--out", str(tmp_path / "c.json")]) == 2
    assert "calibration" in _err_line(capsys)
    assert main(["export", str(tmp_path / "nothing"), "--format", "coco"]) == 2
    assert "not a dataset folder" in _err_line(capsys)


def test_failure_midway_keeps_the_old_output(tmp_path, monkeypatch, capsys):
    root = _copy("encounter", tmp_path)
    out = tmp_path / "y"
    assert main(["export", str(root), "--format", "yolo", "--out", str(out)]) == 0
    old = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    import vsaa.export.api as ex

    real = ex.write_yolo

    def dying(src, tmp, final, copy_images=False):
        real(src, tmp, final, copy_images=copy_images)
        raise KeyboardInterrupt  # e.g. Ctrl+C after the folder was filled

    monkeypatch.setattr(ex, "write_yolo", dying)
    assert main(["export", str(root), "--format", "yolo", "--out", str(out), "--force"]) == 130
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["encounter", "y"]  # no temporary folder left


def test_coco_output_over_a_folder_is_refused(tmp_path, capsys):
    root = _copy("encounter", tmp_path)
    (tmp_path / "d").mkdir()
    assert main(["export", str(root), "--format", "coco", "--out", str(tmp_path / "d"), "--force"]) == 2
    assert "is a folder" in _err_line(capsys)
    assert main(["export", str(root), "--format", "coco", "--out", str(tmp_path / "x.json")]) == 0
    assert json.loads((tmp_path / "x.json").read_text())["annotations"]
    assert "4 intruder annotations over 4 frames" in capsys.readouterr().out
