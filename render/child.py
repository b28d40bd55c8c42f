"""The Blender child of ``vsaa render`` (see :mod:`render.supervise`): renders in this process.

Usage (by the parent only): ``python -m render.child SCENARIO.json OUT FRAMES PROGRESS RESULT.json``.
Errors are one line on stderr with exit code 2; the result goes to ``RESULT.json``.
"""

from __future__ import annotations

import json
import logging
import signal
import sys


def main(argv) -> int:
    # This process runs in its own session; the parent owns Ctrl-C. Ignore a stray SIGINT so that bpy
    # never sees one while it starts (where it can crash); SIGTERM stays at its default (exit at once).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    spec, out, frames, progress, result_path = argv
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    from vsaa.dataset import atomic_write_text
    from vsaa.scenario import parse_scenario

    try:
        with open(spec, encoding="utf-8") as fh:
            sc = parse_scenario(json.load(fh), source="resolved scenario")
        from .engine import render_dataset

        res = render_dataset(sc, out, frames=frames or None, progress=progress == "1")
    except (ValueError, OSError) as exc:
        where = f"{exc.filename}: " if isinstance(exc, OSError) and exc.filename else ""
        print(f"vsaa render: error: {where}{exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        if "no GPU" in str(exc):
            print(f"vsaa render: error: {exc}", file=sys.stderr)
            return 2
        raise
    atomic_write_text(result_path, json.dumps({"out": str(res.out), "rendered": res.rendered,
                                               "skipped": res.skipped, "complete": res.complete,
                                               "seconds": res.seconds,
                                               "seconds_per_frame": res.seconds_per_frame}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
