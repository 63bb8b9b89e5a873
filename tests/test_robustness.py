"""Robustness: surface displacements of landmarks, point displacement, the experiment, its report and command."""

from __future__ import annotations

import argparse
import dataclasses
import json

import igl
import numpy as np
import pytest

from tprl import surfaces
from tprl.descriptor import describe
from tprl.errors import LandmarkError, TprlError
from tprl.mesh import FaceMesh
from tprl.preprocess import PreprocessConfig
from tprl.robustness import (
    REPRESENTATIONS,
    RobustnessConfig,
    displace_on_surface,
    point_displacement,
    run_robustness,
    write_robustness,
)
from tprl.cli.robustness import add_commands as add_robustness_command
from tprl.cli.robustness import robustness_config
from tprl.study import StudyConfig

SMALL_STUDY = StudyConfig.from_options(subjects=2, expressions=("NE", "HA"), target_vertices=2000, levels=6,
                                       lines=10, baselines=False)
SMALL = RobustnessConfig(study=SMALL_STUDY, sigmas=(0, 1, 3), noise_sigmas=(0, 0.5), resolutions=(1500, 2000),
                         trials=2)
TINY = RobustnessConfig(study=dataclasses.replace(SMALL_STUDY, subjects=1, expressions=("NE",),
                                                  preprocess=PreprocessConfig(target_vertices=1500)),
                        sigmas=(0, 2), noise_sigmas=(0.3,), resolutions=(), trials=1, retrieval=False)


def _coarse_faces(subjects, expressions):
    """Synthetic faces on a 4 mm lattice (about 2,000 vertices): quick to remesh."""
    from tprl.data.synthetic import synthetic_population

    return synthetic_population(subjects, resolution=4.0).select(subjects=subjects, expressions=expressions,
                                                                 intensities=[4])


@pytest.fixture(scope="module")
def result():
    return run_robustness(SMALL, dataset=_coarse_faces(2, ["NE", "HA"]))


@pytest.fixture(scope="module")
def flat():
    V, F = surfaces.flat_disk(50.0, n_vertices=3000, seed=4)
    return FaceMesh(V, F, name="disk")


def test_zero_sigma_returns_the_point_itself(dome_face):
    p = dome_face.landmarks["nose_tip"]
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(displace_on_surface(dome_face, p, 0.0, rng), p)
    # the draws do not depend on sigma: both generators are at the same state afterwards
    other = np.random.default_rng(1)
    displace_on_surface(dome_face, p, 3.0, other)
    assert rng.standard_normal() == other.standard_normal()


def test_displaced_points_stay_on_a_plane_and_move_by_a_2d_gaussian(flat):
    sigma = 2.0
    points = np.zeros((4000, 3))
    moved = displace_on_surface(flat, points, sigma, np.random.default_rng(5))
    assert moved.shape == (4000, 3)
    d2 = igl.point_mesh_squared_distance(moved, flat.V, flat.F)[0]
    assert np.sqrt(d2).max() < 1e-6 and np.abs(moved[:, 2]).max() < 1e-9
    offset = np.linalg.norm(moved, axis=1)
    assert abs(offset.mean() / (sigma * np.sqrt(np.pi / 2)) - 1) < 0.1
    # isotropic: no preferred direction, unit variance per direction
    assert abs(moved[:, 0].mean()) < 0.15 and abs(moved[:, 1].std() / sigma - 1) < 0.1


def test_displaced_landmarks_stay_on_a_curved_surface(dome_face):
    marks = dome_face.landmark_points()
    moved = displace_on_surface(dome_face, marks, 4.0, np.random.default_rng(2))
    d = np.sqrt(igl.point_mesh_squared_distance(moved, dome_face.V, dome_face.F)[0])
    assert d.max() < 1e-6
    assert 0 < np.linalg.norm(moved - marks, axis=1).mean() < 4.0 * 4


def test_displace_rejects_bad_input(flat):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="sigma must be a finite number of mm >= 0, got -1"):
        displace_on_surface(flat, [0.0, 0.0, 0.0], -1.0, rng)
    with pytest.raises(ValueError, match="sigma"):
        displace_on_surface(flat, [0.0, 0.0, 0.0], float("nan"), rng)
    with pytest.raises(ValueError, match=r"shape \(3,\) or \(k, 3\), got \(2,\)"):
        displace_on_surface(flat, [0.0, 0.0], 1.0, rng)
    with pytest.raises(LandmarkError, match="from the surface"):
        displace_on_surface(flat, [0.0, 0.0, 40.0], 1.0, rng)
    with pytest.raises(TypeError, match="Generator"):
        displace_on_surface(flat, [0.0, 0.0, 0.0], 1.0, 7)


def test_point_displacement_of_a_translated_descriptor(dome_face):
    d = describe(dome_face, levels=5, lines=8)
    assert point_displacement(d, d).mean == 0.0
    t = np.array([0.3, -0.4, 1.2])
    moved = dataclasses.replace(d, points=d.points + t, center=d.center + t)
    shift = point_displacement(d, moved)
    assert shift.mean == pytest.approx(1.3) and shift.max == pytest.approx(1.3)
    assert shift.center == pytest.approx(1.3) and shift.axis_tilt == pytest.approx(0.0, abs=1e-6)
    assert shift.present == 1.0
    with pytest.raises(ValueError, match="different shapes"):
        point_displacement(d, describe(dome_face, levels=4, lines=8))


def test_no_perturbation_moves_nothing(result):
    top = SMALL.resolutions[-1]
    for rep in REPRESENTATIONS:
        for setting, value in (("landmarks", 0.0), ("noise", 0.0), ("resolution", top)):
            d = result.displacement(setting, value, rep)
            assert d.mean == 0.0 and d.max == 0.0 and d.present == 1.0 and d.failures == 0
            assert d.samples.shape == (4, 1 if setting == "resolution" else 2)
    assert result.landmark_shift[0.0] == 0.0


def test_displacement_grows_with_sigma(result):
    for rep in REPRESENTATIONS:
        means = [result.displacement("landmarks", s, rep).mean for s in SMALL.sigmas]
        assert means[0] < means[1] < means[2], (rep, means)
        assert result.displacement("noise", 0.5, rep).mean > 0
        assert result.displacement("resolution", 1500, rep).mean > 0
    shifts = [result.landmark_shift[s] for s in SMALL.sigmas]
    assert shifts[0] < shifts[1] < shifts[2]


def test_retrieval_is_measured_for_every_setting(result):
    assert len(result.retrieval) == 2 * (3 + 2 + 2)
    for effect in result.retrieval:
        assert effect.error is None
        assert effect.measures["retrieval_queries"] == 2 and 0 <= effect.measures["rank1"] <= 1
    clean = result.retrieval_effect("landmarks", 0.0, "three_polar").measures
    assert result.retrieval_effect("noise", 0.0, "three_polar").measures == clean
    assert result.retrieval_effect("resolution", 2000, "three_polar").measures == clean
    assert "landmark sigma" in result.table() and "unipolar" in result.table()


def test_same_seed_same_numbers():
    faces = _coarse_faces(1, ["NE"])
    a, b = run_robustness(TINY, dataset=faces), run_robustness(TINY, dataset=faces)
    da, db = a.to_dict(), b.to_dict()
    da.pop("seconds"), db.pop("seconds")
    assert da == db
    c = run_robustness(dataclasses.replace(TINY, seed=1), dataset=faces)
    assert c.displacement("landmarks", 2.0, "three_polar").mean != a.displacement("landmarks", 2.0, "three_polar").mean


def test_write_robustness_files(result, tmp_path):
    written = write_robustness(result, tmp_path / "out")
    assert {p.name for p in written} == {"config.json", "robustness.json", "robustness.md", "robustness.png"}
    report = json.loads((tmp_path / "out" / "robustness.json").read_text())
    assert report["config"]["sigmas"] == [0.0, 1.0, 3.0] and report["config"]["study"]["subjects"] == 2
    assert len(report["displacements"]) == 14 and len(report["scans"]) == 4
    assert json.loads((tmp_path / "out" / "config.json").read_text()) == report["config"]
    assert "## Mesh noise" in (tmp_path / "out" / "robustness.md").read_text()
    assert not list((tmp_path / "out").glob(".partial*"))
    from PIL import Image

    image = np.asarray(Image.open(tmp_path / "out" / "robustness.png").convert("L"), dtype=float)
    assert min(image.shape) > 300 and image.std() > 10


def test_interrupted_write_leaves_no_report(result, tmp_path, monkeypatch):
    import tprl.viz

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(tprl.viz, "plot_robustness", broken)
    with pytest.raises(RuntimeError):
        write_robustness(result, tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []


@pytest.mark.parametrize("options, message", [
    ({"sigmas": (0, -1)}, r"sigmas must hold finite numbers of mm >= 0, got -1"),
    ({"sigmas": ()}, "sigmas must hold at least one"),
    ({"sigmas": (1, 1)}, "sigmas repeats the value 1.0"),
    ({"noise_sigmas": (float("inf"),)}, "noise_sigmas must hold finite"),
    ({"trials": 0}, "trials must be a positive integer, got 0"),
    ({"seed": -2}, "seed must be an integer >= 0, got -2"),
    ({"resolutions": (50,)}, "resolutions must hold finite vertex counts >= 100, got 50"),
    ({"resolutions": (2000.5,)}, "resolutions must hold integers"),
])
def test_bad_config_values(options, message):
    with pytest.raises(ValueError, match=message):
        RobustnessConfig(**options)


def test_config_from_dict_round_trip_and_unknown_option():
    config = RobustnessConfig.from_dict({"sigmas": "5,0,2", "trials": 2, "study": {"subjects": 3}})
    assert config.sigmas == (0.0, 2.0, 5.0) and config.study.subjects == 3 and not config.study.baselines
    assert RobustnessConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="unknown robustness option 'sigma'"):
        RobustnessConfig.from_dict({"sigma": [1]})


def test_retrieval_needs_a_neutral_query_with_a_match():
    with pytest.raises(TprlError, match="retrieval needs a neutral scan"):
        run_robustness(dataclasses.replace(TINY, retrieval=True), dataset=_coarse_faces(1, ["NE"]))


def _parser():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command", required=True)
    add_robustness_command(sub)
    return p


def test_command_writes_the_report_and_prints_the_table(tmp_path, capsys):
    config = tmp_path / "r.toml"
    config.write_text("[robustness]\nsigmas = [0, 5]\ntrials = 3\n[study]\nlevels = 5\nlines = 8\n")
    args = _parser().parse_args(["robustness", "--out", str(tmp_path / "out"), "--config", str(config),
                                 "--subjects", "1", "--expressions", "NE", "--target-vertices", "2000",
                                 "--sigmas", "0,2", "--noise-sigmas", "0.3", "--resolutions", "", "--trials", "1",
                                 "--no-retrieval"])
    assert args.run(args) == 0
    printed = capsys.readouterr().out
    assert "robustness of 1 scans" in printed and "landmark sigma" in printed and "2 mm" in printed
    saved = json.loads((tmp_path / "out" / "config.json").read_text())
    assert saved["sigmas"] == [0.0, 2.0] and saved["trials"] == 1 and saved["study"]["descriptor"]["levels"] == 5
    assert saved["resolutions"] == [] and saved["retrieval"] is False


def test_quick_flag_and_overrides(tmp_path):
    args = _parser().parse_args(["robustness", "--out", str(tmp_path), "--quick", "--trials", "2"])
    config = robustness_config(args)
    assert config.study.subjects == 2 and config.study.preprocess.target_vertices == 3000 and config.trials == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("[robustness\n")
    args = _parser().parse_args(["robustness", "--out", str(tmp_path), "--config", str(bad)])
    with pytest.raises(ValueError, match="not valid TOML"):
        robustness_config(args)


def test_a_perturbed_face_that_cannot_be_described_is_recorded(monkeypatch, tmp_path):
    import tprl.robustness

    real, first = tprl.robustness.describe, {}

    def fails_on_noise(mesh, config):
        if not np.array_equal(mesh.V, first.setdefault("V", mesh.V)):
            raise TprlError("a level curve left the mesh")
        return real(mesh, config)

    monkeypatch.setattr(tprl.robustness, "describe", fails_on_noise)
    result = run_robustness(TINY, dataset=_coarse_faces(1, ["NE"]))
    noisy = result.displacement("noise", 0.3, "three_polar")
    assert noisy.failures == 1 and noisy.n == 0 and np.isnan(noisy.mean)
    assert [f["reason"] for f in result.failures] == ["a level curve left the mesh"] * 2
    assert result.displacement("landmarks", 2.0, "unipolar").failures == 0
    json.dumps(result.to_dict(), allow_nan=False)
    assert "n/a" in result.table()
    write_robustness(result, tmp_path)
    assert "could not be described" in (tmp_path / "robustness.md").read_text()
