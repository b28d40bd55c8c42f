"""Samples where they matter (issue 15): the intruder's image region from the ground truth, rendered
with a render border at the region's settings and composited over a cheap whole frame.

The intruder covers a few hundred of a frame's pixels. A *two-pass* frame renders the whole frame at low
samples with the denoiser (the background), then only the intruder's region -- the float64 ground-truth
projection of the intruder's body-frame bounding box, plus a margin -- with a render border at the
region's (higher) samples, and pastes the region into the background. Every pass the dataset derives
from the intruder (object index, Cryptomatte coverage -> mask; mist -> haze) is taken from the region
pass inside the region, so the mask of a two-pass frame is the mask a single-pass frame at the region's
settings gives (Cycles' per-pixel sampling depends on the absolute pixel and the seed, not on the
border; tests check it). Outside the region no intruder pixel exists (the box bounds its projection).

:func:`intruder_region` is bpy-free; :func:`render_two_pass` drives a :class:`render.scene.BlenderScene`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DENOISERS", "PassSettings", "Region", "body_box_m", "intruder_region", "render_two_pass", "set_border",
           "validate_sampling"]


DENOISERS = ("none", "fast", "fast_prefilter", "accurate")  # render.settings.apply_pass_sampling


def validate_sampling(samples, adaptive_threshold, denoise) -> None:
    """Raise ValueError naming the field unless samples, noise threshold and denoiser are allowed values."""
    if not (isinstance(samples, int) and 1 <= samples <= 65536):
        raise ValueError(f"samples: {samples!r} is not allowed; expected an integer 1..65536")
    if not 0.0 <= adaptive_threshold <= 1.0:
        raise ValueError(f"adaptive_threshold: {adaptive_threshold!r} is not allowed; expected 0..1")
    if denoise not in DENOISERS:
        raise ValueError(f"denoise: {denoise!r} is not allowed; expected {'|'.join(DENOISERS)}")


@dataclass(frozen=True)
class Region:
    """A pixel rectangle ``[x0, x1) x [y0, y1)`` (x right, y down, row 0 at the top) of a W x H image.

    ``ok`` is False when there is nothing to render (``reason`` says why); ``full`` when the region is
    the whole image (e.g. part of the box lies behind the camera).
    """

    x0: int
    y0: int
    x1: int
    y1: int
    width_px: int
    height_px: int
    ok: bool = True
    reason: str = ""

    @property
    def full(self) -> bool:
        return self.ok and (self.x0, self.y0, self.x1, self.y1) == (0, 0, self.width_px, self.height_px)

    @property
    def n_px(self) -> int:
        return (self.x1 - self.x0) * (self.y1 - self.y0) if self.ok else 0

    @property
    def slices(self) -> tuple[slice, slice]:
        """``(rows, cols)`` to index an (H, W, ...) array."""
        return slice(self.y0, self.y1), slice(self.x0, self.x1)


def intruder_region(camera, cam_from_world, world_from_body, body_box_m, margin_px: float = 8.0,
                    min_size_px: int = 16) -> Region:
    """The image region of the intruder: its body box projected through the ground truth, plus a margin.

    Parameters
    ----------
    camera : vsaa.camera.Camera
    cam_from_world : RigidTransform
        OpenCV camera from NED world (float64, the plan's).
    world_from_body : RigidTransform
        The intruder's NED pose (float64, the plan's).
    body_box_m : (2, 3) array_like
        Min and max corner of the intruder's body-frame bounding box (x nose, y right, z down), metres.
    margin_px : float
        Added on every side (covers the pixel filter's reach, the Cryptomatte coverage and the denoiser's
        context).
    min_size_px : int
        The region is grown about its centre to at least this width and height (SSIM windows, denoiser).

    Returns
    -------
    Region
        ``ok=False`` with a reason when the box projects outside the image; the whole image when a corner
        lies behind (or on) the camera plane.
    """
    box = np.asarray(body_box_m, np.float64)
    if box.shape != (2, 3) or not np.all(np.isfinite(box)) or np.any(box[1] < box[0]):
        raise ValueError(f"body_box_m: expected (2, 3) finite min/max corners, got {np.shape(body_box_m)} {box!r}")
    if not (np.isfinite(margin_px) and margin_px >= 0):
        raise ValueError(f"margin_px: {margin_px!r} is not allowed; expected a finite number >= 0")
    W, H = int(camera.width_px), int(camera.height_px)
    corners = np.array([[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    proj = camera.project_world(world_from_body.apply(corners), cam_from_world)
    if not np.all(proj.in_front):
        return Region(0, 0, W, H, W, H, True, "part of the intruder's box is behind the camera: whole frame")
    u, v = proj.uv[:, 0], proj.uv[:, 1]
    # pixel centres are integers (SPEC §2): pixel j spans [j - 0.5, j + 0.5)
    x0, x1 = np.floor(u.min() - margin_px + 0.5), np.floor(u.max() + margin_px + 0.5) + 1
    y0, y1 = np.floor(v.min() - margin_px + 0.5), np.floor(v.max() + margin_px + 0.5) + 1
    if x1 <= 0 or y1 <= 0 or x0 >= W or y0 >= H:
        return Region(0, 0, 0, 0, W, H, False, "the intruder's box projects outside the image")
    x0, x1 = _grow(x0, x1, min_size_px, W)
    y0, y1 = _grow(y0, y1, min_size_px, H)
    return Region(x0, y0, x1, y1, W, H)


def _grow(a: float, b: float, n: int, size: int) -> tuple[int, int]:
    a, b = max(0, int(a)), min(size, int(b))
    if b - a < n:
        c = (a + b) // 2
        a = max(0, min(size - n, c - n // 2))
        b = min(size, a + n)
    return a, b


def body_box_m(obj) -> np.ndarray:
    """(2, 3) min/max corners of a Blender object's local bounding box (the intruder's mesh is in the body
    frame, so this is its body-frame box; geometry, not a pose, is read from Blender)."""
    v = np.array([tuple(p) for p in obj.bound_box], np.float64)
    return np.stack([v.min(0), v.max(0)])


@dataclass(frozen=True)
class PassSettings:
    """Cycles sampling of one pass.

    samples, adaptive_threshold (0 = off), denoise (none|fast|fast_prefilter|accurate); ``bounces``: light-path limit for
    this pass (max, diffuse, glossy and transmission bounces all set to it; None = the scene's);
    ``pattern``: Cycles sampling pattern (TABULATED_SOBOL | BLUE_NOISE; None = the scene's).
    """

    samples: int
    adaptive_threshold: float
    denoise: str
    bounces: int | None = None
    pattern: str | None = None

    def __post_init__(self):
        validate_sampling(self.samples, self.adaptive_threshold, self.denoise)
        if self.bounces is not None and not (isinstance(self.bounces, int) and 0 <= self.bounces <= 64):
            raise ValueError(f"bounces: {self.bounces!r} is not allowed; expected None or an integer 0..64")
        if self.pattern not in (None, "TABULATED_SOBOL", "BLUE_NOISE"):
            raise ValueError(f"pattern: {self.pattern!r} is not allowed; expected None|TABULATED_SOBOL|BLUE_NOISE")


_LIGHT_PATHS = ("max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces", "sampling_pattern")


def set_border(scene, region: Region | None) -> None:
    """Restrict Cycles to ``region`` (None or a full region: the whole frame); the image stays full size."""
    r = scene.render
    if region is None or region.full:
        r.use_border = False
        return
    W, H = region.width_px, region.height_px
    # Blender's border is in [0, 1], y up, and becomes pixels by truncating min * size, max * size; a
    # quarter pixel inside each boundary lands on the intended pixel under truncation or rounding.
    r.use_border = True
    r.use_crop_to_border = False
    r.border_min_x = (region.x0 + 0.25) / W
    r.border_max_x = (region.x1 + 0.25) / W
    r.border_min_y = (H - region.y1 + 0.25) / H
    r.border_max_y = (H - region.y0 + 0.25) / H


def _apply(scene, p: PassSettings, base: dict) -> None:
    from .settings import apply_pass_sampling

    c = scene.cycles
    apply_pass_sampling(c, p.samples, p.adaptive_threshold, p.denoise)
    for k, v in base.items():
        setattr(c, k, v)
    if p.bounces is not None:
        c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = p.bounces
    if p.pattern is not None:
        c.sampling_pattern = p.pattern


def render_two_pass(bs, region: Region, background: PassSettings, intruder: PassSettings):
    """Render the current pose of ``bs`` as a two-pass frame.

    Parameters
    ----------
    bs : render.scene.BlenderScene
        Posed (``set_pose``) for the frame.
    region : Region
        From :func:`intruder_region`. Not ``ok``: one pass at ``background`` (no intruder in view). Full:
        one pass at ``intruder``.
    background, intruder : PassSettings

    Returns
    -------
    rgb16, index, mist
        As :meth:`render.scene.BlenderScene.render`; inside ``region`` every pass comes from the
        intruder pass, outside from the background pass.
    """
    scene = bs.scene
    base = {k: getattr(scene.cycles, k) for k in _LIGHT_PATHS}
    try:
        if not region.ok:
            _apply(scene, background, base)
            set_border(scene, None)
            return bs.render()
        if region.full:
            _apply(scene, intruder, base)
            set_border(scene, None)
            return bs.render()
        _apply(scene, background, base)
        set_border(scene, None)
        rgb, index, mist = bs.render()
        _apply(scene, intruder, base)
        set_border(scene, region)
        rgb2, index2, mist2 = bs.render()
    finally:
        set_border(scene, None)
        for k, v in base.items():
            setattr(scene.cycles, k, v)
    sl = region.slices
    rgb[sl] = rgb2[sl]
    index[sl] = index2[sl]
    mist[sl] = mist2[sl]
    return rgb, index, mist
