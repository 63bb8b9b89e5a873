"""A content-keyed cache of pre-processed meshes, geodesic potentials, descriptors and distance pairs.

Re-running a study or an ablation should not recompute what did not change.
Each stage's result is stored under a key made from the *content* of its inputs
and the configuration that affects that stage:

=================  ===============================================================
stage              key made from
=================  ===============================================================
``"preprocess"``   :func:`mesh_key` (V, F, landmarks) + the :class:`PreprocessConfig`
``"potentials"``   the pre-processing key + geodesic method, heat time factor (heat
                   only), reference landmark names, the landmarks inserted into
                   the mesh (:func:`potentials_key`)
``"descriptor"``   the pre-processing key + the whole :class:`DescriptorConfig`
``"pairs"``        the descriptor key of one face + a metric key (:func:`pairs_key`):
                   that face's distances to other faces, by their descriptor keys
=================  ===============================================================

so changing ``lines``, ``levels``, ``extract`` or ``alpha`` reuses the
potentials (the expensive geodesics), and changing an input file changes every
key.  Every key also holds the tprl version, :data:`CACHE_FORMAT` and the
:func:`code_fingerprint`: a SHA-256 of the source of the installed tprl package
(every ``tprl/**/*.py`` but the command line, ``tprl/cli``) and of the versions
of Python (major.minor), numpy, scipy, libigl, pymeshlab and open3d.  So an
edited algorithm (in an editable install the version stays the same) or an
upgraded library is a miss, never a stale result.  The fingerprint covers the
whole package rather than the modules of each stage: a stage calls into many
modules, a hand-kept list of them would miss one sooner or later, and a miss
only costs a recomputation.  It is computed once per process (5 to 10 ms; the
versions are read from the installed distributions' metadata, without
importing the libraries).  Tests replace it with
``monkeypatch.setattr(tprl.cache, "code_fingerprint", lambda: "other")``
(that reaches this process only, not joblib workers).

An entry is an ``.npz`` file (no pickle) at ``root/<stage>/<key[:2]>/<key>.npz``,
written atomically (temporary file, ``fsync``, :func:`os.replace`), with a
SHA-256 checksum of its payload checked on every read.  A corrupt, truncated
or unreadable entry is logged, deleted, counted in :attr:`Cache.stats` and
treated as a miss, so the caller recomputes it and writes it again.  A write
that fails (a full disk, a read-only folder) leaves no entry and no temporary
file behind, is logged and counted, and the computation goes on.

Distance matrices are cached by pairs of faces, so that a re-run computes no
pair and a study on more faces (a gallery that grows) computes only the new
pairs.  One file per pair would make millions of files (3.1 million pairs for
2,500 scans), and a tile of the matrix keyed by the faces of its rows and
columns is lost as soon as the tiling shifts (a face added before it).  So an
entry of stage ``"pairs"`` is a *row*: one face's distances to other faces
under one metric, keyed by :func:`pairs_key` (the face's descriptor key and a
metric key that holds everything that changes the value), holding the sorted
32-byte digests of the other faces' descriptor keys (``columns``, (n, 32)
uint8) and the values (``values``, (n,) float64, or (n, c) for per-curve
distances).  :meth:`Cache.pair_values` reads the row of every face of a matrix,
looks up its columns, has only the missing pairs computed, and writes each
extended row as a new entry: atomic, checksummed, and deleted and recomputed
when corrupt, as any entry.  It computes the missing pairs some rows at a time
(about :data:`PAIR_CHUNK` pairs) and writes those rows before going on, so an
interrupted matrix resumes from the rows written.  A row is read again just
before it is extended, so what another process added to it meanwhile is kept;
of two writes at the same instant the last one wins, and the other's new pairs
are computed again next time (a value is never wrong).

An entry holds *ordered* pairs: the value of (a, b) is the metric of ``a``
against ``b``, which may differ from (b, a) (ICP aligns the first set onto the
second).  A square matrix computes each unordered pair once, as (earlier,
later) in its order, and stores it once, in the earlier face's row (the last
face has no row); a study on a superset that keeps the old faces' relative
order (new subjects come after the old ones in every source) finds every old
pair, and a pair it needs the other way round is computed and stored again.
Which metrics :mod:`tprl.study` caches this way, and how their keys are made,
is said there.

:meth:`Cache.verify` (``tprl cache verify``) reads and checks every entry of
every stage, removes the bad ones and the temporary files of writers that
stopped, and records when it ran and what it found in ``root/verified.json``,
which :meth:`Cache.info` reports.

The cache folder is chosen by :func:`default_cache_dir`: the argument (the
CLI's ``--cache-dir``), else the environment variable ``TPRL_CACHE_DIR``, else
the user's cache directory (``platformdirs.user_cache_dir("tprl")``).
:class:`NullCache` has the same interface and stores nothing (``--no-cache``).

Examples
--------
>>> import tempfile
>>> import numpy as np
>>> cache = Cache(tempfile.mkdtemp())
>>> k = key("potentials", np.arange(3.0))
>>> cache.get_potentials(k) is None
True
>>> cache.put_potentials(k, np.ones((1, 4)), ["nose_tip"])
True
>>> U, names = cache.get_potentials(k)
>>> U.shape, names
((1, 4), ('nose_tip',))
>>> cache.stats
CacheStats(hits=1, misses=1, corrupt=0, writes=1, write_errors=0)
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import logging
import os
import re
import sys
import time
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__
from .config.cache import ENV_VAR, STAGES, STALE_TEMP_SECONDS
from .errors import ConfigError, TprlError
from .files import atomic_write, write_text_atomic
from .mesh import FaceMesh

__all__ = [
    "CACHE_FORMAT",
    "STAGES",
    "ENV_VAR",
    "VERIFIED_FILE",
    "STALE_TEMP_SECONDS",
    "PAIR_CHUNK",
    "CacheStats",
    "PairCounts",
    "CacheInfo",
    "BadFile",
    "VerifyReport",
    "Cache",
    "NullCache",
    "default_cache_dir",
    "open_cache",
    "code_fingerprint",
    "key",
    "file_key",
    "mesh_key",
    "preprocess_key",
    "potentials_key",
    "descriptor_key",
    "pairs_key",
]

logger = logging.getLogger("tprl.cache")

#: Version of the entry layout; part of every key, so a change never reads old entries.
CACHE_FORMAT = 1
#: Version of how descriptors are made (2: they keep their whole curves; 3: C_e does not depend on
#: the pose when its closest point lies on an edge; 4: closed level curves oriented by their signed
#: area, not by their first step); part of every
#: descriptor key, so descriptors made before are not read (the meshes and potentials still are).
DESCRIPTOR_REVISION = 4

#: What :meth:`Cache.verify` records in the cache folder: when it ran and what it found.
VERIFIED_FILE = "verified.json"
#: :meth:`Cache.pair_values` computes the missing pairs of about this many at a time (whole rows) and writes
#: their rows before going on: about 2 minutes of ICP on two cores lost at most when a run is stopped, and
#: few enough calls that starting the workers of each (or scattering the items to Dask) does not count.
PAIR_CHUNK = 50_000

#: The libraries whose version enters :func:`code_fingerprint`: import name -> distribution names (the first
#: one installed counts; open3d is ``open3d-cpu`` on x86-64 Linux).
_DEPENDENCIES = {"numpy": ("numpy",), "scipy": ("scipy",), "igl": ("libigl",), "pymeshlab": ("pymeshlab",),
                 "open3d": ("open3d", "open3d-cpu")}
_HEADER = "__tprl_cache__"
_META = "__meta__"
_KEY_RE = re.compile(r"^[0-9a-f]{64}$")
#: A key's digest in a row of pairs: 32 bytes, compared as bytes (np.unique, np.searchsorted).
_DIGEST = np.dtype((np.void, 32))
_DESCRIPTOR_ARRAYS = ("points", "mask", "level_values", "angles", "center", "frame", "reference_points")
#: Errors that mean "this entry cannot be read": numpy, zipfile and json failures on a bad file.
_READ_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, json.JSONDecodeError)


class _CorruptEntry(Exception):
    """An entry that was read but does not hold what it should."""


# ------------------------------------------------------------------ keys


def code_fingerprint() -> str:
    """A SHA-256 hex digest of the code that makes the cached results; part of every key.

    It covers the source of the installed tprl package (every ``*.py`` file
    below it, by relative path and bytes, except the command line
    ``tprl/cli``) and the versions of Python (major.minor), numpy, scipy,
    libigl, pymeshlab and open3d, read from the installed distributions'
    metadata (the libraries are not imported).  Computed once per process.

    Tests may replace it: ``monkeypatch.setattr(tprl.cache, "code_fingerprint",
    lambda: "other")`` changes every key made in this process afterwards.

    Examples
    --------
    >>> fp = code_fingerprint()
    >>> len(fp), fp == code_fingerprint()
    (64, True)
    """
    return _installed_fingerprint()


@functools.lru_cache(maxsize=None)
def _installed_fingerprint() -> str:
    return _fingerprint(Path(__file__).resolve().parent, _dependency_versions())


def _fingerprint(package: Path, versions: Mapping) -> str:
    """The digest of the ``*.py`` files below ``package`` (but ``cli/``) and of ``versions``."""
    h = hashlib.sha256()
    sources = sorted(p.relative_to(package).as_posix() for p in package.rglob("*.py"))
    for name in sources:
        if name.startswith("cli/"):  # argument parsing: no cached result depends on it
            continue
        _encode(name, h)
        _encode((package / name).read_bytes(), h)
    _encode(dict(versions), h)
    return h.hexdigest()


def _dependency_versions() -> dict:
    """``{"python": "3.12", "numpy": "numpy 2.4.6", ..., "open3d": "open3d-cpu 0.20.0"}``; "absent" if not installed."""
    versions = {"python": f"{sys.version_info.major}.{sys.version_info.minor}"}
    for module, distributions in _DEPENDENCIES.items():
        versions[module] = "absent"
        for name in distributions:
            try:
                versions[module] = f"{name} {importlib.metadata.version(name)}"
                break
            except importlib.metadata.PackageNotFoundError:
                continue
    return versions


def key(*parts) -> str:
    """A SHA-256 hex digest of a canonical encoding of ``parts``, with the tprl version, the cache format
    and the :func:`code_fingerprint`.

    Parameters
    ----------
    *parts
        ``None``, bools, ints, floats, strings, bytes, numpy arrays (by dtype,
        shape and bytes), dataclasses (by class name and fields), mappings with
        string keys (sorted), lists and tuples (in order), nested freely.

    Returns
    -------
    str
        64 hexadecimal characters.  Equal content gives an equal key, whatever
        the object identity, memory layout or dict order.

    Raises
    ------
    TypeError
        If a part has a type the encoding does not cover (e.g. an object array).

    Examples
    --------
    >>> import numpy as np
    >>> a = np.arange(6.0).reshape(2, 3)
    >>> key(a) == key(a.copy()) == key(np.asfortranarray(a))
    True
    >>> key(a) == key(a.astype(np.float32))
    False
    """
    h = hashlib.sha256()
    _encode(("tprl-cache", CACHE_FORMAT, __version__, code_fingerprint()), h)
    _encode(parts, h)
    return h.hexdigest()


def _encode(obj, h) -> None:
    """Feed a type-tagged, length-prefixed encoding of ``obj`` to the hash ``h``."""
    if obj is None:
        h.update(b"N")
    elif isinstance(obj, (bool, np.bool_)):
        h.update(b"B1" if obj else b"B0")
    elif isinstance(obj, (int, np.integer)):
        _tagged(h, b"I", str(int(obj)).encode())
    elif isinstance(obj, (float, np.floating)):
        _tagged(h, b"D", repr(float(obj)).encode())
    elif isinstance(obj, str):
        _tagged(h, b"S", obj.encode("utf-8"))
    elif isinstance(obj, (bytes, bytearray, memoryview)):
        _tagged(h, b"Y", bytes(obj))
    elif isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError("cannot key an object array (dtype object)")
        _tagged(h, b"A", obj.dtype.str.encode())
        _tagged(h, b"s", ",".join(map(str, obj.shape)).encode())
        _tagged(h, b"d", np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, FaceMesh):
        _encode({"V": obj.V, "F": obj.F, "landmarks": dict(obj.landmarks)}, h)
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        _tagged(h, b"C", type(obj).__qualname__.encode())
        _encode({f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}, h)
    elif isinstance(obj, Mapping):
        keys = list(obj)
        if not all(isinstance(k, str) for k in keys):
            raise TypeError(f"can only key mappings with str keys, got keys {keys!r}")
        _tagged(h, b"M", str(len(keys)).encode())
        for k in sorted(keys):
            _encode(k, h)
            _encode(obj[k], h)
    elif isinstance(obj, (list, tuple)):
        _tagged(h, b"L", str(len(obj)).encode())
        for item in obj:
            _encode(item, h)
    else:
        raise TypeError(f"cannot key a {type(obj).__name__}: use arrays, numbers, strings, "
                        "dataclasses, mappings, lists or tuples")


def _tagged(h, tag: bytes, data: bytes) -> None:
    h.update(tag + str(len(data)).encode() + b":" + data)


def file_key(*paths) -> str:
    """A key of the bytes of one or more files (e.g. a scan and its landmark file).

    Cheaper than :func:`mesh_key` when the file need not be parsed; a file's
    name and modification time do not enter the key, only its content.

    Parameters
    ----------
    *paths : str or path-like

    Raises
    ------
    FileNotFoundError
        If a file does not exist.
    """
    digests = []
    for path in paths:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        digests.append(h.hexdigest())
    return key("files", digests)


def mesh_key(mesh: FaceMesh) -> str:
    """The key of a mesh's content: V, F and the landmarks (names and points), not its name.

    Raises
    ------
    TypeError
        If ``mesh`` is not a FaceMesh.
    """
    if not isinstance(mesh, FaceMesh):
        raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")
    return key("mesh", mesh)


def preprocess_key(mesh_key: str, preprocess_config) -> str:
    """The key of a pre-processed mesh: the input's key, every field of the pre-processing config, and
    the pre-processing algorithm's revision (:data:`tprl.preprocess.PREPROCESS_REVISION`).

    Parameters
    ----------
    mesh_key : str
        From :func:`mesh_key` or :func:`file_key`.
    preprocess_config : PreprocessConfig (or any config dataclass)
    """
    from .preprocess import PREPROCESS_REVISION

    _check_key("mesh_key", mesh_key)
    _check_config("preprocess_config", preprocess_config)
    return key("preprocess", mesh_key, preprocess_config, PREPROCESS_REVISION)


def potentials_key(pre_key: str, geodesic: str, heat_time_factor: float, reference_names, *,
                   inserted=None) -> str:
    """The key of the geodesic potentials of a pre-processed mesh.

    Only what the potentials depend on enters it, so the level and radial
    options of a description (``levels``, ``lines``, ``extract``, ``alpha``, ...)
    share the same potentials.  ``heat_time_factor`` counts only for ``"heat"``.

    Parameters
    ----------
    pre_key : str
        From :func:`preprocess_key`.
    geodesic : str
        The method (``DescriptorConfig.geodesic``).
    heat_time_factor : float
    reference_names : sequence of str
        The landmarks, in the order of the potentials' rows (``DescriptorConfig.reference``).
    inserted : sequence of str, optional
        The landmarks inserted into the mesh before the geodesics (the points
        of its :class:`~tprl.geodesics.GeodesicSolver`), in their order: they
        refine the mesh the heat and Dijkstra potentials are computed on.
        Default: ``reference_names`` alone.
    """
    _check_key("pre_key", pre_key)
    if not isinstance(geodesic, str):
        raise TypeError(f"geodesic must be a method name, got {type(geodesic).__name__}")
    names = _landmark_names("reference_names", reference_names)
    inserted = names if inserted is None else _landmark_names("inserted", inserted)
    factor = float(heat_time_factor) if geodesic == "heat" else None
    return key("potentials", pre_key, geodesic, factor, names, inserted)


def _landmark_names(what: str, names) -> tuple:
    """One or more landmark names as a tuple (a single name as one)."""
    out = (names,) if isinstance(names, str) else tuple(names)
    if not out or not all(isinstance(n, str) for n in out):
        raise ValueError(f"{what} must be one or more landmark names, got {names!r}")
    return out


def descriptor_key(pre_key: str, descriptor_config) -> str:
    """The key of a descriptor: the pre-processing key and every field of the descriptor config."""
    _check_key("pre_key", pre_key)
    _check_config("descriptor_config", descriptor_config)
    return key("descriptor", DESCRIPTOR_REVISION, pre_key, descriptor_config)


def pairs_key(row_key: str, metric_key: str) -> str:
    """The key of a row of distance pairs: the descriptor key of its face and the key of the metric.

    Parameters
    ----------
    row_key : str
        The key of the face the distances are measured from (the first of each pair).
    metric_key : str
        A :func:`key` of everything that changes the distance of two given
        faces: the metric, its options, what it compares (which description
        of the faces), weights.  The code fingerprint is in every key already.
    """
    _check_key("row_key", row_key)
    _check_key("metric_key", metric_key)
    return key("pairs", row_key, metric_key)


def _digests(keys) -> np.ndarray:
    """The 32-byte digests of hex keys, as a (n,) array of 32-byte voids (they sort and compare as bytes)."""
    keys = list(keys)
    for k in keys:
        _check_key("descriptor key", k)
    return np.frombuffer(bytes.fromhex("".join(keys)), dtype=_DIGEST)


def _check_key(name, value) -> None:
    if not (isinstance(value, str) and _KEY_RE.match(value)):
        raise ValueError(f"{name} must be a 64-character hex key, got {value!r}")


def _check_config(name, value) -> None:
    if not (dataclasses.is_dataclass(value) and not isinstance(value, type)):
        raise TypeError(f"{name} must be a config dataclass, got {type(value).__name__}")


# ------------------------------------------------------------------ location


def default_cache_dir(cache_dir=None) -> Path:
    """The cache folder: ``cache_dir``, else ``$TPRL_CACHE_DIR``, else the user's cache directory.

    Parameters
    ----------
    cache_dir : str or path-like, optional
        An explicit folder (the CLI's ``--cache-dir``); ``~`` is expanded.

    Returns
    -------
    Path
        Not created here.
    """
    if cache_dir is not None and str(cache_dir) != "":
        return Path(cache_dir).expanduser()
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("tprl"))


def open_cache(cache_dir=None, *, enabled: bool = True) -> "Cache | NullCache":
    """A :class:`Cache` at :func:`default_cache_dir` ``(cache_dir)``, or a :class:`NullCache` if not ``enabled``."""
    return Cache(default_cache_dir(cache_dir)) if enabled else NullCache()


# ------------------------------------------------------------------ records


@dataclass
class CacheStats:
    """What a cache did since it was opened.

    Attributes
    ----------
    hits : int
        Entries found and verified.
    misses : int
        Entries not found, including the corrupt ones (the caller recomputes them).
    corrupt : int
        Entries found unreadable or failing their checksum, and deleted.
    writes : int
        Entries written.
    write_errors : int
        Writes that failed (full disk, read-only folder); nothing was left behind.

    Counters of caches in other processes (joblib workers) add up with ``+``.
    """

    hits: int = 0
    misses: int = 0
    corrupt: int = 0
    writes: int = 0
    write_errors: int = 0

    def __add__(self, other: "CacheStats") -> "CacheStats":
        if not isinstance(other, CacheStats):
            return NotImplemented
        return CacheStats(**{f.name: getattr(self, f.name) + getattr(other, f.name)
                             for f in dataclasses.fields(self)})

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def summary(self) -> str:
        """In words, e.g. ``"10 hits, 2 misses, 1 corrupt entries recomputed, 3 writes, 0 write errors"``."""
        return (f"{self.hits} hits, {self.misses} misses, {self.corrupt} corrupt entries recomputed, "
                f"{self.writes} writes, {self.write_errors} write errors")


@dataclass(frozen=True)
class PairCounts:
    """Where the pairs of a distance matrix came from (:meth:`Cache.pair_values`).

    Attributes
    ----------
    cached : int
        Pairs read from row entries.
    computed : int
        Pairs computed (and written, unless the write failed or the cache is a :class:`NullCache`).
    """

    cached: int = 0
    computed: int = 0

    def __add__(self, other: "PairCounts") -> "PairCounts":
        if not isinstance(other, PairCounts):
            return NotImplemented
        return PairCounts(self.cached + other.cached, self.computed + other.computed)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class CacheInfo:
    """What a cache folder holds.

    Attributes
    ----------
    root : Path or None
        The folder (None for a :class:`NullCache`).
    entries : dict of str to int
        Entry count per stage (every stage of :data:`STAGES`).
    bytes : dict of str to int
        Size per stage.
    total_bytes : int
    temp_files : int
        Temporary files: of writers at work, or left by writers that were
        killed (``clear`` removes them all, ``verify`` those of stopped writers).
    last_verified : dict or None
        What the last :meth:`Cache.verify` recorded (:meth:`VerifyReport.record`:
        its ``time`` and counts), or None if the cache was never verified.
        ``entries`` counts files found, not checked: entries written or damaged
        since then are counted as they are.
    """

    root: Path | None
    entries: dict = field(default_factory=dict)
    bytes: dict = field(default_factory=dict)
    total_bytes: int = 0
    temp_files: int = 0
    last_verified: dict | None = None

    @property
    def total_entries(self) -> int:
        return sum(self.entries.values())

    def to_dict(self) -> dict:
        return {"root": None if self.root is None else str(self.root), "entries": dict(self.entries),
                "bytes": dict(self.bytes), "total_entries": self.total_entries,
                "total_bytes": self.total_bytes, "temp_files": self.temp_files,
                "last_verified": self.last_verified}


@dataclass(frozen=True)
class BadFile:
    """A file :meth:`Cache.verify` found bad: a damaged entry, or a temporary file of a stopped writer.

    Attributes
    ----------
    stage : str
    path : Path
    reason : str
        What was wrong, e.g. ``"checksum mismatch"``.
    removed : bool
        False if it could not be deleted (the reason then says why).
    temporary : bool
        A temporary file rather than an entry.
    """

    stage: str
    path: Path
    reason: str
    removed: bool
    temporary: bool = False

    def to_dict(self) -> dict:
        return {"stage": self.stage, "path": str(self.path), "reason": self.reason, "removed": self.removed,
                "temporary": self.temporary}


@dataclass(frozen=True)
class VerifyReport:
    """What :meth:`Cache.verify` found.

    Attributes
    ----------
    root : Path
    time : str
        When the verification started (ISO 8601, UTC).
    good : dict of str to int
        Per stage, the entries read, checked and decoded: this code reads them.
    stale : dict of str to int
        Per stage, sound entries made by another tprl version, code or
        library version (another :func:`code_fingerprint`) or another entry
        format: this code never asks for them, so they are kept (a shared
        cache may serve another installation) but not decoded (their checksum
        is checked when their format is this one).  ``clear`` removes them.
    bad : tuple of BadFile
        The damaged entries and the temporary files of stopped writers, removed.
    temp_in_progress : int
        Temporary files younger than :data:`STALE_TEMP_SECONDS`, left alone.
    pairs : int
        Distance pairs held by the good entries of stage ``"pairs"``.
    """

    root: Path
    time: str
    good: dict
    stale: dict
    bad: tuple = ()
    temp_in_progress: int = 0
    pairs: int = 0

    @property
    def healthy(self) -> bool:
        """True if nothing bad was found."""
        return not self.bad

    @property
    def not_removed(self) -> tuple:
        """The bad files that could not be deleted: the cache is still damaged."""
        return tuple(b for b in self.bad if not b.removed)

    def removed(self, stage: str) -> int:
        """How many bad entries (not temporary files) of ``stage`` were removed."""
        return sum(1 for b in self.bad if b.stage == stage and b.removed and not b.temporary)

    def record(self) -> dict:
        """The summary :meth:`Cache.verify` stores in :data:`VERIFIED_FILE`: time and counts, no paths."""
        return {"time": self.time, "tprl": __version__, "fingerprint": code_fingerprint(),
                "good": dict(self.good), "stale": dict(self.stale), "pairs": self.pairs,
                "removed": {s: self.removed(s) for s in STAGES},
                "temp_removed": sum(1 for b in self.bad if b.temporary and b.removed),
                "not_removed": len(self.not_removed), "temp_in_progress": self.temp_in_progress}

    def to_dict(self) -> dict:
        return {"root": str(self.root), **self.record(), "bad": [b.to_dict() for b in self.bad]}


# ------------------------------------------------------------------ the cache


class Cache:
    """A folder of content-keyed entries, one sub-folder per stage.

    Parameters
    ----------
    root : str or path-like
        The cache folder; created on the first write.  Several processes may
        share it: writes are atomic, and two writers of one key write the same content.

    Attributes
    ----------
    root : Path
    stats : CacheStats
    enabled : bool
        True (False for :class:`NullCache`).

    Notes
    -----
    A cache is cheap to create and to pickle (a path and counters), so each
    joblib worker can get a copy; its ``stats`` then stay in the worker.
    """

    enabled = True

    def __init__(self, root):
        if root is None or str(root) == "":
            raise ValueError("a cache needs a folder; use NullCache() (or Cache.disabled()) for no cache")
        self.root = Path(root).expanduser()
        if self.root.exists() and not self.root.is_dir():
            raise ConfigError(f"cache folder {self.root} is a file, not a folder")
        self.stats = CacheStats()
        self._warned_write = False

    def __repr__(self) -> str:
        return f"Cache({str(self.root)!r})"

    @staticmethod
    def disabled() -> "NullCache":
        """A cache that stores nothing (same interface), for ``--no-cache``."""
        return NullCache()

    def path(self, stage: str, key: str) -> Path:
        """Where the entry ``key`` of ``stage`` lives: ``root/<stage>/<key[:2]>/<key>.npz``."""
        _check_stage(stage)
        _check_key("key", key)
        return self.root / stage / key[:2] / f"{key}.npz"

    def __contains__(self, item) -> bool:
        stage, k = item
        return self.path(stage, k).is_file()

    # ---------------------------------------------------------- generic entries

    def get_arrays(self, stage: str, key: str):
        """Read and verify an entry.

        Returns
        -------
        (arrays, meta) or None
            The payload arrays (dict of str to ndarray) and its JSON metadata,
            or None on a miss.  A corrupt entry is logged, deleted, counted and
            returned as a miss.
        """
        path = self.path(stage, key)
        try:
            arrays, meta = _read_entry(path, stage, key)
        except FileNotFoundError:
            self.stats.misses += 1
            return None
        except (_CorruptEntry, *_READ_ERRORS) as exc:
            self._corrupt(path, exc)
            return None
        self.stats.hits += 1
        return arrays, meta

    def put_arrays(self, stage: str, key: str, arrays: Mapping, meta: Mapping | None = None) -> bool:
        """Write an entry atomically.

        Parameters
        ----------
        stage, key : str
        arrays : mapping of str to ndarray
            Numeric, bool or string arrays (no objects); names must not start with ``"__"``.
        meta : mapping, optional
            JSON-able metadata stored with the arrays.

        Returns
        -------
        bool
            True if written.  On an ``OSError`` (full disk, permissions) nothing
            is left behind, a warning is logged, ``stats.write_errors`` counts
            it and False is returned: the computation goes on without the cache.
        """
        path = self.path(stage, key)
        payload = {}
        for name, value in arrays.items():
            if not isinstance(name, str) or name.startswith("__"):
                raise ValueError(f"array names must be strings not starting with '__', got {name!r}")
            value = np.asarray(value)
            if value.dtype.hasobject:
                raise TypeError(f"array {name!r} has dtype object; the cache stores no pickles")
            payload[name] = value
        payload[_META] = np.array(json.dumps(dict(meta or {}), sort_keys=True))
        header = {**_expected_header(stage, key), "checksum": _checksum(payload)}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_write(path) as handle:
                np.savez(handle, **payload, **{_HEADER: np.array(json.dumps(header, sort_keys=True))})
        except OSError as exc:
            self.stats.write_errors += 1
            if not self._warned_write:
                logger.warning("cannot write cache entry %s (%s); going on without caching it "
                               "(further write errors are logged at debug level)", path, _describe(exc))
                self._warned_write = True
            else:
                logger.debug("cannot write cache entry %s (%s)", path, _describe(exc))
            return False
        self.stats.writes += 1
        return True

    def _corrupt(self, path: Path, exc) -> None:
        self.stats.corrupt += 1
        self.stats.misses += 1
        logger.warning("corrupt cache entry %s (%s): deleted, it will be recomputed", path, _describe(exc))
        try:
            path.unlink()
        except FileNotFoundError:
            pass
        except OSError as err:
            logger.warning("cannot delete corrupt cache entry %s (%s)", path, _describe(err))

    # ---------------------------------------------------------- typed entries

    def get_mesh(self, key: str, *, name: str | None = None) -> FaceMesh | None:
        """A pre-processed mesh (stage ``"preprocess"``), or None.

        ``name`` replaces the stored name (two files with the same content
        share an entry, and the entry keeps the first one's name).
        """
        return self._get("preprocess", key, functools.partial(_decode_mesh, name=name))

    def put_mesh(self, key: str, mesh: FaceMesh) -> bool:
        """Store a pre-processed mesh (V, F, landmark names and points, name)."""
        if not isinstance(mesh, FaceMesh):
            raise TypeError(f"mesh must be a FaceMesh, got {type(mesh).__name__}")
        names = list(mesh.landmarks)
        points = np.array([mesh.landmarks[n] for n in names], dtype=np.float64).reshape(-1, 3)
        arrays = {"V": mesh.V, "F": mesh.F, "landmark_names": np.array(names, dtype=str),
                  "landmark_points": points}
        if mesh.synthesized is not None:
            arrays["synthesized"] = mesh.synthesized
        return self.put_arrays("preprocess", key, arrays, {"name": mesh.name})

    def get_potentials(self, key: str):
        """Geodesic potentials (stage ``"potentials"``) as ``(U, names)``, or None.

        ``U`` is (r, n) float64, one row per landmark of ``names`` (a tuple of str).
        """
        return self._get("potentials", key, _decode_potentials)

    def put_potentials(self, key: str, U, names) -> bool:
        """Store potentials ``U`` (r, n) with the names of their r landmarks."""
        U = np.asarray(U, dtype=np.float64)
        names = (names,) if isinstance(names, str) else tuple(names)
        if U.ndim != 2 or U.shape[0] != len(names):
            raise ValueError(f"U must have shape (len(names), n) = ({len(names)}, n), got {U.shape}")
        return self.put_arrays("potentials", key, {"U": U, "names": np.array(names, dtype=str)})

    def get_descriptor(self, key: str):
        """A :class:`~tprl.descriptor.Descriptor` (stage ``"descriptor"``), or None."""
        return self._get("descriptor", key, _decode_descriptor)

    def put_descriptor(self, key: str, descriptor) -> bool:
        """Store a descriptor (the arrays and metadata of :meth:`Descriptor.save`)."""
        from .descriptor import Descriptor

        if not isinstance(descriptor, Descriptor):
            raise TypeError(f"descriptor must be a Descriptor, got {type(descriptor).__name__}")
        arrays = {k: getattr(descriptor, k) for k in _DESCRIPTOR_ARRAYS}
        arrays.update(descriptor.curve_arrays())
        meta = {"config": descriptor.config.to_dict(), "version": descriptor.version, "meta": descriptor.meta}
        return self.put_arrays("descriptor", key, arrays, meta)

    def get_pairs(self, key: str):
        """A row of distance pairs (stage ``"pairs"``) as ``(columns, values)``, or None.

        ``columns`` is (n, 32) uint8, the digests of the other faces'
        descriptor keys, sorted and distinct; ``values`` is (n,) float64, or
        (n, c) (per-curve distances), in the same order.
        """
        return self._get("pairs", key, _decode_pairs)

    def put_pairs(self, key: str, columns, values) -> bool:
        """Store a row of distance pairs: the column digests ((n, 32) uint8, sorted and distinct) and values.

        :meth:`pair_values` makes and merges rows; this writes one as given.
        """
        columns = np.asarray(columns)
        values = np.asarray(values)
        try:
            _decode_pairs({"columns": columns, "values": values}, {})
        except _CorruptEntry as exc:
            raise ValueError(f"not a row of pairs: {exc}") from None
        return self.put_arrays("pairs", key, {"columns": columns, "values": values})

    def pair_values(self, metric_key: str, row_keys, col_keys, pairs, compute: Callable, *,
                    chunk: int = PAIR_CHUNK):
        """The distances of the pairs ``(row_keys[I[p]], col_keys[J[p]])``, from the rows or computed.

        Parameters
        ----------
        metric_key : str
            The metric's key (see :func:`pairs_key`).
        row_keys, col_keys : sequences of str
            The descriptor keys of the matrix's rows and columns (the same
            sequence twice for a square matrix).  A repeated key (two scans of
            the same content) shares its row and its column.
        pairs : (I, J) int arrays
            The pairs wanted, e.g. ``np.triu_indices(n, 1)`` for a square
            matrix (each unordered pair once).
        compute : callable (I, J) -> (m,) or (m, c) float64 array
            The values of the given pairs (a subsequence of ``pairs``); called
            once per chunk of rows that miss some, never with no pair.
        chunk : int
            About this many missing pairs are computed per call; the rows they
            extend are written after each call, so an interrupted run loses
            one call's work at most.

        Returns
        -------
        values : (P,) or (P, c) float64
            In the order of ``pairs``; exactly what ``compute`` returned for
            each pair, now or in the run that wrote it.
        counts : PairCounts

        Raises
        ------
        ValueError
            Pairs out of range, a bad key, or values of the wrong shape from ``compute``.

        Examples
        --------
        >>> import tempfile
        >>> cache = Cache(tempfile.mkdtemp())
        >>> faces = [key("face", i) for i in range(4)]
        >>> metric = key("difference")
        >>> def compute(I, J):
        ...     return (J - I).astype(float)
        >>> I, J = np.triu_indices(3, 1)
        >>> values, counts = cache.pair_values(metric, faces[:3], faces[:3], (I, J), compute)
        >>> values.tolist(), counts
        ([1.0, 2.0, 1.0], PairCounts(cached=0, computed=3))
        >>> I, J = np.triu_indices(4, 1)  # one face more: only its 3 pairs are computed
        >>> values, counts = cache.pair_values(metric, faces, faces, (I, J), compute)
        >>> values.tolist(), counts
        ([1.0, 2.0, 3.0, 1.0, 2.0, 1.0], PairCounts(cached=3, computed=3))
        """
        _check_key("metric_key", metric_key)
        chunk = _check_chunk(chunk)
        rows, cols = list(row_keys), list(col_keys)
        I, J = _check_pairs(pairs, len(rows), len(cols))
        col_digests = _digests(cols)
        values = None
        missing = []   # (row key, positions in pairs), the rows in matrix order
        for row, positions in _rows_of(rows, I):
            entry = self.get_pairs(pairs_key(row, metric_key))
            found = np.zeros(len(positions), dtype=bool)
            if entry is not None:
                digests = entry[0].view(_DIGEST)[:, 0]
                where = np.minimum(np.searchsorted(digests, col_digests[J[positions]]), len(digests) - 1)
                found = digests[where] == col_digests[J[positions]]
                if found.any():
                    values = _place(values, len(I), positions[found], entry[1][where[found]])
            if not found.all():
                missing.append((row, positions[~found]))
        n_missing = sum(len(positions) for _, positions in missing)
        for batch in _batches(missing, chunk):
            positions = np.concatenate([p for _, p in batch])
            new = np.asarray(compute(I[positions], J[positions]), dtype=np.float64)
            if new.ndim not in (1, 2) or len(new) != len(positions):
                raise ValueError(f"compute returned values of shape {new.shape} for {len(positions)} pairs")
            values = _place(values, len(I), positions, new)
            start = 0
            for row, p in batch:
                self._extend_row(pairs_key(row, metric_key), col_digests[J[p]], new[start:start + len(p)])
                start += len(p)
        if values is None:  # no pair at all
            values = np.zeros(0)
        return values, PairCounts(len(I) - n_missing, n_missing)

    def _extend_row(self, key: str, digests, values) -> bool:
        """Write the row ``key`` with the columns ``digests`` and their ``values`` added to those it holds.

        The row is read again rather than kept from the look-up: the rows of a
        whole matrix would take its memory twice, and another process may
        have extended it meanwhile.  Not counted in :attr:`stats`.
        """
        if not self.enabled:
            return False
        held = _held_pairs(self.path("pairs", key), key)
        if held is not None:
            digests = np.concatenate([held[0].view(_DIGEST)[:, 0], digests])
            values = np.concatenate([held[1], values])
        digests, first = np.unique(digests, return_index=True)   # sorted; a repeated column once
        columns = np.frombuffer(digests.tobytes(), dtype=np.uint8).reshape(-1, _DIGEST.itemsize)
        return self.put_arrays("pairs", key, {"columns": columns, "values": values[first]})

    def _get(self, stage: str, key: str, decode: Callable):
        """``decode(arrays, meta)`` of the entry, or None on a miss.

        An entry whose checksum holds but whose payload does not make a valid
        object is corrupt after all: its hit becomes a miss.
        """
        found = self.get_arrays(stage, key)
        if found is None:
            return None
        try:
            return decode(*found)
        except _DECODE_ERRORS as exc:
            self.stats.hits -= 1
            self._corrupt(self.path(stage, key), exc)
            return None

    _GETTERS = {"preprocess": "get_mesh", "potentials": "get_potentials", "descriptor": "get_descriptor",
                "pairs": "get_pairs"}

    def get_or_compute(self, stage: str, key: str, compute: Callable):
        """The cached result of ``stage`` under ``key``, else ``compute()``, stored for next time.

        Parameters
        ----------
        stage : {"preprocess", "potentials", "descriptor", "pairs"}
        key : str
        compute : callable
            Returns a FaceMesh, a ``(U, names)`` pair, a Descriptor or a
            ``(columns, values)`` row of pairs, as the stage stores (rows of
            pairs are better made by :meth:`pair_values`, which merges them).

        Returns
        -------
        The cached or computed value (a failed write does not lose it).

        Examples
        --------
        In the study (``pconfig``, ``dconfig`` the two configs)::

            pre = preprocess_key(mesh_key(scan.mesh), pconfig)
            mesh = cache.get_or_compute("preprocess", pre,
                                        lambda: preprocess(scan.mesh, pconfig).mesh)
            inserted = solver_landmarks(dconfig)
            pk = potentials_key(pre, dconfig.geodesic, dconfig.heat_time_factor, dconfig.reference,
                                inserted=inserted)
            U, _ = cache.get_or_compute("potentials", pk, lambda: (
                reference_potentials(landmark_solver(mesh, dconfig, landmarks=inserted), mesh, dconfig.reference),
                dconfig.reference))
            stages = describe_stages(mesh, dconfig, potentials=U)
        """
        _check_stage(stage)
        found = getattr(self, self._GETTERS[stage])(key)
        if found is not None:
            return found
        value = compute()
        if stage == "preprocess":
            self.put_mesh(key, value)
        elif stage == "potentials":
            self.put_potentials(key, *value)
        elif stage == "pairs":
            self.put_pairs(key, *value)
        else:
            self.put_descriptor(key, value)
        return value

    # ---------------------------------------------------------- folder

    def _files(self, stage: str | None):
        """(stage, path, is_entry) for every cache file of ``stage`` (or all), entries and temp files."""
        for s in STAGES if stage is None else (_check_stage(stage) or (stage,)):
            folder = self.root / s
            if not folder.is_dir():
                continue
            for sub in folder.iterdir():
                if not (sub.is_dir() and len(sub.name) == 2):
                    continue
                for path in sub.iterdir():
                    if path.suffix == ".npz" and _KEY_RE.match(path.stem):
                        yield s, path, True
                    elif path.name.startswith(".") and path.name.endswith(".tmp"):
                        yield s, path, False

    def info(self) -> CacheInfo:
        """Entries and bytes per stage (files not in the cache's layout are not counted)."""
        entries = {s: 0 for s in STAGES}
        sizes = {s: 0 for s in STAGES}
        temps = 0
        for stage, path, is_entry in self._files(None):
            try:
                size = path.stat().st_size
            except FileNotFoundError:
                continue
            if is_entry:
                entries[stage] += 1
                sizes[stage] += size
            else:
                temps += 1
        return CacheInfo(self.root, entries, sizes, sum(sizes.values()), temps, self.last_verified())

    def last_verified(self) -> dict | None:
        """What the last :meth:`verify` recorded (:meth:`VerifyReport.record`), or None if none did."""
        try:
            record = json.loads((self.root / VERIFIED_FILE).read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:  # ValueError: bad JSON or bad UTF-8
            logger.warning("cannot read %s (%s); taking the cache as never verified",
                           self.root / VERIFIED_FILE, _describe(exc))
            return None
        return record if isinstance(record, dict) and isinstance(record.get("time"), str) else None

    def verify(self, *, temp_age: float = STALE_TEMP_SECONDS) -> VerifyReport:
        """Read and check every entry of every stage; remove the bad ones; record the result.

        Each entry is read whole and checked as a read would (archive, header,
        checksum), then decoded into its object (mesh, potentials, descriptor,
        row of distance pairs).  An entry that fails (truncated, flipped bytes,
        empty, unreadable, a wrong header, a payload that makes no valid
        object) is deleted; so is a temporary file untouched for ``temp_age``
        seconds (its writer stopped).  Entries of another tprl version, code
        fingerprint or entry format are counted as stale and kept.  The
        summary (:meth:`VerifyReport.record`) is written atomically to
        ``root/verified.json``; if that fails, a warning is logged.

        Another process may use the cache meanwhile: an entry it replaces just
        as a bad one is deleted is lost, which costs a recomputation, nothing else.

        Parameters
        ----------
        temp_age : float
            Seconds after which a temporary file counts as a stopped writer's.

        Returns
        -------
        VerifyReport
        """
        started = _utc_now()
        good = {s: 0 for s in STAGES}
        stale = {s: 0 for s in STAGES}
        bad, in_progress, pairs = [], 0, 0
        now = time.time()
        for stage, path, is_entry in list(self._files(None)):
            try:
                if not is_entry:
                    idle = now - path.stat().st_mtime
                    if idle < temp_age:
                        in_progress += 1
                        continue
                    bad.append(_remove(stage, path, f"temporary file of a writer that stopped "
                                                    f"(untouched for {idle / 3600:.1f} h)", temporary=True))
                else:
                    current, held = _check_file(stage, path)
                    (good if current else stale)[stage] += 1
                    pairs += held
            except FileNotFoundError:  # removed meanwhile (a clear, or its writer finished)
                continue
            except (*_DECODE_ERRORS, *_READ_ERRORS) as exc:
                bad.append(_remove(stage, path, _describe(exc)))
        report = VerifyReport(self.root, started, good, stale, tuple(bad), in_progress, pairs)
        if self.root.is_dir():
            try:
                write_text_atomic(self.root / VERIFIED_FILE, json.dumps(report.record(), indent=2) + "\n")
            except OSError as exc:
                logger.warning("cannot record the verification in %s (%s)", self.root / VERIFIED_FILE,
                               _describe(exc))
        return report

    def clear(self, stage: str | None = None) -> int:
        """Delete the entries of ``stage`` (all stages if None), and leftover temporary files.

        Only files in the cache's own layout are removed (never anything else
        the folder may hold), then the sub-folders left empty.

        Returns
        -------
        int
            The number of entries deleted.

        Raises
        ------
        ValueError
            If ``stage`` is not one of :data:`STAGES`.
        """
        removed = 0
        for s, path, is_entry in list(self._files(stage)):
            try:
                path.unlink()
            except FileNotFoundError:
                continue
            removed += is_entry
        if stage is None:  # the record would describe entries no longer there
            (self.root / VERIFIED_FILE).unlink(missing_ok=True)
        for s in STAGES if stage is None else (stage,):
            folder = self.root / s
            if folder.is_dir():
                for sub in folder.iterdir():
                    _rmdir_quietly(sub)
                _rmdir_quietly(folder)
        return removed


class NullCache(Cache):
    """A cache that stores nothing: every get is a miss (not counted), every put does nothing.

    Used for ``--no-cache``; it has the whole :class:`Cache` interface.
    """

    enabled = False

    def __init__(self):
        self.root = None
        self.stats = CacheStats()
        self._warned_write = False

    def __repr__(self) -> str:
        return "NullCache()"

    def path(self, stage: str, key: str) -> Path:
        raise TprlError("the cache is disabled: its entries have no path")

    def __contains__(self, item) -> bool:
        return False

    def get_arrays(self, stage: str, key: str):
        _check_stage(stage)
        return None

    def put_arrays(self, stage: str, key: str, arrays: Mapping, meta: Mapping | None = None) -> bool:
        _check_stage(stage)
        return False

    def info(self) -> CacheInfo:
        return CacheInfo(None, {s: 0 for s in STAGES}, {s: 0 for s in STAGES}, 0, 0)

    def last_verified(self) -> None:
        return None

    def verify(self, *, temp_age: float = STALE_TEMP_SECONDS) -> VerifyReport:
        raise TprlError("the cache is disabled: there is nothing to verify")

    def clear(self, stage: str | None = None) -> int:
        if stage is not None:
            _check_stage(stage)
        return 0


def _check_stage(stage) -> None:
    if stage not in STAGES:
        raise ConfigError(f"stage must be one of {', '.join(STAGES)}; got {stage!r}")


def _held_pairs(path: Path, key: str):
    """The ``(columns, values)`` a row of pairs holds, or None if it is missing or bad (a write replaces it)."""
    try:
        return _decode_pairs(*_read_entry(path, "pairs", key))
    except (*_DECODE_ERRORS, *_READ_ERRORS):  # FileNotFoundError among them
        return None


def _check_chunk(chunk) -> int:
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk must be a positive number of pairs, got {chunk!r}")
    return int(chunk)


def _check_pairs(pairs, n_rows: int, n_cols: int):
    """``pairs`` as two int arrays of the same length, inside an n_rows x n_cols matrix."""
    I, J = (np.asarray(a) for a in pairs)
    if I.ndim != 1 or I.shape != J.shape or (I.size and not (np.issubdtype(I.dtype, np.integer)
                                                             and np.issubdtype(J.dtype, np.integer))):
        raise ValueError(f"pairs must be two integer arrays of the same length, got {I.dtype} {I.shape} "
                         f"and {J.dtype} {J.shape}")
    I, J = I.astype(np.intp), J.astype(np.intp)
    if I.size and (I.min() < 0 or I.max() >= n_rows or J.min() < 0 or J.max() >= n_cols):
        raise ValueError(f"pairs must index a {n_rows} x {n_cols} matrix")
    return I, J


def _rows_of(rows: list, I: np.ndarray):
    """(row key, positions p with rows[I[p]] that key) for each key, in the order its first row comes."""
    if I.size == 0:
        return []
    names, inverse = np.unique(np.array(rows), return_inverse=True)
    first = np.full(len(names), len(rows))
    np.minimum.at(first, inverse, np.arange(len(rows)))
    group = inverse[I]
    order = np.argsort(first[group], kind="stable")    # by first row, each row's pairs in their order
    bounds = np.flatnonzero(np.diff(group[order])) + 1
    return [(str(names[group[p[0]]]), p) for p in np.split(order, bounds)]


def _batches(missing: list, chunk: int):
    """Consecutive runs of ``missing`` rows holding about ``chunk`` pairs each (whole rows)."""
    batch, size = [], 0
    for item in missing:
        batch.append(item)
        size += len(item[1])
        if size >= chunk:
            yield batch
            batch, size = [], 0
    if batch:
        yield batch


def _place(values, n: int, positions, new):
    """``values`` (allocated for ``n`` pairs with the shape of ``new``'s rows if None) with ``new`` at ``positions``."""
    if values is None:
        values = np.zeros((n, *new.shape[1:]))
    elif values.shape[1:] != new.shape[1:]:
        raise ValueError(f"values of shape {new.shape[1:]} per pair, earlier ones {values.shape[1:]}")
    values[positions] = new
    return values


def _checksum(payload: Mapping) -> str:
    h = hashlib.sha256()
    for name in sorted(payload):
        _encode(name, h)
        _encode(np.asarray(payload[name]), h)
    return h.hexdigest()


def _expected_header(stage: str, key: str) -> dict:
    """The header fields of an entry this code writes and reads (the checksum aside)."""
    return {"format": CACHE_FORMAT, "tprl": __version__, "fingerprint": code_fingerprint(), "stage": stage,
            "key": key}


def _load_entry(path: Path):
    """The header and arrays (metadata included) of the archive at ``path``; raise _CorruptEntry or a read error."""
    with open(path, "rb") as file:  # our own handle: np.load leaks its own when the zip is bad
        if os.fstat(file.fileno()).st_size == 0:
            raise _CorruptEntry("the file is empty")
        data = np.load(file, allow_pickle=False)
        if not hasattr(data, "files"):  # a bare .npy array, not an npz archive
            raise _CorruptEntry("not an npz archive")
        with data:
            if _HEADER not in data.files:
                raise _CorruptEntry("no cache header")
            arrays = {name: data[name] for name in data.files}
    header = json.loads(str(arrays.pop(_HEADER)))
    if not isinstance(header, dict):
        raise _CorruptEntry("the cache header is not a JSON object")
    return header, arrays


def _mismatch(header: dict, expected: dict) -> str | None:
    """What in ``header`` differs from ``expected`` (the first field), or None."""
    wrong = [k for k, v in expected.items() if header.get(k) != v]
    return f"header {wrong[0]} is {header.get(wrong[0])!r}, expected {expected[wrong[0]]!r}" if wrong else None


def _checked_payload(header: dict, arrays: dict) -> dict:
    """Check ``arrays`` against the header's checksum, take the metadata out of them and return it."""
    if _META not in arrays:
        raise _CorruptEntry("no metadata")
    if header.get("checksum") != _checksum(arrays):
        raise _CorruptEntry("checksum mismatch")
    meta = json.loads(str(arrays.pop(_META)))
    if not isinstance(meta, dict):
        raise _CorruptEntry("metadata is not a JSON object")
    return meta


def _read_entry(path: Path, stage: str, key: str):
    """Load ``path`` and check its header and checksum; raise _CorruptEntry (or a read error) if bad."""
    header, arrays = _load_entry(path)
    problem = _mismatch(header, _expected_header(stage, key))
    if problem:
        raise _CorruptEntry(problem)
    return arrays, _checked_payload(header, arrays)


# Each stage's payload to its object; they raise one of _DECODE_ERRORS if the arrays do not make one.
_DECODE_ERRORS = (_CorruptEntry, KeyError, ValueError, TypeError)


def _decode_mesh(arrays, meta, *, name=None) -> FaceMesh:
    names = [str(n) for n in arrays["landmark_names"]]
    points = arrays["landmark_points"]
    if points.shape != (len(names), 3):
        raise _CorruptEntry(f"{len(names)} landmark names but points of shape {points.shape}")
    return FaceMesh(arrays["V"], arrays["F"], dict(zip(names, points)),
                    name if name is not None else str(meta.get("name", "mesh")), arrays.get("synthesized"))


def _decode_potentials(arrays, meta):
    U, names = arrays["U"], tuple(str(n) for n in arrays["names"])
    if U.dtype != np.float64 or U.ndim != 2 or U.shape[0] != len(names):
        raise _CorruptEntry(f"potentials of shape {U.shape} ({U.dtype}) for {len(names)} names")
    return U, names


def _decode_descriptor(arrays, meta):
    from .descriptor import CURVE_ARRAYS, SYNTHESIZED_ARRAYS, Descriptor, DescriptorConfig, check_curve_arrays

    parts = {k: arrays[k] for k in _DESCRIPTOR_ARRAYS}
    parts.update({k: arrays[k] for k in (*CURVE_ARRAYS, *SYNTHESIZED_ARRAYS) if k in arrays})
    K, M = parts["mask"].shape
    if parts["points"].shape != (K, M, 3):
        raise _CorruptEntry(f"points of shape {parts['points'].shape} for a mask of {(K, M)}")
    problem = check_curve_arrays(parts, (K, M))
    if problem:
        raise _CorruptEntry(problem)
    return Descriptor(config=DescriptorConfig.from_dict(meta["config"]), version=meta["version"],
                      meta=meta.get("meta", {}), **parts)


def _decode_pairs(arrays, meta):
    columns, values = arrays["columns"], arrays["values"]
    if columns.dtype != np.uint8 or columns.ndim != 2 or columns.shape[1] != _DIGEST.itemsize:
        raise _CorruptEntry(f"columns of shape {columns.shape} ({columns.dtype}), not (n, 32) uint8")
    if values.dtype != np.float64 or values.ndim not in (1, 2) or len(values) != len(columns):
        raise _CorruptEntry(f"values of shape {values.shape} ({values.dtype}) for {len(columns)} columns")
    digests = np.ascontiguousarray(columns).view(_DIGEST)[:, 0]
    if not np.array_equal(np.unique(digests), digests):  # lookups bisect them
        raise _CorruptEntry("columns not sorted, or repeated")
    return columns, values


_DECODERS = {"preprocess": _decode_mesh, "potentials": _decode_potentials, "descriptor": _decode_descriptor,
             "pairs": _decode_pairs}


def _check_file(stage: str, path: Path) -> tuple[bool, int]:
    """Whether the entry at ``path`` is current (True) or stale (False), and the distance pairs it holds if
    current; raise as :func:`_read_entry` if bad.

    Stale: sound, but of another entry format (not checksummed: this code
    may not know how) or made by another tprl version or code fingerprint
    (checksummed, not decoded: this code would decode it its own way).
    """
    key = path.stem
    if path.parent.name != key[:2]:
        raise _CorruptEntry(f"not in the folder of its key ({key[:2]})")
    header, arrays = _load_entry(path)
    if header.get("format") != CACHE_FORMAT:
        return False, 0
    problem = _mismatch(header, {"stage": stage, "key": key})
    if problem:
        raise _CorruptEntry(problem)
    meta = _checked_payload(header, arrays)
    if _mismatch(header, _expected_header(stage, key)):
        return False, 0
    value = _DECODERS[stage](arrays, meta)
    return True, len(value[0]) if stage == "pairs" else 0


def _utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds").replace("+00:00", "Z")


def _remove(stage: str, path: Path, reason: str, *, temporary: bool = False) -> BadFile:
    """Delete a bad file of the cache and say what became of it."""
    try:
        path.unlink(missing_ok=True)
    except OSError as exc:
        logger.warning("cannot delete bad cache file %s (%s)", path, _describe(exc))
        return BadFile(stage, path, f"{reason}; cannot delete it: {_describe(exc)}", False, temporary)
    return BadFile(stage, path, reason, True, temporary)


def _describe(exc) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    if isinstance(exc, _CorruptEntry):
        return str(exc)
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _rmdir_quietly(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:  # not empty, or gone
        pass
