"""The ``tprl data`` commands: write a population to disk, and show what a folder or file holds.

::

    tprl data synth OUT_DIR [--source synthetic|sfm] [--subjects N] [--seed N]
                            [--sfm-dir DIR] [--expressions NE HA ...] [--intensities 1 4 ...]
    tprl data info PATH [--json] [--skip-bad]

``info`` recognises BU-3DFE (``*.wrl`` + ``.bnd``), Bosphorus (``*.bnt`` +
``.lm3``) and FRGC (``*.abs``, ``*.abs.gz``) files and folders, and reads
any other mesh file as a plain mesh (no labels).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from ..errors import ConfigError, MeshFormatError, TprlError
from ..data.expressions import EXPRESSIONS

__all__ = ["add_commands"]

logger = logging.getLogger("tprl.data")


def add_commands(subparsers) -> None:
    """Register ``tprl data synth`` and ``tprl data info`` on the CLI's subparsers.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers()`` returned; each command sets
        ``run=`` to the function that executes it.
    """
    data = subparsers.add_parser(
        "data", help="face databases: write a synthetic population, inspect scans",
        description="Write a face population in BU-3DFE's layout, or show what a database "
                    "folder or scan file holds.",
    )
    sub = data.add_subparsers(dest="data_command", required=True, metavar="DATA_COMMAND")

    synth = sub.add_parser(
        "synth", help="write a population of faces in BU-3DFE's layout (.wrl + .bnd)",
        description="Generate S subjects x (neutral + 6 expressions x 4 intensities) and write "
                    "them as OUT_DIR/F0001/F0001_HA04XX_F3D.wrl + .bnd.",
    )
    synth.add_argument("out_dir", type=Path, metavar="OUT_DIR", help="folder to write (created if needed)")
    synth.add_argument("--source", choices=("synthetic", "sfm"), default="synthetic",
                       help="built-in procedural faces (default) or the Surrey Face Model")
    synth.add_argument("--subjects", type=_positive_int, default=10, help="number of subjects (default 10)")
    synth.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    synth.add_argument("--sfm-dir", type=Path,
                       help="Surrey Face Model folder (default: TPRL_SFM_DIR); only with --source sfm")
    synth.add_argument("--expressions", nargs="+", metavar="CODE",
                       help=f"expression codes to write, among {' '.join(EXPRESSIONS)} (default all)")
    synth.add_argument("--intensities", nargs="+", metavar="LEVEL",
                       help="intensity levels 1-4 to write (default all; neutral scans are kept "
                            "whenever NE is among the expressions)")
    synth.set_defaults(run=_run_synth)

    info = sub.add_parser(
        "info", help="show what a database folder or a scan file holds",
        description="List the scans of a BU-3DFE, Bosphorus or FRGC folder or file, with their "
                    "labels, sizes and named landmarks.",
    )
    info.add_argument("path", type=Path, metavar="PATH", help="a folder or a scan file")
    info.add_argument("--json", action="store_true",
                      help="print a JSON list of scans (path, subject, expression, intensity, "
                           "n_vertices, n_faces, landmarks) instead of a table")
    info.add_argument("--skip-bad", action="store_true",
                      help="report bad files on stderr and go on with the others")
    info.set_defaults(run=_run_info)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def _words(values) -> list[str]:
    """``["NE,HA", "SU"]`` -> ``["NE", "HA", "SU"]``: both spaces and commas separate."""
    return [w for v in values for w in v.replace(",", " ").split()]


# ---------------------------------------------------------------- synth


def _run_synth(args) -> int:
    from ..data.bu3dfe import write_bu3dfe

    expressions = intensities = None
    if args.expressions:
        expressions = [w.upper() for w in _words(args.expressions)]
        unknown = [e for e in expressions if e not in EXPRESSIONS]
        if unknown:
            raise ConfigError(f"--expressions: unknown code {unknown[0]!r}; choose from {', '.join(EXPRESSIONS)}")
    if args.intensities:
        try:
            intensities = [int(w) for w in _words(args.intensities)]
        except ValueError:
            raise ConfigError(f"--intensities: expected levels 1 to 4, got {' '.join(args.intensities)!r}") from None
        bad = [i for i in intensities if not 1 <= i <= 4]
        if bad:
            raise ConfigError(f"--intensities: levels are 1 to 4, got {bad[0]}")
    if args.sfm_dir is not None and args.source != "sfm":
        raise ConfigError("--sfm-dir applies to --source sfm only")

    if args.source == "synthetic":
        synthetic = _import("tprl.data.synthetic", "the built-in synthetic population")
        population = synthetic.synthetic_population(args.subjects, seed=args.seed)
    else:
        sfm = _import("tprl.data.sfm", "the Surrey Face Model population")
        population = sfm.sfm_population(args.subjects, sfm_dir=args.sfm_dir, seed=args.seed)
    population = population.select(expressions=expressions, intensities=intensities)
    if len(population) == 0:
        raise ConfigError("the selection holds no scan: check --expressions and --intensities")
    written = write_bu3dfe(population, args.out_dir)
    subjects = {p.parent.name for p in written}
    print(f"wrote {len(written)} scans of {len(subjects)} subjects to {args.out_dir} "
          f"(BU-3DFE layout, source {args.source}, seed {args.seed})")
    return 0


def _import(module: str, what: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            raise TprlError(f"{what} is not available in this installation ({module} is missing)") from exc
        raise


# ---------------------------------------------------------------- info


def _run_info(args) -> int:
    path = args.path
    if not path.exists():
        raise FileNotFoundError(2, "no such file or folder", str(path))
    entries, bad, excluded = [], [], []
    for label, loader in _sources(path, skip_bad=args.skip_bad, bad=bad, excluded=excluded):
        try:
            entries.append(_entry(loader()))
        except (TprlError, OSError) as exc:
            if not args.skip_bad:
                raise
            logger.warning("skipping bad file: %s", exc)
            bad.append((label, str(exc)))
    # Each bad file has been logged once (as a warning) where it was found.
    if args.json:
        if bad:
            print(f"tprl: {len(bad)} bad files skipped (logged above)", file=sys.stderr)
        if excluded:
            print(f"tprl: {len(excluded)} files not listed (not representable as scans), e.g. "
                  f"{excluded[0][0]}: {excluded[0][1]}", file=sys.stderr)
        print(json.dumps(entries, indent=2))
        return 0
    for e in entries:
        labels = f"{e['subject']} {e['expression']}{e['intensity']:02d}" if e["expression"] else (e["subject"] or "-")
        marks = ", ".join(e["landmarks"]) or "no landmarks"
        print(f"{e['path']}: {e['database']} {labels}, {e['n_vertices']} vertices, "
              f"{e['n_faces']} faces; {marks}")
    subjects = {e["subject"] for e in entries if e["subject"]}
    summary = f"{len(entries)} scans of {len(subjects)} subjects"
    if bad:
        summary += f", {len(bad)} bad files skipped"
    if excluded:
        summary += f", {len(excluded)} files not listed"
    print(summary)
    for where, reason in excluded:
        print(f"  not listed: {where}: {reason}")
    return 0


def _sources(path: Path, *, skip_bad: bool, bad: list, excluded: list):
    """(label, loader) for every scan at ``path``; fills ``bad`` and ``excluded`` from folder scans."""
    if path.is_dir():
        from ..data.bosphorus import bosphorus_dataset
        from ..data.bu3dfe import bu3dfe_dataset
        from ..data.frgc import frgc_dataset

        found = False
        for make in (bu3dfe_dataset, bosphorus_dataset, frgc_dataset):
            dataset = make(path, skip_bad=skip_bad)
            bad.extend((str(s.path), s.reason) for s in dataset.skipped)
            excluded.extend((str(s.path), s.reason) for s in dataset.excluded)
            found = found or bool(len(dataset) or dataset.skipped or dataset.excluded)
            for k, scan_info in enumerate(dataset.infos):
                yield scan_info.source, (lambda d=dataset, k=k: d[k])
        if not found:
            raise TprlError(f"{path}: no BU-3DFE (.wrl + .bnd), Bosphorus (.bnt) or FRGC (.abs) scans in this folder")
        return
    yield str(path), (lambda: _read_file(path))


def _read_file(path: Path):
    """A FaceScan when the file is a database scan, else ``(FaceMesh, labels)``."""
    name = path.name.lower()
    if name.endswith((".abs", ".abs.gz")):
        from ..data.frgc import read_frgc_scan

        return read_frgc_scan(path)
    if name.endswith(".bnt"):
        from ..data.bosphorus import parse_bosphorus_name, read_bnt, read_bosphorus_scan, read_lm3

        labels = parse_bosphorus_name(path)
        if labels["expression"] is not None:
            return read_bosphorus_scan(path)
        mesh = read_bnt(path)  # an action unit, pose or occlusion scan: labels but no expression
        lm3 = path.with_suffix(".lm3")
        if lm3.is_file():
            mesh = mesh.with_landmarks(read_lm3(lm3))
        return mesh, {"subject": labels["subject"], "database": "Bosphorus"}
    if name.endswith((".wrl", ".vrml")) and path.with_suffix(".bnd").is_file():
        from ..data.bu3dfe import read_bu3dfe_scan

        return read_bu3dfe_scan(path)
    from ..io import MESH_EXTENSIONS, read_mesh

    if name.endswith(MESH_EXTENSIONS):
        return read_mesh(path), {"subject": None, "database": "mesh"}
    raise MeshFormatError(path, "not a scan file tprl knows (.wrl + .bnd, .bnt, .abs, or a mesh file)")


def _entry(item) -> dict:
    """The JSON record of a scan (or of a mesh with partial labels)."""
    from ..data.scan import FaceScan

    if isinstance(item, FaceScan):
        mesh = item.mesh
        record = {"path": item.info.source, "database": item.info.meta.get("database", "unknown"),
                  "subject": item.subject, "expression": item.expression, "intensity": item.intensity}
    else:
        mesh, labels = item
        record = {"path": mesh.name, "database": labels["database"], "subject": labels["subject"],
                  "expression": None, "intensity": None}
    record["n_vertices"] = mesh.n_vertices
    record["n_faces"] = mesh.n_faces
    record["landmarks"] = {k: [float(c) for c in p] for k, p in mesh.landmarks.items()}
    return record
