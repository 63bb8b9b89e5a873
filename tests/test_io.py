"""Tests of tprl.io: the mesh readers and writers, and landmark files."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import tprl.io
from tprl import surfaces
from tprl.errors import LandmarkError, MeshFormatError
from tprl.io import MESH_EXTENSIONS, read_landmarks, read_mesh, write_landmarks, write_mesh
from tprl.mesh import REFERENCE_LANDMARKS, FaceMesh

FORMATS = (".obj", ".ply", ".off", ".stl", ".wrl")


@pytest.fixture(scope="module")
def sphere():
    V, F = surfaces.icosphere(1.0, subdivisions=2)
    return FaceMesh(V, F, name="sphere")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A folder for the Hypothesis tests (function-scoped tmp_path does not mix with @given)."""
    return tmp_path_factory.mktemp("io_hypothesis")


def assert_same_mesh(read: FaceMesh, V, F, ext):
    """``read`` holds the triangles ``V[F]``: exactly, or as float32 with merged corners for STL."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    if ext == ".stl":
        assert read.n_faces == len(F)
        np.testing.assert_array_equal(read.V[read.F], V.astype(np.float32).astype(np.float64)[F])
    else:
        np.testing.assert_array_equal(read.V, V)
        np.testing.assert_array_equal(read.F, F)


def write_bytes(path, data: bytes):
    path.write_bytes(data)
    return path


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("ext", FORMATS + (".vrml", ".OBJ", ".Ply"))
def test_round_trip(tmp_path, sphere, ext):
    path = tmp_path / f"sphere{ext}"
    write_mesh(path, sphere)
    mesh = read_mesh(path)
    assert_same_mesh(mesh, sphere.V, sphere.F, ext.lower())
    assert mesh.name == str(path)
    assert mesh.V.dtype == np.float64 and mesh.F.dtype == np.int64


@pytest.mark.parametrize("ext", FORMATS)
def test_write_accepts_V_and_F_and_str_paths(tmp_path, ext):
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = [[0, 1, 2], [0, 2, 3], [0, 3, 1]]
    path = str(tmp_path / f"tet{ext}")
    write_mesh(path, V, F)
    assert_same_mesh(read_mesh(path), V, F, ext)


def test_write_mesh_argument_errors(tmp_path, sphere):
    with pytest.raises(TypeError, match="not a FaceMesh and F"):
        write_mesh(tmp_path / "a.obj", sphere, sphere.F)
    with pytest.raises(TypeError, match="without F"):
        write_mesh(tmp_path / "a.obj", sphere.V)
    with pytest.raises(ValueError, match=r"face indices must lie in \[0, 2\]"):
        write_mesh(tmp_path / "a.obj", np.eye(3), [[0, 1, 3]])
    assert list(tmp_path.iterdir()) == []


def test_unknown_extension_names_the_file_and_the_known_ones(tmp_path, sphere):
    path = tmp_path / "mesh.xyz"
    pattern = r"mesh\.xyz: unknown mesh format \(extension '\.xyz'\); supported extensions: \.obj.*\.wrl"
    with pytest.raises(MeshFormatError, match=pattern):
        read_mesh(path)
    with pytest.raises(MeshFormatError, match="no extension"):
        write_mesh(tmp_path / "mesh", sphere)
    assert set(MESH_EXTENSIONS) == {".obj", ".ply", ".off", ".stl", ".wrl", ".vrml"}


def test_range_images_are_read_by_their_readers_and_not_written(tmp_path, sphere):
    import gzip

    from test_bosphorus import bnt_bytes, face_grid
    from test_frgc import abs_text, face_grid as abs_grid

    from tprl.io import RANGE_IMAGE_EXTENSIONS
    from tprl.io.abs import read_abs
    from tprl.io.bnt import read_bnt

    assert RANGE_IMAGE_EXTENSIONS == (".bnt", ".abs", ".abs.gz")
    (tmp_path / "1.BNT").write_bytes(bnt_bytes(*face_grid()))
    (tmp_path / "1.abs").write_text(abs_text(*abs_grid()))
    (tmp_path / "1.abs.gz").write_bytes(gzip.compress((tmp_path / "1.abs").read_bytes()))
    for name, reader in (("1.BNT", read_bnt), ("1.abs", read_abs), ("1.abs.gz", read_abs)):
        mesh, truth = read_mesh(tmp_path / name), reader(tmp_path / name)
        np.testing.assert_array_equal(mesh.V, truth.V)
        np.testing.assert_array_equal(mesh.F, truth.F)
        assert mesh.name == str(tmp_path / name) and mesh.n_faces > 1000
    with pytest.raises(MeshFormatError, match=r"out\.bnt: tprl reads \.bnt range images but does not write them"):
        write_mesh(tmp_path / "out.bnt", sphere)
    with pytest.raises(MeshFormatError, match=r"and the range images \.bnt, \.abs, \.abs\.gz \(read only\)"):
        read_mesh(tmp_path / "mesh.xyz")
    assert not (tmp_path / "out.bnt").exists()


# ---------------------------------------------------------------- VRML


BU3DFE_STYLE = (
    b"#VRML V2.0 utf8\r\n"
    b"# exported like BU-3DFE F3D files; a comment with point [ 9 9 9 ] and coordIndex [ 5 -1 ]\r\n"
    b"Transform {\r\n"
    b"  children [\r\n"
    b"    Shape {\r\n"
    b"      appearance Appearance {\r\n"
    b'        texture ImageTexture { url "F0001_NE00WH_F3D{1}.bmp" }\r\n'
    b"      }\r\n"
    b"      geometry DEF F0001 IndexedFaceSet {\r\n"
    b"        creaseAngle 1.0\r\n"
    b"        solid FALSE\r\n"
    b"        texCoord TextureCoordinate { point [ 0.1 0.2, 0.3 0.4, 0.5,0.6, 0.7 0.8 ] }\r\n"
    b"        coord Coordinate {\r\n"
    b"          point [\r\n"
    b"            0.0, 0.0 0.0,\r\n"
    b"            1.0, 0.0, 0.0,\r\n"
    b"            1.0 1.0 0.0  # x y z\r\n"
    b"            ,0 1 0,\r\n"
    b"            2 0 0, 3,0,1 3 1 1, 2.5 2 1e0\r\n"
    b"          ]\r\n"
    b"        }\r\n"
    b"        coordIndex [\r\n"
    b"          0 1 2 -1, 0,1,2,3,-1\r\n"
    b"          4 5 6 7 1\r\n"
    b"        ]\r\n"
    b"        texCoordIndex [ 0 1 2 -1, 0 1 2 3 -1, 0 1 2 3 0 -1 ]\r\n"
    b"      }\r\n"
    b"    }\r\n"
    b"  ]\r\n"
    b"}\r\n"
)


def test_vrml_bu3dfe_style(tmp_path):
    mesh = read_mesh(write_bytes(tmp_path / "F0001_NE00WH_F3D.wrl", BU3DFE_STYLE))
    expected_V = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [3, 0, 1], [3, 1, 1], [2.5, 2, 1]]
    np.testing.assert_array_equal(mesh.V, expected_V)
    # triangle; quad 0 1 2 3 as a fan; pentagon 4 5 6 7 1 (no closing -1) as a fan
    assert mesh.F.tolist() == [[0, 1, 2], [0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [4, 7, 1]]


def test_vrml_several_shapes_are_concatenated(tmp_path):
    shape = (
        "Shape {{ geometry IndexedFaceSet {{ coord Coordinate {{ point [ {} ] }} "
        "coordIndex [ 0 1 2 -1 ] }} }}\n"
    )
    text = "#VRML V2.0 utf8\n" + shape.format("0 0 0, 1 0 0, 0 1 0") + shape.format("5 5 5, 6 5 5, 5 6 5")
    mesh = read_mesh(write_bytes(tmp_path / "two.wrl", text.encode()))
    assert mesh.n_vertices == 6
    assert mesh.F.tolist() == [[0, 1, 2], [3, 4, 5]]


def test_vrml_coord_use(tmp_path):
    text = (
        b"#VRML V2.0 utf8\nDEF Pts Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] }\n"
        b"Shape { geometry IndexedFaceSet { coord USE Pts coordIndex [ 2 1 0 ] } }\n"
    )
    mesh = read_mesh(write_bytes(tmp_path / "use.wrl", text))
    assert mesh.F.tolist() == [[2, 1, 0]]


# ---------------------------------------------------------------- PLY, OBJ, STL by hand


PLY_ASCII = b"""ply
format ascii 1.0
comment made by hand, with an extra vertex property and extra elements
element vertex 4
property float x
property uchar confidence
property float y
property float z
element edge 2
property int vertex1
property int vertex2
element material 1
property list uchar float coefficients
property int id
element face 2
property list uchar int vertex_indices
end_header
0 255 0 0
1 200 0 0
1 100 1 0
0 0 1 0.5
0 1
1 2
3 0.1 0.2 0.3 7
3 0 1 2
4 0 1 2 3
"""


def test_ply_ascii_by_hand(tmp_path):
    mesh = read_mesh(write_bytes(tmp_path / "hand.ply", PLY_ASCII))
    np.testing.assert_array_equal(mesh.V, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5]])
    assert mesh.F.tolist() == [[0, 1, 2], [0, 1, 2], [0, 2, 3]]


def _ply_binary_big_endian(polygons):
    """A big-endian PLY with an extra vertex property, an extra element with a list, and face flags."""
    V = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.0, 1.0, 0.5)]
    header = (
        "ply\nformat binary_big_endian 1.0\n"
        f"element vertex {len(V)}\n"
        "property double x\nproperty double y\nproperty double z\nproperty ushort quality\n"
        "element note 2\nproperty list uchar short values\nproperty float weight\n"
        f"element face {len(polygons)}\nproperty list uchar uint vertex_indices\nproperty int flags\n"
        "end_header\n"
    ).encode()
    body = b"".join(struct.pack(">dddH", *v, 7) for v in V)
    body += struct.pack(">B3hf", 3, 1, 2, 3, 0.5) + struct.pack(">B1hf", 1, 9, 0.25)
    for p in polygons:
        body += struct.pack(f">B{len(p)}Ii", len(p), *p, -1)
    return header + body, np.array(V)


@pytest.mark.parametrize(
    "polygons, triangles",
    [
        ([(0, 1, 2), (0, 2, 3)], [[0, 1, 2], [0, 2, 3]]),  # all triangles: the structured-dtype path
        ([(0, 1, 2), (0, 1, 2, 3)], [[0, 1, 2], [0, 1, 2], [0, 2, 3]]),  # mixed: the record-by-record path
    ],
)
def test_ply_binary_big_endian_by_hand(tmp_path, polygons, triangles):
    data, V = _ply_binary_big_endian(polygons)
    mesh = read_mesh(write_bytes(tmp_path / "hand.ply", data))
    np.testing.assert_array_equal(mesh.V, V)
    assert mesh.F.tolist() == triangles


def test_ply_binary_little_endian_vertex_index_with_int_counts(tmp_path):
    header = (
        b"ply\r\nformat binary_little_endian 1.0\r\nelement vertex 3\r\nproperty float x\r\n"
        b"property float y\r\nproperty float z\r\nelement face 1\r\nproperty list int int vertex_index\r\n"
        b"end_header\r\n"
    )
    body = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<4i", 3, 2, 1, 0)
    mesh = read_mesh(write_bytes(tmp_path / "le.ply", header + body))
    assert mesh.F.tolist() == [[2, 1, 0]]


OBJ_BY_HAND = b"""# a comment
mtllib faces.mtl
v 0 0 0 1.0
v 1 0 0 0.5 0.5 0.5
v 1 1 0
v 0 1 0
vt 0 0
vt 1 0
vt 1 1
vn 0 0 1
g face
usemtl skin
s off
f 1/1/1 2/2/1 3/3/1
f -4//1 -2//1 -1//1
f 1/1 2/2 3/3 4/1   # a quad
"""


def test_obj_by_hand(tmp_path):
    mesh = read_mesh(write_bytes(tmp_path / "hand.obj", OBJ_BY_HAND))
    np.testing.assert_array_equal(mesh.V, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert mesh.F.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3]]


def test_obj_relative_indices_count_from_the_vertices_defined_so_far(tmp_path):
    text = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nf -3 -2 -1\n"
    assert read_mesh(write_bytes(tmp_path / "rel.obj", text)).F.tolist() == [[0, 1, 2], [1, 2, 3]]


STL_ASCII = b"""solid two facets
  facet normal 0 0 1
    outer loop
      vertex 0 0 0
      vertex 1 0 0
      vertex 1 1 0
    endloop
  endfacet
  facet normal 0 0 1
    outer loop
      vertex 0 0 0
      vertex 1 1 0
      vertex 0 1 0
    endloop
  endfacet
endsolid two facets
"""


def test_stl_ascii_by_hand_merges_shared_corners(tmp_path):
    mesh = read_mesh(write_bytes(tmp_path / "hand.stl", STL_ASCII))
    assert mesh.n_vertices == 4 and mesh.n_faces == 2
    np.testing.assert_array_equal(
        mesh.V[mesh.F], [[[0, 0, 0], [1, 0, 0], [1, 1, 0]], [[0, 0, 0], [1, 1, 0], [0, 1, 0]]]
    )


def test_binary_stl_whose_header_begins_with_solid(tmp_path):
    record = struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0)
    data = b"solid but binary".ljust(80) + struct.pack("<I", 1) + record
    mesh = read_mesh(write_bytes(tmp_path / "solid.stl", data))
    np.testing.assert_array_equal(mesh.V[mesh.F][0], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])


def test_off_variants_and_comments(tmp_path):
    text = (
        b"COFF\n# colours follow each vertex\n4 2 0\n"
        b"0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n1 1 0 0 0 255 255\n0 1 0 9 9 9 9\n"
        b"3 0 1 2\n4 0 1 2 3 128 128 128\n"
    )
    mesh = read_mesh(write_bytes(tmp_path / "c.off", text))
    assert mesh.F.tolist() == [[0, 1, 2], [0, 1, 2], [0, 2, 3]]
    inline = b"OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"  # counts on the keyword line
    assert read_mesh(write_bytes(tmp_path / "inline.off", inline)).n_faces == 1


# ---------------------------------------------------------------- bad input


def _truncated_binary_ply():
    data, _ = _ply_binary_big_endian([(0, 1, 2), (0, 2, 3)])
    return data[:-7]


def _truncated_binary_stl():
    record = struct.pack("<12fH", *range(12), 0)
    return b"binary".ljust(80) + struct.pack("<I", 3) + record * 2


BAD_FILES = [
    # (extension, content, pattern the message must match)
    (".obj", b"v 0 0 0\nv 1 0 abc\nv 0 1 0\nf 1 2 3\n", r"line 2: vertex coordinate: 'abc' is not a number"),
    (".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 57\n",
     r"line 4: face 0 refers to vertex 57, but the file has 3 vertices"),
    (".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", r"line 4: .*OBJ indices start at 1"),
    (".obj", b"v 0 0 0\nv 1 0 0\nf -3 -2 -1\n", r"line 3: .*vertex -3, but only 2 vertices are defined"),
    (".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
     r"line 4: face 0 has 2 vertices; a face needs at least 3"),
    (".obj", b"v 0 0 0\nv 1 0\n", r"line 2: a 'v' line needs x y z, found 2 values"),
    (".obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", r"line 2: vertex 2 has a NaN or infinite coordinate"),
    (".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", r"no faces"),
    (".obj", b"v 0 0 0\nf 1 x/2 1\n", r"line 2: face corner 'x/2' is not a vertex index"),
    (".off", b"OFF\n3 1 0\n0 0 0\n1 0 zz\n0 1 0\n3 0 1 2\n", r"line 4: .*'zz' is not a number"),
    (".off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 40\n",
     r"line 6: face 0 refers to vertex 40, but the file has 3 vertices"),
    (".off", b"OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
     r"announces 3 vertices and 2 faces, but only 4 lines follow"),
    (".off", b"OFF\n3 1 0\n0 0 0\n1 inf 0\n0 1 0\n3 0 1 2\n", r"line 4: vertex 1 has a NaN or infinite"),
    (".off", b"OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n", r"no faces"),
    (".off", b"PLY\n3 1 0\n", r"not an OFF file"),
    (".off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n99999999999999999999 0 1 2\n",
     r"line 6: a face of 99999999999999999999 vertices needs 99999999999999999999 indices, found 3"),
    (".ply", _truncated_binary_ply(),
     r"truncated: the file \(\d+ bytes\) ends inside record 1 of element 'face'"),
    (".ply", PLY_ASCII.replace(b"4 0 1 2 3", b"4 0 1 2 9"),
     r"face 1 refers to vertex 9, but the file has 4 vertices"),
    (".ply", PLY_ASCII.replace(b"1 100 1 0", b"1 100 inf 0"), r"vertex 2 has a NaN or infinite coordinate"),
    (".ply", PLY_ASCII.replace(b"1 100 1 0", b"1 100 1,0 0"), r"'1,0' is not a number"),
    (".ply", PLY_ASCII.replace(b"element face 2", b"element face 3"), r"truncated.*element 'face'"),
    (".ply", PLY_ASCII.replace(b"property float z", b"property float zz"),
     r"vertex element has no scalar property 'z'"),
    (".ply", PLY_ASCII.replace(b"end_header", b"end_headers"), r"unknown header keyword 'end_headers'"),
    (".ply", b"ply\nformat ascii 1.0\nelement vertex 1\n"
             b"property float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n",
     r"no faces \(no 'face' element"),
    (".ply", b"OFF\n", r"not a PLY file"),
    (".ply", PLY_ASCII.replace(b"property float y", b"property float x"),
     r"line 7: element 'vertex' declares property 'x' twice"),
    (".stl", _truncated_binary_stl(),
     r"truncated or not an STL: .*announces 3 triangles \(234 bytes\).*184 bytes"),
    (".stl", b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\n",
     r"1 'outer loop' facets but 2 'vertex' lines"),
    (".stl", STL_ASCII.replace(b"vertex 1 1 0", b"vertex 1 1 nan", 1),
     r"line 6: facet 0 has a NaN or infinite corner"),
    (".stl", STL_ASCII.replace(b"vertex 0 1 0", b"vertex 0 one 0"), r"line 13: .*'one' is not a number"),
    (".stl", b"binary".ljust(80) + struct.pack("<I", 0), r"no faces"),
    (".stl", b"hello", r"too short for a binary STL"),
    (".wrl", BU3DFE_STYLE.replace(b"4 5 6 7 1", b"4 5 6 70 1"),
     r"line 24: face 2 refers to vertex 70, but the file has 8"),
    (".wrl", BU3DFE_STYLE.replace(b"3,0,1 3 1 1", b"3,0,1 3 x 1"), r"line 19: point: 'x' is not a number"),
    (".wrl", BU3DFE_STYLE.replace(b"2.5 2 1e0", b"2.5 2 1e999"), r"line 19: point 7 has a NaN or infinite"),
    (".wrl", BU3DFE_STYLE.replace(b"2.5 2 1e0", b"2.5 2"),
     r"line 14: the point list holds 23 numbers, not a multiple of 3"),
    (".wrl", BU3DFE_STYLE.replace(b"0 1 2 -1, 0,1", b"0 1 -1, 0,1"), r"line 23: face 0 has 2 vertices"),
    (".wrl", BU3DFE_STYLE.replace(b"4 5 6 7 1", b"4 5 -6 7 1"), r"line 24: coordIndex holds -6"),
    (".wrl", BU3DFE_STYLE.replace(b"coordIndex [", b"coordIndex [ 1.5"),
     r"line 22: coordIndex: '1.5' is not an integer"),
    (".wrl", BU3DFE_STYLE.replace(b"coord Coordinate", b"coords Coordinate"), r"has no 'coord Coordinate"),
    (".wrl", BU3DFE_STYLE[:-30], r"never closed"),
    (".wrl", b"#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 ] } } }\n",
     r"no faces"),
    (".wrl", b"#VRML V2.0 utf8\nShape { geometry Box { size 1 1 1 } }\n", r"no IndexedFaceSet"),
    (".wrl", b"#VRML V1.0 ascii\nSeparator { }\n", r"only VRML 2.0 is supported"),
    (".wrl", b"Shape { }\n", r"not a VRML file"),
]


@pytest.mark.parametrize("ext, content, pattern", BAD_FILES)
def test_bad_file_raises_mesh_format_error_saying_where_and_what(tmp_path, ext, content, pattern):
    path = write_bytes(tmp_path / f"bad{ext}", content)
    with pytest.raises(MeshFormatError, match=pattern) as info:
        read_mesh(path)
    assert info.value.path == str(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("ext", FORMATS)
@pytest.mark.parametrize("content, pattern", [(b"", "the file is empty"), (b"  \n\r\n", "only white space")])
def test_empty_file(tmp_path, ext, content, pattern):
    with pytest.raises(MeshFormatError, match=pattern):
        read_mesh(write_bytes(tmp_path / f"empty{ext}", content))


@pytest.mark.parametrize("ext", FORMATS)
def test_missing_file_is_file_not_found_with_the_path(tmp_path, ext):
    path = tmp_path / f"missing{ext}"
    with pytest.raises(FileNotFoundError, match=f"missing\\{ext}"):
        read_mesh(path)


def test_folder_is_a_mesh_format_error(tmp_path):
    folder = tmp_path / "looks_like.obj"
    folder.mkdir()
    with pytest.raises(MeshFormatError, match=r"looks_like\.obj: is a folder, not a file"):
        read_mesh(folder)


def test_unreadable_file_is_a_mesh_format_error(tmp_path, sphere, monkeypatch):
    path = tmp_path / "locked.ply"
    write_mesh(path, sphere)

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(type(path), "read_bytes", denied)  # chmod 0 would not stop root
    with pytest.raises(MeshFormatError, match=r"locked\.ply: cannot be read: permission denied"):
        read_mesh(path)


# ---------------------------------------------------------------- atomic writing


@pytest.mark.parametrize("ext", FORMATS)
def test_failed_write_leaves_no_file_behind(tmp_path, sphere, monkeypatch, ext):
    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="No space left"):
        write_mesh(tmp_path / f"out{ext}", sphere)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_midway_keeps_the_old_file(tmp_path, sphere, monkeypatch):
    path = tmp_path / "out.obj"
    path.write_bytes(b"old content")

    def broken(F):
        raise RuntimeError("disk exploded while writing faces")

    monkeypatch.setattr(tprl.io.obj, "_face_lines", broken)  # the vertices are already in the temporary file
    with pytest.raises(RuntimeError, match="disk exploded"):
        write_mesh(path, sphere)
    assert path.read_bytes() == b"old content"
    assert [p.name for p in tmp_path.iterdir()] == ["out.obj"]


def test_write_into_a_missing_folder(tmp_path, sphere):
    with pytest.raises(FileNotFoundError, match="folder does not exist"):
        write_mesh(tmp_path / "nowhere" / "out.ply", sphere)


def test_write_text_atomic(tmp_path):
    tprl.io.write_text_atomic(tmp_path / "a.json", "{}\n")
    assert (tmp_path / "a.json").read_text() == "{}\n"


# ---------------------------------------------------------------- landmarks


def write_text(path, text: str):
    path.write_text(text)
    return path


def test_landmarks_with_names_and_mixed_separators(tmp_path):
    text = "# name x y z\nnose_tip, 1.0, 2.0, 3.0\n\nchin\t4 5\t6  # comment\n"
    path = write_text(tmp_path / "marks.txt", text)
    marks = read_landmarks(path)
    assert list(marks) == ["nose_tip", "chin"]
    np.testing.assert_array_equal(marks["chin"], [4, 5, 6])
    assert marks["nose_tip"].dtype == np.float64 and marks["nose_tip"].shape == (3,)


def test_landmarks_without_names_get_the_reference_names(tmp_path):
    path = write_text(tmp_path / "marks.txt", "1 2 3\n4 5 6\n7 8 9\n")
    marks = read_landmarks(path)
    assert tuple(marks) == REFERENCE_LANDMARKS
    np.testing.assert_array_equal(marks["nose_tip"], [7, 8, 9])
    two = write_text(tmp_path / "two.txt", "1 2 3\n4 5 6\n")
    assert list(read_landmarks(two, names=["a", "b"])) == ["a", "b"]


def test_landmark_vertex_indices_resolve_through_the_mesh(tmp_path, sphere):
    path = write_text(tmp_path / "idx.txt", "5\n17\n # the nose\n 41 \n")
    marks = read_landmarks(path, mesh=sphere)
    np.testing.assert_array_equal(marks["left_eye_outer"], sphere.V[17])
    np.testing.assert_array_equal(marks["nose_tip"], sphere.V[41])
    named = read_landmarks(write_text(tmp_path / "named.txt", "tip 3\ncorner 1 2 3\n"), mesh=sphere.V)
    np.testing.assert_array_equal(named["tip"], sphere.V[3])


def test_landmark_index_out_of_range(tmp_path, sphere):
    path = write_text(tmp_path / "idx.txt", "5\n500\n7\n")
    pattern = (
        rf"idx\.txt, line 2: vertex index 500 is out of range; the mesh has {sphere.n_vertices} vertices"
    )
    with pytest.raises(LandmarkError, match=pattern):
        read_landmarks(path, mesh=sphere)
    with pytest.raises(LandmarkError, match="line 1: .*pass mesh="):
        read_landmarks(path)


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("1 2 3\n4 5 6\n", r"found 2 landmark rows without names, expected 3 \(one per name: right_eye_"),
        ("1 2 3\n4 5\n7 8 9\n", r"line 2: the row holds 2 values; expected x y z"),
        ("a 1 2 3 4\n", r"line 1: landmark 'a' holds 4 values"),
        ("a 1 2 3\nb nan 2 3\n", r"line 2: landmark 'b' has a NaN or infinite coordinate"),
        ("a 1 2 3\nb 1 x 3\n", r"line 2: landmark 'b': 'x' is not a number"),
        ("a 1 2 3\na 4 5 6\n", r"line 2: landmark 'a' appears twice \(first on line 1\)"),
        ("a 1 2 3\n4 5 6\n", r"line 2: line 1 names its landmark but line 2 does not"),
        ("1.5\n2\n3\n", r"line 1: .*a single value must be an integer vertex index"),
        ("# nothing\n\n", r"no landmark rows"),
    ],
)
def test_bad_landmark_files(tmp_path, text, pattern):
    path = write_text(tmp_path / "bad.txt", text)
    with pytest.raises(MeshFormatError, match=pattern) as info:
        read_landmarks(path)
    assert info.value.path == str(path)


def test_requested_names_must_be_in_a_named_file(tmp_path):
    path = write_text(tmp_path / "marks.txt", "nose_tip 1 2 3\n")
    with pytest.raises(LandmarkError, match="no landmark 'right_eye_outer' \\(the file has: 'nose_tip'\\)"):
        read_landmarks(path, names=REFERENCE_LANDMARKS)
    with pytest.raises(TypeError, match="sequence of strings"):
        read_landmarks(path, names="nose_tip")


def test_landmarks_round_trip(tmp_path):
    marks = {
        "right_eye_outer": [-45.1, 31.0, 20.2],
        "left_eye_outer": [44.8, 30.7, 19.9],
        "nose_tip": [0.1 + 0.2, -2.1, 61.5],
    }
    path = tmp_path / "out" / "marks.txt"
    path.parent.mkdir()
    write_landmarks(path, marks)
    back = read_landmarks(path)
    assert list(back) == list(marks)
    for name, point in marks.items():
        np.testing.assert_array_equal(back[name], point)


@pytest.mark.parametrize(
    "marks, pattern",
    [
        ({}, "nothing to write"),
        ({"two words": [1, 2, 3]}, "cannot be written"),
        ({"1e3": [1, 2, 3]}, "cannot be written"),
        ({"tip": [1, 2]}, "3 finite numbers"),
        ({"tip": [1, 2, np.inf]}, "3 finite numbers"),
    ],
)
def test_write_landmarks_rejects_what_cannot_be_read_back(tmp_path, marks, pattern):
    with pytest.raises(ValueError, match=pattern):
        write_landmarks(tmp_path / "m.txt", marks)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- properties


@st.composite
def small_meshes(draw):
    n = draw(st.integers(3, 12))
    coordinate = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
    V = draw(hnp.arrays(np.float64, (n, 3), elements=coordinate))
    F = draw(hnp.arrays(np.int64, (draw(st.integers(1, 10)), 3), elements=st.integers(0, n - 1)))
    return V, F


@settings(max_examples=50, deadline=None)
@given(mesh=small_meshes())
def test_random_meshes_round_trip_through_every_format(scratch, mesh):
    V, F = mesh
    for ext in FORMATS:
        path = scratch / f"random{ext}"
        write_mesh(path, V, F)
        assert_same_mesh(read_mesh(path), V, F, ext)


HEADERS = [
    b"",
    b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n",
    b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
    b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n",
    b"#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord Coordinate { point [ ",
    b"OFF\n3 1 0\n",
    b"solid x\nfacet normal 0 0 1\nouter loop\nvertex ",
    b"v 0 0 0\nv 1 0 0\nf ",
]


@settings(max_examples=50, deadline=None)
@given(header=st.sampled_from(HEADERS), garbage=st.binary(max_size=300), ext=st.sampled_from(FORMATS))
def test_garbage_raises_only_mesh_format_error(scratch, header, garbage, ext):
    path = scratch / f"garbage{ext}"
    path.write_bytes(header + garbage)
    try:
        read_mesh(path)
    except MeshFormatError:
        pass


@settings(max_examples=50, deadline=None)
@given(mesh=small_meshes(), ext=st.sampled_from(FORMATS), cut=st.floats(0, 1), flip=st.integers(0, 255))
def test_damaged_files_raise_only_mesh_format_error(scratch, mesh, ext, cut, flip):
    path = scratch / f"damaged{ext}"
    write_mesh(path, *mesh)
    data = path.read_bytes()
    k = int(cut * (len(data) - 1))
    for damaged in (data[:k], data[:k] + bytes([flip]) + data[k + 1:]):
        path.write_bytes(damaged)
        try:
            read_mesh(path)
        except MeshFormatError:
            pass
