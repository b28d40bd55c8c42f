"""Ground truth in the schema of Amazon's Airborne Object Tracking (AOT) challenge.

Facts taken from the challenge's public starter kit and evaluation code (``core/flight.py``,
``core/frame.py``, ``core/airborne_object_location.py``, ``core/metrics/airborne_metrics/*``):

- ``groundtruth.json`` is ``{"metadata": {...}, "samples": {flight_id: {"metadata": {...}, "entities":
  [...]}}}``; a flight's metadata has ``data_path, fps, number_of_frames, duration`` (milliseconds:
  1199 frames at 10 fps -> 119900.0) and ``resolution {height, width}``; the metrics read the
  resolution to clip boxes.
- One entity per frame *and* object: ``time`` (int, ns), ``blob {frame, range_distance_m}``, ``id``
  (object name such as ``Airplane1``, ``Bird2``), ``bb``, ``labels {is_above_horizon}``,
  ``flight_id``, ``img_name``. A frame without any object still has one entity, without ``id`` and
  ``bb`` (the loader tests ``'id' in entity``; the metrics keep such frames to count the images
  evaluated, for false positives per image).
- ``bb`` is ``[left, top, width, height]``: the metrics compute ``gt_left = bb[0]``, ``gt_top = bb[1]``,
  ``gt_right = bb[0] + bb[2]``, ``gt_bottom = bb[1] + bb[3]`` and the area as width x height; a zero
  area box is dropped. (SPEC §7.5 and issue 17 write "[top, left, width, height]"; the code decides.)
- ``range_distance_m`` is a number for *planned* intruders and NaN for the others; the metrics select
  planned intruders with ``range_distance_m == range_distance_m``.
- ``is_above_horizon`` is 1 (above), -1 (below) or 0 (unclear); the encounter scores split on it.
- ``img_name`` is ``str(time) + flight_id + ".png"``, the file in ``Images/<flight_id>/``; the metrics
  join detections to the truth on ``flight_id, frame, img_name``.

What this writer decides for synthetic data (documented liberties):

- ``flight_id`` is the dataset id with characters other than letters, digits, ``-`` and ``_``
  replaced by ``_`` (AOT's are 32 hex digits; the metrics treat them as opaque strings).
- ``time`` is ``round(t_s * 1e9)``: nanoseconds since the scenario's start, not since the UNIX epoch
  (only differences and order matter to the metrics).
- ``bb`` is the exact mask's bounding box in continuous coordinates with the image's top-left corner
  at (0, 0) (the same numbers as COCO's ``bbox``), not a hand-drawn box; a frame whose mask is empty
  (intruder out of view, hidden or under a pixel) has no object entity.
- ``range_distance_m`` is ``range_m`` of ``groundtruth.csv`` (to the midpoint of the wingtips); every
  intruder is "planned". ``id`` is ``Airplane1``.
- ``is_above_horizon`` comes from the ground truth, not from an annotator: see :func:`horizon_label`.
- A file whose flights have no object at all (only intruder-free flyovers) cannot be read by the
  challenge's normaliser, which indexes the ``bb`` column; merge such flights with encounter flights
  (:func:`merge_aot_groundtruth`) before running its metrics.
- Extra per-entity fields, ignored by AOT's tools: ``frame_file`` (``frames/NNNNNN.png`` relative to
  the dataset folder) and, for object entities, ``span_px`` (wingtip span in pixels) when known and,
  with ``aot_groundtruth(..., real_background=True)``, ``real_background`` (``sky`` / ``skyline`` /
  ``terrain``: what is really behind the intruder, :mod:`vsaa.background`; ``is_above_horizon`` stays
  AOT's geometric definition) and ``background_terrain_m`` (distance to that terrain, when hit).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable

import numpy as np

from ..dataset import Dataset, frame_name
from .coco import encode_mask
from .source import ExportSource, open_source

__all__ = [
    "AOT_OBJECT_ID",
    "EARTH_RADIUS_M",
    "aot_groundtruth",
    "aot_img_name",
    "flight_id_of",
    "horizon_dip_deg",
    "horizon_label",
    "merge_aot_groundtruth",
    "validate_aot_groundtruth",
]

AOT_OBJECT_ID = "Airplane1"
EARTH_RADIUS_M = 6_371_000.0
_FLIGHT_ID_BAD = re.compile(r"[^A-Za-z0-9_-]")


def flight_id_of(dataset_id: str) -> str:
    """AOT ``flight_id`` of a dataset: its id with unsafe characters replaced by ``_``."""
    fid = _FLIGHT_ID_BAD.sub("_", str(dataset_id))
    if not fid:
        raise ValueError(f"dataset_id: {dataset_id!r} gives an empty flight id")
    return fid


def aot_img_name(time_ns: int, flight_id: str) -> str:
    """AOT image name: ``str(time) + flight_id + '.png'``."""
    return f"{int(time_ns)}{flight_id}.png"


def horizon_dip_deg(height_m: float) -> float:
    """Depression of the visible horizon below the level plane for an eye ``height_m`` above a
    spherical Earth: ``acos(R / (R + h))`` (0 at or below the ground). 0.56 deg at 300 m."""
    h = max(float(height_m), 0.0)
    return math.degrees(math.acos(EARTH_RADIUS_M / (EARTH_RADIUS_M + h)))


def horizon_label(mask, K, cam_from_world, *, margin_px: float = 1.0) -> int:
    """AOT ``is_above_horizon`` of a silhouette, from the ground truth.

    Every intruder pixel's line of sight is compared with the visible horizon of a spherical Earth
    seen from the camera's height above the world origin's ground level (NED ``d = 0``):
    1 when the whole silhouette, grown by ``margin_px`` pixels of angle, lies above it, -1 when it lies
    below it, 0 ("unclear", as AOT's annotators mark it) when it straddles or touches it. Terrain
    relief rising above the horizon line is not modelled.

    Parameters
    ----------
    mask : (H, W) bool ndarray
        Non-empty silhouette.
    K : (3, 3) ndarray
    cam_from_world : RigidTransform
    margin_px : float
        Angular margin in pixels (at the image centre) on both sides of the silhouette.

    Returns
    -------
    int
        1, 0 or -1.
    """
    ys, xs = np.nonzero(np.asarray(mask))
    if len(xs) == 0:
        raise ValueError("mask: empty silhouette has no horizon label")
    K = np.asarray(K, dtype=np.float64)
    rays_cam = np.linalg.solve(K, np.stack([xs, ys, np.ones_like(xs)]).astype(np.float64))  # (3, N)
    d = cam_from_world.R.T @ rays_cam  # world NED directions
    elev = np.degrees(np.arctan2(-d[2], np.hypot(d[0], d[1])))
    height_m = -float(cam_from_world.centre[2])
    horizon = -horizon_dip_deg(height_m)
    margin_deg = math.degrees(math.atan(margin_px / K[0, 0]))
    if elev.min() - margin_deg > horizon:
        return 1
    if elev.max() + margin_deg < horizon:
        return -1
    return 0


def _frame_interval_s(t_s: np.ndarray) -> float | None:
    if len(t_s) < 2:
        return None
    dt = np.diff(np.sort(t_s))
    dt = dt[dt > 0]
    return float(np.median(dt)) if len(dt) else None


def aot_groundtruth(dataset, *, real_background: bool = False) -> dict:
    """AOT ``groundtruth.json`` document of one dataset (one flight).

    Parameters
    ----------
    dataset : vsaa.dataset.Dataset, vsaa.export.source.ExportSource or path
        An encounter, sweep or flyover dataset (checked by :func:`vsaa.export.source.open_source`:
        masks and frames present).
    real_background : bool
        Add ``real_background`` / ``background_terrain_m`` to the object entities (lines of sight cast
        against the rendered terrain; needs the world's terrain data, cached per dataset).

    Returns
    -------
    dict
        ``{"metadata", "samples": {flight_id: {"metadata", "entities"}}}``, JSON-ready (a flyover has
        only object-free entities). See the module docstring for every field.

    Raises
    ------
    vsaa.dataset.DatasetError
        A dataset that cannot be exported (no masks, frames missing, a calibration scene).
    """

    if isinstance(dataset, ExportSource):
        src = dataset
    else:
        src = open_source(dataset.root if isinstance(dataset, Dataset) else dataset)
    ds = src.dataset
    fid = flight_id_of(ds.dataset_id)
    gt = ds.groundtruth.sort_values("frame")
    t_s = gt["t_s"].to_numpy(dtype=np.float64)
    dt = _frame_interval_s(t_s)
    n = len(gt)
    real = None
    if real_background and src.has_intruder:
        from ..background import background_table
        real = background_table(ds).set_index("frame")
    entities = []
    for row in gt.itertuples(index=False):
        f = int(row.frame)
        time_ns = round(float(row.t_s) * 1e9)
        base = {"time": time_ns, "blob": {"frame": f}, "flight_id": fid, "img_name": aot_img_name(time_ns, fid),
                "frame_file": f"frames/{frame_name(f)}"}
        mask = src.mask(f) if src.has_intruder else None
        if mask is None or not mask.any():
            entities.append(base)
            continue
        _, _, bbox = encode_mask(mask)
        ent = {"time": time_ns,
               "blob": {"frame": f, "range_distance_m": float(row.range_m)},
               "id": AOT_OBJECT_ID,
               "bb": bbox,
               "labels": {"is_above_horizon": horizon_label(mask, ds.K, ds.cam_from_world(f))},
               "flight_id": fid,
               "img_name": base["img_name"],
               "frame_file": base["frame_file"]}
        span = getattr(row, "span_px", None)
        if span is not None and np.isfinite(span):
            ent["span_px"] = float(span)
        if real is not None and f in real.index and real.at[f, "real_background"]:
            ent["real_background"] = str(real.at[f, "real_background"])
            if np.isfinite(real.at[f, "bg_terrain_m"]):
                ent["background_terrain_m"] = float(real.at[f, "bg_terrain_m"])
        entities.append(ent)
    fps = (1.0 / dt) if dt else None
    sample_meta = {"data_path": f"Images/{fid}/", "fps": fps, "number_of_frames": n,
                   "duration": float(n * dt * 1000.0) if dt else 0.0,
                   "resolution": {"height": src.height_px, "width": src.width_px}}
    return {"metadata": _document_metadata(), "samples": {fid: {"metadata": sample_meta, "entities": entities}}}


def _document_metadata() -> dict:
    return {"source": "vsaa synthetic renders (exact masks and poses)", "schema": "Amazon Airborne Object "
            "Tracking challenge groundtruth.json", "bb": "[left, top, width, height], continuous pixels, image "
            "top-left corner at (0, 0)", "time": "ns since the scenario start (not the UNIX epoch)",
            "is_above_horizon": "from the ground truth: silhouette vs the visible horizon of a spherical Earth "
            "(1 above, -1 below, 0 straddling within 1 px)"}


def merge_aot_groundtruth(docs: Iterable[dict]) -> dict:
    """One ``groundtruth.json`` of several flights (datasets); flight ids must differ."""
    out = {"metadata": _document_metadata(), "samples": {}}
    for d in docs:
        for fid, sample in d["samples"].items():
            if fid in out["samples"]:
                raise ValueError(f"docs: flight id {fid!r} appears twice (the same dataset exported twice?)")
            out["samples"][fid] = sample
    return out


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def validate_aot_groundtruth(doc: dict) -> list[str]:
    """Check a document against the AOT ground-truth schema as the challenge's code reads it.

    Returns
    -------
    list of str
        Problems found, each naming the flight, the entity and the field; empty when valid.
    """
    errs: list[str] = []
    if not isinstance(doc, dict) or "samples" not in doc or "metadata" not in doc:
        return ["top level: needs 'metadata' and 'samples'"]
    if not isinstance(doc["samples"], dict) or not doc["samples"]:
        return ["samples: must be a non-empty mapping flight_id -> sample"]
    for fid, s in doc["samples"].items():
        meta = s.get("metadata", {})
        for k in ("data_path", "fps", "number_of_frames", "duration", "resolution"):
            if k not in meta:
                errs.append(f"{fid}: metadata.{k} is missing")
        res = meta.get("resolution", {})
        W, H = res.get("width"), res.get("height")
        if not (isinstance(W, int) and isinstance(H, int) and W > 0 and H > 0):
            errs.append(f"{fid}: metadata.resolution must hold positive integer width and height, got {res!r}")
            continue
        ents = s.get("entities")
        if not isinstance(ents, list) or not ents:
            errs.append(f"{fid}: entities must be a non-empty list")
            continue
        frames_seen, names, by_name, objs = set(), {}, {}, set()
        for i, e in enumerate(ents):
            where = f"{fid}: entities[{i}]"
            if not (isinstance(e.get("time"), int) and not isinstance(e.get("time"), bool)):
                errs.append(f"{where}: time must be an integer (ns), got {e.get('time')!r}")
            blob = e.get("blob", {})
            fr = blob.get("frame")
            if not (isinstance(fr, int) and fr >= 0):
                errs.append(f"{where}: blob.frame must be an integer >= 0, got {fr!r}")
            if e.get("flight_id") != fid:
                errs.append(f"{where}: flight_id {e.get('flight_id')!r} differs from the sample key {fid!r}")
            name = e.get("img_name")
            if not (isinstance(name, str) and name == aot_img_name(e.get("time", -1), fid)):
                errs.append(f"{where}: img_name must be str(time) + flight_id + '.png', got {name!r}")
            if fr in names and names[fr] != name:
                errs.append(f"{where}: frame {fr} has two image names")
            if name in by_name and by_name[name] != fr:
                errs.append(f"{where}: img_name {name!r} also names frame {by_name[name]}")
            names[fr] = name
            by_name[name] = fr
            frames_seen.add(fr)
            if "id" not in e:
                if "bb" in e:
                    errs.append(f"{where}: a bb without an object id")
                continue
            if not isinstance(e["id"], str) or not e["id"]:
                errs.append(f"{where}: id must be a non-empty string")
            if (fr, e["id"]) in objs:
                errs.append(f"{where}: object {e['id']!r} twice in frame {fr}")
            objs.add((fr, e["id"]))
            bb = e.get("bb")
            if not (isinstance(bb, list) and len(bb) == 4 and all(_is_num(x) and math.isfinite(x) for x in bb)):
                errs.append(f"{where}: bb must be 4 finite numbers [left, top, width, height], got {bb!r}")
            else:
                left, top, w, h = bb
                if not (w > 0 and h > 0):
                    errs.append(f"{where}: bb width and height must be > 0, got {bb!r}")
                if left < 0 or top < 0 or left + w > W or top + h > H:
                    errs.append(f"{where}: bb {bb!r} leaves the {W}x{H} image")
            lab = e.get("labels", {}).get("is_above_horizon")
            if lab not in (-1, 0, 1) or isinstance(lab, bool):
                errs.append(f"{where}: labels.is_above_horizon must be -1, 0 or 1, got {lab!r}")
            r = blob.get("range_distance_m")
            if not (_is_num(r) and (math.isnan(r) or r > 0)):
                errs.append(f"{where}: blob.range_distance_m must be a positive number (or NaN), got {r!r}")
        n = meta.get("number_of_frames")
        if isinstance(n, int) and n != len(frames_seen):
            errs.append(f"{fid}: metadata.number_of_frames {n} but {len(frames_seen)} frames have entities")
    return errs


def aot_text(doc: dict) -> str:
    """JSON text (NaN refused: our intruders are all planned)."""
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"
