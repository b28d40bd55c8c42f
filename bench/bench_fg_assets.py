"""FlightGear asset start-up: parsing from source vs the sha256-keyed .npz cache (same run, same machine).

    python bench/bench_fg_assets.py [--repeats 3] [--radius-m 8000]

Reports, as medians of ``--repeats`` runs: the c172p .ac parse + body-frame conversion, and the BTG
reading of a Honolulu view (PHNL, ``--radius-m``), each uncached vs cached, with the ratio; and the
time of a no-op ``ensure_cache()`` (a second ``make assets``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from assets import fgdata
from assets.btg import read_btg
from assets.c172p import load_c172p
from assets.fgterrain import airport_location, load_terrain, read_btg_cached


def _median_s(fn, repeats):
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--radius-m", type=float, default=8000.0)
    args = ap.parse_args(argv)
    root = fgdata.flightgear_root()
    lat, lon, _ = airport_location(root, "PHNL")
    tiles = load_terrain(root, lat, lon, args.radius_m).tiles
    load_c172p(root)                                   # fills the cache
    for f in tiles:
        read_btg_cached(f)
    res = {
        "c172p_parse_s": _median_s(lambda: load_c172p(root, use_cache=False), args.repeats),
        "c172p_cached_s": _median_s(lambda: load_c172p(root), args.repeats),
        "btg_read_s": _median_s(lambda: [read_btg(f) for f in tiles], args.repeats),
        "btg_cached_s": _median_s(lambda: [read_btg_cached(f) for f in tiles], args.repeats),
        "terrain_view_uncached_s": _median_s(lambda: load_terrain(root, lat, lon, args.radius_m, use_cache=False),
                                             args.repeats),
        "terrain_view_cached_s": _median_s(lambda: load_terrain(root, lat, lon, args.radius_m), args.repeats),
        "ensure_cache_noop_s": _median_s(fgdata.ensure_cache, args.repeats),
        "n_tiles": len(tiles), "radius_m": args.radius_m,
    }
    res["c172p_speedup"] = res["c172p_parse_s"] / res["c172p_cached_s"]
    res["btg_speedup"] = res["btg_read_s"] / res["btg_cached_s"]
    res["terrain_view_speedup"] = res["terrain_view_uncached_s"] / res["terrain_view_cached_s"]
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in res.items()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
