"""Parsed-mesh cache files: many small arrays packed into a few, so loading one costs one zip read per key.

A cache file holds a JSON ``meta`` and a list of records (dicts of arrays sharing the same keys). Each
key is stored once, all records concatenated along axis 0, with an offsets array (``-1`` marks a record
whose value is None). Files are written under a temporary name and renamed, so a killed writer never
leaves a half file under the final name; a cache that cannot be written (read-only) is simply skipped.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["load_records", "save_records"]


def save_records(path: Path, meta: dict, records: list[dict]) -> bool:
    """Write ``meta`` and ``records`` (dicts of ndarray or None, same keys) to ``path``; False if not writable."""
    keys = sorted({k for r in records for k in r})
    arrays = {"meta": np.array(json.dumps(meta))}
    for k in keys:
        vals = [r.get(k) for r in records]
        sizes = [-1 if v is None else len(v) for v in vals]
        present = [np.asarray(v) for v in vals if v is not None]
        arrays[f"{k}__off"] = np.array(sizes, np.int64)
        arrays[k] = np.concatenate(present) if present else np.zeros(0)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part.npz")
        np.savez(tmp, **arrays)
        tmp.replace(path)
        return True
    except OSError:
        return False


def load_records(path: Path) -> tuple[dict, list[dict]]:
    """Read a file written by :func:`save_records`: ``(meta, records)``; raises OSError/KeyError/ValueError."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            keys = [k[:-5] for k in z.files if k.endswith("__off")]
            cols = {k: (z[k], z[f"{k}__off"]) for k in keys}
    except (zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{path}: not a complete cache file ({exc})") from None
    n = len(next(iter(cols.values()))[1]) if cols else 0
    records = [{} for _ in range(n)]
    for k, (data, sizes) in cols.items():
        pos = 0
        for i, s in enumerate(sizes.tolist()):
            if s < 0:
                records[i][k] = None
            else:
                records[i][k] = data[pos:pos + s]
                pos += s
        if pos != len(data):
            raise ValueError(f"{path}: key {k!r}: offsets cover {pos} of {len(data)} rows; expected all")
    return meta, records
