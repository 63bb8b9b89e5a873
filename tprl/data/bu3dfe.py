"""BU-3DFE: the paper's database, read from (and written to) its own folder layout.

Layout and names
----------------
::

    ROOT/F0001/F0001_NE00WH_F3D.wrl     the cropped face mesh (VRML 2.0)
    ROOT/F0001/F0001_NE00WH_F3D.bnd     its 83 landmarks
    ROOT/F0001/F0001_HA04WH_F3D.wrl ...

A file name is ``<sex><number>_<expression><intensity><ethnicity>_<kind>``:
sex ``F`` or ``M``; a 4-digit subject number; an expression code among
``NE AN DI FE HA SA SU``; the intensity ``00`` (neutral only) to ``04``; a
2-letter ethnicity code (``WH`` white, ``BL`` black, ``AE`` East Asian,
``AM`` Middle-East Asian, ``LA`` Hispanic/Latino, ``IN`` Indian; any two
letters are accepted, ``XX`` is what :func:`write_bu3dfe` writes when the
ethnicity is unknown); and the kind ``F3D`` (the cropped face the ``.bnd``
belongs to) or ``RAW`` (the uncropped scan).  :func:`parse_bu3dfe_name`
accepts both kinds; :func:`bu3dfe_dataset` lists only ``F3D`` meshes and
reports ``RAW`` ones as excluded, since the landmarks index the F3D mesh.

The ``.bnd`` file
-----------------
83 rows ``index x y z``, separated by one or more tabs or spaces (blank
lines and CRLF line ends are fine).  ``index`` is the 0-based index of the
mesh vertex the point sits on; it is checked against the mesh but the
point's own ``x y z`` are used, and must lie on the mesh's surface
(:func:`tprl.mesh.check_landmarks_on_surface`, the rule of every landmark
reader; errors name the ``.bnd`` file).  The rows follow BU-3DFE's order: 0-7 and
8-15 the two eyes (rows 0 and 8 their inner corners, 4 and 12 their outer
corners), 16-25 and 26-35 the brows, 36-47 the nose, 48-67 the mouth, 68-82
the face contour.

Which eye is which
------------------
Not assumed from the row order: the face's frame is built from the points
(see :mod:`tprl.data.faceframe`) with

- ``lateral`` = row 12 - row 4 (the outer eye corners),
- ``up`` = mean of the four eye corners (rows 0, 4, 8, 12) - midpoint of the
  two mouth corners (the two points of rows 48-67 farthest apart),
- ``forward`` = centroid of the nose points (rows 36-47) - mean of those six
  corners: the nose stands in front of the plane of the eyes and mouth,

so ``frontal`` is the normal of the plane through the eye line and the
eyes-mouth line, pointing to the nose's side, and ``right = frontal x up``.
Of rows 4 and 12, the one farther along ``right`` is ``right_eye_outer``;
rows 0 and 8 are decided the same way (``right_eye_inner``).  The decision
depends on the landmarks only, so it holds in any pose and whatever the
order of the two eyes' rows.

The nose tip
------------
The 83 points have none.  ``nose_tip`` is the mesh vertex that lies
farthest along ``frontal`` among the vertices within ``1.25 x r`` of the
centroid of the nose points, where ``r`` is the largest distance of a nose
point from that centroid.  Its error comes from the tilt of the estimated
frontal direction (a few degrees: the eye and mouth corners lie at nearly
the same depth) times the nose tip's radius of curvature, plus half a mesh
edge; ``tests/test_bu3dfe.py`` measures it on analytic faces with a known
tip, in random poses: 0.3 mm on average, 0.74 mm at most, on 0.7 and 1 mm
meshes (the estimated frontal direction is tilted by 4.6 degrees there).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Iterable

import numpy as np
from scipy.spatial import cKDTree

from ..descriptor import check_reference_points_apart
from ..errors import LandmarkError, MeshFormatError
from ..io import read_mesh, write_mesh, write_text_atomic
from ..files import read_bytes, show
from ..mesh import check_landmarks_on_surface, mean_edge_length
from ._folders import Excluded, FolderDataset, database_files, list_folder
from .faceframe import FaceFrame, face_frame, is_subject_right, most_prominent_vertex
from .scan import EXPRESSIONS, FaceScan, ScanInfo

__all__ = [
    "BND_ROWS",
    "parse_bu3dfe_name",
    "read_bnd",
    "bu3dfe_frame",
    "bu3dfe_landmarks",
    "read_bu3dfe_scan",
    "bnd_landmarks",
    "bu3dfe_dataset",
    "write_bu3dfe",
]

logger = logging.getLogger("tprl.data")

#: Number of rows of a BU-3DFE ``.bnd`` file.
BND_ROWS = 83

_INNER = (0, 8)
_OUTER = (4, 12)
_NOSE = slice(36, 48)
_MOUTH = slice(48, 68)
#: How far around the nose landmarks the nose tip is looked for, in units of their spread.
_NOSE_SEARCH = 1.25

_NAME = re.compile(
    r"(?P<sex>[FM])(?P<number>\d{4})_(?P<expression>[A-Z]{2})(?P<intensity>\d{2})"
    r"(?P<ethnicity>[A-Z]{2})_(?P<kind>F3D|RAW)",
    re.IGNORECASE,
)
_SUFFIXES = (".wrl", ".vrml", ".bnd")
_SUBJECT = re.compile(r"[FM]\d{4}")


def parse_bu3dfe_name(name) -> dict:
    """Parse a BU-3DFE file name such as ``F0001_HA04WH_F3D.wrl``.

    Parameters
    ----------
    name : str or path-like
        A file name or path; a ``.wrl``, ``.vrml`` or ``.bnd`` extension is
        dropped.  Letters may be of either case.

    Returns
    -------
    labels : dict
        ``subject`` (``"F0001"``), ``sex`` (``"F"``), ``number`` (int),
        ``expression`` (``"HA"``), ``intensity`` (int 0-4), ``ethnicity``
        (``"WH"``), ``kind`` (``"F3D"`` or ``"RAW"``); letters upper case.

    Raises
    ------
    MeshFormatError
        If the name does not have that form, the expression code is unknown,
        or the intensity is not 00 for neutral and 01-04 otherwise.

    Examples
    --------
    >>> labels = parse_bu3dfe_name("F0001/F0001_HA04WH_F3D.wrl")
    >>> labels["subject"], labels["expression"], labels["intensity"], labels["ethnicity"]
    ('F0001', 'HA', 4, 'WH')
    """
    path = Path(name)
    stem = path.name
    if path.suffix.lower() in _SUFFIXES:
        stem = stem[: -len(path.suffix)]
    match = _NAME.fullmatch(stem)
    if match is None:
        raise MeshFormatError(
            name,
            f"not a BU-3DFE file name: {stem!r} is not <F|M><4 digits>_<expression><00-04>"
            "<ethnicity>_<F3D|RAW>, e.g. F0001_NE00WH_F3D",
        )
    labels = {key: value.upper() for key, value in match.groupdict().items()}
    if labels["expression"] not in EXPRESSIONS:
        raise MeshFormatError(
            name, f"unknown BU-3DFE expression code {labels['expression']!r} in {stem!r}; "
                  f"expected one of {', '.join(EXPRESSIONS)}",
        )
    intensity = int(labels["intensity"])
    neutral = labels["expression"] == "NE"
    if intensity > 4 or neutral != (intensity == 0):
        want = "00" if neutral else "01 to 04"
        raise MeshFormatError(
            name, f"intensity {labels['intensity']} in {stem!r}: {labels['expression']} needs {want}"
        )
    labels["intensity"] = intensity
    labels["number"] = int(labels["number"])
    labels["subject"] = f"{labels['sex']}{labels['number']:04d}"
    return labels


def read_bnd(path, *, n_vertices: int | None = None, mesh_name: str = "the mesh"):
    """Read a BU-3DFE ``.bnd`` landmark file.

    Parameters
    ----------
    path : str or path-like
    n_vertices : int, optional
        The number of vertices of the mesh the file belongs to; when given,
        every index must be below it.
    mesh_name : str
        How to call that mesh in error messages.

    Returns
    -------
    indices : (83,) int64
        The vertex index of each row.
    points : (83, 3) float64
        The points, in file order.

    Raises
    ------
    MeshFormatError
        On a row that is not an integer and three numbers, a NaN or infinite
        value, or a number of rows other than 83 (the message gives the count).
    LandmarkError
        On an index below 0 or (with ``n_vertices``) beyond the mesh; the
        message names the file, the line, the row and the index.
    FileNotFoundError
        If ``path`` does not exist.
    """
    text = read_bytes(path).decode("latin-1")
    indices, points, lines = [], [], []
    for lineno, raw in enumerate(text.splitlines(), 1):
        tokens = raw.split()
        if not tokens:
            continue
        if len(tokens) != 4:
            raise MeshFormatError(
                path, f"a row holds {len(tokens)} values; expected 'index x y z'", line=lineno
            )
        try:
            index = int(tokens[0])
        except ValueError:
            raise MeshFormatError(
                path, f"{show(tokens[0].encode())} is not an integer vertex index", line=lineno
            ) from None
        try:
            point = [float(t) for t in tokens[1:]]
        except ValueError:
            bad = next(t for t in tokens[1:] if not _is_float(t))
            raise MeshFormatError(path, f"{show(bad.encode())} is not a number", line=lineno) from None
        if not np.isfinite(point).all():
            raise MeshFormatError(path, f"the point {point} has a NaN or infinite coordinate", line=lineno)
        indices.append(index)
        points.append(point)
        lines.append(lineno)
    if len(points) != BND_ROWS:
        raise MeshFormatError(
            path, f"the file has {len(points)} landmark rows; a BU-3DFE .bnd file has {BND_ROWS}"
        )
    indices = np.array(indices, dtype=np.int64)
    limit = n_vertices if n_vertices is not None else np.iinfo(np.int64).max
    outside = np.flatnonzero((indices < 0) | (indices >= limit))
    if outside.size:
        row = int(outside[0])
        has = f"; {mesh_name} has {n_vertices} vertices (valid indices 0 to {n_vertices - 1})" \
            if n_vertices is not None else "; indices start at 0"
        raise LandmarkError(
            f"{path}, line {lines[row]}: landmark row {row} refers to vertex {int(indices[row])}{has}"
        )
    return indices, np.array(points, dtype=np.float64)


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _check_annotation(annotation, name: str) -> np.ndarray:
    P = np.asarray(annotation, dtype=np.float64)
    if P.shape != (BND_ROWS, 3):
        raise ValueError(f"{name}: a BU-3DFE annotation must have shape ({BND_ROWS}, 3), got {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError(f"{name}: the annotation holds NaN or infinite coordinates")
    return P


def bu3dfe_frame(annotation, *, name: str = "annotation") -> FaceFrame:
    """The face's frame from BU-3DFE's 83 points (the rule in the module docstring).

    Parameters
    ----------
    annotation : (83, 3) array_like of float
        The points, in ``.bnd`` order.
    name : str
        The scan, for error messages.

    Returns
    -------
    frame : FaceFrame
        ``right``, ``up``, ``frontal`` unit vectors.

    Raises
    ------
    ValueError
        On a wrong shape or non-finite values.
    LandmarkError
        If the points are degenerate (eyes and mouth on one line, the nose in
        their plane).
    """
    P = _check_annotation(annotation, name)
    return _frame(P, name)


def _frame(P: np.ndarray, name: str) -> FaceFrame:
    eye_corners = P[list(_INNER + _OUTER)]
    mouth = P[_MOUTH]
    gaps = ((mouth[:, None, :] - mouth[None, :, :]) ** 2).sum(axis=2)
    i, j = np.unravel_index(int(np.argmax(gaps)), gaps.shape)
    mouth_corners = mouth[[i, j]]
    corners = np.concatenate([eye_corners, mouth_corners])
    return face_frame(
        lateral=P[_OUTER[1]] - P[_OUTER[0]],
        up=eye_corners.mean(axis=0) - mouth_corners.mean(axis=0),
        forward=P[_NOSE].mean(axis=0) - corners.mean(axis=0),
        name=name,
    )


def bu3dfe_landmarks(annotation, V, *, name: str = "annotation") -> dict[str, np.ndarray]:
    """The named landmarks of a BU-3DFE scan: eye corners by side, and the estimated nose tip.

    Parameters
    ----------
    annotation : (83, 3) array_like of float
        The points, in ``.bnd`` order (either eye first).
    V : (n, 3) array_like of float
        The mesh vertices, searched for the nose tip.
    name : str
        The scan, for error messages.

    Returns
    -------
    landmarks : dict of str to (3,) float64
        ``right_eye_outer``, ``left_eye_outer``, ``right_eye_inner``,
        ``left_eye_inner`` (points of the annotation) and ``nose_tip`` (a
        vertex of ``V``), decided by the rules in the module docstring.

    Raises
    ------
    ValueError
        On a wrong shape or non-finite values.
    LandmarkError
        If the frame is degenerate or no vertex lies near the nose landmarks.
    """
    P = _check_annotation(annotation, name)
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"{name}: V must have shape (n, 3), got {V.shape}")
    frame = _frame(P, name)
    marks = {}
    for kind, (a, b) in (("outer", _OUTER), ("inner", _INNER)):
        right, left = (a, b) if is_subject_right(P[a], P[b], frame) else (b, a)
        marks[f"right_eye_{kind}"] = P[right].copy()
        marks[f"left_eye_{kind}"] = P[left].copy()
    nose = P[_NOSE]
    centre = nose.mean(axis=0)
    radius = _NOSE_SEARCH * float(np.sqrt(((nose - centre) ** 2).sum(axis=1).max()))
    tip = most_prominent_vertex(V, frame.frontal, centre=centre, radius=max(radius, 1e-6), name=name)
    marks["nose_tip"] = V[tip].copy()
    return {key: marks[key] for key in
            ("right_eye_outer", "left_eye_outer", "nose_tip", "right_eye_inner", "left_eye_inner")}


def read_bu3dfe_scan(path, *, bnd=None) -> FaceScan:
    """Read one BU-3DFE scan: the ``.wrl`` mesh, its ``.bnd`` landmarks and the labels of its name.

    Parameters
    ----------
    path : str or path-like
        The ``*_F3D.wrl`` (or ``_RAW``) file; its name gives the labels.
    bnd : str or path-like, optional
        The landmark file; by default ``path`` with the extension ``.bnd``.

    Returns
    -------
    scan : FaceScan
        ``mesh`` with the landmarks of :func:`bu3dfe_landmarks`,
        ``annotation`` the (83, 3) points, ``info.meta`` holding ``sex``,
        ``ethnicity``, ``kind`` and ``database="BU-3DFE"``.

    Raises
    ------
    MeshFormatError
        On a bad name, mesh or ``.bnd`` file (the message names the file).
    LandmarkError
        On a ``.bnd`` index beyond the mesh, a row farther from its surface than
        :func:`tprl.mesh.landmark_tolerance`, outer eye corners that coincide
        (:func:`tprl.descriptor.check_reference_points_apart`), or rows that give
        no face frame; the message names the ``.bnd`` file.
    FileNotFoundError
        If the mesh or the ``.bnd`` file does not exist.
    """
    path = Path(path)
    info = _info(path)
    bnd = Path(bnd) if bnd is not None else path.with_suffix(".bnd")
    mesh = read_mesh(path)
    marks, points = bnd_landmarks(bnd, mesh)
    return FaceScan(info, mesh.with_landmarks(marks), points)


def bnd_landmarks(bnd, mesh, *, tolerance: float | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The named landmarks of a mesh from its BU-3DFE ``.bnd`` file, as :func:`read_bu3dfe_scan` reads them.

    Parameters
    ----------
    bnd : str or path-like
        The landmark file of ``mesh`` (its indices must be vertices of ``mesh``).
    mesh : FaceMesh
        The face, named after its file (for messages); any file name.
    tolerance : float, optional
        The largest distance of a row from the surface, in mesh units; by
        default :func:`tprl.mesh.landmark_tolerance`.

    Returns
    -------
    landmarks : dict of str to (3,) float64
        :func:`bu3dfe_landmarks`: the eye corners by side and the nose tip.
    points : (83, 3) float64
        The file's rows, in order.

    Raises
    ------
    MeshFormatError, LandmarkError
        As :func:`read_bu3dfe_scan`; the message names the ``.bnd`` file.
    """
    _, points = read_bnd(bnd, n_vertices=mesh.n_vertices, mesh_name=mesh.name)
    check_landmarks_on_surface(mesh.V, mesh.F, points, [f"row {k}" for k in range(BND_ROWS)], source=str(bnd),
                               mesh_name=mesh.name, tolerance=tolerance)
    # the outer eye corners, before their sides are known: points that coincide give no eye line (the rule and
    # the message of every landmark reader)
    check_reference_points_apart({"right_eye_outer": points[_OUTER[0]], "left_eye_outer": points[_OUTER[1]]},
                                 mean_edge_length(mesh.V, mesh.F), source=str(bnd))
    return bu3dfe_landmarks(points, mesh.V, name=str(bnd)), points


def _info(path: Path) -> ScanInfo:
    labels = parse_bu3dfe_name(path)
    meta = {"database": "BU-3DFE", "sex": labels["sex"], "ethnicity": labels["ethnicity"], "kind": labels["kind"]}
    return ScanInfo(labels["subject"], labels["expression"], labels["intensity"], str(path), meta)


def _describe(path: Path) -> ScanInfo:
    """Labels of a listed ``.wrl``; checks its ``.bnd`` (cheap) so that a bad one is found now."""
    info = _info(path)
    if info.meta["kind"] != "F3D":
        raise Excluded("a RAW scan: BU-3DFE's landmarks belong to the F3D mesh")
    bnd = path.with_suffix(".bnd")
    if not bnd.is_file():
        raise MeshFormatError(path, f"has no landmark file {bnd.name} beside it")
    read_bnd(bnd)
    return info


def _files(info: ScanInfo) -> tuple:
    return Path(info.source), Path(info.source).with_suffix(".bnd")


def _load(info: ScanInfo) -> FaceScan:
    return read_bu3dfe_scan(info.source)


def _order(info: ScanInfo):
    return info.subject, EXPRESSIONS.index(info.expression), info.intensity, info.source


def bu3dfe_dataset(root, *, skip_bad: bool = False, check: bool = False) -> FolderDataset:
    """List a BU-3DFE folder; scans are read when used.

    Parameters
    ----------
    root : str or path-like
        The database folder (``ROOT/F0001/F0001_NE00WH_F3D.wrl`` ...); any
        depth of sub-folders is searched for ``.wrl`` files.
    skip_bad : bool
        If True, bad files (an unparsable name, a missing or malformed
        ``.bnd``) are logged, listed in ``dataset.skipped`` as
        ``(path, reason)`` and left out; if False the first one raises.
    check : bool
        Also read every mesh now (slow: the whole database), so that bad
        meshes and out-of-range ``.bnd`` indices are found while listing.
        Without it they raise when the scan is loaded.

    Returns
    -------
    dataset : FolderDataset
        Ordered by subject, expression (``NE AN DI FE HA SA SU``) and
        intensity.  ``dataset.excluded`` lists the ``_RAW`` meshes.

    Raises
    ------
    MeshFormatError, LandmarkError
        On the first bad file, without ``skip_bad``.
    FileNotFoundError, NotADirectoryError
        If ``root`` is not a folder.
    """
    paths = database_files(root, (".wrl", ".vrml"))
    return list_folder(root, paths, _describe, _load, name=f"BU-3DFE {root}",
                       skip_bad=skip_bad, check=check, sort_key=_order, files=_files)


def write_bu3dfe(scans, root) -> list[Path]:
    """Write scans in BU-3DFE's layout and formats: ``ROOT/F0001/F0001_HA04WH_F3D.wrl`` + ``.bnd``.

    Parameters
    ----------
    scans : FaceScan or iterable of FaceScan
        Each with ``annotation`` an (83, 3) array in ``.bnd`` order.  A
        subject id of BU-3DFE's form (``F0001``, ``M0012``) is kept; other
        ids are renumbered in order of first appearance, after the highest
        number already in use, with the sex ``info.meta["sex"]`` (``F`` when
        unknown) -- the renaming is logged.  The ethnicity is
        ``info.meta["ethnicity"]`` when it is two letters, else ``XX``.
    root : str or path-like
        The database folder, created if needed.

    Returns
    -------
    paths : list of Path
        The ``.wrl`` files written, in order.

    Each ``.bnd`` row is the index of the mesh vertex nearest to the point,
    then the point itself (full precision).  Every file is written
    atomically, the ``.bnd`` before its ``.wrl``, so a listing (which starts
    from the ``.wrl`` files) never sees a mesh without its landmarks.

    Raises
    ------
    TypeError
        If an item is not a FaceScan.
    ValueError
        If a scan has no (83, 3) annotation, or two scans would get the same file.
    """
    if isinstance(scans, FaceScan):
        scans = [scans]
    elif not isinstance(scans, Iterable):
        raise TypeError(f"scans must be a FaceScan or an iterable of them, got {type(scans).__name__}")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    ids = _SubjectIds()
    written, seen = [], {}
    for scan in scans:
        if not isinstance(scan, FaceScan):
            raise TypeError(f"scans must hold FaceScan objects, got {type(scan).__name__}")
        if scan.annotation is None:
            raise ValueError(
                f"{scan.info.source}: scan {scan.key} has no annotation; BU-3DFE needs its "
                f"{BND_ROWS} landmark points (FaceScan.annotation, shape ({BND_ROWS}, 3))"
            )
        P = _check_annotation(scan.annotation, f"{scan.info.source} ({scan.key})")
        subject = ids.get(scan.info)
        ethnicity = str(scan.info.meta.get("ethnicity", "XX")).upper()
        if not re.fullmatch(r"[A-Z]{2}", ethnicity):
            ethnicity = "XX"
        stem = f"{subject}_{scan.expression}{scan.intensity:02d}{ethnicity}_F3D"
        if stem in seen:
            raise ValueError(f"scans {seen[stem]} and {scan.info.source} would both be written as {stem}")
        seen[stem] = scan.info.source
        folder = root / subject
        folder.mkdir(exist_ok=True)
        index = cKDTree(scan.mesh.V).query(P)[1]
        rows = "".join(f"{int(i)}\t{x!r}\t{y!r}\t{z!r}\n" for i, (x, y, z) in zip(index, P.tolist()))
        write_text_atomic(folder / f"{stem}.bnd", rows)
        write_mesh(folder / f"{stem}.wrl", scan.mesh)
        written.append(folder / f"{stem}.wrl")
    logger.info("wrote %d BU-3DFE scans to %s", len(written), root)
    return written


class _SubjectIds:
    """BU-3DFE ids for the subjects met while writing (see :func:`write_bu3dfe`)."""

    def __init__(self):
        self._ids: dict[str, str] = {}
        self._used: set[int] = set()

    def get(self, info: ScanInfo) -> str:
        if info.subject in self._ids:
            return self._ids[info.subject]
        if _SUBJECT.fullmatch(info.subject):
            new = info.subject
        else:
            sex = str(info.meta.get("sex", "F")).upper()
            sex = sex if sex in ("F", "M") else "F"
            number = max(self._used, default=0) + 1
            if number > 9999:
                raise ValueError("BU-3DFE subject numbers have 4 digits; more than 9999 subjects")
            new = f"{sex}{number:04d}"
            logger.info("subject %r is written as BU-3DFE subject %s", info.subject, new)
        self._used.add(int(new[1:]))
        self._ids[info.subject] = new
        return new
