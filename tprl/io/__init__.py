"""Reading and writing meshes and landmark files: the first stage of the pipeline.

One module per file format, behind two functions that dispatch on the file
extension (case-insensitive):

========================  ==========================================================
``.obj``                  Wavefront OBJ (:mod:`tprl.io.obj`)
``.ply``                  Stanford PLY, ascii or binary (:mod:`tprl.io.ply`)
``.off``                  Object File Format (:mod:`tprl.io.off`)
``.stl``                  STL, ascii or binary (:mod:`tprl.io.stl`)
``.wrl``, ``.vrml``       VRML 2.0 IndexedFaceSet, as BU-3DFE (:mod:`tprl.io.vrml`)
``.bnt``                  Bosphorus range image, read only (:mod:`tprl.io.bnt`)
``.abs``, ``.abs.gz``     FRGC range image, read only (:mod:`tprl.io.abs`)
========================  ==========================================================

The range images are triangulated over their valid points (:mod:`tprl.io.rangegrid`).
Landmark files are read by :func:`read_landmarks` (tprl's text format); a
database's own (BU-3DFE ``.bnd``, Bosphorus ``.lm3``), whose reference points
follow the database's rules, by :func:`tprl.data.landmark_files.read_scan_landmarks`.

Every reader returns a :class:`~tprl.mesh.FaceMesh` named after the file and
raises :class:`~tprl.errors.MeshFormatError` (naming the file and, for text
formats, the line) for anything it cannot read; a missing file is a
``FileNotFoundError``.  Every writer validates the mesh and writes atomically
(:mod:`tprl.files`, re-exported here): a failed write leaves no partial file.
No mesh library is used for reading: pymeshlab, trimesh and meshio drop or
misread vertices of valid files, and plyfile lets bad files through.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import MeshFormatError
from ..files import atomic_write, staged_folder, write_bytes_atomic, write_text_atomic
from ..mesh import FaceMesh
from .abs import read_abs
from .bnt import read_bnt
from .checks import writable_mesh
from .landmarks import read_landmarks, write_landmarks
from .obj import read_obj, write_obj
from .off import read_off, write_off
from .ply import read_ply, write_ply
from .stl import read_stl, write_stl
from .vrml import read_vrml, write_vrml

__all__ = ["MESH_EXTENSIONS", "RANGE_IMAGE_EXTENSIONS", "read_mesh", "write_mesh", "read_landmarks", "write_landmarks",
           "atomic_write", "write_bytes_atomic", "write_text_atomic", "staged_folder"]

_FORMATS = {  # extension: (reader, writer)
    ".obj": (read_obj, write_obj),
    ".ply": (read_ply, write_ply),
    ".off": (read_off, write_off),
    ".stl": (read_stl, write_stl),
    ".wrl": (read_vrml, write_vrml),
    ".vrml": (read_vrml, write_vrml),
}

_RANGE_IMAGES = {  # extension: reader (the range images are read, not written)
    ".bnt": read_bnt,
    ".abs": read_abs,
    ".abs.gz": read_abs,
}

#: File extensions :func:`read_mesh` and :func:`write_mesh` understand (lower case).
MESH_EXTENSIONS = tuple(_FORMATS)
#: File extensions of the range images :func:`read_mesh` also reads (lower case; not written).
RANGE_IMAGE_EXTENSIONS = tuple(_RANGE_IMAGES)


def _extension(path) -> str:
    """The file's extension in lower case, ``.abs.gz`` whole."""
    if not isinstance(path, (str, Path)) and not hasattr(path, "__fspath__"):
        raise TypeError(f"path must be a str or path-like, got {type(path).__name__}")
    path = Path(path)
    if path.name.lower().endswith(".abs.gz"):
        return ".abs.gz"
    return path.suffix.lower()


def _unknown(path, extension: str) -> MeshFormatError:
    what = f"extension {extension!r}" if extension else "no extension"
    return MeshFormatError(path, f"unknown mesh format ({what}); supported extensions: {', '.join(MESH_EXTENSIONS)}, "
                                 f"and the range images {', '.join(RANGE_IMAGE_EXTENSIONS)} (read only)")


def read_mesh(path) -> FaceMesh:
    """Read a triangle mesh, choosing the reader by the file extension.

    Parameters
    ----------
    path : str or path-like
        A ``.obj``, ``.ply``, ``.off``, ``.stl``, ``.wrl`` or ``.vrml`` file, or
        a range image: Bosphorus ``.bnt``, FRGC ``.abs`` or ``.abs.gz``
        (extension case-insensitive).  Polygons are split into triangle fans.

    Returns
    -------
    mesh : FaceMesh
        ``V`` (n, 3) float64 in the file's vertex order (STL: distinct corners, sorted;
        a range image: the valid points a triangle uses, in grid order), ``F`` (m, 3)
        int64, no landmarks, ``name=str(path)``.

    Raises
    ------
    MeshFormatError
        On a folder, an unknown extension, or a file that is empty, unreadable,
        truncated or malformed (the message says where and what).
    FileNotFoundError
        If ``path`` does not exist.

    Examples
    --------
    >>> import tempfile, pathlib, numpy as np
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "triangle.obj"
    >>> write_mesh(path, np.eye(3), [[0, 1, 2]])
    >>> mesh = read_mesh(path)
    >>> mesh.V.shape, mesh.F.tolist()
    ((3, 3), [[0, 1, 2]])
    """
    extension = _extension(path)
    if Path(path).is_dir():  # whatever its name: say so, not "unknown format" or "does not exist"
        raise MeshFormatError(path, f"is a folder, not a file: give a mesh file ({', '.join(MESH_EXTENSIONS)}, or a "
                                    f"range image {', '.join(RANGE_IMAGE_EXTENSIONS)})")
    if extension in _FORMATS:
        return _FORMATS[extension][0](path)
    if extension in _RANGE_IMAGES:
        return _RANGE_IMAGES[extension](path)
    raise _unknown(path, extension)


def write_mesh(path, mesh, F=None) -> None:
    """Write a triangle mesh atomically, choosing the format by the file extension.

    Call as ``write_mesh(path, mesh)`` with a FaceMesh, or ``write_mesh(path, V, F)``.

    Parameters
    ----------
    path : str or path-like
        Target file; ``.obj``, ``.ply`` (binary little endian), ``.off``,
        ``.stl`` (binary, float32), ``.wrl`` or ``.vrml``.  Its folder must exist.
    mesh : FaceMesh or (n, 3) array_like of float
        The mesh, or its vertices ``V`` when ``F`` is given.  Landmarks are not
        stored in mesh files; write them with :func:`write_landmarks`.
    F : (m, 3) array_like of int, optional
        Triangles, when ``mesh`` is ``V``.

    Raises
    ------
    MeshFormatError
        On an unknown extension or a range image's (``ValueError`` / ``TypeError`` on an invalid mesh).
    """
    extension = _extension(path)
    if extension in _RANGE_IMAGES:
        raise MeshFormatError(path, f"tprl reads {extension} range images but does not write them; write one of "
                                    f"{', '.join(MESH_EXTENSIONS)}")
    if extension not in _FORMATS:
        raise _unknown(path, extension)
    _FORMATS[extension][1](path, writable_mesh(path, mesh, F))
