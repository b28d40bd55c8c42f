"""The FlightGear readers on tiny hand-made files (no cache needed): AC3D, BTG, materials."""

import gzip
import textwrap

import numpy as np
import pytest

from assets.ac3d import read_ac, walk
from assets.btg import read_btg, write_btg
from assets.fgmaterials import resolve

AC = textwrap.dedent('''\
    AC3Db
    MATERIAL "red" rgb 1 0 0  amb 0.2 0.2 0.2  emis 0 0 0  spec 0.5 0.5 0.5  shi 10 trans 0
    MATERIAL "glass" rgb 0.5 0.5 0.5  amb 0.2 0.2 0.2  emis 0 0 0  spec 1 1 1  shi 64 trans 0.8
    OBJECT world
    kids 1
    OBJECT group
    name "grp"
    loc 10 0 0
    kids 1
    OBJECT poly
    name "quad"
    data 5
    hello
    texture "skin.png"
    texrep 2 2
    texoff 0.5 0
    crease 45.000000
    loc 0 1 0
    numvert 5
    0 0 0
    1 0 0
    1 1 0
    0 1 0
    0 0 1
    numsurf 3
    SURF 0x30
    mat 0
    refs 4
    0 0 0
    1 1 0
    2 1 1
    3 0 1
    SURF 0x02
    mat 1
    refs 2
    0 0 0
    4 0 0
    SURF 0x00
    mat 1
    refs 3
    0 0 0
    1 1 0
    4 0 1
    kids 0
    ''')


def test_ac_parses_materials_tree_and_fan_triangulates(tmp_path):
    p = tmp_path / "m.ac"
    p.write_text(AC)
    m = read_ac(p)
    assert [x.name for x in m.materials] == ["red", "glass"]
    assert m.materials[1].trans == pytest.approx(0.8) and m.materials[0].rgb == (1.0, 0.0, 0.0)
    quad = m.world.kids[0].kids[0]
    assert (quad.name, quad.type, quad.texture, quad.crease, quad.data) == ("quad", "poly", "skin.png", 45.0, "hello")
    # quad -> 2 fan triangles (0,1,2), (0,2,3); the line surface is dropped; the triangle kept
    assert quad.triangles.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 4]]
    assert quad.n_line_surfaces == 1
    assert quad.material.tolist() == [0, 0, 1]
    assert quad.smooth.tolist() == [True, True, False] and quad.twosided.tolist() == [True, True, False]
    assert quad.uv.shape == (3, 3, 2) and quad.uv[1, 2].tolist() == [0.0, 1.0]
    assert np.allclose(quad.uv_applied()[0, 1], [0.5 + 2 * 1, 0.0])
    # accumulated transforms: group loc (10,0,0) + quad loc (0,1,0)
    mats = {o.name: t for o, t in walk(m)}
    assert np.allclose(mats["quad"][:3, 3], [10.0, 1.0, 0.0])
    assert len(m.objects()) == 3


def test_ac_rot_is_applied_as_rot_at_p_plus_loc(tmp_path):
    # rot read row by row: 90 deg about z maps x -> y (as OpenSceneGraph and Blender read it)
    p = tmp_path / "r.ac"
    p.write_text(AC.replace('name "grp"\nloc 10 0 0', 'name "grp"\nrot 0 -1 0 1 0 0 0 0 1\nloc 10 0 0'))
    m = read_ac(p)
    t = {o.name: tf for o, tf in walk(m)}["quad"]
    vx = t @ np.array([1.0, 0.0, 0.0, 1.0])        # quad vertex (1, 0, 0) in the model frame
    # (1,0,0) + quad loc (0,1,0) = (1,1,0); rotated 90 deg about z -> (-1,1,0); + group loc (10,0,0)
    assert np.allclose(vx[:3], [9.0, 1.0, 0.0])


@pytest.mark.parametrize("cut_at, what", [(-5, "refs"), (-60, "line"), (200, "line")])
def test_ac_truncated_gives_one_line_error_with_file_and_line(tmp_path, cut_at, what):
    p = tmp_path / "cut.ac"
    p.write_text(AC[:cut_at])
    with pytest.raises(ValueError) as e:
        read_ac(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and "line " in msg and "expected" in msg


def test_ac_bad_number_names_the_line(tmp_path):
    p = tmp_path / "bad.ac"
    p.write_text(AC.replace("1 1 0\n3 0 1", "1 x 0\n3 0 1", 1).replace("1 1 0\n0 1 0", "1 oops 0\n0 1 0"))
    with pytest.raises(ValueError, match=r"bad\.ac: line 2[0-9]: expected 3 numbers"):
        read_ac(p)
    q = tmp_path / "nohdr.ac"
    q.write_text("hello\n")
    with pytest.raises(ValueError, match="line 1: expected the header"):
        read_ac(q)


def _tile(tmp_path, version, name="t.btg.gz", per_element=True):
    verts = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [100, 100, 0]], float)
    tcs = np.array([[0, 0], [0.1, 0], [0, 0.1], [0.1, 0.1]], float)
    groups = [("Grass", [[0, 1, 2], [1, 3, 2], [1, 1, 2]], [[0, 1, 2], [1, 3, 2], [1, 1, 2]]),
              ("Town", [[0, 1, 3]], [[0, 1, 3]])]
    return write_btg(tmp_path / name, version=version, center_ecef_m=[-5.5e6, -2.2e6, 2.3e6], vertices=verts,
                     texcoords=tcs, groups=groups, normals=[[0, 0, 1]] * 4, one_triangle_per_element=per_element)


@pytest.mark.parametrize("version", [7, 10])
@pytest.mark.parametrize("per_element", [True, False])
def test_btg_versions_groups_and_degenerates(tmp_path, version, per_element):
    t = read_btg(_tile(tmp_path, version, per_element=per_element))
    assert t.version == version
    assert np.allclose(t.center_ecef_m, [-5.5e6, -2.2e6, 2.3e6])
    assert t.vertices.dtype == np.float32 and t.vertices.shape == (4, 3)
    assert t.materials == ["Grass", "Town"]
    g = t.groups[0]
    assert g.vertex_idx.tolist() == [[0, 1, 2], [1, 3, 2]]       # the degenerate (1,1,2) is dropped
    assert g.texcoord_idx.tolist() == [[0, 1, 2], [1, 3, 2]]
    assert t.n_dropped_degenerate == 1 and t.n_triangles == 3
    assert np.allclose(t.vertices_ecef_m()[1], [-5.5e6 + 100, -2.2e6, 2.3e6])
    assert t.vertices_ecef_m().dtype == np.float64
    assert np.allclose(t.normals, [[0, 0, 1]] * 4, atol=0.01)
    assert np.allclose(t.texcoords[3], [0.1, 0.1])


def test_btg_uncompressed_reads_too(tmp_path):
    t = read_btg(_tile(tmp_path, 7, name="t.btg"))
    assert t.n_triangles == 3


@pytest.mark.parametrize("version", [7, 10])
def test_btg_truncated_gives_one_line_error_with_offset(tmp_path, version):
    src = _tile(tmp_path, version)
    data = gzip.decompress(src.read_bytes())
    for cut in (len(data) - 3, 30, 5):
        bad = tmp_path / f"cut{cut}.btg.gz"
        bad.write_bytes(gzip.compress(data[:cut]))
        with pytest.raises(ValueError) as e:
            read_btg(bad)
        msg = str(e.value)
        assert "\n" not in msg and str(bad) in msg and "offset" in msg and "expected" in msg
    # a cut gzip stream (not just cut content)
    raw = src.read_bytes()
    bad = tmp_path / "cutgz.btg.gz"
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="cutgz.btg.gz: corrupt or truncated gzip"):
        read_btg(bad)


def test_btg_bad_magic_and_trailing_bytes(tmp_path):
    src = _tile(tmp_path, 10)
    data = gzip.decompress(src.read_bytes())
    bad = tmp_path / "magic.btg.gz"
    bad.write_bytes(gzip.compress(data[:2] + b"XX" + data[4:]))
    with pytest.raises(ValueError, match="offset 0.*magic"):
        read_btg(bad)
    extra = tmp_path / "extra.btg.gz"
    extra.write_bytes(gzip.compress(data + b"\0\0"))
    with pytest.raises(ValueError, match="2 trailing bytes"):
        read_btg(extra)


def _materials_tree(root):
    (root / "Materials/regions").mkdir(parents=True)
    (root / "Materials/base").mkdir(parents=True)
    (root / "Materials/regions/materials.xml").write_text(
        '<PropertyList><region include="Materials/regions/global.xml"/>'
        '<region include="Materials/regions/island.xml"/></PropertyList>')
    (root / "Materials/base/water.xml").write_text("<PropertyList><xsize>400</xsize><ysize>400</ysize></PropertyList>")
    (root / "Materials/regions/global.xml").write_text(
        "<PropertyList><name>Global</name>"
        "<material><name>DryCrop</name><name>Town</name><texture>Terrain/crop.png</texture>"
        "<xsize>2000</xsize><ysize>1000</ysize></material>"
        '<material include="Materials/base/water.xml"><name>Ocean</name><texture>Terrain/water.png</texture></material>'
        "<material><name>pa_taxiway</name><texture>Runway/pa_taxiway.png</texture></material>"
        "</PropertyList>")
    (root / "Materials/regions/island.xml").write_text(
        "<PropertyList><name>Island</name><area><lon1>-158.5</lon1><lon2>-157.5</lon2><lat1>21</lat1>"
        "<lat2>22-</lat2></area><condition><equals><property>sim/startup/season</property><value>summer</value>"
        "</equals></condition>"
        "<material><name>Town</name><texture-set><texture>Terrain/town-island.png</texture>"
        '<texture n="11">Terrain/x.png</texture></texture-set><xsize>1024</xsize><ysize>1024</ysize></material>'
        "</PropertyList>")


def test_materials_last_matching_entry_wins_areas_seasons_includes(tmp_path):
    _materials_tree(tmp_path)
    inside = resolve(tmp_path, 21.3, -157.9, "summer")
    assert inside["Town"].texture_path == tmp_path / "Textures/Terrain/town-island.png"
    assert (inside["Town"].xsize_m, inside["Town"].region) == (1024.0, "Island")
    assert inside["DryCrop"].texture_path.name == "crop.png" and inside["DryCrop"].ysize_m == 1000.0
    assert inside["Ocean"].xsize_m == 400.0                      # from the included water.xml
    assert inside["Ocean"].uv_scale() == (2.5, 2.5)
    assert inside["pa_taxiway"].xsize_m == 0.0 and inside["pa_taxiway"].uv_scale() == (1.0, 1.0)
    assert resolve(tmp_path, 21.3, -157.9, "winter")["Town"].texture_path.name == "crop.png"   # condition
    assert resolve(tmp_path, 30.0, -157.9, "summer")["Town"].texture_path.name == "crop.png"   # outside area
    with pytest.raises(ValueError, match="season"):
        resolve(tmp_path, 21.3, -157.9, "autumn")


def test_materials_malformed_xml_names_file_and_line(tmp_path):
    _materials_tree(tmp_path)
    (tmp_path / "Materials/regions/island.xml").write_text("<PropertyList>\n<material>\n</PropertyList>")
    from assets.fgmaterials import load_material_defs
    load_material_defs.cache_clear()
    with pytest.raises(ValueError, match=r"island\.xml: line 3"):
        resolve(tmp_path, 21.3, -157.9)


def test_npz_records_round_trip_with_none_and_atomic_name(tmp_path):
    from assets.npzcache import load_records, save_records
    recs = [{"a": np.arange(6).reshape(3, 2), "b": None}, {"a": np.zeros((0, 2), int), "b": np.ones(4)},
            {"a": np.ones((2, 2), int), "b": np.arange(2.0)}]
    p = tmp_path / "c.npz"
    assert save_records(p, {"k": [1, 2]}, recs)
    assert not list(tmp_path.glob("*.part*"))
    meta, back = load_records(p)
    assert meta == {"k": [1, 2]} and len(back) == 3
    assert back[0]["b"] is None and np.array_equal(back[0]["a"], recs[0]["a"])
    assert back[1]["a"].shape == (0, 2) and np.array_equal(back[2]["b"], [0.0, 1.0])
    good = p.read_bytes()
    for bad in (b"not a zip", good[: len(good) // 2]):
        p.write_bytes(bad)
        with pytest.raises((OSError, ValueError)):
            load_records(p)
