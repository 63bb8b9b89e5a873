"""Command-line options shared by several commands, and the helpers that read them.

The study's options (:func:`add_study_options`, :data:`STUDY_FLAGS`) are
shared by ``study``, ``ablate``, ``fit-weights`` and ``robustness``; a TOML
file (``--config``) gives defaults that the flags override.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["STUDY_FLAGS", "add_match_options", "add_study_options", "alpha_option", "int_list",
           "landmarks_argument", "progress_bars", "read_toml", "study_options"]

def int_list(text: str):
    try:
        return [int(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated vertex indices, got {text!r}") from None


def alpha_option(text: str):
    if text in ("boundary", "max"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'boundary', 'max' or a span in mm, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"an alpha span must be positive, got {text!r}")
    return value


def landmarks_argument(value: str):
    """``--landmarks``: a landmark file, or ``auto`` to detect the points."""
    return "auto" if value == "auto" else Path(value)


def add_study_options(p, out_help: str = "output folder"):
    """The options that choose the faces and the base description (shared by study, ablate, fit-weights)."""
    from ..descriptor import EXTRACTIONS
    from ..geodesics import METHODS
    from ..study import ARTIFACT_PRESETS, LANDMARK_SOURCES, SOURCES

    p.add_argument("--config", type=Path, help="a TOML file of options (see experiments/configs/)")
    p.add_argument("--source", choices=SOURCES, help="where the faces come from (default synthetic)")
    p.add_argument("--data-dir", help="the SFM folder (else TPRL_SFM_DIR), or the BU-3DFE / Bosphorus / FRGC root")
    p.add_argument("--manifest", help="a CSV with columns mesh,landmarks,subject,expression")
    p.add_argument("--subjects", type=int, help="the first N subjects (default 6)")
    p.add_argument("--expressions", help="comma-separated BU-3DFE codes (default NE,HA,SU,AN,DI)")
    p.add_argument("--intensity", help="intensity of the expressive scans, 1-4, or several for the "
                                       "identification protocol, e.g. 2,4 (default 4)")
    p.add_argument("--seed", type=int, help="seed of the generated populations (default 0)")
    p.add_argument("--geodesic", choices=METHODS, help="geodesic method (default heat)")
    p.add_argument("--levels", type=int, help="K (default 20)")
    p.add_argument("--lines", type=int, help="M (default 36)")
    p.add_argument("--extract", choices=EXTRACTIONS, help="exact (default) or band")
    p.add_argument("--alpha", type=alpha_option, help="boundary (default), max, or a span in mm")
    p.add_argument("--target-vertices", type=int, help="remesh every face to this many vertices (default 8000)")
    p.add_argument("--skip-bad", action="store_true", default=None,
                   help="report and skip scans that cannot be read or described (or where no face is found)")
    p.add_argument("--landmarks", choices=LANDMARK_SOURCES,
                   help="reference points: the data's own (given, default) or detected from the geometry (auto)")
    p.add_argument("--raw", action="store_true", default=None,
                   help="pre-process as raw scans: remove spikes and outliers, fill eye and brow holes, "
                        "upsample coarse scans")
    p.add_argument("--artifacts", choices=ARTIFACT_PRESETS,
                   help="give the generated faces raw-scan artifacts (spikes, holes, coarse resampling, any pose)")
    p.add_argument("--out", type=Path, required=True, help=out_help)


STUDY_FLAGS = ("source", "data_dir", "manifest", "subjects", "expressions", "intensity", "seed", "geodesic",
                "levels", "lines", "extract", "alpha", "target_vertices", "baselines", "skip_bad", "landmarks",
                "raw", "artifacts", "protocol",
                "distractors", "gallery_fallback", "jobs", "scheduler", "dask_local", "cache", "cache_dir", "metrics",
                "weights", "curve_combine", "curve_trim", "curve_quality", "elastic_rotation", "fusion",
                "fusion_weights")


def add_match_options(p):
    """The options of the curve matchers (elastic_radial, elastic_levels, indexed_weighted, fusion)."""
    from ..elastic import COMBINE_RULES

    p.add_argument("--weights", help="curve matchers: weights fitted by tprl fit-weights (W.npz), or 'upper' "
                                     "(the fixed upper face); default uniform")
    p.add_argument("--curve-combine", choices=COMBINE_RULES,
                   help="curve matchers: how per-curve distances combine (default trimmed)")
    p.add_argument("--curve-trim", type=float, help="curve matchers: fraction of largest distances the "
                                                    "trimmed mean drops (default 0.2)")
    p.add_argument("--curve-quality", type=float, help="curve matchers: leave out curves shorter than this "
                                                       "fraction of the median or of their neighbours (default 0.5)")
    p.add_argument("--elastic-rotation", action="store_true", default=None,
                   help="curve matchers: also optimize a rotation of each curve")
    p.add_argument("--fusion", help="the metrics the fusion adds (default indexed_weighted,elastic_radial,"
                                    "elastic_levels)")
    p.add_argument("--fusion-weights", help="one weight per fusion metric, comma-separated (default equal)")


def read_toml(path, table: str) -> dict:
    """The ``[table]`` of a TOML file (empty if it has none, or if no file is given)."""
    import tomllib

    if path is None:
        return {}
    try:
        data = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    return dict(data.get(table, {}))


def study_options(args, options: dict) -> dict:
    """``options`` (from a config file) with the study flags given on the command line laid over."""
    options = dict(options)
    for name in STUDY_FLAGS:
        value = getattr(args, name, None)
        if value is not None:
            options[name] = value
    return options


def progress_bars(description, total):
    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit="", leave=False, file=sys.stderr, dynamic_ncols=True)
