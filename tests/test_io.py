"""Shape-model readers: trimesh formats, PDS plate files, Gaskell ICQ grids, units checks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from hopopt import Body, bodies
from hopopt.io.shapes import ShapeFormatError, icq_cube_grid, read_shape, write_icq, write_shape


def _same_facets(v, f, mesh, atol):
    """True if (v, f) has the facets of ``mesh`` with the same orientation (vertices matched within atol)."""
    from scipy.spatial import cKDTree

    d, idx = cKDTree(mesh.vertices).query(v)
    assert d.max() <= atol, d.max()

    def canon(faces):
        faces = np.asarray(faces)
        k = faces.argmin(axis=1)
        return {tuple(np.roll(t, -j)) for t, j in zip(faces, k, strict=True)}

    return canon(idx[f]) == canon(mesh.faces)


MESHES = {
    "cube": lambda: trimesh.creation.box(extents=(100.0, 200.0, 300.0)),
    "icosphere": lambda: trimesh.creation.icosphere(subdivisions=2, radius=150.0),
}


# ------------------------------------------------------------------------------------ round trips
@pytest.mark.parametrize("fmt", ["obj", "ply", "stl", "off", "tab", "plate"])
@pytest.mark.parametrize("shape", sorted(MESHES))
def test_round_trip(tmp_path, fmt, shape):
    mesh = MESHES[shape]()
    ext = "tab" if fmt == "plate" else fmt
    path = write_shape(tmp_path / f"{shape}.{ext}", mesh.vertices, mesh.faces, fmt=fmt)
    v, f = read_shape(path)
    assert f.dtype == np.int64 and v.shape[1] == 3
    assert len(f) == len(mesh.faces)
    assert len(v) == len(mesh.vertices)  # shared vertices (STL: merged on reading)
    atol = 1e-4 if fmt in ("ply", "stl") else 1e-9  # binary PLY/STL store float32
    assert _same_facets(v, f, mesh, atol)  # same facets, same orientation
    b = Body.from_file(path, density=2000.0, rotation_period=3600.0)
    assert b.volume == pytest.approx(mesh.volume, rel=1e-6)
    assert b.name == shape


def test_pds_vf_text_by_hand(tmp_path):
    p = tmp_path / "tetra.tab"
    p.write_text("# a tetrahedron\n\nv 0 0 0\nv 100 0 0\nv 0 100 0\nv 0 0 100\n"
                 "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    v, f = read_shape(p)
    np.testing.assert_array_equal(f, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    np.testing.assert_array_equal(v[3], [0, 0, 100])
    b = Body.from_file(p, density=1000.0, rotation_period=3600.0)
    assert b.volume == pytest.approx(100.0**3 / 6)


def test_pds_vf_zero_based_and_quads(tmp_path):
    p = tmp_path / "cube.txt"
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    lines = [f"v {x} {y} {z}" for x, y, z in box.vertices] + [f"f {i} {j} {k}" for i, j, k in box.faces]
    p.write_text("\n".join(lines))
    v, f = read_shape(p)
    np.testing.assert_array_equal(f, box.faces)
    # a quadrilateral facet is split into two triangles
    q = tmp_path / "quad.tab"
    q.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    np.testing.assert_array_equal(read_shape(q)[1], [[0, 1, 2], [0, 2, 3]])


def test_numbered_plate_by_hand(tmp_path):
    body = "1 0.0 0.0 0.0\n2 0.1 0.0 0.0\n3 0.0 0.1 0.0\n4 0.0 0.0 0.1\n"
    plates = "1 1 3 2\n2 1 2 4\n3 1 4 3\n4 2 3 4\n"
    a = tmp_path / "tetra_a.plt"
    a.write_text("4\n" + body + "4\n" + plates)
    b = tmp_path / "tetra_b.ver"
    b.write_text("4 4\n" + body + plates)  # 'nv nf' header variant
    for p in (a, b):
        v, f = read_shape(p)
        np.testing.assert_array_equal(f, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        np.testing.assert_allclose(v[1], [0.1, 0.0, 0.0])
        body_ = Body.from_file(p, density=1000.0, rotation_period=3600.0, units="km")
        assert body_.volume == pytest.approx(100.0**3 / 6, rel=1e-12)


def test_numbered_plate_with_nonconsecutive_ids(tmp_path):
    p = tmp_path / "ids.tab"
    p.write_text("4\n10 0 0 0\n20 100 0 0\n30 0 100 0\n40 0 0 100\n4\n"
                 "1 10 30 20\n2 10 20 40\n3 10 40 30\n4 20 30 40\n")
    _, f = read_shape(p)
    np.testing.assert_array_equal(f, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


# ------------------------------------------------------------------------------------ Gaskell ICQ
def test_icq_grid_follows_the_pds_seam_table():
    q = 5
    g = icq_cube_grid(q)

    def v(i, j, face):
        return g[face - 1, j, i]

    for i in range(q + 1):  # the 12 edges as listed in the PDS document icqmodel.asc
        np.testing.assert_array_equal(v(i, q, 6), v(q - i, q, 4))
        np.testing.assert_array_equal(v(i, 0, 6), v(i, q, 2))
        np.testing.assert_array_equal(v(i, 0, 5), v(q, q - i, 1))
        np.testing.assert_array_equal(v(i, 0, 4), v(q - i, 0, 1))
        np.testing.assert_array_equal(v(i, 0, 3), v(0, i, 1))
        np.testing.assert_array_equal(v(i, 0, 2), v(i, q, 1))
        np.testing.assert_array_equal(v(q, i, 6), v(i, q, 5))
        np.testing.assert_array_equal(v(q, i, 5), v(0, i, 4))
        np.testing.assert_array_equal(v(q, i, 4), v(0, i, 3))
        np.testing.assert_array_equal(v(q, i, 3), v(0, i, 2))
        np.testing.assert_array_equal(v(0, i, 6), v(q - i, q, 3))
        np.testing.assert_array_equal(v(0, i, 5), v(q, i, 2))
    np.testing.assert_array_equal(v(q, q, 6), v(0, q, 4))
    np.testing.assert_array_equal(v(0, 0, 1), v(q, 0, 4))
    assert len(np.unique(g.reshape(-1, 3), axis=0)) == 6 * q * q + 2
    np.testing.assert_array_equal(icq_cube_grid(4)[0, 2, 2], [0.0, 0.0, 1.0])  # face 1 is +z


def test_icq_sphere_round_trip(tmp_path):
    q = 4
    g = icq_cube_grid(q)
    g = 200.0 * g / np.linalg.norm(g, axis=-1, keepdims=True)
    path = write_icq(tmp_path / "sphere_q4.icq", g)
    assert len(path.read_text().splitlines()) == 1 + 6 * (q + 1) ** 2
    v, f = read_shape(path)
    assert len(f) == 6 * q * q * 2
    assert len(v) == 6 * q * q + 2  # seam duplicates merged
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert m.euler_number == 2
    assert 0.8 < m.volume / (4 / 3 * np.pi * 200.0**3) < 1.0  # outward, inscribed
    b = Body.from_file(path, density=2000.0, rotation_period=3600.0)
    assert b.volume == pytest.approx(m.volume)
    # also read from a .tab file (content sniffing)
    tab = tmp_path / "sphere_q4.tab"
    tab.write_text(path.read_text())
    v2, f2 = read_shape(tab)
    np.testing.assert_array_equal(f2, f)


def test_icq_wrong_line_count(tmp_path):
    g = icq_cube_grid(3)
    path = write_icq(tmp_path / "bad.icq", g)
    path.write_text("\n".join(path.read_text().splitlines()[:-5]) + "\n")
    with pytest.raises(ShapeFormatError, match=r"bad\.icq"):
        read_shape(path)


def test_icq_real_itokawa_grid(tmp_path, shared_data):
    """The SBMT export of Gaskell's Q=64 model keeps the ICQ vertex order: rebuild its ICQ file and read it."""
    src = shared_data / "itokawa" / "original_itokawa_low_km.obj"
    if not src.exists():
        pytest.skip(f"{src} absent")
    rows = [line[2:].strip() for line in src.read_text().splitlines() if line.startswith("v ")]
    assert len(rows) == 6 * 65**2
    icq = tmp_path / "itokawa_q64.tab"
    icq.write_text("64\n" + "\n".join(rows) + "\n")
    v, f = read_shape(icq)
    assert (len(v), len(f)) == (24578, 49152)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.euler_number == 2
    # same surface as the SBMT triangulation (which uses other diagonals in places): volume to 0.05 %
    assert m.volume * 1e9 == pytest.approx(1.77856e7, rel=5e-4)


# ------------------------------------------------------------------------------------ real OBJ
def test_real_itokawa_1k_obj(tmp_path, shared_data):
    src = shared_data / "itokawa" / "itokawa_gaskell64q_dec1k_m.obj"
    if not src.exists():
        pytest.skip(f"{src} absent")
    v, f = read_shape(src)
    assert (len(v), len(f)) == (502, 1000)
    vol = trimesh.Trimesh(v, f, process=False).volume
    assert vol == pytest.approx(1.77315e7, rel=1e-4)  # data README
    for fmt in ("tab", "plate"):
        p = write_shape(tmp_path / f"ito_{fmt}.tab", v / 1000.0, f, fmt=fmt)
        b = Body.from_file(p, density=1950.0, rotation_period=43675.2, units="km")
        assert b.volume == pytest.approx(vol, rel=1e-9)


def test_real_itokawa_fixture(itokawa_1k):
    assert len(itokawa_1k.mesh.faces) == 1000
    np.testing.assert_allclose(itokawa_1k.mesh.extents, [562.07, 305.00, 244.82], atol=0.01)


def test_real_km_file_with_unused_vertices(shared_data):
    src = shared_data / "itokawa" / "original_itokawa_low_km.obj"
    if not src.exists():
        pytest.skip(f"{src} absent")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = Body.from_file(src, density=1950.0, rotation_period=43675.2, units="km")
    assert b.volume == pytest.approx(1.77856e7, rel=1e-5)


# ------------------------------------------------------------------------------------ units
def test_km_file_read_as_metres_warns(tmp_path):
    like = bodies.itokawa_like(3)
    p = write_shape(tmp_path / "like_km.obj", like.mesh.vertices / 1000.0, like.mesh.faces)
    with pytest.warns(UserWarning, match="units='km'"):
        Body.from_file(p, density=1950.0, rotation_period=43675.2, units="m")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = Body.from_file(p, density=1950.0, rotation_period=43675.2, units="km")
    assert b.volume == pytest.approx(like.volume, rel=1e-9)


def test_metre_file_read_as_km_warns(tmp_path):
    box = trimesh.creation.box(extents=(5000.0, 3000.0, 2000.0))
    p = write_shape(tmp_path / "big.obj", box.vertices, box.faces)
    with pytest.warns(UserWarning, match="units='m'"):
        Body.from_file(p, density=2000.0, rotation_period=3600.0, units="km")


def test_bad_units(tmp_path):
    box = trimesh.creation.box(extents=(500.0, 300.0, 200.0))
    p = write_shape(tmp_path / "box.obj", box.vertices, box.faces)
    with pytest.raises(ValueError, match="units"):
        Body.from_file(p, density=2000.0, rotation_period=3600.0, units="ft")


# ------------------------------------------------------------------------------------ bad files
def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.obj"):
        read_shape(tmp_path / "nope.obj")


@pytest.mark.parametrize("name,text", [
    ("model.xyz", "hello world\n1 2 3\n"),
    ("model.tab", "BEGIN\nnot a shape\n"),
    ("model.tab", ""),
])
def test_unknown_format_names_file_and_accepted_formats(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(ShapeFormatError) as info:
        read_shape(p)
    msg = str(info.value)
    assert name in msg
    assert "Accepted formats" in msg and "ICQ" in msg and "OBJ" in msg
    assert isinstance(info.value, ValueError)


def test_truncated_plate_file(tmp_path):
    p = tmp_path / "short.tab"
    p.write_text("4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n4\n1 1 3 2\n2 1 2 4\n")
    with pytest.raises(ShapeFormatError, match="4 plates"):
        read_shape(p)


def test_face_index_out_of_range(tmp_path):
    p = tmp_path / "bad.tab"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(ShapeFormatError, match="3 vertices"):
        read_shape(p)


def test_open_mesh_file_raises_mesh_error(tmp_path):
    from hopopt import MeshError

    ico = trimesh.creation.icosphere(subdivisions=1, radius=300.0)
    p = write_shape(tmp_path / "open.obj", ico.vertices, ico.faces[:-2])
    with pytest.raises(MeshError, match="open.*not watertight"):
        Body.from_file(p, density=2000.0, rotation_period=3600.0)


def test_fortran_exponents(tmp_path):
    p = tmp_path / "tetra_d.tab"
    p.write_text("4\n1 0.0D+00 0.0D+00 0.0D+00\n2 1.0D-01 0.0D+00 0.0D+00\n3 0.0D+00 1.0D-01 0.0D+00\n"
                 "4 0.0D+00 0.0D+00 1.0D-01\n4\n1 1 3 2\n2 1 2 4\n3 1 4 3\n4 2 3 4\n")
    v, _ = read_shape(p)
    np.testing.assert_allclose(v[3], [0.0, 0.0, 0.1])


def test_garbage_trimesh_extension(tmp_path):
    p = tmp_path / "junk.obj"
    p.write_text("hello\nworld\n")
    with pytest.raises(ShapeFormatError, match=r"junk\.obj.*Accepted formats"):
        read_shape(p)


# ------------------------------------------------------------------------------------ issue 15, class 8: shape files
def _sphere_obj(tmp_path, name="s.obj", radius=100.0):
    ico = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    return write_shape(tmp_path / name, ico.vertices, ico.faces), ico


def test_latin1_comment_needs_no_charset_detection(tmp_path, monkeypatch):
    import sys

    p, ico = _sphere_obj(tmp_path)
    q = tmp_path / "latin1.obj"
    q.write_bytes(b"# shape model by J\xf6rg M\xfcller (Latin-1)\n" + p.read_bytes())
    for mod in ("charset_normalizer", "chardet"):  # as on an install without them: no guessing is needed
        monkeypatch.setitem(sys.modules, mod, None)
    v, f = read_shape(q)
    v_utf8, f_utf8 = read_shape(p)
    np.testing.assert_array_equal(v, v_utf8)
    np.testing.assert_array_equal(f, f_utf8)
    np.testing.assert_allclose(v, ico.vertices, rtol=1e-11)  # written with 12 digits
    b = Body.from_file(q, density=2000.0, rotation_period=3600.0)
    assert b.volume == pytest.approx(ico.volume, rel=1e-10)


@pytest.mark.parametrize("ext", [".obj", ".tab"])
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_vertex_names_file_and_line(tmp_path, ext, bad):
    p, _ = _sphere_obj(tmp_path)
    lines = p.read_text().splitlines()
    lines[5] = f"v {bad} 1.0 2.0"
    q = tmp_path / f"nan{ext}"
    q.write_text("# header\n" + "\n".join(lines) + "\n")
    with pytest.raises(ShapeFormatError, match=rf"nan{ext}, line 7: vertex 6 has non-finite coordinates"):
        read_shape(q)
    with pytest.raises(ShapeFormatError, match="non-finite"):  # not "not watertight"
        Body.from_file(q, density=2000.0, rotation_period=3600.0)


def test_non_finite_vertex_in_plate_file(tmp_path):
    p = tmp_path / "tetra.tab"
    p.write_text("4\n1 0 0 0\n2 1 0 0\n3 0 NaN 0\n4 0 0 1\n4\n1 1 3 2\n2 1 2 4\n3 1 4 3\n4 2 3 4\n")
    with pytest.raises(ShapeFormatError, match="line 4: vertex 3 has non-finite"):
        read_shape(p)


@pytest.mark.parametrize("cut,match", [
    ("vertex", r"line \d+: vertex line .* holds 2 of the 3 numbers it needs \(is the file truncated\?\)"),
    ("no_facets", r"no 'f i j k' facet lines after the \d+ vertices \(is the file truncated\?\)"),
    ("facet", r"line \d+: facet line 'f \d+ \d+' has 2 vertex indices, a facet needs at least 3"),
])
def test_truncated_obj_names_the_line(tmp_path, cut, match):
    p, _ = _sphere_obj(tmp_path)
    text = p.read_text()
    nv = sum(1 for line in text.splitlines() if line.startswith("v "))
    if cut == "vertex":
        lines = text.splitlines()[: nv // 2] + ["v 1.5 2.5"]
    elif cut == "no_facets":
        lines = text.splitlines()[:nv]
    else:
        lines = text.splitlines()[: nv + 100] + [" ".join(text.splitlines()[nv + 100].split()[:3])]
    q = tmp_path / "cut.obj"
    q.write_text("\n".join(lines))
    with pytest.raises(ShapeFormatError, match=match):
        Body.from_file(q, density=2000.0, rotation_period=3600.0)


def test_obj_cut_at_a_line_end_is_flagged_as_possibly_truncated(tmp_path):
    from hopopt import MeshError

    p, _ = _sphere_obj(tmp_path)
    lines = p.read_text().splitlines()
    q = tmp_path / "cut.obj"
    q.write_text("\n".join(lines[:-40]))  # whole facet lines missing, no final line break
    with pytest.raises(MeshError, match=r"not watertight.*cut\.obj does not end with a line break: it may be trunc"):
        Body.from_file(q, density=2000.0, rotation_period=3600.0)
    q.write_text("\n".join(lines[:-40]) + "\n")  # the same holes in a complete-looking file: no such hint
    with pytest.raises(MeshError, match="not watertight") as info:
        Body.from_file(q, density=2000.0, rotation_period=3600.0)
    assert "truncated" not in str(info.value)


def test_obj_statements_and_index_forms(tmp_path):
    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    v, f = box.vertices, box.faces
    rows = ["mtllib box.mtl", "o box", *[f"v {x} {y} {z}" for x, y, z in v], "vn 0 0 1", "vt 0.5 0.5",
            "usemtl rock", "s off"]
    for k, (i, j, m) in enumerate(f + 1):
        if k % 3 == 0:
            rows.append(f"f {i}/1/1 {j}/1/1 {m}/1/1")
        elif k % 3 == 1:
            rows.append(f"f {i}//1 {j}//1 {m}//1")
        else:  # relative indices
            rows.append(f"f {i - 1 - len(v)} {j - 1 - len(v)} {m - 1 - len(v)}")
    p = tmp_path / "forms.obj"
    p.write_text("\n".join(rows) + "\n")
    rv, rf = read_shape(p)
    np.testing.assert_array_equal(rv, v)
    np.testing.assert_array_equal(rf, f)
    p.write_text("\n".join(rows + ["f 0 1 2"]) + "\n")
    with pytest.raises(ShapeFormatError, match="OBJ vertex indices start at 1"):
        read_shape(p)
    p.write_text("\n".join(rows + ["f 1 2 x"]) + "\n")
    with pytest.raises(ShapeFormatError, match=r"line \d+: facet line 'f 1 2 x' holds a vertex index that is not"):
        read_shape(p)


@pytest.mark.parametrize("name", ["itokawa/itokawa_gaskell64q_dec1k_m.obj", "itokawa/itokawa_gaskell64q_dec4k_m.obj",
                                  "itokawa/original_itokawa_low_km.obj", "67p/67p_remesh_19806_m.obj"])
def test_obj_reader_gives_trimesh_facets_on_real_models(shared_data, name):
    src = shared_data / name
    if not src.exists():
        pytest.skip(f"{src} absent")
    v, f = read_shape(src)
    ref = trimesh.load(src, force="mesh", process=False)
    assert len(f) == len(ref.faces)
    ours = np.sort(v[f].reshape(len(f), 9), axis=0)  # the same triangles, corner by corner, bit for bit
    theirs = np.sort(np.asarray(ref.vertices)[ref.faces].reshape(len(f), 9), axis=0)
    np.testing.assert_array_equal(ours, theirs)


def test_metre_file_of_a_small_body_read_as_km_warns(tmp_path):
    p, ico = _sphere_obj(tmp_path, radius=100.0)  # a 200 m body, in metres
    with pytest.warns(UserWarning, match=r"largest extent is 200 km with units='km'.*a 200 m body\) pass units='m'"):
        Body.from_file(p, density=2000.0, rotation_period=3600.0, units="km")
    like = bodies.itokawa_like(2)  # Eros-sized (34 km) file in km: no warning
    q = write_shape(tmp_path / "eros_sized_km.obj", like.mesh.vertices / 1000.0 * 34e3 / 535.0, like.mesh.faces)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Body.from_file(q, density=2670.0, rotation_period=18900.0, units="km")
