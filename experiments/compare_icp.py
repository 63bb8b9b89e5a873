"""tprl's ICP against open3d's on a study's faces: the largest difference of the distances, and the retrievals.

    python experiments/compare_icp.py [--config experiments/configs/study_synthetic.toml] [--data-dir DIR]
        [--jobs 2] [--no-surface] [--json OUT.json]

The faces of the study the config describes (by default ``make study``'s:
the 30 built-in faces, 6 subjects x 5 expressions) are described through the
cache, then every pair's ICP + Hausdorff distance is computed with each ICP
backend (``icp_backend="open3d"`` and ``"numba"``): ``hausdorff`` and
``hausdorff_normalized`` on the 3PRL descriptors and, unless
``--no-surface``, the whole-surface baseline (ICP on 2,000 vertices of each
face, Hausdorff on all).  Printed for each: the largest relative difference
over the pairs, how many pairs differ by more than 1e-6, whether the nearest
other face of any face changes (rank 1 of each row), whether any row's whole
ranking changes, and the study's wrong retrievals with each backend.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from tprl.distances import canonical_points, hausdorff_icp
from tprl.pairwise import pairwise_matrix
from tprl.retrieval import paper_retrieval
from tprl.study import StudyConfig, run_study

HERE = Path(__file__).resolve().parent
BACKENDS = ("open3d", "numba")


def compare(matrices: dict, subjects, is_query) -> dict:
    """The differences between the backends' matrices and their retrievals."""
    reference, fast = (matrices[b] for b in BACKENDS)
    upper = np.triu_indices(len(reference), 1)
    relative = np.abs(fast[upper] - reference[upper]) / np.abs(reference[upper])
    ranked = {}
    for backend, D in matrices.items():
        masked = D + np.diag(np.full(len(D), np.inf))
        ranked[backend] = np.argsort(masked, axis=1, kind="stable")[:, :-1]
    return {
        "max_relative_difference": float(relative.max()),
        "pairs_over_1e-6": int((relative > 1e-6).sum()),
        "pairs": int(len(relative)),
        "rank1_changes": int((ranked["open3d"][:, 0] != ranked["numba"][:, 0]).sum()),
        "rankings_changed": int((ranked["open3d"] != ranked["numba"]).any(axis=1).sum()),
        "wrong_retrievals": {b: int(paper_retrieval(D, subjects, is_query).errors) for b, D in matrices.items()},
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=HERE / "configs" / "study_synthetic.toml")
    parser.add_argument("--data-dir", help="the SFM folder or the BU-3DFE root, for those configs")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-surface", action="store_true", help="skip the whole-surface baseline")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)

    options = tomllib.loads(args.config.read_text())["study"]
    if args.data_dir:
        options["data_dir"] = args.data_dir
    config = StudyConfig.from_options(**{**options, "metrics": "indexed"}, jobs=args.jobs)
    study = run_study(config)
    subjects = np.array([i.subject for i in study.infos])
    is_query = np.array([i.expression == "NE" for i in study.infos])
    print(f"{len(study.descriptors)} faces of {args.config.name}: {len(study.descriptors) * (len(study.descriptors) - 1) // 2} pairs")

    tasks = {name: (study.descriptors, name) for name in ("hausdorff", "hausdorff_normalized")}
    if not args.no_surface:
        surfaces = [canonical_points(m.V, d.center, d.frame) for m, d in zip(study.meshes, study.descriptors)]
        tasks["baseline_mesh_icp"] = (surfaces, None)
    report = {}
    for name, (items, metric) in tasks.items():
        matrices, seconds = {}, {}
        for backend in BACKENDS:
            start = time.perf_counter()
            if metric is None:
                surface = functools.partial(hausdorff_icp, icp_points=config.mesh_icp_points, icp_backend=backend)
                matrices[backend] = pairwise_matrix(items, surface, jobs=args.jobs)
            else:
                matrices[backend] = pairwise_matrix(items, metric, jobs=args.jobs, icp_backend=backend)
            seconds[backend] = time.perf_counter() - start
        report[name] = {**compare(matrices, subjects, is_query), "seconds": seconds}
        r = report[name]
        print(f"{name:<22} max relative difference {r['max_relative_difference']:.2e}; "
              f"pairs over 1e-6: {r['pairs_over_1e-6']} of {r['pairs']}; rank-1 changes: {r['rank1_changes']}; "
              f"rankings changed: {r['rankings_changed']}; wrong retrievals open3d {r['wrong_retrievals']['open3d']}, "
              f"numba {r['wrong_retrievals']['numba']}; "
              f"{seconds['open3d']:.1f} s vs {seconds['numba']:.1f} s ({args.jobs} jobs, includes process start)")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
