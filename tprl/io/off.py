"""Object File Format (OFF), the text format of Princeton's shape benchmarks.

Layout: an ``OFF`` keyword (the variants ``COFF``, ``NOFF``, ``CNOFF``,
``STOFF`` ... are read as OFF, their extra vertex columns ignored), a counts
line ``n_vertices n_faces n_edges`` (which may follow the keyword on the same
line), one ``x y z`` line per vertex and one ``c i_1 ... i_c`` line per face
(0-based indices; a trailing colour is ignored).  ``#`` starts a comment.
Polygons are split into triangle fans.  Binary OFF is not supported.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import MeshFormatError
from ..files import atomic_write, parses, read_bytes, show, to_floats, to_ints
from ..mesh import FaceMesh
from .checks import check_polygon_sizes, content_rows, fan_triangulate, make_mesh, writable_mesh

__all__ = ["read_off", "write_off"]

_KEYWORD = re.compile(rb"^(ST)?C?N?(4)?(n)?OFF$")


def read_off(path) -> FaceMesh:
    """Read an OFF file as :func:`tprl.io.read_mesh` does.

    A missing ``OFF`` keyword or counts line, a short or malformed vertex or face
    line, fewer lines than the counts announce, an index out of range, a NaN or
    infinite coordinate or no faces is a MeshFormatError that gives the line.
    """
    data = read_bytes(path)
    mesh = _read_plain_triangles(path, data)
    if mesh is not None:
        return mesh
    rows = content_rows(data)
    if not rows:
        raise MeshFormatError(path, "the file holds only comments")
    (keyword_line, first), body = rows[0], rows[1:]
    match = _KEYWORD.match(first[0])
    if match is None:
        raise MeshFormatError(path, f"not an OFF file: it begins with {show(first[0])}, not 'OFF'", line=keyword_line)
    if match.group(2) or match.group(3):
        raise MeshFormatError(path, f"{show(first[0])}: only 3-dimensional OFF files are supported",
                              line=keyword_line)
    if len(first) > 1 and first[1].upper() == b"BINARY":
        raise MeshFormatError(path, "binary OFF files are not supported", line=keyword_line)
    if len(first) > 1:
        counts_line, counts_tokens = keyword_line, first[1:]
    elif body:
        (counts_line, counts_tokens), body = body[0], body[1:]
    else:
        raise MeshFormatError(path, "the file ends after the OFF keyword; the counts line is missing")
    n_vertices, n_faces = _counts(path, counts_tokens, counts_line)
    if len(body) < n_vertices + n_faces:
        raise MeshFormatError(path, f"the counts line announces {n_vertices} vertices and {n_faces} faces, "
                                    f"but only {len(body)} lines follow it", line=counts_line)
    vertex_rows, face_rows = body[:n_vertices], body[n_vertices:n_vertices + n_faces]
    coords = []
    for lineno, tokens in vertex_rows:
        if len(tokens) < 3:
            raise MeshFormatError(path, f"a vertex line needs x y z, found {len(tokens)} values", line=lineno)
        coords.extend(tokens[:3])
    V = to_floats(path, coords, "vertex coordinate", locate=lambda k: vertex_rows[k // 3][0])
    counts = np.empty(n_faces, dtype=np.int64)
    corners = []
    for k, (lineno, tokens) in enumerate(face_rows):
        c = _face_size(path, tokens[0], lineno)
        if len(tokens) < 1 + c:
            raise MeshFormatError(path, f"a face of {c} vertices needs {c} indices, found {len(tokens) - 1}",
                                  line=lineno)
        counts[k] = c
        corners.extend(tokens[1:1 + c])
    check_polygon_sizes(path, counts, locate=lambda k: face_rows[k][0])
    ends = np.cumsum(counts)
    flat = to_ints(path, corners, "face", locate=lambda k: face_rows[int(np.searchsorted(ends, k, side="right"))][0])
    F, polygon = fan_triangulate(counts, flat)
    return make_mesh(path, V, F, polygon=polygon, locate_vertex=lambda i: vertex_rows[i][0],
                     locate_face=lambda k: face_rows[k][0])


def _read_plain_triangles(path, data: bytes) -> FaceMesh | None:
    """The common case in one pass of numpy (``OFF``, ``nv nf ne``, ``x y z`` rows, ``3 a b c`` rows),
    or None for anything else, errors included: the line by line reader then gives the line."""
    tokens = data.split() if b"#" not in data else []
    if len(tokens) < 4 or tokens[0] != b"OFF" or not all(t.isdigit() and len(t) < 19 for t in tokens[1:3]):
        return None
    n_vertices, n_faces = int(tokens[1]), int(tokens[2])
    if n_vertices <= 0 or n_faces <= 0 or len(tokens) != 4 + 3 * n_vertices + 4 * n_faces:
        return None
    try:
        V = np.array(tokens[4:4 + 3 * n_vertices], dtype=np.float64).reshape(-1, 3)
        table = np.array(tokens[4 + 3 * n_vertices:], dtype=np.int64).reshape(-1, 4)
    except (ValueError, OverflowError):
        return None
    F = table[:, 1:]
    if not (np.all(table[:, 0] == 3) and np.isfinite(V).all() and F.min() >= 0 and F.max() < n_vertices):
        return None
    return make_mesh(path, V, F)


def _counts(path, tokens, lineno):
    if len(tokens) < 2:
        raise MeshFormatError(path, "the counts line needs n_vertices n_faces [n_edges]", line=lineno)
    if any(t.lstrip(b"+").isdigit() and len(t) > 18 for t in tokens[:2]):
        raise MeshFormatError(path, "the counts line announces more vertices or faces than any file holds: "
                                    f"{show(b' '.join(tokens[:2]))}", line=lineno)
    if not (parses(int, tokens[0]) and parses(int, tokens[1])):
        raise MeshFormatError(path, f"the counts line must hold integers, got {show(b' '.join(tokens))}", line=lineno)
    n_vertices, n_faces = int(tokens[0]), int(tokens[1])
    if n_vertices < 0 or n_faces < 0:
        raise MeshFormatError(path, "the counts line holds a negative count", line=lineno)
    return n_vertices, n_faces


def _face_size(path, token, lineno) -> int:
    if not parses(int, token):
        raise MeshFormatError(path, f"a face line must begin with its vertex count, got {show(token)}", line=lineno)
    size = int(token)
    if size < 0:
        raise MeshFormatError(path, f"a face cannot have {size} vertices", line=lineno)
    return size


def write_off(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as an OFF file (full-precision ``x y z`` and ``3 a b c`` lines), atomically."""
    mesh = writable_mesh(path, mesh)
    with atomic_write(path) as file:
        file.write(f"OFF\n{mesh.n_vertices} {mesh.n_faces} 0\n".encode())
        file.write("".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in mesh.V.tolist()).encode())
        file.write("".join(f"3 {a} {b} {c}\n" for a, b, c in mesh.F.tolist()).encode())
