"""Retrieval and recognition measures from a distance matrix and subject labels.

- :func:`paper_retrieval`: the paper's protocol (Fig. 4).  Each neutral scan
  is a query; it retrieves as many scans as its subject has other scans (the
  nearest ones, itself excluded); a retrieved scan of another subject is a
  wrong retrieval.
- :func:`rank1_rate`: every scan is a probe against all the others
  (leave-one-out); a hit when its nearest other scan is of its subject.
  Probes whose subject has no other scan are left out.
- :func:`mean_average_precision`: the mean over the same probes of the
  average precision of their ranked lists.
- :func:`equal_error_rate`: the rate at which false acceptances equal false
  rejections, over genuine (same subject) and impostor pairs.

Subjects with a single scan are distractors: they can be retrieved, never
queried.  Ties in distance are broken by the scan order, so results are
deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import TprlError

__all__ = [
    "RetrievalQuery",
    "RetrievalResult",
    "paper_retrieval",
    "rank1_rate",
    "mean_average_precision",
    "equal_error_rate",
    "retrieval_measures",
]


def _check(D, subjects):
    D = np.asarray(D, dtype=np.float64)
    subjects = np.asarray(subjects)
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise ValueError(f"the distance matrix must be square, got {D.shape}")
    if len(subjects) != len(D):
        raise ValueError(f"{len(subjects)} subject labels for a {len(D)}x{len(D)} matrix")
    if not np.isfinite(D).all():
        raise ValueError("the distance matrix holds NaN or infinite values")
    return D, subjects


def _ranking(D, i):
    """Other scans in order of distance from scan i (ties: by index)."""
    order = np.lexsort((np.arange(len(D)), D[i]))
    return order[order != i]


@dataclass(frozen=True)
class RetrievalQuery:
    """One query of the paper's retrieval: what it retrieved and how many were wrong."""

    query: int
    retrieved: tuple
    wrong: tuple

    @property
    def n_wrong(self) -> int:
        return len(self.wrong)


@dataclass(frozen=True)
class RetrievalResult:
    """The paper's retrieval over all queries."""

    queries: tuple

    @property
    def errors(self) -> int:
        """Total wrong retrievals."""
        return sum(q.n_wrong for q in self.queries)

    @property
    def retrievals(self) -> int:
        """Total retrievals counted."""
        return sum(len(q.retrieved) for q in self.queries)

    @property
    def precision(self) -> float:
        """Fraction of retrievals that are right (precision at the subject's depth)."""
        return 1.0 - self.errors / self.retrievals if self.retrievals else float("nan")


def paper_retrieval(D, subjects, is_query) -> RetrievalResult:
    """The paper's retrieval: each query retrieves as many scans as its subject has others.

    Parameters
    ----------
    D : (n, n) float64
    subjects : (n,) labels
    is_query : (n,) bool
        Which scans are queries (the neutral ones in the paper).  Queries whose
        subject has no other scan are skipped (they cannot retrieve anything right).

    Raises
    ------
    TprlError
        If no query has a same-subject match.

    Examples
    --------
    >>> D = np.array([[0, 1, 5, 5], [1, 0, 5, 5], [5, 5, 0, 1], [5, 5, 1, 0]], float)
    >>> paper_retrieval(D, ["a", "a", "b", "b"], [True, False, True, False]).errors
    0
    """
    D, subjects = _check(D, subjects)
    is_query = np.asarray(is_query, dtype=bool)
    if is_query.shape != subjects.shape:
        raise ValueError(f"is_query has {is_query.size} entries for {subjects.size} scans")
    out = []
    for q in np.flatnonzero(is_query):
        depth = int(np.sum(subjects == subjects[q])) - 1
        if depth == 0:
            continue
        retrieved = _ranking(D, q)[:depth]
        wrong = tuple(int(r) for r in retrieved if subjects[r] != subjects[q])
        out.append(RetrievalQuery(int(q), tuple(int(r) for r in retrieved), wrong))
    if not out:
        raise TprlError("no query has another scan of its subject: nothing to retrieve")
    return RetrievalResult(tuple(out))


def _probes(subjects):
    counts = {s: int(np.sum(subjects == s)) for s in np.unique(subjects)}
    probes = np.array([counts[s] > 1 for s in subjects])
    if not probes.any():
        raise TprlError("no subject has two scans: rank-1 and mAP need same-subject matches")
    return np.flatnonzero(probes)


def rank1_rate(D, subjects) -> float:
    """Fraction of probes whose nearest other scan is of the same subject (leave-one-out)."""
    D, subjects = _check(D, subjects)
    probes = _probes(subjects)
    hits = [subjects[_ranking(D, p)[0]] == subjects[p] for p in probes]
    return float(np.mean(hits))


def mean_average_precision(D, subjects) -> float:
    """Mean over probes of the average precision of their ranked lists (same subject = relevant).

    Examples
    --------
    >>> D = np.array([[0, 1, 2], [1, 0, 3], [2, 3, 0]], float)
    >>> mean_average_precision(D, ["a", "b", "a"])  # probes 0 and 2: AP 1/2 and 1/1
    0.75
    """
    D, subjects = _check(D, subjects)
    aps = []
    for p in _probes(subjects):
        relevant = subjects[_ranking(D, p)] == subjects[p]
        ranks = np.flatnonzero(relevant) + 1
        aps.append(np.mean(np.arange(1, len(ranks) + 1) / ranks))
    return float(np.mean(aps))


def equal_error_rate(D, subjects) -> float:
    """Equal error rate of genuine (same subject) against impostor distances.

    The threshold sweeps every distance; the EER is where the false rejection
    rate (genuine pairs above the threshold) crosses the false acceptance
    rate (impostor pairs at or below it), linearly interpolated there.

    Examples
    --------
    >>> D = np.array([[0, 1, 4], [1, 0, 3], [4, 3, 0]], float)
    >>> equal_error_rate(D, ["a", "a", "b"])  # genuine 1 < impostors 3, 4: perfectly separated
    0.0
    """
    D, subjects = _check(D, subjects)
    i, j = np.triu_indices(len(D), 1)
    same = subjects[i] == subjects[j]
    genuine, impostor = D[i, j][same], D[i, j][~same]
    if genuine.size == 0 or impostor.size == 0:
        raise TprlError("the EER needs both genuine and impostor pairs")
    thresholds = np.unique(np.concatenate([genuine, impostor, [-np.inf]]))
    frr = 1.0 - np.searchsorted(np.sort(genuine), thresholds, side="right") / genuine.size
    far = np.searchsorted(np.sort(impostor), thresholds, side="right") / impostor.size
    diff = frr - far  # decreasing from 1 to -1
    k = int(np.argmax(diff <= 0))
    if diff[k] == 0 or k == 0:
        return float(far[k])
    # interpolate between thresholds k-1 (frr > far) and k (frr <= far)
    w = diff[k - 1] / (diff[k - 1] - diff[k])
    return float((1 - w) * (frr[k - 1] + far[k - 1]) / 2 + w * (frr[k] + far[k]) / 2)


def retrieval_measures(D, subjects, is_query) -> dict:
    """Every measure of the study, as the ``report.json`` entry of one metric.

    Returns
    -------
    dict
        ``retrieval_errors``, ``retrieval_queries`` (retrievals counted),
        ``precision``, ``rank1``, ``map``, ``eer``.
    """
    result = paper_retrieval(D, subjects, is_query)
    return {
        "retrieval_errors": result.errors,
        "retrieval_queries": result.retrievals,
        "precision": result.precision,
        "rank1": rank1_rate(D, subjects),
        "map": mean_average_precision(D, subjects),
        "eer": equal_error_rate(D, subjects),
    }
