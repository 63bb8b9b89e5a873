"""Benchmark at database scale on the built-in faces (prints tables; not a test).

    python benchmarks/bench_scale.py [--sizes 100 500 2500] [--icp-max 500] [--jobs 2]

Three tables:

1. description throughput (scans/s) with 1 and 2 jobs, on the 50 scans of
   two subjects' full protocol, for the 3PRL descriptor alone and with the
   three baseline representations too (cold cache: pre-processing,
   geodesics, descriptors);
2. pairs per second of every metric with 1 and 2 jobs, on those descriptors;
3. the full protocol (every scan of N / 25 subjects, ``--jobs``) at each
   size: description from the meshes, the same description again from the
   cache, the ``indexed`` matrix, the ``hausdorff`` (ICP) matrix, and the
   peak memory of the whole process tree.  Above ``--icp-max`` scans the
   ICP matrix is not computed: its time is projected from the rate of the
   matrix of a random subset of those very descriptors, about
   ``--icp-sample`` pairs (marked "proj.").

Targets on a 2-core machine (issue 6): 2,500 scans described in <= 30 min
with 2 jobs and again from the cache in <= 1 min; the ``indexed`` 2,500 x
2,500 matrix in <= 60 s; ICP + Hausdorff at >= 500 pairs/s with 2 jobs;
memory under 4 GiB for the 2,500-scan protocol.  Each run uses a fresh
cache folder, deleted at the end.
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import tempfile
import threading
import time

import numpy as np

from tprl.distances import canonical_points, hausdorff_icp
from tprl.pairwise import indexed_matrix, pairwise_matrix
from tprl.study import StudyConfig, _describe_scan, each_scan, load_source, run_study

SCANS_PER_SUBJECT = 25  # the full protocol: neutral + 6 expressions x 4 intensities
GIB = 1024 ** 3


class PeakMemory:
    """The peak resident memory of this process and all its children, sampled every ``interval`` s."""

    def __init__(self, interval: float = 0.25):
        import psutil

        self._process = psutil.Process()
        self._interval = interval
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _total(self) -> int:
        import psutil

        total = 0
        for p in [self._process, *self._process.children(recursive=True)]:
            try:
                total += p.memory_info().rss
            except psutil.Error:  # a worker that just ended
                pass
        return total

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self._total())
            self._stop.wait(self._interval)

    def __enter__(self):
        self.peak = self._total()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._total())


def describe_all(config: StudyConfig):
    """Every scan of ``config`` described (through its cache), and the seconds it took."""
    data = load_source(config)
    start = time.perf_counter()
    infos, results, _ = each_scan(data, lambda d, i: _describe_scan(d, i, config), skip_bad=False,
                                  jobs=config.jobs, load=False)
    return infos, results, time.perf_counter() - start


def throughput(args, cache_root):
    print("\n1. Description throughput (cold cache), 50 scans of 2 subjects, full protocol")
    print(f"{'representations':<34} {'jobs':>5} {'time [s]':>9} {'scans/s':>8} {'s/scan':>7}")
    described = None
    for metrics, what in ((("hausdorff", "indexed"), "3PRL"), (None, "3PRL + 3 baseline representations")):
        for jobs in args.jobs_list:
            config = StudyConfig(protocol="full", subjects=2, jobs=jobs, metrics=metrics,
                                 cache_dir=tempfile.mkdtemp(dir=cache_root))
            infos, results, seconds = describe_all(config)
            print(f"{what:<34} {jobs:>5} {seconds:9.1f} {len(infos) / seconds:8.2f} {seconds / len(infos):7.3f}")
            if metrics is None:
                described = results
    return described


def _start_workers(items, metric, jobs: int) -> None:
    """Start joblib's workers and their imports (open3d) before a timing, as a long run amortizes them."""
    if jobs > 1:
        pairwise_matrix(items[:6], metric, jobs=jobs, block=1)


def pair_rates(args, described):
    print("\n2. Pairs per second, per metric (built-in descriptors: K=20, M=36; 8,000-vertex surfaces;")
    print("   worker processes started before the timing)")
    print(f"{'metric':<22} {'items':>6} {'pairs':>7} {'jobs':>5} {'time [s]':>9} {'pairs/s':>9}  target")
    reps = {name: [d[name] for _, d, _ in described]
            for name in ("3prl", "baseline_levels", "baseline_radial", "baseline_unipolar")}
    surfaces = [canonical_points(m.V, d["3prl"].center, d["3prl"].frame) for m, d, _ in described]
    n = len(reps["3prl"])
    start = time.perf_counter()
    indexed_matrix(reps["3prl"])
    seconds = time.perf_counter() - start
    print(f"{'indexed (vectorized)':<22} {n:>6} {n * (n - 1) // 2:>7} {1:>5} {seconds:9.3f} "
          f"{n * (n - 1) / 2 / seconds:9.0f}")
    cases = [("hausdorff", reps["3prl"], "hausdorff"),
             ("baseline_levels", reps["baseline_levels"], "hausdorff"),
             ("baseline_radial", reps["baseline_radial"], "hausdorff"),
             ("baseline_unipolar", reps["baseline_unipolar"], "hausdorff"),
             ("baseline_mesh_icp", surfaces[:args.mesh_items],
              functools.partial(hausdorff_icp, icp_points=StudyConfig().mesh_icp_points))]
    for name, items, metric in cases:
        pairs = len(items) * (len(items) - 1) // 2
        for jobs in args.jobs_list:
            _start_workers(items, metric, jobs)
            start = time.perf_counter()
            pairwise_matrix(items, metric, jobs=jobs)
            seconds = time.perf_counter() - start
            target = ""
            if name == "hausdorff" and jobs == 2:
                target = ">= 500" + ("  ok" if pairs / seconds >= 500 else "  MISSED")
            print(f"{name:<22} {len(items):>6} {pairs:>7} {jobs:>5} {seconds:9.2f} {pairs / seconds:9.0f}  {target}")


def icp_rate(descriptors, pairs: int, jobs: int, seed: int = 0) -> float:
    """Pairs per second of the ``hausdorff`` matrix (:func:`pairwise_matrix`, ``jobs`` processes)
    of a seeded random subset of ``descriptors`` with about ``pairs`` pairs."""
    m = min(len(descriptors), int(round((1 + np.sqrt(1 + 8 * pairs)) / 2)))
    subset = np.random.default_rng(seed).choice(len(descriptors), m, replace=False)
    start = time.perf_counter()
    pairwise_matrix([descriptors[k] for k in subset], "hausdorff", jobs=jobs)
    return m * (m - 1) / 2 / (time.perf_counter() - start)


def scale(args, cache_root):
    print(f"\n3. The full protocol on the built-in faces, {args.jobs} jobs (3PRL: hausdorff and indexed)")
    header = (f"{'scans':>6} {'describe [s]':>13} {'from cache [s]':>15} {'indexed [s]':>12} "
              f"{'hausdorff [s]':>17} {'total [s]':>10} {'peak mem [GiB]':>15}")
    print(header)
    for n in args.sizes:
        subjects = max(1, n // SCANS_PER_SUBJECT)
        computed = n <= args.icp_max
        config = StudyConfig(protocol="full", subjects=subjects, jobs=args.jobs,
                             metrics=("hausdorff", "indexed") if computed else ("indexed",),
                             cache_dir=tempfile.mkdtemp(dir=cache_root))
        with PeakMemory() as memory:
            result = run_study(config)
            describe = result.seconds["describe"]
            indexed = result.seconds["distances_indexed"]
            if computed:
                hausdorff, mark = result.seconds["distances_hausdorff"], ""
            else:
                rate = icp_rate(result.descriptors, args.icp_sample, args.jobs)
                n_pairs = len(result.infos) * (len(result.infos) - 1) // 2
                hausdorff, mark = n_pairs / rate, " proj."
            n_scans = len(result.infos)
            del result  # the re-run below holds its own copy
            _, _, again = describe_all(config)
        total = describe + indexed + hausdorff
        print(f"{n_scans:>6} {describe:13.1f} {again:15.1f} {indexed:12.2f} {hausdorff:11.1f}{mark:<6} "
              f"{total:10.1f} {memory.peak / GIB:15.2f}", flush=True)
        if n == 2500:
            checks = [("described in <= 30 min", describe <= 1800), ("again from the cache in <= 1 min", again <= 60),
                      ("indexed matrix in <= 60 s", indexed <= 60), ("memory under 4 GiB", memory.peak < 4 * GIB)]
            print("       " + "; ".join(f"{what}: {'ok' if ok else 'MISSED'}" for what, ok in checks))
        shutil.rmtree(config.cache_dir, ignore_errors=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 500, 2500], help="scans (25 per subject)")
    parser.add_argument("--jobs", type=int, default=2, help="jobs of the full-protocol runs")
    parser.add_argument("--jobs-list", type=int, nargs="+", default=[1, 2], help="jobs of tables 1 and 2")
    parser.add_argument("--icp-max", type=int, default=500, help="largest size whose ICP matrix is computed")
    parser.add_argument("--icp-sample", type=int, default=20000, help="pairs timed to project larger ICP matrices")
    parser.add_argument("--mesh-items", type=int, default=20, help="surfaces compared by the mesh-ICP baseline")
    parser.add_argument("--skip", choices=("throughput", "pairs", "scale"), nargs="*", default=[])
    args = parser.parse_args(argv)
    print(f"tprl database-scale benchmark, {os.cpu_count()} cores")
    cache_root = tempfile.mkdtemp(prefix="tprl-bench-")
    try:
        described = None
        if "throughput" not in args.skip or "pairs" not in args.skip:
            described = throughput(args, cache_root)
        if "pairs" not in args.skip:
            pair_rates(args, described)
        if "scale" not in args.skip:
            scale(args, cache_root)
    finally:
        shutil.rmtree(cache_root, ignore_errors=True)


if __name__ == "__main__":
    main()
