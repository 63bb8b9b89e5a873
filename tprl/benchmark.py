"""The recognition benchmark: identification and verification over datasets, metrics and seeds, with intervals.

A benchmark is a suite of *runs*.  Each run is a study under the
identification protocol (:class:`~tprl.study.StudyConfig` with
``protocol="identification"``): a gallery of one neutral scan per subject,
probes of every other selected scan, gallery x probe distances for every
metric.  A run is repeated for each seed (each seed a new generated
population), and its measures are reported per seed and pooled over the seeds
(:func:`tprl.evaluation.pooled_recognition_measures`: every probe identified
in its own population's gallery, intervals by a bootstrap over the probe
subjects of every population together).

The suite is a TOML file (``experiments/configs/benchmark_*.toml``)::

    [benchmark]
    seeds = [0, 1, 2]

    [benchmark.study]          # options every run shares (StudyConfig options by flat key)
    subjects = 100
    intensity = [2, 4]
    metrics = ["hausdorff", "indexed", "baseline_mesh_icp"]

    [[benchmark.runs]]
    name = "synthetic"         # each run: a name, then study options of its own
    source = "synthetic"

    [[benchmark.runs]]
    name = "synthetic, paper-literal"
    source = "synthetic"
    preset = "paper_literal.toml"   # the method options of that file's [study] table

A run's options are laid over its preset's method options (:data:`METHOD_OPTIONS`),
over the shared ``[benchmark.study]`` table, over the study defaults.  Options
are given by flat key (:data:`tprl.study.STUDY_OPTIONS`) or in nested tables
(``[benchmark.study.descriptor]``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from . import __version__
from .config.matching import WEIGHT_NAMES
from .config.normalization import unnormalized_name
from .errors import ConfigError, TprlError
from .evaluation import paired_differences, pooled_recognition_measures
from .study import (RECOGNITION_COLUMNS, STUDY_OPTIONS, StudyConfig, flat_study_options, format_interval,
                    not_measurable_notes, recognition_figures, recognition_table, run_study)

__all__ = ["METHOD_OPTIONS", "BenchmarkRun", "BenchmarkConfig", "BenchmarkResult", "load_benchmark_config",
           "run_benchmark", "report_markdown", "write_benchmark"]

log = logging.getLogger("tprl.benchmark")

#: The study options that say how faces are pre-processed, described and compared (what a preset sets):
#: every option of the study's nested configs, ``raw``, and the choice of metrics; as opposed to which
#: faces and how the run is executed.
METHOD_OPTIONS = (*(key for key, o in STUDY_OPTIONS.items() if o.section is not None),
                  "raw", "mesh_icp_points", "baselines", "metrics")

#: Sources whose scans do not depend on the seed (read from files).
_FILE_SOURCES = ("bu3dfe", "bosphorus", "manifest")


@dataclass(frozen=True)
class BenchmarkRun:
    """One line of the benchmark: a name and the study it runs (for each seed)."""

    name: str
    study: StudyConfig

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"a benchmark run needs a non-empty name, got {self.name!r}")
        if self.study.protocol != "identification":
            raise ConfigError(f"run {self.name!r}: the benchmark runs the identification protocol, "
                              f"not {self.study.protocol!r}")


@dataclass(frozen=True)
class BenchmarkConfig:
    """The suite: runs and the seeds each run is repeated with.

    Parameters
    ----------
    runs : tuple of BenchmarkRun
    seeds : tuple of int
        Each seed generates a new population (for the built-in and Surrey
        sources); a source read from files takes one seed only.
    reference : str, optional
        A metric (e.g. ``"baseline_mesh_icp"``), taken from the first run that
        computes it: every other run and metric on the same probes is compared
        with it by paired bootstrap differences (:func:`tprl.evaluation.paired_differences`).
    """

    runs: tuple
    seeds: tuple = (0,)
    reference: str | None = None

    def __post_init__(self):
        runs = tuple(self.runs)
        if not runs:
            raise ConfigError("a benchmark needs at least one run ([[benchmark.runs]])")
        names = [r.name for r in runs]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ConfigError(f"two benchmark runs are named {twice[0]!r}: give each run its own name")
        seeds = tuple(self.seeds)
        if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
            raise ConfigError(f"seeds must be one or more non-negative integers, got {self.seeds!r}")
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"seeds {list(seeds)} repeat a seed: it would count the same population twice")
        for run in runs:
            if run.study.source in _FILE_SOURCES and len(seeds) > 1:
                raise ConfigError(f"run {run.name!r}: source {run.study.source!r} is read from files, so every "
                                  f"seed gives the same scans; give one seed (got {list(seeds)})")
        object.__setattr__(self, "runs", runs)
        object.__setattr__(self, "seeds", seeds)
        if self.reference is not None and not any(self.reference in r.study.measured_names() for r in runs):
            raise ConfigError(f"reference metric {self.reference!r} is computed by no run")

    def select(self, names) -> "BenchmarkConfig":
        """The same suite with only the runs ``names`` (in the suite's order).

        The reference metric is kept if one of those runs computes it.

        Raises
        ------
        ValueError
            If a name is not a run of the suite.
        """
        known = [r.name for r in self.runs]
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ConfigError(f"no benchmark run named {unknown[0]!r} (runs: {', '.join(map(repr, known))})")
        runs = tuple(r for r in self.runs if r.name in set(names))
        reference = self.reference if any(self.reference in r.study.measured_names() for r in runs) else None
        return dataclasses.replace(self, runs=runs, reference=reference)

    def studies(self):
        """``(run, seed, StudyConfig)`` for every run and seed, in order."""
        for run in self.runs:
            for seed in self.seeds:
                yield run, seed, dataclasses.replace(run.study, seed=seed)

    def to_dict(self) -> dict:
        return {"seeds": list(self.seeds), "reference": self.reference,
                "runs": [{"name": r.name, "study": r.study.to_dict()} for r in self.runs]}

    @classmethod
    def from_dict(cls, data: dict, *, base_dir=None, overrides: dict | None = None) -> "BenchmarkConfig":
        """A config from the ``[benchmark]`` table of a suite file.

        ``base_dir`` resolves relative ``preset`` paths; ``overrides`` (study
        options, e.g. from the command line: ``jobs``, ``cache_dir``) are
        laid over every run.
        """
        data = dict(data)
        unknown = sorted(set(data) - {"seeds", "study", "runs", "reference"})
        if unknown:
            raise ConfigError(f"unknown benchmark option {unknown[0]!r} (known: reference, runs, seeds, study)")
        shared = flat_study_options(data.get("study", {}))
        entries = data.get("runs", [])
        if not isinstance(entries, list) or not all(isinstance(e, Mapping) for e in entries):
            raise ConfigError(f"runs must be a list of tables ([[benchmark.runs]]), got {entries!r}")
        runs = []
        for k, entry in enumerate(entries):
            entry = dict(entry)
            name = entry.pop("name", None)
            if name is None:
                raise ConfigError(f"benchmark run {k + 1} has no name")
            preset = entry.pop("preset", None)
            method = _preset_options(preset, base_dir, name) if preset is not None else {}
            try:
                options = {**shared, **method, **flat_study_options(entry), **flat_study_options(overrides or {}),
                           "protocol": "identification"}
                study = StudyConfig.from_dict(options)
            except ConfigError as exc:
                raise ConfigError(f"benchmark run {name!r}: {exc}") from None
            runs.append(BenchmarkRun(str(name), study))
        seeds = data.get("seeds", (0,))
        if not isinstance(seeds, (list, tuple)):
            raise ConfigError(f"seeds must be a list of integers, got {seeds!r}")
        return cls(tuple(runs), tuple(seeds), data.get("reference"))


def _preset_options(preset, base_dir, name) -> dict:
    import tomllib

    path = Path(preset)
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    try:
        table = tomllib.loads(path.read_text()).get("study", {})
    except FileNotFoundError:
        raise ConfigError(f"benchmark run {name!r}: preset {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"benchmark run {name!r}: preset {path} is not valid TOML ({exc})") from None
    try:
        options = flat_study_options(table)
    except ConfigError as exc:
        raise ConfigError(f"benchmark run {name!r}: preset {path}: {exc}") from None
    return {k: v for k, v in options.items() if k in METHOD_OPTIONS}


def load_benchmark_config(path, *, overrides: dict | None = None) -> BenchmarkConfig:
    """The suite in the ``[benchmark]`` table of the TOML file ``path``."""
    import tomllib

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    if "benchmark" not in data:
        raise ConfigError(f"{path}: no [benchmark] table")
    try:
        return BenchmarkConfig.from_dict(data["benchmark"], base_dir=path.parent, overrides=overrides)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


@dataclass(frozen=True, eq=False)
class BenchmarkResult:
    """What :func:`run_benchmark` measured.

    Attributes
    ----------
    config : BenchmarkConfig
    per_seed : dict
        ``{run name: {seed: {metric: RecognitionMeasures}}}``.
    pooled : dict
        ``{run name: {metric: RecognitionMeasures}}``, over the seeds.
    studies : dict
        ``{run name: {seed: report dict}}``: sizes, gallery notes, skipped
        scans, seconds, cache counts and distance pairs cached and computed
        of each study (not its matrices).
    seconds : float
    differences : dict
        ``{"run / metric": {measure: {"difference", "ci"}}}``: each against
        ``config.reference`` on the same probes, pooled over the seeds.
    normalization : dict
        ``{"run / metric+norm": {measure: {"difference", "ci"}}}``: each score
        normalization against the same metric unnormalized, in its run (the
        same probes), pooled over the seeds.
    """

    config: BenchmarkConfig
    per_seed: dict
    pooled: dict
    studies: dict
    seconds: float
    differences: dict = dataclasses.field(default_factory=dict)
    normalization: dict = dataclasses.field(default_factory=dict)

    def report(self) -> dict:
        """The content of ``report.json``."""
        runs = {}
        for run in self.config.runs:
            runs[run.name] = {
                "study": {k: v for k, v in run.study.to_dict().items() if k != "seed"},
                "metrics": {m: r.to_dict() for m, r in self.pooled[run.name].items()},
                "per_seed": {str(s): {m: r.to_dict() for m, r in per.items()}
                             for s, per in self.per_seed[run.name].items()},
                "studies": {str(s): info for s, info in self.studies[run.name].items()},
            }
        return {"tprl_version": __version__, "config": self.config.to_dict(), "runs": runs,
                "differences": {"reference": self.config.reference, "against": self.differences},
                "normalization": self.normalization, "seconds": self.seconds}

    def table(self) -> str:
        """The printed table: run x metric -> rank-1, VR@0.01%FAR, VR@0.1%FAR, VR@1%FAR, EER with their intervals.

        The columns are :data:`tprl.study.RECOGNITION_COLUMNS`; a note under the table for each ``n/a`` VR.
        """
        lines = [f"{'run':<28} {'metric':<20} " + " ".join(f"{f'{name} [95% CI]':>22}"
                                                             for name, _, _ in RECOGNITION_COLUMNS)]
        notes = []
        for run in self.config.runs:
            measures = {metric: r.to_dict() for metric, r in self.pooled[run.name].items()}
            for metric, d in measures.items():
                cells = [format_interval(d, value, ci).rjust(22) for _, value, ci in RECOGNITION_COLUMNS]
                lines.append(f"{run.name:<28} {metric:<20} {' '.join(cells)}")
            notes += [f"{run.name}: {note}" for note in not_measurable_notes(measures)]
        return "\n".join(lines + notes)


def run_benchmark(config: BenchmarkConfig, *, progress: Callable | None = None,
                  announce: Callable[[str], None] | None = None) -> BenchmarkResult:
    """Run every study of the suite and pool each run's measures over the seeds.

    Parameters
    ----------
    config : BenchmarkConfig
    progress : callable, optional
        A progress-bar factory, passed to each study (none by default).
    announce : callable (str) -> None, optional
        Called with a line before each study (the CLI prints it).

    Raises
    ------
    TprlError
        A run's weights file does not exist (before anything is computed); as
        :func:`~tprl.study.run_study`, with the run and seed named.
    """
    if not isinstance(config, BenchmarkConfig):
        raise TypeError(f"config must be a BenchmarkConfig, got {type(config).__name__}")
    for run in config.runs:  # before anything is computed: a missing file would stop the suite half-way
        weights = run.study.weights
        if weights is not None and weights not in WEIGHT_NAMES and not Path(weights).is_file():
            raise TprlError(f"benchmark run {run.name!r}: weights file {weights} does not exist "
                            f"(fit it first with tprl fit-weights)")
    start = time.perf_counter()
    per_seed = {run.name: {} for run in config.runs}
    blocks = {run.name: {} for run in config.runs}
    studies = {run.name: {} for run in config.runs}
    scans = {run.name: [] for run in config.runs}  # per seed: the gallery's and the probes' scan labels
    for run, seed, study in config.studies():
        if announce is not None:
            announce(f"{run.name}, seed {seed}")
        try:
            result = run_study(study, **({} if progress is None else {"progress": progress}))
        except TprlError as exc:
            raise TprlError(f"benchmark run {run.name!r}, seed {seed}: {exc}") from exc
        per_seed[run.name][seed] = result.recognition
        split = result.split
        subjects = [i.subject for i in result.infos]
        for metric in result.matrices:
            blocks[run.name].setdefault(metric, []).append(dict(
                D=result.matrices[metric].values,
                gallery_subjects=[f"{seed}:{subjects[i]}" for i in split.gallery],
                probe_subjects=[f"{seed}:{subjects[j]}" for j in split.probes],
                probe_expressions=[result.infos[j].expression for j in split.probes],
                probe_intensities=[result.infos[j].intensity for j in split.probes]))
        scans[run.name].append(([_scan_label(result.infos[i]) for i in split.gallery],
                                [_scan_label(result.infos[j]) for j in split.probes]))
        report = result.report()
        studies[run.name][seed] = {k: report[k] for k in ("n_scans", "notes", "skipped", "seconds", "cache",
                                                          "cache_totals", "pairs", "cohort") if k in report}
        studies[run.name][seed]["n_gallery"] = len(split.gallery)
        studies[run.name][seed]["n_probes"] = len(split.probes)
        log.info("%s, seed %d: %d scans in %.1f s", run.name, seed, len(result.infos),
                 sum(result.seconds.values()))
    pooled = {}
    for run in config.runs:
        pooled[run.name] = {metric: pooled_recognition_measures(
            parts, n_resamples=run.study.bootstrap_resamples, seed=min(config.seeds))
            for metric, parts in blocks[run.name].items()}
    differences = _differences(config, blocks, scans)
    return BenchmarkResult(config, per_seed, pooled, studies, time.perf_counter() - start, differences,
                           _normalization_gains(config, blocks))


def _scan_label(info) -> str:
    """Subject, expression and intensity: what pairs a scan across runs (its source differs with artifacts)."""
    return f"{info.subject}_{info.expression}{info.intensity}"


def _same_probes(parts_a, parts_b) -> bool:
    return len(parts_a) == len(parts_b) and all(
        list(a[k]) == list(b[k]) for a, b in zip(parts_a, parts_b) for k in ("gallery_subjects", "probe_subjects"))


def _restrict(part: dict, columns: list) -> dict:
    """``part`` with only the probes at ``columns`` (the columns of ``D`` and every per-probe list)."""
    n = np.shape(part["D"])[1]
    out = {k: [v[j] for j in columns] if k.startswith("probe_") and len(v) == n else v for k, v in part.items()}
    out["D"] = np.asarray(part["D"])[:, columns]
    return out


def _common_probes(parts_a, scans_a, parts_b, scans_b):
    """Both sets of parts restricted to the probes they share, or ``None`` if they cannot be paired.

    Runs of one suite differ in probes when scans were skipped (``skip_bad``)
    in one and not the other.  They are paired on the scans both kept, when
    every population has the same gallery in both and its scan labels
    (``scans_*``: per population, the gallery's and the probes' labels) name
    one scan each.
    """
    if not len(parts_a) == len(scans_a) == len(parts_b) == len(scans_b):
        return None
    out_a, out_b = [], []
    for a, (gallery_a, probes_a), b, (gallery_b, probes_b) in zip(parts_a, scans_a, parts_b, scans_b):
        if gallery_a != gallery_b or len(set(probes_a)) != len(probes_a) or len(set(probes_b)) != len(probes_b):
            return None
        where = {label: j for j, label in enumerate(probes_b)}
        shared = [j for j, label in enumerate(probes_a) if label in where]
        if not shared:
            return None
        out_a.append(_restrict(a, shared))
        out_b.append(_restrict(b, [where[probes_a[j]] for j in shared]))
    return out_a, out_b


def _differences(config: BenchmarkConfig, blocks, scans) -> dict:
    """Every (run, metric) against the reference metric, paired on the probes both have."""
    if config.reference is None:
        return {}
    home = next(r for r in config.runs if config.reference in blocks[r.name])
    reference = blocks[home.name][config.reference]
    out = {}
    for run in config.runs:
        for metric, parts in blocks[run.name].items():
            if (run.name, metric) == (home.name, config.reference):
                continue
            common = _common_probes(parts, scans[run.name], reference, scans[home.name])
            if common is not None:
                parts, against = common
            elif _same_probes(parts, reference):
                against = reference
            else:
                log.info("%s / %s: other probes than the reference's, not compared", run.name, metric)
                continue
            d = paired_differences(parts, against, n_resamples=run.study.bootstrap_resamples, seed=min(config.seeds))
            d["probes"] = sum(np.shape(part["D"])[1] for part in parts)
            out[f"{run.name} / {metric}"] = d
    return out


def _normalization_gains(config: BenchmarkConfig, blocks) -> dict:
    """Every normalized metric (``m+norm``) against ``m`` of its run: the same probes, paired."""
    out = {}
    for run in config.runs:
        for metric, parts in blocks[run.name].items():
            base = unnormalized_name(metric)
            if base in blocks[run.name]:
                d = paired_differences(parts, blocks[run.name][base], n_resamples=run.study.bootstrap_resamples,
                                       seed=min(config.seeds))
                d["probes"] = sum(np.shape(part["D"])[1] for part in parts)
                out[f"{run.name} / {metric}"] = d
    return out


def _differences_table(differences: dict) -> list:
    """Markdown rows of paired differences, one per label and measure of :data:`~tprl.study.RECOGNITION_COLUMNS`.

    **Bold** where the interval excludes 0; ``n/a`` where a VR is not measurable, with a note under the table.
    """
    lines = ["| run / metric | probes | " + " | ".join(name for name, _, _ in RECOGNITION_COLUMNS) + " |",
             "| --- | ---: |" + " --- |" * len(RECOGNITION_COLUMNS)]
    unmeasured = False
    for label, d in differences.items():
        cells = []
        for _, key, _ in RECOGNITION_COLUMNS:
            if d[key]["difference"] is None:
                cells.append("n/a")
                unmeasured = True
                continue
            x, (lo, hi) = d[key]["difference"], d[key]["ci"]
            cell = f"{x:+.3f} [{lo:+.3f}, {hi:+.3f}]"
            cells.append(f"**{cell}**" if lo > 0 or hi < 0 else cell)
        lines.append(f"| {label} | {d.get('probes', '')} | " + " | ".join(cells) + " |")
    if unmeasured:
        lines += ["", "n/a: a VR at a FAR with fewer than 1/FAR impostor comparisons on these probes is not "
                      "measurable (see the notes under each run's table)."]
    return lines


def report_markdown(report: dict) -> str:
    """``report.md`` from the content of ``report.json`` (:meth:`BenchmarkResult.report`).

    Per run: the pooled measures of every metric with their intervals (rank-1,
    VR at 0.01%, 0.1% and 1% FAR, EER; ``n/a`` with a note for a VR that is not
    measurable), rank-1 per seed, rank-1 per intensity and per expression with
    intervals, and the gallery notes and skipped scans of each seed; then the
    paired differences to the reference metric, in the same columns.
    """
    seeds = report["config"]["seeds"]
    lines = ["# tprl recognition benchmark", "",
             f"Seeds {', '.join(map(str, seeds))}; measures pooled over the seeds (each probe against its own "
             f"population's gallery). Intervals: 95%, percentile bootstrap over the probe subjects (of every "
             f"population together); tprl {report['tprl_version']}; {report['seconds']:.0f} s.", ""]
    for name, run in report["runs"].items():
        s = run["study"]
        d, pre = s["descriptor"], s["preprocess"]
        intensity = s["intensity"] if isinstance(s["intensity"], int) else ", ".join(map(str, s["intensity"]))
        sizes = run["studies"]
        lines += [f"## {name}", "",
                  f"Source `{s['source']}`, {s['subjects']} subjects (+{s['distractors']} distractors), expressions "
                  f"{', '.join(s['expressions'])}, intensity {intensity}; {d['geodesic']} geodesics, {d['extract']} "
                  f"extraction, alpha={d['alpha']}, K={d['levels']}, M={d['lines']}, {pre['target_vertices']} "
                  f"vertices. " + "; ".join(f"seed {seed}: {v['n_gallery']} gallery x {v['n_probes']} probes"
                                          for seed, v in sizes.items()) + ".", ""]
        lines += recognition_table(run["metrics"])
        if len(seeds) > 1:
            lines += ["", "Rank-1 per seed:", "", "| metric | " + " | ".join(f"seed {s}" for s in seeds) + " |",
                      "| --- |" + " ---: |" * len(seeds)]
            for metric in run["metrics"]:
                lines.append(f"| {metric} | " + " | ".join(
                    f"{run['per_seed'][str(s)][metric]['rank1']:.3f}" for s in seeds) + " |")
        for what in ("per_intensity", "per_expression"):
            keys = list(dict.fromkeys(k for m in run["metrics"].values() for k in m[what]))
            if not keys:
                continue
            lines += ["", f"Rank-1 {what.replace('_', ' ')} [95% CI]:", "",
                      "| metric | " + " | ".join(keys) + " |", "| --- |" + " --- |" * len(keys)]
            for metric, m in run["metrics"].items():
                lines.append(f"| {metric} | " + " | ".join(
                    format_interval(m[what][k], "rank1", "rank1_ci") if k in m[what] else "-" for k in keys) + " |")
        for seed, v in sizes.items():
            for note in v.get("notes", []):
                lines.append(f"- seed {seed}: {note}")
            for item in v.get("skipped", []):
                lines.append(f"- seed {seed}: skipped {item['item']}: {item['reason']}")
        lines.append("")
    against = report.get("differences", {}).get("against", {})
    if against:
        reference = report["differences"]["reference"]
        lines += [f"## Paired differences to {reference}", "",
                  f"Each metric minus `{reference}` on the same probes (those both runs kept, when one skipped "
                  f"scans), with the 95% interval of the difference (paired bootstrap over subjects); **bold** "
                  f"where the interval excludes 0.", "",
                  ] + _differences_table(against) + [""]
    gains = report.get("normalization", {})
    if gains:
        lines += ["## Score normalization against none", "",
                  "Each normalized metric (`metric+norm`, normalized by its run's cohort of training faces) minus "
                  "the same metric unnormalized, on the same probes (paired bootstrap over subjects, 95%); "
                  "**bold** where the interval excludes 0.", ""] + _differences_table(gains) + [""]
    return "\n".join(lines)


def write_benchmark(result: BenchmarkResult, out_dir, *, figures: bool = True) -> list:
    """Write ``config.json``, ``report.md``, ``cmc.png``, ``roc.png``, ``det.png``, ``rank1_breakdown.png``,
    ``report.json`` (last).

    Everything is staged and moved into place at the end, so an interrupted
    run leaves no half-written report.
    """
    from .io import staged_folder

    with staged_folder(out_dir) as stage:
        stage.path("config.json").write_text(json.dumps(result.config.to_dict(), indent=2) + "\n")
        if figures:
            from .viz import save_figure

            labelled = {f"{run.name} / {metric}": r for run in result.config.runs
                        for metric, r in result.pooled[run.name].items()}
            for name, figure in recognition_figures(labelled).items():
                save_figure(figure, stage.path(name))
        report = result.report()
        stage.path("report.md").write_text(report_markdown(report))
        stage.path("report.json").write_text(json.dumps(report, indent=2) + "\n")
    return stage.written
