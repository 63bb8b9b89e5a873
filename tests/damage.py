"""Ways to damage a cache entry on disk, shared by the cache tests."""

from __future__ import annotations

from pathlib import Path


def flip_bytes(path: Path) -> None:
    """Invert 8 bytes in the middle of the file."""
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 8] = bytes(b ^ 0xFF for b in data[middle:middle + 8])
    path.write_bytes(bytes(data))


def truncate(path: Path) -> None:
    """Keep the first third of the file."""
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])
