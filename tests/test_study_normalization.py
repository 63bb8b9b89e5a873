"""Score normalization in the study and the benchmark: a cohort of training faces, metric+norm, its report."""

from __future__ import annotations

import numpy as np
import pytest

from tprl.benchmark import BenchmarkConfig, BenchmarkRun, report_markdown, run_benchmark
from tprl.errors import ConfigError, TprlError
from tprl.io import write_landmarks, write_mesh
from tprl.normalization import normalize_scores
from tprl.pairwise import cross_indexed_matrix
from tprl.study import StudyConfig, run_study

SMALL = dict(subjects=3, expressions=("NE", "HA", "SU"), intensity=4, target_vertices=3000, levels=8, lines=12,
             protocol="identification")
NORMALIZED = dict(score_norm="z,t,s,as", cohort_source="synthetic", cohort_seed=100, cohort_subjects=3,
                  cohort_top_k=2)


@pytest.fixture(scope="module")
def normalized(tmp_path_factory):
    config = StudyConfig.from_options(**SMALL, **NORMALIZED, metrics=("indexed", "fusion"),
                                      cache_dir=str(tmp_path_factory.mktemp("cache")))
    return run_study(config)


def test_each_metric_is_followed_by_its_normalizations(normalized):
    assert list(normalized.matrices) == ["indexed", "indexed+z", "indexed+t", "indexed+s", "indexed+as",
                                         "fusion", "fusion+z", "fusion+t", "fusion+s", "fusion+as"]
    assert list(normalized.measures) == list(normalized.matrices)
    assert normalized.config.measured_names() == tuple(normalized.matrices)


def test_the_normalized_matrix_is_the_study_s_normalized_by_the_cohort_s_distances(normalized):
    # the cohort's scans, described by the same pipeline in a study of their own
    other = run_study(StudyConfig.from_options(**{**SMALL, "seed": 100, "expressions": ("NE", "HA"),
                                                  "protocol": "paper"}, metrics=("indexed",),
                                               cache_dir=normalized.config.cache_dir))
    neutral = [k for k, i in enumerate(other.infos) if i.expression == "NE"]
    assert [other.infos[k].key for k in neutral] == normalized.cohort["scans"]
    cohort = [other.descriptors[k] for k in neutral]
    split = normalized.split
    rows = [normalized.descriptors[i] for i in split.gallery]
    cols = [normalized.descriptors[j] for j in split.probes]
    G, P = cross_indexed_matrix(rows, cohort), cross_indexed_matrix(cols, cohort)
    D = normalized.matrices["indexed"].values
    for norm in ("z", "t", "s"):
        np.testing.assert_allclose(normalized.matrices[f"indexed+{norm}"].values,
                                   normalize_scores(D, G, P, norm), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(normalized.matrices["indexed+as"].values,
                               normalize_scores(D, G, P, "as", top_k=2), rtol=1e-9, atol=1e-9)


def test_t_norm_keeps_every_probe_s_ranking(normalized):
    # T-norm maps each probe's column by one increasing affine map: identification cannot change
    for name in ("indexed", "fusion"):
        raw, t = normalized.matrices[name].values, normalized.matrices[f"{name}+t"].values
        np.testing.assert_array_equal(np.argsort(raw, axis=0, kind="stable"), np.argsort(t, axis=0, kind="stable"))
        assert normalized.measures[f"{name}+t"]["rank1"] == normalized.measures[name]["rank1"]


def test_the_report_names_the_cohort(normalized):
    report = normalized.report()
    assert report["cohort"]["source"] == "synthetic" and report["cohort"]["seed"] == 100
    assert len(report["cohort"]["subjects"]) == 3 and len(report["cohort"]["scans"]) == 3
    assert set(report["cohort"]["pairs"]["metrics"]) == {"indexed", "fusion"}
    note = [n for n in report["notes"] if n.startswith("score normalization")]
    assert len(note) == 1 and "built-in faces of seed 100" in note[0] and "3 scans of 3 subjects" in note[0]


def test_the_paper_protocol_takes_the_symmetric_normalization(tmp_path):
    r = run_study(StudyConfig.from_options(subjects=2, expressions=("NE", "HA", "SU"), target_vertices=3000, levels=8,
                                           lines=12, metrics=("indexed",), score_norm="s", cohort_source="synthetic",
                                           cohort_subjects=2, cache_dir=str(tmp_path)))
    S = r.matrices["indexed+s"].values
    np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-12)
    assert "retrieval_errors" in r.measures["indexed+s"]
    with pytest.raises(ConfigError, match="symmetric matrix.*use score_norm s or as"):
        StudyConfig.from_options(score_norm="z", cohort_source="synthetic")


@pytest.mark.parametrize("options, message", [
    (dict(score_norm="z"), "needs a cohort of training faces: give cohort_source"),
    (dict(score_norm="s", cohort_source="synthetic", cohort_seed=0), "the test's own faces"),
    (dict(score_norm="x", cohort_source="synthetic"), "score_norm must be names from none, z, t, s, as"),
    (dict(score_norm="s", cohort_source="manifest"), "cohort's manifest CSV"),
    (dict(score_norm="s", cohort_source="synthetic", cohort_top_k=1), "cohort_top_k must be an integer from 2"),
    (dict(score_norm="s", cohort_source="synthetic", cohort_expressions="XX"), "cohort_expressions must be"),
])
def test_bad_normalization_options_are_refused(options, message):
    with pytest.raises(ConfigError, match=message):
        StudyConfig.from_options(**options)


def test_none_is_no_normalization():
    assert StudyConfig.from_options(score_norm="none").score_norm == ()


def test_a_cohort_that_shares_a_test_subject_is_refused(normalized, tmp_path):
    rows = ["mesh,landmarks,subject,expression"]
    for k, (info, mesh) in enumerate(zip(normalized.infos, normalized.meshes)):
        write_mesh(tmp_path / f"s{k}.ply", mesh)
        write_landmarks(tmp_path / f"s{k}.lmk", {n: mesh.landmarks[n] for n in
                                                 ("right_eye_outer", "left_eye_outer", "nose_tip")})
        rows.append(f"s{k}.ply,s{k}.lmk,{info.subject},{info.expression}")
    (tmp_path / "scans.csv").write_text("\n".join(rows) + "\n")
    cohort = tmp_path / "cohort.csv"
    cohort.write_text("\n".join(rows[:1] + rows[1:2] + rows[4:5]).replace(",NE", ",NE") + "\n")
    config = StudyConfig.from_options(**{**SMALL, "subjects": None}, source="manifest",
                                      manifest=str(tmp_path / "scans.csv"), metrics=("indexed",), score_norm="t",
                                      cohort_source="manifest", cohort_manifest=str(cohort),
                                      cache_dir=normalized.config.cache_dir)
    with pytest.raises(TprlError, match=r"cohort shares 2 subject\(s\) with the test"):
        run_study(config)


def test_the_benchmark_pairs_each_normalization_with_none(normalized):
    study = StudyConfig.from_options(**SMALL, **NORMALIZED, metrics=("indexed",),
                                     cache_dir=normalized.config.cache_dir)
    config = BenchmarkConfig((BenchmarkRun("small", study),), (0,), reference="indexed+s")
    result = run_benchmark(config)
    report = result.report()
    assert set(report["normalization"]) == {f"small / indexed+{n}" for n in ("z", "t", "s", "as")}
    t = report["normalization"]["small / indexed+t"]
    assert t["rank1"]["difference"] == 0.0 and t["rank1"]["ci"] == [0.0, 0.0]
    s = report["normalization"]["small / indexed+s"]
    expected = result.pooled["small"]["indexed+s"].rank1 - result.pooled["small"]["indexed"].rank1
    assert s["rank1"]["difference"] == pytest.approx(expected)
    assert "small / indexed" in report["differences"]["against"]
    text = report_markdown(report)
    assert "## Score normalization against none" in text and "| small / indexed+as |" in text
    assert report["runs"]["small"]["studies"]["0"]["cohort"]["seed"] == 100


def test_the_command_line_refuses_a_normalization_without_a_cohort(tmp_path, capsys):
    from tprl.cli import main

    out = tmp_path / "out"
    assert main(["study", "--protocol", "identification", "--score-norm", "t", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "needs a cohort of training faces: give cohort_source" in err
    assert not out.exists()


def test_the_command_line_prints_each_normalized_metric(tmp_path, capsys):
    from tprl.cli import main

    out = tmp_path / "out"
    args = ["study", "--protocol", "identification", "--subjects", "3", "--expressions", "NE,HA,SU",
            "--target-vertices", "3000", "--levels", "8", "--lines", "12", "--metrics", "indexed",
            "--score-norm", "s", "--cohort-source", "synthetic", "--cohort-subjects", "3",
            "--cache-dir", str(tmp_path / "cache"), "--out", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert any(line.startswith("indexed+s ") for line in printed.splitlines())
    assert (out / "distances_indexed+s.npz").is_file()
    assert "cohort of 3 scans of 3 subjects, built-in faces of seed 100" in (out / "report.md").read_text()


def test_the_cache_line_counts_the_corrupt_entries_of_the_cohort_too(normalized, tmp_path, capsys):
    import json
    import shutil

    from damage import flip_bytes
    from tprl.cli import main

    cache = tmp_path / "cache"
    shutil.copytree(normalized.config.cache_dir, cache)   # the fixture's own cache stays whole
    for stage in ("pairs", "descriptor"):
        for path in (cache / stage).rglob("*.npz"):
            flip_bytes(path)
    out = tmp_path / "out"
    assert main(["study", "--subjects", "3", "--expressions", "NE,HA,SU", "--intensity", "4", "--target-vertices",
                 "3000", "--levels", "8", "--lines", "12", "--protocol", "identification", "--metrics",
                 "indexed,fusion", "--score-norm", "z,t,s,as", "--cohort-source", "synthetic", "--cohort-seed", "100",
                 "--cohort-subjects", "3", "--cohort-top-k", "2", "--cache-dir", str(cache), "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    stages = {"scans": report["cache"], "pairs": report["pairs"]["entries"],
              "cohort scans": report["cohort"]["cache"], "cohort pairs": report["cohort"]["pairs"]["entries"]}
    assert all(stats["corrupt"] > 0 for stats in stages.values()), stages   # every stage found damaged entries
    corrupt = sum(stats["corrupt"] for stats in stages.values())
    assert report["cache_totals"]["corrupt"] == corrupt
    line = capsys.readouterr().out.splitlines()[-1]
    assert line.startswith("cache (scans, pairs, cohort scans, cohort pairs): ") and \
        f" {corrupt} corrupt entries recomputed" in line
    md = (out / "report.md").read_text()
    assert f"{corrupt} corrupt entries recomputed" in md and "Cohort pairs: " in md


def test_the_report_says_how_the_learned_fusion_was_fitted(tmp_path):
    # the shipped model is for K = 20 and M = 36, the built-in weights' sizes
    config = StudyConfig.from_options(**{**SMALL, "subjects": 2, "levels": 20, "lines": 36},
                                      metrics=("fusion_learned",), weights="builtin", cache_dir=str(tmp_path))
    note = [n for n in run_study(config).notes if n.startswith("fusion_learned")]
    assert note == ["fusion_learned: a logistic model of 59 distances (C = 1), fitted with the weights on 2340 "
                    "genuine and 7800 impostor pairs"]
