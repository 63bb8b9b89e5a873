"""FRGC: range images in the ``.abs`` text format (``.abs.gz`` is read too).

The ``.abs`` file
-----------------
A text range image, read by :func:`tprl.io.abs.read_abs` (also through
:func:`tprl.io.read_mesh`), which describes the format.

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
from ..io.abs import read_abs
from ..landmarks import DETECTOR_REVISION
from ..mesh import FaceMesh, connected_components
from ._folders import FolderDataset, database_files, list_folder
from .scan import FaceScan, ScanInfo

__all__ = ["read_abs", "frgc_nose_tip", "parse_frgc_name", "read_frgc_scan", "frgc_dataset"]

_NAME = re.compile(r"(?P<subject>\d{5})d(?P<recording>\d+)")


def _strip_extension(name: str) -> str:
    lower = name.lower()
    for ext in (".abs.gz", ".abs"):
        if lower.endswith(ext):
            return name[: -len(ext)]
    return name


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
