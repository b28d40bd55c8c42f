"""The per-frame wingtip table of a dataset (thesis 1.3): used by ``vsaa wingtips`` (:mod:`.cli`) and by the
1.3 study (:mod:`.study13`), which therefore need not import each other.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import pandas as pd

from .io import WINGTIP_COLUMNS

log = logging.getLogger("evaluation.direction.cli")

__all__ = ["wingtips_table"]


def wingtips_table(ds, frames=None, *, subpixel=False, roi_from_groundtruth=False, track=False, options=None,
                   progress=True, detections=None, window_options=None) -> pd.DataFrame:
    """Run the extractor on the frames of a dataset; one row per frame (columns ``WINGTIP_COLUMNS`` + extras).

    ``roi_from_groundtruth`` seeds the window at the ground-truth centroid; ``track`` at the previous
    frame's blob centroid, falling back to the full-frame candidate search when that fails;
    ``detections`` (a detections DataFrame, :mod:`evaluation.detection.io`): inside each frame's best declared
    detection window (:func:`evaluation.direction.window.extract_wingtips_in_window`, ``window_options``;
    ``options`` is then unused), and a frame without one is a failure ``no_detection`` (no full-frame
    fallback).
    """
    from .window import extract_wingtips_in_window
    from .wingtips import WingtipResult, extract_wingtips

    best = None
    if detections is not None:
        from evaluation.detection.io import best_detections
        best = best_detections(detections)

    frames = ds.frames if frames is None else np.asarray(frames)
    gt = ds.groundtruth.set_index("frame")
    rows = []
    t0 = time.perf_counter()
    last = None
    for k, f in enumerate(frames):
        img = ds.read_frame(int(f))
        hint = None
        if best is not None:
            hint = best.get(int(f))
            hint = None if hint is None else np.asarray(hint[:2], float)
        elif roi_from_groundtruth:
            hint = gt.loc[int(f), ["centroid_u", "centroid_v"]].to_numpy(float)
            if not np.all(np.isfinite(hint)):
                hint = None
        elif track and last is not None:
            hint = last
        if best is not None and hint is None:
            r = WingtipResult(ok=False, reason="no_detection")
        elif best is not None:
            # inside the detection's window: local background, adaptive threshold, trust checks
            r = extract_wingtips_in_window(img, hint, max(float(best[int(f)][2]), 1.0), window_options)
        else:
            r = extract_wingtips(img, roi_centre_uv=hint, options=options)
        if track and hint is not None and not r.ok:
            r = extract_wingtips(img, options=options)
        last = r.centroid_uv if r.ok else None
        a, b = (r.left_subpix_uv, r.right_subpix_uv) if subpixel else (r.left_uv, r.right_uv)
        rows.append({"frame": int(f), "left_u": a[0], "left_v": a[1], "right_u": b[0], "right_v": b[1],
                     "centroid_u": r.centroid_uv[0], "centroid_v": r.centroid_uv[1], "span_px": r.span_px,
                     "ok": r.ok, "reason": r.reason, "area_px": r.area_px, "background": r.background,
                     "variant": "subpixel" if subpixel else "extreme_pixels",
                     "alt_left_u": (r.left_uv if subpixel else r.left_subpix_uv)[0],
                     "alt_left_v": (r.left_uv if subpixel else r.left_subpix_uv)[1],
                     "alt_right_u": (r.right_uv if subpixel else r.right_subpix_uv)[0],
                     "alt_right_v": (r.right_uv if subpixel else r.right_subpix_uv)[1]})
        if progress and (k + 1) % 50 == 0:
            dt = time.perf_counter() - t0
            log.info("wingtips: %d/%d frames, %.1f frames/s", k + 1, len(frames), (k + 1) / dt)
    return pd.DataFrame(rows, columns=WINGTIP_COLUMNS + ["area_px", "background", "variant", "alt_left_u",
                                                         "alt_left_v", "alt_right_u", "alt_right_v"])
