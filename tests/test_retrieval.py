"""Retrieval and recognition measures on hand-built matrices with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from tprl.errors import TprlError
from tprl.retrieval import (equal_error_rate, mean_average_precision, paper_retrieval, rank1_rate,
                            retrieval_measures)


def _blocks(subjects, within=1.0, between=10.0):
    s = np.asarray(subjects)
    D = np.where(s[:, None] == s[None, :], within, between).astype(float)
    np.fill_diagonal(D, 0.0)
    return D


def test_perfect_separation():
    subjects = ["a"] * 3 + ["b"] * 3
    D = _blocks(subjects)
    queries = [True, False, False, True, False, False]
    m = retrieval_measures(D, subjects, queries)
    assert m == {"retrieval_errors": 0, "retrieval_queries": 4, "precision": 1.0, "rank1": 1.0, "map": 1.0, "eer": 0.0}


def test_exactly_two_wrong_retrievals():
    subjects = np.array(["a"] * 5 + ["b"] * 5 + ["c"] * 5)
    D = _blocks(subjects)
    # query 0 (subject a) now sees scan 6 (b) nearer than its own scans 3 and 4; query 10 (c) sees nothing wrong
    D[0, 6] = D[6, 0] = 0.5
    D[0, 3] = D[3, 0] = 20.0
    D[0, 4] = D[4, 0] = 20.0
    D[0, 11] = D[11, 0] = 0.7
    queries = np.isin(np.arange(15), [0, 5, 10])
    r = paper_retrieval(D, subjects, queries)
    assert r.errors == 2 and r.retrievals == 12
    assert r.queries[0].wrong == (6, 11)
    assert r.precision == pytest.approx(10 / 12)


def test_single_scan_subjects_are_distractors_not_queries():
    subjects = ["a", "a", "z"]
    D = np.array([[0, 2, 1], [2, 0, 5], [1, 5, 0]], float)
    r = paper_retrieval(D, subjects, [True, False, True])
    assert [q.query for q in r.queries] == [0]  # z has no other scan: skipped
    assert r.errors == 1  # a's nearest other scan is the distractor z
    assert rank1_rate(D, subjects) == 0.5  # probes 0 (miss: z) and 1 (hit: 0)


def test_rank1_and_map_known_values():
    subjects = ["a", "a", "b", "b"]
    D = np.array([[0, 3, 1, 4], [3, 0, 4, 2], [1, 4, 0, 5], [4, 2, 5, 0]], float)
    assert rank1_rate(D, subjects) == 0.0  # every nearest neighbour is of the other subject
    # ranked lists: 0 -> [2, 1, 3]: AP 1/2; 1 -> [3, 0, 2]: 1/2; 2 -> [0, 1, 3]: 1/3; 3 -> [1, 0, 2]: 1/3
    assert mean_average_precision(D, subjects) == pytest.approx((0.5 + 0.5 + 1 / 3 + 1 / 3) / 4)


def test_eer_of_overlapping_scores():
    """Genuine 1, 3; impostors 2, 4, 4, 4.  At t=2: FRR 1/2, FAR 1/4; at t=3: FRR 0, FAR 1/4.
    FRR falls to meet FAR halfway between: EER = 1/4."""
    subjects = ["a", "a", "b", "b"]
    D = np.array([[0, 1, 2, 4], [1, 0, 4, 4], [2, 4, 0, 3], [4, 4, 3, 0]], float)
    assert equal_error_rate(D, subjects) == pytest.approx(0.25)
    # fully inverted scores: every genuine pair farther than every impostor
    D2 = np.array([[0, 9, 1, 1], [9, 0, 1, 1], [1, 1, 0, 9], [1, 1, 9, 0]], float)
    assert equal_error_rate(D2, subjects) == pytest.approx(1.0)


def test_bad_inputs():
    with pytest.raises(TprlError, match="no query has another scan"):
        paper_retrieval(np.zeros((2, 2)), ["a", "b"], [True, True])
    with pytest.raises(ValueError, match="square"):
        rank1_rate(np.zeros((2, 3)), ["a", "b"])
    with pytest.raises(ValueError, match="3 subject labels for a 2x2"):
        rank1_rate(np.zeros((2, 2)), ["a", "b", "c"])
    with pytest.raises(TprlError, match="no subject has two scans"):
        rank1_rate(np.eye(2), ["a", "b"])
    with pytest.raises(ValueError, match="NaN"):
        rank1_rate(np.array([[0, np.nan], [np.nan, 0]]), ["a", "a"])
