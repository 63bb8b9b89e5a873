"""Inputs that cannot exhaust memory, and strict structure, for every mesh reader and FRGC's .abs(.gz).

A header that announces more records than the file can hold is refused before
anything is allocated for them; gzip input stops at tprl.files.MAX_DECOMPRESSED_BYTES;
VRML's USE shares a point list instead of copying it; braces must balance; and no
message quotes more than a short, escaped excerpt of the file.
"""

from __future__ import annotations

import gzip
import json
import os
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import tprl
import tprl.files
from tprl import surfaces
from tprl.data.frgc import read_abs
from tprl.errors import MeshFormatError
from tprl.files import read_bytes, show
from tprl.io import read_mesh

ABS_HEADER = b"480 rows\n640 columns\npixels (flag X Y Z):\n"
TRIANGLE_WRL = (b"Shape { geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } "
                b"coordIndex [ 0 1 2 ] } }")


def write(path: Path, content: bytes) -> Path:
    path.write_bytes(content)
    return path


def ply_header(fmt: str, n_vertices: int, n_faces: int) -> bytes:
    return (f"ply\nformat {fmt} 1.0\nelement vertex {n_vertices}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {n_faces}\nproperty list uchar int vertex_indices\nend_header\n").encode()


# ---------------------------------------------------------------- gzip


def test_gzip_input_is_refused_once_it_decompresses_past_the_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(tprl.files, "MAX_DECOMPRESSED_BYTES", 3 * 2**20)
    exact = write(tmp_path / "exact.gz", gzip.compress(b"7" * (3 * 2**20)))
    assert read_bytes(exact, gunzip=True) == b"7" * (3 * 2**20)  # the limit itself passes
    over = write(tmp_path / "over.gz", gzip.compress(b"7" * (3 * 2**20 + 1)))
    with pytest.raises(MeshFormatError, match=r"over\.gz: decompresses to more than 3 MiB, the limit") as info:
        read_bytes(over, gunzip=True)
    assert info.value.path == str(over)


def test_a_bomb_of_concatenated_members_stops_at_the_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(tprl.files, "MAX_DECOMPRESSED_BYTES", 2**20)
    member = gzip.compress(b"0 " * 2**18)  # 512 KiB each; gzip allows members one after the other
    path = write(tmp_path / "02463d452.abs.gz", gzip.compress(ABS_HEADER) + member * 64)
    with pytest.raises(MeshFormatError, match=r"decompresses to more than 1 MiB"):
        read_abs(path)
    path = write(tmp_path / "ok.gz", member * 2)
    assert len(read_bytes(path, gunzip=True)) == 2**20  # members are read one after the other


def test_the_limit_leaves_room_for_the_largest_frgc_file(tmp_path):
    worst = b"-999999.000000 " * (3 * 480 * 640)  # every coordinate at its longest
    text = ABS_HEADER + b"1 " * (480 * 640) + worst
    assert 8 * len(text) < tprl.files.MAX_DECOMPRESSED_BYTES
    path = write(tmp_path / "02463d452.abs.gz", gzip.compress(text, compresslevel=1))
    assert read_bytes(path, gunzip=True) == text


@pytest.mark.parametrize("content, pattern", [
    (gzip.compress(b"480 rows\n" * 1000)[:-12], r"cannot be decompressed"),
    (gzip.compress(b"480 rows")[:10] + b"\xff" * 20, r"cannot be decompressed"),
    (gzip.compress(b""), r"the file is empty once decompressed"),
    (gzip.compress(b" \n\n"), r"only white space once decompressed"),
], ids=["truncated", "corrupt", "empty", "white space"])
def test_damaged_or_empty_gzip(tmp_path, content, pattern):
    path = write(tmp_path / "02463d452.abs.gz", content)
    with pytest.raises(MeshFormatError, match=pattern):
        read_abs(path)


def test_without_gunzip_a_gzip_file_is_its_bytes(tmp_path):
    content = gzip.compress(b"abc")
    assert read_bytes(write(tmp_path / "a.gz", content)) == content


# ---------------------------------------------------------------- headers announcing more than the file holds


@pytest.mark.parametrize("name, content, pattern", [
    ("huge.abs", b"999999999 rows\n999999999 columns\npixels (flag X Y Z):\n1 2 3 4\n",
     r"a 999999999 x 999999999 grid needs 4 x 999999998000000001 = \d+ values .*the file holds 4 \(truncated\)"),
    ("digits.abs", b"1" * 900 + b" rows\n640 columns\npixels (flag X Y Z):\n1 2 3 4\n",
     r"line 1: '111111111111\.\.\.' rows: too many for a range image"),
    ("long.abs", b"480 rows " + b"x" * 5000 + b"\n640 columns\npixels\n1\n", r"first 1024 bytes hold fewer than"),
    ("few.abs", b"2 rows\n2 columns\npixels (flag X Y Z):\n" + b"1 " * 15, r"holds 15 \(truncated\)"),
    ("many.abs", b"2 rows\n2 columns\npixels (flag X Y Z):\n" + b"1 " * 17, r"holds 17$"),
])
def test_abs_counts_checked_before_allocating(tmp_path, name, content, pattern):
    with pytest.raises(MeshFormatError, match=pattern):  # not a MemoryError for 4e18 values
        read_abs(write(tmp_path / name, content))


def test_abs_bad_number_gives_its_line(tmp_path):
    content = b"2 rows\n2 columns\npixels (flag X Y Z):\n1 1 1 1\n0 1 0 1\n0 0 1 1\n0 0 zero 1\n"
    with pytest.raises(MeshFormatError, match=r"line 7: values: 'zero' is not a number"):
        read_abs(write(tmp_path / "bad.abs", content))


@pytest.mark.parametrize("name, content, pattern", [
    ("v.ply", ply_header("binary_little_endian", 2_000_000_000, 1) + bytes(40),
     r"truncated: the file \(\d+ bytes\) ends inside record 3 of element 'vertex' \(2000000000 announced\)"),
    ("f.ply", ply_header("binary_little_endian", 3, 2_000_000_000) + bytes(36) + b"\x03" + bytes(12),
     r"ends inside record 13 of element 'face' \(2000000000 announced\)"),
    ("a.ply", ply_header("ascii", 2_000_000_000, 1) + b"0 0 0\n1 0 0\n",
     r"ends inside record 2 of element 'vertex' \(2000000000 announced\)"),
    ("d.ply", ply_header("ascii", 3, 1).replace(b"vertex 3", b"vertex " + b"9" * 5000),
     r"line 3: element 'vertex' announces '99999999999999999999\.\.\.' records, more than any file holds"),
    ("b.stl", b"binary".ljust(80) + struct.pack("<I", 2**32 - 1) + bytes(50),
     r"its header announces 4294967295 triangles \(214748364834 bytes\), but the file has 134 bytes"),
    ("c.off", b"OFF\n2000000000 2000000000 0\n0 0 0\n3 0 0 0\n",
     r"line 2: the counts line announces 2000000000 vertices and 2000000000 faces, but only 2 lines follow"),
    ("d.off", b"OFF\n" + b"9" * 5000 + b" 1 0\n0 0 0\n3 0 0 0\n",
     r"line 2: the counts line announces more vertices or faces than any file holds"),
    ("e.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2000000000 0 1 2\n",
     r"line 6: a face of 2000000000 vertices needs 2000000000 indices, found 3"),
    ("i.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 " + b"9" * 5000 + b"\n", r"line 4: face corner '999"),
])
def test_counts_beyond_the_file_are_refused_before_allocating(tmp_path, name, content, pattern):
    with pytest.raises(MeshFormatError, match=pattern):
        read_mesh(write(tmp_path / name, content))


def test_ply_list_lengths_beyond_the_file_are_refused(tmp_path):
    content = ply_header("binary_little_endian", 3, 1) + bytes(36) + b"\xff" + bytes(12)
    with pytest.raises(MeshFormatError, match=r"ends inside record 0 of element 'face'"):
        read_mesh(write(tmp_path / "list.ply", content))


# ---------------------------------------------------------------- VRML: USE shares, braces balance


def test_vrml_use_shares_the_point_list(tmp_path):
    shapes = b"".join(b"Shape { geometry IndexedFaceSet { coord USE P coordIndex [ %d %d %d -1 ] } }\n"
                      % (k % 4, (k + 1) % 4, (k + 2) % 4) for k in range(300))
    content = (b"#VRML V2.0 utf8\nDEF P Coordinate { point [ 0 0 0, 1 0 0, 0 1 0, 1 1 1 ] }\n" + shapes
               + b"Shape { geometry IndexedFaceSet { coord Coordinate { point [ 5 5 5 6 5 5 5 6 5 ] } "
                 b"coordIndex [ 0 1 2 ] } }\n")
    mesh = read_mesh(write(tmp_path / "use.wrl", content))
    np.testing.assert_array_equal(mesh.V, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1],
                                           [5, 5, 5], [6, 5, 5], [5, 6, 5]])
    assert mesh.F.tolist() == [[k % 4, (k + 1) % 4, (k + 2) % 4] for k in range(300)] + [[4, 5, 6]]


def test_vrml_use_takes_the_latest_def_before_it(tmp_path):
    content = (b"#VRML V2.0 utf8\n"
               b"Shape { geometry IndexedFaceSet { coord DEF P Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] } "
               b"coordIndex [ 0 1 2 ] } }\n"
               b"DEF P Coordinate { point [ 7 7 7 8 7 7 7 8 7 ] }\n"
               b"Shape { geometry IndexedFaceSet { coord USE P coordIndex [ 2 1 0 ] } }\n")
    mesh = read_mesh(write(tmp_path / "redef.wrl", content))
    np.testing.assert_array_equal(mesh.V[3:], [[7, 7, 7], [8, 7, 7], [7, 8, 7]])
    assert mesh.F.tolist() == [[0, 1, 2], [5, 4, 3]]


@pytest.mark.parametrize("content, pattern", [
    (b"#VRML V2.0 utf8\nShape {\n  geometry IndexedFaceSet { coord Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] }\n"
     b"  coordIndex [ 0 1 2 ] }\n", r"line 2: the '\{' of 'Shape' is never closed \(missing '\}'\)$"),
    (b"#VRML V2.0 utf8\n" + TRIANGLE_WRL + b"\n\n}\n", r"line 4: a '\}' closes nothing"),
    (b"#VRML V2.0 utf8\n]\n" + TRIANGLE_WRL + b"\n", r"line 2: a '\]' closes nothing"),
    (b"#VRML V2.0 utf8\n" + TRIANGLE_WRL.replace(b"1 0 ] }", b"1 0\n} }"),
     r"line 3: the '\[' of 'point' \(line 2\) is closed by '\}', not '\]'"),
    (b"#VRML V2.0 utf8\nTransform { children [\n" + TRIANGLE_WRL[:-6] + b"\n",
     r"line 3: the '\[' of 'coordIndex' is never closed \(missing '\]'\); 4 more enclosing it"),
    (b"#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord USE P coordIndex [ 0 1 2 ] } }\n"
     b"DEF P Coordinate { point [ 0 0 0 1 0 0 0 1 0 ] }\n",
     r"line 2: 'coord USE P' refers to no 'DEF \.\.\. Coordinate' node before it"),
])
def test_vrml_structure(tmp_path, content, pattern):
    path = write(tmp_path / "bad.wrl", content)
    with pytest.raises(MeshFormatError, match=pattern) as info:
        read_mesh(path)
    assert info.value.path == str(path)


def test_vrml_braces_in_comments_and_strings_do_not_count(tmp_path):
    content = (b'#VRML V2.0 utf8\n# a comment { [\nShape { appearance Appearance { texture ImageTexture '
               b'{ url "a}b].png" } }\n' + TRIANGLE_WRL[len(b"Shape { "):] + b"\n")
    assert read_mesh(write(tmp_path / "ok.wrl", content)).F.tolist() == [[0, 1, 2]]


# ---------------------------------------------------------------- messages quote a short, escaped excerpt

JUNK = bytes(b for b in range(256) if b not in b" \t\n\r\x0b\x0c{}[]\",#") * 40  # 9.6 KB, no separator
ASCII_JUNK = bytes(b for b in range(128) if b not in b" \t\n\r\x0b\x0c") * 80


@pytest.mark.parametrize("name, content", [
    ("a.obj", b"v 0 0 " + JUNK + b"\nf 1 1 1\n"),
    ("b.obj", b"v 0 0 0\nf 1 " + JUNK + b" 1\n"),
    ("a.off", JUNK + b"\n"),
    ("b.off", b"OFF\n1 1 0\n0 0 " + JUNK + b"\n3 0 0 0\n"),
    ("c.off", b"OFF\n" + JUNK + b" 1 0\n"),
    ("a.ply", b"ply\nformat ascii 1.0\n" + ASCII_JUNK + b"\nend_header\n"),
    ("b.ply", b"ply\nformat " + ASCII_JUNK + b" 1.0\nend_header\n"),
    ("c.ply", ply_header("ascii", 1, 1) + ASCII_JUNK + b" 0 0\n3 0 0 0\n"),
    ("d.ply", ply_header("ascii", 1, 1).replace(b"property float x", b"property float " + ASCII_JUNK)),
    ("a.stl", b"solid x\nouter loop\nvertex 0 0 " + JUNK + b"\nvertex 0 0 0\nvertex 0 0 0\nendloop\n"),
    ("a.wrl", b"#VRML V1.0 " + JUNK + b"\n"),
    ("b.wrl", b"#VRML V2.0 utf8\n" + TRIANGLE_WRL.replace(b"0 1 0 ]", b"0 1 " + JUNK + b" ]")),
    ("c.wrl", b"#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord USE " + JUNK + b" } }\n"),
    ("a.abs", ABS_HEADER.replace(b"480", b"1").replace(b"640", b"1") + b"1 2 3 " + JUNK + b"\n"),
])
def test_messages_quote_a_short_escaped_excerpt(tmp_path, name, content):
    path = write(tmp_path / name, content)
    with pytest.raises(MeshFormatError) as info:
        read_abs(path) if name.endswith(".abs") else read_mesh(path)
    message = info.value.message
    assert message.isascii() and message.isprintable(), message
    assert len(message) < 140, message  # the excerpt is at most 40 characters (it was up to 16 KB)


def test_show():
    assert show(b"1.5") == "'1.5'"
    assert show(b"\x00\x1b[31m\xff") == "'\\x00\\x1b[31m\\xff'"
    assert show(b"a'b\\c") == "'a\\'b\\\\c'"
    assert show(b"x" * 100) == "'" + "x" * 40 + "...'"
    assert show(b"\x00" * 100) == "'" + "\\x00" * 10 + "...'"  # 40 characters once escaped
    assert show("caf\u00e9") == "'caf\\xc3\\xa9'"


# ---------------------------------------------------------------- peak memory of the two amplification cases

PEAK_LIMIT_MB = 300

CHILD = """
import json, resource, sys
import tprl, tprl.io, tprl.data.frgc
from tprl.errors import MeshFormatError
case, path = sys.argv[1], sys.argv[2]
result = {}
try:
    if case == "abs":
        tprl.data.frgc.read_abs(path)
    else:
        mesh = tprl.io.read_mesh(path)
        result["shape"] = [list(mesh.V.shape), list(mesh.F.shape)]
except MeshFormatError as exc:
    result["error"] = exc.message
try:  # Linux: this process's own high-water mark (ru_maxrss would start from the forking pytest's size)
    with open("/proc/self/status") as status:
        peak_kib = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
    result["peak_mb"] = peak_kib / 1024
except OSError:  # macOS: ru_maxrss in bytes
    result["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
print(json.dumps(result))
"""


def _peak(case: str, path: Path) -> dict:
    """Read ``path`` in a fresh interpreter; what it returned and its peak resident memory."""
    pytest.importorskip("resource")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(tprl.__file__).parents[1]),
                                                       os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(CHILD), case, str(path)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


def test_peak_memory_of_a_gzip_bomb(tmp_path):
    member = gzip.compress(b"0 " * 2**23, compresslevel=9)  # 16 MiB in some 16 KB
    path = tmp_path / "02463d452.abs.gz"
    with open(path, "wb") as file:
        file.write(gzip.compress(ABS_HEADER))
        for _ in range(128):  # 2 GiB decompressed
            file.write(member)
    assert path.stat().st_size < 3 * 2**20
    result = _peak("abs", path)
    print(f"\ngzip bomb ({path.stat().st_size / 2**20:.1f} MB -> 2 GiB): peak {result['peak_mb']:.0f} MB")
    assert "decompresses to more than 128 MiB" in result["error"]
    assert result["peak_mb"] < PEAK_LIMIT_MB


def test_peak_memory_of_300_uses_of_a_100k_point_list(tmp_path):
    points = b" ".join(b"%d.5 %d.25 %d.125," % (i % 997, i % 991, i % 983) for i in range(100_000))
    shape = b"Shape { geometry IndexedFaceSet { coord USE P coordIndex [ 0 1 2 -1 ] } }\n"
    path = write(tmp_path / "use.wrl", b"#VRML V2.0 utf8\nDEF P Coordinate { point [ " + points + b" ] }\n"
                 + shape * 300)
    result = _peak("mesh", path)
    print(f"\n300 USE of 100k points ({path.stat().st_size / 2**20:.1f} MB): peak {result['peak_mb']:.0f} MB")
    assert result["shape"] == [[100_000, 3], [300, 3]]
    assert result["peak_mb"] < PEAK_LIMIT_MB


# ---------------------------------------------------------------- the budget: what a reader builds
#
# tprl.io.budget: every reader counts what a file would give before it allocates the arrays for it.
# First with budgets made small, in this process; then at the real budget, in a fresh interpreter whose
# peak memory is measured: files that exceed it, small on disk, are refused for a few MB; the largest
# input under the 128 MiB cap that each reader accepts stays under 500 MB.

import tprl.io.budget as budget  # noqa: E402  (the section's own import)
import tprl.io.checks  # noqa: E402
from tprl.io.rangegrid import grid_mesh  # noqa: E402

BUDGET_PEAK_MB = 500  # what no input under 128 MiB may make a reader's process exceed
REFUSED_PEAK_MB = 250  # a file refused by the budget: the interpreter and the file, not the mesh
CAP = tprl.files.MAX_DECOMPRESSED_BYTES


def obj_text(n_vertices: int, faces: bytes = b"f 1 2 3\n") -> bytes:
    return b"v 0 0 0\nv 1 0 0\nv 0 1 0\n" + b"v 0 0 1\n" * (n_vertices - 3) + faces


def wrl_text(n_points: int, index: bytes = b"0 1 2 -1") -> bytes:
    return (b"#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord Coordinate { point [ "
            + b"0 0 0, 1 0 0, 0 1 0, " + b"0 0 1, " * (n_points - 3) + b"] } coordIndex [ " + index + b" ] } }\n")


def stl_binary(corners: np.ndarray) -> bytes:
    """A binary STL of the (n, 3, 3) float32 corners."""
    records = np.zeros(len(corners), dtype=[("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
    records["corners"] = corners
    return b"binary".ljust(80) + struct.pack("<I", len(corners)) + records.tobytes()


def bnt_grid(rows: int, cols: int) -> bytes:
    """A Bosphorus range image: a tilted plane, every point valid."""
    y, x = np.mgrid[0:rows, 0:cols].astype(np.float64)
    head = struct.pack("<HHdH", rows, cols, -1e9, 7) + b"img.png" + struct.pack("<I", 5 * rows * cols)
    return head + np.concatenate([a.ravel() for a in (x, y, 0.01 * x, x, y)]).astype("<f8").tobytes()


def abs_grid(rows: int, cols: int, value: bytes = b"12.5 ") -> bytes:
    """An FRGC range image: every point valid, every coordinate ``value``."""
    return (b"%d rows\n%d columns\npixels (flag X Y Z):\n" % (rows, cols) + b"1 " * (rows * cols)
            + value * (3 * rows * cols))


SMALL_BUDGET = [  # (file, content, {budget constant: small value}, message)
    ("v.obj", obj_text(6), {"MAX_VERTICES": 5},
     r"v\.obj, line 6: this line defines vertex 6: more than the 5 vertices tprl reads \(tprl\.io\.budget\."
     r"MAX_VERTICES\); decimate it first"),
    ("f.obj", obj_text(4, b"f 1 2 3 4\nf 1 2 3 4\n"), {"MAX_TRIANGLES": 3},
     r"line 6: the faces up to this line split into 4 triangles: more than the 3 triangles tprl reads"),
    ("v.off", b"OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n", {"MAX_VERTICES": 3},
     r"line 2: the counts line announces 4 vertices: more than the 3 vertices"),
    ("f.off", b"OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 2 3\n3 0 1 2\n", {"MAX_TRIANGLES": 2},
     r"line 8: the faces up to this line split into 3 triangles: more than the 2 triangles"),
    ("a.ply", ply_header("ascii", 4, 1) + b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n", {"MAX_VERTICES": 3},
     r"line 3: its header announces 4 vertices: more than the 3 vertices"),
    ("b.ply", ply_header("binary_little_endian", 3, 2) + bytes(36) + (b"\x03" + bytes(12)) * 2, {"MAX_TRIANGLES": 1},
     r"line 7: its header announces 2 faces: more than the 1 triangles"),
    ("c.ply", ply_header("binary_little_endian", 4, 1) + bytes(48) + b"\x04" + bytes(16), {"MAX_TRIANGLES": 1},
     r"its 1 faces split into 2 triangles: more than the 1 triangles"),
    ("d.ply", ply_header("ascii", 4, 2) + b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n4 0 1 2 3\n", {"MAX_TRIANGLES": 2},
     r"its faces split into more than 2 triangles: more than the 2 triangles"),
    ("b.stl", stl_binary(np.zeros((3, 3, 3), dtype=np.float32)), {"MAX_TRIANGLES": 2},
     r"its header announces 3 triangles: more than the 2 triangles"),
    ("c.stl", stl_binary(np.arange(27, dtype=np.float32).reshape(3, 3, 3)), {"MAX_VERTICES": 8},
     r"its 9 corners are 9 distinct points: more than the 8 vertices"),
    ("a.stl", b"solid x\n" + b"outer loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\n" * 3,
     {"MAX_TRIANGLES": 2},
     r"the file has 3 facets: more than the 2 triangles"),
    ("v.wrl", wrl_text(6), {"MAX_VERTICES": 5},
     r"line 2: the file's point 5 \(counted from 0\) is on this line: more than the 5 vertices"),
    ("f.wrl", wrl_text(4, b"0 1 2 3 -1 0 1 2 3 -1"), {"MAX_TRIANGLES": 3},
     r"line 2: the faces up to this line split into 4 triangles: more than the 3 triangles"),
    ("b.wrl", TRIANGLE_WRL.join([b"#VRML V2.0 utf8\nGroup { children [ ", b" ] }\n"]), {"MAX_VRML_BRACKETS": 13},
     r"the file has 14 braces and brackets, more than the 13 tprl reads \(tprl\.io\.budget\.MAX_VRML_BRACKETS\)"),
    ("r.bnt", bnt_grid(4, 5), {"MAX_GRID_POINTS": 19},
     r"r\.bnt: a 4 x 5 range image has 20 points, more than the 19 tprl triangulates \(tprl\.io\.budget\."
     r"MAX_GRID_POINTS\); crop or subsample it first"),
    ("r.abs", abs_grid(4, 5), {"MAX_GRID_POINTS": 19}, r"r\.abs: a 4 x 5 range image has 20 points"),
    ("r.abs.gz", gzip.compress(abs_grid(4, 5)), {"MAX_GRID_POINTS": 19}, r"r\.abs\.gz: a 4 x 5 range image"),
    ("l.obj", obj_text(3, b"# " + b"x" * 100 + b"\nf 1 2 3\n"), {"MAX_LINE_BYTES": 100},
     r"l\.obj, line 4: the line is longer than 100 bytes \(tprl\.io\.budget\.MAX_LINE_BYTES\)"),
    ("l.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2 " + b"7 " * 60 + b"\n", {"MAX_LINE_BYTES": 100},
     r"l\.off, line 6: the line is longer than 100 bytes"),
    ("l.ply", ply_header("ascii", 3, 1).replace(b"end_header", b"comment " + b"x" * 300 + b"\nend_header"),
     {"MAX_LINE_BYTES": 250}, r"l\.ply, line 9: the line is longer than 250 bytes"),
    ("h.ply", ply_header("ascii", 3, 1).replace(b"end_header", b"comment x\n" * 30 + b"end_header"),
     {"MAX_LINE_BYTES": 250}, r"line 19: the header is longer than 250 bytes \(tprl\.io\.budget\.MAX_LINE_BYTES\)"),
]


@pytest.mark.parametrize("name, content, limits, pattern", SMALL_BUDGET, ids=[case[0] for case in SMALL_BUDGET])
def test_what_exceeds_the_budget_is_refused_with_its_count_and_the_budget(tmp_path, monkeypatch, name, content,
                                                                           limits, pattern):
    for constant, value in limits.items():
        monkeypatch.setattr(budget, constant, value)
    path = write(tmp_path / name, content)
    with pytest.raises(MeshFormatError, match=pattern) as info:
        read_mesh(path)
    assert info.value.path == str(path) and "\n" not in str(info.value)


@pytest.mark.parametrize("name, content", [case[:2] for case in SMALL_BUDGET if case[0][0] not in "lh"],
                         ids=[case[0] for case in SMALL_BUDGET if case[0][0] not in "lh"])
def test_the_same_files_are_read_within_the_budget(tmp_path, name, content):
    assert read_mesh(write(tmp_path / name, content)).n_faces >= 1


def test_a_header_beyond_the_file_is_truncated_before_it_is_beyond_the_budget(tmp_path):
    path = write(tmp_path / "t.ply", ply_header("binary_little_endian", budget.MAX_VERTICES + 1, 1) + bytes(100))
    with pytest.raises(MeshFormatError, match=r"truncated: the file \(\d+ bytes\) ends inside record 8 of element"):
        read_mesh(path)
    path = write(tmp_path / "t.off", b"OFF\n%d 1 0\n0 0 0\n1 0 0\n" % (budget.MAX_VERTICES + 1))
    with pytest.raises(MeshFormatError, match=r"announces 3000001 vertices and 1 faces, but only 2 lines follow"):
        read_mesh(path)


def test_the_grid_budget_holds_for_grids_passed_to_grid_mesh(monkeypatch):
    monkeypatch.setattr(budget, "MAX_GRID_POINTS", 11)
    y, x = np.mgrid[0:3, 0:4].astype(float)
    with pytest.raises(MeshFormatError, match=r"scan: a 3 x 4 range image has 12 points, more than the 11"):
        grid_mesh(np.stack([x, y, 0 * x], axis=-1), np.ones((3, 4), dtype=bool), name="scan")


def test_the_budget_accepts_every_real_face_scan():
    assert budget.MAX_GRID_POINTS >= 1920 * 1080 > 640 * 480  # an HD structured-light grid; FRGC's
    assert budget.MAX_VERTICES >= 2_000_000 and budget.MAX_TRIANGLES >= 2 * budget.MAX_VERTICES
    assert 2 * budget.MAX_GRID_POINTS <= budget.MAX_TRIANGLES and budget.MAX_GRID_POINTS <= budget.MAX_VERTICES


def test_text_is_parsed_a_block_at_a_time_whatever_the_block_size(tmp_path, monkeypatch):
    # blocks of 7 bytes split every line, token and number: the same mesh as in one block
    sphere = tprl.FaceMesh(*surfaces.icosphere(1.0, subdivisions=2))
    ascii_ply = tmp_path / "a.ply"
    ascii_ply.write_bytes(ply_header("ascii", len(sphere.V), len(sphere.F)).replace(b"float", b"double")
                          + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in sphere.V.tolist()).encode()
                          + "".join(f"3 {a} {b} {c}\n" for a, b, c in sphere.F.tolist()).encode())
    paths = [ascii_ply]
    for ext in (".obj", ".off", ".wrl", ".stl"):
        paths.append(tmp_path / f"m{ext}")
        tprl.io.write_mesh(paths[-1], sphere)
    whole = [read_mesh(path) for path in paths]
    monkeypatch.setattr(tprl.files, "_STEP", 7)
    monkeypatch.setattr(tprl.io.checks, "BLOCK_BYTES", 7)
    monkeypatch.setattr(budget, "MAX_LINE_BYTES", 2000)  # the PLY header is read up to here at once
    for path, mesh in zip(paths, whole):
        again = read_mesh(path)
        np.testing.assert_array_equal(again.V, mesh.V)
        np.testing.assert_array_equal(again.F, mesh.F)


# the files refused at the real budget, small on disk, in a fresh interpreter


def _ply_beyond_the_budget() -> bytes:  # 1-byte coordinates: 3 bytes a vertex
    n = budget.MAX_VERTICES + 1
    header = ply_header("binary_little_endian", n, 1).replace(b"float", b"char")
    return header + bytes(3 * n) + b"\x03" + bytes(12)


def _stl_beyond_the_budget() -> bytes:  # every corner a point of its own
    n = budget.MAX_VERTICES // 3 + 1
    return stl_binary(np.arange(9 * n, dtype=np.float32).reshape(n, 3, 3))


def _obj_beyond_the_budget() -> bytes:  # polygons of 400,000 corners: 6 million triangles in 12 MB
    polygon = b"f" + b" 1 2 3" * 133_334 + b"\n"
    return obj_text(3, polygon * (budget.MAX_TRIANGLES // len(polygon.split()) + 2))


REFUSED = [  # (file, content, message)
    ("02463d452.abs.gz", lambda: gzip.compress(b"2800 rows\n3000 columns\npixels (flag X Y Z):\n"
                                               + b"0 " * (4 * 2800 * 3000), compresslevel=9),
     "a 2800 x 3000 range image has 8400000 points, more than the 3000000 tprl triangulates"),
    ("v.ply", _ply_beyond_the_budget, "its header announces 3000001 vertices: more than the 3000000 vertices"),
    ("c.stl", _stl_beyond_the_budget,
     "its 3000003 corners are 3000003 distinct points: more than the 3000000 vertices"),
    ("f.obj", _obj_beyond_the_budget, "triangles: more than the 6000000 triangles tprl reads"),
    ("v.off", lambda: b"OFF\n%d 1 0\n" % (budget.MAX_VERTICES + 1) + b"0 0 0\n" * (budget.MAX_VERTICES + 1)
     + b"3 0 1 2\n", "the counts line announces 3000001 vertices: more than the 3000000 vertices"),
    ("v.wrl", lambda: wrl_text(budget.MAX_VERTICES + 1),
     "the file's point 3000000 (counted from 0) is on this line: more than the 3000000 vertices"),
    ("b.wrl", lambda: b"#VRML V2.0 utf8\nGroup { children [ " + b"Group { } " * 500_000 + b"] }\n",
     "the file has 1000004 braces and brackets, more than the 1000000 tprl reads"),
    ("bs000_N_N_0.bnt", lambda: bnt_grid(1733, 1732),  # not small: a .bnt takes 40 bytes a point, 115 MB here
     "a 1733 x 1732 range image has 3001556 points, more than the 3000000 tprl triangulates"),
]


@pytest.mark.parametrize("name, make, message", REFUSED, ids=[case[0] for case in REFUSED])
def test_peak_memory_of_a_file_beyond_the_budget(tmp_path, name, make, message):
    path = write(tmp_path / name, make())
    result = _peak("mesh", path)
    print(f"\n{name} ({path.stat().st_size / 2**20:.1f} MB): refused, peak {result['peak_mb']:.0f} MB")
    assert message in result["error"]
    assert result["peak_mb"] < REFUSED_PEAK_MB


# the largest input under the cap that each reader accepts: as many vertices and triangles as the budget
# allows, the rest of the 128 MiB comments or elements that are read and skipped


def _filled(head: bytes, tail: bytes, line: bytes) -> bytes:
    """``head``, copies of ``line`` up to just under 128 MiB, ``tail``."""
    return head + line * ((CAP - 2**16 - len(head) - len(tail)) // len(line)) + tail


def _largest_obj(quads: bool) -> bytes:
    faces = b"f 1 2 3 4\n" * (budget.MAX_TRIANGLES // 2) if quads else b"f 1 2 3\n" * budget.MAX_TRIANGLES
    return _filled(b"v 0 0 0\n" * budget.MAX_VERTICES, faces, b"# " + b"-" * 60 + b"\n")


def _largest_off() -> bytes:
    head = b"OFF\n%d %d 0\n" % (budget.MAX_VERTICES, budget.MAX_TRIANGLES) + b"0 0 0\n" * budget.MAX_VERTICES
    return _filled(head, b"3 0 1 2\n" * budget.MAX_TRIANGLES, b"# " + b"-" * 60 + b"\n")


def _largest_ply(fmt: str, mixed: bool = False) -> bytes:
    n_faces = 2 * (budget.MAX_TRIANGLES // 3) if mixed else budget.MAX_TRIANGLES
    if fmt == "ascii":
        body = b"0 0 0\n" * budget.MAX_VERTICES + b"3 0 1 2\n" * n_faces
        junk, record = (CAP - 2**16 - len(body)) // 2, b"0\n"
    else:
        faces = (b"\x03\x00\x01\x02\x04\x00\x01\x02\x03" * (n_faces // 2)) if mixed else b"\x03\x00\x01\x02" * n_faces
        body = bytes(12 * budget.MAX_VERTICES) + faces
        junk, record = CAP - 2**16 - len(body), b"\x00"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex {budget.MAX_VERTICES}\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {n_faces}\nproperty list uchar uchar vertex_indices\n"
              f"element junk {junk}\nproperty uchar a\nend_header\n").encode()
    return header + body + record * junk


def _largest_stl_binary() -> bytes:  # as many facets as 128 MiB hold, over all the distinct corners allowed
    n = (CAP - 84) // 50
    rng = np.random.default_rng(0)
    points = rng.random((budget.MAX_VERTICES, 3), dtype=np.float32)
    corners = points[rng.integers(0, budget.MAX_VERTICES, 3 * n)]
    corners[:budget.MAX_VERTICES] = points
    return stl_binary(corners.reshape(n, 3, 3))


def _largest_stl_ascii() -> bytes:  # 1.79 million facets over 3 million distinct corners: 128 MiB
    n = 1_790_000
    corner = np.arange(3 * n) % budget.MAX_VERTICES
    facets = (b"outer loop\nvertex %d 0 0\nvertex %d 0 0\nvertex %d 0 0\nendloop\n" % tuple(corner[k:k + 3])
              for k in range(0, 3 * n, 3))
    return b"solid x\n" + b"".join(facets) + b"endsolid x\n"


def _largest_wrl() -> bytes:
    head = (b"#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coord Coordinate { point [ "
            + b"0 0 0," * budget.MAX_VERTICES + b" ] }\n")
    return _filled(head, b"coordIndex [ " + b"0 1 2 -1 " * budget.MAX_TRIANGLES + b" ] } }\n",
                   b"# " + b"-" * 60 + b"\n")


def _largest_grid() -> tuple:  # every point valid: as many vertices and twice as many triangles
    return 1500, budget.MAX_GRID_POINTS // 1500


LARGEST = [  # (file, content); every one at most 128 MiB
    ("triangles.obj", lambda: _largest_obj(False)),
    ("quads.obj", lambda: _largest_obj(True)),
    ("m.off", _largest_off),
    ("ascii.ply", lambda: _largest_ply("ascii")),
    ("binary.ply", lambda: _largest_ply("binary_little_endian")),
    ("mixed.ply", lambda: _largest_ply("binary_little_endian", mixed=True)),
    ("binary.stl", _largest_stl_binary),
    ("ascii.stl", _largest_stl_ascii),
    ("m.wrl", _largest_wrl),
    ("02463d452.abs.gz", lambda: gzip.compress(abs_grid(*_largest_grid(), value=b"-12.456789012 "), compresslevel=1)),
    ("bs000_N_N_0.bnt", lambda: bnt_grid(*_largest_grid())),
]


@pytest.mark.slow(reason="writes and reads a file of up to 128 MiB with millions of vertices: 5 to 30 s each")
@pytest.mark.parametrize("name, make", LARGEST, ids=[case[0] for case in LARGEST])
def test_peak_memory_of_the_largest_input_under_the_cap(tmp_path, name, make):
    content = make()
    unpacked = len(gzip.decompress(content)) if name.endswith(".gz") else len(content)
    assert unpacked <= CAP
    path = write(tmp_path / name, content)
    del content
    result = _peak("mesh", path)
    print(f"\n{name} ({unpacked / 2**20:.0f} MiB): {result.get('shape')}, peak {result['peak_mb']:.0f} MB")
    assert "error" not in result, result["error"]
    (n, _), (m, _) = result["shape"]
    assert n >= 0.99 * budget.MAX_VERTICES or name.endswith(".stl") and n == budget.MAX_VERTICES
    assert result["peak_mb"] < BUDGET_PEAK_MB
