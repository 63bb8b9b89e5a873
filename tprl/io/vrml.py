"""VRML 2.0 (VRML97) ``IndexedFaceSet`` meshes, the format of BU-3DFE's ``*_F3D.wrl``.

Only the geometry is read: in each ``IndexedFaceSet`` node, the points of its
``coord Coordinate { point [ ... ] }`` field (or of the ``Coordinate`` node a
``coord USE name`` refers to) and its ``coordIndex [ ... ]``, where each
polygon ends with ``-1`` (the last one may omit it).  Polygons are split into
triangle fans.  Texture coordinates (``texCoord TextureCoordinate { point
[...] }``, ``texCoordIndex``), normals, colours, appearances and transforms
are ignored.  Numbers may be separated by white space, commas or both; ``#``
starts a comment.  Several ``IndexedFaceSet`` nodes are concatenated into one
mesh.

Large files (a BU-3DFE face has some 100,000 points) are parsed with regular
expressions and numpy, never one Python step per number.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import MeshFormatError
from ..files import atomic_write, read_bytes, show, to_floats, to_ints
from ..mesh import FaceMesh
from .checks import check_polygon_sizes, fan_triangulate, line_at, make_mesh, token_line, writable_mesh

__all__ = ["read_vrml", "write_vrml"]

# Comments and strings are blanked out (newlines kept, so positions and line
# numbers stay right) before anything is searched for.
_COMMENT_OR_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"|#[^\r\n]*')
_BLANK = bytes(c if c in (10, 13) else 32 for c in range(256))
_NAME = rb"[^\s{}\[\],\"#]+"
_IFS = re.compile(rb"(?<![\w-])IndexedFaceSet\s*\{")
_COORD = re.compile(
    rb"(?<![\w-])coord\s+(?:(?:DEF\s+" + _NAME + rb"\s+)?Coordinate\s*\{|USE\s+(?P<use>" + _NAME + rb"))"
)
_POINT = re.compile(rb"(?<![\w-])point\s*\[")
_COORD_INDEX = re.compile(rb"(?<![\w-])coordIndex\s*\[")
_BRACE = re.compile(rb"[{}]")


def read_vrml(path) -> FaceMesh:
    """Read the ``IndexedFaceSet`` geometry of a VRML 2.0 file as :func:`tprl.io.read_mesh` does.

    ``V`` holds the points of all ``IndexedFaceSet`` nodes in file order.  A
    missing ``#VRML V2.0`` header, no ``IndexedFaceSet``, a node that is not
    closed, a bad number, a point list whose length is not a multiple of 3, an
    index out of range, a NaN or infinite coordinate or no faces is a
    MeshFormatError that gives the line.
    """
    data = read_bytes(path)
    first_line = data[:256].lstrip(b"\xef\xbb\xbf").split(b"\n", 1)[0].strip()
    if first_line.startswith(b"#VRML") and not first_line.startswith(b"#VRML V2.0"):
        raise MeshFormatError(path, f"only VRML 2.0 is supported, the file is {show(first_line)}", line=1)
    if not first_line.startswith(b"#VRML V2.0"):
        raise MeshFormatError(path, "not a VRML file: it does not begin with '#VRML V2.0 utf8'", line=1)
    text = _COMMENT_OR_STRING.sub(lambda m: m.group().translate(_BLANK), data)
    vertices, faces, polygons = [], [], []
    n_vertices = n_polygons = pos = 0
    while (node := _IFS.search(text, pos)) is not None:
        body_end = _matching_brace(path, text, node.end() - 1, "IndexedFaceSet")
        V = _coordinates(path, text, node.start(), node.end(), body_end)
        counts, flat, corner_tokens, start, stop = _polygons(path, text, node.end(), body_end)
        outside = np.flatnonzero(flat >= len(V))
        if outside.size:
            j = int(outside[0])
            k = int(np.searchsorted(np.cumsum(counts), j, side="right"))
            where = "the file has" if n_vertices == 0 and _IFS.search(text, body_end) is None else \
                "its IndexedFaceSet has"
            raise MeshFormatError(path, f"face {n_polygons + k} refers to vertex {int(flat[j])}, but {where} "
                                        f"{len(V)} vertices (valid indices 0 to {len(V) - 1})",
                                  line=token_line(text, start, stop, int(corner_tokens[j])))
        F, polygon = fan_triangulate(counts, flat)
        vertices.append(V)
        faces.append(F + n_vertices)
        polygons.append(polygon + n_polygons)
        n_vertices, n_polygons, pos = n_vertices + len(V), n_polygons + len(counts), body_end + 1
    if not vertices:
        raise MeshFormatError(path, "the file has no IndexedFaceSet node")
    return make_mesh(path, np.concatenate(vertices), np.concatenate(faces), polygon=np.concatenate(polygons))


def _matching_brace(path, text: bytes, open_pos: int, what: str) -> int:
    """Position of the ``}`` that closes the ``{`` at ``open_pos``."""
    depth = 0
    for brace in _BRACE.finditer(text, open_pos):
        depth += 1 if brace.group() == b"{" else -1
        if depth == 0:
            return brace.start()
    raise MeshFormatError(path, f"the {what} node is never closed (missing '}}')", line=line_at(text, open_pos))


def _list_tokens(path, text: bytes, open_pos: int, end: int, what: str):
    """Tokens of the ``[`` list at ``open_pos`` (closed before ``end``), and where its contents start and stop."""
    stop = text.find(b"]", open_pos, end)
    if stop < 0:
        raise MeshFormatError(path, f"the {what} list is never closed (missing ']')", line=line_at(text, open_pos))
    return text[open_pos + 1:stop].replace(b",", b" ").split(), open_pos + 1, stop


def _coordinates(path, text: bytes, node_start: int, body_start: int, body_end: int) -> np.ndarray:
    """The (n, 3) points of the ``coord`` field of the IndexedFaceSet whose body is given."""
    coord = _COORD.search(text, body_start, body_end)
    if coord is None:
        raise MeshFormatError(path, "an IndexedFaceSet has no 'coord Coordinate { point [ ... ] }' field",
                              line=line_at(text, node_start))
    open_pos = coord.end() - 1
    if coord.group("use"):
        name = coord.group("use")
        target = re.search(rb"(?<![\w-])DEF\s+" + re.escape(name) + rb"\s+Coordinate\s*\{", text)
        if target is None:
            raise MeshFormatError(path, f"'coord USE {show(name)[1:-1]}' refers to no 'DEF ... Coordinate' node",
                                  line=line_at(text, coord.start()))
        open_pos = target.end() - 1
    node_end = _matching_brace(path, text, open_pos, "Coordinate")
    point = _POINT.search(text, open_pos, node_end)
    if point is None:
        raise MeshFormatError(path, "a Coordinate node has no 'point [ ... ]' field", line=line_at(text, open_pos))
    tokens, start, stop = _list_tokens(path, text, point.end() - 1, node_end, "point")
    values = to_floats(path, tokens, "point", locate=lambda k: token_line(text, start, stop, k))
    if values.size % 3:
        raise MeshFormatError(path, f"the point list holds {values.size} numbers, not a multiple of 3 "
                                    "(x y z per point)", line=line_at(text, point.start()))
    V = values.reshape(-1, 3)
    bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise MeshFormatError(path, f"point {i} has a NaN or infinite coordinate {V[i].tolist()}",
                              line=token_line(text, start, stop, 3 * i))
    return V


def _polygons(path, text: bytes, body_start: int, body_end: int):
    """Polygons of a ``coordIndex``: counts (k,), corners (sum(counts),), the token number of each
    corner in the list, and where the list's contents start and stop."""
    field = _COORD_INDEX.search(text, body_start, body_end)
    if field is None:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty, body_start, body_start
    tokens, start, stop = _list_tokens(path, text, field.end() - 1, body_end, "coordIndex")
    index = to_ints(path, tokens, "coordIndex", locate=lambda k: token_line(text, start, stop, k))
    below = np.flatnonzero(index < -1)
    if below.size:
        raise MeshFormatError(path, f"coordIndex holds {int(index[below[0]])}; indices must be 0 or more, and -1 "
                                    "ends a face", line=token_line(text, start, stop, int(below[0])))
    is_end = index == -1
    polygon_of_corner = (np.cumsum(is_end) - is_end)[~is_end]
    counts = np.bincount(polygon_of_corner) if polygon_of_corner.size else np.zeros(0, dtype=np.int64)
    counts = counts[counts > 0].astype(np.int64)  # '-1, -1' (an empty face) is skipped
    corner_tokens, first = np.flatnonzero(~is_end), np.cumsum(counts) - counts
    check_polygon_sizes(path, counts, locate=lambda k: token_line(text, start, stop, int(corner_tokens[first[k]])))
    return counts, index[~is_end], corner_tokens, start, stop


def write_vrml(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as VRML 2.0, one ``Shape { IndexedFaceSet }`` with full-precision points, atomically."""
    mesh = writable_mesh(path, mesh)
    with atomic_write(path) as file:
        file.write(b"#VRML V2.0 utf8\n# written by tprl\nShape {\n  geometry IndexedFaceSet {\n"
                   b"    coord Coordinate {\n      point [\n")
        file.write("".join(f"        {x!r} {y!r} {z!r},\n" for x, y, z in mesh.V.tolist()).encode())
        file.write(b"      ]\n    }\n    coordIndex [\n")
        file.write("".join(f"      {a}, {b}, {c}, -1,\n" for a, b, c in mesh.F.tolist()).encode())
        file.write(b"    ]\n  }\n}\n")
