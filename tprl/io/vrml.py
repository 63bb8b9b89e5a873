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
from ..mesh import FaceMesh
from ._atomic import atomic_write
from ._reading import check_polygon_sizes, fan_triangulate, line_at, make_mesh, read_bytes, show
from ._reading import to_floats, to_ints, token_line
from ._writing import writable_mesh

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
    """Read the ``IndexedFaceSet`` geometry of a VRML 2.0 file.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    mesh : FaceMesh
        ``V`` (n, 3) float64, the points of all ``IndexedFaceSet`` nodes in
        file order, and ``F`` (m, 3) int64, their fan-triangulated polygons,
        named ``str(path)``.

    Raises
    ------
    MeshFormatError
        On a missing ``#VRML V2.0`` header, no ``IndexedFaceSet``, a node that
        is not closed, a bad number, a point list whose length is not a
        multiple of 3, an index out of range, a NaN or infinite coordinate, or
        no faces.
    FileNotFoundError
        If ``path`` does not exist.
    """
    data = read_bytes(path)
    first_line = data[:256].lstrip(b"\xef\xbb\xbf").split(b"\n", 1)[0].strip()
    if not first_line.startswith(b"#VRML V2.0"):
        if first_line.startswith(b"#VRML"):
            raise MeshFormatError(path, f"only VRML 2.0 is supported, the file is {show(first_line)}", line=1)
        raise MeshFormatError(path, "not a VRML file: it does not begin with '#VRML V2.0 utf8'", line=1)
    text = _COMMENT_OR_STRING.sub(lambda m: m.group().translate(_BLANK), data)

    vertices, faces, polygons = [], [], []
    n_vertices = n_polygons = 0
    pos = 0
    while (node := _IFS.search(text, pos)) is not None:
        body_end = _matching_brace(path, text, node.end() - 1, "IndexedFaceSet")
        V = _coordinates(path, text, node.start(), node.end(), body_end)
        counts, flat, index_span = _polygons(path, text, node.end(), body_end)
        outside = np.flatnonzero(flat >= len(V))
        if outside.size:
            j = int(outside[0])
            k = int(np.searchsorted(np.cumsum(counts), j, side="right"))
            alone = n_vertices == 0 and _IFS.search(text, body_end) is None
            where = "the file has" if alone else "its IndexedFaceSet has"
            raise MeshFormatError(
                path,
                f"face {n_polygons + k} refers to vertex {int(flat[j])}, but {where} {len(V)} vertices "
                f"(valid indices 0 to {len(V) - 1})",
                line=_index_line(text, index_span, j),
            )
        F, polygon = fan_triangulate(counts, flat)
        vertices.append(V)
        faces.append(F + n_vertices)
        polygons.append(polygon + n_polygons)
        n_vertices += len(V)
        n_polygons += len(counts)
        pos = body_end + 1
    if not vertices:
        raise MeshFormatError(path, "the file has no IndexedFaceSet node")
    return make_mesh(path, np.concatenate(vertices), np.concatenate(faces), polygon=np.concatenate(polygons))


def _matching_brace(path, text: bytes, open_pos: int, what: str) -> int:
    """Position of the ``}`` that closes the ``{`` at ``open_pos``."""
    depth = 0
    for brace in _BRACE.finditer(text, open_pos):
        if brace.group() == b"{":
            depth += 1
        else:
            depth -= 1
            if depth == 0:
                return brace.start()
    raise MeshFormatError(
        path, f"the {what} node is never closed (missing '}}')", line=line_at(text, open_pos)
    )


def _bracket(path, text: bytes, open_pos: int, end: int, what: str):
    """(start, stop) of the contents of the ``[`` at ``open_pos``, closed before ``end``."""
    close = text.find(b"]", open_pos, end)
    if close < 0:
        raise MeshFormatError(
            path, f"the {what} list is never closed (missing ']')", line=line_at(text, open_pos)
        )
    return open_pos + 1, close


def _coordinates(path, text: bytes, node_start: int, body_start: int, body_end: int) -> np.ndarray:
    """The (n, 3) points of the ``coord`` field of the IndexedFaceSet whose body is given."""
    coord = _COORD.search(text, body_start, body_end)
    if coord is None:
        raise MeshFormatError(
            path, "an IndexedFaceSet has no 'coord Coordinate { point [ ... ] }' field",
            line=line_at(text, node_start),
        )
    if coord.group("use"):
        name = coord.group("use")
        target = re.search(rb"(?<![\w-])DEF\s+" + re.escape(name) + rb"\s+Coordinate\s*\{", text)
        if target is None:
            raise MeshFormatError(
                path, f"'coord USE {show(name)[1:-1]}' refers to no 'DEF ... Coordinate' node",
                line=line_at(text, coord.start()),
            )
        open_pos = target.end() - 1
    else:
        open_pos = coord.end() - 1
    node_end = _matching_brace(path, text, open_pos, "Coordinate")
    point = _POINT.search(text, open_pos, node_end)
    if point is None:
        raise MeshFormatError(
            path, "a Coordinate node has no 'point [ ... ]' field", line=line_at(text, open_pos)
        )
    start, stop = _bracket(path, text, point.end() - 1, node_end, "point")
    tokens = text[start:stop].replace(b",", b" ").split()
    values = to_floats(path, tokens, "point", locate=lambda k: token_line(text, start, stop, k))
    if values.size % 3:
        raise MeshFormatError(
            path, f"the point list holds {values.size} numbers, not a multiple of 3 (x y z per point)",
            line=line_at(text, point.start()),
        )
    V = values.reshape(-1, 3)
    bad = np.flatnonzero(~np.isfinite(V).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise MeshFormatError(
            path, f"point {i} has a NaN or infinite coordinate {V[i].tolist()}",
            line=token_line(text, start, stop, 3 * i),
        )
    return V


def _polygons(path, text: bytes, body_start: int, body_end: int):
    """Polygons of a ``coordIndex``: (counts (k,), corners (sum(counts),), (start, stop) of the list)."""
    field = _COORD_INDEX.search(text, body_start, body_end)
    if field is None:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, (body_start, body_start, empty)
    start, stop = _bracket(path, text, field.end() - 1, body_end, "coordIndex")
    tokens = text[start:stop].replace(b",", b" ").split()
    index = to_ints(path, tokens, "coordIndex", locate=lambda k: token_line(text, start, stop, k))
    below = np.flatnonzero(index < -1)
    if below.size:
        k = int(below[0])
        raise MeshFormatError(
            path, f"coordIndex holds {int(index[k])}; indices must be 0 or more, and -1 ends a face",
            line=token_line(text, start, stop, k),
        )
    is_end = index == -1
    corner = ~is_end
    polygon_of_corner = (np.cumsum(is_end) - is_end)[corner]
    counts = np.bincount(polygon_of_corner) if polygon_of_corner.size else np.zeros(0, dtype=np.int64)
    counts = counts[counts > 0].astype(np.int64)  # '-1, -1' (an empty face) is skipped
    flat = index[corner]
    span = (start, stop, np.flatnonzero(corner))
    first = np.cumsum(counts) - counts
    check_polygon_sizes(path, counts, locate=lambda k: _index_line(text, span, int(first[k])))
    return counts, flat, span


def _index_line(text: bytes, span, j: int) -> int:
    """Line of the ``j``-th corner (not counting the -1 separators) of a coordIndex list."""
    start, stop, corner_tokens = span
    return token_line(text, start, stop, int(corner_tokens[j]))


def write_vrml(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as a VRML 2.0 file with one ``Shape { IndexedFaceSet }``, atomically.

    Parameters
    ----------
    path : str or path-like
    mesh : FaceMesh
        ``V`` (n, 3) float64 is written with full precision as the
        ``point`` list; ``F`` (m, 3) int64 as ``a, b, c, -1`` polygons.
    """
    mesh = writable_mesh(path, mesh)
    with atomic_write(path) as file:
        file.write(
            b"#VRML V2.0 utf8\n# written by tprl\nShape {\n  geometry IndexedFaceSet {\n"
            b"    coord Coordinate {\n      point [\n"
        )
        file.write("".join(f"        {x!r} {y!r} {z!r},\n" for x, y, z in mesh.V.tolist()).encode())
        file.write(b"      ]\n    }\n    coordIndex [\n")
        file.write("".join(f"      {a}, {b}, {c}, -1,\n" for a, b, c in mesh.F.tolist()).encode())
        file.write(b"    ]\n  }\n}\n")
