"""Face data: one record for all sources, and the sources themselves.

- :mod:`tprl.data.scan`: :class:`FaceScan`, :class:`FaceDataset` (lazy, selectable).
- :mod:`tprl.data.synthetic`: the built-in procedural population (the default).
- :mod:`tprl.data.sfm`: a population from the Surrey Face Model (extra ``tprl[sfm]``).
- :mod:`tprl.data.bu3dfe`, :mod:`tprl.data.bosphorus`, :mod:`tprl.data.frgc`:
  readers for the public 3D face databases (one module per format).
- :mod:`tprl.data.manifest`: any collection of scans listed in a CSV file.

The names below are imported on first use, as :mod:`tprl`'s are, so that
importing one module of the package (``tprl.data.scan``) does not import the
synthetic faces and their dependencies.
"""

from importlib import import_module

_PUBLIC = {
    "EXPRESSIONS": "scan",
    "EXPRESSION_NAMES": "scan",
    "ScanInfo": "scan",
    "FaceScan": "scan",
    "FaceDataset": "scan",
    "Artifacts": "artifacts",
    "face_statistics": "population",
    "synthetic_population": "synthetic",
}

__all__ = list(_PUBLIC)


def __getattr__(name):
    if name in _PUBLIC:
        value = getattr(import_module(f".{_PUBLIC[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'tprl.data' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
