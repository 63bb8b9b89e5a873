"""Sensitivity of the curve matchers to their options, on a training population (never a test one).

    python experiments/sweep_matching.py --source synthetic --seed 100 --subjects 30 \
        [--weights results/weights/sfm_seed100.npz] [--out results/sweep_synthetic]

The identification protocol (a neutral gallery scan per subject, the six
expressions at intensities 2 and 4 as probes) on the given population, for
each combination rule x quality threshold x weights; the per-curve elastic
distances are computed once and cached, so every combination after the first
only re-combines them.  Printed and written (``report.md``, ``report.json``):
rank-1 and EER with 95% intervals per setting.  Use it on the populations
weights are fitted on (seed 100), not on the benchmark's test populations.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tprl.io import write_text_atomic
from tprl.study import StudyConfig, format_interval, run_study

COMBINES = (("mean", 0.0), ("trimmed", 0.1), ("trimmed", 0.2), ("trimmed", 0.3), ("median", 0.0))
QUALITIES = (0.0, 0.5, 0.7)
METRICS = ("elastic_radial", "elastic_levels", "indexed_weighted", "fusion")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic", choices=("synthetic", "sfm"))
    parser.add_argument("--data-dir")
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--subjects", type=int, default=30)
    parser.add_argument("--weights", action="append", default=None,
                        help="weights to try besides uniform and upper (repeatable)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--cache-dir")
    parser.add_argument("--out", type=Path, default=Path("results") / "sweep")
    args = parser.parse_args(argv)
    base = dict(source=args.source, data_dir=args.data_dir, seed=args.seed, subjects=args.subjects,
                protocol="identification", expressions=("NE", "AN", "DI", "FE", "HA", "SA", "SU"), intensity=(2, 4),
                metrics=METRICS, jobs=args.jobs, cache_dir=args.cache_dir, bootstrap_resamples=1000)
    rows = []
    for weights in ("uniform", "upper", *(args.weights or ())):
        for combine, trim in COMBINES:
            for quality in QUALITIES:
                config = StudyConfig.from_options(**base, weights=weights, curve_combine=combine, curve_trim=trim,
                                                  curve_quality=quality)
                result = run_study(config)
                for metric, m in result.measures.items():
                    rows.append({"weights": weights, "combine": combine, "trim": trim, "quality": quality,
                                 "metric": metric, "rank1": m["rank1"], "rank1_ci": m["rank1_ci"], "eer": m["eer"],
                                 "eer_ci": m["eer_ci"]})
                    rank1, eer = format_interval(m, "rank1", "rank1_ci"), format_interval(m, "eer", "eer_ci")
                    print(f"{weights:>12} {combine:>8} {trim:4.2f} q={quality:3.1f} {metric:<17} "
                          f"rank-1 {rank1}  EER {eer}", file=sys.stderr)
    lines = [f"# Curve matcher options on `{args.source}` seed {args.seed} ({args.subjects} subjects; a training "
             f"population)", "", "| weights | combine | trim | quality | metric | rank-1 [95% CI] | EER [95% CI] |",
             "| --- | --- | ---: | ---: | --- | --- | --- |"]
    for r in rows:
        rank1, eer = format_interval(r, "rank1", "rank1_ci"), format_interval(r, "eer", "eer_ci")
        lines.append(f"| {Path(r['weights']).name} | {r['combine']} | {r['trim']:.1f} | {r['quality']:.1f} | "
                     f"{r['metric']} | {rank1} | {eer} |")
    args.out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out / "report.md", "\n".join(lines) + "\n")
    write_text_atomic(args.out / "report.json", json.dumps({"config": base, "rows": rows}, indent=2, default=list))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
