"""Close-minus-open morphology + track-before-detect with a bank of HMM filters (Lai, Mejias, Ford).

Lai, Mejias & Ford, "Airborne vision-based collision-detection system", J. Field Robotics 28(2), 2011;
Lai et al., DICTA 2011. The pipeline:

1. **CMO** (OpenCV morphology): the closing residue (dark targets) plus the opening residue (bright
   targets), each with a pair of line structuring elements (horizontal and vertical, length ``se_px``):
   ``BH = min(close_h, close_v) - I`` and ``TH = I - max(open_h, open_v)``; a target smaller than the
   element in both directions survives, lines and edges longer than it do not. Several lengths (the
   maximum over them) cover spans from 2 px to ``max(se_px)``. The result is divided by its robust noise
   level plus the local mean response (a CFAR-like clutter normalisation [reconstructed]: terrain
   texture passes the CMO as a carpet of small blobs, which this flattens while keeping a lone blob).
2. **HMM filter bank** (hand-written: no library has it). Each filter is a hidden Markov model whose
   state is the target's pixel, or a *null* state "no target" [reconstructed: the null state follows
   the later QUT work; the 2011 paper thresholds the normalised posterior]. Transitions: the target moves
   at most ``speed_px`` pixels per frame, each of the four filters into one quadrant of directions (plus
   staying), as in Lai et al.'s bank; birth and death probabilities connect the null state. The
   measurement enters as a likelihood ratio ``exp(gain (min(z, z_max) - z0))`` (target vs noise)
   [reconstructed]. Forward recursion (sum-product, ``viterbi=False``) or max-product (Viterbi).
3. **Ego-motion compensation**: before the prediction each posterior is warped by the infinite
   homography ``K R K^-1`` of the camera rotation between the frames (ground-truth attitude, or
   estimated with the thesis-2 solvers: :mod:`.egomotion`), so that the terrain and a constant-bearing
   intruder stay on their pixels while the own aircraft turns; without compensation a turning camera
   smears the evidence across pixels [reconstructed: Lai et al. assumed a sky background and a slowly
   moving camera].

Score of a candidate: the posterior probability mass in a small window around a posterior peak (the
probability that the target is there), maximum over the bank. Declared from ``declare_score`` up.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .base import Candidate, Detector, FrameContext, residual_sizes, rotation_homography
from .hmm_bank import clutter_log_lr, hmm_step, kernel_taps, median_mad_u8
from .kernels import sparse_local_maxima

__all__ = ["CmoHmmDetector", "CmoHmmOptions", "cmo_filter", "cmo_filter_reference", "transition_kernels"]


@dataclass(frozen=True, kw_only=True)
class CmoHmmOptions:
    """Options of :class:`CmoHmmDetector`.

    Parameters
    ----------
    se_px : tuple of int
        Line structuring-element lengths of the CMO (px, odd).
    speed_px : int
        Largest target motion per frame the filters allow (px), after ego-motion compensation.
    stay : float
        Transition weight of staying on the pixel (the rest is spread uniformly over the quadrant).
    gain, z0, z_max : float
        Likelihood ratio ``exp(gain (min(z, z_max) - z0))`` of a CMO value ``z`` (noise sigmas).
    clutter_px, clutter_k : int, float
        ``z = CMO / (sigma + clutter_k * excess)``, ``excess`` = the mean CMO over ``clutter_px`` above
        the frame's median (0 = no clutter normalisation:
        ``z = CMO / sigma``, Lai et al.'s sky-only form).
    p_birth, p_death : float
        Per-frame probabilities null -> target and target -> null.
    viterbi : bool
        Max-product (Viterbi) instead of the forward (sum-product) recursion.
    compensate : bool
        Warp the posteriors by the camera rotation between frames (needs K and the attitude).
    window_px : int
        Half side of the window whose posterior mass is a candidate's score.
    tile_px : int
        Side of the square tiles, each an independent single-target HMM with its own null state (0 = one
        HMM over the whole frame, as Lai et al.).
    declare_score : float
        Operating point (posterior probability, 0-1).
    candidate_score : float
        Candidates reported from this mass up.
    max_candidates : int
    """

    se_px: tuple = (5, 11)
    speed_px: int = 2
    stay: float = 0.4
    gain: float = 0.6
    z0: float = 5.0
    z_max: float = 25.0
    clutter_px: int = 31
    clutter_k: float = 1.0
    p_birth: float = 0.05
    p_death: float = 0.05
    viterbi: bool = False
    compensate: bool = True
    window_px: int = 3
    tile_px: int = 64
    declare_score: float = 0.5
    candidate_score: float = 0.02
    max_candidates: int = 40

    def __post_init__(self):
        if not self.se_px or any(int(s) < 3 or int(s) % 2 == 0 for s in self.se_px):
            raise ValueError(f"se_px: {self.se_px!r} is not allowed; expected odd lengths >= 3")
        if not isinstance(self.tile_px, (int, np.integer)) or not (self.tile_px == 0 or self.tile_px >= 16):
            raise ValueError(f"tile_px: {self.tile_px!r} is not allowed; expected 0 or an integer >= 16")
        if not isinstance(self.speed_px, (int, np.integer)) or not 1 <= self.speed_px <= 10:
            raise ValueError(f"speed_px: {self.speed_px!r} is not allowed; expected an integer in [1, 10]")
        for name in ("stay", "p_birth", "p_death", "declare_score", "candidate_score"):
            v = getattr(self, name)
            if not 0 <= v <= 1:
                raise ValueError(f"{name}: {v!r} is not allowed; expected in [0, 1]")
        if self.gain <= 0 or self.z_max <= self.z0:
            raise ValueError(f"gain, z0, z_max: {self.gain!r}, {self.z0!r}, {self.z_max!r}; expected gain > 0 "
                             "and z_max > z0")
        if self.candidate_score > self.declare_score:
            raise ValueError("candidate_score: must not exceed declare_score")


def cmo_filter(gray_u8: np.ndarray, se_px=(5, 11)) -> np.ndarray:
    """Close-minus-open with line-pair structuring elements, maximum over lengths.

    The maximum over the lengths is the response of the longest one, computed alone: a segment of
    length L' > L is a union of translates of the length-L segment, so the opening by it is no larger
    and the closing no smaller (``open_L' <= open_L``, ``close_L' >= close_L``, also with OpenCV's
    border, which ignores what is outside the frame), and the saturating ``BH + TH`` is monotone in
    both. :func:`cmo_filter_reference` computes every length (the tests check that both agree).

    Parameters
    ----------
    gray_u8 : (H, W) uint8 ndarray
    se_px : sequence of odd int

    Returns
    -------
    (H, W) float32 ndarray, >= 0 (grey levels).
    """
    return _cmo_one(gray_u8, max(int(L) for L in se_px)).astype(np.float32)


def _cmo_one(gray_u8: np.ndarray, L: int) -> np.ndarray:
    """(H, W) uint8 ``BH + TH`` (saturating) of one line length: ``min(close_h, close_v) - I + I - max(open_h, open_v)``."""
    kh = cv2.getStructuringElement(cv2.MORPH_RECT, (L, 1))
    kv = cv2.getStructuringElement(cv2.MORPH_RECT, (1, L))
    close = cv2.min(cv2.morphologyEx(gray_u8, cv2.MORPH_CLOSE, kh), cv2.morphologyEx(gray_u8, cv2.MORPH_CLOSE, kv))
    open_ = cv2.max(cv2.morphologyEx(gray_u8, cv2.MORPH_OPEN, kh), cv2.morphologyEx(gray_u8, cv2.MORPH_OPEN, kv))
    return cv2.add(cv2.subtract(close, gray_u8), cv2.subtract(gray_u8, open_))  # BH + TH, saturating


def cmo_filter_reference(gray_u8: np.ndarray, se_px=(5, 11)) -> np.ndarray:
    """:func:`cmo_filter` computed the long way: every length, then the maximum (float32)."""
    out = None
    for L in se_px:
        r = _cmo_one(gray_u8, int(L))
        out = r if out is None else cv2.max(out, r)
    return out.astype(np.float32)


def transition_kernels(speed_px: int, stay: float) -> list[np.ndarray]:
    """The bank's four transition kernels (for ``cv2.filter2D``, i.e. already flipped).

    Filter q lets the target move into quadrant q of the disc of radius ``speed_px`` (axes included) or
    stay. Kernel entry at offset (dv, du) is the probability of a move by (-dv, -du) (correlation).

    Returns
    -------
    list of 4 (2r+1, 2r+1) float32 ndarrays, each summing to 1.
    """
    r = int(speed_px)
    dv, du = np.mgrid[-r:r + 1, -r:r + 1]
    disc = dv ** 2 + du ** 2 <= r * r + 0.5
    out = []
    for sv, su in ((-1, 1), (-1, -1), (1, -1), (1, 1)):  # up-right, up-left, down-left, down-right
        move = disc & (np.sign(dv) * sv >= 0) & (np.sign(du) * su >= 0) & ~((dv == 0) & (du == 0))
        k = np.zeros(dv.shape, np.float64)
        k[move] = (1.0 - stay) / move.sum()
        k[r, r] = stay
        out.append(np.ascontiguousarray(k[::-1, ::-1]).astype(np.float32))  # correlation kernel
    return out


class CmoHmmDetector(Detector):
    """CMO + bank of four HMM track-before-detect filters with ego-motion compensation.

    The bank's state is one (4, H, W) float32 stack of posteriors (plus the (4, th, tw) null states);
    a frame's step is :func:`.hmm_bank.hmm_step` (compiled), the ego-motion warp one 4-channel
    ``cv2.warpPerspective`` of the whole stack (the same coordinates and weights as four single-plane
    warps, a quarter of the coordinate work); the frame buffers are reused between frames.
    """

    name = "cmo_hmm"

    def __init__(self, options: CmoHmmOptions | None = None):
        self.options = options or CmoHmmOptions()
        if not isinstance(self.options, CmoHmmOptions):
            raise TypeError(f"options: expected CmoHmmOptions, got {type(self.options).__name__}")
        self._kernels = transition_kernels(self.options.speed_px, self.options.stay)
        self._taps = kernel_taps(self._kernels)
        self.reset()

    def reset(self):
        self._post = None          # (4, H, W) float32 target posteriors
        self._null = None          # (4, th, tw) float32 posteriors of "no target", per tile
        self._R = None
        self._spare = None         # (4, H, W) float32 buffer the next step writes into
        self._best = None          # (H, W) float32 maximum over the bank

    def _tile(self, H, W) -> int:
        return int(self.options.tile_px) if self.options.tile_px > 0 else max(H, W)

    def _measurement(self, gray, ctx: FrameContext | None = None):
        """Likelihood ratio ``exp(gain (min(z, z_max) - z0))`` of a frame, (H, W) float32."""
        o = self.options
        g8 = getattr(self, "_gray_u8", None)
        if g8 is None or g8.shape != gray.shape:
            g8 = np.clip(gray, 0, 255).astype(np.uint8)
        c8 = _cmo_one(g8, max(int(L) for L in o.se_px))
        # median and MAD of the 1/49 sample, exactly as np.median gives them, from its histogram
        med, mad = median_mad_u8(c8[::7, ::7])
        sigma = 1.4826 * mad + 0.5
        if o.clutter_px > 0:
            # clutter-normalised (CFAR-like) [reconstructed]: terrain texture passes the CMO as a carpet of
            # small blobs; dividing by the local mean response keeps a lone blob and flattens the carpet.
            # Box sums of the uint8 CMO in integers: the same float32 means as blurring the float copy
            n = int(o.clutter_px)
            local_sum = cv2.boxFilter(c8, cv2.CV_32S, (n, n), normalize=False)
            lr = clutter_log_lr(c8, local_sum, n * n, med, sigma, o.clutter_k, o.z_max, o.z0, o.gain)
        else:
            z = np.minimum(c8.astype(np.float32) / np.float32(sigma), np.float32(o.z_max))
            lr = np.float32(o.gain) * (z - np.float32(o.z0))
        return np.exp(lr, out=lr)

    def _detect(self, gray, ctx: FrameContext):
        o = self.options
        H, W = gray.shape
        lr = self._measurement(gray, ctx)
        T = self._tile(H, W)
        th, tw = -(-H // T), -(-W // T)
        Q = len(self._kernels)
        if self._post is None or self._post.shape[1:] != gray.shape:
            self._post = np.zeros((Q, H, W), np.float32)
            self._null = np.ones((Q, th, tw), np.float32)
            self._spare = np.empty_like(self._post)
            self._best = np.empty((H, W), np.float32)
            self._R = None
        Hm = None
        if o.compensate and ctx.K is not None and ctx.R_cam_from_world is not None and self._R is not None:
            Hm = rotation_homography(ctx.K, np.asarray(ctx.R_cam_from_world, float) @ self._R.T)
            corners = np.array([[0, 0, 1], [W - 1, 0, 1], [0, H - 1, 1], [W - 1, H - 1, 1]], float).T
            moved = Hm @ corners
            if np.max(np.abs(moved[:2] / moved[2] - corners[:2])) < 0.25:
                Hm = None  # below a quarter pixel everywhere: the warp would only blur
        post = self._post
        if Hm is not None:
            # one 4-channel warp of the stack (channels share the coordinates), back into the spare planes
            warped = cv2.warpPerspective(cv2.merge(list(post)), Hm, (W, H), flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            for q in range(Q):
                cv2.extractChannel(warped, q, dst=self._spare[q])
            post, self._spare = self._spare, post
        # per tile: an independent single-target HMM with its own null state [reconstructed]; one
        # normalisation over the whole frame (Lai et al.) lets the strongest persistent clutter
        # anywhere (terrain) take all the posterior and starve a faint target in the sky
        out, self._null, best = hmm_step(post, lr, self._null, self._taps, p_birth=o.p_birth, p_death=o.p_death,
                                         tile_px=T, viterbi=o.viterbi, out=self._spare, best=self._best)
        self._post, self._spare = out, post
        self._R = None if ctx.R_cam_from_world is None else np.asarray(ctx.R_cam_from_world, float)
        # posterior mass near each pixel, best filter per pixel (capped: the filters' maxima may add up)
        win = 2 * o.window_px + 1
        mass = cv2.boxFilter(best, -1, (win, win), normalize=False, borderType=cv2.BORDER_CONSTANT)
        np.minimum(mass, np.float32(1.0), out=mass)
        # positions: peaks of the (lightly smoothed) posterior, where the mass around them is enough
        peak_map = cv2.blur(best, (3, 3))
        vs, us = sparse_local_maxima(peak_map, mass >= np.float32(o.candidate_score), 0.0,
                                     radius_px=max(3, o.window_px + 1), max_count=o.max_candidates)
        sizes = residual_sizes(gray, vs, us)
        cands = [Candidate(float(u), float(v), float(sz), float(mass[v, u]), detected=bool(mass[v, u] >= o.declare_score))
                 for v, u, sz in zip(vs, us, sizes)]
        return "ok", cands
