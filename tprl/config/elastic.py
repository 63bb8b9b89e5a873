"""The options of the elastic curve distances (:mod:`tprl.elastic`), their defaults and their check.

Kept apart from the distances, which need numba or scipy, so that the curve
matchers' configuration (:class:`tprl.config.matching.MatchConfig`) and the
command line's options can use them cheaply.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

from ..errors import ConfigError, ConfigTypeError
from . import is_bool

__all__ = ["DEFAULT_NEIGHBOURHOOD", "DEFAULT_ROTATION_ITERATIONS", "COMBINE_RULES", "MIN_SAMPLES", "ElasticOptions",
           "check_options"]

#: Largest step of the DP path along either axis: slopes of gamma from 1/5 to 5 (19 directions).
DEFAULT_NEIGHBOURHOOD = 5
#: DP solves alternated with the closed-form rotation when ``rotation=True`` (3 alternations
#: of the rotation with the Newton refinement follow).
DEFAULT_ROTATION_ITERATIONS = 1
#: The ways :func:`tprl.elastic.face_elastic_distance` combines per-curve distances.
COMBINE_RULES = ("mean", "trimmed", "median")
#: Fewest samples of a curve (and of the DP grid).
MIN_SAMPLES = 4


@dataclass(frozen=True)
class ElasticOptions:
    """The checked options of one call (see :func:`tprl.elastic.elastic_distances`)."""

    closed: bool
    rotation: bool
    grid: int | None
    neighbourhood: int
    rotation_iterations: int
    seed_step: int | None
    refine: bool
    seed_window: int | None = None


def check_options(*, closed, rotation, grid, neighbourhood, rotation_iterations, seed_step, refine,
                  seed_window=None) -> ElasticOptions:
    """The options of a public call, checked, as an :class:`ElasticOptions`."""
    for key, value in (("closed", closed), ("rotation", rotation), ("refine", refine)):
        if not is_bool(value):
            raise ConfigTypeError(f"{key} must be a bool; got {type(value).__name__} {value!r}")
    for key, value, low in (("grid", grid, MIN_SAMPLES), ("neighbourhood", neighbourhood, 1),
                            ("rotation_iterations", rotation_iterations, 1), ("seed_step", seed_step, 1),
                            ("seed_window", seed_window, 0)):
        if value is None and key in ("grid", "seed_step", "seed_window"):
            continue
        if is_bool(value) or not isinstance(value, numbers.Integral):
            raise ConfigTypeError(f"{key} must be an int; got {type(value).__name__} {value!r}")
        if value < low:
            raise ConfigError(f"{key} must be >= {low}; got {value}")
    return ElasticOptions(closed=bool(closed), rotation=bool(rotation), grid=None if grid is None else int(grid),
                          neighbourhood=int(neighbourhood), rotation_iterations=int(rotation_iterations),
                          seed_step=None if seed_step is None else int(seed_step), refine=bool(refine),
                          seed_window=None if seed_window is None else int(seed_window))
