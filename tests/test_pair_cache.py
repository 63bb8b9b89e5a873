"""Distance pairs in the cache: rows of pairs looked up, extended, ordered, chunked, checked and repaired.

The study's use of them (re-runs, supersets, corrupt rows in a study) is tested in ``test_study.py``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from damage import flip_bytes, truncate

from tprl.cache import Cache, NullCache, PairCounts, key, pairs_key
from tprl.cli.cache import add_commands as add_cache_command
from tprl.descriptor import Descriptor, DescriptorConfig
from tprl.pairwise import cross_matrix, pairwise_matrix

FACES = [key("face", i) for i in range(8)]
METRIC = key("pairs metric", "test")


@pytest.fixture
def cache(tmp_path):
    return Cache(tmp_path / "cache")


def value(a: str, b: str) -> float:
    """A distance of two faces by their keys, different for (a, b) and (b, a)."""
    return int(a[:6], 16) + int(b[:6], 16) / 2.0 ** 24


class Recorder:
    """A ``compute`` for :meth:`Cache.pair_values`: the values of the faces' keys, and every pair asked."""

    def __init__(self, rows, cols=None, width=None):
        self.rows, self.cols, self.width = list(rows), list(rows if cols is None else cols), width
        self.calls = []

    def __call__(self, I, J):
        self.calls.append(sorted(zip(I.tolist(), J.tolist())))
        v = np.array([value(self.rows[i], self.cols[j]) for i, j in zip(I, J)])
        return v if self.width is None else v[:, None] + np.arange(self.width)

    @property
    def pairs(self):
        return sorted(p for call in self.calls for p in call)


def square(faces, cache, **kwargs):
    """``pair_values`` of every pair i < j of ``faces``, with a recorder."""
    compute = Recorder(faces, width=kwargs.pop("width", None))
    values, counts = cache.pair_values(METRIC, faces, faces, np.triu_indices(len(faces), 1), compute, **kwargs)
    return values, counts, compute


def expected(rows, cols, I, J):
    return np.array([value(rows[i], cols[j]) for i, j in zip(I, J)])


# ------------------------------------------------------------------ look-up and extension


@pytest.mark.parametrize("width", [None, 3])
def test_a_rerun_reads_every_pair_and_computes_none(cache, width):
    faces = FACES[:5]
    first, counts, compute = square(faces, cache, width=width)
    assert counts == PairCounts(cached=0, computed=10) and len(compute.calls) == 1
    I, J = np.triu_indices(5, 1)
    want = expected(faces, faces, I, J)
    np.testing.assert_array_equal(first, want if width is None else want[:, None] + np.arange(width))
    assert len(list((cache.root / "pairs").rglob("*.npz"))) == 4     # a row per face but the last
    again, counts, compute = square(faces, Cache(cache.root), width=width)
    assert counts == PairCounts(cached=10, computed=0) and compute.calls == []
    assert again.tobytes() == first.tobytes() and again.shape == first.shape


def test_more_faces_compute_only_their_pairs_wherever_they_come(cache):
    old = FACES[:4]
    square(old, cache)
    # two new faces, one among the old ones and one after them; the old ones keep their order
    faces = [old[0], FACES[6], old[1], old[2], old[3], FACES[7]]
    values, counts, compute = square(faces, cache)
    new = {1, 5}
    wanted = [(i, j) for i, j in zip(*np.triu_indices(6, 1)) if i in new or j in new]
    assert compute.pairs == wanted and counts == PairCounts(cached=6, computed=9)
    I, J = np.triu_indices(6, 1)
    np.testing.assert_array_equal(values, expected(faces, faces, I, J))
    rows = Cache(cache.root).get_pairs(pairs_key(old[0], METRIC))
    assert len(rows[0]) == 5          # the first face's row now holds its five later faces


def test_pairs_are_ordered_the_other_way_round_is_computed(cache):
    a, b = FACES[:2]
    square([a, b], cache)
    values, counts, compute = square([b, a], cache)
    assert counts == PairCounts(0, 1) and compute.pairs == [(0, 1)]
    assert values[0] == value(b, a) != value(a, b)
    assert square([a, b], cache)[1] == square([b, a], cache)[1] == PairCounts(1, 0)   # both stored now


def test_a_gallery_against_probes_and_repeated_faces(cache):
    gallery, probes = [FACES[0], FACES[1]], [FACES[2], FACES[3], FACES[2]]   # the same probe twice
    I, J = (a.ravel() for a in np.indices((2, 3)))
    compute = Recorder(gallery, probes)
    values, counts = cache.pair_values(METRIC, gallery, probes, (I, J), compute)
    np.testing.assert_array_equal(values, expected(gallery, probes, I, J))
    assert counts == PairCounts(0, 6)
    assert len(cache.get_pairs(pairs_key(FACES[0], METRIC))[0]) == 2            # its repeated column once
    more = probes + [FACES[4]]
    I, J = (a.ravel() for a in np.indices((2, 4)))
    compute = Recorder(gallery, more)
    values, counts = cache.pair_values(METRIC, gallery, more, (I, J), compute)
    assert counts == PairCounts(6, 2) and compute.pairs == [(0, 3), (1, 3)]
    np.testing.assert_array_equal(values, expected(gallery, more, I, J))


def test_another_metric_key_is_another_row(cache):
    square(FACES[:3], cache)
    compute = Recorder(FACES[:3])
    _, counts = cache.pair_values(key("pairs metric", "other"), FACES[:3], FACES[:3], np.triu_indices(3, 1),
                                  compute)
    assert counts == PairCounts(0, 3)


def test_an_interrupted_matrix_resumes_from_the_rows_written(cache):
    faces = FACES[:6]
    compute = Recorder(faces)
    calls = []

    def stops_at_the_second_call(I, J):
        calls.append(len(I))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return compute(I, J)

    with pytest.raises(KeyboardInterrupt):
        cache.pair_values(METRIC, faces, faces, np.triu_indices(6, 1), stops_at_the_second_call, chunk=6)
    assert calls == [9, 6]          # the rows of faces 0 and 1 (5 + 4 pairs), then of faces 2 to 4: stopped
    values, counts, again = square(faces, cache, chunk=6)
    assert counts == PairCounts(cached=9, computed=6) and [len(c) for c in again.calls] == [6]
    I, J = np.triu_indices(6, 1)
    np.testing.assert_array_equal(values, expected(faces, faces, I, J))


def test_a_row_another_process_extends_meanwhile_keeps_both_extensions(cache):
    a, b, c = FACES[:3]
    other = Cache(cache.root)          # another process, with the same folder
    compute = Recorder([a], [b])

    def slow(I, J):                    # while this one computes (a, b), the other one writes (a, c)
        other.pair_values(METRIC, [a], [c], ([0], [0]), Recorder([a], [c]))
        return compute(I, J)

    cache.pair_values(METRIC, [a], [b], ([0], [0]), slow)
    _, counts = Cache(cache.root).pair_values(METRIC, [a], [b, c], ([0, 0], [0, 1]), Recorder([a], [b, c]))
    assert counts == PairCounts(2, 0)


def test_the_null_cache_computes_every_pair_every_time():
    null = NullCache()
    for _ in range(2):
        values, counts, compute = square(FACES[:4], null)
        assert counts == PairCounts(0, 6) and len(compute.pairs) == 6
    assert null.stats.writes == 0 and null.stats.hits == 0


def test_no_pair_computes_nothing(cache):
    values, counts = cache.pair_values(METRIC, FACES[:1], FACES[:1], np.triu_indices(1, 1), Recorder(FACES[:1]))
    assert values.shape == (0,) and counts == PairCounts(0, 0) and not cache.root.exists()


def test_bad_arguments(cache):
    faces = FACES[:3]
    compute = Recorder(faces)
    with pytest.raises(ValueError, match="two integer arrays of the same length"):
        cache.pair_values(METRIC, faces, faces, ([0, 1], [1]), compute)
    with pytest.raises(ValueError, match="must index a 3 x 3 matrix"):
        cache.pair_values(METRIC, faces, faces, ([0], [3]), compute)
    with pytest.raises(ValueError, match="metric_key must be a 64-character hex key"):
        cache.pair_values("hausdorff", faces, faces, ([0], [1]), compute)
    with pytest.raises(ValueError, match="descriptor key must be"):
        cache.pair_values(METRIC, faces, [*faces[:2], "face 3"], ([0], [1]), compute)
    with pytest.raises(ValueError, match="chunk must be a positive number"):
        cache.pair_values(METRIC, faces, faces, ([0], [1]), compute, chunk=0)
    with pytest.raises(ValueError, match=r"compute returned values of shape \(1,\) for 3 pairs"):
        cache.pair_values(METRIC, faces, faces, np.triu_indices(3, 1), lambda I, J: np.zeros(1))
    columns = np.zeros((2, 32), np.uint8)
    with pytest.raises(ValueError, match="not a row of pairs: columns not sorted, or repeated"):
        cache.put_pairs(key("row"), columns, np.zeros(2))
    with pytest.raises(ValueError, match="not a row of pairs: values of shape"):
        cache.put_pairs(key("row"), columns[:1], np.zeros(2))


# ------------------------------------------------------------------ damaged rows


def _other_values(path: Path):
    """A well-formed archive whose values do not match its checksum."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["values"] = arrays["values"] + 1.0
    with path.open("wb") as f:
        np.savez(f, **arrays)


@pytest.mark.parametrize("damage", [flip_bytes, truncate, _other_values])
def test_a_corrupt_row_is_deleted_and_its_pairs_recomputed_and_rewritten(cache, damage, caplog):
    faces = FACES[:5]
    first, _, _ = square(faces, cache)
    path = cache.path("pairs", pairs_key(faces[1], METRIC))
    damage(path)
    reader = Cache(cache.root)
    values, counts, compute = square(faces, reader)
    assert compute.pairs == [(1, 2), (1, 3), (1, 4)] and counts == PairCounts(7, 3)
    assert reader.stats.corrupt == 1 and reader.stats.writes == 1
    assert any("corrupt cache entry" in r.getMessage() for r in caplog.records)
    assert values.tobytes() == first.tobytes()
    assert Cache(cache.root).verify().healthy and square(faces, Cache(cache.root))[1] == PairCounts(10, 0)


def test_verify_checks_the_pair_entries_and_counts_their_pairs(cache, capsys):
    square(FACES[:5], cache)
    bad = cache.path("pairs", pairs_key(FACES[0], METRIC))
    truncate(bad)
    unsorted = key("unsorted row")   # checksummed, but its columns are not in order: lookups would fail
    cache.put_arrays("pairs", unsorted, {"columns": np.stack([np.full(32, 2, np.uint8), np.ones(32, np.uint8)]),
                                         "values": np.zeros(2)})
    report = cache.verify()
    assert report.good["pairs"] == 3 and report.pairs == 3 + 2 + 1 and report.removed("pairs") == 2
    reasons = {b.path: b.reason for b in report.bad}
    assert set(reasons) == {bad, cache.path("pairs", unsorted)}
    assert reasons[cache.path("pairs", unsorted)] == "columns not sorted, or repeated"
    assert cache.info().entries["pairs"] == 3

    parser = argparse.ArgumentParser()
    add_cache_command(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["cache", "verify", "--cache-dir", str(cache.root)])
    assert args.run(args) == 0
    assert "the good pair entries hold 6 distance pairs" in capsys.readouterr().out
    args = parser.parse_args(["cache", "info", "--cache-dir", str(cache.root)])
    assert args.run(args) == 0
    out = capsys.readouterr().out
    assert "pairs" in out and "3 entries" in out and "its distances to other faces" in out
    assert "the pair entries held 6 distance pairs when verified" in out
    args = parser.parse_args(["cache", "clear", "--cache-dir", str(cache.root), "--stage", "pairs"])
    assert args.run(args) == 0 and "removed 3 pairs entries" in capsys.readouterr().out
    record = json.loads((cache.root / "verified.json").read_text())
    assert record["pairs"] == 6 and record["removed"]["pairs"] == 0


# ------------------------------------------------------------------ some pairs of a matrix


def _descriptors(n, seed=0):
    """``n`` small random descriptors (K = 4 levels, M = 6 radial curves), each in its own pose."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        points = rng.normal(scale=10.0, size=(4, 6, 3))
        mask = np.ones((4, 6), bool)
        out.append(Descriptor(points, mask, np.arange(1.0, 5.0), np.linspace(0, 2 * np.pi, 6, endpoint=False),
                              rng.normal(size=3), np.eye(3), np.eye(3), DescriptorConfig(levels=4, lines=6)))
    return out


def test_pairwise_matrix_computes_only_the_pairs_asked(monkeypatch):
    items = list(np.arange(12.0))
    calls = []

    def ordered(a, b):
        calls.append((a, b))
        return 100 * a + b

    full = pairwise_matrix(items, ordered, block=4)
    calls.clear()
    I, J = np.array([0, 0, 5, 10]), np.array([1, 11, 6, 11])
    D = pairwise_matrix(items, ordered, block=4, pairs=(I, J))
    assert sorted(calls) == [(0.0, 1.0), (0.0, 11.0), (5.0, 6.0), (10.0, 11.0)]
    np.testing.assert_array_equal(D[I, J], full[I, J])
    np.testing.assert_array_equal(D[J, I], full[I, J])
    D[I, J] = D[J, I] = 0
    assert not D.any()
    calls.clear()
    R = cross_matrix(items[:3], items, ordered, block=4, pairs=(np.array([2, 0]), np.array([0, 7])))
    assert sorted(calls) == [(0.0, 7.0), (2.0, 0.0)] and R[2, 0] == 200 and R[0, 7] == 7
    assert np.count_nonzero(R) == 2
    with pytest.raises(ValueError, match="must have I < J"):
        pairwise_matrix(items, ordered, pairs=(np.array([3]), np.array([3])))
    with pytest.raises(ValueError, match="must index a 3 x 12 matrix"):
        cross_matrix(items[:3], items, ordered, pairs=(np.array([3]), np.array([0])))


def test_some_pairs_in_worker_processes_are_those_of_the_whole_matrix():
    d = _descriptors(7)
    full = pairwise_matrix(d, "hausdorff")
    rng = np.random.default_rng(1)
    I, J = np.triu_indices(7, 1)
    some = rng.random(len(I)) < 0.5
    D = pairwise_matrix(d, "hausdorff", jobs=2, block=4, pairs=(I[some], J[some]))
    assert D[I[some], J[some]].tobytes() == full[I[some], J[some]].tobytes()
    assert not D[I[~some], J[~some]].any()
