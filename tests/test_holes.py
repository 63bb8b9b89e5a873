"""Scans with holes near the reference points: filled, described, their curves on the fill flagged; refused
only when a reference point lies over missing surface."""

from __future__ import annotations

import os
from pathlib import Path

import igl
import numpy as np
import pytest

import tprl
from tprl.data.synthetic import synthetic_face
from tprl.descriptor import describe, load_descriptor
from tprl.errors import LandmarkError, TprlError
from tprl.matching import curve_quality
from tprl.mesh import FaceMesh
from tprl.preprocess import PreprocessConfig, preprocess

#: the size criteria off, so that only close_holes_near can fill the cut holes
NEAR = PreprocessConfig(close_holes=None, close_holes_near=10.0, target_vertices=4000)
DESCRIBE = dict(levels=10, lines=12, alpha=60.0)


@pytest.fixture(scope="module")
def face():
    return synthetic_face(resolution=2.5).mesh


@pytest.fixture(scope="module")
def whole(face):
    """The un-holed face's descriptor (the same pre-processing)."""
    return describe(preprocess(face, NEAR).mesh, **DESCRIBE)


def _cut(face, centre, radius, name="holed"):
    """The face without the triangles whose centroid is within ``radius`` of ``centre``."""
    C = face.V[face.F].mean(axis=1)
    return FaceMesh(face.V, face.F[np.linalg.norm(C - centre, axis=1) >= radius], face.landmarks, name)


@pytest.fixture(scope="module")
def bridge_hole(face, whole):
    """A hole of 8 mm radius between the eyes and the nose, 8 mm below C_e: it holds the level-0 set."""
    return _cut(face, whole.center + np.array([0.0, -8.0, 0.0]), 8.0)


def test_a_hole_at_the_level_zero_set_is_refused_without_close_holes_near(bridge_hole):
    mesh = preprocess(bridge_hole, NEAR, close_holes_near=None).mesh
    with pytest.raises(TprlError, match="^holed: the level-0 set of the potential .* touches the mesh boundary"):
        describe(mesh, **DESCRIBE)


def test_a_hole_at_the_level_zero_set_is_filled_and_described(bridge_hole, whole):
    result = preprocess(bridge_hole, NEAR)
    (step,) = [s for s in result.log if s.name == "close_holes_near"]
    assert step.detail.startswith("filled 1 holes within 10")
    assert result.mesh.synthesized is not None and result.mesh.synthesized.dtype == bool
    # the filled patch is about the hole's area (pi 8^2 = 200 mm^2) of the remeshed surface
    area = igl.doublearea(result.mesh.V, result.mesh.F) / 2
    assert 100.0 < area[result.mesh.synthesized].sum() < 400.0
    d = describe(result.mesh, **DESCRIBE)
    assert np.linalg.norm(d.center - whole.center) < 2.0  # measured 0.5 mm
    assert d.n_found >= whole.n_found - 2
    # the curves that cross the hole are flagged, the others are not
    assert (d.radial_synthesized > 0).sum() >= 6 and d.radial_synthesized.max() <= 1.0
    assert (whole.radial_synthesized == 0).all() and (whole.level_synthesized == 0).all()
    kept_all, _ = curve_quality(d, max_synthesized=1.0)
    kept, _ = curve_quality(d, max_synthesized=0.1)
    assert (kept <= kept_all).all() and not kept[d.radial_synthesized > 0.1].any()


def test_the_synthesized_fractions_are_saved(bridge_hole, tmp_path):
    d = describe(preprocess(bridge_hole, NEAR).mesh, **DESCRIBE)
    d.save(tmp_path / "d.npz")
    e = load_descriptor(tmp_path / "d.npz")
    np.testing.assert_array_equal(e.radial_synthesized, d.radial_synthesized)
    np.testing.assert_array_equal(e.level_synthesized, d.level_synthesized)


def test_a_clean_face_has_no_synthesized_surface(face):
    result = preprocess(face, NEAR)
    assert result.mesh.synthesized is None
    (step,) = [s for s in result.log if s.name == "close_holes_near"]
    assert step.detail.startswith("no hole within 10")


def test_a_far_hole_is_left_to_the_size_criteria(face, whole):
    # 45 mm below C_e, on the chin side: farther than 10 mm from the reference points and the level-0 set
    far = _cut(face, whole.center + np.array([0.0, -55.0, 0.0]), 6.0)
    P = face.landmark_points()
    assert np.linalg.norm(P - (whole.center + [0.0, -55.0, 0.0]), axis=1).min() > 20.0
    result = preprocess(far, NEAR)
    assert result.mesh.synthesized is None


def test_a_reference_point_over_a_hole_is_refused_naming_it(face):
    nose = face.landmarks["nose_tip"]
    holed = _cut(face, nose, 9.0, name="nose-holed.obj")
    with pytest.raises(LandmarkError, match=r"nose-holed.obj: landmark 'nose_tip' is .* over missing surface"):
        preprocess(holed, NEAR)


def test_the_raw_preset_fills_near_the_reference_points():
    assert PreprocessConfig.for_raw_scans().close_holes_near == 10.0
    assert PreprocessConfig().close_holes_near is None


# -- real scans ---------------------------------------------------------------------------------------------

UOY = Path(os.environ.get("TPRL_UOY_DIR", "/work/data/uoy"))
UOY_LANDMARKS = Path(os.environ.get("TPRL_UOY_LANDMARKS_DIR", "/work/data/uoy_lm_v0"))
#: a scan whose gap across the eyes opens onto the border (bridged, then filled), and one with a
#: 60-edge hole at the level-0 set; both were skipped or lost half their points before close_holes_near
SCANS = ("00039-10-mac40ngngy", "00072-08-mww38nnngy")


@pytest.mark.parametrize("stem", SCANS)
def test_real_scans_with_holes_at_the_level_zero_set_are_described(stem):
    scan, marks = UOY / f"{stem}.obj", UOY_LANDMARKS / f"{stem}.lm.txt"
    if not (scan.is_file() and marks.is_file()):
        pytest.skip(f"needs the University of York scan {scan} and its landmarks {marks} (TPRL_UOY_DIR, "
                    "TPRL_UOY_LANDMARKS_DIR)")
    d = tprl.describe_file(scan, landmarks=marks, raw=True, alpha=100.0)
    assert d.n_found >= 650
    assert (d.radial_synthesized > 0).any()
