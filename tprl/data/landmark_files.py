"""The landmark file of one scan, whatever its database: found beside the scan, read by its format.

A scan on its own (``tprl describe``, :func:`tprl.describe_file`) gets its
reference points as the reader of its database gets them:

=============  ==================================================================
``.bnd``       BU-3DFE's 83 points: the eye corners by side and the nose tip by
               :func:`tprl.data.bu3dfe.bnd_landmarks` (BU-3DFE's rules)
``.lm3``       Bosphorus' named points, the eye corners' sides checked by
               position (:func:`tprl.data.bosphorus.lm3_landmarks`)
any other      tprl's text format (:func:`tprl.io.read_landmarks`)
=============  ==================================================================

and, with no landmark file named, from the database's own file beside it
(:func:`landmark_file_beside`): ``F0001_NE00WH_F3D.bnd`` beside the VRML mesh
``F0001_NE00WH_F3D.wrl``, ``bs000_N_N_0.lm3`` beside the range image
``bs000_N_N_0.bnt``, whatever the file's name.  FRGC ships no landmark file:
its reader detects the reference points (:func:`tprl.data.frgc.read_frgc_scan`),
which a scan on its own is asked for explicitly (``landmarks="auto"``).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from ..errors import MissingLandmarkError
from ..io import read_landmarks
from .bosphorus import lm3_landmarks
from .bu3dfe import bnd_landmarks

__all__ = ["LandmarkFile", "landmark_file_beside", "read_scan_landmarks"]

#: Scan extension -> (the extension of the database's landmark file beside it, what that file is).
_BESIDE = {
    ".wrl": (".bnd", "the BU-3DFE .bnd beside the scan"),
    ".vrml": (".bnd", "the BU-3DFE .bnd beside the scan"),
    ".bnt": (".lm3", "the Bosphorus .lm3 beside the scan"),
}


class LandmarkFile(NamedTuple):
    """A landmark file found for a scan, and what it is (for messages)."""

    path: Path
    what: str


def landmark_file_beside(scan, *, required: bool = False) -> LandmarkFile | None:
    """The database's landmark file beside ``scan``, if there is one.

    Parameters
    ----------
    scan : str or path-like
        A scan file.
    required : bool
        Raise instead of returning None.

    Returns
    -------
    LandmarkFile or None
        The ``.bnd`` of the same name beside a ``.wrl`` or ``.vrml`` mesh
        (BU-3DFE), the ``.lm3`` beside a ``.bnt`` range image (Bosphorus);
        None when the scan's format has none (FRGC's ``.abs``, the mesh
        formats) or the file is not there.

    Raises
    ------
    MissingLandmarkError
        With ``required``, instead of returning None: the message names the
        scan, the file looked for, and what to give instead.
    """
    scan = Path(scan)
    extension, what = _BESIDE.get(scan.suffix.lower(), (None, None))
    beside = scan.with_suffix(extension) if extension else None
    if beside is not None and beside.is_file():
        return LandmarkFile(beside, what)
    if not required:
        return None
    instead = "give a landmark file, or 'auto' to detect the reference points from the geometry"
    if scan.name.lower().endswith((".abs", ".abs.gz")):
        raise MissingLandmarkError(f"{scan}: FRGC scans come without a landmark file; {instead} (as the study's FRGC "
                                   "reader does)")
    where = (f"there is no {beside.name} beside it" if beside is not None else
             "its format has no landmark file beside it (a BU-3DFE .bnd beside a .wrl, a Bosphorus .lm3 beside a .bnt)")
    raise MissingLandmarkError(f"{scan}: no landmarks given, and {where}; {instead}")


def read_scan_landmarks(path, mesh, *, names=None, tolerance: float | None = None) -> dict:
    """The landmarks of ``mesh`` from the landmark file ``path``, read by the file's format.

    Parameters
    ----------
    path : str or path-like
        A BU-3DFE ``.bnd``, a Bosphorus ``.lm3``, or a tprl text file
        (:func:`tprl.io.read_landmarks`).
    mesh : FaceMesh
        The scan the file belongs to; every landmark is checked against its surface.
    names : sequence of str, optional
        The text format's ``names`` (:func:`tprl.io.read_landmarks`); the
        database formats name their points themselves.
    tolerance : float, optional
        The largest distance of a landmark from the surface, in mesh units; by
        default :func:`tprl.mesh.landmark_tolerance`.

    Returns
    -------
    landmarks : dict of str to (3,) float64
        With ``.bnd`` and ``.lm3``, the reference points as the database's reader finds them.

    Raises
    ------
    MeshFormatError, LandmarkError
        A file that cannot be read, lacks a reference point (``.bnd``,
        ``.lm3``) or a landmark off the surface; the message names the file.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".bnd":
        return bnd_landmarks(path, mesh, tolerance=tolerance)[0]
    if suffix == ".lm3":
        return lm3_landmarks(path, mesh, tolerance=tolerance)
    return read_landmarks(path, mesh=mesh, names=names, tolerance=tolerance)
