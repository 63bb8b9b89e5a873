"""The exceptions tprl raises for bad input.

Everything a user can cause and fix raises a subclass of :class:`TprlError`:
a file that cannot be parsed, a landmark off the surface, vertices no source
can reach, and an option or configuration value that is not allowed
(:class:`ConfigError`).  :class:`TprlError` also derives from ``ValueError``,
so that ``except ValueError`` keeps working for callers who do not care.

Any other exception is a bug: a wrong array shape passed between the
library's own functions raises the built-in ``ValueError`` / ``TypeError``,
and the command line prints its traceback and asks for a report instead of
passing it off as bad input (``--skip-bad`` skips only a :class:`TprlError`).
"""

from __future__ import annotations

__all__ = [
    "TprlError",
    "ConfigError",
    "ConfigTypeError",
    "MeshFormatError",
    "LandmarkError",
    "GeodesicError",
    "MissingLandmarkError",
    "UnreachableVerticesError",
    "PreprocessError",
]


class TprlError(ValueError):
    """Base class of every data-dependent error raised by tprl."""


class ConfigError(TprlError):
    """An option or configuration value that is unknown, of the wrong type or out of range.

    Raised by the configuration classes' checks (and the options of the
    public functions), so that a bad value in a TOML file or on the command
    line is reported as bad input, not as a bug.
    """


class ConfigTypeError(ConfigError, TypeError):
    """A configuration value of the wrong type (also a ``TypeError``, as Python's convention has it)."""


class MeshFormatError(TprlError):
    """A mesh or landmark file is empty, truncated, malformed or of an unknown format.

    Parameters
    ----------
    path : str or path-like
        The file that could not be read.
    message : str
        What is wrong with it.
    line : int, optional
        The 1-based line number where the problem was found, for text formats.
    """

    def __init__(self, path, message: str, *, line: int | None = None):
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")

    def __reduce__(self):  # rebuilt from its own arguments (a worker process sends it back pickled)
        return _rebuild, (type(self), (self.path, self.message), {"line": self.line}, self.__dict__)


class LandmarkError(TprlError):
    """A landmark is missing, out of range, or too far from the surface."""


class MissingLandmarkError(LandmarkError, KeyError):
    """A landmark the computation needs is not on the mesh (also a KeyError: it is a failed lookup)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class UnreachableVerticesError(TprlError):
    """Some vertices lie in a connected component that holds no source.

    Parameters
    ----------
    message : str
        What is wrong (the mesh, how many vertices).
    unreachable : (n,) int64
        Indices of the vertices no source reaches.
    advice : str, optional
        What a caller of the library can do about it (an option of a function),
        appended to the message; the command line says its own instead.

    Attributes
    ----------
    what, advice : str, str or None
        The two parts of the message.
    unreachable : (n,) int64
    """

    def __init__(self, message: str, unreachable, *, advice: str | None = None):
        self.what = message
        self.advice = advice
        self.unreachable = unreachable
        super().__init__(f"{message}; {advice}" if advice else message)

    def __reduce__(self):  # rebuilt from its own arguments (a worker process sends it back pickled)
        return _rebuild, (type(self), (self.what, self.unreachable), {"advice": self.advice}, self.__dict__)


class GeodesicError(TprlError):
    """A geodesic solver failed on a mesh (e.g. the heat method's factorization on degenerate triangles)."""


class PreprocessError(TprlError):
    """A pre-processing step could not do what was asked (for example a vertex count)."""


def _rebuild(cls, args, kwargs, state):
    """Unpickle an error whose ``__init__`` takes other arguments than its message."""
    error = cls(*args, **kwargs)
    error.__dict__.update(state)
    return error
