"""Shared fixtures: small analytic surfaces and the Surrey Face Model folder."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from tprl import surfaces

REPO = Path(__file__).resolve().parents[1]


def sfm_folder() -> Path | None:
    """The Surrey Face Model folder: ``TPRL_SFM_DIR``, else ``../shared/data/sfm`` beside the repo."""
    candidates = [os.environ.get("TPRL_SFM_DIR"), REPO.parent / "shared" / "data" / "sfm"]
    for c in candidates:
        if c and (Path(c) / "sfm_reference.obj").is_file():
            return Path(c)
    return None


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


@pytest.fixture(scope="session")
def sphere50():
    """Sphere of radius 50 with 10,242 vertices."""
    return surfaces.icosphere(50.0, subdivisions=5)


@pytest.fixture(scope="session")
def small_sphere():
    """Sphere of radius 1 with 642 vertices."""
    return surfaces.icosphere(1.0, subdivisions=3)


@pytest.fixture(scope="session")
def disk():
    """Flat irregular disk of radius 50 with about 4,000 vertices."""
    return surfaces.flat_disk(50.0, n_vertices=4000, seed=1)


@pytest.fixture(scope="session")
def bumpy():
    """Face-sized bumpy open surface (radius 60 mm)."""
    return surfaces.bumpy_disk(60.0, n_vertices=4000, seed=2)


@pytest.fixture(scope="session")
def sfm_dir():
    path = sfm_folder()
    if path is None:
        pytest.skip("Surrey Face Model folder not found (set TPRL_SFM_DIR or put it at ../shared/data/sfm)")
    return path


def _dome_face():
    """A face-sized bumpy dome with three reference landmarks on vertices (no real anatomy)."""
    from tprl.mesh import FaceMesh

    V, F = surfaces.bumpy_disk(60.0, n_vertices=6000, seed=7)
    marks = {}
    for name, xy in (("right_eye_outer", (-30.0, 22.0)), ("left_eye_outer", (30.0, 22.0)), ("nose_tip", (0.0, -8.0))):
        marks[name] = V[int(np.argmin(np.linalg.norm(V[:, :2] - xy, axis=1)))]
    return FaceMesh(V, F, marks, name="dome")


@pytest.fixture(scope="session")
def dome_face():
    """Bumpy dome of radius 60 mm (6,000 vertices) with right/left eye outer corners and nose tip."""
    return _dome_face()


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Every test run caches in a fresh folder of its own, never in the user's cache."""
    mp = pytest.MonkeyPatch()
    mp.setenv("TPRL_CACHE_DIR", str(tmp_path_factory.mktemp("tprl-cache")))
    yield
    mp.undo()


@pytest.fixture
def setup_counts(monkeypatch):
    """Counts of the geodesic set-ups made from now on in this process (heat factorizations, Dijkstra edge graphs)."""
    import tprl.geodesics as geodesics

    counts = {"heat": 0, "dijkstra": 0}
    factorize, graph = geodesics._HeatFactorization.of, geodesics._edge_graph

    def counted_factorize(*args):
        counts["heat"] += 1
        return factorize(*args)

    def counted_graph(*args):
        counts["dijkstra"] += 1
        return graph(*args)

    monkeypatch.setattr(geodesics._HeatFactorization, "of", counted_factorize)
    monkeypatch.setattr(geodesics, "_edge_graph", counted_graph)
    return counts
