"""VRML 2.0 (VRML97) ``IndexedFaceSet`` meshes, the format of BU-3DFE's ``*_F3D.wrl``.

Only the geometry is read: in each ``IndexedFaceSet`` node, the points of its
``coord Coordinate { point [ ... ] }`` field (or of the ``Coordinate`` node a
``coord USE name`` refers to) and its ``coordIndex [ ... ]``, where each
polygon ends with ``-1`` (the last one may omit it).  Polygons are split into
triangle fans.  Texture coordinates (``texCoord TextureCoordinate { point
[...] }``, ``texCoordIndex``), normals, colours, appearances and transforms
are ignored.  Numbers may be separated by white space, commas or both; ``#``
starts a comment.  Several ``IndexedFaceSet`` nodes are concatenated into one
mesh; a ``Coordinate`` node that several of them use (``DEF`` once, ``USE``
after) is read once and its points are shared, so 300 ``USE`` of one point
list cost what one does.  Every ``{`` and ``[`` of the file must be closed by
its partner: an unclosed or stray brace is reported with its line.

Large files (a BU-3DFE face has some 100,000 points) are parsed with regular
expressions and numpy, never one Python step per number.
"""

from __future__ import annotations

import bisect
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
_DEF_COORDINATE = re.compile(rb"(?<![\w-])DEF\s+(" + _NAME + rb")\s+Coordinate\s*\{")
_POINT = re.compile(rb"(?<![\w-])point\s*\[")
_COORD_INDEX = re.compile(rb"(?<![\w-])coordIndex\s*\[")
_PARTNER = {ord("{"): "}", ord("["): "]"}
_WORD_BEFORE = re.compile(rb"(" + _NAME + rb")\s*$")


def read_vrml(path) -> FaceMesh:
    """Read the ``IndexedFaceSet`` geometry of a VRML 2.0 file as :func:`tprl.io.read_mesh` does.

    ``V`` holds the points of the ``Coordinate`` nodes the ``IndexedFaceSet``
    nodes use, each node once, in the order they are first used.  A missing
    ``#VRML V2.0`` header, an unclosed or stray brace or bracket, no
    ``IndexedFaceSet``, a ``USE`` of no earlier ``DEF``, a bad number, a point
    list whose length is not a multiple of 3, an index out of range, a NaN or
    infinite coordinate or no faces is a MeshFormatError that gives the line.
    """
    data = read_bytes(path)
    first_line = data[:256].lstrip(b"\xef\xbb\xbf").split(b"\n", 1)[0].strip()
    if first_line.startswith(b"#VRML") and not first_line.startswith(b"#VRML V2.0"):
        raise MeshFormatError(path, f"only VRML 2.0 is supported, the file is {show(first_line)}", line=1)
    if not first_line.startswith(b"#VRML V2.0"):
        raise MeshFormatError(path, "not a VRML file: it does not begin with '#VRML V2.0 utf8'", line=1)
    text = _COMMENT_OR_STRING.sub(lambda m: m.group().translate(_BLANK), data)
    closing = _Partners(path, text)
    definitions = {}  # name: open positions of its 'DEF name Coordinate {' nodes, in file order
    for match in _DEF_COORDINATE.finditer(text):
        definitions.setdefault(match.group(1), []).append(match.end() - 1)
    vertices, faces, polygons = [], [], []
    used = {}  # open position of a Coordinate node read: (index of its first point in V, number of points)
    n_vertices = n_polygons = pos = 0
    while (node := _IFS.search(text, pos)) is not None:
        body_end = closing[node.end() - 1]
        coordinate = _coordinate_node(path, text, node.start(), node.end(), body_end, definitions)
        if coordinate not in used:
            V = _points(path, text, coordinate, closing)
            vertices.append(V)
            used[coordinate] = (n_vertices, len(V))
            n_vertices += len(V)
        first, n_points = used[coordinate]
        counts, flat, corner_tokens, start, stop = _polygons(path, text, node.end(), body_end, closing)
        outside = np.flatnonzero(flat >= n_points)
        if outside.size:
            j = int(outside[0])
            k = int(np.searchsorted(np.cumsum(counts), j, side="right"))
            where = "the file has" if pos == 0 and _IFS.search(text, body_end) is None else \
                "its IndexedFaceSet has"
            raise MeshFormatError(path, f"face {n_polygons + k} refers to vertex {int(flat[j])}, but {where} "
                                        f"{n_points} vertices (valid indices 0 to {n_points - 1})",
                                  line=token_line(text, start, stop, int(corner_tokens[j])))
        F, polygon = fan_triangulate(counts, flat)
        faces.append(F + first)
        polygons.append(polygon + n_polygons)
        n_polygons, pos = n_polygons + len(counts), body_end + 1
    if not vertices:
        raise MeshFormatError(path, "the file has no IndexedFaceSet node")
    return make_mesh(path, np.concatenate(vertices), np.concatenate(faces), polygon=np.concatenate(polygons))


class _Partners:
    """The closing partner of every ``{`` and ``[`` of ``text``, found in one vectorized pass.

    ``partners[p]`` is the position of the ``}`` or ``]`` that closes the
    bracket at ``p``.  A closing bracket with nothing open before it, an
    opening one never closed, or a ``{`` closed by ``]`` (or ``[`` by ``}``)
    is a MeshFormatError giving its line.
    """

    def __init__(self, path, text: bytes):
        codes = np.frombuffer(text, dtype=np.uint8)
        at = np.flatnonzero((codes == ord("{")) | (codes == ord("}")) | (codes == ord("[")) | (codes == ord("]")))
        opens = (codes[at] == ord("{")) | (codes[at] == ord("["))
        depth = np.cumsum(np.where(opens, 1, -1).astype(np.int32))  # after each bracket
        stray = np.flatnonzero(depth < 0)
        if stray.size:
            p = int(at[stray[0]])
            raise MeshFormatError(path, f"a '{chr(text[p])}' closes nothing: no '{{' or '[' is open before it",
                                  line=line_at(text, p))
        if depth.size and depth[-1] > 0:
            below = np.flatnonzero(depth == depth[-1] - 1)  # the innermost unclosed one opens right after
            p = int(at[below[-1] + 1 if below.size else 0])
            more = f"; {int(depth[-1]) - 1} more enclosing it are not closed either" if depth[-1] > 1 else ""
            raise MeshFormatError(path, f"the '{chr(text[p])}' of {_opener(text, p)} is never closed (missing "
                                        f"'{_PARTNER[text[p]]}'){more}", line=line_at(text, p))
        level = np.where(opens, depth, depth + 1)  # a bracket and its partner share a level
        order = np.argsort(level, kind="stable")  # at each level: opening, closing, opening, closing ...
        first, second = at[order[0::2]], at[order[1::2]]
        wrong = np.flatnonzero((codes[first] == ord("{")) != (codes[second] == ord("}")))
        if wrong.size:
            k = wrong[np.argmin(second[wrong])]
            p, q = int(first[k]), int(second[k])
            opened = "" if line_at(text, p) == line_at(text, q) else f" (line {line_at(text, p)})"
            raise MeshFormatError(path, f"the '{chr(text[p])}' of {_opener(text, p)}{opened} is closed by "
                                        f"'{chr(text[q])}', not '{_PARTNER[text[p]]}'", line=line_at(text, q))
        by_opening = np.argsort(first)
        self.openings, self.partners = first[by_opening], second[by_opening]

    def __getitem__(self, open_pos: int) -> int:
        return int(self.partners[np.searchsorted(self.openings, open_pos)])


def _opener(text: bytes, pos: int) -> str:
    """What the bracket at ``pos`` opens, for messages: the word before it (``Shape``, ``point``)."""
    word = _WORD_BEFORE.search(text, max(pos - 80, 0), pos)
    return show(word.group(1)) if word else "a node"


def _coordinate_node(path, text: bytes, node_start: int, body_start: int, body_end: int, definitions) -> int:
    """The position of the ``{`` of the Coordinate node the IndexedFaceSet whose body is given uses."""
    coord = _COORD.search(text, body_start, body_end)
    if coord is None:
        raise MeshFormatError(path, "an IndexedFaceSet has no 'coord Coordinate { point [ ... ] }' field",
                              line=line_at(text, node_start))
    if not coord.group("use"):
        return coord.end() - 1
    name = coord.group("use")
    earlier = definitions.get(name, [])[:bisect.bisect_left(definitions.get(name, []), coord.start())]
    if not earlier:
        raise MeshFormatError(path, f"'coord USE {show(name)[1:-1]}' refers to no 'DEF ... Coordinate' node "
                                    "before it", line=line_at(text, coord.start()))
    return earlier[-1]  # VRML: the latest DEF of that name


def _points(path, text: bytes, open_pos: int, closing) -> np.ndarray:
    """The (n, 3) points of the Coordinate node whose ``{`` is at ``open_pos``."""
    node_end = closing[open_pos]
    point = _POINT.search(text, open_pos, node_end)
    if point is None:
        raise MeshFormatError(path, "a Coordinate node has no 'point [ ... ]' field", line=line_at(text, open_pos))
    tokens, start, stop = _list_tokens(text, point.end() - 1, closing)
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


def _list_tokens(text: bytes, open_pos: int, closing):
    """Tokens of the ``[`` list at ``open_pos``, and where its contents start and stop."""
    stop = closing[open_pos]
    return text[open_pos + 1:stop].replace(b",", b" ").split(), open_pos + 1, stop


def _polygons(path, text: bytes, body_start: int, body_end: int, closing):
    """Polygons of a ``coordIndex``: counts (k,), corners (sum(counts),), the token number of each
    corner in the list, and where the list's contents start and stop."""
    field = _COORD_INDEX.search(text, body_start, body_end)
    if field is None:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty, body_start, body_start
    tokens, start, stop = _list_tokens(text, field.end() - 1, closing)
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
