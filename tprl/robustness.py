"""Robustness of 3PRL: how far the points move when the landmarks, the surface or the mesh change.

The three-polar papers claim that summing the potentials of three reference
points makes the representation stable: an error on one landmark moves the
level curves less than it would move the levels of a single (unipolar)
potential.  :func:`run_robustness` measures that on the study's faces
(:class:`~tprl.study.StudyConfig`), for the three-polar representation (the
paper's, :class:`~tprl.descriptor.DescriptorConfig` defaults) and the unipolar
baseline (``reference=("nose_tip",), axis="surface"``, as in the study):

``landmarks``
    Every reference point (right eye outer corner, left eye outer corner,
    nose tip) is moved independently by
    :func:`~tprl.data.artifacts.displace_on_surface` with
    standard deviation ``sigma`` mm.  Both representations see the same
    moved points: the unipolar potential uses only the nose tip, but its
    radial frame is built from all three points.
``noise``
    Gaussian noise of ``sigma_n`` mm along the vertex normals
    (:func:`tprl.data.artifacts.surface_noise`) is added to the pre-processed
    face; the landmarks are the clean ones, projected onto the noisy surface.
``resolution``
    The raw face is pre-processed (remeshed) to each target vertex count; the
    reference is the highest count.  The landmarks are carried over to each
    remeshed surface by the pre-processing, as in every study (each moves to
    its nearest vertex, so part of the effect is that snap).

For each setting the *point displacement* (:func:`point_displacement`) is the
mean distance, in mm, between corresponding 3PRL points ``(k, j)`` present in
both the reference and the perturbed descriptor.  There is no re-alignment:
both are on the same face in the same coordinates, so the distance is what
the perturbation did to the points.  It is averaged over scans and trials
(:class:`DisplacementStats`), with the fraction of the points that stayed
present.  The *retrieval effect* (:class:`RetrievalEffect`) reruns the
study's retrieval (Hausdorff metric, :func:`tprl.retrieval.retrieval_measures`)
with every face perturbed the same way (trial 0 of each setting).

Randomness
----------
Every draw comes from ``numpy.random.default_rng([seed, scan, trial, stream])``
(``stream`` 0 for the landmarks, 1 for the mesh noise), made afresh for each
setting: within a trial every sigma scales the same standard normal draws
(common random numbers), so a larger sigma moves the points further along the
same directions, and the same config always gives the same numbers.

The perturbations live with the other artifacts (:mod:`tprl.data.artifacts`),
the figure in :func:`tprl.viz.plot_robustness` and the command in
:mod:`tprl.cli.robustness`; this module measures, runs and reports.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

import igl
import numpy as np

from . import __version__
from .data.artifacts import displace_on_surface, surface_noise
from .data.scan import FaceDataset
from .descriptor import Descriptor, describe
from .config import config_from_dict, config_to_dict
from .distances import distance_matrix
from .errors import ConfigError, ConfigTypeError, TprlError
from .mesh import REFERENCE_LANDMARKS, FaceMesh
from .preprocess import MIN_TARGET_VERTICES, preprocess
from .retrieval import retrieval_measures
from .study import StudyConfig, no_progress, each_scan, load_source

__all__ = [
    "REPRESENTATIONS",
    "SETTINGS",
    "RobustnessConfig",
    "PointDisplacement",
    "DisplacementStats",
    "RetrievalEffect",
    "RobustnessResult",
    "displace_on_surface",
    "point_displacement",
    "representation_configs",
    "run_robustness",
    "write_robustness",
]

log = logging.getLogger("tprl.robustness")

#: The representations compared.
REPRESENTATIONS = ("three_polar", "unipolar")
#: The perturbations, and the unit of each one's values.
SETTINGS = ("landmarks", "noise", "resolution")
#: The perturbations' names in tables and figures.
SETTING_TITLES = {"landmarks": "landmark sigma", "noise": "mesh noise", "resolution": "resolution"}
_LANDMARK_STREAM, _NOISE_STREAM = 0, 1

#: ``tprl robustness --quick``: the study options and the perturbations of a small first run.
QUICK_STUDY = {"subjects": 2, "expressions": ("NE", "HA", "SU"), "target_vertices": 3000, "levels": 8, "lines": 12}
QUICK_OPTIONS = {"sigmas": (0.0, 2.0, 5.0), "noise_sigmas": (0.0, 0.5), "resolutions": (2000, 3000), "trials": 1}


# -- how far the 3PRL points moved --------------------------------------------


@dataclass(frozen=True)
class PointDisplacement:
    """How far the 3PRL points of one descriptor moved from a reference descriptor of the same face.

    Attributes
    ----------
    mean, max : float
        Mean and largest distance (mm) between corresponding points ``(k, j)``
        present in both.
    present : float
        Fraction of the reference's points that are present in both.
    center : float
        Distance (mm) between the two centers C_e.
    axis_tilt : float
        Angle (degrees) between the two radial axes.
    """

    mean: float
    max: float
    present: float
    center: float
    axis_tilt: float


def point_displacement(reference: Descriptor, moved: Descriptor) -> PointDisplacement:
    """How far the 3PRL points moved, with no re-alignment (both descriptors in the same coordinates).

    Parameters
    ----------
    reference, moved : Descriptor
        Of the same face, with the same (K, M).

    Returns
    -------
    PointDisplacement

    Raises
    ------
    ValueError
        If the two descriptors have different shapes.
    TprlError
        If no point is present in both.
    """
    if not isinstance(reference, Descriptor) or not isinstance(moved, Descriptor):
        raise TypeError(f"point_displacement compares two Descriptors, got {type(reference).__name__} and "
                        f"{type(moved).__name__}")
    if reference.mask.shape != moved.mask.shape:
        raise ValueError(f"descriptors of different shapes (K, M): {reference.mask.shape} and {moved.mask.shape}")
    both = reference.mask & moved.mask
    if not both.any():
        raise TprlError(f"no 3PRL point is present in both descriptors ({reference.n_found} and {moved.n_found} "
                        "points found)")
    d = np.linalg.norm(reference.points[both] - moved.points[both], axis=1)
    cos = float(np.clip(reference.frame[2] @ moved.frame[2], -1.0, 1.0))
    return PointDisplacement(float(d.mean()), float(d.max()), float(both.sum() / max(reference.n_found, 1)),
                             float(np.linalg.norm(reference.center - moved.center)), math.degrees(math.acos(cos)))


# -- configuration -----------------------------------------------------------


def _values(name, value, *, integer=False, minimum=0.0):
    """A config list (tuple, list or comma-separated string) as a sorted tuple, checked."""
    items = [v.strip() for v in value.split(",") if v.strip()] if isinstance(value, str) else list(value)
    out = []
    for item in items:
        if isinstance(item, str):
            try:
                item = int(item) if integer else float(item)
            except ValueError:
                raise ConfigError(f"{name} must hold {'integers' if integer else 'numbers'}, got {item!r}") from None
        if isinstance(item, bool) or not isinstance(item, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{name} must hold numbers, got {item!r}")
        if integer and item != int(item):
            raise ConfigError(f"{name} must hold integers, got {item!r}")
        if not math.isfinite(item) or item < minimum:
            unit = "vertex counts" if integer else "numbers of mm"
            raise ConfigError(f"{name} must hold finite {unit} >= {minimum:g}, got {item!r}")
        out.append(int(item) if integer else float(item))
    repeated = sorted({v for v in out if out.count(v) > 1})
    if repeated:
        raise ConfigError(f"{name} repeats the value {repeated[0]!r}")
    return tuple(sorted(out))


@dataclass(frozen=True)
class RobustnessConfig:
    """What :func:`run_robustness` perturbs, and on which faces.

    Parameters
    ----------
    study : StudyConfig
        The faces (source, subjects, expressions, intensity), their
        pre-processing (``study.preprocess``; each resolution replaces its
        ``target_vertices``) and how they are described (``study.descriptor``).
        Its baseline options are not used.
    sigmas : tuple of float
        Standard deviations (mm) of the landmark displacement (sorted).
    noise_sigmas : tuple of float
        Standard deviations (mm) of the vertex noise; empty skips the noise.
    resolutions : tuple of int
        Remeshing target vertex counts; the highest is the reference; empty
        skips the resolution experiment.
    trials : int
        Random draws per scan and setting (landmarks and noise).
    retrieval : bool
        Also rerun the retrieval for every setting.
    seed : int
        Seeds the perturbations (the faces are seeded by ``study.seed``).
    """

    study: StudyConfig = StudyConfig(baselines=False)
    sigmas: tuple = (0.0, 1.0, 2.0, 3.0, 5.0)
    noise_sigmas: tuple = (0.0, 0.2, 0.5, 1.0)
    resolutions: tuple = (4000, 8000, 12000)
    trials: int = 3
    retrieval: bool = True
    seed: int = 0

    def __post_init__(self):
        if isinstance(self.study, dict):
            object.__setattr__(self, "study", StudyConfig.from_dict({"baselines": False, **self.study}))
        if not isinstance(self.study, StudyConfig):
            raise TypeError(f"study must be a StudyConfig, got {type(self.study).__name__}")
        object.__setattr__(self, "sigmas", _values("sigmas", self.sigmas))
        object.__setattr__(self, "noise_sigmas", _values("noise_sigmas", self.noise_sigmas))
        object.__setattr__(self, "resolutions", _values("resolutions", self.resolutions, integer=True,
                                                        minimum=MIN_TARGET_VERTICES))
        if not self.sigmas:
            raise ConfigError("sigmas must hold at least one landmark displacement (mm), e.g. 0,1,2,3,5")
        for name in ("trials", "seed"):
            value = getattr(self, name)
            low = 1 if name == "trials" else 0
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                what = "a positive integer" if name == "trials" else "an integer >= 0"
                raise ConfigError(f"{name} must be {what}, got {value!r}")
        if not isinstance(self.retrieval, (bool, np.bool_)):
            raise ConfigTypeError(f"retrieval must be True or False, got {self.retrieval!r}")

    def to_dict(self) -> dict:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d) -> "RobustnessConfig":
        return config_from_dict(cls, d, what="robustness", nested={"study": {"baselines": False}})


def representation_configs(study: StudyConfig) -> dict:
    """The three-polar and unipolar descriptor configs of a study (the unipolar one as in its baseline)."""
    return {"three_polar": study.descriptor,
            "unipolar": dataclasses.replace(study.descriptor, reference=("nose_tip",), axis="surface")}


# -- results -----------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DisplacementStats:
    """The point displacement of one setting and representation, over scans and trials.

    Attributes
    ----------
    setting : str
        One of :data:`SETTINGS`.
    value : float or int
        Sigma (mm), noise sigma (mm) or target vertex count.
    representation : str
        One of :data:`REPRESENTATIONS`.
    mean, std, median : float
        Mean, standard deviation and median (mm), over the (scan, trial)
        pairs, of each pair's mean point displacement.  A few pairs whose
        radial frame turned (or whose radial curves set off the wrong way)
        can dominate the mean; the median shows the typical pair.
    max : float
        The largest single point displacement (mm).
    present : float
        Mean fraction of the reference points present in both descriptors.
    center, axis_tilt : float
        Mean displacement of C_e (mm) and mean tilt of the radial axis (degrees).
    samples : (n_scans, n_trials) float64
        Each pair's mean point displacement; NaN where the perturbed face
        could not be described (counted in ``failures``, the reason in
        :attr:`RobustnessResult.failures`).
    failures : int
    """

    setting: str
    value: float
    representation: str
    mean: float
    std: float
    median: float
    max: float
    present: float
    center: float
    axis_tilt: float
    samples: np.ndarray
    failures: int

    @property
    def n(self) -> int:
        """Pairs measured."""
        return int(np.isfinite(self.samples).sum())

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "samples"}
        d["n"] = self.n
        d["samples"] = [[None if not np.isfinite(v) else float(v) for v in row] for row in self.samples]
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


@dataclass(frozen=True)
class RetrievalEffect:
    """The study's retrieval with every face perturbed by one setting.

    Attributes
    ----------
    setting, value, representation
        As in :class:`DisplacementStats`.
    measures : dict or None
        ``retrieval_errors``, ``retrieval_queries``, ``precision``, ``rank1``,
        ``map``, ``eer`` (Hausdorff metric); None if it could not be measured.
    error : str or None
        Why not (a face that could not be described under the setting).
    """

    setting: str
    value: float
    representation: str
    measures: dict | None
    error: str | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class RobustnessResult:
    """What :func:`run_robustness` measured.

    Attributes
    ----------
    config : RobustnessConfig
    scans : tuple of str
        The scans, in the order of the sample rows.
    displacements : tuple of DisplacementStats
        Per setting, value and representation.
    retrieval : tuple of RetrievalEffect
        The same (empty without ``config.retrieval``).
    landmark_shift : dict of float to float
        Per sigma, the mean distance (mm) the reference points actually moved.
    failures : tuple of dict
        Perturbed faces that could not be described: ``scan``, ``setting``,
        ``value``, ``trial``, ``representation``, ``reason``.
    skipped : list of (str, str)
        Scans left out (``study.skip_bad``), and why.
    seconds : dict
    """

    config: RobustnessConfig
    scans: tuple
    displacements: tuple
    retrieval: tuple
    landmark_shift: dict
    failures: tuple
    skipped: list
    seconds: dict

    def displacement(self, setting: str, value, representation: str) -> DisplacementStats:
        """The :class:`DisplacementStats` of one setting value and representation."""
        for d in self.displacements:
            if (d.setting, d.value, d.representation) == (setting, value, representation):
                return d
        raise KeyError(f"no displacement measured for {setting}={value!r}, {representation}")

    def retrieval_effect(self, setting: str, value, representation: str) -> RetrievalEffect:
        """The :class:`RetrievalEffect` of one setting value and representation."""
        for r in self.retrieval:
            if (r.setting, r.value, r.representation) == (setting, value, representation):
                return r
        raise KeyError(f"no retrieval measured for {setting}={value!r}, {representation}")

    def to_dict(self) -> dict:
        """The content of ``robustness.json``."""
        return {
            "tprl_version": __version__,
            "config": self.config.to_dict(),
            "scans": list(self.scans),
            "landmark_shift": [{"sigma": s, "mean": m} for s, m in self.landmark_shift.items()],
            "displacements": [d.to_dict() for d in self.displacements],
            "retrieval": [r.to_dict() for r in self.retrieval],
            "failures": list(self.failures),
            "skipped": [{"item": item, "reason": reason} for item, reason in self.skipped],
            "seconds": self.seconds,
        }

    def _rows(self):
        c = self.config
        for setting, values in (("landmarks", c.sigmas), ("noise", c.noise_sigmas), ("resolution", c.resolutions)):
            for value in values:
                yield setting, value

    def table(self) -> str:
        """A plain-text table: point displacement and retrieval per setting, three-polar vs unipolar."""
        head = (f"{'perturbation':<15} {'value':>8} {'moved':>6} | {'3-polar mm':>14} {'median':>6} {'kept':>5} "
                f"{'unipolar mm':>14} {'median':>6} {'kept':>5}")
        if self.retrieval:
            head += f" | {'3-polar wrong rank1   mAP   EER':>31} | {'unipolar wrong rank1   mAP   EER':>32}"
        lines = [head, "-" * len(head)]
        for setting, value in self._rows():
            moved = self.landmark_shift.get(value) if setting == "landmarks" else None
            row = f"{SETTING_TITLES[setting]:<15} {_value_text(setting, value):>8} " + \
                  (f"{moved:6.2f}" if moved is not None else f"{'':>6}")
            for k, rep in enumerate(REPRESENTATIONS):
                d = self.displacement(setting, value, rep)
                row += (" | " if k == 0 else " ") + f"{_mean_std(d)} {_number(d.median, 6, 3)} {_number(d.present, 5, 3)}"
            if self.retrieval:
                for rep in REPRESENTATIONS:
                    row += " | " + _measures_text(self.retrieval_effect(setting, value, rep))
            lines.append(row)
        lines.append("mm: mean (std) and median over scans x trials of the mean distance of corresponding 3PRL "
                     "points; kept: fraction of points still present; moved: mean landmark shift (mm)")
        return "\n".join(lines)


def _number(value, width, digits) -> str:
    return f"{value:{width}.{digits}f}" if np.isfinite(value) else f"{'n/a':>{width}}"


def _mean_std(d: DisplacementStats) -> str:
    if not np.isfinite(d.mean):
        return f"{'n/a':>14}"
    return f"{d.mean:6.3f} ({d.std:4.2f})".rjust(14)


def _measures_text(effect: RetrievalEffect) -> str:
    if effect.measures is None:
        return f"{'failed':>31}"
    m = effect.measures
    return f"{m['retrieval_errors']:>4d}/{m['retrieval_queries']:<4d} {m['rank1']:5.3f} {m['map']:5.3f} {m['eer']:5.3f}"


def _value_text(setting, value) -> str:
    return f"{value:d}" if setting == "resolution" else f"{value:g} mm"


# -- the experiment ----------------------------------------------------------


def _rng(seed, scan, trial, stream):
    return np.random.default_rng([seed, scan, trial, stream])


def _preprocess(mesh, study: StudyConfig, target=None):
    """The study's pre-processing of ``mesh``, remeshed to ``target`` vertices if given."""
    return preprocess(mesh, study.preprocess, **({} if target is None else {"target_vertices": target})).mesh


class _Scan:
    """The measures of one scan: displacements per (setting, value, representation, trial), kept descriptors."""

    def __init__(self, key, config: RobustnessConfig, representations: dict):
        self.key = key
        self.config = config
        self.representations = representations
        self.shifts = {}  # (setting, value, rep) -> list over trials of PointDisplacement or None
        self.kept = {}  # (setting, value, rep) -> Descriptor of trial 0
        self.failures = []
        self.landmark_shift = {s: [] for s in config.sigmas}

    def measure(self, setting, value, trial, mesh, reference, *, keep):
        for rep, description in self.representations.items():
            slot = self.shifts.setdefault((setting, value, rep), [None] * self.config.trials)
            try:
                moved = describe(mesh, description)
                slot[trial] = point_displacement(reference[rep], moved)
            except TprlError as exc:
                self.failures.append({"scan": self.key, "setting": setting, "value": value, "trial": trial,
                                      "representation": rep, "reason": str(exc)})
                log.warning("%s, %s=%s, trial %d, %s: %s", self.key, setting, value, trial, rep, exc)
                continue
            if keep:
                self.kept[(setting, value, rep)] = moved


def _measure_scan(scan, index, config: RobustnessConfig, representations) -> _Scan:
    """Every perturbation of one scan (raises if the clean face cannot be described)."""
    study = config.study
    raw = scan.mesh
    clean = _preprocess(raw, study)
    reference = {rep: describe(clean, description) for rep, description in representations.items()}
    out = _Scan(scan.key, config, representations)
    marks = clean.landmark_points(REFERENCE_LANDMARKS)
    for trial in range(config.trials):
        for sigma in config.sigmas:
            moved = displace_on_surface(clean, marks, sigma, _rng(config.seed, index, trial, _LANDMARK_STREAM))
            out.landmark_shift[sigma].extend(np.linalg.norm(moved - marks, axis=1))
            mesh = clean.with_landmarks(dict(zip(REFERENCE_LANDMARKS, moved)))
            out.measure("landmarks", sigma, trial, mesh, reference, keep=trial == 0)
        for noise in config.noise_sigmas:
            if noise == 0:
                mesh = clean
            else:
                V = surface_noise(clean.V, clean.F, noise, _rng(config.seed, index, trial, _NOISE_STREAM))
                projected = igl.point_mesh_squared_distance(marks, V, clean.F)[2]
                mesh = FaceMesh(V, clean.F, {**clean.landmarks, **dict(zip(REFERENCE_LANDMARKS, projected))},
                                clean.name)
            out.measure("noise", noise, trial, mesh, reference, keep=trial == 0)
    if config.resolutions:
        _measure_resolutions(out, raw, study, config.resolutions, clean, reference)
    return out


def _measure_resolutions(out: _Scan, raw, study: StudyConfig, resolutions, clean, reference):
    """The 3PRL points at each resolution against those at the highest one (``clean`` is reused at its own)."""
    described = {}  # target -> {rep: Descriptor or TprlError}, or a TprlError if remeshing failed
    for target in resolutions:
        if target == study.preprocess.target_vertices:
            described[target] = dict(reference)
            continue
        try:
            mesh = _preprocess(raw, study, target)
        except TprlError as exc:
            described[target] = TprlError(f"remeshing to {target} vertices: {exc}")
            continue
        described[target] = {}
        for rep, description in out.representations.items():
            try:
                described[target][rep] = describe(mesh, description)
            except TprlError as exc:
                described[target][rep] = exc
    top = resolutions[-1]
    for target in resolutions:
        for rep in out.representations:
            slot = out.shifts.setdefault(("resolution", target, rep), [None])
            try:
                pair = []
                for at in (top, target):
                    d = described[at] if isinstance(described[at], TprlError) else described[at][rep]
                    if isinstance(d, TprlError):
                        raise TprlError(f"at {at} vertices: {d}")
                    pair.append(d)
                slot[0] = point_displacement(*pair)
            except TprlError as exc:
                out.failures.append({"scan": out.key, "setting": "resolution", "value": target, "trial": 0,
                                     "representation": rep, "reason": str(exc)})
                log.warning("%s, resolution %d, %s: %s", out.key, target, rep, exc)
                continue
            out.kept[("resolution", target, rep)] = pair[1]


def _stats(setting, value, rep, rows) -> DisplacementStats:
    """Aggregate the per-(scan, trial) displacements (``rows``: per scan, a list over trials)."""
    flat = [p for row in rows for p in row if p is not None]
    samples = np.array([[np.nan if p is None else p.mean for p in row] for row in rows], dtype=np.float64)
    failures = sum(p is None for row in rows for p in row)
    if not flat:
        nan = float("nan")
        return DisplacementStats(setting, value, rep, nan, nan, nan, nan, nan, nan, nan, samples, failures)
    means = np.array([p.mean for p in flat])
    return DisplacementStats(setting, value, rep, float(means.mean()), float(means.std()), float(np.median(means)),
                             float(max(p.max for p in flat)), float(np.mean([p.present for p in flat])),
                             float(np.mean([p.center for p in flat])), float(np.mean([p.axis_tilt for p in flat])),
                             samples, failures)


def _check_retrieval_possible(infos):
    subjects = [i.subject for i in infos]
    if not any(i.expression == "NE" and subjects.count(i.subject) > 1 for i in infos):
        raise TprlError("retrieval needs a neutral scan whose subject has another scan in the selection; "
                        "add expressions, or turn retrieval off (retrieval = false, --no-retrieval)")


def run_robustness(config: RobustnessConfig | None = None, *, dataset: FaceDataset | None = None,
                   progress: Callable = no_progress) -> RobustnessResult:
    """Perturb the landmarks, the surface and the resolution of every face; measure the 3PRL points and retrieval.

    Parameters
    ----------
    config : RobustnessConfig, optional
        The defaults: the paper's faces, sigmas 0-5 mm, 3 trials.
    dataset : FaceDataset, optional
        Use these scans instead of ``config.study``'s source.
    progress : callable (description, total) -> object with update(n) and close()
        A progress-bar factory (e.g. tqdm's); nothing by default.

    Returns
    -------
    RobustnessResult

    Raises
    ------
    TprlError
        An empty selection, no retrieval possible, or (without
        ``study.skip_bad``) a clean scan that cannot be pre-processed or described.
        A *perturbed* face that cannot be described is recorded in
        :attr:`RobustnessResult.failures` instead.
    """
    config = config or RobustnessConfig()
    if not isinstance(config, RobustnessConfig):
        raise TypeError(f"config must be a RobustnessConfig, got {type(config).__name__}")
    study = config.study
    start = time.perf_counter()
    data = dataset if dataset is not None else load_source(study)
    if config.retrieval:
        _check_retrieval_possible(data.infos)
    representations = representation_configs(study)
    infos, scans, skipped = each_scan(data, lambda scan, i: _measure_scan(scan, i, config, representations),
                                      skip_bad=study.skip_bad, progress=progress, description="perturbing faces")
    seconds = {"perturb": time.perf_counter() - start}
    if not scans:
        raise TprlError("no scan could be described")

    keys = [(setting, value, rep) for setting, values in (("landmarks", config.sigmas),
                                                          ("noise", config.noise_sigmas),
                                                          ("resolution", config.resolutions))
            for value in values for rep in REPRESENTATIONS]
    displacements = tuple(_stats(*key, [s.shifts[key] for s in scans]) for key in keys)
    landmark_shift = {s: float(np.mean([d for scan in scans for d in scan.landmark_shift[s]])) for s in config.sigmas}
    failures = tuple(f for s in scans for f in s.failures)

    retrieval = ()
    if config.retrieval:
        start = time.perf_counter()
        _check_retrieval_possible(infos)
        retrieval = _retrieval(keys, scans, infos, progress)
        seconds["distances"] = time.perf_counter() - start
    seconds["total"] = sum(seconds.values())
    return RobustnessResult(config, tuple(s.key for s in scans), displacements, retrieval, landmark_shift, failures,
                            skipped, seconds)


def _retrieval(keys, scans, infos, progress):
    subjects = np.array([i.subject for i in infos])
    is_query = np.array([i.expression == "NE" for i in infos])
    labels = [s.key for s in scans]
    n_pairs = len(scans) * (len(scans) - 1) // 2
    out = []
    bar = progress("distances", len(keys) * n_pairs)
    try:
        for key in keys:
            missing = [s.key for s in scans if key not in s.kept]
            if missing:
                out.append(RetrievalEffect(*key, None, f"{len(missing)} face(s) could not be described, e.g. "
                                                       f"{missing[0]}"))
                bar.update(n_pairs)
                continue
            matrix = distance_matrix([s.kept[key] for s in scans], "hausdorff", labels=labels, progress=bar.update)
            out.append(RetrievalEffect(*key, retrieval_measures(matrix.values, subjects, is_query)))
    finally:
        bar.close()
    return tuple(out)


# -- the report ----------------------------------------------------------------


def _markdown(result: RobustnessResult) -> str:
    c, s = result.config, result.config.study
    d = s.descriptor
    lines = [
        "# tprl robustness", "",
        f"Source `{s.source}`, {len(result.scans)} scans ({s.subjects} subjects, expressions "
        f"{', '.join(s.expressions)}, intensity {s.intensity}); {s.preprocess.target_vertices} vertices, "
        f"K={d.levels}, M={d.lines}, {d.geodesic} geodesics, {d.extract} extraction; {c.trials} trial(s) per "
        f"setting, seed {c.seed}; tprl {__version__}.", "",
        "Point displacement: mean distance (mm) between corresponding 3PRL points (k, j) of the clean and the "
        "perturbed face, with no re-alignment, averaged over scans and trials (std over them in brackets; the "
        "median of the same per-face means beside it); kept: fraction of the points still present; C_e: mean "
        "displacement of the center; axis tilt: mean angle between the radial axes. Three-polar: the paper's "
        "three reference points; unipolar: the nose-tip potential with the surface-normal axis. Resolution: "
        "against the highest "
        f"resolution ({c.resolutions[-1] if c.resolutions else '-'} vertices).", "",
    ]
    titles = {"landmarks": "Landmark displacement (sigma, mm)", "noise": "Mesh noise (sigma, mm)",
              "resolution": "Mesh resolution (target vertices)"}
    for setting, values in (("landmarks", c.sigmas), ("noise", c.noise_sigmas), ("resolution", c.resolutions)):
        if not values:
            continue
        lines += [f"## {titles[setting]}", ""]
        head = "| value |" + (" landmarks moved (mm) |" if setting == "landmarks" else "")
        head += (" three-polar (mm) | median | kept | C_e (mm) | axis tilt (deg) | unipolar (mm) | median | kept | "
                 "C_e (mm) | axis tilt (deg) |")
        if result.retrieval:
            head += " three-polar wrong / retrieved, rank-1, mAP, EER | unipolar wrong / retrieved, rank-1, mAP, EER |"
        lines += [head, "|" + " ---: |" * (head.count("|") - 1)]
        for value in values:
            row = f"| {_value_text(setting, value)} |"
            if setting == "landmarks":
                row += f" {result.landmark_shift[value]:.3f} |"
            for rep in REPRESENTATIONS:
                d = result.displacement(setting, value, rep)
                fail = f", {d.failures} failed" if d.failures else ""
                row += (f" {d.mean:.3f} ({d.std:.3f}){fail} | {d.median:.3f} | {d.present:.3f} | {d.center:.3f} | "
                        f"{d.axis_tilt:.2f} |" if np.isfinite(d.mean) else " failed | - | - | - | - |")
            for rep in REPRESENTATIONS if result.retrieval else ():
                e = result.retrieval_effect(setting, value, rep)
                m = e.measures
                row += (f" {m['retrieval_errors']} / {m['retrieval_queries']}, {m['rank1']:.3f}, {m['map']:.3f}, "
                        f"{m['eer']:.3f} |" if m is not None else f" failed: {e.error} |")
            lines.append(row)
        lines.append("")
    if result.failures:
        lines += ["## Perturbed faces that could not be described", ""]
        lines += [f"- {f['scan']}, {f['setting']} {f['value']}, trial {f['trial']}, {f['representation']}: "
                  f"{f['reason']}" for f in result.failures]
        lines.append("")
    if result.skipped:
        lines += ["## Skipped", ""] + [f"- {item}: {reason}" for item, reason in result.skipped] + [""]
    return "\n".join(lines)


def write_robustness(result: RobustnessResult, out_dir, *, figures: bool = True) -> list:
    """Write ``config.json``, ``robustness.png``, ``robustness.md`` and ``robustness.json`` (last) to ``out_dir``.

    Everything is written into a hidden staging folder first and moved into
    place at the end, so an interrupted run leaves no half-written report.

    Returns
    -------
    list of Path
    """
    from .io import staged_folder

    with staged_folder(out_dir) as stage:
        stage.path("config.json").write_text(json.dumps(result.config.to_dict(), indent=2) + "\n")
        if figures:
            from .viz import plot_robustness, save_figure

            save_figure(plot_robustness(result), stage.path("robustness.png"))
        stage.path("robustness.md").write_text(_markdown(result))
        stage.path("robustness.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    return stage.written
