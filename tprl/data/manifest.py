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
SU``).

``intensity`` is 0 for ``NE`` and 1 to 4 otherwise.  A row that gives none
(no ``intensity`` column, or an empty cell) is **one** scan: neutral at 0,
an expressive one at the ``intensity`` the dataset is listed with (by
default 4; a study lists its manifest at the first of its intensities, so
that such rows are always among its scans), which is logged.  Two expressive
rows of one subject and expression that give no intensity would be the same
scan: that is an error naming both lines (give each its intensity), never
two copies of one name.  Rows that give the same labels explicitly (two
neutral captures of a subject) are all listed, as FRGC's repeated sessions are.

Every error names the CSV file and the line: a quote that opens a field and
is not closed on its line (the field would swallow the rows after it), a
cell of more than :data:`MAX_FIELD` characters, a label or path holding a
control or other non-printable character (a NUL in a subject would make
another subject), a mesh or landmark path that does not exist or is a folder.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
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

logger = logging.getLogger("tprl.data")

MANIFEST_COLUMNS = ("mesh", "landmarks", "subject", "expression")
#: The columns tprl reads (the others are kept in ``meta``): their cells must be printable text.
_READ_COLUMNS = (*MANIFEST_COLUMNS, "intensity")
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
    lines = text.splitlines()
    reader = csv.reader(lines)
    records = []
    start = 1  # the line the record being read starts on
    try:
        for record in reader:
            if reader.line_num > start:  # only an open quote makes a record run over several lines
                raise _unclosed_quote(path, lines, start, reader.line_num, records)
            long = next((len(cell) for cell in record if len(cell) > MAX_FIELD), None)
            if long is not None:
                raise MeshFormatError(path, f"a field of {long} characters (at most {MAX_FIELD}: a path or a "
                                            f"label)", line=reader.line_num)
            records.append((reader.line_num, [cell.strip() for cell in record]))
            start = reader.line_num + 1
    except csv.Error as exc:
        if reader.line_num > start:
            raise _unclosed_quote(path, lines, start, reader.line_num, records) from None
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


def _unclosed_quote(path: Path, lines: list, start: int, end: int, records: list) -> MeshFormatError:
    """A field whose opening quote (on line ``start``) is not closed on its line: it ran on to line ``end``."""
    cells = next(csv.reader([lines[start - 1]]), [""])  # read alone, the open field ends with its line
    header = records[0][1] if records else []
    column = (f"the {header[len(cells) - 1]!r} field" if start > 1 and len(cells) <= len(header)
              else f"field {len(cells)}")
    runs = "to the end of the file, swallowing every row after it" if end >= len(lines) else \
        f"on to line {end}, swallowing the rows up to it"
    return MeshFormatError(path, f"the quote that opens {column} is not closed on its line (the field runs {runs}): "
                                 "close the quote, or remove it", line=start)


def manifest_dataset(path, *, intensity: int = 4, skip_bad: bool = False, check: bool = False) -> FolderDataset:
    """The scans a manifest CSV lists, loaded lazily.

    Parameters
    ----------
    path : path-like
        The CSV file.
    intensity : int
        The intensity (1 to 4) of an expressive row that gives none (see the
        module docstring).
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
    if isinstance(intensity, bool) or not isinstance(intensity, int) or not 1 <= intensity <= 4:
        raise ValueError(f"intensity must be an integer from 1 to 4, got {intensity!r}")
    base = path.parent
    listed = {}      # the name of every expressive scan listed -> its line, and whether it gave its intensity
    unlabelled = []  # the lines of the expressive rows that give no intensity

    def resolve(value: str) -> Path:
        p = Path(value).expanduser()
        return p if p.is_absolute() else base / p

    def describe(item) -> ScanInfo:
        number, row = item
        where = f"{path}, line {number}"
        for column in _READ_COLUMNS:
            odd = next((c for c in row.get(column, "") if not c.isprintable()), None)
            if odd is not None:
                raise MeshFormatError(path, f"the {column} cell {show(row[column])} holds the non-printable "
                                            f"character U+{ord(odd):04X}: remove it", line=number)
        if not row["mesh"]:
            raise MeshFormatError(path, "the mesh column is empty", line=number)
        for column in ("mesh", "landmarks"):
            if row[column] and not resolve(row[column]).is_file():
                found = resolve(row[column])
                why = f"is a folder, not a file: name the {column} file itself" if found.is_dir() else \
                    "does not exist" + ("" if Path(row[column]).expanduser().is_absolute() else
                                        f" (a relative path is read from the manifest's folder, {base})")
                raise MeshFormatError(path, f"{column} file {found} {why}", line=number)
        if not row["subject"]:
            raise MeshFormatError(path, "the subject column is empty", line=number)
        expression = row["expression"].upper()
        if expression not in EXPRESSIONS:
            raise MeshFormatError(path, f"expression {show(row['expression'].encode())} is not one of "
                                        f"{', '.join(EXPRESSIONS)}", line=number)
        given = row.get("intensity", "")
        try:
            info = ScanInfo(row["subject"], expression, int(given) if given else 0 if expression == "NE" else intensity,
                            str(resolve(row["mesh"])))
        except ValueError:
            raise MeshFormatError(path, f"bad intensity {show(given.encode())}: an integer from 0 to 4 (0 for NE "
                                        "only)", line=number) from None
        if expression != "NE":
            first, first_given = listed.get(info.key, (None, True))
            if first is not None and not (given and first_given):
                raise MeshFormatError(path, f"a second {expression} scan of subject {show(row['subject'])} (the first "
                                            f"is on line {first}) and no intensity to tell them apart: both would be "
                                            f"{show(info.key)}; give each expressive scan its intensity, 1 to 4, in "
                                            "an intensity column", line=number)
            listed.setdefault(info.key, (number, bool(given)))
            if not given:
                unlabelled.append(number)
        meta = {k: v for k, v in row.items() if k not in _READ_COLUMNS}
        meta["landmarks"] = str(resolve(row["landmarks"])) if row["landmarks"] else _DETECT
        meta["manifest_line"] = where
        return dataclasses.replace(info, meta=meta)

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

    data = list_folder(path, _rows(path), describe, load, name=f"manifest {path.name}",
                       skip_bad=skip_bad, check=check, files=files)
    if unlabelled:
        logger.info("%s: %d expressive rows give no intensity; each is one scan at intensity %d", path,
                    len(unlabelled), intensity)
    return data
