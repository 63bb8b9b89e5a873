"""FRGC: range images in the ``.abs`` text format (``.abs.gz`` is read too).

The ``.abs`` file
-----------------
::

    480 rows
    640 columns
    pixels (flag X Y Z):
    <rows*cols flags, 1 where the point is valid>
    <rows*cols X values>
    <rows*cols Y values>
    <rows*cols Z values>

in millimetres, row by row (point ``k`` is row ``k // cols``, column
``k % cols``); invalid points hold ``-999999``.  The values may be broken
into lines differently as long as there are ``4 * rows * cols`` of them.
The grid is triangulated by :func:`tprl.data.rangegrid.grid_mesh`, oriented
towards ``+z``: the scanner looks along ``-z``, so ``Z`` grows towards it.

Landmarks
---------
FRGC ships none.  :func:`read_frgc_scan` finds the three reference points
(``right_eye_outer``, ``left_eye_outer``, ``nose_tip``) from the geometry with
:func:`tprl.landmarks.with_detected_landmarks` (a fit of the built-in average
face, on a copy cleaned as raw scans are), and marks them as detected in the
scan's ``meta["landmarks"]`` with the detector's confidence; a scan where no
face is found reliably is a :class:`~tprl.landmarks.LandmarkDetectionError`
naming the file (``skip_bad`` skips it with that reason).  ``detect=False``
keeps the old estimate, ``nose_tip`` alone: the vertex with the largest ``Z``
in the largest connected component (:func:`frgc_nose_tip`).  Detected
points are good to a few millimetres (see the README's figures); supply your
own landmark files through a manifest where that is not enough.

Names and expressions
---------------------
``02463d452.abs`` is subject ``02463``, recording ``452``.  FRGC's file
names carry no expression (the labels are in its separate metadata), so
**every scan is listed as neutral** (``NE``, intensity 0) with
``meta["expression"] = "unknown"``: FRGC v2 holds many non-neutral scans,
so an expression study on FRGC needs the metadata's labels.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np

from ..errors import MeshFormatError
from ..files import read_bytes, show, to_floats
from ..io.checks import token_line
from ..landmarks import DETECTOR_REVISION
from ..mesh import FaceMesh, connected_components
from ._folders import FolderDataset, database_files, list_folder
from .rangegrid import grid_mesh
from .scan import FaceScan, ScanInfo

__all__ = ["read_abs", "frgc_nose_tip", "parse_frgc_name", "read_frgc_scan", "frgc_dataset"]

_ROWS = re.compile(rb"\s*(\d+)\s+rows\s*", re.IGNORECASE)
_COLUMNS = re.compile(rb"\s*(\d+)\s+columns\s*", re.IGNORECASE)
_NAME = re.compile(r"(?P<subject>\d{5})d(?P<recording>\d+)")
_HEADER_BYTES = 1024  # the three header lines are some 40 bytes
_STEP = 2**20  # bytes of numbers parsed at a time
_SPACE = re.compile(rb"\s")


def _strip_extension(name: str) -> str:
    lower = name.lower()
    for ext in (".abs.gz", ".abs"):
        if lower.endswith(ext):
            return name[: -len(ext)]
    return name


def read_abs(path, *, max_edge_ratio: float | None = 5.0) -> FaceMesh:
    """Read an FRGC ``.abs`` (or gzip-compressed ``.abs.gz``) range image as a triangle mesh.

    Parameters
    ----------
    path : str or path-like
    max_edge_ratio : float or None
        Triangles with an edge longer than this many grid spacings are
        dropped (see :func:`tprl.data.rangegrid.grid_mesh`).

    Returns
    -------
    mesh : FaceMesh
        ``V`` (n, 3) float64 the valid points that a triangle uses, in mm;
        ``F`` (m, 3) int64 oriented towards ``+z``; no landmarks.

    Raises
    ------
    MeshFormatError
        On a missing ``R rows`` / ``C columns`` line, a bad number, a number
        of values other than ``4 * rows * cols`` (the message gives both),
        or no valid triangle.
    FileNotFoundError
        If ``path`` does not exist.
    """
    data = read_bytes(path, gunzip=True)
    rows, cols, start = _grid_size(path, data)
    n = rows * cols
    values = _values(path, data, start, 4 * n, f"a {rows} x {cols} grid needs 4 x {n} = {4 * n} values "
                                               "(flags, X, Y, Z)").reshape(4, rows, cols)
    valid = values[0] != 0
    P = np.ascontiguousarray(np.moveaxis(values[1:], 0, -1))
    return grid_mesh(P, valid, max_edge_ratio=max_edge_ratio, name=str(path))


def _grid_size(path, data: bytes):
    """Rows and columns from the three header lines, and the offset of the numbers."""
    head = data[:_HEADER_BYTES].split(b"\n", 3)
    if len(head) < 4 and len(data) > _HEADER_BYTES:
        raise MeshFormatError(path, f"the first {_HEADER_BYTES} bytes hold fewer than the three header lines "
                                    "of an FRGC .abs file")
    if len(head) < 4:
        raise MeshFormatError(path, "the file is truncated: it ends within its three header lines")
    rows = _ROWS.fullmatch(head[0])
    cols = _COLUMNS.fullmatch(head[1])
    if rows is None:
        raise MeshFormatError(path, "the first line must be '<R> rows'; not an FRGC .abs file", line=1)
    if cols is None:
        raise MeshFormatError(path, "the second line must be '<C> columns'", line=2)
    for line, (match, what) in enumerate([(rows, "rows"), (cols, "columns")], 1):
        if len(match.group(1)) > 9:
            raise MeshFormatError(path, f"{show(match.group(1), 12)} {what}: too many for a range image", line=line)
    return int(rows.group(1)), int(cols.group(1)), sum(len(h) + 1 for h in head[:3])


def _values(path, data: bytes, start: int, count: int, needs: str) -> np.ndarray:
    """The ``count`` numbers of ``data[start:]``, parsed a step at a time.

    Only one step's tokens exist as Python objects at any time, and the result
    is allocated only if the file is long enough to hold ``count`` numbers (two
    bytes each at least), so a header that announces a huge grid costs nothing.
    """
    values = np.empty(count if 2 * count - 1 <= len(data) - start else 0)
    found, pos = 0, start
    while pos < len(data):
        space = _SPACE.search(data, min(pos + _STEP, len(data)))
        end = space.start() if space else len(data)
        tokens = data[pos:end].split()
        take = tokens[:max(values.size - found, 0)]
        if take:
            values[found:found + len(take)] = to_floats(path, take, "values",
                                                        locate=lambda k: token_line(data, pos, end, k))
        found, pos = found + len(tokens), end
    if found != count:
        raise MeshFormatError(path, f"{needs}, the file holds {found}" + (" (truncated)" if found < count else ""))
    return values


def frgc_nose_tip(mesh: FaceMesh) -> np.ndarray:
    """The vertex with the largest ``z`` in the largest connected component of ``mesh``.

    Parameters
    ----------
    mesh : FaceMesh
        A frontal range scan, ``+z`` towards the sensor.

    Returns
    -------
    tip : (3,) float64
    """
    _, labels = connected_components(mesh.F, mesh.n_vertices)
    largest = np.bincount(labels).argmax()
    inside = np.flatnonzero(labels == largest)
    return mesh.V[inside[int(np.argmax(mesh.V[inside, 2]))]].copy()


def parse_frgc_name(name) -> dict:
    """Parse an FRGC file name such as ``02463d452.abs``.

    Returns
    -------
    labels : dict
        ``subject`` (``"02463"``) and ``recording`` (``"452"``).

    Raises
    ------
    MeshFormatError
        If the name is not ``<5 digits>d<digits>``.

    Examples
    --------
    >>> parse_frgc_name("nd1/Fall2003range/02463d452.abs.gz")
    {'subject': '02463', 'recording': '452'}
    """
    stem = _strip_extension(Path(name).name)
    match = _NAME.fullmatch(stem)
    if match is None:
        raise MeshFormatError(name, f"not an FRGC file name: {stem!r} is not <5 digits>d<digits>, e.g. 02463d452")
    return match.groupdict()


def _info(path: Path) -> ScanInfo:
    labels = parse_frgc_name(path)
    meta = {"database": "FRGC", "recording": labels["recording"], "expression": "unknown"}
    return ScanInfo(labels["subject"], "NE", 0, str(path), meta)


def read_frgc_scan(path, *, max_edge_ratio: float | None = 5.0, detect: bool = True) -> FaceScan:
    """Read one FRGC scan, with its reference points found from the geometry (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        An ``.abs`` or ``.abs.gz`` file named like ``02463d452.abs``.
    max_edge_ratio : float or None
        See :func:`read_abs`.
    detect : bool
        Find the three reference points (the default); else only ``nose_tip``
        is estimated, as the largest ``Z``.

    Returns
    -------
    scan : FaceScan
        Labelled ``NE``, intensity 0, ``meta["expression"] = "unknown"``;
        with ``detect``, ``meta["landmarks"]`` is the detection's record
        (:meth:`~tprl.landmarks.DetectedLandmarks.record`) as JSON.

    Raises
    ------
    MeshFormatError
        On a bad name or file.
    LandmarkDetectionError
        With ``detect``, if no face is found reliably.
    FileNotFoundError
        If ``path`` does not exist.
    """
    path = Path(path)
    info = _info(path)
    mesh = read_abs(path, max_edge_ratio=max_edge_ratio)
    if not detect:
        return FaceScan(info, mesh.with_landmarks({"nose_tip": frgc_nose_tip(mesh)}))
    from ..landmarks import with_detected_landmarks

    mesh, found = with_detected_landmarks(mesh)
    return FaceScan(dataclasses.replace(info, meta={**info.meta, "landmarks": json.dumps(found.record())}), mesh)


def _files(info: ScanInfo) -> tuple:
    return (Path(info.source),)


def _load(info: ScanInfo) -> FaceScan:
    return read_frgc_scan(info.source)


_load.revision = f"detector{DETECTOR_REVISION}"


def frgc_dataset(root, *, skip_bad: bool = False, check: bool = False) -> FolderDataset:
    """List an FRGC folder (any depth of ``.abs`` / ``.abs.gz`` files); scans are read when used.

    Parameters
    ----------
    root : str or path-like
    skip_bad : bool
        If True, files with an unparsable name are logged, listed in
        ``dataset.skipped`` and left out (with ``check``, bad files too); if
        False the first one raises.
    check : bool
        Also read every scan now, so that bad files are found while listing.

    Returns
    -------
    dataset : FolderDataset
        Every scan labelled neutral (see the module docstring), by subject.

    Raises
    ------
    MeshFormatError
        On the first bad file, without ``skip_bad``.
    FileNotFoundError, NotADirectoryError
        If ``root`` is not a folder.
    """
    paths = database_files(root, (".abs", ".abs.gz"))
    return list_folder(root, paths, _info, _load, name=f"FRGC {root}", skip_bad=skip_bad, check=check,
                       sort_key=lambda info: (info.subject, info.source), files=_files)
