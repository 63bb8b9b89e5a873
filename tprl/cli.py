"""The ``tprl`` command line: thin wrappers over the library.

Every command turns bad input into one line on stderr, ``tprl: error: ...``,
and exit status 2; it never leaves a half-written output file.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import TprlError
from .mesh import FaceMesh

__all__ = ["main", "build_parser"]


def _int_list(text: str):
    try:
        return [int(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated vertex indices, got {text!r}") from None


def _add_geodesics_check(sub):
    from .geodesic_check import BUILTIN_SURFACES
    from .geodesics import METHODS

    p = sub.add_parser(
        "geodesics-check",
        help="compare the Dijkstra, heat and exact geodesics on a mesh",
        description="Run every geodesic method from the same sources and print the mean and max "
                    "relative error of each against libigl's exact geodesics (and against the "
                    "analytic truth on a built-in surface), with the time of each.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("mesh", nargs="?", type=Path, help="mesh file (.obj .ply .off .stl .wrl)")
    where.add_argument("--builtin", choices=BUILTIN_SURFACES,
                       help="a built-in surface with known geodesics instead of a file")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--sources", type=_int_list, help="source vertex indices, e.g. 0,120,4000")
    src.add_argument("--landmarks", type=Path,
                     help="landmark file (rows 'x y z' or vertex indices); its points become the sources")
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated methods to compare (default {','.join(METHODS)})")
    p.add_argument("--heat-time-factor", type=float, default=1.0,
                   help="heat method time step in units of the squared mean edge length (default 1)")
    p.add_argument("--json", type=Path, help="also write the result as JSON to this file")
    p.set_defaults(run=_run_geodesics_check)


def _spread_vertices(V, k: int):
    """k vertices spread over the mesh by farthest-point sampling from vertex 0 (deterministic)."""
    chosen = [0]
    d = np.linalg.norm(V - V[0], axis=1)
    for _ in range(k - 1):
        chosen.append(int(d.argmax()))
        d = np.minimum(d, np.linalg.norm(V - V[chosen[-1]], axis=1))
    return np.array(chosen, dtype=np.int64)


def _run_geodesics_check(args):
    from .geodesic_check import builtin_case, geodesics_check

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    truth = None
    truth_name = "truth"
    if args.builtin:
        V, F, sources, truth, truth_name = builtin_case(args.builtin)
        name = f"built-in {args.builtin}"
        if args.sources or args.landmarks:
            raise ValueError("--sources and --landmarks apply to a mesh file, not to --builtin")
    else:
        from .io import read_landmarks, read_mesh

        mesh = read_mesh(args.mesh)
        V, F, name = mesh.V, mesh.F, str(args.mesh)
        if args.landmarks:
            marks = read_landmarks(args.landmarks, mesh=mesh, names=None)
            sources = mesh.with_landmarks(marks).landmark_vertices(list(marks))
        elif args.sources:
            sources = np.array(args.sources, dtype=np.int64)
        else:
            sources = _spread_vertices(V, 3)
    result = geodesics_check(V, F, sources, methods=methods, truth=truth, truth_name=truth_name,
                             heat_time_factor=args.heat_time_factor, name=name)
    print(result.table())
    if args.json:
        from .io import write_text_atomic

        write_text_atomic(args.json, json.dumps(result.to_dict(), indent=2) + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tprl",
        description="Three-polar radial-level (3PRL) description and comparison of 3D faces.",
    )
    parser.add_argument("--version", action="version", version=f"tprl {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log what each stage does (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_geodesics_check(sub)
    _add_preprocess(sub)
    _add_landmarks(sub)
    _add_describe(sub)
    from .data.commands import add_data_commands

    add_data_commands(sub)
    _add_study(sub)
    _add_compare(sub)
    _add_benchmark(sub)
    _add_fit_weights(sub)
    _add_ablate(sub)
    from .cache import add_cache_command

    add_cache_command(sub)
    from .robustness import add_robustness_command

    add_robustness_command(sub)
    return parser


def _add_study_options(p, out_help: str = "output folder"):
    """The options that choose the faces and the base description (shared by study, ablate, fit-weights)."""
    from .descriptor import EXTRACTIONS
    from .geodesics import METHODS
    from .study import ARTIFACT_PRESETS, LANDMARK_SOURCES, SOURCES

    p.add_argument("--config", type=Path, help="a TOML file of options (see experiments/configs/)")
    p.add_argument("--source", choices=SOURCES, help="where the faces come from (default synthetic)")
    p.add_argument("--data-dir", help="the SFM folder (else TPRL_SFM_DIR), or the BU-3DFE / Bosphorus / FRGC root")
    p.add_argument("--manifest", help="a CSV with columns mesh,landmarks,subject,expression")
    p.add_argument("--subjects", type=int, help="the first N subjects (default 6)")
    p.add_argument("--expressions", help="comma-separated BU-3DFE codes (default NE,HA,SU,AN,DI)")
    p.add_argument("--intensity", help="intensity of the expressive scans, 1-4, or several for the "
                                       "identification protocol, e.g. 2,4 (default 4)")
    p.add_argument("--seed", type=int, help="seed of the generated populations (default 0)")
    p.add_argument("--geodesic", choices=METHODS, help="geodesic method (default heat)")
    p.add_argument("--levels", type=int, help="K (default 20)")
    p.add_argument("--lines", type=int, help="M (default 36)")
    p.add_argument("--extract", choices=EXTRACTIONS, help="exact (default) or band")
    p.add_argument("--alpha", type=_alpha, help="boundary (default), max, or a span in mm")
    p.add_argument("--target-vertices", type=int, help="remesh every face to this many vertices (default 8000)")
    p.add_argument("--skip-bad", action="store_true", default=None,
                   help="report and skip scans that cannot be read or described (or where no face is found)")
    p.add_argument("--landmarks", choices=LANDMARK_SOURCES,
                   help="reference points: the data's own (given, default) or detected from the geometry (auto)")
    p.add_argument("--raw", action="store_true", default=None,
                   help="pre-process as raw scans: remove spikes and outliers, fill eye and brow holes, "
                        "upsample coarse scans")
    p.add_argument("--artifacts", choices=ARTIFACT_PRESETS,
                   help="give the generated faces raw-scan artifacts (spikes, holes, coarse resampling, any pose)")
    p.add_argument("--out", type=Path, required=True, help=out_help)


_STUDY_FLAGS = ("source", "data_dir", "manifest", "subjects", "expressions", "intensity", "seed", "geodesic",
                "levels", "lines", "extract", "alpha", "target_vertices", "baselines", "skip_bad", "landmarks",
                "raw", "artifacts", "protocol",
                "distractors", "gallery_fallback", "jobs", "scheduler", "dask_local", "cache", "cache_dir", "metrics",
                "weights", "curve_combine", "curve_trim", "curve_quality", "elastic_rotation", "fusion",
                "fusion_weights")


def _add_match_options(p):
    """The options of the curve matchers (elastic_radial, elastic_levels, indexed_weighted, fusion)."""
    from .elastic import COMBINE_RULES

    p.add_argument("--weights", help="curve matchers: weights fitted by tprl fit-weights (W.npz), or 'upper' "
                                     "(the fixed upper face); default uniform")
    p.add_argument("--curve-combine", choices=COMBINE_RULES,
                   help="curve matchers: how per-curve distances combine (default trimmed)")
    p.add_argument("--curve-trim", type=float, help="curve matchers: fraction of largest distances the "
                                                    "trimmed mean drops (default 0.2)")
    p.add_argument("--curve-quality", type=float, help="curve matchers: leave out curves shorter than this "
                                                       "fraction of the median or of their neighbours (default 0.5)")
    p.add_argument("--elastic-rotation", action="store_true", default=None,
                   help="curve matchers: also optimize a rotation of each curve")
    p.add_argument("--fusion", help="the metrics the fusion adds (default indexed_weighted,elastic_radial,"
                                    "elastic_levels)")
    p.add_argument("--fusion-weights", help="one weight per fusion metric, comma-separated (default equal)")


def _toml(path, table: str) -> dict:
    """The ``[table]`` of a TOML file (empty if it has none, or if no file is given)."""
    import tomllib

    if path is None:
        return {}
    try:
        data = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    return dict(data.get(table, {}))


def _study_options(args, options: dict) -> dict:
    """``options`` (from a config file) with the study flags given on the command line laid over."""
    options = dict(options)
    for name in _STUDY_FLAGS:
        value = getattr(args, name, None)
        if value is not None:
            options[name] = value
    return options


def _progress_bars(description, total):
    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit="", leave=False, file=sys.stderr, dynamic_ncols=True)


def _add_study(sub):
    p = sub.add_parser(
        "study",
        help="the paper's study: describe faces, distance matrices, retrieval",
        description="Describe a set of faces, compute the distance matrix of every metric and baseline, "
                    "and the retrieval with the neutral faces as queries (the paper's Fig. 3 and Fig. 4). "
                    "Options given here override those of --config, which override the defaults.",
    )
    _add_study_options(p)
    p.add_argument("--no-baselines", dest="baselines", action="store_false", default=None,
                   help="only the 3PRL metrics")
    p.add_argument("--metrics", help="comma-separated metrics to compute, e.g. hausdorff,indexed "
                                     "(default: hausdorff, indexed and the baselines)")
    p.add_argument("--protocol", choices=("paper", "full", "identification"),
                   help="paper (default): the expressions at one intensity; full: every scan of the subjects; "
                        "identification: a neutral gallery against every other scan (see tprl benchmark)")
    p.add_argument("--distractors", type=int, help="identification: this many more subjects join the gallery "
                                                   "with their neutral scan only (default 0)")
    p.add_argument("--gallery-fallback", choices=("first", "skip", "error"),
                   help="identification: a subject with no neutral scan gets its first scan as gallery scan "
                        "(default), is left out of the gallery, or stops the study")
    p.add_argument("--jobs", type=int, help="worker processes for describing the faces and the ICP matrices "
                                            "(default 1)")
    _add_match_options(p)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", help="compute the distance matrices on this Dask scheduler (tcp://HOST:PORT)")
    where.add_argument("--dask-local", type=int, metavar="N", help="... on a local Dask cluster of N workers")
    p.add_argument("--cache-dir", help="where cached meshes, potentials and descriptors live "
                                       "(default $TPRL_CACHE_DIR, else the user's cache folder)")
    p.add_argument("--no-cache", dest="cache", action="store_false", default=None, help="do not use the cache")
    p.set_defaults(run=_run_study)


def _add_benchmark(sub):
    p = sub.add_parser(
        "benchmark",
        help="the recognition benchmark: identification and verification with 95%% intervals",
        description="Run a suite of identification studies (a TOML file: runs, seeds; experiments/configs/"
                    "benchmark_*.toml): a gallery of one neutral scan per subject, every other scan a probe. "
                    "Prints run x metric -> rank-1, VR at FAR 0.1%%, EER with 95%% bootstrap intervals, and "
                    "writes report.json, report.md, cmc.png, roc.png and rank1_breakdown.png.",
    )
    p.add_argument("--config", type=Path, required=True, help="the suite (a TOML file with a [benchmark] table)")
    p.add_argument("--seeds", help="comma-separated seeds, instead of the file's (e.g. 0,1,2)")
    p.add_argument("--run", dest="runs", action="append", metavar="NAME",
                   help="run only this run of the suite (repeat for several; names may hold commas)")
    p.add_argument("--subjects", type=int, help="probe subjects in every run, instead of the file's")
    p.add_argument("--data-dir", help="the SFM folder (else TPRL_SFM_DIR), or a database root, for every run")
    p.add_argument("--jobs", type=int, help="worker processes (default 1)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", help="compute the distance matrices on this Dask scheduler (tcp://HOST:PORT)")
    where.add_argument("--dask-local", type=int, metavar="N", help="... on a local Dask cluster of N workers")
    p.add_argument("--skip-bad", action="store_true", default=None,
                   help="report and skip scans that cannot be read or described")
    p.add_argument("--cache-dir", help="where cached meshes, potentials and descriptors live")
    p.add_argument("--no-cache", dest="cache", action="store_false", default=None, help="do not use the cache")
    p.add_argument("--weights", help="curve weights (tprl fit-weights) for every run, instead of the file's")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.set_defaults(run=_run_benchmark)


def _add_compare(sub):
    from .distances import METRICS

    p = sub.add_parser(
        "compare",
        help="the distance between two described faces",
        description="Print the distance between two descriptors written by tprl describe, under a metric: "
                    "the paper's hausdorff, indexed, or a curve matcher (elastic_radial, elastic_levels, "
                    "indexed_weighted, fusion; fusion needs --weights from tprl fit-weights).",
    )
    p.add_argument("a", type=Path, help="a descriptor (.npz)")
    p.add_argument("b", type=Path, help="another descriptor (.npz)")
    p.add_argument("--metric", default="hausdorff", choices=tuple(METRICS), help="default hausdorff")
    p.add_argument("--weights", help="curve matchers: weights fitted by tprl fit-weights (W.npz), or 'upper'")
    p.set_defaults(run=_run_compare)


def _run_compare(args):
    from .distances import compare

    for path in (args.a, args.b):
        if not path.is_file():
            raise TprlError(f"{path}: no such descriptor file")
    print(f"{compare(args.a, args.b, args.metric, weights=args.weights):.6g}")
    return 0


def _add_fit_weights(sub):
    p = sub.add_parser(
        "fit-weights",
        help="learn curve weights for the curve matchers from a training population",
        description="Describe a training population and learn one weight per radial curve, per level curve "
                    "and per (k, j) cell: the ratio of between-subject to within-subject variation of its "
                    "distances, minus 1 (0 where expressions move it as much as identity does), mean 1. Also "
                    "stores each curve matcher's impostor statistics, which normalize the fusion. Use the "
                    "file with --weights in tprl study and tprl benchmark, on another population.",
    )
    _add_study_options(p, out_help="the weights file to write (.npz)")
    p.add_argument("--protocol", choices=("paper", "full", "identification"),
                   help="which scans of the subjects (default identification: neutral and every expression "
                        "at --intensity)")
    p.add_argument("--impostors", type=int, default=20, help="impostor pairs per scan (default 20)")
    p.add_argument("--figure", type=Path, help="also draw the weights (.png, .svg or .pdf)")
    p.add_argument("--jobs", type=int, help="worker processes (default 1)")
    _add_match_options(p)
    p.add_argument("--cache-dir", help="where cached meshes, potentials and descriptors live")
    p.add_argument("--no-cache", dest="cache", action="store_false", default=None, help="do not use the cache")
    p.set_defaults(run=_run_fit_weights)


def _run_fit_weights(args):
    from .study import StudyConfig, fit_population_weights

    options = _study_options(args, _toml(args.config, "study"))
    options.setdefault("protocol", "identification")
    options.pop("weights", None)
    if args.impostors < 1:
        raise ValueError(f"--impostors must be a positive integer, got {args.impostors}")
    config = StudyConfig.from_dict(options)
    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out must name a .npz file, got {out}")
    if args.figure is not None and args.figure.suffix.lower().lstrip(".") not in ("png", "svg", "pdf"):
        raise ValueError(f"--figure must end in .png, .svg or .pdf, got {args.figure}")
    start = time.perf_counter()
    weights = fit_population_weights(config, impostors=args.impostors, progress=_progress_bars)
    out.parent.mkdir(parents=True, exist_ok=True)
    weights.save(out)
    if args.figure is not None:
        from .viz import plot_curve_weights, save_figure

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
    return 0


def _run_benchmark(args):
    import dataclasses

    from .benchmark import load_benchmark_config, run_benchmark, write_benchmark

    overrides = {name: getattr(args, name) for name in ("subjects", "data_dir", "jobs", "scheduler", "dask_local",
                                                        "skip_bad", "cache_dir", "cache", "weights")
                 if getattr(args, name) is not None}
    config = load_benchmark_config(args.config, overrides=overrides)
    if args.seeds:
        config = dataclasses.replace(config, seeds=tuple(_int_list(args.seeds)))
    if args.runs:
        config = config.select(args.runs)
    result = run_benchmark(config, progress=_progress_bars, announce=lambda line: print(line, file=sys.stderr))
    written = write_benchmark(result, args.out)
    n = sum(v["n_gallery"] + v["n_probes"] for run in result.studies.values() for v in run.values())
    print(f"{len(config.runs)} runs x {len(config.seeds)} seeds, {n} gallery and probe scans, "
          f"{result.seconds:.1f} s; wrote {len(written)} files to {args.out}")
    print(result.table())
    return 0


def _study_config(args):
    from .study import StudyConfig

    return StudyConfig.from_dict(_study_options(args, _toml(args.config, "study")))


def _add_ablate(sub):
    p = sub.add_parser(
        "ablate",
        help="retrieval over a K x M grid and over the reference points, geodesics, extraction and alpha",
        description="Run the study's faces through a grid of levels K x radial curves M, and one factor at a "
                    "time around the base setting: reference-point set, geodesic method, extraction, alpha. "
                    "Writes a heatmap of retrieval accuracy over K x M and a table for the rest.",
    )
    _add_study_options(p)
    p.add_argument("--levels-grid", help="comma-separated K values (default 5,10,20,30,40)")
    p.add_argument("--lines-grid", help="comma-separated M values (default 8,18,36,54,72)")
    p.add_argument("--reference-sets", help="comma-separated from nose,eyes,three,five (default all)")
    p.add_argument("--geodesics", help="comma-separated geodesic methods to compare (default heat,dijkstra)")
    p.add_argument("--metric", help="distance for retrieval (default hausdorff; or a curve matcher, e.g. "
                                    "elastic_radial)")
    _add_match_options(p)
    p.set_defaults(run=_run_ablate)


def _run_ablate(args):
    from .ablation import AblationConfig, run_ablation, write_ablation

    options = _toml(args.config, "ablation")
    options["study"] = _study_options(args, {**_toml(args.config, "study"), **options.get("study", {})})
    for name in ("levels_grid", "lines_grid"):
        if getattr(args, name):
            options[name] = tuple(_int_list(getattr(args, name)))
    for name in ("reference_sets", "geodesics"):
        if getattr(args, name):
            options[name] = tuple(v.strip() for v in getattr(args, name).split(",") if v.strip())
    if args.metric:
        options["metric"] = args.metric
    config = AblationConfig.from_dict(options)
    result = run_ablation(config, progress=_progress_bars)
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


def _run_study(args):
    from .study import format_interval, run_study, write_study

    config = _study_config(args)
    start = time.perf_counter()
    result = run_study(config, progress=_progress_bars)
    written = write_study(result, args.out)
    print(f"{len(result.infos)} scans of {len(set(i.subject for i in result.infos))} subjects "
          f"({config.source}), {time.perf_counter() - start:.1f} s; wrote {len(written)} files to {args.out}")
    if result.split is not None:
        print(f"{len(result.split.gallery)} gallery scans, {len(result.split.probes)} probes (95% intervals)")
        print(f"{'metric':<20} {'rank-1':>22} {'VR@0.1%FAR':>22} {'EER':>22}")
        for name, m in result.measures.items():
            print(f"{name:<20} " + " ".join(format_interval(m, v, ci).rjust(22) for v, ci in
                                            (("rank1", "rank1_ci"), ("vr_far_0.001", "vr_ci"), ("eer", "eer_ci"))))
    else:
        print(f"{'metric':<20} {'wrong/retrieved':>15} {'rank-1':>7} {'mAP':>6} {'EER':>6}")
        for name, m in result.measures.items():
            print(f"{name:<20} {m['retrieval_errors']:>7d}/{m['retrieval_queries']:<7d} {m['rank1']:7.3f} "
                  f"{m['map']:6.3f} {m['eer']:6.3f}")
    if result.skipped:
        print(f"skipped {len(result.skipped)}: see report.md")
    if config.cache:
        c = result.cache
        print(f"cache: {c['hits']} hits, {c['misses']} misses, {c['corrupt']} corrupt entries recomputed, "
              f"{c['write_errors']} write errors")
    return 0


def _alpha(text: str):
    if text in ("boundary", "max"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'boundary', 'max' or a span in mm, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"an alpha span must be positive, got {text!r}")
    return value


def _add_describe(sub):
    from .descriptor import EXTRACTIONS, REPRESENTATIONS
    from .geodesics import METHODS

    p = sub.add_parser(
        "describe",
        help="compute the 3PRL points of a face",
        description="Pre-process a face (unless --no-preprocess), compute its three-polar potential, "
                    "level curves and radial curves, and write their intersection points (3PRL) "
                    "to an .npz file with arrays points (K, M, 3) and mask (K, M), and the whole curves the "
                    "curve matchers compare: radial_curves (M, T, 3), radial_mask, level_curves (K, T, 3), "
                    "level_closed.",
    )
    p.add_argument("mesh", type=Path, help="face mesh file (.obj .ply .off .stl .wrl)")
    p.add_argument("--landmarks", type=_landmarks_argument, required=True,
                   help="landmark file: three rows 'x y z' (optionally preceded by a name): "
                        "right eye outer corner, left eye outer corner, nose tip; or 'auto' to detect "
                        "them from the geometry (recorded in the .npz's metadata as detected)")
    p.add_argument("--raw", action="store_true",
                   help="the scan is raw: remove spikes and outliers, fill eye and brow holes, upsample a "
                        "coarse scan (PreprocessConfig.for_raw_scans)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output .npz")
    p.add_argument("--levels", type=int, default=20, help="K, number of level curves (default 20)")
    p.add_argument("--lines", type=int, default=36, help="M, number of radial curves (default 36)")
    p.add_argument("--geodesic", choices=METHODS, default="heat", help="geodesic method (default heat)")
    p.add_argument("--extract", choices=EXTRACTIONS, default="exact",
                   help="exact curves, or the paper's vertex bands (default exact)")
    p.add_argument("--alpha", type=_alpha, default="boundary",
                   help="last level: 'boundary' (lowest potential on the border, default), "
                        "'max' (the paper's), or a span in mm above the minimum")
    p.add_argument("--representation", choices=REPRESENTATIONS, default="3prl",
                   help="3prl (default), or a baseline: level curves alone, radial curves alone")
    p.add_argument("--unipolar", action="store_true",
                   help="levels of the nose-tip potential only (the unipolar baseline)")
    p.add_argument("--axis", choices=("reference", "surface"), default="reference",
                   help="axis of the radial half-planes: normal of the reference-point triangle (default) "
                        "or the surface normal at C_e (better for --unipolar)")
    p.add_argument("--eps", type=float, help="level band half-width (default 2 x mean edge length)")
    p.add_argument("--eps-p", type=float, help="radial band half-width (default the mean edge length)")
    p.add_argument("--no-preprocess", action="store_true", help="use the mesh as it is")
    p.add_argument("--target-vertices", type=int, help="remesh to this many vertices first")
    p.add_argument("--figure", type=Path, help="also draw the face, curves and points (.png or .svg)")
    p.set_defaults(run=_run_describe)


def _run_describe(args):
    from .descriptor import DescriptorConfig, describe_stages
    from .descriptor import _descriptor_from_stages as descriptor_from_stages
    from .io import read_landmarks, read_mesh

    start = time.perf_counter()
    config = DescriptorConfig(
        levels=args.levels, lines=args.lines, geodesic=args.geodesic, extract=args.extract,
        alpha=args.alpha, representation=args.representation, eps=args.eps, eps_p=args.eps_p, axis=args.axis,
        reference=("nose_tip",) if args.unipolar else DescriptorConfig().reference,
    )
    if args.figure is not None and args.figure.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ValueError(f"{args.figure}: --figure must end in .png, .svg or .pdf")
    from .preprocess import PreprocessConfig, preprocess

    if args.no_preprocess and args.raw:
        raise ValueError("--raw cleans the scan in pre-processing: it cannot go with --no-preprocess")
    clean = PreprocessConfig.for_raw_scans() if args.raw else PreprocessConfig()
    mesh = read_mesh(args.mesh)
    detected = None
    if args.landmarks == "auto":
        from .landmarks import with_detected_landmarks

        mesh, detected = with_detected_landmarks(mesh, clean=PreprocessConfig.for_raw_scans())
        print(f"{args.mesh}: landmarks detected, {detected.summary()}")
    else:
        mesh = mesh.with_landmarks(read_landmarks(args.landmarks, mesh=mesh))
    if not args.no_preprocess:
        mesh = preprocess(mesh, clean, target_vertices=args.target_vertices).mesh
    stages = describe_stages(mesh, config)
    descriptor = descriptor_from_stages(stages)
    if detected is not None:
        descriptor = dataclasses.replace(descriptor, meta={**descriptor.meta, "landmarks": detected.record()})
    if args.figure is not None:
        from .viz import plot_description, save_figure

        fig = plot_description(stages, descriptor, title=f"{args.mesh.name}: K={config.levels}, M={config.lines}")
        save_figure(fig, args.figure)
    descriptor.save(args.output)
    print(f"{args.output}: {descriptor.n_found} points found, {descriptor.n_missing} missing "
          f"(K={config.levels} x M={config.lines}) in {time.perf_counter() - start:.2f} s")
    return 0


def _landmarks_argument(value: str):
    """``--landmarks``: a landmark file, or ``auto`` to detect the points."""
    return "auto" if value == "auto" else Path(value)


def _add_landmarks(sub):
    p = sub.add_parser(
        "landmarks",
        help="find the eye corners and the nose tip of a face from its geometry",
        description="Detect the three reference points (right eye outer corner, left eye outer corner, nose "
                    "tip) of a face scan in any pose by fitting the built-in average face, and write them as a "
                    "landmark file ('name x y z' rows) that --landmarks reads.  A mesh with no face, two faces, "
                    "or a face too incomplete to trust is refused with the reason.",
    )
    p.add_argument("mesh", type=Path, help="face mesh file (.obj .ply .off .stl .wrl), in millimetres")
    p.add_argument("-o", "--output", type=Path, required=True, help="output landmark file (.txt)")
    p.add_argument("--figure", type=Path, help="also draw the face and the points found (.png, .svg or .pdf)")
    p.add_argument("--min-confidence", type=float, help="refuse detections below this confidence (default 0.5)")
    p.set_defaults(run=_run_landmarks)


def _run_landmarks(args):
    from .io import read_mesh, write_landmarks
    from .landmarks import DetectConfig, with_detected_landmarks

    start = time.perf_counter()
    if args.figure is not None and args.figure.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ValueError(f"{args.figure}: --figure must end in .png, .svg or .pdf")
    config = DetectConfig() if args.min_confidence is None else DetectConfig(min_confidence=args.min_confidence)
    mesh, found = with_detected_landmarks(read_mesh(args.mesh), config)
    write_landmarks(args.output, found.points)
    if args.figure is not None:
        from .viz import plot_mesh, save_figure

        shown = FaceMesh(mesh.V, mesh.F, found.points, mesh.name)
        save_figure(plot_mesh(shown, title=f"{args.mesh.name}: confidence {found.confidence:.2f}"), args.figure)
    print(f"{args.mesh}: {found.summary()}")
    print(f"wrote {args.output} in {time.perf_counter() - start:.2f} s")
    return 0


def _add_preprocess(sub):
    p = sub.add_parser(
        "preprocess",
        help="clean, fill holes and remesh a face scan",
        description="Pre-process a face scan as the paper does: clean it, keep the face's "
                    "component, close small holes and remesh it to a target vertex count.",
    )
    p.add_argument("mesh", type=Path, help="input mesh file")
    p.add_argument("-o", "--output", type=Path, required=True, help="output mesh file")
    p.add_argument("--landmarks", type=Path, help="landmark file (right eye outer, left eye outer, nose tip)")
    p.add_argument("--landmarks-out", type=Path, help="write the carried-over landmarks here")
    p.add_argument("--target-vertices", type=int, help="remesh to this many vertices (within 5%%)")
    p.add_argument("--target-edge-length", type=float, help="remesh to this edge length")
    p.add_argument("--close-holes", type=int, default=30,
                   help="close holes of up to this many boundary edges (default 30; 0 keeps every hole)")
    p.add_argument("--crop-radius", type=float, help="keep the surface within this radius of the nose tip")
    p.add_argument("--crop-metric", choices=("geodesic", "euclidean"), default="geodesic")
    p.set_defaults(run=_run_preprocess)


def _run_preprocess(args):
    from .io import read_landmarks, read_mesh, write_landmarks, write_mesh
    from .preprocess import PreprocessConfig, preprocess

    start = time.perf_counter()
    mesh = read_mesh(args.mesh)
    if args.landmarks:
        mesh = mesh.with_landmarks(read_landmarks(args.landmarks, mesh=mesh))
    remesh = args.target_vertices is not None or args.target_edge_length is not None
    config = PreprocessConfig(
        close_holes=args.close_holes or None, remesh=remesh, target_vertices=args.target_vertices,
        target_edge_length=args.target_edge_length, crop_radius=args.crop_radius,
        crop_metric=args.crop_metric,
    )
    result = preprocess(mesh, config)
    write_mesh(args.output, result.mesh)
    if args.landmarks_out:
        write_landmarks(args.landmarks_out, result.mesh.landmarks)
    print(result.summary())
    print(f"wrote {args.output} ({result.mesh.n_vertices} vertices, {result.mesh.n_faces} faces) "
          f"in {time.perf_counter() - start:.2f} s")
    return 0


#: Errors a user can act on: reported as one line. Anything else is a bug and keeps its traceback.
_USER_ERRORS = (TprlError, ValueError, TypeError, KeyError, OSError)


def _message(exc) -> str:
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.run(args)
    except _USER_ERRORS as exc:
        if args.verbose >= 2:  # -vv: the full traceback, for debugging
            raise
        print(f"tprl: error: {_message(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
