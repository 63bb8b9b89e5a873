"""The Surrey Face Model population, and the synthetic population's realism measured against it."""

from __future__ import annotations

import sys

import igl
import numpy as np
import pytest

from tprl.data.artifacts import Artifacts
from tprl.data.population import EXPRESSION_CODES, face_statistics
from tprl.data.sfm import (
    BLENDSHAPES_FILE,
    LANDMARK_VERTICES,
    LANDMARKS_FILE,
    SFM_ENV,
    SHAPE_FILE,
    annotation_vertices,
    comparable_region,
    load_sfm,
    sfm_population,
)
from tprl.data.synthetic import synthetic_population
from tprl.errors import TprlError

try:
    import eos  # noqa: F401
    HAVE_EOS = True
except ImportError:  # pragma: no cover - eos-py is the optional extra tprl[sfm]
    HAVE_EOS = False

needs_eos = pytest.mark.skipif(not HAVE_EOS, reason="eos-py is not installed (pip install 'tprl[sfm]')")


@pytest.fixture(scope="module")
def model(sfm_dir):
    if not HAVE_EOS:
        pytest.skip("eos-py is not installed (pip install 'tprl[sfm]')")
    return load_sfm(sfm_dir)


@pytest.fixture(scope="module")
def population(sfm_dir, model):
    return sfm_population(3, sfm_dir=sfm_dir, seed=4)


def _fake_folder(tmp_path, files=(SHAPE_FILE, BLENDSHAPES_FILE, LANDMARKS_FILE)):
    for name in files:
        (tmp_path / name).write_bytes(b"not a model")
    return tmp_path


# --- the model as eos reads it --------------------------------------------------------------------------

@pytest.mark.sfm
def test_model_arrays(model):
    assert model.mean.shape == (3448, 3) and model.basis.shape == (3 * 3448, 63)
    assert model.F.shape == (6736, 3) and model.F.dtype == np.int64
    assert set(model.blendshapes) == set(EXPRESSION_CODES)
    assert model.ibug[37] == 177 and model.ibug[46] == 610 and model.ibug[31] == 114


@pytest.mark.sfm
def test_shape_matches_eos_draw_sample(sfm_dir, model, rng):
    import eos

    alpha = rng.standard_normal(63)
    expected = np.asarray(eos.morphablemodel.load_model(str(sfm_dir / SHAPE_FILE)).get_shape_model()
                          .draw_sample(alpha.tolist()), dtype=np.float64).reshape(-1, 3)
    np.testing.assert_allclose(model.shape(alpha), expected, atol=1e-3)


@pytest.mark.sfm
def test_model_is_in_millimetres_and_in_tprl_convention(model):
    V = model.mean
    right, left, tip = (V[LANDMARK_VERTICES[n]] for n in ("right_eye_outer", "left_eye_outer", "nose_tip"))
    assert right[0] < 0 < left[0]
    assert 80 < np.linalg.norm(left - right) < 110  # outer canthal width in mm
    assert right[1] > tip[1] and V[:, 1].max() > 80 > 0 > -60 > V[:, 1].min()  # y up
    assert tip[2] > V[:, 2].max() - 0.1  # +z towards the viewer: the nose tip in front
    N = igl.per_vertex_normals(V, model.F)
    assert N[LANDMARK_VERTICES["nose_tip"], 2] > 0.95  # triangles counter-clockwise seen from +z


# --- the population ------------------------------------------------------------------------------------

@pytest.mark.sfm
def test_layout_and_determinism(sfm_dir, population):
    assert len(population) == 75
    assert all(sum(i.subject == s for i in population.infos) == 25 for s in population.subjects)
    again = sfm_population(3, sfm_dir=sfm_dir, seed=4)
    assert population.subjects == again.subjects
    np.testing.assert_array_equal(population[30].mesh.V, again[30].mesh.V)
    other = sfm_population(1, sfm_dir=sfm_dir, seed=5)
    assert np.abs(other[0].mesh.V - population[0].mesh.V).max() > 1.0


@pytest.mark.sfm
def test_expression_is_blendshape_times_intensity(model, population):
    scans = {(s.expression, s.intensity): s.mesh.V for s in population.select(subjects=1, expressions=["NE", "SU"])}
    for level, weight in ((1, 0.25), (2, 0.5), (3, 0.75), (4, 1.0)):
        np.testing.assert_allclose(scans["SU", level] - scans["NE", 0], weight * model.blendshapes["SU"], atol=1e-9)


@pytest.mark.sfm
def test_landmarks_and_annotation(model, population):
    scan = population[0]
    for name, index in LANDMARK_VERTICES.items():
        np.testing.assert_array_equal(scan.landmarks[name], scan.mesh.V[index])
    m = scan.landmarks
    assert m["right_eye_outer"][0] < m["right_eye_inner"][0] < 0 < m["left_eye_inner"][0] < m["left_eye_outer"][0]
    rows = annotation_vertices(model)
    assert rows.shape == (83,) and len(np.unique(rows)) >= 75
    np.testing.assert_array_equal(scan.annotation, scan.mesh.V[rows])
    A = scan.annotation
    np.testing.assert_array_equal(A[0], m["right_eye_inner"])
    np.testing.assert_array_equal(A[4], m["right_eye_outer"])
    np.testing.assert_array_equal(A[8], m["left_eye_inner"])
    np.testing.assert_array_equal(A[12], m["left_eye_outer"])
    assert A[16:36, 1].min() > A[0:16, 1].mean()  # brows above the eyes
    assert A[48:68, 1].max() < m["nose_tip"][1]  # mouth below the nose
    assert A[68:83, 1].argmin() == 7  # row 75: the chin


@pytest.mark.sfm
def test_artifacts_work_on_the_sfm(sfm_dir, population):
    holed = sfm_population(1, sfm_dir=sfm_dir, seed=4, artifacts=Artifacts(holes=2, noise=0.1, rotation=10))
    clean = population[0]
    loops = len(igl.boundary_loop_all(clean.mesh.F))  # the outer border and the mouth
    assert len(igl.boundary_loop_all(holed[0].mesh.F)) == loops + 2
    assert holed[0].annotation.shape == (83, 3)


@pytest.mark.sfm
@needs_eos
def test_raw_scan_artifacts_work_on_the_sfm(sfm_dir):
    """The raw-scan preset (the mouth is a second border loop here) keeps the points on the surface."""
    raw = sfm_population(1, sfm_dir=sfm_dir, seed=2, artifacts=Artifacts.raw())
    for scan in (raw[0], raw[len(raw) - 1]):
        V, F = scan.mesh.V, scan.mesh.F
        assert 2250 < len(V) < 3750
        points = np.vstack([scan.mesh.landmark_points(list(LANDMARK_VERTICES)), scan.annotation])
        assert np.sqrt(igl.point_mesh_squared_distance(points, V, F)[0]).max() < 1.0


@pytest.mark.sfm
def test_comparable_region(model):
    region = comparable_region(model)
    assert region.dtype == bool and 0.7 * len(region) < region.sum() < len(region)
    assert region[[LANDMARK_VERTICES[n] for n in LANDMARK_VERTICES]].all()


# --- realism of the synthetic population ------------------------------------------------------------------

@pytest.mark.sfm
def test_synthetic_statistics_are_within_1_5x_of_the_sfm(sfm_dir, model):
    """Inter-subject distance and each expression's displacement: synthetic / SFM in [1/1.5, 1.5]."""
    synthetic = face_statistics(synthetic_population(12, seed=0))
    sfm = face_statistics(sfm_population(12, sfm_dir=sfm_dir, seed=0), region=comparable_region(model))
    ratios = {"inter_subject": synthetic.inter_subject / sfm.inter_subject}
    ratios.update({code: synthetic.expression[code] / sfm.expression[code] for code in EXPRESSION_CODES})
    bad = {k: round(v, 2) for k, v in ratios.items() if not 1 / 1.5 <= v <= 1.5}
    assert not bad, f"ratios outside 1.5x: {bad} (all: {ratios})"


# --- bad input -----------------------------------------------------------------------------------------------

def test_no_folder_given(monkeypatch):
    monkeypatch.delenv(SFM_ENV, raising=False)
    with pytest.raises(ValueError, match=f"set the environment variable {SFM_ENV}"):
        sfm_population(1)


def test_missing_folder_names_the_path(tmp_path, monkeypatch):
    missing = tmp_path / "nowhere"
    with pytest.raises(FileNotFoundError, match="nowhere.*does not exist"):
        sfm_population(1, sfm_dir=missing)
    monkeypatch.setenv(SFM_ENV, str(missing))
    with pytest.raises(FileNotFoundError, match=r"nowhere \(from \$TPRL_SFM_DIR\) does not exist"):
        load_sfm()


def test_missing_file_names_the_file(tmp_path):
    folder = _fake_folder(tmp_path, files=(SHAPE_FILE, LANDMARKS_FILE))
    with pytest.raises(FileNotFoundError, match=f"{BLENDSHAPES_FILE} is missing"):
        sfm_population(1, sfm_dir=folder)


def test_missing_eos_says_how_to_install(tmp_path, monkeypatch):
    folder = _fake_folder(tmp_path)
    monkeypatch.setitem(sys.modules, "eos", None)  # makes `import eos` fail
    with pytest.raises(ImportError, match=r"pip install 'tprl\[sfm\]'"):
        sfm_population(1, sfm_dir=folder)


@needs_eos
def test_unreadable_model_names_the_file(tmp_path):
    folder = _fake_folder(tmp_path)
    with pytest.raises(TprlError, match=f"{SHAPE_FILE}: cannot read"):
        load_sfm(folder)


def test_bad_subject_count(tmp_path):
    with pytest.raises(ValueError, match="subjects must be at least 1"):
        sfm_population(0, sfm_dir=_fake_folder(tmp_path))
