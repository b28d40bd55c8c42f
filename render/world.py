"""What a scenario's world is made of, put into a :class:`render.scene.BlenderScene` (imports bpy).

Sky and sun, then by kind: calibration spheres, or the terrain (FlightGear scenery, the DEM or a flat
plane) and the intruder (FlightGear's Cessna 172P or the hand-built Cessna). Returns the facts that go
into ``metadata.json`` (``scene``): what was built, from which assets, under which licence.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsaa.scenario import Scenario

from .clearance import clearance_along_path, path_points_ned
from .sky import SkyOptions

__all__ = ["build_world", "flightgear_asset_info"]


def flightgear_asset_info(fg_root) -> dict:
    """Source, package version and licence of the FlightGear data in use (for metadata)."""
    from assets import fgdata

    # Inside the project the root is recorded relative to it, so that metadata.json does not depend on
    # where the checkout lives; an external tree (VSAA_FLIGHTGEAR_ROOT) keeps its absolute path.
    project = Path(fgdata.__file__).resolve().parent.parent
    root = Path(fg_root).resolve()
    root_text = root.relative_to(project).as_posix() if root.is_relative_to(project) else str(root)
    return {"source": f"Debian package {fgdata.PACKAGE}", "package_version": fgdata.VERSION,
            "licence": "GPL-2+", "root": root_text,
            "note": "images rendered from FlightGear data are derived works under GPL-2+"}


def _sky(bs, sc: Scenario, plan) -> dict:
    s = sc.scene
    sky = SkyOptions(sun_elevation_deg=s.sun_elevation_deg, sun_azimuth_deg=s.sun_azimuth_deg,
                     sky_type="SINGLE_SCATTERING" if s.sky == "nishita_single" else "MULTIPLE_SCATTERING",
                     aerosol_density=1.0 + 4.0 * s.haze)
    alt = float(-np.mean([c.centre[2] for c in plan.cam_from_world]))
    if s.terrain == "flightgear" and sc.kind != "calibration":
        alt += sc.scene_origin_elevation_m()  # the Nishita sky's altitude is above sea level
    bs.add_sky(sky, camera_altitude_m=alt, clouds=s.clouds, seed=sc.seed)
    return {"sky": sky.to_dict(), "clouds": s.clouds}


def _flightgear_terrain(bs, sc: Scenario, plan) -> dict:
    from assets.fgdata import flightgear_root
    from assets.fgterrain import load_terrain

    s = sc.scene
    root = flightgear_root()
    lat0, lon0 = sc.scene_origin_latlon()
    h0 = sc.scene_origin_elevation_m()
    pts = path_points_ned(plan)
    reach = float(np.hypot(pts[:, 0], pts[:, 1]).max()) + s.scenery_radius_m
    terrain = load_terrain(root, lat0, lon0, reach, s.season, h0_m=h0)
    tinfo = bs.add_fg_terrain(terrain, h0)
    down, ok = terrain.ground_down_m_many(pts[:, 0], pts[:, 1])
    ground = np.where(ok, down, np.nan)  # NaN outside the loaded tiles (no ground known there)
    return {"terrain": {"kind": "flightgear", "origin": s.origin(), "origin_lat_lon_deg": [lat0, lon0],
                        "origin_elevation_m": h0, "radius_m": reach, "season": s.season,
                        "tiles": [str(getattr(t, "name", t)) for t in terrain.tiles], **tinfo,
                        **clearance_along_path(pts, ground, "FlightGear terrain")},
            "assets": flightgear_asset_info(root)}


def _dem_landclass_material(hf, sc: Scenario):
    from assets.dem_landclass import DEM_LANDCLASSES, DEM_TEXTURE_PLACE, dem_landclass_map
    from assets.fgdata import flightgear_root
    from assets.fgmaterials import resolve

    from .terrain_dem import landclass_dem_material

    root = flightgear_root()
    found = resolve(root, *DEM_TEXTURE_PLACE, season=sc.scene.season)
    missing = [c for c in DEM_LANDCLASSES if c not in found or not found[c].texture_path.is_file()]
    if missing:
        raise RuntimeError(f"scene.dem_texture 'flightgear': no texture for landclasses {missing} in {root}; "
                           "run `make assets`")
    textures = [(c, found[c].texture_path, found[c].xsize_m, found[c].ysize_m) for c in DEM_LANDCLASSES]
    labels = dem_landclass_map(hf, seed=sc.seed)
    mat = landclass_dem_material(hf, labels, textures)
    return mat, {"landclass_textures": {c: p.name for c, p, _, _ in textures},
                 "assets": flightgear_asset_info(root)}


def _dem_terrain(bs, sc: Scenario, plan) -> dict:
    from assets.terrain import (
        TerrainOptions,
        build_detail_textures,
        build_heightfield,
        build_landcover_texture,
        scatter_objects,
    )

    s = sc.scene
    size = float(min(s.terrain_size_m, 24000.0))
    topts = TerrainOptions(size_m=size, spacing_m=max(5.0, size / 400.0), relief_scale=s.terrain_relief_scale,
                           micro_relief_m=s.micro_relief_m, offset_n_m=s.terrain_offset_n_m,
                           offset_e_m=s.terrain_offset_e_m)
    hf = build_heightfield(topts, seed=sc.seed)
    n_obj = int(min(4000, s.objects_per_km2 * (size / 1000.0) ** 2))
    scat = scatter_objects(hf, n_trees=int(0.8 * n_obj), n_buildings=n_obj - int(0.8 * n_obj), seed=sc.seed)
    extra = {}
    if s.dem_texture == "procedural":
        tex = build_landcover_texture(hf, topts, seed=sc.seed)
        bs.add_terrain(hf, tex, scatter=scat, detail=build_detail_textures())
    else:
        material, extra = _dem_landclass_material(hf, sc)
        bs.add_terrain(hf, None, scatter=scat, material=material)
    info = {**topts.__dict__, "kind": "dem", "dem": "matplotlib jacksboro_fault_dem.npz",
            "dem_texture": s.dem_texture, "dem_window_rows_cols": list(hf.dem_window), "n_objects": n_obj,
            "height_range_m": [float(hf.height_m.min()), float(hf.height_m.max())], **extra}
    pts = path_points_ned(plan)
    from scipy.interpolate import RegularGridInterpolator

    inside = (np.abs(pts[:, 0]) < hf.north_m[-1]) & (np.abs(pts[:, 1]) < hf.east_m[-1])
    ground = np.full(len(pts), np.nan)
    if inside.any():
        ground[inside] = -RegularGridInterpolator((hf.north_m, hf.east_m), hf.height_m)(pts[inside, :2])
    info.update(clearance_along_path(pts, ground, "DEM terrain"))
    return {"terrain": info}


def _intruder(bs, sc: Scenario) -> dict:
    if sc.intruder.model == "cessna172":
        from assets.cessna172 import build_cessna172

        bs.add_intruder(build_cessna172())
        return {"intruder_model": "assets.cessna172 (vsaa.aircraft.CESSNA172 dimensions)"}
    from assets.c172p import load_c172p
    from assets.fgdata import flightgear_root

    root = flightgear_root()
    mesh = load_c172p(root, sc.intruder.livery)
    bs.add_c172p(mesh)
    g = sc.intruder.aircraft()
    return {"intruder_model": {"model": "c172p", "livery": mesh.livery, "source": str(mesh.source),
                               "licence": mesh.licence, "n_parts": len(mesh.parts),
                               "n_triangles": int(sum(len(p.triangles) for p in mesh.parts)),
                               "wingtips_body_m": g.wingtips_body_m().tolist(), "wingspan_m": float(g.wingspan_m),
                               "assets": flightgear_asset_info(root)}}


def build_world(bs, sc: Scenario, plan) -> dict:
    """Sky, terrain and intruder (or calibration targets) of ``sc`` into ``bs``; returns the scene facts."""
    info = _sky(bs, sc, plan)
    if sc.kind == "calibration":
        bs.add_targets(plan.targets)
        return info
    t = sc.scene.terrain
    if t == "flightgear":
        info.update(_flightgear_terrain(bs, sc, plan))
    elif t == "dem":
        info.update(_dem_terrain(bs, sc, plan))
    else:
        bs.add_ground_plane()
        info["terrain"] = "flat ground plane at height 0"
    if plan.intruder_world_from_body is not None:
        info.update(_intruder(bs, sc))
    return info
