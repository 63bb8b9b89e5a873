"""Landmark files: one named point (or vertex index) per row.

A row is ``x y z``, or a single integer -- the index of a mesh vertex --,
either optionally preceded by a name (a first token that is not a number)::

    # the paper's three reference points
    right_eye_outer  -45.1  31.0  20.2
    left_eye_outer    44.8  30.7  19.9
    nose_tip          0.3  -2.1  61.5

Values may be separated by spaces, tabs or commas; ``#`` starts a comment and
blank lines are skipped.  Rows without names get the names passed by the
caller, in order (by default :data:`tprl.mesh.REFERENCE_LANDMARKS`).

Read with their mesh, the landmarks must lie on its surface: farther than
:func:`tprl.mesh.landmark_tolerance` (2 % of the bounding-box diagonal, or
one mean edge length) is a :class:`~tprl.errors.LandmarkError` naming the
file, the line, the landmark and its distance.  Messages quote at most a
short, escaped excerpt of what the file holds.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import LandmarkError, MeshFormatError
from ..files import atomic_write, parses, read_bytes, show
from ..mesh import REFERENCE_LANDMARKS, FaceMesh, check_landmarks_on_surface

__all__ = ["read_landmarks", "write_landmarks"]

_TOKEN = re.compile(r"[^\s,]+")
_GOOD_NAME = re.compile(r"[^\s,#]+")


def read_landmarks(path, *, mesh=None, names: Sequence[str] | None = None,
                   tolerance: float | None = None) -> dict[str, np.ndarray]:
    """Read named landmark points from a text file.

    Parameters
    ----------
    path : str or path-like
        The landmark file (format in the module docstring).
    mesh : FaceMesh or (n, 3) array_like of float, optional
        Needed when rows hold vertex indices: index ``i`` becomes ``mesh.V[i]``.
        A FaceMesh also has every landmark checked against its surface.
    names : sequence of str, optional
        Names of rows that carry none, in order; the file must then have
        exactly ``len(names)`` rows.  Defaults to ``REFERENCE_LANDMARKS``
        (right_eye_outer, left_eye_outer, nose_tip).  When the rows are named
        and ``names`` is given, every one of ``names`` must be in the file.
    tolerance : float, optional
        With ``mesh`` a FaceMesh: the largest distance of a landmark from its
        surface, in mesh units; by default :func:`tprl.mesh.landmark_tolerance`.
        ``np.inf`` accepts any distance.

    Returns
    -------
    landmarks : dict of str to (3,) float64
        In file order.

    Raises
    ------
    MeshFormatError
        On an empty file, a bad number, a row of the wrong length, a NaN or infinite
        value, a duplicate name, only some rows named, or unnamed rows that do not
        match ``names`` in number.
    LandmarkError
        On a vertex index without ``mesh`` or outside it, a requested name missing, or
        (``mesh`` a FaceMesh) a landmark farther from its surface than ``tolerance``.
    FileNotFoundError
        If ``path`` does not exist.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "marks.txt"
    >>> _ = path.write_text("1 2 3\\n4, 5, 6\\n7\\t8\\t9\\n")
    >>> marks = read_landmarks(path)
    >>> list(marks), marks["nose_tip"].tolist()
    (['right_eye_outer', 'left_eye_outer', 'nose_tip'], [7.0, 8.0, 9.0])
    """
    requested = _check_names(names)
    if tolerance is not None and not (isinstance(tolerance, (int, float, np.number)) and tolerance >= 0):
        raise ValueError(f"tolerance must be a non-negative number of mesh units, got {tolerance!r}")
    rows = _parse_rows(path, _text(path))
    if not rows:
        raise MeshFormatError(path, "the file holds no landmark rows (only comments or blank lines)")
    named = [r for r in rows if r[1] is not None]
    if named and len(named) != len(rows):
        plain = next(r for r in rows if r[1] is None)
        raise MeshFormatError(path, f"line {named[0][0]} names its landmark but line {plain[0]} does not; name "
                                    "every row or none", line=plain[0])
    keys = [name for _, name, _ in rows] if named else list(requested)
    seen = {}
    for lineno, name, _ in named:
        if name in seen:
            raise MeshFormatError(path, f"landmark {show(name.encode())} appears twice (first on line {seen[name]})",
                                  line=lineno)
        seen[name] = lineno
    absent = [n for n in requested if n not in seen] if named and names is not None else []
    if absent:
        has = ", ".join(show(k.encode()) for k in keys[:5]) + (f" and {len(keys) - 5} more" if len(keys) > 5 else "")
        raise LandmarkError(f"{path}: no landmark {absent[0]!r} (the file has: {has})")
    if not named and len(rows) != len(requested):
        raise MeshFormatError(path, f"found {len(rows)} landmark rows without names, expected {len(requested)} "
                                    f"(one per name: {', '.join(requested)})")
    V = _mesh_vertices(mesh)
    marks = {key: _resolve(path, lineno, value, V) for key, (lineno, _, value) in zip(keys, rows)}
    if isinstance(mesh, FaceMesh):
        check_landmarks_on_surface(mesh.V, mesh.F, list(marks.values()), keys, source=str(path), mesh_name=mesh.name,
                                   lines=[lineno for lineno, _, _ in rows], tolerance=tolerance)
    return marks


def _check_names(names):
    if names is None:
        return tuple(REFERENCE_LANDMARKS)
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise TypeError(f"names must be a sequence of strings, got {names!r}")
    names = tuple(names)
    if len(set(names)) != len(names):
        raise ValueError(f"names must be distinct, got {names!r}")
    if not names:
        raise ValueError("names must not be empty")
    return names


def _text(path) -> str:
    data = read_bytes(path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MeshFormatError(path, "the file is not UTF-8 text", line=data.count(b"\n", 0, exc.start) + 1) from exc


def _parse_rows(path, text: str):
    """(line, name or None, (3,) point or int index) of every row."""
    rows = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        tokens = _TOKEN.findall(raw.split("#", 1)[0])
        if not tokens:
            continue
        name = None
        if not parses(float, tokens[0]):
            name, tokens = tokens[0], tokens[1:]
        rows.append((lineno, name, _row_value(path, lineno, name, tokens)))
    return rows


def _row_value(path, lineno, name, tokens):
    who = f"landmark {show(name.encode())}" if name else "the row"
    if len(tokens) == 1:
        try:
            return int(tokens[0])
        except ValueError:
            raise MeshFormatError(path, f"{who} holds one value, {show(tokens[0].encode())}; a single value must be "
                                        "an integer vertex index", line=lineno) from None
    if len(tokens) != 3:
        raise MeshFormatError(path, f"{who} holds {len(tokens)} values; expected x y z (3 numbers) or one vertex "
                                    "index", line=lineno)
    try:
        point = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not parses(float, t))
        raise MeshFormatError(path, f"{who}: {show(bad.encode())} is not a number", line=lineno) from None
    if not np.isfinite(point).all():
        raise MeshFormatError(path, f"{who} has a NaN or infinite coordinate {point.tolist()}", line=lineno)
    return point


def _mesh_vertices(mesh):
    V = mesh.V if isinstance(mesh, FaceMesh) else None if mesh is None else np.asarray(mesh, dtype=np.float64)
    if V is not None and (V.ndim != 2 or V.shape[1] != 3):
        raise ValueError(f"mesh must be a FaceMesh or an (n, 3) vertex array, got shape {V.shape}")
    return V


def _resolve(path, lineno, value, V) -> np.ndarray:
    if not isinstance(value, int):
        return value
    if V is None:
        raise LandmarkError(f"{path}, line {lineno}: the row holds vertex index {value}; pass mesh= to turn "
                            "indices into points")
    if not 0 <= value < len(V):
        raise LandmarkError(f"{path}, line {lineno}: vertex index {value} is out of range; the mesh has {len(V)} "
                            f"vertices (valid indices 0 to {len(V) - 1})")
    return np.array(V[value], dtype=np.float64)


def write_landmarks(path, landmarks: Mapping[str, np.ndarray]) -> None:
    """Write ``name x y z`` rows (full precision), atomically, in a form :func:`read_landmarks` reads back.

    ``landmarks`` maps names to (3,) points.  A ``ValueError`` on an empty mapping, a point that is
    not 3 finite numbers, or a name that is empty, holds white space, a comma or ``#``, or reads as a number.
    """
    if not isinstance(landmarks, Mapping):
        raise TypeError(f"landmarks must be a mapping of names to points, got {type(landmarks).__name__}")
    if not landmarks:
        raise LandmarkError("landmarks is empty; there is nothing to write")
    lines = ["# tprl landmarks: name x y z\n"]
    for name, point in landmarks.items():
        if not isinstance(name, str) or not _GOOD_NAME.fullmatch(name) or parses(float, name):
            raise LandmarkError(f"landmark name {name!r} cannot be written: it must be a word without white space, "
                                "commas or '#' that does not read as a number")
        p = np.asarray(point, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not all(math.isfinite(c) for c in p.tolist()):
            raise LandmarkError(f"landmark {name!r} must be 3 finite numbers, got {point!r}")
        x, y, z = p.tolist()
        lines.append(f"{name} {x!r} {y!r} {z!r}\n")
    with atomic_write(path) as file:
        file.write("".join(lines).encode("utf-8"))
