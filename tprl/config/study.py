"""What the study runs on and how (:mod:`tprl.study`): :class:`StudyConfig` and :data:`STUDY_OPTIONS`.

The configuration is kept apart from the study, which imports the whole
pipeline, so that the command line's population commands (``tprl study``,
``benchmark``, ``fit-weights``, ``ablate``, ``robustness``) make their
options, with their defaults in ``--help``, without importing it.
:mod:`tprl.study` exports the same names.
"""

from __future__ import annotations

import numbers
import os
from dataclasses import dataclass

from ..data.expressions import EXPRESSIONS
from ..errors import ConfigError
from . import check_count, config_options, config_to_dict, flatten_options, is_bool, nested_configs, option
from .descriptor import DescriptorConfig
from .matching import MatchConfig
from .normalization import SCORE_NORMS, normalized_name
from .preprocess import MIN_TARGET_VERTICES, RAW_OPTION, PreprocessConfig

__all__ = ["GENERATED_SUBJECTS", "SOURCES", "LANDMARK_SOURCES", "ARTIFACT_PRESETS", "PROTOCOLS", "GALLERY_FALLBACKS",
           "METRIC_NAMES", "STUDY_OPTIONS", "StudyConfig", "flat_study_options"]

#: Subjects of a generated population (``synthetic``, ``sfm``) when the config names no number: the paper's 6.
GENERATED_SUBJECTS = 6

SOURCES = ("synthetic", "sfm", "bu3dfe", "bosphorus", "frgc", "manifest")
#: Where the reference points come from: the data's own, or detected from the geometry.
LANDMARK_SOURCES = ("given", "auto")
#: Scanner artifacts a generated population can be given (:meth:`tprl.data.artifacts.Artifacts.raw`).
ARTIFACT_PRESETS = ("raw",)
PROTOCOLS = ("paper", "full", "identification")
#: What the identification protocol does with a gallery subject that has no neutral scan.
GALLERY_FALLBACKS = ("first", "skip", "error")
METRIC_NAMES = ("hausdorff", "indexed", "hausdorff_normalized", "elastic_radial", "elastic_levels",
                "indexed_weighted", "fusion", "fusion_learned", "baseline_mesh_icp", "baseline_region_icp",
                "baseline_unipolar", "baseline_levels", "baseline_radial")
#: The baselines ``baselines=True`` adds to ``hausdorff`` and ``indexed``.
_BASELINES = ("baseline_mesh_icp", "baseline_unipolar", "baseline_levels", "baseline_radial")


@dataclass(frozen=True)
class StudyConfig:
    """What the study runs on and how.

    The faces (which scans, how they are run) are the study's own fields; how
    every face is pre-processed, described and compared are the nested
    configs ``preprocess``, ``descriptor`` and ``match``, each default in one
    place.  :meth:`from_options` (and :meth:`from_dict`, a TOML ``[study]``
    table) takes every option by its flat key instead: a field of the study,
    or of a nested config (by its name: ``levels``, ``target_vertices``; the
    curve matchers' as ``curve_combine``, ``curve_trim``, ``curve_quality``,
    ``elastic_rotation``, ...), or ``raw``; :data:`STUDY_OPTIONS` lists them
    with their help.

    Parameters
    ----------
    source : {"synthetic", "sfm", "bu3dfe", "bosphorus", "frgc", "manifest"}
        The built-in faces (default), the Surrey Face Model population, a
        BU-3DFE, Bosphorus or FRGC folder (FRGC's reference points are detected
        from the geometry when a scan is read), or a manifest CSV (any scans,
        with landmarks of one's own or, in an empty cell, detected).
    data_dir : str, optional
        The SFM folder (else ``TPRL_SFM_DIR``) or the BU-3DFE root.
    manifest : str, optional
        The manifest CSV (``mesh,landmarks,subject,expression``).
    subjects : int or None
        The first N subjects; by default (None) :data:`GENERATED_SUBJECTS` of a
        generated population (``synthetic``, ``sfm``) and every subject of a
        database folder or manifest.
    expressions : tuple of str
        BU-3DFE codes; the paper: neutral, happiness, surprise, anger, disgust.
    intensity : int or tuple of int
        Intensity of the non-neutral scans (1-4); the identification
        protocol takes several (``(2, 4)`` or ``"2,4"``).
    seed : int
        Seeds the generated populations.
    preprocess : PreprocessConfig
        How every scan is pre-processed (:class:`~tprl.preprocess.PreprocessConfig`:
        by default remeshed to 8,000 vertices in 5 iterations, as the paper
        gives every face the same number of points).  The flat option ``raw``
        starts it from :meth:`~tprl.preprocess.PreprocessConfig.for_raw_scans`
        (spikes and outliers removed, eye and brow holes filled, coarse scans
        upsampled).
    descriptor : DescriptorConfig
        How every face is described (:class:`~tprl.descriptor.DescriptorConfig`);
        the baselines change its ``representation``, or its ``reference`` and ``axis``.
    match : MatchConfig
        How the curve matchers (``elastic_radial``, ``elastic_levels``,
        ``indexed_weighted``, ``fusion``, ``fusion_learned``) compare faces
        (:class:`~tprl.matching.MatchConfig`).
    mesh_icp_points : int
        The whole-surface baseline runs ICP on an evenly strided subset of this
        many vertices per face (the Hausdorff distance then uses every vertex).
    baselines : bool
        Also compute the baselines.
    metrics : tuple of str, optional
        Exactly these metrics and baselines (names from :data:`METRIC_NAMES`,
        or a comma-separated string), instead of ``hausdorff`` and
        ``indexed`` plus the baselines when ``baselines`` is True.  Only the
        representations they need are described (``indexed`` alone is the
        fastest full-protocol run).  Fig. 3 and Fig. 4 show ``hausdorff``
        when it is computed, else the first.
    skip_bad : bool
        Report and skip scans that cannot be read or described (or, with
        detected landmarks, where no face is found), instead of stopping.
    landmarks : {"given", "auto"}
        The reference points: the data's own (default), or detected from the
        geometry of every scan (:func:`tprl.landmarks.with_detected_landmarks`),
        the data's own being ignored.
    artifacts : {None, "raw"}
        Give a generated population (``synthetic``, ``sfm``) the raw-scan
        artifacts of :meth:`~tprl.data.artifacts.Artifacts.raw` (spikes, eye
        and brow holes, a coarse range-image resampling, depth noise, a
        fragment, a ragged border, any pose), each scan its own seeded draw.
    protocol : {"paper", "full", "identification"}
        ``"paper"``: the expressions at one intensity (with the neutral
        scans); ``"full"``: every scan of the selected subjects, all
        expressions and intensities (``expressions`` and ``intensity`` are
        then not used).  Either way the neutral scans are the queries.
        ``"identification"``: closed-set identification and verification
        (:mod:`tprl.evaluation`): the gallery is the first neutral scan of
        each subject, the probes every other selected scan (``expressions``
        at the ``intensity`` levels); only gallery x probe distances are
        computed.
    distractors : int
        Identification: this many more subjects (the next ones of the
        source) join the gallery with their neutral scan only.
    gallery_fallback : {"first", "skip", "error"}
        Identification: a subject with no neutral scan gets its first scan
        as its gallery scan (reported), is left out of the gallery (its probes
        then count as open-set misses, reported), or stops the study.
    bootstrap_resamples : int
        Identification: resamples of the subjects for the 95% intervals
        (seeded by ``seed``).
    jobs : int
        Worker processes for describing the scans and for the ICP distance
        matrices (joblib); the numbers do not depend on it.
    scheduler : str, optional
        A Dask scheduler address (``tcp://host:8786``): the ICP distance
        matrices are computed there in blocks (:mod:`tprl.pairwise`).
    dask_local : int, optional
        Start a local Dask cluster of this many workers for the distance matrices.
    cache : bool
        Keep the pre-processed meshes, the potentials, the descriptors and the
        distance pairs in a content-keyed cache (:mod:`tprl.cache`), so that a
        re-run, a run that changes only ``lines``, or a run on more scans,
        reuses what did not change.
    cache_dir : str, optional
        Where the cache lives: else ``TPRL_CACHE_DIR``, else the user's cache folder.
    weights : str, optional
        Weights of the curve matchers: ``"upper"`` (the fixed upper face),
        ``"builtin"`` (shipped with tprl: fitted on built-in faces of seed 100,
        for K = 20 and M = 36), a ``.npz`` written by ``tprl fit-weights``
        (learned on a training population, with the impostor statistics that
        normalize the fusion and the model of ``fusion_learned``), or None (uniform).

    Examples
    --------
    >>> config = StudyConfig.from_options(subjects=2, target_vertices=3000, levels=8, curve_trim=0.1)
    >>> config.preprocess.target_vertices, config.descriptor.levels, config.match.trim
    (3000, 8, 0.1)
    >>> StudyConfig().preprocess == PreprocessConfig()  # the same pre-processing as tprl describe's
    True
    """

    source: str = option("synthetic", choices=SOURCES, help="where the faces come from")
    data_dir: str | None = option(None, help="the SFM folder (else TPRL_SFM_DIR), or the BU-3DFE / Bosphorus / "
                                             "FRGC root")
    manifest: str | None = option(None, help="a CSV with columns mesh,landmarks,subject,expression")
    subjects: int | None = option(None, help="the first N subjects",
                                  default_text=f"{GENERATED_SUBJECTS} of a generated population, every subject of a "
                                               "database or manifest")
    expressions: tuple = option(("NE", "HA", "SU", "AN", "DI"), help="comma-separated BU-3DFE codes")
    intensity: int | tuple = option(4, help="intensity of the expressive scans, 1-4, or several for the "
                                            "identification protocol, e.g. 2,4")
    seed: int = option(0, help="seed of the generated populations")
    preprocess: PreprocessConfig = option(PreprocessConfig(), help="how every scan is pre-processed")
    descriptor: DescriptorConfig = option(DescriptorConfig(), help="how every face is described")
    match: MatchConfig = option(MatchConfig(), help="how the curve matchers compare faces")
    mesh_icp_points: int = option(2000, help="the whole-surface baseline's ICP runs on this many vertices per face")
    baselines: bool = option(True, help="also compute the baselines", flag_help="only the 3PRL metrics")
    metrics: tuple | None = option(None, help="comma-separated metrics to compute, e.g. hausdorff,indexed "
                                              "(default: hausdorff, indexed and the baselines)")
    skip_bad: bool = option(False, help="report and skip scans that cannot be read or described (or where no face "
                                        "is found)")
    landmarks: str = option("given", choices=LANDMARK_SOURCES,
                            help="reference points: the data's own (given) or detected from the geometry (auto)")
    artifacts: str | None = option(None, choices=ARTIFACT_PRESETS,
                                   help="give the generated faces raw-scan artifacts (spikes, holes, coarse "
                                        "resampling, any pose)")
    protocol: str = option("paper", choices=PROTOCOLS,
                           help="paper: the expressions at one intensity; full: every scan of the subjects; "
                                "identification: a neutral gallery against every other scan (see tprl benchmark)")
    distractors: int = option(0, help="identification: this many more subjects join the gallery with their "
                                      "neutral scan only")
    gallery_fallback: str = option("first", choices=GALLERY_FALLBACKS,
                                   help="identification: a subject with no neutral scan gets its first scan as "
                                        "gallery scan, is left out of the gallery, or stops the study")
    bootstrap_resamples: int = option(1000, help="identification: bootstrap resamples of the 95% intervals")
    jobs: int = option(1, help="worker processes for describing the faces and the ICP matrices")
    scheduler: str | None = option(None, help="compute the distance matrices on this Dask scheduler "
                                              "(tcp://HOST:PORT)")
    dask_local: int | None = option(None, metavar="N", help="... on a local Dask cluster of N workers")
    cache: bool = option(True, help="keep meshes, potentials, descriptors and distance pairs in the cache",
                         flag_help="do not use the cache")
    cache_dir: str | None = option(None, help="where cached meshes, potentials, descriptors and pairs live "
                                              "(default $TPRL_CACHE_DIR, else the user's cache folder)")
    weights: str | None = option(None, help="curve matchers: weights fitted by tprl fit-weights (W.npz), 'builtin' "
                                            "(shipped, fitted on built-in faces of seed 100) or 'upper' (the fixed "
                                            "upper face); default uniform")
    score_norm: tuple = option((), help="also measure every metric normalized by a cohort of training faces: "
                                        "comma-separated of z, t, s, as (see tprl.normalization)",
                               default_text="none")
    cohort_source: str | None = option(None, choices=SOURCES,
                                       help="score normalization: where the cohort's faces come from (a training "
                                            "population, never the test's people)")
    cohort_data_dir: str | None = option(None, help="score normalization: the cohort's SFM or database folder")
    cohort_manifest: str | None = option(None, help="score normalization: the cohort's manifest CSV")
    cohort_subjects: int = option(30, help="score normalization: the cohort's first N subjects")
    cohort_seed: int = option(100, help="score normalization: seed of a generated cohort population (not a "
                                        "seed of the test)")
    cohort_expressions: tuple = option(("NE",), help="score normalization: the cohort's scans (BU-3DFE codes, "
                                                     "at the study's intensities)")
    cohort_top_k: int = option(10, help="adaptive S-norm (as): each face's statistics over its N nearest cohort "
                                        "faces")

    def __post_init__(self):
        for name, cls in (("preprocess", PreprocessConfig), ("descriptor", DescriptorConfig), ("match", MatchConfig)):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__} "
                                f"(StudyConfig.from_options takes its options by flat key)")
        if self.source not in SOURCES:
            raise ConfigError(f"source must be one of {', '.join(SOURCES)}; got {self.source!r}")
        if self.source == "manifest" and not self.manifest:
            raise ConfigError("source 'manifest' needs a manifest CSV (--manifest FILE.csv)")
        if self.source in ("bu3dfe", "bosphorus", "frgc") and not self.data_dir:
            raise ConfigError(f"source {self.source!r} needs the database folder (--data-dir DIR)")
        if self.landmarks not in LANDMARK_SOURCES:
            raise ConfigError(f"landmarks must be one of {', '.join(LANDMARK_SOURCES)}; got {self.landmarks!r}")
        if self.artifacts is not None:
            if self.artifacts not in ARTIFACT_PRESETS:
                raise ConfigError(f"artifacts must be one of {', '.join(ARTIFACT_PRESETS)} (or none); "
                                  f"got {self.artifacts!r}")
            if self.source not in ("synthetic", "sfm"):
                raise ConfigError(f"artifacts are added to generated faces (synthetic, sfm), not to {self.source!r}")
        if self.subjects is not None and (isinstance(self.subjects, bool) or
                                          not isinstance(self.subjects, numbers.Integral) or self.subjects < 1):
            raise ConfigError(f"subjects must be a positive integer (or none: the source's default), "
                              f"got {self.subjects!r}")
        expressions = tuple(e.strip().upper() for e in _names("expressions", self.expressions))
        bad = [e for e in expressions if e not in EXPRESSIONS]
        if bad or not expressions:
            raise ConfigError(f"expressions must be BU-3DFE codes from {', '.join(EXPRESSIONS)}, "
                              f"got {self.expressions!r}")
        object.__setattr__(self, "expressions", expressions)
        object.__setattr__(self, "intensity", _intensity(self.intensity))
        for name in ("distractors", "bootstrap_resamples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < (name != "distractors"):
                raise ConfigError(f"{name} must be a {'non-negative' if name == 'distractors' else 'positive'} "
                                  f"integer, got {value!r}")
        if self.gallery_fallback not in GALLERY_FALLBACKS:
            raise ConfigError(f"gallery_fallback must be one of {', '.join(GALLERY_FALLBACKS)}; "
                              f"got {self.gallery_fallback!r}")
        if self.distractors and self.protocol != "identification":
            raise ConfigError(f"distractors are for the identification protocol, not {self.protocol!r}")
        if self.metrics is not None:
            names = tuple(dict.fromkeys(m.strip() for m in _names("metrics", self.metrics)))
            bad = [m for m in names if m not in METRIC_NAMES]
            if bad or not names:
                raise ConfigError(f"metrics must be names from {', '.join(METRIC_NAMES)}, got {self.metrics!r}")
            object.__setattr__(self, "metrics", names)
        if self.protocol not in PROTOCOLS:
            raise ConfigError(f"protocol must be one of {', '.join(PROTOCOLS)}; got {self.protocol!r}")
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, numbers.Integral) or self.jobs < 1:
            raise ConfigError(f"jobs must be a positive integer, got {self.jobs!r}")
        if self.scheduler is not None and self.dask_local is not None:
            raise ConfigError("give at most one of scheduler and dask_local")
        if self.dask_local is not None and (isinstance(self.dask_local, bool) or self.dask_local < 1):
            raise ConfigError(f"dask_local must be a positive number of workers, got {self.dask_local!r}")
        target = self.preprocess.target_vertices
        if target is not None and target < MIN_TARGET_VERTICES:
            raise ConfigError(f"target_vertices must be at least {MIN_TARGET_VERTICES}, got {target!r}")
        for name in ("data_dir", "manifest", "scheduler", "cache_dir", "weights"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise ConfigError(f"{name} must be a path (a string), got {value!r}")
        if self.weights is not None and not isinstance(self.weights, str):
            object.__setattr__(self, "weights", str(self.weights))
        self._check_score_norm()

    def _check_score_norm(self) -> None:
        norms = tuple(dict.fromkeys(n.strip().lower() for n in _names("score_norm", self.score_norm) if n.strip()))
        norms = tuple(n for n in norms if n != "none")
        bad = [n for n in norms if n not in SCORE_NORMS]
        if bad:
            raise ConfigError(f"score_norm must be names from {', '.join(SCORE_NORMS)}, got {self.score_norm!r}")
        object.__setattr__(self, "score_norm", norms)
        for name in ("cohort_data_dir", "cohort_manifest"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, (str, os.PathLike)):
                raise ConfigError(f"{name} must be a path (a string), got {value!r}")
        check_count("cohort_subjects", self.cohort_subjects, 1, 10**6)
        check_count("cohort_seed", self.cohort_seed, 0, 2**32 - 1)
        check_count("cohort_top_k", self.cohort_top_k, 2, 10**6)
        expressions = tuple(e.strip().upper() for e in _names("cohort_expressions", self.cohort_expressions))
        if not expressions or any(e not in EXPRESSIONS for e in expressions):
            raise ConfigError(f"cohort_expressions must be BU-3DFE codes from {', '.join(EXPRESSIONS)}, "
                              f"got {self.cohort_expressions!r}")
        object.__setattr__(self, "cohort_expressions", expressions)
        if not norms:
            return
        if self.cohort_source is None:
            raise ConfigError(f"score normalization {', '.join(norms)} needs a cohort of training faces: give "
                              f"cohort_source (--cohort-source), e.g. synthetic (built-in faces of seed "
                              f"{self.cohort_seed})")
        if self.cohort_source not in SOURCES:
            raise ConfigError(f"cohort_source must be one of {', '.join(SOURCES)}; got {self.cohort_source!r}")
        if self.cohort_source == "manifest" and not self.cohort_manifest:
            raise ConfigError("cohort_source 'manifest' needs the cohort's manifest CSV (--cohort-manifest FILE.csv)")
        if self.cohort_source in ("bu3dfe", "bosphorus", "frgc") and not self.cohort_data_dir:
            raise ConfigError(f"cohort_source {self.cohort_source!r} needs its folder (--cohort-data-dir DIR)")
        if self.cohort_source == self.source and self.source in ("synthetic", "sfm") and \
                self.cohort_seed == self.seed:
            raise ConfigError(f"the cohort would be the test's own faces ({self.source}, seed {self.seed}): give "
                              f"the cohort another seed (cohort_seed), one no test uses")
        symmetric = self.protocol != "identification"
        if symmetric and any(n in ("z", "t") for n in norms):
            raise ConfigError(f"the {self.protocol!r} protocol compares every scan with every other (a symmetric "
                              f"matrix, no gallery or probe side): use score_norm s or as, not z or t")

    @classmethod
    def from_options(cls, **options) -> "StudyConfig":
        """A study from options by flat key (see :data:`STUDY_OPTIONS`), as a TOML ``[study]`` table gives them.

        Parameters
        ----------
        **options
            Fields of the study; fields of its nested configs by flat key
            (``levels=8``, ``target_vertices=3000``, ``curve_trim=0.1``), or a
            nested config's table under its name (``descriptor={"levels": 8}``);
            ``raw=True`` starts the pre-processing from
            :meth:`PreprocessConfig.for_raw_scans() <tprl.preprocess.PreprocessConfig.for_raw_scans>`,
            the other pre-processing options laid over it.

        Raises
        ------
        ValueError
            An unknown option (the message lists the known ones), an option
            given twice, or a bad value.
        """
        flat = flat_study_options(options)
        raw = flat.pop("raw", False)
        if not is_bool(raw):
            raise ConfigError(f"raw must be true or false, got {raw!r}")
        own, nested = {}, {name: {} for name in _NESTED}
        for name, value in flat.items():
            o = STUDY_OPTIONS[name]
            (own if o.section is None else nested[o.section])[o.field] = value
        preprocess = (PreprocessConfig.for_raw_scans if raw else PreprocessConfig)(**nested["preprocess"])
        return cls(**own, preprocess=preprocess, descriptor=DescriptorConfig(**nested["descriptor"]),
                   match=MatchConfig(**nested["match"]))

    def metric_names(self) -> tuple:
        """The metrics the study computes, in order."""
        if self.metrics is not None:
            return self.metrics
        return ("hausdorff", "indexed") + (_BASELINES if self.baselines else ())

    def measured_names(self) -> tuple:
        """:meth:`metric_names`, each followed by its score normalizations (``fusion+s``), as the study reports them."""
        return tuple(n for m in self.metric_names()
                     for n in (m, *(normalized_name(m, norm) for norm in self.score_norm)))

    @property
    def intensities(self) -> tuple:
        """The intensity levels of the expressive scans, as a tuple."""
        return self.intensity if isinstance(self.intensity, tuple) else (self.intensity,)

    def representations(self) -> tuple:
        """The descriptors each scan needs for :meth:`metric_names` (``"3prl"`` also gives the frames)."""
        metrics = self.metric_names()
        needed = [m for m in ("baseline_levels", "baseline_radial", "baseline_unipolar") if m in metrics]
        return ("3prl", *needed)

    def to_dict(self) -> dict:
        """The config as JSON-able data: the study's fields, and ``preprocess``, ``descriptor``, ``match`` as tables."""
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d) -> "StudyConfig":
        """The inverse of :meth:`to_dict`; also takes flat keys as :meth:`from_options` does (a TOML ``[study]``)."""
        return cls.from_options(**dict(d))


def flat_study_options(data) -> dict:
    """Study options given flat, by nested table (``[study.descriptor]``) or both, as flat keys (:data:`STUDY_OPTIONS`).

    Raises
    ------
    ValueError
        An unknown key (the message lists the known ones), or an option given twice.
    """
    return flatten_options(data, STUDY_OPTIONS, what="study")


_NESTED = nested_configs(StudyConfig)
#: Every study option by flat key (its TOML key; ``--key-with-dashes`` its flag), with its help and default:
#: the study's fields, the fields of its nested configs, and ``raw``.
STUDY_OPTIONS = config_options(StudyConfig, RAW_OPTION)


def _names(name, value) -> list:
    """A list of names given as a sequence of strings or as one comma-separated string."""
    if isinstance(value, str):
        return value.split(",")
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{name} must be names separated by commas, or a list of names; got {value!r}")
    return list(value)


def _intensity(value):
    """An intensity (1-4), or several (a sequence or ``"2,4"``) as a sorted tuple; one is kept as an int."""
    if isinstance(value, str):
        try:
            value = [int(v) for v in value.split(",") if v.strip()]
        except ValueError:
            raise ConfigError(f"intensity must be 1-4 or a comma-separated list of them, got {value!r}") from None
    values = [value] if isinstance(value, numbers.Integral) and not isinstance(value, bool) else list(
        value if isinstance(value, (list, tuple)) else [value])
    if not values or any(isinstance(v, bool) or v not in (1, 2, 3, 4) for v in values):
        raise ConfigError(f"intensity must be 1, 2, 3 or 4 (or several of them), got {value!r}")
    values = tuple(sorted({int(v) for v in values}))
    return values[0] if len(values) == 1 else values
