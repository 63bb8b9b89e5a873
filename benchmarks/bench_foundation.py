"""Benchmark of the foundation stages on a real face mesh (prints a table; not a test).

The face is the Surrey Face Model's mean shape (``sfm_reference.obj``: the
OBJ holds a coarse 845-vertex version of it) remeshed to about 12,000
vertices, with its three reference points (outer eye corners: SFM vertices
177 and 610; nose tip: 114).

    python benchmarks/bench_foundation.py [--sfm-dir DIR] [--repeat 5]

Targets on a 2-core machine (issue 2): heat factorization + 3 solves <= 0.3 s,
Dijkstra for 3 sources <= 0.05 s.
"""

from __future__ import annotations

import argparse

from _common import print_table, sfm_raw_face, timed

from tprl.geodesics import GeodesicSolver
from tprl.preprocess import PreprocessConfig, preprocess


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sfm-dir")
    parser.add_argument("--target-vertices", type=int, default=12000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)

    raw = sfm_raw_face(args.sfm_dir)
    config = PreprocessConfig(close_holes=30, remesh=True, target_vertices=args.target_vertices)
    t_pre, result = timed(lambda: preprocess(raw, config), max(1, args.repeat // 2))
    V, F = result.mesh.V, result.mesh.F
    sources = result.mesh.landmark_vertices()

    t_dij, _ = timed(lambda: GeodesicSolver(V, F, method="dijkstra").distances(sources), args.repeat)
    t_fac, heat = timed(lambda: GeodesicSolver(V, F, method="heat").prefactor(), args.repeat)
    t_solve, _ = timed(lambda: heat.distances(sources), args.repeat)
    t_exact, _ = timed(lambda: GeodesicSolver(V, F, method="exact").distances(sources), 1)

    print_table([
        ("pre-processing (clean, holes, remesh)", t_pre, None),
        ("dijkstra: graph + 3 sources", t_dij, 0.05),
        ("heat: factorization", t_fac, None),
        ("heat: 3 solves", t_solve, None),
        ("heat: factorization + 3 solves", t_fac + t_solve, 0.3),
        ("exact: 3 sources", t_exact, None),
    ], f"face: SFM mean shape remeshed to {len(V)} vertices, {len(F)} faces "
       f"(target {args.target_vertices}); median of {args.repeat} runs")


if __name__ == "__main__":
    main()
