"""experiments/uoy_diagnosis.py: its stages on generated faces written as OBJ, and on one real person if present."""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import tprl
from tprl.data.synthetic import SyntheticSubject, synthetic_face
from tprl.mesh import FaceMesh

REPO = Path(__file__).resolve().parents[1]
_SPEC = importlib.util.spec_from_file_location("uoy_diagnosis", REPO / "experiments" / "uoy_diagnosis.py")
ud = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = ud  # dataclasses look their module up there
_SPEC.loader.exec_module(ud)

FAST = ud.Settings(crops=(None,), alphas=(100.0,), default_crop=None)


def _rotation(rng):
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Person 00024: one face and a rigidly moved copy of it as its two captures; person 00025: another face."""
    folder = tmp_path_factory.mktemp("uoy")
    rng = np.random.default_rng(7)
    a = synthetic_face(SyntheticSubject.sample(rng), resolution=3.0).mesh
    b = synthetic_face(SyntheticSubject.sample(rng), "HA", 2, resolution=3.0).mesh
    R, t = _rotation(np.random.default_rng(3)), np.array([20.0, -10.0, 35.0])
    moved = FaceMesh(a.V @ R.T + t, a.F, {}, "moved")
    paths = {"00024-08-x.obj": a, "00024-10-x.obj": moved, "00025-08-y.obj": b}
    for name, mesh in paths.items():
        tprl.write_mesh(folder / name, FaceMesh(mesh.V, mesh.F, {}, name))
    done = {name: ud.process_scan(folder / name, FAST) for name in paths}
    return folder, done


def test_people_need_both_captures(scans):
    folder, _ = scans
    chosen = ud.people(folder, FAST)
    assert [p for p, _ in chosen] == ["00024"]
    assert ud.people(folder, FAST, limit=0) == []


def test_detection_and_stages(scans):
    _, done = scans
    for scan in done.values():
        assert scan.detection.accepted and scan.detection.category == "accepted" and scan.detection.unit == "mm"
        assert not scan.detection.no_face and scan.detection.largest_piece_area > 7000
        assert (None, 100.0) in scan.descriptors and scan.region is not None
        assert scan.cleaning.steps[0][0] == "raw" and scan.cleaning.steps[-1][0] == "upsample+remesh"
        assert all(np.isfinite(b.outer_excess) and b.outer_excess > 0 for b in scan.borders)


def test_identical_and_moved_captures(scans):
    _, done = scans
    a, moved, b = done["00024-08-x.obj"], done["00024-10-x.obj"], done["00025-08-y.obj"]
    d = a.descriptors[None, 100.0]
    same = ud.point_distance(d, d)
    assert same.mean == pytest.approx(0.0, abs=1e-9) and same.found_both == pytest.approx(d.mask.mean())
    # the same descriptor moved rigidly: 0 after the Kabsch fit
    R, t = _rotation(np.random.default_rng(1)), np.array([5.0, 6.0, 7.0])
    shifted = dataclasses.replace(d, points=d.points @ R.T + t)
    assert ud.point_distance(d, shifted).mean < 1e-9
    # the whole scan moved and described again: about 0, far below another face
    genuine = ud.point_distance(d, moved.descriptors[None, 100.0]).mean
    impostor = ud.point_distance(d, b.descriptors[None, 100.0]).mean
    assert genuine < 1.0 < impostor
    # identical captures: genuine 0, rank-1 1; the moved one: detected points consistent after ICP
    identical = {"00024": {"08": a, "10": a}, "00025": {"08": b, "10": b}}
    row = ud.separation(identical, None, 100.0, 2)
    assert row.genuine_median == pytest.approx(0.0, abs=1e-9) and row.rank1_all == 1.0
    c = ud.consistency({"00024": {"08": a, "10": moved}}, FAST)
    assert c.people == 1 and max(c.median.values()) < 2.0


def test_impostor_pairs_as_many_as_people():
    pairs = ud.impostor_pairs(["a", "b", "c"])
    assert pairs == [("a", "b", "08"), ("b", "c", "10"), ("c", "a", "08")]
    assert ud.impostor_pairs(["a"]) == []


def test_refusal_category():
    name = "x.obj"
    assert ud._category(f"{name}: no face found: confidence 0.31 is below min_confidence=0.5 (template", name) \
        == "no face found: confidence N is below"


def _uoy() -> Path | None:
    for candidate in (os.environ.get("TPRL_UOY_DIR"), "/work/data/uoy"):
        if candidate and Path(candidate, "00024-08-mww28nnngy.obj").is_file():
            return Path(candidate)
    return None


def test_real_person():
    folder = _uoy()
    if folder is None:
        pytest.skip("University of York scans not found (set TPRL_UOY_DIR or put them at /work/data/uoy)")
    person, paths = ud.people(folder, FAST, limit=1)[0]
    pair = {c: ud.process_scan(paths[c], FAST) for c in ud.CAPTURES}
    assert person == "00024" and all(s.detection.accepted for s in pair.values())
    c = ud.consistency({person: pair}, FAST)
    assert c.people == 1 and max(c.median.values()) < 15.0
    assert 0 < ud.point_distance(pair["08"].descriptors[None, 100.0], pair["10"].descriptors[None, 100.0]).mean < 20
