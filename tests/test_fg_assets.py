"""The FlightGear asset cache and the readers on the real package data (`make assets` creates the cache)."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from assets import fgdata

_PROBLEMS = fgdata._quick_problems(fgdata.CACHE_ROOT)
needs_cache = pytest.mark.skipif(bool(_PROBLEMS), reason=f"FlightGear asset cache absent ({_PROBLEMS[:1]}); "
                                 "run `make assets` (make test does)")
ROOT = fgdata.data_root(fgdata.CACHE_ROOT)


# ----------------------------------------------------------------------------- cache behaviour (no big data)

def _fake_deb(tmp_path: Path, version: str) -> Path:
    pkg = tmp_path / "pkg"
    (pkg / "DEBIAN").mkdir(parents=True)
    (pkg / "DEBIAN" / "control").write_text(
        f"Package: {fgdata.PACKAGE}\nVersion: {version}\nArchitecture: all\nMaintainer: t <t@t>\nDescription: t\n")
    out = tmp_path / f"{fgdata.PACKAGE}_x_all.deb"
    subprocess.run(["dpkg-deb", "--build", "-Zgzip", str(pkg), str(out)], check=True, capture_output=True)
    return out


@pytest.mark.skipif(not Path("/usr/bin/dpkg-deb").exists(), reason="dpkg-deb not installed")
def test_other_package_version_is_refused(tmp_path):
    deb = _fake_deb(tmp_path, "1:2020.3.17+dfsg-1")
    with pytest.raises(ValueError, match=r"version 1:2020.3.17\+dfsg-1 is refused"):
        fgdata.ensure_cache(tmp_path / "cache", deb=deb)
    # a cache whose manifest is of another version is refused too, and left as it is
    c = tmp_path / "cache2"
    c.mkdir()
    (c / "manifest.json").write_text(json.dumps({"package": fgdata.PACKAGE, "version": "1:2018.1-1", "files": {}}))
    with pytest.raises(ValueError, match="cache holds flightgear-data-base 1:2018.1-1"):
        fgdata.ensure_cache(c)
    assert (c / "manifest.json").is_file()


def _tiny_package(tmp_path: Path) -> Path:
    """A fake flightgear-data-base of the right version with a tiny tree (one tile, two textures)."""
    from assets.btg import write_btg
    from vsaa.geodesy import ecef_from_geodetic
    pkg = tmp_path / "tiny"
    fg = pkg / "usr/share/games/flightgear"
    (pkg / "DEBIAN").mkdir(parents=True)
    (pkg / "DEBIAN" / "control").write_text(
        f"Package: {fgdata.PACKAGE}\nVersion: {fgdata.VERSION}\nArchitecture: all\nMaintainer: t <t@t>\n"
        "Description: t\n")
    (fg / "Materials/regions").mkdir(parents=True)
    (fg / "Materials/regions/materials.xml").write_text(
        "<PropertyList><region><material><name>Grass</name><texture>Terrain/grass.png</texture>"
        "<xsize>100</xsize><ysize>100</ysize></material><material><name>Rock</name>"
        "<texture>Terrain/rock.png</texture></material></region></PropertyList>")
    tile_dir = fg / "Scenery/Terrain/w160n20/w158n21"
    tile_dir.mkdir(parents=True)
    write_btg(tile_dir / "367557.btg.gz", version=7, center_ecef_m=ecef_from_geodetic(21.31, -157.93, 0.0),
              vertices=[[0, 0, 0], [50, 0, 0], [0, 50, 0]], texcoords=[[0, 0], [0.05, 0], [0, 0.05]],
              groups=[("Grass", [[0, 1, 2]], [[0, 1, 2]])])
    (tile_dir / "367557.stg").write_text("OBJECT_BASE 367557.btg\n")
    (fg / "Textures/Terrain").mkdir(parents=True)
    for name in ("grass.png", "rock.png"):
        (fg / "Textures/Terrain" / name).write_bytes(name.encode() * 100)
    (fg / "Aircraft/c172p/Models").mkdir(parents=True)
    (fg / "Aircraft/c172p/Models/c172p.ac").write_text("AC3Db\n")
    (fg / "Aircraft/c172p/Sounds").mkdir(parents=True)
    (fg / "Aircraft/c172p/Sounds/engine.wav").write_bytes(b"x" * 10)
    out = tmp_path / f"{fgdata.PACKAGE}_tiny_all.deb"
    subprocess.run(["dpkg-deb", "--build", "-Zxz", str(pkg), str(out)], check=True, capture_output=True)
    return out


@pytest.mark.skipif(not Path("/usr/bin/dpkg-deb").exists(), reason="dpkg-deb not installed")
def test_one_pass_subset_manifest_idempotent_and_resumable(tmp_path):
    deb = _tiny_package(tmp_path)
    cache = tmp_path / "cache"
    rep = fgdata.ensure_cache(cache, deb=deb, quiet=True)
    root = fgdata.data_root(cache)
    got = sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())
    # rock.png is defined but no tile uses Rock; the sound is not in the subset
    assert got == ["Aircraft/c172p/Models/c172p.ac", "Materials/regions/materials.xml",
                   "Scenery/Terrain/w160n20/w158n21/367557.btg.gz", "Scenery/Terrain/w160n20/w158n21/367557.stg",
                   "Textures/Terrain/grass.png"]
    assert rep.extracted and rep.n_files == 5
    m = json.loads((cache / "manifest.json").read_text())
    assert m["version"] == fgdata.VERSION and set(m["files"]) == set(got)
    assert fgdata.check_cache(cache) == []
    again = fgdata.ensure_cache(cache, deb=deb, quiet=True)
    assert not again.extracted and not again.downloaded
    # a killed run: manifest gone, a half file left behind -> the next run redoes the pass, no .part remains
    (cache / "manifest.json").unlink()
    (root / "Textures/Terrain/grass.png").write_bytes(b"half")
    (root / "Textures/Terrain/grass.png.part").write_bytes(b"half")
    assert fgdata._quick_problems(cache)
    assert fgdata.ensure_cache(cache, deb=deb, quiet=True).extracted
    assert fgdata.check_cache(cache) == [] and not list(root.rglob("*.part"))
    # a corrupted file is found by --check
    (root / "Textures/Terrain/grass.png").write_bytes(b"grass.png" * 99 + b"xxxxxxxxx")
    assert any("sha256" in p for p in fgdata.check_cache(cache))


def test_flightgear_root_precedence(tmp_path, monkeypatch):
    fake = tmp_path / "fg"
    (fake / "Materials" / "regions").mkdir(parents=True)
    (fake / "Materials" / "regions" / "materials.xml").write_text("<PropertyList/>")
    other = tmp_path / "fg2"
    (other / "Materials" / "regions").mkdir(parents=True)
    (other / "Materials" / "regions" / "materials.xml").write_text("<PropertyList/>")
    monkeypatch.setenv(fgdata.ENV_ROOT, str(fake))
    assert fgdata.flightgear_root() == fake
    assert fgdata.flightgear_root(other) == other              # explicit wins over the environment
    monkeypatch.setenv(fgdata.ENV_ROOT, str(tmp_path / "nothing"))
    with pytest.raises(FileNotFoundError, match="VSAA_FLIGHTGEAR_ROOT.*no Materials/regions/materials.xml"):
        fgdata.flightgear_root()


def test_subset_rules_select_what_the_readers_need():
    r = fgdata._rule
    assert r("Aircraft/c172p/Models/c172p.ac") and r("Aircraft/c172p/c172p.xml")
    assert r("Aircraft/c172p/Models/Liveries/older-liveries/fuselage.KLM.png")
    assert r("Aircraft/c172p/Models/Liveries/D-EEQA/interior.png") is None
    assert r("Aircraft/c172p/Models/Interior/Panel/x.ac") is None and r("Aircraft/c172p/Sounds/a.wav") is None
    assert r("Scenery/Terrain/w160n20/w158n21/PHNL.btg.gz") and r("Scenery/Airports/P/H/N/PHNL.threshold.xml")
    assert r("Scenery/Terrain/w030n60/w022n63/1.btg.gz") is None
    assert r("Textures/Terrain/water.png") == "texture" and r("Aircraft/ufo/ufo.ac") is None


# ----------------------------------------------------------------------------- the real cache

@needs_cache
def test_cache_is_complete_and_a_second_run_does_nothing():
    rep = fgdata.ensure_cache()
    assert not rep.downloaded and not rep.extracted and rep.n_files > 800
    m = json.loads((fgdata.CACHE_ROOT / "manifest.json").read_text())
    assert (m["package"], m["version"], m["licence"]) == (fgdata.PACKAGE, fgdata.VERSION, "GPL-2+")
    assert all(len(v["sha256"]) == 64 for v in m["files"].values())
    assert fgdata.check_cache() == []
    assert not list(ROOT.rglob("*.part")), "no half-written files"
    if not os.environ.get(fgdata.ENV_ROOT):
        assert fgdata.flightgear_root() == ROOT


@needs_cache
def test_btg_reader_parses_every_hawaii_tile_to_the_end():
    from assets.btg import read_btg
    files = sorted((ROOT / "Scenery" / "Terrain").glob("w160n*/*/*.btg.gz"))
    assert len(files) >= 200
    versions, n_tri, n_deg, names = {}, 0, 0, set()
    for f in files:
        t = read_btg(f)   # raises unless every byte is consumed
        versions[t.version] = versions.get(t.version, 0) + 1
        n_tri += t.n_triangles
        n_deg += t.n_dropped_degenerate
        names.update(t.materials)
        assert np.isfinite(t.vertices).all() and np.linalg.norm(t.center_ecef_m) > 6.3e6
        for g in t.groups:
            assert g.vertex_idx.max() < len(t.vertices)
            assert g.texcoord_idx is None or g.texcoord_idx.max() < len(t.texcoords)
    assert set(versions) == {7, 10}
    assert 0.30 < n_deg / (n_tri + n_deg) < 0.45          # SimGear drops ~37-39 % repeated-index triangles
    assert {"Ocean", "Town", "EvergreenForest", "DryCrop"} <= names


@needs_cache
def test_landmarks_phnl_field_and_puu_kaala_summit():
    from assets.fgterrain import airport_location, load_terrain
    lat, lon, elev = airport_location(None, "PHNL")
    assert abs(lat - 21.3187) < 0.01 and abs(lon + 157.9225) < 0.01
    # published PHNL field elevation: 13 ft = 3.96 m; the tile's runway surface within 1.5 m
    assert abs(elev - 3.96) < 1.5
    # Puu Kaala (Oahu's summit), published 1220 m (4003 ft) at 21.5069 N, 158.1428 W: the tile's highest
    # point within 1.5 km within 20 m (3 arc-second posts, irregular mesh)
    t = load_terrain(None, 21.5069, -158.1428, 2000.0)
    v = np.concatenate([p.vertices_ned_m for p in t.parts])
    near = v[np.hypot(v[:, 0], v[:, 1]) < 1500.0]
    top = near[np.argmin(near[:, 2])]
    _, _, h_top = t.ltp.geodetic_from_ned(top)
    assert abs(h_top - 1220.0) < 20.0
    hit = t.elevation_m(21.5069, -158.1428)
    assert hit.ok and 1150.0 < hit.elevation_m < 1240.0
    # the NED lookup below the origin agrees with the geodetic one there
    g = t.ground_down_m(0.0, 0.0)
    assert g.ok and abs(-g.down_m - hit.elevation_m) < 0.5
    with pytest.raises(ValueError, match="outside the loaded tiles"):
        t.ground_down_m(90000.0, 0.0)
    # the vectorised lookup agrees with the single one, and flags points outside
    rng = np.random.default_rng(3)
    ne = rng.uniform(-1500.0, 1500.0, (40, 2))
    down, ok = t.ground_down_m_many(np.append(ne[:, 0], 90000.0), np.append(ne[:, 1], 0.0))
    assert ok[:-1].all() and not ok[-1] and down[-1] == 0.0
    single = np.array([t.ground_down_m(a, b).down_m for a, b in ne])
    assert np.abs(down[:-1] - single).max() < 1e-6
    assert not t.ground_down_m(90000.0, 0.0, strict=False).ok


@needs_cache
def test_honolulu_terrain_has_airport_tile_and_textured_parts():
    from assets.fgterrain import load_terrain
    t = load_terrain(None, 21.3187, -157.9225, 6000.0)
    assert any(p.name == "PHNL.btg.gz" for p in t.tiles)
    assert t.unresolved == {}
    by = {p.landclass: p for p in t.parts}
    assert {"Ocean", "Town", "Airport", "pa_centerline"} <= set(by)   # pa_*: PHNL.btg.gz runway markings
    for p in t.parts:
        assert p.texture.is_file(), p.texture
        assert p.triangles.max() < len(p.vertices_ned_m) and p.uv.shape == (len(p.triangles), 3, 2)
    town = by["Town"]
    assert town.size_m[0] > 0
    # near the origin the ground is near z = 0 (PHNL is at 4 m MSL, origin at h0 = 0)
    assert abs(t.ground_down_m(0.0, 0.0).down_m + 4.0) < 2.0


@needs_cache
def test_materials_for_honolulu():
    from assets.fgmaterials import resolve
    r = resolve(ROOT, 21.3187, -157.9225, "summer")
    for lc in ("DryCrop", "Town", "EvergreenForest", "Ocean", "Grass", "Scrub", "pc_taxiway", "pa_0l"):
        assert r[lc].texture_path.is_file(), (lc, r[lc].texture_path)
    assert r["EvergreenForest"].region == "Hawaii" and "hawaii" in r["EvergreenForest"].texture_path.name
    assert r["Scrub"].region == "Oahu"                         # the later, smaller region wins
    assert r["Ocean"].xsize_m == 400.0                         # via the include of base/water.xml
    assert resolve(ROOT, 64.0, -22.0, "summer")["EvergreenForest"].region != "Hawaii"
    import xml.etree.ElementTree as ET
    regions = ET.parse(ROOT / "Materials/regions/materials.xml").getroot().findall("region")
    assert len(regions) == 71                                 # global, summer, winter + 68 regional files


@needs_cache
def test_c172p_axes_tips_and_kept_exterior():
    from assets.c172p import load_c172p, wingtip_caps_body_m
    from vsaa.aircraft import C172P
    m = load_c172p()
    assert len(m.kept_objects) == 95 and 29_000 < m.n_triangles < 31_000
    rules = {r for _, r, _ in m.dropped}
    assert {"interior", "invisible", "fairing", "fast-prop", "light-effect"} <= rules
    parts = {p.name: p.vertices_body_m for p in m.parts}
    # nose ahead (+x), left wing at -y, wheels below (+z)
    assert parts["Spinner"][:, 0].min() > 1.5 and parts["rudder_1"][:, 0].max() < -4.0
    assert parts["wing_left"][:, 1].max() < 0 < parts["wing_right"][:, 1].min()
    wheels = np.concatenate([parts["LeftWheel"], parts["RightWheel"], parts["NoseWheel"]])
    assert wheels[:, 2].min() > 0.9 and parts["wing_center"][:, 2].max() < 0
    assert parts["LeftWheel"][:, 1].mean() < 0
    caps = wingtip_caps_body_m(m)
    assert caps["span_m"] == pytest.approx(11.272, abs=0.002)
    assert np.all((caps["cap_y_range_m"] > 5.62) & (caps["cap_y_range_m"] < 5.637))
    assert np.allclose(caps["chord_m"], 1.09, atol=0.03)
    # the constant in vsaa.aircraft is the mesh's tip caps (1 mm), mirrored: tip line along body y
    assert np.abs(C172P.wingtips_body_m() - caps["tips_body_m"]).max() < 1e-3
    tips = C172P.wingtips_body_m()
    assert tips[0, 0] == tips[1, 0] and tips[0, 2] == tips[1, 2] and tips[0, 1] == -tips[1, 1]
    assert C172P.wingspan_m == pytest.approx(caps["span_m"], abs=1e-3)
    v = m.all_vertices_body_m()
    assert abs(np.ptp(v[:, 0]) / np.cos(np.radians(3.0)) - C172P.length_m) < 0.08
    for p in m.parts:
        assert p.texture is None or p.texture.is_file()
        assert p.triangles.max() < len(p.vertices_body_m)


@needs_cache
def test_c172p_liveries():
    from assets.c172p import LIVERIES, livery_textures, load_c172p, read_liveries
    assert len(LIVERIES) == 19 and read_liveries(ROOT) == LIVERIES
    for name in LIVERIES:
        assert all(p.is_file() for p in livery_textures(ROOT, name).values()), name
    a = load_c172p(livery="default")
    b = a.with_livery(ROOT, "KLM")
    assert {p.texture.name for p in b.parts if p.slot == "fuselage"} == {"fuselage.KLM.png"}
    assert np.array_equal(a.parts[0].vertices_body_m, b.parts[0].vertices_body_m)
    assert any(p.normal_map is not None and p.normal_map.name == "wing-normal.png" for p in a.parts)
    with pytest.raises(ValueError, match="livery: 'nope'"):
        load_c172p(livery="nope")


@needs_cache
def test_terrain_view_cache_gives_the_same_mesh():
    from assets.fgterrain import load_terrain
    a = load_terrain(None, 21.40, -157.75, 1500.0, use_cache=False)
    b = load_terrain(None, 21.40, -157.75, 1500.0)      # builds (or reads) the view cache
    c = load_terrain(None, 21.40, -157.75, 1500.0)      # reads it
    for x in (b, c):
        assert [p.landclass for p in x.parts] == [p.landclass for p in a.parts]
        assert [p.texture for p in x.parts] == [p.texture for p in a.parts]
        for p, q in zip(a.parts, x.parts):
            assert np.array_equal(p.vertices_ned_m, q.vertices_ned_m) and np.array_equal(p.triangles, q.triangles)
            assert np.array_equal(p.uv, q.uv)
    assert c.ground_down_m(0.0, 0.0).down_m == a.ground_down_m(0.0, 0.0).down_m


@needs_cache
def test_a_truncated_real_tile_gives_a_one_line_error(tmp_path):
    import gzip

    from assets.btg import read_btg
    src = ROOT / "Scenery/Terrain/w160n20/w158n21/PHNL.btg.gz"
    data = gzip.decompress(src.read_bytes())
    bad = tmp_path / "PHNL.btg.gz"
    bad.write_bytes(gzip.compress(data[: len(data) // 2]))
    with pytest.raises(ValueError) as e:
        read_btg(bad)
    msg = str(e.value)
    assert "\n" not in msg and str(bad) in msg and "offset" in msg and "truncated" in msg


@needs_cache
def test_every_hawaii_bucket_resolves_to_extracted_textures():
    # the one-pass extraction picked the textures from the tiles' landclasses: none may be missing
    from assets.btg import read_btg
    from assets.fgmaterials import resolve
    from assets.fgterrain import buckets
    from vsaa.geodesy import geodetic_from_ecef
    bs = buckets(ROOT)
    assert len(bs) > 100 and any(len(b.files) > 1 for b in bs)      # airport tiles listed in the .stg files
    missing = set()
    for b in bs[::5]:
        tile = read_btg(b.files[0])
        lat, lon, _ = geodetic_from_ecef(tile.center_ecef_m)
        assert b.lat0_deg <= lat <= b.lat0_deg + b.height_deg and b.lon0_deg <= lon <= b.lon0_deg + b.width_deg
        for season in ("summer", "winter"):
            r = resolve(ROOT, lat, lon, season, landclasses=tile.materials)
            missing |= {(lc, season) for lc in tile.materials if lc not in r or not r[lc].exists}
    assert not missing
