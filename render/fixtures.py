"""Render the committed test fixtures and the README pictures: ``python -m render.fixtures``.

Each fixture is ``vsaa render datasets/<scenario>.toml --out tests/fixtures/<name>`` with the scenario's
own seed (recorded in tests/fixtures/README.md and in each dataset's metadata.json). Existing complete
fixtures are kept (delete a folder to re-render it). Then one frame of each kind is copied to docs/.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

FIXTURES = [
    # (fixture folder, scenario file)
    ("calibration", "datasets/tiny-calibration.toml"),
    ("encounter", "datasets/tiny-encounter.toml"),
    ("flyover", "datasets/tiny-flyover.toml"),
    ("tiny-sweep", "datasets/tiny-sweep.toml"),
]

DOC_PICTURES = [
    # (fixture, frame, docs file)
    ("encounter", 3, "render_encounter.png"),
    ("tiny-sweep", 2, "render_sweep.png"),
    ("flyover", 0, "render_flyover.png"),
    ("calibration", 0, "render_calibration.png"),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m render.fixtures", description=__doc__)
    ap.add_argument("--only", nargs="*", default=None, help="fixture names to render (default: all)")
    args = ap.parse_args(argv)
    from vsaa.scenario import load_scenario

    from .engine import render_dataset

    for name, scen in FIXTURES:
        if args.only and name not in args.only:
            continue
        out = ROOT / "tests" / "fixtures" / name
        res = render_dataset(load_scenario(ROOT / scen), out, progress=True)
        print(f"{name}: {len(res.rendered)} rendered, complete={res.complete}", file=sys.stderr)
    docs = ROOT / "docs"
    docs.mkdir(exist_ok=True)
    for name, frame, fname in DOC_PICTURES:
        src = ROOT / "tests" / "fixtures" / name / "frames" / f"{frame:06d}.png"
        if not src.is_file():
            continue
        if name == "tiny-sweep":
            _sweep_picture(src, ROOT / "tests" / "fixtures" / name, frame, docs / fname)
        else:
            shutil.copyfile(src, docs / fname)
    return 0


def _sweep_picture(src, root, frame, dst):
    """The 1920x1080 frame at half size with an 8x inset of the intruder (15-20 px at 1 km)."""
    import cv2
    import pandas as pd

    img = cv2.imread(str(src))
    gt = pd.read_csv(root / "groundtruth.csv").set_index("frame").loc[frame]
    u, v = round(gt.centroid_u), round(gt.centroid_v)
    crop = img[v - 16:v + 16, u - 24:u + 24]
    inset = cv2.resize(crop, None, fx=8, fy=8, interpolation=cv2.INTER_NEAREST)
    small = cv2.resize(img, (960, 540), interpolation=cv2.INTER_AREA)
    h, w = inset.shape[:2]
    small[8:8 + h, 8:8 + w] = inset
    cv2.rectangle(small, (8, 8), (8 + w, 8 + h), (255, 255, 255), 1)
    cv2.rectangle(small, (u // 2 - 12, v // 2 - 8), (u // 2 + 12, v // 2 + 8), (255, 255, 255), 1)
    cv2.imwrite(str(dst), small)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
