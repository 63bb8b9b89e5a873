"""Configuration records: a dataclass of defaults, with keyword overrides checked by name."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["check_count", "config_from_dict", "config_to_dict", "with_overrides"]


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
            raise TypeError(f"unknown {what} option {unknown[0]!r} (known: {', '.join(sorted(known))})")
        config = dataclasses.replace(config, **overrides)
    return config


def check_count(name: str, value, lo: int, hi: int) -> int:
    """``value`` as an int if it is an integer from ``lo`` to ``hi``; else a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer from {lo} to {hi}, got {value!r}")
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
        raise ValueError(f"unknown {what} option {unknown[0]!r} (known: {', '.join(sorted(fields))})")
    for name, f in fields.items():
        default = f.default if f.default is not dataclasses.MISSING else None
        if hasattr(default, "from_dict"):
            data[name] = type(default).from_dict({**(nested or {}).get(name, {}), **data.get(name, {})})
    return cls(**data)
