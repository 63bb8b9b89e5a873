"""tprl: three-polar radial-level (3PRL) description and comparison of 3D faces.

The pipeline, one module per stage::

    tprl.io          mesh and landmark files
    tprl.landmarks   the reference points from the geometry alone (any pose)
    tprl.preprocess  clean (raw scans too), keep the face, fill holes, remesh
    tprl.geodesics   geodesic potentials (dijkstra, heat, exact)
    tprl.levels      three-polar potential and level curves
    tprl.radial      C_e, the radial frame and the radial curves
    tprl.descriptor  3PRL points (and the whole curves), the Descriptor record
    tprl.pipeline    from a file to a descriptor in one call: ``tprl.describe_file``
    tprl.distances   distances between descriptors; ``tprl.compare(a, b, metric)``
    tprl.matching    elastic curve matchers, curve quality, weights, score fusion
    tprl.data        face populations and database readers

The most used names are available here directly, e.g. ``tprl.describe``;
they are imported on first use, so ``import tprl`` stays fast; so is
``__version__`` (the package metadata's, which takes importlib.metadata).  (The
pre-processing function is ``tprl.preprocess.preprocess``: a top-level
``tprl.preprocess`` would be shadowed by its own module once imported.)
"""

from importlib import import_module

_PUBLIC = {
    "FaceMesh": "mesh",
    "read_mesh": "io",
    "write_mesh": "io",
    "read_landmarks": "io",
    "write_landmarks": "io",
    "DetectConfig": "landmarks",
    "with_detected_landmarks": "landmarks",
    "PreprocessConfig": "preprocess",
    "geodesic_distances": "geodesics",
    "GeodesicSolver": "geodesics",
    "geodesics_check": "geodesic_check",
    "describe": "descriptor",
    "describe_file": "pipeline",
    "describe_stages": "descriptor",
    "descriptor_from_stages": "descriptor",
    "Descriptor": "descriptor",
    "DescriptorConfig": "descriptor",
    "load_descriptor": "descriptor",
    "compare": "distances",
    "MatchConfig": "matching",
    "fit_weights": "matching",
}

__all__ = ["__version__", *_PUBLIC]


def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("tprl")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0.0.0+local"


def __getattr__(name):
    if name == "__version__":
        value = _package_version()
    elif name in _PUBLIC:
        value = getattr(import_module(f".{_PUBLIC[name]}", __name__), name)
    else:
        raise AttributeError(f"module 'tprl' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | {"__version__", *_PUBLIC})
