"""Only bad input is reported as bad input: a bug keeps its traceback and is never skipped."""

from __future__ import annotations

import pytest

import tprl.cli.face
from tprl.cli import main
from tprl.data.scan import FaceDataset, ScanInfo
from tprl.errors import ConfigError, ConfigTypeError, LandmarkError, TprlError
from tprl.preprocess import PreprocessConfig
from tprl.study import StudyConfig, each_scan

INFOS = [ScanInfo(f"F{k:04d}", "NE", 0, f"F{k:04d}_NE00.wrl") for k in range(1, 5)]


def _dataset():
    return FaceDataset(INFOS, loader=lambda info: info.key)


def _compare_raising(monkeypatch, error):
    def run(args):
        raise error

    monkeypatch.setattr(tprl.cli.face, "_run_compare", run)
    return main(["compare", "a.npz", "b.npz"])


@pytest.mark.parametrize("error", [LandmarkError("x.bnd: nose_tip is 1000 mm from the surface"),
                                   ConfigError("levels must be at least 2, got 1"),
                                   FileNotFoundError(2, "No such file or directory", "a.npz")])
def test_bad_input_is_one_line_and_status_2(monkeypatch, capsys, error):
    assert _compare_raising(monkeypatch, error) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tprl: error: ") and "Traceback" not in err


@pytest.mark.parametrize("error", [ValueError("operands could not be broadcast"), TypeError("'NoneType'"),
                                   KeyError("nose_tip"), IndexError("index 7 is out of bounds")])
def test_a_bug_keeps_its_traceback_and_status_1(monkeypatch, capsys, error):
    assert _compare_raising(monkeypatch, error) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and type(error).__name__ in err
    assert "this is a bug in tprl" in err and "tprl: error:" not in err


@pytest.mark.parametrize("jobs", [1, 2])
def test_skip_bad_skips_bad_input(jobs):
    def work(key, index):
        if index == 2:
            raise LandmarkError(f"{key}: no nose tip")
        return key

    infos, results, skipped = each_scan(_dataset(), work, skip_bad=True, jobs=jobs)
    assert results == ["F0001_NE00", "F0002_NE00", "F0004_NE00"]
    assert skipped == [("F0003_NE00", "F0003_NE00: no nose tip")]


@pytest.mark.parametrize("jobs", [1, 2])
def test_skip_bad_never_skips_a_bug(jobs):
    def work(key, index):
        if index == 2:
            raise ValueError("operands could not be broadcast together")
        return key

    with pytest.raises(ValueError, match="operands could not be broadcast") as raised:
        each_scan(_dataset(), work, skip_bad=True, jobs=jobs)
    assert not isinstance(raised.value, TprlError)


def test_without_skip_bad_bad_input_names_the_scan():
    def work(key, index):
        raise LandmarkError("no nose tip")

    with pytest.raises(TprlError, match=r"F0001_NE00 \(F0001_NE00.wrl\): no nose tip"):
        each_scan(_dataset(), work, skip_bad=False)


@pytest.mark.parametrize("build, kind", [
    (lambda: PreprocessConfig(target_vertices=0), ConfigError),
    (lambda: PreprocessConfig(remesh="yes"), ConfigError),
    (lambda: StudyConfig.from_options(levels=0), ConfigError),
    (lambda: StudyConfig.from_options(no_such_option=3), ConfigError),
    (lambda: StudyConfig.from_options(source="nowhere"), ConfigError),
])
def test_a_bad_option_value_is_bad_input(build, kind):
    with pytest.raises(kind) as raised:
        build()
    assert isinstance(raised.value, TprlError)


def test_a_config_value_of_the_wrong_type_is_also_a_type_error():
    from tprl.data.artifacts import Artifacts

    with pytest.raises(TypeError) as raised:
        Artifacts(holes="three")
    assert isinstance(raised.value, ConfigTypeError)


def test_a_wrong_config_object_is_a_programming_error():
    with pytest.raises(TypeError) as raised:
        StudyConfig(descriptor={"levels": 8})
    assert not isinstance(raised.value, TprlError)


@pytest.mark.parametrize("toml, command", [
    ('[benchmark]\nruns = 3\n', "benchmark"),
    ('[benchmark]\nseeds = 3\nruns = [{name = "a"}]\n', "benchmark"),
    ('[benchmark]\nruns = [{name = "a", metrics = 3}]\n', "benchmark"),
    ('[study]\nexpressions = 3\n', "study"),
    ('[study]\ncache_dir = 5\n', "study"),
    ('[study]\nfusion_weights = "a,b"\n', "study"),
    ('[study]\nweights = "upper"\n', "study"),
])
def test_bad_config_files_are_bad_input(tmp_path, capsys, toml, command):
    config = tmp_path / "config.toml"
    config.write_text(toml)
    assert main([command, "--config", str(config), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tprl: error: ") and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_bad_grid_flag_is_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["ablate", "--levels-grid", "x", "--out", str(tmp_path / "out")])
    assert stop.value.code == 2
    assert "expected comma-separated integers, got 'x'" in capsys.readouterr().err
