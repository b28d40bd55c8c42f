"""Nishita sky, optional procedural clouds, mist and the sun lamp that agrees with the sky (imports bpy)."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

__all__ = ["SkyOptions", "add_sky"]


@dataclass(frozen=True, kw_only=True)
class SkyOptions:
    """Nishita sky and the sun lamp that agrees with it (degrees; azimuth clockwise from north)."""

    sun_elevation_deg: float = 40.0
    sun_azimuth_deg: float = 150.0
    sky_type: str = "MULTIPLE_SCATTERING"
    air_density: float = 1.0
    aerosol_density: float = 1.0
    ozone_density: float = 1.0
    sky_strength: float = 1.0
    sun_strength: float = 80.0
    sun_angle_deg: float = 0.545

    def __post_init__(self):
        if not -5.0 <= self.sun_elevation_deg <= 90.0:
            raise ValueError(f"sun_elevation_deg: {self.sun_elevation_deg!r} is not allowed; expected -5..90")
        if self.sky_type not in ("SINGLE_SCATTERING", "MULTIPLE_SCATTERING"):
            raise ValueError(f"sky_type: {self.sky_type!r} is not allowed; expected SINGLE_SCATTERING|"
                             "MULTIPLE_SCATTERING")

    def sun_direction_enu(self) -> np.ndarray:
        """(3,) unit vector towards the sun, ENU (the Nishita convention, checked by rendering)."""
        e, a = np.radians(self.sun_elevation_deg), np.radians(self.sun_azimuth_deg)
        return np.array([np.cos(e) * np.sin(a), np.cos(e) * np.cos(a), np.sin(e)])

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _cloud_layer(nt, sky_col, seed: int):
    """Fractal noise on the plane one unit above the eye (``direction / direction.z``), fading out
    towards the horizon, tinted from the sky's own brightness; returns the mixed colour socket."""
    tc = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(tc.outputs["Generated"], sep.inputs[0])
    zz = nt.nodes.new("ShaderNodeCombineXYZ")
    for k in ("X", "Y", "Z"):
        nt.links.new(sep.outputs["Z"], zz.inputs[k])
    dv = nt.nodes.new("ShaderNodeVectorMath")
    dv.operation = "DIVIDE"
    nt.links.new(tc.outputs["Generated"], dv.inputs[0])
    nt.links.new(zz.outputs[0], dv.inputs[1])
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 1.2
    noise.inputs["Detail"].default_value = 6.0
    noise.inputs["Roughness"].default_value = 0.55
    # the dimensions first: Blender 5 lists the "W" socket only on a 4-D noise
    noise.noise_dimensions = "4D"
    noise.inputs["W"].default_value = float(seed % 1000)
    nt.links.new(dv.outputs[0], noise.inputs["Vector"])
    cover = nt.nodes.new("ShaderNodeMapRange")
    cover.inputs["From Min"].default_value = 0.52
    cover.inputs["From Max"].default_value = 0.68
    nt.links.new(noise.outputs["Fac"], cover.inputs["Value"])
    fade = nt.nodes.new("ShaderNodeMapRange")
    fade.inputs["From Min"].default_value = 0.02
    fade.inputs["From Max"].default_value = 0.25
    nt.links.new(sep.outputs["Z"], fade.inputs["Value"])
    mul = nt.nodes.new("ShaderNodeMath")
    mul.operation = "MULTIPLY"
    nt.links.new(cover.outputs["Result"], mul.inputs[0])
    nt.links.new(fade.outputs["Result"], mul.inputs[1])
    bw = nt.nodes.new("ShaderNodeRGBToBW")
    nt.links.new(sky_col, bw.inputs[0])
    gain = nt.nodes.new("ShaderNodeMath")
    gain.operation = "MULTIPLY"
    gain.inputs[1].default_value = 1.8
    nt.links.new(bw.outputs[0], gain.inputs[0])
    cc = nt.nodes.new("ShaderNodeCombineColor")
    for k in ("Red", "Green", "Blue"):
        nt.links.new(gain.outputs[0], cc.inputs[k])
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    nt.links.new(mul.outputs[0], mix.inputs["Factor"])
    nt.links.new(sky_col, mix.inputs["A"])
    nt.links.new(cc.outputs[0], mix.inputs["B"])
    return mix.outputs["Result"]


def add_sky(scene, sky: SkyOptions, camera_altitude_m: float = 100.0, mist_depth_m: float = 8000.0,
            clouds: bool = False, seed: int = 0):
    """Nishita sky (sun disc off) plus a sun lamp in the same direction; optional cloud layer.

    The clouds do not cast shadows. Returns the sun lamp object.
    """
    w = scene.world
    nt = w.node_tree
    nt.nodes.clear()
    sk = nt.nodes.new("ShaderNodeTexSky")
    sk.sky_type = sky.sky_type
    sk.sun_disc = False
    sk.sun_elevation = float(np.radians(sky.sun_elevation_deg))
    sk.sun_rotation = float(np.radians(sky.sun_azimuth_deg))
    sk.altitude = float(max(0.0, camera_altitude_m))
    sk.air_density = sky.air_density
    sk.aerosol_density = sky.aerosol_density
    sk.ozone_density = sky.ozone_density
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = sky.sky_strength
    out = nt.nodes.new("ShaderNodeOutputWorld")
    sky_col = sk.outputs[0]
    if clouds:
        sky_col = _cloud_layer(nt, sky_col, seed)
    nt.links.new(sky_col, bg.inputs[0])
    nt.links.new(bg.outputs[0], out.inputs[0])
    w.mist_settings.start = 0.0
    w.mist_settings.depth = mist_depth_m
    w.mist_settings.falloff = "LINEAR"
    sun = bpy.data.lights.new("sun", "SUN")
    sun.energy = sky.sun_strength
    sun.angle = float(np.radians(sky.sun_angle_deg))
    sun.color = (1.0, 0.96, 0.90)
    obj = bpy.data.objects.new("sun", sun)
    scene.collection.objects.link(obj)
    from mathutils import Vector

    d = Vector(sky.sun_direction_enu().tolist())
    obj.rotation_euler = d.to_track_quat("Z", "Y").to_euler()  # the lamp shines along its -Z
    return obj
