"""Face-recognition measures from a gallery x probe distance matrix, with bootstrap intervals.

The counterpart of :mod:`tprl.retrieval` (which works on a square all-pairs
matrix) for the gallery/probe protocols of FRGC and Bosphorus.  The input is a
distance matrix ``D`` of shape ``(n_gallery, n_probes)`` -- row ``i`` is a
gallery scan, column ``j`` a probe scan, smaller means more similar -- and the
subject label of every row and every column.  A gallery may hold more than one
scan of a subject.

Measures
--------
Closed-set identification: the cumulative match characteristic (CMC)
    For a probe of subject ``s``, the distance of a gallery subject ``t`` is
    the smallest distance from the probe to any gallery scan of ``t`` (its
    *best match*).  The gallery subjects are ranked by that distance; the
    probe's *rank* is the position of its own subject in the ranking (1 = the
    nearest subject).  ``CMC(r)`` is the fraction of probes whose rank is at
    most ``r``, for ``r = 1 .. max_rank``; the rank-1 identification rate is
    ``CMC(1)``.  Ranks count gallery *subjects*, not scans.

    Ties: two gallery subjects at the same best distance are ordered by their
    best-matching gallery scan, the one in the earlier row of ``D`` first (a
    subject's best-matching scan is its first row at the minimum distance).
    The rule is deterministic and neither optimistic nor pessimistic: a probe
    tied with an impostor wins when its subject's best scan comes first.

    Open set: a probe whose subject has no scan in the gallery can never be
    identified.  It stays in the denominator and counts as a miss at every
    rank, so the CMC of a probe set with ``m`` such probes out of ``n`` never
    exceeds ``1 - m / n``.  If ``max_rank`` exceeds the number of gallery
    subjects, the curve is flat after that number.

Verification: the ROC, VR at FAR, EER and AUC
    Every entry of ``D`` is a comparison: *genuine* when the gallery and probe
    subjects are the same, *impostor* otherwise (every comparison of an
    open-set probe is an impostor one).  A comparison is accepted at threshold
    ``t`` when its distance is ``<= t``.  The false acceptance rate
    ``FAR(t)`` is the fraction of impostor comparisons accepted, the
    verification rate ``VR(t)`` the fraction of genuine ones accepted (the
    false rejection rate is ``FRR(t) = 1 - VR(t)``).  The ROC sweeps ``t``
    over ``-inf`` and every distinct distance, so it starts at (0, 0) and ends
    at (1, 1).

    ``VR at FAR = f`` is the verification rate at the largest threshold whose
    FAR does not exceed ``f`` (FRGC's "verification rate at 0.1% FAR" is
    ``f = 0.001``).  It is exact, not interpolated: with 1000 impostor
    comparisons and ``f = 0.001``, the threshold may accept one impostor
    comparison, and the VR counts every genuine comparison strictly below the
    second smallest impostor distance (when the two smallest differ).  The
    FARs reported by default are :data:`VERIFICATION_FARS`: 0.01%, 0.1% and 1%.

    A VR at FAR ``f`` is *measurable* only with at least ``1 / f`` impostor
    comparisons (:func:`impostor_comparisons_needed`: 10,000 at 0.01%).  With
    fewer, no threshold can accept an impostor comparison without exceeding
    ``f``, and the "VR" would be the rate at FAR 0, whatever ``f``: such a VR
    is NaN in :class:`RecognitionMeasures` (``None`` in its ``to_dict()``),
    its interval too, and :func:`verification_rate` refuses it.  The
    comparisons are counted with the probe weights, so the rule is the same
    for a weighted column as for repeated ones; a bootstrap resample that
    draws too few impostor comparisons leaves that VR undefined, like a
    resample without genuine comparisons (below).

    The detection error tradeoff (DET) is the same curve in the coordinates
    of an error plot: the false non-match rate ``FNMR(t) = 1 - VR(t)`` (the
    FRR) against the false match rate ``FMR(t) = FAR(t)``
    (:func:`det_curve`; :func:`tprl.viz.plot_det` draws both rates on
    normal-deviate axes).

    The equal error rate (EER) is where ``FRR`` crosses ``FAR``: at the first
    threshold ``t_k`` where ``FRR(t_k) <= FAR(t_k)``, the value ``(FRR +
    FAR) / 2`` linearly interpolated between ``t_{k-1}`` and ``t_k`` to where
    the interpolated ``FRR - FAR`` vanishes (the rule of
    :func:`tprl.retrieval.equal_error_rate`; 0 for separated distances).

    The area under the ROC (AUC) is the probability that a random genuine
    distance is smaller than a random impostor distance, ties counting half:
    the Mann-Whitney statistic ``U / (n_genuine * n_impostor)``, computed from
    the ranks of the genuine distances among the impostor ones (and equal to
    the trapezoidal area under the ROC above).

Bootstrap intervals over subjects
    The scans of one subject are not independent samples, so the resampling
    unit is the probe *subject*: a resample draws as many probe subjects as
    there are, uniformly with replacement, and every probe scan of a subject
    drawn ``c`` times enters the measures with weight ``c`` (its CMC entry and
    each of its genuine and impostor comparisons count ``c`` times).  The
    gallery is kept fixed.  The interval at level ``L`` is the percentile
    interval: the ``(1 - L) / 2`` and ``(1 + L) / 2`` quantiles (linear
    interpolation) of the measure over the resamples.  A resample in which a
    verification measure is undefined (no genuine or no impostor comparison
    drawn, possible only when some probe subjects are absent from the
    gallery; for a VR, also too few impostor comparisons drawn) is left out
    of that measure's quantiles; a VR that is not measurable on the probes
    themselves has the interval ``(nan, nan)``.  The random draws come from ``np.random.default_rng(seed)``:
    the same seed gives the same intervals.

Every measure takes optional per-probe ``weights`` (multiplicities): weighting
column ``j`` by an integer ``c`` gives the same result as repeating the column
``c`` times.  The bootstrap uses exactly this code.

Examples
--------
>>> D = np.array([[0.1, 0.9, 0.8],
...               [0.7, 0.2, 0.3]])
>>> g, p = ["a", "b"], ["a", "b", "b"]
>>> rank1_rate(D, g, p)
1.0
>>> equal_error_rate(D, g, p)
0.0
"""

from __future__ import annotations

import dataclasses
import logging
import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .errors import ConfigError, ConfigTypeError, TprlError

__all__ = [
    "cmc_curve",
    "rank1_rate",
    "roc_curve",
    "det_curve",
    "VERIFICATION_FARS",
    "vr_key",
    "impostor_comparisons_needed",
    "verification_rate",
    "equal_error_rate",
    "roc_auc",
    "bootstrap_intervals",
    "RecognitionMeasures",
    "recognition_measures",
    "pooled_recognition_measures",
    "paired_differences",
]

log = logging.getLogger("tprl.evaluation")

#: The rank of a probe that can never be identified (its subject is not in the gallery).
_MISS = np.iinfo(np.int64).max
#: Elements of a (resamples x comparisons) block the bootstrap holds at once.
_BLOCK = 2_000_000
#: The false acceptance rates of the verification rates reported by default: 0.01%, 0.1% and 1%.
VERIFICATION_FARS = (0.0001, 0.001, 0.01)
#: The FAR of FRGC's headline "verification rate at 0.1% FAR", whose interval ``to_dict()`` also gives as ``vr_ci``.
_HEADLINE_FAR = 0.001


# --------------------------------------------------------------------------- validation


def _label(value, name, k):
    if isinstance(value, str):
        return str(value)
    if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
        return int(value)
    raise TypeError(f"{name} must hold str or int labels, got {type(value).__name__} {value!r} at position {k}")


def _labels(values, name, shape, axis) -> list:
    """Labels as a list of str / int, one per row (``axis=0``) or column (``axis=1``) of a matrix of ``shape``."""
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise TypeError(f"{name} must be a sequence of str or int labels, got {type(values).__name__}")
    if isinstance(values, np.ndarray) and values.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got an array of shape {values.shape}")
    items = [_label(v, name, k) for k, v in enumerate(values)]
    if len(items) != shape[axis]:
        what = ("gallery rows", "probe columns")[axis]
        raise ValueError(f"{name} has {len(items)} labels but D of shape {shape} has {shape[axis]} {what}")
    return items


def _matrix(D) -> np.ndarray:
    D = np.asarray(D, dtype=np.float64)
    if D.ndim != 2:
        raise ValueError(f"D must be a 2-D (n_gallery, n_probes) distance matrix, got shape {D.shape}")
    if D.shape[0] == 0:
        raise ValueError(f"the gallery is empty: D has shape {D.shape}")
    if D.shape[1] == 0:
        raise ValueError(f"there are no probes: D has shape {D.shape}")
    bad = ~np.isfinite(D)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"D holds {int(bad.sum())} non-finite values (NaN or inf); the first is {D[i, j]} "
                         f"at [{i}, {j}] (gallery row {i}, probe column {j})")
    return D


def _weights(weights, n_probes) -> np.ndarray:
    if weights is None:
        return np.ones(n_probes)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n_probes,):
        raise ValueError(f"weights must have one entry per probe, shape ({n_probes},), got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("weights must be finite and non-negative")
    if w.sum() == 0:
        raise ValueError("the weights are all zero: no probe is counted")
    return w


def _positive_int(value, name) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
        raise ConfigTypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    if value < 1:
        raise ConfigError(f"{name} must be >= 1, got {value}")
    return int(value)


def _open_unit(value, name) -> float:
    if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a number in (0, 1), got {type(value).__name__} {value!r}")
    if not 0 < value < 1:
        raise ValueError(f"{name} must be strictly between 0 and 1, got {value}")
    return float(value)


def _fars(far) -> tuple:
    values = [far] if isinstance(far, numbers.Real) else list(far)
    return tuple(dict.fromkeys(_open_unit(f, "far") for f in values))


def vr_key(far) -> str:
    """The key of the VR at ``far`` in the measures' dicts and the reports; ``vr_key(far) + "_ci"`` is its interval's.

    Examples
    --------
    >>> [vr_key(f) for f in VERIFICATION_FARS]
    ['vr_far_0.0001', 'vr_far_0.001', 'vr_far_0.01']
    """
    return f"vr_far_{float(far)!r}"


def impostor_comparisons_needed(far) -> int:
    """The fewest impostor comparisons at which the VR at ``far`` is measurable: ``1 / far``, rounded up.

    With fewer, accepting a single impostor comparison already exceeds
    ``far`` (see the module docstring).

    Examples
    --------
    >>> [impostor_comparisons_needed(f) for f in VERIFICATION_FARS]
    [10000, 1000, 100]
    """
    far = _open_unit(far, "far")
    return math.ceil(1.0 / far - 1e-9)  # 1 / 0.0001 may round a hair above 10000


# --------------------------------------------------------------------------- the problem


@dataclass(frozen=True, eq=False)
class _Problem:
    """A validated distance matrix with its labels as integer codes."""

    D: np.ndarray                 # (G, P) float64
    gallery_code: np.ndarray      # (G,) gallery subject of each row, 0 .. n_gallery_subjects - 1
    probe_gallery: np.ndarray     # (P,) gallery subject of each probe, -1 if absent (open set)
    probe_subject: np.ndarray     # (P,) probe subject of each probe, 0 .. n_probe_subjects - 1
    n_gallery_subjects: int
    n_probe_subjects: int

    def columns(self, mask) -> _Problem:
        """The same gallery against the probe columns in ``mask``."""
        _, subject = np.unique(self.probe_subject[mask], return_inverse=True)
        return _Problem(self.D[:, mask], self.gallery_code, self.probe_gallery[mask], subject.astype(np.int64),
                        self.n_gallery_subjects, int(subject.max()) + 1)


def _problem(D, gallery_subjects, probe_subjects) -> _Problem:
    D = _matrix(D)
    gallery = _labels(gallery_subjects, "gallery_subjects", D.shape, 0)
    probes = _labels(probe_subjects, "probe_subjects", D.shape, 1)
    code = {}
    gallery_code = np.array([code.setdefault(s, len(code)) for s in gallery], dtype=np.int64)
    probe_gallery = np.array([code.get(s, -1) for s in probes], dtype=np.int64)
    seen = {}
    probe_subject = np.array([seen.setdefault(s, len(seen)) for s in probes], dtype=np.int64)
    if (probe_gallery < 0).all():
        log.warning("no probe subject is in the gallery (are the labels of the same type, str or int?)")
    return _Problem(D, gallery_code, probe_gallery, probe_subject, len(code), len(seen))


def _genuine_ranks(problem: _Problem) -> np.ndarray:
    """Rank of each probe's subject among the gallery subjects, ``_MISS`` for open-set probes.

    Returns
    -------
    (P,) int64
    """
    D, code = problem.D, problem.gallery_code
    # rows grouped by subject (codes 0 .. S-1), in row order within a subject
    order = np.argsort(code, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(code[order]) != 0])
    sorted_D = D[order]
    best = np.minimum.reduceat(sorted_D, starts, axis=0)  # (S, P) best distance of each subject
    row = np.where(sorted_D == best[code[order]], order[:, None], len(D))
    first = np.minimum.reduceat(row, starts, axis=0)  # (S, P) its first row at that distance

    ranks = np.full(D.shape[1], _MISS, dtype=np.int64)
    cols = np.flatnonzero(problem.probe_gallery >= 0)
    if cols.size:
        own = problem.probe_gallery[cols]
        b, f = best[:, cols], first[:, cols]
        b_own, f_own = b[own, np.arange(cols.size)], f[own, np.arange(cols.size)]
        beats = (b < b_own) | ((b == b_own) & (f < f_own))
        ranks[cols] = 1 + beats.sum(axis=0)
    return ranks


def _cmc(ranks, W, max_rank) -> np.ndarray:
    """Weighted CMC of each row of weights ``W`` (b, P): (b, max_rank)."""
    hits = ranks[:, None] <= np.arange(1, max_rank + 1)[None, :]
    return (W @ hits) / W.sum(axis=1, keepdims=True)


@dataclass(frozen=True, eq=False)
class _Comparisons:
    """The genuine and impostor comparisons, bucketed on the distinct genuine distances.

    With ``u`` the ``J`` distinct genuine distances, increasing, a genuine
    comparison at ``u[k]`` falls in genuine bucket ``k``; an impostor
    comparison falls in impostor bucket ``2k`` if it lies strictly between
    ``u[k-1]`` and ``u[k]`` (below ``u[0]`` for ``k = 0``, above ``u[J-1]``
    for ``k = J``) and ``2k + 1`` if it equals ``u[k]``.  Every measure of
    verification is a function of the weighted bucket masses, and a weighted
    mass is a sparse product with the probe weights, so the bootstrap costs
    (resamples x comparisons) multiply-adds and no sort.
    """

    genuine_values: np.ndarray     # (J,) the distinct genuine distances, increasing
    genuine_t: sp.csr_matrix       # (J, P): genuine comparisons of each probe in each bucket
    impostor_t: sp.csr_matrix      # (2J + 1, P): impostor comparisons of each probe in each bucket


def _comparisons(problem: _Problem) -> _Comparisons:
    """Bucket the comparisons of a problem with at least one genuine comparison."""
    D = problem.D
    n_probes = D.shape[1]
    is_genuine = problem.gallery_code[:, None] == problem.probe_gallery[None, :]
    is_impostor = ~is_genuine & np.isfinite(D)   # inf: not compared (another population of a pooled set)
    col = np.broadcast_to(np.arange(n_probes), D.shape)
    u, genuine_bucket = np.unique(D[is_genuine], return_inverse=True)  # at least one genuine (_require_pairs)
    impostor = D[is_impostor]
    k = np.searchsorted(u, impostor, side="left")
    impostor_bucket = 2 * k + ((k < u.size) & (np.take(u, k, mode="clip") == impostor))

    def counts(bucket, cols, n_buckets):
        return sp.csr_matrix((np.ones(bucket.size), (bucket, cols)), shape=(n_buckets, n_probes))

    return _Comparisons(u, counts(genuine_bucket.ravel(), col[is_genuine], u.size),
                        counts(impostor_bucket, col[is_impostor], 2 * u.size + 1))


def _require_pairs(problem: _Problem, w) -> None:
    """TprlError unless the probes of non-zero weight have a genuine and an impostor comparison."""
    n_rows = np.bincount(problem.gallery_code, minlength=problem.n_gallery_subjects)
    genuine = np.where(problem.probe_gallery >= 0, n_rows[problem.probe_gallery], 0)
    if w @ genuine == 0:
        raise TprlError("verification needs genuine comparisons (a probe whose subject is in the gallery), "
                        "and there are none")
    if w @ (np.isfinite(problem.D).sum(axis=0) - genuine) == 0:
        raise TprlError("verification needs impostor comparisons (a probe against another subject's gallery scan), "
                        "and there are none: the gallery holds a single subject")


def _verification_point(problem: _Problem, w, fars) -> dict:
    """VR at each FAR (a tuple), EER, AUC and the weighted number of impostor comparisons of one weight vector."""
    _require_pairs(problem, w)
    comparisons = _comparisons(problem)
    m = _verification(comparisons, w[None], fars)
    return {"vr": tuple(float(v) for v in m["vr"][:, 0]), "eer": float(m["eer"][0]), "auc": float(m["auc"][0]),
            "n_impostor": float(np.asarray(comparisons.impostor_t.sum(axis=0)).ravel() @ w)}


def _verification(comparisons: _Comparisons, W, fars) -> dict:
    """VR at each FAR, EER and AUC for each row of probe weights ``W`` (b, P).

    Returns
    -------
    dict
        ``vr`` (len(fars), b), ``eer`` (b,), ``auc`` (b,), NaN in the rows
        that weigh no genuine or no impostor comparison, and ``vr`` NaN at a
        FAR where the row weighs fewer than ``1 / far`` impostor comparisons.
    """
    WT = np.ascontiguousarray(W.T)
    genuine_mass = np.asarray(comparisons.genuine_t @ WT).T      # (b, J)
    impostor_mass = np.asarray(comparisons.impostor_t @ WT).T    # (b, 2J + 1)
    genuine = np.cumsum(genuine_mass, axis=1)
    impostor = np.cumsum(impostor_mass, axis=1)
    genuine_total, impostor_total = genuine[:, -1:], impostor[:, -1:]
    defined = (genuine_total[:, 0] > 0) & (impostor_total[:, 0] > 0)
    zero = np.zeros((len(W), 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        # the ROC at the grid -inf, u[0], ..., u[J-1] (where the VR changes) ...
        vr = np.concatenate([zero, genuine / genuine_total], axis=1)
        far = np.concatenate([zero, impostor[:, 1::2] / impostor_total], axis=1)
        # ... and just below u[k]: the FAR at the last threshold before grid point k + 1
        far_below = impostor[:, 0:-1:2] / impostor_total
        rows = np.arange(len(W))

        # VR at the largest threshold with FAR <= f: the VR only changes at the
        # grid points and the FAR never decreases, so it is the VR at the last
        # grid point with FAR <= f.
        vr_at = np.empty((len(fars), len(W)))
        for i, f in enumerate(fars):
            vr_at[i] = vr[rows, np.count_nonzero(far <= f, axis=1) - 1]
            vr_at[i, impostor_total[:, 0] < impostor_comparisons_needed(f)] = np.nan  # not measurable

        # EER: the first threshold with FRR <= FAR is either inside the interval
        # before the first grid point j with FRR <= FAR (where only the FAR moves:
        # the interpolated EER is the FRR there) or the grid point j itself.
        frr = 1.0 - vr
        j = np.maximum(np.argmax(frr - far <= 0, axis=1), 1)
        frr_p, far_p = frr[rows, j - 1], far_below[rows, j - 1]
        frr_k, far_k = frr[rows, j], far[rows, j]
        d_p, d_k = frr_p - far_p, frr_k - far_k
        w = d_p / (d_p - d_k)
        between = (1 - w) * (frr_p + far_p) / 2 + w * (frr_k + far_k) / 2
        eer = np.where(d_p <= 0, frr_p, np.where(d_k == 0, far_k, between))

        # AUC: each genuine mass at u[k] against the impostor mass above u[k], ties counting half
        above = impostor_total - impostor[:, 1::2]
        auc = np.sum(genuine_mass * (above + impostor_mass[:, 1::2] / 2), axis=1) / (genuine_total[:, 0]
                                                                                   * impostor_total[:, 0])
    vr_at[:, ~defined] = np.nan
    eer[~defined] = np.nan
    auc[~defined] = np.nan
    return {"vr": vr_at, "eer": eer, "auc": auc}


def _roc(problem: _Problem, w):
    """The full ROC of probe weights ``w``: FAR, VR and thresholds at -inf and every distinct distance."""
    D = problem.D
    is_genuine = problem.gallery_code[:, None] == problem.probe_gallery[None, :]
    compared = np.isfinite(D)
    thresholds = np.concatenate([[-np.inf], np.unique(D[compared])])
    at = np.searchsorted(thresholds, np.where(compared, D, thresholds[-1]))
    weight = np.broadcast_to(w, D.shape)
    rates = []
    for mask in (~is_genuine & compared, is_genuine):
        accepted = np.cumsum(np.bincount(at[mask], weights=weight[mask], minlength=thresholds.size))
        rates.append(accepted / accepted[-1])
    return rates[0], rates[1], thresholds


# --------------------------------------------------------------------------- public measures


def cmc_curve(D, gallery_subjects, probe_subjects, *, max_rank=20, weights=None) -> np.ndarray:
    """Cumulative match characteristic: fraction of probes identified within each rank.

    Parameters
    ----------
    D : (n_gallery, n_probes) float64
        Distances, smaller is more similar.
    gallery_subjects : (n_gallery,) str or int labels
    probe_subjects : (n_probes,) str or int labels
    max_rank : int
        Length of the curve.
    weights : (n_probes,) float64, optional
        Multiplicity of each probe (default 1 each).

    Returns
    -------
    (max_rank,) float64
        Entry ``r - 1`` is the (weighted) fraction of probes whose subject's
        best gallery scan ranks at most ``r`` among the gallery subjects.
        Ties and open-set probes are handled as in the module docstring.

    Examples
    --------
    >>> D = np.array([[1.0, 2.0], [3.0, 0.5], [0.5, 4.0]])
    >>> cmc_curve(D, ["a", "b", "c"], ["a", "b"], max_rank=4).tolist()  # probe a: c is nearer
    [0.5, 1.0, 1.0, 1.0]
    """
    max_rank = _positive_int(max_rank, "max_rank")
    problem = _problem(D, gallery_subjects, probe_subjects)
    w = _weights(weights, problem.D.shape[1])
    return _cmc(_genuine_ranks(problem), w[None], max_rank)[0]


def rank1_rate(D, gallery_subjects, probe_subjects, *, weights=None) -> float:
    """Rank-1 identification rate, ``cmc_curve(...)[0]``.

    Examples
    --------
    >>> rank1_rate([[0.2, 0.9], [0.4, 0.1]], [1, 2], [1, 2])
    1.0
    """
    return float(cmc_curve(D, gallery_subjects, probe_subjects, max_rank=1, weights=weights)[0])


def roc_curve(D, gallery_subjects, probe_subjects, *, weights=None):
    """ROC of the genuine against the impostor comparisons.

    Parameters
    ----------
    D, gallery_subjects, probe_subjects, weights
        As in :func:`cmc_curve`.

    Returns
    -------
    far : (T,) float64
        False acceptance rate at each threshold (non-decreasing, 0 to 1).
    vr : (T,) float64
        Verification rate at each threshold (non-decreasing, 0 to 1).
    thresholds : (T,) float64
        ``-inf`` then every distinct distance of ``D``, increasing; a
        comparison is accepted when its distance is ``<= threshold``.

    Raises
    ------
    TprlError
        If there is no genuine or no impostor comparison.

    Examples
    --------
    >>> far, vr, t = roc_curve([[0.0, 2.0], [1.0, 0.0]], ["a", "b"], ["a", "b"])
    >>> t.tolist(), far.tolist(), vr.tolist()
    ([-inf, 0.0, 1.0, 2.0], [0.0, 0.0, 0.5, 1.0], [0.0, 1.0, 1.0, 1.0])
    """
    problem = _problem(D, gallery_subjects, probe_subjects)
    w = _weights(weights, problem.D.shape[1])
    _require_pairs(problem, w)
    return _roc(problem, w)


def _det(far, vr) -> tuple:
    """The DET of a ROC: (false match rate, false non-match rate) = (FAR, 1 - VR)."""
    return np.asarray(far, dtype=np.float64), 1.0 - np.asarray(vr, dtype=np.float64)


def det_curve(D, gallery_subjects, probe_subjects, *, weights=None):
    """Detection error tradeoff: the false non-match rate against the false match rate, at every threshold.

    The ROC of :func:`roc_curve` in error coordinates, at the same thresholds:
    a comparison is accepted when its distance is ``<= threshold``, the false
    match rate is the fraction of impostor comparisons accepted (the FAR), the
    false non-match rate the fraction of genuine ones rejected (``1 - VR``).
    :func:`tprl.viz.plot_det` draws it on normal-deviate axes.

    Parameters
    ----------
    D, gallery_subjects, probe_subjects, weights
        As in :func:`cmc_curve`.

    Returns
    -------
    fmr : (T,) float64
        False match rate at each threshold of :func:`roc_curve` (non-decreasing, 0 to 1).
    fnmr : (T,) float64
        False non-match rate at each threshold (non-increasing, 1 to 0).

    Raises
    ------
    TprlError
        If there is no genuine or no impostor comparison.

    Examples
    --------
    Genuine distances 0 and 0, impostor distances 1 and 2 (thresholds -inf, 0, 1, 2):

    >>> fmr, fnmr = det_curve([[0.0, 2.0], [1.0, 0.0]], ["a", "b"], ["a", "b"])
    >>> fmr.tolist(), fnmr.tolist()
    ([0.0, 0.0, 0.5, 1.0], [1.0, 0.0, 0.0, 0.0])
    """
    far, vr, _ = roc_curve(D, gallery_subjects, probe_subjects, weights=weights)
    return _det(far, vr)


def verification_rate(D, gallery_subjects, probe_subjects, far=0.001, *, weights=None) -> float:
    """Verification rate at the largest threshold whose false acceptance rate is at most ``far``.

    Parameters
    ----------
    far : float
        The false acceptance rate, strictly between 0 and 1 (FRGC: 0.001).

    Other parameters and the definition are those of :func:`roc_curve` and
    the module docstring.

    Raises
    ------
    TprlError
        If there is no genuine or no impostor comparison, or fewer impostor
        comparisons (weighted) than :func:`impostor_comparisons_needed` for
        ``far``: the VR at ``far`` is not measurable.

    Examples
    --------
    Genuine distances 1, 3, 4, 6, impostor distances 2, 5, 7, 9; at FAR 1/4
    the threshold may accept the 2 but not the 5, so the genuine 1, 3 and 4
    are accepted, not the 6:

    >>> D = [[1.0, 2.0, 4.0, 9.0], [5.0, 3.0, 7.0, 6.0]]
    >>> verification_rate(D, ["a", "b"], ["a", "b", "a", "b"], far=0.25)
    0.75
    """
    far = _open_unit(far, "far")
    problem = _problem(D, gallery_subjects, probe_subjects)
    w = _weights(weights, problem.D.shape[1])
    point = _verification_point(problem, w, (far,))
    if math.isnan(point["vr"][0]):
        raise TprlError(f"the VR at FAR {far:g} is not measurable: it needs at least "
                        f"{impostor_comparisons_needed(far):,} impostor comparisons (1 / FAR) and these probes have "
                        f"{point['n_impostor']:,g}; ask for a FAR of at least {1 / point['n_impostor']:.3g}")
    return point["vr"][0]


def equal_error_rate(D, gallery_subjects, probe_subjects, *, weights=None) -> float:
    """Equal error rate: where the false rejection rate crosses the false acceptance rate.

    Linearly interpolated between the last threshold with FRR > FAR and the
    first with FRR <= FAR (see the module docstring).

    Examples
    --------
    >>> equal_error_rate([[0.0, 2.0], [1.0, 0.0]], ["a", "b"], ["a", "b"])
    0.0
    """
    problem = _problem(D, gallery_subjects, probe_subjects)
    w = _weights(weights, problem.D.shape[1])
    return _verification_point(problem, w, ())["eer"]


def roc_auc(D, gallery_subjects, probe_subjects, *, weights=None) -> float:
    """Area under the ROC: P(genuine distance < impostor distance), ties counting half.

    The Mann-Whitney statistic, computed from the ranks of the genuine
    distances among the impostor ones in O(n log n).

    Examples
    --------
    >>> roc_auc([[1.0, 1.0], [3.0, 0.0]], ["a", "b"], ["a", "b"])  # genuine 1, 0; impostors 1, 3
    0.875
    """
    problem = _problem(D, gallery_subjects, probe_subjects)
    w = _weights(weights, problem.D.shape[1])
    return _verification_point(problem, w, ())["auc"]


# --------------------------------------------------------------------------- bootstrap


def _resample_counts(n_subjects, n_resamples, rng) -> np.ndarray:
    """(n_resamples, n_subjects): how many times each subject is drawn in each resample."""
    draws = rng.integers(0, n_subjects, size=(n_resamples, n_subjects))
    draws += (np.arange(n_resamples) * n_subjects)[:, None]
    return np.bincount(draws.ravel(), minlength=n_resamples * n_subjects).reshape(n_resamples, n_subjects)


def _interval(values, level, name) -> tuple:
    ok = ~np.isnan(values)
    if not ok.any():
        raise TprlError(f"the {name} is undefined in every bootstrap resample")
    if not ok.all():
        log.info("%s: undefined (no genuine or no impostor comparison drawn) in %d of %d resamples, left out",
                 name, int((~ok).sum()), values.size)
    lo, hi = np.quantile(values[ok], [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def _bootstrap(problem: _Problem, ranks, comparisons: _Comparisons, fars, n_resamples, level, seed) -> dict:
    rng = np.random.default_rng(seed)
    counts = _resample_counts(problem.n_probe_subjects, n_resamples, rng)
    rank1 = np.empty(n_resamples)
    vr = np.empty((len(fars), n_resamples))
    eer = np.empty(n_resamples)
    auc = np.empty(n_resamples)
    hit = (ranks == 1).astype(np.float64)
    per_resample = 2 * problem.D.shape[1] + 12 * comparisons.genuine_values.size + 8
    chunk = max(1, min(n_resamples, _BLOCK // per_resample))
    for start in range(0, n_resamples, chunk):
        s = slice(start, min(start + chunk, n_resamples))
        W = counts[s][:, problem.probe_subject].astype(np.float64)
        rank1[s] = (W @ hit) / W.sum(axis=1)
        m = _verification(comparisons, W, fars)
        vr[:, s], eer[s], auc[s] = m["vr"], m["eer"], m["auc"]
    out = {"rank1": _interval(rank1, level, "rank-1 rate")}
    n_impostor = comparisons.impostor_t.sum()
    for k, f in enumerate(fars):
        measurable = n_impostor >= impostor_comparisons_needed(f)
        out[vr_key(f)] = _interval(vr[k], level, f"VR at FAR {f}") if measurable else (np.nan, np.nan)
    out["eer"] = _interval(eer, level, "EER")
    out["auc"] = _interval(auc, level, "AUC")
    return out


def bootstrap_intervals(D, gallery_subjects, probe_subjects, *, n_resamples=1000, level=0.95, seed=0,
                        far=VERIFICATION_FARS) -> dict:
    """Percentile bootstrap intervals of the rank-1 rate, the VR at each FAR, the EER and the AUC.

    The probe subjects are resampled with replacement (each probe scan
    weighted by the number of times its subject is drawn); the gallery is kept
    fixed.  See the module docstring.  Precisely: with the ``S`` distinct
    probe subjects numbered in order of first appearance in
    ``probe_subjects``, resample ``b`` is row ``b`` of
    ``np.random.default_rng(seed).integers(0, S, size=(n_resamples, S))``,
    and each measure is the weighted one (``weights=`` of the measure
    functions) with the resulting probe multiplicities.

    Parameters
    ----------
    D, gallery_subjects, probe_subjects
        As in :func:`cmc_curve`.
    n_resamples : int
        Number of bootstrap resamples, >= 1.
    level : float
        Coverage of each interval, in (0, 1).
    seed : int or None
        Seed of ``np.random.default_rng``; the same seed gives the same intervals.
    far : float or sequence of float
        False acceptance rates at which to bound the verification rate.

    Returns
    -------
    dict
        ``"rank1"``, ``"vr_far_<far>"`` for each FAR (``"vr_far_0.001"``),
        ``"eer"`` and ``"auc"``, each a ``(lo, hi)`` tuple of floats;
        ``(nan, nan)`` for a VR that is not measurable (fewer impostor
        comparisons than :func:`impostor_comparisons_needed`).

    Raises
    ------
    TprlError
        If there is no genuine or no impostor comparison.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> D = rng.random((4, 8)) + 2 * (np.arange(4)[:, None] != np.arange(8)[None, :] % 4)
    >>> ci = bootstrap_intervals(D, range(4), [k % 4 for k in range(8)], n_resamples=50, far=0.01)
    >>> sorted(ci), ci["rank1"]
    (['auc', 'eer', 'rank1', 'vr_far_0.01'], (1.0, 1.0))
    """
    n_resamples = _positive_int(n_resamples, "n_resamples")
    level = _open_unit(level, "level")
    fars = _fars(far)
    problem = _problem(D, gallery_subjects, probe_subjects)
    _require_pairs(problem, np.ones(problem.D.shape[1]))
    return _bootstrap(problem, _genuine_ranks(problem), _comparisons(problem), fars, n_resamples, level, seed)


# --------------------------------------------------------------------------- all measures


def _number(x) -> float | None:
    """A JSON-able measure: a float, ``None`` for NaN (a VR that is not measurable)."""
    return None if math.isnan(x) else float(x)


def _pair(ci) -> list | None:
    return None if math.isnan(ci[0]) else [float(ci[0]), float(ci[1])]


@dataclass(frozen=True, eq=False)
class RecognitionMeasures:
    """Identification and verification measures of one probe set against a gallery, with intervals.

    Attributes
    ----------
    cmc : (max_rank,) float64
        The CMC, ranks 1 .. max_rank.
    rank1, rank1_ci : float, (float, float)
        Rank-1 identification rate and its bootstrap interval.
    fars : tuple of float
        The false acceptance rates of ``vr`` and ``vr_ci``.
    vr, vr_ci : tuple of float, tuple of (float, float)
        Verification rate at each FAR of ``fars`` and its interval; NaN (and
        ``(nan, nan)``) at a FAR that ``n_impostor_comparisons`` is too few
        for (:func:`impostor_comparisons_needed`): not measurable.
    eer, eer_ci, auc, auc_ci : float, (float, float)
        Equal error rate, area under the ROC, and their intervals.
    n_probes, n_gallery, n_gallery_subjects : int
        Probe scans, gallery scans, gallery subjects.
    open_set_misses : int
        Probes whose subject is not in the gallery (misses at every rank).
    n_genuine_comparisons, n_impostor_comparisons : int
        The genuine and the impostor comparisons the verification measures count.
    level, n_resamples : float, int
        The bootstrap's level and number of resamples.
    roc : ((T,) float64, (T,) float64)
        FAR and VR at every threshold, for plotting (:attr:`det` in error coordinates).
    per_expression, per_intensity : dict of str to RecognitionMeasures
        The same measures on the probes of each expression / intensity (keys
        sorted; intensities as ``str(int)``), empty when not asked for.
    """

    cmc: np.ndarray
    rank1: float
    rank1_ci: tuple
    fars: tuple
    vr: tuple
    vr_ci: tuple
    eer: float
    eer_ci: tuple
    auc: float
    auc_ci: tuple
    n_probes: int
    n_gallery: int
    n_gallery_subjects: int
    open_set_misses: int
    n_genuine_comparisons: int
    n_impostor_comparisons: int
    level: float
    n_resamples: int
    roc: tuple = field(repr=False)
    per_expression: Mapping = field(default_factory=dict)
    per_intensity: Mapping = field(default_factory=dict)

    @property
    def det(self) -> tuple:
        """``(fmr, fnmr)``: the ROC as a DET, false match rate (the FAR) and false non-match rate (1 - VR)."""
        return _det(*self.roc)

    def verification_rate(self, far) -> float:
        """The VR at one of :attr:`fars` (NaN if not measurable)."""
        for f, v in zip(self.fars, self.vr):
            if f == far:
                return v
        raise ValueError(f"no VR at FAR {far!r}: the measures hold FARs {list(self.fars)}")

    def to_dict(self) -> dict:
        """JSON-able measures.

        Returns
        -------
        dict
            ``rank1``, ``rank1_ci``, ``vr_far_<f>`` and ``vr_far_<f>_ci`` for
            each FAR ``f`` (``vr_far_0.0001``, ``vr_far_0.001``,
            ``vr_far_0.01`` by default), ``vr_ci`` (the same as
            ``vr_far_0.001_ci``, when 0.001 is one of the FARs), ``eer``,
            ``eer_ci``, ``auc``, ``auc_ci``, ``cmc``, ``n_probes``,
            ``n_gallery``, ``n_gallery_subjects``, ``open_set_misses``,
            ``n_genuine_comparisons``, ``n_impostor_comparisons``, ``level``,
            ``n_resamples``, and ``per_expression`` / ``per_intensity``
            mapping each label to the same keys (without ``per_*``).  Floats
            are Python floats, intervals ``[lo, hi]`` lists; a VR that is not
            measurable and its interval are ``None`` (JSON ``null``).
        """
        out = self._measures_dict()
        out["per_expression"] = {k: m._measures_dict() for k, m in self.per_expression.items()}
        out["per_intensity"] = {k: m._measures_dict() for k, m in self.per_intensity.items()}
        return out

    def _measures_dict(self) -> dict:
        out = {"rank1": float(self.rank1), "rank1_ci": _pair(self.rank1_ci)}
        for f, v, ci in zip(self.fars, self.vr, self.vr_ci):
            out[vr_key(f)] = _number(v)
            out[vr_key(f) + "_ci"] = _pair(ci)
        if _HEADLINE_FAR in self.fars:  # the key of reports written before every FAR had its interval's key
            out["vr_ci"] = out[vr_key(_HEADLINE_FAR) + "_ci"]
        out.update({
            "eer": float(self.eer), "eer_ci": _pair(self.eer_ci),
            "auc": float(self.auc), "auc_ci": _pair(self.auc_ci),
            "cmc": [float(c) for c in self.cmc],
            "n_probes": int(self.n_probes), "n_gallery": int(self.n_gallery),
            "n_gallery_subjects": int(self.n_gallery_subjects), "open_set_misses": int(self.open_set_misses),
            "n_genuine_comparisons": int(self.n_genuine_comparisons),
            "n_impostor_comparisons": int(self.n_impostor_comparisons),
            "level": float(self.level), "n_resamples": int(self.n_resamples),
        })
        return out


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _measures(problem: _Problem, *, max_rank, fars, n_resamples, level, seed) -> RecognitionMeasures:
    w = np.ones(problem.D.shape[1])
    _require_pairs(problem, w)
    ranks = _genuine_ranks(problem)
    comparisons = _comparisons(problem)
    point = _verification(comparisons, w[None], fars)
    ci = _bootstrap(problem, ranks, comparisons, fars, n_resamples, level, seed)
    cmc = _cmc(ranks, w[None], max_rank)[0]
    far, vr, _ = _roc(problem, w)
    return RecognitionMeasures(
        cmc=_readonly(cmc), rank1=float(cmc[0]), rank1_ci=ci["rank1"], fars=fars,
        vr=tuple(float(v) for v in point["vr"][:, 0]), vr_ci=tuple(ci[vr_key(f)] for f in fars),
        eer=float(point["eer"][0]), eer_ci=ci["eer"], auc=float(point["auc"][0]), auc_ci=ci["auc"],
        n_probes=int(problem.D.shape[1]), n_gallery=int(problem.D.shape[0]),
        n_gallery_subjects=problem.n_gallery_subjects, open_set_misses=int(np.sum(problem.probe_gallery < 0)),
        n_genuine_comparisons=int(comparisons.genuine_t.sum()),
        n_impostor_comparisons=int(comparisons.impostor_t.sum()),
        level=level, n_resamples=n_resamples, roc=(_readonly(far), _readonly(vr)))


def _sort_key(label):
    return (isinstance(label, str), label)


def _breakdown(problem, labels, what, **options) -> dict:
    out = {}
    for label in sorted(set(labels), key=_sort_key):
        mask = np.array([x == label for x in labels])
        try:
            m = _measures(problem.columns(mask), **options)
        except TprlError as e:
            raise TprlError(f"the probes of {what} {label!r}: {e}") from e
        out[str(label)] = m
    return out


def recognition_measures(D, gallery_subjects, probe_subjects, *, probe_expressions=None, probe_intensities=None,
                         max_rank=20, fars=VERIFICATION_FARS, n_resamples=1000, level=0.95,
                         seed=0) -> RecognitionMeasures:
    """Every identification and verification measure, with bootstrap intervals, and per-subset breakdowns.

    Parameters
    ----------
    D, gallery_subjects, probe_subjects
        As in :func:`cmc_curve`.
    probe_expressions : (n_probes,) str or int labels, optional
        Expression of each probe (``"HA"``); the measures are repeated on the
        probes of each expression, against the whole gallery.
    probe_intensities : (n_probes,) str or int labels, optional
        Intensity of each probe (``2``), likewise; keys ``str(intensity)``.
    max_rank : int
        Length of the CMC.
    fars : sequence of float
        The FARs of the verification rates (:data:`VERIFICATION_FARS`: 0.01%,
        0.1% and 1%).  A VR at a FAR that the probes have too few impostor
        comparisons for is NaN (see the module docstring).
    n_resamples, level, seed
        As in :func:`bootstrap_intervals` (each subset uses the same seed).

    Returns
    -------
    RecognitionMeasures

    Raises
    ------
    TprlError
        If there is no genuine or no impostor comparison (in the whole probe
        set or in one subset).

    Examples
    --------
    >>> D = np.array([[0.1, 0.9, 0.2, 0.8], [0.7, 0.2, 0.6, 0.4]])
    >>> m = recognition_measures(D, ["a", "b"], ["a", "b", "a", "b"], probe_expressions=["NE", "NE", "HA", "HA"],
    ...                          max_rank=2, n_resamples=100)
    >>> m.rank1, m.cmc.tolist(), list(m.per_expression), m.per_expression["HA"].auc
    (1.0, [1.0, 1.0], ['HA', 'NE'], 1.0)
    """
    max_rank = _positive_int(max_rank, "max_rank")
    n_resamples = _positive_int(n_resamples, "n_resamples")
    level = _open_unit(level, "level")
    fars = _fars(fars)
    if not fars:
        raise ValueError("fars must hold at least one false acceptance rate")
    problem = _problem(D, gallery_subjects, probe_subjects)
    shape = problem.D.shape
    expressions = None if probe_expressions is None else _labels(probe_expressions, "probe_expressions", shape, 1)
    intensities = None if probe_intensities is None else _labels(probe_intensities, "probe_intensities", shape, 1)
    options = dict(max_rank=max_rank, fars=fars, n_resamples=n_resamples, level=level, seed=seed)
    return _with_breakdowns(problem, expressions, intensities, options)


def _with_breakdowns(problem, expressions, intensities, options) -> RecognitionMeasures:
    m = _measures(problem, **options)
    per_expression = {} if expressions is None else _breakdown(problem, expressions, "expression", **options)
    per_intensity = {} if intensities is None else _breakdown(problem, intensities, "intensity", **options)
    return dataclasses.replace(m, per_expression=per_expression, per_intensity=per_intensity)


def pooled_recognition_measures(parts, *, max_rank=20, fars=VERIFICATION_FARS, n_resamples=1000, level=0.95,
                                seed=0) -> RecognitionMeasures:
    """The measures of several independent populations pooled: each probe against its own population's gallery.

    Identification pools the probes (a probe is ranked among its own
    gallery's subjects only); verification pools the comparisons made within
    each population (a probe is never compared with another population's
    gallery).  The bootstrap resamples the probe subjects of all populations
    together.  With a single part this is :func:`recognition_measures`.

    Parameters
    ----------
    parts : sequence of mapping
        One per population, with the arguments of :func:`recognition_measures`:
        ``D``, ``gallery_subjects``, ``probe_subjects`` and optionally
        ``probe_expressions`` and ``probe_intensities`` (in every part or in
        none).  Subject labels need not differ between parts: a subject of
        one part is never the same as a subject of another.
    max_rank, fars, n_resamples, level, seed
        As in :func:`recognition_measures`.

    Examples
    --------
    >>> a = dict(D=np.array([[0.1, 0.9], [0.8, 0.2]]), gallery_subjects=["x", "y"], probe_subjects=["x", "y"])
    >>> b = dict(D=np.array([[0.9, 0.1], [0.2, 0.8]]), gallery_subjects=["x", "y"], probe_subjects=["x", "y"])
    >>> m = pooled_recognition_measures([a, b], max_rank=2, n_resamples=50)
    >>> m.rank1, m.n_probes, m.n_gallery_subjects
    (0.5, 4, 4)
    """
    max_rank = _positive_int(max_rank, "max_rank")
    n_resamples = _positive_int(n_resamples, "n_resamples")
    level = _open_unit(level, "level")
    fars = _fars(fars)
    problem, labels = _pooled_problem(parts)
    options = dict(max_rank=max_rank, fars=fars, n_resamples=n_resamples, level=level, seed=seed)
    return _with_breakdowns(problem, labels["probe_expressions"] or None, labels["probe_intensities"] or None,
                            options)


def _pooled_problem(parts):
    """One problem of independent populations: their matrices on a block diagonal, ``inf`` between.

    ``inf`` marks the comparisons that were not made (a probe against another
    population's gallery): they never rank and never count as impostors.
    Returns the problem and the concatenated probe labels (expressions, intensities).
    """
    parts = list(parts)
    if not parts:
        raise ValueError("pooled measures need at least one part")
    known = {"D", "gallery_subjects", "probe_subjects", "probe_expressions", "probe_intensities"}
    blocks, gallery, probes, labels = [], [], [], {"probe_expressions": [], "probe_intensities": []}
    for k, part in enumerate(parts):
        unknown = sorted(set(part) - known)
        if unknown:
            raise ValueError(f"part {k}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
        D = _matrix(part["D"])
        blocks.append(D)
        gallery += [(k, s) for s in _labels(part["gallery_subjects"], f"part {k} gallery_subjects", D.shape, 0)]
        probes += [(k, s) for s in _labels(part["probe_subjects"], f"part {k} probe_subjects", D.shape, 1)]
        for name, values in labels.items():
            if (part.get(name) is None) != (parts[0].get(name) is None):
                raise ValueError(f"part {k}: give {name} in every part or in none")
            if part.get(name) is not None:
                values += _labels(part[name], f"part {k} {name}", D.shape, 1)
    combined = np.full((sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)), np.inf)
    r = c = 0
    for b in blocks:
        combined[r:r + b.shape[0], c:c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    code = {}
    gallery_code = np.array([code.setdefault(s, len(code)) for s in gallery], dtype=np.int64)
    probe_gallery = np.array([code.get(s, -1) for s in probes], dtype=np.int64)
    seen = {}
    probe_subject = np.array([seen.setdefault(s, len(seen)) for s in probes], dtype=np.int64)
    problem = _Problem(combined, gallery_code, probe_gallery, probe_subject, len(code), len(seen))
    return problem, labels


def paired_differences(parts_a, parts_b, *, fars=VERIFICATION_FARS, n_resamples=1000, level=0.95, seed=0) -> dict:
    """The differences ``a - b`` of rank-1, VR at each FAR and EER between two metrics on the same probes, paired.

    Both metrics are evaluated on the same bootstrap resamples of the probe
    subjects, so the interval is that of the difference itself (narrower than
    what two separate intervals suggest when the metrics err on the same probes).
    A difference whose interval excludes 0 is one the data can tell.

    Parameters
    ----------
    parts_a, parts_b : sequence of mapping
        As in :func:`pooled_recognition_measures`, one per population, with the
        same labels in the same order in ``a`` and ``b`` (only ``D`` differs).
    fars, n_resamples, level, seed
        As in :func:`recognition_measures`.

    Returns
    -------
    dict
        ``"rank1"``, ``"vr_far_<f>"`` for each FAR, ``"eer"``: each
        ``{"difference": x, "ci": [lo, hi]}``; ``{"difference": None, "ci":
        None}`` for a VR that is not measurable (too few impostor comparisons).

    Raises
    ------
    ValueError
        If the two sets of parts do not have the same shapes and labels.

    Examples
    --------
    >>> good = dict(D=np.array([[0.1, 0.9], [0.8, 0.2]]), gallery_subjects=["x", "y"], probe_subjects=["x", "y"])
    >>> bad = {**good, "D": np.array([[0.9, 0.1], [0.2, 0.8]])}
    >>> paired_differences([good], [bad], n_resamples=50)["rank1"]["difference"]
    1.0
    """
    parts_a, parts_b = list(parts_a), list(parts_b)
    n_resamples = _positive_int(n_resamples, "n_resamples")
    level = _open_unit(level, "level")
    fars = _fars(fars)
    if len(parts_a) != len(parts_b):
        raise ValueError(f"parts_a has {len(parts_a)} parts and parts_b {len(parts_b)}: pair the same populations")
    for k, (pa, pb) in enumerate(zip(parts_a, parts_b)):
        for name in ("gallery_subjects", "probe_subjects"):
            if list(pa[name]) != list(pb[name]):
                raise ValueError(f"part {k}: the two metrics have different {name}; pair the same probes")
        if np.shape(pa["D"]) != np.shape(pb["D"]):
            raise ValueError(f"part {k}: matrices of shapes {np.shape(pa['D'])} and {np.shape(pb['D'])}")
    problems = [_pooled_problem(parts)[0] for parts in (parts_a, parts_b)]
    for problem in problems:
        _require_pairs(problem, np.ones(problem.D.shape[1]))
    counts = _resample_counts(problems[0].n_probe_subjects, n_resamples, np.random.default_rng(seed))
    W = np.vstack([np.ones((1, problems[0].D.shape[1])), counts[:, problems[0].probe_subject].astype(np.float64)])
    values = []
    for problem in problems:
        hit = (_genuine_ranks(problem) == 1).astype(np.float64)
        m = _verification(_comparisons(problem), W, fars)
        values.append({"rank1": (W @ hit) / W.sum(axis=1), "eer": m["eer"],
                       **{vr_key(f): m["vr"][i] for i, f in enumerate(fars)}})
    out = {}
    for name in ("rank1", *(vr_key(f) for f in fars), "eer"):
        diff = values[0][name] - values[1][name]
        if np.isnan(diff[0]):  # a VR at a FAR below 1 / the impostor comparisons
            out[name] = {"difference": None, "ci": None}
        else:
            out[name] = {"difference": float(diff[0]), "ci": list(_interval(diff[1:], level, f"{name} difference"))}
    return out
