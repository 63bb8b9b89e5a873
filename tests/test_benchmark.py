"""The recognition benchmark: a suite file, runs over seeds, pooled measures, reports, bad suites."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from tprl.benchmark import BenchmarkConfig, load_benchmark_config, report_markdown, run_benchmark, write_benchmark
from tprl.cli import main

CONFIGS = Path(__file__).resolve().parents[1] / "experiments" / "configs"

SUITE = """
[benchmark]
seeds = [0, 1]
reference = "indexed"

[benchmark.study]
subjects = 3
expressions = ["NE", "HA", "SU"]
intensity = [2, 4]
target_vertices = 3000
levels = 8
lines = 12
bootstrap_resamples = 100
metrics = ["hausdorff", "indexed"]

[[benchmark.runs]]
name = "tiny"
source = "synthetic"

[[benchmark.runs]]
name = "tiny, paper-literal"
source = "synthetic"
preset = "{preset}"
"""


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "suite.toml"
    path.write_text(SUITE.format(preset=CONFIGS / "paper_literal.toml"))
    return path


@pytest.fixture(scope="module")
def result(suite):
    return run_benchmark(load_benchmark_config(suite))


def test_suite_file_lays_preset_over_shared_options(suite):
    config = load_benchmark_config(suite)
    default, literal = (r.study for r in config.runs)
    assert default.protocol == literal.protocol == "identification"
    assert (default.descriptor.geodesic, default.descriptor.extract, default.descriptor.alpha) == (
        "heat", "exact", "boundary")
    assert (literal.descriptor.geodesic, literal.descriptor.extract, literal.descriptor.alpha) == (
        "dijkstra", "band", "max")
    assert literal.metrics == ("hausdorff_normalized",) and default.metrics == ("hausdorff", "indexed")
    assert literal.subjects == default.subjects == 3       # the preset's own subjects = 6 is not a method option
    assert [s.seed for _, _, s in config.studies()] == [0, 1, 0, 1]


def test_pooled_measures_combine_the_seeds(result):
    for name in ("tiny", "tiny, paper-literal"):
        per_seed, pooled = result.per_seed[name], result.pooled[name]
        assert set(per_seed) == {0, 1}
        for metric, m in pooled.items():
            assert m.n_probes == sum(per_seed[s][metric].n_probes for s in (0, 1)) == 24
            assert m.rank1 == pytest.approx(np.mean([per_seed[s][metric].rank1 for s in (0, 1)]))
            assert m.rank1_ci[0] <= m.rank1 <= m.rank1_ci[1]
            assert set(m.per_intensity) == {"2", "4"}
    assert set(result.pooled["tiny, paper-literal"]) == {"hausdorff_normalized"}
    normalized = result.per_seed["tiny, paper-literal"][0]["hausdorff_normalized"]
    assert 0.0 <= normalized.roc[0].min() and normalized.eer <= 1.0


def test_same_suite_same_numbers(suite, result, tmp_path, monkeypatch):
    monkeypatch.setenv("TPRL_CACHE_DIR", str(tmp_path / "fresh-cache"))  # a second computation, not cache hits
    config = load_benchmark_config(suite)
    config = dataclasses.replace(config, runs=config.runs[:1], seeds=(1,))
    again = run_benchmark(config).report()["runs"]["tiny"]
    first = result.report()["runs"]["tiny"]
    assert again["per_seed"]["1"] == first["per_seed"]["1"]
    assert again["studies"]["1"]["cache"]["hits"] == 0    # it was computed again, not read back


def test_written_report(result, tmp_path):
    written = {p.name for p in write_benchmark(result, tmp_path / "out")}
    assert written == {"config.json", "report.md", "report.json", "cmc.png", "roc.png", "det.png",
                       "rank1_breakdown.png"}
    report = json.loads((tmp_path / "out" / "report.json").read_text(), parse_constant=pytest.fail)  # no NaN
    m = report["runs"]["tiny"]["metrics"]["hausdorff"]
    assert {"rank1", "rank1_ci", "vr_far_0.0001", "vr_far_0.0001_ci", "vr_far_0.001", "vr_far_0.001_ci", "vr_ci",
            "vr_far_0.01", "vr_far_0.01_ci", "eer", "per_expression", "per_intensity"} <= set(m)
    # two seeds x 12 probes x 2 other gallery subjects: 48 impostor comparisons, too few for FAR 1% (100)
    assert m["n_impostor_comparisons"] == 48 and m["vr_far_0.01"] is None and m["vr_far_0.01_ci"] is None
    assert report["differences"]["against"]["tiny / hausdorff"]["vr_far_0.0001"] == {"difference": None, "ci": None}
    assert set(report["runs"]["tiny"]["per_seed"]) == {"0", "1"}
    assert report["runs"]["tiny"]["studies"]["0"]["n_gallery"] == 3
    text = (tmp_path / "out" / "report.md").read_text()
    assert "## tiny, paper-literal" in text and "Rank-1 per seed" in text and "Rank-1 per intensity" in text
    assert "| VR@0.01%FAR [95% CI] | VR@0.1%FAR [95% CI] | VR@1%FAR [95% CI] |" in text
    assert "n/a in VR@1%FAR: fewer than 100 impostor comparisons (1/FAR)" in text
    assert "| run / metric | probes | rank-1 | VR@0.01%FAR | VR@0.1%FAR | VR@1%FAR | EER |" in text
    assert report_markdown(report) == text          # the report can be rebuilt from report.json
    table = result.table()
    assert "VR@0.01%FAR [95% CI]" in table and "VR@1%FAR [95% CI]" in table and " n/a" in table
    assert "tiny: n/a in VR@0.1%FAR: fewer than 1,000 impostor comparisons" in table


def test_paired_differences_table_has_every_far():
    cell = {"difference": 0.25, "ci": [0.125, 0.375]}
    report = {"config": {"seeds": [0]}, "tprl_version": "x", "seconds": 1.0, "runs": {},
              "differences": {"reference": "ref", "against": {"run / m": {
                  "rank1": {"difference": -0.5, "ci": [-0.75, 0.25]}, "vr_far_0.0001": {"difference": None, "ci": None},
                  "vr_far_0.001": cell, "vr_far_0.01": cell, "eer": cell, "probes": 12}}}}
    text = report_markdown(report)
    assert ("| run / m | 12 | -0.500 [-0.750, +0.250] | n/a | **+0.250 [+0.125, +0.375]** | "
            "**+0.250 [+0.125, +0.375]** | **+0.250 [+0.125, +0.375]** |") in text
    assert "n/a: a VR at a FAR with fewer than 1/FAR impostor comparisons" in text


def test_cli_prints_the_table(suite, tmp_path, capsys):
    assert main(["benchmark", "--config", str(suite), "--seeds", "0", "--run", "tiny, paper-literal",
                 "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "rank-1 [95% CI]" in out and "tiny, paper-literal" in out and "hausdorff_normalized" in out
    assert "tiny  " not in out                      # the other run was not run
    assert (tmp_path / "out" / "report.json").is_file()


@pytest.mark.parametrize("text, message", [
    ("[benchmark]\nseeds = [0]\n", "at least one run"),
    ("[benchmark]\nseeds = [0, 0]\n[[benchmark.runs]]\nname = 'a'\n", "repeat a seed"),
    ("[benchmark]\nseeds = [0, 1]\n[[benchmark.runs]]\nname = 'a'\nsource = 'bu3dfe'\ndata_dir = '.'\n",
     "read from files"),
    ("[benchmark]\n[[benchmark.runs]]\nname = 'a'\n[[benchmark.runs]]\nname = 'a'\n", "two benchmark runs"),
    ("[benchmark]\n[[benchmark.runs]]\nname = 'a'\npreset = 'nowhere.toml'\n", "does not exist"),
    ("[benchmark]\n[[benchmark.runs]]\nname = 'a'\nlevles = 3\n", "run 'a': unknown study option 'levles'"),
    ("[benchmark]\nsede = 1\n", "unknown benchmark option 'sede'"),
    ("[benchmark]\n[[benchmark.runs]]\nsource = 'synthetic'\n", "has no name"),
    ("[nothing]\n", "no \\[benchmark\\] table"),
    ("[benchmark\n", "not valid TOML"),
])
def test_bad_suites(tmp_path, text, message):
    path = tmp_path / "suite.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_benchmark_config(path)


def test_suite_options_by_flat_key_or_nested_table(tmp_path):
    preset = tmp_path / "preset.toml"
    preset.write_text("[study]\nsubjects = 9\ncurve_trim = 0.1\n[study.descriptor]\nlevels = 8\n")
    path = tmp_path / "suite.toml"
    path.write_text("[benchmark]\n[benchmark.study]\nraw = true\n[benchmark.study.preprocess]\ntarget_vertices = 3000\n"
                    "[[benchmark.runs]]\nname = 'a'\nlines = 12\n"
                    "[[benchmark.runs]]\nname = 'b'\npreset = 'preset.toml'\n[benchmark.runs.descriptor]\nlines = 10\n")
    a, b = (run.study for run in load_benchmark_config(path, overrides={"jobs": 2}).runs)
    assert a.preprocess.target_vertices == b.preprocess.target_vertices == 3000 and a.preprocess.remove_spikes == 6.0
    assert (a.descriptor.levels, a.descriptor.lines, a.jobs) == (20, 12, 2)
    # a preset lends its method options (the nested configs' and the metrics), not its faces
    assert (b.descriptor.levels, b.descriptor.lines, b.match.trim, b.subjects) == (8, 10, 0.1, None)  # the source's own


def test_bad_suite_through_the_cli_writes_nothing(tmp_path, capsys):
    path = tmp_path / "suite.toml"
    path.write_text("[benchmark]\nseeds = [0, 0]\n[[benchmark.runs]]\nname = 'a'\n")
    assert main(["benchmark", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "repeat a seed" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_a_missing_weights_file_stops_the_suite_before_it_starts(tmp_path, capsys, monkeypatch):
    import tprl.benchmark as benchmark

    path = tmp_path / "suite.toml"
    path.write_text("[benchmark]\n[benchmark.study]\nsubjects = 2\nmetrics = ['elastic_radial']\n"
                    "[[benchmark.runs]]\nname = 'uniform'\n"
                    "[[benchmark.runs]]\nname = 'shipped'\nweights = 'builtin'\n"
                    "[[benchmark.runs]]\nname = 'fitted'\nweights = 'no/such/W.npz'\n")
    load_benchmark_config(path)  # a suite names files that may not exist yet
    monkeypatch.setattr(benchmark, "run_study", lambda *a, **k: pytest.fail("a study ran"))
    assert main(["benchmark", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "benchmark run 'fitted': weights file no/such/W.npz does not exist" in err
    assert not (tmp_path / "out").exists()


def test_config_needs_runs_of_the_identification_protocol():
    from tprl.benchmark import BenchmarkRun
    from tprl.study import StudyConfig

    with pytest.raises(ValueError, match="identification protocol"):
        BenchmarkRun("a", StudyConfig())
    with pytest.raises(ValueError, match="seeds must be"):
        BenchmarkConfig((BenchmarkRun("a", StudyConfig(protocol="identification")),), seeds=(-1,))


def test_select_runs(suite):
    config = load_benchmark_config(suite)
    assert [r.name for r in config.select(["tiny, paper-literal"]).runs] == ["tiny, paper-literal"]
    with pytest.raises(ValueError, match="no benchmark run named 'nope'"):
        config.select(["nope"])


def test_paired_differences_to_the_reference(result):
    against = result.differences
    # hausdorff of the same run, and the paper-literal run's metric: the same seeds give the same probes
    assert set(against) == {"tiny / hausdorff", "tiny, paper-literal / hausdorff_normalized"}
    d = against["tiny / hausdorff"]["rank1"]
    pooled = result.pooled["tiny"]
    assert d["difference"] == pytest.approx(pooled["hausdorff"].rank1 - pooled["indexed"].rank1)
    assert d["ci"][0] <= d["difference"] <= d["ci"][1]
    assert "## Paired differences to indexed" in report_markdown(result.report())


def test_reference_must_be_computed(tmp_path):
    path = tmp_path / "suite.toml"
    path.write_text("[benchmark]\nreference = 'baseline_region_icp'\n[[benchmark.runs]]\nname = 'a'\n"
                    "metrics = ['indexed']\n")
    with pytest.raises(ValueError, match="computed by no run"):
        load_benchmark_config(path)


def test_runs_that_skipped_scans_are_paired_on_the_probes_both_kept():
    from tprl.benchmark import _common_probes
    from tprl.evaluation import paired_differences

    gallery = ["0:s1", "0:s2"]
    labels = (["s1_NE0", "s2_NE0"], ["s1_HA4", "s2_HA4", "s1_SU4"])
    # the reference gets s1_SU4 wrong; the other run skipped s2_HA4 and gets both of its probes right
    reference = [dict(D=np.array([[0.1, 0.9, 0.8], [0.8, 0.2, 0.3]]), gallery_subjects=gallery,
                      probe_subjects=["0:s1", "0:s2", "0:s1"], probe_expressions=["HA", "HA", "SU"])]
    other = [dict(D=np.array([[0.1, 0.2], [0.5, 0.6]]), gallery_subjects=gallery,
                  probe_subjects=["0:s1", "0:s1"], probe_expressions=["HA", "SU"])]
    other_labels = (labels[0], ["s1_HA4", "s1_SU4"])
    a, b = _common_probes(other, [other_labels], reference, [labels])
    np.testing.assert_array_equal(b[0]["D"], reference[0]["D"][:, [0, 2]])
    assert b[0]["probe_expressions"] == ["HA", "SU"] and b[0]["probe_subjects"] == ["0:s1", "0:s1"]
    assert a[0] is not other[0] and np.array_equal(a[0]["D"], other[0]["D"])
    # on the shared probes: 2/2 right against 1/2
    assert paired_differences(a, b, n_resamples=50)["rank1"]["difference"] == pytest.approx(0.5)
    # another gallery, or labels that name two scans, cannot be paired
    assert _common_probes(other, [(["s1_NE0", "s3_NE0"], other_labels[1])], reference, [labels]) is None
    assert _common_probes(other, [(labels[0], ["s1_HA4", "s1_HA4"])], reference, [labels]) is None
