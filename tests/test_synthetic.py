"""The built-in synthetic population: determinism, layout, anatomy, expressions, artifacts, bad input."""

from __future__ import annotations

import re

import igl
import numpy as np
import pytest

from tprl.data.artifacts import Artifacts, apply_artifacts, random_pose, range_resample
from tprl.data.population import (
    EXPRESSION_CODES,
    FaceStatistics,
    aligned_distance,
    face_statistics,
)
from tprl.data.scan import EXPRESSIONS
from tprl.data.synthetic import (
    ANNOTATION_GROUPS,
    LANDMARK_NAMES,
    SyntheticSubject,
    synthetic_face,
    synthetic_population,
)
from tprl.distances import kabsch
from tprl.errors import MissingLandmarkError, TprlError
from tprl.mesh import FaceMesh, boundary_edges, connected_components, mesh_edges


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
    R, t = kabsch(clean.mesh.V, posed.mesh.V)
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


# --- raw-scan artifacts: spikes, eye and brow holes, range resampling, depth noise ----------------

def _surface_distance(points, V, F):
    return np.sqrt(igl.point_mesh_squared_distance(np.ascontiguousarray(points, dtype=np.float64), V, F)[0])


def _eye_centres(scan):
    """Each eye's corner midpoint (from the annotation), moved onto the clean surface."""
    rows = ANNOTATION_GROUPS["right_eye"][0], ANNOTATION_GROUPS["left_eye"][0]
    mid = np.array([(scan.annotation[r] + scan.annotation[r + 4]) / 2 for r in rows])
    return igl.point_mesh_squared_distance(mid, scan.mesh.V, scan.mesh.F)[2]


def test_new_artifacts_are_off_by_default():
    default = Artifacts()
    assert (default.spikes, default.eye_holes, default.brow_holes, default.resample, default.depth_noise) == (
        0, False, False, 0, 0.0)
    assert not default.enabled
    for options in ({"spikes": 1}, {"eye_holes": True}, {"brow_holes": True}, {"resample": 500},
                    {"depth_noise": 0.1}):
        assert Artifacts.from_mapping(options).enabled
    assert Artifacts.raw(rotation=0).rotation == 0.0 and Artifacts.raw().resample == 3000


def test_spikes_stand_off_the_surface_on_long_edges(clean):
    scan = _with(Artifacts(spikes=6), seed=1)
    np.testing.assert_array_equal(scan.mesh.F, clean.mesh.F)
    off = _surface_distance(scan.mesh.V, clean.mesh.V, clean.mesh.F)
    spikes = np.flatnonzero(off > 5.0)
    assert len(spikes) == 6
    assert off[np.setdiff1d(np.arange(len(off)), spikes)].max() < 1e-9
    E = mesh_edges(scan.mesh.F)
    length = np.linalg.norm(scan.mesh.V[E[:, 0]] - scan.mesh.V[E[:, 1]], axis=1)
    limit = 3 * np.median(length)
    F = scan.mesh.F
    for v in spikes:
        for a, b, c in F[(F == v).any(axis=1)]:
            T = scan.mesh.V[[a, b, c]]
            assert max(np.linalg.norm(T[i] - T[j]) for i, j in ((0, 1), (1, 2), (2, 0))) > limit
    np.testing.assert_array_equal(scan.annotation, clean.annotation)
    for name in LANDMARK_NAMES:
        np.testing.assert_array_equal(scan.landmarks[name], clean.landmarks[name])


def test_eye_holes_cover_the_eyes_and_spare_the_corners(clean):
    scan = _with(Artifacts(eye_holes=True), seed=3)
    loops = sorted(igl.boundary_loop_all(scan.mesh.F), key=len)
    assert len(loops) == 3  # the outer border and one hole per eye
    centres = _eye_centres(clean)
    for loop, centre in zip(sorted(loops[:2], key=lambda l: scan.mesh.V[l, 0].mean()), centres):
        assert np.linalg.norm(scan.mesh.V[loop].mean(axis=0) - centre) < 5.0  # right eye (x < 0) first
    assert _surface_distance(centres, scan.mesh.V, scan.mesh.F).min() > 1.0
    marks = scan.mesh.landmark_points(LANDMARK_NAMES)
    assert _distance_to_vertices(marks, scan.mesh.V).max() == 0.0
    np.testing.assert_array_equal(marks, clean.mesh.landmark_points(LANDMARK_NAMES))
    assert _surface_distance(scan.annotation, scan.mesh.V, scan.mesh.F).max() < 1e-9


def test_eye_holes_from_the_corner_landmarks_alone(clean):
    out, _ = apply_artifacts(clean.mesh, Artifacts(eye_holes=True, brow_holes=True), np.random.default_rng(5))
    assert _boundary_loops(out.F) >= 3
    assert _surface_distance(_eye_centres(clean), out.V, out.F).min() > 1.0
    no_corner = FaceMesh(clean.mesh.V, clean.mesh.F, {"nose_tip": clean.landmarks["nose_tip"]}, "bare")
    with pytest.raises(MissingLandmarkError, match="bare: eye and brow holes need the eye corners.*'right_eye_inner'"):
        apply_artifacts(no_corner, Artifacts(eye_holes=True), np.random.default_rng(0))


def test_brow_holes_lie_along_the_brows(clean):
    scan = _with(Artifacts(brow_holes=True), seed=4)
    loops = sorted(igl.boundary_loop_all(scan.mesh.F), key=len)[:-1]
    assert 2 <= len(loops) <= 6
    brows = [clean.annotation[slice(*ANNOTATION_GROUPS[side])] for side in ("right_brow", "left_brow")]
    for loop in loops:
        centre = scan.mesh.V[loop].mean(axis=0)
        assert min(np.linalg.norm(brow - centre, axis=1).min() for brow in brows) < 10.0
    np.testing.assert_array_equal(scan.annotation, clean.annotation)  # clear of every annotation point


def test_resample_lies_on_the_surface_with_about_the_asked_count(clean):
    scan = _with(Artifacts(resample=2500), seed=2)
    assert abs(scan.mesh.n_vertices - 2500) <= 0.25 * 2500
    assert _surface_distance(scan.mesh.V, clean.mesh.V, clean.mesh.F).max() < 0.05
    marks = scan.mesh.landmark_points(LANDMARK_NAMES)
    assert _surface_distance(marks, scan.mesh.V, scan.mesh.F).max() < 0.5
    assert np.linalg.norm(marks - clean.mesh.landmark_points(LANDMARK_NAMES), axis=1).max() < 2.0
    assert _surface_distance(scan.annotation, scan.mesh.V, scan.mesh.F).max() < 0.5
    assert igl.per_face_normals(scan.mesh.V, scan.mesh.F, np.zeros(3))[:, 2].mean() > 0.5  # facing the viewer


def test_range_resample_keeps_the_layer_nearest_the_viewer():
    # two parallel tilted squares, the smaller one 5 mm nearer the viewer over the middle of the larger
    y, x = np.mgrid[0:11, 0:11] * 10.0
    grid = np.arange(10)[:, None] * 11 + np.arange(10)[None, :]
    quad = np.concatenate([np.stack([grid, grid + 1, grid + 12], -1), np.stack([grid, grid + 12, grid + 11], -1)])
    plane = np.stack([x.ravel(), y.ravel(), 0.1 * x.ravel()], axis=1)
    small = np.stack([30 + 0.4 * x.ravel(), 30 + 0.4 * y.ravel(), 0.1 * (30 + 0.4 * x.ravel()) + 5.0], axis=1)
    V = np.vstack([plane, small])
    F = np.vstack([quad.reshape(-1, 3), quad.reshape(-1, 3) + 121])
    W, G = range_resample(V, F, 1500, np.random.default_rng(1))
    assert abs(len(W) - 1500) <= 0.05 * 1500
    over = (W[:, 0] > 30.5) & (W[:, 0] < 69.5) & (W[:, 1] > 30.5) & (W[:, 1] < 69.5)
    np.testing.assert_allclose(W[over, 2], 0.1 * W[over, 0] + 5.0, atol=1e-9)  # the upper layer only
    np.testing.assert_allclose(W[~over & ((W[:, 0] < 29.5) | (W[:, 0] > 70.5)), 2],
                               0.1 * W[~over & ((W[:, 0] < 29.5) | (W[:, 0] > 70.5)), 0], atol=1e-9)
    with pytest.raises(ValueError, match="count must be an integer >= 200"):
        range_resample(V, F, 50, np.random.default_rng(1))


def test_depth_noise_moves_vertices_along_z_by_about_sigma(clean):
    noisy = _with(Artifacts(depth_noise=0.3))
    np.testing.assert_array_equal(noisy.mesh.F, clean.mesh.F)
    np.testing.assert_array_equal(noisy.mesh.V[:, :2], clean.mesh.V[:, :2])
    rms = np.sqrt(((noisy.mesh.V[:, 2] - clean.mesh.V[:, 2]) ** 2).mean())
    assert rms == pytest.approx(0.3, rel=0.05)


def test_raw_preset_keeps_the_landmarks_on_the_surface():
    first = synthetic_face(expression="HA", intensity=4, artifacts=Artifacts.raw(), seed=0)
    again = synthetic_face(expression="HA", intensity=4, artifacts=Artifacts.raw(), seed=0)
    np.testing.assert_array_equal(first.mesh.V, again.mesh.V)
    np.testing.assert_array_equal(first.mesh.F, again.mesh.F)
    for seed in (0, 1, 2):
        scan = first if seed == 0 else synthetic_face(expression="HA", intensity=4, artifacts=Artifacts.raw(), seed=seed)
        V, F = scan.mesh.V, scan.mesh.F
        assert 2250 < scan.mesh.n_vertices < 3750
        assert connected_components(F, len(V))[0] >= 2  # the face and the fragment
        assert _surface_distance(scan.mesh.landmark_points(LANDMARK_NAMES), V, F).max() < 1.0
        assert _surface_distance(scan.annotation, V, F).max() < 1.0
        border = V[np.unique(boundary_edges(F))]
        for name in ("right_eye_outer", "left_eye_outer", "nose_tip"):  # not in (or at the rim of) a hole
            assert np.linalg.norm(border - scan.landmarks[name], axis=1).min() > 1.0
    assert not np.array_equal(first.landmarks["nose_tip"], scan.landmarks["nose_tip"])


@pytest.mark.parametrize("options, error, message", [
    ({"spikes": 1.5}, TypeError, "spikes must be an integer"),
    ({"spikes": -1}, ValueError, "spikes must be >= 0"),
    ({"resample": 100}, ValueError, r"resample must be 0 \(off\) or a vertex count >= 200"),
    ({"resample": True}, TypeError, "resample must be an integer"),
    ({"eye_holes": "yes"}, TypeError, "eye_holes must be True or False"),
    ({"brow_holes": 1}, TypeError, "brow_holes must be True or False"),
    ({"depth_noise": -0.1}, ValueError, "depth_noise must be a finite number >= 0"),
    ({"depth_noise": "x"}, TypeError, "depth_noise must be a number"),
])
def test_bad_raw_scan_artifact_values(options, error, message):
    with pytest.raises(error, match=message):
        Artifacts(**options)
    with pytest.raises(error, match=message):
        Artifacts.raw(**options)


# --- statistics helpers ----------------------------------------------------------------------------

def test_aligned_distance_undoes_a_rigid_motion(clean, rng):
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
