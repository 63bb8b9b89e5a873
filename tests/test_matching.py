"""Curve matchers: curves kept by the descriptor, quality, combination, weights, fusion, study and CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tprl import matching
from tprl.cli import main
from tprl.descriptor import Descriptor, DescriptorConfig, describe, describe_stages, load_descriptor
from tprl.distances import METRICS, descriptor_distance
from tprl.elastic import elastic_distances
from tprl.errors import TprlError
from tprl.matching import (CurveWeights, MatchConfig, combine_curve_distances, curve_quality, fit_weights,
                           fuse_matrices, learned_fusion_features, load_weights, match_matrix, training_pairs,
                           upper_face_weights, weighted_indexed)
from tprl.mesh import FaceMesh
from tprl.pairwise import indexed_matrix
from tprl.preprocess import preprocess
from tprl.study import StudyConfig, load_source, run_study


#: The remeshing these tests were written on (10 iterations; the study and PreprocessConfig do 5): see
#: test_a_tied_first_step_does_not_turn_a_level_curve_backwards for what the study's meshes show.
REMESH_ITERATIONS = 10


@pytest.fixture(scope="module")
def faces():
    """Two subjects x (neutral, happiness, surprise) of the built-in faces, pre-processed at 3,000 vertices."""
    data = load_source(StudyConfig(subjects=2, expressions=("NE", "HA", "SU")))
    meshes = [preprocess(data[i].mesh, target_vertices=3000, remesh_iterations=REMESH_ITERATIONS).mesh
              for i in range(len(data))]
    return meshes, [i.subject for i in data.infos]


@pytest.fixture(scope="module")
def described(faces):
    return [describe(m, levels=10, lines=16, curve_samples=40) for m in faces[0]]


# --------------------------------------------------------------------------- curves kept by the descriptor

def test_radial_curves_run_from_the_centre_to_the_last_level(described):
    for d in described:
        complete = d.radial_mask.all(axis=1)
        assert complete.sum() >= 12
        np.testing.assert_allclose(d.radial_curves[:, 0], np.broadcast_to(d.center, (16, 3)), atol=1e-9)
        # the last sample is where the curve first reaches lambda_K: the 3PRL point of level K
        ends = d.radial_curves[complete, -1]
        np.testing.assert_allclose(ends, d.points[-1, complete], atol=1e-6)
        # evenly spaced by arc length: chords are at most the arc step, and nearly equal to it
        steps = np.linalg.norm(np.diff(d.radial_curves[complete], axis=1), axis=2)
        assert steps.std(axis=1).max() < 0.25 * steps.mean()


def test_level_curves_are_closed_samples_of_the_exact_levels(faces):
    stages = describe_stages(faces[0][0], levels=10, lines=16)
    from tprl.descriptor import descriptor_from_stages

    d = descriptor_from_stages(dataclasses_replace(stages, curve_samples=40))
    assert d.level_closed.sum() >= 5
    for k in np.flatnonzero(d.level_closed):
        piece = max(stages.level_curves()[k], key=lambda c: np.linalg.norm(np.diff(c, axis=0), axis=1).sum())
        a, b = piece[:-1], piece[1:]
        # every sample lies on the exact level polyline
        for p in d.level_curves[k]:
            t = np.clip(np.einsum("ij,ij->i", p - a, b - a) / np.maximum(np.einsum("ij,ij->i", b - a, b - a),
                                                                          1e-300), 0, 1)
            assert np.min(np.linalg.norm(a + t[:, None] * (b - a) - p, axis=1)) < 1e-9
        # the first sample is the nearest to angle 0, and the curve turns towards increasing angle
        X = d.level_curves[k] - d.center
        theta = np.mod(np.arctan2(X @ d.frame[1], X @ d.frame[0]), 2 * np.pi)
        assert theta[0] <= np.sort(theta)[1] and 0 < np.mod(theta[3] - theta[0], 2 * np.pi) < np.pi
    assert np.isnan(d.level_curves[~d.level_closed]).all()


def test_a_tied_first_step_does_not_turn_a_level_curve_backwards():
    # the first step of a closed level can be a tie (no angle change); the direction comes from the
    # curve's signed area, so every closed level winds once towards increasing angle
    data = load_source(StudyConfig(subjects=1, expressions=("NE",)))
    mesh = preprocess(data[0].mesh, target_vertices=3000, remesh_iterations=5).mesh  # the study's remeshing
    d = describe(mesh, levels=10, lines=16, curve_samples=40)
    for k in np.flatnonzero(d.level_closed):
        X = d.level_curves[k] - d.center
        theta = np.mod(np.arctan2(X @ d.frame[1], X @ d.frame[0]), 2 * np.pi)
        steps = np.mod(np.diff(np.r_[theta, theta[0]]) + np.pi, 2 * np.pi) - np.pi
        assert steps.sum() > 0, f"level {k + 1} winds {steps.sum() / (2 * np.pi):+.2f} times"


def dataclasses_replace(stages, **config):
    import dataclasses

    return dataclasses.replace(stages, config=dataclasses.replace(stages.config, **config))


def test_curves_survive_save_and_load_and_the_baselines_keep_none(described, faces, tmp_path):
    d = described[0]
    d.save(tmp_path / "d.npz")
    e = load_descriptor(tmp_path / "d.npz")
    for name in ("radial_curves", "radial_mask", "level_curves", "level_closed"):
        np.testing.assert_array_equal(getattr(e, name), getattr(d, name))
    assert describe(faces[0][0], levels=10, lines=16, representation="radial").radial_curves is None
    arrays = dict(np.load(tmp_path / "d.npz"))
    arrays["level_closed"] = arrays["level_closed"][:3]
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(TprlError, match="bad.npz.*level_closed has shape"):
        load_descriptor(tmp_path / "bad.npz")


def test_the_cache_keeps_curves(described, tmp_path):
    from tprl.cache import open_cache

    cache = open_cache(tmp_path, enabled=True)
    key = "ab" * 32
    cache.put_descriptor(key, described[1])
    back = cache.get_descriptor(key)
    np.testing.assert_array_equal(back.level_curves, described[1].level_curves)


# --------------------------------------------------------------------------- curve quality

def test_quality_leaves_out_the_curves_a_hole_cuts(faces):
    mesh = faces[0][0]
    d0 = describe(mesh, levels=10, lines=16)
    # a hole on the radial curve pointing down (angle pi), halfway out
    j = 8
    target = d0.radial_curves[j, 25]
    centroids = mesh.V[mesh.F].mean(axis=1)
    keep = np.linalg.norm(centroids - target, axis=1) > 6.0
    holed = FaceMesh(mesh.V, mesh.F[keep], mesh.landmarks, name="holed").remove_unreferenced()
    # about the same levels as without the hole (alpha="boundary" would stop them at the hole's rim)
    d = describe(holed, levels=10, lines=16, alpha=0.9 * (d0.level_values[-1] - d0.meta["potential_min"]))
    radial, levels = curve_quality(d)
    assert not radial[j] and not d.radial_mask[j].all()
    assert radial.sum() == 15                              # every other curve is untouched
    # the levels that cross the hole are no longer closed curves; the inner and outer ones still are
    crossing = ~d.level_closed
    assert 1 <= crossing.sum() <= 4 and d.level_closed[0] and d.level_closed[-1]
    assert not levels[crossing].any()


def test_quality_threshold_drops_a_curve_much_shorter_than_its_neighbours(described):
    d = described[0]
    curves = d.radial_curves.copy()
    curves[5] = d.center + 0.3 * (curves[5] - d.center)  # 30% as long, still complete
    short = Descriptor(d.points, d.mask, d.level_values, d.angles, d.center, d.frame, d.reference_points, d.config,
                       meta=d.meta, radial_curves=curves, radial_mask=d.radial_mask, level_curves=d.level_curves,
                       level_closed=d.level_closed)
    assert not curve_quality(short, 0.5)[0][5]
    assert curve_quality(short, 0.2)[0][5] and curve_quality(short, 0.0)[0][5]
    assert curve_quality(short, 0.5)[0].sum() == curve_quality(d, 0.5)[0].sum() - 1
    with pytest.raises(TprlError, match="no curves kept"):
        curve_quality(Descriptor(d.points, d.mask, d.level_values, d.angles, d.center, d.frame,
                                 d.reference_points, d.config))


# --------------------------------------------------------------------------- combination

def test_combine_rules_on_known_values():
    D = np.array([[1.0, 2.0, 3.0, 10.0], [4.0, np.nan, 2.0, np.nan], [np.nan] * 4])
    np.testing.assert_allclose(combine_curve_distances(D, combine="mean")[:2], [4.0, 3.0])
    # trimmed 0.25: drops floor(0.25 n) largest: 1 of 4, 0 of 2
    np.testing.assert_allclose(combine_curve_distances(D, combine="trimmed", trim=0.25)[:2], [2.0, 3.0])
    np.testing.assert_allclose(combine_curve_distances(D, combine="median")[:2], [2.0, 2.0])
    w = np.array([3.0, 1.0, 0.0, 1.0])
    np.testing.assert_allclose(combine_curve_distances(D, w, combine="mean")[:2], [(3 + 2 + 10) / 5, 4.0])
    assert combine_curve_distances(D)[2] == matching.NO_COMMON_CURVE


def test_weighted_indexed_equals_indexed_and_a_subset(described):
    D = weighted_indexed(described, described)
    np.testing.assert_allclose(D, indexed_matrix(described), atol=1e-9)
    K, M = described[0].mask.shape
    cells = np.zeros((K, M))
    cells[:, :5] = 1.0
    Dw = weighted_indexed(described[:2], described[2:4], cells)
    sub = [Descriptor(d.points[:, :5], d.mask[:, :5], d.level_values, d.angles[:5], d.center, d.frame,
                      d.reference_points, d.config) for d in described[:4]]
    np.testing.assert_allclose(Dw, weighted_indexed(sub[:2], sub[2:4]), atol=1e-9)


def test_match_matrix_square_is_symmetric_and_matches_the_cross_blocks(described, monkeypatch):
    config = MatchConfig()
    done = []
    S = match_matrix("elastic_levels", described, config=config, progress=done.append)
    assert sum(done) == 15
    monkeypatch.setattr(matching, "_MIN_PARALLEL_PAIRS", 3)  # spread 15 pairs over worker processes
    done.clear()
    np.testing.assert_array_equal(match_matrix("elastic_levels", described, config=config, progress=done.append,
                                               jobs=2), S)
    assert sum(done) == 15 and len(done) == 5
    for metric in ("elastic_radial", "elastic_levels", "indexed_weighted"):
        S = match_matrix(metric, described, config=config)
        assert np.all(np.diag(S) == 0) and np.array_equal(S, S.T)
        C = match_matrix(metric, described[:2], described[2:], config=config)
        np.testing.assert_allclose(C, S[:2, 2:], atol=1e-12)
    # the radial metric is the trimmed mean of per-curve elastic distances of the usable curves,
    # each face's curves in its own radial frame
    a, b = described[0], described[3]
    ok = curve_quality(a)[0] & curve_quality(b)[0]
    d = np.sort(elastic_distances(matching.in_face_frame(a, a.radial_curves)[ok],
                                  matching.in_face_frame(b, b.radial_curves)[ok]))
    expected = d[:len(d) - int(np.floor(0.2 * len(d)))].mean()
    assert np.isclose(match_matrix("elastic_radial", [a], [b])[0, 0], expected, rtol=1e-12)
    assert np.isclose(descriptor_distance(a, b, "elastic_radial"), expected, rtol=1e-12)
    assert METRICS["elastic_levels"](a, b) == pytest.approx(match_matrix("elastic_levels", [a], [b])[0, 0])


def test_fusion_normalizes_by_impostor_statistics(described):
    A, B = np.array([[1.0, 3.0]]), np.array([[10.0, 30.0]])
    w = CurveWeights(np.ones(2), np.ones(2), np.ones((2, 2)),
                     impostor={"elastic_radial": (2.0, 1.0), "indexed_weighted": (20.0, 10.0)})
    config = MatchConfig(fusion=("elastic_radial", "indexed_weighted"), fusion_weights=(1.0, 3.0))
    fused = fuse_matrices({"elastic_radial": A, "indexed_weighted": B}, config, w)
    np.testing.assert_allclose(fused, [[(1 * -1 + 3 * -1) / 4, (1 * 1 + 3 * 1) / 4]])
    with pytest.raises(TprlError, match="impostor statistics"):
        matching.pair_distance("fusion", described[0], described[1], weights="uniform")
    # one pair without weights takes the built-in ones, fitted for K = 20, M = 36 (tests/test_builtin_weights.py)
    with pytest.raises(TprlError, match="builtin.npz: weights for 20 levels x 36 radial curves"):
        descriptor_distance(described[0], described[1], "fusion")
    F = match_matrix("fusion", described)
    assert np.all(np.diag(F) == 0) and np.array_equal(F, F.T)


# --------------------------------------------------------------------------- weights

def _fake_population(rng, n_subjects=6, n_scans=4, M=8, K=4, T=20):
    """Descriptors whose curves 0-3 (and cells of radial curves 0-3) are rigid per subject, 4-7 deform at random."""
    t = np.linspace(0.0, 1.0, T)[:, None]
    angles = 2 * np.pi * np.arange(M) / M
    descriptors, subjects = [], []

    def radial(c):
        return np.hstack([t * 60, c[0] * np.sin(np.pi * t), c[1] * np.sin(2 * np.pi * t)])

    for s in range(n_subjects):
        base = rng.normal(size=(M, 2)) * 5
        for _ in range(n_scans):
            coef = base + rng.normal(size=(M, 2)) * 0.05
            coef[4:] = rng.normal(size=(M - 4, 2)) * 15       # an "expression": any shape, whoever the subject
            curves = np.stack([radial(c) @ _rot(a).T for c, a in zip(coef, angles)])
            th = 2 * np.pi * np.arange(T) / T
            levels = np.stack([np.stack([(10 + 5 * k) * np.cos(th), (10 + 5 * k) * np.sin(th),
                                         coef[0, 0] * np.cos(2 * th) * (k < 2) +
                                         rng.normal() * 3 * np.sin(3 * th) * (k >= 2)], axis=1)
                               for k in range(K)])
            points = curves[:, np.linspace(4, T - 1, K).astype(int)].transpose(1, 0, 2)
            descriptors.append(Descriptor(points, np.ones((K, M), bool), np.arange(1.0, K + 1), angles,
                                          np.zeros(3), np.eye(3), np.eye(3), DescriptorConfig(levels=K, lines=M),
                                          radial_curves=curves, radial_mask=np.ones((M, T), bool),
                                          level_curves=levels, level_closed=np.ones(K, bool)))
            subjects.append(s)
    return descriptors, subjects


def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_fitted_weights_favour_the_rigid_region(rng):
    descriptors, subjects = _fake_population(rng)
    w = fit_weights(descriptors, subjects, MatchConfig(quality=0.0), impostors=10, seed=1)
    assert w.radial[:4].min() > 3 * w.radial[4:].max()
    assert w.levels[:2].min() > 3 * w.levels[2:].max()
    assert w.cells[:, :4].mean() > 3 * w.cells[:, 4:].mean()
    assert np.isclose(w.radial.mean(), 1.0) and np.isclose(w.cells.mean(), 1.0)
    assert set(w.impostor) == set(matching.FUSABLE) and w.meta["n_genuine"] == 6 * 6
    # the rigid curves alone identify the subjects: rank-1 with fitted weights beats uniform weights
    gallery = [i for i in range(len(subjects)) if i % 4 == 0]
    probes = [i for i in range(len(subjects)) if i % 4]
    hits = {}
    for name, weights in (("uniform", None), ("fitted", w)):
        D = match_matrix("elastic_radial", [descriptors[i] for i in gallery], [descriptors[j] for j in probes],
                         MatchConfig(quality=0.0), weights)
        hits[name] = np.mean(np.array(subjects)[gallery][D.argmin(axis=0)] == np.array(subjects)[probes])
    assert hits["fitted"] == 1.0 and hits["fitted"] > hits["uniform"]


def test_weights_files_round_trip_and_bad_files(rng, tmp_path):
    descriptors, subjects = _fake_population(rng, n_subjects=3, n_scans=2)
    w = fit_weights(descriptors, subjects, MatchConfig(quality=0.0), impostors=2)
    w.save(tmp_path / "w.npz")
    back = load_weights(tmp_path / "w.npz")
    np.testing.assert_array_equal(back.cells, w.cells)
    assert back.impostor == w.impostor and back.meta["path"] == str(tmp_path / "w.npz")
    with pytest.raises(TprlError, match="weights for 4 levels x 8 radial curves, but the descriptors have 10 x 16"):
        matching.resolve_weights(tmp_path / "w.npz", 10, 16)
    with pytest.raises(TprlError, match="no such weights file"):
        load_weights(tmp_path / "missing.npz")
    np.savez(tmp_path / "neg.npz", radial=-np.ones(8), levels=np.ones(4), cells=np.ones((4, 8)),
             metadata=np.array(json.dumps({"format": 1})))
    with pytest.raises(TprlError, match="radial weights must be finite, non-negative"):
        load_weights(tmp_path / "neg.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(TprlError, match="junk.npz: cannot read a weights file"):
        load_weights(tmp_path / "junk.npz")


# --------------------------------------------------------------------------- learned fusion

def _balanced_log_loss(D, genuine):
    """The class-balanced mean log-loss of distances ``D`` read as minus log-odds of genuine."""
    from scipy.special import log_expit

    return -0.5 * (log_expit(-D[genuine]).mean() + log_expit(D[~genuine]).mean())


def test_fitted_weights_hold_a_learned_fusion_that_separates_the_training_pairs(rng, caplog):
    descriptors, subjects = _fake_population(rng)
    config = MatchConfig(quality=0.0)
    w = fit_weights(descriptors, subjects, config, impostors=10, seed=1)
    model = w.fusion
    assert model.features == learned_fusion_features(4, 8) == (
        *(f"radial_curve_{j}" for j in range(8)), *(f"level_curve_{k}" for k in range(4)),
        "elastic_radial", "elastic_levels", "indexed_weighted")
    assert (model.n_positive, model.n_negative) == (w.meta["n_genuine"], w.meta["n_impostor"])
    assert model.C == matching.LEARNED_FUSION_C == 1.0
    # its distance on the pairs it was fitted on: smaller for every genuine pair than for any impostor
    I, J, genuine = training_pairs(subjects, impostors=10, seed=1)
    S = match_matrix("fusion_learned", descriptors, config=config, weights=w)
    assert np.all(np.diag(S) == 0) and np.array_equal(S, S.T)
    assert S[I, J][genuine].max() < S[I, J][~genuine].min()
    # match_matrix makes the features it was fitted on: their log-loss is the training one
    assert _balanced_log_loss(S[I, J], genuine) == pytest.approx(model.log_loss, rel=1e-9)
    # the rigid curves carry identity: their coefficients outweigh those of the curves that deform
    assert np.abs(model.coef[:4]).sum() > 2 * np.abs(model.coef[4:8]).sum()
    # other match options make other features than it learned: said, not refused
    with caplog.at_level("WARNING", logger="tprl.matching"):
        match_matrix("fusion_learned", descriptors[:2], config=MatchConfig(quality=0.0, combine="mean"), weights=w)
    assert "fitted with other match options (combine 'trimmed' there, 'mean' here)" in caplog.text


def test_learned_fusion_needs_no_nan_and_takes_given_tensors_and_components(rng):
    descriptors, subjects = _fake_population(rng, n_subjects=3, n_scans=3)
    # radial curve 2 of the first scan cut short (not complete): NaN in its pairs, imputed
    d = descriptors[0]
    mask = d.radial_mask.copy()
    mask[2, -3:] = False
    descriptors[0] = Descriptor(d.points, d.mask, d.level_values, d.angles, d.center, d.frame, d.reference_points,
                                d.config, radial_curves=np.where(mask[..., None], d.radial_curves, np.nan),
                                radial_mask=mask, level_curves=d.level_curves, level_closed=d.level_closed)
    config = MatchConfig(quality=0.0)
    w = fit_weights(descriptors, subjects, config, impostors=4)
    I, J, _ = training_pairs(subjects, impostors=4)
    assert np.isfinite(w.fusion.median).all() and np.isfinite(w.fusion.coef).all()
    assert w.fusion.median[2] == np.median(
        matching.curve_distances(descriptors, descriptors, "elastic_radial", config, pairs=(I[I > 0], J[I > 0]))[:, 2])
    S = match_matrix("fusion_learned", descriptors, config=config, weights=w)
    assert np.isfinite(S).all()
    # the pairs of scan 0 use the median of radial curve 2 for it
    pairs = np.triu_indices(len(descriptors), 1)
    D = matching.curve_distances(descriptors, descriptors, "elastic_radial", config, pairs=pairs)
    assert np.isnan(D[pairs[0] == 0, 2]).all() and not np.isnan(D[pairs[0] > 0]).any()
    # the per-curve distances from ``tensors`` and indexed_weighted from ``components``: the same matrix
    asked = []

    def tensors(metric, compute):
        asked.append(metric)
        return matching.curve_distances(descriptors, descriptors, metric, config, pairs=pairs)

    given = {"indexed_weighted": match_matrix("indexed_weighted", descriptors, config=config, weights=w)}
    T = match_matrix("fusion_learned", descriptors, config=config, weights=w, tensors=tensors, components=given)
    assert asked == ["elastic_radial", "elastic_levels"]
    np.testing.assert_array_equal(T, S)
    # gallery x probes: the blocks of the square matrix; one pair: its entry
    np.testing.assert_allclose(match_matrix("fusion_learned", descriptors[:3], descriptors[3:], config, w),
                               S[:3, 3:], atol=1e-12)
    assert matching.pair_distance("fusion_learned", descriptors[0], descriptors[5], config, w) == \
        pytest.approx(S[0, 5], abs=1e-12)


def test_learned_fusion_files_round_trip_bit_for_bit_and_bad_ones_are_refused(rng, tmp_path):
    descriptors, subjects = _fake_population(rng, n_subjects=3, n_scans=2)
    config = MatchConfig(quality=0.0)
    w = fit_weights(descriptors, subjects, config, impostors=2)
    w.save(tmp_path / "w.npz")
    back = load_weights(tmp_path / "w.npz")
    for name in ("coef", "mean", "std", "median"):
        assert getattr(back.fusion, name).tobytes() == getattr(w.fusion, name).tobytes()
    for name in ("intercept", "features", "C", "n_positive", "n_negative", "log_loss"):
        assert getattr(back.fusion, name) == getattr(w.fusion, name)
    assert match_matrix("fusion_learned", descriptors, config=config, weights=back).tobytes() == \
        match_matrix("fusion_learned", descriptors, config=config, weights=w).tobytes()
    with np.load(tmp_path / "w.npz") as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))
    assert meta["format"] == 1 and meta["fusion"]["features"] == list(learned_fusion_features(4, 8))
    assert (meta["fusion"]["n_genuine"], meta["fusion"]["n_impostor"], meta["fusion"]["C"]) == (3, 12, 1.0)

    def refused(match, **changes):
        bad = {**arrays, **changes}
        np.savez(tmp_path / "bad.npz", **{k: v for k, v in bad.items() if v is not None})
        with pytest.raises(TprlError, match=r"bad\.npz: " + match):
            load_weights(tmp_path / "bad.npz")

    refused(r"fusion_coef has shape \(14,\), expected \(15,\)", fusion_coef=np.zeros(14))
    refused(r"fusion_intercept has shape \(1,\), expected \(\) \(a number\)", fusion_intercept=np.zeros(1))
    refused("fusion_median holds values that are not finite", fusion_median=np.full(15, np.nan))
    refused("fusion_std must be positive", fusion_std=np.zeros(15))
    refused(r"an incomplete learned fusion \(no 'fusion_mean' array\)", fusion_mean=None)
    refused(r"an incomplete learned fusion \(no 'fusion' metadata\)",
            metadata=np.array(json.dumps({k: v for k, v in meta.items() if k != "fusion"})))
    other = {**meta, "fusion": {**meta["fusion"], "features": list(learned_fusion_features(8, 4))}}
    refused("the learned fusion's features are not those of 4 levels x 8 radial curves",
            metadata=np.array(json.dumps(other)))
    other = {**meta, "fusion": {**meta["fusion"], "C": -1}}
    refused("bad learned fusion metadata: C -1", metadata=np.array(json.dumps(other)))


def test_weights_without_a_learned_fusion_load_and_fusion_learned_says_how_to_fit_them(rng, tmp_path):
    descriptors, subjects = _fake_population(rng, n_subjects=3, n_scans=2)
    w = fit_weights(descriptors, subjects, MatchConfig(quality=0.0), impostors=2)
    # a file as tprl wrote it before the learned fusion: format 1, the weights, impostor statistics and meta
    np.savez(tmp_path / "old.npz", radial=w.radial, levels=w.levels, cells=w.cells,
             metadata=np.array(json.dumps({"format": 1, "impostor": {k: list(v) for k, v in w.impostor.items()},
                                           "meta": {"kind": "fitted", "n_scans": 6}})))
    old = load_weights(tmp_path / "old.npz")
    assert old.fusion is None and old.impostor == w.impostor
    np.testing.assert_array_equal(old.cells, w.cells)
    np.testing.assert_array_equal(match_matrix("fusion", descriptors, weights=old),
                                  match_matrix("fusion", descriptors, weights=w))
    with pytest.raises(TprlError, match=r"old\.npz: no learned fusion model, which fusion_learned needs: fit "
                                        r"weights on a training population with `tprl fit-weights`"):
        match_matrix("fusion_learned", descriptors, weights=tmp_path / "old.npz")
    for weights, source in ((None, "the uniform weights"), ("upper", "the upper weights")):
        with pytest.raises(TprlError, match=f"{source}: no learned fusion model"):
            match_matrix("fusion_learned", descriptors, weights=weights)
    # saved without one, read without one
    dataclasses.replace(w, fusion=None).save(tmp_path / "none.npz")
    assert load_weights(tmp_path / "none.npz").fusion is None


def test_learned_fusion_on_built_in_faces(described, faces):
    """Fitted on six built-in scans of two subjects, it tells the subjects apart on those pairs."""
    subjects = faces[1]
    w = fit_weights(described, subjects)
    I, J, genuine = training_pairs(subjects)
    assert genuine.sum() == 6 and (~genuine).sum() == 9
    S = match_matrix("fusion_learned", described, weights=w)
    assert np.all(np.diag(S) == 0) and np.array_equal(S, S.T)
    assert S[I, J][genuine].max() < S[I, J][~genuine].min()
    C = match_matrix("fusion_learned", described[:2], described[2:], weights=w)
    np.testing.assert_allclose(C, S[:2, 2:], atol=1e-12)
    # one pair without weights takes the built-in ones, fitted for K = 20, M = 36
    with pytest.raises(TprlError, match="builtin.npz: weights for 20 levels x 36 radial curves"):
        descriptor_distance(described[0], described[1], "fusion_learned")


def test_the_weights_figure_draws_every_weight(rng):
    from tprl.viz import plot_curve_weights

    descriptors, subjects = _fake_population(rng, n_subjects=3, n_scans=2)
    w = fit_weights(descriptors, subjects, MatchConfig(quality=0.0), impostors=2)
    fig = plot_curve_weights(w)
    polar, levels, cells = fig.axes[:3]
    np.testing.assert_allclose([b.get_height() for b in polar.patches], w.radial)
    np.testing.assert_allclose([b.get_x() for b in polar.patches][0], -np.pi / 8 * 0.9)  # curve 0 centred at 0
    np.testing.assert_allclose([b.get_height() for b in levels.patches], w.levels)
    np.testing.assert_array_equal(cells.images[0].get_array(), w.cells)
    with pytest.raises(TypeError, match="weights must be CurveWeights"):
        plot_curve_weights(w.radial)


def test_upper_face_weights_keep_the_curves_towards_the_eyes():
    w = upper_face_weights(5, 36)
    degrees = 10 * np.arange(36)
    assert np.all(w.radial[(degrees <= 90) | (degrees >= 270)] > 0)
    assert np.all(w.radial[(degrees >= 110) & (degrees <= 250)] == 0)
    assert np.array_equal(w.cells[3], w.radial) and np.all(w.levels == 1)


def test_bad_match_options():
    with pytest.raises(ValueError, match="combine must be one of"):
        MatchConfig(combine="max")
    with pytest.raises(ValueError, match="quality must be a number in"):
        MatchConfig(quality=1.5)
    with pytest.raises(ValueError, match="fusion must name distinct metrics"):
        MatchConfig(fusion=("hausdorff",))
    with pytest.raises(ValueError, match="fusion_weights must be 2 non-negative numbers"):
        MatchConfig(fusion="indexed,elastic_radial", fusion_weights="1")


# --------------------------------------------------------------------------- study and CLI

CURVES = dict(subjects=2, expressions=("NE", "HA", "SU"), target_vertices=3000, levels=8, lines=12,
              metrics=("indexed", "elastic_radial", "elastic_levels", "indexed_weighted", "fusion"))


def test_study_runs_the_curve_matchers_and_caches_their_distances(tmp_path):
    config = StudyConfig.from_options(**CURVES, cache_dir=str(tmp_path / "cache"), weights="upper")
    first = run_study(config)
    assert set(first.measures) == set(CURVES["metrics"])
    assert any("curve weights: upper" in n for n in first.notes)
    # a row of per-pair distances per scan but the last, for radial curves, level curves and indexed_weighted
    assert len(list((tmp_path / "cache" / "pairs").rglob("*.npz"))) == 3 * (len(first.infos) - 1)
    second = run_study(StudyConfig.from_options(**{**CURVES, "metrics": ("elastic_radial",)},
                                                cache_dir=str(tmp_path / "cache"), weights="upper",
                                                curve_combine="mean"))
    d = first.descriptors
    expected = match_matrix("elastic_radial", d, config=MatchConfig(combine="mean"), weights="upper")
    np.testing.assert_allclose(second.matrices["elastic_radial"].values, expected, atol=1e-12)


def test_cli_fit_weights_then_study_with_them(tmp_path, capsys):
    cache = str(tmp_path / "cache")
    small = ["--subjects", "2", "--expressions", "NE,HA,SU", "--target-vertices", "3000", "--levels", "8",
             "--lines", "12", "--cache-dir", cache]
    assert main(["fit-weights", *small, "--seed", "5", "--out", str(tmp_path / "W.npz"),
                 "--figure", str(tmp_path / "W.png")]) == 0
    assert (tmp_path / "W.png").stat().st_size > 1000
    out = capsys.readouterr().out
    assert "fitted on 6 scans of 2 subjects (synthetic, seed 5): 6 genuine" in out and "radial curve weights" in out
    assert "learned fusion (fusion_learned): 23 features, C = 1, class-balanced log-loss" in out
    w = load_weights(tmp_path / "W.npz")
    assert w.cells.shape == (8, 12) and w.meta["source"] == "synthetic" and w.meta["seed"] == 5
    assert w.fusion.features == learned_fusion_features(8, 12)
    assert main(["study", *small, "--metrics", "elastic_radial,fusion,fusion_learned", "--weights",
                 str(tmp_path / "W.npz"), "--out", str(tmp_path / "s")]) == 0
    report = json.loads((tmp_path / "s" / "report.json").read_text())
    assert any("fitted on synthetic (seed 5" in n for n in report["notes"])
    assert any("impostor mean and standard deviation on the training population" in n for n in report["notes"])
    # the learned fusion reads the per-curve distances of both families and indexed_weighted's pairs from the cache
    n = 6 * 5 // 2
    assert report["pairs"]["metrics"]["fusion_learned"] == {"cached": 3 * n, "computed": 0}
    assert "fusion_learned" in report["metrics"]
    # weights without a model: refused before any distance is computed
    assert main(["study", *small, "--metrics", "elastic_radial,fusion_learned", "--weights", "upper",
                 "--out", str(tmp_path / "u")]) != 0
    assert "the upper weights: no learned fusion model" in capsys.readouterr().err
    assert not (tmp_path / "u").exists()
    assert main(["study", *small, "--metrics", "elastic_radial", "--weights", str(tmp_path / "none.npz"),
                 "--out", str(tmp_path / "t")]) != 0
    assert "none.npz: no such weights file" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def test_compare_normalizes_one_pair_by_a_cohort(described, tmp_path, capsys):
    import tprl
    from tprl.normalization import normalize_scores

    paths = []
    for k, d in enumerate(described[:5]):
        paths.append(tmp_path / f"d{k}.npz")
        d.save(paths[-1])
    a, b, cohort = described[0], described[4], described[1:4]
    raw = tprl.compare(a, b, "elastic_radial")
    to_a = [tprl.compare(a, c, "elastic_radial") for c in cohort]
    to_b = [tprl.compare(b, c, "elastic_radial") for c in cohort]
    pair = [str(paths[0]), str(paths[4]), "--metric", "elastic_radial"]
    for method, extra, expected in [
        ("s", [], normalize_scores([[raw]], [to_a], [to_b], "s")[0, 0]),
        ("z", [], (raw - np.mean(to_a)) / np.std(to_a, ddof=1)),
        ("as", ["--top-k", "2"], normalize_scores([[raw]], [to_a], [to_b], "as", top_k=2)[0, 0]),
    ]:
        assert main(["compare", *pair, "--score-norm", method, "--cohort", *map(str, paths[1:4]), *extra]) == 0
        assert float(capsys.readouterr().out) == pytest.approx(expected, rel=1e-5)
    assert main(["compare", *pair, "--score-norm", "t"]) != 0
    assert "--score-norm t needs --cohort" in capsys.readouterr().err
    assert main(["compare", *pair, "--cohort", str(paths[1])]) != 0
    assert "--cohort and --top-k are for --score-norm" in capsys.readouterr().err
    assert main(["compare", *pair, "--score-norm", "z", "--cohort", str(tmp_path / "gone.npz")]) != 0
    assert "gone.npz: no such descriptor file" in capsys.readouterr().err


def test_compare_api_and_cli(described, tmp_path, capsys):
    import tprl

    a, b = described[0], described[4]
    a.save(tmp_path / "a.npz")
    b.save(tmp_path / "b.npz")
    expected = match_matrix("elastic_radial", [a], [b], MatchConfig(combine="median"), "upper")[0, 0]
    assert tprl.compare(tmp_path / "a.npz", b, "elastic_radial", weights="upper", combine="median") == expected
    assert tprl.compare(a, b, "indexed") == pytest.approx(METRICS["indexed"](a, b))
    with pytest.raises(ValueError, match="weights and match options are for the curve matchers"):
        tprl.compare(a, b, "hausdorff", combine="mean")
    assert main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "b.npz"), "--metric", "elastic_radial"]) == 0
    assert float(capsys.readouterr().out) == pytest.approx(tprl.compare(a, b, "elastic_radial"), rel=1e-5)
    # fusion of one pair takes the built-in weights (tests/test_builtin_weights.py), fitted for K = 20, M = 36
    assert main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "b.npz"), "--metric", "fusion"]) != 0
    assert "builtin.npz: weights for 20 levels x 36 radial curves, but the descriptors have 10 x 16" in \
        capsys.readouterr().err
    assert main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "b.npz"), "--metric", "fusion",
                 "--weights", "uniform"]) != 0
    assert "fusion of a single pair needs impostor statistics for 'indexed_weighted': use the built-in weights" in \
        capsys.readouterr().err
    assert main(["compare", str(tmp_path / "a.npz"), str(tmp_path / "nope.npz")]) != 0
    assert "nope.npz: no such descriptor file" in capsys.readouterr().err


def test_ablation_takes_a_curve_matcher():
    from tprl.ablation import AblationConfig, run_ablation

    study = StudyConfig.from_options(**{**CURVES, "metrics": None}, baselines=False, weights="upper")
    config = AblationConfig(study=study, levels_grid=(8,), lines_grid=(12,), reference_sets=("three",),
                            geodesics=("heat",), extractions=("exact",), alphas=("boundary",), metric="elastic_radial")
    result = run_ablation(config)
    m = run_study(StudyConfig.from_options(**{**CURVES, "metrics": ("elastic_radial",)},
                                           weights="upper")).measures["elastic_radial"]
    assert result.grid[0, 0] == pytest.approx(1 - m["retrieval_errors"] / m["retrieval_queries"])


def test_quality_of_a_curve_between_two_incomplete_ones(described):
    import warnings

    d = described[0]
    mask = d.radial_mask.copy()
    mask[[3, 5], -5:] = False                            # curves 3 and 5 left the mesh: curve 4's neighbours
    curves = np.where(mask[..., None], d.radial_curves, np.nan)
    cut = Descriptor(d.points, d.mask, d.level_values, d.angles, d.center, d.frame, d.reference_points, d.config,
                     radial_curves=curves, radial_mask=mask, level_curves=d.level_curves, level_closed=d.level_closed)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                   # no "mean of empty slice"
        radial, _ = curve_quality(cut)
    assert not radial[3] and not radial[5] and radial[4]


# --------------------------------------------------------------------------- pose

def test_the_curve_matchers_do_not_depend_on_the_pose(faces, described):
    """A scan turned and moved anywhere is the same face to every matcher (its curves are in its own frame)."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [150.0, -40.0, 70.0], degrees=True).as_matrix()
    t = np.array([40.0, -25.0, 60.0])
    mesh = faces[0][1]
    moved = FaceMesh(mesh.V @ R.T + t, mesh.F, {k: v @ R.T + t for k, v in mesh.landmarks.items()}, mesh.name)
    turned = describe(moved, levels=10, lines=16, curve_samples=40)
    others = [described[0], described[3]]  # the same subject's neutral, another subject's
    for metric in ("elastic_radial", "elastic_levels", "indexed_weighted"):
        before = match_matrix(metric, [described[1]], others)
        after = match_matrix(metric, [turned], others)
        np.testing.assert_allclose(after, before, rtol=1e-6, atol=1e-9)
        assert before[0, 1] > 0  # a real distance, not a vacuous zero
    # and in world coordinates the same curves are far apart: what the face frame undoes
    assert np.abs(turned.radial_curves[1] - described[1].radial_curves[1]).max() > 10.0
    np.testing.assert_allclose(matching.in_face_frame(turned, turned.radial_curves),
                               matching.in_face_frame(described[1], described[1].radial_curves), atol=1e-6)
