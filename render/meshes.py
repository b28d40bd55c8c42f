"""Small builders shared by the scene modules: principled materials and mesh objects (imports bpy)."""

from __future__ import annotations

import bpy
import numpy as np

__all__ = ["mesh_from_triangles", "mesh_object", "principled_material"]


def principled_material(name, base, roughness=0.5, metallic=0.0, transmission=0.0, coat=0.0):
    """A Principled BSDF material of one colour (``base``: linear RGB triple)."""
    m = bpy.data.materials.new(name)
    nt = m.node_tree
    bsdf = nt.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (*base, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Metallic"].default_value = metallic
    if transmission:
        bsdf.inputs["Transmission Weight"].default_value = transmission
        bsdf.inputs["IOR"].default_value = 1.5
    if coat:
        bsdf.inputs["Coat Weight"].default_value = coat
    return m


def mesh_object(scene, name, verts, faces, materials=None, material_ids=None, smooth=False):
    """A mesh object from vertex rows and face index lists (small meshes), linked into ``scene``."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(np.asarray(verts, dtype=np.float64).tolist(), [], [list(f) for f in faces])
    me.validate(clean_customdata=False)
    if materials:
        for m in materials:
            me.materials.append(m)
        if material_ids is not None:
            me.polygons.foreach_set("material_index", np.asarray(material_ids, dtype=np.int32))
    if smooth:
        me.shade_smooth()
    me.update()
    obj = bpy.data.objects.new(name, me)
    scene.collection.objects.link(obj)
    return obj


def mesh_from_triangles(name, verts, tris, uv=None, material_ids=None, smooth=True):
    """A mesh datablock from arrays, written with ``foreach_set`` (large meshes).

    Parameters
    ----------
    name : str
    verts : (N, 3) ndarray
        Blender (ENU) coordinates, stored as float32 by Blender: keep them near the origin.
    tris : (M, 3) int ndarray
    uv : (M, 3, 2) ndarray or None
        Per-corner texture coordinates.
    material_ids : (M,) int ndarray or None
    smooth : bool
        Smooth shading (vertex normals interpolated).

    Returns
    -------
    bpy.types.Mesh
    """
    verts = np.asarray(verts, np.float64)
    tris = np.asarray(tris, np.int64)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise ValueError(f"verts: shape {verts.shape} is not allowed; expected (N, 3)")
    if tris.ndim != 2 or tris.shape[1] != 3:
        raise ValueError(f"tris: shape {tris.shape} is not allowed; expected (M, 3)")
    if len(tris) and (tris.min() < 0 or tris.max() >= len(verts)):
        raise ValueError(f"tris: indices {tris.min()}..{tris.max()} out of range for {len(verts)} vertices")
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    me.loops.add(tris.size)
    me.loops.foreach_set("vertex_index", tris.astype(np.int32).ravel())
    me.polygons.add(len(tris))
    me.polygons.foreach_set("loop_start", (np.arange(len(tris)) * 3).astype(np.int32))
    if uv is not None:
        uv = np.asarray(uv, np.float64)
        if uv.shape != (len(tris), 3, 2):
            raise ValueError(f"uv: shape {uv.shape} is not allowed; expected ({len(tris)}, 3, 2)")
        layer = me.uv_layers.new(name="uv")
        layer.data.foreach_set("uv", uv.astype(np.float32).ravel())
    if material_ids is not None:
        me.polygons.foreach_set("material_index", np.asarray(material_ids, np.int32))
    me.update(calc_edges=True)
    me.validate(clean_customdata=False)
    if smooth:
        me.shade_smooth()
    return me
