"""How far the landmark detector lands from the true points of real scans (outer eye corners, nose tip).

The scans are public real face scans that come with annotations (BU-3DFE and
Bosphorus samples, FRGC range images, other OBJ / PLY / OFF / WRL scans),
kept outside the repository in a folder listed by an ``index.csv``::

    mesh,landmarks,format,source,mapping,mm_per_unit
    menpo_james/james.obj,menpo_james/james.lm.txt,mesh,menpo3d,LJSON points 17/26/37,1

with paths relative to the folder.  ``format`` says which of tprl's readers
reads the pair:

- ``mesh``: :func:`tprl.read_mesh` and a tprl landmark file
  (:func:`tprl.io.read_landmarks`, checked against the mesh's surface);
- ``bu3dfe``: :func:`tprl.data.bu3dfe.read_bu3dfe_scan` (``.wrl`` + ``.bnd``:
  rows 4 and 12 as the outer eye corners, sides decided by the face frame,
  and the nose tip estimated from the nose rows);
- ``bosphorus``: :func:`tprl.data.bosphorus.read_bosphorus_scan` (``.bnt`` +
  ``.lm3``: the named eye corners and nose tip);
- ``frgc``: :func:`tprl.data.frgc.read_abs`, with a tprl landmark file when the
  scan has one.

An empty ``landmarks`` cell (a ``bu3dfe`` or ``bosphorus`` row's is its
reader's default file) means no truth: the scan is still run, and its row
says whether the detector refused it.  ``mm_per_unit`` (default 1) converts
the errors of a scan stored in other units (metres: 1000) to millimetres.

Each scan is run as a user would run it, as it comes:
:func:`tprl.landmarks.with_detected_landmarks` (a cleaned copy, then
:func:`~tprl.landmarks.detect`).  A refusal (a
:class:`~tprl.landmarks.LandmarkDetectionError`, or a
:class:`~tprl.errors.PreprocessError` when the cleaning leaves too little) is
a row with its reason; an accepted detection is a row with the distance of
each point from the truth.  The table ends with each point's median over the
accepted scans and the number of silent errors: accepted detections with a
point more than 15 mm from the truth.

Run from the repository root::

    python experiments/landmark_error_real.py --data-dir /work/data/landmarked [--json OUT]

(``--data-dir`` defaults to the environment variable ``TPRL_LANDMARKED_DIR``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import tprl
from tprl.data.bosphorus import read_bosphorus_scan
from tprl.data.bu3dfe import read_bu3dfe_scan
from tprl.data.frgc import read_abs
from tprl.errors import PreprocessError
from tprl.io import read_landmarks
from tprl.landmarks import DETECTOR_REVISION, UNITS, LandmarkDetectionError, with_detected_landmarks
from tprl.mesh import REFERENCE_LANDMARKS

#: The index file every data folder holds.
INDEX = "index.csv"
#: The columns of the index; ``mm_per_unit`` may be left out (1).
COLUMNS = ("mesh", "landmarks", "format", "source", "mapping")
FORMATS = ("mesh", "bu3dfe", "bosphorus", "frgc")
#: An accepted detection farther than this (mm) from the truth, on any point, is a silent error.
SILENT_MM = 15.0
#: Short column names of the three points, in REFERENCE_LANDMARKS order.
SHORT = ("R eye", "L eye", "nose")


@dataclass(frozen=True)
class Entry:
    """One row of the index: a scan, its truth and how to read them."""

    mesh: Path
    landmarks: Path | None
    format: str
    source: str
    mapping: str
    mm_per_unit: float = 1.0

    @property
    def name(self) -> str:
        return self.mesh.name


@dataclass(frozen=True)
class Row:
    """What the detector did on one scan."""

    scan: str
    source: str
    n_vertices: int
    seconds: float
    refused: str | None = None           # the reason, when refused
    errors_mm: tuple | None = None       # (3,) right eye outer, left eye outer, nose tip; None without truth
    confidence: float | None = None

    @property
    def silent(self) -> bool:
        return self.refused is None and self.errors_mm is not None and max(self.errors_mm) > SILENT_MM


def read_index(data_dir) -> list[Entry]:
    """The entries of ``DATA_DIR/index.csv``, paths resolved against ``data_dir``."""
    data_dir = Path(data_dir)
    path = data_dir / INDEX
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no index of scans (columns {', '.join(COLUMNS)}[, mm_per_unit])")
    entries = []
    with open(path, newline="", encoding="utf-8") as file:
        reader = csv.DictReader(row for row in file if row.strip() and not row.lstrip().startswith("#"))
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{path}: the header lacks the column(s) {', '.join(missing)}; "
                             f"expected {', '.join(COLUMNS)}[, mm_per_unit]")
        for line, row in enumerate(reader, 2):
            if row["format"] not in FORMATS:
                raise ValueError(f"{path}, row {line}: format {row['format']!r} is not one of {', '.join(FORMATS)}")
            scale = float(row.get("mm_per_unit") or 1.0)
            if not scale > 0:
                raise ValueError(f"{path}, row {line}: mm_per_unit must be positive, got {scale}")
            landmarks = row["landmarks"].strip()
            entries.append(Entry(data_dir / row["mesh"].strip(), data_dir / landmarks if landmarks else None,
                                 row["format"], row["source"].strip(), row["mapping"].strip(), scale))
    return entries


def load_scan(entry: Entry):
    """The scan as it comes and its true points, read by tprl's own readers.

    Returns
    -------
    mesh : FaceMesh
        Without landmarks (the detector must not see them).
    truth : (3, 3) float64 or None
        The true points in REFERENCE_LANDMARKS order, in the mesh's units.
    """
    if entry.format == "bu3dfe":
        mesh = read_bu3dfe_scan(entry.mesh, bnd=entry.landmarks).mesh
        truth = mesh.landmark_points()
    elif entry.format == "bosphorus":
        mesh = read_bosphorus_scan(entry.mesh, lm3=entry.landmarks).mesh
        truth = mesh.landmark_points()
    else:
        mesh = read_abs(entry.mesh) if entry.format == "frgc" else tprl.read_mesh(entry.mesh)
        truth = None
        if entry.landmarks is not None:
            marks = read_landmarks(entry.landmarks, mesh=mesh, names=REFERENCE_LANDMARKS)
            truth = np.stack([marks[name] for name in REFERENCE_LANDMARKS])
    bare = tprl.FaceMesh(mesh.V, mesh.F, {}, str(entry.mesh))
    return bare, truth


def point_errors(detected, truth, mm_per_unit: float = 1.0) -> tuple:
    """Distance (mm) of each detected point from its true point, both (3, 3) in the mesh's units."""
    detected, truth = np.asarray(detected, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if detected.shape != (3, 3) or truth.shape != (3, 3):
        raise ValueError(f"expected two (3, 3) arrays of points, got {detected.shape} and {truth.shape}")
    return tuple(float(e) for e in np.linalg.norm(detected - truth, axis=1) * mm_per_unit)


def run_entry(entry: Entry) -> Row:
    """Read one scan, run the detector on it as it comes, and compare with the truth."""
    mesh, truth = load_scan(entry)
    start = time.perf_counter()
    try:
        _, found = with_detected_landmarks(mesh)
    except (LandmarkDetectionError, PreprocessError) as why:
        return Row(entry.name, entry.source, mesh.n_vertices, time.perf_counter() - start,
                   refused=f"{type(why).__name__}: {why}")
    seconds = time.perf_counter() - start
    if truth is None:
        errors = None
    elif found.unit != "mm":  # the detector converted the scan to millimetres: the truth too
        errors = point_errors(found.as_array(), truth * UNITS[found.unit])
    else:
        errors = point_errors(found.as_array(), truth, entry.mm_per_unit)
    return Row(entry.name, entry.source, mesh.n_vertices, seconds, errors_mm=errors, confidence=found.confidence)


def summarize(rows) -> dict:
    """Counts, each point's median error (mm) over the accepted scans with truth, and the silent errors."""
    measured = [r for r in rows if r.refused is None and r.errors_mm is not None]
    errors = np.array([r.errors_mm for r in measured]).reshape(-1, 3)
    medians = {name: (float(np.median(errors[:, k])) if len(measured) else None)
               for k, name in enumerate(REFERENCE_LANDMARKS)}
    return {
        "scans": len(rows),
        "refused": sum(r.refused is not None for r in rows),
        "without_truth": sum(r.refused is None and r.errors_mm is None for r in rows),
        "measured": len(measured),
        "median_mm": medians,
        "silent_over_15mm": sum(r.silent for r in rows),
        "silent_threshold_mm": SILENT_MM,
    }


def format_table(rows, summary: dict) -> str:
    """The printed table: one line per scan, then the medians and the silent errors."""
    width = max([len(r.scan) for r in rows] + [4])
    swidth = max([len(r.source) for r in rows] + [6])
    head = f"{'scan':<{width}}  {'source':<{swidth}}  {'vertices':>8}  {'s':>5}  " + \
           "  ".join(f"{s:>6}" for s in SHORT) + "  result"
    lines = [head, "-" * len(head)]
    for r in rows:
        if r.refused is not None:
            cells, result = ["-"] * 3, f"refused ({r.refused})"
        elif r.errors_mm is None:
            cells, result = ["-"] * 3, f"accepted, confidence {r.confidence:.2f}; no truth to compare"
        else:
            cells = [f"{e:.2f}" for e in r.errors_mm]
            result = f"confidence {r.confidence:.2f}" + (f"; SILENT ERROR > {SILENT_MM:g} mm" if r.silent else "")
        lines.append(f"{r.scan:<{width}}  {r.source:<{swidth}}  {r.n_vertices:>8}  {r.seconds:5.1f}  "
                     + "  ".join(f"{c:>6}" for c in cells) + f"  {result}")
    lines.append("-" * len(head))
    med = summary["median_mm"]
    cells = [("-" if med[n] is None else f"{med[n]:.2f}") for n in REFERENCE_LANDMARKS]
    lines.append(f"{'median (mm)':<{width}}  {'':<{swidth}}  {'':>8}  {'':>5}  "
                 + "  ".join(f"{c:>6}" for c in cells) + f"  over {summary['measured']} accepted scans with truth")
    lines.append(f"{summary['scans']} scans: {summary['refused']} refused, {summary['measured']} measured, "
                 f"{summary['without_truth']} accepted without truth; silent errors > {SILENT_MM:g} mm: "
                 f"{summary['silent_over_15mm']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data-dir", default=os.environ.get("TPRL_LANDMARKED_DIR"),
                        help="folder with index.csv and the scans (default: $TPRL_LANDMARKED_DIR)")
    parser.add_argument("--json", type=Path, help="also write the rows, the summary and the config here")
    args = parser.parse_args(argv)
    if not args.data_dir:
        parser.error("give --data-dir or set TPRL_LANDMARKED_DIR")
    entries = read_index(args.data_dir)
    rows = []
    for k, entry in enumerate(entries, 1):
        print(f"[{k}/{len(entries)}] {entry.mesh}", file=sys.stderr, flush=True)
        rows.append(run_entry(entry))
    summary = summarize(rows)
    print(format_table(rows, summary))
    if args.json is not None:
        config = {"data_dir": str(Path(args.data_dir).resolve()), "detector_revision": DETECTOR_REVISION,
                  "tprl_version": getattr(tprl, "__version__", None), "silent_threshold_mm": SILENT_MM}
        report = {"config": config, "summary": summary, "rows": [dataclasses.asdict(r) for r in rows]}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
