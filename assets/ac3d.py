"""Reader of AC3D ``.ac`` models (text, ``AC3Db``/``AC3Dc``), pure numpy.

The file: a header line ``AC3Db``; ``MATERIAL "name" rgb r g b amb r g b emis r g b spec r g b shi n
trans t`` lines (index = order); then an ``OBJECT world`` tree. Each ``OBJECT <type>`` has optional
``name "..."``, ``data <n>`` (+ the next line(s), n characters), ``texture "file"``, ``texrep u v``,
``texoff u v``, ``rot`` (9 numbers), ``loc`` (3), ``crease deg``, ``url``, ``subdiv``, ``hidden``,
``locked``, ``folded``, ``numvert n`` (+ n lines ``x y z``), ``numsurf n`` (+ n surfaces) and finally
``kids n`` (+ n objects). A surface is ``SURF flags`` (low nibble: 0 polygon, 1 closed line, 2 line;
0x10 smooth, 0x20 two-sided), ``mat i``, ``refs k`` and k lines ``vertex u v``.

Polygons are fan-triangulated, (0, i, i+1); line surfaces are dropped. A child's vertices are in its
parent's frame by ``p_parent = rot @ p + loc`` (``rot`` read row by row, as OpenSceneGraph's and
Blender's AC3D importers do); :func:`walk` accumulates these transforms.
"""

from __future__ import annotations

import bisect
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["AcMaterial", "AcModel", "AcObject", "read_ac", "walk"]

_SURF_RE = re.compile(r"^SURF[ \t]+(\S+)[ \t]*\n(?:mat[ \t]+(\S+)[ \t]*\n)?refs[ \t]+(\d+)[ \t]*\n", re.MULTILINE)
_MAT_RE = re.compile(
    r'^MATERIAL\s+"(?P<name>[^"]*)"\s+rgb\s+(?P<rgb>\S+\s+\S+\s+\S+)\s+amb\s+(?P<amb>\S+\s+\S+\s+\S+)\s+'
    r'emis\s+(?P<emis>\S+\s+\S+\s+\S+)\s+spec\s+(?P<spec>\S+\s+\S+\s+\S+)\s+shi\s+(?P<shi>\S+)\s+trans\s+(?P<trans>\S+)')


@dataclass(frozen=True)
class AcMaterial:
    """An AC3D material: colours in 0..1, ``shi`` 0..128, ``trans`` 0 (opaque)..1 (clear)."""

    name: str
    rgb: tuple[float, float, float]
    amb: tuple[float, float, float]
    emis: tuple[float, float, float]
    spec: tuple[float, float, float]
    shi: float
    trans: float


@dataclass
class AcObject:
    """One AC3D object.

    Attributes
    ----------
    name, type : str
        ``type`` is ``world``, ``poly``, ``group`` or ``light``.
    loc : (3,) ndarray
        Translation relative to the parent.
    rot : (3, 3) ndarray
        Rotation relative to the parent (``p_parent = rot @ p + loc``).
    texture : str or None
        Texture file name as written (relative to the .ac file).
    texrep, texoff : (2,) ndarray
        Texture repeat and offset: ``uv_used = texoff + texrep * uv``.
    crease : float or None
        Crease angle, degrees (None when absent).
    data : str or None
    vertices : (N, 3) ndarray of float64
        In the object's own frame.
    triangles : (M, 3) ndarray of int64
        Fan-triangulated polygon surfaces (lines dropped).
    uv : (M, 3, 2) ndarray of float64
        Per-corner texture coordinates as written (texrep/texoff not applied).
    material : (M,) ndarray of int64
        Material index per triangle.
    smooth : (M,) ndarray of bool
        The surface's smooth-shading flag (0x10).
    twosided : (M,) ndarray of bool
    n_line_surfaces : int
        Line surfaces dropped.
    kids : list of AcObject
    """

    name: str
    type: str
    loc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    texture: str | None = None
    texrep: np.ndarray = field(default_factory=lambda: np.ones(2))
    texoff: np.ndarray = field(default_factory=lambda: np.zeros(2))
    crease: float | None = None
    data: str | None = None
    hidden: bool = False
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 2)))
    material: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    smooth: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    twosided: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    n_line_surfaces: int = 0
    kids: list[AcObject] = field(default_factory=list)

    def uv_applied(self) -> np.ndarray:
        """(M, 3, 2) texture coordinates with texrep and texoff applied."""
        return self.texoff + self.texrep * self.uv


@dataclass
class AcModel:
    """A parsed .ac file: ``materials`` (list of AcMaterial) and the ``world`` root object."""

    path: Path
    materials: list[AcMaterial]
    world: AcObject

    def objects(self) -> list[AcObject]:
        """All objects, depth first (the world object included)."""
        return [o for o, _ in walk(self)]


def walk(model: AcModel | AcObject) -> Iterator[tuple[AcObject, np.ndarray]]:
    """Depth-first objects with their accumulated transform.

    Yields
    ------
    obj : AcObject
    model_from_obj : (4, 4) ndarray
        Column-vector homogeneous transform: ``p_model = (model_from_obj @ [p, 1])[:3]``.
    """
    root = model.world if isinstance(model, AcModel) else model
    stack = [(root, np.eye(4))]
    while stack:
        obj, parent = stack.pop()
        local = np.eye(4)
        local[:3, :3] = obj.rot
        local[:3, 3] = obj.loc
        m = parent @ local
        yield obj, m
        stack.extend((k, m) for k in reversed(obj.kids))


class _Lines:
    def __init__(self, text: str, path: Path):
        self.lines = text.splitlines()
        self.i = 0
        self.path = path
        self.kids_at: list[int] | None = None

    def fail(self, what: str, line: int | None = None) -> ValueError:
        n = (self.i if line is None else line) + 1
        got = self.lines[n - 1].strip()[:60] if 0 < n <= len(self.lines) else "end of file"
        return ValueError(f"{self.path}: line {n}: expected {what}, found {got!r}")

    def next(self, what: str) -> str:
        while self.i < len(self.lines):
            s = self.lines[self.i].strip()
            self.i += 1
            if s:
                return s
        self.i = len(self.lines) + 1
        raise self.fail(f"{what} (the file ends early: truncated?)")

    def block(self, n: int, ncols: int, what: str) -> np.ndarray:
        start = self.i
        if start + n > len(self.lines):
            self.i = len(self.lines) + 1
            raise self.fail(f"{n} lines of {what} (the file ends early: truncated?)")
        chunk = self.lines[start:start + n]
        self.i += n
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            arr = np.fromstring(" ".join(chunk), dtype=np.float64, sep=" ")
        if arr.size == n * ncols and np.all(np.isfinite(arr)):
            return arr.reshape(n, ncols)
        try:
            arr = np.array(" ".join(chunk).split(), dtype=np.float64)
        except ValueError:
            for k, s in enumerate(chunk):
                try:
                    [float(t) for t in s.split()]
                except ValueError:
                    raise self.fail(f"{ncols} numbers ({what})", start + k + 1) from None
            raise
        if arr.size != n * ncols:
            for k, s in enumerate(chunk):
                if len(s.split()) != ncols:
                    raise self.fail(f"{ncols} numbers ({what})", start + k + 1)
        return arr.reshape(n, ncols)


def _int(tok: str, lines: _Lines, what: str) -> int:
    try:
        return int(tok, 0)
    except ValueError:
        raise lines.fail(what) from None


def _read_surfaces_checked(lines: _Lines, n: int, nvert: int, nmat: int):
    # Surface by surface, checking every header: finds the exact line of an error (and reads any layout).
    L = lines.lines
    flags = np.empty(n, np.int64)
    mats = np.zeros(n, np.int64)
    ks = np.empty(n, np.int64)
    starts = np.empty(n, np.int64)
    for j in range(n):
        tok = lines.next("SURF <flags>").split()
        if tok[0] != "SURF" or len(tok) < 2:
            raise lines.fail("SURF <flags>", lines.i - 1)
        flags[j] = _int(tok[1], lines, "SURF flags (a hex or decimal integer)")
        tok = lines.next("mat <index> or refs <n>").split()
        if tok[0] == "mat":
            m = _int(tok[1], lines, "mat <index>") if len(tok) > 1 else -1
            if not (0 <= m < max(nmat, 1)):
                raise lines.fail(f"mat index in 0..{nmat - 1}", lines.i - 1)
            mats[j] = m
            tok = lines.next("refs <n>").split()
        if tok[0] != "refs" or len(tok) < 2:
            raise lines.fail("refs <n>", lines.i - 1)
        k = _int(tok[1], lines, "refs <n>")
        starts[j] = lines.i
        ks[j] = k
        if lines.i + k > len(L):
            lines.i = len(L) + 1
            raise lines.fail(f"{k} lines of surface refs 'vertex u v' (the file ends early: truncated?)")
        lines.i += k
    total = int(ks.sum())
    chunk = [L[a + q] for a, k in zip(starts.tolist(), ks.tolist()) for q in range(k)]
    try:
        refs = np.array(" ".join(chunk).split(), dtype=np.float64)
    except ValueError:
        refs = np.zeros(0)
    if refs.size != 3 * total:
        for a, k in zip(starts.tolist(), ks.tolist()):
            for q in range(k):
                toks = L[a + q].split()
                try:
                    ok = len(toks) == 3 and [float(t) for t in toks]
                except ValueError:
                    ok = False
                if not ok:
                    raise lines.fail("3 numbers (surface ref 'vertex u v')", a + q + 1)
    refs = refs.reshape(total, 3)
    owner, corners, tri, n_lines = _fan_triangulate(refs, ks, flags)
    if tri.size and (tri.min() < 0 or tri.max() >= nvert):
        bad = int(owner[np.nonzero((tri < 0) | (tri >= nvert))[0][0]])
        raise lines.fail(f"vertex indices in 0..{nvert - 1}", int(starts[bad]))
    uv = refs[:, 1:][corners]
    f = flags[owner]
    return tri, uv, mats[owner], (f & 0x10) != 0, (f & 0x20) != 0, n_lines


def _fan_triangulate(refs, ks, flags):
    """Fan-triangulate every polygon surface (kind 0, >= 3 refs) at once; lines (kinds 1, 2) are dropped.

    Returns the owning surface of each triangle (M,), the triangles' corners as rows of ``refs`` (M, 3),
    their vertex indices (M, 3) and the number of line surfaces dropped.
    """
    offs = np.concatenate([[0], np.cumsum(ks)[:-1]]).astype(np.int64)
    kind = flags & 0x0F
    n_lines = int((kind != 0).sum())
    ntri = np.where((kind == 0) & (ks >= 3), ks - 2, 0)
    owner = np.repeat(np.arange(len(ks)), ntri)
    first = np.repeat(offs, ntri)
    jj = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    corners = np.stack([first, first + jj, first + jj + 1], axis=1)
    return owner, corners, refs[:, 0].astype(np.int64)[corners], n_lines


def _read_surfaces(lines: _Lines, n: int, nvert: int, nmat: int):
    """Fast path for well-formed blocks (headers by one regex, all refs parsed at once in C);
    anything unexpected falls back to :func:`_read_surfaces_checked`, which names the bad line."""
    L = lines.lines
    i0 = lines.i
    nl = len(L)
    if lines.kids_at is None:   # line numbers of every 'kids' line, found once per file
        lines.kids_at = [k for k, ln in enumerate(L) if ln.startswith("kids")]
    pos = bisect.bisect_left(lines.kids_at, i0)
    j = lines.kids_at[pos] if pos < len(lines.kids_at) else nl
    text = "\n".join(L[i0:j]) + "\n"
    try:
        if j >= nl:
            raise ValueError
        heads = list(_SURF_RE.finditer(text))
        if len(heads) != n:
            raise ValueError
        flags = np.array([int(h.group(1), 0) for h in heads], np.int64)
        mat_s = [h.group(2) for h in heads]
        if any(m is None for m in mat_s) and not all(m is None for m in mat_s):
            raise ValueError
        mats = np.array([int(m) if m is not None else 0 for m in mat_s], np.int64)
        ks = np.array([int(h.group(3)) for h in heads], np.int64)
        ends = [h.start() for h in heads[1:]] + [len(text)]
        # every surface's refs are exactly its k lines up to the next header (C-level count per surface)
        if any(text.count("\n", h.end(), e) != k for h, e, k in zip(heads, ends, ks.tolist())):
            raise ValueError
        if n and (mats.min() < 0 or mats.max() >= max(nmat, 1)):
            raise ValueError
        data = _SURF_RE.sub("", text)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            refs = np.fromstring(data, dtype=np.float64, sep=" ")
        if refs.size != 3 * int(ks.sum()) or not np.all(np.isfinite(refs)):
            raise ValueError
    except (ValueError, IndexError):
        lines.i = i0
        return _read_surfaces_checked(lines, n, nvert, nmat)
    refs = refs.reshape(-1, 3)
    lines.i = j
    owner, corners, tri, n_lines = _fan_triangulate(refs, ks, flags)
    if tri.size and (tri.min() < 0 or tri.max() >= nvert):
        lines.i = i0
        return _read_surfaces_checked(lines, n, nvert, nmat)
    f = flags[owner]
    return tri, refs[:, 1:][corners], mats[owner], (f & 0x10) != 0, (f & 0x20) != 0, n_lines


def _read_object(lines: _Lines, header: str, nmat: int, depth: int) -> AcObject:
    tok = header.split()
    if tok[0] != "OBJECT" or len(tok) < 2:
        raise lines.fail("OBJECT <type>", lines.i - 1)
    if depth > 200:
        raise lines.fail("an object tree less than 200 levels deep", lines.i - 1)
    obj = AcObject(name="", type=tok[1])
    while True:
        s = lines.next("an object field or 'kids <n>'")
        key, _, rest = s.partition(" ")
        rest = rest.strip()
        try:
            if key == "name":
                obj.name = rest.strip('"')
            elif key == "data":
                nchar = _int(rest, lines, "data <n>")
                buf = []
                while sum(len(b) + 1 for b in buf) < nchar + 1:
                    if lines.i >= len(lines.lines):
                        raise lines.fail(f"{nchar} characters of object data (truncated?)")
                    buf.append(lines.lines[lines.i])
                    lines.i += 1
                obj.data = "\n".join(buf)[:nchar]
            elif key == "texture":
                obj.texture = rest.strip('"')
            elif key == "texrep":
                obj.texrep = np.array(rest.split()[:2], float)
            elif key == "texoff":
                obj.texoff = np.array(rest.split()[:2], float)
            elif key == "rot":
                obj.rot = np.array(rest.split()[:9], float).reshape(3, 3)
            elif key == "loc":
                obj.loc = np.array(rest.split()[:3], float)
            elif key == "crease":
                obj.crease = float(rest)
            elif key == "hidden":
                obj.hidden = True
            elif key in ("url", "subdiv", "locked", "folded"):
                pass
            elif key == "numvert":
                n = _int(rest, lines, "numvert <n>")
                obj.vertices = lines.block(n, 3, "vertices 'x y z'")
            elif key == "numsurf":
                n = _int(rest, lines, "numsurf <n>")
                (obj.triangles, obj.uv, obj.material, obj.smooth, obj.twosided,
                 obj.n_line_surfaces) = _read_surfaces(lines, n, len(obj.vertices), nmat)
            elif key == "kids":
                n = _int(rest, lines, "kids <n>")
                for _ in range(n):
                    obj.kids.append(_read_object(lines, lines.next("OBJECT <type> (a kid)"), nmat, depth + 1))
                return obj
            else:
                raise lines.fail("an object field (name, data, texture, texrep, texoff, rot, loc, crease, url, "
                                 "numvert, numsurf, kids)", lines.i - 1)
        except ValueError as exc:
            if str(exc).startswith(str(lines.path)):
                raise
            raise lines.fail(f"numbers after {key!r}", lines.i - 1) from None


def read_ac(path: str | Path) -> AcModel:
    """Read an AC3D file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    AcModel
        ``materials`` in file order and the ``world`` object tree; every poly object has its
        ``vertices`` (N, 3), fan-triangulated ``triangles`` (M, 3), ``uv`` (M, 3, 2), ``material`` (M,)
        and ``smooth`` (M,).

    Raises
    ------
    ValueError
        Not an AC3D file, a malformed line or a truncated file: the message names the file, the line
        number and what was expected.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="latin-1")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror}); expected an AC3D file") from None
    lines = _Lines(text, path)
    head = lines.next("the AC3D header")
    if not head.startswith("AC3D"):
        raise lines.fail("the header 'AC3Db'", 0)
    materials = []
    while True:
        s = lines.next("MATERIAL or OBJECT world")
        if s.startswith("MATERIAL"):
            m = _MAT_RE.match(s)
            if not m:
                raise lines.fail('MATERIAL "name" rgb r g b amb r g b emis r g b spec r g b shi n trans t',
                                 lines.i - 1)
            try:
                trip = {k: tuple(float(v) for v in m.group(k).split()) for k in ("rgb", "amb", "emis", "spec")}
                materials.append(AcMaterial(m.group("name"), shi=float(m.group("shi")),
                                            trans=float(m.group("trans")), **trip))
            except ValueError:
                raise lines.fail("numbers in the MATERIAL line", lines.i - 1) from None
        else:
            world = _read_object(lines, s, len(materials), 0)
            break
    return AcModel(path=path, materials=materials, world=world)
