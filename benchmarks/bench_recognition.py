"""Benchmark of the recognition benchmark's identification protocol at size (prints a table; not a test).

    python benchmarks/bench_recognition.py [--subjects 100] [--intensity 4] [--jobs 2] [--source synthetic]

The issue's target on a 2-core machine: 100 subjects x 7 scans (a neutral gallery scan and the six
expressions at one intensity: 700 scans, 100 x 600 gallery x probe pairs), the 3PRL metrics (hausdorff,
indexed) and the whole-surface ICP baseline, from meshes to measures, <= 25 minutes.  Runs on a fresh
cache folder, so every scan is described.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from _common import print_table

from tprl.study import StudyConfig, format_interval, run_study


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=100)
    parser.add_argument("--intensity", type=int, default=4)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--source", default="synthetic", help="synthetic or sfm (then --data-dir or TPRL_SFM_DIR)")
    parser.add_argument("--data-dir")
    parser.add_argument("--metrics", default="hausdorff,indexed,baseline_mesh_icp")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as cache:
        config = StudyConfig(source=args.source, data_dir=args.data_dir, subjects=args.subjects,
                             expressions=("NE", "AN", "DI", "FE", "HA", "SA", "SU"), intensity=args.intensity,
                             protocol="identification", metrics=args.metrics, jobs=args.jobs, cache_dir=cache)
        start = time.perf_counter()
        result = run_study(config)
        total = time.perf_counter() - start
    n_pairs = len(result.split.gallery) * len(result.split.probes)
    rows = [(f"{len(result.infos)} scans, meshes to measures", total, 25 * 60.0),
            ("  describe (pre-process, geodesics, 3PRL and frames)", result.seconds["describe"], None)]
    for name in result.matrices:
        t = result.seconds[f"distances_{name}"]
        rows.append((f"  {name}: {n_pairs} pairs, {n_pairs / t:,.0f} pairs/s", t, None))
    rows.append(("  measures and bootstrap intervals (the rest)", total - sum(result.seconds.values()), None))
    print_table(rows, f"identification protocol, {args.source}, {args.subjects} subjects, intensity "
                      f"{args.intensity}, {len(result.split.gallery)} gallery x {len(result.split.probes)} probes, "
                      f"--jobs {args.jobs}")
    print(f"{'metric':<20} {'rank-1':>22} {'VR@0.1%FAR':>22} {'EER':>22}")
    for name, m in result.measures.items():
        print(f"{name:<20} " + " ".join(format_interval(m, v, ci).rjust(22) for v, ci in
                                        (("rank1", "rank1_ci"), ("vr_far_0.001", "vr_ci"), ("eer", "eer_ci"))))


if __name__ == "__main__":
    main()
