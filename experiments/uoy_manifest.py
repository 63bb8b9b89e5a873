"""A manifest of the University of York 3D face scans, split by person (the real-scan issue).

The public repository ``3D-face-recognition/3D-Face-Recongnition`` holds, in
``3DFER/UoY/``, two captures of each of 243 people from the University of
York 3D face database: OBJ files in millimetres named
``<person>-<capture>-<code>.obj`` (``00024-08-mww28nnngy.obj``).  The
repository's own code labels capture ``08`` angry and ``10`` happy.  This
script lists them in a :mod:`tprl.data.manifest` CSV for ``tprl study`` and
``tprl benchmark`` (``source = "manifest"``), as they come off the sensor:
no crop and an empty landmark cell, so that the reference points are detected.

The people are split once and for all:

- ``dev``: people 00024 to 00119, for development (fitting, thresholds,
  looking at scans, figures);
- ``heldout``: people 00120 and above, for the project's own evaluation
  only: never read, fitted, plotted or reported while developing.

The development people are split again in two halves, so that what is fitted
on real scans (curve weights, the span of the levels) is measured on other
people: ``dev-fit`` (00024 to 00071) to fit or choose, ``dev-test`` (00072 to
00119) to measure.

Only the file *names* are read here, never a scan.  A person with one capture
only is left out (named on standard error), since the benchmark needs a
gallery and a probe capture of each.  Each person's capture ``08`` is listed
first: it is the identification protocol's gallery scan (no capture is neutral,
so ``gallery_fallback = "first"`` picks it).

Run from the repository root::

    python experiments/uoy_manifest.py --uoy-dir DIR [--split dev] [--out results/uoy/manifest_dev.csv]

``DIR`` (default: the environment variable ``TPRL_UOY_DIR``) is the folder of
OBJ files, e.g. a copy of the repository's ``3DFER/UoY``.  Never copy the scans
into this repository.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["UoyCapture", "SPLITS", "CAPTURE_EXPRESSIONS", "list_captures", "split_captures", "write_manifest"]

#: The people of each split: person numbers from ``lo`` to ``hi`` inclusive.
SPLITS = {"dev": (24, 119), "dev-fit": (24, 71), "dev-test": (72, 119), "heldout": (120, 99999)}
#: The repository's labels of the two captures, as BU-3DFE expression codes.
CAPTURE_EXPRESSIONS = {"08": "AN", "10": "HA"}

_NAME = re.compile(r"^(?P<person>\d{5})-(?P<capture>\d{2})-(?P<code>[A-Za-z0-9]+)\.obj$")


@dataclass(frozen=True)
class UoyCapture:
    """One capture's file, and what its name says."""

    path: Path
    person: str
    capture: str

    @property
    def number(self) -> int:
        return int(self.person)


def list_captures(folder) -> list[UoyCapture]:
    """Every ``<person>-<capture>-<code>.obj`` of ``folder`` whose capture is 08 or 10, by name only."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SystemExit(f"uoy_manifest: {folder} is not a folder (give --uoy-dir or set TPRL_UOY_DIR)")
    captures = []
    for path in sorted(folder.iterdir()):
        match = _NAME.match(path.name)
        if match and match["capture"] in CAPTURE_EXPRESSIONS:
            captures.append(UoyCapture(path.resolve(), match["person"], match["capture"]))
    return captures


def split_captures(captures, split: str) -> tuple[list[UoyCapture], list[str]]:
    """The captures of ``split``'s people that have both captures (08 first), and the people left out."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    lo, hi = SPLITS[split]
    by_person: dict[str, dict[str, UoyCapture]] = {}
    for capture in captures:
        if lo <= capture.number <= hi:
            by_person.setdefault(capture.person, {})[capture.capture] = capture
    kept, left_out = [], []
    for person in sorted(by_person):
        found = by_person[person]
        if set(found) == set(CAPTURE_EXPRESSIONS):
            kept.extend(found[c] for c in sorted(CAPTURE_EXPRESSIONS))
        else:
            left_out.append(f"{person} (capture {', '.join(sorted(found))} only)")
    return kept, left_out


def write_manifest(captures, out) -> None:
    """Write the manifest CSV (landmarks left empty: detected from the geometry)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    with partial.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["mesh", "landmarks", "subject", "expression", "intensity", "capture"])
        for c in captures:
            writer.writerow([str(c.path), "", c.person, CAPTURE_EXPRESSIONS[c.capture], 4, c.capture])
    partial.replace(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--uoy-dir", default=os.environ.get("TPRL_UOY_DIR"),
                        help="the folder of UoY OBJ files (default: $TPRL_UOY_DIR)")
    parser.add_argument("--split", choices=sorted(SPLITS), default="dev",
                        help="dev: people 00024-00119 (development), in halves dev-fit (00024-00071, to fit "
                             "on) and dev-test (00072-00119, to measure on); heldout: 00120 and above "
                             "(evaluation only)")
    parser.add_argument("--out", default=None, help="the CSV to write (default results/uoy/manifest_SPLIT.csv)")
    args = parser.parse_args(argv)
    if not args.uoy_dir:
        parser.error("give --uoy-dir or set TPRL_UOY_DIR")
    kept, left_out = split_captures(list_captures(args.uoy_dir), args.split)
    if not kept:
        raise SystemExit(f"uoy_manifest: no person of split {args.split!r} has both captures in {args.uoy_dir}")
    out = args.out or f"results/uoy/manifest_{args.split}.csv"
    write_manifest(kept, out)
    for note in left_out:
        print(f"uoy_manifest: left out {note}", file=sys.stderr)
    print(f"{out}: {len(kept) // 2} people, {len(kept)} scans (split {args.split})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
