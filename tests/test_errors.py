"""Every exception of the package survives a pickle round trip (a worker process sends it back that way)."""

from __future__ import annotations

import inspect
import pickle

import numpy as np
import pytest

import tprl.errors as errors

EXAMPLES = {
    errors.MeshFormatError: lambda: errors.MeshFormatError("face.obj", "face 3 has index 99", line=7),
    errors.UnreachableVerticesError: lambda: errors.UnreachableVerticesError("3 vertices unreachable",
                                                                             np.array([4, 5, 6])),
}

CLASSES = [c for _, c in inspect.getmembers(errors, inspect.isclass)
           if issubclass(c, Exception) and c.__module__ == errors.__name__]


def test_every_error_class_is_covered():
    assert set(CLASSES) >= {errors.TprlError, errors.MeshFormatError, errors.UnreachableVerticesError}


@pytest.mark.parametrize("cls", CLASSES, ids=[c.__name__ for c in CLASSES])
def test_error_round_trips_through_pickle(cls):
    error = EXAMPLES.get(cls, lambda: cls("something is wrong with F0001_HA04"))()
    back = pickle.loads(pickle.dumps(error))
    assert type(back) is cls and str(back) == str(error) and back.args == error.args
    for name, value in vars(error).items():
        np.testing.assert_array_equal(getattr(back, name), value)


def test_round_trip_keeps_the_fields():
    back = pickle.loads(pickle.dumps(EXAMPLES[errors.MeshFormatError]()))
    assert (back.path, back.line, str(back)) == ("face.obj", 7, "face.obj, line 7: face 3 has index 99")
