"""Benchmark of issue 16's speed figures, for this version and optionally an older one (prints a table; not a test).

    python benchmarks/bench_speed.py [--baseline DIR] [--skip-protocol] [--jobs 2]

Each figure is measured in a fresh Python process that imports tprl from this
checkout, or from ``DIR`` (a folder holding an older version's ``tprl``
package, e.g. ``mkdir /tmp/before && git archive <commit> tprl | tar -x -C
/tmp/before``), one after the other, each with a cache folder of its own:

1. heat factorizations per scan (libigl ``heat_geodesics_precompute`` calls)
   and the description time per scan, in the paper's 30-face study;
2. ``make study`` (``experiments/configs/study_synthetic.toml``, run and
   written in this process: without Python's start, about 1 s) cold (empty
   cache) and warm (the same run again), with 1 job and with ``--jobs`` (2:
   as the Makefile runs it);
3. the full protocol on 100 scans (4 built-in subjects) cold, the same again,
   and on 125 scans (one subject more: 25 new scans), with ``--jobs`` jobs;
4. ICP + Hausdorff pairs per second with 1 and 2 jobs (the 30 faces' 3PRL
   descriptors, every pair);
5. the 36 exact radial sections of a 13k-vertex face (median of 31 calls).

Run it on an idle machine: figures taken while other work runs are not
comparable.  Section 3 takes about 2 minutes for this version (9 for commit
b03795b, before the pair cache): ``--skip-protocol`` leaves it out.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STUDY_CONFIG = REPO / "experiments" / "configs" / "study_synthetic.toml"

#: Each measurement: a program that prints one JSON object as its last line. ``CACHE`` is a fresh folder.
PROGRAMS = {
    "factorizations": """
        import time, igl
        from tprl.study import StudyConfig, run_study
        calls = 0
        precompute = igl.heat_geodesics_precompute
        def counted(*args):
            global calls
            calls += 1
            return precompute(*args)
        igl.heat_geodesics_precompute = counted
        config = StudyConfig.from_options(**{**STUDY, "metrics": ("indexed",)}, cache_dir=CACHE, jobs=1)
        result = run_study(config)
        n = len(result.infos)
        print(json.dumps({"per_scan": calls / n, "describe_s": result.seconds["describe"] / n}))
    """,
    "study": """
        import time
        from tprl.study import StudyConfig, run_study, write_study
        out = {}
        for jobs in (1, JOBS):
            for run in ("cold", "warm"):  # an empty cache, then the same run again
                start = time.perf_counter()
                result = run_study(StudyConfig.from_options(**STUDY, cache_dir=f"{CACHE}/jobs{jobs}", jobs=jobs))
                write_study(result, f"{CACHE}/out{jobs}")
                out[f"{run}_jobs{jobs}_s"] = time.perf_counter() - start
        print(json.dumps(out))
    """,
    "protocol": """
        import time
        from tprl.study import StudyConfig, run_study
        times = []
        for subjects in (4, 4, 5):  # cold, the same again, 25 new scans
            start = time.perf_counter()
            run_study(StudyConfig.from_options(protocol="full", subjects=subjects, jobs=JOBS, cache_dir=CACHE))
            times.append(time.perf_counter() - start)
        print(json.dumps({"cold_s": times[0], "rerun_s": times[1], "plus25_s": times[2]}))
    """,
    "icp": """
        import time
        from tprl.pairwise import pairwise_matrix
        from tprl.study import StudyConfig, run_study
        result = run_study(StudyConfig.from_options(**{**STUDY, "metrics": ("indexed",)}, cache_dir=CACHE))
        descriptors = result.descriptors
        n_pairs = len(descriptors) * (len(descriptors) - 1) // 2
        rates = {}
        for jobs in (1, 2):
            pairwise_matrix(descriptors[:4], "hausdorff", jobs=jobs)  # warm-up: compile, start the workers
            best = min(_timed(lambda: pairwise_matrix(descriptors, "hausdorff", jobs=jobs)) for _ in range(3))
            rates[f"jobs{jobs}_pairs_per_s"] = n_pairs / best
        print(json.dumps({**rates, "points": int(descriptors[0].n_found), "pairs": n_pairs}))
    """,
    "radial": """
        import statistics, time
        from tprl.data.synthetic import synthetic_face
        from tprl.descriptor import describe_stages
        from tprl.preprocess import preprocess
        from tprl.radial import radial_curves
        stages = describe_stages(preprocess(synthetic_face().mesh, target_vertices=13000).mesh)
        call = (stages.mesh.V, stages.mesh.F, stages.potential, stages.frame, stages.angles, stages.center_face)
        radial_curves(*call)
        times = [_timed(lambda: radial_curves(*call)) for _ in range(31)]
        print(json.dumps({"median_ms": 1000 * statistics.median(times), "vertices": stages.mesh.n_vertices}))
    """,
}

PRELUDE = """
import json, sys, time
CACHE, JOBS = sys.argv[1], int(sys.argv[2])
STUDY = {k: (tuple(v) if isinstance(v, list) else v) for k, v in json.loads(sys.argv[3]).items()}
def _timed(fn):
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start
"""


def _study_options() -> dict:
    import tomllib

    return tomllib.loads(STUDY_CONFIG.read_text())["study"]


def measure(name: str, package_root: Path, jobs: int) -> dict:
    """Run measurement ``name`` in a fresh process importing tprl from ``package_root``; its JSON result."""
    env = dict(os.environ, PYTHONPATH=str(package_root))
    with tempfile.TemporaryDirectory(prefix=f"tprl-bench-{name}-") as cache:
        program = PRELUDE + textwrap.dedent(PROGRAMS[name])
        done = subprocess.run([sys.executable, "-c", program, cache, str(jobs), json.dumps(_study_options())],
                              capture_output=True, text=True, env=env, cwd=cache)
    if done.returncode != 0:
        tail = "\n".join(done.stderr.strip().splitlines()[-5:])
        return {"error": f"failed (status {done.returncode}): {tail}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


ROWS = [  # (measurement, field, label, unit, target, higher is better)
    ("factorizations", "per_scan", "heat factorizations per scan (study)", "", 1.0, False),
    ("factorizations", "describe_s", "describe time per scan (study, 1 job)", "s", None, False),
    ("study", "cold_jobs1_s", "make study, cold cache, 1 job", "s", None, False),
    ("study", "warm_jobs1_s", "make study, warm cache, 1 job", "s", None, False),
    ("study", "cold_jobs2_s", "make study, cold cache, 2 jobs", "s", 30.0, False),
    ("study", "warm_jobs2_s", "make study, warm cache, 2 jobs", "s", None, False),
    ("protocol", "cold_s", "full protocol, 100 scans, cold", "s", None, False),
    ("protocol", "rerun_s", "full protocol, 100 scans, again", "s", None, False),
    ("protocol", "plus25_s", "full protocol, 125 scans (25 new)", "s", None, False),
    ("icp", "jobs1_pairs_per_s", "ICP + Hausdorff pairs/s, 1 job", "/s", None, True),
    ("icp", "jobs2_pairs_per_s", "ICP + Hausdorff pairs/s, 2 jobs", "/s", 1000.0, True),
    ("radial", "median_ms", "36 radial sections, 13k vertices", "ms", 8.0, False),
]


def _cell(result: dict, field: str) -> str:
    if "error" in result:
        return "failed"
    value = result.get(field)
    return "-" if value is None else f"{value:.3g}" if value < 10 else f"{value:.1f}"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="folder holding an older version's tprl package")
    parser.add_argument("--skip-protocol", action="store_true", help="leave out the 100-scan full protocol")
    parser.add_argument("--jobs", type=int, default=2, help="jobs of the study's second run and of the full protocol")
    parser.add_argument("--only", nargs="+", choices=list(PROGRAMS), help="measure only these")
    args = parser.parse_args(argv)
    if args.baseline is not None and not (args.baseline / "tprl" / "__init__.py").is_file():
        sys.exit(f"bench: no tprl package in {args.baseline}")

    versions = {"this version": REPO} | ({"baseline": args.baseline} if args.baseline else {})
    names = [n for n in (args.only or PROGRAMS) if not (args.skip_protocol and n == "protocol")]
    results = {}
    for name in names:
        for version, root in versions.items():
            results[name, version] = measure(name, root, args.jobs)
            print(f"  {name} ({version}): {results[name, version]}", file=sys.stderr, flush=True)

    columns = list(reversed(versions))  # baseline first when given
    print(f"{'figure':<40} " + " ".join(f"{c:>13}" for c in columns) + f" {'target':>8}")
    for name, field, label, unit, target, higher in ROWS:
        if name not in names:
            continue
        cells = [_cell(results[name, c], field) for c in columns]
        value = results[name, "this version"].get(field)
        flag = "" if target is None or value is None else \
            ("  ok" if (value >= target if higher else value <= target) else "  MISSED")
        target_text = "" if target is None else f"{target:g}{unit}"
        print(f"{label:<40} " + " ".join(f"{c:>13}" for c in cells) + f" {target_text:>8}{flag}")
    for (name, version), result in results.items():
        if "error" in result:
            print(f"{name} ({version}) {result['error']}")


if __name__ == "__main__":
    main()
