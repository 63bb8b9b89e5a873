"""tprl: three-polar radial-level (3PRL) description and comparison of 3D faces."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("tprl")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"
