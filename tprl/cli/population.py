"""The commands on a population of faces: ``study``, ``benchmark``, ``fit-weights``, ``ablate``."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..errors import ConfigError
from .options import (add_match_options, add_option_flags, add_study_options, int_list, progress_bars, read_toml,
                      study_options)

__all__ = ["add_commands"]


#: The study options of score normalization (tprl.normalization), flags of study and benchmark.
SCORE_NORM_OPTIONS = ("score_norm", "cohort_source", "cohort_data_dir", "cohort_manifest", "cohort_subjects",
                      "cohort_seed", "cohort_expressions", "cohort_top_k")


def add_commands(sub) -> None:
    """Register the population commands on the CLI's sub-parsers."""
    _add_study(sub)
    _add_benchmark(sub)
    _add_fit_weights(sub)
    _add_ablate(sub)


def _add_study(sub):
    from ..config.study import STUDY_OPTIONS

    p = sub.add_parser(
        "study",
        help="the paper's study: describe faces, distance matrices, retrieval",
        description="Describe a set of faces, compute the distance matrix of every metric and baseline, "
                    "and the retrieval with the neutral faces as queries (the paper's Fig. 3 and Fig. 4). "
                    "Options given here override those of --config, which override the defaults.",
    )
    add_study_options(p)
    add_option_flags(p, STUDY_OPTIONS, ("baselines", "metrics", "protocol", "distractors", "gallery_fallback",
                                         "jobs"))
    add_match_options(p)
    add_option_flags(p, STUDY_OPTIONS, SCORE_NORM_OPTIONS)
    add_option_flags(p.add_mutually_exclusive_group(), STUDY_OPTIONS, ("scheduler", "dask_local"))
    add_option_flags(p, STUDY_OPTIONS, ("cache_dir", "cache"))
    p.set_defaults(run=_run_study)


def _study_config(args):
    from ..config.study import StudyConfig

    return StudyConfig.from_options(**study_options(args, read_toml(args.config, "study")))


def _run_study(args):
    from ..cache import CacheStats
    from ..config.matching import CURVE_METRICS
    from ..study import RECOGNITION_COLUMNS, format_interval, not_measurable_notes, run_study, write_study

    config = _study_config(args)
    if config.weights is not None and not any(m in CURVE_METRICS for m in config.metric_names()):
        raise ConfigError(f"--weights applies to the curve matchers ({', '.join(CURVE_METRICS)}), and none of "
                          "them is among the metrics (--metrics)")
    start = time.perf_counter()
    result = run_study(config, progress=progress_bars)
    written = write_study(result, args.out)
    available = "" if result.available is None else \
        f" used, of {result.available[0]} scans of {result.available[1]} subjects available"
    print(f"{len(result.infos)} scans of {len(set(i.subject for i in result.infos))} subjects{available} "
          f"({config.source}), {time.perf_counter() - start:.1f} s; wrote {len(written)} files to {args.out}")
    if result.split is not None:
        print(f"{len(result.split.gallery)} gallery scans, {len(result.split.probes)} probes (95% intervals)")
        print(f"{'metric':<20} " + " ".join(f"{name:>22}" for name, _, _ in RECOGNITION_COLUMNS))
        for name, m in result.measures.items():
            print(f"{name:<20} " + " ".join(format_interval(m, v, ci).rjust(22) for _, v, ci in RECOGNITION_COLUMNS))
        for note in not_measurable_notes(result.measures):
            print(note)
    else:
        print(f"{'metric':<20} {'wrong/retrieved':>15} {'rank-1':>7} {'mAP':>6} {'EER':>6}")
        for name, m in result.measures.items():
            print(f"{name:<20} {m['retrieval_errors']:>7d}/{m['retrieval_queries']:<7d} {m['rank1']:7.3f} "
                  f"{m['map']:6.3f} {m['eer']:6.3f}")
    if result.skipped:
        print(f"skipped {len(result.skipped)}: see report.md")
    totals = result.cache_totals()
    if totals is not None:  # every stage: the scans, the distance pairs and the score normalization's cohort
        print(f"cache ({', '.join(result.cache_stages())}): {CacheStats(**totals).summary()}")
    return 0


def _add_benchmark(sub):
    from ..config.study import STUDY_OPTIONS

    p = sub.add_parser(
        "benchmark",
        help="the recognition benchmark: identification and verification with 95%% intervals",
        description="Run a suite of identification studies (a TOML file: runs, seeds; experiments/configs/"
                    "benchmark_*.toml): a gallery of one neutral scan per subject, every other scan a probe. "
                    "Prints run x metric -> rank-1, VR at FAR 0.01%%, 0.1%% and 1%%, EER with 95%% bootstrap "
                    "intervals, and writes report.json, report.md, cmc.png, roc.png, det.png and "
                    "rank1_breakdown.png.",
    )
    p.add_argument("--config", type=Path, required=True, help="the suite (a TOML file with a [benchmark] table)")
    p.add_argument("--seeds", type=int_list, help="comma-separated seeds, instead of the file's (e.g. 0,1,2)")
    p.add_argument("--run", dest="runs", action="append", metavar="NAME",
                   help="run only this run of the suite (repeat for several; names may hold commas)")
    instead = {"subjects": "probe subjects in every run, instead of the file's",
               "data_dir": "the SFM folder (else TPRL_SFM_DIR), or a database root, for every run",
               "weights": "curve weights (tprl fit-weights, or builtin, upper, uniform) for every run, instead of "
                          "the file's"}
    add_option_flags(p, STUDY_OPTIONS, ("subjects", "data_dir", "jobs"), help=instead)
    add_option_flags(p.add_mutually_exclusive_group(), STUDY_OPTIONS, ("scheduler", "dask_local"))
    add_option_flags(p, STUDY_OPTIONS, ("skip_bad", "cache_dir", "cache", "weights"), help=instead)
    add_option_flags(p, STUDY_OPTIONS, SCORE_NORM_OPTIONS)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.set_defaults(run=_run_benchmark)


def _run_benchmark(args):
    import dataclasses

    from ..benchmark import load_benchmark_config, run_benchmark, write_benchmark

    overrides = study_options(args)
    config = load_benchmark_config(args.config, overrides=overrides)
    if args.seeds:
        config = dataclasses.replace(config, seeds=tuple(args.seeds))
    if args.runs:
        config = config.select(args.runs)
    result = run_benchmark(config, progress=progress_bars, announce=lambda line: print(line, file=sys.stderr))
    written = write_benchmark(result, args.out)
    n = sum(v["n_gallery"] + v["n_probes"] for run in result.studies.values() for v in run.values())
    print(f"{len(config.runs)} runs x {len(config.seeds)} seeds, {n} gallery and probe scans, "
          f"{result.seconds:.1f} s; wrote {len(written)} files to {args.out}")
    print(result.table())
    return 0


def _add_fit_weights(sub):
    from ..config.study import STUDY_OPTIONS

    p = sub.add_parser(
        "fit-weights",
        help="learn curve weights for the curve matchers from a training population",
        description="Describe a training population and learn one weight per radial curve, per level curve "
                    "and per (k, j) cell: the ratio of between-subject to within-subject variation of its "
                    "distances, minus 1 (0 where expressions move it as much as identity does), mean 1. Also "
                    "stores each curve matcher's impostor statistics, which normalize the fusion, and the "
                    "learned fusion (fusion_learned): a logistic regression of genuine against impostor pairs "
                    "on their per-curve and combined distances. Use the file with --weights in tprl study and "
                    "tprl benchmark, on another population.",
    )
    add_study_options(p, out_help="the weights file to write (.npz)")
    add_option_flags(p, STUDY_OPTIONS, ("protocol",), help={
        "protocol": "which scans of the subjects (default identification: neutral and every expression at "
                    "--intensity)"})
    p.add_argument("--impostors", type=int, default=20, help="impostor pairs per scan (default 20)")
    p.add_argument("--figure", type=Path, help="also draw the weights (.png, .svg or .pdf)")
    add_option_flags(p, STUDY_OPTIONS, ("jobs",))
    add_match_options(p)
    add_option_flags(p, STUDY_OPTIONS, ("cache_dir", "cache"))
    p.set_defaults(run=_run_fit_weights)


def _run_fit_weights(args):
    import dataclasses

    import numpy as np

    from ..config.study import StudyConfig
    from ..study import fit_population_weights

    options = study_options(args, read_toml(args.config, "study"))
    options.setdefault("protocol", "identification")
    options.pop("weights", None)
    if args.impostors < 1:
        raise ConfigError(f"--impostors must be a positive integer, got {args.impostors}")
    config = StudyConfig.from_options(**options)
    out = Path(args.out)
    if out.suffix != ".npz":
        raise ConfigError(f"--out must name a .npz file, got {out}")
    if args.figure is not None and args.figure.suffix.lower().lstrip(".") not in ("png", "svg", "pdf"):
        raise ConfigError(f"--figure must end in .png, .svg or .pdf, got {args.figure}")
    start = time.perf_counter()
    weights = fit_population_weights(config, impostors=args.impostors, progress=progress_bars)
    weights = dataclasses.replace(weights, meta={**weights.meta, "command": getattr(args, "command_line", None)})
    out.parent.mkdir(parents=True, exist_ok=True)
    weights.save(out)
    if args.figure is not None:
        from ..viz import plot_curve_weights, save_figure

        save_figure(plot_curve_weights(weights), args.figure)
    info = weights.meta
    print(f"fitted on {info['n_scans']} scans of {info['n_subjects']} subjects ({config.source}, seed {config.seed}):"
          f" {info['n_genuine']} genuine and {info['n_impostor']} impostor pairs, "
          f"{time.perf_counter() - start:.1f} s; wrote {out}")
    angles = 360.0 * np.arange(len(weights.radial)) / len(weights.radial)
    print("radial curve weights (angle from up: weight): " +
          ", ".join(f"{a:.0f}: {w:.2f}" for a, w in zip(angles, weights.radial)))
    print("level curve weights (k: weight): " +
          ", ".join(f"{k + 1}: {w:.2f}" for k, w in enumerate(weights.levels)))
    for name, (mu, sigma) in weights.impostor.items():
        print(f"impostor {name}: mean {mu:.4g}, std {sigma:.4g}")
    model = weights.fusion
    print(f"learned fusion (fusion_learned): {len(model.features)} features, C = {model.C:g}, class-balanced "
          f"log-loss {model.log_loss:.4g} on the training pairs")
    return 0


def _add_ablate(sub):
    p = sub.add_parser(
        "ablate",
        help="retrieval over a K x M grid and over the reference points, geodesics, extraction and alpha",
        description="Run the study's faces through a grid of levels K x radial curves M, and one factor at a "
                    "time around the base setting: reference-point set, geodesic method, extraction, alpha. "
                    "Writes a heatmap of retrieval accuracy over K x M and a table for the rest.",
    )
    add_study_options(p)
    p.add_argument("--levels-grid", type=int_list, help="comma-separated K values (default 5,10,20,30,40)")
    p.add_argument("--lines-grid", type=int_list, help="comma-separated M values (default 8,18,36,54,72)")
    p.add_argument("--reference-sets", help="comma-separated from nose,eyes,three,five (default all)")
    p.add_argument("--geodesics", help="comma-separated geodesic methods to compare (default heat,dijkstra)")
    p.add_argument("--metric", help="distance for retrieval (default hausdorff; or a curve matcher, e.g. "
                                    "elastic_radial)")
    add_match_options(p)
    p.set_defaults(run=_run_ablate)


def _run_ablate(args):
    from ..ablation import AblationConfig, run_ablation, write_ablation

    options = read_toml(args.config, "ablation")
    options["study"] = study_options(args, read_toml(args.config, "study"), options.get("study", {}))
    for name in ("levels_grid", "lines_grid"):
        if getattr(args, name):
            options[name] = tuple(getattr(args, name))
    for name in ("reference_sets", "geodesics"):
        if getattr(args, name):
            options[name] = tuple(v.strip() for v in getattr(args, name).split(",") if v.strip())
    if args.metric:
        options["metric"] = args.metric
    config = AblationConfig.from_dict(options)
    result = run_ablation(config, progress=progress_bars)
    written = write_ablation(result, args.out)
    print(f"ablation over {len(config.levels_grid)}x{len(config.lines_grid)} K x M and {len(result.factors)} "
          f"factor values, {result.seconds:.1f} s; wrote {len(written)} files to {args.out}")
    print("accuracy over K (rows) x M (columns): M = " + " ".join(f"{m:>5}" for m in config.lines_grid))
    for K, row in zip(config.levels_grid, result.grid):
        print(f"  K = {K:<3} " + " ".join(f"{v:5.2f}" for v in row))
    print(result.table())
    for note in result.notes:
        print(f"note: {note}")
    return 0
