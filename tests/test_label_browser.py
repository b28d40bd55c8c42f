"""The labelling tool in a real browser: Debian's headless chromium driven by Playwright.

A scripted "expert" finds the intruder in the whole-frame view and clicks it there (the tool never
centres its crop on the ground truth), labels several frames with clicks and keys (ground truth + 0.3 px
of noise, at the tool's magnification), drags and nudges a tip, undoes, marks tips out of frame, reloads the page, kills
the server process (SIGKILL) mid-session and restarts it, and a second annotator labels side by side;
after every step the CSV on disk is checked.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_label_synth import build_dataset

from labeltool.store import read_labels

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
NOISE_PX = 0.3

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not os.path.exists(CHROMIUM),
                       reason=f"{CHROMIUM} is missing (install Debian's chromium: apt-get install -y chromium)"),
]


class Server:
    """``python -m labeltool label DIR --annotator NAME --no-browser`` as a real subprocess."""

    def __init__(self, root, annotator, entry="labeltool"):
        """``entry``: ``labeltool`` (``python -m labeltool``) or ``vsaa.cli`` (the ``vsaa`` command)."""
        self.root, self.annotator = Path(root), annotator
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", entry, "label", str(root), "--annotator", annotator, "--no-browser",
             "--port", "0", "-q"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        self.url, lines = None, []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"serving on (http://127\.0\.0\.1:\d+/)", line)
            if m:
                self.url = m.group(1)
                break
        if self.url is None:
            self.proc.kill()
            raise RuntimeError("server did not start:\n" + "".join(lines))

    @property
    def csv(self):
        return self.root / "labels" / f"{self.annotator}.csv"

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture()
def dataset(tmp_path):
    root = tmp_path / "ds"
    truth = build_dataset(root, n_frames=4, span_px=15.0, with_empty_frame=True)
    return root, {t["frame"]: t for t in truth}


class _RequestLog(list):
    """URLs the page requested; ``errors``: uncaught exceptions and console errors."""

    def __init__(self):
        super().__init__()
        self.errors = []


def open_page(browser, url):
    # bypass_csp only lets the test's own probes (wait_for_function) run; the page keeps its CSP header
    page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
    requests = _RequestLog()
    page.on("request", lambda r: requests.append(r.url))
    page.on("pageerror", lambda e: requests.errors.append(str(e)))
    page.on("console", lambda m: requests.errors.append(m.text) if m.type == "error" else None)
    page.goto(url)
    wait_idle(page)
    return page, requests


def wait_idle(page, saves_at_least=None):
    cond = "window.labeltool && window.labeltool.idle()"
    if saves_at_least is not None:
        cond += f" && window.labeltool.state.saves >= {saves_at_least}"
    page.wait_for_function(cond, timeout=15000)


def saves(page):
    return page.evaluate("window.labeltool.state.saves")


def current_frame(page):
    return page.evaluate("window.labeltool.state.frame")


def screen_xy(page, u, v):
    """The whole screen pixel containing image point (u, v): a mouse reports whole CSS pixels."""
    crop = page.evaluate("window.labeltool.crop()")
    box = page.locator("#view").bounding_box()
    m = crop["magnification"]
    x = box["x"] + (u - crop["x0_px"] + 0.5) * m
    y = box["y"] + (v - crop["y0_px"] + 0.5) * m
    return float(np.floor(x)), float(np.floor(y)), crop


def click_uv(page, u, v):
    n = saves(page)
    x, y, crop = screen_xy(page, u, v)
    page.mouse.click(x, y)
    wait_idle(page, n + 1)
    return crop


def press(page, key, n_saves=1):
    n = saves(page)
    page.keyboard.press(key)
    wait_idle(page, n + n_saves)


def expert_target(rng, uv):
    """Ground truth plus 0.3 px of noise in a random direction."""
    phi = rng.uniform(0, 2 * np.pi)
    return np.asarray(uv) + NOISE_PX * np.array([np.cos(phi), np.sin(phi)])


def centre_on(page, u, v):
    """Click image point (u, v) in the whole-frame view, as an expert who has found the intruder there;
    the tool centres its crop on that click (never on the ground truth)."""
    p = page.evaluate(f"window.labeltool.contextPoint({u}, {v})")
    page.mouse.click(float(np.floor(p["x"])), float(np.floor(p["y"])))
    page.wait_for_function("window.labeltool.idle() && window.labeltool.crop().source === 'click'")
    return page.evaluate("window.labeltool.crop()")


def find_intruder(page, t):
    """The expert's look at the overview: the intruder's midpoint (the overview is too coarse for tips)."""
    mid = (np.asarray(t["left"]) + np.asarray(t["right"])) / 2
    return centre_on(page, *mid)


def label_frame_by_clicks(page, truth, rng):
    f = current_frame(page)
    t = truth[f]
    targets = [expert_target(rng, t["left"]), expert_target(rng, t["right"])]
    find_intruder(page, t)
    crop = click_uv(page, *targets[0])   # first click: left tip
    click_uv(page, *targets[1])          # then the right tip becomes active
    return f, targets, crop


def assert_label_near(lab, targets, truth_f, mag):
    """Saved tips within the click resolution of the target and within 0.5 px of ground truth."""
    resolution = 0.5 / mag   # the centre of the nearest screen pixel: at most half a screen pixel off
    for tip, target, gt in ((lab.left, targets[0], truth_f["left"]), (lab.right, targets[1], truth_f["right"])):
        assert tip.placed and tip.state == "visible"
        err_click = np.abs(np.array([tip.u, tip.v]) - target)
        assert np.all(err_click <= resolution + 1e-3), (err_click, resolution)
        assert np.hypot(tip.u - gt[0], tip.v - gt[1]) <= 0.5


def test_label_session_reload_kill_restart(browser, dataset):
    root, truth = dataset
    rng = np.random.default_rng(2014)
    srv = Server(root, "alice")
    try:
        page, requests = open_page(browser, srv.url)
        assert current_frame(page) == 0
        # the crop is not placed by the ground truth: it waits for the expert's click in the overview
        assert page.evaluate("window.labeltool.crop().source") == "image_centre"
        clicked = {}
        for _ in range(3):  # frames 0, 1, 2 by clicks, Enter = done and next unlabelled
            f, targets, crop = label_frame_by_clicks(page, truth, rng)
            assert crop["width_px"] == 64 and crop["magnification"] == 12
            labs = read_labels(srv.csv)
            assert_label_near(labs[f], targets, truth[f], crop["magnification"])
            assert not labs[f].done
            clicked[f] = labs[f]
            press(page, "Enter")
            assert read_labels(srv.csv)[f].done
            assert current_frame(page) == f + 1
        assert current_frame(page) == 3

        # frame 4 has no intruder: both tips out of frame, done
        page.keyboard.press("n")
        page.wait_for_function("window.labeltool.state.frame === 4 && window.labeltool.idle()")
        press(page, "o")
        press(page, "Tab", n_saves=0)
        press(page, "o")
        press(page, "d")
        lab4 = read_labels(srv.csv)[4]
        assert (lab4.left.state, lab4.right.state, lab4.done) == ("out_of_frame", "out_of_frame", True)
        assert not lab4.left.placed and lab4.left.visible_flag == 0
        assert page.locator("#progress").get_attribute("data-done") == "4"
        assert page.locator("#progress").get_attribute("data-total") == "5"

        # drag, nudge and undo on frame 1
        page.keyboard.press("p")
        page.keyboard.press("p")
        page.keyboard.press("p")
        page.wait_for_function("window.labeltool.state.frame === 1 && window.labeltool.idle()")
        before = read_labels(srv.csv)[1]
        x, y, crop = screen_xy(page, before.left.u, before.left.v)
        m = crop["magnification"]
        n = saves(page)
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + 6, y - 3, steps=3)
        page.mouse.up()
        wait_idle(page, n + 1)
        dragged = read_labels(srv.csv)[1]
        assert dragged.left.u - before.left.u == pytest.approx(6 / m, abs=1.01 / m)
        assert dragged.left.v - before.left.v == pytest.approx(-3 / m, abs=1.01 / m)
        assert (dragged.right.u, dragged.right.v) == (before.right.u, before.right.v)
        press(page, "ArrowRight")
        press(page, "ArrowRight")
        press(page, "Shift+ArrowDown")
        press(page, "Alt+ArrowLeft")
        nudged = read_labels(srv.csv)[1]
        assert nudged.left.u == pytest.approx(dragged.left.u + 0.2 - 1.0, abs=2e-4)
        assert nudged.left.v == pytest.approx(dragged.left.v + 0.02, abs=2e-4)
        for _ in range(5):
            press(page, "z")
        undone = read_labels(srv.csv)[1]
        assert (undone.left.u, undone.left.v) == (before.left.u, before.left.v)
        assert undone.done

        # ground truth was never requested while labelling; no script errors
        assert not [r for r in requests if "/api/review" in r]
        assert not requests.errors, requests.errors
        assert "gt" not in page.locator("#review-info").inner_text()

        # reload: resumes at the first frame not done, labels shown from the file
        page.reload()
        wait_idle(page)
        assert current_frame(page) == 3
        page.keyboard.press("p")
        page.wait_for_function("window.labeltool.state.frame === 2 && window.labeltool.idle()")
        shown = page.evaluate("window.labeltool.state.label")
        assert shown["left"]["u"] == pytest.approx(clicked[2].left.u, abs=1e-4)
        assert shown["done"] is True

        # a change on frame 3, then the server is killed
        page.keyboard.press("u")
        page.wait_for_function("window.labeltool.state.frame === 3 && window.labeltool.idle()")
        t3 = [expert_target(rng, truth[3]["left"]), expert_target(rng, truth[3]["right"])]
        find_intruder(page, truth[3])   # after the reload the page has forgotten the earlier clicks
        crop3 = click_uv(page, *t3[0])
        before_kill = srv.csv.read_bytes()
        srv.kill()
        page.close()
        assert srv.csv.read_bytes() == before_kill
        assert read_labels(srv.csv)[3].left.placed and not read_labels(srv.csv)[3].right.placed
    finally:
        srv.stop()

    srv2 = Server(root, "alice")   # the lock died with the killed process
    try:
        page, requests = open_page(browser, srv2.url)
        assert current_frame(page) == 3
        assert page.evaluate("window.labeltool.state.active") == "right"
        find_intruder(page, truth[3])
        click_uv(page, *t3[1])
        press(page, "Enter")
        labs = read_labels(srv2.csv)
        assert_label_near(labs[3], t3, truth[3], crop3["magnification"])
        assert sorted(f for f, lab in labs.items() if lab.done) == [0, 1, 2, 3, 4]
        for f in (0, 2):
            assert (labs[f].left.u, labs[f].right.v) == (clicked[f].left.u, clicked[f].right.v)
        assert all(lab.annotator == "alice" and lab.seconds_spent > 0 for f, lab in labs.items() if f < 4)

        # review mode shows the ground truth of a done frame
        page.keyboard.press("u")   # every frame done: stays, shows a message
        page.keyboard.press("v")
        page.wait_for_function("document.getElementById('review-info').textContent.includes('gt left')")
        info = page.locator("#review-info").inner_text()
        f = current_frame(page)
        assert f"{truth[f]['left'][0]:.3f}" in info
        err = [float(x) for x in re.findall(r"([0-9.]+) px", info.split("your error:")[1])]
        assert len(err) == 2 and max(err) <= 0.5
        assert not requests.errors, requests.errors
        page.close()
    finally:
        srv2.stop()


def test_two_annotators_side_by_side(browser, dataset):
    root, truth = dataset
    rng = np.random.default_rng(5)
    alice, bob = Server(root, "alice"), Server(root, "bob", entry="vsaa.cli")
    try:
        pa, _ = open_page(browser, alice.url)
        pb, _ = open_page(browser, bob.url)
        _, ta, crop = label_frame_by_clicks(pa, truth, rng)
        alice_bytes = alice.csv.read_bytes()
        _, tb, _ = label_frame_by_clicks(pb, truth, rng)
        press(pb, "Enter")
        label_frame_by_clicks(pb, truth, rng)
        n = saves(pb)
        pb.click("#btn-done")                  # the button, then Enter: done stays on, next unlabelled
        wait_idle(pb, n + 1)
        assert read_labels(bob.csv)[1].done
        pb.keyboard.press("Enter")
        pb.wait_for_function("window.labeltool.state.frame === 2 && window.labeltool.idle()")
        assert read_labels(bob.csv)[1].done
        assert alice.csv.read_bytes() == alice_bytes
        la, lb = read_labels(alice.csv), read_labels(bob.csv)
        assert set(la) == {0} and set(lb) == {0, 1}
        assert {lab.annotator for lab in lb.values()} == {"bob"}
        assert_label_near(la[0], ta, truth[0], crop["magnification"])
        assert_label_near(lb[0], tb, truth[0], crop["magnification"])
        pa.close()
        pb.close()
    finally:
        alice.stop()
        bob.stop()


FIXTURE = Path(__file__).resolve().parent / "fixtures" / "tiny-sweep"


@pytest.mark.skipif(not (FIXTURE / "metadata.json").is_file(), reason=f"rendered fixture {FIXTURE} not present")
def test_expert_on_rendered_fixture(browser, tmp_path):
    """The scripted expert on the renderer's 1920x1080 fixture (intruder 8-22 px wide at 1 km)."""
    import shutil

    from labeltool.data import LabelDataset
    from labeltool.report import agreement_report
    root = tmp_path / "tiny-sweep"
    root.mkdir()
    for name in ("metadata.json", "groundtruth.csv", "frames", "masks"):
        src = FIXTURE / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, root / name)
    ds = LabelDataset(root)
    truth = {}
    for f in ds.frames:
        left, right, lv, rv = ds.groundtruth_tips(f)
        if lv and rv:
            truth[f] = {"left": np.array(left), "right": np.array(right)}
    assert truth, "fixture has no frame with both tips visible"
    rng = np.random.default_rng(17)
    srv = Server(root, "expert")
    try:
        page, requests = open_page(browser, srv.url)
        for _ in range(len(ds.frames)):
            f = current_frame(page)
            if f in truth:
                _, targets, crop = label_frame_by_clicks(page, truth, rng)
                assert_label_near(read_labels(srv.csv)[f], targets, truth[f], crop["magnification"])
            press(page, "Enter")
        assert not [r for r in requests if "/api/review" in r]
        page.close()
    finally:
        srv.stop()
    rep = agreement_report(root, ["expert"])
    (row,) = rep.annotators
    assert row["n_compared"] == len(truth)
    assert row["tip_err_max_px"] <= 0.3 + 0.5 / 12 * np.sqrt(2) + 1e-3
    assert row["alpha_err_vs_gt_tips_mean_abs_deg"] is not None
