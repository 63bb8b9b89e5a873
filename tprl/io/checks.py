"""What every reader and writer shares: locating lines, reading text a block at a
time, fan triangulation, and the checks that turn parsed arrays into a
:class:`~tprl.mesh.FaceMesh` (or refuse to write an invalid one).  Every reading
failure is a :class:`~tprl.errors.MeshFormatError` naming the file and, where
known, the line.

Text is parsed a block of about 1 MiB at a time (:func:`line_blocks`,
:func:`token_blocks`, :func:`token_stream`), so that only one block's lines and
tokens exist as Python objects at any time (a token costs some 40 bytes as an
object, 8 as a number), and the arrays grow in place (:class:`GrowingArray`):
what a reader holds is its arrays, which :mod:`tprl.io.budget` bounds.
"""

from __future__ import annotations

import itertools
import logging
import re

import numpy as np

from ..errors import MeshFormatError
from ..files import Locator
from ..mesh import FaceMesh
from . import budget

__all__ = ["BLOCK_BYTES", "line_at", "token_line", "content_rows", "line_blocks", "token_blocks", "token_stream",
           "GrowingArray", "check_polygon_sizes", "fan_triangulate", "polygon_of_triangle", "make_mesh",
           "writable_mesh"]

logger = logging.getLogger("tprl.io")

#: About how many bytes of text are split into lines or tokens at a time.
BLOCK_BYTES = 2**20
_POLYGONS = 2**18  # polygons split into fans at a time

_TOKEN = re.compile(rb"[^\s,]+")
_BREAK = re.compile(rb"\r\n?|\n")
_SPACE = re.compile(rb"\s")
_SPACE_OR_COMMA = re.compile(rb"[\s,]")
_WHITE = (b" ", b"\t", b"\n", b"\r", b"\x0b", b"\x0c")  # what bytes.split() splits at


def line_at(data: bytes, pos: int) -> int:
    """The 1-based line number of byte ``pos`` of ``data``."""
    return data.count(b"\n", 0, pos) + 1


def token_line(data: bytes, start: int, end: int, k: int) -> int:
    """The line of the ``k``-th token (0-based, separated by white space or commas) of ``data[start:end]``."""
    for i, match in enumerate(_TOKEN.finditer(data, start, end)):
        if i == k:
            return line_at(data, match.start())
    return line_at(data, end)


def content_rows(lines, first: int = 1) -> list:
    """(line number, tokens) of every line of ``lines`` (numbered from ``first``) that is not blank or a ``#``
    comment."""
    rows = []
    for lineno, raw in enumerate(lines, first):
        tokens = raw.split(b"#", 1)[0].split() if b"#" in raw else raw.split()
        if tokens:
            rows.append((lineno, tokens))
    return rows


def line_blocks(path, blocks):
    """The lines of the bytes ``blocks`` (as :func:`tprl.files.read_blocks` reads a file), as
    ``bytes.splitlines`` gives them, a block at a time.

    Yields (the 1-based number of the block's first line, the block's lines, the bytes they
    come from).  A line longer than :data:`tprl.io.budget.MAX_LINE_BYTES` is a MeshFormatError
    giving its line, raised before more of it is read.
    """
    lineno, rest = 1, b""
    blocks = iter(blocks)
    block = next(blocks, None)
    while block is not None:
        data, block = rest + block if rest else block, next(blocks, None)
        if block is None:  # the end: every line
            cut = len(data)
        else:  # up to the last line break, but a final \r waits: its \n may begin the next block
            cut = max(data.rfind(b"\n"), data.rfind(b"\r", 0, len(data) - 1)) + 1
        if len(data) - cut > budget.MAX_LINE_BYTES:
            raise budget.line_too_long(path, lineno + len(data[:cut].splitlines()))
        if cut:
            lineno = yield from _checked_lines(path, lineno, data[:cut] if cut < len(data) else data)
        rest = data[cut:]


def _checked_lines(path, lineno: int, chunk: bytes):
    lines = chunk.splitlines()
    if lines and max(map(len, lines)) > budget.MAX_LINE_BYTES:
        raise budget.line_too_long(path, lineno + next(k for k, line in enumerate(lines)
                                                       if len(line) > budget.MAX_LINE_BYTES))
    yield lineno, lines, chunk
    return lineno + len(lines)


def token_blocks(data: bytes, start: int, stop: int, *, commas: bool = False):
    """The tokens of ``data[start:stop]`` (separated by white space, and commas if ``commas``), a block of
    about :data:`BLOCK_BYTES` at a time: yields (block start, block end, the block's tokens)."""
    separator = _SPACE_OR_COMMA if commas else _SPACE
    pos = start
    while pos < stop:
        cut = pos + BLOCK_BYTES
        found = separator.search(data, cut, stop) if cut < stop else None
        end = found.start() if found else stop
        block = bytes(data[pos:end])  # a bytearray's (VRML's) slices would split into bytearrays
        yield pos, end, (block.replace(b",", b" ") if commas else block).split()
        pos = end


class GrowingArray:
    """An array that blocks are appended to, grown in place (``ndarray.resize``: a large array is
    remapped, not copied), so that it is never held twice, as joining a list of blocks would.

    ``extend(block)`` appends rows; ``array()`` is the array of the rows so far, trimmed in place
    (the growing array's own: call it last).
    """

    def __init__(self, dtype, width: int | None = None):
        self._array = np.empty((0,) if width is None else (0, width), dtype=dtype)
        self.size = 0

    def extend(self, block) -> None:
        block = np.asarray(block)
        n = len(block)
        if self.size + n > len(self._array):
            self._array.resize((self.size + n + (self.size + n) // 16,) + self._array.shape[1:], refcheck=False)
        self._array[self.size:self.size + n] = block
        self.size += n

    def rows(self, start: int) -> np.ndarray:
        """The rows from ``start`` on: a view, good until the next ``extend``."""
        return self._array[start:self.size]

    def array(self) -> np.ndarray:
        self._array.resize((self.size,) + self._array.shape[1:], refcheck=False)
        return self._array


def token_stream(first: bytes, blocks):
    """The white-space separated tokens of ``first`` and then of the bytes ``blocks`` (as
    :func:`tprl.files.read_blocks` reads a file), a block at a time: yields (the bytes of ``first``
    and ``blocks`` split so far, the block's tokens); a token across two blocks is one."""
    rest, done = [], 0
    for block in itertools.chain([first], blocks):
        cut = max(block.rfind(white) for white in _WHITE) + 1
        if cut == 0:  # a token goes on
            rest.append(block)
            continue
        tokens = (b"".join(rest) + block[:cut] if rest else block[:cut]).split()
        done += sum(map(len, rest)) + cut
        rest = [block[cut:]] if cut < len(block) else []
        yield done, tokens
    if rest:
        token = b"".join(rest)
        yield done + len(token), [token]


def check_polygon_sizes(path, counts: np.ndarray, *, locate: Locator = None, first: int = 0) -> None:
    """Every polygon must have at least 3 corners (``counts`` are those of faces ``first``, ``first + 1`` ...)."""
    small = np.flatnonzero(counts < 3)
    if small.size:
        k = int(small[0])
        raise MeshFormatError(path, f"face {first + k} has {int(counts[k])} vertices; a face needs at least 3",
                              line=locate(k) if locate else None)


def fan_triangulate(path, counts, flat) -> np.ndarray:
    """Split polygons into triangle fans ``(p0, p_j, p_j+1)``, ``j = 1 .. c-2``, around their first corner.

    ``counts`` (k,) gives each polygon's number of corners (all at least 3), ``flat``
    (sum(counts),) their corners one after the other; or both are lists of such blocks, one
    after the other (the readers of text formats parse a block at a time).  ``flat`` is taken
    over: an int64 array of triangles only becomes ``F`` (reshaped in place, not copied), a
    list is emptied as its blocks are used, so that each is freed once its triangles are
    written.  Returns ``F`` (t, 3) int64 (:func:`polygon_of_triangle` maps a row back to its
    polygon).  More triangles than :data:`tprl.io.budget.MAX_TRIANGLES` are a
    MeshFormatError naming ``path``, raised before they are allocated.
    """
    counts = [np.asarray(c) for c in (counts if isinstance(counts, list) else [counts])]
    blocks = flat if isinstance(flat, list) else [flat]
    n_polygons = sum(c.size for c in counts)
    n_triangles = sum(int(c.sum(dtype=np.int64)) for c in counts) - 2 * n_polygons
    budget.check_triangles(path, n_triangles, found=f"its {n_polygons} faces split into {n_triangles} triangles")
    if len(blocks) == 1 and n_polygons and all(np.all(c == 3) for c in counts):
        F = np.asarray(blocks.pop(), dtype=np.int64)
        if not F.flags.c_contiguous:
            F = np.ascontiguousarray(F)
        F.shape = (-1, 3)
        return F
    F = np.empty((n_triangles, 3), dtype=np.int64)
    at = 0
    blocks.reverse()
    for c in counts:
        block = np.asarray(blocks.pop())
        corner = 0
        for start in range(0, len(c), _POLYGONS):  # a few polygons at a time: the index arithmetic stays small
            part = c[start:start + _POLYGONS].astype(np.int64)
            size = int(part.sum())
            at += _fan(part, block[corner:corner + size], F[at:])
            corner += size
        del block
    return F


def _fan(counts: np.ndarray, flat: np.ndarray, out: np.ndarray) -> int:
    """Write the fans of one block of polygons to the first rows of ``out``; how many there are."""
    n = int(counts.sum()) - 2 * counts.size
    if np.all(counts == 3):
        out[:n] = flat.reshape(-1, 3)
        return n
    first = np.cumsum(counts) - counts
    second = np.ones(flat.size, dtype=bool)  # every corner but the first and the last of its polygon
    second[first] = False
    second[first + counts - 1] = False
    second = np.flatnonzero(second)
    out[:n, 0] = np.repeat(flat[first], counts - 2)
    out[:n, 1] = flat[second]
    second += 1
    out[:n, 2] = flat[second]
    return n


def polygon_of_triangle(counts, row: int) -> int:
    """The polygon that triangle ``row`` of :func:`fan_triangulate`'s ``F`` comes from (``counts``: an
    array or a list of blocks, as it was given)."""
    counts = np.concatenate(counts) if isinstance(counts, list) else counts
    return int(np.searchsorted(np.cumsum(np.asarray(counts, dtype=np.int64) - 2), row, side="right"))


def make_mesh(path, V, F, *, counts=None, index_base: int = 0,
              locate_vertex: Locator = None, locate_face: Locator = None) -> FaceMesh:
    """Check ``V`` (n, 3) and 0-based triangles ``F`` (t, 3) read from ``path``; the FaceMesh named ``str(path)``.

    ``V`` and ``F`` are taken over: an array that owns its memory becomes the mesh's own
    (made read-only, not copied), so a reader holds its mesh once.  For messages: ``counts``
    are the sizes of the polygons ``F`` was split from, as :func:`fan_triangulate` was given
    them (None: every face a triangle), ``index_base`` 1 when the file numbers vertices from 1 (OBJ),
    ``locate_vertex`` / ``locate_face`` give lines.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    V = V if V.ndim == 2 and V.shape[1] == 3 else V.reshape(-1, 3)
    F = F if F.ndim == 2 and F.shape[1] == 3 else F.reshape(-1, 3)
    n = len(V)
    if n == 0:
        raise MeshFormatError(path, "the file has no vertices")
    if len(F) == 0:
        raise MeshFormatError(path, f"the file has no faces (only {n} vertices)")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeshFormatError(
            path, f"vertex {i + index_base} has a NaN or infinite coordinate {V[i].tolist()} "
                  f"({int(bad.sum())} such vertices)", line=locate_vertex(i) if locate_vertex else None)
    del bad
    if F.min() < 0 or F.max() >= n:
        outside = (F < 0) | (F >= n)
        row, col = (int(x) for x in np.argwhere(outside)[0])
        face = polygon_of_triangle(counts, row) if counts is not None else row
        raise MeshFormatError(
            path, f"face {face} refers to vertex {int(F[row, col]) + index_base}, but the file has "
                  f"{n} vertices (valid indices {index_base} to {n - 1 + index_base})",
            line=locate_face(face) if locate_face else None)
    for array in (V, F):
        if array.base is None:
            array.flags.writeable = False
    mesh = FaceMesh(V, F, name=str(path))
    logger.debug("read %s: %d vertices, %d triangles", path, mesh.n_vertices, mesh.n_faces)
    return mesh


def writable_mesh(path, mesh, F=None) -> FaceMesh:
    """``mesh`` (a FaceMesh, or ``V`` with ``F``) as a validated FaceMesh (named ``str(path)`` if built here).

    A ``TypeError`` for a FaceMesh with ``F`` or ``V`` without it, a ``ValueError`` for an invalid mesh.
    """
    if isinstance(mesh, FaceMesh):
        if F is not None:
            raise TypeError("pass either a FaceMesh or V and F, not a FaceMesh and F")
        return mesh
    if F is None:
        raise TypeError(f"expected a FaceMesh, or V and F; got {type(mesh).__name__} without F")
    return FaceMesh(mesh, F, name=str(path))
