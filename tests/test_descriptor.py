"""3PRL points: analytic truth, invariance, masks, baselines, bad input, saving."""

from __future__ import annotations

import numpy as np
import pytest

from tprl import surfaces
from tprl.cli import main
from tprl.descriptor import DescriptorConfig, describe, describe_stages, landmark_solver, load_descriptor
from tprl.errors import TprlError
from tprl.io import write_landmarks, write_mesh
from tprl.mesh import FaceMesh

FLAT_REFERENCES = {"right_eye_outer": [-20.0, 15.0, 0.0], "left_eye_outer": [20.0, 15.0, 0.0],
                   "nose_tip": [0.0, -10.0, 0.0]}


@pytest.fixture(scope="module")
def flat_face():
    V, F = surfaces.flat_disk(50.0, n_vertices=4000, seed=1)
    return FaceMesh(V, F, FLAT_REFERENCES, name="flat disk")


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_exact_points_on_a_flat_disk_are_on_their_level_and_half_plane(flat_face):
    """On a plane the potentials are Euclidean distances: U3(p) = lambda_k, and p on half-plane j."""
    d = describe(flat_face, geodesic="exact", levels=10, lines=24, alpha=60.0)
    refs = np.array(list(FLAT_REFERENCES.values()))
    assert d.n_found > 0.8 * d.mask.size
    up, side, axis = d.frame
    for k, j in zip(*np.nonzero(d.mask)):
        p = d.points[k, j]
        u3 = np.linalg.norm(refs - p, axis=1).sum()
        assert u3 == pytest.approx(d.level_values[k], rel=0.005)
        x = p - d.center
        direction = np.cos(d.angles[j]) * up + np.sin(d.angles[j]) * side
        normal = np.cos(d.angles[j]) * side - np.sin(d.angles[j]) * up
        assert abs(x @ normal) < 1e-9
        assert x @ direction > 0
    # the levels are at the paper's values
    np.testing.assert_allclose(d.level_values, d.meta["potential_min"] + 60.0 * np.arange(1, 11) / 10)


def test_rigid_motion_moves_the_points_with_the_face(dome_face, rng):
    R, t = _rotation(rng), rng.normal(size=3) * 100
    moved = FaceMesh(dome_face.V @ R.T + t, dome_face.F,
                     {k: v @ R.T + t for k, v in dome_face.landmarks.items()}, name="moved")
    for extract in ("exact", "band"):
        a = describe(dome_face, extract=extract)
        b = describe(moved, extract=extract)
        np.testing.assert_array_equal(a.mask, b.mask)
        size = np.ptp(dome_face.V, axis=0).max()
        err = np.abs(b.points_valid() - (a.points_valid() @ R.T + t)).max()
        assert err < 1e-6 * size, f"{extract}: moved by {err}"
        np.testing.assert_allclose(b.center, a.center @ R.T + t, atol=1e-6 * size)


def test_reordering_vertices_changes_nothing(dome_face, rng):
    perm = rng.permutation(dome_face.n_vertices)
    inverse = np.argsort(perm)
    F = inverse[dome_face.F][rng.permutation(dome_face.n_faces)]
    shuffled = FaceMesh(dome_face.V[perm], F, dome_face.landmarks, name="shuffled")
    a, b = describe(dome_face), describe(shuffled)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_allclose(b.points_valid(), a.points_valid(), atol=1e-9)


def test_band_points_are_near_the_exact_points(dome_face):
    exact = describe(dome_face, extract="exact")
    band = describe(dome_face, extract="band")
    both = exact.mask & band.mask
    assert both.sum() > 0.9 * exact.mask.sum()
    gap = np.linalg.norm(exact.points[both] - band.points[both], axis=1)
    h = band.meta["eps_p"]  # the mean edge length (eps_p's default)
    assert np.median(gap) < h
    assert np.mean(gap < 2 * h) > 0.9


def test_missing_intersections_are_masked(dome_face):
    """Cut away the left part of the face: radial curves there leave the mesh before the outer levels."""
    V, F = dome_face.V, dome_face.F
    keep = (V[F, 0] < 38.0).all(axis=1)
    cropped = FaceMesh(V, F[keep], dome_face.landmarks, name="cropped").remove_unreferenced()
    full = describe(dome_face, alpha=120.0)
    cut = describe(cropped, alpha=120.0)
    assert cut.n_missing > full.n_missing
    lost = full.mask & ~cut.mask
    assert lost.any()
    # the lost points are on the cut side, and the mask is exactly where the points are NaN
    assert np.all(full.points[lost][:, 0] > 30.0)
    np.testing.assert_array_equal(np.isfinite(cut.points).all(axis=2), cut.mask)


def test_alpha_choices(dome_face):
    boundary = describe(dome_face, alpha="boundary")
    literal = describe(dome_face, alpha="max")
    assert literal.level_values[-1] > boundary.level_values[-1]
    assert literal.n_missing > boundary.n_missing  # the paper's max puts the top levels beyond most curves


def test_unipolar_baseline_is_centred_on_the_nose_tip(dome_face):
    d = describe(dome_face, reference=("nose_tip",))
    h = d.meta["eps_p"]
    assert np.linalg.norm(d.center - dome_face.landmarks["nose_tip"]) < 2 * h
    assert d.n_found > 0.9 * d.mask.size


def test_surface_axis_is_the_local_normal_and_moves_with_the_face(flat_face, dome_face, rng):
    d = describe(flat_face, axis="surface", geodesic="dijkstra", levels=5, lines=8)
    np.testing.assert_allclose(np.abs(d.frame[2]), [0, 0, 1], atol=1e-9)  # the plane's normal
    R, t = _rotation(rng), rng.normal(size=3) * 100
    moved = FaceMesh(dome_face.V @ R.T + t, dome_face.F,
                     {k: v @ R.T + t for k, v in dome_face.landmarks.items()})
    a = describe(dome_face, reference=("nose_tip",), axis="surface")
    b = describe(moved, reference=("nose_tip",), axis="surface")
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_allclose(b.points_valid(), a.points_valid() @ R.T + t, atol=1e-6 * 120)


def test_level_and_radial_baselines(dome_face):
    stages = describe_stages(dome_face)
    levels = describe(dome_face, representation="levels")
    radial = describe(dome_face, representation="radial")
    assert levels.points.shape == radial.points.shape == (20, 36, 3)
    # level samples lie on the exact level curve: the interpolated U3 there is lambda_k
    import igl

    _, faces, closest = igl.point_mesh_squared_distance(levels.points_valid(), dome_face.V, dome_face.F)
    tri = dome_face.V[dome_face.F[faces]]
    bary = igl.barycentric_coordinates(closest, tri[:, 0].copy(), tri[:, 1].copy(), tri[:, 2].copy())
    u3 = (bary * stages.potential[dome_face.F[faces]]).sum(axis=1)
    k = np.nonzero(levels.mask)[0]
    np.testing.assert_allclose(u3, levels.level_values[k], rtol=1e-6)
    # radial samples lie on their half-planes
    up, side, _ = radial.frame
    for k, j in zip(*np.nonzero(radial.mask)):
        normal = np.cos(radial.angles[j]) * side - np.sin(radial.angles[j]) * up
        assert abs((radial.points[k, j] - radial.center) @ normal) < 1e-9


def test_save_and_load_round_trip(dome_face, tmp_path):
    d = describe(dome_face, levels=8, lines=12, alpha=50.0)
    d.save(tmp_path / "d.npz")
    e = load_descriptor(tmp_path / "d.npz")
    np.testing.assert_array_equal(e.points, d.points)
    np.testing.assert_array_equal(e.mask, d.mask)
    assert e.config == d.config and e.version == d.version
    assert e.meta["mesh"] == "dome"
    with np.load(tmp_path / "d.npz", allow_pickle=False) as data:
        assert data["points"].shape == (8, 12, 3) and data["mask"].dtype == bool


def test_load_refuses_other_files(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(TprlError, match="not a tprl descriptor"):
        load_descriptor(tmp_path / "x.npz")
    (tmp_path / "y.npz").write_bytes(b"garbage")
    with pytest.raises(TprlError, match="cannot read a descriptor"):
        load_descriptor(tmp_path / "y.npz")


@pytest.mark.parametrize("overrides, error, message", [
    ({"levels": 0}, ValueError, "levels must be an integer from 1 to 1000, got 0"),
    ({"lines": 5000}, ValueError, "lines must be an integer from 1 to 3600"),
    ({"geodesic": "fmm"}, ValueError, "geodesic must be one of"),
    ({"alpha": -3.0}, ValueError, "alpha span must be a positive"),
    ({"colour": 1}, TypeError, "unknown descriptor option 'colour'"),
])
def test_bad_config(dome_face, overrides, error, message):
    with pytest.raises(error, match=message):
        describe(dome_face, **overrides)


def test_options_written_as_text_are_read():
    """A flag's value arrives as text: a span of alpha, landmark names comma-separated."""
    from tprl.descriptor import DescriptorConfig

    assert DescriptorConfig(alpha="100").alpha == 100.0 and DescriptorConfig(alpha="max").alpha == "max"
    assert DescriptorConfig(reference="nose_tip, right_eye_outer").reference == ("nose_tip", "right_eye_outer")
    with pytest.raises(ValueError, match="alpha must be 'boundary', 'max' or a span in mm, got 'far'"):
        DescriptorConfig(alpha="far")


def test_bad_reference_points(dome_face):
    marks = dict(dome_face.landmarks)
    marks["left_eye_outer"] = marks["right_eye_outer"]
    with pytest.raises(TprlError, match="coincide"):
        describe(dome_face.with_landmarks(marks))
    V = dome_face.V
    collinear = {"right_eye_outer": [-20.0, 0, 0], "left_eye_outer": [20.0, 0, 0], "nose_tip": [5.0, 0, 0]}
    flat = FaceMesh(*surfaces.flat_disk(50.0, n_vertices=1000), collinear)
    with pytest.raises(TprlError, match="collinear"):
        describe(flat)
    with pytest.raises(TprlError, match="no landmark 'left_eye_outer' .*describe needs"):
        describe(FaceMesh(dome_face.V, dome_face.F, {"right_eye_outer": V[0]}))


def test_level_zero_set_on_the_border(dome_face):
    V = dome_face.V
    rim = np.flatnonzero(np.linalg.norm(V[:, :2], axis=1) > 59.9)
    marks = {"right_eye_outer": V[rim[0]], "left_eye_outer": V[rim[1]], "nose_tip": V[rim[2]]}
    with pytest.raises(TprlError, match="touches the mesh boundary|not above the minimum|collinear"):
        describe(dome_face.with_landmarks(marks))


def test_band_eps_too_small_says_what_to_use(dome_face):
    with pytest.raises(TprlError, match=r"catches no vertex .* try eps of about"):
        describe(dome_face, extract="band", eps=1e-6)
    with pytest.raises(TprlError, match=r"catches no vertex on radial curve .* try eps_p of about"):
        describe(dome_face, extract="band", eps_p=1e-9)


def test_cli_describe_writes_points_mask_and_figure(dome_face, tmp_path, capsys):
    write_mesh(tmp_path / "face.ply", dome_face)
    write_landmarks(tmp_path / "face.lmk", dome_face.landmarks)
    out, fig = tmp_path / "face.npz", tmp_path / "face.png"
    assert main(["describe", str(tmp_path / "face.ply"), "--landmarks", str(tmp_path / "face.lmk"),
                 "-o", str(out), "--no-preprocess", "--levels", "10", "--lines", "18", "--figure", str(fig)]) == 0
    line = capsys.readouterr().out.strip()
    assert "points found" in line and "missing" in line and line.count("\n") == 0
    with np.load(out, allow_pickle=False) as data:
        assert data["points"].shape == (10, 18, 3) and data["mask"].shape == (10, 18)
    from PIL import Image

    image = np.asarray(Image.open(fig).convert("L"), dtype=float)
    assert image.shape[0] > 200 and image.shape[1] > 200 and image.std() > 10  # not blank


def test_cli_describe_refuses_bad_landmarks(dome_face, tmp_path, capsys):
    write_mesh(tmp_path / "face.ply", dome_face)
    (tmp_path / "bad.lmk").write_text("1 2 3\n4 5 6\n")
    out = tmp_path / "face.npz"
    assert main(["describe", str(tmp_path / "face.ply"), "--landmarks", str(tmp_path / "bad.lmk"),
                 "-o", str(out)]) == 2
    assert "bad.lmk" in capsys.readouterr().err
    assert not out.exists()


def test_cli_describe_reads_option_values_and_refuses_bad_ones(dome_face, tmp_path, capsys):
    from tprl.descriptor import DescriptorConfig

    write_mesh(tmp_path / "face.ply", dome_face)
    write_landmarks(tmp_path / "face.lmk", dome_face.landmarks)
    common = ["describe", str(tmp_path / "face.ply"), "--landmarks", str(tmp_path / "face.lmk"), "-o",
              str(tmp_path / "face.npz"), "--levels", "6", "--lines", "8"]
    assert main([*common, "--no-preprocess", "--alpha", "20"]) == 0
    assert load_descriptor(tmp_path / "face.npz").config == DescriptorConfig(levels=6, lines=8, alpha=20.0)
    assert main([*common, "--no-preprocess", "--alpha", "far"]) == 2
    assert "alpha must be 'boundary', 'max' or a span in mm, got 'far'" in capsys.readouterr().err
    assert main([*common, "--no-preprocess", "--target-vertices", "3000"]) == 2
    assert "cannot go with --no-preprocess" in capsys.readouterr().err


def test_up_from_the_nose_tip_for_the_eye_corners_alone(dome_face, rng):
    """With the eye corners alone, "up" from the nose tip still points towards the eyes, and is rigid."""
    d = describe(dome_face, reference=("right_eye_outer", "left_eye_outer"), up="nose")
    up = d.frame[0]
    eyes = 0.5 * (dome_face.landmarks["right_eye_outer"] + dome_face.landmarks["left_eye_outer"])
    towards = eyes - dome_face.landmarks["nose_tip"]
    assert up @ towards / np.linalg.norm(towards) > 0.8
    R, t = _rotation(rng), rng.normal(size=3) * 100
    moved = FaceMesh(dome_face.V @ R.T + t, dome_face.F, {k: v @ R.T + t for k, v in dome_face.landmarks.items()})
    e = describe(moved, reference=("right_eye_outer", "left_eye_outer"), up="nose")
    np.testing.assert_allclose(e.points_valid(), d.points_valid() @ R.T + t, atol=1e-6 * 120)
    with pytest.raises(ValueError, match="up must be one of center, nose"):
        describe(dome_face, up="chin")


def test_reference_points_that_coincide_are_named(dome_face):
    marks = dict(dome_face.landmarks)
    marks["left_eye_outer"] = marks["right_eye_outer"].copy()  # one vertex index given twice, say
    with pytest.raises(TprlError, match="the reference points right_eye_outer and left_eye_outer coincide"):
        describe(dome_face.with_landmarks(marks))


def test_one_solver_describes_a_face_every_way(flat_face, setup_counts):
    base = DescriptorConfig(levels=8, lines=12)
    configs = [base, DescriptorConfig(levels=8, lines=12, representation="levels"),
               DescriptorConfig(levels=8, lines=12, representation="radial"),
               DescriptorConfig(levels=8, lines=12, reference=("nose_tip",), axis="surface")]
    own = [describe(flat_face, c) for c in configs]
    setup_counts.update(heat=0, dijkstra=0)  # count from here: the shared solver's set-ups only
    solver = landmark_solver(flat_face, base)
    shared = [describe(flat_face, c, solver=solver) for c in configs]
    assert setup_counts["heat"] == 1 and solver.setups == 1
    for a, b in zip(own, shared):  # describe alone inserts the same three points: the same descriptors
        np.testing.assert_array_equal(a.points, b.points)
    # the unipolar potential is the three-polar one's nose-tip row: one refined mesh for both
    three = describe_stages(flat_face, base, solver=solver)
    nose = describe_stages(flat_face, configs[3], solver=solver)
    np.testing.assert_array_equal(nose.potentials[0], three.potentials[2])


def test_a_solver_of_another_method_or_mesh_is_refused(flat_face, dome_face):
    solver = landmark_solver(flat_face, geodesic="dijkstra")
    with pytest.raises(ValueError, match="the solver computes dijkstra geodesics, the config asks for heat, "
                                         "heat_time_factor 1"):
        describe(flat_face, solver=solver)
    with pytest.raises(ValueError, match=r"another mesh \(3823 vertices\) than dome \(5705 vertices\)"):
        describe(dome_face, geodesic="dijkstra", solver=solver)
    moved = FaceMesh(flat_face.V + [0.0, 0.0, 1.0], flat_face.F, flat_face.landmarks, name="moved")
    with pytest.raises(ValueError, match="another mesh"):
        describe(moved, geodesic="dijkstra", solver=solver)
    with pytest.raises(ValueError, match="give potentials or a solver, not both"):
        describe_stages(flat_face, geodesic="dijkstra", solver=solver, potentials=np.zeros((3, 4000)))


@pytest.mark.parametrize("method", ["heat", "dijkstra"])
def test_a_study_scan_described_every_way_costs_one_setup(setup_counts, tmp_path, method):
    from tprl.study import StudyConfig, _describe_scan, load_source

    config = StudyConfig.from_options(subjects=1, expressions=("NE",), target_vertices=3000, geodesic=method,
                                      cache_dir=str(tmp_path))
    data = load_source(config)
    _, described, _, _ = _describe_scan(data, 0, config)
    assert set(described) == {"3prl", "baseline_levels", "baseline_radial", "baseline_unipolar"}
    assert setup_counts == {"heat": int(method == "heat"), "dijkstra": int(method == "dijkstra")}
    _describe_scan(data, 0, config)  # again: every potential from the cache, no set-up
    assert sum(setup_counts.values()) == 1
