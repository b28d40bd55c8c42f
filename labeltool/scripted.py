#!/usr/bin/env python
"""A scripted stand-in for a human expert, driving the labelling tool over its HTTP API.

Until a real expert has labelled a dataset, notebook 03 needs "labelled" wingtips that went through the
same path as a person's: the labelling tool's server (``labeltool.server``: crop window, payload
validation, atomic per-change saves into ``<dataset>/labels/<annotator>.csv``). This script opens the
tool on a dataset exactly as ``vsaa label`` does (127.0.0.1, a free port), and for every frame

1. asks the tool for the frame and its crop window (``GET /api/frame/N``), as the page does;
2. "clicks" each wingtip at the **ground-truth tip plus click noise** (the stated model below), snapped
   to the tool's click resolution (one screen pixel = ``1 / magnification`` image px), clipped to the
   image;
3. sends the label with ``PUT /api/labels/N`` (JSON, same origin) marked done.

Click-noise model (stated in every notebook that uses these labels): each coordinate of each tip is the
ground-truth projection plus independent Gaussian noise of standard deviation ``sigma_px`` (default
0.3 px, the precision the labelling tool's benchmark uses for a careful expert), then quantised to the
crop's click resolution; with probability ``swap_probability`` (default 0.5: a person often cannot tell
the intruder's left wing from its right) the two tips are stored in the other order. A tip the ground
truth marks as not visible is stored as ``out_of_frame`` without a position. This is **not** a human:
it knows the true tips and has no bias; its labels bound what a perfect, unbiased expert could reach.

The annotator name starts with ``scripted`` so that readers (notebook 03) can tell it from a real
expert's file, which they always prefer.

Usage::

    .venv/bin/python -m labeltool.scripted DATASET_DIR [--annotator scripted-expert]
        [--sigma-px 0.3] [--seed 0] [--overwrite]
"""

from __future__ import annotations

import argparse
import http.client
import json
import sys
from pathlib import Path

import numpy as np

SCRIPTED_PREFIX = "scripted"
DEFAULT_ANNOTATOR = "scripted-expert"

__all__ = ["DEFAULT_ANNOTATOR", "SCRIPTED_PREFIX", "annotate", "click_noise_model", "labels_for", "main"]


def click_noise_model(sigma_px: float = 0.3, swap_probability: float = 0.5) -> str:
    """One-sentence statement of the click-noise model (for notebooks and reports)."""
    return (f"ground-truth tip + independent Gaussian noise of sigma {sigma_px:g} px per coordinate, snapped "
            f"to the labelling tool's click resolution (1/magnification px of its crop), tips stored in "
            f"swapped order with probability {swap_probability:g}; driven through the labelling tool's HTTP "
            "API (no human involved)")


def _request(conn, method, path, body=None, host=""):
    headers = {"Host": host}
    data = None
    if body is not None:
        data = json.dumps(body).encode("utf-8")
        headers.update({"Content-Type": "application/json", "Content-Length": str(len(data)),
                        "Origin": f"http://{host}"})
    conn.request(method, path, body=data, headers=headers)
    resp = conn.getresponse()
    payload = resp.read()
    if resp.status != 200:
        raise RuntimeError(f"labelling tool: {method} {path} -> {resp.status}: {payload[:200]!r}")
    return json.loads(payload)


def annotate(dataset_root, annotator: str = DEFAULT_ANNOTATOR, *, sigma_px: float = 0.3,
             swap_probability: float = 0.5, seed: int = 0, overwrite: bool = False) -> Path:
    """Label every frame of ``dataset_root`` through the labelling tool; returns the label CSV path.

    Parameters
    ----------
    dataset_root : str or Path
        A SPEC §5 dataset with ``groundtruth.csv`` (intruder tips).
    annotator : str
        Must start with ``scripted`` (so it is never taken for a human expert).
    sigma_px : float
        Click noise per coordinate, px (>= 0).
    swap_probability : float
        Probability of storing the tips in swapped order, in [0, 1].
    seed : int
    overwrite : bool
        Relabel frames that already have a label from this annotator (default: keep them: resumable).

    Raises
    ------
    ValueError
        Bad arguments, or a dataset without wingtip ground truth.
    """
    from labeltool.server import make_server, serve_in_thread

    if not str(annotator).startswith(SCRIPTED_PREFIX):
        raise ValueError(f"annotator: {annotator!r} is not allowed; a scripted annotator's name must start "
                         f"with {SCRIPTED_PREFIX!r}")
    if not (np.isfinite(sigma_px) and sigma_px >= 0):
        raise ValueError(f"sigma_px: {sigma_px!r} is not allowed; expected a finite value >= 0")
    if not 0 <= swap_probability <= 1:
        raise ValueError(f"swap_probability: {swap_probability!r} is not allowed; expected in [0, 1]")
    import pandas as pd
    root = Path(dataset_root)
    gt = pd.read_csv(root / "groundtruth.csv").set_index("frame")
    need = ["left_u", "left_v", "right_u", "right_v"]
    if not all(c in gt.columns for c in need):
        raise ValueError(f"dataset_root: {root} has no wingtip ground truth (columns {need}); a flyover?")
    rng = np.random.default_rng(seed)
    srv = make_server(root, annotator)
    serve_in_thread(srv)
    host = f"{srv.server_address[0]}:{srv.server_address[1]}"
    conn = http.client.HTTPConnection(srv.server_address[0], srv.server_address[1], timeout=30)
    try:
        session = _request(conn, "GET", "/api/session", host=host)
        W, H = session["width_px"], session["height_px"]
        for item in session["frames"]:
            f = int(item["frame"])
            if item["done"] and not overwrite:
                continue
            info = _request(conn, "GET", f"/api/frame/{f}", host=host)
            row = gt.loc[f]
            if info["crop"]["source"] == "image_centre":
                # as a person does: find the intruder in the whole-frame view and click it there (the
                # tool never centres its crop on the ground truth); a click in the overview lands on
                # whole pixels of the image
                seen = [np.array([row[f"{s}_u"], row[f"{s}_v"]], float) for s in ("left", "right")
                        if bool(row.get(f"{s}_visible", True)) and np.isfinite(row[f"{s}_u"])]
                if seen:
                    c = np.clip(np.round(np.mean(seen, axis=0)), 0, [W - 1, H - 1])
                    info = _request(conn, "GET", f"/api/frame/{f}?u={c[0]:.0f}&v={c[1]:.0f}", host=host)
            mag = max(1, int(info["crop"]["magnification"]))
            tips = []
            for side in ("left", "right"):
                vis = bool(row.get(f"{side}_visible", True)) and np.isfinite(row[f"{side}_u"])
                if not vis:
                    tips.append({"u": None, "v": None, "state": "out_of_frame"})
                    continue
                uv = np.array([row[f"{side}_u"], row[f"{side}_v"]], float) + rng.normal(0.0, sigma_px, 2)
                # the click lands on a screen pixel: u = x0 + (x + 0.5) / mag - 0.5 with integer x
                x0 = np.array([info["crop"]["x0_px"], info["crop"]["y0_px"]], float)
                screen = np.round((uv - x0 + 0.5) * mag - 0.5)
                uv = x0 + (screen + 0.5) / mag - 0.5
                uv = np.clip(uv, -0.5, [W - 0.5, H - 0.5])
                tips.append({"u": float(uv[0]), "v": float(uv[1]), "state": "visible"})
            if rng.random() < swap_probability:
                tips = tips[::-1]
            _request(conn, "PUT", f"/api/labels/{f}", {"left": tips[0], "right": tips[1], "done": True,
                                                       "seconds_spent": 0.0}, host=host)
    finally:
        conn.close()
        srv.shutdown()
        srv.server_close()
    return root / "labels" / f"{annotator}.csv"


def labels_for(dataset_root, scratch_dir, *, annotator: str = "", sigma_px: float = 0.3, seed: int = 0):
    """The label file a comparison should use for one dataset, and whether a person made it.

    A human expert's file (``labels/NAME.csv`` whose name does not start with ``scripted`` or ``auto``)
    always wins; else an existing scripted annotator's file; else the scripted annotator labels a scratch
    copy of the dataset under ``scratch_dir`` (the dataset itself is never written to).

    Parameters
    ----------
    dataset_root : str or Path
    scratch_dir : str or Path
        Where the copy goes (``scratch_dir/<dataset name>``; replaced if present).
    annotator : str
        A specific ``labels/<annotator>.csv`` to use; empty chooses as above.
    sigma_px, seed : click noise and seed of the scripted annotator.

    Returns
    -------
    path : Path
    kind : {'expert', 'scripted'}
    """
    import shutil
    root = Path(dataset_root)
    lab = root / "labels"
    files = sorted(lab.glob("*.csv")) if lab.is_dir() else []
    if annotator:
        p = lab / f"{annotator}.csv"
        if not p.is_file():
            raise ValueError(f"annotator: {p} does not exist; label files here: {[f.stem for f in files]}")
        return p, "scripted" if annotator.startswith(SCRIPTED_PREFIX) else "expert"
    experts = [p for p in files if not p.stem.startswith((SCRIPTED_PREFIX, "auto"))]
    if experts:
        return experts[0], "expert"
    scripted = [p for p in files if p.stem.startswith(SCRIPTED_PREFIX)]
    if scripted:
        return scripted[0], "scripted"
    scratch = Path(scratch_dir) / root.name
    shutil.rmtree(scratch, ignore_errors=True)
    scratch.mkdir(parents=True)
    for name in ("metadata.json", "groundtruth.csv"):
        shutil.copy2(root / name, scratch / name)
    for sub in ("frames", "masks"):
        if (root / sub).is_dir():
            shutil.copytree(root / sub, scratch / sub)
    return annotate(scratch, sigma_px=sigma_px, seed=seed), "scripted"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m labeltool.scripted", description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", metavar="DIR")
    ap.add_argument("--annotator", default=DEFAULT_ANNOTATOR)
    ap.add_argument("--sigma-px", type=float, default=0.3)
    ap.add_argument("--swap-probability", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--overwrite", action="store_true")
    a = ap.parse_args(argv)
    try:
        path = annotate(a.dataset, a.annotator, sigma_px=a.sigma_px, swap_probability=a.swap_probability,
                        seed=a.seed, overwrite=a.overwrite)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
