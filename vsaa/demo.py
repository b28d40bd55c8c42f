"""``vsaa demo``: the main job on small built-in defaults, end to end, into one HTML report.

Stages, each run for real as its own ``vsaa`` command (so each is also reproducible by hand):

1. world model: own paths, an encounter, the feature-point scene;
2. render (Blender, Cycles CPU): ``datasets/tiny-encounter.toml``, ``tiny-sweep.toml`` and
   ``tiny-flyover.toml`` into ``<out>/datasets/`` (resumable: a second demo run renders nothing), then
   ``vsaa check`` on each;
3. thesis 1: the scripted annotator labels the sweep through the labelling tool, ``vsaa direction-study
   --quick`` on the rendered sweep and encounter with those labels (booklet vs ours), the label report;
4. thesis 2: ``vsaa rotation-study --quick`` (Table 1 beside the booklet's) and on the rendered flyover;
5. tracking: ``vsaa track`` on the rendered encounter and ``vsaa track-study --quick``;
6. detection: ``vsaa detect --method sense`` on the rendered encounter, ``vsaa track`` fed by those
   detections, and the encounter exported as AOT ``groundtruth.json`` and COCO keypoints;
7. the six notebooks in quick mode on the demo datasets (HTML);
8. ``<out>/index.html``: every thesis claim with our figure beside the booklet's.

A stage that fails is shown as failed in the report (with its error) and makes the command exit 1.
"""

from __future__ import annotations

import html
import logging
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger("vsaa.demo")

ROOT = Path(__file__).resolve().parents[1]
TINY = {"encounter": "tiny-encounter.toml", "sweep": "tiny-sweep.toml", "flyover": "tiny-flyover.toml"}


def register(subparsers, parents):
    p = subparsers.add_parser("demo", parents=parents, help="run the whole pipeline on small defaults",
                              description="Render tiny datasets, run the evaluations and write "
                                          "<out>/index.html (default reports/demo). About 10 minutes on 2 "
                                          "cores the first time; reruns reuse the rendered frames.")
    p.add_argument("--skip-render", action="store_true",
                   help="only the stages that need no Blender (world model, pure-geometry studies)")
    p.add_argument("--no-notebooks", action="store_true", help="skip executing the notebooks")
    p.set_defaults(func=run)


@dataclass
class Stage:
    title: str
    ok: bool = True
    seconds: float = 0.0
    html: str = ""
    errors: list = field(default_factory=list)


def _vsaa(*args, log_path: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "vsaa.cli", *map(str, args)]
    print(f"[demo] vsaa {' '.join(map(str, args))}", file=sys.stderr, flush=True)
    # Progress bars of long steps go to the terminal; the rest is kept in a log file per step.
    with open(log_path, "a", encoding="utf-8") as fh:
        fh.write(f"$ vsaa {' '.join(map(str, args))}\n")
        fh.flush()
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.PIPE, text=True, cwd=ROOT, check=False)
        fh.write(proc.stderr)
    return proc


def _run_stage(stage: Stage, steps, out: Path):
    t0 = time.time()
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    for args in steps:
        name = args[0]
        proc = _vsaa(*args, log_path=logs / f"{name}.log")
        if proc.returncode != 0:
            stage.ok = False
            tail = "\n".join(proc.stderr.strip().splitlines()[-12:])
            stage.errors.append(f"vsaa {' '.join(map(str, args))} exited {proc.returncode}:\n{tail}")
    stage.seconds += time.time() - t0


def run(args) -> int:
    out = Path(args.out or "reports/demo").resolve()
    out.mkdir(parents=True, exist_ok=True)
    seed = args.seed or 0
    t_start = time.time()
    stages: list[Stage] = []

    # 1. world model --------------------------------------------------------------------------------
    st = Stage("World model: flight paths, an encounter, the feature-point scene")
    _run_stage(st, [["world-report", "--out", out / "world", "--seed", seed]], out)
    st.html = ("<p>Own-aircraft paths at 100 Hz for 70 s from the kinematic coordinated-turn model (bank "
               "= atan(V&psi;&#775;/g), finite roll rate), an encounter defined by its closest point of "
               "approach, and the 350-point prism of the rotation study through the 752x480 / 70&deg; "
               "camera.</p>" + _images(out, sorted((out / "world").glob("*.png")))
               + _csv_table(out / "world" / "paths_summary.csv"))
    stages.append(st)

    ds = {k: out / "datasets" / k for k in TINY}
    rendered = not args.skip_render
    # 2. render + check --------------------------------------------------------------------------------
    if rendered:
        st = Stage("Rendered datasets (Blender Cycles, CPU) and their ground-truth checks")
        _run_stage(st, [["render", ROOT / "datasets" / TINY[k], "--out", ds[k]] for k in TINY], out)
        checks = []
        for k in TINY:
            report = out / f"check-{k}.txt"
            report.unlink(missing_ok=True)
            checks.append((k, _vsaa("check", ds[k], log_path=report).returncode))
        st.html = "<p>Each dataset in the SPEC &sect;5 format: frames, exact intruder masks, groundtruth.csv, " \
                  "metadata.json, COCO keypoints. <code>vsaa check</code>: checksums and the SPEC &sect;6 " \
                  "fidelity checks.</p><table class='tbl'><tr><th>dataset</th><th>scenario</th><th>frame 0</th>" \
                  "<th>mask 0</th><th>vsaa check</th></tr>"
        for k, rc in checks:
            st.html += (f"<tr><td>{k}</td><td><code>datasets/{TINY[k]}</code></td>"
                        f"<td><img src='{_rel(out, ds[k] / 'frames' / '000000.png')}' width=320></td>"
                        f"<td><img src='{_rel(out, ds[k] / 'masks' / '000000.png')}' width=160></td>"
                        f"<td>{'passed' if rc == 0 else f'FAILED (exit {rc})'} &mdash; "
                        f"<a href='check-{k}.txt'>report</a></td></tr>")
        st.html += "</table>"
        stages.append(st)

    # 3. thesis 1 ----------------------------------------------------------------------------------------
    st = Stage("Thesis 1: relative direction angle and wingtips (booklet vs ours)")
    steps = []
    label_csv = None
    if rendered:
        label_csv = ds["sweep"] / "labels" / "scripted-expert.csv"
        proc = subprocess.run([sys.executable, "-m", "labeltool.scripted", str(ds["sweep"]), "--seed", str(seed),
                               "--overwrite"], capture_output=True, text=True, cwd=ROOT, check=False)
        if proc.returncode != 0:
            st.ok = False
            st.errors.append("scripted annotator failed:\n" + proc.stderr[-2000:])
        steps += [["wingtips", ds["sweep"], "--out", out / "thesis1" / "wingtips-sweep.csv"],
                  ["direction", ds["sweep"], "--wingtips", out / "thesis1" / "wingtips-sweep.csv",
                   "--out", out / "thesis1" / "direction-sweep-automatic.csv"],
                  ["direction-study", "--quick", "--out", out / "thesis1" / "study", "--dataset", ds["sweep"],
                   "--labels", label_csv, "--seed", seed],
                  ["label-report", ds["sweep"], "--out", out / "thesis1" / "label-report.md"]]
    else:
        steps += [["direction-study", "--quick", "--out", out / "thesis1" / "study", "--seed", seed]]
    (out / "thesis1").mkdir(parents=True, exist_ok=True)
    _run_stage(st, steps, out)
    st.html = ("<p>Booklet statements (green) beside our figures (blue), from <code>vsaa direction-study "
               "--quick</code>. Labels: " + ("scripted annotator driven through the labelling tool (ground truth"
               " + 0.3 px Gaussian click noise; no human), file <code>labels/scripted-expert.csv</code>; a real "
               "expert's file replaces it." if rendered else "none (render skipped).") + "</p>"
               + _claims_table(out / "thesis1" / "study" / "summary.csv")
               + _images(out, sorted((out / "thesis1" / "study").glob("fig_*.png")))
               + (_markdown(out / "thesis1" / "label-report.md") if rendered else ""))
    stages.append(st)

    # 4. thesis 2 ----------------------------------------------------------------------------------------
    st = Stage("Thesis 2: camera rotation from feature points (Table 1 beside the booklet's)")
    steps = [["rotation-study", "--quick", "--out", out / "thesis2", "--seed", seed]]
    if rendered:
        steps.append(["rotation-study", "--out", out / "thesis2-images", "--dataset", ds["flyover"]])
    _run_stage(st, steps, out)
    st.html = ("<p><code>vsaa rotation-study --quick</code>: a 6 s path, steps 1, 5, 20, one camera (the full "
               "study is <code>make rotation-study</code>).</p>" + _markdown(out / "thesis2" / "table1.md"))
    if rendered:
        st.html += "<h3>On the rendered flyover (real features)</h3>" + _markdown(
            out / "thesis2-images" / "dataset.md")
    stages.append(st)

    # 5. tracking ----------------------------------------------------------------------------------------
    st = Stage("Tracking EKF and collision risk")
    steps = [["track-study", "--quick", "--out", out / "tracking", "--seed", seed]]
    if rendered:
        steps.append(["track", ds["encounter"], "--out", out / "tracking" / "rendered-encounter.csv"])
    _run_stage(st, steps, out)
    st.html = ("<p>Monte Carlo over simulated head-on, crossing and overtaking encounters (quick mode): NEES/NIS "
               "consistency, range error, alert timing.</p>"
               + _csv_table(out / "tracking" / "tracking_summary.csv")
               + _images(out, sorted((out / "tracking").glob("*.png"))))
    if rendered:
        st.html += "<h3>On the rendered encounter</h3>" + _csv_table(out / "tracking" / "rendered-encounter.csv")
    stages.append(st)

    # 6. detection (the "sense" half) and the field's exchange formats ----------------------------------
    if rendered:
        st = Stage("Detection on the rendered encounter, the chain fed by it, and AOT / COCO exports")
        det = out / "detection"
        det.mkdir(parents=True, exist_ok=True)
        detections = det / "sense.csv"
        _run_stage(st, [["detect", ds["encounter"], "--method", "sense", "--out", detections,
                         "--no-progress"],
                        ["track", ds["encounter"], "--source", "frames", "--detections", detections,
                         "--out", det / "track-from-detections.csv"],
                        ["export", ds["encounter"], "--format", "aot", "--out", det / "aot", "--force"],
                        ["export", ds["encounter"], "--format", "coco", "--out", det / "coco.json", "--force"]],
                   out)
        st.html = ("<p><code>vsaa detect --method sense</code> (the fused stage a system would fly: above the "
                   "horizon line the thesis group's detector, reconstructed, with the confirmation stage, "
                   "isolated against the sky, 3 of 5 frames under a constant-velocity gate; below it the "
                   "whitened change against a ground-stabilised median of five earlier frames): one row per "
                   "candidate, <code>detected</code> = declared at its "
                   "operating point, <code>span_px</code> its span estimate, <code>box_*</code> its blob's "
                   "box where it isolates one; then "
                   "<code>vsaa track --source frames --detections</code> takes each frame's region of interest "
                   "from the best declared detection (a frame without one is a missed measurement). The "
                   "benchmark of the detectors on the encounter suite is <code>make detect-benchmark</code>. "
                   f"Exports: <a href='{_rel(out, det / 'aot')}'>AOT groundtruth.json</a>, "
                   f"<a href='{_rel(out, det / 'coco.json')}'>COCO keypoints</a>.</p>"
                   + _csv_table(detections) + "<h3>Track from the detections</h3>"
                   + _csv_table(det / "track-from-detections.csv"))
        stages.append(st)

    # 7. notebooks ---------------------------------------------------------------------------------------
    if not args.no_notebooks:
        st = Stage("Notebooks (quick mode on the demo datasets)")
        t0 = time.time()
        nb_args = [sys.executable, str(ROOT / "notebooks" / "run.py"), "--quick", "--out", str(out / "notebooks")]
        nb_args += ["--datasets", *map(str, ds.values())] if rendered else ["--fixtures"]
        proc = subprocess.run(nb_args, capture_output=True, text=True, cwd=ROOT, check=False)
        st.seconds = time.time() - t0
        if proc.returncode != 0:
            st.ok = False
            st.errors.append("notebooks/run.py failed:\n" + proc.stderr[-3000:])
        links = sorted((out / "notebooks").glob("[0-9]*.html"))
        st.html = "<ul>" + "".join(f"<li><a href='{_rel(out, p)}'>{html.escape(p.stem)}</a></li>" for p in links) + "</ul>"
        stages.append(st)

    _write_index(out, stages, time.time() - t_start)
    print(out / "index.html")
    failed = [s.title for s in stages if not s.ok]
    if failed:
        print(f"vsaa demo: {len(failed)} stage(s) failed: {'; '.join(failed)} (see {out / 'index.html'})",
              file=sys.stderr)
        return 1
    return 0


def _rel(out: Path, p: Path) -> str:
    return html.escape(Path(p).resolve().relative_to(out).as_posix())


def _images(out: Path, files) -> str:
    return "".join(f'<figure><img src="{_rel(out, f)}" style="max-width:100%">'
                   f"<figcaption>{html.escape(Path(f).name)}</figcaption></figure>"
                   for f in files if str(f).endswith(".png"))


def _csv_table(path: Path, max_rows: int = 40) -> str:
    import pandas as pd
    if not Path(path).is_file():
        return f"<p><i>{html.escape(Path(path).name)} was not produced.</i></p>"
    df = pd.read_csv(path).head(max_rows)
    return df.to_html(index=False, float_format=lambda x: f"{x:.4g}", border=0, classes="tbl", na_rep="")


def _claims_table(path: Path) -> str:
    import pandas as pd
    if not Path(path).is_file():
        return f"<p><i>{html.escape(Path(path).name)} was not produced.</i></p>"
    df = pd.read_csv(path)
    rows = "".join(
        f"<tr><td>{html.escape(str(r.claim))}</td><td class='booklet'>{html.escape(str(r.booklet))}</td>"
        f"<td class='ours'>{html.escape(str(r.ours))}</td><td>{'' if pd.isna(r.agrees) else r.agrees}</td></tr>"
        for r in df.itertuples())
    return ("<table class='tbl'><tr><th>claim</th><th>booklet</th><th>ours</th><th>agrees</th></tr>"
            f"{rows}</table>")


def _markdown(path: Path) -> str:
    import mistune
    if not Path(path).is_file():
        return f"<p><i>{html.escape(Path(path).name)} was not produced.</i></p>"
    return "<div class='md'>" + mistune.html(Path(path).read_text(encoding="utf-8")) + "</div>"


def _write_index(out: Path, stages, seconds: float) -> None:
    body = ""
    for s in stages:
        status = "" if s.ok else " <span class='fail'>(FAILED)</span>"
        errs = "".join(f"<pre class='err'>{html.escape(e)}</pre>" for e in s.errors)
        body += f"<section><h2>{html.escape(s.title)}{status}</h2><p class='t'>{s.seconds:.0f} s</p>{errs}{s.html}</section>"
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>vsaa demo report</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}}
table{{border-collapse:collapse;font-size:13px;margin:.5em 0}} td,th{{border:1px solid #ccc;padding:2px 6px;vertical-align:top}}
figure{{margin:1em 0;display:inline-block;max-width:49%}} .ours{{background:#eef}} .booklet{{background:#efe}}
.fail{{color:#b00}} pre.err{{background:#fee;padding:.5em;white-space:pre-wrap}} .t{{color:#777;font-size:12px}}</style>
</head><body><h1>Visual sense-and-avoid workbench: demo report</h1>
<p>Generated by <code>make demo</code> (<code>vsaa demo</code>) in {seconds:.0f} s. Booklet: T. Zsedrovits,
<i>Visual Sense-and-Avoid for Small Size Unmanned Aerial Vehicles</i>, PPKE ITK 2014. Every number below comes from
the commands named in its section; logs are in <code>logs/</code>.</p>{body}</body></html>"""
    (out / "index.html").write_text(page, encoding="utf-8")
