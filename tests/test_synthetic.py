"""The built-in synthetic population: determinism, layout, anatomy, expressions, artifacts, bad input."""

from __future__ import annotations

import re

import igl
import numpy as np
import pytest

from tprl.data.artifacts import Artifacts, apply_artifacts, random_pose
from tprl.data.population import (
    EXPRESSION_CODES,
    FaceStatistics,
    aligned_distance,
    face_statistics,
    rigid_alignment,
)
from tprl.data.scan import EXPRESSIONS
from tprl.data.synthetic import (
    ANNOTATION_GROUPS,
    LANDMARK_NAMES,
    SyntheticSubject,
    synthetic_face,
    synthetic_population,
)
from tprl.errors import TprlError
from tprl.mesh import boundary_edges, connected_components


@pytest.fixture(scope="module")
def population():
    return synthetic_population(3, seed=11)


@pytest.fixture(scope="module")
def subject_scans(population):
    """Subject 1's neutral scan and its level-4 expressions, by expression code."""
    first = population.select(subjects=1, intensities=[4])
    return {scan.expression: scan for scan in first}


def _distance_to_vertices(points, V):
    return np.sqrt(((points[:, None, :] - V[None, :, :]) ** 2).sum(axis=2)).min(axis=1)


def _boundary_loops(F):
    return len(igl.boundary_loop_all(F))


# --- determinism ---------------------------------------------------------------------------------

def test_same_seed_gives_bit_identical_scans():
    a = synthetic_population(2, seed=5)
    b = synthetic_population(2, seed=5)
    for i in (0, 13, 49):
        sa, sb = a[i], b[i]
        assert sa.key == sb.key
        assert np.array_equal(sa.mesh.V, sb.mesh.V) and np.array_equal(sa.mesh.F, sb.mesh.F)
        assert np.array_equal(sa.annotation, sb.annotation)
        for name in LANDMARK_NAMES:
            assert np.array_equal(sa.landmarks[name], sb.landmarks[name])


def test_a_scan_does_not_depend_on_the_population_size():
    small, large = synthetic_population(1, seed=5), synthetic_population(4, seed=5)
    assert small.subjects[0] == large.subjects[0]
    assert np.array_equal(small[7].mesh.V, large[7].mesh.V)


def test_different_seeds_give_different_faces():
    a = synthetic_population(1, seed=1)[0].mesh.V
    b = synthetic_population(1, seed=2)[0].mesh.V
    assert a.shape == b.shape
    assert np.abs(a - b).max() > 1.0


def test_artifacts_are_deterministic_too():
    art = Artifacts(noise=0.2, holes=2, ragged=4.0, fragment=True, rotation=10, translation=5)
    a = synthetic_population(1, seed=3, artifacts=art)[5]
    b = synthetic_population(1, seed=3, artifacts=art)[5]
    assert np.array_equal(a.mesh.V, b.mesh.V) and np.array_equal(a.mesh.F, b.mesh.F)
    c = synthetic_population(1, seed=4, artifacts=art)[5]
    assert a.mesh.V.shape != c.mesh.V.shape or not np.array_equal(a.mesh.V, c.mesh.V)


# --- layout ----------------------------------------------------------------------------------------

def test_bu3dfe_layout(population):
    assert len(population) == 3 * 25
    assert len(population.subjects) == 3
    for sid in population.subjects:
        assert re.fullmatch(r"[FM]\d{4}", sid)
        infos = [i for i in population.infos if i.subject == sid]
        assert len(infos) == 25
        assert [(i.expression, i.intensity) for i in infos if i.intensity == 0] == [("NE", 0)]
        assert {(i.expression, i.intensity) for i in infos if i.intensity} == {
            (e, k) for e in EXPRESSIONS if e != "NE" for k in (1, 2, 3, 4)}
        assert all(i.meta["sex"] == sid[0] for i in infos)
    assert [int(s[1:]) for s in population.subjects] == [1, 2, 3]


def test_select(population):
    happy = population.select(subjects=2, expressions=["HA"], intensities=[3, 4])
    assert [i.key[-4:] for i in happy.infos] == ["HA03", "HA04"] * 2
    with_neutral = population.select(subjects=[population.subjects[2]], expressions=["NE", "SU"], intensities=[4])
    scans = list(with_neutral)
    assert [s.key[-4:] for s in scans] == ["NE00", "SU04"]
    assert scans[1].info.source == "synthetic(seed=11)"


# --- the mesh --------------------------------------------------------------------------------------

def test_mesh_is_one_open_face_sized_sheet(subject_scans):
    mesh = subject_scans["NE"].mesh
    assert 5000 <= mesh.n_vertices <= 15000
    assert connected_components(mesh.F, mesh.n_vertices)[0] == 1
    assert _boundary_loops(mesh.F) == 1
    extent = mesh.V.max(axis=0) - mesh.V.min(axis=0)
    assert 150 <= extent[1] <= 205 and 115 <= extent[0] <= 165
    normals = igl.per_face_normals(mesh.V, mesh.F, np.array([0.0, 0.0, 1.0]))
    assert normals[:, 2].min() > 0.0  # a height-field-like surface facing the viewer


def test_every_scan_shares_the_topology(population):
    faces = [population[i] for i in (0, 4, 30, 74)]
    assert all(np.array_equal(f.mesh.F, faces[0].mesh.F) for f in faces)


def test_resolution_sets_the_vertex_count():
    coarse, fine = synthetic_face(resolution=4.0), synthetic_face(resolution=1.5)
    assert coarse.mesh.n_vertices < 3000 < 10000 < fine.mesh.n_vertices


# --- landmarks and annotation ---------------------------------------------------------------------

def test_landmarks_and_annotation_are_vertices(subject_scans):
    for scan in subject_scans.values():
        points = scan.mesh.landmark_points(LANDMARK_NAMES)
        assert _distance_to_vertices(points, scan.mesh.V).max() == 0.0
        assert scan.annotation.shape == (83, 3)
        assert _distance_to_vertices(scan.annotation, scan.mesh.V).max() == 0.0


def test_landmarks_sit_where_anatomy_says(subject_scans):
    for scan in subject_scans.values():
        m = scan.landmarks
        # the nose tip is the most prominent point (here of the whole face), near the midline
        assert m["nose_tip"][2] == scan.mesh.V[:, 2].max()
        assert abs(m["nose_tip"][0]) < 5.0
        assert m["right_eye_outer"][0] < m["right_eye_inner"][0] < m["nose_tip"][0] \
            < m["left_eye_inner"][0] < m["left_eye_outer"][0]
        assert m["right_eye_outer"][0] < 0 < m["left_eye_outer"][0]
        for eye in ("right_eye_outer", "left_eye_outer", "right_eye_inner", "left_eye_inner"):
            assert m[eye][1] > m["nose_tip"][1] + 20 and m[eye][2] < m["nose_tip"][2] - 20
        outer = np.linalg.norm(m["left_eye_outer"] - m["right_eye_outer"])
        inner = np.linalg.norm(m["left_eye_inner"] - m["right_eye_inner"])
        assert 75 < outer < 110 and 25 < inner < 45


def test_annotation_rows_follow_bu3dfe(subject_scans):
    scan = subject_scans["NE"]
    A, m = scan.annotation, scan.landmarks
    assert np.array_equal(A[0], m["right_eye_inner"]) and np.array_equal(A[4], m["right_eye_outer"])
    assert np.array_equal(A[8], m["left_eye_inner"]) and np.array_equal(A[12], m["left_eye_outer"])
    assert sum(b - a for a, b in ANNOTATION_GROUPS.values()) == 83
    brows = A[16:36]
    eyes = A[0:16]
    assert brows[:, 1].min() > eyes[:, 1].mean()
    mouth = A[48:68]
    assert mouth[:, 1].max() < m["nose_tip"][1] - 10
    assert A[48, 0] < 0 < A[54, 0]  # outer lips start at the right corner
    contour = A[68:83]
    assert contour[:, 1].argmin() == 7  # row 75: the chin
    assert contour[0, 0] < 0 < contour[-1, 0]


# --- expressions ---------------------------------------------------------------------------------

def _move(scan, neutral):
    return np.linalg.norm(scan.mesh.V - neutral.mesh.V, axis=1)


def test_happiness_moves_the_mouth_corners_not_the_forehead(subject_scans):
    ne, ha = subject_scans["NE"], subject_scans["HA"]
    corners = np.linalg.norm(ha.annotation[[48, 54]] - ne.annotation[[48, 54]], axis=1).mean()
    forehead = ne.mesh.V[:, 1] > ne.landmarks["nose_tip"][1] + 70
    assert corners > 8.0
    assert corners > 10 * _move(ha, ne)[forehead].mean()
    # the corners go up and outwards
    assert (ha.annotation[[48, 54], 1] > ne.annotation[[48, 54], 1] + 3).all()
    assert ha.annotation[48, 0] < ne.annotation[48, 0] and ha.annotation[54, 0] > ne.annotation[54, 0]


def test_surprise_raises_the_brows_and_drops_the_jaw(subject_scans):
    ne, su = subject_scans["NE"], subject_scans["SU"]
    assert (su.annotation[16:36, 1] - ne.annotation[16:36, 1]).mean() > 3.0
    assert su.annotation[75, 1] < ne.annotation[75, 1] - 15  # the chin
    upper_lip, lower_lip = 62, 66
    gap_ne = ne.annotation[upper_lip, 1] - ne.annotation[lower_lip, 1]
    gap_su = su.annotation[upper_lip, 1] - su.annotation[lower_lip, 1]
    assert gap_su > gap_ne + 15  # the mouth opens


def test_anger_lowers_the_brows_and_sadness_raises_the_chin(subject_scans):
    ne = subject_scans["NE"]
    assert (subject_scans["AN"].annotation[16:36, 1] - ne.annotation[16:36, 1]).mean() < -1.5
    assert subject_scans["SA"].annotation[75, 1] > ne.annotation[75, 1] + 2


def test_intensity_scales_the_displacement(population):
    scans = {(s.expression, s.intensity): s for s in population.select(subjects=1, expressions=["NE", "DI"])}
    full = scans["DI", 4].mesh.V - scans["NE", 0].mesh.V
    for level, weight in ((1, 0.25), (2, 0.5), (3, 0.75)):
        np.testing.assert_allclose(scans["DI", level].mesh.V - scans["NE", 0].mesh.V, weight * full, atol=1e-9)


def test_expressions_do_not_fold_the_surface(population):
    """Every triangle keeps its orientation, except in the mouth, where the lips part into a cavity."""
    for sid in population.subjects:
        scans = {s.expression: s for s in population.select(subjects=[sid], intensities=[4])}
        ne = scans["NE"]
        N0 = igl.per_face_normals(ne.mesh.V, ne.mesh.F, np.array([0.0, 0.0, 1.0]))
        lips = ne.annotation[48:60]
        centre = ne.mesh.V[ne.mesh.F].mean(axis=1)
        mouth = ((centre[:, 0] > lips[:, 0].min()) & (centre[:, 0] < lips[:, 0].max())
                 & (centre[:, 1] > lips[:, 1].min()) & (centre[:, 1] < lips[:, 1].max()))
        for code in EXPRESSION_CODES:
            N = igl.per_face_normals(scans[code].mesh.V, ne.mesh.F, np.array([0.0, 0.0, 1.0]))
            flipped = np.einsum("ij,ij->i", N, N0) < 0
            assert not (flipped & ~mouth).any(), (sid, code)
            assert igl.doublearea(scans[code].mesh.V, ne.mesh.F).min() > 0


# --- artifacts ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def clean():
    return synthetic_face(expression="HA", intensity=2)


def _with(artifacts, seed=0):
    return synthetic_face(expression="HA", intensity=2, artifacts=artifacts, seed=seed)


def test_noise_moves_vertices_by_about_sigma(clean):
    noisy = _with(Artifacts(noise=0.25))
    np.testing.assert_array_equal(noisy.mesh.F, clean.mesh.F)
    rms = np.sqrt(((noisy.mesh.V - clean.mesh.V) ** 2).sum(axis=1).mean())
    assert rms == pytest.approx(0.25, rel=0.05)


def test_holes_add_boundary_loops(clean):
    for count in (1, 4):
        holed = _with(Artifacts(holes=count, hole_radius=3.0), seed=count)
        assert _boundary_loops(holed.mesh.F) == 1 + count
        assert holed.mesh.n_vertices < clean.mesh.n_vertices
        assert _distance_to_vertices(holed.mesh.landmark_points(LANDMARK_NAMES), holed.mesh.V).max() == 0.0


def test_fragment_adds_a_component(clean):
    scan = _with(Artifacts(fragment=True))
    n, labels = connected_components(scan.mesh.F, scan.mesh.n_vertices)
    assert n == 2
    main = np.bincount(labels).argmax()
    assert (labels[scan.mesh.landmark_vertices(LANDMARK_NAMES)] == main).all()
    np.testing.assert_array_equal(scan.mesh.V[:clean.mesh.n_vertices], clean.mesh.V)


def test_ragged_border_keeps_one_loop_and_the_landmarks(clean):
    scan = _with(Artifacts(ragged=6.0), seed=2)
    assert _boundary_loops(scan.mesh.F) == 1
    assert connected_components(scan.mesh.F, scan.mesh.n_vertices)[0] == 1
    border = np.unique(boundary_edges(scan.mesh.F))
    count = np.bincount(boundary_edges(scan.mesh.F).ravel())
    assert count[border].max() == 2  # no bow ties
    assert 0.85 * clean.mesh.n_vertices < scan.mesh.n_vertices < clean.mesh.n_vertices
    np.testing.assert_array_equal(scan.annotation, clean.annotation)  # no landmark is cut or moved


def test_pose_moves_landmarks_with_the_mesh(clean):
    posed = _with(Artifacts(rotation=30.0, translation=20.0), seed=9)
    R, t = rigid_alignment(posed.mesh.V, clean.mesh.V)
    np.testing.assert_allclose(clean.mesh.V @ R.T + t, posed.mesh.V, atol=1e-9)
    for name in LANDMARK_NAMES:
        np.testing.assert_allclose(clean.landmarks[name] @ R.T + t, posed.landmarks[name], atol=1e-9)
    np.testing.assert_allclose(clean.annotation @ R.T + t, posed.annotation, atol=1e-9)
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert 0 < angle <= 30.0 + 1e-9 and np.linalg.norm(t) <= 20.0 + 1e-9


def test_random_pose_is_a_proper_rotation(rng):
    for _ in range(5):
        R, t = random_pose(rng, max_rotation=180.0, max_translation=3.0)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert np.linalg.norm(t) <= 3.0


def test_apply_artifacts_leaves_the_input_alone(clean):
    V = clean.mesh.V.copy()
    out, annotation = apply_artifacts(clean.mesh, Artifacts(noise=0.1, holes=1), np.random.default_rng(0),
                                      annotation=clean.annotation)
    np.testing.assert_array_equal(clean.mesh.V, V)
    assert out is not clean.mesh and annotation.shape == (83, 3)


@pytest.mark.parametrize("options, error, message", [
    ({"noise": -1.0}, ValueError, "noise must be a finite number >= 0"),
    ({"noise": float("nan")}, ValueError, "noise"),
    ({"holes": 1.5}, TypeError, "holes must be an integer"),
    ({"holes": -2}, ValueError, "holes must be >= 0"),
    ({"hole_radius": 0}, ValueError, "hole_radius must be > 0"),
    ({"rotation": 200}, ValueError, "at most 180"),
    ({"fragment": "yes"}, TypeError, "fragment must be True or False"),
    ({"ragged": "deep"}, TypeError, "ragged must be a number"),
])
def test_bad_artifact_values(options, error, message):
    with pytest.raises(error, match=message):
        Artifacts(**options)


def test_unknown_artifact_option():
    with pytest.raises(ValueError, match="unknown artifact option 'nosie'"):
        Artifacts.from_mapping({"nosie": 0.1})
    with pytest.raises(ValueError, match="unknown artifact option"):
        synthetic_population(1, artifacts={"holes": 1, "pose": 3})
    with pytest.raises(TypeError, match="artifacts must be None, an Artifacts or a mapping"):
        synthetic_population(1, artifacts="noise")
    assert synthetic_population(1, artifacts={"noise": 0.1})[0].mesh.n_vertices > 0


def test_too_many_holes_is_a_data_error():
    with pytest.raises(TprlError, match="holes of radius 20.0 mm fit"):
        synthetic_face(artifacts=Artifacts(holes=40, hole_radius=20.0))


# --- statistics helpers ----------------------------------------------------------------------------

def test_rigid_alignment_undoes_a_rigid_motion(clean, rng):
    R, t = random_pose(rng, max_rotation=90.0, max_translation=50.0)
    moved = clean.mesh.V @ R.T + t
    assert aligned_distance(clean.mesh.V, moved) < 1e-9


def test_face_statistics_of_the_synthetic_population(population):
    stats = face_statistics(population)
    assert isinstance(stats, FaceStatistics) and stats.n_subjects == 3
    assert 2.0 < stats.inter_subject < 15.0
    assert set(stats.expression) == set(EXPRESSION_CODES)
    assert stats.expression["SU"] > stats.expression["HA"] > stats.expression["SA"] > 0.5
    assert '"inter_subject"' in stats.to_json()


def test_face_statistics_needs_one_topology():
    noisy = synthetic_population(2, artifacts=Artifacts(holes=1))
    with pytest.raises(ValueError, match="share one topology"):
        face_statistics(noisy)
    with pytest.raises(ValueError, match="at least 2 subjects"):
        face_statistics(synthetic_population(1))


# --- bad input ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("subjects, error", [(0, ValueError), (-3, ValueError), (1.5, TypeError), (True, TypeError)])
def test_bad_subject_count(subjects, error):
    with pytest.raises(error, match="subjects must"):
        synthetic_population(subjects)


def test_bad_face_arguments():
    with pytest.raises(ValueError, match="resolution must lie in"):
        synthetic_population(1, resolution=0.1)
    with pytest.raises(TypeError, match="resolution must be a number"):
        synthetic_face(resolution="fine")
    with pytest.raises(ValueError, match="expression must be one of"):
        synthetic_face(expression="XX", intensity=1)
    with pytest.raises(ValueError, match="intensity 0 is for the neutral"):
        synthetic_face(expression="HA", intensity=0)
    with pytest.raises(ValueError, match="intensity must be an integer from 0 to 4"):
        synthetic_face(expression="HA", intensity=5)
    with pytest.raises(TypeError, match="subject must be a SyntheticSubject"):
        synthetic_face({"size": 1.0})


def test_bad_subject_parameters():
    with pytest.raises(ValueError, match="size must lie in"):
        SyntheticSubject(size=3.0)
    with pytest.raises(ValueError, match="sex must be"):
        SyntheticSubject(sex="X")
    with pytest.raises(ValueError, match="unknown action unit 'au99'"):
        SyntheticSubject(action_gains={"au99": 1.0})
    with pytest.raises(ValueError, match="nose_length must be a finite number"):
        SyntheticSubject(nose_length=float("inf"))
