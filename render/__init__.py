"""Blender (bpy, Cycles) render adapter: the only package that imports ``bpy``.

Modules that import bpy do so lazily or are named here: :mod:`render.scene` (the Blender scene) and
:mod:`render.engine` (the dataset render loop). :mod:`render.camera_params`, :mod:`render.postprocess`,
:mod:`render.writer` and :mod:`render.check` are bpy-free.
"""
