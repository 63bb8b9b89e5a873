"""The region baseline (tprl.regions): which vertices are rigid, and distances between regions."""

from __future__ import annotations

import functools
import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import tprl
from tprl.data.synthetic import ANNOTATION_GROUPS, synthetic_population
from tprl.distances import canonical_points
from tprl.errors import TprlError
from tprl.mesh import FaceMesh
from tprl.preprocess import PreprocessConfig, preprocess
from tprl.regions import RegionConfig, region_icp_distance, region_points, rigid_region

#: The study's resolution: the distances are compared as the study would compute them.
TARGET_VERTICES = 8000
#: Remeshing iterations (the study does 5): with 10 the remeshing of a moved scan lands on the same vertices
#: to 1e-6 mm, which the rigid-motion test needs; with 5 a few vertices land up to 5e-4 mm apart.
REMESH_ITERATIONS = 10


@pytest.fixture(scope="module")
def population():
    return synthetic_population(2, seed=0)


def _scan(population, subject, expression, intensity):
    return population.select(subjects=[subject], expressions=[expression], intensities=[intensity])[0]


@pytest.fixture(scope="module")
def raw(population):
    """Un-preprocessed scans of subject 1 (same vertices in every scan): NE, HA4, SU4."""
    subject = population.subjects[0]
    return {e: _scan(population, subject, e, 0 if e == "NE" else 4) for e in ("NE", "HA", "SU")}


@pytest.fixture(scope="module")
def raw_neutral(raw):
    """The raw neutral scan, its descriptor and its vertices and reference points in the canonical frame."""
    scan = raw["NE"]
    d = tprl.describe(scan.mesh)
    P = canonical_points(scan.mesh.V, d.center, d.frame)
    R = canonical_points(d.reference_points, d.center, d.frame)
    return scan, d, P, R, rigid_region(P, R)


def _prepared(mesh):
    mesh = preprocess(mesh, PreprocessConfig(target_vertices=TARGET_VERTICES, remesh_iterations=REMESH_ITERATIONS)).mesh
    return mesh, tprl.describe(mesh)


@pytest.fixture(scope="module")
def faces(population):
    """Pre-processed and described: NE and HA4 of both subjects, keyed (subject index, expression)."""
    out = {}
    for i, subject in enumerate(population.subjects):
        for e in ("NE", "HA"):
            out[i, e] = _prepared(_scan(population, subject, e, 0 if e == "NE" else 4).mesh)
    return out


def _region(face):
    mesh, d = face
    return region_points(mesh.V, d)


# --- which vertices are in the region -------------------------------------------------

def _near(V, point, radius):
    return np.flatnonzero(np.linalg.norm(V - point, axis=1) <= radius)


def test_region_holds_nose_tip_eye_corners_and_brows(raw_neutral):
    scan, _, _, _, mask = raw_neutral
    V = scan.mesh.V
    for name in ("nose_tip", "right_eye_outer", "left_eye_outer", "right_eye_inner", "left_eye_inner"):
        near = _near(V, scan.landmarks[name], 4.0)
        assert len(near) > 0 and mask[near].all(), name
    for group in ("right_brow", "left_brow", "nose_right", "nose_left"):
        start, stop = ANNOTATION_GROUPS[group]
        for point in scan.annotation[start:stop]:
            assert mask[np.argmin(np.linalg.norm(V - point, axis=1))], group


def test_region_leaves_out_mouth_lower_cheeks_and_chin(raw_neutral):
    scan, _, _, _, mask = raw_neutral
    V = scan.mesh.V
    lips = np.concatenate([scan.annotation[slice(*ANNOTATION_GROUPS[g])] for g in ("outer_lips", "inner_lips")])
    for point in lips:
        assert not mask[_near(V, point, 10.0)].any()
    # The synthetic faces are frontal (y up): nothing below the base of the nostrils is rigid,
    # so the upper lip, the mouth, the cheeks beside it and the chin are all out.
    nostril_base = scan.annotation[slice(*ANNOTATION_GROUPS["nostrils"]), 1].min()
    assert V[mask, 1].min() > nostril_base
    mouth_height = lips[:, 1].max()
    assert (V[:, 1] < mouth_height).sum() > 1000 and not mask[V[:, 1] < mouth_height].any()
    # Cheeks at the height of the nose tip, beside the alae, are out as well.
    tip = scan.landmarks["nose_tip"]
    cheeks = (np.abs(V[:, 1] - tip[1]) < 5) & (np.abs(V[:, 0] - tip[0]) > 40)
    assert cheeks.sum() > 50 and not mask[cheeks].any()


def test_region_vertices_move_less_than_the_face(raw, raw_neutral):
    _, d, P, _, mask = raw_neutral
    for expression, ratio in (("HA", 0.5), ("SU", 0.85)):
        moved = canonical_points(raw[expression].mesh.V, d.center, d.frame)
        displacement = np.linalg.norm(moved - P, axis=1)
        assert displacement.mean() > 3.0  # a strong expression
        assert displacement[mask].mean() < ratio * displacement.mean(), expression


def test_mask_is_invariant_to_rigid_motion_and_vertex_order(raw_neutral, rng):
    scan, _, P, R, mask = raw_neutral
    # in the scan's own coordinates or in the canonical frame: the same vertices
    world = rigid_region(scan.mesh.V, scan.mesh.landmark_points())
    np.testing.assert_array_equal(world, mask)
    Q = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-200, 200, 3)
    np.testing.assert_array_equal(rigid_region(P @ Q.T + t, R @ Q.T + t), mask)
    order = rng.permutation(len(P))
    np.testing.assert_array_equal(rigid_region(P[order], R), mask[order])


def test_default_region_is_a_third_of_the_face(faces):
    for face in faces.values():
        n = len(_region(face))
        assert 0.2 * face[0].n_vertices < n < 0.45 * face[0].n_vertices


# --- distances between regions --------------------------------------------------------

def test_region_distance_is_invariant_to_rigid_motion_of_the_scan(population, faces, rng):
    """Move the raw scan, run the whole pipeline again: the same region and the same distance."""
    scan = _scan(population, population.subjects[0], "NE", 0)
    Q = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-200, 200, 3)

    def move(X):
        return np.asarray(X) @ Q.T + t

    mesh = scan.mesh
    moved = FaceMesh(move(mesh.V), mesh.F, {k: move(p) for k, p in mesh.landmarks.items()}, mesh.name)
    A, A_moved = _region(faces[0, "NE"]), _region(_prepared(moved))
    assert A_moved.shape == A.shape
    np.testing.assert_allclose(A_moved, A, atol=1e-6)
    B = _region(faces[0, "HA"])
    np.testing.assert_allclose(region_icp_distance(A_moved, B), region_icp_distance(A, B), rtol=1e-6)


def test_same_subject_is_closer_than_another_subject(faces):
    regions = {key: _region(face) for key, face in faces.items()}
    for subject, other in ((0, 1), (1, 0)):
        same = region_icp_distance(regions[subject, "NE"], regions[subject, "HA"])
        different = region_icp_distance(regions[subject, "NE"], regions[other, "HA"])
        assert same < different, (subject, same, different)


def test_region_distance_of_a_region_to_itself_is_zero(faces):
    A = _region(faces[0, "NE"])
    assert region_icp_distance(A, A) == pytest.approx(0.0, abs=1e-9)


def test_region_distance_pickles_for_parallel_workers(faces):
    A, B = _region(faces[0, "NE"]), _region(faces[1, "NE"])
    for metric in (region_icp_distance, functools.partial(region_icp_distance, icp_points=500)):
        again = pickle.loads(pickle.dumps(metric))
        assert again(A, B) == metric(A, B) > 0


def test_icp_points_none_uses_every_point(faces):
    A, B = _region(faces[0, "NE"]), _region(faces[0, "HA"])
    assert np.isfinite(region_icp_distance(A, B, icp_points=None))


# --- bad arguments and bad data -------------------------------------------------------

@pytest.mark.parametrize("field, value, match", [
    ("nose_radius", 0, "nose_radius must be a finite positive number of mm"),
    ("nose_radius", float("nan"), "nose_radius must be a finite positive"),
    ("nose_base", -1.0, "nose_base must be a finite non-negative number of mm"),
    ("below_eyes", float("inf"), "below_eyes must be a finite non-negative"),
    ("forehead_height", -5, "forehead_height must be a finite positive"),
    ("half_width", "0.6", "half_width must be a finite positive number, got '0.6'"),
    ("pose_radius", True, "pose_radius must be a finite positive"),
    ("min_points", 2, "min_points must be an integer of at least 3"),
    ("min_points", 50.0, "min_points must be an integer"),
])
def test_bad_config_values_raise(field, value, match):
    with pytest.raises(ValueError, match=match):
        RegionConfig(**{field: value})


def test_config_accepts_zero_margins_and_converts_to_float():
    config = RegionConfig(nose_base=0, below_eyes=0, nose_radius=30)
    assert (config.nose_base, config.below_eyes, config.nose_radius) == (0.0, 0.0, 30.0)
    assert isinstance(config.nose_radius, float)


def test_bad_arguments_raise(raw_neutral):
    _, d, P, R, _ = raw_neutral
    with pytest.raises(ValueError, match=r"points must have shape \(n, 3\), got \(10, 2\)"):
        rigid_region(np.zeros((10, 2)), R)
    with pytest.raises(ValueError, match=r"reference_points must have shape \(3, 3\).*got \(2, 3\)"):
        rigid_region(P, R[:2])
    with pytest.raises(ValueError, match="eye corners coincide"):
        rigid_region(P, np.stack([R[0], R[0], R[2]]))
    with pytest.raises(TypeError, match="config must be a RegionConfig, got dict"):
        rigid_region(P, R, config={"nose_radius": 30})
    with pytest.raises(TypeError, match="descriptor must be a Descriptor, got ndarray"):
        region_points(P, R)
    with pytest.raises(ValueError, match="at least 3 points each"):
        region_icp_distance(P[:2], P)
    with pytest.raises(ValueError, match="icp_points must be None or an integer of at least 3, got 1.5"):
        region_icp_distance(P, P, icp_points=1.5)


def test_face_cropped_above_the_eyes_raises(raw_neutral):
    scan, d, _, _, _ = raw_neutral
    V = scan.mesh.V
    eye_height = scan.landmarks["right_eye_outer"][1]
    with pytest.raises(TprlError, match=r"the nose region holds only 0 vertices .*cropped above the eyes"):
        region_points(V[V[:, 1] > eye_height + 5], d)
    # only the top of the forehead: not even the frontal direction can be found
    with pytest.raises(TprlError, match=r"only 0 vertices lie within 60 mm of the face centre"):
        region_points(V[V[:, 1] > eye_height + 45], d)


def test_min_points_is_the_threshold(raw_neutral):
    scan, d, _, _, mask = raw_neutral
    n = int(mask.sum())
    assert len(region_points(scan.mesh.V, d, config=RegionConfig(min_points=3))) == n
    with pytest.raises(TprlError, match="holds only"):
        region_points(scan.mesh.V, d, config=RegionConfig(min_points=n))
