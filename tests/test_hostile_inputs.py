"""Hostile inputs, per command (issue 16): every malformed file a user can produce is exit code 2 with a
one-line message naming the file and the field, no traceback, and no existing file changed.

Each case builds its inputs in ``tmp_path`` (a copy of the committed 4-frame encounter fixture where a
dataset is needed), hashes every file there, runs the command and compares the hashes afterwards. The
bulk runs ``vsaa.cli.main`` in this process (fast); ``test_entry_point_*`` runs one case per command
as a real ``python -m vsaa.cli`` process.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vsaa.cli import main

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures" / "encounter"
TINY = ROOT / "datasets" / "tiny-encounter.toml"
PNG = (FIX / "frames" / "000000.png").read_bytes()


# ------------------------------------------------------------------------------------------------
def _hashes(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _dataset(tmp_path: Path) -> Path:
    ds = tmp_path / "ds"
    shutil.copytree(FIX, ds)
    return ds


def _run(argv, capsys):
    """Run the CLI in-process; returns (exit code, stderr lines)."""
    for h in list(logging.root.handlers):  # basicConfig binds to the stderr of the moment (capsys's)
        logging.root.removeHandler(h)
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return rc, [ln for ln in err.splitlines() if ln.strip()]


def _expect_refusal(tmp_path, capsys, argv, *needles):
    before = _hashes(tmp_path)
    rc, lines = _run(argv, capsys)
    after = _hashes(tmp_path)
    assert rc == 2, (rc, lines)
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    for n in needles:
        assert str(n) in lines[0], (n, lines[0])
    assert after == before, "an existing file changed or a file was added"
    return lines[0]


def _scenario(tmp_path, text: str | bytes, name="bad.toml") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


BASE = 'kind = "encounter"\nname = "h"\n[frames]\ncount = 2\n'

# (id, TOML text or bytes, field named in the message)
BAD_SCENARIOS = [
    ("binary", PNG[:200], "UTF-8"),
    ("not-toml", 'kind = "encounter\n', "not valid TOML"),
    ("empty", "", "kind"),
    ("unknown-key", BASE + "[own]\nspeedd_mps = 3\n", "own.speedd_mps"),
    ("nan", BASE + "[own]\nstart_n_m = nan\n", "own.start_n_m"),
    ("inf", BASE + "[intruder]\njitter_tau_s = inf\n", "intruder.jitter_tau_s"),
    ("huge", BASE + "[own]\nstart_e_m = 1e300\n", "own.start_e_m"),
    ("bool-as-number", BASE + "[own]\nspeed_mps = true\n", "own.speed_mps"),
    ("string-as-number", BASE + '[own]\nspeed_mps = "25"\n', "own.speed_mps"),
    ("number-as-bool", BASE + "[scene]\nclouds = 1\n", "scene.clouds"),
    ("int-fraction", BASE.replace("count = 2", "count = 2.5"), "frames.count"),
    ("negative", BASE + "[render]\nsamples = -4\n", "render.samples"),
    ("cx-nan", BASE + "[camera]\ncx_px = nan\n", "camera.cx_px"),
    ("cx-outside", BASE + "[camera]\ncx_px = 5000.0\n", "cx_px"),
    ("size-after-scale", BASE + "[camera]\nwidth_px = 16384\nheight_px = 16384\nscale = 4.0\n", "width_px"),
    ("terrain-offset", BASE + "[scene]\nterrain_offset_n_m = 1e12\n", "scene.terrain_offset_n_m"),
    ("time-constant", BASE + "[own]\nturbulence_tau_s = 1e9\n", "own.turbulence_tau_s"),
    ("cpa-time", BASE + "[intruder.cpa]\nt_cpa_s = 1e300\nmiss_distance_m = 10.0\n", "intruder.cpa.t_cpa_s"),
    ("noise", BASE + "[postprocess]\nread_noise_e = inf\n", "postprocess.read_noise_e"),
    ("sweep-list", 'kind = "sweep"\n[sweep]\nalpha_deg = [10.0, nan]\n', "sweep.alpha_deg"),
    ("wrong-table", BASE + "own = 3\n", "own"),
]


# ------------------------------------------------------------------------------------------------
# vsaa scenario
@pytest.mark.parametrize("case,text,field", BAD_SCENARIOS, ids=[c[0] for c in BAD_SCENARIOS])
def test_scenario_bad_file(tmp_path, capsys, case, text, field):
    p = _scenario(tmp_path, text)
    msg = _expect_refusal(tmp_path, capsys, ["scenario", p], p, field)
    if case in ("nan", "inf", "huge", "time-constant", "cpa-time", "terrain-offset"):
        assert "expected" in msg and ("<=" in msg or "finite" in msg), msg  # the bound is in the message


def test_scenario_messages_name_value_and_bound(tmp_path, capsys):
    p = _scenario(tmp_path, BASE + "[intruder.cpa]\nt_cpa_s = 1e300\nmiss_distance_m = 10.0\n")
    msg = _expect_refusal(tmp_path, capsys, ["scenario", p])
    assert "1e+300" in msg and "<= 3600" in msg, msg
    p = _scenario(tmp_path, BASE + "[camera]\nwidth_px = 16384\nscale = 4.0\n", "b.toml")
    msg = _expect_refusal(tmp_path, capsys, ["scenario", p])
    assert "65536" in msg and "16384" in msg, msg


@pytest.mark.parametrize("where", ["folder", "under-file"])
def test_scenario_bad_out(tmp_path, capsys, where):
    (tmp_path / "afile").write_text("x")
    out = tmp_path if where == "folder" else tmp_path / "afile" / "s.toml"
    _expect_refusal(tmp_path, capsys, ["scenario", TINY, "--out", out], "--out", out)


# ------------------------------------------------------------------------------------------------
# vsaa render (everything here is refused before Blender starts)
@pytest.mark.parametrize("case,text,field", [c for c in BAD_SCENARIOS if c[0] in (
    "binary", "nan", "cx-nan", "size-after-scale", "bool-as-number", "cpa-time")], ids=lambda c: str(c)[:20])
def test_render_bad_scenario(tmp_path, capsys, case, text, field):
    p = _scenario(tmp_path, text)
    _expect_refusal(tmp_path, capsys, ["render", p, "--out", tmp_path / "out", "--no-progress"], p, field)
    assert not (tmp_path / "out").exists()


def _fixture_toml(tmp_path) -> Path:
    """The scenario the fixture records, as a TOML file (only the options under test then differ)."""
    import tomli_w

    from vsaa.commands import _drop_none

    p = tmp_path / "fixture.toml"
    p.write_text(tomli_w.dumps(_drop_none(json.loads((FIX / "metadata.json").read_text())["scenario"])))
    return p


def test_render_into_another_dataset_copied_without_manifest(tmp_path, capsys):
    ds = _dataset(tmp_path)
    (ds / "render_manifest.json").unlink()
    scen = _fixture_toml(tmp_path)
    rec = json.loads((ds / "metadata.json").read_text())["scenario"]
    seed, samples = rec["seed"] + 1, rec["render"]["samples"] + 1
    _expect_refusal(tmp_path, capsys, ["render", scen, "--out", ds, "--seed", seed, "--no-progress"],
                    ds, "metadata.json", f"seed: recorded {rec['seed']}, this run {seed}")
    _expect_refusal(tmp_path, capsys, ["render", scen, "--out", ds, "--samples", samples, "--no-progress"],
                    "metadata.json", f"render.samples: recorded {rec['render']['samples']}, this run {samples}")


@pytest.mark.parametrize("damage", ["truncated", "binary", "list", "no-scenario"])
def test_render_into_folder_with_corrupt_metadata(tmp_path, capsys, damage):
    ds = _dataset(tmp_path)
    (ds / "render_manifest.json").unlink()
    meta = ds / "metadata.json"
    text = meta.read_text()
    meta.write_bytes({"truncated": text[:100].encode(), "binary": PNG[:64], "list": b"[1, 2]",
                      "no-scenario": json.dumps({**json.loads(text), "scenario": None}).encode()}[damage])
    _expect_refusal(tmp_path, capsys, ["render", _fixture_toml(tmp_path), "--out", ds, "--no-progress"], meta)


def test_render_into_folder_with_frames_of_unknown_origin(tmp_path, capsys):
    ds = _dataset(tmp_path)
    for f in ("render_manifest.json", "metadata.json"):
        (ds / f).unlink()
    _expect_refusal(tmp_path, capsys, ["render", TINY, "--out", ds, "--no-progress"], ds, "frames/000000.png")


def test_render_into_folder_with_another_groundtruth(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    shutil.copy(FIX / "groundtruth.csv", out / "groundtruth.csv")
    _expect_refusal(tmp_path, capsys, ["render", TINY, "--out", out, "--seed", "5", "--no-progress"],
                    out / "groundtruth.csv")


@pytest.mark.parametrize("where", ["file", "under-file"])
def test_render_bad_out(tmp_path, capsys, where):
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" if where == "file" else tmp_path / "afile" / "ds"
    _expect_refusal(tmp_path, capsys, ["render", TINY, "--out", out, "--no-progress"], "afile")


def test_render_bad_frames_option(tmp_path, capsys):
    _expect_refusal(tmp_path, capsys, ["render", TINY, "--out", tmp_path / "o", "--frames", "3:x",
                                       "--no-progress"], "--frames")


# ------------------------------------------------------------------------------------------------
# vsaa check
def _damage_metadata(ds: Path, damage: str) -> Path:
    meta = ds / "metadata.json"
    text = meta.read_text()
    d = json.loads(text)
    meta.write_bytes({
        "truncated": text[: len(text) // 2].encode(),
        "binary": PNG[:300],
        "empty": b"",
        "list": b"[]",
        "checksums": json.dumps({**d, "checksums": "none"}).encode(),
        "camera": json.dumps({**d, "camera": {**d["camera"], "width_px": "wide"}}).encode(),
    }[damage])
    return meta


@pytest.mark.parametrize("damage", ["truncated", "binary", "empty", "list", "checksums"])
def test_check_corrupt_metadata(tmp_path, capsys, damage):
    ds = _dataset(tmp_path)
    meta = _damage_metadata(ds, damage)
    _expect_refusal(tmp_path, capsys, ["check", ds], meta)


@pytest.mark.parametrize("damage,field", [("empty", "empty"), ("binary", "binary"),
                                          ("text-frame", "column frame"), ("no-frame-col", "frame")])
def test_check_corrupt_groundtruth(tmp_path, capsys, damage, field):
    ds = _dataset(tmp_path)
    gt = ds / "groundtruth.csv"
    lines = gt.read_text().splitlines(keepends=True)
    gt.write_bytes({"empty": b"", "binary": PNG[:500],
                    "text-frame": "".join(lines[:2] + ["x" + lines[2][1:]] + lines[3:]).encode(),
                    "no-frame-col": "".join(["fram" + lines[0][5:]] + lines[1:]).encode()}[damage])
    _expect_refusal(tmp_path, capsys, ["check", ds], gt, field)


# ------------------------------------------------------------------------------------------------
# vsaa wingtips
@pytest.mark.parametrize("damage", ["truncated", "text", "empty"])
def test_wingtips_corrupt_frame_png(tmp_path, capsys, damage):
    ds = _dataset(tmp_path)
    f = ds / "frames" / "000002.png"
    f.write_bytes({"truncated": PNG[: len(PNG) // 3], "text": b"not a png\n", "empty": b""}[damage])
    _expect_refusal(tmp_path, capsys, ["wingtips", ds, "--out", tmp_path / "w.csv"], f)
    assert not (tmp_path / "w.csv").exists()


@pytest.mark.parametrize("damage", ["truncated", "binary", "camera"])
def test_wingtips_corrupt_metadata(tmp_path, capsys, damage):
    ds = _dataset(tmp_path)
    meta = _damage_metadata(ds, damage)
    _expect_refusal(tmp_path, capsys, ["wingtips", ds, "--out", tmp_path / "w.csv"], meta,
                    *(["camera.width_px"] if damage == "camera" else []))


def test_wingtips_empty_groundtruth(tmp_path, capsys):
    ds = _dataset(tmp_path)
    (ds / "groundtruth.csv").write_bytes(b"")
    _expect_refusal(tmp_path, capsys, ["wingtips", ds, "--out", tmp_path / "w.csv"], ds / "groundtruth.csv")


@pytest.mark.parametrize("where", ["folder", "under-file", "existing-folder-name"])
def test_wingtips_bad_out(tmp_path, capsys, where):
    ds = _dataset(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "w.csv").mkdir()
    out = {"folder": tmp_path, "under-file": tmp_path / "afile" / "w.csv",
           "existing-folder-name": tmp_path / "w.csv"}[where]
    _expect_refusal(tmp_path, capsys, ["wingtips", ds, "--out", out], "--out", out)
    assert ds.exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_wingtips_unwritable_out(tmp_path, capsys):
    ds = _dataset(tmp_path)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        _expect_refusal(tmp_path, capsys, ["wingtips", ds, "--out", ro / "w.csv"], "--out", ro)
    finally:
        ro.chmod(0o700)


# ------------------------------------------------------------------------------------------------
# vsaa direction
WINGTIPS_HEADER = "frame,left_u,left_v,right_u,right_v,centroid_u,centroid_v,span_px,ok,reason\n"
WT_ROW = "{f},200.0,60.0,260.0,58.0,230.0,59.0,60.0,True,ok\n"
LABEL_HEADER = "frame,left_u,left_v,right_u,right_v,left_visible,right_visible,annotator,seconds_spent,labelled_at\n"

BAD_TIPS = [
    ("empty", b"", "empty"),
    ("binary", PNG[:400], "binary"),
    ("header-only-unknown", b"a,b,c\n1,2,3\n", "neither"),
    ("text-in-u", (WINGTIPS_HEADER + WT_ROW.format(f=0) + WT_ROW.format(f=1).replace("200.0", "abc")).encode(),
     "row 3, column left_u"),
    ("inf-in-v", (WINGTIPS_HEADER + WT_ROW.format(f=0).replace("60.0,260", "inf,260")).encode(), "column left_v"),
    ("text-frame", (WINGTIPS_HEADER + WT_ROW.format(f="x")).encode(), "column frame"),
    ("torn-row", (WINGTIPS_HEADER + WT_ROW.format(f=0) + "1,2,3,4,5,6,7,8,9,10,11,12\n").encode(), "w.csv"),
    ("label-text", (LABEL_HEADER + "0,abc,60,260,58,1,1,ann,3,t\n").encode(), "column left_u"),
    ("label-frame", (LABEL_HEADER + "-1,200,60,260,58,1,1,ann,3,t\n").encode(), "column frame"),
]


@pytest.mark.parametrize("case,data,field", BAD_TIPS, ids=[c[0] for c in BAD_TIPS])
def test_direction_bad_wingtips_csv(tmp_path, capsys, case, data, field):
    ds = _dataset(tmp_path)
    w = tmp_path / "w.csv"
    w.write_bytes(data)
    _expect_refusal(tmp_path, capsys, ["direction", ds, "--wingtips", w, "--out", tmp_path / "d.csv"], w, field)


@pytest.mark.parametrize("where", ["folder", "under-file"])
def test_direction_bad_out(tmp_path, capsys, where):
    ds = _dataset(tmp_path)
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "ds" if where == "folder" else tmp_path / "afile" / "d.csv"
    _expect_refusal(tmp_path, capsys, ["direction", ds, "--out", out], "--out", out)


def test_direction_corrupt_metadata(tmp_path, capsys):
    ds = _dataset(tmp_path)
    meta = _damage_metadata(ds, "binary")
    _expect_refusal(tmp_path, capsys, ["direction", ds, "--out", tmp_path / "d.csv"], meta)


# ------------------------------------------------------------------------------------------------
# vsaa track
MEAS_HEADER = "frame,t_s,centroid_u,centroid_v,size_px\n"
BAD_MEAS = [
    ("empty", b"", "empty"),
    ("binary", PNG[:300], "binary"),
    ("nan", (MEAS_HEADER + "0,0.0,230,59,60\n1,0.2,nan,59,60\n").encode(), "row 3, column centroid_u"),
    ("inf", (MEAS_HEADER + "0,0.0,230,59,inf\n").encode(), "row 2, column size_px"),
    ("text", (MEAS_HEADER + "0,0.0,230,abc,60\n").encode(), "row 2, column centroid_v"),
    ("missing-col", b"frame,t_s,centroid_u\n0,0,1\n", "missing columns"),
]


@pytest.mark.parametrize("case,data,field", BAD_MEAS, ids=[c[0] for c in BAD_MEAS])
def test_track_bad_measurements(tmp_path, capsys, case, data, field):
    ds = _dataset(tmp_path)
    m = tmp_path / "m.csv"
    m.write_bytes(data)
    _expect_refusal(tmp_path, capsys, ["track", ds, "--measurements", m, "--out", tmp_path / "t.csv"], m, field)


@pytest.mark.parametrize("damage", ["missing", "truncated"])
def test_track_bad_frame_png(tmp_path, capsys, damage):
    ds = _dataset(tmp_path)
    f = ds / "frames" / "000001.png"
    if damage == "missing":
        f.unlink()
    else:
        f.write_bytes(PNG[:200])
    _expect_refusal(tmp_path, capsys, ["track", ds, "--out", tmp_path / "t.csv"], f)


@pytest.mark.parametrize("where", ["folder", "under-file"])
def test_track_bad_out(tmp_path, capsys, where):
    ds = _dataset(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "t.csv").mkdir()
    out = tmp_path / "t.csv" if where == "folder" else tmp_path / "afile" / "t.csv"
    _expect_refusal(tmp_path, capsys, ["track", ds, "--source", "groundtruth", "--out", out], "--out", out)


# ------------------------------------------------------------------------------------------------
# vsaa label (refused before the server starts)
@pytest.mark.parametrize("damage", ["truncated", "binary", "list", "camera"])
def test_label_corrupt_metadata(tmp_path, capsys, damage):
    ds = _dataset(tmp_path)
    meta = _damage_metadata(ds, damage)
    _expect_refusal(tmp_path, capsys, ["label", ds, "--annotator", "ann", "--no-browser"], meta)


LABELS_OK = LABEL_HEADER + "0,200,60,260,58,1,1,ann,3,2026-01-01T00:00:00Z\n"
BAD_LABELS = [
    ("binary", PNG[:300], "UTF-8"),
    ("text-frame", (LABEL_HEADER + "zero,200,60,260,58,1,1,ann,3,t\n").encode(), "row 2, column frame"),
    ("text-u", (LABEL_HEADER + "0,abc,60,260,58,1,1,ann,3,t\n").encode(), "row 2, column left_u"),
    ("torn", (LABELS_OK + "1,2,3\n").encode(), "row 3"),
    ("no-columns", b"frame,u\n0,1\n", "missing columns"),
]


@pytest.mark.parametrize("case,data,field", BAD_LABELS, ids=[c[0] for c in BAD_LABELS])
def test_label_corrupt_existing_label_file(tmp_path, capsys, case, data, field):
    ds = _dataset(tmp_path)
    (ds / "labels").mkdir()
    lab = ds / "labels" / "ann.csv"
    lab.write_bytes(data)
    _expect_refusal(tmp_path, capsys, ["label", ds, "--annotator", "ann", "--no-browser"], lab, field)


def test_label_bad_groundtruth(tmp_path, capsys):
    ds = _dataset(tmp_path)
    gt = ds / "groundtruth.csv"
    gt.write_bytes(PNG[:100])
    _expect_refusal(tmp_path, capsys, ["label", ds, "--annotator", "ann", "--no-browser"], gt)


# ------------------------------------------------------------------------------------------------
# vsaa label-report
@pytest.mark.parametrize("case,data,field", BAD_LABELS, ids=[c[0] for c in BAD_LABELS])
def test_label_report_corrupt_label_file(tmp_path, capsys, case, data, field):
    ds = _dataset(tmp_path)
    (ds / "labels").mkdir()
    (ds / "labels" / "good.csv").write_text(LABELS_OK.replace(",ann,", ",good,"))
    lab = ds / "labels" / "ann.csv"
    lab.write_bytes(data)
    _expect_refusal(tmp_path, capsys, ["label-report", ds], lab, field)


def test_label_report_corrupt_metadata(tmp_path, capsys):
    ds = _dataset(tmp_path)
    (ds / "labels").mkdir()
    (ds / "labels" / "ann.csv").write_text(LABELS_OK)
    meta = _damage_metadata(ds, "truncated")
    _expect_refusal(tmp_path, capsys, ["label-report", ds], meta)


def test_label_report_bad_out(tmp_path, capsys):
    ds = _dataset(tmp_path)
    (ds / "labels").mkdir()
    (ds / "labels" / "ann.csv").write_text(LABELS_OK)
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" / "r.md"
    _expect_refusal(tmp_path, capsys, ["label-report", ds, "--out", out], "--out", out)


# ------------------------------------------------------------------------------------------------
# The real entry point, one case per command: exit 2, one line, no traceback, nothing changed.
def _entry_cases(tmp_path: Path):
    ds = _dataset(tmp_path)
    bad_toml = _scenario(tmp_path, BASE + "[camera]\ncx_px = nan\n")
    (ds / "frames" / "000003.png").write_bytes(PNG[:150])
    w = tmp_path / "w.csv"
    w.write_bytes(PNG[:100])
    m = tmp_path / "m.csv"
    m.write_text(MEAS_HEADER + "0,0.0,inf,59,60\n")
    (ds / "labels").mkdir()
    (ds / "labels" / "ann.csv").write_text(LABEL_HEADER + "0,x,60,260,58,1,1,ann,3,t\n")
    gt_bad = tmp_path / "ds2"
    shutil.copytree(FIX, gt_bad)
    (gt_bad / "metadata.json").write_text('{"kind": ')
    return {
        "scenario": (["scenario", bad_toml], [bad_toml, "camera.cx_px"]),
        "render": (["render", bad_toml, "--out", tmp_path / "o"], [bad_toml, "camera.cx_px"]),
        "check": (["check", gt_bad], [gt_bad / "metadata.json"]),
        "wingtips": (["wingtips", ds, "--out", tmp_path / "wt.csv"], [ds / "frames" / "000003.png"]),
        "direction": (["direction", ds, "--wingtips", w, "--out", tmp_path / "d.csv"], [w]),
        "track": (["track", ds, "--measurements", m, "--out", tmp_path / "t.csv"], [m, "size_px"][:1]),
        "label": (["label", ds, "--annotator", "ann", "--no-browser"], [ds / "labels" / "ann.csv", "left_u"]),
        "label-report": (["label-report", ds], [ds / "labels" / "ann.csv", "left_u"]),
    }


@pytest.mark.parametrize("command", ["scenario", "render", "check", "wingtips", "direction", "track", "label",
                                     "label-report"])
def test_entry_point(tmp_path, command):
    argv, needles = _entry_cases(tmp_path)[command]
    before = _hashes(tmp_path)
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", *map(str, argv)], capture_output=True, text=True,
                       timeout=120, cwd=ROOT, check=False)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert str(n) in lines[0], (n, lines[0])
    assert _hashes(tmp_path) == before
