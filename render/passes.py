"""Reading the render passes back: EXR files through bpy, Cryptomatte ids, the intruder mask.

Data passes (object index) are not anti-aliased: a pixel belongs to the object its centre sees. A
0.2 m wing is 0.4 px thick at 1 km and falls between pixel centres, so the intruder's silhouette adds
the pixels it covers by at least :data:`INTRUDER_MIN_COVERAGE` of their filtered footprint, from the
Cryptomatte pass (object ids are MurmurHash3 of the object name, stored as float32).
"""

from __future__ import annotations

import os
import struct

import bpy
import numpy as np

__all__ = ["INTRUDER_MIN_COVERAGE", "INTRUDER_PASS_INDEX", "cryptomatte_id", "merge_intruder_coverage",
           "murmur3_32", "read_exr", "read_exr_channel"]

INTRUDER_PASS_INDEX = 1
INTRUDER_MIN_COVERAGE = 0.05


def read_exr(path):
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


def read_exr_channel(path):
    """First channel of a single-layer EXR, (H, W) float32, row 0 at the top (read through bpy)."""
    return read_exr(path)[..., 0].copy()


def murmur3_32(data: bytes, seed: int = 0) -> int:
    """MurmurHash3, x86 32-bit (Cryptomatte's object-name hash)."""
    c1, c2 = 0xCC9E2D51, 0x1B873593
    m32 = 0xFFFFFFFF

    def mix(k):
        k = (k * c1) & m32
        k = ((k << 15) | (k >> 17)) & m32
        return (k * c2) & m32

    h = seed & m32
    n = len(data) // 4
    for i in range(n):
        h ^= mix(int.from_bytes(data[4 * i:4 * i + 4], "little"))
        h = ((h << 13) | (h >> 19)) & m32
        h = (h * 5 + 0xE6546B64) & m32
    tail = data[4 * n:]
    if tail:
        h ^= mix(int.from_bytes(tail, "little"))
    h ^= len(data)
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & m32
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & m32
    h ^= h >> 16
    return h


def cryptomatte_id(name: str) -> float:
    """Cryptomatte id of an object name: MurmurHash3 (x86, 32 bit, seed 0) as a float32 value."""
    h = murmur3_32(name.encode())
    e = (h >> 23) & 255
    if e == 0 or e == 255:
        h ^= 1 << 23
    return struct.unpack("<f", struct.pack("<I", h))[0]


def merge_intruder_coverage(index: np.ndarray, crypto: np.ndarray, object_name: str) -> np.ndarray:
    """Object-index pass plus the pixels the named object covers by >= INTRUDER_MIN_COVERAGE.

    Parameters
    ----------
    index : (H, W) float32 ndarray
        Object-index pass.
    crypto : (H, W, 4) float32 ndarray
        CryptoObject00 (two id/coverage pairs, depth 2).
    object_name : str
        The intruder object's name.

    Returns
    -------
    (H, W) float32 ndarray
    """
    hid = np.float32(cryptomatte_id(object_name))
    cov = np.where(crypto[..., 0] == hid, crypto[..., 1], 0.0) + np.where(crypto[..., 2] == hid, crypto[..., 3], 0.0)
    return np.where((cov >= INTRUDER_MIN_COVERAGE) & (np.rint(index) == 0), INTRUDER_PASS_INDEX, index)
