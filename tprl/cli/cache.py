"""The ``tprl cache`` commands (:mod:`tprl.cache`, imported when a command runs)."""

from __future__ import annotations

import json
from pathlib import Path

from ..config.cache import ENV_VAR, STAGES, STALE_TEMP_SECONDS

__all__ = ["add_commands"]


def add_commands(subparsers) -> None:
    """Register ``tprl cache info``, ``verify`` and ``clear`` on the CLI's subparsers.

    ::

        tprl cache info   [--cache-dir DIR] [--json]
        tprl cache verify [--cache-dir DIR] [--json]
        tprl cache clear  [--cache-dir DIR] [--stage STAGE]

    ``verify`` exits as ``fsck`` does: 0 if the cache was healthy, 1 if bad
    files were found and all removed (it is healthy now, but something
    damaged it: a full disk, a killed writer, failing storage), 2 if some
    could not be removed (still damaged).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned; each command sets
        ``run=`` to the function that executes it.
    """
    cache = subparsers.add_parser(
        "cache", help="show, check or clear the cache of pre-processed meshes, potentials, descriptors and "
                      "distance pairs",
        description=f"The cache folder is --cache-dir, else ${ENV_VAR}, else the user's cache directory.",
    )
    sub = cache.add_subparsers(dest="cache_command", required=True, metavar="CACHE_COMMAND")
    where = dict(type=Path, metavar="DIR", help=f"cache folder (default: ${ENV_VAR}, else the user's cache directory)")

    info = sub.add_parser("info", help="entries and size per stage",
                          description="Show where the cache is, and how many entries and bytes each stage holds.")
    info.add_argument("--cache-dir", **where)
    info.add_argument("--json", action="store_true", help="print the information as JSON")
    info.set_defaults(run=_run_info)

    verify = sub.add_parser(
        "verify", help="check every entry, remove the bad ones",
        description="Read and check every entry of every stage (checksum, header, payload); remove the "
                    "damaged ones and the temporary files of writers that stopped over "
                    f"{STALE_TEMP_SECONDS // 3600} h ago; print what was found and record when in the cache "
                    "folder. Exit status: 0 healthy, 1 bad files found and removed, 2 some could not be removed.")
    verify.add_argument("--cache-dir", **where)
    verify.add_argument("--json", action="store_true", help="print the report as JSON")
    verify.set_defaults(run=_run_verify)

    clear = sub.add_parser("clear", help="delete the cache's entries",
                           description="Delete the entries of one stage or of all, and any leftover "
                                       "temporary files; other files in the folder are left alone.")
    clear.add_argument("--cache-dir", **where)
    clear.add_argument("--stage", choices=STAGES, help="only this stage (default: every stage)")
    clear.set_defaults(run=_run_clear)


def _run_info(args) -> int:
    from ..cache import Cache, code_fingerprint, default_cache_dir

    info = Cache(default_cache_dir(args.cache_dir)).info()
    if args.json:
        print(json.dumps(info.to_dict(), indent=2))
        return 0
    print(f"cache: {info.root}{'' if info.root.is_dir() else ' (does not exist yet)'}")
    print(f"code fingerprint: {code_fingerprint()[:12]} (tprl source and library versions, part of every key)")
    last = info.last_verified
    if last is None:
        print("entries found, never verified (tprl cache verify checks them):")
    else:
        print(f"entries found, not verified since {last['time']} (then {_total(last.get('good'))} good, "
              f"{_total(last.get('stale'))} stale, {_total(last.get('removed'))} bad removed):")
    width = max(len(s) for s in STAGES)
    for stage in STAGES:
        print(f"  {stage:<{width}}  {info.entries[stage]:>7} entries  {_size(info.bytes[stage]):>10}"
              f"{_PAIRS_NOTE if stage == 'pairs' else ''}")
    print(f"  {'total':<{width}}  {info.total_entries:>7} entries  {_size(info.total_bytes):>10}")
    if last is not None and "pairs" in last:
        print(f"  the pair entries held {last['pairs']} distance pairs when verified")
    if info.temp_files:
        print(f"  {info.temp_files} temporary files (of writers at work, or stopped: tprl cache verify removes "
              f"those over {STALE_TEMP_SECONDS // 3600} h old, tprl cache clear all)")
    return 0


def _run_verify(args) -> int:
    from ..cache import Cache, default_cache_dir

    report = Cache(default_cache_dir(args.cache_dir)).verify()
    status = 0 if report.healthy else 2 if report.not_removed else 1
    if args.json:
        print(json.dumps({**report.to_dict(), "status": status}, indent=2))
        return status
    print(f"verified {report.root} at {report.time}")
    width = max(len(s) for s in STAGES)
    print(f"  {'stage':<{width}}  {'good':>7}  {'stale':>7}  {'removed':>7}")
    removed = {s: report.removed(s) for s in STAGES}
    for stage in STAGES:
        print(f"  {stage:<{width}}  {report.good[stage]:>7}  {report.stale[stage]:>7}  {removed[stage]:>7}")
    print(f"  {'total':<{width}}  {_total(report.good):>7}  {_total(report.stale):>7}  {_total(removed):>7}")
    print(f"  the good pair entries hold {report.pairs} distance pairs")
    if _total(report.stale):
        print("  stale: sound entries of another tprl version, code or library version; never read by this "
              "one (tprl cache clear removes everything)")
    if report.temp_in_progress:
        print(f"  {report.temp_in_progress} temporary files of writers that may be at work, left alone")
    for bad in report.bad:
        print(f"  {'removed' if bad.removed else 'NOT REMOVED'}: {bad.path}: {bad.reason}")
    print("the cache is healthy" if status == 0 else
          f"the cache is healthy now: {len(report.bad)} bad files were found and removed" if status == 1 else
          f"the cache is still damaged: {len(report.not_removed)} bad files could not be removed")
    return status


#: What an entry of stage "pairs" is, printed beside its count.
_PAIRS_NOTE = "  (one per face and metric: its distances to other faces)"


def _total(counts) -> int:
    return sum((counts or {}).values())


def _run_clear(args) -> int:
    from ..cache import Cache, default_cache_dir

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
