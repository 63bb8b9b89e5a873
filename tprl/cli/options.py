"""Command-line options shared by several commands, and the helpers that read them.

Every option of a config has one flag, made from its field by
:func:`add_option_flags`: ``--levels`` from ``DescriptorConfig.levels``,
``--curve-trim`` from ``MatchConfig.trim`` (keyed ``curve_trim`` in a study),
with the field's help and default.  The study's options
(:data:`tprl.config.study.STUDY_OPTIONS`) are shared by ``study``, ``benchmark``,
``fit-weights``, ``ablate`` and ``robustness``; a TOML file (``--config``)
gives defaults that the flags override (:func:`study_options`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ConfigError

__all__ = ["FACE_FLAGS", "add_match_options", "add_option_flags", "add_study_options", "given_options", "int_list",
           "landmarks_argument", "match_flags", "progress_bars", "read_toml", "study_options"]

#: The study options every population command has as flags: which faces, how they are pre-processed and described.
FACE_FLAGS = ("source", "data_dir", "manifest", "subjects", "expressions", "intensity", "seed", "geodesic",
              "levels", "lines", "extract", "alpha", "target_vertices", "skip_bad", "landmarks", "raw", "artifacts")


def int_list(text: str):
    """An argparse type: integers separated by commas or spaces."""
    try:
        return [int(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def landmarks_argument(value: str):
    """``--landmarks``: a landmark file, or ``auto`` to detect the points."""
    return "auto" if value == "auto" else Path(value)


def _default_text(o) -> str | None:
    if o.default_text is not None:
        return o.default_text
    if o.default is None or isinstance(o.default, bool):
        return None
    if isinstance(o.default, tuple):
        return ",".join(map(str, o.default))
    return str(o.default)


def add_option_flags(p, options: dict, keys, *, help: dict | None = None) -> None:
    """Add the flag of each option of ``keys``, made from its config field (:class:`tprl.config.Option`).

    A flag is ``--key`` with dashes (``dest`` the key), or for a switch that
    is on by default ``--no-key``; its type is the field's (``int``,
    ``float``; other values are passed as text for the config to parse:
    ``NE,HA``, ``2,4``, ``boundary`` or ``100``), its choices and help the
    field's, with the default added.  Every flag defaults to None: not given.

    Parameters
    ----------
    p : argparse.ArgumentParser or argument group
    options : dict of str to Option
        E.g. :data:`tprl.config.study.STUDY_OPTIONS`, or ``tprl.config.config_options(DescriptorConfig)``.
    keys : iterable of str
        Which options get a flag, in order.
    help : dict of str to str, optional
        The help of some flags in this command, as written, instead of the
        field's (e.g. ``tprl benchmark``'s, which replace the suite file's).
    """
    for key in keys:
        o = options[key]
        if key in (help or {}):
            text = help[key]
        else:
            text = o.flag_help if o.kind == "bool" and o.default is True and o.flag_help else o.help
            default = _default_text(o)
            if default is not None and "default" not in text:
                text = f"{text} (default {default})"
        text = text.replace("%", "%%")
        flag = "--" + key.replace("_", "-")
        if o.kind == "bool":
            if o.default is True:
                p.add_argument("--no-" + key.replace("_", "-"), dest=key, action="store_false", default=None,
                               help=text)
            else:
                p.add_argument(flag, dest=key, action="store_true", default=None, help=text)
            continue
        kwargs = {"type": {"int": int, "float": float}.get(o.kind), "choices": o.choices, "metavar": o.metavar}
        p.add_argument(flag, dest=key, help=text, **{k: v for k, v in kwargs.items() if v is not None})


def given_options(args, keys) -> dict:
    """The options of ``keys`` (an iterable of flat keys, or a table of options) given on the command line.

    Those whose flag's value is not None (every flag of :func:`add_option_flags` defaults to None).
    """
    return {key: getattr(args, key) for key in keys if getattr(args, key, None) is not None}


def add_study_options(p, out_help: str = "output folder"):
    """``--config``, the options that choose the faces and the base description (:data:`FACE_FLAGS`), ``--out``."""
    from ..config.study import STUDY_OPTIONS

    p.add_argument("--config", type=Path, help="a TOML file of options (see experiments/configs/)")
    add_option_flags(p, STUDY_OPTIONS, FACE_FLAGS)
    p.add_argument("--out", type=Path, required=True, help=out_help)


def match_flags() -> tuple:
    """The curve matchers' options: ``weights`` and every option of the study's ``match`` config."""
    from ..config.study import STUDY_OPTIONS

    return ("weights", *(key for key, o in STUDY_OPTIONS.items() if o.section == "match"))


def add_match_options(p):
    """The options of the curve matchers (the metrics of :data:`~tprl.config.matching.CURVE_METRICS`)."""
    from ..config.study import STUDY_OPTIONS

    add_option_flags(p, STUDY_OPTIONS, match_flags())


def read_toml(path, table: str) -> dict:
    """The ``[table]`` of a TOML file (empty if it has none, or if no file is given)."""
    import tomllib

    if path is None:
        return {}
    try:
        data = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    return dict(data.get(table, {}))


def study_options(args, *tables) -> dict:
    """The study options of ``tables`` (a config file's; later ones win), the flags given laid over, by flat key.

    Each table may give options flat or in nested tables (``[study.descriptor]``):
    see :func:`tprl.config.study.flat_study_options`.
    """
    from ..config.study import STUDY_OPTIONS, flat_study_options

    options = {}
    for table in tables:
        options.update(flat_study_options(table))
    options.update(given_options(args, STUDY_OPTIONS))
    return options


def progress_bars(description, total):
    from tqdm import tqdm

    return tqdm(total=total, desc=description, unit="", leave=False, file=sys.stderr, dynamic_ncols=True)
