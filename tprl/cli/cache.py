"""The ``tprl cache`` commands (:mod:`tprl.cache`)."""

from __future__ import annotations

import json
from pathlib import Path

from ..cache import ENV_VAR, STAGES, Cache, default_cache_dir

__all__ = ["add_commands"]


def add_commands(subparsers) -> None:
    """Register ``tprl cache info`` and ``tprl cache clear`` on the CLI's subparsers.

    ::

        tprl cache info  [--cache-dir DIR] [--json]
        tprl cache clear [--cache-dir DIR] [--stage STAGE]

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned; each command sets
        ``run=`` to the function that executes it.
    """
    cache = subparsers.add_parser(
        "cache", help="show or clear the cache of pre-processed meshes, potentials and descriptors",
        description=f"The cache folder is --cache-dir, else ${ENV_VAR}, else the user's cache directory.",
    )
    sub = cache.add_subparsers(dest="cache_command", required=True, metavar="CACHE_COMMAND")
    where = dict(type=Path, metavar="DIR", help=f"cache folder (default: ${ENV_VAR}, else the user's cache directory)")

    info = sub.add_parser("info", help="entries and size per stage",
                          description="Show where the cache is, and how many entries and bytes each stage holds.")
    info.add_argument("--cache-dir", **where)
    info.add_argument("--json", action="store_true", help="print the information as JSON")
    info.set_defaults(run=_run_info)

    clear = sub.add_parser("clear", help="delete the cache's entries",
                           description="Delete the entries of one stage or of all, and any leftover "
                                       "temporary files; other files in the folder are left alone.")
    clear.add_argument("--cache-dir", **where)
    clear.add_argument("--stage", choices=STAGES, help="only this stage (default: every stage)")
    clear.set_defaults(run=_run_clear)


def _run_info(args) -> int:
    info = Cache(default_cache_dir(args.cache_dir)).info()
    if args.json:
        print(json.dumps(info.to_dict(), indent=2))
        return 0
    print(f"cache: {info.root}{'' if info.root.is_dir() else ' (does not exist yet)'}")
    width = max(len(s) for s in STAGES)
    for stage in STAGES:
        print(f"  {stage:<{width}}  {info.entries[stage]:>7} entries  {_size(info.bytes[stage]):>10}")
    print(f"  {'total':<{width}}  {info.total_entries:>7} entries  {_size(info.total_bytes):>10}")
    if info.temp_files:
        print(f"  {info.temp_files} leftover temporary files (tprl cache clear removes them)")
    return 0


def _run_clear(args) -> int:
    cache = Cache(default_cache_dir(args.cache_dir))
    before = cache.info()
    removed = cache.clear(args.stage)
    freed = before.bytes[args.stage] if args.stage else before.total_bytes
    what = f"{args.stage} entries" if args.stage else "entries"
    print(f"removed {removed} {what} ({_size(freed)}) from {cache.root}")
    return 0


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"  # pragma: no cover
