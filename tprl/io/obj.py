"""Wavefront OBJ: ``v x y z`` vertex lines and ``f`` polygon lines.

Read: ``v`` lines (extra ``w`` or colour columns ignored) and ``f`` lines in
the forms ``i``, ``i/j``, ``i/j/k`` and ``i//k`` (only the vertex index ``i``
is used), with negative indices counted back from the last vertex defined so
far; polygons are split into triangle fans.  ``vt``, ``vn``, groups,
materials and every other line are ignored.  Write: ``v`` and ``f`` lines.
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshFormatError
from ..files import atomic_write, parses, read_blocks, show, to_floats
from ..mesh import FaceMesh
from . import budget
from .checks import (GrowingArray, check_polygon_sizes, content_rows, fan_triangulate, line_blocks, make_mesh,
                     writable_mesh)

__all__ = ["read_obj", "write_obj"]


def read_obj(path) -> FaceMesh:
    """Read a Wavefront OBJ file as :func:`tprl.io.read_mesh` does.

    A malformed ``v`` or ``f`` line, an index out of range, a NaN or infinite
    coordinate, no faces, or more vertices or triangles than :mod:`tprl.io.budget`
    allows is a MeshFormatError that gives the line.  The file is read and parsed
    a block of lines at a time (:func:`~tprl.io.checks.line_blocks`): it is never
    held whole.
    """
    V, counts, corners = GrowingArray(np.float64, 3), GrowingArray(np.int32), GrowingArray(np.int64)
    n_triangles = 0
    for first, lines, chunk in line_blocks(path, read_blocks(path)):
        slashes = b"/" in chunk
        coords, v_lines = [], []
        written, sizes, defined, f_lines = [], [], [], []  # corners as written: 1-based or negative
        for lineno, parts in content_rows(lines, first):
            if parts[0] == b"v":
                if len(parts) < 4:
                    raise MeshFormatError(path, f"a 'v' line needs x y z, found {len(parts) - 1} values", line=lineno)
                coords.extend(parts[1:4])
                v_lines.append(lineno)
            elif parts[0] == b"f":
                heads = [t.split(b"/", 1)[0] for t in parts[1:]] if slashes else parts[1:]
                try:
                    written.extend(map(int, heads))
                except ValueError:
                    bad = next(t for t, h in zip(parts[1:], heads) if not parses(int, h))
                    raise MeshFormatError(path, f"face corner {show(bad)} is not a vertex index",
                                          line=lineno) from None
                sizes.append(len(heads))
                defined.append(V.size + len(v_lines))
                f_lines.append(lineno)
        if V.size + len(v_lines) > budget.MAX_VERTICES:
            budget.check_vertices(path, budget.MAX_VERTICES + 1, line=v_lines[budget.MAX_VERTICES - V.size],
                                  found=f"this line defines vertex {budget.MAX_VERTICES + 1}")
        sizes = np.array(sizes, dtype=np.int64)
        made = n_triangles + np.cumsum(sizes - 2)
        if made.size and made[-1] > budget.MAX_TRIANGLES:
            k = int(np.searchsorted(made, budget.MAX_TRIANGLES, side="right"))
            budget.check_triangles(path, int(made[k]), line=f_lines[k],
                                   found=f"the faces up to this line split into {int(made[k])} triangles")
        V.extend(to_floats(path, coords, "vertex coordinate", locate=lambda k: v_lines[k // 3]).reshape(-1, 3))
        check_polygon_sizes(path, sizes, locate=f_lines.__getitem__, first=counts.size)
        corners.extend(_resolve_indices(path, written, sizes, defined, f_lines))
        counts.extend(sizes)
        n_triangles = int(made[-1]) if made.size else n_triangles
    counts = counts.array()
    F = fan_triangulate(path, counts, corners.array())
    return make_mesh(path, V.array(), F, counts=counts, index_base=1,
                     locate_vertex=lambda i: _line_of(path, b"v", i), locate_face=lambda k: _line_of(path, b"f", k))


def _line_of(path, kind: bytes, k: int) -> int | None:
    """The line of the ``k``-th (from 0) ``v`` or ``f`` line of the file, found by reading it again (for a
    message: the lines of every vertex and face are not kept)."""
    for first, lines, _ in line_blocks(path, read_blocks(path)):
        for lineno, parts in content_rows(lines, first):
            if parts[0] == kind:
                if k == 0:
                    return lineno
                k -= 1
    return None


def _resolve_indices(path, corners, counts, defined, face_lines) -> np.ndarray:
    """0-based indices from OBJ's 1-based and relative (negative) ones (of one block of faces)."""
    try:
        written = np.array(corners, dtype=np.int64)
    except OverflowError:
        raise MeshFormatError(path, "a face refers to a vertex index too large to be real") from None
    face_of_corner = np.repeat(np.arange(len(counts)), counts)
    zero = np.flatnonzero(written == 0)
    if zero.size:
        raise MeshFormatError(path, "face refers to vertex 0, but OBJ indices start at 1",
                              line=face_lines[face_of_corner[zero[0]]])
    before = np.array(defined, dtype=np.int64)[face_of_corner]
    flat = np.where(written > 0, written - 1, before + written)
    early = np.flatnonzero(flat < 0)
    if early.size:
        j = int(early[0])
        raise MeshFormatError(
            path, f"face refers to vertex {int(written[j])}, but only {int(before[j])} vertices are defined "
                  "before it", line=face_lines[face_of_corner[j]])
    return flat


def write_obj(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as ``v`` lines (full precision: reads back bit for bit) and 1-based ``f`` lines, atomically."""
    mesh = writable_mesh(path, mesh)
    with atomic_write(path) as file:
        file.write(b"# written by tprl\n")
        file.write("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in mesh.V.tolist()).encode())
        file.write(_face_lines(mesh.F))


def _face_lines(F: np.ndarray) -> bytes:
    return "".join(f"f {a} {b} {c}\n" for a, b, c in (F + 1).tolist()).encode()
