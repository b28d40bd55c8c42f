"""FlightGear's real scenery in the scene (imports bpy): BTG tiles, landclass photo textures, an ocean.

Input is an :class:`assets.fgterrain.TerrainMesh`: per landclass, vertices in the local NED frame of the
tangent plane at the scenario origin (WGS-84, SPEC §2; the origin on the ground), triangles, per-corner
texture coordinates and the landclass texture. Here they become one Blender object (ENU, a material
slot per landclass) that the floating origin moves every frame, plus a curved ocean disc at sea level
around it that fills the view beyond the loaded tiles up to the camera's clip distance.

float32: the tiles reach ``scenery_radius_m`` (default 12 km) from the path; at 16 km float32 resolves
~1 mm, far below a pixel. Ground truth never comes from these vertices.
"""

from __future__ import annotations

import bpy
import numpy as np

from vsaa.conventions import RigidTransform

from .meshes import mesh_from_triangles
from .poses import Anchor

__all__ = ["EARTH_RADIUS_M", "WATER_LANDCLASSES", "add_fg_terrain", "landclass_material", "ocean_disc"]

EARTH_RADIUS_M = 6_371_000.0
OCEAN_RADIUS_M = 60_000.0  # the camera's clip_end
WATER_LANDCLASSES = frozenset({"Ocean", "Lake", "Pond", "Reservoir", "Stream", "Canal", "Watercourse",
                               "Lagoon", "Estuary"})  # glossy; dry and intermittent lakes stay matte
_ORIGIN = RigidTransform(np.eye(3), np.zeros(3))


def landclass_material(landclass: str, texture, cache: dict):
    """One principled material per landclass: its photo texture, matte for land, glossy for water."""
    if landclass in cache:
        return cache[landclass]
    m = bpy.data.materials.new(f"fg_{landclass}"[:60])
    nt = m.node_tree
    bsdf = nt.nodes.get("Principled BSDF")
    water = landclass in WATER_LANDCLASSES
    bsdf.inputs["Roughness"].default_value = 0.12 if water else 0.9
    bsdf.inputs["Specular IOR Level"].default_value = 0.5 if water else 0.3
    if texture is not None:
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = bpy.data.images.load(str(texture), check_existing=True)
        tex.interpolation = "Linear"
        tex.extension = "REPEAT"
        uvn = nt.nodes.new("ShaderNodeUVMap")
        uvn.uv_map = "uv"
        nt.links.new(uvn.outputs["UV"], tex.inputs["Vector"])
        nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = (0.02, 0.06, 0.09, 1.0) if water else (0.2, 0.25, 0.15, 1.0)
    cache[landclass] = m
    return m


def ocean_disc(h0_m: float, radius_m: float = OCEAN_RADIUS_M, rings: int = 48, segments: int = 96,
               below_m: float = 0.5):
    """Vertices (ENU) and triangles of a disc on the sea surface as seen from the tangent plane.

    Sea level at horizontal distance r lies ``h0_m + r^2 / (2 R)`` below the origin (Earth curvature:
    7.8 m at 10 km). The disc sits ``below_m`` lower, so the tiles' own sea (and every coast) is drawn
    over it; its rings are spaced geometrically (dense near the camera, coarse at the horizon).
    """
    r = np.concatenate([[0.0], np.geomspace(50.0, radius_m, rings)])
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    R, A = np.meshgrid(r[1:], a, indexing="ij")
    xy = np.stack([R * np.cos(A), R * np.sin(A)], -1).reshape(-1, 2)
    z = -(h0_m + below_m) - (xy ** 2).sum(-1) / (2 * EARTH_RADIUS_M)
    verts = np.concatenate([[[0.0, 0.0, -(h0_m + below_m)]], np.column_stack([xy, z])])
    tris = []
    for j in range(segments):  # centre fan
        tris.append((0, 1 + j, 1 + (j + 1) % segments))
    for i in range(rings - 1):
        for j in range(segments):
            a0 = 1 + i * segments + j
            a1 = 1 + i * segments + (j + 1) % segments
            b0, b1 = a0 + segments, a1 + segments
            tris += [(a0, b0, b1), (a0, b1, a1)]
    return verts, np.asarray(tris, np.int64)


def add_fg_terrain(scene, terrain, h0_m: float = 0.0) -> tuple[list, dict]:
    """The tiles of ``terrain`` (an :class:`assets.fgterrain.TerrainMesh`) and the ocean disc.

    Parameters
    ----------
    scene : bpy.types.Scene
    terrain : assets.fgterrain.TerrainMesh
        Vertices in NED of the tangent plane at the origin, which lies on the ground at ``h0_m`` above
        mean sea level.
    h0_m : float
        The origin's height above mean sea level (places the ocean).

    Returns
    -------
    anchors : list of Anchor
    info : dict
        Landclasses, triangle counts and textures used (for metadata).
    """
    cache: dict = {}
    verts, tris, uvs, mids, names = [], [], [], [], []
    off = 0
    ocean_part = None
    for part in terrain.parts:
        t = np.asarray(part.triangles, np.int64)
        if not len(t):
            continue
        mat = landclass_material(part.landclass, part.texture, cache)
        if mat.name not in names:
            names.append(mat.name)
        v = np.asarray(part.vertices_ned_m, np.float64)
        verts.append(np.column_stack([v[:, 1], v[:, 0], -v[:, 2]]))  # NED -> ENU
        tris.append(t + off)
        uvs.append(np.asarray(part.uv, np.float64))
        mids.append(np.full(len(t), names.index(mat.name), np.int32))
        off += len(v)
        if part.landclass == "Ocean" and ocean_part is None:
            ocean_part = part
    if not verts:
        raise ValueError("terrain: the TerrainMesh has no triangles (no tiles loaded around the origin?)")
    # material indices go in with the triangles: the builder drops repeated triangles (the PHNL terrain has
    # one), and indices set afterwards on the faces left would shift every face after a dropped one
    me = mesh_from_triangles("terrain_fg", np.concatenate(verts), np.concatenate(tris), uv=np.concatenate(uvs),
                             material_ids=np.concatenate(mids), smooth=True)
    for n in names:
        me.materials.append(bpy.data.materials[n])
    me.update()
    obj = bpy.data.objects.new("terrain_fg", me)
    scene.collection.objects.link(obj)
    # ocean beyond the tiles, textured like the tiles' Ocean (same metres per repeat)
    ov, ot = ocean_disc(h0_m)
    size = np.asarray(ocean_part.size_m, float) if ocean_part is not None else np.array([400.0, 400.0])
    ouv = ov[ot][..., :2] / size
    ome = mesh_from_triangles("ocean", ov, ot, uv=ouv, smooth=True)
    ome.materials.append(landclass_material("Ocean", getattr(ocean_part, "texture", None), cache))
    oobj = bpy.data.objects.new("ocean", ome)
    scene.collection.objects.link(oobj)
    n_tri = {}
    for part in terrain.parts:
        n_tri[part.landclass] = n_tri.get(part.landclass, 0) + len(part.triangles)
    info = {"n_triangles": int(sum(n_tri.values())), "triangles_per_landclass": n_tri,
            "textures": sorted({str(p.texture.name) for p in terrain.parts if p.texture is not None}),
            "ocean_radius_m": OCEAN_RADIUS_M}
    return [Anchor(obj, _ORIGIN, "enu"), Anchor(oobj, _ORIGIN, "enu")], info
