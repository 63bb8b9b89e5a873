"""Benchmark of the paper's 30-face study on the built-in faces (prints a table; not a test).

    python benchmarks/bench_study.py [--repeat 200]

Targets on a 2-core machine (issue 5): the 30-face study from meshes to
figures <= 90 s; one ICP + Hausdorff pair of 720-point sets <= 5 ms.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from _common import print_table, timed

from tprl.distances import descriptor_distance
from tprl.study import StudyConfig, run_study, write_study


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200, help="pairs timed for the per-pair figure")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    result = run_study(StudyConfig())
    with tempfile.TemporaryDirectory() as out:
        write_study(result, out)
    t_study = time.perf_counter() - start

    a, b = result.descriptors[0], result.descriptors[1]
    t_pair, _ = timed(lambda: descriptor_distance(a, b, "hausdorff"), args.repeat)
    t_indexed, _ = timed(lambda: descriptor_distance(a, b, "indexed"), args.repeat)
    rows = [
        ("30-face study, meshes to figures (all metrics)", t_study, 90.0),
        *((f"  {k.replace('_', ' ')}", v, None) for k, v in result.seconds.items()),
        (f"ICP + Hausdorff, one pair ({a.n_found} and {b.n_found} points)", t_pair, 0.005),
        ("indexed distance, one pair", t_indexed, None),
    ]
    described, remeshed = result.config.descriptor, result.config.preprocess
    print_table(rows, f"{len(result.infos)} built-in faces, K={described.levels}, M={described.lines}, "
                      f"{remeshed.target_vertices} vertices each; pair times: median of {args.repeat}")


if __name__ == "__main__":
    main()
