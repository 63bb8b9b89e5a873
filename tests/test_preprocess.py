"""Pre-processing of a raw scan: cleaning, component, holes, crop, remeshing, landmarks."""

from __future__ import annotations

import logging

import igl
import numpy as np
import pytest

from tprl import surfaces
from tprl.errors import ConfigError, LandmarkError, PreprocessError
from tprl.mesh import FaceMesh, boundary_edges, connected_components, mean_edge_length
from tprl.preprocess import PreprocessConfig, PreprocessResult, preprocess

HOLE_CENTRES = [(20.0, 5.0), (-25.0, 10.0), (0.0, -30.0)]
HOLE_RADIUS = 3.0
LANDMARK_XY = {"nose_tip": (1.0, 1.0), "right_eye_outer": (-30.0, 22.0), "left_eye_outer": (30.0, 22.0)}
FRAGMENT_SHIFT = np.array([150.0, 0.0, 0.0])


def _point_on_surface(V, F, xy):
    """The centroid of the triangle above ``xy`` (a point on the surface, not a vertex)."""
    C = V[F].mean(axis=1)
    face = np.argmin(np.linalg.norm(C[:, :2] - np.asarray(xy), axis=1))
    return C[face]


def _landmarks(V, F):
    return {name: _point_on_surface(V, F, xy) for name, xy in LANDMARK_XY.items()}


def _boundary_loop_sizes(F):
    return sorted(len(loop) for loop in igl.boundary_loop_all(np.ascontiguousarray(F)))


@pytest.fixture(scope="module")
def clean_disk():
    V, F = surfaces.bumpy_disk(60.0, n_vertices=4000, seed=2)
    return V, F


@pytest.fixture(scope="module")
def raw_scan(clean_disk):
    """The bumpy disk with three holes, a detached fragment and duplicated vertices."""
    V, F = clean_disk
    rng = np.random.default_rng(7)
    C = V[F].mean(axis=1)
    in_hole = np.zeros(len(F), dtype=bool)
    for centre in HOLE_CENTRES:
        in_hole |= np.linalg.norm(C[:, :2] - centre, axis=1) < HOLE_RADIUS
    F_holed = F[~in_hole]
    # a detached fragment: a small patch, copied and moved away from the face
    patch = F[np.linalg.norm(C[:, :2] - (30.0, -20.0), axis=1) < 6.0]
    patch_vertices, patch_faces = np.unique(patch, return_inverse=True)
    V_fragment = V[patch_vertices] + FRAGMENT_SHIFT
    F_fragment = patch_faces.reshape(-1, 3) + len(V)
    V_all = np.concatenate([V, V_fragment])
    F_all = np.concatenate([F_holed, F_fragment])
    # duplicated vertices: copies of interior vertices, some faces re-pointed to the copies
    interior = np.flatnonzero(np.linalg.norm(V[:, :2], axis=1) < 45.0)
    chosen = rng.choice(interior, size=40, replace=False)
    copies = len(V_all) + np.arange(len(chosen))
    V_all = np.concatenate([V_all, V[chosen]])
    F_all = F_all.copy()
    for vertex, copy in zip(chosen, copies):
        rows = np.flatnonzero((F_all == vertex).any(axis=1))[::2]
        F_all[rows] = np.where(F_all[rows] == vertex, copy, F_all[rows])
    return FaceMesh(V_all, F_all, _landmarks(V, F), name="raw_scan")


@pytest.fixture(scope="module")
def processed(raw_scan):
    return preprocess(raw_scan, close_holes=20, target_vertices=6000)


def test_raw_scan_has_the_defects_it_is_meant_to_have(raw_scan):
    _, labels = connected_components(raw_scan.F, raw_scan.n_vertices)
    assert np.unique(labels[raw_scan.F]).size == 2  # the face and the fragment
    # outer border, three holes, the fragment's border, and cracks at the duplicated vertices
    assert len(igl.boundary_loop_all(raw_scan.F)) > 5


def test_preprocess_leaves_one_component_with_only_the_outer_border(processed):
    mesh = processed.mesh
    n_components, _ = connected_components(mesh.F, mesh.n_vertices)
    assert n_components == 1
    loops = igl.boundary_loop_all(mesh.F)
    assert len(loops) == 1
    radii = np.linalg.norm(mesh.V[loops[0], :2], axis=1)
    assert radii.min() > 55.0  # it is the outer border of the radius-60 disk
    assert abs(mesh.n_vertices - 6000) <= 0.05 * 6000
    assert mesh.name == "raw_scan"


def test_preprocess_moves_landmarks_by_less_than_an_edge(raw_scan, processed):
    mesh = processed.mesh
    h = mean_edge_length(mesh.V, mesh.F)
    assert set(mesh.landmarks) == set(raw_scan.landmarks)
    for name, point in mesh.landmarks.items():
        assert np.linalg.norm(point - raw_scan.landmarks[name]) < h
        assert np.min(np.linalg.norm(mesh.V - point, axis=1)) == 0.0  # on a vertex


def test_preprocess_logs_every_step(processed, raw_scan):
    names = [step.name for step in processed.log]
    assert names == ["clean", "repair_non_manifold", "keep_component", "close_holes", "remesh", "landmarks"]
    assert processed.log[0].n_vertices_before == raw_scan.n_vertices
    for before, after in zip(processed.log, processed.log[1:]):
        assert after.n_vertices_before == before.n_vertices_after
        assert after.n_faces_before == before.n_faces_after
    clean, _, keep, holes, _, _ = processed.log
    assert "merged 40 duplicate vertices" in clean.detail
    assert keep.n_vertices_after < keep.n_vertices_before
    assert "closed 3 of 3 holes" in holes.detail
    text = processed.summary()
    assert all(name in text for name in names)


def test_preprocess_logs_on_its_logger(raw_scan, caplog):
    with caplog.at_level(logging.INFO, logger="tprl.preprocess"):
        result = preprocess(raw_scan, close_holes=20, remesh=False)
    messages = [r.getMessage() for r in caplog.records if r.name == "tprl.preprocess"]
    assert len(messages) == len(result.log)
    assert any("close_holes" in m for m in messages)


def test_preprocess_does_not_touch_the_caller_arrays(clean_disk):
    V, F = clean_disk
    V_in, F_in = V.copy(), F.copy()
    F_in[:50] = F_in[:50, [0, 2, 1]]
    marks = _landmarks(V, F)
    marks_in = {k: v.copy() for k, v in marks.items()}
    V_keep, F_keep = V_in.copy(), F_in.copy()
    mesh = FaceMesh(V_in, F_in, marks_in)
    mesh_V, mesh_F = mesh.V.copy(), mesh.F.copy()
    result = preprocess(mesh, target_vertices=3000)
    assert isinstance(result, PreprocessResult)
    assert np.array_equal(V_in, V_keep) and np.array_equal(F_in, F_keep)
    assert np.array_equal(mesh.V, mesh_V) and np.array_equal(mesh.F, mesh_F)
    for name, point in marks.items():
        assert np.array_equal(marks_in[name], point)
        assert np.array_equal(mesh.landmarks[name], point)
    assert result.mesh is not mesh


@pytest.mark.parametrize("target", [3000, 12000])
def test_target_vertex_count_is_met_within_five_percent(clean_disk, target):
    V, F = clean_disk
    result = preprocess(FaceMesh(V, F), target_vertices=target)
    assert abs(result.mesh.n_vertices - target) <= 0.05 * target
    assert f"target {target} vertices" in result.log[-2].detail


def test_target_edge_length_sets_the_mean_edge_length(clean_disk):
    V, F = clean_disk
    result = preprocess(FaceMesh(V, F), target_edge_length=2.0)
    assert mean_edge_length(result.mesh.V, result.mesh.F) == pytest.approx(2.0, rel=0.15)


@pytest.mark.parametrize("size, open_sizes", [(12, [13, 14]), (13, [14]), (14, [])])
def test_close_holes_fills_holes_up_to_the_size_and_never_the_border(raw_scan, size, open_sizes):
    result = preprocess(raw_scan, close_holes=size, remesh=False)
    sizes = _boundary_loop_sizes(result.mesh.F)
    outer = sizes.pop()  # the longest loop: the outer border
    assert outer > 100
    assert sizes == open_sizes


def test_close_holes_keeps_the_outer_border_whatever_the_size(raw_scan):
    result = preprocess(raw_scan, close_holes=100_000, remesh=False)
    loops = igl.boundary_loop_all(result.mesh.F)
    assert len(loops) == 1
    assert np.linalg.norm(result.mesh.V[loops[0], :2], axis=1).min() > 59.0


def test_keep_component_landmarks_keeps_a_component_that_is_not_the_largest(clean_disk):
    V, F = clean_disk
    V_big, F_big = surfaces.bumpy_disk(100.0, n_vertices=3000, seed=3)
    V_all = np.concatenate([V, V_big + (400.0, 0.0, 0.0)])
    F_all = np.concatenate([F, F_big + len(V)])
    mesh = FaceMesh(V_all, F_all, _landmarks(V, F))
    kept = preprocess(mesh, remesh=False).mesh
    assert kept.n_vertices == len(V)
    assert np.abs(kept.V[:, 0]).max() <= 60.0 + 1e-9
    largest = preprocess(FaceMesh(V_all, F_all), keep_component="landmarks", remesh=False).mesh
    assert largest.n_vertices == len(V_big)  # no landmarks: the largest component
    both = preprocess(mesh, keep_component="all", remesh=False).mesh
    assert both.n_vertices == len(V_all)


def test_keep_component_largest_loses_a_landmark_on_a_fragment(raw_scan):
    fragment_point = raw_scan.V[raw_scan.F[-1]].mean(axis=0)
    assert fragment_point[0] > 100.0
    mesh = raw_scan.with_landmarks({"chin": fragment_point})
    with pytest.raises(LandmarkError, match="'keep_component' removed the surface around landmark 'chin'"):
        preprocess(mesh, keep_component="largest", remesh=False)


def _crop_distances(result, metric):
    mesh = result.mesh
    nose = mesh.landmarks["nose_tip"]
    if metric == "euclidean":
        return np.linalg.norm(mesh.V - nose, axis=1)
    from tprl.geodesics import geodesic_distances

    source = int(np.argmin(np.linalg.norm(mesh.V - nose, axis=1)))
    return geodesic_distances(mesh.V, mesh.F, [source], method="exact")[0]


@pytest.mark.parametrize("metric", ["euclidean", "geodesic"])
def test_crop_keeps_the_surface_within_the_radius(raw_scan, metric):
    radius = 45.0
    result = preprocess(raw_scan, close_holes=20, crop_radius=radius, crop_metric=metric,
                        target_vertices=3000)
    mesh = result.mesh
    h = mean_edge_length(mesh.V, mesh.F)
    assert _crop_distances(result, metric).max() <= radius + h
    crop = next(step for step in result.log if step.name == "crop")
    assert crop.n_faces_after < crop.n_faces_before
    assert connected_components(mesh.F, mesh.n_vertices)[0] == 1
    # the border left by the crop is at the radius, not further in
    loop = igl.boundary_loop_all(mesh.F)[0]
    assert np.linalg.norm(mesh.V[loop] - mesh.landmarks["nose_tip"], axis=1).max() > radius - 3 * h
    assert abs(mesh.n_vertices - 3000) <= 150


def test_geodesic_crop_is_inside_the_euclidean_one(raw_scan):
    kwargs = dict(close_holes=20, crop_radius=45.0, remesh=False)
    geodesic = preprocess(raw_scan, crop_metric="geodesic", **kwargs).mesh
    euclidean = preprocess(raw_scan, crop_metric="euclidean", **kwargs).mesh
    assert igl.doublearea(geodesic.V, geodesic.F).sum() < igl.doublearea(euclidean.V, euclidean.F).sum()


def test_crop_that_cuts_a_landmark_off_is_an_error(raw_scan):
    with pytest.raises(LandmarkError, match="'crop' removed the surface around landmark"):
        preprocess(raw_scan, crop_radius=15.0, crop_metric="euclidean", remesh=False)


# -- bad input ----------------------------------------------------------------


def test_landmark_far_from_the_surface_is_an_error(clean_disk):
    V, F = clean_disk
    marks = _landmarks(V, F)
    marks["nose_tip"] = marks["nose_tip"] + (0.0, 0.0, 20.0)
    distance = np.sqrt(igl.point_mesh_squared_distance(marks["nose_tip"][None], V, F)[0][0])
    with pytest.raises(LandmarkError, match=rf"'nose_tip' is {distance:.3g} from the surface.*tolerance"):
        preprocess(FaceMesh(V, F, marks), remesh=False)
    # a larger tolerance accepts it
    preprocess(FaceMesh(V, F, marks), landmark_tolerance=25.0, remesh=False, clean=False)


def test_default_remeshing_is_the_studys():
    config = PreprocessConfig()
    assert (config.remesh, config.target_vertices, config.remesh_iterations) == (True, 8000, 5)
    # the default vertex count gives way to another remeshing choice, given or not
    assert PreprocessConfig(target_edge_length=1.5).target_vertices is None
    assert PreprocessConfig(remesh=False).target_vertices is None
    assert PreprocessConfig(target_vertices=None).target_vertices is None  # remesh at the mesh's mean edge
    assert PreprocessConfig.from_dict(PreprocessConfig(target_edge_length=1.5).to_dict()).target_edge_length == 1.5


def test_an_override_of_a_remeshing_option_replaces_the_remeshing_choice(clean_disk):
    raw = PreprocessConfig.for_raw_scans(target_edge_length=2.0)
    assert (raw.target_vertices, raw.target_edge_length, raw.remove_spikes) == (None, 2.0, 6.0)
    assert PreprocessConfig.for_raw_scans(remesh=False).target_vertices is None
    V, F = clean_disk
    result = preprocess(FaceMesh(V, F), PreprocessConfig(target_edge_length=2.0, close_holes=20), remesh=False)
    assert result.config == PreprocessConfig(remesh=False, close_holes=20)
    assert "remesh" not in [step.name for step in result.log]


def test_both_targets_is_an_error():
    with pytest.raises(ValueError, match="at most one of target_vertices and target_edge_length"):
        PreprocessConfig(target_vertices=6000, target_edge_length=1.0)


@pytest.mark.parametrize("target", [10, 100_000_000])
def test_absurd_target_is_an_error(clean_disk, target):
    V, F = clean_disk
    with pytest.raises(PreprocessError, match=rf"^scan_07.ply: remesh: target_vertices={target} is absurd"):
        preprocess(FaceMesh(V, F, name="scan_07.ply"), target_vertices=target)


def test_absurd_edge_length_is_an_error(clean_disk):
    V, F = clean_disk
    with pytest.raises(PreprocessError, match="^scan_07.ply: remesh: target_edge_length=.* is absurd"):
        preprocess(FaceMesh(V, F, name="scan_07.ply"), target_edge_length=100.0)


def test_crop_without_nose_tip_is_an_error(clean_disk):
    V, F = clean_disk
    marks = _landmarks(V, F)
    del marks["nose_tip"]
    with pytest.raises(LandmarkError, match="no 'nose_tip' landmark"):
        preprocess(FaceMesh(V, F, marks), crop_radius=30.0, remesh=False)


def test_crop_without_nose_tip_can_be_skipped(clean_disk):
    V, F = clean_disk
    marks = _landmarks(V, F)
    del marks["nose_tip"]
    result = preprocess(FaceMesh(V, F, marks), crop_radius=30.0, crop_without_nose="skip", remesh=False)
    crop = next(step for step in result.log if step.name == "crop")
    assert crop.detail == "no crop: the mesh has no 'nose_tip' landmark"
    assert crop.n_vertices_after == crop.n_vertices_before
    with pytest.raises(ConfigError, match="crop_without_nose must be one of"):
        PreprocessConfig(crop_without_nose="ignore")


def test_the_raw_preset_crops_a_whole_capture_to_150_mm_about_the_nose():
    # a flat disk of radius 200 mm (shoulders and all) with the nose tip at its centre: the preset keeps
    # the surface within 150 mm geodesic distance (Dijkstra on the edges, which errs on the small side)
    V, F = surfaces.flat_disk(200.0, n_vertices=6000, seed=1)
    marks = {"nose_tip": np.zeros(3), "right_eye_outer": np.array([-45.0, 35.0, 0.0]),
             "left_eye_outer": np.array([45.0, 35.0, 0.0])}
    result = preprocess(FaceMesh(V, F, marks), PreprocessConfig.for_raw_scans(remesh=False, upsample=False))
    radius = np.linalg.norm(result.mesh.V[:, :2], axis=1)
    crop = next(step for step in result.log if step.name == "crop")
    assert crop.detail == "kept the surface within geodesic distance 150 of the nose tip"
    assert radius.max() <= 150.0 + 1e-9
    assert radius.max() > 140.0


def test_landmarks_on_different_components_are_an_error(raw_scan):
    fragment_point = raw_scan.V[raw_scan.F[-1]].mean(axis=0)
    mesh = raw_scan.with_landmarks({"left_eye_outer": fragment_point})
    with pytest.raises(LandmarkError, match="different connected components.*left_eye_outer"):
        preprocess(mesh, remesh=False)


def test_non_manifold_mesh_without_repair_fails_in_hole_filling(clean_disk):
    V, F = clean_disk
    edge = F[100, :2]
    V_fin = np.concatenate([V, [V[edge].mean(axis=0) + (0.0, 0.0, 0.5)]])
    F_fin = np.concatenate([F, [[edge[0], edge[1], len(V)]]])
    with pytest.raises(PreprocessError, match="meshing_close_holes failed"):
        preprocess(FaceMesh(V_fin, F_fin), repair_non_manifold=False, remesh=False)
    repaired = preprocess(FaceMesh(V_fin, F_fin), remesh=False)
    assert "removed 1 faces on non-manifold edges" in repaired.log[1].detail


@pytest.mark.parametrize(
    "options, message",
    [
        ({"keep_component": "biggest"}, "keep_component must be one of"),
        ({"crop_metric": "manhattan"}, "crop_metric must be one of"),
        ({"close_holes": 2}, "close_holes must be at least 3, got 2"),
        ({"close_holes": 10.5}, "close_holes must be an integer, got 10.5"),
        ({"crop_radius": -1.0}, "crop_radius must be a finite positive number, got -1.0"),
        ({"target_edge_length": float("nan")}, "target_edge_length must be a finite positive"),
        ({"target_vertices": 0}, "target_vertices must be at least 1, got 0"),
        ({"remesh_iterations": 0}, "remesh_iterations must be at least 1"),
        ({"landmark_tolerance": -0.1}, "landmark_tolerance must be a finite non-negative"),
        ({"clean": "yes"}, "clean must be True or False, got 'yes'"),
        ({"remesh": False, "target_vertices": 6000}, "target_vertices=6000 is set but remesh is False"),
    ],
)
def test_bad_config_values_are_value_errors(options, message):
    with pytest.raises(ValueError, match=message):
        PreprocessConfig(**options)


def test_bad_arguments_are_type_errors(raw_scan):
    with pytest.raises(TypeError, match="unknown pre-processing option 'target_faces'"):
        preprocess(raw_scan, target_faces=1000)
    with pytest.raises(TypeError, match="mesh must be a FaceMesh"):
        preprocess((raw_scan.V, raw_scan.F))
    with pytest.raises(TypeError, match="config must be a PreprocessConfig"):
        preprocess(raw_scan, {"remesh": False})


def test_overrides_replace_config_fields(raw_scan):
    config = PreprocessConfig(close_holes=20, remesh=False)
    result = preprocess(raw_scan, config, keep_component="all")
    assert result.config == PreprocessConfig(close_holes=20, remesh=False, keep_component="all")
    assert connected_components(result.mesh.F, result.mesh.n_vertices)[0] == 2


def test_a_vertex_count_that_cannot_be_met_is_an_error(clean_disk, monkeypatch):
    import tprl.preprocess as module

    monkeypatch.setattr(module, "MAX_REMESH_ROUNDS", 1)
    monkeypatch.setattr(module, "VERTEX_COUNT_AIM", 0.0)
    monkeypatch.setattr(module, "VERTEX_COUNT_TOLERANCE", 1e-6)
    V, F = clean_disk
    with pytest.raises(PreprocessError, match=r"could not reach 3000 vertices .*1 round gave \d+ vertices"):
        preprocess(FaceMesh(V, F), target_vertices=3000)


def test_a_step_that_empties_the_mesh_is_an_error(clean_disk):
    V, F = clean_disk
    nose = {"nose_tip": _landmarks(V, F)["nose_tip"]}
    with pytest.raises(PreprocessError, match="step 'crop' left the mesh empty"):
        preprocess(FaceMesh(V, F, nose), crop_radius=0.01, crop_metric="euclidean", remesh=False)


def test_the_remeshing_surface_check_changes_nothing_on_a_smooth_face(dome_face):
    # the default skips MeshLab's per-operation surface-distance check (it costs ~40% of the
    # pre-processing); the vertices are reprojected onto the input surface either way
    fast = preprocess(dome_face, target_vertices=3000)
    checked = preprocess(dome_face, target_vertices=3000, remesh_check_surface=True)
    np.testing.assert_array_equal(fast.mesh.V, checked.mesh.V)
    np.testing.assert_array_equal(fast.mesh.F, checked.mesh.F)
    with pytest.raises(ValueError, match="remesh_check_surface must be True or False, got 'yes'"):
        PreprocessConfig(remesh_check_surface="yes")


def _with_border_needle(V, F):
    """(V, F) with a zero-area triangle glued to a border edge (three collinear vertices)."""
    loop = igl.boundary_loop(F)
    a, b = int(loop[0]), int(loop[1])
    mid = (V[a] + V[b]) / 2
    V = np.vstack([V, mid])
    return V, np.vstack([F, [[b, a, len(V) - 1]]])


def test_degenerate_faces_left_by_remeshing_are_removed(clean_disk, monkeypatch):
    import tprl.preprocess as pre

    remesh = pre._Run._remesh

    def needle_remesh(self, V, F):
        V, F, detail = remesh(self, V, F)
        V, F = _with_border_needle(V, F)
        return V, F, detail

    monkeypatch.setattr(pre._Run, "_remesh", needle_remesh)
    V, F = clean_disk
    result = preprocess(FaceMesh(V, F, _landmarks(V, F), name="disk"), target_vertices=1500)
    steps = [s.name for s in result.log]
    assert steps[-3:] == ["remesh", "remove_degenerate", "landmarks"]
    V, F = result.mesh.V, result.mesh.F
    assert (igl.doublearea(V, F) / 2).min() > 1e-6 * mean_edge_length(V, F) ** 2
    assert result.log[-2].n_faces_after == result.log[-2].n_faces_before - 1
    from tprl.geodesics import geodesic_distances

    assert np.isfinite(geodesic_distances(V, F, result.mesh.landmark_points(), method="heat")).all()


def test_an_ordinary_remesh_has_no_degenerate_step(processed):
    assert "remove_degenerate" not in [s.name for s in processed.log]


def test_heat_geodesics_on_a_zero_area_face_is_a_geodesic_error(clean_disk):
    from tprl.errors import GeodesicError
    from tprl.geodesics import geodesic_distances

    V, F = _with_border_needle(*clean_disk)
    with pytest.raises(GeodesicError, match="smallest triangle area"):
        geodesic_distances(V, F, np.array([0]), method="heat")


# -- raw scans: spikes, outliers, holes by size, upsampling, unusable scans ------------------


@pytest.fixture(scope="module")
def synthetic():
    """The built-in synthetic face (8,428 vertices, mean edge 2.3 mm)."""
    from tprl.data.synthetic import synthetic_face

    return synthetic_face().mesh


def _plant_spikes(mesh, count, height, *, seed=0, gap=20.0):
    """``mesh`` with ``count`` interior vertices, ``gap`` mm apart and 15 mm from every landmark,
    moved ``height`` along their normal; and the indices of those vertices."""
    V, F = np.array(mesh.V), mesh.F
    border = np.zeros(len(V), dtype=bool)
    border[boundary_edges(F).ravel()] = True
    marks = np.stack(list(mesh.landmarks.values()))
    chosen = []
    for v in np.random.default_rng(seed).permutation(len(V)):
        if border[v] or np.linalg.norm(marks - V[v], axis=1).min() < 15.0:
            continue
        if all(np.linalg.norm(V[v] - V[c]) > gap for c in chosen):
            chosen.append(int(v))
        if len(chosen) == count:
            break
    chosen = np.array(chosen)
    V[chosen] += height * igl.per_vertex_normals(V, F)[chosen]
    return FaceMesh(V, F, mesh.landmarks, name="spiky"), chosen


def _removed_exactly(result, mesh, removed):
    """The result is ``mesh`` without the vertices ``removed`` and their faces, nothing else."""
    keep = np.ones(mesh.n_vertices, dtype=bool)
    keep[removed] = False
    np.testing.assert_array_equal(result.V, mesh.V[keep])
    faces = mesh.F[keep[mesh.F].all(axis=1)]
    np.testing.assert_array_equal(result.F, (np.cumsum(keep) - 1)[faces])


@pytest.mark.parametrize("height, option", [(15.0, {"remove_spikes": 4.0}), (15.0, {"remove_outliers": 3.0}),
                                            (6.0, {"remove_outliers": 3.0})])
def test_spikes_are_removed_and_nothing_else(synthetic, height, option):
    # 15 mm on a 2.2 mm mesh: every edge of a spike is about 7 median edges; 6 mm: under 3,
    # too short for remove_spikes, but the vertex stands 3 ring radii off its neighbours' plane
    spiky, tips = _plant_spikes(synthetic, 5, height)
    result = preprocess(spiky, remesh=False, close_holes=None, **option)
    _removed_exactly(result.mesh, spiky, tips)
    (step,) = [s for s in result.log if s.name == next(iter(option))]
    assert step.n_vertices_before - step.n_vertices_after == 5
    assert step.detail.startswith("removed ")


def test_short_spikes_pass_the_edge_test_and_are_caught_as_outliers(synthetic):
    spiky, tips = _plant_spikes(synthetic, 5, 6.0)
    result = preprocess(spiky, remesh=False, close_holes=None, remove_spikes=4.0, remove_outliers=3.0)
    outliers, spikes = (s for s in result.log if s.name.startswith("remove_"))
    assert spikes.detail.startswith("no triangle has an edge longer than 4 times the median")
    assert outliers.n_vertices_before - outliers.n_vertices_after == 5
    _removed_exactly(result.mesh, spiky, tips)


def test_a_spike_beside_the_border_leaves_no_non_manifold_vertex(bumpy):
    V, F = bumpy
    border = np.unique(boundary_edges(F))
    # an interior vertex whose removal would leave a border neighbour with two fans (a bow tie)
    for v in np.setdiff1d(np.unique(F[np.isin(F, border).any(axis=1)]), border):
        left = F[~(F == v).any(axis=1)]
        if not igl.is_vertex_manifold(left)[np.unique(left)].all():
            break
    else:
        pytest.fail("no vertex beside the border makes a bow tie")
    V = V.copy()
    V[v] += 15.0 * igl.per_vertex_normals(V, F)[v]
    result = preprocess(FaceMesh(V, F), remove_spikes=4.0, remesh=False, close_holes=None)
    assert "splitting the non-manifold vertices it left" in result.log[2].detail
    assert igl.is_vertex_manifold(result.mesh.F).all()
    assert result.mesh.n_vertices == len(V)  # the spike went (-1), one vertex was split in two (+1)


def _raw_cleaning(result):
    return [s for s in result.log if s.name in ("remove_spikes", "remove_outliers")]


@pytest.mark.parametrize("fixture", ["synthetic", "dome_face", "bumpy"])
def test_clean_built_in_faces_lose_nothing_to_the_raw_scan_cleaning(request, fixture):
    mesh = request.getfixturevalue(fixture)
    if isinstance(mesh, tuple):
        mesh = FaceMesh(*mesh)
    result = preprocess(mesh, PreprocessConfig.for_raw_scans(remesh=False))
    assert [s.name for s in _raw_cleaning(result)] == ["remove_outliers", "remove_spikes"]
    for step in _raw_cleaning(result):
        assert step.detail.startswith("no ")
    np.testing.assert_array_equal(result.mesh.V, mesh.V)
    np.testing.assert_array_equal(result.mesh.F, mesh.F)


@pytest.mark.sfm
def test_a_surrey_face_loses_nothing_to_the_raw_scan_cleaning(sfm_dir):
    pytest.importorskip("eos")
    from tprl.data.sfm import sfm_population

    mesh = sfm_population(1, sfm_dir=sfm_dir)[0].mesh
    result = preprocess(mesh, PreprocessConfig.for_raw_scans(remesh=False))
    for step in _raw_cleaning(result):
        assert (step.n_vertices_before, step.n_faces_before) == (step.n_vertices_after, step.n_faces_after)


@pytest.fixture(scope="module")
def holed_fine_disk():
    """A fine bumpy disk (mean edge 1.4 mm) with an elliptic 30 x 12 mm hole, a round 40 mm hole
    (both of more than 30 boundary edges) and a round 5 mm one (fewer)."""
    V, F = surfaces.bumpy_disk(60.0, n_vertices=8000, seed=2)
    C = V[F].mean(axis=1)
    x, y = C[:, 0], C[:, 1]
    eye = ((x + 28.0) / 15.0) ** 2 + (y / 6.0) ** 2 < 1.0
    big = np.hypot(x - 20.0, y) < 20.0
    small = np.hypot(x + 28.0, y + 30.0) < 2.5
    return FaceMesh(V, F[~(eye | big | small)], name="holed")


def _holes(mesh):
    """Boundary loops other than the outer border (the longest), as (centre x, y, number of edges)."""
    loops = sorted(igl.boundary_loop_all(mesh.F), key=len)
    outer = loops.pop()
    assert np.hypot(mesh.V[outer, 0], mesh.V[outer, 1]).min() > 59.0
    return [(*np.round(mesh.V[loop, :2].mean(axis=0)), len(loop)) for loop in loops]


def test_the_holes_of_the_fine_disk(holed_fine_disk):
    holes = _holes(holed_fine_disk)
    assert [(x, y) for x, y, _ in holes] == [(-28.0, -30.0), (-28.0, 0.0), (20.0, 0.0)]
    assert [n > 30 for _, _, n in holes] == [False, True, True]


def test_close_holes_diameter_fills_an_eye_hole_but_not_a_larger_one(holed_fine_disk):
    result = preprocess(holed_fine_disk, close_holes=None, close_holes_diameter=25.0, remesh=False)
    assert [(x, y) for x, y, _ in _holes(result.mesh)] == [(20.0, 0.0)]
    (step,) = [s for s in result.log if s.name == "close_holes"]
    assert step.detail.startswith("closed 2 of 2 holes of at most diameter 25")
    assert "1 larger holes left open" in step.detail
    # the edge count alone (the default, 30) closes only the small hole on this fine mesh
    by_edges = preprocess(holed_fine_disk, remesh=False)
    assert [(x, y) for x, y, _ in _holes(by_edges.mesh)] == [(-28.0, 0.0), (20.0, 0.0)]


def test_either_criterion_fills_a_hole_and_never_the_border(holed_fine_disk):
    # 10 mm is below the eye hole's 19 mm, but 30 edges take the small hole
    both = preprocess(holed_fine_disk, close_holes=30, close_holes_diameter=10.0, remesh=False)
    assert [(x, y) for x, y, _ in _holes(both.mesh)] == [(-28.0, 0.0), (20.0, 0.0)]
    everything = preprocess(holed_fine_disk, close_holes=None, close_holes_diameter=1000.0, remesh=False)
    assert _holes(everything.mesh) == []  # _holes checks that the outer border is still there


def test_upsample_brings_a_coarse_remeshing_closer_to_the_surface():
    # a 750-vertex bumpy disk (mean edge 4.7 mm) remeshed to 3,000 vertices (edge 2.3 mm); the
    # surface is known: z = f(x, y).  Measured: 0.084 mm mean |z error| without, 0.029 with.
    def z_error(mesh):
        x, y = mesh.V[:, 0] / 60.0, mesh.V[:, 1] / 60.0
        z = 8.0 * (2.0 * (1 - x**2 - y**2) + 0.5 * np.sin(3 * np.pi * x) * np.cos(2 * np.pi * y))
        return float(np.abs(mesh.V[:, 2] - z).mean())

    coarse = FaceMesh(*surfaces.bumpy_disk(60.0, n_vertices=800, seed=3))
    plain = preprocess(coarse, target_vertices=3000)
    raw = preprocess(coarse, PreprocessConfig.for_raw_scans(target_vertices=3000))
    assert [s.name for s in raw.log] == ["clean", "repair_non_manifold", "remove_outliers", "remove_spikes",
                                         "keep_component", "close_holes", "close_holes_near", "crop", "upsample",
                                         "remesh", "landmarks"]
    steps = {step.name: step for step in raw.log}
    assert steps["crop"].detail == "no crop: the mesh has no 'nose_tip' landmark"
    assert steps["upsample"].detail.startswith("LS3 Loop subdivision, 1 iteration")
    for result in (plain, raw):
        assert abs(result.mesh.n_vertices - 3000) <= 0.05 * 3000
    assert z_error(raw.mesh) < 0.5 * z_error(plain.mesh)


def test_upsample_changes_nothing_on_a_fine_enough_mesh(clean_disk):
    mesh = FaceMesh(*clean_disk)  # mean edge 2.0 mm, remeshed to edges of 2.6 mm
    plain = preprocess(mesh, target_vertices=2000)
    upsampled = preprocess(mesh, target_vertices=2000, upsample=True)
    (step,) = [s for s in upsampled.log if s.name == "upsample"]
    assert step.detail.endswith("no subdivision needed")
    np.testing.assert_array_equal(plain.mesh.V, upsampled.mesh.V)
    # without a remeshing target there is nothing to aim at
    assert "upsample" not in [s.name for s in preprocess(mesh, upsample=True, remesh=False).log]


def test_a_scan_too_small_after_cleaning_is_an_error(clean_disk):
    # the landmarks sit on a 15 mm patch; a large fragment beside it goes with keep_component
    V, F = surfaces.bumpy_disk(15.0, n_vertices=600, seed=4)
    V_big, F_big = clean_disk
    mesh = FaceMesh(np.concatenate([V, V_big + (200.0, 0.0, 0.0)]), np.concatenate([F, F_big + len(V)]),
                    {"nose_tip": _point_on_surface(V, F, (0.0, 0.0))}, name="scans/s01.obj")
    preprocess(mesh, remesh=False)  # without min_area, a small patch is fine
    with pytest.raises(PreprocessError, match=r"^scans/s01\.obj: unusable scan after cleaning: its area is "
                                              r"\d+, below min_area=2000 .*keep_component \d+ -> \d+"):
        preprocess(mesh, PreprocessConfig.for_raw_scans(remesh=False))


def test_a_scan_with_too_few_vertices_is_an_error():
    V, F = surfaces.flat_disk(60.0, n_vertices=60)
    with pytest.raises(PreprocessError, match=r"^tiny: unusable scan after cleaning: \d\d vertices are left, "
                                              r"fewer than 100"):
        preprocess(FaceMesh(V, F, name="tiny"), min_area=1.0, remesh=False)


@pytest.mark.parametrize(
    "options, message",
    [
        ({"remove_spikes": 1.0}, "remove_spikes must be a ratio to the median edge length greater than 1"),
        ({"remove_spikes": -4.0}, "remove_spikes must be a finite positive number, got -4.0"),
        ({"remove_outliers": 0}, "remove_outliers must be a finite positive number, got 0.0"),
        ({"remove_outliers": float("inf")}, "remove_outliers must be a finite positive number"),
        ({"close_holes_diameter": "25"}, "close_holes_diameter must be a number, got '25'"),
        ({"min_area": -1.0}, "min_area must be a finite positive number, got -1.0"),
        ({"upsample": 1}, "upsample must be True or False, got 1"),
    ],
)
def test_bad_raw_scan_options_are_value_errors(options, message):
    with pytest.raises(ValueError, match=message):
        PreprocessConfig(**options)
    with pytest.raises(ValueError, match=message):
        PreprocessConfig.for_raw_scans(**options)


def test_the_raw_scan_preset():
    config = PreprocessConfig.for_raw_scans(target_vertices=8000, remove_spikes=None)
    assert config == PreprocessConfig(remove_outliers=3.0, close_holes_diameter=25.0, close_holes_near=10.0,
                                      upsample=True, min_area=2000.0, crop_radius=150.0,
                                      crop_without_nose="skip", target_vertices=8000)
    with pytest.raises(TypeError, match="unknown pre-processing option 'spikes'"):
        PreprocessConfig.for_raw_scans(spikes=4.0)


def test_remeshing_rounds_close_in_on_the_vertex_count():
    from tprl.preprocess import _next_edge_length

    def count(length):  # a count that goes exactly as 1 / length^2
        return 8000.0 * (1.5 / length) ** 2

    first = [(2.0, count(2.0))]
    assert _next_edge_length(first, 8000) == pytest.approx(1.5)  # the 1 / length^2 correction
    # once bracketed (one above, one below), the next length is interpolated between the two in log-log,
    # exact for a power law, and never outside the bracket
    tried = [(1.4, count(1.4)), (1.7, count(1.7)), (1.3, count(1.3))]
    assert _next_edge_length(tried, 8000) == pytest.approx(1.5)
    swinging = [(1.45, 8400.0), (1.55, 7500.0)]
    assert 1.45 < _next_edge_length(swinging, 8000) < 1.55
