"""``vsaa label``, ``vsaa label-export``, ``vsaa label-report`` (SPEC §9).

Registered from :mod:`vsaa.cli` through ``register(subparsers, parents)``; ``python -m labeltool``
runs the same commands without the rest of the workbench.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

log = logging.getLogger("vsaa.labeltool")

__all__ = ["main", "register", "run_export", "run_label", "run_report"]


def register(subparsers, parents):
    p = subparsers.add_parser(
        "label", parents=parents, help="label wingtips in the browser (serves DIR on 127.0.0.1)",
        description="Start the wingtip labelling tool on a dataset folder: a local web server on "
                    "127.0.0.1 that serves only DIR's frames and the tool's page, saving every change to "
                    "DIR/labels/NAME.csv at once. Prints its address; opens the browser unless --no-browser.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (SPEC §5)")
    p.add_argument("--annotator", required=True, metavar="NAME",
                   help="your name: letters, digits, _ and -; labels go to DIR/labels/NAME.csv")
    p.add_argument("--port", type=int, default=0, help="TCP port (default: 0 = any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; anything else exposes the dataset)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser, only print the address")
    p.add_argument("--automatic", action="append", default=[], metavar="FILE.csv",
                   help="automatic tips (`vsaa wingtips` output or a label CSV) to show in review mode only "
                        "(repeatable; DIR/labels/auto*.csv are shown too)")
    p.add_argument("--detections", default=None, metavar="FILE.csv",
                   help="a `vsaa detect` file: each frame's crop is centred on its best declared detection "
                        "(default: click the intruder in the overview to place the crop)")
    p.set_defaults(func=run_label)

    p = subparsers.add_parser(
        "label-export", parents=parents, help="export one annotator's wingtip labels as COCO keypoints",
        description="Write DIR/labels/NAME.csv as a COCO keypoints file (left_wingtip, right_wingtip; "
                    "v = 0/1/2) to --out (default DIR/labels/NAME.coco.json).")
    p.add_argument("dataset", metavar="DIR")
    p.add_argument("--annotator", required=True, metavar="NAME")
    p.set_defaults(func=run_export)

    p = subparsers.add_parser(
        "label-report", parents=parents, help="annotator error vs ground truth and between annotators",
        description="Per-annotator wingtip error against ground truth and between annotators, in pixels "
                    "and in alpha degrees (tips as an unordered pair). Prints Markdown; --out FILE writes "
                    "it (FILE.json: the full report with per-frame rows as JSON).")
    p.add_argument("dataset", metavar="DIR")
    p.add_argument("--annotators", nargs="*", default=None, metavar="NAME",
                   help="which label files (default: all in DIR/labels)")
    p.set_defaults(func=run_report)


def run_label(args) -> int:
    from .server import LOOPBACK_HOSTS, make_server
    server = make_server(args.dataset, args.annotator, host=args.host, port=args.port,
                         automatic=args.automatic, detections=args.detections)
    if args.host not in LOOPBACK_HOSTS:
        log.warning("binding %s: anyone who can reach this address can read the frames and write labels",
                    args.host)
    url = server.url
    n_done = sum(1 for lab in server.store.labels.values() if lab.done)
    print(f"vsaa label: {server.dataset.name}: {len(server.dataset.frames)} frames, {n_done} done by "
          f"{args.annotator}; labels -> {server.store.path}", flush=True)
    print(f"vsaa label: serving on {url}  (Ctrl+C to stop; every change is already saved)", flush=True)
    if not args.no_browser:
        import webbrowser
        try:
            webbrowser.open(url)
        except Exception as exc:  # noqa: BLE001 - a missing browser is not an error: the address is printed
            log.warning("could not open a browser (%s); open %s yourself", exc, url)
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        print("vsaa label: stopped; labels are saved", flush=True)
    finally:
        server.server_close()
    return 0


def run_export(args) -> int:
    from .data import LabelDataset
    from .report import coco_keypoints, write_json
    from .store import labels_dir, read_labels, validate_annotator
    validate_annotator(args.annotator)
    ds = LabelDataset(args.dataset)
    src = labels_dir(ds.root) / f"{args.annotator}.csv"
    if not src.is_file():
        raise ValueError(f"--annotator: {args.annotator!r} has no labels in {src}")
    out = Path(args.out) if args.out else labels_dir(ds.root) / f"{args.annotator}.coco.json"
    doc = coco_keypoints(ds, read_labels(src), args.annotator)
    write_json(out, doc)
    print(f"vsaa label-export: {len(doc['annotations'])} annotations over {len(doc['images'])} images -> {out}")
    return 0


def run_report(args) -> int:
    from .report import agreement_report, format_report, write_json
    if args.out:
        from vsaa.dataset import check_output_file
        check_output_file(args.out)
    rep = agreement_report(args.dataset, args.annotators)
    text = format_report(rep)
    if args.out:
        out = Path(args.out)
        if out.suffix == ".json":
            write_json(out, rep.to_dict())
        else:
            from .store import _atomic_write_text
            out.parent.mkdir(parents=True, exist_ok=True)
            _atomic_write_text(out, text)
        print(f"vsaa label-report: -> {out}")
    if not getattr(args, "quiet", False) or not args.out:
        sys.stdout.write(text)
    return 0


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m labeltool COMMAND ...``) with the workbench's shared options."""
    import argparse
    try:
        from vsaa.cli import common_parser
        parents = [common_parser()]
    except ImportError:  # pragma: no cover - vsaa is part of the same project
        parents = []
    parser = argparse.ArgumentParser(prog="python -m labeltool")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub, parents)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if getattr(args, "quiet", False) else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
