"""Benchmark of the foundation stages on a real face mesh (prints a table; not a test).

The face is the Surrey Face Model's mean shape (``sfm_reference.obj``: the
OBJ holds a coarse 845-vertex version of it) remeshed to about 12,000 vertices, with its three reference points
(outer eye corners: SFM vertices 177 and 610; nose tip: 114).

    python benchmarks/bench_foundation.py [--sfm-dir DIR] [--repeat 5]

Targets on a 2-core machine (issue 2): heat factorization + 3 solves <= 0.3 s,
Dijkstra for 3 sources <= 0.05 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from tprl.geodesics import GeodesicSolver
from tprl.io import read_mesh
from tprl.preprocess import PreprocessConfig, preprocess

SFM_LANDMARKS = {"right_eye_outer": 177, "left_eye_outer": 610, "nose_tip": 114}


def _sfm_dir(arg):
    for candidate in (arg, os.environ.get("TPRL_SFM_DIR"), Path(__file__).resolve().parents[2] / "shared/data/sfm"):
        if candidate and (Path(candidate) / "sfm_reference.obj").is_file():
            return Path(candidate)
    sys.exit("bench: the Surrey Face Model folder was not found; pass --sfm-dir or set TPRL_SFM_DIR")


def _time(fn, repeat):
    """Median wall time of ``repeat`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sfm-dir")
    parser.add_argument("--target-vertices", type=int, default=12000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)

    raw = read_mesh(_sfm_dir(args.sfm_dir) / "sfm_reference.obj")
    raw = raw.with_landmarks({k: raw.V[i] for k, i in SFM_LANDMARKS.items()})
    config = PreprocessConfig(close_holes=30, remesh=True, target_vertices=args.target_vertices)
    t_pre, result = _time(lambda: preprocess(raw, config), max(1, args.repeat // 2))
    face = result.mesh
    V, F = face.V, face.F
    sources = face.landmark_vertices()

    t_dij, _ = _time(lambda: GeodesicSolver(V, F, method="dijkstra").distances(sources), args.repeat)
    t_fac, heat = _time(lambda: GeodesicSolver(V, F, method="heat").prefactor(), args.repeat)
    t_solve, _ = _time(lambda: heat.distances(sources), args.repeat)
    t_exact, _ = _time(lambda: GeodesicSolver(V, F, method="exact").distances(sources), 1)

    rows = [
        ("pre-processing (clean, holes, remesh)", t_pre, None),
        ("dijkstra: graph + 3 sources", t_dij, 0.05),
        ("heat: factorization", t_fac, None),
        ("heat: 3 solves", t_solve, None),
        ("heat: factorization + 3 solves", t_fac + t_solve, 0.3),
        ("exact: 3 sources", t_exact, None),
    ]
    print(f"face: SFM mean shape remeshed to {len(V)} vertices, {len(F)} faces "
          f"(target {args.target_vertices}); median of {args.repeat} runs")
    print(f"{'stage':<40} {'time [s]':>9} {'target [s]':>11}")
    for name, seconds, target in rows:
        flag = "" if target is None else ("  ok" if seconds <= target else "  MISSED")
        print(f"{name:<40} {seconds:9.4f} {'' if target is None else f'{target:11.2f}'}{flag}")


if __name__ == "__main__":
    main()
