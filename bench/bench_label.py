"""Labelling tool: click precision of a scripted expert and the cost of saving every change.

Run: ``.venv/bin/python bench/bench_label.py [--frames 12] [--rows 7000]``

1. A scripted expert in headless chromium (Debian's, through Playwright) clicks each wingtip at ground
   truth + 0.3 px (random direction) on a synthetic 15-px intruder in 1920x1080 frames; prints the
   saved label's distance to the click target (the tool's quantisation, bound 1/magnification) and to
   the ground truth (bound 0.3 px + 1/magnification).
2. Save latency: one PUT through HTTP when the label file holds 10 rows (baseline) and ``--rows`` rows
   (a full 7000-frame dataset), measured in the same run; prints the ratio.
"""

from __future__ import annotations

import argparse
import http.client
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_label_synth import build_dataset

from labeltool.server import make_server, serve_in_thread
from labeltool.store import FrameLabel, Tip, read_labels

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def click_precision(root, truth, seed=0, args_whole_pixels=True):
    from playwright.sync_api import sync_playwright
    srv = make_server(root, "bench")
    serve_in_thread(srv)
    rng = np.random.default_rng(seed)
    err_target, err_gt, mags, fractional = [], [], [], None
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS, headless=True)
            page = b.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
            page.goto(srv.url)
            page.wait_for_function("window.labeltool && window.labeltool.idle()")
            page.evaluate("window.__xs = []; document.getElementById('view').addEventListener('pointerdown',"
                          " e => window.__xs.push(e.clientX))")
            for t in truth:
                while page.evaluate("window.labeltool.state.frame") != t["frame"]:
                    page.keyboard.press("n")
                    page.wait_for_function("window.labeltool.idle()")
                crop = page.evaluate("window.labeltool.crop()")
                box = page.locator("#view").bounding_box()
                m = crop["magnification"]
                mags.append(m)
                targets = []
                for gt in (t["left"], t["right"]):
                    phi = rng.uniform(0, 2 * np.pi)
                    tgt = gt + 0.3 * np.array([np.cos(phi), np.sin(phi)])
                    targets.append(tgt)
                    n = page.evaluate("window.labeltool.state.saves")
                    x = box["x"] + (tgt[0] - crop["x0_px"] + 0.5) * m
                    y = box["y"] + (tgt[1] - crop["y0_px"] + 0.5) * m
                    if args_whole_pixels:  # a mouse: whole CSS pixels
                        x, y = float(np.floor(x)), float(np.floor(y))
                    page.mouse.click(x, y)
                    page.wait_for_function(f"window.labeltool.state.saves > {n} && window.labeltool.idle()")
                n = page.evaluate("window.labeltool.state.saves")
                page.keyboard.press("Enter")
                page.wait_for_function(f"window.labeltool.state.saves > {n} && window.labeltool.idle()")
                lab = read_labels(srv.store.path)[t["frame"]]
                for tip, tgt, gt in ((lab.left, targets[0], t["left"]), (lab.right, targets[1], t["right"])):
                    err_target.append(float(np.max(np.abs([tip.u - tgt[0], tip.v - tgt[1]]))))
                    err_gt.append(float(np.hypot(tip.u - gt[0], tip.v - gt[1])))
                page.wait_for_function("window.labeltool.idle()")
            xs = page.evaluate("window.__xs")
            fractional = any(abs(x - round(x)) > 1e-6 for x in xs)
            b.close()
    finally:
        srv.shutdown()
        srv.server_close()
    return np.array(err_target), np.array(err_gt), mags, fractional


def put_latency(root, n_rows, repeats=30):
    srv = make_server(root, f"lat{n_rows}")
    serve_in_thread(srv)
    try:
        W, H = srv.dataset.width_px, srv.dataset.height_px
        frames = srv.dataset.frames
        # pre-fill the file with n_rows rows (frames need not exist for the store itself)
        for f in range(1000, 1000 + n_rows - 1):
            srv.store.labels[f] = FrameLabel(frame=f, left=Tip(u=1.0, v=2.0), right=Tip(u=3.0, v=4.0),
                                             done=True, seconds_spent=5.0, annotator=srv.store.annotator)
        body = json.dumps({"left": {"u": 10.25, "v": 20.5, "state": "visible"},
                           "right": {"u": W / 2, "v": H / 2, "state": "visible"}, "done": False,
                           "seconds_spent": 1.0}).encode()
        times = []
        for _ in range(repeats):
            conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
            t0 = time.perf_counter()
            conn.request("PUT", f"/api/labels/{frames[0]}", body, {"Content-Type": "application/json"})
            res = conn.getresponse()
            res.read()
            times.append(time.perf_counter() - t0)
            conn.close()
            assert res.status == 200
        assert len(read_labels(srv.store.path)) == n_rows
        return statistics.median(times)
    finally:
        srv.shutdown()
        srv.server_close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--rows", type=int, default=7000)
    ap.add_argument("--dataset", default=None, metavar="DIR",
                    help="label a copy of this rendered dataset instead of the synthetic one (frames with both "
                         "tips visible), and print `vsaa label-report` of the result")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        if args.dataset:
            import shutil

            from labeltool.data import LabelDataset
            root.mkdir()
            for name in ("metadata.json", "groundtruth.csv", "frames", "masks"):
                src = Path(args.dataset) / name
                if src.exists():
                    (shutil.copytree if src.is_dir() else shutil.copy)(src, root / name)
            ds = LabelDataset(root)
            truth = []
            for f in ds.frames:
                tips = ds.groundtruth_tips(f)
                if tips and tips[2] and tips[3]:
                    truth.append({"frame": f, "left": np.array(tips[0]), "right": np.array(tips[1])})
            what = f"{Path(args.dataset).name} (rendered)"
        else:
            truth = build_dataset(root, n_frames=args.frames, span_px=15.0, with_empty_frame=False)
            what = "synthetic 15-px intruder"
        et, eg, mags, frac = click_precision(root, truth)
        m = mags[0]
        if args.dataset:
            from labeltool.report import agreement_report, format_report
            print(format_report(agreement_report(root, ["bench"])))
        print(f"click precision, {len(truth)} frames x 2 tips, {what}, magnification {m}x "
              f"(resolution {1 / m:.4f} px), pointer coordinates seen by the page fractional: {frac}")
        print(f"  |saved - click target| per axis: max {et.max():.4f} px, mean {et.mean():.4f} px "
              f"(mouse clicks on whole screen pixels; bound {0.5 / m:.4f})")
        print(f"  |saved - ground truth|: max {eg.max():.4f} px, mean {eg.mean():.4f} px (noise 0.3 px; "
              f"bound {0.3 + np.sqrt(2) / m:.3f})")
        base = put_latency(root, 10)
        big = put_latency(root, args.rows)
        print(f"save latency (PUT, atomic rewrite + fsync), median of 30: {base * 1e3:.2f} ms at 10 rows, "
              f"{big * 1e3:.2f} ms at {args.rows} rows (ratio {big / base:.1f}x)")


if __name__ == "__main__":
    main()
