"""Gallery x probe recognition measures on matrices with known answers, and their bootstrap intervals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tprl.errors import TprlError
from tprl.evaluation import (VERIFICATION_FARS, RecognitionMeasures, bootstrap_intervals, cmc_curve, det_curve,
                             equal_error_rate, impostor_comparisons_needed, rank1_rate, recognition_measures, roc_auc,
                             roc_curve, verification_rate)

# 3 gallery subjects (rows a, b, c) x 5 probes (a, b, c, a, b), every distance distinct.
# Genuine 1, 3, 4, 8, 12; impostors 2, 5, 6, 7, 9, 10, 11, 13, 14, 15.
# Probe ranks: 1 (a=1), 2 (a=2 < b=3), 1 (c=4), 2 (b=7 < a=8), 3 (a=10, c=11 < b=12).
HAND_D = np.array([[1, 2, 15, 8, 10],
                   [13, 3, 5, 7, 12],
                   [14, 6, 4, 9, 11]], dtype=float)
HAND_G = ["a", "b", "c"]
HAND_P = ["a", "b", "c", "a", "b"]


def _perfect(n_subjects=5, probes_per_subject=3):
    g = np.arange(n_subjects)
    p = np.repeat(g, probes_per_subject)
    D = np.where(g[:, None] == p[None, :], 0.0, 1.0)
    return D, g, p


# ---------------------------------------------------------------- references written the slow, obvious way


def _reference_ranks(D, g, p):
    """Rank of each probe's subject; subjects ordered by (best distance, row of their first best scan)."""
    ranks = []
    for j, s in enumerate(p):
        if s not in set(g):
            ranks.append(np.inf)
            continue
        keys = {}
        for i, t in enumerate(g):
            if t not in keys or D[i, j] < keys[t][0]:
                keys[t] = (D[i, j], i)
        ordered = sorted(keys, key=lambda t: keys[t])
        ranks.append(ordered.index(s) + 1)
    return np.array(ranks)


def _reference_auc(D, g, p):
    same = np.asarray(g)[:, None] == np.asarray(p)[None, :]
    gen, imp = D[same], D[~same]
    return float(np.mean((gen[:, None] < imp[None, :]) + 0.5 * (gen[:, None] == imp[None, :])))


def _reference_eer(far, vr):
    """tprl.retrieval.equal_error_rate's interpolation, on every threshold of the ROC."""
    frr = 1 - vr
    diff = frr - far
    k = int(np.argmax(diff <= 0))
    if diff[k] == 0 or k == 0:
        return float(far[k])
    w = diff[k - 1] / (diff[k - 1] - diff[k])
    return float((1 - w) * (frr[k - 1] + far[k - 1]) / 2 + w * (frr[k] + far[k]) / 2)


def _tied_problem(seed, n_gallery=7, n_probes=11):
    """Integer distances (many ties), repeated gallery subjects, one open-set probe subject."""
    rng = np.random.default_rng(seed)
    g = rng.integers(0, 4, n_gallery)
    g[:4] = np.arange(4)  # every subject 0..3 in the gallery, some twice
    p = rng.integers(0, 5, n_probes)  # subject 4 is never in the gallery
    p[:2] = [0, 1]
    D = rng.integers(0, 6, (n_gallery, n_probes)).astype(float)
    return D, g, p


# ---------------------------------------------------------------- known values


def test_perfect_matrix():
    D, g, p = _perfect(n_subjects=11, probes_per_subject=10)  # 110 x 10 impostor comparisons: enough for 0.1%
    m = recognition_measures(D, g, p, max_rank=4, n_resamples=50)
    assert m.rank1 == 1.0 and m.cmc.tolist() == [1.0] * 4
    assert m.fars == VERIFICATION_FARS == (0.0001, 0.001, 0.01)
    assert np.isnan(m.vr[0]) and m.vr[1:] == (1.0, 1.0) and m.eer == 0.0 and m.auc == 1.0
    assert m.rank1_ci == (1.0, 1.0) and m.vr_ci[1] == m.vr_ci[2] == (1.0, 1.0) and m.eer_ci == (0.0, 0.0)
    assert np.isnan(m.vr_ci[0]).all()  # 1,100 impostor comparisons, fewer than the 10,000 of FAR 0.01%
    assert verification_rate(D, g, p, far=0.001) == 1.0
    assert (m.n_probes, m.n_gallery, m.n_gallery_subjects, m.open_set_misses) == (110, 11, 11, 0)
    assert (m.n_genuine_comparisons, m.n_impostor_comparisons) == (110, 1100)


def test_hand_made_cmc():
    assert cmc_curve(HAND_D, HAND_G, HAND_P, max_rank=4).tolist() == [0.4, 0.8, 1.0, 1.0]
    assert rank1_rate(HAND_D, HAND_G, HAND_P) == 0.4


def test_hand_made_roc():
    far, vr, t = roc_curve(HAND_D, HAND_G, HAND_P)
    assert t.tolist() == [-np.inf] + list(range(1, 16))
    accepted_genuine = [0, 1, 1, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5]
    accepted_impostor = [0, 0, 1, 1, 1, 2, 3, 4, 4, 5, 6, 7, 7, 8, 9, 10]
    np.testing.assert_allclose(vr, np.array(accepted_genuine) / 5)
    np.testing.assert_allclose(far, np.array(accepted_impostor) / 10)


def test_hand_made_det():
    # the same thresholds: the impostors accepted (FMR) and the genuine comparisons rejected (FNMR), out of 10 and 5
    fmr, fnmr = det_curve(HAND_D, HAND_G, HAND_P)
    rejected_genuine = [5, 4, 4, 3, 2, 2, 2, 2, 1, 1, 1, 1, 0, 0, 0, 0]
    accepted_impostor = [0, 0, 1, 1, 1, 2, 3, 4, 4, 5, 6, 7, 7, 8, 9, 10]
    np.testing.assert_allclose(fnmr, np.array(rejected_genuine) / 5, atol=1e-15)
    np.testing.assert_allclose(fmr, np.array(accepted_impostor) / 10, atol=0)
    # weighted: probe 1 (genuine 3, impostors 2 and 6) counted twice
    fmr, fnmr = det_curve(HAND_D, HAND_G, HAND_P, weights=[1, 2, 1, 1, 1])
    np.testing.assert_allclose(fnmr[:5], np.array([6, 5, 5, 3, 2]) / 6, atol=1e-15)  # thresholds -inf, 1, 2, 3, 4
    np.testing.assert_allclose(fmr[:5], np.array([0, 0, 2, 2, 2]) / 12, atol=0)
    # the measures hold the same curve
    m = recognition_measures(HAND_D, HAND_G, HAND_P, n_resamples=10)
    for a, b in zip(m.det, det_curve(HAND_D, HAND_G, HAND_P)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("far, vr", [(0.1, 0.6), (0.15, 0.6), (0.3, 0.6), (0.4, 0.8), (0.5, 0.8), (0.75, 1.0)])
def test_hand_made_verification_rate(far, vr):
    # FAR 0.1 accepts the impostor 2 but not the 5: the genuine 3 and 4 after the 2 count too
    assert verification_rate(HAND_D, HAND_G, HAND_P, far=far) == vr


def test_far_keys_and_the_impostor_comparisons_each_far_needs():
    assert [impostor_comparisons_needed(f) for f in VERIFICATION_FARS] == [10_000, 1_000, 100]
    assert [impostor_comparisons_needed(f) for f in (0.1, 0.05, 0.25, 1 / 3, 0.3)] == [10, 20, 4, 3, 4]
    m = recognition_measures(HAND_D, HAND_G, HAND_P, n_resamples=10)
    assert {"vr_far_0.0001", "vr_far_0.0001_ci", "vr_far_0.001", "vr_far_0.01_ci"} <= set(m.to_dict())
    with pytest.raises(ValueError, match="far must be strictly between 0 and 1"):
        impostor_comparisons_needed(0.0)


def test_vr_below_one_impostor_comparison_is_not_measurable():
    # 10 impostor comparisons: FAR 0.05 would need 20. Accepting the impostor 2 is already FAR 0.1, so the old
    # answer, 0.2 (the genuine 1 only), was the VR at FAR 0 whatever the FAR asked for.
    with pytest.raises(TprlError, match=r"VR at FAR 0.05 is not measurable: it needs at least 20 impostor "
                                        r"comparisons \(1 / FAR\) and these probes have 10; ask for a FAR of "
                                        r"at least 0.1"):
        verification_rate(HAND_D, HAND_G, HAND_P, far=0.05)
    # the weights count: each column twice is 20 impostor comparisons, as repeating the columns
    w = np.full(5, 2.0)
    assert verification_rate(HAND_D, HAND_G, HAND_P, far=0.05, weights=w) == 0.2 == verification_rate(
        np.repeat(HAND_D, 2, axis=1), HAND_G, np.repeat(HAND_P, 2), far=0.05)
    m = recognition_measures(HAND_D, HAND_G, HAND_P, fars=(0.05, 0.1), n_resamples=50)
    assert np.isnan(m.vr[0]) and np.isnan(m.vr_ci[0]).all() and m.vr[1] == 0.6
    assert m.n_impostor_comparisons == 10 and m.n_genuine_comparisons == 5
    d = json.loads(json.dumps(m.to_dict(), allow_nan=False))  # valid JSON: null, not NaN
    assert d["vr_far_0.05"] is None and d["vr_far_0.05_ci"] is None and d["vr_far_0.1"] == 0.6
    assert d["n_impostor_comparisons"] == 10 and "vr_ci" not in d  # no FAR 0.1%: no headline interval
    ci = bootstrap_intervals(HAND_D, HAND_G, HAND_P, n_resamples=50, far=(0.05, 0.1))
    assert np.isnan(ci["vr_far_0.05"]).all() and not np.isnan(ci["vr_far_0.1"]).any()


def test_vr_at_exactly_one_over_far_impostor_comparisons():
    # 2 gallery subjects, 100 probes with one impostor comparison each: FAR 1% may accept one of them
    p = np.repeat(["a", "b"], 50)
    D = np.where(np.array(["a", "b"])[:, None] == p[None, :], 0.5, 3.0)
    D[1, 0] = 1.0        # the one impostor comparison below 3 (probe 0 of a against b)
    D[0, 1] = 2.0        # a genuine comparison between it and the other impostor comparisons
    assert verification_rate(D, ["a", "b"], p, far=0.01) == 1.0   # the impostor at 1 accepted, then the genuine 2
    assert verification_rate(D[:, 1:], ["a", "b"], p[1:], far=0.02) == 1.0  # 99 comparisons, none below 3
    with pytest.raises(TprlError, match="needs at least 100 impostor comparisons .* these probes have 99"):
        verification_rate(D[:, 1:], ["a", "b"], p[1:], far=0.01)
    with pytest.raises(TprlError, match="needs at least 102 impostor comparisons"):
        verification_rate(D, ["a", "b"], p, far=0.0099)
    m = recognition_measures(D, ["a", "b"], p, n_resamples=20)
    assert np.isnan(m.vr[:2]).all() and np.isnan(m.vr_ci[:2]).all() and m.vr[2] == m.vr_ci[2][1] == 1.0


def test_hand_made_eer_and_auc():
    # FRR = FAR = 0.4 at threshold 7 (genuine 1, 3, 4 accepted; impostors 2, 5, 6, 7)
    assert equal_error_rate(HAND_D, HAND_G, HAND_P) == pytest.approx(0.4, abs=1e-12)
    # genuine distances beat 10, 9, 9, 6 and 3 of the 10 impostors: 37 / 50
    assert roc_auc(HAND_D, HAND_G, HAND_P) == pytest.approx(0.74, abs=1e-12)


def test_eer_interpolates_between_thresholds():
    # genuine 1, 3; impostors 2, 4: FRR - FAR is 1/2 at threshold 1 and -1/2 at 2 -> EER 1/2
    D = np.array([[1.0, 4.0], [2.0, 3.0]])
    assert equal_error_rate(D, ["a", "b"], ["a", "b"]) == pytest.approx(0.5)
    # a tie between a genuine and an impostor distance counts half in the AUC
    assert roc_auc([[1.0, 1.0], [1.0, 1.0]], ["a", "b"], ["a", "b"]) == 0.5


def test_random_matrix_is_chance():
    rng = np.random.default_rng(3)
    n_subjects, n_probes = 200, 1000
    g = np.arange(n_subjects)
    p = rng.integers(0, n_subjects, n_probes)
    D = rng.random((n_subjects, n_probes))
    cmc = cmc_curve(D, g, p, max_rank=20)
    assert cmc[0] < 0.02  # expected 1 / 200
    np.testing.assert_allclose(cmc, np.arange(1, 21) / n_subjects, atol=0.04)  # the rank is uniform
    assert roc_auc(D, g, p) == pytest.approx(0.5, abs=0.04)
    assert equal_error_rate(D, g, p) == pytest.approx(0.5, abs=0.06)


def test_best_of_several_gallery_scans():
    # the probe of a is nearest to a's second scan (row 2), not its first (row 0)
    D = np.array([[5.0], [2.0], [1.0]])
    assert cmc_curve(D, ["a", "b", "a"], ["a"], max_rank=2).tolist() == [1.0, 1.0]
    # ranks count subjects, not scans: two scans of b before a put a at rank 2, not 3
    D = np.array([[1.0], [1.5], [2.0]])
    assert cmc_curve(D, ["b", "b", "a"], ["a"], max_rank=3).tolist() == [0.0, 1.0, 1.0]


def test_ties_favour_the_earlier_gallery_row():
    D = np.array([[1.0], [1.0]])
    assert rank1_rate(D, ["a", "b"], ["b"]) == 0.0
    assert rank1_rate(D, ["b", "a"], ["b"]) == 1.0
    # a subject's place in a tie is its first scan at its best distance: a (row 1) before b (row 2)
    assert rank1_rate([[3.0], [1.0], [1.0]], ["b", "a", "b"], ["b"]) == 0.0


@pytest.mark.parametrize("seed", range(12))
def test_measures_agree_with_slow_references(seed):
    D, g, p = _tied_problem(seed)
    ranks = _reference_ranks(D, g, p)
    np.testing.assert_allclose(cmc_curve(D, g, p, max_rank=6), [np.mean(ranks <= r) for r in range(1, 7)])
    far, vr, _ = roc_curve(D, g, p)
    for f in (0.05, 0.1, 0.3, 0.5):
        assert verification_rate(D, g, p, far=f) == vr[np.flatnonzero(far <= f)[-1]]
    assert equal_error_rate(D, g, p) == pytest.approx(_reference_eer(far, vr), abs=1e-12)
    assert roc_auc(D, g, p) == pytest.approx(_reference_auc(D, g, p), abs=1e-12)
    assert roc_auc(D, g, p) == pytest.approx(np.trapezoid(vr, far), abs=1e-12)


def test_open_set_probe_is_a_miss_at_every_rank():
    g = ["a", "b", "c"]
    p = ["a", "b", "z", "z"]
    D = np.where(np.array(g)[:, None] == np.array(p)[None, :], 0.0, 1.0)
    # max_rank beyond the 3 gallery subjects: still length 5, flat at the end
    assert cmc_curve(D, g, p, max_rank=5).tolist() == [0.5] * 5
    m = recognition_measures(D, g, p, max_rank=5, n_resamples=50)
    assert m.open_set_misses == 2 and m.n_gallery_subjects == 3
    assert m.to_dict()["open_set_misses"] == 2
    # the open-set probes' comparisons are all impostor ones, all at 1 > the genuine 0
    assert m.eer == 0.0 and m.auc == 1.0 and m.n_impostor_comparisons == 2 * 2 + 2 * 3
    assert recognition_measures(D, g, p, fars=(0.1, 0.5), n_resamples=50).vr == (1.0, 1.0)


# ---------------------------------------------------------------- weights


@pytest.mark.parametrize("seed", range(5))
def test_weights_equal_replicated_columns(seed):
    D, g, p = _tied_problem(seed)
    w = np.random.default_rng(seed).integers(1, 4, D.shape[1])
    Dr, pr = np.repeat(D, w, axis=1), np.repeat(p, w)
    np.testing.assert_allclose(cmc_curve(D, g, p, max_rank=5, weights=w), cmc_curve(Dr, g, pr, max_rank=5))
    for a, b in zip(roc_curve(D, g, p, weights=w), roc_curve(Dr, g, pr)):
        np.testing.assert_allclose(a, b)
    for f in (0.1, 0.3):
        assert verification_rate(D, g, p, far=f, weights=w) == verification_rate(Dr, g, pr, far=f)
    assert equal_error_rate(D, g, p, weights=w) == pytest.approx(equal_error_rate(Dr, g, pr), abs=1e-12)
    assert roc_auc(D, g, p, weights=w) == pytest.approx(roc_auc(Dr, g, pr), abs=1e-12)


def test_zero_weight_drops_the_column():
    D, g, p = _tied_problem(0)
    w = np.ones(D.shape[1])
    w[[3, 7]] = 0
    keep = w > 0
    assert rank1_rate(D, g, p, weights=w) == rank1_rate(D[:, keep], g, p[keep])
    assert verification_rate(D, g, p, far=0.2, weights=w) == verification_rate(D[:, keep], g, p[keep], far=0.2)
    assert equal_error_rate(D, g, p, weights=w) == pytest.approx(equal_error_rate(D[:, keep], g, p[keep]))


# ---------------------------------------------------------------- bootstrap


def _noisy(seed, n_subjects=30, probes_per_subject=3):
    rng = np.random.default_rng(seed)
    g = np.arange(n_subjects)
    p = np.repeat(g, probes_per_subject)
    D = rng.random((n_subjects, p.size)) + 0.8 * (g[:, None] != p[None, :])
    return D, g, p


def test_bootstrap_is_reproducible_and_contains_the_estimate():
    D, g, p = _noisy(0)
    a = bootstrap_intervals(D, g, p, n_resamples=300, seed=5, far=(0.01, 0.1))
    assert a == bootstrap_intervals(D, g, p, n_resamples=300, seed=5, far=(0.01, 0.1))
    assert a != bootstrap_intervals(D, g, p, n_resamples=300, seed=6, far=(0.01, 0.1))
    assert sorted(a) == ["auc", "eer", "rank1", "vr_far_0.01", "vr_far_0.1"]
    point = {"rank1": rank1_rate(D, g, p), "vr_far_0.01": verification_rate(D, g, p, far=0.01),
             "vr_far_0.1": verification_rate(D, g, p, far=0.1), "eer": equal_error_rate(D, g, p),
             "auc": roc_auc(D, g, p)}
    for key, value in point.items():
        lo, hi = a[key]
        assert lo <= value <= hi and lo < hi, key
    # the same resamples at a lower level give a nested interval
    b = bootstrap_intervals(D, g, p, n_resamples=300, seed=5, level=0.5, far=(0.01, 0.1))
    for key in a:
        assert a[key][0] <= b[key][0] <= b[key][1] <= a[key][1]


def test_bootstrap_is_the_weighted_measures_of_subject_resamples():
    D, g, p = _noisy(1, n_subjects=8, probes_per_subject=2)
    n_resamples, seed = 40, 11
    # probe subjects in order of first appearance are 0..7; resample b draws row b
    draws = np.random.default_rng(seed).integers(0, 8, size=(n_resamples, 8))
    rank1, eer = [], []
    for row in draws:
        w = np.bincount(row, minlength=8)[p]
        rank1.append(rank1_rate(D, g, p, weights=w))
        eer.append(equal_error_rate(D, g, p, weights=w))
    ci = bootstrap_intervals(D, g, p, n_resamples=n_resamples, seed=seed, far=0.1)
    np.testing.assert_allclose(ci["rank1"], np.quantile(rank1, [0.025, 0.975]))
    np.testing.assert_allclose(ci["eer"], np.quantile(eer, [0.025, 0.975]))


def test_bootstrap_resamples_subjects_not_scans():
    # each subject's probes are either all hits or all misses: scans of a subject are fully dependent.
    # Resampling subjects sees 10 independent units; resampling the 100 scans would give a ~3x narrower interval.
    g = np.arange(10)
    p = np.repeat(g, 10)
    hit = np.repeat(np.arange(10) < 5, 10)
    D = np.where(g[:, None] == p[None, :], np.where(hit, 0.0, 2.0), 1.0)
    lo, hi = bootstrap_intervals(D, g, p, n_resamples=500, seed=0, far=0.1)["rank1"]
    assert hi - lo > 0.45  # binomial(10, 1/2) / 10: the 95% interval is about [0.2, 0.8]


def test_bootstrap_interval_coverage():
    # every probe is identified with probability 0.8, independently: 95% intervals should cover 0.8
    rng = np.random.default_rng(2024)
    n_subjects, probes_per_subject, true_rate = 40, 2, 0.8
    g = np.arange(n_subjects)
    p = np.repeat(g, probes_per_subject)
    genuine = g[:, None] == p[None, :]
    covered = []
    for rep in range(300):
        hit = rng.random(p.size) < true_rate
        D = 1 + rng.random((n_subjects, p.size))  # impostors in [1, 2)
        D[genuine] = np.where(hit, 0.5, 3.0)  # a hit is nearer than every impostor, a miss farther
        assert rank1_rate(D, g, p) == hit.mean()
        lo, hi = bootstrap_intervals(D, g, p, n_resamples=200, seed=rep, far=0.1)["rank1"]
        covered.append(lo <= true_rate <= hi)
    assert 0.85 <= np.mean(covered) <= 0.99  # 0.93 here; percentile intervals under-cover slightly at n = 80


def test_bootstrap_leaves_out_resamples_without_genuine_pairs():
    # subject z is not in the gallery: a resample of z alone has no genuine comparison
    D = np.array([[0.0, 1.0], [1.0, 1.0]])
    ci = bootstrap_intervals(D, ["a", "b"], ["a", "z"], n_resamples=200, seed=0, far=0.5)
    assert ci["eer"] == (0.0, 0.0) and ci["vr_far_0.5"] == (1.0, 1.0)
    assert ci["rank1"][0] < ci["rank1"][1]


def test_bootstrap_leaves_out_resamples_with_too_few_impostor_comparisons():
    # subjects with 1, 2, 3 and 6 probes, 3 impostor comparisons each: 36 in all, a resample may draw fewer than the
    # 30 of FAR 1/30 (the VR is undefined there) or more
    rng = np.random.default_rng(4)
    g = np.arange(4)
    p = np.repeat(g, [1, 2, 3, 6])
    D = rng.random((4, p.size)) + 0.3 * (g[:, None] != p[None, :])
    n_resamples, seed, far = 200, 3, 1 / 30
    kept = []
    for row in np.random.default_rng(seed).integers(0, 4, size=(n_resamples, 4)):
        w = np.bincount(row, minlength=4)[p]
        if 3 * w.sum() >= 30:
            kept.append(verification_rate(D, g, p, far=far, weights=w))
        else:
            with pytest.raises(TprlError, match="not measurable"):
                verification_rate(D, g, p, far=far, weights=w)
    assert 0 < len(kept) < n_resamples
    ci = bootstrap_intervals(D, g, p, n_resamples=n_resamples, seed=seed, far=far)
    np.testing.assert_allclose(ci[f"vr_far_{far!r}"], np.quantile(kept, [0.025, 0.975]))


# ---------------------------------------------------------------- recognition_measures and to_dict


def _labelled(seed=0):
    D, g, p = _noisy(seed, n_subjects=12, probes_per_subject=6)
    expressions = np.tile(["NE", "HA", "SU"], p.size // 3)
    intensities = np.tile([0, 2, 2, 4, 4, 4], p.size // 6)
    return D, g, p, expressions, intensities


def test_breakdown_equals_the_measures_of_the_subset():
    D, g, p, expressions, intensities = _labelled()
    m = recognition_measures(D, g, p, probe_expressions=expressions, probe_intensities=list(intensities),
                             max_rank=5, n_resamples=100, seed=3)
    assert list(m.per_expression) == ["HA", "NE", "SU"]
    assert list(m.per_intensity) == ["0", "2", "4"]
    d = m.to_dict()
    for labels, name in ((expressions, "per_expression"), (intensities, "per_intensity")):
        for key, sub in getattr(m, name).items():
            mask = np.array([str(x) == key for x in labels])
            alone = recognition_measures(D[:, mask], g, p[mask], max_rank=5, n_resamples=100, seed=3).to_dict()
            assert sub.n_probes == mask.sum()
            assert d[name][key] == {k: v for k, v in alone.items() if not k.startswith("per_")}


def test_to_dict_is_json_with_the_documented_keys():
    D, g, p, expressions, intensities = _labelled(1)
    m = recognition_measures(D, g, p, probe_expressions=expressions, probe_intensities=intensities,
                             n_resamples=50)
    assert isinstance(m, RecognitionMeasures)
    d = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    keys = {"rank1", "rank1_ci", "vr_far_0.0001", "vr_far_0.0001_ci", "vr_far_0.001", "vr_far_0.001_ci", "vr_ci",
            "vr_far_0.01", "vr_far_0.01_ci", "eer", "eer_ci", "auc", "cmc", "n_probes", "n_gallery",
            "open_set_misses", "n_genuine_comparisons", "n_impostor_comparisons"}
    assert keys | {"per_expression", "per_intensity"} <= set(d)
    # 72 probes x 11 impostor subjects = 792 impostor comparisons: the VR at 1% FAR, not at 0.1% or 0.01%
    assert (d["n_genuine_comparisons"], d["n_impostor_comparisons"]) == (72, 792)
    assert d["vr_far_0.0001"] is d["vr_far_0.001"] is d["vr_ci"] is d["vr_far_0.001_ci"] is None
    assert np.isnan(m.verification_rate(0.001))
    assert d["vr_far_0.01"] == m.vr[2] == m.verification_rate(0.01) and d["vr_far_0.01_ci"] == list(m.vr_ci[2])
    assert len(d["cmc"]) == 20 and d["n_probes"] == 72 and d["n_gallery"] == 12
    assert all(type(x) is float for x in [d["rank1"], d["eer"], d["auc"], *d["rank1_ci"], *d["cmc"]])
    for sub in [*d["per_expression"].values(), *d["per_intensity"].values()]:
        assert keys <= set(sub) and not any(k.startswith("per_") for k in sub)
    far, vr = m.roc
    assert far[0] == vr[0] == 0.0 and far[-1] == vr[-1] == 1.0 and np.all(np.diff(far) >= 0)


# ---------------------------------------------------------------- bad input


def test_non_finite_distances_are_named():
    D = np.zeros((3, 5))
    D[1, 2] = np.nan
    D[2, 4] = np.inf
    with pytest.raises(ValueError, match=r"2 non-finite values.*\[1, 2\]"):
        rank1_rate(D, ["a", "b", "c"], list("abcab"))


def test_label_lengths_must_match():
    with pytest.raises(ValueError, match=r"probe_subjects has 4 labels but D of shape \(3, 5\) has 5"):
        cmc_curve(HAND_D, HAND_G, HAND_P[:4])
    with pytest.raises(ValueError, match=r"gallery_subjects has 2 labels but D of shape \(3, 5\) has 3"):
        roc_curve(HAND_D, HAND_G[:2], HAND_P)
    with pytest.raises(ValueError, match="probe_expressions has 2 labels"):
        recognition_measures(HAND_D, HAND_G, HAND_P, probe_expressions=["NE", "HA"], n_resamples=10)


@pytest.mark.parametrize("D, match", [(np.zeros((0, 5)), "gallery is empty"), (np.zeros((3, 0)), "no probes"),
                                      (np.zeros(3), "2-D")])
def test_empty_or_flat_matrix(D, match):
    with pytest.raises(ValueError, match=match):
        cmc_curve(D, ["a"] * D.shape[0], ["a"] * (D.shape[1] if D.ndim == 2 else 3))


def test_labels_must_be_str_or_int():
    with pytest.raises(TypeError, match="sequence of str or int labels"):
        rank1_rate(HAND_D[:, :1], HAND_G, "a")
    with pytest.raises(TypeError, match="float 1.5 at position 2"):
        rank1_rate(HAND_D, [1, 2, 1.5], HAND_P)


def test_verification_needs_genuine_and_impostor_pairs():
    with pytest.raises(TprlError, match="impostor"):
        equal_error_rate([[0.0, 1.0]], ["a"], ["a", "a"])  # a single gallery subject
    with pytest.raises(TprlError, match="genuine"):
        verification_rate(HAND_D, HAND_G, ["x", "y", "z", "x", "y"])  # no probe subject in the gallery
    with pytest.raises(TprlError, match="genuine"):
        bootstrap_intervals(HAND_D, HAND_G, list("xyzxy"), n_resamples=10)
    with pytest.raises(TprlError, match="expression 'SU'.*genuine"):
        recognition_measures(HAND_D, HAND_G, ["a", "b", "z", "a", "b"], probe_expressions=["NE", "NE", "SU", "NE", "NE"],
                             n_resamples=10)  # the only SU probe is of a subject not in the gallery


@pytest.mark.parametrize("options, match", [
    ({"n_resamples": 0}, "n_resamples must be >= 1"),
    ({"level": 1.0}, "level must be strictly between 0 and 1"),
    ({"level": 0}, "level"),
    ({"far": 0.0}, "far must be strictly between 0 and 1"),
    ({"far": (0.001, 1.5)}, "far"),
])
def test_bad_bootstrap_options(options, match):
    with pytest.raises(ValueError, match=match):
        bootstrap_intervals(HAND_D, HAND_G, HAND_P, **options)


def test_bad_measure_options():
    with pytest.raises(ValueError, match="max_rank must be >= 1"):
        cmc_curve(HAND_D, HAND_G, HAND_P, max_rank=0)
    with pytest.raises(TypeError, match="max_rank must be an int"):
        cmc_curve(HAND_D, HAND_G, HAND_P, max_rank=2.5)
    with pytest.raises(ValueError, match="far must be strictly between 0 and 1"):
        verification_rate(HAND_D, HAND_G, HAND_P, far=1.0)
    with pytest.raises(ValueError, match="weights must have one entry per probe"):
        rank1_rate(HAND_D, HAND_G, HAND_P, weights=[1, 2])
    with pytest.raises(ValueError, match="non-negative"):
        rank1_rate(HAND_D, HAND_G, HAND_P, weights=[1, -1, 1, 1, 1])
    with pytest.raises(ValueError, match="fars must hold at least one"):
        recognition_measures(HAND_D, HAND_G, HAND_P, fars=(), n_resamples=10)


def test_inputs_are_not_modified():
    D = HAND_D.copy()
    g, p = list(HAND_G), np.array(HAND_P)
    recognition_measures(D, g, p, probe_expressions=list("xxyyx"), n_resamples=20)
    assert np.array_equal(D, HAND_D) and g == HAND_G and p.tolist() == HAND_P


# ------------------------------------------------------------------ pooling populations

def _population(rng, n_subjects=12, per_subject=3, shift=1.0):
    gallery = [f"s{i}" for i in range(n_subjects)]
    probes = [f"s{i}" for i in range(n_subjects) for _ in range(per_subject)]
    D = rng.random((n_subjects, len(probes))) + shift
    D[np.array([int(p[1:]) for p in probes]), np.arange(len(probes))] -= shift * rng.random(len(probes))
    return dict(D=D, gallery_subjects=gallery, probe_subjects=probes)


def test_pooled_with_one_part_is_the_plain_measures():
    from tprl.evaluation import pooled_recognition_measures

    part = _population(np.random.default_rng(1))
    a = pooled_recognition_measures([part], n_resamples=100, seed=3).to_dict()
    b = recognition_measures(part["D"], part["gallery_subjects"], part["probe_subjects"], n_resamples=100,
                             seed=3).to_dict()
    assert a == b


def test_pooled_identification_and_verification_stay_within_each_population():
    from tprl.evaluation import pooled_recognition_measures

    rng = np.random.default_rng(2)
    a, b = _population(rng), _population(rng, n_subjects=8, shift=0.3)  # same labels s0.. in both
    pooled = pooled_recognition_measures([a, b], n_resamples=100)
    ra = rank1_rate(a["D"], a["gallery_subjects"], a["probe_subjects"])
    rb = rank1_rate(b["D"], b["gallery_subjects"], b["probe_subjects"])
    na, nb = len(a["probe_subjects"]), len(b["probe_subjects"])
    assert pooled.rank1 == pytest.approx((na * ra + nb * rb) / (na + nb))
    assert pooled.n_gallery_subjects == 20 and pooled.open_set_misses == 0

    def scores(part):
        g = np.array(part["gallery_subjects"])[:, None] == np.array(part["probe_subjects"])[None, :]
        return part["D"][g], part["D"][~g]

    genuine = np.concatenate([scores(a)[0], scores(b)[0]])
    impostor = np.concatenate([scores(a)[1], scores(b)[1]])
    auc = np.mean(genuine[:, None] < impostor[None, :]) + 0.5 * np.mean(genuine[:, None] == impostor[None, :])
    assert pooled.auc == pytest.approx(auc)
    t = np.sort(impostor)[int(0.01 * impostor.size)] if int(0.01 * impostor.size) < impostor.size else np.inf
    assert pooled.verification_rate(0.01) == pytest.approx(np.mean(genuine < t))


def test_pooled_bad_parts():
    from tprl.evaluation import pooled_recognition_measures

    part = _population(np.random.default_rng(0))
    with pytest.raises(ValueError, match="at least one part"):
        pooled_recognition_measures([])
    with pytest.raises(ValueError, match="unknown key 'gallery'"):
        pooled_recognition_measures([{**part, "gallery": []}])
    with pytest.raises(ValueError, match="in every part or in none"):
        pooled_recognition_measures([part, {**part, "probe_expressions": ["HA"] * len(part["probe_subjects"])}])


# ------------------------------------------------------------------ paired differences

def test_paired_difference_of_a_metric_with_itself_is_exactly_zero():
    from tprl.evaluation import paired_differences

    part = _population(np.random.default_rng(5))
    d = paired_differences([part], [part], n_resamples=100)
    assert list(d) == ["rank1", "vr_far_0.0001", "vr_far_0.001", "vr_far_0.01", "eer"]
    # 36 probes x 11 = 396 impostor comparisons: the VRs at 0.01% and 0.1% FAR are not measurable
    assert d["vr_far_0.0001"] == d["vr_far_0.001"] == {"difference": None, "ci": None}
    assert all(d[k]["difference"] == 0.0 and d[k]["ci"] == [0.0, 0.0] for k in ("rank1", "vr_far_0.01", "eer"))


def test_paired_difference_matches_the_separate_measures_and_is_narrower():
    from tprl.evaluation import paired_differences

    rng = np.random.default_rng(6)
    a = _population(rng, n_subjects=30, shift=1.0)
    b = {**a, "D": a["D"] + rng.normal(scale=0.05, size=a["D"].shape)}   # nearly the same metric
    d = paired_differences([a], [b], n_resamples=400, seed=1)
    ma = recognition_measures(a["D"], a["gallery_subjects"], a["probe_subjects"], n_resamples=400, seed=1)
    mb = recognition_measures(b["D"], b["gallery_subjects"], b["probe_subjects"], n_resamples=400, seed=1)
    assert d["rank1"]["difference"] == pytest.approx(ma.rank1 - mb.rank1)
    assert d["eer"]["difference"] == pytest.approx(ma.eer - mb.eer)
    lo, hi = d["rank1"]["ci"]
    assert lo <= d["rank1"]["difference"] <= hi
    assert hi - lo < (ma.rank1_ci[1] - ma.rank1_ci[0])      # pairing removes the shared probe variation


def test_paired_difference_needs_the_same_probes():
    from tprl.evaluation import paired_differences

    a = _population(np.random.default_rng(7))
    b = {**a, "probe_subjects": list(reversed(a["probe_subjects"]))}
    with pytest.raises(ValueError, match="different probe_subjects"):
        paired_differences([a], [b])
    with pytest.raises(ValueError, match="pair the same populations"):
        paired_differences([a], [a, a])
