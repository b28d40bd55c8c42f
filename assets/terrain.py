"""Terrain from the real DEM matplotlib ships, with micro-relief and a land-cover texture (no bpy).

The USGS Jacksboro fault DEM (``mpl-data/sample_data/jacksboro_fault_dem.npz``, 3 arc-second posts,
236-1076 m) is cropped to the gentlest window of the requested size, resampled to a regular grid in
metres, shifted so the ground at the scenario's reference point (the world origin) is at height 0,
and refined with seeded procedural micro-relief. The land-cover texture blends the photographs that
scikit-image ships (``skimage.data.grass()``, ``gravel()``) with procedural fields, forest patches and
roads, so that feature detectors find stable corners.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Heightfield",
    "Scatter",
    "TerrainOptions",
    "build_detail_textures",
    "build_heightfield",
    "build_landcover_texture",
    "load_dem",
    "scatter_objects",
]

_M_PER_DEG_LAT = 111_320.0


@dataclass(frozen=True, kw_only=True)
class TerrainOptions:
    """Terrain build options (metres).

    size_m : edge length of the square terrain patch centred on the world origin.
    spacing_m : grid spacing of the mesh.
    relief_scale : factor on the DEM relief (1 = real).
    micro_relief_m : amplitude of the procedural micro-relief.
    texture_px : edge of the land-cover texture.
    offset_n_m, offset_e_m : shift of the crop window from the gentlest window of the DEM.
    """

    size_m: float = 6000.0
    spacing_m: float = 20.0
    relief_scale: float = 1.0
    micro_relief_m: float = 2.0
    texture_px: int = 2048
    offset_n_m: float = 0.0
    offset_e_m: float = 0.0

    def __post_init__(self):
        if not 200.0 <= self.size_m <= 25_000.0:
            raise ValueError(f"size_m: {self.size_m!r} is not allowed; expected 200..25000")
        if not 1.0 <= self.spacing_m <= 200.0:
            raise ValueError(f"spacing_m: {self.spacing_m!r} is not allowed; expected 1..200")
        if not 0.0 <= self.relief_scale <= 5.0:
            raise ValueError(f"relief_scale: {self.relief_scale!r} is not allowed; expected 0..5")
        if not 0.0 <= self.micro_relief_m <= 50.0:
            raise ValueError(f"micro_relief_m: {self.micro_relief_m!r} is not allowed; expected 0..50")
        if not 64 <= int(self.texture_px) <= 8192:
            raise ValueError(f"texture_px: {self.texture_px!r} is not allowed; expected 64..8192")


@dataclass(frozen=True)
class Heightfield:
    """Regular grid: ``north_m`` (R,), ``east_m`` (C,), ``height_m`` (R, C) up-positive metres
    (NED d = -height), origin at the world origin; ``dem_window`` the crop used (row0, col0, rows, cols);
    ``edge_height_m`` the constant height the border is blended to (a far ground plane continues it)."""

    north_m: np.ndarray
    east_m: np.ndarray
    height_m: np.ndarray
    dem_window: tuple
    edge_height_m: float = 0.0


def load_dem():
    """The Jacksboro DEM: (elevation (R, C) metres, north-first rows, post spacing north/east metres)."""
    from matplotlib import cbook

    d = cbook.get_sample_data("jacksboro_fault_dem.npz")
    elev = np.asarray(d["elevation"], dtype=np.float64)
    lat = 0.5 * (float(d["ymin"]) + float(d["ymax"]))
    dn = float(d["dy"]) * _M_PER_DEG_LAT
    de = float(d["dx"]) * _M_PER_DEG_LAT * np.cos(np.radians(lat))
    # The file stores ymin > ymax: row 0 is the northern edge.
    return elev, dn, de


def _value_noise(shape, cell_px, rng):
    """Smooth value noise (bicubic-ish upsampling of a random grid), shape (R, C), zero mean, unit std."""
    from scipy.ndimage import zoom

    R, C = shape
    gr, gc = max(2, int(np.ceil(R / cell_px)) + 2), max(2, int(np.ceil(C / cell_px)) + 2)
    g = rng.standard_normal((gr, gc))
    z = zoom(g, (R / (gr - 2) * 1.0, C / (gc - 2) * 1.0), order=3)[:R, :C]
    z = z - z.mean()
    return z / (z.std() + 1e-12)


def build_heightfield(opts: TerrainOptions | None = None, seed: int = 0) -> Heightfield:
    """Crop the gentlest DEM window of ``opts.size_m``, resample to ``opts.spacing_m``, add micro-relief.

    Returns
    -------
    Heightfield with height 0 at the world origin (north 0, east 0).
    """
    from scipy.interpolate import RegularGridInterpolator
    from scipy.ndimage import uniform_filter

    opts = opts or TerrainOptions()
    elev, dn, de = load_dem()
    rows = int(np.ceil(opts.size_m / dn)) + 2
    cols = int(np.ceil(opts.size_m / de)) + 2
    if rows > elev.shape[0] or cols > elev.shape[1]:
        raise ValueError(f"size_m: {opts.size_m!r} is larger than the DEM ({elev.shape[0] * dn:.0f} x "
                         f"{elev.shape[1] * de:.0f} m)")
    # Gentlest window: smallest local standard deviation.
    m1 = uniform_filter(elev, size=(rows, cols), mode="nearest")
    m2 = uniform_filter(elev ** 2, size=(rows, cols), mode="nearest")
    sd = np.sqrt(np.maximum(m2 - m1 ** 2, 0))
    r0min, r0max = rows // 2, elev.shape[0] - rows + rows // 2
    c0min, c0max = cols // 2, elev.shape[1] - cols + cols // 2
    sub = sd[r0min:r0max + 1, c0min:c0max + 1]
    rc, cc = np.unravel_index(np.argmin(sub), sub.shape)
    r0 = int(np.clip(rc - round(opts.offset_n_m / dn), 0, elev.shape[0] - rows))
    c0 = int(np.clip(cc + round(opts.offset_e_m / de), 0, elev.shape[1] - cols))
    win = elev[r0:r0 + rows, c0:c0 + cols]
    # grid in metres: north decreases with row (row 0 = north edge)
    north_src = (rows // 2 - np.arange(rows)) * dn
    east_src = (np.arange(cols) - cols // 2) * de
    interp = RegularGridInterpolator((north_src[::-1], east_src), win[::-1], method="cubic")
    half = opts.size_m / 2
    n = np.arange(-half, half + 1e-9, opts.spacing_m)
    e = np.arange(-half, half + 1e-9, opts.spacing_m)
    NN, EE = np.meshgrid(n, e, indexing="ij")
    h = interp(np.stack([NN, EE], -1)) * opts.relief_scale
    rng = np.random.default_rng(seed)
    if opts.micro_relief_m > 0:
        h = h + opts.micro_relief_m * (0.7 * _value_noise(h.shape, 6, rng) + 0.3 * _value_noise(h.shape, 2, rng))
    # blend the outer 15 % into the median border height, so a flat far plane continues the terrain
    border = np.concatenate([h[0], h[-1], h[:, 0], h[:, -1]])
    h_edge = float(np.median(border))
    dist = np.minimum(np.minimum(NN - n[0], n[-1] - NN), np.minimum(EE - e[0], e[-1] - EE)) / (0.15 * opts.size_m)
    w = np.clip(dist, 0, 1)
    w = w * w * (3 - 2 * w)
    h = h * w + h_edge * (1 - w)
    h0 = RegularGridInterpolator((n, e), h)([[0.0, 0.0]])[0]
    return Heightfield(north_m=n, east_m=e, height_m=h - h0, dem_window=(int(r0), int(c0), rows, cols),
                       edge_height_m=h_edge - h0)


def build_landcover_texture(hf: Heightfield, opts: TerrainOptions | None = None, seed: int = 0) -> np.ndarray:
    """Land-cover colour texture over the heightfield, (T, T, 3) float32 in [0, 1], sRGB.

    Row 0 is the **north** edge, column 0 the **west** edge. Fields (patchwork of crop colours),
    forest patches (dark, textured), roads (straight grey lines), and the grass/gravel photographs as
    per-class detail.
    """
    from scipy.ndimage import zoom
    from skimage import data as skdata

    opts = opts or TerrainOptions()
    T = int(opts.texture_px)
    rng = np.random.default_rng(seed + 1)
    grass = skdata.grass().astype(np.float32) / 255.0
    gravel = skdata.gravel().astype(np.float32) / 255.0
    reps = max(1, T // 256)

    def tile(img):
        small = zoom(img, 256 / img.shape[0], order=1)
        return np.tile(small, (reps + 1, reps + 1))[:T, :T]

    g_det, s_det = tile(grass), tile(gravel)
    # fields: patchwork of rectangles (nearest seed in the Chebyshev metric, rows stretched 1.3x)
    from scipy.spatial import cKDTree

    nf = 400
    cy, cx = rng.uniform(0, T, nf), rng.uniform(0, T, nf)
    yy, xx = np.mgrid[0:T, 0:T].astype(np.float32)
    tree = cKDTree(np.stack([cy * 1.3, cx], -1))
    Th = (T + 1) // 2  # labels on a half-resolution grid, repeated (fast; field edges at 2 texels)
    gy, gx = np.mgrid[0:Th, 0:Th].astype(np.float32) * 2 + 0.5
    _, lab = tree.query(np.stack([gy.ravel() * 1.3, gx.ravel()], -1), p=np.inf)
    lab = np.repeat(np.repeat(lab.reshape(Th, Th), 2, 0), 2, 1)[:T, :T].astype(np.int32)
    palette = np.array([[0.36, 0.45, 0.20], [0.55, 0.52, 0.28], [0.45, 0.40, 0.25], [0.30, 0.42, 0.18],
                        [0.62, 0.58, 0.36], [0.40, 0.33, 0.22], [0.50, 0.55, 0.30]], np.float32)
    col = palette[rng.integers(0, len(palette), nf)][lab]
    shade = 0.8 + 0.4 * g_det[..., None]
    col = col * shade
    # forest patches from thresholded noise, textured with a darkened grass photo
    forest = _value_noise((T, T), T / 14, rng)
    fmask = (forest > 0.9)[..., None]
    fcol = np.array([0.10, 0.20, 0.08], np.float32) * (0.5 + 1.0 * g_det[..., None])
    col = np.where(fmask, fcol, col)
    # roads: a few straight lines, gravel-textured
    road = np.zeros((T, T), bool)
    width = max(2, T // 700)
    for _ in range(6):
        a = rng.uniform(0, np.pi)
        c = rng.uniform(0.1, 0.9) * T
        dist = np.abs((xx - T / 2) * np.cos(a) + (yy - T / 2) * np.sin(a) - (c - T / 2))
        road |= dist < width
    rcol = (0.35 + 0.45 * s_det)[..., None] * np.array([1.0, 0.98, 0.95], np.float32)
    col = np.where(road[..., None], rcol, col)
    # field boundaries: hedgerows (dark lines) where the label changes
    edge = np.zeros((T, T), bool)
    edge[1:, :] |= lab[1:, :] != lab[:-1, :]
    edge[:, 1:] |= lab[:, 1:] != lab[:, :-1]
    col = np.where(edge[..., None] & ~road[..., None], col * 0.45, col)
    # bushes and rocks: many small dark/bright specks (stable corners for feature detectors)
    ns = T * T // 200
    sy, sx = rng.integers(0, T, ns), rng.integers(0, T, ns)
    size = rng.integers(1, 3, ns)
    tone = np.where(rng.random(ns) < 0.8, 0.35, 1.5).astype(np.float32)
    for k in (1, 2):
        sel = size >= k
        yk, xk = np.clip(sy[sel] + k - 1, 0, T - 1), np.clip(sx[sel] + k - 1, 0, T - 1)
        col[sy[sel], sx[sel]] *= tone[sel, None]
        col[yk, xk] *= tone[sel, None]
    return np.clip(col, 0, 1).astype(np.float32)


def build_detail_textures():
    """The two scikit-image photographs as float32 grey (512, 512) arrays in [0, 1]: grass, gravel."""
    from skimage import data as skdata

    return (skdata.grass().astype(np.float32) / 255.0, skdata.gravel().astype(np.float32) / 255.0)


@dataclass(frozen=True)
class Scatter:
    """Scattered objects on the terrain: ``kind`` (N,) 0 tree / 1 building, ``north_m``, ``east_m``,
    ``height_m`` (ground height at the foot), ``scale`` (N,), ``yaw_rad`` (N,)."""

    kind: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    height_m: np.ndarray
    scale: np.ndarray
    yaw_rad: np.ndarray


def scatter_objects(hf: Heightfield, n_trees: int = 400, n_buildings: int = 80, seed: int = 0,
                    keep_clear_m: float = 0.0) -> Scatter:
    """Seeded positions of trees and buildings on the heightfield (they give corners to detectors).

    Trees cluster (a few groves plus singles), buildings come in small villages. ``keep_clear_m``
    keeps a disc around the origin free.
    """
    from scipy.interpolate import RegularGridInterpolator

    if n_trees < 0 or n_buildings < 0:
        raise ValueError(f"n_trees/n_buildings: {n_trees!r}/{n_buildings!r} are not allowed; expected >= 0")
    rng = np.random.default_rng(seed + 7)
    half = 0.45 * (hf.north_m[-1] - hf.north_m[0])
    groves = rng.uniform(-half, half, (12, 2))
    t_c = groves[rng.integers(0, len(groves), n_trees)] + rng.normal(0, 80, (n_trees, 2))
    singles = rng.random(n_trees) < 0.5  # half the trees stand alone, spread over the whole patch
    t_c[singles] = rng.uniform(-half, half, (int(singles.sum()), 2))
    villages = rng.uniform(-half, half, (6, 2))
    b_c = villages[rng.integers(0, len(villages), n_buildings)] + rng.normal(0, 60, (n_buildings, 2))
    ne = np.clip(np.concatenate([t_c, b_c]), -half, half)
    if keep_clear_m > 0:
        r = np.hypot(ne[:, 0], ne[:, 1])
        far = r >= keep_clear_m
        ne[~far] *= (keep_clear_m / np.maximum(r[~far], 1e-3))[:, None]
    kind = np.concatenate([np.zeros(n_trees, np.int64), np.ones(n_buildings, np.int64)])
    h = RegularGridInterpolator((hf.north_m, hf.east_m), hf.height_m)(ne)
    scale = np.concatenate([rng.uniform(0.7, 1.4, n_trees), rng.uniform(0.8, 1.6, n_buildings)])
    yaw = rng.uniform(0, 2 * np.pi, len(kind))
    return Scatter(kind, ne[:, 0], ne[:, 1], h, scale, yaw)
