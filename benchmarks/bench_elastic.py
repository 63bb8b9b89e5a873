"""Benchmark of the elastic (SRV) curve distances (prints a table; not a test).

Two synthetic "faces" of 36 random smooth curves of 50 samples each (low
Fourier modes plus a drift; closed ones for the level-curve case), seeded.
Face b is either a perturbed, reparametrized copy of face a (the curves of
two scans of one person, the usual case) or independent of it (curves far
apart: the Newton refinement works longest there).  Rotated copies for the
``rotation=True`` rows.  One ``elastic_distances`` call per face pair, as
``face_elastic_distance`` makes.

    python benchmarks/bench_elastic.py [--repeat 5] [--run-matrix]

Targets (one core): >= 2,000 curve pairs/s for open curves of 50 samples, and
a 30-face matrix (435 face pairs x 36 curves = 15,660 curve pairs) in
<= 10 s, projected from the rate (``--run-matrix`` also times it for real,
with ``face_elastic_distance`` on every pair).  Times are CPU times of this
process (``time.process_time``), which stay meaningful when other jobs share
the machine; the wall time is printed beside them.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tprl import elastic

N_CURVES = 36
SAMPLES = 50
MATRIX_FACES = 30
TARGET_PAIRS_PER_S = 2000.0
TARGET_MATRIX_S = 10.0


def open_curves(rng, n=N_CURVES, T=SAMPLES):
    t = np.linspace(0.0, 1.0, T)[None, :, None]
    c = t * rng.normal(size=(n, 1, 3)) * 2.0
    for f in range(1, 4):
        modes = np.cos(np.pi * f * t) * rng.normal(size=(n, 1, 3)) + np.sin(np.pi * f * t) * rng.normal(size=(n, 1, 3))
        c = c + modes / f
    return c


def closed_curves(rng, n=N_CURVES, T=SAMPLES):
    th = 2 * np.pi * np.arange(T)[None, :, None] / T
    return sum((np.cos(f * th) * rng.normal(size=(n, 1, 3)) + np.sin(f * th) * rng.normal(size=(n, 1, 3))) / f ** 1.5
               for f in (1, 2, 3))


def similar_copy(rng, curves, closed):
    """Perturbed copies of ``curves``, each reparametrized by a smooth warp (and, closed, another seed)."""
    n, T, _ = curves.shape
    noise = 0.15 * (closed_curves(rng, n, T) if closed else open_curves(rng, n, T))
    out = np.empty_like(curves)
    for i, c in enumerate(curves + noise):
        if closed:
            s = np.arange(T) / T
            warped = (s + 0.05 * np.sin(2 * np.pi * s + rng.uniform(0, 2 * np.pi)) + rng.uniform()) * T
            ext = np.vstack([c, c[:1]])
            out[i] = np.stack([np.interp(warped % T, np.arange(T + 1), ext[:, d]) for d in range(3)], axis=1)
        else:
            t = np.linspace(0.0, 1.0, T)
            a = rng.uniform(-0.9, 0.9)
            out[i] = np.stack([np.interp(np.expm1(a * t) / np.expm1(a), t, c[:, d]) for d in range(3)], axis=1)
    return out


def random_rotations(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0] *= -1
    return q


def rate(a, b, repeat, **kw):
    """Curve pairs per second of one elastic_distances call on the 36 pairs (median of ``repeat``)."""
    elastic.elastic_distances(a, b, **kw)  # compile / load the numba cache
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        elastic.elastic_distances(a, b, **kw)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return len(a) / statistics.median(cpu), len(a) / statistics.median(wall)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--run-matrix", action="store_true",
                        help="also compute the 30-face matrix of open curves (435 face_elastic_distance calls)")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(20261214)
    faces = {False: open_curves(rng), True: closed_curves(rng)}
    print(f"elastic distances, {N_CURVES} curves of {SAMPLES} samples per face pair; numba kernels: "
          f"{'yes' if elastic._COMPILED else 'NO (numpy / Python fallback)'}; neighbourhood "
          f"{elastic.DEFAULT_NEIGHBOURHOOD}")
    print(f"{'curves':<8} {'rotation':<9} {'face b':<12} {'pairs/s (cpu)':>14} {'pairs/s (wall)':>15} "
          f"{'30-face matrix [s]':>19}")
    rows = []
    for closed in (False, True):
        a = faces[closed]
        for rotation in (False, True):
            for kind in ("similar", "independent"):
                b = similar_copy(rng, a, closed) if kind == "similar" else (
                    closed_curves(rng) if closed else open_curves(rng))
                if rotation:
                    b = b @ random_rotations(rng, len(b)).transpose(0, 2, 1)
                cpu_rate, wall_rate = rate(a, b, args.repeat, closed=closed, rotation=rotation)
                matrix = MATRIX_FACES * (MATRIX_FACES - 1) // 2 * N_CURVES / cpu_rate
                rows.append((closed, rotation, kind, cpu_rate, matrix))
                flag = ""
                if not closed:
                    flag = "  ok" if cpu_rate >= TARGET_PAIRS_PER_S and matrix <= TARGET_MATRIX_S else "  MISSED"
                print(f"{'closed' if closed else 'open':<8} {str(rotation):<9} {kind:<12} {cpu_rate:14.0f} "
                      f"{wall_rate:15.0f} {matrix:19.2f}{flag}")
    print(f"targets (open curves): >= {TARGET_PAIRS_PER_S:.0f} pairs/s, 30-face matrix <= {TARGET_MATRIX_S:.0f} s "
          f"(projected: {MATRIX_FACES * (MATRIX_FACES - 1) // 2} face pairs x {N_CURVES} curves / rate)")

    if args.run_matrix:
        population = [similar_copy(rng, faces[False], False) for _ in range(MATRIX_FACES)]
        c0, w0 = time.process_time(), time.perf_counter()
        D = np.zeros((MATRIX_FACES, MATRIX_FACES))
        for i in range(MATRIX_FACES):
            for j in range(i + 1, MATRIX_FACES):
                D[i, j] = D[j, i] = elastic.face_elastic_distance(population[i], population[j])
        i, j = np.triu_indices(MATRIX_FACES, 1)
        print(f"30-face matrix of open curves, 435 face_elastic_distance calls: {time.process_time() - c0:.2f} s "
              f"cpu, {time.perf_counter() - w0:.2f} s wall (mean distance {D[i, j].mean():.3f})")
        stack = np.stack(population)
        c0, w0 = time.process_time(), time.perf_counter()
        d = elastic.elastic_distances(stack[i].reshape(-1, SAMPLES, 3), stack[j].reshape(-1, SAMPLES, 3))
        same = np.allclose(d.reshape(len(i), -1).mean(axis=1), D[i, j])
        print(f"the same 15,660 curve pairs in one elastic_distances call: {time.process_time() - c0:.2f} s cpu, "
              f"{time.perf_counter() - w0:.2f} s wall (same values: {same})")


if __name__ == "__main__":
    main()
