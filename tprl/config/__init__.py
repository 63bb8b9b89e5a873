"""Configuration records: a dataclass of defaults, with keyword overrides checked by name.

A config's fields carry their help text (:func:`option`); :func:`config_options`
reads a config tree (a config whose fields hold other configs, such as
:class:`~tprl.study.StudyConfig`) as one table of flat keys, from which the
TOML keys are read (:func:`flatten_options`) and the command-line flags made
(``tprl.cli.options``).

The package's modules hold the configuration of each stage, and the names
the configurations use (:mod:`tprl.config.preprocess`, :mod:`tprl.config.descriptor`,
:mod:`tprl.config.matching`, :mod:`tprl.config.study`, ...); each stage's module
exports its own.  None of them imports numpy or anything heavier, so that the
command line makes its options, with their defaults, without loading the
library: a check accepts numpy's numbers through :mod:`numbers` and
:func:`is_bool`.
"""

from __future__ import annotations

import dataclasses
import numbers
import sys
from collections.abc import Mapping

from ..errors import ConfigError, ConfigTypeError

__all__ = ["Option", "check_count", "config_from_dict", "config_options", "config_to_dict", "flatten_options",
           "is_bool", "nested_configs", "option", "with_overrides"]


def with_overrides(cls, config, overrides: dict, *, what: str):
    """``config`` (an instance of dataclass ``cls``, or None for its defaults) with ``overrides`` applied.

    Raises
    ------
    TypeError
        If ``config`` is not a ``cls``, or an override names no field (the
        message lists the known ones); ``what`` names the options in it.
    """
    if config is None:
        config = cls()
    elif not isinstance(config, cls):
        raise TypeError(f"config must be a {cls.__name__}, got {type(config).__name__}")
    if overrides:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ConfigTypeError(f"unknown {what} option {unknown[0]!r} (known: {', '.join(sorted(known))})")
        config = dataclasses.replace(config, **overrides)
    return config


def is_bool(value) -> bool:
    """Whether ``value`` is True or False, Python's or numpy's.

    numpy is not imported for the check: a value cannot be numpy's unless numpy is.
    """
    numpy = sys.modules.get("numpy")
    return isinstance(value, bool) or (numpy is not None and isinstance(value, numpy.bool_))


def check_count(name: str, value, lo: int, hi: int) -> int:
    """``value`` as an int if it is an integer from ``lo`` to ``hi``; else a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
        raise ConfigError(f"{name} must be an integer from {lo} to {hi}, got {value!r}")
    return int(value)


def config_to_dict(config) -> dict:
    """A config dataclass as plain JSON-able data: tuples become lists, nested configs their ``to_dict()``."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if hasattr(value, "to_dict"):
            value = value.to_dict()
        elif isinstance(value, tuple):
            value = list(value)
        out[f.name] = value
    return out


def config_from_dict(cls, data, *, what: str, nested: dict | None = None):
    """The inverse of :func:`config_to_dict` for ``cls``.

    Parameters
    ----------
    cls : dataclass type
    data : mapping
        Field values; a field whose default is itself a config (it has
        ``from_dict``) takes a mapping, laid over ``nested[field]`` if given.
    what : str
        Names the options in the error message.
    nested : dict of str to dict, optional
        Defaults for the nested configs' fields.

    Raises
    ------
    ValueError
        If ``data`` names an option ``cls`` does not have.
    """
    data = dict(data)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown {what} option {unknown[0]!r} (known: {', '.join(sorted(fields))})")
    for name, f in fields.items():
        default = f.default if f.default is not dataclasses.MISSING else None
        if hasattr(default, "from_dict"):
            data[name] = type(default).from_dict({**(nested or {}).get(name, {}), **data.get(name, {})})
    return cls(**data)


# ------------------------------------------------------------------ options: help, flat keys, nested tables


def option(default=dataclasses.MISSING, *, help: str, key: str | None = None, choices=None,
           flag_help: str | None = None, default_text: str | None = None, metavar: str | None = None):
    """A config field with what its TOML key and command-line flag are made from.

    Parameters
    ----------
    default
        The field's default.
    help : str
        What the option does, in a phrase (the flag's help; the default is added to it).
    key : str, optional
        Its flat key when the config is nested in another (:func:`config_options`), if not
        its field name: ``MatchConfig.trim`` is ``curve_trim`` in a study.
    choices : tuple of str, optional
        The values it takes, if a fixed set.
    flag_help : str, optional
        The help of a ``--no-...`` flag (a switch whose default is True), instead of ``help``.
    default_text : str, optional
        How the default is written in the help, if not ``str(default)``.
    metavar : str, optional
        The flag's value placeholder.

    Returns
    -------
    dataclasses.Field
    """
    metadata = {"help": help}
    for name, value in (("key", key), ("choices", choices), ("flag_help", flag_help),
                        ("default_text", default_text), ("metavar", metavar)):
        if value is not None:
            metadata[name] = tuple(value) if name == "choices" else value
    return dataclasses.field(default=default, metadata=metadata)


@dataclasses.dataclass(frozen=True)
class Option:
    """One option of a config tree, under its flat key (a TOML key; its flag is ``--key`` with dashes).

    Attributes
    ----------
    key : str
        The flat key.
    section : str or None
        The field of the top config that holds the nested config it belongs to
        (``"descriptor"``), or None for the top config's own fields and for
        options that are no field (``field`` None).
    field : str or None
        Its field name in its config.
    default : object
    annotation : str
        The field's type, as written (``"int | None"``).
    help : str
    choices : tuple of str or None
    flag_help, default_text, metavar : str or None
        See :func:`option`.
    """

    key: str
    section: str | None
    field: str | None
    default: object
    annotation: str
    help: str
    choices: tuple | None = None
    flag_help: str | None = None
    default_text: str | None = None
    metavar: str | None = None

    @property
    def kind(self) -> str:
        """``"bool"``, ``"int"``, ``"float"``, or ``"text"``: a string the config parses (names, lists, a number)."""
        parts = [p.strip() for p in str(self.annotation).split("|") if p.strip() != "None"]
        return parts[0] if len(parts) == 1 and parts[0] in ("bool", "int", "float") else "text"


def _field_option(f, section, default) -> Option:
    meta = f.metadata
    return Option(meta.get("key", f.name) if section is not None else f.name, section, f.name, default,
                  str(f.type), meta.get("help", ""), meta.get("choices"), meta.get("flag_help"),
                  meta.get("default_text"), meta.get("metavar"))


def nested_configs(cls) -> dict:
    """The fields of config class ``cls`` that hold a nested config (their default is one), with its class."""
    return {f.name: type(f.default) for f in dataclasses.fields(cls)
            if dataclasses.is_dataclass(f.default) and not isinstance(f.default, type)}


def config_options(cls, *extra: Option) -> dict:
    """Every option of config class ``cls`` by flat key: its own fields, the fields of its nested configs, ``extra``.

    A nested config's field is keyed by its ``key`` metadata (:func:`option`),
    else by its name; its default is the nested default's value.

    Raises
    ------
    TypeError
        If two options have the same flat key.
    """
    nested = nested_configs(cls)
    found = []
    for f in dataclasses.fields(cls):
        if f.name in nested:
            inner = f.default
            found += [_field_option(g, f.name, getattr(inner, g.name)) for g in dataclasses.fields(inner)]
        else:
            found.append(_field_option(f, None, f.default))
    out = {}
    for o in (*found, *extra):
        if o.key in out:
            raise TypeError(f"{cls.__name__}: two options are keyed {o.key!r}")
        out[o.key] = o
    return out


def flatten_options(data, options: dict, *, what: str) -> dict:
    """Options given flat (``levels = 20``), by nested table (``descriptor = {levels = 20}``) or both, as flat keys.

    Parameters
    ----------
    data : mapping
        Flat keys of ``options``; a section's name (a field holding a nested
        config) may map to a table of that config's field names, or to a
        config instance (its every field).
    options : dict of str to Option
        From :func:`config_options`.
    what : str
        Names the options in error messages.

    Raises
    ------
    ValueError
        An unknown key (the message lists the known ones), or an option given twice.
    """
    sections = {o.section for o in options.values() if o.section is not None}
    by_field = {(o.section, o.field): o.key for o in options.values() if o.section is not None}
    flat, given = {}, {}

    def put(key, value, spelled):
        if key in flat:
            raise ConfigError(f"{what} option {key!r} is given twice (as {given[key]!r} and {spelled!r})")
        flat[key], given[key] = value, spelled

    for name, value in dict(data).items():
        if name in sections:
            if not (isinstance(value, Mapping) or dataclasses.is_dataclass(value) and not isinstance(value, type)):
                raise ConfigError(f"{what} option {name!r} must be a table of its options, got {value!r}")
            table = value if isinstance(value, Mapping) else {
                f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
            for field_name, v in table.items():
                if (name, field_name) not in by_field:
                    known = sorted(f for s, f in by_field if s == name)
                    raise ConfigError(f"unknown {what} option {name}.{field_name} "
                                      f"(known in {name}: {', '.join(known)})")
                put(by_field[name, field_name], v, f"{name}.{field_name}")
        elif name in options:
            put(name, value, name)
        else:
            raise ConfigError(f"unknown {what} option {name!r} (known: {', '.join(sorted({*options, *sections}))})")
    return flat
