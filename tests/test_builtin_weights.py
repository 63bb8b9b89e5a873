"""The curve weights shipped with the package (``--weights builtin``): their file, its provenance, and a refit.

The shipped file (``tprl/data/weights/builtin.npz``) is made by ``make builtin-weights``, the README's
``tprl fit-weights`` command on 30 built-in subjects of seed 100 (about 6 min). The refit here runs the command
the file records on a small population (2 subjects, 2 expressions, 3,000 vertices) through the same code path, the
command line, and checks that it writes a file of the same format.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

import tprl
from tprl.cli import main
from tprl.config.matching import FUSABLE
from tprl.descriptor import DescriptorConfig, describe
from tprl.errors import TprlError
from tprl.matching import (ELASTIC_REVISION, MatchConfig, builtin_weights, builtin_weights_path, fuse_matrices,
                           load_weights, match_matrix, resolve_weights)
from tprl.preprocess import preprocess
from tprl.study import StudyConfig, load_source

ROOT = Path(__file__).resolve().parents[1]
#: The command the shipped file was made with: the README's and the Makefile's (make builtin-weights).
COMMAND = ("tprl fit-weights --source synthetic --seed 100 --subjects 30 --expressions NE,AN,DI,FE,HA,SA,SU "
           "--intensity 2,4 --jobs 2 --out tprl/data/weights/builtin.npz")
#: What the refit changes in the recorded command: a small population, quickly described, in a fresh cache.
SMALL = {"--subjects": "2", "--expressions": "NE,HA", "--jobs": "1"}


def _metadata(path) -> dict:
    with np.load(path, allow_pickle=False) as data:
        return json.loads(str(data["metadata"]))


def _arrays(path) -> dict:
    with np.load(path, allow_pickle=False) as data:
        return {k: (data[k].shape, data[k].dtype.kind) for k in data.files if k != "metadata"}


def _with_options(command: str, changes: dict, extra: list) -> list:
    """The arguments of ``command`` (after ``tprl``) with the values of ``changes`` replaced, and ``extra`` added."""
    argv = shlex.split(command)[1:]
    for flag, value in changes.items():
        argv[argv.index(flag) + 1] = value
    return argv + extra


def test_the_shipped_file_is_package_data():
    path = builtin_weights_path()
    assert path.is_file() and path.relative_to(Path(tprl.__file__).parent) == Path("data/weights/builtin.npz")
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'^"tprl\.data" = \["weights/\*\.npz"\]$', pyproject, re.M), "not in the package data"


def test_the_shipped_weights_record_the_command_that_made_them():
    w = builtin_weights()
    info = w.meta
    assert info["command"] == COMMAND
    # the README gives it, and the Makefile's target runs it
    assert COMMAND.replace("tprl fit-weights ", "") in " ".join((ROOT / "README.md").read_text().replace("\\\n", "")
                                                                .split())
    makefile = (ROOT / "Makefile").read_text()
    train = re.search(r"^TRAIN := (.*)$", makefile, re.M).group(1)
    target = re.search(r"^builtin-weights:.*\n\t(.*)$", makefile, re.M).group(1)
    assert target.replace("$(AVX2_KERNELS) ", "").replace("$(VENV)/bin/tprl", "tprl").replace("$(TRAIN)", train) \
        == COMMAND
    assert re.fullmatch(r"\d+\.\d+(\.\d+)?\S*", info["tprl_version"])
    # the population the command names, every scan of it described
    assert (info["kind"], info["source"], info["seed"], info["n_subjects"]) == ("fitted", "synthetic", 100, 30)
    assert info["n_scans"] == 30 * (1 + 6 * 2) and info["skipped"] == []
    assert info["expressions"] == ["NE", "AN", "DI", "FE", "HA", "SA", "SU"] and info["intensity"] == [2, 4]


def test_the_shipped_weights_match_this_version_of_the_matchers():
    """Stale weights fail here: fit them again (make builtin-weights) when the curves or their distances change."""
    info = builtin_weights().meta
    assert info["elastic_revision"] == {k: v for k, v in ELASTIC_REVISION.items()}
    assert MatchConfig.from_dict(info["match"]) == MatchConfig()
    assert DescriptorConfig.from_dict(info["study"]["descriptor"]) == DescriptorConfig()
    assert StudyConfig.from_dict(info["study"]).preprocess == StudyConfig().preprocess


def test_the_shipped_weights_load_with_their_arrays():
    w = builtin_weights()
    K, M = DescriptorConfig().levels, DescriptorConfig().lines
    assert w.radial.shape == (M,) and w.levels.shape == (K,) and w.cells.shape == (K, M)
    for a in (w.radial, w.levels, w.cells):
        assert a.dtype == np.float64 and np.isfinite(a).all() and (a >= 0).all()
        assert a.mean() == pytest.approx(1.0)
    assert set(w.impostor) == set(FUSABLE)
    assert all(np.isfinite(s).all() and s[1] > 0 for s in w.impostor.values())
    assert resolve_weights("builtin", K, M).meta["path"] == str(builtin_weights_path())
    with pytest.raises(TprlError, match=r"builtin\.npz: weights for 20 levels x 36 radial curves, but the "
                                         r"descriptors have 8 x 12"):
        resolve_weights("builtin", 8, 12)


def test_the_recorded_command_on_a_small_population_writes_a_file_of_the_same_format(tmp_path, capsys):
    shipped = builtin_weights_path()
    out = tmp_path / "W.npz"
    argv = _with_options(_metadata(shipped)["meta"]["command"], {**SMALL, "--out": str(out)},
                         ["--target-vertices", "3000", "--cache-dir", str(tmp_path / "cache")])
    assert main(argv) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    mine_arrays, shipped_arrays = _arrays(out), _arrays(shipped)
    learned = {k for k in mine_arrays if k.startswith("fusion_")}
    assert learned == {"fusion_coef", "fusion_intercept", "fusion_mean", "fusion_std", "fusion_median"}
    if not learned & set(shipped_arrays):
        # the shipped file predates the learned fusion (until make builtin-weights fits it again): the rest agrees
        mine_arrays = {k: v for k, v in mine_arrays.items() if k not in learned}
    assert mine_arrays == shipped_arrays
    mine, theirs = _metadata(out), _metadata(shipped)
    assert mine["format"] == theirs["format"] and set(mine["impostor"]) == set(theirs["impostor"])
    assert set(mine) - set(theirs) <= {"fusion"}
    assert set(mine["meta"]) == set(theirs["meta"])
    assert mine["meta"]["command"] == shlex.join(["tprl", *argv])
    assert mine["meta"]["tprl_version"] == tprl.__version__
    same = ("kind", "source", "seed", "intensity", "protocol", "levels", "lines", "match", "elastic_revision")
    assert {k: mine["meta"][k] for k in same} == {k: theirs["meta"][k] for k in same}
    assert (mine["meta"]["n_subjects"], mine["meta"]["n_scans"]) == (2, 2 * (1 + 1 * 2))
    load_weights(out)


def test_weights_files_without_provenance_still_load(tmp_path):
    """Files fitted before the command and the version were recorded."""
    w = builtin_weights()
    old = {k: v for k, v in w.meta.items() if k not in ("command", "tprl_version", "elastic_revision", "study",
                                                          "path")}
    type(w)(w.radial, w.levels, w.cells, w.impostor, old).save(tmp_path / "old.npz")
    back = load_weights(tmp_path / "old.npz")
    np.testing.assert_array_equal(back.cells, w.cells)
    assert "command" not in back.meta and back.impostor == w.impostor


# --------------------------------------------------------------------------- using them

@pytest.fixture(scope="module")
def two_faces(tmp_path_factory):
    """Two built-in faces (seed 0, not the weights' seed 100), described at the default K = 20, M = 36."""
    data = load_source(StudyConfig(subjects=1, expressions=("NE", "HA")))
    folder = tmp_path_factory.mktemp("faces")
    paths = []
    for i in range(2):
        d = describe(preprocess(data[i].mesh, target_vertices=3000).mesh)
        paths.append(folder / f"{i}.npz")
        d.save(paths[-1])
    return paths


def test_compare_fusion_needs_no_other_argument(two_faces, capsys):
    a, b = (tprl.load_descriptor(p) for p in two_faces)
    assert main(["compare", *map(str, two_faces), "--metric", "fusion"]) == 0
    printed = float(capsys.readouterr().out)
    w = builtin_weights()
    components = {m: match_matrix(m, [a], [b], weights=w) for m in MatchConfig().fusion}
    expected = fuse_matrices(components, MatchConfig(), w)[0, 0]
    assert printed == pytest.approx(expected, rel=1e-5)
    assert tprl.compare(a, b, "fusion") == tprl.compare(a, b, "fusion", weights="builtin") == pytest.approx(expected)
    # the other matchers keep uniform weights by default
    assert tprl.compare(a, b, "elastic_radial") == tprl.compare(a, b, "elastic_radial", weights="uniform")
    assert main(["compare", *map(str, two_faces), "--metric", "elastic_radial", "--weights", "builtin"]) == 0
    assert float(capsys.readouterr().out) == pytest.approx(tprl.compare(a, b, "elastic_radial", weights=w), rel=1e-5)


def test_a_study_names_the_builtin_weights(tmp_path, capsys):
    argv = ["study", "--subjects", "2", "--expressions", "NE,HA", "--target-vertices", "3000",
            "--metrics", "indexed,elastic_radial,fusion", "--weights", "builtin", "--cache-dir", str(tmp_path / "c"),
            "--out", str(tmp_path / "s")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert re.search(r"^fusion\s+\d+/\d+", out, re.M)
    report = json.loads((tmp_path / "s" / "report.json").read_text())
    assert any("fitted on synthetic (seed 100, 30 subjects" in n and "builtin.npz" in n for n in report["notes"])
    assert any("impostor mean and standard deviation on the training population" in n for n in report["notes"])


def test_make_study_computes_the_curve_matchers_with_them_on_other_faces():
    import tomllib

    path = ROOT / "experiments" / "configs" / "study_synthetic.toml"
    config = StudyConfig.from_dict(tomllib.loads(path.read_text())["study"])
    metrics = config.metric_names()
    assert metrics[0] == "hausdorff" and {"indexed", "baseline_mesh_icp", "baseline_radial"} <= set(metrics)
    assert {"elastic_radial", "elastic_levels", "fusion"} <= set(metrics)
    w = builtin_weights()
    assert config.weights == "builtin" and config.source == w.meta["source"] and config.seed != w.meta["seed"]
    assert (config.descriptor.levels, config.descriptor.lines) == w.shape
