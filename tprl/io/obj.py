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
from ..files import atomic_write, parses, read_bytes, show, to_floats
from ..mesh import FaceMesh
from .checks import check_polygon_sizes, content_rows, fan_triangulate, make_mesh, writable_mesh

__all__ = ["read_obj", "write_obj"]


def read_obj(path) -> FaceMesh:
    """Read a Wavefront OBJ file as :func:`tprl.io.read_mesh` does.

    A malformed ``v`` or ``f`` line, an index out of range, a NaN or infinite
    coordinate or no faces is a MeshFormatError that gives the line.
    """
    coords, vertex_lines = [], []
    corners, counts, defined, face_lines = [], [], [], []  # corners as written: 1-based or negative
    data = read_bytes(path)
    slashes = b"/" in data
    for lineno, parts in content_rows(data):
        if parts[0] == b"v":
            if len(parts) < 4:
                raise MeshFormatError(path, f"a 'v' line needs x y z, found {len(parts) - 1} values", line=lineno)
            coords.extend(parts[1:4])
            vertex_lines.append(lineno)
        elif parts[0] == b"f":
            heads = [t.split(b"/", 1)[0] for t in parts[1:]] if slashes else parts[1:]
            try:
                corners.extend(map(int, heads))
            except ValueError:
                bad = next(t for t, h in zip(parts[1:], heads) if not parses(int, h))
                raise MeshFormatError(path, f"face corner {show(bad)} is not a vertex index", line=lineno) from None
            counts.append(len(heads))
            defined.append(len(vertex_lines))
            face_lines.append(lineno)
    V = to_floats(path, coords, "vertex coordinate", locate=lambda k: vertex_lines[k // 3])
    counts = np.array(counts, dtype=np.int64)
    check_polygon_sizes(path, counts, locate=face_lines.__getitem__)
    F, polygon = fan_triangulate(counts, _resolve_indices(path, corners, counts, defined, face_lines))
    return make_mesh(path, V, F, polygon=polygon, index_base=1,
                     locate_vertex=vertex_lines.__getitem__, locate_face=face_lines.__getitem__)


def _resolve_indices(path, corners, counts, defined, face_lines) -> np.ndarray:
    """0-based indices from OBJ's 1-based and relative (negative) ones."""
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
