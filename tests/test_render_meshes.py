"""The attribute-array mesh builder writes the mesh the RNA builder with ``validate()`` wrote (issue 15 item 3).

``render.meshes.mesh_from_triangles`` skips ``Mesh.validate()`` when ``triangle_defects`` finds nothing to
repair and writes positions, corners, UVs and material indices straight into the attribute arrays. These
tests build the same triangles with the former builder (per-element RNA properties, then ``update`` and
``validate``, kept as ``render.meshes.mesh_from_triangles_reference``) and compare every array Blender holds, on the FlightGear terrain
of the 752x480 flyover (400k triangles, from the parse caches) and on meshes with defects. Where the
triangles repeat (one pair in the flyover's terrain, with different UVs), ``validate()`` kept either copy
depending on the process; the new builder keeps the first, and the tests accept either for the old one.
"""

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from render.meshes import mesh_from_triangles, triangle_defects
from render.meshes import mesh_from_triangles_reference as _rna_builder

pytestmark = pytest.mark.render

ROOT = Path(__file__).parent.parent


def _arrays(me) -> dict:
    def get(coll, attr, dtype, width):
        a = np.empty(len(coll) * width, dtype)
        coll.foreach_get(attr, a)
        return a

    out = {"counts": (len(me.vertices), len(me.edges), len(me.loops), len(me.polygons)),
           "co": get(me.vertices, "co", np.float32, 3), "vertex_index": get(me.loops, "vertex_index", np.int32, 1),
           "edge_index": get(me.loops, "edge_index", np.int32, 1), "edges": get(me.edges, "vertices", np.int32, 2),
           "loop_start": get(me.polygons, "loop_start", np.int32, 1),
           "loop_total": get(me.polygons, "loop_total", np.int32, 1),
           "material_index": get(me.polygons, "material_index", np.int32, 1),
           "use_smooth": get(me.polygons, "use_smooth", bool, 1),
           "uv_layers": [layer.name for layer in me.uv_layers],
           "attributes": sorted((a.name, a.domain, a.data_type) for a in me.attributes)}
    for layer in me.uv_layers:
        out[f"uv:{layer.name}"] = get(layer.data, "uv", np.float32, 2)
    return out


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], np.ndarray):
            assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
            assert np.array_equal(a[k], b[k]), (k, np.flatnonzero(a[k] != b[k])[:10])
        else:
            assert a[k] == b[k], k


def _faces(a, material=True) -> np.ndarray:
    """Per face: its 3 vertices, 3 UVs (and material) as one row; rows sorted (the faces as a multiset)."""
    cols = [a["vertex_index"].reshape(-1, 3).astype(np.float64)]
    if material:
        cols.append(a["material_index"][:, None].astype(np.float64))
    if "uv:uv" in a:
        cols.append(a["uv:uv"].reshape(-1, 6).astype(np.float64))
    rows = np.concatenate(cols, axis=1)
    return rows[np.lexsort(rows.T[::-1])]


def _assert_same_up_to_duplicate_choice(fast, raw_ref, clean_ref, other_choice, material=True):
    """``validate()`` removes one of two faces on the same vertices, and which one varies between processes
    (seen on the FlightGear terrain: Blender 5.0 sorts the faces in parallel). The fast mesh keeps the first:
    it equals the RNA builder on the arrays without the later copy (``clean_ref``); the RNA builder on the
    raw arrays (``raw_ref``) has the faces of ``clean_ref`` or of ``other_choice`` (the other copy kept)."""
    _assert_same(fast, clean_ref)
    assert fast["counts"] == raw_ref["counts"]
    raw = _faces(raw_ref, material)
    assert np.array_equal(raw, _faces(clean_ref, material)) or np.array_equal(raw, _faces(other_choice, material))


def _grid(n=12):
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    verts = np.column_stack([x.ravel(), y.ravel(), np.sin(x.ravel() / 3.0)])
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    tris = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return verts, tris, verts[tris][..., :2] / 5.0, (np.arange(len(tris)) % 3).astype(np.int32)


def test_clean_mesh_equals_the_validated_rna_mesh():
    verts, tris, uv, mids = _grid()
    assert not any(triangle_defects(verts, tris).values())
    fast = mesh_from_triangles("fast", verts, tris, uv=uv, material_ids=mids)
    ref = _rna_builder("ref", verts, tris, uv=uv, material_ids=mids)
    _assert_same(_arrays(fast), _arrays(ref))
    assert fast.validate(clean_customdata=False) is False  # nothing left to repair


@pytest.mark.parametrize("defect", ["degenerate", "duplicate", "reversed", "nonfinite"])
def test_defects_are_counted_and_repaired_like_validate(defect):
    verts, tris, uv, mids = _grid(6)
    if defect == "degenerate":
        tris = np.concatenate([tris, [[3, 3, 4]]])
    elif defect == "duplicate":
        tris = np.concatenate([tris[:9], tris[[5]], tris[9:]])  # as in the FlightGear terrain
    elif defect == "reversed":
        tris = np.concatenate([tris, tris[[5]][:, ::-1]])  # the same vertex set, reversed winding
    else:
        verts = verts.copy()
        verts[7, 2] = np.nan
    uv = verts[tris][..., :2] / 5.0
    mids = (np.arange(len(tris)) % 3).astype(np.int32)
    d = triangle_defects(verts, tris)
    drop = np.zeros(len(tris), bool)
    if defect == "degenerate":
        drop[-1] = True
    elif defect == "duplicate":
        drop[9] = True
    key = {"degenerate": "degenerate_triangles", "duplicate": "repeated_triangles", "reversed": "reversed_duplicates",
           "nonfinite": "nonfinite_vertices"}[defect]
    assert d[key] == (2 if defect == "reversed" else 1) and sum(d.values()) == d[key]
    uv = np.nan_to_num(uv)
    fast = mesh_from_triangles("fast", verts, tris, uv=uv, material_ids=mids)
    ref = _rna_builder("ref", verts, tris, uv=uv, material_ids=mids)
    if defect == "duplicate":  # the two copies carry their own UVs and materials: make them equal, as in FlightGear
        mids[9] = mids[5]
        uv[9] = uv[5]
        fast = mesh_from_triangles("fast", verts, tris, uv=uv, material_ids=mids)
        ref = _rna_builder("ref", verts, tris, uv=uv, material_ids=mids)
        clean = _rna_builder("clean", verts, tris[~drop], uv=uv[~drop], material_ids=mids[~drop])
        other = np.ones(len(tris), bool)
        other[5] = False
        alt = _rna_builder("alt", verts, tris[other], uv=uv[other], material_ids=mids[other])
        _assert_same_up_to_duplicate_choice(_arrays(fast), _arrays(ref), _arrays(clean), _arrays(alt))
    else:
        _assert_same(_arrays(fast), _arrays(ref))


def test_builder_rejects_bad_arrays():
    verts, tris, uv, mids = _grid(4)
    with pytest.raises(ValueError, match="verts"):
        mesh_from_triangles("bad", verts[:, :2], tris)
    with pytest.raises(ValueError, match="tris"):
        mesh_from_triangles("bad", verts, tris + 100)
    with pytest.raises(ValueError, match="uv"):
        mesh_from_triangles("bad", verts, tris, uv=uv[:-1])
    with pytest.raises(ValueError, match="material_ids"):
        mesh_from_triangles("bad", verts, tris, material_ids=mids[:-1])


def test_flightgear_terrain_mesh_is_unchanged():
    """The flyover's 400k-triangle terrain: counts, coordinates, corners, edges, UVs, materials equal."""
    from assets.fgdata import flightgear_root
    from assets.fgterrain import load_terrain
    from render.clearance import path_points_ned
    from render.terrain_fg import add_fg_terrain
    from vsaa.scenario import load_scenario, plan_frames

    try:
        root = flightgear_root()
    except (FileNotFoundError, ValueError) as e:
        pytest.skip(f"FlightGear data not installed: {e}")
    sc = load_scenario(ROOT / "datasets/flyover-sinusoidal.toml")
    plan = plan_frames(sc)
    lat0, lon0 = sc.scene_origin_latlon()
    pts = path_points_ned(plan)
    reach = float(np.hypot(pts[:, 0], pts[:, 1]).max()) + sc.scene.scenery_radius_m
    terrain = load_terrain(root, lat0, lon0, reach, sc.scene.season, h0_m=sc.scene_origin_elevation_m())
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    anchors, info = add_fg_terrain(scene, terrain, sc.scene_origin_elevation_m())
    fast = anchors[0].obj.data
    assert len(fast.polygons) > 100_000

    # the reference: the same arrays add_fg_terrain concatenates, through the former builder
    verts, tris, uvs, mids, off = [], [], [], [], 0
    mat_names = [m.name for m in fast.materials]
    for part in terrain.parts:
        t = np.asarray(part.triangles, np.int64)
        if not len(t):
            continue
        v = np.asarray(part.vertices_ned_m, np.float64)
        verts.append(np.column_stack([v[:, 1], v[:, 0], -v[:, 2]]))
        tris.append(t + off)
        uvs.append(np.asarray(part.uv, np.float64))
        mids.append(np.full(len(t), mat_names.index(f"fg_{part.landclass}"[:60]), np.int32))
        off += len(v)
    verts, tris, uvs, mids = np.concatenate(verts), np.concatenate(tris), np.concatenate(uvs), np.concatenate(mids)
    d = triangle_defects(verts, tris)
    assert d == {"nonfinite_vertices": 0, "degenerate_triangles": 0, "repeated_triangles": d["repeated_triangles"],
                 "reversed_duplicates": 0}
    assert info["n_triangles"] == len(tris) == len(fast.polygons) + d["repeated_triangles"]
    # the repeated triangles of the terrain (one, with the same corners but not the same UVs as its first copy)
    s = np.sort(tris, axis=1)
    key = [tuple(r) for r in s]
    first = {}
    for i, k in enumerate(key):
        first.setdefault(k, i)
    rep = np.array([i for i, k in enumerate(key) if first[k] != i], int)
    assert len(rep) == d["repeated_triangles"]
    assert all(np.array_equal(tris[i], tris[first[key[i]]]) for i in rep)

    def rna(name, t, u, mi):  # the former builder with the indices set before validate(), as they must be
        me = _rna_builder(name, verts, t, uv=u, material_ids=mi)
        for m in fast.materials:
            me.materials.append(m)
        me.update()
        return _arrays(me)

    keep = np.ones(len(tris), bool)
    keep[rep] = False
    other = np.ones(len(tris), bool)
    other[[first[key[i]] for i in rep]] = False
    a = _arrays(fast)
    assert a["counts"][0] == len(verts) and a["counts"][3] == len(tris) - d["repeated_triangles"]
    # every face keeps its own landclass: add_fg_terrain once set the len(tris) indices on the faces left,
    # which shifted every face after the dropped copy onto its predecessor's material
    _assert_same_up_to_duplicate_choice(a, rna("terrain_raw", tris, uvs, mids),
                                        rna("terrain_clean", tris[keep], uvs[keep], mids[keep]),
                                        rna("terrain_other", tris[other], uvs[other], mids[other]))
    assert np.array_equal(a["co"].reshape(-1, 3), verts.astype(np.float32))
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_face_values_stay_with_their_faces_through_the_repairs():
    """Material indices and ``face_floats`` are dropped with their triangles, by the numpy repairs (a
    repeat) and by ``validate()`` (a reversed duplicate): no value moves onto a neighbour's face."""
    verts, tris, _, _ = _grid(6)
    tris = np.concatenate([tris[:9], tris[[5]], tris[9:20], tris[[3]][:, ::-1], tris[20:]])
    mids = np.arange(len(tris), dtype=np.int32) % 7
    vals = np.arange(len(tris), dtype=np.float64) * 0.5
    me = mesh_from_triangles("faces", verts, tris, material_ids=mids, face_floats={"v": vals})
    assert len(me.polygons) == len(tris) - 2
    fv = np.empty(len(me.polygons) * 3, np.int32)
    me.polygons.foreach_get("vertices", fv)
    mi = np.empty(len(me.polygons), np.int32)
    me.polygons.foreach_get("material_index", mi)
    got = np.empty(len(me.polygons), np.float32)
    me.attributes["v"].data.foreach_get("value", got)
    by_vertices = {}
    for t, m, v in zip(np.sort(tris, axis=1), mids, vals):
        by_vertices.setdefault(tuple(t), set()).add((int(m), float(v)))
    for t, m, v in zip(np.sort(fv.reshape(-1, 3), axis=1), mi, got):
        assert (int(m), float(v)) in by_vertices[tuple(t)]
    with pytest.raises(ValueError, match="face_floats"):
        mesh_from_triangles("bad", verts, tris, face_floats={"v": vals[:-1]})
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_c172p_faces_keep_their_materials():
    """FlightGear's Cessna has 6 pairs of reversed duplicate triangles that ``validate()`` thins out; every
    face left must carry the material slot of its own part (49 faces once carried a neighbour's)."""
    from assets.c172p import load_c172p
    from assets.fgdata import flightgear_root
    from render.intruder import _material_key, add_c172p

    try:
        flightgear_root()
    except (FileNotFoundError, ValueError) as e:
        pytest.skip(f"FlightGear data not installed: {e}")
    mesh = load_c172p()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    me = add_c172p(bpy.context.scene, mesh).data
    parts = [p for p in mesh.parts if len(p.triangles)]
    slots, tris, mids, off = {}, [], [], 0
    for p in parts:
        slots.setdefault(_material_key(p), len(slots))
        tris.append(np.asarray(p.triangles, np.int64) + off)
        mids.append(np.full(len(p.triangles), slots[_material_key(p)]))
        off += len(p.vertices_body_m)
    tris, mids = np.concatenate(tris), np.concatenate(mids)
    assert triangle_defects(np.zeros((off, 3)), tris)["reversed_duplicates"] > 0  # the case this guards
    n = len(me.polygons)
    fv = np.empty(n * 3, np.int32)
    me.polygons.foreach_get("vertices", fv)
    mi = np.empty(n, np.int32)
    me.polygons.foreach_get("material_index", mi)
    allowed = {}
    for t, m in zip(np.sort(tris, axis=1), mids):
        allowed.setdefault(tuple(t), set()).add(int(m))
    wrong = sum(int(m) not in allowed[tuple(t)] for t, m in zip(np.sort(fv.reshape(-1, 3), axis=1), mi))
    assert n < len(tris) and wrong == 0
    assert "vsaa_crease_rad" not in me.attributes  # carried through the repairs, then removed
    bpy.ops.wm.read_factory_settings(use_empty=True)
