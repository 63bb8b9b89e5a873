"""One record for every source of face scans, and a lazy, selectable dataset of them.

A :class:`FaceScan` is a face mesh with BU-3DFE's labels (subject, expression,
intensity) and named landmarks; a :class:`FaceDataset` is a list of
:class:`ScanInfo` (the labels, cheap) with a loader that builds the scan on
demand, so that a 2,500-scan database is listed without loading 2,500 meshes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..mesh import FaceMesh
from .expressions import EXPRESSION_NAMES, EXPRESSIONS

__all__ = ["EXPRESSIONS", "EXPRESSION_NAMES", "ScanInfo", "FaceScan", "FaceDataset"]


@dataclass(frozen=True)
class ScanInfo:
    """The labels of one scan, known before its mesh is loaded.

    Attributes
    ----------
    subject : str
        Subject id, e.g. ``"F0001"``.
    expression : str
        One of :data:`EXPRESSIONS`.
    intensity : int
        0 for neutral, 1 (low) to 4 (highest) otherwise.
    source : str
        Where the scan comes from: a file path, or a generator and its seed.
    meta : mapping of str to str
        Anything else the source knows (sex, ethnicity, ...).
    """

    subject: str
    expression: str
    intensity: int
    source: str
    meta: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.expression not in EXPRESSIONS:
            raise ValueError(f"{self.source}: expression must be one of {', '.join(EXPRESSIONS)}, got {self.expression!r}")
        if not isinstance(self.intensity, (int, np.integer)) or not 0 <= self.intensity <= 4:
            raise ValueError(f"{self.source}: intensity must be an integer from 0 to 4, got {self.intensity!r}")
        if (self.expression == "NE") != (self.intensity == 0):
            raise ValueError(f"{self.source}: intensity 0 is for neutral scans only, got {self.expression}{self.intensity}")

    @property
    def key(self) -> str:
        """A short unique label, e.g. ``"F0001_HA04"``."""
        return f"{self.subject}_{self.expression}{self.intensity:02d}"


@dataclass(frozen=True, eq=False)
class FaceScan:
    """A face mesh with its labels.

    Attributes
    ----------
    info : ScanInfo
        Subject, expression, intensity, source.
    mesh : FaceMesh
        The surface, in millimetres, with named landmarks: at least
        ``right_eye_outer``, ``left_eye_outer`` and ``nose_tip``.
    annotation : (k, 3) float64 or None
        The database's own landmark array when it has one (BU-3DFE's 83
        points, in the file's order), for readers and writers of that format.
    """

    info: ScanInfo
    mesh: FaceMesh
    annotation: np.ndarray | None = None

    @property
    def subject(self) -> str:
        return self.info.subject

    @property
    def expression(self) -> str:
        return self.info.expression

    @property
    def intensity(self) -> int:
        return self.info.intensity

    @property
    def landmarks(self) -> Mapping[str, np.ndarray]:
        return self.mesh.landmarks

    @property
    def key(self) -> str:
        return self.info.key


class FaceDataset(Sequence[FaceScan]):
    """An ordered collection of scans, loaded one at a time.

    Parameters
    ----------
    infos : sequence of ScanInfo
        The scans, in order.
    loader : callable ScanInfo -> FaceScan
        Builds (reads or generates) one scan.
    name : str
        For messages and reports.
    skipped : sequence of (path, reason)
        Files the source could not list (e.g. with ``skip_bad=True``); kept
        by :meth:`select` and slicing, so that a report can say what was left out.
    files : callable ScanInfo -> sequence of paths, optional
        The files a scan is read from (a mesh and its landmark file).  A
        cache can then key a scan on the bytes of those files
        (:meth:`content_files`) without reading the mesh.  Generated
        populations have none.

    Indexing or iterating loads scans; :attr:`infos`, :meth:`select` and
    ``len()`` do not.
    """

    def __init__(self, infos: Iterable[ScanInfo], loader: Callable[[ScanInfo], FaceScan], *, name: str = "dataset",
                 skipped=(), files: Callable[[ScanInfo], Sequence] | None = None):
        self._infos = tuple(infos)
        self._loader = loader
        self._files = files
        self.name = name
        self.skipped = tuple(skipped)

    def _like(self, infos) -> "FaceDataset":
        return FaceDataset(infos, self._loader, name=self.name, skipped=self.skipped, files=self._files)

    @property
    def reader(self) -> str:
        """The qualified name of the function that loads the scans (e.g. ``tprl.data.bu3dfe._load``).

        A loader with a ``revision`` attribute (one that detects landmarks, say) has it appended, so
        that a cache keyed on the reader forgets what an older revision computed.
        """
        name = f"{getattr(self._loader, '__module__', '?')}.{getattr(self._loader, '__qualname__', repr(self._loader))}"
        revision = getattr(self._loader, "revision", None)
        return name if revision is None else f"{name}@{revision}"

    def content_files(self, index: int) -> tuple[Path, ...] | None:
        """The files scan ``index`` is read from, or None when it is generated (not read from files)."""
        if self._files is None:
            return None
        return tuple(Path(p) for p in self._files(self._infos[index]))

    @property
    def infos(self) -> tuple[ScanInfo, ...]:
        return self._infos

    @property
    def subjects(self) -> tuple[str, ...]:
        """Subject ids in order of first appearance."""
        return tuple(dict.fromkeys(i.subject for i in self._infos))

    def __len__(self) -> int:
        return len(self._infos)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return self._like(self._infos[index])
        return self._loader(self._infos[index])

    def __iter__(self) -> Iterator[FaceScan]:
        for info in self._infos:
            yield self._loader(info)

    def __repr__(self) -> str:
        return f"FaceDataset({self.name!r}, {len(self)} scans, {len(self.subjects)} subjects)"

    def subset(self, infos: Iterable[ScanInfo]) -> "FaceDataset":
        """The scans ``infos`` (each one of this dataset's), in that order, with the same loader.

        Raises
        ------
        ValueError
            If a scan is not one of this dataset's.
        """
        infos = tuple(infos)
        known = {id(i) for i in self._infos}
        for info in infos:
            if id(info) not in known and info not in self._infos:
                raise ValueError(f"{self.name}: {info.key} ({info.source}) is not a scan of this dataset")
        return self._like(infos)

    def select(self, *, subjects=None, expressions=None, intensities=None) -> "FaceDataset":
        """The scans whose labels are in the given sets (None keeps all).

        ``subjects`` may be ids or an int (the first n subjects).  Neutral
        scans (intensity 0) are kept whenever ``"NE"`` is among the
        expressions, whatever ``intensities`` says.
        """
        infos = self._infos
        if subjects is not None:
            if isinstance(subjects, (int, np.integer)):
                if subjects < 1:
                    raise ConfigError(f"subjects must be at least 1, got {subjects}")
                keep = set(self.subjects[: int(subjects)])
            else:
                keep = set(subjects)
                unknown = keep - set(self.subjects)
                if unknown:
                    raise ConfigError(f"{self.name}: no subject {sorted(unknown)[0]!r} "
                                      f"(has {len(self.subjects)} subjects)")
            infos = [i for i in infos if i.subject in keep]
        if expressions is not None:
            wanted = set(expressions)
            bad = wanted - set(EXPRESSIONS)
            if bad:
                raise ConfigError(f"unknown expression {sorted(bad)[0]!r}; choose from {', '.join(EXPRESSIONS)}")
            infos = [i for i in infos if i.expression in wanted]
        if intensities is not None:
            levels = {int(x) for x in np.atleast_1d(intensities)}
            infos = [i for i in infos if i.intensity in levels or i.intensity == 0]
        return self._like(infos)
