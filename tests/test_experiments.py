"""The shipped experiment configs parse into valid configurations."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from tprl.ablation import AblationConfig
from tprl.benchmark import load_benchmark_config
from tprl.study import StudyConfig

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "experiments" / "configs").glob("*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_config_parses(path):
    data = tomllib.loads(path.read_text())
    assert data, f"{path.name} is empty"
    if "study" in data:
        StudyConfig.from_dict(data["study"])
    if "ablation" in data:
        AblationConfig.from_dict(data["ablation"])
    if "benchmark" in data:
        load_benchmark_config(path)
    known = {"study", "ablation", "robustness", "benchmark"}
    assert set(data) <= known, f"{path.name}: unknown tables {set(data) - known}"
