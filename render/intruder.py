"""The intruder aircraft: body-frame meshes under one object with object index 1 (imports bpy).

Body frame (SPEC §2): x nose, y right wing, z down, metres; :func:`render.poses.place_body` puts it at
its NED pose each frame. The mask comes from this object's index and Cryptomatte coverage, so every
part of the aircraft must be one object (the Cryptomatte id is the object name's hash).
"""

from __future__ import annotations

import bpy
import numpy as np

from .meshes import mesh_object, principled_material
from .passes import INTRUDER_PASS_INDEX

__all__ = ["INTRUDER_OBJECT_NAME", "add_c172p", "add_cessna172"]

INTRUDER_OBJECT_NAME = "intruder"
CREASE_ATTRIBUTE = "vsaa_crease_rad"  # per-face crease angle, carried through the mesh repairs


def add_cessna172(scene, mesh):
    """The hand-built Cessna (:class:`assets.cessna172.Mesh`) with flat principled materials."""
    mats = [
        principled_material("white_paint", (0.85, 0.85, 0.83), roughness=0.35, coat=0.5),
        principled_material("livery_stripe", (0.55, 0.05, 0.04), roughness=0.4, coat=0.5),
        principled_material("glass", (0.05, 0.07, 0.09), roughness=0.05, transmission=0.0, metallic=0.3),
        principled_material("metal_prop", (0.6, 0.6, 0.62), roughness=0.3, metallic=1.0),
        principled_material("rubber_dark", (0.03, 0.03, 0.03), roughness=0.8),
    ]
    obj = mesh_object(scene, INTRUDER_OBJECT_NAME, mesh.vertices, mesh.faces, mats, mesh.material_ids)
    obj.pass_index = INTRUDER_PASS_INDEX
    return obj


# -- FlightGear's Cessna 172P ---------------------------------------------------------------------
def _roughness_from_shininess(shininess: float) -> float:
    """AC3D/OpenGL Phong exponent (0..128) -> principled roughness (Beckmann: alpha^2 = 2 / (n + 2))."""
    alpha = np.sqrt(2.0 / (float(shininess) + 2.0))
    return float(np.clip(np.sqrt(alpha), 0.08, 0.95))


def _material_key(p):
    return (str(p.texture) if p.texture else "", str(p.normal_map) if p.normal_map else "",
            tuple(np.round(np.asarray(p.diffuse_rgb, float), 4)), tuple(np.round(np.asarray(p.specular, float), 4)),
            round(float(p.shininess), 3), round(float(p.transparency), 3))


def _c172p_material(name, p):
    """A principled material from one AC3D part's material and textures.

    Texture x diffuse colour as base colour (OpenGL's GL_MODULATE, as FlightGear draws it); specular
    level and roughness from the Phong specular colour and exponent; the normal map, where the part has
    one, in tangent space. Transparent materials (glass) are kept opaque, dark and glossy: there is no
    interior to see through to (SPEC §3 allows it).
    """
    m = bpy.data.materials.new(name)
    nt = m.node_tree
    bsdf = nt.nodes.get("Principled BSDF")
    diffuse = np.clip(np.asarray(p.diffuse_rgb, float), 0.0, 1.0)
    spec = float(np.clip(np.mean(np.asarray(p.specular, float)), 0.0, 1.0))
    glass = float(p.transparency) > 0.05
    if glass:
        bsdf.inputs["Base Color"].default_value = (0.03, 0.035, 0.04, 1.0)
        bsdf.inputs["Roughness"].default_value = 0.04
        bsdf.inputs["Metallic"].default_value = 0.3
        return m
    bsdf.inputs["Roughness"].default_value = _roughness_from_shininess(p.shininess)
    bsdf.inputs["Specular IOR Level"].default_value = float(np.clip(0.25 + spec, 0.1, 1.0))
    if p.shininess >= 30:
        bsdf.inputs["Coat Weight"].default_value = 0.3  # painted, polished skin
    if p.texture:
        img = bpy.data.images.load(str(p.texture), check_existing=True)
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = img
        tex.interpolation = "Linear"
        uvn = nt.nodes.new("ShaderNodeUVMap")
        uvn.uv_map = "uv"
        nt.links.new(uvn.outputs["UV"], tex.inputs["Vector"])
        mul = nt.nodes.new("ShaderNodeMix")
        mul.data_type = "RGBA"
        mul.blend_type = "MULTIPLY"
        mul.inputs["Factor"].default_value = 1.0
        nt.links.new(tex.outputs["Color"], mul.inputs["A"])
        mul.inputs["B"].default_value = (*diffuse, 1.0)
        nt.links.new(mul.outputs["Result"], bsdf.inputs["Base Color"])
        if p.normal_map:
            nimg = bpy.data.images.load(str(p.normal_map), check_existing=True)
            nimg.colorspace_settings.name = "Non-Color"
            ntex = nt.nodes.new("ShaderNodeTexImage")
            ntex.image = nimg
            nt.links.new(uvn.outputs["UV"], ntex.inputs["Vector"])
            nm = nt.nodes.new("ShaderNodeNormalMap")
            nm.space = "TANGENT"
            nm.uv_map = "uv"
            nt.links.new(ntex.outputs["Color"], nm.inputs["Color"])
            nt.links.new(nm.outputs["Normal"], bsdf.inputs["Normal"])
    else:
        bsdf.inputs["Base Color"].default_value = (*diffuse, 1.0)
    return m


def _mark_creases(me, crease_rad_per_face: np.ndarray):
    """Smooth shading with AC3D's crease rule: an edge between two faces is sharp where their normals
    differ by more than the crease angle of the part the faces belong to."""
    me.shade_smooth()
    n_e, n_f = len(me.edges), len(me.polygons)
    if n_e == 0:
        return
    loop_edge = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("edge_index", loop_edge)
    face = np.repeat(np.arange(n_f), 3)
    fn = np.empty(n_f * 3, np.float32)
    me.polygon_normals.foreach_get("vector", fn)
    fn = fn.reshape(n_f, 3).astype(np.float64)
    order = np.argsort(loop_edge, kind="stable")
    e_sorted, f_sorted = loop_edge[order], face[order]
    counts = np.bincount(e_sorted, minlength=n_e)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    two = np.nonzero(counts == 2)[0]
    f1, f2 = f_sorted[start[two]], f_sorted[start[two] + 1]
    cos = np.einsum("ij,ij->i", fn[f1], fn[f2])
    limit = np.cos(np.minimum(crease_rad_per_face[f1], crease_rad_per_face[f2]))
    sharp = np.ones(n_e, bool)  # boundary and non-manifold edges: sharp
    sharp[two] = cos < limit
    attr = me.attributes.get("sharp_edge") or me.attributes.new("sharp_edge", "BOOLEAN", "EDGE")
    attr.data.foreach_set("value", sharp)


def add_c172p(scene, mesh):
    """FlightGear's Cessna 172P (:class:`assets.c172p.IntruderMesh`, body-frame parts) as one object.

    All parts become one mesh (one object, so one Cryptomatte id and object index 1 for the mask);
    parts that share a material share a slot. Returns the object.
    """
    from .meshes import mesh_from_triangles

    parts = [p for p in mesh.parts if len(p.triangles)]
    if not parts:
        raise ValueError("mesh: the c172p IntruderMesh has no triangles")
    verts, tris, uvs, mids, crease = [], [], [], [], []
    slots: dict = {}
    mats = []
    off = 0
    for p in parts:
        key = _material_key(p)
        if key not in slots:
            slots[key] = len(mats)
            mats.append(_c172p_material(f"c172p_{len(mats)}_{p.name}"[:60], p))
        v = np.asarray(p.vertices_body_m, np.float64)
        t = np.asarray(p.triangles, np.int64)
        verts.append(v)
        tris.append(t + off)
        uvs.append(np.asarray(p.uv, np.float64) if p.uv is not None else np.zeros((len(t), 3, 2)))
        mids.append(np.full(len(t), slots[key], np.int32))
        crease.append(np.full(len(t), np.radians(float(p.crease_deg)), np.float64))
        off += len(v)
    # per-face values go in with the triangles: validate() drops one of each of the model's 6 pairs of
    # reversed duplicate triangles, and values set afterwards would shift onto the wrong faces
    me = mesh_from_triangles("intruder_c172p", np.concatenate(verts), np.concatenate(tris),
                             uv=np.concatenate(uvs), material_ids=np.concatenate(mids), smooth=False,
                             face_floats={CREASE_ATTRIBUTE: np.concatenate(crease)})
    for m in mats:
        me.materials.append(m)
    crease_rad = np.empty(len(me.polygons), np.float32)
    me.attributes[CREASE_ATTRIBUTE].data.foreach_get("value", crease_rad)
    me.attributes.remove(me.attributes[CREASE_ATTRIBUTE])
    _mark_creases(me, crease_rad.astype(np.float64))
    me.update()
    obj = bpy.data.objects.new(INTRUDER_OBJECT_NAME, me)
    scene.collection.objects.link(obj)
    obj.pass_index = INTRUDER_PASS_INDEX
    return obj
