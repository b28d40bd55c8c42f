"""A FlightGear landclass map over the DEM heightfield (pure numpy): which photo texture goes where.

The DEM terrain (``scene.terrain = "dem"``) has no land-cover data of its own, so this draws one in the
same style as :func:`assets.terrain.build_landcover_texture`: a patchwork of fields (nearest seed in the
Chebyshev metric), forest patches from thresholded value noise, a few town blobs and straight roads.
Each class is a FlightGear landclass name, so the renderer textures it with that landclass' photo
texture from ``Materials/regions/materials.xml`` (:func:`assets.fgmaterials.resolve`).
"""

from __future__ import annotations

import numpy as np

from .terrain import Heightfield, _value_noise

__all__ = ["DEM_LANDCLASSES", "DEM_TEXTURE_PLACE", "dem_landclass_map"]

# label k (0-based) -> FlightGear landclass
DEM_LANDCLASSES = ("DryCrop", "MixedCrop", "GrassCover", "Scrub", "DeciduousForest", "EvergreenForest",
                   "Town", "Road")
_FIELDS = (0, 1, 2, 3)
# The region whose materials.xml textures dress the DEM: Oahu (the asset cache holds Hawaii's textures).
DEM_TEXTURE_PLACE = (21.32, -157.92)


def dem_landclass_map(hf: Heightfield, seed: int = 0, texture_px: int = 1024) -> np.ndarray:
    """(T, T) uint8 labels into :data:`DEM_LANDCLASSES`, row 0 the north edge, column 0 the west edge.

    Parameters
    ----------
    hf : assets.terrain.Heightfield
        Only its extent is used (the map spans it).
    seed : int
    texture_px : int
        T, 64..8192.
    """
    if not isinstance(hf, Heightfield):
        raise ValueError(f"hf: {type(hf).__name__} is not allowed; expected an assets.terrain.Heightfield")  # noqa: TRY004
    T = int(texture_px)
    if not 64 <= T <= 8192:
        raise ValueError(f"texture_px: {texture_px!r} is not allowed; expected 64..8192")
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed + 11)
    span_m = float(max(hf.east_m[-1] - hf.east_m[0], hf.north_m[-1] - hf.north_m[0]))
    n_fields = int(np.clip((span_m / 300.0) ** 2, 16, 4000))  # fields ~300 m across
    cy, cx = rng.uniform(0, T, n_fields), rng.uniform(0, T, n_fields)
    Th = (T + 1) // 2  # field labels on a half-resolution grid, repeated (fast; edges at 2 texels)
    gy, gx = np.mgrid[0:Th, 0:Th].astype(np.float32) * 2 + 0.5
    _, lab = cKDTree(np.stack([cy * 1.3, cx], -1)).query(np.stack([gy.ravel() * 1.3, gx.ravel()], -1), p=np.inf)
    lab = np.repeat(np.repeat(lab.reshape(Th, Th), 2, 0), 2, 1)[:T, :T]
    labels = np.asarray(_FIELDS, np.uint8)[rng.integers(0, len(_FIELDS), n_fields)][lab]
    # forest on the top 15 % of one noise field (the top 6 % evergreen), towns on the top 4 % of another
    forest = _value_noise((T, T), T / 14, rng)
    labels[forest > np.quantile(forest, 0.85)] = DEM_LANDCLASSES.index("DeciduousForest")
    labels[forest > np.quantile(forest, 0.94)] = DEM_LANDCLASSES.index("EvergreenForest")
    town = _value_noise((T, T), T / 8, rng)
    labels[town > np.quantile(town, 0.96)] = DEM_LANDCLASSES.index("Town")
    yy, xx = np.mgrid[0:T, 0:T].astype(np.float32)
    width = max(1.0, T * 12.0 / span_m)  # 12 m wide roads
    for _ in range(6):
        a = rng.uniform(0, np.pi)
        c = rng.uniform(0.1, 0.9) * T
        d = np.abs((xx - T / 2) * np.cos(a) + (yy - T / 2) * np.sin(a) - (c - T / 2))
        labels[d < width / 2] = DEM_LANDCLASSES.index("Road")
    return labels
