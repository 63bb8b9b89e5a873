"""Ablations the paper lists as future work: how the choices of 3PRL change retrieval.

:func:`run_ablation` runs the study's faces (see :class:`~tprl.study.StudyConfig`)
through many description settings and measures retrieval for each:

- a grid of the number of levels K by the number of radial curves M;
- one factor at a time around the paper's setting (K=20, M=36, the three
  reference points, heat geodesics, exact extraction, ``alpha="boundary"``):
  the reference-point set (the nose tip alone, the two outer eye corners, the
  paper's three, five points with the inner eye corners where the data has
  them), the geodesic method, the extraction (exact or band) and the choice
  of ``alpha_K``.

Each face is pre-processed once; every landmark any setting measures from is
inserted into it once, and one solver per geodesic method (one factorization
of that refined mesh) computes the potentials of all of them, which every
setting then reuses.  The retrieval accuracy of a setting is the precision of the
paper's retrieval (1 - wrong / retrieved) under the chosen metric.

The nose tip alone turns its radial half-planes around the surface normal
(``axis="surface"``): around the nose tip the reference-triangle normal
grazes the surface.  The eye corners alone put C_e on the eye line, so their
reference direction starts from the nose tip (``up="nose"``) instead of C_e
(see :class:`~tprl.descriptor.DescriptorConfig`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import __version__
from .descriptor import describe_stages, descriptor_from_stages
from .matching import CURVE_METRICS, match_matrix
from .config import config_from_dict, config_to_dict
from .distances import METRICS, distance_matrix
from .geodesics import METHODS, GeodesicSolver
from .mesh import REFERENCE_LANDMARKS
from .preprocess import preprocess
from .retrieval import retrieval_measures
from .study import StudyConfig, no_progress, load_source
from .errors import ConfigError

__all__ = ["REFERENCE_SETS", "AblationConfig", "AblationResult", "run_ablation", "write_ablation"]

#: The reference-point sets, by name.
REFERENCE_SETS = {
    "nose": ("nose_tip",),
    "eyes": ("right_eye_outer", "left_eye_outer"),
    "three": REFERENCE_LANDMARKS,
    "five": (*REFERENCE_LANDMARKS, "right_eye_inner", "left_eye_inner"),
}
_ALPHA_NAMES = ("boundary", "max")


@dataclass(frozen=True)
class AblationConfig:
    """What the ablation varies.

    Parameters
    ----------
    study : StudyConfig
        The faces, their pre-processing (``study.preprocess``) and the base
        setting (``study.descriptor``: the point every factor is varied around).
    levels_grid, lines_grid : tuple of int
        The K x M grid.
    reference_sets : tuple of str
        Names from :data:`REFERENCE_SETS`.
    geodesics : tuple of str
        Geodesic methods to compare (``"exact"`` costs seconds per source and face).
    extractions : tuple of str
    alphas : tuple of str or float
    metric : str
        The distance under which retrieval is measured (a name of
        :data:`tprl.distances.METRICS`; the curve matchers take their options
        and weights from ``study``).
    """

    study: StudyConfig = StudyConfig(baselines=False)
    levels_grid: tuple = (5, 10, 20, 30, 40)
    lines_grid: tuple = (8, 18, 36, 54, 72)
    reference_sets: tuple = ("nose", "eyes", "three", "five")
    geodesics: tuple = ("heat", "dijkstra")
    extractions: tuple = ("exact", "band")
    alphas: tuple = ("boundary", "max", 60.0)
    metric: str = "hausdorff"

    def __post_init__(self):
        if not isinstance(self.study, StudyConfig):
            raise TypeError(f"study must be a StudyConfig, got {type(self.study).__name__}")
        for name in ("levels_grid", "lines_grid", "reference_sets", "geodesics", "extractions", "alphas"):
            value = getattr(self, name)
            value = tuple(value.split(",")) if isinstance(value, str) else tuple(value)
            if not value:
                raise ConfigError(f"{name} must not be empty")
            object.__setattr__(self, name, value)
        for name in ("levels_grid", "lines_grid"):
            bad = [v for v in getattr(self, name) if isinstance(v, bool) or not isinstance(v, (int, np.integer))
                   or v < 1]
            if bad:
                raise ConfigError(f"{name} must hold positive integers, got {bad[0]!r}")
        unknown = [r for r in self.reference_sets if r not in REFERENCE_SETS]
        if unknown:
            raise ConfigError(f"unknown reference set {unknown[0]!r}; choose from {', '.join(REFERENCE_SETS)}")
        bad = [g for g in self.geodesics if g not in METHODS]
        if bad:
            raise ConfigError(f"unknown geodesic method {bad[0]!r}; choose from {', '.join(METHODS)}")
        bad = [e for e in self.extractions if e not in ("exact", "band")]
        if bad:
            raise ConfigError(f"unknown extraction {bad[0]!r}; choose exact or band")
        for a in self.alphas:
            if isinstance(a, str) and a not in _ALPHA_NAMES or not isinstance(a, str) and not float(a) > 0:
                raise ConfigError(f"alphas must be 'boundary', 'max' or positive spans in mm, got {a!r}")
        if self.metric not in METRICS:
            raise ConfigError(f"unknown metric {self.metric!r}; choose from {', '.join(METRICS)}")

    def to_dict(self) -> dict:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d) -> "AblationConfig":
        return config_from_dict(cls, d, what="ablation", nested={"study": {"baselines": False}})


@dataclass(frozen=True, eq=False)
class AblationResult:
    """What :func:`run_ablation` measured.

    Attributes
    ----------
    config : AblationConfig
    grid : (len(levels_grid), len(lines_grid)) float64
        Retrieval accuracy (precision of the paper's retrieval) per (K, M).
    grid_measures : list of dict
        Every measure per grid cell: ``levels``, ``lines`` and the measures.
    factors : list of dict
        One row per factor value: ``factor``, ``value``, then the measures.
    notes : list of str
        Settings that could not run on this data, and why.
    seconds : float
    """

    config: AblationConfig
    grid: np.ndarray
    grid_measures: list
    factors: list
    notes: list
    seconds: float

    def report(self) -> dict:
        return {"tprl_version": __version__, "config": self.config.to_dict(),
                "levels": list(self.config.levels_grid), "lines": list(self.config.lines_grid),
                "grid_accuracy": self.grid.tolist(), "grid": self.grid_measures, "factors": self.factors,
                "notes": self.notes, "seconds": self.seconds}

    def table(self) -> str:
        lines = [f"{'factor':<16} {'value':<12} {'wrong/retrieved':>15} {'accuracy':>9} {'rank-1':>7} {'mAP':>6} {'EER':>6}"]
        for row in self.factors:
            lines.append(f"{row['factor']:<16} {str(row['value']):<12} {row['retrieval_errors']:>7d}/"
                         f"{row['retrieval_queries']:<7d} {row['precision']:9.3f} {row['rank1']:7.3f} "
                         f"{row['map']:6.3f} {row['eer']:6.3f}")
        return "\n".join(lines)


class _Faces:
    """The study's faces, pre-processed once, with their potentials cached per geodesic method.

    ``self.inserted`` are the landmarks inserted into every face before its
    geodesics: those of the reference sets that run (that every face has),
    of the base setting and of the radial frame.
    """

    def __init__(self, config: AblationConfig, progress):
        study = config.study
        data = load_source(study)
        first = {s: k for k, s in reversed(list(enumerate(i.subject for i in data.infos)))}
        order = sorted(range(len(data)), key=lambda k: (first[data.infos[k].subject], k))
        self.infos = [data.infos[k] for k in order]
        self.meshes = []
        bar = progress("pre-processing", len(order))
        try:
            for k in order:
                mesh = data[k].mesh
                self.meshes.append(preprocess(mesh, study.preprocess).mesh)
                bar.update(1)
        finally:
            bar.close()
        self.subjects = np.array([i.subject for i in self.infos])
        self.is_query = np.array([i.expression == "NE" for i in self.infos])
        sets = [REFERENCE_SETS[name] for name in config.reference_sets if self.has(REFERENCE_SETS[name])]
        self.inserted = tuple(dict.fromkeys([*(n for names in sets for n in names), *study.descriptor.reference,
                                             *REFERENCE_LANDMARKS]))
        self.heat_time_factor = study.descriptor.heat_time_factor
        self._potentials = {}

    def potentials(self, index: int, method: str, names) -> np.ndarray:
        key = (index, method)
        mesh = self.meshes[index]
        if key not in self._potentials:
            P = mesh.landmark_points(self.inserted)
            U = GeodesicSolver(mesh.V, mesh.F, method=method, heat_time_factor=self.heat_time_factor, points=P,
                               name=mesh.name).distances(P)
            self._potentials[key] = dict(zip(self.inserted, U))
        cached = self._potentials[key]
        return np.stack([cached[n] for n in names])

    def has(self, names) -> bool:
        return all(n in m.landmarks for m in self.meshes for n in names)


def run_ablation(config: AblationConfig | None = None, *, progress: Callable = no_progress) -> AblationResult:
    """Run the ablation (see the module documentation).

    Parameters
    ----------
    config : AblationConfig, optional
    progress : callable (description, total) -> object with update(n) and close()

    Returns
    -------
    AblationResult
    """
    config = config or AblationConfig()
    start = time.perf_counter()
    faces = _Faces(config, progress)
    base = config.study.descriptor
    notes = []

    def evaluate(label, **changes):
        setting = dataclasses.replace(base, **changes)
        descriptors = []
        for k, mesh in enumerate(faces.meshes):
            U = faces.potentials(k, setting.geodesic, setting.reference)
            descriptors.append(descriptor_from_stages(describe_stages(mesh, setting, potentials=U)))
        n_pairs = len(descriptors) * (len(descriptors) - 1) // 2
        bar = progress(label, n_pairs)
        try:
            if config.metric in CURVE_METRICS:
                values = match_matrix(config.metric, descriptors, None, config.study.match,
                                      config.study.weights, jobs=config.study.jobs)
                bar.update(n_pairs)
            else:
                values = distance_matrix(descriptors, config.metric, progress=bar.update).values
        finally:
            bar.close()
        return retrieval_measures(values, faces.subjects, faces.is_query)

    grid = np.zeros((len(config.levels_grid), len(config.lines_grid)))
    grid_measures = []
    for a, K in enumerate(config.levels_grid):
        for b, M in enumerate(config.lines_grid):
            m = evaluate(f"K={K}, M={M}", levels=int(K), lines=int(M))
            grid[a, b] = m["precision"]
            grid_measures.append({"levels": int(K), "lines": int(M), **m})

    factors = []
    for name in config.reference_sets:
        names = REFERENCE_SETS[name]
        if not faces.has(names):
            notes.append(f"reference set {name!r} skipped: the data has no {', '.join(names)} on every face")
            continue
        axis = "surface" if names == ("nose_tip",) else base.axis
        up = "nose" if "nose_tip" not in names else base.up
        factors.append({"factor": "reference", "value": name, **evaluate(f"reference {name}", reference=names,
                                                                        axis=axis, up=up)})
    for method in config.geodesics:
        factors.append({"factor": "geodesic", "value": method, **evaluate(f"geodesic {method}", geodesic=method)})
    for extract in config.extractions:
        factors.append({"factor": "extract", "value": extract, **evaluate(f"extract {extract}", extract=extract)})
    for alpha in config.alphas:
        value = alpha if isinstance(alpha, str) else float(alpha)
        factors.append({"factor": "alpha", "value": value, **evaluate(f"alpha {value}", alpha=value)})
    return AblationResult(config, grid, grid_measures, factors, notes, time.perf_counter() - start)


def _markdown(result: AblationResult) -> str:
    c = result.config
    lines = ["# tprl ablation", "",
             f"{len(c.study.expressions)} expressions, {c.study.subjects} subjects ({c.study.source}); metric "
             f"`{c.metric}`; accuracy = 1 - wrong / retrieved in the paper's retrieval; tprl {__version__}.", "",
             "## Retrieval accuracy over K (rows) x M (columns)", "",
             "| K \\ M | " + " | ".join(str(m) for m in c.lines_grid) + " |",
             "| --- |" + " ---: |" * len(c.lines_grid)]
    for K, row in zip(c.levels_grid, result.grid):
        lines.append(f"| {K} | " + " | ".join(f"{v:.3f}" for v in row) + " |")
    base = c.study.descriptor
    lines += ["", f"## One factor at a time (K={base.levels}, M={base.lines} otherwise)", "",
              "| factor | value | wrong / retrieved | accuracy | rank-1 | mAP | EER |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for r in result.factors:
        lines.append(f"| {r['factor']} | {r['value']} | {r['retrieval_errors']} / {r['retrieval_queries']} | "
                     f"{r['precision']:.3f} | {r['rank1']:.3f} | {r['map']:.3f} | {r['eer']:.3f} |")
    if result.notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in result.notes]
    return "\n".join(lines) + "\n"


def write_ablation(result: AblationResult, out_dir) -> list:
    """Write ``config.json``, ``ablation_grid.png``, ``ablation.md`` and ``ablation.json`` (last) to ``out_dir``."""
    from .io import staged_folder
    from .viz import plot_ablation_grid, save_figure

    with staged_folder(out_dir) as stage:
        stage.path("config.json").write_text(json.dumps(result.config.to_dict(), indent=2) + "\n")
        save_figure(plot_ablation_grid(result), stage.path("ablation_grid.png"))
        stage.path("ablation.md").write_text(_markdown(result))
        stage.path("ablation.json").write_text(json.dumps(result.report(), indent=2) + "\n")
    return stage.written
