"""What generated populations share: BU-3DFE's layout, seeding, and the statistics that compare them.

Both generators (:mod:`tprl.data.synthetic`, :mod:`tprl.data.sfm`) lay a
population out as BU-3DFE does: each subject has one neutral scan
(intensity 0) and the six prototypic expressions at intensities 1 to 4, 25
scans in all, and an expression at level ``k`` is its full-intensity
displacement times :data:`INTENSITY_WEIGHTS` ``[k]``.  Everything random is
drawn from a generator seeded by ``(seed, subject, ...)``, so any scan can be
rebuilt alone, bit for bit.

:func:`face_statistics` measures how different two faces of a population are:
the mean vertex distance between two subjects' neutral faces after the
closed-form rigid alignment (Kabsch) of corresponding vertices, and the mean
displacement of each full-intensity expression from the subject's neutral face
(same vertices, no alignment).  Both need a population with a fixed topology
and no artifacts.
"""

from __future__ import annotations

import itertools
import json
import zlib
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..errors import ConfigError, ConfigTypeError
from ..mesh import FaceMesh
from .artifacts import Artifacts, apply_artifacts
from .scan import EXPRESSIONS, FaceDataset, FaceScan, ScanInfo

__all__ = [
    "INTENSITY_WEIGHTS",
    "EXPRESSION_CODES",
    "population_rng",
    "subject_ids",
    "subject_index",
    "population_infos",
    "generated_scan",
    "aligned_distance",
    "FaceStatistics",
    "face_statistics",
]

#: Weight of the full-intensity expression at BU-3DFE's levels 1 (low) to 4 (highest).
INTENSITY_WEIGHTS = {1: 0.25, 2: 0.5, 3: 0.75, 4: 1.0}

#: The six prototypic expressions, in BU-3DFE's order (neutral left out).
EXPRESSION_CODES = tuple(e for e in EXPRESSIONS if e != "NE")


def population_rng(seed: int, *keys) -> np.random.Generator:
    """A generator for one purpose of one scan or subject, independent of every other.

    Parameters
    ----------
    seed : int
        The population's seed.
    *keys : int or str
        What the numbers are for, e.g. ``(subject_index, "identity")``;
        strings are hashed (CRC-32), so the stream does not depend on Python's
        hash randomisation.

    Returns
    -------
    numpy.random.Generator
    """
    words = [int(seed)]
    for key in keys:
        words.append(zlib.crc32(key.encode()) if isinstance(key, str) else int(key))
    return np.random.default_rng(np.random.SeedSequence(words))


def subject_ids(subjects: int, seed: int) -> tuple[str, ...]:
    """Subject ids ``"F0001"``, ``"M0002"``, ...: the sex of each drawn from ``seed``.

    Parameters
    ----------
    subjects : int
        How many (at least 1).
    seed : int

    Returns
    -------
    tuple of str
        One id per subject, numbered 1 to ``subjects`` across both sexes.
    """
    count = _subject_count(subjects)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ConfigTypeError(f"seed must be an integer, got {seed!r}")
    return tuple(f"{'F' if population_rng(seed, i, 'sex').random() < 0.5 else 'M'}{i + 1:04d}" for i in range(count))


def population_infos(ids, source: str, meta: Mapping[str, str] | None = None) -> list[ScanInfo]:
    """BU-3DFE's 25 scans per subject: NE (intensity 0), then AN DI FE HA SA SU at 1-4.

    Parameters
    ----------
    ids : sequence of str
        Subject ids (their first letter is recorded as ``meta["sex"]``).
    source : str
        The generator, for :attr:`ScanInfo.source`.
    meta : mapping, optional
        More labels shared by every scan.

    Returns
    -------
    list of ScanInfo
    """
    infos = []
    for subject in ids:
        labels = {"sex": subject[0], **dict(meta or {})}
        infos.append(ScanInfo(subject, "NE", 0, source, labels))
        for code in EXPRESSION_CODES:
            for level in INTENSITY_WEIGHTS:
                infos.append(ScanInfo(subject, code, level, source, labels))
    return infos


def generated_scan(info: ScanInfo, mesh: FaceMesh, annotation, artifacts: Artifacts, seed: int) -> FaceScan:
    """A generated face as a FaceScan: scanner artifacts added (seeded per scan), annotation made read-only.

    Parameters
    ----------
    info : ScanInfo
    mesh : FaceMesh
        The clean face with its landmarks.
    annotation : (83, 3) float64
        The BU-3DFE-style annotation, moved with the mesh by the artifacts (a pose).
    artifacts : Artifacts
    seed : int
        The population's seed; the artifacts of each scan are drawn from ``(seed, scan labels)``.
    """
    if artifacts.enabled:
        rng = population_rng(seed, info.subject, info.expression, info.intensity, "artifacts")
        mesh, annotation = apply_artifacts(mesh, artifacts, rng, annotation=annotation)
    annotation = np.ascontiguousarray(annotation)
    annotation.flags.writeable = False
    return FaceScan(info, mesh, annotation)


def _subject_count(subjects) -> int:
    if isinstance(subjects, bool) or not isinstance(subjects, (int, np.integer)):
        raise ConfigTypeError(f"subjects must be an integer, got {subjects!r}")
    if subjects < 1:
        raise ConfigError(f"subjects must be at least 1, got {subjects}")
    return int(subjects)


def subject_index(subject: str) -> int:
    """The 0-based index of a generated subject id (``"M0002"`` -> 1)."""
    return int(subject[1:]) - 1


def aligned_distance(P, Q) -> float:
    """Mean distance between corresponding points after the rigid alignment of ``Q`` onto ``P``.

    Parameters
    ----------
    P, Q : (n, 3) array_like of float

    Returns
    -------
    float
    """
    from ..distances import kabsch

    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"P and Q must be (n, 3) arrays of the same shape, got {P.shape} and {Q.shape}")
    R, t = kabsch(Q, P)
    return float(np.linalg.norm(Q @ R.T + t - P, axis=1).mean())


@dataclass(frozen=True)
class FaceStatistics:
    """How much faces of a population differ, in millimetres.

    Attributes
    ----------
    name : str
        The population.
    inter_subject : float
        Mean vertex distance between two subjects' neutral faces after rigid
        alignment, averaged over all pairs of subjects.
    inter_subject_std : float
        Standard deviation of that distance over the pairs.
    expression : dict of str to float
        For each expression code, the mean vertex displacement of its
        full-intensity scan from the subject's neutral scan, averaged over subjects.
    n_subjects : int
    n_vertices : int
        Number of vertices measured (the region).
    """

    name: str
    inter_subject: float
    inter_subject_std: float
    expression: Mapping[str, float]
    n_subjects: int
    n_vertices: int

    def to_dict(self) -> dict:
        return {
            "name": self.name, "inter_subject": self.inter_subject, "inter_subject_std": self.inter_subject_std,
            "expression": dict(self.expression), "n_subjects": self.n_subjects, "n_vertices": self.n_vertices,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)


def face_statistics(dataset: FaceDataset, *, region=None) -> FaceStatistics:
    """Inter-subject distance and expression displacements of a fixed-topology population.

    Parameters
    ----------
    dataset : FaceDataset
        At least two subjects, each with a neutral scan and the intensity-4
        scans of the expressions to measure; every scan must have the same
        vertices in the same order (no artifacts).
    region : (n,) array_like of bool or int, optional
        The vertices to measure (a mask or indices); all by default.

    Returns
    -------
    FaceStatistics

    Raises
    ------
    ValueError
        If fewer than two subjects have a neutral scan, or the scans do not
        share one vertex count.
    """
    neutral = {}
    full = {}
    for info in dataset.infos:
        if info.intensity == 0:
            neutral[info.subject] = info
        elif info.intensity == 4:
            full.setdefault(info.subject, {})[info.expression] = info
    if len(neutral) < 2:
        raise ValueError(f"{dataset.name}: need neutral scans of at least 2 subjects, got {len(neutral)}")
    selection = dataset.select(subjects=list(neutral), intensities=[4])
    by_key = {}
    n_vertices = None
    for info, scan in zip(selection.infos, selection):
        if n_vertices is None:
            n_vertices = scan.mesh.n_vertices
        elif scan.mesh.n_vertices != n_vertices:
            raise ValueError(
                f"{dataset.name}: scans must share one topology, {info.key} has {scan.mesh.n_vertices} "
                f"vertices and the first scan {n_vertices} (switch artifacts off)"
            )
        by_key[(info.subject, info.expression)] = scan.mesh.V
    keep = np.arange(n_vertices) if region is None else np.asarray(region)
    if keep.dtype == bool:
        if keep.shape != (n_vertices,):
            raise ValueError(f"region mask must have shape ({n_vertices},), got {keep.shape}")
        keep = np.flatnonzero(keep)
    subjects = list(neutral)
    pair_distances = [
        aligned_distance(by_key[(a, "NE")][keep], by_key[(b, "NE")][keep])
        for a, b in itertools.combinations(subjects, 2)
    ]
    expression = {}
    for code in EXPRESSION_CODES:
        moves = [
            float(np.linalg.norm(by_key[(s, code)][keep] - by_key[(s, "NE")][keep], axis=1).mean())
            for s in subjects if (s, code) in by_key
        ]
        if moves:
            expression[code] = float(np.mean(moves))
    return FaceStatistics(
        name=dataset.name,
        inter_subject=float(np.mean(pair_distances)),
        inter_subject_std=float(np.std(pair_distances)),
        expression=expression,
        n_subjects=len(subjects),
        n_vertices=int(len(keep)),
    )
