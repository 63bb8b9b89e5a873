"""Benchmark of the pairwise distance matrices (prints a table; not a test).

Synthetic descriptors (no real faces): K = 20 levels by M = 36 radial
curves (720 points) of a smooth random dome, each in a random pose, with
about 3% of the points masked; seeded.

    python benchmarks/bench_pairwise.py [--sizes 500 2500] [--icp-items 40] [--jobs 1 2]

Targets on a 2-core machine (issue 6): the ``indexed`` 2,500 x 2,500 matrix
in <= 60 s; ICP + Hausdorff at >= 500 pairs/s with 2 jobs.  ICP converges
faster on these random sets (half of them start aligned) than on real
faces: ``bench_scale.py`` measures the pair rates on the built-in faces.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tprl.descriptor import Descriptor, DescriptorConfig
from tprl.pairwise import indexed_matrix, pairwise_matrix


def synthetic_descriptors(n, *, levels=20, lines=36, missing=0.03, seed=0):
    """``n`` random smooth descriptors (a dome plus low-frequency bumps), seeded."""
    rng = np.random.default_rng(seed)
    k = np.arange(1, levels + 1)[:, None] * (60.0 / levels)
    angles = 2 * np.pi * np.arange(lines) / lines
    out = []
    for _ in range(n):
        a, b = rng.normal(scale=2.0, size=2)
        bumps = a * np.cos(2 * angles + b) * k / 60.0 + rng.normal(scale=0.2, size=(levels, lines))
        points = np.stack([k * np.cos(angles) + 0 * k, k * np.sin(angles) + 0 * k, 40 - k ** 2 / 90 + bumps], -1)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        R = np.eye(3) if rng.random() < 0.5 else R            # half of them already aligned (ICP from the frame)
        t = rng.normal(scale=5.0, size=3)
        points = points @ R.T + t
        mask = rng.random((levels, lines)) >= missing
        points[~mask] = np.nan
        out.append(Descriptor(points, mask, np.linspace(1.0, 60.0, levels), angles, t, R.T, np.eye(3),
                              DescriptorConfig(levels=levels, lines=lines)))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 2500])
    parser.add_argument("--icp-items", type=int, default=40)
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args(argv)

    print(f"{'benchmark':<44} {'time [s]':>9} {'pairs/s':>10} {'target':>14}")
    for n in args.sizes:
        ds = synthetic_descriptors(n)
        start = time.perf_counter()
        indexed_matrix(ds)
        seconds = time.perf_counter() - start
        pairs = n * (n - 1) // 2
        target = "<= 60 s" if n == 2500 else ""
        flag = "" if n != 2500 else ("  ok" if seconds <= 60 else "  MISSED")
        print(f"{f'indexed, n = {n}':<44} {seconds:9.2f} {pairs / seconds:10.0f} {target:>14}{flag}")
    ds = synthetic_descriptors(args.icp_items, seed=1)
    pairs = args.icp_items * (args.icp_items - 1) // 2
    for jobs in args.jobs:
        start = time.perf_counter()
        pairwise_matrix(ds, "hausdorff", jobs=jobs)
        seconds = time.perf_counter() - start
        target = ">= 500 pairs/s" if jobs == 2 else ""
        flag = "" if jobs != 2 else ("  ok" if pairs / seconds >= 500 else "  MISSED")
        print(f"{f'hausdorff (ICP), n = {args.icp_items}, jobs = {jobs}':<44} {seconds:9.2f} "
              f"{pairs / seconds:10.0f} {target:>14}{flag}")


if __name__ == "__main__":
    main()
