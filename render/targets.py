"""Calibration-target spheres (SPEC §6.1): one object per sphere, its id as the object index (imports bpy)."""

from __future__ import annotations

import numpy as np

from vsaa.conventions import RigidTransform

from .meshes import mesh_object, principled_material
from .poses import Anchor

__all__ = ["add_targets", "uv_sphere"]


def uv_sphere(nu, nv):
    """Unit UV sphere: (V, 3) vertices and faces (triangles at the poles, quads between)."""
    th = np.linspace(0, np.pi, nv + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    v = [[0, 0, 1.0]]
    for t in th:
        for p in ph:
            v.append([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])
    v.append([0, 0, -1.0])
    v = np.array(v)
    faces = []
    for j in range(nu):
        faces.append((0, 1 + j, 1 + (j + 1) % nu))
    for i in range(nv - 2):
        for j in range(nu):
            a = 1 + i * nu + j
            b = 1 + i * nu + (j + 1) % nu
            faces.append((a, a + nu, b + nu, b))
    last = len(v) - 1
    for j in range(nu):
        a = 1 + (nv - 2) * nu + j
        b = 1 + (nv - 2) * nu + (j + 1) % nu
        faces.append((a, last, b))
    return v, faces


def add_targets(scene, targets) -> list:
    """Calibration spheres from a DataFrame (target_id, n_m, e_m, d_m, radius_m); returns their anchors."""
    mat = principled_material("target", (0.9, 0.4, 0.1), roughness=0.6)
    anchors = []
    base = None
    for row in targets.itertuples(index=False):
        tid = int(row.target_id)
        if not 1 <= tid <= 65535:
            raise ValueError(f"targets.target_id: {tid!r} is not allowed; expected 1..65535")
        if base is None:
            base = uv_sphere(32, 16)
        obj = mesh_object(scene, f"target_{tid}", base[0] * float(row.radius_m), base[1], [mat], smooth=True)
        obj.pass_index = tid
        anchors.append(Anchor(obj, RigidTransform(np.eye(3), [row.n_m, row.e_m, row.d_m])))
    return anchors
