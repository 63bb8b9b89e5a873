"""The ablation: a small grid end to end, its outputs, and bad options."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tprl.ablation import AblationConfig, run_ablation, write_ablation
from tprl.cli import main
from tprl.study import StudyConfig

SMALL_STUDY = StudyConfig.from_options(subjects=2, expressions=("NE", "HA", "SU"), target_vertices=3000, levels=8,
                                       lines=12, baselines=False)


@pytest.fixture(scope="module")
def small_ablation():
    config = AblationConfig(study=SMALL_STUDY, levels_grid=(4, 8), lines_grid=(6, 12), geodesics=("heat",),
                            alphas=("boundary", 60.0))
    return run_ablation(config)


def test_grid_and_factors(small_ablation):
    r = small_ablation
    assert r.grid.shape == (2, 2) and np.all((0 <= r.grid) & (r.grid <= 1))
    cells = {(c["levels"], c["lines"]) for c in r.grid_measures}
    assert cells == {(4, 6), (4, 12), (8, 6), (8, 12)}
    factors = [(row["factor"], row["value"]) for row in r.factors]
    assert factors == [("reference", "nose"), ("reference", "eyes"), ("reference", "three"), ("reference", "five"),
                       ("geodesic", "heat"), ("extract", "exact"), ("extract", "band"),
                       ("alpha", "boundary"), ("alpha", 60.0)]
    # the base setting appears once per factor and must give the same numbers each time
    base = [row for row in r.factors if row["value"] in ("three", "heat", "exact", "boundary")]
    assert all(row["precision"] == base[0]["precision"] and row["map"] == base[0]["map"] for row in base)
    # and the grid cell at the base (K=8, M=12) matches it too
    cell = next(c for c in r.grid_measures if (c["levels"], c["lines"]) == (8, 12))
    assert cell["map"] == base[0]["map"]


def test_write_ablation(small_ablation, tmp_path):
    written = write_ablation(small_ablation, tmp_path)
    assert {p.name for p in written} == {"config.json", "ablation_grid.png", "ablation.md", "ablation.json"}
    report = json.loads((tmp_path / "ablation.json").read_text())
    assert report["levels"] == [4, 8] and len(report["grid_accuracy"]) == 2
    assert "| K \\ M |" in (tmp_path / "ablation.md").read_text()


def test_config_round_trip_and_bad_values():
    c = AblationConfig(study=SMALL_STUDY)
    assert AblationConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    with pytest.raises(ValueError, match="unknown reference set 'four'"):
        AblationConfig(reference_sets=("four",))
    with pytest.raises(ValueError, match="levels_grid must hold positive integers"):
        AblationConfig(levels_grid=(0, 5))
    with pytest.raises(ValueError, match="unknown geodesic method 'fmm'"):
        AblationConfig(geodesics=("fmm",))
    with pytest.raises(ValueError, match="unknown ablation option 'colour'"):
        AblationConfig.from_dict({"colour": 1})


def test_cli_ablate(tmp_path, capsys):
    out = tmp_path / "abl"
    assert main(["ablate", "--subjects", "2", "--expressions", "NE,HA", "--target-vertices", "3000",
                 "--levels", "6", "--lines", "8", "--levels-grid", "6", "--lines-grid", "8",
                 "--reference-sets", "three", "--geodesics", "heat", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "accuracy over K" in printed and "reference" in printed
    assert (out / "ablation.json").is_file()


def test_each_face_is_refined_and_factorized_once_for_every_reference_set(monkeypatch):
    import tprl.geodesics as geodesics
    from tprl.ablation import REFERENCE_SETS, _Faces
    from tprl.geodesics import GeodesicSolver
    from tprl.study import no_progress

    study = StudyConfig.from_options(subjects=1, expressions=("NE", "HA"), target_vertices=3000, baselines=False)
    faces = _Faces(AblationConfig(study=study), no_progress)
    assert faces.inserted == ("nose_tip", "right_eye_outer", "left_eye_outer", "right_eye_inner", "left_eye_inner")
    factorize, calls = geodesics._HeatFactorization.of, []
    monkeypatch.setattr(geodesics._HeatFactorization, "of", lambda *args: calls.append(1) or factorize(*args))
    U = {name: faces.potentials(0, "heat", names) for name, names in REFERENCE_SETS.items()}
    faces.potentials(1, "heat", REFERENCE_SETS["three"])
    assert len(calls) == 2  # one per face, for all four sets
    mesh = faces.meshes[0]
    five = GeodesicSolver(mesh.V, mesh.F, points=mesh.landmark_points(faces.inserted))
    np.testing.assert_array_equal(U["three"], five.distances(mesh.landmark_points(REFERENCE_SETS["three"])))
    np.testing.assert_array_equal(U["nose"][0], U["three"][2])


def test_the_potentials_follow_the_studys_heat_time_factor():
    from tprl.ablation import REFERENCE_SETS, _Faces
    from tprl.geodesics import GeodesicSolver
    from tprl.study import no_progress

    study = StudyConfig.from_options(subjects=1, expressions=("NE",), target_vertices=3000, baselines=False,
                                     heat_time_factor=4.0)
    faces = _Faces(AblationConfig(study=study), no_progress)
    mesh, names = faces.meshes[0], REFERENCE_SETS["three"]
    P = mesh.landmark_points(faces.inserted)
    wide = GeodesicSolver(mesh.V, mesh.F, heat_time_factor=4.0, points=P).distances(mesh.landmark_points(names))
    narrow = GeodesicSolver(mesh.V, mesh.F, points=P).distances(mesh.landmark_points(names))
    U = faces.potentials(0, "heat", names)
    np.testing.assert_array_equal(U, wide)
    assert np.abs(U - narrow).max() > 0.1  # the factor matters: it was ignored (always 1)
