"""A manifest: any collection of scans, listed in a CSV file.

Columns (a header row is required; extra columns are kept in ``meta``)::

    mesh,landmarks,subject,expression[,intensity]

``mesh`` and ``landmarks`` are file paths, relative to the CSV's folder
unless absolute; the landmark file holds three rows ``x y z`` (optionally
named) in the order right eye outer corner, left eye outer corner, nose tip,
or vertex indices, on the mesh's surface (the rule of every landmark reader,
:func:`tprl.mesh.landmark_tolerance`) and apart
(:func:`tprl.descriptor.check_reference_points_apart`); errors name the
landmark file.  An empty ``landmarks`` cell means "find them": the three
points are detected from the geometry when the scan is loaded
(:func:`tprl.landmarks.with_detected_landmarks`) and marked as detected in
the scan's ``meta["landmarks"]`` (the detection's record, as JSON); a scan
where no face is found reliably is an error naming the file (skipped with
its reason under ``skip_bad``).  ``expression`` is a BU-3DFE code (``NE AN DI FE HA SA
SU``); ``intensity`` defaults to 0 for ``NE`` and 4 otherwise.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

from ..descriptor import check_reference_points_apart
from ..errors import MeshFormatError
from ..files import show
from ..io import read_landmarks, read_mesh
from ..mesh import REFERENCE_LANDMARKS, mean_edge_length
from ..landmarks import DETECTOR_REVISION
from ._folders import FolderDataset, list_folder
from .scan import EXPRESSIONS, FaceScan, ScanInfo

__all__ = ["MANIFEST_COLUMNS", "manifest_dataset"]

MANIFEST_COLUMNS = ("mesh", "landmarks", "subject", "expression")
#: ``meta["landmarks"]`` of a row whose landmarks are to be detected (an empty cell).
_DETECT = "detect"


#: Longest cell of a manifest (characters): a path or a label, never a file's content.
MAX_FIELD = 4096


def _rows(path: Path):
    """The manifest's rows as ``(line, {column: cell})``, or a MeshFormatError naming the file and line."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MeshFormatError(path, f"not a UTF-8 text file ({exc})") from exc
    reader = csv.reader(text.splitlines())
    records = []
    try:
        for record in reader:
            long = next((len(cell) for cell in record if len(cell) > MAX_FIELD), None)
            if long is not None:
                raise MeshFormatError(path, f"a field of {long} characters (at most {MAX_FIELD}: a path or a "
                                            f"label)", line=reader.line_num)
            records.append((reader.line_num, [cell.strip() for cell in record]))
    except csv.Error as exc:
        if "field larger than field limit" in str(exc):
            raise MeshFormatError(path, f"a field of more than {csv.field_size_limit()} characters (at most "
                                        f"{MAX_FIELD}: a path or a label)", line=reader.line_num) from None
        raise MeshFormatError(path, f"not a readable CSV ({exc})", line=reader.line_num) from None
    header = records[0][1] if records else []
    missing = [c for c in MANIFEST_COLUMNS if c not in header]
    if missing:
        raise MeshFormatError(path, f"the header must name the columns {', '.join(MANIFEST_COLUMNS)}; "
                                    f"missing {', '.join(missing)} (header: {header[:8]})", line=1)
    rows = []
    for number, cells in records[1:]:
        if len(cells) > len(header):
            raise MeshFormatError(path, f"{len(cells)} fields, where the header names {len(header)} columns",
                                  line=number)
        row = dict(zip(header, cells + [""] * (len(header) - len(cells))))
        if any(row.values()):
            rows.append((number, row))
    if not rows:
        raise MeshFormatError(path, "the manifest lists no scan")
    return rows


def manifest_dataset(path, *, skip_bad: bool = False, check: bool = False) -> FolderDataset:
    """The scans a manifest CSV lists, loaded lazily.

    Parameters
    ----------
    path : path-like
        The CSV file.
    skip_bad : bool
        Report and skip rows whose files are missing or whose labels are bad
        (see ``.skipped``) instead of raising on the first one.
    check : bool
        Also read every mesh and landmark file now.

    Returns
    -------
    FolderDataset
        With ``.skipped`` listing ``(path, reason)`` for each bad row.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "no such manifest file", str(path))
    base = path.parent

    def resolve(value: str) -> Path:
        p = Path(value).expanduser()
        return p if p.is_absolute() else base / p

    def describe(item) -> ScanInfo:
        number, row = item
        where = f"{path}, line {number}"
        if not row["mesh"]:
            raise MeshFormatError(path, "the mesh column is empty", line=number)
        for column in ("mesh", "landmarks"):
            if row[column] and not resolve(row[column]).is_file():
                raise MeshFormatError(path, f"{column} file {resolve(row[column])} does not exist", line=number)
        if not row["subject"]:
            raise MeshFormatError(path, "the subject column is empty", line=number)
        expression = row["expression"].upper()
        if expression not in EXPRESSIONS:
            raise MeshFormatError(path, f"expression {show(row['expression'].encode())} is not one of "
                                        f"{', '.join(EXPRESSIONS)}", line=number)
        intensity = row.get("intensity") or ("0" if expression == "NE" else "4")
        try:
            intensity = int(intensity)
            meta = {k: v for k, v in row.items() if k not in (*MANIFEST_COLUMNS, "intensity")}
            meta["landmarks"] = str(resolve(row["landmarks"])) if row["landmarks"] else _DETECT
            meta["manifest_line"] = where
            return ScanInfo(row["subject"], expression, intensity, str(resolve(row["mesh"])), meta)
        except ValueError:
            raise MeshFormatError(path, f"bad intensity {show(str(row.get('intensity')).encode())}: an integer from "
                                        "0 to 4 (0 for NE only)", line=number) from None

    def load(info: ScanInfo) -> FaceScan:
        mesh = read_mesh(info.source)
        if info.meta["landmarks"] != _DETECT:
            marks = read_landmarks(info.meta["landmarks"], mesh=mesh, names=REFERENCE_LANDMARKS)
            # as given, before the pre-processing moves them onto vertices
            check_reference_points_apart({n: marks[n] for n in REFERENCE_LANDMARKS}, mean_edge_length(mesh.V, mesh.F),
                                         source=info.meta["landmarks"])
            return FaceScan(info, mesh.with_landmarks(marks))
        from ..landmarks import with_detected_landmarks

        mesh, found = with_detected_landmarks(mesh)
        return FaceScan(dataclasses.replace(info, meta={**info.meta, "landmarks": json.dumps(found.record())}), mesh)

    load.revision = f"detector{DETECTOR_REVISION}"

    def files(info: ScanInfo) -> tuple:
        if info.meta["landmarks"] == _DETECT:
            return (Path(info.source),)
        return Path(info.source), Path(info.meta["landmarks"])

    return list_folder(path, _rows(path), describe, load, name=f"manifest {path.name}",
                       skip_bad=skip_bad, check=check, files=files)
