"""Files in and out: reading a whole data file, parsing its numbers, and writing atomically.

Reading: :func:`read_bytes` and :func:`to_floats` turn every failure into a
:class:`~tprl.errors.MeshFormatError` naming the file (a missing file stays a
``FileNotFoundError``); a gzip-compressed input is decompressed in steps and
refused once it grows past :data:`MAX_DECOMPRESSED_BYTES`, so a small archive
cannot fill the memory.  Messages quote file content only through
:func:`show`: a short excerpt, non-printable bytes escaped.

Writing: a writer fills a temporary file in the target's folder, flushes it to
disk and moves it onto the target with :func:`os.replace`, atomic on POSIX and
Windows when both names are on the same file system; if anything fails on the
way, the target is left as it was.
"""

from __future__ import annotations

import errno
import gzip
import io
import os
import secrets
import shutil
import zlib
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO, Callable, Iterator, Optional

import numpy as np

from .errors import MeshFormatError

__all__ = [
    "Locator",
    "MAX_DECOMPRESSED_BYTES",
    "read_bytes",
    "read_blocks",
    "file_size",
    "to_floats",
    "to_ints",
    "show",
    "parses",
    "atomic_write",
    "write_bytes_atomic",
    "write_text_atomic",
    "StagedFolder",
    "staged_folder",
    "remove_dead_stages",
]

_TEMP_SUFFIX = ".tmp"

#: Maps a 0-based item number (a vertex, a face) to its 1-based line, or None.
Locator = Optional[Callable[[int], Optional[int]]]


#: The most bytes a gzip-compressed input may decompress to (128 MiB).
#:
#: The largest real inputs are far below it: an FRGC ``.abs`` range image
#: (640 x 480 points, four numbers each, invalid points written as
#: ``-999999.000000``) is at most about 15 MB of text, so the limit leaves
#: more than 8 times that.  It is also what bounds the memory a compressed
#: input can take: decompression stops, with a MeshFormatError, as soon as the
#: output passes the limit, so a gzip bomb (a few MB that decompress to GB)
#: costs at most this much on top of the interpreter (tprl imported: about
#: 90 MB), below 300 MB in all.
MAX_DECOMPRESSED_BYTES = 128 * 2**20

_GZIP_MAGIC = b"\x1f\x8b"
_STEP = 2**20  # decompressed bytes produced per step


def read_bytes(path, *, gunzip: bool = False) -> bytes:
    """The whole content of ``path``; an empty or unreadable file is a MeshFormatError.

    Parameters
    ----------
    path : str or path-like
    gunzip : bool
        If the content begins with the gzip signature, return it decompressed;
        more than :data:`MAX_DECOMPRESSED_BYTES` of output, or a damaged
        archive, is a MeshFormatError.

    Examples
    --------
    >>> import gzip, tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.gz"
    >>> _ = path.write_bytes(gzip.compress(b"480 rows"))
    >>> read_bytes(path, gunzip=True)
    b'480 rows'
    """
    with _reading(path):
        data = Path(path).read_bytes()
    unpacked = ""
    if gunzip and data.startswith(_GZIP_MAGIC):
        data, unpacked = _gunzip(path, data), " once decompressed"
    if not data:
        raise MeshFormatError(path, f"the file is empty{unpacked}")
    if data.isspace():
        raise MeshFormatError(path, f"the file holds only white space{unpacked}")
    return data


def read_blocks(path, size: int | None = None) -> Iterator[bytes]:
    """The content of ``path``, ``size`` bytes at a time, for a reader that parses as it reads (so that
    the file is never held whole; ``size`` 1 MiB by default): the errors of :func:`read_bytes`, that of
    a file holding only white space raised once its end is reached.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "a.obj"
    >>> _ = path.write_bytes(b"v 0 0 0\\n" * 3)
    >>> [len(block) for block in read_blocks(path, 10)]
    [10, 10, 4]
    """
    size = size or _STEP
    with _reading(path):
        file = open(path, "rb")
    with file:
        with _reading(path):
            block = file.read(size)
        if not block:
            raise MeshFormatError(path, "the file is empty")
        if len(block) < size and block.isspace():  # the whole file
            raise MeshFormatError(path, "the file holds only white space")
        content = False
        while block:
            content = content or not block.isspace()
            yield block
            with _reading(path):
                block = file.read(size)
    if not content:
        raise MeshFormatError(path, "the file holds only white space")


def file_size(path) -> int:
    """The size of ``path`` in bytes, with the errors of :func:`read_bytes`."""
    with _reading(path):
        return os.stat(path).st_size


@contextmanager
def _reading(path):
    """Errors reading ``path`` as MeshFormatErrors naming it (a missing file stays a FileNotFoundError)."""
    try:
        yield
    except FileNotFoundError:
        raise
    except IsADirectoryError as exc:
        raise MeshFormatError(path, "is a folder, not a file") from exc
    except PermissionError as exc:
        raise MeshFormatError(path, "cannot be read: permission denied") from exc
    except OSError as exc:
        raise MeshFormatError(path, f"cannot be read: {exc.strerror or exc}") from exc


def _gunzip(path, data: bytes) -> bytes:
    """``data`` decompressed step by step, refused once past MAX_DECOMPRESSED_BYTES.

    The output goes into a BytesIO, whose buffer grows in place and is handed
    over without a copy, so a valid file costs its decompressed size once.
    """
    limit = MAX_DECOMPRESSED_BYTES
    out = io.BytesIO()
    try:
        with gzip.GzipFile(fileobj=io.BytesIO(data)) as stream:
            while step := stream.read(_STEP):
                if out.tell() + len(step) > limit:
                    raise MeshFormatError(
                        path, f"decompresses to more than {limit / 2**20:g} MiB, the limit for a compressed "
                              "input (tprl.files.MAX_DECOMPRESSED_BYTES); a real scan is a few MB")
                out.write(step)
    except (OSError, EOFError, zlib.error) as exc:
        raise MeshFormatError(path, f"cannot be decompressed: {exc}") from exc
    return out.getvalue()


_SHOWN = [chr(b) if 32 <= b < 127 and b not in (39, 92) else f"\\x{b:02x}" for b in range(256)]
_SHOWN[39], _SHOWN[92] = "\\'", "\\\\"


def show(token, limit: int = 40) -> str:
    """A token (bytes or str) as it may appear in a message: quoted, at most ``limit`` characters.

    Bytes that are not printable ASCII are shown as ``\\xNN`` escapes, so no
    control character reaches a terminal; a longer token is cut and ends in ``...``.

    Examples
    --------
    >>> print(show(b"1.5"), show(b"\\x00ab\\n"), show(b"x" * 100, 8))
    '1.5' '\\x00ab\\x0a' 'xxxxxxxx...'
    """
    if isinstance(token, str):
        token = token.encode("utf-8", "backslashreplace")
    pieces, size = [], 0
    for byte in token[:limit]:
        piece = _SHOWN[byte]
        if size + len(piece) > limit:
            break
        pieces.append(piece)
        size += len(piece)
    return "'" + "".join(pieces) + ("..." if len(pieces) < len(token) else "") + "'"


def to_floats(path, tokens, what: str, *, locate: Locator = None) -> np.ndarray:
    """Parse byte-string ``tokens`` as float64; a bad one is reported with ``locate(k)``'s line."""
    return _parse(path, tokens, what, np.float64, float, "is not a number", locate)


def to_ints(path, tokens, what: str, *, locate: Locator = None) -> np.ndarray:
    """Parse byte-string ``tokens`` as int64; a bad or too large one is a MeshFormatError."""
    return _parse(path, tokens, what, np.int64, _int64, "is not an integer index", locate)


def _parse(path, tokens, what, dtype, parse, complaint, locate) -> np.ndarray:
    try:
        return np.array(tokens, dtype=dtype).reshape(-1)
    except (ValueError, OverflowError, TypeError) as exc:
        k, bad = next(((k, t) for k, t in enumerate(tokens) if not parses(parse, t)), (0, b"?"))
        line = locate(k) if locate else None
        raise MeshFormatError(path, f"{what}: {show(bytes(bad))} {complaint}", line=line) from exc


def _int64(token):
    value = int(token)
    if not -(2**63) <= value < 2**63:
        raise OverflowError(value)
    return value


def parses(parse, token) -> bool:
    """Whether ``parse(token)`` (``float``, ``int``, ...) succeeds."""
    try:
        parse(token)
    except (ValueError, OverflowError, TypeError):
        return False
    return True


@contextmanager
def atomic_write(path) -> Iterator[BinaryIO]:
    """Open a binary file that replaces ``path`` only once the block succeeds.

    Parameters
    ----------
    path : str or path-like
        The file to create or replace.  Its folder must exist.

    Yields
    ------
    file : binary file object
        A temporary file beside ``path`` (named ``.<name>.<random>.tmp``).
        When the ``with`` block ends normally it is flushed, ``fsync``-ed and
        renamed onto ``path``; when the block raises, it is deleted and the
        exception propagates, so ``path`` keeps its previous content (or does
        not exist).

    Raises
    ------
    FileNotFoundError
        If the folder of ``path`` does not exist.
    IsADirectoryError
        If ``path`` is a folder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_write(folder / "a.txt") as f:
    ...     _ = f.write(b"hello")
    >>> (folder / "a.txt").read_bytes()
    b'hello'
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "cannot write over a folder", str(path))
    fd, temp = _create_temp_beside(path)
    try:
        with os.fdopen(fd, "wb") as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(temp, path)
    except BaseException:
        try:
            os.unlink(temp)
        except FileNotFoundError:
            pass
        raise
    _fsync_folder(path.parent)


def write_bytes_atomic(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    with atomic_write(path) as file:
        file.write(data)


def write_text_atomic(path, text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically, encoded with ``encoding``."""
    write_bytes_atomic(path, text.encode(encoding))


def _create_temp_beside(path: Path):
    """Create a new, empty temporary file in the folder of ``path``.

    ``os.open`` with mode 0o666 lets the process umask decide the permissions,
    so the final file gets the same permissions as one made by ``open(path, "w")``
    (``tempfile.mkstemp`` would make it private to the owner).
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        temp = path.parent / f".{path.name}.{secrets.token_hex(4)}{_TEMP_SUFFIX}"
        try:
            return os.open(temp, flags, 0o666), temp
        except FileExistsError:
            continue
        except FileNotFoundError:
            raise FileNotFoundError(
                errno.ENOENT, "cannot write the file: its folder does not exist", str(path)
            ) from None
    raise FileExistsError(errno.EEXIST, "could not create a temporary file beside", str(path))


def _fsync_folder(folder: Path) -> None:
    """Flush the rename to disk too (POSIX only; a failure here loses nothing written)."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class StagedFolder:
    """Result files written into a hidden staging folder, then moved into place together.

    Use it through :func:`staged_folder`: ask :meth:`path` for each file's
    staging path, in the order the files should appear (the report last: its
    presence then means the run finished).
    """

    def __init__(self, out: Path):
        self.out = out
        self.stage = out / f".partial-{os.getpid()}"
        self.names: list[str] = []

    def path(self, name: str) -> Path:
        """Where to write ``name`` now; it moves to ``out/name`` when the block ends without error."""
        self.names.append(name)
        return self.stage / name

    @property
    def written(self) -> list[Path]:
        return [self.out / n for n in self.names]


def remove_dead_stages(out: Path) -> list[Path]:
    """Remove the staging folders (``.partial-<pid>``) that processes no longer alive left in ``out``.

    A run killed while it wrote its results leaves its staging folder
    behind; the next run into the same folder removes it.  A folder of a
    process still running (another run writing there now) is left alone.

    Returns
    -------
    list of Path
        The folders removed.
    """
    removed = []
    for stage in out.glob(".partial-*"):
        pid = stage.name[len(".partial-"):]
        if not (stage.is_dir() and pid.isdigit()) or _alive(int(pid)):
            continue
        shutil.rmtree(stage, ignore_errors=True)
        removed.append(stage)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


@contextmanager
def staged_folder(out_dir):
    """Write several result files so that an interrupted run leaves none of them half-written.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp())
    >>> with staged_folder(out) as stage:
    ...     _ = stage.path("report.json").write_text("{}")
    >>> sorted(p.name for p in out.iterdir())
    ['report.json']
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    remove_dead_stages(out)
    staged = StagedFolder(out)
    shutil.rmtree(staged.stage, ignore_errors=True)
    staged.stage.mkdir()
    try:
        yield staged
        for name in staged.names:  # in the order asked for: the report last
            os.replace(staged.stage / name, out / name)
    finally:
        shutil.rmtree(staged.stage, ignore_errors=True)
