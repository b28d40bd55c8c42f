"""The Blender scene: one per dataset, poses updated per frame, never rebuilt (imports bpy).

Coordinates: Blender world is ENU (x east, y north, z up) relative to a *floating origin*: every frame
the NED point placed at Blender's origin is the camera centre, so all coordinates Blender sees stay
small (float32). All poses come in float64 from the scenario model; nothing is read back from Blender
except the rendered pixels and the object-index pass.
"""

from __future__ import annotations

import os
import struct
import tempfile
from dataclasses import dataclass

import bpy
import numpy as np

from vsaa.camera import Camera
from vsaa.conventions import ENU_FROM_NED, RigidTransform, blender_matrix_world_from_cam_from_world

from .camera_params import blender_camera_params

__all__ = ["INTRUDER_PASS_INDEX", "BlenderScene", "RenderSettings", "SkyOptions", "gpu_devices"]

INTRUDER_PASS_INDEX = 1
INTRUDER_MIN_COVERAGE = 0.05


@dataclass(frozen=True, kw_only=True)
class RenderSettings:
    """Cycles settings.

    samples : max samples per pixel; adaptive sampling stops earlier where noise is low.
    adaptive_threshold : Cycles' noise threshold (0 disables adaptive sampling).
    denoise : 'none' | 'fast' (OIDN, quality FAST, no prefilter) | 'accurate' (OIDN default).
    device : 'cpu' | 'gpu'.
    seed : Cycles' sampling seed (fixed: CPU renders are bit-identical).
    threads : 0 = all cores.
    filter_width_px : pixel filter width; 0.01 point-samples pixel centres (exact data passes).
    persistent_data : keep the BVH and data between frames.
    max_bounces : total light bounces.
    """

    samples: int = 16
    adaptive_threshold: float = 0.05
    denoise: str = "fast"
    device: str = "cpu"
    seed: int = 0
    threads: int = 0
    persistent_data: bool = True
    max_bounces: int = 4
    exposure: float = -3.0
    filter_width_px: float = 1.5

    def __post_init__(self):
        if not (isinstance(self.samples, int) and 1 <= self.samples <= 65536):
            raise ValueError(f"samples: {self.samples!r} is not allowed; expected an integer 1..65536")
        if not 0.0 <= self.adaptive_threshold <= 1.0:
            raise ValueError(f"adaptive_threshold: {self.adaptive_threshold!r} is not allowed; expected 0..1")
        if self.denoise not in ("none", "fast", "accurate"):
            raise ValueError(f"denoise: {self.denoise!r} is not allowed; expected none|fast|accurate")
        if self.device not in ("cpu", "gpu"):
            raise ValueError(f"device: {self.device!r} is not allowed; expected cpu|gpu")
        if not 0.01 <= self.filter_width_px <= 10.0:
            raise ValueError(f"filter_width_px: {self.filter_width_px!r} is not allowed; expected 0.01..10")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2 ** 31):
            raise ValueError(f"seed: {self.seed!r} is not allowed; expected an integer 0..2^31-1")

    def to_dict(self) -> dict:
        return dict(self.__dict__)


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


def gpu_devices():
    """[(backend, device name)] of the GPUs Cycles finds; empty when there are none."""
    prefs = bpy.context.preferences.addons["cycles"].preferences
    found = []
    for backend in ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL"):
        try:
            prefs.compute_device_type = backend
        except TypeError:
            continue
        prefs.get_devices()
        for d in prefs.devices:
            if d.type == backend:
                found.append((backend, d.name))
        if found:
            return found
    return found


def _mat4(M):
    from mathutils import Matrix

    return Matrix([list(map(float, row)) for row in np.asarray(M)])


class BlenderScene:
    """One Blender scene for one dataset.

    Parameters
    ----------
    camera : vsaa.camera.Camera
    settings : RenderSettings
    """

    def __init__(self, camera: Camera, settings: RenderSettings):
        self.camera = camera
        self.settings = settings
        self.params = blender_camera_params(camera)
        self._tmp = tempfile.mkdtemp(prefix="vsaa_render_")
        self._movable = []  # (object, world_from_local RigidTransform in NED) for fixed objects
        self._intruder = None
        self._intruder_pose = None
        self._haze = None
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.scene = bpy.context.scene
        self._setup_render()
        self._setup_camera()
        self._setup_compositor()

    # -- setup ---------------------------------------------------------------------------------
    def _setup_render(self):
        s, st = self.scene, self.settings
        s.render.engine = "CYCLES"
        c = s.cycles
        if st.device == "gpu":
            devs = gpu_devices()
            if not devs:
                raise RuntimeError("--device gpu: Cycles found no GPU (tried OptiX, CUDA, HIP, oneAPI, Metal); "
                                   "use --device cpu")
            prefs = bpy.context.preferences.addons["cycles"].preferences
            for d in prefs.devices:
                d.use = d.type != "CPU"
            c.device = "GPU"
            self.gpu_names = devs
        else:
            c.device = "CPU"
            self.gpu_names = []
        c.samples = st.samples
        c.use_adaptive_sampling = st.adaptive_threshold > 0
        if st.adaptive_threshold > 0:
            c.adaptive_threshold = st.adaptive_threshold
        c.seed = st.seed
        c.use_animated_seed = False
        c.pixel_filter_type = "BLACKMAN_HARRIS"
        c.filter_width = st.filter_width_px
        c.max_bounces = st.max_bounces
        c.diffuse_bounces = min(2, st.max_bounces)
        c.glossy_bounces = min(2, st.max_bounces)
        c.transmission_bounces = st.max_bounces
        c.transparent_max_bounces = 8
        c.caustics_reflective = False
        c.caustics_refractive = False
        c.use_denoising = st.denoise != "none"
        if st.denoise != "none":
            c.denoiser = "OPENIMAGEDENOISE"
            if st.denoise == "fast":
                c.denoising_quality = "FAST"
                c.denoising_prefilter = "NONE"
        s.render.use_persistent_data = st.persistent_data
        if st.threads:
            s.render.threads_mode = "FIXED"
            s.render.threads = st.threads
        s.render.resolution_x = self.params.resolution_x
        s.render.resolution_y = self.params.resolution_y
        s.render.resolution_percentage = 100
        s.render.pixel_aspect_x = self.params.pixel_aspect_x
        s.render.pixel_aspect_y = self.params.pixel_aspect_y
        s.render.film_transparent = False
        s.view_settings.view_transform = "AgX"
        s.view_settings.look = "None"
        s.view_settings.exposure = st.exposure
        s.display_settings.display_device = "sRGB"
        im = s.render.image_settings
        im.media_type = "IMAGE"
        im.file_format = "PNG"
        im.color_mode = "RGB"
        im.color_depth = "16"
        im.compression = 15
        vl = s.view_layers[0]
        vl.use_pass_object_index = True
        vl.use_pass_mist = True
        vl.use_pass_cryptomatte_object = True  # sub-pixel coverage of the intruder (thin wings)
        vl.pass_cryptomatte_depth = 2
        s.world = bpy.data.worlds.new("world")

    def _setup_camera(self):
        p = self.params
        cam = bpy.data.cameras.new("camera")
        cam.type = "PERSP"
        cam.sensor_fit = p.sensor_fit
        cam.sensor_width = p.sensor_width_mm
        cam.lens_unit = "MILLIMETERS"
        cam.lens = p.lens_mm
        cam.shift_x = p.shift_x
        cam.shift_y = p.shift_y
        cam.clip_start = 0.05
        cam.clip_end = 60_000.0
        obj = bpy.data.objects.new("camera", cam)
        self.scene.collection.objects.link(obj)
        self.scene.camera = obj
        self.cam_obj = obj

    def _exr_output_node(self, ng, color_mode: str):
        """A File Output node writing 32-bit ZIP EXR passes (``pass_*``) into the run's temp folder."""
        node = ng.nodes.new("CompositorNodeOutputFile")
        node.format.media_type = "IMAGE"  # bpy 5.0: before file_format
        node.format.file_format = "OPEN_EXR"
        node.format.color_mode = color_mode
        node.format.color_depth = "32"
        node.format.exr_codec = "ZIP"
        node.directory = self._tmp + os.sep
        node.file_name = "pass_"
        return node

    def _setup_compositor(self):
        ng = bpy.data.node_groups.new("vsaa_compositor", "CompositorNodeTree")
        ng.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        rl = ng.nodes.new("CompositorNodeRLayers")
        out = ng.nodes.new("NodeGroupOutput")
        ng.links.new(rl.outputs["Image"], out.inputs[0])
        fo = self._exr_output_node(ng, "BW")
        fo.file_output_items.new("FLOAT", "index")
        fo.file_output_items.new("FLOAT", "mist")
        ng.links.new(rl.outputs["Object Index"], fo.inputs["index"])
        ng.links.new(rl.outputs["Mist"], fo.inputs["mist"])
        fc = self._exr_output_node(ng, "RGBA")
        fc.file_output_items.new("RGBA", "crypto")
        ng.links.new(rl.outputs["CryptoObject00"], fc.inputs["crypto"])
        self.scene.compositing_node_group = ng
        self.scene.render.use_compositing = True

    # -- content -------------------------------------------------------------------------------
    def add_sky(self, sky: SkyOptions, camera_altitude_m: float = 100.0, mist_depth_m: float = 8000.0,
                clouds: bool = False, seed: int = 0):
        """Nishita sky (sun disc off) plus a sun lamp in the same direction; optional cloud layer.

        The clouds are a procedural layer in the world shader: fractal noise on the plane one unit
        above the eye (``direction / direction.z``), fading out towards the horizon, tinted from the
        sky's own brightness. They do not cast shadows.
        """
        w = self.scene.world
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
            noise.inputs["W"].default_value = float(seed % 1000)
            noise.noise_dimensions = "4D"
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
            sky_col = mix.outputs["Result"]
        nt.links.new(sky_col, bg.inputs[0])
        nt.links.new(bg.outputs[0], out.inputs[0])
        w.mist_settings.start = 0.0
        w.mist_settings.depth = mist_depth_m
        w.mist_settings.falloff = "LINEAR"
        sun = bpy.data.lights.new("sun", "SUN")
        sun.energy = sky.sun_strength
        sun.angle = float(np.radians(sky.sun_angle_deg))
        sun.color = (1.0, 0.96, 0.90)
        self.sun_light = sun
        obj = bpy.data.objects.new("sun", sun)
        self.scene.collection.objects.link(obj)
        from mathutils import Vector

        d = Vector(sky.sun_direction_enu().tolist())
        obj.rotation_euler = d.to_track_quat("Z", "Y").to_euler()  # the lamp shines along its -Z
        self.sun_obj = obj

    def _material(self, name, base, roughness=0.5, metallic=0.0, transmission=0.0, coat=0.0):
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

    def _mesh_object(self, name, verts, faces, materials=None, material_ids=None, smooth=False):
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
        self.scene.collection.objects.link(obj)
        return obj

    def add_intruder(self, mesh):
        """The intruder (an :class:`assets.cessna172.Mesh`, body-frame vertices), object index 1."""
        mats = [
            self._material("white_paint", (0.85, 0.85, 0.83), roughness=0.35, coat=0.5),
            self._material("livery_stripe", (0.55, 0.05, 0.04), roughness=0.4, coat=0.5),
            self._material("glass", (0.05, 0.07, 0.09), roughness=0.05, transmission=0.0, metallic=0.3),
            self._material("metal_prop", (0.6, 0.6, 0.62), roughness=0.3, metallic=1.0),
            self._material("rubber_dark", (0.03, 0.03, 0.03), roughness=0.8),
        ]
        obj = self._mesh_object("intruder", mesh.vertices, mesh.faces, mats, mesh.material_ids)
        obj.pass_index = INTRUDER_PASS_INDEX
        self._intruder = obj
        return obj

    def add_targets(self, targets):
        """Calibration spheres: DataFrame with target_id, n_m, e_m, d_m, radius_m; index = target_id."""
        mat = self._material("target", (0.9, 0.4, 0.1), roughness=0.6)
        base = None
        for row in targets.itertuples(index=False):
            tid = int(row.target_id)
            if not 1 <= tid <= 65535:
                raise ValueError(f"targets.target_id: {tid!r} is not allowed; expected 1..65535")
            if base is None:
                bm_verts, bm_faces = _uv_sphere(32, 16)
                base = (bm_verts, bm_faces)
            obj = self._mesh_object(f"target_{tid}", base[0] * float(row.radius_m), base[1], [mat], smooth=True)
            obj.pass_index = tid
            self._movable.append((obj, RigidTransform(np.eye(3), [row.n_m, row.e_m, row.d_m])))

    def add_ground_plane(self, size_m=20000.0, colour=(0.3, 0.35, 0.25)):
        mat = self._material("ground", colour, roughness=0.9)
        h = size_m / 2
        obj = self._mesh_object("ground", [[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], [(0, 1, 2, 3)], [mat])
        self._movable.append((obj, RigidTransform(np.eye(3), np.zeros(3)), "enu"))

    def add_terrain(self, hf, texture_rgb, scatter=None, detail=None, detail_scale_m=25.0):
        """Terrain mesh from an :class:`assets.terrain.Heightfield` and its land-cover texture.

        ``texture_rgb`` (T, T, 3) float32 sRGB, row 0 north, column 0 west; ``detail`` the (grass,
        gravel) grey photographs, tiled every ``detail_scale_m`` metres and multiplied in.
        """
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
        # texture image: Blender's row 0 is the bottom (south) row
        T = texture_rgb.shape[0]
        img = bpy.data.images.new("landcover", T, texture_rgb.shape[1], alpha=False, float_buffer=False)
        rgba = np.concatenate([texture_rgb[::-1], np.ones((*texture_rgb.shape[:2], 1), np.float32)], -1)
        img.pixels.foreach_set(rgba.astype(np.float32).ravel())
        img.pack()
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
            grass, gravel = detail
            dimg = bpy.data.images.new("detail", grass.shape[1], grass.shape[0], alpha=False, float_buffer=False)
            g = np.stack([grass[::-1], gravel[::-1], 0.5 * (grass + gravel)[::-1], np.ones_like(grass)], -1)
            dimg.pixels.foreach_set(g.astype(np.float32).ravel())
            dimg.pack()
            dimg.colorspace_settings.name = "Non-Color"
            dt = nt.nodes.new("ShaderNodeTexImage")
            dt.image = dimg
            mp = nt.nodes.new("ShaderNodeMapping")
            sx = (e[-1] - e[0]) / detail_scale_m
            sy = (n[-1] - n[0]) / detail_scale_m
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
            col_out = mix.outputs["Result"]
            bump = nt.nodes.new("ShaderNodeBump")
            bump.inputs["Strength"].default_value = 0.3
            nt.links.new(sep.outputs["Green"], bump.inputs["Height"])
            nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
        nt.links.new(col_out, bsdf.inputs["Base Color"])
        me.materials.append(mat)
        obj = bpy.data.objects.new("terrain", me)
        self.scene.collection.objects.link(obj)
        self._movable.append((obj, RigidTransform(np.eye(3), np.zeros(3)), "enu"))
        # far ground: a flat plane continuing the terrain's blended border, the land cover repeated
        far = 40_000.0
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
        self.scene.collection.objects.link(pobj)
        self._movable.append((pobj, RigidTransform(np.eye(3), np.zeros(3)), "enu"))
        if scatter is not None:
            self._add_scatter(scatter)
        return obj

    def _add_scatter(self, sc):
        from mathutils import Euler

        tree_mat = self._material("tree", (0.06, 0.16, 0.05), roughness=0.9)
        trunk_mat = self._material("trunk", (0.15, 0.10, 0.06), roughness=0.9)
        wall_mat = self._material("wall", (0.75, 0.72, 0.65), roughness=0.8)
        roof_mat = self._material("roof", (0.45, 0.12, 0.08), roughness=0.7)
        # a tree: trunk box + cone crown (ENU local, z up, foot at 0)
        tv, tf, tm = [], [], []
        bv, bfc = _box_enu(0, 0, 1.5, 0.5, 0.5, 3.0)
        tv += bv.tolist(); tf += bfc; tm += [1] * len(bfc)
        cv, cf = _cone_enu(2.0, 3.2, 10.0, 10)
        tf += [tuple(i + len(tv) for i in f) for f in cf]; tv += cv.tolist(); tm += [0] * len(cf)
        tree = bpy.data.meshes.new("tree")
        tree.from_pydata(tv, [], [list(f) for f in tf])
        tree.materials.append(tree_mat)
        tree.materials.append(trunk_mat)
        tree.polygons.foreach_set("material_index", np.asarray(tm, np.int32))
        tree.update()
        # a building: box + gabled roof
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
        for i in range(len(sc.kind)):
            me = tree if sc.kind[i] == 0 else house
            obj = bpy.data.objects.new(f"scatter_{i}", me)
            s = float(sc.scale[i])
            obj.scale = (s, s, s)
            obj.rotation_euler = Euler((0.0, 0.0, float(sc.yaw_rad[i])))
            self.scene.collection.objects.link(obj)
            # store the ENU foot position; moved with the floating origin
            self._movable.append((obj, RigidTransform(np.eye(3), [sc.east_m[i], sc.north_m[i], sc.height_m[i]]),
                                  "enu_keep_rot"))

    # -- per frame -----------------------------------------------------------------------------
    def set_pose(self, cam_from_world: RigidTransform, intruder_world_from_body: RigidTransform | None = None):
        """Place the camera (and intruder) for one frame; the floating origin is the camera centre."""
        origin = cam_from_world.centre
        self.origin_ned_m = origin
        self.cam_obj.matrix_world = _mat4(blender_matrix_world_from_cam_from_world(cam_from_world, origin))
        origin_enu = ENU_FROM_NED @ origin
        for item in self._movable:
            obj, T = item[0], item[1]
            mode = item[2] if len(item) > 2 else "ned"
            if mode == "ned":
                M = np.eye(4)
                M[:3, :3] = ENU_FROM_NED @ T.R @ ENU_FROM_NED.T
                M[:3, 3] = ENU_FROM_NED @ (T.t - origin)
                obj.matrix_world = _mat4(M)
            elif mode == "enu":
                obj.location = tuple(map(float, T.t - origin_enu))
            else:  # enu position, keep the object's own rotation/scale
                obj.location = tuple(map(float, T.t - origin_enu))
        if self._intruder is not None:
            if intruder_world_from_body is None:
                self._intruder.hide_render = True
            else:
                self._intruder.hide_render = False
                M = np.eye(4)
                M[:3, :3] = ENU_FROM_NED @ intruder_world_from_body.R
                M[:3, 3] = ENU_FROM_NED @ (intruder_world_from_body.t - origin)
                self._intruder.matrix_world = _mat4(M)

    def render(self):
        """Render the current pose.

        Returns
        -------
        rgb16 : (H, W, 3) uint16 ndarray, display-referred (AgX, sRGB), RGB order
        index : (H, W) int32 ndarray, object index per pixel (0 = nothing indexed)
        mist : (H, W) float32 ndarray, Blender mist factor (0 near .. 1 at ``mist_depth_m``)

        The intruder's pixels in ``index`` are those whose centre sees it (the object-index pass) plus
        those it covers by at least ``INTRUDER_MIN_COVERAGE`` of the pixel's filtered footprint
        (Cryptomatte): a 0.2 m wing is 0.4 px thick at 1 km and would otherwise fall between pixel
        centres and break the silhouette.
        """
        import cv2

        for f in os.listdir(self._tmp):
            os.remove(os.path.join(self._tmp, f))
        self.scene.render.filepath = os.path.join(self._tmp, "rgb.png")
        with _quiet_stdout():
            bpy.ops.render.render(write_still=True)
        bgr = cv2.imread(os.path.join(self._tmp, "rgb.png"), cv2.IMREAD_UNCHANGED)
        if bgr is None:
            raise RuntimeError(f"render: Blender wrote no image into {self._tmp}")
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        index = _read_exr_channel(os.path.join(self._tmp, "pass_index.exr"))
        mist = _read_exr_channel(os.path.join(self._tmp, "pass_mist.exr"))
        if self._intruder is not None and not self._intruder.hide_render:
            cr = _read_exr(os.path.join(self._tmp, "pass_crypto.exr"))
            hid = np.float32(cryptomatte_id(self._intruder.name))
            cov = np.where(cr[..., 0] == hid, cr[..., 1], 0.0) + np.where(cr[..., 2] == hid, cr[..., 3], 0.0)
            index = np.where((cov >= INTRUDER_MIN_COVERAGE) & (np.rint(index) == 0), INTRUDER_PASS_INDEX, index)
        H, W = self.camera.height_px, self.camera.width_px
        if rgb.shape[:2] != (H, W) or index.shape != (H, W):
            raise RuntimeError(f"render: expected {W}x{H}, got rgb {rgb.shape} index {index.shape}")
        return rgb, np.rint(index).astype(np.int32), mist.astype(np.float32)

    def close(self):
        import shutil

        shutil.rmtree(self._tmp, ignore_errors=True)


class _quiet_stdout:
    """Silence Blender's per-frame log lines on fd 1 (VSAA_BLENDER_LOG=1 keeps them)."""

    def __enter__(self):
        self.fd = None
        if os.environ.get("VSAA_BLENDER_LOG") == "1":
            return self
        try:
            import sys

            sys.stdout.flush()
            self.fd = os.dup(1)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.close(devnull)
        except OSError:
            self.fd = None
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            os.dup2(self.fd, 1)
            os.close(self.fd)
        return False


def _read_exr(path):
    """All channels of a single-layer EXR, (H, W, C) float32, row 0 at the top."""
    if not os.path.exists(path):
        raise RuntimeError(f"render: pass file {path} missing (compositor File Output did not run)")
    im = bpy.data.images.load(path, check_existing=False)
    try:
        w, h = im.size
        a = np.empty(w * h * im.channels, np.float32)
        im.pixels.foreach_get(a)
        return a.reshape(h, w, im.channels)[::-1].copy()
    finally:
        bpy.data.images.remove(im)


def murmur3_32(data: bytes, seed: int = 0) -> int:
    c1, c2 = 0xCC9E2D51, 0x1B873593
    h = seed & 0xFFFFFFFF
    n = len(data) // 4
    for i in range(n):
        k = int.from_bytes(data[4 * i:4 * i + 4], "little")
        k = (k * c1) & 0xFFFFFFFF; k = ((k << 15) | (k >> 17)) & 0xFFFFFFFF; k = (k * c2) & 0xFFFFFFFF
        h ^= k; h = ((h << 13) | (h >> 19)) & 0xFFFFFFFF; h = (h * 5 + 0xE6546B64) & 0xFFFFFFFF
    tail = data[4 * n:]; k = 0
    for i, b in enumerate(tail): k |= b << (8 * i)
    if tail:
        k = (k * c1) & 0xFFFFFFFF; k = ((k << 15) | (k >> 17)) & 0xFFFFFFFF; k = (k * c2) & 0xFFFFFFFF; h ^= k
    h ^= len(data)
    h ^= h >> 16; h = (h * 0x85EBCA6B) & 0xFFFFFFFF; h ^= h >> 13; h = (h * 0xC2B2AE35) & 0xFFFFFFFF; h ^= h >> 16
    return h
def cryptomatte_id(name: str) -> float:
    """Cryptomatte id of an object name: MurmurHash3 (x86, 32 bit, seed 0) as a float32 value."""
    h = murmur3_32(name.encode())
    e = (h >> 23) & 255
    if e == 0 or e == 255:
        h ^= 1 << 23
    return struct.unpack("<f", struct.pack("<I", h))[0]


def _read_exr_channel(path):
    """First channel of a single-layer EXR, (H, W) float32, row 0 at the top (read through bpy)."""
    if not os.path.exists(path):
        raise RuntimeError(f"render: pass file {path} missing (compositor File Output did not run)")
    im = bpy.data.images.load(path, check_existing=False)
    try:
        w, h = im.size
        a = np.empty(w * h * im.channels, np.float32)
        im.pixels.foreach_get(a)
        return a.reshape(h, w, im.channels)[::-1, :, 0].copy()
    finally:
        bpy.data.images.remove(im)


def _uv_sphere(nu, nv):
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
