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
from . import budget
from .budget import check_triangles, check_vertices
from .checks import (BLOCK_BYTES, GrowingArray, check_polygon_sizes, fan_triangulate, line_at, make_mesh,
                     token_blocks, token_line, writable_mesh)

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
_BLOCK = 4 * BLOCK_BYTES  # bytes blanked or searched for brackets at a time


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
    text = _blanked(data)
    del data
    closing = _Partners(path, text)
    definitions = {}  # name: open positions of its 'DEF name Coordinate {' nodes, in file order
    for match in _DEF_COORDINATE.finditer(text):
        definitions.setdefault(bytes(match.group(1)), []).append(match.end() - 1)
    values, counts, corners = GrowingArray(np.float64), GrowingArray(np.int32), GrowingArray(np.int32)
    used = {}  # open position of a Coordinate node read: (index of its first point in V, number of points)
    n_polygons = n_triangles = pos = 0
    while (node := _IFS.search(text, pos)) is not None:
        body_end = closing[node.end() - 1]
        coordinate = _coordinate_node(path, text, node.start(), node.end(), body_end, definitions)
        if coordinate not in used:
            first = values.size // 3
            _points(path, text, coordinate, closing, values)
            used[coordinate] = (first, values.size // 3 - first)
        first, n_points = used[coordinate]
        where = "the file has" if pos == 0 and _IFS.search(text, body_end) is None else "its IndexedFaceSet has"
        n_polygons, n_triangles = _polygons(path, text, node.end(), body_end, closing, n_points, first,
                                            n_polygons, n_triangles, where, counts, corners)
        pos = body_end + 1
    if not used:
        raise MeshFormatError(path, "the file has no IndexedFaceSet node")
    del text, closing  # before the mesh is built
    V = values.array()
    V.shape = (-1, 3)
    counts = counts.array()
    return make_mesh(path, V, fan_triangulate(path, counts, corners.array()), counts=counts)


def _blanked(data: bytes) -> bytearray:
    """``data`` with its comments and strings blanked out (newlines kept), a block at a time, in a copy
    (a bytearray: made as bytes, it would be copied once more)."""
    text = bytearray(data)
    for match in _COMMENT_OR_STRING.finditer(data):
        for start in range(match.start(), match.end(), _BLOCK):
            stop = min(start + _BLOCK, match.end())
            text[start:stop] = text[start:stop].translate(_BLANK)
    return text


class _Partners:
    """The closing partner of every ``{`` and ``[`` of ``text``, found in one vectorized pass.

    ``partners[p]`` is the position of the ``}`` or ``]`` that closes the
    bracket at ``p``.  A closing bracket with nothing open before it, an
    opening one never closed, or a ``{`` closed by ``]`` (or ``[`` by ``}``)
    is a MeshFormatError giving its line.
    """

    def __init__(self, path, text: bytes):
        n = sum(text.count(c) for c in (b"{", b"}", b"[", b"]"))
        if n > budget.MAX_VRML_BRACKETS:
            raise MeshFormatError(path, f"the file has {n} braces and brackets, more than the "
                                        f"{budget.MAX_VRML_BRACKETS} tprl reads (tprl.io.budget.MAX_VRML_BRACKETS); "
                                        "write the mesh as one IndexedFaceSet, or in another format")
        codes = np.frombuffer(text, dtype=np.uint8)
        at = np.concatenate([np.zeros(0, dtype=np.int64)] + [
            start + np.flatnonzero((part == ord("{")) | (part == ord("}")) | (part == ord("[")) | (part == ord("]")))
            for start in range(0, len(codes), _BLOCK) for part in (codes[start:start + _BLOCK],)])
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
    name = bytes(coord.group("use"))
    earlier = definitions.get(name, [])[:bisect.bisect_left(definitions.get(name, []), coord.start())]
    if not earlier:
        raise MeshFormatError(path, f"'coord USE {show(name)[1:-1]}' refers to no 'DEF ... Coordinate' node "
                                    "before it", line=line_at(text, coord.start()))
    return earlier[-1]  # VRML: the latest DEF of that name


def _points(path, text: bytes, open_pos: int, closing, values: GrowingArray) -> None:
    """Append to ``values`` the x y z of the points of the Coordinate node whose ``{`` is at ``open_pos``,
    parsed a block at a time; points beyond MAX_VERTICES in all are refused before they are converted."""
    node_end = closing[open_pos]
    point = _POINT.search(text, open_pos, node_end)
    if point is None:
        raise MeshFormatError(path, "a Coordinate node has no 'point [ ... ]' field", line=line_at(text, open_pos))
    start, stop = point.end(), closing[point.end() - 1]
    before = values.size
    for pos, end, tokens in token_blocks(text, start, stop, commas=True):
        if values.size + len(tokens) > 3 * budget.MAX_VERTICES:
            check_vertices(path, budget.MAX_VERTICES + 1, found=f"the file's point {budget.MAX_VERTICES} (counted "
                           "from 0) is on this line", line=token_line(text, pos, end, 3 * budget.MAX_VERTICES
                                                                       - values.size))
        values.extend(to_floats(path, tokens, "point", locate=lambda k: token_line(text, pos, end, k)))
    n = values.size - before
    if n % 3:
        raise MeshFormatError(path, f"the point list holds {n} numbers, not a multiple of 3 "
                                    "(x y z per point)", line=line_at(text, point.start()))
    points = values.rows(before).reshape(-1, 3)
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad.size:
        i = int(bad[0])
        point = points[i]
        raise MeshFormatError(path, f"point {i} has a NaN or infinite coordinate {point.tolist()}",
                              line=token_line(text, start, stop, 3 * i))


def _polygons(path, text: bytes, body_start: int, body_end: int, closing, n_points: int, first: int,
              n_polygons: int, n_triangles: int, where: str, counts: GrowingArray, corners: GrowingArray):
    """Append to ``counts`` and ``corners`` the sizes and corners (plus ``first``, where the node's points
    begin in V) of the polygons of an IndexedFaceSet's ``coordIndex``, parsed a block at a time; return
    the numbers of polygons and triangles so far.

    ``n_polygons`` and ``n_triangles`` are those of the nodes before, for messages and the budget;
    ``where`` names what holds the ``n_points`` points, for messages.  A face of fewer than 3
    corners (numbered within the node), or an index of no point (numbered in the file), is
    reported once the list is read, the first of each and in that order.
    """
    field = _COORD_INDEX.search(text, body_start, body_end)
    if field is None:
        return n_polygons, n_triangles
    start, stop = field.end(), closing[field.end() - 1]
    carry, carry_token = np.zeros(0, dtype=np.int64), 0  # the face a block ends inside: its corners, first token
    taken = faces = made = 0  # tokens before the block; faces and triangles before it
    small = outside = None  # (face, size, token) of the first face of fewer than 3 corners; (face, index, token)
    for pos, end, tokens in token_blocks(text, start, stop, commas=True):
        index = to_ints(path, tokens, "coordIndex", locate=lambda k: token_line(text, pos, end, k))
        below = np.flatnonzero(index < -1)
        if below.size:
            raise MeshFormatError(path, f"coordIndex holds {int(index[below[0]])}; indices must be 0 or more, "
                                        "and -1 ends a face", line=token_line(text, pos, end, int(below[0])))
        ends = np.flatnonzero(index == -1)
        sizes = np.diff(ends, prepend=-1) - 1  # the corners of the faces that end in the block
        if sizes.size:
            sizes[0] += carry.size
        real = sizes > 0  # '-1, -1' (an empty face) is skipped
        if outside is None and (index >= n_points).any():
            j = int(np.flatnonzero(index >= n_points)[0])
            outside = (faces + int(np.count_nonzero(real[:np.searchsorted(ends, j)])), int(index[j]), taken + j)
        if ends.size:
            block_counts = sizes[real]
            short = np.flatnonzero(block_counts < 3)
            if small is None and short.size:
                face = int(np.flatnonzero(real)[short[0]])  # the face's place among those ending in the block
                token = carry_token if face == 0 and carry.size else taken + (int(ends[face - 1]) + 1 if face else 0)
                small = (faces + int(short[0]), int(block_counts[short[0]]), token)
            head = index[:ends[-1]]
            block_corners = np.concatenate([carry, head[head != -1]])
            carry, carry_token = index[ends[-1] + 1:].copy(), taken + int(ends[-1]) + 1
            faces += block_counts.size
            made += int(block_counts.sum()) - 2 * block_counts.size
            counts.extend(block_counts)
            corners.extend(block_corners + first)
        else:
            carry_token = carry_token if carry.size else taken
            carry = np.concatenate([carry, index])
        so_far = n_triangles + made + max(carry.size - 2, 0)
        if so_far > budget.MAX_TRIANGLES:
            check_triangles(path, so_far, line=token_line(text, pos, end, 0),
                            found=f"the faces up to this line split into {so_far} triangles")
        taken += len(tokens)
    if carry.size:  # the last face may omit its -1
        if small is None and carry.size < 3:
            small = (faces, carry.size, carry_token)
        counts.extend([carry.size])
        corners.extend(carry + first)
        faces += 1
        made += carry.size - 2
    if small is not None:
        k, c, token = small
        check_polygon_sizes(path, np.array([c]), locate=lambda _: token_line(text, start, stop, token), first=k)
    if outside is not None:
        k, value, token = outside
        raise MeshFormatError(path, f"face {n_polygons + k} refers to vertex {value}, but {where} "
                                    f"{n_points} vertices (valid indices 0 to {n_points - 1})",
                              line=token_line(text, start, stop, token))
    return n_polygons + faces, n_triangles + made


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
