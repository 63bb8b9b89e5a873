"""Listing a database folder: what every reader's ``*_dataset`` function shares.

A folder is listed from file names (cheap); the meshes are read only when a
scan is loaded.  Files that cannot be listed are either *bad* (an
unparsable name, a missing or malformed companion file: an error, or
reported and skipped with ``skip_bad=True``) or *excluded* (valid files that
have no place in a :class:`~tprl.data.scan.FaceDataset`, e.g. a Bosphorus
pose scan, which has no BU-3DFE expression code: always reported, never an
error).  Both go to the log and to the dataset's ``skipped`` / ``excluded``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable, Iterable, NamedTuple, Optional

from ..errors import TprlError
from .scan import FaceDataset, FaceScan, ScanInfo

logger = logging.getLogger("tprl.data")

__all__ = ["SkippedFile", "FolderDataset", "Excluded", "list_folder", "database_files"]


class SkippedFile(NamedTuple):
    """A file a folder scan did not list, and why."""

    path: Path
    reason: str


class Excluded(Exception):
    """Raised by a describe function for a valid file that is not listed (not an error)."""


class FolderDataset(FaceDataset):
    """A :class:`FaceDataset` listed from a folder, with what was left out.

    Attributes
    ----------
    root : Path
        The folder.
    skipped : tuple of SkippedFile
        Bad files left out because ``skip_bad=True`` (empty otherwise: the
        first bad file raised).
    excluded : tuple of SkippedFile
        Valid files that the dataset cannot hold (see the reader's docs).

    ``select()`` and slicing return a plain :class:`FaceDataset`, which keeps
    ``skipped`` but not ``excluded``.
    """

    def __init__(self, infos, loader, *, name: str, root, skipped=(), excluded=(), files=None):
        super().__init__(infos, loader, name=name, skipped=skipped, files=files)
        self.root = Path(root)
        self.excluded = tuple(excluded)

    def __repr__(self) -> str:
        extra = ""
        if self.skipped:
            extra += f", {len(self.skipped)} bad files skipped"
        if self.excluded:
            extra += f", {len(self.excluded)} files excluded"
        return f"FolderDataset({self.name!r}, {len(self)} scans, {len(self.subjects)} subjects{extra})"


def database_files(root, suffixes: tuple[str, ...]) -> list[Path]:
    """Files under ``root`` (any depth) whose name ends with one of ``suffixes`` (lower case,
    compared case-insensitively), sorted; hidden files (atomic-write temporaries) are ignored."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(2, "no such folder", str(root))
    if not root.is_dir():
        raise NotADirectoryError(20, "not a folder", str(root))
    return sorted(
        p for p in root.rglob("*")
        if not p.name.startswith(".") and p.name.lower().endswith(suffixes) and p.is_file()
    )


def list_folder(
    root,
    paths: Iterable[Path],
    describe: Callable[[Path], ScanInfo],
    loader: Callable[[ScanInfo], FaceScan],
    *,
    name: str,
    skip_bad: bool,
    check: bool,
    sort_key: Optional[Callable[[ScanInfo], object]] = None,
    files: Optional[Callable[[ScanInfo], tuple]] = None,
) -> FolderDataset:
    """List the scans among ``paths``.

    Parameters
    ----------
    root : path-like
        The folder, for the report.
    paths : iterable of Path
        Candidate scan files.
    describe : callable Path -> ScanInfo
        Reads the labels (and checks the cheap companion files); raises a
        TprlError for a bad file (the only error ``skip_bad`` skips) and :class:`Excluded` for a file to
        leave out.
    loader : callable ScanInfo -> FaceScan
    name : str
        The dataset's name.
    skip_bad : bool
        Report and skip bad files instead of raising on the first one.
    check : bool
        Also load every scan once, so that bad meshes are found now.
    sort_key : callable ScanInfo -> sortable, optional
    files : callable ScanInfo -> tuple of Path, optional
        The files ``loader`` reads for a scan (see :class:`FaceDataset`).
    """
    infos, skipped, excluded = [], [], []
    for path in paths:
        try:
            info = describe(path)
            if check:
                loader(info)
        except Excluded as why:
            logger.info("not listing %s: %s", path, why)
            excluded.append(SkippedFile(path, str(why)))
            continue
        except TprlError as exc:
            if not skip_bad:
                raise
            logger.warning("skipping bad file: %s", exc)
            skipped.append(SkippedFile(path, str(exc)))
            continue
        infos.append(info)
    if sort_key is not None:
        infos.sort(key=sort_key)
    if excluded:
        logger.info("%s: %d files not listed (see .excluded)", name, len(excluded))
    return FolderDataset(infos, loader, name=name, root=root, skipped=skipped, excluded=excluded, files=files)
