"""HTTP tests of the labelling server: what it serves, what it refuses, what it writes."""

from __future__ import annotations

import csv
import http.client
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_label_synth import build_dataset

from labeltool.server import make_server, serve_in_thread
from labeltool.store import COLUMNS, SPEC_COLUMNS, read_labels


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("label_http") / "ds"
    truth = build_dataset(root, n_frames=3)
    # a secret file beside the dataset and a frame that is a symlink out of it
    secret = root.parent / "secret.png"
    secret.write_bytes(b"\x89PNG secret")
    os.symlink(secret, root / "frames" / "000009.png")
    return root, truth


@pytest.fixture()
def server(dataset):
    root, _ = dataset
    labels = root / "labels"
    for p in labels.glob("*.csv") if labels.exists() else []:
        p.unlink()
    srv = make_server(root, "alice")
    serve_in_thread(srv)
    yield srv
    srv.shutdown()
    srv.server_close()


def request(srv, method, path, body=None, headers=None, raw_body=None):
    conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
    hdrs = {"Host": f"127.0.0.1:{srv.port}"}
    hdrs.update(headers or {})
    data = raw_body
    if body is not None:
        data = json.dumps(body).encode()
        hdrs.setdefault("Content-Type", "application/json")
    conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    for k, v in hdrs.items():
        conn.putheader(k, v)
    if data is not None:
        conn.putheader("Content-Length", str(len(data)))
    conn.endheaders(data)
    res = conn.getresponse()
    payload = res.read()
    conn.close()
    return res.status, payload


def good_label(truth, frame=0):
    t = truth[frame]
    return {"left": {"u": float(t["left"][0]), "v": float(t["left"][1]), "state": "visible"},
            "right": {"u": float(t["right"][0]), "v": float(t["right"][1]), "state": "visible"},
            "done": True, "seconds_spent": 3.5}


def test_binds_loopback_and_serves_page_and_frames(server, dataset):
    root, _ = dataset
    assert server.server_address[0] == "127.0.0.1"
    status, body = request(server, "GET", "/")
    assert status == 200 and b"<canvas id=\"view\"" in body
    status, body = request(server, "GET", "/static/app.js")
    assert status == 200 and b"labeltool" in body
    status, body = request(server, "GET", "/frames/000001.png")
    assert status == 200 and body == (root / "frames" / "000001.png").read_bytes()


@pytest.mark.parametrize("path,allowed", [
    ("/../metadata.json", (403,)),
    ("/frames/../groundtruth.csv", (403,)),
    ("/frames/%2e%2e/groundtruth.csv", (403,)),
    ("/%2e%2e/%2e%2e/etc/passwd", (403,)),
    ("/frames/000001%2Epng", (403,)),
    ("/static/..%2fserver.py", (403,)),
    ("http://127.0.0.1/frames/000001.png", (403,)),
    ("//etc/passwd", (403, 404)),
    ("/etc/passwd", (404,)),
    ("/metadata.json", (404,)),
    ("/groundtruth.csv", (404,)),
    ("/masks/000001.png", (404,)),
    ("/labels/alice.csv", (404,)),
    ("/frames/000099.png", (404,)),
    ("/frames/1.png", (404,)),
    ("/frames\\000001.png", (403,)),
    ("/static/server.py", (404,)),
    ("/frames/000009.png", (403, 404)),   # symlink out of the dataset
    ("/api/frame/77", (404,)),
    ("/api/review/0", (403,)),            # ground truth only after done
])
def test_refused_paths(server, path, allowed):
    status, body = request(server, "GET", path)
    assert status in allowed, (path, status, body[:200])
    assert b"secret" not in body and b"left_u" not in body


def test_symlinked_frame_not_listed(server):
    _, body = request(server, "GET", "/api/session")
    frames = [f["frame"] for f in json.loads(body)["frames"]]
    assert frames == [0, 1, 2, 3]


def test_foreign_host_and_origin_refused(server, dataset):
    _, truth = dataset
    status, _ = request(server, "GET", "/api/session", headers={"Host": "evil.example:80"})
    assert status == 403
    status, _ = request(server, "PUT", "/api/labels/0", body=good_label(truth),
                        headers={"Origin": "http://evil.example"})
    assert status == 403
    assert not (server.store.path).exists()


def test_frame_api_hides_ground_truth(server, dataset):
    _, truth = dataset
    status, body = request(server, "GET", "/api/frame/1")
    assert status == 200
    doc = json.loads(body)
    crop = doc["crop"]
    # never centred by the ground truth: without detections, the image centre until the annotator clicks
    assert crop["source"] == "image_centre"
    t = truth[1]
    mid = (np.asarray(t["left"]) + np.asarray(t["right"])) / 2
    status, body = request(server, "GET", f"/api/frame/1?u={mid[0]:.0f}&v={mid[1]:.0f}")
    assert status == 200
    doc = json.loads(body)
    crop = doc["crop"]
    assert crop["source"] == "click" and crop["width_px"] == 64 and 10 <= crop["magnification"] <= 16
    for tip in (t["left"], t["right"]):  # the intruder is inside the crop, well away from its border
        assert crop["x0_px"] + 4 <= tip[0] <= crop["x0_px"] + crop["width_px"] - 5
        assert crop["y0_px"] + 4 <= tip[1] <= crop["y0_px"] + crop["height_px"] - 5
    text = body.decode()
    for tip in (t["left"], t["right"]):
        assert f"{tip[0]:.3f}"[:-1] not in text
    assert doc["label"] is None
    crop3 = json.loads(request(server, "GET", "/api/frame/3")[1])["crop"]
    assert crop3["source"] == "image_centre"
    # a click outside the image or a malformed one is a 400 with a message
    for q in ("u=99999&v=1", "u=abc&v=1", "u=3"):
        status, body = request(server, "GET", f"/api/frame/1?{q}")
        assert status == 400, q


def test_put_get_review_roundtrip(server, dataset):
    _, truth = dataset
    status, body = request(server, "PUT", "/api/labels/0", body=good_label(truth))
    assert status == 200, body
    labels = read_labels(server.store.path)
    lab = labels[0]
    assert abs(lab.left.u - truth[0]["left"][0]) < 1e-4 and abs(lab.right.v - truth[0]["right"][1]) < 1e-4
    assert lab.done and lab.annotator == "alice" and lab.seconds_spent == 3.5
    with open(server.store.path, newline="") as fh:
        header = next(csv.reader(fh))
    assert header == COLUMNS and header[:len(SPEC_COLUMNS)] == SPEC_COLUMNS
    status, body = request(server, "GET", "/api/review/0")
    assert status == 200
    gt = json.loads(body)["groundtruth"]
    assert abs(gt["left"]["u"] - truth[0]["left"][0]) < 1e-6


BAD_BODIES = [
    ("not json", b"{left:", "malformed"),
    ("NaN", b'{"left": {"u": NaN, "v": 3, "state": "visible"}}', "NaN"),
    ("Infinity", b'{"left": {"u": 1e999, "v": 3, "state": "visible"}}', "finite"),
    ("outside u", json.dumps({"left": {"u": 1919.6, "v": 3, "state": "visible"}}).encode(), "outside"),
    ("outside v", json.dumps({"right": {"u": 10, "v": -0.6, "state": "visible"}}).encode(), "outside"),
    ("string", json.dumps({"left": {"u": "3", "v": 3}}).encode(), "number"),
    ("half", json.dumps({"left": {"u": 3, "v": None}}).encode(), "both"),
    ("state", json.dumps({"left": {"u": 3, "v": 3, "state": "gone"}}).encode(), "state"),
    ("oof with position", json.dumps({"left": {"u": 3, "v": 3, "state": "out_of_frame"}}).encode(), "out_of_frame"),
    ("extra key", json.dumps({"left": {}, "colour": 1}).encode(), "unknown"),
    ("done type", json.dumps({"done": "yes"}).encode(), "done"),
    ("seconds", json.dumps({"seconds_spent": -1}).encode(), "seconds"),
    ("array", b"[1, 2]", "object"),
]


@pytest.mark.parametrize("name,raw,word", BAD_BODIES, ids=[b[0] for b in BAD_BODIES])
def test_bad_bodies_rejected_nothing_written(server, name, raw, word):
    status, body = request(server, "PUT", "/api/labels/1", raw_body=raw, headers={"Content-Type": "application/json"})
    assert status == 400, (name, body)
    msg = json.loads(body)["error"]
    assert word.lower() in msg.lower(), msg
    assert not server.store.path.exists()


def test_wrong_content_type_and_method(server, dataset):
    _, truth = dataset
    status, _ = request(server, "PUT", "/api/labels/0", raw_body=json.dumps(good_label(truth)).encode(),
                        headers={"Content-Type": "text/plain"})
    assert status == 415
    status, _ = request(server, "POST", "/api/labels/0", body=good_label(truth))
    assert status == 405
    status, _ = request(server, "PUT", "/api/labels/55", body=good_label(truth))
    assert status == 404
    assert not server.store.path.exists()


def test_second_session_same_annotator_refused_other_annotator_ok(server, dataset):
    root, truth = dataset
    with pytest.raises(ValueError, match="already has a labelling session"):
        make_server(root, "alice")
    bob = make_server(root, "bob")
    try:
        serve_in_thread(bob)
        assert request(bob, "PUT", "/api/labels/2", body=good_label(truth, 2))[0] == 200
        assert request(server, "PUT", "/api/labels/0", body=good_label(truth, 0))[0] == 200
        assert set(read_labels(bob.store.path)) == {2}
        assert set(read_labels(server.store.path)) == {0}
    finally:
        bob.shutdown()
        bob.server_close()
        bob.store.path.unlink()


@pytest.mark.parametrize("name", ["", "../x", "a/b", "a.b", ".hidden", "x" * 65, "al ice", "-x", "é"])
def test_bad_annotator_rejected(dataset, name):
    root, _ = dataset
    with pytest.raises(ValueError, match="--annotator"):
        make_server(root, name)


def test_bad_dataset_rejected(tmp_path):
    with pytest.raises(ValueError, match="DIR"):
        make_server(tmp_path / "nope", "alice")
    with pytest.raises(ValueError, match="metadata.json"):
        make_server(tmp_path, "alice")


def test_atomic_write_leaves_no_temp_files(server, dataset):
    _, truth = dataset
    for k in range(20):
        lab = good_label(truth, k % 3)
        lab["left"]["u"] += 0.01 * k
        assert request(server, "PUT", f"/api/labels/{k % 3}", body=lab)[0] == 200
    files = sorted(p.name for p in server.store.dir.iterdir() if not p.name.endswith(".lock"))
    assert files == ["alice.csv"]
    labels = read_labels(server.store.path)
    assert np.isclose(labels[1].left.u, truth[1]["left"][0] + 0.19, atol=1e-4)


FIXTURE = Path(__file__).resolve().parent / "fixtures" / "tiny-sweep"


@pytest.mark.skipif(not (FIXTURE / "metadata.json").is_file(), reason=f"rendered fixture {FIXTURE} not present")
def test_crop_windows_contain_tips_on_rendered_fixture():
    from labeltool.data import LabelDataset
    ds = LabelDataset(FIXTURE)   # read-only: nothing is written
    assert ds.frames
    for f in ds.frames:
        left, right, _, _ = ds.groundtruth_tips(f)
        assert ds.crop_window(f).source == "image_centre"
        # the annotator's click at the intruder (as seen in the overview: whole pixels)
        win = ds.crop_window(f, tuple(np.round((np.asarray(left) + np.asarray(right)) / 2)))
        assert win.source == "click" and win.magnification >= 10
        for u, v in (left, right):
            assert win.x0_px + 2 <= u <= win.x0_px + win.width_px - 3
            assert win.y0_px + 2 <= v <= win.y0_px + win.height_px - 3


def test_kill_during_writes_leaves_a_valid_file(dataset):
    """SIGKILL the server process while it is saving: the file is the old or the new one, never torn."""
    root, truth = dataset
    proc = subprocess.Popen([sys.executable, "-m", "labeltool", "label", str(root), "--annotator", "crash",
                             "--no-browser", "-q"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        port = None
        for _ in range(50):
            m = re.search(r"serving on http://127\.0\.0\.1:(\d+)/", proc.stdout.readline())
            if m:
                port = int(m.group(1))
                break
        assert port, "server did not start"

        class _P:  # what request() needs
            pass
        srv = _P()
        srv.port = port
        stop = threading.Event()
        sent = []

        def hammer():
            k = 0
            while not stop.is_set():
                lab = good_label(truth, k % 3)
                lab["seconds_spent"] = float(k)
                try:
                    status, _ = request(srv, "PUT", f"/api/labels/{k % 3}", body=lab)
                except OSError:
                    return
                if status == 200:
                    sent.append(k)
                k += 1

        t = threading.Thread(target=hammer)
        t.start()
        time.sleep(1.0)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        stop.set()
        t.join(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert len(sent) > 10
    path = root / "labels" / "crash.csv"
    labels = read_labels(path)   # parses: not torn
    last_ok = sent[-1]
    # every acknowledged change is on disk: the newest row of each frame is the last acknowledged one
    for f in range(3):
        acked = [k for k in sent if k % 3 == f]
        assert labels[f].seconds_spent >= acked[-1]
        assert labels[f].seconds_spent <= last_ok + 1   # at most the change in flight beyond that
    leftovers = [p.name for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    assert len(leftovers) <= 1   # at most the temp file of the write that was killed
    from labeltool.store import LabelStore
    store = LabelStore(root, "crash")   # the next session resumes and removes it
    try:
        assert store.labels.keys() == labels.keys()
        assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    finally:
        store.close()


def test_vsaa_cli_registers_label_commands():
    from vsaa.cli import build_parser
    parser = build_parser()
    args = parser.parse_args(["label", "DIR", "--annotator", "a", "--no-browser", "--port", "8765", "--seed", "1"])
    assert (args.annotator, args.port, args.no_browser, args.host) == ("a", 8765, True, "127.0.0.1")
    args = parser.parse_args(["label-export", "DIR", "--annotator", "a", "--out", "x.coco.json"])
    assert args.out == "x.coco.json"
    args = parser.parse_args(["label-report", "DIR"])
    assert args.annotators is None


def test_hidden_tip_keeps_estimate_but_is_not_visible(server, dataset):
    _, truth = dataset
    lab = good_label(truth, 1)
    lab["right"]["state"] = "hidden"
    assert request(server, "PUT", "/api/labels/1", body=lab)[0] == 200
    with open(server.store.path, newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert (row["left_visible"], row["right_visible"], row["right_state"]) == ("1", "0", "hidden")
    assert float(row["right_u"]) == pytest.approx(truth[1]["right"][0], abs=1e-4)
    lab["right"] = {"u": None, "v": None, "state": "out_of_frame"}
    assert request(server, "PUT", "/api/labels/1", body=lab)[0] == 200
    with open(server.store.path, newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert (row["right_u"], row["right_visible"], row["right_state"]) == ("", "0", "out_of_frame")


def test_automatic_tips_only_in_review(dataset, tmp_path):
    root, truth = dataset
    auto = tmp_path / "wingtips.csv"
    auto.write_text("frame,left_u,left_v,right_u,right_v,centroid_u,centroid_v,span_px,ok,reason\n"
                    "0,101.5,200.25,116.0,201.0,108.75,200.6,14.5,True,ok\n"
                    "1,,,,,,,,False,no_blob\n")
    with pytest.raises(ValueError, match="--automatic"):
        make_server(root, "dave", automatic=[tmp_path / "missing.csv"])
    srv = make_server(root, "dave", automatic=[auto])
    serve_in_thread(srv)
    try:
        status, body = request(srv, "GET", "/api/frame/0")
        assert status == 200 and b"101.5" not in body
        assert request(srv, "GET", "/api/review/0")[0] == 403
        for f in (0, 1):
            assert request(srv, "PUT", f"/api/labels/{f}", body=good_label(truth, f))[0] == 200
        doc = json.loads(request(srv, "GET", "/api/review/0")[1])
        (a,) = doc["automatic"]
        assert a["source"] == "wingtips" and a["left"]["u"] == 101.5 and a["right"]["v"] == 201.0
        assert json.loads(request(srv, "GET", "/api/review/1")[1])["automatic"] == []   # ok = False
    finally:
        srv.shutdown()
        srv.server_close()
        srv.store.path.unlink()
