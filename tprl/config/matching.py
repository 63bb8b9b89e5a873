"""How the curve matchers compare two faces (:mod:`tprl.matching`): :class:`MatchConfig` and its names.

The configuration is kept apart from the matchers, which need scipy (and
numba), so that the study's configuration and the command line's options
(with their defaults in ``--help``) are read without importing them.
:mod:`tprl.matching` exports the same names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError
from . import config_from_dict, config_to_dict, option
from .elastic import COMBINE_RULES, DEFAULT_NEIGHBOURHOOD, check_options

__all__ = ["BUILTIN_WEIGHTS", "CURVE_METRICS", "FUSABLE", "MAX_SYNTHESIZED", "WEIGHT_NAMES", "MatchConfig"]

#: The curve matchers of :mod:`tprl.matching`, by metric name.
CURVE_METRICS = ("elastic_radial", "elastic_levels", "indexed_weighted", "fusion", "fusion_learned")
#: The name of the weights shipped with the package (:func:`tprl.matching.builtin_weights`).
BUILTIN_WEIGHTS = "builtin"
#: The weights named rather than read from a file: uniform, the fixed upper face, the shipped ones.
WEIGHT_NAMES = ("uniform", "upper", BUILTIN_WEIGHTS)
#: The metrics a fusion can combine.
FUSABLE = ("elastic_radial", "elastic_levels", "indexed_weighted", "indexed")
#: The curve quality filter leaves out a curve with more than this fraction of its samples on synthesized
#: (hole-filled) surface: a curve of a scan whose hole was filled, which the hole would have cut.  A
#: quarter: a radial curve of about 50 samples crossing a 19 mm eye-hole patch keeps it (about 0.2-0.3 of
#: a 70-100 mm curve lies on it only when the curve runs along it); not tuned on any population.
MAX_SYNTHESIZED = 0.25


@dataclass(frozen=True)
class MatchConfig:
    """How the curve matchers compare two faces.

    Parameters
    ----------
    combine : {"mean", "trimmed", "median"}
        How the per-curve distances of a pair of faces are combined (weighted
        when weights are given): the mean, the mean without the ``trim``
        fraction of largest distances (the curves an expression spoiled), or
        the median.
    trim : float
        Fraction in [0, 1) dropped by ``"trimmed"``.
    quality : float
        In [0, 1): a curve shorter than this fraction of the face's median
        curve or of its neighbours is left out (0 keeps every complete curve).
    max_synthesized : float
        In [0, 1]: a curve with more than this fraction of its samples on
        surface the pre-processing synthesized (filled holes) is left out
        (1 keeps them all); :data:`MAX_SYNTHESIZED` by default.
    rotation : bool
        Also optimize a rotation of each curve (the curves are compared in
        each face's own radial frame, :func:`~tprl.matching.in_face_frame`, so by default no).
    grid : int, optional
        Samples per curve in the elastic DP (default: the descriptor's).
    neighbourhood : int
        Largest DP step (see :func:`tprl.elastic.elastic_distances`).
    seed_window : int
        Level curves: the start is searched this many samples either side of
        the first sample (where the curve is nearest the reference half-plane,
        the same place on every face); 0 (the default) takes it as it is and
        lets the refinement move it continuously.
    fusion : tuple of str
        The metrics the fusion adds, from :data:`FUSABLE`.
    fusion_weights : tuple of float, optional
        One per fusion metric (default: equal).

    Nested in a :class:`~tprl.study.StudyConfig`, ``combine``, ``trim``,
    ``quality``, ``max_synthesized``, ``rotation``, ``grid``, ``neighbourhood`` and ``seed_window``
    are the flat keys (and flags) ``curve_combine``, ``curve_trim``,
    ``curve_quality``, ``curve_max_synthesized``, ``elastic_rotation``, ``elastic_grid``,
    ``elastic_neighbourhood`` and ``elastic_seed_window``.
    """

    combine: str = option("trimmed", key="curve_combine", choices=COMBINE_RULES,
                          help="curve matchers: how the per-curve distances of two faces combine")
    trim: float = option(0.2, key="curve_trim", help="curve matchers: the fraction of largest per-curve distances "
                                                     "the trimmed mean drops")
    quality: float = option(0.5, key="curve_quality", help="curve matchers: leave out the curves shorter than this "
                                                           "fraction of the median or of their neighbours")
    max_synthesized: float = option(MAX_SYNTHESIZED, key="curve_max_synthesized",
                                    help="curve matchers: leave out the curves with more than this fraction of "
                                         "their samples on synthesized (hole-filled) surface")
    rotation: bool = option(False, key="elastic_rotation", help="curve matchers: also optimize a rotation of each "
                                                                "curve")
    grid: int | None = option(None, key="elastic_grid", help="curve matchers: samples per curve in the elastic "
                                                             "matching (default: the descriptor's)")
    neighbourhood: int = option(DEFAULT_NEIGHBOURHOOD, key="elastic_neighbourhood",
                                help="curve matchers: the largest step of the elastic matching")
    seed_window: int = option(0, key="elastic_seed_window", help="curve matchers: level curves' starts are searched "
                                                                 "this many samples either side")
    fusion: tuple = option(("indexed_weighted", "elastic_radial", "elastic_levels"),
                           help="the metrics the fusion adds (comma-separated)")
    fusion_weights: tuple | None = option(None, help="one weight per fusion metric, comma-separated "
                                                     "(default: equal)")

    def __post_init__(self):
        if self.combine not in COMBINE_RULES:
            raise ConfigError(f"combine must be one of {', '.join(COMBINE_RULES)}; got {self.combine!r}")
        for name in ("trim", "quality"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
                raise ConfigError(f"{name} must be a number in [0, 1); got {value!r}")
        value = self.max_synthesized
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
            raise ConfigError(f"max_synthesized must be a number in [0, 1]; got {value!r}")
        check_options(closed=True, rotation=self.rotation, grid=self.grid, neighbourhood=self.neighbourhood,
                       rotation_iterations=1, seed_step=None, refine=True, seed_window=self.seed_window)
        fusion = tuple(m.strip() for m in self.fusion.split(",")) if isinstance(self.fusion, str) \
            else tuple(self.fusion)
        bad = [m for m in fusion if m not in FUSABLE]
        if bad or not fusion or len(set(fusion)) != len(fusion):
            raise ConfigError(f"fusion must name distinct metrics from {', '.join(FUSABLE)}; got {self.fusion!r}")
        object.__setattr__(self, "fusion", fusion)
        if self.fusion_weights is not None:
            given = self.fusion_weights.split(",") if isinstance(self.fusion_weights, str) else self.fusion_weights
            try:
                w = tuple(float(v) for v in given)
            except (TypeError, ValueError):
                w = ()
            if len(w) != len(fusion) or not all(math.isfinite(v) and v >= 0 for v in w) or sum(w) <= 0:
                raise ConfigError(f"fusion_weights must be {len(fusion)} non-negative numbers, not all zero "
                                  f"(one per fusion metric); got {self.fusion_weights!r}")
            object.__setattr__(self, "fusion_weights", w)

    def to_dict(self) -> dict:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, d) -> "MatchConfig":
        return config_from_dict(cls, d, what="curve matching")

    def elastic_options(self, closed: bool):
        return check_options(closed=closed, rotation=self.rotation, grid=self.grid,
                              neighbourhood=self.neighbourhood, rotation_iterations=1, seed_step=None,
                              refine=True, seed_window=self.seed_window if closed else None)
