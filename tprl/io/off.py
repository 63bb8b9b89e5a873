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
from ..files import atomic_write, parses, read_blocks, show, to_floats, to_ints
from ..mesh import FaceMesh
from . import budget
from .checks import GrowingArray, check_polygon_sizes, fan_triangulate, line_blocks, make_mesh, writable_mesh

__all__ = ["read_off", "write_off"]

_KEYWORD = re.compile(rb"^(ST)?C?N?(4)?(n)?OFF$")
_BATCH = 2**16  # vertex or face lines parsed at a time
_SPACE = rb"[ \t\x0b\x0c]"
_TOKEN = rb"[^\s#]+"
# the start of a line that is not 3 tokens, or not '3' and 3 tokens (one line at a time: no backtracking stack)
_NOT_VERTEX_LINE = re.compile(rb"^(?!" + _SPACE + rb"*" + (_TOKEN + _SPACE + rb"+") * 2 + _TOKEN + _SPACE + rb"*$)",
                              re.MULTILINE)
_NOT_TRIANGLE_LINE = re.compile(rb"^(?!" + _SPACE + rb"*3" + (_SPACE + rb"+" + _TOKEN) * 3 + _SPACE + rb"*$)",
                                re.MULTILINE)


def read_off(path) -> FaceMesh:
    """Read an OFF file as :func:`tprl.io.read_mesh` does.

    A missing ``OFF`` keyword or counts line, a short or malformed vertex or face
    line, fewer lines than the counts announce, an index out of range, a NaN or
    infinite coordinate, no faces, or more vertices or triangles than
    :mod:`tprl.io.budget` allows is a MeshFormatError that gives the line.  The
    file is read and parsed a block of lines at a time
    (:func:`~tprl.io.checks.line_blocks`): it is never held whole.
    """
    rows = _Rows(path)
    first_row = rows.row()
    if first_row is None:
        raise MeshFormatError(path, "the file holds only comments")
    keyword_line, first = first_row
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
    else:
        counts_line, counts_tokens = rows.row() or (None, None)
        if counts_line is None:
            raise MeshFormatError(path, "the file ends after the OFF keyword; the counts line is missing")
    n_vertices, n_faces = _counts(path, counts_tokens, counts_line)
    announces = f"the counts line announces {n_vertices} vertices and {n_faces} faces"
    rows.taken = 0  # the lines after the counts line read so far
    if n_vertices > budget.MAX_VERTICES or n_faces > budget.MAX_TRIANGLES:  # each face is a triangle at least
        follow = rows.count(n_vertices + n_faces)
        if follow < n_vertices + n_faces:
            raise MeshFormatError(path, f"{announces}, but only {follow} lines follow it", line=counts_line)
        budget.check_vertices(path, n_vertices, found=f"the counts line announces {n_vertices} vertices",
                              line=counts_line)
        budget.check_triangles(path, n_faces, found=f"the counts line announces {n_faces} faces", line=counts_line)
    try:
        V, counts, corners = _body(path, rows, n_vertices, n_faces)
    except MeshFormatError:
        follow = rows.taken + rows.count(n_vertices + n_faces)  # a truncated file says so, whatever its last lines hold
        if follow < n_vertices + n_faces:
            raise MeshFormatError(path, f"{announces}, but only {follow} lines follow it", line=counts_line) from None
        raise
    if rows.taken < n_vertices + n_faces:
        raise MeshFormatError(path, f"{announces}, but only {rows.taken} lines follow it", line=counts_line)
    del rows
    F = fan_triangulate(path, counts, corners)
    before = 1 if counts_line == keyword_line else 2  # the lines before the first vertex line
    return make_mesh(path, V, F, counts=counts, locate_vertex=lambda i: _line_of(path, before + i),
                     locate_face=lambda k: _line_of(path, before + n_vertices + k))


def _line_of(path, k: int) -> int | None:
    """The line of the ``k``-th (from 0) line of the file that is not blank or a comment, found by
    reading it again (for a message: the lines of every vertex and face are not kept)."""
    rows = _Rows(path)
    rows.count(k)
    return (rows.row() or (None,))[0]


def _body(path, rows, n_vertices: int, n_faces: int):
    """The vertex and face lines that follow the counts line, parsed a batch at a time: the vertices,
    the faces' sizes and corners."""
    V = GrowingArray(np.float64, 3)
    while V.size < n_vertices:
        fast = rows.uniform(n_vertices - V.size, _NOT_VERTEX_LINE)
        if fast is not None:  # lines of 3 numbers only: in one numpy call
            values = _try(to_floats, path, fast, "vertex coordinate")
            if values is not None:
                V.extend(values.reshape(-1, 3))
                rows.advance(len(values) // 3)
                continue
        block = rows.rows(n_vertices - V.size)
        if not block:
            break
        coords = []
        for lineno, tokens in block:
            if len(tokens) < 3:
                raise MeshFormatError(path, f"a vertex line needs x y z, found {len(tokens)} values", line=lineno)
            coords.extend(tokens[:3])
        V.extend(to_floats(path, coords, "vertex coordinate", locate=lambda k: block[k // 3][0]).reshape(-1, 3))
    counts, corners = GrowingArray(np.int32), GrowingArray(np.int64)
    n_triangles = 0
    while counts.size < n_faces and V.size == n_vertices:
        fast = rows.uniform(n_faces - counts.size, _NOT_TRIANGLE_LINE)
        if fast is not None:  # lines '3 a b c' only: in one numpy call
            table = _try(to_ints, path, fast, "face")
            if table is not None:
                table = table.reshape(-1, 4)
                if n_triangles + len(table) > budget.MAX_TRIANGLES:
                    line = rows.lineno() + budget.MAX_TRIANGLES - n_triangles  # plain lines: one row each
                    budget.check_triangles(path, budget.MAX_TRIANGLES + 1, line=line, found="the faces up to this "
                                           f"line split into {budget.MAX_TRIANGLES + 1} triangles")
                n_triangles += len(table)
                corners.extend(table[:, 1:].reshape(-1))
                counts.extend(table[:, 0])
                rows.advance(len(table))
                continue
        block = rows.rows(n_faces - counts.size)
        if not block:
            break
        sizes, flat = np.empty(len(block), dtype=np.int64), []
        for k, (lineno, tokens) in enumerate(block):
            c = _face_size(path, tokens[0], lineno)
            if len(tokens) < 1 + c:
                raise MeshFormatError(path, f"a face of {c} vertices needs {c} indices, found {len(tokens) - 1}",
                                      line=lineno)
            sizes[k] = c
            flat.extend(tokens[1:1 + c])
        check_polygon_sizes(path, sizes, locate=lambda k: block[k][0], first=counts.size)
        made = n_triangles + np.cumsum(sizes - 2)
        if made.size and made[-1] > budget.MAX_TRIANGLES:
            k = int(np.searchsorted(made, budget.MAX_TRIANGLES, side="right"))
            budget.check_triangles(path, int(made[k]), line=block[k][0],
                                   found=f"the faces up to this line split into {int(made[k])} triangles")
        ends = np.cumsum(sizes)
        corners.extend(to_ints(path, flat, "face",
                               locate=lambda k: block[int(np.searchsorted(ends, k, side="right"))][0]))
        counts.extend(sizes)
        n_triangles = int(made[-1]) if made.size else n_triangles
    return V.array(), counts.array(), corners.array()


def _try(parse, path, tokens, what):
    """``parse(path, tokens, what)``, or None where a token is bad: the line by line path then says where."""
    try:
        return parse(path, tokens, what)
    except MeshFormatError:
        return None


class _Rows:
    """The lines of a file that are not blank or ``#`` comments (its rows), read a block at a time.

    ``row()`` gives the next one as (line, tokens), ``rows(n)`` a batch of up to ``n``;
    ``uniform(n, odd_line)`` the tokens of up to ``n`` next rows if ``odd_line`` finds none
    (a block of plain lines: no blank one, no comment, ``\n`` line breaks), which ``advance(m)``
    then passes over.  ``taken`` counts the rows handed out.
    """

    def __init__(self, path):
        self.blocks = line_blocks(path, read_blocks(path))
        self.lines, self.first, self.at = [], 1, 0  # the block's lines, the first one's number, the next one
        self.chunk, self.ends, self.taken = b"", None, 0  # the block's bytes, where its lines end (plain blocks)

    def _next_block(self) -> bool:
        while self.at >= len(self.lines):
            block = next(self.blocks, None)
            if block is None:
                return False
            self.first, self.lines, self.chunk = block
            self.at, self.ends = 0, None
            if b"#" not in self.chunk and b"\r" not in self.chunk:
                self.ends = np.flatnonzero(np.frombuffer(self.chunk, dtype=np.uint8) == ord("\n"))
        return True

    def lineno(self) -> int:
        return self.first + self.at

    def row(self):
        batch = self.rows(1)
        return batch[0] if batch else None

    def rows(self, n: int) -> list:
        """Up to ``n`` rows (fewer where a block or the file ends; none only at the end)."""
        while self._next_block():
            batch, start = [], self.at
            for k in range(start, len(self.lines)):
                raw = self.lines[k]
                tokens = raw.split(b"#", 1)[0].split() if b"#" in raw else raw.split()
                if tokens:
                    batch.append((self.first + k, tokens))
                    if len(batch) == min(n, _BATCH):
                        self.at = k + 1
                        break
            else:
                self.at = len(self.lines)
            if batch:
                self.taken += len(batch)
                return batch
        return []

    def uniform(self, n: int, odd_line):
        """The tokens of the next ``min(n, rest of the block)`` rows, if the block is plain and
        ``odd_line`` finds none of them; else None."""
        if not self._next_block() or self.ends is None:
            return None
        m = min(n, len(self.lines) - self.at)
        start = int(self.ends[self.at - 1]) + 1 if self.at else 0
        stop = int(self.ends[self.at + m - 1]) if self.at + m - 1 < len(self.ends) else len(self.chunk)
        part = self.chunk[start:stop]  # without the last line break
        return None if odd_line.search(part) else part.split()

    def advance(self, m: int) -> None:
        self.at += m
        self.taken += m

    def count(self, n: int) -> int:
        """Pass over up to ``n`` rows; how many there were."""
        found = 0
        while found < n and self._next_block():
            if self.ends is not None and n - found >= len(self.lines) - self.at:  # a plain block: no comment
                rest = self.lines[self.at:]
                found += len(rest) - sum(1 for line in rest if not line or line.isspace())
                self.at = len(self.lines)
            else:
                found += len(self.rows(n - found))
        return found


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
