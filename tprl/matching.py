"""Expression-robust matching of 3PRL curves: elastic distances, curve quality, weights, score fusion.

The 3PRL points slide along the surface when a face deforms, and a point-set
distance punishes the sliding.  The matchers here compare the *shapes* of the
whole curves a descriptor keeps (``Descriptor.radial_curves``, open, from C_e
out to the last level; ``Descriptor.level_curves``, closed) in the elastic
square-root velocity metric of :mod:`tprl.elastic`, curve by curve, and
combine the per-curve distances over the curves both faces have (Drira, Ben
Amor, Srivastava, Daoudi, Slama, TPAMI 2013, for radial curves; Samir et al.
2009 for level curves).  The curves are compared in each face's own radial
frame (about ``C_e``, on its up, side and axis directions:
:func:`in_face_frame`), so the matchers do not depend on the scans' poses.

Metrics (names usable in ``tprl study``, ``tprl benchmark``, ``tprl ablate``
and :func:`tprl.compare`):

``elastic_radial``    the radial curves (open), in radians
``elastic_levels``    the closed level curves, in radians
``indexed_weighted``  the indexed distance (one rigid alignment of the (k, j)
                      points) with a weight per (k, j) cell, in mm
``fusion``            a weighted mean of the above, each normalized by the mean
                      and standard deviation of its impostor scores
``fusion_learned``    minus the log-odds that the two faces are of one subject,
                      by a logistic regression learned on a training
                      population (:func:`fit_weights`) from the per-curve
                      distances of both curve families and the pair's
                      ``elastic_radial``, ``elastic_levels`` and
                      ``indexed_weighted`` distances; smaller is more similar

Curve quality (:func:`curve_quality`): a radial curve is used when it reaches
the last level on the mesh and is not much shorter than the face's median
radial curve or than its two neighbours; a level curve when it is closed and
not much shorter than the level inside it.  ``MatchConfig.quality`` is the
ratio below which a curve counts as much shorter.

Weights (:class:`CurveWeights`): one per radial curve, one per level curve and
one per (k, j) cell; uniform, the fixed upper face (``"upper"``), or learned
from a training population by :func:`fit_weights` (the ratio of between-subject
to within-subject variation of each curve's distances) and saved as a
``.npz`` (``tprl fit-weights``).  A fitted file also holds each metric's
impostor statistics on the training population, which normalize the fusion,
the model of the learned fusion, and how it was made (the command, the tprl
version, the population).  The package ships one (``"builtin"``,
:func:`builtin_weights`): fitted on built-in faces of seed 100, other subjects
than any study or test uses, for K = 20 levels and M = 36 radial curves.

Learned fusion (``fusion_learned``): the features of a pair are the elastic
distances of its M radial and K level curves (:func:`learned_fusion_features`;
NaN where either face cannot use the curve, imputed with the feature's training
median) and its three combined distances, standardized by their training mean
and standard deviation.  The model (:class:`tprl.logistic.LogisticModel`) is an
L2-regularized logistic regression with class-balanced sample weights (the
impostor pairs outnumber the genuine ones), fitted on the pairs
:func:`fit_weights` draws (:func:`training_pairs`), with the fixed
regularization :data:`LEARNED_FUSION_C`, and saved in the weights file beside
the weights.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from . import __version__
from .config.matching import BUILTIN_WEIGHTS, CURVE_METRICS, FUSABLE, MAX_SYNTHESIZED, MatchConfig
from .distances import kabsch
from .elastic import batch_distances
from .errors import TprlError
from .logistic import LogisticModel, fit_logistic

__all__ = [
    "MAX_SYNTHESIZED",
    "CURVE_METRICS",
    "FUSABLE",
    "MatchConfig",
    "CurveWeights",
    "curve_quality",
    "curve_distances",
    "in_face_frame",
    "usable_curves",
    "combine_curve_distances",
    "weighted_indexed",
    "match_matrix",
    "pair_distance",
    "fuse_matrices",
    "fusion_statistics",
    "LEARNED_FUSION_C",
    "LEARNED_FUSION_SCORES",
    "learned_fusion",
    "learned_fusion_features",
    "training_pairs",
    "fit_weights",
    "load_weights",
    "builtin_weights",
    "builtin_weights_path",
    "resolve_weights",
    "upper_face_weights",
]

log = logging.getLogger("tprl.matching")

#: The curve families and the metric that compares each.
FAMILIES = {"elastic_radial": "radial", "elastic_levels": "levels"}
#: Distance given to a pair of faces with no usable curve in common: the diameter of the
#: preshape sphere (the largest elastic distance there is).  Counted and logged.
NO_COMMON_CURVE = math.pi
#: Angular half-width of the fixed upper-face weights around the up direction (angle 0,
#: towards the eyes): the eyes, the forehead and the nose bridge, not the mouth or the cheeks.
UPPER_HALF_WIDTH = np.deg2rad(100.0)
#: Face pairs compared per batch (bounds the gathered curve arrays to about 100 MB).
_PAIR_CHUNK = 1500
#: Fewest face pairs per worker task (below twice this, one process does all).
_MIN_PARALLEL_PAIRS = 100
#: Version of the per-curve elastic distances of each family (part of their cache keys);
#: level curves 2: each pair in a canonical order (exactly symmetric distances); both 3:
#: the curves in each face's own radial frame (pose invariant).
ELASTIC_REVISION = {"radial": 3, "levels": 3}
#: Format of the weights files.  Files with a learned fusion are still format 1: its arrays
#: (:data:`_FUSION_ARRAYS`) and its ``"fusion"`` metadata are optional additions, which a tprl
#: that does not know them ignores.
_WEIGHTS_FORMAT = 1
#: The arrays of a weights file that hold the learned fusion's model.
_FUSION_ARRAYS = ("fusion_coef", "fusion_intercept", "fusion_mean", "fusion_std", "fusion_median")
#: The learned fusion's inverse regularization strength (:func:`tprl.logistic.fit_logistic`): 1,
#: scikit-learn's default.  It weighs half the squared norm of the coefficients of the standardized
#: features (a standard normal prior on each: a one-standard-deviation change of a distance moves the
#: log-odds by about 1 or less) against the class-balanced log-loss *summed* over the training pairs.
#: Fixed before any fit, not tuned on any population: with the thousands of pairs of a real training
#: population (about 8,000 for the shipped weights' 390 scans) the data dominate, and it keeps the
#: coefficients of the strongly correlated per-curve distances finite where the pairs are separable;
#: with a few pairs it shrinks them towards 0.
LEARNED_FUSION_C = 1.0
#: The combined distances of a pair the learned fusion takes, after its per-curve distances.
LEARNED_FUSION_SCORES = ("elastic_radial", "elastic_levels", "indexed_weighted")
#: The match options that do not change the learned fusion's features.
_NOT_FEATURES = ("fusion", "fusion_weights")
#: Where the shipped weights (``"builtin"``) lie in the package (package data, see pyproject.toml).
_BUILTIN_WEIGHTS_FILE = ("data", "weights", "builtin.npz")


# --------------------------------------------------------------------------- weights

@dataclass(frozen=True, eq=False)
class CurveWeights:
    """Weights of the curves and cells of a (K, M) descriptor, and impostor statistics for the fusion.

    Attributes
    ----------
    radial : (M,) float64
        One per radial curve, non-negative, mean 1.
    levels : (K,) float64
        One per level curve, non-negative, mean 1.
    cells : (K, M) float64
        One per (k, j) point, for ``indexed_weighted``; non-negative, mean 1.
    impostor : dict
        Metric name -> (mean, std) of its impostor distances on the training
        population (empty for fixed weights).
    meta : dict
        Where they come from (the training population, the config, the counts).
    fusion : LogisticModel, optional
        The model of ``fusion_learned`` (:func:`learned_fusion`), fitted on the
        training population with these weights; None for fixed weights and
        files fitted before the learned fusion.
    """

    radial: np.ndarray
    levels: np.ndarray
    cells: np.ndarray
    impostor: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    fusion: LogisticModel | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape

    def check(self, K: int, M: int, what: str = "descriptors") -> None:
        if self.cells.shape != (K, M):
            source = self.meta.get("path", "the weights")
            raise TprlError(f"{source}: weights for {self.cells.shape[0]} levels x {self.cells.shape[1]} radial "
                            f"curves, but the {what} have {K} x {M}; fit them with the same levels and lines")

    def save(self, path) -> None:
        """Write to a ``.npz`` (no pickle), atomically; the learned fusion, if any, in arrays ``fusion_*``."""
        from .io import atomic_write

        meta = {"format": _WEIGHTS_FORMAT, "impostor": {k: list(map(float, v)) for k, v in self.impostor.items()},
                "meta": self.meta}
        arrays = {"radial": self.radial, "levels": self.levels, "cells": self.cells}
        model = self.fusion
        if model is not None:
            arrays.update(fusion_coef=model.coef, fusion_intercept=np.float64(model.intercept),
                          fusion_mean=model.mean, fusion_std=model.std, fusion_median=model.median)
            meta["fusion"] = {"features": list(model.features), "C": model.C, "n_genuine": model.n_positive,
                              "n_impostor": model.n_negative, "log_loss": model.log_loss}
        with atomic_write(path) as handle:
            np.savez(handle, **arrays, metadata=np.array(json.dumps(meta)))


def _normalized(w, name: str) -> np.ndarray:
    w = np.asarray(w, dtype=np.float64)
    if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise ValueError(f"{name} weights must be finite, non-negative and not all zero")
    return w / w.mean()


def uniform_weights(K: int, M: int) -> CurveWeights:
    return CurveWeights(np.ones(M), np.ones(K), np.ones((K, M)), meta={"kind": "uniform"})


def upper_face_weights(K: int, M: int) -> CurveWeights:
    """Fixed weights on the upper face: the radial curves within 100 degrees of up (eyes, forehead, nose bridge).

    Angle 0 points from C_e towards the eye corners; the curves towards the
    mouth and the lower cheeks, which expressions move most, get weight 0.
    The level curves keep equal weights (each goes round the whole face).
    """
    angles = 2 * np.pi * np.arange(M) / M
    upper = (np.abs(np.angle(np.exp(1j * angles))) <= UPPER_HALF_WIDTH).astype(np.float64)
    if not upper.any():
        upper[:] = 1.0
    return CurveWeights(_normalized(upper, "radial"), np.ones(K), _normalized(np.tile(upper, (K, 1)), "cell"),
                        meta={"kind": "upper", "half_width_degrees": float(np.rad2deg(UPPER_HALF_WIDTH))})


def load_weights(path) -> CurveWeights:
    """Read weights written by :meth:`CurveWeights.save` (``tprl fit-weights``), with their learned fusion if any."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("radial", "levels", "cells", "metadata") if k not in data]
            if missing:
                raise TprlError(f"{path}: not a tprl weights file (no {missing[0]!r} array)")
            radial, levels, cells = (np.asarray(data[k], dtype=np.float64) for k in ("radial", "levels", "cells"))
            fusion = {k: np.asarray(data[k], dtype=np.float64) for k in _FUSION_ARRAYS if k in data}
            meta = json.loads(str(data["metadata"]))
    except FileNotFoundError:
        raise TprlError(f"{path}: no such weights file") from None
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        raise TprlError(f"{path}: cannot read a weights file ({exc})") from exc
    if meta.get("format") != _WEIGHTS_FORMAT:
        raise TprlError(f"{path}: weights format {meta.get('format')!r}, this tprl reads {_WEIGHTS_FORMAT}")
    if cells.ndim != 2 or radial.shape != (cells.shape[1],) or levels.shape != (cells.shape[0],):
        raise TprlError(f"{path}: inconsistent weight shapes: radial {radial.shape}, levels {levels.shape}, "
                        f"cells {cells.shape}")
    for name, w in (("radial", radial), ("levels", levels), ("cells", cells)):
        if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise TprlError(f"{path}: the {name} weights must be finite, non-negative and not all zero")
    impostor = {}
    for name, stats in dict(meta.get("impostor", {})).items():
        if name not in FUSABLE or len(stats) != 2 or not all(np.isfinite(stats)) or stats[1] <= 0:
            raise TprlError(f"{path}: bad impostor statistics for {name!r}: {stats!r}")
        impostor[name] = (float(stats[0]), float(stats[1]))
    model = _read_learned_fusion(path, fusion, meta.get("fusion"), *cells.shape)
    return CurveWeights(radial, levels, cells, impostor, {**dict(meta.get("meta", {})), "path": str(path)}, model)


def _read_learned_fusion(path: Path, arrays: dict, info, K: int, M: int) -> LogisticModel | None:
    """The learned fusion of a weights file from its ``fusion_*`` arrays and metadata, checked; None if it has none."""
    if not arrays and info is None:
        return None
    missing = [k for k in _FUSION_ARRAYS if k not in arrays]
    if missing or not isinstance(info, dict):
        what = f"no {missing[0]!r} array" if missing else "no 'fusion' metadata"
        raise TprlError(f"{path}: an incomplete learned fusion ({what}); fit the weights again (tprl fit-weights)")
    names = learned_fusion_features(K, M)
    if info.get("features") != list(names):
        raise TprlError(f"{path}: the learned fusion's features are not those of {K} levels x {M} radial curves "
                        f"(expected {len(names)}: {names[0]}, ..., {names[-1]}); got {info.get('features')!r:.200}")
    for name in _FUSION_ARRAYS:
        expected = () if name == "fusion_intercept" else (len(names),)
        if arrays[name].shape != expected:
            raise TprlError(f"{path}: {name} has shape {arrays[name].shape}, expected {expected} "
                            f"({'a number' if not expected else 'one per feature'})")
        if not np.isfinite(arrays[name]).all():
            raise TprlError(f"{path}: {name} holds values that are not finite")
    if not (arrays["fusion_std"] > 0).all():
        raise TprlError(f"{path}: fusion_std must be positive")
    C, n_genuine, n_impostor, loss = (info.get(k) for k in ("C", "n_genuine", "n_impostor", "log_loss"))
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (C, loss))
    if not numbers or not math.isfinite(C) or C <= 0 or not math.isfinite(loss) or loss < 0:
        raise TprlError(f"{path}: bad learned fusion metadata: C {C!r}, log_loss {loss!r}")
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (n_genuine, n_impostor)):
        raise TprlError(f"{path}: bad learned fusion metadata: n_genuine {n_genuine!r}, n_impostor {n_impostor!r}")
    return LogisticModel(arrays["fusion_coef"], float(arrays["fusion_intercept"]), arrays["fusion_mean"],
                         arrays["fusion_std"], arrays["fusion_median"], names, float(C), n_genuine, n_impostor,
                         float(loss))


def builtin_weights_path() -> Path:
    """The file of the shipped weights (``"builtin"``), in the installed package."""
    return Path(__file__).resolve().parent.joinpath(*_BUILTIN_WEIGHTS_FILE)


def builtin_weights() -> CurveWeights:
    """The weights shipped with tprl: fitted on built-in faces of seed 100 (K = 20, M = 36).

    ``meta["command"]`` is the ``tprl fit-weights`` command that made them and
    ``meta["tprl_version"]`` the version it ran; ``tests/test_builtin_weights.py``
    fits them again on a small population with that command.
    """
    path = builtin_weights_path()
    if not path.is_file():
        raise TprlError(f"{path}: the built-in weights are missing from this installation of tprl "
                        f"(`make builtin-weights` fits them)")
    return load_weights(path)


def resolve_weights(weights, K: int, M: int) -> CurveWeights:
    """``weights`` as CurveWeights for (K, M).

    ``weights`` is None or ``"uniform"``, ``"upper"``, ``"builtin"``
    (:func:`builtin_weights`), a weights file or a CurveWeights.
    """
    if weights is None or (isinstance(weights, str) and weights == "uniform"):
        return uniform_weights(K, M)
    if isinstance(weights, str) and weights == "upper":
        return upper_face_weights(K, M)
    if isinstance(weights, str) and weights == BUILTIN_WEIGHTS:
        weights = builtin_weights()
    elif not isinstance(weights, CurveWeights):
        weights = load_weights(weights)
    weights.check(K, M)
    return weights


# --------------------------------------------------------------------------- curve quality

def _curve_lengths(curves: np.ndarray, closed: bool) -> np.ndarray:
    """Polyline lengths (n,) of curve stacks (n, T, 3); NaN samples break nothing (they are dropped)."""
    steps = np.linalg.norm(np.diff(curves, axis=1), axis=2)
    if closed:
        steps = np.concatenate([steps, np.linalg.norm(curves[:, :1] - curves[:, -1:], axis=2)], axis=1)
    return np.nansum(steps, axis=1)


def _require_curves(descriptor) -> None:
    if not getattr(descriptor, "has_curves", False):
        raise TprlError(f"{descriptor.meta.get('mesh', 'a descriptor')}: no curves kept (describe it again "
                        f"with this tprl and the 3prl representation to use the curve matchers)")


def curve_quality(descriptor, threshold: float = 0.5, *,
                  max_synthesized: float = MAX_SYNTHESIZED) -> tuple[np.ndarray, np.ndarray]:
    """Which radial and level curves of a descriptor are good enough to compare.

    A radial curve is kept when every sample exists (it reaches the last level
    on the mesh: a hole or the mesh border did not cut it) and its length is at
    least ``threshold`` times both the median length of the face's complete
    radial curves and the mean length of its two neighbours.  A level curve is
    kept when it is closed and at least ``threshold`` times as long as the
    closed level inside it.  Either is left out when more than
    ``max_synthesized`` of its samples lie on surface the pre-processing
    synthesized (``Descriptor.radial_synthesized``, ``level_synthesized``: a
    filled hole the curve crosses, which a curve cut by the hole used to be).

    Parameters
    ----------
    descriptor : Descriptor
        One with curves (the ``"3prl"`` representation).
    threshold : float
        In [0, 1); 0 keeps every complete curve.
    max_synthesized : float
        In [0, 1]; 1 keeps the curves on synthesized surface.

    Returns
    -------
    radial : (M,) bool
    levels : (K,) bool
    """
    _require_curves(descriptor)
    if not 0.0 <= threshold < 1.0:
        raise ValueError(f"threshold must be in [0, 1); got {threshold!r}")
    if not 0.0 <= max_synthesized <= 1.0:
        raise ValueError(f"max_synthesized must be in [0, 1]; got {max_synthesized!r}")
    complete = descriptor.radial_mask.all(axis=1)
    radial = complete.copy()
    if complete.any():
        length = _curve_lengths(descriptor.radial_curves, closed=False)
        length = np.where(complete, length, np.nan)
        median = np.nanmedian(length)
        pair = np.stack([np.roll(length, 1), np.roll(length, -1)])
        seen = np.isfinite(pair).sum(axis=0)
        neighbours = np.divide(np.nansum(pair, axis=0), seen, out=np.full(len(length), np.nan), where=seen > 0)
        with np.errstate(invalid="ignore"):
            radial &= length >= threshold * median
            radial &= ~(length < threshold * neighbours)  # a NaN neighbour mean (both incomplete) passes
    levels = descriptor.level_closed.copy()
    if levels.any():
        length = np.where(levels, _curve_lengths(descriptor.level_curves, closed=True), np.nan)
        inner = np.concatenate([[np.nan], length[:-1]])
        with np.errstate(invalid="ignore"):
            levels &= ~(length < threshold * inner)
            levels &= length > 0
    for kept, fraction in ((radial, getattr(descriptor, "radial_synthesized", None)),
                           (levels, getattr(descriptor, "level_synthesized", None))):
        if fraction is not None:
            kept &= ~(fraction > max_synthesized)
    return radial, levels


# --------------------------------------------------------------------------- per-curve distances

def _present(descriptor, family: str) -> np.ndarray:
    """The curves of a family that exist whole: complete radial curves, closed level curves."""
    _require_curves(descriptor)
    return descriptor.radial_mask.all(axis=1) if family == "radial" else descriptor.level_closed.copy()


def in_face_frame(descriptor, curves: np.ndarray) -> np.ndarray:
    """``curves`` (..., 3) of ``descriptor`` in its own radial frame: about ``C_e``, on (up, side, axis).

    The frame follows the face (its reference points), so two scans of a face
    in any poses give the same curves: the elastic distances, invariant to
    translation and scale but not to rotation, then do not depend on the pose.
    """
    return (curves - descriptor.center) @ descriptor.frame.T


def _stack(descriptors: Sequence, family: str):
    """Curves (n, c, T, 3) in each face's frame, zero where absent, and which exist whole (n, c)."""
    curves, present = [], []
    for d in descriptors:
        ok = _present(d, family)
        c = in_face_frame(d, d.radial_curves if family == "radial" else d.level_curves)
        curves.append(np.where(ok[:, None, None], c, 0.0))
        present.append(ok)
    shapes = {c.shape for c in curves}
    if len(shapes) > 1:
        raise ValueError(f"the descriptors' {family} curves differ in shape: {sorted(shapes)}; "
                         f"describe every face with the same levels, lines and curve_samples")
    return np.stack(curves), np.stack(present)


def _pair_curve_distances(A, PA, B, PB, I, J, opts) -> np.ndarray:
    """Per-curve distances (P, c) of face pairs (A[I[p]], B[J[p]]); NaN where a curve is absent from either."""
    out = np.full((len(I), PA.shape[1]), np.nan)
    for lo in range(0, len(I), _PAIR_CHUNK):
        i, j = I[lo:lo + _PAIR_CHUNK], J[lo:lo + _PAIR_CHUNK]
        p, c = np.nonzero(PA[i] & PB[j])
        if p.size:
            out[lo + p, c] = batch_distances(A[i[p], c], B[j[p], c], opts)
    return out


def usable_curves(descriptors: Sequence, metric: str, quality: float, *,
                  max_synthesized: float = MAX_SYNTHESIZED) -> np.ndarray:
    """Which curves of each descriptor pass :func:`curve_quality` (n, c), for a curve metric."""
    if metric not in FAMILIES:
        raise ValueError(f"metric must be one of {', '.join(FAMILIES)}; got {metric!r}")
    index = 0 if FAMILIES[metric] == "radial" else 1
    return np.stack([curve_quality(d, quality, max_synthesized=max_synthesized)[index] for d in descriptors])


def curve_distances(rows: Sequence, cols: Sequence, metric: str = "elastic_radial",
                    config: MatchConfig | None = None, *, pairs=None, jobs: int = 1,
                    progress=None) -> np.ndarray:
    """Elastic distances of each curve, for gallery x probe pairs or given pairs.

    Every curve that exists whole in both faces is compared (a complete radial
    curve, a closed level curve); the quality filter is applied afterwards, by
    :func:`match_matrix` (so that the same distances serve every threshold).

    Parameters
    ----------
    rows, cols : sequences of Descriptor
    metric : {"elastic_radial", "elastic_levels"}
    config : MatchConfig, optional
        Its elastic options (``rotation``, ``grid``, ``neighbourhood``,
        ``seed_window``); the others do not change these distances.
    pairs : (I, J) int arrays, optional
        Only the pairs ``(rows[I[p]], cols[J[p]])``; default every (row, col).
    jobs : int
        Worker processes (joblib).
    progress : callable, optional
        Called with the number of face pairs done, after each batch.

    Returns
    -------
    (len(rows), len(cols), c) or (P, c) float64
        Radians; NaN where the curve is absent from either face.
    """
    if metric not in FAMILIES:
        raise ValueError(f"metric must be one of {', '.join(FAMILIES)}; got {metric!r}")
    config = config or MatchConfig()
    family = FAMILIES[metric]
    A, PA = _stack(rows, family)
    B, PB = (A, PA) if cols is rows else _stack(cols, family)
    if A.shape[1:] != B.shape[1:]:
        raise ValueError(f"rows and columns hold {family} curves of different shapes: "
                         f"{A.shape[1:]} and {B.shape[1:]}")
    grid = np.indices((len(rows), len(cols)))
    I, J = (np.asarray(pairs[0]), np.asarray(pairs[1])) if pairs is not None else (grid[0].ravel(), grid[1].ravel())
    opts = config.elastic_options(closed=family == "levels")
    report = progress or (lambda n: None)
    parallel = jobs > 1 and len(I) >= 2 * _MIN_PARALLEL_PAIRS
    chunks = min(8 * jobs, len(I) // _MIN_PARALLEL_PAIRS) if parallel else -(-len(I) // _PAIR_CHUNK)
    bounds = np.linspace(0, len(I), max(chunks, 1) + 1).astype(int)
    spans = list(zip(bounds[:-1], bounds[1:]))
    if parallel:
        from joblib import Parallel, delayed

        parts = Parallel(n_jobs=jobs, return_as="generator")(
            delayed(_pair_curve_distances)(A, PA, B, PB, I[a:b], J[a:b], opts) for a, b in spans)
    else:
        parts = (_pair_curve_distances(A, PA, B, PB, I[a:b], J[a:b], opts) for a, b in spans)
    out = []
    for (a, b), part in zip(spans, parts):
        out.append(part)
        report(int(b - a))
    out = np.concatenate(out) if out else np.zeros((0, PA.shape[1]))
    return out if pairs is not None else out.reshape(len(rows), len(cols), -1)


def elastic_cache_options(config: MatchConfig, metric: str) -> dict:
    """The options that change :func:`curve_distances` for ``metric`` (for cache keys)."""
    closed = FAMILIES[metric] == "levels"
    return {"metric": metric, "rotation": config.rotation, "grid": config.grid,
            "neighbourhood": config.neighbourhood, "seed_window": config.seed_window if closed else None,
            "revision": ELASTIC_REVISION[FAMILIES[metric]]}


def combine_curve_distances(D: np.ndarray, weights=None, combine: str = "trimmed", trim: float = 0.2) -> np.ndarray:
    """Face distances from per-curve distances (..., c), NaN where a curve is not compared.

    The weighted mean of the curves compared (``"mean"``), of those left after
    dropping the ``floor(trim * n)`` largest of the ``n`` compared
    (``"trimmed"``, at least one kept), or the weighted median.  A pair with no
    curve compared (or only curves of weight 0) gets :data:`NO_COMMON_CURVE`.
    """
    D = np.asarray(D, dtype=np.float64)
    c = D.shape[-1]
    w = np.ones(c) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (c,):
        raise ValueError(f"weights must have shape ({c},), one per curve; got {w.shape}")
    flat = D.reshape(-1, c)
    present = np.isfinite(flat) & (w[None, :] > 0)
    order = np.argsort(np.where(present, flat, np.inf), axis=1, kind="stable")
    d = np.take_along_axis(np.where(present, flat, 0.0), order, axis=1)
    wt = np.take_along_axis(np.where(present, w[None, :], 0.0), order, axis=1)
    n = present.sum(axis=1)
    if combine == "trimmed":
        keep = np.maximum(1, n - np.floor(trim * n).astype(int))
        wt = np.where(np.arange(c)[None, :] < keep[:, None], wt, 0.0)
    total = wt.sum(axis=1)
    if combine == "median":
        cum = np.cumsum(wt, axis=1)
        idx = np.argmax(cum >= 0.5 * total[:, None], axis=1)
        value = d[np.arange(len(d)), idx]
    else:
        value = np.divide((wt * d).sum(axis=1), total, out=np.zeros(len(d)), where=total > 0)
    none = total <= 0
    if none.any():
        log.warning("%d face pair(s) share no usable curve; their distance is %.4g (pi)", int(none.sum()),
                    NO_COMMON_CURVE)
        value[none] = NO_COMMON_CURVE
    return value.reshape(D.shape[:-1])


def _without_unusable(D: np.ndarray, metric: str, rows: Sequence, cols: Sequence, pairs, config: MatchConfig):
    """Per-curve distances ``D`` (P, c) of ``pairs`` with NaN where a curve fails :func:`curve_quality` in either face.

    Changes ``D`` (the caller's own copy) and returns it.
    """
    I, J = pairs
    usable_rows = usable_curves(rows, metric, config.quality, max_synthesized=config.max_synthesized)
    usable_cols = usable_rows if cols is rows else usable_curves(cols, metric, config.quality,
                                                                 max_synthesized=config.max_synthesized)
    D[~(usable_rows[I] & usable_cols[J])] = np.nan
    return D


def _combined(D: np.ndarray, metric: str, weights: CurveWeights, config: MatchConfig) -> np.ndarray:
    """The face distances of ``metric`` from its usable per-curve distances, with the weights of its family."""
    return combine_curve_distances(D, weights.radial if metric == "elastic_radial" else weights.levels,
                                   config.combine, config.trim)


# --------------------------------------------------------------------------- weighted indexed distance

def _cell_stack(descriptors):
    from .pairwise import stack_descriptors

    return stack_descriptors(descriptors)


def _weighted_indexed_pairs(X, W, Y, V, cells, I, J, *, residuals=False, block=256):
    """Weighted Kabsch + weighted RMS of the pairs (X[I[p]], Y[J[p]]); per-cell residuals (P, K*M) if asked."""
    out = np.empty(len(I))
    res = np.full((len(I), X.shape[1]), np.nan) if residuals else None
    for s0 in range(0, len(I), block):
        i, j = I[s0:s0 + block], J[s0:s0 + block]
        common = W[i] * V[j]
        few = common.sum(axis=1) < 2.5
        if few.any():
            b = int(np.flatnonzero(few)[0])
            raise TprlError(f"indexed distance needs at least 3 points present in both descriptors, "
                            f"got {int(round(common[b].sum()))} for the pair ({i[b]}, {j[b]})")
        w = common * cells[None, :]
        total = w.sum(axis=1)
        if (total <= 0).any():
            w = np.where((total <= 0)[:, None], common, w)  # no weighted point in common: unweighted
            total = w.sum(axis=1)
        P, Q = X[i], Y[j]
        R, t = kabsch(P, Q, weights=w)
        diff = np.einsum("bkl,bpl->bpk", R, P) + t[:, None, :] - Q
        sq = np.einsum("bpk,bpk->bp", diff, diff)
        out[s0:s0 + block] = np.sqrt((w * sq).sum(axis=1) / total)
        if residuals:
            res[s0:s0 + block] = np.where(common > 0, np.sqrt(sq), np.nan)
    return (out, res) if residuals else out


def weighted_indexed(rows: Sequence, cols: Sequence, cells=None, *, pairs=None, residuals: bool = False):
    """The indexed distance with a weight per (k, j) cell, for gallery x probe pairs or given pairs.

    One rigid alignment (weighted Kabsch) of the points present in both faces,
    then the weighted RMS of the residuals, in mm.  Uniform weights give the
    plain ``indexed`` distance.

    Returns
    -------
    (len(rows), len(cols)) or (P,) float64, and with ``residuals`` also the
    per-cell residuals (..., K * M) in mm (NaN where a cell is not in both).
    """
    X, W = _cell_stack(rows)
    Y, V = (X, W) if cols is rows else _cell_stack(cols)
    if X.shape[1] != Y.shape[1]:
        raise ValueError(f"rows and columns have different (K, M): {rows[0].mask.shape} and {cols[0].mask.shape}")
    K, M = rows[0].mask.shape
    cells = np.ones(K * M) if cells is None else np.asarray(cells, dtype=np.float64).reshape(-1)
    if cells.shape != (K * M,):
        raise ValueError(f"cell weights must have {K} x {M} entries, got {cells.size}")
    grid = np.meshgrid(np.arange(len(rows)), np.arange(len(cols)), indexing="ij")
    I, J = (np.asarray(pairs[0]), np.asarray(pairs[1])) if pairs is not None else (grid[0].ravel(), grid[1].ravel())
    found = _weighted_indexed_pairs(X, W, Y, V, cells, I, J, residuals=residuals)
    if pairs is not None:
        return found
    shape = (len(rows), len(cols))
    if residuals:
        return found[0].reshape(shape), found[1].reshape(*shape, -1)
    return found.reshape(shape)


# --------------------------------------------------------------------------- matrices and fusion

def match_matrix(metric: str, rows: Sequence, cols: Sequence | None = None, config: MatchConfig | None = None,
                 weights=None, *, jobs: int = 1, components: dict | None = None, tensors=None,
                 progress=None) -> np.ndarray:
    """The distances of a matcher of this module: gallery x probes, or all pairs of ``rows``.

    Parameters
    ----------
    metric : str
        A name from :data:`CURVE_METRICS` (or ``"indexed"``, for a fusion).
    rows : sequence of Descriptor
    cols : sequence of Descriptor, optional
        The probes; without them, the symmetric matrix of all pairs of ``rows``
        (each pair computed once, zero diagonal).
    config : MatchConfig, optional
    weights : None, "uniform", "upper", "builtin", a weights file or CurveWeights
        ``"fusion_learned"`` needs weights with a learned fusion (:func:`learned_fusion`).
    jobs : int
        Worker processes for the elastic distances.
    components : dict, optional
        Matrices already computed, by metric name: for ``"fusion"``, of its
        metrics; for ``"fusion_learned"``, its ``indexed_weighted`` (with these weights).
    tensors : callable (metric, compute) -> array, optional
        Where the per-curve distances of ``elastic_*`` (and of both families
        for ``fusion_learned``) come from: called with the metric and a
        function that computes them (:func:`curve_distances` over the pairs),
        it returns them, e.g. from a cache.
    progress : callable, optional
        Called with the number of face pairs whose elastic distances were
        computed, as they are (not for distances found in ``tensors``); for
        ``fusion_learned``, half of it for each of the two curve families.
    """
    config = config or MatchConfig()
    if metric not in CURVE_METRICS and metric not in FUSABLE:
        raise ValueError(f"metric must be one of {', '.join(CURVE_METRICS)}; got {metric!r}")
    rows = list(rows)
    square = cols is None
    cols = rows if square else list(cols)
    if not rows or not cols:
        raise ValueError("match_matrix needs at least one descriptor on each side")
    K, M = rows[0].mask.shape
    w = resolve_weights(weights, K, M)
    model = learned_fusion(w) if metric == "fusion_learned" else None
    shape = (len(rows), len(cols))
    if metric == "fusion":
        components = dict(components or {})
        for name in config.fusion:
            if name not in components:
                components[name] = match_matrix(name, rows, None if square else cols, config, w, jobs=jobs,
                                                tensors=tensors)
        return fuse_matrices(components, config, w, square=square)
    I, J = np.triu_indices(len(rows), 1) if square else (a.ravel() for a in np.indices(shape))

    def per_curve(name, report):
        """The per-curve distances (P, c) of family ``name`` of the pairs, NaN where a curve is not usable."""
        def compute():
            return curve_distances(rows, cols, name, config, pairs=(I, J), jobs=jobs, progress=report)

        D = np.array(compute() if tensors is None else tensors(name, compute), dtype=np.float64)
        if D.shape != (len(I), rows[0].radial_curves.shape[0] if name == "elastic_radial" else K):
            raise ValueError(f"per-curve distances of shape {D.shape} for {len(I)} pairs")
        return _without_unusable(D, name, rows, cols, (I, J), config)

    if metric in FAMILIES:
        values = _combined(per_curve(metric, progress), metric, w, config)
    elif metric == "fusion_learned":
        _warn_if_other_features(w, config)
        half = None if progress is None else (lambda n: progress(n / len(FAMILIES)))
        D = {name: per_curve(name, half) for name in FAMILIES}
        scores = {name: _combined(D[name], name, w, config) for name in FAMILIES}
        given = (components or {}).get("indexed_weighted")
        scores["indexed_weighted"] = (weighted_indexed(rows, cols, w.cells, pairs=(I, J)) if given is None
                                      else np.asarray(given, dtype=np.float64)[I, J])
        values = -model.log_odds(_learned_features(D, scores))
    else:
        values = weighted_indexed(rows, cols, w.cells if metric == "indexed_weighted" else None, pairs=(I, J))
    out = np.zeros(shape)
    out[I, J] = values
    if square:
        out[J, I] = values
    return out


def fusion_statistics(components: dict, config: MatchConfig | None = None, weights=None, *,
                      square: bool = False) -> dict:
    """The ``(mu_m, sigma_m)`` that normalize each fusion metric ``m`` (see :func:`fuse_matrices`).

    The impostor statistics of the training population when the weights
    hold them (``weights.impostor``); else the mean and standard deviation of
    the entries of ``components[m]`` (off the diagonal when ``square``; no
    labels are used, and nearly all entries are impostor pairs).
    """
    config = config or MatchConfig()
    stats = weights.impostor if isinstance(weights, CurveWeights) else {}
    out = {}
    for name in config.fusion:
        if name in stats:
            out[name] = tuple(stats[name])
            continue
        D = np.asarray(components[name], dtype=np.float64)
        entries = D[~np.eye(*D.shape, dtype=bool)] if square else D.ravel()
        if entries.size < 2:
            raise TprlError(f"fusion of a single pair needs impostor statistics for {name!r}: use the "
                            f"built-in weights (weights 'builtin'), or fit weights on a training population "
                            f"(tprl fit-weights) and pass them")
        out[name] = (float(entries.mean()), float(entries.std()))
    return out


def fuse_matrices(components: dict, config: MatchConfig | None = None, weights=None, *,
                  square: bool = False, statistics: dict | None = None) -> np.ndarray:
    """Score fusion: ``sum_m a_m (D_m - mu_m) / sigma_m / sum_m a_m`` over the fusion metrics.

    ``mu_m, sigma_m`` are ``statistics[m]`` when given (e.g. those of another
    matrix, to fuse faces' distances to a cohort as their matrix was fused),
    else :func:`fusion_statistics`: the impostor statistics of metric ``m``
    on the training population when the weights were fitted
    (``weights.impostor``), or the mean and standard deviation of the entries
    of ``D_m``.  A square result keeps a zero diagonal.
    """
    config = config or MatchConfig()
    if statistics is None:
        statistics = fusion_statistics(components, config, weights, square=square)
    a = config.fusion_weights or (1.0,) * len(config.fusion)
    total = None
    for name, coef in zip(config.fusion, a):
        D = np.asarray(components[name], dtype=np.float64)
        mu, sigma = statistics[name]
        term = coef * (D - mu) / (sigma if sigma > 0 else 1.0)
        total = term if total is None else total + term
    total = total / sum(a)
    if square:
        np.fill_diagonal(total, 0.0)
    return total


def pair_distance(metric: str, a, b, config: MatchConfig | None = None, weights=None) -> float:
    """One pair of descriptors under a matcher of this module (see :func:`match_matrix`).

    A ``fusion`` given no weights takes the built-in ones (:func:`builtin_weights`):
    one pair has no distribution of its own to normalize the fused metrics by,
    the built-in weights' impostor statistics do.  So does a ``fusion_learned``
    (uniform weights hold no model).  The other matchers' default stays uniform.
    """
    if metric in ("fusion", "fusion_learned") and weights is None:
        log.info("%s of one pair: the built-in weights", metric)
        weights = BUILTIN_WEIGHTS
    return float(match_matrix(metric, [a], [b], config, weights)[0, 0])


# --------------------------------------------------------------------------- learned fusion

def learned_fusion_features(K: int, M: int) -> tuple:
    """The names of the learned fusion's features for descriptors of K levels and M radial curves, in order.

    ``radial_curve_j`` (j = 0 .. M - 1) is the elastic distance of radial
    curve j, ``level_curve_k`` (k = 0 .. K - 1) that of level curve k (NaN
    where either face cannot use the curve); then the pair's
    :data:`LEARNED_FUSION_SCORES`: ``elastic_radial``, ``elastic_levels`` and
    ``indexed_weighted``, with the same weights.
    """
    return (*(f"radial_curve_{j}" for j in range(M)), *(f"level_curve_{k}" for k in range(K)),
            *LEARNED_FUSION_SCORES)


def learned_fusion(weights) -> LogisticModel:
    """The model of ``fusion_learned`` that ``weights`` (CurveWeights) hold; a TprlError if they hold none."""
    model = weights.fusion if isinstance(weights, CurveWeights) else None
    if model is None:
        meta = getattr(weights, "meta", {})
        source = meta.get("path") or f"the {meta.get('kind', 'given')} weights"
        raise TprlError(f"{source}: no learned fusion model, which fusion_learned needs: fit weights on a training "
                        f"population with `tprl fit-weights` (tprl.matching.fit_weights) and pass that file "
                        f"(--weights W.npz)")
    return model


def _learned_features(per_curve: dict, scores: dict) -> np.ndarray:
    """The features (P, M + K + 3) of pairs (:func:`learned_fusion_features`) from their distances."""
    return np.column_stack([per_curve["elastic_radial"], per_curve["elastic_levels"],
                            *(scores[name] for name in LEARNED_FUSION_SCORES)])


def _match_record(config: MatchConfig) -> dict:
    """The match config as a weights file records it (``meta["match"]``)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()}


def _warn_if_other_features(weights: CurveWeights, config: MatchConfig) -> None:
    """Log a warning when the match options that make the learned fusion's features differ from its training's."""
    recorded = weights.meta.get("match")
    if not isinstance(recorded, dict):
        return
    current = _match_record(config)
    changed = [f"{k} {recorded[k]!r} there, {v!r} here" for k, v in current.items()
               if k in recorded and k not in _NOT_FEATURES and recorded[k] != v]
    if changed:
        log.warning("%s: the learned fusion was fitted with other match options (%s): its features are not "
                    "those it learned", weights.meta.get("path", "the weights"), "; ".join(changed))


# --------------------------------------------------------------------------- learned weights

def _separability(genuine: np.ndarray, impostor: np.ndarray) -> np.ndarray:
    """Per column: max(mean impostor / mean genuine - 1, 0); 0 where a column was never compared."""
    with np.errstate(invalid="ignore", divide="ignore"):
        within = np.nanmean(genuine, axis=0)
        between = np.nanmean(impostor, axis=0)
        ratio = between / within
    ratio = np.where(np.isfinite(ratio), ratio, np.where(np.isfinite(between) & (within == 0), np.inf, np.nan))
    finite = np.isfinite(ratio)
    cap = np.nanmax(ratio[finite]) if finite.any() else 1.0
    ratio = np.where(np.isinf(ratio), max(cap, 1.0) * 10.0, ratio)  # a curve that never varies within a subject
    return np.maximum(np.nan_to_num(ratio, nan=1.0) - 1.0, 0.0)


def training_pairs(subjects, *, impostors: int = 20, seed: int = 0):
    """Genuine pairs (every same-subject pair) and seeded random impostor pairs (``impostors`` per scan).

    Returns ``(I, J, genuine)`` with ``I < J``.
    """
    subjects = np.asarray(subjects)
    n = len(subjects)
    I, J = np.triu_indices(n, 1)
    same = subjects[I] == subjects[J]
    rng = np.random.default_rng(seed)
    diff = np.flatnonzero(~same)
    take = rng.choice(diff, size=min(len(diff), impostors * n), replace=False) if len(diff) else diff
    keep = np.concatenate([np.flatnonzero(same), np.sort(take)])
    return I[keep], J[keep], same[keep]


def fit_weights(descriptors: Sequence, subjects, config: MatchConfig | None = None, *, impostors: int = 20,
                seed: int = 0, jobs: int = 1, meta: dict | None = None) -> CurveWeights:
    """Learn curve and cell weights from a training population, with the fusion's impostor statistics.

    Each curve's (or cell's) weight is ``max(B / W - 1, 0)``, normalized to mean 1,
    where ``B`` and ``W`` are the mean of its distances over pairs of scans of
    different subjects and of the same subject: a curve that expressions move
    as much as identity does gets 0, a rigid one much more than 1.  Per-curve
    distances are elastic (radial and level curves); per-cell distances are the
    residuals of the plain indexed alignment.

    Parameters
    ----------
    descriptors : sequence of Descriptor
        The training scans (several per subject, e.g. a neutral and expressions).
    subjects : sequence
        The subject of each scan.
    impostors : int
        Impostor pairs per scan (drawn with ``seed``); every genuine pair is used.

    Returns
    -------
    CurveWeights
        With ``impostor`` statistics of every metric in :data:`FUSABLE`,
        computed with the fitted weights; ``fusion``, the learned fusion's
        logistic regression (``fusion_learned``) fitted on the same pairs,
        genuine against impostor, from their features
        (:func:`learned_fusion_features`) with the fitted weights and
        :data:`LEARNED_FUSION_C`; and ``meta`` recording the training
        counts, the match config, the tprl version and the elastic distances'
        revision (:data:`ELASTIC_REVISION`), with ``meta`` laid over.
    """
    config = config or MatchConfig()
    descriptors = list(descriptors)
    subjects = np.asarray(list(subjects))
    if len(descriptors) != len(subjects):
        raise ValueError(f"{len(descriptors)} descriptors for {len(subjects)} subjects")
    I, J, genuine = training_pairs(subjects, impostors=impostors, seed=seed)
    if not genuine.any() or genuine.all():
        raise TprlError("fitting weights needs several scans of some subjects and more than one subject; "
                        f"got {len(set(subjects.tolist()))} subject(s) for {len(descriptors)} scans")
    K, M = descriptors[0].mask.shape
    per_curve = {name: _without_unusable(curve_distances(descriptors, descriptors, name, config, pairs=(I, J),
                                                         jobs=jobs), name, descriptors, descriptors, (I, J), config)
                 for name in FAMILIES}
    plain_indexed, residuals = weighted_indexed(descriptors, descriptors, pairs=(I, J), residuals=True)
    radial = _separability(per_curve["elastic_radial"][genuine], per_curve["elastic_radial"][~genuine])
    levels = _separability(per_curve["elastic_levels"][genuine], per_curve["elastic_levels"][~genuine])
    cells = _separability(residuals[genuine], residuals[~genuine])
    for name, w in (("radial", radial), ("levels", levels), ("cells", cells)):
        if w.sum() <= 0:
            raise TprlError(f"no {name} curve separates the training subjects (every between/within ratio <= 1)")
    weights = CurveWeights(_normalized(radial, "radial"), _normalized(levels, "levels"),
                           _normalized(cells, "cell").reshape(K, M))
    scores = {
        **{name: _combined(per_curve[name], name, weights, config) for name in FAMILIES},
        "indexed_weighted": weighted_indexed(descriptors, descriptors, weights.cells, pairs=(I, J)),
        "indexed": plain_indexed,
    }
    impostor = {name: (float(s[~genuine].mean()), float(s[~genuine].std())) for name, s in scores.items()}
    fusion = fit_logistic(_learned_features(per_curve, scores), genuine, C=LEARNED_FUSION_C,
                          features=learned_fusion_features(K, M))
    log.info("learned fusion: %d features, balanced log-loss %.4g on %d training pairs", len(fusion.features),
             fusion.log_loss, len(genuine))
    info = {"kind": "fitted", "n_scans": len(descriptors), "n_subjects": int(len(set(subjects.tolist()))),
            "n_genuine": int(genuine.sum()), "n_impostor": int((~genuine).sum()), "impostor_seed": int(seed),
            "match": _match_record(config), "tprl_version": __version__, "elastic_revision": dict(ELASTIC_REVISION),
            **dict(meta or {})}
    return dataclasses.replace(weights, impostor=impostor, meta=info, fusion=fusion)
