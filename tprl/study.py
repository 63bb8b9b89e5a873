"""The paper's study: describe a set of faces, compare every pair, measure retrieval.

:func:`run_study` takes a :class:`StudyConfig` (which faces, how to describe
them), pre-processes and describes every scan, computes one distance matrix
per metric and baseline, and the retrieval and recognition measures of each
(:mod:`tprl.retrieval`).  :func:`write_study` writes the results to a folder.

Metrics and baselines, each a key of ``report.json``'s ``"metrics"``:

``hausdorff``
    The paper's: 3PRL points, ICP + Hausdorff (mm).
``indexed``
    3PRL points, closed-form alignment of corresponding (k, j) points + RMS (mm).
``hausdorff_normalized``
    The paper's normalized distance: the same, divided by the diagonal of the
    bounding box of the two aligned sets (in [0, 1]).
``baseline_mesh_icp``
    What one would do without 3PRL: ICP + Hausdorff on the whole pre-processed
    surface (every vertex), starting from the same radial frames.
``baseline_region_icp``
    The region-based idea of Mian et al. (TPAMI 2007): ICP + Hausdorff on the
    nose and eyes-forehead regions only, the parts expressions deform least
    (:mod:`tprl.regions`).
``baseline_unipolar``
    The unipolar representation (levels of the nose-tip potential, radial
    curves around the nose tip with the surface-normal axis), ICP + Hausdorff.
``baseline_levels`` / ``baseline_radial``
    The level curves alone / the radial curves alone, sampled as point sets, ICP + Hausdorff.

With the cache on, the distance pairs are cached (:meth:`tprl.cache.Cache.pair_values`):
each pair under the two scans' 3PRL descriptor keys (every item a metric compares is
made from the scan's pre-processed mesh and the study's descriptor config, both in
that key) and a metric key, so a re-run computes no pair and a study on more scans
only the pairs with a new one.  The metric key holds what changes a pair's value:

- the ICP metrics and baselines: the representation compared, and the metric with its
  options (``mesh_icp_points``); the ICP and Hausdorff settings are constants of the
  code, in every key's fingerprint;
- ``elastic_radial``, ``elastic_levels``: their per-curve distances, under the elastic
  options (:func:`~tprl.matching.elastic_cache_options`); curve quality, weights and
  the combination apply to them afterwards, so changing those computes nothing;
- ``indexed_weighted`` (and a fusion's own ``indexed`` component): the cell weights.

``fusion_learned`` reads the per-curve distances of both families and the
``indexed_weighted`` pairs from the same entries, and applies its model after.

Two things depend on more than the pair and are recomputed every run: the ``indexed``
matrix (closed form for all pairs at once, whose rounding depends on its blocks, about
1e-12 mm; seconds for thousands of scans) and the ``fusion`` (normalized by the
distances of the whole matrix; its components' pairs are cached).  Every value is the
one a run without the cache computes, bit for bit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import __version__
from .config.normalization import normalized_name
from .config.study import (GALLERY_FALLBACKS, GENERATED_SUBJECTS, METRIC_NAMES, PROTOCOLS, SOURCES, STUDY_OPTIONS,
                           StudyConfig, flat_study_options)
from .descriptor import (describe_stages, descriptor_from_stages, landmark_solver, reference_potentials,
                         solver_landmarks)
from .distances import DistanceMatrix, canonical_points, default_icp_backend, hausdorff_icp
from .evaluation import VERIFICATION_FARS, impostor_comparisons_needed, recognition_measures, vr_key
from .pairwise import cross_indexed_matrix, cross_matrix, indexed_matrix, pairwise_matrix
from .errors import ConfigError, TprlError
from .matching import (CURVE_METRICS, curve_distances, elastic_cache_options, fuse_matrices, fusion_statistics,
                       learned_fusion, match_matrix, resolve_weights, weighted_indexed)
from .cache import (CacheStats, PairCounts, descriptor_key, file_key, key, mesh_key, open_cache, potentials_key,
                    preprocess_key)
from .landmarks import DETECTOR_REVISION, with_detected_landmarks
from .normalization import normalize_scores
from .preprocess import preprocess
from .retrieval import RetrievalResult, paper_retrieval, retrieval_measures
from .data.scan import EXPRESSIONS, FaceDataset

__all__ = ["SOURCES", "PROTOCOLS", "GALLERY_FALLBACKS", "METRIC_NAMES", "STUDY_OPTIONS", "StudyConfig",
           "StudyResult", "flat_study_options", "IdentificationSplit", "identification_split", "load_source",
           "each_scan", "run_study", "write_study", "recognition_table", "recognition_figures", "format_interval",
           "RECOGNITION_COLUMNS", "vr_label", "not_measurable_notes", "fit_population_weights"]

log = logging.getLogger("tprl.study")

#: Fig. 4 shows at most this many queries and ranks (all of the paper's protocol: 6 queries of 4);
#: report.json and report.md list every retrieval.
FIG4_QUERIES, FIG4_RANKS = 6, 8


def load_source(config: StudyConfig) -> FaceDataset:
    """The dataset the config names, with its selection applied.

    For the identification protocol the first ``subjects`` subjects give
    every selected scan, and the next ``distractors`` subjects their neutral
    scans only (the gallery's distractors).  Without ``subjects``, a generated
    population has :data:`GENERATED_SUBJECTS` and a database or manifest every
    subject it holds.
    """
    return _selected_source(config)[0]


def _selected_source(config: StudyConfig):
    """:func:`load_source`, and ``(scans, subjects)`` the source held before the selection."""
    wanted = config.subjects
    if config.source == "synthetic":
        from .data.synthetic import synthetic_population

        wanted = wanted or GENERATED_SUBJECTS
        data = synthetic_population(wanted + config.distractors, seed=config.seed, artifacts=_artifacts(config))
    elif config.source == "sfm":
        from .data.sfm import sfm_population

        wanted = wanted or GENERATED_SUBJECTS
        data = sfm_population(wanted + config.distractors, sfm_dir=config.data_dir, seed=config.seed,
                              artifacts=_artifacts(config))
    elif config.source == "bu3dfe":
        from .data.bu3dfe import bu3dfe_dataset

        data = bu3dfe_dataset(config.data_dir, skip_bad=config.skip_bad)
    elif config.source == "bosphorus":
        from .data.bosphorus import bosphorus_dataset

        data = bosphorus_dataset(config.data_dir, skip_bad=config.skip_bad)
    elif config.source == "frgc":
        from .data.frgc import frgc_dataset

        data = frgc_dataset(config.data_dir, skip_bad=config.skip_bad)
    else:
        from .data.manifest import manifest_dataset

        # a row that gives no intensity is one scan at the study's (first) intensity: always selected
        data = manifest_dataset(config.manifest, intensity=config.intensities[0], skip_bad=config.skip_bad)
    available = (len(data), len(data.subjects))
    subjects = (min(wanted, len(data.subjects)) if wanted else max(len(data.subjects) - config.distractors, 0)) \
        if data.subjects else None
    if config.protocol == "full":
        data = data.select(subjects=subjects)
    elif config.protocol == "paper":
        data = data.select(subjects=subjects, expressions=config.expressions, intensities=config.intensities)
    else:  # identification: the neutral scans are the gallery, whatever the expressions
        expressions = dict.fromkeys(("NE", *config.expressions))
        main = data.select(subjects=subjects, expressions=expressions, intensities=config.intensities)
        extra = data.subjects[subjects:subjects + config.distractors]
        if len(extra) < config.distractors:
            raise TprlError(f"{data.name}: {config.distractors} distractor subjects asked for, but the source has "
                            f"only {len(data.subjects)} subjects for {subjects} probe subjects")
        distractors = []
        for subject in extra:  # one gallery scan each: the first neutral, else (fallback "first") the first scan
            scans = [i for i in data.infos if i.subject == subject]
            neutral = [i for i in scans if i.expression == "NE"]
            distractors += neutral[:1] or (scans[:1] if config.gallery_fallback == "first" else [])
        data = data.subset([*main.infos, *distractors])
    if len(data) == 0:
        raise TprlError(f"{data.name}: the selection (subjects={config.subjects}, expressions="
                        f"{','.join(config.expressions)}, intensity={config.intensity}) holds no scan")
    log.info("%s: %d scans of %d subjects available, %d scans of %d subjects used", data.name, *available,
             len(data), len(data.subjects))
    return data, available


@dataclass(frozen=True)
class IdentificationSplit:
    """Which scans are the gallery and which the probes, and the choices made on the way.

    Attributes
    ----------
    gallery, probes : tuple of int
        Indices into the scans, in order.
    notes : tuple of str
        Subjects with no neutral scan (and what was done), probe subjects absent
        from the gallery (open-set misses).
    """

    gallery: tuple
    probes: tuple
    notes: tuple


def identification_split(infos, *, probe_subjects=None, fallback: str = "first") -> IdentificationSplit:
    """The identification protocol's gallery (each subject's first neutral scan) and probes (the others).

    Parameters
    ----------
    infos : sequence of ScanInfo
    probe_subjects : collection of str, optional
        The subjects whose other scans are probes; the rest are distractors
        (gallery only).  Default: every subject.
    fallback : {"first", "skip", "error"}
        A subject with no neutral scan: its first scan is its gallery scan,
        it has no gallery scan (its probes are open-set misses), or a TprlError.

    Raises
    ------
    TprlError
        No probe, no gallery scan, or (``fallback="error"``) a subject without a neutral scan.

    Examples
    --------
    >>> from tprl.data.scan import ScanInfo
    >>> infos = [ScanInfo("a", "NE", 0, "x"), ScanInfo("a", "HA", 4, "x"), ScanInfo("b", "SU", 2, "x")]
    >>> split = identification_split(infos)
    >>> split.gallery, split.probes
    ((0, 2), (1,))
    >>> split.notes
    ('subject b has no neutral scan: its first scan b_SU02 is its gallery scan',)
    """
    if fallback not in GALLERY_FALLBACKS:
        raise ConfigError(f"fallback must be one of {', '.join(GALLERY_FALLBACKS)}; got {fallback!r}")
    by_subject = {}
    for k, info in enumerate(infos):
        by_subject.setdefault(info.subject, []).append(k)
    probe_subjects = set(by_subject) if probe_subjects is None else set(probe_subjects)
    gallery, probes, notes = [], [], []
    for subject, scans in by_subject.items():
        neutral = [k for k in scans if infos[k].expression == "NE"]
        if neutral:
            chosen = neutral[0]
        elif fallback == "error":
            raise TprlError(f"subject {subject} has no neutral scan for the gallery "
                            f"(gallery_fallback='first' uses its first scan, 'skip' leaves it out)")
        elif fallback == "first":
            chosen = scans[0]
            notes.append(f"subject {subject} has no neutral scan: its first scan {infos[chosen].key} "
                         f"is its gallery scan")
        else:
            chosen = None
            notes.append(f"subject {subject} has no neutral scan: left out of the gallery, its "
                         f"{len(scans)} probes count as open-set misses")
        if chosen is not None:
            gallery.append(chosen)
        if subject in probe_subjects:
            probes.extend(k for k in scans if k != chosen)
    if not gallery:
        raise TprlError("no scan can be a gallery scan: nothing to identify against")
    if not probes:
        raise TprlError("no probe: every selected scan is a gallery scan (select expressions besides NE)")
    return IdentificationSplit(tuple(sorted(gallery)), tuple(sorted(probes)), tuple(notes))


@dataclass(frozen=True, eq=False)
class StudyResult:
    """What :func:`run_study` measured.

    Attributes
    ----------
    config : StudyConfig
    infos : tuple of ScanInfo
        The scans compared, in matrix order (grouped by subject).
    matrices : dict of str to DistanceMatrix
    measures : dict of str to dict
        Per metric: ``retrieval_errors``, ``retrieval_queries``, ``precision``,
        ``rank1``, ``map``, ``eer``.
    retrieval : dict of str to RetrievalResult
    skipped : list of (str, str)
        Scans (or files) left out, and why.
    meshes : list of FaceMesh
        The pre-processed faces (for thumbnails).
    descriptors : list of Descriptor
        The 3PRL descriptors.
    seconds : dict
    cache : dict
        What the cache did: hits, misses, corrupt entries, writes, write errors.
    split : IdentificationSplit or None
        The identification protocol's gallery and probes (rows and columns
        of its matrices); None for the retrieval protocols.
    recognition : dict of str to RecognitionMeasures
        Per metric, for the identification protocol (``measures`` holds their ``to_dict()``).
    notes : tuple of str
        How the curve matchers were weighted and the fusion normalized.
    available : (int, int) or None
        Scans and subjects the source held before the selection (None for a
        dataset given to :func:`run_study`).
    pairs : dict
        The distance pairs: ``"metrics"``, per metric, how many were read from
        the cache (``"cached"``) and ``"computed"``; ``"entries"``, what the
        cache did with its row entries (hits, misses, corrupt, writes, write
        errors), or None without a cache.
    cohort : dict or None
        With score normalization (``config.score_norm``): the cohort's source,
        seed, subjects, scans, skipped scans, what the cache did with its
        scans (``"cache"``, empty without a cache) and distance pairs; its
        normalized matrices are in ``matrices`` as ``metric+norm``.

    :meth:`cache_totals` adds up what the cache did in every stage.
    """

    config: StudyConfig
    infos: tuple
    matrices: dict
    measures: dict
    retrieval: dict
    skipped: list
    meshes: list
    descriptors: list
    seconds: dict
    cache: dict
    split: IdentificationSplit | None = None
    recognition: dict = dataclasses.field(default_factory=dict)
    notes: tuple = ()
    available: tuple | None = None
    pairs: dict = dataclasses.field(default_factory=dict)
    cohort: dict | None = None

    @property
    def labels(self) -> tuple:
        return tuple(i.key for i in self.infos)

    def cache_stages(self) -> dict:
        """What the cache did in each stage that used it, as CacheStats dicts (empty without a cache).

        ``"scans"`` (the meshes, potentials and descriptors: ``cache``),
        ``"pairs"`` (the distance pairs' row entries: ``pairs["entries"]``)
        and, with score normalization, ``"cohort scans"`` and ``"cohort pairs"``.
        """
        if not self.config.cache:
            return {}
        cohort = self.cohort or {}
        stages = {"scans": self.cache, "pairs": self.pairs.get("entries"),
                  "cohort scans": cohort.get("cache"), "cohort pairs": (cohort.get("pairs") or {}).get("entries")}
        return {name: stats for name, stats in stages.items() if stats}

    def cache_totals(self) -> dict | None:
        """The counts of :meth:`cache_stages` added up over every stage (hits, misses, corrupt entries
        recomputed, writes, write errors); None without a cache."""
        stages = self.cache_stages()
        if not stages:
            return None
        return sum((CacheStats(**stats) for stats in stages.values()), CacheStats()).to_dict()

    @property
    def primary(self) -> str:
        """The metric of Fig. 3 and Fig. 4: ``hausdorff`` (the paper's) when computed, else the first."""
        return "hausdorff" if "hausdorff" in self.matrices else next(iter(self.matrices))

    def report(self) -> dict:
        """The content of ``report.json``."""
        return {
            "tprl_version": __version__,
            "config": self.config.to_dict(),
            "n_scans": len(self.infos),
            **({} if self.available is None else {
                "available": {"scans": self.available[0], "subjects": self.available[1]}}),
            "subjects": list(dict.fromkeys(i.subject for i in self.infos)),
            "scans": list(self.labels),
            "metrics": self.measures,
            "retrieval": {
                name: [{"query": self.labels[q.query], "retrieved": [self.labels[r] for r in q.retrieved],
                        "wrong": [self.labels[r] for r in q.wrong]} for q in result.queries]
                for name, result in self.retrieval.items()
            },
            **({} if self.split is None else {
                "gallery": [self.labels[i] for i in self.split.gallery],
                "probes": [self.labels[j] for j in self.split.probes]}),
            **({} if self.split is None and not self.notes else {
                "notes": list(self.split.notes if self.split is not None else ()) + list(self.notes)}),
            "skipped": [{"item": item, "reason": reason} for item, reason in self.skipped],
            "seconds": self.seconds,
            "cache": self.cache,
            **({} if self.cache_totals() is None else {"cache_totals": self.cache_totals()}),
            "pairs": self.pairs,
            **({} if self.cohort is None else {"cohort": self.cohort}),
        }


class _Silent:
    def update(self, n=1):
        pass

    def close(self):
        pass


def no_progress(description, total):
    """A progress-bar factory that shows nothing: the default of every ``progress=`` argument."""
    return _Silent()


def _source_key(data: FaceDataset, index: int):
    """The cache key of scan ``index``'s content, and the scan if it had to be loaded for it.

    A scan read from files is keyed on the bytes of its files and on the
    reader (no parsing); a generated scan, on its mesh.
    """
    files = data.content_files(index)
    if files:
        return key("scan", data.reader, file_key(*files)), None
    scan = data[index]
    return mesh_key(scan.mesh), scan


def _artifacts(config: StudyConfig):
    """The scanner artifacts of a generated population (None: a clean one)."""
    from .data.artifacts import Artifacts

    return Artifacts.raw() if config.artifacts == "raw" else None


def _describe_scan(data: FaceDataset, index: int, config: StudyConfig):
    """Pre-process scan ``index`` and describe it every way the study needs, through the cache.

    The scan itself is loaded only when something must be computed: a re-run
    of a study on files finds everything from the files' bytes.  Returns the
    pre-processed mesh, the descriptors by representation, what the cache
    did for this scan (:class:`~tprl.cache.CacheStats`), and the cache key of
    its 3PRL descriptor (None without a cache).
    """
    cache = open_cache(config.cache_dir, enabled=config.cache)
    pconfig = config.preprocess
    # without a cache nothing is looked up: any key will do, and the scan is loaded below
    source, scan = _source_key(data, index) if config.cache else (key("uncached"), None)
    if config.landmarks == "auto":
        source = key("detected landmarks", source, DETECTOR_REVISION)
    pre = preprocess_key(source, pconfig)

    def preprocessed():
        mesh = (scan if scan is not None else data[index]).mesh
        if config.landmarks == "auto":
            mesh = with_detected_landmarks(mesh)[0]
        return preprocess(mesh, pconfig).mesh

    mesh = cache.get_or_compute("preprocess", pre, preprocessed)
    base = config.descriptor
    configs = {"3prl": base,
               "baseline_levels": dataclasses.replace(base, representation="levels"),
               "baseline_radial": dataclasses.replace(base, representation="radial"),
               "baseline_unipolar": dataclasses.replace(base, reference=("nose_tip",), axis="surface")}
    configs = {name: configs[name] for name in config.representations()}
    # Every landmark any representation measures from is inserted into one refined mesh, and one solver
    # per geodesic method (one factorization) serves all the potentials of this scan.
    inserted = tuple(dict.fromkeys(n for c in configs.values() for n in solver_landmarks(c)))
    solvers, potentials = {}, {}

    def potentials_for(dconfig):
        pk = potentials_key(pre, dconfig.geodesic, dconfig.heat_time_factor, dconfig.reference, inserted=inserted)
        if pk not in potentials:
            def compute():
                how = (dconfig.geodesic, dconfig.heat_time_factor)
                if how not in solvers:
                    solvers[how] = landmark_solver(mesh, dconfig, landmarks=inserted)
                return reference_potentials(solvers[how], mesh, dconfig.reference), dconfig.reference

            potentials[pk] = cache.get_or_compute("potentials", pk, compute)[0]
        return potentials[pk]

    def describe_with(dconfig):
        # a descriptor measured on a mesh refined at more landmarks than its own config inserts (the
        # unipolar one, beside a reference of more than the three points) is keyed on them too
        own = pre if inserted == solver_landmarks(dconfig) else key("inserted landmarks", pre, inserted)
        return cache.get_or_compute("descriptor", descriptor_key(own, dconfig), lambda: descriptor_from_stages(
            describe_stages(mesh, dconfig, potentials=potentials_for(dconfig))))

    out = {name: describe_with(dconfig) for name, dconfig in configs.items()}
    return mesh, out, cache.stats, descriptor_key(pre, base) if config.cache else None


def _attempt(data, indices, work, load):
    """``work`` on each scan of ``indices``; bad input (a TprlError) is returned rather than raised (for workers).

    Any other exception is a bug and propagates, so ``skip_bad`` never hides one.
    """
    outcomes = []
    for i in indices:
        try:
            outcomes.append((True, work(data[i] if load else data, i)))
        except TprlError as exc:
            outcomes.append((False, exc))
    return outcomes


def each_scan(data: FaceDataset, work: Callable, *, skip_bad: bool, progress: Callable = no_progress,
              description: str = "scans", jobs: int = 1, load: bool = True):
    """Run ``work(scan, index)`` on every scan of ``data``, in ``jobs`` processes.

    A scan that cannot be read or worked on raises a TprlError naming it, or
    with ``skip_bad`` is logged and reported.  With ``jobs > 1`` the scans
    are spread over joblib worker processes in chunks of a few scans (``work``
    and the dataset's loader are pickled with cloudpickle, once per chunk);
    the results come back in order, so they are the same as with one job.

    Parameters
    ----------
    load : bool
        Pass the loaded scan to ``work`` (default).  With False, ``work``
        gets ``(data, index)`` and loads the scan itself only if it needs it
        (the study does not, when the cache has everything).

    Returns
    -------
    infos : list of ScanInfo
        The scans that succeeded, in order.
    results : list
        What ``work`` returned for each of them.
    skipped : list of (str, str)
        The dataset's own skipped files, then the scans that failed, with the reason.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ConfigError(f"jobs must be a positive integer, got {jobs!r}")
    skipped = [(str(path), reason) for path, reason in data.skipped]
    infos, results = [], []
    n = len(data)
    if jobs == 1:
        chunks = [[i] for i in range(n)]
        outcomes = (_attempt(data, chunk, work, load) for chunk in chunks)
    else:
        from joblib import Parallel, delayed

        size = max(1, min(16, math.ceil(n / (4 * jobs))))  # a few chunks per worker, for balance and progress
        chunks = [list(range(i, min(n, i + size))) for i in range(0, n, size)]
        outcomes = Parallel(n_jobs=int(jobs), return_as="generator")(
            delayed(_attempt)(data, chunk, work, load) for chunk in chunks)
    bar = progress(description, n)
    try:
        for chunk, chunk_outcomes in zip(chunks, outcomes):
            bar.update(len(chunk))
            for i, (ok, value) in zip(chunk, chunk_outcomes):
                info = data.infos[i]
                if ok:
                    infos.append(info)
                    results.append(value)
                    continue
                if not skip_bad:
                    raise TprlError(f"{info.key} ({info.source}): {value}") from value
                log.warning("skipping %s: %s", info.key, value)
                skipped.append((info.key, str(value)))
    finally:
        bar.close()
    return infos, results, skipped


def run_study(config: StudyConfig | None = None, *, dataset: FaceDataset | None = None,
              progress: Callable = no_progress) -> StudyResult:
    """Run the study.

    Parameters
    ----------
    config : StudyConfig, optional
        The defaults: the paper's protocol on the built-in synthetic faces.
    dataset : FaceDataset, optional
        Use these scans instead of ``config``'s source (its selection is not applied).
    progress : callable (description, total) -> object with update(n) and close()
        A progress-bar factory (e.g. tqdm's); nothing by default.

    Returns
    -------
    StudyResult

    Raises
    ------
    TprlError
        An empty selection, scans of fewer than two subjects (the message
        names the source and the selection), no query with a same-subject
        match, or (without ``skip_bad``) a scan that cannot be read or described.
    """
    config = config or StudyConfig()
    seconds = {}
    start = time.perf_counter()
    data, available = (dataset, None) if dataset is not None else _selected_source(config)
    _require_two_subjects(data.infos, config, data, given=dataset is not None)
    infos, results, skipped = each_scan(data, functools.partial(_describe_scan, config=config),
                                        skip_bad=config.skip_bad, progress=progress,
                                        description="describing faces", jobs=config.jobs, load=False)
    meshes = [mesh for mesh, _, _, _ in results]
    described = [descriptors for _, descriptors, _, _ in results]
    keys = [k for _, _, _, k in results]
    cache_stats = sum((stats for _, _, stats, _ in results), CacheStats())
    seconds["describe"] = time.perf_counter() - start
    if len(infos) < 2:
        raise TprlError(f"only {len(infos)} scan(s) could be described: nothing to compare")
    _require_two_subjects(infos, config, data, given=dataset is not None, skipped=len(skipped))

    # group by subject, in order of first appearance (Table 1's organization)
    first = {s: k for k, s in reversed(list(enumerate(i.subject for i in infos)))}
    order = sorted(range(len(infos)), key=lambda k: (first[infos[k].subject], EXPRESSIONS.index(infos[k].expression), k))
    infos = tuple(infos[k] for k in order)
    meshes = [meshes[k] for k in order]
    described = [described[k] for k in order]
    keys = [keys[k] for k in order]
    labels = [i.key for i in infos]
    subjects = np.array([i.subject for i in infos])
    is_query = np.array([i.expression == "NE" for i in infos])

    tasks = {name: _TASKS[name](config) for name in config.metric_names()}
    items = _compared_items(tasks, meshes, described)

    weights = None
    if any(name in CURVE_METRICS for name in tasks):
        K, M = described[0]["3prl"].mask.shape
        weights = resolve_weights(config.weights, K, M)
        if "fusion_learned" in tasks:
            learned_fusion(weights)  # before any distance: a TprlError if the weights hold no model

    split = None
    if config.protocol == "identification":
        split = identification_split(infos, probe_subjects=_probe_subjects(infos, config, dataset is not None),
                                     fallback=config.gallery_fallback)
        rows, cols = list(split.gallery), list(split.probes)
        n_pairs = len(rows) * len(cols)
    else:
        n_pairs = len(infos) * (len(infos) - 1) // 2
    cohort = None
    if config.score_norm:
        start = time.perf_counter()
        cohort = _describe_cohort(config, infos, progress)
        seconds["describe_cohort"] = time.perf_counter() - start
    matrices = {}
    with contextlib.ExitStack() as stack:
        scheduler = config.scheduler
        if config.dask_local is not None:
            from .pairwise import local_dask_cluster

            scheduler = stack.enter_context(local_dask_cluster(config.dask_local))
        if split is not None:
            paired = _PairedMatrices(config, [keys[i] for i in rows], [keys[j] for j in cols], scheduler)
            sides = {rep: ([v[i] for i in rows], [v[j] for j in cols]) for rep, v in items.items()}
        else:
            paired = _PairedMatrices(config, keys, None, scheduler)
            sides = {rep: (v, None) for rep, v in items.items()}
        for name, (representation, metric) in tasks.items():
            start = time.perf_counter()
            values = _progressed(progress, f"distances: {name}", n_pairs, lambda advance: paired.matrix(
                name, representation, metric, *sides[representation], weights,
                done={n: m.values for n, m in matrices.items()}, progress=advance))
            if split is not None:
                matrices[name] = DistanceMatrix(values, tuple(labels[i] for i in rows), name,
                                                column_labels=tuple(labels[j] for j in cols))
            else:
                matrices[name] = DistanceMatrix(values, tuple(labels), name)
            seconds[f"distances_{name}"] = time.perf_counter() - start
        if cohort is not None:
            start = time.perf_counter()
            to_cohort = _PairedMatrices(config, keys, cohort.keys, scheduler,
                                        fusion_statistics=paired.fusion_statistics)
            cohort_items = _compared_items(tasks, cohort.meshes, cohort.described)
            near = {}
            for name, (representation, metric) in tasks.items():
                near[name] = _progressed(progress, f"cohort distances: {name}", len(keys) * len(cohort.keys),
                                         lambda advance: to_cohort.matrix(
                                             name, representation, metric, items[representation],
                                             cohort_items[representation], weights, done=near, progress=advance))
            matrices = _normalized_matrices(config, matrices, near, split)
            seconds["distances_cohort"] = time.perf_counter() - start
            cohort = dataclasses.replace(cohort, pairs=to_cohort.report())

    measures, retrieval, recognition = {}, {}, {}
    for name in matrices:
        if split is not None:
            recognition[name] = recognition_measures(
                matrices[name].values, subjects[rows], subjects[cols],
                probe_expressions=[infos[j].expression for j in cols],
                probe_intensities=[infos[j].intensity for j in cols],
                n_resamples=config.bootstrap_resamples, seed=config.seed)
            measures[name] = recognition[name].to_dict()
        else:
            retrieval[name] = paper_retrieval(matrices[name].values, subjects, is_query)
            measures[name] = retrieval_measures(matrices[name].values, subjects, is_query)
    notes = _weights_notes(config, weights, tasks) + (() if cohort is None else (cohort.note(config),))
    return StudyResult(config, infos, matrices, measures, retrieval, skipped, meshes,
                       [d["3prl"] for d in described], seconds, cache_stats.to_dict(), split, recognition, notes,
                       available, paired.report(), None if cohort is None else cohort.report())


def _require_two_subjects(infos, config: StudyConfig, data: FaceDataset, *, given: bool, skipped: int = 0) -> None:
    """Refuse scans of fewer than two subjects, naming their source: a study compares subjects with each other."""
    subjects = list(dict.fromkeys(i.subject for i in infos))
    if len(subjects) >= 2:
        return
    if given:
        where, selection, instead = data.name, "the dataset given", "give scans of at least two subjects"
    else:
        where = (f"manifest {config.manifest}" if config.source == "manifest" else
                 f"{config.source} {config.data_dir}" if config.data_dir and config.source != "synthetic" else
                 data.name)
        subjects_asked = "" if config.subjects is None else f", subjects {config.subjects}"
        selection = f"the selection ({_selection(config)}{subjects_asked})"
        instead = ("ask for at least 2 subjects" if config.subjects == 1 else
                   "list scans of more subjects in the manifest" if config.source == "manifest" else
                   "give a source with scans of more subjects")
    after = f", after {skipped} scans skipped," if skipped else ""
    whose = f"only one subject, {subjects[0]!r}" if subjects else "no subject"
    raise TprlError(f"{where}: {selection}{after} holds {len(infos)} scans of {whose}: verification and retrieval "
                    f"compare subjects with each other and need at least two; {instead}")


def _progressed(progress, description: str, total: int, compute):
    """``compute(advance)`` under a progress bar of ``total`` pairs; the pairs it did not count were cached."""
    bar = progress(description, total)
    counted = [0]

    def advance(n):
        counted[0] += n
        bar.update(n)

    try:
        values = compute(advance)
        bar.update(max(0, total - counted[0]))  # the pairs read from the cache
    finally:
        bar.close()
    return values


def _compared_items(tasks: dict, meshes, described) -> dict:
    """What each representation of the ``tasks`` compares, per scan: a descriptor, the surface or its regions."""
    items = {rep: [d[rep] for d in described] for rep, _ in tasks.values() if rep not in ("surface", "region")}
    if any(rep == "surface" for rep, _ in tasks.values()):
        items["surface"] = [canonical_points(m.V, d["3prl"].center, d["3prl"].frame) for m, d in zip(meshes, described)]
    if any(rep == "region" for rep, _ in tasks.values()):
        from .regions import region_points

        items["region"] = [region_points(m.V, d["3prl"]) for m, d in zip(meshes, described)]
    return items


@dataclass(frozen=True, eq=False)
class _Cohort:
    """The described scans of a score normalization's cohort (:func:`_describe_cohort`)."""

    config: StudyConfig
    infos: tuple
    meshes: list
    described: list
    keys: list
    skipped: list
    pairs: dict = dataclasses.field(default_factory=dict)
    cache: dict = dataclasses.field(default_factory=dict)

    @property
    def subjects(self) -> list:
        return list(dict.fromkeys(i.subject for i in self.infos))

    def where(self) -> str:
        c = self.config
        if c.source in ("synthetic", "sfm"):
            return f"{'built-in' if c.source == 'synthetic' else 'Surrey'} faces of seed {c.seed}"
        return f"{c.source} {c.manifest or c.data_dir}"

    def note(self, study: StudyConfig) -> str:
        k = (f"; adaptive S-norm over each face's {min(study.cohort_top_k, len(self.infos))} nearest"
             if "as" in study.score_norm else "")
        return (f"score normalization ({', '.join(study.score_norm)}; each normalized metric is named metric+norm): "
                f"cohort of {len(self.infos)} scans of {len(self.subjects)} subjects, {self.where()}, expressions "
                f"{', '.join(self.config.expressions)}{k}; none of them is a test subject"
                + (f"; {len(self.skipped)} cohort scans skipped" if self.skipped else ""))

    def report(self) -> dict:
        return {"source": self.config.source, "seed": self.config.seed, "data_dir": self.config.data_dir,
                "manifest": self.config.manifest, "subjects": self.subjects,
                "scans": [i.key for i in self.infos],
                "skipped": [{"item": item, "reason": reason} for item, reason in self.skipped],
                "cache": self.cache, "pairs": self.pairs}


def _cohort_config(config: StudyConfig) -> StudyConfig:
    """The population the cohort is drawn from: ``config``'s ``cohort_*`` options, described as ``config`` describes."""
    # the study's folder serves the cohort too when it is the same source, or when the study reads none
    shared = config.cohort_source == config.source or config.source == "synthetic"
    return dataclasses.replace(
        config, source=config.cohort_source, data_dir=config.cohort_data_dir or (config.data_dir if shared else None),
        manifest=config.cohort_manifest, subjects=config.cohort_subjects, seed=config.cohort_seed,
        expressions=config.cohort_expressions, protocol="identification", distractors=0, score_norm=())


def _describe_cohort(config: StudyConfig, infos, progress) -> _Cohort:
    """Describe the cohort of ``config``'s score normalization, refusing one that shares a test subject."""
    cconfig = _cohort_config(config)
    try:
        data = load_source(cconfig)
    except TprlError as exc:
        raise TprlError(f"the score normalization's cohort: {exc}") from exc
    cinfos, results, skipped = each_scan(data, functools.partial(_describe_scan, config=cconfig),
                                         skip_bad=config.skip_bad, progress=progress,
                                         description="describing the cohort", jobs=config.jobs, load=False)
    if len(cinfos) < 2:
        raise TprlError(f"the score normalization's cohort ({cconfig.source}) has {len(cinfos)} described "
                        f"scan(s): it needs at least 2")
    if cconfig.source not in ("synthetic", "sfm"):  # a generated population's labels repeat across seeds
        shared = sorted({i.subject for i in cinfos} & {i.subject for i in infos})
        if shared:
            raise TprlError(f"the score normalization's cohort shares {len(shared)} subject(s) with the test "
                            f"(first: {shared[0]!r}); the cohort must be faces of a training population, "
                            f"never the test's people")
    return _Cohort(cconfig, tuple(cinfos), [r[0] for r in results], [r[1] for r in results],
                   [r[3] for r in results], skipped,
                   cache=sum((r[2] for r in results), CacheStats()).to_dict() if config.cache else {})


def _normalized_matrices(config: StudyConfig, matrices: dict, near: dict, split) -> dict:
    """``matrices`` with, after each, its score normalizations ``name+norm`` by the distances ``near`` to the cohort.

    ``near[name]`` holds every scan's distances to the cohort (scans x cohort);
    its gallery rows and probe rows are the two sides of the normalization.
    """
    out = {}
    for name, matrix in matrices.items():
        out[name] = matrix
        B = near[name]
        G, P = (B[list(split.gallery)], B[list(split.probes)]) if split is not None else (B, B)
        for norm in config.score_norm:
            try:
                values = normalize_scores(matrix.values, G, P, norm,
                                          top_k=min(config.cohort_top_k, B.shape[1]) if norm == "as" else None)
            except TprlError as exc:
                raise TprlError(f"score normalization {norm!r} of {name}: {exc}") from exc
            label = normalized_name(name, norm)
            out[label] = dataclasses.replace(matrix, values=values, metric=label,
                                             meta={**matrix.meta, "score_norm": norm, "of": name})
    return out


def fit_population_weights(config: StudyConfig, *, impostors: int = 20, progress: Callable = no_progress):
    """Describe a training population (``config``'s scans) and fit curve weights on it.

    Every scan of the selection is used (with the identification protocol:
    the neutral scans and the expressions at the chosen intensities).  The
    descriptors go through the cache like a study's; the impostor pairs are
    drawn with ``config.seed``.

    Returns
    -------
    CurveWeights
        With ``meta`` naming the population (source, seed, subjects, scans),
        the whole study config (``"study"``) and the tprl version.
    """
    from .matching import fit_weights

    data = load_source(config)
    infos, results, skipped = each_scan(data, functools.partial(_describe_scan, config=config),
                                        skip_bad=config.skip_bad, progress=progress,
                                        description="describing faces", jobs=config.jobs, load=False)
    if len(infos) < 2:
        raise TprlError(f"only {len(infos)} scan(s) could be described: nothing to fit weights on")
    descriptors = [d["3prl"] for _, d, _, _ in results]
    meta = {"source": config.source, "seed": int(config.seed),
            "subjects": len(dict.fromkeys(i.subject for i in infos)), "expressions": list(config.expressions), "intensity": list(config.intensities),
            "protocol": config.protocol, "levels": config.descriptor.levels, "lines": config.descriptor.lines,
            "skipped": [item for item, _ in skipped], "study": config.to_dict()}
    return fit_weights(descriptors, [i.subject for i in infos], config.match, impostors=impostors,
                       seed=config.seed, jobs=config.jobs, meta=meta)


class _PairedMatrices:
    """A study's distance matrices, their pairs through the cache (:meth:`tprl.cache.Cache.pair_values`).

    The matrix is square (``col_keys`` None: the pairs i < j of the scans,
    mirrored) or the rows x the columns (the gallery x the probes, or the scans
    x a score normalization's cohort).  Its rows and columns are keyed by the
    scans' 3PRL descriptor keys whatever the representation compared: every
    item a metric compares (a 3PRL, level, radial or unipolar descriptor, the
    surface or its regions in the radial frame) is made from the scan's
    pre-processed mesh and the study's descriptor config, which that key
    holds.  The metric key (:func:`_pair_metric_key`) names the
    representation and the metric with its options.  Without a cache every
    pair is computed.

    A ``fusion`` is normalized by ``fusion_statistics`` when given (those of
    the study's own matrix, for its distances to a cohort), else by
    :func:`~tprl.matching.fusion_statistics` of its components, kept in the
    attribute of that name.
    """

    def __init__(self, config: StudyConfig, row_keys, col_keys=None, scheduler=None, *,
                 fusion_statistics: dict | None = None):
        self.config, self.scheduler = config, scheduler
        self.cache = open_cache(config.cache_dir, enabled=True) if config.cache else None
        self.square = col_keys is None
        self.row_keys = list(row_keys)
        self.col_keys = self.row_keys if self.square else list(col_keys)
        self.shape = (len(self.row_keys), len(self.col_keys))
        if self.square:
            self.pairs = np.triu_indices(len(self.row_keys), 1)     # the order of match_matrix's square pairs
        else:
            self.pairs = tuple(a.ravel() for a in np.indices(self.shape))  # row-major, as match_matrix's
        self.fusion_statistics = fusion_statistics
        self.counts = {}

    def report(self) -> dict:
        """Per metric, the pairs read from the cache and computed; and what the cache did with the row entries."""
        return {"metrics": {name: counts.to_dict() for name, counts in self.counts.items()},
                "entries": None if self.cache is None else self.cache.stats.to_dict()}

    def matrix(self, name: str, representation: str, metric, rows, cols, weights, *, done: dict, progress):
        """The matrix of study metric ``name`` (``metric`` from the items ``rows`` to ``cols``, None: square).

        ``done`` holds the matrices of this block computed before it, by name (a fusion's components).
        """
        cols = rows if cols is None else cols
        self.counts[name] = PairCounts()
        if metric == "indexed":
            # closed form for all pairs at once: its rounding depends on the blocks of the computation
            # (about 1e-12 mm), so pairs from another population would not be these bit for bit; and it
            # is fast (seconds for thousands of scans): computed whole, not cached
            self.counts[name] = PairCounts(0, len(self.pairs[0]))
            return indexed_matrix(rows) if self.square else cross_indexed_matrix(rows, cols)
        if metric == "indexed_weighted":
            return self._weighted_indexed(name, rows, cols, weights.cells)
        if metric == "fusion":
            return self._fusion(name, rows, cols, weights, done)
        if metric in CURVE_METRICS:
            components, shown = {}, progress
            if metric == "fusion_learned":  # its indexed_weighted cached; its bar counts half the pairs of each family
                components["indexed_weighted"] = done["indexed_weighted"] if "indexed_weighted" in done else \
                    self._weighted_indexed(name, rows, cols, weights.cells)
                shown = lambda n: progress(n / 2)  # noqa: E731
            return match_matrix(metric, rows, None if self.square else cols, self.config.match, weights,
                                jobs=self.config.jobs, components=components,
                                tensors=self._curve_tensors(name, rows, cols, shown), progress=shown)

        def compute(I, J):
            options = dict(jobs=self.config.jobs, scheduler=self.scheduler, progress=progress, pairs=(I, J))
            D = pairwise_matrix(rows, metric, **options) if self.square else cross_matrix(rows, cols, metric,
                                                                                          **options)
            return D[I, J]

        return self._matrix(self._values(name, _pair_metric_key(representation, metric), compute))

    def _fusion(self, name, rows, cols, weights, done):
        """The fusion of its components (those in ``done``, the others computed as match_matrix would, cached)."""
        match = self.config.match
        components = {}
        for part in match.fusion:
            if part in done:
                components[part] = done[part]
            elif part in ("indexed", "indexed_weighted"):
                components[part] = self._weighted_indexed(name, rows, cols,
                                                          weights.cells if part == "indexed_weighted" else None)
            else:  # the bar of a fusion does not count its components
                components[part] = match_matrix(part, rows, None if self.square else cols, match, weights,
                                                jobs=self.config.jobs,
                                                tensors=self._curve_tensors(name, rows, cols, None))
        if self.fusion_statistics is None:
            self.fusion_statistics = fusion_statistics(components, match, weights, square=self.square)
        return fuse_matrices(components, match, weights, square=self.square, statistics=self.fusion_statistics)

    def _values(self, name: str, metric_key: str, compute):
        """The values of the matrix's pairs, from the cache where it has them, counted under ``name``."""
        if self.cache is None:
            values, counts = compute(*self.pairs), PairCounts(0, len(self.pairs[0]))
        else:
            values, counts = self.cache.pair_values(metric_key, self.row_keys, self.col_keys, self.pairs, compute)
        self.counts[name] += counts
        return values

    def _matrix(self, values) -> np.ndarray:
        I, J = self.pairs
        out = np.zeros(self.shape)
        out[I, J] = values
        if self.square:
            out[J, I] = values
        return out

    def _weighted_indexed(self, name, rows, cols, cells):
        """``indexed_weighted`` with these cell weights (None: uniform), as :func:`~tprl.matching.match_matrix`."""
        metric_key = key("pairs metric", "weighted_indexed", cells)
        return self._matrix(self._values(name, metric_key, lambda I, J: weighted_indexed(rows, cols, cells,
                                                                                           pairs=(I, J))))

    def _curve_tensors(self, name, rows, cols, progress):
        """:func:`~tprl.matching.match_matrix`'s ``tensors``: per-curve elastic distances of its pairs, cached.

        Only the pairs the cache lacks are computed (not every pair, as the
        ``compute`` it is given would).  Quality, weights and the combination
        apply after, so they are not in the key: changing them computes nothing.
        """
        match = self.config.match

        def tensors(metric, compute):
            metric_key = key("pairs metric", "curves", elastic_cache_options(match, metric))
            return self._values(name, metric_key, lambda I, J: curve_distances(
                rows, cols, metric, match, pairs=(I, J), jobs=self.config.jobs, progress=progress))

        return tensors


def _pair_metric_key(representation: str, metric) -> str:
    """The key of an ICP metric on a representation: its name, or its function with the options given to it.

    The ICP and Hausdorff settings are constants of the code, in every key's code fingerprint; the ICP
    backend (tprl's or open3d's, whose values differ in the last bits) is in the key.
    """
    if isinstance(metric, functools.partial):
        metric = [f"{metric.func.__module__}.{metric.func.__qualname__}", list(metric.args), dict(metric.keywords)]
    return key("pairs metric", representation, metric, default_icp_backend())


def _weights_notes(config: StudyConfig, weights, tasks) -> tuple:
    """What the report says about the curve matchers' weights and the fusion's normalization."""
    if weights is None:
        return ()
    kind = weights.meta.get("kind", "fitted")
    notes = []
    if kind == "fitted":
        info = weights.meta
        notes.append(f"curve weights fitted on {info.get('source', 'a training population')} "
                     f"(seed {info.get('seed', '?')}, {info.get('n_subjects', '?')} subjects, "
                     f"{info.get('n_scans', '?')} scans), read from {info.get('path', config.weights)}")
    else:
        notes.append(f"curve weights: {kind}")
    if "fusion" in tasks:
        missing = [m for m in config.match.fusion if m not in weights.impostor]
        how = ("each normalized by its impostor mean and standard deviation on the training population"
               if not missing else
               f"normalized by the mean and standard deviation of this study's own distances for "
               f"{', '.join(missing)} (no labels used; fit weights for training statistics)")
        notes.append(f"fusion of {', '.join(config.match.fusion)}: {how}")
    if "fusion_learned" in tasks and weights.fusion is not None:
        model = weights.fusion
        notes.append(f"fusion_learned: a logistic model of {len(model.features)} distances (C = {model.C:g}), "
                     f"fitted with the weights on {model.n_positive} genuine and {model.n_negative} impostor pairs")
    return tuple(notes)


def _probe_subjects(infos, config: StudyConfig, given: bool):
    """The first ``config.subjects`` subjects (the rest are distractors), or every subject of a given dataset."""
    subjects = list(dict.fromkeys(i.subject for i in infos))
    if given:
        return set(subjects)
    return set(subjects[:config.subjects or len(subjects) - config.distractors])


#: Each metric: the representation it compares and the distance, from the study config.
_TASKS = {
    "hausdorff": lambda c: ("3prl", "hausdorff"),
    "hausdorff_normalized": lambda c: ("3prl", "hausdorff_normalized"),
    "indexed": lambda c: ("3prl", "indexed"),
    **{name: (lambda c, name=name: ("3prl", name)) for name in CURVE_METRICS},
    "baseline_unipolar": lambda c: ("baseline_unipolar", "hausdorff"),
    "baseline_levels": lambda c: ("baseline_levels", "hausdorff"),
    "baseline_radial": lambda c: ("baseline_radial", "hausdorff"),
    "baseline_mesh_icp": lambda c: ("surface", functools.partial(hausdorff_icp, icp_points=c.mesh_icp_points)),
    "baseline_region_icp": lambda c: ("region", _region_metric(c)),
}


def _region_metric(config: StudyConfig):
    from .regions import region_icp_distance

    return functools.partial(region_icp_distance, icp_points=config.mesh_icp_points)


def _selection(c: StudyConfig) -> str:
    if c.protocol == "full":
        return "full protocol: every expression and intensity"
    intensity = f"intensity {c.intensity}" if isinstance(c.intensity, int) else \
        f"intensities {', '.join(map(str, c.intensity))}"
    what = "identification protocol: " if c.protocol == "identification" else ""
    return f"{what}expressions {', '.join(c.expressions)}, {intensity}"


def format_interval(m: dict, value: str, ci: str) -> str:
    """``m[value]`` with its interval ``m[ci]``: ``"0.490 [0.445, 0.534]"``; ``"n/a"`` if the value is ``None``.

    ``None`` is a VR that is not measurable (too few impostor comparisons for its FAR).
    """
    if m[value] is None:
        return "n/a"
    lo, hi = m[ci]
    return f"{m[value]:.3f} [{lo:.3f}, {hi:.3f}]"


def vr_label(far) -> str:
    """The reports' name of the VR at ``far``: ``"VR@0.01%FAR"``, ``"VR@0.1%FAR"``, ``"VR@1%FAR"``."""
    return f"VR@{100 * far:g}%FAR"


#: The identification and verification columns of the reports' tables, as ``(name, value key, interval key)`` of
#: a measures dict (:meth:`tprl.evaluation.RecognitionMeasures.to_dict`): rank-1, the VR at each of
#: :data:`tprl.evaluation.VERIFICATION_FARS`, EER.
RECOGNITION_COLUMNS = (("rank-1", "rank1", "rank1_ci"),
                       *((vr_label(f), vr_key(f), vr_key(f) + "_ci") for f in VERIFICATION_FARS),
                       ("EER", "eer", "eer_ci"))


def not_measurable_notes(measures: dict) -> list:
    """One line for each FAR at which some measures dict of ``measures`` (metric -> dict) has no VR (``None``)."""
    notes = []
    for far in VERIFICATION_FARS:
        counts = sorted({m["n_impostor_comparisons"] for m in measures.values() if m[vr_key(far)] is None})
        if counts:
            notes.append(f"n/a in {vr_label(far)}: fewer than {impostor_comparisons_needed(far):,} impostor "
                         f"comparisons (1/FAR), so the VR at that FAR is not measurable (these probes have "
                         f"{' or '.join(f'{n:,}' for n in counts)}).")
    return notes


def recognition_table(measures: dict) -> list:
    """Markdown lines of the identification measures of each metric (metric -> measures dict).

    Columns: the metric, :data:`RECOGNITION_COLUMNS` with their 95% intervals (rank-1, VR@0.01%FAR,
    VR@0.1%FAR, VR@1%FAR, EER) and the AUC; then a note for each FAR at which a VR is ``n/a``.
    """
    lines = ["| metric | " + " | ".join(f"{name} [95% CI]" for name, _, _ in RECOGNITION_COLUMNS) + " | AUC |",
             "| --- |" + " --- |" * len(RECOGNITION_COLUMNS) + " ---: |"]
    for name, m in measures.items():
        cells = [format_interval(m, value, ci) for _, value, ci in RECOGNITION_COLUMNS]
        lines.append(f"| {name} | {' | '.join(cells)} | {m['auc']:.3f} |")
    notes = not_measurable_notes(measures)
    return lines + ([""] + [f"- {note}" for note in notes] if notes else [])


def _available_text(result: StudyResult) -> str:
    """``"used of 374 scans of 40 subjects available "`` (empty for a dataset given directly)."""
    if result.available is None:
        return ""
    return f"used, of {result.available[0]} scans of {result.available[1]} subjects available "


def _report_markdown(result: StudyResult) -> str:
    c = result.config
    d = c.descriptor
    lines = [
        "# tprl study report", "",
        f"Source: `{c.source}`, {len(result.infos)} scans of {len(set(i.subject for i in result.infos))} subjects "
        f"{_available_text(result)}({_selection(c)}, seed {c.seed}); "
        f"K={d.levels} levels, M={d.lines} radial curves, {d.geodesic} geodesics, {d.extract} extraction, "
        f"alpha={d.alpha}; tprl {__version__}.", "",
    ]
    if result.notes:
        lines += ["## Matching notes", ""] + [f"- {note}" for note in result.notes] + [""]
    if result.split is not None:
        return "\n".join(lines + _identification_markdown(result)) + "\n"
    lines += [
        "| metric | wrong retrievals | retrievals | precision | rank-1 | mAP | EER |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, m in result.measures.items():
        lines.append(f"| {name} | {m['retrieval_errors']} | {m['retrieval_queries']} | {m['precision']:.3f} | "
                     f"{m['rank1']:.3f} | {m['map']:.3f} | {m['eer']:.3f} |")
    labels = result.labels
    lines += ["", f"## Retrieval with the neutral faces as queries ({result.primary})", "",
              "| query | retrieved (wrong in **bold**) |", "| --- | --- |"]
    for q in result.retrieval.get(result.primary, RetrievalResult(())).queries:
        shown = [f"**{labels[r]}**" if r in q.wrong else labels[r] for r in q.retrieved]
        lines.append(f"| {labels[q.query]} | {', '.join(shown)} |")
    lines += _cache_lines(result)
    if result.skipped:
        lines += ["", "## Skipped", ""] + [f"- {item}: {reason}" for item, reason in result.skipped]
    return "\n".join(lines) + "\n"


def _cache_lines(result: StudyResult) -> list:
    """What the cache did, for report.md: every stage added up, then the scans' entries and the distance pairs."""
    totals = result.cache_totals()
    if totals is None:
        return []
    k = result.cache
    stages = result.cache_stages()
    lines = ["", f"Cache, every stage ({', '.join(stages)}): {CacheStats(**totals).summary()}.",
             f"Scans: {k['hits']} hits, {k['misses']} misses, {k['corrupt']} corrupt entries "
             f"(detected, recomputed and rewritten), {k['writes']} writes, {k['write_errors']} failed writes."]
    counts = result.pairs.get("metrics", {})
    entries = result.pairs.get("entries")
    if counts and entries is not None:
        cached = sum(c["cached"] for c in counts.values())
        computed = sum(c["computed"] for c in counts.values())
        lines.append(f"Distance pairs: {cached} read from the cache, {computed} computed; row entries: "
                     f"{entries['hits']} read, {entries['corrupt']} corrupt (recomputed), {entries['writes']} "
                     f"written, {entries['write_errors']} failed writes.")
    for stage in ("cohort scans", "cohort pairs"):
        if stage in stages:
            lines.append(f"{stage.capitalize()}: {CacheStats(**stages[stage]).summary()}.")
    return lines


def _identification_markdown(result: StudyResult) -> list:
    split = result.split
    n_gallery_subjects = len({result.infos[i].subject for i in split.gallery})
    first = next(iter(result.measures.values()))
    lines = [f"Gallery: {len(split.gallery)} scans ({n_gallery_subjects} subjects); probes: {len(split.probes)} "
             f"scans; {first['n_genuine_comparisons']:,} genuine and {first['n_impostor_comparisons']:,} impostor "
             f"comparisons. Intervals: 95%, percentile bootstrap over the probe subjects "
             f"({result.config.bootstrap_resamples} resamples, seed {result.config.seed}).", ""]
    lines += recognition_table(result.measures)
    for what in ("per_expression", "per_intensity"):
        lines += ["", f"## Rank-1 {what.replace('_', ' ')}", ""]
        names = list(result.measures)
        keys = list(dict.fromkeys(k for m in result.measures.values() for k in m[what]))
        lines += ["| metric | " + " | ".join(keys) + " |", "| --- |" + " ---: |" * len(keys)]
        for name in names:
            by_key = result.measures[name][what]
            cells = [format_interval(by_key[k], "rank1", "rank1_ci") if k in by_key else "-" for k in keys]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if split.notes:
        lines += ["", "## Gallery notes", ""] + [f"- {note}" for note in split.notes]
    lines += _cache_lines(result)
    if result.skipped:
        lines += ["", "## Skipped", ""] + [f"- {item}: {reason}" for item, reason in result.skipped]
    return lines


def recognition_figures(recognition: dict) -> dict:
    """The CMC, ROC, DET and rank-1-by-expression and -by-intensity figures of ``{label: RecognitionMeasures}``."""
    from .viz import plot_cmc, plot_det, plot_rank1_breakdown, plot_roc

    cmc = {label: {"cmc": np.asarray(m.cmc), "rank1_ci": tuple(m.rank1_ci)} for label, m in recognition.items()}
    roc = {label: m.roc for label, m in recognition.items()}
    det = {label: m.det for label, m in recognition.items()}
    breakdown = {}
    for label, m in recognition.items():
        d = m.to_dict()
        breakdown[label] = {**{k: (v["rank1"], *v["rank1_ci"]) for k, v in d["per_expression"].items()},
                            **{f"intensity {k}": (v["rank1"], *v["rank1_ci"]) for k, v in d["per_intensity"].items()}}
    return {"cmc.png": plot_cmc(cmc, title="Identification (CMC)"),
            "roc.png": plot_roc(roc, title="Verification (ROC)"),
            "det.png": plot_det(det, title="Verification (DET)"),
            "rank1_breakdown.png": plot_rank1_breakdown(breakdown, title="Rank-1 by expression and intensity "
                                                                          "(95% intervals)")}


def write_study(result: StudyResult, out_dir, *, figures: bool = True) -> list:
    """Write a study's results to ``out_dir``.

    Files: ``config.json``; ``distances_<metric>.npz`` and ``.csv`` for each
    metric; ``fig3_distance_matrix.png`` and ``fig4_retrieval.png`` (the
    identification protocol: ``cmc.png``, ``roc.png``, ``det.png`` and ``rank1_breakdown.png``,
    and gallery x probe matrices);
    ``report.md``; ``report.json`` (written last).  Everything is written into
    a hidden staging folder first and moved into place at the end, so an
    interrupted run leaves no half-written report.

    Returns
    -------
    list of Path
    """
    from .io import staged_folder

    with staged_folder(out_dir) as stage:
        stage.path("config.json").write_text(json.dumps(result.config.to_dict(), indent=2) + "\n")
        for name, matrix in result.matrices.items():
            matrix.save_npz(stage.path(f"distances_{name}.npz"))
            matrix.save_csv(stage.path(f"distances_{name}.csv"))
        if figures and result.split is not None:
            from .viz import save_figure

            for name, figure in recognition_figures(result.recognition).items():
                save_figure(figure, stage.path(name))
        elif figures:
            from .viz import plot_distance_matrix, plot_retrieval_table, save_figure

            save_figure(plot_distance_matrix(result.matrices[result.primary], result.infos),
                        stage.path("fig3_distance_matrix.png"))
            save_figure(plot_retrieval_table(result.retrieval[result.primary], result.infos, result.meshes,
                                             result.descriptors, max_queries=FIG4_QUERIES, max_rank=FIG4_RANKS),
                        stage.path("fig4_retrieval.png"))
        stage.path("report.md").write_text(_report_markdown(result))
        stage.path("report.json").write_text(json.dumps(result.report(), indent=2) + "\n")
    return stage.written
