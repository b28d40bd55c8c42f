"""FlightGear's Cessna 172P (``Aircraft/c172p/Models/c172p.ac``, GPL-2+) as the intruder mesh, body frame.

**Frames.** The .ac file is in metres with x aft, y up, z toward the left wing. FlightGear shows it
through ``Models/c172p.xml``: ``<offsets><pitch-deg>-3.0</pitch-deg><z-m>-0.065</z-m></offsets>`` in its
model frame (x aft, y right, z up; positive pitch = nose up; the rotation is about the model origin,
then the translation, as SimGear's model placement does). This module converts once to SPEC §2's body
frame (x nose, y right wing, z down, metres):

    p_axes  = (-x_ac, -z_ac, -y_ac)                 # nose, right wing, down
    p_body  = Ry(pitch) @ p_axes + (0, 0, +0.065)   # Ry as in R_world_from_body = Rz Ry Rx; z-m up -> down

**What is kept (the plain exterior).** The rule, applied to each object of the .ac by its texture,
material and name; every dropped group says why (see :data:`KEEP_DROP_RULES`, in order, first match
decides):

1. objects without triangles (groups, lines) - nothing to draw;
2. fully transparent materials (``trans >= 0.99``): pick hotspots, click areas - invisible in FlightGear;
3. name starts with ``fairing``: wheel fairings, off by default in ``c172p-main.xml``
   (``sim/model/c172p/fairing*``);
4. texture ``prop.png``: the fast-propeller disc, shown only when the engine turns fast (the static
   propeller, textured with fuselage.png, is kept);
5. texture ``lights.png`` or material ``cones``: light billboards and light cones (effects, not surfaces);
6. texture ``fuselage.png``/``wing.png``/``tail.png``: the exterior skin and its fittings - **kept**
   (these three take the livery);
7. material ``glass-exterior``: the outside of the windows - **kept** (rendered dark/opaque: no interior);
8. anything else (``interior.png``, ``panel*.png``, ``glass-alpha.png`` inner glass, seats, blockers):
   the cabin interior - dropped.

Measured on the package: 95 of 256 objects (30,047 triangles) kept; wingspan 11.272 m, length 8.233 m;
each wingtip is a flat cap at |y| 5.626-5.636 m along the 1.11 m chord.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from assets.ac3d import AcModel, AcObject, read_ac, walk
from assets.npzcache import load_records, save_records
from vsaa.dataset import sha256_file

__all__ = [
    "DEFAULT_LIVERY",
    "KEEP_DROP_RULES",
    "LIVERIES",
    "MODEL_REL",
    "IntruderMesh",
    "MeshPart",
    "classify_object",
    "load_c172p",
    "read_liveries",
    "wingtip_caps_body_m",
]

MODEL_REL = Path("Aircraft/c172p/Models/c172p.ac")
MODEL_XML_REL = Path("Aircraft/c172p/Models/c172p.xml")
LICENCE = "GPL-2+"
EXTERIOR_TEXTURES = ("fuselage.png", "wing.png", "tail.png")
_SLOT = {"fuselage.png": "fuselage", "wing.png": "wing", "tail.png": "tail"}
_CACHE_VERSION = "c172p-mesh-v2"

# The package's 19 liveries (Models/Liveries/*.xml): key = file stem, value = its three exterior textures,
# relative to Aircraft/c172p/Models/. Checked against the XML files by tests/test_fg_assets.py.
DEFAULT_LIVERY = "default"   # the model's own textures (the same files as 4X-CHV_HD_livery)


def _older(tag):
    return {s: f"Liveries/older-liveries/{s}.{tag}.png" for s in ("fuselage", "wing", "tail")}


def _own(d):
    return {s: f"Liveries/{d}/{s}.png" for s in ("fuselage", "wing", "tail")}


LIVERIES: dict[str, dict[str, str]] = {
    "4X-CHV_HD_livery": {"fuselage": "fuselage.png", "wing": "wing.png", "tail": "tail.png"},
    "CAP": _older("CAP"), "D-EEQA": _own("D-EEQA"), "D-ENMU": _older("D-ENMU"), "EI-MCF": _own("EI-MCF"),
    "G-BEMB": _older("G-BEMB"), "HB-CHX": _older("HB-CHX"), "IVA": _older("IVA"), "KLM": _older("KLM"),
    "N301DP": _own("N301DP"), "N35799_HD_livery": _own("N35799"), "N6575E": _own("N6575E"),
    "N73429_HD_livery": _own("N73429"), "OH-CTL_HD_livery": _own("OH-CTL"), "PT-IAO_HD_livery": _own("PT-IAO"),
    "ZK-WAX": _older("ZK-WAX"), "ZS-MDF_HD_livery": _own("ZS-MDF"), "custom_callsign_1": _own("custom_callsign_1"),
    "custom_callsign_2": _own("custom_callsign_2"),
}

KEEP_DROP_RULES = (
    ("empty", False, "no triangles: nothing to draw"),
    ("invisible", False, "fully transparent material (trans >= 0.99): pick hotspots / click areas"),
    ("fairing", False, "wheel fairings: off by default in c172p-main.xml"),
    ("fast-prop", False, "prop.png: the fast-propeller disc, only shown at high rpm"),
    ("light-effect", False, "lights.png / light cones: billboards and cones, effects not surfaces"),
    ("exterior", True, "fuselage/wing/tail.png: the exterior skin and fittings (takes the livery)"),
    ("exterior-glass", True, "glass-exterior: outside of the windows (dark, opaque: no interior)"),
    ("interior", False, "cabin interior (interior/panel/inner glass/seats/blockers): not visible from outside"),
)


def classify_object(obj: AcObject, model: AcModel) -> tuple[str, bool, str]:
    """Apply the keep/drop rule to one object: ``(rule id, keep, reason)`` (module docstring)."""
    rules = {r[0]: r for r in KEEP_DROP_RULES}
    if len(obj.triangles) == 0:
        return rules["empty"]
    mats = [model.materials[i] for i in np.unique(obj.material)]
    if all(m.trans >= 0.99 for m in mats):
        return rules["invisible"]
    if obj.name.lower().startswith("fairing"):
        return rules["fairing"]
    tex = (obj.texture or "").split("/")[-1]
    if tex == "prop.png":
        return rules["fast-prop"]
    if tex == "lights.png" or any(m.name == "cones" for m in mats):
        return rules["light-effect"]
    if tex in EXTERIOR_TEXTURES:
        return rules["exterior"]
    if any(m.name == "glass-exterior" for m in mats):
        return rules["exterior-glass"]
    return rules["interior"]


@dataclass
class MeshPart:
    """One drawable part (one .ac object x one material), body frame.

    Attributes
    ----------
    name : str
        ``<object name>`` (``/<material>`` appended when an object has several materials).
    vertices_body_m : (N, 3) ndarray of float64
        Body frame (x nose, y right wing, z down), metres.
    triangles : (M, 3) ndarray of int64
        Indices into ``vertices_body_m``; wound as in the file.
    uv : (M, 3, 2) ndarray of float64
        Per-corner texture coordinates (texrep/texoff applied; OpenGL convention, v up).
    texture : Path or None
        Colour texture (the livery's for fuselage/wing/tail).
    normal_map : Path or None
        Tangent-space normal map (``<texture>-normal.png``) when the package has one.
    diffuse_rgb, specular : (3,) tuple of float
    shininess : float
        AC3D ``shi`` (0..128).
    transparency : float
        AC3D ``trans`` (0 opaque).
    crease_deg : float
        Auto-smooth angle (AC3D ``crease``; 30 when absent).
    smooth : bool
        The surfaces' smooth-shading flag (majority).
    slot : str
        ``"fuselage"``, ``"wing"``, ``"tail"`` (the livery slot) or ``""``.
    """

    name: str
    vertices_body_m: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    texture: Path | None
    normal_map: Path | None
    diffuse_rgb: tuple
    specular: tuple
    shininess: float
    transparency: float
    crease_deg: float
    smooth: bool = True
    slot: str = ""


@dataclass
class IntruderMesh:
    """The kept exterior of the c172p in the body frame (see the module docstring).

    Attributes
    ----------
    parts : list of MeshPart
    livery : str
    source : Path
        The .ac file.
    kept_objects, dropped : list
        Names of the kept objects; ``(name, rule id, reason)`` of each dropped object.
    licence : str
    """

    parts: list[MeshPart]
    livery: str
    source: Path
    kept_objects: list[str] = field(default_factory=list)
    dropped: list[tuple[str, str, str]] = field(default_factory=list)
    licence: str = LICENCE

    @property
    def n_triangles(self) -> int:
        return int(sum(len(p.triangles) for p in self.parts))

    def all_vertices_body_m(self) -> np.ndarray:
        """(V, 3) every vertex of every part (body frame, metres)."""
        return np.concatenate([p.vertices_body_m for p in self.parts])

    def wingtips_body_m(self) -> np.ndarray:
        """(2, 3) left and right wingtip points (cap centre at mid-chord, body frame)."""
        return wingtip_caps_body_m(self)["tips_body_m"]

    @property
    def wingspan_m(self) -> float:
        tips = self.wingtips_body_m()
        return float(tips[1, 1] - tips[0, 1])

    @property
    def length_m(self) -> float:
        x = self.all_vertices_body_m()[:, 0]
        return float(x.max() - x.min())

    def with_livery(self, fg_root: str | Path, livery: str) -> IntruderMesh:
        """The same geometry with another livery's three exterior textures."""
        tex = livery_textures(fg_root, livery)
        parts = [MeshPart(**{**p.__dict__, "texture": tex[p.slot]}) if p.slot else p for p in self.parts]
        return IntruderMesh(parts, livery, self.source, list(self.kept_objects), list(self.dropped), self.licence)


def wingtip_caps_body_m(mesh: IntruderMesh, cap_depth_m: float = 0.02) -> dict:
    """Measure the wingtip caps on the wing parts.

    The cap of a wing is its vertices within ``cap_depth_m`` of the outermost |y|. The tip point is the
    cap centre at mid-chord: x = middle of the cap's chord, z = middle of its thickness, y = the
    outermost y (SPEC §3: outermost point at mid-chord).

    Returns
    -------
    dict
        ``tips_body_m`` (2, 3) left, right; ``cap_y_range_m`` (2, 2) |y| min/max per cap;
        ``chord_m`` (2,); ``span_m``.
    """
    wing = np.concatenate([p.vertices_body_m for p in mesh.parts if p.slot == "wing"])
    tips, yr, chords = [], [], []
    for sign in (-1.0, 1.0):
        side = wing[wing[:, 1] * sign > 0]
        ay = np.abs(side[:, 1])
        cap = side[ay >= ay.max() - cap_depth_m]
        x0, x1 = cap[:, 0].min(), cap[:, 0].max()
        z0, z1 = cap[:, 2].min(), cap[:, 2].max()
        tips.append([(x0 + x1) / 2.0, sign * ay.max(), (z0 + z1) / 2.0])
        yr.append([np.abs(cap[:, 1]).min(), ay.max()])
        chords.append(x1 - x0)
    tips = np.array(tips)
    return {"tips_body_m": tips, "cap_y_range_m": np.array(yr), "chord_m": np.array(chords),
            "span_m": float(tips[1, 1] - tips[0, 1])}


def read_liveries(fg_root: str | Path) -> dict[str, dict[str, str]]:
    """Parse ``Models/Liveries/*.xml``: stem -> {"fuselage", "wing", "tail"} texture (rel. to Models/)."""
    out = {}
    for f in sorted((Path(fg_root) / MODEL_REL.parent / "Liveries").glob("*.xml")):
        try:
            sim = ET.parse(f).getroot().find("sim/model")
        except ET.ParseError as exc:
            raise ValueError(f"{f}: line {exc.position[0]}: expected well-formed XML") from None
        if sim is None:
            raise ValueError(f"{f}: expected a sim/model element")
        slots = {}
        for slot, tag in (("fuselage", "livery"), ("wing", "liverywing"), ("tail", "liverytail")):
            t = sim.findtext(f"{tag}/texture")
            if not t:
                raise ValueError(f"{f}: expected sim/model/{tag}/texture")
            slots[slot] = t.strip()
        out[f.stem] = slots
    return out


def livery_textures(fg_root: str | Path, livery: str) -> dict[str, Path]:
    """Absolute paths of a livery's fuselage/wing/tail textures (``"default"`` = the model's own)."""
    if livery == DEFAULT_LIVERY:
        rel = {_SLOT[t]: t for t in EXTERIOR_TEXTURES}
    elif livery in LIVERIES:
        rel = LIVERIES[livery]
    else:
        raise ValueError(f"livery: {livery!r} is not allowed; expected 'default' or one of {sorted(LIVERIES)}")
    models = Path(fg_root) / MODEL_REL.parent
    out = {}
    for slot, r in rel.items():
        p = models / r
        if not p.is_file():
            raise FileNotFoundError(f"livery {livery!r}: texture {p} is missing; run `make assets`")
        out[slot] = p
    return out


def _model_offsets(fg_root: Path) -> tuple[float, float, float, float]:
    """(pitch_deg, x_m, y_m, z_m) of c172p.xml's <offsets> (FlightGear model frame)."""
    path = fg_root / MODEL_XML_REL
    try:
        off = ET.parse(path).getroot().find("offsets")
    except (ET.ParseError, FileNotFoundError) as exc:
        raise ValueError(f"{path}: cannot read the model offsets ({exc}); expected c172p.xml") from None
    get = (lambda tag: float(off.findtext(tag, "0") or 0)) if off is not None else (lambda tag: 0.0)
    return get("pitch-deg"), get("x-m"), get("y-m"), get("z-m")


def body_from_ac(p_ac: np.ndarray, pitch_deg: float, offset_fg_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(N, 3) .ac coordinates (x aft, y up, z left) -> body frame (x nose, y right, z down), metres.

    ``offset_fg_m`` is c172p.xml's (x-m, y-m, z-m) in FlightGear's model frame (x aft, y right, z up).
    """
    p = np.asarray(p_ac, dtype=np.float64)
    axes = np.stack([-p[:, 0], -p[:, 2], -p[:, 1]], axis=1)
    th = np.radians(pitch_deg)
    c, s = np.cos(th), np.sin(th)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    ox, oy, oz = offset_fg_m
    return axes @ ry.T + np.array([-ox, oy, -oz])


def _parse_parts(fg_root: Path):
    ac_path = fg_root / MODEL_REL
    model = read_ac(ac_path)
    pitch, ox, oy, oz = _model_offsets(fg_root)
    parts, kept, dropped = [], [], []
    for obj, m in walk(model):
        rule, keep, why = classify_object(obj, model)
        if obj.type == "world" and rule == "empty":
            continue
        if not keep:
            if rule != "empty":
                dropped.append((obj.name, rule, why))
            continue
        kept.append(obj.name)
        v_model = obj.vertices @ m[:3, :3].T + m[:3, 3]
        v_body = body_from_ac(v_model, pitch, (ox, oy, oz))
        tex = (obj.texture or "").split("/")[-1] or None
        uv_all = obj.uv_applied()
        for mi in np.unique(obj.material):
            sel = obj.material == mi
            tri = obj.triangles[sel]
            used, inv = np.unique(tri, return_inverse=True)
            mat = model.materials[int(mi)]
            many = len(np.unique(obj.material)) > 1
            parts.append({
                "name": f"{obj.name}/{mat.name}" if many else obj.name,
                "vertices_body_m": v_body[used], "triangles": inv.reshape(-1, 3).astype(np.int64),
                "uv": uv_all[sel], "texture": tex, "diffuse_rgb": mat.rgb, "specular": mat.spec,
                "shininess": mat.shi, "transparency": mat.trans,
                "crease_deg": 30.0 if obj.crease is None else float(obj.crease),
                "smooth": bool(obj.smooth[sel].mean() >= 0.5) if sel.any() else True,
                "slot": _SLOT.get(tex, "")})
    return parts, kept, dropped


def _cache_dir() -> Path:
    from assets.fgdata import CACHE_ROOT
    return CACHE_ROOT / "parsed"


def _load_parts_cached(fg_root: Path):
    """Parsed parts from the .npz cache keyed by the sources' sha256 (parse and store on a miss)."""
    key_src = sha256_file(fg_root / MODEL_REL) + sha256_file(fg_root / MODEL_XML_REL) + _CACHE_VERSION
    key = hashlib.sha256(key_src.encode()).hexdigest()[:24]
    path = _cache_dir() / f"c172p-{key}.npz"
    if path.is_file():
        try:
            meta, recs = load_records(path)
            parts = [{**pm, **rec} for pm, rec in zip(meta["parts"], recs, strict=True)]
            return parts, meta["kept"], [tuple(d) for d in meta["dropped"]]
        except (OSError, KeyError, ValueError):
            pass   # a bad cache file is re-made below
    parts, kept, dropped = _parse_parts(fg_root)
    arrays = ("vertices_body_m", "triangles", "uv")
    metas = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in p.items() if k not in arrays} for p in parts]
    save_records(path, {"parts": metas, "kept": kept, "dropped": dropped},
                 [{k: p[k] for k in arrays} for p in parts])   # read-only cache: parse every time
    return parts, kept, dropped


def load_c172p(fg_root: str | Path | None = None, livery: str = DEFAULT_LIVERY, *, use_cache: bool = True) -> IntruderMesh:
    """Load the c172p's plain exterior in the body frame.

    Parameters
    ----------
    fg_root : str or Path, optional
        FlightGear data root (default: :func:`assets.fgdata.flightgear_root`).
    livery : str
        ``"default"`` or a key of :data:`LIVERIES`.
    use_cache : bool
        Use/refresh the parsed-mesh ``.npz`` cache (keyed by the sources' sha256).

    Returns
    -------
    IntruderMesh

    Raises
    ------
    ValueError
        Unknown livery, or a malformed .ac / c172p.xml (names file and line).
    FileNotFoundError
        The model or a livery texture is missing.
    """
    from assets.fgdata import flightgear_root
    root = flightgear_root(fg_root)
    tex = livery_textures(root, livery)
    if not (root / MODEL_REL).is_file():
        raise FileNotFoundError(f"{root / MODEL_REL} is missing; run `make assets`")
    raw, kept, dropped = _load_parts_cached(root) if use_cache else _parse_parts(root)
    models = root / MODEL_REL.parent
    parts = []
    for p in raw:
        name = p["texture"]
        texture = tex[p["slot"]] if p["slot"] else (models / name if name else None)
        nm = None
        if name:
            cand = models / name.replace(".png", "-normal.png")
            nm = cand if cand.is_file() else None
        parts.append(MeshPart(name=p["name"], vertices_body_m=np.asarray(p["vertices_body_m"], np.float64),
                              triangles=np.asarray(p["triangles"], np.int64), uv=np.asarray(p["uv"], np.float64),
                              texture=texture, normal_map=nm, diffuse_rgb=tuple(p["diffuse_rgb"]),
                              specular=tuple(p["specular"]), shininess=float(p["shininess"]),
                              transparency=float(p["transparency"]), crease_deg=float(p["crease_deg"]),
                              smooth=bool(p["smooth"]), slot=p["slot"]))
    return IntruderMesh(parts, livery, root / MODEL_REL, kept, dropped)
