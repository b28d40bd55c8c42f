"""Screenshot of the labelling page for the docs: ``python -m labeltool.screenshot DIR OUT.png``.

Starts the server on DIR for annotator ``screenshot`` (its labels go to DIR/labels/screenshot.csv:
use a copy or a fixture), places the two tips near the ground truth of the first frame with the
intruder, hovers the cursor to show the loupe and saves a PNG. Needs Debian's chromium and playwright.
"""

from __future__ import annotations

import argparse
import sys

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def take(dataset_root, out_png, *, annotator="screenshot", frame=None) -> None:
    """Write the screenshot ``out_png`` of the page on ``dataset_root``."""
    from playwright.sync_api import sync_playwright

    from .server import make_server, serve_in_thread
    srv = make_server(dataset_root, annotator)
    serve_in_thread(srv)
    try:
        ds = srv.dataset
        frames = [f for f in ds.frames if ds.groundtruth_tips(f) is not None
                  and all(abs(x) < 1e9 for x in ds.groundtruth_tips(f)[0])]
        if frame is None:
            frame = frames[0] if frames else ds.frames[0]
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
            page = browser.new_page(viewport={"width": 1240, "height": 860}, bypass_csp=True)
            page.goto(srv.url)
            page.wait_for_function("window.labeltool && window.labeltool.idle()")
            idx = ds.frames.index(frame)
            for _ in range(max(0, idx - ds.frames.index(page.evaluate('window.labeltool.state.frame')))):
                page.keyboard.press("n")
            page.wait_for_function(f"window.labeltool.state.frame === {frame} && window.labeltool.idle()")
            tips = ds.groundtruth_tips(frame)
            # as the annotator does: click the intruder in the whole-frame view to centre the crop
            mid = [(tips[0][k] + tips[1][k]) / 2 for k in (0, 1)]
            pt = page.evaluate(f"window.labeltool.contextPoint({mid[0]}, {mid[1]})")
            page.mouse.click(pt["x"], pt["y"])
            page.wait_for_function("window.labeltool.idle() && window.labeltool.crop().source === 'click'")
            box = page.locator("#view").bounding_box()
            crop = page.evaluate("window.labeltool.crop()")
            m = crop["magnification"]

            def xy(u, v):
                return box["x"] + (u - crop["x0_px"] + 0.5) * m, box["y"] + (v - crop["y0_px"] + 0.5) * m

            for (u, v) in tips[:2]:
                n = page.evaluate("window.labeltool.state.saves")
                page.mouse.click(*xy(u + 0.15, v - 0.1))
                page.wait_for_function(f"window.labeltool.state.saves > {n} && window.labeltool.idle()")
            x, y = xy(tips[1][0] - 1.5, tips[1][1] + 1.0)
            page.mouse.move(x, y)
            page.wait_for_timeout(200)
            page.screenshot(path=str(out_png))
            browser.close()
    finally:
        srv.shutdown()
        srv.server_close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m labeltool.screenshot", description=__doc__.splitlines()[0])
    ap.add_argument("dataset", metavar="DIR")
    ap.add_argument("out", metavar="OUT.png")
    ap.add_argument("--frame", type=int, default=None)
    args = ap.parse_args(argv)
    take(args.dataset, args.out, frame=args.frame)
    print(f"screenshot -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
