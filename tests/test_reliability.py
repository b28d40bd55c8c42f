"""Issue 16: dataset identity (defect 1), temporary files (6) and the labelling tool's review trace, file
mode and stalled requests (7). Renders, Ctrl-C and kills are in test_render_interrupt.py; malformed inputs
per command in test_hostile_inputs.py."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_label_server import good_label, request
from test_label_synth import build_dataset

from labeltool.server import make_server, serve_in_thread
from labeltool.store import read_labels
from render.engine import render_dataset

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures" / "encounter"


def _hashes(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


# -- defect 1: identity rests on what the dataset records -----------------------------------------
def _fixture_scenario():
    """The scenario the fixture records (so that only the override under test differs)."""
    from vsaa.scenario import parse_scenario

    return parse_scenario(json.loads((FIX / "metadata.json").read_text())["scenario"])


@pytest.mark.parametrize("override", [{"seed": 3}, {"own": {"speed_mps": 30.0}}, {"render": {"samples": 8}}])
def test_render_refuses_a_copied_dataset_of_another_scenario(tmp_path, override):
    """A dataset copied by its SPEC §5 files (no render_manifest.json): another scenario or seed is refused
    before any file is touched, from what metadata.json records."""
    ds = tmp_path / "ds"
    shutil.copytree(FIX, ds, ignore=shutil.ignore_patterns("render_manifest.json", "render_scene.json"))
    before = _hashes(ds)
    sc = _fixture_scenario().with_overrides(**override)
    key = next(iter(override.values())) if isinstance(next(iter(override.values())), dict) else None
    with pytest.raises(ValueError, match="holds another dataset") as err:
        render_dataset(sc, ds, progress=False)
    assert (next(iter(key)) if key else "seed") in str(err.value)
    assert _hashes(ds) == before


def test_render_accepts_a_copied_dataset_of_the_same_scenario(tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(FIX, ds, ignore=shutil.ignore_patterns("render_manifest.json", "render_scene.json"))
    before = _hashes(ds)
    res = render_dataset(_fixture_scenario(), ds, progress=False)
    assert res.complete and res.rendered == []
    after = _hashes(ds)
    assert {k: v for k, v in after.items() if k in before} == before  # nothing of the dataset rewritten


def test_metadata_records_the_render_signature(tmp_path):
    from render import writer
    from render.engine import renderer_settings
    from vsaa.scenario import plan_frames

    sc = _fixture_scenario()
    plan = plan_frames(sc)
    meta = writer.finalise_metadata(tmp_path, plan, sc.resolved(), renderer_settings(sc), {})
    assert meta["render_signature"] == writer.run_signature(sc.resolved(), renderer_settings(sc))
    # and the guard reads it back: the same scenario passes, another seed is refused
    writer.check_dataset_identity(tmp_path, sc.resolved(), renderer_settings(sc), "")
    other = sc.with_overrides(seed=4)
    with pytest.raises(ValueError, match="seed"):
        writer.check_dataset_identity(tmp_path, other.resolved(), renderer_settings(other), "")


# -- defect 6: unique temporary names beside the target --------------------------------------------
def test_direction_out_does_not_use_a_fixed_tmp_name(tmp_path):
    """A stale or concurrent ``OUT.tmp`` (here a folder of that name) neither blocks nor leaks."""
    ds = tmp_path / "ds"
    shutil.copytree(FIX, ds)
    out = tmp_path / "d.csv"
    (tmp_path / "d.csv.tmp").mkdir()
    r = subprocess.run([sys.executable, "-m", "vsaa.cli", "direction", str(ds), "--out", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT, check=False)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.read_text().startswith("frame,alpha_deg")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "d.csv.tmp", "ds"]
    assert list((tmp_path / "d.csv.tmp").iterdir()) == []


def test_concurrent_direction_runs_into_one_out(tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(FIX, ds)
    out = tmp_path / "d.csv"
    procs = [subprocess.Popen([sys.executable, "-m", "vsaa.cli", "direction", str(ds), "--out", str(out)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT)
             for _ in range(3)]
    errs = [p.communicate(timeout=180)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errs
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "ds"]


# -- defect 7: labelling tool -----------------------------------------------------------------------
@pytest.fixture()
def label_server(tmp_path):
    root = tmp_path / "ds"
    truth = build_dataset(root, n_frames=3)
    os.chmod(root / "metadata.json", 0o644)
    srv = make_server(root, "alice")
    serve_in_thread(srv)
    yield srv, root, truth
    srv.shutdown()
    srv.server_close()


def test_done_without_tips_does_not_unlock_the_ground_truth(label_server):
    srv, _, truth = label_server
    status, _ = request(srv, "PUT", "/api/labels/0", body={"done": True})
    assert status == 200
    status, body = request(srv, "GET", "/api/review/0")
    assert status == 403 and b"groundtruth" not in body
    one = good_label(truth, 0)
    one["right"] = {"u": None, "v": None, "state": "visible"}
    assert request(srv, "PUT", "/api/labels/0", body=one)[0] == 200
    assert request(srv, "GET", "/api/review/0")[0] == 403
    one["right"] = {"u": None, "v": None, "state": "out_of_frame"}  # a decided tip
    assert request(srv, "PUT", "/api/labels/0", body=one)[0] == 200
    assert request(srv, "GET", "/api/review/0")[0] == 200


def test_edits_after_review_leave_a_trace(label_server):
    srv, root, truth = label_server
    lab = good_label(truth, 1)
    assert request(srv, "PUT", "/api/labels/1", body=lab)[0] == 200
    assert read_labels(root / "labels" / "alice.csv")[1].reviewed_at == ""
    status, body = request(srv, "GET", "/api/review/1")
    assert status == 200 and json.loads(body)["groundtruth"] is not None
    first = read_labels(root / "labels" / "alice.csv")[1]
    assert first.reviewed_at and not first.edited_after_review
    # only time spent changes: still a blind label
    assert request(srv, "PUT", "/api/labels/1", body={**lab, "seconds_spent": 9.0})[0] == 200
    assert not read_labels(root / "labels" / "alice.csv")[1].edited_after_review
    # move a tip to the ground truth, then un-do the frame: both recorded, the review time kept
    moved = {**lab, "left": {**lab["left"], "u": lab["left"]["u"] + 0.7}}
    assert request(srv, "PUT", "/api/labels/1", body=moved)[0] == 200
    assert request(srv, "PUT", "/api/labels/1", body={**moved, "done": False})[0] == 200
    last = read_labels(root / "labels" / "alice.csv")[1]
    assert last.reviewed_at == first.reviewed_at and last.edited_after_review and not last.done
    header = (root / "labels" / "alice.csv").read_text().splitlines()[0].split(",")
    assert header[-2:] == ["reviewed_at", "edited_after_review"]


def test_saves_keep_the_dataset_file_mode(label_server):
    srv, root, truth = label_server
    assert request(srv, "PUT", "/api/labels/0", body=good_label(truth, 0))[0] == 200
    p = root / "labels" / "alice.csv"
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    os.chmod(p, 0o664)
    assert request(srv, "PUT", "/api/labels/2", body=good_label(truth, 2))[0] == 200
    assert stat.S_IMODE(p.stat().st_mode) == 0o664


def test_a_request_shorter_than_its_content_length_does_not_hold_a_thread(label_server, monkeypatch):
    from labeltool import server as server_mod

    srv, _, _ = label_server
    assert 0 < server_mod._Handler.timeout == server_mod.REQUEST_TIMEOUT_S <= 60  # the shipped default
    monkeypatch.setattr(server_mod._Handler, "timeout", 1.0)
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=15)
    body = b'{"done": true}'
    s.sendall(b"PUT /api/labels/0 HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Type: application/json\r\n"
              b"Content-Length: 1000\r\n\r\n" % srv.port + body)
    t0 = time.time()
    data = b""
    while True:
        chunk = s.recv(4096)
        if not chunk:
            break
        data += chunk
    s.close()
    assert time.time() - t0 < 10, "the handler held the connection"
    assert request(srv, "GET", "/api/session")[0] == 200  # the server still answers
    assert srv.store.get(0) is None  # the torn request saved nothing
