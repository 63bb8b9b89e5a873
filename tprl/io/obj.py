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
from ..mesh import FaceMesh
from ._atomic import atomic_write
from ._reading import check_polygon_sizes, fan_triangulate, make_mesh, read_bytes, show, to_floats
from ._writing import writable_mesh

__all__ = ["read_obj", "write_obj"]


def read_obj(path) -> FaceMesh:
    """Read a Wavefront OBJ file.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    mesh : FaceMesh
        ``V`` (n, 3) float64 and ``F`` (m, 3) int64 (0-based), named ``str(path)``.

    Raises
    ------
    MeshFormatError
        On an empty or unreadable file, a malformed ``v`` or ``f`` line, an index
        out of range, a NaN or infinite coordinate, or no faces.
    FileNotFoundError
        If ``path`` does not exist.
    """
    data = read_bytes(path)
    coords: list[bytes] = []
    vertex_lines: list[int] = []
    corners: list[int] = []  # as written: 1-based, or negative for relative
    counts: list[int] = []
    defined: list[int] = []  # vertices defined before each face, for relative indices
    face_lines: list[int] = []
    for lineno, raw in enumerate(data.splitlines(), 1):
        parts = raw.split(b"#", 1)[0].split() if b"#" in raw else raw.split()
        if not parts:
            continue
        key = parts[0]
        if key == b"v":
            if len(parts) < 4:
                raise MeshFormatError(
                    path, f"a 'v' line needs x y z, found {len(parts) - 1} values", line=lineno
                )
            coords.extend(parts[1:4])
            vertex_lines.append(lineno)
        elif key == b"f":
            heads = parts[1:] if b"/" not in raw else [t.split(b"/", 1)[0] for t in parts[1:]]
            try:
                corners.extend(map(int, heads))
            except ValueError:
                bad = next(t for t, h in zip(parts[1:], heads) if not _is_int(h))
                raise MeshFormatError(
                    path, f"face corner {show(bad)} is not a vertex index", line=lineno
                ) from None
            counts.append(len(heads))
            defined.append(len(vertex_lines))
            face_lines.append(lineno)
    V = to_floats(path, coords, "vertex coordinate", locate=lambda k: vertex_lines[k // 3]).reshape(-1, 3)
    counts_arr = np.array(counts, dtype=np.int64)
    check_polygon_sizes(path, counts_arr, locate=lambda k: face_lines[k])
    flat = _resolve_indices(path, corners, counts_arr, np.array(defined, dtype=np.int64), face_lines)
    F, polygon = fan_triangulate(counts_arr, flat)
    return make_mesh(
        path,
        V,
        F,
        polygon=polygon,
        index_base=1,
        locate_vertex=lambda i: vertex_lines[i],
        locate_face=lambda k: face_lines[k],
    )


def _is_int(token: bytes) -> bool:
    try:
        int(token)
    except ValueError:
        return False
    return True


def _resolve_indices(path, corners, counts, defined, face_lines) -> np.ndarray:
    """0-based indices from OBJ's 1-based and relative (negative) ones."""
    try:
        written = np.array(corners, dtype=np.int64)
    except OverflowError:
        raise MeshFormatError(path, "a face refers to a vertex index too large to be real") from None
    face_of_corner = np.repeat(np.arange(len(counts)), counts)
    zero = np.flatnonzero(written == 0)
    if zero.size:
        line = face_lines[face_of_corner[zero[0]]]
        raise MeshFormatError(path, "face refers to vertex 0, but OBJ indices start at 1", line=line)
    before = defined[face_of_corner]
    flat = np.where(written > 0, written - 1, before + written)
    early = np.flatnonzero(flat < 0)
    if early.size:
        j = int(early[0])
        raise MeshFormatError(
            path,
            f"face refers to vertex {int(written[j])}, "
            f"but only {int(before[j])} vertices are defined before it",
            line=face_lines[face_of_corner[j]],
        )
    return flat


def write_obj(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as an OBJ file of ``v`` and ``f`` lines, atomically.

    Parameters
    ----------
    path : str or path-like
    mesh : FaceMesh
        ``V`` (n, 3) float64 is written with full precision (``repr``), so it
        reads back bit for bit; ``F`` (m, 3) int64 is written 1-based.
    """
    mesh = writable_mesh(path, mesh)
    with atomic_write(path) as file:
        file.write(b"# written by tprl\n")
        file.write(_vertex_lines(mesh.V))
        file.write(_face_lines(mesh.F))


def _vertex_lines(V: np.ndarray) -> bytes:
    return "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in V.tolist()).encode()


def _face_lines(F: np.ndarray) -> bytes:
    return "".join(f"f {a} {b} {c}\n" for a, b, c in (F + 1).tolist()).encode()
