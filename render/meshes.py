"""Small builders shared by the scene modules: principled materials and mesh objects (imports bpy)."""

from __future__ import annotations

import bpy
import numpy as np

__all__ = ["mesh_from_triangles", "mesh_from_triangles_reference", "mesh_object", "principled_material",
           "triangle_defects"]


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


def _defective_triangles(tris) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boolean masks (M,) of what ``validate()`` removes from triangles.

    ``degenerate``: a vertex repeated. ``repeat``: the same vertices in the same winding as an earlier
    triangle. ``validate()`` keeps one copy, and which one varies between processes (Blender 5.0 sorts the
    faces in parallel; the flyover's duplicate pair has different UVs), so the builder keeps the first,
    always. ``reversed``: the vertices of another triangle in the opposite winding (left to validate).
    """
    t = np.asarray(tris).reshape(-1, 3)
    s = np.sort(t, axis=1)
    degenerate = (s[:, 0] == s[:, 1]) | (s[:, 1] == s[:, 2])
    repeat = np.zeros(len(t), bool)
    reversed_ = np.zeros(len(t), bool)
    if len(t):
        rot = np.argmin(t, axis=1)  # each triangle rotated so that its smallest index leads (same winding)
        canon = np.take_along_axis(t, (rot[:, None] + np.arange(3)) % 3, axis=1)
        ok = ~degenerate
        _, first = np.unique(_row_keys(canon[ok]), return_index=True)
        keep = np.zeros(ok.sum(), bool)
        keep[first] = True
        repeat[np.flatnonzero(ok)[~keep]] = True
        left = np.flatnonzero(ok & ~repeat)
        _, inv, cnt = np.unique(_row_keys(s[left]), return_inverse=True, return_counts=True)
        reversed_[left[cnt[inv.ravel()] > 1]] = True
    return degenerate, repeat, reversed_


def _row_keys(rows):
    """One sortable key per (K, 3) index row: an int64 below 2**21 vertices (a 1-D sort, ~50x faster
    than ``np.unique(axis=0)``), else the rows as bytes."""
    rows = np.ascontiguousarray(rows, np.int64)
    if not len(rows) or rows.max() < 2 ** 21:
        return (rows[:, 0] << 42) | (rows[:, 1] << 21) | rows[:, 2]
    return rows.view(np.dtype((np.void, 24))).ravel()


def triangle_defects(verts, tris) -> dict:
    """What ``Mesh.validate()`` would repair in a triangle mesh, counted with numpy.

    Parameters
    ----------
    verts : (N, 3) ndarray
    tris : (M, 3) int ndarray
        Indices into ``verts`` (already checked to be in range).

    Returns
    -------
    dict
        ``nonfinite_vertices`` (a NaN or infinite coordinate), ``degenerate_triangles`` (a vertex
        repeated), ``repeated_triangles`` (an earlier triangle's vertices in the same winding: the
        FlightGear terrain of the flyover has one, tests/test_render_meshes.py), ``reversed_duplicates``
        (triangles on the same vertices in opposite windings, all of them counted).
    """
    degenerate, repeat, reversed_ = _defective_triangles(tris)
    return {"nonfinite_vertices": int((~np.isfinite(np.asarray(verts))).any(axis=1).sum()),
            "degenerate_triangles": int(degenerate.sum()), "repeated_triangles": int(repeat.sum()),
            "reversed_duplicates": int(reversed_.sum())}


def _set_attribute(me, name, values, prop, fallback):
    """Write a mesh attribute's values in one copy; ``fallback()`` where Blender does not expose it."""
    at = me.attributes.get(name)
    if at is None:
        fallback()
    else:
        at.data.foreach_set(prop, values)


def mesh_from_triangles(name, verts, tris, uv=None, material_ids=None, smooth=True, face_floats=None):
    """A mesh datablock from arrays, written straight into its attributes (large meshes).

    The positions, corner vertices, UVs and material indices are written with ``foreach_set`` on the
    mesh's attribute arrays (one copy each; the ``MeshVertex``/``MeshLoop``/``MeshPolygon`` properties go
    through a per-element getter and cost seconds for the 400k-triangle FlightGear terrain). Edges are
    derived by Blender (``update(calc_edges=True)``). The repairs ``validate()`` would make to triangles
    (dropping degenerate triangles and repeats of an earlier triangle, see :func:`triangle_defects`) are made here with numpy, and
    ``validate()`` itself (~1.4 s for 400k triangles) runs only for non-finite coordinates and reversed
    duplicates; the mesh is the
    one the per-element builder plus ``validate()`` wrote (tests/test_render_meshes.py).

    Parameters
    ----------
    name : str
    verts : (N, 3) ndarray
        Blender (ENU) coordinates, stored as float32 by Blender: keep them near the origin.
    tris : (M, 3) int ndarray
    uv : (M, 3, 2) ndarray or None
        Per-corner texture coordinates (layer ``"uv"``).
    material_ids : (M,) int ndarray or None
        Set here, not on the returned mesh: the repairs drop triangles, and indices written afterwards on
        the faces left would shift every face after a dropped one.
    smooth : bool
        Smooth shading (vertex normals interpolated).
    face_floats : dict of str to (M,) ndarray, or None
        Per-triangle values kept as float ``FACE`` attributes of those names, dropped with their triangles
        by the repairs (so they stay with their faces; e.g. the intruder's per-part crease angle).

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
    if uv is not None:
        uv = np.asarray(uv, np.float64)
        if uv.shape != (len(tris), 3, 2):
            raise ValueError(f"uv: shape {uv.shape} is not allowed; expected ({len(tris)}, 3, 2)")
    if material_ids is not None:
        material_ids = np.asarray(material_ids, np.int32)
        if material_ids.shape != (len(tris),):
            raise ValueError(f"material_ids: shape {material_ids.shape} is not allowed; expected ({len(tris)},)")
    face_floats = {} if face_floats is None else dict(face_floats)
    for key, values in face_floats.items():
        face_floats[key] = np.asarray(values, np.float32)
        if face_floats[key].shape != (len(tris),):
            raise ValueError(f"face_floats[{key!r}]: shape {face_floats[key].shape} is not allowed; "
                             f"expected ({len(tris)},)")
    # validate() removes degenerate and repeated triangles; do it here (keeping the first copy) and skip it
    degenerate, repeat, reversed_ = _defective_triangles(tris)
    drop = degenerate | repeat
    if drop.any():
        keep = ~drop
        tris = tris[keep]
        uv = None if uv is None else uv[keep]
        material_ids = None if material_ids is None else material_ids[keep]
        face_floats = {k: v[keep] for k, v in face_floats.items()}
    co = np.ascontiguousarray(verts, np.float32).ravel()
    corner = np.ascontiguousarray(tris, np.int32).ravel()
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    _set_attribute(me, "position", co, "vector", lambda: me.vertices.foreach_set("co", co))
    me.loops.add(tris.size)
    _set_attribute(me, ".corner_vert", corner, "value", lambda: me.loops.foreach_set("vertex_index", corner))
    me.polygons.add(len(tris))
    me.polygons.foreach_set("loop_start", np.arange(0, tris.size, 3, dtype=np.int32))
    if uv is not None:
        layer = me.uv_layers.new(name="uv")
        flat = np.ascontiguousarray(uv, np.float32).ravel()
        _set_attribute(me, layer.name, flat, "vector", lambda: layer.data.foreach_set("uv", flat))
    if material_ids is not None:
        if me.attributes.get("material_index") is None:
            me.attributes.new("material_index", "INT", "FACE")
        me.attributes["material_index"].data.foreach_set("value", material_ids)
    for key, values in face_floats.items():  # before validate(), which drops them with their faces
        me.attributes.new(key, "FLOAT", "FACE").data.foreach_set("value", values)
    me.update(calc_edges=True)
    if reversed_.any() or not np.isfinite(verts).all():  # rare: validate() repairs these its own way
        me.validate(clean_customdata=False)
    if smooth:
        me.shade_smooth()
    return me


def mesh_from_triangles_reference(name, verts, tris, uv=None, material_ids=None, smooth=True):
    """The builder before issue 15, kept as the reference :func:`mesh_from_triangles` is tested against
    (tests/test_render_meshes.py) and as the start-up bench's baseline: RNA properties per element,
    ``update``, ``validate()``. Same arguments as :func:`mesh_from_triangles` (without ``face_floats``)."""
    verts = np.asarray(verts, np.float64)
    tris = np.asarray(tris, np.int64)
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    me.loops.add(tris.size)
    me.loops.foreach_set("vertex_index", tris.astype(np.int32).ravel())
    me.polygons.add(len(tris))
    me.polygons.foreach_set("loop_start", (np.arange(len(tris)) * 3).astype(np.int32))
    if uv is not None:
        layer = me.uv_layers.new(name="uv")
        layer.data.foreach_set("uv", np.asarray(uv, np.float32).ravel())
    if material_ids is not None:
        me.polygons.foreach_set("material_index", np.asarray(material_ids, np.int32))
    me.update(calc_edges=True)
    me.validate(clean_customdata=False)
    if smooth:
        me.shade_smooth()
    return me
