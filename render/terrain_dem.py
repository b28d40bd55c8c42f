"""The DEM terrain (``assets.terrain.Heightfield``), its far ground and the flat ground plane (imports bpy)."""

from __future__ import annotations

import bpy
import numpy as np

from vsaa.conventions import RigidTransform

from .meshes import mesh_object, principled_material
from .poses import Anchor

__all__ = ["add_dem_terrain", "add_ground_plane", "landclass_dem_material"]

_ORIGIN = RigidTransform(np.eye(3), np.zeros(3))


def add_ground_plane(scene, size_m=20000.0, colour=(0.3, 0.35, 0.25)) -> list:
    """A flat square at height 0; returns its anchor."""
    mat = principled_material("ground", colour, roughness=0.9)
    h = size_m / 2
    obj = mesh_object(scene, "ground", [[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], [(0, 1, 2, 3)], [mat])
    return [Anchor(obj, _ORIGIN, "enu")]


def _grid_mesh(hf):
    n, e, h = hf.north_m, hf.east_m, hf.height_m
    R, C = h.shape
    EE, NN = np.meshgrid(e, n)
    verts = np.stack([EE.ravel(), NN.ravel(), h.ravel()], -1)  # ENU, local to the terrain object
    idx = np.arange(R * C).reshape(R, C)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.stack([a, b, c, d], -1).reshape(-1, 4)
    me = bpy.data.meshes.new("terrain")
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    me.loops.add(faces.size)
    me.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
    me.polygons.add(len(faces))
    me.polygons.foreach_set("loop_start", (np.arange(len(faces)) * 4).astype(np.int32))
    uv = me.uv_layers.new(name="uv")
    fu = (verts[faces.ravel(), 0] - e[0]) / (e[-1] - e[0])
    fv = (verts[faces.ravel(), 1] - n[0]) / (n[-1] - n[0])
    uv.data.foreach_set("uv", np.stack([fu, fv], -1).astype(np.float32).ravel())
    me.update(calc_edges=True)
    me.validate()
    me.shade_smooth()
    return me


def _landcover_image(texture_rgb):
    # Blender's image row 0 is the bottom (south) row
    T = texture_rgb.shape[0]
    img = bpy.data.images.new("landcover", T, texture_rgb.shape[1], alpha=False, float_buffer=False)
    rgba = np.concatenate([texture_rgb[::-1], np.ones((*texture_rgb.shape[:2], 1), np.float32)], -1)
    img.pixels.foreach_set(rgba.astype(np.float32).ravel())
    img.pack()
    return img


def _detail_octaves(nt, tc, col_out, bsdf, detail, sx, sy):
    """Multiply two octaves of the grey photographs into the land cover; bump from the gravel."""
    grass, gravel = detail
    dimg = bpy.data.images.new("detail", grass.shape[1], grass.shape[0], alpha=False, float_buffer=False)
    g = np.stack([grass[::-1], gravel[::-1], 0.5 * (grass + gravel)[::-1], np.ones_like(grass)], -1)
    dimg.pixels.foreach_set(g.astype(np.float32).ravel())
    dimg.pack()
    dimg.colorspace_settings.name = "Non-Color"
    dt = nt.nodes.new("ShaderNodeTexImage")
    dt.image = dimg
    mp = nt.nodes.new("ShaderNodeMapping")
    mp.inputs["Scale"].default_value = (sx, sy, 1.0)
    nt.links.new(tc.outputs["UV"], mp.inputs["Vector"])
    nt.links.new(mp.outputs["Vector"], dt.inputs["Vector"])
    sep = nt.nodes.new("ShaderNodeSeparateColor")
    nt.links.new(dt.outputs["Color"], sep.inputs["Color"])
    # second, finer octave of the photographs (every detail_scale_m / 6, rotated by the UV scale)
    dt2 = nt.nodes.new("ShaderNodeTexImage")
    dt2.image = dimg
    mp2 = nt.nodes.new("ShaderNodeMapping")
    mp2.inputs["Scale"].default_value = (sx * 6.1, sy * 5.9, 1.0)
    mp2.inputs["Rotation"].default_value = (0.0, 0.0, 0.7)
    nt.links.new(tc.outputs["UV"], mp2.inputs["Vector"])
    nt.links.new(mp2.outputs["Vector"], dt2.inputs["Vector"])
    sep2 = nt.nodes.new("ShaderNodeSeparateColor")
    nt.links.new(dt2.outputs["Color"], sep2.inputs["Color"])
    avg = nt.nodes.new("ShaderNodeMath")
    avg.operation = "MULTIPLY_ADD"
    avg.inputs[1].default_value = 1.0
    nt.links.new(sep.outputs["Red"], avg.inputs[0])
    nt.links.new(sep2.outputs["Blue"], avg.inputs[2])
    # detail factor 0.5 .. 1.5 around the land-cover colour (sum of the two octaves, 0..2)
    mr = nt.nodes.new("ShaderNodeMapRange")
    mr.inputs["From Max"].default_value = 2.0
    mr.inputs["To Min"].default_value = 0.5
    mr.inputs["To Max"].default_value = 1.5
    nt.links.new(avg.outputs[0], mr.inputs["Value"])
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.inputs["Factor"].default_value = 1.0
    nt.links.new(col_out, mix.inputs["A"])
    cm = nt.nodes.new("ShaderNodeCombineColor")
    for k in ("Red", "Green", "Blue"):
        nt.links.new(mr.outputs["Result"], cm.inputs[k])
    nt.links.new(cm.outputs["Color"], mix.inputs["B"])
    bump = nt.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 0.3
    nt.links.new(sep.outputs["Green"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    return mix.outputs["Result"]


def _landcover_material(hf, texture_rgb, detail, detail_scale_m):
    e, n = hf.east_m, hf.north_m
    img = _landcover_image(texture_rgb)
    mat = bpy.data.materials.new("terrain")
    nt = mat.node_tree
    bsdf = nt.nodes.get("Principled BSDF")
    bsdf.inputs["Roughness"].default_value = 0.92
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.interpolation = "Cubic"
    tc = nt.nodes.new("ShaderNodeTexCoord")
    nt.links.new(tc.outputs["UV"], tex.inputs["Vector"])
    col_out = tex.outputs["Color"]
    if detail is not None:
        sx = (e[-1] - e[0]) / detail_scale_m
        sy = (n[-1] - n[0]) / detail_scale_m
        col_out = _detail_octaves(nt, tc, col_out, bsdf, detail, sx, sy)
    nt.links.new(col_out, bsdf.inputs["Base Color"])
    return mat


def landclass_dem_material(hf, labels, textures):
    """The DEM's material from a landclass map and FlightGear's photo textures.

    Parameters
    ----------
    hf : assets.terrain.Heightfield
    labels : (T, T) uint8 ndarray
        Index into ``textures`` per texel, row 0 north (:func:`assets.dem_landclass.dem_landclass_map`).
    textures : list of (landclass, texture path, xsize_m, ysize_m)
        One photo texture per label, repeated every ``xsize_m`` x ``ysize_m`` metres.
    """
    e, n = hf.east_m, hf.north_m
    span_e, span_n = float(e[-1] - e[0]), float(n[-1] - n[0])
    T = labels.shape[0]
    limg = bpy.data.images.new("landclass", labels.shape[1], T, alpha=False, float_buffer=False)
    lab = (labels[::-1].astype(np.float32) / 255.0)[..., None]  # Blender's row 0 is the south edge
    limg.pixels.foreach_set(np.concatenate([lab, lab, lab, np.ones_like(lab)], -1).ravel())
    limg.colorspace_settings.name = "Non-Color"
    limg.pack()
    mat = bpy.data.materials.new("terrain_landclass")
    nt = mat.node_tree
    bsdf = nt.nodes.get("Principled BSDF")
    bsdf.inputs["Roughness"].default_value = 0.9
    bsdf.inputs["Specular IOR Level"].default_value = 0.3
    uvn = nt.nodes.new("ShaderNodeUVMap")
    uvn.uv_map = "uv"
    lt = nt.nodes.new("ShaderNodeTexImage")
    lt.image = limg
    lt.interpolation = "Closest"
    nt.links.new(uvn.outputs["UV"], lt.inputs["Vector"])
    col = None
    for k, (_name, path, xs, ys) in enumerate(textures):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = bpy.data.images.load(str(path), check_existing=True)
        mp = nt.nodes.new("ShaderNodeMapping")
        mp.inputs["Scale"].default_value = (span_e / float(xs), span_n / float(ys), 1.0)
        nt.links.new(uvn.outputs["UV"], mp.inputs["Vector"])
        nt.links.new(mp.outputs["Vector"], tex.inputs["Vector"])
        if col is None:
            col = tex.outputs["Color"]
            continue
        cmp = nt.nodes.new("ShaderNodeMath")
        cmp.operation = "COMPARE"
        cmp.inputs[1].default_value = k / 255.0
        cmp.inputs[2].default_value = 0.4 / 255.0
        nt.links.new(lt.outputs["Color"], cmp.inputs[0])
        mix = nt.nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        nt.links.new(cmp.outputs[0], mix.inputs["Factor"])
        nt.links.new(col, mix.inputs["A"])
        nt.links.new(tex.outputs["Color"], mix.inputs["B"])
        col = mix.outputs["Result"]
    nt.links.new(col, bsdf.inputs["Base Color"])
    return mat


def _far_ground(scene, hf, mat, far=40_000.0):
    """A flat plane continuing the terrain's blended border, the land cover repeated."""
    e, n = hf.east_m, hf.north_m
    z = float(hf.edge_height_m) - 0.3
    span_e, span_n = e[-1] - e[0], n[-1] - n[0]
    pv = [[-far, -far, z], [far, -far, z], [far, far, z], [-far, far, z]]
    pme = bpy.data.meshes.new("far_ground")
    pme.from_pydata(pv, [], [[0, 1, 2, 3]])
    puv = pme.uv_layers.new(name="uv")
    uvs = [((x - e[0]) / span_e, (y - n[0]) / span_n) for x, y, _ in pv]
    puv.data.foreach_set("uv", np.asarray(uvs, np.float32).ravel())
    pme.materials.append(mat)
    pme.update()
    pobj = bpy.data.objects.new("far_ground", pme)
    scene.collection.objects.link(pobj)
    return pobj


def add_dem_terrain(scene, hf, texture_rgb, detail=None, detail_scale_m=25.0, material=None) -> list:
    """Terrain mesh from an :class:`assets.terrain.Heightfield` and its land-cover texture.

    ``texture_rgb`` (T, T, 3) float32 sRGB, row 0 north, column 0 west; ``detail`` the (grass,
    gravel) grey photographs, tiled every ``detail_scale_m`` metres and multiplied in. ``material``
    replaces the land-cover material (e.g. FlightGear's landclass photo textures). Returns the anchors
    of the terrain and its far ground.
    """
    me = _grid_mesh(hf)
    mat = material if material is not None else _landcover_material(hf, texture_rgb, detail, detail_scale_m)
    me.materials.append(mat)
    obj = bpy.data.objects.new("terrain", me)
    scene.collection.objects.link(obj)
    pobj = _far_ground(scene, hf, mat)
    return [Anchor(obj, _ORIGIN, "enu"), Anchor(pobj, _ORIGIN, "enu")]
