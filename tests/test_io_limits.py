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
