"""Real terrain from FlightGear's scenery (SimGear BTG tiles) in the scenario's local NED frame.

Tiles are SimGear *buckets*: ``Scenery/Terrain/<10x10 deg>/<1x1 deg>/<index>.stg`` lists the bucket's
base tile (``OBJECT_BASE <index>.btg``) and its airport tiles (``OBJECT PHNL.btg``: without them the
airport is a hole). A bucket index encodes its south-west corner and size (SimGear ``newbucket``):
``index = ((lon + 180) << 14) + ((lat + 90) << 6) + (y << 3) + x``, 1/8 degree tall, ``span(lat)`` wide
(0.125 deg within 22 deg of the equator, 0.25 deg up to 62 deg, ...).

:func:`load_terrain` loads every bucket whose rectangle comes within ``radius_m`` of the origin, converts
the vertices (float32 offsets + float64 ECEF centre, added in float64) to NED with
:class:`vsaa.geodesy.LocalTangentPlane`, and groups the triangles by landclass into
:class:`TerrainPart`\\ s with the landclass photo texture of :func:`assets.fgmaterials.resolve` and
``UV = tc * 1000 / size_m`` (texture coordinates are in km). Heights of the scenery are FlightGear's:
elevation above mean sea level placed on the WGS-84 ellipsoid, so the ellipsoid height of a ground point
*is* its MSL elevation in this world.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from assets import fgmaterials
from assets.btg import BtgGroup, BtgTile, read_btg
from assets.npzcache import load_records, save_records
from vsaa.dataset import sha256_file
from vsaa.geodesy import LocalTangentPlane, ecef_from_geodetic, geodetic_from_ecef

__all__ = [
    "Bucket",
    "GroundHit",
    "TerrainMesh",
    "TerrainPart",
    "airport_location",
    "bucket_span_deg",
    "buckets",
    "load_terrain",
    "read_btg_cached",
]

_CACHE_VERSION = "btg-npz-v2"


def bucket_span_deg(lat_deg: float) -> float:
    """Longitude width of a SimGear bucket whose centre is at ``lat_deg`` (``sg_bucket_span``)."""
    for lim, span in ((89.0, 12.0), (86.0, 4.0), (83.0, 2.0), (76.0, 1.0), (62.0, 0.5), (22.0, 0.25),
                      (-22.0, 0.125), (-62.0, 0.25), (-76.0, 0.5), (-83.0, 1.0), (-86.0, 2.0), (-89.0, 4.0)):
        if lat_deg >= lim:
            return span
    return 12.0


@dataclass(frozen=True)
class Bucket:
    """One scenery bucket: its rectangle (degrees) and its tile files (base first, then airports)."""

    index: int
    lon0_deg: float
    lat0_deg: float
    width_deg: float
    height_deg: float
    files: tuple[Path, ...]

    @staticmethod
    def bounds_from_index(index: int) -> tuple[float, float, float, float]:
        lon = (index >> 14) - 180
        lat = ((index >> 6) & 0xFF) - 90
        y = (index >> 3) & 0x7
        x = index & 0x7
        span = bucket_span_deg(lat + y / 8.0 + 1.0 / 16.0)
        lon0 = lon + x * span if span < 1.0 else float(lon)
        return lon0, lat + y / 8.0, span, 1.0 / 8.0

    def distance_m(self, lat_deg: float, lon_deg: float) -> float:
        """Approximate ground distance from a point to this rectangle (0 inside), metres."""
        clat = min(max(lat_deg, self.lat0_deg), self.lat0_deg + self.height_deg)
        clon = min(max(lon_deg, self.lon0_deg), self.lon0_deg + self.width_deg)
        dn = math.radians(clat - lat_deg) * 6371000.0
        de = math.radians(clon - lon_deg) * 6371000.0 * math.cos(math.radians(lat_deg))
        return math.hypot(dn, de)


def buckets(fg_root: str | Path) -> list[Bucket]:
    """Every bucket of ``Scenery/Terrain`` (parsed from the ``.stg`` files)."""
    root = Path(fg_root) / "Scenery" / "Terrain"
    out = []
    for stg in sorted(root.glob("*/*/*.stg")):
        try:
            index = int(stg.stem)
        except ValueError:
            continue
        files = []
        for lineno, line in enumerate(stg.read_text(encoding="latin-1").splitlines(), 1):
            tok = line.split()
            if len(tok) >= 2 and tok[0] in ("OBJECT_BASE", "OBJECT") and tok[1].endswith(".btg"):
                p = stg.parent / (tok[1] + ".gz")
                if not p.is_file():
                    p = stg.parent / tok[1]
                if not p.is_file():
                    raise ValueError(f"{stg}: line {lineno}: {tok[1]} listed but neither it nor {tok[1]}.gz exists")
                files.append(p)
        if files:
            lon0, lat0, w, h = Bucket.bounds_from_index(index)
            out.append(Bucket(index, lon0, lat0, w, h, tuple(files)))
    return out


def _cache_dir() -> Path:
    from assets.fgdata import CACHE_ROOT
    return CACHE_ROOT / "parsed" / "btg"


def read_btg_cached(path: Path, use_cache: bool = True) -> BtgTile:
    """:func:`assets.btg.read_btg` through an ``.npz`` cache keyed by the file's sha256."""
    if not use_cache:
        return read_btg(path)
    key = hashlib.sha256((sha256_file(path) + _CACHE_VERSION).encode()).hexdigest()[:24]
    cpath = _cache_dir() / f"{key}.npz"
    if cpath.is_file():
        try:
            meta, recs = load_records(cpath)
            head, groups = recs[0], recs[1:]
            return BtgTile(path=path, version=meta["version"], center_ecef_m=head["center"], radius_m=meta["radius"],
                           vertices=head["vertices"], normals=head["normals"], texcoords=head["texcoords"],
                           groups=[BtgGroup(m, g["v"], g["t"], g["n"]) for m, g in zip(meta["materials"], groups,
                                                                                      strict=True)],
                           n_dropped_degenerate=meta["dropped"])
        except (OSError, KeyError, ValueError, IndexError):
            pass
    tile = read_btg(path)
    head = {"center": tile.center_ecef_m, "vertices": tile.vertices, "normals": tile.normals,
            "texcoords": tile.texcoords, "v": None, "t": None, "n": None}
    groups = [{"center": None, "vertices": None, "normals": None, "texcoords": None,
               "v": g.vertex_idx.astype(np.int32),
               "t": None if g.texcoord_idx is None else g.texcoord_idx.astype(np.int32),
               "n": None if g.normal_idx is None else g.normal_idx.astype(np.int32)} for g in tile.groups]
    meta = {"version": tile.version, "radius": tile.radius_m, "dropped": tile.n_dropped_degenerate,
            "materials": [g.material for g in tile.groups]}
    save_records(cpath, meta, [head, *groups])
    return tile


@dataclass(frozen=True)
class GroundHit:
    """Result of a ground lookup (never NaN).

    Attributes
    ----------
    ok : bool
    reason : str
        Why not (``""`` when ok).
    down_m : float
        NED z of the ground below the query point (0.0 when not ok).
    elevation_m : float
        Height of the ground point above the WGS-84 ellipsoid = FlightGear MSL elevation (0.0 when not ok).
    landclass : str
        Material of the triangle hit.
    point_ned_m : tuple
        The ground point (north, east, down), metres.
    """

    ok: bool
    reason: str
    down_m: float = 0.0
    elevation_m: float = 0.0
    landclass: str = ""
    point_ned_m: tuple = (0.0, 0.0, 0.0)


@dataclass
class TerrainPart:
    """Triangles of one landclass (one texture), NED metres.

    Attributes
    ----------
    landclass : str
    vertices_ned_m : (N, 3) ndarray of float64
        Relative to the terrain's local tangent plane (x north, y east, z down).
    triangles : (M, 3) ndarray of int64
    uv : (M, 3, 2) ndarray of float64
        Texture repeats: ``tc * 1000 / size_m`` (``tc`` as is for unsized runway textures).
    texture : Path
    size_m : tuple of float
        (xsize_m, ysize_m) of one texture repeat (0 = unsized).
    """

    landclass: str
    vertices_ned_m: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    texture: Path
    size_m: tuple


@dataclass
class TerrainMesh:
    """Terrain around a geodetic origin, in its local NED frame.

    Attributes
    ----------
    parts : list of TerrainPart
    ltp : LocalTangentPlane
        The frame (origin at ``(lat0, lon0, h0)``).
    tiles : list of Path
        BTG files loaded.
    buckets : list of Bucket
    unresolved : dict of str -> int
        Landclasses with no texture in the materials (their triangle counts; left out of ``parts``).
    licence : str
    """

    parts: list[TerrainPart]
    ltp: LocalTangentPlane
    tiles: list[Path]
    buckets: list[Bucket]
    unresolved: dict = field(default_factory=dict)
    licence: str = "GPL-2+"
    _tri: np.ndarray | None = field(default=None, repr=False)
    _tri_class: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_triangles(self) -> int:
        return int(sum(len(p.triangles) for p in self.parts))

    def _all_triangles(self):
        if self._tri is None:
            tris, cls = [], []
            for k, p in enumerate(self.parts):
                tris.append(p.vertices_ned_m[p.triangles])
                cls.append(np.full(len(p.triangles), k))
            self._tri = np.concatenate(tris) if tris else np.zeros((0, 3, 3))
            self._tri_class = np.concatenate(cls) if cls else np.zeros(0, int)
            # triangle bounding boxes in (n, e), for a cheap prefilter
            self._bb = np.stack([self._tri[:, :, 0].min(1), self._tri[:, :, 0].max(1),
                                 self._tri[:, :, 1].min(1), self._tri[:, :, 1].max(1)], axis=1)
        return self._tri, self._tri_class

    _GRID_M = 250.0

    def _candidates(self, n: float, e: float, reach: float) -> np.ndarray:
        """Triangles whose (n, e) box comes within ``reach`` of the point: a uniform-grid index
        (cells of 250 m, built once), so a lookup costs microseconds instead of a scan of every triangle."""
        if getattr(self, "_grid", None) is None:
            bb = self._bb
            g = self._GRID_M
            i0, i1 = np.floor(bb[:, 0] / g).astype(np.int64), np.floor(bb[:, 1] / g).astype(np.int64)
            j0, j1 = np.floor(bb[:, 2] / g).astype(np.int64), np.floor(bb[:, 3] / g).astype(np.int64)
            ni, nj = i1 - i0 + 1, j1 - j0 + 1
            cnt = ni * nj
            tri_id = np.repeat(np.arange(len(bb)), cnt)
            k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            ci = np.repeat(i0, cnt) + k // np.repeat(nj, cnt)
            cj = np.repeat(j0, cnt) + k % np.repeat(nj, cnt)
            key = ci * 1_000_003 + cj
            order = np.argsort(key, kind="stable")
            self._grid = (key[order], tri_id[order])
        keys, ids = self._grid
        g = self._GRID_M
        out = []
        for ci in range(math.floor((n - reach) / g), math.floor((n + reach) / g) + 1):
            for cj in range(math.floor((e - reach) / g), math.floor((e + reach) / g) + 1):
                kk = ci * 1_000_003 + cj
                lo, hi = np.searchsorted(keys, [kk, kk + 1])
                out.append(ids[lo:hi])
        return np.unique(np.concatenate(out)) if out else np.zeros(0, np.int64)

    def _ray(self, origin, direction, what: str, strict: bool) -> GroundHit:
        tri, cls = self._all_triangles()
        o = np.asarray(origin, float)
        d = np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        # candidates: triangles whose (n, e) box is near the ray's footprint (rays here are near-vertical)
        reach = 12000.0 * math.hypot(d[0], d[1]) / max(abs(d[2]), 1e-6)
        cand = self._candidates(o[0], o[1], reach)
        if cand.size:
            t3 = tri[cand]
            # Moller-Trumbore, vectorised
            e1 = t3[:, 1] - t3[:, 0]
            e2 = t3[:, 2] - t3[:, 0]
            pv = np.cross(d, e2)
            det = np.einsum("ij,ij->i", e1, pv)
            good = np.abs(det) > 1e-12
            inv = np.where(good, 1.0 / np.where(good, det, 1.0), 0.0)
            tv = o - t3[:, 0]
            u = np.einsum("ij,ij->i", tv, pv) * inv
            qv = np.cross(tv, e1)
            v = (qv @ d) * inv
            t = np.einsum("ij,ij->i", e2, qv) * inv
            eps = 1e-9
            hit = good & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
            if hit.any():
                k = np.nonzero(hit)[0]
                j = k[np.argmin(np.abs(t[k]))]   # nearest along the line (either side of the origin)
                p = o + t[j] * d
                _, _, h = self.ltp.geodetic_from_ned(p)
                return GroundHit(True, "", float(p[2]), float(h), self.parts[int(cls[cand[j]])].landclass,
                                 tuple(float(x) for x in p))
        reason = f"{what} is outside the loaded tiles ({len(self.tiles)} tiles, {len(self.buckets)} buckets)"
        if strict:
            raise ValueError(reason + "; load the terrain with a larger radius_m or another origin")
        return GroundHit(False, reason)

    def ground_down_m(self, n_m: float, e_m: float, strict: bool = True) -> GroundHit:
        """The ground straight below/above ``(n_m, e_m)`` along the NED z axis.

        Raises
        ------
        ValueError
            When no loaded triangle lies there (``strict=False`` returns ``ok=False`` instead).
        """
        return self._ray((float(n_m), float(e_m), 0.0), (0.0, 0.0, 1.0), f"point n={n_m} m, e={e_m} m", strict)

    def ground_down_m_many(self, n_m, e_m) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`ground_down_m` for many points (e.g. every sample of a flight path).

        Parameters
        ----------
        n_m, e_m : (N,) array_like
            North and east, metres.

        Returns
        -------
        down_m : (N,) ndarray of float64
            NED z of the ground below each point (0.0 where there is none - see ``ok``; never NaN).
        ok : (N,) ndarray of bool
            False where the point is outside the loaded tiles.
        """
        n = np.atleast_1d(np.asarray(n_m, dtype=np.float64))
        e = np.atleast_1d(np.asarray(e_m, dtype=np.float64))
        if n.shape != e.shape or n.ndim != 1 or not (np.isfinite(n).all() and np.isfinite(e).all()):
            raise ValueError(f"n_m, e_m: shapes {n.shape}, {e.shape} are not allowed; expected equal (N,) finite")
        tri, _ = self._all_triangles()
        self._candidates(0.0, 0.0, 0.0)                      # builds the grid index
        keys, ids = self._grid
        g = self._GRID_M
        q = np.floor(n / g).astype(np.int64) * 1_000_003 + np.floor(e / g).astype(np.int64)
        lo = np.searchsorted(keys, q)
        hi = np.searchsorted(keys, q + 1)
        cnt = hi - lo
        qi = np.repeat(np.arange(len(n)), cnt)
        ti = ids[np.repeat(lo, cnt) + np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
        t3 = tri[ti]
        # 2-D barycentric coordinates of each (point, candidate triangle) pair in the (n, e) plane
        x0, y0 = t3[:, 0, 0], t3[:, 0, 1]
        ax, ay = t3[:, 1, 0] - x0, t3[:, 1, 1] - y0
        bx, by = t3[:, 2, 0] - x0, t3[:, 2, 1] - y0
        px, py = n[qi] - x0, e[qi] - y0
        det = ax * by - ay * bx
        good = np.abs(det) > 1e-12
        sdet = np.where(good, det, 1.0)
        u = (px * by - py * bx) / sdet
        v = (ax * py - ay * px) / sdet
        eps = 1e-9
        hit = good & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
        z = t3[:, 0, 2] + u * (t3[:, 1, 2] - t3[:, 0, 2]) + v * (t3[:, 2, 2] - t3[:, 0, 2])
        down = np.zeros(len(n))
        ok = np.zeros(len(n), bool)
        # first hit per point (shared edges give the same height)
        hq = qi[hit]
        first = np.unique(hq, return_index=True)[1]
        down[hq[first]] = z[hit][first]
        ok[hq[first]] = True
        return down, ok

    def elevation_m(self, lat_deg: float, lon_deg: float, strict: bool = True) -> GroundHit:
        """The ground at a geodetic position, along the local ellipsoid normal; ``.elevation_m`` is MSL.

        Raises
        ------
        ValueError
            When no loaded triangle lies there (``strict=False`` returns ``ok=False`` instead).
        """
        o = self.ltp.ned_from_ecef(ecef_from_geodetic(lat_deg, lon_deg, 0.0))
        up = self.ltp.ned_from_ecef(ecef_from_geodetic(lat_deg, lon_deg, 1.0)) - o
        return self._ray(o, -up, f"lat={lat_deg}, lon={lon_deg}", strict)


def load_terrain(fg_root: str | Path | None, lat0_deg: float, lon0_deg: float, radius_m: float,
                 season: str = "summer", h0_m: float = 0.0, *, use_cache: bool = True) -> TerrainMesh:
    """Load the scenery buckets within ``radius_m`` of an origin into NED parts, one per landclass texture.

    Parameters
    ----------
    fg_root : str or Path or None
        FlightGear data root (None: :func:`assets.fgdata.flightgear_root`).
    lat0_deg, lon0_deg : float
        Origin of the local NED frame (WGS-84 degrees).
    radius_m : float
        Buckets whose rectangle comes within this distance of the origin are loaded (whole).
    season : {"summer", "winter"}
    h0_m : float
        Origin height above the ellipsoid (= MSL in FlightGear's world); NED z = 0 at that height.
    use_cache : bool
        Use the ``.npz`` caches: per tile (parsed BTG) and per view (the assembled parts, keyed by the
        tiles' and materials' sha256 and the arguments) - a render shard's start-up is then one file read.

    Returns
    -------
    TerrainMesh

    Raises
    ------
    ValueError
        Bad arguments (named), no bucket within the radius, or a malformed tile (names the file).
    """
    from assets.fgdata import flightgear_root
    if not (isinstance(radius_m, (int, float)) and 0 < radius_m <= 200_000):
        raise ValueError(f"radius_m: {radius_m!r} is not allowed; expected 0 < radius_m <= 200000")
    if season not in fgmaterials.SEASONS:
        raise ValueError(f"season: {season!r} is not allowed; expected one of {fgmaterials.SEASONS}")
    root = flightgear_root(fg_root)
    ltp = LocalTangentPlane(lat0_deg, lon0_deg, h0_m)
    chosen = [b for b in buckets(root) if b.distance_m(lat0_deg, lon0_deg) <= radius_m]
    if not chosen:
        raise ValueError(f"no scenery bucket within radius_m={radius_m} of lat={lat0_deg}, lon={lon0_deg} in "
                         f"{root / 'Scenery/Terrain'}; the cache holds Hawaii (18.5-22.5 N, 154.5-160.5 W)")
    all_files = [f for b in chosen for f in b.files]
    view_path = _view_cache_path(root, all_files, (lat0_deg, lon0_deg, h0_m, radius_m, season)) if use_cache else None
    if view_path is not None and view_path.is_file():
        try:
            return _load_view(view_path, root, ltp, all_files, chosen)
        except (OSError, KeyError, ValueError):
            pass   # a bad cache file is re-made below
    acc: dict[tuple, list] = {}
    unresolved: dict[str, int] = {}
    tiles = []
    for b in chosen:
        textures = None
        for f in b.files:
            tile = read_btg_cached(f, use_cache)
            tiles.append(f)
            if textures is None:
                clat, clon, _ = geodetic_from_ecef(tile.center_ecef_m)
                textures = fgmaterials.resolve(root, clat, clon, season)
            ned = ltp.ned_from_ecef(tile.vertices_ecef_m())
            for g in tile.groups:
                lt = textures.get(g.material)
                if lt is None:
                    unresolved[g.material] = unresolved.get(g.material, 0) + len(g.vertex_idx)
                    continue
                used, inv = np.unique(g.vertex_idx, return_inverse=True)
                sx, sy = lt.uv_scale()
                if g.texcoord_idx is not None and len(tile.texcoords):
                    uv = tile.texcoords[g.texcoord_idx].astype(np.float64) * np.array([sx, sy])
                else:
                    uv = np.zeros((len(g.vertex_idx), 3, 2))
                key = (g.material, lt.texture_path, lt.xsize_m, lt.ysize_m)
                acc.setdefault(key, []).append((ned[used], inv.reshape(-1, 3), uv))
    parts = []
    for (mat, tex, xs, ys), chunks in acc.items():
        verts, tris, uvs, off = [], [], [], 0
        for v, t, uv in chunks:
            verts.append(v)
            tris.append(t + off)
            uvs.append(uv)
            off += len(v)
        parts.append(TerrainPart(mat, np.concatenate(verts), np.concatenate(tris).astype(np.int64),
                                 np.concatenate(uvs), tex, (xs, ys)))
    parts.sort(key=lambda p: p.landclass)
    mesh = TerrainMesh(parts, ltp, tiles, chosen, unresolved)
    if view_path is not None:
        _save_view(view_path, root, mesh)
    return mesh


def _view_cache_path(root: Path, files, args) -> Path:
    """Cache file of one assembled view, keyed by the tiles' and materials' sha256 and the arguments."""
    h = hashlib.sha256(_CACHE_VERSION.encode() + repr(tuple(float(a) if not isinstance(a, str) else a
                                                             for a in args)).encode())
    for f in files:
        h.update(sha256_file(f).encode())
    for f in sorted((root / "Materials").rglob("*.xml")):
        h.update(f.read_bytes())
    return _cache_dir().parent / "views" / f"{h.hexdigest()[:24]}.npz"


def _save_view(path: Path, root: Path, mesh: TerrainMesh) -> None:
    meta = []
    for p in mesh.parts:
        rel = p.texture.relative_to(root).as_posix() if p.texture.is_relative_to(root) else str(p.texture)
        meta.append({"landclass": p.landclass, "texture": rel, "size_m": list(p.size_m)})
    save_records(path, {"parts": meta, "unresolved": mesh.unresolved},
                 [{"v": p.vertices_ned_m, "t": p.triangles.astype(np.int32), "u": p.uv} for p in mesh.parts])


def _load_view(path: Path, root: Path, ltp, files, chosen) -> TerrainMesh:
    body, recs = load_records(path)
    parts = [TerrainPart(m["landclass"], r["v"], r["t"].astype(np.int64), r["u"], root / m["texture"],
                         tuple(m["size_m"])) for m, r in zip(body["parts"], recs, strict=True)]
    return TerrainMesh(parts, ltp, list(files), chosen, body["unresolved"])


def airport_location(fg_root: str | Path | None, icao: str) -> tuple[float, float, float]:
    """Position of an airport from ``Scenery/Airports/I/C/A/ICAO.*.xml``.

    The position is the mean of the runway thresholds (``.threshold.xml``); the elevation is the
    ground's there, looked up in the scenery tile (FlightGear's MSL elevation; the package's
    ``.twr.xml`` gives the tower's eye height, not the field elevation).

    Parameters
    ----------
    fg_root : str or Path or None
    icao : str
        Four-letter ICAO code, e.g. ``"PHNL"``.

    Returns
    -------
    (lat_deg, lon_deg, elev_m) : tuple of float

    Raises
    ------
    ValueError
        Malformed code, or no threshold data for it in this data tree (names the file looked for).
    """
    from assets.fgdata import flightgear_root
    if not (isinstance(icao, str) and 3 <= len(icao) <= 4 and icao.isalnum()):
        raise ValueError(f"icao: {icao!r} is not allowed; expected a 3-4 letter ICAO code such as 'PHNL'")
    icao = icao.upper()
    root = flightgear_root(fg_root)
    d = root / "Scenery" / "Airports" / icao[0] / icao[1] / icao[2]
    thr = d / f"{icao}.threshold.xml"
    if not thr.is_file():
        raise ValueError(f"icao: {icao!r} not found: {thr} is missing (the cache holds Hawaii's airports, PH..)")
    try:
        rt = ET.parse(thr).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"{thr}: line {exc.position[0]}: expected well-formed XML") from None
    lats = [float(t.findtext("lat")) for t in rt.iter("threshold")]
    lons = [float(t.findtext("lon")) for t in rt.iter("threshold")]
    if not lats:
        raise ValueError(f"{thr}: expected at least one runway/threshold with lat and lon")
    lat, lon = float(np.mean(lats)), float(np.mean(lons))
    terrain = load_terrain(root, lat, lon, 1.0)
    hit = terrain.elevation_m(lat, lon, strict=False)
    if not hit.ok:
        raise ValueError(f"icao: {icao!r}: no scenery tile under its thresholds ({hit.reason})")
    return lat, lon, hit.elevation_m
