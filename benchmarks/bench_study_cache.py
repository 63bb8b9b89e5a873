"""Benchmark of the distance pairs in the cache: studies cold, again, and on more scans (prints a table; not a test).

    python benchmarks/bench_study_cache.py [--scans 100] [--new 20] [--jobs 2] [--skip-paper]

Each row is one study with a cache folder of its own (a temporary one, removed at the end):

- ``make study`` (``experiments/configs/study_synthetic.toml``, 30 faces, every metric and baseline,
  figures written) with an empty cache, then again with everything cached;
- a full-protocol study of ``--scans`` built-in scans (every expression and intensity of the first
  subjects) with an empty cache, then again, then on ``--new`` more scans (the next ones of the
  next subject, after the others) with the cache of the first: it computes only the new pairs.

Issue 16's figures before the pair cache (a shared 2-core machine): ``make study`` 52 s cold; the
100-scan full protocol 474 s cold and 351 s again, every matrix recomputed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import tomllib
from pathlib import Path

from tprl.study import StudyConfig, load_source, run_study, write_study

REPO = Path(__file__).resolve().parents[1]
#: Scans a subject has under the full protocol of the built-in faces (neutral + 6 expressions x 4 intensities).
FULL_SCANS_PER_SUBJECT = 25


def timed_study(config, *, dataset=None, out=None):
    """(seconds, result) of a study, its report written to ``out`` when given (as ``tprl study`` does)."""
    start = time.perf_counter()
    result = run_study(config, dataset=dataset)
    if out is not None:
        write_study(result, out)
    return time.perf_counter() - start, result


def row(name, seconds, result):
    counts = result.pairs["metrics"].values()
    cached, computed = sum(c["cached"] for c in counts), sum(c["computed"] for c in counts)
    indexed = result.pairs["metrics"].get("indexed", {}).get("computed", 0)
    distances = sum(v for k, v in result.seconds.items() if k.startswith("distances_"))
    print(f"{name:<34} {len(result.infos):>5} {computed - indexed:>10} {cached:>10} {seconds:>9.1f} "
          f"{result.seconds['describe']:>9.1f} {distances:>10.1f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=100, help="scans of the full-protocol study")
    parser.add_argument("--new", type=int, default=20, help="scans added to it")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--skip-paper", action="store_true", help="leave out the make-study rows")
    args = parser.parse_args(argv)

    print(f"{'study':<34} {'scans':>5} {'computed':>10} {'cached':>10} {'time [s]':>9} {'describe':>9} "
          f"{'distances':>10}")
    print("(pairs computed: ICP, elastic and weighted pairs; the vectorized indexed matrix is always recomputed)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.skip_paper:
            options = tomllib.loads((REPO / "experiments/configs/study_synthetic.toml").read_text())["study"]
            paper = StudyConfig.from_options(**options, jobs=args.jobs, cache_dir=str(tmp / "paper"))
            row("make study, cold cache", *timed_study(paper, out=tmp / "out1"))
            row("make study, again (all cached)", *timed_study(paper, out=tmp / "out2"))

        subjects = -(-(args.scans + args.new) // FULL_SCANS_PER_SUBJECT)
        full = StudyConfig.from_options(subjects=subjects, protocol="full", jobs=args.jobs,
                                        cache_dir=str(tmp / "full"))
        data = load_source(full)
        first = data.subset(data.infos[:args.scans])
        more = data.subset(data.infos[:args.scans + args.new])
        row("full protocol, cold cache", *timed_study(full, dataset=first))
        row("full protocol, again", *timed_study(full, dataset=first))
        row(f"full protocol, {args.new} more scans", *timed_study(full, dataset=more))
    print("Shared machine: other jobs distort these times; compare rows of one run.")


if __name__ == "__main__":
    main()
