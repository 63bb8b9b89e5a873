"""Which real scans the raw-scan recipe skips, why, and where their holes are (issue: real scans, item 5).

Each University of York scan (stereo, OBJ in mm, about 3,000 vertices, holes at
the eyes and the nose bridge) is described with its detected reference points
by the README's raw-scan recipe::

    tprl.describe_file(scan, landmarks=lm_file, raw=True, alpha=100.0)

A scan whose description raises a :class:`tprl.errors.TprlError` is a skip,
listed with its reason.  For every scan the script also pre-processes it the
same way and lists the holes that remain or were filled near the reference
points: the inner boundary loops of the pre-processed mesh (every loop but the
longest of its component) within ``--near`` mm of a reference point or of the
level-0 set of ``U3`` (its vertices within ``eps`` of the minimum), and how
much of the pre-processed surface the hole filling synthesized.

Run from the repository root (one process; about 3 s a scan)::

    python experiments/uoy_holes.py [--uoy-dir /work/data/uoy] [--landmarks-dir /work/data/uoy_lm_v0]
                                    [--alpha 100] [--near 10] [--limit N] [--json OUT]

``--uoy-dir`` defaults to ``$TPRL_UOY_DIR``; only the scans with a landmark
file in ``--landmarks-dir`` (``<stem>.lm.txt``) are used.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np

from tprl import __version__
from tprl.descriptor import describe, landmark_solver
from tprl.errors import TprlError
from tprl.levels import three_polar_potential
from tprl.matching import curve_quality
from tprl.mesh import REFERENCE_LANDMARKS, mean_edge_length
from tprl.pipeline import prepare_file

SHORT = {"right_eye_outer": "r1", "left_eye_outer": "r2", "nose_tip": "r3"}


@dataclass(frozen=True)
class Hole:
    """An inner boundary loop of the pre-processed mesh near the reference points or the level-0 set."""

    n_edges: int
    perimeter: float            #: mm
    to_points: dict             #: reference point name -> mm from the loop's nearest vertex
    to_level_zero: float        #: mm from the loop to the nearest vertex of the level-0 set
    u3_excess: float            #: lowest U3 on the loop above the minimum of U3, mm


@dataclass(frozen=True)
class Row:
    """One scan: described or skipped (with the reason), and its holes."""

    stem: str
    described: bool
    reason: str                 #: the error's message for a skip, "" otherwise
    error: str                  #: the error's type for a skip
    n_found: int                #: 3PRL points found (0 for a skip)
    radial_complete: int        #: complete radial curves
    radial_kept: int            #: radial curves the curve quality filter keeps (default threshold)
    synthesized: float          #: fraction of the pre-processed surface (area) synthesized by hole filling
    holes: tuple                #: Hole, the inner loops near the reference points or the level-0 set
    seconds: float


def _loops(F):
    """Boundary loops as vertex arrays (libigl's walk), the longest first."""
    loops = [np.asarray(loop, dtype=np.int64) for loop in igl.boundary_loop_all(F)]
    return sorted(loops, key=len, reverse=True)


def _holes(mesh, near: float, eps_edges: float = 2.0):
    """The inner loops of ``mesh`` within ``near`` mm of a reference point or of the level-0 set."""
    V, F = mesh.V, mesh.F
    loops = _loops(F)
    if len(loops) <= 1:
        return ()
    U3 = three_polar_potential(landmark_solver(mesh).distances(mesh.landmark_points()))
    zero = np.flatnonzero(U3 <= U3.min() + eps_edges * mean_edge_length(V, F))
    P = mesh.landmark_points(REFERENCE_LANDMARKS)
    out = []
    for loop in loops[1:]:  # the longest is the outer border (one component after pre-processing)
        X = V[loop]
        to_points = {SHORT[n]: float(np.linalg.norm(X - p, axis=1).min()) for n, p in zip(REFERENCE_LANDMARKS, P)}
        to_zero = float(np.sqrt(((X[:, None, :] - V[zero][None, :, :]) ** 2).sum(axis=2).min()))
        if min(to_points.values()) > near and to_zero > near:
            continue
        perimeter = float(np.linalg.norm(X - np.roll(X, 1, axis=0), axis=1).sum())
        out.append(Hole(len(loop), perimeter, to_points, to_zero, float(U3[loop].min() - U3.min())))
    return tuple(out)


def _synthesized_area(mesh) -> float:
    filled = getattr(mesh, "synthesized", None)
    if filled is None or not np.any(filled):
        return 0.0
    area = igl.doublearea(mesh.V, mesh.F)
    return float(area[filled].sum() / area.sum())


def measure(scan: Path, landmarks: Path, *, alpha: float, near: float, holes: bool) -> Row:
    start = time.perf_counter()
    try:
        mesh, _ = prepare_file(scan, landmarks, raw=True)
    except TprlError as error:
        return Row(scan.stem, False, str(error), type(error).__name__, 0, 0, 0, 0.0, (),
                   time.perf_counter() - start)
    found = (_holes(mesh, near) if holes else ())
    synthesized = _synthesized_area(mesh)
    try:
        d = describe(mesh, alpha=alpha)
    except TprlError as error:
        return Row(scan.stem, False, str(error), type(error).__name__, 0, 0, 0, synthesized, found,
                   time.perf_counter() - start)
    radial, _ = curve_quality(d)
    return Row(scan.stem, True, "", "", d.n_found, int(d.radial_mask.all(axis=1).sum()), int(radial.sum()),
               synthesized, found, time.perf_counter() - start)


def _show_holes(row: Row) -> str:
    parts = []
    for h in row.holes:
        points = ", ".join(f"{k} {v:.1f}" for k, v in h.to_points.items())
        parts.append(f"{h.n_edges} edges / {h.perimeter:.0f} mm perimeter: {points}, level 0 {h.to_level_zero:.1f} mm, "
                     f"U3 +{h.u3_excess:.1f} mm")
    return "; ".join(parts) or "none near"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--uoy-dir", type=Path, default=os.environ.get("TPRL_UOY_DIR"),
                        help="the scans (*.obj; default $TPRL_UOY_DIR)")
    parser.add_argument("--landmarks-dir", type=Path, required=True, help="<stem>.lm.txt files of detected points")
    parser.add_argument("--alpha", type=float, default=100.0, help="the last level's span above the minimum, mm")
    parser.add_argument("--near", type=float, default=10.0, help="list the holes within this many mm of a "
                                                                 "reference point or the level-0 set")
    parser.add_argument("--no-holes", action="store_true", help="only describe: do not look for the holes")
    parser.add_argument("--limit", type=int, default=None, help="the first N scans only")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    if args.uoy_dir is None:
        parser.error("give --uoy-dir or set TPRL_UOY_DIR")
    pairs = [(scan, args.landmarks_dir / f"{scan.stem}.lm.txt") for scan in sorted(args.uoy_dir.glob("*.obj"))]
    pairs = [(s, lm) for s, lm in pairs if lm.is_file()][: args.limit]
    if not pairs:
        parser.error(f"no scan of {args.uoy_dir} has a landmark file in {args.landmarks_dir}")

    rows = []
    for i, (scan, lm) in enumerate(pairs, 1):
        row = measure(scan, lm, alpha=args.alpha, near=args.near, holes=not args.no_holes)
        rows.append(row)
        status = "ok  " if row.described else "SKIP"
        print(f"[{i:3d}/{len(pairs)}] {status} {row.stem}  {row.seconds:.1f} s  points {row.n_found:3d}  radial "
              f"{row.radial_kept:2d}/{row.radial_complete:2d}  synthesized {row.synthesized:.1%}  holes: "
              f"{_show_holes(row)}", flush=True)
        if not row.described:
            print(f"        {row.error}: {row.reason}", flush=True)

    skipped = [r for r in rows if not r.described]
    print(f"\n{len(rows)} scans, {len(rows) - len(skipped)} described, {len(skipped)} skipped "
          f"({len(skipped) / len(rows):.1%})")
    kinds = Counter(r.reason.split(": ", 1)[-1][:60] for r in skipped)
    for reason, n in kinds.most_common():
        print(f"  {n:3d}  {reason}...")
    for r in skipped:
        print(f"  {r.stem}: {r.error}: {r.reason}")
    described = [r for r in rows if r.described]
    if described:
        print(f"described: mean {np.mean([r.n_found for r in described]):.0f} points, radial curves kept "
              f"{np.mean([r.radial_kept for r in described]):.1f} of {np.mean([r.radial_complete for r in described]):.1f} "
              f"complete; {sum(r.synthesized > 0 for r in described)} with synthesized surface "
              f"(mean {np.mean([r.synthesized for r in described]):.2%} of the area)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"version": __version__, "config": {k: str(v) for k, v in vars(args).items()},
                                         "rows": [dataclasses.asdict(r) for r in rows]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
