"""The package's top-level names."""

import numpy as np

import tprl
from tprl import surfaces


def test_top_level_names_resolve():
    for name in tprl.__all__:
        assert getattr(tprl, name) is not None


def test_one_call_geodesics_from_the_top():
    V, F = surfaces.flat_disk(1.0, n_vertices=300)
    D = tprl.geodesic_distances(V, F, [0, 1], method="dijkstra")
    assert D.shape == (2, len(V)) and D[0, 0] == 0 and D[1, 1] == 0
    assert np.all(D[0] >= np.linalg.norm(V - V[0], axis=1) - 1e-12)
