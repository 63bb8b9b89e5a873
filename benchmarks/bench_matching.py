"""Benchmark of the curve matchers on real descriptors (prints a table; not a test).

The 30 faces of the paper's protocol (6 subjects x 5 expressions at intensity 4)
are described (through the cache), then each elastic matcher's 30 x 30 matrix
(435 face pairs) is timed from scratch, with 1 and 2 worker processes, and the
rate in curve pairs per second is printed (the curves compared are those that
exist whole in both faces: complete radial curves, closed level curves).

    python benchmarks/bench_matching.py [--source synthetic|sfm] [--data-dir DIR] [--repeat 3]

Targets (issue 12): the elastic matcher's 30-face matrix in <= 10 s and >= 2,000
curve pairs per second on this 2-core machine.  The first call of each kernel
compiles it (numba); one untimed warm-up call runs before the timings.  The
CPU time of the one-process rows stays meaningful when other jobs share the
machine; the wall times are the targets' measure.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tprl.matching import MatchConfig, _present, match_matrix
from tprl.study import StudyConfig, run_study

TARGET_MATRIX_S = 10.0
TARGET_PAIRS_PER_S = 2000.0


def curve_pairs(descriptors, metric: str) -> int:
    family = "radial" if metric == "elastic_radial" else "levels"
    P = np.stack([_present(d, family) for d in descriptors]).astype(np.int64)
    both = P @ P.T
    return int(np.triu(both, 1).sum())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic", choices=("synthetic", "sfm"))
    parser.add_argument("--data-dir")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    result = run_study(StudyConfig(source=args.source, data_dir=args.data_dir, metrics=("indexed",)))
    descriptors = result.descriptors
    config = MatchConfig()
    print(f"{len(descriptors)} faces ({args.source}), {len(descriptors) * (len(descriptors) - 1) // 2} face pairs; "
          f"{descriptors[0].radial_curves.shape[1]} samples per curve")
    print(f"{'matcher':<16} {'jobs':>4} {'curve pairs':>11} {'wall s':>7} {'pairs/s':>8} {'CPU s':>6} "
          f"{'pairs/CPU s':>11}  target (wall)")
    for metric in ("elastic_radial", "elastic_levels"):
        match_matrix(metric, descriptors[:3], config=config)  # compile the kernels
        n = curve_pairs(descriptors, metric)
        for jobs in (1, 2):
            walls, cpus = [], []
            for _ in range(args.repeat):
                start, cpu = time.perf_counter(), time.process_time()
                match_matrix(metric, descriptors, config=config, jobs=jobs)
                walls.append(time.perf_counter() - start)
                cpus.append(time.process_time() - cpu)
            t, c = statistics.median(walls), statistics.median(cpus)
            ok = t <= TARGET_MATRIX_S and n / t >= TARGET_PAIRS_PER_S
            # with workers, this process's CPU time leaves theirs out: only the one-process row has it
            cpu_cells = f"{c:>6.2f} {n / c:>11,.0f}" if jobs == 1 else f"{'-':>6} {'-':>11}"
            print(f"{metric:<16} {jobs:>4} {n:>11,} {t:>7.2f} {n / t:>8,.0f} {cpu_cells}  "
                  f"{'met' if ok else 'missed'} (<= {TARGET_MATRIX_S:g} s, >= {TARGET_PAIRS_PER_S:,.0f}/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
