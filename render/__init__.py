"""Blender (bpy, Cycles) render adapter: the only package that imports ``bpy``.

The scene is built by small modules, one per thing they build (all import bpy):
:mod:`render.settings` (Cycles, colour management, passes), :mod:`render.blender_camera` (the camera
that reproduces ``K``), :mod:`render.compositor` (EXR pass outputs) and :mod:`render.passes` (reading
them back, Cryptomatte), :mod:`render.sky` (Nishita sky, sun, clouds), :mod:`render.intruder` (the
hand-built Cessna and FlightGear's c172p), :mod:`render.terrain_fg` (FlightGear tiles, ocean),
:mod:`render.terrain_dem` (DEM, ground plane), :mod:`render.scatter`, :mod:`render.targets`
(calibration spheres), :mod:`render.meshes` (shared builders), :mod:`render.poses` (floating origin),
:mod:`render.world` (what a scenario's world is made of) and :mod:`render.scene` (the one scene that
holds them). :mod:`render.engine` (the dataset render loop) imports them lazily.
:mod:`render.camera_params`, :mod:`render.clearance`, :mod:`render.postprocess`, :mod:`render.writer`
and :mod:`render.check` are bpy-free. The asset readers they use live bpy-free in :mod:`assets`.
"""
