"""Scattered trees and buildings on the DEM terrain (imports bpy)."""

from __future__ import annotations

import bpy
import numpy as np

from vsaa.conventions import RigidTransform

from .meshes import principled_material
from .poses import Anchor

__all__ = ["add_scatter"]


def _box_enu(x, y, z, sx, sy, sz):
    c = np.array([x, y, z], float)
    h = np.array([sx, sy, sz], float) / 2
    corners = np.array([[a, b, cc] for a in (-1, 1) for b in (-1, 1) for cc in (-1, 1)]) * h + c
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return corners, faces


def _cone_enu(z0, radius, height, n):
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = [[radius * np.cos(a), radius * np.sin(a), z0] for a in ang] + [[0, 0, z0 + height]]
    faces = [(i, (i + 1) % n, n) for i in range(n)] + [tuple(range(n - 1, -1, -1))]
    return np.array(v), faces


def _tree_mesh():
    """Trunk box + cone crown (ENU local, z up, foot at 0)."""
    tree_mat = principled_material("tree", (0.06, 0.16, 0.05), roughness=0.9)
    trunk_mat = principled_material("trunk", (0.15, 0.10, 0.06), roughness=0.9)
    tv, tf, tm = [], [], []
    bv, bfc = _box_enu(0, 0, 1.5, 0.5, 0.5, 3.0)
    tv += bv.tolist()
    tf += bfc
    tm += [1] * len(bfc)
    cv, cf = _cone_enu(2.0, 3.2, 10.0, 10)
    tf += [tuple(i + len(tv) for i in f) for f in cf]
    tv += cv.tolist()
    tm += [0] * len(cf)
    tree = bpy.data.meshes.new("tree")
    tree.from_pydata(tv, [], [list(f) for f in tf])
    tree.materials.append(tree_mat)
    tree.materials.append(trunk_mat)
    tree.polygons.foreach_set("material_index", np.asarray(tm, np.int32))
    tree.update()
    return tree


def _house_mesh():
    """Box + gabled roof (ENU local, z up, foot at 0)."""
    wall_mat = principled_material("wall", (0.75, 0.72, 0.65), roughness=0.8)
    roof_mat = principled_material("roof", (0.45, 0.12, 0.08), roughness=0.7)
    hv, hf_ = _box_enu(0, 0, 2.5, 12.0, 8.0, 5.0)
    rv = np.array([[-6, -4, 5], [6, -4, 5], [6, 4, 5], [-6, 4, 5], [-6, 0, 8], [6, 0, 8]], float)
    rf = [(0, 1, 5, 4), (2, 3, 4, 5), (1, 2, 5), (3, 0, 4)]
    house = bpy.data.meshes.new("house")
    verts = hv.tolist() + rv.tolist()
    faces = [list(f) for f in hf_] + [[i + 8 for i in f] for f in rf]
    house.from_pydata(verts, [], faces)
    house.materials.append(wall_mat)
    house.materials.append(roof_mat)
    house.polygons.foreach_set("material_index", np.asarray([0] * 6 + [1] * 4, np.int32))
    house.update()
    return house


def add_scatter(scene, sc) -> list:
    """Instances of one tree and one house mesh (:class:`assets.terrain.Scatter`); returns their anchors."""
    from mathutils import Euler

    tree = _tree_mesh()
    house = _house_mesh()
    anchors = []
    for i in range(len(sc.kind)):
        me = tree if sc.kind[i] == 0 else house
        obj = bpy.data.objects.new(f"scatter_{i}", me)
        s = float(sc.scale[i])
        obj.scale = (s, s, s)
        obj.rotation_euler = Euler((0.0, 0.0, float(sc.yaw_rad[i])))
        scene.collection.objects.link(obj)
        # the ENU foot position; moved with the floating origin
        anchors.append(Anchor(obj, RigidTransform(np.eye(3), [sc.east_m[i], sc.north_m[i], sc.height_m[i]]), "enu"))
    return anchors
