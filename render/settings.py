"""Cycles render settings, colour management and render passes of the one scene (imports bpy)."""

from __future__ import annotations

from dataclasses import dataclass

import bpy

from .sampling import DENOISERS, validate_sampling

__all__ = ["RenderSettings", "apply_pass_sampling", "configure_render", "gpu_devices"]



@dataclass(frozen=True, kw_only=True)
class RenderSettings:
    """Cycles settings.

    samples : max samples per pixel; adaptive sampling stops earlier where noise is low.
    adaptive_threshold : Cycles' noise threshold (0 disables adaptive sampling).
    denoise : 'none' | 'fast' (OIDN, quality FAST, no prefilter) | 'fast_prefilter' (OIDN quality FAST,
        albedo and normal guides prefiltered FAST: at 1-2 spp whole-frame SSIM 0.89 / 0.92 instead of
        0.78 / 0.83, render/README.md) | 'accurate' (OIDN default).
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
        validate_sampling(self.samples, self.adaptive_threshold, self.denoise)
        if self.device not in ("cpu", "gpu"):
            raise ValueError(f"device: {self.device!r} is not allowed; expected cpu|gpu")
        if not 0.01 <= self.filter_width_px <= 10.0:
            raise ValueError(f"filter_width_px: {self.filter_width_px!r} is not allowed; expected 0.01..10")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2 ** 31):
            raise ValueError(f"seed: {self.seed!r} is not allowed; expected an integer 0..2^31-1")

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


def _select_device(c, st: RenderSettings) -> list:
    if st.device != "gpu":
        c.device = "CPU"
        return []
    devs = gpu_devices()
    if not devs:
        raise RuntimeError("--device gpu: Cycles found no GPU (tried OptiX, CUDA, HIP, oneAPI, Metal); "
                           "use --device cpu")
    prefs = bpy.context.preferences.addons["cycles"].preferences
    for d in prefs.devices:
        d.use = d.type != "CPU"
    c.device = "GPU"
    return devs


def apply_pass_sampling(c, samples: int, adaptive_threshold: float, denoise: str) -> None:
    """Samples, adaptive sampling and denoiser of ``scene.cycles`` (per pass of a two-pass frame)."""
    if denoise not in DENOISERS:
        raise ValueError(f"denoise: {denoise!r} is not allowed; expected {'|'.join(DENOISERS)}")
    c.samples = int(samples)
    c.use_adaptive_sampling = adaptive_threshold > 0
    if adaptive_threshold > 0:
        c.adaptive_threshold = adaptive_threshold
    c.use_denoising = denoise != "none"
    if denoise != "none":
        c.denoiser = "OPENIMAGEDENOISE"
        c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
        if denoise in ("fast", "fast_prefilter"):
            c.denoising_quality = "FAST"
            # noisy guides at low spp pass their noise on; prefiltering them costs ~0.4 CPU-s at 480x270
            c.denoising_prefilter = "FAST" if denoise == "fast_prefilter" else "NONE"
        else:  # OIDN's defaults: high quality, albedo and normal prefiltered
            c.denoising_quality = "HIGH"
            c.denoising_prefilter = "ACCURATE"


def _sampling(c, st: RenderSettings):
    apply_pass_sampling(c, st.samples, st.adaptive_threshold, st.denoise)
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


def _output(s, st: RenderSettings, params):
    s.render.use_persistent_data = st.persistent_data
    if st.threads:
        s.render.threads_mode = "FIXED"
        s.render.threads = st.threads
    s.render.resolution_x = params.resolution_x
    s.render.resolution_y = params.resolution_y
    s.render.resolution_percentage = 100
    s.render.pixel_aspect_x = params.pixel_aspect_x
    s.render.pixel_aspect_y = params.pixel_aspect_y
    s.render.film_transparent = False
    s.view_settings.view_transform = "AgX"
    s.view_settings.look = "None"
    s.view_settings.exposure = st.exposure
    s.display_settings.display_device = "sRGB"
    im = s.render.image_settings
    im.media_type = "IMAGE"  # bpy 5.0: before file_format
    im.file_format = "PNG"
    im.color_mode = "RGB"
    im.color_depth = "16"
    im.compression = 15


def _passes(s):
    vl = s.view_layers[0]
    vl.use_pass_object_index = True
    vl.use_pass_mist = True
    vl.use_pass_cryptomatte_object = True  # sub-pixel coverage of the intruder (thin wings)
    vl.pass_cryptomatte_depth = 2


def configure_render(scene, st: RenderSettings, params) -> list:
    """Cycles, sampling, denoiser, output format, view transform and passes; creates ``scene.world``.

    Parameters
    ----------
    scene : bpy.types.Scene
    st : RenderSettings
    params : render.camera_params.BlenderCameraParams
        Resolution and pixel aspect.

    Returns
    -------
    list of (backend, name)
        The GPUs in use (empty on CPU).
    """
    scene.render.engine = "CYCLES"
    gpu_names = _select_device(scene.cycles, st)
    _sampling(scene.cycles, st)
    _output(scene, st, params)
    _passes(scene)
    scene.world = bpy.data.worlds.new("world")
    return gpu_names
