"""What is really behind the intruder: its lines of sight cast past it against the rendered terrain.

AOT's ``is_above_horizon`` (:func:`vsaa.export.aot.horizon_label`) compares the silhouette with the
*geometric* horizon of a spherical Earth; relief that rises above that line (Oahu's Ko'olau range seen
from 200 m) is not modelled, so an intruder "above the horizon" can have a green ridge behind it. This
module labels the background from the world the renderer drew:

- the terrain of the dataset is rebuilt from ``metadata.json`` (``scene.terrain``) without Blender:
  FlightGear's BTG tiles through :func:`assets.fgterrain.load_terrain` (the same buckets, origin and
  frame as ``render/terrain_fg.py``), rasterised to a height field in the scenario's local NED frame
  (exact barycentric heights at the grid nodes, the highest where triangles overlap), with the ocean
  disc's curved sea surface beyond the tiles up to 60 km (the camera's clip distance); the DEM world
  (:func:`assets.terrain.build_heightfield` with the recorded options and seed, the far ground plane
  around it); the flat plane of ``terrain = "none"``;
- every intruder pixel's line of sight is marched from just *past* the intruder (its range plus
  ``past_intruder_m``) to ``max_range_m``; the pixels of a thin ring around the silhouette
  (``ring_px``) are marched from the camera (what the image shows next to the aircraft, a ridge in
  front of it included);
- ``sky``: no ray meets terrain; ``terrain``: every ray does; ``skyline``: the set is split (the
  intruder on or next to a ridge line or a coast seen edge on). The distance to the terrain behind the
  silhouette and the share of water among the hits come with it.

Height fields are cached (``.npz``, :mod:`assets.npzcache`) under the asset cache, keyed by the tiles'
names and the arguments; a dataset's labels are cached by its ``dataset_id`` and the options.
Not modelled: the DEM world's scattered trees and houses (a few metres tall), clouds (none in the
suite), haze (a terrain hit 50 km away counts as terrain however faint it is in the image).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "BACKGROUND_LABELS",
    "BackgroundOptions",
    "BackgroundResult",
    "FarSurface",
    "TerrainSurface",
    "background_label",
    "background_table",
    "dem_surface",
    "flat_surface",
    "flightgear_surface",
    "surface_for_dataset",
]

BACKGROUND_LABELS = ("sky", "skyline", "terrain")
EARTH_RADIUS_M = 6_371_000.0
OCEAN_RADIUS_M = 60_000.0            # render.terrain_fg.OCEAN_RADIUS_M: the ocean disc = the camera's clip_end
OCEAN_BELOW_M = 0.5                  # render.terrain_fg.ocean_disc: the disc sits 0.5 m under sea level
DEM_FAR_M = 40_000.0                 # render.terrain_dem._far_ground: half size of the DEM's far plane
FLAT_HALF_M = 10_000.0               # render.scene.add_ground_plane: 20 km square at height 0
# render.terrain_fg.WATER_LANDCLASSES (that module imports bpy)
WATER_LANDCLASSES = frozenset({"Ocean", "Lake", "Pond", "Reservoir", "Stream", "Canal", "Watercourse",
                               "Lagoon", "Estuary"})
_CACHE_VERSION = "background-v1"


@dataclass(frozen=True, kw_only=True)
class BackgroundOptions:
    """Options of the real-background label.

    Parameters
    ----------
    ring_px : int
        Width of the ring around the silhouette whose lines of sight also count (pixels).
    max_rays : int
        At most this many rays each for the silhouette and for the ring (a near aircraft has thousands
        of pixels; an even subsample keeps the cost bounded).
    max_range_m : float
        Visibility range: terrain farther than this along the ray is not "behind" (default: the
        camera's clip distance, the ocean disc's radius).
    past_intruder_m : float
        Silhouette rays start this far beyond the intruder's range (its half length is ~4 m).
    grid_spacing_m : float
        Height-field spacing for the FlightGear terrain (its median triangle edge is ~30 m).
    step_m : float or None
        Ray-marching step (None: half the grid spacing).
    """

    ring_px: int = 2
    max_rays: int = 400
    max_range_m: float = OCEAN_RADIUS_M
    past_intruder_m: float = 10.0
    grid_spacing_m: float = 20.0
    step_m: float | None = None

    def __post_init__(self):
        if not (isinstance(self.ring_px, int) and 0 <= self.ring_px <= 50):
            raise ValueError(f"ring_px: {self.ring_px!r}; expected an int in 0..50")
        if not (isinstance(self.max_rays, int) and self.max_rays >= 1):
            raise ValueError(f"max_rays: {self.max_rays!r}; expected an int >= 1")
        if not self.max_range_m > 0:
            raise ValueError(f"max_range_m: {self.max_range_m!r}; expected > 0")
        if not self.past_intruder_m >= 0:
            raise ValueError(f"past_intruder_m: {self.past_intruder_m!r}; expected >= 0")
        if not 1.0 <= self.grid_spacing_m <= 500.0:
            raise ValueError(f"grid_spacing_m: {self.grid_spacing_m!r}; expected 1..500")
        if self.step_m is not None and not self.step_m > 0:
            raise ValueError(f"step_m: {self.step_m!r}; expected > 0 or None")


@dataclass(frozen=True)
class FarSurface:
    """The surface beyond the height field, analytic.

    ``kind`` "sea": NED ``down = down0_m + (n^2 + e^2) / (2 R)`` within ``extent_m`` of the origin (a
    curved sea surface); "plane": ``down = down0_m`` within ``|n|, |e| <= extent_m``; "none": nothing.
    """

    kind: str = "none"
    down0_m: float = 0.0
    extent_m: float = 0.0
    water: bool = False

    def down_at(self, n, e):
        """NED down of the surface at (n, e) (NaN outside it), same shape as ``n``."""
        n, e = np.asarray(n, float), np.asarray(e, float)
        if self.kind == "sea":
            d = self.down0_m + (n * n + e * e) / (2 * EARTH_RADIUS_M)
            return np.where(n * n + e * e <= self.extent_m ** 2, d, np.nan)
        if self.kind == "plane":
            return np.where((np.abs(n) <= self.extent_m) & (np.abs(e) <= self.extent_m), self.down0_m, np.nan)
        return np.full(np.broadcast(n, e).shape, np.nan)

    def first_hit(self, o, d, s0, s1) -> np.ndarray:
        """Distance along each ray to the surface in ``[s0, s1]`` (NaN: none); o, d (N, 3), s0, s1 (N,)."""
        n = len(o)
        out = np.full(n, np.nan)
        if self.kind == "none" or n == 0:
            return out
        if self.kind == "plane":
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (self.down0_m - o[:, 2]) / d[:, 2]
            s = np.where(o[:, 2] >= self.down0_m, s0, s)   # starts under the plane: hit at once
        else:
            R = EARTH_RADIUS_M
            a = (d[:, 0] ** 2 + d[:, 1] ** 2) / (2 * R)
            b = d[:, 2] - (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1]) / R
            c = o[:, 2] - self.down0_m - (o[:, 0] ** 2 + o[:, 1] ** 2) / (2 * R)
            # g(s) = ray down - sea down = c + b s - a s^2; the first s >= s0 with g >= 0
            g0 = c + b * s0 - a * s0 ** 2
            disc = b * b + 4 * a * c
            with np.errstate(divide="ignore", invalid="ignore"):
                root = np.where(a > 1e-15, (b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a), -c / b)
            s = np.where(g0 >= 0, s0, np.where((disc >= 0) & (root >= s0), root, np.nan))
        s = np.where(np.isfinite(s) & (s >= s0 - 1e-9) & (s <= s1), np.maximum(s, s0), np.nan)
        p = o + np.nan_to_num(s)[:, None] * d
        inside = np.isfinite(self.down_at(p[:, 0], p[:, 1]))
        out[:] = np.where(inside, s, np.nan)
        return out


@dataclass(frozen=True)
class TerrainSurface:
    """A height field in the scenario's local NED frame plus the surface beyond it.

    Attributes
    ----------
    n0_m, e0_m : float
        North / east of node (0, 0).
    dn_m, de_m : float
        Node spacing.
    down_m : (R, C) ndarray of float32
        NED down of the ground at the nodes (row i at ``n0 + i dn``, column j at ``e0 + j de``).
    water : (R, C) ndarray of bool
        The node lies on water (sea, lake, stream).
    far : FarSurface
    source : str
        What it was built from (for reports).
    """

    n0_m: float
    e0_m: float
    dn_m: float
    de_m: float
    down_m: np.ndarray
    water: np.ndarray
    far: FarSurface
    source: str = ""

    def __post_init__(self):
        if self.down_m.ndim != 2 or self.down_m.shape != self.water.shape or min(self.down_m.shape) < 2:
            raise ValueError(f"down_m, water: shapes {self.down_m.shape}, {self.water.shape}; expected equal "
                             "(R, C) with R, C >= 2")
        if not np.isfinite(self.down_m).all():
            raise ValueError("down_m: expected finite heights at every node (fill holes before)")
        if not (self.dn_m > 0 and self.de_m > 0):
            raise ValueError(f"dn_m, de_m: {self.dn_m!r}, {self.de_m!r}; expected > 0")

    @property
    def n1_m(self) -> float:
        return self.n0_m + (self.down_m.shape[0] - 1) * self.dn_m

    @property
    def e1_m(self) -> float:
        return self.e0_m + (self.down_m.shape[1] - 1) * self.de_m

    def ground_down(self, n, e) -> np.ndarray:
        """Bilinear NED down of the ground at (n, e) inside the grid (clamped at its border)."""
        fi = np.clip((np.asarray(n, float) - self.n0_m) / self.dn_m, 0, self.down_m.shape[0] - 1.000001)
        fj = np.clip((np.asarray(e, float) - self.e0_m) / self.de_m, 0, self.down_m.shape[1] - 1.000001)
        i, j = fi.astype(np.int64), fj.astype(np.int64)
        ti, tj = fi - i, fj - j
        z = self.down_m
        return ((z[i, j] * (1 - tj) + z[i, j + 1] * tj) * (1 - ti)
                + (z[i + 1, j] * (1 - tj) + z[i + 1, j + 1] * tj) * ti)

    def water_at(self, n, e) -> np.ndarray:
        i = np.clip(np.rint((np.asarray(n, float) - self.n0_m) / self.dn_m), 0, self.water.shape[0] - 1).astype(int)
        j = np.clip(np.rint((np.asarray(e, float) - self.e0_m) / self.de_m), 0, self.water.shape[1] - 1).astype(int)
        return self.water[i, j]

    def cast(self, origin, directions, s_start, s_end, step_m: float | None = None):
        """First ground crossing of rays ``origin + s d`` for ``s`` in ``[s_start, s_end]``.

        Parameters
        ----------
        origin : (3,) array_like
            NED, metres (the camera centre).
        directions : (N, 3) array_like
            Unit directions, NED.
        s_start, s_end : float or (N,) array_like
            Metres along the rays.
        step_m : float or None
            Marching step inside the height field (None: half its spacing); the crossing is refined
            by linear interpolation between the two samples around it.

        Returns
        -------
        dist_m : (N,) ndarray
            Distance to the first hit (NaN: none within ``[s_start, s_end]``).
        water : (N,) ndarray of bool
            The hit lies on water.
        """
        d = np.atleast_2d(np.asarray(directions, float))
        o = np.asarray(origin, float).reshape(3)
        n = len(d)
        s0 = np.broadcast_to(np.asarray(s_start, float), (n,)).copy()
        s1 = np.broadcast_to(np.asarray(s_end, float), (n,)).copy()
        step = float(step_m) if step_m else 0.5 * min(self.dn_m, self.de_m)
        # the rays' stretch inside the grid's (n, e) rectangle (slab test)
        lo, hi = s0.copy(), s1.copy()
        for ax, a0, a1 in ((0, self.n0_m, self.n1_m), (1, self.e0_m, self.e1_m)):
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (a0 - o[ax]) / d[:, ax]
                tb = (a1 - o[ax]) / d[:, ax]
            par = np.abs(d[:, ax]) < 1e-12
            inside = (o[ax] >= a0) & (o[ax] <= a1)
            t_in = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
            t_out = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
            lo, hi = np.maximum(lo, t_in), np.minimum(hi, t_out)
        dist = np.full(n, np.nan)
        water = np.zeros(n, bool)
        todo = np.nonzero(hi >= lo)[0]
        chunk = 256
        k0 = 0
        prev_g = np.full(n, np.nan)
        while len(todo):
            ks = np.arange(k0, k0 + chunk)
            s = lo[todo, None] + ks[None, :] * step                        # (T, K)
            valid = s <= hi[todo, None] + 1e-9
            p = o[None, None, :] + s[..., None] * d[todo, None, :]
            g = p[..., 2] - self.ground_down(p[..., 0], p[..., 1])        # >= 0: at or under the ground
            g = np.where(valid, g, -np.inf)
            crossed = g >= 0
            anyc = crossed.any(1)
            first = np.argmax(crossed, 1)
            rows = np.nonzero(anyc)[0]
            if len(rows):
                r = todo[rows]
                kf = first[rows]
                gk = g[rows, kf]
                gp = np.where(kf > 0, g[rows, np.maximum(kf - 1, 0)], prev_g[r])
                sk = s[rows, kf]
                frac = np.where(np.isfinite(gp) & (gp < 0), gk / np.maximum(gk - gp, 1e-12), 0.0)
                sh = np.maximum(sk - frac * step, lo[r])
                dist[r] = sh
                ph = o + sh[:, None] * d[r]
                water[r] = self.water_at(ph[:, 0], ph[:, 1])
            prev_g[todo] = g[:, -1]
            more = ~anyc & valid[:, -1]
            todo = todo[more]
            k0 += chunk
        # beyond the grid: the analytic far surface, from where each ray left the grid (or never entered)
        rest = np.nonzero(np.isnan(dist))[0]
        if len(rest) and self.far.kind != "none":
            start = np.where(hi[rest] >= lo[rest], np.maximum(hi[rest], s0[rest]), s0[rest])
            sf = self.far.first_hit(np.broadcast_to(o, (len(rest), 3)), d[rest], start, s1[rest])
            # the far surface lies under the grid too; only its part outside the grid counts here
            pf = o + np.nan_to_num(sf)[:, None] * d[rest]
            outside = ((pf[:, 0] < self.n0_m) | (pf[:, 0] > self.n1_m) | (pf[:, 1] < self.e0_m)
                       | (pf[:, 1] > self.e1_m))
            ok = np.isfinite(sf) & outside
            dist[rest[ok]] = sf[ok]
            water[rest[ok]] = self.far.water
        return dist, water


# -- building surfaces ---------------------------------------------------------------------------------
def _rasterise(tri_ned: np.ndarray, tri_water: np.ndarray, n0, e0, sp, shape):
    """Exact heights of triangles (M, 3, 3) NED at grid nodes; the highest where several cover a node."""
    R, C = shape
    down = np.full(R * C, np.nan)
    water = np.zeros(R * C, bool)
    best = np.full(R * C, np.inf)
    for a in range(0, len(tri_ned), 100_000):
        t = tri_ned[a:a + 100_000]
        w = tri_water[a:a + 100_000]
        i0 = np.clip(np.ceil((t[:, :, 0].min(1) - n0) / sp - 1e-9), 0, R - 1).astype(np.int64)
        i1 = np.clip(np.floor((t[:, :, 0].max(1) - n0) / sp + 1e-9), -1, R - 1).astype(np.int64)
        j0 = np.clip(np.ceil((t[:, :, 1].min(1) - e0) / sp - 1e-9), 0, C - 1).astype(np.int64)
        j1 = np.clip(np.floor((t[:, :, 1].max(1) - e0) / sp + 1e-9), -1, C - 1).astype(np.int64)
        ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
        cnt = ni * nj
        if cnt.sum() == 0:
            continue
        tid = np.repeat(np.arange(len(t)), cnt)
        k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        nj_r = np.repeat(nj, cnt)
        gi = np.repeat(i0, cnt) + k // np.maximum(nj_r, 1)
        gj = np.repeat(j0, cnt) + k % np.maximum(nj_r, 1)
        px, py = n0 + gi * sp, e0 + gj * sp
        tt = t[tid]
        x0, y0 = tt[:, 0, 0], tt[:, 0, 1]
        ax, ay = tt[:, 1, 0] - x0, tt[:, 1, 1] - y0
        bx, by = tt[:, 2, 0] - x0, tt[:, 2, 1] - y0
        det = ax * by - ay * bx
        good = np.abs(det) > 1e-9
        sdet = np.where(good, det, 1.0)
        qx, qy = px - x0, py - y0
        u = (qx * by - qy * bx) / sdet
        v = (ax * qy - ay * qx) / sdet
        eps = 1e-7
        hit = good & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
        z = tt[:, 0, 2] + u * (tt[:, 1, 2] - tt[:, 0, 2]) + v * (tt[:, 2, 2] - tt[:, 0, 2])
        idx = (gi * C + gj)[hit]
        z = z[hit]
        wt = w[tid][hit]
        order = np.argsort(-z, kind="stable")          # last write wins: the smallest down (highest ground)
        idx, z, wt = idx[order], z[order], wt[order]
        cur = best[idx]
        take = z < cur
        idx, z, wt = idx[take], z[take], wt[take]
        best[idx] = z
        down[idx] = z
        water[idx] = wt
    return down.reshape(R, C), water.reshape(R, C)


def _cache_dir() -> Path:
    from assets.fgdata import CACHE_ROOT
    return CACHE_ROOT / "parsed" / "background"


def flightgear_surface(mesh, h0_m: float, spacing_m: float = 20.0, *, cache_key: str | None = None) -> TerrainSurface:
    """Height field of an :class:`assets.fgterrain.TerrainMesh` with the curved sea beyond its tiles.

    Parameters
    ----------
    mesh : assets.fgterrain.TerrainMesh
        Vertices in the NED frame of the tangent plane at the origin (the scenario's world frame).
    h0_m : float
        The origin's height above mean sea level (places the sea).
    spacing_m : float
    cache_key : str or None
        Cache the raster under this key (None: no cache).
    """
    from assets.npzcache import load_records, save_records

    sea = FarSurface("sea", float(h0_m) + OCEAN_BELOW_M, OCEAN_RADIUS_M, True)
    path = _cache_dir() / f"fg-{cache_key}.npz" if cache_key else None
    if path is not None and path.is_file():
        try:
            meta, recs = load_records(path)
            return TerrainSurface(meta["n0"], meta["e0"], meta["sp"], meta["sp"], recs[0]["down"].astype(np.float32),
                                  recs[0]["water"].astype(bool), sea, meta["source"])
        except (OSError, KeyError, ValueError, IndexError):
            pass
    tris, wat = [], []
    for p in mesh.parts:
        if len(p.triangles):
            tris.append(np.asarray(p.vertices_ned_m, float)[np.asarray(p.triangles)])
            wat.append(np.full(len(p.triangles), p.landclass in WATER_LANDCLASSES))
    if not tris:
        raise ValueError("mesh: the TerrainMesh has no triangles; expected loaded tiles")
    tri = np.concatenate(tris)
    water_t = np.concatenate(wat)
    sp = float(spacing_m)
    n0 = math.floor(tri[:, :, 0].min() / sp) * sp
    e0 = math.floor(tri[:, :, 1].min() / sp) * sp
    R = math.ceil((tri[:, :, 0].max() - n0) / sp) + 1
    C = math.ceil((tri[:, :, 1].max() - e0) / sp) + 1
    down, water = _rasterise(tri, water_t, n0, e0, sp, (R, C))
    hole = np.isnan(down)   # no tile there: the ocean disc
    if hole.any():
        ii, jj = np.nonzero(hole)
        down[hole] = sea.down0_m + ((n0 + ii * sp) ** 2 + (e0 + jj * sp) ** 2) / (2 * EARTH_RADIUS_M)
        water[hole] = True
    src = f"FlightGear tiles ({len(mesh.tiles)} files, {mesh.n_triangles} triangles) at {sp:g} m, sea beyond"
    surf = TerrainSurface(float(n0), float(e0), sp, sp, down.astype(np.float32), water, sea, src)
    if path is not None:
        save_records(path, {"n0": surf.n0_m, "e0": surf.e0_m, "sp": sp, "source": src},
                     [{"down": surf.down_m, "water": surf.water.astype(np.uint8)}])
    return surf


def dem_surface(hf) -> TerrainSurface:
    """Height field of an :class:`assets.terrain.Heightfield` with the far ground plane around it."""
    n = np.asarray(hf.north_m, float)
    e = np.asarray(hf.east_m, float)
    h = np.asarray(hf.height_m, float)
    if n[0] > n[-1]:          # row 0 is the northern edge
        n, h = n[::-1], h[::-1]
    far = FarSurface("plane", -(float(hf.edge_height_m) - 0.3), DEM_FAR_M, False)
    return TerrainSurface(float(n[0]), float(e[0]), float(np.mean(np.diff(n))), float(np.mean(np.diff(e))),
                          (-h).astype(np.float32), np.zeros(h.shape, bool), far, "DEM height field, far plane")


def flat_surface(half_size_m: float = FLAT_HALF_M) -> TerrainSurface:
    """The flat ground plane at NED down 0 (``terrain = "none"``)."""
    return TerrainSurface(-1.0, -1.0, 2.0, 2.0, np.zeros((2, 2), np.float32), np.zeros((2, 2), bool),
                          FarSurface("plane", 0.0, float(half_size_m), False), "flat ground plane")


def surface_for_dataset(ds, spacing_m: float = 20.0, *, use_cache: bool = True) -> TerrainSurface:
    """The terrain the renderer drew for a dataset, from ``metadata.json``'s ``scene.terrain``.

    Raises
    ------
    ValueError
        The dataset records no terrain this module can rebuild (names the value).
    """
    meta = ds.metadata
    terr = (meta.get("scene") or {}).get("terrain")
    if isinstance(terr, dict) and terr.get("kind") == "flightgear":
        from assets.fgterrain import load_terrain
        lat0, lon0 = terr["origin_lat_lon_deg"]
        h0 = float(terr["origin_elevation_m"])
        mesh = load_terrain(None, float(lat0), float(lon0), float(terr["radius_m"]), terr.get("season", "summer"),
                            h0_m=h0)
        key = None
        if use_cache:
            names = sorted(str(getattr(t, "name", t)) for t in mesh.tiles)
            key = hashlib.sha256(json.dumps([_CACHE_VERSION, lat0, lon0, h0, terr.get("season"), names,
                                             mesh.n_triangles, float(spacing_m)]).encode()).hexdigest()[:24]
        return flightgear_surface(mesh, h0, spacing_m, cache_key=key)
    if isinstance(terr, dict) and terr.get("kind") == "dem":
        from assets.terrain import TerrainOptions, build_heightfield
        fields = {f.name for f in dataclasses.fields(TerrainOptions)}
        topts = TerrainOptions(**{k: v for k, v in terr.items() if k in fields})
        return dem_surface(build_heightfield(topts, seed=int(meta.get("seed", 0))))
    if isinstance(terr, str) and terr.startswith("flat ground plane"):
        return flat_surface()
    raise ValueError(f"metadata.scene.terrain: {str(terr)[:80]!r} cannot be rebuilt; expected a FlightGear or "
                     "DEM terrain record or the flat ground plane")


# -- the label ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BackgroundResult:
    """Real background of one silhouette.

    Attributes
    ----------
    ok : bool
    reason : str
        Why not (``""`` when ok).
    label : str
        ``sky`` / ``skyline`` / ``terrain`` (``""`` when not ok).
    sky_fraction : float
        Share of the silhouette's rays that meet no terrain.
    ring_sky_fraction : float
        The same for the ring (NaN without ring pixels in the image).
    terrain_m : float
        Median distance from the camera to the terrain behind the silhouette (NaN: none; the ring's
        when no silhouette ray hits).
    water_fraction : float
        Share of water among the hits (NaN without hits).
    n_rays : int
    """

    ok: bool
    reason: str = ""
    label: str = ""
    sky_fraction: float = np.nan
    ring_sky_fraction: float = np.nan
    terrain_m: float = np.nan
    water_fraction: float = np.nan
    n_rays: int = 0


def _subsample(ys, xs, k):
    if len(xs) <= k:
        return ys, xs
    idx = np.linspace(0, len(xs) - 1, k).round().astype(int)
    return ys[idx], xs[idx]


def background_label(mask, K, cam_from_world, range_m: float, surface: TerrainSurface,
                     options: BackgroundOptions | None = None) -> BackgroundResult:
    """Cast the silhouette's lines of sight past the intruder (and its ring's from the camera).

    Parameters
    ----------
    mask : (H, W) bool ndarray
        The intruder's silhouette.
    K : (3, 3) ndarray
    cam_from_world : vsaa.conventions.RigidTransform
    range_m : float
        Camera-to-intruder range (``groundtruth.csv``'s ``range_m``).
    surface : TerrainSurface
    options : BackgroundOptions

    Returns
    -------
    BackgroundResult
        ``ok=False`` with a reason for an empty mask or a non-finite range.
    """
    o = options or BackgroundOptions()
    m = np.asarray(mask).astype(bool)
    if m.ndim != 2:
        raise ValueError(f"mask: shape {m.shape}; expected (H, W)")
    if not m.any():
        return BackgroundResult(False, "empty silhouette")
    if not (np.isfinite(range_m) and range_m > 0):
        return BackgroundResult(False, f"range_m {range_m!r} is not a positive number")
    ys, xs = np.nonzero(m)
    ys, xs = _subsample(ys, xs, o.max_rays)
    ring = np.zeros(0, int), np.zeros(0, int)
    if o.ring_px > 0:
        from scipy.ndimage import binary_dilation
        r = o.ring_px
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        grown = binary_dilation(m, structure=(xx ** 2 + yy ** 2) <= r * r + 0.5)
        ring = _subsample(*np.nonzero(grown & ~m), o.max_rays)
    Kinv = np.linalg.inv(np.asarray(K, float))
    R = cam_from_world.R
    c = cam_from_world.centre

    def dirs(yv, xv):
        rays = Kinv @ np.stack([xv, yv, np.ones_like(xv)]).astype(float)
        dw = (R.T @ rays).T
        return dw / np.linalg.norm(dw, axis=1, keepdims=True)

    dm = dirs(ys, xs)
    # the intruder's distance along each of its rays ~ its range (the silhouette spans a few metres)
    dist_m, wat_m = surface.cast(c, dm, float(range_m) + o.past_intruder_m, o.max_range_m, o.step_m)
    hit_m = np.isfinite(dist_m)
    if len(ring[0]):
        dist_r, wat_r = surface.cast(c, dirs(*ring), 0.0, o.max_range_m, o.step_m)
        hit_r = np.isfinite(dist_r)
    else:
        dist_r, wat_r, hit_r = np.zeros(0), np.zeros(0, bool), np.zeros(0, bool)
    all_hit = np.concatenate([hit_m, hit_r])
    label = "sky" if not all_hit.any() else ("terrain" if all_hit.all() else "skyline")
    hits_w = np.concatenate([wat_m[hit_m], wat_r[hit_r]])
    terrain_m = (float(np.median(dist_m[hit_m])) if hit_m.any() else
                 (float(np.median(dist_r[hit_r])) if hit_r.any() else np.nan))
    return BackgroundResult(True, "", label, float(1 - hit_m.mean()),
                            float(1 - hit_r.mean()) if len(hit_r) else np.nan, terrain_m,
                            float(hits_w.mean()) if len(hits_w) else np.nan, len(all_hit))


_COLUMNS = ["frame", "real_background", "bg_sky_fraction", "bg_ring_sky_fraction", "bg_terrain_m",
            "bg_water_fraction", "bg_reason"]


def background_table(ds, options: BackgroundOptions | None = None, *, surface: TerrainSurface | None = None,
                     use_cache: bool = True) -> pd.DataFrame:
    """Real background of every frame of a dataset with an intruder.

    Parameters
    ----------
    ds : vsaa.dataset.Dataset
    options : BackgroundOptions
    surface : TerrainSurface or None
        None: :func:`surface_for_dataset`.
    use_cache : bool
        Read / write the per-dataset table (keyed by ``dataset_id`` and the options) and the height field.

    Returns
    -------
    DataFrame
        ``frame, real_background`` (``sky`` / ``skyline`` / ``terrain``; ``""`` where the intruder is not
        visible), ``bg_sky_fraction, bg_ring_sky_fraction, bg_terrain_m, bg_water_fraction, bg_reason``.
    """
    from assets.npzcache import load_records, save_records

    o = options or BackgroundOptions()
    gt = ds.groundtruth
    if "range_m" not in gt.columns:
        return pd.DataFrame({c: pd.Series(dtype=float if c.startswith("bg_") and c != "bg_reason" else object)
                             for c in _COLUMNS}).assign(frame=pd.Series(dtype=int))
    key = hashlib.sha256(json.dumps([_CACHE_VERSION, ds.dataset_id, dataclasses.asdict(o)]).encode()).hexdigest()[:24]
    path = _cache_dir() / f"labels-{key}.npz"
    if use_cache and surface is None and path.is_file():
        try:
            _, recs = load_records(path)
            return pd.DataFrame({c: recs[0][c] for c in _COLUMNS}, columns=_COLUMNS)
        except (OSError, KeyError, ValueError, IndexError):
            pass
    surf = surface if surface is not None else surface_for_dataset(ds, o.grid_spacing_m, use_cache=use_cache)
    rows = []
    for r in gt.itertuples():
        f = int(r.frame)
        row = {"frame": f, "real_background": "", "bg_sky_fraction": np.nan, "bg_ring_sky_fraction": np.nan,
               "bg_terrain_m": np.nan, "bg_water_fraction": np.nan, "bg_reason": ""}
        mp = ds.mask_path(f)
        if not mp.is_file():
            row["bg_reason"] = "no mask file"
        else:
            res = background_label(ds.read_mask(f) > 0, ds.K, ds.cam_from_world(f), float(r.range_m), surf, o)
            if res.ok:
                row.update(real_background=res.label, bg_sky_fraction=res.sky_fraction,
                           bg_ring_sky_fraction=res.ring_sky_fraction, bg_terrain_m=res.terrain_m,
                           bg_water_fraction=res.water_fraction)
            else:
                row["bg_reason"] = res.reason
        rows.append(row)
    df = pd.DataFrame(rows, columns=_COLUMNS)
    if use_cache and surface is None:
        rec = {c: df[c].to_numpy(np.int64 if c == "frame" else (str if c in ("real_background", "bg_reason")
                                                                else float)) for c in _COLUMNS}
        save_records(path, {"dataset_id": ds.dataset_id}, [rec])
    return df
