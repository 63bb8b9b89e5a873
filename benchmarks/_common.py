"""What the benchmark scripts share: the real face they run on, and a timer."""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

from tprl.io import read_mesh

#: Reference points of the Surrey Face Model (vertex indices given in its README).
SFM_LANDMARKS = {"right_eye_outer": 177, "left_eye_outer": 610, "nose_tip": 114}


def sfm_dir(arg=None) -> Path:
    """The Surrey Face Model folder: ``arg``, else ``TPRL_SFM_DIR``, else ``../shared/data/sfm``."""
    for candidate in (arg, os.environ.get("TPRL_SFM_DIR"), Path(__file__).resolve().parents[2] / "shared/data/sfm"):
        if candidate and (Path(candidate) / "sfm_reference.obj").is_file():
            return Path(candidate)
    sys.exit("bench: the Surrey Face Model folder was not found; pass --sfm-dir or set TPRL_SFM_DIR")


def sfm_raw_face(folder=None):
    """The SFM mean shape (its coarse OBJ) with its three reference points."""
    raw = read_mesh(sfm_dir(folder) / "sfm_reference.obj")
    return raw.with_landmarks({k: raw.V[i] for k, i in SFM_LANDMARKS.items()})


def timed(fn, repeat: int):
    """Median wall time of ``repeat`` calls of ``fn``, and the last result."""
    times, out = [], None
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def print_table(rows, header: str) -> None:
    """Rows of (stage, seconds, target or None)."""
    print(header)
    print(f"{'stage':<44} {'time [s]':>9} {'target [s]':>11}")
    for name, seconds, target in rows:
        flag = "" if target is None else ("  ok" if seconds <= target else "  MISSED")
        print(f"{name:<44} {seconds:9.4f} {'' if target is None else f'{target:11.3f}'}{flag}")
