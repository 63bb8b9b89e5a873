"""Tests of tprl.normalization: the formulas on hand-computed values, the invariances, and the refusals."""

from __future__ import annotations

import numpy as np
import pytest

from tprl.errors import ConfigError, TprlError
from tprl.evaluation import verification_rate
from tprl.normalization import SCORE_NORMS, cohort_statistics, normalize_scores


@pytest.fixture
def scores():
    rng = np.random.default_rng(0)
    D = rng.uniform(1.0, 5.0, size=(4, 6))        # 4 gallery faces x 6 probes
    G = rng.uniform(2.0, 6.0, size=(4, 10))       # each gallery face against 10 cohort faces
    P = rng.uniform(2.0, 6.0, size=(6, 10))       # each probe against them
    return D, G, P


def test_the_formulas_on_a_hand_computed_case():
    D = np.array([[1.0, 4.0]])
    G = np.array([[2.0, 4.0, 6.0]])                  # mean 4, std (ddof=1) 2
    P = np.array([[1.0, 3.0, 5.0], [3.0, 3.0, 9.0]])  # means 3, 5; stds 2, sqrt(12)
    assert normalize_scores(D, G, None, "z") == pytest.approx(np.array([[-1.5, 0.0]]))
    assert normalize_scores(D, None, P, "t") == pytest.approx(np.array([[-1.0, -1 / np.sqrt(12)]]))
    assert normalize_scores(D, G, P, "s") == pytest.approx(np.array([[-1.25, -0.5 / np.sqrt(12)]]))
    # adaptive, top_k=2: each row's two nearest cohort faces (G: 2, 4 -> mean 3, std sqrt 2;
    # P2: 1, 3 -> 2, sqrt 2 and 2, 4 -> 3, sqrt 2)
    P2 = np.array([[1.0, 3.0, 5.0], [2.0, 4.0, 9.0]])
    z = (D - 3.0) / np.sqrt(2.0)
    t = (D - np.array([[2.0, 3.0]])) / np.sqrt(2.0)
    assert normalize_scores(D, G, P2, "as", top_k=2) == pytest.approx(0.5 * (z + t))
    # P's second probe has 3 and 3 as its two nearest: no spread to divide by
    with pytest.raises(TprlError, match="probe_cohort: face 1 lies at the same distance 3 from every"):
        normalize_scores(D, G, P, "as", top_k=2)
    assert np.array_equal(normalize_scores(D, method="none"), D)


def test_z_norm_removes_each_gallery_face_s_own_scale(scores):
    D, G, P = scores
    a = np.array([0.5, 1.0, 2.0, 7.0])[:, None]   # a face's distances stretched and shifted, the cohort's alike
    b = np.array([3.0, -1.0, 0.0, 10.0])[:, None]
    assert normalize_scores(a * D + b, a * G + b, None, "z") == pytest.approx(normalize_scores(D, G, None, "z"))
    assert not np.allclose(normalize_scores(a * D + b, None, P, "t"), normalize_scores(D, None, P, "t"))


def test_t_norm_removes_each_probe_s_own_scale(scores):
    D, G, P = scores
    a = np.linspace(0.3, 4.0, 6)
    b = np.linspace(-2.0, 5.0, 6)
    moved = normalize_scores(a[None, :] * D + b[None, :], None, a[:, None] * P + b[:, None], "t")
    assert moved == pytest.approx(normalize_scores(D, None, P, "t"))


def test_adaptive_s_norm_over_the_whole_cohort_is_s_norm(scores):
    D, G, P = scores
    assert normalize_scores(D, G, P, "as", top_k=10) == pytest.approx(normalize_scores(D, G, P, "s"))
    assert not np.allclose(normalize_scores(D, G, P, "as", top_k=3), normalize_scores(D, G, P, "s"))


def test_cohort_statistics_keep_each_row_s_nearest():
    mean, std = cohort_statistics([[5.0, 1.0, 3.0, 100.0]], top_k=3)
    assert mean == pytest.approx([3.0]) and std == pytest.approx([2.0])


def test_normalization_makes_one_threshold_hold_for_every_face():
    # 30 subjects; each gallery face has its own distance scale (0.5 to 3), which its cohort distances
    # share: raw distances cannot be thresholded alike, Z-normalized ones can
    rng = np.random.default_rng(1)
    n, cohort = 30, 40
    scale = np.linspace(0.5, 3.0, n)[:, None]
    D = scale * rng.normal(10.0, 1.0, size=(n, n))
    D[np.arange(n), np.arange(n)] = scale[:, 0] * rng.normal(6.0, 1.0, size=n)
    G = scale * rng.normal(10.0, 1.0, size=(n, cohort))
    subjects = [f"s{i}" for i in range(n)]
    before = verification_rate(D, subjects, subjects, far=0.01)
    after = verification_rate(normalize_scores(D, G, None, "z"), subjects, subjects, far=0.01)
    assert before < 0.5 < 0.8 < after


@pytest.mark.parametrize("method, kwargs, message", [
    ("q", {}, "score normalization must be one of none, z, t, s, as"),
    ("as", {}, "adaptive S-norm .* needs top_k"),
    ("s", {"top_k": 3}, "top_k is used by adaptive S-norm .* only, not 's'"),
    ("as", {"top_k": 1}, "top_k must be at least 2"),
])
def test_bad_options_are_refused(scores, method, kwargs, message):
    D, G, P = scores
    with pytest.raises(ConfigError, match=message):
        normalize_scores(D, G, P, method, **kwargs)


def test_missing_or_bad_cohorts_are_refused(scores):
    D, G, P = scores
    with pytest.raises(ConfigError, match="needs the probe faces' distances to a cohort"):
        normalize_scores(D, G, None, "s")
    with pytest.raises(ValueError, match="gallery_cohort must have 4 rows"):
        normalize_scores(D, G[:3], P, "z")
    with pytest.raises(TprlError, match="a cohort of 1 faces has no spread"):
        normalize_scores(D, G[:, :1], P, "z")
    bad = G.copy()
    bad[2, 5] = np.nan
    with pytest.raises(TprlError, match=r"gallery_cohort holds 1 non-finite distances; the first is nan at \[2, 5\]"):
        normalize_scores(D, bad, P, "z")
    assert set(SCORE_NORMS) == {"none", "z", "t", "s", "as"}
