"""Bosphorus: range images (``.bnt``) and their named landmarks (``.lm3``).

The ``.bnt`` file
-----------------
A binary range image, read by :func:`tprl.io.bnt.read_bnt` (also through
:func:`tprl.io.read_mesh`), which describes the format.

The ``.lm3`` file
-----------------
Text: a header line, then ``N landmarks:``, then ``N`` pairs of lines, a name
(``Outer left eye corner``, ``Nose tip``, ...) and ``x y z``.  Blank lines
and CRLF line ends are fine; a scan where some landmarks were occluded lists
fewer of them.  A name must be UTF-8 text (Bosphorus' are ASCII): one that is
not is an error naming its line, not a landmark of another name.  :func:`read_lm3` maps the names to tprl's:

=========================  ==================
``Outer right eye corner``  ``right_eye_outer``
``Outer left eye corner``   ``left_eye_outer``
``Inner right eye corner``  ``right_eye_inner``
``Inner left eye corner``   ``left_eye_inner``
``Nose tip``                ``nose_tip``
=========================  ==================

and every other name to lower case with ``_`` for spaces
(``Left mouth corner`` -> ``left_mouth_corner``).  :func:`read_lm3` keeps
the file's sides; :func:`read_bosphorus_scan` then checks them by position,
with the BU-3DFE rule of :mod:`tprl.data.faceframe` (``lateral`` between the
outer eye corners, ``up`` from the nose tip to the eye corners' mean,
``forward`` = ``+z``, the sensor, which the listed frontal scans face), and
swaps the two ``right_/left_eye_*`` pairs (logging it) if the file's names
disagree.  It also refuses (naming the ``.lm3`` file) a file without the
three reference points, with a landmark off the mesh's surface
(:func:`tprl.mesh.check_landmarks_on_surface`, the rule of every landmark reader)
or with reference points that coincide
(:func:`tprl.descriptor.check_reference_points_apart`, as every reader says it).

File names and expressions
--------------------------
``bs000_N_N_0.bnt`` is subject ``bs000``, neutral, take 0;
``bs001_E_HAPPY_0.bnt`` an emotion.  The six emotions map to BU-3DFE's codes
(``ANGER`` AN, ``DISGUST`` DI, ``FEAR`` FE, ``HAPPY`` HA, ``SADNESS`` SA,
``SURPRISE`` SU); Bosphorus has no intensity levels and its emotions are
posed at full strength, so they get intensity 4 (neutral 0).  The other
scans (action units ``LFAU``/``UFAU``/``CAU``, poses ``YR``/``PR``/``CR``,
occlusions ``O``, ignored ``IGN``) have no BU-3DFE expression code: the
dataset does not list them and reports them in ``dataset.excluded``.
Several neutral takes of one subject are all listed (``meta["take"]``).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from ..descriptor import check_reference_points_apart
from ..errors import MeshFormatError, MissingLandmarkError
from ..files import read_bytes, show
from ..io.bnt import read_bnt
from ..mesh import REFERENCE_LANDMARKS, check_landmarks_on_surface, mean_edge_length
from ._folders import Excluded, FolderDataset, database_files, list_folder
from .faceframe import face_frame, is_subject_right
from .scan import EXPRESSIONS, FaceScan, ScanInfo

__all__ = [
    "BOSPHORUS_LANDMARKS",
    "BOSPHORUS_EMOTIONS",
    "read_bnt",
    "read_lm3",
    "parse_bosphorus_name",
    "read_bosphorus_scan",
    "lm3_landmarks",
    "bosphorus_dataset",
]

logger = logging.getLogger("tprl.data")

#: Bosphorus landmark names that have a tprl name.
BOSPHORUS_LANDMARKS = {
    "Outer right eye corner": "right_eye_outer",
    "Outer left eye corner": "left_eye_outer",
    "Inner right eye corner": "right_eye_inner",
    "Inner left eye corner": "left_eye_inner",
    "Nose tip": "nose_tip",
}

#: Bosphorus emotion names and their BU-3DFE codes.
BOSPHORUS_EMOTIONS = {
    "ANGER": "AN", "DISGUST": "DI", "FEAR": "FE", "HAPPY": "HA", "SADNESS": "SA", "SURPRISE": "SU",
}

_NAME = re.compile(r"(?P<subject>bs\d{3})_(?P<group>[A-Za-z]+)_(?P<code>[A-Za-z0-9_]+?)_(?P<take>\d+)")
_COUNT_LINE = re.compile(r"(\d+)\s+landmarks?\s*:?", re.IGNORECASE)
_GROUPS = {
    "LFAU": "a lower-face action unit", "UFAU": "an upper-face action unit",
    "CAU": "a combined action unit", "YR": "a yaw rotation", "PR": "a pitch rotation",
    "CR": "a cross rotation", "O": "an occlusion", "IGN": "an ignored scan",
}


def read_lm3(path) -> dict[str, np.ndarray]:
    """Read a Bosphorus ``.lm3`` landmark file.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    landmarks : dict of str to (3,) float64
        In file order, named as in the module docstring (the file's sides).

    Raises
    ------
    MeshFormatError
        On a missing ``N landmarks:`` line, a name that is not UTF-8 text, a
        coordinate line that is not three numbers, a number of pairs other than
        ``N``, or a name given twice.
    FileNotFoundError
        If ``path`` does not exist.
    """
    text = read_bytes(path).decode("latin-1")
    lines = [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
    start = next((k for k, (_, line) in enumerate(lines[:5]) if _COUNT_LINE.fullmatch(line)), None)
    if start is None:
        raise MeshFormatError(path, "no 'N landmarks:' line near the top; not a Bosphorus .lm3 file")
    expected = int(_COUNT_LINE.fullmatch(lines[start][1]).group(1))
    body = lines[start + 1:]
    if len(body) % 2:
        raise MeshFormatError(
            path, "the landmarks must come as pairs of lines, a name then 'x y z'; the last name "
                  "has no coordinates", line=body[-1][0],
        )
    marks: dict[str, np.ndarray] = {}
    for (label_line, label), (lineno, coords) in zip(body[0::2], body[1::2]):
        try:  # the lines were split as latin-1 (any byte); a name is UTF-8 text (Bosphorus': ASCII)
            label = label.encode("latin-1").decode("utf-8")
        except UnicodeDecodeError:
            raise MeshFormatError(path, f"the landmark name {show(label.encode('latin-1'))} is not UTF-8 text; "
                                        "correct it (Bosphorus names a landmark in ASCII, e.g. 'Nose tip')",
                                  line=label_line) from None
        tokens = coords.split()
        try:
            point = np.array([float(t) for t in tokens], dtype=np.float64)
        except ValueError:
            point = None
        if point is None or point.shape != (3,) or not np.isfinite(point).all():
            raise MeshFormatError(path, f"landmark {show(label.encode())}: expected 'x y z' (three finite numbers), "
                                        f"got {show(coords.encode())}", line=lineno)
        key = BOSPHORUS_LANDMARKS.get(label, re.sub(r"\W+", "_", label).strip("_").lower())
        if key in marks:
            raise MeshFormatError(path, f"landmark {show(label.encode())} appears twice", line=lineno - 1)
        marks[key] = point
    if len(marks) != expected:
        raise MeshFormatError(path, f"the file announces {expected} landmarks but holds {len(marks)}")
    return marks


def parse_bosphorus_name(name) -> dict:
    """Parse a Bosphorus file name such as ``bs001_E_HAPPY_0.bnt``.

    Parameters
    ----------
    name : str or path-like
        A file name or path; the extension is dropped.

    Returns
    -------
    labels : dict
        ``subject`` (``"bs001"``), ``group`` (``"E"``), ``code``
        (``"HAPPY"``), ``take`` (int), and ``expression`` / ``intensity``:
        the BU-3DFE code and 4 for an emotion, ``"NE"`` and 0 for ``N_N``,
        None and None for the other scans.

    Raises
    ------
    MeshFormatError
        If the name is not ``bs<3 digits>_<group>_<code>_<take>``.

    Examples
    --------
    >>> labels = parse_bosphorus_name("bs001_E_HAPPY_0.bnt")
    >>> labels["subject"], labels["expression"], labels["intensity"]
    ('bs001', 'HA', 4)
    """
    stem = Path(name).stem
    match = _NAME.fullmatch(stem)
    if match is None:
        raise MeshFormatError(
            name, f"not a Bosphorus file name: {stem!r} is not bs<3 digits>_<group>_<code>_<take>, "
                  "e.g. bs000_N_N_0 or bs001_E_HAPPY_0"
        )
    labels = match.groupdict()
    labels["subject"] = labels["subject"].lower()
    labels["group"], labels["code"] = labels["group"].upper(), labels["code"].upper()
    labels["take"] = int(labels["take"])
    labels["expression"] = labels["intensity"] = None
    if labels["group"] == "N" and labels["code"] == "N":
        labels["expression"], labels["intensity"] = "NE", 0
    elif labels["group"] == "E" and labels["code"] in BOSPHORUS_EMOTIONS:
        labels["expression"], labels["intensity"] = BOSPHORUS_EMOTIONS[labels["code"]], 4
    return labels


def _info(path: Path) -> ScanInfo:
    labels = parse_bosphorus_name(path)
    if labels["expression"] is None:
        what = _GROUPS.get(labels["group"], f"a {labels['group']}_{labels['code']} scan")
        raise Excluded(f"{what}, not one of BU-3DFE's expressions ({', '.join(EXPRESSIONS)})")
    meta = {"database": "Bosphorus", "code": f"{labels['group']}_{labels['code']}", "take": str(labels["take"])}
    return ScanInfo(labels["subject"], labels["expression"], labels["intensity"], str(path), meta)


def read_bosphorus_scan(path, *, lm3=None, max_edge_ratio: float | None = 5.0) -> FaceScan:
    """Read one Bosphorus scan: the ``.bnt`` mesh, its ``.lm3`` landmarks and the labels of its name.

    Parameters
    ----------
    path : str or path-like
        The ``.bnt`` file, named like ``bs001_E_HAPPY_0.bnt`` (a neutral or
        emotion scan).
    lm3 : str or path-like, optional
        The landmark file; by default ``path`` with the extension ``.lm3``.
    max_edge_ratio : float or None
        See :func:`read_bnt`.

    Returns
    -------
    scan : FaceScan
        The mesh with the landmarks of the ``.lm3`` file (eye-corner sides
        checked by position, see the module docstring); ``annotation`` None.

    Raises
    ------
    MeshFormatError
        On a bad name (including an action-unit, pose or occlusion scan,
        which has no BU-3DFE expression code), ``.bnt`` or ``.lm3``.
    LandmarkError
        If the ``.lm3`` file lacks a reference point (a MissingLandmarkError)
        or a landmark lies off the surface; the message names the ``.lm3`` file.
    FileNotFoundError
        If a file does not exist.
    """
    path = Path(path)
    try:
        info = _info(path)
    except Excluded as why:
        raise MeshFormatError(path, f"cannot be a FaceScan: it is {why}") from None
    lm3 = Path(lm3) if lm3 is not None else path.with_suffix(".lm3")
    mesh = read_bnt(path, max_edge_ratio=max_edge_ratio)
    return FaceScan(info, mesh.with_landmarks(lm3_landmarks(lm3, mesh)))


def lm3_landmarks(lm3, mesh, *, tolerance: float | None = None) -> dict[str, np.ndarray]:
    """The named landmarks of a mesh from its Bosphorus ``.lm3`` file, as :func:`read_bosphorus_scan` reads them.

    Parameters
    ----------
    lm3 : str or path-like
        The landmark file of ``mesh``.
    mesh : FaceMesh
        The face, named after its file (for messages); any file name.
    tolerance : float, optional
        The largest distance of a landmark from the surface, in mesh units; by
        default :func:`tprl.mesh.landmark_tolerance`.

    Returns
    -------
    landmarks : dict of str to (3,) float64
        Every landmark of the file (:func:`read_lm3`), the eye corners' sides
        checked by position (see the module docstring).

    Raises
    ------
    MeshFormatError
        On a bad ``.lm3`` file.
    LandmarkError
        If the file lacks a reference point (a MissingLandmarkError), a
        landmark lies off the surface, or two reference points coincide
        (:func:`tprl.descriptor.check_reference_points_apart`); the message
        names the ``.lm3`` file.
    """
    marks = read_lm3(lm3)
    missing = [n for n in REFERENCE_LANDMARKS if n not in marks]
    if missing:
        has = ", ".join(show(k) for k in list(marks)[:6]) + (f" and {len(marks) - 6} more" if len(marks) > 6 else "")
        raise MissingLandmarkError(f"{lm3}: no landmark {missing[0]!r} among its {len(marks)} ({has}; occluded?); a "
                                   f"scan needs {', '.join(REFERENCE_LANDMARKS)}")
    check_landmarks_on_surface(mesh.V, mesh.F, list(marks.values()), list(marks), source=str(lm3),
                               mesh_name=mesh.name, tolerance=tolerance)
    check_reference_points_apart({n: marks[n] for n in REFERENCE_LANDMARKS}, mean_edge_length(mesh.V, mesh.F),
                                 source=str(lm3))
    return _checked_sides(marks, str(lm3))


def _checked_sides(marks: dict, name: str) -> dict:
    """Swap the eye corners' sides when their positions contradict the file's names."""
    right, left, nose = (marks[k] for k in REFERENCE_LANDMARKS)
    eyes = [marks[k] for k in ("right_eye_outer", "left_eye_outer", "right_eye_inner", "left_eye_inner") if k in marks]
    frame = face_frame(lateral=left - right, up=np.mean(eyes, axis=0) - nose, forward=[0.0, 0.0, 1.0], name=name)
    if is_subject_right(right, left, frame):
        return marks
    logger.info("%s: the eye corners named right lie on the subject's left; swapping the sides", name)
    swapped = dict(marks)
    for kind in ("outer", "inner"):
        r, l = f"right_eye_{kind}", f"left_eye_{kind}"
        if r in marks and l in marks:
            swapped[r], swapped[l] = marks[l], marks[r]
    return swapped


def _describe(path: Path) -> ScanInfo:
    info = _info(path)
    lm3 = path.with_suffix(".lm3")
    if not lm3.is_file():
        raise MeshFormatError(path, f"has no landmark file {lm3.name} beside it")
    read_lm3(lm3)
    return info


def _files(info: ScanInfo) -> tuple:
    return Path(info.source), Path(info.source).with_suffix(".lm3")


def _load(info: ScanInfo) -> FaceScan:
    return read_bosphorus_scan(info.source)


def _order(info: ScanInfo):
    return info.subject, EXPRESSIONS.index(info.expression), info.source


def bosphorus_dataset(root, *, skip_bad: bool = False, check: bool = False) -> FolderDataset:
    """List a Bosphorus folder (``ROOT/bs000/bs000_N_N_0.bnt`` ...); scans are read when used.

    Parameters
    ----------
    root : str or path-like
        Searched at any depth for ``.bnt`` files.
    skip_bad : bool
        If True, bad files (an unparsable name, a missing or malformed
        ``.lm3``) are logged, listed in ``dataset.skipped`` and left out; if
        False the first one raises.
    check : bool
        Also read every mesh now, so that bad ``.bnt`` files are found while listing.

    Returns
    -------
    dataset : FolderDataset
        The neutral and emotion scans, by subject and expression;
        ``dataset.excluded`` holds the action-unit, pose and occlusion scans.

    Raises
    ------
    MeshFormatError
        On the first bad file, without ``skip_bad``.
    FileNotFoundError, NotADirectoryError
        If ``root`` is not a folder.
    """
    paths = database_files(root, (".bnt",))
    return list_folder(root, paths, _describe, _load, name=f"Bosphorus {root}",
                       skip_bad=skip_bad, check=check, sort_key=_order, files=_files)
