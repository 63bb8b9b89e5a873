"""Benchmark of the exact radial sections (prints a table; not a test).

The 36 sections of a face as the description computes them
(``DescriptionStages.radial``: :func:`tprl.radial.radial_curves` from the
potential, the frame and C_e's triangle), on the built-in average face and
the Surrey Face Model's mean shape (if its folder is found), each remeshed to
about 13,000 vertices.  One thread; median of ``--repeat`` calls.

    python benchmarks/bench_radial.py [--sfm-dir DIR | --no-sfm] [--repeat 31] [--baseline DIR]

``--baseline DIR`` times another version of the code beside this one, call
for call in turn, and checks that both give the same curves; ``DIR`` holds
its ``tprl`` package folder, e.g. from a commit:

    mkdir /tmp/before && git archive <commit> tprl | tar -x -C /tmp/before

Target on a 2-core machine (issue 16): the 36 sections of a 12-14k-vertex
face in <= 8 ms.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one thread, set before numpy loads its BLAS

import argparse  # noqa: E402
import importlib  # noqa: E402
import importlib.util  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from _common import print_table, sfm_dir, sfm_raw_face  # noqa: E402

from tprl.data.synthetic import synthetic_face  # noqa: E402
from tprl.descriptor import describe_stages  # noqa: E402
from tprl.preprocess import preprocess  # noqa: E402
from tprl.radial import radial_curves  # noqa: E402

TARGET_SECONDS = 0.008


def baseline_radial_curves(folder):
    """``radial_curves`` of the ``tprl`` package in ``folder``, imported as ``tprl_baseline``."""
    package = Path(folder) / "tprl"
    if not (package / "radial.py").is_file():
        sys.exit(f"bench: no tprl/radial.py in {folder}")
    spec = importlib.util.spec_from_file_location("tprl_baseline", package / "__init__.py",
                                                  submodule_search_locations=[str(package)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["tprl_baseline"] = module
    spec.loader.exec_module(module)
    return importlib.import_module("tprl_baseline.radial").radial_curves


def faces(sfm_folder, target_vertices):
    """(label, stages) of the faces to run on."""
    out = [("built-in average face", synthetic_face().mesh)]
    if sfm_folder is not None:
        out.append(("SFM mean shape", sfm_raw_face(sfm_folder)))
    return [(label, describe_stages(preprocess(raw, target_vertices=target_vertices).mesh)) for label, raw in out]


def max_difference(a, b):
    """Largest difference between two RadialCurves (inf if the polylines differ in length)."""
    worst = 0.0
    for x, y in zip((*a.points, *a.values, *a.arc_length), (*b.points, *b.values, *b.arc_length)):
        if x.shape != y.shape:
            return np.inf
        worst = max(worst, float(np.max(np.abs(x - y), initial=0.0)))
    return worst


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sfm-dir")
    parser.add_argument("--no-sfm", action="store_true", help="only the built-in face")
    parser.add_argument("--target-vertices", type=int, default=13000)
    parser.add_argument("--repeat", type=int, default=31)
    parser.add_argument("--baseline", help="folder holding another version's tprl package, timed beside this one")
    args = parser.parse_args(argv)

    folder = None if args.no_sfm else sfm_dir(args.sfm_dir)
    versions = {"this version": radial_curves}
    if args.baseline:
        versions = {"baseline": baseline_radial_curves(args.baseline), **versions}

    rows, notes = [], []
    for label, stages in faces(folder, args.target_vertices):
        call = (stages.mesh.V, stages.mesh.F, stages.potential, stages.frame, stages.angles, stages.center_face)
        results = {name: fn(*call) for name, fn in versions.items()}  # also warms up
        times = {name: [] for name in versions}
        for _ in range(args.repeat):
            for name, fn in versions.items():  # in turn, so that both see the same machine load
                start = time.perf_counter()
                fn(*call)
                times[name].append(time.perf_counter() - start)
        median = {name: statistics.median(t) for name, t in times.items()}
        for name in versions:
            rows.append((f"{label}, {name}", median[name], TARGET_SECONDS))
        points = sum(len(p) for p in results["this version"].points)
        notes.append(f"{label}: {stages.mesh.n_vertices} vertices, {len(stages.mesh.F)} triangles, "
                     f"{len(stages.angles)} sections, {points} points")
        if args.baseline:
            notes.append(f"  baseline / this version: {median['baseline'] / median['this version']:.2f} x; "
                         f"largest difference of the curves: {max_difference(*results.values()):.3g}")
    print_table(rows, f"exact radial sections; one thread; median of {args.repeat} calls")
    print("\n".join(notes))


if __name__ == "__main__":
    main()
