"""Benchmark of ICP + Hausdorff, tprl's ICP against open3d's (prints tables; not a test).

    python benchmarks/bench_icp.py [--faces 40] [--jobs 1 2] [--repeat 3] [--sfm-dir DIR] [--sources sfm synthetic]

720-point 3PRL descriptors (20 levels x 36 radial curves, the study's
settings) of real faces (the Surrey Face Model population, ``--sfm-dir`` or
``TPRL_SFM_DIR``) and of the built-in faces: ``--faces`` faces each (5
expressions at intensity 4 per subject), described through the cache.

1. Pairs per second of the ``hausdorff`` matrix (``pairwise_matrix``, all
   pairs) with each ICP backend and each number of jobs, the two backends
   run back to back ``--repeat`` times (best and median; the worker
   processes are started before the timing); and their ratio.
2. The CPU time of one pair in this process, split into preparing the
   descriptors (points in their frames, KD-trees), the ICP, and the
   Hausdorff distance after it, per backend.

Target (issue 16): >= 1,000 pairs/s with 2 jobs on a 2-core machine.  On a
machine shared with other jobs the absolute figures are low; the ratio of
the backends, measured back to back, is the figure to compare.
"""

from __future__ import annotations

import argparse
import statistics
import time

from _common import sfm_dir
from tprl.distances import (_descriptor_cloud, _hausdorff_after_icp, _icp_batch, hausdorff_distance, icp_align,
                            open3d_threads)
from tprl.pairwise import pairwise_matrix
from tprl.study import StudyConfig, run_study

BACKENDS = ("open3d", "numba")
EXPRESSIONS = ("NE", "HA", "SU", "AN", "DI")


def face_descriptors(source: str, faces: int, folder=None):
    """``faces`` 3PRL descriptors (K = 20, M = 36) of ``source``'s faces, through the study's cache."""
    subjects = -(-faces // len(EXPRESSIONS))
    options = dict(source=source, subjects=subjects, expressions=EXPRESSIONS, intensity=4, seed=0, geodesic="heat",
                   levels=20, lines=36, extract="exact", alpha="boundary", target_vertices=8000, metrics="indexed",
                   jobs=2)
    if source == "sfm":
        options["data_dir"] = str(sfm_dir(folder))
    return run_study(StudyConfig.from_options(**options)).descriptors[:faces]


def pair_rates(ds, jobs_list, repeat):
    """{(backend, jobs): [seconds of each run]} of the all-pairs ``hausdorff`` matrix."""
    for jobs in jobs_list:                 # start the workers (and load the compiled kernels) first
        for backend in BACKENDS:
            pairwise_matrix(ds[:12], "hausdorff", jobs=jobs, icp_backend=backend)
    times = {(b, j): [] for b in BACKENDS for j in jobs_list}
    for _ in range(repeat):
        for jobs in jobs_list:
            for backend in BACKENDS:
                start = time.perf_counter()
                pairwise_matrix(ds, "hausdorff", jobs=jobs, icp_backend=backend)
                times[backend, jobs].append(time.perf_counter() - start)
    return times


def cpu_split(ds, block=8):
    """CPU seconds per pair by stage and backend, in this process, over tiles of ``block`` x ``block`` faces."""
    n = len(ds)
    tiles = [(range(r, min(n, r + block)), range(c, min(n, c + block)))
             for r in range(0, n, block) for c in range(r, n, block)]
    split = {b: {"prepare": 0.0, "icp": 0.0, "hausdorff": 0.0} for b in BACKENDS}
    pairs = 0
    with open3d_threads(1):
        for rows, cols in tiles:
            for backend in BACKENDS:
                start = time.process_time()
                clouds = {k: _descriptor_cloud(ds[k]) for k in (*rows, *cols)}
                if backend == "numba":
                    for cloud in clouds.values():
                        cloud.kd
                else:
                    for cloud in clouds.values():
                        cloud.tree
                split[backend]["prepare"] += time.process_time() - start
                pair_list = [(i, j) for i in rows for j in cols if i < j]
                left, right = [clouds[i] for i, _ in pair_list], [clouds[j] for _, j in pair_list]
                if backend == "numba":
                    start = time.process_time()
                    icp = _icp_batch([a.points for a in left], right, max_distance=20.0, max_iterations=50)
                    middle = time.process_time()
                    _hausdorff_after_icp(icp, left, right, normalized=False)
                    split[backend]["icp"] += middle - start
                    split[backend]["hausdorff"] += time.process_time() - middle
                else:
                    for a, b in zip(left, right):
                        start = time.process_time()
                        R, t = icp_align(a.points, b.points, backend="open3d")
                        middle = time.process_time()
                        hausdorff_distance(a.points, b.points, motion=(R, t), trees=(a.tree, b.tree))
                        split[backend]["icp"] += middle - start
                        split[backend]["hausdorff"] += time.process_time() - middle
            pairs += len(pair_list)
    return {b: {k: v / pairs for k, v in s.items()} for b, s in split.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=40)
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--sfm-dir")
    parser.add_argument("--sources", nargs="+", default=["sfm", "synthetic"], choices=["sfm", "synthetic"])
    args = parser.parse_args(argv)

    for source in args.sources:
        ds = face_descriptors(source, args.faces, args.sfm_dir)
        points = sorted({len(d.points_valid()) for d in ds})
        pairs = len(ds) * (len(ds) - 1) // 2
        name = "Surrey faces" if source == "sfm" else "built-in faces"
        print(f"\n{name}: {len(ds)} descriptors of {points[0]}-{points[-1]} points, {pairs} pairs")
        times = pair_rates(ds, args.jobs, args.repeat)
        print(f"{'backend':<8} {'jobs':>4} {'best [s]':>9} {'pairs/s':>9} {'median pairs/s':>15} {'target':>15}")
        for jobs in args.jobs:
            for backend in BACKENDS:
                best, median = min(times[backend, jobs]), statistics.median(times[backend, jobs])
                target, flag = "", ""
                if jobs == 2 and backend == "numba":
                    target = ">= 1000 pairs/s"
                    flag = "  ok" if pairs / best >= 1000 else "  MISSED"
                print(f"{backend:<8} {jobs:>4} {best:9.2f} {pairs / best:9.0f} {pairs / median:15.0f} {target:>15}{flag}")
            ratio = min(times["open3d", jobs]) / min(times["numba", jobs])
            print(f"{'':<8} {jobs:>4} numba is {ratio:.2f}x as fast as open3d (best runs, back to back)")
        split = cpu_split(ds)
        print(f"CPU per pair [ms] {'prepare':>9} {'ICP':>7} {'Hausdorff':>10} {'total':>7}")
        for backend in BACKENDS:
            s = split[backend]
            print(f"  {backend:<15} {1e3 * s['prepare']:9.3f} {1e3 * s['icp']:7.3f} {1e3 * s['hausdorff']:10.3f} "
                  f"{1e3 * sum(s.values()):7.3f}")


if __name__ == "__main__":
    main()
