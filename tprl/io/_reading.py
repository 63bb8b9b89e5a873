"""Steps every mesh reader shares: reading the file, parsing numbers, fan
triangulation, and the final checks that turn raw arrays into a FaceMesh.

Every failure becomes a :class:`~tprl.errors.MeshFormatError` that names the
file and, where it is known, the line; a missing file stays a
``FileNotFoundError``.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..errors import MeshFormatError
from ..mesh import FaceMesh

logger = logging.getLogger("tprl.io")

_TOKEN = re.compile(rb"[^\s,]+")

#: Maps a 0-based item number (a vertex, a face) to its 1-based line, or None.
Locator = Optional[Callable[[int], Optional[int]]]


def read_bytes(path) -> bytes:
    """The whole content of ``path``; an empty or unreadable file is a MeshFormatError."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise
    except IsADirectoryError as exc:
        raise MeshFormatError(path, "is a folder, not a file") from exc
    except PermissionError as exc:
        raise MeshFormatError(path, "cannot be read: permission denied") from exc
    except OSError as exc:
        raise MeshFormatError(path, f"cannot be read: {exc.strerror or exc}") from exc
    if not data:
        raise MeshFormatError(path, "the file is empty")
    if data.isspace():
        raise MeshFormatError(path, "the file holds only white space")
    return data


def show(token: bytes, limit: int = 40) -> str:
    """A token as it may appear in a message: printable and not too long."""
    text = token[:limit].decode("ascii", "backslashreplace")
    return repr(text + ("..." if len(token) > limit else ""))


def line_at(data: bytes, pos: int) -> int:
    """The 1-based line number of byte ``pos`` of ``data``."""
    return data.count(b"\n", 0, pos) + 1


def token_line(data: bytes, start: int, end: int, k: int) -> int:
    """The line of the ``k``-th token (0-based, separated by white space or commas) of ``data[start:end]``."""
    for i, match in enumerate(_TOKEN.finditer(data, start, end)):
        if i == k:
            return line_at(data, match.start())
    return line_at(data, end)


def to_floats(path, tokens, what: str, *, locate: Locator = None) -> np.ndarray:
    """Parse byte-string ``tokens`` as float64; a bad one is reported with ``locate(k)``'s line."""
    try:
        return np.array(tokens, dtype=np.float64).reshape(-1)
    except (ValueError, OverflowError, TypeError) as exc:
        k, bad = _first_bad(tokens, float)
        line = locate(k) if locate else None
        raise MeshFormatError(path, f"{what}: {show(bad)} is not a number", line=line) from exc


def to_ints(path, tokens, what: str, *, locate: Locator = None) -> np.ndarray:
    """Parse byte-string ``tokens`` as int64; a bad or too large one is a MeshFormatError."""
    try:
        return np.array(tokens, dtype=np.int64).reshape(-1)
    except (ValueError, OverflowError, TypeError) as exc:
        k, bad = _first_bad(tokens, _int64)
        line = locate(k) if locate else None
        raise MeshFormatError(path, f"{what}: {show(bad)} is not an integer index", line=line) from exc


def _int64(token):
    value = int(token)
    if not -(2**63) <= value < 2**63:
        raise OverflowError(value)
    return value


def _first_bad(tokens, parse):
    for k, token in enumerate(tokens):
        try:
            parse(token)
        except (ValueError, OverflowError, TypeError):
            return k, bytes(token) if isinstance(token, (bytes, bytearray)) else str(token).encode()
    return 0, b"?"


def check_polygon_sizes(path, counts: np.ndarray, *, locate: Locator = None) -> None:
    """Every polygon must have at least 3 corners."""
    small = np.flatnonzero(counts < 3)
    if small.size:
        k = int(small[0])
        raise MeshFormatError(
            path,
            f"face {k} has {int(counts[k])} vertices; a face needs at least 3",
            line=locate(k) if locate else None,
        )


def fan_triangulate(counts: np.ndarray, flat: np.ndarray):
    """Split polygons into triangle fans around their first corner.

    Parameters
    ----------
    counts : (k,) int64
        Number of corners of each polygon, all at least 3.
    flat : (sum(counts),) int64
        The corners of all polygons, one after the other.

    Returns
    -------
    F : (t, 3) int64
        Triangles ``(p0, p_j, p_j+1)`` for ``j = 1 .. c-2`` of each polygon.
    polygon : (t,) int64
        The polygon each triangle comes from.
    """
    counts = np.asarray(counts, dtype=np.int64)
    flat = np.asarray(flat, dtype=np.int64)
    if counts.size and np.all(counts == 3):
        return flat.reshape(-1, 3).copy(), np.arange(counts.size, dtype=np.int64)
    n_tri = counts - 2
    polygon = np.repeat(np.arange(counts.size, dtype=np.int64), n_tri)
    first_tri = np.cumsum(n_tri) - n_tri
    j = np.arange(polygon.size, dtype=np.int64) - first_tri[polygon] + 1
    start = (np.cumsum(counts) - counts)[polygon]
    F = np.stack([flat[start], flat[start + j], flat[start + j + 1]], axis=1)
    return F, polygon


def make_mesh(
    path,
    V,
    F,
    *,
    polygon: Optional[np.ndarray] = None,
    index_base: int = 0,
    locate_vertex: Locator = None,
    locate_face: Locator = None,
) -> FaceMesh:
    """Check raw arrays read from ``path`` and build the FaceMesh.

    Parameters
    ----------
    path : str or path-like
        The file, for messages and the mesh name.
    V : (n, 3) float64
    F : (t, 3) int64
        Triangles, 0-based.
    polygon : (t,) int64, optional
        The file's face each triangle comes from (after fan triangulation).
    index_base : int
        1 when the file numbers vertices from 1 (OBJ), for messages.
    locate_vertex, locate_face : callable, optional
        Give the line of a vertex / of a file face, for messages.
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
    n = len(V)
    if n == 0:
        raise MeshFormatError(path, "the file has no vertices")
    if len(F) == 0:
        raise MeshFormatError(path, f"the file has no faces (only {n} vertices)")
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeshFormatError(
            path,
            f"vertex {i + index_base} has a NaN or infinite coordinate {V[i].tolist()} "
            f"({int(bad.sum())} such vertices)",
            line=locate_vertex(i) if locate_vertex else None,
        )
    outside = (F < 0) | (F >= n)
    if outside.any():
        row, col = (int(x) for x in np.argwhere(outside)[0])
        face = int(polygon[row]) if polygon is not None else row
        raise MeshFormatError(
            path,
            f"face {face} refers to vertex {int(F[row, col]) + index_base}, but the file has "
            f"{n} vertices (valid indices {index_base} to {n - 1 + index_base})",
            line=locate_face(face) if locate_face else None,
        )
    try:
        mesh = FaceMesh(V, F, name=str(path))
    except ValueError as exc:  # not expected after the checks above
        raise MeshFormatError(path, str(exc)) from exc
    logger.debug("read %s: %d vertices, %d triangles", path, mesh.n_vertices, mesh.n_faces)
    return mesh
