"""Robustness of 3PRL: how far the points move when the landmarks, the surface or the resolution change.

    python experiments/robustness.py [--config experiments/configs/robustness_synthetic.toml] [--out results/robustness]

A thin call of the library (``tprl robustness``): the config file holds every
option (see ``tprl.robustness.RobustnessConfig``, its ``[robustness]`` and
``[study]`` tables); the table, the figure and the resolved config are written
to ``--out`` (never committed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tprl.cli import main as tprl_main

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=HERE / "configs" / "robustness_synthetic.toml")
    parser.add_argument("--out", type=Path, default=Path("results") / "robustness")
    parser.add_argument("--data-dir", help="the SFM folder or the BU-3DFE root, for those configs")
    args = parser.parse_args(argv)
    command = ["robustness", "--config", str(args.config), "--out", str(args.out)]
    if args.data_dir:
        command += ["--data-dir", args.data_dir]
    return tprl_main(command)


if __name__ == "__main__":
    sys.exit(main())
