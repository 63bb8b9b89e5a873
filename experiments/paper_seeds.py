"""The paper's retrieval protocol over several populations: wrong retrievals of 24, per seed and on average.

    python experiments/paper_seeds.py --source sfm --data-dir ../shared/data/sfm --seeds 0-9 \
        [--weights builtin] [--metrics indexed,elastic_radial,...] \
        [--score-norm s,as --cohort-source synthetic [--cohort-seed 100 --cohort-subjects 30]] \
        [--out results/paper_seeds_sfm]

Each seed is one study of the paper's protocol (6 subjects x 5 expressions at
intensity 4, the 6 neutral faces as queries, 4 retrievals each).  Printed and
written (``report.md``, ``report.json``, ``config.json``): per metric, the wrong
retrievals of each seed, their mean, and a 95% percentile bootstrap interval of
the mean over the seeds (seeded, 10,000 resamples).  With ``--score-norm`` every
metric is also measured normalized by a cohort of training faces (``metric+s``:
the paper's protocol compares every scan with every other, so only the symmetric
normalizations s and as apply), and each normalization's change in wrong
retrievals against the metric as it is, per seed, with its interval.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from tprl.config.normalization import unnormalized_name
from tprl.io import write_text_atomic
from tprl.study import StudyConfig, run_study

METRICS = ("hausdorff", "indexed", "elastic_radial", "elastic_levels", "indexed_weighted", "fusion")


def seeds_from(text: str) -> list[int]:
    """``"0-9"`` or ``"0,3,5"`` as a list of seeds."""
    if "-" in text and "," not in text:
        lo, hi = (int(v) for v in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(v) for v in text.split(",") if v.strip()]


def mean_interval(values, *, resamples: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of the mean of ``values``."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(resamples, len(values)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="sfm", choices=("synthetic", "sfm"))
    parser.add_argument("--data-dir", help="the SFM folder (else TPRL_SFM_DIR)")
    parser.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 0,1,2 (default 0-9)")
    parser.add_argument("--metrics", default=",".join(METRICS))
    parser.add_argument("--weights", help="curve weights (tprl fit-weights), 'builtin', 'upper', or none (uniform)")
    parser.add_argument("--score-norm", default="none", help="also normalize by a cohort: s, as or s,as")
    parser.add_argument("--cohort-source", choices=("synthetic", "sfm"), help="the cohort's population")
    parser.add_argument("--cohort-seed", type=int, default=100, help="the cohort's seed (no test's; default 100)")
    parser.add_argument("--cohort-subjects", type=int, default=30, help="the cohort's subjects (default 30)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--cache-dir")
    parser.add_argument("--out", type=Path, default=Path("results") / "paper_seeds")
    args = parser.parse_args(argv)
    seeds = seeds_from(args.seeds)
    base = StudyConfig(source=args.source, data_dir=args.data_dir, metrics=args.metrics, weights=args.weights,
                       jobs=args.jobs, cache_dir=args.cache_dir, score_norm=args.score_norm,
                       cohort_source=args.cohort_source, cohort_seed=args.cohort_seed,
                       cohort_subjects=args.cohort_subjects, cohort_data_dir=args.data_dir)
    wrong = {m: [] for m in base.measured_names()}
    queries = None
    for seed in seeds:
        result = run_study(StudyConfig.from_dict({**base.to_dict(), "seed": seed}))
        for m, measures in result.measures.items():
            wrong[m].append(int(measures["retrieval_errors"]))
            queries = int(measures["retrieval_queries"])
        print(f"seed {seed}: " + ", ".join(f"{m} {w[-1]}" for m, w in wrong.items()), file=sys.stderr)
    summary = {m: {"wrong": w, "mean": float(np.mean(w)), "ci": mean_interval(w)} for m, w in wrong.items()}
    for m, s in summary.items():
        base_metric = unnormalized_name(m)
        if base_metric is not None:  # a normalization: its change per seed against the metric as it is
            change = np.subtract(s["wrong"], wrong[base_metric])
            s["change"] = {"per_seed": change.tolist(), "mean": float(change.mean()), "ci": mean_interval(change)}
    lines = [f"# The paper's protocol over {len(seeds)} populations", "",
             f"Source `{args.source}`, seeds {', '.join(map(str, seeds))}; 6 subjects x 5 expressions at intensity 4; "
             f"wrong retrievals of {queries}; weights: {args.weights or 'uniform'}. Interval: 95% percentile "
             f"bootstrap of the mean over the seeds.", "",
             "| metric | wrong per seed | mean [95% CI] | change against none [95% CI] |", "| --- | --- | --- | --- |"]
    for m, s in summary.items():
        lo, hi = s["ci"]
        change = ""
        if "change" in s:
            c = s["change"]
            change = f"{c['mean']:+.2f} [{c['ci'][0]:+.2f}, {c['ci'][1]:+.2f}]"
        lines.append(f"| {m} | {' '.join(map(str, s['wrong']))} | {s['mean']:.2f} [{lo:.2f}, {hi:.2f}] | {change} |")
    if base.score_norm:
        lines += ["", f"Score normalization: cohort of the first {args.cohort_subjects} neutral faces of "
                      f"`{args.cohort_source}` seed {args.cohort_seed} (no test seed)."]
    text = "\n".join(lines) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out / "report.md", text)
    write_text_atomic(args.out / "report.json", json.dumps({"seeds": seeds, "queries": queries, "metrics": summary},
                                                            indent=2))
    write_text_atomic(args.out / "config.json", json.dumps(base.to_dict(), indent=2))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
