"""FlightGear materials resolver: landclass name -> photo texture and its size in metres.

Follows SimGear's ``SGMaterialLib::load`` / ``SGMaterial`` (``simgear/scene/material``):

- ``Materials/regions/materials.xml`` is a PropertyList of ``<region include="...">`` blocks (global,
  global-summer, global-winter, then 71 regional files); every element may carry an ``include``
  attribute whose file's children are merged in first, the element's own children overriding the
  included ones with the same tag and index (PropertyList semantics, index = ``n`` attribute or the
  position among same-tag siblings);
- a region has optional ``<area>`` rectangles (``lon1 lon2 lat1 lat2``, degrees; missing bounds are
  -180/180/-90/90) and an optional ``<condition>``; the only condition the package uses is
  ``<equals><property>sim/startup/season</property><value>summer|winter</value></equals>``
  (``<and>``, ``<or>``, ``<not>`` are evaluated too);
- every ``<material>`` of a region defines each of its ``<name>``\\ s; for a name, the **last** matching
  definition in file order wins (SimGear searches its list from the end);
- the texture is the first ``<texture>`` child, else the first ``<texture>`` of the first
  ``<texture-set>``, relative to ``Textures/``; ``xsize``/``ysize`` are the metres one texture repeat
  covers (0 = not given: SimGear then uses the texture coordinates unscaled).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

__all__ = ["SEASONS", "LandclassTexture", "MaterialDef", "load_material_defs", "resolve"]

SEASONS = ("summer", "winter")
_NUM = re.compile(r"\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
MATERIALS_XML = Path("Materials/regions/materials.xml")


@dataclass(frozen=True)
class LandclassTexture:
    """The photo texture of one landclass at one place.

    Attributes
    ----------
    landclass : str
        FlightGear material name (``"DryCrop"``, ``"Town"``, ``"Ocean"``, ``"pa_taxiway"``, ...).
    texture_path : Path
        Absolute path of the texture file (``<fg_root>/Textures/...``); may not exist in a partial tree
        (see :attr:`exists`).
    xsize_m, ysize_m : float
        Ground size of one texture repeat, metres (0.0 when the material gives none: UV = tc then).
    region : str
        Name of the region block that supplied the winning definition (e.g. ``"Oahu"``).
    """

    landclass: str
    texture_path: Path
    xsize_m: float
    ysize_m: float
    region: str = ""

    @property
    def exists(self) -> bool:
        return self.texture_path.is_file()

    def uv_scale(self) -> tuple[float, float]:
        """Factors from BTG texture coordinates (km) to texture repeats: ``1000 / size`` (1 when unsized)."""
        return (1000.0 / self.xsize_m if self.xsize_m > 0 else 1.0,
                1000.0 / self.ysize_m if self.ysize_m > 0 else 1.0)


@dataclass(frozen=True)
class MaterialDef:
    """One ``<material>`` definition in file order, with its region's validity."""

    names: tuple[str, ...]
    texture: str            # relative to Textures/ ("" when the material has none)
    textures_all: tuple[str, ...]
    xsize_m: float
    ysize_m: float
    region: str
    areas: tuple[tuple[float, float, float, float], ...]   # (lon1, lon2, lat1, lat2)
    condition: ET.Element | None

    def valid(self, lat_deg: float, lon_deg: float, season: str) -> bool:
        """SimGear's ``SGMaterial::valid``: inside one of the areas (or no areas) and the condition holds."""
        if self.areas and not any(min(a[0], a[1]) <= lon_deg <= max(a[0], a[1])
                                  and min(a[2], a[3]) <= lat_deg <= max(a[2], a[3]) for a in self.areas):
            return False
        return True if self.condition is None else _test_condition(self.condition, season)


def _test_condition(node: ET.Element, season: str) -> bool:
    tests = []
    for child in node:
        tag = child.tag
        if tag == "equals":
            prop = (child.findtext("property") or "").strip().lstrip("/")
            value = (child.findtext("value") or "").strip()
            if prop != "sim/startup/season":
                raise ValueError(f"condition on property {prop!r} is not supported; expected "
                                 "sim/startup/season")
            tests.append(value == season)
        elif tag in ("and", "condition"):
            tests.append(_test_condition(child, season))
        elif tag == "or":
            tests.append(any(_test_condition(_wrap(c), season) for c in child))
        elif tag == "not":
            tests.append(not _test_condition(child, season))
        else:
            raise ValueError(f"condition element <{tag}> is not supported; expected equals/and/or/not")
    return all(tests)


def _wrap(child: ET.Element) -> ET.Element:
    w = ET.Element("and")
    w.append(child)
    return w


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise ValueError(f"{path}: line {line}, column {col}: expected well-formed XML ({exc})") from None
    except FileNotFoundError:
        raise ValueError(f"{path}: file not found; expected a FlightGear materials file") from None


def _expand(elem: ET.Element, fg_root: Path, depth: int = 0) -> ET.Element:
    """Copy of ``elem`` with every ``include`` attribute resolved (recursively)."""
    if depth > 20:
        raise ValueError(f"include nesting deeper than 20 at <{elem.tag}>; expected no include cycle")
    own = [_expand(c, fg_root, depth + 1) for c in elem]
    inc = elem.get("include")
    merged: list[ET.Element] = []
    if inc:
        root = _expand(_parse(fg_root / inc), fg_root, depth + 1)
        own_keys = {_key(own, i) for i in range(len(own))}
        inc_children = list(root)
        merged = [c for i, c in enumerate(inc_children) if _key(inc_children, i) not in own_keys]
    out = ET.Element(elem.tag, {k: v for k, v in elem.attrib.items() if k != "include"})
    out.text = elem.text
    out.extend(merged + own)
    return out


def _key(siblings: list[ET.Element], i: int) -> tuple[str, int]:
    c = siblings[i]
    if c.get("n") is not None:
        return c.tag, int(c.get("n"))
    return c.tag, sum(1 for s in siblings[:i] if s.tag == c.tag and s.get("n") is None)


def _float(node: ET.Element, tag: str, default: float, src: str) -> float:
    txt = node.findtext(tag)
    if txt is None or not txt.strip():
        return default
    # SimGear converts with atof(): the longest numeric prefix counts (the package has "-44.0-")
    m = _NUM.match(txt)
    if not m:
        raise ValueError(f"{src}: <{tag}> = {txt!r}; expected a number")
    return float(m.group(0))


@lru_cache(maxsize=8)
def load_material_defs(fg_root: str | Path) -> tuple[MaterialDef, ...]:
    """All material definitions of ``Materials/regions/materials.xml``, in file order.

    Parameters
    ----------
    fg_root : str or Path
        FlightGear data root (holds ``Materials/``, ``Textures/``).

    Returns
    -------
    tuple of MaterialDef

    Raises
    ------
    ValueError
        Missing or malformed file (names the file and line), a non-numeric size, an unsupported condition.
    """
    fg_root = Path(fg_root)
    top = _parse(fg_root / MATERIALS_XML)
    defs = []
    for region_node in top.findall("region"):
        src = region_node.get("include", str(fg_root / MATERIALS_XML))
        region = _expand(region_node, fg_root)
        areas = tuple((_float(a, "lon1", -180.0, src), _float(a, "lon2", 180.0, src),
                       _float(a, "lat1", -90.0, src), _float(a, "lat2", 90.0, src))
                      for a in region.findall("area"))
        cond = region.find("condition")
        rname = (region.findtext("name") or "").strip()
        for mat in region.findall("material"):
            names = tuple(n.text.strip() for n in mat.findall("name") if n.text and n.text.strip())
            textures = [t.text.strip() for t in mat.findall("texture") if t.text and t.text.strip()]
            for ts in mat.findall("texture-set"):
                textures += [t.text.strip() for t in ts.findall("texture") if t.text and t.text.strip()]
            first = textures[0] if textures else ""
            defs.append(MaterialDef(names=names, texture=first, textures_all=tuple(dict.fromkeys(textures)),
                                    xsize_m=_float(mat, "xsize", 0.0, src), ysize_m=_float(mat, "ysize", 0.0, src),
                                    region=rname, areas=areas, condition=cond))
    return tuple(defs)


def resolve(fg_root: str | Path, lat_deg: float, lon_deg: float, season: str = "summer",
            landclasses=None) -> dict[str, LandclassTexture]:
    """The winning texture of every landclass at a place and season.

    Parameters
    ----------
    fg_root : str or Path
        FlightGear data root.
    lat_deg, lon_deg : float
        Geodetic latitude and longitude of the place (tile centre), degrees.
    season : {"summer", "winter"}
    landclasses : iterable of str, optional
        Restrict the result to these names (all defined names when omitted).

    Returns
    -------
    dict of str -> LandclassTexture
        Names whose last valid definition has no texture are left out.
    """
    if season not in SEASONS:
        raise ValueError(f"season: {season!r} is not allowed; expected one of {SEASONS}")
    if not (-90.0 <= lat_deg <= 90.0):
        raise ValueError(f"lat_deg: {lat_deg!r} is not allowed; expected -90..90")
    if not (-180.0 <= lon_deg <= 180.0):
        raise ValueError(f"lon_deg: {lon_deg!r} is not allowed; expected -180..180")
    fg_root = Path(fg_root)
    want = None if landclasses is None else set(landclasses)
    out: dict[str, LandclassTexture] = {}
    for d in load_material_defs(fg_root):
        if not d.valid(lat_deg, lon_deg, season):
            continue
        for name in d.names:
            if want is not None and name not in want:
                continue
            if d.texture:
                out[name] = LandclassTexture(name, fg_root / "Textures" / d.texture, d.xsize_m, d.ysize_m, d.region)
            else:
                out.pop(name, None)
    return out


def textures_needed(fg_root: str | Path, places, landclasses) -> set[str]:
    """Texture paths (relative to ``Textures/``, every variant) the landclasses use at the places.

    Used by the asset cache to extract only the textures a scenery subset needs.
    ``places`` is an iterable of ``(lat_deg, lon_deg)``.
    """
    want = set(landclasses)
    needed: set[str] = set()
    for lat, lon in places:
        for season in SEASONS:
            win: dict[str, MaterialDef] = {}
            for d in load_material_defs(Path(fg_root)):
                if d.valid(lat, lon, season):
                    for n in d.names:
                        if n in want:
                            win[n] = d
            for d in win.values():
                needed.update(d.textures_all)
    return needed
