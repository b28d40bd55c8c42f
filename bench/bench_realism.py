"""Realism of the rendered world, before and after FlightGear (issue 12): one command, both worlds.

    .venv/bin/python bench/bench_realism.py [--out reports/realism] [--frames 8] [--samples 8]
                                            [--worlds old new] [--picture docs/render_old_vs_new.png]

The same flyover scenario (the rotation study's image run: wvga_70 752x480 tilted 20 deg down, zigzag
at 150 m, frames 0.05 s apart, 8 spp, seed 29) is rendered in two worlds:

- ``old``: the first renderer's world (DEM, procedural flat-colour land cover and scatter);
- ``new``: FlightGear's scenery of Oahu, the path over downtown Honolulu (21.300 N, 157.850 W).

For each: median SIFT keypoints per frame (OpenCV SIFT, uncapped) and median matches per frame pair
(the rotation study's matcher, :class:`evaluation.rotation.images.MatchOptions`), the image-based
rotation error per solver at steps 1, 2, 4 (``evaluation.rotation.images.dataset_pairs``, as
``vsaa rotation-study --dataset``), the pixelized-points error of the same solvers for the same path
and frame pairs (SPEC §3 prism points projected with the same camera and rounded to the pixel grid),
``vsaa check``'s flyover test at SPEC §6.3's 0.1 CPAR, and seconds per frame. Renders are resumable
(``--out`` keeps them); timings are those of the run that rendered the frames. Writes
``realism.md`` / ``realism.json`` and a side-by-side picture (images from FlightGear data: GPL-2+).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

WORLDS = {
    "old": {"terrain": "dem", "dem_texture": "procedural"},
    # the same path over downtown Honolulu, 8 km east of PHNL (the airport's uniform grass and asphalt
    # hold few corners; the city is where a flyover over Oahu sees texture)
    "new": {"terrain": "flightgear", "origin_lat_deg": 21.300, "origin_lon_deg": -157.850},
}
STEPS = (1, 2, 4)


def scenario(world: str, frames: int, samples: int):
    from vsaa.scenario import parse_scenario

    return parse_scenario({
        "kind": "flyover", "name": f"realism-{world}", "seed": 29,
        "camera": {"preset": "wvga_70", "mount_pitch_deg": -20.0},
        "own": {"kind": "zigzag", "altitude_m": 150.0, "duration_s": 10.0},
        "frames": {"start_s": 2.0, "step": 5, "count": frames},
        "render": {"samples": samples}, "scene": WORLDS[world],
    }, source=f"bench_realism:{world}")


def render(world: str, out: Path, frames: int, samples: int) -> dict:
    from render.engine import render_dataset

    d = out / world
    timing = d / "timing.json"
    res = render_dataset(scenario(world, frames, samples), d, progress=False)
    if res.rendered:
        timing.write_text(json.dumps({"frames": len(res.rendered), "seconds": res.seconds,
                                      "s_per_frame_incl_build": res.seconds_per_frame}))
    return json.loads(timing.read_text()) if timing.is_file() else {}


def sift_figures(ds) -> dict:
    import cv2
    import numpy as np

    from evaluation.rotation.images import MatchOptions, detect, match_features

    sift = cv2.SIFT_create()
    mo = MatchOptions(detector="sift")
    kps, feats = [], {}
    for f in ds.frames:
        gray = cv2.cvtColor(ds.read_frame(int(f)), cv2.COLOR_RGB2GRAY)
        kps.append(len(sift.detect(gray, None)))
        feats[int(f)] = detect(gray, mo)
    fr = sorted(feats)
    matches = [len(match_features(feats[a], feats[b], mo)[0]) for a, b in itertools.pairwise(fr)]
    return {"median_keypoints": float(np.median(kps)), "median_matches_step1": float(np.median(matches)),
            "keypoints": kps, "matches_step1": matches}


def rotation_errors(ds) -> dict:
    """Median rotation error (CPAR) per step and solver on the rendered frames."""
    from evaluation.rotation.images import dataset_pairs

    pairs = dataset_pairs(ds, steps=STEPS)
    cpar = float(pairs["cpar_deg_px"].iloc[0])
    out = {}
    for (step, solver), g in pairs.groupby(["step", "solver"]):
        ok = g[g["ok"]]
        out.setdefault(int(step), {})[solver] = {"median_cpar": float(ok["rotation_err_deg"].median() / cpar),
                                                 "ok": f"{len(ok)}/{len(g)}"}
    return out


def pixelized_errors(ds, sc) -> dict:
    """The same solvers on SPEC §3 prism points rounded to pixels, for the same path and frame pairs."""
    import numpy as np

    from evaluation.rotation.geometry import rotation_angle_rad
    from evaluation.rotation.solvers import SOLVER_NAMES, solve
    from vsaa.camera import measure
    from vsaa.features import PrismOptions, prism_points, project_along
    from vsaa.scenario import plan_frames

    plan = plan_frames(sc)
    pts = prism_points(PrismOptions(seed=sc.seed))
    proj = project_along(pts, plan.own, plan.camera, plan.mount, frames=plan.sample_index)
    cpar = plan.camera.cpar_deg_per_px
    out = {}
    n = len(plan.sample_index)
    for step in STEPS:
        errs = {s: [] for s in SOLVER_NAMES}
        for i in range(n - step):
            j = i + step
            vis = proj.visible[i] & proj.visible[j]
            uv1 = measure(proj.uv[i][vis], "rounded")
            uv2 = measure(proj.uv[j][vis], "rounded")
            R_true = proj.R_cam_from_world[j] @ proj.R_cam_from_world[i].T
            for s in SOLVER_NAMES:
                r = solve(s, uv1, uv2, plan.camera.K)
                if r.ok:
                    errs[s].append(np.degrees(rotation_angle_rad(r.R_cam2_from_cam1 @ R_true.T)))
        out[step] = {s: {"median_cpar": float(np.median(e) / cpar) if e else float("nan"),
                         "n_points": int((proj.visible[0]).sum())} for s, e in errs.items()}
    return out


def picture(out: Path, dst: Path, frame: int = 0):
    import cv2
    import numpy as np

    imgs = []
    for w in ("old", "new"):
        im = cv2.imread(str(out / w / "frames" / f"{frame:06d}.png"))
        cv2.putText(im, {"old": "before: DEM, procedural colours", "new": "after: FlightGear Oahu (Honolulu)"}[w],
                    (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2, cv2.LINE_AA)
        imgs.append(im)
    both = np.hstack(imgs)
    dst.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(dst), cv2.resize(both, None, fx=0.75, fy=0.75, interpolation=cv2.INTER_AREA))


def markdown(res: dict) -> str:
    w = [k for k in ("old", "new") if k in res]
    L = ["# Realism before / after (bench/bench_realism.py)", "",
         "Same flyover scenario, camera (wvga_70, 752x480, CPAR 0.0931 deg/px), samples and seed in both worlds.", "",
         "| figure | " + " | ".join(w) + " | new / old |", "| --- |" + " --- |" * (len(w) + 1)]

    def row(name, key, fmt="{:.0f}"):
        vals = [res[k][key] for k in w]
        ratio = f"{vals[-1] / vals[0]:.2f}x" if len(vals) == 2 and vals[0] else "-"
        L.append(f"| {name} | " + " | ".join(fmt.format(v) for v in vals) + f" | {ratio} |")

    row("median SIFT keypoints per frame", "median_keypoints")
    row("median SIFT matches per pair (step 1)", "median_matches_step1")
    row("seconds per frame (incl. scene build, this run)", "s_per_frame", "{:.1f}")
    L += ["", "Median rotation error on rendered frames / pixelized points of the same path, in CPAR:", "",
          "| step | solver | " + " | ".join(f"{k} frames" for k in w) + " | pixelized points |",
          "| --- | --- |" + " --- |" * (len(w) + 1)]
    for step in STEPS:
        for s in sorted(res[w[-1]]["rotation"][step]):
            vals = [res[k]["rotation"][step][s]["median_cpar"] for k in w]
            pix = res[w[-1]]["pixelized"][step][s]["median_cpar"]
            L.append(f"| {step} | {s} | " + " | ".join(f"{v:.3g}" for v in vals) + f" | {pix:.3g} |")
    L += ["", "`vsaa check` flyover test at 0.1 CPAR (SPEC §6.3):", ""]
    for k in w:
        c = res[k]["check"]
        L.append(f"- {k}: {'PASS' if c['ok'] else 'FAIL'} — {c['summary']}")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "reports" / "realism"))
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--worlds", nargs="+", default=["old", "new"], choices=sorted(WORLDS))
    ap.add_argument("--picture", default=None, help="write the side-by-side picture here (e.g. docs/...png)")
    args = ap.parse_args(argv)
    if args.frames < 5:
        raise SystemExit("--frames: at least 5 (steps 1, 2, 4)")
    from render.check import check_flyover
    from vsaa.dataset import Dataset

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {}
    for w in args.worlds:
        t0 = time.perf_counter()
        timing = render(w, out, args.frames, args.samples)
        ds = Dataset.open(out / w)
        sc = scenario(w, args.frames, args.samples)
        chk = check_flyover(out / w, tol_cpar=0.1)
        res[w] = {**sift_figures(ds), "rotation": rotation_errors(ds), "pixelized": pixelized_errors(ds, sc),
                  "s_per_frame": timing.get("s_per_frame_incl_build", float("nan")),
                  "check": {"ok": bool(chk.ok), "summary": chk.summary, "figures": chk.figures}}
        print(f"{w}: {res[w]['median_keypoints']:.0f} keypoints, {res[w]['median_matches_step1']:.0f} matches "
              f"per pair, {res[w]['s_per_frame']:.1f} s/frame, check {'PASS' if chk.ok else 'FAIL'} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    (out / "realism.json").write_text(json.dumps(res, indent=1, default=float))
    (out / "realism.md").write_text(markdown(res))
    print(markdown(res))
    if args.picture and {"old", "new"} <= set(res):
        picture(out, Path(args.picture))
    return 0


if __name__ == "__main__":
    sys.exit(main())
