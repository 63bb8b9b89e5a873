"""Configuration records: a dataclass of defaults, with keyword overrides checked by name."""

from __future__ import annotations

import dataclasses

__all__ = ["with_overrides"]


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
