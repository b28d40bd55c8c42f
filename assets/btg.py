"""Reader of SimGear binary terrain tiles (``.btg`` / ``.btg.gz``), pure numpy.

The layout follows SimGear's ``simgear/io/sg_binobj.cxx`` (``SGBinObject::read_bin``), little-endian:

- header ``uint32``: the top two bytes are ``'S'``, ``'G'`` and the low 16 bits the version; then a
  ``uint32`` creation time; then the number of top-level objects (``uint16`` for versions 7-9,
  ``uint32`` from version 10 on);
- each object: ``uint8`` type, then the property and element counts (``uint16`` each before version 10,
  ``uint32`` from 10); each property is ``uint8`` type + ``uint32`` byte count + bytes; each element is
  a ``uint32`` byte count + bytes;
- object types: 0 bounding sphere (``float64[3]`` centre, ECEF metres + ``float32`` radius), 1 vertices
  (``float32[3]`` offsets from that centre), 2 normals (``uint8[3]``, ``n = b / 127.5 - 1``), 3 texture
  coordinates (``float32[2]``, kilometres), 4 colours, 5/6 vertex attributes, 9 points, 10 triangle
  faces, 11 strips, 12 fans;
- a primitive object's properties: 0 material name, 1 index mask (``uint8``; default vertices |
  texcoords0, ``SG_IDX_VERTICES=1, NORMALS=2, COLORS=4, TEXCOORDS_0..3=8,16,32,64``), 2 vertex-attribute
  mask (``uint32``); each element holds interleaved indices (``uint16`` before version 10, ``uint32``
  from 10), one tuple per corner in mask-bit order, then the vertex-attribute indices.

Triangles that repeat a vertex index are dropped, as SimGear does (37-39 % of the triangles of the
Hawaii tiles).
"""

from __future__ import annotations

import gzip
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["BtgGroup", "BtgTile", "read_btg", "write_btg"]

_MAGIC = (ord("S"), ord("G"))
_IDX_VERTICES, _IDX_NORMALS, _IDX_COLORS, _IDX_TC0 = 0x01, 0x02, 0x04, 0x08
_OBJ_SPHERE, _OBJ_VERTS, _OBJ_NORMALS, _OBJ_TEXCOORDS, _OBJ_COLORS = 0, 1, 2, 3, 4
_OBJ_POINTS, _OBJ_TRIS, _OBJ_STRIPS, _OBJ_FANS = 9, 10, 11, 12
_PROP_MATERIAL, _PROP_INDEX_TYPES, _PROP_VERT_ATTRIBS = 0, 1, 2


@dataclass
class BtgGroup:
    """Triangles of one material.

    Attributes
    ----------
    material : str
        FlightGear material (landclass) name, e.g. ``"EvergreenForest"``, ``"pa_taxiway"``.
    vertex_idx : (M, 3) ndarray of int64
        Indices into :attr:`BtgTile.vertices`.
    texcoord_idx : (M, 3) ndarray of int64 or None
        Indices into :attr:`BtgTile.texcoords` (None when the group's index mask has no texcoords).
    normal_idx : (M, 3) ndarray of int64 or None
        Indices into :attr:`BtgTile.normals` (None when the mask has no normals: then the normals are
        indexed like the vertices, as SimGear does).
    """

    material: str
    vertex_idx: np.ndarray
    texcoord_idx: np.ndarray | None
    normal_idx: np.ndarray | None = None


@dataclass
class BtgTile:
    """A parsed BTG tile.

    Attributes
    ----------
    path : Path
    version : int
        7 (16-bit counts and indices) or 10 (32-bit).
    center_ecef_m : (3,) ndarray of float64
        Bounding-sphere centre, WGS-84 ECEF metres; vertices are offsets from it.
    radius_m : float
    vertices : (V, 3) ndarray of float32
        Offsets from :attr:`center_ecef_m`, metres (ECEF axes).
    normals : (N, 3) ndarray of float32
        Unit normals (ECEF axes).
    texcoords : (T, 2) ndarray of float32
        Texture coordinates in kilometres (UV = tc * 1000 / texture size in metres).
    groups : list of BtgGroup
        Triangle groups, one per material (groups of the same material are merged).
    n_dropped_degenerate : int
        Triangles dropped because a vertex index repeats.
    """

    path: Path
    version: int
    center_ecef_m: np.ndarray
    radius_m: float
    vertices: np.ndarray
    normals: np.ndarray
    texcoords: np.ndarray
    groups: list[BtgGroup] = field(default_factory=list)
    n_dropped_degenerate: int = 0

    def vertices_ecef_m(self) -> np.ndarray:
        """(V, 3) ndarray of float64: absolute ECEF positions, metres."""
        return self.center_ecef_m[None, :] + self.vertices.astype(np.float64)

    @property
    def materials(self) -> list[str]:
        """Material names of the groups, in file order."""
        return [g.material for g in self.groups]

    @property
    def n_triangles(self) -> int:
        return int(sum(len(g.vertex_idx) for g in self.groups))


class _Cursor:
    """Bounds-checked little-endian reader over the decompressed bytes."""

    def __init__(self, data: bytes, path: Path):
        self.data = data
        self.pos = 0
        self.path = path

    def fail(self, what: str, at: int | None = None) -> ValueError:
        at = self.pos if at is None else at
        return ValueError(f"{self.path}: offset {at} (uncompressed): expected {what}; "
                          f"file has {len(self.data)} bytes")

    def take(self, n: int, what: str) -> memoryview:
        if n < 0 or self.pos + n > len(self.data):
            raise self.fail(f"{what} ({n} bytes), found {max(len(self.data) - self.pos, 0)} (truncated)")
        view = memoryview(self.data)[self.pos:self.pos + n]
        self.pos += n
        return view

    def uint(self, size: int, what: str) -> int:
        return int.from_bytes(self.take(size, what), "little")


def _read_properties(cur: _Cursor, n: int, wide: bool) -> dict[int, bytes]:
    props = {}
    for _ in range(n):
        ptype = cur.uint(1, "a property type byte")
        nbytes = cur.uint(4, "a property byte count (uint32)")
        props[ptype] = bytes(cur.take(nbytes, f"property {ptype} data"))
    return props


def _read_elements(cur: _Cursor, n: int, what: str) -> list[memoryview]:
    """Elements as views; fast path when all elements have the same byte count."""
    if n == 0:
        return []
    start = cur.pos
    nb0 = cur.uint(4, f"{what} element byte count (uint32)")
    cur.pos = start
    stride = 4 + nb0
    if start + stride * n <= len(cur.data):
        block = np.frombuffer(cur.data, dtype=np.uint8, count=stride * n, offset=start).reshape(n, stride)
        counts = block[:, :4].copy().view("<u4").ravel()
        if np.all(counts == nb0):
            cur.pos = start + stride * n
            return [block[:, 4:]]  # one (n, nb0) uint8 array, flagged by its ndim
    out = []
    for _ in range(n):
        nbytes = cur.uint(4, f"{what} element byte count (uint32)")
        out.append(cur.take(nbytes, f"{what} element data"))
    return out


def _concat_elements(elems: list, itemsize: int, cur: _Cursor, what: str) -> np.ndarray:
    """Raw bytes of all elements, as one uint8 array (length checked against ``itemsize``)."""
    if not elems:
        return np.zeros(0, np.uint8)
    if len(elems) == 1 and isinstance(elems[0], np.ndarray):
        raw = elems[0].reshape(-1)
    else:
        raw = np.frombuffer(b"".join(bytes(e) for e in elems), np.uint8)
    if raw.size % itemsize:
        raise cur.fail(f"{what} data in multiples of {itemsize} bytes, got {raw.size}")
    return raw


def _primitive_triangles(kind: int, corners: np.ndarray) -> np.ndarray:
    """(K, n_idx) corner tuples of ONE element -> (T, 3) corner positions into ``corners``."""
    k = len(corners)
    if kind == _OBJ_TRIS:
        return np.arange(k - k % 3).reshape(-1, 3)
    if k < 3:
        return np.zeros((0, 3), np.int64)
    i = np.arange(k - 2)
    if kind == _OBJ_FANS:
        return np.stack([np.zeros_like(i), i + 1, i + 2], axis=1)
    # strips: flip every other triangle to keep the winding
    even = (i % 2) == 0
    return np.stack([i, np.where(even, i + 1, i + 2), np.where(even, i + 2, i + 1)], axis=1)


def read_btg(path: str | Path) -> BtgTile:
    """Read a SimGear BTG tile (``.btg.gz`` gzip-compressed, or plain ``.btg``).

    Parameters
    ----------
    path : str or Path
        The tile file.

    Returns
    -------
    BtgTile
        Vertices (float32 offsets from the float64 ECEF centre), normals, texture coordinates (km) and
        one :class:`BtgGroup` per material with (M, 3) triangle index arrays; degenerate triangles
        (a repeated vertex index) are dropped. Points are ignored.

    Raises
    ------
    ValueError
        On a bad magic number, an unsupported version, a corrupt or truncated gzip stream, or data that
        ends early / indexes out of range: the message names the file, the (uncompressed) byte offset
        and what was expected there.
    """
    path = Path(path)
    raw = path.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(raw)
        except (EOFError, OSError, zlib.error) as exc:
            raise ValueError(f"{path}: corrupt or truncated gzip stream ({exc}); "
                             f"expected a complete .btg.gz of {len(raw)} compressed bytes") from None
    else:
        data = raw
    cur = _Cursor(data, path)
    header = cur.uint(4, "the BTG header (uint32: version, 'G', 'S')")
    if ((header >> 24) & 0xFF, (header >> 16) & 0xFF) != _MAGIC:
        raise cur.fail("the BTG magic 'SG' in the header's top bytes", at=0)
    version = header & 0xFFFF
    if version < 7:
        raise cur.fail(f"BTG version >= 7 (this reader handles 7..10+), found version {version}", at=0)
    wide = version >= 10
    cnt = 4 if wide else 2
    itype = "<u4" if wide else "<u2"
    cur.uint(4, "the creation time (uint32)")
    nobjects = cur.uint(cnt, "the object count")

    center = np.zeros(3)
    radius = 0.0
    verts, norms, tcs = [], [], []
    groups: dict[str, list] = {}
    n_degenerate = 0
    for iobj in range(nobjects):
        obj_at = cur.pos
        otype = cur.uint(1, f"object {iobj} type byte")
        nprops = cur.uint(cnt, f"object {iobj} property count")
        nelems = cur.uint(cnt, f"object {iobj} element count")
        props = _read_properties(cur, nprops, wide)
        elems = _read_elements(cur, nelems, f"object {iobj} (type {otype})")
        if otype == _OBJ_SPHERE:
            for e in elems:
                b = bytes(e.reshape(-1)[:28]) if isinstance(e, np.ndarray) else bytes(e)
                if len(b) < 28:
                    raise cur.fail("a 28-byte bounding sphere (3 float64 + float32)", at=obj_at)
                center = np.frombuffer(b, "<f8", 3, 0).copy()
                radius = float(np.frombuffer(b, "<f4", 1, 24)[0])
                break
        elif otype == _OBJ_VERTS:
            verts.append(_concat_elements(elems, 12, cur, "vertex").view("<f4").reshape(-1, 3))
        elif otype == _OBJ_NORMALS:
            b = _concat_elements(elems, 3, cur, "normal").reshape(-1, 3)
            n = b.astype(np.float32) / np.float32(127.5) - np.float32(1.0)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), np.float32(1e-12))
            norms.append(n)
        elif otype == _OBJ_TEXCOORDS:
            tcs.append(_concat_elements(elems, 8, cur, "texcoord").view("<f4").reshape(-1, 2))
        elif otype in (_OBJ_TRIS, _OBJ_STRIPS, _OBJ_FANS):
            material = props.get(_PROP_MATERIAL, b"").split(b"\0")[0][:255].decode("latin-1")
            mask_b = props.get(_PROP_INDEX_TYPES)
            mask = mask_b[0] if mask_b and len(mask_b) == 1 else (_IDX_VERTICES | _IDX_TC0)
            va_b = props.get(_PROP_VERT_ATTRIBS)
            va_mask = int.from_bytes(va_b, "little") if va_b and len(va_b) == 4 else 0
            n_idx = mask.bit_count() + va_mask.bit_count()
            if mask.bit_count() == 0:
                raise cur.fail("an index mask with at least one bit set", at=obj_at)
            isz = 4 if wide else 2
            tri_list = []
            for e in elems:
                if isinstance(e, np.ndarray):  # (n, nbytes) equal-size elements: vectorised
                    if e.shape[1] % (isz * n_idx):
                        raise cur.fail(f"element bytes in multiples of {isz * n_idx}", at=obj_at)
                    idx = np.ascontiguousarray(e).view(itype).reshape(e.shape[0], -1, n_idx)
                    k = idx.shape[1]
                    loc = _primitive_triangles(otype, np.zeros(k))
                    tri_list.append(idx[:, loc, :].reshape(-1, 3, n_idx))
                else:
                    if len(e) % (isz * n_idx):
                        raise cur.fail(f"element bytes in multiples of {isz * n_idx}", at=obj_at)
                    idx = np.frombuffer(e, itype).reshape(-1, n_idx)
                    loc = _primitive_triangles(otype, idx)
                    tri_list.append(idx[loc])
            if not tri_list:
                continue
            tri = np.concatenate(tri_list).astype(np.int64)  # (T, 3, n_idx)
            cols, bit_col = {}, 0
            for bit in (_IDX_VERTICES, _IDX_NORMALS, _IDX_COLORS, _IDX_TC0):
                if mask & bit:
                    cols[bit] = bit_col
                    bit_col += 1
            if _IDX_VERTICES not in cols:
                continue  # no positions: nothing to draw
            v = tri[:, :, cols[_IDX_VERTICES]]
            good = (v[:, 0] != v[:, 1]) & (v[:, 1] != v[:, 2]) & (v[:, 2] != v[:, 0])
            n_degenerate += int((~good).sum())
            entry = groups.setdefault(material, [[], [], []])
            entry[0].append(v[good])
            entry[1].append(tri[good][:, :, cols[_IDX_TC0]] if _IDX_TC0 in cols else None)
            entry[2].append(tri[good][:, :, cols[_IDX_NORMALS]] if _IDX_NORMALS in cols else None)
        # other types (colours, vertex attributes, points, unknown) are skipped like SimGear does

    vertices = np.concatenate(verts) if verts else np.zeros((0, 3), np.float32)
    normals = np.concatenate(norms) if norms else np.zeros((0, 3), np.float32)
    texcoords = np.concatenate(tcs) if tcs else np.zeros((0, 2), np.float32)
    out = []
    for material, (vs, ts, ns) in groups.items():
        vi = np.concatenate(vs)
        ti = None if any(t is None for t in ts) else np.concatenate(ts)
        ni = None if any(n is None for n in ns) else np.concatenate(ns)
        for name, arr, limit in (("vertex", vi, len(vertices)), ("texcoord", ti, len(texcoords)),
                                 ("normal", ni, len(normals))):
            if arr is not None and arr.size and int(arr.max()) >= limit:
                raise ValueError(f"{path}: material {material!r}: {name} index {int(arr.max())} out of range; "
                                 f"expected < {limit} (the tile's {name} count)")
        out.append(BtgGroup(material, vi, ti, ni))
    if cur.pos != len(data):
        raise cur.fail(f"end of file after {nobjects} objects, found {len(data) - cur.pos} trailing bytes")
    return BtgTile(path=path, version=version, center_ecef_m=center, radius_m=radius, vertices=vertices,
                   normals=normals, texcoords=texcoords, groups=out, n_dropped_degenerate=n_degenerate)


def write_btg(path: str | Path, *, version: int, center_ecef_m, vertices, texcoords, groups,
              normals=None, radius_m: float = 1000.0, one_triangle_per_element: bool = True) -> Path:
    """Write a minimal BTG (triangle faces only) - for tests and hand-made fixtures.

    Parameters
    ----------
    path : str or Path
        Output; gzip-compressed when the name ends in ``.gz``.
    version : int
        7 (uint16 counts/indices) or 10 (uint32).
    center_ecef_m : (3,) array_like
    vertices : (V, 3) array_like
        Offsets from the centre, metres.
    texcoords : (T, 2) array_like
        Kilometres.
    groups : list of (material, (M, 3) vertex indices, (M, 3) texcoord indices)
    normals : (N, 3) array_like, optional
        Unit normals (written when given; not indexed by the triangles).
    radius_m : float
    one_triangle_per_element : bool
        True: each triangle is its own element (as in the packaged tiles); False: one element per group.
    """
    wide = version >= 10
    cnt = "<u4" if wide else "<u2"
    idx_t = "<u4" if wide else "<u2"

    def c(v):
        return np.array([v], cnt).tobytes()

    def u32(v):
        return np.array([v], "<u4").tobytes()

    objs = []
    sphere = np.asarray(center_ecef_m, "<f8").tobytes() + np.array([radius_m], "<f4").tobytes()
    objs.append(bytes([_OBJ_SPHERE]) + c(0) + c(1) + u32(len(sphere)) + sphere)
    vb = np.asarray(vertices, "<f4").tobytes()
    objs.append(bytes([_OBJ_VERTS]) + c(0) + c(1) + u32(len(vb)) + vb)
    if normals is not None:
        nb = np.clip(np.round((np.asarray(normals, float) + 1.0) * 127.5), 0, 255).astype(np.uint8).tobytes()
        objs.append(bytes([_OBJ_NORMALS]) + c(0) + c(1) + u32(len(nb)) + nb)
    tb = np.asarray(texcoords, "<f4").tobytes()
    objs.append(bytes([_OBJ_TEXCOORDS]) + c(0) + c(1) + u32(len(tb)) + tb)
    for material, vi, ti in groups:
        vi = np.asarray(vi).reshape(-1, 3)
        ti = np.asarray(ti).reshape(-1, 3)
        inter = np.stack([vi, ti], axis=2).astype(idx_t)  # (M, 3, 2): vertex, texcoord per corner
        mat = material.encode()
        props = bytes([_PROP_MATERIAL]) + u32(len(mat)) + mat + bytes([_PROP_INDEX_TYPES]) + u32(1) + bytes(
            [_IDX_VERTICES | _IDX_TC0])
        if one_triangle_per_element:
            elems = b"".join(u32(t.nbytes) + t.tobytes() for t in inter)
            n_el = len(inter)
        else:
            elems = u32(inter.nbytes) + inter.tobytes()
            n_el = 1
        objs.append(bytes([_OBJ_TRIS]) + c(2) + c(n_el) + props + elems)
    header = np.array([(ord("S") << 24) | (ord("G") << 16) | version, 0], "<u4").tobytes() + c(len(objs))
    data = header + b"".join(objs)
    path = Path(path)
    path.write_bytes(gzip.compress(data, mtime=0) if path.name.endswith(".gz") else data)
    return path
